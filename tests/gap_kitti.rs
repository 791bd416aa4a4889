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
