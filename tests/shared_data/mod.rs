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
