//! t_rel's truth frame (`src/eval/frame.rs`) on real drives. KITTI's truth is the attitude of
//! its OXTS box, which is not square to the car: its own velocity, in its own frame, points a
//! few tenths of a degree above x. The filter finds the same rotation as its mounting, from the
//! IMU alone, and reports the vehicle's attitude; scored against the box, every t_rel segment
//! carries the difference.

mod shared_data;

use nalgebra::Vector3;
use rinsw::eval::frame::vehicle_in_truth_body;
use rinsw::eval::TRelFrame;
use rinsw::pipeline::PipelineConfig;
use rinsw::report::final_mounting;

/// Two long odometry drives (seq 05, 09), one short (seq 04).
const DRIVES: [&str; 3] = [
    "2011_09_30_drive_0018",
    "2011_09_30_drive_0033",
    "2011_09_30_drive_0016",
];

#[test]
fn the_boxs_tilt_from_the_truth_matches_the_filters_mounting_and_the_vehicle_frame_scores_it() {
    let Some(kitti) = shared_data::dir("kitti", "2011_09_30_drive_0018/imu.csv") else {
        return;
    };
    let cfg = PipelineConfig::default();
    let (mut in_vehicle, mut in_box) = (0.0, 0.0);
    for drive in DRIVES {
        let seq = rinsw::dataset::load(&kitti.join(drive)).expect("load");
        let r_ov = vehicle_in_truth_body(&seq.gt).expect("a drive at speed");
        // The vehicle's x axis in the box: the direction of travel.
        let d = r_ov * Vector3::x();
        let (pitch, yaw) = (
            d.z.atan2(d.x.hypot(d.y)).to_degrees(),
            d.y.atan2(d.x).to_degrees(),
        );
        let (run, m) = shared_data::run_lstm(&seq, &cfg);
        let ([_, m_pitch, m_yaw], [_, s_pitch, _]) = final_mounting(&run).expect("running");
        let boxed =
            rinsw::eval::evaluate(&run.trajectory(), &seq.gt, TRelFrame::Box).expect("scored");
        let (v, b) = (m.t_rel_pct.expect("t_rel"), boxed.t_rel_pct.expect("t_rel"));
        println!(
            "{drive}: the direction of travel in the box's frame: pitch {pitch:.2}°, yaw {yaw:.2}°; \
             the filter's mounting pitch {m_pitch:.2} ± {s_pitch:.2}°, yaw {m_yaw:.2}°; \
             t_rel {v:.2} % in the vehicle frame, {b:.2} % against the box"
        );
        // The velocity points above the box's x axis, by a few tenths of a degree.
        assert!(
            (0.1..1.0).contains(&pitch),
            "{drive}: box pitch {pitch}° from the truth"
        );
        assert!(yaw.abs() < 1.0, "{drive}: box yaw {yaw}° from the truth");
        // The filter's mounting (vehicle ← IMU) pitches the IMU's x up by as much: both see the
        // same rotation, one from the truth, one from the IMU and the pseudo-measurements.
        assert!(
            (m_pitch - pitch).abs() < 0.5 + 2.0 * s_pitch,
            "{drive}: mounting pitch {m_pitch}° against the truth's {pitch}°"
        );
        // Positions are scored the same in either frame.
        assert_eq!(m.m_ate_m, boxed.m_ate_m);
        in_vehicle += v;
        in_box += b;
    }
    assert!(
        in_vehicle < 0.95 * in_box,
        "the vehicle-frame truth must remove the box's tilt from t_rel: {in_vehicle} against {in_box}"
    );
}
