use super::*;
use proptest::prelude::*;

fn lay(start: u16, size: u8, order: ByteOrder) -> BitLayout {
    BitLayout { start, size, order }
}

#[test]
fn intel_known_vectors() {
    let s = SignalDef::integer("a", lay(0, 16, ByteOrder::Intel), true, 1.0, 0.0);
    let mut d = [0u8; 8];
    s.encode_raw(&mut d, Raw::Signed(-2)).expect("fits");
    assert_eq!(d[..2], [0xFE, 0xFF]);
    assert_eq!(s.raw(&d), Some(Raw::Signed(-2)));
    // 12 bits from bit 4: value 0xABC lands as byte0 high nibble C, byte1 0xAB.
    let s = SignalDef::integer("b", lay(4, 12, ByteOrder::Intel), false, 1.0, 0.0);
    let mut d = [0u8; 2];
    s.encode_raw(&mut d, Raw::Unsigned(0xABC)).expect("fits");
    assert_eq!(d, [0xC0, 0xAB]);
}

/// Motorola vectors worked out by hand from the DBC convention (start bit = MSB, numbered
/// byte*8 + bit, bit 7 = MSB of the byte; the signal runs towards bit 0, then on to bit 7 of
/// the next byte).
#[test]
fn motorola_known_vectors() {
    // 7|16@0: MSB = byte 0 bit 7, so the value is simply bytes 0-1 big endian.
    let s = SignalDef::integer("a", lay(7, 16, ByteOrder::Motorola), false, 1.0, 0.0);
    let mut d = [0u8; 8];
    s.encode_raw(&mut d, Raw::Unsigned(0x1234)).expect("fits");
    assert_eq!(d[..2], [0x12, 0x34]);
    // 3|12@0- (Toyota STEER_ANGLE): top 4 bits in byte 0 bits 3..0, low 8 bits in byte 1.
    let s = SignalDef::integer("b", lay(3, 12, ByteOrder::Motorola), true, 1.5, 0.0);
    let mut d = [0u8; 8];
    s.encode_raw(&mut d, Raw::Signed(0x5BC)).expect("fits");
    assert_eq!(d[..2], [0x05, 0xBC]);
    let mut d = [0xF0u8, 0, 0, 0, 0, 0, 0, 0];
    s.encode_raw(&mut d, Raw::Signed(-1)).expect("fits");
    assert_eq!(
        d[..2],
        [0xFF, 0xFF],
        "upper nibble of byte 0 untouched (was F)"
    );
    assert_eq!(s.decode(&d), Some(-1.5));
    // 13|14@0: MSB = byte 1 bit 5; 6 bits in byte 1 (bits 5..0), 8 bits in byte 2.
    let s = SignalDef::integer("c", lay(13, 14, ByteOrder::Motorola), false, 1.0, 0.0);
    let mut d = [0u8; 3];
    s.encode_raw(&mut d, Raw::Unsigned(0x2001)).expect("fits");
    assert_eq!(d, [0x00, 0x20, 0x01]);
    // 1|10@0+ (Toyota KINEMATICS.YAW_RATE): 2 bits in byte 0, 8 in byte 1.
    let s = SignalDef::integer("y", lay(1, 10, ByteOrder::Motorola), false, 0.244, -125.0);
    let d = [0x02u8, 0x00];
    assert_eq!(s.raw(&d), Some(Raw::Unsigned(512)));
    assert!((s.decode(&d).expect("fits") - (512.0 * 0.244 - 125.0)).abs() < 1e-12);
    // A 64-bit Motorola signal that starts mid-byte spans 9 bytes.
    let s = SignalDef::integer("w", lay(3, 64, ByteOrder::Motorola), false, 1.0, 0.0);
    assert_eq!(s.layout.bytes_needed(), Some(9));
    let mut d = [0u8; 9];
    s.encode_raw(&mut d, Raw::Unsigned(u64::MAX)).expect("fits");
    assert_eq!(d, [0x0F, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xF0]);
}

