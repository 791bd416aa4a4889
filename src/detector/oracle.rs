//! The oracle detector: ground-truth labels z_n (paper Sec. V-B) replayed by time stamp.
//! It shows what the filter reaches with a perfect detector.

use super::DetectorKind;
use super::{Detector, Scores};
use crate::nav::imu::{ImuSample, MotionFlags};

/// Replays `(t, z)` labels; a sample gets the label with the nearest earlier-or-equal time
/// (within `tolerance_s`), otherwise no profile.
#[derive(Debug, Clone)]
pub struct OracleDetector {
    times: Vec<f64>,
    flags: Vec<MotionFlags>,
    next: usize,
    tolerance_s: f64,
}

impl OracleDetector {
    /// `times` strictly increasing, one label per time.
    pub fn new(times: Vec<f64>, flags: Vec<MotionFlags>) -> Self {
        debug_assert_eq!(times.len(), flags.len());
        Self {
            times,
            flags,
            next: 0,
            tolerance_s: 0.05,
        }
    }

    fn label_at(&mut self, t: f64) -> MotionFlags {
        // Labels and samples are both time-ordered: walk forward, never back.
        while self.next + 1 < self.times.len() && self.times[self.next + 1] <= t + 1e-9 {
            self.next += 1;
        }
        match self.times.get(self.next) {
            Some(&tl) if tl <= t + 1e-9 && t - tl <= self.tolerance_s => self.flags[self.next],
            _ => MotionFlags::NONE,
        }
    }
}

impl Detector for OracleDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Oracle
    }
    fn step(&mut self, s: &ImuSample) -> Scores {
        Scores::from_flags(self.label_at(s.t))
    }
    fn reset(&mut self) {
        self.next = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn replays_labels_by_time_and_skips_missing_ones() {
        let z = MotionFlags {
            vel: true,
            ..MotionFlags::NONE
        };
        let mut o =
            OracleDetector::new(vec![0.0, 0.01, 0.02, 1.0], vec![z, MotionFlags::NONE, z, z]);
        let s = |t| ImuSample::new(t, Vector3::zeros(), Vector3::zeros());
        assert_eq!(o.step(&s(0.0)).0[0], 1.0);
        assert_eq!(o.step(&s(0.0105)).0[0], 0.0);
        assert_eq!(o.step(&s(0.02)).0[0], 1.0);
        // 0.5 s after the last label: nothing is known there.
        assert_eq!(o.step(&s(0.5)).0[0], 0.0);
        assert_eq!(o.step(&s(1.0)).0[0], 1.0);
    }
}
