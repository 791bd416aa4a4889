//! The streaming step of the LSTM detector, hand-written with nalgebra (f32).
//!
//! The same arithmetic as candle's `LSTM::step` followed by the heads (PyTorch gate order
//! i, f, g, o; `c' = f ⊙ c + i ⊙ g`, `h' = o ⊙ tanh c'`; head `w2 · relu(W1 h + b1) + b2`), on
//! weights copied once from the model. Every buffer is allocated at construction, so a step
//! allocates nothing (the daemon's per-sample path stays allocation-free), and there is no
//! tensor dispatch per operation: on this machine a paper-size step (4 stacks × 2 layers ×
//! 250) costs a fraction of candle's. candle stays the engine for training and for
//! whole-sequence forwards; a test holds the two equal.
//!
//! Why hand-written: candle has no allocation-free single-vector path, and no other
//! well-kept crate runs a PyTorch-layout LSTM on nalgebra.
//!
//! Weights are kept in f32 ([`StreamWeights::F32`], the default: equal to candle to 1e-5) or
//! in bfloat16 ([`StreamWeights::Bf16`]): half the bytes, for a step that is bound by memory
//! bandwidth (the paper-size network's 12 MB of f32 weights do not fit this machine's 8 MiB
//! L3, its 6 MB of bf16 do). The arithmetic stays f32; only each weight is rounded to 8
//! significant bits (relative error ≤ 2⁻⁸). bf16 rather than IEEE f16 because widening it is a
//! shift, which the compiler vectorises without intrinsics; and no CPU-specific path (FMA),
//! so a drive gives the same scores on every x86-64.

use super::{lock_vars, sigmoid, Model, ModelError};
use crate::detector::features::Features;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// How the streaming step stores its weights (see the module doc).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StreamWeights {
    /// f32, as trained.
    #[default]
    F32,
    /// bfloat16 (each weight rounded to nearest even), f32 arithmetic.
    Bf16,
}

crate::named!(StreamWeights, "weight storage", [F32 => "f32", Bf16 => "bf16"]);

/// A weight matrix `[rows × cols]` in one of the two storages.
enum Weights {
    /// Column-major: `gemv` streams the weights once in memory order (the paper-size
    /// weights, 12 MB, do not fit in this machine's 8 MB L3: that step is bound by memory
    /// bandwidth; models/README.md has the row-major layout it was measured against).
    F32(DMatrix<f32>),
    /// Row-major bf16 bit patterns (the upper half of the f32's bits).
    Bf16 { cols: usize, bits: Vec<u16> },
}

/// Lanes of the bf16 dot product: eight partial sums, which the compiler keeps in vector
/// registers (a single running sum would not vectorise, float addition being ordered).
const LANES: usize = 8;

impl Weights {
    fn new(m: DMatrix<f32>, storage: StreamWeights) -> Self {
        match storage {
            StreamWeights::F32 => Self::F32(m),
            StreamWeights::Bf16 => {
                let mut bits = Vec::with_capacity(m.len());
                for row in m.row_iter() {
                    bits.extend(row.iter().map(|&w| half::bf16::from_f32(w).to_bits()));
                }
                Self::Bf16 {
                    cols: m.ncols(),
                    bits,
                }
            }
        }
    }

    /// `out += W x`.
    fn gemv_add(&self, x: &DVector<f32>, out: &mut DVector<f32>) {
        match self {
            Self::F32(m) => out.gemv(1.0, m, x, 1.0),
            Self::Bf16 { cols: 0, .. } => {}
            Self::Bf16 { cols, bits } => {
                let x = x.as_slice();
                for (o, row) in out.iter_mut().zip(bits.chunks_exact(*cols)) {
                    *o += dot_bf16(row, x);
                }
            }
        }
    }
}

fn widen(b: u16) -> f32 {
    f32::from_bits(u32::from(b) << 16)
}

/// `Σ w_k x_k` with `w` in bf16 bits.
fn dot_bf16(w: &[u16], x: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let (wc, xc) = (w.chunks_exact(LANES), x.chunks_exact(LANES));
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (w, x) in wc.zip(xc) {
        for k in 0..LANES {
            acc[k] += widen(w[k]) * x[k];
        }
    }
    let tail: f32 = wr.iter().zip(xr).map(|(&w, &x)| widen(w) * x).sum();
    acc.iter().sum::<f32>() + tail
}

struct Layer {
    /// [4H × input], [4H × H], rows in gate order i, f, g, o.
    w_ih: Weights,
    w_hh: Weights,
    /// b_ih + b_hh, [4H].
    b: DVector<f32>,
    h: DVector<f32>,
    c: DVector<f32>,
    gates: DVector<f32>,
}

struct Head {
    w1: Weights,
    b1: DVector<f32>,
    w2: DVector<f32>,
    b2: f32,
    z: DVector<f32>,
}

/// Allocation-free streaming copy of a model's network.
pub struct StreamNet {
    stacks: Vec<Vec<Layer>>,
    heads: Vec<Head>,
    x: DVector<f32>,
}

/// tanh through one exponential (libm's tanhf costs about twice an expf here); exact to a few
/// ulp, and saturating without overflow: for |x| > 44 the exponential is 0 or ∞ and the
/// result ±1.
fn tanh(x: f32) -> f32 {
    2.0 * sigmoid(2.0 * x) - 1.0
}

