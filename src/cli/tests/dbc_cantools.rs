//! `rinsw decode --csv` against cantools, the tool automotive engineers check DBCs with: random
//! frames for every message of every DBC in `tests/dbc` (one feature each: negative factors,
//! CAN FD, long names, multiplexing, floats, extended IDs, big-endian layouts) and in
//! `../shared/dbc-corpus/opendbc`, decoded both ways by `tests/cantools/crosscheck.py` and
//! compared value by value (relative 1e-6). Where the two disagree on purpose the script says
//! why and counts it apart (its docstring lists each case).
//!
//! Needs python3 with cantools (`pip install cantools`; `.ci/run` installs it and sets
//! RINSW_CANTOOLS_REQUIRED=1, under which a missing cantools fails instead of skipping). The
//! opendbc part skips with a reason when `../shared` is absent.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn cantools_available() -> Result<(), String> {
    match Command::new("python3")
        .args(["-c", "import cantools"])
        .output()
    {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "python3 has no cantools ({})",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("no python3: {e}")),
    }
}

/// Run the cross-check on `paths`; its summary line, or `None` when it cannot run here.
fn crosscheck(name: &str, paths: &[PathBuf]) -> Option<String> {
    if let Err(why) = cantools_available() {
        if std::env::var("RINSW_CANTOOLS_REQUIRED").is_ok_and(|v| v == "1") {
            panic!("cantools required (RINSW_CANTOOLS_REQUIRED=1): {why}");
        }
        eprintln!("skip {name}: {why}; pip install cantools");
        return None;
    }
    let out = std::env::temp_dir().join(format!("rinsw-cantools-{name}-{}", std::process::id()));
    let run = Command::new("python3")
        .arg(root().join("tests/cantools/crosscheck.py"))
        .arg("--rinsw")
        .arg(env!("CARGO_BIN_EXE_rinsw"))
        .arg("--out")
        .arg(&out)
        .args(paths)
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&run.stderr);
    print!("{stdout}");
    let summary = stdout
        .lines()
        .find(|l| l.starts_with("cantools cross-check:"))
        .unwrap_or_default()
        .to_string();
    assert!(
        run.status.success(),
        "{name}: rinsw and cantools disagree (exit {}):\n{stdout}\n{stderr}",
        run.status
    );
    let _ = std::fs::remove_dir_all(&out);
    Some(summary)
}

/// A count of the summary line, e.g. `values 3022`.
fn count(summary: &str, what: &str) -> u64 {
    summary
        .split(", ")
        .flat_map(|part| part.split(": "))
        .find_map(|p| p.strip_prefix(what)?.trim().split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no '{what}' in: {summary}"))
}

#[test]
fn our_feature_dbcs_decode_as_cantools_decodes_them() {
    let Some(s) = crosscheck("features", &[root().join("tests/dbc")]) else {
        return;
    };
    assert_eq!(count(&s, "DBCs"), 7, "{s}");
    assert!(count(&s, "values") > 1000, "{s}");
    for what in ["mismatches", "missing", "extra", "name mismatches"] {
        assert_eq!(count(&s, what), 0, "{what}: {s}");
    }
}

#[test]
fn every_opendbc_file_decodes_as_cantools_decodes_it() {
    let corpus = root().join("../shared/dbc-corpus/opendbc");
    if !corpus.is_dir() {
        eprintln!("skip: {} is absent", corpus.display());
        return;
    }
    let Some(s) = crosscheck("opendbc", &[corpus]) else {
        return;
    };
    assert!(count(&s, "DBCs") >= 100, "{s}");
    assert!(count(&s, "values") > 100_000, "{s}");
    for what in ["mismatches", "missing", "extra", "name mismatches"] {
        assert_eq!(count(&s, what), 0, "{what}: {s}");
    }
}
