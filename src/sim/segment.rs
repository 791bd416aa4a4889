//! The words a scenario is written in: its road segments, the vehicle's body constants, and
//! why a scenario can be refused.

use super::tyre::Tyres;
use serde::{Deserialize, Serialize};

/// Duration of the curvature ramps at turn entry and exit (a clothoid-like transition), s;
/// shortened for very short turns.
const TURN_RAMP_S: f64 = 1.5;
/// Turn duration and curvature-ramp duration: the arc at full curvature takes angle·R/s, each
/// ramp adds half its length.
pub(super) fn turn_timing(angle: f64, radius: f64, speed: f64) -> (f64, f64) {
    let arc = angle.abs() * radius / speed;
    let ramp = TURN_RAMP_S.min(arc);
    (arc + ramp, ramp)
}

/// One stretch of a drive. Speeds in m/s, durations in s, angles in rad, lengths in m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Segment {
    /// Wheels stopped for `duration`; the vehicle must be at rest. After a braking segment the
    /// body rocks in pitch first (see [`VehicleParams::rock_freq_hz`]).
    Stop { duration: f64 },
    /// Straight ahead at the current speed (a stop if the speed is 0).
    Cruise { duration: f64 },
    /// Smooth speed change from the current speed to `to` (C2 ramp). `to = 0` brakes to a halt
    /// with a finite final deceleration, which sets the suspension rocking.
    Accelerate { to: f64, duration: f64 },
    /// Turn by `angle` (positive = left, yaw increasing) on an arc of `radius` at the current
    /// speed, with smooth curvature ramps at entry and exit.
    Turn { angle: f64, radius: f64 },
    /// A [`Segment::Turn`] in which the rear steps out and is caught: the body slip angle gains
    /// `slip` (rad, signed as β: negative turning left is oversteer) on top of the tyres' own,
    /// rising over the first third of the turn, held, and gone by its end. The path is the
    /// turn's; the body yaws the more. A drift is not a steady state of the tyre model
    /// ([`super::tyre`]), so its slip is prescribed; |slip| ≤ 20°.
    Drift { angle: f64, radius: f64, slip: f64 },
    /// Change the road grade (rise/run, 0.05 = 5 % uphill) to `grade` over `duration`; the new
    /// grade then holds.
    Slope { grade: f64, duration: f64 },
    /// Cross a bump of `height` (m, negative for a pothole) and `length` along the road at the
    /// current speed; lasts until the rear axle is over it.
    Bump { height: f64, length: f64 },
}

impl Segment {
    /// Duration of the segment when entered at `speed` (m/s) with `vehicle`.
    pub fn duration(&self, speed: f64, vehicle: &VehicleParams) -> f64 {
        match *self {
            Segment::Stop { duration }
            | Segment::Cruise { duration }
            | Segment::Accelerate { duration, .. }
            | Segment::Slope { duration, .. } => duration,
            Segment::Turn { angle, radius } | Segment::Drift { angle, radius, .. } => {
                turn_timing(angle, radius, speed).0
            }
            Segment::Bump { length, .. } => (length + vehicle.wheelbase) / speed,
        }
    }

    /// Speed at the end of the segment when entered at `speed`.
    pub fn end_speed(&self, speed: f64) -> f64 {
        match *self {
            Segment::Accelerate { to, .. } => to,
            _ => speed,
        }
    }
}

/// Vehicle body and suspension constants (passenger car). Gains map the road accelerations to
/// small body angles and to the slip of the velocity vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleParams {
    /// Slip angle per lateral acceleration, rad/(m/s²), when `tyres` is `None`: β = −k·a_lat,
    /// the velocity pointing slightly outside the heading in a turn. Default 0.2 °/(m/s²): 0.6° at 3 m/s², so
    /// |v_lat| > 0.1 m/s (z^LAT = 0) only in brisk turns, speed × a_lat > 29 m²/s³ (e.g. 10 m/s
    /// at 3 m/s²): fast bends and quick junction turns, not slow ones.
    pub slip_gain: f64,
    /// Body roll per lateral acceleration, rad/(m/s²), rolling outward. Default 0.4 °/(m/s²)
    /// (4°/g, a soft passenger car).
    pub roll_gain: f64,
    /// Body pitch per longitudinal acceleration, rad/(m/s²): nose down when braking, up when
    /// pulling away. Default 0.3 °/(m/s²) (3°/g), so a stop with 1.7 m/s² final deceleration
    /// rocks with 0.5° amplitude. As the velocity stays along the road, this pitch also gives
    /// a body-frame v_up of s·sin(θ): up to ~0.14 m/s (z^UP = 0) in the hardest urban stops.
    pub pitch_gain: f64,
    /// Axle distance, m: the rear wheels meet a bump wheelbase/speed after the front ones.
    pub wheelbase: f64,
    /// Pitch oscillation frequency after the wheels stop, Hz (body on its springs).
    pub rock_freq_hz: f64,
    /// Decay time constant of that oscillation, s: |ω| < 0.005 rad/s (z^ANG) after ~1.5 s.
    pub rock_decay_s: f64,
    /// The slip from a brush tyre model and the IMU's place ahead of the rear axle
    /// ([`super::tyre`]) instead of `slip_gain`: for handling drives up to the friction limit.
    #[serde(default)]
    pub tyres: Option<Tyres>,
}

impl Default for VehicleParams {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            slip_gain: 0.2 * deg,
            roll_gain: 0.4 * deg,
            pitch_gain: 0.3 * deg,
            wheelbase: 2.7,
            rock_freq_hz: 1.5,
            rock_decay_s: 0.6,
            tyres: None,
        }
    }
}

/// Why a scenario was refused: which segment, what is wrong, what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("segment {index} ({segment:?}): {what} must be {expected}, got {value}")]
    BadParameter {
        index: usize,
        segment: Segment,
        what: &'static str,
        expected: &'static str,
        value: f64,
    },
    #[error("segment {index} ({segment:?}): the vehicle moves at {speed} m/s; brake to a stop first (Accelerate {{ to: 0.0, .. }})")]
    NotStopped {
        index: usize,
        segment: Segment,
        speed: f64,
    },
    #[error("segment {index} ({segment:?}): needs a moving vehicle but the speed is 0; accelerate first")]
    NotMoving { index: usize, segment: Segment },
    #[error("{what} must be {expected}, got {value}")]
    BadValue {
        what: &'static str,
        expected: &'static str,
        value: f64,
    },
    #[error("empty scenario: add at least one segment")]
    Empty,
}
