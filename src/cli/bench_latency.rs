//! `rinsw bench-latency`: the daemon's CAN-in -> CAN-out latency against a bare echo on the same interface.

use super::bus::open_or_explain;
use anyhow::{bail, Context, Result};
use clap::Args;
use rinsw::can::codec::assembler::{ImuAssembler, Outcome};
use rinsw::can::codec::config::CodecConfig;
use rinsw::can::codec::nav::{NavDecoder, NAV_FRAMES};
use rinsw::can::dbc::Database;
use rinsw::can::log::{Iface, LogRecord, Pace};
use rinsw::can::{socket, CanFrame};
use rinsw::daemon::child::DaemonChild;
use rinsw::pipeline::InputLimits;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(Args, Debug)]
pub struct BenchLatencyArgs {
    /// vcan (or CAN) interface the daemon reads and writes.
    #[arg(long, short = 'i', default_value = "vcan0")]
    pub interface: String,
    /// Seconds of simulated 100 Hz IMU traffic to send.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Detector of the daemon: lstm, amvd or none.
    #[arg(long, default_value = "lstm")]
    pub detector: String,
    /// Mark the figures as emulated (also when RINSW_EMULATED=1 is set, as
    /// vcan-scripts/run-tests.sh does inside its VM).
    #[arg(long)]
    pub emulated: bool,
    /// Print the result as JSON (one line: `latency`, the bare echo's `echo`, their ratios).
    #[arg(long)]
    pub json: bool,
}

/// Latency figures of one run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Latency {
    /// IMU samples sent (complete input groups seen on the bus).
    pub samples: usize,
    /// Samples with a complete output cycle.
    pub matched: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// Match each IMU sample on the bus (time stamp of the frame that completed its group) with the
/// output cycle of the same sample time (time stamp of the cycle's last frame), from one capture
/// of both directions.
pub fn latencies(frames: &[(f64, CanFrame)], db: &Database) -> Result<Latency> {
    let mut asm = ImuAssembler::new(db, &CodecConfig::default(), InputLimits::default().range())?;
    let mut dec = NavDecoder::new(db)?;
    let tick = |t: f64| (t * 1e4).round() as i64;
    let mut sent: HashMap<i64, f64> = HashMap::new();
    let mut lat = Vec::new();
    for &(t, f) in frames {
        if let Outcome::Sample(s) = asm.push(&f, t) {
            sent.insert(tick(s.t), t);
        } else if let Some(r) = dec.push(&f) {
            if let Some(t_in) = sent.get(&tick(r.t)) {
                lat.push((t - t_in) * 1e6);
            }
        }
    }
    Ok(Latency::of(sent.len(), lat))
}

