//! SocketCAN: the one module of `can` that talks to the kernel.
//!
//! - conversion between [`CanFrame`] and socketcan's frames;
//! - kernel ID filters, the socket's receive-queue drop counter and receive buffer size;
//! - [`play`]: send logged frames onto an interface with their original timing (`rinsw play`,
//!   the vcan tests, `rinsw bench-latency`);
//! - [`capture`]: collect frames of given IDs with the kernel's receive time stamps, surviving
//!   an interface that disappears and comes back.
//!
//! The daemon's socket ends (`daemon::ports`) use the conversions, filters and drop counter from
//! here.
//!
//! Every socket is a CAN FD socket (`CanFdSocket`, `CAN_RAW_FD_FRAMES` on), as candump opens
//! them: it receives classical and FD frames alike and sends each as what it is. FD frames need
//! an interface that carries them (vcan does by default; a real controller needs
//! `ip link set can0 type can ... fd on`); classical traffic is unchanged.

use super::log::{LogRecord, Pace};
use super::{CanFrame, FdFlags};
use socketcan::{
    CanAnyFrame, CanFdFrame, CanFilter, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions,
    StandardId,
};
use std::io;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// `SO_MEMINFO` (Linux ≥ 4.6; 55 in the generic and x86/arm socket headers): the socket's memory
/// counters, whose `SK_MEMINFO_DROPS` entry is the receive-queue overflow count that `candump`
/// reports through `SO_RXQ_OVFL`.
const SO_MEMINFO: libc::c_int = 55;

/// Our frame as a socketcan frame (classical or FD); `None` for an identifier that does not fit
/// its format.
pub fn to_socket_frame(f: &CanFrame) -> Option<CanAnyFrame> {
    let id: Id = if f.extended {
        ExtendedId::new(f.id)?.into()
    } else {
        StandardId::new(u16::try_from(f.id).ok()?)?.into()
    };
    match f.fd {
        None => socketcan::CanFrame::new(id, f.payload()).map(CanAnyFrame::from),
        Some(fl) => {
            let mut flags = socketcan::id::FdFlags::empty();
            flags.set(socketcan::id::FdFlags::BRS, fl.brs);
            flags.set(socketcan::id::FdFlags::ESI, fl.esi);
            CanFdFrame::with_flags(id, f.payload(), flags).map(CanAnyFrame::Fd)
        }
    }
}

/// A received data frame (classical or FD) as ours; `None` for remote and error frames.
pub fn from_socket_frame(f: &CanAnyFrame) -> Option<CanFrame> {
    let id_of = |id: Id| match id {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    };
    match f {
        CanAnyFrame::Normal(d) => {
            let (id, ext) = id_of(d.id());
            CanFrame::new(id, ext, d.data())
        }
        CanAnyFrame::Fd(d) => {
            let (id, ext) = id_of(d.id());
            let flags = FdFlags {
                brs: d.is_brs(),
                esi: d.is_esi(),
            };
            CanFrame::new_fd(id, ext, d.data(), flags)
        }
        CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => None,
    }
}

/// Kernel filters that pass exactly these identifiers (standard and extended kept apart).
pub fn filters_for(ids: &[(u32, bool)]) -> Vec<CanFilter> {
    const EFF: u32 = 0x8000_0000;
    ids.iter()
        .map(|&(id, ext)| {
            if ext {
                CanFilter::new(id | EFF, super::EXTENDED_ID_MASK | EFF)
            } else {
                CanFilter::new(id, super::STANDARD_ID_MAX | EFF)
            }
        })
        .collect()
}

/// Frames the kernel dropped for this socket because its receive queue was full.
pub fn socket_drops(s: &impl SocketOptions) -> io::Result<u64> {
    // sk_meminfo is SK_MEMINFO_VARS (9) u32s; DROPS is the last.
    let mut buf = [0u8; 9 * 4];
    let n = s.get_socket_option_bytes(libc::SOL_SOCKET, SO_MEMINFO, &mut buf)?;
    let at = libc::SK_MEMINFO_DROPS as usize * 4;
    if n < at + 4 {
        return Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "SO_MEMINFO without a drop counter",
        ));
    }
    Ok(u64::from(u32::from_ne_bytes([
        buf[at],
        buf[at + 1],
        buf[at + 2],
        buf[at + 3],
    ])))
}

/// Ask for a receive buffer of `bytes` (the kernel caps it at net.core.rmem_max).
pub fn set_receive_buffer(s: &impl SocketOptions, bytes: usize) -> io::Result<()> {
    let v = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    s.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, v)
}

/// Whether a network interface of this name exists now.
pub fn interface_present(name: &str) -> bool {
    !name.is_empty()
        && !name.contains('/')
        && std::path::Path::new("/sys/class/net").join(name).exists()
}

