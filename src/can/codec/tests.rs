use super::assembler::*;
use super::config::*;
use super::imu_encoder::*;
use super::nav::*;
use crate::can::dbc::Database;
use crate::can::CanFrame;
use crate::detector::DetectorKind;
use crate::detector::Scores;
use crate::nav::iekf::{ErrVec, NavState};
use crate::nav::imu::{ImuRange, ImuSample, MotionFlags};
use crate::nav::lie::Se23;
use crate::output::{Counters, NavOutput, Status};
use crate::pipeline::InputLimits;
use nalgebra::Rotation3;
use nalgebra::Vector3;
use proptest::prelude::*;

fn db() -> Database {
    Database::builtin().expect("built-in DBC")
}

fn sample(k: usize) -> ImuSample {
    let t = 10.0 + k as f64 * 0.01;
    let x = k as f64 * 0.37;
    ImuSample::new(
        t,
        Vector3::new(0.1 * x.sin(), -0.2 * x.cos(), 0.5 * (0.3 * x).sin()),
        Vector3::new(1.5 * x.cos(), 0.8 * x.sin(), 9.80665 + 0.3 * x.sin()),
    )
}

fn pair() -> (ImuEncoder, ImuAssembler) {
    let db = db();
    let cfg = CodecConfig::default();
    (
        ImuEncoder::new(&db, &cfg).expect("encoder"),
        ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler"),
    )
}

fn frames_of(enc: &mut ImuEncoder, s: &ImuSample) -> Vec<CanFrame> {
    enc.encode(s).expect("encodes").frames().to_vec()
}

/// Quantisation of rinsw.dbc: 1/16 deg/s, 1/256 m/s², 100 µs.
fn assert_close(a: &ImuSample, b: &ImuSample) {
    assert!((a.t - b.t).abs() <= 0.5e-4 + 1e-9, "t {} vs {}", a.t, b.t);
    assert!((a.gyro - b.gyro).amax() <= (0.0625f64 / 2.0).to_radians() + 1e-12);
    assert!((a.acc - b.acc).amax() <= 1.0 / 512.0 + 1e-12);
}

fn samples_of(asm: &mut ImuAssembler, frames: &[CanFrame]) -> Vec<ImuSample> {
    frames
        .iter()
        .filter_map(|f| match asm.push(f, 0.0) {
            Outcome::Sample(s) => Some(s),
            _ => None,
        })
        .collect()
}

#[test]
fn nav_messages_are_the_table_in_sending_order() {
    let db = db();
    let ids = NavEncoder::new(&db, NavEncoderConfig::default())
        .expect("encoder")
        .ids();
    for (k, m) in NavMessage::ALL.into_iter().enumerate() {
        assert_eq!(m.index(), k, "{m:?}");
        let def = db.message_by_name(m.name()).expect("in the DBC");
        assert_eq!(def.id, ids[k], "{m:?}");
    }
}

#[test]
fn crc8_sae_j1850_known_vectors() {
    assert_eq!(crc8_sae_j1850(*b"123456789"), 0x4B);
    // AUTOSAR SWS CRC Library, Crc_CalculateCRC8 examples.
    assert_eq!(crc8_sae_j1850([0x00, 0x00, 0x00, 0x00]), 0x59);
    assert_eq!(crc8_sae_j1850([0xF2, 0x01, 0x83]), 0x37);
    assert_eq!(crc8_sae_j1850([0x0F, 0xAA, 0x00, 0x55]), 0x79);
    assert_eq!(crc8_sae_j1850([0xFF, 0xFF, 0xFF, 0xFF]), 0x74);
}

#[test]
fn round_trip_in_order_and_in_any_order_within_a_sample() {
    let (mut enc, mut asm) = pair();
    let mut all = Vec::new();
    for k in 0..50 {
        let mut f = frames_of(&mut enc, &sample(k));
        f.rotate_left(k % 3);
        if k % 2 == 0 {
            f.reverse();
        }
        all.extend(f);
    }
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 50);
    for (k, s) in out.iter().enumerate() {
        assert_close(s, &sample(k));
    }
    let c = asm.counters();
    assert_eq!((c.frames, c.samples, c.incomplete_dropped), (150, 50, 0));
}

