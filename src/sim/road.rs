//! Compiled scenarios: each segment becomes a piece holding the road state at its start (speed,
//! heading, grade, the last stop's rocking) and a closed form for the road state inside it,
//! which the vehicle model turns into the true attitude and world velocity.

use super::profile::{self, StopLaw};
use super::segment::{turn_timing, ScenarioError, Segment, VehicleParams};
use nalgebra::{Rotation3, Vector3};

/// Deceleration at the moment the wheels stop, as a multiple of the mean deceleration
/// s₀/T of a [`Segment::Accelerate`] to 0 (see [`StopLaw`]).
const STOP_END_DECEL_RATIO: f64 = 1.0;
/// Highest speed a scenario may ask for, m/s (250 km/h).
const MAX_SPEED: f64 = 70.0;
/// Largest drift slip a scenario may ask for, rad (20°).
const MAX_DRIFT: f64 = 0.349;

/// True attitude (body FLU → world ENU) and world velocity at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub rot: Rotation3<f64>,
    pub v: Vector3<f64>,
}

/// Pitch oscillation started when the wheels stopped at `t_stop` from pitch `theta0`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rock {
    t_stop: f64,
    theta0: f64,
    freq_hz: f64,
    decay_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PieceKind {
    /// Constant speed, straight (also a stop when the speed is 0).
    Hold,
    /// Speed change s0 → s1 by smootherstep.
    Speed { s1: f64 },
    /// Speed s0 → 0 by the stopping law.
    Brake { law: StopLaw },
    /// Signed peak curvature (1/m), ramp duration, and the drift's extra slip (rad, 0 for a
    /// plain turn).
    Turn { kappa: f64, ramp: f64, drift: f64 },
    /// Grade angle gamma0 → gamma1 by smootherstep.
    Slope { gamma1: f64 },
    Bump {
        height: f64,
        length: f64,
        wheelbase: f64,
    },
}

/// A compiled segment: a time interval, the road state at its start and the closed form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Piece {
    t0: f64,
    t1: f64,
    s0: f64,
    psi0: f64,
    gamma0: f64,
    kind: PieceKind,
    /// Latest stop before this piece (its oscillation may still be dying out).
    rock: Option<Rock>,
}

/// The road-level state at an instant, before the vehicle model turns it into (R, v).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Road {
    /// Speed along the road, m/s.
    s: f64,
    /// Longitudinal acceleration ds/dt, m/s².
    a_long: f64,
    /// Heading (yaw), rad, and signed path curvature, 1/m.
    psi: f64,
    kappa: f64,
    /// Road grade angle, rad (nose up positive).
    gamma: f64,
    /// Heave rate over a bump (world z), m/s, and the body pitch it causes, rad.
    heave: f64,
    bump_pitch: f64,
    /// Residual pitch oscillation after the last stop, rad.
    rock: f64,
    /// A drift's slip on top of the tyres', rad: the body yaws by −drift off the path.
    drift: f64,
}

/// Check the segments against each other (stops at rest, turns while moving, finite
/// parameters) and compile them, the vehicle starting at rest on a level road with heading
/// `heading0`. Returns the pieces, ending with an endless hold, and the total duration.
pub(super) fn compile(
    segments: &[Segment],
    heading0: f64,
    vehicle: &VehicleParams,
) -> Result<(Vec<Piece>, f64), ScenarioError> {
    let mut pieces = Vec::with_capacity(segments.len() + 1);
    let mut end = Piece {
        t0: 0.0,
        t1: 0.0,
        s0: 0.0,
        psi0: heading0,
        gamma0: 0.0,
        kind: PieceKind::Hold,
        rock: None,
    };
    for (index, seg) in segments.iter().enumerate() {
        let piece = compile_segment(index, seg, &end, vehicle)?;
        end = piece_end(&piece, vehicle);
        pieces.push(piece);
    }
    let duration = end.t0;
    end.t1 = f64::INFINITY;
    pieces.push(end);
    Ok((pieces, duration))
}

