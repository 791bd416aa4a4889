//! Tests of the true motion profiles the simulator produces (paper Sec. III): rocking stops,
//! straight cruise, slip in turns, bumps, slopes, and the urban drive exercising all of them.

use super::tests::*;
use super::*;
use std::f64::consts::FRAC_PI_2;

#[test]
fn rocking_after_the_wheels_stop_gives_zero_velocity_but_not_zero_angular_velocity() {
    let scenario = rocking_stop();
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    let t_stop = 19.0;
    let window = |a: f64, b: f64| {
        drive
            .truth
            .iter()
            .filter(move |s| s.t >= t_stop + a - 1e-9 && s.t < t_stop + b - 1e-9)
    };
    // Wheels stopped: v is exactly 0, yet the body rocks (paper Fig. 2).
    assert!(window(0.0, 15.0).all(|s| s.v == Vector3::zeros() && s.flags.vel));
    let first_second: Vec<_> = window(0.0, 1.0).collect();
    let rotating = first_second.iter().filter(|s| !s.flags.ang).count();
    assert!(
        rotating as f64 > 0.8 * first_second.len() as f64,
        "z_ang = 0 while rocking"
    );
    // Amplitude: the pitch released from the braking dive, 0.3°/(m/s²) · 1.67 m/s² = 0.5°.
    let level = pitch_up(&drive.truth[0].rot);
    let amp = window(0.0, 1.0)
        .map(|s| (pitch_up(&s.rot) - level).abs())
        .fold(0.0, f64::max);
    assert!(
        amp > deg(0.3) && amp < deg(0.8),
        "rocking amplitude {}°",
        amp.to_degrees()
    );
    // Then fully still.
    assert!(window(3.0, 15.0).all(|s| s.flags.ang && s.flags.vel));
    let still = drive.imu_clean.iter().filter(|s| s.t > t_stop + 12.0);
    assert!(still.clone().all(|s| s.gyro == Vector3::zeros()));
    // The wheels really stop at t_stop: moving (z_vel = 0) 0.1 s before.
    assert!(window(-0.1, -0.09).all(|s| !s.flags.vel));
}

#[test]
fn straight_cruise_has_zero_angular_lateral_and_vertical_velocity() {
    let drive = sim(&rocking_stop(), &ImuErrors::none(), 1);
    let cruise: Vec<_> = drive
        .truth
        .iter()
        .filter(|s| s.t > 8.0 && s.t < 13.0)
        .collect();
    assert!(!cruise.is_empty());
    for s in cruise {
        let f = s.flags;
        assert!(!f.vel && f.ang && f.lat && f.up, "t = {}: {f:?}", s.t);
        assert!((s.v.norm() - 10.0).abs() < 1e-12);
    }
    // Cruise at 10 m/s for 5 s, plus the ramps: the distance travelled matches ∫v.
    let p_end = drive.truth.last().expect("non-empty").p;
    // ∫ of the ramps: smootherstep averages 1/2, the stopping law (c = 1) 0.4.
    let expected = 10.0 * 6.0 / 2.0 + 10.0 * 5.0 + 10.0 * 6.0 * (1.0 - 0.4);
    assert!(
        (p_end.norm() - expected).abs() < 0.2,
        "{} vs {expected}",
        p_end.norm()
    );
}

#[test]
fn brisk_turns_slip_outward_and_break_zero_lateral_velocity() {
    // 12 m/s on a 40 m arc: a_lat = 3.6 m/s², slip 0.72°, |v_lat| ≈ 0.15 m/s.
    let scenario = Scenario::builder()
        .stop(2.0)
        .accelerate_to(12.0, 6.0)
        .cruise(2.0)
        .turn(FRAC_PI_2, 40.0)
        .cruise(3.0)
        .build()
        .expect("valid scenario");
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    // Turn from t = 10 s for 90°·40 m / 12 m/s + 1.5 s of ramps; look inside the ramps.
    let (t0, t1) = (10.75, 10.0 + FRAC_PI_2 * 40.0 / 12.0 + 0.75);
    let turn: Vec<_> = drive
        .truth
        .iter()
        .zip(&drive.imu_clean)
        .filter(|(s, _)| s.t > t0 && s.t < t1)
        .collect();
    let slipping = turn.iter().filter(|(s, _)| !s.flags.lat).count();
    assert!(
        slipping > turn.len() / 2,
        "lat = 0 for {slipping} of {} turn samples",
        turn.len()
    );
    for (s, imu) in &turn {
        let v_body = s.rot.inverse() * s.v;
        assert!(
            v_body.y <= 1e-12,
            "left turn: the velocity points outward (right)"
        );
        assert!(imu.gyro.z > 0.0 && !s.flags.ang && s.flags.up);
    }
    // Mid-turn: yaw rate v/R, centripetal acceleration v²/R to the left.
    let (s, imu) = turn[turn.len() / 2];
    assert!(
        (imu.gyro.z - 12.0 / 40.0).abs() < 0.003,
        "yaw rate {}",
        imu.gyro.z
    );
    let a_lat = (s.rot * imu.acc + GRAVITY).dot(&(s.rot * Vector3::y()));
    assert!((a_lat - 3.6).abs() < 0.1, "lateral acceleration {a_lat}");
    // The heading turned by exactly 90°, and the exit is straight again.
    let last = drive.truth.last().expect("non-empty");
    let yaw = last.rot.euler_angles().2;
    assert!((yaw - FRAC_PI_2).abs() < 1e-9, "yaw {yaw}");
    assert!(last.flags.ang && last.flags.lat);
}

