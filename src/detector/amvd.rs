//! Classical stationarity detectors (Skog et al. 2010, "Zero-velocity detection — an algorithm
//! evaluation"): the baseline the paper's LSTM is compared with (Sec. VI-D, Table II).
//!
//! Over a window Ω of W samples:
//! - AMVD, acceleration moving variance: T = 1/(σ_a² W) Σ_{k∈Ω} ‖a_k − ā_Ω‖²;
//! - ARE, angular-rate energy: T = 1/(σ_ω² W) Σ_{k∈Ω} ‖ω_k‖².
//!
//! A profile is detected when T < γ. Only γσ² matters, so σ defaults to 1: T is then a variance
//! in (m/s²)² or a mean square rate in (rad/s)², and γ reads directly (the paper's AMVD:
//! W = 100, γ = 10⁻³).
//!
//! Skog's detectors are zero-velocity detectors; the paper only runs the AMVD, on z^VEL. To give
//! every profile of a Table II a classical column, a [`ClassicalDetector`] holds one
//! (statistic, W, γ) channel per profile: AMVD for z^VEL, ARE for z^ANG (z^ANG is by definition
//! a bound on |ω|, eq:z_ang, so the ARE is its natural test; it sees the raw gyro, bias included,
//! as in Skog). z^LAT and z^UP have no classical detector: their channels run the AMVD
//! statistic with W, γ grid-searched against those labels (`detector::grid`), a reference point only (a moving
//! variance cannot see a lateral velocity; it mostly learns "slow or stopped").
//!
//! Two forms of the statistic:
//! - streaming ([`ClassicalDetector`], a [`Detector`]): trailing window of the last W samples,
//!   causal, what the daemon can run. A ring buffer allocated at construction, running sums,
//!   O(1) per step, no allocation;
//! - batch ([`moving_statistic`]): trailing or centred windows over a whole sequence, O(n)
//!   with sliding sums (prefix sums would carry the rounding of sums over the whole sequence
//!   into the 10⁻⁴ variances of a quiet IMU). The centred window is Skog's (non-causal) and
//!   the one `detector::grid` tunes: the paper's "ideal AMVD" has W and γ chosen on the
//!   evaluated data itself.
//!
//! The score is the decision itself, 1.0 when T < γ and 0.0 otherwise, so any threshold in
//! (0, 1] (the default 0.95 and 0.5 included) reproduces it. A smooth score such as exp(−T/γ)
//! would make γ and the pipeline threshold two knobs for one decision, and no threshold but
//! e^−1 would mean what the grid search tuned.
//!
//! Until a window holds W samples (after a reset or a gap) T = +∞: nothing is detected, because
//! a false alarm corrupts the filter and a miss only costs dead reckoning (paper Sec. IV-A).
//! A sample interval above `max_gap_s` (or time going backwards) restarts the window: KITTI
//! drops up to 1.7 s, and a window across such a gap would mix two unrelated motions.

use super::DetectorKind;
use super::{Detector, Profile, Scores};
use crate::nav::imu::ImuSample;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;
/// Default largest sample interval inside one window, s.
pub const DEFAULT_MAX_GAP_S: f64 = 0.5;

/// Which test statistic a channel computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Statistic {
    /// AMVD: moving variance of the specific force (σ = σ_a).
    AccVariance,
    /// ARE: mean square angular rate (σ = σ_ω).
    GyroEnergy,
}

impl Statistic {
    /// The classical statistic for a profile: ARE for z^ANG, AMVD for the others.
    pub fn for_profile(profile: Profile) -> Self {
        match profile {
            Profile::Ang => Statistic::GyroEnergy,
            Profile::Vel | Profile::Lat | Profile::Up => Statistic::AccVariance,
        }
    }

    /// "AMVD" or "ARE".
    pub fn short(self) -> &'static str {
        match self {
            Statistic::AccVariance => "AMVD",
            Statistic::GyroEnergy => "ARE",
        }
    }

    /// Shortest meaningful window: a variance of one sample is always 0.
    pub fn min_window(self) -> usize {
        match self {
            Statistic::AccVariance => 2,
            Statistic::GyroEnergy => 1,
        }
    }

    fn input(self, s: &ImuSample) -> Vector3<f64> {
        match self {
            Statistic::AccVariance => s.acc,
            Statistic::GyroEnergy => s.gyro,
        }
    }
}

impl fmt::Display for Statistic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.short())
    }
}

fn one() -> f64 {
    1.0
}

