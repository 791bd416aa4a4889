//! The Right-Invariant EKF of RINS-W (paper Sec. IV-C, Appendix B).
//!
//! State x = (R, v, p, b_ω, b_a, R_c, d, k) (eq:x, plus the mounting R_c and the slip model's
//! d, k), with (R, v, p) = χ ∈ SE_2(3). Error e = (ξ, e_b, δφ_c, e_d, e_k) ∈ R²⁰,
//! right-invariant on χ: χ = exp(ξ) χ̂, b = b̂ + e_b, on the right for the mounting:
//! R_c = R̂_c exp(δφ_c), additive for d and k. Propagation is eq:prop1–prop3 with the biases
//! removed from the inputs, the covariance follows the Riccati equation eq:covprop with F and G
//! of Appendix B, and the motion profiles freeze the state (eq:prop4, eq:prop5) and feed the
//! pseudo-measurements eq:y_vel, eq:y_ang, eq:y_lat, eq:y_up.
//!
//! Differences from the paper's text, each checked numerically in the tests below:
//! - When stopped (ẑ^VEL = 1) but rotating, Appendix B zeroes rows 4–9 of F and G. But the
//!   right-invariant errors ξ_v, ξ_p are world-frame quantities tied to R: a gyro error still
//!   moves them by −(v)×R e_bω dt and −(p)×R e_bω dt (the suspension rocks at every stop, and
//!   p is hundreds of metres from the origin). We zero only what the frozen v, p really remove
//!   (the g, a and ξ_v couplings) and keep the gyro columns, so F is the Jacobian of the frozen
//!   dynamics exactly. When ẑ^ANG = 1 too, everything in rows 1–9 is zero, as in the paper.
//! - H is the first-order expansion of the measurement functions in e, `h(x) ≈ h(x̂) + H e`.
//!   The paper's H^VEL second block row and H^ANG carry the opposite sign of its first row
//!   (a sign convention slip); ours is consistent with the innovation `y − h(x̂)`.
//! - Q is the paper's per-sample covariance at its 100 Hz rate; at another dt it is scaled by
//!   `dt_ref / dt` so that the noise per unit of time stays the same (120 Hz WID, 104 Hz comma,
//!   and time gaps get the uncertainty their length deserves).
//! - σ_lat and σ_up are per sample too, and y_lat / y_up are applied at every sample: at 25 Hz
//!   they would say a quarter of what they say at 100 Hz per second, at 200 Hz twice as much.
//!   Their variances are scaled by dt_ref / dt as well (dt: the IMU's average interval), so
//!   the constraint per second is the same at any rate. Measured on the 41 KITTI drives
//!   averaged down to 50 and 25 Hz: t_rel 4.52 → 4.23 % and 4.96 → 4.29 % (at 100 Hz 3.32 →
//!   3.33 %, from KITTI's jittered intervals; 3.49 and 3.57 % since the stop gate has its own
//!   σ, [`Iekf::stop_nis`]). The stop's y_vel and y_ang are not scaled: that made 50 Hz worse
//!   (4.60 %).
//!
//! - The mounting R_c (vehicle ← IMU) is not in the paper. Its zero-lateral and zero-vertical
//!   velocities hold in the vehicle frame, v_c = R_c Rᵀ v, not in the IMU's: an IMU turned by a
//!   few degrees makes them wrong measurements. R_c is a constant (a tiny random walk) that
//!   only y_lat / y_up see, as AI-IMU carries its car-to-IMU rotation. With `prior_deg = 0` it
//!   is held at its configured value and the filter is the paper's.
//! - y_lat holds where the vehicle's lateral velocity is zero, the rear axle, not where the
//!   IMU is: in a turn the IMU sees d ω_z of lateral velocity, plus the tyres' slip k a_y v.
//!   [`SlipConfig`] models both; with d = k = 0 held, y_lat is the paper's.
//! - y_up holds in the vehicle frame only while the tyres neither push nor brake: the body
//!   squats and dives on its suspension, and its velocity turns against it by q f̄_x.
//!   [`PitchConfig`] models it; with q = 0, y_up is the paper's.
//!
//! Nothing here allocates: fixed-size nalgebra matrices, block-structured products.

