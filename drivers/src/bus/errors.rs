//! What a CAN controller reports about the bus, decoded from SocketCAN error frames
//! (`linux/can/error.h`) into protocol-neutral [`BusFault`]s.
//!
//! A SocketCAN error frame is a frame with `CAN_ERR_FLAG` in its id: the rest of the
//! id is a set of error *classes* (`CAN_ERR_*` bits), and its 8 data bytes hold the
//! detail each class names (`data[0]` arbitration bit, `data[1]` controller status,
//! `data[2..3]` protocol violation type and location, `data[4]` transceiver status,
//! `data[6..7]` the TX and RX error counters). One frame may carry several classes
//! (a protocol violation is usually `CAN_ERR_PROT | CAN_ERR_BUSERROR`); [`faults`]
//! yields one [`BusFault`] per class, in class-bit order, without allocating.
//!
//! The error states are those of ISO 11898-1 (CAN fault confinement): *error
//! active* (both counters below 128; warning from 96), *error passive* (a counter
//! at 128 or more: the node still talks, but may no longer destroy others' frames),
//! *bus-off* (TX counter past 255: the controller has left the bus and sends
//! nothing until it is restarted).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;

/// `CAN_ERR_TX_TIMEOUT`: a transmission timed out (reported by the net driver).
pub const CAN_ERR_TX_TIMEOUT: u32 = 0x0000_0001;
/// `CAN_ERR_LOSTARB`: arbitration lost; `data[0]` is the bit (0 = unspecified).
pub const CAN_ERR_LOSTARB: u32 = 0x0000_0002;
/// `CAN_ERR_CRTL`: controller problems; `data[1]` says which.
pub const CAN_ERR_CRTL: u32 = 0x0000_0004;
/// `CAN_ERR_PROT`: protocol violations; `data[2]` type, `data[3]` location.
pub const CAN_ERR_PROT: u32 = 0x0000_0008;
/// `CAN_ERR_TRX`: transceiver status; `data[4]`.
pub const CAN_ERR_TRX: u32 = 0x0000_0010;
/// `CAN_ERR_ACK`: no ACK received on a transmission (nobody else on the bus).
pub const CAN_ERR_ACK: u32 = 0x0000_0020;
/// `CAN_ERR_BUSOFF`: the controller went bus-off.
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
/// `CAN_ERR_BUSERROR`: a bus error (may flood: one per damaged frame).
pub const CAN_ERR_BUSERROR: u32 = 0x0000_0080;
/// `CAN_ERR_RESTARTED`: the controller restarted (after bus-off).
pub const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
/// `CAN_ERR_CNT`: `data[6]` and `data[7]` hold the TX and RX error counters.
pub const CAN_ERR_CNT: u32 = 0x0000_0200;

/// `data[1]` bits, `CAN_ERR_CRTL_*`.
pub mod crtl {
    /// RX buffer overflow.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// TX buffer overflow.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Reached the warning level for RX errors (counter ≥ 96).
    pub const RX_WARNING: u8 = 0x04;
    /// Reached the warning level for TX errors (counter ≥ 96).
    pub const TX_WARNING: u8 = 0x08;
    /// Reached error passive for RX (counter > 127).
    pub const RX_PASSIVE: u8 = 0x10;
    /// Reached error passive for TX (counter > 127).
    pub const TX_PASSIVE: u8 = 0x20;
    /// Recovered to error active.
    pub const ACTIVE: u8 = 0x40;
}

/// `data[2]` bits, `CAN_ERR_PROT_*` (the violation's type).
pub mod prot {
    /// Single bit error.
    pub const BIT: u8 = 0x01;
    /// Frame format error.
    pub const FORM: u8 = 0x02;
    /// Bit stuffing error.
    pub const STUFF: u8 = 0x04;
    /// Unable to send a dominant bit.
    pub const BIT0: u8 = 0x08;
    /// Unable to send a recessive bit.
    pub const BIT1: u8 = 0x10;
    /// Bus overload.
    pub const OVERLOAD: u8 = 0x20;
    /// Active error announcement.
    pub const ACTIVE: u8 = 0x40;
    /// The error occurred on transmission.
    pub const TX: u8 = 0x80;
}

