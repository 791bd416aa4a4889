//! A gap in the IMU stream widens the attitude's and velocity's covariance
//! (`[pipeline.limits] gap_gyro_sigma`, `gap_acc_sigma`): on 2011_09_30_drive_0018, whose IMU
//! stops for 1.6 s in a turn, the filter without it stays sure of a heading it has lost.

mod shared_data;

use rinsw::eval::kitti::t_rel;
use rinsw::pipeline::PipelineConfig;

#[test]
fn a_gap_in_a_turn_no_longer_costs_the_heading() {
    let Some(kitti) = shared_data::dir("kitti", "2011_09_30_drive_0018/imu.csv") else {
        return;
    };
    let seq = rinsw::dataset::load(&kitti.join("2011_09_30_drive_0018")).expect("load");
    let gaps = seq.imu.windows(2).filter(|w| w[1].t - w[0].t > 1.0).count();
    assert_eq!(gaps, 1, "the drive has its 1.6 s gap");
    let widened = PipelineConfig::default();
    assert!(widened.limits.gap_gyro_sigma > 0.0 && widened.limits.gap_acc_sigma > 0.0);
    let mut white = widened;
    white.limits.gap_gyro_sigma = 0.0;
    white.limits.gap_acc_sigma = 0.0;
    let score = |cfg: &PipelineConfig| {
        let (run, m) = shared_data::run_lstm(&seq, cfg);
        let t = t_rel(&run.trajectory(), &seq.gt).expect("t_rel").mean_pct;
        (t, m.final_error_m)
    };
    let (t_widened, final_widened) = score(&widened);
    let (t_white, final_white) = score(&white);
    println!(
        "t_rel {t_white:.2} → {t_widened:.2} %, final error {final_white:.1} → {final_widened:.1} m"
    );
    assert!(t_widened < 0.9 * t_white, "{t_widened} against {t_white}");
}

/// 2011_09_30_drive_0020's IMU stops for 1.74 s right after its first sample. A truth start
/// there would be widened by the gap at once (its attitude σ from 0.3° to 10°); the start moves
/// to the first sample after it, from which the IMU runs a whole levelling window.
#[test]
fn a_truth_start_begins_after_a_gap_at_the_start_of_the_drive() {
    let Some(kitti) = shared_data::dir("kitti", "2011_09_30_drive_0020/imu.csv") else {
        return;
    };
    let seq = rinsw::dataset::load(&kitti.join("2011_09_30_drive_0020")).expect("load");
    let cfg = PipelineConfig::default();
    let lead = seq.imu[1].t - seq.imu[0].t;
    assert!(lead > 1.0, "the drive starts with its gap: {lead} s");
    let (run, _) = shared_data::run_lstm(&seq, &cfg);
    let first = run.outputs.first().expect("outputs");
    assert_eq!(first.t, seq.imu[1].t, "the run starts after the gap");
    // The start keeps the levelled tilt: no widening by a gap behind it.
    let tilt = first
        .sigma
        .fixed_rows::<2>(rinsw::nav::iekf::ROT)
        .max()
        .to_degrees();
    println!("start at {:.2} s, tilt σ {tilt:.2}°", first.t);
    assert!(tilt < 1.0, "tilt σ {tilt}° at the start");
}
