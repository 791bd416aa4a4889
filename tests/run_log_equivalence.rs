//! `rinsw run --input-log X --output-log Y` runs the very same loop as the live daemon; decoding
//! Y gives the trajectory of the offline pipeline on the same samples, within the output
//! quantisation (1 mm position). Real drive: KITTI 2011_09_26_drive_0084 (starts stopped, so the
//! daemon self-initialises as in the vehicle).

use rinsw::can::codec::assembler::{ImuAssembler, Outcome};
use rinsw::can::codec::config::CodecConfig;
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::codec::nav::NavDecoder;
use rinsw::can::dbc::Database;
use rinsw::can::log::{write_all, Iface, LogReader, Policy};
use rinsw::config::Config;
use rinsw::daemon::run::{run, Endpoint, Pace};
use rinsw::output::Status;
use rinsw::pipeline::{InitMode, InitPose, InputLimits};
use std::path::PathBuf;

fn drive() -> Option<PathBuf> {
    rinsw::dataset::shared::dir("kitti/2011_09_26_drive_0084", "imu.csv")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rinsw-run-eq-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d.join(name)
}

#[test]
fn run_from_a_log_equals_the_offline_pipeline() {
    let Some(dir) = drive() else { return };
    let seq = rinsw::dataset::load(&dir).expect("drive");
    let db = Database::builtin().expect("dbc");
    let codec = CodecConfig::default();

    // The drive as IMU frames, like `rinsw encode`.
    let input = tmp("in.log");
    let mut enc = ImuEncoder::new(&db, &codec).expect("encoder");
    let records = enc
        .log_records(&seq.imu, Iface::new("can0").expect("iface"))
        .expect("encode");
    write_all(&input, &records).expect("write");

    // The daemon loop, from and to logs.
    let output = tmp("out.log");
    let mut cfg = Config::default();
    cfg.daemon.state_file = tmp("state.json");
    let _ = std::fs::remove_file(&cfg.daemon.state_file);
    let summary = run(
        &cfg,
        Endpoint::Log(input.clone()),
        Endpoint::Log(output.clone()),
        Pace::Fast,
    )
    .expect("run");
    println!(
        "frames in {}, samples {}, outputs {}, rejected {}",
        summary.gateway.frames_in,
        summary.gateway.samples,
        summary.gateway.outputs,
        summary.gateway.samples_rejected
    );
    assert_eq!(
        summary.gateway.samples as usize,
        seq.imu.len(),
        "every IMU sample assembled"
    );
    assert_eq!(
        summary.gateway.outputs, summary.gateway.samples,
        "an output for every sample"
    );

    // The offline pipeline on the same (quantised) samples, same configuration.
    let mut asm =
        ImuAssembler::new(&db, &codec, InputLimits::default().range()).expect("assembler");
    let mut reader = LogReader::open(&input, Policy::Strict).expect("log");
    let init = InitMode::Stop(InitPose::Fixed {
        yaw: 0.0,
        position: nalgebra::Vector3::zeros(),
    });
    let mut pipeline = cfg.pipeline(init).expect("pipeline");
    let mut offline = Vec::new();
    while let Some(r) = reader.next_record().expect("record") {
        if let Outcome::Sample(s) = asm.push(&r.frame, r.t()) {
            offline.push(pipeline.step(&s).expect("valid"));
        }
    }

    // Decode the daemon's output frames.
    let mut dec = NavDecoder::new(&db).expect("decoder");
    let mut decoded = Vec::new();
    let mut out = LogReader::open(&output, Policy::Strict).expect("output log");
    while let Some(r) = out.next_record().expect("record") {
        if let Some(rec) = dec.push(&r.frame) {
            decoded.push(rec);
        }
    }
    assert_eq!(decoded.len(), offline.len(), "one decoded cycle per sample");
    let running = offline
        .iter()
        .filter(|o| o.status == Status::Running)
        .count();
    assert!(
        running > offline.len() / 2,
        "the filter must run on most of the drive ({running} of {})",
        offline.len()
    );
    let mut worst: f64 = 0.0;
    for (rec, off) in decoded.iter().zip(&offline) {
        assert_eq!(rec.running, off.status == Status::Running);
        if rec.running {
            worst = worst.max((rec.position - off.state.chi.p).amax());
        }
    }
    println!("largest position difference daemon vs offline: {worst:.4} m over {running} running samples");
    assert!(
        worst <= 0.0006,
        "{worst} m exceeds the 1 mm output quantisation"
    );

    // The at-rest reference of the stop the daemon initialised on is in the state file, and a
    // restart starts from it.
    let saved = rinsw::daemon::state::load(&cfg.daemon.state_file)
        .expect("state file")
        .expect("written at shutdown");
    let reference = saved.rest_reference.expect("a reference in the state file");
    assert_eq!(
        Some(&reference),
        pipeline.reference(),
        "the offline pipeline's"
    );
    println!(
        "at-rest reference from the stop ending at {:.2} s: gyro {:.2e} rad/s, acc {:.2e} m/s²",
        reference.t,
        reference.gyro_spread(),
        reference.acc_spread()
    );
    let (restarted, warm) = rinsw::daemon::run::build_gateway(&cfg).expect("gateway");
    assert!(warm);
    assert_eq!(restarted.pipeline().reference(), Some(&reference));
    let _ = std::fs::remove_dir_all(input.parent().expect("dir"));
}
