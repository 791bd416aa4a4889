//! The learned motion-profile detector (paper Sec. IV-A, eq:lstm, Fig. 4), with candle.
//!
//! Per profile: a 2-layer LSTM over the IMU block features ([`super::features`]) → a 2-layer
//! MLP with ReLU → sigmoid. Two architectures share the code:
//! - `per_profile`: four LSTM stacks, one per profile (the paper's design);
//! - `shared`: one LSTM stack read by four heads (four times cheaper).
//!
//! One weight set serves the whole-sequence forward (training, offline evaluation) and the
//! streaming step with carried hidden state (daemon, replay); `RNN::step` and `RNN::seq` are
//! the same computation, checked in the tests.
//!
//! Model file: safetensors with the weights (PyTorch LSTM names and gate order, under
//! `lstm{stack}`, heads under `head{profile}`) and the [`ModelConfig`] as JSON in the
//! `__metadata__` entry `rinsw.config`: architecture, sizes, subsampling, the input
//! normalisation, the thresholds and how the model was trained.

use super::features::{feature_count, Features, Normalisation, MAX_SPREAD_BLOCKS};
use super::front_end::{FrontEnd, InputKind};
use super::invariant::INVARIANT_FEATURES;
use super::DetectorKind;
use super::{Detector, Scores, Thresholds};
use crate::nav::imu::ImuSample;
use crate::nav::still::RestSignature;
use candle_core::{DType, Device, Tensor};
use candle_nn::rnn::{LSTMConfig, LSTMState, LSTM, RNN};
use candle_nn::{Linear, Module, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// Which network layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    /// One LSTM stack, four heads.
    Shared,
    /// One LSTM stack per profile (paper).
    PerProfile,
}

crate::named!(Arch, "network layout", [Shared => "shared", PerProfile => "per-profile"]);

impl Arch {
    /// LSTM stacks of the layout.
    pub fn stacks(self) -> usize {
        match self {
            Arch::Shared => 1,
            Arch::PerProfile => 4,
        }
    }
}

/// Everything needed to rebuild the network from its file. Unknown fields are refused: a
/// file written by a version with another input option must not load as if it had none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub arch: Arch,
    pub hidden: usize,
    pub layers: usize,
    /// Hidden width of each head's MLP.
    pub head_hidden: usize,
    /// Which inputs: the raw channels (one IMU's numbers) or the invariant set. Absent from
    /// files written before the invariant set existed (raw), and not written when raw.
    #[serde(default, skip_serializing_if = "InputKind::is_raw")]
    pub inputs: InputKind,
    /// IMU samples per recurrent step (raw inputs; the invariant inputs step every 0.1 s of
    /// samples whatever the rate).
    pub subsample: usize,
    /// Blocks of the trailing spread input (0 = none: the base features only). Absent from
    /// files written before it existed, and not written when 0, so those files stay as they are.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub spread_blocks: usize,
    pub normalisation: Normalisation,
    pub thresholds: Thresholds,
    /// Free-form provenance (command, data, seed, scores), written by `rinsw train`.
    #[serde(default)]
    pub trained: serde_json::Value,
}

