//! CAN: the DBC database and signal packing ([`dbc`]), the frame codecs between CAN frames and
//! the pipeline's `ImuSample` / `NavOutput` ([`codec`]), `candump -L` logs ([`log`]) and the
//! SocketCAN layer ([`socket`]).
//!
//! Everything but [`socket`] is pure (no socket, no clock): frames are the small [`CanFrame`]
//! value (classical CAN or CAN FD), so the same code runs on a log file, in tests and in the daemon.

pub mod codec;
pub mod dbc;
pub mod log;
pub mod socket;

/// Largest 29-bit identifier.
pub const EXTENDED_ID_MASK: u32 = 0x1FFF_FFFF;
/// Largest 11-bit identifier.
pub const STANDARD_ID_MAX: u32 = 0x7FF;

/// Largest payload of a frame: 64 bytes (CAN FD); classical CAN carries at most 8.
pub const MAX_PAYLOAD: usize = 64;

/// The payload lengths a CAN FD frame can have (its DLC codes 0–15).
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The shortest CAN FD payload that holds `n` bytes (`None` above 64): a DBC message of 10 bytes
/// travels in a 12-byte frame.
pub fn fd_len(n: usize) -> Option<usize> {
    FD_LENGTHS.iter().copied().find(|&l| l >= n)
}

/// The two flags of a CAN FD frame (candump's flags nibble: BRS = 1, ESI = 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FdFlags {
    /// Bit rate switch: the data phase runs at the data bit rate.
    pub brs: bool,
    /// Error state indicator: the sender is error passive.
    pub esi: bool,
}

impl FdFlags {
    /// The flags nibble as candump writes it.
    pub fn nibble(self) -> u8 {
        self.brs as u8 | (self.esi as u8) << 1
    }

    /// From candump's flags nibble (other bits, such as the kernel's FDF marker 4, are ignored).
    pub fn from_nibble(n: u8) -> Self {
        Self {
            brs: n & 1 != 0,
            esi: n & 2 != 0,
        }
    }
}

/// One CAN data frame: classical (0–8 bytes) or CAN FD (0–64 bytes, `fd` set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    /// 11-bit (standard) or 29-bit (extended) identifier, without flag bits.
    pub id: u32,
    pub extended: bool,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; MAX_PAYLOAD],
    /// Number of payload bytes: 0–8 for classical CAN, one of [`FD_LENGTHS`] for CAN FD.
    pub len: u8,
    /// `Some` for a CAN FD frame.
    pub fd: Option<FdFlags>,
}

impl CanFrame {
    /// A classical frame, or `None` if the identifier does not fit its format or the payload
    /// exceeds 8 bytes.
    pub fn new(id: u32, extended: bool, payload: &[u8]) -> Option<Self> {
        if payload.len() > 8 {
            return None;
        }
        Self::build(id, extended, payload, None)
    }

    /// A CAN FD frame, or `None` if the identifier does not fit its format or the payload's
    /// length is not one of [`FD_LENGTHS`].
    pub fn new_fd(id: u32, extended: bool, payload: &[u8], flags: FdFlags) -> Option<Self> {
        if !FD_LENGTHS.contains(&payload.len()) {
            return None;
        }
        Self::build(id, extended, payload, Some(flags))
    }

    fn build(id: u32, extended: bool, payload: &[u8], fd: Option<FdFlags>) -> Option<Self> {
        let max = if extended {
            EXTENDED_ID_MASK
        } else {
            STANDARD_ID_MAX
        };
        if id > max {
            return None;
        }
        let mut data = [0u8; MAX_PAYLOAD];
        data[..payload.len()].copy_from_slice(payload);
        Some(Self {
            id,
            extended,
            data,
            len: payload.len() as u8,
            fd,
        })
    }

    /// An all-zero classical frame (a placeholder in fixed-size arrays).
    pub const fn blank() -> Self {
        Self {
            id: 0,
            extended: false,
            data: [0; MAX_PAYLOAD],
            len: 0,
            fd: None,
        }
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(MAX_PAYLOAD)]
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
        let flags = FdFlags {
            brs: true,
            esi: false,
        };
        assert!(CanFrame::new_fd(0x10, false, &[0; 12], flags).is_some());
        assert!(CanFrame::new_fd(0x10, false, &[0; 10], flags).is_none());
        assert!(CanFrame::new_fd(0x10, false, &[0; 65], flags).is_none());
        let f = CanFrame::new_fd(0x1FFF_FFFF, true, &[7; 64], flags).expect("valid");
        assert_eq!((f.payload().len(), f.fd), (64, Some(flags)));
        assert_eq!(FdFlags::from_nibble(flags.nibble()), flags);
        assert_eq!(
            FdFlags::from_nibble(0x5),
            flags,
            "the kernel's FDF bit 4 is no flag of ours"
        );
        assert_eq!(
            [0, 8, 9, 10, 13, 33, 64, 65].map(fd_len),
            [
                Some(0),
                Some(8),
                Some(12),
                Some(12),
                Some(16),
                Some(48),
                Some(64),
                None
            ]
        );
        let f = CanFrame::new(0x32, false, &[1, 2, 3]).expect("valid");
        assert_eq!(f.payload(), &[1, 2, 3]);
        assert_eq!(f.id_hex(), "0x032");
        assert_eq!(id_hex(0x18FE_F100, true), "0x18FEF100");
    }
}
