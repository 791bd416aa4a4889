use super::*;
use crate::eval::kitti::{segment_errors, t_rel};
use crate::eval::traj::bracket;
use approx::assert_abs_diff_eq;
use nalgebra::UnitQuaternion;
use nalgebra::{Isometry3, Translation3};
use proptest::prelude::*;

/// A circle of radius 100 m driven at 10 m/s, heading along the tangent: (t, p, q).
fn circle(t: f64) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let a = 0.1 * t;
    let p = Vector3::new(100.0 * a.sin(), 100.0 * (1.0 - a.cos()), 0.0);
    (p, UnitQuaternion::from_euler_angles(0.0, 0.0, a))
}

fn times(t_end: f64, rate_hz: f64) -> impl Iterator<Item = f64> {
    let n = (t_end * rate_hz).round() as usize;
    (0..=n).map(move |k| k as f64 / rate_hz)
}

fn est_of(ts: impl Iterator<Item = f64>, f: impl Fn(f64) -> TrajPoint) -> Vec<TrajPoint> {
    ts.map(f).collect()
}

fn gt_of(ts: impl Iterator<Item = f64>, attitude: bool) -> Vec<GtSample> {
    ts.map(|t| {
        let (p, q) = circle(t);
        GtSample {
            t,
            p,
            q: attitude.then_some(q),
            v: Vector3::zeros(),
        }
    })
    .collect()
}

fn on_circle(t: f64) -> TrajPoint {
    let (p, q) = circle(t);
    TrajPoint { t, p, q }
}

#[test]
fn identical_trajectories_give_zero_errors() {
    let est = est_of(times(200.0, 100.0), on_circle);
    let gt = gt_of(times(200.0, 100.0), true);
    let m = evaluate(&est, &gt, TRelFrame::Box).expect("matched");
    assert_eq!(m.n_matched, gt.len());
    assert_abs_diff_eq!(m.m_ate_m, 0.0, epsilon = 1e-12);
    assert_abs_diff_eq!(m.aligned_m_ate_m, 0.0, epsilon = 1e-9);
    assert_abs_diff_eq!(m.final_error_m, 0.0, epsilon = 1e-12);
    assert_abs_diff_eq!(
        m.t_rel_pct.expect("2 km with attitude"),
        0.0,
        epsilon = 1e-9
    );
    assert!(m.n_segments > 0);
    assert_abs_diff_eq!(m.duration_s, 200.0, epsilon = 1e-9);
    // 2000 m of arc, sampled as 1 cm chords.
    assert_abs_diff_eq!(m.distance_m, 2000.0, epsilon = 1e-3);
}

#[test]
fn planar_rigid_motion_is_removed_by_alignment_only() {
    let (rot, shift) = (
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        Vector3::new(50.0, -20.0, 0.0),
    );
    let est = est_of(times(200.0, 100.0), |t| {
        let (p, q) = circle(t);
        TrajPoint {
            t,
            p: rot * p + shift,
            q: rot * q,
        }
    });
    let gt = gt_of(times(200.0, 100.0), true);
    let m = evaluate(&est, &gt, TRelFrame::Box).expect("matched");
    assert!(m.m_ate_m > 10.0, "m-ATE {}", m.m_ate_m);
    assert_abs_diff_eq!(m.aligned_m_ate_m, 0.0, epsilon = 1e-6);
    // t_rel compares relative poses, so a global rigid motion does not count either.
    assert_abs_diff_eq!(m.t_rel_pct.expect("t_rel"), 0.0, epsilon = 1e-6);
}

#[test]
fn constant_offset_gives_planar_m_ate_and_3d_final_error() {
    let offset = Vector3::new(3.0, 4.0, 12.0);
    let est = est_of(times(50.0, 100.0), |t| {
        let (p, q) = circle(t);
        TrajPoint {
            t,
            p: p + offset,
            q,
        }
    });
    let m = evaluate(&est, &gt_of(times(50.0, 100.0), true), TRelFrame::Box).expect("matched");
    assert_abs_diff_eq!(m.m_ate_m, 5.0, epsilon = 1e-9);
    assert_abs_diff_eq!(m.aligned_m_ate_m, 0.0, epsilon = 1e-6);
    assert_abs_diff_eq!(m.final_error_m, 13.0, epsilon = 1e-9);
}

#[test]
fn t_rel_of_a_one_percent_scale_error_on_a_500_m_line_is_one_percent() {
    let line = |t: f64, s: f64| Vector3::new(10.0 * s * t, 0.0, 0.0);
    let est = est_of(times(50.0, 100.0), |t| TrajPoint {
        t,
        p: line(t, 1.01),
        q: UnitQuaternion::identity(),
    });
    let gt: Vec<GtSample> = times(50.0, 100.0)
        .map(|t| GtSample {
            t,
            p: line(t, 1.0),
            q: Some(UnitQuaternion::identity()),
            v: Vector3::zeros(),
        })
        .collect();
    let m = evaluate(&est, &gt, TRelFrame::Box).expect("matched");
    // Each segment overshoots its nominal length by at most one 1 m pose step: 1 to 1.01 %.
    let t_rel = m.t_rel_pct.expect("t_rel");
    assert!((0.999..=1.0101).contains(&t_rel), "t_rel {t_rel}");
    // Starts 0..390 for 100 m, ..., 0..90 for 400 m, plus at most one per length where the
    // segment ends exactly on the last pose (a float tie with the devkit's strict >).
    assert!(
        (100..=105).contains(&m.n_segments),
        "{} segments",
        m.n_segments
    );
}

