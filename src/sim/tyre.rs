//! The slip angle of a cornering car from a brush tyre model: what the simulator's handling
//! drives use instead of the linear slip gain of [`super::VehicleParams`].
//!
//! **Model.** A steady-state single-track ("bicycle") car. Each axle carries the share of the
//! centripetal force that it carries of the weight, so the rear axle's lateral force per load
//! is F_y / F_z = a_lat / g whatever the mass and the centre of gravity. The rear tyres are
//! brush tyres (Fiala, with one friction coefficient for adhesion and sliding):
//!
//! F_y / F_z = μ (3θ − 3θ² + θ³),  θ = c·tan α / (3μ) ≤ 1,
//!
//! c = C_α / F_z the cornering stiffness per load. The force saturates at μ F_z when the whole
//! contact patch slides, at tan α = 3μ/c (9° for c = 17 /rad, μ = 0.9). Inverted in closed
//! form: θ = 1 − (1 − |a_lat| / (μ g))^⅓, so the rear slip angle grows linearly with a_lat at
//! first (α ≈ a_lat / (g c): 0.34°/(m/s²)) and then steeply near the friction limit.
//!
//! **Where the IMU is.** The rear axle slides outward by α. The IMU, a distance `b` ahead of it,
//! also moves with the yaw rate ω = κ s: its body velocity is s (cos α, −sin α) + (0, ω b), so
//!
//! β_IMU = atan2(κ b − sin α, cos α)   (α signed with a_lat, κ the path curvature).
//!
//! At walking pace the first term wins (the IMU's velocity points into the turn, β > 0
//! turning left); at speed the second (the car slides outward, β < 0 turning left). The
//! filter's slip model v_lat = ω_z (d + k v²) is the linear part of the same law, d = b and
//! k = −1/(g c).
//!
//! **Beyond the limit.** The demanded a_lat is capped at [`MAX_GRIP_SHARE`] of μ g, where the
//! inverse is still smooth. A drift past it (the rear stepping out, caught by countersteer) is
//! not a steady state of this model; [`super::Segment::Drift`] prescribes it on top.

/// Demanded lateral acceleration is capped at this share of the friction limit μ g: the inverse
/// model's slope grows without bound at the limit itself.
pub const MAX_GRIP_SHARE: f64 = 0.98;
const G: f64 = 9.80665;

/// The rear axle's brush tyres and the IMU's place ahead of that axle.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tyres {
    /// Cornering stiffness per axle load C_α / F_z, 1/rad. Passenger-car tyres: 12–20.
    pub stiffness_per_load: f64,
    /// Tyre–road friction coefficient: 0.9 dry asphalt, 0.5 wet, 0.1 ice.
    pub mu: f64,
    /// Distance from the rear axle forward to the IMU, m (the rear axle is the point with no
    /// slip at walking pace). Negative: the IMU is behind the axle.
    pub imu_ahead_of_rear_axle_m: f64,
}

impl Default for Tyres {
    /// A compact car on dry asphalt with the IMU under the front seats.
    fn default() -> Self {
        Self {
            stiffness_per_load: 17.0,
            mu: 0.9,
            imu_ahead_of_rear_axle_m: 1.2,
        }
    }
}