mod config;
mod state;
mod update;

pub use config::{
    FilterConfig, MeasurementNoise, MountingConfig, PitchConfig, ProcessNoise, SlipConfig,
    SlipReference, SLIP_BOUNDS, SLIP_WALK,
};
pub use state::{
    reorthonormalise, Cov, ErrMatrix, ErrVec, ImuInput, NavState, SlipModel, BA, BG, COMPLIANCE,
    DIM, LEVER, MOUNT, NOISE, POS, ROT, VEL,
};

use super::imu::{MotionFlags, GRAVITY};
use super::lie::{skew, So3};
use nalgebra::{Matrix3, Rotation3, SMatrix, Vector3};

/// The Right-IEKF: state and error covariance.
#[derive(Debug, Clone)]
pub struct Iekf {
    pub x: NavState,
    pub p: Cov,
    cfg: FilterConfig,
    /// The IMU's sample interval, s, as the propagations have seen it (a slow average that
    /// a gap does not move); 0 before the first.
    sample_dt: f64,
    /// Factors on σ_lat² and σ_up² for the next updates ([`Self::set_noise_scale`]).
    noise_scale: NoiseScale,
    /// Σ ln p(r) of every update's innovation r ~ N(0, S) since the start
    /// ([`Self::log_likelihood`]).
    log_likelihood: f64,
    /// The accelerometer's output low-passed for the pitch model ([`PitchConfig`]), IMU frame,
    /// m/s²; `None` before the first sample. Not in the state file: it settles within
    /// `time_constant_s` of a warm start.
    acc_low_pass: Option<Vector3<f64>>,
}

/// Factors on the variances of y_lat and y_up, on top of N: what a learned covariance model
/// ([`crate::covariance`]) says of the instant. 1 / 1 is the paper's fixed N.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseScale {
    pub lat: f64,
    pub up: f64,
}

impl Default for NoiseScale {
    fn default() -> Self {
        Self { lat: 1.0, up: 1.0 }
    }
}

impl Iekf {
    pub fn new(x: NavState, p: Cov, cfg: FilterConfig) -> Self {
        Self {
            x,
            p,
            cfg,
            sample_dt: 0.0,
            noise_scale: NoiseScale::default(),
            log_likelihood: 0.0,
            acc_low_pass: None,
        }
    }

    /// Scale σ_lat² and σ_up² of the updates from now on (held until set again). A factor
    /// that is not finite and positive is taken as 1.
    pub fn set_noise_scale(&mut self, s: NoiseScale) {
        let ok = |x: f64| if x.is_finite() && x > 0.0 { x } else { 1.0 };
        self.noise_scale = NoiseScale {
            lat: ok(s.lat),
            up: ok(s.up),
        };
    }

    /// After propagating across a gap of `dt` s: the inputs there were interpolated, and may
    /// have been off by a constant σ_ω (rad/s) and σ_a (m/s²) all along. The attitude's
    /// variance grows by (σ_ω dt)², the velocity's by (σ_a dt)², the position's by
    /// (σ_a dt²/2)², each axis (world frame, as ξ is).
    pub fn inflate_gap(&mut self, dt: f64, sigma_gyro: f64, sigma_acc: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let add = |p: &mut Cov, at: usize, var: f64| {
            if var.is_finite() && var > 0.0 {
                for i in at..at + 3 {
                    p[(i, i)] += var;
                }
            }
        };
        add(&mut self.p, ROT, (sigma_gyro * dt).powi(2));
        add(&mut self.p, VEL, (sigma_acc * dt).powi(2));
        add(&mut self.p, POS, (0.5 * sigma_acc * dt * dt).powi(2));
    }

