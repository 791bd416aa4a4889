use super::*;
use crate::detector::Thresholds;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const DT: f64 = 0.01;

/// 30 s at 100 Hz: driving 0–10 s, standing 10–20 s, driving 20–30 s. Driving: speeding
/// up and slowing down (ax), turning (ay, ωz), road vibration of 0.15 m/s² and 0.01 rad/s
/// per axis; standing: 0.01 m/s² and 0.001 rad/s of sensor noise. Also returns the
/// standing flag of each sample.
pub(crate) fn stop_and_go(seed: u64) -> (Vec<ImuSample>, Vec<bool>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let unit = Normal::new(0.0, 1.0).unwrap_or_else(|e| panic!("{e}"));
    let mut noise = |sd: f64| Vector3::from_fn(|_, _| sd * unit.sample(&mut rng));
    (0..3000)
        .map(|k| {
            let t = k as f64 * DT;
            let standing = (10.0..20.0).contains(&t);
            let g = Vector3::new(0.0, 0.0, 9.81);
            let s = if standing {
                ImuSample::new(t, noise(0.001), g + noise(0.01))
            } else {
                let turn = 0.2 * (0.4 * t).sin();
                let acc = Vector3::new(1.5 * (0.6 * t).sin(), 5.0 * turn, 0.0);
                let gyro = Vector3::new(0.0, 0.0, turn);
                ImuSample::new(t, gyro + noise(0.01), g + acc + noise(0.15))
            };
            (s, standing)
        })
        .unzip()
}

