//! `rinsw run`: the real-time shell around the pure [`Gateway`].
//!
//! Three threads joined by bounded channels, so a slow stage back-pressures the one before it
//! and no frame is dropped inside the daemon:
//! - a reader: SocketCAN (tokio, kernel filters for the input IDs, reopened with backoff when
//!   the interface is missing or goes down) or a candump log (original timing or as fast as
//!   possible);
//! - the pipeline thread (never a tokio worker): [`Gateway::on_frame`], the systemd watchdog
//!   pings, READY after the first sample, a snapshot of the state every `state_period_s`;
//! - a writer: SocketCAN or a candump log;
//! - the state file's writer ([`StateWriter`]), so the pipeline thread never waits on the
//!   disk (an atomic write has two fsyncs).
//!
//! SIGTERM / SIGINT stop the reader; the pipeline drains what was received, writes the state
//! file and the final counters, and everything exits cleanly. A log replayed with `--pace fast`
//! gives the same output frames as the live loop would, and the same trajectory as
//! `rinsw replay` (a test checks it).

use super::gateway::{Gateway, Step};
use super::state_writer::StateWriter;
use super::{notify, state};
use crate::can::codec::assembler::ImuAssembler;
use crate::can::codec::nav::{NavEncoder, NAV_FRAMES};
use crate::can::dbc::Database;
use crate::can::log::{write_record, Iface, LogReader, LogRecord, Policy};
use crate::can::socket;
use crate::can::CanFrame;
use crate::config::Config;
use crate::pipeline::{InitMode, InitPose};
use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Frames waiting between two stages (about 4 s of a 100 Hz IMU's three messages).
const QUEUE: usize = 1024;

/// Where frames come from and go to.
#[derive(Debug, Clone, PartialEq)]
pub enum Endpoint {
    Socket(String),
    Log(PathBuf),
}

pub use crate::can::log::Pace;

/// What a run did, printed at the end and logged.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    pub gateway: super::gateway::GatewayCounters,
    pub assembler: crate::can::codec::assembler::AssemblerCounters,
    pub pipeline: crate::output::Counters,
    /// Socket input (zero for a log).
    pub input: InputCounters,
    /// Socket output (zero for a log).
    pub output: OutputCounters,
    pub warm_start: bool,
    /// State files written.
    pub state_writes: u64,
    /// Snapshots replaced by a newer one while the disk was busy (only the latest is kept).
    pub state_superseded: u64,
    /// State files that could not be written (each logged).
    pub state_write_failures: u64,
    /// Peak resident memory of the process (VmHWM), kB; 0 where /proc is absent.
    pub peak_rss_kb: u64,
}

enum In {
    Frame(CanFrame, f64),
}

/// Build the gateway from the configuration, warm-started from the state file if there is one.
pub fn build_gateway(cfg: &Config) -> Result<(Gateway, bool)> {
    let db_in = Database::load_or_builtin(cfg.daemon.input_dbc.as_deref())?;
    log_warnings(&db_in);
    let db_out = Database::load_or_builtin(cfg.daemon.output_dbc.as_deref())?;
    log_warnings(&db_out);
    let assembler = ImuAssembler::new(&db_in, &cfg.can, cfg.pipeline.limits.range())?;
    let encoder = NavEncoder::new(&db_out, cfg.can_output)?;
    let mut reference = None;
    let (init, warm) = match state::load(&cfg.daemon.state_file) {
        Ok(Some(s)) => {
            tracing::info!(
                file = %cfg.daemon.state_file.display(),
                t = s.t,
                at_rest_reference = s.rest_reference.is_some(),
                "warm start from the state file"
            );
            reference = s.rest_reference;
            (
                InitMode::Resume(Box::new(s.to_nav(&cfg.pipeline.filter)), s.t),
                true,
            )
        }
        Ok(None) => (
            InitMode::Stop(InitPose::Fixed {
                yaw: 0.0,
                position: Vector3::zeros(),
            }),
            false,
        ),
        Err(e) => {
            tracing::warn!(error = %e, "state file unusable: cold start (initialising on the first stop)");
            (
                InitMode::Stop(InitPose::Fixed {
                    yaw: 0.0,
                    position: Vector3::zeros(),
                }),
                false,
            )
        }
    };
    let mut pipeline = cfg.pipeline(init)?;
    if let Some(r) = reference {
        pipeline = pipeline.with_reference(r);
    }
    Ok((
        Gateway::new(
            assembler,
            pipeline,
            encoder,
            cfg.daemon.output_every_n_samples as u64,
        ),
        warm,
    ))
}

