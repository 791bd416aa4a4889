//! y_up's pitch model (`[pipeline.filter.pitch]`) on real drives. The car's body squats and
//! dives on its suspension with the forward specific force, so its velocity is not along its
//! x axis while the tyres push or brake. On the KITTI odometry drives:
//!
//! - the truth shows it (seq 05, 06): the OXTS's own velocity pitch against its frame follows
//!   the IMU's low-passed forward specific force, with a slope inside a passenger car's range,
//!   and the default q removes most of its spread;
//! - the filter with the default q has a lower t_rel than the paper's y_up (q = 0) over the
//!   seven (fixed N: 1.29 % against 1.44 %, mean of the drives, measured 2026-12-18).

mod shared_data;

use rinsw::pipeline::PipelineConfig;

const DRIVES: [&str; 2] = ["2011_09_30_drive_0018", "2011_09_30_drive_0020"];

/// The seven odometry drives of `../shared/data/REFERENCE.md`.
const ODOMETRY: [&str; 7] = [
    "2011_10_03_drive_0042",
    "2011_09_30_drive_0016",
    "2011_09_30_drive_0018",
    "2011_09_30_drive_0020",
    "2011_09_30_drive_0027",
    "2011_09_30_drive_0033",
    "2011_09_30_drive_0034",
];

/// The truth's velocity pitch v_z / v_x in its own frame (degrees) against the IMU's forward
/// specific force low-passed with time constant `tau` (m/s²), in 1 s means where the truth
/// moves faster than 3 m/s.
fn pitch_against_force(seq: &rinsw::dataset::Sequence, tau: f64) -> Vec<(f64, f64)> {
    let mut lp = Vec::with_capacity(seq.imu.len());
    let mut f = seq.imu[0].acc.x;
    let mut prev_t = seq.imu[0].t;
    for s in &seq.imu {
        f += ((s.t - prev_t) / tau).min(1.0) * (s.acc.x - f);
        prev_t = s.t;
        lp.push((s.t, f));
    }
    let mut pairs = Vec::new();
    for g in &seq.gt {
        let Some(q) = g.q else { continue };
        let v = q.inverse() * g.v;
        if v.x.is_nan() || v.x <= 3.0 {
            continue;
        }
        let i = lp.partition_point(|&(t, _)| t < g.t - 5e-3);
        if let Some(&(_, f)) = lp.get(i).filter(|(t, _)| (t - g.t).abs() < 5e-3) {
            pairs.push(((v.z / v.x).to_degrees(), f));
        }
    }
    // KITTI's truth is at the IMU's 100 Hz: 100 pairs a second.
    pairs
        .chunks_exact(100)
        .map(|c| (mean(c.iter().map(|p| p.0)), mean(c.iter().map(|p| p.1))))
        .collect()
}

fn mean(x: impl Iterator<Item = f64> + Clone) -> f64 {
    x.clone().sum::<f64>() / x.count() as f64
}

fn variance(x: impl Iterator<Item = f64> + Clone) -> f64 {
    let m = mean(x.clone());
    mean(x.map(|v| (v - m).powi(2)))
}

#[test]
fn the_truth_pitches_with_the_forward_force_and_the_pitch_model_beats_a_level_y_up() {
    let Some(kitti) = shared_data::dir("kitti", &format!("{}/imu.csv", DRIVES[0])) else {
        return;
    };
    let with = PipelineConfig::default();
    let pitch = with.filter.pitch;
    assert!(
        pitch.compliance_deg_per_mps2 < 0.0,
        "the model is on by default"
    );
    let mut level = with;
    level.filter.pitch.compliance_deg_per_mps2 = 0.0;

    for drive in DRIVES {
        let seq = rinsw::dataset::load(&kitti.join(drive)).expect("load");

        let pairs = pitch_against_force(&seq, pitch.time_constant_s);
        assert!(pairs.len() > 60, "{drive}: {} s of driving", pairs.len());
        let (mp, mf) = (
            mean(pairs.iter().map(|p| p.0)),
            mean(pairs.iter().map(|p| p.1)),
        );
        let cov: f64 = pairs.iter().map(|p| (p.0 - mp) * (p.1 - mf)).sum();
        let var_f: f64 = pairs.iter().map(|p| (p.1 - mf).powi(2)).sum();
        let slope = cov / var_f;
        let q = pitch.compliance_deg_per_mps2;
        let spread = variance(pairs.iter().map(|p| p.0));
        let left = variance(pairs.iter().map(|p| p.0 - q * p.1));
        println!(
            "{drive}: truth's velocity pitch {slope:.3} deg per m/s² of forward force; its spread {:.3} deg, {:.3} deg after the default q",
            spread.sqrt(),
            left.sqrt()
        );
        assert!(
            (-0.5..-0.1).contains(&slope),
            "{drive}: slope {slope} outside a passenger car's pitch gradient"
        );
        assert!(
            left < 0.75 * spread,
            "{drive}: the default q explains too little: {left} of {spread}"
        );
    }

    // Table I's t_rel (the truth in the vehicle frame), mean of the seven.
    let (mut t_with, mut t_level) = (0.0, 0.0);
    for drive in ODOMETRY {
        let seq = rinsw::dataset::load(&kitti.join(drive)).expect("load");
        let score = |cfg: &PipelineConfig| {
            let (_, m) = shared_data::run_lstm(&seq, cfg);
            m.t_rel_pct.expect("t_rel")
        };
        let (a, b) = (score(&with), score(&level));
        println!("{drive}: t_rel {b:.2} % with a level y_up, {a:.2} % with the pitch model");
        t_with += a / ODOMETRY.len() as f64;
        t_level += b / ODOMETRY.len() as f64;
    }
    assert!(
        t_with < 0.95 * t_level,
        "the pitch model must help: {t_with} against {t_level}"
    );
}
