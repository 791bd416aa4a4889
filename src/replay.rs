//! Offline runs of the pipeline over a recorded drive: the shell of `rinsw replay` and
//! `rinsw eval`. Chooses the detector and the initial state the evaluation protocol asks for
//! (DESIGN.md "Evaluation protocol"), runs `Pipeline::step` over every sample, and collects
//! the outputs. No files are touched here; the CLI writes them.

use crate::dataset::labels::{ground_truth_labels, LabelConfig};
use crate::dataset::{GtSample, Sequence};
use crate::detector::amvd::{ClassicalConfig, ClassicalDetector};
use crate::detector::lstm::{LstmDetector, Model, StreamWeights};
use crate::detector::oracle::OracleDetector;
use crate::detector::{Detector, NoDetector, Thresholds};
use crate::eval::TrajPoint;
use crate::nav::imu::GRAVITY;
use crate::nav::init::{given_state, velocity_increment, Alignment, Levelling};
use crate::nav::still::RestSignature;
use crate::pipeline::{
    Counters, InitMode, InitPose, NavOutput, Pipeline, PipelineConfig, Rejection, Status,
    StopSearch,
};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Which detector feeds the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectorKind {
    /// No motion profiles: nothing is frozen, no pseudo-measurement.
    None,
    /// Ground-truth labels (paper Sec. V-B): the ceiling of a perfect detector.
    Oracle,
    /// The learned LSTM detector (`--model`, default: the shipped model).
    Lstm,
    /// The classical acceleration moving-variance detector on z^VEL (Skog et al. 2010).
    Amvd,
}

/// The shipped default model, relative to the working directory or to this source tree.
pub const DEFAULT_MODEL: &str = "models/rinsw-default.safetensors";

/// Where the default model is: `models/` under the working directory, else under the source
/// tree the binary was built from.
pub fn default_model_path() -> PathBuf {
    let local = PathBuf::from(DEFAULT_MODEL);
    if local.is_file() {
        return local;
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL);
    if built.is_file() {
        built
    } else {
        local
    }
}

/// A detector choice with what it needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSpec {
    pub kind: DetectorKind,
    /// Model file for `lstm`.
    pub model: PathBuf,
    /// Channels for `amvd`.
    pub amvd: ClassicalConfig,
    /// Overrides the thresholds (of the model for `lstm`, of the pipeline otherwise).
    pub thresholds: Option<Thresholds>,
    /// Storage of the `lstm` streaming weights.
    pub weights: StreamWeights,
}

impl DetectorSpec {
    pub fn new(kind: DetectorKind) -> Self {
        Self {
            kind,
            model: default_model_path(),
            amvd: ClassicalConfig::amvd(100, 1e-3),
            thresholds: None,
            weights: StreamWeights::F32,
        }
    }

    /// Build the detector for one drive, and the thresholds the pipeline should use.
    pub fn build(
        &self,
        seq: Option<&Sequence>,
        default: Thresholds,
    ) -> Result<(Box<dyn Detector>, Thresholds), ReplayError> {
        let (det, thr): (Box<dyn Detector>, Thresholds) = match self.kind {
            DetectorKind::None => (Box::new(NoDetector), default),
            DetectorKind::Oracle => {
                let Some(seq) = seq.filter(|s| !s.gt.is_empty()) else {
                    let name = seq
                        .map(|s| s.name.clone())
                        .unwrap_or_else(|| "live input".into());
                    return Err(ReplayError::NoTruthForOracle(name));
                };
                let labels = ground_truth_labels(seq, &LabelConfig::for_sequence(seq));
                let times = seq.imu.iter().map(|s| s.t).collect();
                (Box::new(OracleDetector::new(times, labels.flags)), default)
            }
            DetectorKind::Lstm => {
                let model =
                    Model::load(&self.model).map_err(|e| ReplayError::Model(e.to_string()))?;
                let thr = model.net.cfg.thresholds;
                let det = LstmDetector::with_weights(model, self.weights)
                    .map_err(|e| ReplayError::Model(e.to_string()))?;
                (Box::new(det), thr)
            }
            DetectorKind::Amvd => {
                let det = ClassicalDetector::new(self.amvd)
                    .map_err(|e| ReplayError::Model(e.to_string()))?;
                (Box::new(det), default)
            }
        };
        Ok((det, self.thresholds.unwrap_or(thr)))
    }
}

/// How the filter starts (DESIGN.md: `--init stop|truth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitChoice {
    /// `stop` where the drive starts stopped, `truth` otherwise.
    Auto,
    /// Self-initialise on the first stop the static test finds (≥ `[pipeline.init] min_stop_s`, 1.5 s by
    /// default; heading and position from ground truth).
    Stop,
    /// Attitude, velocity and position from ground truth at the first sample, biases zero
    /// (the AI-IMU protocol for drives that start moving).
    Truth,
}

