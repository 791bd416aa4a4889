//! The whole gateway — assembler, LSTM detector (the shipped model), IEKF, encoder — allocates
//! nothing per frame once running (DESIGN: no allocation per sample in the daemon). Counts heap
//! allocations with a wrapping global allocator; its own test binary with a single test.

use rinsw::can::codec::config::CodecConfig;
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::dbc::Database;
use rinsw::config::Config;
use rinsw::daemon::gateway::Step;
use rinsw::daemon::run::build_gateway;

mod alloc_counter;
use alloc_counter::allocations;

#[test]
fn the_running_gateway_does_not_allocate_per_frame() {
    let mut cfg = Config::default();
    cfg.daemon.state_file = std::env::temp_dir().join(format!(
        "rinsw-gateway-alloc-{}/none.json",
        std::process::id()
    ));
    let (mut gw, _) = build_gateway(&cfg).expect("gateway with the shipped LSTM");
    // A simulated drive that starts stopped (the filter initialises on it), as IMU frames.
    let scenario = rinsw::sim::urban_drive(120.0, 3).expect("scenario");
    let drive =
        rinsw::sim::simulate(&scenario, 100.0, &rinsw::sim::ImuErrors::mti300(), 3).expect("sim");
    let db = Database::builtin().expect("dbc");
    let mut enc = ImuEncoder::new(&db, &CodecConfig::default()).expect("encoder");
    let frames: Vec<_> = drive
        .imu
        .iter()
        .flat_map(|s| enc.encode(s).expect("encode").frames().to_vec())
        .collect();
    let half = frames.len() / 2;
    let mut outputs = 0;
    for f in &frames[..half] {
        if let Step::Sample { send: true } = gw.on_frame(f, 0.0) {
            outputs += 1;
        }
    }
    assert!(
        gw.last_running().is_some(),
        "the filter runs after the first minute"
    );
    let before = allocations();
    for f in &frames[half..] {
        if let Step::Sample { send: true } = gw.on_frame(f, 0.0) {
            outputs += 1;
        }
    }
    let allocs = allocations() - before;
    println!(
        "{} frames, {outputs} output cycles, {allocs} allocations in the second half",
        frames.len()
    );
    assert_eq!(outputs, drive.imu.len());
    assert_eq!(allocs, 0, "allocations per frame in the running gateway");
}
