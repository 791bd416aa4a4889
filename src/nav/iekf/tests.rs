//! F, G and H checked against the error dynamics and the measurement functions they linearise,
//! and the block-structured covariance products against the dense reference.

use super::*;
use crate::nav::lie::Se23;
use approx::assert_relative_eq;
use nalgebra::SVector;

fn state() -> NavState {
    NavState {
        chi: Se23::new(
            So3::exp(&Vector3::new(0.05, -0.03, 1.2)),
            Vector3::new(8.0, -3.0, 0.4),
            Vector3::new(120.0, -45.0, 3.0),
        ),
        gyro_bias: Vector3::new(0.002, -0.001, 0.003),
        acc_bias: Vector3::new(0.05, -0.02, 0.03),
        mount: So3::exp(&Vector3::new(0.02, -0.03, 0.05)),
        slip: SlipModel {
            lever: 0.7,
            compliance: -0.005,
        },
    }
}

fn input() -> ImuInput {
    ImuInput {
        gyro: Vector3::new(0.01, -0.02, 0.3),
        acc: Vector3::new(0.8, 0.5, 9.9),
    }
}

fn random_spd(seed: u64) -> Cov {
    // A deterministic, well-conditioned SPD matrix: L Lᵀ + I.
    let mut s = seed;
    let l = Cov::from_fn(|_, _| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.2
    });
    l * l.transpose() + Cov::identity() * 1e-2
}

fn all_flag_sets() -> Vec<MotionFlags> {
    (0..16).map(MotionFlags::from_bits).collect()
}

#[test]
fn f_matches_the_error_dynamics() {
    // The discrete error map e_n ↦ e_{n+1} has Jacobian F = I + A dt + O(dt²).
    let dt = 1e-3;
    let xhat = state();
    for z in all_flag_sets() {
        let filter = Iekf::new(xhat, Cov::identity(), FilterConfig::default());
        let (f, _) = filter.jacobians(dt, z);
        let xhat_next = propagate_state(&xhat, &input(), dt, z);
        let h = 1e-6;
        let mut numeric = Cov::zeros();
        for i in 0..DIM {
            let mut de = ErrVec::zeros();
            de[i] = h;
            let plus = xhat_next.local(&propagate_state(&xhat.retract(&de), &input(), dt, z));
            let minus = xhat_next.local(&propagate_state(&xhat.retract(&-de), &input(), dt, z));
            numeric.set_column(i, &((plus - minus) / (2.0 * h)));
        }
        let a_numeric = (numeric - Cov::identity()) / dt;
        let a = (f - Cov::identity()) / dt;
        // The difference is O(dt): terms like R J_r(ω dt) and the v dt² coupling.
        let err = (a_numeric - a).abs().max();
        assert!(
            err < 200.0 * dt,
            "flags {z:?}: |A_numeric − A| = {err}\n{a_numeric}\n{a}"
        );
    }
}

#[test]
fn g_matches_the_noise_dynamics() {
    // Noise enters as the biases do (eq:gyro, eq:acc) and directly in the bias walks
    // (eq:propend); G Q Gᵀ must equal the covariance of the discrete map's response to w.
    let dt = 1e-3;
    let xhat = state();
    for z in all_flag_sets() {
        let filter = Iekf::new(xhat, Cov::identity(), FilterConfig::default());
        let (_, g) = filter.jacobians(dt, z);
        let xhat_next = propagate_state(&xhat, &input(), dt, z);
        let h = 1e-6;
        let mut numeric = SMatrix::<f64, DIM, NOISE>::zeros();
        for i in 0..NOISE {
            let respond = |w: f64| {
                let mut u = input();
                let mut x = xhat;
                match i / 3 {
                    0 => u.gyro[i % 3] += w,
                    1 => u.acc[i % 3] += w,
                    _ => {}
                }
                let mut next = propagate_state(&x, &u, dt, z);
                // The bias and mounting walks are additive per step, scaled by dt in G.
                let mut step = Vector3::zeros();
                step[i % 3] = w * dt;
                match i / 3 {
                    2 => next.gyro_bias += step,
                    3 => next.acc_bias += step,
                    4 => next.mount *= So3::exp(&step),
                    5 if i == 15 => next.slip.lever += w * dt,
                    5 => next.slip.compliance += w * dt,
                    _ => {}
                }
                x = next;
                xhat_next.local(&x)
            };
            numeric.set_column(i, &((respond(h) - respond(-h)) / (2.0 * h)));
        }
        let q = SMatrix::<f64, NOISE, NOISE>::identity();
        let lhs = numeric * q * numeric.transpose();
        let rhs = g * q * g.transpose();
        // Equal up to the O(dt) relative terms of the discretisation.
        let err = (lhs - rhs).abs().max();
        let scale = rhs.abs().max();
        assert!(
            err < 1e-2 * scale,
            "flags {z:?}: |GGᵀ − J Jᵀ| = {err} of {scale}"
        );
    }
}

