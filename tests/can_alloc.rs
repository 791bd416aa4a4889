//! The CAN codecs allocate nothing per frame in the steady state (DESIGN: no allocation per
//! sample in the daemon). Counts heap allocations with a wrapping global allocator; this file
//! is its own test binary with a single test, so nothing else allocates meanwhile.

use nalgebra::Vector3;
use rinsw::can::codec::assembler::{ImuAssembler, Outcome};
use rinsw::can::codec::config::{CodecConfig, NavEncoderConfig};
use rinsw::can::codec::imu_encoder::ImuEncoder;
use rinsw::can::codec::nav::{NavDecoder, NavEncoder};
use rinsw::can::dbc::Database;
use rinsw::detector::DetectorKind;
use rinsw::detector::Scores;
use rinsw::nav::iekf::{ErrVec, NavState};
use rinsw::nav::imu::{ImuSample, MotionFlags};
use rinsw::nav::lie::Se23;
use rinsw::output::{Counters, NavOutput, Status};
use rinsw::pipeline::InputLimits;

mod alloc_counter;
use alloc_counter::allocations;

#[test]
fn codecs_do_not_allocate_per_frame() {
    let db = Database::builtin().expect("built-in DBC");
    let cfg = CodecConfig::default();
    let mut enc = ImuEncoder::new(&db, &cfg).expect("encoder");
    let mut asm = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler");
    let mut nav_enc = NavEncoder::new(&db, NavEncoderConfig::default()).expect("encoder");
    let mut nav_dec = NavDecoder::new(&db).expect("decoder");
    let mut decoded = Vec::with_capacity(64);
    let other = rinsw::can::CanFrame::new(0x123, false, &[1, 2, 3]).expect("frame");
    let mut out = NavOutput {
        t: 0.0,
        status: Status::Running,
        state: NavState {
            chi: Se23::identity(),
            gyro_bias: Vector3::zeros(),
            acc_bias: Vector3::zeros(),
            mount: nalgebra::Rotation3::identity(),
            slip: Default::default(),
        },
        sigma: ErrVec::from_element(0.1),
        sigma_attitude: Vector3::from_element(0.1),
        mount_estimated: true,
        slip: 0.01,
        sigma_slip: 0.01,
        scores: Scores([0.5; 4]),
        flags: MotionFlags::NONE,
        gap: false,
        update_rows: 0,
        noise: Default::default(),
    };
    let counters = Counters::default();
    let mut run = |k: usize| {
        let s = ImuSample::new(
            k as f64 * 0.01,
            Vector3::new(0.01, -0.02, 0.03),
            Vector3::new(0.1, 0.2, 9.81),
        );
        let set = enc.encode(&s).expect("encodes");
        let mut samples = 0;
        for f in set.frames() {
            if let Outcome::Sample(_) = asm.push(f, s.t) {
                samples += 1;
            }
            let _ = db.decode(f, &mut decoded);
        }
        assert_eq!(asm.push(&other, s.t), Outcome::Ignored);
        out.t = s.t;
        out.state.chi.p.x = k as f64;
        for f in nav_enc.encode(&out, &counters, DetectorKind::Lstm) {
            let _ = nav_dec.push(&f);
            let _ = db.decode(&f, &mut decoded);
        }
        samples
    };
    for k in 0..100 {
        run(k);
    }
    let before = allocations();
    let mut samples = 0;
    for k in 100..1100 {
        samples += run(k);
    }
    let allocs = allocations() - before;
    assert_eq!(samples, 1000);
    assert_eq!(
        allocs,
        0,
        "{allocs} allocations in 1000 cycles (3 IMU + 1 other + {} output frames each)",
        rinsw::can::codec::nav::NAV_FRAMES
    );
}