/// Validate one segment against the state `prev_end` (a zero-length piece at the end of the
/// previous one) and build its piece.
fn compile_segment(
    index: usize,
    seg: &Segment,
    prev_end: &Piece,
    vehicle: &VehicleParams,
) -> Result<Piece, ScenarioError> {
    let bad = |what, expected, value| ScenarioError::BadParameter {
        index,
        segment: *seg,
        what,
        expected,
        value,
    };
    let positive = |what, value: f64| {
        if value.is_finite() && value > 0.0 {
            Ok(value)
        } else {
            Err(bad(what, "finite and > 0", value))
        }
    };
    let s0 = prev_end.s0;
    let moving = || {
        if s0 > 0.0 {
            Ok(())
        } else {
            Err(ScenarioError::NotMoving {
                index,
                segment: *seg,
            })
        }
    };
    let kind = match *seg {
        Segment::Stop { duration } => {
            positive("duration", duration)?;
            if s0 != 0.0 {
                return Err(ScenarioError::NotStopped {
                    index,
                    segment: *seg,
                    speed: s0,
                });
            }
            PieceKind::Hold
        }
        Segment::Cruise { duration } => {
            positive("duration", duration)?;
            PieceKind::Hold
        }
        Segment::Accelerate { to, duration } => {
            positive("duration", duration)?;
            if !(to.is_finite() && (0.0..=MAX_SPEED).contains(&to)) {
                return Err(bad("target speed", "in [0, 70] m/s", to));
            }
            match (s0 > 0.0, to > 0.0) {
                (true, false) => PieceKind::Brake {
                    law: StopLaw::new(STOP_END_DECEL_RATIO),
                },
                (false, false) => PieceKind::Hold,
                _ => PieceKind::Speed { s1: to },
            }
        }
        Segment::Turn { angle, radius } | Segment::Drift { angle, radius, .. } => {
            positive("radius", radius)?;
            if !(angle.is_finite() && angle != 0.0 && angle.abs() <= 4.0 * std::f64::consts::PI) {
                return Err(bad("angle", "non-zero, at most 4π rad", angle));
            }
            let drift = match *seg {
                Segment::Drift { slip, .. } => slip,
                _ => 0.0,
            };
            if !(drift.is_finite() && drift.abs() <= MAX_DRIFT) {
                return Err(bad("slip", "at most 20° (0.349 rad)", drift));
            }
            moving()?;
            let (_, ramp) = turn_timing(angle, radius, s0);
            PieceKind::Turn {
                kappa: angle.signum() / radius,
                ramp,
                drift,
            }
        }
        Segment::Slope { grade, duration } => {
            positive("duration", duration)?;
            if !(grade.is_finite() && grade.abs() <= 0.3) {
                return Err(bad("grade", "in [-0.3, 0.3] (rise/run)", grade));
            }
            moving()?;
            PieceKind::Slope {
                gamma1: grade.atan(),
            }
        }
        Segment::Bump { height, length } => {
            positive("length", length)?;
            if !(height.is_finite() && height.abs() <= 0.2) {
                return Err(bad("height", "in [-0.2, 0.2] m", height));
            }
            moving()?;
            PieceKind::Bump {
                height,
                length,
                wheelbase: vehicle.wheelbase,
            }
        }
    };
    let t0 = prev_end.t0;
    Ok(Piece {
        t0,
        t1: t0 + seg.duration(s0, vehicle),
        kind,
        ..*prev_end
    })
}

/// The zero-length piece describing the state at the end of `p`: the start of the next one.
fn piece_end(p: &Piece, vehicle: &VehicleParams) -> Piece {
    let end = p.road_at(p.t1);
    let rock = match p.kind {
        // The deceleration vanishes as the wheels stop: the pitch it held is released.
        PieceKind::Brake { .. } => Some(Rock {
            t_stop: p.t1,
            theta0: vehicle.pitch_gain * end.a_long + end.rock,
            freq_hz: vehicle.rock_freq_hz,
            decay_s: vehicle.rock_decay_s,
        }),
        _ => p.rock,
    };
    let s = match p.kind {
        PieceKind::Brake { .. } => 0.0,
        PieceKind::Speed { s1 } => s1,
        _ => p.s0,
    };
    Piece {
        t0: p.t1,
        t1: p.t1,
        s0: s,
        psi0: end.psi,
        gamma0: end.gamma,
        kind: PieceKind::Hold,
        rock,
    }
}

