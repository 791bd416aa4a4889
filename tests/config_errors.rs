//! One test per class of bad configuration: each error names the key (or file and line), says
//! what is wrong and, for typos, what was meant.

use rinsw::config::{Config, ConfigError, Origin, ProblemKind};
use std::path::PathBuf;

fn err(text: &str) -> ConfigError {
    match Config::from_toml_str(text) {
        Ok(c) => panic!("accepted {text:?}: {c:?}"),
        Err(e) => e,
    }
}

fn msg(text: &str) -> String {
    err(text).to_string()
}

fn env_err(vars: &[(&str, &str)]) -> String {
    let vars = vars.iter().map(|(k, v)| (k.to_string(), v.to_string()));
    match Config::load_with_env(None, vars) {
        Ok(c) => panic!("accepted {c:?}"),
        Err(e) => e.to_string(),
    }
}

/// A file in a fresh temp directory, removed on drop.
struct TempFile(PathBuf);

impl TempFile {
    fn new(name: &str, text: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("rinsw-config-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("rinsw.toml");
        std::fs::write(&path, text).expect("write");
        Self(path)
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(dir) = self.0.parent() {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

#[test]
fn real_time_settings_out_of_range_are_refused_by_key() {
    let m = msg("[daemon.realtime]\npriority = 100\n");
    assert!(
        m.contains("daemon.realtime.priority") && m.contains("1-99"),
        "{m}"
    );
    let m = msg("[daemon.realtime]\ncpus = [0, 5000]\n");
    assert!(
        m.contains("daemon.realtime.cpus") && m.contains("CPU 5000"),
        "{m}"
    );
    let m = msg("[daemon.realtime]\nlock_memory = \"yes\"\n");
    assert!(m.contains("daemon.realtime.lock_memory"), "{m}");
    let ok = Config::load_with_env(
        None,
        [(
            "RINSW_DAEMON__REALTIME__PRIORITY".to_string(),
            "20".to_string(),
        )],
    )
    .expect("a priority from the environment");
    assert_eq!(ok.daemon.realtime.priority, 20);
}

#[test]
fn a_moved_key_names_its_new_place() {
    let m = msg("[can]\nmax_gyro = 35.0\n");
    assert_eq!(
        m,
        "config: can.max_gyro: moved to 'pipeline.limits.max_gyro' (one range for the CAN decoder and the pipeline), at <string>:2"
    );
    let m = env_err(&[("RINSW_CAN__MAX_ACC", "160")]);
    assert!(m.contains("moved to 'pipeline.limits.max_acc'"), "{m}");
}

#[test]
fn unknown_key_names_it_and_suggests_the_nearest() {
    let m = msg("[detecter]\nmodel = \"x.safetensors\"\n");
    assert_eq!(
        m,
        "config: unknown key 'detecter.model' (did you mean 'detector.model'?), at <string>:2"
    );
    let m = msg("[daemon]\ninput_interface = \"can1\"\ninput_iface = \"can1\"\n");
    assert!(
        m.contains("unknown key 'daemon.input_iface' (did you mean 'daemon.input_interface'?), at <string>:3"),
        "{m}"
    );
    // Right name, wrong section.
    let m = msg("[daemon]\nfilter = \"debug\"\n");
    assert!(m.contains("(did you mean 'logging.filter'?)"), "{m}");
    // Nothing close: no suggestion.
    let m = msg("[colour]\nred = 1\n");
    assert_eq!(m, "config: unknown key 'colour.red', at <string>:2");
}

#[test]
fn keys_are_case_sensitive() {
    let m = msg("[Daemon]\nInput_Interface = \"can1\"\n");
    assert!(
        m.contains("unknown key 'Daemon.Input_Interface' (did you mean 'daemon.input_interface'? keys are case-sensitive)"),
        "{m}"
    );
}

#[test]
fn every_problem_is_reported_at_once() {
    let e =
        err("[daemon]\nstate_period_s = \"ten\"\nwatchdg = true\n[logging]\nlevel = \"info\"\n");
    let keys: Vec<&str> = e.problems().iter().map(|p| p.key.as_str()).collect();
    assert_eq!(
        keys,
        ["daemon.state_period_s", "daemon.watchdg", "logging.level"]
    );
    assert_eq!(e.to_string().lines().count(), 3);
}

#[test]
fn wrong_types_name_the_key_and_what_was_expected() {
    for (text, want) in [
        (
            "[daemon]\nstate_period_s = \"ten\"",
            "config: daemon.state_period_s: expected a number, found string \"ten\", at <string>:2",
        ),
        (
            "[daemon]\nwatchdog = 3.5",
            "config: daemon.watchdog: expected true or false, found number 3.5, at <string>:2",
        ),
        (
            "[daemon]\noutput_every_n_samples = 1.5",
            "config: daemon.output_every_n_samples: expected an integer, found number 1.5, at <string>:2",
        ),
        (
            "[daemon]\ninput_interface = 0",
            "config: daemon.input_interface: expected a string, found integer 0, at <string>:2",
        ),
        (
            "daemon = 3",
            "config: daemon: expected a table of keys, found integer 3, at <string>:1",
        ),
        (
            "[pipeline.thresholds]\nvel = true",
            "config: pipeline.thresholds.vel: expected a number, found boolean true, at <string>:2",
        ),
    ] {
        assert_eq!(msg(text), want, "for {text:?}");
    }
}

#[test]
fn bad_enum_names_are_named_with_a_suggestion() {
    let m = msg("[detector]\nkind = \"lstmm\"\n");
    assert!(
        m.starts_with("config: detector.kind: unknown detector 'lstmm' (did you mean 'lstm'?); expected one of none, oracle, lstm, amvd"),
        "{m}"
    );
    assert!(m.ends_with(", at <string>:2"), "{m}");
    let m = msg("[detector]\nweights = \"f16\"\n");
    assert!(
        m.starts_with("config: detector.weights: unknown variant `f16`"),
        "{m}"
    );
    let m = msg("[can.time]\nsource = \"recieve\"\n");
    assert!(
        m.starts_with("config: can.time.source: unknown variant"),
        "{m}"
    );
}

#[test]
fn negative_and_zero_rates_are_rejected() {
    let m = msg("[daemon]\nstate_period_s = -1");
    assert_eq!(
        m,
        "config: daemon.state_period_s: must be a positive number (seconds), got -1, at <string>:2"
    );
    let m = msg("[daemon]\noutput_every_n_samples = -1");
    assert!(
        m.starts_with("config: daemon.output_every_n_samples: invalid value: integer `-1`"),
        "{m}"
    );
    let m = msg("[daemon]\noutput_every_n_samples = 0");
    assert!(m.contains("must be at least 1"), "{m}");
    let m = msg("[pipeline.filter.measurement]\nlat = 0.0");
    assert!(
        m.starts_with("config: pipeline.filter.measurement.lat: must be a positive number"),
        "{m}"
    );
    for bad in ["0.0", "-3", "nan"] {
        let m = msg(&format!(
            "[pipeline.filter.measurement]\nstop_gate_nis = {bad}"
        ));
        assert!(
            m.starts_with(
                "config: pipeline.filter.measurement.stop_gate_nis: must be a positive number"
            ),
            "{m}"
        );
    }
    let m = msg("[pipeline.filter.measurement]\nstop_gate_sigma = 0");
    assert!(
        m.starts_with(
            "config: pipeline.filter.measurement.stop_gate_sigma: must be a positive number"
        ),
        "{m}"
    );
    // inf turns the gate off, and is a valid setting.
    let cfg = Config::from_toml_str("[pipeline.filter.measurement]\nstop_gate_nis = inf");
    assert!(cfg.is_ok_and(|c| c.pipeline.filter.measurement.stop_gate_nis.is_infinite()));
    let m = msg("[pipeline.filter.process]\ngyro = -0.01");
    assert!(
        m.starts_with("config: pipeline.filter.process.gyro: must be a standard deviation"),
        "{m}"
    );
    let m = msg("[pipeline.filter.slip]\nmodel_sigma_mps = -0.05\nlever_prior_m = nan\nmodel_sigma_deg_per_g2 = inf");
    assert!(
        m.contains("pipeline.filter.slip.model_sigma_mps: must be a 1-sigma ≥ 0, got -0.05")
            && m.contains("pipeline.filter.slip.lever_prior_m: must be a 1-sigma ≥ 0, got NaN")
            && m.contains(
                "pipeline.filter.slip.model_sigma_deg_per_g2: must be a 1-sigma ≥ 0, got inf"
            ),
        "{m}"
    );
    let m = msg("[pipeline.init]\nstatic_coloured_log_ratio = -1\nstatic_white_log_ratio = nan");
    assert!(
        m.contains("pipeline.init.static_coloured_log_ratio: must be a positive number")
            && m.contains("pipeline.init.static_white_log_ratio: must be a positive number"),
        "{m}"
    );
    let cfg =
        Config::from_toml_str("[pipeline.init]\nstatic_coloured_log_ratio = 1.2").expect("valid");
    assert_eq!(cfg.pipeline.init.still().coloured_log_ratio, 1.2);
    let m = msg("[pipeline.limits]\ngap_s = nan");
    assert!(
        m.contains("pipeline.limits.gap_s: must be a positive number"),
        "{m}"
    );
}

#[test]
fn thresholds_outside_zero_one_are_rejected() {
    let m = msg("[pipeline.thresholds]\nvel = 1.5\n");
    assert_eq!(
        m,
        "config: pipeline.thresholds.vel: must be a probability in [0, 1], got 1.5, at <string>:2"
    );
    let m = msg("[detector.thresholds]\nlat = -0.1\n");
    assert!(
        m.starts_with("config: detector.thresholds.lat: must be a probability in [0, 1], got -0.1"),
        "{m}"
    );
    // The bounds themselves are fine.
    Config::from_toml_str("[pipeline.thresholds]\nvel = 1.0\nlat = 0.0\n").expect("bounds");
}

#[test]
fn bad_interface_names_are_rejected() {
    let m = msg("[daemon]\ninput_interface = \"\"");
    assert!(
        m.starts_with("config: daemon.input_interface: must name a CAN interface"),
        "{m}"
    );
    let m = msg("[daemon]\noutput_interface = \"can_interface_long\"");
    assert!(m.contains("at most 15"), "{m}");
    let m = msg("[daemon]\noutput_interface = \"can 0\"");
    assert!(m.contains("not a valid interface name"), "{m}");
}

#[test]
fn inconsistent_pairs_and_offline_only_choices_are_rejected() {
    let m = msg("[daemon]\nretry_initial_ms = 1000\nretry_max_ms = 500");
    assert!(
        m.starts_with(
            "config: daemon.retry_max_ms: 500 ms is shorter than daemon.retry_initial_ms"
        ),
        "{m}"
    );
    let m = msg("[detector]\nkind = \"oracle\"");
    assert!(m.contains("cannot run live"), "{m}");
    let m = msg("[can.gyro.y]\nsign = 2");
    assert!(
        m.starts_with("config: can.gyro.y.sign: must be 1 or -1, got 2"),
        "{m}"
    );
    let m = msg("[can.time]\nsource = \"receive\"\nmessage = \"SampleTime\"\n");
    assert_eq!(
        m,
        "config: can.time.message: only used with source = \"signal\", at <string>:3"
    );
    let m = msg("[detector.amvd]\nwindow = 1");
    assert!(m.starts_with("config: detector.amvd.window:"), "{m}");
}

#[test]
fn broken_toml_names_file_and_line() {
    let f = TempFile::new(
        "broken",
        "[daemon]\ninput_interface = \"can0\"\nstate_period_s = = 3\n",
    );
    let e = Config::load_with_env(Some(&f.0), Vec::new()).expect_err("broken");
    let m = e.to_string();
    let want = format!("config: {}:3:", f.0.display());
    assert!(m.starts_with(&want), "{m}");
    match e {
        ConfigError::Syntax { line, .. } => assert_eq!(line, 3),
        other => panic!("not a syntax error: {other:?}"),
    }
    let m = msg("[daemon\ninput_interface = \"can0\"\n");
    assert!(m.starts_with("config: <string>:1:"), "{m}");
    let m = msg("[daemon]\ninput_interface = \"can0\"\ninput_interface = \"can1\"\n");
    assert!(m.starts_with("config: <string>:3:"), "duplicate key: {m}");
}

#[test]
fn missing_file_is_named() {
    let path = std::env::temp_dir().join("rinsw-config-no-such-dir/rinsw.toml");
    let m = Config::load_with_env(Some(&path), Vec::new())
        .expect_err("missing")
        .to_string();
    assert!(
        m.starts_with(&format!("config: cannot read {}:", path.display())),
        "{m}"
    );
}

#[test]
fn problems_in_a_file_carry_its_path_and_line() {
    let f = TempFile::new("lines", "# comment\n\n[daemon]\nstate_period_s = 0\n");
    let e = Config::load_with_env(Some(&f.0), Vec::new()).expect_err("zero period");
    let p = &e.problems()[0];
    assert_eq!(p.key, "daemon.state_period_s");
    assert!(matches!(p.kind, ProblemKind::Invalid(_)));
    assert_eq!(
        p.origin,
        Origin::File {
            path: f.0.display().to_string(),
            line: 4
        }
    );
}

#[test]
fn bad_environment_values_name_the_variable() {
    let m = env_err(&[("RINSW_DAEMON__STATE_PERIOD_S", "abc")]);
    assert_eq!(
        m,
        "config: daemon.state_period_s: expected a number, found string \"abc\", from environment variable RINSW_DAEMON__STATE_PERIOD_S"
    );
    let m = env_err(&[("RINSW_DAEMON__WATCHDOG", "yes")]);
    assert!(m.contains("expected true or false"), "{m}");
    let m = env_err(&[("RINSW_DAEMON__STATE_PERIOD_S", "-5")]);
    assert!(
        m.contains("must be a positive number (seconds), got -5, from environment variable RINSW_DAEMON__STATE_PERIOD_S"),
        "{m}"
    );
    let m = env_err(&[("RINSW_DAEMON__INPUT_INTERFACE", "")]);
    assert!(
        m.contains("daemon.input_interface: must name a CAN interface"),
        "{m}"
    );
}

#[test]
fn mistyped_environment_overrides_are_caught() {
    // A single underscore between section and key.
    let m = env_err(&[("RINSW_DAEMON_INPUT_INTERFACE", "vcan1")]);
    assert_eq!(
        m,
        "config: unknown key 'daemon_input_interface' (did you mean 'daemon.input_interface', RINSW_DAEMON__INPUT_INTERFACE?), from environment variable RINSW_DAEMON_INPUT_INTERFACE"
    );
    let m = env_err(&[("RINSW_DETECTR__MODEL", "/m")]);
    assert!(
        m.contains(
            "unknown key 'detectr.model' (did you mean 'detector.model', RINSW_DETECTOR__MODEL?)"
        ),
        "{m}"
    );
}

#[test]
fn a_log_filter_that_tracing_cannot_read_is_refused() {
    let m = msg("[logging]\nfilter = \"rinsw=loud\"\n");
    assert!(m.contains("logging.filter"), "{m}");
    assert!(m.contains("not a tracing filter"), "{m}");
    let ok = Config::from_toml_str("[logging]\nfilter = \"rinsw=debug,warn\"\n").expect("valid");
    assert_eq!(ok.logging.filter, "rinsw=debug,warn");
}

#[test]
fn bias_trial_settings_out_of_range_are_refused_by_key() {
    let m = msg("[pipeline.init]\nbias_trial_s = -1.0\n");
    assert!(m.contains("pipeline.init.bias_trial_s"), "{m}");
    let m = msg("[pipeline.init]\nbias_trial_margin = inf\n");
    assert!(m.contains("pipeline.init.bias_trial_margin"), "{m}");
    let m = msg("[pipeline.init]\nuncalibrated_gyro_bias_sigma = [0.02, nan, 0.002]\n");
    assert!(
        m.contains("pipeline.init.uncalibrated_gyro_bias_sigma[1]"),
        "{m}"
    );
    let m = msg("[pipeline.init]\nuncalibrated_gyro_bias_sigma = [0.02, 0.02]\n");
    assert!(m.contains("uncalibrated_gyro_bias_sigma"), "{m}");
    // In range: accepted, and 0 turns the trial off.
    let c = Config::from_toml_str("[pipeline.init]\nbias_trial_s = 0.0\n").expect("accepted");
    assert_eq!(c.pipeline.init.bias_trial_s, 0.0);
}

#[test]
fn pitch_model_settings_out_of_range_are_refused_by_key() {
    let m = msg("[pipeline.filter.pitch]\ncompliance_deg_per_mps2 = -30.0\n");
    assert!(
        m.contains("pipeline.filter.pitch.compliance_deg_per_mps2"),
        "{m}"
    );
    let m = msg("[pipeline.filter.pitch]\ntime_constant_s = nan\n");
    assert!(m.contains("pipeline.filter.pitch.time_constant_s"), "{m}");
    let m = msg("[pipeline.filter.pitch]\ntime_constant_s = -0.1\n");
    assert!(m.contains("pipeline.filter.pitch.time_constant_s"), "{m}");
    // 0 is the paper's y_up, and accepted.
    let c = Config::from_toml_str("[pipeline.filter.pitch]\ncompliance_deg_per_mps2 = 0.0\n")
        .expect("accepted");
    assert_eq!(c.pipeline.filter.pitch.compliance_deg_per_mps2, 0.0);
}