/// Seconds since the Unix epoch of a system time (0 before it).
pub fn unix_seconds(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// What [`play`] sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PlayStats {
    pub sent: u64,
    /// Writes retried because the interface's transmit queue was full (ENOBUFS).
    pub retries: u64,
    /// Records with an identifier that cannot be sent (never from a well-formed log).
    pub unsendable: u64,
    /// CAN FD frames the interface refused (EINVAL: it carries classical CAN only); skipped,
    /// the classical frames around them are still sent.
    pub fd_refused: u64,
    /// Largest lateness behind the log's timing, s (`Pace::Original`).
    pub max_late_s: f64,
}

/// [`play`] stopped on a socket error after sending `stats.sent` frames.
#[derive(Debug, thiserror::Error)]
#[error("after {} frames: {source}", stats.sent)]
pub struct PlayError {
    pub stats: PlayStats,
    #[source]
    pub source: io::Error,
}

/// Send `records` on `sock` in order, with their logged timing (`Original`, relative to the first
/// record) or back to back (`Fast`), until done or `stop` is set. A full transmit queue is waited
/// out (real CAN controllers return ENOBUFS when the bus is saturated); any other error stops.
pub fn play(
    sock: &socketcan::CanFdSocket,
    records: &[LogRecord],
    pace: Pace,
    stop: &AtomicBool,
) -> Result<PlayStats, PlayError> {
    let mut stats = PlayStats::default();
    let start = Instant::now();
    let t0 = records.first().map_or(0, |r| r.t_us);
    for r in records {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if pace == Pace::Original {
            let due = Duration::from_micros(r.t_us.saturating_sub(t0));
            match due.checked_sub(start.elapsed()) {
                Some(wait) => std::thread::sleep(wait),
                None => {
                    stats.max_late_s = stats.max_late_s.max((start.elapsed() - due).as_secs_f64())
                }
            }
        }
        let Some(frame) = to_socket_frame(&r.frame) else {
            stats.unsendable += 1;
            continue;
        };
        let sent = loop {
            match sock.write_frame(&frame) {
                Ok(()) => break true,
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS) => {
                    stats.retries += 1;
                    std::thread::sleep(Duration::from_micros(200));
                }
                // A mixed FD log on a classical interface: skip the FD frames, send the rest.
                Err(e) if fd_refused(&e, &r.frame) => {
                    stats.fd_refused += 1;
                    break false;
                }
                Err(e) => {
                    return Err(PlayError {
                        stats,
                        source: explain_write_error(e, &r.frame),
                    })
                }
            }
        };
        if sent {
            stats.sent += 1;
        }
    }
    Ok(stats)
}

/// The kernel refuses an FD frame with EINVAL on an interface whose MTU is classical CAN's.
fn fd_refused(e: &io::Error, frame: &CanFrame) -> bool {
    frame.fd.is_some() && e.raw_os_error() == Some(libc::EINVAL)
}

/// A write error with its likely cause (see [`fd_refused`]).
pub fn explain_write_error(e: io::Error, frame: &CanFrame) -> io::Error {
    if fd_refused(&e, frame) {
        io::Error::new(
            e.kind(),
            format!(
                "{e}: a CAN FD frame ({} bytes, ID {}) and an interface that does not carry CAN FD \
                 (vcan: `ip link set DEV mtu 72`; a controller: `ip link set DEV type can ... fd on`)",
                frame.len,
                frame.id_hex()
            ),
        )
    } else {
        e
    }
}

/// What [`capture`] collected.
#[derive(Debug, Clone, Default)]
pub struct Capture {
    /// (kernel receive time, s since the Unix epoch; frame), in arrival order.
    pub frames: Vec<(f64, CanFrame)>,
    /// Frames the kernel dropped for the capture socket (summed over reopenings).
    pub drops: u64,
    /// Times the socket was (re)opened.
    pub opens: u64,
}

/// A bare echo on `ifname`, the floor of any CAN-in → CAN-out path on this interface and
/// machine: every frame with identifier `trigger` is answered at once, from one blocking socket
/// in the calling thread, by `burst` frames of identifier `answer` (extended) with its payload,
/// until `stop`. The frames of the other identifiers of `reads` are read and not answered (a
/// gateway reads every frame of its input, not only the one that completes a sample).
pub fn echo(
    ifname: &str,
    trigger: (u32, bool),
    reads: &[(u32, bool)],
    answer: u32,
    burst: usize,
    stop: &AtomicBool,
) -> io::Result<()> {
    let sock = socketcan::CanFdSocket::open(ifname)?;
    let mut ids = reads.to_vec();
    ids.push(trigger);
    sock.set_filters(&filters_for(&ids))?;
    sock.set_read_timeout(Duration::from_millis(50))?;
    while !stop.load(Ordering::Relaxed) {
        let f = match sock.read_frame() {
            Ok(f) => f,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(e) => return Err(e),
        };
        let Some(reply) = from_socket_frame(&f)
            .filter(|f| (f.id, f.extended) == trigger)
            .and_then(|f| CanFrame::new(answer, true, &f.payload()[..f.payload().len().min(8)]))
            .and_then(|r| to_socket_frame(&r))
        else {
            continue;
        };
        for _ in 0..burst {
            sock.write_frame(&reply)?;
        }
    }
    Ok(())
}