impl Piece {
    /// The road state at time `t` (closed forms of [`profile`]).
    pub(super) fn road_at(&self, t: f64) -> Road {
        let p = self;
        let tau = t - p.t0;
        let len = p.t1 - p.t0;
        let u = if len.is_finite() && len > 0.0 {
            tau / len
        } else {
            0.0
        };
        let mut r = Road {
            s: p.s0,
            psi: p.psi0,
            gamma: p.gamma0,
            ..Road::default()
        };
        match p.kind {
            PieceKind::Hold => {}
            PieceKind::Speed { s1 } => {
                r.s = p.s0 + (s1 - p.s0) * profile::smootherstep(u);
                r.a_long = (s1 - p.s0) * profile::smootherstep_d(u) / len;
            }
            PieceKind::Brake { law } => {
                r.s = p.s0 * (1.0 - law.h(u));
                r.a_long = -p.s0 * law.h_d(u) / len;
            }
            PieceKind::Turn { kappa, ramp, drift } => {
                let tau = tau.clamp(0.0, len);
                let (w, area) = if tau < ramp {
                    (
                        profile::smootherstep(tau / ramp),
                        ramp * profile::smootherstep_integral(tau / ramp),
                    )
                } else if tau <= len - ramp {
                    (1.0, 0.5 * ramp + (tau - ramp))
                } else {
                    let back = (len - tau) / ramp;
                    (
                        profile::smootherstep(back),
                        (len - ramp) - ramp * profile::smootherstep_integral(back),
                    )
                };
                r.kappa = kappa * w;
                r.psi = p.psi0 + p.s0 * kappa * area;
                // Up over the first third, held, down over the last: C2 at both ends.
                let third = len / 3.0;
                r.drift = drift
                    * profile::smootherstep(tau / third)
                    * profile::smootherstep((len - tau) / third);
            }
            PieceKind::Slope { gamma1 } => {
                r.gamma = p.gamma0 + (gamma1 - p.gamma0) * profile::smootherstep(u);
            }
            PieceKind::Bump {
                height,
                length,
                wheelbase: wb,
            } => {
                // Front wheels reach the bump at τ = 0; the body heaves by the mean wheel lift and
                // pitches by their difference over the wheelbase (no suspension filtering).
                let x_front = p.s0 * tau;
                let (z_f, slope_f) = profile::bump(x_front, height, length);
                let (z_r, slope_r) = profile::bump(x_front - wb, height, length);
                r.heave = 0.5 * p.s0 * (slope_f + slope_r);
                r.bump_pitch = (z_f - z_r) / wb;
            }
        }
        if let Some(rock) = p.rock {
            r.rock = profile::rocking(t - rock.t_stop, rock.theta0, rock.freq_hz, rock.decay_s);
        }
        r
    }
}

/// The motion at time `t` (clamped to ≥ 0) from compiled `pieces` (ending with an endless one).
pub(super) fn motion_at(pieces: &[Piece], vehicle: &VehicleParams, t: f64) -> Motion {
    let t = t.max(0.0);
    let i = pieces
        .partition_point(|p| p.t1 <= t)
        .min(pieces.len().saturating_sub(1));
    match pieces.get(i) {
        Some(p) => body_motion(&p.road_at(t), vehicle),
        None => body_motion(&Road::default(), vehicle),
    }
}

/// Turn the road state into the body attitude and the IMU's world velocity.
fn body_motion(r: &Road, veh: &VehicleParams) -> Motion {
    let a_lat = r.s * r.s * r.kappa;
    let tyre_slip = match &veh.tyres {
        Some(t) => t.imu_slip(r.s, r.kappa),
        None => -veh.slip_gain * a_lat,
    };
    // A drift turns the body off the path by −drift; the velocity keeps the path's direction
    // (the road's heading plus the tyres' slip), so the body sees β = tyre slip + drift.
    let beta = tyre_slip;
    let roll = veh.roll_gain * a_lat;
    let pitch = r.gamma + veh.pitch_gain * r.a_long + r.rock + r.bump_pitch;
    // Rotation about body y (left) by +θ lowers the nose, hence the minus signs.
    let rot = Rotation3::from_euler_angles(roll, -pitch, r.psi - r.drift);
    let road = Rotation3::from_euler_angles(0.0, -r.gamma, r.psi);
    let v = road * Vector3::new(r.s * beta.cos(), r.s * beta.sin(), 0.0)
        + Vector3::new(0.0, 0.0, r.heave);
    Motion { rot, v }
}
