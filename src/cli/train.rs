//! `rinsw train`: the detector's training command.

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rinsw::dataset::{self, Sequence};
use rinsw::detector::front_end::InputKind;
use rinsw::detector::lstm::Arch;
use rinsw::detector::train::data::TrainSeq;
use rinsw::detector::train::{train, TrainConfig};
use rinsw::detector::Thresholds;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training drives (sequence folders).
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Validation drives for early stopping; default: every fifth training drive by name.
    #[arg(long, num_args = 1..)]
    pub val: Vec<PathBuf>,
    /// Output model file (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    pub seed: u64,
    #[arg(long, value_parser = crate::choice::<Arch>(), default_value_t = TrainConfig::default().arch)]
    pub arch: Arch,
    /// The network's inputs: `invariant` (ratios and physical quantities that hold across
    /// IMUs, src/detector/invariant.rs) or `raw` (the six channels' block statistics: one
    /// IMU's numbers, the models before 2026-12-15).
    #[arg(long, value_parser = crate::choice::<InputKind>(), default_value_t = TrainConfig::default().inputs)]
    pub inputs: InputKind,
    /// Invariant inputs: half the windows see up to this many seconds before them (the at-rest
    /// reference of an earlier stop, as after a warm start).
    #[arg(long, default_value_t = TrainConfig::default().burn_in_s)]
    pub burn_in: f64,
    /// Add this many simulated drives to the training data (src/sim/training.rs: random IMU
    /// grade, rate, mounting and vehicle vibration).
    #[arg(long, default_value_t = 0)]
    pub sim: usize,
    /// Add this many simulated drives to the validation data (other seeds than --sim's).
    #[arg(long, default_value_t = 0)]
    pub sim_val: usize,
    /// Length of each simulated drive, s.
    #[arg(long, default_value_t = 180.0)]
    pub sim_seconds: f64,
    /// Sources of the measured vibration the simulated vehicles draw from (leave out the IMU
    /// you score on).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "comma2k19,kitti,vn100,wid"
    )]
    pub sim_spectra: Vec<String>,
    /// Largest mounting rotation of a simulated IMU, degrees.
    #[arg(long, default_value_t = 10.0)]
    pub sim_mount_deg: f64,
    /// LSTM hidden size (paper: 250).
    #[arg(long, default_value_t = TrainConfig::default().hidden)]
    pub hidden: usize,
    /// IMU samples per recurrent step.
    #[arg(long, default_value_t = TrainConfig::default().subsample)]
    pub subsample: usize,
    /// Also feed the network the spread of each channel over the last N blocks (N ×
    /// --subsample samples, 5 = 0.5 s at 100 Hz; 0 = the 0.1 s block features only, as
    /// models trained before this option). See models/README.md for what it measured.
    #[arg(long, default_value_t = TrainConfig::default().spread_blocks)]
    pub spread_blocks: usize,
    /// Training window length, s (paper: 120).
    #[arg(long, default_value_t = TrainConfig::default().window_s)]
    pub window: f64,
    /// Shortest random training window, s: random windows start anywhere that leaves this
    /// much of the drive (and are cut at its end). 0: they fit whole in the drive, so in a
    /// drive shorter than --window they always start at its first sample.
    #[arg(long, default_value_t = TrainConfig::default().min_window_s)]
    pub min_window: f64,
    #[arg(long, default_value_t = TrainConfig::default().max_epochs)]
    pub max_epochs: usize,
    /// The validation loss counts from this epoch on (best weights, learning-rate halving,
    /// early stopping): a validation set with a handful of stops has lucky early epochs
    /// (models/README.md). 1 counts every epoch, as before this option existed. Default 8
    /// (the shipped model's); 1 with --init-from (a fine-tuning starts from trained weights
    /// and has 4 minutes).
    #[arg(long)]
    pub min_epochs: Option<usize>,
    #[arg(long, default_value_t = TrainConfig::default().batches_per_epoch)]
    pub batches_per_epoch: usize,
    /// Choose the z_vel / z_ang thresholds on the validation drives for this precision at a
    /// validation recall of at least 0.5; where none reaches it, and with 0, the thresholds
    /// are kept (the paper's 0.95, or with --init-from the model's). Default 0.99; 0 with
    /// --init-from.
    #[arg(long)]
    pub calibrate_precision: Option<f64>,
    /// Scale of the augmentation amounts (0 turns augmentation off).
    #[arg(long, default_value_t = 1.0)]
    pub augment: f64,
    /// Time budget, minutes: training stops (keeping the best weights) when it is spent.
    /// Default 25; 4 with --init-from.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Fine-tune this model on the vehicle's own drives (labels from their gt.csv) instead of
    /// training from scratch: its architecture, inputs and normalisation are kept (the
    /// architecture flags are ignored), the learning rate starts at a third, and its own
    /// validation loss is the one to beat, so a fine-tuning that does not help gives back
    /// the model unchanged.
    #[arg(long)]
    pub init_from: Option<PathBuf>,
    /// Loss weight per profile: vel,ang,lat,up.
    #[arg(long, value_delimiter = ',', default_values_t = TrainConfig::default().profile_weight)]
    pub profile_weight: Vec<f32>,
    /// Extra z_vel loss weight within --boundary-s of a stop's start or end.
    #[arg(long, default_value_t = TrainConfig::default().boundary_weight)]
    pub boundary_weight: f32,
    #[arg(long, default_value_t = TrainConfig::default().boundary_s)]
    pub boundary_s: f64,
    /// No z_vel / z_ang loss before a training window's first still window: the pipeline
    /// holds those calls back until the IMU has been seen at rest (models/README.md).
    #[arg(long)]
    pub mask_before_rest: bool,
    /// Largest mounting rotation of the augmentation, degrees (default: 3 × --augment).
    #[arg(long)]
    pub mount_deg: Option<f64>,
    /// Mirror half the training windows left-right (augmentation).
    #[arg(long)]
    pub mirror: bool,
    /// Play half the training windows backwards, turned 180° about z, so that stops at a
    /// drive's start also teach the braking into a stop (augmentation).
    #[arg(long)]
    pub reverse: bool,
    /// Vibration-gain augmentation: bound v of ln g, the within-block spread scaled by g
    /// (0 = off; 0.7 ≈ a factor 2 either way).
    #[arg(long, default_value_t = TrainConfig::default().augment.vibration)]
    pub vibration: f64,
    /// Share of the training windows low-passed at 5–30 Hz, as an IMU that filters its
    /// output (augmentation; 0 = off).
    #[arg(long, default_value_t = TrainConfig::default().augment.low_pass)]
    pub low_pass: f64,
}

