//! CiA 301: the CANopen application layer objects, each a small sans-IO module.
//!
//! Every object takes frames and time in (`handle_*`) and gives frames and events out;
//! none owns a socket or a clock.

pub mod cob;
pub mod emcy;
pub mod heartbeat;
pub mod nmt;
pub mod pdo;
pub mod sdo;
pub mod sync;

/// A decoded frame did not have the shape its COB-ID promises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The frame's DLC is not what the message kind requires.
    #[error("frame {id:03X}: DLC {got}, expected {expected}")]
    Dlc {
        /// COB-ID.
        id: u16,
        /// DLC received.
        got: usize,
        /// What the message needs.
        expected: &'static str,
    },
    /// The COB-ID is not the one this decoder reads.
    #[error("frame {0:03X} is not for this decoder")]
    WrongId(u16),
    /// A byte with no meaning for this message kind.
    #[error("frame {id:03X}: invalid value 0x{value:02X} in byte {byte}")]
    Value {
        /// COB-ID.
        id: u16,
        /// Byte position.
        byte: usize,
        /// The value found.
        value: u8,
    },
}
