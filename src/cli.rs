//! The command line: subcommands and their output files and tables.

use crate::dataset::{self, Sequence};
use crate::detector::amvd::ClassicalConfig;
use crate::detector::lstm::StreamWeights;
use crate::detector::spec::{DetectorKind, DetectorSpec};
use crate::detector::Thresholds;
use crate::eval;
use crate::pipeline::PipelineConfig;
use crate::replay::{self, InitChoice, Method, Run};
use crate::report::{
    self, final_mounting, format_slip_table, format_table, slip_cap_deg, TableRow, SLIP_SCORED,
};
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(
    name = "rinsw",
    version,
    about = "RINS-W: IMU-only navigation for wheeled vehicles"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Simulate an urban drive with stops and turns, run it, print Table I, write the plot.
    Demo(DemoArgs),
    /// Run one recorded drive: trajectory (TUM), per-sample CSV, metrics JSON, PNG plot.
    Replay(ReplayArgs),
    /// The paper's Table I (m-ATE / aligned m-ATE / final error, t_rel) for IMU and RINS-W.
    Eval(EvalArgs),
    /// Train the LSTM motion-profile detector on recorded drives.
    Train(Box<crate::cli_train::TrainArgs>),
    /// The CAN gateway daemon: IMU frames in, navigation frames out (SocketCAN or candump logs).
    Run(crate::cli_run::RunArgs),
    /// The paper's Table II: the learned detector next to the ideal AMVD, per profile.
    DetectorEval(crate::cli_detector::DetectorEvalArgs),
    /// Turn a recorded drive's imu.csv into IMU CAN frames per a DBC (candump -L log).
    Encode(crate::cli_can::EncodeArgs),
    /// Decode a candump -L log with a DBC: signals as text, or CSV with --csv.
    Decode(crate::cli_can::DecodeArgs),
    /// Send a candump -L log onto a SocketCAN interface with its timing (replay a drive on vcan).
    Play(crate::cli_vcan::PlayArgs),
    /// CAN in -> CAN out latency of the daemon on a live (v)CAN interface: p50 / p99 / max, beside a bare echo's.
    BenchLatency(crate::cli_vcan::BenchLatencyArgs),
    /// Leave one IMU out: train without it, score on it, beside the fair and the ideal AMVD.
    Loio(crate::cli_loio::LoioArgs),
    /// What the invariant detector reads on a drive, block by block (CSV).
    Features(crate::cli_detector::FeaturesArgs),
    /// Show a detector model file (inputs, thresholds, how it was trained); set its thresholds.
    Model(crate::cli_detector::ModelArgs),
    /// Measure how recorded drives' IMUs vibrate, stopped and moving (the simulator's table).
    Spectra(crate::cli_sim::SpectraArgs),
}

#[derive(Args, Debug, Clone)]
pub struct RunOptions {
    /// Motion-profile detector feeding the filter.
    #[arg(long, value_enum, default_value_t = DetectorKind::Lstm)]
    pub detector: DetectorKind,
    /// Initial state: self-initialise on a stop, or from ground truth.
    #[arg(long, value_enum, default_value_t = InitChoice::Auto)]
    pub init: InitChoice,
    /// Detector model for `--detector lstm` (default: the shipped models/rinsw-default.safetensors, built into the binary).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Decision thresholds vel,ang,lat,up (default: the model's, else 0.95,0.95,0.5,0.5;
    /// `detector::spec::thresholds`).
    #[arg(long, value_parser = parse_thresholds)]
    pub thresholds: Option<Thresholds>,
    /// Storage of the LSTM's streaming weights: f32, or bf16 (half the memory traffic; each
    /// weight rounded to 8 significant bits).
    #[arg(long, value_enum, default_value_t = StreamWeights::F32)]
    pub weights: StreamWeights,
    /// AMVD window, samples (`--detector amvd`).
    #[arg(long, default_value_t = 100)]
    pub amvd_window: usize,
    /// AMVD threshold γ on the acceleration variance, (m/s²)² (`--detector amvd`).
    #[arg(long, default_value_t = 1e-3)]
    pub amvd_gamma: f64,
    /// The IMU's mounting to start from, roll,pitch,yaw degrees (vehicle ← IMU,
    /// Rz(yaw)·Ry(pitch)·Rx(roll); default 0,0,0).
    #[arg(long, value_parser = parse_rpy_deg, allow_hyphen_values = true)]
    pub mounting: Option<[f64; 3]>,
    /// Prior 1-σ of the mounting about its start value, degrees; 0 holds it there
    /// (default 5: the mounting is estimated).
    #[arg(long, value_parser = parse_prior_deg)]
    pub mounting_prior: Option<f64>,
    /// Hold the slip model of y_lat at d = k = 0 (the paper's zero lateral velocity at the
    /// IMU); with `--mounting-prior 0` the filter is the paper's.
    #[arg(long)]
    pub no_slip_model: bool,
}

