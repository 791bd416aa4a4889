//! IMU error model of the paper (eq:gyro, eq:acc, eq:propend), per sample, so that it is exactly
//! the discrete noise model the filter assumes:
//!
//! ω_n^IMU = ω_n + b_n^ω + w_n^ω,  w^ω ~ N(0, σ_ω² I)
//! a_n^IMU = a_n + b_n^a + w_n^a,  w^a ~ N(0, σ_a² I)
//! b_{n+1} = b_n + w_n^b,          w^b ~ N(0, (σ_b·dt)² I)
//!
//! The bias increment std is σ_b·dt because the filter's G has dt in the bias rows with
//! Q = σ_b² I (paper Appendix B). A consequence: over a time T the bias wanders by
//! σ_b·√(T·dt), so the σ_b values below are meant for 100 Hz.

use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// Noise and bias parameters of a simulated IMU. σ's are per-sample standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuErrors {
    /// Gyro white noise σ_ω, rad/s per sample.
    pub sigma_gyro: f64,
    /// Accelerometer white noise σ_a, m/s² per sample.
    pub sigma_acc: f64,
    /// Gyro bias random walk σ_bω: the per-sample increment std is σ_bω·dt (rad/s).
    pub sigma_gyro_bias_rw: f64,
    /// Accelerometer bias random walk σ_ba: the per-sample increment std is σ_ba·dt (m/s²).
    pub sigma_acc_bias_rw: f64,
    /// Gyro bias at the first sample b_0^ω, rad/s.
    pub gyro_bias0: Vector3<f64>,
    /// Accelerometer bias at the first sample b_0^a, m/s².
    pub acc_bias0: Vector3<f64>,
}

impl ImuErrors {
    /// A perfect IMU: the output equals the true (ω_n, a_n) bit for bit.
    pub fn none() -> Self {
        Self {
            sigma_gyro: 0.0,
            sigma_acc: 0.0,
            sigma_gyro_bias_rw: 0.0,
            sigma_acc_bias_rw: 0.0,
            gyro_bias0: Vector3::zeros(),
            acc_bias0: Vector3::zeros(),
        }
    }

    /// An Xsens MTi-300 class MEMS IMU (the paper's sensor, KAIST Complex Urban) at 100 Hz.
    /// Datasheet orders of magnitude (MTi 100-series), per-sample σ = density·√(100 Hz):
    /// - gyro noise density 0.01 °/s/√Hz → 0.1 °/s = 1.75e-3 rad/s;
    /// - accel noise density 60 µg/√Hz → 600 µg = 5.9e-3 m/s² (Xsens quotes a measured
    ///   0.0068 m/s² at 100 Hz);
    /// - in-run bias stability 10 °/h (gyro), 15 µg (accel): σ_b is set so the 1-σ walk over
    ///   10 min at 100 Hz, σ_b·√(600 s · 0.01 s), is that size: 2e-5 rad/s² → 4.9e-5 rad/s
    ///   = 10 °/h; 6e-5 m/s³ → 1.5e-4 m/s² = 15 µg;
    /// - constant turn-on biases of the order of the bias repeatability (0.2 °/s gyro,
    ///   0.02–0.03 m/s² accel): fixed, different per axis so a test can tell axes apart
    ///   (|b_ω| = 0.16 °/s, |b_a| = 0.027 m/s²).
    pub fn mti300() -> Self {
        Self {
            sigma_gyro: 1.75e-3,
            sigma_acc: 5.9e-3,
            sigma_gyro_bias_rw: 2.0e-5,
            sigma_acc_bias_rw: 6.0e-5,
            gyro_bias0: Vector3::new(1.5e-3, -2.0e-3, 1.0e-3),
            acc_bias0: Vector3::new(0.02, -0.015, 0.01),
        }
    }

    /// A consumer MEMS IMU (a phone's or an infotainment unit's, Bosch BMI/ST LSM class) at
    /// 100 Hz: gyro noise density ~0.03 °/s/√Hz → 5e-3 rad/s per sample, accelerometer
    /// ~300 µg/√Hz → 0.03 m/s²; turn-on biases of ~1 °/s and ~15 mg, uncalibrated; in-run
    /// bias walk ten times the MTi-300's.
    pub fn consumer() -> Self {
        Self {
            sigma_gyro: 5.0e-3,
            sigma_acc: 0.03,
            sigma_gyro_bias_rw: 2.0e-4,
            sigma_acc_bias_rw: 6.0e-4,
            gyro_bias0: Vector3::new(0.012, -0.018, 0.009),
            acc_bias0: Vector3::new(0.12, -0.09, 0.15),
        }
    }

