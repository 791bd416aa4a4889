//! The three VN-100 drives of another car (`../shared/data/vn100`: 40 Hz, 1 Hz consumer GPS
//! truth), IMU mounted by hand for each drive: with the shipped detector and the default
//! filter (mounting and slip model estimated), the aligned m-ATE stays within 1 % of the
//! distance on each (#14 asks for 2 %), and the one stop the detector calls while the car
//! pulls away (freecode23_2024 at 110 s, at 5 m/s) is refused.

mod shared_data;

use rinsw::dataset;
use rinsw::pipeline::PipelineConfig;

#[test]
fn every_vn100_drive_stays_within_two_percent_of_its_distance() {
    let Some(root) = shared_data::dir("vn100", "freecode23_2024/imu.csv") else {
        return;
    };
    for name in ["aaronpan_2024", "freecode23_2024", "makise_2019"] {
        let seq = dataset::load(&root.join(name)).expect("drive");
        let (r, m) = shared_data::run_lstm(&seq, &PipelineConfig::default());
        let share = m.aligned_m_ate_m / m.distance_m;
        println!(
            "{name}: aligned m-ATE {:.1} m over {:.0} m ({:.2} %), stops refused {}",
            m.aligned_m_ate_m,
            m.distance_m,
            100.0 * share,
            r.counters.stops_refused
        );
        // (#14 asks for 2 %; measured 0.43–0.49 %, and 2.0 % on freecode23 with its false stop
        // taken: 1 % tells the two apart.)
        assert!(share <= 0.01, "{name}: {:.2} %", 100.0 * share);
        if name == "freecode23_2024" {
            assert_eq!(r.counters.stops_refused, 1, "{name}");
            // Taken, the same stop zeroes 5 m/s and levels the IMU on a car accelerating at
            // 1.5 m/s²: the velocity runs away (aligned m-ATE 73 m, 2.0 %).
            let mut paper = PipelineConfig::default();
            paper.filter.measurement.stop_gate_nis = f64::INFINITY;
            let (_, taken) = shared_data::run_lstm(&seq, &paper);
            println!("{name} with the stop taken: {:.1} m", taken.aligned_m_ate_m);
            assert!(taken.aligned_m_ate_m > 2.0 * m.aligned_m_ate_m);
        } else {
            assert_eq!(r.counters.stops_refused, 0, "{name}");
        }
    }
}
