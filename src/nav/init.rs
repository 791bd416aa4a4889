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

use super::iekf::{Cov, FilterConfig, Iekf, NavState, BA, BG, LEVER, MOUNT, POS, ROT, VEL};
use super::imu::ImuSample;
use super::lie::{skew, Se23, So3};
use super::still::{StillConfig, StillWindow};
use nalgebra::{Matrix3, Rotation3, Vector3};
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
    /// Static test, for an IMU whose noise is coloured: largest log₁₀ of the slow-to-noise
    /// ratio when the block means look white ([`super::still`]).
    pub static_coloured_log_ratio: f64,
    /// Static test: largest log₁₀ of the block means' von Neumann ratio on any channel for
    /// `static_coloured_log_ratio` to apply.
    pub static_white_log_ratio: f64,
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
    /// bias and t_rel grows from 1.8 % to 16 %; 1e-3 gives 2.0 %. An IMU whose turn-on bias is
    /// not calibrated is what `bias_trial_s` is for; better still, start on a stop.
    pub sigma_gyro_bias_unknown: f64,
    /// Initial 1-σ of velocity when starting from a given (moving) state, m/s.
    pub sigma_vel_given: f64,
    /// A start from a given state trusts the zero biases of a calibrated IMU
    /// (`sigma_gyro_bias_unknown`), which an uncalibrated MEMS IMU does not have (the Xsens DOT
    /// of the WID car: 0.015 rad/s on two axes; on KITTI drives given that bias, t_rel goes
    /// from 3 % to 114 %). So a second filter starts beside the first with the uncalibrated
    /// priors below, both run on the same samples for this long, s (the whole drive, if
    /// shorter), and the uncalibrated one goes on if its updates predicted their innovations
    /// better (ln-likelihood, [`crate::nav::iekf::Iekf::log_likelihood`]) by more than
    /// `bias_trial_margin`. Meanwhile the output is whichever leads by the margin so far. 0: no
    /// trial. Offline only: the daemon starts on a stop (biases measured there) or from its
    /// state file.
    pub bias_trial_s: f64,
    /// How much better, in ln-likelihood, the uncalibrated start must have fared to be kept
    /// (the calibrated one is kept otherwise).
    pub bias_trial_margin: f64,
    /// Initial 1-σ of the gyro bias of the uncalibrated start, rad/s, per axis. Roll and pitch
    /// rates wide (the gravity direction soon tells their biases); the heading rate's narrower,
    /// as only the zero-lateral-velocity updates see it, and a wide one lets them turn heading
    /// into bias.
    pub uncalibrated_gyro_bias_sigma: [f64; 3],
    /// Initial 1-σ of the accelerometer bias of the uncalibrated start, m/s².
    pub uncalibrated_acc_bias_sigma: f64,
    /// The learned detector's stop calls (z^VEL, z^ANG) act only once the static test has
    /// seen this IMU at rest in the session (or the state file carried its at-rest
    /// reference). Until then its inputs have nothing of this IMU to be relative to, and on
    /// an IMU it was not trained on it calls smooth driving a stop.
    pub detector_waits_for_rest: bool,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            min_stop_s: 1.5,
            static_log_ratio: StillConfig::default().max_log_ratio,
            static_gravity_band: StillConfig::default().gravity_band,
            static_coloured_log_ratio: StillConfig::default().coloured_log_ratio,
            static_white_log_ratio: StillConfig::default().white_log_ratio,
            sigma_roll_pitch: 0.01,
            sigma_yaw: 0.01,
            sigma_vel: 0.01,
            sigma_pos: 0.01,
            sigma_gyro_bias: 0.001,
            sigma_acc_bias: 0.05,
            sigma_gyro_bias_unknown: 1e-4,
            sigma_vel_given: 0.1,
            bias_trial_s: 60.0,
            bias_trial_margin: 10.0,
            uncalibrated_gyro_bias_sigma: [0.02, 0.02, 0.002],
            uncalibrated_acc_bias_sigma: 0.1,
            detector_waits_for_rest: true,
        }
    }
}

