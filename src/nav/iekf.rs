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
//!
//! Nothing here allocates: fixed-size nalgebra matrices, block-structured products.

use super::imu::{MotionFlags, GRAVITY};
use super::lie::{skew, Se23, So3, Tangent9};
use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// Error-state layout (paper Sec. IV-C): ξ_R, ξ_v, ξ_p, e_bω, e_ba, then the mounting δφ_c and
/// the slip model's e_d, e_k.
pub const ROT: usize = 0;
pub const VEL: usize = 3;
pub const POS: usize = 6;
pub const BG: usize = 9;
pub const BA: usize = 12;
/// Mounting error δφ_c: R_c = R̂_c exp(δφ_c), R_c vehicle ← IMU.
pub const MOUNT: usize = 15;
/// Slip model errors: the no-slip point's lever arm, then the cornering compliance.
pub const LEVER: usize = 18;
pub const COMPLIANCE: usize = 19;
/// Dimension of the error state.
pub const DIM: usize = 20;
/// Dimension of the process noise w (w_ω, w_a, w_bω, w_ba, w_c, w_lever, w_compliance).
pub const NOISE: usize = 17;

pub type Cov = SMatrix<f64, DIM, DIM>;
pub type ErrVec = SVector<f64, DIM>;

/// Process noise Q (paper Sec. V-A): white noise on the gyro and the accelerometer, random
/// walk of both biases. Standard deviations per sample at `dt_ref`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessNoise {
    /// σ_ω, rad/s.
    pub gyro: f64,
    /// σ_a, m/s².
    pub acc: f64,
    /// σ_bω, rad/s.
    pub gyro_bias: f64,
    /// σ_ba, m/s².
    pub acc_bias: f64,
    /// Sample interval the σ above refer to, s (the paper's 100 Hz).
    pub dt_ref: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        Self {
            gyro: 0.01,
            acc: 0.2,
            gyro_bias: 0.001,
            acc_bias: 0.02,
            dt_ref: 0.01,
        }
    }
}

/// Pseudo-measurement noise N (paper Sec. V-A), standard deviations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementNoise {
    /// σ_vel,v: body velocity at a stop, m/s.
    pub vel_v: f64,
    /// σ_vel,a: specific force at a stop, m/s².
    pub vel_a: f64,
    /// σ_ang: gyro bias when not rotating, rad/s.
    pub ang: f64,
    /// σ_lat: lateral velocity, m/s, per sample at `dt_ref` ([`Iekf::lat_up_variance_scale`]).
    pub lat: f64,
    /// σ_up: vertical velocity, m/s, per sample at `dt_ref`.
    pub up: f64,
    /// The gate on a detected stop: refused while [`Iekf::stop_nis`] exceeds this, until the
    /// stop is taken (χ²₁ at 0.999 by default; `inf` accepts every stop, as the paper does).
    pub stop_gate_nis: f64,
    /// How far from zero the speed of a car that stands may read in the gate, m/s: the
    /// spread [`Iekf::stop_nis`] allows beyond the filter's own. Not σ_vel,v, the weight the
    /// paper gives the stop's update (1 m/s), which let a stop flagged at 2.8 m/s through.
    pub stop_gate_sigma: f64,
}

impl Default for MeasurementNoise {
    fn default() -> Self {
        Self {
            vel_v: 1.0,
            vel_a: 0.4,
            ang: 0.04,
            lat: 3.0,
            up: 3.0,
            stop_gate_nis: 10.83,
            stop_gate_sigma: 0.5,
        }
    }
}

/// The IMU's mounting in the vehicle, R_c (vehicle ← IMU), and how it is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountingConfig {
    /// Start value, degrees: roll, pitch, yaw, applied as Rz(yaw)·Ry(pitch)·Rx(roll).
    pub rpy_deg: [f64; 3],
    /// Prior 1-σ of each angle about the start value, degrees (0: held at `rpy_deg`).
    pub prior_deg: f64,
    /// Random walk of each angle, degrees per √s (the IMU may shift in its bracket).
    pub walk_deg_per_sqrt_s: f64,
}

