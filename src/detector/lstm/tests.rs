//! Streaming equals batch; save/load round trip; bad model files give clear errors.

use super::*;
use crate::detector::features::MAX_FEATURES;
use crate::detector::front_end::InputKind;

fn config(arch: Arch) -> ModelConfig {
    with_spread(arch, 0)
}

/// A small model reading the trailing spread over `spread_blocks` blocks (0: base features).
fn with_spread(arch: Arch, spread_blocks: usize) -> ModelConfig {
    ModelConfig::untrained(arch, 8, 4, InputKind::Raw, 5, spread_blocks)
}

fn features(n: usize) -> Vec<Features> {
    (0..n)
        .map(|i| {
            let mut f = [0f32; MAX_FEATURES];
            for (k, v) in f.iter_mut().enumerate() {
                *v = ((i * 7 + k * 3) as f32 * 0.37).sin();
            }
            f
        })
        .collect()
}

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("rinsw-lstm-{}-{name}", std::process::id()))
}

/// Feature rows as a `[1, rows, nf]` tensor.
fn as_tensor(feats: &[Features], nf: usize) -> Tensor {
    let flat: Vec<f32> = feats.iter().flat_map(|f| f[..nf].to_vec()).collect();
    Tensor::from_vec(flat, (1, feats.len(), nf), &Device::Cpu).expect("tensor")
}

/// The four logits of two computations agree to 1e-5.
fn assert_close(a: &[f32], b: &[f32], what: std::fmt::Arguments) {
    for k in 0..4 {
        assert!(
            (a[k] - b[k]).abs() < 1e-5,
            "{what}, profile {k}: {} vs {}",
            a[k],
            b[k]
        );
    }
}

#[test]
fn streaming_step_equals_whole_sequence_forward() {
    for (arch, spread) in [(Arch::Shared, 0), (Arch::PerProfile, 0), (Arch::Shared, 3)] {
        let cfg = with_spread(arch, spread);
        let nf = cfg.features();
        let model = Model::init(cfg, 3).expect("model");
        let feats = features(40);
        let x = as_tensor(&feats, nf);
        let batch = model
            .net
            .forward(&x, &mut |t| Ok(t.clone()))
            .expect("forward");
        let batch: Vec<Vec<Vec<f32>>> = batch.to_vec3().expect("to_vec3");
        let mut state = model.net.zero_state().expect("state");
        for (i, f) in feats.iter().enumerate() {
            let l = model.net.step(f, &mut state).expect("step");
            for k in 0..4 {
                assert!(
                    (l[k] - batch[0][i][k]).abs() < 1e-5,
                    "{arch:?}/{spread} step {i} profile {k}: {} vs {}",
                    l[k],
                    batch[0][i][k]
                );
            }
        }
    }
}

#[test]
fn hand_written_stream_step_equals_candle_step() {
    for (arch, spread) in [
        (Arch::Shared, 0),
        (Arch::PerProfile, 0),
        (Arch::PerProfile, 2),
    ] {
        let model = Model::init(with_spread(arch, spread), 5).expect("model");
        let mut fast = stream::StreamNet::from_model(&model).expect("stream net");
        let mut state = model.net.zero_state().expect("state");
        for (i, f) in features(60).iter().enumerate() {
            let a = model.net.step(f, &mut state).expect("candle step");
            let b = fast.step(f);
            assert_close(
                &a,
                &b,
                format_args!("{arch:?}/{spread} step {i}, candle vs nalgebra"),
            );
        }
        // Reset returns to the zero state: the first step again.
        fast.reset();
        let mut state = model.net.zero_state().expect("state");
        let f = &features(1)[0];
        assert_eq!(
            fast.step(f).map(|v| (v * 1e4).round()),
            model
                .net
                .step(f, &mut state)
                .expect("step")
                .map(|v| (v * 1e4).round())
        );
    }
}

/// Round the weight matrices of `model` that the bf16 stream stores in bf16 (the LSTMs' and
/// the heads' first layers; biases and the last layer stay f32) in place, by candle's own
/// conversion (nearest even).
fn round_to_bf16(model: &Model) {
    let vars = lock_vars(&model.vars).expect("vars");
    let matrix = |name: &str| name.contains(".weight_") || name.ends_with("fc1.weight");
    for (_, v) in vars.iter().filter(|(name, _)| matrix(name)) {
        let rounded = v
            .as_tensor()
            .to_dtype(candle_core::DType::BF16)
            .and_then(|t| t.to_dtype(candle_core::DType::F32))
            .expect("bf16 round trip");
        v.set(&rounded).expect("set");
    }
}

