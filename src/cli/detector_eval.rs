//! `rinsw detector-eval`: Table II of a detector on labelled drives, beside the classical baselines.

use anyhow::{Context, Result};
use clap::Args;
use rinsw::dataset::labels::LabelConfig;
use rinsw::dataset::{self, Sequence};
use rinsw::detector::grid::{default_gammas, grid_search, DEFAULT_WINDOWS};
use rinsw::detector::lstm::{LstmDetector, Model};
use rinsw::detector::score::{sweep_thresholds, Confusion, Truth};
use rinsw::detector::Profile;
use rinsw::report::detectors::{format_sweep, format_table, DetectorRow};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DetectorEvalArgs {
    /// Sequence folders to score on (drives not used for training).
    #[arg(required = true)]
    pub sequences: Vec<PathBuf>,
    /// Detector model (default: the shipped models/rinsw-default.safetensors, built into the binary).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Decision thresholds vel,ang,lat,up (default: the model's).
    #[arg(long, value_parser = crate::parse_thresholds)]
    pub thresholds: Option<rinsw::detector::Thresholds>,
    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also score the LSTM at every threshold from 0.05 to 0.99 (precision / recall per
    /// profile, and the best precision at a recall of at least 0.5 / 0.7 / 0.8 / 0.9): for
    /// choosing a vehicle's thresholds and comparing models whose scores sit differently.
    #[arg(long)]
    pub sweep: bool,
}

pub fn detector_eval_cmd(a: DetectorEvalArgs) -> Result<()> {
    let model_path = a
        .model
        .clone()
        .unwrap_or_else(rinsw::detector::spec::default_model_path);
    let model = Model::load(&model_path)?;
    let thresholds = rinsw::detector::spec::thresholds(
        a.thresholds,
        Some(model.net.cfg.thresholds),
        rinsw::detector::Thresholds::default(),
    );
    let subsample = model.net.cfg.subsample;
    let invariant = !model.net.cfg.inputs.is_raw();
    drop(model);

    let mut seqs: Vec<Sequence> = Vec::new();
    for d in &a.sequences {
        match dataset::load(d) {
            Ok(s) if s.gt.is_empty() => {
                eprintln!("skip {}: no ground truth to score against", s.name)
            }
            Ok(s) => seqs.push(s),
            Err(e) => eprintln!("skip: {e}"),
        }
    }
    anyhow::ensure!(!seqs.is_empty(), "no sequence with ground truth to score");
    let truths: Vec<Truth> = seqs
        .iter()
        .map(|s| Truth::of(s, &LabelConfig::for_sequence(s)))
        .collect();

    let ev = evaluate_model(&model_path, &seqs, &truths, thresholds, a.sweep)?;
    let (lstm, bound, swept) = (ev.lstm, ev.held, ev.sweeps);
    let block = subsample;
    // The sweeps of the profiles the drives can label.
    let sweeps: Vec<(Profile, Vec<(f32, Confusion)>)> = Profile::ALL
        .into_iter()
        .zip(swept)
        .filter(|(p, pts)| !pts.is_empty() && lstm[p.index()].total() > 0)
        .collect();
    let pairs: Vec<(&Sequence, &Truth)> = seqs.iter().zip(truths.iter()).collect();
    let mut rows = Vec::new();
    for p in Profile::ALL {
        if lstm[p.index()].total() == 0 {
            continue;
        }
        if let Some(best) = grid_search(&pairs, p, &DEFAULT_WINDOWS, &default_gammas()) {
            rows.push(DetectorRow {
                name: format!("ideal {}", best.config.label()),
                profile: p,
                confusion: best.confusion,
            });
        }
        rows.push(DetectorRow {
            name: "LSTM".into(),
            profile: p,
            confusion: lstm[p.index()],
        });
        if matches!(p, Profile::Vel | Profile::Ang) {
            // Where its stop calls act: from where the pipeline had seen the IMU at rest on
            // (`[pipeline.init] detector_waits_for_rest`).
            rows.push(DetectorRow {
                name: "LSTM once seen at rest".into(),
                profile: p,
                confusion: ev.after_rest[p.index()],
            });
        }
        if p == Profile::Vel {
            // The static test that initialises the filter, as a zero-velocity detector: every
            // sample of a window it finds still.
            let mut c = Confusion::default();
            for (s, t) in seqs.iter().zip(&truths) {
                c += t.confusion(&static_test_flags(&s.imu), p);
            }
            rows.push(DetectorRow {
                name: "static test (init)".into(),
                profile: p,
                confusion: c,
            });
        }
        rows.push(DetectorRow {
            name: if invariant {
                "truth held per 0.1 s block".to_string()
            } else {
                format!("truth held per {block} samples")
            },
            profile: p,
            confusion: bound[p.index()],
        });
    }
    if a.json {
        #[derive(Serialize)]
        struct Point {
            threshold: f32,
            #[serde(flatten)]
            row: DetectorRow,
        }
        #[derive(Serialize)]
        struct Doc<'a> {
            model: String,
            sequences: Vec<&'a str>,
            detectors: &'a [DetectorRow],
            #[serde(skip_serializing_if = "Vec::is_empty")]
            sweep: Vec<Point>,
        }
        let sweep = sweeps
            .iter()
            .flat_map(|(p, pts)| {
                pts.iter().map(|&(threshold, confusion)| Point {
                    threshold,
                    row: DetectorRow {
                        name: "LSTM".into(),
                        profile: *p,
                        confusion,
                    },
                })
            })
            .collect();
        let doc = Doc {
            model: rinsw::detector::lstm::model_source(&model_path),
            sequences: seqs.iter().map(|s| s.name.as_str()).collect(),
            detectors: &rows,
            sweep,
        };
        println!("{}", serde_json::to_string_pretty(&doc).context("json")?);
    } else {
        println!(
            "Table II on {} drives ({}), model {}",
            seqs.len(),
            seqs.iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            rinsw::detector::lstm::model_source(&model_path)
        );
        print!("{}", format_table(&rows));
        if !sweeps.is_empty() {
            print!("\n{}", format_sweep(&sweeps));
        }
    }
    Ok(())
}