pub(crate) fn detector(config: ClassicalConfig) -> ClassicalDetector {
    ClassicalDetector::new(config).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn amvd_flags_the_stop_after_one_window_and_nothing_while_driving() {
    let (imu, _) = stop_and_go(1);
    let w = 50;
    let mut amvd = detector(ClassicalConfig::amvd(w, 1e-3));
    assert_eq!(amvd.kind(), DetectorKind::Amvd);
    let flags: Vec<_> = imu
        .iter()
        .map(|s| Thresholds::default().flags(&amvd.step(s)))
        .collect();
    let detected = |i: usize| flags[i].vel;
    let (stop, go) = (1000, 2000); // first standing sample, first driving one again
    assert!((0..stop).all(|i| !detected(i)), "false alarm while driving");
    assert!(
        (stop..stop + w - 1).all(|i| !detected(i)),
        "window not full yet"
    );
    assert!((stop + w - 1..go).all(detected), "stop not found");
    // The trailing window leaves the stop within a few samples of moving off.
    let late = (go..imu.len()).filter(|&i| detected(i)).max();
    assert!(late.is_none_or(|i| i < go + 5), "last alarm at {late:?}");
    assert!(flags.iter().all(|z| !z.ang && !z.lat && !z.up));
}

#[test]
fn warm_up_and_gaps_restart_the_window() {
    // Standing still from the first sample, with a 1 s hole at 2 s.
    let (imu, _) = stop_and_go(2);
    let mut still: Vec<ImuSample> = imu[1000..1400].to_vec();
    for (k, s) in still.iter_mut().enumerate() {
        s.t = k as f64 * DT + if k >= 200 { 1.0 } else { 0.0 };
    }
    let w = 20;
    let mut amvd = detector(ClassicalConfig::amvd(w, 1e-3));
    let scores: Vec<f32> = still.iter().map(|s| amvd.step(s).0[0]).collect();
    let on = |r: std::ops::Range<usize>| scores[r].iter().all(|&x| x == 1.0);
    let off = |r: std::ops::Range<usize>| scores[r].iter().all(|&x| x == 0.0);
    assert!(off(0..w - 1) && on(w - 1..200));
    assert!(off(200..200 + w - 1) && on(200 + w - 1..400));
    assert!(amvd.statistics()[0] < 1e-3);
    assert_eq!(amvd.statistics()[1], f64::INFINITY);
    amvd.reset();
    assert_eq!(amvd.step(&still[0]).0[0], 0.0);
}

#[test]
fn streaming_equals_batch_trailing_statistic() {
    let (mut imu, _) = stop_and_go(3);
    for s in &mut imu[1500..] {
        s.t += 0.8; // a gap inside the stop
    }
    let config = ClassicalConfig::amvd(20, 1e-3)
        .with(Profile::Ang, ChannelConfig::are(7, 1e-5))
        .with(
            Profile::Up,
            ChannelConfig {
                sigma: 0.2,
                ..ChannelConfig::amvd(3, 1.0)
            },
        );
    let mut det = detector(config);
    assert_eq!(det.kind(), DetectorKind::Classical);
    let batch: Vec<Vec<f64>> = Profile::ALL
        .iter()
        .map(|&p| match config.channel(p) {
            Some(c) => c.statistic(&imu, Alignment::Trailing, config.max_gap_s),
            None => vec![f64::INFINITY; imu.len()],
        })
        .collect();
    for (i, s) in imu.iter().enumerate() {
        det.step(s);
        for (j, t) in det.statistics().into_iter().enumerate() {
            let b = batch[j][i];
            let same = (t == b) || (t - b).abs() <= 1e-9 * b.abs() + 1e-15;
            assert!(
                same,
                "sample {i}, {}: stream {t}, batch {b}",
                Profile::ALL[j]
            );
        }
    }
    // Both restart at the gap.
    assert!(batch[0][1500..1519].iter().all(|t| t.is_infinite()));
    assert!(batch[0][1519].is_finite());
}

#[test]
fn centred_statistic_matches_its_definition() {
    let (mut imu, _) = stop_and_go(4);
    imu.truncate(60);
    for s in &mut imu[40..] {
        s.t += 1.0;
    }
    let naive = |stat: Statistic, lo: usize, hi: usize| {
        let xs: Vec<Vector3<f64>> = imu[lo..hi].iter().map(|s| stat.input(s)).collect();
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<Vector3<f64>>() / n;
        let sum: f64 = match stat {
            Statistic::AccVariance => xs.iter().map(|x| (x - mean).norm_squared()).sum(),
            Statistic::GyroEnergy => xs.iter().map(|x| x.norm_squared()).sum(),
        };
        sum / (0.25 * n) // σ = 0.5
    };
    for stat in [Statistic::AccVariance, Statistic::GyroEnergy] {
        for w in [5, 6] {
            let t = moving_statistic(&imu, stat, w, 0.5, Alignment::Centred, 0.5);
            for (i, &ti) in t.iter().enumerate() {
                // Segments [0, 40) and [40, 60) (the 1 s gap).
                let (a, b) = if i < 40 { (0, 40) } else { (40, 60) };
                let lo = i.saturating_sub(w / 2).max(a);
                let hi = (i + w.div_ceil(2)).min(b);
                let expected = naive(stat, lo, hi);
                assert!(
                    (ti - expected).abs() <= 1e-9 * expected + 1e-12,
                    "{stat} W={w} i={i}: {ti} vs {expected}"
                );
            }
        }
    }
    // Too few samples left at a clipped edge: +∞.
    let one = moving_statistic(
        &imu[..1],
        Statistic::AccVariance,
        2,
        1.0,
        Alignment::Centred,
        0.5,
    );
    assert_eq!(one, [f64::INFINITY]);
}

#[test]
fn bad_configurations_are_refused_with_the_channel_named() {
    let err = |c: ClassicalConfig| ClassicalDetector::new(c).err().map(|e| e.to_string());
    let msg = err(ClassicalConfig::amvd(1, 1e-3)).unwrap_or_default();
    assert!(msg.contains("vel") && msg.contains("AMVD"), "{msg}");
    let are = ClassicalConfig::default().with(Profile::Ang, ChannelConfig::are(1, 0.0));
    assert!(err(are).unwrap_or_default().contains("gamma"));
    let gap = ClassicalConfig {
        max_gap_s: f64::NAN,
        ..ClassicalConfig::amvd(10, 1e-3)
    };
    assert!(err(gap).unwrap_or_default().contains("max_gap_s"));
    assert!(ClassicalDetector::new(ClassicalConfig::default()).is_ok());
}

#[test]
fn config_round_trips_through_json_and_labels_read_well() {
    let c = ClassicalConfig::amvd(100, 1e-3).with(Profile::Ang, ChannelConfig::are(20, 3.16e-6));
    let json = serde_json::to_string(&c).unwrap_or_default();
    assert_eq!(serde_json::from_str::<ClassicalConfig>(&json).ok(), Some(c));
    let partial: Result<ClassicalConfig, _> =
        serde_json::from_str(r#"{"vel":{"statistic":"acc_variance","window":50,"gamma":0.01}}"#);
    assert_eq!(
        partial.ok().and_then(|p| p.vel),
        Some(ChannelConfig::amvd(50, 0.01))
    );
    assert_eq!(
        ChannelConfig::amvd(100, 1e-3).label(),
        "AMVD (W=100, γ=1e-3)"
    );
    assert_eq!(
        ChannelConfig::are(5, 3.1622776e-5).label(),
        "ARE (W=5, γ=3.16e-5)"
    );
}