/// Number of input features of `inputs` (raw: with a trailing spread over `spread_blocks`).
fn input_count(inputs: InputKind, spread_blocks: usize) -> usize {
    match inputs {
        InputKind::Raw => feature_count(spread_blocks),
        InputKind::Invariant => INVARIANT_FEATURES,
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl ModelConfig {
    /// The configuration of an untrained network of 2 layers: the identity normalisation
    /// (mean 0, std 1 on every input, until training fits it), the paper's thresholds, no
    /// provenance.
    pub fn untrained(
        arch: Arch,
        hidden: usize,
        head_hidden: usize,
        inputs: InputKind,
        subsample: usize,
        spread_blocks: usize,
    ) -> Self {
        let n = input_count(inputs, spread_blocks);
        Self {
            arch,
            hidden,
            layers: 2,
            head_hidden,
            inputs,
            subsample,
            spread_blocks,
            normalisation: Normalisation {
                mean: vec![0.0; n],
                std: vec![1.0; n],
            },
            thresholds: Thresholds::default(),
            trained: serde_json::Value::Null,
        }
    }

    /// Number of input features of the network.
    pub fn features(&self) -> usize {
        input_count(self.inputs, self.spread_blocks)
    }

    /// A fresh streaming front end for these inputs.
    pub fn front_end(&self) -> FrontEnd {
        FrontEnd::new(self.inputs, self.subsample, self.spread_blocks)
    }
}

const CONFIG_KEY: &str = "rinsw.config";

/// The shipped default model, relative to the working directory: what `--model` and
/// `[detector] model` default to.
pub const DEFAULT_MODEL: &str = "models/rinsw-default.safetensors";

/// The shipped default model, built into the binary. [`Model::load`] reads it for
/// [`DEFAULT_MODEL`] where no such file is under the working directory, so a binary copied
/// anywhere (a vehicle's /usr/local/bin, with no source tree) still has its detector; a file
/// there wins (a model retrained in place).
pub const BUILTIN_MODEL: &[u8] = include_bytes!("../../models/rinsw-default.safetensors");

/// Where [`Model::load`] reads `path` from: the file, or the built-in copy of the default.
pub fn model_source(path: &Path) -> String {
    if path == Path::new(DEFAULT_MODEL) && !path.is_file() {
        format!("{DEFAULT_MODEL} (built in)")
    } else {
        path.display().to_string()
    }
}

/// A model file's bytes and the name to give it in messages: the file at `path`, or, for
/// `default` with no such file on disk, the `builtin` copy the binary carries ("… (built in)").
/// The detector's and the covariance model's loaders both read through here.
pub fn read_model_file(
    path: &Path,
    default: &str,
    builtin: &'static [u8],
) -> std::io::Result<(std::borrow::Cow<'static, [u8]>, String)> {
    match std::fs::read(path) {
        Ok(bytes) => Ok((bytes.into(), path.display().to_string())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && path == Path::new(default) => {
            Ok((builtin.into(), format!("{default} (built in)")))
        }
        Err(e) => Err(e),
    }
}

/// Errors loading or running a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    // (Not a `source`: the message says it already, and anyhow's `{:#}` would say it twice.)
    #[error("{path}: {reason}")]
    Io {
        path: String,
        reason: std::io::Error,
    },
    #[error("{path}: not a valid safetensors model file: {msg}")]
    Corrupt { path: String, msg: String },
    #[error("{path}: {msg}")]
    Shape { path: String, msg: String },
    #[error("model: {0}")]
    Candle(#[from] candle_core::Error),
}

/// The network: LSTM stacks and heads.
pub struct LstmNet {
    pub cfg: ModelConfig,
    stacks: Vec<Vec<LSTM>>,
    heads: Vec<(Linear, Linear)>,
    device: Device,
}

/// Carried recurrent state: per stack, per layer.
#[derive(Clone)]
pub struct NetState(Vec<Vec<LSTMState>>);

impl LstmNet {
    /// Build the network; its variables are created in `vb` (a `VarMap` when training).
    pub fn new(cfg: ModelConfig, vb: VarBuilder) -> Result<Self, candle_core::Error> {
        let mut stacks = Vec::with_capacity(cfg.arch.stacks());
        for s in 0..cfg.arch.stacks() {
            let mut layers = Vec::with_capacity(cfg.layers);
            for l in 0..cfg.layers {
                let input = if l == 0 { cfg.features() } else { cfg.hidden };
                let lc = LSTMConfig {
                    layer_idx: l,
                    ..LSTMConfig::default()
                };
                layers.push(candle_nn::lstm(
                    input,
                    cfg.hidden,
                    lc,
                    vb.pp(format!("lstm{s}")),
                )?);
            }
            stacks.push(layers);
        }
        let mut heads = Vec::with_capacity(4);
        for k in 0..4 {
            let vh = vb.pp(format!("head{k}"));
            heads.push((
                candle_nn::linear(cfg.hidden, cfg.head_hidden, vh.pp("fc1"))?,
                candle_nn::linear(cfg.head_hidden, 1, vh.pp("fc2"))?,
            ));
        }
        Ok(Self {
            cfg,
            stacks,
            heads,
            device: vb.device().clone(),
        })
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Logits of the four profiles for a batch of normalised feature sequences
    /// `x: [batch, steps, features]` → `[batch, steps, 4]`. `dropout` (training only) is
    /// applied to the output of every LSTM layer.
    pub fn forward(
        &self,
        x: &Tensor,
        dropout: &mut dyn FnMut(&Tensor) -> candle_core::Result<Tensor>,
    ) -> candle_core::Result<Tensor> {
        let mut outs = Vec::with_capacity(self.stacks.len());
        for stack in &self.stacks {
            let mut h = x.clone();
            for layer in stack {
                let states = layer.seq(&h)?;
                h = dropout(&layer.states_to_tensor(&states)?)?;
            }
            outs.push(h);
        }
        let mut logits = Vec::with_capacity(4);
        for (k, (fc1, fc2)) in self.heads.iter().enumerate() {
            let h = &outs[if outs.len() == 1 { 0 } else { k }];
            logits.push(fc2.forward(&fc1.forward(h)?.relu()?)?);
        }
        Tensor::cat(&logits, 2)
    }

    pub fn zero_state(&self) -> candle_core::Result<NetState> {
        let mut s = Vec::with_capacity(self.stacks.len());
        for stack in &self.stacks {
            s.push(
                stack
                    .iter()
                    .map(|l| l.zero_state(1))
                    .collect::<candle_core::Result<Vec<_>>>()?,
            );
        }
        Ok(NetState(s))
    }

    /// One streaming step on one normalised feature vector; returns the four logits.
    pub fn step(&self, f: &Features, state: &mut NetState) -> candle_core::Result<[f32; 4]> {
        let n = self.cfg.features();
        let x = Tensor::from_slice(&f[..n], (1, n), &self.device)?;
        let mut outs = Vec::with_capacity(self.stacks.len());
        for (stack, st) in self.stacks.iter().zip(state.0.iter_mut()) {
            let mut h = x.clone();
            for (layer, ls) in stack.iter().zip(st.iter_mut()) {
                let next = layer.step(&h, ls)?;
                // Detached: the weights are trainable variables, so every result would keep
                // a link to its inputs, and a carried state would chain the whole history
                // (memory growing without bound, a recursive drop that overflows the stack).
                *ls = LSTMState::new(next.h().detach(), next.c().detach());
                h = ls.h().clone();
            }
            outs.push(h);
        }
        let mut logits = [0f32; 4];
        for (k, (fc1, fc2)) in self.heads.iter().enumerate() {
            let h = &outs[if outs.len() == 1 { 0 } else { k }];
            logits[k] = fc2
                .forward(&fc1.forward(h)?.relu()?)?
                .flatten_all()?
                .to_vec1::<f32>()?[0];
        }
        Ok(logits)
    }
}

/// A trained model: the network and the variables behind it.
pub struct Model {
    pub net: LstmNet,
    pub vars: VarMap,
}

impl Model {
    /// A fresh model with its variables initialised deterministically from `seed`
    /// (candle's CPU random generator cannot be seeded): PyTorch's U(−1/√h, 1/√h) for every
    /// LSTM and linear weight and bias.
    pub fn init(cfg: ModelConfig, seed: u64) -> Result<Self, ModelError> {
        use rand::{Rng, SeedableRng};
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
        let net = LstmNet::new(cfg, vb)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let data = lock_vars(&vars)?;
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for name in names {
            let var = &data[name];
            let fan = if name.contains("lstm") {
                net.cfg.hidden
            } else {
                var.dims().last().copied().unwrap_or(1)
            };
            let k = 1.0 / (fan.max(1) as f32).sqrt();
            let n = var.elem_count();
            let values: Vec<f32> = (0..n).map(|_| rng.random_range(-k..k)).collect();
            var.set(&Tensor::from_vec(values, var.shape(), &Device::Cpu)?)?;
        }
        drop(data);
        Ok(Self { net, vars })
    }

    /// Save weights and configuration to a safetensors file (atomically: temp file + rename).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let p = path.display().to_string();
        let data = lock_vars(&self.vars)?;
        let mut tensors: Vec<(String, Tensor)> = data
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        drop(data);
        tensors.sort_by(|a, b| a.0.cmp(&b.0));
        let meta: HashMap<String, String> = [(
            CONFIG_KEY.to_string(),
            serde_json::to_string(&self.net.cfg).map_err(|e| ModelError::Corrupt {
                path: p.clone(),
                msg: e.to_string(),
            })?,
        )]
        .into();
        let tmp = path.with_extension("safetensors.tmp");
        safetensors::serialize_to_file(
            tensors.iter().map(|(k, t)| (k.as_str(), t)),
            Some(meta),
            &tmp,
        )
        .map_err(|e| ModelError::Corrupt {
            path: p.clone(),
            msg: e.to_string(),
        })?;
        std::fs::rename(&tmp, path).map_err(|reason| ModelError::Io { path: p, reason })
    }

    /// Load a model file: configuration from its metadata, then every weight, each checked
    /// against the shape the configuration implies.
    ///
    /// [`DEFAULT_MODEL`] with no such file on disk is the built-in copy ([`BUILTIN_MODEL`]).
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let (bytes, name) =
            read_model_file(path, DEFAULT_MODEL, BUILTIN_MODEL).map_err(|reason| {
                ModelError::Io {
                    path: path.display().to_string(),
                    reason,
                }
            })?;
        Self::from_bytes(&bytes, name)
    }

    /// [`Model::load`] from a model file's bytes; `p` names it in errors.
    pub fn from_bytes(bytes: &[u8], p: String) -> Result<Self, ModelError> {
        let corrupt = |msg: String| ModelError::Corrupt {
            path: p.clone(),
            msg,
        };
        let (_, meta) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| corrupt(e.to_string()))?;
        let cfg_json = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get(CONFIG_KEY))
            .ok_or_else(|| {
                corrupt(format!(
                    "no '{CONFIG_KEY}' metadata: not a rinsw detector model"
                ))
            })?;
        let cfg: ModelConfig = serde_json::from_str(cfg_json)
            .map_err(|e| corrupt(format!("bad '{CONFIG_KEY}': {e}")))?;
        if cfg.spread_blocks > MAX_SPREAD_BLOCKS {
            return Err(ModelError::Shape {
                path: p,
                msg: format!(
                    "spread_blocks {} is beyond the supported {MAX_SPREAD_BLOCKS}",
                    cfg.spread_blocks
                ),
            });
        }
        let want = cfg.features();
        if cfg.normalisation.mean.len() != want || cfg.normalisation.std.len() != want {
            return Err(ModelError::Shape {
                path: p,
                msg: format!(
                    "normalisation has {} means and {} deviations, the configuration needs {want}",
                    cfg.normalisation.mean.len(),
                    cfg.normalisation.std.len()
                ),
            });
        }
        let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| corrupt(e.to_string()))?;
        let model = Self::init(cfg, 0)?;
        {
            let data = lock_vars(&model.vars)?;
            // In name order, so the first mismatch reported is always the same one.
            let mut names: Vec<&String> = data.keys().collect();
            names.sort();
            for name in names {
                let var = &data[name];
                let t = tensors.get(name).ok_or_else(|| ModelError::Shape {
                    path: p.clone(),
                    msg: format!("missing tensor '{name}' (file built for another architecture?)"),
                })?;
                if t.dims() != var.dims() {
                    return Err(ModelError::Shape {
                        path: p.clone(),
                        msg: format!(
                            "tensor '{name}' has shape {:?}, the configuration needs {:?}",
                            t.dims(),
                            var.dims()
                        ),
                    });
                }
                var.set(&t.to_dtype(DType::F32)?)?;
            }
        }
        Ok(model)
    }
}

