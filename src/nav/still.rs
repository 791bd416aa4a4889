//! The self-calibrating static test: is the vehicle standing still, whatever its IMU?
//!
//! Initialisation must not depend on a learned detector (a network trained on one IMU never
//! flags a stop on another, and the filter never starts), and no threshold on a variance can
//! hold across IMUs: at rest KITTI's OXTS spreads 0.01 m/s², WID's idling Xsens DOT up to
//! 0.8 m/s², more than it does while driving. What holds for every IMU is that at rest the
//! signal has no slow part: every channel is a constant plus noise and engine vibration,
//! whatever their level. So the test compares, over a window of `window_s`, the spread of the
//! 0.1 s block means with what the noise measured *inside* the blocks would give them:
//!
//! R_c = var_b(m_{b,c}) / mean_b(s²_{b,c} / n_b)
//!
//! for each channel c of ω (3 axes), a (3 axes) and |a| (the gravity norm), with m_{b,c} and
//! s²_{b,c} the mean and the unbiased variance of the n_b samples of block b. For white noise
//! R ≈ 1 at any level; a slow motion (braking, a turn, a road's undulation) raises it, a
//! vibration faster than the blocks lowers it. The window is still when max_c log₁₀ R_c ≤ τ
//! and the mean |a| is within `gravity_band` of g. The noise reference is measured on the IMU
//! at hand, in the same window, so there is nothing to configure per IMU.
//!
//! Measured on every drive of `../shared/data` (models/README.md, "The static test"), with a
//! 1.5 s window and τ = 0.5: stop windows pass at 0.5 (KITTI's filtered INS, whose noise is
//! not white) to 1.0 (WID), windows of a moving car at 0.001 (KITTI), 0.02 (VN-100) and 0 (the
//! comma2k19 highway). WID's DOT is the exception: its vibration hides slow driving, and 17 %
//! of its moving windows pass, which is why the test initialises the filter but the learned
//! detector decides the stops after that.
//!
//! An IMU that low-pass filters its output (many CAN IMUs do, and KITTI's OXTS is a filtered
//! INS) breaks the premise: its noise is not white inside a 0.1 s block, the in-block spread
//! under-states what reaches the block means, and R of a stop reads 10^0.6–10^1.4 (KITTI
//! filtered to 10 or 4 Hz, and three of KITTI's own mid-drive stops). For such an IMU the test
//! asks the block means themselves whether they are noise: at rest they are uncorrelated from
//! block to block, so their variance is half their mean squared successive difference
//! (von Neumann's ratio W = var_b(m) / (½ mean_b (m_{b+1} − m_b)²) ≈ 1), where any slow motion
//! makes neighbouring blocks alike and W ≫ 1. A window is also still when max_c log₁₀ W_c ≤
//! `white_log_ratio` (0.05, every channel at once) and max_c log₁₀ R_c ≤ `coloured_log_ratio`
//! (1.5). W over 15 blocks is noisy, so a long stop passes in some window, a short one may
//! not: simulated 20 s stops filtered at 10 Hz pass in 15–17 of 20, 10 s stops in 9 of 20,
//! and a filter below 5 Hz, which makes neighbouring block means alike, in 1–2 of 20. W alone
//! would pass a smooth cruise whose road noise is white at 10 Hz (comma2k19's highway: its
//! closest window has W = 10^0.11); R bounds how much more than its own noise it may move.
//!
//! Blocks are defined in seconds (0.1 s) so the test reads the same at 40, 100 or 120 Hz; a
//! quantised signal (a CAN frame's 0.0625 °/s step) is floored at its quantisation noise q²/12,
//! q being the smallest step the channel has shown, so a reading that sits on one step is
//! still, not infinitely noisy.

use super::imu::ImuSample;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Nominal block length, s: the 10 Hz of the learned detector's recurrent steps.
pub const BLOCK_S: f64 = 0.1;

/// Channels of a block: ωx, ωy, ωz, ax, ay, az, |a|.
pub const CHANNELS: usize = 7;

