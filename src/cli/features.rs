//! `rinsw features`: the detector's input features of one drive, as CSV.

use anyhow::{Context, Result};
use clap::Args;
use rinsw::dataset::labels::LabelConfig;
use rinsw::dataset::{self};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct FeaturesArgs {
    /// A sequence folder.
    pub sequence: PathBuf,
    /// Output CSV: one row per 0.1 s block, the invariant inputs (src/detector/invariant.rs)
    /// and the truth's z_vel at the block's last sample (-1 where the truth does not cover it).
    #[arg(long)]
    pub out: PathBuf,
}

/// `rinsw features`: what the invariant detector reads on a drive, block by block, with the
/// at-rest reference the pipeline gives it (its first still window).
pub fn features_cmd(a: FeaturesArgs) -> Result<()> {
    use rinsw::detector::front_end::{run_front_end, FrontEnd, InputKind};
    use rinsw::detector::invariant::NAMES;
    let seq = dataset::load(&a.sequence)?;
    let cfg = LabelConfig::for_sequence(&seq);
    let labels = rinsw::dataset::labels::ground_truth_labels(&seq, &cfg);
    let covered = rinsw::dataset::labels::labelled(&seq, &cfg);
    let refs = rinsw::detector::train::data::reference_schedule(&seq.imu);
    let mut fe = FrontEnd::new(InputKind::Invariant, 10, 0);
    let (feats, ends) = run_front_end(&mut fe, &seq.imu, &refs);
    let mut out = String::from("t,z_vel");
    for n in NAMES {
        out += &format!(",{n}");
    }
    out.push('\n');
    for (f, &i) in feats.iter().zip(&ends) {
        let z = if covered[i] {
            i32::from(labels.flags[i].vel)
        } else {
            -1
        };
        out += &format!("{:.3},{z}", seq.imu[i].t);
        for v in &f[..NAMES.len()] {
            out += &format!(",{v:.4}");
        }
        out.push('\n');
    }
    std::fs::write(&a.out, out).with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{}: {} blocks, at-rest reference from t = {}; wrote {}",
        seq.name,
        feats.len(),
        refs.first()
            .map_or("(none: no still window)".into(), |(i, _)| format!(
                "{:.1} s",
                seq.imu[*i].t
            )),
        a.out.display()
    );
    Ok(())
}
