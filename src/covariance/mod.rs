//! Learned, input-dependent noise of the lateral and vertical pseudo-measurements (#15).
//!
//! The paper fixes N. AI-IMU has a network read the IMU and scale the covariances of y_lat and
//! y_up at every instant. Here a small network reads the detector's invariant block features
//! ([`crate::detector::invariant`]: ratios, spreads against the at-rest reference and physical
//! motion, none of them an axis, so the IMU's mounting and grade do not enter) and gives, per
//! 0.1 s block, held until the next:
//!
//! N_lat = N₀,lat · 10^(c + h tanh z_lat),   N_up = N₀,up · 10^(c + h tanh z_up),
//!
//! z = W₂ tanh(W₁ f̄ + b₁) + b₂ (or W₂ f̄ + b₂ without a hidden layer), f̄ the features
//! normalised by the training set's mean and spread, and c ± h the range of each factor's
//! log₁₀ (`log10_range`, per output). tanh bounds the factor whatever the input, so a wild
//! output cannot break the filter. The default ranges are not symmetric, on purpose
//! (`models/README.md`): N_lat within 10^[−1, 1]; N_up within 10^[−1, 0.1], never looser than
//! the fixed N by more than 26 %: trained on KITTI alone, a model free to loosen y_up did so
//! (×10–30), which helped KITTI and wrecked the one comma2k19 drive (t_rel 4.4 → 16.6 %), whose
//! pitch y_up keeps. Training starts from b₂ = atanh(−c/h): the fixed N.
//!
//! The network is trained end to end through the filter ([`train`]): its loss is the filter's
//! own relative translation error. The filter is not differentiable here (nalgebra, f64), so
//! the search is derivative-free, which is why the network is small.
//!
//! Model file: safetensors with the weights `w1`, `b1`, `w2`, `b2` (f32) and the
//! [`CovConfig`] as JSON in the `__metadata__` entry `rinsw.covariance`.

pub mod train;

use crate::detector::invariant::{InvariantFrontEnd, NAMES};
use crate::detector::lstm::read_model_file;
use crate::nav::iekf::NoiseScale;
use crate::nav::imu::ImuSample;
use crate::nav::still::RestSignature;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The shipped covariance model.
pub const DEFAULT_COV_MODEL: &str = "models/rinsw-cov.safetensors";

/// The shipped model, built into the binary (as the detector's, [`crate::detector::lstm`]).
pub const BUILTIN_COV_MODEL: &[u8] = include_bytes!("../../models/rinsw-cov.safetensors");

/// Metadata key of the configuration.
pub const CONFIG_KEY: &str = "rinsw.covariance";

/// The most inputs and hidden units a model may have (the streaming step keeps them on the
/// stack).
pub const MAX_INPUTS: usize = NAMES.len();
pub const MAX_HIDDEN: usize = 16;

/// Which covariances the filter's y_lat / y_up use (`[pipeline.filter] covariances`,
/// `--covariances`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Covariances {
    /// The paper's fixed N (`[pipeline.filter.measurement] lat`, `up`).
    Fixed,
    /// N scaled at every block by the covariance model; an IMU whose rate the model was not
    /// trained for is refused.
    Learned,
    /// `learned` where the model takes the IMU's rate, `fixed` elsewhere (said once). The
    /// default: the shipped model beats the fixed N on every IMU whose rate it takes
    /// (`models/README.md`).
    #[default]
    Auto,
}

crate::named!(Covariances, "covariances", [Fixed => "fixed", Learned => "learned", Auto => "auto"]);

/// What the model file says of itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CovConfig {
    /// The invariant features it reads, by name ([`NAMES`]), in order.
    pub features: Vec<String>,
    /// Hidden units (0: linear).
    pub hidden: usize,
    /// Each factor (N_lat, N_up) stays within 10^lo … 10^hi, lo < 0 < hi.
    pub log10_range: [[f64; 2]; 2],
    /// IMU rates it accepts, Hz (those it was trained on, with a margin).
    pub rates_hz: [f64; 2],
    /// Normalisation of the inputs: mean and spread over the training blocks.
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    /// How it was made (command, drives, losses), for `models/README.md`.
    #[serde(default)]
    pub provenance: serde_json::Value,
}

impl CovConfig {
    /// Centre and half-width of output `k`'s `log10_range` (0: lat, 1: up).
    pub fn centre_half(&self, k: usize) -> (f64, f64) {
        let [a, b] = self.log10_range[k];
        (0.5 * (a + b), 0.5 * (b - a))
    }

