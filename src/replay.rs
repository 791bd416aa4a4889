//! Offline runs of the pipeline over a recorded drive: the shell of `rinsw replay` and
//! `rinsw eval`. Chooses the detector and the initial state the evaluation protocol asks for
//! (DESIGN.md "Evaluation protocol"), runs `Pipeline::step` over every sample, and collects
//! the outputs. No files are touched here; the CLI writes them.

use crate::covariance::{Covariances, LearnedNoise, NoiseModel};
use crate::dataset::labels::{ground_truth_labels, LabelConfig};
use crate::dataset::{GtSample, Sequence};
use crate::detector::oracle::OracleDetector;
use crate::detector::spec::{BuildError, DetectorSpec};
use crate::detector::DetectorKind;
use crate::detector::{Detector, Thresholds};
use crate::eval::TrajPoint;
use crate::nav::iekf::NavState;
use crate::nav::imu::{ImuSample, GRAVITY};
use crate::nav::init::{
    given_state, uncalibrated, velocity_increments, Alignment, InitConfig, Levelling,
};
use crate::nav::still::RestSignature;
use crate::output::{Counters, NavOutput, Status};
use crate::pipeline::{InitMode, InitPose, Pipeline, PipelineConfig, Rejection, StopSearch};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;

/// How the filter starts (DESIGN.md: `--init stop|truth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitChoice {
    /// `stop` where the drive starts stopped, `truth` otherwise, and `truth` where the static
    /// test finds no stop in a drive that starts stopped (said on stderr).
    Auto,
    /// Self-initialise on the first stop the static test finds (≥ `[pipeline.init] min_stop_s`, 1.5 s by
    /// default; heading and position from ground truth).
    Stop,
    /// Attitude, velocity and position from ground truth at the first sample, biases zero
    /// (the AI-IMU protocol for drives that start moving).
    Truth,
}

crate::named!(InitChoice, "init mode", [Auto => "auto", Stop => "stop", Truth => "truth"]);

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
    #[error(transparent)]
    Detector(#[from] BuildError),
    #[error("{0}: {1}")]
    Covariance(String, crate::covariance::CovError),
}

/// What feeds the pipeline's pseudo-measurements in one run: the detector, its thresholds,
/// and the learned noise model if any ([`run_parts`]).
pub struct Parts {
    pub detector: Box<dyn Detector>,
    pub thresholds: Thresholds,
    pub noise: Option<Box<dyn NoiseModel>>,
}

/// The IMU's rate, Hz: the inverse of the median sample interval (0 for fewer than two
/// samples).
pub fn imu_rate_hz(seq: &Sequence) -> f64 {
    let mut dt: Vec<f64> = seq.imu.windows(2).map(|w| w[1].t - w[0].t).collect();
    if dt.is_empty() {
        return 0.0;
    }
    let mid = dt.len() / 2;
    let (_, m, _) = dt.select_nth_unstable_by(mid, f64::total_cmp);
    if *m > 0.0 {
        1.0 / *m
    } else {
        0.0
    }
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
    /// Under `--init auto`, a drive that starts stopped but on which the static test found no
    /// stop is run from the truth instead: why (the stop search, in one line).
    pub fell_back: Option<String>,
    /// The learned covariance model scaled N ([`crate::covariance`]).
    pub learned_noise: bool,
    /// Under `covariances = "auto"`, why the fixed N was used instead.
    pub noise_note: Option<String>,
    /// A start from the truth: how the calibrated and the uncalibrated bias priors fared over
    /// the trial (or the whole drive, when shorter), and which went on (`None`: no trial).
    pub bias_trial: Option<BiasTrialOutcome>,
}

/// What the bias trial of a given start found ([`crate::nav::init::InitConfig::bias_trial_s`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BiasTrialOutcome {
    /// Sample time of the decision, s (the trial's end, or the drive's when it is shorter).
    pub t: f64,
    /// ln-likelihood of each filter's updates over the trial.
    pub calibrated: f64,
    pub uncalibrated: f64,
    /// The uncalibrated start went on.
    pub uncalibrated_kept: bool,
}