fn load_all(dirs: &[PathBuf]) -> Result<Vec<Sequence>> {
    dirs.iter()
        .map(|d| dataset::load(d).with_context(|| format!("loading {}", d.display())))
        .collect()
}

/// The loss and augmentation arguments, checked before any drive is loaded; returns the
/// profile weights.
fn check_args(a: &TrainArgs) -> Result<[f32; 4]> {
    let w: [f32; 4] = a.profile_weight.as_slice().try_into().map_err(|_| {
        anyhow::anyhow!(
            "--profile-weight needs four values, got {}",
            a.profile_weight.len()
        )
    })?;
    if w.iter().any(|x| !x.is_finite() || *x < 0.0) {
        bail!("--profile-weight: weights must be finite and ≥ 0, got {w:?}");
    }
    if a.mount_deg
        .is_some_and(|m| !m.is_finite() || !(0.0..=45.0).contains(&m))
    {
        bail!("--mount-deg must be within 0..45 degrees");
    }
    if !a.min_window.is_finite() || a.min_window < 0.0 {
        bail!(
            "--min-window must be finite and ≥ 0 s, got {}",
            a.min_window
        );
    }
    if a.spread_blocks > rinsw::detector::features::MAX_SPREAD_BLOCKS {
        bail!(
            "--spread-blocks must be at most {} (one minute of 0.1 s blocks), got {}",
            rinsw::detector::features::MAX_SPREAD_BLOCKS,
            a.spread_blocks
        );
    }
    if !a.vibration.is_finite() || a.vibration < 0.0 {
        bail!("--vibration must be finite and ≥ 0, got {}", a.vibration);
    }
    if !(0.0..=1.0).contains(&a.low_pass) {
        bail!("--low-pass must be a share within 0..1, got {}", a.low_pass);
    }
    if !a.boundary_weight.is_finite() || a.boundary_weight < 0.0 || !a.boundary_s.is_finite() {
        bail!("--boundary-weight must be finite and ≥ 0 and --boundary-s finite");
    }
    Ok(w)
}