    /// The bias of output `k` at which its factor is 1 (the fixed N): atanh(−c/h).
    pub fn neutral_bias(&self, k: usize) -> f64 {
        let (c, h) = self.centre_half(k);
        (-c / h).atanh()
    }
}

/// Errors loading or checking a covariance model.
#[derive(Debug, thiserror::Error)]
pub enum CovError {
    #[error("{path}: {reason}")]
    Io {
        path: String,
        reason: std::io::Error,
    },
    #[error("{path}: not a valid covariance model file: {msg}")]
    Corrupt { path: String, msg: String },
    #[error("{path}: {msg}")]
    Mismatch { path: String, msg: String },
}

/// The network.
#[derive(Debug, Clone, PartialEq)]
pub struct CovModel {
    pub cfg: CovConfig,
    /// Index in the front end's feature vector of each input.
    index: Vec<usize>,
    w1: Vec<f64>,
    b1: Vec<f64>,
    w2: Vec<f64>,
    b2: Vec<f64>,
    /// Where it was read from (for messages).
    pub source: String,
}

impl CovModel {
    /// Parameters of a network of `n` inputs and `hidden` units.
    pub fn param_count(n: usize, hidden: usize) -> usize {
        if hidden == 0 {
            2 * n + 2
        } else {
            hidden * n + hidden + 2 * hidden + 2
        }
    }

