//! The `rinsw` binary: the command line over the `rinsw` library, which knows nothing of it
//! (its own package, so the library does not depend on clap).
//!
//! One file per subcommand; this one holds the parser, the options `replay`, `eval` and `demo`
//! share, the helpers they run drives with, and `main`.

mod bench_latency;
mod bus;
mod decode;
mod demo;
mod detector_eval;
mod encode;
mod eval;
mod features;
mod loio;
mod model;
mod play;
mod replay;
mod run;
mod spectra;
mod train;
mod train_cov;

use anyhow::{Context, Result};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use rinsw::covariance::{CovModel, Covariances};
use rinsw::dataset::Sequence;
use rinsw::detector::amvd::ClassicalConfig;
use rinsw::detector::lstm::StreamWeights;
use rinsw::detector::spec::DetectorSpec;
use rinsw::detector::DetectorKind;
use rinsw::detector::Thresholds;
use rinsw::pipeline::PipelineConfig;
use rinsw::replay::{InitChoice, Method, Run};
use rinsw::text::Named;
use std::path::{Path, PathBuf};
use std::str::FromStr;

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
    Demo(demo::DemoArgs),
    /// Run one recorded drive: trajectory (TUM), per-sample CSV, metrics JSON, PNG plot.
    Replay(replay::ReplayArgs),
    /// The paper's Table I (m-ATE / aligned m-ATE / final error, t_rel) for IMU and RINS-W.
    Eval(eval::EvalArgs),
    /// Train the LSTM motion-profile detector on recorded drives.
    Train(Box<crate::train::TrainArgs>),
    /// Train the covariance model of y_lat / y_up end to end through the filter.
    TrainCov(crate::train_cov::TrainCovArgs),
    /// The CAN gateway daemon: IMU frames in, navigation frames out (SocketCAN or candump logs).
    Run(crate::run::RunArgs),
    /// The paper's Table II: the learned detector next to the ideal AMVD, per profile.
    DetectorEval(crate::detector_eval::DetectorEvalArgs),
    /// Turn a recorded drive's imu.csv into IMU CAN frames per a DBC (candump -L log).
    Encode(crate::encode::EncodeArgs),
    /// Decode a candump -L log with a DBC: signals as text, or CSV with --csv.
    Decode(crate::decode::DecodeArgs),
    /// Send a candump -L log onto a SocketCAN interface with its timing (replay a drive on vcan).
    Play(crate::play::PlayArgs),
    /// CAN in -> CAN out latency of the daemon on a live (v)CAN interface: p50 / p99 / max, beside a bare echo's.
    BenchLatency(crate::bench_latency::BenchLatencyArgs),
    /// Leave one IMU out: train without it, score on it, beside the fair and the ideal AMVD.
    Loio(crate::loio::LoioArgs),
    /// What the invariant detector reads on a drive, block by block (CSV).
    Features(crate::features::FeaturesArgs),
    /// Show a detector model file (inputs, thresholds, how it was trained); set its thresholds.
    Model(crate::model::ModelArgs),
    /// Measure how recorded drives' IMUs vibrate, stopped and moving (the simulator's table).
    Spectra(crate::spectra::SpectraArgs),
}

#[derive(Args, Debug, Clone)]
pub struct RunOptions {
    /// Motion-profile detector feeding the filter.
    #[arg(long, value_parser = crate::choice::<DetectorKind>(), default_value_t = DetectorKind::Lstm)]
    pub detector: DetectorKind,
    /// Initial state: self-initialise on a stop, or from ground truth.
    #[arg(long, value_parser = crate::choice::<InitChoice>(), default_value_t = InitChoice::Auto)]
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
    #[arg(long, value_parser = crate::choice::<StreamWeights>(), default_value_t = StreamWeights::F32)]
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
    /// IMU); with `--mounting-prior 0 --pitch-compliance 0` the filter is the paper's.
    #[arg(long)]
    pub no_slip_model: bool,
    /// y_up's pitch model: the body's pitch against its velocity, degrees per m/s² of forward
    /// specific force (squat and dive; `[pipeline.filter.pitch] compliance_deg_per_mps2`,
    /// default −0.3). 0: the paper's zero vertical velocity.
    #[arg(long, value_parser = parse_pitch_compliance, allow_hyphen_values = true)]
    pub pitch_compliance: Option<f64>,
    /// A truth start trusts a calibrated IMU's zero biases; for this many seconds an
    /// uncalibrated start runs beside it and goes on if it fits the IMU better
    /// (`[pipeline.init] bias_trial_s`; 0: no trial; default 60).
    #[arg(long, value_parser = parse_trial_s)]
    pub bias_trial: Option<f64>,
    /// Noise of y_lat / y_up: the paper's fixed N, or scaled at every instant by the learned
    /// covariance model (src/covariance).
    /// `auto`: learned where the model takes the IMU's rate, fixed elsewhere. Default:
    /// `[pipeline.filter] covariances`' default, auto.
    #[arg(long, value_parser = crate::choice::<Covariances>())]
    pub covariances: Option<Covariances>,
    /// Covariance model for `--covariances learned` (default: the shipped
    /// models/rinsw-cov.safetensors, built into the binary).
    #[arg(long)]
    pub cov_model: Option<PathBuf>,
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
            pitch_compliance: None,
            bias_trial: None,
            covariances: None,
            cov_model: None,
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
        if let Some(c) = self.covariances {
            cfg.filter.covariances = c;
        }
        if let Some(s) = self.bias_trial {
            cfg.init.bias_trial_s = s;
        }
        if let Some(q) = self.pitch_compliance {
            cfg.filter.pitch.compliance_deg_per_mps2 = q;
        }
        if self.no_slip_model {
            let s = &mut cfg.filter.slip;
            (s.lever_m, s.compliance_deg_per_mps2) = (0.0, 0.0);
            (s.lever_prior_m, s.compliance_prior_deg_per_mps2) = (0.0, 0.0);
        }
        cfg
    }

    pub fn spec(&self) -> Result<DetectorSpec> {
        let mut spec = DetectorSpec::new(self.detector);
        if self.pipeline_config().filter.covariances != Covariances::Fixed {
            let path = rinsw::covariance::model_path(self.cov_model.as_deref());
            spec.covariances = Some(CovModel::load(&path)?);
        }
        if let Some(m) = &self.model {
            spec.model = m.clone();
        }
        spec.thresholds = self.thresholds;
        spec.weights = self.weights;
        spec.amvd = ClassicalConfig::amvd(self.amvd_window, self.amvd_gamma);
        Ok(spec)
    }
}

