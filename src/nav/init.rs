//! Self-initialisation on a stop (paper Sec. IV-C-4) and the initial covariance.
//!
//! While the vehicle stands still for at least `min_stop_s`, the mean specific force gives roll
//! and pitch (it points along −g in the body frame) and the mean angular rate is the gyro bias.
//! Heading and position are not observable from an IMU at rest: they come from outside (the
//! caller's initial pose: a configured value in the vehicle, ground truth in evaluations).
//!
//! Whether the vehicle stands still is decided by the self-calibrating static test of
//! [`super::still`], never by the learned detector: a detector trained on another IMU may
//! never flag a stop on this one, and the filter would never start. A drive that does not
//! start stopped waits for its first stop: the pipeline reports `Initialising` until then.

use super::iekf::{Cov15, NavState, BA, BG, POS, ROT, VEL};
use super::lie::Se23;
use super::still::{StillConfig, StillWindow};
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Initialisation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitConfig {
    /// Shortest stop that initialises, s: the window of the static test. The paper needs
    /// 1 s; 1.5 s because at 1 s a smooth highway cruise (comma2k19's phone IMU at 16 m/s)
    /// passed the test once, and initialising at speed with v = 0 is the one error the
    /// filter cannot recover from.
    pub min_stop_s: f64,
    /// Static test: largest log₁₀ of the slow-to-noise ratio on any channel
    /// ([`super::still`]).
    pub static_log_ratio: f64,
    /// Static test: largest relative difference of the mean |a| from g.
    pub static_gravity_band: f64,
    /// Initial 1-σ of roll and pitch after a static alignment, rad (an accelerometer bias of
    /// 0.05 m/s² tilts the estimate by 0.005 rad and cannot be told apart at rest).
    pub sigma_roll_pitch: f64,
    /// Initial 1-σ of heading, rad (how well the given heading is known).
    pub sigma_yaw: f64,
    /// Initial 1-σ of velocity, m/s, after a stop.
    pub sigma_vel: f64,
    /// Initial 1-σ of position, m.
    pub sigma_pos: f64,
    /// Initial 1-σ of the gyro bias after a stop, rad/s (residual of the mean).
    pub sigma_gyro_bias: f64,
    /// Initial 1-σ of the accelerometer bias, m/s².
    pub sigma_acc_bias: f64,
    /// Initial 1-σ of the gyro bias when starting from a given state without a stop, rad/s.
    /// The AI-IMU protocol (ground-truth start, biases zero) trusts the zero bias of a
    /// calibrated IMU: 1e-4 rad/s. On KITTI, 5e-3 lets the lat/up updates turn heading into
    /// bias and t_rel grows from 1.8 % to 16 %; 1e-3 gives 2.0 %. Raise it for an IMU whose
    /// turn-on bias is not calibrated, or better, start on a stop.
    pub sigma_gyro_bias_unknown: f64,
    /// Initial 1-σ of velocity when starting from a given (moving) state, m/s.
    pub sigma_vel_given: f64,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            min_stop_s: 1.5,
            static_log_ratio: StillConfig::default().max_log_ratio,
            static_gravity_band: StillConfig::default().gravity_band,
            sigma_roll_pitch: 0.01,
            sigma_yaw: 0.01,
            sigma_vel: 0.01,
            sigma_pos: 0.01,
            sigma_gyro_bias: 0.001,
            sigma_acc_bias: 0.05,
            sigma_gyro_bias_unknown: 1e-4,
            sigma_vel_given: 0.1,
        }
    }
}

impl InitConfig {
    /// The static test these settings describe.
    pub fn still(&self) -> StillConfig {
        StillConfig {
            max_log_ratio: self.static_log_ratio,
            gravity_band: self.static_gravity_band,
        }
    }
}

/// What a stop tells: mean specific force and mean rate over `duration_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    pub t_end: f64,
    pub duration_s: f64,
    pub samples: usize,
    pub mean_acc: Vector3<f64>,
    pub mean_gyro: Vector3<f64>,
}

impl From<&StillWindow> for Alignment {
    fn from(w: &StillWindow) -> Self {
        Self {
            t_end: w.t_end,
            duration_s: w.duration_s(),
            samples: w.samples,
            mean_acc: w.mean_acc,
            mean_gyro: w.mean_gyro,
        }
    }
}

impl Alignment {
    /// Roll and pitch (rad) that make R(roll, pitch)·ā point up: ā = Rᵀ(0, 0, |g|).
    pub fn roll_pitch(&self) -> (f64, f64) {
        let a = self.mean_acc;
        let roll = a.y.atan2(a.z);
        let pitch = (-a.x).atan2((a.y * a.y + a.z * a.z).sqrt());
        (roll, pitch)
    }

