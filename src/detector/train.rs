//! Training of the LSTM detector (paper Sec. V-B), deterministic given the seed.
//!
//! - Loss: binary cross-entropy on logits in the stable form
//!   `max(x, 0) − x·y + log(1 + e^(−|x|))` (candle's built-in form overflows for large
//!   logits), averaged over the labelled (block, profile) pairs only: a profile the truth does
//!   not support (WID has no attitude: no ang/lat/up labels) or a block outside the truth is
//!   masked out. Each entry can be weighted: per profile (`profile_weight`; z^VEL is the one
//!   the filter freezes on, and the rarest) and, for z^VEL, `boundary_weight` within
//!   `boundary_s` of a stop's start or end — the deceleration into a stop, its first seconds
//!   and the moment it ends are where a detector that needs seconds of stillness is wrong, and
//!   they are a few percent of the samples. Validation (early stopping) uses the same weights.
//! - Windows of `window_s` seconds with random starts; where a drive has stops of ≥ 1 s, half
//!   the windows start inside one (paper: "constrains each starting sequence to be a stop"), so
//!   the recurrent state learns from a known-still beginning, as the filter initialises. Only
//!   stop starts (tried first) taught the network that stops come at the start: on held-out
//!   KITTI drives its zero-velocity recall was 0.3.
//! - Adam (AdamW with zero weight decay), learning rate halved when the validation loss has not
//!   improved for `lr_patience` epochs; early stopping after `patience` epochs without
//!   improvement, or when `max_minutes` is spent; the best validation weights are kept. With
//!   `min_epochs`, the validation loss only counts from that epoch on: a validation set with a
//!   handful of stops has lucky epochs, and the best one was epoch 1–7 in 5 of about 12 runs.
//! - Dropout 0.4 on every LSTM output, from a seeded generator (candle's CPU generator cannot
//!   be seeded), like the weight initialisation ([`Model::init`]).
//! - Augmentation, drawn per window, for moving to another IMU or mounting: white noise added
//!   to every sample (σ_ω ~ U(0, `gyro_noise`), σ_a ~ U(0, `acc_noise`)), constant bias
//!   offsets (N(0, `gyro_bias`²), N(0, `acc_bias`²) per axis) and a mounting rotation of
//!   U(0, `mount_deg`) about a random axis applied to ω and a; optionally a left-right
//!   mirror of half the windows (`mirror`) and a random gain on the vibration (`vibration`).

use super::features::{
    feature_count, run_front_end, Features, InputKind, Normalisation, BASE_FEATURES, MAX_FEATURES,
    STD_FLOOR,
};
use super::invariant::{INVARIANT_FEATURES, STEP_S};
use super::lstm::{lock_vars, Arch, Model, ModelConfig, ModelError};
use super::score::Confusion;
use super::Thresholds;
use crate::dataset::labels::{ground_truth_labels, labelled, long_stops, LabelConfig};
use crate::dataset::Sequence;
use crate::nav::imu::{ImuSample, MotionFlags};
use crate::nav::init::InitConfig;
use crate::nav::lie::So3;
use crate::nav::still::{RestSignature, StopFinder};
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Augmentation amounts (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    pub gyro_noise: f64,
    pub acc_noise: f64,
    pub gyro_bias: f64,
    pub acc_bias: f64,
    pub mount_deg: f64,
    /// Reflect half the windows left-right (y → −y): the same drive in a mirrored world,
    /// turns the other way; ω = (−ωx, ωy, −ωz), a = (ax, −ay, az). Labels are unchanged.
    #[serde(default)]
    pub mirror: bool,
    /// Play half the windows backwards, the IMU turned by 180° about its z axis: a drive that
    /// starts from a stop becomes one that brakes into a stop after minutes of driving, still
    /// driving forwards. Time reversal alone gives ω(t) → −ω(−t) and a(t) → a(−t) (a car
    /// reversing); the turn makes it forward again: ω = (ωx, ωy, −ωz), a = (−ax, −ay, az),
    /// samples and labels in reverse order. Zero velocity, zero angular velocity, zero lateral
    /// and zero vertical velocity all stay true where they were. Most training stops are at a
    /// drive's start, where the recurrent state is fresh; the held-out stops the detector
    /// misses are mid-drive ones.
    #[serde(default)]
    pub reverse: bool,
    /// Vibration gain: each window's within-block spread is scaled by g, ln g ~ U(−v, v)
    /// shared by the six channels plus N(0, (v/3)²) per channel. A car idles (and rides) with
    /// a vibration that depends on the engine speed, the load and how the IMU is mounted:
    /// WID's stops read from 0.1 to 0.8 m/s² of spread in different trials of the same car.
    /// Applied to the block features (the spread is what they carry of it), so it is exact.
    #[serde(default)]
    pub vibration: f64,
    /// Share of the windows whose IMU low-passes its output: a first-order filter at a cutoff
    /// drawn log-uniformly in [`LOW_PASS_HZ`], after the noise (the filter is in the IMU).
    /// Many CAN IMUs filter at 5–30 Hz; the real drives and the simulator do not.
    #[serde(default)]
    pub low_pass: f64,
}

/// Range of the [`Augment::low_pass`] cutoffs, Hz.
pub const LOW_PASS_HZ: (f64, f64) = (5.0, 30.0);

impl Default for Augment {
    fn default() -> Self {
        // Small enough not to bury the stop signature of a quiet IMU (KITTI's OXTS at rest:
        // gyro 6e-4 rad/s, accelerometer 0.01 m/s²): noise up to about that level, biases
        // of a calibrated MEMS, a few degrees of mounting.
        Self {
            gyro_noise: 0.001,
            acc_noise: 0.01,
            gyro_bias: 0.002,
            acc_bias: 0.05,
            mount_deg: 3.0,
            mirror: false,
            reverse: false,
            vibration: 0.0,
            low_pass: 0.0,
        }
    }
}

/// Training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub seed: u64,
    /// Which inputs the network reads (see [`super::invariant`]).
    #[serde(default)]
    pub inputs: InputKind,
    /// Invariant inputs: with probability ½ a window's inputs are computed from up to this
    /// many seconds before it (no loss there), so that it starts with the at-rest reference
    /// of an earlier stop, as after a warm start; the recurrent state still starts at zero.
    #[serde(default)]
    pub burn_in_s: f64,
    pub arch: Arch,
    pub hidden: usize,
    pub head_hidden: usize,
    pub subsample: usize,
    /// Blocks of the trailing-spread input (0 = none; see [`super::features`]). `rinsw train`
    /// defaults to 5, the shipped model's; 0 here keeps library callers on the older input.
    pub spread_blocks: usize,
    pub window_s: f64,
    /// Shortest random window, s (0: a random window fits in its drive, so in a drive
    /// shorter than `window_s` it always starts at the first sample; see [`window_start`]).
    pub min_window_s: f64,
    pub batch: usize,
    pub batches_per_epoch: usize,
    pub max_epochs: usize,
    pub lr: f64,
    pub lr_patience: usize,
    pub patience: usize,
    /// Epochs before the validation loss counts: no best weights kept, no learning-rate
    /// halving, no early stop before this epoch (1: from the first).
    pub min_epochs: usize,
    pub dropout: f32,
    pub max_minutes: f64,
    pub augment: Augment,
    /// Loss weight per profile (vel, ang, lat, up).
    pub profile_weight: [f32; 4],
    /// Extra loss weight on z^VEL within `boundary_s` of a stop's start or end: the
    /// deceleration into a stop, its first seconds, the moment it ends.
    pub boundary_weight: f32,
    pub boundary_s: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            inputs: InputKind::Invariant,
            burn_in_s: 60.0,
            arch: Arch::Shared,
            hidden: 64,
            head_hidden: 32,
            subsample: 10,
            spread_blocks: 0,
            window_s: 60.0,
            min_window_s: 0.0,
            batch: 8,
            batches_per_epoch: 40,
            max_epochs: 60,
            lr: 1e-3,
            lr_patience: 3,
            patience: 8,
            min_epochs: 1,
            dropout: 0.4,
            max_minutes: 25.0,
            augment: Augment::default(),
            profile_weight: [1.0; 4],
            boundary_weight: 1.0,
            boundary_s: 2.0,
        }
    }
}

