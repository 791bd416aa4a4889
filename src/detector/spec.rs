//! The detector factory: which detector feeds the filter ([`DetectorKind`]), with what it
//! needs ([`DetectorSpec`]), and the decision thresholds a run uses. The daemon, `replay` and
//! the tests build their detectors here, from the configuration or the command line.

use super::amvd::{ClassicalConfig, ClassicalDetector};
use super::lstm::{LstmDetector, Model, StreamWeights, DEFAULT_MODEL};
use super::oracle::OracleDetector;
use super::{Detector, DetectorKind, NoDetector, Thresholds};
use std::path::PathBuf;

/// The default detector model: [`DEFAULT_MODEL`] under the working directory if there is
/// one, else the copy built into the binary (both are what `Model::load` reads for this path).
pub fn default_model_path() -> PathBuf {
    PathBuf::from(DEFAULT_MODEL)
}

/// Why a detector could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// `oracle` without ground-truth labels (the daemon's live input has none).
    #[error("{0}: --detector oracle needs ground truth (gt.csv)")]
    NoTruthForOracle(String),
    #[error("detector: {0}")]
    Model(String),
}

/// The decision thresholds a run uses, decided here only. Highest first:
///
/// 1. `chosen`: `--thresholds` on the command line (`replay`, `eval`, `detector-eval`), or
///    `[detector] thresholds` in the configuration (the daemon, `rinsw run`);
/// 2. `model`: the model file's, for `lstm` (chosen when it was trained or set by
///    `rinsw model --thresholds`);
/// 3. `pipeline`: `[pipeline] thresholds`, the paper's 0.95 / 0.95 / 0.5 / 0.5 by default
///    (Sec. V-A), for the detectors without a model.
pub fn thresholds(
    chosen: Option<Thresholds>,
    model: Option<Thresholds>,
    pipeline: Thresholds,
) -> Thresholds {
    chosen.or(model).unwrap_or(pipeline)
}

/// A detector choice with what it needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSpec {
    pub kind: DetectorKind,
    /// Model file for `lstm`.
    pub model: PathBuf,
    /// Channels for `amvd`.
    pub amvd: ClassicalConfig,
    /// Overrides the thresholds (of the model for `lstm`, of the pipeline otherwise).
    pub thresholds: Option<Thresholds>,
    /// Storage of the `lstm` streaming weights.
    pub weights: StreamWeights,
    /// The covariance model of y_lat / y_up that goes with the flags ([`crate::covariance`]),
    /// used as `[pipeline.filter] covariances` says; `None`: the fixed N.
    pub covariances: Option<crate::covariance::CovModel>,
}

impl DetectorSpec {
    pub fn new(kind: DetectorKind) -> Self {
        Self {
            kind,
            model: default_model_path(),
            amvd: ClassicalConfig::amvd(100, 1e-3),
            thresholds: None,
            weights: StreamWeights::F32,
            covariances: None,
        }
    }

    /// Build the detector for one drive, and the thresholds the pipeline should use (see
    /// [`thresholds`]; `pipeline` is `[pipeline] thresholds`). `oracle` holds the drive's
    /// ground-truth labels for [`DetectorKind::Oracle`]; the offline side builds it from the
    /// drive's truth, the daemon has none.
    pub fn build(
        &self,
        oracle: Option<OracleDetector>,
        pipeline: Thresholds,
    ) -> Result<(Box<dyn Detector>, Thresholds), BuildError> {
        let (det, model): (Box<dyn Detector>, Option<Thresholds>) = match self.kind {
            DetectorKind::None => (Box::new(NoDetector), None),
            DetectorKind::Oracle => {
                let oracle =
                    oracle.ok_or_else(|| BuildError::NoTruthForOracle("live input".into()))?;
                (Box::new(oracle), None)
            }
            DetectorKind::Lstm => {
                let model =
                    Model::load(&self.model).map_err(|e| BuildError::Model(e.to_string()))?;
                let thr = model.net.cfg.thresholds;
                let det = LstmDetector::with_weights(model, self.weights)
                    .map_err(|e| BuildError::Model(e.to_string()))?;
                (Box::new(det), Some(thr))
            }
            DetectorKind::Amvd | DetectorKind::Classical => {
                let det = ClassicalDetector::new(self.amvd)
                    .map_err(|e| BuildError::Model(e.to_string()))?;
                (Box::new(det), None)
            }
        };
        Ok((det, thresholds(self.thresholds, model, pipeline)))
    }
}