/// Largest sample interval inside one block or window, s; a longer one starts afresh.
pub const MAX_GAP_S: f64 = 0.5;

/// Longest window, in blocks (60 s).
pub const MAX_WINDOW_BLOCKS: usize = 600;

/// Statistics of one block of samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Block {
    /// Samples in the block (≥ 2).
    pub n: u32,
    /// Time of the first sample, and the end of the time the block covers (last sample plus
    /// one interval), s.
    pub t_start: f64,
    pub t_end: f64,
    /// Per channel (ωx ωy ωz ax ay az |a|): mean and unbiased variance, floored at the
    /// channel's quantisation noise.
    pub mean: [f64; CHANNELS],
    pub var: [f64; CHANNELS],
    /// The block follows a discontinuity (first block, a gap, time going backwards): windows
    /// over several blocks restart here.
    pub fresh: bool,
}

impl Block {
    /// Mean angular rate, rad/s.
    pub fn gyro(&self) -> Vector3<f64> {
        Vector3::new(self.mean[0], self.mean[1], self.mean[2])
    }

    /// Mean specific force, m/s².
    pub fn acc(&self) -> Vector3<f64> {
        Vector3::new(self.mean[3], self.mean[4], self.mean[5])
    }
}

/// Channel values of a sample.
fn channels(s: &ImuSample) -> [f64; CHANNELS] {
    [
        s.gyro.x,
        s.gyro.y,
        s.gyro.z,
        s.acc.x,
        s.acc.y,
        s.acc.z,
        s.acc.norm(),
    ]
}

/// Cuts the sample stream into blocks of [`BLOCK_S`] (by time, so at any rate), with running
/// sums shifted by the block's first sample (no cancellation on |a| ≈ 9.8 with a 10⁻⁴
/// variance). A block closes at the sample whose interval would carry it past `BLOCK_S`:
/// 10 samples at 100 Hz, 4 at 40 Hz, 12 at 120 Hz. Allocation-free.
#[derive(Debug, Clone)]
pub struct BlockSplitter {
    n: u32,
    t_start: f64,
    t_prev: Option<f64>,
    dt_prev: f64,
    shift: [f64; CHANNELS],
    sum: [f64; CHANNELS],
    sum2: [f64; CHANNELS],
    prev: [f64; CHANNELS],
    /// Smallest non-zero step seen per channel (the quantum of a quantised signal).
    quantum: [f64; CHANNELS],
    fresh: bool,
}

impl Default for BlockSplitter {
    fn default() -> Self {
        Self::new()
    }
}

impl BlockSplitter {
    pub fn new() -> Self {
        Self {
            n: 0,
            t_start: 0.0,
            t_prev: None,
            dt_prev: 0.0,
            shift: [0.0; CHANNELS],
            sum: [0.0; CHANNELS],
            sum2: [0.0; CHANNELS],
            prev: [0.0; CHANNELS],
            quantum: [f64::INFINITY; CHANNELS],
            fresh: true,
        }
    }

    /// Forget everything (a new drive).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Add a sample; returns the block it completes. A sample interval that is not positive
    /// or exceeds [`MAX_GAP_S`] drops the partial block and marks the next one fresh.
    pub fn push(&mut self, s: &ImuSample) -> Option<Block> {
        if !s.is_finite() {
            return None;
        }
        let x = channels(s);
        if let Some(tp) = self.t_prev {
            let dt = s.t - tp;
            if !(dt > 0.0 && dt <= MAX_GAP_S) {
                self.n = 0;
                self.fresh = true;
                self.t_prev = None;
            } else {
                self.dt_prev = dt;
                for ((q, xk), pk) in self.quantum.iter_mut().zip(x).zip(self.prev) {
                    let step = (xk - pk).abs();
                    if step > 0.0 && step < *q {
                        *q = step;
                    }
                }
            }
        }
        self.prev = x;
        if self.n == 0 {
            self.t_start = s.t;
            self.shift = x;
            self.sum = [0.0; CHANNELS];
            self.sum2 = [0.0; CHANNELS];
        }
        for (k, xk) in x.iter().enumerate() {
            let d = xk - self.shift[k];
            self.sum[k] += d;
            self.sum2[k] += d * d;
        }
        self.n += 1;
        self.t_prev = Some(s.t);
        if self.n < 2 || (s.t - self.t_start) + 1.5 * self.dt_prev < BLOCK_S {
            return None;
        }
        let n = f64::from(self.n);
        let mut block = Block {
            n: self.n,
            t_start: self.t_start,
            t_end: s.t + self.dt_prev,
            fresh: self.fresh,
            ..Block::default()
        };
        for k in 0..CHANNELS {
            let m = self.sum[k] / n;
            let var = ((self.sum2[k] - n * m * m) / (n - 1.0)).max(0.0);
            let q = self.quantum[k];
            let floor = if q.is_finite() { q * q / 12.0 } else { 0.0 };
            block.mean[k] = self.shift[k] + m;
            block.var[k] = var.max(floor);
        }
        self.fresh = false;
        self.n = 0;
        Some(block)
    }
}

