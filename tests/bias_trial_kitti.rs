//! A truth start on an IMU whose biases are not calibrated (`[pipeline.init] bias_trial_s`):
//! a KITTI drive given the turn-on biases that the WID car's Xsens DOT shows at its first stop
//! (0.015 rad/s on two axes). The start that trusts zero biases loses the drive; the
//! uncalibrated start run beside it for the trial fits the IMU better and goes on. On the
//! same drive as recorded (a calibrated OXTS), the trial keeps the calibrated start and
//! changes no output.

mod shared_data;

use nalgebra::Vector3;
use rinsw::eval::kitti::t_rel;
use rinsw::pipeline::PipelineConfig;

const DRIVE: &str = "2011_09_26_drive_0009";

fn score(seq: &rinsw::dataset::Sequence, cfg: &PipelineConfig) -> (rinsw::replay::Run, f64) {
    let (run, _) = shared_data::run_lstm(seq, cfg);
    let t = t_rel(&run.trajectory(), &seq.gt).expect("t_rel").mean_pct;
    (run, t)
}

#[test]
fn an_uncalibrated_imu_started_from_the_truth_goes_on_with_the_uncalibrated_start() {
    let Some(kitti) = shared_data::dir("kitti", &format!("{DRIVE}/imu.csv")) else {
        return;
    };
    let recorded = rinsw::dataset::load(&kitti.join(DRIVE)).expect("load");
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
        "{DRIVE} with uncalibrated biases: t_rel {t_off:.1} → {t_trial:.1} %; ln-likelihood over {:.0} s: calibrated {:.1}, uncalibrated {:.1}",
        trial.init.bias_trial_s, outcome.calibrated, outcome.uncalibrated
    );
    assert!(outcome.uncalibrated_kept);
    assert!(
        t_trial < 0.2 * t_off,
        "the uncalibrated start must save the drive: {t_trial} against {t_off}"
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
        "{DRIVE} as recorded: t_rel {t_trial:.2} %; ln-likelihood calibrated {:.1}, uncalibrated {:.1}",
        outcome.calibrated, outcome.uncalibrated
    );
    assert!(!outcome.uncalibrated_kept);
    assert_eq!(t_trial, t_off);
    assert_eq!(run.outputs.len(), plain.outputs.len());
    for (a, b) in run.outputs.iter().zip(&plain.outputs) {
        assert_eq!(a.state.chi.p, b.state.chi.p);
    }
}
