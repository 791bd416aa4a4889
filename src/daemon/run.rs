//! `rinsw run`: the real-time shell around the pure [`Gateway`].
//!
//! **Socket to socket** (the vehicle): one thread reads a frame from a blocking socket, steps
//! the gateway and writes the answer on the output socket, with no queue and no other thread
//! between a frame in and its answer out ([`ports`](super::ports)). The kernel's receive queue
//! of the input socket (1 MiB asked for, what it drops is counted) holds the input while the
//! pipeline is busy. The same thread pings the systemd watchdog, says READY after the first
//! sample and offers a snapshot of the state every `state_period_s` to the state file's writer
//! ([`StateWriter`]), so it never waits on the disk (an atomic write has two fsyncs).
//!
//! **A candump log at either end** (offline, tests): a reader and a writer thread joined to the
//! pipeline thread by bounded channels, so a slow stage back-pressures the one before it and no
//! frame is dropped inside the daemon; a log is read with its original timing or as fast as
//! possible.
//!
//! SIGTERM / SIGINT stop the reading; the pipeline takes what was already received (the
//! channel, or the kernel's queue), writes the state file and the final counters, and
//! everything exits cleanly. A log replayed with `--pace fast` gives the same output frames as
//! the live loop would, and the same trajectory as `rinsw replay` (a test checks it).

use super::gateway::{Gateway, Step};
pub use super::ports::{InputCounters, OutputCounters};
use super::ports::{Read, SocketIn, SocketOut};
use super::state_writer::StateWriter;
use super::{notify, state};
use crate::can::codec::assembler::ImuAssembler;
use crate::can::codec::nav::{NavEncoder, NAV_FRAMES};
use crate::can::dbc::Database;
use crate::can::log::{write_record, Iface, LogReader, LogRecord, Policy};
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
    let mut summary = Summary {
        warm_start: warm,
        ..Summary::default()
    };
    let retry = (cfg.daemon.retry_initial_ms, cfg.daemon.retry_max_ms);
    let mut shell = Shell::new(cfg, &states);
    let ends = match (input, output) {
        (Endpoint::Socket(i), Endpoint::Socket(o)) => {
            let mut input = SocketIn::new(&i, &gateway.input_ids(), retry, shell.tick);
            let mut output = SocketOut::new(&o, retry);
            // The settings go to this thread alone: the threads started above (state writer,
            // signals) keep the normal scheduler.
            let saved = realtime.apply_and_log("rinsw-pipeline");
            direct_loop(&mut gateway, &mut shell, &mut input, &mut output, &stop);
            if let Some(s) = saved {
                s.restore();
            }
            Ok((input.finish(), output.counters()))
        }
        (input, output) => threaded(&mut gateway, &mut shell, input, output, pace, retry, &stop),
    };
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
    (summary.input, summary.output) = ends?;
    Ok(summary)
}

/// Socket to socket on this thread: read, step, write, until a stop request; then what the
/// kernel already received is taken too.
fn direct_loop(
    gateway: &mut Gateway,
    shell: &mut Shell,
    input: &mut SocketIn,
    output: &mut SocketOut,
    stop: &AtomicBool,
) {
    while !stop.load(Ordering::Relaxed) {
        shell.ping();
        if let Read::Frame(frame, t) = input.read() {
            if shell.frame(gateway, &frame, t) {
                output.send(gateway.frames());
            }
        }
    }
    input.drain(|frame, t| {
        if shell.frame(gateway, &frame, t) {
            output.send(gateway.frames());
        }
    });
}

/// A log at one end at least: reader and writer threads around this one.
fn threaded(
    gateway: &mut Gateway,
    shell: &mut Shell,
    input: Endpoint,
    output: Endpoint,
    pace: Pace,
    retry: (u64, u64),
    stop: &Arc<AtomicBool>,
) -> Result<(InputCounters, OutputCounters)> {
    let realtime = shell.cfg.daemon.realtime.clone();
    let (in_tx, in_rx) = sync_channel::<In>(QUEUE);
    let (out_tx, out_rx) = sync_channel::<(f64, [CanFrame; NAV_FRAMES])>(QUEUE);
    let ids = gateway.input_ids();
    let wait = shell.tick;
    let reader = {
        let stop = stop.clone();
        let realtime = realtime.clone();
        std::thread::Builder::new()
            .name("rinsw-reader".into())
            .spawn(move || {
                let _ = realtime.apply_and_log("rinsw-reader");
                match input {
                    Endpoint::Log(p) => {
                        read_log(&p, pace, &in_tx, &stop).map(|()| InputCounters::default())
                    }
                    Endpoint::Socket(ifname) => Ok(read_socket(
                        SocketIn::new(&ifname, &ids, retry, wait),
                        &in_tx,
                        &stop,
                    )),
                }
            })?
    };
    let writer = {
        let realtime = realtime.clone();
        std::thread::Builder::new()
            .name("rinsw-writer".into())
            .spawn(move || {
                let _ = realtime.apply_and_log("rinsw-writer");
                match output {
                    Endpoint::Log(p) => write_log(&p, out_rx).map(|()| OutputCounters::default()),
                    Endpoint::Socket(ifname) => {
                        let mut out = SocketOut::new(&ifname, retry);
                        for (_, frames) in out_rx {
                            out.send(&frames);
                        }
                        Ok(out.counters())
                    }
                }
            })?
    };
    let saved = realtime.apply_and_log("rinsw-pipeline");
    pipeline_loop(gateway, shell, &in_rx, &out_tx);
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
    Ok((read?, written?))
}