/// The variables of a model, locked (candle keeps them behind a mutex).
pub fn lock_vars(
    vars: &VarMap,
) -> Result<std::sync::MutexGuard<'_, HashMap<String, candle_core::Var>>, candle_core::Error> {
    vars.data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("variable map poisoned".into()))
}

/// The streaming detector of the pipeline: block features → LSTM step ([`stream::StreamNet`],
/// allocation-free) → sigmoid, scores held between recurrent steps.
pub struct LstmDetector {
    cfg: ModelConfig,
    net: stream::StreamNet,
    front: FrontEnd,
    scores: Scores,
}

impl LstmDetector {
    pub fn new(model: Model) -> Result<Self, ModelError> {
        Self::with_weights(model, StreamWeights::F32)
    }

    /// With the streaming weights stored as `storage` says ([`StreamWeights`]).
    pub fn with_weights(model: Model, storage: StreamWeights) -> Result<Self, ModelError> {
        let net = stream::StreamNet::with_weights(&model, storage)?;
        let front = model.net.cfg.front_end();
        Ok(Self {
            cfg: model.net.cfg,
            net,
            front,
            scores: Scores::default(),
        })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }
}

pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl Detector for LstmDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Lstm
    }

    fn waits_for_rest(&self) -> bool {
        true
    }

    fn step(&mut self, s: &ImuSample) -> Scores {
        if let Some(f) = self.front.push(s) {
            let x = self.cfg.normalisation.apply(&f);
            self.scores = Scores(self.net.step(&x).map(sigmoid));
        }
        self.scores
    }

    fn reset(&mut self) {
        self.net.reset();
        self.front.reset();
        self.scores = Scores::default();
    }

    fn set_reference(&mut self, r: &RestSignature) {
        self.front.set_reference(r);
    }
}

pub mod stream;
pub use stream::StreamWeights;

#[cfg(test)]
mod tests;
