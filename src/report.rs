//! The reports of the offline commands: Table I (`eval`, `replay`, `demo`), the slip feed's
//! table beside it, the per-sample CSV of `replay`, and Table II of the detectors
//! ([`detectors`]: `detector-eval`, its threshold sweep, `loio`). Plain text and CSV built from the
//! runs, no I/O of their own beyond the writer they are given.

use crate::dataset::Sequence;
use crate::detector::DetectorKind;
use crate::eval::slip::SlipScore;
use crate::eval::{self, Metrics, TRelFrame};
use crate::nav::iekf::MOUNT;
use crate::output::{NavOutput, Status};
use crate::replay::{InitChoice, Method, Run};
use crate::text::Named;
use serde::Serialize;
use std::fmt::Write as _;
use std::io::{self, Write};

pub mod detectors;

/// One evaluated row of Table I.
#[derive(Debug, Clone, Serialize)]
pub struct TableRow {
    pub name: String,
    pub method: String,
    pub detector: String,
    pub init: InitChoice,
    /// The noise of y_lat / y_up: "learned" or "fixed" ([`crate::covariance`]).
    pub covariances: String,
    /// Which attitudes the t_rel compares (`--t-rel-frame`, [`eval::frame`]).
    pub t_rel_frame: String,
    /// The figures of [`eval::evaluate`], in the JSON at this level.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// The filter's final mounting estimate, vehicle ← IMU, roll/pitch/yaw in degrees
    /// (Rz(yaw)·Ry(pitch)·Rx(roll)), and its 1-σ about the IMU's axes, degrees.
    pub mounting_rpy_deg: Option<[f64; 3]>,
    pub mounting_sigma_deg: Option<[f64; 3]>,
    /// The slip angle against the truth's (speed > 5 m/s, |β| < 5°), where the truth has an
    /// attitude.
    pub slip: Option<SlipScore>,
}

/// Where the slip angle is scored: faster than this (m/s), |β| below this (degrees) on a
/// recorded drive, whose truth has glitches beyond it, and below the second bound on a
/// simulated one, whose truth is exact (its handling drive slides to 10°).
pub const SLIP_SCORED: (f64, f64) = (5.0, 5.0);
pub const SLIP_SCORED_SIM_DEG: f64 = 20.0;

pub fn slip_cap_deg(seq: &Sequence) -> f64 {
    if seq.source == "sim" {
        SLIP_SCORED_SIM_DEG
    } else {
        SLIP_SCORED.1
    }
}

impl TableRow {
    /// The row of one run of `seq`, with its metrics (t_rel scored as `frame` says) and, for
    /// RINS-W, its slip feed's score.
    pub fn new(
        seq: &Sequence,
        run: &Run,
        detector: DetectorKind,
        metrics: Metrics,
        frame: TRelFrame,
    ) -> TableRow {
        let slip = run.slip_series();
        TableRow {
            name: seq.name.to_string(),
            method: run.method.label().to_string(),
            detector: format!("{detector:?}").to_lowercase(),
            init: run.init,
            covariances: if run.learned_noise {
                "learned"
            } else {
                "fixed"
            }
            .to_string(),
            t_rel_frame: frame.name().to_string(),
            metrics,
            mounting_rpy_deg: final_mounting(run).map(|m| m.0),
            mounting_sigma_deg: final_mounting(run).map(|m| m.1),
            slip: (run.method == Method::RinsW)
                .then(|| eval::slip::score(&slip, &seq.gt, SLIP_SCORED.0, slip_cap_deg(seq)))
                .flatten(),
        }
    }
}

/// The last running output's mounting (roll, pitch, yaw) and its σ, degrees.
pub fn final_mounting(run: &Run) -> Option<([f64; 3], [f64; 3])> {
    let o = run
        .outputs
        .iter()
        .rev()
        .find(|o| o.status == Status::Running)?;
    let (r, p, y) = o.state.mount.euler_angles();
    let s = o.sigma.fixed_rows::<3>(MOUNT);
    Some((
        [r, p, y].map(f64::to_degrees),
        [s[0], s[1], s[2]].map(f64::to_degrees),
    ))
}

