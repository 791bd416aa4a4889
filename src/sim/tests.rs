//! Tests of the simulator: discrete consistency with the filter's propagation, the sensor error
//! statistics, determinism and input checks (the motion profiles: `tests_profiles.rs`), and
//! the helpers both share.

use super::*;

pub(super) const RATE: f64 = 100.0;

pub(super) fn sim(scenario: &Scenario, errors: &ImuErrors, seed: u64) -> SimDrive {
    simulate(scenario, RATE, errors, seed).expect("valid simulation inputs")
}

/// The paper's Euler propagation (eq:prop1–prop3), sample n applying over [t_n, t_{n+1}].
pub(super) fn propagate(
    rot: &Rotation3<f64>,
    v: &Vector3<f64>,
    p: &Vector3<f64>,
    imu: &ImuSample,
    dt: f64,
) -> (Rotation3<f64>, Vector3<f64>, Vector3<f64>) {
    let rot_next = rot * Rotation3::new(imu.gyro * dt);
    let v_next = v + (rot * imu.acc + GRAVITY) * dt;
    let p_next = p + v * dt;
    (rot_next, v_next, p_next)
}

/// Angle between two attitudes, accurate down to 1e-16 rad (nalgebra's `angle_to` uses an
/// acos that bottoms out at ~1e-8).
pub(super) fn rot_err(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    crate::nav::lie::So3::log(&(a.inverse() * b)).norm()
}

/// Largest error of one propagation step from each true state to the next (attitude, rad;
/// velocity, m/s; position, m), with the drive's own IMU.
pub(super) fn max_step_error(drive: &SimDrive) -> f64 {
    let mut step_err: f64 = 0.0;
    for (k, imu) in drive.imu.iter().enumerate().take(drive.imu.len() - 1) {
        let (a, b) = (&drive.truth[k], &drive.truth[k + 1]);
        let (rot, v, p) = propagate(&a.rot, &a.v, &a.p, imu, b.t - a.t);
        step_err = step_err
            .max(rot_err(&rot, &b.rot))
            .max((v - b.v).norm())
            .max((p - b.p).norm());
    }
    step_err
}

/// Largest change of the true rate between consecutive samples, rad/s.
pub(super) fn max_gyro_jump(drive: &SimDrive) -> f64 {
    drive
        .imu_clean
        .windows(2)
        .map(|w| (w[1].gyro - w[0].gyro).norm())
        .fold(0.0, f64::max)
}

