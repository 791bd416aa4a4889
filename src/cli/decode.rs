//! `rinsw decode`: a candump log decoded with a DBC, as text or CSV.

use super::bus::load_dbc;
use anyhow::{bail, Context, Result};
use clap::Args;
use rinsw::can::dbc::{Decoded, FrameError, MessageDef};
use rinsw::can::log::{LogReader, LogRecord, Policy};
use rinsw::can::{id_hex, CanFrame};
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DecodeArgs {
    /// A candump -L log.
    pub log: PathBuf,
    /// DBC to decode with (default: the built-in dbc/rinsw.dbc).
    #[arg(long)]
    pub dbc: Option<PathBuf>,
    /// CSV rows `t,bus,id,message,signal,value` instead of text.
    #[arg(long)]
    pub csv: bool,
    /// Stop at the first malformed log line instead of counting and skipping it.
    #[arg(long)]
    pub strict: bool,
    /// Only these messages (name or ID such as 0x0AA); repeatable.
    #[arg(long = "message", short = 'm')]
    pub messages: Vec<String>,
    /// Only frames of this interface (e.g. can0).
    #[arg(long)]
    pub bus: Option<String>,
    /// Write to this file instead of stdout.
    #[arg(short = 'o', long)]
    pub out: Option<PathBuf>,
}

pub fn report_skips<R>(r: &LogReader<R>) {
    let s = r.skipped;
    if s.total() > 0 {
        eprintln!(
            "skipped lines: {} malformed, {} remote, {} error frames",
            s.malformed, s.remote, s.error_frames
        );
    }
    if let Some(e) = &r.first_error {
        eprintln!("first malformed line: {e}");
    }
}

/// `value` of the CSV: the physical value; exact integers where no scaling applies.
pub fn format_value(m: &MessageDef, d: &Decoded) -> String {
    let s = &m.signals[d.signal];
    if s.factor == 1.0 && s.offset == 0.0 {
        if let Some(v) = d.raw.as_i128() {
            return v.to_string();
        }
    }
    let v = d.value;
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        // Rust's f64 Display is plain decimal (never an exponent), shortest round trip.
        format!("{v}")
    }
}

fn wanted(filter: &[String], m: &MessageDef) -> bool {
    filter.is_empty()
        || filter.iter().any(|f| {
            m.is_named(f) || {
                let h = f.trim_start_matches("0x").trim_start_matches("0X");
                u32::from_str_radix(h, 16).is_ok_and(|id| id == m.id && f.starts_with("0x"))
            }
        })
}

pub fn decode_cmd(a: DecodeArgs) -> Result<()> {
    let db = load_dbc(a.dbc.as_deref())?;
    let policy = if a.strict {
        Policy::Strict
    } else {
        Policy::Skip
    };
    let mut reader = LogReader::open(&a.log, policy)?;
    let sink: Box<dyn Write> = match &a.out {
        Some(p) => {
            Box::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)
        }
        None => Box::new(std::io::stdout().lock()),
    };
    let mut w = BufWriter::new(sink);
    let mut out = Vec::new();
    let mut unknown: BTreeMap<(bool, u32), u64> = BTreeMap::new();
    let mut bad_dlc: BTreeMap<String, (u64, String)> = BTreeMap::new();
    let mut longer: BTreeMap<String, u64> = BTreeMap::new();
    let (mut frames, mut decoded) = (0u64, 0u64);
    let result = (|| -> Result<()> {
        if a.csv {
            writeln!(w, "t,bus,id,message,signal,value")?;
        }
        while let Some(r) = reader.next_record()? {
            if a.bus.as_deref().is_some_and(|b| b != r.iface.as_str()) {
                continue;
            }
            frames += 1;
            match db.decode(&r.frame, &mut out) {
                Ok(m) => {
                    if !wanted(&a.messages, m) {
                        continue;
                    }
                    if r.frame.len as usize > m.frame_len() {
                        *longer.entry(m.name.to_string()).or_default() += 1;
                    }
                    decoded += 1;
                    write_frame(&mut w, &r, m, &out, a.csv)?;
                }
                Err(FrameError::UnknownId { id, extended, .. }) => {
                    *unknown.entry((extended, id)).or_default() += 1;
                }
                Err(e @ FrameError::Dlc { .. }) => {
                    let m = db
                        .message(r.frame.id, r.frame.extended)
                        .map(|m| m.name.to_string())
                        .unwrap_or_default();
                    let entry = bad_dlc.entry(m).or_insert((0, e.to_string()));
                    entry.0 += 1;
                }
            }
        }
        w.flush()?;
        Ok(())
    })();
    if let Err(e) = result {
        // `rinsw decode ... | head` closes the pipe: not an error.
        let broken = e
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe);
        if !broken {
            return Err(e);
        }
    }
    report_skips(&reader);
    eprintln!(
        "{}: {frames} frames, {decoded} decoded with {}",
        a.log.display(),
        db.source
    );
    if !unknown.is_empty() {
        let n: u64 = unknown.values().sum();
        let list: Vec<String> = unknown
            .iter()
            .take(12)
            .map(|((ext, id), c)| format!("{} ({c})", id_hex(*id, *ext)))
            .collect();
        eprintln!(
            "not in the DBC: {n} frames of {} IDs: {}{}",
            unknown.len(),
            list.join(", "),
            if unknown.len() > 12 { ", ..." } else { "" }
        );
    }
    for (m, (n, first)) in &bad_dlc {
        eprintln!("{m}: {n} frames shorter than the DBC says, not decoded; first: {first}");
    }
    for (m, n) in &longer {
        eprintln!("{m}: {n} frames longer than the DBC says, decoded from their first bytes");
    }
    if frames > 0 && decoded == 0 && a.messages.is_empty() {
        bail!("no frame of {} matched {}", a.log.display(), db.source);
    }
    Ok(())
}

