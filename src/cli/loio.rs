//! `rinsw loio`: the honest number for an IMU the detector has never seen — leave one IMU out.
//!
//! For each IMU of the shared data left out in turn (WID's Xsens DOT, the NUANCE car's VN-100,
//! KITTI's OXTS): train the detector on the other IMUs' drives and on simulated drives whose
//! vehicles vibrate like the other IMUs' only, then score it on every drive of the left-out
//! IMU that has a stop. Beside it, two classical baselines on the same drives:
//! - the **fair AMVD**: window and threshold grid-searched (best F1) on the training IMUs'
//!   drives, windows in seconds so that they mean the same at the left-out IMU's rate — what a
//!   classical detector tuned before seeing this IMU gets;
//! - the **ideal AMVD**: grid-searched on the scored drives themselves, an upper bound for the
//!   AMVD, not a fair rival.
//!
//! Writes the three models, `table.md` (Table II, zero velocity) and `report.json` to `--out`.

use crate::train::{fit_and_save, SimData};
use anyhow::{bail, Context, Result};
use clap::Args;
use rinsw::dataset::labels::LabelConfig;
use rinsw::dataset::{self, Sequence};
use rinsw::detector::amvd::{Alignment, Statistic};
use rinsw::detector::grid::{
    best_f1, default_gammas, grid_search, grid_table_in, WindowUnit, DEFAULT_WINDOWS,
};
use rinsw::detector::score::{best_precision, Confusion, Truth};
use rinsw::detector::train::TrainConfig;
use rinsw::detector::Profile;
use rinsw::report::detectors::{format_loio_table, AfterRest, HeldOut};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct LoioArgs {
    /// The shared data folder (kitti/, wid/, vn100/, comma2k19/).
    #[arg(long, default_value = "../shared/data")]
    pub data: PathBuf,
    /// The IMUs to leave out, one model each.
    #[arg(long, value_delimiter = ',', default_value = "wid,vn100,kitti")]
    pub hold_out: Vec<String>,
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    pub seed: u64,
    /// Where the models, table.md and report.json go.
    #[arg(long, default_value = "out/loio")]
    pub out: PathBuf,
    /// Simulated training drives per model (and a tenth of it, at least 2, for validation).
    #[arg(long, default_value_t = 100)]
    pub sim: usize,
    #[arg(long, default_value_t = 40)]
    pub max_epochs: usize,
    /// Time budget per model, minutes.
    #[arg(long, default_value_t = TrainConfig::default().max_minutes)]
    pub minutes: f64,
    /// Extra z_vel loss weight within 2 s of a stop's start or end, where a car creeps
    /// (1 = none, the shipped recipe).
    #[arg(long, default_value_t = TrainConfig::default().boundary_weight)]
    pub boundary_weight: f32,
    /// No z^VEL / z^ANG loss before a training window's first still window (experiment).
    #[arg(long)]
    pub mask_before_rest: bool,
    /// Score the models already in --out instead of training them.
    #[arg(long)]
    pub reuse: bool,
}

/// The real sources, and the drive of each kept for early stopping.
const SOURCES: [(&str, Option<&str>); 4] = [
    ("kitti", Some("2011_09_30_drive_0027")),
    ("wid", Some("trial08")),
    ("vn100", Some("makise_2019")),
    ("comma2k19", None),
];

/// Left out of every training set: its body-frame velocity is ~23° off (models/README.md).
const EXCLUDED: [&str; 1] = ["2011_09_26_drive_0093"];

/// The training configuration of the shipped models ([`TrainConfig::default`]) with this
/// protocol's seed, epochs and time budget.
pub fn training_config(seed: u64, max_epochs: usize, minutes: f64) -> TrainConfig {
    TrainConfig {
        seed,
        max_epochs,
        max_minutes: minutes,
        ..TrainConfig::default()
    }
}

/// Recalls at which the table reports the LSTM's best precision.
const RECALLS: [f64; 3] = [0.5, 0.8, 0.9];

fn load_source(root: &Path, source: &str) -> Result<Vec<Sequence>> {
    let dir = root.join(source);
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs.iter()
        .map(|d| dataset::load(d).with_context(|| format!("loading {}", d.display())))
        .collect()
}