#[test]
fn devkit_segment_rule_is_strictly_beyond_the_length_every_ten_poses() {
    // 201 poses 1.5 m apart (exact in binary): 300 m. A 100 m segment from pose f ends at the
    // first pose with dist > dist[f] + 100, i.e. f + 67 (100.5 m); a 200 m one at f + 134 (201 m).
    let gt: Vec<Isometry3<f64>> = (0..=200)
        .map(|k| {
            Isometry3::from_parts(
                Translation3::new(1.5 * k as f64, 0.0, 0.0),
                UnitQuaternion::identity(),
            )
        })
        .collect();
    let est: Vec<Isometry3<f64>> = (0..=200)
        .map(|k| {
            Isometry3::from_parts(
                Translation3::new(1.01 * 1.5 * k as f64, 0.0, 0.0),
                UnitQuaternion::identity(),
            )
        })
        .collect();
    let errors = segment_errors(&gt, &est);
    // 100 m: starts 0, 10, ..., 130 (14); 200 m: 0, ..., 60 (7); 300 m: none.
    assert_eq!(errors.len(), 21);
    let expected = (14.0 * 0.01 * 100.5 / 100.0 + 7.0 * 0.01 * 201.0 / 200.0) / 21.0;
    assert_abs_diff_eq!(errors.iter().sum::<f64>() / 21.0, expected, epsilon = 1e-12);
}

#[test]
fn sparse_ground_truth_is_matched_by_interpolating_the_estimate() {
    // Estimate at 100 Hz on 0..60 s; GNSS-like truth at 5 Hz, 13 ms off the IMU clock, from
    // before the estimate starts to after it ends.
    let est = est_of(times(60.0, 100.0), on_circle);
    let gt_times = (0..320).map(|k| -1.987 + 0.2 * k as f64);
    let gt = gt_of(gt_times.clone(), false);
    let inside = gt_times.filter(|&t| (0.0..=60.0).contains(&t)).count();
    let m = evaluate(&est, &gt, TRelFrame::Box).expect("matched");
    assert_eq!(m.n_matched, inside);
    // Linear interpolation over 10 ms at 1 m/s² centripetal: ≤ h²/8·|p''| = 1.25e-5 m. The
    // nearest sample (3 ms away at 10 m/s) would be 3 cm off.
    assert!(m.m_ate_m < 2e-5, "m-ATE {}", m.m_ate_m);
    assert_eq!(m.t_rel_pct, None, "no attitude, no t_rel");
    assert_eq!(m.n_segments, 0);
}

#[test]
fn fewer_than_two_matched_rows_give_none() {
    let est = est_of(times(10.0, 100.0), on_circle);
    assert_eq!(
        evaluate(&est, &gt_of([20.0, 30.0].into_iter(), true), TRelFrame::Box),
        None
    );
    assert_eq!(
        evaluate(&est, &gt_of([5.0, 30.0].into_iter(), true), TRelFrame::Box),
        None
    );
    assert_eq!(
        evaluate(&[], &gt_of([1.0, 2.0].into_iter(), true), TRelFrame::Box),
        None
    );
    assert!(
        evaluate(&est, &gt_of([0.0, 10.0].into_iter(), true), TRelFrame::Box).is_some(),
        "span ends included"
    );
}

#[test]
fn non_finite_ground_truth_rows_are_skipped() {
    let est = est_of(times(10.0, 100.0), on_circle);
    let mut gt = gt_of(times(10.0, 10.0), true);
    gt[5].p.x = f64::NAN;
    let m = evaluate(&est, &gt, TRelFrame::Box).expect("matched");
    assert_eq!(m.n_matched, gt.len() - 1);
    assert!(m.m_ate_m.is_finite() && m.m_ate_m < 1e-3);
}

#[test]
fn t_rel_needs_attitude_for_every_row_it_uses() {
    let est = est_of(times(200.0, 100.0), on_circle);
    let mut gt = gt_of(times(200.0, 10.0), true);
    gt[100].q = None;
    assert_eq!(t_rel(&est, &gt), None);
}