/// The measurement functions h(x) of eq:y_vel, eq:y_ang, eq:y_lat, eq:y_up.
fn h_vel(x: &NavState) -> SVector<f64, 6> {
    let rt = x.chi.rot.inverse();
    let mut y = SVector::<f64, 6>::zeros();
    y.fixed_rows_mut::<3>(0).copy_from(&(rt * x.chi.v));
    y.fixed_rows_mut::<3>(3)
        .copy_from(&(x.acc_bias - rt * GRAVITY));
    y
}

fn numeric_h<const M: usize>(
    f: impl Fn(&NavState) -> SVector<f64, M>,
    xhat: &NavState,
) -> SMatrix<f64, M, DIM> {
    let h = 1e-6;
    let mut j = SMatrix::<f64, M, DIM>::zeros();
    for i in 0..DIM {
        let mut de = ErrVec::zeros();
        de[i] = h;
        j.set_column(
            i,
            &((f(&xhat.retract(&de)) - f(&xhat.retract(&-de))) / (2.0 * h)),
        );
    }
    j
}

#[test]
fn h_matches_the_measurement_functions() {
    let xhat = state();
    // A known forward speed (σ 0.1 m/s): y_lat's slip model then uses its full Jacobian.
    let mut filter = Iekf::new(xhat, Cov::identity() * 0.01, FilterConfig::default());
    // y_up's pitch model reads the accelerometer's low-pass: one sample (before any
    // propagation, the lag takes it whole).
    filter.track_acc(&input());
    let q = filter.config().pitch.compliance_deg_per_mps2.to_radians();
    assert!(q != 0.0 && filter.velocity_pitch() != 0.0);
    let mut h = SMatrix::<f64, 9, DIM>::zeros();
    let mut r = SVector::<f64, 9>::zeros();
    let mut n = SVector::<f64, 9>::zeros();

    let z = MotionFlags {
        vel: true,
        ang: true,
        ..MotionFlags::NONE
    };
    assert_eq!(
        filter.stack_measurements(&input(), z, &mut h, &mut r, &mut n),
        9
    );
    let numeric_vel = numeric_h(h_vel, &xhat);
    assert_relative_eq!(
        h.fixed_rows::<6>(0).into_owned(),
        numeric_vel,
        epsilon = 1e-6
    );
    let numeric_ang = numeric_h(|x| x.gyro_bias, &xhat);
    assert_relative_eq!(
        h.fixed_rows::<3>(6).into_owned(),
        numeric_ang,
        epsilon = 1e-6
    );
    // Innovations are y − h(x̂).
    assert_relative_eq!(
        r.fixed_rows::<6>(0).into_owned(),
        {
            let mut y = SVector::<f64, 6>::zeros();
            y.fixed_rows_mut::<3>(3).copy_from(&input().acc);
            y - h_vel(&xhat)
        },
        epsilon = 1e-12
    );

    h.fill(0.0);
    let z = MotionFlags {
        lat: true,
        up: true,
        ..MotionFlags::NONE
    };
    assert_eq!(
        filter.stack_measurements(&input(), z, &mut h, &mut r, &mut n),
        2
    );
    // In the vehicle frame, through the mounting (state() is mounted a few degrees off), y_lat
    // against the slip model (state() has one) and y_up against the pitch model: v_z − q f_x v_x
    // with f_x the forward specific force through the mounting and the accelerometer's bias.
    let numeric_lat_up = numeric_h(
        |x| {
            let v = x.vehicle_velocity();
            let f_x = (x.mount * (input().acc - x.acc_bias)).x;
            SVector::<f64, 2>::new(
                v.y - x.model_lateral_velocity(&input()),
                v.z - q * f_x * v.x,
            )
        },
        &xhat,
    );
    assert_relative_eq!(
        h.fixed_rows::<2>(0).into_owned(),
        numeric_lat_up,
        epsilon = 1e-6
    );
    assert_eq!(n[0], 9.0);

    // Stopped: lat/up are implied by y_vel and skipped.
    let z = MotionFlags {
        vel: true,
        lat: true,
        up: true,
        ang: false,
    };
    assert_eq!(
        filter.stack_measurements(&input(), z, &mut h, &mut r, &mut n),
        6
    );
}

