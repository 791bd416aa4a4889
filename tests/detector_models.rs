//! The shipped detector models on drives they never saw (models/README.md has the full tables).
//! Floors sit below the measured values, so a broken feature pipeline, a model that no longer
//! loads into the streaming step, or a retrained file that lost the skill fails here. Skips with
//! a reason when `../shared/data` is absent.

mod shared_data;

use rinsw::dataset::{self, labels::LabelConfig};
use rinsw::detector::lstm::{LstmDetector, Model};
use rinsw::detector::score::{predict, Profile, Truth};
use rinsw::detector::Thresholds;
use std::path::{Path, PathBuf};

fn data() -> Option<PathBuf> {
    shared_data::dir("", "wid/trial09/imu.csv")
}

/// Zero-velocity precision and recall of `model` on `drive` with z^VEL threshold `vel`.
fn zero_velocity(model: &str, drive: &Path, vel: f32) -> (f64, f64) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(model);
    let model = Model::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut det = LstmDetector::new(model).unwrap_or_else(|e| panic!("{e}"));
    let seq = dataset::load(drive).unwrap_or_else(|e| panic!("{e}"));
    let truth = Truth::of(&seq, &LabelConfig::for_sequence(&seq));
    let th = Thresholds {
        vel,
        ..Thresholds::default()
    };
    let c = truth.confusion(&predict(&mut det, &seq.imu, &th), Profile::Vel);
    println!(
        "{} on {}: {c:?} precision {:.3} recall {:.3}",
        path.display(),
        drive.display(),
        c.precision(),
        c.recall()
    );
    (c.precision(), c.recall())
}

#[test]
fn the_wid_model_finds_the_stops_of_a_held_out_wid_trial() {
    let Some(d) = data() else { return };
    // Measured 0.814 / 0.874 (ideal AMVD, tuned on this very trial: 0.742 / 0.834).
    let (p, r) = zero_velocity("wid-xsens-dot.safetensors", &d.join("wid/trial09"), 0.5);
    assert!(p >= 0.78 && r >= 0.84, "precision {p:.3}, recall {r:.3}");
}

#[test]
fn the_default_model_finds_a_held_out_kitti_stop() {
    let Some(d) = data() else { return };
    // Drive 0051 stops for 13.7 s mid-drive.
    let (p, r) = zero_velocity(
        "rinsw-default.safetensors",
        &d.join("kitti/2011_09_26_drive_0051"),
        0.95,
    );
    assert!(p >= 0.9 && r >= 0.5, "precision {p:.3}, recall {r:.3}");
}
