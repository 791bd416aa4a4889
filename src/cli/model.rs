//! `rinsw model`: a detector model file's metadata, and new thresholds written into a copy;
//! a covariance model file's metadata.

use anyhow::Result;
use clap::Args;
use rinsw::covariance::CovModel;
use rinsw::detector::lstm::Model;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ModelArgs {
    /// A detector model file (safetensors).
    pub model: PathBuf,
    /// New decision thresholds vel,ang,lat,up to store in the file (needs --out): the weights
    /// are copied unchanged, and the old and new thresholds go into its provenance.
    #[arg(long, value_parser = crate::parse_thresholds, requires = "out")]
    pub thresholds: Option<rinsw::detector::Thresholds>,
    /// Why these thresholds (recorded with them).
    #[arg(long, requires = "thresholds")]
    pub reason: Option<String>,
    /// Where to write the model with the new thresholds (may be the input file).
    #[arg(long, requires = "thresholds")]
    pub out: Option<PathBuf>,
}

/// `rinsw model`: what a detector file holds; with `--thresholds`, the same network with new
/// decision thresholds (for a vehicle's own trade-off, chosen with `detector-eval --sweep`).
pub fn model_cmd(a: ModelArgs) -> Result<()> {
    let mut model = match Model::load(&a.model) {
        Ok(m) => m,
        // A covariance model (src/covariance) is a model file too: say what it holds.
        Err(e) => match CovModel::load(&a.model) {
            Ok(c) if a.thresholds.is_none() => return print_cov_model(&c),
            _ => return Err(e.into()),
        },
    };
    let cfg = &model.net.cfg;
    let th = cfg.thresholds;
    println!("{}", rinsw::detector::lstm::model_source(&a.model));
    println!(
        "  network: {:?} LSTM, {} layers × {} hidden, {} inputs ({:?})",
        cfg.arch,
        cfg.layers,
        cfg.hidden,
        cfg.features(),
        cfg.inputs,
    );
    println!(
        "  thresholds vel/ang/lat/up: {:.2} / {:.2} / {:.2} / {:.2}",
        th.vel, th.ang, th.lat, th.up
    );
    let field = |k: &str| {
        cfg.trained
            .get(k)
            .cloned()
            .unwrap_or(serde_json::Value::Null)
    };
    println!("  trained: {}", field("command"));
    println!(
        "  best epoch {} (validation loss {}), {}",
        field("best_epoch"),
        field("best_val_loss"),
        field("stopped")
    );
    if let Some(set) = cfg.trained.get("thresholds_set") {
        println!("  thresholds set afterwards: {set}");
    }
    let (Some(new), Some(out)) = (a.thresholds, a.out) else {
        return Ok(());
    };
    let entry = serde_json::json!({ "from": th, "to": new, "reason": a.reason });
    let mut trained = model.net.cfg.trained.clone();
    match trained.as_object_mut() {
        Some(obj) => {
            obj.insert("thresholds_set".into(), entry);
        }
        None => trained = serde_json::json!({ "before": trained, "thresholds_set": entry }),
    }
    model.net.cfg.trained = trained;
    model.net.cfg.thresholds = new;
    model.save(&out)?;
    println!(
        "wrote {} with thresholds {:.2} / {:.2} / {:.2} / {:.2}",
        out.display(),
        new.vel,
        new.ang,
        new.lat,
        new.up
    );
    Ok(())
}

/// What a covariance model file holds.
fn print_cov_model(c: &CovModel) -> Result<()> {
    let cfg = &c.cfg;
    println!("{} (covariance model of y_lat / y_up)", c.source);
    println!(
        "  network: {} inputs, {} hidden units, {} weights",
        cfg.features.len(),
        cfg.hidden,
        c.params().len()
    );
    println!("  inputs: {}", cfg.features.join(", "));
    let [lat, up] = cfg.log10_range;
    println!(
        "  factor on N_lat within 10^[{}, {}], on N_up within 10^[{}, {}]",
        lat[0], lat[1], up[0], up[1]
    );
    println!(
        "  IMU rates accepted: {:.0}–{:.0} Hz",
        cfg.rates_hz[0], cfg.rates_hz[1]
    );
    println!(
        "  provenance: {}",
        serde_json::to_string_pretty(&cfg.provenance)?
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rinsw::detector::lstm::LstmDetector;

    #[test]
    fn model_stores_new_thresholds_and_keeps_the_network() {
        use rinsw::detector::{Detector, Thresholds};
        let shipped = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
            .join("models/rinsw-default.safetensors");
        let out =
            std::env::temp_dir().join(format!("rinsw-model-{}.safetensors", std::process::id()));
        let new = Thresholds {
            vel: 0.61,
            ang: 0.62,
            lat: 0.23,
            up: 0.74,
        };
        model_cmd(ModelArgs {
            model: shipped.clone(),
            thresholds: Some(new),
            reason: Some("test".into()),
            out: Some(out.clone()),
        })
        .expect("model");
        let (a, b) = (
            Model::load(&shipped).expect("a"),
            Model::load(&out).expect("b"),
        );
        let _ = std::fs::remove_file(&out);
        assert_eq!(b.net.cfg.thresholds, new);
        assert_ne!(a.net.cfg.thresholds, new);
        let set = &b.net.cfg.trained["thresholds_set"];
        assert_eq!(set["reason"], "test");
        assert_eq!(
            set["from"]["vel"].as_f64().map(|v| v as f32),
            Some(a.net.cfg.thresholds.vel)
        );
        // The same network: the same scores, sample for sample.
        let (mut da, mut db) = (
            LstmDetector::new(a).expect("da"),
            LstmDetector::new(b).expect("db"),
        );
        for k in 0..400 {
            let t = k as f64 * 0.01;
            let s = rinsw::nav::imu::ImuSample::new(
                t,
                nalgebra::Vector3::new(0.01 * (t * 3.0).sin(), 0.002, -0.001),
                nalgebra::Vector3::new(0.3 * (t * 7.0).cos(), 0.05, 9.81),
            );
            assert_eq!(da.step(&s).0, db.step(&s).0, "sample {k}");
        }
    }

    #[test]
    fn model_refuses_a_missing_file() {
        let err = model_cmd(ModelArgs {
            model: "no/such/model.safetensors".into(),
            thresholds: None,
            reason: None,
            out: None,
        })
        .expect_err("missing");
        assert!(
            err.to_string().contains("no/such/model.safetensors"),
            "{err}"
        );
    }
}