pub(super) fn xyz(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

pub(super) fn deg(x: f64) -> f64 {
    x.to_radians()
}

/// Pitch (nose up positive) of a body → world attitude.
pub(super) fn pitch_up(rot: &Rotation3<f64>) -> f64 {
    -rot.euler_angles().1
}

pub(super) fn rocking_stop() -> Scenario {
    Scenario::builder()
        .stop(2.0)
        .accelerate_to(10.0, 6.0)
        .cruise(5.0)
        .brake_to_stop(6.0)
        .stop(15.0)
        .build()
        .expect("valid scenario")
}

#[test]
fn noise_free_imu_reproduces_the_truth_over_ten_minutes() {
    let scenario = urban_drive(600.0, 7).expect("valid drive");
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    assert_eq!(
        drive.imu, drive.imu_clean,
        "no errors: IMU equals the true (ω, a)"
    );
    assert_eq!(drive.truth.len(), 60_000);

    // One step from each true state lands on the next true state.
    let step_err = max_step_error(&drive);
    assert!(step_err < 1e-12, "one-step error {step_err:e}");

    // Open-loop dead reckoning from the first state, as the filter without updates would do.
    let first = &drive.truth[0];
    let (mut rot, mut v, mut p) = (first.rot, first.v, first.p);
    let (mut max_p, mut max_v, mut max_r): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for (k, imu) in drive.imu.iter().enumerate().take(drive.imu.len() - 1) {
        let dt = drive.imu[k + 1].t - imu.t;
        (rot, v, p) = propagate(&rot, &v, &p, imu, dt);
        let truth = &drive.truth[k + 1];
        max_p = max_p.max((p - truth.p).norm());
        max_v = max_v.max((v - truth.v).norm());
        max_r = max_r.max(rot_err(&rot, &truth.rot));
    }
    let end = drive.truth.last().expect("non-empty");
    println!(
        "10 min open loop: max |dp| {max_p:e} m, |dv| {max_v:e} m/s, |dR| {max_r:e} rad; \
         distance from start {:.0} m",
        end.p.norm()
    );
    // Measured: 2e-8 m, 1e-10 m/s, 6e-15 rad. The floor is rounding: a 1e-15 rad attitude
    // error tilts g by 1e-14 m/s², which grows to ~1e-9 m over 600 s, and so on.
    assert!(max_p < 1e-7 && max_v < 1e-9 && max_r < 1e-13);
}

#[test]
fn level_stationary_imu_reads_gravity_and_no_rate() {
    let drive = sim(
        &urban_drive(60.0, 3).expect("valid drive"),
        &ImuErrors::mti300(),
        9,
    );
    let clean = &drive.imu_clean[..200];
    for s in clean {
        assert!(
            (s.acc - Vector3::new(0.0, 0.0, 9.80665)).norm() < 1e-12,
            "{:?}",
            s.acc
        );
        assert_eq!(s.gyro, Vector3::zeros());
    }
    assert!(drive.truth[..200]
        .iter()
        .all(|s| s.flags.vel && s.flags.ang && s.flags.lat && s.flags.up));
    // With errors: mean over 2 s = truth + initial bias, to within the white-noise average.
    let n = 200.0;
    let e = ImuErrors::mti300();
    let mean_acc = drive.imu[..200].iter().map(|s| s.acc).sum::<Vector3<f64>>() / n;
    let mean_gyro = drive.imu[..200]
        .iter()
        .map(|s| s.gyro)
        .sum::<Vector3<f64>>()
        / n;
    let tol = |sigma: f64| 5.0 * sigma / n.sqrt();
    assert!((mean_acc - Vector3::new(0.0, 0.0, 9.80665) - e.acc_bias0).amax() < tol(e.sigma_acc));
    assert!((mean_gyro - e.gyro_bias0).amax() < tol(e.sigma_gyro));
}

#[test]
fn same_seed_same_drive_other_seed_other_noise() {
    let scenario = urban_drive(120.0, 11).expect("valid drive");
    assert_eq!(scenario, urban_drive(120.0, 11).expect("valid drive"));
    assert_ne!(scenario, urban_drive(120.0, 12).expect("valid drive"));
    let a = sim(&scenario, &ImuErrors::mti300(), 5);
    let b = sim(&scenario, &ImuErrors::mti300(), 5);
    assert_eq!(a, b);
    let c = sim(&scenario, &ImuErrors::mti300(), 6);
    assert_eq!(
        a.truth.iter().map(|s| s.p).collect::<Vec<_>>(),
        c.truth.iter().map(|s| s.p).collect::<Vec<_>>()
    );
    assert_ne!(a.imu, c.imu);
}

#[test]
fn error_statistics_match_the_configured_sigmas() {
    let scenario = urban_drive(600.0, 2).expect("valid drive");
    let e = ImuErrors {
        sigma_gyro_bias_rw: 1e-3,
        sigma_acc_bias_rw: 1e-2,
        ..ImuErrors::mti300()
    };
    let drive = sim(&scenario, &e, 4);
    let t = &drive.truth;
    assert_eq!(t[0].gyro_bias, e.gyro_bias0);
    assert_eq!(t[0].acc_bias, e.acc_bias0);
    let std = |xs: &[f64]| {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64;
        (m, var.sqrt())
    };
    // 180 000 draws each: the sample std is within 0.5 % of σ with overwhelming probability;
    // 2 % also catches a σ·dt vs σ·√dt mix-up or a missing axis.
    let check = |name: &str, xs: Vec<f64>, sigma: f64| {
        let (m, s) = std(&xs);
        assert!(
            (s / sigma - 1.0).abs() < 0.02,
            "{name}: std {s:e} vs σ {sigma:e}"
        );
        assert!(
            m.abs() < 5.0 * sigma / (xs.len() as f64).sqrt(),
            "{name}: mean {m:e}"
        );
    };
    let dt = 1.0 / RATE;
    let white_g = (0..t.len())
        .flat_map(|k| xyz(drive.imu[k].gyro - drive.imu_clean[k].gyro - t[k].gyro_bias));
    check("gyro white noise", white_g.collect(), e.sigma_gyro);
    let white_a =
        (0..t.len()).flat_map(|k| xyz(drive.imu[k].acc - drive.imu_clean[k].acc - t[k].acc_bias));
    check("acc white noise", white_a.collect(), e.sigma_acc);
    let walk_g = t
        .windows(2)
        .flat_map(|w| xyz(w[1].gyro_bias - w[0].gyro_bias));
    check(
        "gyro bias walk",
        walk_g.collect(),
        e.sigma_gyro_bias_rw * dt,
    );
    let walk_a = t
        .windows(2)
        .flat_map(|w| xyz(w[1].acc_bias - w[0].acc_bias));
    check("acc bias walk", walk_a.collect(), e.sigma_acc_bias_rw * dt);
}

#[test]
fn mti300_bias_walk_stays_near_the_datasheet_bias_stability() {
    let drive = sim(
        &urban_drive(600.0, 8).expect("valid drive"),
        &ImuErrors::mti300(),
        3,
    );
    let (first, last) = (&drive.truth[0], drive.truth.last().expect("non-empty"));
    let dg = (last.gyro_bias - first.gyro_bias).amax();
    let da = (last.acc_bias - first.acc_bias).amax();
    // 1-σ over 10 min: 4.9e-5 rad/s and 1.5e-4 m/s²; 5σ bounds.
    assert!(dg < 2.5e-4 && dg > 0.0, "gyro bias drift {dg:e}");
    assert!(da < 7.5e-4 && da > 0.0, "acc bias drift {da:e}");
}

#[test]
fn to_sequence_carries_every_truth_sample() {
    let drive = sim(&rocking_stop(), &ImuErrors::mti300(), 1);
    let seq = drive.to_sequence("sim-stop");
    assert_eq!(
        (seq.name.as_str(), seq.source.as_str()),
        ("sim-stop", "sim")
    );
    assert_eq!(seq.imu, drive.imu);
    assert_eq!(seq.gt.len(), drive.truth.len());
    for (g, s) in seq.gt.iter().zip(&drive.truth) {
        let q = g.q.expect("attitude known");
        assert!(rot_err(&q.to_rotation_matrix(), &s.rot) < 1e-12);
        assert_eq!((g.t, g.p, g.v), (s.t, s.p, s.v));
    }
}

#[test]
fn invalid_inputs_are_refused_with_the_reason() {
    let moving_stop = Scenario::builder()
        .accelerate_to(5.0, 2.0)
        .stop(1.0)
        .build();
    assert!(matches!(
        moving_stop,
        Err(ScenarioError::NotStopped { index: 1, .. })
    ));
    let parked_turn = Scenario::builder().stop(1.0).turn(1.0, 10.0).build();
    assert!(matches!(
        parked_turn,
        Err(ScenarioError::NotMoving { index: 1, .. })
    ));
    let nan = Scenario::builder().stop(f64::NAN).build();
    assert!(matches!(
        nan,
        Err(ScenarioError::BadParameter {
            what: "duration",
            ..
        })
    ));
    assert!(matches!(
        Scenario::builder().build(),
        Err(ScenarioError::Empty)
    ));
    assert!(urban_drive(-1.0, 0).is_err());
    let ok = rocking_stop();
    assert_eq!(
        simulate(&ok, 0.0, &ImuErrors::none(), 0),
        Err(SimError::BadRate(0.0))
    );
    let neg = ImuErrors {
        sigma_acc: -1.0,
        ..ImuErrors::none()
    };
    assert!(matches!(
        simulate(&ok, RATE, &neg, 0),
        Err(SimError::BadErrors {
            what: "sigma_acc",
            ..
        })
    ));
    let msg = Scenario::builder()
        .stop(1.0)
        .bump(0.05, 3.0)
        .build()
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("segment 1") && msg.contains("accelerate first"),
        "{msg}"
    );
}

