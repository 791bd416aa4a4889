use super::*;
use crate::nav::imu::{ImuSample, GRAVITY};
use crate::nav::still::StopFinder;
use nalgebra::Rotation3;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// A level IMU at `rate` for `secs`: gyro bias + noise σ_g, gravity + noise σ_a, plus a
/// surge `surge(t)` on x (m/s²) and a yaw rate `yaw(t)`.
fn imu(
    rate: f64,
    secs: f64,
    sg: f64,
    sa: f64,
    seed: u64,
    surge: impl Fn(f64) -> f64,
    yaw: impl Fn(f64) -> f64,
) -> Vec<ImuSample> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut n3 = || {
        Vector3::new(
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng),
        )
    };
    (0..(rate * secs) as usize)
        .map(|k| {
            let t = k as f64 / rate;
            let gyro = Vector3::new(0.01, -0.02, 0.005 + yaw(t)) + n3() * sg;
            let acc = -GRAVITY + Vector3::new(surge(t), 0.0, 0.0) + n3() * sa;
            ImuSample::new(t, gyro, acc)
        })
        .collect()
}

fn run(samples: &[ImuSample], reference: Option<&RestSignature>) -> Vec<Features> {
    let mut fe = InvariantFrontEnd::new();
    if let Some(r) = reference {
        fe.set_reference(r);
    }
    samples.iter().filter_map(|s| fe.push(s)).collect()
}

/// No surge, no yaw.
fn still(_t: f64) -> f64 {
    0.0
}

/// Mean of feature `k` over the blocks from `from` on.
fn mean(f: &[Features], k: usize, from: usize) -> f64 {
    let v: Vec<f64> = f[from..].iter().map(|x| f64::from(x[k])).collect();
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn ten_steps_a_second_at_any_rate_and_the_same_ratios_at_rest() {
    let mut ratios = Vec::new();
    for rate in [40.0, 100.0, 120.0, 200.0] {
        let f = run(&imu(rate, 20.0, 2e-3, 0.02, 1, still, still), None);
        assert!(
            (f.len() as f64 - 200.0).abs() <= 1.0,
            "{rate} Hz: {} steps in 20 s",
            f.len()
        );
        // White noise at rest: log R ≈ 0 on every span, whatever the rate.
        for (k, name) in NAMES.iter().enumerate().take(9) {
            let m = mean(&f, k, 20);
            assert!(m.abs() < 0.15, "{rate} Hz, {name}: {m}");
        }
        ratios.push(mean(&f, 1, 20));
    }
    println!("1 s gyro ratio at 40/100/120/200 Hz: {ratios:?}");
}

#[test]
fn the_inputs_do_not_see_the_grade_or_the_mounting() {
    let base = imu(
        100.0,
        10.0,
        1e-3,
        0.01,
        2,
        |t| 0.2 * (1.1 * t).sin(),
        |t| 0.03 * (0.7 * t).cos(),
    );
    let reference = {
        let quiet = imu(100.0, 3.0, 1e-3, 0.01, 3, still, still);
        let mut finder = StopFinder::new(Default::default(), 1.5);
        quiet
            .iter()
            .find_map(|s| finder.push(s))
            .map(|w| RestSignature::from_window(&w))
            .expect("still")
    };
    let f0 = run(&base, Some(&reference));
    // The same drive read by an IMU turned 40° about a skew axis: every input is a norm, a
    // trace or a ratio of them.
    let rot = Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(1.0, -2.0, 0.5)),
        0.7,
    );
    let turned: Vec<ImuSample> = base
        .iter()
        .map(|s| ImuSample::new(s.t, rot * s.gyro, rot * s.acc))
        .collect();
    let mut ref_turned = reference;
    ref_turned.gyro_mean = (rot * Vector3::from(reference.gyro_mean)).into();
    ref_turned.acc_mean = (rot * Vector3::from(reference.acc_mean)).into();
    // The trace spreads of the reference are rotation invariant; per-axis ones are not, so
    // the turned IMU's reference is measured, as the pipeline would.
    let f1 = run(&turned, Some(&ref_turned));
    assert_eq!(f0.len(), f1.len());
    for (a, b) in f0.iter().zip(&f1) {
        for k in [
            0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 17, 18, 19, 20, 21, 22,
        ] {
            assert!(
                (a[k] - b[k]).abs() < 1e-3,
                "{}: {} vs {}",
                NAMES[k],
                a[k],
                b[k]
            );
        }
    }
    // Ten times the noise, ten times the motion (a noisier IMU in a rougher car): the ratios
    // and steadiness are the same numbers (|a| only to first order: its square terms are not
    // scaled, so its ratios are left out here).
    let loud: Vec<ImuSample> = base
        .iter()
        .map(|s| {
            let g0 = Vector3::new(0.01, -0.02, 0.005);
            ImuSample::new(
                s.t,
                g0 + (s.gyro - g0) * 10.0,
                -GRAVITY + (s.acc + GRAVITY) * 10.0,
            )
        })
        .collect();
    let f2 = run(&loud, None);
    let f3 = run(&base, None);
    for (a, b) in f3.iter().zip(&f2) {
        for k in (0..6).chain(9..13) {
            assert!(
                (a[k] - b[k]).abs() < 2e-3,
                "{}: {} vs {}",
                NAMES[k],
                a[k],
                b[k]
            );
        }
    }
}

