use super::*;
use crate::detector::{NoDetector, Scores};
use crate::nav::imu::GRAVITY;
use crate::nav::init::InitConfig;
use nalgebra::Rotation3;

fn rest(t: f64) -> ImuSample {
    ImuSample::new(t, Vector3::new(0.001, 0.0, 0.0), -GRAVITY)
}

fn pipeline() -> Pipeline {
    let init = InitMode::Stop(InitPose::Fixed {
        yaw: 0.5,
        position: Vector3::new(1.0, 2.0, 0.0),
    });
    Pipeline::new(PipelineConfig::default(), Box::new(NoDetector), init)
}

#[test]
fn initialises_on_a_stop_then_runs() {
    let mut p = pipeline();
    let first = p.step(&rest(0.0)).expect("valid");
    assert_eq!(first.status, Status::Initialising);
    let mut out = first;
    for k in 1..=150 {
        out = p.step(&rest(k as f64 * 0.01)).expect("valid");
    }
    assert_eq!(out.status, Status::Running);
    assert!((out.state.gyro_bias.x - 0.001).abs() < 1e-9);
    assert!((out.state.chi.p - Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-3);
}

#[test]
fn a_resumed_state_is_carried_over_the_restart_on_the_same_clock() {
    let mut x = NavState {
        chi: crate::nav::lie::Se23::identity(),
        gyro_bias: Vector3::new(1e-4, 0.0, 0.0),
        acc_bias: Vector3::zeros(),
        mount: nalgebra::Rotation3::identity(),
        slip: Default::default(),
    };
    x.chi.v = Vector3::new(10.0, 0.0, 0.0);
    let p0 = Cov::identity() * 1e-4;
    let cruise = |t: f64| ImuSample::new(t, Vector3::new(1e-4, 0.0, 0.0), -GRAVITY);
    let resumed = |first: f64| {
        let init = InitMode::Resume(Box::new((x, p0)), 100.0);
        let mut p = Pipeline::new(PipelineConfig::default(), Box::new(NoDetector), init);
        p.step(&cruise(first)).expect("valid")
    };
    // Saved at 100 s, first sample 0.5 s later: 5 m further east, biases kept.
    let out = resumed(100.5);
    assert_eq!(out.status, Status::Running);
    assert!(
        (out.state.chi.p - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-6,
        "{}",
        out.state.chi.p
    );
    assert_eq!(out.state.gyro_bias, x.gyro_bias);
    // An IMU clock that restarted (earlier time) or a long outage: the saved state as is.
    for first in [3.0, 100.0 + 60.0] {
        let out = resumed(first);
        assert_eq!(out.state.chi.p, Vector3::zeros(), "first sample at {first}");
        assert_eq!(out.state.chi.v, x.chi.v);
    }
}

#[test]
fn a_warm_start_keeps_the_mounting_and_reports_the_vehicle_frame() {
    // Saved: an IMU turned by (2, −3, 4)° in a vehicle heading 30° east of north at 10 m/s.
    let mount =
        Rotation3::from_euler_angles(2f64.to_radians(), -3f64.to_radians(), 4f64.to_radians());
    let vehicle = Rotation3::from_euler_angles(0.0, 0.0, 60f64.to_radians());
    let x = NavState {
        chi: crate::nav::lie::Se23::new(
            vehicle * mount,
            vehicle * Vector3::new(10.0, 0.0, 0.0),
            Vector3::zeros(),
        ),
        gyro_bias: Vector3::zeros(),
        acc_bias: Vector3::zeros(),
        mount,
        slip: Default::default(),
    };
    let mut p0 = Cov::identity() * 1e-6;
    p0.fixed_view_mut::<3, 3>(crate::nav::iekf::MOUNT, crate::nav::iekf::MOUNT)
        .fill_diagonal(1e-4);
    let init = InitMode::Resume(Box::new((x, p0)), 50.0);
    // The configured mounting (square) plays no part: the saved one is kept.
    let mut p = Pipeline::new(PipelineConfig::default(), Box::new(NoDetector), init);
    // The IMU reads gravity and nothing else, in its own frame.
    let f = (vehicle * mount).inverse() * -GRAVITY;
    let out = p
        .step(&ImuSample::new(50.01, Vector3::zeros(), f))
        .expect("valid");
    assert_eq!(out.status, Status::Running);
    assert!(out.state.mount.angle_to(&mount) < 1e-9);
    assert!(out.state.vehicle_attitude().angle_to(&vehicle) < 1e-6);
    let v = out.state.vehicle_velocity();
    assert!((v - Vector3::new(10.0, 0.0, 0.0)).amax() < 1e-3, "{v}");
    // In the IMU's own frame the same velocity has a lateral and a vertical part.
    let vi = out.state.imu_velocity();
    assert!(vi.y.abs() > 0.5 && vi.z.abs() > 0.4, "{vi}");
    assert!(out.mount_estimated);
    assert!((out.sigma[crate::nav::iekf::MOUNT] - 1e-2).abs() < 1e-4);
}

#[test]
fn a_drive_that_starts_moving_waits_for_its_first_stop() {
    let mut p = pipeline();
    // 5 s of driving: a varying specific force the variance test cannot call a stop.
    for k in 0..500 {
        let mut s = rest(k as f64 * 0.01);
        s.acc.x = (k as f64 * 0.07).sin();
        let out = p.step(&s).expect("valid");
        assert_eq!(out.status, Status::Initialising, "sample {k}");
    }
    let mut out = None;
    for k in 500..700 {
        out = Some(p.step(&rest(k as f64 * 0.01)).expect("valid"));
    }
    assert_eq!(out.map(|o| o.status), Some(Status::Running));
    let al = p.alignment().copied().expect("aligned on the stop");
    // The 1.5 s window of the static test, from the first still sample at 5 s.
    assert!(al.t_end >= 6.5 && al.t_end < 6.6, "aligned at {}", al.t_end);
    let search = *p.stop_search();
    assert!(search.still >= 1 && search.windows > search.still);
    assert_eq!(p.reference().map(|r| r.t), Some(al.t_end));
}

/// Flags a stop (z^VEL) over `[from, to)`, nothing else.
struct StopBetween(f64, f64);

impl Detector for StopBetween {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Oracle
    }
    fn step(&mut self, s: &ImuSample) -> Scores {
        let vel = s.t >= self.0 && s.t < self.1;
        Scores::from_flags(MotionFlags {
            vel,
            ..MotionFlags::NONE
        })
    }
    fn reset(&mut self) {}
    fn set_reference(&mut self, _r: &RestSignature) {}
}

/// Cruising east at 10 m/s, sure of it, with a detector that calls a stop over
/// [from, to).
fn cruise_with_stop(cfg: PipelineConfig, from: f64, to: f64) -> Pipeline {
    let x = NavState {
        chi: crate::nav::lie::Se23::new(
            Rotation3::identity(),
            Vector3::new(10.0, 0.0, 0.0),
            Vector3::zeros(),
        ),
        gyro_bias: Vector3::zeros(),
        acc_bias: Vector3::zeros(),
        mount: Rotation3::identity(),
        slip: Default::default(),
    };
    // Its speed to 0.3 m/s: a stop is 30σ away.
    let mut p0 = Cov::identity() * 1e-4;
    p0.fixed_view_mut::<3, 3>(crate::nav::iekf::VEL, crate::nav::iekf::VEL)
        .fill_diagonal(0.09);
    let init = InitMode::Given(Box::new((x, p0)));
    Pipeline::new(cfg, Box::new(StopBetween(from, to)), init)
}

/// Road vibration: a specific force the static test cannot call still.
fn vibrating(t: f64) -> ImuSample {
    let mut s = rest(t);
    s.acc.x = (t * 7.0).sin();
    s
}

#[test]
fn a_stop_the_filters_speed_refutes_is_refused_while_it_does() {
    let mut p = cruise_with_stop(PipelineConfig::default(), 1.0, 2.0);
    let mut during = Vec::new();
    for k in 0..300 {
        let out = p.step(&vibrating(k as f64 * 0.01)).expect("valid");
        if (1.0..2.0).contains(&out.t) {
            during.push(out.flags.vel);
        }
    }
    assert_eq!(p.counters().stops_refused, 1);
    assert!(during.iter().all(|v| !v), "z^VEL reaches the filter");
    // Neither frozen nor zeroed: still cruising.
    let f = p.filter().expect("running");
    assert!((f.x.chi.v.x - 10.0).abs() < 0.5, "{}", f.x.chi.v);
    assert!((f.x.chi.p.x - 30.0).abs() < 1.0, "{}", f.x.chi.p);
    // With the gate off (the paper's behaviour), the same stop is taken.
    let mut cfg = PipelineConfig::default();
    cfg.filter.measurement.stop_gate_nis = f64::INFINITY;
    let mut p = cruise_with_stop(cfg, 1.0, 2.0);
    for k in 0..300 {
        p.step(&vibrating(k as f64 * 0.01)).expect("valid");
    }
    assert_eq!(p.counters().stops_refused, 0);
    let f = p.filter().expect("running");
    assert!(
        f.x.chi.v.x < 5.0,
        "the stop zeroed the speed: {}",
        f.x.chi.v
    );
}

#[test]
fn a_stop_flagged_from_the_first_sample_is_judged_once_there_is_a_filter() {
    // A given start at 10 m/s whose very first sample is flagged: the filter is built on
    // that sample, and the stop is judged at the next one.
    let mut p = cruise_with_stop(PipelineConfig::default(), 0.0, 1.0);
    for k in 0..200 {
        p.step(&vibrating(k as f64 * 0.01)).expect("valid");
    }
    assert_eq!(p.counters().stops_refused, 1);
    let f = p.filter().expect("running");
    assert!((f.x.chi.v.x - 10.0).abs() < 0.5, "{}", f.x.chi.v);
}

#[test]
fn a_stop_called_while_the_car_still_brakes_is_taken_once_its_speed_is_down() {
    // Braking at 3 m/s² from 10 m/s (standing from 3.33 s on), and the detector calls the
    // stop at 1 s, at 7 m/s. The IMU keeps shaking: the static test never finds it still.
    let mut p = cruise_with_stop(PipelineConfig::default(), 1.0, 8.0);
    let stopped_at = 10.0 / 3.0;
    let mut first_taken = None;
    for k in 0..800 {
        let t = k as f64 * 0.01;
        let mut s = vibrating(t);
        if t < stopped_at {
            s.acc.x -= 3.0;
        }
        let out = p.step(&s).expect("valid");
        if out.flags.vel && first_taken.is_none() {
            first_taken = Some((t, p.filter().map(|f| f.x.chi.v.x)));
        }
    }
    assert_eq!(p.counters().stops_refused, 1);
    let (t, v) = first_taken.expect("the stop was taken");
    // Taken before the car stands, once speed² / (σ² + σ_gate²) ≤ 10.83: σ, the filter's
    // own, has grown to about 1 m/s by then (nothing here measures the speed), so about
    // 3.3 m/s.
    let v = v.expect("running");
    assert!(t > 1.0 && t < stopped_at, "taken at {t}");
    assert!(v > 1.0 && v < 4.0, "taken at {v} m/s");
    let f = p.filter().expect("running");
    assert!(f.x.chi.v.norm() < 0.3, "{}", f.x.chi.v);
}

#[test]
fn the_static_test_overrules_a_refused_stop() {
    // The filter believes the car cruises on, but the IMU is still from 1 s on (its speed
    // is confidently wrong): once the static test finds a still window, the stop holds.
    let mut p = cruise_with_stop(PipelineConfig::default(), 1.0, 4.0);
    let mut first_taken = None;
    for k in 0..400 {
        let t = k as f64 * 0.01;
        let s = if t < 1.0 { vibrating(t) } else { rest(t) };
        let out = p.step(&s).expect("valid");
        if out.flags.vel && first_taken.is_none() {
            first_taken = Some(t);
        }
    }
    assert_eq!(p.counters().stops_refused, 1);
    let t = first_taken.expect("the stop was taken");
    // One static window (min_stop_s) after the IMU went still.
    let min = InitConfig::default().min_stop_s;
    assert!((t - 1.0 - min).abs() < 0.05, "taken at {t}");
    let f = p.filter().expect("running");
    assert!(f.x.chi.v.norm() < 1.0, "{}", f.x.chi.v);
}

/// A learned detector's stop call (z^VEL and z^ANG) over `[from, to)`: it waits for the
/// IMU to be seen at rest.
struct LearnedStopBetween(f64, f64);

impl Detector for LearnedStopBetween {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Lstm
    }
    fn step(&mut self, s: &ImuSample) -> Scores {
        let on = s.t >= self.0 && s.t < self.1;
        Scores::from_flags(MotionFlags {
            vel: on,
            ang: on,
            ..MotionFlags::NONE
        })
    }
    fn reset(&mut self) {}
    fn waits_for_rest(&self) -> bool {
        true
    }
}

