//! The object dictionary a CiA 402 cyclic-synchronous-torque drive serves: the
//! objects of a profile (a CiA 306 data sheet, [`super::profile`]), with the
//! behaviour of the objects that have one hooked in.
//!
//! The process values (0x6040, 0x6041, 0x6060/0x6061, 0x6064, 0x606C, 0x6071,
//! 0x6077, 0x1001, 0x603F) live in typed fields, the PDOs in [`Pdo`]s that mirror
//! their communication and mapping objects; every other sub-index is a plain
//! value in the [`Dictionary`]. An object the profile does not list does not
//! exist, whatever this module knows about it.

use super::abort;
use super::dictionary::{Dictionary, Value};
use super::pdo::{Direction, Live, Pdo, Source};
use super::profile;
use crate::canopen::cob;
use crate::canopen::sdo::{AbortCode, ObjectDictionary};
use crate::eds::{Eds, EdsError};

/// 0x1018 identity and 0x1008 name of a drive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// 0x1018:1 vendor id.
    pub vendor_id: u32,
    /// 0x1018:2 product code.
    pub product_code: u32,
    /// 0x1018:3 revision number.
    pub revision: u32,
    /// 0x1018:4 serial number.
    pub serial: u32,
    /// 0x1008 manufacturer device name.
    pub name: String,
}

/// 0x1000 device type of a CiA 402 servo drive: profile 402 (0x0192), servo (bit 17).
pub const DEVICE_TYPE_SERVO: u32 = 0x0002_0192;
/// 0x6060 value of cyclic synchronous torque mode.
pub const MODE_CST: i8 = 10;

/// What an SDO write changed that the device must act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Written {
    /// 0x6040: the power state machine must see the controlword.
    pub(crate) controlword: bool,
    /// 0x1017: the producer heartbeat time.
    pub(crate) heartbeat: bool,
    /// 0x1016 sub n: a consumer heartbeat entry (its sub-index).
    pub(crate) consumer: Option<u8>,
}

/// Everything the drive exposes over SDO and PDO.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveObjects {
    /// Node id (for the default COB-IDs and `$NODEID`).
    pub node: u8,
    dict: Dictionary,
    /// RPDOs the profile has, in order.
    pub rpdo: Vec<Pdo>,
    /// TPDOs the profile has, in order.
    pub tpdo: Vec<Pdo>,
    /// 0x1001 error register.
    pub error_register: u8,
    /// 0x603F error code (the last error's EMCY code).
    pub error_code: u16,
    /// 0x6040 controlword (last written).
    pub controlword: u16,
    /// 0x6041 statusword (kept by the power state machine).
    pub statusword: u16,
    /// 0x6060 modes of operation (0x6061 displays it).
    pub mode: i8,
    /// 0x6064 position actual value, counts.
    pub position: i32,
    /// 0x606C velocity actual value, counts/s.
    pub velocity: i32,
    /// 0x6071 target torque, per-mille of rated.
    pub target_torque: i16,
    /// 0x6077 torque actual value, per-mille of rated.
    pub torque_actual: i16,
    /// What the last SDO write changed (taken by the device).
    pub(crate) written: Written,
}

impl DriveObjects {
    /// The built-in generic profile (`generic.eds`) for `node`, with `identity`
    /// and `rated_torque_mnm` (0x6076) in place of the data sheet's values.
    pub fn new(node: u8, identity: Identity, rated_torque_mnm: u32) -> DriveObjects {
        DriveObjects::from_eds(&profile::generic(), node, &identity, rated_torque_mnm)
            .expect("the built-in generic profile serves any node (tested)")
    }

    /// The dictionary `eds` describes for `node` (1..=127), with the owner's
    /// `identity` (0x1018 sub 1..4, 0x1008) and `rated_torque_mnm` (0x6076) over the
    /// sheet's values, as a DCF would set them. Errors name the file and line.
    pub fn from_eds(eds: &Eds, node: u8, identity: &Identity, rated_torque_mnm: u32) -> Result<DriveObjects, EdsError> {
        profile::check(eds, node)?;
        let mut dict = Dictionary::from_eds(eds, node)?;
        for (sub, v) in
            [identity.vendor_id, identity.product_code, identity.revision, identity.serial].into_iter().enumerate()
        {
            dict.set_num(0x1018, sub as u8 + 1, v as u64);
        }
        dict.set_bytes(0x1008, 0, identity.name.as_bytes());
        dict.set_num(0x6076, 0, rated_torque_mnm as u64);
        let pdos = |direction: Direction, declared: Option<u16>| -> Result<Vec<Pdo>, EdsError> {
            let mut out = Vec::new();
            for n in 0..512 {
                if let Some(p) = Pdo::from_dictionary(&dict, direction, n)? {
                    out.push(p);
                }
            }
            if let Some(d) = declared.filter(|d| *d as usize > out.len()) {
                let kind = if direction == Direction::Receive { "NrOfRXPDO" } else { "NrOfTXPDO" };
                return Err(EdsError {
                    origin: eds.origin.clone(),
                    line: 0,
                    message: format!(
                        "[DeviceInfo] {kind}={d}, but {} PDOs have both their communication and mapping objects",
                        out.len()
                    ),
                });
            }
            Ok(out)
        };
        let rpdo = pdos(Direction::Receive, profile::declared_pdos(eds, "nrofrxpdo"))?;
        let tpdo = pdos(Direction::Transmit, profile::declared_pdos(eds, "nroftxpdo"))?;
        let num = |i: u16| dict.get(i, 0).unwrap_or(0);
        Ok(DriveObjects {
            node,
            rpdo,
            tpdo,
            error_register: num(0x1001) as u8,
            error_code: num(0x603F) as u16,
            controlword: num(0x6040) as u16,
            statusword: 0,
            mode: num(0x6060) as u8 as i8,
            position: 0,
            velocity: 0,
            target_torque: num(0x6071) as u16 as i16,
            torque_actual: 0,
            written: Written::default(),
            dict,
        })
    }

