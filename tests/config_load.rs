//! The configuration as shipped, the defaults, environment overrides and partial tables.

use rinsw::can::codec::config::TimeSource;
use rinsw::config::{env_var_for, Config};
use rinsw::detector::lstm::StreamWeights;
use rinsw::detector::DetectorKind;
use std::path::{Path, PathBuf};

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rinsw.toml")
}

fn env(vars: &[(&str, &str)]) -> Vec<(String, String)> {
    vars.iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

#[test]
fn shipped_file_is_the_defaults() {
    let c = Config::load_with_env(Some(&shipped()), env(&[])).expect("shipped file loads");
    assert_eq!(c, Config::default());
}

/// Every key appears in the shipped file, set or as a `#key = value` line (optional keys),
/// and the commented-out values are valid too.
#[test]
fn shipped_file_lists_every_key() {
    let text = std::fs::read_to_string(shipped()).expect("read");
    let uncommented: String = text
        .lines()
        .map(|l| match l.strip_prefix('#') {
            Some(rest) if rest.starts_with(|c: char| c.is_ascii_lowercase() || c == '[') => rest,
            _ => l,
        })
        .collect::<Vec<_>>()
        .join("\n");
    let all = Config::from_toml_str(&uncommented).expect("optional keys are valid");
    assert!(all.detector.thresholds.is_some() && all.detector.model.is_some());
    let table: toml::Table = toml::from_str(&uncommented).expect("toml");
    let mut keys = Vec::new();
    fn walk(t: &toml::Table, path: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            match v {
                toml::Value::Table(inner) => walk(inner, &p, out),
                _ => out.push(p),
            }
        }
    }
    walk(&table, "", &mut keys);
    keys.sort();
    assert_eq!(keys, Config::keys());
}

#[test]
fn nothing_given_is_the_defaults() {
    assert_eq!(Config::from_toml_str("").expect("empty"), Config::default());
    assert_eq!(
        Config::load_with_env(None, env(&[])).expect("no file"),
        Config::default()
    );
}

#[test]
fn to_toml_round_trips() {
    let mut c = Config::default();
    c.daemon.input_interface = "vcan3".into();
    c.detector.kind = DetectorKind::Amvd;
    c.detector.thresholds = Some(rinsw::detector::Thresholds {
        vel: 0.7,
        ..Default::default()
    });
    c.pipeline.filter.process.gyro = 0.0123;
    c.can.time = TimeSource::Receive;
    let text = c.to_toml().expect("serialise");
    assert_eq!(Config::from_toml_str(&text).expect("parse"), c);
}

#[test]
fn environment_overrides_the_file() {
    let c = Config::load_with_env(
        Some(&shipped()),
        env(&[
            ("RINSW_DAEMON__INPUT_INTERFACE", "vcan1"),
            ("RINSW_DAEMON__WATCHDOG", "false"),
            ("RINSW_DAEMON__OUTPUT_EVERY_N_SAMPLES", "10"),
            ("RINSW_PIPELINE__FILTER__PROCESS__GYRO", "0.02"),
            ("RINSW_DETECTOR__KIND", "amvd"),
            ("RINSW_DETECTOR__THRESHOLDS__VEL", "0.9"),
            ("RINSW_CAN__GYRO__Z__SIGN", "-1"),
            ("rinsw_logging__filter", "debug"),
            // Not config: no `__` and no section name.
            ("RINSW_FONT", "/usr/share/fonts/x.ttf"),
            ("PATH", "/usr/bin"),
        ]),
    )
    .expect("overrides apply");
    assert_eq!(c.daemon.input_interface, "vcan1");
    assert_eq!(c.daemon.output_interface, "can0");
    assert!(!c.daemon.watchdog);
    assert_eq!(c.daemon.output_every_n_samples, 10);
    assert_eq!(c.pipeline.filter.process.gyro, 0.02);
    assert_eq!(c.pipeline.filter.process.acc, 0.2);
    assert_eq!(c.detector.kind, DetectorKind::Amvd);
    let t = c.detector.thresholds.expect("override set");
    assert_eq!((t.vel, t.ang), (0.9, 0.95));
    assert_eq!(c.can.gyro.z.sign, -1);
    assert_eq!(c.can.gyro.z.signal, "gyrZ", "rest of the axis kept");
    assert_eq!(c.logging.filter, "debug");
}

