//! Scenarios: a drive as a list of road segments (stop, speed change, cruise, turn, slope,
//! bump), checked and compiled into closed-form pieces that give the true attitude and world
//! velocity at any time.
//!
//! The motion is *road-following*: the body x axis follows the road tangent (heading ψ, grade
//! γ) and the velocity points along it, except for the effects the RINS-W profiles must see
//! broken (paper Sec. III): lateral slip in turns (z^LAT), heave over bumps (z^UP), suspension
//! pitch under braking and the rocking after the wheels stop (z^VEL = 1 while z^ANG = 0,
//! paper Fig. 2). The IMU sits on the pitch axis, so rocking does not move it: v = 0 exactly.

use super::road::{self, Motion, Piece};
use super::segment::{ScenarioError, Segment, VehicleParams};
use super::tyre::Tyres;

/// A checked drive, ready to sample: see [`Scenario::builder`].
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    vehicle: VehicleParams,
    heading0: f64,
    segments: Vec<Segment>,
    /// One piece per segment, plus a final endless hold so that the motion is defined past the
    /// end (the simulator needs one sample beyond the last).
    pieces: Vec<Piece>,
    duration: f64,
}

impl Scenario {
    /// Start an empty scenario (default vehicle, heading 0 = east).
    pub fn builder() -> ScenarioBuilder {
        ScenarioBuilder::default()
    }

    /// Check the segments against each other (stops at rest, turns while moving, finite
    /// positive parameters) and compile them. The vehicle starts at rest on a level road.
    pub fn new(
        vehicle: VehicleParams,
        heading0: f64,
        segments: Vec<Segment>,
    ) -> Result<Self, ScenarioError> {
        check_vehicle(&vehicle)?;
        if !heading0.is_finite() {
            return Err(ScenarioError::BadValue {
                what: "initial heading",
                expected: "finite",
                value: heading0,
            });
        }
        if segments.is_empty() {
            return Err(ScenarioError::Empty);
        }
        let (pieces, duration) = road::compile(&segments, heading0, &vehicle)?;
        Ok(Self {
            vehicle,
            heading0,
            segments,
            pieces,
            duration,
        })
    }

    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    pub fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    pub fn initial_heading(&self) -> f64 {
        self.heading0
    }

    /// True attitude and world velocity at time `t` (s from the start). Before 0 the vehicle
    /// is at its start; after the end it keeps its final speed, straight ahead.
    pub fn motion(&self, t: f64) -> Motion {
        road::motion_at(&self.pieces, &self.vehicle, t)
    }
}

fn check_vehicle(v: &VehicleParams) -> Result<(), ScenarioError> {
    let checks = [
        ("vehicle.slip_gain", v.slip_gain, v.slip_gain.is_finite()),
        ("vehicle.roll_gain", v.roll_gain, v.roll_gain.is_finite()),
        ("vehicle.pitch_gain", v.pitch_gain, v.pitch_gain.is_finite()),
        (
            "vehicle.wheelbase",
            v.wheelbase,
            v.wheelbase.is_finite() && v.wheelbase > 0.0,
        ),
        (
            "vehicle.rock_freq_hz",
            v.rock_freq_hz,
            v.rock_freq_hz.is_finite() && v.rock_freq_hz > 0.0,
        ),
        (
            "vehicle.rock_decay_s",
            v.rock_decay_s,
            v.rock_decay_s.is_finite() && v.rock_decay_s > 0.0,
        ),
    ];
    for (what, value, ok) in checks {
        if !ok {
            return Err(ScenarioError::BadValue {
                what,
                expected: "finite (and > 0 for lengths and times)",
                value,
            });
        }
    }
    v.tyres.as_ref().map_or(Ok(()), check_tyres)
}

/// Tyres that can exist, or which parameter cannot.
pub(super) fn check_tyres(t: &Tyres) -> Result<(), ScenarioError> {
    match t.invalid() {
        Some((what, value)) => Err(ScenarioError::BadValue {
            what,
            expected: "finite (stiffness and μ > 0, the IMU within 10 m of the axle)",
            value,
        }),
        None => Ok(()),
    }
}

/// Builder for [`Scenario`]: chain segments, then [`ScenarioBuilder::build`].
///
/// ```
/// use rinsw::sim::Scenario;
/// let drive = Scenario::builder()
///     .stop(3.0)
///     .accelerate_to(12.0, 8.0)
///     .turn(std::f64::consts::FRAC_PI_2, 40.0)
///     .bump(0.03, 4.0)
///     .brake_to_stop(9.0)
///     .stop(5.0)
///     .build()
///     .expect("valid scenario");
/// assert!(drive.duration() > 30.0);
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScenarioBuilder {
    vehicle: VehicleParams,
    heading0: f64,
    segments: Vec<Segment>,
}

impl ScenarioBuilder {
    pub fn vehicle(mut self, vehicle: VehicleParams) -> Self {
        self.vehicle = vehicle;
        self
    }

    /// Initial heading, rad (0 = east, π/2 = north).
    pub fn heading(mut self, heading: f64) -> Self {
        self.heading0 = heading;
        self
    }

    pub fn segment(mut self, segment: Segment) -> Self {
        self.segments.push(segment);
        self
    }

    pub fn stop(self, duration: f64) -> Self {
        self.segment(Segment::Stop { duration })
    }

    pub fn cruise(self, duration: f64) -> Self {
        self.segment(Segment::Cruise { duration })
    }

    pub fn accelerate_to(self, speed: f64, duration: f64) -> Self {
        self.segment(Segment::Accelerate {
            to: speed,
            duration,
        })
    }

    pub fn brake_to_stop(self, duration: f64) -> Self {
        self.accelerate_to(0.0, duration)
    }

    /// Turn by `angle` rad (positive = left) on an arc of `radius` m.
    pub fn turn(self, angle: f64, radius: f64) -> Self {
        self.segment(Segment::Turn { angle, radius })
    }

    /// A turn like [`Self::turn`] in which the body slip angle gains `slip` rad on the way
    /// (see [`Segment::Drift`]).
    pub fn drift(self, angle: f64, radius: f64, slip: f64) -> Self {
        self.segment(Segment::Drift {
            angle,
            radius,
            slip,
        })
    }

    pub fn slope(self, grade: f64, duration: f64) -> Self {
        self.segment(Segment::Slope { grade, duration })
    }

    pub fn bump(self, height: f64, length: f64) -> Self {
        self.segment(Segment::Bump { height, length })
    }

    /// Speed at the end of the segments so far, m/s.
    pub fn speed(&self) -> f64 {
        self.segments.iter().fold(0.0, |s, seg| seg.end_speed(s))
    }

    /// Duration of the segments so far, s (meaningful for segments that [`Self::build`] accepts).
    pub fn duration(&self) -> f64 {
        let (_, t) = self.segments.iter().fold((0.0, 0.0), |(s, t), seg| {
            (seg.end_speed(s), t + seg.duration(s, &self.vehicle))
        });
        t
    }

    pub fn build(self) -> Result<Scenario, ScenarioError> {
        Scenario::new(self.vehicle, self.heading0, self.segments)
    }
}
