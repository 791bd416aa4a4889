//! rinsw — RINS-W (Brossard, Barrau, Bonnabel, IROS 2019): IMU-only navigation for wheeled
//! vehicles. A motion-profile detector flags zero velocity, zero angular velocity, zero lateral
//! and zero vertical velocity; a Right-Invariant EKF on SE_2(3) uses the flags as
//! pseudo-measurements.
//!
//! The math (`nav`, `pipeline`) is pure: no I/O, no clock. Readers (`dataset`), metrics (`eval`)
//! and the simulator (`sim`) sit around it; the binary adds the command line
//! (`src/cli/`, which this crate does not know).

pub mod can;
pub mod config;
pub mod covariance;
pub mod daemon;
pub mod dataset;
pub mod detector;
pub mod eval;
pub mod nav;
pub mod output;
pub mod pipeline;
pub mod replay;
pub mod report;
pub mod sim;
pub mod text;