/// What loading a DBC left out, in the log.
fn log_warnings(db: &Database) {
    for w in &db.warnings {
        tracing::warn!(dbc = %db.source, "{w}");
    }
}

/// Run until the input ends (logs) or a signal arrives (sockets).
pub fn run(cfg: &Config, input: Endpoint, output: Endpoint, pace: Pace) -> Result<Summary> {
    let (mut gateway, warm) = build_gateway(cfg)?;
    let realtime = cfg.daemon.realtime.clone();
    match realtime.apply_to_process() {
        Ok(()) if realtime.lock_memory => tracing::info!("real-time: memory locked (mlockall)"),
        Ok(()) => {}
        Err(e) => tracing::warn!("real-time: {e}; going on without it"),
    }
    // (First of the threads: a failure to start it leaves none of the others running.)
    let states = StateWriter::spawn(cfg.daemon.state_file.clone())?;
    let stop = Arc::new(AtomicBool::new(false));
    install_signal_handlers(&stop)?;
    let (in_tx, in_rx) = sync_channel::<In>(QUEUE);
    let (out_tx, out_rx) = sync_channel::<(f64, [CanFrame; NAV_FRAMES])>(QUEUE);

    let ids = gateway.input_ids();
    let reader = {
        let stop = stop.clone();
        let retry = (cfg.daemon.retry_initial_ms, cfg.daemon.retry_max_ms);
        let input = input.clone();
        let realtime = realtime.clone();
        std::thread::Builder::new()
            .name("rinsw-reader".into())
            .spawn(move || {
                let _ = realtime.apply_and_log("rinsw-reader");
                match input {
                    Endpoint::Log(p) => {
                        read_log(&p, pace, &in_tx, &stop).map(|()| InputCounters::default())
                    }
                    Endpoint::Socket(ifname) => read_socket(&ifname, &ids, retry, &in_tx, &stop),
                }
            })?
    };
    let writer = {
        let stop = stop.clone();
        let retry = (cfg.daemon.retry_initial_ms, cfg.daemon.retry_max_ms);
        let realtime = realtime.clone();
        std::thread::Builder::new()
            .name("rinsw-writer".into())
            .spawn(move || {
                let _ = realtime.apply_and_log("rinsw-writer");
                match output {
                    Endpoint::Log(p) => write_log(&p, out_rx).map(|()| OutputCounters::default()),
                    Endpoint::Socket(ifname) => write_socket(&ifname, retry, out_rx, &stop),
                }
            })?
    };

    let mut summary = Summary {
        warm_start: warm,
        ..Summary::default()
    };
    // The pipeline runs on this thread, last to take the settings: the threads started
    // above (state writer, signals) keep the normal scheduler.
    let saved = realtime.apply_and_log("rinsw-pipeline");
    pipeline_loop(&mut gateway, cfg, &in_rx, &out_tx, &states);
    if let Some(s) = saved {
        s.restore();
    }
    // Hang up both ways: a reader blocked on a full queue (the pipeline stopped early) gets an
    // error instead of waiting forever, and the writer sees the end of its input.
    drop(in_rx);
    drop(out_tx);
    let read = reader
        .join()
        .map_err(|_| anyhow::anyhow!("reader thread panicked"))?;
    let written = writer
        .join()
        .map_err(|_| anyhow::anyhow!("writer thread panicked"))?;
    let writes = states.finish(snapshot(&gateway));
    summary.state_writes = writes.written;
    summary.state_superseded = writes.superseded;
    summary.state_write_failures = writes.failed;
    if gateway.last_running().is_none() {
        let p = gateway.pipeline();
        tracing::warn!(
            samples = gateway.counters().samples,
            "the filter never initialised: {}",
            p.stop_search().describe(&p.config().init)
        );
    }
    let _ = notify::stopping();
    summary.gateway = *gateway.counters();
    summary.assembler = *gateway.assembler_counters();
    summary.pipeline = *gateway.pipeline_counters();
    summary.peak_rss_kb = peak_rss_kb();
    summary.input = read?;
    summary.output = written?;
    Ok(summary)
}