/// Settings of the static test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StillConfig {
    /// Largest log₁₀ of the slow-to-noise ratio R on any channel (see the module doc).
    pub max_log_ratio: f64,
    /// The mean |a| must be within this fraction of g (an accelerometer that reads nothing
    /// is flat too). IMUs read 0.98–1.04 g at rest uncalibrated (WID, VN-100).
    pub gravity_band: f64,
    /// For an IMU whose noise is not white inside a block (one that low-pass filters its
    /// output, or a filtered INS like KITTI's OXTS): the largest log₁₀ R still accepted when
    /// the block means themselves look like white noise (`white_log_ratio`).
    pub coloured_log_ratio: f64,
    /// Largest log₁₀ of the block means' von Neumann ratio W on any channel, for
    /// `coloured_log_ratio` to apply (see the module doc).
    pub white_log_ratio: f64,
}

impl Default for StillConfig {
    fn default() -> Self {
        Self {
            max_log_ratio: 0.5,
            gravity_band: 0.1,
            coloured_log_ratio: 1.5,
            white_log_ratio: 0.05,
        }
    }
}

/// A window the test found still: what it tells about the IMU at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillWindow {
    pub t_start: f64,
    pub t_end: f64,
    pub samples: usize,
    /// Mean specific force and angular rate over the window (gravity, gyro bias).
    pub mean_acc: Vector3<f64>,
    pub mean_gyro: Vector3<f64>,
    /// Noise of each channel at rest: the root of the mean within-block variance.
    pub spread: [f64; CHANNELS],
    /// Spread of the 0.1 s block means of each channel over the window (what is left of the
    /// noise and vibration at 1–5 Hz).
    pub slow: [f64; CHANNELS],
    /// max_c log₁₀ R_c of the window.
    pub log_ratio: f64,
    /// max_c log₁₀ W_c of the window (the block means' von Neumann ratio).
    pub log_white: f64,
    /// The window passed on R alone (≤ `max_log_ratio`): its noise is white inside the
    /// blocks, and its spreads mean what the learned detector's at-rest reference was
    /// trained on. A window of a coloured IMU (passed through `coloured_log_ratio`) is a stop
    /// to initialise on, but not a reference.
    pub white: bool,
}

impl StillWindow {
    pub fn duration_s(&self) -> f64 {
        self.t_end - self.t_start
    }
}

/// The vehicle's at-rest signature: how this IMU reads while the vehicle stands still with
/// its engine running. Kept from the stop the filter initialised on, refreshed at confident
/// stops, saved in the state file; the learned detector reads its inputs relative to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestSignature {
    /// Sample time of the end of the stop it was measured on, s.
    pub t: f64,
    /// Length of that stop window, s.
    pub duration_s: f64,
    /// Mean angular rate at rest (the gyro bias), rad/s.
    pub gyro_mean: [f64; 3],
    /// Mean specific force at rest (gravity in the IMU frame), m/s².
    pub acc_mean: [f64; 3],
    /// Noise at rest within 0.1 s blocks, per channel ωx ωy ωz (rad/s), ax ay az, |a| (m/s²).
    pub spread: [f64; CHANNELS],
    /// Spread of the 0.1 s block means at rest, per channel (same units).
    pub slow: [f64; CHANNELS],
    /// log₁₀ R of the stop window (how white the IMU's noise is at rest).
    pub log_ratio: f64,
}