#[test]
fn structured_propagation_equals_dense_riccati() {
    let dt = 0.01;
    for (k, z) in all_flag_sets().into_iter().enumerate() {
        let p0 = random_spd(k as u64 + 1);
        let mut filter = Iekf::new(state(), p0, FilterConfig::default());
        let (f, g) = filter.jacobians(dt, z);
        let q = filter.process_covariance(dt);
        let dense = f * p0 * f.transpose() + g * q * g.transpose();
        filter.propagate(&input(), dt, z);
        let err = (filter.p - dense).abs().max();
        assert!(err < 1e-9 * dense.abs().max(), "flags {z:?}: {err}");
        // Symmetric by construction up to the order of two additions (propagation does not
        // symmetrise; the update does).
        let asym = (filter.p - filter.p.transpose()).abs().max();
        assert!(
            asym <= 1e-15 * dense.abs().max(),
            "flags {z:?}: asymmetry {asym}"
        );
    }
}

#[test]
fn update_keeps_p_symmetric_positive_and_shrinks_it() {
    let mut filter = Iekf::new(state(), random_spd(7), FilterConfig::default());
    let before = filter.p.trace();
    let rows = filter.update(
        &input(),
        MotionFlags {
            vel: true,
            ang: true,
            lat: false,
            up: false,
        },
    );
    assert_eq!(rows, 9);
    assert!(filter.p.trace() < before);
    assert_relative_eq!(filter.p, filter.p.transpose(), epsilon = 1e-15);
    assert!(filter.p.cholesky().is_some());
    let r = filter.x.chi.rot.matrix();
    assert_relative_eq!(r.transpose() * r, Matrix3::identity(), epsilon = 1e-12);
}

#[test]
fn zupt_drives_velocity_to_zero_and_estimates_gyro_bias() {
    // A stationary, level IMU with a gyro bias, filter started with a wrong velocity.
    let bias = Vector3::new(0.003, -0.002, 0.004);
    let mut x = state();
    x.chi = Se23::new(
        Rotation3::identity(),
        Vector3::new(0.5, -0.3, 0.1),
        Vector3::zeros(),
    );
    x.gyro_bias = Vector3::zeros();
    x.acc_bias = Vector3::zeros();
    let mut p = Cov::identity() * 1e-4;
    p.fixed_view_mut::<3, 3>(VEL, VEL).fill_diagonal(1.0);
    p.fixed_view_mut::<3, 3>(BG, BG).fill_diagonal(1e-4);
    let mut filter = Iekf::new(x, p, FilterConfig::default());
    let u = ImuInput {
        gyro: bias,
        acc: -GRAVITY,
    };
    let z = MotionFlags {
        vel: true,
        ang: true,
        lat: true,
        up: true,
    };
    for _ in 0..3000 {
        filter.propagate(&u, 0.01, z);
        filter.update(&u, z);
    }
    // σ_vel,v = 1 m/s: n updates shrink an initial 1 m/s error to about v0 / n.
    assert!(filter.x.chi.v.norm() < 5e-4, "v = {}", filter.x.chi.v);
    assert_relative_eq!(filter.x.gyro_bias, bias, epsilon = 1e-4);
    // Frozen while stopped and not rotating, apart from the update's corrections.
    assert!(filter.x.chi.p.norm() < 0.1);
}

