//! Input frames → [`ImuSample`]s: the [`ImuAssembler`] groups the input messages of one sample
//! by their group counter (or by arrival), in any order, and counts in [`AssemblerCounters`]
//! whatever cannot become a good sample (wrong DLC, duplicates, late or incomplete groups,
//! NaN/Inf, values beyond the limits or saturated, time that does not increase).

use super::config::{find, CodecConfig, CodecError, TimeSource};
use crate::can::dbc::{Database, Raw, SignalDef, ValueKind};
use crate::can::{id_hex, CanFrame};
use crate::nav::imu::{ImuRange, ImuSample};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::HashSet;
use std::sync::Arc;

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
pub(super) struct Part {
    pub(super) id: u32,
    pub(super) extended: bool,
    /// The DBC message's size, and the payload length of its frames (larger for CAN FD
    /// messages whose size is no FD length).
    pub(super) size: usize,
    pub(super) frame_len: usize,
    pub(super) fd: bool,
    pub(super) name: Arc<str>,
    pub(super) counter: Option<SignalDef>,
}

#[derive(Debug, Clone)]
pub(super) struct Channel {
    pub(super) part: usize,
    pub(super) sig: SignalDef,
    /// sign × scale.
    pub(super) gain: f64,
}

#[derive(Debug, Clone)]
pub(super) struct TimeChannel {
    pub(super) part: usize,
    pub(super) sig: SignalDef,
    pub(super) scale: f64,
    /// 2^bits for an unsigned integer signal that wraps.
    pub(super) modulus: Option<u64>,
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
    range: ImuRange,
    /// Largest accepted |value| of each channel (gyro x, y, z, then acc x, y, z).
    limit: [f64; CHANNELS],
    counters: AssemblerCounters,
}

/// The input messages and signals a configuration names, resolved against the DBC: what the
/// assembler reads and the encoder writes.
#[derive(Debug, Clone)]
pub(super) struct Inputs {
    pub(super) parts: Vec<Part>,
    /// Gyro x, y, z, then acc x, y, z.
    pub(super) channels: Vec<Channel>,
    pub(super) time: Option<TimeChannel>,
    /// 2^bits of the group counter; `None` groups by arrival.
    pub(super) modulus: Option<u64>,
}

impl Inputs {
    pub(super) fn new(db: &Database, cfg: &CodecConfig) -> Result<Self, CodecError> {
        let mut parts: Vec<Part> = Vec::new();
        let mut channels = Vec::new();
        for axes in [&cfg.gyro, &cfg.acc] {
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
        Ok(Self {
            parts,
            channels,
            time,
            modulus,
        })
    }
}

impl ImuAssembler {
    /// An assembler for the input messages `cfg` names in `db`, rejecting values beyond `range`.
    pub fn new(db: &Database, cfg: &CodecConfig, range: ImuRange) -> Result<Self, CodecError> {
        if !(range.max_gyro > 0.0 && range.max_acc > 0.0) {
            return Err(CodecError::Invalid(
                "max_gyro and max_acc must be > 0".into(),
            ));
        }
        let Inputs {
            parts,
            channels,
            time,
            modulus,
        } = Inputs::new(db, cfg)?;
        let (g, a) = (range.max_gyro, range.max_acc);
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
            range,
            limit: [g, g, g, a, a, a],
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
                self.range.max_gyro, self.range.max_acc, c.rejected_range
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
            } else if v.abs() > self.limit[ci]
                || (self.cfg.reject_saturated && at_extreme(&ch.sig, raw))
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
