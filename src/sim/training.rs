//! Simulated drives for training the detector: many IMUs, rates, mountings and vehicles.
//!
//! The real drives hold three IMUs. A detector that must work on an IMU it has never seen
//! should have seen a range of them: each simulated drive draws its IMU grade (from
//! navigation grade to consumer MEMS, log-uniform between [`ImuErrors::navigation`] and
//! [`ImuErrors::consumer`]), its rate, a mounting rotation of up to `max_mount_deg`, and a
//! vehicle: idle vibration from one measured source scaled by a gain in [0.1, 10], ride
//! vibration from another scaled by one in [1/3, 3] (a car can idle like one and ride like
//! another; WID's DOT idles louder than it drives, KITTI's OXTS the other way round). Drives are urban drives with
//! stops and the simulator's truth labels. Half the IMUs send quantised values, as over CAN.

use super::vibration::{SpectraTable, VibrationSpec};
use super::{simulate_imu, urban_drive, ImuErrors, ImuModel, SimError};
use crate::dataset::Sequence;
use crate::nav::lie::So3;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSims {
    pub drives: usize,
    pub seconds: f64,
    pub seed: u64,
    /// Sources of the shipped vibration table to draw vehicles from (leave out an IMU to
    /// score on it honestly).
    pub sources: Vec<String>,
    pub max_mount_deg: f64,
}

/// Gains on the measured idle and ride vibration. Idle varies more from car to car than the
/// ride (engine mounts, idle speed, where the IMU sits; the road dominates the ride): an order
/// of magnitude either way for idle, a factor 3 for the ride.
const IDLE_GAIN: (f64, f64) = (0.1, 10.0);
const RIDE_GAIN: (f64, f64) = (1.0 / 3.0, 3.0);

/// Sample rates drawn, Hz.
const RATES: [f64; 6] = [40.0, 50.0, 100.0, 104.0, 120.0, 200.0];

/// Log-linear between two values (`u` in [0, 1]).
fn between(a: f64, b: f64, u: f64) -> f64 {
    (a.max(1e-12).ln() * (1.0 - u) + b.max(1e-12).ln() * u).exp()
}

/// An IMU grade `u` of the way from navigation grade (0) to consumer MEMS (1), biases drawn.
fn grade(u: f64, rng: &mut StdRng) -> ImuErrors {
    let (n, c) = (ImuErrors::navigation(), ImuErrors::consumer());
    let mut n3 = |s: f64| {
        Vector3::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        ) * s
    };
    ImuErrors {
        sigma_gyro: between(n.sigma_gyro, c.sigma_gyro, u),
        sigma_acc: between(n.sigma_acc, c.sigma_acc, u),
        sigma_gyro_bias_rw: between(n.sigma_gyro_bias_rw, c.sigma_gyro_bias_rw, u),
        sigma_acc_bias_rw: between(n.sigma_acc_bias_rw, c.sigma_acc_bias_rw, u),
        gyro_bias0: n3(between(n.gyro_bias0.norm(), c.gyro_bias0.norm(), u)),
        acc_bias0: n3(between(n.acc_bias0.norm(), c.acc_bias0.norm(), u)),
    }
}

