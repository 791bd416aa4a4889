//! An IMU on a CAN FD bus, for the integration tests: one 32-byte FD message per sample (time,
//! six f32 values, a counter), declared FD by `VFrameFormat`, and the `[can]` mapping for it.

use std::path::Path;

/// `dbc/examples/fd_imu.dbc`.
pub const DBC: &str = include_str!("../../dbc/examples/fd_imu.dbc");

/// The configuration that maps `fd_imu.dbc` (written at `dbc`) to the IMU axes.
pub fn config(dbc: &Path) -> String {
    let mut c = format!(
        "[daemon]\ninput_dbc = {:?}\n\n[can]\ncounter = \"Counter\"\n\n[can.time]\nsource = \"signal\"\nmessage = \"FdImu\"\nsignal = \"Time\"\nscale = 1.0\n",
        dbc.display().to_string()
    );
    for (sensor, axis, signal) in [
        ("gyro", "x", "GyroX"),
        ("gyro", "y", "GyroY"),
        ("gyro", "z", "GyroZ"),
        ("acc", "x", "AccX"),
        ("acc", "y", "AccY"),
        ("acc", "z", "AccZ"),
    ] {
        c.push_str(&format!(
            "\n[can.{sensor}.{axis}]\nmessage = \"FdImu\"\nsignal = \"{signal}\"\nscale = 1.0\nsign = 1\n"
        ));
    }
    c
}