#[test]
fn interleaved_groups_still_complete() {
    // Sample k's acceleration arrives after sample k+1's time message.
    let (mut enc, mut asm) = pair();
    let groups: Vec<Vec<CanFrame>> = (0..20).map(|k| frames_of(&mut enc, &sample(k))).collect();
    let mut all = Vec::new();
    for k in 0..20 {
        all.extend_from_slice(&groups[k][..2]);
        if k > 0 {
            all.push(groups[k - 1][2]);
        }
    }
    all.push(groups[19][2]);
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 20);
    assert_eq!(asm.counters().incomplete_dropped, 0);
}

#[test]
fn a_missing_message_drops_its_sample_and_counts_it() {
    let (mut enc, mut asm) = pair();
    let mut all = Vec::new();
    for k in 0..10 {
        let f = frames_of(&mut enc, &sample(k));
        for (i, fr) in f.iter().enumerate() {
            if !(k == 4 && i == 1) {
                all.push(*fr);
            }
        }
    }
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 9);
    assert!(out.iter().all(|s| (s.t - sample(4).t).abs() > 1e-6));
    assert_eq!(asm.counters().incomplete_dropped, 1);
}

#[test]
fn duplicates_and_late_frames_are_counted_never_emitted_twice() {
    let (mut enc, mut asm) = pair();
    let g0 = frames_of(&mut enc, &sample(0));
    let g1 = frames_of(&mut enc, &sample(1));
    let mut all = vec![g0[0], g0[0], g0[1], g0[2]];
    all.extend(&g1);
    all.push(g0[1]); // late: its sample is finished
    all.push(g1[2]); // repeat of the group just emitted
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 2);
    let c = asm.counters();
    assert_eq!((c.duplicates, c.stale), (2, 1));
    let r = asm.push(&g0[2], 0.0);
    assert!(
        matches!(r, Outcome::Rejected(Rejection::Stale { .. })),
        "{r:?}"
    );
}

#[test]
fn the_group_counter_wraps() {
    let (mut enc, mut asm) = pair();
    enc.set_counter(65530);
    let all: Vec<CanFrame> = (0..20)
        .flat_map(|k| frames_of(&mut enc, &sample(k)))
        .collect();
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 20);
    assert_eq!(asm.counters().resyncs, 0);
}

#[test]
fn the_uint32_sample_time_wraps_and_is_unwrapped() {
    let (mut enc, mut asm) = pair();
    let wrap = 4294967296.0 * 1e-4;
    let mk = |k: usize| {
        let mut s = sample(k);
        s.t = wrap - 0.25 + k as f64 * 0.01;
        s
    };
    let all: Vec<CanFrame> = (0..60).flat_map(|k| frames_of(&mut enc, &mk(k))).collect();
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 60);
    for (k, s) in out.iter().enumerate() {
        assert!((s.t - mk(k).t).abs() < 1e-4, "{k}: {} vs {}", s.t, mk(k).t);
    }
    assert_eq!(asm.counters().time_wraps, 1);
}

#[test]
fn a_restarted_imu_resynchronises_counter_and_clock() {
    let (mut enc, mut asm) = pair();
    enc.set_counter(1000);
    let mut all: Vec<CanFrame> = (0..10)
        .flat_map(|k| frames_of(&mut enc, &sample(k)))
        .collect();
    // Reboot: counter and clock start again from 0.
    enc.set_counter(0);
    for k in 0..10 {
        let mut s = sample(k);
        s.t = k as f64 * 0.01;
        all.extend(frames_of(&mut enc, &s));
    }
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 20);
    assert!(out.windows(2).all(|w| w[1].t > w[0].t));
    assert!(out[10].t - out[9].t >= 59.0, "reboot becomes a long gap");
    let c = asm.counters();
    assert_eq!((c.resyncs, c.clock_resets), (1, 1));
}

#[test]
fn time_that_does_not_increase_is_rejected() {
    let (mut enc, mut asm) = pair();
    let s0 = sample(5);
    let mut s1 = sample(6);
    s1.t = s0.t - 0.05;
    let mut all = frames_of(&mut enc, &s0);
    all.extend(frames_of(&mut enc, &s1));
    let out = samples_of(&mut asm, &all);
    assert_eq!(out.len(), 1);
    assert_eq!(asm.counters().rejected_time, 1);
}

