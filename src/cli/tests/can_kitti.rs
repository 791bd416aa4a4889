//! A real KITTI drive through CAN and back: encode imu.csv per dbc/rinsw.dbc, write and read
//! the candump log (with the comma2k19 RAV4 bus as background traffic), assemble samples, and
//! compare with the drive within the DBC's quantisation. Also the `encode` / `decode` commands'
//! files and CSV conventions, and `encode --config` for another IMU's (CAN FD) DBC. Skips with
//! a reason when `../shared/data` is absent.

#[path = "../../../tests/fd_imu/mod.rs"]
mod fd_imu;
#[path = "../../../tests/shared_data/mod.rs"]
mod shared_data;

use rinsw::can::codec::assembler::{ImuAssembler, Outcome};
use rinsw::can::codec::config::CodecConfig;
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::dbc::Database;
use rinsw::can::log::{self, Iface, LogReader, LogRecord, Policy};
use rinsw::dataset;
use rinsw::pipeline::InputLimits;
use std::path::{Path, PathBuf};

fn data() -> Option<PathBuf> {
    shared_data::dir("", "kitti/2011_09_26_drive_0009/imu.csv")
}

#[test]
fn a_kitti_drive_round_trips_through_can_frames_and_a_log() {
    let Some(d) = data() else { return };
    let seq = dataset::load(&d.join("kitti/2011_09_26_drive_0009")).expect("loads");
    let db = Database::builtin().expect("built-in DBC");
    let cfg = CodecConfig::default();
    let mut enc = ImuEncoder::new(&db, &cfg).expect("encoder");
    let iface = Iface::new("can0").expect("name");
    let mut ours = Vec::new();
    for s in &seq.imu {
        let t_us = (s.t * 1e6).round() as u64;
        for f in enc.encode(s).expect("encodes").frames() {
            ours.push(LogRecord {
                t_us,
                iface,
                frame: *f,
            });
        }
    }
    let comma = d.join("comma2k19/rav4_highway_60s/can.log");
    let background = if comma.is_file() {
        log::read_all(&comma, Policy::Strict).expect("reads").0
    } else {
        Vec::new()
    };
    let merged = log::merge(&ours, &background);
    let mut text = Vec::new();
    for r in &merged {
        log::write_record(&mut text, r).expect("writes");
    }
    let mut asm = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler");
    let mut out = Vec::new();
    for r in LogReader::new(text.as_slice(), "merged.log", Policy::Strict) {
        let r = r.expect("parses");
        match asm.push(&r.frame, r.t()) {
            Outcome::Sample(s) => out.push(s),
            Outcome::Rejected(e) => panic!("{}", asm.explain(&e)),
            _ => {}
        }
    }
    assert_eq!(out.len(), seq.imu.len());
    let (mut dt, mut dg, mut da) = (0.0f64, 0.0f64, 0.0f64);
    for (a, b) in out.iter().zip(&seq.imu) {
        dt = dt.max((a.t - b.t).abs());
        dg = dg.max((a.gyro - b.gyro).amax());
        da = da.max((a.acc - b.acc).amax());
    }
    let c = asm.counters();
    println!(
        "{}: {} samples, {} background frames ignored; max |Δt| {dt:.2e} s, |Δω| {dg:.2e} rad/s, |Δa| {da:.2e} m/s²",
        seq.name,
        out.len(),
        c.ignored_unknown
    );
    assert_eq!(c.ignored_unknown as usize, background.len());
    assert!(dt <= 0.5e-4 + 1e-9, "time quantum 100 µs");
    assert!(dg <= (0.0625f64 / 2.0).to_radians() + 1e-12, "1/16 deg/s");
    assert!(da <= 1.0 / 512.0 + 1e-12, "1/256 m/s²");
}

