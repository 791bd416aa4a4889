//! Table II of the paper: per motion profile, each detector's true / false positives and
//! negatives, precision and recall (`rinsw detector-eval`), and the LSTM's threshold sweep.

use crate::detector::score::{best_precision, Confusion};
use crate::detector::Profile;
use serde::Serialize;

/// Recalls at which `--sweep` reports the best precision.
pub const SWEEP_RECALLS: [f64; 4] = [0.5, 0.7, 0.8, 0.9];

/// One column of Table II: a detector's confusion on one profile.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorRow {
    /// "LSTM", "ideal AMVD (W=100, γ=1e-3)", ...
    pub name: String,
    pub profile: Profile,
    pub confusion: Confusion,
}

/// JSON form: `{"name","profile","tp","fp","tn","fn","precision","recall"}` (precision and
/// recall are `null` where undefined).
impl Serialize for DetectorRow {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Row<'a> {
            name: &'a str,
            profile: Profile,
            tp: u64,
            fp: u64,
            tn: u64,
            #[serde(rename = "fn")]
            fn_: u64,
            precision: Option<f64>,
            recall: Option<f64>,
        }
        let c = &self.confusion;
        let defined = |x: f64| x.is_finite().then_some(x);
        Row {
            name: &self.name,
            profile: self.profile,
            tp: c.tp,
            fp: c.fp,
            tn: c.tn,
            fn_: c.fn_,
            precision: defined(c.precision()),
            recall: defined(c.recall()),
        }
        .serialize(s)
    }
}

/// Table II of the paper, one block per profile (in [`Profile::ALL`] order) with one column per
/// detector (in the order of `rows`):
///
/// ```text
/// zero velocity              | ideal AMVD (W=100, γ=1e-3) | LSTM
/// ---------------------------+----------------------------+-----------
/// true positive / false pos. | 470000 / 4000              | ...
/// true negative / false neg. | 160000 / 10000             | ...
/// precision / recall         | 0.992 / 0.979              | ...
/// ```
pub fn format_table(rows: &[DetectorRow]) -> String {
    let mut out = String::new();
    for profile in Profile::ALL {
        let cols: Vec<&DetectorRow> = rows.iter().filter(|r| r.profile == profile).collect();
        if cols.is_empty() {
            continue;
        }
        if !out.is_empty() {
            out.push('\n');
        }
        let mut lines: Vec<Vec<String>> = vec![vec![profile.name().to_string()]];
        lines[0].extend(cols.iter().map(|r| r.name.clone()));
        let pair = |f: &dyn Fn(&Confusion) -> String| -> Vec<String> {
            cols.iter().map(|r| f(&r.confusion)).collect()
        };
        let mut add = |label: &str, cells: Vec<String>| {
            let mut line = vec![label.to_string()];
            line.extend(cells);
            lines.push(line);
        };
        add(
            "true positive / false pos.",
            pair(&|c| format!("{} / {}", c.tp, c.fp)),
        );
        add(
            "true negative / false neg.",
            pair(&|c| format!("{} / {}", c.tn, c.fn_)),
        );
        add("precision / recall", pair(&precision_recall));
        let width = |j: usize| {
            lines
                .iter()
                .map(|l| l[j].chars().count())
                .max()
                .unwrap_or(0)
        };
        let widths: Vec<usize> = (0..lines[0].len()).map(width).collect();
        for (i, line) in lines.iter().enumerate() {
            let cells: Vec<String> = line
                .iter()
                .zip(&widths)
                .map(|(cell, &w)| format!("{cell}{}", " ".repeat(w - cell.chars().count())))
                .collect();
            out.push_str(cells.join(" | ").trim_end());
            out.push('\n');
            if i == 0 {
                let rule: Vec<String> = widths.iter().map(|&w| "-".repeat(w)).collect();
                out.push_str(&rule.join("-+-"));
                out.push('\n');
            }
        }
    }
    out
}

/// A table cell "precision / recall", three decimals each ("-" where undefined).
pub fn precision_recall(c: &Confusion) -> String {
    format!("{} / {}", fixed3(c.precision()), fixed3(c.recall()))
}

/// Three decimals, or "-" where the value is undefined (NaN).
pub fn fixed3(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "-".to_string()
    }
}