/// One drive prepared for training: raw samples, per-sample targets and masks, stop starts.
pub struct TrainSeq {
    pub name: String,
    /// The drive's source (`kitti`, `wid`, `vn100`, `sim`...).
    pub source: String,
    /// Mean sample rate, Hz.
    pub rate: f64,
    pub imu: Vec<ImuSample>,
    pub flags: Vec<MotionFlags>,
    /// Per sample and profile: is there a label.
    pub mask: Vec<[bool; 4]>,
    /// First sample index of each stop of ≥ 1 s.
    pub stop_starts: Vec<(usize, usize)>,
    /// Sample indices where the z^VEL label changes (first sample of the new value).
    pub vel_changes: Vec<usize>,
}

impl TrainSeq {
    /// Labels from ground truth (paper Sec. V-B, thresholds per source: [`LabelConfig`]).
    pub fn from_sequence(seq: &Sequence) -> Self {
        let cfg = LabelConfig::for_sequence(seq);
        let labels = ground_truth_labels(seq, &cfg);
        // The samples the truth really labels (inside its span and not in a long gap, where
        // the flags read NONE = "unknown"), the same ones scoring counts.
        let covered = labelled(seq, &cfg);
        let av = labels.available;
        let mask = covered
            .iter()
            .map(|&c| [c && av.vel, c && av.ang, c && av.lat, c && av.up])
            .collect();
        let stop_starts = long_stops(seq, &labels, 1.0);
        let vel_changes = (1..labels.flags.len())
            .filter(|&i| {
                av.vel
                    && covered[i]
                    && covered[i - 1]
                    && labels.flags[i].vel != labels.flags[i - 1].vel
            })
            .collect();
        Self {
            name: seq.name.clone(),
            source: seq.source.clone(),
            rate: sample_rate(&seq.imu),
            imu: seq.imu.clone(),
            flags: labels.flags,
            mask,
            stop_starts,
            vel_changes,
        }
    }
}

/// Mean sample rate of `imu`, Hz (100 when it cannot be told).
pub fn sample_rate(imu: &[ImuSample]) -> f64 {
    match (imu.first(), imu.last()) {
        (Some(a), Some(b)) if b.t > a.t => (imu.len() as f64 - 1.0) / (b.t - a.t),
        _ => 100.0,
    }
}

/// The at-rest reference the pipeline gives the detector over `imu`: the first still window
/// of the static test whose noise is white (`nav::still`, default settings; a window of a
/// coloured IMU initialises the filter but is no reference), as (index of the sample completing
/// it, signature); none if the test never passes. The pipeline does not refresh it at later
/// stops, and neither does training: a reference refreshed at labelled stops tells the
/// network where the labels are (a refreshed spread reads exactly "as now"), which the live
/// detector, refreshing on its own flags, could never know.
pub fn reference_schedule(imu: &[ImuSample]) -> Vec<(usize, RestSignature)> {
    let init = InitConfig::default();
    let mut finder = StopFinder::new(init.still(), init.min_stop_s);
    imu.iter()
        .enumerate()
        .find_map(|(i, s)| {
            let w = finder.push(s).filter(|w| w.white)?;
            Some((i, RestSignature::from_window(&w)))
        })
        .into_iter()
        .collect()
}

/// A training window turned into model inputs: normalised features, targets, mask.
struct Window {
    x: Vec<Features>,
    y: Vec<[f32; 4]>,
    m: Vec<[f32; 4]>,
}

fn targets(flags: MotionFlags) -> [f32; 4] {
    let f = |b: bool| if b { 1.0 } else { 0.0 };
    [f(flags.vel), f(flags.ang), f(flags.lat), f(flags.up)]
}

/// How much each labelled (block, profile) entry counts in the loss.
#[derive(Debug, Clone, Copy)]
struct LossWeights {
    profile: [f32; 4],
    boundary: f32,
    boundary_s: f64,
    /// The rate that turns `boundary_s` into samples: the first drive's for raw inputs (as
    /// trained before multi-rate data), each drive's own (`None`) for invariant inputs.
    rate: Option<f64>,
}

impl LossWeights {
    const PLAIN: Self = Self {
        profile: [1.0; 4],
        boundary: 1.0,
        boundary_s: 0.0,
        rate: None,
    };

    fn of(cfg: &TrainConfig, rate: Option<f64>) -> Self {
        Self {
            profile: cfg.profile_weight,
            boundary: cfg.boundary_weight,
            boundary_s: cfg.boundary_s.max(0.0),
            rate,
        }
    }

    /// Weights of sample `i` of `seq`.
    fn at(&self, seq: &TrainSeq, i: usize) -> [f32; 4] {
        let mut w = seq.mask[i].map(|b| if b { 1.0 } else { 0.0 });
        for (w, p) in w.iter_mut().zip(self.profile) {
            *w *= p;
        }
        let boundary_n = (self.boundary_s * self.rate.unwrap_or(seq.rate)) as usize;
        if self.boundary != 1.0 && boundary_n > 0 {
            let k = seq.vel_changes.partition_point(|&c| c <= i);
            let near = |c: usize| c.abs_diff(i) <= boundary_n;
            let close = (k > 0 && near(seq.vel_changes[k - 1]))
                || seq.vel_changes.get(k).is_some_and(|&c| near(c));
            if close {
                w[0] *= self.boundary;
            }
        }
        w
    }
}

/// First sample of a training window of `win` samples. Half the windows start inside a stop
/// of ≥ 1 s where the drive has one (the paper's rule: the recurrent state starts from a
/// known-still vehicle), half anywhere: only stop starts teach the network that stops come
/// first, and it then misses the ones in the middle of a drive. "Anywhere" is uniform over the
/// starts that leave `min_win` samples (the window is cut at the drive's end), or, with
/// `min_win` = 0, over those that fit the whole window. The second is the older rule: most
/// KITTI drives are shorter than a 60 s window, so every such window is the same whole drive
/// and a mid-drive stop is only ever seen after the same history.
fn window_start(seq: &TrainSeq, win: usize, min_win: usize, rng: &mut StdRng) -> usize {
    let n = seq.imu.len();
    if !seq.stop_starts.is_empty() && rng.random::<bool>() {
        let (a, e) = seq.stop_starts[rng.random_range(0..seq.stop_starts.len())];
        return rng.random_range(a..e.max(a + 1));
    }
    let room = if min_win == 0 { win } else { min_win.min(win) };
    rng.random_range(0..n.saturating_sub(room).max(1))
}