/// The two methods of the paper's Table I that an IMU alone can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Pure IMU integration: the same propagation, no motion profiles.
    Imu,
    /// The filter with the detector's motion profiles.
    RinsW,
}

impl Method {
    pub fn label(&self) -> &'static str {
        match self {
            Method::Imu => "IMU",
            Method::RinsW => "RINS-W",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{0}: --init truth needs ground truth with attitude at the first IMU sample; use --init stop")]
    NoTruthForInit(String),
    #[error("{0}: --detector oracle needs ground truth (gt.csv)")]
    NoTruthForOracle(String),
    #[error("{0}: no IMU samples")]
    Empty(String),
    #[error("detector: {0}")]
    Model(String),
}

/// The result of one run.
#[derive(Debug, Clone)]
pub struct Run {
    pub method: Method,
    /// The initialisation actually used (`stop` or `truth`).
    pub init: InitChoice,
    /// One output per accepted sample.
    pub outputs: Vec<NavOutput>,
    /// Rejected samples: index in the sequence and why.
    pub rejected: Vec<(usize, Rejection)>,
    pub counters: Counters,
    /// The stop the filter initialised on (`stop` initialisation), the search for stops, and
    /// the at-rest reference at the end.
    pub alignment: Option<Alignment>,
    pub search: StopSearch,
    pub reference: Option<RestSignature>,
}

impl Run {
    /// Why there is no estimate, when the filter never ran: the stop search, in one line.
    pub fn never_initialised(&self, cfg: &PipelineConfig) -> Option<String> {
        let running = self.outputs.iter().any(|o| o.status == Status::Running);
        (!running).then(|| {
            format!(
                "the filter never initialised: {}",
                self.search.describe(&cfg.init)
            )
        })
    }
}

impl Run {
    /// The slip angle and its 1-σ (rad) from the moment the filter runs, as
    /// `eval::slip::score` reads them: (t, β, σ_β).
    pub fn slip_series(&self) -> Vec<(f64, f64, f64)> {
        self.outputs
            .iter()
            .filter(|o| o.status == Status::Running)
            .map(|o| (o.t, o.slip, o.sigma_slip))
            .collect()
    }