/// The `--sweep` table: one row per threshold, precision / recall per profile, then the best
/// precision at each of [`SWEEP_RECALLS`] with the threshold that gives it.
pub fn format_sweep(sweeps: &[(Profile, Vec<(f32, Confusion)>)]) -> String {
    let pr = precision_recall;
    let mut out = String::from("LSTM threshold sweep, precision / recall\nthreshold");
    for (p, _) in sweeps {
        out += &format!(" | {:<13}", p.short());
    }
    out.push('\n');
    // The rows every sweep has (all sweep the same thresholds; a shorter one ends the table).
    let n = sweeps.iter().map(|(_, pts)| pts.len()).min().unwrap_or(0);
    for i in 0..n {
        out += &format!("{:<9.2}", sweeps[0].1[i].0);
        for (_, pts) in sweeps {
            out += &format!(" | {:<13}", pr(&pts[i].1));
        }
        out.push('\n');
    }
    for r in SWEEP_RECALLS {
        out += &format!("best precision at recall ≥ {r}:");
        for (p, pts) in sweeps {
            match best_precision(pts, r) {
                Some((th, c)) => out += &format!(" {p} {:.3} (at {th:.2})", c.precision()),
                None => out += &format!(" {p} -"),
            }
        }
        out.push('\n');
    }
    out
}

/// One row of the leave-one-IMU-out Table II (`rinsw loio`): the LSTM trained without this IMU,
/// scored on its drives with stops, beside the fair and the ideal AMVD.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOut {
    pub imu: String,
    pub scored: Vec<String>,
    pub stop_samples: u64,
    pub lstm: Confusion,
    pub lstm_threshold: f32,
    /// (recall floor, best precision, its threshold).
    pub lstm_best: Vec<(f64, Option<(f64, f32)>)>,
    pub fair_amvd: Option<(String, Confusion)>,
    pub ideal_amvd: Option<(String, Confusion)>,
    /// The LSTM's best precision at a recall at least the fair AMVD's, and its threshold.
    pub lstm_at_fair_recall: Option<(f64, f32)>,
    /// The best F1 of the LSTM over its thresholds.
    pub lstm_best_f1: f64,
    /// The LSTM on the same drives from where the pipeline had seen the IMU at rest on.
    pub after_rest: AfterRest,
    pub model: String,
}

/// The LSTM of a [`HeldOut`] row scored only where its stop calls act: from the sample at which
/// the pipeline had seen the IMU at rest on (`[pipeline.init] detector_waits_for_rest`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct AfterRest {
    /// Stop samples from there on.
    pub stop_samples: u64,
    pub lstm: Confusion,
    /// (recall floor, best precision, its threshold), as [`HeldOut::lstm_best`].
    pub lstm_best: Vec<(f64, Option<(f64, f32)>)>,
    pub lstm_best_f1: f64,
}

