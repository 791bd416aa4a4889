//! Frame codecs between CAN and the pipeline, pure (no I/O, no clock, no allocation per frame).
//!
//! - [`ImuAssembler`]: input frames → [`ImuSample`], per a [`CodecConfig`] that maps DBC signals
//!   to axes (unit scale, sign) so another IMU's DBC plugs in without recompiling. One sample is
//!   the set of input messages carrying the same group counter; messages may come in any order,
//!   go missing, repeat, or wrap their counters. Whatever cannot become a good sample is counted
//!   in [`AssemblerCounters`] and never emitted: wrong DLC, duplicates, late frames of finished
//!   groups, incomplete groups (dropped once a newer group completes or the slots run out),
//!   NaN/Inf, values beyond the limits or at the raw extremes (a saturated sensor), time that
//!   does not increase. Input messages may be CAN FD (up to 64 bytes): the frame must carry the
//!   message's FD length; classical or FD framing itself is not checked.
//! - [`ImuEncoder`]: the inverse, [`ImuSample`] → input frames (for `rinsw encode`, the demo, tests).
//! - [`NavEncoder`]: [`NavOutput`] → the ten output messages of `dbc/rinsw.dbc`, with one alive
//!   counter per cycle and a CRC-8/SAE-J1850 over ID and payload; values saturate to the
//!   signal's DBC range (never wrap), NaN and "not initialised" become the not-available marker.
//! - [`NavDecoder`]: the consumer side, output frames → [`NavRecord`], checking CRC and alive
//!   counters (a repeated counter is stale data, a jump is lost frames).

use super::dbc::{Database, Raw, Saturation, SignalDef, ValueKind};
use super::{id_hex, CanFrame, FdFlags, MAX_PAYLOAD};
use crate::nav::iekf::MOUNT;
use crate::nav::imu::{ImuSample, MotionFlags};
use crate::output::{Counters, NavOutput, Status};
use crate::text::levenshtein;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::sync::Arc;

/// One axis: which DBC signal, and how its physical value becomes SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisMap {
    pub message: String,
    pub signal: String,
    /// SI value = sign × scale × DBC physical value (deg/s → rad/s: 0.017453292519943295).
    #[serde(default = "one")]
    pub scale: f64,
    /// +1 or -1, for an IMU mounted with an axis reversed.
    #[serde(default = "one_i8")]
    pub sign: i8,
}

fn one() -> f64 {
    1.0
}
fn one_i8() -> i8 {
    1
}

impl AxisMap {
    fn new(message: &str, signal: &str, scale: f64) -> Self {
        Self {
            message: message.into(),
            signal: signal.into(),
            scale,
            sign: 1,
        }
    }
}

/// x, y, z of the body frame (FLU).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    pub x: AxisMap,
    pub y: AxisMap,
    pub z: AxisMap,
}

/// Where a sample's time comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum TimeSource {
    /// A DBC signal (seconds after `scale`); an unsigned integer signal that wraps (uint32
    /// ticks) is unwrapped.
    Signal {
        message: String,
        signal: String,
        #[serde(default = "one")]
        scale: f64,
    },
    /// The receive time stamp of the group's first frame (kernel time stamp, log time).
    Receive,
}

/// How input frames become IMU samples. Defaults match `dbc/rinsw.dbc`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CodecConfig {
    pub time: TimeSource,
    /// Name of the group-counter signal, present in every input message. Empty: no counter,
    /// a sample is complete when each message has arrived once since the last sample.
    pub counter: String,
    pub gyro: Axes,
    pub acc: Axes,
    /// Largest accepted |ω| per axis, rad/s.
    pub max_gyro: f64,
    /// Largest accepted |a| per axis, m/s².
    pub max_acc: f64,
    /// Reject integer values at the extremes of their raw range (a saturated sensor).
    pub reject_saturated: bool,
    /// A time going back by more than this is an IMU clock restart, not a late frame, s.
    pub clock_reset_s: f64,
    /// After a clock restart, time continues this long after the last sample: a gap, so the
    /// pipeline re-initialises instead of trusting a clock it can no longer relate, s.
    pub clock_reset_gap_s: f64,
    /// A counter up to this many groups behind the last finished one is a late frame; further
    /// behind, the IMU restarted its counter and the assembler resynchronises.
    pub late_window: u32,
}

impl Default for CodecConfig {
    fn default() -> Self {
        let d2r = std::f64::consts::PI / 180.0;
        Self {
            time: TimeSource::Signal {
                message: "SampleTime".into(),
                signal: "SampleTimeFine".into(),
                scale: 1.0,
            },
            counter: "GroupCounter".into(),
            gyro: Axes {
                x: AxisMap::new("RateOfTurn", "gyrX", d2r),
                y: AxisMap::new("RateOfTurn", "gyrY", d2r),
                z: AxisMap::new("RateOfTurn", "gyrZ", d2r),
            },
            acc: Axes {
                x: AxisMap::new("Acceleration", "accX", 1.0),
                y: AxisMap::new("Acceleration", "accY", 1.0),
                z: AxisMap::new("Acceleration", "accZ", 1.0),
            },
            max_gyro: 35.0,
            max_acc: 160.0,
            reject_saturated: true,
            clock_reset_s: 1.0,
            clock_reset_gap_s: 60.0,
            late_window: 16,
        }
    }
}

/// Configuration that does not fit the DBC.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("codec config: message '{message}' is not in {db}{hint}")]
    NoMessage {
        message: String,
        db: String,
        hint: String,
    },
    #[error("codec config: message '{message}' in {db} has no signal '{signal}'{hint}")]
    NoSignal {
        message: String,
        signal: String,
        db: String,
        hint: String,
    },
    #[error("codec config: {0}")]
    Invalid(String),
}

fn hint<'a>(want: &str, names: impl Iterator<Item = &'a str>) -> String {
    names
        .map(|n| (levenshtein(&want.to_lowercase(), &n.to_lowercase()), n))
        .filter(|(d, _)| *d <= 3)
        .min()
        .map(|(_, n)| format!(" (did you mean '{n}'?)"))
        .unwrap_or_default()
}

/// The message and signal a configuration names, checked against the DBC. Either name of a DBC
/// with long names (`System*LongSymbol`) is accepted.
fn find(db: &Database, message: &str, signal: &str) -> Result<(usize, SignalDef), CodecError> {
    let mi = db
        .message_index_by_name(message)
        .ok_or_else(|| CodecError::NoMessage {
            message: message.into(),
            db: db.source.to_string(),
            hint: hint(message, db.messages.iter().map(|m| &*m.name)),
        })?;
    let m = &db.messages[mi];
    let s = m.signal(signal).ok_or_else(|| CodecError::NoSignal {
        message: message.into(),
        signal: signal.into(),
        db: db.source.to_string(),
        hint: hint(signal, m.signals.iter().map(|s| &*s.name)),
    })?;
    Ok((mi, s.clone()))
}

