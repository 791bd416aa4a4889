use super::*;
use crate::dataset::labels::{LabelConfig, Labels};
use crate::dataset::Rejections;
use crate::detector::amvd::tests::{detector, stop_and_go};
use crate::detector::amvd::ClassicalConfig;
use crate::detector::score::{confusion, predict};
use crate::detector::Thresholds;
use crate::nav::imu::{ImuSample, MotionFlags};
use crate::report::detectors::{format_table, DetectorRow};
use std::path::{Path, PathBuf};

fn sequence(name: &str, imu: Vec<ImuSample>) -> Sequence {
    Sequence {
        name: name.into(),
        source: "synthetic".into(),
        dir: PathBuf::new(),
        imu,
        gt: Vec::new(),
        rejected: Rejections::default(),
    }
}

fn vel_truth(standing: &[bool], available: bool) -> Truth {
    Truth {
        labels: Labels {
            flags: standing
                .iter()
                .map(|&vel| MotionFlags {
                    vel,
                    ..MotionFlags::NONE
                })
                .collect(),
            available: MotionFlags {
                vel: available,
                ..MotionFlags::NONE
            },
        },
        labelled: vec![true; standing.len()],
    }
}

#[test]
fn grid_search_recovers_the_synthetic_stop() {
    let (imu, standing) = stop_and_go(5);
    let n = imu.len();
    let seq = sequence("stop_and_go", imu);
    let mut truth = vel_truth(&standing, true);
    // The first second is "unlabelled" and wrongly marked as a stop: it must not count.
    truth.labelled[..100].iter_mut().for_each(|m| *m = false);
    truth.labels.flags[..100]
        .iter_mut()
        .for_each(|z| z.vel = true);
    // A sequence whose truth cannot label z^VEL: ignored entirely.
    let (other_imu, other_standing) = stop_and_go(6);
    let other = sequence("unavailable", other_imu);
    let mut other_truth = vel_truth(&other_standing, false);
    other_truth
        .labels
        .flags
        .iter_mut()
        .for_each(|z| z.vel = !z.vel);

    let gammas = default_gammas();
    let data = [(&seq, &truth), (&other, &other_truth)];
    let best = grid_search(&data, Profile::Vel, &DEFAULT_WINDOWS, &gammas)
        .unwrap_or_else(|| panic!("no grid point"));
    let c = best.confusion;
    println!("synthetic: {} {c:?} F1 {:.4}", best.config.label(), c.f1());
    assert_eq!(c.total(), (n - 100) as u64);
    assert!(c.f1() > 0.98, "{c:?}");
    // Between the standing statistic (3·0.01² = 3e-4) and the driving one (≥ 3·0.15²).
    assert!((3e-4..0.07).contains(&best.config.gamma), "{best:?}");
    assert_eq!(best.config.statistic, Statistic::AccVariance);
    // Clean classes and sharp edges: a centred window errs over ~W/2 samples at each of
    // the two edges, so the shortest windows win.
    assert!(best.config.window <= 20, "{best:?}");
    // The binned counts equal scoring the chosen detector directly.
    let pred: Vec<MotionFlags> = best
        .config
        .detect(&seq.imu, Alignment::Centred, DEFAULT_MAX_GAP_S)
        .into_iter()
        .map(|vel| MotionFlags {
            vel,
            ..MotionFlags::NONE
        })
        .collect();
    assert_eq!(
        confusion(&pred, &truth.labels.flags, &truth.labelled, Profile::Vel),
        c
    );
    assert_eq!(
        grid_search(&data[..1], Profile::Vel, &DEFAULT_WINDOWS, &gammas),
        Some(best)
    );
    // Windows too short for a variance are skipped; an empty grid has no best point.
    assert!(grid_table(
        &data,
        Profile::Vel,
        Statistic::AccVariance,
        Alignment::Centred,
        &[0, 1],
        &gammas
    )
    .is_empty());
    assert_eq!(grid_search(&data, Profile::Vel, &[], &gammas), None);
    assert_eq!(
        grid_search(&data[1..], Profile::Vel, &DEFAULT_WINDOWS, &gammas),
        None
    );
}

#[test]
fn log_grid_is_exact_at_the_decades() {
    assert_eq!(log_grid(-1, 1, 2).len(), 5);
    assert_eq!(log_grid(-3, 0, 10)[0], 1e-3);
}

fn data_root() -> Option<PathBuf> {
    crate::dataset::shared::dir("", "")
}

fn load(dir: &Path) -> (Sequence, Truth) {
    let seq = crate::dataset::load(dir).unwrap_or_else(|e| panic!("{e}"));
    let truth = Truth::of(&seq, &LabelConfig::for_sequence(&seq));
    (seq, truth)
}