impl RestSignature {
    pub fn from_window(w: &StillWindow) -> Self {
        Self {
            t: w.t_end,
            duration_s: w.duration_s(),
            gyro_mean: w.mean_gyro.into(),
            acc_mean: w.mean_acc.into(),
            spread: w.spread,
            slow: w.slow,
            log_ratio: w.log_ratio,
        }
    }

    /// Root of the summed variance of the three gyro axes at rest, rad/s.
    pub fn gyro_spread(&self) -> f64 {
        trace_spread(&self.spread[..3])
    }

    /// Root of the summed variance of the three accelerometer axes at rest, m/s².
    pub fn acc_spread(&self) -> f64 {
        trace_spread(&self.spread[3..6])
    }

    /// Root of the summed variance of the gyro block means at rest, rad/s.
    pub fn gyro_slow(&self) -> f64 {
        trace_spread(&self.slow[..3])
    }

    /// Root of the summed variance of the accelerometer block means at rest, m/s².
    pub fn acc_slow(&self) -> f64 {
        trace_spread(&self.slow[3..6])
    }

    /// What makes it unusable: a non-finite or negative number.
    pub fn check(&self) -> Result<(), String> {
        let all = [self.t, self.duration_s, self.log_ratio]
            .into_iter()
            .chain(self.gyro_mean)
            .chain(self.acc_mean);
        if all.clone().any(|x| !x.is_finite()) {
            return Err("rest signature: non-finite value".into());
        }
        if self
            .spread
            .iter()
            .chain(&self.slow)
            .any(|s| !(s.is_finite() && *s >= 0.0))
        {
            return Err("rest signature: a spread is negative or not finite".into());
        }
        Ok(())
    }
}

/// Blocks, then the static test on them: what the pipeline runs on every sample.
#[derive(Debug, Clone)]
pub struct StopFinder {
    splitter: BlockSplitter,
    test: StillnessTest,
}

impl StopFinder {
    pub fn new(cfg: StillConfig, window_s: f64) -> Self {
        Self {
            splitter: BlockSplitter::new(),
            test: StillnessTest::new(cfg, window_s),
        }
    }

    /// Start afresh (a gap, a new drive); the quantisation steps learnt are kept.
    pub fn restart(&mut self) {
        self.test.reset();
        let quantum = self.splitter.quantum;
        self.splitter.reset();
        self.splitter.quantum = quantum;
    }

    /// Add a sample; returns the still window it completes, if any.
    pub fn push(&mut self, s: &ImuSample) -> Option<StillWindow> {
        let b = self.splitter.push(s)?;
        self.test.push(&b)
    }

    /// The test's statistic on the last full window (+∞ before the first).
    pub fn last_log_ratio(&self) -> f64 {
        self.test.last_log_ratio()
    }

    /// Full windows judged so far.
    pub fn judged(&self) -> u64 {
        self.test.judged()
    }
}