/// The error classes, one per `CAN_ERR_*` class bit, named as in `linux/can/error.h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BusFaultKind {
    /// `CAN_ERR_TX_TIMEOUT`.
    TxTimeout,
    /// `CAN_ERR_LOSTARB`.
    LostArb,
    /// `CAN_ERR_CRTL`.
    Crtl,
    /// `CAN_ERR_PROT`.
    Prot,
    /// `CAN_ERR_TRX`.
    Trx,
    /// `CAN_ERR_ACK`.
    Ack,
    /// `CAN_ERR_BUSOFF`.
    BusOff,
    /// `CAN_ERR_BUSERROR`.
    BusError,
    /// `CAN_ERR_RESTARTED`.
    Restarted,
}

impl BusFaultKind {
    /// Every kind, in class-bit order ([`BusFaultKind::index`] is the position).
    pub const ALL: [BusFaultKind; 9] = [
        BusFaultKind::TxTimeout,
        BusFaultKind::LostArb,
        BusFaultKind::Crtl,
        BusFaultKind::Prot,
        BusFaultKind::Trx,
        BusFaultKind::Ack,
        BusFaultKind::BusOff,
        BusFaultKind::BusError,
        BusFaultKind::Restarted,
    ];

    /// Its class bit in the error frame's id.
    pub const fn class_bit(self) -> u32 {
        1 << self as u32
    }

    /// Its position in [`BusFaultKind::ALL`], for per-kind tables.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Its name as the log writes it (`bus_off`, `crtl`, …).
    pub const fn name(self) -> &'static str {
        match self {
            BusFaultKind::TxTimeout => "tx_timeout",
            BusFaultKind::LostArb => "lost_arb",
            BusFaultKind::Crtl => "crtl",
            BusFaultKind::Prot => "prot",
            BusFaultKind::Trx => "trx",
            BusFaultKind::Ack => "ack",
            BusFaultKind::BusOff => "bus_off",
            BusFaultKind::BusError => "bus_error",
            BusFaultKind::Restarted => "restarted",
        }
    }
}

/// One fault an error frame reports, with the detail its class carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusFault {
    /// A transmission timed out in the net driver.
    TxTimeout,
    /// Arbitration lost at this bit of the frame (None: unspecified).
    LostArb {
        /// Bit number in the bit stream.
        bit: Option<u8>,
    },
    /// The controller's error state changed or a buffer overflowed: `status` is
    /// `data[1]` (`CAN_ERR_CRTL_*` bits, [`crtl`]).
    Crtl {
        /// `CAN_ERR_CRTL_*` bits.
        status: u8,
    },
    /// A protocol violation: `kind` is `data[2]` (`CAN_ERR_PROT_*` bits, [`prot`]),
    /// `location` `data[3]` (`CAN_ERR_PROT_LOC_*`).
    Prot {
        /// `CAN_ERR_PROT_*` bits.
        kind: u8,
        /// `CAN_ERR_PROT_LOC_*` value.
        location: u8,
    },
    /// Transceiver status: `data[4]` (`CAN_ERR_TRX_*`).
    Trx {
        /// `CAN_ERR_TRX_*` value: low nibble CANH, high nibble CANL.
        status: u8,
    },
    /// No other node acknowledged a frame this node sent.
    Ack,
    /// The controller went bus-off: it sends nothing until restarted.
    BusOff,
    /// A bus error (the violation's detail, if any, comes as [`BusFault::Prot`]).
    BusError,
    /// The controller restarted after bus-off.
    Restarted,
}

impl BusFault {
    /// Its class.
    pub const fn kind(&self) -> BusFaultKind {
        match self {
            BusFault::TxTimeout => BusFaultKind::TxTimeout,
            BusFault::LostArb { .. } => BusFaultKind::LostArb,
            BusFault::Crtl { .. } => BusFaultKind::Crtl,
            BusFault::Prot { .. } => BusFaultKind::Prot,
            BusFault::Trx { .. } => BusFaultKind::Trx,
            BusFault::Ack => BusFaultKind::Ack,
            BusFault::BusOff => BusFaultKind::BusOff,
            BusFault::BusError => BusFaultKind::BusError,
            BusFault::Restarted => BusFaultKind::Restarted,
        }
    }

