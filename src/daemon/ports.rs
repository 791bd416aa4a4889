//! The daemon's two SocketCAN ends, blocking and non-async, so that one thread can read a frame,
//! step the pipeline and write the answer with nothing in between (`daemon::run`):
//!
//! - [`SocketIn`]: the input interface with kernel filters for the input IDs and kernel receive
//!   time stamps, reopened with backoff when it is missing, deleted or goes down;
//! - [`SocketOut`]: the output interface, reopened when a write fails, without ever sleeping:
//!   while it cannot be opened, cycles are dropped and counted instead of holding the input.
//!
//! Neither sleeps longer than the read wait it was given, so the thread that owns them keeps
//! pinging the watchdog and sees a stop request in time.

use crate::can::codec::nav::NAV_FRAMES;
use crate::can::socket;
use crate::can::CanFrame;
use serde::Serialize;
use socketcan::{Socket, SocketOptions};
use std::io;
use std::time::{Duration, Instant};

/// Receive buffer asked for on the input socket: with the daemon's three frames per sample at
/// 100 Hz, about 3 s of input at ~1 KiB of kernel memory per frame, held by the kernel while
/// the pipeline is busy (the kernel caps it at net.core.rmem_max; what it drops is counted).
const INPUT_RCVBUF: usize = 1 << 20;

/// Longest a write of one frame may wait for room in the output socket's send buffer.
const WRITE_WAIT: Duration = Duration::from_millis(10);

/// Longest wait between two tries to open the output interface while it is missing.
const OUTPUT_RETRY_MAX: Duration = Duration::from_millis(50);

/// Exponential backoff between `initial` and `max` ms.
#[derive(Debug, Clone)]
struct Backoff {
    now: u64,
    initial: u64,
    max: u64,
}

impl Backoff {
    fn new((initial, max): (u64, u64)) -> Self {
        Self {
            now: initial.max(1),
            initial: initial.max(1),
            max: max.max(initial.max(1)),
        }
    }
    fn next(&mut self) -> Duration {
        let d = Duration::from_millis(self.now);
        self.now = (self.now * 2).min(self.max);
        d
    }
    fn reset(&mut self) {
        self.now = self.initial;
    }
}

/// What the socket reader saw.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct InputCounters {
    /// Times the input interface was opened (1 on a run without trouble).
    pub opens: u64,
    /// Times an open interface failed (deleted, went down) and was reopened.
    pub lost: u64,
    /// Frames the kernel dropped because the daemon's receive queue was full (SO_MEMINFO):
    /// 0 means no input frame was missed between the bus and the daemon.
    pub kernel_drops: u64,
}

/// What the socket writer did.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct OutputCounters {
    pub opens: u64,
    /// Output cycles not sent because the output interface could not be opened or written.
    pub dropped_cycles: u64,
    pub write_errors: u64,
}

/// One read of [`SocketIn`].
#[derive(Debug, Clone, Copy)]
pub enum Read {
    /// A data frame of an input ID, with its kernel receive time (s since the Unix epoch).
    Frame(CanFrame, f64),
    /// Nothing within the wait (or the interface is missing, or a remote / error frame came).
    Quiet,
}

/// The input interface.
pub struct SocketIn {
    ifname: String,
    ids: Vec<(u32, bool)>,
    wait: Duration,
    backoff: Backoff,
    /// The open socket and whether it gives kernel time stamps.
    sock: Option<(socketcan::CanFdSocket, bool)>,
    /// No open before this instant (backoff after a failed one).
    retry_at: Option<Instant>,
    counters: InputCounters,
}

impl SocketIn {
    /// Not opened yet: the first [`SocketIn::read`] opens it. `wait` bounds every read.
    pub fn new(ifname: &str, ids: &[(u32, bool)], retry: (u64, u64), wait: Duration) -> Self {
        Self {
            ifname: ifname.to_string(),
            ids: ids.to_vec(),
            wait: wait.max(Duration::from_millis(1)),
            backoff: Backoff::new(retry),
            sock: None,
            retry_at: None,
            counters: InputCounters::default(),
        }
    }

    /// The next input frame, waiting at most the read wait.
    pub fn read(&mut self) -> Read {
        if self.sock.is_none() && !self.open() {
            return Read::Quiet;
        }
        let Some((sock, stamped)) = &self.sock else {
            return Read::Quiet;
        };
        match read_one(sock, *stamped) {
            Ok(Some(frame)) => frame,
            Ok(None) => match pending_error(sock) {
                // Quiet for the whole wait: a deleted or downed interface may only have set the
                // socket's error (SO_ERROR) without waking the read, so look for it.
                Some(e) => self.lost(e),
                None => Read::Quiet,
            },
            Err(e) => self.lost(e),
        }
    }