    /// The factors [`Self::set_noise_scale`] last set.
    pub fn noise_scale(&self) -> NoiseScale {
        self.noise_scale
    }

    /// How well this filter has predicted its measurements: the sum over all its updates of
    /// ln N(r; 0, S), r the innovation and S = H P Hᵀ + N its predicted covariance. Two filters
    /// started differently on the same samples compare by it (the larger, the better the
    /// data fit the start it was given: a likelihood ratio).
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// One propagation step over `dt` with the inputs of sample n and the flags ẑ_{n+1}
    /// (eq:prop1–prop5, eq:covprop).
    pub fn propagate(&mut self, u: &ImuInput, dt: f64, z: MotionFlags) {
        // Covariance first: F and G are evaluated at the state before the step.
        let (rot, v, p) = (self.x.chi.rot, self.x.chi.v, self.x.chi.p);
        self.propagate_covariance(&rot, &v, &p, dt, z);
        self.x = propagate_state(&self.x, u, dt, z);
        if dt > 0.0 && dt.is_finite() {
            if self.sample_dt == 0.0 {
                self.sample_dt = dt;
            } else if dt < 4.0 * self.sample_dt {
                self.sample_dt += 0.01 * (dt - self.sample_dt);
            }
        }
    }

    /// Low-pass this sample's accelerometer output for the pitch model ([`PitchConfig`]): a
    /// first-order lag of `time_constant_s` at the IMU's average interval, started at the
    /// first sample. The IMU is fixed to the body, so each axis's lag is the body's. A sample
    /// that is not finite leaves it as it was.
    pub(super) fn track_acc(&mut self, u: &ImuInput) {
        if !u.acc.iter().all(|a| a.is_finite()) {
            return;
        }
        let tau = self.cfg.pitch.time_constant_s;
        let gain = if self.sample_dt > 0.0 && tau > 0.0 {
            (self.sample_dt / tau).min(1.0)
        } else {
            1.0
        };
        self.acc_low_pass = Some(
            self.acc_low_pass
                .map_or(u.acc, |prev| prev + (u.acc - prev) * gain),
        );
    }

    /// f̄_x = (R̂_c (ā − b̂_a))_x, the low-passed forward specific force of the pitch model,
    /// m/s² (0 before the first sample); ā the low-passed accelerometer.
    pub fn forward_force(&self) -> f64 {
        self.acc_low_pass
            .map_or(0.0, |a| (self.x.mount * (a - self.x.acc_bias)).x)
    }

    /// θ = q f̄_x, rad: how far the vehicle's velocity now points above its x axis, from the
    /// load on its suspension ([`PitchConfig`]).
    pub fn velocity_pitch(&self) -> f64 {
        self.cfg.pitch.compliance_deg_per_mps2.to_radians() * self.forward_force()
    }

    /// The factor on σ_lat² and σ_up² at the IMU's rate: dt_ref / dt, so that y_lat and y_up
    /// say as much per second at 25 Hz as at 200 Hz (see the module doc); 1 before the first
    /// propagation.
    pub fn lat_up_variance_scale(&self) -> f64 {
        if self.sample_dt > 0.0 {
            (self.cfg.process.dt_ref / self.sample_dt).clamp(0.1, 10.0)
        } else {
            1.0
        }
    }

