//! `eval --t-rel-frame` through the binary: the three ways of pairing attitudes give three
//! t_rel and one set of position metrics, and the pairing that needs the truth to be the IMU's
//! is refused on a turned IMU.

#[path = "../../../tests/shared_data/mod.rs"]
mod shared_data;

use std::process::{Command, Output};

fn rinsw(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .args(args)
        .output()
        .expect("runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The RINS-W row of `eval --json`: (t_rel %, m-ATE m), after checking that it names the
/// pairing it was scored with.
fn rinsw_row(o: &Output, frame: &str) -> (f64, f64) {
    assert!(o.status.success(), "{}", text(&o.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let row = doc["sequences"]
        .as_array()
        .expect("rows")
        .iter()
        .find(|r| r["method"] == "RINS-W")
        .expect("a RINS-W row");
    assert_eq!(row["t_rel_frame"], frame, "{row}");
    let num = |k: &str| row[k].as_f64().unwrap_or_else(|| panic!("{k} in {row}"));
    (num("t_rel_pct"), num("m_ate_m"))
}

/// KITTI seq 04 (30 s), or `None` (with the reason printed) without the shared data.
fn drive() -> Option<String> {
    let kitti = shared_data::dir("kitti", "2011_09_30_drive_0016/imu.csv")?;
    let path = kitti.join("2011_09_30_drive_0016");
    Some(path.to_str().expect("utf-8 path").to_string())
}

#[test]
fn the_three_pairings_score_one_trajectory_with_one_position_error() {
    let Some(drive) = drive() else {
        return;
    };
    let drive = drive.as_str();
    let score = |frame: Option<&str>| {
        let mut args = vec!["eval", drive, "--json"];
        args.extend(frame.map(|f| ["--t-rel-frame", f]).into_iter().flatten());
        rinsw_row(&rinsw(&args), frame.unwrap_or("vehicle"))
    };
    let default = score(None);
    let vehicle = score(Some("vehicle"));
    let imu = score(Some("imu"));
    let boxed = score(Some("box"));
    println!("t_rel: vehicle {vehicle:?}, imu {imu:?}, box {boxed:?}");
    assert_eq!(default, vehicle, "vehicle is the default");
    assert!(
        vehicle.1 == imu.1 && imu.1 == boxed.1,
        "positions do not depend on it"
    );
    // This drive's OXTS box is tilted 0.3° from the direction of travel: scoring the vehicle
    // attitude against the box as recorded counts that tilt; the two consistent pairings do not.
    assert!(
        vehicle.0 < boxed.0 && imu.0 < boxed.0,
        "vehicle {} / imu {} against box {}",
        vehicle.0,
        imu.0,
        boxed.0
    );
}

#[test]
fn the_imu_pairing_is_refused_on_a_turned_imu_and_a_typo_is_named() {
    let Some(drive) = drive() else {
        return;
    };
    let drive = drive.as_str();
    let o = rinsw(&["eval", drive, "--t-rel-frame", "imu", "--mount-imu=1,2,3"]);
    let err = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("--t-rel-frame imu") && err.contains("--mount-imu"),
        "{err}"
    );
    // The table's title says which pairing it scored.
    let o = rinsw(&["eval", drive, "--t-rel-frame", "box"]);
    let title = text(&o.stdout)
        .lines()
        .next()
        .unwrap_or_default()
        .to_string();
    assert!(title.contains("t_rel (%, --t-rel-frame box)"), "{title}");
    let o = rinsw(&["eval", drive, "--t-rel-frame", "vehicel"]);
    let err = text(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("vehicle"), "{err}");
}
