//! Vehicle + IMU simulator: a consistent (truth, IMU) pair for tests and the demo.
//!
//! A [`Scenario`] gives a smooth true motion, attitude R(t) and world velocity v(t). The
//! simulator samples it at t_n and *derives* the IMU from consecutive samples so that the
//! filter's discrete propagation (paper eq:prop1–prop3, sample n applying over [t_n, t_{n+1}])
//! reproduces the truth exactly:
//!
//! ω_n = log(R_nᵀ R_{n+1}) / dt,  a_n = R_nᵀ((v_{n+1} − v_n)/dt − g),  p_{n+1} = p_n + v_n dt.
//!
//! A noise-free IMU therefore integrates back to the truth up to float rounding, and any error
//! a filter shows on simulated data is its own, not the discretisation's. Sensor errors are
//! then added per sample with the paper's model ([`ImuErrors`]).

pub mod handling;
mod imu_errors;
mod profile;
mod road;
mod scenario;
mod segment;
pub mod training;
pub mod tyre;
mod urban;
pub mod vibration;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_profiles;

pub use handling::handling_drive;
pub use imu_errors::{low_pass, ImuErrors};
pub use road::Motion;
pub use scenario::Scenario;
pub use scenario::ScenarioBuilder;
pub use segment::{ScenarioError, Segment, VehicleParams};
pub use tyre::Tyres;
pub use urban::urban_drive;
pub use vibration::{SpectraTable, VibrationSpec};

use crate::dataset::{GtSample, Rejections, Sequence};
use crate::nav::imu::{ImuSample, MotionFlags, GRAVITY};
use crate::nav::lie::So3;
use imu_errors::ErrorSource;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use std::path::PathBuf;

/// Ground-truth label thresholds (paper Sec. V-B): |v| (m/s), |ω| (rad/s), |v_lat|, |v_up| (m/s).
pub const FLAG_VEL: f64 = 0.01;
pub const FLAG_ANG: f64 = 0.005;
pub const FLAG_LAT: f64 = 0.1;
pub const FLAG_UP: f64 = 0.1;

/// The true state at sample n, i.e. at t_n, before the IMU sample n is applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    pub t: f64,
    /// Attitude R_n, body (FLU) → world (ENU); with vibration, it rocks with the body's
    /// vibration below 4 Hz (a fraction of a degree).
    pub rot: Rotation3<f64>,
    /// Velocity in the world frame, m/s.
    pub v: Vector3<f64>,
    /// Position in the world frame, m (starts at 0).
    pub p: Vector3<f64>,
    /// Biases b_n contained in IMU sample n.
    pub gyro_bias: Vector3<f64>,
    pub acc_bias: Vector3<f64>,
    /// True motion profiles z_n from the thresholds above: vel from |v_n|, ang from the true
    /// |ω_n| (with the vibration's rocking of the body below 4 Hz, when there is vibration),
    /// lat/up from the body-frame velocity R_nᵀ v_n.
    pub flags: MotionFlags,
}

impl TruthState {
    /// The velocity in the body frame, Rᵀ v, m/s: its slip angle is atan2(y, x).
    pub fn body_velocity(&self) -> Vector3<f64> {
        self.rot.inverse() * self.v
    }
}

/// A simulated drive: IMU with and without errors, and the truth at each sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SimDrive {
    /// IMU samples with noise and biases.
    pub imu: Vec<ImuSample>,
    /// The true (ω_n, a_n) at the same times.
    pub imu_clean: Vec<ImuSample>,
    pub truth: Vec<TruthState>,
}

impl SimDrive {
    /// As a recorded drive (source `sim`): the noisy IMU and ground truth at every sample.
    pub fn to_sequence(&self, name: &str) -> Sequence {
        let gt = self
            .truth
            .iter()
            .map(|s| GtSample {
                t: s.t,
                p: s.p,
                q: Some(UnitQuaternion::from_rotation_matrix(&s.rot)),
                v: s.v,
            })
            .collect();
        Sequence {
            name: name.to_string(),
            source: "sim".to_string(),
            dir: PathBuf::new(),
            imu: self.imu.clone(),
            gt,
            rejected: Rejections::default(),
        }
    }
}

/// Why a simulation was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("sample rate must be finite and in (0, 10000] Hz, got {0}")]
    BadRate(f64),
    #[error("IMU errors: {what} must be finite and non-negative, got {value}")]
    BadErrors { what: &'static str, value: f64 },
    #[error("scenario: {0}")]
    Scenario(#[from] ScenarioError),
}

/// A simulated IMU in its vehicle: sensor errors, the vehicle's vibration, the mounting.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuModel {
    pub errors: ImuErrors,
    /// Vibration added to the body-frame (ω, a) ([`vibration`]); `None`: a perfectly smooth
    /// vehicle (the filter's own noise model, for tests of the math).
    pub vibration: Option<VibrationSpec>,
    /// Mounting rotation, vehicle ← IMU: the IMU reads Rᵀ times the vehicle-frame values.
    pub mounting: Rotation3<f64>,
}