/// What the assembler has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct AssemblerCounters {
    /// Every frame pushed.
    pub frames: u64,
    /// Samples emitted.
    pub samples: u64,
    /// IDs the DBC does not know.
    pub ignored_unknown: u64,
    /// IDs of DBC messages that are no input message.
    pub ignored_unused: u64,
    pub rejected_dlc: u64,
    /// A message already received for its group.
    pub duplicates: u64,
    /// A message of a group already finished (late).
    pub stale: u64,
    /// Groups dropped incomplete (a newer one completed, or no free slot).
    pub incomplete_dropped: u64,
    pub rejected_nonfinite: u64,
    pub rejected_range: u64,
    pub rejected_time: u64,
    /// Counter restarts (a counter far behind the last group).
    pub resyncs: u64,
    /// IMU clock restarts (time far behind the last sample).
    pub clock_resets: u64,
    /// Wraps of an integer time signal.
    pub time_wraps: u64,
}

/// Why a frame or a completed group was not turned into a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rejection {
    Dlc { part: u8, dlc: u8 },
    Duplicate { part: u8, counter: u64 },
    Stale { part: u8, counter: u64 },
    NonFinite { counter: u64 },
    OutOfRange { counter: u64 },
    TimeNotIncreasing { t: f64, prev: f64 },
}

/// Result of pushing one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// This frame completed a good sample.
    Sample(ImuSample),
    /// Taken; its group is not complete yet.
    Pending,
    /// Not an input message (counted).
    Ignored,
    Rejected(Rejection),
}

const CHANNELS: usize = 6;
const SLOTS: usize = 4;

#[derive(Debug, Clone)]
struct Part {
    id: u32,
    extended: bool,
    /// The DBC message's size, and the payload length of its frames (larger for CAN FD
    /// messages whose size is no FD length).
    size: usize,
    frame_len: usize,
    fd: bool,
    name: Arc<str>,
    counter: Option<SignalDef>,
}

#[derive(Debug, Clone)]
struct Channel {
    part: usize,
    sig: SignalDef,
    /// sign × scale.
    gain: f64,
    limit: f64,
}

#[derive(Debug, Clone)]
struct TimeChannel {
    part: usize,
    sig: SignalDef,
    scale: f64,
    /// 2^bits for an unsigned integer signal that wraps.
    modulus: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Poison {
    None,
    Range,
    NonFinite,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    used: bool,
    counter: u64,
    mask: u8,
    values: [f64; CHANNELS],
    time: Option<Raw>,
    t_rx: f64,
    poison: Poison,
    seq: u64,
}

const EMPTY: Slot = Slot {
    used: false,
    counter: 0,
    mask: 0,
    values: [0.0; CHANNELS],
    time: None,
    t_rx: f64::INFINITY,
    poison: Poison::None,
    seq: 0,
};

/// Input frames → IMU samples. See the module doc.
#[derive(Debug, Clone)]
pub struct ImuAssembler {
    db: Arc<str>,
    known: HashSet<(u32, bool)>,
    parts: Vec<Part>,
    channels: Vec<Channel>,
    time: Option<TimeChannel>,
    /// 2^bits of the group counter; `None` groups by arrival.
    modulus: Option<u64>,
    full: u8,
    slots: [Slot; SLOTS],
    seq: u64,
    last_done: Option<u64>,
    last_t: Option<f64>,
    time_prev_raw: Option<u64>,
    time_epoch: u64,
    time_offset: f64,
    cfg: CodecConfig,
    counters: AssemblerCounters,
}

impl ImuAssembler {
    pub fn new(db: &Database, cfg: &CodecConfig) -> Result<Self, CodecError> {
        let mut parts: Vec<Part> = Vec::new();
        let mut channels = Vec::new();
        for (axes, limit) in [(&cfg.gyro, cfg.max_gyro), (&cfg.acc, cfg.max_acc)] {
            for a in [&axes.x, &axes.y, &axes.z] {
                if a.sign != 1 && a.sign != -1 {
                    return Err(CodecError::Invalid(format!(
                        "{}.{}: sign must be 1 or -1, not {}",
                        a.message, a.signal, a.sign
                    )));
                }
                if !(a.scale.is_finite() && a.scale != 0.0) {
                    return Err(CodecError::Invalid(format!(
                        "{}.{}: scale must be a non-zero number",
                        a.message, a.signal
                    )));
                }
                let (mi, sig) = find(db, &a.message, &a.signal)?;
                let part = part_of_message(db, cfg, mi, &mut parts)?;
                channels.push(Channel {
                    part,
                    sig,
                    gain: a.sign as f64 * a.scale,
                    limit,
                });
            }
        }
        let time = match &cfg.time {
            TimeSource::Receive => None,
            TimeSource::Signal {
                message,
                signal,
                scale,
            } => {
                let (mi, sig) = find(db, message, signal)?;
                let part = part_of_message(db, cfg, mi, &mut parts)?;
                let modulus =
                    (sig.kind == ValueKind::Integer && !sig.signed && sig.layout.size < 64)
                        .then(|| 1u64 << sig.layout.size);
                Some(TimeChannel {
                    part,
                    sig,
                    scale: *scale,
                    modulus,
                })
            }
        };
        let modulus = match parts.first().and_then(|p| p.counter.as_ref()) {
            None => None,
            Some(c) => {
                let bits = c.layout.size;
                if parts
                    .iter()
                    .any(|p| p.counter.as_ref().map(|c| c.layout.size) != Some(bits))
                {
                    return Err(CodecError::Invalid(format!(
                        "counter '{}' must have the same size in every input message",
                        cfg.counter
                    )));
                }
                Some(1u64 << bits)
            }
        };
        if !(cfg.max_gyro > 0.0 && cfg.max_acc > 0.0) {
            return Err(CodecError::Invalid(
                "max_gyro and max_acc must be > 0".into(),
            ));
        }
        Ok(Self {
            db: db.source.clone(),
            known: db.messages.iter().map(|m| (m.id, m.extended)).collect(),
            full: ((1u16 << parts.len()) - 1) as u8,
            parts,
            channels,
            time,
            modulus,
            slots: [EMPTY; SLOTS],
            seq: 0,
            last_done: None,
            last_t: None,
            time_prev_raw: None,
            time_epoch: 0,
            time_offset: 0.0,
            cfg: cfg.clone(),
            counters: AssemblerCounters::default(),
        })
    }