#[test]
fn aggregate_weights_by_points_and_segments() {
    let a = Metrics {
        duration_s: 10.0,
        distance_m: 100.0,
        m_ate_m: 1.0,
        aligned_m_ate_m: 0.5,
        final_error_m: 2.0,
        t_rel_pct: Some(1.0),
        n_matched: 100,
        n_segments: 30,
    };
    let b = Metrics {
        m_ate_m: 4.0,
        aligned_m_ate_m: 2.0,
        final_error_m: 6.0,
        t_rel_pct: Some(3.0),
        n_matched: 300,
        n_segments: 10,
        ..a
    };
    let short = Metrics {
        t_rel_pct: None,
        n_segments: 0,
        n_matched: 0,
        ..a
    };
    let all = aggregate(&[a, b, short]).expect("non-empty");
    assert_abs_diff_eq!(
        all.m_ate_m,
        (100.0 * 1.0 + 300.0 * 4.0) / 400.0,
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(
        all.aligned_m_ate_m,
        (100.0 * 0.5 + 300.0 * 2.0) / 400.0,
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(all.final_error_m, (2.0 + 6.0 + 2.0) / 3.0, epsilon = 1e-12);
    assert_abs_diff_eq!(
        all.t_rel_pct.expect("segments"),
        (30.0 + 30.0) / 40.0,
        epsilon = 1e-12
    );
    assert_eq!((all.n_matched, all.n_segments), (400, 40));
    assert_abs_diff_eq!(all.duration_s, 30.0);
    assert_abs_diff_eq!(all.distance_m, 300.0);
    assert_eq!(aggregate(&[]), None);
    assert_eq!(aggregate(&[short]).and_then(|m| m.t_rel_pct), None);
}

#[test]
fn bracket_handles_ends_and_exact_samples() {
    let ts = [0.0, 1.0, 3.0];
    let time = |t: &f64| *t;
    assert_eq!(bracket(&ts, time, 0.0), Some((0, 1, 0.0)));
    assert_eq!(bracket(&ts, time, 2.0), Some((1, 2, 0.5)));
    assert_eq!(bracket(&ts, time, 3.0), Some((2, 2, 0.0)));
    assert_eq!(bracket(&ts, time, 3.5), None);
    assert_eq!(bracket(&ts, time, f64::NAN), None);
    assert_eq!(bracket(&[] as &[f64], time, 0.0), None);
}

proptest! {
    #[test]
    fn fit_se2_recovers_any_planar_rigid_motion(
        pts in prop::collection::vec((-100.0..100.0f64, -100.0..100.0f64), 3..40),
        angle in -3.1..3.1f64,
        tx in -1e3..1e3f64,
        ty in -1e3..1e3f64,
    ) {
        let a: Vec<Vector2<f64>> = pts.iter().map(|&(x, y)| Vector2::new(x, y)).collect();
        let spread = a.iter().map(|p| (p - a[0]).norm()).fold(0.0, f64::max);
        prop_assume!(spread > 1.0);
        let truth = Rotation2::new(angle);
        let b: Vec<Vector2<f64>> = a.iter().map(|p| truth * p + Vector2::new(tx, ty)).collect();
        let (rot, trans) = fit_se2(&a, &b);
        prop_assert!((rot.angle() - angle).abs() < 1e-9);
        prop_assert!((trans - Vector2::new(tx, ty)).norm() < 1e-7);
    }
}

#[test]
fn t_rel_scores_a_vehicle_frame_estimate_against_the_truth_turned_into_the_vehicle_frame() {
    // A straight 600 m at 12 m/s; the truth's box points 0.5° above the direction of travel
    // (vehicle ← box pitch −0.5°), the estimate is the vehicle's exact pose. Against the box
    // as recorded every segment is turned by 0.5°: 0.87 % of its length. In the vehicle frame
    // the estimate is perfect.
    let ts = || times(50.0, 100.0);
    let box_up = UnitQuaternion::from_euler_angles(0.0, (-0.5f64).to_radians(), 0.0);
    let p = |t: f64| Vector3::new(12.0 * t, 0.0, 0.0);
    let est = est_of(ts(), |t| TrajPoint {
        t,
        p: p(t),
        q: UnitQuaternion::identity(),
    });
    let gt: Vec<GtSample> = ts()
        .map(|t| GtSample {
            t,
            p: p(t),
            q: Some(box_up),
            v: Vector3::new(12.0, 0.0, 0.0),
        })
        .collect();
    let as_recorded = evaluate(&est, &gt, TRelFrame::Box).expect("matched");
    let vehicle = evaluate(&est, &gt, TRelFrame::Vehicle).expect("matched");
    let (b, v) = (
        as_recorded.t_rel_pct.expect("t_rel"),
        vehicle.t_rel_pct.expect("t_rel"),
    );
    let turned = 100.0 * 2.0 * (0.25f64).to_radians().sin();
    assert!(
        (b - turned).abs() < 0.01,
        "box frame {b} %, expected {turned} %"
    );
    assert!(v < 1e-6, "vehicle frame {v} %");
    // Positions do not depend on the frame.
    assert_eq!(as_recorded.m_ate_m, vehicle.m_ate_m);
    assert_eq!(as_recorded.final_error_m, vehicle.final_error_m);
}