    /// What the kernel still holds for us, without waiting (at the end of a run: frames it
    /// received before the stop are not lost).
    pub fn drain(&mut self, mut each: impl FnMut(CanFrame, f64)) {
        let Some((sock, stamped)) = &self.sock else {
            return;
        };
        if sock.set_nonblocking(true).is_err() {
            return;
        }
        while let Ok(Some(r)) = read_one(sock, *stamped) {
            if let Read::Frame(f, t) = r {
                each(f, t);
            }
        }
    }

    /// Close the socket (its kernel drops counted) and give the counters.
    pub fn finish(mut self) -> InputCounters {
        self.close();
        self.counters
    }

    fn close(&mut self) {
        if let Some((sock, _)) = self.sock.take() {
            self.counters.kernel_drops += socket::socket_drops(&sock).unwrap_or(0);
        }
    }

    fn lost(&mut self, e: io::Error) -> Read {
        self.close();
        self.counters.lost += 1;
        // Reopen at once: an interface that is already back loses nothing.
        self.retry_at = None;
        tracing::warn!(interface = %self.ifname, error = %e, "input interface lost: reopening");
        Read::Quiet
    }

    /// Open the interface if the backoff allows it now; sleeps out the backoff (at most the read
    /// wait) otherwise.
    fn open(&mut self) -> bool {
        if let Some(at) = self.retry_at {
            let now = Instant::now();
            if now < at {
                std::thread::sleep((at - now).min(self.wait));
                if Instant::now() < at {
                    return false;
                }
            }
        }
        let sock = match socketcan::CanFdSocket::open(&self.ifname) {
            Ok(s) => s,
            Err(e) => {
                let wait = self.backoff.next();
                self.retry_at = Some(Instant::now() + wait);
                tracing::warn!(interface = %self.ifname, error = %e, retry_in_ms = wait.as_millis() as u64, "cannot open the input interface");
                return false;
            }
        };
        if let Err(e) = sock.set_read_timeout(self.wait) {
            // Without a timeout a read could block past a stop request: try again later.
            let wait = self.backoff.next();
            self.retry_at = Some(Instant::now() + wait);
            tracing::warn!(interface = %self.ifname, error = %e, "input socket: read timeout not set: retrying");
            return false;
        }
        self.counters.opens += 1;
        if let Err(e) = sock.set_filters(&socket::filters_for(&self.ids)) {
            tracing::warn!(error = %e, "kernel filters not set: filtering in the daemon");
        }
        if let Err(e) = socket::set_receive_buffer(&sock, INPUT_RCVBUF) {
            tracing::warn!(error = %e, "input socket: receive buffer left at the system default");
        }
        let stamped = sock.set_recv_timestamp(true).is_ok();
        tracing::info!(interface = %self.ifname, "input interface open");
        self.backoff.reset();
        self.retry_at = None;
        self.sock = Some((sock, stamped));
        true
    }
}

/// One frame; `Ok(None)` when the wait (or a non-blocking read) found nothing.
fn read_one(sock: &socketcan::CanFdSocket, stamped: bool) -> io::Result<Option<Read>> {
    let read = if stamped {
        sock.read_frame_with_timestamp()
            .map(|(f, t)| (f, socket::unix_seconds(t)))
    } else {
        sock.read_frame()
            .map(|f| (f, socket::unix_seconds(std::time::SystemTime::now())))
    };
    match read {
        Ok((f, t)) => Ok(Some(match socket::from_socket_frame(&f) {
            Some(frame) => Read::Frame(frame, t),
            None => Read::Quiet,
        })),
        Err(e)
            if matches!(
                e.kind(),
                io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
            ) =>
        {
            Ok(None)
        }
        // A signal (SIGTERM to the process) interrupts a blocking read: the caller looks at its
        // stop flag and reads again.
        Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(Some(Read::Quiet)),
        Err(e) => Err(e),
    }
}

/// The error the kernel left on the socket (SO_ERROR), taking it.
fn pending_error(sock: &socketcan::CanFdSocket) -> Option<io::Error> {
    match sock.get_socket_option_int(libc::SOL_SOCKET, libc::SO_ERROR) {
        Ok(0) => None,
        Ok(code) => Some(io::Error::from_raw_os_error(code)),
        Err(e) => Some(e),
    }
}

/// The output interface.
pub struct SocketOut {
    ifname: String,
    backoff: Backoff,
    sock: Option<socketcan::CanFdSocket>,
    /// No open before this instant (backoff after a failed one).
    retry_at: Option<Instant>,
    counters: OutputCounters,
}