#[test]
fn reorthonormalise_repairs_drift() {
    let r = So3::exp(&Vector3::new(0.3, 0.2, -1.0));
    let drifted =
        Rotation3::from_matrix_unchecked(r.matrix() * 1.0001 + Matrix3::from_element(1e-5));
    let fixed = reorthonormalise(&reorthonormalise(&drifted));
    let m = fixed.matrix();
    assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-9);
    assert!((m - r.matrix()).norm() < 1e-3);
}

/// A state at attitude `rot` moving at `v_body` (body frame), the IMU mounted square and
/// 1.5 m ahead of the rear axle (d = 1.5 m, k = 0).
fn imu_ahead_of_the_axle(rot: Rotation3<f64>, v_body: Vector3<f64>) -> NavState {
    NavState {
        chi: Se23::new(rot, rot * v_body, Vector3::zeros()),
        gyro_bias: Vector3::zeros(),
        acc_bias: Vector3::zeros(),
        mount: Rotation3::identity(),
        slip: SlipModel {
            lever: 1.5,
            compliance: 0.0,
        },
    }
}

#[test]
fn the_slip_angle_is_taken_at_the_configured_point() {
    // 10 m/s forward in a left turn of 0.2 rad/s, the IMU 1.5 m ahead of the rear axle: the
    // IMU moves sideways at 0.3 m/s, the rear axle not at all.
    let rot = So3::exp(&Vector3::new(0.0, 0.0, 0.7));
    let x = imu_ahead_of_the_axle(rot, Vector3::new(10.0, 0.3, 0.0));
    let gyro = Vector3::new(0.0, 0.0, 0.2);
    let at = |reference: SlipReference, offset: [f64; 3]| {
        let mut cfg = FilterConfig::default();
        cfg.slip.reference = reference;
        cfg.slip.reference_offset_m = offset;
        Iekf::new(x, Cov::identity() * 1e-4, cfg).slip_angle(0.5, &gyro, false)
    };
    let (imu, s_imu) = at(SlipReference::Imu, [0.0; 3]);
    assert!((imu - 0.3f64.atan2(10.0)).abs() < 1e-12, "{imu}");
    let (rear, s_rear) = at(SlipReference::RearAxle, [0.0; 3]);
    assert!(rear.abs() < 1e-12, "{rear}");
    let (ahead, _) = at(SlipReference::Offset, [2.0, 0.0, 0.0]);
    assert!((ahead - 0.7f64.atan2(10.0)).abs() < 1e-12, "{ahead}");
    // σ: the velocity's 0.01 m/s over 10 m/s and the mounting's 0.01 rad of yaw (it turns
    // the velocity); at the rear axle also d's 0.01 m times ω.
    let want = 0.001f64.hypot(0.01);
    assert!((s_imu - want).abs() < 2e-4, "{s_imu} vs {want}");
    assert!(s_rear > s_imu, "{s_rear} vs {s_imu}");
    // Too slow: no angle.
    let mut slow = x;
    slow.chi.v = rot * Vector3::new(0.2, 0.0, 0.0);
    let (b, s) = Iekf::new(slow, Cov::identity() * 1e-4, FilterConfig::default())
        .slip_angle(0.5, &gyro, false);
    assert!(b.is_nan() && s.is_nan());
}

