//! DBC databases: loading with the `can-dbc` parser, and our own signal packing.
//!
//! `can-dbc` only parses; no crate packs every signal kind correctly, so the bit work is here:
//! Intel and Motorola byte order (Motorola with the DBC start-bit convention: the start bit
//! is the signal's most significant bit, numbered `byte * 8 + bit` with bit 7 the MSB of a byte),
//! signed and unsigned integers of 1–64 bits, factor/offset, IEEE f32/f64 (`SIG_VALTYPE_`),
//! multiplexed signals (simple `M`/`mN` and extended `SG_MUL_VAL_`), and enumerated signals
//! (`VAL_`), whose raw number is what a decoder reports.
//!
//! Identifiers are taken from the DBC text itself, because `can-dbc` 10 truncates IDs above
//! 16 bits that lack the extended flag. Bit 31 marks an extended ID; an ID above 0x7FF without
//! it is read as a 29-bit ID written without the flag (a warning); an ID with bit 29 or 30 set
//! (Toyota's `0x40000682`, `VECTOR__INDEPENDENT_SIG_MSG`) is no CAN identifier: the message is
//! skipped with a warning, never truncated onto another message's ID. Signals that cannot be
//! decoded (size 0 or above 64, a float whose size is not 32/64, bits beyond the message) are
//! dropped with a warning naming `file:line` and the signal. So any DBC that parses loads;
//! `warnings` says what was left out.
//!
//! CAN FD: a message is FD when its `VFrameFormat` attribute says `StandardCAN_FD` or
//! `ExtendedCAN_FD`, or when it is longer than 8 bytes (up to 64). Long names: Vector tools cut
//! names at 32 characters and keep the full one in `SystemMessageLongSymbol`,
//! `SystemSignalLongSymbol` and `SystemNodeLongSymbol`; the full name is the name here (as in
//! cantools), and lookups accept either.
//!
//! The parts: [`layout`] (bit positions), [`signal`] (signals, messages, packing); this file
//! loads a database from DBC text.

mod layout;
mod signal;

pub use layout::{BitLayout, ByteOrder, ValueKind};
pub use signal::{
    Decoded, EncodeError, FrameError, MessageDef, MuxRule, Raw, Saturation, SignalDef,
};

use super::{id_hex, CanFrame, EXTENDED_ID_MASK, STANDARD_ID_MAX};
use can_dbc::{MessageId, MultiplexIndicator, SignalExtendedValueType};
use std::collections::{HashMap, HashSet};
use std::fmt;
use std::path::Path;
use std::sync::Arc;

/// The text of `dbc/rinsw.dbc`, compiled in.
const RINSW_DBC: &str = include_str!("../../dbc/rinsw.dbc");

/// Loading failures: what, where.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: neither UTF-8 nor Windows-1252 text")]
    Encoding { path: String },
    #[error("{path}:{line}:{col}: {msg}: `{text}`")]
    Syntax {
        path: String,
        line: usize,
        col: usize,
        msg: String,
        text: String,
    },
    #[error("{path}: {msg}")]
    Invalid { path: String, msg: String },
}

/// A loaded DBC.
#[derive(Debug, Clone)]
pub struct Database {
    /// Where it came from (the path, or a name), for messages.
    pub source: Arc<str>,
    pub messages: Vec<MessageDef>,
    /// What was left out or reinterpreted while loading.
    pub warnings: Vec<String>,
    index: HashMap<(u32, bool), usize>,
}

