//! Augmentation of the training windows (`detector::train`), drawn per window, for moving to
//! another IMU or mounting: white noise added to every sample (σ_ω ~ U(0, `gyro_noise`),
//! σ_a ~ U(0, `acc_noise`)), constant bias offsets (N(0, `gyro_bias`²), N(0, `acc_bias`²) per
//! axis) and a mounting rotation of U(0, `mount_deg`) about a random axis applied to ω and a;
//! optionally a left-right mirror of half the windows (`mirror`), time reversal (`reverse`),
//! a low-passing IMU (`low_pass`) and a random gain on the vibration (`vibration`).

use crate::detector::features::{Features, BASE_FEATURES, STD_FLOOR};
use crate::nav::imu::ImuSample;
use crate::nav::lie::So3;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Augmentation amounts (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    pub gyro_noise: f64,
    pub acc_noise: f64,
    pub gyro_bias: f64,
    pub acc_bias: f64,
    pub mount_deg: f64,
    /// Reflect half the windows left-right (y → −y): the same drive in a mirrored world,
    /// turns the other way; ω = (−ωx, ωy, −ωz), a = (ax, −ay, az). Labels are unchanged.
    #[serde(default)]
    pub mirror: bool,
    /// Play half the windows backwards, the IMU turned by 180° about its z axis: a drive that
    /// starts from a stop becomes one that brakes into a stop after minutes of driving, still
    /// driving forwards. Time reversal alone gives ω(t) → −ω(−t) and a(t) → a(−t) (a car
    /// reversing); the turn makes it forward again: ω = (ωx, ωy, −ωz), a = (−ax, −ay, az),
    /// samples and labels in reverse order. Zero velocity, zero angular velocity, zero lateral
    /// and zero vertical velocity all stay true where they were. Most training stops are at a
    /// drive's start, where the recurrent state is fresh; the held-out stops the detector
    /// misses are mid-drive ones.
    #[serde(default)]
    pub reverse: bool,
    /// Vibration gain: each window's within-block spread is scaled by g, ln g ~ U(−v, v)
    /// shared by the six channels plus N(0, (v/3)²) per channel. A car idles (and rides) with
    /// a vibration that depends on the engine speed, the load and how the IMU is mounted:
    /// WID's stops read from 0.1 to 0.8 m/s² of spread in different trials of the same car.
    /// Applied to the block features (the spread is what they carry of it), so it is exact.
    #[serde(default)]
    pub vibration: f64,
    /// Share of the windows whose IMU low-passes its output: a first-order filter at a cutoff
    /// drawn log-uniformly in [`LOW_PASS_HZ`], after the noise (the filter is in the IMU).
    /// Many CAN IMUs filter at 5–30 Hz; the real drives and the simulator do not.
    #[serde(default)]
    pub low_pass: f64,
}

/// Range of the [`Augment::low_pass`] cutoffs, Hz.
pub const LOW_PASS_HZ: (f64, f64) = (5.0, 30.0);

impl Default for Augment {
    fn default() -> Self {
        // Small enough not to bury the stop signature of a quiet IMU (KITTI's OXTS at rest:
        // gyro 6e-4 rad/s, accelerometer 0.01 m/s²): noise up to about that level, biases
        // of a calibrated MEMS, a few degrees of mounting.
        Self {
            gyro_noise: 0.001,
            acc_noise: 0.01,
            gyro_bias: 0.002,
            acc_bias: 0.05,
            mount_deg: 3.0,
            mirror: false,
            reverse: false,
            vibration: 0.0,
            low_pass: 0.0,
        }
    }
}

/// What [`apply`] drew for one window that the features still need.
pub(super) struct Drawn {
    /// The vibration gains of the six channels ([`Augment::vibration`]), for [`scale_spread`].
    pub gains: Option<[f64; 6]>,
    /// The window is played backwards ([`Augment::reverse`]): its labels too.
    pub reversed: bool,
}

/// Augment the samples of one window in place, drawing from `rng` (in a fixed order: a run
/// with the same seed and settings draws the same). `burn` samples of burn-in come first;
/// a window with burn-in is never reversed.
pub(super) fn apply(a: &Augment, rng: &mut StdRng, imu: &mut [ImuSample], burn: usize) -> Drawn {
    let mut gains = None;
    if a.vibration > 0.0 {
        let v = a.vibration;
        let shared = rng.random_range(-v..=v);
        let mut g = [0.0; 6];
        for g in &mut g {
            let own: f64 = StandardNormal.sample(rng);
            *g = (shared + own * v / 3.0).exp();
        }
        gains = Some(g);
    }
    let sg = rng.random_range(0.0..=a.gyro_noise.max(0.0));
    let sa = rng.random_range(0.0..=a.acc_noise.max(0.0));
    let n3 = |rng: &mut StdRng, s: f64| {
        Vector3::new(
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        ) * s
    };
    let bg = n3(rng, a.gyro_bias);
    let ba = n3(rng, a.acc_bias);
    let axis: Vector3<f64> = n3(rng, 1.0);
    let angle = rng.random_range(0.0..=a.mount_deg.max(0.0)).to_radians();
    let rot = So3::exp(&(axis.normalize() * angle));
    let mirror = a.mirror && rng.random::<bool>();
    // Drawn only when enabled, so runs without it keep their random stream.
    let reversed = a.reverse && burn == 0 && rng.random::<bool>();
    if reversed {
        reverse_in_time(imu);
    }
    for s in imu.iter_mut() {
        if mirror {
            s.gyro = Vector3::new(-s.gyro.x, s.gyro.y, -s.gyro.z);
            s.acc.y = -s.acc.y;
        }
        s.gyro = rot * s.gyro + bg + n3(rng, sg);
        s.acc = rot * s.acc + ba + n3(rng, sa);
    }
    // Drawn only when enabled, so runs without it keep their random stream.
    if a.low_pass > 0.0 && rng.random::<f64>() < a.low_pass {
        let (lo, hi) = LOW_PASS_HZ;
        let cutoff = (lo.ln() + rng.random::<f64>() * (hi / lo).ln()).exp();
        crate::sim::low_pass(imu, cutoff);
    }
    Drawn { gains, reversed }
}

/// Play `imu` backwards as a forward-driving vehicle ([`Augment::reverse`]): the last sample
/// first, times mirrored within the same span (still increasing), ω = (ωx, ωy, −ωz),
/// a = (−ax, −ay, az).
pub(super) fn reverse_in_time(imu: &mut [ImuSample]) {
    let (Some(first), Some(last)) = (imu.first(), imu.last()) else {
        return;
    };
    let span = first.t + last.t;
    imu.reverse();
    for s in imu {
        s.t = span - s.t;
        s.gyro.z = -s.gyro.z;
        s.acc.x = -s.acc.x;
        s.acc.y = -s.acc.y;
    }
}

/// Scale the within-block spread of the six channels of `f` (its first `count` features) by
/// `gain` (exact on the ln(std + floor) features of one block). The trailing spread, when
/// present, is scaled the same way; there it is an approximation, as that spread also holds
/// the changes of the block means, which the gain does not touch.
pub(super) fn scale_spread(f: &mut Features, gain: &[f64; 6], count: usize) {
    for off in [6, BASE_FEATURES].into_iter().filter(|&o| o + 6 <= count) {
        for (k, g) in gain.iter().enumerate() {
            let std = ((f[off + k] as f64).exp() - STD_FLOOR).max(0.0);
            f[off + k] = (g * std + STD_FLOOR).ln() as f32;
        }
    }
}