#[test]
fn where_the_tyres_grip_the_slip_angle_is_the_models_with_its_own_sigma() {
    // The state says 0.5 m/s sideways; the slip model (d = 1.5 m, 0.2 rad/s) says 0.3.
    let x = imu_ahead_of_the_axle(
        So3::exp(&Vector3::new(0.0, 0.0, -0.4)),
        Vector3::new(10.0, 0.5, 0.0),
    );
    let gyro = Vector3::new(0.0, 0.0, 0.2);
    let cfg = FilterConfig::default();
    // A tight P, k's tighter still (its σ goes in times ω v² = 20 m/s²).
    let mut tight = Cov::identity() * 1e-6;
    tight[(COMPLIANCE, COMPLIANCE)] = 1e-12;
    let f = Iekf::new(x, tight, cfg);
    let (sliding, s_sliding) = f.slip_angle(0.5, &gyro, false);
    assert!((sliding - 0.5f64.atan2(10.0)).abs() < 1e-12);
    let (grip, s_grip) = f.slip_angle(0.5, &gyro, true);
    assert!((grip - 0.3f64.atan2(10.0)).abs() < 1e-12, "{grip}");
    // σ: the model's own spread dominates a tight P: 0.05 m/s over the speed, and the tyre's
    // saturation at 2 m/s² of centripetal acceleration.
    let lateral_g: f64 = 0.2 * 10.0 / 9.80665;
    let saturation = cfg.slip.model_sigma_deg_per_g2.to_radians() * lateral_g.powi(2);
    let model = (cfg.slip.model_sigma_mps * 10.0 / (100.0 + 0.09)).hypot(saturation);
    assert!(
        s_grip >= model && s_grip < 1.1 * model,
        "{s_grip} vs {model}"
    );
    // Three times the turn rate: nine times the saturation term, now the larger one.
    let (_, s_hard) = f.slip_angle(0.5, &(gyro * 3.0), true);
    let hard = (cfg.slip.model_sigma_mps * 10.0 / (100.0 + 0.81)).hypot(9.0 * saturation);
    assert!(
        s_hard >= hard && s_hard < 1.1 * hard && 9.0 * saturation > model,
        "{s_hard} vs {hard}"
    );
    assert!(s_sliding < 0.5 * model, "{s_sliding}");
    // d's σ enters through ω: 0.1 m of d is 0.02 m/s of v_y, 0.002 rad of β.
    let mut p = tight;
    p[(LEVER, LEVER)] = 0.01;
    let (_, s_d) = Iekf::new(x, p, cfg).slip_angle(0.5, &gyro, true);
    let want = (s_grip * s_grip + 0.002f64.powi(2)).sqrt();
    assert!((s_d - want).abs() < 0.01 * want, "{s_d} vs {want}");
}

#[test]
fn the_stop_nis_is_y_vels_velocity_rows_along_the_vehicles_forward_axis() {
    // A turned IMU in a turned mounting, moving 8.5 m/s, with a covariance of no structure.
    let f = Iekf::new(state(), random_spd(3), FilterConfig::default());
    let stop = MotionFlags {
        vel: true,
        ..MotionFlags::NONE
    };
    let mut h = SMatrix::<f64, 9, DIM>::zeros();
    let mut r = SVector::<f64, 9>::zeros();
    let mut n = SVector::<f64, 9>::zeros();
    f.stack_measurements(&input(), stop, &mut h, &mut r, &mut n);
    // The three velocity rows (IMU frame), read along an IMU-frame axis u, with the gate's
    // own σ in place of the update's σ_vel,v (isotropic both, so the frame does not matter).
    assert_eq!(n[0], f.config().measurement.vel_v.powi(2));
    let gate = f.config().measurement.stop_gate_sigma.powi(2);
    let along = |u: Vector3<f64>| {
        let hv = h.fixed_rows::<3>(0);
        let s = hv * f.p * hv.transpose() + Matrix3::identity() * gate;
        let r_u = u.dot(&r.fixed_rows::<3>(0));
        r_u * r_u / (u.transpose() * s * u)[0]
    };
    // The vehicle's forward axis in the IMU frame is R_cᵀ x.
    let vehicle = along(f.x.mount.inverse() * Vector3::x());
    assert_relative_eq!(f.stop_nis(), vehicle, max_relative = 1e-9);
    // Not the IMU's own x axis: the mounting turns it by a few degrees.
    let imu = along(Vector3::x());
    assert!((imu - vehicle).abs() > 1e-3 * vehicle, "{imu} {vehicle}");
}