fn pipeline_loop(
    gateway: &mut Gateway,
    cfg: &Config,
    rx: &Receiver<In>,
    tx: &SyncSender<(f64, [CanFrame; NAV_FRAMES])>,
    states: &StateWriter,
) {
    let ping = notify::watchdog_ping_period().filter(|_| cfg.daemon.watchdog);
    let mut last_ping = Instant::now();
    let mut last_state = Instant::now();
    let state_period = Duration::from_secs_f64(cfg.daemon.state_period_s.max(0.1));
    let mut ready = false;
    let mut running = false;
    // Sample time of the last "still waiting for a stop" message.
    let mut last_wait_note: Option<f64> = None;
    let mut refused_seen = (0, 0);
    let tick = ping
        .unwrap_or(Duration::from_millis(500))
        .min(Duration::from_millis(500));
    loop {
        // Ping the watchdog even while the bus is quiet: a stuck pipeline stops pinging, an idle
        // one does not.
        if let Some(p) = ping {
            if last_ping.elapsed() >= p {
                let _ = notify::watchdog();
                last_ping = Instant::now();
            }
        }
        let msg = match rx.recv_timeout(tick) {
            Ok(m) => m,
            // The reader stops on the signal flag and hangs up: we drain until then.
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let In::Frame(frame, t_rx) = msg;
        match gateway.on_frame(&frame, t_rx) {
            Step::Sample { send } => {
                if !ready {
                    let _ = notify::ready();
                    tracing::info!("first sample processed: READY");
                    ready = true;
                }
                note_initialisation(gateway, &mut running, &mut last_wait_note);
                note_refused_stop(gateway, &mut refused_seen);
                if send {
                    // Stamped with the receive time of the frame that completed the sample.
                    if tx.send((t_rx, *gateway.frames())).is_err() {
                        tracing::error!("output stage gone: stopping");
                        break;
                    }
                }
            }
            Step::Refused => {
                let c = gateway.pipeline_counters();
                tracing::debug!(
                    rejected_time = c.rejected_time,
                    rejected_nonfinite = c.rejected_nonfinite,
                    rejected_range = c.rejected_range,
                    "sample refused"
                );
            }
            Step::Nothing => {}
        }
        if last_state.elapsed() >= state_period {
            if let Some(s) = snapshot(gateway) {
                states.offer(s);
            }
            last_state = Instant::now();
        }
    }
}

/// Log when the filter starts (on which stop, with what at-rest reference) and, while it
/// waits, once a minute of sample time what the search for a stop has found.
fn note_initialisation(gateway: &Gateway, running: &mut bool, last_note: &mut Option<f64>) {
    let (Some(out), p) = (gateway.last_output(), gateway.pipeline()) else {
        return;
    };
    let now_running = out.status == crate::output::Status::Running;
    if now_running && !*running {
        match (p.alignment(), p.reference()) {
            (Some(al), Some(r)) => tracing::info!(
                t = al.t_end,
                stop_s = al.duration_s,
                gyro_spread = r.gyro_spread(),
                acc_spread = r.acc_spread(),
                "initialised on a stop; its at-rest signature is the vehicle's reference"
            ),
            _ => tracing::info!(t = out.t, "running from the saved state"),
        }
    }
    *running = now_running;
    if !now_running && last_note.is_none_or(|t| out.t - t >= 60.0) {
        if last_note.is_some() {
            tracing::info!(
                t = out.t,
                "waiting for a stop: {}",
                p.stop_search().describe(&p.config().init)
            );
        }
        *last_note = Some(out.t);
    }
}

/// Say when the pipeline refuses a stop the detector flagged (its speed refutes it), or holds
/// one back because this IMU has not been seen at rest yet.
fn note_refused_stop(gateway: &Gateway, seen: &mut (u64, u64)) {
    let c = gateway.pipeline_counters();
    let t = || gateway.last_output().map_or(f64::NAN, |o| o.t);
    if c.stops_refused > seen.0 {
        tracing::warn!(
            t = t(),
            refused = c.stops_refused,
            "the detector flagged a stop that the filter's speed refutes: held back until it is believable"
        );
    }
    if c.stops_before_rest > seen.1 {
        tracing::info!(
            t = t(),
            held = c.stops_before_rest,
            "the detector called a stop before the static test has seen this IMU at rest: held back until it has"
        );
    }
    *seen = (c.stops_refused, c.stops_before_rest);
}

/// The state to save: the last running one, with the at-rest reference (none before the
/// filter ran).
fn snapshot(gateway: &Gateway) -> Option<state::State> {
    let (Some(out), Some(f)) = (gateway.last_running(), gateway.pipeline().filter()) else {
        return None;
    };
    Some(
        state::State::new(&out.state, &f.p, out.t, state::unix_ms_now())
            .with_reference(gateway.pipeline().reference().copied()),
    )
}

fn read_log(path: &Path, pace: Pace, tx: &SyncSender<In>, stop: &AtomicBool) -> Result<()> {
    let mut r = LogReader::open(path, Policy::Skip)
        .with_context(|| format!("opening {}", path.display()))?;
    let start = Instant::now();
    let mut t0 = None;
    while let Some(rec) = r.next_record()? {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let t = rec.t();
        if pace == Pace::Original {
            let first = *t0.get_or_insert(t);
            let due = Duration::from_secs_f64((t - first).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        if tx.send(In::Frame(rec.frame, t)).is_err() {
            break;
        }
    }
    if r.skipped.total() > 0 {
        tracing::warn!(skipped = r.skipped.total(), "malformed log lines skipped");
    }
    Ok(())
}

fn write_log(path: &Path, rx: Receiver<(f64, [CanFrame; NAV_FRAMES])>) -> Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    let iface = Iface::new("can0").ok_or_else(|| anyhow::anyhow!("interface name"))?;
    for (t, frames) in rx {
        let t_us = (t * 1e6).round().max(0.0) as u64;
        for frame in frames {
            write_record(&mut w, &LogRecord { t_us, iface, frame })?;
        }
    }
    w.flush()?;
    Ok(())
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?)
}

/// Exponential backoff between `initial` and `max` ms.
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

fn read_socket(
    ifname: &str,
    ids: &[(u32, bool)],
    retry: (u64, u64),
    tx: &SyncSender<In>,
    stop: &AtomicBool,
) -> Result<InputCounters> {
    use socketcan::SocketOptions;
    let rt = runtime()?;
    let mut backoff = Backoff::new(retry);
    let mut counters = InputCounters::default();
    rt.block_on(async {
        while !stop.load(Ordering::Relaxed) {
            let sock = match socketcan::tokio::CanFdSocket::open(ifname) {
                Ok(s) => s,
                Err(e) => {
                    let wait = backoff.next();
                    tracing::warn!(interface = ifname, error = %e, retry_in_ms = wait.as_millis() as u64, "cannot open the input interface");
                    tokio::time::sleep(wait).await;
                    continue;
                }
            };
            counters.opens += 1;
            if let Err(e) = sock.set_filters(&socket::filters_for(ids)) {
                tracing::warn!(error = %e, "kernel filters not set: filtering in the daemon");
            }
            let stamped = sock.set_recv_timestamp(true).is_ok();
            tracing::info!(interface = ifname, "input interface open");
            backoff.reset();
            let end = read_frames(&sock, stamped, tx, stop).await;
            counters.kernel_drops += socket::socket_drops(&sock).unwrap_or(0);
            match end {
                ReadEnd::Stop => break,
                ReadEnd::Lost(e) => {
                    counters.lost += 1;
                    tracing::warn!(interface = ifname, error = %e, "input interface lost: reopening");
                }
            }
        }
        Ok(counters)
    })
}

enum ReadEnd {
    Stop,
    Lost(std::io::Error),
}

/// Forward frames with their kernel receive time until a stop or a socket error.
async fn read_frames(
    sock: &socketcan::tokio::CanFdSocket,
    stamped: bool,
    tx: &SyncSender<In>,
    stop: &AtomicBool,
) -> ReadEnd {
    loop {
        let read = if stamped {
            tokio::time::timeout(Duration::from_millis(200), sock.read_frame_with_timestamp())
                .await
                .map(|r| r.map(|(f, t)| (f, socket::unix_seconds(t))))
        } else {
            tokio::time::timeout(Duration::from_millis(200), sock.read_frame())
                .await
                .map(|r| r.map(|f| (f, socket::unix_seconds(std::time::SystemTime::now()))))
        };
        if stop.load(Ordering::Relaxed) {
            return ReadEnd::Stop;
        }
        match read {
            // Quiet for 200 ms: a deleted or downed interface only sets the socket's error
            // (POLLERR), which does not wake a reader waiting for data, so look for it.
            Err(_) => {
                if let Some(e) = pending_error(sock) {
                    return ReadEnd::Lost(e);
                }
            }
            Ok(Ok((f, t))) => {
                if let Some(frame) = socket::from_socket_frame(&f) {
                    if tx.send(In::Frame(frame, t)).is_err() {
                        return ReadEnd::Stop;
                    }
                }
            }
            Ok(Err(e)) => return ReadEnd::Lost(e),
        }
    }
}

/// The error the kernel left on the socket (SO_ERROR), taking it.
fn pending_error(sock: &socketcan::tokio::CanFdSocket) -> Option<std::io::Error> {
    use socketcan::SocketOptions;
    match sock.get_socket_option_int(libc::SOL_SOCKET, libc::SO_ERROR) {
        Ok(0) => None,
        Ok(code) => Some(std::io::Error::from_raw_os_error(code)),
        Err(e) => Some(e),
    }
}

fn write_socket(
    ifname: &str,
    retry: (u64, u64),
    rx: Receiver<(f64, [CanFrame; NAV_FRAMES])>,
    stop: &AtomicBool,
) -> Result<OutputCounters> {
    // A plain blocking socket: this thread only writes, one cycle at a time.
    use socketcan::Socket;
    let mut backoff = Backoff::new(retry);
    let mut sock: Option<socketcan::CanFdSocket> = None;
    let mut counters = OutputCounters::default();
    for (_, frames) in rx {
        // A write that fails (the interface was deleted or went down) is retried once on a
        // fresh socket, so an interface that is already back loses no cycle.
        let mut sent = false;
        for _attempt in 0..2 {
            if sock.is_none() {
                match socketcan::CanFdSocket::open(ifname) {
                    Ok(s) => {
                        tracing::info!(interface = ifname, "output interface open");
                        counters.opens += 1;
                        backoff.reset();
                        sock = Some(s);
                    }
                    Err(e) => {
                        if (counters.dropped_cycles + 1).is_power_of_two() {
                            tracing::warn!(interface = ifname, error = %e, dropped_cycles = counters.dropped_cycles + 1, "cannot open the output interface");
                        }
                        break;
                    }
                }
            }
            let Some(s) = &sock else { break };
            match write_cycle(s, &frames) {
                Ok(()) => {
                    sent = true;
                    break;
                }
                Err(e) => {
                    tracing::warn!(interface = ifname, error = %e, "output write failed: reopening");
                    counters.write_errors += 1;
                    sock = None;
                }
            }
        }
        if !sent {
            counters.dropped_cycles += 1;
            if sock.is_none() && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(backoff.next().min(Duration::from_millis(50)));
            }
        }
    }
    Ok(counters)
}