pub fn loio_cmd(a: LoioArgs) -> Result<()> {
    for h in &a.hold_out {
        if !SOURCES.iter().any(|(s, _)| s == h) || h == "comma2k19" {
            bail!("--hold-out: '{h}' is not an IMU with stops (wid, vn100, kitti)");
        }
    }
    let mut all = Vec::new();
    for (source, _) in SOURCES {
        all.push((source, load_source(&a.data, source)?));
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut results = Vec::new();
    for held in &a.hold_out {
        let model = a.out.join(format!("without-{held}.safetensors"));
        let Split {
            train,
            val,
            scored,
            others,
        } = split(held, &all);
        if !(a.reuse && model.is_file()) {
            eprintln!(
                "== without {held}: train on {} drives of {} + {} simulated, validate on {:?}",
                train.len(),
                others.join(", "),
                a.sim,
                val.iter().map(|s| s.name.as_str()).collect::<Vec<_>>()
            );
            let sim = SimData {
                drives: a.sim,
                val_drives: (a.sim / 10).max(2),
                seconds: 180.0,
                spectra: others.clone(),
                mount_deg: 10.0,
            };
            let cfg = TrainConfig {
                boundary_weight: a.boundary_weight,
                mask_before_rest: a.mask_before_rest,
                ..training_config(a.seed, a.max_epochs, a.minutes)
            };
            let command = std::env::args().collect::<Vec<_>>().join(" ");
            fit_and_save(None, train.clone(), val, &sim, &cfg, 0.0, &model, &command)?;
        }
        results.push(score_held_out(held, &model, &scored, &train)?);
    }
    let table = format_loio_table(&results);
    print!("{table}");
    std::fs::write(a.out.join("table.md"), &table)?;
    std::fs::write(
        a.out.join("report.json"),
        serde_json::to_string_pretty(&results)? + "\n",
    )?;
    println!("wrote {}", a.out.join("table.md").display());
    Ok(())
}

/// One leave-one-IMU-out split.
struct Split {
    train: Vec<Sequence>,
    val: Vec<Sequence>,
    scored: Vec<Sequence>,
    /// The sources trained on.
    others: Vec<String>,
}

/// Left out `held`: every drive of it is scored; of the other sources, the validation drive
/// of each ([`SOURCES`]) validates and the rest but [`EXCLUDED`] trains.
fn split(held: &str, all: &[(&str, Vec<Sequence>)]) -> Split {
    let (mut train, mut val, mut scored) = (Vec::new(), Vec::new(), Vec::new());
    for (source, drives) in all {
        let val_name = SOURCES.iter().find(|s| s.0 == *source).and_then(|s| s.1);
        for d in drives {
            if *source == held {
                scored.push(d.clone());
            } else if Some(d.name.as_str()) == val_name {
                val.push(d.clone());
            } else if !EXCLUDED.contains(&d.name.as_str()) {
                train.push(d.clone());
            }
        }
    }
    let others = all
        .iter()
        .map(|(s, _)| s.to_string())
        .filter(|s| s != held)
        .collect();
    Split {
        train,
        val,
        scored,
        others,
    }
}

/// Score the model and the two AMVDs on the left-out IMU's drives that have a stop.
fn score_held_out(
    held: &str,
    model: &Path,
    drives: &[Sequence],
    train: &[Sequence],
) -> Result<HeldOut> {
    let truth = |s: &Sequence| Truth::of(s, &LabelConfig::for_sequence(s));
    let (mut seqs, mut truths) = (Vec::new(), Vec::new());
    for s in drives {
        let t = truth(s);
        let stops = t
            .labels
            .flags
            .iter()
            .zip(&t.labelled)
            .any(|(z, &c)| c && z.vel);
        if stops {
            seqs.push(s.clone());
            truths.push(t);
        }
    }
    anyhow::ensure!(!seqs.is_empty(), "{held}: no drive with a stop to score");
    let m = rinsw::detector::lstm::Model::load(model)?;
    let thresholds = m.net.cfg.thresholds;
    drop(m);
    let ev = crate::detector_eval::evaluate_model(model, &seqs, &truths, thresholds, true)?;
    let vel = Profile::Vel.index();
    let best_at = |sweep: &[(f32, Confusion)]| -> Vec<(f64, Option<(f64, f32)>)> {
        RECALLS
            .iter()
            .map(|&r| {
                (
                    r,
                    best_precision(sweep, r).map(|(th, c)| (c.precision(), th)),
                )
            })
            .collect()
    };
    let top_f1 = |sweep: &[(f32, Confusion)]| {
        sweep
            .iter()
            .map(|(_, c)| c.f1())
            .filter(|f| f.is_finite())
            .fold(0.0, f64::max)
    };
    let lstm_best = best_at(&ev.sweeps[vel]);
    let after_rest = AfterRest {
        stop_samples: ev.after_rest[vel].tp + ev.after_rest[vel].fn_,
        lstm: ev.after_rest[vel],
        lstm_best: best_at(&ev.sweeps_after_rest[vel]),
        lstm_best_f1: top_f1(&ev.sweeps_after_rest[vel]),
    };
    // The fair AMVD: tuned on the training IMUs' drives, windows in seconds.
    let train_truths: Vec<Truth> = train.iter().map(truth).collect();
    let train_pairs: Vec<(&Sequence, &Truth)> = train.iter().zip(&train_truths).collect();
    let tenths = [1usize, 2, 5, 10, 20, 50];
    let gammas = default_gammas();
    let fair_point = best_f1(&grid_table_in(
        &train_pairs,
        Profile::Vel,
        Statistic::AccVariance,
        Alignment::Centred,
        &tenths,
        WindowUnit::Tenths,
        &gammas,
    ));
    let pairs: Vec<(&Sequence, &Truth)> = seqs.iter().zip(&truths).collect();
    let fair_amvd = fair_point.and_then(|p| {
        let c = grid_table_in(
            &pairs,
            Profile::Vel,
            Statistic::AccVariance,
            Alignment::Centred,
            &[p.config.window],
            WindowUnit::Tenths,
            &[p.config.gamma],
        );
        c.first().map(|q| {
            (
                format!(
                    "AMVD W = {:.1} s, γ = {:.2e} (tuned on the others)",
                    p.config.window as f64 / 10.0,
                    p.config.gamma
                ),
                q.confusion,
            )
        })
    });
    let ideal_amvd = grid_search(&pairs, Profile::Vel, &DEFAULT_WINDOWS, &gammas).map(|b| {
        (
            format!(
                "AMVD W = {}, γ = {:.2e} (tuned on these drives)",
                b.config.window, b.config.gamma
            ),
            b.confusion,
        )
    });
    // Only where the fair AMVD finds something: at recall 0 any threshold "matches" it.
    let lstm_at_fair_recall = fair_amvd
        .as_ref()
        .filter(|(_, c)| c.tp > 0)
        .and_then(|(_, c)| best_precision(&ev.sweeps[vel], c.recall()))
        .map(|(th, c)| (c.precision(), th));
    let lstm_best_f1 = top_f1(&ev.sweeps[vel]);
    Ok(HeldOut {
        lstm_at_fair_recall,
        lstm_best_f1,
        imu: held.to_string(),
        scored: seqs.iter().map(|s| s.name.clone()).collect(),
        stop_samples: ev.lstm[vel].tp + ev.lstm[vel].fn_,
        lstm: ev.lstm[vel],
        lstm_threshold: thresholds.vel,
        lstm_best,
        after_rest,
        fair_amvd,
        ideal_amvd,
        model: model.display().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rinsw::dataset::Rejections;

    fn seq(source: &str, name: &str) -> Sequence {
        Sequence {
            name: name.into(),
            source: source.into(),
            dir: PathBuf::new(),
            imu: vec![],
            gt: vec![],
            rejected: Rejections::default(),
        }
    }

    #[test]
    fn a_left_out_imu_is_only_scored_and_each_other_validates_on_one_drive() {
        let all = vec![
            (
                "kitti",
                vec![
                    seq("kitti", "2011_09_30_drive_0027"),
                    seq("kitti", "a"),
                    seq("kitti", "2011_09_26_drive_0093"),
                ],
            ),
            ("wid", vec![seq("wid", "trial08"), seq("wid", "trial09")]),
            (
                "vn100",
                vec![seq("vn100", "makise_2019"), seq("vn100", "b")],
            ),
            ("comma2k19", vec![seq("comma2k19", "c")]),
        ];
        let s = split("wid", &all);
        let names = |v: &[Sequence]| v.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&s.scored), ["trial08", "trial09"]);
        assert_eq!(names(&s.val), ["2011_09_30_drive_0027", "makise_2019"]);
        assert_eq!(names(&s.train), ["a", "b", "c"], "0093 is never trained on");
        assert_eq!(s.others, ["kitti", "vn100", "comma2k19"]);
        let s = split("kitti", &all);
        assert_eq!(names(&s.scored).len(), 3, "every KITTI drive is scored");
        assert_eq!(names(&s.val), ["trial08", "makise_2019"]);
    }
}
