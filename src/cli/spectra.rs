//! `rinsw spectra`: measure the vibration of recorded drives for the simulator.

use anyhow::{Context, Result};
use clap::Args;
use rinsw::sim::vibration::{measure_sources, BANDS};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SpectraArgs {
    /// Sequence folders; grouped by their source (parent folder name).
    #[arg(required = true)]
    pub sequences: Vec<PathBuf>,
    /// Write the table here (JSON; the simulator's is src/sim/vibration_spectra.json).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn spectra_cmd(a: SpectraArgs) -> Result<()> {
    let table = measure_sources(&a.sequences).context("measuring the drives' vibration")?;
    let bands: Vec<String> = BANDS.iter().map(|b| format!("{}-{}", b.0, b.1)).collect();
    println!(
        "band std per octave ({} Hz); ω in mrad/s, a in 0.01 m/s²",
        bands.join(", ")
    );
    for s in &table.sources {
        let line = |what: &str, std: &rinsw::sim::vibration::BandStd| {
            let g: Vec<String> = (0..BANDS.len())
                .map(|b| {
                    format!(
                        "{:.2}",
                        1e3 * (0..3).map(|c| std[c][b].powi(2)).sum::<f64>().sqrt()
                    )
                })
                .collect();
            let a: Vec<String> = (0..BANDS.len())
                .map(|b| {
                    format!(
                        "{:.2}",
                        1e2 * (3..6).map(|c| std[c][b].powi(2)).sum::<f64>().sqrt()
                    )
                })
                .collect();
            println!("  {what:>18}: ω [{}]  a [{}]", g.join(" "), a.join(" "));
        };
        println!(
            "{} ({} drives, {:.0} Hz): {:.0} s stopped",
            s.source, s.drives, s.rate_hz, s.stopped_s
        );
        if let Some(st) = &s.stopped {
            line("stopped", st);
        }
        for m in &s.moving {
            line(&format!("{:.1} m/s ({:.0} s)", m.speed, m.seconds), &m.std);
        }
    }
    if let Some(out) = &a.out {
        let mut text = serde_json::to_string_pretty(&table)?;
        text.push('\n');
        std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
