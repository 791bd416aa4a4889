//! Recorded drives: readers for the shared CSV format and for KAIST Complex Urban, and the
//! ground-truth motion-profile labels z_n (paper Sec. V-B).

pub mod csv_format;
pub mod kaist;
pub mod labels;
pub mod shared;

use crate::nav::imu::ImuSample;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// One ground-truth row: position (world ENU, m), attitude (body FLU -> world) where known,
/// world velocity (m/s; NaN components where unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtSample {
    pub t: f64,
    pub p: Vector3<f64>,
    /// `None` where the source has no attitude (WID).
    pub q: Option<UnitQuaternion<f64>>,
    pub v: Vector3<f64>,
}

/// What a reader dropped, so a user sees it instead of a silent hole.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Rejections {
    /// IMU rows with a NaN/Inf value.
    pub imu_nonfinite: usize,
    /// IMU rows whose time does not increase (duplicates, time going backwards).
    pub imu_non_increasing: usize,
    /// Ground-truth rows with a NaN position or time.
    pub gt_nonfinite: usize,
    /// Ground-truth rows whose time does not increase.
    pub gt_non_increasing: usize,
}

impl Rejections {
    pub fn total(&self) -> usize {
        self.imu_nonfinite + self.imu_non_increasing + self.gt_nonfinite + self.gt_non_increasing
    }
}

/// A recorded drive: IMU samples and ground truth on one time base.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// Folder name, e.g. `2011_09_26_drive_0009`.
    pub name: String,
    /// Parent folder name, e.g. `kitti` (empty when unknown).
    pub source: String,
    pub dir: PathBuf,
    pub imu: Vec<ImuSample>,
    /// Ground truth, time-ordered; may be sparser than `imu` (WID: 5 Hz).
    pub gt: Vec<GtSample>,
    pub rejected: Rejections,
}

impl Sequence {
    /// The drive as an IMU mounted off by `vehicle_from_imu` would have recorded it: every
    /// sample turned into that IMU's frame (ω, f → Rᵀ·ω, Rᵀ·f); the truth, the vehicle's,
    /// is unchanged. For testing mounting estimation on real drives.
    pub fn mount_imu(&mut self, vehicle_from_imu: &nalgebra::Rotation3<f64>) {
        let imu_from_vehicle = vehicle_from_imu.inverse();
        for s in &mut self.imu {
            s.gyro = imu_from_vehicle * s.gyro;
            s.acc = imu_from_vehicle * s.acc;
        }
    }
}

/// Errors of the readers: what, where, and what to do.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {msg}")]
    Parse {
        path: PathBuf,
        line: u64,
        msg: String,
    },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error("{0}: not a sequence folder (expected imu.csv and optionally gt.csv, or KAIST sensor_data/xsens_imu.csv and optionally global_pose.csv)")]
    NotASequence(PathBuf),
}

/// `(name, source)` of a sequence folder: its own name and its parent's (empty when unknown).
/// Paths such as `.` or a bare folder name are resolved first so the names come out right.
fn folder_names(dir: &Path) -> (String, String) {
    let name_of = |p: &Path| p.file_name().map(|s| s.to_string_lossy().into_owned());
    if let (Some(name), Some(source)) = (name_of(dir), dir.parent().and_then(name_of)) {
        return (name, source);
    }
    let resolved = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    (
        name_of(&resolved).unwrap_or_default(),
        resolved.parent().and_then(name_of).unwrap_or_default(),
    )
}

/// Keep `s` unless it has a NaN/Inf value or its time does not increase; count what is dropped.
fn push_imu(imu: &mut Vec<ImuSample>, s: ImuSample, rejected: &mut Rejections) {
    if !s.is_finite() {
        rejected.imu_nonfinite += 1;
    } else if imu.last().is_some_and(|last| s.t <= last.t) {
        rejected.imu_non_increasing += 1;
    } else {
        imu.push(s);
    }
}

/// Keep `s` unless its time or position is NaN/Inf or its time does not increase. Attitude and
/// velocity may be unknown (`None` / NaN) without the row being dropped.
fn push_gt(gt: &mut Vec<GtSample>, s: GtSample, rejected: &mut Rejections) {
    if !(s.t.is_finite() && s.p.iter().all(|x| x.is_finite())) {
        rejected.gt_nonfinite += 1;
    } else if gt.last().is_some_and(|last| s.t <= last.t) {
        rejected.gt_non_increasing += 1;
    } else {
        gt.push(s);
    }
}

/// Load a sequence folder in whichever supported format it holds.
pub fn load(dir: &Path) -> Result<Sequence, DatasetError> {
    if dir.join("imu.csv").is_file() {
        csv_format::load(dir)
    } else if dir.join("sensor_data").join("xsens_imu.csv").is_file() {
        kaist::load(dir)
    } else {
        Err(DatasetError::NotASequence(dir.to_path_buf()))
    }
}
