//! The shipped detector models on drives they never saw (models/README.md has the full tables).
//! Floors sit below the measured values, so a broken feature pipeline, a model that no longer
//! loads into the streaming step, or a retrained file that lost the skill fails here. Skips with
//! a reason when `../shared/data` is absent.

mod shared_data;

use rinsw::dataset::{self, labels::LabelConfig};
use rinsw::detector::lstm::{LstmDetector, Model, StreamWeights};
use rinsw::detector::score::{Confusion, Truth};
use rinsw::detector::Profile;
use rinsw::detector::{Detector, Thresholds};
use std::path::{Path, PathBuf};

fn data() -> Option<PathBuf> {
    shared_data::dir("", "wid/trial09/imu.csv")
}

/// A shipped model file.
fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
}

/// Zero-velocity precision and recall of the shipped default model over `drives` (pooled) at
/// the thresholds stored in the file, scored inside the pipeline as the daemon runs it (the
/// static test gives the detector its at-rest reference).
fn zero_velocity(drives: &[PathBuf]) -> (f64, f64) {
    let path = shipped("rinsw-default.safetensors");
    let load = || Model::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let th: Thresholds = load().net.cfg.thresholds;
    let mut c = Confusion::default();
    for drive in drives {
        let seq = dataset::load(drive).unwrap_or_else(|e| panic!("{e}"));
        let truth = Truth::of(&seq, &LabelConfig::for_sequence(&seq));
        let det = LstmDetector::new(load()).unwrap_or_else(|e| panic!("{e}"));
        let scores = rinsw::replay::pipeline_scores(&seq.imu, Box::new(det), th);
        let flags: Vec<_> = scores.iter().map(|s| th.flags(s)).collect();
        let one = truth.confusion(&flags, Profile::Vel);
        println!("{} on {}: {one:?}", path.display(), drive.display());
        c += one;
    }
    println!(
        "{} pooled at z_vel threshold {:.2}: precision {:.3} recall {:.3}",
        path.display(),
        th.vel,
        c.precision(),
        c.recall()
    );
    (c.precision(), c.recall())
}

#[test]
fn the_default_model_finds_the_stops_of_the_held_out_wid_trials() {
    let Some(d) = data() else { return };
    // Trials 09 and 10 pooled, at the stored 0.80: measured 0.961 / 0.895 (ideal AMVD, tuned
    // on these very trials: 0.330 / 1.000; the removed per-vehicle WID model found no stop of
    // trial10 at any threshold).
    let (p, r) = zero_velocity(&[d.join("wid/trial09"), d.join("wid/trial10")]);
    assert!(p >= 0.9 && r >= 0.8, "precision {p:.3}, recall {r:.3}");
}

#[test]
fn the_default_model_finds_the_held_out_kitti_stops() {
    let Some(d) = data() else { return };
    // The 7 held-out KITTI drives with stops, at the stored 0.80: measured 1.000 / 0.532
    // (ideal AMVD, tuned on these drives: 0.948 / 0.805; the KITTI-only raw-input model before
    // it 0.969 / 0.542).
    let drives: Vec<PathBuf> = [
        "2011_09_26_drive_0009",
        "2011_09_26_drive_0051",
        "2011_09_26_drive_0084",
        "2011_09_26_drive_0101",
        "2011_09_30_drive_0018",
        "2011_09_30_drive_0034",
        "2011_10_03_drive_0047",
    ]
    .iter()
    .map(|n| d.join("kitti").join(n))
    .collect();
    let (p, r) = zero_velocity(&drives);
    assert!(p >= 0.95 && r >= 0.5, "precision {p:.3}, recall {r:.3}");
}

#[test]
fn bf16_weights_keep_the_default_models_scores_on_a_real_drive() {
    let Some(d) = data() else { return };
    let path = shipped("rinsw-default.safetensors");
    let load = || Model::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut exact = LstmDetector::new(load()).unwrap_or_else(|e| panic!("{e}"));
    let mut half =
        LstmDetector::with_weights(load(), StreamWeights::Bf16).unwrap_or_else(|e| panic!("{e}"));
    let th = load().net.cfg.thresholds;
    // A drive with a long stop (0051) and one whose stop scores near the threshold (0018).
    let (mut worst, mut differ, mut n) = (0f32, 0usize, 0usize);
    for name in ["2011_09_26_drive_0051", "2011_09_30_drive_0018"] {
        let seq = dataset::load(&d.join("kitti").join(name)).unwrap_or_else(|e| panic!("{e}"));
        // Each drive from the zero state, as replay runs it.
        exact.reset();
        half.reset();
        for s in &seq.imu {
            let (a, b) = (exact.step(s), half.step(s));
            for k in 0..4 {
                worst = worst.max((a.0[k] - b.0[k]).abs());
            }
            differ += usize::from(th.flags(&a) != th.flags(&b));
            n += 1;
        }
    }
    println!("bf16 against f32: largest score difference {worst:.2e}, flags differ on {differ} of {n} samples");
    assert!(
        worst > 0.0,
        "the bf16 path computed exactly the f32 scores: not rounded?"
    );
    // Measured 4.7e-3 and 0 of 33245 (each drive from the zero state; the raw-input model
    // before it: 1.4e-2 and 20).
    assert!(
        worst < 0.05 && (differ as f64) < 1e-3 * n as f64,
        "{worst} / {differ} of {n}"
    );
}