impl InitConfig {
    /// The static test these settings describe.
    pub fn still(&self) -> StillConfig {
        StillConfig {
            max_log_ratio: self.static_log_ratio,
            gravity_band: self.static_gravity_band,
            coloured_log_ratio: self.static_coloured_log_ratio,
            white_log_ratio: self.static_white_log_ratio,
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

    /// The initial state: the IMU's roll and pitch from the mean specific force, its heading
    /// such that the vehicle (through the mounting's start value) has the given heading `yaw`;
    /// at rest at `position`, gyro bias = mean rate, accelerometer bias zero (unobservable at
    /// rest).
    ///
    /// The IMU's heading is the vehicle's plus the mounting's: while the mounting is uncertain,
    /// so is the heading, by the same amount. The covariance says so (the heading error and
    /// the mounting error are correlated), or the first lateral update would turn the IMU
    /// without turning the vehicle. Roll and pitch come from gravity and do not depend on it.
    pub fn initial_state(
        &self,
        yaw: f64,
        position: Vector3<f64>,
        cfg: &InitConfig,
        filter: &FilterConfig,
    ) -> (NavState, Cov) {
        let mounting = &filter.mounting;
        let (roll, pitch) = self.roll_pitch();
        let mount = mounting.rotation();
        let rot = imu_attitude(roll, pitch, yaw, &mount);
        let x = NavState {
            chi: Se23::new(rot, Vector3::zeros(), position),
            gyro_bias: self.mean_gyro,
            acc_bias: Vector3::zeros(),
            mount,
            slip: filter.slip.start(),
        };
        let mut p = Cov::zeros();
        // ξ_R is a world-frame error: x, y tilt about the level axes, z about the vertical.
        let rp = cfg.sigma_roll_pitch * cfg.sigma_roll_pitch;
        set_diag(&mut p, ROT, [rp, rp, cfg.sigma_yaw * cfg.sigma_yaw]);
        set_diag(&mut p, VEL, [cfg.sigma_vel * cfg.sigma_vel; 3]);
        set_diag(&mut p, POS, [cfg.sigma_pos * cfg.sigma_pos; 3]);
        set_diag(&mut p, BG, [cfg.sigma_gyro_bias * cfg.sigma_gyro_bias; 3]);
        set_diag(&mut p, BA, [cfg.sigma_acc_bias * cfg.sigma_acc_bias; 3]);
        set_slip_prior(&mut p, filter);
        if mounting.estimated() {
            let prior = Matrix3::identity() * mounting.prior_deg.to_radians().powi(2);
            let up = Matrix3::from_diagonal(&Vector3::z());
            add_mounting_prior(&mut p, &rot, &prior, &up);
        }
        tie_to_world(&mut p, &x.chi.v, &x.chi.p);
        (x, p)
    }
}

/// The IMU attitude with this roll and pitch whose vehicle, R R_cᵀ, has heading `yaw`.
fn imu_attitude(roll: f64, pitch: f64, yaw: f64, mount: &Rotation3<f64>) -> Rotation3<f64> {
    // The vehicle's heading moves one for one with the IMU's for a mounting of a few degrees:
    // a fixed-point iteration converges in a few steps.
    let mut imu_yaw = yaw;
    for _ in 0..6 {
        let r = Rotation3::from_euler_angles(roll, pitch, imu_yaw);
        let (_, _, vehicle_yaw) = (r * mount.inverse()).euler_angles();
        let d = yaw - vehicle_yaw;
        imu_yaw += d.sin().atan2(d.cos());
    }
    Rotation3::from_euler_angles(roll, pitch, imu_yaw)
}

/// Express a covariance built for world-frame errors of v and p (a velocity and a position
/// known from outside, whatever the attitude) in the right-invariant errors of χ = exp(ξ) χ̂:
/// v = exp(ξ_R) v̂ + ξ_v ≈ v̂ + ξ_R × v̂ + ξ_v, so ξ_v = δv + v̂× ξ_R, and ξ_p = δp + p̂× ξ_R.
/// Without this the two would be independent, which says that v and p turn with R: a first
/// attitude correction (a truth start's levelling, a heading update) would rotate a velocity
/// known in the world frame (and the position about the origin) by as much.
fn tie_to_world(p: &mut Cov, v: &Vector3<f64>, pos: &Vector3<f64>) {
    let mut t = Cov::identity();
    t.fixed_view_mut::<3, 3>(VEL, ROT).copy_from(&skew(v));
    t.fixed_view_mut::<3, 3>(POS, ROT).copy_from(&skew(pos));
    *p = t * *p * t.transpose();
}

/// The mounting's prior `pc` (about the IMU's axes), and the attitude error it implies: with
/// R = R_v R_c, an error δφ_c of the mounting is an error R̂ δφ_c of the IMU's attitude in the
/// world frame, of which `axes` (a projection onto world axes) is not known from elsewhere.
fn add_mounting_prior(p: &mut Cov, rot: &Rotation3<f64>, pc: &Matrix3<f64>, axes: &Matrix3<f64>) {
    let pc = *pc;
    let coupling = axes * rot.matrix() * pc; // Cov(ξ_R, δφ_c)
    let mut rr = p.fixed_view_mut::<3, 3>(ROT, ROT);
    rr += coupling * rot.matrix().transpose() * axes.transpose();
    p.fixed_view_mut::<3, 3>(ROT, MOUNT).copy_from(&coupling);
    p.fixed_view_mut::<3, 3>(MOUNT, ROT)
        .copy_from(&coupling.transpose());
    p.fixed_view_mut::<3, 3>(MOUNT, MOUNT).copy_from(&pc);
}

/// σ of each axis of a [`Levelling`]'s velocity increments, m/s: the truth's velocity noise
/// and a second of accelerometer noise (a 0.3° tilt against the 9.8 m/s of gravity).
pub const LEVELLING_SIGMA: f64 = 0.05;

/// The same velocity change seen by the IMU and from outside, for levelling an IMU that starts
/// moving: what a stop tells (where the IMU's "up" is), without the stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levelling {
    /// Σ ΔR_k f_k dt over the first samples, in the IMU frame at the first one (ΔR_k from the
    /// gyro): [`velocity_increment`].
    pub imu: Vector3<f64>,
    /// The same interval's v(t₁) − v(t₀) − g (t₁ − t₀) in the world frame (from the truth's
    /// velocity): what the IMU's specific force integrates to.
    pub world: Vector3<f64>,
}

/// Σ ΔR_k f_k dt over `samples` (sample k held until k+1), with ΔR_k the gyro's rotation
/// since the first sample, and the interval's length. Rotation during the interval (a turn)
/// is accounted for, so this is the IMU-frame view of the velocity change minus gravity.
pub fn velocity_increment(samples: &[ImuSample]) -> (Vector3<f64>, f64) {
    let whole = velocity_increments(samples, &[], f64::INFINITY);
    whole
        .first()
        .map_or((Vector3::zeros(), 0.0), |b| (b.sum, b.span))
}

/// One block of [`velocity_increments`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Increment {
    /// Σ ΔR_k f_k dt over the block, in the IMU frame at the first sample of the whole slice.
    pub sum: Vector3<f64>,
    /// The block's length, s.
    pub span: f64,
    /// The block holds an interval longer than the gap limit: what the IMU did there is not
    /// known, and `sum` is not its velocity change.
    pub gap: bool,
}

