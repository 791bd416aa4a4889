//! Frame codecs between CAN and the pipeline, pure (no I/O, no clock, no allocation per frame).
//!
//! - [`assembler`]: input frames → `ImuSample`, per a [`config::CodecConfig`] that maps DBC
//!   signals to axes (unit scale, sign) so another IMU's DBC plugs in without recompiling. One
//!   sample is the set of input messages carrying the same group counter; messages may come in
//!   any order, go missing, repeat, or wrap their counters. Whatever cannot become a good sample
//!   is counted and never emitted. Input messages may be CAN FD (up to 64 bytes): the frame must
//!   carry the message's FD length; classical or FD framing itself is not checked.
//! - [`imu_encoder`]: the inverse, `ImuSample` → input frames (for `rinsw encode`, the demo,
//!   tests).
//! - [`nav`]: `NavOutput` → the output messages of `dbc/rinsw.dbc` and back, with alive
//!   counters and CRCs.

pub mod assembler;
pub mod config;
pub mod imu_encoder;
pub mod nav;

#[cfg(test)]
mod tests;
