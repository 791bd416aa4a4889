//! The frame a truth's attitude is scored in.
//!
//! The gateway reports the vehicle's attitude: the frame whose x axis is the direction of
//! travel, in which y_lat and y_up hold, through the mounting it estimates (#14). A truth
//! gives the attitude of its own box instead: KITTI's and comma2k19's are their INS's, and an
//! INS is no more square to the car than any IMU. On KITTI the truth's own velocity, in its
//! own frame, points 0.3–0.7° above the box's x axis (odometry seq 04, 05, 09: 0.32, 0.71,
//! 0.62°; yaw within 0.1°), and the filter's mounting estimate, from the IMU alone, finds the
//! same pitch (0.26, 0.78, 0.66°; `tests/truth_frame_kitti.rs`).
//!
//! t_rel (the KITTI devkit) expresses each segment in the frame of its first pose, so a fixed
//! difference of δ between the two frames turns every segment by δ and adds up to δ (in rad)
//! of relative error: 0.5° is 0.9 % of every segment, the size of the figures t_rel is read
//! for. The pair of frames compared is therefore a choice ([`TRelFrame`]):
//! - `Vehicle`, the default of every table: the estimate's vehicle attitude (what the gateway
//!   reports) against the truth turned into the vehicle frame. [`vehicle_in_truth_body`] finds
//!   the direction of travel in the truth's body frame from the truth alone (never from the
//!   estimate), and each truth attitude R_WO becomes R_WO R_OV.
//! - `Imu`: the estimate's IMU attitude against the truth as recorded: the convention of the
//!   paper and of AI-IMU, right where the truth is the IMU's own (KITTI's OXTS is both), not
//!   for an IMU turned away from its truth (`eval --mount-imu`).
//! - `Box`: the vehicle attitude against the truth as recorded, which mixes the two frames:
//!   what the tables did before this choice existed, kept to reproduce their figures.
//!
//! Positions, and so m-ATE, aligned m-ATE and the final error, do not depend on the choice.

use crate::dataset::GtSample;
use nalgebra::{UnitQuaternion, Vector3};

/// Which attitudes t_rel compares (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TRelFrame {
    /// The estimate's vehicle attitude against the truth turned into the vehicle frame.
    #[default]
    Vehicle,
    /// The estimate's IMU attitude against the truth as recorded.
    Imu,
    /// The estimate's vehicle attitude against the truth as recorded.
    Box,
}

crate::named!(TRelFrame, "t_rel frame", [Vehicle => "vehicle", Imu => "imu", Box => "box"]);

impl TRelFrame {
    /// Whether the estimate's attitude to score is the IMU's (else the vehicle's).
    pub fn imu_attitude(self) -> bool {
        self == Self::Imu
    }
}

/// Truth rows below this speed do not say where the vehicle points, m/s: at walking pace the
/// INS's velocity noise (a few cm/s) is a degree of direction.
pub const MIN_SPEED_MPS: f64 = 5.0;

/// Rows needed at speed for a direction of travel (1 s of KITTI's 100 Hz truth, 5 s of
/// comma2k19's 20 Hz); fewer leave the truth's frame as it is.
pub const MIN_ROWS: usize = 100;

/// R_OV: the vehicle frame in the truth's body frame, from the truth's own velocity. Its x axis
/// is the median direction of the body-frame velocity (pitch and yaw medians apart) over the
/// rows at speed with a finite velocity and an attitude; medians, so that turns (slip),
/// braking (dive) and reversing do not move it. Roll is left as it is: a velocity does not show it. `None`
/// when fewer than [`MIN_ROWS`] rows qualify.
pub fn vehicle_in_truth_body(gt: &[GtSample]) -> Option<UnitQuaternion<f64>> {
    let body: Vec<Vector3<f64>> = gt
        .iter()
        .filter_map(|g| {
            let q = g.q?;
            let finite = g.v.iter().all(|x| x.is_finite());
            (finite && g.v.norm() >= MIN_SPEED_MPS).then(|| q.inverse_transform_vector(&g.v))
        })
        .collect();
    if body.len() < MIN_ROWS {
        return None;
    }
    // Yaws are taken about the mean direction, so that they do not wrap at ±180°: a box
    // mounted facing backwards, or a car reversing at speed for a while, stays in one piece.
    let mean: Vector3<f64> = body.iter().map(|b| b.normalize()).sum();
    let y0 = mean.y.atan2(mean.x);
    let (mut pitch, mut yaw): (Vec<f64>, Vec<f64>) = body
        .iter()
        .map(|b| {
            let d = b.y.atan2(b.x) - y0;
            (b.z.atan2(b.x.hypot(b.y)), d.sin().atan2(d.cos()))
        })
        .unzip();
    let (p, y) = (median(&mut pitch), y0 + median(&mut yaw));
    // Rz(y)·Ry(−p) takes x to (cos p cos y, cos p sin y, sin p), the direction of travel.
    Some(UnitQuaternion::from_euler_angles(0.0, -p, y))
}

fn median(x: &mut [f64]) -> f64 {
    x.sort_by(f64::total_cmp);
    let n = x.len();
    if n % 2 == 1 {
        x[n / 2]
    } else {
        0.5 * (x[n / 2 - 1] + x[n / 2])
    }
}