    pub fn counters(&self) -> &AssemblerCounters {
        &self.counters
    }

    /// The input messages, as (id, extended), for kernel receive filters.
    pub fn input_ids(&self) -> impl Iterator<Item = (u32, bool)> + '_ {
        self.parts.iter().map(|p| (p.id, p.extended))
    }

    /// A rejection in words, with the count so far:
    /// `frame 0x032 dlc 6, expected 8 (dbc/rinsw.dbc RateOfTurn): rejected (37 so far)`.
    pub fn explain(&self, r: &Rejection) -> String {
        let c = &self.counters;
        let part = |k: u8| self.parts.get(k as usize);
        match *r {
            Rejection::Dlc { part: k, dlc } => match part(k) {
                Some(p) => format!(
                    "frame {} dlc {dlc}, expected {} ({} {}): rejected ({} so far)",
                    id_hex(p.id, p.extended),
                    p.frame_len,
                    self.db,
                    p.name,
                    c.rejected_dlc
                ),
                None => format!("wrong dlc {dlc}"),
            },
            Rejection::Duplicate { part: k, counter } => format!(
                "{} counter {counter}: duplicate, ignored ({} so far)",
                part(k).map(|p| &*p.name).unwrap_or("?"),
                c.duplicates
            ),
            Rejection::Stale { part: k, counter } => format!(
                "{} counter {counter}: late for a finished sample, ignored ({} so far)",
                part(k).map(|p| &*p.name).unwrap_or("?"),
                c.stale
            ),
            Rejection::NonFinite { counter } => format!(
                "sample {counter}: NaN/Inf value, rejected ({} so far)",
                c.rejected_nonfinite
            ),
            Rejection::OutOfRange { counter } => format!(
                "sample {counter}: value beyond the limits (|ω| ≤ {} rad/s, |a| ≤ {} m/s²) or saturated, rejected ({} so far)",
                self.cfg.max_gyro, self.cfg.max_acc, c.rejected_range
            ),
            Rejection::TimeNotIncreasing { t, prev } => format!(
                "sample time {t:.4} s not after {prev:.4} s, rejected ({} so far)",
                c.rejected_time
            ),
        }
    }

    /// Push one received frame; `t_rx` is its receive time stamp, s.
    pub fn push(&mut self, frame: &CanFrame, t_rx: f64) -> Outcome {
        self.counters.frames += 1;
        let Some(k) = self
            .parts
            .iter()
            .position(|p| p.id == frame.id && p.extended == frame.extended)
        else {
            if self.known.contains(&(frame.id, frame.extended)) {
                self.counters.ignored_unused += 1;
            } else {
                self.counters.ignored_unknown += 1;
            }
            return Outcome::Ignored;
        };
        let part = &self.parts[k];
        // Classical or FD framing is not checked: an IMU on an FD bus may send its 8-byte
        // messages as FD frames whatever its DBC says; the length is what must match.
        if frame.len as usize != part.frame_len {
            self.counters.rejected_dlc += 1;
            return Outcome::Rejected(Rejection::Dlc {
                part: k as u8,
                dlc: frame.len,
            });
        }
        let data = frame.payload();
        let bit = 1u8 << k;

        let slot_index = match (self.modulus, &part.counter) {
            (Some(m), Some(csig)) => {
                let c = csig.layout.extract(data).unwrap_or(0) % m;
                if let Some(last) = self.last_done {
                    let behind = last.wrapping_sub(c) % m;
                    if behind == 0 {
                        self.counters.duplicates += 1;
                        return Outcome::Rejected(Rejection::Duplicate {
                            part: k as u8,
                            counter: c,
                        });
                    }
                    if behind < m / 2 {
                        if behind <= self.cfg.late_window as u64 {
                            self.counters.stale += 1;
                            return Outcome::Rejected(Rejection::Stale {
                                part: k as u8,
                                counter: c,
                            });
                        }
                        // Far behind: the IMU restarted its counter.
                        self.counters.resyncs += 1;
                        self.counters.incomplete_dropped +=
                            self.slots.iter().filter(|s| s.used).count() as u64;
                        self.slots = [EMPTY; SLOTS];
                        self.last_done = None;
                    }
                }
                match self.slots.iter().position(|s| s.used && s.counter == c) {
                    Some(i) => i,
                    None => self.new_slot(c),
                }
            }
            _ => {
                if self.slots[0].used && self.slots[0].mask & bit != 0 {
                    // Arrival grouping: a repeat means the previous group will never complete.
                    self.counters.incomplete_dropped += 1;
                    self.slots[0] = EMPTY;
                }
                if !self.slots[0].used {
                    self.seq += 1;
                    self.slots[0] = Slot {
                        used: true,
                        seq: self.seq,
                        ..EMPTY
                    };
                }
                0
            }
        };

        if self.slots[slot_index].mask & bit != 0 {
            self.counters.duplicates += 1;
            return Outcome::Rejected(Rejection::Duplicate {
                part: k as u8,
                counter: self.slots[slot_index].counter,
            });
        }
        self.fill(slot_index, k, data, t_rx);
        if self.slots[slot_index].mask != self.full {
            return Outcome::Pending;
        }
        self.complete(slot_index)
    }

    fn new_slot(&mut self, counter: u64) -> usize {
        let i = match self.slots.iter().position(|s| !s.used) {
            Some(i) => i,
            None => {
                // No room: the oldest incomplete group will not complete in time.
                self.counters.incomplete_dropped += 1;
                self.slots
                    .iter()
                    .enumerate()
                    .min_by_key(|(_, s)| s.seq)
                    .map(|(i, _)| i)
                    .unwrap_or(0)
            }
        };
        self.seq += 1;
        self.slots[i] = Slot {
            used: true,
            counter,
            seq: self.seq,
            ..EMPTY
        };
        i
    }

    fn fill(&mut self, si: usize, k: usize, data: &[u8], t_rx: f64) {
        let mut poison = self.slots[si].poison;
        let mut worst = |p: Poison| {
            if p == Poison::NonFinite || (p == Poison::Range && poison == Poison::None) {
                poison = p;
            }
        };
        for (ci, ch) in self.channels.iter().enumerate() {
            if ch.part != k {
                continue;
            }
            let Some(raw) = ch.sig.raw(data) else {
                worst(Poison::NonFinite);
                continue;
            };
            let v = ch.sig.physical(raw) * ch.gain;
            if !v.is_finite() {
                worst(Poison::NonFinite);
            } else if v.abs() > ch.limit || (self.cfg.reject_saturated && at_extreme(&ch.sig, raw))
            {
                worst(Poison::Range);
            }
            self.slots[si].values[ci] = v;
        }
        if let Some(tc) = &self.time {
            if tc.part == k {
                self.slots[si].time = tc.sig.raw(data);
            }
        }
        let slot = &mut self.slots[si];
        slot.poison = poison;
        slot.mask |= 1 << k;
        slot.t_rx = slot.t_rx.min(t_rx);
    }

