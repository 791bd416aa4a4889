//! The state x̂ of the filter and its error e: the layout of e, ⊕ / ⊖ between them
//! ([`NavState::retract`], [`NavState::local`]), and the IMU input of a step.

use crate::nav::imu::ImuSample;
use crate::nav::lie::{Se23, So3, Tangent9};
use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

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

/// A matrix on the error state: the Jacobians F (eq:covprop) and the covariance P.
pub type ErrMatrix = SMatrix<f64, DIM, DIM>;
/// The error covariance P.
pub type Cov = ErrMatrix;
/// An error-state vector e.
pub type ErrVec = SVector<f64, DIM>;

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

impl NavState {
    /// x ⊕ e: the state whose error from `self` is e, χ = exp(ξ) χ̂, b = b̂ + e_b,
    /// R_c = R̂_c exp(δφ_c), (d, k) = (d̂ + e_d, k̂ + e_k) (Sec. IV-C, and eq:upstate for the
    /// correction). No re-orthonormalisation and no bounds: the filter adds those.
    pub fn retract(&self, e: &ErrVec) -> NavState {
        let xi: Tangent9 = e.fixed_rows::<9>(ROT).into_owned();
        NavState {
            chi: self.chi.plus_left(&xi),
            gyro_bias: self.gyro_bias + e.fixed_rows::<3>(BG),
            acc_bias: self.acc_bias + e.fixed_rows::<3>(BA),
            mount: self.mount * So3::exp(&e.fixed_rows::<3>(MOUNT).into_owned()),
            slip: SlipModel {
                lever: self.slip.lever + e[LEVER],
                compliance: self.slip.compliance + e[COMPLIANCE],
            },
        }
    }

    /// x ⊖ x̂: the error e of `x` from `self`, so that `self.retract(&self.local(x)) = x`.
    /// The quantity whose covariance P is, and what a NEES check measures.
    pub fn local(&self, x: &NavState) -> ErrVec {
        let mut e = ErrVec::zeros();
        e.fixed_rows_mut::<9>(ROT)
            .copy_from(&x.chi.minus_left(&self.chi));
        e.fixed_rows_mut::<3>(BG)
            .copy_from(&(x.gyro_bias - self.gyro_bias));
        e.fixed_rows_mut::<3>(BA)
            .copy_from(&(x.acc_bias - self.acc_bias));
        e.fixed_rows_mut::<3>(MOUNT)
            .copy_from(&So3::log(&(self.mount.inverse() * x.mount)));
        e[LEVER] = x.slip.lever - self.slip.lever;
        e[COMPLIANCE] = x.slip.compliance - self.slip.compliance;
        e
    }
}

/// The IMU inputs of one propagation step (ω^IMU_n, a^IMU_n), held over dt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    pub gyro: Vector3<f64>,
    pub acc: Vector3<f64>,
}

impl From<&ImuSample> for ImuInput {
    fn from(s: &ImuSample) -> Self {
        ImuInput {
            gyro: s.gyro,
            acc: s.acc,
        }
    }
}

/// One step of the polar-decomposition iteration R ← R (3I − RᵀR)/2: removes the first-order
/// drift from orthogonality that repeated products accumulate.
pub fn reorthonormalise(rot: &Rotation3<f64>) -> Rotation3<f64> {
    let r = rot.matrix();
    let fixed = r * (Matrix3::identity() * 3.0 - r.transpose() * r) * 0.5;
    Rotation3::from_matrix_unchecked(fixed)
}
