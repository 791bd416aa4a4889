//! IMU samples → input frames: the [`ImuEncoder`] is the inverse of the
//! [`ImuAssembler`](super::assembler::ImuAssembler) for the same configuration, for
//! `rinsw encode`, the demo and the tests.

use super::assembler::{Channel, Inputs, Part, TimeChannel};
use super::config::{CodecConfig, CodecError};
use crate::can::dbc::{Database, EncodeError, Raw, Saturation};
use crate::can::log::{Iface, LogRecord};
use crate::can::{CanFrame, FdFlags, MAX_PAYLOAD};
use crate::nav::imu::ImuSample;

/// Frames of one IMU sample (one per input message).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSet {
    frames: [CanFrame; 8],
    n: usize,
}

impl FrameSet {
    pub fn frames(&self) -> &[CanFrame] {
        &self.frames[..self.n]
    }
}

/// IMU samples → input frames, the inverse of [`ImuAssembler`] for the same configuration.
#[derive(Debug, Clone)]
pub struct ImuEncoder {
    parts: Vec<Part>,
    channels: Vec<Channel>,
    time: Option<TimeChannel>,
    /// Sending order of the parts: the time message first.
    order: Vec<usize>,
    counter: u64,
    modulus: Option<u64>,
}

impl ImuEncoder {
    pub fn new(db: &Database, cfg: &CodecConfig) -> Result<Self, CodecError> {
        let a = Inputs::new(db, cfg)?;
        let mut order: Vec<usize> = (0..a.parts.len()).collect();
        if let Some(tc) = &a.time {
            order.sort_by_key(|k| *k != tc.part);
        }
        Ok(Self {
            order,
            parts: a.parts,
            channels: a.channels,
            time: a.time,
            counter: 0,
            modulus: a.modulus,
        })
    }

    /// Group counter of the next sample (it starts at 0 and wraps at the counter's size).
    pub fn set_counter(&mut self, counter: u64) {
        self.counter = counter;
    }

    /// The frames of one sample, in DBC order (time message first when it has its own).
    /// Values saturate to what the signals hold; NaN is an error.
    pub fn encode(&mut self, s: &ImuSample) -> Result<FrameSet, EncodeError> {
        let mut set = FrameSet {
            frames: [CanFrame::blank(); 8],
            n: self.parts.len(),
        };
        let values = [s.gyro.x, s.gyro.y, s.gyro.z, s.acc.x, s.acc.y, s.acc.z];
        for (slot, &k) in self.order.iter().enumerate() {
            let p = &self.parts[k];
            let mut data = [0u8; MAX_PAYLOAD];
            let payload = &mut data[..p.size];
            if let (Some(c), Some(m)) = (&p.counter, self.modulus) {
                c.encode_raw(payload, Raw::Unsigned(self.counter % m))?;
            }
            for (ci, ch) in self.channels.iter().enumerate() {
                if ch.part == k {
                    ch.sig
                        .encode(payload, values[ci] / ch.gain, Saturation::Raw)?;
                }
            }
            if let Some(tc) = &self.time {
                if tc.part == k {
                    let dev = s.t / tc.scale;
                    match tc.modulus {
                        Some(m) => {
                            if !dev.is_finite() || tc.sig.factor == 0.0 {
                                return Err(EncodeError::NonFinite);
                            }
                            let ticks = ((dev - tc.sig.offset) / tc.sig.factor).round();
                            let r = (ticks.max(0.0) as u128 % m as u128) as u64;
                            tc.sig.encode_raw(payload, Raw::Unsigned(r))?;
                        }
                        None => {
                            tc.sig.encode(payload, dev, Saturation::Raw)?;
                        }
                    }
                }
            }
            set.frames[slot] = CanFrame {
                id: p.id,
                extended: p.extended,
                data,
                len: p.frame_len as u8,
                // Bit rate switch on, as FD buses run their data phase faster.
                fd: p.fd.then_some(FdFlags {
                    brs: true,
                    esi: false,
                }),
            };
        }
        self.counter = self.counter.wrapping_add(1);
        Ok(set)
    }

    /// Samples as the input frames of a `candump -L` log, one record per frame stamped with the
    /// sample time: what `rinsw encode` writes and the demo replays.
    pub fn log_records(
        &mut self,
        imu: &[ImuSample],
        iface: Iface,
    ) -> Result<Vec<LogRecord>, EncodeError> {
        let mut out = Vec::with_capacity(imu.len() * self.parts.len());
        for s in imu {
            let t_us = (s.t * 1e6).round().max(0.0) as u64;
            for f in self.encode(s)?.frames() {
                out.push(LogRecord {
                    t_us,
                    iface,
                    frame: *f,
                });
            }
        }
        Ok(out)
    }
}
