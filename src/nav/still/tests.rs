use super::*;
use crate::nav::imu::GRAVITY;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// At rest, level, with white noise of σ_g (rad/s) and σ_a (m/s²) at `rate` Hz, plus an
/// optional extra specific force `extra(t)` (a vibration or a motion).
fn drive(
    rate: f64,
    secs: f64,
    sg: f64,
    sa: f64,
    seed: u64,
    extra: impl Fn(f64) -> Vector3<f64>,
) -> Vec<ImuSample> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut n3 = |s: f64| {
        Vector3::new(
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng),
        ) * s
    };
    (0..(secs * rate) as usize)
        .map(|k| {
            let t = k as f64 / rate;
            let gyro = Vector3::new(0.01, -0.02, 0.005) + n3(sg);
            ImuSample::new(t, gyro, -GRAVITY + extra(t) + n3(sa))
        })
        .collect()
}

fn first_still(samples: &[ImuSample], window_s: f64) -> Option<StillWindow> {
    let mut f = StopFinder::new(StillConfig::default(), window_s);
    samples.iter().find_map(|s| f.push(s))
}

#[test]
fn blocks_are_a_tenth_of_a_second_at_any_rate() {
    for (rate, want) in [
        (40.0, 4),
        (50.0, 5),
        (100.0, 10),
        (104.4, 10),
        (120.0, 12),
        (200.0, 20),
    ] {
        let mut sp = BlockSplitter::new();
        let samples = drive(rate, 2.0, 1e-3, 1e-2, 1, |_| Vector3::zeros());
        let blocks: Vec<Block> = samples.iter().filter_map(|s| sp.push(s)).collect();
        assert!(
            blocks.len() >= 19,
            "{rate} Hz: {} blocks in 2 s",
            blocks.len()
        );
        assert!(
            blocks.iter().all(|b| b.n == want),
            "{rate} Hz: block sizes {:?}",
            blocks.iter().map(|b| b.n).collect::<Vec<_>>()
        );
        assert!(blocks[0].fresh && !blocks[1].fresh);
        for b in &blocks {
            assert!((b.t_end - b.t_start - f64::from(want) / rate).abs() < 1e-9);
        }
    }
}

#[test]
fn block_mean_and_unbiased_variance_of_known_samples() {
    let mut sp = BlockSplitter::new();
    let mut out = None;
    for (k, a) in [1.0, 3.0, 1.0, 3.0].into_iter().enumerate() {
        let s = ImuSample::new(
            k as f64 * 0.025,
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, a),
        );
        out = out.or(sp.push(&s));
    }
    let b = out.expect("4 samples at 40 Hz close a block");
    assert_eq!(b.n, 4);
    assert!((b.mean[5] - 2.0).abs() < 1e-12 && (b.mean[6] - 2.0).abs() < 1e-12);
    // Σ(x − 2)² / (n − 1) = 4 / 3.
    assert!((b.var[5] - 4.0 / 3.0).abs() < 1e-12, "{}", b.var[5]);
}

#[test]
fn a_stop_is_still_at_every_noise_level_and_rate() {
    // From a navigation-grade IMU to a vibrating consumer MEMS: the test has no level.
    for (sg, sa) in [(1e-5, 1e-4), (6e-4, 0.01), (3e-3, 0.05), (0.03, 0.8)] {
        for rate in [40.0, 100.0, 120.0] {
            let samples = drive(rate, 4.0, sg, sa, 2, |_| Vector3::zeros());
            let w = first_still(&samples, 1.5)
                .unwrap_or_else(|| panic!("σ {sg}/{sa} at {rate} Hz: no still window"));
            assert!(
                w.t_end <= 2.0,
                "σ {sg}/{sa} at {rate} Hz: found at {}",
                w.t_end
            );
            assert!(
                (w.duration_s() - 1.5).abs() < 0.5 / rate + 1e-9,
                "{}",
                w.duration_s()
            );
            assert!((w.mean_gyro - Vector3::new(0.01, -0.02, 0.005)).norm() < 5.0 * sg);
            // The spread it keeps is the noise it saw.
            assert!(
                (w.spread[0] / sg - 1.0).abs() < 0.3,
                "{} vs {sg}",
                w.spread[0]
            );
        }
    }
}

#[test]
fn engine_vibration_faster_than_the_blocks_is_still() {
    // 25 Hz idle (a four-cylinder at 750 rpm), 0.5 m/s² on top of 0.05 m/s² noise.
    let vib = |t: f64| Vector3::new(0.0, 0.5, 0.3) * (2.0 * std::f64::consts::PI * 25.0 * t).sin();
    let samples = drive(120.0, 4.0, 3e-3, 0.05, 3, vib);
    assert!(first_still(&samples, 1.5).is_some());
}

