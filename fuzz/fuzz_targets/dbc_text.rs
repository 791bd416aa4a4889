//! DBC loading: arbitrary bytes as a DBC file. Loading may fail but never panic; when it loads,
//! every message is decoded from, and every signal encoded into, payloads built from the input,
//! so the bit packing meets whatever layouts the text declares; and a frame of each message's
//! frame length (CAN FD for FD messages) goes through the database's decoder.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rinsw::can::dbc::{Database, Saturation};
use rinsw::can::CanFrame;

fuzz_target!(|data: &[u8]| {
    let Ok(db) = Database::from_bytes(data, "fuzz.dbc") else {
        return;
    };
    let mut out = Vec::new();
    let tail = &data[data.len().saturating_sub(64)..];
    for m in &db.messages {
        let mut payload = vec![0u8; m.size];
        for (p, b) in payload.iter_mut().zip(tail.iter().cycle()) {
            *p = *b;
        }
        let mut framed = [0u8; 64];
        let n = m.frame_len().min(64);
        for (p, b) in framed[..n]
            .iter_mut()
            .zip(payload.iter().chain(tail.iter().cycle()))
        {
            *p = *b;
        }
        let frame = if m.fd {
            CanFrame::new_fd(m.id, m.extended, &framed[..n], Default::default())
        } else {
            CanFrame::new(m.id, m.extended, &framed[..n])
        };
        if let Some(f) = frame {
            let _ = db.decode(&f, &mut out);
        }
        m.decode_into(&payload, &mut out);
        for d in &out {
            let s = &m.signals[d.signal];
            let _ = s.encode(&mut payload, d.value, Saturation::Range);
            let _ = s.encode_raw(&mut payload, d.raw);
        }
        for s in &m.signals {
            for v in [0.0, -1.0, 1e300, f64::NAN, f64::INFINITY, s.min, s.max] {
                let _ = s.encode(&mut payload, v, Saturation::Raw);
            }
        }
    }
});