    /// The fault of class `kind` as `detail` describes it.
    pub const fn of(kind: BusFaultKind, detail: &[u8; 8]) -> BusFault {
        match kind {
            BusFaultKind::TxTimeout => BusFault::TxTimeout,
            BusFaultKind::LostArb => BusFault::LostArb { bit: if detail[0] == 0 { None } else { Some(detail[0]) } },
            BusFaultKind::Crtl => BusFault::Crtl { status: detail[1] },
            BusFaultKind::Prot => BusFault::Prot { kind: detail[2], location: detail[3] },
            BusFaultKind::Trx => BusFault::Trx { status: detail[4] },
            BusFaultKind::Ack => BusFault::Ack,
            BusFaultKind::BusOff => BusFault::BusOff,
            BusFaultKind::BusError => BusFault::BusError,
            BusFaultKind::Restarted => BusFault::Restarted,
        }
    }

    /// True when the controller says it has reached error passive (TX or RX).
    pub const fn is_error_passive(&self) -> bool {
        matches!(self, BusFault::Crtl { status } if *status & (crtl::RX_PASSIVE | crtl::TX_PASSIVE) != 0)
    }

    /// True when the controller says it has reached the error warning level.
    pub const fn is_error_warning(&self) -> bool {
        matches!(self, BusFault::Crtl { status } if *status & (crtl::RX_WARNING | crtl::TX_WARNING) != 0)
    }
}

/// `data[1]` as words.
const CRTL_NAMES: [(u8, &str); 7] = [
    (crtl::RX_OVERFLOW, "RX buffer overflow"),
    (crtl::TX_OVERFLOW, "TX buffer overflow"),
    (crtl::RX_WARNING, "RX error warning"),
    (crtl::TX_WARNING, "TX error warning"),
    (crtl::RX_PASSIVE, "RX error passive"),
    (crtl::TX_PASSIVE, "TX error passive"),
    (crtl::ACTIVE, "back to error active"),
];

/// `data[2]` as words.
const PROT_NAMES: [(u8, &str); 7] = [
    (prot::BIT, "bit error"),
    (prot::FORM, "form error"),
    (prot::STUFF, "stuff error"),
    (prot::BIT0, "could not send a dominant bit"),
    (prot::BIT1, "could not send a recessive bit"),
    (prot::OVERLOAD, "bus overload"),
    (prot::ACTIVE, "active error announcement"),
];

/// `data[3]`, `CAN_ERR_PROT_LOC_*`, as words.
fn location(loc: u8) -> Option<&'static str> {
    Some(match loc {
        0x03 => "start of frame",
        0x02 => "ID bits 28-21",
        0x06 => "ID bits 20-18",
        0x04 => "substitute RTR",
        0x05 => "identifier extension",
        0x07 => "ID bits 17-13",
        0x0F => "ID bits 12-5",
        0x0E => "ID bits 4-0",
        0x0C => "RTR",
        0x0D => "reserved bit 1",
        0x09 => "reserved bit 0",
        0x0B => "DLC",
        0x0A => "data",
        0x08 => "CRC sequence",
        0x18 => "CRC delimiter",
        0x19 => "ACK slot",
        0x1B => "ACK delimiter",
        0x1A => "end of frame",
        0x12 => "intermission",
        _ => return None,
    })
}

/// `data[4]`, `CAN_ERR_TRX_*`: one wire's state from its nibble.
fn wire(nibble: u8) -> Option<&'static str> {
    match nibble {
        0x4 => Some("no wire"),
        0x5 => Some("short to battery"),
        0x6 => Some("short to VCC"),
        0x7 => Some("short to ground"),
        _ => None,
    }
}

/// The names of the bits of `bits` set, ", "-separated, or `none`.
fn bit_names(f: &mut fmt::Formatter<'_>, bits: u8, names: &[(u8, &str)], none: &str) -> fmt::Result {
    let mut first = true;
    for (bit, name) in names {
        if bits & bit != 0 {
            write!(f, "{}{name}", if first { "" } else { ", " })?;
            first = false;
        }
    }
    if first {
        write!(f, "{none}")?;
    }
    Ok(())
}

