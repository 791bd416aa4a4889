//! The warm-start state file: what the filter knows that a restart should not throw away —
//! the IMU biases above all (a gyro bias takes minutes of stops to re-learn), the attitude,
//! the pose and the full error covariance.
//!
//! Format: pretty JSON with a `version` field ([`STATE_VERSION`]), under 16 KB. The
//! covariance is stored whole (20×20 rows, error-state layout ξ_R, ξ_v, ξ_p, e_bω, e_ba, δφ_c,
//! e_d, e_k of `nav::iekf`): the attitude–bias and attitude–position correlations are what keep a
//! warm-started filter consistent (a block-diagonal P would claim a heading better than the
//! gyro bias allows), and 400 numbers every few seconds cost nothing. Version 2 added the
//! vehicle's at-rest reference ([`RestSignature`]: how this IMU reads at a stop), which the
//! learned detector reads its inputs against; version 3 the IMU's mounting R_c and the slip
//! model's (d, k), with their five error states, so that a warm start keeps what the filter
//! learned about how the IMU sits in the vehicle and how the vehicle slips. Versions 1 and 2
//! (15×15, neither) are still read: both then start from the config's, with their prior σ
//! ([`State::to_nav`]).
//!
//! Writes are atomic ([`save_atomic`]): temp file in the same directory, fsync, rename over
//! the old file, fsync the directory. A crash at any point leaves the old file or the new
//! one, never a mix; a stale temp file from a crash is overwritten by the next save.
//!
//! Reading ([`load`]): a missing file is `Ok(None)` (first start). A corrupt, truncated,
//! wrong-version or non-physical file is an error naming the file and what is wrong; the
//! daemon then logs it and starts cold (self-initialisation on the first stop), and its next
//! save replaces the bad file. A non-finite state (a diverged filter) is never written, so
//! the last good state survives.

use crate::nav::iekf::{Cov, FilterConfig, NavState, SlipModel, DIM, MOUNT};
use crate::nav::lie::Se23;
use crate::nav::still::RestSignature;
use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Version of the file format this build writes.
pub const STATE_VERSION: u32 = 3;

/// Versions this build reads (1: before the at-rest reference, 2: before the mounting).
pub const READABLE_VERSIONS: [u32; 3] = [1, 2, 3];

/// Size of the covariance in versions 1 and 2 (no mounting states).
const DIM_V2: usize = 15;

/// A unit quaternion, Hamilton convention, scalar first (named fields: no order to guess).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quat {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<&Rotation3<f64>> for Quat {
    fn from(r: &Rotation3<f64>) -> Self {
        let q = UnitQuaternion::from_rotation_matrix(r);
        Self {
            w: q.w,
            x: q.i,
            y: q.j,
            z: q.k,
        }
    }
}

impl Quat {
    /// The rotation, normalised.
    pub fn rotation(&self) -> Rotation3<f64> {
        UnitQuaternion::from_quaternion(Quaternion::new(self.w, self.x, self.y, self.z))
            .to_rotation_matrix()
    }
}

/// The persisted filter state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// [`STATE_VERSION`].
    pub version: u32,
    /// Wall-clock time of the write, ms since the Unix epoch (given by the caller: the
    /// pipeline has no clock).
    pub written_unix_ms: u64,
    /// Sample time of the state, s, on the IMU's clock (not comparable across power cycles).
    pub t: f64,
    /// Attitude R, body → world.
    pub attitude: Quat,
    /// World velocity v, m/s (ENU).
    pub velocity: [f64; 3],
    /// World position p, m (local ENU).
    pub position: [f64; 3],
    /// Gyro bias b_ω, rad/s.
    pub gyro_bias: [f64; 3],
    /// Accelerometer bias b_a, m/s².
    pub acc_bias: [f64; 3],
    /// Error covariance P, row by row: 18×18 (15×15 before version 3).
    pub covariance: Vec<Vec<f64>>,
    /// The IMU's mounting R_c, vehicle ← IMU (version 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mounting: Option<Quat>,
    /// The slip model's d (m) and k (rad per m/s²) (version 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slip: Option<[f64; 2]>,
    /// The vehicle's at-rest reference (version 2; absent when no stop was seen yet).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_reference: Option<RestSignature>,
}

