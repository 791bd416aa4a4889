//! Ground-truth motion-profile labels z_n (paper Sec. V-B), one per IMU sample: the training
//! targets of the detector, the oracle detector, and the stops used for initialisation.
//!
//! From the truth we take the world velocity v (the gt column, or central differences of
//! positions where it is NaN) and the body angular rate ω_{k+½} = log(R_kᵀ R_{k+1}) / dt. Both
//! are smoothed by a centred moving average over `smooth_s` seconds, computed as the exact mean
//! of the piecewise-linear signal over `[t − smooth_s/2, t + smooth_s/2]` (clipped to the truth's
//! span). Working in time rather than in rows keeps the window right across gaps and for
//! irregular truth (WID's rows are sparse while stopped), and the smoothed values are evaluated
//! directly at each IMU time, which is the interpolation. Then, as in the paper:
//! z^VEL if |v| < `vel_speed`, z^ANG if |ω| < `ang_rate`, z^LAT / z^UP if the body-frame lateral
//! / vertical velocity (y, z of Rᵀv, R interpolated at the IMU time) is below `lat_speed` /
//! `up_speed`.
//!
//! The paper's 0.01 m/s assumes truth that is still when the car is (KAIST's differentiated
//! poses). Other truth is not, so [`LabelConfig::for_sequence`] picks per source:
//! - [`LabelConfig::ins`] (KITTI OXTS, comma): the INS velocity of a car at rest wanders at
//!   0.005–0.08 m/s (KITTI drive 0009's final stop: median 0.015 m/s, never below 0.01), so the
//!   paper threshold finds almost no stop. We use 0.05 m/s, the stop definition of the data
//!   README, with a 0.1 s window (10 rows at 100 Hz: removes packet jitter, moves a stop's edges
//!   by < 0.05 s).
//! - [`LabelConfig::gnss`] (WID, 5 Hz GNSS positions, no attitude): the speed from differenced
//!   1 cm-quantised positions reads 0.01–0.1 m/s at rest, with glitches of 0.1–0.7 m that come
//!   back within a second, and the vertical channel is 2–3x noisier. We use the horizontal speed,
//!   0.05 m/s, and a 2 s window: the mean velocity over a window is the net displacement over
//!   it, so an out-and-back glitch inside the window cancels, and one of d metres straddling an
//!   edge adds at most d/4 m/s (glitches below 0.2 m never break a stop). Checked against the
//!   IMU (all 0.5 s means of ax, ay, ω_z constant to a few 0.01 m/s² and < 0.002 rad/s over
//!   each labelled stop), this finds the stops that the README's raw 0.05 m/s rule splits or
//!   misses; it shortens each stop by about 0.5 s at either end.
//!
//! z^LAT / z^UP inherit the truth's attitude-vs-velocity consistency: KITTI's OXTS velocity
//! points ~0.4–0.5° above body x (0.2 m/s "up" at 25 m/s, so z^UP is often false at speed), and
//! drive 0093 (AI-IMU's "fake" list) is ~23° off, which makes its lat/up labels meaningless.
//!
//! Without attitude truth (WID), z^ANG is unknown: flag false, `available.ang` false. z^LAT and
//! z^UP are also unknown; we set them true wherever the truth covers the sample (the
//! non-holonomic car assumption, which AI-IMU applies at every sample) and report
//! `available.lat/up = false`, so a trainer can mask them. IMU samples outside the truth's span,
//! or inside a truth gap longer than `max_gap_s`, get [`MotionFlags::NONE`].

use super::{GtSample, Sequence};
use crate::nav::imu::MotionFlags;
use nalgebra::{UnitQuaternion, Vector3};

/// Thresholds and smoothing of the ground-truth labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelConfig {
    /// z^VEL threshold on the smoothed speed, m/s (paper: 0.01).
    pub vel_speed: f64,
    /// z^ANG threshold on the smoothed angular rate, rad/s (paper: 0.005).
    pub ang_rate: f64,
    /// z^LAT threshold on |body y velocity|, m/s (paper: 0.1).
    pub lat_speed: f64,
    /// z^UP threshold on |body z velocity|, m/s (paper: 0.1).
    pub up_speed: f64,
    /// Width of the centred moving average, s (0: plain linear interpolation).
    pub smooth_s: f64,
    /// z^VEL from the horizontal speed only (for GNSS truth, whose height is noisier).
    pub horizontal_speed: bool,
    /// IMU samples inside a truth gap longer than this, s, get no label.
    pub max_gap_s: f64,
}