/// The cruise of [`cruise_with_stop`], with a learned detector's stop call over [1, 4) s.
fn cruise_with_learned_stop(cfg: PipelineConfig) -> Pipeline {
    let mut p = cruise_with_stop(cfg, 0.0, 0.0);
    p.detector = Box::new(LearnedStopBetween(1.0, 4.0));
    p
}

#[test]
fn a_learned_detectors_stop_calls_wait_until_the_imu_is_seen_at_rest() {
    // Shaking all along: the static test never sees this IMU at rest, and the call never
    // acts, not even to be judged by the stop gate; it is counted once, and its scores are
    // reported as they are.
    let mut p = cruise_with_learned_stop(PipelineConfig::default());
    for k in 0..500 {
        let out = p.step(&vibrating(k as f64 * 0.01)).expect("valid");
        assert!(!out.flags.vel && !out.flags.ang, "at {}", out.t);
        let called = (1.0..4.0).contains(&out.t);
        assert_eq!(out.scores.0[0] == 1.0, called, "at {}", out.t);
    }
    assert_eq!(p.counters().stops_refused, 0);
    assert_eq!(p.counters().stops_before_rest, 1);
    // Without the rule, the same call reaches the gate (which refuses it: 10 m/s).
    let mut cfg = PipelineConfig::default();
    cfg.init.detector_waits_for_rest = false;
    let mut p = cruise_with_learned_stop(cfg);
    let mut ang = false;
    for k in 0..500 {
        ang |= p
            .step(&vibrating(k as f64 * 0.01))
            .expect("valid")
            .flags
            .ang;
    }
    assert_eq!(p.counters().stops_refused, 1);
    assert!(ang, "z^ANG acts");
    // Still from 1 s on: the call acts from the static test's first still window on.
    let mut p = cruise_with_learned_stop(PipelineConfig::default());
    let mut first = None;
    for k in 0..500 {
        let t = k as f64 * 0.01;
        let out = p
            .step(&if t < 1.0 { vibrating(t) } else { rest(t) })
            .expect("valid");
        if out.flags.vel && first.is_none() {
            first = Some(t);
        }
    }
    let t = first.expect("the stop acts once the IMU was seen at rest");
    let min = InitConfig::default().min_stop_s;
    assert!((t - 1.0 - min).abs() < 0.05, "acts from {t}");
    // Held, not refused (with the rule off the gate would refuse it at 1 s).
    assert_eq!(p.counters().stops_refused, 0);
    assert_eq!(p.counters().stops_before_rest, 1);
    // A detector that does not learn its inputs (the oracle here) acts at once.
    let mut p = cruise_with_stop(PipelineConfig::default(), 1.0, 4.0);
    for k in 0..500 {
        p.step(&vibrating(k as f64 * 0.01)).expect("valid");
    }
    assert_eq!(p.counters().stops_refused, 1);
}

