//! Signals and messages of a DBC: raw values and their physical meaning (factor, offset,
//! floats, enumerations), multiplexing, and the packing of values into frames and back.

use super::layout::*;
use crate::can::id_hex;
use std::sync::Arc;

/// A raw signal value, as it is on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Raw {
    Signed(i64),
    Unsigned(u64),
    Float(f64),
}

impl Raw {
    pub fn as_f64(self) -> f64 {
        match self {
            Raw::Signed(v) => v as f64,
            Raw::Unsigned(v) => v as f64,
            Raw::Float(v) => v,
        }
    }

    /// Integer value, `None` for floats.
    pub fn as_i128(self) -> Option<i128> {
        match self {
            Raw::Signed(v) => Some(v as i128),
            Raw::Unsigned(v) => Some(v as i128),
            Raw::Float(_) => None,
        }
    }
}

/// When encoding, clamp to the DBC `[min|max]` (if it is a real range) or only to what the
/// raw bits can hold. Either way a value saturates, it never wraps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Saturation {
    /// Clamp to the raw range of the bits only.
    Raw,
    /// Clamp to the DBC `[min|max]` too (ignored when `min >= max`, e.g. `[0|0]`).
    Range,
}

/// Encoding failures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("NaN cannot be encoded in an integer signal")]
    NonFinite,
    #[error("the signal does not fit in the payload")]
    DoesNotFit,
    #[error("raw value outside what the signal's bits hold")]
    RawOutOfRange,
    #[error("a float raw value for an integer signal, or an integer one for a float signal")]
    KindMismatch,
    #[error("factor 0: no raw value gives this physical value")]
    ZeroFactor,
}

/// Multiplexing of a signal: active when `switch`'s raw value is in one of `ranges`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MuxRule {
    /// Index of the multiplexor signal in the message.
    pub switch: usize,
    /// Inclusive ranges of the switch's raw value; empty = never active (broken DBC).
    pub ranges: Vec<(u64, u64)>,
}

/// One signal of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    /// The full name: `SystemSignalLongSymbol` when the DBC has it, else the `SG_` name.
    pub name: Arc<str>,
    /// The `SG_` name when a long name replaced it (Vector tools cut names at 32 characters).
    pub short_name: Option<Arc<str>>,
    pub layout: BitLayout,
    /// Two's complement integer (`-` in the DBC).
    pub signed: bool,
    pub kind: ValueKind,
    pub factor: f64,
    pub offset: f64,
    pub min: f64,
    pub max: f64,
    pub unit: String,
    /// `VAL_` descriptions: raw value → name. Non-empty makes the signal enumerated.
    pub choices: Vec<(i64, String)>,
    pub comment: Option<String>,
    /// This signal switches others (`M` or `mNM`).
    pub is_multiplexor: bool,
    /// `None`: always present.
    pub mux: Option<MuxRule>,
}

impl SignalDef {
    /// A plain integer signal (for building layouts in code and tests).
    pub fn integer(name: &str, layout: BitLayout, signed: bool, factor: f64, offset: f64) -> Self {
        Self {
            name: name.into(),
            short_name: None,
            layout,
            signed,
            kind: ValueKind::Integer,
            factor,
            offset,
            min: 0.0,
            max: 0.0,
            unit: String::new(),
            choices: Vec::new(),
            comment: None,
            is_multiplexor: false,
            mux: None,
        }
    }

    /// Whether `name` is this signal's name or its short (`SG_`) name.
    pub fn is_named(&self, name: &str) -> bool {
        *self.name == *name || self.short_name.as_deref() == Some(name)
    }

    /// Enumerated (has `VAL_` descriptions).
    pub fn is_enum(&self) -> bool {
        !self.choices.is_empty()
    }

    /// Name of a raw value in the `VAL_` table.
    pub fn choice(&self, raw: i64) -> Option<&str> {
        self.choices
            .iter()
            .find(|(v, _)| *v == raw)
            .map(|(_, s)| s.as_str())
    }

    /// Smallest and largest raw integer the bits hold.
    pub fn raw_range(&self) -> (i128, i128) {
        let n = self.layout.size.clamp(1, 64) as u32;
        if self.signed {
            (-(1i128 << (n - 1)), (1i128 << (n - 1)) - 1)
        } else {
            (0, (1i128 << n) - 1)
        }
    }