    /// A navigation-grade IMU (ring-laser or fibre-optic gyros, servo accelerometers) at
    /// 100 Hz: angle random walk 0.003 °/√h → 9e-6 rad/s per sample, 20 µg/√Hz → 2e-4 m/s²;
    /// biases 0.01 °/h and 10 µg, stable over a drive.
    pub fn navigation() -> Self {
        Self {
            sigma_gyro: 9.0e-6,
            sigma_acc: 2.0e-4,
            sigma_gyro_bias_rw: 1.0e-8,
            sigma_acc_bias_rw: 1.0e-6,
            gyro_bias0: Vector3::new(5e-8, -3e-8, 4e-8),
            acc_bias0: Vector3::new(1e-4, -8e-5, 6e-5),
        }
    }

    /// First parameter that is negative or not finite, with its name.
    pub(crate) fn invalid(&self) -> Option<(&'static str, f64)> {
        let scalars = [
            ("sigma_gyro", self.sigma_gyro),
            ("sigma_acc", self.sigma_acc),
            ("sigma_gyro_bias_rw", self.sigma_gyro_bias_rw),
            ("sigma_acc_bias_rw", self.sigma_acc_bias_rw),
        ];
        let bad_scalar = scalars
            .into_iter()
            .find(|(_, x)| !(x.is_finite() && *x >= 0.0));
        bad_scalar.or_else(|| {
            [
                ("gyro_bias0", &self.gyro_bias0),
                ("acc_bias0", &self.acc_bias0),
            ]
            .into_iter()
            .find_map(|(name, b)| b.iter().find(|x| !x.is_finite()).map(|x| (name, *x)))
        })
    }
}

/// The running sensor: current biases and the seeded noise source.
pub(crate) struct ErrorSource {
    errors: ImuErrors,
    rng: StdRng,
    pub gyro_bias: Vector3<f64>,
    pub acc_bias: Vector3<f64>,
}

impl ErrorSource {
    pub fn new(errors: &ImuErrors, seed: u64) -> Self {
        Self {
            errors: *errors,
            rng: StdRng::seed_from_u64(seed),
            gyro_bias: errors.gyro_bias0,
            acc_bias: errors.acc_bias0,
        }
    }

    fn normal3(&mut self, sigma: f64) -> Vector3<f64> {
        let mut draw = || self.rng.sample::<f64, _>(StandardNormal);
        Vector3::new(draw(), draw(), draw()) * sigma
    }

    /// Corrupt the true (ω_n, a_n) with the current biases b_n and fresh white noise, then
    /// step the biases to b_{n+1} over `dt`. Always draws 12 normals per sample so the noise
    /// sequence depends on the seed only.
    pub fn corrupt(
        &mut self,
        gyro: &Vector3<f64>,
        acc: &Vector3<f64>,
        dt: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let e = self.errors;
        let gyro_out = gyro + self.gyro_bias + self.normal3(e.sigma_gyro);
        let acc_out = acc + self.acc_bias + self.normal3(e.sigma_acc);
        let walk_gyro = self.normal3(e.sigma_gyro_bias_rw * dt);
        let walk_acc = self.normal3(e.sigma_acc_bias_rw * dt);
        self.gyro_bias += walk_gyro;
        self.acc_bias += walk_acc;
        (gyro_out, acc_out)
    }
}

/// The output filter of an IMU that low-passes what it sends (many CAN IMUs do, at 5–30 Hz):
/// a first-order low-pass of `cutoff_hz` on every channel, in place, each sample's own
/// interval (a gap longer than [`crate::nav::still::MAX_GAP_S`] restarts it).
pub fn low_pass(samples: &mut [crate::nav::imu::ImuSample], cutoff_hz: f64) {
    let rc = 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz);
    let mut prev: Option<crate::nav::imu::ImuSample> = None;
    for s in samples {
        if let Some(p) = prev {
            let dt = s.t - p.t;
            if dt > 0.0 && dt <= crate::nav::still::MAX_GAP_S {
                let a = dt / (rc + dt);
                s.gyro = p.gyro + (s.gyro - p.gyro) * a;
                s.acc = p.acc + (s.acc - p.acc) * a;
            }
        }
        prev = Some(*s);
    }
}
