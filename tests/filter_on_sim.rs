//! The Right-IEKF on simulated drives with known truth:
//! - a perfect IMU reproduces the truth over a 10-minute urban drive (propagation, freezing at
//!   stops and zero-velocity updates are all exact there);
//! - with noise and biases drawn from the filter's own Q, the filter is consistent: the average
//!   NEES over Monte-Carlo runs stays inside the 95 % χ² band.

use nalgebra::{SVector, Vector3};
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rinsw::nav::iekf::{
    Cov, FilterConfig, Iekf, ImuInput, MeasurementNoise, MountingConfig, NavState, ProcessNoise,
    SlipConfig, SlipModel, BA, BG, COMPLIANCE, DIM, LEVER, MOUNT,
};
use rinsw::nav::imu::{MotionFlags, GRAVITY};
use rinsw::nav::lie::{Se23, So3, Tangent9};
use rinsw::sim::{simulate, urban_drive, ImuErrors, SimDrive, TruthState};

fn truth_state(s: &TruthState) -> NavState {
    NavState {
        chi: Se23::new(s.rot, s.v, s.p),
        gyro_bias: s.gyro_bias,
        acc_bias: s.acc_bias,
        mount: nalgebra::Rotation3::identity(),
        slip: Default::default(),
    }
}

/// Flags that are exactly true in the simulation at sample n: stopped and not rotating over
/// [t_{n−1}, t_{n+1}], so that the freeze (n−1 → n) and the pseudo-measurements built from
/// sample n (which holds (ω_n, a_n) over [t_n, t_{n+1}]) are both exact.
fn exact_flags(drive: &SimDrive, n: usize) -> MotionFlags {
    let Some(window) = drive.truth.get(n - 1..=n + 1) else {
        return MotionFlags::NONE;
    };
    MotionFlags {
        vel: window.iter().all(|s| s.v == Vector3::zeros()),
        ang: window.windows(2).all(|w| w[0].rot == w[1].rot),
        lat: false,
        up: false,
    }
}

/// Run the filter over the drive; `on_step(n, filter)` sees the filter at every truth index.
fn run(
    drive: &SimDrive,
    imu: &[rinsw::nav::imu::ImuSample],
    mut filter: Iekf,
    mut on_step: impl FnMut(usize, &Iekf),
) {
    for n in 1..drive.truth.len() {
        let (prev, cur) = (&imu[n - 1], &imu[n]);
        let z = exact_flags(drive, n);
        filter.propagate(&ImuInput::from(prev), cur.t - prev.t, z);
        filter.update(&ImuInput::from(cur), z);
        on_step(n, &filter);
    }
}

#[test]
fn perfect_imu_reproduces_the_truth_over_ten_minutes() {
    let scenario = urban_drive(600.0, 7).expect("scenario");
    let drive = simulate(&scenario, 100.0, &ImuErrors::none(), 7).expect("simulation");
    let stopped = (1..drive.truth.len())
        .filter(|&n| exact_flags(&drive, n).vel)
        .count();
    assert!(
        stopped > 1000,
        "the drive must contain stops ({stopped} stopped samples)"
    );
    let filter = Iekf::new(
        truth_state(&drive.truth[0]),
        Cov::identity() * 1e-6,
        FilterConfig::default(),
    );
    let mut worst: f64 = 0.0;
    run(&drive, &drive.imu_clean, filter, |n, f| {
        worst = worst.max((f.x.chi.p - drive.truth[n].p).norm());
    });
    let last = drive.truth.last().map(|s| s.p.norm()).unwrap_or(0.0);
    println!(
        "largest position error over 600 s: {worst:.2e} m (drive ends {last:.0} m from the start)"
    );
    assert!(worst < 1e-6, "position error {worst} m");
}

fn nees(x: &NavState, truth: &NavState, p: &Cov) -> f64 {
    let e = x.local(truth);
    let chol = p.cholesky().expect("P positive definite");
    e.dot(&chol.solve(&e))
}

