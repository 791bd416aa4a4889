//! Evaluation of estimated trajectories: the paper's metrics (Sec. V-C: m-ATE, aligned m-ATE,
//! final distance), KITTI t_rel (odometry devkit), TUM trajectory files for evo, and top-view
//! plots in the style of the paper's Fig. 1.

pub mod frame;
pub mod kitti;
pub mod metrics;
pub mod plot;
pub mod slip;
pub mod stops;
pub mod traj;
pub mod tum;

pub use frame::TRelFrame;
pub use metrics::{aggregate, evaluate, Metrics};
pub use traj::TrajPoint;
