use super::train::{train, Drive, TrainCovConfig};
use super::*;
use crate::dataset::csv_format::Scratch;
use crate::dataset::Sequence;
use crate::detector::spec::DetectorSpec;
use crate::detector::DetectorKind;
use crate::pipeline::PipelineConfig;
use crate::replay::{self, InitChoice, Method, ReplayError};
use crate::sim::{simulate, urban_drive, ImuErrors};
use rand::{Rng, SeedableRng};

fn sim(seed: u64, secs: f64, rate_hz: f64) -> Sequence {
    let sc = urban_drive(secs, seed).expect("scenario");
    simulate(&sc, rate_hz, &ImuErrors::mti300(), seed)
        .expect("simulate")
        .to_sequence(&format!("sim{seed}"))
}

fn config() -> CovConfig {
    let tc = TrainCovConfig::default();
    let n = tc.features.len();
    CovConfig {
        features: tc.features,
        hidden: tc.hidden,
        log10_range: tc.log10_range,
        rates_hz: [80.0, 125.0],
        mean: vec![0.0; n],
        std: vec![1.0; n],
        provenance: serde_json::Value::Null,
    }
}

/// Weights drawn at random (the output biases at the neutral value, plus `shift`).
fn random_model(seed: u64, scale: f64, shift: f64) -> CovModel {
    let cfg = config();
    let n = CovModel::param_count(cfg.features.len(), cfg.hidden);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut theta: Vec<f64> = (0..n)
        .map(|_| {
            if scale > 0.0 {
                rng.random_range(-scale..scale)
            } else {
                0.0
            }
        })
        .collect();
    theta[n - 2] = cfg.neutral_bias(0) + shift;
    theta[n - 1] = cfg.neutral_bias(1) + shift;
    CovModel::from_params(cfg, &theta).expect("model")
}

/// `eval`'s run of `seq`, with `model` under `--covariances learned` (fixed without).
fn run(seq: &Sequence, model: Option<&CovModel>) -> Result<replay::Run, ReplayError> {
    let mut spec = DetectorSpec::new(DetectorKind::Oracle);
    spec.covariances = model.cloned();
    let mut cfg = PipelineConfig::default();
    if model.is_some() {
        cfg.filter.covariances = Covariances::Learned;
    }
    replay::run(
        seq,
        Method::RinsW,
        &spec,
        InitChoice::Auto,
        &cfg,
        &mut |_, _| {},
    )
}

#[test]
fn the_neutral_model_is_the_fixed_noise() {
    let neutral = random_model(1, 0.0, 0.0);
    let f = [3.0f32; MAX_INPUTS];
    let s = neutral.scale(&f);
    // (Within the f32 rounding of the neutral bias.)
    assert!(
        (s.lat - 1.0).abs() < 1e-6 && (s.up - 1.0).abs() < 1e-6,
        "{s:?}"
    );
    let seq = sim(3, 90.0, 100.0);
    let fixed = run(&seq, None).expect("fixed");
    let learned = run(&seq, Some(&neutral)).expect("learned");
    assert_eq!(fixed.outputs.len(), learned.outputs.len());
    for (a, b) in fixed.outputs.iter().zip(&learned.outputs) {
        assert!((a.state.chi.p - b.state.chi.p).norm() < 1e-6, "at {}", a.t);
        assert!((b.noise.lat - 1.0).abs() < 1e-6 && (b.noise.up - 1.0).abs() < 1e-6);
    }
}

#[test]
fn the_factors_stay_within_the_range_whatever_the_input() {
    let m = random_model(2, 50.0, 0.0);
    let ranges = m.cfg.log10_range;
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let mut reached = [[false; 2]; 2];
    for _ in 0..2000 {
        let mut f = [0f32; MAX_INPUTS];
        for x in f.iter_mut() {
            *x = rng.random_range(-1e6f32..1e6f32);
        }
        let s = m.scale(&f);
        for (k, v) in [s.lat, s.up].into_iter().enumerate() {
            let l = v.log10();
            let [lo, hi] = ranges[k];
            assert!(l >= lo - 1e-9 && l <= hi + 1e-9, "{v}");
            reached[k][0] |= l < lo + 0.05 * (hi - lo);
            reached[k][1] |= l > hi - 0.05 * (hi - lo);
        }
    }
    // Each range is reached both ways: the bound, not the weights, holds the factor.
    assert_eq!(reached, [[true; 2]; 2]);
}