/// The slip feed against the truth, one line per drive that has it, and the mean.
pub fn format_slip_table(rows: &[TableRow]) -> String {
    let scored: Vec<(&str, SlipScore)> = rows
        .iter()
        .filter_map(|r| r.slip.map(|s| (r.name.as_str(), s)))
        .collect();
    if scored.is_empty() {
        return String::new();
    }
    let mut out = format!(
        "Slip angle against the truth's (speed > {} m/s, |beta| < {} deg, {} on simulated drives): RMSE, always-0 RMSE, truth sd (deg), correlation, share outside 3 sigma, NEES\n",
        SLIP_SCORED.0, SLIP_SCORED.1, SLIP_SCORED_SIM_DEG
    );
    let line = |name: &str, s: &SlipScore| {
        format!(
            "{name:<24} {:>7} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>7.3} {:>6.2}\n",
            s.n,
            s.rmse_deg,
            s.zero_rmse_deg,
            s.truth_sd_deg,
            s.correlation,
            s.outside_3_sigma,
            s.nees
        )
    };
    for (name, s) in &scored {
        out += &line(name, s);
    }
    let k = scored.len() as f64;
    let mean = |f: fn(&SlipScore) -> f64| scored.iter().map(|(_, s)| f(s)).sum::<f64>() / k;
    let m = SlipScore {
        n: scored.iter().map(|(_, s)| s.n).sum(),
        rmse_deg: mean(|s| s.rmse_deg),
        zero_rmse_deg: mean(|s| s.zero_rmse_deg),
        truth_sd_deg: mean(|s| s.truth_sd_deg),
        correlation: mean(|s| s.correlation),
        outside_3_sigma: mean(|s| s.outside_3_sigma),
        nees: mean(|s| s.nees),
    };
    let beaten = scored
        .iter()
        .filter(|(_, s)| s.rmse_deg < s.zero_rmse_deg)
        .count();
    out += &line(&format!("mean of {}", scored.len()), &m);
    out += &format!("below always-0 on {beaten} of {} drives\n", scored.len());
    out
}

fn cell(m: &Metrics) -> String {
    format!(
        "{:.1} / {:.1} / {:.1}",
        m.m_ate_m, m.aligned_m_ate_m, m.final_error_m
    )
}

fn t_rel(m: &Metrics) -> String {
    m.t_rel_pct
        .map(|t| format!("{t:.2}"))
        .unwrap_or_else(|| "-".into())
}

/// Table I layout: per sequence, m-ATE / aligned m-ATE / final error (m) and t_rel (%) for
/// each method, then all sequences together ([`eval::aggregate`]).
pub fn format_table(rows: &[TableRow]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for r in rows {
        if !names.contains(&r.name.as_str()) {
            names.push(&r.name);
        }
    }
    let methods = ["IMU", "RINS-W"];
    let det = rows.first().map(|r| r.detector.as_str()).unwrap_or("");
    let frame = rows.first().map(|r| r.t_rel_frame.as_str()).unwrap_or("");
    let filtered: Vec<&TableRow> = rows.iter().filter(|r| r.method == "RINS-W").collect();
    let learned = filtered
        .iter()
        .filter(|r| r.covariances == "learned")
        .count();
    let cov = match learned {
        0 => "fixed".to_string(),
        n if n == filtered.len() => "learned".to_string(),
        n => format!("learned on {n} of {}, fixed on the others", filtered.len()),
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Table I — m-ATE / aligned m-ATE / final error (m), t_rel (%, --t-rel-frame {frame}); RINS-W detector: {det}, covariances: {cov}"
    );
    let _ = writeln!(
        out,
        "{:<26} {:>5} {:>7} {:>7}  {:>24} {:>7}  {:>24} {:>7}",
        "sequence", "init", "dur s", "dist m", "IMU", "t_rel", "RINS-W", "t_rel"
    );
    let find = |n: &str, m: &str| rows.iter().find(|r| r.name == n && r.method == m);
    for n in &names {
        let any = rows.iter().find(|r| r.name == *n);
        let (init, dur, dist) = any
            .map(|r| {
                (
                    format!("{:?}", r.init).to_lowercase(),
                    r.metrics.duration_s,
                    r.metrics.distance_m,
                )
            })
            .unwrap_or_default();
        let _ = write!(out, "{:<26} {:>5} {:>7.1} {:>7.0}", n, init, dur, dist);
        for m in methods {
            match find(n, m) {
                Some(r) => {
                    let _ = write!(out, "  {:>24} {:>7}", cell(&r.metrics), t_rel(&r.metrics));
                }
                None => {
                    let _ = write!(out, "  {:>24} {:>7}", "-", "-");
                }
            }
        }
        let _ = writeln!(out);
    }
    if names.len() > 1 {
        let _ = write!(
            out,
            "{:<26} {:>5}",
            format!("all ({} sequences)", names.len()),
            ""
        );
        let mut first = true;
        for m in methods {
            let ms: Vec<Metrics> = rows
                .iter()
                .filter(|r| r.method == m)
                .map(|r| r.metrics)
                .collect();
            if let Some(a) = eval::aggregate(&ms) {
                if first {
                    let _ = write!(out, " {:>7.1} {:>7.0}", a.duration_s, a.distance_m);
                    first = false;
                }
                let _ = write!(out, "  {:>24} {:>7}", cell(&a), t_rel(&a));
            }
        }
        let _ = writeln!(out);
    }
    out
}

