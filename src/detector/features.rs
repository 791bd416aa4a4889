//! Inputs of the learned detector: block statistics of the raw IMU.
//!
//! The recurrent part runs at a fraction of the IMU rate: every `subsample` samples (10 at
//! 100 Hz, i.e. 10 Hz) it reads the mean and the standard deviation of each of the six raw
//! channels over the block. The mean carries the attitude and the manoeuvre, the standard
//! deviation the vibration that tells a stopped car from a moving one (the suspension
//! rocking of paper Fig. 2 is a slow mean change, engine idle a high-frequency spread).
//! Subsampling makes training on a 2-core CPU possible (2-minute windows are 1200 recurrent
//! steps instead of 12000) and costs nothing in what a car's motion profiles need: stops and
//! turns last seconds.
//!
//! Optionally (`spread_blocks` > 0 in the model configuration) each step also reads the
//! standard deviation of each channel over the last `spread_blocks` blocks (fewer at the
//! start of a sequence). A quiet INS shows a stop over about half a second, not within one
//! 0.1 s block (see models/README.md); this hands the network that longer view directly
//! instead of leaving it to learn it from a handful of training stops.

use crate::nav::imu::ImuSample;
use std::collections::VecDeque;

/// Features of the base set: mean ω (3), mean a (3), ln(std ω + floor) (3),
/// ln(std a + floor) (3).
pub const BASE_FEATURES: usize = 12;

/// Features with the trailing spread: the base set, then ln(std + floor) of the six channels
/// over the last `spread_blocks` blocks.
pub const RAW_FEATURES: usize = 18;

/// Room for the largest input set (the invariant front end's 25).
pub const MAX_FEATURES: usize = 25;

/// Longest trailing spread a model may ask for: 600 blocks, one minute at 10 Hz.
pub const MAX_SPREAD_BLOCKS: usize = 600;

/// Number of features the network reads for a trailing-spread span of `spread_blocks`.
pub fn feature_count(spread_blocks: usize) -> usize {
    if spread_blocks > 0 {
        RAW_FEATURES
    } else {
        BASE_FEATURES
    }
}

/// Added to a standard deviation before its logarithm (rad/s or m/s²). The spread spans four
/// decades, from a quiet INS at rest (gyro 6e-4 rad/s, accelerometer 0.01 m/s²) to a car on
/// a rough road (0.05 rad/s, 1 m/s²): on a log scale a stop is as far from driving as driving is
/// from a pothole, which a linear scale normalised by the global spread hides.
pub const STD_FLOOR: f64 = 1e-5;

/// One block's features; entries past [`feature_count`] are 0.
pub type Features = [f32; MAX_FEATURES];

/// Running sums of the six channels over some samples.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: usize,
    sum: [f64; 6],
    sum2: [f64; 6],
}

impl Sums {
    /// Mean and standard deviation of channel `k`.
    fn mean_std(&self, k: usize) -> (f64, f64) {
        let n = self.n.max(1) as f64;
        let mean = self.sum[k] / n;
        (mean, (self.sum2[k] / n - mean * mean).max(0.0).sqrt())
    }
}

/// Accumulates one block of samples with running sums, and keeps the sums of the last
/// `spread_blocks` blocks for the trailing spread (allocated once, at construction).
#[derive(Debug, Clone)]
pub struct BlockAccumulator {
    size: usize,
    spread_blocks: usize,
    block: Sums,
    recent: VecDeque<Sums>,
}

impl BlockAccumulator {
    pub fn new(size: usize, spread_blocks: usize) -> Self {
        Self {
            size: size.max(1),
            spread_blocks,
            block: Sums::default(),
            recent: VecDeque::with_capacity(spread_blocks.min(MAX_SPREAD_BLOCKS)),
        }
    }

    pub fn reset(&mut self) {
        self.block = Sums::default();
        self.recent.clear();
    }

    /// Add a sample; returns the block's features when it completes.
    pub fn push(&mut self, s: &ImuSample) -> Option<Features> {
        let x = [s.gyro.x, s.gyro.y, s.gyro.z, s.acc.x, s.acc.y, s.acc.z];
        let b = &mut self.block;
        for ((sum, sum2), v) in b.sum.iter_mut().zip(b.sum2.iter_mut()).zip(x) {
            *sum += v;
            *sum2 += v * v;
        }
        b.n += 1;
        if b.n < self.size {
            return None;
        }
        let mut f = [0f32; MAX_FEATURES];
        for k in 0..6 {
            let (mean, std) = b.mean_std(k);
            f[k] = mean as f32;
            f[6 + k] = (std + STD_FLOOR).ln() as f32;
        }
        if self.spread_blocks > 0 {
            if self.recent.len() == self.spread_blocks {
                self.recent.pop_front();
            }
            self.recent.push_back(*b);
            // Summed afresh each block (a handful of blocks): no running difference to drift.
            let mut span = Sums::default();
            for r in &self.recent {
                span.n += r.n;
                for k in 0..6 {
                    span.sum[k] += r.sum[k];
                    span.sum2[k] += r.sum2[k];
                }
            }
            for k in 0..6 {
                f[BASE_FEATURES + k] = (span.mean_std(k).1 + STD_FLOOR).ln() as f32;
            }
        }
        self.block = Sums::default();
        Some(f)
    }
}