#[test]
fn a_resumed_filter_lets_a_learned_detector_act_from_the_start() {
    // A warm start without a reference in the state file (an IMU whose still windows are not
    // white): the saved filter started on a still window of this IMU.
    let mut p = cruise_with_learned_stop(PipelineConfig::default());
    let (x, cov) = match &p.init {
        InitMode::Given(g) => **g,
        other => panic!("{other:?}"),
    };
    p = Pipeline::new(
        PipelineConfig::default(),
        Box::new(LearnedStopBetween(1.0, 4.0)),
        InitMode::Resume(Box::new((x, cov)), -0.01),
    );
    for k in 0..500 {
        p.step(&vibrating(k as f64 * 0.01)).expect("valid");
    }
    assert_eq!(p.counters().stops_refused, 1);
    assert_eq!(p.counters().stops_before_rest, 0);
}

#[test]
fn a_saved_reference_lets_a_learned_detector_act_from_the_start() {
    let w = {
        let mut f = StopFinder::new(InitConfig::default().still(), 1.5);
        (0..200).find_map(|k| f.push(&rest(k as f64 * 0.01)))
    }
    .expect("still");
    let mut p = cruise_with_learned_stop(PipelineConfig::default())
        .with_reference(RestSignature::from_window(&w));
    for k in 0..500 {
        p.step(&vibrating(k as f64 * 0.01)).expect("valid");
    }
    // Judged by the gate (and refused at 10 m/s): it acted.
    assert_eq!(p.counters().stops_refused, 1);
}