    /// The "not available" marker of rinsw.dbc: the most negative raw value of a signed
    /// signal, the largest of an unsigned one, NaN for floats.
    pub fn invalid_raw(&self) -> Raw {
        match self.kind {
            ValueKind::Integer => {
                let (lo, hi) = self.raw_range();
                if self.signed {
                    Raw::Signed(lo as i64)
                } else {
                    Raw::Unsigned(hi as u64)
                }
            }
            _ => Raw::Float(f64::NAN),
        }
    }

    /// Raw value from a payload; `None` when the payload is too short.
    pub fn raw(&self, data: &[u8]) -> Option<Raw> {
        let bits = self.layout.extract(data)?;
        Some(self.raw_from_bits(bits))
    }

    fn raw_from_bits(&self, bits: u64) -> Raw {
        match self.kind {
            ValueKind::F32 => Raw::Float(f32::from_bits(bits as u32) as f64),
            ValueKind::F64 => Raw::Float(f64::from_bits(bits)),
            ValueKind::Integer if self.signed => {
                let n = self.layout.size as u32;
                let v = if n < 64 && bits & (1u64 << (n - 1)) != 0 {
                    bits | (!0u64 << n)
                } else {
                    bits
                };
                Raw::Signed(v as i64)
            }
            ValueKind::Integer => Raw::Unsigned(bits),
        }
    }

    /// Physical value of a raw one: `raw * factor + offset`.
    pub fn physical(&self, raw: Raw) -> f64 {
        if self.factor == 1.0 && self.offset == 0.0 {
            raw.as_f64()
        } else {
            raw.as_f64() * self.factor + self.offset
        }
    }

    /// Physical value from a payload; `None` when the payload is too short.
    pub fn decode(&self, data: &[u8]) -> Option<f64> {
        self.raw(data).map(|r| self.physical(r))
    }

    /// Raw value for a physical one, saturated; the flag says whether it saturated.
    pub fn to_raw(&self, value: f64, sat: Saturation) -> Result<(Raw, bool), EncodeError> {
        match self.kind {
            ValueKind::F32 | ValueKind::F64 => {
                let v = if self.factor == 1.0 && self.offset == 0.0 {
                    value
                } else if self.factor == 0.0 {
                    return Err(EncodeError::ZeroFactor);
                } else {
                    (value - self.offset) / self.factor
                };
                let v = if self.kind == ValueKind::F32 {
                    v as f32 as f64
                } else {
                    v
                };
                Ok((Raw::Float(v), false))
            }
            ValueKind::Integer => {
                if value.is_nan() {
                    return Err(EncodeError::NonFinite);
                }
                if self.factor == 0.0 {
                    return Err(EncodeError::ZeroFactor);
                }
                let mut saturated = false;
                let mut v = value;
                if sat == Saturation::Range && self.min < self.max {
                    if v < self.min {
                        v = self.min;
                        saturated = true;
                    } else if v > self.max {
                        v = self.max;
                        saturated = true;
                    }
                }
                let r = ((v - self.offset) / self.factor).round();
                let (lo, hi) = self.raw_range();
                // `as i128` saturates for ±inf and huge values; NaN was excluded above.
                let mut ri = r as i128;
                if ri < lo {
                    ri = lo;
                    saturated = true;
                } else if ri > hi {
                    ri = hi;
                    saturated = true;
                }
                Ok((
                    if self.signed {
                        Raw::Signed(ri as i64)
                    } else {
                        Raw::Unsigned(ri as u64)
                    },
                    saturated,
                ))
            }
        }
    }

    /// Write a raw value; integers outside the bits' range are an error, not wrapped.
    pub fn encode_raw(&self, data: &mut [u8], raw: Raw) -> Result<(), EncodeError> {
        let bits = match (self.kind, raw) {
            (ValueKind::F32, Raw::Float(v)) => (v as f32).to_bits() as u64,
            (ValueKind::F64, Raw::Float(v)) => v.to_bits(),
            (ValueKind::Integer, r @ (Raw::Signed(_) | Raw::Unsigned(_))) => {
                let v = r.as_i128().ok_or(EncodeError::KindMismatch)?;
                let (lo, hi) = self.raw_range();
                if v < lo || v > hi {
                    return Err(EncodeError::RawOutOfRange);
                }
                v as u64
            }
            _ => return Err(EncodeError::KindMismatch),
        };
        self.layout
            .insert(data, bits)
            .ok_or(EncodeError::DoesNotFit)
    }

    /// Encode a physical value (saturated); returns whether it saturated.
    pub fn encode(
        &self,
        data: &mut [u8],
        value: f64,
        sat: Saturation,
    ) -> Result<bool, EncodeError> {
        let (raw, saturated) = self.to_raw(value, sat)?;
        self.encode_raw(data, raw)?;
        Ok(saturated)
    }
}

