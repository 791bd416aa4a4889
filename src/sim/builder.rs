//! Builder for [`Scenario`]: chain segments in driving order, then check them all at once.

use super::scenario::{Scenario, ScenarioError, Segment, VehicleParams};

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