#[test]
fn bf16_stream_step_equals_candle_on_the_rounded_weights() {
    // Features 12 and 18 wide, hidden 8: the dot product's tail and its full lanes.
    for (arch, spread) in [(Arch::Shared, 0), (Arch::PerProfile, 2)] {
        let model = Model::init(with_spread(arch, spread), 7).expect("model");
        let mut exact = stream::StreamNet::from_model(&model).expect("f32 net");
        let mut fast =
            stream::StreamNet::with_weights(&model, StreamWeights::Bf16).expect("bf16 net");
        round_to_bf16(&model);
        let mut state = model.net.zero_state().expect("state");
        let mut rounding = 0f32;
        for (i, f) in features(60).iter().enumerate() {
            let a = model.net.step(f, &mut state).expect("candle step");
            let b = fast.step(f);
            let c = exact.step(f);
            assert_close(
                &a,
                &b,
                format_args!("{arch:?}/{spread} step {i}, candle vs bf16"),
            );
            for k in 0..4 {
                rounding = rounding.max((c[k] - b[k]).abs());
            }
        }
        // The weights really were rounded: the f32 copy (taken before) is off by more than
        // the tolerance above, so an unrounded bf16 path would have failed it.
        assert!(
            rounding > 2e-5,
            "{arch:?}/{spread}: bf16 differs by only {rounding}"
        );
    }
}

#[test]
fn save_load_round_trip_gives_the_same_scores() {
    for spread in [0, 5] {
        let model = Model::init(with_spread(Arch::Shared, spread), 11).expect("model");
        let path = tmp(&format!("roundtrip{spread}.safetensors"));
        model.save(&path).expect("save");
        let back = Model::load(&path).expect("load");
        assert_eq!(back.net.cfg, model.net.cfg);
        let (mut s1, mut s2) = (
            model.net.zero_state().expect("s"),
            back.net.zero_state().expect("s"),
        );
        for f in features(10) {
            assert_eq!(
                model.net.step(&f, &mut s1).expect("step"),
                back.net.step(&f, &mut s2).expect("step")
            );
        }
        let _ = std::fs::remove_file(&path);
    }
}

#[test]
fn the_spread_option_is_not_written_when_off() {
    // Files from before the option existed carry no such field and must keep reading as
    // "off"; a model trained without it must write the same configuration as they do.
    let off = serde_json::to_value(config(Arch::Shared)).expect("json");
    assert!(off.get("spread_blocks").is_none(), "{off}");
    let on = serde_json::to_value(with_spread(Arch::Shared, 5)).expect("json");
    assert_eq!(on["spread_blocks"], 5);
}

#[test]
fn init_is_deterministic_from_the_seed() {
    let a = Model::init(config(Arch::Shared), 5).expect("model");
    let b = Model::init(config(Arch::Shared), 5).expect("model");
    let c = Model::init(config(Arch::Shared), 6).expect("model");
    let f = features(3);
    let run = |m: &Model| {
        let mut s = m.net.zero_state().expect("s");
        f.iter()
            .map(|x| m.net.step(x, &mut s).expect("step"))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(&a), run(&b));
    assert_ne!(run(&a), run(&c));
}

/// Copy the weights of model file `src` to `dst` under the configuration `json`.
fn with_config(src: &Path, dst: &Path, json: String) {
    let tensors = candle_core::safetensors::load(src, &Device::Cpu).expect("tensors");
    let meta: HashMap<String, String> = [(CONFIG_KEY.to_string(), json)].into();
    let mut sorted: Vec<_> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    safetensors::serialize_to_file(
        sorted.into_iter().map(|(k, t)| (k.as_str(), t)),
        Some(meta),
        dst,
    )
    .expect("write");
}

/// Save a model built from `saved`, rewrite its configuration as `json`, and load it: the error.
fn load_error(saved: ModelConfig, name: &str, json: serde_json::Value) -> String {
    let model = Model::init(saved, 1).expect("model");
    let path = tmp(&format!("{name}.safetensors"));
    model.save(&path).expect("save");
    let wrong = tmp(&format!("{name}-wrong.safetensors"));
    with_config(&path, &wrong, json.to_string());
    let err = Model::load(&wrong).err().expect("must fail").to_string();
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&wrong);
    err
}

fn json_of(cfg: &ModelConfig) -> serde_json::Value {
    serde_json::to_value(cfg).expect("json")
}

#[test]
fn a_configuration_field_this_version_does_not_know_is_refused() {
    // A file from a version whose features have an option this one lacks would otherwise load
    // and silently compute other inputs than it was trained on.
    let mut json = json_of(&config(Arch::Shared));
    json["acc_highpass_steps"] = serde_json::json!(3.0);
    let err = load_error(config(Arch::Shared), "fields", json);
    assert!(err.contains("unknown field `acc_highpass_steps`"), "{err}");
}

#[test]
fn a_model_file_with_wrong_shapes_is_refused_with_the_tensor_named() {
    // Weights of a hidden-8 model under a configuration that says hidden 16.
    let mut cfg = config(Arch::Shared);
    cfg.hidden = 16;
    let err = load_error(config(Arch::Shared), "shapes", json_of(&cfg));
    assert!(
        err.contains("tensor 'head0.fc1.weight' has shape [4, 8], the configuration needs [4, 16]"),
        "{err}"
    );
}