    /// The dictionary (every sub-index the profile lists).
    pub fn dictionary(&self) -> &Dictionary {
        &self.dict
    }

    /// True when the profile has the object.
    pub fn has(&self, index: u16) -> bool {
        self.dict.has_object(index)
    }

    /// A numeric sub-index's raw value, if it exists.
    pub fn value(&self, index: u16, sub: u8) -> Option<u64> {
        self.dict.get(index, sub)
    }

    /// 0x1005 COB-ID SYNC (0x80 where the profile has no 0x1005).
    pub fn sync_id(&self) -> u16 {
        self.dict.get(0x1005, 0).map_or(cob::SYNC, |v| (v & 0x7FF) as u16)
    }

    /// 0x1017 producer heartbeat time, ms (0 = none).
    pub fn heartbeat_ms(&self) -> u16 {
        self.dict.get(0x1017, 0).unwrap_or(0) as u16
    }

    /// 0x1016 sub `n`: (producer node, consumer time ms), when the entry is in use.
    pub fn consumer(&self, n: u8) -> Option<(u8, u16)> {
        let v = self.dict.get(0x1016, n)? as u32;
        let (node, ms) = ((v >> 16) as u8, v as u16);
        (node != 0 && ms != 0).then_some((node, ms))
    }

    /// Sub-indices of 0x1016 that hold consumer entries.
    pub fn consumer_subs(&self) -> impl Iterator<Item = u8> + '_ {
        (1..=127u8).filter(|s| self.dict.find(0x1016, *s).is_some())
    }

    /// 0x6007 abort connection option code (0 where the profile has no 0x6007).
    pub fn abort_connection_option(&self) -> i16 {
        self.dict.get(0x6007, 0).unwrap_or(0) as u16 as i16
    }

    /// 0x1029 sub 1 error behaviour on a communication error (1, no state change,
    /// where the profile has no 0x1029).
    pub fn communication_error_behaviour(&self) -> u8 {
        self.dict.get(0x1029, 1).unwrap_or(1) as u8
    }

    /// 0x6072 max torque, per-mille of rated (`i16::MAX` where the profile has none).
    pub fn max_torque(&self) -> i16 {
        self.dict.get(0x6072, 0).map_or(i16::MAX, |v| v.min(i16::MAX as u64) as i16)
    }

    /// Is modes of operation `m` supported (0x6502, CiA 402 §6.2.4: bit m−1 for the
    /// modes 1..=10)? A profile without 0x6502 supports CST only; 0 (no mode) always.
    pub fn mode_supported(&self, m: i8) -> bool {
        match (m, self.dict.get(0x6502, 0)) {
            (0, _) => true,
            (1..=10, Some(modes)) => modes & (1 << (m - 1)) != 0,
            (_, None) => m == MODE_CST,
            _ => false,
        }
    }

    /// Reset the communication area (0x1000..=0x1FFF) to `power_on`'s values
    /// (NMT reset communication, CiA 301 §7.3.2.2.2); the application objects keep
    /// theirs.
    pub fn reset_communication(&mut self, power_on: &DriveObjects) {
        self.dict.restore(&power_on.dict, 0x1000..=0x1FFF);
        self.rpdo.clone_from(&power_on.rpdo);
        self.tpdo.clone_from(&power_on.tpdo);
        self.error_register = power_on.error_register;
        self.written = Written::default();
    }

    /// The raw value of a mapped source, for TPDO packing.
    #[inline]
    pub fn source_value(&self, s: Source) -> u64 {
        match s {
            Source::Slot(i) => self.dict.entry(i).raw(),
            Source::Live(l) => self.live(l) as u64,
        }
    }

    fn live(&self, l: Live) -> u32 {
        match l {
            Live::ErrorRegister => self.error_register as u32,
            Live::ErrorCode => self.error_code as u32,
            Live::Controlword => self.controlword as u32,
            Live::Statusword => self.statusword as u32,
            Live::Mode | Live::ModeDisplay => self.mode as u8 as u32,
            Live::Position => self.position as u32,
            Live::Velocity => self.velocity as u32,
            Live::TargetTorque => self.target_torque as u16 as u32,
            Live::TorqueActual => self.torque_actual as u16 as u32,
        }
    }

    /// Store an RPDO's value for `s`. Returns true when it was the controlword.
    /// A mode the drive does not support is ignored (an SDO write of it aborts).
    #[inline]
    pub fn receive(&mut self, s: Source, raw: u64) -> bool {
        match s {
            Source::Slot(i) => {
                if self.dict.entry(i).check_limits(raw).is_ok() {
                    self.dict.set(i, Value::Num(raw));
                }
            }
            Source::Live(Live::Controlword) => {
                self.controlword = raw as u16;
                return true;
            }
            Source::Live(Live::TargetTorque) => {
                // Out-of-range set-points are limited to 0x6071's limits.
                let t = raw as u16 as i16 as i128;
                let e = self.dict.find(0x6071, 0).map(|i| self.dict.entry(i));
                let (lo, hi) = e.map_or((i16::MIN as i128, i16::MAX as i128), |e| {
                    (e.low.unwrap_or(i16::MIN as i128), e.high.unwrap_or(i16::MAX as i128))
                });
                self.target_torque = t.clamp(lo, hi) as i16;
            }
            Source::Live(Live::Mode) => {
                let m = raw as u8 as i8;
                if self.mode_supported(m) {
                    self.mode = m;
                }
            }
            Source::Live(_) => {}
        }
        false
    }

    /// The hook of each object with behaviour, after the generic checks passed.
    fn write_hook(&mut self, index: u16, sub: u8, slot: usize, raw: u64) -> Result<(), AbortCode> {
        match (index, Live::of(index, sub)) {
            (_, Some(Live::Controlword)) => {
                self.controlword = raw as u16;
                self.written.controlword = true;
            }
            (_, Some(Live::Mode)) => {
                let m = raw as u8 as i8;
                if !self.mode_supported(m) {
                    return Err(AbortCode::VALUE_INVALID);
                }
                self.mode = m;
            }
            (_, Some(Live::TargetTorque)) => self.target_torque = raw as u16 as i16,
            (_, Some(_)) => return Err(AbortCode::READ_ONLY),
            // 0x1005: bit 30 (the device produces SYNC) and 29-bit ids are not supported.
            (0x1005, _) if raw & 0x7FF == 0 || raw & 0x7FFF_F800 != 0 => return Err(AbortCode::VALUE_INVALID),
            (0x1016, _) if sub > 0 => {
                // CiA 301 §7.5.2.12: bits 24..31 reserved; one entry per producer.
                let (node, ms) = ((raw >> 16) as u8, raw as u16);
                if raw >> 24 != 0 {
                    return Err(AbortCode::VALUE_INVALID);
                }
                if node != 0
                    && ms != 0
                    && self.consumer_subs().any(|s| s != sub && self.consumer(s).is_some_and(|c| c.0 == node))
                {
                    return Err(abort::INCOMPATIBLE);
                }
                self.written.consumer = Some(sub);
            }
            (0x1017, _) => self.written.heartbeat = true,
            // PDO communication and mapping, 0x1400..=0x1BFF.
            (0x1400..=0x1BFF, _) => {
                let mapping = matches!(index, 0x1600..=0x17FF | 0x1A00..=0x1BFF);
                let comm = if mapping { index - 0x200 } else { index };
                let pdos = if comm < 0x1800 { &mut self.rpdo } else { &mut self.tpdo };
                if let Some(p) = pdos.iter_mut().find(|p| p.comm_index() == comm) {
                    // The write is checked against the dictionary as it will be:
                    // stored first, undone on refusal.
                    let old = self.dict.entry(slot).value.clone();
                    self.dict.set(slot, Value::Num(raw));
                    if let Err(code) = p.write(&self.dict, mapping, sub, raw) {
                        self.dict.set(slot, old);
                        return Err(code);
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }
}

impl ObjectDictionary for DriveObjects {
    /// CiA 301 SDO upload: 0x06020000 no object, 0x06090011 no sub-index,
    /// 0x06010001 write-only; the live values from their fields.
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        let slot = self.dict.slot(index, sub)?;
        let e = self.dict.entry(slot);
        if !e.access.readable() {
            return Err(AbortCode::WRITE_ONLY);
        }
        Ok(match Live::of(index, sub) {
            Some(l) => {
                let w = e.width().unwrap_or(4);
                self.live(l).to_le_bytes()[..w.min(4)].to_vec()
            }
            None => e.bytes(),
        })
    }

    /// CiA 301 SDO download: existence, 0x06010002 read-only/const, length
    /// (0x06070012/13), limits (0x06090031/32), then the object's own rules.
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        let slot = self.dict.slot(index, sub)?;
        let e = self.dict.entry(slot);
        if !e.access.writable() {
            return Err(AbortCode::READ_ONLY);
        }
        let value = e.check_write(data)?;
        if let Value::Num(raw) = value {
            self.write_hook(index, sub, slot, raw)?;
        }
        self.dict.set(slot, value);
        Ok(())
    }
}