/// A level cruise at 10 m/s along x for `secs` at `rate` Hz with y_lat / y_up, started with a
/// 2° mounting pitch error of 5° σ: the mounting's pitch σ at the end.
fn cruise_pitch_sigma(rate: f64, secs: f64) -> f64 {
    let mut x = state();
    x.chi = Se23::new(
        Rotation3::identity(),
        Vector3::new(10.0, 0.0, 0.0),
        Vector3::zeros(),
    );
    x.mount = So3::exp(&Vector3::new(0.0, 2f64.to_radians(), 0.0));
    x.slip = SlipModel {
        lever: 0.0,
        compliance: 0.0,
    };
    let mut p = Cov::identity() * 1e-6;
    p.fixed_view_mut::<3, 3>(VEL, VEL).fill_diagonal(0.01);
    p.fixed_view_mut::<3, 3>(MOUNT, MOUNT)
        .fill_diagonal(5f64.to_radians().powi(2));
    let mut filter = Iekf::new(x, p, FilterConfig::default());
    let u = ImuInput {
        gyro: Vector3::zeros(),
        acc: -GRAVITY,
    };
    let z = MotionFlags {
        lat: true,
        up: true,
        ..MotionFlags::NONE
    };
    let dt = 1.0 / rate;
    for _ in 0..(secs * rate).round() as usize {
        filter.propagate(&u, dt, z);
        filter.update(&u, z);
    }
    filter.p[(MOUNT + 1, MOUNT + 1)].sqrt().to_degrees()
}

#[test]
fn y_lat_and_y_up_say_as_much_per_second_at_any_rate() {
    let mut f = Iekf::new(state(), Cov::identity(), FilterConfig::default());
    assert_eq!(f.lat_up_variance_scale(), 1.0);
    let u = input();
    for _ in 0..200 {
        f.propagate(&u, 0.04, MotionFlags::NONE);
    }
    assert_relative_eq!(f.lat_up_variance_scale(), 0.25, epsilon = 1e-9);
    // A gap does not move the rate.
    f.propagate(&u, 1.0, MotionFlags::NONE);
    assert_relative_eq!(f.lat_up_variance_scale(), 0.25, epsilon = 1e-9);
    // What 2 s of cruise tell about the mounting's pitch does not depend on the rate: the
    // same σ at 25, 100 and 200 Hz (unscaled, 200 Hz would know it √8 times better than 25).
    let at = |rate| cruise_pitch_sigma(rate, 2.0);
    let (slow, nominal, fast) = (at(25.0), at(100.0), at(200.0));
    assert!(
        nominal < 2.0,
        "2 s of cruise must tell the pitch: σ {nominal}°"
    );
    for s in [slow, fast] {
        assert!(
            (s / nominal - 1.0).abs() < 0.05,
            "σ {s}° against {nominal}° at 100 Hz"
        );
    }
}

