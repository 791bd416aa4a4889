//! The real drives of `../shared/data` for integration tests, or a printed reason to skip.

use std::path::{Path, PathBuf};

/// `../shared/data/<sub>` when `<sub>/<probe>` is a file there; else prints why the test
/// skips and returns `None`.
pub fn dir(sub: &str, probe: &str) -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if d.join(probe).is_file() {
        Some(d)
    } else {
        eprintln!("skip: {} is absent", d.join(probe).display());
        None
    }
}

/// One drive with the shipped detector under `--init auto`, and its Table I metrics.
#[allow(dead_code)] // not every test file that reads the shared data scores a run
pub fn run_lstm(
    seq: &rinsw::dataset::Sequence,
    cfg: &rinsw::pipeline::PipelineConfig,
) -> (rinsw::replay::Run, rinsw::eval::Metrics) {
    use rinsw::replay::{self, DetectorKind, DetectorSpec, InitChoice, Method};
    let r = replay::run(
        seq,
        Method::RinsW,
        &DetectorSpec::new(DetectorKind::Lstm),
        InitChoice::Auto,
        cfg,
        &mut |_, _| {},
    )
    .expect("run");
    let m = rinsw::eval::evaluate(&r.trajectory(), &seq.gt).expect("scored");
    (r, m)
}
