//! Emergency messages (CiA 301 §7.2.7; 0x1001 error register).

use super::{cob, DecodeError};
use crate::Frame;

/// Error code: error reset / no error.
pub const NO_ERROR: u16 = 0x0000;
/// Error code: generic error.
pub const GENERIC: u16 = 0x1000;
/// Error code: heartbeat or life guard error.
pub const HEARTBEAT_ERROR: u16 = 0x8130;
/// Error code: RPDO timeout.
pub const RPDO_TIMEOUT: u16 = 0x8250;
/// Error code: PDO not processed due to length error.
pub const PDO_LENGTH: u16 = 0x8210;
/// Error code: device-specific (used for injected drive faults).
pub const DEVICE_SPECIFIC: u16 = 0xFF00;

/// One emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    /// Emergency error code.
    pub code: u16,
    /// The error register 0x1001 at the time.
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

impl Emcy {
    /// The EMCY frame of `node`: id 0x080 + node, DLC 8,
    /// `[code LE u16][register][5 manufacturer bytes]`.
    pub fn encode(&self, node: u8) -> Frame {
        let c = self.code.to_le_bytes();
        let m = self.manufacturer;
        Frame::from_parts(cob::EMCY + node as u16, 8, [c[0], c[1], self.register, m[0], m[1], m[2], m[3], m[4]])
    }

    /// Decode an EMCY frame into (node, message).
    pub fn decode(f: &Frame) -> Result<(u8, Emcy), DecodeError> {
        let node = (f.id() & 0x7F) as u8;
        if f.id() & 0x780 != cob::EMCY || node == 0 {
            return Err(DecodeError::WrongId(f.id()));
        }
        if f.len() != 8 {
            return Err(DecodeError::Dlc { id: f.id(), got: f.len(), expected: "8" });
        }
        let d = f.data();
        Ok((
            node,
            Emcy {
                code: u16::from_le_bytes([d[0], d[1]]),
                register: d[2],
                manufacturer: [d[3], d[4], d[5], d[6], d[7]],
            },
        ))
    }

    /// True for the "error reset / no error" message.
    pub fn is_reset(&self) -> bool {
        self.code == NO_ERROR
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_frames() {
        let e = Emcy { code: RPDO_TIMEOUT, register: 0x11, manufacturer: [0; 5] };
        assert_eq!(e.encode(1).to_string(), "081#5082110000000000");
        let h = Emcy { code: HEARTBEAT_ERROR, register: 0x11, manufacturer: [1, 2, 3, 4, 5] };
        assert_eq!(h.encode(2).to_string(), "082#3081110102030405");
        assert_eq!(Emcy::decode(&h.encode(2)), Ok((2, h)));
        assert!(Emcy::decode(&Frame::parse("081#5082").unwrap()).is_err());
        assert!(Emcy::decode(&Frame::parse("080#").unwrap()).is_err());
    }
}