/// Records the references it is given; detects nothing.
struct Recorder {
    seen: std::sync::Arc<std::sync::Mutex<Vec<f64>>>,
}

impl Detector for Recorder {
    fn kind(&self) -> DetectorKind {
        DetectorKind::None
    }
    fn step(&mut self, _s: &ImuSample) -> Scores {
        Scores::default()
    }
    fn reset(&mut self) {}
    fn set_reference(&mut self, r: &RestSignature) {
        self.seen.lock().expect("not poisoned").push(r.t);
    }
}

#[test]
fn the_reference_is_the_first_still_window_of_the_session() {
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let init = InitMode::Stop(InitPose::Fixed {
        yaw: 0.0,
        position: Vector3::zeros(),
    });
    let det = Recorder { seen: seen.clone() };
    let mut p = Pipeline::new(PipelineConfig::default(), Box::new(det), init);
    for k in 0..600 {
        p.step(&rest(k as f64 * 0.01)).expect("valid");
    }
    // Initialised at 1.5 s; the many still windows after it change nothing.
    let al = p.alignment().copied().expect("initialised");
    assert!((al.t_end - 1.5).abs() < 0.011, "{}", al.t_end);
    assert!(p.stop_search().still > 10);
    assert_eq!(*seen.lock().expect("not poisoned"), vec![al.t_end]);
    // After a long gap the filter re-initialises, and the new session measures again.
    for k in 0..300 {
        p.step(&rest(100.0 + k as f64 * 0.01)).expect("valid");
    }
    let seen = seen.lock().expect("not poisoned").clone();
    assert_eq!(seen.len(), 2, "{seen:?}");
    assert!((seen[1] - 101.5).abs() < 0.011, "{seen:?}");
}