impl Database {
    /// Load a DBC file (UTF-8, else Windows-1252).
    pub fn load(path: &Path) -> Result<Self, DbcError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| DbcError::Io {
            path: p.clone(),
            source,
        })?;
        Self::from_bytes(&bytes, &p)
    }

    /// Parse DBC bytes (UTF-8, else Windows-1252); `source` names it in messages.
    pub fn from_bytes(bytes: &[u8], source: &str) -> Result<Self, DbcError> {
        match std::str::from_utf8(bytes) {
            Ok(s) => Self::parse(s, source),
            Err(_) => match can_dbc::decode_cp1252(bytes) {
                Some(s) => Self::parse(&s, source),
                None => Err(DbcError::Encoding {
                    path: source.to_string(),
                }),
            },
        }
    }

    /// The project's database `dbc/rinsw.dbc`, built in so a binary works without the file.
    pub fn builtin() -> Result<Self, DbcError> {
        Self::parse(RINSW_DBC, "dbc/rinsw.dbc")
    }

    /// The DBC file at `path`, or the built-in one when there is none.
    pub fn load_or_builtin(path: Option<&Path>) -> Result<Self, DbcError> {
        match path {
            Some(p) => Self::load(p),
            None => Self::builtin(),
        }
    }

    /// Parse DBC text; `source` names it in messages.
    pub fn parse(text: &str, source: &str) -> Result<Self, DbcError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| parse_error(e, source, text))?;
        Ok(Self::build(&dbc, text, source))
    }

    fn build(dbc: &can_dbc::Dbc, text: &str, source: &str) -> Self {
        let mut warnings = Vec::new();
        let raw_ids = scan_text(text);
        let names_match = raw_ids.len() == dbc.messages.len()
            && raw_ids
                .iter()
                .zip(&dbc.messages)
                .all(|(r, m)| r.name == m.name);
        let formats = FrameFormats::new(dbc);
        let node_long: HashMap<&str, &str> = dbc
            .attribute_values_node
            .iter()
            .filter(|a| a.name == "SystemNodeLongSymbol")
            .filter_map(|a| Some((a.node_name.as_str(), attr_str(&a.value)?)))
            .collect();
        let message_long: HashMap<MessageId, &str> = dbc
            .attribute_values_message
            .iter()
            .filter(|a| a.name == "SystemMessageLongSymbol")
            .filter_map(|a| Some((a.message_id, attr_str(&a.value)?)))
            .collect();
        let signal_long: HashMap<(MessageId, &str), &str> = dbc
            .attribute_values_signal
            .iter()
            .filter(|a| a.name == "SystemSignalLongSymbol")
            .filter_map(|a| Some(((a.message_id, a.signal_name.as_str()), attr_str(&a.value)?)))
            .collect();

        let mut choices: HashMap<(MessageId, &str), Vec<(i64, String)>> = HashMap::new();
        for vd in &dbc.value_descriptions {
            if let can_dbc::ValueDescription::Signal {
                message_id,
                name,
                value_descriptions,
            } = vd
            {
                choices.insert(
                    (*message_id, name.as_str()),
                    value_descriptions
                        .iter()
                        .map(|d| (d.id, d.description.clone()))
                        .collect(),
                );
            }
        }
        let mut kinds: HashMap<(MessageId, &str), ValueKind> = HashMap::new();
        for e in &dbc.signal_extended_value_type_list {
            let kind = match e.signal_extended_value_type {
                SignalExtendedValueType::SignedOrUnsignedInteger => ValueKind::Integer,
                SignalExtendedValueType::IEEEfloat32Bit => ValueKind::F32,
                SignalExtendedValueType::IEEEdouble64bit => ValueKind::F64,
            };
            kinds.insert((e.message_id, e.signal_name.as_str()), kind);
        }
        let mut sig_comments: HashMap<(MessageId, &str), &str> = HashMap::new();
        let mut msg_comments: HashMap<MessageId, &str> = HashMap::new();
        for c in &dbc.comments {
            match c {
                can_dbc::Comment::Signal {
                    message_id,
                    name,
                    comment,
                } => {
                    sig_comments.insert((*message_id, name.as_str()), comment.as_str());
                }
                can_dbc::Comment::Message { id, comment } => {
                    msg_comments.insert(*id, comment.as_str());
                }
                _ => {}
            }
        }

        let mut messages = Vec::new();
        let mut index = HashMap::new();
        for (k, m) in dbc.messages.iter().enumerate() {
            let scanned = if names_match {
                raw_ids.get(k)
            } else {
                // The scan and the parser disagree (unusual layout): find the message by name.
                raw_ids.iter().find(|r| r.name == m.name)
            };
            let raw = scanned.map_or(m.id.raw() as u64, |r| r.id);
            let Some((id, extended)) = classify_id(raw, &m.name, &mut warnings) else {
                continue;
            };
            if m.size > 64 {
                warnings.push(format!(
                    "message {} ({}): size {} bytes is more than CAN FD's 64, skipped",
                    m.name,
                    id_hex(id, extended),
                    m.size
                ));
                continue;
            }
            let size = m.size as usize;
            let mut signals = Vec::new();
            let mut indicators = Vec::new();
            for s in &m.signals {
                let kind = kinds
                    .get(&(m.id, s.name.as_str()))
                    .copied()
                    .unwrap_or(ValueKind::Integer);
                let at = Where {
                    source,
                    line: scanned.and_then(|r| r.signal_line(&s.name)),
                };
                let Some(def) = signal_def(m, s, kind, size, at, &mut warnings) else {
                    continue;
                };
                let mut def = def;
                def.choices = choices
                    .get(&(m.id, s.name.as_str()))
                    .cloned()
                    .unwrap_or_default();
                def.comment = sig_comments
                    .get(&(m.id, s.name.as_str()))
                    .map(|c| c.to_string());
                indicators.push(s.multiplexer_indicator);
                signals.push(def);
            }
            resolve_multiplexing(dbc, m, &mut signals, &indicators, &mut warnings);
            // Long names last: multiplexing and the lookups above go by the `SG_` names.
            for sig in &mut signals {
                let long = signal_long.get(&(m.id, &*sig.name)).copied();
                if let Some(long) = long.filter(|l| **l != *sig.name) {
                    sig.short_name = Some(std::mem::replace(&mut sig.name, long.into()));
                }
            }
            let long = message_long.get(&m.id).copied().filter(|l| *l != m.name);
            let transmitter = m.transmitter.as_ref().map(|t| {
                node_long
                    .get(t.as_str())
                    .map_or_else(|| t.clone(), |l| l.to_string())
            });
            let def = MessageDef {
                id,
                extended,
                name: long.unwrap_or(&m.name).into(),
                short_name: long.map(|_| m.name.as_str().into()),
                size,
                fd: size > 8 || formats.is_fd(m.id),
                transmitter,
                signals,
                comment: msg_comments.get(&m.id).map(|c| c.to_string()),
            };
            if index.contains_key(&(id, extended)) {
                warnings.push(format!(
                    "message {}: ID {} already defined, the first definition is used",
                    m.name,
                    id_hex(id, extended)
                ));
                continue;
            }
            index.insert((id, extended), messages.len());
            messages.push(def);
        }
        Self {
            source: source.into(),
            messages,
            warnings,
            index,
        }
    }

    /// Index of the message with this identifier.
    pub fn message_index(&self, id: u32, extended: bool) -> Option<usize> {
        self.index.get(&(id, extended)).copied()
    }

    pub fn message(&self, id: u32, extended: bool) -> Option<&MessageDef> {
        self.message_index(id, extended)
            .and_then(|i| self.messages.get(i))
    }

    /// The message with this name: a full name first, else a short (`BO_`) one.
    pub fn message_by_name(&self, name: &str) -> Option<&MessageDef> {
        self.message_index_by_name(name).map(|i| &self.messages[i])
    }

    /// Index of the message with this name: a full name first, else a short (`BO_`) one.
    pub fn message_index_by_name(&self, name: &str) -> Option<usize> {
        self.messages
            .iter()
            .position(|m| *m.name == *name)
            .or_else(|| self.messages.iter().position(|m| m.is_named(name)))
    }

    /// The DLC check every decoder applies: a frame must carry exactly the message's frame
    /// length ([`MessageDef::frame_len`]).
    pub fn check_dlc(&self, m: &MessageDef, frame: &CanFrame) -> Result<(), FrameError> {
        if frame.len as usize == m.frame_len() {
            Ok(())
        } else {
            Err(FrameError::Dlc {
                id: frame.id,
                extended: frame.extended,
                dlc: frame.len,
                expected: m.frame_len(),
                db: self.source.clone(),
                message: m.name.clone(),
            })
        }
    }

    /// Decode a frame's active signals into `out` (cleared; reuse it to avoid allocating).
    /// A frame shorter than the message is an error; a longer one is decoded from its first
    /// `size` bytes, as cantools does (logs without stored DLC, ECUs that pad). Use
    /// [`Database::check_dlc`] for the exact check.
    pub fn decode<'a>(
        &'a self,
        frame: &CanFrame,
        out: &mut Vec<Decoded>,
    ) -> Result<&'a MessageDef, FrameError> {
        let m = self
            .message(frame.id, frame.extended)
            .ok_or_else(|| FrameError::UnknownId {
                id: frame.id,
                extended: frame.extended,
                db: self.source.clone(),
            })?;
        if (frame.len as usize) < m.size {
            self.check_dlc(m, frame)?;
        }
        m.decode_into(frame.payload(), out);
        Ok(m)
    }
}