/// One detector channel: statistic, window W (samples), threshold γ and noise scale σ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelConfig {
    pub statistic: Statistic,
    pub window: usize,
    pub gamma: f64,
    /// σ_a (m/s²) or σ_ω (rad/s); only γσ² matters.
    #[serde(default = "one")]
    pub sigma: f64,
}

impl ChannelConfig {
    /// AMVD with σ_a = 1 (γ in (m/s²)²).
    pub fn amvd(window: usize, gamma: f64) -> Self {
        Self {
            statistic: Statistic::AccVariance,
            window,
            gamma,
            sigma: 1.0,
        }
    }

    /// ARE with σ_ω = 1 (γ in (rad/s)²).
    pub fn are(window: usize, gamma: f64) -> Self {
        Self {
            statistic: Statistic::GyroEnergy,
            window,
            gamma,
            sigma: 1.0,
        }
    }

    /// "AMVD (W=100, γ=1e-3)" (γ with σ folded in, so that two labels compare).
    pub fn label(&self) -> String {
        format!(
            "{} (W={}, γ={})",
            self.statistic,
            self.window,
            short_float(self.gamma * self.sigma * self.sigma)
        )
    }

    /// The statistic T of this channel over a whole sequence (see [`moving_statistic`]).
    pub fn statistic(&self, imu: &[ImuSample], alignment: Alignment, max_gap_s: f64) -> Vec<f64> {
        moving_statistic(
            imu,
            self.statistic,
            self.window,
            self.sigma,
            alignment,
            max_gap_s,
        )
    }

    /// The decisions T < γ over a whole sequence.
    pub fn detect(&self, imu: &[ImuSample], alignment: Alignment, max_gap_s: f64) -> Vec<bool> {
        self.statistic(imu, alignment, max_gap_s)
            .into_iter()
            .map(|t| t < self.gamma)
            .collect()
    }

    fn validate(&self, profile: Profile) -> Result<(), ConfigError> {
        let min = self.statistic.min_window();
        if self.window < min {
            return Err(ConfigError::Window {
                profile,
                statistic: self.statistic,
                window: self.window,
                min,
            });
        }
        for (name, value) in [("gamma", self.gamma), ("sigma", self.sigma)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::NotPositive {
                    profile,
                    name,
                    value,
                });
            }
        }
        Ok(())
    }
}

/// Three significant digits without trailing zeros: 1e-3, 3.16e-3, 2.5e-1.
fn short_float(x: f64) -> String {
    let s = format!("{x:.2e}");
    match s.split_once('e') {
        Some((mantissa, exp)) if mantissa.contains('.') => {
            let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
            format!("{mantissa}e{exp}")
        }
        _ => s,
    }
}

/// Configuration of a [`ClassicalDetector`]: one optional channel per profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassicalConfig {
    pub vel: Option<ChannelConfig>,
    pub ang: Option<ChannelConfig>,
    pub lat: Option<ChannelConfig>,
    pub up: Option<ChannelConfig>,
    /// Largest sample interval inside a window, s; a longer one restarts every window.
    pub max_gap_s: f64,
}

impl Default for ClassicalConfig {
    /// No channel (detects nothing), [`DEFAULT_MAX_GAP_S`].
    fn default() -> Self {
        Self {
            vel: None,
            ang: None,
            lat: None,
            up: None,
            max_gap_s: DEFAULT_MAX_GAP_S,
        }
    }
}

impl ClassicalConfig {
    /// The paper's baseline: an AMVD on z^VEL only.
    pub fn amvd(window: usize, gamma: f64) -> Self {
        Self::default().with(Profile::Vel, ChannelConfig::amvd(window, gamma))
    }

    /// This configuration with `channel` on `profile`.
    pub fn with(mut self, profile: Profile, channel: ChannelConfig) -> Self {
        *self.slot(profile) = Some(channel);
        self
    }

    pub fn channel(&self, profile: Profile) -> Option<ChannelConfig> {
        match profile {
            Profile::Vel => self.vel,
            Profile::Ang => self.ang,
            Profile::Lat => self.lat,
            Profile::Up => self.up,
        }
    }

    fn slot(&mut self, profile: Profile) -> &mut Option<ChannelConfig> {
        match profile {
            Profile::Vel => &mut self.vel,
            Profile::Ang => &mut self.ang,
            Profile::Lat => &mut self.lat,
            Profile::Up => &mut self.up,
        }
    }
}

/// A classical-detector configuration that cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("detector channel {profile}: window of {window} samples is too short for {statistic} (need at least {min})")]
    Window {
        profile: Profile,
        statistic: Statistic,
        window: usize,
        min: usize,
    },
    #[error("detector channel {profile}: {name} must be a positive number, got {value}")]
    NotPositive {
        profile: Profile,
        name: &'static str,
        value: f64,
    },
    #[error("detector: max_gap_s must be a positive number of seconds, got {0}")]
    MaxGap(f64),
}

