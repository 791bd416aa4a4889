//! The daemon's configuration: one TOML file, `RINSW_…` environment overrides, defaults for
//! everything (`config/rinsw.toml` documents every key and equals [`Config::default`]).
//!
//! Loading is layered with the `config` crate (file, then environment), but typed strictly
//! here: the `config` crate on its own turns `watchdog = 3.5` into `true` and
//! `output_every_n_samples = 1.6` into 2, and reports unknown keys without their full path. So
//! the merged tree is first checked against the known keys (the defaults, serialised) — unknown
//! keys are rejected with the nearest valid one suggested, wrong types named with their key and
//! where they came from (file and line, or environment variable) — then laid over the
//! defaults key by key (`[can.gyro.z] sign = -1` keeps that axis's signal names; a table that
//! switches variant, `[can.time] source = "receive"`, replaces the default one), deserialised,
//! and range-checked (`validate`). Every problem is reported at once, one per line.
//!
//! Environment overrides: `RINSW_<SECTION>__<KEY>`, with `__` (double underscore) between
//! levels and single underscores kept inside names: `RINSW_DAEMON__INPUT_INTERFACE=vcan1`,
//! `RINSW_PIPELINE__FILTER__PROCESS__GYRO=0.02`. Names are matched case-insensitively (the
//! environment is lowercased; every key here is lowercase, and keys in the file are
//! case-sensitive). Environment values are parsed as the key's type. A `RINSW_` variable
//! without `__` is not a config override (`RINSW_FONT` belongs to the plots) unless it starts
//! with a section name (`RINSW_DAEMON_INPUT_INTERFACE`): that is a typo, and is reported.

mod tree;
mod validate;

use crate::can::codec::config::{CodecConfig, NavEncoderConfig};
use crate::covariance::{self, CovModel, Covariances, LearnedNoise};
use crate::daemon::realtime::RealtimeConfig;
use crate::detector::amvd::ClassicalConfig;
use crate::detector::lstm::StreamWeights;
use crate::detector::spec::DetectorSpec;
use crate::detector::DetectorKind;
use crate::detector::Thresholds;
use crate::pipeline::{InitMode, Pipeline, PipelineConfig};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

/// Prefix of environment overrides.
pub const ENV_PREFIX: &str = "RINSW_";
/// Separator between nesting levels in an environment override.
pub const ENV_SEPARATOR: &str = "__";
/// The top-level sections; also how a mistyped `RINSW_DAEMON_…` override is recognised.
pub const SECTIONS: [&str; 6] = [
    "daemon",
    "detector",
    "pipeline",
    "can",
    "can_output",
    "logging",
];

/// The whole daemon configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub daemon: DaemonConfig,
    pub detector: DetectorSection,
    pub pipeline: PipelineConfig,
    /// Input mapping: DBC signals → IMU sample (axes, units, signs, time, counter).
    pub can: CodecConfig,
    /// Output encoding options.
    pub can_output: NavEncoderConfig,
    pub logging: LoggingConfig,
}

/// The shell around the pipeline: interfaces, output rate, state file, retries, watchdog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// SocketCAN interface the IMU frames arrive on.
    pub input_interface: String,
    /// SocketCAN interface the navigation frames are sent on (may be the input one).
    pub output_interface: String,
    /// DBC of the input (IMU) messages; unset: the built-in `dbc/rinsw.dbc`.
    pub input_dbc: Option<PathBuf>,
    /// DBC of the output (navigation) messages; unset: the built-in `dbc/rinsw.dbc`.
    pub output_dbc: Option<PathBuf>,
    /// One output per this many accepted IMU samples (1 = every sample).
    pub output_every_n_samples: u32,
    /// Warm-start state file (see `daemon::state`); under systemd's `StateDirectory=rinsw`.
    pub state_file: PathBuf,
    /// Seconds between two state-file writes while running (and once more at shutdown).
    pub state_period_s: f64,
    /// First retry delay after an interface is missing or down, ms; doubles per failure.
    pub retry_initial_ms: u64,
    /// Longest retry delay, ms.
    pub retry_max_ms: u64,
    /// Ping the systemd watchdog from the pipeline thread when systemd asks for it
    /// (`WatchdogSec=`); without systemd this does nothing either way.
    pub watchdog: bool,
    /// SCHED_FIFO, mlockall, CPU affinity of the hot path (`daemon::realtime`); all off.
    pub realtime: RealtimeConfig,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            // The product runs in a vehicle: a real bus. Tests on vcan override it
            // (RINSW_DAEMON__INPUT_INTERFACE=vcan0).
            input_interface: "can0".into(),
            output_interface: "can0".into(),
            input_dbc: None,
            output_dbc: None,
            output_every_n_samples: 1,
            state_file: PathBuf::from("/var/lib/rinsw/state.json"),
            state_period_s: 10.0,
            retry_initial_ms: 100,
            retry_max_ms: 5000,
            watchdog: true,
            realtime: RealtimeConfig::default(),
        }
    }
}

