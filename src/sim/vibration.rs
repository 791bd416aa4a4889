//! Vehicle vibration for the simulator, measured from real drives.
//!
//! A simulated IMU that reads only its white noise is as smooth driving at 15 m/s as it is
//! parked, so a detector trained on it learns that smooth means stopped, and the static test
//! of `nav::still` initialises on a cruise. Real IMUs shake differently at rest (engine idle)
//! and on the move (road, engine, body modes at 1–3 Hz). This module measures that, per source
//! and per state, and plays it back:
//!
//! - Measurement ([`measure`]): each of the six IMU channels of a recorded drive goes through
//!   a bank of octave band-pass filters (0.5–64 Hz, 2nd-order, [`BANDS`]); the standard
//!   deviation of each band's output is taken over stretches where the labels say the car
//!   stands still, and, per speed bin, where it moves ([`SPEED_BINS`]), leaving out 2 s around
//!   every change of state and after every gap (the filters' transients), as the median over
//!   the stretches (a few loud ones do not make the whole state loud). Bands above 0.45 of
//!   the IMU's rate are not measured; they are extrapolated flat (white) from the last one.
//! - Synthesis ([`Vibration`]): per channel and band, white noise through the same filter,
//!   scaled so that its output has the measured deviation; an idle set and a moving set, mixed
//!   by the speed (the moving one interpolated between speed bins, and from 1 Hz up: below,
//!   a moving IMU reads the manoeuvres the scenario already drives). The sum is added to the
//!   body-frame (ω, a) before the mounting rotation and the sensor errors. It is zero-mean and
//!   above 0.5 Hz, so it shakes the IMU without moving the vehicle.
//!
//! The measured table ships as `vibration_spectra.json` (made by `rinsw spectra`, see
//! models/README.md), so the simulator needs no data at run time; a test re-measures it from
//! `../shared/data` and checks it is what ships.

use crate::dataset::labels::{ground_truth_labels, labelled, LabelConfig};
use crate::dataset::{self, DatasetError, Sequence};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Octave bands, Hz.
pub const BANDS: [(f64, f64); 7] = [
    (0.5, 1.0),
    (1.0, 2.0),
    (2.0, 4.0),
    (4.0, 8.0),
    (8.0, 16.0),
    (16.0, 32.0),
    (32.0, 64.0),
];

/// Lower edges of the moving speed bins, m/s (the last is open).
pub const SPEED_BINS: [f64; 3] = [1.0, 5.0, 12.0];

/// Moving vibration is played from this band up: below 1 Hz what a moving car's IMU reads is
/// mostly its manoeuvres (turns, braking), which the scenario itself drives.
pub const MOVING_FROM_BAND: usize = 1;

/// Seconds left out around state changes and after gaps.
const SETTLE_S: f64 = 2.0;

/// Band standard deviations per channel (ωx ωy ωz in rad/s, ax ay az in m/s²) and band.
pub type BandStd = [[f64; BANDS.len()]; 6];

/// What one source's IMU shakes like.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceSpectra {
    /// Source name (`kitti`, `wid`, ...).
    pub source: String,
    /// Sample rate of the drives it was measured on, Hz (the highest band below 0.45 of it).
    pub rate_hz: f64,
    /// Drives, and seconds of each state used.
    pub drives: usize,
    pub stopped_s: f64,
    /// Band deviations at rest (engine running); `None` when the drives never stop.
    pub stopped: Option<BandStd>,
    /// Per speed bin of [`SPEED_BINS`]: the median speed and the band deviations, for the bins
    /// with enough data.
    pub moving: Vec<MovingSpectrum>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingSpectrum {
    pub speed: f64,
    pub seconds: f64,
    pub std: BandStd,
}

/// The shipped table: one entry per source of `../shared/data`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpectraTable {
    pub sources: Vec<SourceSpectra>,
}