/// Per-feature normalisation (x − mean) / std, stored with the model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalisation {
    /// Mean and standard deviation of the first `count` features over `rows` (std floored
    /// at 1e-6).
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a Features>, count: usize) -> Self {
        let count = count.min(MAX_FEATURES);
        let mut n = 0f64;
        let mut sum = [0f64; MAX_FEATURES];
        let mut sum2 = [0f64; MAX_FEATURES];
        for r in rows {
            n += 1.0;
            for k in 0..count {
                sum[k] += r[k] as f64;
                sum2[k] += (r[k] as f64) * (r[k] as f64);
            }
        }
        let n = n.max(1.0);
        let mean: Vec<f32> = sum[..count].iter().map(|s| (s / n) as f32).collect();
        let std = (0..count)
            .map(|k| {
                ((sum2[k] / n - (sum[k] / n).powi(2))
                    .max(0.0)
                    .sqrt()
                    .max(1e-6)) as f32
            })
            .collect();
        Self { mean, std }
    }

    /// Normalise the features it was fitted on; the entries past them stay 0.
    pub fn apply(&self, f: &Features) -> Features {
        let mut out = [0f32; MAX_FEATURES];
        for (k, (m, s)) in self
            .mean
            .iter()
            .zip(&self.std)
            .enumerate()
            .take(MAX_FEATURES)
        {
            out[k] = (f[k] - m) / s;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn block_mean_and_std_of_known_samples() {
        let mut acc = BlockAccumulator::new(4, 0);
        let mut out = None;
        for (k, a) in [1.0, 3.0, 1.0, 3.0].into_iter().enumerate() {
            out = acc.push(&ImuSample::new(
                k as f64,
                Vector3::new(0.5, 0.0, 0.0),
                Vector3::new(0.0, 0.0, a),
            ));
            assert_eq!(out.is_some(), k == 3);
        }
        let f = out.expect("block complete");
        assert_eq!(f[0], 0.5);
        assert_eq!(f[5], 2.0);
        assert!((f[11] as f64 - (1.0 + STD_FLOOR).ln()).abs() < 1e-6);
        assert!((f[6] as f64 - STD_FLOOR.ln()).abs() < 1e-3);
    }

    #[test]
    fn trailing_spread_covers_the_last_blocks_and_restarts_on_reset() {
        // Blocks of 2 samples over 3 blocks: az = 0,0 | 2,2 | 4,4 | 6,6 ...
        let mut acc = BlockAccumulator::new(2, 3);
        let sample = |k: usize| {
            ImuSample::new(
                k as f64 * 0.01,
                Vector3::zeros(),
                Vector3::new(0.0, 0.0, (k / 2) as f64 * 2.0),
            )
        };
        let az: Vec<f64> = (0..10).map(|k| (k / 2) as f64 * 2.0).collect();
        let std_of = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        let mut blocks = Vec::new();
        for k in 0..10 {
            if let Some(f) = acc.push(&sample(k)) {
                blocks.push((k, f));
            }
        }
        assert_eq!(blocks.len(), 5);
        for (end, f) in &blocks {
            let from = (end + 1).saturating_sub(6);
            let want = (std_of(&az[from..=*end]) + STD_FLOOR).ln();
            assert!(
                (f[BASE_FEATURES + 5] as f64 - want).abs() < 1e-5,
                "block ending {end}: {} vs {want}",
                f[BASE_FEATURES + 5]
            );
            // Within a block az is constant: the block spread is at the floor.
            assert!((f[11] as f64 - STD_FLOOR.ln()).abs() < 1e-3);
        }
        // After a reset the span starts again from one block.
        acc.reset();
        acc.push(&sample(8));
        let f = acc.push(&sample(9)).expect("block complete");
        assert!((f[BASE_FEATURES + 5] as f64 - STD_FLOOR.ln()).abs() < 1e-3);
        // Without the option the extra entries stay 0.
        let mut plain = BlockAccumulator::new(2, 0);
        plain.push(&sample(0));
        let f = plain.push(&sample(1)).expect("block complete");
        assert!(f[BASE_FEATURES..].iter().all(|&v| v == 0.0));
    }
}
