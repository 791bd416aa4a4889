//! The slip angle the gateway reports, against the truth's: β = atan2(v_lat, v_fwd) of the
//! truth's body velocity (its attitude applied to its world velocity), where the truth moves
//! faster than `min_speed` and |β| is below `max_abs_deg` (beyond that the truth itself is a
//! glitch or a manoeuvre no road drive has).
//!
//! The truth's own limits: KITTI's OXTS fuses GNSS and its IMU; its heading and its velocity
//! direction are each good to about 0.1° in steady driving, so a β of that size is at the
//! edge of what it resolves. Its frame is the OXTS's, 0.3–0.7° off the direction of travel in
//! pitch and up to a few tenths in yaw: a constant part of β that a vehicle-frame estimate does
//! not share. "Always zero" is scored alongside, as the baseline a feed must beat.

use crate::dataset::GtSample;
use serde::Serialize;

/// How an estimated slip angle compares with the truth's over a drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SlipScore {
    /// Samples compared.
    pub n: usize,
    pub rmse_deg: f64,
    /// RMSE of "always zero": the truth's RMS slip.
    pub zero_rmse_deg: f64,
    /// Spread of the truth's slip.
    pub truth_sd_deg: f64,
    /// Pearson correlation of estimate and truth.
    pub correlation: f64,
    /// Share of the samples with |error| > 3σ.
    pub outside_3_sigma: f64,
    /// Mean of (error / σ)²: 1 for a consistent σ.
    pub nees: f64,
}

/// Score `est` (time, β, σ_β in rad; NaN where not available) against the truth. `None` when
/// fewer than 100 samples qualify (no attitude in the truth, or a drive that never moves).
pub fn score(
    est: &[(f64, f64, f64)],
    gt: &[GtSample],
    min_speed: f64,
    max_abs_deg: f64,
) -> Option<SlipScore> {
    let mut pairs = Vec::new();
    for g in gt {
        let Some(q) = g.q else { continue };
        let vb = q.inverse() * g.v;
        // (NaN speeds are not faster.)
        if vb.x.is_nan() || vb.x <= min_speed {
            continue;
        }
        let truth = vb.y.atan2(vb.x);
        if truth.to_degrees().abs() >= max_abs_deg {
            continue;
        }
        let i = est.partition_point(|e| e.0 < g.t - 5e-4);
        let Some(&(t, b, s)) = est.get(i) else {
            continue;
        };
        if (t - g.t).abs() < 5e-4 && b.is_finite() && s.is_finite() && s > 0.0 {
            pairs.push((b.to_degrees(), truth.to_degrees(), s.to_degrees()));
        }
    }
    if pairs.len() < 100 {
        return None;
    }
    let n = pairs.len() as f64;
    let mean = |f: &dyn Fn(&(f64, f64, f64)) -> f64| pairs.iter().map(f).sum::<f64>() / n;
    let (me, mt) = (mean(&|p| p.0), mean(&|p| p.1));
    let cov = mean(&|p| (p.0 - me) * (p.1 - mt));
    let (ve, vt) = (mean(&|p| (p.0 - me).powi(2)), mean(&|p| (p.1 - mt).powi(2)));
    Some(SlipScore {
        n: pairs.len(),
        rmse_deg: mean(&|p| (p.0 - p.1).powi(2)).sqrt(),
        zero_rmse_deg: mean(&|p| p.1 * p.1).sqrt(),
        truth_sd_deg: vt.sqrt(),
        correlation: cov / (ve * vt).sqrt().max(f64::MIN_POSITIVE),
        outside_3_sigma: mean(&|p| ((p.0 - p.1).abs() > 3.0 * p.2) as u8 as f64),
        nees: mean(&|p| ((p.0 - p.1) / p.2).powi(2)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    /// A drive at 10 m/s heading east, sliding by `beta(t)`.
    fn truth(beta: impl Fn(f64) -> f64) -> Vec<GtSample> {
        (0..1000)
            .map(|k| {
                let t = k as f64 * 0.01;
                let b = beta(t);
                GtSample {
                    t,
                    p: Vector3::zeros(),
                    q: Some(UnitQuaternion::identity()),
                    v: Vector3::new(10.0 * b.cos(), 10.0 * b.sin(), 0.0),
                }
            })
            .collect()
    }

    #[test]
    fn a_perfect_feed_beats_always_zero_and_a_biased_one_is_scored_as_such() {
        let beta = |t: f64| 0.02 * (t * 1.3).sin();
        let gt = truth(beta);
        let perfect: Vec<_> = gt.iter().map(|g| (g.t, beta(g.t), 0.001)).collect();
        let s = score(&perfect, &gt, 5.0, 5.0).expect("scored");
        assert_eq!(s.n, 1000);
        assert!(s.rmse_deg < 1e-9 && (s.correlation - 1.0).abs() < 1e-9);
        assert!((s.zero_rmse_deg - 0.02f64.to_degrees() / 2f64.sqrt()).abs() < 0.02);
        assert_eq!(s.outside_3_sigma, 0.0);
        // 0.5° off with a σ of 0.1°: correlated still, but every sample outside 3σ.
        let biased: Vec<_> = gt
            .iter()
            .map(|g| (g.t, beta(g.t) + 0.5f64.to_radians(), 0.1f64.to_radians()))
            .collect();
        let s = score(&biased, &gt, 5.0, 5.0).expect("scored");
        assert!((s.rmse_deg - 0.5).abs() < 1e-9);
        assert!((s.correlation - 1.0).abs() < 1e-9);
        assert_eq!(s.outside_3_sigma, 1.0);
        assert!((s.nees - 25.0).abs() < 1e-6);
    }

    #[test]
    fn slow_glitched_or_unmatched_samples_are_left_out() {
        let gt = truth(|t| if t < 5.0 { 0.01 } else { 0.2 }); // 11.5°: a glitch, not slip
        let est: Vec<_> = gt.iter().map(|g| (g.t, 0.01, 0.01)).collect();
        let s = score(&est, &gt, 5.0, 5.0).expect("scored");
        assert_eq!(s.n, 500);
        assert!(
            score(&est, &gt, 20.0, 5.0).is_none(),
            "never faster than 20 m/s"
        );
        let shifted: Vec<_> = est.iter().map(|e| (e.0 + 0.005, e.1, e.2)).collect();
        assert!(
            score(&shifted, &gt, 5.0, 5.0).is_none(),
            "no sample at the truth's times"
        );
    }
}
