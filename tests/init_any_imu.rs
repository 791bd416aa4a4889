//! Initialisation that does not depend on the learned detector: the static test finds the
//! first stop on every IMU of `../shared/data` (KITTI's OXTS, WID's Xsens DOT, the NUANCE
//! car's VN-100) and on simulated IMUs from consumer MEMS to navigation grade; it refuses a
//! drive that never stops (comma2k19's highway) and a stop too short to align on, and says so.
//! Until it has found the IMU still, the learned detector's stop calls do not act either.

mod shared_data;

use nalgebra::Vector3;
use rinsw::dataset::{self, Sequence};
use rinsw::detector::spec::DetectorSpec;
use rinsw::detector::DetectorKind;
use rinsw::detector::NoDetector;
use rinsw::output::Status;
use rinsw::pipeline::{InitMode, InitPose, Pipeline, PipelineConfig};
use rinsw::replay::{self, InitChoice, Method};
use rinsw::sim::{self, ImuErrors, ImuModel, Scenario, VibrationSpec};

/// Run the pipeline (no detector) and return the run.
fn run(seq: &Sequence) -> replay::Run {
    replay::run(
        seq,
        Method::Imu,
        &DetectorSpec::new(DetectorKind::None),
        InitChoice::Stop,
        &PipelineConfig::default(),
        &mut |_, _| {},
    )
    .expect("run")
}