    fn complete(&mut self, si: usize) -> Outcome {
        let slot = self.slots[si];
        self.slots[si] = EMPTY;
        if let Some(m) = self.modulus {
            // Older groups can no longer be emitted in order: drop them.
            for s in self.slots.iter_mut() {
                let ahead = slot.counter.wrapping_sub(s.counter) % m;
                if s.used && ahead > 0 && ahead < m / 2 {
                    *s = EMPTY;
                    self.counters.incomplete_dropped += 1;
                }
            }
            self.last_done = Some(slot.counter);
        }
        match slot.poison {
            Poison::NonFinite => {
                self.counters.rejected_nonfinite += 1;
                return Outcome::Rejected(Rejection::NonFinite {
                    counter: slot.counter,
                });
            }
            Poison::Range => {
                self.counters.rejected_range += 1;
                return Outcome::Rejected(Rejection::OutOfRange {
                    counter: slot.counter,
                });
            }
            Poison::None => {}
        }
        let (t_dev, raw_ticks, wrapped) = match self.sample_time(&slot) {
            Some(t) => t,
            None => {
                self.counters.rejected_nonfinite += 1;
                return Outcome::Rejected(Rejection::NonFinite {
                    counter: slot.counter,
                });
            }
        };
        let mut t = t_dev + self.time_offset;
        if let Some(prev) = self.last_t {
            if t <= prev {
                if t < prev - self.cfg.clock_reset_s {
                    self.counters.clock_resets += 1;
                    self.time_offset += prev + self.cfg.clock_reset_gap_s - t;
                    t = prev + self.cfg.clock_reset_gap_s;
                } else {
                    self.counters.rejected_time += 1;
                    return Outcome::Rejected(Rejection::TimeNotIncreasing { t, prev });
                }
            }
        }
        if wrapped {
            self.time_epoch += 1;
            self.counters.time_wraps += 1;
        }
        if raw_ticks.is_some() {
            self.time_prev_raw = raw_ticks;
        }
        self.last_t = Some(t);
        self.counters.samples += 1;
        let v = &slot.values;
        Outcome::Sample(ImuSample::new(
            t,
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
        ))
    }

    /// Device time of a completed group: (seconds, raw ticks to remember, wrapped now).
    fn sample_time(&self, slot: &Slot) -> Option<(f64, Option<u64>, bool)> {
        let Some(tc) = &self.time else {
            return slot.t_rx.is_finite().then_some((slot.t_rx, None, false));
        };
        let raw = slot.time?;
        let (t, ticks, wrapped) = match (tc.modulus, raw) {
            (Some(m), Raw::Unsigned(r)) => {
                let mut epoch = self.time_epoch;
                let mut wrapped = false;
                if let Some(p) = self.time_prev_raw {
                    if r < p && p - r > m / 2 {
                        epoch += 1;
                        wrapped = true;
                    } else if r > p && r - p > m / 2 {
                        // Just before a wrap we already passed: an old sample.
                        epoch = epoch.saturating_sub(1);
                    }
                }
                let ext = epoch as f64 * m as f64 + r as f64;
                (tc.sig.physical(Raw::Float(ext)), Some(r), wrapped)
            }
            _ => (tc.sig.physical(raw), None, false),
        };
        let t = t * tc.scale;
        t.is_finite().then_some((t, ticks, wrapped))
    }
}

/// Index of the input part for message `mi`, adding it on first use.
fn part_of_message(
    db: &Database,
    cfg: &CodecConfig,
    mi: usize,
    parts: &mut Vec<Part>,
) -> Result<usize, CodecError> {
    let m = &db.messages[mi];
    if let Some(k) = parts
        .iter()
        .position(|p| p.id == m.id && p.extended == m.extended)
    {
        return Ok(k);
    }
    if parts.len() == 8 {
        return Err(CodecError::Invalid("more than 8 input messages".into()));
    }
    let counter = if cfg.counter.is_empty() {
        None
    } else {
        let (_, s) = find(db, &m.name, &cfg.counter)?;
        if s.kind != ValueKind::Integer || s.layout.size > 32 {
            return Err(CodecError::Invalid(format!(
                "counter {}.{} must be an integer of at most 32 bits",
                m.name, s.name
            )));
        }
        Some(s)
    };
    parts.push(Part {
        id: m.id,
        extended: m.extended,
        size: m.size,
        frame_len: m.frame_len(),
        fd: m.fd,
        name: m.name.clone(),
        counter,
    });
    Ok(parts.len() - 1)
}

/// An integer raw value at the end of its range: a saturated sensor or an invalid marker.
fn at_extreme(sig: &SignalDef, raw: Raw) -> bool {
    if sig.kind != ValueKind::Integer || sig.layout.size < 8 {
        return false;
    }
    let (lo, hi) = sig.raw_range();
    match raw.as_i128() {
        Some(v) => v == hi || (sig.signed && v == lo),
        None => false,
    }
}

/// Frames of one IMU sample (one per input message).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSet {
    frames: [CanFrame; 8],
    n: usize,
}

impl FrameSet {
    pub fn frames(&self) -> &[CanFrame] {
        &self.frames[..self.n]
    }
}

/// IMU samples → input frames, the inverse of [`ImuAssembler`] for the same configuration.
#[derive(Debug, Clone)]
pub struct ImuEncoder {
    parts: Vec<Part>,
    channels: Vec<Channel>,
    time: Option<TimeChannel>,
    /// Sending order of the parts: the time message first.
    order: Vec<usize>,
    counter: u64,
    modulus: Option<u64>,
}

impl ImuEncoder {
    pub fn new(db: &Database, cfg: &CodecConfig) -> Result<Self, CodecError> {
        let a = ImuAssembler::new(db, cfg)?;
        let mut order: Vec<usize> = (0..a.parts.len()).collect();
        if let Some(tc) = &a.time {
            order.sort_by_key(|k| *k != tc.part);
        }
        Ok(Self {
            order,
            parts: a.parts,
            channels: a.channels,
            time: a.time,
            counter: 0,
            modulus: a.modulus,
        })
    }

    /// Group counter of the next sample (it starts at 0 and wraps at the counter's size).
    pub fn set_counter(&mut self, counter: u64) {
        self.counter = counter;
    }