impl SpectraTable {
    /// The table measured from the shared drives (`vibration_spectra.json`).
    pub fn builtin() -> Self {
        // The file is written by `rinsw spectra` and checked by a test; parsing it cannot
        // fail in a build that passed its tests, and an empty table only disables vibration.
        serde_json::from_str(include_str!("vibration_spectra.json"))
            .unwrap_or(Self { sources: vec![] })
    }

    pub fn get(&self, source: &str) -> Option<&SourceSpectra> {
        self.sources.iter().find(|s| s.source == source)
    }
}

/// A 2nd-order band-pass biquad (RBJ cookbook, 0 dB peak), direct form II transposed.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b0: f64,
    b2: f64,
    a1: f64,
    a2: f64,
    z1: f64,
    z2: f64,
}

impl Biquad {
    fn band(lo: f64, hi: f64, rate: f64) -> Self {
        let fc = (lo * hi).sqrt();
        let q = fc / (hi - lo);
        let w0 = 2.0 * std::f64::consts::PI * fc / rate;
        let alpha = w0.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        Self {
            b0: alpha / a0,
            b2: -alpha / a0,
            a1: -2.0 * w0.cos() / a0,
            a2: (1.0 - alpha) / a0,
            z1: 0.0,
            z2: 0.0,
        }
    }

    fn step(&mut self, x: f64) -> f64 {
        let y = self.b0 * x + self.z1;
        self.z1 = -self.a1 * y + self.z2;
        self.z2 = self.b2 * x - self.a2 * y;
        y
    }

    fn reset(&mut self) {
        self.z1 = 0.0;
        self.z2 = 0.0;
    }

    /// |H(e^{jw})|² at angular frequency `w` (rad/sample).
    fn power(&self, w: f64) -> f64 {
        let (c1, s1, c2, s2) = (w.cos(), w.sin(), (2.0 * w).cos(), (2.0 * w).sin());
        let (nr, ni) = (self.b0 + self.b2 * c2, -self.b2 * s2);
        let (dr, di) = (
            1.0 + self.a1 * c1 + self.a2 * c2,
            -self.a1 * s1 - self.a2 * s2,
        );
        (nr * nr + ni * ni) / (dr * dr + di * di)
    }

    /// Output deviation for unit white noise: √Σ h², from the impulse response.
    fn white_gain(mut self) -> f64 {
        self.reset();
        let mut sum = self.step(1.0).powi(2);
        for _ in 0..200_000 {
            sum += self.step(0.0).powi(2);
        }
        sum.sqrt()
    }
}

/// Bands measurable at `rate` (centre below 0.45 of the rate... their top below it).
fn measurable(rate: f64) -> usize {
    BANDS.iter().take_while(|b| b.1 <= 0.45 * rate).count()
}

/// Fill bands above the measured ones with a flat (white) continuation of the last:
/// deviation ∝ √bandwidth, i.e. ×√2 per octave.
fn extrapolate(std: &mut BandStd, measured: usize) {
    for ch in std.iter_mut() {
        for b in measured.max(1)..BANDS.len() {
            ch[b] = ch[b - 1] * std::f64::consts::SQRT_2;
        }
    }
}

/// A stretch of one state: its band sums of squares.
struct Chunk {
    key: (bool, usize),
    n: usize,
    sum2: BandStd,
    speed: f64,
}

/// Per state key, the finished chunks: (samples, RMS per channel and band, mean speed).
type Chunks = Vec<((bool, usize), usize, BandStd, f64)>;

/// Duration-weighted median of the chunks' RMS, per channel and band.
fn weighted_median(chunks: &[&(usize, BandStd)], measured: usize) -> BandStd {
    let mut out = [[0.0; BANDS.len()]; 6];
    for (c, ch) in out.iter_mut().enumerate() {
        for (b, v) in ch.iter_mut().enumerate().take(measured) {
            let mut xs: Vec<(f64, usize)> = chunks.iter().map(|(n, s)| (s[c][b], *n)).collect();
            xs.sort_by(|x, y| x.0.total_cmp(&y.0));
            let half = xs.iter().map(|x| x.1).sum::<usize>() / 2;
            let mut acc = 0;
            *v = xs
                .iter()
                .find(|x| {
                    acc += x.1;
                    acc > half
                })
                .map_or(0.0, |x| x.0);
        }
    }
    extrapolate(&mut out, measured);
    out
}

