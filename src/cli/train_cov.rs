//! `rinsw train-cov`: the covariance model's training command (src/covariance/train.rs).

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rinsw::covariance::train::{train, Drive, TrainCovConfig};
use rinsw::dataset;
use rinsw::detector::spec::DetectorSpec;
use rinsw::detector::DetectorKind;
use rinsw::pipeline::PipelineConfig;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct TrainCovArgs {
    /// Training drives (sequence folders with ground truth).
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Validation drives, on which the model kept is chosen; default: every fourth training
    /// drive by name.
    #[arg(long, num_args = 1..)]
    pub val: Vec<PathBuf>,
    /// Output model file (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// The detector whose flags the filter uses while training (as `eval --detector`).
    #[arg(long, value_parser = crate::choice::<DetectorKind>(), default_value_t = DetectorKind::Lstm)]
    pub detector: DetectorKind,
    /// Detector model for `--detector lstm` (default: the shipped one).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long, default_value_t = TrainCovConfig::default().seed)]
    pub seed: u64,
    /// CMA-ES generations.
    #[arg(long, default_value_t = TrainCovConfig::default().generations)]
    pub generations: usize,
    /// Candidates per generation (0: CMA-ES's default).
    #[arg(long, default_value_t = TrainCovConfig::default().population)]
    pub population: usize,
    /// Hidden units (0: a linear model).
    #[arg(long, default_value_t = TrainCovConfig::default().hidden)]
    pub hidden: usize,
    /// The factor on N_lat stays within 10^lo … 10^hi: lo,hi (lo < 0 < hi; default: the
    /// library's, `TrainCovConfig::default()`).
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    pub lat_range: Option<[f64; 2]>,
    /// The same for N_up.
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    pub up_range: Option<[f64; 2]>,
    /// CMA-ES's initial step.
    #[arg(long, default_value_t = TrainCovConfig::default().sigma0)]
    pub sigma0: f64,
    /// The invariant features the network reads (`rinsw features` lists them); `none`: no
    /// input, two constant factors (N₀ tuned end to end, with `--hidden 0`).
    #[arg(long, value_delimiter = ',', default_values_t = TrainCovConfig::default().features)]
    pub features: Vec<String>,
}

/// `-1,2` → [−1, 2]: two finite numbers, lo ≤ 0 ≤ hi, lo < hi.
fn parse_range(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [lo, hi] if lo.is_finite() && hi.is_finite() && lo < 0.0 && 0.0 < hi => Ok([lo, hi]),
        _ => Err(format!(
            "'{s}': expected lo,hi with lo < 0 < hi (log10 of the factor on N)"
        )),
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

fn prepare(dirs: &[PathBuf], spec: &DetectorSpec, cfg: &PipelineConfig) -> Result<Vec<Drive>> {
    let pb = bar(dirs.len() as u64, "preparing");
    let mut out = Vec::new();
    for dir in dirs {
        let seq = dataset::load(dir).with_context(|| format!("loading {}", dir.display()))?;
        pb.set_message(seq.name.clone());
        let name = seq.name.clone();
        let d = Drive::prepare(seq, spec, cfg).with_context(|| format!("running {name}"))?;
        out.push(d);
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(out)
}

pub fn train_cov_cmd(a: TrainCovArgs) -> Result<()> {
    let features = if a.features == ["none"] {
        Vec::new()
    } else {
        a.features.clone()
    };
    let tc = TrainCovConfig {
        features,
        hidden: a.hidden,
        log10_range: {
            let [lat, up] = TrainCovConfig::default().log10_range;
            [a.lat_range.unwrap_or(lat), a.up_range.unwrap_or(up)]
        },
        seed: a.seed,
        population: a.population,
        generations: a.generations,
        sigma0: a.sigma0,
        ..TrainCovConfig::default()
    };
    let (train_dirs, val_dirs) = if a.val.is_empty() {
        let mut dirs = a.data.clone();
        dirs.sort();
        let (v, t): (Vec<_>, Vec<_>) = dirs.into_iter().enumerate().partition(|(i, _)| i % 4 == 3);
        (
            t.into_iter().map(|x| x.1).collect::<Vec<_>>(),
            v.into_iter().map(|x| x.1).collect::<Vec<_>>(),
        )
    } else {
        (a.data.clone(), a.val.clone())
    };
    let cfg = PipelineConfig::default();
    let mut spec = DetectorSpec::new(a.detector);
    if let Some(m) = &a.model {
        spec.model = m.clone();
    }
    let train_set = prepare(&train_dirs, &spec, &cfg)?;
    let val_set = prepare(&val_dirs, &spec, &cfg)?;
    let tr: Vec<&Drive> = train_set.iter().collect();
    let va: Vec<&Drive> = val_set.iter().collect();
    let scored = |v: &[&Drive]| rinsw::covariance::train::scored(v).len();
    if scored(&tr) == 0 {
        bail!("no training drive is long enough for t_rel (100 m) and kept by the fixed N");
    }
    eprintln!(
        "{} training drives ({} scored: with t_rel, at most {} % with the fixed N), {} validation drives ({} scored)",
        tr.len(),
        scored(&tr),
        rinsw::covariance::train::LOST_T_REL_PCT,
        va.len(),
        scored(&va)
    );
    let pb = bar(tc.generations as u64, "train-cov");
    let (mut model, report) = train(&tr, &va, &tc, &cfg, &mut |g| {
        pb.set_position(g.index as u64);
        pb.set_message(format!(
            "mean t_rel: best {:.3} %, validation {:.3} %",
            g.best, g.validation
        ));
    })
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let names = |v: &[&Drive]| v.iter().map(|d| d.seq.name.clone()).collect::<Vec<_>>();
    model.cfg.provenance = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "train": names(&tr),
        "validation": names(&va),
        "detector": a.detector.to_string(),
        "seed": a.seed,
        "fixed_train_t_rel_pct": report.fixed_train,
        "fixed_validation_t_rel_pct": report.fixed_validation,
        "train_t_rel_pct": report.train,
        "validation_t_rel_pct": report.validation,
        "left_out_t_rel_above_pct": rinsw::covariance::train::LOST_T_REL_PCT,
        "generation_kept": report.kept,
        "evaluations": report.evaluations,
    });
    model
        .save(&a.out)
        .with_context(|| format!("saving {}", a.out.display()))?;
    for g in &report.history {
        println!(
            "generation {:3}: mean t_rel of the best candidate {:.3} % (train), of the search mean {:.3} % (validation)",
            g.index, g.best, g.validation
        );
    }
    println!(
        "mean t_rel, fixed → learned: train {:.3} → {:.3} %, validation {:.3} → {:.3} % (generation {} kept, {} evaluations)",
        report.fixed_train,
        report.train,
        report.fixed_validation,
        report.validation,
        report.kept,
        report.evaluations
    );
    println!("saved {}", a.out.display());
    Ok(())
}