/// IMU errors drawn from exactly the filter's noise model (per-sample σ at 100 Hz), and the
/// filter with that Q; the zero-velocity and zero-rate pseudo-measurements are exact in the
/// simulation, up to the IMU noise they contain.
fn matched_filter() -> (ProcessNoise, FilterConfig) {
    let q = ProcessNoise {
        gyro: 2e-3,
        acc: 2e-2,
        gyro_bias: 2e-4,
        acc_bias: 2e-3,
        dt_ref: 0.01,
    };
    let cfg = FilterConfig {
        process: q,
        measurement: MeasurementNoise {
            vel_v: 1e-3,
            vel_a: q.acc,
            ang: q.gyro,
            ..MeasurementNoise::default()
        },
        mounting: MountingConfig::default(),
        slip: SlipConfig::default(),
        ..FilterConfig::default()
    };
    (q, cfg)
}

/// IMU errors from the filter's Q, starting from the biases in `b0` (an error-state vector).
fn matched_errors(q: &ProcessNoise, b0: &SVector<f64, DIM>) -> ImuErrors {
    ImuErrors {
        sigma_gyro: q.gyro,
        sigma_acc: q.acc,
        sigma_gyro_bias_rw: q.gyro_bias,
        sigma_acc_bias_rw: q.acc_bias,
        gyro_bias0: b0.fixed_rows::<3>(BG).into_owned(),
        acc_bias0: b0.fixed_rows::<3>(BA).into_owned(),
    }
}

/// An error drawn from N(0, L Lᵀ), L the Cholesky factor of P0.
fn drawn_error(l0: &Cov, rng: &mut StdRng) -> SVector<f64, DIM> {
    l0 * SVector::<f64, DIM>::from_fn(|_, _| StandardNormal.sample(rng))
}

/// The initial estimate: the truth moved by the error `e0` (biases start at zero). The true
/// mounting is square (R_c = I = R̂_c exp(δφ_c)); the true slip model is `slip`.
fn perturbed_start(truth: &TruthState, e0: &SVector<f64, DIM>, slip: SlipModel) -> NavState {
    let xi: Tangent9 = e0.fixed_rows::<9>(0).into_owned();
    NavState {
        chi: Se23::exp(&-xi).compose(&truth_state(truth).chi),
        gyro_bias: Vector3::zeros(),
        acc_bias: Vector3::zeros(),
        mount: So3::exp(&-e0.fixed_rows::<3>(MOUNT).into_owned()),
        slip: SlipModel {
            lever: slip.lever - e0[LEVER],
            compliance: slip.compliance - e0[COMPLIANCE],
        },
    }
}

