//! `rinsw replay`: one drive, its trajectories, per-sample CSV, metrics and plot.

use super::{mount, parse_rpy_deg, plot, report_fallback, report_rejections, run_both, RunOptions};
use anyhow::{Context, Result};
use clap::Args;
use rinsw::dataset::{self};
use rinsw::eval;
use rinsw::replay::Method;
use rinsw::report::{self, final_mounting, format_slip_table, format_table, TableRow};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A sequence folder (imu.csv + gt.csv, or KAIST Complex Urban).
    pub sequence: PathBuf,
    #[command(flatten)]
    pub run: RunOptions,
    /// Output folder; default out/<sequence name>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Turn the IMU samples as an IMU mounted off by roll,pitch,yaw degrees (vehicle ← IMU,
    /// Rz(yaw)·Ry(pitch)·Rx(roll)) would record them; the truth is unchanged.
    #[arg(long, value_parser = parse_rpy_deg, allow_hyphen_values = true)]
    pub mount_imu: Option<[f64; 3]>,
}

pub fn replay_cmd(a: ReplayArgs) -> Result<()> {
    let mut seq = dataset::load(&a.sequence)?;
    report_rejections(&seq);
    mount(&mut seq, a.mount_imu);
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&seq.name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cfg = a.run.pipeline_config();
    let runs = run_both(&seq, &a.run, &cfg, false)?;
    let mut rows = Vec::new();
    let mut plotted = Vec::new();
    for run in &runs {
        report_fallback(&seq, run);
        let tag = match run.method {
            Method::Imu => "imu",
            Method::RinsW => "rinsw",
        };
        let traj = run.trajectory();
        eval::tum::write(&out.join(format!("{tag}.tum")), &traj)?;
        let csv = out.join(format!("{tag}_samples.csv"));
        let file =
            std::fs::File::create(&csv).with_context(|| format!("creating {}", csv.display()))?;
        report::write_samples_csv(std::io::BufWriter::new(file), &run.outputs)
            .with_context(|| format!("writing {}", csv.display()))?;
        if let Some(m) = eval::evaluate(&traj, &seq.gt, eval::TRelFrame::Vehicle) {
            rows.push(TableRow::new(
                &seq,
                run,
                a.run.detector,
                m,
                eval::TRelFrame::Vehicle,
            ));
        }
        for (i, r) in run.rejected.iter().take(5) {
            eprintln!("{}: sample {i}: {r}", seq.name);
        }
        plotted.push((
            run.method.label(),
            traj.iter().map(|p| p.p).collect::<Vec<_>>(),
        ));
    }
    if !seq.gt.is_empty() {
        let gt: Vec<_> = seq
            .gt
            .iter()
            .map(|g| eval::TrajPoint {
                t: g.t,
                p: g.p,
                q: g.q.unwrap_or_else(nalgebra::UnitQuaternion::identity),
            })
            .collect();
        eval::tum::write(&out.join("gt.tum"), &gt)?;
    }
    let metrics_path = out.join("metrics.json");
    // The RINS-W run's mounting at the top level: what the filter learned about this vehicle.
    let mounting = runs.last().and_then(final_mounting);
    std::fs::write(
        &metrics_path,
        serde_json::to_string_pretty(&serde_json::json!({
            "sequences": rows,
            "mounting_rpy_deg": mounting.map(|m| m.0),
            "mounting_sigma_deg": mounting.map(|m| m.1),
            // A truth start: the calibrated and uncalibrated bias priors' trial.
            "bias_trial": runs.last().and_then(|r| r.bias_trial),
        }))?,
    )
    .with_context(|| format!("writing {}", metrics_path.display()))?;
    plot(&out.join("trajectory.png"), &seq, &plotted)?;
    if rows.is_empty() {
        println!("{}: no ground truth, no metrics", seq.name);
    } else {
        print!("{}", format_table(&rows));
        print!("{}", format_slip_table(&rows));
    }
    let rinsw = runs.last().map(|r| r.counters).unwrap_or_default();
    println!(
        "samples: accepted {}, rejected {} (non-finite {}, time {}, range {}), gaps {}, updates {}, detected stops refused {}, held back before the IMU was seen at rest {}",
        rinsw.accepted,
        rinsw.rejected_nonfinite + rinsw.rejected_time + rinsw.rejected_range,
        rinsw.rejected_nonfinite,
        rinsw.rejected_time,
        rinsw.rejected_range,
        rinsw.gaps,
        rinsw.updates,
        rinsw.stops_refused,
        rinsw.stops_before_rest
    );
    if let Some(([r, p, y], [sr, sp, sy])) = mounting {
        println!(
            "mounting (vehicle <- IMU): roll {r:.2} pitch {p:.2} yaw {y:.2} deg, 1-sigma {sr:.2} / {sp:.2} / {sy:.2} deg"
        );
    }
    println!("wrote {}", out.display());
    Ok(())
}