    /// Dense F and G of Appendix B at the current state (reference form; the filter itself
    /// uses the block-structured products). Columns of G: w_ω, w_a, w_bω, w_ba, and the
    /// mounting's walk w_c (zero when the mounting is held).
    pub fn jacobians(&self, dt: f64, z: MotionFlags) -> (ErrMatrix, SMatrix<f64, DIM, NOISE>) {
        let r = *self.x.chi.rot.matrix();
        let vr = skew(&self.x.chi.v) * r;
        let pr = skew(&self.x.chi.p) * r;
        let i3 = Matrix3::identity();
        let mut a = Cov::zeros();
        let mut g = SMatrix::<f64, DIM, NOISE>::zeros();
        if !z.ang {
            // Everything the gyro error does; it also moves ξ_v, ξ_p while stopped.
            a.fixed_view_mut::<3, 3>(ROT, BG).copy_from(&-r);
            a.fixed_view_mut::<3, 3>(VEL, BG).copy_from(&-vr);
            a.fixed_view_mut::<3, 3>(POS, BG).copy_from(&-pr);
            g.fixed_view_mut::<3, 3>(ROT, 0).copy_from(&r);
            g.fixed_view_mut::<3, 3>(VEL, 0).copy_from(&vr);
            g.fixed_view_mut::<3, 3>(POS, 0).copy_from(&pr);
        }
        if !z.vel {
            a.fixed_view_mut::<3, 3>(VEL, ROT)
                .copy_from(&skew(&GRAVITY));
            a.fixed_view_mut::<3, 3>(VEL, BA).copy_from(&-r);
            a.fixed_view_mut::<3, 3>(POS, VEL).copy_from(&i3);
            g.fixed_view_mut::<3, 3>(VEL, 3).copy_from(&r);
        }
        g.fixed_view_mut::<3, 3>(BG, 6).copy_from(&i3);
        g.fixed_view_mut::<3, 3>(BA, 9).copy_from(&i3);
        if self.cfg.mounting.estimated() {
            g.fixed_view_mut::<3, 3>(MOUNT, 12).copy_from(&i3);
        }
        g[(LEVER, 15)] = 1.0;
        g[(COMPLIANCE, 16)] = 1.0;
        (Cov::identity() + a * dt, g * dt)
    }

    /// Q at this dt: the paper's per-sample variances rescaled by dt_ref / dt (see module doc).
    /// The mounting's walk is per √s: its variance over dt is w² dt, so w² / dt here.
    pub fn process_covariance(&self, dt: f64) -> SMatrix<f64, NOISE, NOISE> {
        let q = &self.cfg.process;
        let scale = q.dt_ref / dt;
        let w = self.cfg.mounting.walk_deg_per_sqrt_s.to_radians();
        let d = [
            q.gyro * q.gyro * scale,
            q.acc * q.acc * scale,
            q.gyro_bias * q.gyro_bias * scale,
            q.acc_bias * q.acc_bias * scale,
            w * w / dt,
        ];
        let slip = self.slip_walk();
        SMatrix::<f64, NOISE, NOISE>::from_fn(|i, j| match (i == j, i) {
            (false, _) => 0.0,
            (true, 15) => slip[0] * slip[0] / dt,
            (true, 16) => slip[1] * slip[1] / dt,
            (true, _) => d[i / 3],
        })
    }

    /// P ← F P Fᵀ + G Q Gᵀ with F = I + A dt (Appendix B), computed block by block:
    /// F P Fᵀ = P + dt (A P + (A P)ᵀ) + dt² A (A P)ᵀ, where only the nine navigation rows of A
    /// are non-zero and each is a sum of at most three 3×3 blocks.
    fn propagate_covariance(
        &mut self,
        rot: &Rotation3<f64>,
        v: &Vector3<f64>,
        p: &Vector3<f64>,
        dt: f64,
        z: MotionFlags,
    ) {
        let r = *rot.matrix();
        let blocks = ABlocks {
            r,
            vr: skew(v) * r,
            pr: skew(p) * r,
            z,
        };

        let ap = blocks.apply(&self.p); // A P, 9×20
        let apt = ap.transpose(); // (A P)ᵀ = P Aᵀ, 20×9
        let apat = blocks.apply(&apt); // A P Aᵀ, 9×9

        // In place, and symmetric by construction: the same numbers go into each (i, j) and
        // (j, i) (up to the order of two additions), and A P Aᵀ is symmetrised on its own.
        {
            let mut rows = self.p.fixed_rows_mut::<9>(0);
            rows += ap * dt;
        }
        {
            let mut cols = self.p.fixed_columns_mut::<9>(0);
            cols += apt * dt;
        }
        {
            let sym = (apat + apat.transpose()) * (0.5 * dt * dt);
            let mut nav = self.p.fixed_view_mut::<9, 9>(0, 0);
            nav += sym;
        }
        self.add_process_noise(v, p, dt, z);
    }