    /// The frames of one sample, in DBC order (time message first when it has its own).
    /// Values saturate to what the signals hold; NaN is an error.
    pub fn encode(&mut self, s: &ImuSample) -> Result<FrameSet, super::dbc::EncodeError> {
        let mut set = FrameSet {
            frames: [CanFrame::blank(); 8],
            n: self.parts.len(),
        };
        let values = [s.gyro.x, s.gyro.y, s.gyro.z, s.acc.x, s.acc.y, s.acc.z];
        for (slot, &k) in self.order.iter().enumerate() {
            let p = &self.parts[k];
            let mut data = [0u8; MAX_PAYLOAD];
            let payload = &mut data[..p.size];
            if let (Some(c), Some(m)) = (&p.counter, self.modulus) {
                c.encode_raw(payload, Raw::Unsigned(self.counter % m))?;
            }
            for (ci, ch) in self.channels.iter().enumerate() {
                if ch.part == k {
                    ch.sig
                        .encode(payload, values[ci] / ch.gain, Saturation::Raw)?;
                }
            }
            if let Some(tc) = &self.time {
                if tc.part == k {
                    let dev = s.t / tc.scale;
                    match tc.modulus {
                        Some(m) => {
                            if !dev.is_finite() || tc.sig.factor == 0.0 {
                                return Err(super::dbc::EncodeError::NonFinite);
                            }
                            let ticks = ((dev - tc.sig.offset) / tc.sig.factor).round();
                            let r = (ticks.max(0.0) as u128 % m as u128) as u64;
                            tc.sig.encode_raw(payload, Raw::Unsigned(r))?;
                        }
                        None => {
                            tc.sig.encode(payload, dev, Saturation::Raw)?;
                        }
                    }
                }
            }
            set.frames[slot] = CanFrame {
                id: p.id,
                extended: p.extended,
                data,
                len: p.frame_len as u8,
                // Bit rate switch on, as FD buses run their data phase faster.
                fd: p.fd.then_some(FdFlags {
                    brs: true,
                    esi: false,
                }),
            };
        }
        self.counter = self.counter.wrapping_add(1);
        Ok(set)
    }
}

/// CRC-8/SAE-J1850: polynomial 0x1D, init 0xFF, no reflection, final XOR 0xFF
/// (check value 0x4B for "123456789"), as in AUTOSAR's `Crc_CalculateCRC8`.
pub fn crc8_sae_j1850(bytes: impl IntoIterator<Item = u8>) -> u8 {
    let mut crc = 0xFFu8;
    for b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc ^ 0xFF
}

/// The CRC of an output frame: over the ID (low byte, high byte) and the payload after byte 0
/// (bytes 1–7 of the 8-byte navigation messages).
pub fn nav_crc(id: u32, payload: &[u8]) -> u8 {
    crc8_sae_j1850(
        [id as u8, (id >> 8) as u8]
            .into_iter()
            .chain(payload.iter().skip(1).copied()),
    )
}

/// Frames in one navigation cycle.
pub const NAV_FRAMES: usize = 11;

/// Output message names, in the order they are sent.
pub const NAV_MESSAGES: [&str; NAV_FRAMES] = [
    "NavStatus",
    "NavPositionX",
    "NavPositionY",
    "NavPositionZ",
    "NavVelocity",
    "NavVelocitySigma",
    "NavAttitude",
    "NavSlip",
    "NavMotion",
    "NavCounters",
    "NavMounting",
];

/// Detector names and their `Detector` codes (VAL_ table of NavStatus.Detector).
pub const DETECTORS: [(&str, u8); 5] = [
    ("none", 0),
    ("oracle", 1),
    ("lstm", 2),
    ("amvd", 3),
    ("classical", 4),
];
/// `Detector` code of a name not in [`DETECTORS`].
pub const DETECTOR_OTHER: u8 = 15;

#[derive(Debug, Clone)]
struct S {
    msg: usize,
    sig: SignalDef,
}

/// The output signals, resolved once from the DBC.
#[derive(Debug, Clone)]
struct NavLayout {
    ids: [u32; NAV_FRAMES],
    alive: Vec<SignalDef>,
    gap: S,
    nav_time: S,
    init_state: S,
    detector: S,
    update_rows: S,
    reinit: S,
    pos_valid: [S; 3],
    pos: [S; 3],
    sigma_pos: [S; 3],
    vel_valid: S,
    vel: [S; 3],
    vel_sigma_valid: S,
    sigma_vel: [S; 3],
    att_valid: S,
    heading: S,
    pitch: S,
    roll: S,
    slip_valid: S,
    slip: S,
    sigma_heading: S,
    sigma_tilt: S,
    sigma_slip: S,
    flags: [S; 4],
    scores: [S; 4],
    scores_valid: S,
    rejected: [S; 3],
    gap_count: S,
    mount_valid: S,
    mount_estimated: S,
    mount: [S; 3],
    sigma_mount_tilt: S,
    sigma_mount_yaw: S,
}