#[test]
fn slow_motion_raises_the_ratios() {
    let rest = run(&imu(100.0, 10.0, 1e-3, 0.01, 4, still, still), None);
    let surge = run(
        &imu(
            100.0,
            10.0,
            1e-3,
            0.01,
            4,
            |t| 0.05 * (1.5 * t).sin(),
            |t| 0.01 * t.sin(),
        ),
        None,
    );
    for k in [1, 2, 4, 5] {
        let (r, m) = (mean(&rest, k, 20), mean(&surge, k, 20));
        assert!(m > r + 0.5, "{}: rest {r}, moving {m}", NAMES[k]);
    }
}

#[test]
fn relative_spreads_read_zero_at_the_reference_stop_and_nothing_without_one() {
    let samples = imu(100.0, 6.0, 3e-3, 0.05, 5, still, still);
    let none = run(&samples, None);
    for f in &none {
        for k in [13, 14, 15, 16, 23, 24] {
            assert_eq!(f[k], 0.0, "{} without a reference", NAMES[k]);
        }
    }
    let mut finder = StopFinder::new(Default::default(), 1.5);
    let w = samples.iter().find_map(|s| finder.push(s)).expect("still");
    let r = RestSignature::from_window(&w);
    let with = run(&samples, Some(&r));
    for k in [13, 14, 15] {
        let m = mean(&with, k, 5);
        assert!(m.abs() < 0.05, "{}: {m}", NAMES[k]);
    }
    // The slow spread at rest is the block-mean noise, as at the reference (a 1 s estimate
    // against a 1.5 s one: within a factor 1.6).
    for k in [23, 24] {
        let m = mean(&with, k, 15);
        assert!(m.abs() < 0.2, "{}: {m}", NAMES[k]);
    }
    assert!(with.iter().all(|f| f[16] == 1.0));
    // The gyro rate less the at-rest bias is at the noise, far below the raw rate.
    assert!(mean(&with, 18, 5) < mean(&with, 17, 5) - 0.5);
}

#[test]
fn a_gap_restarts_the_windows() {
    let mut samples = imu(100.0, 6.0, 1e-3, 0.01, 6, still, still);
    for s in samples.iter_mut().skip(300) {
        s.t += 2.0;
    }
    let f = run(&samples, None);
    // Blocks 0–29 before the gap, 30 on after it: the first two of each stretch have too
    // little history, their ratios read 0.
    for (i, x) in f.iter().enumerate().take(40) {
        let fresh = matches!(i, 0 | 1 | 30 | 31);
        assert_eq!(x[1] == 0.0, fresh, "block {i}: {}", x[1]);
    }
}