/// Why a state file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("state file {}: {op}: {source}", path.display())]
    Io {
        path: PathBuf,
        op: &'static str,
        source: io::Error,
    },
    #[error("state file {}: corrupt or truncated at line {line}, column {column}: {message}", path.display())]
    Corrupt {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("state file {}: format version {found}, this build reads versions 1 to {STATE_VERSION}", path.display())]
    Version { path: PathBuf, found: String },
    #[error("state file {}: {what}", path.display())]
    Invalid { path: PathBuf, what: String },
}

impl State {
    /// The state to persist from the filter's x̂ and P at sample time `t`.
    pub fn new(x: &NavState, p: &Cov, t: f64, written_unix_ms: u64) -> Self {
        let arr = |v: &Vector3<f64>| [v.x, v.y, v.z];
        let covariance = (0..DIM)
            .map(|i| (0..DIM).map(|j| p[(i, j)]).collect())
            .collect();
        Self {
            version: STATE_VERSION,
            written_unix_ms,
            t,
            attitude: Quat::from(&x.chi.rot),
            mounting: Some(Quat::from(&x.mount)),
            slip: Some([x.slip.lever, x.slip.compliance]),
            velocity: arr(&x.chi.v),
            position: arr(&x.chi.p),
            gyro_bias: arr(&x.gyro_bias),
            acc_bias: arr(&x.acc_bias),
            covariance,
            rest_reference: None,
        }
    }

    /// The same state with the vehicle's at-rest reference.
    pub fn with_reference(mut self, reference: Option<RestSignature>) -> Self {
        self.rest_reference = reference;
        self
    }

    /// x̂ and P back, ready for `pipeline::InitMode::Resume` (with [`State::t`]). The
    /// quaternions are normalised. A file from before version 3 has no mounting and no slip
    /// model: they start from `filter`'s start values, uncorrelated with the rest, with their
    /// prior σ.
    pub fn to_nav(&self, filter: &FilterConfig) -> (NavState, Cov) {
        let mounting = &filter.mounting;
        let vec = |v: &[f64; 3]| Vector3::new(v[0], v[1], v[2]);
        let x = NavState {
            chi: Se23::new(
                self.attitude.rotation(),
                vec(&self.velocity),
                vec(&self.position),
            ),
            gyro_bias: vec(&self.gyro_bias),
            acc_bias: vec(&self.acc_bias),
            mount: self
                .mounting
                .map_or_else(|| mounting.rotation(), |q| q.rotation()),
            slip: self.slip.map_or_else(
                || filter.slip.start(),
                |[lever, compliance]| SlipModel { lever, compliance },
            ),
        };
        let n = self.covariance.len().min(DIM);
        let mut p = Cov::zeros();
        for i in 0..n {
            for j in 0..n {
                p[(i, j)] = self.covariance[i][j];
            }
        }
        if self.mounting.is_none() && mounting.estimated() {
            let s = mounting.prior_deg.to_radians();
            for i in MOUNT..MOUNT + 3 {
                p[(i, i)] = s * s;
            }
        }
        if self.slip.is_none() {
            crate::nav::init::set_slip_prior(&mut p, filter);
        }
        (x, p)
    }

    /// The covariance's size this file's version must have.
    fn dim(&self) -> usize {
        if self.version >= 3 {
            DIM
        } else {
            DIM_V2
        }
    }

