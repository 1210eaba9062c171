//! The one CAN frame type used inside the project: classical CAN, 11-bit id.

use std::fmt;

/// A classical CAN data frame with an 11-bit identifier: small and `Copy`, so it can
/// cross rings and queues without allocation. Conversion to the `socketcan` crate's
/// frames happens only at the transport edge.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Frame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

/// Why bytes do not make a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Identifiers are 11 bits.
    #[error("CAN id 0x{0:X} does not fit 11 bits")]
    IdTooLarge(u32),
    /// Classical CAN carries at most 8 data bytes.
    #[error("data length {0} exceeds 8 bytes")]
    TooLong(usize),
    /// Text that is not `III#HH..` (candump's compact form).
    #[error("not a frame in candump form: {0}")]
    Syntax(&'static str),
}

impl Frame {
    /// A frame with `data` (0..=8 bytes) under the 11-bit `id`.
    pub fn new(id: u16, data: &[u8]) -> Result<Frame, FrameError> {
        if id > 0x7FF {
            return Err(FrameError::IdTooLarge(id as u32));
        }
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(Frame { id, len: data.len() as u8, data: d })
    }

    /// A frame from an id known to be valid and a fixed payload, for encoders.
    pub(crate) const fn from_parts(id: u16, len: u8, data: [u8; 8]) -> Frame {
        Frame { id: id & 0x7FF, len: if len > 8 { 8 } else { len }, data }
    }

    /// The 11-bit identifier (COB-ID).
    pub fn id(&self) -> u16 {
        self.id
    }

    /// Data length code (0..=8).
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// True for a frame with no data bytes (SYNC without counter).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// Parse candump's compact form, `601#2F6060000A000000`.
    pub fn parse(s: &str) -> Result<Frame, FrameError> {
        let (id, data) = s.split_once('#').ok_or(FrameError::Syntax("missing '#'"))?;
        let id = u32::from_str_radix(id, 16).map_err(|_| FrameError::Syntax("id is not hex"))?;
        if id > 0x7FF {
            return Err(FrameError::IdTooLarge(id));
        }
        if data.len() % 2 != 0 {
            return Err(FrameError::Syntax("odd number of hex digits"));
        }
        let n = data.len() / 2;
        if n > 8 {
            return Err(FrameError::TooLong(n));
        }
        let mut d = [0u8; 8];
        for (i, b) in d.iter_mut().take(n).enumerate() {
            *b = u8::from_str_radix(&data[2 * i..2 * i + 2], 16).map_err(|_| FrameError::Syntax("data is not hex"))?;
        }
        Ok(Frame { id: id as u16, len: n as u8, data: d })
    }

    /// Worst-case bits on the wire of this frame (see [`worst_case_bits`]).
    pub fn worst_case_bits(&self) -> u32 {
        worst_case_bits(self.len as usize)
    }
}

/// Worst-case bits on the wire with bit stuffing and the interframe space:
/// 55 + 10·N for an 11-bit id and N data bytes (1 bit = 1 µs at 1 Mbit/s).
pub const fn worst_case_bits(len: usize) -> u32 {
    let n = if len > 8 { 8 } else { len };
    55 + 10 * n as u32
}

impl fmt::Display for Frame {
    /// candump's compact form: `601#2F6060000A000000`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Frame({self})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_candump_form() {
        let f = Frame::parse("601#2F6060000A000000").unwrap();
        assert_eq!(f.id(), 0x601);
        assert_eq!(f.data(), &[0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0]);
        assert_eq!(f.to_string(), "601#2F6060000A000000");
        assert_eq!(Frame::parse("080#").unwrap().len(), 0);
    }

    #[test]
    fn refuses_what_classical_can_cannot_carry() {
        assert_eq!(Frame::new(0x800, &[]), Err(FrameError::IdTooLarge(0x800)));
        assert_eq!(Frame::new(0x1, &[0; 9]), Err(FrameError::TooLong(9)));
        assert!(Frame::parse("1234#00").is_err());
        assert!(Frame::parse("12#0").is_err());
        assert!(Frame::parse("12#zz").is_err());
        assert!(Frame::parse("12").is_err());
    }
}