/// Measure every source's table from its drives (folders, grouped by their source: the parent
/// folder's name), as `rinsw spectra` does.
pub fn measure_sources(dirs: &[PathBuf]) -> Result<SpectraTable, DatasetError> {
    let mut by_source: BTreeMap<String, Vec<Sequence>> = BTreeMap::new();
    for d in dirs {
        let seq = dataset::load(d)?;
        by_source.entry(seq.source.clone()).or_default().push(seq);
    }
    Ok(SpectraTable {
        sources: by_source
            .iter()
            .map(|(source, drives)| measure(source, drives))
            .collect(),
    })
}

/// Measure the spectra of `drives` (one source). Samples are split by the truth's labels
/// ([`LabelConfig::for_sequence`]) into stretches of one state (stopped, or moving in one
/// speed bin) of 2–10 s after the settling time; each band's deviation is the median over the
/// stretches (weighted by length), so that a few loud stops (a car creeping at 0.05 m/s that
/// the INS truth calls stopped, a passenger getting out) do not make every stop loud. A state
/// needs 20 s to be kept.
pub fn measure(source: &str, drives: &[Sequence]) -> SourceSpectra {
    let mut rate_sum = 0.0;
    let mut measured = BANDS.len();
    let mut done: Chunks = Vec::new();
    for seq in drives {
        let (Some(first), Some(last)) = (seq.imu.first(), seq.imu.last()) else {
            continue;
        };
        let rate = (seq.imu.len() as f64 - 1.0) / (last.t - first.t).max(1e-9);
        rate_sum += rate;
        measured = measured.min(measurable(rate));
        let cfg = LabelConfig::for_sequence(seq);
        let labels = ground_truth_labels(seq, &cfg);
        let covered = labelled(seq, &cfg);
        let speed = speeds(seq);
        let mut filters: Vec<Vec<Biquad>> = (0..6)
            .map(|_| BANDS.iter().map(|b| Biquad::band(b.0, b.1, rate)).collect())
            .collect();
        let max_n = (10.0 * rate) as usize;
        let min_n = (2.0 * rate) as usize;
        let close = |c: Option<Chunk>, done: &mut Chunks| {
            if let Some(c) = c.filter(|c| c.n >= min_n) {
                let n = c.n as f64;
                let rms = c.sum2.map(|ch| ch.map(|s| (s / n).sqrt()));
                done.push((c.key, c.n, rms, c.speed / n));
            }
        };
        // Time from which samples count: after a settling time past any change or gap.
        let mut count_from = first.t + SETTLE_S;
        let mut state: Option<(bool, usize)> = None;
        let mut chunk: Option<Chunk> = None;
        for (i, s) in seq.imu.iter().enumerate() {
            if i > 0 && s.t - seq.imu[i - 1].t > 0.1 {
                filters.iter_mut().flatten().for_each(Biquad::reset);
                count_from = s.t + SETTLE_S;
                close(chunk.take(), &mut done);
            }
            let x = [s.gyro.x, s.gyro.y, s.gyro.z, s.acc.x, s.acc.y, s.acc.z];
            let mut y = [[0.0; BANDS.len()]; 6];
            for (c, fs) in filters.iter_mut().enumerate() {
                for (b, f) in fs.iter_mut().enumerate() {
                    y[c][b] = f.step(x[c]);
                }
            }
            let key = if !covered[i] {
                None
            } else if labels.flags[i].vel {
                Some((true, 0))
            } else {
                SPEED_BINS
                    .iter()
                    .rposition(|&lo| speed[i] >= lo)
                    .map(|bin| (false, bin))
            };
            if key != state {
                count_from = count_from.max(s.t + SETTLE_S);
                state = key;
                close(chunk.take(), &mut done);
            }
            let Some(key) = key.filter(|_| s.t >= count_from) else {
                continue;
            };
            let c = chunk.get_or_insert(Chunk {
                key,
                n: 0,
                sum2: [[0.0; BANDS.len()]; 6],
                speed: 0.0,
            });
            c.n += 1;
            c.speed += speed[i];
            for (sc, yc) in c.sum2.iter_mut().zip(&y) {
                for (sb, yb) in sc.iter_mut().zip(yc) {
                    *sb += yb * yb;
                }
            }
            if c.n >= max_n {
                close(chunk.take(), &mut done);
            }
        }
        close(chunk.take(), &mut done);
    }
    let rate_hz = rate_sum / drives.len().max(1) as f64;
    let of = |key: (bool, usize)| -> (f64, Vec<(usize, BandStd)>, f64) {
        let sel: Vec<_> = done.iter().filter(|c| c.0 == key).collect();
        let n: usize = sel.iter().map(|c| c.1).sum();
        let speed = sel.iter().map(|c| c.3 * c.1 as f64).sum::<f64>() / (n.max(1) as f64);
        (
            n as f64 / rate_hz,
            sel.iter().map(|c| (c.1, c.2)).collect(),
            speed,
        )
    };
    let (stopped_s, stops, _) = of((true, 0));
    let stopped =
        (stopped_s >= 20.0).then(|| weighted_median(&stops.iter().collect::<Vec<_>>(), measured));
    let moving = (0..SPEED_BINS.len())
        .filter_map(|bin| {
            let (secs, chunks, speed) = of((false, bin));
            (secs >= 20.0).then(|| MovingSpectrum {
                speed,
                seconds: secs,
                std: weighted_median(&chunks.iter().collect::<Vec<_>>(), measured),
            })
        })
        .collect();
    SourceSpectra {
        source: source.to_string(),
        rate_hz,
        drives: drives.len(),
        stopped_s,
        stopped,
        moving,
    }
}