/// The uncalibrated start beside the running pipeline until the trial's end.
struct BiasTrial {
    challenger: Pipeline,
    until: f64,
    margin: f64,
    /// Time of the last sample both have seen (NaN before the first).
    last_t: f64,
}

impl BiasTrial {
    fn new(challenger: Pipeline, t0: f64, cfg: &InitConfig) -> Self {
        Self {
            challenger,
            until: t0 + cfg.bias_trial_s,
            margin: cfg.bias_trial_margin,
            last_t: f64::NAN,
        }
    }

    /// Step the challenger on `s` too (after `pipeline` gave `step`). While the trial runs,
    /// the output is the uncalibrated start's whenever it leads by the margin so far, the
    /// calibrated one's otherwise: each uses no later sample. At the trial's end, decide,
    /// swapping the challenger into `pipeline` if it leads.
    fn step(
        &mut self,
        s: &ImuSample,
        pipeline: &mut Pipeline,
        step: &mut Result<NavOutput, Rejection>,
    ) -> Option<BiasTrialOutcome> {
        // (Its rejections are the pipeline's own: the same samples, the same limits.)
        let theirs = self.challenger.step(s);
        self.last_t = s.t;
        let (_, _, leads) = self.standing(pipeline);
        if let (true, Ok(mine), Ok(theirs)) = (leads, step.as_mut(), theirs) {
            *mine = theirs;
        }
        (s.t >= self.until).then(|| self.decide(pipeline))
    }

    /// The decision at the end of a drive shorter than the trial.
    fn finish(mut self, pipeline: &mut Pipeline) -> Option<BiasTrialOutcome> {
        self.last_t.is_finite().then(|| self.decide(pipeline))
    }

    /// ln-likelihoods (calibrated, uncalibrated), and whether the uncalibrated start leads by
    /// the margin.
    fn standing(&self, pipeline: &Pipeline) -> (f64, f64, bool) {
        let ll = |p: &Pipeline| p.filter().map_or(f64::NEG_INFINITY, |f| f.log_likelihood());
        let (calibrated, uncalibrated) = (ll(pipeline), ll(&self.challenger));
        (
            calibrated,
            uncalibrated,
            uncalibrated > calibrated + self.margin,
        )
    }

    /// Keep the leader (swapped into `pipeline` if it is the uncalibrated start).
    fn decide(&mut self, pipeline: &mut Pipeline) -> BiasTrialOutcome {
        let (calibrated, uncalibrated, kept) = self.standing(pipeline);
        if kept {
            std::mem::swap(pipeline, &mut self.challenger);
        }
        BiasTrialOutcome {
            t: self.last_t,
            calibrated,
            uncalibrated,
            uncalibrated_kept: kept,
        }
    }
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

    /// The estimated trajectory from the moment the filter runs, with the vehicle's attitude
    /// (what the gateway reports).
    pub fn trajectory(&self) -> Vec<TrajPoint> {
        self.trajectory_with(|s| s.vehicle_attitude())
    }

    /// The same with the IMU's own attitude (for a truth that is the IMU's, as KITTI's OXTS
    /// is: [`crate::eval::frame`]).
    pub fn imu_trajectory(&self) -> Vec<TrajPoint> {
        self.trajectory_with(|s| s.chi.rot)
    }

    fn trajectory_with(&self, attitude: impl Fn(&NavState) -> Rotation3<f64>) -> Vec<TrajPoint> {
        self.outputs
            .iter()
            .filter(|o| o.status == Status::Running)
            .map(|o| TrajPoint {
                t: o.t,
                p: o.state.chi.p,
                q: UnitQuaternion::from_rotation_matrix(&attitude(&o.state)),
            })
            .collect()
    }
}

/// The oracle of a drive: its ground-truth labels (paper Sec. V-B) at its IMU samples.
fn oracle(seq: &Sequence) -> Result<OracleDetector, ReplayError> {
    if seq.gt.is_empty() {
        return Err(ReplayError::NoTruthForOracle(seq.name.clone()));
    }
    let labels = ground_truth_labels(seq, &LabelConfig::for_sequence(seq));
    let times = seq.imu.iter().map(|s| s.t).collect();
    Ok(OracleDetector::new(times, labels.flags))
}