pub fn train_cmd(a: TrainArgs) -> Result<()> {
    let profile_weight = check_args(&a)?;
    let mut data = load_all(&a.data)?;
    let mut val = load_all(&a.val)?;
    if val.is_empty() {
        data.sort_by(|x, y| x.name.cmp(&y.name));
        let (v, t): (Vec<_>, Vec<_>) = data.into_iter().enumerate().partition(|(i, _)| i % 5 == 4);
        val = v.into_iter().map(|(_, s)| s).collect();
        data = t.into_iter().map(|(_, s)| s).collect();
    }
    if data.is_empty() || val.is_empty() {
        bail!("need at least one training and one validation drive");
    }
    let names = |s: &[Sequence]| s.iter().map(|q| q.name.clone()).collect::<Vec<_>>();
    eprintln!(
        "train on {} drives, validate on {}: {:?}",
        data.len(),
        val.len(),
        names(&val)
    );
    let sim = SimData {
        drives: a.sim,
        val_drives: a.sim_val,
        seconds: a.sim_seconds,
        spectra: a.sim_spectra.clone(),
        mount_deg: a.sim_mount_deg,
    };
    let base = if a.init_from.is_some() {
        TrainConfig::fine_tuning()
    } else {
        TrainConfig::default()
    };
    let d = base.augment;
    let cfg = TrainConfig {
        seed: a.seed,
        inputs: a.inputs,
        burn_in_s: a.burn_in,
        arch: a.arch,
        hidden: a.hidden,
        subsample: a.subsample,
        spread_blocks: a.spread_blocks,
        window_s: a.window,
        min_window_s: a.min_window,
        max_epochs: a.max_epochs,
        min_epochs: a.min_epochs.unwrap_or(base.min_epochs),
        batches_per_epoch: a.batches_per_epoch,
        max_minutes: a.minutes.unwrap_or(base.max_minutes),
        profile_weight,
        boundary_weight: a.boundary_weight,
        boundary_s: a.boundary_s,
        mask_before_rest: a.mask_before_rest,
        augment: rinsw::detector::train::augment::Augment {
            gyro_noise: d.gyro_noise * a.augment,
            acc_noise: d.acc_noise * a.augment,
            gyro_bias: d.gyro_bias * a.augment,
            acc_bias: d.acc_bias * a.augment,
            mount_deg: a.mount_deg.unwrap_or(d.mount_deg * a.augment),
            mirror: a.mirror,
            reverse: a.reverse,
            vibration: a.vibration,
            low_pass: a.low_pass,
        },
        ..base
    };
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let start = match &a.init_from {
        Some(p) => {
            let m = rinsw::detector::lstm::Model::load(p)?;
            eprintln!(
                "fine-tuning {} ({:?} inputs, hidden {}), {:.1} min at most",
                p.display(),
                m.net.cfg.inputs,
                m.net.cfg.hidden,
                cfg.max_minutes
            );
            Some(m)
        }
        None => None,
    };
    fit_and_save(
        start,
        data,
        val,
        &sim,
        &cfg,
        a.calibrate_precision
            .unwrap_or(if a.init_from.is_some() { 0.0 } else { 0.99 }),
        &a.out,
        &command,
    )?;
    Ok(())
}

/// Simulated drives to add to the training and validation data (src/sim/training.rs).
#[derive(Debug, Clone, PartialEq)]
pub struct SimData {
    pub drives: usize,
    pub val_drives: usize,
    pub seconds: f64,
    /// Sources of the measured vibration the simulated vehicles draw from.
    pub spectra: Vec<String>,
    pub mount_deg: f64,
}

impl SimData {
    fn make(&self, drives: usize, seed: u64) -> Result<Vec<Sequence>> {
        let (sims, notes) =
            rinsw::sim::training::training_drives(&rinsw::sim::training::TrainingSims {
                drives,
                seconds: self.seconds,
                seed,
                sources: self.spectra.clone(),
                max_mount_deg: self.mount_deg,
            })?;
        for n in &notes {
            eprintln!("  {n}");
        }
        Ok(sims)
    }
}

