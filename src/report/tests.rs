//! The reports read back: every number a table or the CSV prints is parsed again and compared
//! with the run it came from, on short simulated drives run through the offline pipeline.

use super::*;
use crate::detector::spec::DetectorSpec;
use crate::pipeline::PipelineConfig;
use crate::replay;
use crate::sim::{simulate, urban_drive, ImuErrors};

/// One simulated urban drive with the oracle's profiles, both methods of Table I.
fn runs(seconds: f64, seed: u64, name: &str) -> (Sequence, Vec<Run>) {
    let scenario = urban_drive(seconds, seed).expect("scenario");
    let drive = simulate(&scenario, 100.0, &ImuErrors::mti300(), seed).expect("simulate");
    let seq = drive.to_sequence(name);
    let cfg = PipelineConfig::default();
    let spec = DetectorSpec::new(DetectorKind::Oracle);
    let runs = [Method::Imu, Method::RinsW]
        .into_iter()
        .map(|m| replay::run(&seq, m, &spec, InitChoice::Stop, &cfg, &mut |_, _| {}).expect("run"))
        .collect();
    (seq, runs)
}

fn rows_of(seq: &Sequence, runs: &[Run]) -> Vec<TableRow> {
    runs.iter()
        .map(|r| {
            let m = eval::evaluate(&r.trajectory(), &seq.gt, eval::TRelFrame::Vehicle)
                .expect("metrics");
            TableRow::new(seq, r, DetectorKind::Oracle, m, eval::TRelFrame::Vehicle)
        })
        .collect()
}

/// The "a / b / c" cell and the t_rel after it, from the columns of a table line.
fn cells(line: &str) -> Vec<(f64, f64, f64, Option<f64>)> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let mut out = Vec::new();
    for (i, w) in words.iter().enumerate() {
        if *w == "/" && words.get(i + 2) == Some(&"/") {
            let num = |s: &str| s.parse::<f64>().expect("number");
            let t_rel = words.get(i + 4).and_then(|s| s.parse::<f64>().ok());
            out.push((
                num(words[i - 1]),
                num(words[i + 1]),
                num(words[i + 3]),
                t_rel,
            ));
        }
    }
    out
}

/// `printed` is `value` with `decimals` decimals (an infinite σ prints as `inf`).
fn close(printed: f64, value: f64, decimals: i32) -> bool {
    printed == value || (printed - value).abs() <= 0.5 * 10f64.powi(-decimals) + 1e-9
}

#[test]
fn table_one_prints_each_drive_and_the_aggregate_it_was_given() {
    let (a, runs_a) = runs(90.0, 3, "sim_a");
    let (b, runs_b) = runs(120.0, 4, "sim_b");
    let mut rows = rows_of(&a, &runs_a);
    rows.extend(rows_of(&b, &runs_b));
    let table = format_table(&rows);
    let lines: Vec<&str> = table.lines().collect();
    assert!(lines[0].starts_with("Table I"), "{table}");
    assert!(
        lines[0].ends_with("RINS-W detector: oracle, covariances: fixed"),
        "{table}"
    );
    // A learned row is said so; a mix says how many.
    let mut mixed = rows.clone();
    for r in mixed.iter_mut().filter(|r| r.name == "sim_a") {
        r.covariances = "learned".into();
    }
    let head = |rows: &[TableRow]| format_table(rows).lines().next().map(str::to_string);
    let first = head(&mixed).unwrap_or_default();
    assert!(
        first.ends_with("covariances: learned on 1 of 2, fixed on the others"),
        "{first}"
    );
    for r in mixed.iter_mut() {
        r.covariances = "learned".into();
    }
    let first = head(&mixed).unwrap_or_default();
    assert!(first.ends_with("covariances: learned"), "{first}");
    assert_eq!(
        lines.len(),
        2 + 2 + 1,
        "title, header, two drives, all:\n{table}"
    );

    for (line, seq) in [(lines[2], &a), (lines[3], &b)] {
        assert!(line.starts_with(seq.name.as_str()), "{line}");
        let printed = cells(line);
        assert_eq!(printed.len(), 2, "IMU and RINS-W cells: {line}");
        for (cell, method) in printed.iter().zip(["IMU", "RINS-W"]) {
            let row = rows
                .iter()
                .find(|r| r.name == seq.name && r.method == method)
                .expect("row");
            let m = &row.metrics;
            assert!(close(cell.0, m.m_ate_m, 1), "{line}: m-ATE {}", m.m_ate_m);
            assert!(close(cell.1, m.aligned_m_ate_m, 1), "{line}");
            assert!(close(cell.2, m.final_error_m, 1), "{line}");
            match (cell.3, m.t_rel_pct) {
                (Some(p), Some(t)) => assert!(close(p, t, 2), "{line}: t_rel {t}"),
                (None, None) => {}
                other => panic!("{line}: t_rel {other:?}"),
            }
        }
        assert!(line.contains(" stop "), "the init column: {line}");
    }

    let all = lines[4];
    assert!(all.starts_with("all (2 sequences)"), "{all}");
    for (cell, method) in cells(all).iter().zip(["IMU", "RINS-W"]) {
        let ms: Vec<Metrics> = rows
            .iter()
            .filter(|r| r.method == method)
            .map(|r| r.metrics)
            .collect();
        let agg = eval::aggregate(&ms).expect("aggregate");
        assert!(close(cell.0, agg.m_ate_m, 1), "{all}");
        assert!(close(cell.2, agg.final_error_m, 1), "{all}");
    }
    // The weighted mean lies between the two drives', and is not either one's.
    let imu: Vec<f64> = rows
        .iter()
        .filter(|r| r.method == "IMU")
        .map(|r| r.metrics.m_ate_m)
        .collect();
    let mean = cells(all)[0].0;
    assert!(
        mean >= imu[0].min(imu[1]) - 0.05 && mean <= imu[0].max(imu[1]) + 0.05,
        "{all}"
    );

    // One drive only: no aggregate line; a missing method prints dashes.
    let one: Vec<TableRow> = rows
        .iter()
        .filter(|r| r.name == "sim_a" && r.method == "RINS-W")
        .cloned()
        .collect();
    let t = format_table(&one);
    assert_eq!(t.lines().count(), 3, "{t}");
    assert!(t.lines().nth(2).is_some_and(|l| l.contains(" - ")), "{t}");
}