/// The model inputs of samples `start..start + len` of `seq` (cut at its end), augmented
/// when `aug` is given. Invariant inputs may be computed from `burn` samples earlier (the
/// front end and the static test run over them; the window's blocks are the ones kept).
fn window(
    seq: &TrainSeq,
    start: usize,
    len: usize,
    burn: usize,
    cfg: &ModelConfig,
    weights: &LossWeights,
    aug: Option<(&Augment, &mut StdRng)>,
) -> Window {
    let burn = burn.min(start);
    let from = start - burn;
    let end = (start + len).min(seq.imu.len());
    let mut imu: Vec<ImuSample> = seq.imu[from..end].to_vec();
    let mut gains = None;
    let mut reversed = false;
    if let Some((a, rng)) = aug {
        if a.vibration > 0.0 {
            let v = a.vibration;
            let shared = rng.random_range(-v..=v);
            let mut g = [0.0; 6];
            for g in &mut g {
                let own: f64 = StandardNormal.sample(rng);
                *g = (shared + own * v / 3.0).exp();
            }
            gains = Some(g);
        }
        let sg = rng.random_range(0.0..=a.gyro_noise.max(0.0));
        let sa = rng.random_range(0.0..=a.acc_noise.max(0.0));
        let n3 = |rng: &mut StdRng, s: f64| {
            Vector3::new(
                StandardNormal.sample(rng),
                StandardNormal.sample(rng),
                StandardNormal.sample(rng),
            ) * s
        };
        let bg = n3(rng, a.gyro_bias);
        let ba = n3(rng, a.acc_bias);
        let axis: Vector3<f64> = n3(rng, 1.0);
        let angle = rng.random_range(0.0..=a.mount_deg.max(0.0)).to_radians();
        let rot = So3::exp(&(axis.normalize() * angle));
        let mirror = a.mirror && rng.random::<bool>();
        // Drawn only when enabled, so runs without it keep their random stream.
        reversed = a.reverse && burn == 0 && rng.random::<bool>();
        if reversed {
            reverse_in_time(&mut imu);
        }
        for s in &mut imu {
            if mirror {
                s.gyro = Vector3::new(-s.gyro.x, s.gyro.y, -s.gyro.z);
                s.acc.y = -s.acc.y;
            }
            s.gyro = rot * s.gyro + bg + n3(rng, sg);
            s.acc = rot * s.acc + ba + n3(rng, sa);
        }
        // Drawn only when enabled, so runs without it keep their random stream.
        if a.low_pass > 0.0 && rng.random::<f64>() < a.low_pass {
            let (lo, hi) = LOW_PASS_HZ;
            let cutoff = (lo.ln() + rng.random::<f64>() * (hi / lo).ln()).exp();
            crate::sim::low_pass(&mut imu, cutoff);
        }
    }
    // The drive's sample behind window sample i.
    let n = imu.len();
    let source = |i: usize| from + if reversed { n - 1 - i } else { i };
    let references = match cfg.inputs {
        InputKind::Raw => Vec::new(),
        InputKind::Invariant => reference_schedule(&imu),
    };
    let mut fe = cfg.front_end();
    let (mut feats, mut ends) = run_front_end(&mut fe, &imu, &references);
    // Keep the blocks that end inside the window proper.
    let keep = ends.partition_point(|&i| i < burn);
    feats.drain(..keep);
    ends.drain(..keep);
    if let Some(gain) = gains {
        for f in &mut feats {
            scale_spread(f, &gain, cfg.features());
        }
    }
    let x = feats.iter().map(|f| cfg.normalisation.apply(f)).collect();
    let y = ends
        .iter()
        .map(|&i| targets(seq.flags[source(i)]))
        .collect();
    let m = ends.iter().map(|&i| weights.at(seq, source(i))).collect();
    Window { x, y, m }
}

/// Play `imu` backwards as a forward-driving vehicle ([`Augment::reverse`]): the last sample
/// first, times mirrored within the same span (still increasing), ω = (ωx, ωy, −ωz),
/// a = (−ax, −ay, az).
fn reverse_in_time(imu: &mut [ImuSample]) {
    let (Some(first), Some(last)) = (imu.first(), imu.last()) else {
        return;
    };
    let span = first.t + last.t;
    imu.reverse();
    for s in imu {
        s.t = span - s.t;
        s.gyro.z = -s.gyro.z;
        s.acc.x = -s.acc.x;
        s.acc.y = -s.acc.y;
    }
}

/// Scale the within-block spread of the six channels of `f` (its first `count` features) by
/// `gain` (exact on the ln(std + floor) features of one block). The trailing spread, when
/// present, is scaled the same way; there it is an approximation, as that spread also holds
/// the changes of the block means, which the gain does not touch.
fn scale_spread(f: &mut Features, gain: &[f64; 6], count: usize) {
    for off in [6, BASE_FEATURES].into_iter().filter(|&o| o + 6 <= count) {
        for (k, g) in gain.iter().enumerate() {
            let std = ((f[off + k] as f64).exp() - STD_FLOOR).max(0.0);
            f[off + k] = (g * std + STD_FLOOR).ln() as f32;
        }
    }
}

/// Stable masked BCE on logits, averaged over the labelled entries.
pub fn masked_bce(logits: &Tensor, y: &Tensor, m: &Tensor) -> candle_core::Result<Tensor> {
    let zeros = logits.zeros_like()?;
    let pos = logits.maximum(&zeros)?;
    let soft = logits.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    let per = ((pos - (logits * y)?)? + soft)?;
    let n = m.sum_all()?.to_scalar::<f32>()?.max(1.0);
    (per * m)?.sum_all()? / n as f64
}

/// Windows as tensors `[batch, len, nf]` (the first `nf` features), `[batch, len, 4]` twice.
fn stack(ws: &[Window], len: usize, nf: usize) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
    let b = ws.len();
    let nf = nf.min(MAX_FEATURES);
    let mut x = vec![0f32; b * len * nf];
    let mut y = vec![0f32; b * len * 4];
    let mut m = vec![0f32; b * len * 4];
    for (i, w) in ws.iter().enumerate() {
        for t in 0..w.x.len().min(len) {
            x[(i * len + t) * nf..(i * len + t + 1) * nf].copy_from_slice(&w.x[t][..nf]);
            y[(i * len + t) * 4..(i * len + t + 1) * 4].copy_from_slice(&w.y[t]);
            m[(i * len + t) * 4..(i * len + t + 1) * 4].copy_from_slice(&w.m[t]);
        }
    }
    let d = Device::Cpu;
    Ok((
        Tensor::from_vec(x, (b, len, nf), &d)?,
        Tensor::from_vec(y, (b, len, 4), &d)?,
        Tensor::from_vec(m, (b, len, 4), &d)?,
    ))
}

/// What one epoch did.
#[derive(Debug, Clone, Serialize)]
pub struct EpochReport {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    pub lr: f64,
    pub elapsed_s: f64,
    pub best: bool,
}