/// A `BO_` line of the text: the untruncated ID, and the `SG_` lines under it.
struct ScannedMessage<'a> {
    id: u64,
    name: &'a str,
    /// (signal name, 1-based line number).
    signals: Vec<(&'a str, usize)>,
}

impl ScannedMessage<'_> {
    fn signal_line(&self, name: &str) -> Option<usize> {
        self.signals
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, l)| *l)
    }
}

fn keyword<'a>(line: &'a str, kw: &str) -> Option<&'a str> {
    let rest = line.trim_start().strip_prefix(kw)?;
    rest.starts_with([' ', '\t']).then_some(rest)
}

/// What the text says beyond the parser's view: the `BO_` lines in order and their `SG_` lines.
fn scan_text(text: &str) -> Vec<ScannedMessage<'_>> {
    let mut messages: Vec<ScannedMessage> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = keyword(line, "BO_") {
            let mut it = rest.split_whitespace();
            let (Some(id), Some(name)) = (it.next(), it.next()) else {
                continue;
            };
            let Ok(id) = id.parse::<u64>() else {
                continue;
            };
            let name = name.split(':').next().unwrap_or(name);
            messages.push(ScannedMessage {
                id,
                name,
                signals: Vec::new(),
            });
        } else if let Some(rest) = keyword(line, "SG_") {
            let name = rest.split_whitespace().next().unwrap_or("");
            let name = name.split(':').next().unwrap_or(name);
            if let Some(m) = messages.last_mut() {
                m.signals.push((name, i + 1));
            }
        }
    }
    messages
}