impl StreamNet {
    /// Copy the weights out of `model` in f32 (state zeroed).
    pub fn from_model(model: &Model) -> Result<Self, ModelError> {
        Self::with_weights(model, StreamWeights::F32)
    }

    /// Copy the weights out of `model`, stored as `storage` says (state zeroed).
    pub fn with_weights(model: &Model, storage: StreamWeights) -> Result<Self, ModelError> {
        let cfg = &model.net.cfg;
        let vars = lock_vars(&model.vars)?;
        let get = |name: &str| -> Result<(Vec<usize>, Vec<f32>), ModelError> {
            let v = vars.get(name).ok_or_else(|| ModelError::Shape {
                path: "model".into(),
                msg: format!("tensor '{name}' is missing"),
            })?;
            let t = v.as_tensor();
            Ok((t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?))
        };
        let matrix = |name: &str, rows: usize, cols: usize| -> Result<Weights, ModelError> {
            let (dims, data) = get(name)?;
            if dims != [rows, cols] {
                return Err(ModelError::Shape {
                    path: "model".into(),
                    msg: format!("tensor '{name}' has shape {dims:?}, expected [{rows}, {cols}]"),
                });
            }
            Ok(Weights::new(
                DMatrix::from_row_slice(rows, cols, &data),
                storage,
            ))
        };

        let vector = |name: &str, len: usize| -> Result<DVector<f32>, ModelError> {
            let (dims, data) = get(name)?;
            if dims.iter().product::<usize>() != len {
                return Err(ModelError::Shape {
                    path: "model".into(),
                    msg: format!("tensor '{name}' has shape {dims:?}, expected [{len}]"),
                });
            }
            Ok(DVector::from_vec(data))
        };
        let h = cfg.hidden;
        let mut stacks = Vec::with_capacity(cfg.arch.stacks());
        for s in 0..cfg.arch.stacks() {
            let mut layers = Vec::with_capacity(cfg.layers);
            for l in 0..cfg.layers {
                let input = if l == 0 { cfg.features() } else { h };
                let p = format!("lstm{s}");
                layers.push(Layer {
                    w_ih: matrix(&format!("{p}.weight_ih_l{l}"), 4 * h, input)?,
                    w_hh: matrix(&format!("{p}.weight_hh_l{l}"), 4 * h, h)?,
                    b: vector(&format!("{p}.bias_ih_l{l}"), 4 * h)?
                        + vector(&format!("{p}.bias_hh_l{l}"), 4 * h)?,
                    h: DVector::zeros(h),
                    c: DVector::zeros(h),
                    gates: DVector::zeros(4 * h),
                });
            }
            stacks.push(layers);
        }
        let mut heads = Vec::with_capacity(4);
        for k in 0..4 {
            let p = format!("head{k}");
            let hh = cfg.head_hidden;
            heads.push(Head {
                w1: matrix(&format!("{p}.fc1.weight"), hh, h)?,
                b1: vector(&format!("{p}.fc1.bias"), hh)?,
                w2: vector(&format!("{p}.fc2.weight"), hh)?,
                b2: vector(&format!("{p}.fc2.bias"), 1)?[0],
                z: DVector::zeros(hh),
            });
        }
        Ok(Self {
            stacks,
            heads,
            x: DVector::zeros(cfg.features()),
        })
    }

    /// Zero the carried state.
    pub fn reset(&mut self) {
        for l in self.stacks.iter_mut().flatten() {
            l.h.fill(0.0);
            l.c.fill(0.0);
        }
    }

    /// One recurrent step on one normalised feature vector; the four logits.
    pub fn step(&mut self, f: &Features) -> [f32; 4] {
        let n = self.x.len();
        self.x.copy_from_slice(&f[..n]);
        for stack in &mut self.stacks {
            for l in 0..stack.len() {
                let (before, rest) = stack.split_at_mut(l);
                let input = before.last().map_or(&self.x, |p| &p.h);
                rest[0].step(input);
            }
        }
        let mut logits = [0f32; 4];
        let shared = self.stacks.len() == 1;
        for (k, head) in self.heads.iter_mut().enumerate() {
            let top = &self.stacks[if shared { 0 } else { k }];
            let Some(last) = top.last() else { continue };
            head.z.copy_from(&head.b1);
            head.w1.gemv_add(&last.h, &mut head.z);
            head.z.apply(|v| *v = v.max(0.0));
            logits[k] = head.w2.dot(&head.z) + head.b2;
        }
        logits
    }
}

impl Layer {
    fn step(&mut self, input: &DVector<f32>) {
        let n = self.h.len();
        self.gates.copy_from(&self.b);
        self.w_ih.gemv_add(input, &mut self.gates);
        self.w_hh.gemv_add(&self.h, &mut self.gates);
        let g = self.gates.as_slice();
        for j in 0..n {
            let i = sigmoid(g[j]);
            let f = sigmoid(g[n + j]);
            let cell = tanh(g[2 * n + j]);
            let o = sigmoid(g[3 * n + j]);
            self.c[j] = f * self.c[j] + i * cell;
            self.h[j] = o * tanh(self.c[j]);
        }
    }
}