/// The command line's parser for a closed set of named values: clap lists the words in the help
/// and in its errors, and the library's `FromStr` makes the value.
pub fn choice<T: Named + FromStr<Err = String> + Clone + Send + Sync>(
) -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(T::ALL.iter().map(|v| v.name())).try_map(|s| s.parse::<T>())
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

/// A trial's length in seconds: 0 (none) or more.
fn parse_trial_s(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("expected seconds, 0 or more, got '{s}'")),
    }
}

/// A prior σ in degrees: 0 (held) up to 30.
fn parse_prior_deg(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=30.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a σ in degrees from 0 to 30, got '{s}'")),
    }
}

fn parse_pitch_compliance(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (-2.0..=2.0).contains(&v) => Ok(v),
        _ => Err(format!(
            "expected degrees per m/s² from -2 to 2 (a car's is -0.1 … -0.4), got '{s}'"
        )),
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

/// Run the parsed command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo(a) => demo::demo(a),
        Command::Replay(a) => replay::replay_cmd(a),
        Command::Eval(a) => eval::eval_cmd(a),
        Command::Train(a) => crate::train::train_cmd(*a),
        Command::TrainCov(a) => crate::train_cov::train_cov_cmd(a),
        Command::Run(a) => crate::run::run_cmd(a),
        Command::DetectorEval(a) => crate::detector_eval::detector_eval_cmd(a),
        Command::Encode(a) => crate::encode::encode_cmd(a),
        Command::Decode(a) => crate::decode::decode_cmd(a),
        Command::Play(a) => crate::play::play_cmd(a),
        Command::BenchLatency(a) => crate::bench_latency::bench_latency_cmd(a),
        Command::Spectra(a) => crate::spectra::spectra_cmd(a),
        Command::Features(a) => crate::features::features_cmd(a),
        Command::Model(a) => crate::model::model_cmd(a),
        Command::Loio(a) => crate::loio::loio_cmd(a),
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
    let spec = opts.spec()?;
    let mut runs = Vec::new();
    for method in [Method::Imu, Method::RinsW] {
        let pb = progress_bar(
            &format!("{} {}", seq.name, method.label()),
            quiet || seq.imu.len() < 50_000,
        );
        let r = rinsw::replay::run(seq, method, &spec, opts.init, cfg, &mut |i, n| {
            pb.set_length(n as u64);
            pb.set_position(i as u64);
        })?;
        pb.finish_and_clear();
        runs.push(r);
    }
    Ok(runs)
}

/// Say so when `--init auto` had to start a drive from the truth after all, when a truth start
/// went on with the uncalibrated bias priors, and when `--covariances auto` kept the fixed N.
fn report_fallback(seq: &Sequence, run: &Run) {
    if let (Some(why), Method::RinsW) = (&run.noise_note, run.method) {
        eprintln!("{} {}: {why}", seq.name, run.method.label());
    }
    if let Some(b) = run.bias_trial.filter(|b| b.uncalibrated_kept) {
        eprintln!(
            "{} {}: from the truth, the IMU's biases did not look calibrated: an uncalibrated start fitted the first {:.0} s better (ln-likelihood {:.1} against {:.1}) and went on",
            seq.name,
            run.method.label(),
            b.t - run.outputs.first().map_or(b.t, |o| o.t),
            b.uncalibrated,
            b.calibrated
        );
    }
    if let Some(why) = &run.fell_back {
        eprintln!(
            "{} {}: the drive starts stopped, but {why}; started from the truth instead (--init auto)",
            seq.name,
            run.method.label()
        );
    }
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
    rinsw::eval::plot::plot_trajectories(path, &seq.name, &gt, &refs)
        .with_context(|| format!("plotting {}", path.display()))
}

fn main() {
    let cli = Cli::parse();
    // Streaming inference is a chain of tiny matrix products: one thread is ~6x faster per
    // step than two here. Training keeps rayon's default. Set before candle starts rayon.
    let training = matches!(
        cli.command,
        Command::Train(_) | Command::TrainCov(_) | Command::Loio(_)
    );
    if !training && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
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
            imu: vec![rinsw::nav::imu::ImuSample::new(0.0, yaw_rate, g)],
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
                Command::Replay(r) => r.run.weights,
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
