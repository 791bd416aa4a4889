//! Streaming equals batch; save/load round trip; bad model files give clear errors.

use super::*;

fn config(arch: Arch) -> ModelConfig {
    ModelConfig {
        arch,
        hidden: 8,
        layers: 2,
        head_hidden: 4,
        subsample: 5,
        normalisation: Normalisation {
            mean: vec![0.0; N_FEATURES],
            std: vec![1.0; N_FEATURES],
        },
        thresholds: Thresholds::default(),
        trained: serde_json::Value::Null,
    }
}

fn features(n: usize) -> Vec<Features> {
    (0..n)
        .map(|i| {
            let mut f = [0f32; N_FEATURES];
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

#[test]
fn streaming_step_equals_whole_sequence_forward() {
    for arch in [Arch::Shared, Arch::PerProfile] {
        let model = Model::init(config(arch), 3).expect("model");
        let feats = features(40);
        let flat: Vec<f32> = feats.iter().flatten().copied().collect();
        let x = Tensor::from_vec(flat, (1, feats.len(), N_FEATURES), &Device::Cpu).expect("tensor");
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
                    "{arch:?} step {i} profile {k}: {} vs {}",
                    l[k],
                    batch[0][i][k]
                );
            }
        }
    }
}

#[test]
fn hand_written_stream_step_equals_candle_step() {
    for arch in [Arch::Shared, Arch::PerProfile] {
        let model = Model::init(config(arch), 5).expect("model");
        let mut fast = stream::StreamNet::from_model(&model).expect("stream net");
        let mut state = model.net.zero_state().expect("state");
        for (i, f) in features(60).iter().enumerate() {
            let a = model.net.step(f, &mut state).expect("candle step");
            let b = fast.step(f);
            for k in 0..4 {
                assert!(
                    (a[k] - b[k]).abs() < 1e-5,
                    "{arch:?} step {i} profile {k}: candle {} vs nalgebra {}",
                    a[k],
                    b[k]
                );
            }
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

#[test]
fn save_load_round_trip_gives_the_same_scores() {
    let model = Model::init(config(Arch::Shared), 11).expect("model");
    let path = tmp("roundtrip.safetensors");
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

#[test]
fn a_configuration_field_this_version_does_not_know_is_refused() {
    // A file from a version whose features have an option this one lacks would otherwise load
    // and silently compute other inputs than it was trained on.
    let model = Model::init(config(Arch::Shared), 1).expect("model");
    let path = tmp("fields.safetensors");
    model.save(&path).expect("save");
    let mut json = serde_json::to_value(config(Arch::Shared)).expect("json");
    json["acc_highpass_steps"] = serde_json::json!(3.0);
    let newer = tmp("fields-newer.safetensors");
    with_config(&path, &newer, json.to_string());
    let err = Model::load(&newer).err().expect("must fail").to_string();
    assert!(err.contains("unknown field `acc_highpass_steps`"), "{err}");
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&newer);
}

#[test]
fn a_model_file_with_wrong_shapes_is_refused_with_the_tensor_named() {
    // Weights of a hidden-8 model under a configuration that says hidden 16.
    let model = Model::init(config(Arch::Shared), 1).expect("model");
    let path = tmp("shapes.safetensors");
    model.save(&path).expect("save");
    let mut cfg = config(Arch::Shared);
    cfg.hidden = 16;
    let wrong = tmp("shapes-wrong.safetensors");
    with_config(&path, &wrong, serde_json::to_string(&cfg).expect("json"));
    let err = Model::load(&wrong).err().expect("must fail").to_string();
    assert!(
        err.contains("tensor 'head0.fc1.weight' has shape [4, 8], the configuration needs [4, 16]"),
        "{err}"
    );
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&wrong);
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
    let mut cfg = config(Arch::Shared);
    cfg.normalisation = Normalisation {
        mean: vec![0.1; N_FEATURES],
        std: vec![0.5; N_FEATURES],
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
    let (feats, ends) = super::super::features::sequence_features(&imu, 5);
    let flat: Vec<f32> = feats
        .iter()
        .flat_map(|f| cfg.normalisation.apply(f))
        .collect();
    let model = Model::init(cfg, 4).expect("model");
    let x = Tensor::from_vec(flat, (1, feats.len(), N_FEATURES), &Device::Cpu).expect("tensor");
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
                    "block {block} profile {k}: {got} vs {want}"
                );
            }
            block += 1;
        }
    }
    assert_eq!(block, feats.len());
}