#[test]
fn wrong_dlc_is_rejected_with_a_message_a_user_can_act_on() {
    let (mut enc, mut asm) = pair();
    let g = frames_of(&mut enc, &sample(0));
    let mut short = g[1];
    short.len = 6;
    let r = asm.push(&short, 0.0);
    let Outcome::Rejected(rej) = r else {
        panic!("{r:?}")
    };
    assert_eq!(
        asm.explain(&rej),
        "frame 0x032 dlc 6, expected 8 (dbc/rinsw.dbc RateOfTurn): rejected (1 so far)"
    );
    // The good frames still make the sample.
    assert_eq!(samples_of(&mut asm, &g).len(), 1);
}

#[test]
fn unknown_and_unused_ids_are_ignored_and_counted() {
    let (_, mut asm) = pair();
    let unknown = CanFrame::new(0x123, false, &[0; 8]).expect("frame");
    let ext = CanFrame::new(0x32, true, &[0; 8]).expect("frame");
    let output = CanFrame::new(0x600, false, &[0; 8]).expect("frame");
    assert_eq!(asm.push(&unknown, 0.0), Outcome::Ignored);
    assert_eq!(
        asm.push(&ext, 0.0),
        Outcome::Ignored,
        "0x032 extended is not 0x032"
    );
    assert_eq!(asm.push(&output, 0.0), Outcome::Ignored);
    let c = asm.counters();
    assert_eq!((c.ignored_unknown, c.ignored_unused), (2, 1));
}

#[test]
fn out_of_range_and_saturated_values_are_rejected() {
    let db = db();
    let mut enc = ImuEncoder::new(&db, &CodecConfig::default()).expect("encoder");
    // 40 rad/s does not fit 1/16 deg/s int16: it saturates and the assembler rejects it.
    let mut s = sample(0);
    s.gyro.z = 40.0;
    let mut asm = ImuAssembler::new(&db, &CodecConfig::default(), InputLimits::default().range())
        .expect("assembler");
    let out = samples_of(&mut asm, &frames_of(&mut enc, &s));
    assert!(out.is_empty());
    assert_eq!(asm.counters().rejected_range, 1);
    // A tighter configured limit.
    let range = ImuRange {
        max_acc: 5.0,
        ..InputLimits::default().range()
    };
    let mut asm = ImuAssembler::new(&db, &CodecConfig::default(), range).expect("assembler");
    let frames = frames_of(&mut enc, &sample(1));
    let (last, rest) = frames.split_last().expect("frames");
    for f in rest {
        asm.push(f, 0.0);
    }
    let outcome = asm.push(last, 0.0);
    assert!(
        matches!(outcome, Outcome::Rejected(Rejection::OutOfRange { .. })),
        "{outcome:?}"
    );
}

const FLOAT_IMU: &str = r#"VERSION ""
NS_ :
BS_:
BU_: IMU
BO_ 256 Gyro: 8 IMU
 SG_ X : 0|32@1- (1,0) [0|0] "rad/s" IMU
 SG_ Y : 32|32@1- (1,0) [0|0] "rad/s" IMU
BO_ 257 GyroZTime: 8 IMU
 SG_ Z : 0|32@1- (1,0) [0|0] "rad/s" IMU
 SG_ Time : 32|32@1- (1,0) [0|0] "s" IMU
BO_ 258 Acc: 8 IMU
 SG_ X : 0|16@0- (0.001,0) [0|0] "m/s^2" IMU
 SG_ Y : 16|16@0- (0.001,0) [0|0] "m/s^2" IMU
 SG_ Z : 32|16@0- (0.001,0) [0|0] "m/s^2" IMU
SIG_VALTYPE_ 256 X : 1;
SIG_VALTYPE_ 256 Y : 1;
SIG_VALTYPE_ 257 Z : 1;
SIG_VALTYPE_ 257 Time : 1;
"#;

/// A sample the float IMU carries exactly in its gyro signals.
fn float_sample() -> ImuSample {
    ImuSample::new(
        1.5,
        Vector3::new(0.25, -0.5, 0.125),
        Vector3::new(1.0, 2.0, 9.0),
    )
}

fn float_cfg() -> CodecConfig {
    let ax = |m: &str, s: &str| AxisMap {
        message: m.into(),
        signal: s.into(),
        scale: 1.0,
        sign: 1,
    };
    CodecConfig {
        time: TimeSource::Signal {
            message: "GyroZTime".into(),
            signal: "Time".into(),
            scale: 1.0,
        },
        counter: String::new(),
        gyro: Axes {
            x: ax("Gyro", "X"),
            y: ax("Gyro", "Y"),
            z: AxisMap {
                sign: -1,
                ..ax("GyroZTime", "Z")
            },
        },
        acc: Axes {
            x: ax("Acc", "X"),
            y: ax("Acc", "Y"),
            z: ax("Acc", "Z"),
        },
        ..CodecConfig::default()
    }
}

