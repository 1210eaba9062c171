//! A device's PDOs as its dictionary sets them up: communication (0x1400+n,
//! 0x1800+n) and mapping (0x1600+n, 0x1A00+n) parameters, with the rules of
//! CiA 301 §7.5.2.35–38 enforced on every SDO write, and each mapped entry
//! resolved once, when the mapping is committed, to where its value lives, so that
//! packing and unpacking at 1 kHz costs no lookup and no allocation.

use super::abort;
use super::dictionary::Dictionary;
use crate::canopen::pdo::{MapEntry, PdoComm};
use crate::canopen::sdo::AbortCode;
use crate::canopen::DecodeError;
use crate::eds::EdsError;
use crate::time::Instant;
use crate::Frame;

/// A committed mapping: up to eight byte-aligned entries of 8..=64 bits, 64 bits
/// in all (CiA 301 §7.5.2.36; a 64-bit entry such as a vendor's UNSIGNED64 fills
/// the frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Mapping {
    entries: [MapEntry; 8],
    count: u8,
}

impl Mapping {
    /// The mapped entries.
    pub fn entries(&self) -> &[MapEntry] {
        &self.entries[..self.count as usize]
    }

    /// Bytes of one PDO with this mapping.
    pub fn byte_len(&self) -> usize {
        self.entries().iter().map(|e| e.bits as usize / 8).sum()
    }

    /// The frame with entry `k`'s value `get(k)` (raw, little-endian, cut to the
    /// entry's width) in its place, under `id`.
    #[inline]
    pub fn pack(&self, id: u16, mut get: impl FnMut(usize) -> u64) -> Frame {
        let mut data = [0u8; 8];
        let mut pos = 0;
        for (k, e) in self.entries().iter().enumerate() {
            let n = e.bits as usize / 8;
            data[pos..pos + n].copy_from_slice(&get(k).to_le_bytes()[..n]);
            pos += n;
        }
        Frame::from_parts(id, pos as u8, data)
    }

    /// Each entry's raw value into `set(k, value)`; a PDO whose length is not the
    /// mapped length sets nothing (CiA 301: EMCY 0x8210 for the owner to send).
    #[inline]
    pub fn unpack(&self, f: &Frame, mut set: impl FnMut(usize, u64)) -> Result<(), DecodeError> {
        if f.len() != self.byte_len() {
            return Err(DecodeError::Dlc { id: f.id(), got: f.len(), expected: "the mapped length" });
        }
        let d = f.data();
        let mut pos = 0;
        for (k, e) in self.entries().iter().enumerate() {
            let n = e.bits as usize / 8;
            let mut b = [0u8; 8];
            b[..n].copy_from_slice(&d[pos..pos + n]);
            set(k, u64::from_le_bytes(b));
            pos += n;
        }
        Ok(())
    }
}

/// The process values the device keeps as typed fields rather than in its
/// dictionary: they are read or written every cycle, and each has behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Live {
    /// 0x1001 error register.
    ErrorRegister,
    /// 0x603F error code.
    ErrorCode,
    /// 0x6040 controlword.
    Controlword,
    /// 0x6041 statusword.
    Statusword,
    /// 0x6060 modes of operation.
    Mode,
    /// 0x6061 modes of operation display.
    ModeDisplay,
    /// 0x6064 position actual value.
    Position,
    /// 0x606C velocity actual value.
    Velocity,
    /// 0x6071 target torque.
    TargetTorque,
    /// 0x6077 torque actual value.
    TorqueActual,
}

impl Live {
    /// Every live object with its index and the bits of its CiA 402 data type.
    pub const ALL: [(Live, u16, u8); 10] = [
        (Live::ErrorRegister, 0x1001, 8),
        (Live::ErrorCode, 0x603F, 16),
        (Live::Controlword, 0x6040, 16),
        (Live::Statusword, 0x6041, 16),
        (Live::Mode, 0x6060, 8),
        (Live::ModeDisplay, 0x6061, 8),
        (Live::Position, 0x6064, 32),
        (Live::Velocity, 0x606C, 32),
        (Live::TargetTorque, 0x6071, 16),
        (Live::TorqueActual, 0x6077, 16),
    ];