/// One line per drive of what was drawn, and the drives (source `sim`).
pub fn training_drives(cfg: &TrainingSims) -> Result<(Vec<Sequence>, Vec<String>), SimError> {
    let table = SpectraTable::builtin();
    let chosen: Vec<_> = table
        .sources
        .iter()
        .filter(|s| cfg.sources.iter().any(|n| n == &s.source))
        .collect();
    let idle: Vec<_> = chosen.iter().filter(|s| s.stopped.is_some()).collect();
    let ride: Vec<_> = chosen.iter().filter(|s| !s.moving.is_empty()).collect();
    let mut out = Vec::with_capacity(cfg.drives);
    let mut notes = Vec::with_capacity(cfg.drives);
    for k in 0..cfg.drives {
        let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(k as u64);
        let mut rng = StdRng::seed_from_u64(seed);
        let u = rng.random_range(0.0..=1.0);
        let errors = grade(u, &mut rng);
        let rate = RATES[rng.random_range(0..RATES.len())];
        let axis = Vector3::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        );
        let angle = rng
            .random_range(0.0..=cfg.max_mount_deg.max(0.0))
            .to_radians();
        let mounting = So3::exp(&(axis.normalize() * angle));
        let gain =
            |rng: &mut StdRng, lo: f64, hi: f64| between(lo, hi, rng.random_range(0.0..=1.0));
        let (vibration, what) = match (idle.is_empty(), ride.is_empty()) {
            (false, false) => {
                let i = idle[rng.random_range(0..idle.len())];
                let r = ride[rng.random_range(0..ride.len())];
                let (gi, gr) = (
                    gain(&mut rng, IDLE_GAIN.0, IDLE_GAIN.1),
                    gain(&mut rng, RIDE_GAIN.0, RIDE_GAIN.1),
                );
                (
                    VibrationSpec::from_sources(i, gi, r, gr),
                    format!(
                        "idles like {} ×{gi:.2}, rides like {} ×{gr:.2}",
                        i.source, r.source
                    ),
                )
            }
            _ => (None, "no vibration".to_string()),
        };
        let model = ImuModel {
            errors,
            vibration,
            mounting,
        };
        // Half the IMUs send quantised values, as over CAN (rinsw.dbc: 0.0625 °/s and
        // 1/256 m/s² steps): from a tenth to twice those steps.
        let quantum = rng.random_bool(0.5).then(|| {
            let q = between(0.1, 2.0, rng.random_range(0.0..=1.0));
            (q * 0.0625f64.to_radians(), q / 256.0)
        });
        let scenario = urban_drive(cfg.seconds, seed)?;
        let drive = simulate_imu(&scenario, rate, &model, seed)?;
        let mut seq = drive.to_sequence(&format!("sim{k}"));
        seq.source = "sim".into();
        if let Some((qg, qa)) = quantum {
            for s in &mut seq.imu {
                s.gyro = s.gyro.map(|x| (x / qg).round() * qg);
                s.acc = s.acc.map(|x| (x / qa).round() * qa);
            }
        }
        notes.push(format!(
            "sim{k}: {rate:.0} Hz, gyro noise {:.1e} rad/s, acc noise {:.1e} m/s², mounted {:.1}° off, {what}{}",
            errors.sigma_gyro,
            errors.sigma_acc,
            angle.to_degrees(),
            quantum.map_or(String::new(), |(qg, qa)| format!(
                ", quantised {qg:.1e} rad/s / {qa:.1e} m/s²"
            ))
        ));
        out.push(seq);
    }
    Ok((out, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sims(sources: &[&str], seed: u64) -> (Vec<Sequence>, Vec<String>) {
        training_drives(&TrainingSims {
            drives: 12,
            seconds: 30.0,
            seed,
            sources: sources.iter().map(|s| s.to_string()).collect(),
            max_mount_deg: 10.0,
        })
        .expect("simulate")
    }

    #[test]
    fn drives_vary_and_draw_only_from_the_allowed_vehicles() {
        let (drives, notes) = sims(&["kitti", "comma2k19"], 4);
        assert_eq!(drives.len(), 12);
        let rates: std::collections::BTreeSet<u64> = drives
            .iter()
            .map(|d| {
                let n = d.imu.len() as f64;
                (n / (d.imu[d.imu.len() - 1].t - d.imu[0].t + 1.0 / 30.0)).round() as u64
            })
            .collect();
        assert!(rates.len() >= 3, "rates drawn: {rates:?}");
        for n in &notes {
            assert!(!n.contains("wid") && !n.contains("vn100"), "{n}");
            // comma2k19 never stops: it can only give the ride.
            assert!(n.contains("idles like kitti"), "{n}");
        }
        assert!(drives
            .iter()
            .all(|d| d.source == "sim" && d.gt.len() == d.imu.len()));
    }

    #[test]
    fn the_same_seed_gives_the_same_drives() {
        let (a, na) = sims(&["wid", "vn100"], 9);
        let (b, nb) = sims(&["wid", "vn100"], 9);
        assert_eq!(na, nb);
        assert!(a.iter().zip(&b).all(|(x, y)| x.imu == y.imu));
        let (c, _) = sims(&["wid", "vn100"], 10);
        assert_ne!(a[0].imu, c[0].imu);
    }
}