#[test]
fn bumps_break_zero_vertical_velocity_and_leave_the_height_unchanged() {
    let scenario = Scenario::builder()
        .stop(1.0)
        .accelerate_to(10.0, 5.0)
        .cruise(1.0)
        .bump(0.03, 4.0)
        .cruise(2.0)
        .build()
        .expect("valid scenario");
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    let bump: Vec<_> = drive
        .truth
        .iter()
        .filter(|s| s.t > 7.0 && s.t < 7.67)
        .collect();
    assert!(bump.iter().any(|s| !s.flags.up), "the heave breaks z_up");
    assert!(bump.iter().any(|s| !s.flags.ang), "and the body pitches");
    assert!(bump.iter().all(|s| s.flags.lat));
    let z_end = drive.truth.last().expect("non-empty").p.z;
    assert!(z_end.abs() < 1e-3, "net height change {z_end}");
}

#[test]
fn slopes_pitch_the_body_with_the_road_and_keep_zero_vertical_velocity() {
    let scenario = Scenario::builder()
        .stop(1.0)
        .accelerate_to(10.0, 5.0)
        .slope(0.05, 4.0)
        .cruise(10.0)
        .build()
        .expect("valid scenario");
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    // (During the pull-away the squat pitch tilts the body against the velocity.)
    assert!(drive
        .truth
        .iter()
        .filter(|s| s.t >= 6.0)
        .all(|s| s.flags.up && s.flags.lat));
    let last = drive.truth.last().expect("non-empty");
    assert!((pitch_up(&last.rot) - 0.05f64.atan()).abs() < 1e-12);
    assert!((last.v.z - 10.0 * 0.05f64.atan().sin()).abs() < 1e-12);
    // Climbing at ~0.5 m/s for ~12 s.
    assert!(last.p.z > 5.0 && last.p.z < 7.0, "climbed {} m", last.p.z);
}

#[test]
fn urban_drive_exercises_every_motion_profile() {
    let scenario = urban_drive(600.0, 7).expect("valid drive");
    assert!((scenario.duration() - 600.0).abs() < 1e-6);
    assert!(matches!(scenario.segments()[0], Segment::Stop { duration } if duration >= 2.0));
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    let count = |f: fn(&MotionFlags) -> bool| drive.truth.iter().filter(|s| f(&s.flags)).count();
    let rocking = count(|f| f.vel && !f.ang);
    let turning_slip = count(|f| !f.ang && !f.lat && !f.vel);
    let heave = count(|f| !f.up);
    let stopped = count(|f| f.vel && f.ang);
    let cruising = count(|f| !f.vel && f.ang && f.lat && f.up);
    println!(
        "rocking {rocking}, slip {turning_slip}, heave {heave}, still {stopped}, cruise {cruising}"
    );
    assert!(rocking > 0 && turning_slip > 0 && heave > 0 && stopped > 0 && cruising > 0);
    let end = drive.truth.last().expect("non-empty");
    assert!(end.flags.vel, "ends stopped");
    // A plausible city drive: a few km, speeds within the design range, stops every minute or so.
    let dist: f64 = drive
        .truth
        .windows(2)
        .map(|w| (w[1].p - w[0].p).norm())
        .sum();
    assert!(dist > 2000.0 && dist < 7000.0, "distance {dist} m");
    assert!(drive.truth.iter().all(|s| s.v.norm() < 15.5));
}

#[test]
fn attitude_is_smooth_so_the_gyro_has_no_jumps() {
    let drive = sim(
        &urban_drive(600.0, 5).expect("valid drive"),
        &ImuErrors::none(),
        1,
    );
    // A C1 attitude gives bounded angular acceleration: |Δω| per 10 ms stays below 0.05 rad/s
    // (5 rad/s², reached over bumps). A C0 join would jump by the full rate.
    let max_jump = max_gyro_jump(&drive);
    assert!(max_jump < 0.05, "max |Δω| = {max_jump}");
    let max_spec = drive
        .imu_clean
        .iter()
        .map(|s| (s.acc.norm() - 9.80665).abs())
        .fold(0.0, f64::max);
    assert!(
        max_spec < 5.0,
        "specific force departs from g by {max_spec} m/s²"
    );
}

