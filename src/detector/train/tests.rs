use super::augment::{reverse_in_time, scale_spread};
use super::data::Window;
use super::loss::validation_loss;
use super::*;
use crate::detector::features::{feature_count, BASE_FEATURES};
use crate::detector::invariant::INVARIANT_FEATURES;
use crate::nav::imu::{ImuSample, MotionFlags};
use nalgebra::Vector3;
use rand_distr::{Distribution, StandardNormal};

#[test]
fn calibration_needs_the_precision_and_half_the_stops() {
    // 10 stop blocks scoring 0.55, 0.595, …, 0.955 and 10 moving blocks: 8 at 0.52, 2 at 0.90.
    let mut pairs: Vec<(f32, bool)> = (0..10).map(|k| (0.55 + 0.045 * k as f32, true)).collect();
    pairs.extend((0..8).map(|_| (0.52, false)));
    pairs.extend((0..2).map(|_| (0.90, false)));
    // Precision 0.8: 0.53 flags all ten stops and the two loud moving blocks (10/12).
    let (th, (p, r)) = choose_threshold(&pairs, 0.8, 0.95);
    assert!(
        (th - 0.53).abs() < 1e-6 && (p - 10.0 / 12.0).abs() < 1e-9 && r == 1.0,
        "{th} {p} {r}"
    );
    // Precision 0.99 is first reached at 0.91, where 2 stops of 10 are left: refused, the
    // default is kept.
    let c91 = confusion_at(&pairs, 0.91);
    let (p91, r91) = (c91.precision(), c91.recall());
    assert!(p91 == 1.0 && (r91 - 0.2).abs() < 1e-9, "{p91} {r91}");
    let (th, (_, r)) = choose_threshold(&pairs, 0.99, 0.95);
    assert_eq!(th, 0.95);
    assert!((r - 0.1).abs() < 1e-9, "{r}");
    // No stop at all: the default, with no recall.
    let none: Vec<(f32, bool)> = (0..5).map(|_| (0.9, false)).collect();
    let (th, (p, r)) = choose_threshold(&none, 0.9, 0.9);
    assert_eq!(th, 0.9);
    assert!(p == 0.0 && r.is_nan(), "{p} {r}");
}
use crate::detector::front_end::sequence_features;
use crate::sim::{simulate, urban_drive, ImuErrors};

fn sim_seq(seed: u64, secs: f64) -> TrainSeq {
    let sc = urban_drive(secs, seed).expect("scenario");
    let d = simulate(&sc, 100.0, &ImuErrors::mti300(), seed).expect("sim");
    let mut s = d.to_sequence(&format!("sim{seed}"));
    s.source = "sim".into();
    TrainSeq::from_sequence(&s)
}

fn quiet_train(data: &[TrainSeq], val: &[TrainSeq], cfg: &TrainConfig) -> (Model, TrainReport) {
    train(
        data,
        val,
        cfg,
        Thresholds::default(),
        &mut |_, _, _| {},
        &mut |_| {},
    )
    .expect("train")
}

fn small() -> TrainConfig {
    TrainConfig {
        hidden: 8,
        head_hidden: 8,
        window_s: 20.0,
        batch: 2,
        batches_per_epoch: 4,
        max_epochs: 3,
        patience: 10,
        lr: 1e-2,
        min_epochs: 1,
        ..TrainConfig::default()
    }
}

/// 10 s at 100 Hz: driving, a stop from 4 s to 7 s, driving; vel labelled only.
fn stop_seq() -> TrainSeq {
    let n = 1000;
    let imu: Vec<ImuSample> = (0..n)
        .map(|i| ImuSample {
            t: i as f64 * 0.01,
            gyro: Vector3::new(0.01, 0.02, 0.3),
            acc: Vector3::new(0.5, 1.5, 9.8),
        })
        .collect();
    let flags: Vec<MotionFlags> = (0..n)
        .map(|i| MotionFlags {
            vel: (400..700).contains(&i),
            ..MotionFlags::NONE
        })
        .collect();
    TrainSeq {
        name: "stop".into(),
        source: "test".into(),
        rate: 100.0,
        imu,
        flags,
        mask: vec![[true, false, false, false]; n],
        stop_starts: vec![(400, 700)],
        vel_changes: vec![400, 700],
    }
}