impl ImuModel {
    /// Sensor errors only, mounted square, no vibration.
    pub fn clean(errors: ImuErrors) -> Self {
        Self {
            errors,
            vibration: None,
            mounting: Rotation3::identity(),
        }
    }
}

/// A mounting rotation (vehicle ← IMU) drawn from `seed`: roll, pitch and yaw each uniform in
/// ±`max_deg`, applied as Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn drawn_mounting(seed: u64, max_deg: f64) -> Rotation3<f64> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x004d_4f55_4e54);
    // (A NaN or infinite bound draws a square mounting.)
    let m = if max_deg.is_finite() {
        max_deg.abs().to_radians()
    } else {
        0.0
    };
    let mut angle = || rng.random_range(-m..=m);
    let (roll, pitch, yaw) = (angle(), angle(), angle());
    Rotation3::from_euler_angles(roll, pitch, yaw)
}

/// Simulate `scenario` sampled at `rate_hz` (t_n = n / rate_hz, n = 0.. while t_n < duration),
/// with IMU `errors` drawn from a generator seeded by `seed`: the same inputs give the same
/// drive, bit for bit.
pub fn simulate(
    scenario: &Scenario,
    rate_hz: f64,
    errors: &ImuErrors,
    seed: u64,
) -> Result<SimDrive, SimError> {
    simulate_imu(scenario, rate_hz, &ImuModel::clean(*errors), seed)
}

/// [`simulate`] with a whole [`ImuModel`]: vibration and mounting too. `imu_clean` stays the
/// true vehicle-frame motion; `imu` is what the mounted, vibrating, imperfect IMU reads.
pub fn simulate_imu(
    scenario: &Scenario,
    rate_hz: f64,
    model: &ImuModel,
    seed: u64,
) -> Result<SimDrive, SimError> {
    let errors = &model.errors;
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 10_000.0) {
        return Err(SimError::BadRate(rate_hz));
    }
    if let Some((what, value)) = errors.invalid() {
        return Err(SimError::BadErrors { what, value });
    }
    let n = ((scenario.duration() * rate_hz - 1e-9).ceil() as usize).max(1);
    let time = |k: usize| k as f64 / rate_hz;
    let mut source = ErrorSource::new(errors, seed);
    // Its own generator, so that the sensor noise of a seed is the same with or without it.
    let mut vibration = model
        .vibration
        .clone()
        .map(|v| vibration::Vibration::new(v, rate_hz, seed ^ 0x5649_4252));
    let mount_t = model.mounting.inverse();
    let mut drive = SimDrive {
        imu: Vec::with_capacity(n),
        imu_clean: Vec::with_capacity(n),
        truth: Vec::with_capacity(n),
    };
    let mut cur = scenario.motion(time(0));
    let mut p = Vector3::zeros();
    // The body's rocking on its suspension (the vibration below 4 Hz), integrated: part of the
    // true attitude, so that the truth and its labels see the rotation the gyro reads.
    let mut rock = Rotation3::identity();
    for k in 0..n {
        let (t, t_next) = (time(k), time(k + 1));
        let dt = t_next - t;
        let next = scenario.motion(t_next);
        let gyro = So3::log(&(cur.rot.inverse() * next.rot)) / dt;
        let acc = cur.rot.inverse() * ((next.v - cur.v) / dt - GRAVITY);
        let (gyro_bias, acc_bias) = (source.gyro_bias, source.acc_bias);
        let (mut gyro_body, mut acc_body) = (gyro, acc);
        // The body's own rotation: the motion's, plus the vibration's rocking below 4 Hz.
        let mut body_rate = gyro;
        let mut rocking = Vector3::zeros();
        if let Some(v) = &mut vibration {
            let d = v.step(cur.v.norm());
            gyro_body += Vector3::new(d.all[0], d.all[1], d.all[2]);
            acc_body += Vector3::new(d.all[3], d.all[4], d.all[5]);
            rocking = Vector3::from(d.body_rate);
            body_rate += rocking;
        }
        let (gyro_meas, acc_meas) =
            source.corrupt(&(mount_t * gyro_body), &(mount_t * acc_body), dt);
        let v_body = cur.rot.inverse() * cur.v;
        let flags = MotionFlags {
            vel: cur.v.norm() < FLAG_VEL,
            ang: body_rate.norm() < FLAG_ANG,
            lat: v_body.y.abs() < FLAG_LAT,
            up: v_body.z.abs() < FLAG_UP,
        };
        drive.truth.push(TruthState {
            t,
            rot: cur.rot * rock,
            v: cur.v,
            p,
            gyro_bias,
            acc_bias,
            flags,
        });
        drive.imu_clean.push(ImuSample::new(t, gyro, acc));
        drive.imu.push(ImuSample::new(t, gyro_meas, acc_meas));
        p += cur.v * dt;
        cur = next;
        rock *= So3::exp(&(rocking * dt));
    }
    Ok(drive)
}
