//! A truth start on an IMU whose biases are not calibrated (`[pipeline.init] bias_trial_s`):
//! KITTI drives given the turn-on biases that the WID car's Xsens DOT shows at its first stop
//! (0.015 rad/s on two axes). The start that trusts zero biases loses the drive; the
//! uncalibrated start run beside it fits the IMU better and goes on, at the trial's end on a
//! drive longer than the trial, at the drive's end on a shorter one. On the same drives as
//! recorded (a calibrated OXTS), the trial keeps the calibrated start and changes no output.

mod shared_data;

use nalgebra::Vector3;
use rinsw::eval::kitti::t_rel;
use rinsw::pipeline::PipelineConfig;

/// 47 s and 110 s of driving: shorter and longer than the trial.
const DRIVES: [&str; 2] = ["2011_09_26_drive_0009", "2011_09_30_drive_0027"];

fn score(seq: &rinsw::dataset::Sequence, cfg: &PipelineConfig) -> (rinsw::replay::Run, f64) {
    let (run, _) = shared_data::run_lstm(seq, cfg);
    let t = t_rel(&run.trajectory(), &seq.gt).expect("t_rel").mean_pct;
    (run, t)
}

#[test]
fn an_uncalibrated_imu_started_from_the_truth_goes_on_with_the_uncalibrated_start() {
    for drive in DRIVES {
        check(drive);
    }
}

fn check(drive: &str) {
    let Some(kitti) = shared_data::dir("kitti", &format!("{drive}/imu.csv")) else {
        return;
    };
    let recorded = rinsw::dataset::load(&kitti.join(drive)).expect("load");
    let t0 = recorded.imu[0].t;
    let t_end = recorded.imu[recorded.imu.len() - 1].t;
    let mut biased = recorded.clone();
    let (bg, ba) = (
        Vector3::new(-0.0147, 0.0173, 0.0043),
        Vector3::new(0.066, -0.025, -0.108),
    );
    for s in &mut biased.imu {
        s.gyro += bg;
        s.acc += ba;
    }
    let trial = PipelineConfig::default();
    assert!(trial.init.bias_trial_s > 0.0, "the trial is on by default");
    let mut off = trial;
    off.init.bias_trial_s = 0.0;

    let (run, t_trial) = score(&biased, &trial);
    let (_, t_off) = score(&biased, &off);
    let outcome = run.bias_trial.expect("a truth start has a trial");
    println!(
        "{drive} with uncalibrated biases: t_rel {t_off:.1} → {t_trial:.1} %; ln-likelihood over {:.0} s: calibrated {:.1}, uncalibrated {:.1}",
        outcome.t - t0, outcome.calibrated, outcome.uncalibrated
    );
    assert!(outcome.uncalibrated_kept);
    // Decided at the trial's end, or at the drive's when it is shorter.
    let due = (t0 + trial.init.bias_trial_s).min(t_end);
    assert!(
        outcome.t >= due - 1e-9 && outcome.t - due < 0.5,
        "decided at {} s, due {due} s",
        outcome.t
    );
    assert!(
        t_trial < 0.3 * t_off,
        "the uncalibrated start must save most of the drive: {t_trial} against {t_off}"
    );
    // The bias it went on with is this IMU's.
    let last = run.outputs.last().expect("outputs");
    let err = (last.state.gyro_bias - bg).norm();
    assert!(err < 0.2 * bg.norm(), "gyro bias off by {err} rad/s");

    // As recorded: the calibrated start stays, to the last output.
    let (run, t_trial) = score(&recorded, &trial);
    let (plain, t_off) = score(&recorded, &off);
    let outcome = run.bias_trial.expect("a truth start has a trial");
    println!(
        "{drive} as recorded: t_rel {t_trial:.2} %; ln-likelihood calibrated {:.1}, uncalibrated {:.1}",
        outcome.calibrated, outcome.uncalibrated
    );
    assert!(!outcome.uncalibrated_kept);
    assert_eq!(t_trial, t_off);
    assert_eq!(run.outputs.len(), plain.outputs.len());
    for (a, b) in run.outputs.iter().zip(&plain.outputs) {
        assert_eq!(a.state.chi.p, b.state.chi.p);
    }
}
