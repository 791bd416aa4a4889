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
//! statistic with W, γ grid-searched against those labels, a reference point only (a moving
//! variance cannot see a lateral velocity; it mostly learns "slow or stopped").
//!
//! Two forms of the statistic:
//! - streaming ([`ClassicalDetector`], a [`Detector`]): trailing window of the last W samples,
//!   causal, what the daemon can run. A ring buffer allocated at construction, running sums,
//!   O(1) per step, no allocation;
//! - batch ([`moving_statistic`]): trailing or centred windows over a whole sequence, O(n)
//!   with sliding sums (prefix sums would carry the rounding of sums over the whole sequence
//!   into the 10⁻⁴ variances of a quiet IMU). The centred window is Skog's (non-causal) and
//!   the one [`grid_search`] tunes: the paper's "ideal AMVD" has W and γ chosen on the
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

use super::score::{Confusion, Profile, Truth};
use super::spec::DetectorKind;
use super::{Detector, Scores};
use crate::dataset::Sequence;
use crate::nav::imu::ImuSample;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Default largest sample interval inside one window, s.
pub const DEFAULT_MAX_GAP_S: f64 = 0.5;

/// Window lengths of the default grid, samples (0.04–5 s at 100–120 Hz; the paper found 100,
/// and so does KITTI). The long end is for vibrating IMUs: WID's Xsens DOT shakes as much with
/// the engine idling (T ≈ 0.25–1.3) as while driving, and the best F1 there still grows past
/// 200 samples, as only a long window averages the vibration out.
pub const DEFAULT_WINDOWS: [usize; 7] = [5, 10, 20, 50, 100, 200, 500];

/// The default γ grid: 10 per decade from 10⁻⁶ to 10², wide enough for KITTI's OXTS at rest
/// (‖a‖ std ~0.01 m/s², T ~10⁻⁴) and WID's idling Xsens DOT (std up to 0.76 m/s², T ~1).
pub fn default_gammas() -> Vec<f64> {
    log_grid(-6, 2, 10)
}

/// 10^(k/per_decade) from 10^lo to 10^hi inclusive (exact at the decades).
pub fn log_grid(lo: i32, hi: i32, per_decade: u32) -> Vec<f64> {
    let n = per_decade.max(1) as i32;
    (lo * n..=hi * n)
        .map(|k| 10f64.powf(k as f64 / n as f64))
        .collect()
}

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

/// One point of a grid search: a channel and its confusion on the searched data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridPoint {
    pub config: ChannelConfig,
    pub confusion: Confusion,
}

/// Confusion of `profile` for every (W, γ) of the grid (σ = 1, gap rule
/// [`DEFAULT_MAX_GAP_S`]), summed over `data`, in the order windows × ascending γ. Samples the
/// truth does not cover and sequences whose truth cannot label `profile` are skipped; windows
/// shorter than the statistic needs and non-positive γ are left out.
///
/// Each sequence's statistic is computed once per W; each sample is then put in the bin of the
/// smallest γ that detects it, and cumulative bin counts give every γ at once.
///
/// # Panics
/// When a sequence's truth does not have one label per IMU sample.
pub fn grid_table(
    data: &[(&Sequence, &Truth)],
    profile: Profile,
    statistic: Statistic,
    alignment: Alignment,
    windows: &[usize],
    gammas: &[f64],
) -> Vec<GridPoint> {
    grid_table_in(
        data,
        profile,
        statistic,
        alignment,
        windows,
        WindowUnit::Samples,
        gammas,
    )
}

/// What the windows of a grid count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WindowUnit {
    /// Samples, as Skog and the paper give W.
    Samples,
    /// Tenths of a second, turned into samples at each drive's own rate: the unit in which a
    /// window tuned on one IMU means the same on another that samples at another rate.
    Tenths,
}

