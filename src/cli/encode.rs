//! `rinsw encode`: a recorded drive as IMU CAN frames, a candump log.

use super::bus::load_dbc;
use super::decode::report_skips;
use anyhow::{Context, Result};
use clap::Args;
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::log::{self, Iface, Policy};
use rinsw::dataset;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EncodeArgs {
    /// A sequence folder (imu.csv + gt.csv, or KAIST Complex Urban).
    pub sequence: PathBuf,
    /// Configuration file whose `[can]` mapping and `daemon.input_dbc` are used, so the log is
    /// what `rinsw run --config` with the same file reads (default: the built-in mapping).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// DBC with the IMU input messages (default: the config's `daemon.input_dbc`, else the
    /// built-in dbc/rinsw.dbc).
    #[arg(long)]
    pub dbc: Option<PathBuf>,
    /// Output candump -L log.
    #[arg(short = 'o', long)]
    pub out: PathBuf,
    /// Merge this candump -L log's traffic in time order (e.g. a real bus as background).
    #[arg(long)]
    pub merge: Option<PathBuf>,
    /// Interface name written for the IMU frames.
    #[arg(long, default_value = "can0")]
    pub iface: String,
}

pub fn encode_cmd(a: EncodeArgs) -> Result<()> {
    let cfg = match &a.config {
        Some(p) => Some(rinsw::config::Config::load(Some(p))?),
        None => None,
    };
    let dbc = a
        .dbc
        .clone()
        .or_else(|| cfg.as_ref().and_then(|c| c.daemon.input_dbc.clone()));
    let db = load_dbc(dbc.as_deref())?;
    let codec = cfg.map(|c| c.can).unwrap_or_default();
    let seq = dataset::load(&a.sequence)?;
    let iface = Iface::new(&a.iface)
        .with_context(|| format!("interface name '{}': 1-15 printable characters", a.iface))?;
    let mut enc = ImuEncoder::new(&db, &codec)?;
    let imu = enc
        .log_records(&seq.imu, iface)
        .with_context(|| format!("{}: encoding the IMU samples", seq.name))?;
    let n_imu = imu.len();
    let records = match &a.merge {
        Some(p) => {
            let (other, reader) = log::read_all(p, Policy::Skip)?;
            report_skips(&reader);
            eprintln!("merging {} frames from {}", other.len(), p.display());
            log::merge(&imu, &other)
        }
        None => imu,
    };
    log::write_all(&a.out, &records).with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{}: {} samples -> {} IMU frames ({}), {} frames in total, written to {}",
        seq.name,
        seq.imu.len(),
        n_imu,
        db.source,
        records.len(),
        a.out.display()
    );
    Ok(())
}
