//! `rinsw play`: a candump log played onto a CAN interface.

use super::bus::{open_or_explain, stop_on_signals};
use anyhow::{Context, Result};
use clap::Args;
use rinsw::can::log::{self, Pace, Policy};
use rinsw::can::socket;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct PlayArgs {
    /// A candump -L log.
    pub log: PathBuf,
    /// SocketCAN interface to send on (all frames, whatever interface the log names).
    #[arg(long, short = 'i', default_value = "vcan0")]
    pub interface: String,
    /// Only the frames the log records on this interface (e.g. can1).
    #[arg(long)]
    pub bus: Option<String>,
    /// The log's own timing, or back to back.
    #[arg(long, value_parser = crate::choice::<Pace>(), default_value_t = Pace::Original)]
    pub pace: Pace,
}

pub fn play_cmd(a: PlayArgs) -> Result<()> {
    let (mut records, reader) = log::read_all(&a.log, Policy::Skip)?;
    if reader.skipped.total() > 0 {
        eprintln!(
            "{}: {} lines skipped (malformed, remote or error frames)",
            a.log.display(),
            reader.skipped.total()
        );
    }
    if let Some(bus) = &a.bus {
        records.retain(|r| r.iface.as_str() == bus);
    }
    let sock = open_or_explain(&a.interface)?;
    let stop = stop_on_signals()?;
    let stats = socket::play(&sock, &records, a.pace, &stop)
        .with_context(|| format!("sending on {}", a.interface))?;
    println!(
        "{}: {} of {} frames sent on {} ({} ENOBUFS retries, {} unsendable, at most {:.1} ms late)",
        a.log.display(),
        stats.sent,
        records.len(),
        a.interface,
        stats.retries,
        stats.unsendable,
        stats.max_late_s * 1e3
    );
    if stats.fd_refused > 0 {
        eprintln!(
            "{}: {} CAN FD frames refused: the interface carries classical CAN only \
             (vcan: `ip link set {0} mtu 72`; a controller: `ip link set {0} type can ... fd on`)",
            a.interface, stats.fd_refused
        );
    }
    Ok(())
}
