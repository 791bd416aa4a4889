//! The binary carries its default detector: run from a folder with no `models/` (a vehicle's
//! /usr/local/bin, a deleted source tree), the default `--detector lstm` is the built-in copy
//! of models/rinsw-default.safetensors and gives what the file gives.

#[path = "../../../tests/shared_data/mod.rs"]
mod shared_data;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn rinsw(cwd: &Path, args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .current_dir(cwd)
        .args(args)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "rinsw {args:?} in {}: {}",
        cwd.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// An empty folder of this test's own, and the repository (where models/ is).
fn folders(tag: &str) -> (PathBuf, PathBuf) {
    let empty = std::env::temp_dir().join(format!("rinsw-builtin-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&empty).expect("temp dir");
    (
        empty,
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")),
    )
}

#[test]
fn the_default_model_is_built_in() {
    let (empty, repo) = folders("model");
    let model = "models/rinsw-default.safetensors";
    let text = |o: Output| String::from_utf8_lossy(&o.stdout).into_owned();
    let built_in = text(rinsw(&empty, &["model", model]));
    let file = text(rinsw(&repo, &["model", model]));
    let (head, rest) = built_in.split_once('\n').expect("lines");
    assert!(head.ends_with("(built in)"), "{head}");
    // The same network, thresholds and provenance as the file.
    assert_eq!(Some(rest), file.split_once('\n').map(|(_, r)| r));
    // A model named explicitly is never replaced by the built-in one.
    let missing = Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .current_dir(&empty)
        .args(["model", "models/mine.safetensors"])
        .output()
        .expect("runs");
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        err.contains("models/mine.safetensors: No such file"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&empty);
}

#[test]
fn a_drive_run_outside_the_repository_matches_one_run_in_it() {
    let Some(d) = shared_data::dir("kitti", "2011_09_26_drive_0015/imu.csv") else {
        return;
    };
    let drive = d.join("2011_09_26_drive_0015");
    let drive = drive.to_str().expect("utf-8 path");
    let (empty, repo) = folders("eval");
    let table =
        |cwd: &Path| String::from_utf8_lossy(&rinsw(cwd, &["eval", drive]).stdout).into_owned();
    let outside = table(&empty);
    assert!(outside.contains("RINS-W"), "{outside}");
    assert_eq!(outside, table(&repo));
    let _ = std::fs::remove_dir_all(&empty);
}