#[test]
fn monte_carlo_nees_is_inside_the_95_percent_band() {
    let (q, cfg) = matched_filter();
    // The last five: the mounting's error and the slip model's (no lat/up update here, so
    // they keep their prior).
    let p0_diag = [
        1e-4, 1e-4, 4e-4, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4,
        1e-3, 1e-3, 1e-3, 0.25, 1e-5,
    ];
    let p0 = Cov::from_diagonal(&SVector::<f64, DIM>::from_column_slice(&p0_diag));
    let l0 = p0.cholesky().expect("P0").l();

    let runs = 25;
    let scenario = urban_drive(120.0, 3).expect("scenario");
    let checkpoints: Vec<usize> = (1..12).map(|k| k * 1000).collect();
    let mut sum = vec![0.0; checkpoints.len()];
    for r in 0..runs {
        let mut rng = StdRng::seed_from_u64(100 + r);
        // The simulated IMU starts with biases drawn from P0 too.
        let b0 = drawn_error(&l0, &mut rng);
        let errors = matched_errors(&q, &b0);
        let drive = simulate(&scenario, 100.0, &errors, 1000 + r).expect("simulation");
        // Initial estimate: the truth moved by an error drawn from P0 (biases start at zero).
        let e0 = drawn_error(&l0, &mut rng);
        // The true slip model is d = k = 0.
        let x0 = perturbed_start(&drive.truth[0], &e0, SlipModel::default());
        let filter = Iekf::new(x0, p0, cfg);
        run(&drive, &drive.imu, filter, |n, f| {
            if let Some(k) = checkpoints.iter().position(|&c| c == n) {
                sum[k] += nees(&f.x, &truth_state(&drive.truth[n]), &f.p);
            }
        });
    }
    // runs · mean NEES ~ χ²(20 · runs): 95 % band by the Wilson–Hilferty approximation.
    let dof = (DIM * runs as usize) as f64;
    let chi2 = |z: f64| dof * (1.0 - 2.0 / (9.0 * dof) + z * (2.0 / (9.0 * dof)).sqrt()).powi(3);
    let (lo, hi) = (chi2(-1.96) / runs as f64, chi2(1.96) / runs as f64);
    let means: Vec<f64> = sum.iter().map(|s| s / runs as f64).collect();
    println!(
        "mean NEES at 10 s … 110 s: {:?} (95 % band {lo:.2} … {hi:.2}, {DIM} expected)",
        means
            .iter()
            .map(|m| (m * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
    let overall = means.iter().sum::<f64>() / means.len() as f64;
    assert!(
        overall > lo && overall < hi,
        "time-averaged NEES {overall:.2} outside {lo:.2} … {hi:.2}"
    );
    let outside = means.iter().filter(|&&m| m < lo || m > hi).count();
    assert!(
        outside <= 2,
        "{outside} of {} checkpoints outside the band: {means:?}",
        means.len()
    );
}

/// The slip angle's σ where the slip is real: on the simulator's handling drive (brush
/// tyres, bends to 92 % of the friction limit, a circle, a drift to 8–10°), with an IMU whose
/// errors follow the filter's own Q and the truth's profiles as flags, the mean of
/// (β error / σ_β)² over Monte-Carlo runs and over the drive is inside the 95 % χ² band, and
/// at most 5 % of the checkpoints are above it (σ_β is not over-confident). Where the tyres
/// grip β is the slip model's, and its σ carries the truth's spread about the model as the
/// filter's config does: a floor, and a growth with the square of the lateral acceleration
/// (the tyre saturating). Measured: 0.57 against 0.48 … 1.71, 2 of 144 checkpoints above the
/// band, 75 below it (in the bends, where the slip model's k is still uncertain).
#[test]
fn monte_carlo_slip_sigma_on_the_handling_drive_is_not_overconfident() {
    use rinsw::sim::{handling_drive, Tyres};
    let (q, cfg) = matched_filter();
    let tyres = Tyres::default();
    // The truth's slip model, linearised (sim::tyre): d = b, k = −1/(g c).
    let true_slip = SlipModel {
        lever: tyres.imu_ahead_of_rear_axle_m,
        compliance: -1.0 / (9.80665 * tyres.stiffness_per_load),
    };
    let p0_diag = [
        1e-4,
        1e-4,
        4e-4,
        1e-2,
        1e-2,
        1e-2,
        1e-2,
        1e-2,
        1e-2,
        1e-6,
        1e-6,
        1e-6,
        1e-4,
        1e-4,
        1e-4,
        3e-3,
        3e-3,
        3e-3,
        1.0,
        (0.5f64.to_radians()).powi(2),
    ];
    let p0 = Cov::from_diagonal(&SVector::<f64, DIM>::from_column_slice(&p0_diag));
    let l0 = p0.cholesky().expect("P0").l();
    let scenario = handling_drive(tyres, 5).expect("scenario");
    // How far the truth strays from the linear slip model where the tyres grip (the brush
    // tyre is not linear): the filter's `model_sigma_mps` (where the car runs straight, below
    // 0.02 g) and `model_sigma_deg_per_g2` (the angle's growth with the square of
    // the centripetal acceleration, above 0.2 g), measured rather than assumed, as Q is.
    let clean = simulate(&scenario, 100.0, &ImuErrors::none(), 1).expect("simulation");
    let g = -GRAVITY.z;
    let (mut gentle, mut n_gentle, mut hard, mut a4) = (0.0, 0usize, 0.0, 0.0);
    for (s, u) in clean.truth.iter().zip(&clean.imu_clean) {
        let vb = s.body_velocity();
        if !(s.flags.lat && vb.x > 5.0) {
            continue;
        }
        let model = u.gyro.z * (true_slip.lever + true_slip.compliance * vb.x * vb.x);
        let residual = vb.y - model;
        let lateral_g = (u.gyro.z * vb.x / g).abs();
        if lateral_g < 0.02 {
            gentle += residual * residual;
            n_gentle += 1;
        } else if lateral_g > 0.2 {
            hard += (residual / vb.x).powi(2);
            a4 += lateral_g.powi(4);
        }
    }
    let floor = (gentle / n_gentle.max(1) as f64).sqrt();
    let per_g2 = (hard / a4).sqrt().to_degrees();
    let cfg = FilterConfig {
        slip: SlipConfig {
            model_sigma_mps: floor,
            model_sigma_deg_per_g2: per_g2,
            ..cfg.slip
        },
        ..cfg
    };
    let runs = 20;
    // One checkpoint a second where the car is faster than 5 m/s (the slip is defined).
    let mut checkpoints: Vec<usize> = Vec::new();
    let mut sum: Vec<f64> = Vec::new();
    let mut peak: f64 = 0.0;
    for r in 0..runs {
        let mut rng = StdRng::seed_from_u64(300 + r);
        let b0 = drawn_error(&l0, &mut rng);
        let errors = matched_errors(&q, &b0);
        let drive = simulate(&scenario, 100.0, &errors, 3000 + r).expect("simulation");
        if r == 0 {
            checkpoints = (100..drive.truth.len())
                .step_by(100)
                .filter(|&n| drive.truth[n].body_velocity().x > 5.0)
                .collect();
            sum = vec![0.0; checkpoints.len()];
        }
        let e0 = drawn_error(&l0, &mut rng);
        let x0 = perturbed_start(&drive.truth[0], &e0, true_slip);
        let mut filter = Iekf::new(x0, p0, cfg);
        for n in 1..drive.truth.len() {
            let (prev, cur) = (&drive.imu[n - 1], &drive.imu[n]);
            // The truth's lateral and vertical profiles over the samples the update reads.
            let window = &drive.truth[n - 1..(n + 2).min(drive.truth.len())];
            let z = MotionFlags {
                lat: window.iter().all(|s| s.flags.lat),
                up: window.iter().all(|s| s.flags.up),
                ..exact_flags(&drive, n)
            };
            let (g_prev, g_cur) = (ImuInput::from(prev), ImuInput::from(cur));
            filter.propagate(&g_prev, cur.t - prev.t, z);
            filter.update(&g_cur, z);
            if let Some(k) = checkpoints.iter().position(|&c| c == n) {
                let vb = drive.truth[n].body_velocity();
                let truth = vb.y.atan2(vb.x);
                peak = peak.max(truth.abs());
                let (beta, sigma) = filter.slip_angle(5.0, &cur.gyro, z.lat);
                sum[k] += ((beta - truth) / sigma).powi(2);
            }
        }
    }
    assert!(
        peak.to_degrees() > 7.0,
        "the drive must slide (peak |β| {:.1}°)",
        peak.to_degrees()
    );
    let dof = runs as f64;
    let chi2 = |z: f64| dof * (1.0 - 2.0 / (9.0 * dof) + z * (2.0 / (9.0 * dof)).sqrt()).powi(3);
    let (lo, hi) = (chi2(-1.96) / dof, chi2(1.96) / dof);
    let means: Vec<f64> = sum.iter().map(|s| s / dof).collect();
    let overall = means.iter().sum::<f64>() / means.len() as f64;
    let below = means.iter().filter(|&&m| m < lo).count();
    let above = means.iter().filter(|&&m| m > hi).count();
    println!(
        "slip NEES at {} checkpoints: mean {overall:.2}, {below} below and {above} above the 95 % band {lo:.2} … {hi:.2} (peak |β| {:.1}°; where it grips the truth strays from the slip model by {floor:.4} m/s below 0.02 g and {per_g2:.2}°/g² above 0.2 g)",
        means.len(),
        peak.to_degrees()
    );
    assert!(
        overall > lo && overall < hi,
        "time-averaged slip NEES {overall:.2}: outside the 95 % band {lo:.2} … {hi:.2}"
    );
    assert!(
        above * 20 <= means.len(),
        "{above} of {} checkpoints above the band (σ_β over-confident): {means:?}",
        means.len()
    );
}
