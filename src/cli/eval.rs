//! `rinsw eval`: Table I (and the slip table) over many drives.

use super::{mount, parse_rpy_deg, plot, report_fallback, report_rejections, run_both, RunOptions};
use anyhow::{bail, Context, Result};
use clap::Args;
use rinsw::dataset::{self};
use rinsw::eval::{self, TRelFrame};
use rinsw::report::{format_slip_table, format_table, TableRow};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Sequence folders.
    #[arg(required = true)]
    pub sequences: Vec<PathBuf>,
    #[command(flatten)]
    pub run: RunOptions,
    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write one trajectory plot per sequence into this folder.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Turn the IMU samples as an IMU mounted off by roll,pitch,yaw degrees (vehicle ← IMU,
    /// Rz(yaw)·Ry(pitch)·Rx(roll)) would record them; the truth is unchanged.
    #[arg(long, value_parser = parse_rpy_deg, allow_hyphen_values = true)]
    pub mount_imu: Option<[f64; 3]>,
    /// Which attitudes t_rel compares (`src/eval/frame.rs`): `vehicle`, the reported vehicle
    /// attitude against the truth turned into the vehicle frame (by the truth's own velocity);
    /// `imu`, the IMU's attitude against the truth as recorded (the paper's and AI-IMU's
    /// convention, for a truth that is the IMU's, as KITTI's); `box`, the vehicle attitude
    /// against the truth as recorded (what the tables scored before this choice existed).
    #[arg(long, value_parser = crate::choice::<TRelFrame>(), default_value_t = TRelFrame::Vehicle)]
    pub t_rel_frame: TRelFrame,
}

pub fn eval_cmd(a: EvalArgs) -> Result<()> {
    if a.t_rel_frame.imu_attitude() && a.mount_imu.is_some() {
        bail!("--t-rel-frame imu scores the IMU's attitude against a truth that is the IMU's own; with --mount-imu the IMU is turned away from its truth (use vehicle)");
    }
    let cfg = a.run.pipeline_config();
    let mut rows = Vec::new();
    let mut failures = 0;
    for dir in &a.sequences {
        let mut seq = match dataset::load(dir) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("skip: {e}");
                failures += 1;
                continue;
            }
        };
        report_rejections(&seq);
        mount(&mut seq, a.mount_imu);
        let runs = match run_both(&seq, &a.run, &cfg, a.json) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("skip {}: {e:#}", seq.name);
                failures += 1;
                continue;
            }
        };
        let mut plotted = Vec::new();
        for run in &runs {
            report_fallback(&seq, run);
            let traj = run.trajectory();
            let scored = if a.t_rel_frame.imu_attitude() {
                eval::evaluate(&run.imu_trajectory(), &seq.gt, a.t_rel_frame)
            } else {
                eval::evaluate(&traj, &seq.gt, a.t_rel_frame)
            };
            match (scored, run.never_initialised(&cfg)) {
                (Some(m), _) => {
                    rows.push(TableRow::new(&seq, run, a.run.detector, m, a.t_rel_frame))
                }
                (None, Some(why)) => eprintln!("{} {}: {why}", seq.name, run.method.label()),
                (None, None) => eprintln!(
                    "{} {}: no ground truth overlaps the estimate, no metrics",
                    seq.name,
                    run.method.label()
                ),
            }
            plotted.push((
                run.method.label(),
                traj.iter().map(|p| p.p).collect::<Vec<_>>(),
            ));
        }
        if let Some(dir) = &a.plots {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let path = dir.join(format!("{}.png", seq.name));
            plot(&path, &seq, &plotted)?;
        }
    }
    if rows.is_empty() {
        bail!("no sequence could be evaluated ({failures} failed)");
    }
    if a.json {
        #[derive(Serialize)]
        struct Doc<'a> {
            sequences: &'a [TableRow],
        }
        println!(
            "{}",
            serde_json::to_string_pretty(&Doc { sequences: &rows })?
        );
    } else {
        print!("{}", format_table(&rows));
        print!("{}", format_slip_table(&rows));
    }
    Ok(())
}