/// A string attribute value.
fn attr_str(v: &can_dbc::AttributeValue) -> Option<&str> {
    match v {
        can_dbc::AttributeValue::String(s) if !s.is_empty() => Some(s),
        _ => None,
    }
}

/// Whether a message is CAN FD by its `VFrameFormat` attribute (an enumeration: a value is
/// an index into the `BA_DEF_` list, the `BA_DEF_DEF_` default a name). Built once per file.
struct FrameFormats {
    fd: HashSet<MessageId>,
    set: HashSet<MessageId>,
    default_fd: bool,
}

impl FrameFormats {
    fn new(dbc: &can_dbc::Dbc) -> Self {
        let names: &[String] =
            dbc.attribute_definitions
                .iter()
                .find_map(|d| match d {
                    can_dbc::AttributeDefinition::Message(
                        n,
                        can_dbc::AttributeValueType::Enum(v),
                    ) if n == "VFrameFormat" => Some(v.as_slice()),
                    _ => None,
                })
                .unwrap_or(&[]);
        let is_fd = |v: &can_dbc::AttributeValue| {
            let name = match v {
                can_dbc::AttributeValue::String(s) => Some(s.as_str()),
                can_dbc::AttributeValue::Uint(i) => names.get(*i as usize).map(String::as_str),
                can_dbc::AttributeValue::Int(i) => usize::try_from(*i)
                    .ok()
                    .and_then(|i| names.get(i))
                    .map(String::as_str),
                can_dbc::AttributeValue::Double(d) => names.get(*d as usize).map(String::as_str),
            };
            name.is_some_and(|n| n.ends_with("CAN_FD"))
        };
        let values = dbc
            .attribute_values_message
            .iter()
            .filter(|a| a.name == "VFrameFormat");
        Self {
            fd: values
                .clone()
                .filter(|a| is_fd(&a.value))
                .map(|a| a.message_id)
                .collect(),
            set: values.map(|a| a.message_id).collect(),
            default_fd: dbc.attribute_default("VFrameFormat").is_some_and(is_fd),
        }
    }