/// [`velocity_increment`] block by block: the samples are cut before each index of `cuts`
/// (increasing, inside the slice), and every block's sum is in the IMU frame at the first
/// sample, as the whole slice's is. One entry per block, `cuts.len() + 1` in all. Over an
/// interval longer than `gap_s` the rotation goes on with the mean of the two samples around
/// it, as the pipeline propagates a gap, and the block is marked.
pub fn velocity_increments(samples: &[ImuSample], cuts: &[usize], gap_s: f64) -> Vec<Increment> {
    let empty = Increment {
        sum: Vector3::zeros(),
        span: 0.0,
        gap: false,
    };
    let mut out = Vec::with_capacity(cuts.len() + 1);
    let mut dr = Rotation3::identity();
    let mut block = empty;
    let mut next_cut = cuts.iter().copied().peekable();
    for (k, w) in samples.windows(2).enumerate() {
        if next_cut.next_if(|&c| c <= k).is_some() {
            out.push(block);
            block = empty;
        }
        let dt = w[1].t - w[0].t;
        let gyro = if dt > gap_s {
            block.gap = true;
            0.5 * (w[0].gyro + w[1].gyro)
        } else {
            block.sum += dr * w[0].acc * dt;
            w[0].gyro
        };
        dr *= So3::exp(&(gyro * dt));
        block.span += dt;
    }
    out.push(block);
    out.extend(next_cut.map(|_| empty));
    out
}

