//! Training the covariance model end to end through the filter (`rinsw train-cov`).
//!
//! The loss is what the model is for: the KITTI t_rel of the filter's own trajectory on each
//! training drive, run exactly as `rinsw eval` runs them (the same pipeline, the same
//! initialisation, the default detector): their mean t_rel ([`loss`]). Only the noise of y_lat / y_up differs from
//! one candidate to the next, so each drive is prepared once ([`Drive::prepare`]): the
//! detector's scores and the invariant features the pipeline fed are recorded, and every
//! candidate replays them through the pipeline with its own factors.
//!
//! Why not a regression onto the truth: the ground truth gives the real lateral and vertical
//! velocities, but using their 1 s spread as σ (×3 … ×100) made t_rel worse on the odometry
//! drives (5.65 … 2.08 % against 1.74 % fixed; `models/README.md`): the pseudo-measurement's
//! errors are correlated in time, and a small true lateral velocity does not mean y_lat
//! deserves more weight. The filter is not differentiable here, so the search is CMA-ES
//! (the `cmaes` crate) over the network's few dozen weights, from zero (the fixed N).
//! Candidates are evaluated in parallel (rayon); the result depends only on the seed.
//!
//! The model kept is the search's mean at the generation whose validation loss (drives not
//! trained on) is lowest.

use super::{CovConfig, CovModel, NoiseModel, RateMeter, MAX_INPUTS};
use crate::dataset::{GtSample, Sequence};
use crate::detector::invariant::InvariantFrontEnd;
use crate::detector::spec::DetectorSpec;
use crate::detector::{Detector, DetectorKind, Scores, Thresholds};
use crate::eval::frame::{truth_for, TRelFrame};
use crate::eval::kitti::t_rel;
use crate::nav::iekf::NoiseScale;
use crate::nav::imu::ImuSample;
use crate::nav::still::RestSignature;
use crate::pipeline::PipelineConfig;
use crate::replay::{self, InitChoice, Method, Parts, ReplayError};
use std::sync::{Arc, Mutex};

/// The search's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainCovConfig {
    /// The invariant features the network reads ([`crate::detector::invariant::NAMES`]).
    pub features: Vec<String>,
    /// Hidden units (0: linear).
    pub hidden: usize,
    /// Each factor (N_lat, N_up) stays within 10^lo … 10^hi ([`CovConfig::log10_range`]).
    pub log10_range: [[f64; 2]; 2],
    pub seed: u64,
    /// Candidates per generation (0: CMA-ES's default, 4 + 3 ln n).
    pub population: usize,
    pub generations: usize,
    /// CMA-ES's initial step, in weight units.
    pub sigma0: f64,
    /// The rates the model accepts: those trained on, widened by this factor each way.
    pub rate_margin: f64,
}

impl Default for TrainCovConfig {
    fn default() -> Self {
        Self {
            features: [
                "rate",
                "acc_across_gravity",
                "acc_change_2s",
                "slow_gyro_1s",
                "slow_acc_1s",
                "rel_spread_gyro",
                "rel_spread_acc",
                "ratio_gyro_1s",
            ]
            .map(String::from)
            .to_vec(),
            hidden: 4,
            log10_range: [[-1.0, 1.0], [-1.0, 0.1]],
            seed: 1,
            population: 0,
            generations: 40,
            sigma0: 0.5,
            rate_margin: 1.25,
        }
    }
}

/// One drive, prepared for the search: what the pipeline's detector and noise model saw.
pub struct Drive {
    pub seq: Sequence,
    /// The initialisation `eval` used (`stop`, or `truth` for a drive that starts moving or
    /// on which no stop was found).
    pub init: InitChoice,
    detector: DetectorKind,
    waits_for_rest: bool,
    thresholds: Thresholds,
    /// The detector's scores, one per accepted sample.
    scores: Arc<[Scores]>,
    /// The front end's features at each block.
    blocks: Vec<[f32; MAX_INPUTS]>,
    /// The stream's rate there, as [`super::LearnedNoise`] measures it.
    rates: Vec<f64>,
    /// Per accepted sample: 1 + the block whose features hold there (0: none yet).
    block_of: Arc<[u32]>,
    /// t_rel with the fixed N, %.
    pub fixed_t_rel: Option<f64>,
    /// The truth as Table I scores it (its attitude in the vehicle frame: `eval::frame`).
    truth: Vec<GtSample>,
}

/// Passes a detector's scores through and keeps them.
struct RecordScores {
    inner: Box<dyn Detector>,
    out: Arc<Mutex<Vec<Scores>>>,
}