impl Default for MountingConfig {
    fn default() -> Self {
        Self {
            rpy_deg: [0.0; 3],
            prior_deg: 5.0,
            walk_deg_per_sqrt_s: 1e-3,
        }
    }
}

impl MountingConfig {
    /// The start value as a rotation.
    pub fn rotation(&self) -> Rotation3<f64> {
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        Rotation3::from_euler_angles(r, p, y)
    }

    /// Whether the mounting is estimated.
    pub fn estimated(&self) -> bool {
        self.prior_deg > 0.0
    }
}

/// The vehicle's lateral velocity where the IMU is, for y_lat: v_lat = ω_z (d + k v_fwd²) in
/// the vehicle frame. d is how far the IMU sits ahead of the point whose lateral velocity is
/// zero in a turn (the rear axle, for a car whose rear wheels do not steer), k how much the
/// tyres slip per unit of centripetal acceleration ω_z v_fwd (rad per m/s², negative: the car
/// slides out of the turn). The gyro's ω_z v_fwd stands in for the lateral acceleration: the
/// accelerometer's carries the vibration, and the road's bank. The paper's y_lat is d = k = 0.
/// Both are estimated (two more error states) unless their prior σ is 0; what they give is the
/// slip angle the gateway reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlipConfig {
    /// Start value of d, m (the IMU's distance ahead of the rear axle, when known).
    pub lever_m: f64,
    /// Start value of k, degrees of slip per m/s² of centripetal acceleration. The default is
    /// a passenger car's: its rear tyres slip outward by a/(g c), with c ≈ 17 /rad of cornering
    /// stiffness per load (12–20 for road tyres), −0.34°/(m/s²). Every car slides out of its
    /// turns; 0 would say it does not.
    pub compliance_deg_per_mps2: f64,
    /// Prior 1-σ of d, m (0: held).
    pub lever_prior_m: f64,
    /// Prior 1-σ of k, degrees per m/s² (0: held).
    pub compliance_prior_deg_per_mps2: f64,
    /// Where the reported slip angle is taken.
    pub reference: SlipReference,
    /// The point of `reference = "offset"`, m from the IMU in the vehicle frame.
    pub reference_offset_m: [f64; 3],
    /// How far the true lateral velocity strays from the slip model while the detector says
    /// the tyres grip, 1-σ, m/s: part of the reported slip angle's σ there (the profile's own
    /// threshold is 0.1 m/s; KITTI's truth strays by 0.15–0.35° of β from the model, 0.05 m/s
    /// at 10 m/s).
    pub model_sigma_mps: f64,
    /// How far the slip angle strays from the slip model as the tyres near their grip, 1-σ,
    /// degrees per g² of centripetal acceleration: the model is linear in it, a tyre is not.
    /// A brush tyre's slip grows by a²/(3 μ c) beyond linear (rad, a in g, μ the grip, c the
    /// cornering stiffness per load): 1.25°/g² at μ = 0.9, c = 17 /rad, a typical car's
    /// ([`crate::sim::tyre`]). Added to `model_sigma_mps` in quadrature.
    pub model_sigma_deg_per_g2: f64,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self {
            lever_m: 0.0,
            compliance_deg_per_mps2: -0.34,
            lever_prior_m: 1.0,
            compliance_prior_deg_per_mps2: 0.5,
            reference: SlipReference::Imu,
            reference_offset_m: [0.0; 3],
            model_sigma_mps: 0.05,
            model_sigma_deg_per_g2: 1.25,
        }
    }
}

impl SlipConfig {
    /// The slip angle's reference point from the IMU, vehicle frame, m.
    pub fn reference_point(&self, model: &SlipModel) -> Vector3<f64> {
        match self.reference {
            SlipReference::Imu => Vector3::zeros(),
            SlipReference::RearAxle => Vector3::new(-model.lever, 0.0, 0.0),
            SlipReference::Offset => Vector3::from(self.reference_offset_m),
        }
    }