/// The leave-one-IMU-out Table II, as markdown (models/README.md).
pub fn format_loio_table(results: &[HeldOut]) -> String {
    let pr = precision_recall;
    // The recall floors of the "best P" column, as the rows carry them.
    let floors: Vec<String> = results
        .first()
        .map(|r| r.lstm_best.iter().map(|(f, _)| f.to_string()).collect())
        .unwrap_or_default();
    let mut out = format!(
        "Table II, zero velocity, leave one IMU out: precision / recall on the left-out IMU's drives with stops\n\n\
         | left out | drives (stop samples) | LSTM at its threshold | LSTM best P at R ≥ {} | fair AMVD | LSTM best P at the fair AMVD's recall | ideal AMVD | best F1: LSTM / fair / ideal |\n\
         |---|---|---|---|---|---|---|---|\n",
        floors.join(" / ")
    );
    for r in results {
        let best = best_cells(&r.lstm_best);
        let amvd = |a: &Option<(String, Confusion)>| {
            a.as_ref()
                .map_or("–".into(), |(name, c)| format!("{} ({name})", pr(c)))
        };
        let f1 = |a: &Option<(String, Confusion)>| {
            a.as_ref().map_or("–".into(), |(_, c)| {
                fixed3(if c.f1().is_nan() { 0.0 } else { c.f1() })
            })
        };
        out += &format!(
            "| {} | {} ({}) | {} (at {:.2}) | {} | {} | {} | {} | {:.3} / {} / {} |\n",
            r.imu,
            r.scored.len(),
            r.stop_samples,
            pr(&r.lstm),
            r.lstm_threshold,
            best.join(" / "),
            amvd(&r.fair_amvd),
            r.lstm_at_fair_recall.map_or_else(
                || match &r.fair_amvd {
                    Some((_, c)) if c.tp > 0 => "– (the LSTM does not reach that recall)".into(),
                    _ => "– (the fair AMVD finds no stop)".into(),
                },
                |(p, th)| format!("{p:.3} (at {th:.2})")
            ),
            amvd(&r.ideal_amvd),
            r.lstm_best_f1,
            f1(&r.fair_amvd),
            f1(&r.ideal_amvd),
        );
    }
    out += &format!(
        "\nThe same LSTM from where the pipeline had seen the IMU at rest on (the static test's first still \
         window): where its stop calls act\n\n\
         | left out | stop samples from there (share) | LSTM at its threshold | LSTM best P at R ≥ {} | best F1 |\n\
         |---|---|---|---|---|\n",
        floors.join(" / ")
    );
    for r in results {
        let a = &r.after_rest;
        out += &format!(
            "| {} | {} ({:.3}) | {} (at {:.2}) | {} | {:.3} |\n",
            r.imu,
            a.stop_samples,
            a.stop_samples as f64 / r.stop_samples.max(1) as f64,
            pr(&a.lstm),
            r.lstm_threshold,
            best_cells(&a.lstm_best).join(" / "),
            a.lstm_best_f1,
        );
    }
    out
}