#[test]
fn slow_motion_is_not_still_whatever_the_noise() {
    // A gentle 0.5 Hz surge of 4 noise-σ of the block means: a car rolling or rocking.
    for (sa, rate) in [(1e-3, 100.0), (0.01, 100.0), (0.2, 120.0), (0.05, 40.0)] {
        let amp = 4.0 * sa;
        let surge = |t: f64| Vector3::new(amp * (std::f64::consts::PI * t).sin(), 0.0, 0.0);
        let samples = drive(rate, 10.0, 1e-4, sa, 4, surge);
        assert!(
            first_still(&samples, 1.5).is_none(),
            "σ_a {sa} at {rate} Hz: a surge of {amp} m/s² passed"
        );
    }
}

#[test]
fn a_turn_is_not_still() {
    let mut samples = drive(100.0, 6.0, 1e-3, 0.01, 5, |_| Vector3::zeros());
    for s in &mut samples {
        s.gyro.z += 0.05 * (0.8 * s.t).sin();
    }
    assert!(first_still(&samples, 1.5).is_none());
}

#[test]
fn a_quantised_reading_that_sits_on_one_step_is_still() {
    // A CAN IMU frame's 0.0625 °/s and 1/256 m/s² steps, a quiet IMU below them.
    let q_g = 0.0625f64.to_radians();
    let q_a = 1.0 / 256.0;
    let mut samples = drive(100.0, 4.0, 3e-4, 1e-3, 6, |_| Vector3::zeros());
    for s in &mut samples {
        s.gyro = s.gyro.map(|x| (x / q_g).round() * q_g);
        s.acc = s.acc.map(|x| (x / q_a).round() * q_a);
    }
    assert!(first_still(&samples, 1.5).is_some());
}

#[test]
fn no_gravity_is_not_a_stop() {
    // An accelerometer that reads nothing is perfectly flat.
    let mut samples = drive(100.0, 4.0, 1e-3, 1e-3, 7, |_| Vector3::zeros());
    for s in &mut samples {
        s.acc -= -GRAVITY;
    }
    assert!(first_still(&samples, 1.5).is_none());
}

#[test]
fn a_gap_or_a_jolt_restarts_the_window() {
    let mut samples = drive(100.0, 5.0, 1e-3, 0.01, 8, |_| Vector3::zeros());
    // A 0.3 s push at 1.2 s (someone leaning on the car): the first window starts after it.
    // (A single spike of a few samples is not slow motion: the blocks' own variance takes it.)
    for s in samples.iter_mut().filter(|s| (s.t - 1.2).abs() < 0.15) {
        s.acc.x += 0.5;
    }
    let w = first_still(&samples, 1.5).expect("still after the jolt");
    assert!(
        w.t_start > 1.2,
        "window {}–{} s spans the jolt",
        w.t_start,
        w.t_end
    );
    // A 1 s hole at 2 s: the window restarts after it.
    let holed: Vec<ImuSample> = samples
        .iter()
        .copied()
        .filter(|s| !(s.t > 0.5 && s.t < 1.5))
        .collect();
    let w = first_still(&holed, 1.5).expect("still after the gap");
    assert!(w.t_start >= 1.5, "window starts at {}", w.t_start);
}

#[test]
fn a_window_shorter_than_asked_never_passes() {
    // A 1.2 s stop between two stretches of motion: too short for a 1.5 s window.
    let moving = |t: f64| {
        let m = if (3.0..4.2).contains(&t) { 0.0 } else { 1.0 };
        Vector3::new(m * 0.8 * (1.3 * t).sin(), m * 0.3 * (0.7 * t).cos(), 0.0)
    };
    let samples = drive(100.0, 8.0, 1e-3, 0.01, 9, moving);
    assert!(first_still(&samples, 1.5).is_none());
    assert!(
        first_still(&samples, 1.0).is_some(),
        "a 1 s window fits in it"
    );
}

#[test]
fn the_signature_keeps_what_the_stop_showed() {
    let samples = drive(100.0, 3.0, 2e-3, 0.03, 10, |_| Vector3::zeros());
    let w = first_still(&samples, 1.5).expect("still");
    let r = RestSignature::from_window(&w);
    assert!(r.check().is_ok());
    assert!((r.gyro_spread() / (2e-3 * 3f64.sqrt()) - 1.0).abs() < 0.2);
    assert!((r.acc_spread() / (0.03 * 3f64.sqrt()) - 1.0).abs() < 0.2);
    assert_eq!(r.t, w.t_end);
    let mut bad = r;
    bad.spread[2] = f64::NAN;
    assert!(bad.check().is_err());
}