/// Truth speed (horizontal) at each IMU sample, linear between truth rows.
fn speeds(seq: &Sequence) -> Vec<f64> {
    let gt = &seq.gt;
    let v: Vec<f64> = gt
        .iter()
        .enumerate()
        .map(|(k, g)| {
            if g.v.iter().all(|x| x.is_finite()) {
                g.v.xy().norm()
            } else {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(gt.len() - 1));
                let dt = gt[b].t - gt[a].t;
                if dt > 0.0 {
                    (gt[b].p - gt[a].p).xy().norm() / dt
                } else {
                    0.0
                }
            }
        })
        .collect();
    seq.imu
        .iter()
        .map(|s| {
            let k = gt.partition_point(|g| g.t <= s.t);
            match (k.checked_sub(1), gt.get(k)) {
                (Some(a), Some(b)) => {
                    let w = (s.t - gt[a].t) / (b.t - gt[a].t).max(1e-9);
                    v[a] + w * (v[k] - v[a])
                }
                (Some(a), None) => v[a],
                (None, _) => v.first().copied().unwrap_or(0.0),
            }
        })
        .collect()
}

/// Vibration to play back: an idle set and moving sets (by speed), with gains.
#[derive(Debug, Clone, PartialEq)]
pub struct VibrationSpec {
    pub idle: BandStd,
    /// (speed, band deviations), by increasing speed; at least one.
    pub moving: Vec<(f64, BandStd)>,
}