    /// The initial state: attitude from roll/pitch and the given heading, at rest at
    /// `position`, gyro bias = mean rate, accelerometer bias zero (unobservable at rest).
    pub fn initial_state(
        &self,
        yaw: f64,
        position: Vector3<f64>,
        cfg: &InitConfig,
    ) -> (NavState, Cov15) {
        let (roll, pitch) = self.roll_pitch();
        let rot = Rotation3::from_euler_angles(roll, pitch, yaw);
        let x = NavState {
            chi: Se23::new(rot, Vector3::zeros(), position),
            gyro_bias: self.mean_gyro,
            acc_bias: Vector3::zeros(),
        };
        let mut p = Cov15::zeros();
        // ξ_R is a world-frame error: x, y tilt about the level axes, z about the vertical.
        let rp = cfg.sigma_roll_pitch * cfg.sigma_roll_pitch;
        set_diag(&mut p, ROT, [rp, rp, cfg.sigma_yaw * cfg.sigma_yaw]);
        set_diag(&mut p, VEL, [cfg.sigma_vel * cfg.sigma_vel; 3]);
        set_diag(&mut p, POS, [cfg.sigma_pos * cfg.sigma_pos; 3]);
        set_diag(&mut p, BG, [cfg.sigma_gyro_bias * cfg.sigma_gyro_bias; 3]);
        set_diag(&mut p, BA, [cfg.sigma_acc_bias * cfg.sigma_acc_bias; 3]);
        (x, p)
    }
}

/// An initial state given from outside (ground truth, a saved state): biases zero unless given,
/// with the "no stop seen yet" uncertainties.
pub fn given_state(
    rot: Rotation3<f64>,
    v: Vector3<f64>,
    p: Vector3<f64>,
    cfg: &InitConfig,
) -> (NavState, Cov15) {
    let x = NavState {
        chi: Se23::new(rot, v, p),
        gyro_bias: Vector3::zeros(),
        acc_bias: Vector3::zeros(),
    };
    let mut cov = Cov15::zeros();
    let rp = cfg.sigma_roll_pitch * cfg.sigma_roll_pitch;
    set_diag(&mut cov, ROT, [rp, rp, cfg.sigma_yaw * cfg.sigma_yaw]);
    set_diag(
        &mut cov,
        VEL,
        [cfg.sigma_vel_given * cfg.sigma_vel_given; 3],
    );
    set_diag(&mut cov, POS, [cfg.sigma_pos * cfg.sigma_pos; 3]);
    set_diag(
        &mut cov,
        BG,
        [cfg.sigma_gyro_bias_unknown * cfg.sigma_gyro_bias_unknown; 3],
    );
    set_diag(&mut cov, BA, [cfg.sigma_acc_bias * cfg.sigma_acc_bias; 3]);
    (x, cov)
}

fn set_diag(p: &mut Cov15, at: usize, d: [f64; 3]) {
    for (k, v) in d.into_iter().enumerate() {
        p[(at + k, at + k)] = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::imu::{ImuSample, GRAVITY};
    use crate::nav::still::StopFinder;
    use approx::assert_relative_eq;
    use rand::{rngs::StdRng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    #[test]
    fn recovers_roll_pitch_and_gyro_bias_on_a_stop() {
        let truth = Rotation3::from_euler_angles(0.03, -0.05, 1.0);
        let bias = Vector3::new(0.002, -0.003, 0.001);
        let cfg = InitConfig::default();
        let mut finder = StopFinder::new(cfg.still(), cfg.min_stop_s);
        let mut rng = StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1e-3).expect("σ > 0");
        let mut n3 = |s: f64| {
            Vector3::new(
                noise.sample(&mut rng),
                noise.sample(&mut rng),
                noise.sample(&mut rng),
            ) * s
        };
        let mut window = None;
        for k in 0..300 {
            let s = ImuSample::new(
                k as f64 * 0.01,
                bias + n3(1.0),
                truth.inverse() * -GRAVITY + n3(10.0),
            );
            window = window.or(finder.push(&s));
        }
        let w = window.expect("a 3 s stop must align");
        let a = Alignment::from(&w);
        assert!(
            (a.duration_s - cfg.min_stop_s).abs() < 0.011,
            "{}",
            a.duration_s
        );
        assert_eq!(a.samples, 150);
        let (x, p) = a.initial_state(1.0, Vector3::new(1.0, 2.0, 3.0), &cfg);
        // 150 samples of 0.01 m/s² noise: the mean tilts by ~1e-4 rad.
        assert_relative_eq!(x.chi.rot.matrix(), truth.matrix(), epsilon = 1e-3);
        assert_relative_eq!(x.gyro_bias, bias, epsilon = 3e-4);
        assert!(p.cholesky().is_some());
    }
}