#[test]
fn loss_weights_emphasise_stop_edges_and_follow_the_mask() {
    let seq = stop_seq();
    let cfg = TrainConfig {
        profile_weight: [3.0, 2.0, 1.0, 1.0],
        boundary_weight: 4.0,
        boundary_s: 0.5,
        ..TrainConfig::default()
    };
    let w = LossWeights::of(&cfg, Some(100.0));
    // Far from an edge: the profile weight; unlabelled profiles stay 0.
    assert_eq!(w.at(&seq, 100), [3.0, 0.0, 0.0, 0.0]);
    assert_eq!(w.at(&seq, 550), [3.0, 0.0, 0.0, 0.0]);
    // Within 0.5 s (50 samples) either side of the stop's start and end: ×4 on z^VEL.
    for i in [350, 399, 400, 450, 650, 700, 750] {
        assert_eq!(w.at(&seq, i), [12.0, 0.0, 0.0, 0.0], "sample {i}");
    }
    for i in [349, 451, 649, 751] {
        assert_eq!(w.at(&seq, i), [3.0, 0.0, 0.0, 0.0], "sample {i}");
    }
    // Plain weights are the mask.
    assert_eq!(LossWeights::PLAIN.at(&seq, 400), [1.0, 0.0, 0.0, 0.0]);
}

/// A tiny model's configuration, normalised on `seq`'s block features.
fn tiny_config(seq: &TrainSeq) -> ModelConfig {
    ModelConfig {
        normalisation: Normalisation::fit(
            sequence_features(&seq.imu, 10, 0).0.iter(),
            BASE_FEATURES,
        ),
        ..ModelConfig::untrained(Arch::Shared, 4, 4, InputKind::Raw, 10, 0)
    }
}

/// No noise, bias or mounting rotation: only the augmentations a test switches on.
fn exact_only() -> Augment {
    Augment {
        gyro_noise: 0.0,
        acc_noise: 0.0,
        gyro_bias: 0.0,
        acc_bias: 0.0,
        mount_deg: 0.0,
        ..Augment::default()
    }
}

#[test]
fn masked_before_rest_vel_and_ang_count_from_the_first_still_window_on() {
    // Moving for the first 4 s, then still: the static test's first window ends 1.5 s later.
    let mut seq = stop_seq();
    for (i, s) in seq.imu.iter_mut().enumerate().take(400) {
        s.acc.x += (i as f64 * 0.02).sin();
    }
    seq.mask = vec![[true; 4]; seq.imu.len()];
    let init = crate::nav::init::InitConfig::default();
    let mut finder = crate::nav::still::StopFinder::new(init.still(), init.min_stop_s);
    let seen = seq
        .imu
        .iter()
        .position(|s| finder.push(s).is_some())
        .expect("still");
    assert!((540..=560).contains(&seen), "{seen}");
    let mc = tiny_config(&seq);
    let masked = TrainConfig {
        mask_before_rest: true,
        ..TrainConfig::default()
    };
    let w = window(&seq, 0, 1000, 0, &mc, &LossWeights::of(&masked, None), None);
    let plain = window(
        &seq,
        0,
        1000,
        0,
        &mc,
        &LossWeights::of(&TrainConfig::default(), None),
        None,
    );
    assert_eq!(w.m.len(), plain.m.len());
    // A prefix of blocks (those ending before `seen`, 10 samples each) loses z^VEL and z^ANG.
    let held = w.m.iter().take_while(|m| m[0] == 0.0).count();
    assert!(held.abs_diff(seen / 10) <= 1, "{held} blocks for {seen}");
    for (k, (m, p)) in w.m.iter().zip(&plain.m).enumerate() {
        assert_eq!(m[2..], p[2..], "block {k}");
        if k < held {
            assert_eq!(m[1], 0.0, "block {k}");
            assert!(p[0] > 0.0 && p[1] > 0.0);
        } else {
            assert_eq!(m, p, "block {k}");
        }
    }
}