impl VibrationSpec {
    /// Idle from one source, moving from another (any car can idle like one and ride like
    /// another), each scaled by a gain. `None` if a source lacks that state.
    pub fn from_sources(
        idle: &SourceSpectra,
        idle_gain: f64,
        moving: &SourceSpectra,
        moving_gain: f64,
    ) -> Option<Self> {
        let scale = |s: &BandStd, g: f64| s.map(|ch| ch.map(|v| v * g));
        let idle_std = scale(idle.stopped.as_ref()?, idle_gain);
        let mut m: Vec<(f64, BandStd)> = moving
            .moving
            .iter()
            .map(|b| (b.speed, scale(&b.std, moving_gain)))
            .collect();
        m.sort_by(|a, b| a.0.total_cmp(&b.0));
        (!m.is_empty()).then_some(Self {
            idle: idle_std,
            moving: m,
        })
    }

    /// One measured source's own idle and ride, from the shipped table.
    pub fn builtin(source: &str) -> Option<Self> {
        let table = SpectraTable::builtin();
        let s = table.get(source)?;
        Self::from_sources(s, 1.0, s, 1.0)
    }

    /// Band deviations of the moving set at `speed` (log-linear between bins, clamped).
    fn moving_at(&self, speed: f64) -> BandStd {
        let m = &self.moving;
        let k = m.partition_point(|b| b.0 <= speed);
        if k == 0 {
            return m[0].1;
        }
        if k == m.len() {
            return m[k - 1].1;
        }
        let (s0, a) = &m[k - 1];
        let (s1, b) = &m[k];
        let w = ((speed - s0) / (s1 - s0)).clamp(0.0, 1.0);
        let mut out = *a;
        for (o, (x, y)) in out
            .iter_mut()
            .flatten()
            .zip(a.iter().flatten().zip(b.iter().flatten()))
        {
            *o = (x.max(1e-12).ln() * (1.0 - w) + y.max(1e-12).ln() * w).exp();
        }
        out
    }
}

/// Leakage of the filter bank at `rate`: entry (b, j) is the variance that a unit-variance
/// band-b process shows through band j's filter. The 2nd-order bands overlap, so a process
/// made of band targets measures broader than asked; [`synthesis_gains`] undoes that.
fn leakage(rate: f64, bands: usize) -> Vec<Vec<f64>> {
    let filters: Vec<Biquad> = BANDS
        .iter()
        .take(bands)
        .map(|b| Biquad::band(b.0, b.1, rate))
        .collect();
    // Log-spaced grid from 0.05 Hz to Nyquist (the bands are octaves).
    let n = 4000;
    let (f0, f1) = (0.05f64, 0.5 * rate);
    let grid: Vec<(f64, f64)> = (0..n)
        .map(|k| {
            let f = f0 * (f1 / f0).powf((k as f64 + 0.5) / n as f64);
            // Weight df = f d(ln f).
            (2.0 * std::f64::consts::PI * f / rate, f)
        })
        .collect();
    let pw: Vec<Vec<f64>> = filters
        .iter()
        .map(|h| grid.iter().map(|&(w, _)| h.power(w)).collect())
        .collect();
    let integral = |x: &dyn Fn(usize) -> f64| -> f64 { (0..n).map(|k| x(k) * grid[k].1).sum() };
    (0..bands)
        .map(|b| {
            let own = integral(&|k| pw[b][k]);
            (0..bands)
                .map(|j| integral(&|k| pw[b][k] * pw[j][k]) / own)
                .collect()
        })
        .collect()
}

/// Synthesis deviations per band such that, through the filter bank, the process measures
/// `target` (non-negative least squares on the variances, multiplicative updates).
fn synthesis_gains(target: &[f64], leak: &[Vec<f64>]) -> Vec<f64> {
    let m = target.len();
    let want: Vec<f64> = target.iter().map(|t| t * t).collect();
    let mut s2 = want.clone();
    for _ in 0..500 {
        let got: Vec<f64> = (0..m)
            .map(|j| (0..m).map(|b| s2[b] * leak[b][j]).sum())
            .collect();
        for b in 0..m {
            let num: f64 = (0..m).map(|j| leak[b][j] * want[j]).sum();
            let den: f64 = (0..m).map(|j| leak[b][j] * got[j]).sum();
            if den > 0.0 {
                s2[b] *= num / den;
            }
        }
    }
    s2.iter().map(|v| v.max(0.0).sqrt()).collect()
}