    fn is_fd(&self, id: MessageId) -> bool {
        if self.set.contains(&id) {
            self.fd.contains(&id)
        } else {
            self.default_fd
        }
    }
}

/// (id, extended) of a DBC message ID, or `None` (with a warning) when it is no CAN ID.
fn classify_id(raw: u64, name: &str, warnings: &mut Vec<String>) -> Option<(u32, bool)> {
    const EXT_FLAG: u64 = 1 << 31;
    if name == "VECTOR__INDEPENDENT_SIG_MSG" {
        return None;
    }
    if raw & EXT_FLAG != 0 {
        let id = raw & !EXT_FLAG;
        if id <= EXTENDED_ID_MASK as u64 {
            return Some((id as u32, true));
        }
    } else if raw <= STANDARD_ID_MAX as u64 {
        return Some((raw as u32, false));
    } else if raw <= EXTENDED_ID_MASK as u64 {
        warnings.push(format!(
            "message {name}: ID {raw} (0x{raw:X}) is above 0x7FF without the extended flag: read as a 29-bit ID"
        ));
        return Some((raw as u32, true));
    }
    warnings.push(format!(
        "message {name}: ID {raw} (0x{raw:X}) has bits above the 29-bit range set: no CAN identifier, skipped"
    ));
    None
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match v {
        can_dbc::NumericValue::Uint(u) => *u as f64,
        can_dbc::NumericValue::Int(i) => *i as f64,
        can_dbc::NumericValue::Double(d) => *d,
    }
}

/// Where a definition is, for warnings: `file:line`.
#[derive(Clone, Copy)]
struct Where<'a> {
    source: &'a str,
    line: Option<usize>,
}

impl fmt::Display for Where<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}", self.source),
            None => f.write_str(self.source),
        }
    }
}

fn signal_def(
    m: &can_dbc::Message,
    s: &can_dbc::Signal,
    kind: ValueKind,
    size: usize,
    at: Where,
    warnings: &mut Vec<String>,
) -> Option<SignalDef> {
    let mut drop = |why: String| {
        warnings.push(format!(
            "{at}: signal {}.{}: {why}, not decoded",
            m.name, s.name
        ));
        None
    };
    if s.size == 0 || s.size > 64 || s.start_bit > 64 * 8 {
        return drop(format!(
            "bits {}|{}: a signal has 1 to 64 bits and starts inside 64 bytes",
            s.start_bit, s.size
        ));
    }
    let need = match kind {
        ValueKind::F32 => Some(32),
        ValueKind::F64 => Some(64),
        ValueKind::Integer => None,
    };
    if let Some(n) = need {
        if s.size != n {
            return drop(format!("IEEE float of {} bits, expected {n}", s.size));
        }
    }
    let layout = BitLayout {
        start: s.start_bit as u16,
        size: s.size as u8,
        order: match s.byte_order {
            can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
            can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
        },
    };
    if !layout.fits(size) {
        return drop(format!(
            "bits {}|{} do not fit in the {size}-byte message",
            s.start_bit, s.size
        ));
    }
    Some(SignalDef {
        name: s.name.as_str().into(),
        short_name: None,
        layout,
        signed: s.value_type == can_dbc::ValueType::Signed,
        kind,
        factor: s.factor,
        offset: s.offset,
        min: numeric(&s.min),
        max: numeric(&s.max),
        unit: s.unit.clone(),
        choices: Vec::new(),
        comment: None,
        is_multiplexor: matches!(
            s.multiplexer_indicator,
            MultiplexIndicator::Multiplexor
                | MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
        ),
        mux: None,
    })
}