/// Sums over a window, S1 = Σ y and S2 = Σ ‖y‖² of y = x − origin, with T from them. For the
/// variance the origin is the window's mean at the last rebuild, so the sums hold the local
/// variation only (‖a‖ ≈ 9.8 would otherwise cancel digits of a 10⁻⁴ variance); for the energy
/// it stays 0. Adding or removing a sample is O(1); callers `rebuild` from the window's samples
/// once per W steps so rounding cannot pile up (amortised O(1), and stream = batch to ~1e-12).
#[derive(Debug, Clone, Copy)]
struct Sums {
    statistic: Statistic,
    origin: Vector3<f64>,
    s1: Vector3<f64>,
    s2: f64,
    n: usize,
}

impl Sums {
    fn new(statistic: Statistic) -> Self {
        Self {
            statistic,
            origin: Vector3::zeros(),
            s1: Vector3::zeros(),
            s2: 0.0,
            n: 0,
        }
    }

    fn add(&mut self, x: &Vector3<f64>) {
        if self.n == 0 {
            *self = Self::new(self.statistic);
            if self.statistic == Statistic::AccVariance {
                self.origin = *x;
            }
        }
        let y = x - self.origin;
        self.s1 += y;
        self.s2 += y.norm_squared();
        self.n += 1;
    }

    fn remove(&mut self, x: &Vector3<f64>) {
        let y = x - self.origin;
        self.s1 -= y;
        self.s2 -= y.norm_squared();
        self.n -= 1;
    }

    /// Recompute from the samples now in the window (any order).
    fn rebuild(&mut self, xs: impl Iterator<Item = Vector3<f64>> + Clone) {
        let n = xs.clone().count();
        self.origin = match self.statistic {
            Statistic::AccVariance if n > 0 => xs.clone().sum::<Vector3<f64>>() / n as f64,
            _ => Vector3::zeros(),
        };
        let ys = xs.map(|x| x - self.origin);
        self.s1 = ys.clone().sum();
        self.s2 = ys.map(|y| y.norm_squared()).sum();
        self.n = n;
    }

    /// T = 1/(σ² n) Σ ‖x − x̄‖² (AMVD) or 1/(σ² n) Σ ‖x‖² (ARE).
    fn statistic(&self, sigma: f64) -> f64 {
        let n = self.n as f64;
        let sum = match self.statistic {
            Statistic::AccVariance => (self.s2 - self.s1.norm_squared() / n).max(0.0),
            Statistic::GyroEnergy => self.s2,
        };
        sum / (sigma * sigma * n)
    }
}

/// Streaming state of one channel over its trailing window.
#[derive(Debug, Clone)]
struct Channel {
    cfg: ChannelConfig,
    /// The last `len` inputs, oldest at `head` once full. Length W, allocated once.
    ring: Vec<Vector3<f64>>,
    head: usize,
    len: usize,
    sums: Sums,
}

impl Channel {
    fn new(cfg: ChannelConfig) -> Self {
        Self {
            cfg,
            ring: vec![Vector3::zeros(); cfg.window],
            head: 0,
            len: 0,
            sums: Sums::new(cfg.statistic),
        }
    }

    fn reset(&mut self) {
        self.head = 0;
        self.len = 0;
        self.sums = Sums::new(self.cfg.statistic);
    }

    fn push(&mut self, s: &ImuSample) {
        let x = self.cfg.statistic.input(s);
        let w = self.ring.len();
        if self.len == w {
            self.sums.remove(&self.ring[self.head]);
        } else {
            self.len += 1;
        }
        self.ring[self.head] = x;
        self.sums.add(&x);
        self.head += 1;
        if self.head == w {
            self.head = 0;
            self.sums.rebuild(self.ring[..self.len].iter().copied());
        }
    }

    /// T over the trailing window; +∞ until it holds W samples.
    fn statistic(&self) -> f64 {
        if self.len < self.ring.len() {
            f64::INFINITY
        } else {
            self.sums.statistic(self.cfg.sigma)
        }
    }
}

/// Streaming classical detector (AMVD / ARE channels, see the module doc).
#[derive(Debug, Clone)]
pub struct ClassicalDetector {
    config: ClassicalConfig,
    channels: [Option<Channel>; 4],
    last_t: Option<f64>,
    kind: DetectorKind,
}