#[test]
fn mirroring_turns_a_left_turn_into_a_right_turn() {
    let seq = stop_seq();
    let mc = tiny_config(&seq);
    let norm = mc.normalisation.clone();
    let plain = window(&seq, 0, 200, 0, &mc, &LossWeights::PLAIN, None);
    let aug = Augment {
        mirror: true,
        ..exact_only()
    };
    let mut rng = StdRng::seed_from_u64(3);
    let (mut same, mut mirrored) = (0, 0);
    for _ in 0..40 {
        let w = window(
            &seq,
            0,
            200,
            0,
            &mc,
            &LossWeights::PLAIN,
            Some((&aug, &mut rng)),
        );
        assert_eq!(w.y, plain.y, "labels are unchanged");
        let raw = |x: &Features, k: usize| x[k] * norm.std[k] + norm.mean[k];
        let (f, p) = (&w.x[0], &plain.x[0]);
        if (raw(f, 2) - raw(p, 2)).abs() < 1e-4 {
            same += 1;
            assert!((raw(f, 4) - raw(p, 4)).abs() < 1e-4);
        } else {
            mirrored += 1;
            // ω = (−ωx, ωy, −ωz), a = (ax, −ay, az).
            assert!((raw(f, 0) + raw(p, 0)).abs() < 1e-4, "ωx");
            assert!((raw(f, 1) - raw(p, 1)).abs() < 1e-4, "ωy");
            assert!((raw(f, 2) + raw(p, 2)).abs() < 1e-4, "ωz");
            assert!((raw(f, 3) - raw(p, 3)).abs() < 1e-4, "ax");
            assert!((raw(f, 4) + raw(p, 4)).abs() < 1e-4, "ay");
            assert!((raw(f, 5) - raw(p, 5)).abs() < 1e-4, "az");
        }
    }
    assert!(
        same > 5 && mirrored > 5,
        "{same} plain, {mirrored} mirrored"
    );
}