/// An initial state given from outside for the vehicle (ground truth in evaluations): its
/// attitude `rot` (vehicle → world), velocity and position. Biases zero, with the "no stop seen
/// yet" uncertainties.
///
/// The IMU's attitude is the vehicle's through the mounting's start value, and is as uncertain
/// as the mounting is (fully correlated). A [`Levelling`] then tells the filter where the IMU's
/// "up" is, as a stop would, through one update ([`Iekf::update_tilt`]): the IMU's tilt
/// and with it the mounting's roll and pitch become known to a few tenths of a degree, the
/// heading about gravity keeps the mounting's prior.
pub fn given_state(
    rot: Rotation3<f64>,
    v: Vector3<f64>,
    p: Vector3<f64>,
    cfg: &InitConfig,
    filter: &FilterConfig,
    level: Option<&Levelling>,
) -> (NavState, Cov) {
    let mounting = &filter.mounting;
    let mount = mounting.rotation();
    let imu = rot * mount;
    let x = NavState {
        chi: Se23::new(imu, v, p),
        gyro_bias: Vector3::zeros(),
        acc_bias: Vector3::zeros(),
        mount,
        slip: filter.slip.start(),
    };
    let mut cov = Cov::zeros();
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
    set_slip_prior(&mut cov, filter);
    if !mounting.estimated() {
        // The paper's filter: the IMU's x axis is the direction of travel, and v is left
        // independent of ξ_R (body-frame velocity known), as AI-IMU starts. Tied to the
        // world, a truth velocity would say where the IMU points, and y_up would tilt the
        // IMU by the OXTS frame's 0.3–0.7° off the track (41 KITTI drives: 3.46 % t_rel
        // tied against 3.28 %). The position has no such reason: it is tied.
        tie_to_world(&mut cov, &Vector3::zeros(), &p);
        return (x, cov);
    }
    let prior = Matrix3::identity() * mounting.prior_deg.to_radians().powi(2);
    let Some(l) = level else {
        // The truth's attitude is the vehicle's: the IMU's is off by the whole mounting.
        add_mounting_prior(&mut cov, &imu, &prior, &Matrix3::identity());
        tie_to_world(&mut cov, &v, &p);
        return (x, cov);
    };
    // The IMU's attitude is as uncertain as the mounting makes it, uncorrelated at first.
    // Its tilt is then pinned by the velocity increments, which do not depend on how the
    // truth defines its frame, and the truth tells the vehicle's heading and roll: the IMU's
    // differ from them by the mounting's yaw and roll. Not its pitch: a truth frame need not
    // be the one in which the vehicle's velocity points forward (KITTI's OXTS frame is
    // 0.3–0.7° nose-up of the direction of travel), and pitch is what the zero-vertical-
    // velocity updates measure best.
    // The IMU's heading is not known at all until the vehicle's is tied to it below (through
    // the mounting's yaw, which keeps its prior): 10× the prior, wide but still linear.
    let wide = prior[(0, 0)].max(cfg.sigma_roll_pitch.powi(2));
    set_diag(&mut cov, ROT, [wide, wide, 100.0 * wide]);
    set_diag(&mut cov, MOUNT, [prior[(0, 0)]; 3]);
    tie_to_world(&mut cov, &v, &p);
    let mut f = Iekf::new(x, cov, *filter);
    // A tilt of several degrees is too far for one linearised update: the same measurement
    // in steps, each with its share of the information (noise × √steps), re-linearised in
    // between (a recursive update).
    let steps = 4.0_f64;
    for _ in 0..steps as usize {
        f.update_tilt(&l.imu, &l.world, LEVELLING_SIGMA * steps.sqrt());
    }
    let forward = rot * Vector3::x();
    let forward = Vector3::new(forward.x, forward.y, 0.0)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    f.update_vehicle_attitude(
        &rot,
        &[
            (Vector3::z(), cfg.sigma_yaw),
            (forward, cfg.sigma_roll_pitch),
        ],
    );
    (f.x, f.p)
}

/// The slip model's prior: (d, k) uncorrelated with the rest.
pub fn set_slip_prior(p: &mut Cov, filter: &FilterConfig) {
    for (i, v) in filter.slip.prior_variances().into_iter().enumerate() {
        p[(LEVER + i, LEVER + i)] = v;
    }
}

