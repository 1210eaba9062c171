//! `struct can_frame` (`linux/can.h`) as bytes: what a CAN_RAW socket reads and
//! writes, decoded into [`Incoming`] without the kernel, so that the decoding is
//! tested byte for byte and anything a socket hands over that is not a classical
//! CAN frame is counted rather than trusted.
//!
//! Layout (16 bytes, `CAN_MTU`): `can_id` u32 in host byte order (bits 0–28 the id,
//! bit 29 `CAN_ERR_FLAG`, bit 30 `CAN_RTR_FLAG`, bit 31 `CAN_EFF_FLAG`), `len` u8
//! (the DLC, 0..=8), two pad bytes, `len8_dlc` u8, then 8 data bytes.

use super::Incoming;
use crate::frame::CanId;
use crate::Frame;

/// Bytes of a classical CAN frame on a CAN_RAW socket.
pub const CAN_MTU: usize = 16;
/// Extended (29-bit) frame format.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// Remote transmission request.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// Error message frame (see [`super::errors`]).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Standard frame id bits.
pub const CAN_SFF_MASK: u32 = 0x0000_07FF;
/// Extended frame id bits; also the error class bits of an error frame.
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;

/// The 16 bytes of `f` as a CAN_RAW socket takes them.
pub fn encode(f: &Frame) -> [u8; CAN_MTU] {
    let mut b = [0u8; CAN_MTU];
    let id = match f.can_id() {
        CanId::Standard(i) => i as u32,
        CanId::Extended(i) => i | CAN_EFF_FLAG,
    } | if f.is_remote() { CAN_RTR_FLAG } else { 0 };
    b[..4].copy_from_slice(&id.to_ne_bytes());
    b[4] = f.len() as u8;
    b[8..8 + f.data().len()].copy_from_slice(f.data());
    b
}

/// An error frame's 16 bytes: `CAN_ERR_FLAG | class`, DLC 8, `detail` (what a
/// controller's driver hands the socket; for tests and emulated buses).
pub fn encode_error(class: u32, detail: &[u8; 8]) -> [u8; CAN_MTU] {
    let mut b = [0u8; CAN_MTU];
    b[..4].copy_from_slice(&(CAN_ERR_FLAG | (class & CAN_EFF_MASK)).to_ne_bytes());
    b[4] = 8;
    b[8..].copy_from_slice(detail);
    b
}