/// What the pipeline thread does around the gateway in either shape: READY after the first
/// sample, the log lines on initialisation and refused stops, the watchdog, state snapshots.
struct Shell<'a> {
    cfg: &'a Config,
    states: &'a StateWriter,
    ping: Option<Duration>,
    last_ping: Instant,
    last_state: Instant,
    state_period: Duration,
    /// Longest wait for input before the watchdog is looked at again.
    tick: Duration,
    ready: bool,
    running: bool,
    /// Sample time of the last "still waiting for a stop" message.
    last_wait_note: Option<f64>,
    refused_seen: (u64, u64),
}

impl<'a> Shell<'a> {
    fn new(cfg: &'a Config, states: &'a StateWriter) -> Self {
        let ping = notify::watchdog_ping_period().filter(|_| cfg.daemon.watchdog);
        Shell {
            cfg,
            states,
            ping,
            last_ping: Instant::now(),
            last_state: Instant::now(),
            state_period: Duration::from_secs_f64(cfg.daemon.state_period_s.max(0.1)),
            // (The shortest of the ping period and 200 ms: a stop request is seen within it.)
            tick: ping
                .unwrap_or(Duration::from_millis(200))
                .min(Duration::from_millis(200)),
            ready: false,
            running: false,
            last_wait_note: None,
            refused_seen: (0, 0),
        }
    }

    /// Ping the watchdog when it is due, also while the bus is quiet: a stuck pipeline stops
    /// pinging, an idle one does not.
    fn ping(&mut self) {
        if let Some(p) = self.ping {
            if self.last_ping.elapsed() >= p {
                let _ = notify::watchdog();
                self.last_ping = Instant::now();
            }
        }
    }

    /// Hand one received frame to the gateway; true when a navigation cycle is to be sent
    /// (`gateway.frames()`, for the sample the frame completed).
    fn frame(&mut self, gateway: &mut Gateway, frame: &CanFrame, t_rx: f64) -> bool {
        let send = match gateway.on_frame(frame, t_rx) {
            Step::Sample { send } => {
                if !self.ready {
                    let _ = notify::ready();
                    tracing::info!("first sample processed: READY");
                    self.ready = true;
                }
                note_initialisation(gateway, &mut self.running, &mut self.last_wait_note);
                note_refused_stop(gateway, &mut self.refused_seen);
                send
            }
            Step::Refused => {
                let c = gateway.pipeline_counters();
                tracing::debug!(
                    rejected_time = c.rejected_time,
                    rejected_nonfinite = c.rejected_nonfinite,
                    rejected_range = c.rejected_range,
                    "sample refused"
                );
                false
            }
            Step::Nothing => false,
        };
        if self.last_state.elapsed() >= self.state_period {
            if let Some(s) = snapshot(gateway) {
                self.states.offer(s);
            }
            self.last_state = Instant::now();
        }
        send
    }
}

fn pipeline_loop(
    gateway: &mut Gateway,
    shell: &mut Shell,
    rx: &Receiver<In>,
    tx: &SyncSender<(f64, [CanFrame; NAV_FRAMES])>,
) {
    loop {
        shell.ping();
        let msg = match rx.recv_timeout(shell.tick) {
            Ok(m) => m,
            // The reader stops on the signal flag and hangs up: we drain until then.
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let In::Frame(frame, t_rx) = msg;
        // Stamped with the receive time of the frame that completed the sample.
        if shell.frame(gateway, &frame, t_rx) && tx.send((t_rx, *gateway.frames())).is_err() {
            tracing::error!("output stage gone: stopping");
            break;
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

/// The socket reader thread (socket in, log out): frames into the channel until a stop, then
/// what the kernel already received.
fn read_socket(mut input: SocketIn, tx: &SyncSender<In>, stop: &AtomicBool) -> InputCounters {
    while !stop.load(Ordering::Relaxed) {
        if let Read::Frame(frame, t) = input.read() {
            if tx.send(In::Frame(frame, t)).is_err() {
                return input.finish();
            }
        }
    }
    input.drain(|frame, t| {
        let _ = tx.send(In::Frame(frame, t));
    });
    input.finish()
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
