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

use crate::nav::imu::ImuSample;

/// Features per block: mean ω (3), mean a (3), ln(std ω + floor) (3), ln(std a + floor) (3).
pub const N_FEATURES: usize = 12;

/// Added to a standard deviation before its logarithm (rad/s or m/s²). The spread spans four
/// decades, from a quiet INS at rest (gyro 6e-4 rad/s, accelerometer 0.01 m/s²) to a car on
/// a rough road (0.05 rad/s, 1 m/s²): on a log scale a stop is as far from driving as driving is
/// from a pothole, which a linear scale normalised by the global spread hides.
pub const STD_FLOOR: f64 = 1e-5;

pub type Features = [f32; N_FEATURES];

/// Accumulates one block of samples with running sums (no allocation).
#[derive(Debug, Clone)]
pub struct BlockAccumulator {
    size: usize,
    n: usize,
    sum: [f64; 6],
    sum2: [f64; 6],
}

impl BlockAccumulator {
    pub fn new(size: usize) -> Self {
        Self {
            size: size.max(1),
            n: 0,
            sum: [0.0; 6],
            sum2: [0.0; 6],
        }
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.size);
    }

    /// Add a sample; returns the block's features when it completes.
    pub fn push(&mut self, s: &ImuSample) -> Option<Features> {
        let x = [s.gyro.x, s.gyro.y, s.gyro.z, s.acc.x, s.acc.y, s.acc.z];
        for ((sum, sum2), v) in self.sum.iter_mut().zip(self.sum2.iter_mut()).zip(x) {
            *sum += v;
            *sum2 += v * v;
        }
        self.n += 1;
        if self.n < self.size {
            return None;
        }
        let n = self.n as f64;
        let mut f = [0f32; N_FEATURES];
        for k in 0..6 {
            let mean = self.sum[k] / n;
            f[k] = mean as f32;
            let std = (self.sum2[k] / n - mean * mean).max(0.0).sqrt();
            f[6 + k] = (std + STD_FLOOR).ln() as f32;
        }
        self.n = 0;
        self.sum = [0.0; 6];
        self.sum2 = [0.0; 6];
        Some(f)
    }
}

/// Features of a whole sequence, and the index of the last sample of each block.
pub fn sequence_features(imu: &[ImuSample], subsample: usize) -> (Vec<Features>, Vec<usize>) {
    let mut acc = BlockAccumulator::new(subsample);
    let mut feats = Vec::with_capacity(imu.len() / subsample.max(1) + 1);
    let mut ends = Vec::with_capacity(feats.capacity());
    for (i, s) in imu.iter().enumerate() {
        if let Some(f) = acc.push(s) {
            feats.push(f);
            ends.push(i);
        }
    }
    (feats, ends)
}

/// Per-feature normalisation (x − mean) / std, stored with the model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalisation {
    /// Mean and standard deviation of each feature over `rows` (std floored at 1e-6).
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a Features>) -> Self {
        let mut n = 0f64;
        let mut sum = [0f64; N_FEATURES];
        let mut sum2 = [0f64; N_FEATURES];
        for r in rows {
            n += 1.0;
            for k in 0..N_FEATURES {
                sum[k] += r[k] as f64;
                sum2[k] += (r[k] as f64) * (r[k] as f64);
            }
        }
        let n = n.max(1.0);
        let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let std = (0..N_FEATURES)
            .map(|k| {
                ((sum2[k] / n - (sum[k] / n).powi(2))
                    .max(0.0)
                    .sqrt()
                    .max(1e-6)) as f32
            })
            .collect();
        Self { mean, std }
    }

    pub fn apply(&self, f: &Features) -> Features {
        let mut out = *f;
        for k in 0..N_FEATURES {
            out[k] = (f[k] - self.mean[k]) / self.std[k];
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
        let mut acc = BlockAccumulator::new(4);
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
}