impl fmt::Display for BusFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BusFault::TxTimeout => write!(f, "CAN transmission timed out"),
            BusFault::LostArb { bit: Some(b) } => write!(f, "CAN arbitration lost at bit {b}"),
            BusFault::LostArb { bit: None } => write!(f, "CAN arbitration lost"),
            BusFault::Crtl { status } => {
                write!(f, "CAN controller: ")?;
                bit_names(f, status, &CRTL_NAMES, "unspecified problem")
            }
            BusFault::Prot { kind, location: loc } => {
                write!(f, "CAN protocol violation: ")?;
                bit_names(f, kind, &PROT_NAMES, "unspecified")?;
                if kind & prot::TX != 0 {
                    write!(f, ", on transmission")?;
                }
                match location(loc) {
                    Some(l) => write!(f, ", at {l}"),
                    None if loc == 0 => Ok(()),
                    None => write!(f, ", at location 0x{loc:02X}"),
                }
            }
            BusFault::Trx { status } => {
                write!(f, "CAN transceiver: ")?;
                match (status, wire(status & 0x0F), wire(status >> 4)) {
                    (0x80, _, _) => write!(f, "CANL short to CANH"),
                    (_, Some(h), None) if status >> 4 == 0 => write!(f, "CANH {h}"),
                    (_, None, Some(l)) if status & 0x0F == 0 => write!(f, "CANL {l}"),
                    (_, Some(h), Some(l)) => write!(f, "CANH {h}, CANL {l}"),
                    (0, _, _) => write!(f, "unspecified problem"),
                    _ => write!(f, "status 0x{status:02X}"),
                }
            }
            BusFault::Ack => write!(f, "CAN frame not acknowledged (no other node on the bus?)"),
            BusFault::BusOff => write!(f, "CAN controller bus-off"),
            BusFault::BusError => write!(f, "CAN bus error"),
            BusFault::Restarted => write!(f, "CAN controller restarted"),
        }
    }
}

/// The faults of one error frame: an iterator over its class bits, in bit order.
#[derive(Debug, Clone, Copy)]
pub struct Faults {
    class: u32,
    detail: [u8; 8],
    next: usize,
}

impl Iterator for Faults {
    type Item = BusFault;

    fn next(&mut self) -> Option<BusFault> {
        while let Some(&kind) = BusFaultKind::ALL.get(self.next) {
            self.next += 1;
            if self.class & kind.class_bit() != 0 {
                return Some(BusFault::of(kind, &self.detail));
            }
        }
        None
    }
}

/// The faults an error frame with class bits `class` (its id without
/// `CAN_ERR_FLAG`) and data `detail` reports. Bits this project does not know
/// (`CAN_ERR_CNT`, and any a later kernel adds) give no fault.
pub fn faults(class: u32, detail: &[u8; 8]) -> Faults {
    Faults { class, detail: *detail, next: 0 }
}

/// The controller's error counters an error frame carries, when it says so
/// (`CAN_ERR_CNT`, or a controller report, which drivers fill them in with).
pub fn error_counters(class: u32, detail: &[u8; 8]) -> Option<ErrorCounters> {
    (class & (CAN_ERR_CNT | CAN_ERR_CRTL) != 0).then_some(ErrorCounters { tx: detail[6], rx: detail[7] })
}