impl Latency {
    /// Percentiles of `delays_us` (NaN without any), out of `samples` sent.
    fn of(samples: usize, mut delays_us: Vec<f64>) -> Self {
        delays_us.sort_by(f64::total_cmp);
        let pct = |q: f64| -> f64 {
            if delays_us.is_empty() {
                return f64::NAN;
            }
            let i = ((q * delays_us.len() as f64).ceil() as usize).clamp(1, delays_us.len()) - 1;
            delays_us[i]
        };
        Latency {
            samples,
            matched: delays_us.len(),
            p50_us: pct(0.50),
            p99_us: pct(0.99),
            max_us: delays_us.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// The identifier of the echo's answers: extended, and in no message of the built-in DBC.
const ECHO_ID: u32 = 0x1FFF_0ECE;

/// The bare echo's latency in a capture: the last frame of each answer of `burst` frames
/// against the trigger frame before it.
pub fn echo_latencies(frames: &[(f64, CanFrame)], trigger: (u32, bool), burst: usize) -> Latency {
    let mut last = None;
    let mut answers = 0;
    let mut triggers = 0;
    let mut delays = Vec::new();
    for (t, f) in frames {
        if (f.id, f.extended) == trigger {
            last = Some(*t);
            answers = 0;
            triggers += 1;
        } else if (f.id, f.extended) == (ECHO_ID, true) {
            answers += 1;
            if answers == burst {
                if let Some(t_in) = last.take() {
                    delays.push((t - t_in) * 1e6);
                }
            }
        }
    }
    Latency::of(triggers, delays)
}

/// A bare echo of each sample's completing frame on `ifname` while `records` are played:
/// `burst` answers each time; the frames of `reads` are read too, unanswered.
fn echo_run(
    sock: &socketcan::CanFdSocket,
    ifname: &str,
    records: &[LogRecord],
    (trigger, reads): ((u32, bool), &[(u32, bool)]),
    burst: usize,
) -> Result<(Latency, u64)> {
    let stop = Arc::new(AtomicBool::new(false));
    let echo = {
        let stop = stop.clone();
        let ifname = ifname.to_string();
        let reads = reads.to_vec();
        std::thread::spawn(move || socket::echo(&ifname, trigger, &reads, ECHO_ID, burst, &stop))
    };
    let echoed = play_and_capture(sock, ifname, vec![trigger, (ECHO_ID, true)], records);
    stop.store(true, Ordering::Relaxed);
    echo.join()
        .map_err(|_| anyhow::anyhow!("echo thread panicked"))?
        .with_context(|| format!("echo on {ifname}"))?;
    let (cap, _) = echoed?;
    Ok((echo_latencies(&cap.frames, trigger, burst), cap.drops))
}

/// The frame that completes a sample: the last of each time stamp's group, the commonest.
fn completing_id(records: &[LogRecord]) -> Option<(u32, bool)> {
    let mut counts: HashMap<(u32, bool), usize> = HashMap::new();
    for (k, r) in records.iter().enumerate() {
        if records.get(k + 1).is_none_or(|next| next.t_us != r.t_us) {
            *counts.entry((r.frame.id, r.frame.extended)).or_default() += 1;
        }
    }
    counts
        .into_iter()
        .max_by_key(|&(id, n)| (n, id))
        .map(|(id, _)| id)
}

/// Capture `ids` on `ifname` while `records` are played on it with their timing (what answers
/// them, the daemon or the echo, is started before and stopped after by the caller).
fn play_and_capture(
    sock: &socketcan::CanFdSocket,
    ifname: &str,
    ids: Vec<(u32, bool)>,
    records: &[LogRecord],
) -> Result<(socket::Capture, socket::PlayStats)> {
    let stop = Arc::new(AtomicBool::new(false));
    let cap = {
        let stop = stop.clone();
        let ifname = ifname.to_string();
        std::thread::spawn(move || {
            socket::capture(&ifname, &ids, &stop, &std::sync::atomic::AtomicU64::new(0))
        })
    };
    std::thread::sleep(Duration::from_millis(200));
    let played = socket::play(sock, records, Pace::Original, &AtomicBool::new(false));
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::Relaxed);
    let cap = cap
        .join()
        .map_err(|_| anyhow::anyhow!("capture thread panicked"))?;
    let played = played.with_context(|| format!("sending on {ifname}"))?;
    Ok((cap, played))
}

pub fn bench_latency_cmd(a: BenchLatencyArgs) -> Result<()> {
    let ifname = &a.interface;
    let sock = open_or_explain(ifname)?;
    if !(a.seconds > 0.0 && a.seconds <= 3600.0) {
        bail!("--seconds must be in (0, 3600], got {}", a.seconds);
    }
    let db = Database::builtin()?;

    // Traffic: a simulated drive that starts with a stop (the daemon initialises on it).
    let scenario = rinsw::sim::urban_drive(a.seconds.max(20.0), 7)?;
    let drive = rinsw::sim::simulate(&scenario, 100.0, &rinsw::sim::ImuErrors::mti300(), 7)?;
    let mut enc = rinsw::can::codec::imu_encoder::ImuEncoder::new(&db, &CodecConfig::default())?;
    let iface = Iface::new("can0").context("interface name")?;
    let n = ((a.seconds * 100.0) as usize).min(drive.imu.len());
    let records: Vec<LogRecord> = enc.log_records(&drive.imu[..n], iface)?;

    let dir = std::env::temp_dir().join(format!("rinsw-bench-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let exe = std::env::current_exe()?;
    let env = [
        ("RINSW_DAEMON__INPUT_INTERFACE", ifname.clone()),
        ("RINSW_DAEMON__OUTPUT_INTERFACE", ifname.clone()),
        (
            "RINSW_DAEMON__STATE_FILE",
            dir.join("state.json").display().to_string(),
        ),
        ("RINSW_DETECTOR__KIND", a.detector.clone()),
    ];
    let mut daemon = DaemonChild::spawn(&exe, &dir, "daemon", &[], &env)?;
    if !daemon.wait_for_log("input interface open", 1, Duration::from_secs(120)) {
        let text = daemon.log_text();
        bail!("the daemon did not open {ifname} within 120 s:\n{text}");
    }

    let mut ids: Vec<(u32, bool)> =
        ImuAssembler::new(&db, &CodecConfig::default(), InputLimits::default().range())?
            .input_ids()
            .collect();
    ids.extend(
        rinsw::can::codec::nav::NavEncoder::new(&db, Default::default())?
            .ids()
            .iter()
            .map(|&id| (id, false)),
    );
    let (cap, played) = play_and_capture(&sock, ifname, ids, &records)?;
    let ended = daemon.terminate(Duration::from_secs(30))?;
    let l = latencies(&cap.frames, &db)?;
    let _ = std::fs::remove_dir_all(&dir);

    // The floor on the same interface, the same traffic, the same hour: a bare echo of the
    // frame that completes each sample, answered by one frame (the floor of any gateway), and
    // one that reads every input frame, as the daemon must, and answers the completing one
    // with as many frames as a navigation cycle has (the floor of a gateway with this message
    // plan: 3 frames in, 11 out).
    let trigger = completing_id(&records).context("no IMU frames to send")?;
    let mut inputs: Vec<(u32, bool)> = records
        .iter()
        .map(|r| (r.frame.id, r.frame.extended))
        .collect();
    inputs.sort_unstable();
    inputs.dedup();
    let (e, drops_1) = echo_run(&sock, ifname, &records, (trigger, &[]), 1)?;
    let (ec, drops_c) = echo_run(&sock, ifname, &records, (trigger, &inputs), NAV_FRAMES)?;
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let (r50, r99) = (ratio(l.p50_us, e.p50_us), ratio(l.p99_us, e.p99_us));

    let emulated = a.emulated || std::env::var("RINSW_EMULATED").is_ok_and(|v| v == "1");
    let kind = if emulated {
        "EMULATED (inside a CPU-emulating VM: relative figures only, not real-time figures)"
    } else {
        "host"
    };
    if a.json {
        println!(
            "{}",
            serde_json::json!({"interface": ifname, "detector": a.detector, "emulated": emulated,
                "frames_sent": played.sent, "capture_drops": cap.drops + drops_1 + drops_c,
                "latency": l, "echo": e, "ratio_p50": r50, "ratio_p99": r99,
                "echo_cycle_frames": NAV_FRAMES, "echo_cycle_reads": inputs.len(), "echo_cycle": ec,
                "ratio_cycle_p50": ratio(l.p50_us, ec.p50_us),
                "ratio_cycle_p99": ratio(l.p99_us, ec.p99_us)})
        );
    } else {
        println!(
            "CAN in -> CAN out latency on {ifname}, detector {} ({kind}):\n  \
             {} samples sent ({} frames), {} output cycles matched, capture drops {}\n  \
             p50 {:.0} us, p99 {:.0} us, max {:.0} us\n  \
             bare echo on the same interface ({} of {} answered): p50 {:.0} us, p99 {:.0} us, max {:.0} us\n  \
             daemon / echo: p50 {:.2}x, p99 {:.2}x\n  \
             echo reading the {} input IDs and answering with a whole cycle ({} frames): p50 {:.0} us, p99 {:.0} us; daemon / it: p50 {:.2}x, p99 {:.2}x",
            a.detector, l.samples, played.sent, l.matched, cap.drops, l.p50_us, l.p99_us, l.max_us,
            e.matched, e.samples, e.p50_us, e.p99_us, e.max_us, r50, r99,
            inputs.len(), NAV_FRAMES, ec.p50_us, ec.p99_us, ratio(l.p50_us, ec.p50_us), ratio(l.p99_us, ec.p99_us)
        );
    }
    if !ended.status.success() {
        bail!("the daemon exited with {}:\n{}", ended.status, ended.log);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rinsw::can::codec::imu_encoder::ImuEncoder;
    use rinsw::can::codec::nav::NavEncoder;
    use rinsw::nav::imu::ImuSample;
    use rinsw::pipeline::{InitMode, InitPose, Pipeline, PipelineConfig};

    /// Input groups and their output cycles, interleaved as on a bus, with known delays.
    #[test]
    fn latencies_pair_samples_with_their_output_cycle() {
        let db = Database::builtin().expect("dbc");
        let mut enc = ImuEncoder::new(&db, &CodecConfig::default()).expect("encoder");
        let mut nav = NavEncoder::new(&db, Default::default()).expect("nav encoder");
        let mut pipeline = Pipeline::new(
            PipelineConfig::default(),
            Box::new(rinsw::detector::NoDetector),
            InitMode::Stop(InitPose::Fixed {
                yaw: 0.0,
                position: Vector3::zeros(),
            }),
        );
        let mut frames = Vec::new();
        let delays_us = [100.0, 300.0, 200.0, 400.0];
        for (k, delay_us) in delays_us.iter().enumerate() {
            let s = ImuSample::new(
                1.0 + 0.01 * k as f64,
                Vector3::zeros(),
                Vector3::new(0.0, 0.0, 9.80665),
            );
            let t_in = 100.0 + k as f64 * 0.01;
            for f in enc.encode(&s).expect("encode").frames() {
                frames.push((t_in, *f));
            }
            let out = pipeline.step(&s).expect("valid");
            let cycle = nav.encode(
                &out,
                pipeline.counters(),
                rinsw::detector::DetectorKind::None,
            );
            if k == 2 {
                continue; // an output cycle lost on the bus
            }
            for f in cycle {
                frames.push((t_in + delay_us * 1e-6, f));
            }
        }
        let l = latencies(&frames, &db).expect("latencies");
        assert_eq!((l.samples, l.matched), (4, 3));
        assert!((l.p50_us - 300.0).abs() < 1e-3, "{l:?}");
        assert!((l.max_us - 400.0).abs() < 1e-3, "{l:?}");
        assert!((l.p99_us - 400.0).abs() < 1e-3, "{l:?}");
    }

    /// The echo's answers against the trigger frame before each; other frames ignored, an
    /// unanswered trigger counted but not matched.
    #[test]
    fn echo_latencies_pair_each_answer_with_its_trigger() {
        let trigger = (0x100, false);
        let f = |id: u32, ext: bool| CanFrame::new(id, ext, &[1, 2]).expect("frame");
        let frames = [
            (1.000, f(0x100, false)),
            (1.0002, f(0x200, false)),
            (1.0005, f(ECHO_ID, true)),
            (1.010, f(0x100, false)), // never answered
            (1.020, f(0x100, false)),
            (1.0201, f(ECHO_ID, true)),
        ];
        let e = echo_latencies(&frames, trigger, 1);
        assert_eq!((e.samples, e.matched), (3, 2));
        assert!((e.p50_us - 100.0).abs() < 1e-3, "{e:?}");
        assert!((e.max_us - 500.0).abs() < 1e-3, "{e:?}");
        // Answers of two frames: the second one ends the answer.
        let frames = [
            (2.000, f(0x100, false)),
            (2.0001, f(ECHO_ID, true)),
            (2.0003, f(ECHO_ID, true)),
        ];
        let e = echo_latencies(&frames, trigger, 2);
        assert_eq!((e.samples, e.matched), (1, 1));
        assert!((e.p50_us - 300.0).abs() < 1e-3, "{e:?}");
    }

    #[test]
    fn the_completing_frame_is_the_last_of_each_sample() {
        let db = Database::builtin().expect("dbc");
        let mut enc = ImuEncoder::new(&db, &CodecConfig::default()).expect("encoder");
        let samples: Vec<ImuSample> = (0..5)
            .map(|k| ImuSample::new(0.01 * k as f64, Vector3::zeros(), Vector3::z() * 9.8))
            .collect();
        let iface = Iface::new("can0").expect("iface");
        let records = enc.log_records(&samples, iface).expect("records");
        let last = records.last().expect("frames").frame;
        assert!(records.len() > samples.len(), "several frames per sample");
        assert_eq!(completing_id(&records), Some((last.id, last.extended)));
    }
}