    /// What makes this state unusable, if anything: non-finite numbers, a quaternion that is
    /// not unit, a covariance that is not symmetric positive semi-definite.
    pub fn check(&self) -> Result<(), String> {
        let n = self.dim();
        if self.covariance.len() != n || self.covariance.iter().any(|r| r.len() != n) {
            return Err(format!(
                "covariance is not {n}×{n} (version {} has {n} error states)",
                self.version
            ));
        }
        if self.version >= 3 && (self.mounting.is_none() || self.slip.is_none()) {
            return Err(
                "no 'mounting' or 'slip' (version 3 has the IMU's mounting and the slip model)"
                    .into(),
            );
        }
        let a = &self.attitude;
        let mut quats = vec![("attitude", a)];
        quats.extend(self.mounting.as_ref().map(|m| ("mounting", m)));
        let scalars = [self.t, a.w, a.x, a.y, a.z]
            .into_iter()
            .chain(self.mounting.iter().flat_map(|m| [m.w, m.x, m.y, m.z]))
            .chain(self.slip.iter().flatten().copied())
            .chain(self.velocity)
            .chain(self.position)
            .chain(self.gyro_bias)
            .chain(self.acc_bias);
        if scalars
            .chain(self.covariance.iter().flatten().copied())
            .any(|v| !v.is_finite())
        {
            return Err("non-finite value (NaN or infinity)".into());
        }
        if let Some(r) = &self.rest_reference {
            r.check()?;
        }
        for (name, q) in quats {
            let norm = (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z).sqrt();
            if (norm - 1.0).abs() > 1e-6 {
                return Err(format!("{name} quaternion has norm {norm}, expected 1"));
            }
        }
        let p = nalgebra::DMatrix::from_fn(n, n, |i, j| self.covariance[i][j]);
        let scale = p.diagonal().amax().max(f64::MIN_POSITIVE);
        if let Some(i) = (0..n).find(|&i| p[(i, i)] < 0.0) {
            return Err(format!("covariance has a negative variance at [{i}][{i}]"));
        }
        let asym = (&p - p.transpose()).amax();
        if asym > 1e-9 * scale {
            return Err(format!(
                "covariance is not symmetric (largest difference {asym:e})"
            ));
        }
        let min_eig = p.symmetric_eigen().eigenvalues.min();
        if min_eig < -1e-9 * scale {
            return Err(format!(
                "covariance is not positive semi-definite (eigenvalue {min_eig:e})"
            ));
        }
        Ok(())
    }
}

/// Milliseconds since the Unix epoch now, for [`State::written_unix_ms`] (0 if the clock is
/// before 1970: a vehicle's RTC may be unset).
pub fn unix_ms_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// Write `state` to `path` atomically (see the module doc). Blocking, with two fsyncs (tens
/// of ms on an SD card): call it from a blocking task, not from the pipeline thread.
/// The file is created with mode 0600; a state that fails [`State::check`] is not written.
pub fn save_atomic(path: &Path, state: &State) -> Result<(), StateError> {
    let io_err = |op: &'static str| {
        let path = path.to_path_buf();
        move |source| StateError::Io { path, op, source }
    };
    state.check().map_err(|what| StateError::Invalid {
        path: path.to_path_buf(),
        what: format!("not written: {what}"),
    })?;
    let name = path.file_name().ok_or_else(|| StateError::Invalid {
        path: path.to_path_buf(),
        what: "not a file name".into(),
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let tmp = dir.join(format!(".{}.tmp", name.to_string_lossy()));
    let mut bytes = serde_json::to_vec_pretty(state).map_err(|e| StateError::Invalid {
        path: path.to_path_buf(),
        what: format!("not written: {e}"),
    })?;
    bytes.push(b'\n');

    let mut opts = OpenOptions::new();
    opts.write(true).create(true).truncate(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut opts, 0o600);
    let mut f = opts.open(&tmp).map_err(io_err("create temp file"))?;
    f.write_all(&bytes).map_err(io_err("write temp file"))?;
    f.sync_all().map_err(io_err("fsync temp file"))?;
    drop(f);
    fs::rename(&tmp, path).map_err(io_err("rename temp file over it"))?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_err("fsync its directory"))?;
    Ok(())
}