impl RunOptions {
    pub fn with_detector(detector: DetectorKind) -> Self {
        Self {
            detector,
            init: InitChoice::Auto,
            model: None,
            thresholds: None,
            weights: StreamWeights::F32,
            amvd_window: 100,
            amvd_gamma: 1e-3,
            mounting: None,
            mounting_prior: None,
            no_slip_model: false,
        }
    }

    /// The pipeline's settings: the defaults with this run's mounting.
    pub fn pipeline_config(&self) -> PipelineConfig {
        let mut cfg = PipelineConfig::default();
        let m = &mut cfg.filter.mounting;
        if let Some(rpy) = self.mounting {
            m.rpy_deg = rpy;
        }
        if let Some(s) = self.mounting_prior {
            m.prior_deg = s;
        }
        if self.no_slip_model {
            let s = &mut cfg.filter.slip;
            (s.lever_m, s.compliance_deg_per_mps2) = (0.0, 0.0);
            (s.lever_prior_m, s.compliance_prior_deg_per_mps2) = (0.0, 0.0);
        }
        cfg
    }

    pub fn spec(&self) -> DetectorSpec {
        let mut spec = DetectorSpec::new(self.detector);
        if let Some(m) = &self.model {
            spec.model = m.clone();
        }
        spec.thresholds = self.thresholds;
        spec.weights = self.weights;
        spec.amvd = ClassicalConfig::amvd(self.amvd_window, self.amvd_gamma);
        spec
    }
}

/// `2,-3,4` → roll, pitch, yaw in degrees (each within ±45°).
pub fn parse_rpy_deg(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [r, p, y] if v.iter().all(|a| a.is_finite() && a.abs() <= 45.0) => Ok([*r, *p, *y]),
        _ => Err("expected roll,pitch,yaw in degrees, each within ±45 (e.g. 2,-3,4)".into()),
    }
}

/// A prior σ in degrees: 0 (held) up to 30.
fn parse_prior_deg(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=30.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a σ in degrees from 0 to 30, got '{s}'")),
    }
}

/// Apply `--mount-imu` to a loaded drive, saying so.
fn mount(seq: &mut Sequence, rpy_deg: Option<[f64; 3]>) {
    if let Some([r, p, y]) = rpy_deg {
        let rot =
            nalgebra::Rotation3::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians());
        seq.mount_imu(&rot);
        eprintln!(
            "{}: IMU samples turned as mounted at roll/pitch/yaw = {r}/{p}/{y} deg (truth unchanged)",
            seq.name
        );
    }
}

/// `0.95,0.95,0.5,0.5` → thresholds for vel, ang, lat, up.
pub fn parse_thresholds(s: &str) -> Result<Thresholds, String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>().map_err(|e| format!("'{x}': {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [vel, ang, lat, up] if v.iter().all(|t| (0.0..=1.0).contains(t)) => Ok(Thresholds {
            vel: *vel,
            ang: *ang,
            lat: *lat,
            up: *up,
        }),
        _ => Err(format!(
            "expected four thresholds in [0, 1] as vel,ang,lat,up, got '{s}'"
        )),
    }
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Length of the simulated drive, s.
    #[arg(long, default_value_t = 600.0)]
    pub duration: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (the simulated drive, trajectories, plot).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Detector of the daemon run through CAN.
    #[arg(long, value_enum, default_value_t = DetectorKind::Lstm)]
    pub detector: DetectorKind,
}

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
}

pub fn main(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo(a) => demo(a),
        Command::Replay(a) => replay_cmd(a),
        Command::Eval(a) => eval_cmd(a),
        Command::Train(a) => crate::cli_train::train_cmd(*a),
        Command::Run(a) => crate::cli_run::run_cmd(a),
        Command::DetectorEval(a) => crate::cli_detector::detector_eval_cmd(a),
        Command::Encode(a) => crate::cli_can::encode_cmd(a),
        Command::Decode(a) => crate::cli_can::decode_cmd(a),
        Command::Play(a) => crate::cli_vcan::play_cmd(a),
        Command::BenchLatency(a) => crate::cli_vcan::bench_latency_cmd(a),
        Command::Spectra(a) => crate::cli_sim::spectra_cmd(a),
        Command::Features(a) => crate::cli_detector::features_cmd(a),
        Command::Model(a) => crate::cli_detector::model_cmd(a),
        Command::Loio(a) => crate::cli_loio::loio_cmd(a),
    }
}