/// The static test of `nav::still` (default settings) as a zero-velocity flag per sample: set
/// on every sample of each window it finds still.
pub fn static_test_flags(imu: &[rinsw::nav::imu::ImuSample]) -> Vec<rinsw::nav::imu::MotionFlags> {
    let init = rinsw::nav::init::InitConfig::default();
    let mut finder = rinsw::nav::still::StopFinder::new(init.still(), init.min_stop_s);
    let mut flags = vec![rinsw::nav::imu::MotionFlags::NONE; imu.len()];
    for (i, s) in imu.iter().enumerate() {
        if let Some(w) = finder.push(s) {
            let first = (i + 1).saturating_sub(w.samples);
            for f in &mut flags[first..=i] {
                f.vel = true;
            }
        }
    }
    flags
}

/// The LSTM's confusions over some drives, scored inside the pipeline.
pub struct ModelEvaluation {
    /// At the given thresholds, per profile.
    pub lstm: [Confusion; 4],
    /// The truth held per 0.1 s block (per `subsample` samples for raw models).
    pub held: [Confusion; 4],
    /// Per profile, (threshold, confusion) at every threshold of [`sweep_thresholds`]
    /// (empty without a sweep).
    pub sweeps: [Vec<(f32, Confusion)>; 4],
    /// The same two, over the samples from where the pipeline had seen the IMU at rest on:
    /// where its stop calls act (`[pipeline.init] detector_waits_for_rest`).
    pub after_rest: [Confusion; 4],
    pub sweeps_after_rest: [Vec<(f32, Confusion)>; 4],
}

/// Score the model at `model_path` on `seqs` (with their `truths`) as the daemon runs it.
pub fn evaluate_model(
    model_path: &std::path::Path,
    seqs: &[Sequence],
    truths: &[Truth],
    thresholds: rinsw::detector::Thresholds,
    sweep: bool,
) -> Result<ModelEvaluation> {
    let cfg = Model::load(model_path)?.net.cfg;
    let invariant = !cfg.inputs.is_raw();
    let grid = if sweep {
        sweep_thresholds()
    } else {
        Vec::new()
    };
    let mut ev = ModelEvaluation {
        lstm: [Confusion::default(); 4],
        held: [Confusion::default(); 4],
        sweeps: std::array::from_fn(|_| grid.iter().map(|&t| (t, Confusion::default())).collect()),
        after_rest: [Confusion::default(); 4],
        sweeps_after_rest: std::array::from_fn(|_| {
            grid.iter().map(|&t| (t, Confusion::default())).collect()
        }),
    };
    for (s, t) in seqs.iter().zip(truths) {
        // Inside the pipeline, as the daemon runs it (the invariant inputs read the at-rest
        // reference the pipeline gives).
        let det = LstmDetector::new(Model::load(model_path)?)?;
        let (scores, seen) =
            rinsw::replay::pipeline_scores_and_rest(&s.imu, Box::new(det), thresholds);
        let after = t.from_sample(seen);
        let pred: Vec<_> = scores.iter().map(|x| thresholds.flags(x)).collect();
        let block = if invariant {
            // 0.1 s blocks at this drive's rate.
            (0.1 * rinsw::detector::train::data::sample_rate(&s.imu))
                .round()
                .max(1.0) as usize
        } else {
            cfg.subsample
        };
        let held = t.held(block);
        for p in Profile::ALL {
            ev.lstm[p.index()] += t.confusion(&pred, p);
            ev.held[p.index()] += t.confusion(&held, p);
            ev.after_rest[p.index()] += after.confusion(&pred, p);
            if sweep {
                for (acc, c) in ev.sweeps[p.index()]
                    .iter_mut()
                    .zip(t.sweep(&scores, p, &grid))
                {
                    acc.1 += c;
                }
                for (acc, c) in ev.sweeps_after_rest[p.index()]
                    .iter_mut()
                    .zip(after.sweep(&scores, p, &grid))
                {
                    acc.1 += c;
                }
            }
        }
    }
    Ok(ev)
}