/// The training path (features recorded once, factors replayed per candidate) runs the
/// pipeline exactly as the streaming model does in `eval`: the search optimises the number
/// `eval` prints.
#[test]
fn streaming_equals_the_recorded_replay_of_training() {
    let seq = sim(4, 120.0, 100.0);
    let m = random_model(5, 1.0, 0.3);
    let streamed = run(&seq, Some(&m)).expect("streamed");
    let drive = Drive::prepare(
        seq.clone(),
        &DetectorSpec::new(DetectorKind::Oracle),
        &PipelineConfig::default(),
    )
    .expect("prepare");
    let replayed = drive
        .run(Some(&m), &PipelineConfig::default())
        .expect("replayed");
    assert_eq!(streamed.outputs.len(), replayed.outputs.len());
    for (a, b) in streamed.outputs.iter().zip(&replayed.outputs) {
        assert_eq!(a.state.chi.p, b.state.chi.p, "at {}", a.t);
        assert_eq!(a.noise, b.noise, "at {}", a.t);
    }
    // And the model did change the run (else the comparison above says nothing).
    let fixed = run(&seq, None).expect("fixed");
    let moved = fixed
        .outputs
        .iter()
        .zip(&streamed.outputs)
        .map(|(a, b)| (a.state.chi.p - b.state.chi.p).norm())
        .fold(0.0, f64::max);
    assert!(moved > 1e-3, "{moved}");
    assert!(streamed.outputs.iter().any(|o| o.noise.lat < 0.9));
    // The recorded drive's fixed t_rel is eval's (Table I's pairing).
    let vehicle = crate::eval::TRelFrame::Vehicle;
    let m = crate::eval::evaluate(&fixed.trajectory(), &seq.gt, vehicle).expect("metrics");
    assert_eq!(drive.fixed_t_rel, m.t_rel_pct);
}

#[test]
fn training_is_deterministic_and_never_keeps_a_worse_model() {
    let spec = DetectorSpec::new(DetectorKind::Oracle);
    let cfg = PipelineConfig::default();
    let drives: Vec<Drive> = [(11, 100.0), (12, 80.0)]
        .into_iter()
        .map(|(s, secs)| Drive::prepare(sim(s, secs, 100.0), &spec, &cfg).expect("prepare"))
        .collect();
    assert!(drives.iter().all(|d| d.fixed_t_rel.is_some()));
    let tc = TrainCovConfig {
        generations: 3,
        population: 6,
        hidden: 2,
        ..TrainCovConfig::default()
    };
    let tr = [&drives[0]];
    let va = [&drives[1]];
    let go = || train(&tr, &va, &tc, &cfg, &mut |_| {}).expect("train");
    let (a, ra) = go();
    let (b, rb) = go();
    assert_eq!(a.params(), b.params());
    assert_eq!(ra, rb);
    assert_eq!(ra.history.len(), 3);
    assert!(ra.validation <= ra.fixed_validation + 1e-6, "{ra:?}");
    assert!(ra.evaluations >= 18);
    // The kept model gives the validation loss the report says.
    let v = train::loss(&va, Some(&a), &cfg);
    assert_eq!(v, ra.validation);
    // The training drives' rate, with the margin.
    assert!((a.cfg.rates_hz[0] - 80.0).abs() < 1e-6 && (a.cfg.rates_hz[1] - 125.0).abs() < 1e-6);
}

#[test]
fn a_saved_model_loads_back_and_a_foreign_one_is_refused() {
    let dir = Scratch::new("covmodel");
    let path = dir.join("cov.safetensors");
    let m = random_model(6, 1.0, 0.2);
    m.save(&path).expect("save");
    let back = CovModel::load(&path).expect("load");
    assert_eq!(back.params(), m.params());
    assert_eq!(back.cfg, m.cfg);
    let f = [0.5f32; MAX_INPUTS];
    assert_eq!(back.scale(&f), m.scale(&f));

    // A feature this build does not have.
    let mut cfg = m.cfg.clone();
    cfg.features[0] = "ratio_gyro_3s".into();
    let e = CovModel::from_params(cfg, &m.params()).expect_err("unknown input");
    assert!(
        e.contains("another feature set") && e.contains("ratio_gyro_1s"),
        "{e}"
    );
    // Weights that do not fit the configuration.
    let e = CovModel::from_params(m.cfg.clone(), &m.params()[1..]).expect_err("short");
    assert!(e.contains("weights"), "{e}");
    // The detector's model is not a covariance model; a cut file is not a model at all.
    let det = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/rinsw-default.safetensors");
    let e = CovModel::load(&det)
        .expect_err("detector model")
        .to_string();
    assert!(e.contains("not a rinsw covariance model"), "{e}");
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("write");
    let e = CovModel::load(&path).expect_err("cut").to_string();
    assert!(e.contains("not a valid covariance model file"), "{e}");
    let e = CovModel::load(&dir.join("none.safetensors"))
        .expect_err("missing")
        .to_string();
    assert!(e.contains("none.safetensors"), "{e}");
}

#[test]
fn an_imu_of_another_rate_is_refused() {
    let m = random_model(7, 1.0, 0.0);
    let e = m.check_rate(40.0).expect_err("40 Hz").to_string();
    assert!(
        e.contains("40.0 Hz") && e.contains("--covariances fixed"),
        "{e}"
    );
    assert!(m.check_rate(100.0).is_ok() && m.check_rate(f64::NAN).is_err());
    let seq = sim(8, 30.0, 40.0);
    match run(&seq, Some(&m)) {
        Err(ReplayError::Covariance(name, _)) => assert_eq!(name, seq.name),
        other => panic!("{:?}", other.map(|r| r.outputs.len())),
    }
}