    /// The start values, in the state's units.
    pub fn start(&self) -> SlipModel {
        SlipModel {
            lever: self.lever_m,
            compliance: self.compliance_deg_per_mps2.to_radians(),
        }
    }

    /// Prior variances of (d, k), in the state's units.
    pub fn prior_variances(&self) -> [f64; 2] {
        [
            self.lever_prior_m.powi(2),
            self.compliance_prior_deg_per_mps2.to_radians().powi(2),
        ]
    }
}

/// Where the slip angle is reported.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SlipReference {
    /// The IMU's position (projected on the vehicle's axes: the vehicle frame).
    #[default]
    Imu,
    /// The rear axle: d behind the IMU, d as the slip model has it (estimated or configured).
    /// There β is the tyres' slip alone, k ω_z v.
    RearAxle,
    /// A point at `reference_offset_m` from the IMU in the vehicle frame (x forward, y left, z
    /// up), m.
    Offset,
}

/// Random walk of the slip model's (d, k): m per √s, rad per m/s² per √s.
pub const SLIP_WALK: [f64; 2] = [1e-3, 1e-5];

/// Largest |d| (m) and |k| (rad per m/s², 1°) the slip model may take.
pub const SLIP_BOUNDS: [f64; 2] = [5.0, 0.017_453_292_519_943_295];

/// The filter's parameters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    pub process: ProcessNoise,
    pub measurement: MeasurementNoise,
    pub mounting: MountingConfig,
    pub slip: SlipConfig,
}

/// The slip model's parameters ([`SlipConfig`]): d in m, k in rad per m/s².
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SlipModel {
    pub lever: f64,
    pub compliance: f64,
}

/// The estimated state x̂ (eq:x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// χ = (R, v, p): attitude body → world, world velocity, world position.
    pub chi: Se23,
    pub gyro_bias: Vector3<f64>,
    pub acc_bias: Vector3<f64>,
    /// R_c: the IMU's mounting, vehicle ← IMU.
    pub mount: Rotation3<f64>,
    /// The lateral velocity model of y_lat.
    pub slip: SlipModel,
}

impl NavState {
    /// Velocity in the IMU frame, Rᵀ v.
    pub fn imu_velocity(&self) -> Vector3<f64> {
        self.chi.rot.inverse() * self.chi.v
    }

    /// Velocity in the vehicle frame, R_c Rᵀ v (forward, lateral, up): what y_lat and y_up
    /// constrain, and what the gateway reports.
    pub fn vehicle_velocity(&self) -> Vector3<f64> {
        self.mount * self.imu_velocity()
    }

    /// Attitude of the vehicle, vehicle → world: R R_cᵀ.
    pub fn vehicle_attitude(&self) -> Rotation3<f64> {
        self.chi.rot * self.mount.inverse()
    }

    /// The lateral velocity the slip model gives at the IMU, m/s: ω_z (d + k v_fwd²).
    pub fn model_lateral_velocity(&self, u: &ImuInput) -> f64 {
        let w_z = (self.mount * (u.gyro - self.gyro_bias)).z;
        let v = self.vehicle_velocity().x;
        w_z * (self.slip.lever + self.slip.compliance * v * v)
    }
}

/// The IMU inputs of one propagation step (ω^IMU_n, a^IMU_n), held over dt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    pub gyro: Vector3<f64>,
    pub acc: Vector3<f64>,
}

/// The Right-IEKF: state and error covariance.
#[derive(Debug, Clone)]
pub struct Iekf {
    pub x: NavState,
    pub p: Cov,
    cfg: FilterConfig,
    /// The IMU's sample interval, s, as the propagations have seen it (a slow average that
    /// a gap does not move); 0 before the first.
    sample_dt: f64,
}

