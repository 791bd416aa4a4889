//! Every DBC of `../shared/dbc-corpus` (all of opendbc) loads without a panic; prints how many
//! load, how many fail and why. Skips with a reason when the corpus is absent.

use rinsw::can::dbc::Database;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared")
}

fn dbc_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for p in paths {
        if p.is_dir() {
            dbc_files(&p, out);
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("dbc")) {
            out.push(p);
        }
    }
}

#[test]
fn every_corpus_dbc_loads_without_a_panic() {
    let dir = shared().join("dbc-corpus");
    if !dir.is_dir() {
        eprintln!("skip: {} is absent", dir.display());
        return;
    }
    let mut files = Vec::new();
    dbc_files(&dir, &mut files);
    assert!(!files.is_empty(), "no .dbc under {}", dir.display());
    let (mut loaded, mut messages, mut signals, mut warned) = (0, 0, 0, 0);
    let mut kinds: BTreeMap<&str, usize> = BTreeMap::new();
    let mut failures: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut panics = Vec::new();
    for f in &files {
        let name = f.strip_prefix(&dir).unwrap_or(f).display().to_string();
        match std::panic::catch_unwind(|| {
            let db = Database::load(f)?;
            // Decode every message from an all-ones payload: packing meets every layout.
            let mut out = Vec::new();
            for m in &db.messages {
                m.decode_into(&vec![0xFF; m.size], &mut out);
            }
            Ok::<_, rinsw::can::dbc::DbcError>(db)
        }) {
            Ok(Ok(db)) => {
                loaded += 1;
                messages += db.messages.len();
                signals += db.messages.iter().map(|m| m.signals.len()).sum::<usize>();
                if !db.warnings.is_empty() {
                    warned += 1;
                }
                for w in &db.warnings {
                    let kind = if w.contains("read as a 29-bit ID") {
                        "ID > 0x7FF without the extended flag, read as 29-bit"
                    } else if w.contains("no CAN identifier") {
                        "ID with bit 29/30 set, message skipped"
                    } else if w.contains("already defined") {
                        "duplicate ID, later message skipped"
                    } else if w.starts_with("signal") || w.contains(": signal ") {
                        "signal dropped or never active"
                    } else {
                        "other"
                    };
                    *kinds.entry(kind).or_default() += 1;
                }
            }
            Ok(Err(e)) => {
                let msg = e.to_string();
                let why = msg
                    .split_once(": ")
                    .map(|(_, w)| w.to_string())
                    .unwrap_or(msg.clone());
                failures.entry(why).or_default().push(name);
            }
            Err(_) => panics.push(name),
        }
    }
    let failed: usize = failures.values().map(Vec::len).sum();
    println!(
        "dbc corpus: {} files, {loaded} load ({messages} messages, {signals} signals; {warned} with warnings), {failed} fail, {} panic",
        files.len(),
        panics.len()
    );
    for (kind, n) in &kinds {
        println!("  warning: {kind}: {n}");
    }
    for (why, names) in &failures {
        println!("  fail ({}): {why}: {}", names.len(), names.join(", "));
    }
    assert!(panics.is_empty(), "panicked on {panics:?}");
    // The Toyota reference DBC with bit-30 IDs loads, those messages skipped, not truncated.
    let toyota = dir.join("opendbc/toyota_2017_ref_pt.dbc");
    if toyota.is_file() {
        let db = Database::load(&toyota).expect("toyota_2017_ref_pt.dbc loads");
        assert!(db.message_by_name("YGW1S01_0").is_none());
        assert!(db.message(36, false).is_some_and(|m| &*m.name == "YGS1S03"));
        assert!(
            db.warnings
                .iter()
                .filter(|w| w.contains("29-bit range"))
                .count()
                >= 32
        );
    }
}
