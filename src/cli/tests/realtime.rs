//! `[daemon.realtime]` end to end: `rinsw run` with SCHED_FIFO, mlockall and a CPU affinity asked
//! for sends the very same frames as without, and says for each setting and each hot-path
//! thread whether it was applied or why not. Runs the real binary on a real KITTI drive (skips
//! with the reason when `../shared/data` is absent).

#[path = "../../../tests/shared_data/mod.rs"]
mod shared_data;

use std::path::Path;
use std::process::Command;

fn rinsw(args: &[&std::ffi::OsStr]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_rinsw"))
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .expect("start rinsw");
    assert!(
        out.status.success(),
        "rinsw {args:?}: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `rinsw run` from `input` with `config`: the output log's text, the daemon's log, and the
/// filter's update count from its exit summary.
fn run(input: &Path, config: &Path, output: &Path) -> (String, String, u64) {
    let summary = output.with_extension("summary.json");
    let out = rinsw(&[
        "run".as_ref(),
        "--summary".as_ref(),
        summary.as_os_str(),
        "--config".as_ref(),
        config.as_os_str(),
        "--input-log".as_ref(),
        input.as_os_str(),
        "--output-log".as_ref(),
        output.as_os_str(),
    ]);
    let frames = std::fs::read_to_string(output).expect("output log");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("JSON");
    let updates = summary["pipeline"]["updates"]
        .as_u64()
        .expect("pipeline.updates");
    (
        frames,
        String::from_utf8_lossy(&out.stderr).into_owned(),
        updates,
    )
}

#[test]
fn real_time_settings_change_no_output_and_each_is_reported() {
    let Some(data) = shared_data::dir("", "kitti/2011_09_26_drive_0084/imu.csv") else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("rinsw-realtime-{}", std::process::id()));
    // Fresh: a state file left by an earlier run would warm-start and change the frames.
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let input = dir.join("in.log");
    rinsw(&[
        "encode".as_ref(),
        data.join("kitti/2011_09_26_drive_0084").as_os_str(),
        "-o".as_ref(),
        input.as_os_str(),
    ]);
    let config = |name: &str, realtime: &str| {
        let path = dir.join(format!("{name}.toml"));
        let state = dir.join(format!("{name}-state.json"));
        let text = format!(
            "[daemon]\nstate_file = {state:?}\n\n[daemon.realtime]\n{realtime}\n[detector]\nkind = \"lstm\"\n"
        );
        std::fs::write(&path, text).expect("config");
        path
    };
    let plain = config("plain", "");
    // The lowest real-time priority, on the last CPU this test may use: as root (CI) it is
    // really applied, and a drive replayed as fast as it goes keeps that CPU busy.
    let last_cpu = rinsw::daemon::realtime::this_thread()
        .cpus
        .last()
        .copied()
        .expect("a CPU");
    let rt = config(
        "rt",
        &format!("priority = 1\nlock_memory = true\ncpus = [{last_cpu}]\n"),
    );

    let (want, plain_log, updates) = run(&input, &plain, &dir.join("plain.log"));
    let (got, rt_log, _) = run(&input, &rt, &dir.join("rt.log"));
    assert!(want.lines().count() > 10_000, "a drive's worth of output");
    assert!(
        updates > 1000,
        "the filter ran, so the frames carry a navigation solution:\n{plain_log}"
    );
    assert!(got == want, "the real-time run sent other frames");
    assert!(
        !plain_log.contains("real-time"),
        "nothing to say when nothing is asked:\n{plain_log}"
    );
    // Each of the three hot-path threads applied the settings or said why not; the memory lock
    // likewise, once.
    for thread in ["rinsw-reader", "rinsw-writer", "rinsw-pipeline"] {
        let said = rt_log
            .lines()
            .filter(|l| l.contains(thread) && l.contains("real-time"))
            .count();
        assert!(
            said >= 1,
            "{thread} said nothing about its settings:\n{rt_log}"
        );
    }
    let locked = rt_log.contains("memory locked (mlockall)");
    let refused = rt_log.contains("mlockall refused");
    assert!(
        locked ^ refused,
        "mlockall: applied or refused, once:\n{rt_log}"
    );
    for refusal in rt_log
        .lines()
        .filter(|l| l.contains("real-time") && l.contains("refused"))
    {
        assert!(
            refusal.contains("grant") || refusal.contains("online"),
            "a refusal says what grants it: {refusal}"
        );
    }
    println!(
        "realtime: {} output lines identical; {}",
        got.lines().count(),
        if locked {
            "memory locked"
        } else {
            "mlockall refused"
        }
    );
    let _ = std::fs::remove_dir_all(&dir);
}