#[test]
fn a_signal_beyond_the_payload_is_not_read_or_written() {
    let s = SignalDef::integer("a", lay(56, 16, ByteOrder::Intel), false, 1.0, 0.0);
    assert_eq!(s.raw(&[0u8; 8]), None);
    assert_eq!(
        s.encode_raw(&mut [0u8; 8], Raw::Unsigned(1)),
        Err(EncodeError::DoesNotFit)
    );
}

#[test]
fn encoding_saturates_instead_of_wrapping() {
    let mut s = SignalDef::integer("v", lay(0, 16, ByteOrder::Intel), true, 0.01, 0.0);
    let mut d = [0u8; 2];
    assert_eq!(s.encode(&mut d, 1e6, Saturation::Raw), Ok(true));
    assert_eq!(s.raw(&d), Some(Raw::Signed(32767)));
    assert_eq!(
        s.encode(&mut d, f64::NEG_INFINITY, Saturation::Raw),
        Ok(true)
    );
    assert_eq!(s.raw(&d), Some(Raw::Signed(-32768)));
    assert_eq!(
        s.encode(&mut d, f64::NAN, Saturation::Raw),
        Err(EncodeError::NonFinite)
    );
    s.min = -100.0;
    s.max = 100.0;
    assert_eq!(s.encode(&mut d, 150.0, Saturation::Range), Ok(true));
    assert_eq!(s.decode(&d), Some(100.0));
    assert_eq!(s.encode(&mut d, 12.34, Saturation::Range), Ok(false));
    assert!((s.decode(&d).expect("fits") - 12.34).abs() < 1e-9);
    assert_eq!(
        s.encode_raw(&mut d, Raw::Signed(40000)),
        Err(EncodeError::RawOutOfRange)
    );
}

const FLOATS: &str = r#"VERSION ""
NS_ :
BS_:
BU_: A
BO_ 100 Floats: 12 A
 SG_ F32 : 0|32@1- (1,0) [0|0] "" A
 SG_ F64 : 39|64@0- (2,1) [0|0] "" A
SIG_VALTYPE_ 100 F32 : 1;
SIG_VALTYPE_ 100 F64 : 2;
"#;