#[test]
fn another_imus_dbc_plugs_in_through_the_config_and_nan_is_never_emitted() {
    let db = Database::parse(FLOAT_IMU, "float_imu.dbc").expect("parses");
    let cfg = float_cfg();
    let mut enc = ImuEncoder::new(&db, &cfg).expect("encoder");
    let mut asm = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler");
    let s = float_sample();
    let out = samples_of(&mut asm, &frames_of(&mut enc, &s));
    assert_eq!(out.len(), 1);
    assert_eq!(
        out[0].gyro, s.gyro,
        "f32 carries these exactly, sign -1 undone"
    );
    assert!((out[0].acc - s.acc).amax() < 1e-3);
    // A NaN in an f32 signal: the group is rejected and counted.
    let mut bad = s;
    bad.t = 2.0;
    bad.gyro.y = f64::NAN;
    let frames = enc
        .encode(&bad)
        .expect("floats carry NaN")
        .frames()
        .to_vec();
    assert!(samples_of(&mut asm, &frames).is_empty());
    assert_eq!(asm.counters().rejected_nonfinite, 1);
    // Arrival grouping: a repeated message means the pending group was incomplete.
    let mut good = s;
    good.t = 3.0;
    let f = frames_of(&mut enc, &good);
    let mut seq = vec![f[0], f[1], f[0]];
    seq.extend_from_slice(&f[1..]);
    assert_eq!(samples_of(&mut asm, &seq).len(), 1);
    assert_eq!(asm.counters().incomplete_dropped, 1);
}

/// The float IMU with its gyro message grown to 10 bytes: a CAN FD message (12-byte frames).
fn fd_imu() -> String {
    FLOAT_IMU.replace(
        "BO_ 256 Gyro: 8 IMU",
        "BO_ 256 Gyro: 10 IMU\n SG_ Spare : 64|16@1+ (1,0) [0|0] \"\" IMU",
    )
}

#[test]
fn can_fd_input_messages_encode_and_assemble() {
    let db = Database::parse(&fd_imu(), "fd_imu.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let cfg = float_cfg();
    let mut enc = ImuEncoder::new(&db, &cfg).expect("encoder");
    let mut asm = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler");
    let s = float_sample();
    let frames = frames_of(&mut enc, &s);
    let gyro = frames.iter().find(|f| f.id == 256).expect("gyro frame");
    assert_eq!(
        (gyro.len, gyro.fd.is_some()),
        (12, true),
        "10 bytes in a 12-byte FD frame"
    );
    assert!(frames
        .iter()
        .filter(|f| f.id != 256)
        .all(|f| f.fd.is_none() && f.len == 8));
    let out = samples_of(&mut asm, &frames);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].gyro, s.gyro);
    // The gyro message as a classical 8-byte frame is the wrong length: rejected, explained.
    let short = CanFrame::new(256, false, &gyro.payload()[..8]).expect("frame");
    match asm.push(&short, 0.0) {
        Outcome::Rejected(r) => {
            let why = asm.explain(&r);
            assert!(why.contains("dlc 8, expected 12"), "{why}");
        }
        o => panic!("{o:?}"),
    }
}

/// The float IMU with names longer than 32 characters, as Vector tools write them: the `BO_`
/// and `SG_` names cut, the full ones in `System*LongSymbol` attributes.
fn long_named_imu() -> String {
    let mut t = FLOAT_IMU.replace(
        "BO_ 256 Gyro:",
        "BO_ 256 GyroscopeMeasurementsOfTheInertia:",
    );
    t.push_str(concat!(
        "BA_DEF_ BO_ \"SystemMessageLongSymbol\" STRING ;\n",
        "BA_DEF_ SG_ \"SystemSignalLongSymbol\" STRING ;\n",
        "BA_DEF_DEF_ \"SystemMessageLongSymbol\" \"\";\n",
        "BA_DEF_DEF_ \"SystemSignalLongSymbol\" \"\";\n",
        "BA_ \"SystemMessageLongSymbol\" BO_ 256 \"GyroscopeMeasurementsOfTheInertialUnit\";\n",
        "BA_ \"SystemSignalLongSymbol\" SG_ 256 X \"AngularRateAroundTheForwardAxis\";\n",
    ));
    t
}

