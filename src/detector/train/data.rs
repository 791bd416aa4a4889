//! Drives prepared for training (`detector::train`): labels and masks from the truth, and
//! the random windows the network learns from, as model inputs.
//!
//! Windows of `window_s` seconds with random starts; where a drive has stops of ≥ 1 s, half
//! the windows start inside one (paper: "constrains each starting sequence to be a stop"), so
//! the recurrent state learns from a known-still beginning, as the filter initialises; the
//! other half start anywhere, so that stops are not only ever at the start.

use super::augment::{self, scale_spread, Augment};
use super::TrainConfig;
use crate::dataset::labels::{ground_truth_labels, labelled, long_stops, LabelConfig};
use crate::dataset::Sequence;
use crate::detector::features::{Features, MAX_FEATURES};
use crate::detector::front_end::{run_front_end, InputKind};
use crate::detector::lstm::ModelConfig;
use crate::nav::imu::{ImuSample, MotionFlags};
use crate::nav::init::InitConfig;
use crate::nav::still::{RestSignature, StopFinder};
use candle_core::{Device, Tensor};
use rand::rngs::StdRng;
use rand::Rng;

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
pub(super) struct Window {
    pub(super) x: Vec<Features>,
    pub(super) y: Vec<[f32; 4]>,
    pub(super) m: Vec<[f32; 4]>,
}

pub(super) fn targets(flags: MotionFlags) -> [f32; 4] {
    let f = |b: bool| if b { 1.0 } else { 0.0 };
    [f(flags.vel), f(flags.ang), f(flags.lat), f(flags.up)]
}

/// First sample of a training window of `win` samples. Half the windows start inside a stop
/// of ≥ 1 s where the drive has one (the paper's rule: the recurrent state starts from a
/// known-still vehicle), half anywhere: only stop starts teach the network that stops come
/// first, and it then misses the ones in the middle of a drive. "Anywhere" is uniform over the
/// starts that leave `min_win` samples (the window is cut at the drive's end), or, with
/// `min_win` = 0, over those that fit the whole window. The second is the older rule: most
/// KITTI drives are shorter than a 60 s window, so every such window is the same whole drive
/// and a mid-drive stop is only ever seen after the same history.
pub(super) fn window_start(seq: &TrainSeq, win: usize, min_win: usize, rng: &mut StdRng) -> usize {
    let n = seq.imu.len();
    if !seq.stop_starts.is_empty() && rng.random::<bool>() {
        let (a, e) = seq.stop_starts[rng.random_range(0..seq.stop_starts.len())];
        return rng.random_range(a..e.max(a + 1));
    }
    let room = if min_win == 0 { win } else { min_win.min(win) };
    rng.random_range(0..n.saturating_sub(room).max(1))
}

/// How much each labelled (block, profile) entry counts in the loss.
#[derive(Debug, Clone, Copy)]
pub(super) struct LossWeights {
    profile: [f32; 4],
    boundary: f32,
    boundary_s: f64,
    /// The rate that turns `boundary_s` into samples: the first drive's for raw inputs (as
    /// trained before multi-rate data), each drive's own (`None`) for invariant inputs.
    rate: Option<f64>,
    /// z^VEL and z^ANG count before the window's first still window.
    before_rest: bool,
}

impl LossWeights {
    pub(super) const PLAIN: Self = Self {
        profile: [1.0; 4],
        boundary: 1.0,
        boundary_s: 0.0,
        rate: None,
        before_rest: true,
    };

    pub(super) fn of(cfg: &TrainConfig, rate: Option<f64>) -> Self {
        Self {
            profile: cfg.profile_weight,
            boundary: cfg.boundary_weight,
            boundary_s: cfg.boundary_s.max(0.0),
            rate,
            before_rest: !cfg.mask_before_rest,
        }
    }

    /// Weights of sample `i` of `seq`.
    pub(super) fn at(&self, seq: &TrainSeq, i: usize) -> [f32; 4] {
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

/// The model inputs of samples `start..start + len` of `seq` (cut at its end), augmented
/// when `aug` is given. Invariant inputs may be computed from `burn` samples earlier (the
/// front end and the static test run over them; the window's blocks are the ones kept).
pub(super) fn window(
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
    let drawn = aug.map(|(a, rng)| augment::apply(a, rng, &mut imu, burn));
    let (gains, reversed) = drawn.map_or((None, false), |d| (d.gains, d.reversed));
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
    let mut m: Vec<[f32; 4]> = ends.iter().map(|&i| weights.at(seq, source(i))).collect();
    if !weights.before_rest {
        let init = InitConfig::default();
        let mut finder = StopFinder::new(init.still(), init.min_stop_s);
        let seen = imu
            .iter()
            .position(|s| finder.push(s).is_some())
            .unwrap_or(usize::MAX);
        for (w, _) in m.iter_mut().zip(&ends).filter(|(_, &i)| i < seen) {
            w[0] = 0.0;
            w[1] = 0.0;
        }
    }
    Window { x, y, m }
}

/// Windows as tensors `[batch, len, nf]` (the first `nf` features), `[batch, len, 4]` twice.
pub(super) fn stack(
    ws: &[Window],
    len: usize,
    nf: usize,
) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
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