/// The transmit and receive error counters of ISO 11898-1 fault confinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorCounters {
    /// Transmit error counter (TEC).
    pub tx: u8,
    /// Receive error counter (REC).
    pub rx: u8,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The constants are error.h's, as the libc crate transcribes the header.
    #[test]
    fn class_bits_and_detail_bits_are_those_of_error_h() {
        let classes = [
            (BusFaultKind::TxTimeout, libc::CAN_ERR_TX_TIMEOUT),
            (BusFaultKind::LostArb, libc::CAN_ERR_LOSTARB),
            (BusFaultKind::Crtl, libc::CAN_ERR_CRTL),
            (BusFaultKind::Prot, libc::CAN_ERR_PROT),
            (BusFaultKind::Trx, libc::CAN_ERR_TRX),
            (BusFaultKind::Ack, libc::CAN_ERR_ACK),
            (BusFaultKind::BusOff, libc::CAN_ERR_BUSOFF),
            (BusFaultKind::BusError, libc::CAN_ERR_BUSERROR),
            (BusFaultKind::Restarted, libc::CAN_ERR_RESTARTED),
        ];
        for (k, bit) in classes {
            assert_eq!(k.class_bit(), bit, "{k:?}");
            assert_eq!(BusFaultKind::ALL[k.index()], k);
        }
        let named = [
            CAN_ERR_TX_TIMEOUT,
            CAN_ERR_LOSTARB,
            CAN_ERR_CRTL,
            CAN_ERR_PROT,
            CAN_ERR_TRX,
            CAN_ERR_ACK,
            CAN_ERR_BUSOFF,
            CAN_ERR_BUSERROR,
            CAN_ERR_RESTARTED,
        ];
        assert_eq!(named, classes.map(|(_, b)| b));
        assert_eq!(CAN_ERR_CNT, libc::CAN_ERR_CNT);
        let crtl_bits = [
            (crtl::RX_OVERFLOW, libc::CAN_ERR_CRTL_RX_OVERFLOW),
            (crtl::TX_OVERFLOW, libc::CAN_ERR_CRTL_TX_OVERFLOW),
            (crtl::RX_WARNING, libc::CAN_ERR_CRTL_RX_WARNING),
            (crtl::TX_WARNING, libc::CAN_ERR_CRTL_TX_WARNING),
            (crtl::RX_PASSIVE, libc::CAN_ERR_CRTL_RX_PASSIVE),
            (crtl::TX_PASSIVE, libc::CAN_ERR_CRTL_TX_PASSIVE),
            (crtl::ACTIVE, libc::CAN_ERR_CRTL_ACTIVE),
        ];
        for (ours, theirs) in crtl_bits {
            assert_eq!(ours as i32, theirs);
        }
        let prot_bits = [
            (prot::BIT, libc::CAN_ERR_PROT_BIT),
            (prot::FORM, libc::CAN_ERR_PROT_FORM),
            (prot::STUFF, libc::CAN_ERR_PROT_STUFF),
            (prot::BIT0, libc::CAN_ERR_PROT_BIT0),
            (prot::BIT1, libc::CAN_ERR_PROT_BIT1),
            (prot::OVERLOAD, libc::CAN_ERR_PROT_OVERLOAD),
            (prot::ACTIVE, libc::CAN_ERR_PROT_ACTIVE),
            (prot::TX, libc::CAN_ERR_PROT_TX),
        ];
        for (ours, theirs) in prot_bits {
            assert_eq!(ours as i32, theirs);
        }
    }

    fn all(class: u32, detail: [u8; 8]) -> Vec<BusFault> {
        faults(class, &detail).collect()
    }

    #[test]
    fn bus_off_alone() {
        assert_eq!(all(libc::CAN_ERR_BUSOFF, [0; 8]), vec![BusFault::BusOff]);
        assert_eq!(BusFault::BusOff.to_string(), "CAN controller bus-off");
        assert_eq!(BusFault::BusOff.kind().name(), "bus_off");
    }

    #[test]
    fn controller_warning_passive_and_recovery() {
        // What a driver sends on reaching TX error passive: CRTL | CNT, data[1] =
        // TX_PASSIVE, counters in data[6..7].
        let d = [0, libc::CAN_ERR_CRTL_TX_PASSIVE as u8, 0, 0, 0, 0, 128, 3];
        let class = libc::CAN_ERR_CRTL | libc::CAN_ERR_CNT;
        let f = all(class, d);
        assert_eq!(f, vec![BusFault::Crtl { status: 0x20 }]);
        assert!(f[0].is_error_passive() && !f[0].is_error_warning());
        assert_eq!(f[0].to_string(), "CAN controller: TX error passive");
        assert_eq!(error_counters(class, &d), Some(ErrorCounters { tx: 128, rx: 3 }));
        let w = BusFault::Crtl { status: (libc::CAN_ERR_CRTL_RX_WARNING | libc::CAN_ERR_CRTL_TX_WARNING) as u8 };
        assert!(w.is_error_warning() && !w.is_error_passive());
        assert_eq!(w.to_string(), "CAN controller: RX error warning, TX error warning");
        let a = all(libc::CAN_ERR_CRTL, [0, libc::CAN_ERR_CRTL_ACTIVE as u8, 0, 0, 0, 0, 0, 0]);
        assert_eq!(a, vec![BusFault::Crtl { status: 0x40 }]);
        assert!(!a[0].is_error_passive() && !a[0].is_error_warning());
        assert_eq!(a[0].to_string(), "CAN controller: back to error active");
        assert_eq!(BusFault::Crtl { status: 0 }.to_string(), "CAN controller: unspecified problem");
        assert_eq!(error_counters(libc::CAN_ERR_ACK, &d), None);
    }

    #[test]
    fn protocol_violation_with_bus_error_in_one_frame() {
        // A stuff error on transmission in the CRC sequence (data[2] STUFF | TX,
        // data[3] CAN_ERR_PROT_LOC_CRC_SEQ = 0x08), as PROT | BUSERROR.
        let d = [
            0,
            0,
            (libc::CAN_ERR_PROT_STUFF | libc::CAN_ERR_PROT_TX) as u8,
            libc::CAN_ERR_PROT_LOC_CRC_SEQ as u8,
            0,
            0,
            0,
            0,
        ];
        let f = all(libc::CAN_ERR_PROT | libc::CAN_ERR_BUSERROR, d);
        assert_eq!(f, vec![BusFault::Prot { kind: 0x84, location: 0x08 }, BusFault::BusError]);
        assert_eq!(f[0].to_string(), "CAN protocol violation: stuff error, on transmission, at CRC sequence");
        assert_eq!(f[1].to_string(), "CAN bus error");
        let ack_slot = BusFault::Prot { kind: 0, location: libc::CAN_ERR_PROT_LOC_ACK as u8 };
        assert_eq!(ack_slot.to_string(), "CAN protocol violation: unspecified, at ACK slot");
        assert_eq!(
            BusFault::Prot { kind: prot::BIT0, location: 0x77 }.to_string(),
            "CAN protocol violation: could not send a dominant bit, at location 0x77"
        );
    }

    #[test]
    fn every_class_in_one_frame_in_bit_order() {
        let d = [12, 0x01, 0x02, 0x0A, libc::CAN_ERR_TRX_CANH_NO_WIRE as u8, 0, 0, 0];
        let f = all(0x1FF | libc::CAN_ERR_CNT | 0x0100_0000, d);
        let kinds: Vec<BusFaultKind> = f.iter().map(BusFault::kind).collect();
        assert_eq!(kinds, BusFaultKind::ALL.to_vec(), "CNT and unknown bits give no fault");
        assert_eq!(f[1], BusFault::LostArb { bit: Some(12) });
        assert_eq!(f[1].to_string(), "CAN arbitration lost at bit 12");
        assert_eq!(f[2].to_string(), "CAN controller: RX buffer overflow");
        assert_eq!(f[3].to_string(), "CAN protocol violation: form error, at data");
        assert_eq!(f[4], BusFault::Trx { status: 0x04 });
        assert_eq!(f[4].to_string(), "CAN transceiver: CANH no wire");
        assert_eq!(all(libc::CAN_ERR_LOSTARB, [0; 8]), vec![BusFault::LostArb { bit: None }]);
        assert_eq!(all(0, [0xFF; 8]), vec![]);
        assert_eq!(all(libc::CAN_ERR_CNT, [0xFF; 8]), vec![]);
    }

    #[test]
    fn transceiver_wires() {
        let t = |s: i32| BusFault::Trx { status: s as u8 }.to_string();
        assert_eq!(t(libc::CAN_ERR_TRX_CANL_SHORT_TO_GND), "CAN transceiver: CANL short to ground");
        assert_eq!(t(libc::CAN_ERR_TRX_CANH_SHORT_TO_BAT), "CAN transceiver: CANH short to battery");
        assert_eq!(t(libc::CAN_ERR_TRX_CANL_SHORT_TO_CANH), "CAN transceiver: CANL short to CANH");
        assert_eq!(
            t(libc::CAN_ERR_TRX_CANH_SHORT_TO_VCC | libc::CAN_ERR_TRX_CANL_NO_WIRE),
            "CAN transceiver: CANH short to VCC, CANL no wire"
        );
        assert_eq!(t(libc::CAN_ERR_TRX_UNSPEC), "CAN transceiver: unspecified problem");
        assert_eq!(t(0x03), "CAN transceiver: status 0x03");
    }

    #[test]
    fn kinds_serialise_by_their_error_h_names() {
        for k in BusFaultKind::ALL {
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
            assert_eq!(serde_json::from_str::<BusFaultKind>(&json).unwrap(), k);
        }
    }
}