#[test]
fn ieee_floats_follow_sig_valtype() {
    let db = Database::parse(FLOATS, "floats.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let m = db.message(100, false).expect("message");
    let f32s = m.signal("F32").expect("signal");
    let f64s = m.signal("F64").expect("signal");
    assert_eq!(f32s.kind, ValueKind::F32);
    assert_eq!(f64s.kind, ValueKind::F64);
    let mut d = vec![0u8; 12];
    f32s.encode(&mut d, 1.5, Saturation::Raw).expect("fits");
    assert_eq!(d[..4], [0x00, 0x00, 0xC0, 0x3F]);
    f64s.encode(&mut d, 7.0, Saturation::Raw).expect("fits");
    // raw = (7 - 1) / 2 = 3.0 = 0x4008000000000000, big endian from byte 4.
    assert_eq!(d[4..12], [0x40, 0x08, 0, 0, 0, 0, 0, 0]);
    assert_eq!(f64s.decode(&d), Some(7.0));
    // A NaN payload decodes to NaN: a decoder sees it, nothing hides it.
    f32s.encode_raw(&mut d, Raw::Float(f64::NAN)).expect("fits");
    assert!(f32s.decode(&d).expect("fits").is_nan());
}

#[test]
fn a_float_signal_of_the_wrong_size_is_dropped_with_a_warning() {
    let text = FLOATS.replace("F32 : 0|32@1-", "F32 : 0|16@1-");
    let db = Database::parse(&text, "bad.dbc").expect("parses");
    assert!(db.message(100, false).expect("m").signal("F32").is_none());
    assert!(
        db.warnings.iter().any(|w| w.contains("F32")),
        "{:?}",
        db.warnings
    );
}

const MUX: &str = r#"VERSION ""
NS_ :
BS_:
BU_: A
BO_ 200 Muxed: 8 A
 SG_ Mode M : 0|8@1+ (1,0) [0|255] "" A
 SG_ Common : 8|8@1+ (1,0) [0|255] "" A
 SG_ A0 m0 : 16|16@1+ (1,0) [0|0] "" A
 SG_ B1 m1 : 16|16@1- (0.5,0) [0|0] "" A
 SG_ Sub m2M : 16|8@1+ (1,0) [0|255] "" A
 SG_ Deep m2 : 24|8@1+ (1,0) [0|255] "" A
BO_ 201 Ext: 8 A
 SG_ Sel M : 0|8@1+ (1,0) [0|255] "" A
 SG_ Ranged m5 : 8|8@1+ (1,0) [0|255] "" A
SG_MUL_VAL_ 201 Ranged Sel 3-7, 10-10;
VAL_ 200 Mode 0 "ModeA" 1 "ModeB" 2 "ModeC" ;
"#;

fn active_names(db: &Database, id: u32, data: &[u8]) -> Vec<String> {
    let m = db.message(id, false).expect("message");
    let mut out = Vec::new();
    m.decode_into(data, &mut out);
    out.iter()
        .map(|d| m.signals[d.signal].name.to_string())
        .collect()
}

#[test]
fn only_the_signals_of_the_current_multiplexer_value_are_decoded() {
    let db = Database::parse(MUX, "mux.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    assert_eq!(
        active_names(&db, 200, &[0, 1, 2, 3, 0, 0, 0, 0]),
        ["Mode", "Common", "A0"]
    );
    assert_eq!(
        active_names(&db, 200, &[1, 1, 2, 3, 0, 0, 0, 0]),
        ["Mode", "Common", "B1"]
    );
    assert_eq!(
        active_names(&db, 200, &[2, 1, 2, 3, 0, 0, 0, 0]),
        ["Mode", "Common", "Sub", "Deep"]
    );
    assert_eq!(
        active_names(&db, 200, &[9, 1, 2, 3, 0, 0, 0, 0]),
        ["Mode", "Common"]
    );
    // Extended multiplexing: SG_MUL_VAL_ ranges win over the m5 of the signal line.
    assert_eq!(
        active_names(&db, 201, &[5, 1, 0, 0, 0, 0, 0, 0]),
        ["Sel", "Ranged"]
    );
    assert_eq!(
        active_names(&db, 201, &[10, 1, 0, 0, 0, 0, 0, 0]),
        ["Sel", "Ranged"]
    );
    assert_eq!(active_names(&db, 201, &[8, 1, 0, 0, 0, 0, 0, 0]), ["Sel"]);
    let mode = db
        .message(200, false)
        .and_then(|m| m.signal("Mode"))
        .expect("Mode");
    assert!(mode.is_enum());
    assert_eq!(mode.choice(1), Some("ModeB"));
}

const IDS: &str = r#"VERSION ""
NS_ :
BS_:
BU_: A
BO_ 2364540158 EEC1: 8 A
 SG_ Speed : 24|16@1+ (0.125,0) [0|8031.875] "rpm" A
BO_ 3000 NoFlag: 8 A
 SG_ X : 0|8@1+ (1,0) [0|255] "" A
BO_ 1073743490 Bit30: 8 A
 SG_ Y : 0|8@1+ (1,0) [0|255] "" A
BO_ 1666 Real682: 8 A
 SG_ Z : 0|8@1+ (1,0) [0|255] "" A
BO_ 3221225472 VECTOR__INDEPENDENT_SIG_MSG: 0 Vector__XXX
 SG_ Orphan : 0|8@1+ (1,0) [0|255] "" A
"#;

#[test]
fn identifiers_extended_unflagged_and_impossible() {
    let db = Database::parse(IDS, "ids.dbc").expect("parses");
    let eec1 = db
        .message(0x0CF0_04FE, true)
        .expect("extended, flag masked");
    assert_eq!(&*eec1.name, "EEC1");
    assert!(db.message(0x0CF0_04FE, false).is_none());
    assert_eq!(
        db.message(3000, true).map(|m| &*m.name),
        Some("NoFlag"),
        "29-bit ID written without the flag"
    );
    // 0x40000682 is no CAN ID: skipped, not truncated onto the real 0x682.
    assert_eq!(db.message(0x682, false).map(|m| &*m.name), Some("Real682"));
    assert!(db.message_by_name("Bit30").is_none());
    assert!(db.message_by_name("VECTOR__INDEPENDENT_SIG_MSG").is_none());
    assert_eq!(db.messages.len(), 3);
    assert!(db.warnings.iter().any(|w| w.contains("Bit30")));
    assert!(db.warnings.iter().any(|w| w.contains("NoFlag")));
}

#[test]
fn malformed_dbc_text_is_an_error_with_line_and_column() {
    let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 12x Broken: 8 A\n";
    let e = Database::parse(text, "broken.dbc").expect_err("must fail");
    let msg = e.to_string();
    assert!(matches!(e, DbcError::Syntax { line: 5, .. }), "{msg}");
    assert!(msg.starts_with("broken.dbc:5:"), "{msg}");
    assert!(msg.contains("BO_ 12x"), "{msg}");
    // Empty text, binary junk: errors, no panic.
    for junk in ["", "\u{0}\u{1}\u{2}", "BO_", "SG_ x : 1|2@3+ (a,b)"] {
        let _ = Database::parse(junk, "junk.dbc");
    }
}

#[test]
fn windows_1252_text_loads() {
    let mut bytes = FLOATS
        .replace("\"\" A\n SG_ F64", "\"\u{0}\" A\n SG_ F64")
        .into_bytes();
    // Put a cp1252 degree sign (0xB0, invalid UTF-8) into a unit.
    let pos = bytes.iter().position(|b| *b == 0).expect("marker");
    bytes[pos] = 0xB0;
    let db = Database::from_bytes(&bytes, "cp1252.dbc").expect("loads as cp1252");
    let s = db
        .message(100, false)
        .and_then(|m| m.signal("F32"))
        .expect("signal");
    assert_eq!(s.unit, "°");
}

#[test]
fn wrong_dlc_is_a_typed_error_naming_frame_database_and_message() {
    let db = Database::builtin().expect("built-in DBC");
    let f = CanFrame::new(0x32, false, &[0; 6]).expect("frame");
    let mut out = Vec::new();
    let e = db.decode(&f, &mut out).expect_err("dlc 6");
    assert_eq!(
        e.to_string(),
        "frame 0x032 dlc 6, expected 8 (dbc/rinsw.dbc RateOfTurn)"
    );
    let f = CanFrame::new(0x7AB, false, &[0; 8]).expect("frame");
    assert!(matches!(
        db.decode(&f, &mut out),
        Err(FrameError::UnknownId { id: 0x7AB, .. })
    ));
}

#[test]
fn rinsw_dbc_is_complete_and_documented() {
    let db = Database::builtin().expect("built-in DBC");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    assert_eq!(db.messages.len(), 14);
    for m in &db.messages {
        assert!(!m.extended && m.id <= 0x7FF);
        assert_eq!(m.size, 8, "{}", m.name);
        assert!(m.comment.is_some(), "{} has no CM_", m.name);
        for s in &m.signals {
            assert!(s.comment.is_some(), "{}.{} has no CM_", m.name, s.name);
        }
        if m.id >= 0x600 {
            assert!(m.signal("Crc").is_some() && m.signal("AliveCounter").is_some());
        }
    }
    let det = db
        .message_by_name("NavStatus")
        .and_then(|m| m.signal("Detector"))
        .expect("Detector");
    assert_eq!(det.choice(2), Some("Lstm"));
    // The scaling the DBC comments promise.
    let gyr = db
        .message_by_name("RateOfTurn")
        .and_then(|m| m.signal("gyrX"))
        .expect("gyrX");
    assert!((32767.0 * gyr.factor).to_radians() > 35.0);
}

fn layout_strategy() -> impl Strategy<Value = (BitLayout, bool)> {
    (1u8..=64, any::<bool>(), any::<bool>(), any::<u16>()).prop_map(
        |(size, motorola, signed, seed)| {
            // Any start bit that keeps the signal inside 8 bytes.
            let order = if motorola {
                ByteOrder::Motorola
            } else {
                ByteOrder::Intel
            };
            let starts: Vec<u16> = (0..64u16)
                .filter(|s| lay(*s, size, order).fits(8))
                .collect();
            let start = starts[seed as usize % starts.len()];
            (lay(start, size, order), signed)
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn integer_round_trip_any_layout(
        (layout, signed) in layout_strategy(),
        bits in any::<u64>(),
        background in any::<[u8; 8]>(),
    ) {
        let s = SignalDef::integer("s", layout, signed, 1.0, 0.0);
        let (lo, hi) = s.raw_range();
        let span = (hi - lo + 1) as u128;
        let v = lo + ((bits as u128) % span) as i128;
        let raw = if signed { Raw::Signed(v as i64) } else { Raw::Unsigned(v as u64) };
        let mut d = background;
        s.encode_raw(&mut d, raw).expect("fits");
        prop_assert_eq!(s.raw(&d), Some(raw));
        // Every bit outside the signal is untouched.
        let mut mask = [0u8; 8];
        layout.insert(&mut mask, u64::MAX).expect("fits");
        for i in 0..8 {
            prop_assert_eq!(d[i] & !mask[i], background[i] & !mask[i]);
        }
        prop_assert_eq!(mask.iter().map(|b| b.count_ones()).sum::<u32>(), layout.size as u32);
    }

    #[test]
    fn physical_round_trip_with_factor_and_offset(
        (layout, signed) in layout_strategy().prop_filter("≤ 40 bits stay exact through f64 scaling", |(l, _)| l.size <= 40),
        frac in 0.0f64..1.0,
        factor_exp in -6i32..3,
        offset in -1000.0f64..1000.0,
    ) {
        let factor = 10f64.powi(factor_exp) * 0.5;
        let s = SignalDef::integer("s", layout, signed, factor, offset);
        let (lo, hi) = s.raw_range();
        let raw = lo + ((hi - lo) as f64 * frac) as i128;
        let value = raw as f64 * factor + offset;
        let mut d = [0u8; 8];
        let saturated = s.encode(&mut d, value, Saturation::Raw).expect("fits");
        prop_assert!(!saturated);
        let back = s.raw(&d).and_then(|r| r.as_i128()).expect("fits");
        prop_assert_eq!(back, raw);
    }

    #[test]
    fn float_round_trip(v in any::<f64>(), w in any::<f32>(), motorola in any::<bool>()) {
        let order = if motorola { ByteOrder::Motorola } else { ByteOrder::Intel };
        let start64 = if motorola { 7 } else { 0 };
        let mut s64 = SignalDef::integer("d", lay(start64, 64, order), true, 1.0, 0.0);
        s64.kind = ValueKind::F64;
        let mut d = [0u8; 8];
        s64.encode_raw(&mut d, Raw::Float(v)).expect("fits");
        match s64.raw(&d) {
            Some(Raw::Float(x)) => prop_assert_eq!(x.to_bits(), v.to_bits()),
            other => prop_assert!(false, "{:?}", other),
        }
        let start32 = if motorola { 39 } else { 32 };
        let mut s32 = SignalDef::integer("f", lay(start32, 32, order), true, 1.0, 0.0);
        s32.kind = ValueKind::F32;
        s32.encode_raw(&mut d, Raw::Float(w as f64)).expect("fits");
        match s32.raw(&d) {
            Some(Raw::Float(x)) => prop_assert_eq!((x as f32).to_bits(), w.to_bits()),
            other => prop_assert!(false, "{:?}", other),
        }
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        let _ = Database::parse(&text, "fuzz.dbc");
    }
}

/// Every combination of factor sign, offset, signedness and byte order decodes to
/// `raw * factor + offset`, with raw values worked out by hand.
#[test]
fn negative_factors_and_offsets_in_every_combination() {
    const TEXT: &str = r#"VERSION ""
BU_: ECU
BO_ 291 Mix: 8 ECU
 SG_ Temperature : 3|12@0+ (-0.01,4100) [4070|4100] "degK" ECU
 SG_ IntelNegSigned : 16|8@1- (-2,0) [0|0] "" ECU
 SG_ IntelNegOffset : 24|8@1+ (-0.5,-10) [0|0] "" ECU
 SG_ MotoNegSigned : 39|8@0- (-0.25,3) [0|0] "" ECU
 SG_ MotoPosNegOffset : 47|8@0+ (0.5,-100) [0|0] "" ECU
 SG_ IntelPos : 48|16@1- (0.1,5) [0|0] "" ECU
VAL_ 291 IntelNegOffset 0 "Zero" 1 "One" ;
"#;
    let db = Database::parse(TEXT, "mix.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let m = db.message(0x123, false).expect("message");
    // Temperature: byte 0 low nibble 0x9, byte 1 0x31 → raw 0x931 = 2353.
    // IntelNegSigned: 0xFE = -2. IntelNegOffset: 0x04 = 4 (it has a VAL_ table).
    // MotoNegSigned: 0x80 = -128. MotoPosNegOffset: 0x0A = 10. IntelPos: 0x8000 = -32768.
    let data = [0x09, 0x31, 0xFE, 0x04, 0x80, 0x0A, 0x00, 0x80];
    let mut out = Vec::new();
    m.decode_into(&data, &mut out);
    let v = |name: &str| {
        let i = m.signal_index(name).expect("signal");
        out.iter().find(|d| d.signal == i).expect("decoded").value
    };
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(
        close(v("Temperature"), 4100.0 - 0.01 * 2353.0),
        "{}",
        v("Temperature")
    );
    assert!(close(v("IntelNegSigned"), 4.0));
    assert!(
        close(v("IntelNegOffset"), -12.0),
        "an enumerated signal is scaled too"
    );
    assert!(close(v("MotoNegSigned"), 35.0));
    assert!(close(v("MotoPosNegOffset"), -95.0));
    assert!(close(v("IntelPos"), -3276.8 + 5.0));
    // Encoding inverts it, negative factor included.
    let t = m.signal("Temperature").expect("signal");
    let mut d = [0u8; 8];
    t.encode(&mut d, 4076.47, Saturation::Range).expect("fits");
    assert_eq!(t.raw(&d), Some(Raw::Unsigned(2353)));
}

const FD_TEXT: &str = r#"VERSION ""
BU_: ECU
BO_ 1552 FdFlagged: 8 ECU
 SG_ A : 0|8@1+ (1,0) [0|0] "" ECU
BO_ 2147484177 FdLongExt: 10 ECU
 SG_ B : 60|16@1+ (1,0) [0|0] "" ECU
BO_ 1553 FdSixtyFour: 64 ECU
 SG_ Last : 504|8@1+ (1,0) [0|0] "" ECU
 SG_ Moto : 63|16@0- (1,0) [0|0] "" ECU
BO_ 1554 Classic: 8 ECU
 SG_ C : 0|8@1+ (1,0) [0|0] "" ECU
BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";
BA_DEF_DEF_ "VFrameFormat" "StandardCAN";
BA_ "VFrameFormat" BO_ 1552 14;
BA_ "VFrameFormat" BO_ 2147484177 15;
"#;

#[test]
fn can_fd_messages_by_frame_format_or_size() {
    let db = Database::parse(FD_TEXT, "fd.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let fd = |name: &str| {
        let m = db.message_by_name(name).expect("message");
        (m.fd, m.size, m.frame_len())
    };
    assert_eq!(fd("FdFlagged"), (true, 8, 8), "VFrameFormat StandardCAN_FD");
    assert_eq!(
        fd("FdLongExt"),
        (true, 10, 12),
        "10 bytes travel in a 12-byte FD frame"
    );
    assert_eq!(fd("FdSixtyFour"), (true, 64, 64));
    assert_eq!(
        fd("Classic"),
        (false, 8, 8),
        "the default format is classical"
    );
    // A 64-byte frame decodes its last byte and a big-endian signal across bytes 7 and 8.
    let mut payload = [0u8; 64];
    payload[63] = 0xAB;
    payload[7] = 0xFF;
    payload[8] = 0xFE;
    let frame =
        CanFrame::new_fd(1553, false, &payload, crate::can::FdFlags::default()).expect("frame");
    let mut out = Vec::new();
    let m = db.decode(&frame, &mut out).expect("decodes");
    let v: Vec<f64> = out.iter().map(|d| d.value).collect();
    assert_eq!(
        (&*m.name, v.as_slice()),
        ("FdSixtyFour", &[171.0, -2.0][..])
    );
    // The 10-byte message: a 12-byte frame is right, a 10-byte one cannot be sent on FD.
    let ext = db.message_by_name("FdLongExt").expect("message");
    let f12 = CanFrame::new_fd(ext.id, true, &[0x11; 12], Default::default()).expect("frame");
    assert!(db.check_dlc(ext, &f12).is_ok());
    let f8 = CanFrame::new_fd(ext.id, true, &[0x11; 8], Default::default()).expect("frame");
    assert!(matches!(
        db.check_dlc(ext, &f8),
        Err(FrameError::Dlc { expected: 12, .. })
    ));
    assert!(
        db.decode(&f8, &mut out).is_err(),
        "shorter than the message"
    );
}

#[test]
fn long_names_replace_the_truncated_ones_and_both_are_found() {
    const TEXT: &str = r#"VERSION ""
BU_: EngineControlModuleWithAVeryLo
BO_ 100 VehicleDynamicsMessageWithAVery: 8 EngineControlModuleWithAVeryLo
 SG_ LongitudinalAccelerationOfTheVe : 0|16@1- (0.01,0) [0|0] "m/s^2" Vector__XXX
 SG_ Short : 16|8@1+ (1,0) [0|0] "" Vector__XXX
BA_DEF_ BO_ "SystemMessageLongSymbol" STRING ;
BA_DEF_ SG_ "SystemSignalLongSymbol" STRING ;
BA_DEF_ BU_ "SystemNodeLongSymbol" STRING ;
BA_DEF_DEF_ "SystemMessageLongSymbol" "";
BA_DEF_DEF_ "SystemSignalLongSymbol" "";
BA_DEF_DEF_ "SystemNodeLongSymbol" "";
BA_ "SystemNodeLongSymbol" BU_ EngineControlModuleWithAVeryLo "EngineControlModuleWithAVeryLongName";
BA_ "SystemMessageLongSymbol" BO_ 100 "VehicleDynamicsMessageWithAVeryLongName";
BA_ "SystemSignalLongSymbol" SG_ 100 LongitudinalAccelerationOfTheVe "LongitudinalAccelerationOfTheVehicle";
"#;
    let db = Database::parse(TEXT, "long.dbc").expect("parses");
    assert!(db.warnings.is_empty(), "{:?}", db.warnings);
    let m = db.message(100, false).expect("message");
    assert_eq!(&*m.name, "VehicleDynamicsMessageWithAVeryLongName");
    assert_eq!(
        m.short_name.as_deref(),
        Some("VehicleDynamicsMessageWithAVery")
    );
    assert_eq!(
        m.transmitter.as_deref(),
        Some("EngineControlModuleWithAVeryLongName")
    );
    let s = &m.signals[0];
    assert_eq!(&*s.name, "LongitudinalAccelerationOfTheVehicle");
    assert_eq!(
        s.short_name.as_deref(),
        Some("LongitudinalAccelerationOfTheVe")
    );
    assert_eq!(
        (&*m.signals[1].name, m.signals[1].short_name.is_none()),
        ("Short", true)
    );
    // Either name finds the message and the signal (a config may use either).
    for name in [
        "VehicleDynamicsMessageWithAVeryLongName",
        "VehicleDynamicsMessageWithAVery",
    ] {
        let found = db.message_by_name(name).expect("by name");
        assert_eq!(
            found.signal_index("LongitudinalAccelerationOfTheVe"),
            Some(0)
        );
        assert_eq!(
            found.signal_index("LongitudinalAccelerationOfTheVehicle"),
            Some(0)
        );
    }
}

#[test]
fn a_signal_that_cannot_fit_is_named_with_file_and_line_and_not_decoded() {
    const TEXT: &str = "VERSION \"\"\nBU_: ECU\nBO_ 291 Msg: 8 ECU\n SG_ Ok : 0|8@1+ (1,0) [0|0] \"\" ECU\n SG_ Huge : 0|99@1+ (1,0) [0|0] \"\" ECU\n SG_ Beyond : 60|8@1+ (1,0) [0|0] \"\" ECU\n SG_ MotoBeyond : 59|8@0+ (1,0) [0|0] \"\" ECU\n";
    let db = Database::parse(TEXT, "fit.dbc").expect("parses");
    let m = db.message(0x123, false).expect("message");
    let names: Vec<&str> = m.signals.iter().map(|s| &*s.name).collect();
    assert_eq!(names, ["Ok"], "the signals that cannot fit are left out");
    assert_eq!(db.warnings.len(), 3, "{:?}", db.warnings);
    for (w, (line, sig)) in
        db.warnings
            .iter()
            .zip([(5, "Msg.Huge"), (6, "Msg.Beyond"), (7, "Msg.MotoBeyond")])
    {
        assert!(
            w.starts_with(&format!("fit.dbc:{line}: signal {sig}:")) && w.ends_with("not decoded"),
            "{w}"
        );
    }
}

/// A name that is one signal's full name and another's short name finds the full one.
#[test]
fn a_full_name_wins_over_a_short_one() {
    const TEXT: &str = r#"VERSION ""
BU_: ECU
BO_ 100 M: 8 ECU
 SG_ Speed : 0|8@1+ (1,0) [0|0] "" ECU
 SG_ SpeedOfTheRearAxleWithALongNa : 8|8@1+ (1,0) [0|0] "" ECU
BA_DEF_ SG_ "SystemSignalLongSymbol" STRING ;
BA_DEF_DEF_ "SystemSignalLongSymbol" "";
BA_ "SystemSignalLongSymbol" SG_ 100 Speed "SpeedOfTheFrontAxle";
BA_ "SystemSignalLongSymbol" SG_ 100 SpeedOfTheRearAxleWithALongNa "Speed";
"#;
    let db = Database::parse(TEXT, "names.dbc").expect("parses");
    let m = db.message(100, false).expect("message");
    assert_eq!(
        m.signal_index("Speed"),
        Some(1),
        "the full name 'Speed', not the short one"
    );
    assert_eq!(m.signal_index("SpeedOfTheFrontAxle"), Some(0));
    assert_eq!(m.signal_index("SpeedOfTheRearAxleWithALongNa"), Some(1));
}
