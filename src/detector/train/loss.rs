//! The training loss (`detector::train`): binary cross-entropy on logits in the stable form
//! `max(x, 0) − x·y + log(1 + e^(−|x|))` (candle's built-in form overflows for large logits),
//! averaged over the labelled (block, profile) pairs only: a profile the truth does not
//! support (WID has no attitude: no ang/lat/up labels) or a block outside the truth is masked
//! out. Each entry can be weighted: per profile (`profile_weight`; z^VEL is the one the filter
//! freezes on, and the rarest) and, for z^VEL, `boundary_weight` within `boundary_s` of a
//! stop's start or end — the deceleration into a stop, its first seconds and the moment it
//! ends are where a detector that needs seconds of stillness is wrong, and they are a few
//! percent of the samples. Validation (early stopping) uses the same weights.

use super::data::{window, LossWeights, TrainSeq};
use crate::detector::features::Features;
use crate::detector::lstm::{Model, ModelError};
use candle_core::Tensor;

/// Stable masked BCE on logits, averaged over the labelled entries.
pub fn masked_bce(logits: &Tensor, y: &Tensor, m: &Tensor) -> candle_core::Result<Tensor> {
    let zeros = logits.zeros_like()?;
    let pos = logits.maximum(&zeros)?;
    let soft = logits.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    let per = ((pos - (logits * y)?)? + soft)?;
    let n = m.sum_all()?.to_scalar::<f32>()?.max(1.0);
    (per * m)?.sum_all()? / n as f64
}

/// Mean masked loss over whole validation drives (no dropout, no augmentation).
pub fn validation_loss(model: &Model, val: &[TrainSeq]) -> Result<f64, ModelError> {
    weighted_validation_loss(model, val, &LossWeights::PLAIN)
}

/// [`validation_loss`] with the training's loss weights (what early stopping watches).
pub(super) fn weighted_validation_loss(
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
pub(super) fn stream_logits(model: &Model, x: &[Features]) -> Result<Vec<[f32; 4]>, ModelError> {
    let mut net = crate::detector::lstm::stream::StreamNet::from_model(model)?;
    Ok(x.iter().map(|f| net.step(f)).collect())
}
