//! A KITTI drive as an IMU that sends at 50 Hz would record it (the OXTS's 100 Hz samples
//! averaged in pairs): 2011_10_03_drive_0047, on which the shipped detector, at that rate,
//! calls a stop 2.6 s in while the car moves at 2.8 m/s. The filter, sure of its speed from
//! the truth start, refuses it; taken (with the gate's σ at the paper's σ_vel,v = 1 m/s, as
//! before) it zeroes the speed and the drive ends about ten times further off. By default the
//! call does not even reach the gate: it comes before the static test has seen the IMU at rest.

mod shared_data;

use rinsw::dataset::{self, Sequence};
use rinsw::nav::imu::ImuSample;
use rinsw::pipeline::PipelineConfig;

/// Every `n` consecutive samples averaged into one, at the first one's time.
fn averaged(seq: &Sequence, n: usize) -> Sequence {
    let imu = seq
        .imu
        .chunks_exact(n)
        .map(|c| {
            let k = c.len() as f64;
            let gyro = c.iter().map(|s| s.gyro).sum::<nalgebra::Vector3<f64>>() / k;
            let acc = c.iter().map(|s| s.acc).sum::<nalgebra::Vector3<f64>>() / k;
            ImuSample::new(c[0].t, gyro, acc)
        })
        .collect();
    Sequence { imu, ..seq.clone() }
}

#[test]
fn at_50_hz_a_stop_called_at_walking_pace_is_refused() {
    let Some(root) = shared_data::dir("kitti", "2011_10_03_drive_0047/imu.csv") else {
        return;
    };
    let seq = averaged(
        &dataset::load(&root.join("2011_10_03_drive_0047")).expect("drive"),
        2,
    );
    // The gate alone: the call 2.6 s in comes before the static test has seen this IMU at
    // rest, so by default it is held back before the gate judges it (below).
    let mut gate = PipelineConfig::default();
    gate.init.detector_waits_for_rest = false;
    let (r, m) = shared_data::run_lstm(&seq, &gate);
    let mut paper_gate = gate;
    paper_gate.filter.measurement.stop_gate_sigma = paper_gate.filter.measurement.vel_v;
    let (taken, t) = shared_data::run_lstm(&seq, &paper_gate);
    let (held, h) = shared_data::run_lstm(&seq, &PipelineConfig::default());
    println!(
        "0047 at 50 Hz: aligned m-ATE {:.1} m, t_rel {:.2} %, stops refused {}; with the stop taken {:.1} m, {:.2} %; held back before rest (default) {:.1} m, {:.2} %",
        m.aligned_m_ate_m,
        m.t_rel_pct.unwrap_or(f64::NAN),
        r.counters.stops_refused,
        t.aligned_m_ate_m,
        t.t_rel_pct.unwrap_or(f64::NAN),
        h.aligned_m_ate_m,
        h.t_rel_pct.unwrap_or(f64::NAN)
    );
    assert!(r.counters.stops_refused >= 1);
    assert_eq!(taken.counters.stops_refused, 0);
    // Measured: 2.8 m refused, 32.7 m taken.
    assert!(m.aligned_m_ate_m < 6.0, "{}", m.aligned_m_ate_m);
    assert!(t.aligned_m_ate_m > 3.0 * m.aligned_m_ate_m);
    assert!(held.counters.stops_before_rest >= 1);
    assert!(h.aligned_m_ate_m < 6.0, "{}", h.aligned_m_ate_m);
}
