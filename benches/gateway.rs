//! The gateway per IMU sample: its three input frames decoded and assembled, detector +
//! IEKF (with the fixed or the learned covariances of y_lat / y_up), ten output frames encoded
//! (`Gateway::on_frame`, no I/O). One rayon thread.

use criterion::Criterion;
use rinsw::can::codec::assembler::ImuAssembler;
use rinsw::can::codec::config::{CodecConfig, NavEncoderConfig};
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::codec::nav::NavEncoder;
use rinsw::can::dbc::Database;
use rinsw::can::CanFrame;
use rinsw::config::Config;
use rinsw::covariance::Covariances;
use rinsw::daemon::gateway::Gateway;
use rinsw::detector::DetectorKind;
use rinsw::pipeline::{InitMode, InitPose, InputLimits};
use rinsw::sim::{simulate, urban_drive, ImuErrors};
use std::hint::black_box;

/// The daemon's pipeline (`Config::pipeline`) with detector `kind` and the y_lat / y_up noise
/// `covariances`.
fn gateway(db: &Database, kind: DetectorKind, covariances: Covariances) -> Gateway {
    let codec = CodecConfig::default();
    let mut cfg = Config::default();
    cfg.detector.kind = kind;
    cfg.pipeline.filter.covariances = covariances;
    let init = InitMode::Stop(InitPose::Fixed {
        yaw: 0.0,
        position: nalgebra::Vector3::zeros(),
    });
    let pipeline = cfg.pipeline(init).expect("pipeline");
    Gateway::new(
        ImuAssembler::new(db, &codec, InputLimits::default().range()).expect("assembler"),
        pipeline,
        NavEncoder::new(db, NavEncoderConfig::default()).expect("encoder"),
        1,
    )
}

fn bench(c: &mut Criterion) {
    let db = Database::builtin().expect("dbc");
    let drive = simulate(
        &urban_drive(600.0, 1).expect("scenario"),
        100.0,
        &ImuErrors::mti300(),
        1,
    )
    .expect("sim");
    let mut enc = ImuEncoder::new(&db, &CodecConfig::default()).expect("encoder");
    let frames: Vec<(f64, Vec<CanFrame>)> = drive
        .imu
        .iter()
        .map(|s| (s.t, enc.encode(s).expect("encode").frames().to_vec()))
        .collect();
    for (kind, cov) in [
        (DetectorKind::Lstm, Covariances::Fixed),
        (DetectorKind::Lstm, Covariances::Learned),
        (DetectorKind::Amvd, Covariances::Fixed),
    ] {
        let mut g = gateway(&db, kind, cov);
        let mut i = 0usize;
        c.bench_function(
            &format!(
                "gateway/{kind:?}, {cov} covariances: 3 frames in, pipeline, {} frames out, per sample",
                rinsw::can::codec::nav::NAV_FRAMES
            ),
            |b| {
                b.iter(|| {
                    let (t, fs) = &frames[i % frames.len()];
                    // Past the end of the drive, time would go backwards: start a new gateway.
                    if i > 0 && i.is_multiple_of(frames.len()) {
                        g = gateway(&db, kind, cov);
                    }
                    i += 1;
                    for f in fs {
                        black_box(g.on_frame(f, *t));
                    }
                })
            },
        );
    }
}

fn main() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