fn progress_bar(name: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(1);
    let style =
        ProgressStyle::with_template("{prefix:>24} [{bar:30}] {pos}/{len} samples {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style.progress_chars("=> "));
    pb.set_prefix(name.to_string());
    pb
}

/// Run both methods of Table I on one sequence.
fn run_both(
    seq: &Sequence,
    opts: &RunOptions,
    cfg: &PipelineConfig,
    quiet: bool,
) -> Result<Vec<Run>> {
    let spec = opts.spec();
    let mut runs = Vec::new();
    for method in [Method::Imu, Method::RinsW] {
        let pb = progress_bar(
            &format!("{} {}", seq.name, method.label()),
            quiet || seq.imu.len() < 50_000,
        );
        let r = replay::run(seq, method, &spec, opts.init, cfg, &mut |i, n| {
            pb.set_length(n as u64);
            pb.set_position(i as u64);
        })?;
        pb.finish_and_clear();
        runs.push(r);
    }
    Ok(runs)
}

/// Say so when `--init auto` had to start a drive from the truth after all.
fn report_fallback(seq: &Sequence, run: &Run) {
    if let Some(why) = &run.fell_back {
        eprintln!(
            "{} {}: the drive starts stopped, but {why}; started from the truth instead (--init auto)",
            seq.name,
            run.method.label()
        );
    }
}

fn eval_cmd(a: EvalArgs) -> Result<()> {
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
            match (eval::evaluate(&traj, &seq.gt), run.never_initialised(&cfg)) {
                (Some(m), _) => rows.push(TableRow::new(&seq, run, a.run.detector, m)),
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

fn report_rejections(seq: &Sequence) {
    let r = &seq.rejected;
    if r.total() > 0 {
        eprintln!(
            "{}: rejected rows: imu non-finite {}, imu time not increasing {}, gt non-finite {}, gt time not increasing {}",
            seq.name, r.imu_nonfinite, r.imu_non_increasing, r.gt_nonfinite, r.gt_non_increasing
        );
    }
}

fn plot(
    path: &Path,
    seq: &Sequence,
    methods: &[(&str, Vec<nalgebra::Vector3<f64>>)],
) -> Result<()> {
    let gt: Vec<_> = seq.gt.iter().map(|g| g.p).collect();
    let refs: Vec<(&str, &[nalgebra::Vector3<f64>])> =
        methods.iter().map(|(n, v)| (*n, v.as_slice())).collect();
    eval::plot::plot_trajectories(path, &seq.name, &gt, &refs)
        .with_context(|| format!("plotting {}", path.display()))
}

fn replay_cmd(a: ReplayArgs) -> Result<()> {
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
        if let Some(m) = eval::evaluate(&traj, &seq.gt) {
            rows.push(TableRow::new(&seq, run, a.run.detector, m));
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
        "samples: accepted {}, rejected {} (non-finite {}, time {}, range {}), gaps {}, updates {}, detected stops refused {}",
        rinsw.accepted,
        rinsw.rejected_nonfinite + rinsw.rejected_time + rinsw.rejected_range,
        rinsw.rejected_nonfinite,
        rinsw.rejected_time,
        rinsw.rejected_range,
        rinsw.gaps,
        rinsw.updates,
        rinsw.stops_refused
    );
    if let Some(([r, p, y], [sr, sp, sy])) = mounting {
        println!(
            "mounting (vehicle <- IMU): roll {r:.2} pitch {p:.2} yaw {y:.2} deg, 1-sigma {sr:.2} / {sp:.2} / {sy:.2} deg"
        );
    }
    println!("wrote {}", out.display());
    Ok(())
}

/// The demo's car: an MTi-300-class IMU in a vehicle that vibrates like the NUANCE car
/// (measured from its VN-100 drives), mounted a little crooked: roll, pitch and yaw drawn
/// from `seed`, each up to [`DEMO_MOUNT_DEG`].
pub fn demo_imu(seed: u64) -> crate::sim::ImuModel {
    crate::sim::ImuModel {
        vibration: crate::sim::VibrationSpec::builtin(DEMO_CAR),
        mounting: crate::sim::drawn_mounting(seed, DEMO_MOUNT_DEG),
        ..crate::sim::ImuModel::clean(crate::sim::ImuErrors::mti300())
    }
}

/// The measured source whose vibration the demo's car has.
pub const DEMO_CAR: &str = "vn100";
/// Largest mounting error of the demo's IMU per axis, degrees.
pub const DEMO_MOUNT_DEG: f64 = 3.0;

/// "roll / pitch / yaw" of a mounting, degrees.
fn rpy_text(r: &nalgebra::Rotation3<f64>) -> String {
    let (roll, pitch, yaw) = r.euler_angles();
    format!(
        "{:.2} / {:.2} / {:.2} deg",
        roll.to_degrees(),
        pitch.to_degrees(),
        yaw.to_degrees()
    )
}

fn demo(a: DemoArgs) -> Result<()> {
    let scenario = crate::sim::urban_drive(a.duration, a.seed)?;
    let imu = demo_imu(a.seed);
    let drive = crate::sim::simulate_imu(&scenario, 100.0, &imu, a.seed)?;
    let seq_dir = a.out.join("sim_urban");
    let seq = drive.to_sequence("sim_urban");
    dataset::csv_format::write(&seq_dir, &seq)?;
    println!(
        "simulated a {:.0} s urban drive ({} samples, MTi-300-class IMU errors, the vibration of the {DEMO_CAR} car, IMU mounted off by {}) into {}",
        a.duration,
        seq.imu.len(),
        rpy_text(&imu.mounting),
        seq_dir.display()
    );
    // Offline: Table I for pure integration and RINS-W with the simulator's true profiles.
    eval_cmd(EvalArgs {
        sequences: vec![seq_dir],
        run: RunOptions {
            init: InitChoice::Stop,
            ..RunOptions::with_detector(DetectorKind::Oracle)
        },
        json: false,
        plots: Some(a.out.clone()),
        mount_imu: None,
    })?;
    println!("plot: {}", a.out.join("sim_urban.png").display());
    demo_through_can(&a, &drive, &seq)?;
    demo_handling(&a)
}

/// The slip feed where it matters: the handling drive (brush tyres, bends up to the friction
/// limit, a circle, a drift) with the oracle's profiles and with the daemon's detector.
fn demo_handling(a: &DemoArgs) -> Result<()> {
    let tyres = crate::sim::Tyres::drawn(a.seed);
    let scenario = crate::sim::handling_drive(tyres, a.seed)?;
    // Its own IMU mounting: another car, or the same IMU mounted again.
    let imu = demo_imu(a.seed ^ 0x4841_4e44);
    let drive = crate::sim::simulate_imu(&scenario, 100.0, &imu, a.seed)?;
    let seq_dir = a.out.join("sim_handling");
    let seq = drive.to_sequence("sim_handling");
    dataset::csv_format::write(&seq_dir, &seq)?;
    let peak = drive
        .truth
        .iter()
        .map(crate::sim::TruthState::body_velocity)
        .filter(|v| v.x > 1.0)
        .map(|v| v.y.atan2(v.x).to_degrees().abs())
        .fold(0.0, f64::max);
    println!(
        "simulated a {:.0} s handling drive (brush tyres mu {}, {:.1} /rad per load, IMU {:.2} m ahead of the rear axle; bends up to {:.0} % of mu g, a circle, a drift; |beta| up to {peak:.1} deg; IMU mounted off by {}) into {}",
        scenario.duration(),
        tyres.mu,
        tyres.stiffness_per_load,
        tyres.imu_ahead_of_rear_axle_m,
        100.0 * crate::sim::handling::BEND_GRIP[crate::sim::handling::BEND_GRIP.len() - 1],
        rpy_text(&imu.mounting),
        seq_dir.display()
    );
    for detector in [DetectorKind::Oracle, a.detector] {
        eval_cmd(EvalArgs {
            sequences: vec![seq_dir.clone()],
            run: RunOptions {
                init: InitChoice::Stop,
                ..RunOptions::with_detector(detector)
            },
            json: false,
            plots: None,
            mount_imu: None,
        })?;
    }
    Ok(())
}

/// The product path: the drive as IMU CAN frames (dbc/rinsw.dbc) through the daemon loop
/// (`rinsw run` from and to candump logs, default detector), the output frames decoded back
/// into a trajectory and scored. The daemon warm-starts from a state file holding the
/// vehicle's attitude and position at the start, as after a previous shutdown.
fn demo_through_can(a: &DemoArgs, drive: &crate::sim::SimDrive, seq: &Sequence) -> Result<()> {
    use crate::can::codec::config::CodecConfig;
    use crate::can::codec::imu_encoder::ImuEncoder;
    use crate::can::codec::nav::NavDecoder;
    use crate::can::log::{write_all, Iface, LogReader, Policy};
    use crate::daemon::{run, state};
    let db = crate::can::dbc::Database::builtin()?;
    let input = a.out.join("sim_urban_imu.log");
    let output = a.out.join("sim_urban_nav.log");
    let iface = Iface::new("can0").ok_or_else(|| anyhow::anyhow!("interface name"))?;
    let mut enc = ImuEncoder::new(&db, &CodecConfig::default())?;
    write_all(&input, &enc.log_records(&seq.imu, iface)?)
        .with_context(|| format!("writing {}", input.display()))?;
    // The default detector has never seen this drive (the simulated training drives use
    // other seeds); the gap to the oracle row above is the detector's, the CAN path adds
    // < 1 mm.
    let mut cfg = crate::config::Config::default();
    cfg.detector.kind = a.detector;
    cfg.daemon.state_file = a.out.join("state.json");
    let t0 = drive
        .truth
        .first()
        .ok_or_else(|| anyhow::anyhow!("empty simulation"))?;
    // The parking pose is known, the biases are not (σ 5e-3 rad/s, 0.05 m/s²): the filter
    // learns them at the stops.
    let init = crate::nav::init::InitConfig {
        sigma_gyro_bias_unknown: 5e-3,
        ..cfg.pipeline.init
    };
    let (x0, p0) =
        crate::nav::init::given_state(t0.rot, t0.v, t0.p, &init, &cfg.pipeline.filter, None);
    state::save_atomic(
        &cfg.daemon.state_file,
        &state::State::new(&x0, &p0, t0.t, state::unix_ms_now()),
    )?;
    let summary = run::run(
        &cfg,
        run::Endpoint::Log(input.clone()),
        run::Endpoint::Log(output.clone()),
        run::Pace::Fast,
    )?;
    let mut dec = NavDecoder::new(&db)?;
    let mut traj = Vec::new();
    let mut zv = Vec::new();
    let mut slips = Vec::new();
    let mut out = LogReader::open(&output, Policy::Strict)?;
    while let Some(r) = out.next_record()? {
        if let Some(rec) = dec.push(&r.frame) {
            zv.push((rec.t, rec.flags.vel));
            let slip = rec.slip_deg.map_or(f64::NAN, f64::to_radians);
            slips.push((rec.t, slip, rec.sigma_slip_deg.to_radians()));
            if rec.running {
                let (roll, pitch, yaw) = rec.roll_pitch_yaw();
                let q = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw);
                traj.push(eval::TrajPoint {
                    t: r.t(),
                    p: rec.position,
                    q,
                });
            }
        }
    }
    println!(
        "through CAN: {} IMU frames -> {} samples -> {} navigation cycles ({} frames) on {}, detector {:?}, warm start {}",
        summary.gateway.frames_in,
        summary.gateway.samples,
        summary.gateway.outputs,
        summary.gateway.outputs * crate::can::codec::nav::NAV_FRAMES as u64,
        output.display(),
        cfg.detector.kind,
        summary.warm_start
    );
    match eval::evaluate(&traj, &seq.gt) {
        Some(m) => println!(
            "RINS-W via CAN (daemon loop, decoded output frames): m-ATE / aligned m-ATE / final = {:.1} / {:.1} / {:.1} m over {:.0} m",
            m.m_ate_m, m.aligned_m_ate_m, m.final_error_m, m.distance_m
        ),
        None => println!("RINS-W via CAN: no output to score"),
    }
    match eval::slip::score(&slips, &seq.gt, SLIP_SCORED.0, slip_cap_deg(seq)) {
        Some(s) => println!(
            "slip angle via CAN (NavSlip): RMSE {:.2} deg (always 0: {:.2}), correlation {:.2}, {:.1} % outside 3 sigma, NEES {:.2} over {} samples faster than {} m/s",
            s.rmse_deg,
            s.zero_rmse_deg,
            s.correlation,
            100.0 * s.outside_3_sigma,
            s.nees,
            s.n,
            SLIP_SCORED.0
        ),
        None => println!("slip angle via CAN: too few valid samples to score"),
    }
    // What the detector made of the drive's stops, from the flags on CAN.
    let truth_at = |t: f64| {
        let k = drive.truth.partition_point(|s| s.t < t - 1e-6);
        drive.truth.get(k).is_some_and(|s| s.flags.vel)
    };
    let times: Vec<f64> = zv.iter().map(|z| z.0).collect();
    let truth: Vec<bool> = times.iter().map(|&t| truth_at(t)).collect();
    let detected: Vec<bool> = zv.iter().map(|z| z.1).collect();
    let m = eval::stops::match_stops(&times, &truth, &detected, 1.0, 0.3);
    println!(
        "detector ({:?}) on the drive's {} stops of ≥ 1 s: {} found, {} missed",
        cfg.detector.kind,
        m.stops,
        m.found,
        m.missed()
    );
    println!(
        "detector ({:?}) while moving: {} false stops of ≥ 0.3 s, {:.1} s in all",
        cfg.detector.kind, m.false_stops, m.false_s
    );
    let gt: Vec<_> = seq.gt.iter().map(|g| g.p).collect();
    let pts: Vec<_> = traj.iter().map(|p| p.p).collect();
    let plot_path = a.out.join("sim_urban_can.png");
    eval::plot::plot_trajectories(
        &plot_path,
        "sim_urban through CAN",
        &gt,
        &[("RINS-W via CAN", &pts)],
    )?;
    println!("plot: {}", plot_path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn mount_imu_takes_signed_degrees_and_refuses_nonsense() {
        let parse = |extra: &[&str]| {
            let args = ["rinsw", "eval", "drive"].iter().chain(extra);
            Cli::try_parse_from(args).map(|c| match c.command {
                Command::Eval(e) => e.mount_imu,
                other => panic!("parsed as {other:?}"),
            })
        };
        assert_eq!(parse(&[]).expect("default"), None);
        assert_eq!(
            parse(&["--mount-imu", "2,-3,4"]).expect("parses"),
            Some([2.0, -3.0, 4.0])
        );
        assert_eq!(
            parse(&["--mount-imu", "-2.5,0,0"]).expect("a leading minus"),
            Some([-2.5, 0.0, 0.0])
        );
        for bad in ["2,3", "1,2,3,4", "x,0,0", "0,0,90", "nan,0,0"] {
            assert!(parse(&["--mount-imu", bad]).is_err(), "{bad}");
        }
    }

    /// A drive turned by a mounting: a level, still IMU then sees gravity tilted by the pitch,
    /// and a turn about the vehicle's up axis shows on the IMU's x axis by the pitch's sine.
    #[test]
    fn a_mounted_imu_sees_the_vehicle_s_motion_in_its_own_axes() {
        let g = Vector3::new(0.0, 0.0, 9.81);
        let yaw_rate = Vector3::new(0.0, 0.0, 0.5);
        let mut seq = Sequence {
            name: "level".into(),
            source: String::new(),
            dir: PathBuf::new(),
            imu: vec![crate::nav::imu::ImuSample::new(0.0, yaw_rate, g)],
            gt: Vec::new(),
            rejected: Default::default(),
        };
        mount(&mut seq, Some([0.0, 10.0, 0.0]));
        let s = seq.imu[0];
        let p = 10f64.to_radians();
        // IMU ← vehicle is Ry(-p): x_imu = cos p·x_v − sin p·z_v.
        assert!((s.acc - Vector3::new(-9.81 * p.sin(), 0.0, 9.81 * p.cos())).amax() < 1e-12);
        assert!((s.gyro - Vector3::new(-0.5 * p.sin(), 0.0, 0.5 * p.cos())).amax() < 1e-12);
        assert!(
            (s.acc.norm() - 9.81).abs() < 1e-12,
            "a rotation keeps the norm"
        );
    }

    #[test]
    fn replay_takes_the_lstm_weight_storage_and_refuses_an_unknown_one() {
        let parse = |extra: &[&str]| {
            let args = ["rinsw", "replay", "drive"].iter().chain(extra);
            Cli::try_parse_from(args).map(|c| match c.command {
                Command::Replay(r) => r.run.spec().weights,
                other => panic!("parsed as {other:?}"),
            })
        };
        assert_eq!(parse(&[]).expect("default"), StreamWeights::F32);
        assert_eq!(
            parse(&["--weights", "bf16"]).expect("bf16"),
            StreamWeights::Bf16
        );
        let err = parse(&["--weights", "f16"]).expect_err("f16 is not offered");
        assert!(
            err.to_string().contains("possible values: f32, bf16"),
            "{err}"
        );
    }
}