    /// The live object at `index:sub`, if it is one.
    pub fn of(index: u16, sub: u8) -> Option<Live> {
        if sub != 0 {
            return None;
        }
        Live::ALL.iter().find(|(_, i, _)| *i == index).map(|(l, _, _)| *l)
    }

    /// True for the values the drive produces (it alone writes them: an SDO write
    /// is refused whatever the data sheet's access type says).
    pub fn is_output(self) -> bool {
        !matches!(self, Live::Controlword | Live::Mode | Live::TargetTorque)
    }
}

/// Where a mapped value lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// A typed field of the device.
    Live(Live),
    /// A dictionary slot.
    Slot(usize),
}

/// Which way a PDO goes, seen from the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// RPDO: the device receives it (0x1400+n, 0x1600+n).
    Receive,
    /// TPDO: the device transmits it (0x1800+n, 0x1A00+n).
    Transmit,
}

impl Direction {
    /// The first communication parameter index.
    pub fn comm_base(self) -> u16 {
        match self {
            Direction::Receive => 0x1400,
            Direction::Transmit => 0x1800,
        }
    }
}

/// One PDO of the device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pdo {
    /// Receive or transmit.
    pub direction: Direction,
    /// Its number, 0-based (RPDO1 = 0).
    pub n: u16,
    /// Sub 1: COB-ID; bit 31 set = invalid.
    pub cob_id: u32,
    /// Sub 2: transmission type (1..=240: every n-th SYNC).
    pub transmission: u8,
    /// Sub 5: event timer, ms; on an RPDO the deadline monitor (CiA 301 §7.5.2.35), 0 = off.
    pub event_timer_ms: u16,
    /// Most entries the mapping takes.
    pub max_entries: u8,
    /// The committed mapping (sub 0 and the entries it counts).
    pub mapping: Mapping,
    /// Where each committed entry's value lives.
    pub sources: [Source; 8],
    /// When the RPDO last arrived while monitored (deadline monitoring).
    pub last_rx: Option<Instant>,
}

impl Pdo {
    /// The communication parameter index.
    pub fn comm_index(&self) -> u16 {
        self.direction.comm_base() + self.n
    }

    /// The mapping parameter index.
    pub fn map_index(&self) -> u16 {
        self.comm_index() + 0x200
    }

    /// True when the PDO exists (COB-ID bit 31 clear).
    pub fn is_valid(&self) -> bool {
        self.cob_id & PdoComm::INVALID == 0
    }

    /// The 11-bit CAN id.
    pub fn id(&self) -> u16 {
        (self.cob_id & 0x7FF) as u16
    }

    /// PDO `n` as the dictionary's values set it up, if the dictionary has both its
    /// communication and mapping objects. A default mapping that a master could
    /// not write is an error naming the data sheet's line.
    pub fn from_dictionary(dict: &Dictionary, direction: Direction, n: u16) -> Result<Option<Pdo>, EdsError> {
        let comm = direction.comm_base() + n;
        let map = comm + 0x200;
        let (Some(cob_slot), Some(count_slot)) = (dict.find(comm, 1), dict.find(map, 0)) else {
            return Ok(None);
        };
        let present = (1..=64u8).take_while(|s| dict.find(map, *s).is_some()).count() as u8;
        let high = dict.entry(count_slot).high.map_or(present as i128, |h| h.clamp(0, 64));
        let max_entries = (high as u8).min(present);
        let mut p = Pdo {
            direction,
            n,
            cob_id: dict.entry(cob_slot).raw() as u32,
            transmission: dict.get(comm, 2).unwrap_or(1) as u8,
            event_timer_ms: dict.get(comm, 5).unwrap_or(0) as u16,
            max_entries,
            mapping: Mapping::default(),
            sources: [Source::Slot(0); 8],
            last_rx: None,
        };
        let count = dict.entry(count_slot).raw() as u8;
        p.commit(dict, count).map_err(|code| {
            dict.error(count_slot, format!("[{map:04X}] the default mapping of {count} entries is refused: {code}"))
        })?;
        Ok(Some(p))
    }