/// "P (at threshold)" per recall floor, "–" where the floor is not reached.
fn best_cells(best: &[(f64, Option<(f64, f32)>)]) -> Vec<String> {
    best.iter()
        .map(|(_, b)| b.map_or("–".into(), |(p, th)| format!("{p:.3} (at {th:.2})")))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(tp: u64, fp: u64, fn_: u64) -> Confusion {
        Confusion {
            tp,
            fp,
            tn: 100,
            fn_,
        }
    }

    #[test]
    fn the_sweep_table_has_a_row_per_threshold_and_the_best_precisions() {
        // Low threshold: everything found, many false alarms; high: few found, none false.
        let vel = vec![(0.1, c(10, 10, 0)), (0.5, c(8, 1, 2)), (0.9, c(2, 0, 8))];
        let ang = vec![(0.1, c(0, 0, 0)), (0.5, c(0, 0, 0)), (0.9, c(0, 0, 0))];
        let text = format_sweep(&[(Profile::Vel, vel), (Profile::Ang, ang)]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2 + 3 + SWEEP_RECALLS.len(), "{text}");
        assert!(lines[1].contains("vel") && lines[1].contains("ang"));
        assert!(lines[2].starts_with("0.10") && lines[2].contains("0.500 / 1.000"));
        assert!(lines[3].contains("0.889 / 0.800"), "{}", lines[3]);
        assert!(lines[4].contains("1.000 / 0.200") && lines[4].contains("- / -"));
        // Recall ≥ 0.5 and 0.7 and 0.8: 0.5 is best (0.889); ≥ 0.9: only 0.1 (0.500).
        assert!(lines[5].contains("vel 0.889 (at 0.50)") && lines[5].contains("ang -"));
        assert!(lines[7].contains("vel 0.889 (at 0.50)"));
        assert!(lines[8].contains("vel 0.500 (at 0.10)"), "{}", lines[8]);
    }

    #[test]
    fn json_rows_use_the_table_field_names() {
        let row = DetectorRow {
            name: "ideal AMVD (W=100, γ=1e-3)".into(),
            profile: Profile::Vel,
            confusion: Confusion {
                tp: 3,
                fp: 1,
                tn: 5,
                fn_: 0,
            },
        };
        let v: serde_json::Value = serde_json::to_value(&row).expect("serialises");
        assert_eq!(v["name"], "ideal AMVD (W=100, γ=1e-3)");
        assert_eq!(v["profile"], "vel");
        assert_eq!((v["tp"].as_u64(), v["fp"].as_u64()), (Some(3), Some(1)));
        assert_eq!((v["tn"].as_u64(), v["fn"].as_u64()), (Some(5), Some(0)));
        assert_eq!(v["precision"].as_f64(), Some(0.75));
        assert_eq!(v["recall"].as_f64(), Some(1.0));
        let keys: Vec<&str> = v
            .as_object()
            .map(|o| o.keys().map(String::as_str).collect())
            .unwrap_or_default();
        assert_eq!(keys.len(), 8, "{keys:?}");
        // Undefined ratios are null, not an invalid NaN.
        let empty = DetectorRow {
            confusion: Confusion::default(),
            ..row
        };
        let v: serde_json::Value = serde_json::to_value(&empty).expect("serialises");
        assert!(v["precision"].is_null() && v["recall"].is_null());
        let c: Confusion =
            serde_json::from_str(r#"{"tp":1,"fp":2,"tn":3,"fn":4}"#).expect("parses");
        assert_eq!(c.fn_, 4);
    }

    #[test]
    fn table_has_one_block_per_profile_and_one_column_per_detector() {
        let c = Confusion {
            tp: 470_000,
            fp: 4_000,
            tn: 160_000,
            fn_: 10_000,
        };
        let rows = vec![
            DetectorRow {
                name: "ideal AMVD (W=100, γ=1e-3)".into(),
                profile: Profile::Vel,
                confusion: c,
            },
            DetectorRow {
                name: "LSTM".into(),
                profile: Profile::Vel,
                confusion: Confusion::default(),
            },
            DetectorRow {
                name: "ARE".into(),
                profile: Profile::Ang,
                confusion: c,
            },
        ];
        let table = format_table(&rows);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 11, "{table}");
        assert!(lines[0].starts_with("zero velocity ") && lines[0].ends_with("| LSTM"));
        assert!(lines[2].contains("| 470000 / 4000 "), "{table}");
        assert!(lines[3].contains("| 160000 / 10000 "), "{table}");
        assert!(lines[4].contains("| 0.992 / 0.979 ") && lines[4].ends_with("| - / -"));
        assert!(lines[6].starts_with("zero angular velocity"));
        // Columns line up although γ is not ASCII.
        let bar = |l: &str| l.chars().position(|ch| ch == '|');
        assert!([2, 3, 4].iter().all(|&i| bar(lines[i]) == bar(lines[0])));
        let second = |l: &str| l.chars().enumerate().filter(|&(_, ch)| ch == '|').nth(1);
        assert!([2, 3, 4]
            .iter()
            .all(|&i| second(lines[i]) == second(lines[0])));
        assert_eq!(format_table(&[]), "");
    }

    #[test]
    fn the_leave_one_out_table_prints_each_imu_s_numbers() {
        let conf = |tp, fp, fn_| Confusion {
            tp,
            fp,
            tn: 500,
            fn_,
        };
        let wid = HeldOut {
            imu: "wid".into(),
            scored: vec!["a".into(), "b".into()],
            stop_samples: 100,
            lstm: conf(80, 20, 20),
            lstm_threshold: 0.8,
            lstm_best: vec![(0.5, Some((0.9, 0.3))), (0.8, None), (0.9, None)],
            fair_amvd: Some(("W=0.2 s".to_string(), conf(50, 5, 50))),
            ideal_amvd: Some(("W=0.1 s".to_string(), conf(90, 1, 10))),
            lstm_at_fair_recall: Some((0.95, 0.5)),
            lstm_best_f1: 0.91,
            after_rest: AfterRest {
                stop_samples: 80,
                lstm: conf(75, 5, 5),
                lstm_best: vec![
                    (0.5, Some((0.97, 0.4))),
                    (0.8, Some((0.94, 0.3))),
                    (0.9, None),
                ],
                lstm_best_f1: 0.95,
            },
            model: "m".into(),
        };
        let vn100 = HeldOut {
            imu: "vn100".into(),
            scored: vec!["c".into()],
            stop_samples: 100,
            lstm: conf(30, 0, 70),
            lstm_threshold: 0.6,
            lstm_best: vec![(0.5, None), (0.8, Some((0.7, 0.2))), (0.9, None)],
            fair_amvd: None,
            ideal_amvd: Some(("W=1 s".to_string(), conf(60, 30, 40))),
            lstm_at_fair_recall: None,
            lstm_best_f1: 0.46,
            after_rest: AfterRest::default(),
            model: "m".into(),
        };
        // A fair AMVD whose recall the LSTM does not reach.
        let kitti = HeldOut {
            imu: "kitti".into(),
            fair_amvd: Some(("W=5 s".to_string(), conf(95, 200, 5))),
            lstm_at_fair_recall: None,
            ..vn100.clone()
        };
        let rows = [wid, vn100, kitti];
        let text = format_loio_table(&rows);
        let all: Vec<&str> = text.lines().filter(|l| l.starts_with("| ")).collect();
        assert_eq!(
            all.len(),
            2 * (1 + rows.len()),
            "two tables, a header and one row per IMU each:\n{text}"
        );
        let (lines, after) = all.split_at(1 + rows.len());
        let cells = |line: &str| -> Vec<String> {
            line.split(" | ")
                .map(|c| c.trim_matches(['|', ' ']).to_string())
                .collect()
        };
        let best = |b: &[(f64, Option<(f64, f32)>)]| -> String {
            b.iter()
                .map(|(_, b)| b.map_or("–".into(), |(p, th)| format!("{p:.3} (at {th:.2})")))
                .collect::<Vec<String>>()
                .join(" / ")
        };
        // The second: from where the IMU was seen at rest on.
        assert!(after[0].contains("R ≥ 0.5 / 0.8 / 0.9"), "{}", after[0]);
        for (line, r) in after[1..].iter().zip(&rows) {
            let cells = cells(line);
            let a = &r.after_rest;
            let share = a.stop_samples as f64 / r.stop_samples as f64;
            assert_eq!(cells.len(), 5, "{line}");
            assert_eq!(cells[0], r.imu);
            assert_eq!(cells[1], format!("{} ({share:.3})", a.stop_samples));
            let pr = precision_recall(&a.lstm);
            assert_eq!(cells[2], format!("{pr} (at {:.2})", r.lstm_threshold));
            assert_eq!(cells[3], best(&a.lstm_best));
            assert_eq!(cells[4], format!("{:.3}", a.lstm_best_f1));
        }
        assert!(lines[0].contains("R ≥ 0.5 / 0.8 / 0.9"), "{}", lines[0]);
        let pr = |c: &Confusion| format!("{:.3} / {:.3}", c.precision(), c.recall());
        let f1 = |c: &Confusion| format!("{:.3}", c.f1());
        for (line, r) in lines[1..].iter().zip(&rows) {
            let cells = cells(line);
            assert_eq!(cells.len(), 8, "{line}");
            assert_eq!(cells[0], r.imu);
            assert_eq!(cells[1], format!("{} ({})", r.scored.len(), r.stop_samples));
            assert_eq!(
                cells[2],
                format!("{} (at {:.2})", pr(&r.lstm), r.lstm_threshold)
            );
            assert_eq!(cells[3], best(&r.lstm_best));
            let (ideal_name, ideal) = r.ideal_amvd.as_ref().expect("an ideal AMVD");
            assert_eq!(cells[6], format!("{} ({ideal_name})", pr(ideal)));
            match &r.fair_amvd {
                Some((name, c)) => {
                    assert_eq!(cells[4], format!("{} ({name})", pr(c)));
                    match r.lstm_at_fair_recall {
                        Some((p, th)) => assert_eq!(cells[5], format!("{p:.3} (at {th:.2})")),
                        None if c.tp > 0 => {
                            assert!(cells[5].contains("does not reach"), "{}", cells[5])
                        }
                        None => assert!(cells[5].contains("finds no stop"), "{}", cells[5]),
                    }
                    let want = format!("{:.3} / {} / {}", r.lstm_best_f1, f1(c), f1(ideal));
                    assert_eq!(cells[7], want);
                }
                None => {
                    assert_eq!(cells[4], "–");
                    assert!(cells[5].contains("finds no stop"), "{}", cells[5]);
                    assert_eq!(
                        cells[7],
                        format!("{:.3} / – / {}", r.lstm_best_f1, f1(ideal))
                    );
                }
            }
        }
    }
}