impl Default for LabelConfig {
    /// The paper's thresholds (Sec. V-B) with a 0.1 s window: for truth that is still when the
    /// vehicle is (KAIST poses, the simulator).
    fn default() -> Self {
        Self {
            vel_speed: 0.01,
            ang_rate: 0.005,
            lat_speed: 0.1,
            up_speed: 0.1,
            smooth_s: 0.1,
            horizontal_speed: false,
            max_gap_s: 3.0,
        }
    }
}

impl LabelConfig {
    /// GNSS/INS velocity truth (KITTI OXTS, comma2k19): z^VEL below 0.05 m/s.
    pub fn ins() -> Self {
        Self {
            vel_speed: 0.05,
            ..Self::default()
        }
    }

    /// Sparse GNSS position truth without attitude (WID): horizontal speed below 0.05 m/s,
    /// averaged over 2 s.
    pub fn gnss() -> Self {
        Self {
            vel_speed: 0.05,
            smooth_s: 2.0,
            horizontal_speed: true,
            ..Self::default()
        }
    }

    /// The configuration that suits the truth of `seq` (see the module doc): [`Self::gnss`]
    /// when it has no attitude, [`Self::ins`] for the `kitti` and `comma2k19` sources, the
    /// paper's [`Self::default`] otherwise.
    pub fn for_sequence(seq: &Sequence) -> Self {
        if !has_attitude(&seq.gt) {
            Self::gnss()
        } else if matches!(seq.source.as_str(), "kitti" | "comma2k19") {
            Self::ins()
        } else {
            Self::default()
        }
    }
}

/// Labels of a sequence, one per IMU sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// z_n at each `seq.imu` sample.
    pub flags: Vec<MotionFlags>,
    /// Which profiles the truth supports; the others are assumptions (lat, up) or false (ang).
    pub available: MotionFlags,
}

impl AsRef<[MotionFlags]> for Labels {
    fn as_ref(&self) -> &[MotionFlags] {
        &self.flags
    }
}

/// Ground-truth labels z_n of `seq` at its IMU times.
pub fn ground_truth_labels(seq: &Sequence, cfg: &LabelConfig) -> Labels {
    let gt = &seq.gt;
    let attitude = has_attitude(gt);
    let available = MotionFlags {
        vel: gt.len() >= 2,
        ang: attitude,
        lat: attitude,
        up: attitude,
    };
    if gt.len() < 2 {
        return Labels {
            flags: vec![MotionFlags::NONE; seq.imu.len()],
            available,
        };
    }
    let times: Vec<f64> = gt.iter().map(|g| g.t).collect();
    let velocity = Track::new(times.clone(), world_velocities(gt));
    let rate = attitude.then(|| body_rates(gt));
    let half = 0.5 * cfg.smooth_s.max(0.0);

    let flags = seq
        .imu
        .iter()
        .map(|s| {
            let k = segment(&times, s.t);
            let covered = s.t >= times[0]
                && s.t <= times[times.len() - 1]
                && times[k + 1] - times[k] <= cfg.max_gap_s;
            if !covered {
                return MotionFlags::NONE;
            }
            let v = velocity.mean(s.t, half);
            let speed = if cfg.horizontal_speed {
                v.xy().norm()
            } else {
                v.norm()
            };
            let mut z = MotionFlags {
                vel: speed < cfg.vel_speed,
                ang: false,
                lat: true,
                up: true,
            };
            if let Some(rate) = &rate {
                z.ang = rate.mean(s.t, half).norm() < cfg.ang_rate;
                let body = attitude_at(gt, k, s.t).inverse_transform_vector(&v);
                z.lat = body.y.abs() < cfg.lat_speed;
                z.up = body.z.abs() < cfg.up_speed;
            }
            z
        })
        .collect();
    Labels { flags, available }
}