impl NavLayout {
    fn new(db: &Database) -> Result<Self, CodecError> {
        let mut ids = [0u32; NAV_FRAMES];
        let mut alive = Vec::new();
        for (k, name) in NAV_MESSAGES.iter().enumerate() {
            let (mi, c) = find(db, name, "Crc")?;
            let (_, a) = find(db, name, "AliveCounter")?;
            let m = &db.messages[mi];
            if m.size != 8 || m.extended {
                return Err(CodecError::Invalid(format!(
                    "{name}: output messages must be standard 8-byte frames"
                )));
            }
            if c.layout.start != 0
                || c.layout.size != 8
                || c.layout.order != super::dbc::ByteOrder::Intel
            {
                return Err(CodecError::Invalid(format!(
                    "{name}.Crc must be byte 0 (0|8@1+)"
                )));
            }
            ids[k] = m.id;
            alive.push(a);
        }
        let s = |k: usize, sig: &str| -> Result<S, CodecError> {
            Ok(S {
                msg: k,
                sig: find(db, NAV_MESSAGES[k], sig)?.1,
            })
        };
        Ok(Self {
            ids,
            alive,
            gap: s(0, "Gap")?,
            nav_time: s(0, "NavTime")?,
            init_state: s(0, "InitState")?,
            detector: s(0, "Detector")?,
            update_rows: s(0, "UpdateRows")?,
            reinit: s(0, "Reinitialisations")?,
            pos_valid: [s(1, "PosValid")?, s(2, "PosValid")?, s(3, "PosValid")?],
            pos: [s(1, "PosLocalX")?, s(2, "PosLocalY")?, s(3, "PosLocalZ")?],
            sigma_pos: [s(1, "SigmaPosX")?, s(2, "SigmaPosY")?, s(3, "SigmaPosZ")?],
            vel_valid: s(4, "VelValid")?,
            vel: [s(4, "VelForward")?, s(4, "VelLateral")?, s(4, "VelUp")?],
            vel_sigma_valid: s(5, "VelSigmaValid")?,
            sigma_vel: [
                s(5, "SigmaVelEast")?,
                s(5, "SigmaVelNorth")?,
                s(5, "SigmaVelUp")?,
            ],
            att_valid: s(6, "AttValid")?,
            heading: s(6, "Heading")?,
            pitch: s(6, "Pitch")?,
            roll: s(6, "Roll")?,
            slip_valid: s(7, "SlipValid")?,
            slip: s(7, "SlipAngle")?,
            sigma_heading: s(7, "SigmaHeading")?,
            sigma_tilt: s(7, "SigmaTilt")?,
            sigma_slip: s(7, "SigmaSlip")?,
            flags: [
                s(8, "ZeroVel")?,
                s(8, "ZeroAng")?,
                s(8, "ZeroLat")?,
                s(8, "ZeroUp")?,
            ],
            scores: [
                s(8, "ScoreVel")?,
                s(8, "ScoreAng")?,
                s(8, "ScoreLat")?,
                s(8, "ScoreUp")?,
            ],
            scores_valid: s(8, "ScoresValid")?,
            rejected: [
                s(9, "RejectedNonFinite")?,
                s(9, "RejectedTime")?,
                s(9, "RejectedRange")?,
            ],
            gap_count: s(9, "GapCount")?,
            mount_valid: s(10, "MountValid")?,
            mount_estimated: s(10, "MountEstimated")?,
            mount: [
                s(10, "MountRoll")?,
                s(10, "MountPitch")?,
                s(10, "MountYaw")?,
            ],
            sigma_mount_tilt: s(10, "SigmaMountTilt")?,
            sigma_mount_yaw: s(10, "SigmaMountYaw")?,
        })
    }
}

/// Options of the output encoding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavEncoderConfig {
    /// Below this horizontal body speed the slip angle is sent as 0 and not valid, m/s.
    pub slip_min_speed: f64,
}

impl Default for NavEncoderConfig {
    fn default() -> Self {
        Self {
            slip_min_speed: 1.0,
        }
    }
}

/// `NavOutput` → the ten output frames. See the module doc.
#[derive(Debug, Clone)]
pub struct NavEncoder {
    l: NavLayout,
    cfg: NavEncoderConfig,
    alive: u8,
}

impl NavEncoder {
    pub fn new(db: &Database, cfg: NavEncoderConfig) -> Result<Self, CodecError> {
        Ok(Self {
            l: NavLayout::new(db)?,
            cfg,
            alive: 0,
        })
    }

    /// The output IDs, in sending order.
    pub fn ids(&self) -> [u32; NAV_FRAMES] {
        self.l.ids
    }

    /// One navigation cycle: [`NAV_FRAMES`] frames sharing one alive counter.
    pub fn encode(
        &mut self,
        out: &NavOutput,
        counters: &Counters,
        detector: &str,
    ) -> [CanFrame; NAV_FRAMES] {
        let l = &self.l;
        let mut frames = [CanFrame {
            len: 8,
            ..CanFrame::blank()
        }; NAV_FRAMES];
        for (f, id) in frames.iter_mut().zip(l.ids) {
            f.id = id;
        }
        let running = out.status == Status::Running;
        let x = &out.state;
        // Flags and counters: plain values that always fit (saturating where they might not).
        let put = |frames: &mut [CanFrame; NAV_FRAMES], s: &S, v: f64| {
            let _ = s.sig.encode(&mut frames[s.msg].data, v, Saturation::Range);
        };
        // Navigation values: saturate to the DBC range; NaN or not running → marker.
        let nav = |frames: &mut [CanFrame; NAV_FRAMES], s: &S, v: f64| -> bool {
            let d = &mut frames[s.msg].data;
            if running && !v.is_nan() {
                // Keep one step inside the raw range so a saturated value is not the marker.
                let r = s.sig.to_raw(v, Saturation::Range);
                if let Ok((raw, _)) = r {
                    let raw = step_inside(&s.sig, raw);
                    if s.sig.encode_raw(d, raw).is_ok() {
                        return true;
                    }
                }
            }
            let _ = s.sig.encode_raw(d, s.sig.invalid_raw());
            false
        };

        // NavStatus
        put(&mut frames, &l.gap, out.gap as u8 as f64);
        let nt = &l.nav_time.sig;
        let ticks = if out.t.is_finite() && nt.factor > 0.0 {
            let m = 1u128 << nt.layout.size.min(64);
            (((out.t - nt.offset) / nt.factor).round().max(0.0) as u128 % m) as u64
        } else {
            0
        };
        let _ = nt.encode_raw(&mut frames[0].data, Raw::Unsigned(ticks));
        put(&mut frames, &l.init_state, running as u8 as f64);
        let det = DETECTORS
            .iter()
            .find(|(n, _)| *n == detector)
            .map(|(_, c)| *c)
            .unwrap_or(DETECTOR_OTHER);
        put(&mut frames, &l.detector, det as f64);
        put(&mut frames, &l.update_rows, out.update_rows as f64);
        put(&mut frames, &l.reinit, counters.reinitialisations as f64);

        // Position and its sigma.
        for i in 0..3 {
            let ok_p = nav(&mut frames, &l.pos[i], x.chi.p[i]);
            let ok_s = nav(&mut frames, &l.sigma_pos[i], out.sigma[6 + i]);
            put(&mut frames, &l.pos_valid[i], (ok_p && ok_s) as u8 as f64);
        }
        // Body velocity.
        let vb = x.vehicle_velocity();
        let mut ok = true;
        for i in 0..3 {
            ok &= nav(&mut frames, &l.vel[i], vb[i]);
        }
        put(&mut frames, &l.vel_valid, ok as u8 as f64);
        let mut ok = true;
        for i in 0..3 {
            ok &= nav(&mut frames, &l.sigma_vel[i], out.sigma[3 + i]);
        }
        put(&mut frames, &l.vel_sigma_valid, ok as u8 as f64);
        // Attitude, OxTS convention.
        let (roll, pitch, yaw) = x.vehicle_attitude().euler_angles();
        let mut heading = (90.0 - yaw.to_degrees()).rem_euclid(360.0);
        if heading >= 359.995 {
            heading = 0.0;
        }
        let ok = nav(&mut frames, &l.heading, heading)
            & nav(&mut frames, &l.pitch, -pitch.to_degrees())
            & nav(&mut frames, &l.roll, roll.to_degrees());
        put(&mut frames, &l.att_valid, ok as u8 as f64);
        // Slip angle and attitude sigmas.
        let speed = vb.x.hypot(vb.y);
        let slip_ok =
            running && speed.is_finite() && speed > self.cfg.slip_min_speed && out.slip.is_finite();
        if slip_ok {
            nav(&mut frames, &l.slip, out.slip.to_degrees());
            nav(&mut frames, &l.sigma_slip, out.sigma_slip.to_degrees());
        } else if running {
            put(&mut frames, &l.slip, 0.0);
            nav(&mut frames, &l.sigma_slip, f64::NAN);
        } else {
            nav(&mut frames, &l.slip, f64::NAN);
            nav(&mut frames, &l.sigma_slip, f64::NAN);
        }
        put(&mut frames, &l.slip_valid, slip_ok as u8 as f64);
        let sa = out.sigma_attitude;
        nav(&mut frames, &l.sigma_heading, sa.z.to_degrees());
        nav(&mut frames, &l.sigma_tilt, sa.x.hypot(sa.y).to_degrees());
        // Motion profiles.
        let z = out.flags;
        for (s, b) in l.flags.iter().zip([z.vel, z.ang, z.lat, z.up]) {
            put(&mut frames, s, b as u8 as f64);
        }
        let mut valid = true;
        for (s, v) in l.scores.iter().zip(out.scores.0) {
            let v = v as f64;
            valid &= v.is_finite();
            put(&mut frames, s, if v.is_finite() { v } else { 0.0 });
        }
        put(&mut frames, &l.scores_valid, valid as u8 as f64);
        // Counters, saturating.
        let c = counters;
        for (s, v) in
            l.rejected
                .iter()
                .zip([c.rejected_nonfinite, c.rejected_time, c.rejected_range])
        {
            put(&mut frames, s, v as f64);
        }
        put(&mut frames, &l.gap_count, c.gaps as f64);
        // The mounting.
        let (mr, mp, my) = x.mount.euler_angles();
        let mut ok = true;
        for (s, v) in l.mount.iter().zip([mr, mp, my]) {
            ok &= nav(&mut frames, s, v.to_degrees());
        }
        put(&mut frames, &l.mount_valid, ok as u8 as f64);
        put(
            &mut frames,
            &l.mount_estimated,
            out.mount_estimated as u8 as f64,
        );
        let sm = out.sigma.fixed_rows::<3>(MOUNT);
        nav(
            &mut frames,
            &l.sigma_mount_tilt,
            sm[0].hypot(sm[1]).to_degrees(),
        );
        nav(&mut frames, &l.sigma_mount_yaw, sm[2].to_degrees());

        let alive = self.alive;
        self.alive = (self.alive + 1) & 0x0F;
        for (k, f) in frames.iter_mut().enumerate() {
            let _ = l.alive[k].encode_raw(&mut f.data, Raw::Unsigned(alive as u64));
            f.data[0] = nav_crc(f.id, f.payload());
        }
        frames
    }
}

