//! The comma2k19 RAV4 bus log decoded with the opendbc DBCs beside it: wheel speeds match the
//! ground-truth speed, and the car's yaw rate (KINEMATICS.YAW_RATE, deg/s, positive to the
//! left) correlates with the IMU's gyro z. Our candump parser agrees with socketcan's on the
//! whole log. Skips with a reason when `../shared/data` is absent.

mod shared_data;

use rinsw::can::dbc::Database;
use rinsw::can::log::{LogReader, Policy};
use rinsw::dataset;
use std::path::{Path, PathBuf};

fn dir() -> Option<PathBuf> {
    shared_data::dir("comma2k19/rav4_highway_60s", "can.log")
}

/// (t, value) of one signal on can0.
fn series(d: &Path, dbc: &str, message: &str, signals: &[&str]) -> Vec<(f64, f64)> {
    let db = Database::load(&d.join(dbc)).expect("DBC loads");
    let m = db.message_by_name(message).expect("message");
    let idx: Vec<usize> = signals
        .iter()
        .map(|s| m.signal_index(s).expect("signal"))
        .collect();
    let mut r = LogReader::open(&d.join("can.log"), Policy::Strict).expect("opens");
    let mut out = Vec::new();
    let mut dec = Vec::new();
    while let Some(rec) = r.next_record().expect("well formed") {
        if rec.iface.as_str() != "can0" || rec.frame.id != m.id || rec.frame.extended {
            continue;
        }
        db.decode(&rec.frame, &mut dec).expect("decodes");
        let vals: Vec<f64> = idx
            .iter()
            .map(|i| dec.iter().find(|d| d.signal == *i).expect("active").value)
            .collect();
        out.push((rec.t(), vals.iter().sum::<f64>() / vals.len() as f64));
    }
    out
}

fn interp(ts: &[f64], vs: &[f64], t: f64) -> Option<f64> {
    let i = ts.partition_point(|x| *x < t);
    if i == 0 || i >= ts.len() {
        return None;
    }
    let w = (t - ts[i - 1]) / (ts[i] - ts[i - 1]);
    Some(vs[i - 1] + w * (vs[i] - vs[i - 1]))
}

fn corr(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// Least-squares slope of b on a.
fn slope(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    cov / a.iter().map(|x| (x - ma).powi(2)).sum::<f64>()
}

fn smooth(x: &[f64], half: usize) -> Vec<f64> {
    (0..x.len())
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(half), (i + half + 1).min(x.len()));
            x[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect()
}

#[test]
fn yaw_rate_from_can_correlates_with_the_imu_gyro_z() {
    let Some(d) = dir() else { return };
    let seq = dataset::load(&d).expect("imu.csv");
    let ts: Vec<f64> = seq.imu.iter().map(|s| s.t).collect();
    let wz: Vec<f64> = seq.imu.iter().map(|s| s.gyro.z).collect();
    let yaw = series(
        &d,
        "toyota_new_mc_pt_generated.dbc",
        "KINEMATICS",
        &["YAW_RATE"],
    );
    let yaw_ref = series(&d, "toyota_2017_ref_pt.dbc", "YGS1S03", &["YR"]);
    assert!(yaw.len() > 4000, "{} KINEMATICS frames", yaw.len());
    assert_eq!(yaw, yaw_ref, "both DBCs decode 0x024 the same");
    let (mut can, mut imu) = (Vec::new(), Vec::new());
    for (t, v) in &yaw {
        if let Some(w) = interp(&ts, &wz, *t) {
            can.push(v.to_radians());
            imu.push(w);
        }
    }
    let r = corr(&can, &imu);
    let half = 20; // ±0.25 s at the 80 Hz of KINEMATICS
    let (cs, is) = (smooth(&can, half), smooth(&imu, half));
    let rs = corr(&cs, &is);
    let k = slope(&is, &cs);
    let bias = can.iter().zip(&imu).map(|(c, i)| c - i).sum::<f64>() / can.len() as f64;
    println!(
        "yaw rate: {} samples, corr {r:.3} raw, {rs:.3} after a ±0.25 s mean; slope CAN/IMU {k:.3}; CAN - IMU mean {bias:.4} rad/s",
        can.len()
    );
    // 0.244 deg/s steps against a signal of std 0.25 deg/s on this highway: quantisation caps
    // the raw correlation; the smoothed one shows both see the same motion.
    assert!(r > 0.75, "raw correlation {r}");
    assert!(rs > 0.95, "smoothed correlation {rs}");
    assert!(
        (0.8..1.25).contains(&k),
        "slope {k}: deg/s units and sign (+ = left) hold"
    );
}

#[test]
fn wheel_speeds_match_the_ground_truth_speed() {
    let Some(d) = dir() else { return };
    let seq = dataset::load(&d).expect("gt.csv");
    let gts: Vec<f64> = seq.gt.iter().map(|g| g.t).collect();
    let speed: Vec<f64> = seq.gt.iter().map(|g| g.v.norm()).collect();
    let four = [
        "WHEEL_SPEED_FL",
        "WHEEL_SPEED_FR",
        "WHEEL_SPEED_RL",
        "WHEEL_SPEED_RR",
    ];
    let ws = series(&d, "toyota_new_mc_pt_generated.dbc", "WHEEL_SPEEDS", &four);
    let ws_ref = series(
        &d,
        "toyota_2017_ref_pt.dbc",
        "VSC1F01",
        &["VXFL", "VXFR", "VXRL", "VXRR"],
    );
    assert_eq!(ws.len(), ws_ref.len());
    for (a, b) in ws.iter().zip(&ws_ref) {
        assert!((a.1 - b.1).abs() < 1e-9);
    }
    let mut ratios: Vec<f64> = ws
        .iter()
        .filter_map(|(t, kmh)| interp(&gts, &speed, *t).map(|v| kmh / 3.6 / v))
        .collect();
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    let (lo, hi) = ws.iter().fold((f64::MAX, f64::MIN), |(l, h), (_, v)| {
        (l.min(*v), h.max(*v))
    });
    println!(
        "wheel speeds: {} frames, {lo:.1}-{hi:.1} km/h, median ratio to gt speed {median:.4}",
        ws.len()
    );
    assert!((0.97..1.03).contains(&median), "median ratio {median}");
    assert!(
        lo > 20.0 && hi < 80.0,
        "a 60 s highway segment: {lo}-{hi} km/h"
    );
}

#[test]
fn our_candump_parser_agrees_with_socketcans() {
    use socketcan::{EmbeddedFrame, Frame};
    let Some(d) = dir() else { return };
    let path = d.join("can.log");
    let ours: Vec<_> = LogReader::open(&path, Policy::Strict)
        .expect("opens")
        .collect::<Result<_, _>>()
        .expect("well formed");
    let theirs = socketcan::dump::Reader::from_file(&path).expect("opens");
    let mut n = 0;
    for (a, b) in ours.iter().zip(theirs) {
        let b = b.expect("socketcan parses it");
        let socketcan::CanAnyFrame::Normal(f) = b.frame else {
            panic!("not a data frame: {:?}", b.frame);
        };
        assert_eq!(a.t_us, b.t_us);
        assert_eq!(a.iface.as_str(), b.device);
        assert_eq!(
            (a.frame.id, a.frame.extended),
            (f.raw_id(), f.is_extended())
        );
        assert_eq!(a.frame.payload(), f.data());
        n += 1;
    }
    assert_eq!(n, ours.len());
    assert_eq!(n, 135_468);
}