/// Which IMU samples of `seq` the truth covers, i.e. get a real label from
/// [`ground_truth_labels`] with the same `cfg`: inside the truth's span and not inside a truth
/// gap longer than `cfg.max_gap_s`. The other samples carry [`MotionFlags::NONE`], which there
/// means "unknown", not "every profile false", so scoring must skip them (a covered sample can
/// be NONE too: moving, turning, slipping and climbing at once).
pub fn labelled(seq: &Sequence, cfg: &LabelConfig) -> Vec<bool> {
    let times: Vec<f64> = seq.gt.iter().map(|g| g.t).collect();
    if times.len() < 2 {
        return vec![false; seq.imu.len()];
    }
    let (first, last) = (times[0], times[times.len() - 1]);
    seq.imu
        .iter()
        .map(|s| {
            let k = segment(&times, s.t);
            s.t >= first && s.t <= last && times[k + 1] - times[k] <= cfg.max_gap_s
        })
        .collect()
}

/// Index ranges `[start, end)` of the z^VEL runs in `flags` (labels or detector output).
pub fn stops(flags: impl AsRef<[MotionFlags]>) -> Vec<(usize, usize)> {
    let flags = flags.as_ref();
    let mut runs = Vec::new();
    let mut start = None;
    for (i, z) in flags.iter().enumerate() {
        match (z.vel, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                runs.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        runs.push((s, flags.len()));
    }
    runs
}

/// The z^VEL runs lasting at least `min_s` seconds (first to last sample), e.g. the ≥ 1 s stops
/// the paper starts its sequences with. `flags` must be aligned with `seq.imu`.
pub fn long_stops(
    seq: &Sequence,
    flags: impl AsRef<[MotionFlags]>,
    min_s: f64,
) -> Vec<(usize, usize)> {
    stops(flags)
        .into_iter()
        .filter(|&(a, b)| seq.imu[b - 1].t - seq.imu[a].t >= min_s)
        .collect()
}

fn has_attitude(gt: &[GtSample]) -> bool {
    !gt.is_empty() && gt.iter().all(|g| g.q.is_some())
}

/// Index k of the truth interval `[t_k, t_{k+1}]` holding `t`, clamped to the first / last one.
/// Needs at least two times.
fn segment(times: &[f64], t: f64) -> usize {
    times
        .partition_point(|&x| x <= t)
        .saturating_sub(1)
        .min(times.len() - 2)
}

/// World velocity per truth row: the gt value where finite, else the central difference of
/// positions (one-sided at the ends).
fn world_velocities(gt: &[GtSample]) -> Vec<Vector3<f64>> {
    let n = gt.len();
    (0..n)
        .map(|k| {
            if gt[k].v.iter().all(|x| x.is_finite()) {
                return gt[k].v;
            }
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            (gt[b].p - gt[a].p) / (gt[b].t - gt[a].t)
        })
        .collect()
}

/// Body angular rate ω_{k+½} = log(R_kᵀ R_{k+1}) / dt, placed at the middle of each interval.
/// Needs attitude on every row.
fn body_rates(gt: &[GtSample]) -> Track {
    let (times, rates) = gt
        .windows(2)
        .filter_map(|w| {
            let (qa, qb) = (w[0].q?, w[1].q?);
            let dt = w[1].t - w[0].t;
            Some((
                0.5 * (w[0].t + w[1].t),
                (qa.inverse() * qb).scaled_axis() / dt,
            ))
        })
        .unzip();
    Track::new(times, rates)
}

/// Attitude at `t` inside truth interval k: normalised linear interpolation (steps are small).
fn attitude_at(gt: &[GtSample], k: usize, t: f64) -> UnitQuaternion<f64> {
    let (Some(qa), Some(qb)) = (gt[k].q, gt[k + 1].q) else {
        return UnitQuaternion::identity();
    };
    let dt = gt[k + 1].t - gt[k].t;
    let s = ((t - gt[k].t) / dt).clamp(0.0, 1.0);
    let (a, mut b) = (qa.into_inner(), qb.into_inner());
    if a.coords.dot(&b.coords) < 0.0 {
        b = -b;
    }
    UnitQuaternion::new_normalize(a * (1.0 - s) + b * s)
}

/// A piecewise-linear vector signal with its running integral, for exact window means.
struct Track {
    t: Vec<f64>,
    x: Vec<Vector3<f64>>,
    /// ∫ x from t[0] to t[k].
    integral: Vec<Vector3<f64>>,
}

impl Track {
    fn new(t: Vec<f64>, x: Vec<Vector3<f64>>) -> Self {
        let mut integral = Vec::with_capacity(x.len());
        let mut acc = Vector3::zeros();
        for k in 0..x.len() {
            if k > 0 {
                acc += 0.5 * (x[k] + x[k - 1]) * (t[k] - t[k - 1]);
            }
            integral.push(acc);
        }
        Self { t, x, integral }
    }

    /// Linear interpolation at `t` (clamped to the span).
    fn value(&self, t: f64) -> Vector3<f64> {
        match self.x.len() {
            0 => Vector3::zeros(),
            1 => self.x[0],
            _ => {
                let k = segment(&self.t, t);
                let s = ((t - self.t[k]) / (self.t[k + 1] - self.t[k])).clamp(0.0, 1.0);
                self.x[k] * (1.0 - s) + self.x[k + 1] * s
            }
        }
    }

    /// ∫ x from t[0] to `t` (clamped to the span).
    fn integral_to(&self, t: f64) -> Vector3<f64> {
        if self.x.len() < 2 {
            return Vector3::zeros();
        }
        let t = t.clamp(self.t[0], self.t[self.t.len() - 1]);
        let k = segment(&self.t, t);
        let tau = t - self.t[k];
        let slope = (self.x[k + 1] - self.x[k]) / (self.t[k + 1] - self.t[k]);
        self.integral[k] + self.x[k] * tau + slope * (0.5 * tau * tau)
    }

    /// Mean of x over `[t − half, t + half]` clipped to the span; the value at `t` when the
    /// window is (nearly) empty.
    fn mean(&self, t: f64, half: f64) -> Vector3<f64> {
        let (Some(&first), Some(&last)) = (self.t.first(), self.t.last()) else {
            return Vector3::zeros();
        };
        let (lo, hi) = ((t - half).max(first), (t + half).min(last));
        if hi - lo < 1e-9 {
            return self.value(t);
        }
        (self.integral_to(hi) - self.integral_to(lo)) / (hi - lo)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Rejections;
    use crate::nav::imu::ImuSample;
    use std::path::PathBuf;

    fn imu_at(times: impl Iterator<Item = f64>) -> Vec<ImuSample> {
        times
            .map(|t| ImuSample::new(t, Vector3::zeros(), Vector3::new(0.0, 0.0, 9.8)))
            .collect()
    }

    fn sequence(gt: Vec<GtSample>, imu: Vec<ImuSample>) -> Sequence {
        let (name, source, dir) = (String::new(), String::new(), PathBuf::new());
        Sequence {
            name,
            source,
            dir,
            imu,
            gt,
            rejected: Rejections::default(),
        }
    }

    /// 100 Hz truth of a car heading north-east (yaw 45°) at speed `speed(t)` with yaw rate
    /// `yaw_rate(t)`, plus `side` m/s of body-left slip.
    fn drive(
        duration: f64,
        speed: impl Fn(f64) -> f64,
        yaw_rate: impl Fn(f64) -> f64,
        side: f64,
    ) -> Vec<GtSample> {
        let n = (duration * 100.0) as usize + 1;
        let mut yaw = std::f64::consts::FRAC_PI_4;
        let mut p = Vector3::zeros();
        let mut out = Vec::with_capacity(n);
        for k in 0..n {
            let t = k as f64 * 0.01;
            let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            let v = q * Vector3::new(speed(t), side, 0.0);
            out.push(GtSample {
                t,
                p,
                q: Some(q),
                v,
            });
            yaw += yaw_rate(t) * 0.01;
            p += v * 0.01;
        }
        out
    }

    #[test]
    fn stop_turn_and_slip_are_labelled() {
        // 0-2 s stopped, 2-4 s driving straight at 5 m/s, 4-6 s turning at 0.2 rad/s.
        let gt = drive(
            6.0,
            |t| if t < 2.0 { 0.0 } else { 5.0 },
            |t| if t < 4.0 { 0.0 } else { 0.2 },
            0.0,
        );
        let seq = sequence(gt, imu_at((0..600).map(|k| k as f64 * 0.01 + 0.005)));
        let labels = ground_truth_labels(&seq, &LabelConfig::default());
        assert_eq!(
            labels.available,
            MotionFlags {
                vel: true,
                ang: true,
                lat: true,
                up: true
            }
        );
        let at = |t: f64| labels.flags[(t * 100.0) as usize];
        assert_eq!(
            at(1.0),
            MotionFlags {
                vel: true,
                ang: true,
                lat: true,
                up: true
            }
        );
        assert_eq!(
            at(3.0),
            MotionFlags {
                vel: false,
                ang: true,
                lat: true,
                up: true
            }
        );
        assert_eq!(
            at(5.0),
            MotionFlags {
                vel: false,
                ang: false,
                lat: true,
                up: true
            }
        );
        let runs = stops(&labels);
        assert_eq!(runs.len(), 1);
        assert_eq!(runs[0].0, 0);
        assert!((seq.imu[runs[0].1].t - 2.0).abs() < 0.06, "{:?}", runs);

        let slipping = drive(3.0, |_| 5.0, |_| 0.0, 0.3);
        let seq = sequence(slipping, imu_at((0..300).map(|k| k as f64 * 0.01)));
        let labels = ground_truth_labels(&seq, &LabelConfig::default());
        assert!(labels
            .flags
            .iter()
            .all(|z| !z.lat && z.up && z.ang && !z.vel));
    }

    #[test]
    fn outside_span_and_in_long_gaps_no_label() {
        let mut gt = drive(10.0, |_| 0.0, |_| 0.0, 0.0);
        gt.retain(|g| g.t <= 2.0 || g.t >= 7.0); // a 5 s hole
        let seq = sequence(gt, imu_at([-1.0, 1.0, 4.0, 8.0, 11.0].into_iter()));
        let labels = ground_truth_labels(&seq, &LabelConfig::default());
        let vel: Vec<bool> = labels.flags.iter().map(|z| z.vel).collect();
        assert_eq!(vel, [false, true, false, true, false]);
        assert_eq!(labels.flags[2], MotionFlags::NONE);
        assert_eq!(labels.flags[4], MotionFlags::NONE);
    }

    #[test]
    fn without_attitude_lat_up_assumed_ang_unknown() {
        let mut gt = drive(4.0, |t| if t < 2.0 { 0.0 } else { 3.0 }, |_| 0.0, 0.0);
        gt.iter_mut().for_each(|g| {
            g.q = None;
            g.v = Vector3::repeat(f64::NAN); // velocity from positions
        });
        let seq = sequence(gt, imu_at((0..400).map(|k| k as f64 * 0.01)));
        let labels = ground_truth_labels(&seq, &LabelConfig::default());
        assert_eq!(
            labels.available,
            MotionFlags {
                vel: true,
                ang: false,
                lat: false,
                up: false
            }
        );
        assert_eq!(
            labels.flags[100],
            MotionFlags {
                vel: true,
                ang: false,
                lat: true,
                up: true
            }
        );
        assert_eq!(
            labels.flags[300],
            MotionFlags {
                vel: false,
                ang: false,
                lat: true,
                up: true
            }
        );
    }

    #[test]
    fn window_mean_cancels_an_out_and_back_glitch() {
        // A parked car whose 5 Hz GNSS position jumps 0.15 m east for one update.
        let gt: Vec<GtSample> = (0..50)
            .map(|k| {
                let x = if k == 25 { 0.15 } else { 0.0 };
                let v = Vector3::repeat(f64::NAN);
                GtSample {
                    t: k as f64 * 0.2,
                    p: Vector3::new(x, 0.0, 0.0),
                    q: None,
                    v,
                }
            })
            .collect();
        let seq = sequence(gt, imu_at((0..98).map(|k| k as f64 * 0.1)));
        let raw = ground_truth_labels(
            &seq,
            &LabelConfig {
                smooth_s: 0.0,
                ..LabelConfig::gnss()
            },
        );
        assert!(stops(&raw).len() > 1, "the glitch splits the raw labels");
        let smoothed = ground_truth_labels(&seq, &LabelConfig::gnss());
        assert_eq!(stops(&smoothed), vec![(0, 98)]);
    }

    #[test]
    fn track_mean_is_exact_for_linear_signals() {
        let t = vec![0.0, 1.0, 3.0];
        let x = t.iter().map(|&s| Vector3::new(2.0 * s, 1.0, -s)).collect();
        let track = Track::new(t, x);
        let m = track.mean(1.5, 0.5);
        assert!((m - Vector3::new(3.0, 1.0, -1.5)).norm() < 1e-12);
        // Clipped at the start: mean over [0, 0.5].
        assert!((track.mean(0.0, 0.5) - Vector3::new(0.5, 1.0, -0.25)).norm() < 1e-12);
        assert_eq!(track.mean(2.0, 0.0), Vector3::new(4.0, 1.0, -2.0));
    }

    #[test]
    fn config_follows_the_truth() {
        let mut seq = sequence(drive(1.0, |_| 0.0, |_| 0.0, 0.0), Vec::new());
        assert_eq!(LabelConfig::for_sequence(&seq), LabelConfig::default());
        seq.source = "kitti".into();
        assert_eq!(LabelConfig::for_sequence(&seq), LabelConfig::ins());
        seq.gt[3].q = None;
        assert_eq!(LabelConfig::for_sequence(&seq), LabelConfig::gnss());
    }

    #[test]
    fn stops_runs_and_durations() {
        let z = |v| MotionFlags {
            vel: v,
            ..MotionFlags::NONE
        };
        let flags: Vec<MotionFlags> = [1, 1, 0, 0, 1, 0, 1, 1, 1]
            .iter()
            .map(|&b| z(b == 1))
            .collect();
        assert_eq!(stops(&flags), vec![(0, 2), (4, 5), (6, 9)]);
        assert!(stops(&[] as &[MotionFlags]).is_empty());
        let seq = sequence(Vec::new(), imu_at((0..9).map(|k| k as f64 * 0.5)));
        assert_eq!(long_stops(&seq, &flags, 1.0), vec![(6, 9)]);
    }

    #[test]
    fn labelled_marks_exactly_the_covered_samples() {
        // WID-like truth (no attitude): covered samples have lat = up = true, so NONE there
        // means "not covered", and `labelled` must say the same.
        let mut gt = drive(10.0, |t| if t < 5.0 { 0.0 } else { 2.0 }, |_| 0.0, 0.0);
        gt.retain(|g| g.t <= 2.0 || g.t >= 7.0);
        gt.iter_mut().for_each(|g| g.q = None);
        let seq = sequence(gt, imu_at((0..130).map(|k| k as f64 * 0.1 - 1.0)));
        let cfg = LabelConfig::default();
        let labels = ground_truth_labels(&seq, &cfg);
        let mask = labelled(&seq, &cfg);
        let expected: Vec<bool> = labels
            .flags
            .iter()
            .map(|z| *z != MotionFlags::NONE)
            .collect();
        assert_eq!(mask, expected);
        assert!(mask.iter().any(|&m| m) && mask.iter().any(|&m| !m));
        let empty = sequence(Vec::new(), imu_at((0..3).map(|k| k as f64)));
        assert_eq!(labelled(&empty, &cfg), vec![false; 3]);
    }

    /// Per-sequence stop counts on the shared data, printed for the record (run with
    /// `--nocapture`): KITTI must match `info.json` within ±1.
    #[test]
    fn shared_data_stops() {
        let Some(root) = crate::dataset::shared::dir("", "") else {
            return;
        };
        for source in ["kitti", "wid", "comma2k19"] {
            let Ok(entries) = std::fs::read_dir(root.join(source)) else {
                continue;
            };
            let mut dirs: Vec<_> = entries.flatten().map(|e| e.path()).collect();
            dirs.sort();
            for dir in dirs {
                let seq = crate::dataset::load(&dir).unwrap_or_else(|e| panic!("{e}"));
                let cfg = LabelConfig::for_sequence(&seq);
                let labels = ground_truth_labels(&seq, &cfg);
                assert_eq!(labels.flags.len(), seq.imu.len());
                let ours = long_stops(&seq, &labels, 1.0);
                let info = std::fs::read_to_string(dir.join("info.json")).expect("info.json");
                let info: serde_json::Value = serde_json::from_str(&info).expect("json");
                let expected = info["stops"].as_u64().expect("stops") as usize;
                let n = labels.flags.len() as f64;
                let frac = |f: fn(&MotionFlags) -> bool| {
                    labels.flags.iter().filter(|z| f(z)).count() as f64 / n
                };
                let spans: Vec<String> = ours
                    .iter()
                    .map(|&(a, b)| format!("{:.2}-{:.2}", seq.imu[a].t, seq.imu[b - 1].t))
                    .collect();
                println!(
                    "{source}/{}: stops {} (info {expected}) vel {:.3} ang {:.3} lat {:.3} \
                     up {:.3} none {:.3} [{}]",
                    seq.name,
                    ours.len(),
                    frac(|z| z.vel),
                    frac(|z| z.ang),
                    frac(|z| z.lat),
                    frac(|z| z.up),
                    frac(|z| *z == MotionFlags::NONE),
                    spans.join(", ")
                );
                if source == "kitti" {
                    assert!(ours.len().abs_diff(expected) <= 1, "{}", seq.name);
                }
            }
        }
    }
}
