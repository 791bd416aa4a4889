//! A handling drive: what a slip-angle monitor exists for. Bends taken ever closer to the
//! friction limit, a sustained circle at high lateral acceleration, and a drift, on a car
//! whose slip comes from the brush tyre model ([`super::tyre`]). Random but fully determined by
//! a seed; starts and ends stopped, with stops between the parts for the filter to settle.

use super::scenario::{check_tyres, Scenario};
use super::segment::{ScenarioError, VehicleParams};
use super::tyre::Tyres;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;

/// Lateral accelerations of the bends, as shares of the friction limit μ g, in driving order.
pub const BEND_GRIP: [f64; 6] = [0.3, 0.5, 0.65, 0.75, 0.85, 0.92];
/// Speed through the bends and the circle, m/s.
const SPEED: (f64, f64) = (12.0, 18.0);
/// The sustained circle: share of μ g and number of laps.
const CIRCLE_GRIP: (f64, f64) = (0.8, 0.9);
const CIRCLE_LAPS: f64 = 1.5;
/// The drift: entry speed (m/s), share of μ g, and the peak |β| it reaches in all (deg).
const DRIFT_SPEED: (f64, f64) = (9.0, 12.0);
const DRIFT_GRIP: f64 = 0.9;
const DRIFT_PEAK_DEG: (f64, f64) = (8.0, 10.0);

/// The handling drive of `seed` on `tyres` (the other vehicle constants at their defaults).
pub fn handling_drive(tyres: Tyres, seed: u64) -> Result<Scenario, ScenarioError> {
    // Checked before the drive is laid out: μ sets its radii.
    check_tyres(&tyres)?;
    let mut rng = StdRng::seed_from_u64(seed);
    let limit = tyres.mu * 9.80665;
    let mut side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let vehicle = VehicleParams {
        tyres: Some(tyres),
        ..VehicleParams::default()
    };
    let mut b = Scenario::builder()
        .vehicle(vehicle)
        .heading(rng.random_range(-PI..PI))
        .stop(rng.random_range(3.0..5.0));
    // Warm-up: a straight, a stop (the filter learns its biases at the first stops).
    b = b
        .accelerate_to(rng.random_range(SPEED.0..SPEED.1), 8.0)
        .cruise(rng.random_range(5.0..10.0))
        .brake_to_stop(8.0)
        .stop(rng.random_range(4.0..8.0));
    // Bends, alternating sides, each harder than the one before.
    let v = rng.random_range(SPEED.0..SPEED.1);
    b = b.accelerate_to(v, 8.0).cruise(3.0);
    for grip in BEND_GRIP {
        let radius = v * v / (grip * limit);
        b = b
            .turn(side * rng.random_range(0.5 * PI..0.8 * PI), radius)
            .cruise(rng.random_range(2.0..4.0));
        side = -side;
    }
    b = b.brake_to_stop(8.0).stop(rng.random_range(4.0..8.0));
    // A sustained circle.
    let v = rng.random_range(SPEED.0..SPEED.1);
    let radius = v * v / (rng.random_range(CIRCLE_GRIP.0..CIRCLE_GRIP.1) * limit);
    b = b
        .accelerate_to(v, 8.0)
        .cruise(3.0)
        .turn(side * CIRCLE_LAPS * 2.0 * PI, radius)
        .cruise(3.0)
        .brake_to_stop(8.0)
        .stop(rng.random_range(4.0..8.0));
    // The drift: the rear steps out to a peak |β| of 8–10° in all.
    let v = rng.random_range(DRIFT_SPEED.0..DRIFT_SPEED.1);
    let kappa = DRIFT_GRIP * limit / (v * v);
    let peak = rng
        .random_range(DRIFT_PEAK_DEG.0..DRIFT_PEAK_DEG.1)
        .to_radians();
    let own = tyres.imu_slip(v, side * kappa);
    b = b
        .accelerate_to(v, 6.0)
        .cruise(3.0)
        .drift(side * 0.6 * PI, 1.0 / kappa, -side * peak - own)
        .cruise(3.0)
        .brake_to_stop(6.0)
        .stop(rng.random_range(4.0..8.0));
    b.build()
}