/// Move a raw value that hit the not-available marker one step inside the range.
fn step_inside(sig: &SignalDef, raw: Raw) -> Raw {
    match (raw, sig.invalid_raw()) {
        (Raw::Signed(v), Raw::Signed(m)) if v == m => Raw::Signed(v + 1),
        (Raw::Unsigned(v), Raw::Unsigned(m)) if v == m => Raw::Unsigned(v - 1),
        _ => raw,
    }
}

/// One decoded navigation cycle. Not-available values are NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavRecord {
    /// NavTime, s (wraps at 2^32 × 100 µs).
    pub t: f64,
    pub alive: u8,
    /// InitState = Running.
    pub running: bool,
    pub gap: bool,
    /// NavStatus.Detector code (see [`DETECTORS`]).
    pub detector: u8,
    pub update_rows: u8,
    pub reinitialisations: u8,
    /// Local position (east, north, up), m.
    pub position: Vector3<f64>,
    pub sigma_position: Vector3<f64>,
    /// Body velocity (forward, left, up), m/s.
    pub velocity: Vector3<f64>,
    /// 1-σ of the world velocity (east, north, up), m/s.
    pub sigma_velocity: Vector3<f64>,
    /// OxTS convention: clockwise from north, nose up, right side down; degrees.
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    /// `None` when SlipValid = 0.
    pub slip_deg: Option<f64>,
    pub sigma_heading_deg: f64,
    pub sigma_tilt_deg: f64,
    /// NaN when SlipValid = 0.
    pub sigma_slip_deg: f64,
    pub flags: MotionFlags,
    /// NaN when ScoresValid = 0.
    pub scores: [f32; 4],
    pub rejected_nonfinite: u16,
    pub rejected_time: u16,
    pub rejected_range: u16,
    pub gap_count: u16,
    /// The IMU's mounting, vehicle ← IMU: roll, pitch, yaw in degrees (NaN when MountValid = 0).
    pub mount_rpy_deg: [f64; 3],
    /// MountEstimated: the filter estimates the mounting (else it is held).
    pub mount_estimated: bool,
    pub sigma_mount_tilt_deg: f64,
    pub sigma_mount_yaw_deg: f64,
}

impl NavRecord {
    /// (roll, pitch, yaw) of the body → ENU rotation, rad: the pipeline's convention.
    pub fn roll_pitch_yaw(&self) -> (f64, f64, f64) {
        let yaw = (90.0 - self.heading_deg).to_radians();
        let yaw =
            (yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        (
            self.roll_deg.to_radians(),
            -self.pitch_deg.to_radians(),
            yaw,
        )
    }

    fn empty() -> Self {
        let nan3 = Vector3::from_element(f64::NAN);
        Self {
            t: f64::NAN,
            alive: 0,
            running: false,
            gap: false,
            detector: 0,
            update_rows: 0,
            reinitialisations: 0,
            position: nan3,
            sigma_position: nan3,
            velocity: nan3,
            sigma_velocity: nan3,
            heading_deg: f64::NAN,
            pitch_deg: f64::NAN,
            roll_deg: f64::NAN,
            slip_deg: None,
            sigma_heading_deg: f64::NAN,
            sigma_tilt_deg: f64::NAN,
            sigma_slip_deg: f64::NAN,
            flags: MotionFlags::NONE,
            scores: [f32::NAN; 4],
            rejected_nonfinite: 0,
            rejected_time: 0,
            rejected_range: 0,
            gap_count: 0,
            mount_rpy_deg: [f64::NAN; 3],
            mount_estimated: false,
            sigma_mount_tilt_deg: f64::NAN,
            sigma_mount_yaw_deg: f64::NAN,
        }
    }
}

/// What the consumer-side decoder has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NavDecoderCounters {
    pub frames: u64,
    pub records: u64,
    pub crc_errors: u64,
    /// Frames whose alive counter repeated the previous one of that ID.
    pub stale: u64,
    /// Frames missed, from jumps of the alive counter.
    pub lost: u64,
    /// Cycles that never completed.
    pub incomplete: u64,
    pub rejected_dlc: u64,
    /// Frames that are no output message.
    pub ignored: u64,
}

