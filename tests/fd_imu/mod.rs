//! The CAN FD IMU example of the repository (`dbc/examples/fd_imu.dbc`,
//! `config/examples/fd_imu.toml`: one 32-byte FD message per sample) for the integration tests.

use std::path::Path;

/// `dbc/examples/fd_imu.dbc`.
pub const DBC: &str = include_str!("../../dbc/examples/fd_imu.dbc");

/// `config/examples/fd_imu.toml` with its DBC at `dbc` and its state file at `state`, so a
/// test runs it from any directory and keeps its files in its own scratch folder.
pub fn config(dbc: &Path, state: &Path) -> String {
    let example = include_str!("../../config/examples/fd_imu.toml");
    let mut out = String::with_capacity(example.len() + 128);
    for line in example.lines() {
        if line.starts_with("input_dbc = ") {
            out.push_str(&format!("input_dbc = {:?}", dbc.display().to_string()));
        } else if line.starts_with("state_file = ") {
            out.push_str(&format!("state_file = {:?}", state.display().to_string()));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}