/// Which motion-profile detector runs, and its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorSection {
    /// `lstm`, `amvd` or `none` (`oracle` needs ground truth: offline only).
    #[serde(with = "detector_kind")]
    pub kind: DetectorKind,
    /// LSTM model file; unset: the shipped model (`detector::spec::default_model_path`).
    pub model: Option<PathBuf>,
    /// Covariance model file for `[pipeline.filter] covariances` learned / auto; unset: the
    /// shipped one (`covariance::DEFAULT_COV_MODEL`).
    pub covariance_model: Option<PathBuf>,
    /// Overrides the decision thresholds (of the model for `lstm`, of `pipeline.thresholds`
    /// otherwise; the precedence is `detector::spec::thresholds`); unset: no override.
    pub thresholds: Option<Thresholds>,
    /// Storage of the LSTM's streaming weights: `f32` (default) or `bf16` (half the memory
    /// traffic, for a model too large for the cache; each weight rounded to 8 significant
    /// bits).
    pub weights: StreamWeights,
    pub amvd: AmvdSection,
}

impl Default for DetectorSection {
    fn default() -> Self {
        Self {
            kind: DetectorKind::Lstm,
            model: None,
            covariance_model: None,
            thresholds: None,
            weights: StreamWeights::F32,
            amvd: AmvdSection::default(),
        }
    }
}

impl DetectorSection {
    /// The detector choice in the form `replay` and the daemon build detectors from.
    pub fn spec(&self) -> DetectorSpec {
        let mut spec = DetectorSpec::new(self.kind);
        if let Some(model) = &self.model {
            spec.model = model.clone();
        }
        spec.amvd = ClassicalConfig::amvd(self.amvd.window, self.amvd.gamma);
        spec.thresholds = self.thresholds;
        spec.weights = self.weights;
        spec
    }
}

impl Config {
    /// The pipeline the daemon runs, from `init`: the detector of `[detector]` with its
    /// thresholds, and the covariance model where `[pipeline.filter] covariances` asks for it.
    /// Offline checks of the daemon build theirs here too, so both run the same thing.
    pub fn pipeline(&self, init: InitMode) -> anyhow::Result<Pipeline> {
        let (detector, thresholds) = self.detector.spec().build(None, self.pipeline.thresholds)?;
        let pcfg = PipelineConfig {
            thresholds,
            ..self.pipeline
        };
        let mut p = Pipeline::new(pcfg, detector, init);
        if self.pipeline.filter.covariances != Covariances::Fixed {
            let path = covariance::model_path(self.detector.covariance_model.as_deref());
            let m = CovModel::load(&path)?;
            tracing::info!(
                model = %m.source,
                rates_hz = ?m.cfg.rates_hz,
                mode = %self.pipeline.filter.covariances,
                "learned covariances of y_lat / y_up (the fixed N while the IMU's rate is outside the model's)"
            );
            p = p.with_noise(Box::new(LearnedNoise::new(m)));
        }
        Ok(p)
    }
}

/// The AMVD baseline on z^VEL (Skog et al. 2010; see `detector::amvd`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AmvdSection {
    /// Window W, samples.
    pub window: usize,
    /// Threshold γ on the specific-force variance, (m/s²)².
    pub gamma: f64,
}

impl Default for AmvdSection {
    /// The paper's AMVD: W = 100, γ = 10⁻³.
    fn default() -> Self {
        Self {
            window: 100,
            gamma: 1e-3,
        }
    }
}

/// Logging.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// A `tracing` filter directive (`info`, `rinsw=debug,warn`).
    pub filter: String,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            filter: "info".into(),
        }
    }
}

/// `DetectorKind` by its word ([`crate::text::Named`]), the one the command line reads.
mod detector_kind {
    use crate::detector::DetectorKind;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(kind: &DetectorKind, s: S) -> Result<S::Ok, S::Error> {
        kind.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<DetectorKind, D::Error> {
        let name = String::deserialize(d)?;
        name.parse::<DetectorKind>()
            .map_err(|e| serde::de::Error::custom(format!("detector.kind: {e}")))
    }
}

/// Where a value came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// A line of the configuration file.
    File { path: String, line: usize },
    /// An environment variable.
    Env { var: String },
    /// Not set anywhere: the default (only cross-key checks can blame a default).
    Default,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::File { path, line } => write!(f, ", at {path}:{line}"),
            Origin::Env { var } => write!(f, ", from environment variable {var}"),
            Origin::Default => Ok(()),
        }
    }
}

/// What is wrong with one key.
#[derive(Debug, Clone, PartialEq)]
pub enum ProblemKind {
    /// Not a configuration key; `suggestion` is the nearest valid key, if one is close.
    UnknownKey { suggestion: Option<String> },
    /// The value has the wrong type.
    WrongType {
        expected: &'static str,
        found: String,
    },
    /// The value has the right type but is out of range or meaningless.
    Invalid(String),
}

