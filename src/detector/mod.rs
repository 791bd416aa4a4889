//! Motion-profile detectors (paper Sec. IV-A): from raw IMU samples to scores in [0, 1] for
//! the four profiles, thresholded into the flags ẑ_n the filter uses.
//!
//! A detector is a streaming state machine (`step` per sample) so the daemon, replay and tests
//! run the same code. `oracle` replays ground-truth labels (the ceiling a perfect detector
//! reaches); `none` never detects anything (pure IMU integration).

pub mod amvd;
pub mod features;
pub mod front_end;
pub mod grid;
pub mod invariant;
pub mod lstm;
pub mod oracle;
pub mod score;
pub mod spec;
pub mod train;

use crate::nav::imu::{ImuSample, MotionFlags};
use crate::nav::still::RestSignature;
use serde::{Deserialize, Serialize};
use std::fmt;

/// One of the four motion profiles z_n (paper eq:z).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    Vel,
    Ang,
    Lat,
    Up,
}

impl Profile {
    /// In the order of [`MotionFlags`] and of `Scores`.
    pub const ALL: [Profile; 4] = [Profile::Vel, Profile::Ang, Profile::Lat, Profile::Up];

    /// Index into `Scores.0` and the detector's channel arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Long name for tables: "zero velocity", ...
    pub fn name(self) -> &'static str {
        match self {
            Profile::Vel => "zero velocity",
            Profile::Ang => "zero angular velocity",
            Profile::Lat => "zero lateral velocity",
            Profile::Up => "zero vertical velocity",
        }
    }

    /// Short name for logs, JSON and the command line: "vel", "ang", "lat", "up".
    pub fn short(self) -> &'static str {
        match self {
            Profile::Vel => "vel",
            Profile::Ang => "ang",
            Profile::Lat => "lat",
            Profile::Up => "up",
        }
    }

    /// This profile's flag in `z`.
    pub fn get(self, z: MotionFlags) -> bool {
        match self {
            Profile::Vel => z.vel,
            Profile::Ang => z.ang,
            Profile::Lat => z.lat,
            Profile::Up => z.up,
        }
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.short())
    }
}

impl std::str::FromStr for Profile {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Profile::ALL
            .into_iter()
            .find(|p| p.short() == s)
            .ok_or_else(|| format!("unknown motion profile '{s}' (expected vel, ang, lat or up)"))
    }
}

/// Scores (probabilities) of the four profiles: vel, ang, lat, up.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Scores(pub [f32; 4]);

impl Scores {
    pub fn from_flags(z: MotionFlags) -> Self {
        let f = |b: bool| if b { 1.0 } else { 0.0 };
        Scores([f(z.vel), f(z.ang), f(z.lat), f(z.up)])
    }
}

/// Decision thresholds per profile (paper Sec. V-A: 0.95 for vel/ang, 0.5 for lat/up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Thresholds {
    pub vel: f32,
    pub ang: f32,
    pub lat: f32,
    pub up: f32,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            vel: 0.95,
            ang: 0.95,
            lat: 0.5,
            up: 0.5,
        }
    }
}

impl Thresholds {
    /// ẑ_n: a profile is detected when its score reaches the threshold.
    pub fn flags(&self, s: &Scores) -> MotionFlags {
        MotionFlags {
            vel: s.0[0] >= self.vel,
            ang: s.0[1] >= self.ang,
            lat: s.0[2] >= self.lat,
            up: s.0[3] >= self.up,
        }
    }
}

/// Which detector feeds the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectorKind {
    /// No motion profiles: nothing is frozen, no pseudo-measurement.
    None,
    /// Ground-truth labels (paper Sec. V-B): the ceiling of a perfect detector.
    Oracle,
    /// The learned LSTM detector (`--model`, default: the shipped model).
    Lstm,
    /// The classical acceleration moving-variance detector on z^VEL (Skog et al. 2010).
    Amvd,
    /// A classical detector with channels beyond AMVD's z^VEL (`detector::amvd`'s
    /// `ClassicalConfig`, e.g. the tuned baselines of `detector-eval`): built from code, not
    /// a choice of the command line or the configuration.
    Classical,
}

crate::named!(
    DetectorKind,
    "detector",
    [None => "none", Oracle => "oracle", Lstm => "lstm", Amvd => "amvd"],
    hidden [Classical => "classical"]
);

/// A streaming motion-profile detector.
pub trait Detector: Send {
    /// Which detector this is (the NavStatus.Detector code on the bus).
    fn kind(&self) -> DetectorKind;
    /// Scores for this sample; called once per accepted sample, in time order.
    fn step(&mut self, s: &ImuSample) -> Scores;
    /// Forget the carried state (a new drive, a long gap). The at-rest reference, a
    /// property of the vehicle, is kept.
    fn reset(&mut self);
    /// The vehicle's at-rest reference changed (the stop the filter initialised on, a
    /// confident stop, the state file). Detectors that read their inputs relative to it keep
    /// a copy; the others ignore it.
    fn set_reference(&mut self, _reference: &RestSignature) {}
    /// Whether its stop calls (z^VEL, z^ANG) wait until the static test has seen this IMU
    /// at rest (`[pipeline.init] detector_waits_for_rest`): a learned detector's do, a
    /// classical detector tuned for the IMU and the labels do not.
    fn waits_for_rest(&self) -> bool {
        false
    }
}

/// Detects nothing: the filter becomes pure IMU integration.
#[derive(Debug, Clone, Default)]
pub struct NoDetector;

impl Detector for NoDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::None
    }
    fn step(&mut self, _s: &ImuSample) -> Scores {
        Scores::default()
    }
    fn reset(&mut self) {}
}