/// One decoded signal of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// Index into the message's `signals`.
    pub signal: usize,
    pub raw: Raw,
    /// `raw * factor + offset`.
    pub value: f64,
}

/// One message (`BO_`).
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    /// Identifier without flag bits.
    pub id: u32,
    pub extended: bool,
    /// The full name: `SystemMessageLongSymbol` when the DBC has it, else the `BO_` name.
    pub name: Arc<str>,
    /// The `BO_` name when a long name replaced it.
    pub short_name: Option<Arc<str>>,
    /// Payload length in bytes, as the DBC gives it.
    pub size: usize,
    /// Sent as CAN FD frames: `VFrameFormat` is `StandardCAN_FD` / `ExtendedCAN_FD`, or the
    /// message is longer than 8 bytes.
    pub fd: bool,
    pub transmitter: Option<String>,
    pub signals: Vec<SignalDef>,
    pub comment: Option<String>,
}

impl MessageDef {
    /// Index of the signal with this name: a full name first, else a short (`SG_`) one.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals
            .iter()
            .position(|s| *s.name == *name)
            .or_else(|| self.signals.iter().position(|s| s.is_named(name)))
    }

    /// The signal with this name: a full name first, else a short (`SG_`) one.
    pub fn signal(&self, name: &str) -> Option<&SignalDef> {
        self.signal_index(name).map(|i| &self.signals[i])
    }

    /// Whether `name` is this message's name or its short (`BO_`) name.
    pub fn is_named(&self, name: &str) -> bool {
        *self.name == *name || self.short_name.as_deref() == Some(name)
    }

    /// Payload length of the frames that carry it: the size, or for CAN FD the shortest FD
    /// length that holds it (a 10-byte message travels in a 12-byte frame).
    pub fn frame_len(&self) -> usize {
        if self.fd {
            crate::can::fd_len(self.size).unwrap_or(self.size)
        } else {
            self.size
        }
    }

    /// Is signal `i` present in this payload, given its multiplexor(s)?
    pub fn is_active(&self, i: usize, data: &[u8]) -> bool {
        self.active_at_depth(i, data, 0)
    }

    fn active_at_depth(&self, i: usize, data: &[u8], depth: usize) -> bool {
        let Some(sig) = self.signals.get(i) else {
            return false;
        };
        let Some(rule) = &sig.mux else {
            return true;
        };
        // Multiplexor chains are short; the bound also stops a cyclic SG_MUL_VAL_.
        if depth > 8 || !self.active_at_depth(rule.switch, data, depth + 1) {
            return false;
        }
        let Some(switch) = self.signals.get(rule.switch) else {
            return false;
        };
        match switch.layout.extract(data) {
            Some(v) => rule.ranges.iter().any(|(lo, hi)| *lo <= v && v <= *hi),
            None => false,
        }
    }

    /// Decode the active signals of a payload into `out` (cleared first; reuse it to avoid
    /// allocating). Signals beyond a short payload are left out; check the DLC first.
    pub fn decode_into(&self, data: &[u8], out: &mut Vec<Decoded>) {
        out.clear();
        for (i, s) in self.signals.iter().enumerate() {
            if !self.is_active(i, data) {
                continue;
            }
            if let Some(raw) = s.raw(data) {
                out.push(Decoded {
                    signal: i,
                    raw,
                    value: s.physical(raw),
                });
            }
        }
    }

    /// Payload of `size` bytes with the named signals set (saturating to the DBC range);
    /// unnamed signals are 0. For tests and tools; the codecs use [`SignalDef::encode`].
    pub fn encode(&self, values: &[(&str, f64)]) -> Result<Vec<u8>, String> {
        let mut data = vec![0u8; self.size];
        for (name, v) in values {
            let s = self
                .signal(name)
                .ok_or_else(|| format!("{}: no signal '{name}'", self.name))?;
            s.encode(&mut data, *v, Saturation::Range)
                .map_err(|e| format!("{}.{name}: {e}", self.name))?;
        }
        Ok(data)
    }
}

/// Decoding failures of one frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("frame {} not in {db}", id_hex(*id, *extended))]
    UnknownId {
        id: u32,
        extended: bool,
        db: Arc<str>,
    },
    #[error("frame {} dlc {dlc}, expected {expected} ({db} {message})", id_hex(*id, *extended))]
    Dlc {
        id: u32,
        extended: bool,
        dlc: u8,
        expected: usize,
        db: Arc<str>,
        message: Arc<str>,
    },
}