/// What one socket read of `bytes` holds: a frame, an error frame, or `None` for
/// anything else (a CAN FD or XL frame, a short read, a DLC above 8), which the
/// transport counts as ignored.
pub fn decode(bytes: &[u8]) -> Option<Incoming> {
    let b: &[u8; CAN_MTU] = bytes.try_into().ok()?;
    let id = u32::from_ne_bytes([b[0], b[1], b[2], b[3]]);
    let len = b[4];
    let data: [u8; 8] = [b[8], b[9], b[10], b[11], b[12], b[13], b[14], b[15]];
    if id & CAN_ERR_FLAG != 0 {
        // Error frames always carry CAN_ERR_DLC = 8 bytes; the class is the id.
        return Some(Incoming::BusError { class: id & CAN_EFF_MASK, detail: data });
    }
    let can_id = if id & CAN_EFF_FLAG != 0 {
        CanId::Extended(id & CAN_EFF_MASK)
    } else {
        CanId::Standard((id & CAN_SFF_MASK) as u16)
    };
    let f = if id & CAN_RTR_FLAG != 0 {
        Frame::remote(can_id, len)
    } else {
        let n = usize::from(len);
        if n > 8 {
            return None;
        }
        match can_id {
            CanId::Standard(i) => Frame::new(i, &data[..n]),
            CanId::Extended(i) => Frame::new_extended(i, &data[..n]),
        }
    };
    f.ok().map(Incoming::Frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bytes a CAN_RAW socket reads, laid out as linux/can.h's struct (host
    /// byte order for the id, as the kernel writes it).
    fn raw(id: u32, len: u8, data: &[u8]) -> [u8; 16] {
        let mut b = [0u8; 16];
        b[..4].copy_from_slice(&id.to_ne_bytes());
        b[4] = len;
        b[8..8 + data.len()].copy_from_slice(data);
        b
    }

    #[test]
    fn flags_are_those_of_can_h() {
        assert_eq!(
            (CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG, CAN_SFF_MASK, CAN_EFF_MASK, CAN_MTU),
            (
                libc::CAN_EFF_FLAG,
                libc::CAN_RTR_FLAG,
                libc::CAN_ERR_FLAG,
                libc::CAN_SFF_MASK,
                libc::CAN_EFF_MASK,
                libc::CAN_MTU
            )
        );
    }

    #[test]
    fn a_tpdo_byte_for_byte() {
        // TPDO1 of node 1: statusword 0x0637, position 0x00012345, torque -2.
        let data = [0x37, 0x06, 0x45, 0x23, 0x01, 0x00, 0xFE, 0xFF];
        let f = Frame::new(0x181, &data).unwrap();
        assert_eq!(encode(&f), raw(0x181, 8, &data));
        assert_eq!(decode(&raw(0x181, 8, &data)), Some(Incoming::Frame(f)));
        // SYNC: id 0x080, no data.
        assert_eq!(encode(&Frame::new(0x80, &[]).unwrap()), raw(0x80, 0, &[]));
    }

    #[test]
    fn extended_and_remote_frames() {
        let x = Frame::new_extended(0x18FF_0001, &[1, 2]).unwrap();
        assert_eq!(encode(&x), raw(0x98FF_0001, 2, &[1, 2]));
        assert_eq!(decode(&raw(0x98FF_0001, 2, &[1, 2])), Some(Incoming::Frame(x)));
        let r = Frame::remote(CanId::Standard(0x701), 1).unwrap();
        assert_eq!(encode(&r), raw(0x4000_0701, 1, &[]));
        assert_eq!(decode(&raw(0x4000_0701, 1, &[])), Some(Incoming::Frame(r)));
        let rx = Frame::remote(CanId::Extended(0x123), 8).unwrap();
        assert_eq!(decode(&encode(&rx)), Some(Incoming::Frame(rx)));
    }

    #[test]
    fn error_frames_carry_their_class_and_detail() {
        let d = [0, 0x20, 0, 0, 0, 0, 128, 0];
        let bytes = raw(libc::CAN_ERR_FLAG | libc::CAN_ERR_CRTL | libc::CAN_ERR_CNT, 8, &d);
        assert_eq!(decode(&bytes), Some(Incoming::BusError { class: 0x204, detail: d }));
        assert_eq!(encode_error(libc::CAN_ERR_CRTL | libc::CAN_ERR_CNT, &d), bytes);
        assert_eq!(
            decode(&encode_error(libc::CAN_ERR_BUSOFF, &[0; 8])),
            Some(Incoming::BusError { class: 0x40, detail: [0; 8] })
        );
    }

    #[test]
    fn what_is_not_a_classical_frame_is_refused() {
        // DLC 9..15 (a CAN FD length code) on a classical frame.
        assert_eq!(decode(&raw(0x181, 9, &[0; 8])), None);
        // A remote frame asking for more than 8 bytes.
        assert_eq!(decode(&raw(0x4000_0181, 12, &[])), None);
        // A short read, and a CAN FD frame (72 bytes).
        assert_eq!(decode(&raw(0x181, 1, &[1])[..15]), None);
        assert_eq!(decode(&[0u8; 72]), None);
        assert_eq!(decode(&[]), None);
    }

    proptest::proptest! {
        /// Every frame survives the round trip, whatever its id, format and data.
        #[test]
        fn round_trip(id in 0u32..0x2000_0000, ext: bool, rtr: bool, data in proptest::collection::vec(0u8.., 0..=8)) {
            let f = match (ext, rtr) {
                (false, false) => Frame::new((id & 0x7FF) as u16, &data),
                (true, false) => Frame::new_extended(id, &data),
                (false, true) => Frame::remote(CanId::Standard((id & 0x7FF) as u16), data.len() as u8),
                (true, true) => Frame::remote(CanId::Extended(id), data.len() as u8),
            }.unwrap();
            proptest::prop_assert_eq!(decode(&encode(&f)), Some(Incoming::Frame(f)));
        }

        /// No 16 bytes make it panic.
        #[test]
        fn any_bytes(b in proptest::array::uniform16(0u8..)) {
            let _ = decode(&b);
        }
    }
}