/// Per-sample CSV, in the vehicle frame: position, world velocity, vehicle-frame velocity,
/// the vehicle's attitude (rad), biases, 1-σ, flags, scores, and the IMU's mounting (vehicle ←
/// IMU, degrees) with its 1-σ (degrees, about the IMU's axes), the slip angle at the IMU
/// with its 1-σ (degrees; NaN below 0.5 m/s), the slip model's d and k, and the factors on
/// N_lat, N_up ([`crate::covariance`]; 1 with the fixed N).
pub fn write_samples_csv(mut w: impl Write, outputs: &[NavOutput]) -> io::Result<()> {
    writeln!(
        w,
        "t,status,px,py,pz,vx,vy,vz,v_fwd,v_lat,v_up,roll,pitch,yaw,bgx,bgy,bgz,bax,bay,baz,\
         sigma_rot_x,sigma_rot_y,sigma_rot_z,sigma_vx,sigma_vy,sigma_vz,sigma_px,sigma_py,sigma_pz,\
         z_vel,z_ang,z_lat,z_up,s_vel,s_ang,s_lat,s_up,gap,\
         mount_roll_deg,mount_pitch_deg,mount_yaw_deg,sigma_mount_x_deg,sigma_mount_y_deg,sigma_mount_z_deg,\
         slip_deg,sigma_slip_deg,slip_lever_m,slip_compliance_deg_per_mps2,n_lat_scale,n_up_scale"
    )?;
    for o in outputs {
        let x = &o.state;
        let (roll, pitch, yaw) = x.vehicle_attitude().euler_angles();
        let vb = x.vehicle_velocity();
        let status = match o.status {
            Status::Initialising => "init",
            Status::Running => "run",
        };
        let mut line = format!("{:.4},{status}", o.t);
        for v in x.chi.p.iter().chain(x.chi.v.iter()).chain(vb.iter()) {
            let _ = write!(line, ",{v:.4}");
        }
        for v in [roll, pitch, yaw] {
            let _ = write!(line, ",{v:.6}");
        }
        for v in x.gyro_bias.iter().chain(x.acc_bias.iter()) {
            let _ = write!(line, ",{v:.6}");
        }
        for v in o.sigma.iter().take(9) {
            let _ = write!(line, ",{v:.5}");
        }
        let z = o.flags;
        let _ = write!(
            line,
            ",{},{},{},{}",
            z.vel as u8, z.ang as u8, z.lat as u8, z.up as u8
        );
        for s in o.scores.0 {
            let _ = write!(line, ",{s:.3}");
        }
        let _ = write!(line, ",{}", o.gap as u8);
        let (mr, mp, my) = x.mount.euler_angles();
        for v in [mr, mp, my] {
            let _ = write!(line, ",{:.4}", v.to_degrees());
        }
        for v in o.sigma.fixed_rows::<3>(MOUNT).iter() {
            let _ = write!(line, ",{:.4}", v.to_degrees());
        }
        let _ = write!(
            line,
            ",{:.4},{:.4},{:.4},{:.4}",
            o.slip.to_degrees(),
            o.sigma_slip.to_degrees(),
            x.slip.lever,
            x.slip.compliance.to_degrees()
        );
        let _ = write!(line, ",{:.4},{:.4}", o.noise.lat, o.noise.up);
        writeln!(w, "{line}")?;
    }
    w.flush()
}

#[cfg(test)]
mod tests;