/// Read the state at `path`: `Ok(None)` when there is no file (see the module doc for what
/// the daemon does with an error).
pub fn load(path: &Path) -> Result<Option<State>, StateError> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(StateError::Io {
                path: path.to_path_buf(),
                op: "read",
                source,
            })
        }
    };
    let corrupt = |e: serde_json::Error| StateError::Corrupt {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    };
    // The version first, so that a newer format says so instead of failing on its fields.
    #[derive(Deserialize)]
    struct Probe {
        version: Option<serde_json::Value>,
    }
    let probe: Probe = serde_json::from_str(&text).map_err(corrupt)?;
    match probe.version {
        Some(v)
            if v.as_u64()
                .is_some_and(|n| READABLE_VERSIONS.iter().any(|&r| u64::from(r) == n)) => {}
        Some(v) => {
            return Err(StateError::Version {
                path: path.to_path_buf(),
                found: v.to_string(),
            })
        }
        None => {
            return Err(StateError::Invalid {
                path: path.to_path_buf(),
                what: "no 'version' field: not a rinsw state file".into(),
            })
        }
    }
    let state: State = serde_json::from_str(&text).map_err(corrupt)?;
    state.check().map_err(|what| StateError::Invalid {
        path: path.to_path_buf(),
        what,
    })?;
    Ok(Some(state))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::iekf::LEVER;
    use nalgebra::Rotation3;

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("rinsw-state-{}-{name}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).expect("temp dir");
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn sample(seed: f64) -> (NavState, Cov) {
        let x = NavState {
            chi: Se23::new(
                Rotation3::from_euler_angles(0.01 * seed, -0.02, 2.5 + seed),
                Vector3::new(1.5, -0.25, 0.01),
                Vector3::new(1234.5, -987.25, 12.0 * seed),
            ),
            gyro_bias: Vector3::new(1e-4, -2e-4, 3e-4 * seed),
            acc_bias: Vector3::new(0.01, -0.02, 0.03),
            mount: nalgebra::Rotation3::identity(),
            slip: Default::default(),
        };
        // A full SPD matrix with correlations: L Lᵀ.
        let l = Cov::from_fn(|i, j| {
            if j <= i {
                0.01 * (1.0 + ((i * 7 + j * 3) as f64).sin()) + if i == j { 0.1 } else { 0.0 }
            } else {
                0.0
            }
        });
        (x, l * l.transpose() * seed)
    }

    #[test]
    fn round_trip_keeps_state_and_full_covariance() {
        let dir = TempDir::new("roundtrip");
        let path = dir.0.join("state.json");
        let (x, p) = sample(1.0);
        let s = State::new(&x, &p, 4321.125, 1_700_000_000_123);
        save_atomic(&path, &s).expect("save");
        let back = load(&path).expect("load").expect("present");
        assert_eq!(back.version, STATE_VERSION);
        assert_eq!(back.written_unix_ms, 1_700_000_000_123);
        let (x2, p2) = back.to_nav(&FilterConfig::default());
        // JSON floats are written shortest-exact; reading them back may differ in the last ulp.
        assert!((x2.chi.rot.matrix() - x.chi.rot.matrix()).amax() < 1e-14);
        assert!((x2.chi.v - x.chi.v).amax() < 1e-12);
        assert!((x2.chi.p - x.chi.p).amax() < 1e-9);
        assert!((x2.gyro_bias - x.gyro_bias).amax() < 1e-18);
        assert!((x2.acc_bias - x.acc_bias).amax() < 1e-16);
        assert!((p2 - p).amax() < 1e-15 * p.amax());
        // Attitude–gyro-bias correlations survive (block (ξ_R, e_bω)).
        assert!(p2[(2, 10)].abs() > 1e-6, "cross-covariances kept");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = fs::metadata(&path).expect("meta").permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
    }

    fn reference() -> RestSignature {
        RestSignature {
            t: 12.5,
            duration_s: 1.5,
            gyro_mean: [-0.0145, 0.0173, 0.0045],
            acc_mean: [0.3, -0.5, 9.68],
            spread: [0.01, 0.02, 0.008, 0.4, 0.7, 0.3, 0.35],
            slow: [0.001, 0.002, 0.0008, 0.03, 0.05, 0.02, 0.02],
            log_ratio: -0.61,
        }
    }

    #[test]
    fn the_at_rest_reference_is_saved_and_restored() {
        let dir = TempDir::new("reference");
        let path = dir.0.join("state.json");
        let (x, p) = sample(1.0);
        let s = State::new(&x, &p, 20.0, 1).with_reference(Some(reference()));
        save_atomic(&path, &s).expect("save");
        let back = load(&path).expect("load").expect("present");
        assert_eq!(back.rest_reference, Some(reference()));
        // A broken reference makes the file unusable, like a broken covariance.
        let mut bad = reference();
        bad.spread[4] = -1.0;
        let mut s = State::new(&x, &p, 20.0, 1).with_reference(Some(bad));
        let msg = write_and_load("badref", &serde_json::to_string(&s).expect("json"));
        assert!(msg.contains("rest signature"), "{msg}");
        // Without one nothing is written for it.
        s.rest_reference = None;
        assert!(!serde_json::to_string(&s)
            .expect("json")
            .contains("rest_reference"));
    }

    /// A file as versions 1 and 2 wrote it: 15×15, no mounting, no slip model.
    fn old_json(version: u32) -> String {
        let (x, p) = sample(1.0);
        let mut s = State::new(&x, &p, 1.0, 1);
        s.version = version;
        s.mounting = None;
        s.slip = None;
        s.covariance.truncate(DIM_V2);
        for row in &mut s.covariance {
            row.truncate(DIM_V2);
        }
        serde_json::to_string_pretty(&s).expect("json")
    }

    #[test]
    fn version_1_and_2_files_read_with_the_configured_mounting_and_slip_model() {
        let mut filter = FilterConfig::default();
        filter.mounting.rpy_deg = [1.0, -2.0, 3.0];
        filter.mounting.prior_deg = 4.0;
        filter.slip.lever_m = 1.2;
        filter.slip.lever_prior_m = 0.5;
        let mounting = filter.mounting;
        for version in [1, 2] {
            let text = old_json(version);
            assert!(!text.contains("rest_reference") && !text.contains("mounting"));
            assert!(!text.contains("slip"));
            let dir = TempDir::new(&format!("v{version}"));
            let path = dir.0.join("state.json");
            fs::write(&path, text).expect("write");
            let back = load(&path).expect("old version reads").expect("present");
            assert_eq!(back.rest_reference, None);
            let (x, p) = back.to_nav(&filter);
            let (x0, p0) = sample(1.0);
            assert!(x.mount.angle_to(&mounting.rotation()) < 1e-12);
            assert!((x.chi.p - x0.chi.p).amax() < 1e-9);
            assert_eq!(x.slip.lever, 1.2);
            // The 15 states as saved; the mounting's and the slip model's with their prior,
            // uncorrelated.
            let old = p.fixed_view::<15, 15>(0, 0).into_owned();
            assert!((old - p0.fixed_view::<15, 15>(0, 0)).amax() < 1e-15 * p0.amax());
            let var = 4f64.to_radians().powi(2);
            let slip = filter.slip.prior_variances();
            for i in MOUNT..DIM {
                let want = if i < LEVER { var } else { slip[i - LEVER] };
                assert!((p[(i, i)] - want).abs() < 1e-15, "{}", p[(i, i)]);
                assert!((0..MOUNT).all(|j| p[(i, j)] == 0.0 && p[(j, i)] == 0.0));
            }
        }
        // A version 3 file must be 20×20 with its mounting.
        let text = old_json(2).replacen("\"version\": 2", "\"version\": 3", 1);
        let msg = write_and_load("v3-small", &text);
        assert!(msg.contains("covariance is not 20×20"), "{msg}");
    }

    #[test]
    fn the_mounting_is_saved_and_restored() {
        let dir = TempDir::new("mounting");
        let path = dir.0.join("state.json");
        let (mut x, p) = sample(1.0);
        x.mount = Rotation3::from_euler_angles(0.03, -0.05, 0.07);
        x.slip = SlipModel {
            lever: -0.45,
            compliance: -0.006,
        };
        save_atomic(&path, &State::new(&x, &p, 5.0, 1)).expect("save");
        let back = load(&path).expect("load").expect("present");
        // The configured mounting and slip model play no part once the file has them.
        let mut other = FilterConfig::default();
        other.mounting.rpy_deg = [9.0, 9.0, 9.0];
        other.slip.lever_m = 3.0;
        let (x2, p2) = back.to_nav(&other);
        assert!(x2.mount.angle_to(&x.mount) < 1e-12);
        assert_eq!(x2.slip, x.slip);
        assert!((p2 - p).amax() < 1e-15 * p.amax());
    }

    #[test]
    fn missing_file_is_none() {
        let dir = TempDir::new("missing");
        assert!(load(&dir.0.join("nothing.json"))
            .expect("no error")
            .is_none());
    }

    #[test]
    fn crash_before_rename_leaves_old_file_and_next_save_recovers() {
        let dir = TempDir::new("atomic");
        let path = dir.0.join("state.json");
        let (x, p) = sample(1.0);
        let old = State::new(&x, &p, 1.0, 1);
        save_atomic(&path, &old).expect("save");
        let before = load(&path).expect("load").expect("present");
        let bytes_before = fs::read(&path).expect("read");
        // A crash after writing half the temp file, before the rename.
        let tmp = dir.0.join(".state.json.tmp");
        let full = serde_json::to_string_pretty(&State::new(&x, &p, 2.0, 2)).expect("json");
        fs::write(&tmp, &full[..full.len() / 2]).expect("stale temp");
        assert_eq!(
            fs::read(&path).expect("read"),
            bytes_before,
            "old file untouched"
        );
        assert_eq!(load(&path).expect("old intact"), Some(before));
        // The next save overwrites the stale temp file and replaces the state.
        let (x3, p3) = sample(2.0);
        let new = State::new(&x3, &p3, 3.0, 3);
        save_atomic(&path, &new).expect("save over stale temp");
        assert!(!tmp.exists(), "temp file renamed away");
        assert_eq!(load(&path).expect("new").map(|s| s.t), Some(3.0));
        let names: Vec<_> = fs::read_dir(&dir.0).expect("ls").collect();
        assert_eq!(names.len(), 1, "nothing left behind");
    }

    #[test]
    fn diverged_state_is_not_written() {
        let dir = TempDir::new("diverged");
        let path = dir.0.join("state.json");
        let (x, p) = sample(1.0);
        save_atomic(&path, &State::new(&x, &p, 1.0, 1)).expect("good save");
        let mut bad = x;
        bad.chi.v.x = f64::NAN;
        let err = save_atomic(&path, &State::new(&bad, &p, 2.0, 2)).expect_err("NaN refused");
        assert!(err.to_string().contains("non-finite"), "{err}");
        assert_eq!(load(&path).expect("good kept").map(|s| s.t), Some(1.0));
    }

    fn write_and_load(name: &str, text: &str) -> String {
        let dir = TempDir::new(name);
        let path = dir.0.join("state.json");
        fs::write(&path, text).expect("write");
        let err = load(&path).expect_err("must fail");
        let msg = err.to_string();
        assert!(msg.contains("state.json"), "names the file: {msg}");
        msg
    }

    fn good_json() -> String {
        let (x, p) = sample(1.0);
        serde_json::to_string_pretty(&State::new(&x, &p, 1.0, 1)).expect("json")
    }

    #[test]
    fn truncated_file_is_a_corrupt_error_with_position() {
        let text = good_json();
        let msg = write_and_load("truncated", &text[..text.len() * 2 / 3]);
        assert!(msg.contains("corrupt or truncated at line"), "{msg}");
        let msg = write_and_load("empty", "");
        assert!(msg.contains("corrupt or truncated"), "{msg}");
        let msg = write_and_load("garbage", "\u{0}\u{1}not json");
        assert!(msg.contains("corrupt or truncated"), "{msg}");
    }

    #[test]
    fn wrong_version_is_named() {
        let text = good_json().replacen("\"version\": 3", "\"version\": 4", 1);
        let msg = write_and_load("version", &text);
        assert!(
            msg.contains("format version 4, this build reads versions 1 to 3"),
            "{msg}"
        );
        let msg = write_and_load("noversion", "{\"t\": 1.0}");
        assert!(msg.contains("no 'version' field"), "{msg}");
    }

    #[test]
    fn non_physical_states_are_rejected() {
        let (x, p) = sample(1.0);
        let mut s = State::new(&x, &p, 1.0, 1);
        s.attitude.w *= 2.0;
        let msg = write_and_load("quat", &serde_json::to_string(&s).expect("json"));
        assert!(msg.contains("quaternion has norm"), "{msg}");

        let mut s = State::new(&x, &p, 1.0, 1);
        s.covariance[0][1] += 1.0;
        let msg = write_and_load("asym", &serde_json::to_string(&s).expect("json"));
        assert!(msg.contains("not symmetric"), "{msg}");

        let mut s = State::new(&x, &p, 1.0, 1);
        s.covariance[3][3] = -1.0;
        let msg = write_and_load("negvar", &serde_json::to_string(&s).expect("json"));
        assert!(msg.contains("negative variance"), "{msg}");

        let mut s = State::new(&x, &p, 1.0, 1);
        s.covariance[0][1] = 10.0;
        s.covariance[1][0] = 10.0;
        let msg = write_and_load("indefinite", &serde_json::to_string(&s).expect("json"));
        assert!(msg.contains("not positive semi-definite"), "{msg}");

        // NaN is written by serde_json as null: a type error, reported as corrupt.
        let text = good_json().replacen("\"t\": 1.0", "\"t\": null", 1);
        let msg = write_and_load("null", &text);
        assert!(msg.contains("corrupt"), "{msg}");

        let text = good_json().replacen("{", "{\"extra\": 1,", 1);
        let msg = write_and_load("extra", &text);
        assert!(msg.contains("unknown field"), "{msg}");
    }
}
