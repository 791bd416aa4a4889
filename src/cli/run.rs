//! `rinsw run`: the gateway daemon.

use anyhow::Result;
use clap::Args;
use rinsw::config::Config;
use rinsw::daemon::run::{run, Endpoint, Pace};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Configuration file (TOML; every key documented in config/rinsw.toml). Default: built-in
    /// defaults, with RINSW_<SECTION>__<KEY> environment overrides.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Read input frames from this candump -L log instead of `daemon.input_interface`.
    #[arg(long)]
    pub input_log: Option<PathBuf>,
    /// Write output frames to this candump -L log instead of `daemon.output_interface`.
    #[arg(long)]
    pub output_log: Option<PathBuf>,
    /// Also write the final counters (the summary printed at exit) to this JSON file.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Input log timing.
    #[arg(long, value_parser = crate::choice::<Pace>(), default_value_t = Pace::Fast)]
    pub pace: Pace,
}

/// Exit status for a configuration error (EX_CONFIG): systemd's unit does not restart on it.
pub const EXIT_CONFIG: i32 = 78;

pub fn run_cmd(a: RunArgs) -> Result<()> {
    let cfg = match Config::load(a.config.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(EXIT_CONFIG);
        }
    };
    init_logging(&cfg.logging.filter);
    let input = match a.input_log {
        Some(p) => Endpoint::Log(p),
        None => Endpoint::Socket(cfg.daemon.input_interface.clone()),
    };
    let output = match a.output_log {
        Some(p) => Endpoint::Log(p),
        None => Endpoint::Socket(cfg.daemon.output_interface.clone()),
    };
    tracing::info!(?input, ?output, detector = ?cfg.detector.kind, "rinsw run starting");
    let summary = run(&cfg, input, output, a.pace)?;
    tracing::info!(summary = %serde_json::to_string(&summary).unwrap_or_default(), "rinsw run finished");
    let json = serde_json::to_string_pretty(&summary)?;
    eprintln!("{json}");
    if let Some(p) = &a.summary {
        std::fs::write(p, format!("{json}\n"))
            .map_err(|e| anyhow::anyhow!("writing the summary {}: {e}", p.display()))?;
    }
    Ok(())
}

/// Logs to stderr at `[logging] filter` (RUST_LOG wins), in colour only on a terminal: under
/// systemd stderr is the journal, where escape codes would land as text. The journal stamps
/// each line itself (systemd sets JOURNAL_STREAM for it), so the lines carry no time there.
fn init_logging(filter: &str) {
    use std::io::IsTerminal;
    // (`filter` was checked with the configuration: `[logging] filter`.)
    let env = tracing_subscriber::EnvFilter::try_from_default_env()
        .or_else(|_| tracing_subscriber::EnvFilter::try_new(filter))
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(env)
        .with_writer(std::io::stderr)
        .with_ansi(colour);
    let _ = if std::env::var_os("JOURNAL_STREAM").is_some() {
        fmt.without_time().try_init()
    } else {
        fmt.try_init()
    };
}