#[test]
fn encode_and_decode_commands_write_the_conventional_files() {
    let Some(d) = data() else { return };
    let bin = env!("CARGO_BIN_EXE_rinsw");
    let tmp = std::env::temp_dir().join(format!("rinsw-can-cli-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("tmp dir");
    let logp = tmp.join("drive.log");
    let seq = d.join("kitti/2011_09_26_drive_0009");
    let mut cmd = std::process::Command::new(bin);
    cmd.arg("encode").arg(&seq).arg("-o").arg(&logp);
    let comma = d.join("comma2k19/rav4_highway_60s/can.log");
    if comma.is_file() {
        cmd.arg("--merge").arg(&comma);
    }
    let st = cmd.status().expect("runs");
    assert!(st.success());
    let dbc = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join("dbc/rinsw.dbc");
    let csv = std::process::Command::new(bin)
        .arg("decode")
        .arg(&logp)
        .arg("--dbc")
        .arg(&dbc)
        .arg("--csv")
        .output()
        .expect("runs");
    assert!(
        csv.status.success(),
        "{}",
        String::from_utf8_lossy(&csv.stderr)
    );
    let text = String::from_utf8(csv.stdout).expect("utf-8");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,bus,id,message,signal,value"));
    let first: Vec<&str> = lines.next().expect("a row").split(',').collect();
    assert_eq!(
        first[1..5],
        ["can0", "0x005", "SampleTime", "SampleTimeFine"]
    );
    assert!(
        first[5].parse::<f64>().is_ok(),
        "plain number: {}",
        first[5]
    );
    let n_imu = dataset::load(&seq).expect("loads").imu.len();
    let gyr_rows = text
        .lines()
        .filter(|l| l.contains(",RateOfTurn,gyrZ,"))
        .count();
    assert_eq!(gyr_rows, n_imu);
    for l in text.lines().skip(1) {
        let v = l.rsplit(',').next().unwrap_or("");
        assert!(
            !v.contains(['e', 'E']) && v.parse::<f64>().is_ok(),
            "plain decimal: {l}"
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// Run the binary; panics with its stderr unless it succeeds.
fn rinsw_ok(args: &[&std::ffi::OsStr]) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .args(args)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "rinsw {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `encode --config` writes the frames of the config's IMU mapping (here a CAN FD IMU's DBC), and
/// `run --config` with the same file reads every sample back from them.
#[test]
fn encode_with_a_config_writes_what_run_with_that_config_reads() {
    let Some(d) = data() else { return };
    let tmp = std::env::temp_dir().join(format!("rinsw-encode-config-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("tmp dir");
    let dbc = tmp.join("fd_imu.dbc");
    std::fs::write(&dbc, fd_imu::DBC).expect("dbc");
    let cfg = tmp.join("fd_imu.toml");
    std::fs::write(&cfg, fd_imu::config(&dbc, &tmp.join("state.json"))).expect("config");
    let seq = d.join("kitti/2011_09_26_drive_0009");
    let logp = tmp.join("fd.log");
    rinsw_ok(&[
        "encode".as_ref(),
        seq.as_os_str(),
        "--config".as_ref(),
        cfg.as_os_str(),
        "-o".as_ref(),
        logp.as_os_str(),
    ]);
    let n_imu = dataset::load(&seq).expect("loads").imu.len();
    let text = std::fs::read_to_string(&logp).expect("log");
    let fd_lines = text.lines().filter(|l| l.contains(" 610##1")).count();
    assert_eq!(fd_lines, n_imu, "one 32-byte FD frame of 0x610 per sample");
    assert_eq!(
        text.lines().count(),
        n_imu,
        "nothing of the default mapping"
    );
    let summary = tmp.join("summary.json");
    let nav = tmp.join("nav.log");
    rinsw_ok(&[
        "run".as_ref(),
        "--config".as_ref(),
        cfg.as_os_str(),
        "--input-log".as_ref(),
        logp.as_os_str(),
        "--output-log".as_ref(),
        nav.as_os_str(),
        "--summary".as_ref(),
        summary.as_os_str(),
    ]);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    assert_eq!(s["gateway"]["samples"].as_u64(), Some(n_imu as u64), "{s}");
    assert_eq!(s["assembler"]["rejected_dlc"].as_u64(), Some(0), "{s}");
    let _ = std::fs::remove_dir_all(&tmp);
}