#[test]
fn a_low_passed_window_reads_as_an_imu_that_filters_its_output() {
    // The stop drive with white noise on every channel (σ 0.05): filtered at 5–30 Hz the
    // in-block spread falls (by 1.4–3.5× at 100 Hz), the means stay.
    let mut seq = stop_seq();
    let mut rng = StdRng::seed_from_u64(9);
    for s in &mut seq.imu {
        for k in 0..3 {
            let (g, a): (f64, f64) = (
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            s.gyro[k] += 0.05 * g;
            s.acc[k] += 0.05 * a;
        }
    }
    let mc = tiny_config(&seq);
    let norm = mc.normalisation.clone();
    let raw = |x: &Features, k: usize| x[k] * norm.std[k] + norm.mean[k];
    let plain = window(&seq, 0, 600, 0, &mc, &LossWeights::PLAIN, None);
    let mean_of = |w: &Window, k: usize| {
        w.x.iter().map(|f| f64::from(raw(f, k))).sum::<f64>() / w.x.len() as f64
    };
    for (share, filtered) in [(0.0, false), (1.0, true)] {
        let aug = Augment {
            low_pass: share,
            ..exact_only()
        };
        let mut rng = StdRng::seed_from_u64(4);
        let w = window(
            &seq,
            0,
            600,
            0,
            &mc,
            &LossWeights::PLAIN,
            Some((&aug, &mut rng)),
        );
        assert_eq!(w.y, plain.y, "labels are unchanged");
        for k in 0..6 {
            let (mean, spread) = (mean_of(&w, k) - mean_of(&plain, k), k + 6);
            let fall = mean_of(&plain, spread) - mean_of(&w, spread);
            assert!(
                mean.abs() < 0.01,
                "share {share}: channel {k} mean moved by {mean}"
            );
            if filtered {
                assert!(
                    fall > 0.3,
                    "share {share}: channel {k} log-spread fell by {fall}"
                );
            } else {
                assert!(
                    fall.abs() < 1e-9,
                    "share {share}: channel {k} log-spread {fall}"
                );
            }
        }
    }
}

#[test]
fn time_reversal_plays_the_samples_backwards_turned_round() {
    let mut imu: Vec<ImuSample> = [1.0, 2.0, 4.0]
        .iter()
        .map(|&t| ImuSample {
            t,
            gyro: Vector3::new(t, 2.0 * t, 3.0 * t),
            acc: Vector3::new(-t, -2.0 * t, 9.8 + t),
        })
        .collect();
    reverse_in_time(&mut imu);
    let t: Vec<f64> = imu.iter().map(|s| s.t).collect();
    assert_eq!(t, [1.0, 3.0, 4.0], "same span, still increasing");
    // The first sample is the old last one (t = 4): ω = (ωx, ωy, −ωz), a = (−ax, −ay, az).
    assert_eq!(imu[0].gyro, Vector3::new(4.0, 8.0, -12.0));
    assert_eq!(imu[0].acc, Vector3::new(4.0, 8.0, 13.8));
    assert_eq!(imu[2].gyro, Vector3::new(1.0, 2.0, -3.0));
    reverse_in_time(&mut []);
}

#[test]
fn a_reversed_window_brakes_into_the_stop_it_started_from() {
    // A drive whose rates and forces change with time, stopped for samples 400..700.
    let mut seq = stop_seq();
    for (i, s) in seq.imu.iter_mut().enumerate() {
        let x = i as f64 / 100.0;
        s.gyro = Vector3::new(0.01 * x, -0.02 * x, 0.1 + 0.05 * x * x);
        s.acc = Vector3::new(0.3 * x, 1.0 - 0.1 * x, 9.8 + 0.01 * x);
    }
    let mc = tiny_config(&seq);
    let norm = mc.normalisation.clone();
    // Samples 300..900: 60 blocks, the stop in blocks 10..40.
    let plain = window(&seq, 300, 600, 0, &mc, &LossWeights::PLAIN, None);
    let stopped =
        |y: &[[f32; 4]]| -> Vec<usize> { (0..y.len()).filter(|&j| y[j][0] == 1.0).collect() };
    assert_eq!(stopped(&plain.y), (10..40).collect::<Vec<_>>());
    let aug = Augment {
        reverse: true,
        ..exact_only()
    };
    let mut rng = StdRng::seed_from_u64(5);
    let raw = |x: &Features, k: usize| x[k] * norm.std[k] + norm.mean[k];
    let (mut same, mut reversed) = (0, 0);
    for _ in 0..40 {
        let w = window(
            &seq,
            300,
            600,
            0,
            &mc,
            &LossWeights::PLAIN,
            Some((&aug, &mut rng)),
        );
        assert_eq!(w.x.len(), 60);
        if w.y == plain.y {
            same += 1;
            continue;
        }
        reversed += 1;
        // Block j now holds the samples of block 59 − j; the stop is in blocks 20..50,
        // after 20 s of driving.
        assert_eq!(stopped(&w.y), (20..50).collect::<Vec<_>>());
        for j in 0..60 {
            let (f, p) = (&w.x[j], &plain.x[59 - j]);
            for (k, sign) in [1.0, 1.0, -1.0, -1.0, -1.0, 1.0].into_iter().enumerate() {
                let (got, want) = (raw(f, k), sign * raw(p, k));
                assert!(
                    (got - want).abs() < 1e-3,
                    "block {j} mean {k}: {got} vs {want}"
                );
                // The spread of a block does not depend on the order or the sign.
                let (got, want) = (raw(f, 6 + k), raw(p, 6 + k));
                assert!((got - want).abs() < 1e-3, "block {j} spread {k}");
            }
        }
    }
    assert!(
        same > 5 && reversed > 5,
        "{same} plain, {reversed} reversed"
    );
}

#[test]
fn vibration_gain_equals_scaling_the_samples_about_their_block_mean() {
    // One block of 10 samples with a spread on every channel.
    let raw: Vec<ImuSample> = (0..10)
        .map(|i| {
            let w = (i as f64 * 1.3).sin();
            ImuSample {
                t: i as f64 * 0.01,
                gyro: Vector3::new(0.01 * w, -0.02 * w, 0.005 * w * w),
                acc: Vector3::new(0.3 * w, 9.8 + 0.1 * w * w, -0.2 * w),
            }
        })
        .collect();
    let gain = [2.0, 0.5, 1.5, 0.7, 3.0, 1.0];
    let (f, _) = sequence_features(&raw, 10, 0);
    let mut scaled = f[0];
    scale_spread(&mut scaled, &gain, BASE_FEATURES);
    let n = raw.len() as f64;
    let mg: Vector3<f64> = raw.iter().map(|s| s.gyro).sum::<Vector3<f64>>() / n;
    let ma: Vector3<f64> = raw.iter().map(|s| s.acc).sum::<Vector3<f64>>() / n;
    let shaken: Vec<ImuSample> = raw
        .iter()
        .map(|s| {
            let dg = s.gyro - mg;
            let da = s.acc - ma;
            ImuSample {
                t: s.t,
                gyro: mg + Vector3::new(gain[0] * dg.x, gain[1] * dg.y, gain[2] * dg.z),
                acc: ma + Vector3::new(gain[3] * da.x, gain[4] * da.y, gain[5] * da.z),
            }
        })
        .collect();
    let (want, _) = sequence_features(&shaken, 10, 0);
    for k in 0..BASE_FEATURES {
        assert!(
            (scaled[k] - want[0][k]).abs() < 1e-4,
            "feature {k}: {} vs {}",
            scaled[k],
            want[0][k]
        );
    }
}

#[test]
fn stable_bce_matches_the_definition_and_survives_large_logits() {
    let d = Device::Cpu;
    let x = Tensor::new(&[[-200f32, -1.0, 0.0, 3.0, 200.0]], &d).expect("t");
    let y = Tensor::new(&[[0f32, 1.0, 1.0, 0.0, 1.0]], &d).expect("t");
    let m = Tensor::new(&[[1f32, 1.0, 1.0, 1.0, 0.0]], &d).expect("t");
    let l = masked_bce(&x, &y, &m)
        .expect("bce")
        .to_scalar::<f32>()
        .expect("scalar");
    let p = |v: f64| 1.0 / (1.0 + (-v).exp());
    // −log(1−σ(−200)) ≈ 0, −log σ(−1), −log σ(0), −log(1−σ(3)); the masked 200 is ignored.
    let want = (0.0 - p(-1.0).ln() - p(0.0).ln() - (1.0 - p(3.0)).ln()) / 4.0;
    assert!((l as f64 - want).abs() < 1e-5, "{l} vs {want}");
    assert!(l.is_finite());
}

#[test]
fn a_short_training_run_lowers_the_loss_and_is_deterministic() {
    for (inputs, spread) in [
        (InputKind::Raw, 0),
        (InputKind::Raw, 5),
        (InputKind::Invariant, 0),
    ] {
        short_training_run_lowers_the_loss(inputs, spread);
    }
}

fn short_training_run_lowers_the_loss(inputs: InputKind, spread: usize) {
    let data = vec![sim_seq(1, 120.0), sim_seq(2, 120.0)];
    let val = vec![sim_seq(3, 60.0)];
    let cfg = TrainConfig {
        inputs,
        spread_blocks: spread,
        ..small()
    };
    let untrained = {
        let mc = model_config(&data, &cfg, Thresholds::default());
        validation_loss(&Model::init(mc, cfg.seed).expect("init"), &val).expect("val")
    };
    let mut losses = Vec::new();
    let (model, report) = train(
        &data,
        &val,
        &cfg,
        Thresholds::default(),
        &mut |_, _, l| losses.push(l),
        &mut |_| {},
    )
    .expect("train");
    let want = match inputs {
        InputKind::Raw => feature_count(spread),
        InputKind::Invariant => INVARIANT_FEATURES,
    };
    assert_eq!(model.net.cfg.features(), want);
    assert!(
        report.best_val_loss < untrained,
        "spread {spread}: validation loss {} not below the untrained {untrained}",
        report.best_val_loss
    );
    let (_, again) = quiet_train(&data, &val, &cfg);
    assert_eq!(
        report.best_val_loss, again.best_val_loss,
        "same seed, same result"
    );
    assert!(validation_loss(&model, &val).expect("val") <= untrained);
}

#[test]
fn fine_tuning_starts_from_the_model_and_never_returns_it_worse() {
    let data = vec![sim_seq(1, 120.0)];
    let val = vec![sim_seq(3, 60.0)];
    let cfg = small();
    let (model, _) = quiet_train(&data, &val, &cfg);
    let before = validation_loss(&model, &val).expect("val");
    let norm = model.net.cfg.normalisation.clone();
    // Nothing to learn at a zero learning rate: the model comes back as it was, and its
    // shape and normalisation win over the configuration's.
    let frozen = TrainConfig {
        lr: 0.0,
        hidden: 99,
        ..cfg.clone()
    };
    let (same, rep) =
        fine_tune(model, &data, &val, &frozen, &mut |_, _, _| {}, &mut |_| {}).expect("tune");
    assert_eq!(rep.best_epoch, 0, "no epoch beat the starting model");
    assert_eq!(same.net.cfg.hidden, cfg.hidden);
    assert_eq!(same.net.cfg.normalisation, norm);
    assert_eq!(validation_loss(&same, &val).expect("val"), before);
    // Learning: the validation loss can only go down.
    let (tuned, _) =
        fine_tune(same, &data, &val, &cfg, &mut |_, _, _| {}, &mut |_| {}).expect("tune");
    assert!(validation_loss(&tuned, &val).expect("val") <= before);
}

#[test]
fn random_windows_vary_their_history_in_a_drive_shorter_than_the_window() {
    // 300 samples, stop at 100..200, 1000-sample windows.
    let mut seq = stop_seq();
    seq.imu.truncate(300);
    seq.stop_starts = vec![(100, 200)];
    let mut rng = StdRng::seed_from_u64(5);
    let starts: Vec<usize> = (0..400)
        .map(|_| window_start(&seq, 1000, 0, &mut rng))
        .collect();
    // Old rule: outside the stops, the window must fit, so it starts at 0.
    assert!(starts.iter().all(|&s| s == 0 || (100..200).contains(&s)));
    let starts: Vec<usize> = (0..400)
        .map(|_| window_start(&seq, 1000, 50, &mut rng))
        .collect();
    let in_stop = starts.iter().filter(|s| (100..200).contains(*s)).count();
    // Half start in the stop, and of the other half 100 of 250 starts fall in it too: 280.
    assert!((240..320).contains(&in_stop), "{in_stop}");
    // The others spread over 0..250 (leaving 50 samples), some before the stop with a
    // different history each time, some after it.
    assert!(starts.iter().all(|&s| s < 250));
    let before: std::collections::BTreeSet<usize> =
        starts.iter().copied().filter(|&s| s < 100).collect();
    assert!(before.len() > 20, "{before:?}");
    assert!(starts.iter().any(|&s| s >= 200));
    // A drive with no stop: all anywhere.
    seq.stop_starts.clear();
    assert!((0..50).all(|_| window_start(&seq, 1000, 50, &mut rng) < 250));
}

#[test]
fn min_epochs_keeps_no_weights_from_before_it() {
    let data = vec![sim_seq(1, 60.0)];
    let val = vec![sim_seq(3, 30.0)];
    let cfg = TrainConfig {
        max_epochs: 3,
        min_epochs: 3,
        min_window_s: 5.0,
        ..small()
    };
    let (_, report) = quiet_train(&data, &val, &cfg);
    let reports = &report.epochs;
    assert_eq!(report.best_epoch, 3);
    assert_eq!(reports.iter().filter(|r| r.best).count(), 1);
    assert!(
        reports.iter().all(|r| r.lr == cfg.lr),
        "no halving before epoch 3"
    );
    // With a budget shorter than min_epochs the last weights are kept, not the initial ones.
    let cfg = TrainConfig {
        max_epochs: 2,
        min_epochs: 5,
        ..cfg
    };
    let (_, report) = quiet_train(&data, &val, &cfg);
    assert_eq!(report.best_epoch, 2);
    assert!(report.best_val_loss.is_finite());
}