impl Tyres {
    /// Another car's: cornering stiffness per load drawn in 12–20 /rad (road tyres) and the
    /// IMU 0.3–2.0 m ahead of the rear axle, on dry asphalt; the same seed, the same car.
    /// The filter's slip model starts from a typical car (17 /rad, the IMU on the axle), so a
    /// drawn car is one it has to learn.
    pub fn drawn(seed: u64) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x0054_5952_4553);
        Self {
            stiffness_per_load: rng.random_range(12.0..=20.0),
            mu: 0.9,
            imu_ahead_of_rear_axle_m: rng.random_range(0.3..=2.0),
        }
    }

    /// Rear-axle slip angle α (rad, signed as `a_lat`: positive turning left) at lateral
    /// acceleration `a_lat` (m/s²).
    pub fn rear_slip(&self, a_lat: f64) -> f64 {
        let share = (a_lat.abs() / (self.mu * G)).min(MAX_GRIP_SHARE);
        let theta = 1.0 - (1.0 - share).cbrt();
        (3.0 * self.mu * theta / self.stiffness_per_load).atan() * a_lat.signum()
    }

    /// Slip angle β of the IMU's velocity (rad, positive to the left of the body x axis) on a
    /// path of curvature `kappa` (1/m, positive turning left) at speed `speed` (m/s).
    pub fn imu_slip(&self, speed: f64, kappa: f64) -> f64 {
        let alpha = self.rear_slip(speed * speed * kappa);
        (kappa * self.imu_ahead_of_rear_axle_m - alpha.sin()).atan2(alpha.cos())
    }

    /// `Some(what, value)` for the first parameter that cannot describe a tyre.
    pub fn invalid(&self) -> Option<(&'static str, f64)> {
        let checks = [
            (
                "tyres.stiffness_per_load",
                self.stiffness_per_load,
                self.stiffness_per_load > 0.0,
            ),
            ("tyres.mu", self.mu, self.mu > 0.0),
            (
                "tyres.imu_ahead_of_rear_axle_m",
                self.imu_ahead_of_rear_axle_m,
                self.imu_ahead_of_rear_axle_m.abs() <= 10.0,
            ),
        ];
        checks
            .into_iter()
            .find(|(_, v, ok)| !(v.is_finite() && *ok))
            .map(|(what, v, _)| (what, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drawn_car_is_a_valid_road_car_and_the_seed_picks_it() {
        let cars: Vec<Tyres> = (0..50).map(Tyres::drawn).collect();
        for t in &cars {
            assert!(t.invalid().is_none(), "{t:?}");
            assert!((12.0..=20.0).contains(&t.stiffness_per_load), "{t:?}");
            assert!((0.3..=2.0).contains(&t.imu_ahead_of_rear_axle_m), "{t:?}");
        }
        assert_eq!(Tyres::drawn(7), Tyres::drawn(7));
        assert_ne!(Tyres::drawn(7), Tyres::drawn(8));
        // The range is used: soft and stiff cars, the IMU near and far from the axle.
        let c: Vec<f64> = cars.iter().map(|t| t.stiffness_per_load).collect();
        let b: Vec<f64> = cars.iter().map(|t| t.imu_ahead_of_rear_axle_m).collect();
        let span = |x: &[f64]| {
            x.iter().copied().fold(f64::MIN, f64::max) - x.iter().copied().fold(f64::MAX, f64::min)
        };
        assert!(span(&c) > 6.0 && span(&b) > 1.2, "{c:?} {b:?}");
    }

    #[test]
    fn the_brush_tyre_is_linear_at_first_and_saturates_at_its_sliding_angle() {
        let t = Tyres::default();
        // Small a_lat: α = a_lat / (g c), to first order.
        let linear = 0.5 / (G * t.stiffness_per_load);
        assert!((t.rear_slip(0.5) / linear - 1.0).abs() < 0.05);
        assert_eq!(t.rear_slip(-0.5), -t.rear_slip(0.5));
        // Monotone, steeper than linear, and at the cap below the full-sliding angle 3μ/c.
        let alphas: Vec<f64> = (0..=40).map(|k| t.rear_slip(0.25 * k as f64)).collect();
        assert!(alphas.windows(2).all(|w| w[1] >= w[0]));
        assert!(t.rear_slip(7.0) > 7.0 / 0.5 * t.rear_slip(0.5));
        let sliding = (3.0 * t.mu / t.stiffness_per_load).atan();
        let at_cap = t.rear_slip(100.0);
        assert!(
            at_cap < sliding && at_cap > 0.6 * sliding,
            "{at_cap} vs {sliding}"
        );
        // Force per load from the forward model at the inverse's α equals a_lat / g.
        for a in [1.0, 4.0, 7.5] {
            let theta = t.stiffness_per_load * t.rear_slip(a).tan() / (3.0 * t.mu);
            let force = t.mu * (3.0 * theta - 3.0 * theta * theta + theta.powi(3));
            assert!((force - a / G).abs() < 1e-12, "{force} vs {}", a / G);
        }
    }

    #[test]
    fn the_imu_points_into_the_turn_at_walking_pace_and_slides_outward_at_speed() {
        let t = Tyres::default();
        let kappa = 1.0 / 30.0;
        // 1 m/s around a 30 m circle: the kinematic term b κ (2.3°), into the turn.
        let slow = t.imu_slip(1.0, kappa);
        assert!(slow > 0.0 && (slow - (t.imu_ahead_of_rear_axle_m * kappa).atan()).abs() < 1e-3);
        // 15 m/s on the same circle (7.5 m/s²): the tyres' slip wins, out of the turn.
        assert!(t.imu_slip(15.0, kappa) < -1f64.to_radians());
        assert_eq!(t.imu_slip(15.0, -kappa), -t.imu_slip(15.0, kappa));
        assert_eq!(t.imu_slip(12.0, 0.0), 0.0);
    }

    #[test]
    fn a_tyre_that_cannot_exist_is_named() {
        let bad = Tyres {
            mu: f64::NAN,
            ..Tyres::default()
        };
        assert_eq!(bad.invalid().map(|b| b.0), Some("tyres.mu"));
        assert_eq!(Tyres::default().invalid(), None);
    }
}
