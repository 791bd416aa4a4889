//! `--covariances` through the binary: the shipped covariance model is built in and says what
//! it is, `learned` scales N on a KITTI drive (and says so in Table I and the per-sample CSV),
//! and an IMU of another rate is refused under `learned`, run with the fixed N under `auto`.

#[path = "../../../tests/shared_data/mod.rs"]
mod shared_data;

use std::path::Path;
use std::process::{Command, Output};

fn rinsw(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .current_dir(cwd)
        .args(args)
        .output()
        .expect("runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Table I's title line: it says which covariances ran.
fn title(o: &Output) -> String {
    text(&o.stdout)
        .lines()
        .next()
        .unwrap_or_default()
        .to_string()
}

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn the_covariance_model_file_says_what_it_holds() {
    let o = rinsw(repo(), &["model", "models/rinsw-cov.safetensors"]);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.contains("covariance model of y_lat / y_up"), "{out}");
    assert!(out.contains("IMU rates accepted: 80–125 Hz"), "{out}");
    assert!(out.contains("\"command\""), "{out}");
}

#[test]
fn learned_covariances_scale_n_on_a_kitti_drive() {
    let Some(kitti) = shared_data::dir("kitti", "2011_09_26_drive_0009/imu.csv") else {
        return;
    };
    let drive = kitti.join("2011_09_26_drive_0009");
    let drive = drive.to_str().expect("utf-8 path");
    let out = std::env::temp_dir().join(format!("rinsw-cov-replay-{}", std::process::id()));
    let o = rinsw(
        repo(),
        &[
            "replay",
            drive,
            "--covariances",
            "learned",
            "--out",
            out.to_str().expect("utf-8 path"),
        ],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let csv = std::fs::read_to_string(out.join("rinsw_samples.csv")).expect("csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (lat, status) = (col("n_lat_scale"), col("status"));
    let factors: Vec<f64> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[status] == "run")
        .map(|f| f[lat].parse().expect("number"))
        .collect();
    assert!(!factors.is_empty());
    // Inside the model's range, and not the fixed N.
    assert!(factors.iter().all(|f| (0.0999..=10.01).contains(f)));
    let moved = factors.iter().filter(|f| (**f - 1.0).abs() > 0.01).count();
    assert!(moved > factors.len() / 2, "{moved} of {}", factors.len());
    let _ = std::fs::remove_dir_all(&out);

    let o = rinsw(repo(), &["eval", drive, "--covariances", "learned"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(title(&o).ends_with("covariances: learned"), "{}", title(&o));
    let o = rinsw(repo(), &["eval", drive]);
    assert!(
        title(&o).ends_with("covariances: learned"),
        "the default is the learned N where the model takes the IMU's rate: {}",
        title(&o)
    );
}

#[test]
fn an_imu_of_another_rate_is_refused_or_run_with_the_fixed_noise() {
    let Some(vn) = shared_data::dir("vn100", "makise_2019/imu.csv") else {
        return;
    };
    let drive = vn.join("makise_2019");
    let drive = drive.to_str().expect("utf-8 path");
    let o = rinsw(repo(), &["eval", drive, "--covariances", "learned"]);
    let err = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("takes IMUs of 80–125 Hz, this one runs at 40.0 Hz")
            && err.contains("--covariances fixed"),
        "{err}"
    );
    let o = rinsw(repo(), &["eval", drive, "--covariances", "auto"]);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("makise_2019 RINS-W: fixed covariances"),
        "{err}"
    );
    assert!(title(&o).ends_with("covariances: fixed"), "{}", title(&o));
}
