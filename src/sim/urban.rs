//! A random but seed-deterministic urban drive: a first stop for the filter to initialise on,
//! then blocks of "pull away, cruise, maybe a slope or a bump, maybe turn at a junction, brake
//! to a stop at a light", the kind of drive the paper's KAIST sequences are made of.

use super::scenario::Scenario;
use super::segment::{ScenarioError, Segment};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::f64::consts::{FRAC_PI_2, PI};

/// Length of the first stop, s: the paper needs ≥ 1 s to self-initialise.
const FIRST_STOP: (f64, f64) = (2.0, 5.0);
/// Cruise speed between junctions, m/s (29–54 km/h).
const CRUISE_SPEED: (f64, f64) = (8.0, 15.0);
/// Mean acceleration pulling away and mean deceleration braking, m/s². Peaks are 1.9x and
/// 1.5x the mean (smootherstep and stopping law): at most 2.8 and 2.7 m/s², brisk city driving.
const ACCEL: (f64, f64) = (0.8, 1.5);
const DECEL: (f64, f64) = (1.2, 1.8);
/// Road bumps and undulations: height (m) and length (m). Crossed at cruise speed, they lift
/// |v_up| above 0.1 m/s (z^UP = 0) for a fraction of a second.
const BUMP_HEIGHT: (f64, f64) = (0.015, 0.03);
const BUMP_LENGTH: (f64, f64) = (5.0, 8.0);
/// Speed and lateral acceleration through a 90° junction turn (radius = v²/a_lat ≈ 9–60 m).
const TURN_SPEED: (f64, f64) = (6.0, 11.0);
const TURN_LAT_ACC: (f64, f64) = (2.0, 4.0);
/// Bends of the road taken at cruise speed: angle (deg) and lateral acceleration (m/s²).
/// These are where the slip exceeds 0.1 m/s (z^LAT = 0) most often.
const BEND_ANGLE: (f64, f64) = (15.0, 45.0);
const BEND_LAT_ACC: (f64, f64) = (1.5, 3.5);
/// Shortest speed change before and after a junction turn, s (keeps the jerk moderate).
const MIN_SPEED_CHANGE: f64 = 2.0;
/// Stop length at lights and junctions, s.
const STOP: (f64, f64) = (2.0, 20.0);
/// Shortest final hop (accelerate 4 s, cruise ≥ 1 s, brake 5 s, stop ≥ 2 s), s.
const SHORT_HOP_MIN: f64 = 12.0;

/// An urban drive lasting `duration_s` seconds, random but fully determined by `seed`. Starts
/// with a level stop of at least 2 s and ends stopped.
pub fn urban_drive(duration_s: f64, seed: u64) -> Result<Scenario, ScenarioError> {
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(ScenarioError::BadValue {
            what: "urban drive duration",
            expected: "finite and > 0 s",
            value: duration_s,
        });
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let mut b = Scenario::builder().heading(rng.random_range(-PI..PI));
    b = b.stop(rng.random_range(FIRST_STOP.0..FIRST_STOP.1).min(duration_s));
    let mut grade = 0.0;
    loop {
        let block = random_block(&mut rng, &mut grade);
        let trial = block.iter().fold(b.clone(), |b, s| b.segment(*s));
        if trial.duration() > duration_s {
            break;
        }
        b = trial;
    }
    // A last short hop rather than a long idle end, when there is room for one.
    let rest = duration_s - b.duration();
    if rest >= SHORT_HOP_MIN {
        let cruise = (rest - SHORT_HOP_MIN + 1.0).min(30.0);
        b = b.accelerate_to(6.0, 4.0).cruise(cruise).brake_to_stop(5.0);
    }
    let rest = duration_s - b.duration();
    if rest > 0.0 {
        b = b.stop(rest);
    }
    b.build()
}

fn uniform(rng: &mut StdRng, range: (f64, f64)) -> f64 {
    rng.random_range(range.0..range.1)
}

/// One block from rest to rest. `grade` is the road grade carried between blocks.
fn random_block(rng: &mut StdRng, grade: &mut f64) -> Vec<Segment> {
    use Segment::*;
    let v = uniform(rng, CRUISE_SPEED);
    let mut seg = vec![
        Accelerate {
            to: v,
            duration: v / uniform(rng, ACCEL),
        },
        Cruise {
            duration: rng.random_range(3.0..12.0),
        },
    ];
    let left_or_right =
        |rng: &mut StdRng, angle: f64| if rng.random_bool(0.5) { angle } else { -angle };
    if rng.random_bool(0.35) {
        let angle = uniform(rng, BEND_ANGLE).to_radians();
        let angle = left_or_right(rng, angle);
        let radius = v * v / uniform(rng, BEND_LAT_ACC);
        seg.push(Turn { angle, radius });
        seg.push(Cruise {
            duration: rng.random_range(2.0..8.0),
        });
    }
    if rng.random_bool(0.35) {
        *grade = rng.random_range(-0.06..0.06);
        seg.push(Slope {
            grade: *grade,
            duration: rng.random_range(3.0..6.0),
        });
        seg.push(Cruise {
            duration: rng.random_range(2.0..10.0),
        });
    }
    if rng.random_bool(0.35) {
        seg.push(Bump {
            height: uniform(rng, BUMP_HEIGHT),
            length: uniform(rng, BUMP_LENGTH),
        });
        seg.push(Cruise {
            duration: rng.random_range(2.0..6.0),
        });
    }
    if rng.random_bool(0.7) {
        let vt = uniform(rng, TURN_SPEED).min(v);
        let radius = vt * vt / uniform(rng, TURN_LAT_ACC);
        let angle = left_or_right(rng, FRAC_PI_2);
        seg.push(Accelerate {
            to: vt,
            duration: ((v - vt) / uniform(rng, DECEL)).max(MIN_SPEED_CHANGE),
        });
        seg.push(Turn { angle, radius });
        seg.push(Accelerate {
            to: v,
            duration: ((v - vt) / uniform(rng, ACCEL)).max(MIN_SPEED_CHANGE),
        });
        seg.push(Cruise {
            duration: rng.random_range(3.0..12.0),
        });
    }
    if *grade != 0.0 && rng.random_bool(0.5) {
        *grade = 0.0;
        seg.push(Slope {
            grade: 0.0,
            duration: rng.random_range(3.0..6.0),
        });
    }
    seg.push(Accelerate {
        to: 0.0,
        duration: v / uniform(rng, DECEL),
    });
    seg.push(Stop {
        duration: uniform(rng, STOP),
    });
    seg
}
