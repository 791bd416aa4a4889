//! Inputs of the learned detector that do not depend on the IMU's grade, rate or mounting.
//!
//! The first detector read the six raw channels (means and log-spreads of 0.1 s blocks). Those
//! numbers are the IMU, not the motion: KITTI's OXTS spreads 0.01 m/s² at rest, WID's Xsens
//! DOT 0.8 m/s² and less when it drives off; a network trained on one never flags a stop on
//! the other. Here every input is either a ratio measured on the IMU at hand or a physical
//! quantity of the vehicle's motion, and none reads an axis:
//!
//! - **slow-to-noise ratios** log₁₀ R over the last 0.5, 1 and 2 s, for ω (the three axes
//!   summed), a (summed) and |a|: the statistic of the static test ([`crate::nav::still`]),
//!   near 0 at rest for white noise, above it for a slow motion, below it for a vibration
//!   faster than the blocks;
//! - **stationarity of the spread** over 1 and 2 s: how much the blocks' log-spread wanders,
//!   relative to what sampling alone makes it wander. An idling engine is a steady process,
//!   a road is not (WID's DOT shakes as much standing as driving, but not as steadily);
//! - **spreads relative to the vehicle's at-rest reference** ([`RestSignature`]: the first
//!   stop the static test finds in a session, or the state file's until then): ω, a, |a|
//!   block spreads over their at-rest values, and whether a reference is known;
//! - **physical motion**: |mean ω| with and without the at-rest gyro mean (the bias),
//!   the change of the mean specific force over the last 2 s, the specific force across the
//!   reference gravity direction (braking, cornering), and the spread of the block means over
//!   1 s (the body's motion at 1–5 Hz), also against its at-rest value.
//!
//! Blocks are 0.1 s of samples by time ([`BlockSplitter`]), so the recurrent step runs at
//! 10 Hz whatever the IMU's rate. Until a window holds enough blocks (after a reset or a gap)
//! its features read 0, the value of "nothing known".

use super::features::{Features, MAX_FEATURES};
use crate::nav::still::{Block, BlockSplitter, RestSignature, BLOCK_S};
use nalgebra::Vector3;

/// Number of inputs.
pub const INVARIANT_FEATURES: usize = 25;

/// The trailing windows, in blocks: 0.5, 1 and 2 s.
const SPANS: [usize; 3] = [5, 10, 20];

/// The longest window kept.
const RING: usize = 20;

const _: () = assert!(INVARIANT_FEATURES <= MAX_FEATURES);

/// Names of the inputs, in order (for model metadata and debugging).
pub const NAMES: [&str; INVARIANT_FEATURES] = [
    "ratio_gyro_0.5s",
    "ratio_gyro_1s",
    "ratio_gyro_2s",
    "ratio_acc_0.5s",
    "ratio_acc_1s",
    "ratio_acc_2s",
    "ratio_norm_0.5s",
    "ratio_norm_1s",
    "ratio_norm_2s",
    "steadiness_gyro_1s",
    "steadiness_gyro_2s",
    "steadiness_acc_1s",
    "steadiness_acc_2s",
    "rel_spread_gyro",
    "rel_spread_acc",
    "rel_spread_norm",
    "reference_known",
    "rate",
    "rate_minus_rest",
    "acc_change_2s",
    "acc_across_gravity",
    "slow_gyro_1s",
    "slow_acc_1s",
    "rel_slow_gyro_1s",
    "rel_slow_acc_1s",
];

/// The streaming front end: samples in, one feature vector per 0.1 s block out.
#[derive(Debug, Clone)]
pub struct InvariantFrontEnd {
    splitter: BlockSplitter,
    ring: [Block; RING],
    next: usize,
    len: usize,
    reference: Option<RestSignature>,
}

impl Default for InvariantFrontEnd {
    fn default() -> Self {
        Self::new()
    }
}

/// Sum over the three axes of channels `from..from + 3` of a block's variance.
fn trace(b: &Block, from: usize) -> f64 {
    b.var[from..from + 3].iter().sum()
}