    /// P += G Q Gᵀ (Appendix B) in closed form, using R Rᵀ = I:
    /// the gyro noise enters ξ_R, ξ_v, ξ_p through (R, (v)×R, (p)×R), the accelerometer
    /// noise enters ξ_v through R, the bias walks enter e_b directly.
    fn add_process_noise(&mut self, v: &Vector3<f64>, p: &Vector3<f64>, dt: f64, z: MotionFlags) {
        let q = &self.cfg.process;
        // Per-sample variances at dt_ref, rescaled to keep the noise per unit of time.
        let scale = dt * q.dt_ref; // = dt² · (dt_ref / dt)
        let wg = q.gyro * q.gyro * scale;
        let wa = q.acc * q.acc * scale;
        let vx = skew(v);
        let px = skew(p);
        let i3 = Matrix3::identity();
        // Columns removed by the motion profiles: not rotating removes the gyro noise
        // (R frozen, so ξ_R, ξ_v, ξ_p see none of it); stopped removes the accelerometer noise.
        let wg = if z.ang { 0.0 } else { wg };
        let wa = if z.vel { 0.0 } else { wa };

        let rr = i3 * wg;
        let rv = -vx * wg;
        let rp = -px * wg;
        let vv = -vx * vx * wg + i3 * wa;
        let vp = -vx * px * wg;
        let pp = -px * px * wg;

        let slip_walk = self.slip_walk();
        let pm = &mut self.p;
        add_block(pm, ROT, ROT, &rr);
        add_block(pm, ROT, VEL, &rv);
        add_block(pm, VEL, ROT, &rv.transpose());
        add_block(pm, ROT, POS, &rp);
        add_block(pm, POS, ROT, &rp.transpose());
        add_block(pm, VEL, VEL, &vv);
        add_block(pm, VEL, POS, &vp);
        add_block(pm, POS, VEL, &vp.transpose());
        add_block(pm, POS, POS, &pp);
        add_block(pm, BG, BG, &(i3 * (q.gyro_bias * q.gyro_bias * scale)));
        add_block(pm, BA, BA, &(i3 * (q.acc_bias * q.acc_bias * scale)));
        let m = &self.cfg.mounting;
        if m.estimated() {
            let w = m.walk_deg_per_sqrt_s.to_radians();
            add_block(pm, MOUNT, MOUNT, &(i3 * (w * w * dt)));
        }
        for (i, w) in slip_walk.into_iter().enumerate() {
            pm[(LEVER + i, LEVER + i)] += w * w * dt;
        }
    }

    /// Random walk of (d, k) per √s: zero for a held parameter. The load, the tyres and their
    /// pressure change k slowly; d only if the IMU moves.
    fn slip_walk(&self) -> [f64; 2] {
        let s = &self.cfg.slip;
        [
            if s.lever_prior_m > 0.0 {
                SLIP_WALK[0]
            } else {
                0.0
            },
            if s.compliance_prior_deg_per_mps2 > 0.0 {
                SLIP_WALK[1]
            } else {
                0.0
            },
        ]
    }

    /// 1-σ of the vehicle's attitude (R R_cᵀ) about the world axes: its error is
    /// ξ_R − R̂ δφ_c, so its covariance is J P Jᵀ with J = [I, −R̂] on (ξ_R, δφ_c).
    pub fn vehicle_attitude_sigma(&self) -> Vector3<f64> {
        let r = *self.x.chi.rot.matrix();
        let prr = self.p.fixed_view::<3, 3>(ROT, ROT);
        let prm = self.p.fixed_view::<3, 3>(ROT, MOUNT) * r.transpose();
        let pmm = r * self.p.fixed_view::<3, 3>(MOUNT, MOUNT) * r.transpose();
        let c = prr - prm - prm.transpose() + pmm;
        c.diagonal().map(|v| v.max(0.0).sqrt())
    }