#[test]
fn an_absurd_spread_span_is_refused_not_allocated() {
    let mut json = json_of(&config(Arch::Shared));
    json["spread_blocks"] = serde_json::json!(usize::MAX);
    let err = load_error(config(Arch::Shared), "span", json);
    assert!(err.contains("beyond the supported 600"), "{err}");
}

#[test]
fn a_normalisation_of_the_wrong_length_is_refused() {
    // Weights of a spread model under a configuration that lost the option: its 18
    // normalisation entries no longer match the 12 inputs the configuration implies.
    let mut json = json_of(&with_spread(Arch::Shared, 3));
    json.as_object_mut()
        .expect("object")
        .remove("spread_blocks");
    let err = load_error(with_spread(Arch::Shared, 3), "norm", json);
    assert!(
        err.contains("normalisation has 18 means and 18 deviations, the configuration needs 12"),
        "{err}"
    );
}

#[test]
fn a_corrupt_or_foreign_file_gives_a_clear_error() {
    let path = tmp("corrupt.safetensors");
    std::fs::write(&path, b"this is not a model").expect("write");
    let err = Model::load(&path).err().expect("must fail").to_string();
    assert!(err.contains("not a valid safetensors model file"), "{err}");
    // A valid safetensors file without our configuration.
    let t = Tensor::zeros((2, 2), DType::F32, &Device::Cpu).expect("t");
    candle_core::safetensors::save(&HashMap::from([("w".to_string(), t)]), &path).expect("save");
    let err = Model::load(&path).err().expect("must fail").to_string();
    assert!(err.contains("not a rinsw detector model"), "{err}");
    let missing = Model::load(Path::new("/nonexistent/model.safetensors"))
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        missing.contains("/nonexistent/model.safetensors"),
        "{missing}"
    );
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_long_streaming_run_keeps_no_history() {
    // Without detaching the carried state, each step links to the previous one: memory grows
    // with the drive and dropping the chain overflows the stack (it did, after ~10⁵ steps).
    let mut cfg = config(Arch::Shared);
    cfg.subsample = 1;
    let mut det = LstmDetector::new(Model::init(cfg, 2).expect("model")).expect("detector");
    let s = ImuSample::new(
        0.0,
        nalgebra::Vector3::new(0.01, 0.0, 0.0),
        nalgebra::Vector3::new(0.0, 0.0, 9.8),
    );
    for k in 0..40_000 {
        let mut x = s;
        x.t = k as f64 * 0.01;
        det.step(&x);
    }
    assert!(det.step(&s).0.iter().all(|v| v.is_finite()));
    drop(det);
}

#[test]
fn the_live_detector_reads_the_features_training_computes() {
    // Raw samples through `LstmDetector` (replay, daemon) against `sequence_features` and the
    // whole-sequence forward (training, validation): both must see the same inputs, or a
    // model is trained on one signal and run on another.
    for spread in [0, 4] {
        live_detector_matches_training_features(spread);
    }
}

fn live_detector_matches_training_features(spread: usize) {
    let mut cfg = with_spread(Arch::Shared, spread);
    let nf = cfg.features();
    cfg.normalisation = Normalisation {
        mean: (0..nf).map(|k| 0.1 * k as f32).collect(),
        std: (0..nf).map(|k| 0.5 + 0.05 * k as f32).collect(),
    };
    let imu: Vec<ImuSample> = (0..200)
        .map(|k| {
            let t = k as f64 * 0.01;
            ImuSample::new(
                t,
                nalgebra::Vector3::new(0.02 * (3.0 * t).sin(), 0.01, 0.1 * t),
                nalgebra::Vector3::new(0.4 + (7.0 * t).sin(), -0.3 * t, 9.8 + 0.2 * (k % 3) as f64),
            )
        })
        .collect();
    let (feats, ends) = super::super::front_end::sequence_features(&imu, 5, spread);
    let normed: Vec<Features> = feats.iter().map(|f| cfg.normalisation.apply(f)).collect();
    let model = Model::init(cfg, 4).expect("model");
    let x = as_tensor(&normed, nf);
    let batch: Vec<Vec<Vec<f32>>> = model
        .net
        .forward(&x, &mut |t| Ok(t.clone()))
        .expect("forward")
        .to_vec3()
        .expect("to_vec3");
    let mut det = LstmDetector::new(model).expect("detector");
    let mut block = 0;
    for (i, s) in imu.iter().enumerate() {
        let scores = det.step(s);
        if ends.get(block) == Some(&i) {
            for (k, (&got, &logit)) in scores.0.iter().zip(&batch[0][block]).enumerate() {
                let want = sigmoid(logit);
                assert!(
                    (got - want).abs() < 1e-5,
                    "spread {spread} block {block} profile {k}: {got} vs {want}"
                );
            }
            block += 1;
        }
    }
    assert_eq!(block, feats.len());
}
