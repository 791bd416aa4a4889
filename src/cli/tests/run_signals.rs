//! The daemon with a missing input interface keeps retrying (logged, not fatal) and shuts down
//! cleanly on SIGTERM, writing nothing it does not have. Runs the real binary, as systemd does.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn missing_interface_is_retried_and_sigterm_stops_cleanly() {
    let dir = std::env::temp_dir().join(format!("rinsw-signals-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let child = Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .args(["run"])
        .env("RINSW_DAEMON__INPUT_INTERFACE", "rinswnone0")
        .env("RINSW_DAEMON__OUTPUT_INTERFACE", "rinswnone1")
        .env("RINSW_DAEMON__STATE_FILE", dir.join("state.json"))
        .env("RINSW_DAEMON__RETRY_INITIAL_MS", "50")
        .env("RINSW_DAEMON__RETRY_MAX_MS", "200")
        .env("RINSW_DETECTOR__KIND", "none")
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start rinsw run");
    std::thread::sleep(Duration::from_millis(1500));
    let pid = child.id().to_string();
    let killed = Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .expect("kill");
    assert!(killed.success());
    let start = Instant::now();
    let out = child.wait_with_output().expect("wait");
    let log = String::from_utf8_lossy(&out.stderr);
    println!("{log}");
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "shutdown took {:?}",
        start.elapsed()
    );
    assert!(out.status.success(), "exit status {:?}", out.status);
    let retries = log.matches("cannot open the input interface").count();
    assert!(
        retries >= 3,
        "expected repeated, logged retries, saw {retries}"
    );
    assert!(log.contains("SIGTERM"), "the shutdown must be logged");
    // stderr is a pipe here, as under systemd (the journal): plain text, no colour codes.
    assert!(
        !log.contains('\u{1b}'),
        "escape codes in a log that is not a terminal"
    );
    assert!(
        !dir.join("state.json").exists(),
        "no state without a running filter"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
