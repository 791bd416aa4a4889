use super::*;
use crate::sim::{simulate_imu, ImuErrors, ImuModel, Scenario};

fn flat(level: f64) -> BandStd {
    let mut s = [[0.0; BANDS.len()]; 6];
    for (c, ch) in s.iter_mut().enumerate() {
        for (b, v) in ch.iter_mut().enumerate() {
            // A rising spectrum, gyro and accelerometer at their own scales.
            let unit = if c < 3 { 0.01 } else { 0.1 };
            *v = level * unit * (1.0 + b as f64);
        }
    }
    s
}

#[test]
fn the_white_noise_gain_of_a_band_is_what_filtering_noise_gives() {
    let mut rng = StdRng::seed_from_u64(1);
    for (lo, hi) in [BANDS[1], BANDS[4]] {
        let f = Biquad::band(lo, hi, 100.0);
        let want = f.white_gain();
        let mut g = f;
        let n = 400_000;
        let sum2: f64 = (0..n)
            .map(|_| g.step(rng.sample::<f64, _>(StandardNormal)).powi(2))
            .sum();
        let got = (sum2 / n as f64).sqrt();
        assert!(
            (got / want - 1.0).abs() < 0.02,
            "{lo}-{hi} Hz: {got} vs {want}"
        );
    }
}

/// A drive of `stop_s` parked then a long cruise at 8 m/s, with `spec`, no sensor noise.
fn shaken(spec: &VibrationSpec, rate: f64) -> Sequence {
    let scenario = Scenario::builder()
        .stop(120.0)
        .accelerate_to(8.0, 8.0)
        .cruise(200.0)
        .build()
        .expect("scenario");
    let model = ImuModel {
        vibration: Some(spec.clone()),
        ..ImuModel::clean(ImuErrors::none())
    };
    simulate_imu(&scenario, rate, &model, 5)
        .expect("simulate")
        .to_sequence("shaken")
}

#[test]
#[allow(clippy::needless_range_loop)] // three tables indexed alike [channel][band]
fn what_is_played_back_measures_as_what_was_asked() {
    let spec = VibrationSpec {
        idle: flat(1.0),
        moving: vec![(8.0, flat(3.0))],
    };
    for rate in [100.0, 40.0] {
        let seq = shaken(&spec, rate);
        let m = measure("sim", std::slice::from_ref(&seq));
        let stopped = m.stopped.expect("a stop of 120 s");
        let moving = m
            .moving
            .iter()
            .find(|b| (b.speed - 8.0).abs() < 0.5)
            .expect("cruise");
        for c in 0..6 {
            for b in 0..measurable(rate) {
                let r = stopped[c][b] / spec.idle[c][b];
                assert!(
                    (r - 1.0).abs() < 0.15,
                    "{rate} Hz idle ch {c} band {b}: ratio {r}"
                );
                if b >= MOVING_FROM_BAND {
                    let r = moving.std[c][b] / spec.moving[0].1[c][b];
                    // The scenario's own manoeuvres are gone at a constant 8 m/s.
                    assert!(
                        (r - 1.0).abs() < 0.15,
                        "{rate} Hz moving ch {c} band {b}: ratio {r}"
                    );
                }
            }
        }
    }
}

#[test]
fn vibration_does_not_move_the_vehicle_and_keeps_the_sensor_noise_of_the_seed() {
    let spec = VibrationSpec {
        idle: flat(1.0),
        moving: vec![(8.0, flat(3.0))],
    };
    let scenario = Scenario::builder().stop(5.0).build().expect("scenario");
    let errors = ImuErrors::mti300();
    let plain = simulate_imu(&scenario, 100.0, &ImuModel::clean(errors), 9).expect("sim");
    let model = ImuModel {
        vibration: Some(spec),
        ..ImuModel::clean(errors)
    };
    let shaken = simulate_imu(&scenario, 100.0, &model, 9).expect("sim");
    assert_eq!(plain.imu_clean, shaken.imu_clean);
    for (a, b) in plain.truth.iter().zip(&shaken.truth) {
        assert_eq!((a.p, a.v), (b.p, b.v));
        // The body rocks on its springs: a small part of the attitude (this spec rocks ten
        // times a real car's idle: 10–30 mrad/s below 4 Hz).
        let angle = (a.rot.inverse() * b.rot).angle().to_degrees();
        assert!(angle < 2.0, "rocked by {angle}°");
    }
    assert!(plain.truth.iter().all(|s| s.flags.ang));
    assert!(
        shaken.truth.iter().filter(|s| !s.flags.ang).count() > plain.truth.len() / 2,
        "the rocking body does not hold zero angular velocity"
    );
    let mean = |d: &crate::sim::SimDrive| {
        d.imu.iter().map(|s| s.acc).sum::<nalgebra::Vector3<f64>>() / d.imu.len() as f64
    };
    // Zero-mean: 5 s of 0.1–0.7 m/s² band noise average out to a few mm/s².
    assert!((mean(&plain) - mean(&shaken)).norm() < 0.02);
}

#[test]
fn the_shipped_table_has_the_three_real_imus_at_rest_and_moving() {
    let t = SpectraTable::builtin();
    for source in ["kitti", "wid", "vn100"] {
        let s = t.get(source).unwrap_or_else(|| panic!("{source} missing"));
        assert!(s.stopped.is_some(), "{source}: no stopped spectrum");
        assert!(!s.moving.is_empty(), "{source}: no moving spectrum");
        assert!(VibrationSpec::from_sources(s, 1.0, s, 1.0).is_some());
    }
    // comma2k19 never stops: moving only.
    let comma = t.get("comma2k19").expect("comma2k19");
    assert!(comma.stopped.is_none() && !comma.moving.is_empty());
}