impl Iekf {
    pub fn new(x: NavState, p: Cov, cfg: FilterConfig) -> Self {
        Self {
            x,
            p,
            cfg,
            sample_dt: 0.0,
        }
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
    pub fn jacobians(&self, dt: f64, z: MotionFlags) -> (Cov, SMatrix<f64, DIM, NOISE>) {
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

    /// The update step (eq:gain–eq:upcov) with the pseudo-measurements of the detected
    /// profiles, stacked: y_vel (6 rows) or y_lat / y_up (1 row each, skipped when stopped),
    /// and y_ang (3 rows). `u` holds the IMU sample of this instant (ω^IMU, a^IMU).
    /// Returns the number of measurement rows used (0: no update).
    pub fn update(&mut self, u: &ImuInput, z: MotionFlags) -> usize {
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut n = SVector::<f64, 9>::zeros();
        let m = self.stack_measurements(u, z, &mut h, &mut r, &mut n);
        // The column blocks of e that H touches (ROT, VEL, POS, BG, BA, MOUNT, and the slip
        // model's two): the products with H skip the others.
        let lat_up = !z.vel && (z.lat || z.up);
        let lat = !z.vel && z.lat;
        let blocks = [
            z.vel,
            z.vel || lat_up,
            false,
            z.ang || lat,
            z.vel,
            lat_up && self.cfg.mounting.estimated(),
            lat,
        ];
        match m {
            0 => {}
            1 => self.update_rows::<1>(&h, &r, &n, &blocks),
            2 => self.update_rows::<2>(&h, &r, &n, &blocks),
            3 => self.update_rows::<3>(&h, &r, &n, &blocks),
            4 => self.update_rows::<4>(&h, &r, &n, &blocks),
            5 => self.update_rows::<5>(&h, &r, &n, &blocks),
            6 => self.update_rows::<6>(&h, &r, &n, &blocks),
            9 => self.update_rows::<9>(&h, &r, &n, &blocks),
            _ => unreachable!("stack_measurements yields 0–6 or 9 rows"),
        }
        m
    }

    /// How plausible a stop is now: the forward speed e ᵀ v̂ (e the vehicle's forward axis,
    /// world frame) against its variance, (eᵀv̂)² / (eᵀ P_vv e + σ_gate²), one degree of
    /// freedom, to compare with `stop_gate_nis`; σ_gate is `stop_gate_sigma`. A car that the
    /// filter sees moving forward at several m/s, with a speed it is sure of, cannot be
    /// standing still a moment later. (Only the forward row: across the car, ξ_v also holds
    /// the heading's uncertainty times the speed, which says nothing about whether the car
    /// moves.) With σ_gate = 0.5 m/s and the default bound, no stop slower than
    /// 0.5 · √10.83 ≈ 1.65 m/s is ever refused; a filter unsure of its speed refuses less.
    pub fn stop_nis(&self) -> f64 {
        let e = self.x.vehicle_attitude() * Vector3::x();
        let speed = e.dot(&self.x.chi.v);
        let pv = self.p.fixed_view::<3, 3>(VEL, VEL);
        let s = (e.transpose() * pv * e)[0] + self.cfg.measurement.stop_gate_sigma.powi(2);
        speed * speed / s
    }

    /// A one-off update of the tilt: the IMU-frame vector `body` is `world` in the world
    /// frame, R body = world, each axis with σ `sigma`. Used by a truth start to level an IMU
    /// that starts moving ([`crate::nav::init::Levelling`]); the mounting follows through its
    /// correlation with the attitude.
    ///
    /// The vector's length says nothing about R: the two rows kept are the directions
    /// perpendicular to it. When `world` is not vertical (a start in a turn), a heading error
    /// also moves it, along n = e_z × world: that row gets the heading's variance added and
    /// no heading column, so the update never turns the heading, whose error would drift the
    /// position (and a truth velocity a few cm/s off would turn it by a degree).
    pub fn update_tilt(&mut self, body: &Vector3<f64>, world: &Vector3<f64>, sigma: f64) {
        let seen = self.x.chi.rot * body;
        let Some(u) = seen.try_normalize(1e-9) else {
            return;
        };
        let n = Vector3::z()
            .cross(&u)
            .try_normalize(1e-6)
            .unwrap_or_else(Vector3::x);
        let b = u.cross(&n);
        let mut dtheta = -skew(&seen); // ∂(R body)/∂ξ_R
        dtheta.column_mut(2).fill(0.0);
        let heading_var = self.p[(ROT + 2, ROT + 2)].max(0.0) * seen.xy().norm_squared();
        let innovation = world - seen;
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut noise = SVector::<f64, 9>::zeros();
        for (row, (dir, extra)) in [(n, heading_var), (b, 0.0)].into_iter().enumerate() {
            h.fixed_view_mut::<1, 3>(row, ROT)
                .copy_from(&(dir.transpose() * dtheta));
            r[row] = dir.dot(&innovation);
            noise[row] = sigma * sigma + extra;
        }
        self.update_rows::<2>(
            &h,
            &r,
            &noise,
            &[true, false, false, false, false, false, false],
        );
    }

    /// A one-off update: the vehicle's attitude (R R_cᵀ) about each given world axis is that
    /// of `truth`, with its σ (rad). Its world-frame error is ξ_R − R̂ δφ_c, so this ties the
    /// IMU's attitude to the mounting about those axes (a truth start: the truth is the
    /// vehicle's, the IMU's differs by the mounting).
    pub fn update_vehicle_attitude(
        &mut self,
        truth: &Rotation3<f64>,
        axes: &[(Vector3<f64>, f64)],
    ) {
        let e = So3::log(&(truth * self.x.vehicle_attitude().inverse()));
        let r_hat = *self.x.chi.rot.matrix();
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut noise = SVector::<f64, 9>::zeros();
        for (row, (axis, sigma)) in axes.iter().take(2).enumerate() {
            h.fixed_view_mut::<1, 3>(row, ROT)
                .copy_from(&axis.transpose());
            h.fixed_view_mut::<1, 3>(row, MOUNT)
                .copy_from(&(-axis.transpose() * r_hat));
            r[row] = axis.dot(&e);
            noise[row] = sigma * sigma;
        }
        let blocks = [true, false, false, false, false, true, false];
        match axes.len() {
            0 => {}
            1 => self.update_rows::<1>(&h, &r, &noise, &blocks),
            _ => self.update_rows::<2>(&h, &r, &noise, &blocks),
        }
    }

    /// Fill H, the innovation y − h(x̂) and the noise variances for the active profiles.
    fn stack_measurements(
        &self,
        u: &ImuInput,
        z: MotionFlags,
        h: &mut SMatrix<f64, 9, DIM>,
        r: &mut SVector<f64, 9>,
        n: &mut SVector<f64, 9>,
    ) -> usize {
        let mn = &self.cfg.measurement;
        let lat_up_scale = self.lat_up_variance_scale();
        let rt = self.x.chi.rot.matrix().transpose();
        let v_body = rt * self.x.chi.v;
        let mut m = 0;
        if z.vel {
            // eq:y_vel: Rᵀv = 0 and b_a − Rᵀg = a^IMU.
            h.fixed_view_mut::<3, 3>(m, VEL).copy_from(&rt);
            r.fixed_rows_mut::<3>(m).copy_from(&-v_body);
            n.fixed_rows_mut::<3>(m).fill(mn.vel_v * mn.vel_v);
            m += 3;
            h.fixed_view_mut::<3, 3>(m, ROT)
                .copy_from(&(-rt * skew(&GRAVITY)));
            h.fixed_view_mut::<3, 3>(m, BA)
                .copy_from(&Matrix3::identity());
            let predicted = self.x.acc_bias - rt * GRAVITY;
            r.fixed_rows_mut::<3>(m).copy_from(&(u.acc - predicted));
            n.fixed_rows_mut::<3>(m).fill(mn.vel_a * mn.vel_a);
            m += 3;
        } else {
            // eq:y_lat, eq:y_up in the vehicle frame: rows 2 and 3 of v_c = R_c Rᵀ v. With
            // R_c = R̂_c exp(δφ_c), v_c ≈ R̂_c Rᵀ v̂ + R̂_c Rᵀ ξ_v − R̂_c (Rᵀv̂)× δφ_c (the ξ_R
            // terms cancel, as in the paper's H^VEL).
            let rc = *self.x.mount.matrix();
            let h_vel = rc * rt;
            let h_mount = -rc * skew(&v_body);
            let v_c = rc * v_body;
            let estimated = self.cfg.mounting.estimated();
            if z.lat {
                // y_lat against the slip model: v_c,y − ω_c,z (d + k v_c,x²) = 0, with
                // ω_c = R_c (ω − b_ω) ([`SlipConfig`]).
                let w_b = u.gyro - self.x.gyro_bias;
                let w_z = (rc * w_b).z;
                let SlipModel {
                    lever: d,
                    compliance: k,
                } = self.x.slip;
                let reach = d + k * v_c.x * v_c.x;
                // ∂(ω_z k v_x²)/∂v_x. Not used while the forward speed is uncertain: the model
                // is then a poor witness of it, and the product k v_x² is far from linear.
                let speed_known = self.p[(VEL, VEL)] + self.p[(VEL + 1, VEL + 1)] < 0.1;
                let dvx = if speed_known {
                    2.0 * k * w_z * v_c.x
                } else {
                    0.0
                };
                h.fixed_view_mut::<1, 3>(m, VEL)
                    .copy_from(&(h_vel.row(1) - h_vel.row(0) * dvx));
                if estimated {
                    let hm =
                        h_mount.row(1) - h_mount.row(0) * dvx + (rc * skew(&w_b)).row(2) * reach;
                    h.fixed_view_mut::<1, 3>(m, MOUNT).copy_from(&hm);
                }
                h.fixed_view_mut::<1, 3>(m, BG)
                    .copy_from(&(rc.row(2) * reach));
                h[(m, LEVER)] = -w_z;
                h[(m, COMPLIANCE)] = -w_z * v_c.x * v_c.x;
                r[m] = -(v_c.y - w_z * reach);
                n[m] = mn.lat * mn.lat * lat_up_scale;
                m += 1;
            }
            if z.up {
                h.fixed_view_mut::<1, 3>(m, VEL).copy_from(&h_vel.row(2));
                if estimated {
                    h.fixed_view_mut::<1, 3>(m, MOUNT)
                        .copy_from(&h_mount.row(2));
                }
                r[m] = -v_c.z;
                n[m] = mn.up * mn.up * lat_up_scale;
                m += 1;
            }
        }
        if z.ang {
            // eq:y_ang: b_ω = ω^IMU.
            h.fixed_view_mut::<3, 3>(m, BG)
                .copy_from(&Matrix3::identity());
            r.fixed_rows_mut::<3>(m)
                .copy_from(&(u.gyro - self.x.gyro_bias));
            n.fixed_rows_mut::<3>(m).fill(mn.ang * mn.ang);
            m += 3;
        }
        m
    }

    /// Kalman update with the first M stacked rows: gain (eq:gain), correction through the
    /// SE_2(3) exponential (eq:upstate), Joseph-form covariance (the stable form of eq:upcov).
    fn update_rows<const M: usize>(
        &mut self,
        h_all: &SMatrix<f64, 9, DIM>,
        r_all: &SVector<f64, 9>,
        n_all: &SVector<f64, 9>,
        blocks: &[bool; 7],
    ) {
        let h: SMatrix<f64, M, DIM> = h_all.fixed_rows::<M>(0).into_owned();
        let r: SVector<f64, M> = r_all.fixed_rows::<M>(0).into_owned();
        let n: SVector<f64, M> = n_all.fixed_rows::<M>(0).into_owned();

        // P Hᵀ (20×M) through the non-zero column blocks of H only: six blocks of three, then
        // the slip model's two.
        let (slip_on, three) = (blocks[6], &blocks[..6]);
        let mut pht = SMatrix::<f64, DIM, M>::zeros();
        for (b, _) in three.iter().enumerate().filter(|(_, on)| **on) {
            pht += self.p.fixed_columns::<3>(3 * b) * h.fixed_columns::<3>(3 * b).transpose();
        }
        if slip_on {
            pht += self.p.fixed_columns::<2>(LEVER) * h.fixed_columns::<2>(LEVER).transpose();
        }
        let mut s = SMatrix::<f64, M, M>::zeros();
        for (b, _) in three.iter().enumerate().filter(|(_, on)| **on) {
            s += h.fixed_columns::<3>(3 * b) * pht.fixed_rows::<3>(3 * b);
        }
        if slip_on {
            s += h.fixed_columns::<2>(LEVER) * pht.fixed_rows::<2>(LEVER);
        }
        for i in 0..M {
            s[(i, i)] += n[i];
        }
        let Some(chol) = s.cholesky() else {
            // S is a covariance plus a positive diagonal; failing here means P went bad.
            // Skip this update rather than corrupt the state.
            return;
        };
        let k = chol.solve(&pht.transpose()).transpose(); // 20×M, K = P Hᵀ S⁻¹
        let e = k * r;

        // Joseph form P⁺ = (I − KH) P (I − KH)ᵀ + K N Kᵀ, expanded with U = P Hᵀ and
        // S = H P Hᵀ + N to two rank-M products: P⁺ = P − K Uᵀ − (U − K S) Kᵀ. With the exact
        // gain U − K S is zero; what the computed gain leaves there is its rounding, which the
        // Joseph form corrects to first order (the short form P − K Uᵀ would not).
        let residual = pht - k * s;
        self.p -= k * pht.transpose() + residual * k.transpose();
        self.symmetrise();

        self.apply_correction(&e);
    }

    /// χ̂⁺ = exp(ξ⁺) χ̂, b̂⁺ = b̂ + e_b⁺ (eq:upstate), R̂_c⁺ = R̂_c exp(δφ_c⁺), then
    /// re-orthonormalise the rotations.
    fn apply_correction(&mut self, e: &ErrVec) {
        let xi: Tangent9 = e.fixed_rows::<9>(0).into_owned();
        self.x.chi = self.x.chi.plus_left(&xi);
        self.x.gyro_bias += e.fixed_rows::<3>(BG);
        self.x.acc_bias += e.fixed_rows::<3>(BA);
        self.x.chi.rot = reorthonormalise(&self.x.chi.rot);
        if self.cfg.mounting.estimated() {
            let d = e.fixed_rows::<3>(MOUNT).into_owned();
            self.x.mount = reorthonormalise(&(self.x.mount * So3::exp(&d)));
        }
        // Inside what a road vehicle can be: a lever arm of a car's length, a slip of a few
        // degrees per g. A wild correction (a divergence elsewhere) stops at the bound.
        self.x.slip.lever = (self.x.slip.lever + e[LEVER]).clamp(-SLIP_BOUNDS[0], SLIP_BOUNDS[0]);
        self.x.slip.compliance =
            (self.x.slip.compliance + e[COMPLIANCE]).clamp(-SLIP_BOUNDS[1], SLIP_BOUNDS[1]);
    }

    fn symmetrise(&mut self) {
        for i in 0..DIM {
            for j in i + 1..DIM {
                let m = 0.5 * (self.p[(i, j)] + self.p[(j, i)]);
                self.p[(i, j)] = m;
                self.p[(j, i)] = m;
            }
        }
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

/// One step of the polar-decomposition iteration R ← R (3I − RᵀR)/2: removes the first-order
/// drift from orthogonality that repeated products accumulate.
pub fn reorthonormalise(rot: &Rotation3<f64>) -> Rotation3<f64> {
    let r = rot.matrix();
    let fixed = r * (Matrix3::identity() * 3.0 - r.transpose() * r) * 0.5;
    Rotation3::from_matrix_unchecked(fixed)
}

#[cfg(test)]
mod tests;
