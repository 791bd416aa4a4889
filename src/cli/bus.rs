//! What the CAN subcommands share: the DBC with its loading warnings, the socket with the reason it
//! would not open, the stop on SIGINT / SIGTERM.

use anyhow::{bail, Context, Result};
use rinsw::can::dbc::Database;
use rinsw::can::socket;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

const MAX_WARNINGS_SHOWN: usize = 20;

/// The DBC at `path` or the built-in one, with what loading it left out on stderr.
pub fn load_dbc(path: Option<&Path>) -> Result<Database> {
    let db = Database::load_or_builtin(path)?;
    if !db.warnings.is_empty() {
        eprintln!(
            "{}: {} warning(s) while loading:",
            db.source,
            db.warnings.len()
        );
        for w in db.warnings.iter().take(MAX_WARNINGS_SHOWN) {
            eprintln!("  warning: {w}");
        }
        if db.warnings.len() > MAX_WARNINGS_SHOWN {
            eprintln!("  ... and {} more", db.warnings.len() - MAX_WARNINGS_SHOWN);
        }
    }
    Ok(db)
}

/// The interface opened for CAN FD, or why not: no such interface, and how to get one.
pub fn open_or_explain(ifname: &str) -> Result<socketcan::CanFdSocket> {
    use socketcan::Socket;
    if !socket::interface_present(ifname) {
        bail!(
            "no interface {ifname}: create it with `sudo vcan-scripts/setup-vcan.sh` (needs a kernel with vcan), \
             or run the vcan suite in a VM with `vcan-scripts/run-tests.sh`"
        );
    }
    socketcan::CanFdSocket::open(ifname).with_context(|| format!("opening {ifname}"))
}

/// A flag that SIGINT or SIGTERM sets.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    rinsw::daemon::run::install_signal_handlers(&stop)?;
    Ok(stop)
}