    /// The slip angle β = atan2(v_y, v_x) of the vehicle-frame velocity at the configured
    /// reference point ([`SlipConfig::reference`]), and its 1-σ from P, rad; NaN when the
    /// horizontal speed there is below `min_speed`. `gyro` is the
    /// current sample's rate (the velocity at another point than the IMU is v + ω × r).
    /// `no_slip`: y_lat applies at this sample (the detector says the tyres grip), and the
    /// IMU's lateral velocity is taken from the slip model, ω_z (d + k v²), with its σ through
    /// d, k, the gyro bias and the mounting: between its weak updates (N_lat) the state's own
    /// v_y wanders by a few tenths of a degree of β, which is noise to a slip monitor. Where
    /// the detector says the vehicle slides, β is the state's: what the IMU integrates.
    pub fn slip_angle(&self, min_speed: f64, gyro: &Vector3<f64>, no_slip: bool) -> (f64, f64) {
        let reference = self.cfg.slip.reference;
        let v_b = self.x.imu_velocity();
        let rc = *self.x.mount.matrix();
        let w_b = gyro - self.x.gyro_bias;
        let w_c = rc * w_b;
        let r = self.cfg.slip.reference_point(&self.x.slip);
        // The IMU's velocity in the vehicle frame, and its error: R̂_c Rᵀ on ξ_v, −R̂_c (v_b)×
        // on δφ_c.
        let mut v_c = rc * v_b;
        let mut j_v = SMatrix::<f64, 3, DIM>::zeros();
        j_v.fixed_view_mut::<3, 3>(0, VEL)
            .copy_from(&(rc * self.x.chi.rot.matrix().transpose()));
        j_v.fixed_view_mut::<3, 3>(0, MOUNT)
            .copy_from(&(-rc * skew(&v_b)));
        if no_slip {
            // The lateral velocity is the slip model's, ω_z (d + k v_x²): what y_lat asks for,
            // without the lateral drift the inertial integration adds between its updates.
            let (d, k) = (self.x.slip.lever, self.x.slip.compliance);
            let arm = d + k * v_c.x * v_c.x;
            v_c.y = w_c.z * arm;
            let mut row = SMatrix::<f64, 1, DIM>::zeros();
            // ω_c = R̂_c exp(δφ_c)(ω − b̂ − δb): −R̂_c (ω_b)× on δφ_c, −R̂_c on b_ω.
            let wz_mount = (-rc * skew(&w_b)).row(2).into_owned();
            let wz_bias = (-rc).row(2).into_owned();
            row.fixed_view_mut::<1, 3>(0, MOUNT)
                .copy_from(&(wz_mount * arm));
            row.fixed_view_mut::<1, 3>(0, BG)
                .copy_from(&(wz_bias * arm));
            row += j_v.row(0) * (2.0 * k * v_c.x * w_c.z);
            row[(0, LEVER)] = w_c.z;
            row[(0, COMPLIANCE)] = w_c.z * v_c.x * v_c.x;
            j_v.set_row(1, &row);
        }
        let v = v_c + w_c.cross(&r);
        let speed2 = v.x * v.x + v.y * v.y;
        if !(speed2.is_finite() && speed2 > min_speed * min_speed) {
            return (f64::NAN, f64::NAN);
        }
        // ∂β/∂v, then ω × r's error: (r)× R̂_c (ω_b)× on δφ_c, (r)× R̂_c on b_ω, ω × ∂r/∂d on d.
        let g = nalgebra::RowVector3::new(-v.y, v.x, 0.0) / speed2;
        let rx = skew(&r);
        let mut j = g * j_v;
        let mut add = |at: usize, m: Matrix3<f64>| {
            let cur = j.fixed_view::<1, 3>(0, at).into_owned();
            j.fixed_view_mut::<1, 3>(0, at).copy_from(&(cur + g * m));
        };
        add(MOUNT, rx * rc * skew(&w_b));
        add(BG, rx * rc);
        if let SlipReference::RearAxle = reference {
            j[(0, LEVER)] += (g * w_c.cross(&-Vector3::x()))[0];
        }
        let mut var = (j * self.p * j.transpose())[0];
        if no_slip {
            let slip = &self.cfg.slip;
            let lateral_g = w_c.z * v_c.x / -GRAVITY.z;
            let saturation = slip.model_sigma_deg_per_g2.to_radians() * lateral_g * lateral_g;
            var += (g[1] * slip.model_sigma_mps).powi(2) + saturation.powi(2);
        }
        (v.y.atan2(v.x), var.max(0.0).sqrt())
    }