#[test]
fn a_table_row_serialises_its_metrics_at_the_top_level() {
    let (a, runs_a) = runs(60.0, 5, "sim_json");
    let rows = rows_of(&a, &runs_a);
    let v = serde_json::to_value(&rows[1]).expect("json");
    let m = &rows[1].metrics;
    assert_eq!(v["name"], "sim_json");
    assert_eq!(v["method"], "RINS-W");
    assert_eq!(v["detector"], "oracle");
    assert_eq!(v["init"], "stop");
    assert_eq!(v["m_ate_m"].as_f64(), Some(m.m_ate_m));
    assert_eq!(v["final_error_m"].as_f64(), Some(m.final_error_m));
    assert_eq!(v["n_matched"].as_u64(), Some(m.n_matched as u64));
    assert!(v.get("metrics").is_none(), "flattened: {v}");
    let mount = v["mounting_rpy_deg"]
        .as_array()
        .expect("the filter's mounting");
    assert_eq!(mount.len(), 3);
    // The IMU row has no slip score; the RINS-W row has one, scored on this drive.
    assert!(rows[0].slip.is_none());
    assert!(v["slip"]["n"].as_u64().is_some_and(|n| n > 0), "{v}");
}

#[test]
fn the_slip_table_means_the_drives_it_lists() {
    let (a, runs_a) = runs(90.0, 6, "sim_s1");
    let (b, runs_b) = runs(90.0, 7, "sim_s2");
    let mut rows = rows_of(&a, &runs_a);
    rows.extend(rows_of(&b, &runs_b));
    let scored: Vec<SlipScore> = rows.iter().filter_map(|r| r.slip).collect();
    assert_eq!(scored.len(), 2, "one score per RINS-W run");
    let table = format_slip_table(&rows);
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 1 + 2 + 2, "{table}");
    let nums = |l: &str| -> Vec<f64> {
        l.split_whitespace()
            .rev()
            .take(7)
            .map(|w| w.parse().expect("number"))
            .collect::<Vec<f64>>()
            .into_iter()
            .rev()
            .collect()
    };
    for (line, s) in lines[1..3].iter().zip(&scored) {
        let n = nums(line);
        assert_eq!(n[0] as usize, s.n, "{line}");
        assert!(close(n[1], s.rmse_deg, 2), "{line}");
        assert!(close(n[5], s.outside_3_sigma, 3), "{line}");
    }
    let mean = nums(lines[3]);
    assert!(lines[3].starts_with("mean of 2"), "{table}");
    assert_eq!(mean[0] as usize, scored[0].n + scored[1].n);
    assert!(close(
        mean[1],
        0.5 * (scored[0].rmse_deg + scored[1].rmse_deg),
        2
    ));
    let beaten = scored
        .iter()
        .filter(|s| s.rmse_deg < s.zero_rmse_deg)
        .count();
    assert_eq!(lines[4], format!("below always-0 on {beaten} of 2 drives"));
    assert_eq!(format_slip_table(&rows[..1]), "", "no RINS-W row, no table");
}

#[test]
fn the_samples_csv_reads_back_as_the_outputs() {
    let (_, runs) = runs(60.0, 8, "sim_csv");
    let outputs = &runs[1].outputs;
    let mut buf = Vec::new();
    write_samples_csv(&mut buf, outputs).expect("write");
    let text = String::from_utf8(buf).expect("utf-8");
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .expect("header")
        .iter()
        .map(str::to_string)
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    let records: Vec<csv::StringRecord> = reader.records().map(|r| r.expect("row")).collect();
    assert_eq!(records.len(), outputs.len());
    let mut running = 0;
    for (rec, o) in records.iter().zip(outputs) {
        assert_eq!(rec.len(), header.len());
        let f = |name: &str| rec[col(name)].parse::<f64>().expect(name);
        assert!(close(f("t"), o.t, 4));
        let status = &rec[col("status")];
        assert_eq!(status == "run", o.status == Status::Running, "{status}");
        running += usize::from(status == "run");
        assert!(close(f("px"), o.state.chi.p.x, 4));
        assert!(close(f("vz"), o.state.chi.v.z, 4));
        let vb = o.state.vehicle_velocity();
        assert!(close(f("v_lat"), vb.y, 4));
        let (_, _, yaw) = o.state.vehicle_attitude().euler_angles();
        assert!(close(f("yaw"), yaw, 6));
        assert!(close(f("bgz"), o.state.gyro_bias.z, 6));
        assert!(close(f("sigma_py"), o.sigma[7], 5));
        assert_eq!(f("z_vel") == 1.0, o.flags.vel);
        assert_eq!(f("z_up") == 1.0, o.flags.up);
        assert!(close(f("s_lat"), f64::from(o.scores.0[2]), 3));
        let (_, mp, _) = o.state.mount.euler_angles();
        assert!(close(f("mount_pitch_deg"), mp.to_degrees(), 4));
        let slip = f("slip_deg");
        assert!(slip.is_nan() == o.slip.is_nan());
        if !slip.is_nan() {
            assert!(close(slip, o.slip.to_degrees(), 4));
        }
    }
    assert!(running > outputs.len() / 2, "the filter ran: {running}");
}
