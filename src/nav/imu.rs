//! IMU samples and motion-profile flags: the inputs of the pipeline.
//!
//! Units: seconds, rad/s, m/s² (specific force, gravity included: a level IMU at rest reads
//! `acc = (0, 0, +9.8)`). Body frame FLU (x forward, y left, z up); world frame ENU.

use nalgebra::Vector3;

/// Gravity in the world frame (ENU, z up), m/s².
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.80665);

/// One IMU sample: time stamp, angular rate ω^IMU and specific force a^IMU (paper eq:gyro, eq:acc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time in seconds; strictly increasing within a sequence.
    pub t: f64,
    /// Angular rate, rad/s, body frame.
    pub gyro: Vector3<f64>,
    /// Specific force, m/s², body frame.
    pub acc: Vector3<f64>,
}

impl ImuSample {
    pub fn new(t: f64, gyro: Vector3<f64>, acc: Vector3<f64>) -> Self {
        Self { t, gyro, acc }
    }

    /// True when the time and all six channels are finite numbers.
    pub fn is_finite(&self) -> bool {
        self.t.is_finite()
            && self
                .gyro
                .iter()
                .chain(self.acc.iter())
                .all(|x| x.is_finite())
    }
}

/// The largest |ω| and |a| per axis a sample may carry: beyond them the sensor saturated or the
/// value is garbage. One range, `[pipeline.limits]`, for the CAN decoder and the pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuRange {
    /// rad/s.
    pub max_gyro: f64,
    /// m/s².
    pub max_acc: f64,
}

/// The four motion profiles z_n of the paper (eq:z): zero velocity, zero angular velocity,
/// zero lateral velocity, zero vertical velocity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct MotionFlags {
    /// z^VEL: the vehicle stands still (eq:z_vel).
    pub vel: bool,
    /// z^ANG: the vehicle does not rotate (eq:z_ang).
    pub ang: bool,
    /// z^LAT: no lateral (body y) velocity (eq:z_lat).
    pub lat: bool,
    /// z^UP: no vertical (body z) velocity (eq:z_up).
    pub up: bool,
}

impl MotionFlags {
    pub const NONE: MotionFlags = MotionFlags {
        vel: false,
        ang: false,
        lat: false,
        up: false,
    };

    /// Flags packed in a nibble: bit 0 vel, 1 ang, 2 lat, 3 up.
    pub fn bits(self) -> u8 {
        (self.vel as u8) | (self.ang as u8) << 1 | (self.lat as u8) << 2 | (self.up as u8) << 3
    }

    pub fn from_bits(b: u8) -> Self {
        Self {
            vel: b & 1 != 0,
            ang: b & 2 != 0,
            lat: b & 4 != 0,
            up: b & 8 != 0,
        }
    }
}