#[test]
fn environment_wins_over_a_value_in_the_file() {
    let dir = std::env::temp_dir().join(format!("rinsw-config-env-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("rinsw.toml");
    std::fs::write(
        &path,
        "[daemon]\ninput_interface = \"can1\"\nstate_period_s = 5\n",
    )
    .expect("write");
    let c = Config::load_with_env(
        Some(&path),
        env(&[("RINSW_DAEMON__INPUT_INTERFACE", "vcan7")]),
    )
    .expect("load");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(c.daemon.input_interface, "vcan7");
    assert_eq!(
        c.daemon.state_period_s, 5.0,
        "integer accepted for a float key"
    );
}

#[test]
fn env_var_names_follow_the_convention() {
    assert_eq!(
        env_var_for("daemon.input_interface"),
        "RINSW_DAEMON__INPUT_INTERFACE"
    );
    assert_eq!(
        env_var_for("pipeline.filter.process.gyro_bias"),
        "RINSW_PIPELINE__FILTER__PROCESS__GYRO_BIAS"
    );
}

#[test]
fn partial_tables_keep_the_other_defaults() {
    let c = Config::from_toml_str("[can.gyro.z]\nsign = -1\n[pipeline.limits]\ngap_s = 0.1\n")
        .expect("partial");
    assert_eq!(c.can.gyro.z.sign, -1);
    assert_eq!(c.can.gyro.z.message, "RateOfTurn");
    assert_eq!(c.can.gyro.x, Config::default().can.gyro.x);
    assert_eq!(c.pipeline.limits.gap_s, 0.1);
    assert_eq!(c.pipeline.limits.max_gap_s, 10.0);
}

#[test]
fn another_time_source_replaces_the_default_one() {
    let c = Config::from_toml_str("[can.time]\nsource = \"receive\"\n").expect("receive");
    assert_eq!(c.can.time, TimeSource::Receive);
    let c = Config::from_toml_str("[can.time]\nscale = 0.001\n").expect("same variant merges");
    assert_eq!(
        c.can.time,
        TimeSource::Signal {
            message: "SampleTime".into(),
            signal: "SampleTimeFine".into(),
            scale: 0.001
        }
    );
}

#[test]
fn detector_section_builds_the_replay_spec() {
    let c = Config::from_toml_str(
        "[detector]\nkind = \"amvd\"\nmodel = \"/m.safetensors\"\n[detector.amvd]\nwindow = 50\ngamma = 0.002\n",
    )
    .expect("detector");
    let spec = c.detector.spec();
    assert_eq!(spec.kind, DetectorKind::Amvd);
    assert_eq!(spec.model, PathBuf::from("/m.safetensors"));
    assert_eq!(
        spec.amvd,
        rinsw::detector::amvd::ClassicalConfig::amvd(50, 0.002)
    );
    assert_eq!(spec.thresholds, None);
    assert_eq!(spec.weights, StreamWeights::F32);
    let c = Config::from_toml_str("[detector]\nweights = \"bf16\"\n").expect("bf16");
    assert_eq!(c.detector.spec().weights, StreamWeights::Bf16);
}

/// Each example under `config/examples` loads, and its DBC and `[can]` mapping make an IMU
/// assembler and encoder (run from the repository root, as its comments say).
#[test]
fn example_configs_load_and_map_their_imu() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("config/examples");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).expect("config/examples") {
        let p = e.expect("entry").path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let c = Config::load_with_env(Some(&p), env(&[])).expect("example loads");
        let dbc = c
            .daemon
            .input_dbc
            .as_ref()
            .expect("an example names its IMU's DBC");
        let db = rinsw::can::dbc::Database::load(&root.join(dbc)).expect("its DBC loads");
        assert!(db.warnings.is_empty(), "{}: {:?}", p.display(), db.warnings);
        rinsw::can::codec::assembler::ImuAssembler::new(&db, &c.can, c.pipeline.limits.range())
            .expect("the mapping fits the DBC");
        rinsw::can::codec::imu_encoder::ImuEncoder::new(&db, &c.can).expect("and encodes");
        n += 1;
    }
    assert!(n >= 1, "no example in {}", dir.display());
}
