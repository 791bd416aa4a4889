//! KITTI odometry t_rel, following the devkit (`evaluate_odometry.cpp`, Geiger et al. 2012) so
//! our numbers sit next to AI-IMU's and the KITTI leaderboard: poses at 10 Hz, a first frame
//! every 10 poses, segment lengths 100, 200, …, 800 m of ground-truth path, the translation of
//! the relative-pose error over each segment divided by the segment length, averaged over all
//! segments, in %.

use super::traj::{bracket, TrajPoint};
use crate::dataset::GtSample;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Devkit pose period: the KITTI cameras run at 10 Hz.
pub const POSE_PERIOD_S: f64 = 0.1;
/// Devkit `step_size`: a segment starts every 10 poses (every second).
pub const STEP_POSES: usize = 10;
/// Devkit `lengths`, m.
pub const SEGMENT_LENGTHS_M: [f64; 8] = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];

/// Mean relative translation error and the number of segments it averages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TRel {
    pub mean_pct: f64,
    pub n_segments: usize,
}

/// KITTI t_rel of `est` against `gt`; `None` when a ground-truth row used lacks attitude, or no
/// segment fits (a drive shorter than 100 m).
///
/// Both trajectories are resampled on a 0.1 s grid starting at the first ground-truth time
/// inside the estimate's span: positions linearly, attitudes by slerp. (The devkit reads poses
/// already at 10 Hz; our ground truth comes at 5–100 Hz, so we resample. Across a ground-truth
/// gap this interpolates the truth on a straight line.)
pub fn t_rel(est: &[TrajPoint], gt: &[GtSample]) -> Option<TRel> {
    let (e0, e1) = (est.first()?.t, est.last()?.t);
    let inside = |t: f64| t >= e0 && t <= e1;
    let t0 = gt.iter().map(|g| g.t).find(|&t| inside(t))?;
    let t1 = gt.iter().rev().map(|g| g.t).find(|&t| inside(t))?;
    // Grid times as t0 + k·dt (no accumulated rounding); the small slack keeps the last pose
    // when t1 − t0 is a whole number of periods.
    let n = ((t1 - t0) / POSE_PERIOD_S + 1e-9).floor() as usize + 1;
    let mut gt_poses = Vec::with_capacity(n);
    let mut est_poses = Vec::with_capacity(n);
    for k in 0..n {
        let t = t0 + k as f64 * POSE_PERIOD_S;
        let (i, j, w) = bracket(gt, |g| g.t, t)?;
        gt_poses.push(pose(gt[i].p, gt[i].q?, gt[j].p, gt[j].q?, w));
        let (i, j, w) = bracket(est, |e| e.t, t)?;
        est_poses.push(pose(est[i].p, est[i].q, est[j].p, est[j].q, w));
    }
    let errors = segment_errors(&gt_poses, &est_poses);
    (!errors.is_empty()).then(|| TRel {
        mean_pct: 100.0 * errors.iter().sum::<f64>() / errors.len() as f64,
        n_segments: errors.len(),
    })
}

/// Devkit `calcSequenceErrors`, translation part: one relative error per (first frame, length).
pub fn segment_errors(gt: &[Isometry3<f64>], est: &[Isometry3<f64>]) -> Vec<f64> {
    // Devkit `trajectoryDistances`: cumulative 3-D ground-truth path length.
    let mut dist = Vec::with_capacity(gt.len());
    let mut acc = 0.0;
    for (k, p) in gt.iter().enumerate() {
        if k > 0 {
            acc += (p.translation.vector - gt[k - 1].translation.vector).norm();
        }
        dist.push(acc);
    }
    let mut errors = Vec::new();
    for first in (0..gt.len().min(est.len())).step_by(STEP_POSES) {
        for len in SEGMENT_LENGTHS_M {
            // Devkit `lastFrameFromSegmentLength`: the first frame with dist > dist[first] + len
            // (strictly greater, as in the devkit); `dist` is non-decreasing, so bisect.
            let last = dist.partition_point(|&d| d <= dist[first] + len);
            if last >= gt.len().min(est.len()) {
                continue;
            }
            let delta_gt = gt[first].inverse() * gt[last];
            let delta_est = est[first].inverse() * est[last];
            // Devkit: pose_error = inv(delta_est) * delta_gt; its inverse has the same
            // translation norm.
            let error = delta_gt.inverse() * delta_est;
            errors.push(error.translation.vector.norm() / len);
        }
    }
    errors
}

/// The pose between (p0, q0) and (p1, q1) at weight `w`: lerp and slerp.
fn pose(
    p0: Vector3<f64>,
    q0: UnitQuaternion<f64>,
    p1: Vector3<f64>,
    q1: UnitQuaternion<f64>,
    w: f64,
) -> Isometry3<f64> {
    // try_slerp takes the shorter arc (it flips the sign of q1 when needed), so it can only
    // fail for (near-)identical rotations, where either end is the answer.
    let q = q0
        .try_slerp(&q1, w, 1e-12)
        .unwrap_or(if w < 0.5 { q0 } else { q1 });
    Isometry3::from_parts(Translation3::from(p0.lerp(&p1, w)), q)
}
