//! The gateway on real SocketCAN: the daemon binary runs as a subprocess, configured from the
//! environment the way the systemd unit configures it, on vcan0; a player sends a real drive
//! (KITTI 2011_09_26_drive_0084, which starts with a 5 s stop) as IMU frames with its real
//! timing; a listener collects the navigation frames with kernel time stamps. Each scenario
//! prints one line of counts and checks the decoded outputs against the offline pipeline run
//! in-process on the same frames.
//!
//! Without a vcan0 interface every scenario prints why and passes (plain `cargo test`
//! anywhere); `vcan-scripts/run-tests.sh` sets RINSW_VCAN_REQUIRED=1, under which a missing
//! interface fails, and runs them on this kernel or inside a VM.

#[path = "../../../tests/fd_imu/mod.rs"]
mod fd_imu;

use rinsw::can::codec::assembler::Outcome;
use rinsw::can::codec::assembler::{AssemblerCounters, ImuAssembler};
use rinsw::can::codec::config::CodecConfig;
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::codec::nav::{NavDecoder, NavDecoderCounters, NavRecord, NAV_FRAMES};
use rinsw::can::dbc::Database;
use rinsw::can::log::{merge, read_all, write_all, Iface, LogRecord, Pace, Policy};
use rinsw::can::socket::{self, Capture};
use rinsw::can::CanFrame;
use rinsw::config::Config;
use rinsw::daemon::child::{DaemonChild, Ended};
use rinsw::nav::imu::ImuSample;
use rinsw::output::{Counters, NavOutput, Status};
use rinsw::pipeline::{InitMode, InitPose};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const IF: &str = "vcan0";
/// Scenarios share vcan0: one at a time, whatever the test harness's thread count.
static BUS: Mutex<()> = Mutex::new(());

fn required() -> bool {
    std::env::var("RINSW_VCAN_REQUIRED").is_ok_and(|v| v == "1")
}

/// The bus, or `None` (with the reason printed) when there is no usable vcan0.
fn bus(scenario: &str) -> Option<MutexGuard<'static, ()>> {
    let guard = BUS.lock().unwrap_or_else(|e| e.into_inner());
    use socketcan::Socket;
    let why = if !socket::interface_present(IF) {
        Some(format!("no {IF} interface"))
    } else {
        socketcan::CanFdSocket::open(IF)
            .err()
            .map(|e| format!("{IF} cannot be opened: {e}"))
    };
    match why {
        None => Some(guard),
        Some(w) if required() => panic!("{scenario}: vcan required (RINSW_VCAN_REQUIRED=1): {w}"),
        Some(w) => {
            eprintln!("skip {scenario}: {w}; run vcan-scripts/run-tests.sh (it uses a VM when the kernel has no vcan)");
            None
        }
    }
}

/// A real drive as IMU frames of the built-in DBC.
struct Drive {
    samples: Vec<ImuSample>,
    /// One record per frame, stamped with the sample time.
    frames: Vec<LogRecord>,
}

fn drive(scenario: &str) -> Option<Drive> {
    let Some(dir) = rinsw::dataset::shared::dir("kitti/2011_09_26_drive_0084", "imu.csv") else {
        eprintln!("skip {scenario}");
        return None;
    };
    let seq = rinsw::dataset::load(&dir).expect("drive");
    let mut enc = ImuEncoder::new(&db(), &CodecConfig::default()).expect("encoder");
    let frames = enc.log_records(&seq.imu, iface()).expect("encode");
    Some(Drive {
        samples: seq.imu,
        frames,
    })
}

fn db() -> Database {
    Database::builtin().expect("dbc")
}

fn iface() -> Iface {
    Iface::new("can0").expect("iface")
}