    /// A network with its weights from `theta` (w1, b1, w2, b2 in order, row-major), as the
    /// training search lays them out.
    pub fn from_params(cfg: CovConfig, theta: &[f64]) -> Result<Self, String> {
        let index = feature_index(&cfg.features)?;
        let n = index.len();
        let h = cfg.hidden;
        if h > MAX_HIDDEN {
            return Err(format!("{h} hidden units, at most {MAX_HIDDEN}"));
        }
        if n == 0 && h > 0 {
            return Err("a model without inputs has no hidden layer".into());
        }
        if cfg.mean.len() != n || cfg.std.len() != n {
            return Err(format!(
                "normalisation has {} means and {} spreads for {n} inputs",
                cfg.mean.len(),
                cfg.std.len()
            ));
        }
        if cfg.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || cfg.mean.iter().any(|m| !m.is_finite())
        {
            return Err("normalisation is not finite and positive".into());
        }
        for [a, b] in cfg.log10_range {
            if !((-6.0..0.0).contains(&a) && b > 0.0 && b <= 6.0) {
                return Err(format!(
                    "log10_range [{a}, {b}] must hold 0 inside and lie within [-6, 6]"
                ));
            }
        }
        let [lo, hi] = cfg.rates_hz;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
            return Err(format!("rates_hz [{lo}, {hi}] is not a range"));
        }
        let want = Self::param_count(n, h);
        if theta.len() != want || theta.iter().any(|x| !x.is_finite()) {
            return Err(format!(
                "{} weights (finite) needed, {} given",
                want,
                theta.len()
            ));
        }
        // Weights are f32 in the file: rounded here too, so that a model in memory (the
        // search's candidates) is the model it saves.
        let theta: Vec<f64> = theta.iter().map(|x| f64::from(*x as f32)).collect();
        let (w1, rest) = theta.split_at(if h == 0 { 0 } else { h * n });
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(2 * if h == 0 { n } else { h });
        Ok(Self {
            cfg,
            index,
            w1: w1.to_vec(),
            b1: b1.to_vec(),
            w2: w2.to_vec(),
            b2: b2.to_vec(),
            source: "(in memory)".into(),
        })
    }

    /// The weights in [`Self::from_params`]' order.
    pub fn params(&self) -> Vec<f64> {
        [&self.w1[..], &self.b1, &self.w2, &self.b2].concat()
    }

    /// z_lat, z_up for one block's features (the front end's full vector). No allocation.
    pub fn logits(&self, f: &[f32]) -> [f64; 2] {
        let n = self.index.len();
        let mut x = [0f64; MAX_INPUTS];
        for (k, &i) in self.index.iter().enumerate() {
            x[k] = (f64::from(f[i]) - self.cfg.mean[k]) / self.cfg.std[k];
        }
        let h = self.cfg.hidden;
        let mut hid = [0f64; MAX_HIDDEN];
        let (input, width): (&[f64], usize) = if h == 0 {
            (&x[..n], n)
        } else {
            for (j, out) in hid.iter_mut().enumerate().take(h) {
                let row = &self.w1[j * n..(j + 1) * n];
                let s: f64 = row.iter().zip(&x[..n]).map(|(w, v)| w * v).sum();
                *out = (s + self.b1[j]).tanh();
            }
            (&hid[..h], h)
        };
        let mut z = [0f64; 2];
        for (o, out) in z.iter_mut().enumerate() {
            let row = &self.w2[o * width..(o + 1) * width];
            *out = row.iter().zip(input).map(|(w, v)| w * v).sum::<f64>() + self.b2[o];
        }
        z
    }

    /// The factors on N_lat, N_up for one block's features.
    pub fn scale(&self, f: &[f32]) -> NoiseScale {
        let [zl, zu] = self.logits(f);
        let factor = |k: usize, z: f64| {
            let (c, h) = self.cfg.centre_half(k);
            10f64.powf(c + h * z.tanh())
        };
        NoiseScale {
            lat: factor(0, zl),
            up: factor(1, zu),
        }
    }

    /// Whether the model was trained for an IMU of this rate.
    pub fn takes_rate(&self, rate_hz: f64) -> bool {
        let [lo, hi] = self.cfg.rates_hz;
        rate_hz.is_finite() && (lo..=hi).contains(&rate_hz)
    }

    /// Refuse an IMU whose rate the model was not trained for.
    pub fn check_rate(&self, rate_hz: f64) -> Result<(), CovError> {
        let [lo, hi] = self.cfg.rates_hz;
        if self.takes_rate(rate_hz) {
            Ok(())
        } else {
            Err(CovError::Mismatch {
                path: self.source.clone(),
                msg: format!(
                    "the covariance model takes IMUs of {lo:.0}–{hi:.0} Hz, this one runs at {rate_hz:.1} Hz: use --covariances fixed ([filter] covariances = \"fixed\"), or train one for it (rinsw train-cov)"
                ),
            })
        }
    }

    /// Save to a safetensors file (atomically: temp file + rename).
    pub fn save(&self, path: &Path) -> Result<(), CovError> {
        let p = path.display().to_string();
        let corrupt = |msg: String| CovError::Corrupt {
            path: p.clone(),
            msg,
        };
        let n = self.index.len();
        let h = self.cfg.hidden;
        let bytes = |v: &[f64]| -> Vec<u8> {
            v.iter()
                .flat_map(|x| (*x as f32).to_le_bytes())
                .collect::<Vec<u8>>()
        };
        let width = if h == 0 { n } else { h };
        let data = [
            ("w1", bytes(&self.w1), vec![h, if h == 0 { 0 } else { n }]),
            ("b1", bytes(&self.b1), vec![h]),
            ("w2", bytes(&self.w2), vec![2, width]),
            ("b2", bytes(&self.b2), vec![2]),
        ];
        let views = data
            .iter()
            .map(|(name, b, shape)| {
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
                    .map(|v| (*name, v))
                    .map_err(|e| corrupt(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let meta: HashMap<String, String> = [(
            CONFIG_KEY.to_string(),
            serde_json::to_string(&self.cfg).map_err(|e| corrupt(e.to_string()))?,
        )]
        .into();
        let tmp = path.with_extension("safetensors.tmp");
        safetensors::serialize_to_file(views, Some(meta), &tmp)
            .map_err(|e| corrupt(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|reason| CovError::Io { path: p, reason })
    }

    /// Load a model file; [`DEFAULT_COV_MODEL`] with no such file on disk is the built-in
    /// copy.
    pub fn load(path: &Path) -> Result<Self, CovError> {
        let (bytes, name) =
            read_model_file(path, DEFAULT_COV_MODEL, BUILTIN_COV_MODEL).map_err(|reason| {
                CovError::Io {
                    path: path.display().to_string(),
                    reason,
                }
            })?;
        Self::from_bytes(&bytes, name)
    }

    /// [`Self::load`] from a file's bytes; `p` names it in errors.
    pub fn from_bytes(bytes: &[u8], p: String) -> Result<Self, CovError> {
        let corrupt = |msg: String| CovError::Corrupt {
            path: p.clone(),
            msg,
        };
        let st =
            safetensors::SafeTensors::deserialize(bytes).map_err(|e| corrupt(e.to_string()))?;
        let (_, meta) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| corrupt(e.to_string()))?;
        let json = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get(CONFIG_KEY))
            .ok_or_else(|| {
                corrupt(format!(
                    "no '{CONFIG_KEY}' metadata: not a rinsw covariance model"
                ))
            })?;
        let cfg: CovConfig =
            serde_json::from_str(json).map_err(|e| corrupt(format!("bad '{CONFIG_KEY}': {e}")))?;
        let mut theta = Vec::new();
        for name in ["w1", "b1", "w2", "b2"] {
            let t = st
                .tensor(name)
                .map_err(|_| corrupt(format!("missing tensor '{name}'")))?;
            if t.dtype() != safetensors::Dtype::F32 {
                return Err(corrupt(format!("tensor '{name}' is not f32")));
            }
            theta.extend(
                t.data()
                    .chunks_exact(4)
                    .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]]))),
            );
        }
        let mut m = Self::from_params(cfg, &theta).map_err(|msg| CovError::Mismatch {
            path: p.clone(),
            msg,
        })?;
        m.source = p;
        Ok(m)
    }
}