/// [`grid_table`] with windows in `unit`; the points' `config.window` is in that unit.
pub fn grid_table_in(
    data: &[(&Sequence, &Truth)],
    profile: Profile,
    statistic: Statistic,
    alignment: Alignment,
    windows: &[usize],
    unit: WindowUnit,
    gammas: &[f64],
) -> Vec<GridPoint> {
    let mut gammas: Vec<f64> = gammas
        .iter()
        .copied()
        .filter(|g| g.is_finite() && *g > 0.0)
        .collect();
    gammas.sort_by(f64::total_cmp);
    gammas.dedup();
    let mut out = Vec::with_capacity(windows.len() * gammas.len());
    for &window in windows {
        let samples_of = |seq: &Sequence| match unit {
            WindowUnit::Samples => window,
            WindowUnit::Tenths => {
                let rate = match (seq.imu.first(), seq.imu.last()) {
                    (Some(a), Some(b)) if b.t > a.t => (seq.imu.len() - 1) as f64 / (b.t - a.t),
                    _ => 100.0,
                };
                (window as f64 * 0.1 * rate).round() as usize
            }
        };
        if unit == WindowUnit::Samples && window < statistic.min_window() {
            continue;
        }
        // bins[j] = (positives, negatives) first detected at gammas[j]; j = len: never.
        let mut bins = vec![(0u64, 0u64); gammas.len() + 1];
        for (seq, truth) in data {
            let flags = &truth.labels.flags;
            assert!(
                flags.len() == seq.imu.len() && truth.labelled.len() == seq.imu.len(),
                "{}: {} IMU samples, {} labels, {} coverage entries",
                seq.name,
                seq.imu.len(),
                flags.len(),
                truth.labelled.len()
            );
            if !profile.get(truth.labels.available) {
                continue;
            }
            let t = moving_statistic(
                &seq.imu,
                statistic,
                samples_of(seq).max(statistic.min_window()),
                1.0,
                alignment,
                DEFAULT_MAX_GAP_S,
            );
            for ((&t, z), _) in t
                .iter()
                .zip(flags)
                .zip(&truth.labelled)
                .filter(|(_, &covered)| covered)
            {
                // Detected at γ iff T < γ: the bin of the first γ above T (NaN: never).
                let j = if t.is_nan() {
                    gammas.len()
                } else {
                    gammas.partition_point(|&g| g <= t)
                };
                let bin = &mut bins[j];
                if profile.get(*z) {
                    bin.0 += 1;
                } else {
                    bin.1 += 1;
                }
            }
        }
        let positives: u64 = bins.iter().map(|b| b.0).sum();
        let negatives: u64 = bins.iter().map(|b| b.1).sum();
        let (mut tp, mut fp) = (0, 0);
        for (&gamma, &(p, n)) in gammas.iter().zip(&bins) {
            tp += p;
            fp += n;
            out.push(GridPoint {
                config: ChannelConfig {
                    statistic,
                    window,
                    gamma,
                    sigma: 1.0,
                },
                confusion: Confusion {
                    tp,
                    fp,
                    tn: negatives - fp,
                    fn_: positives - tp,
                },
            });
        }
    }
    out
}

/// The "ideal" classical detector of `profile` (paper Sec. VI-D): the centred-window channel
/// ([`Statistic::for_profile`]) whose (W, γ) maximise F1 on `data` itself.
///
/// F1 because Table II reports precision and recall side by side and a baseline should be at
/// its best on both; it ignores the true negatives that dominate drives with few stops (always
/// answering "moving" scores 98 % accuracy on KITTI). A precision-first rule (best recall at
/// precision ≥ p) would match the filter's asymmetry better but depends on a p the paper does
/// not give, and degenerates to "detect nothing" when p is out of reach; [`grid_table`] has
/// every point for a caller who wants it. Ties go to fewer errors, then to the first point
/// (smaller W, smaller γ). A grid point with neither a positive nor a detection is perfect
/// (F1 = 1). `None` when the grid is empty or no sample was scored.
pub fn grid_search(
    data: &[(&Sequence, &Truth)],
    profile: Profile,
    windows: &[usize],
    gammas: &[f64],
) -> Option<GridPoint> {
    let table = grid_table(
        data,
        profile,
        Statistic::for_profile(profile),
        Alignment::Centred,
        windows,
        gammas,
    );
    best_f1(&table)
}

