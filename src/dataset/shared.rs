//! Where the tests find the shared datasets (`../shared/data` beside the repository), and what
//! they do without them: skip with a printed reason, or fail under `RINSW_DATA_REQUIRED=1`,
//! which `.ci/run` sets, so that a missing or moved data folder cannot turn every test on real
//! drives into a silent pass. (For tests: the path is this source tree's.)

use std::path::{Path, PathBuf};

/// The environment variable that makes absent shared data an error.
pub const REQUIRED_VAR: &str = "RINSW_DATA_REQUIRED";

/// `../shared/data/<sub>` when `<sub>/<probe>` exists there (`probe` may be empty: the folder
/// itself). Else prints why the caller skips and returns `None`, or panics with the reason
/// under `RINSW_DATA_REQUIRED=1`.
pub fn dir(sub: &str, probe: &str) -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    let p = d.join(probe);
    if p.exists() {
        return Some(d);
    }
    let why = format!("{} is absent", p.display());
    assert!(!required(), "{why} ({REQUIRED_VAR}=1)");
    eprintln!("skip: {why}");
    None
}

fn required() -> bool {
    std::env::var(REQUIRED_VAR).is_ok_and(|v| v == "1")
}