/// The outcome of training.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    pub epochs: Vec<EpochReport>,
    pub best_epoch: usize,
    pub best_val_loss: f64,
    pub stopped_because: String,
    pub elapsed_s: f64,
}

/// Mean masked loss over whole validation drives (no dropout, no augmentation).
pub fn validation_loss(model: &Model, val: &[TrainSeq]) -> Result<f64, ModelError> {
    weighted_validation_loss(model, val, &LossWeights::PLAIN)
}

/// [`validation_loss`] with the training's loss weights (what early stopping watches).
fn weighted_validation_loss(
    model: &Model,
    val: &[TrainSeq],
    weights: &LossWeights,
) -> Result<f64, ModelError> {
    let cfg = &model.net.cfg;
    let (mut sum, mut n) = (0.0, 0.0);
    for s in val {
        let w = window(s, 0, s.imu.len(), 0, cfg, weights, None);
        for ((l, y), m) in stream_logits(model, &w.x)?.iter().zip(&w.y).zip(&w.m) {
            for k in 0..4 {
                let (x, y, m) = (f64::from(l[k]), f64::from(y[k]), f64::from(m[k]));
                sum += m * (x.max(0.0) - x * y + (-x.abs()).exp().ln_1p());
                n += m;
            }
        }
    }
    Ok(if n > 0.0 { sum / n } else { f64::NAN })
}

/// The four logits at each of `x` (normalised inputs from a zero state), by the streaming
/// step: a whole-drive forward through candle would build a graph as deep as the drive
/// (12 690 steps for a 21-minute drive), whose recursive drop overflows the stack.
fn stream_logits(model: &Model, x: &[Features]) -> Result<Vec<[f32; 4]>, ModelError> {
    let mut net = super::lstm::stream::StreamNet::from_model(model)?;
    Ok(x.iter().map(|f| net.step(f)).collect())
}

/// The configuration of the network `cfg` trains, its input normalisation fitted on `data`
/// (each drive's inputs as the pipeline would compute them, references included).
fn model_config(data: &[TrainSeq], cfg: &TrainConfig, thresholds: Thresholds) -> ModelConfig {
    let count = match cfg.inputs {
        InputKind::Raw => feature_count(cfg.spread_blocks),
        InputKind::Invariant => INVARIANT_FEATURES,
    };
    let mut mc = ModelConfig {
        arch: cfg.arch,
        hidden: cfg.hidden,
        layers: 2,
        head_hidden: cfg.head_hidden,
        inputs: cfg.inputs,
        subsample: cfg.subsample,
        spread_blocks: cfg.spread_blocks,
        normalisation: Normalisation {
            mean: vec![0.0; count],
            std: vec![1.0; count],
        },
        thresholds,
        trained: serde_json::Value::Null,
    };
    let all_feats: Vec<Features> = data
        .iter()
        .flat_map(|s| window(s, 0, s.imu.len(), 0, &mc, &LossWeights::PLAIN, None).x)
        .collect();
    mc.normalisation = Normalisation::fit(all_feats.iter(), count);
    mc
}

/// Train a detector. `on_batch(epoch, batch, loss)` and `on_epoch(report)` report progress.
pub fn train(
    data: &[TrainSeq],
    val: &[TrainSeq],
    cfg: &TrainConfig,
    thresholds: Thresholds,
    on_batch: &mut dyn FnMut(usize, usize, f64),
    on_epoch: &mut dyn FnMut(&EpochReport),
) -> Result<(Model, TrainReport), ModelError> {
    let model = Model::init(model_config(data, cfg, thresholds), cfg.seed)?;
    train_from(model, false, data, val, cfg, on_batch, on_epoch)
}

/// Fine-tune `model` (per-vehicle training: a shipped model on a vehicle's own drives). Its
/// architecture, inputs and input normalisation are kept, the ones of `cfg` ignored: the
/// weights were learnt on that normalisation. Early stopping keeps the best validation
/// weights, so a fine-tuning that does not help returns the model it started from.
pub fn fine_tune(
    model: Model,
    data: &[TrainSeq],
    val: &[TrainSeq],
    cfg: &TrainConfig,
    on_batch: &mut dyn FnMut(usize, usize, f64),
    on_epoch: &mut dyn FnMut(&EpochReport),
) -> Result<(Model, TrainReport), ModelError> {
    let mc = &model.net.cfg;
    let cfg = TrainConfig {
        inputs: mc.inputs,
        arch: mc.arch,
        hidden: mc.hidden,
        head_hidden: mc.head_hidden,
        subsample: mc.subsample,
        spread_blocks: mc.spread_blocks,
        ..cfg.clone()
    };
    train_from(model, true, data, val, &cfg, on_batch, on_epoch)
}

