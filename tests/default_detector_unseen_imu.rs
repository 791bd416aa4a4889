//! The shipped default detector on simulated IMUs that are none of the four real ones: a
//! grade, rate, mounting and drive chosen here (its training drew 100 random simulated
//! vehicles, so these are new draws, not new kinds), with the measured vibration of a real
//! car. It must find the stops and call no stretch of driving a stop. Scored inside the pipeline, as the daemon runs it,
//! at the thresholds stored in the model file. Needs no shared data (the vibration spectra
//! are built in).

use nalgebra::Rotation3;
use rinsw::detector::lstm::{LstmDetector, Model};
use rinsw::eval::stops::match_stops;
use rinsw::sim::{simulate_imu, urban_drive, ImuErrors, ImuModel, VibrationSpec};
use std::path::Path;

/// (stops of ≥ 1 s, found, false stops of ≥ 0.3 s, per-sample precision) on a 300 s urban
/// drive. The precision catches what stop matching alone cannot: a detector flagging
/// everything would "find" every stop with no false stop apart from them.
fn stops_found(model: &ImuModel, rate_hz: f64, seed: u64) -> (usize, usize, usize, f64) {
    let scenario = urban_drive(300.0, seed).expect("scenario");
    let drive = simulate_imu(&scenario, rate_hz, model, seed).expect("simulate");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/rinsw-default.safetensors");
    let m = Model::load(&path).expect("the shipped model loads");
    let th = m.net.cfg.thresholds;
    let det = LstmDetector::new(m).expect("detector");
    let imu: Vec<_> = drive.imu.clone();
    let scores = rinsw::replay::pipeline_scores(&imu, Box::new(det), th);
    let times: Vec<f64> = imu.iter().map(|s| s.t).collect();
    let truth: Vec<bool> = drive.truth.iter().map(|s| s.flags.vel).collect();
    let detected: Vec<bool> = scores.iter().map(|s| th.flags(s).vel).collect();
    let m = match_stops(&times, &truth, &detected, 1.0, 0.3);
    let flagged = detected.iter().filter(|&&d| d).count();
    let right = detected
        .iter()
        .zip(&truth)
        .filter(|(&d, &t)| d && t)
        .count();
    let precision = right as f64 / flagged.max(1) as f64;
    println!(
        "{rate_hz} Hz: {} stops, {} found, {} false stops ({:.1} s), per-sample precision {precision:.3} ({right} of {flagged})",
        m.stops, m.found, m.false_stops, m.false_s
    );
    (m.stops, m.found, m.false_stops, precision)
}

/// Per-sample zero-velocity precision floor.
const PRECISION: f64 = 0.9;

fn vibration(car: &str) -> Option<VibrationSpec> {
    let v = VibrationSpec::builtin(car);
    assert!(v.is_some(), "no built-in spectrum for {car}");
    v
}

/// An IMU of `errors` mounted at roll / pitch / yaw `rpy_deg`, on the car `car` vibrates like.
fn imu(errors: ImuErrors, car: &str, rpy_deg: [f64; 3]) -> ImuModel {
    let [r, p, y] = rpy_deg.map(f64::to_radians);
    ImuModel {
        vibration: vibration(car),
        mounting: Rotation3::from_euler_angles(r, p, y),
        ..ImuModel::clean(errors)
    }
}

/// At least 80 % of the stops found, at most one false stop, and the precision floor.
fn check(model: &ImuModel, rate_hz: f64, seed: u64) {
    let (stops, found, false_stops, precision) = stops_found(model, rate_hz, seed);
    assert!(stops >= 4, "the drive has {stops} stops");
    assert!(
        found * 10 >= stops * 8 && false_stops <= 1 && precision >= PRECISION,
        "{found} of {stops} found, {false_stops} false, precision {precision:.3}"
    );
}

#[test]
fn a_crooked_consumer_imu_at_50_hz_on_the_wid_car() {
    // Measured: 7 of 8 stops, no false stop, precision 0.980.
    check(
        &imu(ImuErrors::consumer(), "wid", [3.0, -4.0, 6.0]),
        50.0,
        11,
    );
}

#[test]
fn a_navigation_grade_imu_at_200_hz_on_the_kitti_car() {
    // Measured: 7 of 7 stops, no false stop, precision 0.996.
    check(
        &imu(ImuErrors::navigation(), "kitti", [-2.0, 1.0, -8.0]),
        200.0,
        12,
    );
}