impl SocketOut {
    /// Not opened yet: the first [`SocketOut::send`] opens it.
    pub fn new(ifname: &str, retry: (u64, u64)) -> Self {
        Self {
            ifname: ifname.to_string(),
            backoff: Backoff::new(retry),
            sock: None,
            retry_at: None,
            counters: OutputCounters::default(),
        }
    }

    /// Send one navigation cycle. A write that fails (the interface was deleted or went down) is
    /// retried once on a fresh socket, so an interface that is already back loses no cycle.
    /// While the interface cannot be opened, the cycle is dropped and counted at once.
    pub fn send(&mut self, frames: &[CanFrame; NAV_FRAMES]) -> bool {
        for _attempt in 0..2 {
            if self.sock.is_none() && !self.open() {
                break;
            }
            let Some(s) = &self.sock else { break };
            match write_cycle(s, frames) {
                Ok(()) => return true,
                Err(e) => {
                    tracing::warn!(interface = %self.ifname, error = %e, "output write failed: reopening");
                    self.counters.write_errors += 1;
                    self.sock = None;
                }
            }
        }
        self.counters.dropped_cycles += 1;
        false
    }

    pub fn counters(&self) -> OutputCounters {
        self.counters
    }

    fn open(&mut self) -> bool {
        if self.retry_at.is_some_and(|at| Instant::now() < at) {
            return false;
        }
        match socketcan::CanFdSocket::open(&self.ifname) {
            Ok(s) => {
                // It only writes: receive nothing, so that the bus's traffic does not queue up
                // in a socket nobody reads.
                if let Err(e) = s.set_filter_drop_all() {
                    tracing::debug!(error = %e, "output socket: receive filter not set");
                }
                // A controller that cannot send (bus-off, no ACK) fills the socket's send
                // buffer; a write that would wait longer than this fails and is counted,
                // instead of holding the input.
                if let Err(e) = s.set_write_timeout(WRITE_WAIT) {
                    tracing::debug!(error = %e, "output socket: write timeout not set");
                }
                tracing::info!(interface = %self.ifname, "output interface open");
                self.counters.opens += 1;
                self.backoff.reset();
                self.retry_at = None;
                self.sock = Some(s);
                true
            }
            Err(e) => {
                if (self.counters.dropped_cycles + 1).is_power_of_two() {
                    tracing::warn!(interface = %self.ifname, error = %e, dropped_cycles = self.counters.dropped_cycles + 1, "cannot open the output interface");
                }
                self.retry_at = Some(Instant::now() + self.backoff.next().min(OUTPUT_RETRY_MAX));
                false
            }
        }
    }
}

fn write_cycle(sock: &socketcan::CanFdSocket, frames: &[CanFrame; NAV_FRAMES]) -> io::Result<()> {
    for f in frames {
        if let Some(sf) = socket::to_socket_frame(f) {
            sock.write_frame(&sf)
                .map_err(|e| socket::explain_write_error(e, f))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_its_cap_and_resets() {
        let mut b = Backoff::new((10, 35));
        let got: Vec<u128> = (0..4).map(|_| b.next().as_millis()).collect();
        assert_eq!(got, vec![10, 20, 35, 35]);
        b.reset();
        assert_eq!(b.next().as_millis(), 10);
        // A zero start would never grow: it is taken as 1 ms.
        let mut z = Backoff::new((0, 0));
        assert_eq!(z.next().as_millis(), 1);
    }

    #[test]
    fn a_missing_input_interface_is_quiet_within_the_wait_and_counted_as_never_opened() {
        let mut input = SocketIn::new(
            "rinsw-none0",
            &[(0x100, false)],
            (5, 5),
            Duration::from_millis(20),
        );
        // Each read gives up after one wait: the caller keeps control.
        for _ in 0..5 {
            assert!(matches!(input.read(), Read::Quiet));
        }
        let c = input.finish();
        assert_eq!((c.opens, c.lost, c.kernel_drops), (0, 0, 0));
    }

    #[test]
    fn a_missing_output_interface_drops_cycles_without_waiting() {
        let mut out = SocketOut::new("rinsw-none0", (1000, 1000));
        let cycle = [CanFrame::new(0x200, false, &[0; 8]).expect("frame"); NAV_FRAMES];
        for _ in 0..3 {
            assert!(!out.send(&cycle));
        }
        let c = out.counters();
        assert_eq!((c.opens, c.dropped_cycles, c.write_errors), (0, 3, 0));
    }
}
