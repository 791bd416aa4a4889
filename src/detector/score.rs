//! Detector scoring against ground-truth labels (paper Sec. VI-D, Table II): per-profile
//! confusion counts, precision and recall, and the table that compares detectors.
//!
//! The positive class of a profile is "the profile holds" (z_n = 1: the car stands still, does
//! not turn, ...), so a false positive is a false alarm, the error that hurts the filter (paper
//! Sec. IV-A), and precision is the number to watch.
//!
//! Only samples that carry a label count. A sample is skipped when the truth does not cover it
//! ([`Truth::labelled`]: outside the truth's span or in a long truth gap, where the labels hold
//! [`MotionFlags::NONE`] as "unknown"), and a whole sequence is skipped for a profile its truth
//! cannot label (`Labels::available`: WID has no attitude, hence no z^ANG, z^LAT, z^UP).

use super::{Detector, Profile, Scores, Thresholds};
use crate::dataset::labels::{ground_truth_labels, labelled, LabelConfig, Labels};
use crate::dataset::Sequence;
use crate::nav::imu::{ImuSample, MotionFlags};
use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign};

/// Confusion counts of one profile; positive = the profile holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    pub tp: u64,
    pub fp: u64,
    pub tn: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
}

impl Confusion {
    /// Count one sample.
    pub fn count(&mut self, predicted: bool, truth: bool) {
        match (predicted, truth) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, false) => self.tn += 1,
            (false, true) => self.fn_ += 1,
        }
    }

    /// Number of samples counted.
    pub fn total(&self) -> u64 {
        self.tp + self.fp + self.tn + self.fn_
    }

    /// TP / (TP + FP); NaN when nothing was detected.
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }

    /// TP / (TP + FN); NaN when the truth has no positive.
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// F1 = 2 TP / (2 TP + FP + FN), the harmonic mean of precision and recall; NaN when there
    /// is neither a positive nor a detection (every counted sample is a true negative).
    pub fn f1(&self) -> f64 {
        ratio(2 * self.tp, 2 * self.tp + self.fp + self.fn_)
    }
}

fn ratio(num: u64, den: u64) -> f64 {
    if den == 0 {
        f64::NAN
    } else {
        num as f64 / den as f64
    }
}

impl AddAssign for Confusion {
    fn add_assign(&mut self, o: Self) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.tn += o.tn;
        self.fn_ += o.fn_;
    }
}

impl Add for Confusion {
    type Output = Confusion;
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}

impl std::iter::Sum for Confusion {
    fn sum<I: Iterator<Item = Confusion>>(iter: I) -> Self {
        iter.fold(Confusion::default(), Add::add)
    }
}

/// Confusion of `profile` between detector flags and truth, over the samples where
/// `labelled` is true. The three slices are aligned sample by sample.
///
/// # Panics
/// When the slices differ in length (a caller bug: flags of another sequence).
pub fn confusion(
    pred: &[MotionFlags],
    truth: &[MotionFlags],
    labelled: &[bool],
    profile: Profile,
) -> Confusion {
    assert!(
        pred.len() == truth.len() && truth.len() == labelled.len(),
        "confusion: {} predictions, {} labels, {} mask entries",
        pred.len(),
        truth.len(),
        labelled.len()
    );
    let mut c = Confusion::default();
    for ((p, t), _) in pred
        .iter()
        .zip(truth)
        .zip(labelled)
        .filter(|(_, &is_labelled)| is_labelled)
    {
        c.count(profile.get(*p), profile.get(*t));
    }
    c
}

/// The flags `detector` gives over `imu` (reset first), thresholded with `thresholds`.
pub fn predict(
    detector: &mut dyn Detector,
    imu: &[ImuSample],
    thresholds: &Thresholds,
) -> Vec<MotionFlags> {
    score_all(detector, imu)
        .iter()
        .map(|s| thresholds.flags(s))
        .collect()
}

/// The raw scores `detector` gives over `imu` (reset first), one per sample.
pub fn score_all(detector: &mut dyn Detector, imu: &[ImuSample]) -> Vec<Scores> {
    detector.reset();
    imu.iter().map(|s| detector.step(s)).collect()
}