fn trace_spread(s: &[f64]) -> f64 {
    s.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The static test over a sliding window of blocks (a ring allocated once).
#[derive(Debug, Clone)]
pub struct StillnessTest {
    cfg: StillConfig,
    blocks: usize,
    ring: Vec<Block>,
    next: usize,
    len: usize,
    last_log_ratio: f64,
    judged: u64,
}

impl StillnessTest {
    /// A test over windows of `window_s` (rounded to whole blocks, at least 3).
    pub fn new(cfg: StillConfig, window_s: f64) -> Self {
        let blocks = ((window_s / BLOCK_S).round() as usize).clamp(3, MAX_WINDOW_BLOCKS);
        Self {
            cfg,
            blocks,
            ring: vec![Block::default(); blocks],
            next: 0,
            len: 0,
            last_log_ratio: f64::INFINITY,
            judged: 0,
        }
    }

    /// Full windows judged so far.
    pub fn judged(&self) -> u64 {
        self.judged
    }

    pub fn reset(&mut self) {
        self.len = 0;
        self.next = 0;
        self.last_log_ratio = f64::INFINITY;
    }

    /// Blocks per window.
    pub fn window_blocks(&self) -> usize {
        self.blocks
    }

    /// log₁₀ R of the last full window (+∞ before the first).
    pub fn last_log_ratio(&self) -> f64 {
        self.last_log_ratio
    }

    /// Add a block; returns the window ending with it when that window is still.
    pub fn push(&mut self, b: &Block) -> Option<StillWindow> {
        if b.fresh {
            self.reset();
        }
        self.ring[self.next] = *b;
        self.next = (self.next + 1) % self.blocks;
        self.len = (self.len + 1).min(self.blocks);
        if self.len < self.blocks {
            return None;
        }
        let k = self.blocks as f64;
        let mut mean = [0.0; CHANNELS];
        let mut noise = [0.0; CHANNELS];
        let mut var = [0.0; CHANNELS];
        let mut weighted = [0.0; CHANNELS];
        let mut samples = 0usize;
        let mut t_start = f64::INFINITY;
        for blk in &self.ring {
            samples += blk.n as usize;
            t_start = t_start.min(blk.t_start);
            for c in 0..CHANNELS {
                mean[c] += blk.mean[c] / k;
                noise[c] += blk.var[c] / f64::from(blk.n) / k;
                var[c] += blk.var[c] / k;
                weighted[c] += blk.mean[c] * f64::from(blk.n);
            }
        }
        let mut log_ratio = f64::NEG_INFINITY;
        let mut log_white = f64::NEG_INFINITY;
        let mut slow_var = [0.0; CHANNELS];
        for c in 0..CHANNELS {
            // Deviations from one block's mean: identical blocks give exactly 0.
            let origin = self.ring[0].mean[c];
            let d_mean = self.ring.iter().map(|b| b.mean[c] - origin).sum::<f64>() / k;
            let slow = self
                .ring
                .iter()
                .map(|b| (b.mean[c] - origin - d_mean).powi(2))
                .sum::<f64>()
                / (k - 1.0);
            // Successive differences, oldest block first (the ring starts at `next`).
            let step = (1..self.blocks)
                .map(|i| {
                    let later = self.ring[(self.next + i) % self.blocks].mean[c];
                    let earlier = self.ring[(self.next + i - 1) % self.blocks].mean[c];
                    (later - earlier).powi(2)
                })
                .sum::<f64>()
                / (2.0 * (k - 1.0));
            // A floor far below any IMU's noise (1e-9 relative): an exactly constant channel
            // reads R = W = 1, still.
            let eps = (1e-9 * (1.0 + mean[c].abs())).powi(2);
            let r = (slow + eps) / (noise[c] + eps);
            log_ratio = log_ratio.max(r.log10());
            log_white = log_white.max(((slow + eps) / (step + eps)).log10());
            slow_var[c] = slow;
        }
        self.last_log_ratio = log_ratio;
        self.judged += 1;
        let n = samples as f64;
        let mean_acc = Vector3::new(weighted[3], weighted[4], weighted[5]) / n;
        let mean_gyro = Vector3::new(weighted[0], weighted[1], weighted[2]) / n;
        let g = super::imu::GRAVITY.norm();
        let gravity_ok = (weighted[6] / n - g).abs() <= self.cfg.gravity_band * g;
        let white = log_ratio <= self.cfg.max_log_ratio;
        let coloured =
            log_white <= self.cfg.white_log_ratio && log_ratio <= self.cfg.coloured_log_ratio;
        ((white || coloured) && gravity_ok).then(|| StillWindow {
            t_start,
            t_end: b.t_end,
            samples,
            mean_acc,
            mean_gyro,
            spread: var.map(f64::sqrt),
            slow: slow_var.map(f64::sqrt),
            log_ratio,
            log_white,
            white,
        })
    }
}

#[cfg(test)]
mod tests;
