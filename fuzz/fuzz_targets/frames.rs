//! Frame decoding: arbitrary frames, classical and CAN FD, into the IMU assemblers (of the
//! built-in DBC and of a CAN FD IMU's DBC), the DBC decoders and the navigation decoder. Each
//! frame is a 4-byte header — ID (2 bytes, the top bit picks mostly-input IDs so groups
//! complete), flags (bit 0 extended, bit 1 CAN FD), DLC — then its payload bytes. Nothing may
//! panic, and whatever an assembler emits must be finite and within its limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rinsw::can::codec::assembler::{ImuAssembler, Outcome};
use rinsw::can::codec::config::CodecConfig;
use rinsw::can::codec::nav::NavDecoder;
use rinsw::can::dbc::Database;
use rinsw::can::{CanFrame, FdFlags, FD_LENGTHS};
use rinsw::config::Config;
use rinsw::nav::imu::ImuRange;
use rinsw::pipeline::InputLimits;
use std::sync::OnceLock;

fn db() -> &'static Database {
    static DB: OnceLock<Database> = OnceLock::new();
    DB.get_or_init(|| Database::builtin().expect("built-in DBC"))
}

/// The CAN FD IMU example (`dbc/examples/fd_imu.dbc`): one 32-byte message.
fn fd_db() -> &'static Database {
    static DB: OnceLock<Database> = OnceLock::new();
    DB.get_or_init(|| {
        Database::parse(include_str!("../../dbc/examples/fd_imu.dbc"), "fd_imu.dbc")
            .expect("FD IMU DBC")
    })
}

/// The `[can]` mapping of `config/examples/fd_imu.toml`.
fn fd_cfg() -> CodecConfig {
    Config::from_toml_str(include_str!("../../config/examples/fd_imu.toml"))
        .expect("the FD IMU example config")
        .can
}

fn check(asm: &mut ImuAssembler, range: &ImuRange, f: &CanFrame, t: f64) {
    match asm.push(f, t) {
        Outcome::Sample(s) => {
            assert!(s.is_finite(), "{s:?}");
            assert!(s.gyro.amax() <= range.max_gyro && s.acc.amax() <= range.max_acc);
        }
        Outcome::Rejected(r) => {
            let _ = asm.explain(&r);
        }
        _ => {}
    }
}

fuzz_target!(|data: &[u8]| {
    let (db, fd_db) = (db(), fd_db());
    let (cfg, fd_cfg) = (CodecConfig::default(), fd_cfg());
    let range = InputLimits::default().range();
    let (Ok(mut asm), Ok(mut fd_asm), Ok(mut nav)) = (
        ImuAssembler::new(db, &cfg, range),
        ImuAssembler::new(fd_db, &fd_cfg, range),
        NavDecoder::new(db),
    ) else {
        return;
    };
    let mut out = Vec::new();
    let mut rest = data;
    let mut i = 0;
    while let [s0, s1, flags, dlc, tail @ ..] = rest {
        let sel = u16::from_le_bytes([*s0, *s1]);
        let id = if sel & 0x8000 != 0 {
            [0x005, 0x032, 0x034, 0x600, 0x604, 0x610][(sel as usize & 0x7FFF) % 6]
        } else {
            (sel & 0x7FF) as u32
        };
        let extended = flags & 1 != 0;
        let fd = flags & 2 != 0;
        let len = if fd {
            FD_LENGTHS[(*dlc % 16) as usize]
        } else {
            (*dlc % 9) as usize
        };
        let n = len.min(tail.len());
        let (payload, next) = tail.split_at(n);
        let mut bytes = [0u8; 64];
        bytes[..n].copy_from_slice(payload);
        let frame = if fd {
            CanFrame::new_fd(
                id,
                extended,
                &bytes[..len],
                FdFlags::from_nibble(*flags >> 4),
            )
        } else {
            CanFrame::new(id, extended, &bytes[..len])
        };
        if let Some(f) = frame {
            let t = i as f64 * 1e-3;
            check(&mut asm, &range, &f, t);
            check(&mut fd_asm, &range, &f, t);
            let _ = db.decode(&f, &mut out);
            let _ = fd_db.decode(&f, &mut out);
            let _ = nav.push(&f);
        }
        rest = next;
        i += 1;
    }
});