/// The point of `table` with the highest F1 (see [`grid_search`] for ties); `None` when the
/// table is empty or counted no sample.
pub fn best_f1(table: &[GridPoint]) -> Option<GridPoint> {
    let key = |c: &Confusion| {
        let f1 = if c.tp + c.fp + c.fn_ == 0 {
            1.0
        } else {
            c.f1()
        };
        (f1, c.fp + c.fn_)
    };
    let mut best: Option<&GridPoint> = None;
    for point in table.iter().filter(|p| p.confusion.total() > 0) {
        let (f1, errors) = key(&point.confusion);
        let better = match best {
            None => true,
            Some(b) => {
                let (bf1, berrors) = key(&b.confusion);
                f1 > bf1 || (f1 == bf1 && errors < berrors)
            }
        };
        if better {
            best = Some(point);
        }
    }
    best.copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::labels::{LabelConfig, Labels};
    use crate::dataset::Rejections;
    use crate::detector::score::{confusion, format_table, predict, DetectorRow};
    use crate::detector::Thresholds;
    use crate::nav::imu::MotionFlags;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use std::path::{Path, PathBuf};

    const DT: f64 = 0.01;

    /// 30 s at 100 Hz: driving 0–10 s, standing 10–20 s, driving 20–30 s. Driving: speeding
    /// up and slowing down (ax), turning (ay, ωz), road vibration of 0.15 m/s² and 0.01 rad/s
    /// per axis; standing: 0.01 m/s² and 0.001 rad/s of sensor noise. Also returns the
    /// standing flag of each sample.
    fn stop_and_go(seed: u64) -> (Vec<ImuSample>, Vec<bool>) {
        let mut rng = StdRng::seed_from_u64(seed);
        let unit = Normal::new(0.0, 1.0).unwrap_or_else(|e| panic!("{e}"));
        let mut noise = |sd: f64| Vector3::from_fn(|_, _| sd * unit.sample(&mut rng));
        (0..3000)
            .map(|k| {
                let t = k as f64 * DT;
                let standing = (10.0..20.0).contains(&t);
                let g = Vector3::new(0.0, 0.0, 9.81);
                let s = if standing {
                    ImuSample::new(t, noise(0.001), g + noise(0.01))
                } else {
                    let turn = 0.2 * (0.4 * t).sin();
                    let acc = Vector3::new(1.5 * (0.6 * t).sin(), 5.0 * turn, 0.0);
                    let gyro = Vector3::new(0.0, 0.0, turn);
                    ImuSample::new(t, gyro + noise(0.01), g + acc + noise(0.15))
                };
                (s, standing)
            })
            .unzip()
    }

    fn sequence(name: &str, imu: Vec<ImuSample>) -> Sequence {
        Sequence {
            name: name.into(),
            source: "synthetic".into(),
            dir: PathBuf::new(),
            imu,
            gt: Vec::new(),
            rejected: Rejections::default(),
        }
    }

    fn vel_truth(standing: &[bool], available: bool) -> Truth {
        Truth {
            labels: Labels {
                flags: standing
                    .iter()
                    .map(|&vel| MotionFlags {
                        vel,
                        ..MotionFlags::NONE
                    })
                    .collect(),
                available: MotionFlags {
                    vel: available,
                    ..MotionFlags::NONE
                },
            },
            labelled: vec![true; standing.len()],
        }
    }

    fn detector(config: ClassicalConfig) -> ClassicalDetector {
        ClassicalDetector::new(config).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn amvd_flags_the_stop_after_one_window_and_nothing_while_driving() {
        let (imu, _) = stop_and_go(1);
        let w = 50;
        let mut amvd = detector(ClassicalConfig::amvd(w, 1e-3));
        assert_eq!(amvd.kind(), DetectorKind::Amvd);
        let flags = predict(&mut amvd, &imu, &Thresholds::default());
        let detected = |i: usize| flags[i].vel;
        let (stop, go) = (1000, 2000); // first standing sample, first driving one again
        assert!((0..stop).all(|i| !detected(i)), "false alarm while driving");
        assert!(
            (stop..stop + w - 1).all(|i| !detected(i)),
            "window not full yet"
        );
        assert!((stop + w - 1..go).all(detected), "stop not found");
        // The trailing window leaves the stop within a few samples of moving off.
        let late = (go..imu.len()).filter(|&i| detected(i)).max();
        assert!(late.is_none_or(|i| i < go + 5), "last alarm at {late:?}");
        assert!(flags.iter().all(|z| !z.ang && !z.lat && !z.up));
    }

    #[test]
    fn warm_up_and_gaps_restart_the_window() {
        // Standing still from the first sample, with a 1 s hole at 2 s.
        let (imu, _) = stop_and_go(2);
        let mut still: Vec<ImuSample> = imu[1000..1400].to_vec();
        for (k, s) in still.iter_mut().enumerate() {
            s.t = k as f64 * DT + if k >= 200 { 1.0 } else { 0.0 };
        }
        let w = 20;
        let mut amvd = detector(ClassicalConfig::amvd(w, 1e-3));
        let scores: Vec<f32> = still.iter().map(|s| amvd.step(s).0[0]).collect();
        let on = |r: std::ops::Range<usize>| scores[r].iter().all(|&x| x == 1.0);
        let off = |r: std::ops::Range<usize>| scores[r].iter().all(|&x| x == 0.0);
        assert!(off(0..w - 1) && on(w - 1..200));
        assert!(off(200..200 + w - 1) && on(200 + w - 1..400));
        assert!(amvd.statistics()[0] < 1e-3);
        assert_eq!(amvd.statistics()[1], f64::INFINITY);
        amvd.reset();
        assert_eq!(amvd.step(&still[0]).0[0], 0.0);
    }

    #[test]
    fn streaming_equals_batch_trailing_statistic() {
        let (mut imu, _) = stop_and_go(3);
        for s in &mut imu[1500..] {
            s.t += 0.8; // a gap inside the stop
        }
        let config = ClassicalConfig::amvd(20, 1e-3)
            .with(Profile::Ang, ChannelConfig::are(7, 1e-5))
            .with(
                Profile::Up,
                ChannelConfig {
                    sigma: 0.2,
                    ..ChannelConfig::amvd(3, 1.0)
                },
            );
        let mut det = detector(config);
        assert_eq!(det.kind(), DetectorKind::Classical);
        let batch: Vec<Vec<f64>> = Profile::ALL
            .iter()
            .map(|&p| match config.channel(p) {
                Some(c) => c.statistic(&imu, Alignment::Trailing, config.max_gap_s),
                None => vec![f64::INFINITY; imu.len()],
            })
            .collect();
        for (i, s) in imu.iter().enumerate() {
            det.step(s);
            for (j, t) in det.statistics().into_iter().enumerate() {
                let b = batch[j][i];
                let same = (t == b) || (t - b).abs() <= 1e-9 * b.abs() + 1e-15;
                assert!(
                    same,
                    "sample {i}, {}: stream {t}, batch {b}",
                    Profile::ALL[j]
                );
            }
        }
        // Both restart at the gap.
        assert!(batch[0][1500..1519].iter().all(|t| t.is_infinite()));
        assert!(batch[0][1519].is_finite());
    }

    #[test]
    fn centred_statistic_matches_its_definition() {
        let (mut imu, _) = stop_and_go(4);
        imu.truncate(60);
        for s in &mut imu[40..] {
            s.t += 1.0;
        }
        let naive = |stat: Statistic, lo: usize, hi: usize| {
            let xs: Vec<Vector3<f64>> = imu[lo..hi].iter().map(|s| stat.input(s)).collect();
            let n = xs.len() as f64;
            let mean = xs.iter().sum::<Vector3<f64>>() / n;
            let sum: f64 = match stat {
                Statistic::AccVariance => xs.iter().map(|x| (x - mean).norm_squared()).sum(),
                Statistic::GyroEnergy => xs.iter().map(|x| x.norm_squared()).sum(),
            };
            sum / (0.25 * n) // σ = 0.5
        };
        for stat in [Statistic::AccVariance, Statistic::GyroEnergy] {
            for w in [5, 6] {
                let t = moving_statistic(&imu, stat, w, 0.5, Alignment::Centred, 0.5);
                for (i, &ti) in t.iter().enumerate() {
                    // Segments [0, 40) and [40, 60) (the 1 s gap).
                    let (a, b) = if i < 40 { (0, 40) } else { (40, 60) };
                    let lo = i.saturating_sub(w / 2).max(a);
                    let hi = (i + w.div_ceil(2)).min(b);
                    let expected = naive(stat, lo, hi);
                    assert!(
                        (ti - expected).abs() <= 1e-9 * expected + 1e-12,
                        "{stat} W={w} i={i}: {ti} vs {expected}"
                    );
                }
            }
        }
        // Too few samples left at a clipped edge: +∞.
        let one = moving_statistic(
            &imu[..1],
            Statistic::AccVariance,
            2,
            1.0,
            Alignment::Centred,
            0.5,
        );
        assert_eq!(one, [f64::INFINITY]);
    }

    #[test]
    fn grid_search_recovers_the_synthetic_stop() {
        let (imu, standing) = stop_and_go(5);
        let n = imu.len();
        let seq = sequence("stop_and_go", imu);
        let mut truth = vel_truth(&standing, true);
        // The first second is "unlabelled" and wrongly marked as a stop: it must not count.
        truth.labelled[..100].iter_mut().for_each(|m| *m = false);
        truth.labels.flags[..100]
            .iter_mut()
            .for_each(|z| z.vel = true);
        // A sequence whose truth cannot label z^VEL: ignored entirely.
        let (other_imu, other_standing) = stop_and_go(6);
        let other = sequence("unavailable", other_imu);
        let mut other_truth = vel_truth(&other_standing, false);
        other_truth
            .labels
            .flags
            .iter_mut()
            .for_each(|z| z.vel = !z.vel);

        let gammas = default_gammas();
        let data = [(&seq, &truth), (&other, &other_truth)];
        let best = grid_search(&data, Profile::Vel, &DEFAULT_WINDOWS, &gammas)
            .unwrap_or_else(|| panic!("no grid point"));
        let c = best.confusion;
        println!("synthetic: {} {c:?} F1 {:.4}", best.config.label(), c.f1());
        assert_eq!(c.total(), (n - 100) as u64);
        assert!(c.f1() > 0.98, "{c:?}");
        // Between the standing statistic (3·0.01² = 3e-4) and the driving one (≥ 3·0.15²).
        assert!((3e-4..0.07).contains(&best.config.gamma), "{best:?}");
        assert_eq!(best.config.statistic, Statistic::AccVariance);
        // Clean classes and sharp edges: a centred window errs over ~W/2 samples at each of
        // the two edges, so the shortest windows win.
        assert!(best.config.window <= 20, "{best:?}");
        // The binned counts equal scoring the chosen detector directly.
        let pred: Vec<MotionFlags> = best
            .config
            .detect(&seq.imu, Alignment::Centred, DEFAULT_MAX_GAP_S)
            .into_iter()
            .map(|vel| MotionFlags {
                vel,
                ..MotionFlags::NONE
            })
            .collect();
        assert_eq!(
            confusion(&pred, &truth.labels.flags, &truth.labelled, Profile::Vel),
            c
        );
        assert_eq!(
            grid_search(&data[..1], Profile::Vel, &DEFAULT_WINDOWS, &gammas),
            Some(best)
        );
        // Windows too short for a variance are skipped; an empty grid has no best point.
        assert!(grid_table(
            &data,
            Profile::Vel,
            Statistic::AccVariance,
            Alignment::Centred,
            &[0, 1],
            &gammas
        )
        .is_empty());
        assert_eq!(grid_search(&data, Profile::Vel, &[], &gammas), None);
        assert_eq!(
            grid_search(&data[1..], Profile::Vel, &DEFAULT_WINDOWS, &gammas),
            None
        );
    }

    #[test]
    fn bad_configurations_are_refused_with_the_channel_named() {
        let err = |c: ClassicalConfig| ClassicalDetector::new(c).err().map(|e| e.to_string());
        let msg = err(ClassicalConfig::amvd(1, 1e-3)).unwrap_or_default();
        assert!(msg.contains("vel") && msg.contains("AMVD"), "{msg}");
        let are = ClassicalConfig::default().with(Profile::Ang, ChannelConfig::are(1, 0.0));
        assert!(err(are).unwrap_or_default().contains("gamma"));
        let gap = ClassicalConfig {
            max_gap_s: f64::NAN,
            ..ClassicalConfig::amvd(10, 1e-3)
        };
        assert!(err(gap).unwrap_or_default().contains("max_gap_s"));
        assert!(ClassicalDetector::new(ClassicalConfig::default()).is_ok());
    }

    #[test]
    fn config_round_trips_through_json_and_labels_read_well() {
        let c =
            ClassicalConfig::amvd(100, 1e-3).with(Profile::Ang, ChannelConfig::are(20, 3.16e-6));
        let json = serde_json::to_string(&c).unwrap_or_default();
        assert_eq!(serde_json::from_str::<ClassicalConfig>(&json).ok(), Some(c));
        let partial: Result<ClassicalConfig, _> = serde_json::from_str(
            r#"{"vel":{"statistic":"acc_variance","window":50,"gamma":0.01}}"#,
        );
        assert_eq!(
            partial.ok().and_then(|p| p.vel),
            Some(ChannelConfig::amvd(50, 0.01))
        );
        assert_eq!(
            ChannelConfig::amvd(100, 1e-3).label(),
            "AMVD (W=100, γ=1e-3)"
        );
        assert_eq!(
            ChannelConfig::are(5, 3.1622776e-5).label(),
            "ARE (W=5, γ=3.16e-5)"
        );
        assert_eq!(log_grid(-1, 1, 2).len(), 5);
        assert_eq!(log_grid(-3, 0, 10)[0], 1e-3);
    }

    fn data_root() -> Option<PathBuf> {
        crate::dataset::shared::dir("", "")
    }

    fn load(dir: &Path) -> (Sequence, Truth) {
        let seq = crate::dataset::load(dir).unwrap_or_else(|e| panic!("{e}"));
        let truth = Truth::of(&seq, &LabelConfig::for_sequence(&seq));
        (seq, truth)
    }

    #[test]
    fn grid_search_on_a_real_wid_trial() {
        let Some(root) = data_root() else { return };
        let (seq, truth) = load(&root.join("wid/trial02"));
        let best = grid_search(
            &[(&seq, &truth)],
            Profile::Vel,
            &DEFAULT_WINDOWS,
            &default_gammas(),
        )
        .unwrap_or_else(|| panic!("no labelled sample"));
        let c = best.confusion;
        println!(
            "wid/trial02: ideal {} {c:?} precision {:.3} recall {:.3}",
            best.config.label(),
            c.precision(),
            c.recall()
        );
        // The idling DOT vibrates as much at rest as while driving, so the AMVD is weak here;
        // the search must still put γ between the typical T of the stops and of the driving,
        // and beat by far the F1 of "always stopped" (2p / (1 + p), p the share of stops).
        let t = best
            .config
            .statistic(&seq.imu, Alignment::Centred, DEFAULT_MAX_GAP_S);
        let median = |stopped: bool| {
            let mut v: Vec<f64> = (0..t.len())
                .filter(|&i| truth.labelled[i] && truth.labels.flags[i].vel == stopped)
                .map(|i| t[i])
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let (at_rest, driving) = (median(true), median(false));
        println!("median T at rest {at_rest:.3}, driving {driving:.3}");
        assert!(
            at_rest < best.config.gamma && best.config.gamma < driving,
            "{best:?}"
        );
        let p = (c.tp + c.fn_) as f64 / c.total() as f64;
        assert!(
            c.f1() > 2.0 * (2.0 * p / (1.0 + p)),
            "{c:?}, share of stops {p:.3}"
        );
    }

    /// The ideal-classical-detector numbers of the issue note: all WID trials together and the
    /// KITTI drives with stops (info.json "stops" > 0), plus the time of one grid search over
    /// every shared sequence. Run with
    /// `cargo test --lib amvd::tests::report -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn report() {
        let Some(root) = data_root() else { return };
        let started = std::time::Instant::now();
        let mut all: Vec<(String, bool, Sequence, Truth)> = Vec::new();
        for source in ["wid", "kitti", "comma2k19"] {
            let Ok(entries) = std::fs::read_dir(root.join(source)) else {
                continue;
            };
            let mut dirs: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
            dirs.sort();
            for dir in dirs {
                let info = std::fs::read_to_string(dir.join("info.json")).unwrap_or_default();
                let info: serde_json::Value = serde_json::from_str(&info).unwrap_or_default();
                let stops = info["stops"].as_u64().unwrap_or(0) > 0;
                let (seq, truth) = load(&dir);
                all.push((source.to_string(), stops, seq, truth));
            }
        }
        let samples: usize = all.iter().map(|(_, _, s, _)| s.imu.len()).sum();
        println!(
            "loaded {} sequences, {samples} IMU samples, in {:.1} s",
            all.len(),
            started.elapsed().as_secs_f64()
        );
        let gammas = default_gammas();
        let everything: Vec<(&Sequence, &Truth)> = all.iter().map(|(_, _, s, t)| (s, t)).collect();
        let started = std::time::Instant::now();
        let best = grid_search(&everything, Profile::Vel, &DEFAULT_WINDOWS, &gammas);
        println!(
            "grid search z^VEL over all sequences ({} W x {} γ): {:.2} s, best {:?}",
            DEFAULT_WINDOWS.len(),
            gammas.len(),
            started.elapsed().as_secs_f64(),
            best.map(|b| b.config.label())
        );

        let mut rows = Vec::new();
        for (set, pick) in [
            (
                "WID",
                (|src: &str, _| src == "wid") as fn(&str, bool) -> bool,
            ),
            ("KITTI stops", |src: &str, stops| src == "kitti" && stops),
        ] {
            let members: Vec<&(String, bool, Sequence, Truth)> = all
                .iter()
                .filter(|(src, stops, _, _)| pick(src, *stops))
                .collect();
            let data: Vec<(&Sequence, &Truth)> =
                members.iter().map(|(_, _, s, t)| (s, t)).collect();
            let names: Vec<&str> = members.iter().map(|(_, _, s, _)| s.name.as_str()).collect();
            println!("{set}: {} sequences: {}", data.len(), names.join(" "));
            for profile in Profile::ALL {
                let mut statistics = vec![Statistic::for_profile(profile)];
                if profile == Profile::Vel {
                    statistics.push(Statistic::GyroEnergy);
                }
                for statistic in statistics {
                    let table = grid_table(
                        &data,
                        profile,
                        statistic,
                        Alignment::Centred,
                        &DEFAULT_WINDOWS,
                        &gammas,
                    );
                    let Some(best) = best_f1(&table) else {
                        println!("{set} {profile}: not labelled");
                        continue;
                    };
                    rows.push(DetectorRow {
                        name: format!("{set}: ideal {}", best.config.label()),
                        profile,
                        confusion: best.confusion,
                    });
                    // The same channel streaming (trailing window, causal).
                    let config = ClassicalConfig::default().with(profile, best.config);
                    let mut det = detector(config);
                    let streaming = data
                        .iter()
                        .map(|(seq, truth)| {
                            let pred = predict(&mut det, &seq.imu, &Thresholds::default());
                            truth.confusion(&pred, profile)
                        })
                        .sum();
                    rows.push(DetectorRow {
                        name: format!("{set}: streaming {}", best.config.label()),
                        profile,
                        confusion: streaming,
                    });
                    // Precision-first alternative: the best recall at precision ≥ 0.99.
                    let strict = table
                        .iter()
                        .filter(|p| p.confusion.precision() >= 0.99)
                        .max_by(|a, b| a.confusion.recall().total_cmp(&b.confusion.recall()));
                    if let Some(p) = strict {
                        rows.push(DetectorRow {
                            name: format!("{set}: P≥0.99 {}", p.config.label()),
                            profile,
                            confusion: p.confusion,
                        });
                    }
                }
            }
        }
        println!("{}", format_table(&rows));
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).unwrap_or_default()
        );
    }
}