#[test]
fn a_stop_at_walking_pace_is_refused_by_a_filter_sure_of_its_speed() {
    // 2.8 m/s forward, known to 0.1 m/s: what the detector flagged on a KITTI drive averaged
    // down to 50 Hz (2011_10_03_drive_0047 at 2.6 s), and what the paper's σ_vel,v let through.
    let mut x = state();
    let forward = x.vehicle_attitude() * Vector3::x();
    x.chi = Se23::new(x.chi.rot, forward * 2.8, Vector3::zeros());
    let mut p = Cov::identity() * 1e-6;
    p.fixed_view_mut::<3, 3>(VEL, VEL).fill_diagonal(0.01);
    let cfg = FilterConfig::default();
    let gate = cfg.measurement.stop_gate_nis;
    let f = Iekf::new(x, p, cfg);
    assert_relative_eq!(
        f.stop_nis(),
        2.8f64.powi(2) / (0.01 + 0.25),
        max_relative = 1e-9
    );
    assert!(f.stop_nis() > gate);
    // With the update's own σ_vel,v = 1 m/s in its place, it would pass.
    let mut paper = cfg;
    paper.measurement.stop_gate_sigma = paper.measurement.vel_v;
    assert!(Iekf::new(x, p, paper).stop_nis() < gate);
    // At 1.5 m/s a stop is never refused, however sure the filter is.
    x.chi = Se23::new(x.chi.rot, forward * 1.5, Vector3::zeros());
    assert!(Iekf::new(x, p * 1e-3, cfg).stop_nis() < gate);
}

#[test]
fn a_gap_widens_attitude_velocity_and_position_only() {
    let p0 = random_spd(7);
    let mut f = Iekf::new(state(), p0, FilterConfig::default());
    f.inflate_gap(1.5, 0.1, 1.0);
    let d = f.p - p0;
    for i in 0..DIM {
        for j in 0..DIM {
            let want = match (i, j) {
                _ if i != j => 0.0,
                _ if (ROT..ROT + 3).contains(&i) => (0.1f64 * 1.5).powi(2),
                _ if (VEL..VEL + 3).contains(&i) => 1.5f64.powi(2),
                _ if (POS..POS + 3).contains(&i) => (0.5f64 * 1.5 * 1.5).powi(2),
                _ => 0.0,
            };
            assert_relative_eq!(d[(i, j)], want, epsilon = 1e-12);
        }
    }
    // Nothing for a non-positive or non-finite interval, or zero σ.
    let before = f.p;
    for dt in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        f.inflate_gap(dt, 0.1, 1.0);
    }
    f.inflate_gap(2.0, 0.0, 0.0);
    assert_eq!(f.p, before);
}

#[test]
fn the_noise_scale_multiplies_n_lat_and_n_up_and_refuses_nonsense() {
    let mut f = Iekf::new(state(), random_spd(8), FilterConfig::default());
    f.set_noise_scale(NoiseScale {
        lat: f64::NAN,
        up: -2.0,
    });
    assert_eq!(f.noise_scale(), NoiseScale::default());
    // The update with a factor k on N_lat is the update with σ_lat √k.
    let z = MotionFlags {
        lat: true,
        ..MotionFlags::NONE
    };
    let mut scaled = f.clone();
    scaled.set_noise_scale(NoiseScale { lat: 4.0, up: 1.0 });
    scaled.update(&input(), z);
    let mut cfg = FilterConfig::default();
    cfg.measurement.lat *= 2.0;
    let mut wide = Iekf::new(f.x, f.p, cfg);
    wide.update(&input(), z);
    assert_relative_eq!(scaled.p, wide.p, epsilon = 1e-12);
    assert_relative_eq!(scaled.x.chi.v, wide.x.chi.v, epsilon = 1e-12);
}