impl Detector for RecordScores {
    fn kind(&self) -> DetectorKind {
        self.inner.kind()
    }
    fn step(&mut self, s: &ImuSample) -> Scores {
        let sc = self.inner.step(s);
        if let Ok(mut o) = self.out.lock() {
            o.push(sc);
        }
        sc
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn set_reference(&mut self, r: &RestSignature) {
        self.inner.set_reference(r);
    }
    fn waits_for_rest(&self) -> bool {
        self.inner.waits_for_rest()
    }
}

/// Recorded scores, replayed in order.
struct ReplayScores {
    kind: DetectorKind,
    waits: bool,
    scores: Arc<[Scores]>,
    next: usize,
}

impl Detector for ReplayScores {
    fn kind(&self) -> DetectorKind {
        self.kind
    }
    fn step(&mut self, _s: &ImuSample) -> Scores {
        let s = self.scores.get(self.next).copied().unwrap_or_default();
        self.next += 1;
        s
    }
    // (The recorded scores already hold the resets the pipeline asked for.)
    fn reset(&mut self) {}
    fn waits_for_rest(&self) -> bool {
        self.waits
    }
}

#[derive(Default)]
struct Recorded {
    blocks: Vec<[f32; MAX_INPUTS]>,
    /// The stream's rate at each block ([`RateMeter`]).
    rates: Vec<f64>,
    block_of: Vec<u32>,
}

/// The fixed N, recording the features a learned model would have read.
struct RecordFeatures {
    front: InvariantFrontEnd,
    rate: RateMeter,
    out: Arc<Mutex<Recorded>>,
}

impl NoiseModel for RecordFeatures {
    fn step(&mut self, s: &ImuSample) -> NoiseScale {
        self.rate.push(s.t);
        let f = self.front.push(s);
        if let Ok(mut o) = self.out.lock() {
            if let Some(f) = f {
                let mut b = [0f32; MAX_INPUTS];
                b.copy_from_slice(&f[..MAX_INPUTS]);
                o.blocks.push(b);
                o.rates.push(self.rate.rate_hz());
            }
            let n = o.blocks.len() as u32;
            o.block_of.push(n);
        }
        NoiseScale::default()
    }
    fn reset(&mut self) {
        self.front.reset();
        // The factors return to 1 after a reset, until the next block.
        if let Ok(mut o) = self.out.lock() {
            o.blocks.push([f32::NAN; MAX_INPUTS]);
            o.rates.push(f64::NAN);
        }
    }
    fn set_reference(&mut self, r: &RestSignature) {
        self.front.set_reference(r);
    }
}

/// Per-block factors of a model, replayed per sample.
struct ReplayNoise {
    /// Factors per block (index 0: none yet).
    scales: Vec<NoiseScale>,
    block_of: Arc<[u32]>,
    next: usize,
}

impl NoiseModel for ReplayNoise {
    fn step(&mut self, _s: &ImuSample) -> NoiseScale {
        let b = self.block_of.get(self.next).copied().unwrap_or(0) as usize;
        self.next += 1;
        self.scales.get(b).copied().unwrap_or_default()
    }
    fn reset(&mut self) {}
}

impl Drive {
    /// Run `seq` once as `eval` does (`detector`, fixed N, `--init auto`), recording what the
    /// detector and a noise model see.
    pub fn prepare(
        seq: Sequence,
        detector: &DetectorSpec,
        cfg: &PipelineConfig,
    ) -> Result<Self, ReplayError> {
        type Rec = (Arc<Mutex<Vec<Scores>>>, Arc<Mutex<Recorded>>);
        let mut last: Option<Rec> = None;
        let mut meta = (DetectorKind::None, false, cfg.thresholds);
        let run = {
            let mut parts = || -> Result<Parts, ReplayError> {
                let (det, thresholds) = replay::build_detector(&seq, detector, cfg)?;
                meta = (det.kind(), det.waits_for_rest(), thresholds);
                let rec: Rec = Default::default();
                let parts = Parts {
                    detector: Box::new(RecordScores {
                        inner: det,
                        out: rec.0.clone(),
                    }),
                    thresholds,
                    noise: Some(Box::new(RecordFeatures {
                        front: InvariantFrontEnd::new(),
                        rate: RateMeter::default(),
                        out: rec.1.clone(),
                    })),
                };
                last = Some(rec);
                Ok(parts)
            };
            replay::run_parts(
                &seq,
                Method::RinsW,
                &mut parts,
                InitChoice::Auto,
                cfg,
                &mut |_, _| {},
            )?
        };
        let (scores, rec) = last.ok_or_else(|| ReplayError::Empty(seq.name.clone()))?;
        let scores: Vec<Scores> = scores.lock().map(|s| s.clone()).unwrap_or_default();
        let rec = rec
            .lock()
            .map(|mut r| std::mem::take(&mut *r))
            .unwrap_or_default();
        let truth = truth_for(&seq.gt, TRelFrame::Vehicle);
        let fixed = t_rel(&run.trajectory(), &truth);
        Ok(Self {
            init: run.init,
            detector: meta.0,
            waits_for_rest: meta.1,
            thresholds: meta.2,
            scores: scores.into(),
            blocks: rec.blocks,
            rates: rec.rates,
            block_of: rec.block_of.into(),
            fixed_t_rel: fixed.map(|t| t.mean_pct),
            truth,
            seq,
        })
    }

