//! Detector streaming cost on one core. Targets: default model ≤ 50 µs per sample,
//! paper-size ≤ 1 ms. The streaming step is the hand-written nalgebra one
//! (`detector::lstm::stream`); RAYON_NUM_THREADS=1 is still set so that nothing of candle's
//! thread pool runs beside it.
//!
//! - default: the shipped architecture (shared trunk, 2×64, the invariant inputs of
//!   `detector::invariant`, a recurrent step per 0.1 s) — timed per IMU sample at 100 Hz
//!   (nine of ten only accumulate the block) and per recurrent step (ten samples: the block's
//!   front end and one step);
//! - raw: the earlier input (six channels' block statistics, 0.5 s trailing spread);
//! - paper-size: four LSTMs × 2 layers × 250 hidden, one recurrent step per sample (100 Hz),
//!   with f32 weights (12 MB: bound by memory bandwidth here) and with bf16 weights (6 MB,
//!   `--weights bf16`).
//!
//! Weights are random: the cost does not depend on their values.

use criterion::Criterion;
use nalgebra::Vector3;
use rinsw::detector::front_end::InputKind;
use rinsw::detector::lstm::{Arch, LstmDetector, Model, ModelConfig, StreamWeights};
use rinsw::detector::Detector;
use rinsw::nav::imu::ImuSample;
use std::hint::black_box;

/// The earlier default (raw inputs) read the 0.5 s trailing spread (5 blocks); the others the
/// block features only.
const DEFAULT_SPREAD: usize = 5;

fn config(
    arch: Arch,
    hidden: usize,
    head_hidden: usize,
    subsample: usize,
    spread_blocks: usize,
) -> ModelConfig {
    ModelConfig::untrained(
        arch,
        hidden,
        head_hidden,
        InputKind::Raw,
        subsample,
        spread_blocks,
    )
}

fn detector(cfg: ModelConfig, weights: StreamWeights) -> LstmDetector {
    let model = Model::init(cfg, 1).expect("model");
    LstmDetector::with_weights(model, weights).expect("detector")
}

fn bench(c: &mut Criterion) {
    let sample = |k: u64| {
        ImuSample::new(
            k as f64 * 0.01,
            Vector3::new(0.01, -0.02, 0.1),
            Vector3::new(0.3, 0.1, 9.8),
        )
    };
    let mut k = 0u64;

    let invariant = ModelConfig::untrained(Arch::Shared, 64, 32, InputKind::Invariant, 10, 0);
    let mut d = detector(invariant.clone(), StreamWeights::F32);
    c.bench_function(
        "detector/default (shared 2x64, invariant) per IMU sample",
        |b| {
            b.iter(|| {
                k += 1;
                d.step(black_box(&sample(k)))
            })
        },
    );
    let mut d = detector(invariant, StreamWeights::F32);
    c.bench_function(
        "detector/default (shared 2x64, invariant) per recurrent step (10 samples)",
        |b| {
            b.iter(|| {
                for _ in 0..10 {
                    k += 1;
                    black_box(d.step(black_box(&sample(k))));
                }
            })
        },
    );
    let mut d = detector(
        config(Arch::Shared, 64, 32, 10, DEFAULT_SPREAD),
        StreamWeights::F32,
    );
    c.bench_function("detector/raw (shared 2x64, /10) per IMU sample", |b| {
        b.iter(|| {
            k += 1;
            d.step(black_box(&sample(k)))
        })
    });
    let mut d = detector(
        config(Arch::Shared, 64, 32, 1, DEFAULT_SPREAD),
        StreamWeights::F32,
    );
    c.bench_function("detector/raw (shared 2x64) per recurrent step", |b| {
        b.iter(|| {
            k += 1;
            d.step(black_box(&sample(k)))
        })
    });
    let mut d = detector(config(Arch::PerProfile, 64, 32, 1, 0), StreamWeights::F32);
    c.bench_function("detector/per-profile 4x(2x64) per recurrent step", |b| {
        b.iter(|| {
            k += 1;
            d.step(black_box(&sample(k)))
        })
    });
    let mut d = detector(config(Arch::PerProfile, 250, 250, 1, 0), StreamWeights::F32);
    c.bench_function("detector/paper-size 4x(2x250) per sample (100 Hz)", |b| {
        b.iter(|| {
            k += 1;
            d.step(black_box(&sample(k)))
        })
    });
    let mut d = detector(
        config(Arch::PerProfile, 250, 250, 1, 0),
        StreamWeights::Bf16,
    );
    c.bench_function(
        "detector/paper-size 4x(2x250) bf16 weights per sample (100 Hz)",
        |b| {
            b.iter(|| {
                k += 1;
                d.step(black_box(&sample(k)))
            })
        },
    );
}

fn main() {
    // Before candle touches rayon's global pool.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
