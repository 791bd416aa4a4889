//! The daemon as a child process, started the way systemd starts it (`rinsw run`, configuration
//! from the environment, log on stderr), for `rinsw bench-latency` and the vcan tests.

use std::io;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A running `rinsw run` with its stderr going to a file.
pub struct DaemonChild {
    child: Child,
    log: PathBuf,
    summary: PathBuf,
}

/// How a [`DaemonChild`] ended.
#[derive(Debug)]
pub struct Ended {
    pub status: ExitStatus,
    /// Everything it logged.
    pub log: String,
    /// The `--summary` JSON, if it wrote one.
    pub summary: Option<serde_json::Value>,
}

impl DaemonChild {
    /// Start `exe run --summary <dir>/<name>.summary.json <args>` with these environment
    /// overrides (`RINSW_<SECTION>__<KEY>`); stderr goes to `<dir>/<name>.log`.
    pub fn spawn(
        exe: &Path,
        dir: &Path,
        name: &str,
        args: &[&str],
        env: &[(&str, String)],
    ) -> io::Result<Self> {
        let log = dir.join(format!("{name}.log"));
        let summary = dir.join(format!("{name}.summary.json"));
        let _ = std::fs::remove_file(&summary);
        let err = std::fs::File::create(&log)?;
        let mut cmd = Command::new(exe);
        cmd.arg("run")
            .arg("--summary")
            .arg(&summary)
            .args(args)
            .env("RUST_LOG", "info")
            .env("RAYON_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(err);
        for (k, v) in env {
            cmd.env(k, v);
        }
        Ok(Self {
            child: cmd.spawn()?,
            log,
            summary,
        })
    }

    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// What it has logged so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Wait until its log contains `needle` at least `count` times; `false` on timeout or exit.
    pub fn wait_for_log(&mut self, needle: &str, count: usize, timeout: Duration) -> bool {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if self.log_text().matches(needle).count() >= count {
                return true;
            }
            if let Ok(Some(_)) = self.child.try_wait() {
                return self.log_text().matches(needle).count() >= count;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    /// SIGKILL (`kill -9`: no shutdown, no last state file, no summary) and wait for the end.
    pub fn kill(mut self) -> io::Result<Ended> {
        self.child.kill()?;
        let status = self.child.wait()?;
        Ok(Ended {
            status,
            log: self.log_text(),
            summary: None,
        })
    }

    /// SIGTERM, then wait for the exit (SIGKILL after `grace`).
    pub fn terminate(mut self, grace: Duration) -> io::Result<Ended> {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait()? {
                break s;
            }
            if start.elapsed() > grace {
                let _ = self.child.kill();
                break self.child.wait()?;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let summary = std::fs::read_to_string(&self.summary)
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok());
        Ok(Ended {
            status,
            log: self.log_text(),
            summary,
        })
    }
}

impl Drop for DaemonChild {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
