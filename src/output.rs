//! What the pipeline gives for each accepted sample ([`NavOutput`], its [`Status`]) and what it
//! has counted ([`Counters`]): the pipeline makes them, the CAN codec and the daemon read them.
//! They live apart from `pipeline` so the codec depends on the outputs, not on the pipeline.

use crate::detector::Scores;
use crate::nav::iekf::{ErrVec, NavState};
use crate::nav::imu::MotionFlags;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Pipeline status on each output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Waiting for a stop to align on; the state is not valid yet.
    Initialising,
    /// Navigating.
    Running,
}

/// Counters of what the pipeline has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    pub accepted: u64,
    pub rejected_nonfinite: u64,
    pub rejected_time: u64,
    pub rejected_range: u64,
    pub gaps: u64,
    pub reinitialisations: u64,
    pub updates: u64,
    /// Stops the detector flagged that the filter's speed refuted where they started
    /// ([`crate::pipeline::Pipeline::step`]). Some are taken later: once the speed has come down to a stop, or
    /// the static test finds the car still.
    pub stops_refused: u64,
    /// Stop calls (z^VEL or z^ANG, counted where they start) of a learned detector that the
    /// filter would have acted on, held back because this IMU had not been seen at rest yet
    /// (`[pipeline.init] detector_waits_for_rest`, [`crate::pipeline::Pipeline::seen_at_rest`]).
    pub stops_before_rest: u64,
}

/// One output per accepted sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavOutput {
    pub t: f64,
    pub status: Status,
    /// Valid when `status == Running`.
    pub state: NavState,
    /// 1-σ of the 18 error-state components (ξ_R, ξ_v, ξ_p, e_bω, e_ba, δφ_c).
    pub sigma: ErrVec,
    /// 1-σ of the vehicle's attitude about the world axes (east, north, up): the IMU's
    /// attitude error and the mounting's together.
    pub sigma_attitude: Vector3<f64>,
    /// The filter estimates the mounting (else it is held at its configured value).
    pub mount_estimated: bool,
    /// The slip angle β at the configured reference point (`[pipeline.filter.slip]
    /// reference`, default the IMU), atan2(v_lat, v_fwd) in the vehicle frame, rad, and its
    /// 1-σ (NaN below 0.5 m/s or while initialising: the angle of nothing).
    pub slip: f64,
    pub sigma_slip: f64,
    pub scores: Scores,
    /// The profiles the filter acted on: the detector's decisions, with a stop the filter
    /// refused ([`crate::pipeline::Pipeline::step`]) cleared. On CAN, `ZeroVel` is 0 there while `ScoreVel`
    /// is high.
    pub flags: MotionFlags,
    /// The interval before this sample was a gap.
    pub gap: bool,
    /// Pseudo-measurement rows used at this sample.
    pub update_rows: u8,
    /// The factors on N_lat, N_up at this sample (1, 1: the fixed N).
    pub noise: crate::nav::iekf::NoiseScale,
}