/// The samples as an IMU that low-passes its output at `cutoff_hz` delivers them.
fn low_passed(samples: &[ImuSample], cutoff_hz: f64) -> Vec<ImuSample> {
    let mut out = samples.to_vec();
    crate::sim::low_pass(&mut out, cutoff_hz);
    out
}

/// The static test with its coloured-noise branch off: R alone decides.
fn first_white_only(samples: &[ImuSample]) -> Option<StillWindow> {
    let cfg = StillConfig {
        coloured_log_ratio: StillConfig::default().max_log_ratio,
        ..StillConfig::default()
    };
    let mut f = StopFinder::new(cfg, 1.5);
    samples.iter().find_map(|s| f.push(s))
}

#[test]
fn a_white_noise_stop_is_a_reference() {
    let w = first_still(
        &drive(100.0, 4.0, 1e-3, 0.01, 11, |_| Vector3::zeros()),
        1.5,
    )
    .expect("still");
    assert!(w.white && w.log_ratio <= 0.5, "{w:?}");
}

#[test]
fn a_stop_of_an_imu_that_filters_its_output_is_found_through_the_coloured_branch() {
    // 20 s parked (an engine start), the output low-passed at 10 Hz: the noise is correlated
    // over ~2 samples at 100 Hz (~3 at 200 Hz), R of the stop reads 10^0.6–10^0.9, and the
    // in-block test alone passes in almost no window. W is a noisy statistic over 15 blocks
    // (every channel at once must read ≤ 10^0.05), so not every stop is found: count them.
    for rate in [100.0, 200.0] {
        let (mut found, mut white_only) = (0, 0);
        for seed in 0..20 {
            let raw = drive(rate, 20.0, 6e-4, 0.01, 100 + seed, |_| Vector3::zeros());
            let samples = low_passed(&raw, 10.0);
            white_only += usize::from(first_white_only(&samples).is_some());
            if let Some(w) = first_still(&samples, 1.5) {
                found += 1;
                assert!((w.mean_gyro - Vector3::new(0.01, -0.02, 0.005)).norm() < 3e-3);
                assert!(
                    w.log_ratio <= 1.5 && (w.white || w.log_white <= 0.05),
                    "{w:?}"
                );
            }
        }
        assert!(found >= 12, "{rate} Hz: {found} of 20 stops found");
        assert!(
            white_only <= 4,
            "{rate} Hz: the in-block test alone found {white_only} of 20: the branch is not what finds them"
        );
    }
    // A window found through the branch is no reference for the detector.
    let samples = low_passed(
        &drive(100.0, 20.0, 6e-4, 0.01, 100, |_| Vector3::zeros()),
        10.0,
    );
    let mut f = StopFinder::new(StillConfig::default(), 1.5);
    let coloured = samples
        .iter()
        .filter_map(|s| f.push(s))
        .find(|w| !w.white)
        .expect("a window through the branch");
    assert!(coloured.log_ratio > 0.5 && coloured.log_white <= 0.05);
}

#[test]
fn slow_motion_of_an_imu_that_filters_its_output_is_not_still() {
    // The surge of `slow_motion_is_not_still_whatever_the_noise`, through a 4 Hz low-pass.
    for (sa, rate) in [(1e-3, 100.0), (0.01, 100.0), (0.05, 40.0)] {
        let amp = 4.0 * sa;
        let surge = |t: f64| Vector3::new(amp * (std::f64::consts::PI * t).sin(), 0.0, 0.0);
        let samples = low_passed(&drive(rate, 10.0, 1e-4, sa, 31, surge), 4.0);
        assert!(
            first_still(&samples, 1.5).is_none(),
            "σ_a {sa} at {rate} Hz low-passed: a surge of {amp} m/s² passed"
        );
    }
}

#[test]
fn a_ride_whose_block_means_look_white_is_not_still() {
    // Road noise below 3 Hz, 30× the sensor's own: block to block it is nearly as random as
    // a stop's (W ≈ 1 in many windows), but far more than the in-block noise explains.
    let mut rng = StdRng::seed_from_u64(32);
    let mut road = Vec::new();
    let mut y = Vector3::zeros();
    let a = 0.01 / (1.0 / (2.0 * std::f64::consts::PI * 3.0) + 0.01);
    for _ in 0..1000 {
        let x = Vector3::new(
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng),
        ) * 0.3_f64;
        y += (x - y) * a;
        road.push(y);
    }
    let samples = drive(100.0, 10.0, 1e-3, 0.01, 33, |t| {
        road[((t * 100.0).round() as usize).min(road.len() - 1)]
    });
    assert!(first_still(&samples, 1.5).is_none());
}