/// The bands below 4 Hz: the body rocking on its suspension (real rotation of the vehicle,
/// which breaks zero angular velocity), as opposed to the mount's structural vibration above.
pub const BODY_BANDS: usize = 3;

/// One sample of vibration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Shake {
    /// ω (rad/s) then a (m/s²), body frame: what the IMU reads on top of the motion.
    pub all: [f64; 6],
    /// The part of ω below 4 Hz ([`BODY_BANDS`]): the body itself rotating.
    pub body_rate: [f64; 3],
}

/// The running vibration source: per channel and band, two unit-deviation band processes
/// (idle, moving) from seeded white noise.
pub struct Vibration {
    spec: VibrationSpec,
    idle: Vec<Vec<Biquad>>,
    moving: Vec<Vec<Biquad>>,
    /// 1 / (output deviation for unit white input) per band.
    norm: Vec<f64>,
    active: usize,
    rng: StdRng,
}

impl Vibration {
    pub fn new(spec: VibrationSpec, rate: f64, seed: u64) -> Self {
        let bank = || -> Vec<Vec<Biquad>> {
            (0..6)
                .map(|_| BANDS.iter().map(|b| Biquad::band(b.0, b.1, rate)).collect())
                .collect()
        };
        let active = measurable(rate);
        let leak = leakage(rate, active);
        let deconvolve = |std: &BandStd, from: usize| -> BandStd {
            let mut out = [[0.0; BANDS.len()]; 6];
            for (o, ch) in out.iter_mut().zip(std) {
                let target: Vec<f64> = (0..active)
                    .map(|b| if b >= from { ch[b] } else { 0.0 })
                    .collect();
                o[..active].copy_from_slice(&synthesis_gains(&target, &leak));
            }
            out
        };
        let spec = VibrationSpec {
            idle: deconvolve(&spec.idle, 0),
            moving: spec
                .moving
                .iter()
                .map(|(v, s)| (*v, deconvolve(s, MOVING_FROM_BAND)))
                .collect(),
        };
        let norm = BANDS
            .iter()
            .take(active)
            .map(|b| 1.0 / Biquad::band(b.0, b.1, rate).white_gain())
            .collect();
        let mut v = Self {
            spec,
            idle: bank(),
            moving: bank(),
            norm,
            active,
            rng: StdRng::seed_from_u64(seed),
        };
        // Start in steady state: run the filters for 10 s of the slowest band's time.
        for _ in 0..(rate * 10.0) as usize {
            v.step(0.0);
        }
        v
    }

    /// The vibration (ω in rad/s, a in m/s², body frame) of the next sample at `speed`.
    /// Draws the same number of normals whatever the speed, so the sequence depends on the
    /// seed only.
    #[allow(clippy::needless_range_loop)] // four arrays indexed alike [channel][band]
    pub fn step(&mut self, speed: f64) -> Shake {
        // Moving from 1 m/s (a car rolling at walking pace already rides its road).
        let u = (speed / 1.0).clamp(0.0, 1.0);
        let alpha = u * u * (3.0 - 2.0 * u);
        let moving = self.spec.moving_at(speed);
        let mut out = Shake::default();
        for c in 0..6 {
            for b in 0..self.active {
                let wi: f64 = self.rng.sample(StandardNormal);
                let wm: f64 = self.rng.sample(StandardNormal);
                let yi = self.idle[c][b].step(wi) * self.norm[b];
                let ym = self.moving[c][b].step(wm) * self.norm[b];
                let y = (1.0 - alpha) * self.spec.idle[c][b] * yi + alpha * moving[c][b] * ym;
                out.all[c] += y;
                if c < 3 && b < BODY_BANDS {
                    out.body_rate[c] += y;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests;