/// β of the truth at each sample faster than `min_speed`, with the sample.
fn truth_slips(drive: &SimDrive, min_speed: f64) -> Vec<(usize, f64)> {
    drive
        .truth
        .iter()
        .enumerate()
        .filter_map(|(k, s)| {
            let v = s.body_velocity();
            (v.x > min_speed).then(|| (k, v.y.atan2(v.x)))
        })
        .collect()
}

#[test]
fn the_handling_drive_slides_to_the_drift_peak_and_stays_smooth_and_exact() {
    let tyres = Tyres::default();
    let scenario = handling_drive(tyres, 4).expect("valid drive");
    assert_eq!(scenario, handling_drive(tyres, 4).expect("valid drive"));
    assert_ne!(scenario, handling_drive(tyres, 5).expect("valid drive"));
    let drive = sim(&scenario, &ImuErrors::none(), 1);
    let first = drive.truth.first().expect("non-empty");
    let last = drive.truth.last().expect("non-empty");
    assert!(first.flags.vel && last.flags.vel, "starts and ends stopped");
    // The drift asks for a peak |β| of 8–10°, and nothing else slides further.
    let slips = truth_slips(&drive, 1.0);
    let peak = slips.iter().map(|s| s.1.abs()).fold(0.0, f64::max);
    assert!(
        (deg(7.9)..deg(10.1)).contains(&peak),
        "peak |β| {:.2}°",
        peak.to_degrees()
    );
    // Sliding breaks z^LAT, and the bends near the limit slide by more than 1.5°.
    let sliding: Vec<_> = slips.iter().filter(|s| s.1.abs() > deg(1.5)).collect();
    assert!(sliding.len() > 500, "{} samples beyond 1.5°", sliding.len());
    assert!(sliding.iter().all(|s| !drive.truth[s.0].flags.lat));
    // C1 attitude and bounded specific force, drift included (|Δω| per 10 ms < 0.05 rad/s).
    let max_jump = max_gyro_jump(&drive);
    assert!(max_jump < 0.05, "max |Δω| = {max_jump}");
    // Still exact: one step of the filter's propagation from each true state lands on the next.
    let step_err = max_step_error(&drive);
    assert!(step_err < 1e-12, "one-step error {step_err:e}");
}

#[test]
fn a_drift_yaws_the_body_off_a_path_it_does_not_change() {
    let build = |slip: f64| {
        Scenario::builder()
            .stop(2.0)
            .accelerate_to(10.0, 5.0)
            .drift(std::f64::consts::FRAC_PI_2, 40.0, slip)
            .cruise(2.0)
            .build()
            .expect("valid scenario")
    };
    let (plain, drift) = (build(0.0), build(deg(-8.0)));
    assert_eq!(plain.duration(), drift.duration());
    let t_mid = 2.0 + 5.0 + 0.5 * (plain.duration() - 9.0);
    let (a, b) = (plain.motion(t_mid), drift.motion(t_mid));
    // Same velocity (the path), the body yawed 8° further into the turn: β = −8° more.
    assert!((a.v - b.v).norm() < 1e-12);
    let beta = |m: &Motion| {
        let v = m.rot.inverse() * m.v;
        v.y.atan2(v.x)
    };
    // (Up to the body roll, 1° here, that the yaw is taken about.)
    assert!((beta(&b) - beta(&a) - deg(-8.0)).abs() < deg(0.01));
    // Gone by the end of the turn.
    let t_end = plain.duration() - 1.0;
    assert!(rot_err(&plain.motion(t_end).rot, &drift.motion(t_end).rot) < 1e-12);
    // More than 20° is refused, naming the parameter.
    let err = Scenario::builder()
        .stop(1.0)
        .accelerate_to(10.0, 5.0)
        .drift(1.0, 40.0, deg(25.0))
        .build()
        .expect_err("too much drift");
    assert!(err.to_string().contains("slip"), "{err}");
}

#[test]
fn a_vehicle_with_impossible_tyres_is_refused() {
    let vehicle = VehicleParams {
        tyres: Some(Tyres {
            stiffness_per_load: -1.0,
            ..Tyres::default()
        }),
        ..VehicleParams::default()
    };
    let err = Scenario::builder()
        .vehicle(vehicle)
        .stop(1.0)
        .build()
        .expect_err("negative stiffness");
    assert!(
        err.to_string().contains("tyres.stiffness_per_load"),
        "{err}"
    );
    assert!(handling_drive(
        Tyres {
            mu: 0.0,
            ..Tyres::default()
        },
        1
    )
    .is_err());
}