    /// The features of every block (a reset is a block of NaN).
    pub fn blocks(&self) -> impl Iterator<Item = &[f32; MAX_INPUTS]> {
        self.blocks.iter()
    }

    /// The drive's t_rel, %, as Table I scores it, with `model`'s noise (`None`: the fixed N);
    /// `None` if no segment fits (or the filter never ran).
    pub fn t_rel(&self, model: Option<&CovModel>, cfg: &PipelineConfig) -> Option<f64> {
        let run = self.run(model, cfg).ok()?;
        t_rel(&run.trajectory(), &self.truth).map(|t| t.mean_pct)
    }

    /// Replay the drive with `model`'s noise.
    pub fn run(
        &self,
        model: Option<&CovModel>,
        cfg: &PipelineConfig,
    ) -> Result<replay::Run, ReplayError> {
        let scales: Vec<NoiseScale> = std::iter::once(NoiseScale::default())
            .chain(
                self.blocks
                    .iter()
                    .zip(&self.rates)
                    .map(|(f, &rate)| match model {
                        Some(m) if !f[0].is_nan() && m.takes_rate(rate) => m.scale(f),
                        _ => NoiseScale::default(),
                    }),
            )
            .collect();
        let mut parts = || -> Result<Parts, ReplayError> {
            Ok(Parts {
                detector: Box::new(ReplayScores {
                    kind: self.detector,
                    waits: self.waits_for_rest,
                    scores: self.scores.clone(),
                    next: 0,
                }),
                thresholds: self.thresholds,
                noise: Some(Box::new(ReplayNoise {
                    scales: scales.clone(),
                    block_of: self.block_of.clone(),
                    next: 0,
                })),
            })
        };
        replay::run_parts(
            &self.seq,
            Method::RinsW,
            &mut parts,
            self.init,
            cfg,
            &mut |_, _| {},
        )
    }
}

/// Drives the fixed N loses (t_rel above this, %) are left out of the loss: a filter that
/// has lost its heading says nothing about the noise of y_lat (2011_09_26_drive_0093: 66 %,
/// which alone would make the mean of eight drives).
pub const LOST_T_REL_PCT: f64 = 10.0;

/// The drives the loss counts: those with a t_rel with the fixed N, below [`LOST_T_REL_PCT`].
pub fn scored<'a>(drives: &[&'a Drive]) -> Vec<&'a Drive> {
    drives
        .iter()
        .copied()
        .filter(|d| d.fixed_t_rel.is_some_and(|t| t <= LOST_T_REL_PCT))
        .collect()
}