    /// The estimated trajectory from the moment the filter runs.
    pub fn trajectory(&self) -> Vec<TrajPoint> {
        self.outputs
            .iter()
            .filter(|o| o.status == Status::Running)
            .map(|o| TrajPoint {
                t: o.t,
                p: o.state.chi.p,
                q: UnitQuaternion::from_rotation_matrix(&o.state.vehicle_attitude()),
            })
            .collect()
    }
}

/// How long a truth start levels the IMU over, s: long enough to average the vibration out,
/// short enough that the truth's velocity change is the vehicle's, not its drift.
pub const LEVELLING_S: f64 = 1.0;

/// A truth start's [`Levelling`]: the IMU's velocity increment over the first
/// [`LEVELLING_S`] against the truth's (None when the truth has no velocity there). A stop
/// levels the IMU from its accelerometer; a drive that starts moving has no stop, and giving
/// the IMU the vehicle's attitude would leave a mounted-off IMU tilted by its mounting, with
/// gravity leaking into the velocity until the pseudo-measurements pull it back.
fn truth_levelling(seq: &Sequence, t0: f64, v0: Vector3<f64>) -> Option<Levelling> {
    let end = seq.imu.partition_point(|s| s.t <= t0 + LEVELLING_S);
    let (imu, span) = velocity_increment(seq.imu.get(..end)?);
    let t1 = t0 + span;
    let g1 = seq.gt.get(seq.gt.partition_point(|g| g.t < t1 - 1e-6))?;
    let ok = span > 0.5 * LEVELLING_S
        && (g1.t - t1).abs() < 0.05
        && g1.v.iter().chain(v0.iter()).all(|x| x.is_finite());
    ok.then(|| Levelling {
        imu,
        world: g1.v - v0 - GRAVITY * span,
    })
}

/// Does the drive start with a stop of ≥ 1 s (gt speed < 0.05 m/s, the data README's stop)?
pub fn starts_stopped(gt: &[GtSample]) -> bool {
    let Some(first) = gt.first() else {
        return false;
    };
    let mut last_still = None;
    for g in gt {
        let speed = g.v.norm();
        // A NaN speed (unknown) ends the stop too.
        if speed.is_nan() || speed >= 0.05 {
            break;
        }
        last_still = Some(g.t);
    }
    last_still.is_some_and(|t| t - first.t >= 1.0)
}

/// Heading (yaw of body x, rad) and position along the truth, for stop initialisation:
/// yaw from the attitude where known, else from the course of the next row moving faster than
/// 1 m/s (GNSS-only truth: the car goes where it points, to within its slip angle).
pub fn init_pose_table(gt: &[GtSample]) -> Vec<(f64, f64, Vector3<f64>)> {
    let mut next_course = None;
    let mut rows: Vec<(f64, f64, Vector3<f64>)> = gt
        .iter()
        .rev()
        .map(|g| {
            if g.v.xy().norm() > 1.0 {
                next_course = Some(g.v.y.atan2(g.v.x));
            }
            let yaw = match g.q {
                Some(q) => q.euler_angles().2,
                None => next_course.unwrap_or(0.0),
            };
            (g.t, yaw, g.p)
        })
        .collect();
    rows.reverse();
    rows
}

/// The scores `detector` gives over `imu` inside the pipeline, as the daemon runs it: the
/// static test initialises the filter and hands the detector the vehicle's at-rest
/// reference, refreshed at confident stops (the detector's own flags at `thresholds`). One
/// per sample (a refused sample repeats the previous scores). Offline scoring must use this,
/// not the detector alone: the invariant inputs read the reference.
pub fn pipeline_scores(
    imu: &[crate::nav::imu::ImuSample],
    detector: Box<dyn Detector>,
    thresholds: Thresholds,
) -> Vec<crate::detector::Scores> {
    let cfg = PipelineConfig {
        thresholds,
        pure_integration: true,
        ..PipelineConfig::default()
    };
    let init = InitMode::Stop(InitPose::Fixed {
        yaw: 0.0,
        position: Vector3::zeros(),
    });
    let mut p = Pipeline::new(cfg, detector, init);
    let mut last = crate::detector::Scores::default();
    imu.iter()
        .map(|s| {
            if let Ok(o) = p.step(s) {
                last = o.scores;
            }
            last
        })
        .collect()
}

/// Run one method over a sequence.
pub fn run(
    seq: &Sequence,
    method: Method,
    detector: &DetectorSpec,
    init: InitChoice,
    cfg: &PipelineConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Run, ReplayError> {
    let first = seq
        .imu
        .first()
        .ok_or_else(|| ReplayError::Empty(seq.name.clone()))?;
    let init = match init {
        InitChoice::Auto
            if seq.gt.first().is_some_and(|g| g.q.is_some()) && !starts_stopped(&seq.gt) =>
        {
            InitChoice::Truth
        }
        InitChoice::Auto => InitChoice::Stop,
        other => other,
    };
    let mode = match init {
        InitChoice::Truth => {
            let g = seq
                .gt
                .iter()
                .find(|g| g.t >= first.t - 1e-6)
                .filter(|g| (g.t - first.t).abs() < 0.05)
                .ok_or_else(|| ReplayError::NoTruthForInit(seq.name.clone()))?;
            let q =
                g.q.ok_or_else(|| ReplayError::NoTruthForInit(seq.name.clone()))?;
            let v = if g.v.iter().all(|x| x.is_finite()) {
                g.v
            } else {
                Vector3::zeros()
            };
            let rot: Rotation3<f64> = q.to_rotation_matrix();
            let level = truth_levelling(seq, first.t, v);
            InitMode::Given(Box::new(given_state(
                rot,
                v,
                g.p,
                &cfg.init,
                &cfg.filter,
                level.as_ref(),
            )))
        }
        _ if seq.gt.is_empty() => InitMode::Stop(InitPose::Fixed {
            yaw: 0.0,
            position: Vector3::zeros(),
        }),
        _ => InitMode::Stop(InitPose::Table(init_pose_table(&seq.gt))),
    };
    let (det, thresholds) = detector.build(Some(seq), cfg.thresholds)?;
    let cfg = PipelineConfig {
        pure_integration: method == Method::Imu,
        thresholds,
        ..*cfg
    };
    let mut pipeline = Pipeline::new(cfg, det, mode);
    let mut outputs = Vec::with_capacity(seq.imu.len());
    let mut rejected = Vec::new();
    let n = seq.imu.len();
    for (i, s) in seq.imu.iter().enumerate() {
        match pipeline.step(s) {
            Ok(o) => outputs.push(o),
            Err(r) => rejected.push((i, r)),
        }
        if i % 4096 == 0 {
            progress(i, n);
        }
    }
    progress(n, n);
    Ok(Run {
        method,
        init,
        outputs,
        rejected,
        counters: *pipeline.counters(),
        alignment: pipeline.alignment().copied(),
        search: *pipeline.stop_search(),
        reference: pipeline.reference().copied(),
    })
}
