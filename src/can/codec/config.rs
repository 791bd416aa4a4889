//! The codec's configuration: which DBC signals carry the IMU's axes and time
//! ([`CodecConfig`], the `[can]` table), the options of the output encoding
//! ([`NavEncoderConfig`], `[can_output]`), and the names they give checked against a DBC
//! ([`CodecError`], with "did you mean").

use crate::can::dbc::{Database, SignalDef};
use crate::text::did_you_mean;
use serde::{Deserialize, Serialize};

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

/// The message and signal a configuration names, checked against the DBC. Either name of a DBC
/// with long names (`System*LongSymbol`) is accepted.
pub(super) fn find(
    db: &Database,
    message: &str,
    signal: &str,
) -> Result<(usize, SignalDef), CodecError> {
    let mi = db
        .message_index_by_name(message)
        .ok_or_else(|| CodecError::NoMessage {
            message: message.into(),
            db: db.source.to_string(),
            hint: did_you_mean(message, db.messages.iter().map(|m| &*m.name)),
        })?;
    let m = &db.messages[mi];
    let s = m.signal(signal).ok_or_else(|| CodecError::NoSignal {
        message: message.into(),
        signal: signal.into(),
        db: db.source.to_string(),
        hint: did_you_mean(signal, m.signals.iter().map(|s| &*s.name)),
    })?;
    Ok((mi, s.clone()))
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