/// The training loop from `model`. With `baseline`, `model`'s own validation loss is the
/// best to beat (epoch 0), so training returns it unchanged unless an epoch does better.
fn train_from(
    model: Model,
    baseline: bool,
    data: &[TrainSeq],
    val: &[TrainSeq],
    cfg: &TrainConfig,
    on_batch: &mut dyn FnMut(usize, usize, f64),
    on_epoch: &mut dyn FnMut(&EpochReport),
) -> Result<(Model, TrainReport), ModelError> {
    let started = Instant::now();
    let mut rng = StdRng::seed_from_u64(cfg.seed);
    let mut opt = AdamW::new(
        model.vars.all_vars(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;

    // Raw inputs step every `subsample` samples at the first drive's rate (as they always
    // have); invariant inputs every 0.1 s, with windows in seconds at each drive's own rate.
    let first_rate = data
        .iter()
        .filter_map(|s| Some((s.imu.len() as f64 - 1.0) / (s.imu.last()?.t - s.imu.first()?.t)))
        .find(|r| r.is_finite())
        .unwrap_or(100.0);
    let raw = cfg.inputs == InputKind::Raw;
    let rate_of = |s: &TrainSeq| if raw { first_rate } else { s.rate };
    let samples = |s: &TrainSeq, secs: f64| (secs.max(0.0) * rate_of(s)) as usize;
    let weights = LossWeights::of(cfg, raw.then_some(first_rate));
    let steps = if raw {
        ((cfg.window_s * first_rate) as usize).max(cfg.subsample) / cfg.subsample
    } else {
        (cfg.window_s / STEP_S).ceil() as usize + 1
    };
    let usable: Vec<&TrainSeq> = data
        .iter()
        .filter(|s| s.imu.len() >= cfg.subsample.max(samples(s, 0.2)) * 2)
        .collect();
    if usable.is_empty() {
        return Err(ModelError::Candle(candle_core::Error::Msg(
            "no training drive is long enough".into(),
        )));
    }

    let mut best = (f64::INFINITY, 0usize, snapshot(&model)?);
    if baseline {
        best.0 = weighted_validation_loss(&model, val, &weights)?;
    }
    let mut lr = cfg.lr;
    let mut since_best = 0;
    let mut epochs = Vec::new();
    let mut stopped = format!("max epochs ({})", cfg.max_epochs);
    let dropout_p = cfg.dropout;
    for epoch in 1..=cfg.max_epochs {
        let mut train_sum = 0.0;
        for b in 0..cfg.batches_per_epoch {
            let mut ws = Vec::with_capacity(cfg.batch);
            for _ in 0..cfg.batch {
                let s = usable[rng.random_range(0..usable.len())];
                let win = samples(s, cfg.window_s).max(cfg.subsample);
                let start = window_start(s, win, samples(s, cfg.min_window_s), &mut rng);
                // Drawn only for invariant inputs, so raw runs keep their random stream.
                let burn = if !raw && rng.random::<bool>() {
                    samples(s, cfg.burn_in_s)
                } else {
                    0
                };
                ws.push(window(
                    s,
                    start,
                    win,
                    burn,
                    &model.net.cfg,
                    &weights,
                    Some((&cfg.augment, &mut rng)),
                ));
            }
            let (x, y, m) = stack(&ws, steps, model.net.cfg.features())?;
            let mut drop = |t: &Tensor| -> candle_core::Result<Tensor> {
                if dropout_p <= 0.0 {
                    return Ok(t.clone());
                }
                let keep = 1.0 - dropout_p;
                let mask: Vec<f32> = (0..t.elem_count())
                    .map(|_| {
                        if rng.random::<f32>() < keep {
                            1.0 / keep
                        } else {
                            0.0
                        }
                    })
                    .collect();
                t * Tensor::from_vec(mask, t.shape(), &Device::Cpu)?
            };
            let logits = model.net.forward(&x, &mut drop)?;
            let loss = masked_bce(&logits, &y, &m)?;
            opt.backward_step(&loss)?;
            let l = loss.to_scalar::<f32>()? as f64;
            train_sum += l;
            on_batch(epoch, b, l);
        }
        let val_loss = weighted_validation_loss(&model, val, &weights)?;
        let counted = epoch >= cfg.min_epochs;
        let improved = counted && val_loss < best.0;
        if improved {
            best = (val_loss, epoch, snapshot(&model)?);
            since_best = 0;
        } else if counted {
            since_best += 1;
            if since_best % cfg.lr_patience.max(1) == 0 {
                lr *= 0.5;
                opt.set_learning_rate(lr);
            }
        }
        let report = EpochReport {
            epoch,
            train_loss: train_sum / cfg.batches_per_epoch.max(1) as f64,
            val_loss,
            lr,
            elapsed_s: started.elapsed().as_secs_f64(),
            best: improved,
        };
        on_epoch(&report);
        epochs.push(report);
        if since_best >= cfg.patience {
            stopped = format!(
                "early stopping: no validation improvement for {} epochs",
                cfg.patience
            );
            break;
        }
        if started.elapsed().as_secs_f64() > cfg.max_minutes * 60.0 {
            stopped = format!("time budget ({} min)", cfg.max_minutes);
            break;
        }
    }
    if best.1 == 0 && !baseline {
        // No epoch reached `min_epochs` (time budget or `max_epochs`): keep the last weights.
        if let Some(last) = epochs.last() {
            best = (last.val_loss, last.epoch, snapshot(&model)?);
        }
    }
    restore(&model, &best.2)?;
    let report = TrainReport {
        epochs,
        best_epoch: best.1,
        best_val_loss: best.0,
        stopped_because: stopped,
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    Ok((model, report))
}

/// Thresholds for z^VEL and z^ANG chosen on validation drives: for each, the smallest
/// threshold in 0.50…0.99 whose precision on the validation blocks reaches `precision`
/// (a false stop freezes the filter, a missed one only costs dead reckoning, paper Sec. IV-A)
/// while it still finds [`CALIBRATION_MIN_RECALL`] of them; where none does, the one of
/// `base`. z^LAT and z^UP keep `base`. Returns the thresholds and, per profile, the validation
/// precision and recall at the chosen threshold.
pub fn calibrate_thresholds(
    model: &Model,
    val: &[TrainSeq],
    precision: f64,
    base: Thresholds,
) -> Result<(Thresholds, [(f64, f64); 2]), ModelError> {
    let cfg = &model.net.cfg;
    // (score, label) of every labelled validation block, for vel and ang.
    let mut pairs: [Vec<(f32, bool)>; 2] = [Vec::new(), Vec::new()];
    for s in val {
        let w = window(s, 0, s.imu.len(), 0, cfg, &LossWeights::PLAIN, None);
        for (t, l) in stream_logits(model, &w.x)?.iter().enumerate() {
            for k in 0..2 {
                if w.m[t][k] > 0.0 {
                    pairs[k].push((super::lstm::sigmoid(l[k]), w.y[t][k] > 0.5));
                }
            }
        }
    }
    let (vel, vel_pr) = choose_threshold(&pairs[0], precision, base.vel);
    let (ang, ang_pr) = choose_threshold(&pairs[1], precision, base.ang);
    let out = Thresholds { vel, ang, ..base };
    let stats = [vel_pr, ang_pr];
    Ok((out, stats))
}

/// The least validation recall a calibrated threshold must keep: with noisy labels the
/// precision target can be met only by flagging a handful of blocks, which says nothing.
pub const CALIBRATION_MIN_RECALL: f64 = 0.5;

/// The confusion of flagging `score ≥ th` over (score, label) pairs.
fn confusion_at(pairs: &[(f32, bool)], th: f32) -> Confusion {
    let mut c = Confusion::default();
    for &(sc, y) in pairs {
        match (sc >= th, y) {
            (true, true) => c.tp += 1,
            (true, false) => c.fp += 1,
            (false, true) => c.fn_ += 1,
            (false, false) => c.tn += 1,
        }
    }
    c
}

/// The smallest threshold in 0.50…0.99 reaching `precision` at a recall of at least
/// [`CALIBRATION_MIN_RECALL`] on `pairs`, else `default`; with its precision and recall.
fn choose_threshold(pairs: &[(f32, bool)], precision: f64, default: f32) -> (f32, (f64, f64)) {
    let chosen = (50..=99)
        .map(|c| c as f32 / 100.0)
        .find(|&th| {
            let c = confusion_at(pairs, th);
            c.tp > 0 && c.precision() >= precision && c.recall() >= CALIBRATION_MIN_RECALL
        })
        .unwrap_or(default);
    let c = confusion_at(pairs, chosen);
    (chosen, (c.precision(), c.recall()))
}

fn snapshot(model: &Model) -> Result<Vec<(String, Tensor)>, ModelError> {
    let data = lock_vars(&model.vars)?;
    Ok(data
        .iter()
        .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
        .collect::<candle_core::Result<_>>()?)
}

fn restore(model: &Model, snap: &[(String, Tensor)]) -> Result<(), ModelError> {
    let data = lock_vars(&model.vars)?;
    for (k, t) in snap {
        if let Some(v) = data.get(k) {
            v.set(t)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_needs_the_precision_and_half_the_stops() {
        // 10 stop blocks scoring 0.55, 0.595, …, 0.955 and 10 moving blocks: 8 at 0.52, 2 at 0.90.
        let mut pairs: Vec<(f32, bool)> =
            (0..10).map(|k| (0.55 + 0.045 * k as f32, true)).collect();
        pairs.extend((0..8).map(|_| (0.52, false)));
        pairs.extend((0..2).map(|_| (0.90, false)));
        // Precision 0.8: 0.53 flags all ten stops and the two loud moving blocks (10/12).
        let (th, (p, r)) = choose_threshold(&pairs, 0.8, 0.95);
        assert!(
            (th - 0.53).abs() < 1e-6 && (p - 10.0 / 12.0).abs() < 1e-9 && r == 1.0,
            "{th} {p} {r}"
        );
        // Precision 0.99 is first reached at 0.91, where 2 stops of 10 are left: refused, the
        // default is kept.
        let c91 = confusion_at(&pairs, 0.91);
        let (p91, r91) = (c91.precision(), c91.recall());
        assert!(p91 == 1.0 && (r91 - 0.2).abs() < 1e-9, "{p91} {r91}");
        let (th, (_, r)) = choose_threshold(&pairs, 0.99, 0.95);
        assert_eq!(th, 0.95);
        assert!((r - 0.1).abs() < 1e-9, "{r}");
        // No stop at all: the default, with no recall.
        let none: Vec<(f32, bool)> = (0..5).map(|_| (0.9, false)).collect();
        let (th, (p, r)) = choose_threshold(&none, 0.9, 0.9);
        assert_eq!(th, 0.9);
        assert!(p == 0.0 && r.is_nan(), "{p} {r}");
    }
    use crate::detector::features::sequence_features;
    use crate::sim::{simulate, urban_drive, ImuErrors};

    fn sim_seq(seed: u64, secs: f64) -> TrainSeq {
        let sc = urban_drive(secs, seed).expect("scenario");
        let d = simulate(&sc, 100.0, &ImuErrors::mti300(), seed).expect("sim");
        let mut s = d.to_sequence(&format!("sim{seed}"));
        s.source = "sim".into();
        TrainSeq::from_sequence(&s)
    }

    fn quiet_train(data: &[TrainSeq], val: &[TrainSeq], cfg: &TrainConfig) -> (Model, TrainReport) {
        train(
            data,
            val,
            cfg,
            Thresholds::default(),
            &mut |_, _, _| {},
            &mut |_| {},
        )
        .expect("train")
    }

    fn small() -> TrainConfig {
        TrainConfig {
            hidden: 8,
            head_hidden: 8,
            window_s: 20.0,
            batch: 2,
            batches_per_epoch: 4,
            max_epochs: 3,
            patience: 10,
            lr: 1e-2,
            ..TrainConfig::default()
        }
    }

    /// 10 s at 100 Hz: driving, a stop from 4 s to 7 s, driving; vel labelled only.
    fn stop_seq() -> TrainSeq {
        let n = 1000;
        let imu: Vec<ImuSample> = (0..n)
            .map(|i| ImuSample {
                t: i as f64 * 0.01,
                gyro: Vector3::new(0.01, 0.02, 0.3),
                acc: Vector3::new(0.5, 1.5, 9.8),
            })
            .collect();
        let flags: Vec<MotionFlags> = (0..n)
            .map(|i| MotionFlags {
                vel: (400..700).contains(&i),
                ..MotionFlags::NONE
            })
            .collect();
        TrainSeq {
            name: "stop".into(),
            source: "test".into(),
            rate: 100.0,
            imu,
            flags,
            mask: vec![[true, false, false, false]; n],
            stop_starts: vec![(400, 700)],
            vel_changes: vec![400, 700],
        }
    }

    #[test]
    fn loss_weights_emphasise_stop_edges_and_follow_the_mask() {
        let seq = stop_seq();
        let cfg = TrainConfig {
            profile_weight: [3.0, 2.0, 1.0, 1.0],
            boundary_weight: 4.0,
            boundary_s: 0.5,
            ..TrainConfig::default()
        };
        let w = LossWeights::of(&cfg, Some(100.0));
        // Far from an edge: the profile weight; unlabelled profiles stay 0.
        assert_eq!(w.at(&seq, 100), [3.0, 0.0, 0.0, 0.0]);
        assert_eq!(w.at(&seq, 550), [3.0, 0.0, 0.0, 0.0]);
        // Within 0.5 s (50 samples) either side of the stop's start and end: ×4 on z^VEL.
        for i in [350, 399, 400, 450, 650, 700, 750] {
            assert_eq!(w.at(&seq, i), [12.0, 0.0, 0.0, 0.0], "sample {i}");
        }
        for i in [349, 451, 649, 751] {
            assert_eq!(w.at(&seq, i), [3.0, 0.0, 0.0, 0.0], "sample {i}");
        }
        // Plain weights are the mask.
        assert_eq!(LossWeights::PLAIN.at(&seq, 400), [1.0, 0.0, 0.0, 0.0]);
    }

    /// A tiny model's configuration, normalised on `seq`'s block features.
    fn tiny_config(seq: &TrainSeq) -> ModelConfig {
        ModelConfig {
            arch: Arch::Shared,
            hidden: 4,
            layers: 2,
            head_hidden: 4,
            inputs: InputKind::Raw,
            subsample: 10,
            spread_blocks: 0,
            normalisation: Normalisation::fit(
                sequence_features(&seq.imu, 10, 0).0.iter(),
                BASE_FEATURES,
            ),
            thresholds: Thresholds::default(),
            trained: serde_json::Value::Null,
        }
    }

    /// No noise, bias or mounting rotation: only the augmentations a test switches on.
    fn exact_only() -> Augment {
        Augment {
            gyro_noise: 0.0,
            acc_noise: 0.0,
            gyro_bias: 0.0,
            acc_bias: 0.0,
            mount_deg: 0.0,
            ..Augment::default()
        }
    }

    #[test]
    fn mirroring_turns_a_left_turn_into_a_right_turn() {
        let seq = stop_seq();
        let mc = tiny_config(&seq);
        let norm = mc.normalisation.clone();
        let plain = window(&seq, 0, 200, 0, &mc, &LossWeights::PLAIN, None);
        let aug = Augment {
            mirror: true,
            ..exact_only()
        };
        let mut rng = StdRng::seed_from_u64(3);
        let (mut same, mut mirrored) = (0, 0);
        for _ in 0..40 {
            let w = window(
                &seq,
                0,
                200,
                0,
                &mc,
                &LossWeights::PLAIN,
                Some((&aug, &mut rng)),
            );
            assert_eq!(w.y, plain.y, "labels are unchanged");
            let raw = |x: &Features, k: usize| x[k] * norm.std[k] + norm.mean[k];
            let (f, p) = (&w.x[0], &plain.x[0]);
            if (raw(f, 2) - raw(p, 2)).abs() < 1e-4 {
                same += 1;
                assert!((raw(f, 4) - raw(p, 4)).abs() < 1e-4);
            } else {
                mirrored += 1;
                // ω = (−ωx, ωy, −ωz), a = (ax, −ay, az).
                assert!((raw(f, 0) + raw(p, 0)).abs() < 1e-4, "ωx");
                assert!((raw(f, 1) - raw(p, 1)).abs() < 1e-4, "ωy");
                assert!((raw(f, 2) + raw(p, 2)).abs() < 1e-4, "ωz");
                assert!((raw(f, 3) - raw(p, 3)).abs() < 1e-4, "ax");
                assert!((raw(f, 4) + raw(p, 4)).abs() < 1e-4, "ay");
                assert!((raw(f, 5) - raw(p, 5)).abs() < 1e-4, "az");
            }
        }
        assert!(
            same > 5 && mirrored > 5,
            "{same} plain, {mirrored} mirrored"
        );
    }

    #[test]
    fn a_low_passed_window_reads_as_an_imu_that_filters_its_output() {
        // The stop drive with white noise on every channel (σ 0.05): filtered at 5–30 Hz the
        // in-block spread falls (by 1.4–3.5× at 100 Hz), the means stay.
        let mut seq = stop_seq();
        let mut rng = StdRng::seed_from_u64(9);
        for s in &mut seq.imu {
            for k in 0..3 {
                let (g, a): (f64, f64) = (
                    StandardNormal.sample(&mut rng),
                    StandardNormal.sample(&mut rng),
                );
                s.gyro[k] += 0.05 * g;
                s.acc[k] += 0.05 * a;
            }
        }
        let mc = tiny_config(&seq);
        let norm = mc.normalisation.clone();
        let raw = |x: &Features, k: usize| x[k] * norm.std[k] + norm.mean[k];
        let plain = window(&seq, 0, 600, 0, &mc, &LossWeights::PLAIN, None);
        let mean_of = |w: &Window, k: usize| {
            w.x.iter().map(|f| f64::from(raw(f, k))).sum::<f64>() / w.x.len() as f64
        };
        for (share, filtered) in [(0.0, false), (1.0, true)] {
            let aug = Augment {
                low_pass: share,
                ..exact_only()
            };
            let mut rng = StdRng::seed_from_u64(4);
            let w = window(
                &seq,
                0,
                600,
                0,
                &mc,
                &LossWeights::PLAIN,
                Some((&aug, &mut rng)),
            );
            assert_eq!(w.y, plain.y, "labels are unchanged");
            for k in 0..6 {
                let (mean, spread) = (mean_of(&w, k) - mean_of(&plain, k), k + 6);
                let fall = mean_of(&plain, spread) - mean_of(&w, spread);
                assert!(
                    mean.abs() < 0.01,
                    "share {share}: channel {k} mean moved by {mean}"
                );
                if filtered {
                    assert!(
                        fall > 0.3,
                        "share {share}: channel {k} log-spread fell by {fall}"
                    );
                } else {
                    assert!(
                        fall.abs() < 1e-9,
                        "share {share}: channel {k} log-spread {fall}"
                    );
                }
            }
        }
    }

    #[test]
    fn time_reversal_plays_the_samples_backwards_turned_round() {
        let mut imu: Vec<ImuSample> = [1.0, 2.0, 4.0]
            .iter()
            .map(|&t| ImuSample {
                t,
                gyro: Vector3::new(t, 2.0 * t, 3.0 * t),
                acc: Vector3::new(-t, -2.0 * t, 9.8 + t),
            })
            .collect();
        reverse_in_time(&mut imu);
        let t: Vec<f64> = imu.iter().map(|s| s.t).collect();
        assert_eq!(t, [1.0, 3.0, 4.0], "same span, still increasing");
        // The first sample is the old last one (t = 4): ω = (ωx, ωy, −ωz), a = (−ax, −ay, az).
        assert_eq!(imu[0].gyro, Vector3::new(4.0, 8.0, -12.0));
        assert_eq!(imu[0].acc, Vector3::new(4.0, 8.0, 13.8));
        assert_eq!(imu[2].gyro, Vector3::new(1.0, 2.0, -3.0));
        reverse_in_time(&mut []);
    }

    #[test]
    fn a_reversed_window_brakes_into_the_stop_it_started_from() {
        // A drive whose rates and forces change with time, stopped for samples 400..700.
        let mut seq = stop_seq();
        for (i, s) in seq.imu.iter_mut().enumerate() {
            let x = i as f64 / 100.0;
            s.gyro = Vector3::new(0.01 * x, -0.02 * x, 0.1 + 0.05 * x * x);
            s.acc = Vector3::new(0.3 * x, 1.0 - 0.1 * x, 9.8 + 0.01 * x);
        }
        let mc = tiny_config(&seq);
        let norm = mc.normalisation.clone();
        // Samples 300..900: 60 blocks, the stop in blocks 10..40.
        let plain = window(&seq, 300, 600, 0, &mc, &LossWeights::PLAIN, None);
        let stopped =
            |y: &[[f32; 4]]| -> Vec<usize> { (0..y.len()).filter(|&j| y[j][0] == 1.0).collect() };
        assert_eq!(stopped(&plain.y), (10..40).collect::<Vec<_>>());
        let aug = Augment {
            reverse: true,
            ..exact_only()
        };
        let mut rng = StdRng::seed_from_u64(5);
        let raw = |x: &Features, k: usize| x[k] * norm.std[k] + norm.mean[k];
        let (mut same, mut reversed) = (0, 0);
        for _ in 0..40 {
            let w = window(
                &seq,
                300,
                600,
                0,
                &mc,
                &LossWeights::PLAIN,
                Some((&aug, &mut rng)),
            );
            assert_eq!(w.x.len(), 60);
            if w.y == plain.y {
                same += 1;
                continue;
            }
            reversed += 1;
            // Block j now holds the samples of block 59 − j; the stop is in blocks 20..50,
            // after 20 s of driving.
            assert_eq!(stopped(&w.y), (20..50).collect::<Vec<_>>());
            for j in 0..60 {
                let (f, p) = (&w.x[j], &plain.x[59 - j]);
                for (k, sign) in [1.0, 1.0, -1.0, -1.0, -1.0, 1.0].into_iter().enumerate() {
                    let (got, want) = (raw(f, k), sign * raw(p, k));
                    assert!(
                        (got - want).abs() < 1e-3,
                        "block {j} mean {k}: {got} vs {want}"
                    );
                    // The spread of a block does not depend on the order or the sign.
                    let (got, want) = (raw(f, 6 + k), raw(p, 6 + k));
                    assert!((got - want).abs() < 1e-3, "block {j} spread {k}");
                }
            }
        }
        assert!(
            same > 5 && reversed > 5,
            "{same} plain, {reversed} reversed"
        );
    }

    #[test]
    fn vibration_gain_equals_scaling_the_samples_about_their_block_mean() {
        // One block of 10 samples with a spread on every channel.
        let raw: Vec<ImuSample> = (0..10)
            .map(|i| {
                let w = (i as f64 * 1.3).sin();
                ImuSample {
                    t: i as f64 * 0.01,
                    gyro: Vector3::new(0.01 * w, -0.02 * w, 0.005 * w * w),
                    acc: Vector3::new(0.3 * w, 9.8 + 0.1 * w * w, -0.2 * w),
                }
            })
            .collect();
        let gain = [2.0, 0.5, 1.5, 0.7, 3.0, 1.0];
        let (f, _) = sequence_features(&raw, 10, 0);
        let mut scaled = f[0];
        scale_spread(&mut scaled, &gain, BASE_FEATURES);
        let n = raw.len() as f64;
        let mg: Vector3<f64> = raw.iter().map(|s| s.gyro).sum::<Vector3<f64>>() / n;
        let ma: Vector3<f64> = raw.iter().map(|s| s.acc).sum::<Vector3<f64>>() / n;
        let shaken: Vec<ImuSample> = raw
            .iter()
            .map(|s| {
                let dg = s.gyro - mg;
                let da = s.acc - ma;
                ImuSample {
                    t: s.t,
                    gyro: mg + Vector3::new(gain[0] * dg.x, gain[1] * dg.y, gain[2] * dg.z),
                    acc: ma + Vector3::new(gain[3] * da.x, gain[4] * da.y, gain[5] * da.z),
                }
            })
            .collect();
        let (want, _) = sequence_features(&shaken, 10, 0);
        for k in 0..BASE_FEATURES {
            assert!(
                (scaled[k] - want[0][k]).abs() < 1e-4,
                "feature {k}: {} vs {}",
                scaled[k],
                want[0][k]
            );
        }
    }

    #[test]
    fn stable_bce_matches_the_definition_and_survives_large_logits() {
        let d = Device::Cpu;
        let x = Tensor::new(&[[-200f32, -1.0, 0.0, 3.0, 200.0]], &d).expect("t");
        let y = Tensor::new(&[[0f32, 1.0, 1.0, 0.0, 1.0]], &d).expect("t");
        let m = Tensor::new(&[[1f32, 1.0, 1.0, 1.0, 0.0]], &d).expect("t");
        let l = masked_bce(&x, &y, &m)
            .expect("bce")
            .to_scalar::<f32>()
            .expect("scalar");
        let p = |v: f64| 1.0 / (1.0 + (-v).exp());
        // −log(1−σ(−200)) ≈ 0, −log σ(−1), −log σ(0), −log(1−σ(3)); the masked 200 is ignored.
        let want = (0.0 - p(-1.0).ln() - p(0.0).ln() - (1.0 - p(3.0)).ln()) / 4.0;
        assert!((l as f64 - want).abs() < 1e-5, "{l} vs {want}");
        assert!(l.is_finite());
    }

    #[test]
    fn a_short_training_run_lowers_the_loss_and_is_deterministic() {
        for (inputs, spread) in [
            (InputKind::Raw, 0),
            (InputKind::Raw, 5),
            (InputKind::Invariant, 0),
        ] {
            short_training_run_lowers_the_loss(inputs, spread);
        }
    }

    fn short_training_run_lowers_the_loss(inputs: InputKind, spread: usize) {
        let data = vec![sim_seq(1, 120.0), sim_seq(2, 120.0)];
        let val = vec![sim_seq(3, 60.0)];
        let cfg = TrainConfig {
            inputs,
            spread_blocks: spread,
            ..small()
        };
        let untrained = {
            let mc = model_config(&data, &cfg, Thresholds::default());
            validation_loss(&Model::init(mc, cfg.seed).expect("init"), &val).expect("val")
        };
        let mut losses = Vec::new();
        let (model, report) = train(
            &data,
            &val,
            &cfg,
            Thresholds::default(),
            &mut |_, _, l| losses.push(l),
            &mut |_| {},
        )
        .expect("train");
        let want = match inputs {
            InputKind::Raw => feature_count(spread),
            InputKind::Invariant => INVARIANT_FEATURES,
        };
        assert_eq!(model.net.cfg.features(), want);
        assert!(
            report.best_val_loss < untrained,
            "spread {spread}: validation loss {} not below the untrained {untrained}",
            report.best_val_loss
        );
        let (_, again) = quiet_train(&data, &val, &cfg);
        assert_eq!(
            report.best_val_loss, again.best_val_loss,
            "same seed, same result"
        );
        assert!(validation_loss(&model, &val).expect("val") <= untrained);
    }

    #[test]
    fn fine_tuning_starts_from_the_model_and_never_returns_it_worse() {
        let data = vec![sim_seq(1, 120.0)];
        let val = vec![sim_seq(3, 60.0)];
        let cfg = small();
        let (model, _) = quiet_train(&data, &val, &cfg);
        let before = validation_loss(&model, &val).expect("val");
        let norm = model.net.cfg.normalisation.clone();
        // Nothing to learn at a zero learning rate: the model comes back as it was, and its
        // shape and normalisation win over the configuration's.
        let frozen = TrainConfig {
            lr: 0.0,
            hidden: 99,
            ..cfg.clone()
        };
        let (same, rep) =
            fine_tune(model, &data, &val, &frozen, &mut |_, _, _| {}, &mut |_| {}).expect("tune");
        assert_eq!(rep.best_epoch, 0, "no epoch beat the starting model");
        assert_eq!(same.net.cfg.hidden, cfg.hidden);
        assert_eq!(same.net.cfg.normalisation, norm);
        assert_eq!(validation_loss(&same, &val).expect("val"), before);
        // Learning: the validation loss can only go down.
        let (tuned, _) =
            fine_tune(same, &data, &val, &cfg, &mut |_, _, _| {}, &mut |_| {}).expect("tune");
        assert!(validation_loss(&tuned, &val).expect("val") <= before);
    }

    #[test]
    fn random_windows_vary_their_history_in_a_drive_shorter_than_the_window() {
        // 300 samples, stop at 100..200, 1000-sample windows.
        let mut seq = stop_seq();
        seq.imu.truncate(300);
        seq.stop_starts = vec![(100, 200)];
        let mut rng = StdRng::seed_from_u64(5);
        let starts: Vec<usize> = (0..400)
            .map(|_| window_start(&seq, 1000, 0, &mut rng))
            .collect();
        // Old rule: outside the stops, the window must fit, so it starts at 0.
        assert!(starts.iter().all(|&s| s == 0 || (100..200).contains(&s)));
        let starts: Vec<usize> = (0..400)
            .map(|_| window_start(&seq, 1000, 50, &mut rng))
            .collect();
        let in_stop = starts.iter().filter(|s| (100..200).contains(*s)).count();
        // Half start in the stop, and of the other half 100 of 250 starts fall in it too: 280.
        assert!((240..320).contains(&in_stop), "{in_stop}");
        // The others spread over 0..250 (leaving 50 samples), some before the stop with a
        // different history each time, some after it.
        assert!(starts.iter().all(|&s| s < 250));
        let before: std::collections::BTreeSet<usize> =
            starts.iter().copied().filter(|&s| s < 100).collect();
        assert!(before.len() > 20, "{before:?}");
        assert!(starts.iter().any(|&s| s >= 200));
        // A drive with no stop: all anywhere.
        seq.stop_starts.clear();
        assert!((0..50).all(|_| window_start(&seq, 1000, 50, &mut rng) < 250));
    }

    #[test]
    fn min_epochs_keeps_no_weights_from_before_it() {
        let data = vec![sim_seq(1, 60.0)];
        let val = vec![sim_seq(3, 30.0)];
        let cfg = TrainConfig {
            max_epochs: 3,
            min_epochs: 3,
            min_window_s: 5.0,
            ..small()
        };
        let (_, report) = quiet_train(&data, &val, &cfg);
        let reports = &report.epochs;
        assert_eq!(report.best_epoch, 3);
        assert_eq!(reports.iter().filter(|r| r.best).count(), 1);
        assert!(
            reports.iter().all(|r| r.lr == cfg.lr),
            "no halving before epoch 3"
        );
        // With a budget shorter than min_epochs the last weights are kept, not the initial ones.
        let cfg = TrainConfig {
            max_epochs: 2,
            min_epochs: 5,
            ..cfg
        };
        let (_, report) = quiet_train(&data, &val, &cfg);
        assert_eq!(report.best_epoch, 2);
        assert!(report.best_val_loss.is_finite());
    }
}