/// `gt` with its attitudes as `frame` scores them: turned into the vehicle frame for
/// [`TRelFrame::Vehicle`], as recorded otherwise (rows without attitude are left as they are).
pub fn truth_for(gt: &[GtSample], frame: TRelFrame) -> Vec<GtSample> {
    let turn = match frame {
        TRelFrame::Box | TRelFrame::Imu => None,
        TRelFrame::Vehicle => vehicle_in_truth_body(gt),
    };
    gt.iter()
        .map(|g| GtSample {
            q: g.q.map(|q| turn.map_or(q, |r| q * r)),
            ..*g
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A straight drive at `speed` along world x whose box is turned by `box_rpy` from the
    /// vehicle (box ← vehicle), with every `turn_every`-th row in a 10° slide.
    fn drive(
        box_rpy: (f64, f64, f64),
        speed: f64,
        rows: usize,
        turn_every: usize,
    ) -> Vec<GtSample> {
        let r_vo = UnitQuaternion::from_euler_angles(box_rpy.0, box_rpy.1, box_rpy.2).inverse();
        (0..rows)
            .map(|k| {
                let slide = turn_every > 0 && k % turn_every == 0;
                let heading = if slide { 10f64.to_radians() } else { 0.0 };
                // World ← vehicle: the vehicle points along x, except while sliding.
                let q_wv = UnitQuaternion::from_euler_angles(0.0, 0.0, heading);
                GtSample {
                    t: k as f64 * 0.1,
                    p: Vector3::new(speed * 0.1 * k as f64, 0.0, 0.0),
                    v: Vector3::new(speed, 0.0, 0.0),
                    q: Some(q_wv * r_vo.inverse()),
                }
            })
            .collect()
    }

    #[test]
    fn the_direction_of_travel_is_found_in_a_turned_box_despite_slides() {
        // The box is pitched up 0.5° and yawed −0.2° from the vehicle (vehicle ← box), one row
        // in five slides by 10° (more than a car's turns do): the medians hold.
        let (pitch, yaw) = (0.5f64.to_radians(), (-0.2f64).to_radians());
        let gt = drive((0.3f64.to_radians(), pitch, yaw), 12.0, 400, 5);
        let r_ov = vehicle_in_truth_body(&gt).expect("enough rows at speed");
        // In the box, the vehicle's x (the direction of travel) is the box-frame velocity.
        let d = r_ov * Vector3::x();
        let want = gt[1]
            .q
            .expect("attitude")
            .inverse_transform_vector(&gt[1].v)
            .normalize();
        assert!((d - want).norm() < 1e-9, "{d} vs {want}");
        // The turned truth's body-frame velocity has no lateral or vertical part.
        let turned = truth_for(&gt, TRelFrame::Vehicle);
        let body = turned[1]
            .q
            .expect("attitude")
            .inverse_transform_vector(&turned[1].v);
        assert!(body.y.abs() < 1e-9 && body.z.abs() < 1e-9, "{body}");
        // Positions, velocities and times are untouched; `Box` and `Imu` change nothing.
        assert!(turned
            .iter()
            .zip(&gt)
            .all(|(a, b)| a.t == b.t && a.p == b.p && a.v == b.v));
        assert_eq!(truth_for(&gt, TRelFrame::Box), gt);
        assert_eq!(truth_for(&gt, TRelFrame::Imu), gt);
    }

    #[test]
    fn a_box_facing_backwards_is_turned_round_in_one_piece() {
        // Yawed 180° from the vehicle, with the velocity 0.1° left and right of its axis on
        // alternate rows: the body-frame yaws are +179.9° and −179.9°, whose plain median
        // (of an even count) is 0°, the box's own x axis: backwards.
        let mut gt = drive((0.0, 0.0, std::f64::consts::PI), 12.0, 400, 0);
        for (k, g) in gt.iter_mut().enumerate() {
            let side = if k % 2 == 0 { 0.1f64 } else { -0.1 }.to_radians();
            g.v = UnitQuaternion::from_euler_angles(0.0, 0.0, side) * g.v;
        }
        let turned = truth_for(&gt, TRelFrame::Vehicle);
        for g in [&turned[0], &turned[1]] {
            let body = g.q.expect("attitude").inverse_transform_vector(&g.v);
            assert!(body.x > 11.99 && body.y.abs() < 0.03, "{body}");
        }
    }

    #[test]
    fn too_few_rows_at_speed_or_no_attitude_leave_the_truth_as_recorded() {
        let slow = drive((0.0, 0.01, 0.01), MIN_SPEED_MPS - 0.5, 400, 0);
        assert!(vehicle_in_truth_body(&slow).is_none());
        assert_eq!(truth_for(&slow, TRelFrame::Vehicle), slow);
        let short = drive((0.0, 0.01, 0.01), 12.0, MIN_ROWS - 1, 0);
        assert!(vehicle_in_truth_body(&short).is_none());
        let mut blind = drive((0.0, 0.01, 0.01), 12.0, 400, 0);
        blind.iter_mut().for_each(|g| g.q = None);
        assert!(vehicle_in_truth_body(&blind).is_none());
        // A NaN velocity row is skipped, not propagated.
        let mut holes = drive((0.0, 0.01, 0.01), 12.0, 400, 0);
        holes[7].v = Vector3::new(f64::NAN, 0.0, 0.0);
        let r = vehicle_in_truth_body(&holes).expect("enough rows");
        assert!(r.coords.iter().all(|x| x.is_finite()));
    }
}
