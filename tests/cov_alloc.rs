//! The learned covariance model's streaming step allocates nothing per sample (#15: it runs on
//! the pipeline thread at every sample). Its own test binary with a single test, as
//! can_alloc.rs.

use rinsw::config::Config;
use rinsw::covariance::Covariances;
use rinsw::detector::DetectorKind;
use rinsw::pipeline::{InitMode, InitPose};
use rinsw::sim::{simulate, urban_drive, ImuErrors};

mod alloc_counter;
use alloc_counter::allocations;

#[test]
fn the_pipeline_with_learned_covariances_does_not_allocate_per_sample() {
    let drive = simulate(
        &urban_drive(120.0, 2).expect("scenario"),
        100.0,
        &ImuErrors::mti300(),
        2,
    )
    .expect("simulate");
    let mut cfg = Config::default();
    // The detector's own step is checked by its benchmark; here the filter and the noise model.
    cfg.detector.kind = DetectorKind::None;
    cfg.pipeline.filter.covariances = Covariances::Learned;
    let init = InitMode::Stop(InitPose::Fixed {
        yaw: 0.0,
        position: nalgebra::Vector3::zeros(),
    });
    let mut p = cfg.pipeline(init).expect("pipeline");
    assert!(p.learned_noise());
    let (warm, measured) = drive.imu.split_at(3000);
    for s in warm {
        p.step(s).expect("valid");
    }
    let before = allocations();
    let mut learned = 0;
    for s in measured {
        let o = p.step(s).expect("valid");
        learned += usize::from(o.noise.lat != 1.0);
    }
    let n = allocations() - before;
    assert_eq!(n, 0, "{n} allocations over {} samples", measured.len());
    // The model acted (the measurement above covers its step, not a bypass).
    assert!(learned > measured.len() / 2, "{learned}");
}