/// One problem with one key.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted key path (`daemon.state_period_s`).
    pub key: String,
    pub kind: ProblemKind,
    pub origin: Origin,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.kind {
            ProblemKind::UnknownKey { suggestion } => {
                write!(f, "config: unknown key '{}'", self.key)?;
                match (suggestion, &self.origin) {
                    (Some(s), Origin::Env { .. }) => {
                        write!(f, " (did you mean '{s}', {}?)", env_var_for(s))?
                    }
                    (Some(s), _) if s.eq_ignore_ascii_case(&self.key) => {
                        write!(f, " (did you mean '{s}'? keys are case-sensitive)")?
                    }
                    (Some(s), _) => write!(f, " (did you mean '{s}'?)")?,
                    (None, _) => {}
                }
            }
            ProblemKind::WrongType { expected, found } => write!(
                f,
                "config: {}: expected {expected}, found {found}",
                self.key
            )?,
            ProblemKind::Invalid(msg) => write!(f, "config: {}: {msg}", self.key)?,
        }
        write!(f, "{}", self.origin)
    }
}

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("config: cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("config: {path}:{line}:{column}: {message}")]
    Syntax {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// Unknown keys, wrong types, bad values: all of them, one per line.
    #[error("{}", display_lines(.0))]
    Problems(Vec<Problem>),
    /// Anything else the `config` crate or the deserialiser reports.
    #[error("config: {0}")]
    Other(String),
}

impl ConfigError {
    /// The per-key problems (empty for the other kinds).
    pub fn problems(&self) -> &[Problem] {
        match self {
            ConfigError::Problems(p) => p,
            _ => &[],
        }
    }
}

fn display_lines(problems: &[Problem]) -> String {
    let lines: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
    lines.join("\n")
}

/// The environment variable that sets a dotted key.
pub fn env_var_for(key: &str) -> String {
    format!(
        "{ENV_PREFIX}{}",
        key.replace('.', ENV_SEPARATOR).to_ascii_uppercase()
    )
}

/// The configuration file's text, under the name errors show.
pub(crate) struct FileText {
    pub name: String,
    pub text: String,
}

impl Config {
    /// Defaults, then the file at `path` (if given; it must exist), then `RINSW_…`
    /// environment variables of this process.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        let env = std::env::vars_os()
            .filter_map(|(k, v)| Some((k.into_string().ok()?, v.into_string().ok()?)));
        Self::load_with_env(path, env)
    }

    /// As [`Config::load`], with the environment given (tests must not mutate the process's).
    pub fn load_with_env(
        path: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Self, ConfigError> {
        let file = match path {
            Some(p) => Some(FileText {
                name: p.display().to_string(),
                text: std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
                    path: p.to_path_buf(),
                    source,
                })?,
            }),
            None => None,
        };
        tree::build(file.as_ref(), overrides(env))
    }

    /// Defaults, then this TOML text; the environment is not read.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let file = FileText {
            name: "<string>".into(),
            text: text.into(),
        };
        tree::build(Some(&file), BTreeMap::new())
    }

    /// The configuration as TOML (unset optional keys left out): `from_toml_str` of it gives
    /// it back.
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Other(e.to_string()))
    }

    /// Every valid key, dotted (`daemon.input_interface`), sorted.
    pub fn keys() -> Vec<String> {
        tree::leaf_keys()
    }

    /// The defaults with every optional key set, so that serialising it lists every key.
    fn schema() -> Self {
        let mut c = Self::default();
        c.daemon.input_dbc = Some(PathBuf::from("input.dbc"));
        c.daemon.output_dbc = Some(PathBuf::from("output.dbc"));
        c.detector.model = Some(PathBuf::from("model.safetensors"));
        c.detector.thresholds = Some(Thresholds::default());
        c
    }
}

/// The environment variables that are config overrides (see the module doc), by name.
fn overrides(env: impl IntoIterator<Item = (String, String)>) -> BTreeMap<String, String> {
    env.into_iter()
        .filter(|(name, _)| {
            let lower = name.to_ascii_lowercase();
            let Some(rest) = lower.strip_prefix(&ENV_PREFIX.to_ascii_lowercase()) else {
                return false;
            };
            rest.contains(ENV_SEPARATOR)
                || SECTIONS
                    .iter()
                    .any(|s| rest.strip_prefix(s).is_some_and(|r| r.starts_with('_')))
        })
        .collect()
}

/// The dotted key an environment override sets.
fn env_key(var: &str) -> String {
    var.to_ascii_lowercase()[ENV_PREFIX.len()..].replace(ENV_SEPARATOR, ".")
}

/// Dotted key → environment variable, for the overrides given.
fn env_keys(env: &BTreeMap<String, String>) -> HashMap<String, String> {
    env.keys().map(|v| (env_key(v), v.clone())).collect()
}