/// Where each named input sits in the front end's vector; an unknown name is refused (a
/// model made for another feature set).
fn feature_index(names: &[String]) -> Result<Vec<usize>, String> {
    if names.len() > MAX_INPUTS {
        return Err(format!("{} inputs, at most {MAX_INPUTS}", names.len()));
    }
    names
        .iter()
        .map(|n| {
            NAMES.iter().position(|x| x == n).ok_or_else(|| {
                format!(
                    "input '{n}' is not a feature of this build{}: the model was made for another feature set",
                    crate::text::did_you_mean(n, NAMES.iter().copied())
                )
            })
        })
        .collect()
}

/// The model file a run uses: `path`, or the shipped one.
pub fn model_path(path: Option<&Path>) -> PathBuf {
    path.map_or_else(|| PathBuf::from(DEFAULT_COV_MODEL), Path::to_path_buf)
}

/// What the pipeline asks of a noise model, once per accepted sample in time order (as of a
/// [`crate::detector::Detector`]).
pub trait NoiseModel: Send {
    /// The factors on N_lat, N_up for this sample.
    fn step(&mut self, s: &ImuSample) -> NoiseScale;
    /// Forget the carried state (a new drive, a long gap); the at-rest reference is kept.
    fn reset(&mut self);
    /// The vehicle's at-rest reference changed.
    fn set_reference(&mut self, _reference: &RestSignature) {}
}

/// Sample intervals the stream's rate is judged on before the model acts.
const RATE_SAMPLES: u32 = 20;

/// The streaming covariance model of the pipeline: invariant front end → network, the
/// factors held between blocks. No allocation per sample.
///
/// It measures the stream's rate as it goes (a slow average of the sample intervals that a
/// gap does not move, as the filter's) and gives the fixed N (factor 1) until it has, and
/// whenever the rate is outside the model's ([`CovModel::takes_rate`]): the daemon cannot
/// know its IMU's rate before the first frames.
#[derive(Debug, Clone)]
pub struct LearnedNoise {
    model: CovModel,
    front: InvariantFrontEnd,
    scale: NoiseScale,
    rate: RateMeter,
}

/// The stream's rate: a slow average of its sample intervals that a gap does not move.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RateMeter {
    prev_t: Option<f64>,
    dt: f64,
    intervals: u32,
}

impl RateMeter {
    pub fn push(&mut self, t: f64) {
        if let Some(p) = self.prev_t {
            let dt = t - p;
            if dt > 0.0 && dt.is_finite() {
                if self.intervals == 0 {
                    self.dt = dt;
                } else if dt < 4.0 * self.dt {
                    self.dt += 0.05 * (dt - self.dt);
                }
                self.intervals = self.intervals.saturating_add(1);
            }
        }
        self.prev_t = Some(t);
    }

    /// The rate, Hz, once enough intervals were seen; NaN before.
    pub fn rate_hz(&self) -> f64 {
        if self.intervals >= RATE_SAMPLES && self.dt > 0.0 {
            1.0 / self.dt
        } else {
            f64::NAN
        }
    }
}

impl LearnedNoise {
    pub fn new(model: CovModel) -> Self {
        Self {
            model,
            front: InvariantFrontEnd::new(),
            scale: NoiseScale::default(),
            rate: RateMeter::default(),
        }
    }

    /// The stream's rate as measured so far, Hz (NaN until it is).
    pub fn rate_hz(&self) -> f64 {
        self.rate.rate_hz()
    }

    /// Whether the model acts: the rate is measured and the model takes it.
    pub fn acting(&self) -> bool {
        self.model.takes_rate(self.rate_hz())
    }
}

impl NoiseModel for LearnedNoise {
    fn step(&mut self, s: &ImuSample) -> NoiseScale {
        self.rate.push(s.t);
        if let Some(f) = self.front.push(s) {
            self.scale = if self.acting() {
                self.model.scale(&f)
            } else {
                NoiseScale::default()
            };
        }
        self.scale
    }

    fn reset(&mut self) {
        self.front.reset();
        self.scale = NoiseScale::default();
    }

    fn set_reference(&mut self, r: &RestSignature) {
        self.front.set_reference(r);
    }
}

#[cfg(test)]
mod tests;