/// How long a truth start levels the IMU over, s: long enough to average the vibration out,
/// short enough that the truth's velocity change is the vehicle's, not its drift.
pub const LEVELLING_S: f64 = 1.0;

/// Blocks of a truth start's levelling window, s: an interval where the IMU has a gap spoils
/// its block only.
pub const LEVELLING_BLOCK_S: f64 = 0.1;

/// The IMU sample a truth start begins at: the first from which the IMU runs [`LEVELLING_S`]
/// without a gap (an interval above `gap_s`), looked for within the first 3 × [`LEVELLING_S`]
/// of data; the first sample when there is none. Started before a gap, the filter would
/// propagate across it on interpolated inputs, and the covariance it then widens by what the
/// gap may have hidden (`[pipeline.limits] gap_gyro_sigma`) would undo the start: KITTI's
/// 2011_09_30_drive_0020 has a 1.74 s gap after its first sample, which widened the attitude's
/// σ from 0.3° to 10°. The samples before it have no estimate.
fn truth_start(imu: &[ImuSample], gap_s: f64) -> usize {
    let Some(t0) = imu.first().map(|s| s.t) else {
        return 0;
    };
    let mut from = 0;
    for (k, w) in imu.windows(2).enumerate() {
        if w[1].t > t0 + 3.0 * LEVELLING_S {
            break;
        }
        if w[1].t - w[0].t > gap_s {
            from = k + 1;
        } else if w[1].t - imu[from].t >= LEVELLING_S - 1e-9 {
            return from;
        }
    }
    0
}