#[test]
fn a_saved_reference_reaches_the_detector_first_and_holds_until_a_stop_is_seen() {
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let det = Recorder { seen: seen.clone() };
    let w = {
        let mut f = StopFinder::new(InitConfig::default().still(), 1.5);
        (0..200).find_map(|k| f.push(&rest(k as f64 * 0.01)))
    }
    .expect("still");
    let r = RestSignature::from_window(&w);
    let p = Pipeline::new(
        PipelineConfig::default(),
        Box::new(det),
        InitMode::Stop(InitPose::Fixed {
            yaw: 0.0,
            position: Vector3::zeros(),
        }),
    )
    .with_reference(r);
    assert_eq!(p.reference(), Some(&r));
    assert_eq!(*seen.lock().expect("not poisoned"), vec![r.t]);
}

#[test]
fn bad_samples_are_rejected_and_counted_without_touching_the_state() {
    let mut p = pipeline();
    for k in 0..150 {
        p.step(&rest(k as f64 * 0.01)).expect("valid");
    }
    let before = p.filter().map(|f| f.x).expect("running");
    let mut nan = rest(1.5);
    nan.acc.y = f64::NAN;
    assert!(matches!(p.step(&nan), Err(Rejection::NonFinite { .. })));
    assert!(matches!(
        p.step(&rest(1.0)),
        Err(Rejection::TimeNotIncreasing { .. })
    ));
    assert!(matches!(
        p.step(&rest(1.49)),
        Err(Rejection::TimeNotIncreasing { .. })
    ));
    let mut big = rest(1.5);
    big.gyro.z = 100.0;
    assert!(matches!(p.step(&big), Err(Rejection::OutOfRange { .. })));
    assert_eq!(p.filter().map(|f| f.x), Some(before));
    let c = *p.counters();
    assert_eq!(
        (c.rejected_nonfinite, c.rejected_time, c.rejected_range),
        (1, 2, 1)
    );
    assert_eq!(c.accepted, 150);
    // And the next good sample goes on from where it was.
    assert_eq!(p.step(&rest(1.5)).expect("valid").status, Status::Running);
}

#[test]
fn gaps_are_flagged_and_long_gaps_restart_initialisation() {
    let mut p = pipeline();
    for k in 0..150 {
        p.step(&rest(k as f64 * 0.01)).expect("valid");
    }
    let out = p.step(&rest(3.0)).expect("valid");
    assert!(out.gap);
    assert_eq!(out.status, Status::Running);
    let out = p.step(&rest(20.0)).expect("valid");
    assert!(out.gap);
    assert_eq!(out.status, Status::Initialising);
    assert_eq!(p.counters().gaps, 2);
    assert_eq!(p.counters().reinitialisations, 1);
}