/// The uncalibrated start beside a given state `(x, cov)` of [`given_state`]: the same state
/// with the gyro and accelerometer bias priors widened to `cfg`'s uncalibrated ones. (The
/// bias rows of a given start are uncorrelated with the rest, the levelling included, so the
/// diagonal is all there is to change.)
pub fn uncalibrated(given: &(NavState, Cov), cfg: &InitConfig) -> (NavState, Cov) {
    let (x, mut cov) = *given;
    set_diag(
        &mut cov,
        BG,
        cfg.uncalibrated_gyro_bias_sigma.map(|s| s * s),
    );
    set_diag(
        &mut cov,
        BA,
        [cfg.uncalibrated_acc_bias_sigma * cfg.uncalibrated_acc_bias_sigma; 3],
    );
    (x, cov)
}

fn set_diag(p: &mut Cov, at: usize, d: [f64; 3]) {
    for (k, v) in d.into_iter().enumerate() {
        p[(at + k, at + k)] = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::iekf::ImuInput;
    use crate::nav::imu::{ImuSample, MotionFlags, GRAVITY};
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
        let (x, p) = a.initial_state(
            1.0,
            Vector3::new(1.0, 2.0, 3.0),
            &cfg,
            &FilterConfig::default(),
        );
        // 150 samples of 0.01 m/s² noise: the mean tilts by ~1e-4 rad.
        assert_relative_eq!(x.chi.rot.matrix(), truth.matrix(), epsilon = 1e-3);
        assert_relative_eq!(x.gyro_bias, bias, epsilon = 3e-4);
        assert!(p.cholesky().is_some());
    }

    fn deg(r: f64, p: f64, y: f64) -> Rotation3<f64> {
        Rotation3::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians())
    }

    #[test]
    fn velocity_increment_follows_the_gyro_through_a_turn() {
        // A quarter turn at constant rate in 1 s; in the world the specific force is constant.
        let rate = std::f64::consts::FRAC_PI_2;
        let world = Vector3::new(0.5, -0.2, 9.81);
        let samples: Vec<ImuSample> = (0..=1000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let r = Rotation3::from_euler_angles(0.0, 0.0, rate * t);
                ImuSample::new(t, Vector3::new(0.0, 0.0, rate), r.inverse() * world)
            })
            .collect();
        let (sum, span) = velocity_increment(&samples);
        assert!((span - 1.0).abs() < 1e-12);
        // In the frame of the first sample, which is the world's here.
        assert!((sum - world).norm() < 2e-3, "{sum}");
    }

    #[test]
    fn velocity_increments_split_the_window_and_mark_a_gap() {
        // 1 s at 100 Hz turning at 0.5 rad/s, with 0.3 s missing after 0.4 s.
        let world = Vector3::new(0.3, 0.1, 9.81);
        let times: Vec<f64> = (0..=100)
            .map(|k| k as f64 * 0.01)
            .filter(|t| !(0.405..0.7).contains(t))
            .collect();
        let samples: Vec<ImuSample> = times
            .iter()
            .map(|&t| {
                let r = Rotation3::from_euler_angles(0.0, 0.0, 0.5 * t);
                ImuSample::new(t, Vector3::new(0.0, 0.0, 0.5), r.inverse() * world)
            })
            .collect();
        let cut_at = |t: f64| samples.iter().position(|s| s.t >= t - 1e-9).expect("cut");
        let cuts = [cut_at(0.2), cut_at(0.7), cut_at(0.9)];
        let blocks = velocity_increments(&samples, &cuts, 0.05);
        assert_eq!(blocks.len(), 4);
        let gaps: Vec<bool> = blocks.iter().map(|b| b.gap).collect();
        assert_eq!(gaps, [false, true, false, false]);
        // The blocks without a gap are the world's specific force over their span, in the
        // first sample's frame (the world's here), through the turn and across the gap.
        for b in blocks.iter().filter(|b| !b.gap) {
            assert!((b.sum - world * b.span).norm() < 2e-2 * b.span, "{b:?}");
        }
        let total: f64 = blocks.iter().map(|b| b.span).sum();
        assert!((total - 1.0).abs() < 1e-12);
        // The block with the gap holds only what was measured (0.2 s … 0.4 s and the held
        // sample skipped), and a whole-window increment with no gap limit equals the sum.
        let (whole, span) = velocity_increment(&samples);
        let sum: Vector3<f64> = blocks.iter().map(|b| b.sum).sum();
        assert!((span - 1.0).abs() < 1e-12);
        let held = (whole - sum).norm();
        assert!(held > 1.0, "the held sample over the gap: {held}");
    }

    #[test]
    fn a_truth_start_levels_a_mounted_imu_and_ties_roll_and_heading_to_the_vehicle() {
        let cfg = InitConfig::default();
        let filter = FilterConfig::default();
        let vehicle = deg(1.0, -2.0, 30.0);
        let true_mount = deg(2.0, -3.0, 4.0);
        let imu = vehicle * true_mount;
        // One second of cruise, no rotation. (Braking or a turn would tilt this vector: the
        // IMU's tilt about its horizontal part then mixes with its heading, which the mounting's
        // yaw makes uncertain, and the levelling leaves that part to the later updates.)
        let world = -GRAVITY;
        let level = Levelling {
            imu: imu.inverse() * world,
            world,
        };
        let v = vehicle * Vector3::new(10.0, 0.0, 0.0);
        let (x, p) = given_state(vehicle, v, Vector3::zeros(), &cfg, &filter, Some(&level));
        // The IMU's "up" is its own, to the levelling's accuracy (0.05 m/s on 9.8 m/s).
        let up = |r: &Rotation3<f64>| r.inverse() * Vector3::z();
        let tilt = up(&x.chi.rot).angle(&up(&imu)).to_degrees();
        assert!(tilt < 0.05, "{tilt}°");
        // The vehicle keeps the truth's heading and roll; its pitch is left to the updates.
        let (vr, _, vy) = x.vehicle_attitude().euler_angles();
        assert!(
            (vr - 1f64.to_radians()).abs() < 0.05f64.to_radians(),
            "{vr}"
        );
        assert!(
            (vy - 30f64.to_radians()).abs() < 0.05f64.to_radians(),
            "{vy}"
        );
        // So the mounting's roll is known, its pitch and yaw keep their prior.
        let (mr, _, _) = x.mount.euler_angles();
        // (To second order: Euler roll is not quite the rotation about the forward axis.)
        assert!((mr - 2f64.to_radians()).abs() < 0.3f64.to_radians(), "{mr}");
        let s = |i: usize| p[(MOUNT + i, MOUNT + i)].sqrt().to_degrees();
        assert!(
            s(0) < 1.0 && s(1) > 4.0 && s(2) > 4.0,
            "{} {} {}",
            s(0),
            s(1),
            s(2)
        );
        assert!(p.cholesky().is_some());
        // The velocity is the truth's, in the world frame: levelling turned the IMU by the
        // mounting's 3.6° of tilt, not the velocity with it.
        assert!((x.chi.v - v).norm() < 1e-3, "{}", x.chi.v - v);
        // So the IMU's own velocity shows the mounting's pitch, which two seconds of y_up
        // (the car cruising, level) then finds, without waiting for a speed change.
        let mut f = Iekf::new(x, p, filter);
        let u = ImuInput {
            gyro: Vector3::zeros(),
            acc: imu.inverse() * -GRAVITY,
        };
        let cruise = MotionFlags {
            vel: false,
            ang: true,
            lat: true,
            up: true,
        };
        for _ in 0..200 {
            f.propagate(&u, 0.01, cruise);
            f.update(&u, cruise);
        }
        // (Within 0.35°, inside the mounting's 1.2° σ there. With y_up's pitch model a forward
        // accelerometer bias also reads as squat, so the accelerometer's bias shares y_up's
        // information: the paper's y_up, q = 0, gets 0.17°.)
        let (_, mp, _) = f.x.mount.euler_angles();
        assert!(
            (mp + 3f64.to_radians()).abs() < 0.35f64.to_radians(),
            "{mp}"
        );
        // Without a levelling, the truth's attitude is the vehicle's and the IMU's is off by
        // the whole mounting: the start value is the vehicle's, with the prior correlated.
        let (x, p) = given_state(vehicle, v, Vector3::zeros(), &cfg, &filter, None);
        assert!((x.chi.rot.matrix() - vehicle.matrix()).amax() < 1e-12);
        let c = p[(ROT, MOUNT)] / (p[(ROT, ROT)] * p[(MOUNT, MOUNT)]).sqrt();
        assert!(c.abs() > 0.5, "correlation {c}");
        assert!(p.cholesky().is_some());
    }

    /// 1.5 s at rest, ending at 2 s, for an IMU of attitude `imu` with no gyro bias.
    fn at_rest(imu: &Rotation3<f64>) -> Alignment {
        Alignment {
            t_end: 2.0,
            duration_s: 1.5,
            samples: 150,
            mean_acc: imu.inverse() * -GRAVITY,
            mean_gyro: Vector3::zeros(),
        }
    }

    #[test]
    fn a_stop_start_gives_the_vehicle_the_heading_through_the_configured_mounting() {
        let cfg = InitConfig::default();
        let mut filter = FilterConfig::default();
        filter.mounting.rpy_deg = [0.0, 0.0, 6.0];
        let imu = deg(0.5, -1.0, 46.0);
        let al = at_rest(&imu);
        let (x, p) = al.initial_state(40f64.to_radians(), Vector3::zeros(), &cfg, &filter);
        // Roll and pitch from gravity, heading about 40° + the mounting's 6°.
        let up = |r: &Rotation3<f64>| r.inverse() * Vector3::z();
        assert!(up(&x.chi.rot).angle(&up(&imu)) < 1e-9);
        assert!(
            x.chi.rot.angle_to(&imu) < 1e-3,
            "{}",
            x.chi.rot.angle_to(&imu)
        );
        let (_, _, vy) = x.vehicle_attitude().euler_angles();
        assert!((vy - 40f64.to_radians()).abs() < 1e-9);
        // Only the heading is correlated with the mounting.
        assert!(p[(ROT + 2, MOUNT + 2)].abs() > 0.5 * p[(MOUNT + 2, MOUNT + 2)]);
        assert!(p[(ROT, MOUNT)].abs() < 1e-12 && p[(ROT + 1, MOUNT + 1)].abs() < 1e-12);
        assert!(p.cholesky().is_some());
    }

    /// Fix the vehicle's heading to `yaw_deg` (one tight update) and check that the filter
    /// turned to it without moving from `at`.
    fn heading_fix_keeps_the_position(f: &mut Iekf, yaw_deg: f64, at: &Vector3<f64>, what: &str) {
        f.update_vehicle_attitude(&deg(0.0, 0.0, yaw_deg), &[(Vector3::z(), 1e-3)]);
        let (_, _, yaw) = f.x.vehicle_attitude().euler_angles();
        assert!(
            (yaw.to_degrees() - yaw_deg).abs() < 0.1,
            "{what}: {}",
            yaw.to_degrees()
        );
        assert!(
            (f.x.chi.p - at).norm() < 0.01,
            "{what}: moved by {}",
            f.x.chi.p - at
        );
    }

    #[test]
    fn a_truth_start_far_from_the_origin_keeps_its_position_through_a_heading_fix() {
        // With the mounting estimated and held (the paper's filter) alike.
        let cfg = InitConfig::default();
        let vehicle = deg(0.0, 0.0, 30.0);
        let v = vehicle * Vector3::new(10.0, 0.0, 0.0);
        let at = Vector3::new(-800.0, 2500.0, 5.0);
        for prior_deg in [5.0, 0.0] {
            let mut filter = FilterConfig::default();
            filter.mounting.prior_deg = prior_deg;
            let (x, p) = given_state(vehicle, v, at, &cfg, &filter, None);
            let what = format!("prior {prior_deg}°");
            heading_fix_keeps_the_position(&mut Iekf::new(x, p, filter), 32.0, &at, &what);
        }
    }

    #[test]
    fn a_heading_fix_after_a_stop_start_far_from_the_origin_leaves_the_position_alone() {
        // Re-initialised on a stop 2 km out (after a long gap): the position is known in the
        // world frame, so a correction of the heading turns the vehicle, not its position
        // about the origin (by 2 km × 3° = 105 m, were p tied to R).
        let cfg = InitConfig::default();
        let filter = FilterConfig::default();
        let imu = deg(0.5, -1.0, 40.0);
        let al = at_rest(&imu);
        let at = Vector3::new(1500.0, -1300.0, 20.0);
        let (x, p) = al.initial_state(40f64.to_radians(), at, &cfg, &filter);
        heading_fix_keeps_the_position(&mut Iekf::new(x, p, filter), 43.0, &at, "stop start");
    }
}