/// The search's loss: the mean t_rel, %, over the [`scored`] drives, the number Table I
/// prints. A drive that loses its t_rel under `model` counts as 100 %.
pub fn loss(drives: &[&Drive], model: Option<&CovModel>, cfg: &PipelineConfig) -> f64 {
    let v: Vec<f64> = scored(drives)
        .iter()
        .map(|d| match model {
            None => d.fixed_t_rel.unwrap_or(100.0),
            Some(_) => d.t_rel(model, cfg).unwrap_or(100.0).min(100.0),
        })
        .collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

/// The normalisation of the inputs: mean and spread of each feature over the training
/// blocks (resets and not-yet-filled windows excluded; a constant feature gets spread 1).
pub fn normalisation(drives: &[&Drive], index: &[usize]) -> (Vec<f64>, Vec<f64>) {
    let mut sum = vec![0f64; index.len()];
    let mut sq = vec![0f64; index.len()];
    let mut n = 0usize;
    for d in drives {
        for f in d.blocks.iter().filter(|f| !f[0].is_nan()) {
            for (k, &i) in index.iter().enumerate() {
                let x = f64::from(f[i]);
                sum[k] += x;
                sq[k] += x * x;
            }
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sq
        .iter()
        .zip(&mean)
        .map(|(s, m)| {
            let v = (s / n - m * m).max(0.0).sqrt();
            if v > 1e-9 {
                v
            } else {
                1.0
            }
        })
        .collect();
    (mean, std)
}

/// One generation of the search, for progress reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Generation {
    pub index: usize,
    /// The best candidate's training loss, %.
    pub best: f64,
    /// The search mean's validation loss, %.
    pub validation: f64,
}

/// What the search did: [`loss`] of the fixed N and of the model kept, %.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    pub fixed_train: f64,
    pub fixed_validation: f64,
    pub train: f64,
    pub validation: f64,
    /// The generation kept (0: the start, the fixed N).
    pub kept: usize,
    pub evaluations: usize,
    pub history: Vec<Generation>,
}

/// Train the covariance model on `train`, selecting on `validation` (see the module doc).
pub fn train(
    train: &[&Drive],
    validation: &[&Drive],
    tc: &TrainCovConfig,
    cfg: &PipelineConfig,
    progress: &mut dyn FnMut(&Generation),
) -> Result<(CovModel, TrainReport), String> {
    let all: Vec<&Drive> = train.iter().chain(validation).copied().collect();
    let index = super::feature_index(&tc.features)?;
    let (mean, std) = normalisation(train, &index);
    let mut rates: Vec<f64> = all.iter().map(|d| replay::imu_rate_hz(&d.seq)).collect();
    rates.retain(|r| r.is_finite() && *r > 0.0);
    let lo = rates.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = rates.iter().copied().fold(0.0, f64::max);
    if rates.is_empty() {
        return Err("no drive to train on".into());
    }
    let base = CovConfig {
        features: tc.features.clone(),
        hidden: tc.hidden,
        log10_range: tc.log10_range,
        rates_hz: [lo / tc.rate_margin, hi * tc.rate_margin],
        mean,
        std,
        provenance: serde_json::Value::Null,
    };
    let n = CovModel::param_count(index.len(), tc.hidden);
    let model_at = |theta: &[f64]| CovModel::from_params(base.clone(), theta);
    let fixed_train = loss(train, None, cfg);
    let fixed_validation = if validation.is_empty() {
        fixed_train
    } else {
        loss(validation, None, cfg)
    };
    let objective = |x: &cmaes::DVector<f64>| -> f64 {
        match model_at(x.as_slice()) {
            Ok(m) => loss(train, Some(&m), cfg),
            Err(_) => f64::INFINITY,
        }
    };
    // From the fixed N: zero weights, the output biases at the neutral value.
    let mut start = vec![0.0; n];
    start[n - 2] = base.neutral_bias(0);
    start[n - 1] = base.neutral_bias(1);
    let mut opts = cmaes::CMAESOptions::new(start.clone(), tc.sigma0)
        .seed(tc.seed)
        .max_generations(tc.generations.max(1));
    if tc.population > 0 {
        opts = opts.population_size(tc.population);
    }
    let mut es = opts
        .build(objective)
        .map_err(|e| format!("CMA-ES: {e:?}"))?;
    let mut kept = (start, fixed_validation, 0usize);
    let mut history = Vec::new();
    for g in 1..=tc.generations {
        let done = es.next_parallel();
        let theta = es.mean().as_slice().to_vec();
        let m = model_at(&theta)?;
        // (Without validation drives the mean is judged on the training drives.)
        let validation_loss = if validation.is_empty() {
            loss(train, Some(&m), cfg)
        } else {
            loss(validation, Some(&m), cfg)
        };
        let best = es.current_best_individual().map_or(f64::NAN, |i| i.value);
        let gen = Generation {
            index: g,
            best,
            validation: validation_loss,
        };
        progress(&gen);
        history.push(gen);
        if validation_loss < kept.1 {
            kept = (theta, validation_loss, g);
        }
        if done.is_some() {
            break;
        }
    }
    let evaluations = es.function_evals();
    let model = model_at(&kept.0)?;
    let report = TrainReport {
        fixed_train,
        fixed_validation,
        train: loss(train, Some(&model), cfg),
        // (Of the model returned: at generation 0 its weights are the start's rounded to f32,
        // a factor 1 ± 1e-7, not exactly the fixed N.)
        validation: if validation.is_empty() {
            loss(train, Some(&model), cfg)
        } else {
            loss(validation, Some(&model), cfg)
        },
        kept: kept.2,
        evaluations,
        history,
    };
    Ok((model, report))
}