/// A truth start's [`Levelling`]: the IMU's velocity increment over the first
/// [`LEVELLING_S`] of data against the truth's (None when the truth has no velocity there).
/// A stop levels the IMU from its accelerometer; a drive that starts moving has no stop, and
/// giving the IMU the vehicle's attitude would leave a mounted-off IMU tilted by its
/// mounting, with gravity leaking into the velocity until the pseudo-measurements pull it
/// back.
///
/// The window is cut into blocks between truth samples, and a block over which the IMU has a
/// gap (dt > `gap_s`, the pipeline's) is left out: the sample held over a gap is not what
/// the IMU felt there, and KITTI's drives have such gaps at their start (0.16 s in the first
/// second of 2011_09_26_drive_0104, 1.74 s after the first sample of 2011_09_30_drive_0020,
/// which tilted the levelling by 0.3° and 1.6°). The window then runs on until it holds
/// LEVELLING_S without gaps, up to 3 × LEVELLING_S.
fn truth_levelling(seq: &Sequence, t0: f64, gap_s: f64) -> Option<Levelling> {
    let horizon = t0 + 3.0 * LEVELLING_S;
    let end = seq.imu.partition_point(|s| s.t <= horizon);
    let imu = seq.imu.get(..end)?;
    // Block edges: IMU samples LEVELLING_BLOCK_S apart, each with the truth nearest it when
    // that is within half the IMU's usual sample interval (5 ms at least).
    let mut steps: Vec<f64> = imu.windows(2).map(|w| w[1].t - w[0].t).collect();
    steps.sort_by(f64::total_cmp);
    let tolerance = steps
        .get(steps.len() / 2)
        .map_or(0.0, |dt| 0.5 * dt)
        .max(5e-3);
    let truth_at = |t: f64| {
        let k = seq.gt.partition_point(|g| g.t < t);
        [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter_map(|j| seq.gt.get(j))
            .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
            .filter(|g| (g.t - t).abs() <= tolerance && g.v.iter().all(|x| x.is_finite()))
            .map(|g| g.v)
    };
    let start = imu.partition_point(|s| s.t < t0 - 1e-9);
    let mut edges: Vec<(usize, Vector3<f64>)> = Vec::new();
    for (k, sample) in imu.iter().enumerate().skip(start) {
        let due = edges
            .last()
            .is_none_or(|&(j, _)| sample.t - imu[j].t >= LEVELLING_BLOCK_S - 1e-6);
        match (due, truth_at(sample.t)) {
            (true, Some(v)) => edges.push((k, v)),
            // The window starts within 50 ms of t0 (as the start's truth may: the IMU turns
            // little meanwhile), or not at all.
            _ if edges.is_empty() && sample.t > t0 + 0.05 => return None,
            _ => {}
        }
    }
    let &(first, _) = edges.first()?;
    let cuts: Vec<usize> = edges.iter().skip(1).map(|e| e.0 - first).collect();
    let last = edges.last()?.0;
    let increments = velocity_increments(imu.get(first..=last)?, &cuts, gap_s);
    let mut level = Levelling {
        imu: Vector3::zeros(),
        world: Vector3::zeros(),
    };
    let mut span = 0.0;
    for (inc, w) in increments.iter().zip(edges.windows(2)) {
        if inc.gap || span >= LEVELLING_S - 1e-6 {
            continue;
        }
        level.imu += inc.sum;
        level.world += w[1].1 - w[0].1 - GRAVITY * inc.span;
        span += inc.span;
    }
    (span > 0.5 * LEVELLING_S).then_some(level)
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

/// The scores `detector` gives over `imu` inside the pipeline, as the daemon runs it (with
/// the default pipeline settings): the static test initialises the filter and hands the
/// detector the vehicle's at-rest reference, the first white still window
/// ([`Pipeline::reference`]). One per sample (a refused sample repeats the previous scores).
/// Offline scoring must use this, not the detector alone: the invariant inputs read the
/// reference.
pub fn pipeline_scores(
    imu: &[crate::nav::imu::ImuSample],
    detector: Box<dyn Detector>,
    thresholds: Thresholds,
) -> Vec<crate::detector::Scores> {
    pipeline_scores_and_rest(imu, detector, thresholds).0
}

/// [`pipeline_scores`], and the index of the first sample at which the pipeline had seen the
/// IMU at rest ([`Pipeline::seen_at_rest`]; from there on a learned detector's stop calls
/// act), if it ever did.
pub fn pipeline_scores_and_rest(
    imu: &[crate::nav::imu::ImuSample],
    detector: Box<dyn Detector>,
    thresholds: Thresholds,
) -> (Vec<crate::detector::Scores>, Option<usize>) {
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
    let mut seen = None;
    let scores = imu
        .iter()
        .enumerate()
        .map(|(i, s)| {
            if let Ok(o) = p.step(s) {
                last = o.scores;
            }
            if seen.is_none() && p.seen_at_rest() {
                seen = Some(i);
            }
            last
        })
        .collect();
    (scores, seen)
}

/// Run one method over a sequence. Under [`InitChoice::Auto`] a drive that starts stopped is
/// run from its first stop; if the static test finds none (an IMU whose stops it cannot
/// tell, e.g. one that filters its output below 5 Hz) and the truth has an attitude at the
/// first sample, it is run again from the truth, and [`Run::fell_back`] says why: an offline
/// evaluation then still has a row, as a drive that starts moving does.
pub fn run(
    seq: &Sequence,
    method: Method,
    detector: &DetectorSpec,
    init: InitChoice,
    cfg: &PipelineConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Run, ReplayError> {
    let mut noise_note = None;
    let model = match (cfg.filter.covariances, &detector.covariances) {
        (Covariances::Fixed, _) | (_, None) => None,
        (mode, Some(m)) => {
            let rate = imu_rate_hz(seq);
            match m.check_rate(rate) {
                Ok(()) => Some(m),
                Err(e) if mode == Covariances::Learned => {
                    return Err(ReplayError::Covariance(seq.name.clone(), e))
                }
                Err(_) => {
                    let [lo, hi] = m.cfg.rates_hz;
                    noise_note = Some(format!(
                        "fixed covariances: the covariance model takes IMUs of {lo:.0}–{hi:.0} Hz, this one runs at {rate:.1} Hz"
                    ));
                    None
                }
            }
        }
    };
    let mut parts = || -> Result<Parts, ReplayError> {
        let (det, thresholds) = build_detector(seq, detector, cfg)?;
        let noise = model.map(|m| Box::new(LearnedNoise::new(m.clone())) as Box<dyn NoiseModel>);
        Ok(Parts {
            detector: det,
            thresholds,
            noise,
        })
    };
    let mut r = run_parts(seq, method, &mut parts, init, cfg, progress)?;
    r.noise_note = noise_note;
    Ok(r)
}

/// The detector `detector` asks for on `seq` (the oracle from its truth), and the thresholds
/// the pipeline uses with it.
pub fn build_detector(
    seq: &Sequence,
    detector: &DetectorSpec,
    cfg: &PipelineConfig,
) -> Result<(Box<dyn Detector>, Thresholds), ReplayError> {
    let oracle = match detector.kind {
        DetectorKind::Oracle => Some(oracle(seq)?),
        _ => None,
    };
    Ok(detector.build(oracle, cfg.thresholds)?)
}

/// [`run`] with the detector and noise model `parts` builds (once per attempt: a fallback to
/// the truth start builds them again).
pub fn run_parts(
    seq: &Sequence,
    method: Method,
    parts: &mut dyn FnMut() -> Result<Parts, ReplayError>,
    init: InitChoice,
    cfg: &PipelineConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Run, ReplayError> {
    let auto = init == InitChoice::Auto;
    let has_truth_start = seq.gt.first().is_some_and(|g| g.q.is_some());
    if seq.imu.is_empty() {
        return Err(ReplayError::Empty(seq.name.clone()));
    }
    let init = match init {
        InitChoice::Auto if has_truth_start && !starts_stopped(&seq.gt) => InitChoice::Truth,
        InitChoice::Auto => InitChoice::Stop,
        other => other,
    };
    // A truth start begins where the IMU first runs a levelling window without a gap: a gap
    // right after it would widen the attitude it was given by what the gap may have hidden.
    let start = match init {
        InitChoice::Truth => truth_start(&seq.imu, cfg.limits.gap_s),
        _ => 0,
    };
    let first = &seq.imu[start];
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
            let level = truth_levelling(seq, first.t, cfg.limits.gap_s);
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
    // A given start trusts a calibrated IMU's zero biases; an uncalibrated start runs beside
    // it for the trial (`InitConfig::bias_trial_s`), and the better predictor goes on.
    let challenger = match &mode {
        InitMode::Given(g) if cfg.init.bias_trial_s > 0.0 && method == Method::RinsW => {
            Some(InitMode::Given(Box::new(uncalibrated(g, &cfg.init))))
        }
        _ => None,
    };
    let mut build = |mode: InitMode| -> Result<Pipeline, ReplayError> {
        let Parts {
            detector: det,
            thresholds,
            noise,
        } = parts()?;
        let run_cfg = PipelineConfig {
            pure_integration: method == Method::Imu,
            thresholds,
            ..*cfg
        };
        let mut pipeline = Pipeline::new(run_cfg, det, mode);
        if let Some(n) = noise {
            pipeline = pipeline.with_noise(n);
        }
        Ok(pipeline)
    };
    let mut pipeline = build(mode)?;
    let mut trial = match challenger {
        Some(m) => Some(BiasTrial::new(build(m)?, first.t, &cfg.init)),
        None => None,
    };
    let mut outputs = Vec::with_capacity(seq.imu.len());
    let mut rejected = Vec::new();
    let mut bias_trial = None;
    let n = seq.imu.len();
    for (i, s) in seq.imu.iter().enumerate().skip(start) {
        let mut step = pipeline.step(s);
        if let Some(t) = &mut trial {
            if let Some(outcome) = t.step(s, &mut pipeline, &mut step) {
                bias_trial = Some(outcome);
                trial = None;
            }
        }
        match step {
            Ok(o) => outputs.push(o),
            Err(r) => rejected.push((i, r)),
        }
        if i % 4096 == 0 {
            progress(i, n);
        }
    }
    if let Some(t) = trial {
        // The drive ended within the trial: decided on all of it.
        bias_trial = t.finish(&mut pipeline);
    }
    progress(n, n);
    let r = Run {
        bias_trial,
        method,
        init,
        outputs,
        rejected,
        counters: *pipeline.counters(),
        alignment: pipeline.alignment().copied(),
        search: *pipeline.stop_search(),
        reference: pipeline.reference().copied(),
        fell_back: None,
        learned_noise: pipeline.learned_noise(),
        noise_note: None,
    };
    match r.never_initialised(cfg) {
        Some(why) if auto && init == InitChoice::Stop && has_truth_start => {
            match run_parts(seq, method, parts, InitChoice::Truth, cfg, progress) {
                Ok(t) => Ok(Run {
                    fell_back: Some(why),
                    ..t
                }),
                // No truth sample at the first IMU sample: the stop run says why there is
                // no row.
                Err(ReplayError::NoTruthForInit(_)) => Ok(r),
                Err(e) => Err(e),
            }
        }
        _ => Ok(r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{GtSample, Rejections};
    use crate::nav::imu::ImuSample;
    use crate::nav::init::velocity_increment;
    use nalgebra::UnitQuaternion;

    /// A drive that starts braking at 2 m/s², an IMU tilted by (1°, −2°, 0), and a 0.3 s gap
    /// in the IMU 0.2 s in, during which the car brakes harder (4 m/s²) without the IMU
    /// seeing it. The truth is at every 10 ms, with the gap too.
    fn braking_drive_with_a_gap() -> (Sequence, Rotation3<f64>) {
        let imu_attitude = Rotation3::from_euler_angles(1f64.to_radians(), -2f64.to_radians(), 0.0);
        let decel = |t: f64| if (0.205..0.5).contains(&t) { 4.0 } else { 2.0 };
        let (mut imu, mut gt) = (Vec::new(), Vec::new());
        let mut v = 15.0;
        for k in 0..=150 {
            let t = k as f64 * 0.01;
            let force = Vector3::new(-decel(t), 0.0, 0.0) - GRAVITY;
            if !(0.205..0.5).contains(&t) {
                imu.push(ImuSample::new(
                    t,
                    Vector3::zeros(),
                    imu_attitude.inverse() * force,
                ));
            }
            gt.push(GtSample {
                t,
                p: Vector3::zeros(),
                q: Some(UnitQuaternion::identity()),
                v: Vector3::new(v, 0.0, 0.0),
            });
            v -= decel(t) * 0.01;
        }
        let seq = Sequence {
            name: "braking".into(),
            source: String::new(),
            dir: Default::default(),
            imu,
            gt,
            rejected: Rejections::default(),
        };
        (seq, imu_attitude)
    }

    /// The tilt by which `attitude` misses the levelling: the angle between world and
    /// attitude · imu.
    fn miss_deg(level: &Levelling, attitude: &Rotation3<f64>) -> f64 {
        (attitude * level.imu).angle(&level.world).to_degrees()
    }

    #[test]
    fn a_truth_start_begins_where_the_imu_first_runs_a_second_without_a_gap() {
        let at = |times: &[f64]| -> Vec<ImuSample> {
            times
                .iter()
                .map(|&t| ImuSample::new(t, Vector3::zeros(), Vector3::zeros()))
                .collect()
        };
        let every = |from: f64, to: f64| -> Vec<f64> {
            let n = ((to - from) / 0.01).round() as usize;
            (0..=n).map(|k| from + k as f64 * 0.01).collect()
        };
        // No gap: the first sample.
        assert_eq!(truth_start(&at(&every(0.0, 5.0)), 0.05), 0);
        // A gap after the first sample (KITTI 0020): the sample after it.
        let mut t = vec![0.0];
        t.extend(every(1.74, 5.0));
        assert_eq!(truth_start(&at(&t), 0.05), 1);
        // Two gaps in the first second: after the second.
        let mut t = every(0.0, 0.3);
        t.extend(every(0.5, 0.8));
        t.extend(every(1.0, 5.0));
        let imu = at(&t);
        assert_eq!(imu[truth_start(&imu, 0.05)].t, 1.0);
        // No whole second without a gap in the first three: the first sample, as before.
        let t: Vec<f64> = (0..40).map(|k| k as f64 * 0.1).collect();
        assert_eq!(truth_start(&at(&t), 0.05), 0);
        assert_eq!(truth_start(&[], 0.05), 0);
    }

    #[test]
    fn a_truth_start_levels_without_the_blocks_over_an_imu_gap() {
        let (seq, imu_attitude) = braking_drive_with_a_gap();
        let level = truth_levelling(&seq, 0.0, 0.05).expect("levelling");
        let miss = miss_deg(&level, &imu_attitude);
        assert!(miss < 0.01, "the gap-free blocks level the IMU: {miss}°");
        // One second of data without the gap (the window ran on to 1.3 s): 1 s of the 2 m/s²
        // braking, none of the 4 m/s² that the IMU did not see.
        let braking = level.world + GRAVITY * 1.0;
        assert!(
            (braking - Vector3::new(-2.0, 0.0, 0.0)).norm() < 1e-9,
            "1 s of gap-free data: {braking}"
        );
        // Across the gap, the held sample misses the harder braking (0.6 m/s over 9.8 m/s).
        let end = seq.imu.partition_point(|s| s.t <= LEVELLING_S);
        let (naive, t1) = velocity_increment(&seq.imu[..end]);
        let g1 = &seq.gt[(t1 * 100.0).round() as usize];
        let naive = Levelling {
            imu: naive,
            world: g1.v - seq.gt[0].v - GRAVITY * t1,
        };
        let naive_miss = miss_deg(&naive, &imu_attitude);
        assert!(naive_miss > 2.0, "{naive_miss}°");
    }

    /// 4 s parked by the truth (v = 0, level), but the IMU wobbles slowly all the while, as an
    /// IMU whose stops the static test cannot tell: no still window ever.
    fn parked_drive_the_static_test_cannot_tell() -> Sequence {
        let (mut imu, mut gt) = (Vec::new(), Vec::new());
        for k in 0..400 {
            let t = k as f64 * 0.01;
            let wobble = Vector3::new(0.3 * (std::f64::consts::PI * t).sin(), 0.0, 0.0);
            imu.push(ImuSample::new(t, Vector3::zeros(), wobble - GRAVITY));
            gt.push(GtSample {
                t,
                p: Vector3::zeros(),
                q: Some(UnitQuaternion::identity()),
                v: Vector3::zeros(),
            });
        }
        Sequence {
            name: "parked".into(),
            source: String::new(),
            dir: Default::default(),
            imu,
            gt,
            rejected: Rejections::default(),
        }
    }

    #[test]
    fn auto_starts_a_parked_drive_from_the_truth_when_the_static_test_finds_no_stop() {
        let seq = parked_drive_the_static_test_cannot_tell();
        assert!(starts_stopped(&seq.gt));
        let cfg = PipelineConfig::default();
        let none = DetectorSpec::new(DetectorKind::None);
        let run_with = |init| run(&seq, Method::RinsW, &none, init, &cfg, &mut |_, _| {});
        let stop = run_with(InitChoice::Stop).expect("stop run");
        assert_eq!(stop.init, InitChoice::Stop);
        assert!(stop.fell_back.is_none());
        assert!(stop.never_initialised(&cfg).is_some());
        let auto = run_with(InitChoice::Auto).expect("auto run");
        assert_eq!(auto.init, InitChoice::Truth);
        let why = auto
            .fell_back
            .as_deref()
            .expect("auto says why it fell back");
        assert!(why.contains("no stop found"), "{why}");
        assert!(auto.never_initialised(&cfg).is_none());
        assert!(auto.outputs.iter().all(|o| o.status == Status::Running));
        // Without a truth attitude there is nothing to fall back to: the stop run stands.
        let mut no_attitude = seq.clone();
        for g in &mut no_attitude.gt {
            g.q = None;
        }
        let r = run(
            &no_attitude,
            Method::RinsW,
            &none,
            InitChoice::Auto,
            &cfg,
            &mut |_, _| {},
        )
        .expect("run");
        assert!(r.fell_back.is_none() && r.never_initialised(&cfg).is_some());
    }
}