    /// 1-σ of the error-state components (sqrt of the diagonal of P).
    pub fn sigma(&self) -> ErrVec {
        self.p.diagonal().map(|x| x.max(0.0).sqrt())
    }
}

/// The non-zero blocks of A = (F − I)/dt (Appendix B), with the rows the motion profiles
/// zero already removed.
struct ABlocks {
    r: Matrix3<f64>,
    /// (v)× R
    vr: Matrix3<f64>,
    /// (p)× R
    pr: Matrix3<f64>,
    z: MotionFlags,
}

impl ABlocks {
    /// Rows ROT..POS+3 of A·X for any X with 20 rows (A is zero outside them):
    /// row ξ_R: −R X_bω; row ξ_v: (g)× X_R − (v)×R X_bω − R X_ba; row ξ_p: X_v − (p)×R X_bω.
    /// Column by column: a column of X is 20 contiguous numbers (column-major storage), and
    /// each output column is five 3×3 matrix–vector products kept in registers.
    fn apply<const C: usize>(&self, x: &SMatrix<f64, DIM, C>) -> SMatrix<f64, 9, C> {
        let mut out = SMatrix::<f64, 9, C>::zeros();
        let gz = GRAVITY.z;
        for c in 0..C {
            let col = x.column(c);
            let seg = |at: usize| Vector3::new(col[at], col[at + 1], col[at + 2]);
            let xbg = seg(BG);
            let (r, mut v, mut p) = if self.z.ang {
                (Vector3::zeros(), Vector3::zeros(), Vector3::zeros())
            } else {
                (-(self.r * xbg), -(self.vr * xbg), -(self.pr * xbg))
            };
            if !self.z.vel {
                // (g)× X_R with g = (0, 0, g_z) is (−g_z X_R,y, g_z X_R,x, 0).
                let xr = seg(ROT);
                v += Vector3::new(-gz * xr.y, gz * xr.x, 0.0) - self.r * seg(BA);
                p += seg(VEL);
            }
            let mut o = out.column_mut(c);
            for k in 0..3 {
                o[k] = r[k];
                o[3 + k] = v[k];
                o[6 + k] = p[k];
            }
        }
        out
    }
}

/// The state part of one propagation step: eq:prop1–prop3 on the bias-corrected inputs,
/// with eq:prop4 (stopped: v, p frozen) and eq:prop5 (not rotating: R frozen).
pub fn propagate_state(x: &NavState, u: &ImuInput, dt: f64, z: MotionFlags) -> NavState {
    let omega = u.gyro - x.gyro_bias;
    let acc = u.acc - x.acc_bias;
    let (rot, v, p) = (x.chi.rot, x.chi.v, x.chi.p);
    let mut out = *x;
    if !z.vel {
        out.chi.v = v + (rot * acc + GRAVITY) * dt;
        out.chi.p = p + v * dt;
    }
    if !z.ang {
        out.chi.rot = rot * So3::exp(&(omega * dt));
    }
    out
}

#[inline]
fn add_block(p: &mut Cov, row: usize, col: usize, b: &Matrix3<f64>) {
    let mut v = p.fixed_view_mut::<3, 3>(row, col);
    v += b;
}
#[cfg(test)]
mod tests;