/// Receive buffer of capture sockets: several seconds of a busy bus.
const CAPTURE_RCVBUF: usize = 4 << 20;

/// Collect the frames with these identifiers (all frames when `ids` is empty) from `ifname`
/// until `stop` is set, counting them in `seen` as they come. A missing interface, or one deleted
/// while capturing, is reopened every 20 ms; the time stamps are the kernel's receive times.
pub fn capture(ifname: &str, ids: &[(u32, bool)], stop: &AtomicBool, seen: &AtomicU64) -> Capture {
    let mut cap = Capture::default();
    while !stop.load(Ordering::Relaxed) {
        let Ok(sock) = socketcan::CanFdSocket::open(ifname) else {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        };
        cap.opens += 1;
        if !ids.is_empty() {
            let _ = sock.set_filters(&filters_for(ids));
        }
        let _ = set_receive_buffer(&sock, CAPTURE_RCVBUF);
        let stamped = sock.set_recv_timestamp(true).is_ok();
        let _ = sock.set_read_timeout(Duration::from_millis(50));
        loop {
            if stop.load(Ordering::Relaxed) {
                // What is still queued was received before the stop: take it.
                let _ = sock.set_nonblocking(true);
                while let Ok((f, t)) = read_stamped(&sock, stamped) {
                    push(&mut cap, f, t, seen);
                }
                break;
            }
            match read_stamped(&sock, stamped) {
                Ok((f, t)) => push(&mut cap, f, t, seen),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => break,
            }
        }
        cap.drops += socket_drops(&sock).unwrap_or(0);
    }
    cap
}

fn read_stamped(sock: &socketcan::CanFdSocket, stamped: bool) -> io::Result<(CanAnyFrame, f64)> {
    if stamped {
        let (f, t) = sock.read_frame_with_timestamp()?;
        Ok((f, unix_seconds(t)))
    } else {
        let f = sock.read_frame()?;
        Ok((f, unix_seconds(SystemTime::now())))
    }
}

fn push(cap: &mut Capture, f: CanAnyFrame, t: f64, seen: &AtomicU64) {
    if let Some(frame) = from_socket_frame(&f) {
        cap.frames.push((t, frame));
        seen.fetch_add(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        for f in [
            CanFrame::new(0x032, false, &[1, 2, 3, 4, 5, 6, 7, 8]).expect("frame"),
            CanFrame::new(0x7FF, false, &[]).expect("frame"),
            CanFrame::new(0x18FE_F100, true, &[9, 9, 9]).expect("frame"),
            CanFrame::new(0x18FE_F100, true, &[9; 8]).expect("frame"),
            CanFrame::new_fd(0x123, false, &[5; 8], FdFlags::default()).expect("frame"),
            CanFrame::new_fd(
                0x7FF,
                false,
                &[1; 12],
                FdFlags {
                    brs: true,
                    esi: false,
                },
            )
            .expect("frame"),
            CanFrame::new_fd(
                0x1FFF_FFFF,
                true,
                &[2; 64],
                FdFlags {
                    brs: true,
                    esi: true,
                },
            )
            .expect("frame"),
        ] {
            let s = to_socket_frame(&f).expect("sendable");
            assert_eq!(from_socket_frame(&s), Some(f));
        }
    }

    #[test]
    fn an_fd_frame_refused_by_a_classical_interface_is_explained() {
        let einval = || io::Error::from_raw_os_error(libc::EINVAL);
        let fd = CanFrame::new_fd(0x610, false, &[0; 32], FdFlags::default()).expect("frame");
        let e = explain_write_error(einval(), &fd);
        assert!(e.to_string().contains("does not carry CAN FD"), "{e}");
        assert!(e.to_string().contains("32 bytes, ID 0x610"), "{e}");
        let classic = CanFrame::new(0x610, false, &[0; 8]).expect("frame");
        let e = explain_write_error(einval(), &classic);
        assert!(!e.to_string().contains("CAN FD"), "{e}");
        let e = explain_write_error(io::Error::from_raw_os_error(libc::ENETDOWN), &fd);
        assert!(!e.to_string().contains("CAN FD"), "{e}");
    }

    #[test]
    fn filters_separate_standard_and_extended() {
        let f = filters_for(&[(0x032, false), (0x032, true)]);
        assert_eq!(f.len(), 2);
        let raw = |c: &CanFilter| -> (u32, u32) {
            let r: &libc::can_filter = c.as_ref();
            (r.can_id, r.can_mask)
        };
        assert_eq!(raw(&f[0]), (0x032, 0x8000_07FF));
        assert_eq!(raw(&f[1]), (0x8000_0032, 0x9FFF_FFFF));
    }

    #[test]
    fn odd_interface_names_are_absent() {
        assert!(!interface_present(""));
        assert!(!interface_present("../etc"));
        assert!(!interface_present("rinsw-no-such-if"));
        assert!(interface_present("lo") || !std::path::Path::new("/sys/class/net/lo").exists());
    }
}
