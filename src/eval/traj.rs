//! An estimated trajectory, and the interpolation every metric reads it through.

use nalgebra::{UnitQuaternion, Vector3};

/// One estimated pose: time (s), position (world ENU, m), attitude (body FLU -> world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajPoint {
    pub t: f64,
    pub p: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
}

/// Indices of the samples around `t` and the linear weight of the second; `None` outside the
/// span `[time(first), time(last)]` (binary search: `xs` must be time-ordered).
pub fn bracket<T>(xs: &[T], time: impl Fn(&T) -> f64, t: f64) -> Option<(usize, usize, f64)> {
    let (first, last) = (time(xs.first()?), time(xs.last()?));
    if !(t >= first && t <= last) {
        return None;
    }
    // First index whose time is > t; at least 1 because time(xs[0]) <= t.
    let i = xs.partition_point(|x| time(x) <= t);
    if i == xs.len() {
        return Some((i - 1, i - 1, 0.0));
    }
    let (t0, t1) = (time(&xs[i - 1]), time(&xs[i]));
    let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    Some((i - 1, i, w))
}

/// Estimated position at time `t`, linear between the two surrounding samples.
pub fn interp_position(est: &[TrajPoint], t: f64) -> Option<Vector3<f64>> {
    let (i, j, w) = bracket(est, |e| e.t, t)?;
    Some(est[i].p.lerp(&est[j].p, w))
}