/// Train on `data` (plus `sim`'s drives), stop early on `val` (plus its validation drives),
/// choose the thresholds (`calibrate` > 0: for that validation precision; else the paper's),
/// record how the model was made in its metadata and save it at `out`.
#[allow(clippy::too_many_arguments)]
pub fn fit_and_save(
    start: Option<rinsw::detector::lstm::Model>,
    mut data: Vec<Sequence>,
    mut val: Vec<Sequence>,
    sim: &SimData,
    cfg: &TrainConfig,
    calibrate: f64,
    out: &std::path::Path,
    command: &str,
) -> Result<rinsw::detector::train::TrainReport> {
    data.extend(sim.make(sim.drives, cfg.seed)?);
    // Validation drives from a seed the training drives never use.
    val.extend(
        sim.make(sim.val_drives, cfg.seed.wrapping_add(0x7661_6c00))?
            .into_iter()
            .map(|mut s| {
                s.name = format!("val-{}", s.name);
                s
            }),
    );
    let names = |s: &[Sequence]| s.iter().map(|q| q.name.clone()).collect::<Vec<_>>();
    let tr: Vec<TrainSeq> = data.iter().map(TrainSeq::from_sequence).collect();
    let va: Vec<TrainSeq> = val.iter().map(TrainSeq::from_sequence).collect();
    let pb = ProgressBar::new((cfg.max_epochs * cfg.batches_per_epoch) as u64);
    pb.set_style(
        ProgressStyle::with_template("[{elapsed_precise}] {bar:30} {pos}/{len} batches  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let last_val = std::cell::Cell::new(f64::NAN);
    let base = start
        .as_ref()
        .map_or(Thresholds::default(), |m| m.net.cfg.thresholds);
    let mut on_batch = |e: usize, b: usize, l: f64| {
        pb.inc(1);
        pb.set_message(format!(
            "epoch {e} batch {b} loss {l:.4} val {:.4}",
            last_val.get()
        ));
    };
    let mut on_epoch = |r: &rinsw::detector::train::EpochReport| {
        last_val.set(r.val_loss);
        let line = format!(
            "epoch {:>3}  train {:.4}  val {:.4}  lr {:.1e}  {:.0} s{}",
            r.epoch,
            r.train_loss,
            r.val_loss,
            r.lr,
            r.elapsed_s,
            if r.best { "  *" } else { "" }
        );
        pb.suspend(|| eprintln!("{line}"));
    };
    let (mut model, report) = match start {
        Some(m) => {
            rinsw::detector::train::fine_tune(m, &tr, &va, cfg, &mut on_batch, &mut on_epoch)?
        }
        None => train(&tr, &va, cfg, base, &mut on_batch, &mut on_epoch)?,
    };
    pb.finish_and_clear();
    let (thresholds, val_pr) = if calibrate > 0.0 {
        rinsw::detector::train::calibrate_thresholds(&model, &va, calibrate, base)?
    } else {
        (base, [(f64::NAN, f64::NAN); 2])
    };
    model.net.cfg.thresholds = thresholds;
    eprintln!(
        "thresholds vel {:.2} (validation precision {:.3}, recall {:.3}), ang {:.2} ({:.3}, {:.3}), lat {:.2}, up {:.2}",
        thresholds.vel, val_pr[0].0, val_pr[0].1, thresholds.ang, val_pr[1].0, val_pr[1].1, thresholds.lat, thresholds.up
    );
    model.net.cfg.trained = serde_json::json!({
        "command": command,
        "train": names(&data),
        "validation": names(&val),
        "config": cfg,
        "sim_spectra": sim.spectra,
        "best_epoch": report.best_epoch,
        "best_val_loss": report.best_val_loss,
        "stopped": report.stopped_because,
        "epochs": report.epochs,
        "elapsed_s": report.elapsed_s,
        "thresholds": thresholds,
        "validation_precision_recall_vel_ang": val_pr,
    });
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    model.save(out)?;
    println!(
        "best epoch {} (validation loss {:.4}), {}; {:.0} s; wrote {}",
        report.best_epoch,
        report.best_val_loss,
        report.stopped_because,
        report.elapsed_s,
        out.display()
    );
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: TrainArgs,
    }

    fn check(extra: &[&str]) -> Result<[f32; 4]> {
        let base = ["rinsw", "--data", "d", "--out", "m.safetensors"];
        let cli = Cli::try_parse_from(base.iter().chain(extra))?;
        check_args(&cli.a)
    }

    #[test]
    fn bad_training_arguments_are_refused_naming_the_flag() {
        assert_eq!(check(&[]).expect("defaults"), [1.0; 4]);
        let ok = check(&[
            "--min-window",
            "10",
            "--min-epochs",
            "12",
            "--vibration",
            "0.5",
            "--spread-blocks",
            "600",
        ]);
        assert!(ok.is_ok(), "{ok:?}");
        for (args, flag) in [
            (&["--min-window=-1"][..], "--min-window"),
            (&["--min-window", "inf"], "--min-window"),
            (&["--profile-weight", "1,2"], "--profile-weight"),
            (&["--profile-weight", "1,1,-1,1"], "--profile-weight"),
            (&["--vibration", "NaN"], "--vibration"),
            (&["--low-pass", "1.5"], "--low-pass"),
            (&["--low-pass", "NaN"], "--low-pass"),
            (&["--mount-deg", "60"], "--mount-deg"),
            (&["--boundary-weight=-2"], "--boundary-weight"),
            (&["--min-epochs", "x"], "--min-epochs"),
            (&["--spread-blocks", "601"], "--spread-blocks"),
            (&["--spread-blocks=-1"], "--spread-blocks"),
        ] {
            let e = check(args).expect_err("refused");
            assert!(e.to_string().contains(flag), "{args:?}: {e}");
        }
    }
}