/// Median truth speed over [t0, t1] (horizontal: GNSS truth has a noisy height; the median:
/// GNSS differences glitch, WID trial04's first row reads 1.07 m/s in a stop).
fn median_speed(seq: &Sequence, t0: f64, t1: f64) -> f64 {
    let mut v: Vec<f64> = seq
        .gt
        .iter()
        .filter(|g| g.t >= t0 && g.t <= t1)
        .map(|g| g.v.xy().norm())
        .filter(|v| v.is_finite())
        .collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Initialises on a stop of every drive of `source` (those that have one where the filter
/// must start stopped, `only_starting_stopped`), where the truth is slower than `max_v`.
fn initialises_on_stops(source: &str, probe: &str, max_v: f64, only_starting_stopped: bool) {
    initialises_on_stops_of(source, probe, max_v, only_starting_stopped, None);
}

/// The same, with the IMU low-passed at `cutoff_hz` first, if given.
fn initialises_on_stops_of(
    source: &str,
    probe: &str,
    max_v: f64,
    only_starting_stopped: bool,
    cutoff_hz: Option<f64>,
) {
    let Some(root) = shared_data::dir(source, probe) else {
        return;
    };
    let mut dirs: Vec<_> = std::fs::read_dir(&root)
        .expect("source folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("imu.csv").is_file())
        .collect();
    dirs.sort();
    let mut checked = 0;
    for dir in dirs {
        let mut seq = dataset::load(&dir).expect("drive");
        if only_starting_stopped && !replay::starts_stopped(&seq.gt) {
            continue;
        }
        if let Some(fc) = cutoff_hz {
            sim::low_pass(&mut seq.imu, fc);
        }
        let r = run(&seq);
        let al = r.alignment.unwrap_or_else(|| {
            panic!(
                "{}: {}",
                seq.name,
                r.never_initialised(&PipelineConfig::default())
                    .unwrap_or_default()
            )
        });
        let v = median_speed(&seq, al.t_end - al.duration_s, al.t_end);
        let filtered = cutoff_hz.map_or(String::new(), |fc| format!(" low-passed at {fc} Hz"));
        println!(
            "{source}/{}{filtered}: initialised at {:.1} s on a {:.1} s stop (truth median {v:.2} m/s)",
            seq.name, al.t_end, al.duration_s
        );
        // NaN: the truth starts after the stop (WID's GNSS log starts up to 18 s late).
        assert!(
            v.is_nan() || v <= max_v,
            "{}: aligned while moving at {v} m/s",
            seq.name
        );
        checked += usize::from(!v.is_nan());
        // The at-rest reference is that stop's signature, or a later stop's if that one's
        // noise was coloured (a filtered IMU may have none).
        match r.reference {
            Some(reference) => {
                assert!((reference.t - al.t_end).abs() < 1e-9 || reference.t > al.t_end)
            }
            None => assert!(cutoff_hz.is_some(), "{}: no reference", seq.name),
        }
        // Roll and pitch, where the truth has an attitude: the OXTS frame is the car's.
        if let Some(g) = seq.gt.iter().find(|g| g.t >= al.t_end) {
            if let Some(q) = g.q {
                let (roll, pitch) = al.roll_pitch();
                let (tr, tp, _) = q.euler_angles();
                let err = (roll - tr).abs().max((pitch - tp).abs()).to_degrees();
                assert!(err < 0.5, "{}: roll/pitch off by {err}°", seq.name);
            }
        }
    }
    assert!(
        checked > 0,
        "no drive of {source} could be checked against its truth"
    );
}

#[test]
fn initialises_on_the_first_stop_of_kitti_drives_that_start_stopped() {
    initialises_on_stops("kitti", "2011_09_26_drive_0084/imu.csv", 0.2, true);
}

#[test]
fn initialises_on_the_first_stop_of_kitti_drives_that_start_stopped_filtered_to_10_and_4_hz() {
    // Filtered, the OXTS's stops read log10 R = 0.6–1.1: only the coloured branch finds them.
    for fc in [10.0, 4.0] {
        initialises_on_stops_of(
            "kitti",
            "2011_09_26_drive_0084/imu.csv",
            0.2,
            true,
            Some(fc),
        );
    }
}

#[test]
fn initialises_on_a_stop_of_every_wid_trial() {
    // The Xsens DOT idles with 0.1–0.8 m/s² of vibration: no variance threshold fits it.
    initialises_on_stops("wid", "trial09/imu.csv", 0.2, false);
}

#[test]
fn initialises_on_a_stop_of_every_vn100_drive() {
    // 40 Hz, 1 Hz consumer GPS truth: its speed jitters up to ~0.5 m/s in a stop.
    initialises_on_stops("vn100", "makise_2019/imu.csv", 0.5, false);
}

#[test]
fn a_drive_that_never_stops_never_initialises_and_says_why() {
    let Some(root) = shared_data::dir("comma2k19", "rav4_highway_60s/imu.csv") else {
        return;
    };
    let seq = dataset::load(&root.join("rav4_highway_60s")).expect("drive");
    // Filtered as a CAN IMU would be, the cruise is no stop either.
    for fc in [10.0, 4.0] {
        let mut filtered = seq.clone();
        sim::low_pass(&mut filtered.imu, fc);
        let r = run(&filtered);
        assert!(
            r.alignment.is_none(),
            "low-passed at {fc} Hz: {:?}",
            r.alignment
        );
    }
    let r = run(&seq);
    assert!(r.alignment.is_none());
    let why = r
        .never_initialised(&PipelineConfig::default())
        .expect("not running");
    println!("comma2k19: {why}");
    assert!(
        why.contains("no stop found") && why.contains("windows of 1.5 s"),
        "{why}"
    );
    // With `auto`, a drive that starts moving starts from the truth instead.
    let auto = replay::run(
        &seq,
        Method::RinsW,
        &DetectorSpec::new(DetectorKind::None),
        InitChoice::Auto,
        &PipelineConfig::default(),
        &mut |_, _| {},
    )
    .expect("run");
    assert_eq!(auto.init, InitChoice::Truth);
    assert!(auto.never_initialised(&PipelineConfig::default()).is_none());
}

#[test]
fn on_a_drive_started_moving_the_learned_detector_acts_once_the_imu_was_seen_at_rest() {
    // KITTI 2011_09_26_drive_0029 starts at 9 m/s from the truth and stands for 5.5 s from
    // 22 s on: until the static test has seen this IMU at rest there, the detector's stop
    // calls do not act; from then on they do.
    let Some(root) = shared_data::dir("kitti", "2011_09_26_drive_0029/imu.csv") else {
        return;
    };
    let seq = dataset::load(&root.join("2011_09_26_drive_0029")).expect("drive");
    let (r, _) = shared_data::run_lstm(&seq, &PipelineConfig::default());
    assert_eq!(r.init, InitChoice::Truth);
    assert!(r.counters.stops_before_rest > 0);
    // Where the scoring path (Table II after rest) says the pipeline had seen the IMU at rest,
    // and the end of the static test's first still window found here on its own (to within
    // one 0.1 s block: after the drive's 50 ms gap at 20 s this finder cuts its blocks one
    // sample apart from the pipeline's).
    let det = rinsw::detector::lstm::LstmDetector::new(
        rinsw::detector::lstm::Model::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/rinsw-default.safetensors"
        )))
        .expect("the shipped model"),
    )
    .expect("detector");
    let (_, at) = replay::pipeline_scores_and_rest(
        &seq.imu,
        Box::new(det),
        rinsw::detector::Thresholds::default(),
    );
    let seen = seq.imu[at.expect("seen at rest")].t;
    let init = rinsw::nav::init::InitConfig::default();
    let mut finder = rinsw::nav::still::StopFinder::new(init.still(), init.min_stop_s);
    let own = seq
        .imu
        .iter()
        .find_map(|s| finder.push(s))
        .expect("a still window")
        .t_end;
    assert!(
        (seen - own).abs() <= 0.1,
        "seen at rest at {seen}, window at {own}"
    );
    assert!((22.0..28.0).contains(&seen), "seen at rest at {seen}");
    let (before, after): (Vec<&rinsw::output::NavOutput>, Vec<_>) =
        r.outputs.iter().partition(|o| o.t < seen);
    let acted = before.iter().find(|o| o.flags.vel || o.flags.ang);
    assert!(acted.is_none(), "seen at rest at {seen}: {acted:?}");
    let stopped = after
        .iter()
        .filter(|o| o.t < 27.0 && (o.flags.vel || o.flags.ang))
        .count();
    assert!(
        stopped > 200,
        "{stopped} samples of the stop flagged after {seen}"
    );
    // Without the rule the shipped model calls that stop before the static test has seen it.
    let mut cfg = PipelineConfig::default();
    cfg.init.detector_waits_for_rest = false;
    let (r, _) = shared_data::run_lstm(&seq, &cfg);
    let early = r
        .outputs
        .iter()
        .filter(|o| o.t < seen && (o.flags.vel || o.flags.ang))
        .count();
    assert!(early > 0, "no stop call before {seen}");
    assert_eq!(r.counters.stops_before_rest, 0);
}

