//! The gateway's pure core: CAN frames in → IMU samples → `Pipeline::step` → output frames.
//!
//! No socket, no clock, no thread: the daemon, `rinsw run --input-log`, and the tests all push
//! the same frames through this and get the same output frames, bit for bit. Everything a
//! frame can do wrong (wrong DLC, unknown ID, NaN, out of range, duplicates, time going back)
//! ends as a counted rejection in the assembler or the pipeline, never as a panic.

use crate::can::codec::assembler::{AssemblerCounters, ImuAssembler, Outcome};
use crate::can::codec::nav::{NavEncoder, NAV_FRAMES};
use crate::can::CanFrame;
use crate::nav::imu::ImuSample;
use crate::output::{Counters, NavOutput, Status};
use crate::pipeline::Pipeline;
use serde::Serialize;

/// What the gateway has seen, for status logs and the tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct GatewayCounters {
    pub frames_in: u64,
    pub samples: u64,
    /// Samples the pipeline refused (time, NaN, range): see `pipeline` for the split.
    pub samples_rejected: u64,
    /// Output cycles (each of ten frames).
    pub outputs: u64,
}

/// The result of one input frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Not a complete sample yet (or not an input message, or rejected: see the counters).
    Nothing,
    /// A sample went through the pipeline ([`Gateway::last_output`]); on output cycles the
    /// ten frames to send are in [`Gateway::frames`].
    Sample { send: bool },
    /// A sample the pipeline refused.
    Refused,
}

pub struct Gateway {
    assembler: ImuAssembler,
    pipeline: Pipeline,
    encoder: NavEncoder,
    /// Send outputs every n-th accepted sample.
    every_n: u64,
    counters: GatewayCounters,
    last: Option<NavOutput>,
    last_sample: Option<ImuSample>,
    frames: [CanFrame; NAV_FRAMES],
}

impl Gateway {
    pub fn new(
        assembler: ImuAssembler,
        pipeline: Pipeline,
        encoder: NavEncoder,
        every_n: u64,
    ) -> Self {
        let blank = CanFrame::blank();
        Self {
            assembler,
            pipeline,
            encoder,
            every_n: every_n.max(1),
            counters: GatewayCounters::default(),
            last: None,
            last_sample: None,
            frames: [blank; NAV_FRAMES],
        }
    }

    /// Push one received frame with its receive time (s).
    pub fn on_frame(&mut self, frame: &CanFrame, t_rx: f64) -> Step {
        self.counters.frames_in += 1;
        let Outcome::Sample(sample) = self.assembler.push(frame, t_rx) else {
            return Step::Nothing;
        };
        self.counters.samples += 1;
        self.last_sample = Some(sample);
        match self.pipeline.step(&sample) {
            Ok(output) => {
                self.last = Some(output);
                let send = self
                    .pipeline
                    .counters()
                    .accepted
                    .is_multiple_of(self.every_n);
                if send {
                    self.counters.outputs += 1;
                    let kind = self.pipeline.detector_kind();
                    self.frames = self.encoder.encode(&output, self.pipeline.counters(), kind);
                }
                Step::Sample { send }
            }
            Err(_) => {
                self.counters.samples_rejected += 1;
                Step::Refused
            }
        }
    }

    /// The frames of the last output cycle.
    pub fn frames(&self) -> &[CanFrame; NAV_FRAMES] {
        &self.frames
    }

    /// The last pipeline output.
    pub fn last_output(&self) -> Option<&NavOutput> {
        self.last.as_ref()
    }

    /// The last assembled sample.
    pub fn last_sample(&self) -> Option<&ImuSample> {
        self.last_sample.as_ref()
    }

    pub fn counters(&self) -> &GatewayCounters {
        &self.counters
    }

    pub fn assembler_counters(&self) -> &AssemblerCounters {
        self.assembler.counters()
    }

    pub fn pipeline_counters(&self) -> &Counters {
        self.pipeline.counters()
    }

    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// The last output, if the filter runs (for the state file).
    pub fn last_running(&self) -> Option<&NavOutput> {
        self.last.as_ref().filter(|o| o.status == Status::Running)
    }

    /// Input IDs to ask the kernel filter for: (id, extended).
    pub fn input_ids(&self) -> Vec<(u32, bool)> {
        self.assembler.input_ids().collect()
    }
}