fn write_cycle(
    sock: &socketcan::CanFdSocket,
    frames: &[CanFrame; NAV_FRAMES],
) -> std::io::Result<()> {
    use socketcan::Socket;
    for f in frames {
        if let Some(sf) = socket::to_socket_frame(f) {
            sock.write_frame(&sf)
                .map_err(|e| socket::explain_write_error(e, f))?;
        }
    }
    Ok(())
}

/// Set `stop` on SIGTERM or SIGINT (logged), from a thread of its own.
pub fn install_signal_handlers(stop: &Arc<AtomicBool>) -> Result<()> {
    let stop = stop.clone();
    std::thread::Builder::new()
        .name("rinsw-signals".into())
        .spawn(move || {
            let Ok(rt) = runtime() else { return };
            rt.block_on(async {
                use tokio::signal::unix::{signal, SignalKind};
                let (Ok(mut term), Ok(mut int)) = (
                    signal(SignalKind::terminate()),
                    signal(SignalKind::interrupt()),
                ) else {
                    return;
                };
                tokio::select! {
                    _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
                    _ = int.recv() => tracing::info!("SIGINT: shutting down"),
                }
                stop.store(true, Ordering::Relaxed);
            });
        })?;
    Ok(())
}

/// VmHWM of /proc/self/status, kB.
fn peak_rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}