    /// Check and commit a mapping of the first `count` entries the dictionary holds.
    fn commit(&mut self, dict: &Dictionary, count: u8) -> Result<(), AbortCode> {
        if count > self.max_entries {
            return Err(AbortCode::VALUE_TOO_HIGH);
        }
        let mut entries = [MapEntry::default(); 8];
        let mut sources = [Source::Slot(0); 8];
        let mut bits = 0u32;
        for k in 0..count as usize {
            let raw = dict.get(self.map_index(), k as u8 + 1).unwrap_or(0) as u32;
            let (e, s) = self.resolve(dict, raw)?;
            bits += e.bits as u32;
            if bits > 64 || k >= 8 {
                return Err(AbortCode::PDO_LENGTH);
            }
            entries[k] = e;
            sources[k] = s;
        }
        self.mapping = Mapping { entries, count };
        self.sources = sources;
        Ok(())
    }

    /// One mapping entry: it must name an existing, PDO-mappable sub-index of its
    /// exact length that this direction may carry (CiA 301 §7.5.2.36: else
    /// 0x06040041).
    fn resolve(&self, dict: &Dictionary, raw: u32) -> Result<(MapEntry, Source), AbortCode> {
        let e = MapEntry::from_u32(raw);
        let slot = dict.find(e.index, e.sub).ok_or(AbortCode::NOT_MAPPABLE)?;
        let entry = dict.entry(slot);
        let carried = match self.direction {
            Direction::Receive => entry.access.writable(),
            Direction::Transmit => entry.access.readable(),
        };
        if !entry.pdo_mappable || !carried || entry.data_type.bits() != Some(e.bits) || !e.bits.is_multiple_of(8) {
            return Err(AbortCode::NOT_MAPPABLE);
        }
        Ok((e, Live::of(e.index, e.sub).map_or(Source::Slot(slot), Source::Live)))
    }

    /// Check an SDO write of `raw` to sub `sub` of the communication (`mapping` =
    /// false) or mapping object, after the dictionary's own checks (existence,
    /// access, length, limits), and apply it to the PDO. The caller stores the
    /// value in the dictionary when this accepts it.
    ///
    /// The order CiA 301 §7.5.2.35–38 prescribes, and what breaks it:
    /// 1. invalidate (COB-ID bit 31); changing the COB-ID of a valid PDO → 0x08000022;
    /// 2. mapping sub 0 = 0; any mapping write while valid → 0x08000022;
    /// 3. entries; while sub 0 ≠ 0 → 0x08000022; not mappable → 0x06040041;
    /// 4. sub 0 = N: the entries checked again, more than 64 bits → 0x06040042;
    /// 5. transmission type (and a TPDO's inhibit time) while invalid, else
    ///    0x08000022; then the COB-ID without bit 31.
    pub fn write(&mut self, dict: &Dictionary, mapping: bool, sub: u8, raw: u64) -> Result<(), AbortCode> {
        if mapping {
            if self.is_valid() {
                return Err(abort::DEVICE_STATE);
            }
            if sub == 0 {
                return self.commit(dict, raw as u8);
            }
            if self.mapping.entries().is_empty() {
                if raw != 0 {
                    self.resolve(dict, raw as u32)?;
                }
                return Ok(());
            }
            return Err(abort::DEVICE_STATE);
        }
        match sub {
            1 => {
                let v = raw as u32;
                // Extended (29-bit) ids are not supported; an 11-bit id of 0 is NMT's.
                if v & 0x7FF == 0 || v & 0x3FFF_F800 != 0 {
                    return Err(AbortCode::VALUE_INVALID);
                }
                if self.is_valid() && v & PdoComm::INVALID == 0 && v != self.cob_id {
                    return Err(abort::DEVICE_STATE);
                }
                if v & PdoComm::INVALID == 0 && !self.is_valid() {
                    self.last_rx = None;
                }
                self.cob_id = v;
                Ok(())
            }
            2 => {
                if self.is_valid() {
                    return Err(abort::DEVICE_STATE);
                }
                // Synchronous types only: acyclic (0) and event-driven (254, 255)
                // transmission are not implemented by this device.
                let t = raw as u8;
                if t == 0 || t > 240 {
                    return Err(AbortCode::VALUE_INVALID);
                }
                self.transmission = t;
                Ok(())
            }
            3 if self.direction == Direction::Transmit && self.is_valid() => Err(abort::DEVICE_STATE),
            5 => {
                self.event_timer_ms = raw as u16;
                Ok(())
            }
            _ => Ok(()),
        }
    }
}