fn write_frame<W: Write>(
    w: &mut W,
    r: &LogRecord,
    m: &MessageDef,
    out: &[Decoded],
    csv: bool,
) -> std::io::Result<()> {
    let t = format!("{}.{:06}", r.t_us / 1_000_000, r.t_us % 1_000_000);
    let id = frame_id(&r.frame);
    if csv {
        for d in out {
            writeln!(
                w,
                "{t},{},{id},{},{},{}",
                r.iface,
                m.name,
                m.signals[d.signal].name,
                format_value(m, d)
            )?;
        }
        return Ok(());
    }
    write!(w, "({t}) {} {id} {}", r.iface, m.name)?;
    for d in out {
        let s = &m.signals[d.signal];
        write!(w, "  {}={}", s.name, format_value(m, d))?;
        if let Some(name) = d.raw.as_i128().and_then(|v| s.choice(v as i64)) {
            write!(w, " ({name})")?;
        } else if !s.unit.is_empty() {
            write!(w, " {}", s.unit)?;
        }
    }
    writeln!(w)
}

fn frame_id(f: &CanFrame) -> String {
    id_hex(f.id, f.extended)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rinsw::can::codec::config::NavEncoderConfig;
    use rinsw::can::codec::nav::NavEncoder;
    use rinsw::can::dbc::Database;

    /// CSV values: exact integers where nothing is scaled (enumerations too), plain decimals otherwise.
    #[test]
    fn csv_values_follow_the_convention() {
        let db = Database::builtin().expect("built-in DBC");
        let m = db.message_by_name("NavStatus").expect("NavStatus");
        let mut data = vec![0u8; 8];
        let sig = |n: &str| m.signal(n).expect("signal");
        sig("Detector")
            .encode(&mut data, 2.0, rinsw::can::dbc::Saturation::Raw)
            .expect("fits");
        sig("NavTime")
            .encode(&mut data, 1234.5678, rinsw::can::dbc::Saturation::Raw)
            .expect("fits");
        let mut out = Vec::new();
        m.decode_into(&data, &mut out);
        let value = |n: &str| {
            let i = m.signal_index(n).expect("signal");
            let d = out.iter().find(|d| d.signal == i).expect("decoded");
            format_value(m, d)
        };
        assert_eq!(value("Detector"), "2", "enumerated: the number, not 'Lstm'");
        assert_eq!(value("NavTime"), "1234.5678");
        assert_eq!(value("Crc"), "0");
        let _ = NavEncoder::new(&db, NavEncoderConfig::default()).expect("encoder");
        let tiny = Decoded {
            signal: m.signal_index("NavTime").expect("signal"),
            raw: rinsw::can::dbc::Raw::Unsigned(1),
            value: 1e-7,
        };
        assert_eq!(format_value(m, &tiny), "0.0000001", "never an exponent");
    }
}
