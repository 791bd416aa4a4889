//! The real drives of `../shared/data` for integration tests, or a printed reason to skip.

use std::path::PathBuf;

/// `../shared/data/<sub>` when `<sub>/<probe>` is there; else prints why the test skips and
/// returns `None` (fails under `RINSW_DATA_REQUIRED=1`): [`rinsw::dataset::shared::dir`].
pub fn dir(sub: &str, probe: &str) -> Option<PathBuf> {
    rinsw::dataset::shared::dir(sub, probe)
}

/// One drive with the shipped detector under `--init auto`, and its Table I metrics.
#[allow(dead_code)] // not every test file that reads the shared data scores a run
pub fn run_lstm(
    seq: &rinsw::dataset::Sequence,
    cfg: &rinsw::pipeline::PipelineConfig,
) -> (rinsw::replay::Run, rinsw::eval::Metrics) {
    use rinsw::detector::spec::DetectorSpec;
    use rinsw::detector::DetectorKind;
    use rinsw::replay::{self, InitChoice, Method};
    let r = replay::run(
        seq,
        Method::RinsW,
        &DetectorSpec::new(DetectorKind::Lstm),
        InitChoice::Auto,
        cfg,
        &mut |_, _| {},
    )
    .expect("run");
    let m = rinsw::eval::evaluate(&r.trajectory(), &seq.gt, rinsw::eval::TRelFrame::Vehicle)
        .expect("scored");
    (r, m)
}
