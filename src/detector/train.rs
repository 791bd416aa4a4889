//! Training of the LSTM detector (paper Sec. V-B), deterministic given the seed: the
//! settings and the training loop. The drives cut into windows are in [`data`], the
//! augmentations in [`augment`], the loss in [`loss`].
//!
//! - Adam (AdamW with zero weight decay), learning rate halved when the validation loss has not
//!   improved for `lr_patience` epochs; early stopping after `patience` epochs without
//!   improvement, or when `max_minutes` is spent; the best validation weights are kept. With
//!   `min_epochs`, the validation loss only counts from that epoch on: a validation set with a
//!   handful of stops has lucky early epochs (models/README.md).
//! - Dropout 0.4 on every LSTM output, from a seeded generator (candle's CPU generator cannot
//!   be seeded), like the weight initialisation ([`Model::init`]).

pub mod augment;
pub mod data;
pub mod loss;

use super::features::{Features, Normalisation};
use super::front_end::InputKind;
use super::invariant::STEP_S;
use super::lstm::{lock_vars, Arch, Model, ModelConfig, ModelError};
use super::score::Confusion;
use super::Thresholds;
use augment::Augment;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use data::{stack, window, window_start, LossWeights, TrainSeq};
use loss::{masked_bce, stream_logits, weighted_validation_loss};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Training settings. The defaults are the shipped model's (models/README.md gives its
/// command), and `rinsw train`'s and `rinsw loio`'s flags default to them.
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
    /// Blocks of the trailing-spread input of raw inputs (0 = none; see [`super::features`]).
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
    /// No z^VEL / z^ANG loss before a window's first still window: the pipeline holds those
    /// calls back until the IMU has been seen at rest (`Pipeline::before_rest`).
    pub mask_before_rest: bool,
}

impl TrainConfig {
    /// The defaults for fine-tuning a trained model on a vehicle's own drives
    /// ([`fine_tune`]): the learning rate at a third (the weights are trained already), the
    /// validation loss counting from the first epoch, 4 minutes.
    pub fn fine_tuning() -> Self {
        let d = Self::default();
        Self {
            lr: d.lr / 3.0,
            min_epochs: 1,
            max_minutes: 4.0,
            ..d
        }
    }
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
            spread_blocks: 5,
            window_s: 60.0,
            min_window_s: 0.0,
            batch: 8,
            batches_per_epoch: 40,
            max_epochs: 60,
            lr: 1e-3,
            lr_patience: 3,
            patience: 8,
            min_epochs: 8,
            dropout: 0.4,
            max_minutes: 25.0,
            augment: Augment::default(),
            profile_weight: [1.0; 4],
            boundary_weight: 1.0,
            boundary_s: 2.0,
            mask_before_rest: false,
        }
    }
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

/// The configuration of the network `cfg` trains, its input normalisation fitted on `data`
/// (each drive's inputs as the pipeline would compute them, references included).
fn model_config(data: &[TrainSeq], cfg: &TrainConfig, thresholds: Thresholds) -> ModelConfig {
    let mut mc = ModelConfig {
        thresholds,
        ..ModelConfig::untrained(
            cfg.arch,
            cfg.hidden,
            cfg.head_hidden,
            cfg.inputs,
            cfg.subsample,
            cfg.spread_blocks,
        )
    };
    let count = mc.features();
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
mod tests;