fn tmpdir(scenario: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rinsw-vcan-{scenario}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn output_ids() -> Vec<(u32, bool)> {
    rinsw::can::codec::nav::NavEncoder::new(&db(), Default::default())
        .expect("encoder")
        .ids()
        .iter()
        .map(|&id| (id, false))
        .collect()
}

/// `rinsw run` on vcan0 with its state file in `dir`, started and waiting for the bus.
fn start_daemon(dir: &Path, name: &str) -> DaemonChild {
    start_daemon_with(dir, name, &[])
}

fn start_daemon_with(dir: &Path, name: &str, args: &[&str]) -> DaemonChild {
    start_daemon_env(dir, name, args, &[])
}

/// [`start_daemon_with`], with more configuration from the environment.
fn start_daemon_env(dir: &Path, name: &str, args: &[&str], more: &[(&str, String)]) -> DaemonChild {
    let mut env = vec![
        ("RINSW_DAEMON__INPUT_INTERFACE", IF.to_string()),
        ("RINSW_DAEMON__OUTPUT_INTERFACE", IF.to_string()),
        (
            "RINSW_DAEMON__STATE_FILE",
            dir.join("state.json").display().to_string(),
        ),
        ("RINSW_DAEMON__RETRY_INITIAL_MS", "20".to_string()),
        ("RINSW_DAEMON__RETRY_MAX_MS", "200".to_string()),
    ];
    env.extend(more.iter().cloned());
    let mut d = DaemonChild::spawn(
        Path::new(env!("CARGO_BIN_EXE_rinsw")),
        dir,
        name,
        args,
        &env,
    )
    .expect("start rinsw run");
    assert!(
        d.wait_for_log("input interface open", 1, Duration::from_secs(180)),
        "the daemon did not open {IF}:\n{}",
        d.log_text()
    );
    d
}

/// SIGTERM and the summary; the daemon must exit cleanly.
fn stop_daemon(d: DaemonChild) -> (Ended, serde_json::Value) {
    let ended = d.terminate(Duration::from_secs(60)).expect("terminate");
    assert!(
        ended.status.success(),
        "daemon exit {:?}:\n{}",
        ended.status,
        ended.log
    );
    let summary = ended
        .summary
        .clone()
        .unwrap_or_else(|| panic!("no summary written:\n{}", ended.log));
    (ended, summary)
}

/// A capture of the output frames running beside the scenario.
struct Listener {
    stop: Arc<AtomicBool>,
    seen: Arc<AtomicU64>,
    handle: JoinHandle<Capture>,
}

fn listen() -> Listener {
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(AtomicU64::new(0));
    let handle = {
        let (stop, seen) = (stop.clone(), seen.clone());
        let ids = output_ids();
        std::thread::spawn(move || socket::capture(IF, &ids, &stop, &seen))
    };
    // The socket is open well before the first frame is sent.
    std::thread::sleep(Duration::from_millis(300));
    Listener { stop, seen, handle }
}

impl Listener {
    /// Wait until `frames` output frames have arrived, or none has for `stall`: a loaded
    /// machine (the VM emulates its CPU) only slows the frames down, so give up on silence,
    /// not on a deadline. Returns whether all arrived.
    fn wait_for(&self, frames: u64, stall: Duration) -> bool {
        let mut last = (self.seen.load(Ordering::Relaxed), Instant::now());
        loop {
            let now = self.seen.load(Ordering::Relaxed);
            if now >= frames {
                return true;
            }
            if now != last.0 {
                last = (now, Instant::now());
            } else if last.1.elapsed() > stall {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn finish(self) -> Capture {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().expect("capture thread")
    }
}

fn play(records: &[LogRecord]) -> socket::PlayStats {
    use socketcan::Socket;
    let sock = socketcan::CanFdSocket::open(IF).expect("player socket");
    socket::play(&sock, records, Pace::Original, &AtomicBool::new(false)).expect("play")
}

fn decode(cap: &Capture) -> (Vec<NavRecord>, NavDecoderCounters) {
    let mut dec = NavDecoder::new(&db()).expect("decoder");
    let recs = cap.frames.iter().filter_map(|(_, f)| dec.push(f)).collect();
    (recs, *dec.counters())
}

/// What the offline pipeline makes of the frames the daemon's kernel filter passes.
struct Offline {
    outputs: Vec<NavOutput>,
    assembler: AssemblerCounters,
    pipeline: Counters,
    /// Input frames (those the kernel filter passes).
    frames_in: u64,
}

fn offline(records: &[LogRecord], init: InitMode) -> Offline {
    offline_with(&Config::default(), &db(), records, init)
}

/// As [`offline`], with this configuration and input DBC.
fn offline_with(cfg: &Config, db: &Database, records: &[LogRecord], init: InitMode) -> Offline {
    offline_from(cfg, db, records, init, None)
}

/// As [`offline_with`], the pipeline holding the at-rest `reference` a warm start brings, as
/// the daemon's does.
fn offline_from(
    cfg: &Config,
    db: &Database,
    records: &[LogRecord],
    init: InitMode,
    reference: Option<rinsw::nav::still::RestSignature>,
) -> Offline {
    let mut asm = ImuAssembler::new(db, &cfg.can, cfg.pipeline.limits.range()).expect("assembler");
    let ids: Vec<(u32, bool)> = asm.input_ids().collect();
    let mut p = cfg.pipeline(init).expect("pipeline");
    if let Some(r) = reference {
        p = p.with_reference(r);
    }
    let mut outputs = Vec::new();
    let mut frames_in = 0;
    for r in records {
        if !ids.contains(&(r.frame.id, r.frame.extended)) {
            continue;
        }
        frames_in += 1;
        if let Outcome::Sample(s) = asm.push(&r.frame, r.t()) {
            if let Ok(o) = p.step(&s) {
                outputs.push(o);
            }
        }
    }
    Offline {
        outputs,
        assembler: *asm.counters(),
        pipeline: *p.counters(),
        frames_in,
    }
}

fn cold() -> InitMode {
    InitMode::Stop(InitPose::Fixed {
        yaw: 0.0,
        position: nalgebra::Vector3::zeros(),
    })
}

/// Largest position difference, m, between decoded outputs and the offline pipeline, after
/// checking they are the same cycles; also the largest heading difference, degrees.
fn compare(decoded: &[NavRecord], off: &[NavOutput]) -> (f64, f64) {
    assert_eq!(decoded.len(), off.len(), "one output cycle per sample");
    let (mut dp, mut dh): (f64, f64) = (0.0, 0.0);
    for (r, o) in decoded.iter().zip(off) {
        assert!(
            (r.t - o.t).abs() < 1.5e-4,
            "cycle for sample {} carries time {}",
            o.t,
            r.t
        );
        assert_eq!(r.running, o.status == Status::Running, "at t = {}", o.t);
        if r.running {
            dp = dp.max((r.position - o.state.chi.p).amax());
            let (_, _, yaw) = o.state.vehicle_attitude().euler_angles();
            let (_, _, ryaw) = r.roll_pitch_yaw();
            let d = (ryaw - yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            dh = dh.max(d.abs().to_degrees());
        }
    }
    (dp, dh)
}

fn n(v: &serde_json::Value, path: &str) -> u64 {
    path.split('.')
        .fold(v, |v, k| &v[k])
        .as_u64()
        .unwrap_or_else(|| panic!("summary has no {path}: {v}"))
}

/// One daemon run, stopped, with its outputs decoded and the offline pipeline beside it.
struct Finished {
    summary: serde_json::Value,
    /// The daemon's log.
    log: String,
    cap: Capture,
    decoded: Vec<NavRecord>,
    dec: NavDecoderCounters,
    off: Offline,
    /// Largest position (m) and heading (deg) differences, daemon vs offline.
    dp: f64,
    dh: f64,
}

/// Wait for the outputs of every sample the offline pipeline accepts from `records` (the
/// frames played), stop the daemon and the listener, decode and compare.
fn finish(
    daemon: DaemonChild,
    listener: Listener,
    records: &[LogRecord],
    init: InitMode,
) -> Finished {
    finish_with(daemon, listener, offline(records, init))
}

/// A daemon restarted on `state` plays `records`; scored against the offline pipeline resumed
/// from the same state.
fn resume(
    daemon: DaemonChild,
    records: &[LogRecord],
    state: &rinsw::daemon::state::State,
) -> Finished {
    let listener = listen();
    play(records);
    let from = state.to_nav(&rinsw::nav::iekf::FilterConfig::default());
    let off = offline_from(
        &Config::default(),
        &db(),
        records,
        InitMode::Resume(Box::new(from), state.t),
        state.rest_reference,
    );
    finish_with(daemon, listener, off)
}

fn finish_with(daemon: DaemonChild, listener: Listener, off: Offline) -> Finished {
    let expected = NAV_FRAMES as u64 * off.outputs.len() as u64;
    let all_arrived = listener.wait_for(expected, Duration::from_secs(30));
    let (ended, summary) = stop_daemon(daemon);
    let cap = listener.finish();
    let (decoded, dec) = decode(&cap);
    // What explains a missing cycle, before the cycle-by-cycle comparison.
    assert_eq!(
        cap.drops,
        0,
        "the listener's socket overflowed ({} frames dropped; its buffer is capped by net.core.rmem_max)",
        cap.drops
    );
    assert!(
        all_arrived,
        "{} of {expected} output frames arrived, then none for 30 s; decoder {dec:?}; daemon log:\n{}",
        cap.frames.len(),
        ended.log
    );
    let (dp, dh) = compare(&decoded, &off.outputs);
    Finished {
        summary,
        log: ended.log,
        cap,
        decoded,
        dec,
        off,
        dp,
        dh,
    }
}

impl Finished {
    /// The checks every scenario makes, after printing its line of counts. `imu_frames`: IMU
    /// frames put on the bus; `bus_frames`: all frames the scenario put on the bus.
    fn check_and_print(&self, scenario: &str, imu_frames: u64, bus_frames: u64, extra: &str) {
        let s = &self.summary;
        let off = &self.off;
        let missed = imu_frames.saturating_sub(n(s, "gateway.frames_in"));
        let rejected = n(s, "gateway.samples_rejected")
            + n(s, "assembler.rejected_dlc")
            + n(s, "assembler.rejected_nonfinite")
            + n(s, "assembler.rejected_range")
            + n(s, "assembler.rejected_time");
        println!(
            "vcan {scenario}: frames on bus {bus_frames}, IMU frames in {} of {imu_frames}, samples {}, frames out {} ({} cycles), \
             rejected {rejected}, missed {missed} (daemon socket drops {}, listener drops {}, decoder lost {}, crc errors {}){extra}; \
             vs offline: position {:.4} m, heading {:.4} deg",
            n(s, "gateway.frames_in"),
            n(s, "gateway.samples"),
            self.cap.frames.len(),
            self.dec.records,
            n(s, "input.kernel_drops"),
            self.cap.drops,
            self.dec.lost,
            self.dec.crc_errors,
            self.dp,
            self.dh,
        );
        assert_eq!(missed, 0, "IMU frames missed");
        assert_eq!(
            n(s, "gateway.frames_in"),
            off.frames_in,
            "frames reaching the daemon"
        );
        assert_eq!(n(s, "input.kernel_drops"), 0, "daemon socket overflowed");
        assert_eq!(self.cap.drops, 0, "listener socket overflowed");
        assert_eq!(self.dec.crc_errors, 0);
        assert_eq!(self.dec.lost, 0, "output frames lost");
        assert_eq!(self.dec.incomplete, 0, "incomplete output cycles");
        assert_eq!(
            n(s, "gateway.outputs"),
            n(s, "gateway.samples") - n(s, "gateway.samples_rejected"),
            "an output for every accepted sample"
        );
        assert_eq!(
            s["assembler"],
            serde_json::to_value(off.assembler).expect("json"),
            "daemon and offline assembler counters"
        );
        assert_eq!(
            s["pipeline"],
            serde_json::to_value(off.pipeline).expect("json"),
            "daemon and offline pipeline counters"
        );
        assert!(
            self.dp <= 0.0006,
            "position {} m beyond the 1 mm output quantisation",
            self.dp
        );
        assert!(
            self.dh <= 0.006,
            "heading {} deg beyond the 0.01 deg output quantisation",
            self.dh
        );
    }
}

/// Replay: the drive merged with 40 s of the RAV4's real bus traffic (both of its buses, 2 200
/// frames/s), played by `vcan-scripts/replay.sh` as a user would; outputs equal the offline
/// pipeline within the output quantisation, nothing missed.
#[test]
fn replay_of_a_real_drive_with_bus_background_matches_offline() {
    let scenario = "replay";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    let Some(comma) = rinsw::dataset::shared::dir("comma2k19/rav4_highway_60s", "can.log") else {
        return;
    };
    let can_log = comma.join("can.log");
    let (mut background, _) = read_all(&can_log, Policy::Skip).expect("RAV4 log");
    let end_us = drive.frames.last().map_or(0, |r| r.t_us);
    let t0 = background.first().map_or(0, |r| r.t_us);
    for r in &mut background {
        r.t_us -= t0;
    }
    background.retain(|r| r.t_us <= end_us);
    let records = merge(&drive.frames, &background);
    let dir = tmpdir(scenario);
    let log = dir.join("drive.log");
    write_all(&log, &records).expect("write log");

    let daemon = start_daemon(&dir, "daemon");
    let listener = listen();
    let out = Command::new(
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join("vcan-scripts/replay.sh"),
    )
    .arg(&log)
    .arg(IF)
    .env("RINSW", env!("CARGO_BIN_EXE_rinsw"))
    .output()
    .expect("replay.sh");
    let player = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "replay.sh: {}{player}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        player.contains(&format!(
            "{} of {} frames sent",
            records.len(),
            records.len()
        )),
        "replay.sh: {player}"
    );
    let run = finish(daemon, listener, &records, cold());
    run.check_and_print(
        scenario,
        drive.frames.len() as u64,
        records.len() as u64,
        &format!("; background {} frames", background.len()),
    );
    assert_eq!(
        n(&run.summary, "gateway.samples") as usize,
        drive.samples.len()
    );
    let running = run.decoded.iter().filter(|r| r.running).count();
    assert!(
        running > drive.samples.len() / 2,
        "the filter initialised on the first stop and ran ({running} running cycles)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// IMU frames of `samples`, with one group counter per group; `stuck` gives groups whose counter
/// repeats the previous group's.
fn encode_groups(groups: &[(ImuSample, bool)]) -> Vec<Vec<CanFrame>> {
    let mut enc = ImuEncoder::new(&db(), &CodecConfig::default()).expect("encoder");
    let mut counter = 0u64;
    groups
        .iter()
        .map(|(s, stuck)| {
            if *stuck {
                counter -= 1;
            }
            enc.set_counter(counter);
            counter += 1;
            enc.encode(s).expect("encode").frames().to_vec()
        })
        .collect()
}

fn stamp(t: f64, frame: CanFrame) -> LogRecord {
    LogRecord {
        t_us: (t * 1e6).round() as u64,
        iface: iface(),
        frame,
    }
}

/// Faults on the bus during a real drive: each is counted, the good samples around it all give
/// outputs, and the daemon counts exactly what the offline assembler and pipeline count.
#[test]
fn faults_are_counted_and_the_gateway_carries_on() {
    let scenario = "faults";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    const RATE_ID: u32 = 0x032;
    const ACC_ID: u32 = 0x034;
    // The faults, by sample time: wrong DLC (3 truncated extra frames), unknown IDs (a standard
    // 0x123 every second and an extended 0x00000032 every 4 s: the kernel filter keeps them
    // from the daemon), a not-available marker (0x8000, the int16 "NaN") in a rate frame, a
    // counter stuck for 5 groups, one sample 0.5 s back in time, and a 2 s hole.
    let dlc_at = [8.0, 9.0, 10.0];
    let marker_at = 12.0;
    let stuck = 15.0..15.05;
    let back_at = 20.0;
    let hole = 30.0..32.0;
    let mut groups = Vec::new();
    for s in &drive.samples {
        if hole.contains(&s.t) {
            continue;
        }
        groups.push((*s, stuck.contains(&s.t) && s.t > stuck.start + 0.005));
        if (s.t - back_at).abs() < 0.005 {
            let mut late = *s;
            late.t -= 0.5;
            groups.push((late, false));
        }
    }
    let n_stuck = groups.iter().filter(|g| g.1).count();
    assert!(n_stuck >= 3, "stuck groups: {n_stuck}");
    let encoded = encode_groups(&groups);
    let mut records = Vec::new();
    let (mut n_unknown, mut n_dlc, mut n_marker) = (0, 0, 0);
    for ((s, _), frames) in groups.iter().zip(&encoded) {
        let t = s.t.max(records.last().map_or(0.0, |r: &LogRecord| r.t()));
        for f in frames {
            let mut f = *f;
            if f.id == ACC_ID && dlc_at.iter().any(|&d| (s.t - d).abs() < 0.005) {
                let short = CanFrame::new(ACC_ID, false, &f.data[..4]).expect("frame");
                records.push(stamp(t, short));
                n_dlc += 1;
            }
            if f.id == RATE_ID && (s.t - marker_at).abs() < 0.005 {
                f.data[0] = 0x00;
                f.data[1] = 0x80;
                n_marker += 1;
            }
            records.push(stamp(t, f));
        }
        let k = (s.t * 100.0).round() as u64;
        if k % 100 == 50 {
            records.push(stamp(
                t,
                CanFrame::new(0x123, false, &[1, 2, 3]).expect("frame"),
            ));
            n_unknown += 1;
        }
        if k % 400 == 200 {
            records.push(stamp(
                t,
                CanFrame::new(RATE_ID, true, &[0; 8]).expect("frame"),
            ));
            n_unknown += 1;
        }
    }
    let dir = tmpdir(scenario);
    let daemon = start_daemon(&dir, "daemon");
    let listener = listen();
    let played = play(&records);
    let run = finish(daemon, listener, &records, cold());
    let (a, p) = (run.off.assembler, run.off.pipeline);
    run.check_and_print(
        scenario,
        run.off.frames_in,
        played.sent,
        &format!(
            "; unknown-ID frames {n_unknown} (kernel-filtered), wrong DLC {}, marker {}, stuck-counter frames {}, \
             time backwards {}, gaps {}",
            a.rejected_dlc,
            a.rejected_range,
            a.stale + a.duplicates,
            a.rejected_time + p.rejected_time,
            p.gaps
        ),
    );
    // What was injected is what was counted.
    assert_eq!(a.ignored_unknown + a.ignored_unused, 0, "kernel filters");
    assert_eq!((n_dlc, n_marker), (3, 1), "faults injected");
    assert_eq!(a.rejected_dlc, n_dlc);
    assert_eq!(a.rejected_range + p.rejected_range, n_marker, "the marker");
    assert_eq!(a.stale + a.duplicates, 3 * n_stuck as u64, "stuck counter");
    assert_eq!(a.rejected_time + p.rejected_time, 1, "time going backwards");
    // Every good sample gave an output: all groups but the marker, the stuck and the late one.
    assert_eq!(run.off.outputs.len(), groups.len() - 1 - n_stuck - 1);
    let after_hole = run
        .decoded
        .iter()
        .find(|r| r.t >= hole.end - 1e-3)
        .expect("outputs after the hole");
    assert!(after_hole.gap, "the 2 s hole is flagged in the output");
    let last = run.decoded.last().expect("outputs");
    assert!(last.running, "still navigating after all faults");
    let _ = std::fs::remove_dir_all(&dir);
}

fn split_at(drive: &Drive, t: f64) -> (Vec<LogRecord>, Vec<LogRecord>) {
    let t_us = (t * 1e6) as u64;
    let (a, b): (Vec<LogRecord>, Vec<LogRecord>) = drive.frames.iter().partition(|r| r.t_us < t_us);
    (a, b)
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// Wait until `IF` is up and the daemon's input has not been lost again for a second, then
/// give the listener (reopening every 20 ms) half a second more.
fn settle_on_recreated_interface(daemon: &DaemonChild) {
    let up = || {
        Command::new("ip")
            .args(["-o", "link", "show", "dev", IF])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).contains(",UP"))
            .unwrap_or(false)
    };
    let losses = || daemon.log_text().matches("input interface lost").count();
    let start = Instant::now();
    let mut last = (losses(), Instant::now());
    while start.elapsed() < Duration::from_secs(60) {
        let now = losses();
        if now != last.0 {
            last = (now, Instant::now());
        } else if up() && last.1.elapsed() > Duration::from_secs(1) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
}

fn ip(args: &[&str]) {
    let st = Command::new("ip").args(args).status().expect("ip");
    assert!(st.success(), "ip {args:?}");
}

/// vcan0 is deleted and re-created in the middle of the drive: the same daemon process
/// reopens its sockets and goes on, with no output cycle lost and the trajectory unchanged.
#[test]
fn interface_deleted_and_recreated_mid_run_is_reopened() {
    let scenario = "interface-recreated";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    if !is_root() {
        assert!(!required(), "{scenario}: needs root to delete {IF}");
        eprintln!("skip {scenario}: deleting {IF} needs root");
        return;
    }
    let (first, second) = split_at(&drive, 20.0);
    let dir = tmpdir(scenario);
    let mut daemon = start_daemon(&dir, "daemon");
    let pid = daemon.id();
    let listener = listen();
    let mut played = play(&first).sent;
    listener.wait_for(
        NAV_FRAMES as u64 * first.len() as u64 / 3,
        Duration::from_secs(60),
    );
    ip(&["link", "del", "dev", IF]);
    std::thread::sleep(Duration::from_millis(700));
    ip(&["link", "add", "dev", IF, "type", "vcan"]);
    ip(&["link", "set", "up", "dev", IF]);
    assert!(
        daemon.wait_for_log("input interface open", 2, Duration::from_secs(60)),
        "the daemon did not reopen {IF}:\n{}",
        daemon.log_text()
    );
    // The new interface may still be coming up: the reader (and the listener) can open it
    // while it is down and lose it again (seen in the VM: "Network is down" twice after the
    // reopen, and the listener, still reopening, missed the first 12 cycles of the second
    // half). Play only once it is up and the daemon has settled on it.
    settle_on_recreated_interface(&daemon);
    played += play(&second).sent;
    assert_eq!(daemon.id(), pid);
    let run = finish(daemon, listener, &drive.frames, cold());
    let summary = &run.summary;
    run.check_and_print(
        scenario,
        drive.frames.len() as u64,
        played,
        &format!(
            "; input opens {}, lost {}, output opens {}, write errors {}, dropped cycles {}",
            n(summary, "input.opens"),
            n(summary, "input.lost"),
            n(summary, "output.opens"),
            n(summary, "output.write_errors"),
            n(summary, "output.dropped_cycles"),
        ),
    );
    for line in run.log.lines().filter(|l| l.contains("interface")) {
        println!("  daemon: {line}");
    }
    // One loss at least. A deletion is two events (down, then unregistered): the reader can
    // reopen on the dying interface between them and lose it once more (seen once in CI:
    // opens 3, lost 2). Each loss is one reopening, and nothing is missed either way.
    assert!(n(summary, "input.lost") >= 1, "the deletion was noticed");
    assert_eq!(n(summary, "input.opens"), n(summary, "input.lost") + 1);
    assert_eq!(n(summary, "output.dropped_cycles"), 0);
    assert!(run.cap.opens >= 2, "the listener saw the interface go too");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGTERM after 20 s, then a new daemon: it warm-starts from the state file and its first
/// outputs continue from the saved attitude, position and biases (they equal the offline
/// pipeline started from that state), while the cold run before matches a cold offline run.
#[test]
fn sigterm_then_restart_warm_starts_from_the_state_file() {
    let scenario = "warm-restart";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    let (first, second) = split_at(&drive, 20.0);
    let dir = tmpdir(scenario);

    let a = start_daemon(&dir, "daemon-a");
    let listener = listen();
    play(&first);
    let run_a = finish(a, listener, &first, cold());
    run_a.check_and_print(
        &format!("{scenario} (before SIGTERM)"),
        first.len() as u64,
        first.len() as u64,
        "",
    );
    assert_eq!(run_a.summary["warm_start"], false);
    assert!(
        n(&run_a.summary, "state_writes") >= 1,
        "state written at shutdown"
    );
    let state = rinsw::daemon::state::load(&dir.join("state.json"))
        .expect("state file")
        .expect("a state");
    let last_t = run_a.off.outputs.last().expect("outputs").t;
    assert!((state.t - last_t).abs() < 1e-9, "state of the last sample");

    let run_b = resume(start_daemon(&dir, "daemon-b"), &second, &state);
    let (end_a, start_b) = (
        run_a.decoded.last().expect("a"),
        run_b.decoded.first().expect("b"),
    );
    let jump = (start_b.position - end_a.position).norm();
    let dheading =
        ((start_b.heading_deg - end_a.heading_deg + 180.0).rem_euclid(360.0) - 180.0).abs();
    let dmount = (0..3)
        .map(|i| (start_b.mount_rpy_deg[i] - end_a.mount_rpy_deg[i]).abs())
        .fold(0.0, f64::max);
    run_b.check_and_print(
        &format!("{scenario} (after restart, vs the offline pipeline started from the state file)"),
        second.len() as u64,
        second.len() as u64,
        &format!(
            "; across the restart: position step {jump:.3} m, heading step {dheading:.3} deg, mounting step {dmount:.3} deg (mounting {:.2?} deg), saved gyro bias {:?} rad/s",
            end_a.mount_rpy_deg, state.gyro_bias
        ),
    );
    assert_eq!(run_b.summary["warm_start"], true);
    assert!(
        end_a.running && start_b.running,
        "running on both sides of the restart"
    );
    assert!(jump < 1.0, "position continues ({jump} m step)");
    assert!(dheading < 0.5, "heading continues ({dheading} deg step)");
    // The mounting learned in run A is where run B starts (not the configured square one).
    assert!(
        state.mounting.is_some(),
        "the state file keeps the mounting"
    );
    assert!(dmount < 0.1, "mounting continues ({dmount} deg step)");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `kill -9` mid-drive: no shutdown, so no last state file. The periodic one (every second
/// here) is whole, written by atomic replace, and a new daemon warm-starts from it: its outputs
/// equal the offline pipeline resumed from that file.
#[test]
fn kill_9_mid_drive_then_restart_warm_starts_from_the_last_periodic_state() {
    let scenario = "kill-9";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    let (first, second) = split_at(&drive, 20.0);
    let dir = tmpdir(scenario);
    let period = [("RINSW_DAEMON__STATE_PERIOD_S", "1".to_string())];

    let a = start_daemon_env(&dir, "daemon-a", &[], &period);
    let listener = listen();
    play(&first);
    let off_a = offline(&first, cold());
    let expected = NAV_FRAMES as u64 * off_a.outputs.len() as u64;
    assert!(
        listener.wait_for(expected, Duration::from_secs(30)),
        "the outputs of the first part did not arrive:\n{}",
        a.log_text()
    );
    let killed = a.kill().expect("kill -9");
    let _ = listener.finish();
    assert!(
        !killed.status.success(),
        "killed, not exited: {:?}",
        killed.status
    );
    let state = rinsw::daemon::state::load(&dir.join("state.json"))
        .expect("the state file after kill -9 is whole")
        .expect("a periodic state was written");
    let (t0, t1) = (
        off_a
            .outputs
            .iter()
            .find(|o| o.status == Status::Running)
            .expect("ran")
            .t,
        off_a.outputs.last().expect("outputs").t,
    );
    assert!(
        state.t >= t0 && state.t <= t1,
        "state at t = {} from the run ({t0}..{t1})",
        state.t
    );

    let run_b = resume(
        start_daemon_env(&dir, "daemon-b", &[], &period),
        &second,
        &state,
    );
    run_b.check_and_print(
        &format!("{scenario} (after restart, vs the offline pipeline resumed from the file)"),
        second.len() as u64,
        second.len() as u64,
        &format!(
            "; state of t = {:.2} s, {:.2} s before the kill",
            state.t,
            t1 - state.t
        ),
    );
    assert_eq!(run_b.summary["warm_start"], true);
    assert!(run_b.decoded.first().is_some_and(|d| d.running));
    let _ = std::fs::remove_dir_all(&dir);
}

fn tx_packets() -> u64 {
    std::fs::read_to_string(format!("/sys/class/net/{IF}/statistics/tx_packets"))
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0)
}

/// `cangen` floods the bus at full rate (random extended IDs, 8 random bytes, no gap) during
/// the replay: the kernel filters keep it from the daemon, no IMU frame is missed and every
/// sample gets its output.
#[test]
fn full_rate_flood_on_the_bus_misses_no_imu_frame() {
    let scenario = "load";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    if Command::new("cangen").arg("-h").output().is_err() {
        assert!(!required(), "{scenario}: cangen (can-utils) is missing");
        eprintln!("skip {scenario}: cangen (can-utils) is not installed");
        return;
    }
    let dir = tmpdir(scenario);
    let daemon = start_daemon(&dir, "daemon");
    let listener = listen();
    let tx0 = tx_packets();
    let mut flood = Command::new("cangen")
        .args([IF, "-g", "0", "-e", "-L", "8", "-D", "r", "-p", "10"])
        .spawn()
        .expect("cangen");
    let start = Instant::now();
    let played = play(&drive.frames);
    let _ = Command::new("kill")
        .args(["-TERM", &flood.id().to_string()])
        .status();
    let _ = flood.wait();
    let seconds = start.elapsed().as_secs_f64();
    let run = finish(daemon, listener, &drive.frames, cold());
    let tx = tx_packets().saturating_sub(tx0);
    let flood_frames = tx.saturating_sub(played.sent + run.cap.frames.len() as u64);
    run.check_and_print(
        scenario,
        drive.frames.len() as u64,
        played.sent + flood_frames,
        &format!(
            "; cangen flood {flood_frames} frames ({:.0} frames/s)",
            flood_frames as f64 / seconds
        ),
    );
    assert!(
        flood_frames > 10 * played.sent,
        "the flood must dwarf the IMU traffic ({flood_frames} vs {})",
        played.sent
    );
    assert_eq!(
        n(&run.summary, "gateway.samples") as usize,
        drive.samples.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Another IMU's DBC with IEEE float signals (as `config/rinsw.toml` lets a user plug in): three
/// messages of two f32 values each and a time message, no group counter.
const FLOAT_IMU_DBC: &str = r#"VERSION ""
NS_ :
BS_:
BU_: IMU RINSW
BO_ 288 FloatGyroXY: 8 IMU
 SG_ GyroX : 0|32@1- (1,0) [0|0] "rad/s" RINSW
 SG_ GyroY : 32|32@1- (1,0) [0|0] "rad/s" RINSW
BO_ 289 FloatGyroZAccX: 8 IMU
 SG_ GyroZ : 0|32@1- (1,0) [0|0] "rad/s" RINSW
 SG_ AccX : 32|32@1- (1,0) [0|0] "m/s^2" RINSW
BO_ 290 FloatAccYZ: 8 IMU
 SG_ AccY : 0|32@1- (1,0) [0|0] "m/s^2" RINSW
 SG_ AccZ : 32|32@1- (1,0) [0|0] "m/s^2" RINSW
BO_ 291 FloatTime: 4 IMU
 SG_ Time : 0|32@1+ (0.0001,0) [0|429496.7295] "s" RINSW
SIG_VALTYPE_ 288 GyroX : 1;
SIG_VALTYPE_ 288 GyroY : 1;
SIG_VALTYPE_ 289 GyroZ : 1;
SIG_VALTYPE_ 289 AccX : 1;
SIG_VALTYPE_ 290 AccY : 1;
SIG_VALTYPE_ 290 AccZ : 1;
"#;

fn float_imu_config(dbc: &Path) -> String {
    let axis = |sensor: &str, axis: &str, message: &str, signal: &str| {
        format!("[can.{sensor}.{axis}]\nmessage = \"{message}\"\nsignal = \"{signal}\"\nscale = 1.0\nsign = 1\n")
    };
    [
        format!("[daemon]\ninput_dbc = {:?}\n", dbc.display().to_string()),
        "[can]\ncounter = \"\"\n".to_string(),
        "[can.time]\nsource = \"signal\"\nmessage = \"FloatTime\"\nsignal = \"Time\"\nscale = 1.0\n"
            .to_string(),
        axis("gyro", "x", "FloatGyroXY", "GyroX"),
        axis("gyro", "y", "FloatGyroXY", "GyroY"),
        axis("gyro", "z", "FloatGyroZAccX", "GyroZ"),
        axis("acc", "x", "FloatGyroZAccX", "AccX"),
        axis("acc", "y", "FloatAccYZ", "AccY"),
        axis("acc", "z", "FloatAccYZ", "AccZ"),
    ]
    .join("\n")
}

/// NaN and infinite values from an IMU whose DBC carries floats: each poisoned sample is
/// rejected and counted, the daemon (configured with that DBC through `--config`) navigates on.
#[test]
fn nan_payloads_of_a_float_imu_are_rejected_and_counted() {
    let scenario = "nan-payloads";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    let dir = tmpdir(scenario);
    let dbc_path = dir.join("float_imu.dbc");
    std::fs::write(&dbc_path, FLOAT_IMU_DBC).expect("dbc");
    let cfg_path = dir.join("float_imu.toml");
    std::fs::write(&cfg_path, float_imu_config(&dbc_path)).expect("config");
    let cfg = Config::load_with_env(Some(&cfg_path), std::iter::empty()).expect("config loads");
    let db = Database::load(&dbc_path).expect("float dbc");
    let mut enc = ImuEncoder::new(&db, &cfg.can).expect("encoder");

    // The first 25 s, with NaN in gyro y at 8 s, in acc z at 9 s and +inf in gyro x at 10 s.
    type Poison = fn(&mut ImuSample);
    let poison: [(f64, Poison); 3] = [
        (8.0, |s| s.gyro.y = f64::NAN),
        (9.0, |s| s.acc.z = f64::NAN),
        (10.0, |s| s.gyro.x = f64::INFINITY),
    ];
    let mut records = Vec::new();
    let mut n_poisoned = 0;
    for s in drive.samples.iter().filter(|s| s.t < 25.0) {
        let mut s = *s;
        for (at, f) in &poison {
            if (s.t - at).abs() < 0.005 {
                f(&mut s);
                n_poisoned += 1;
            }
        }
        for f in enc.encode(&s).expect("floats carry NaN").frames() {
            records.push(stamp(s.t, *f));
        }
    }
    assert_eq!(n_poisoned, 3);
    let cfg_arg = cfg_path.display().to_string();
    let daemon = start_daemon_with(&dir, "daemon", &["--config", &cfg_arg]);
    let listener = listen();
    let played = play(&records);
    let run = finish_with(daemon, listener, offline_with(&cfg, &db, &records, cold()));
    let (a, p) = (run.off.assembler, run.off.pipeline);
    run.check_and_print(
        scenario,
        records.len() as u64,
        played.sent,
        &format!(
            "; non-finite samples rejected {} of {n_poisoned} injected",
            a.rejected_nonfinite + p.rejected_nonfinite
        ),
    );
    assert_eq!(a.rejected_nonfinite + p.rejected_nonfinite, n_poisoned);
    assert_eq!(
        run.off.outputs.len(),
        records.len() / 4 - n_poisoned as usize
    );
    assert!(run.decoded.last().is_some_and(|r| r.running));
    let _ = std::fs::remove_dir_all(&dir);
}

/// CAN FD input on real SocketCAN: the IMU's 32-byte FD frames reach the daemon (an FD socket)
/// whole, and it navigates on them exactly as the offline pipeline does.
#[test]
fn can_fd_imu_frames_are_read_from_the_bus() {
    let scenario = "can-fd-imu";
    let Some(_bus) = bus(scenario) else { return };
    let Some(drive) = drive(scenario) else { return };
    let dir = tmpdir(scenario);
    let dbc_path = dir.join("fd_imu.dbc");
    std::fs::write(&dbc_path, fd_imu::DBC).expect("dbc");
    let cfg_path = dir.join("fd_imu.toml");
    std::fs::write(
        &cfg_path,
        fd_imu::config(&dbc_path, &dir.join("state.json")),
    )
    .expect("config");
    let cfg = Config::load_with_env(Some(&cfg_path), std::iter::empty()).expect("config loads");
    let db = Database::load(&dbc_path).expect("fd dbc");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let mut enc = ImuEncoder::new(&db, &cfg.can).expect("encoder");
    let mut records = Vec::new();
    for s in drive.samples.iter().filter(|s| s.t < 25.0) {
        for f in enc.encode(s).expect("encodes").frames() {
            assert!(f.fd.is_some() && f.len == 32, "an FD frame of 32 bytes");
            records.push(stamp(s.t, *f));
        }
    }
    let cfg_arg = cfg_path.display().to_string();
    let daemon = start_daemon_with(&dir, "daemon", &["--config", &cfg_arg]);
    let listener = listen();
    let played = play(&records);
    let run = finish_with(daemon, listener, offline_with(&cfg, &db, &records, cold()));
    run.check_and_print(
        scenario,
        records.len() as u64,
        played.sent,
        "; CAN FD input",
    );
    assert_eq!(
        run.off.outputs.len(),
        records.len(),
        "one sample per FD frame"
    );
    assert!(run.decoded.last().is_some_and(|r| r.running));
    let _ = std::fs::remove_dir_all(&dir);
}