#[test]
fn grid_search_on_a_real_wid_trial() {
    let Some(root) = data_root() else { return };
    let (seq, truth) = load(&root.join("wid/trial02"));
    let best = grid_search(
        &[(&seq, &truth)],
        Profile::Vel,
        &DEFAULT_WINDOWS,
        &default_gammas(),
    )
    .unwrap_or_else(|| panic!("no labelled sample"));
    let c = best.confusion;
    println!(
        "wid/trial02: ideal {} {c:?} precision {:.3} recall {:.3}",
        best.config.label(),
        c.precision(),
        c.recall()
    );
    // The idling DOT vibrates as much at rest as while driving, so the AMVD is weak here;
    // the search must still put γ between the typical T of the stops and of the driving,
    // and beat by far the F1 of "always stopped" (2p / (1 + p), p the share of stops).
    let t = best
        .config
        .statistic(&seq.imu, Alignment::Centred, DEFAULT_MAX_GAP_S);
    let median = |stopped: bool| {
        let mut v: Vec<f64> = (0..t.len())
            .filter(|&i| truth.labelled[i] && truth.labels.flags[i].vel == stopped)
            .map(|i| t[i])
            .collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let (at_rest, driving) = (median(true), median(false));
    println!("median T at rest {at_rest:.3}, driving {driving:.3}");
    assert!(
        at_rest < best.config.gamma && best.config.gamma < driving,
        "{best:?}"
    );
    let p = (c.tp + c.fn_) as f64 / c.total() as f64;
    assert!(
        c.f1() > 2.0 * (2.0 * p / (1.0 + p)),
        "{c:?}, share of stops {p:.3}"
    );
}

/// The ideal-classical-detector numbers of the issue note: all WID trials together and the
/// KITTI drives with stops (info.json "stops" > 0), plus the time of one grid search over
/// every shared sequence. Run with
/// `cargo test --lib amvd::tests::report -- --ignored --nocapture`.
#[test]
#[ignore]
fn report() {
    let Some(root) = data_root() else { return };
    let started = std::time::Instant::now();
    let mut all: Vec<(String, bool, Sequence, Truth)> = Vec::new();
    for source in ["wid", "kitti", "comma2k19"] {
        let Ok(entries) = std::fs::read_dir(root.join(source)) else {
            continue;
        };
        let mut dirs: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        dirs.sort();
        for dir in dirs {
            let info = std::fs::read_to_string(dir.join("info.json")).unwrap_or_default();
            let info: serde_json::Value = serde_json::from_str(&info).unwrap_or_default();
            let stops = info["stops"].as_u64().unwrap_or(0) > 0;
            let (seq, truth) = load(&dir);
            all.push((source.to_string(), stops, seq, truth));
        }
    }
    let samples: usize = all.iter().map(|(_, _, s, _)| s.imu.len()).sum();
    println!(
        "loaded {} sequences, {samples} IMU samples, in {:.1} s",
        all.len(),
        started.elapsed().as_secs_f64()
    );
    let gammas = default_gammas();
    let everything: Vec<(&Sequence, &Truth)> = all.iter().map(|(_, _, s, t)| (s, t)).collect();
    let started = std::time::Instant::now();
    let best = grid_search(&everything, Profile::Vel, &DEFAULT_WINDOWS, &gammas);
    println!(
        "grid search z^VEL over all sequences ({} W x {} γ): {:.2} s, best {:?}",
        DEFAULT_WINDOWS.len(),
        gammas.len(),
        started.elapsed().as_secs_f64(),
        best.map(|b| b.config.label())
    );

    let mut rows = Vec::new();
    for (set, pick) in [
        (
            "WID",
            (|src: &str, _| src == "wid") as fn(&str, bool) -> bool,
        ),
        ("KITTI stops", |src: &str, stops| src == "kitti" && stops),
    ] {
        let members: Vec<&(String, bool, Sequence, Truth)> = all
            .iter()
            .filter(|(src, stops, _, _)| pick(src, *stops))
            .collect();
        let data: Vec<(&Sequence, &Truth)> = members.iter().map(|(_, _, s, t)| (s, t)).collect();
        let names: Vec<&str> = members.iter().map(|(_, _, s, _)| s.name.as_str()).collect();
        println!("{set}: {} sequences: {}", data.len(), names.join(" "));
        for profile in Profile::ALL {
            let mut statistics = vec![Statistic::for_profile(profile)];
            if profile == Profile::Vel {
                statistics.push(Statistic::GyroEnergy);
            }
            for statistic in statistics {
                let table = grid_table(
                    &data,
                    profile,
                    statistic,
                    Alignment::Centred,
                    &DEFAULT_WINDOWS,
                    &gammas,
                );
                let Some(best) = best_f1(&table) else {
                    println!("{set} {profile}: not labelled");
                    continue;
                };
                rows.push(DetectorRow {
                    name: format!("{set}: ideal {}", best.config.label()),
                    profile,
                    confusion: best.confusion,
                });
                // The same channel streaming (trailing window, causal).
                let config = ClassicalConfig::default().with(profile, best.config);
                let mut det = detector(config);
                let streaming = data
                    .iter()
                    .map(|(seq, truth)| {
                        let pred = predict(&mut det, &seq.imu, &Thresholds::default());
                        truth.confusion(&pred, profile)
                    })
                    .sum();
                rows.push(DetectorRow {
                    name: format!("{set}: streaming {}", best.config.label()),
                    profile,
                    confusion: streaming,
                });
                // Precision-first alternative: the best recall at precision ≥ 0.99.
                let strict = table
                    .iter()
                    .filter(|p| p.confusion.precision() >= 0.99)
                    .max_by(|a, b| a.confusion.recall().total_cmp(&b.confusion.recall()));
                if let Some(p) = strict {
                    rows.push(DetectorRow {
                        name: format!("{set}: P≥0.99 {}", p.config.label()),
                        profile,
                        confusion: p.confusion,
                    });
                }
            }
        }
    }
    println!("{}", format_table(&rows));
    println!(
        "{}",
        serde_json::to_string_pretty(&rows).unwrap_or_default()
    );
}