/// Output frames → [`NavRecord`]s, checking CRC and alive counters.
#[derive(Debug, Clone)]
pub struct NavDecoder {
    l: NavLayout,
    pending: NavRecord,
    mask: u16,
    pending_alive: Option<u8>,
    last_alive: [Option<u8>; NAV_FRAMES],
    counters: NavDecoderCounters,
}

impl NavDecoder {
    pub fn new(db: &Database) -> Result<Self, CodecError> {
        Ok(Self {
            l: NavLayout::new(db)?,
            pending: NavRecord::empty(),
            mask: 0,
            pending_alive: None,
            last_alive: [None; NAV_FRAMES],
            counters: NavDecoderCounters::default(),
        })
    }

    pub fn counters(&self) -> &NavDecoderCounters {
        &self.counters
    }

    /// Push one frame; returns a record when its cycle is complete.
    pub fn push(&mut self, frame: &CanFrame) -> Option<NavRecord> {
        self.counters.frames += 1;
        let Some(k) = (!frame.extended)
            .then(|| self.l.ids.iter().position(|id| *id == frame.id))
            .flatten()
        else {
            self.counters.ignored += 1;
            return None;
        };
        if frame.len != 8 {
            self.counters.rejected_dlc += 1;
            return None;
        }
        let d = frame.payload();
        if nav_crc(frame.id, d) != d[0] {
            self.counters.crc_errors += 1;
            return None;
        }
        let a = self.l.alive[k].layout.extract(d).unwrap_or(0) as u8;
        if let Some(prev) = self.last_alive[k] {
            if prev == a {
                self.counters.stale += 1;
                return None;
            }
            self.counters.lost += (a.wrapping_sub(prev).wrapping_sub(1) & 0x0F) as u64;
        }
        self.last_alive[k] = Some(a);
        if self.pending_alive != Some(a) {
            if self.mask != 0 {
                self.counters.incomplete += 1;
            }
            self.pending = NavRecord::empty();
            self.pending.alive = a;
            self.mask = 0;
            self.pending_alive = Some(a);
        }
        self.read(k, d);
        self.mask |= 1 << k;
        if self.mask == (1 << NAV_FRAMES) - 1 {
            self.mask = 0;
            self.pending_alive = None;
            self.counters.records += 1;
            return Some(self.pending);
        }
        None
    }

    fn read(&mut self, k: usize, d: &[u8]) {
        let l = &self.l;
        let r = &mut self.pending;
        let int = |s: &S| s.sig.raw(d).and_then(|r| r.as_i128()).unwrap_or(0);
        // Navigation values carry the not-available marker; scores and time do not.
        let val = |s: &S| match s.sig.raw(d) {
            Some(raw) if raw != s.sig.invalid_raw() => s.sig.physical(raw),
            _ => f64::NAN,
        };
        let plain = |s: &S| s.sig.decode(d).unwrap_or(f64::NAN);
        match k {
            0 => {
                r.t = plain(&l.nav_time);
                r.gap = int(&l.gap) != 0;
                r.running = int(&l.init_state) == 1;
                r.detector = int(&l.detector) as u8;
                r.update_rows = int(&l.update_rows) as u8;
                r.reinitialisations = int(&l.reinit) as u8;
            }
            1..=3 => {
                let i = k - 1;
                let valid = int(&l.pos_valid[i]) != 0;
                r.position[i] = if valid { val(&l.pos[i]) } else { f64::NAN };
                r.sigma_position[i] = if valid {
                    val(&l.sigma_pos[i])
                } else {
                    f64::NAN
                };
            }
            4 => {
                let valid = int(&l.vel_valid) != 0;
                for i in 0..3 {
                    r.velocity[i] = if valid { val(&l.vel[i]) } else { f64::NAN };
                }
            }
            5 => {
                let valid = int(&l.vel_sigma_valid) != 0;
                for i in 0..3 {
                    r.sigma_velocity[i] = if valid {
                        val(&l.sigma_vel[i])
                    } else {
                        f64::NAN
                    };
                }
            }
            6 => {
                let valid = int(&l.att_valid) != 0;
                let v = |s: &S| if valid { val(s) } else { f64::NAN };
                r.heading_deg = v(&l.heading);
                r.pitch_deg = v(&l.pitch);
                r.roll_deg = v(&l.roll);
            }
            7 => {
                let slip_valid = int(&l.slip_valid) != 0;
                r.slip_deg = slip_valid.then(|| val(&l.slip));
                r.sigma_slip_deg = if slip_valid {
                    val(&l.sigma_slip)
                } else {
                    f64::NAN
                };
                r.sigma_heading_deg = val(&l.sigma_heading);
                r.sigma_tilt_deg = val(&l.sigma_tilt);
            }
            8 => {
                r.flags = MotionFlags {
                    vel: int(&l.flags[0]) != 0,
                    ang: int(&l.flags[1]) != 0,
                    lat: int(&l.flags[2]) != 0,
                    up: int(&l.flags[3]) != 0,
                };
                let valid = int(&l.scores_valid) != 0;
                for i in 0..4 {
                    r.scores[i] = if valid {
                        plain(&l.scores[i]) as f32
                    } else {
                        f32::NAN
                    };
                }
            }
            10 => {
                let valid = int(&l.mount_valid) != 0;
                for i in 0..3 {
                    r.mount_rpy_deg[i] = if valid { val(&l.mount[i]) } else { f64::NAN };
                }
                r.mount_estimated = int(&l.mount_estimated) != 0;
                r.sigma_mount_tilt_deg = val(&l.sigma_mount_tilt);
                r.sigma_mount_yaw_deg = val(&l.sigma_mount_yaw);
            }
            _ => {
                r.rejected_nonfinite = int(&l.rejected[0]) as u16;
                r.rejected_time = int(&l.rejected[1]) as u16;
                r.rejected_range = int(&l.rejected[2]) as u16;
                r.gap_count = int(&l.gap_count) as u16;
            }
        }
    }
}

#[cfg(test)]
mod tests;
