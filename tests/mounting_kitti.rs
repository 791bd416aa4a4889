//! The mounting self-calibration on real drives (#14): KITTI drives with the IMU samples turned
//! as an IMU mounted a few degrees off would record them (the truth unchanged), through the
//! default detector, as a user's car would run.
//!
//! KITTI's truth is the OXTS's own frame, and the OXTS does not sit exactly square to the
//! direction the car moves in (0.3–0.7° nose-up on these drives): the filter finds that offset
//! on the unturned drive too. What a turned IMU must add is the applied rotation, so the
//! estimates are compared relative to the unturned drive's.

mod shared_data;

use nalgebra::Rotation3;
use rinsw::dataset;
use rinsw::detector::spec::DetectorSpec;
use rinsw::detector::DetectorKind;
use rinsw::output::Status;
use rinsw::pipeline::PipelineConfig;
use rinsw::replay::{self, InitChoice, Method};

/// Tolerances of the issue: roll and pitch 0.5°, yaw 1°.
const TOL_DEG: [f64; 3] = [0.5, 0.5, 1.0];

fn rot(rpy_deg: [f64; 3]) -> Rotation3<f64> {
    let [r, p, y] = rpy_deg.map(f64::to_radians);
    Rotation3::from_euler_angles(r, p, y)
}

/// The mounting estimate (roll, pitch, yaw in degrees) one minute into the drive and at its
/// end, and the largest heading error of the reported (vehicle-frame) attitude against the
/// truth, degrees.
fn run(drive: &std::path::Path, turned: [f64; 3], start: [f64; 3]) -> ([[f64; 3]; 2], f64) {
    let mut seq = dataset::load(drive).expect("drive");
    seq.mount_imu(&rot(turned));
    let mut cfg = PipelineConfig::default();
    cfg.filter.mounting.rpy_deg = start;
    let r = replay::run(
        &seq,
        Method::RinsW,
        &DetectorSpec::new(DetectorKind::Lstm),
        InitChoice::Auto,
        &cfg,
        &mut |_, _| {},
    )
    .expect("run");
    let running: Vec<_> = r
        .outputs
        .iter()
        .filter(|o| o.status == Status::Running)
        .collect();
    let (first, last) = (running.first().expect("ran"), running.last().expect("ran"));
    let minute = running
        .iter()
        .find(|o| o.t >= first.t + 60.0)
        .expect("a drive of more than a minute");
    let rpy = |o: &rinsw::output::NavOutput| {
        let (r, p, y) = o.state.mount.euler_angles();
        [r, p, y].map(f64::to_degrees)
    };
    // The heading of what the gateway reports, against the truth, sampled along the drive.
    let mut worst: f64 = 0.0;
    for o in r.outputs.iter().step_by(100) {
        let Some(g) = seq.gt.iter().find(|g| (g.t - o.t).abs() < 0.006) else {
            continue;
        };
        let Some(q) = g.q else { continue };
        let (_, _, yaw) = o.state.vehicle_attitude().euler_angles();
        let (_, _, gyaw) = q.euler_angles();
        let d = yaw - gyaw;
        worst = worst.max(d.sin().atan2(d.cos()).abs().to_degrees());
    }
    ([rpy(minute), rpy(last)], worst)
}

#[test]
fn a_turned_imu_is_found_to_within_half_a_degree_in_roll_and_pitch_and_one_in_yaw_in_a_minute() {
    // Two drives of 2 and 3 minutes: the estimate is checked one minute in and at the end.
    let Some(root) = shared_data::dir("kitti", "2011_09_30_drive_0033/imu.csv") else {
        return;
    };
    for name in ["2011_09_30_drive_0033", "2011_09_30_drive_0034"] {
        let drive = root.join(name);
        let (square, square_heading) = run(&drive, [0.0; 3], [0.0; 3]);
        println!(
            "{name}: unturned, the OXTS against the direction of travel: {:.2?}°",
            square[1]
        );
        for (turned, start) in [
            ([2.0, -3.0, 4.0], [0.0; 3]),
            ([-4.0, 2.0, -5.0], [0.0; 3]),
            // A configured mounting 3° wrong on every axis.
            ([2.0, -3.0, 4.0], [5.0, -6.0, 7.0]),
        ] {
            let (m, heading) = run(&drive, turned, start);
            for (when, (m, square)) in ["at 60 s", "at the end"].iter().zip(m.iter().zip(square)) {
                let found: Vec<f64> = (0..3).map(|i| m[i] - square[i]).collect();
                println!(
                    "{name}: turned {turned:?}, start {start:?}: found {found:.2?} {when}, \
                     worst heading error {heading:.2}° (unturned {square_heading:.2}°)"
                );
                for i in 0..3 {
                    assert!(
                        (found[i] - turned[i]).abs() <= TOL_DEG[i],
                        "{name} turned {turned:?} from {start:?}: axis {i} found {:.2}° {when}",
                        found[i]
                    );
                }
            }
            // What is reported is the vehicle's attitude, not the turned IMU's.
            assert!(
                heading < square_heading + 1.0,
                "{name} turned {turned:?}: heading error {heading:.2}°"
            );
        }
    }
}

/// The slip angle the gateway reports (at the IMU, in the vehicle frame) against the truth's,
/// where the car is faster than 5 m/s and the truth's |β| is below 5°.
#[test]
fn the_slip_feed_follows_the_truth_and_beats_always_zero() {
    let Some(root) = shared_data::dir("kitti", "2011_10_03_drive_0042/imu.csv") else {
        return;
    };
    let mut all = Vec::new();
    for name in [
        "2011_10_03_drive_0042",
        "2011_09_30_drive_0033",
        "2011_09_30_drive_0034",
    ] {
        let seq = dataset::load(&root.join(name)).expect("drive");
        let r = replay::run(
            &seq,
            Method::RinsW,
            &DetectorSpec::new(DetectorKind::Lstm),
            InitChoice::Auto,
            &PipelineConfig::default(),
            &mut |_, _| {},
        )
        .expect("run");
        let s = rinsw::eval::slip::score(&r.slip_series(), &seq.gt, 5.0, 5.0).expect("scored");
        println!("{name}: {s:?}");
        // The truth has 0.8–1.0° of slip here; the paper's filter reports noise (RMSE 0.9–1.0°,
        // correlation −0.1–0.5).
        assert!(s.n > 5000, "{name}: {} samples", s.n);
        assert!(
            s.rmse_deg < 0.8 * s.zero_rmse_deg,
            "{name}: RMSE {:.2}° against always-0 {:.2}°",
            s.rmse_deg,
            s.zero_rmse_deg
        );
        assert!(
            s.correlation > 0.75,
            "{name}: correlation {:.2}",
            s.correlation
        );
        // Per drive ≤ 2 %, and ≤ 1 % of all the samples (measured: 0.0 / 0.7 / 1.0 %).
        assert!(
            s.outside_3_sigma <= 0.02,
            "{name}: {:.3} outside 3σ",
            s.outside_3_sigma
        );
        all.push(s);
    }
    let n: usize = all.iter().map(|s| s.n).sum();
    let outside = all
        .iter()
        .map(|s| s.outside_3_sigma * s.n as f64)
        .sum::<f64>()
        / n as f64;
    assert!(outside <= 0.01, "{outside:.4} of all samples outside 3σ");
    let mean = all.iter().map(|s| s.rmse_deg).sum::<f64>() / all.len() as f64;
    assert!(mean < 0.7, "mean RMSE {mean:.2}°");
}