/// The decision thresholds of a sweep: 0.05 to 0.95 in steps of 0.05, then 0.98 and 0.99.
pub fn sweep_thresholds() -> Vec<f32> {
    (1..=19)
        .map(|k| k as f32 / 20.0)
        .chain([0.98, 0.99])
        .collect()
}

/// The best precision reached at a recall of at least `min_recall` in a sweep (pairs of
/// threshold and confusion), with its threshold; `None` when no threshold gets there.
pub fn best_precision(points: &[(f32, Confusion)], min_recall: f64) -> Option<(f32, Confusion)> {
    points
        .iter()
        .filter(|(_, c)| c.recall() >= min_recall && c.precision().is_finite())
        .max_by(|a, b| a.1.precision().total_cmp(&b.1.precision()))
        .copied()
}

/// The ground truth of one sequence as scoring needs it: the labels and which samples they
/// cover.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub labels: Labels,
    /// Per IMU sample: the truth covers it (see [`labelled`]).
    pub labelled: Vec<bool>,
}

impl Truth {
    /// Labels and coverage of `seq` with the label configuration `cfg` (usually
    /// [`LabelConfig::for_sequence`]).
    pub fn of(seq: &Sequence, cfg: &LabelConfig) -> Self {
        Self {
            labels: ground_truth_labels(seq, cfg),
            labelled: labelled(seq, cfg),
        }
    }

    /// The same truth scoring only the samples from `first` on (none when `None`): e.g. from
    /// where the pipeline had seen the IMU at rest.
    pub fn from_sample(&self, first: Option<usize>) -> Self {
        let first = first.unwrap_or(self.labelled.len());
        let mut t = self.clone();
        t.labelled.iter_mut().take(first).for_each(|c| *c = false);
        t
    }

    /// Whether sample `i` counts for `profile`: the truth covers it and can label the profile.
    pub fn scored(&self, i: usize, profile: Profile) -> bool {
        profile.get(self.labels.available) && self.labelled.get(i).copied().unwrap_or(false)
    }

    /// Confusion of `profile` for detector flags `pred` (one per IMU sample); all zero when the
    /// truth cannot label the profile.
    ///
    /// # Panics
    /// When `pred` has not one entry per label.
    pub fn confusion(&self, pred: &[MotionFlags], profile: Profile) -> Confusion {
        if !profile.get(self.labels.available) {
            assert_eq!(pred.len(), self.labels.flags.len(), "one flag per sample");
            return Confusion::default();
        }
        confusion(pred, &self.labels.flags, &self.labelled, profile)
    }

    /// The flags of a detector that knows the truth but, like the LSTM, decides once per block
    /// of `block` samples, at the block's last sample, and holds that decision until the next
    /// block ends (nothing before the first). Its score is what the block rate alone costs:
    /// each stop's start and end is late by up to a block. Where stops last a few seconds, as
    /// in the held-out KITTI drives, that alone keeps zero-velocity precision near 0.99
    /// (models/README.md). Not a bound for labels that flicker within a block (z^ANG): there
    /// a detector that does not follow them scores better than holding them.
    pub fn held(&self, block: usize) -> Vec<MotionFlags> {
        let block = block.max(1);
        let mut now = MotionFlags::NONE;
        let mut out = Vec::with_capacity(self.labels.flags.len());
        for (i, f) in self.labels.flags.iter().enumerate() {
            if (i + 1) % block == 0 {
                now = *f;
            }
            out.push(now);
        }
        out
    }