impl ClassicalDetector {
    /// Checks the configuration and allocates the windows (the only allocation).
    pub fn new(config: ClassicalConfig) -> Result<Self, ConfigError> {
        if !(config.max_gap_s.is_finite() && config.max_gap_s > 0.0) {
            return Err(ConfigError::MaxGap(config.max_gap_s));
        }
        for p in Profile::ALL {
            if let Some(c) = config.channel(p) {
                c.validate(p)?;
            }
        }
        let only_amvd = config
            .vel
            .is_some_and(|c| c.statistic == Statistic::AccVariance)
            && Profile::ALL[1..]
                .iter()
                .all(|&p| config.channel(p).is_none());
        Ok(Self {
            config,
            channels: Profile::ALL.map(|p| config.channel(p).map(Channel::new)),
            last_t: None,
            kind: if only_amvd {
                DetectorKind::Amvd
            } else {
                DetectorKind::Classical
            },
        })
    }

    pub fn config(&self) -> &ClassicalConfig {
        &self.config
    }

    /// T of each profile's channel after the last step (+∞ without a channel or a full
    /// window), in [`Profile::ALL`] order.
    pub fn statistics(&self) -> [f64; 4] {
        let mut t = [f64::INFINITY; 4];
        for (t, ch) in t.iter_mut().zip(&self.channels) {
            if let Some(ch) = ch {
                *t = ch.statistic();
            }
        }
        t
    }
}

impl Detector for ClassicalDetector {
    fn kind(&self) -> DetectorKind {
        self.kind
    }

    fn step(&mut self, s: &ImuSample) -> Scores {
        if let Some(last) = self.last_t {
            if !(0.0..=self.config.max_gap_s).contains(&(s.t - last)) {
                self.reset();
            }
        }
        self.last_t = Some(s.t);
        let mut scores = Scores::default();
        for (score, ch) in scores.0.iter_mut().zip(self.channels.iter_mut()) {
            if let Some(ch) = ch {
                ch.push(s);
                if ch.statistic() < ch.cfg.gamma {
                    *score = 1.0;
                }
            }
        }
        scores
    }

    fn reset(&mut self) {
        self.last_t = None;
        self.channels.iter_mut().flatten().for_each(Channel::reset);
    }
}

/// Where the window of sample n lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Alignment {
    /// Samples n−W+1 ..= n: causal, equal to the streaming detector. T = +∞ until W samples.
    Trailing,
    /// Samples n−⌊W/2⌋ .. n+⌈W/2⌉ (Skog's), clipped at the ends of the sequence and at gaps;
    /// T = +∞ where fewer than ⌈W/2⌉ samples (or fewer than the statistic needs) remain.
    Centred,
}

/// Statistic T at every sample of `imu` (same definitions and gap rule as the streaming
/// detector), with sliding sums: O(n) whatever W.
pub fn moving_statistic(
    imu: &[ImuSample],
    statistic: Statistic,
    window: usize,
    sigma: f64,
    alignment: Alignment,
    max_gap_s: f64,
) -> Vec<f64> {
    let mut out = vec![f64::INFINITY; imu.len()];
    if window == 0 {
        return out;
    }
    let need = match alignment {
        Alignment::Trailing => window,
        Alignment::Centred => window.div_ceil(2),
    }
    .max(statistic.min_window());
    let x = |k: usize| statistic.input(&imu[k]);
    for (a, b) in segments(imu, max_gap_s) {
        // The window of sample i is [lo, hi), both non-decreasing in i: slide it.
        let mut sums = Sums::new(statistic);
        let (mut lo, mut hi) = (a, a);
        for (i, out) in (a..b).zip(&mut out[a..b]) {
            let (wlo, whi) = match alignment {
                Alignment::Trailing => ((i + 1).saturating_sub(window).max(a), i + 1),
                Alignment::Centred => (
                    i.saturating_sub(window / 2).max(a),
                    (i + window.div_ceil(2)).min(b),
                ),
            };
            for k in hi..whi {
                sums.add(&x(k));
            }
            for k in lo..wlo {
                sums.remove(&x(k));
            }
            (lo, hi) = (wlo, whi);
            if (i - a) % window == 0 {
                sums.rebuild((lo..hi).map(x));
            }
            if hi - lo >= need {
                *out = sums.statistic(sigma);
            }
        }
    }
    out
}

/// Index ranges `[a, b)` of `imu` without an interval outside [0, max_gap_s].
fn segments(imu: &[ImuSample], max_gap_s: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..imu.len() {
        if !(0.0..=max_gap_s).contains(&(imu[i].t - imu[i - 1].t)) {
            out.push((start, i));
            start = i;
        }
    }
    if !imu.is_empty() {
        out.push((start, imu.len()));
    }
    out
}

#[cfg(test)]
pub(crate) mod tests;
