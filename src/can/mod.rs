//! CAN: the DBC database and signal packing ([`dbc`]), the frame codecs between CAN frames and
//! the pipeline's `ImuSample` / `NavOutput` ([`codec`]), `candump -L` logs ([`log`]) and the
//! SocketCAN layer ([`socket`]).
//!
//! Everything but [`socket`] is pure (no socket, no clock): frames are the small [`CanFrame`]
//! value, so the same code runs on a log file, in tests and in the daemon.

pub mod codec;
pub mod dbc;
pub mod log;
pub mod socket;

/// The project's CAN database (`dbc/rinsw.dbc`), built in so a binary works without the file.
pub const RINSW_DBC: &str = include_str!("../../dbc/rinsw.dbc");

/// Largest 29-bit identifier.
pub const EXTENDED_ID_MASK: u32 = 0x1FFF_FFFF;
/// Largest 11-bit identifier.
pub const STANDARD_ID_MAX: u32 = 0x7FF;

/// One classical CAN data frame (0–8 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    /// 11-bit (standard) or 29-bit (extended) identifier, without flag bits.
    pub id: u32,
    pub extended: bool,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; 8],
    /// Number of payload bytes (the DLC), 0–8.
    pub len: u8,
}

impl CanFrame {
    /// A frame, or `None` if the identifier does not fit its format or the payload exceeds 8 bytes.
    pub fn new(id: u32, extended: bool, payload: &[u8]) -> Option<Self> {
        let max = if extended {
            EXTENDED_ID_MASK
        } else {
            STANDARD_ID_MAX
        };
        if id > max || payload.len() > 8 {
            return None;
        }
        let mut data = [0u8; 8];
        data[..payload.len()].copy_from_slice(payload);
        Some(Self {
            id,
            extended,
            data,
            len: payload.len() as u8,
        })
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(8)]
    }

    /// `0x032` for a standard ID, `0x18FEF100` for an extended one.
    pub fn id_hex(&self) -> String {
        id_hex(self.id, self.extended)
    }
}

/// Identifier as users write it: 3 hex digits (standard) or 8 (extended), with `0x`.
pub fn id_hex(id: u32, extended: bool) -> String {
    if extended {
        format!("0x{id:08X}")
    } else {
        format!("0x{id:03X}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_check_their_identifier_and_length() {
        assert!(CanFrame::new(0x7FF, false, &[1, 2]).is_some());
        assert!(CanFrame::new(0x800, false, &[]).is_none());
        assert!(CanFrame::new(0x1FFF_FFFF, true, &[0; 8]).is_some());
        assert!(CanFrame::new(0x2000_0000, true, &[]).is_none());
        assert!(CanFrame::new(0x10, false, &[0; 9]).is_none());
        let f = CanFrame::new(0x32, false, &[1, 2, 3]).expect("valid");
        assert_eq!(f.payload(), &[1, 2, 3]);
        assert_eq!(f.id_hex(), "0x032");
        assert_eq!(id_hex(0x18FE_F100, true), "0x18FEF100");
    }
}