fn log10_ratio(num: f64, den: f64) -> f64 {
    // 1e-9 relative floor: an exactly constant signal reads R = 1 (0 in log).
    let eps = 1e-24;
    ((num + eps) / (den + eps)).log10()
}

impl InvariantFrontEnd {
    pub fn new() -> Self {
        Self {
            splitter: BlockSplitter::new(),
            ring: [Block::default(); RING],
            next: 0,
            len: 0,
            reference: None,
        }
    }

    /// Forget the recent blocks (a new drive, a long gap); the reference is kept.
    pub fn reset(&mut self) {
        self.splitter.reset();
        self.len = 0;
        self.next = 0;
    }

    pub fn set_reference(&mut self, r: &RestSignature) {
        self.reference = Some(*r);
    }

    pub fn reference(&self) -> Option<&RestSignature> {
        self.reference.as_ref()
    }

    /// The last `k` blocks, oldest first (k ≤ len).
    fn last(&self, k: usize) -> impl Iterator<Item = &Block> + '_ {
        (0..k).map(move |i| &self.ring[(self.next + RING - k + i) % RING])
    }

    /// Add a sample; returns the features of the block it completes.
    pub fn push(&mut self, s: &crate::nav::imu::ImuSample) -> Option<Features> {
        let b = self.splitter.push(s)?;
        if b.fresh {
            self.len = 0;
            self.next = 0;
        }
        self.ring[self.next] = b;
        self.next = (self.next + 1) % RING;
        self.len = (self.len + 1).min(RING);
        Some(self.features(&b))
    }

    fn features(&self, b: &Block) -> Features {
        let mut f = [0f32; MAX_FEATURES];
        // Slow-to-noise ratios over each span (trace over axes: no axis is special).
        for (j, &span) in SPANS.iter().enumerate() {
            if self.len < 3 {
                continue;
            }
            let k = span.min(self.len);
            let (g, a, n) = self.ratios(k);
            f[j] = g as f32;
            f[3 + j] = a as f32;
            f[6 + j] = n as f32;
        }
        // Steadiness of the log-spread over 1 and 2 s.
        for (j, &span) in SPANS[1..].iter().enumerate() {
            if self.len < 5 {
                continue;
            }
            let k = span.min(self.len);
            f[9 + j] = self.steadiness(k, 0) as f32;
            f[11 + j] = self.steadiness(k, 3) as f32;
        }
        let gyro = b.gyro();
        let acc = b.acc();
        if let Some(r) = &self.reference {
            let rel = |v: f64, rest: f64| 0.5 * log10_ratio(v, rest * rest);
            f[13] = rel(trace(b, 0), r.gyro_spread()) as f32;
            f[14] = rel(trace(b, 3), r.acc_spread()) as f32;
            f[15] = rel(b.var[6], r.spread[6]) as f32;
            f[16] = 1.0;
        }
        let bias = self
            .reference
            .map_or(Vector3::zeros(), |r| Vector3::from(r.gyro_mean));
        f[17] = (gyro.norm() + 1e-4).log10() as f32;
        f[18] = ((gyro - bias).norm() + 1e-4).log10() as f32;
        // The mean specific force of the last 2 s, and its direction when no stop is known.
        let k = self.len.min(RING);
        let mean_acc = self.last(k).map(|x| x.acc()).sum::<Vector3<f64>>() / k.max(1) as f64;
        f[19] = ((acc - mean_acc).norm() + 1e-3).log10() as f32;
        let up = self
            .reference
            .map_or(mean_acc, |r| Vector3::from(r.acc_mean))
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::z);
        let across = acc - up * acc.dot(&up);
        f[20] = (across.norm() + 1e-3).log10() as f32;
        // The slow part of the motion over 1 s (block means), in physical units and against
        // the reference stop's: a moving car's body moves at 1–5 Hz by several mrad/s and
        // cm/s², whatever the IMU; at rest only the noise that the blocks did not average out
        // is left (WID's DOT: its loud idle is all above 10 Hz).
        if self.len >= 3 {
            let (g, a) = self.slow(SPANS[1].min(self.len));
            f[21] = (g + 1e-5).log10() as f32;
            f[22] = (a + 1e-4).log10() as f32;
            if let Some(r) = &self.reference {
                f[23] = (0.5 * log10_ratio(g * g, r.gyro_slow().powi(2))) as f32;
                f[24] = (0.5 * log10_ratio(a * a, r.acc_slow().powi(2))) as f32;
            }
        }
        f
    }

    /// Root of the summed variance of the block means over the last `k` blocks, for ω and a.
    fn slow(&self, k: usize) -> (f64, f64) {
        let kf = k as f64;
        let origin = self.last(k).next().map_or([0.0; 7], |b| b.mean);
        let mut mean = [0.0; 6];
        for b in self.last(k) {
            for c in 0..6 {
                mean[c] += (b.mean[c] - origin[c]) / kf;
            }
        }
        let mut var = [0.0; 6];
        for b in self.last(k) {
            for c in 0..6 {
                var[c] += (b.mean[c] - origin[c] - mean[c]).powi(2) / (kf - 1.0);
            }
        }
        (
            var[..3].iter().sum::<f64>().sqrt(),
            var[3..].iter().sum::<f64>().sqrt(),
        )
    }

    /// log₁₀ R for ω, a, |a| over the last `k` blocks (variance of the block means over the
    /// mean of var/n).
    fn ratios(&self, k: usize) -> (f64, f64, f64) {
        let kf = k as f64;
        let mut mean = [0.0; 7];
        let mut noise = [0.0; 7];
        let origin = self.last(k).next().map_or([0.0; 7], |b| b.mean);
        for b in self.last(k) {
            for c in 0..7 {
                mean[c] += (b.mean[c] - origin[c]) / kf;
                noise[c] += b.var[c] / f64::from(b.n) / kf;
            }
        }
        let mut slow = [0.0; 7];
        for b in self.last(k) {
            for c in 0..7 {
                slow[c] += (b.mean[c] - origin[c] - mean[c]).powi(2) / (kf - 1.0);
            }
        }
        let sum = |x: &[f64; 7], r: std::ops::Range<usize>| x[r].iter().sum::<f64>();
        (
            log10_ratio(sum(&slow, 0..3), sum(&noise, 0..3)),
            log10_ratio(sum(&slow, 3..6), sum(&noise, 3..6)),
            log10_ratio(slow[6], noise[6]),
        )
    }

    /// How much log₁₀ of the block spread (trace of channels `from..from+3`) varies over the
    /// last `k` blocks, relative to its sampling scatter: log₁₀(sd / sd_sampling). The
    /// sampling scatter of log₁₀ of a deviation estimated with d degrees of freedom is about
    /// 0.434 / √(2d); a sum over three axes of n-sample variances has d = 3(n − 1).
    fn steadiness(&self, k: usize, from: usize) -> f64 {
        let kf = k as f64;
        let logs = self.last(k).map(|b| 0.5 * (trace(b, from) + 1e-24).log10());
        let (mut s, mut s2, mut n_mean) = (0.0, 0.0, 0.0);
        for (l, b) in logs.zip(self.last(k)) {
            s += l;
            s2 += l * l;
            n_mean += f64::from(b.n) / kf;
        }
        let m = s / kf;
        let sd = ((s2 / kf - m * m).max(0.0) * kf / (kf - 1.0)).sqrt();
        let dof = 3.0 * (n_mean - 1.0).max(1.0);
        let sampling = std::f64::consts::LOG10_E / (2.0 * dof).sqrt();
        (sd / sampling + 1e-3).log10()
    }
}

/// The nominal block length, for callers that convert seconds to recurrent steps.
pub const STEP_S: f64 = BLOCK_S;

#[cfg(test)]
mod tests;
