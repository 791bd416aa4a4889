//! The shipped detector models on drives they never saw (models/README.md has the full tables).
//! Floors sit below the measured values, so a broken feature pipeline, a model that no longer
//! loads into the streaming step, or a retrained file that lost the skill fails here. Skips with
//! a reason when `../shared/data` is absent.

mod shared_data;

use rinsw::dataset::{self, labels::LabelConfig};
use rinsw::detector::lstm::{LstmDetector, Model, StreamWeights};
use rinsw::detector::score::{predict, Confusion, Profile, Truth};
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

/// Zero-velocity precision and recall of `model` over `drives` (pooled) with z^VEL threshold
/// `vel`.
fn zero_velocity(model: &str, drives: &[PathBuf], vel: f32) -> (f64, f64) {
    let path = shipped(model);
    let model = Model::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut det = LstmDetector::new(model).unwrap_or_else(|e| panic!("{e}"));
    let th = Thresholds {
        vel,
        ..Thresholds::default()
    };
    let mut c = Confusion::default();
    for drive in drives {
        let seq = dataset::load(drive).unwrap_or_else(|e| panic!("{e}"));
        let truth = Truth::of(&seq, &LabelConfig::for_sequence(&seq));
        det.reset();
        let one = truth.confusion(&predict(&mut det, &seq.imu, &th), Profile::Vel);
        println!("{} on {}: {one:?}", path.display(), drive.display());
        c += one;
    }
    println!(
        "{} pooled: precision {:.3} recall {:.3}",
        path.display(),
        c.precision(),
        c.recall()
    );
    (c.precision(), c.recall())
}

#[test]
fn the_wid_model_finds_the_stops_of_a_held_out_wid_trial() {
    let Some(d) = data() else { return };
    // Measured 0.814 / 0.874 (ideal AMVD, tuned on this very trial: 0.742 / 0.834).
    let (p, r) = zero_velocity("wid-xsens-dot.safetensors", &[d.join("wid/trial09")], 0.5);
    assert!(p >= 0.78 && r >= 0.84, "precision {p:.3}, recall {r:.3}");
}

#[test]
fn the_default_model_finds_the_held_out_kitti_stops() {
    let Some(d) = data() else { return };
    // The 7 held-out KITTI drives with stops, at the stored 0.95: measured 0.969 / 0.542
    // (ideal AMVD, tuned on these drives: 0.948 / 0.805; the previous default 0.919 / 0.505).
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
    let (p, r) = zero_velocity("rinsw-default.safetensors", &drives, 0.95);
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
    let th = Thresholds::default();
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
    // Measured 1.4e-2 and 20 of 33245 (each drive from the zero state).
    assert!(
        worst < 0.05 && (differ as f64) < 1e-3 * n as f64,
        "{worst} / {differ} of {n}"
    );
}
