//! The filter's parameters: process noise Q, pseudo-measurement noise N, the mounting's and
//! the slip model's priors, the pitch model of y_up (the `[filter]` table of the config).

use super::state::SlipModel;
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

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

/// The vertical velocity model of y_up. A car's body pitches against its velocity whenever the
/// tyres push or brake it: the load moves between the axles and the suspension lets the body
/// squat (driving) or dive (braking). So the vehicle frame's vertical velocity is not zero but
/// θ v_x, with θ = q f̄_x:
///
/// - f̄_x is the forward specific force, what the accelerometer reads along the vehicle's x axis
///   (R_c (a − b_a)), low-passed with the suspension's lag `time_constant_s`. It is the tyres'
///   longitudinal force per unit mass, so it counts the grade's share of gravity, which the
///   tyres also carry: a car climbing at constant speed squats as one accelerating on the flat.
/// - q is the body's pitch per m/s² of it. A passenger car's pitch gradient is 1–4° per g of
///   braking (firm to soft), −0.1 … −0.4° per m/s²; negative: it dives when braking (f̄_x < 0),
///   and its velocity then points above its nose (v_z > 0).
///
/// The paper's y_up is q = 0. q is held, not estimated: on a road it is confounded with the
/// mounting's pitch and the accelerometer's bias, which f̄_x also depends on (and y_up's
/// Jacobian with it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PitchConfig {
    /// q, degrees of the body's pitch against its velocity per m/s² of forward specific force
    /// (0: the paper's y_up, v_z = 0).
    pub compliance_deg_per_mps2: f64,
    /// Time constant of the low-pass on the forward specific force, s (0: the sample's own).
    pub time_constant_s: f64,
}

impl Default for PitchConfig {
    fn default() -> Self {
        Self {
            compliance_deg_per_mps2: -0.3,
            time_constant_s: 0.3,
        }
    }
}

/// The filter's parameters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Noise of y_lat / y_up: fixed, learned or auto ([`crate::covariance`]).
    pub covariances: crate::covariance::Covariances,
    pub process: ProcessNoise,
    pub measurement: MeasurementNoise,
    pub mounting: MountingConfig,
    pub slip: SlipConfig,
    pub pitch: PitchConfig,
}
