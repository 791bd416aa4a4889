//! The simulator's vibration table is what `rinsw spectra` measures on `../shared/data` today
//! (the command in models/README.md reproduces it).

mod shared_data;

use rinsw::sim::SpectraTable;

#[test]
fn the_shipped_spectra_are_a_measurement_of_the_shared_drives() {
    let mut dirs = Vec::new();
    for source in ["comma2k19", "kitti", "vn100", "wid"] {
        let Some(Ok(rd)) = shared_data::dir(source, "").map(std::fs::read_dir) else {
            return;
        };
        dirs.extend(
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir()),
        );
    }
    dirs.sort();
    let measured = rinsw::sim::vibration::measure_sources(&dirs).expect("measure");
    let shipped = SpectraTable::builtin();
    assert_eq!(measured.sources.len(), shipped.sources.len());
    for (m, s) in measured.sources.iter().zip(&shipped.sources) {
        assert_eq!(m.source, s.source);
        assert_eq!(m.drives, s.drives, "{}", m.source);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-12);
        let flat = |t: &rinsw::sim::vibration::SourceSpectra| -> Vec<f64> {
            t.stopped
                .iter()
                .chain(t.moving.iter().map(|b| &b.std))
                .flat_map(|s| s.iter().flatten().copied())
                .collect()
        };
        let (a, b) = (flat(m), flat(s));
        assert_eq!(a.len(), b.len(), "{}", m.source);
        assert!(
            a.iter().zip(&b).all(|(x, y)| close(*x, *y)),
            "{}: re-measured spectra differ from src/sim/vibration_spectra.json; rerun `rinsw spectra`",
            m.source
        );
    }
}