#[test]
fn a_config_may_name_signals_by_their_long_or_short_names() {
    let db = Database::parse(&long_named_imu(), "long_imu.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let s = float_sample();
    for (message, signal) in [
        (
            "GyroscopeMeasurementsOfTheInertialUnit",
            "AngularRateAroundTheForwardAxis",
        ),
        ("GyroscopeMeasurementsOfTheInertia", "X"),
    ] {
        let mut cfg = float_cfg();
        cfg.gyro.x.message = message.into();
        cfg.gyro.x.signal = signal.into();
        cfg.gyro.y.message = message.into();
        let mut enc = ImuEncoder::new(&db, &cfg).expect("encoder");
        let mut asm =
            ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler");
        let out = samples_of(&mut asm, &frames_of(&mut enc, &s));
        assert_eq!(out.len(), 1, "{message}.{signal}");
        assert_eq!(out[0].gyro, s.gyro);
    }
}

#[test]
fn receive_time_stamps_when_the_dbc_has_no_time() {
    let db = db();
    let cfg = CodecConfig {
        time: TimeSource::Receive,
        ..CodecConfig::default()
    };
    let mut enc = ImuEncoder::new(&db, &cfg).expect("encoder");
    let mut asm = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect("assembler");
    let f = frames_of(&mut enc, &sample(0));
    assert_eq!(f.len(), 2, "SampleTime is no longer an input message");
    assert_eq!(asm.push(&f[1], 7.25), Outcome::Pending);
    match asm.push(&f[0], 7.26) {
        Outcome::Sample(s) => assert_eq!(s.t, 7.25, "first frame's time stamp"),
        o => panic!("{o:?}"),
    }
}

#[test]
fn config_errors_name_what_to_fix() {
    let db = db();
    let mut cfg = CodecConfig::default();
    cfg.gyro.x.message = "RateOfTurm".into();
    let e = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect_err("bad name");
    assert_eq!(
        e.to_string(),
        "codec config: message 'RateOfTurm' is not in dbc/rinsw.dbc (did you mean 'RateOfTurn'?)"
    );
    let mut cfg = CodecConfig::default();
    cfg.acc.z.signal = "accz".into();
    let e = ImuAssembler::new(&db, &cfg, InputLimits::default().range()).expect_err("bad name");
    assert!(e.to_string().contains("did you mean 'accZ'"), "{e}");
    let mut cfg = CodecConfig::default();
    cfg.acc.z.sign = 2;
    assert!(ImuAssembler::new(&db, &cfg, InputLimits::default().range()).is_err());
    // serde: defaults round-trip, unknown keys are refused.
    let json = serde_json::to_string(&CodecConfig::default()).expect("serialises");
    let back: CodecConfig = serde_json::from_str(&json).expect("parses");
    assert_eq!(back, CodecConfig::default());
    let e = serde_json::from_str::<CodecConfig>(r#"{"max_gyroo": 3}"#).expect_err("unknown");
    assert!(e.to_string().contains("max_gyroo"), "{e}");
    let partial: CodecConfig =
        serde_json::from_str(r#"{"time": {"source": "receive"}, "late_window": 50}"#).expect("ok");
    assert_eq!(partial.time, TimeSource::Receive);
    assert_eq!(partial.late_window, 50);
    let e = serde_json::from_str::<CodecConfig>(r#"{"max_acc": 50}"#).expect_err("moved");
    assert!(e.to_string().contains("max_acc"), "{e}");
}

/// A running output whose vehicle has attitude (0.02, −0.05, 0.3) rad and vehicle-frame
/// velocity (12, 0.4, −0.05) m/s, with an IMU mounted a few degrees off.
fn nav_output(status: Status) -> NavOutput {
    let vehicle = Rotation3::from_euler_angles(0.02, -0.05, 0.3);
    let mount = Rotation3::from_euler_angles(0.03, -0.04, 0.05);
    let rot = vehicle * mount;
    let v = vehicle * Vector3::new(12.0, 0.4, -0.05);
    let mut sigma = ErrVec::zeros();
    for i in 0..18 {
        sigma[i] = 0.001 * (i + 1) as f64;
    }
    NavOutput {
        t: 123.4567,
        status,
        state: NavState {
            chi: Se23 {
                rot,
                v,
                p: Vector3::new(1234.5678, -98.7654, 3.21),
            },
            gyro_bias: Vector3::zeros(),
            acc_bias: Vector3::zeros(),
            mount,
            slip: Default::default(),
        },
        sigma,
        sigma_attitude: Vector3::new(0.001, 0.002, 0.003),
        mount_estimated: true,
        slip: 0.4f64.atan2(12.0),
        sigma_slip: 0.02,
        scores: Scores([0.1, 0.99, 0.5, 1.0]),
        flags: MotionFlags::from_bits(0b1010),
        gap: true,
        update_rows: 3,
        noise: Default::default(),
    }
}

fn counters() -> Counters {
    Counters {
        accepted: 10,
        rejected_nonfinite: 1,
        rejected_time: 2,
        rejected_range: 5000,
        gaps: 7,
        reinitialisations: 100,
        updates: 3,
        stops_refused: 0,
        stops_before_rest: 0,
    }
}

fn encode_decode(out: &NavOutput, det: DetectorKind) -> (NavRecord, [CanFrame; NAV_FRAMES]) {
    let db = db();
    let mut enc = NavEncoder::new(&db, NavEncoderConfig::default()).expect("encoder");
    let mut dec = NavDecoder::new(&db).expect("decoder");
    let frames = enc.encode(out, &counters(), det);
    let mut rec = None;
    for f in &frames {
        if let Some(r) = dec.push(f) {
            rec = Some(r);
        }
    }
    (rec.expect("a complete cycle"), frames)
}

#[test]
fn nav_output_round_trips_within_quantisation() {
    let out = nav_output(Status::Running);
    let (r, frames) = encode_decode(&out, DetectorKind::Lstm);
    assert_eq!(
        frames.map(|f| f.id),
        [0x600, 0x601, 0x602, 0x603, 0x604, 0x605, 0x606, 0x607, 0x608, 0x609, 0x60A]
    );
    assert!(r.running && r.gap);
    assert!((r.t - 123.4567).abs() < 1e-9);
    assert_eq!((r.detector, r.update_rows), (2, 3));
    assert_eq!(r.reinitialisations, 63, "saturates");
    assert!((r.position - out.state.chi.p).amax() <= 0.0005 + 1e-9);
    let vb = out.state.vehicle_velocity();
    assert!((r.velocity - vb).amax() <= 0.005 + 1e-9);
    assert!((r.sigma_position - Vector3::new(0.007, 0.008, 0.009)).amax() <= 0.005 + 1e-9);
    assert!((r.sigma_velocity - Vector3::new(0.004, 0.005, 0.006)).amax() <= 0.0005 + 1e-9);
    let (roll, pitch, yaw) = r.roll_pitch_yaw();
    let tol = 0.005f64.to_radians() + 1e-9;
    assert!((roll - 0.02).abs() <= tol && (pitch + 0.05).abs() <= tol && (yaw - 0.3).abs() <= tol);
    assert!((r.heading_deg - (90.0 - 0.3f64.to_degrees())).abs() <= 0.005 + 1e-9);
    assert!(
        (r.pitch_deg - 0.05f64.to_degrees()).abs() <= 0.005 + 1e-9,
        "nose up positive"
    );
    let slip = r.slip_deg.expect("moving: valid");
    assert!((slip - vb.y.atan2(vb.x).to_degrees()).abs() <= 0.005 + 1e-9);
    assert!((r.sigma_slip_deg - 0.02f64.to_degrees()).abs() <= 0.025 + 1e-9);
    assert!((r.sigma_heading_deg - 0.003f64.to_degrees()).abs() <= 0.005 + 1e-9);
    // The mounting, and everything above in the vehicle frame through it.
    assert!(r.mount_estimated);
    for (got, want) in r.mount_rpy_deg.iter().zip([0.03f64, -0.04, 0.05]) {
        assert!(
            (got - want.to_degrees()).abs() <= 0.0125 + 1e-9,
            "{got} vs {want}"
        );
    }
    assert!((r.sigma_mount_tilt_deg - 0.016f64.hypot(0.017).to_degrees()).abs() <= 0.05 + 1e-9);
    assert!((r.sigma_mount_yaw_deg - 0.018f64.to_degrees()).abs() <= 0.05 + 1e-9);
    assert!((vb - Vector3::new(12.0, 0.4, -0.05)).amax() < 1e-9);
    assert_eq!(r.flags, out.flags);
    for (a, b) in r.scores.iter().zip(out.scores.0) {
        assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6, "{a} vs {b}");
    }
    assert_eq!(
        (
            r.rejected_nonfinite,
            r.rejected_time,
            r.rejected_range,
            r.gap_count
        ),
        (1, 2, 4095, 7)
    );
}

#[test]
fn attitude_follows_the_oxts_convention() {
    let mut out = nav_output(Status::Running);
    for (yaw_deg, heading) in [(0.0, 90.0), (90.0, 0.0), (180.0, 270.0), (-90.0, 180.0)] {
        out.state.chi.rot = Rotation3::from_euler_angles(0.0, 0.0, f64::to_radians(yaw_deg));
        out.state.mount = Rotation3::identity();
        let (r, _) = encode_decode(&out, DetectorKind::Lstm);
        assert!(
            (r.heading_deg - heading).abs() < 0.006,
            "yaw {yaw_deg}: heading {}",
            r.heading_deg
        );
    }
    // Nose up in FLU is a negative rotation about y (left).
    out.state.chi.rot = Rotation3::from_euler_angles(0.1, -0.2, 0.0);
    out.state.mount = Rotation3::identity();
    let (r, _) = encode_decode(&out, DetectorKind::Lstm);
    assert!((r.pitch_deg - 0.2f64.to_degrees()).abs() < 0.006);
    assert!(
        (r.roll_deg - 0.1f64.to_degrees()).abs() < 0.006,
        "right side down positive"
    );
}

#[test]
fn initialising_sends_not_available_markers() {
    let mut out = nav_output(Status::Initialising);
    out.sigma = ErrVec::from_element(f64::INFINITY);
    let (r, frames) = encode_decode(&out, DetectorKind::Classical);
    assert!(!r.running);
    assert_eq!(r.detector, 4);
    assert!(r.position.iter().all(|x| x.is_nan()));
    assert!(r.velocity.iter().all(|x| x.is_nan()));
    assert!(r.heading_deg.is_nan() && r.slip_deg.is_none());
    assert!(r.sigma_heading_deg.is_nan());
    // PosLocalX raw = -2^31 (0x80000000, Intel) in bytes 2-5.
    assert_eq!(
        frames[NavMessage::PositionX.index()].data[2..6],
        [0x00, 0x00, 0x00, 0x80]
    );
}

#[test]
fn values_saturate_and_nan_becomes_the_marker() {
    let mut out = nav_output(Status::Running);
    out.state.chi.p = Vector3::new(1e12, -1e12, f64::NAN);
    out.state.chi.rot = Rotation3::identity();
    out.state.mount = Rotation3::identity();
    out.state.chi.v = Vector3::new(1000.0, 0.3, 0.0);
    out.scores = Scores([f32::NAN, 0.0, 2.0, -1.0]);
    let (r, _) = encode_decode(&out, DetectorKind::Oracle);
    assert!(
        (r.position.x - 2147483.647).abs() < 1e-6,
        "{}",
        r.position.x
    );
    assert!(
        (r.position.y + 2147483.647).abs() < 1e-6,
        "never the marker, never wrapped"
    );
    assert!(r.position.z.is_nan() && r.sigma_position.z.is_nan());
    assert!((r.velocity.x - 327.67).abs() < 1e-9);
    assert!(r.scores.iter().all(|s| s.is_nan()), "ScoresValid = 0");
    // Slow: slip not valid.
    out.state.chi.v = Vector3::new(0.5, 0.3, 0.0);
    let (r, _) = encode_decode(&out, DetectorKind::Oracle);
    assert_eq!(r.slip_deg, None);
}

#[test]
fn the_consumer_detects_corrupt_stale_and_lost_frames() {
    let db = db();
    let mut enc = NavEncoder::new(&db, NavEncoderConfig::default()).expect("encoder");
    let mut dec = NavDecoder::new(&db).expect("decoder");
    let out = nav_output(Status::Running);
    let c = counters();
    let push_all = |dec: &mut NavDecoder, frames: &[CanFrame]| {
        for f in frames {
            dec.push(f);
        }
    };
    let first = enc.encode(&out, &c, DetectorKind::Lstm);
    push_all(&mut dec, &first);
    // The same cycle again: stale.
    push_all(&mut dec, &first);
    assert_eq!(dec.counters().stale, NAV_FRAMES as u64);
    // A flipped bit: CRC error, the cycle does not complete.
    let mut second = enc.encode(&out, &c, DetectorKind::Lstm);
    second[NavMessage::Velocity.index()].data[3] ^= 0x10;
    push_all(&mut dec, &second);
    assert_eq!(dec.counters().crc_errors, 1);
    // A frame copied to another ID fails too (the ID is in the CRC).
    let mut third = enc.encode(&out, &c, DetectorKind::Lstm);
    let (sigma, att) = (NavMessage::VelocitySigma, NavMessage::Attitude);
    third[sigma.index()].id = third[att.index()].id;
    push_all(&mut dec, &third[..att.index()]);
    assert_eq!(dec.counters().crc_errors, 2);
    // Skip one cycle entirely, then the alive counter jumps by 2.
    let _lost = enc.encode(&out, &c, DetectorKind::Lstm);
    push_all(&mut dec, &enc.encode(&out, &c, DetectorKind::Lstm));
    assert!(
        dec.counters().lost >= NAV_FRAMES as u64,
        "{:?}",
        dec.counters()
    );
    assert_eq!(dec.counters().records, 2);
    assert_eq!(dec.counters().incomplete, 2);
    // Alive counters wrap at 16.
    for _ in 0..40 {
        push_all(&mut dec, &enc.encode(&out, &c, DetectorKind::Lstm));
    }
    assert_eq!(dec.counters().records, 42);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn imu_samples_round_trip_within_quantisation(
        g in proptest::array::uniform3(-30.0f64..30.0),
        a in proptest::array::uniform3(-120.0f64..120.0),
        t in 0.0f64..400000.0,
        counter in any::<u16>(),
    ) {
        let (mut enc, mut asm) = pair();
        enc.set_counter(counter as u64);
        let s = ImuSample::new(t, Vector3::from(g), Vector3::from(a));
        let out = samples_of(&mut asm, &frames_of(&mut enc, &s));
        prop_assert_eq!(out.len(), 1);
        prop_assert!((out[0].t - s.t).abs() <= 0.5e-4 + 1e-9);
        prop_assert!((out[0].gyro - s.gyro).amax() <= (0.03125f64).to_radians() + 1e-12);
        prop_assert!((out[0].acc - s.acc).amax() <= 1.0 / 512.0 + 1e-12);
    }

    #[test]
    fn nav_outputs_round_trip_within_quantisation(
        p in proptest::array::uniform3(-1.0e5f64..1.0e5),
        v in proptest::array::uniform3(-50.0f64..50.0),
        rpy in (-3.0f64..3.0, -1.4f64..1.4, -3.1f64..3.1),
    ) {
        let mut out = nav_output(Status::Running);
        out.state.chi.p = Vector3::from(p);
        out.state.chi.v = Vector3::from(v);
        out.state.chi.rot = Rotation3::from_euler_angles(rpy.0, rpy.1, rpy.2);
        out.state.mount = Rotation3::identity();
        let (r, _) = encode_decode(&out, DetectorKind::Amvd);
        prop_assert!((r.position - out.state.chi.p).amax() <= 0.0005 + 1e-6);
        prop_assert!((r.velocity - out.state.vehicle_velocity()).amax() <= 0.005 + 1e-9);
        let back = Rotation3::from_euler_angles(
            r.roll_pitch_yaw().0, r.roll_pitch_yaw().1, r.roll_pitch_yaw().2);
        // Each angle is within 0.005°; near ±90° pitch roll and yaw errors add up.
        prop_assert!(back.angle_to(&out.state.vehicle_attitude()) < 0.016f64.to_radians());
    }

    /// The harness of the `frames` fuzz target, as a property test: arbitrary frames never
    /// panic the assembler, and whatever it emits is finite and within the limits.
    #[test]
    fn arbitrary_frames_never_panic_or_emit_garbage(
        raw in proptest::collection::vec((0u32..0x800, any::<[u8; 8]>(), 0u8..=8), 0..200)
    ) {
        let (_, mut asm) = pair();
        let ids = [0x005, 0x032, 0x034];
        for (i, (id, data, len)) in raw.iter().enumerate() {
            // Mostly input IDs, so groups do complete.
            let id = if i % 4 == 0 { *id } else { ids[(*id as usize) % 3] };
            let f = CanFrame::new(id, false, &data[..*len as usize]).expect("frame");
            if let Outcome::Sample(s) = asm.push(&f, i as f64 * 1e-3) {
                prop_assert!(s.is_finite());
                prop_assert!(s.gyro.amax() <= 35.0 && s.acc.amax() <= 160.0);
            }
        }
    }
}