fn resolve_multiplexing(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    signals: &mut [SignalDef],
    indicators: &[MultiplexIndicator],
    warnings: &mut Vec<String>,
) {
    let main_switch = indicators
        .iter()
        .position(|i| *i == MultiplexIndicator::Multiplexor);
    for (k, ind) in indicators.iter().enumerate() {
        let name = signals[k].name.clone();
        let ext = dbc
            .extended_multiplex
            .iter()
            .find(|e| e.message_id == m.id && e.signal_name == *name);
        let rule = if let Some(e) = ext {
            let switch = signals
                .iter()
                .position(|s| *s.name == *e.multiplexor_signal_name);
            match switch {
                Some(sw) => Some(MuxRule {
                    switch: sw,
                    ranges: e
                        .mappings
                        .iter()
                        .map(|r| (r.min_value, r.max_value))
                        .collect(),
                }),
                None => {
                    warnings.push(format!(
                        "signal {}.{name}: multiplexor {} not found, never decoded",
                        m.name, e.multiplexor_signal_name
                    ));
                    Some(MuxRule {
                        switch: 0,
                        ranges: Vec::new(),
                    })
                }
            }
        } else {
            match ind {
                MultiplexIndicator::MultiplexedSignal(v)
                | MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => match main_switch {
                    Some(sw) if sw != k => Some(MuxRule {
                        switch: sw,
                        ranges: vec![(*v, *v)],
                    }),
                    _ => {
                        warnings.push(format!(
                            "signal {}.{name}: multiplexed but the message has no multiplexor, never decoded",
                            m.name
                        ));
                        Some(MuxRule {
                            switch: 0,
                            ranges: Vec::new(),
                        })
                    }
                },
                _ => None,
            }
        };
        signals[k].mux = rule;
    }
}

/// A one-line error from can-dbc's (pest's) multi-line report.
fn parse_error(e: can_dbc::DbcError, source: &str, text: &str) -> DbcError {
    let report = e.to_string();
    if let can_dbc::DbcError::Pest(_) = e {
        let pos = report
            .lines()
            .find_map(|l| l.trim().strip_prefix("-->"))
            .and_then(|p| {
                let (l, c) = p.trim().split_once(':')?;
                Some((l.parse::<usize>().ok()?, c.parse::<usize>().ok()?))
            });
        let msg = report
            .lines()
            .find_map(|l| l.trim().strip_prefix("= "))
            .unwrap_or("syntax error")
            .to_string();
        if let Some((line, col)) = pos {
            let line_text: String = text
                .lines()
                .nth(line.saturating_sub(1))
                .unwrap_or("")
                .chars()
                .take(80)
                .collect();
            return DbcError::Syntax {
                path: source.to_string(),
                line,
                col,
                msg,
                text: line_text.trim().to_string(),
            };
        }
    }
    DbcError::Invalid {
        path: source.to_string(),
        msg: report.lines().next().unwrap_or("invalid DBC").to_string(),
    }
}

#[cfg(test)]
mod tests;