/// An urban drive (first stop 2–5 s) with `errors` in a car that vibrates like `car`'s.
fn sim_drive(errors: &ImuErrors, car: &str, rate: f64, seed: u64) -> sim::SimDrive {
    let scenario = sim::urban_drive(120.0, seed).expect("scenario");
    let model = ImuModel {
        vibration: Some(VibrationSpec::builtin(car).expect("shipped spectra")),
        ..ImuModel::clean(*errors)
    };
    sim::simulate_imu(&scenario, rate, &model, seed).expect("simulate")
}

#[test]
fn initialises_on_simulated_imus_of_three_grades() {
    for (grade, errors, car, rate) in [
        ("consumer MEMS", ImuErrors::consumer(), "wid", 100.0),
        ("MTi-300", ImuErrors::mti300(), "vn100", 40.0),
        ("navigation grade", ImuErrors::navigation(), "kitti", 200.0),
    ] {
        let drive = sim_drive(&errors, car, rate, 11);
        let seq = drive.to_sequence("sim");
        let r = run(&seq);
        let al = r
            .alignment
            .unwrap_or_else(|| panic!("{grade}: no stop found"));
        let truth = drive
            .truth
            .iter()
            .find(|s| s.t >= al.t_end - 1e-9)
            .expect("truth at the alignment");
        assert!(truth.v.norm() < 1e-6, "{grade}: aligned while moving");
        let (roll, pitch) = al.roll_pitch();
        let (tr, tp, _) = truth.rot.euler_angles();
        // An accelerometer bias b tilts the alignment by b/g; the rest is noise and
        // vibration averaged over the stop.
        let tol = (errors.acc_bias0.norm() / 9.8 + 2e-3).to_degrees();
        let err = (roll - tr).abs().max((pitch - tp).abs()).to_degrees();
        assert!(
            err < tol,
            "{grade}: roll/pitch off by {err}° (tolerance {tol}°)"
        );
        let bias_err = (al.mean_gyro - truth.gyro_bias).norm();
        let spread = r.reference.expect("reference").gyro_spread();
        assert!(
            bias_err < 5.0 * spread / (al.samples as f64).sqrt() + 1e-6,
            "{grade}: gyro bias off by {bias_err} rad/s"
        );
        println!(
            "{grade} at {rate} Hz: aligned at {:.2} s, roll/pitch within {err:.4}°",
            al.t_end
        );
    }
}

#[test]
fn a_stop_too_short_to_align_on_is_passed_over() {
    // Drive off at once, stop for 1.2 s (< the 1.5 s window), drive on, stop for 4 s.
    let scenario = Scenario::builder()
        .stop(0.2)
        .accelerate_to(8.0, 6.0)
        .cruise(4.0)
        .brake_to_stop(5.0)
        .stop(1.2)
        .accelerate_to(8.0, 6.0)
        .cruise(3.0)
        .brake_to_stop(5.0)
        .stop(4.0)
        .build()
        .expect("scenario");
    // A real car's vibration (the NUANCE car's, measured): a perfectly smooth simulated cruise
    // reads like a stop to any IMU-only test.
    let model = ImuModel {
        vibration: VibrationSpec::builtin("vn100"),
        ..ImuModel::clean(ImuErrors::mti300())
    };
    let drive = sim::simulate_imu(&scenario, 100.0, &model, 3).expect("simulate");
    let short_stop_end = 0.2 + 6.0 + 4.0 + 5.0 + 1.2;
    let mut p = Pipeline::new(
        PipelineConfig::default(),
        Box::new(NoDetector),
        InitMode::Stop(InitPose::Fixed {
            yaw: 0.0,
            position: Vector3::zeros(),
        }),
    );
    let mut first_running = None;
    for s in &drive.imu {
        let out = p.step(s).expect("valid");
        if out.status == Status::Running && first_running.is_none() {
            first_running = Some(out.t);
        }
    }
    let t = first_running.expect("initialised on the second stop");
    assert!(
        t > short_stop_end + 14.0,
        "initialised at {t} s, on the 1.2 s stop that ends at {short_stop_end} s"
    );
    let al = p.alignment().expect("aligned");
    let truth = drive.truth.iter().find(|s| s.t >= al.t_end).expect("truth");
    assert!(truth.v.norm() < 1e-6);
}
