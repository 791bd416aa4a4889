//! The "ideal" classical detectors of Table II (paper Sec. VI-D): the window W and threshold γ
//! of a `detector::amvd` channel grid-searched against ground-truth labels, on the evaluated
//! data itself. Offline evaluation only: it scores the batch statistic
//! ([`moving_statistic`], centred window) with `detector::score`'s confusion counts over
//! recorded drives; the streaming detector never needs it.

use super::amvd::{moving_statistic, Alignment, ChannelConfig, Statistic, DEFAULT_MAX_GAP_S};
use super::score::{Confusion, Truth};
use super::Profile;
use crate::dataset::Sequence;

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
mod tests;
