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
use rinsw::nav::imu::MotionFlags;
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
        filter.propagate(
            &ImuInput {
                gyro: prev.gyro,
                acc: prev.acc,
            },
            cur.t - prev.t,
            z,
        );
        filter.update(
            &ImuInput {
                gyro: cur.gyro,
                acc: cur.acc,
            },
            z,
        );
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
    let xi: Tangent9 = truth.chi.compose(&x.chi.inverse()).log();
    let mut e = SVector::<f64, DIM>::zeros();
    e.fixed_rows_mut::<9>(0).copy_from(&xi);
    e.fixed_rows_mut::<3>(BG)
        .copy_from(&(truth.gyro_bias - x.gyro_bias));
    e.fixed_rows_mut::<3>(BA)
        .copy_from(&(truth.acc_bias - x.acc_bias));
    e.fixed_rows_mut::<3>(MOUNT)
        .copy_from(&So3::log(&(x.mount.inverse() * truth.mount)));
    e[LEVER] = truth.slip.lever - x.slip.lever;
    e[COMPLIANCE] = truth.slip.compliance - x.slip.compliance;
    let chol = p.cholesky().expect("P positive definite");
    e.dot(&chol.solve(&e))
}

#[test]
fn monte_carlo_nees_is_inside_the_95_percent_band() {
    // IMU errors drawn from exactly the filter's noise model (per-sample σ at 100 Hz).
    let q = ProcessNoise {
        gyro: 2e-3,
        acc: 2e-2,
        gyro_bias: 2e-4,
        acc_bias: 2e-3,
        dt_ref: 0.01,
    };
    // The pseudo-measurements are exact here, up to the IMU noise they contain.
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
    };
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
        let b0: SVector<f64, DIM> =
            l0 * SVector::<f64, DIM>::from_fn(|_, _| StandardNormal.sample(&mut rng));
        let errors = ImuErrors {
            sigma_gyro: q.gyro,
            sigma_acc: q.acc,
            sigma_gyro_bias_rw: q.gyro_bias,
            sigma_acc_bias_rw: q.acc_bias,
            gyro_bias0: b0.fixed_rows::<3>(BG).into_owned(),
            acc_bias0: b0.fixed_rows::<3>(BA).into_owned(),
        };
        let drive = simulate(&scenario, 100.0, &errors, 1000 + r).expect("simulation");
        // Initial estimate: the truth moved by an error drawn from P0 (biases start at zero).
        let e0: SVector<f64, DIM> =
            l0 * SVector::<f64, DIM>::from_fn(|_, _| StandardNormal.sample(&mut rng));
        let t0 = truth_state(&drive.truth[0]);
        let xi: Tangent9 = e0.fixed_rows::<9>(0).into_owned();
        let x0 = NavState {
            chi: Se23::exp(&-xi).compose(&t0.chi),
            gyro_bias: Vector3::zeros(),
            acc_bias: Vector3::zeros(),
            // The true mounting is square: R_c = I = R̂_c exp(δφ_c).
            mount: So3::exp(&-e0.fixed_rows::<3>(MOUNT).into_owned()),
            // The true slip model is d = k = 0.
            slip: SlipModel {
                lever: -e0[LEVER],
                compliance: -e0[COMPLIANCE],
            },
        };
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
