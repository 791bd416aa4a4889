//! Which inputs a detector model reads, and the streaming front end that makes them: the raw
//! block statistics of [`super::features`] or the IMU-independent ones of [`super::invariant`].

use super::features::{BlockAccumulator, Features};
use super::invariant::InvariantFrontEnd;
use crate::nav::imu::ImuSample;
use crate::nav::still::RestSignature;

/// Which inputs a model reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// The six raw channels' block means and spreads (+ trailing spread): one IMU's numbers.
    #[default]
    Raw,
    /// Ratios and physical quantities that hold across IMUs ([`super::invariant`]).
    Invariant,
}

crate::named!(InputKind, "inputs", [Raw => "raw", Invariant => "invariant"]);

impl InputKind {
    pub fn is_raw(&self) -> bool {
        *self == InputKind::Raw
    }
}

/// The streaming front end of a model: samples in, features per recurrent step out.
#[derive(Debug, Clone)]
pub enum FrontEnd {
    Raw(BlockAccumulator),
    Invariant(Box<InvariantFrontEnd>),
}

impl FrontEnd {
    pub fn new(kind: InputKind, subsample: usize, spread_blocks: usize) -> Self {
        match kind {
            InputKind::Raw => Self::Raw(BlockAccumulator::new(subsample, spread_blocks)),
            InputKind::Invariant => Self::Invariant(Box::default()),
        }
    }

    pub fn push(&mut self, s: &ImuSample) -> Option<Features> {
        match self {
            Self::Raw(a) => a.push(s),
            Self::Invariant(f) => f.push(s),
        }
    }

    /// Forget the recent samples; the at-rest reference is kept.
    pub fn reset(&mut self) {
        match self {
            Self::Raw(a) => a.reset(),
            Self::Invariant(f) => f.reset(),
        }
    }

    pub fn set_reference(&mut self, r: &RestSignature) {
        if let Self::Invariant(f) = self {
            f.set_reference(r);
        }
    }
}

/// Run `fe` over `imu`, giving it each reference of `references` (sample index, signature)
/// right after that sample, as the pipeline does (the detector steps on a sample before the
/// static test of that sample may set a reference). Returns the features and the index of the
/// last sample of each block.
pub fn run_front_end(
    fe: &mut FrontEnd,
    imu: &[ImuSample],
    references: &[(usize, RestSignature)],
) -> (Vec<Features>, Vec<usize>) {
    let mut feats = Vec::with_capacity(imu.len() / 4 + 1);
    let mut ends = Vec::with_capacity(feats.capacity());
    let mut next_ref = references.iter().peekable();
    for (i, s) in imu.iter().enumerate() {
        if let Some(f) = fe.push(s) {
            feats.push(f);
            ends.push(i);
        }
        while let Some((_, r)) = next_ref.next_if(|(k, _)| *k <= i) {
            fe.set_reference(r);
        }
    }
    (feats, ends)
}

/// Raw features of a whole sequence, and the index of the last sample of each block.
pub fn sequence_features(
    imu: &[ImuSample],
    subsample: usize,
    spread_blocks: usize,
) -> (Vec<Features>, Vec<usize>) {
    let mut fe = FrontEnd::new(InputKind::Raw, subsample, spread_blocks);
    run_front_end(&mut fe, imu, &[])
}
