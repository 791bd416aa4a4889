//! Navigation core: Lie groups, the Right-IEKF of the paper, static self-initialisation and
//! the IMU types they share.

pub mod iekf;
pub mod imu;
pub mod init;
pub mod lie;
pub mod still;
