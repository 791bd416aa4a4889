//! Trajectory error metrics of the paper (Sec. V-C) plus KITTI t_rel, one row per sequence.
//!
//! The estimate comes at IMU rate (100 Hz); ground truth may be sparser (WID: 5 Hz GNSS) and may
//! lack attitude. So every metric is computed at the ground-truth times, with the estimate
//! linearly interpolated there: no ground-truth value is ever made up, except for t_rel, whose
//! devkit needs a 10 Hz pose grid (see [`super::kitti`]).

use super::frame::{truth_for, TRelFrame};
use super::kitti;
use super::traj::{interp_position, TrajPoint};
use crate::dataset::GtSample;
use nalgebra::{Rotation2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// The error figures of one sequence (or of several, see [`aggregate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Time from the first to the last matched ground-truth row, s.
    pub duration_s: f64,
    /// 3-D ground-truth path length over the matched rows, m.
    pub distance_m: f64,
    /// Mean planar (x, y) distance to ground truth, m (paper Sec. V-C "m-ATE").
    pub m_ate_m: f64,
    /// m-ATE after a planar rigid fit of the estimate onto ground truth, m.
    pub aligned_m_ate_m: f64,
    /// 3-D distance at the last matched ground-truth row, unaligned, m.
    pub final_error_m: f64,
    /// KITTI devkit mean relative translation error, %; `None` without ground-truth attitude or
    /// when the drive is too short for a 100 m segment.
    pub t_rel_pct: Option<f64>,
    /// Ground-truth rows inside the estimate's time span (the weight of m-ATE in [`aggregate`]).
    pub n_matched: usize,
    /// KITTI segments behind `t_rel_pct` (its weight in [`aggregate`]).
    pub n_segments: usize,
}

/// One ground-truth row with the estimate interpolated at its time.
struct Match {
    t: f64,
    gt: Vector3<f64>,
    est: Vector3<f64>,
}

/// Evaluate an estimate against ground truth; `None` when fewer than 2 ground-truth rows fall
/// inside the estimate's time span.
///
/// Preconditions: `est` times strictly increasing, `gt` time-ordered. Ground-truth rows with a
/// non-finite time or position are skipped.
///
/// - m-ATE: mean planar error, as the paper defines it ("averages the planar translation error").
/// - aligned m-ATE: the paper does not say which alignment it uses; we follow its planar m-ATE
///   and fit a 2-D rotation + translation (no scale) by closed-form least squares over all
///   matched points ([`fit_se2`]), then take the mean planar error.
/// - final error: "the final distance between the un-aligned estimates and the ground truth",
///   3-D, at the last matched row.
/// - t_rel: the KITTI devkit's, comparing the attitudes `frame` names ([`super::frame`]):
///   `est` carries the vehicle's attitude, or the IMU's for [`TRelFrame::Imu`].
pub fn evaluate(est: &[TrajPoint], gt: &[GtSample], frame: TRelFrame) -> Option<Metrics> {
    let gt: Vec<GtSample> = gt
        .iter()
        .filter(|g| g.t.is_finite() && g.p.iter().all(|x| x.is_finite()))
        .copied()
        .collect();
    let matched: Vec<Match> = gt
        .iter()
        .filter_map(|g| {
            Some(Match {
                t: g.t,
                gt: g.p,
                est: interp_position(est, g.t)?,
            })
        })
        .collect();
    let (first, last) = match matched.as_slice() {
        [first, .., last] => (first, last),
        _ => return None,
    };
    let n = matched.len() as f64;
    let planar = |m: &Match| (m.est.xy() - m.gt.xy()).norm();
    let m_ate_m = matched.iter().map(planar).sum::<f64>() / n;

    let est_xy: Vec<Vector2<f64>> = matched.iter().map(|m| m.est.xy()).collect();
    let gt_xy: Vec<Vector2<f64>> = matched.iter().map(|m| m.gt.xy()).collect();
    let (rot, trans) = fit_se2(&est_xy, &gt_xy);
    let aligned_m_ate_m = est_xy
        .iter()
        .zip(&gt_xy)
        .map(|(a, b)| (rot * a + trans - b).norm())
        .sum::<f64>()
        / n;

    let distance_m = matched.windows(2).map(|w| (w[1].gt - w[0].gt).norm()).sum();
    let t_rel = kitti::t_rel(est, &truth_for(&gt, frame));
    Some(Metrics {
        duration_s: last.t - first.t,
        distance_m,
        m_ate_m,
        aligned_m_ate_m,
        final_error_m: (last.est - last.gt).norm(),
        t_rel_pct: t_rel.map(|r| r.mean_pct),
        n_matched: matched.len(),
        n_segments: t_rel.map_or(0, |r| r.n_segments),
    })
}

/// The "all sequences together" row (the last line of the paper's Table I): m-ATE and aligned
/// m-ATE are means over all matched points of all sequences (each sequence aligned on its own),
/// i.e. weighted by `n_matched`; t_rel is the mean over all segments, as the devkit's overall
/// figure, i.e. weighted by `n_segments`; the final error is the plain mean of the per-sequence
/// final errors (a concatenation has no single "final" point); duration, distance and counts
/// are sums. `None` for an empty slice.
pub fn aggregate(per_seq: &[Metrics]) -> Option<Metrics> {
    if per_seq.is_empty() {
        return None;
    }
    let n_matched: usize = per_seq.iter().map(|m| m.n_matched).sum();
    let n_segments: usize = per_seq.iter().map(|m| m.n_segments).sum();
    let by_points = |f: fn(&Metrics) -> f64| {
        per_seq
            .iter()
            .map(|m| f(m) * m.n_matched as f64)
            .sum::<f64>()
            / n_matched as f64
    };
    let t_rel_sum: f64 = per_seq
        .iter()
        .filter_map(|m| m.t_rel_pct.map(|t| t * m.n_segments as f64))
        .sum();
    Some(Metrics {
        duration_s: per_seq.iter().map(|m| m.duration_s).sum(),
        distance_m: per_seq.iter().map(|m| m.distance_m).sum(),
        m_ate_m: by_points(|m| m.m_ate_m),
        aligned_m_ate_m: by_points(|m| m.aligned_m_ate_m),
        final_error_m: per_seq.iter().map(|m| m.final_error_m).sum::<f64>() / per_seq.len() as f64,
        t_rel_pct: (n_segments > 0).then(|| t_rel_sum / n_segments as f64),
        n_matched,
        n_segments,
    })
}

/// Closed-form least-squares rigid 2-D fit (Umeyama 1991 without scale): the rotation R and
/// translation t minimising Σ |R a_i + t − b_i|². With centred points, the optimal angle is
/// atan2(Σ a × b, Σ a · b), which needs no SVD in 2-D.
pub fn fit_se2(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> (Rotation2<f64>, Vector2<f64>) {
    debug_assert_eq!(a.len(), b.len());
    let n = a.len().max(1) as f64;
    let ca = a.iter().sum::<Vector2<f64>>() / n;
    let cb = b.iter().sum::<Vector2<f64>>() / n;
    let (mut cross, mut dot) = (0.0, 0.0);
    for (ai, bi) in a.iter().zip(b) {
        let (u, v) = (ai - ca, bi - cb);
        cross += u.x * v.y - u.y * v.x;
        dot += u.dot(&v);
    }
    let rot = Rotation2::new(cross.atan2(dot));
    (rot, cb - rot * ca)
}

#[cfg(test)]
#[path = "metrics_tests.rs"]
mod tests;