    /// Confusion of `profile` at each of `thresholds`, from the detector's raw `scores` (one
    /// per IMU sample): a sample is detected when its score reaches the threshold, as in
    /// [`Thresholds::flags`]. All zero when the truth cannot label the profile.
    ///
    /// # Panics
    /// When `scores` has not one entry per label.
    pub fn sweep(&self, scores: &[Scores], profile: Profile, thresholds: &[f32]) -> Vec<Confusion> {
        assert_eq!(
            scores.len(),
            self.labels.flags.len(),
            "one score per sample"
        );
        let mut out = vec![Confusion::default(); thresholds.len()];
        if !profile.get(self.labels.available) {
            return out;
        }
        let k = profile.index();
        for (i, (s, t)) in scores.iter().zip(&self.labels.flags).enumerate() {
            if !self.labelled[i] {
                continue;
            }
            for (c, &th) in out.iter_mut().zip(thresholds) {
                c.count(s.0[k] >= th, profile.get(*t));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vel(b: bool) -> MotionFlags {
        MotionFlags {
            vel: b,
            ..MotionFlags::NONE
        }
    }

    fn flags(bits: &[u8]) -> Vec<MotionFlags> {
        bits.iter().map(|&b| vel(b == 1)).collect()
    }

    #[test]
    fn confusion_counts_by_hand() {
        //            TP TP FP FN TN TN TN FN TP
        let pred = flags(&[1, 1, 1, 0, 0, 0, 0, 0, 1]);
        let truth = flags(&[1, 1, 0, 1, 0, 0, 0, 1, 1]);
        let c = confusion(&pred, &truth, &[true; 9], Profile::Vel);
        assert_eq!(
            c,
            Confusion {
                tp: 3,
                fp: 1,
                tn: 3,
                fn_: 2
            }
        );
        assert_eq!(c.total(), 9);
        assert!((c.precision() - 0.75).abs() < 1e-12);
        assert!((c.recall() - 0.6).abs() < 1e-12);
        // 2·3 / (2·3 + 1 + 2) = 2/3 = harmonic mean of 0.75 and 0.6.
        assert!((c.f1() - 2.0 / 3.0).abs() < 1e-12);
        // Another profile reads another flag: all false here, so all true negatives.
        let ang = confusion(&pred, &truth, &[true; 9], Profile::Ang);
        assert_eq!(ang.tn, 9);
        assert!(ang.precision().is_nan() && ang.recall().is_nan() && ang.f1().is_nan());
    }

    #[test]
    fn truth_held_per_block_is_late_by_up_to_a_block() {
        // Stopped for samples 25..75 of 100; decisions at samples 9, 19, ..., 99.
        let truth = Truth {
            labels: Labels {
                flags: (0..100).map(|i| vel((25..75).contains(&i))).collect(),
                available: vel(true),
            },
            labelled: vec![true; 100],
        };
        let held = truth.held(10);
        let on: Vec<usize> = (0..100).filter(|&i| held[i].vel).collect();
        // First decided at 29 (the block 20..29 ends stopped), last held through 78.
        assert_eq!(on, (29..79).collect::<Vec<_>>());
        assert_eq!(
            truth.confusion(&held, Profile::Vel),
            Confusion {
                tp: 46,
                fp: 4,
                tn: 46,
                fn_: 4
            }
        );
        // A block of one sample is the truth itself.
        assert_eq!(truth.held(1), truth.labels.flags);
        assert_eq!(truth.held(0), truth.labels.flags);
    }

    #[test]
    fn truth_from_a_sample_on_scores_only_the_rest() {
        // Stopped for samples 25..75 of 100; a detector that flags everything.
        let truth = Truth {
            labels: Labels {
                flags: (0..100).map(|i| vel((25..75).contains(&i))).collect(),
                available: vel(true),
            },
            labelled: vec![true; 100],
        };
        let all = vec![vel(true); 100];
        let c = truth.from_sample(Some(50)).confusion(&all, Profile::Vel);
        assert_eq!((c.tp, c.fp, c.tn, c.fn_), (25, 25, 0, 0));
        assert_eq!(truth.from_sample(Some(0)), truth);
        assert_eq!(
            truth
                .from_sample(None)
                .confusion(&all, Profile::Vel)
                .total(),
            0
        );
    }

    #[test]
    fn unlabelled_and_unavailable_samples_are_excluded() {
        let pred = flags(&[1, 1, 0, 0]);
        let truth = flags(&[1, 0, 1, 0]);
        let mask = [true, false, false, true];
        let c = confusion(&pred, &truth, &mask, Profile::Vel);
        assert_eq!(
            c,
            Confusion {
                tp: 1,
                fp: 0,
                tn: 1,
                fn_: 0
            }
        );

        let labels = Labels {
            flags: truth.clone(),
            available: MotionFlags {
                vel: true,
                ..MotionFlags::NONE
            },
        };
        let t = Truth {
            labels,
            labelled: mask.to_vec(),
        };
        assert_eq!(t.confusion(&pred, Profile::Vel), c);
        // WID-like: no attitude truth, so z^ANG is not scored at all.
        assert_eq!(t.confusion(&pred, Profile::Ang), Confusion::default());
        assert!(t.scored(0, Profile::Vel) && !t.scored(1, Profile::Vel));
        assert!(!t.scored(0, Profile::Ang) && !t.scored(99, Profile::Vel));
    }

    #[test]
    #[should_panic(expected = "confusion: 2 predictions, 3 labels")]
    fn misaligned_inputs_are_a_bug() {
        confusion(
            &flags(&[1, 0]),
            &flags(&[1, 0, 1]),
            &[true; 3],
            Profile::Vel,
        );
    }

    #[test]
    fn profiles_round_trip_their_names() {
        for p in Profile::ALL {
            assert_eq!(p.short().parse::<Profile>(), Ok(p));
            assert_eq!(
                serde_json::to_string(&p).ok(),
                Some(format!("\"{}\"", p.short()))
            );
            let z = MotionFlags::from_bits(1 << p.index());
            assert!(Profile::ALL.iter().all(|&q| q.get(z) == (q == p)));
        }
        assert!("zupt".parse::<Profile>().is_err());
    }

    /// Replays fixed scores (for the sweep test).
    struct Fixed(Vec<f32>, usize);

    impl Detector for Fixed {
        fn kind(&self) -> crate::detector::DetectorKind {
            crate::detector::DetectorKind::Oracle
        }
        fn step(&mut self, _s: &ImuSample) -> Scores {
            let v = self.0[self.1 % self.0.len()];
            self.1 += 1;
            Scores([v, 0.0, 0.0, 0.0])
        }
        fn reset(&mut self) {
            self.1 = 0;
        }
    }

    #[test]
    fn a_sweep_agrees_with_thresholding_at_each_point() {
        let truth_bits = [1u8, 1, 1, 0, 0, 1, 0, 0, 1, 0];
        let scores = vec![0.99, 0.6, 0.2, 0.7, 0.05, 0.95, 0.3, 0.5, 0.98, 0.0];
        let mut labels = Labels {
            flags: flags(&truth_bits),
            available: MotionFlags {
                vel: true,
                ..MotionFlags::NONE
            },
        };
        labels.flags[9] = MotionFlags::NONE;
        let truth = Truth {
            labels,
            labelled: (0..10).map(|i| i != 4).collect(),
        };
        let imu: Vec<ImuSample> = (0..10)
            .map(|k| ImuSample::new(k as f64 * 0.01, Default::default(), Default::default()))
            .collect();
        let mut det = Fixed(scores, 0);
        let raw = score_all(&mut det, &imu);
        let grid = sweep_thresholds();
        assert_eq!(grid.len(), 21);
        let swept = truth.sweep(&raw, Profile::Vel, &grid);
        for (&th, c) in grid.iter().zip(&swept) {
            let th4 = Thresholds {
                vel: th,
                ..Thresholds::default()
            };
            let want = truth.confusion(&predict(&mut det, &imu, &th4), Profile::Vel);
            assert_eq!(*c, want, "threshold {th}");
            assert_eq!(c.total(), 9, "sample 4 is not labelled");
        }
        // Unavailable profile: all zero.
        assert!(truth
            .sweep(&raw, Profile::Ang, &grid)
            .iter()
            .all(|c| c.total() == 0));
        // The grid holds 0.95 exactly (as the literal): the score 0.95 is detected at 0.95.
        let at95 = grid
            .iter()
            .position(|&t| t == 0.95)
            .expect("0.95 in the grid");
        assert_eq!((swept[at95].tp, swept[at95].fp), (3, 0));
        // Recall ≥ 0.8 needs 4 of the 5 positives, so a threshold of 0.6 or below.
        let points: Vec<(f32, Confusion)> = grid.iter().copied().zip(swept).collect();
        let (th, c) = best_precision(&points, 0.8).expect("reachable");
        assert!(th <= 0.6 + 1e-6 && c.recall() >= 0.8, "{th} {c:?}");
        assert!(best_precision(&points, 1.01).is_none());
    }
}