#[test]
fn the_log_likelihood_is_each_updates_gaussian_density_of_its_innovation() {
    let mut f = Iekf::new(state(), random_spd(11), FilterConfig::default());
    assert_eq!(f.log_likelihood(), 0.0);
    let z = MotionFlags {
        lat: true,
        up: true,
        ..MotionFlags::NONE
    };
    let mut total = 0.0;
    for _ in 0..2 {
        // The density from the dense H, P and N the update is about to use, by inverse and
        // determinant (not the update's Cholesky factor).
        let mut h = SMatrix::<f64, 9, DIM>::zeros();
        let mut r = SVector::<f64, 9>::zeros();
        let mut n = SVector::<f64, 9>::zeros();
        // (What `update` does first: the pitch model's low-pass takes the sample.)
        f.track_acc(&input());
        assert_eq!(f.stack_measurements(&input(), z, &mut h, &mut r, &mut n), 2);
        let h2 = h.fixed_rows::<2>(0).into_owned();
        let r2 = r.fixed_rows::<2>(0).into_owned();
        let s =
            h2 * f.p * h2.transpose() + SMatrix::<f64, 2, 2>::from_diagonal(&n.fixed_rows::<2>(0));
        let nis = (r2.transpose() * s.try_inverse().expect("S invertible") * r2)[0];
        total -= 0.5 * (nis + s.determinant().ln() + 2.0 * (2.0 * std::f64::consts::PI).ln());
        f.update(&input(), z);
        assert_relative_eq!(
            f.log_likelihood(),
            total,
            epsilon = 1e-9,
            max_relative = 1e-12
        );
    }
    // An innovation far outside S is far less likely than one inside it.
    let mut surprised = Iekf::new(state(), random_spd(11), FilterConfig::default());
    surprised.x.chi.v = surprised.x.chi.rot * Vector3::new(8.0, 40.0, 0.4);
    surprised.update(&input(), z);
    let mut calm = Iekf::new(state(), random_spd(11), FilterConfig::default());
    calm.update(&input(), z);
    assert!(surprised.log_likelihood() < calm.log_likelihood() - 10.0);
}

#[test]
fn the_pitch_models_forward_force_lags_by_its_time_constant_and_skips_a_bad_sample() {
    let cfg = FilterConfig::default();
    let tau = cfg.pitch.time_constant_s;
    let mut x = state();
    x.mount = Rotation3::identity();
    x.acc_bias = Vector3::zeros();
    let mut f = Iekf::new(x, random_spd(3), cfg);
    assert_eq!(f.velocity_pitch(), 0.0, "nothing before the first sample");
    let level = ImuInput {
        gyro: Vector3::zeros(),
        acc: Vector3::new(0.0, 0.0, 9.81),
    };
    // Level cruise, then the brakes: −2 m/s² along the vehicle's x axis from one sample on.
    let braking = ImuInput {
        acc: Vector3::new(-2.0, 0.0, 9.81),
        ..level
    };
    let dt = 0.01;
    f.propagate(&level, dt, MotionFlags::NONE);
    f.update(&level, MotionFlags::NONE);
    assert!(f.forward_force().abs() < 1e-12);
    let steps = (tau / dt).round() as usize;
    for _ in 0..steps {
        f.propagate(&braking, dt, MotionFlags::NONE);
        f.update(&braking, MotionFlags::NONE);
    }
    // One time constant in: about 1 − 1/e of the step, as a first-order lag.
    let share = f.forward_force() / -2.0;
    assert!((0.6..0.67).contains(&share), "{share}");
    // The body dives, and its velocity points above its nose: θ > 0 for q < 0.
    let theta = f.velocity_pitch();
    assert_relative_eq!(
        theta,
        cfg.pitch.compliance_deg_per_mps2.to_radians() * f.forward_force(),
        epsilon = 1e-15
    );
    assert!(theta > 0.0);
    // A sample that is not finite leaves the low-pass as it was.
    let before = f.forward_force();
    f.track_acc(&ImuInput {
        acc: Vector3::new(f64::NAN, 0.0, 9.81),
        ..level
    });
    assert_eq!(f.forward_force(), before);
    // q = 0 is the paper's level y_up, whatever the force.
    let mut paper = cfg;
    paper.pitch.compliance_deg_per_mps2 = 0.0;
    let mut p = Iekf::new(x, random_spd(3), paper);
    p.track_acc(&braking);
    assert_eq!(p.velocity_pitch(), 0.0);
}