#[test]
fn the_output_low_pass_follows_a_step_with_its_time_constant_and_restarts_after_a_gap() {
    // A 1 m/s² step at 100 Hz through 10 Hz: 1 − e^(−t/RC) (discretised), RC = 15.9 ms.
    let mut samples: Vec<ImuSample> = (0..40)
        .map(|k| {
            let t = k as f64 * 0.01;
            let x = if k == 0 { 0.0 } else { 1.0 };
            ImuSample::new(t, Vector3::new(x, 0.0, 0.0), Vector3::new(0.0, x, 0.0))
        })
        .collect();
    // A 1 s hole after sample 29: the sample after it is taken as it is.
    for s in &mut samples[30..] {
        s.t += 1.0;
        s.gyro.x = 5.0;
    }
    low_pass(&mut samples, 10.0);
    let a = 0.01 / (1.0 / (2.0 * std::f64::consts::PI * 10.0) + 0.01);
    for (k, s) in samples.iter().enumerate().take(30).skip(1) {
        let want = 1.0 - (1.0 - a).powi(k as i32);
        assert!(
            (s.gyro.x - want).abs() < 1e-12 && (s.acc.y - want).abs() < 1e-12,
            "{k}"
        );
    }
    // Five time constants (8 samples) in, it has all but 2 % of the step.
    assert!(samples[8].gyro.x > 0.97 && samples[2].gyro.x < 0.7);
    assert_eq!(samples[30].gyro.x, 5.0);
}
