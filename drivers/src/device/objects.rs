//! The object dictionary of a CiA 402 cyclic-synchronous-torque drive.

use crate::canopen::cob;
use crate::canopen::pdo::{MapEntry, PdoComm, PdoMapping};
use crate::canopen::sdo::{AbortCode, ObjectDictionary};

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

/// Objects RPDOs may carry.
const RPDO_MAPPABLE: [(u16, u8); 3] = [(0x6040, 16), (0x6060, 8), (0x6071, 16)];
/// Objects TPDOs may carry.
const TPDO_MAPPABLE: [(u16, u8); 5] = [(0x6041, 16), (0x6061, 8), (0x6064, 32), (0x606C, 32), (0x6077, 16)];

/// One PDO's communication and mapping objects, as written by SDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoObjects {
    /// Communication parameters (0x1400+n / 0x1800+n).
    pub comm: PdoComm,
    /// Mapping entries (0x1600+n / 0x1A00+n, sub 1..8).
    pub entries: [u32; 8],
    /// Sub 0 of the mapping: the number of active entries.
    pub count: u8,
}

impl PdoObjects {
    fn new(cob_id: u32, entries: &[MapEntry]) -> PdoObjects {
        let mut e = [0u32; 8];
        for (i, m) in entries.iter().enumerate() {
            e[i] = m.to_u32();
        }
        PdoObjects { comm: PdoComm { cob_id, transmission: 1 }, entries: e, count: entries.len() as u8 }
    }

    /// The active mapping (checked when `count` was written).
    pub fn mapping(&self) -> PdoMapping {
        let n = self.count as usize;
        let mut es = [MapEntry::default(); 8];
        for (e, raw) in es.iter_mut().zip(&self.entries[..n]) {
            *e = MapEntry::from_u32(*raw);
        }
        PdoMapping::new(&es[..n]).unwrap_or_default()
    }
}

/// Everything the drive exposes over SDO, plus the process values PDOs carry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveObjects {
    /// Node id (for the default COB-IDs).
    pub node: u8,
    /// 0x1001 error register.
    pub error_register: u8,
    /// 0x1005 COB-ID SYNC.
    pub sync_cob_id: u32,
    /// 0x1006 communication cycle period, µs.
    pub cycle_period_us: u32,
    /// 0x1017 producer heartbeat time, ms.
    pub heartbeat_ms: u16,
    /// 0x1008 and 0x1018.
    pub identity: Identity,
    /// RPDO1..4.
    pub rpdo: [PdoObjects; 4],
    /// TPDO1..4.
    pub tpdo: [PdoObjects; 4],
    /// 0x6040 controlword (last written).
    pub controlword: u16,
    /// 0x6041 statusword (kept by the power state machine).
    pub statusword: u16,
    /// 0x6060 modes of operation.
    pub mode: i8,
    /// 0x6064 position actual value, counts.
    pub position: i32,
    /// 0x606C velocity actual value, counts/s.
    pub velocity: i32,
    /// 0x6071 target torque, per-mille of rated.
    pub target_torque: i16,
    /// 0x6076 motor rated torque, mN·m.
    pub rated_torque_mnm: u32,
    /// 0x6077 torque actual value, per-mille of rated.
    pub torque_actual: i16,
    /// Set when 0x6040 was written by SDO (the state machine must see it).
    pub controlword_written: bool,
}

impl DriveObjects {
    /// Power-on values: PDO1s with the CiA 402 CST mapping on the default COB-IDs,
    /// PDO2..4 off, mode 0 (none), heartbeat off.
    pub fn new(node: u8, identity: Identity, rated_torque_mnm: u32) -> DriveObjects {
        let n = node as u32;
        let off = |base: u16| PdoObjects::new(PdoComm::INVALID | (base as u32 + n), &[]);
        DriveObjects {
            node,
            error_register: 0,
            sync_cob_id: cob::SYNC as u32,
            cycle_period_us: 0,
            heartbeat_ms: 0,
            identity,
            rpdo: [
                PdoObjects::new(cob::RPDO[0] as u32 + n, &[MapEntry::new(0x6040, 0, 16), MapEntry::new(0x6071, 0, 16)]),
                off(cob::RPDO[1]),
                off(cob::RPDO[2]),
                off(cob::RPDO[3]),
            ],
            tpdo: [
                PdoObjects::new(
                    cob::TPDO[0] as u32 + n,
                    &[MapEntry::new(0x6041, 0, 16), MapEntry::new(0x6064, 0, 32), MapEntry::new(0x6077, 0, 16)],
                ),
                off(cob::TPDO[1]),
                off(cob::TPDO[2]),
                off(cob::TPDO[3]),
            ],
            controlword: 0,
            statusword: 0,
            mode: 0,
            position: 0,
            velocity: 0,
            target_torque: 0,
            rated_torque_mnm,
            torque_actual: 0,
            controlword_written: false,
        }
    }

    /// The raw value of a mappable object, for TPDO packing.
    pub fn pdo_value(&self, index: u16) -> u32 {
        match index {
            0x6040 => self.controlword as u32,
            0x6041 => self.statusword as u32,
            0x6060 | 0x6061 => self.mode as u8 as u32,
            0x6064 => self.position as u32,
            0x606C => self.velocity as u32,
            0x6071 => self.target_torque as u16 as u32,
            0x6077 => self.torque_actual as u16 as u32,
            _ => 0,
        }
    }

    fn pdo_write(&mut self, pdos: PdoKind, n: usize, mapping: bool, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        let table = match pdos {
            PdoKind::Rpdo => &mut self.rpdo,
            PdoKind::Tpdo => &mut self.tpdo,
        };
        let p = &mut table[n];
        if mapping {
            match sub {
                0 => {
                    let count = u8_of(data)?;
                    if count > 8 {
                        return Err(AbortCode::VALUE_TOO_HIGH);
                    }
                    if p.comm.is_valid() {
                        return Err(AbortCode::UNSUPPORTED);
                    }
                    let allowed: &[(u16, u8)] = match pdos {
                        PdoKind::Rpdo => &RPDO_MAPPABLE,
                        PdoKind::Tpdo => &TPDO_MAPPABLE,
                    };
                    let mut es = [MapEntry::default(); 8];
                    for (e, raw) in es.iter_mut().zip(&p.entries[..count as usize]) {
                        *e = MapEntry::from_u32(*raw);
                        if !allowed.contains(&(e.index, e.bits)) || e.sub != 0 {
                            return Err(AbortCode::NOT_MAPPABLE);
                        }
                    }
                    PdoMapping::new(&es[..count as usize])?;
                    p.count = count;
                    Ok(())
                }
                1..=8 => {
                    if p.count != 0 || p.comm.is_valid() {
                        return Err(AbortCode::UNSUPPORTED);
                    }
                    p.entries[sub as usize - 1] = u32_of(data)?;
                    Ok(())
                }
                _ => Err(AbortCode::NO_SUBINDEX),
            }
        } else {
            match sub {
                1 => {
                    let v = u32_of(data)?;
                    // The COB-ID may change only while the PDO is invalid (CiA 301).
                    if p.comm.is_valid() && v & PdoComm::INVALID == 0 && v != p.comm.cob_id {
                        return Err(AbortCode::VALUE_INVALID);
                    }
                    if v & 0x7FF == 0 || v & 0x1FFF_F800 != 0 {
                        return Err(AbortCode::VALUE_INVALID);
                    }
                    p.comm.cob_id = v;
                    Ok(())
                }
                2 => {
                    let t = u8_of(data)?;
                    // Synchronous (1..=240) and event-driven (254, 255) types exist;
                    // these drives run synchronously only.
                    if t == 0 || t > 240 {
                        return Err(AbortCode::VALUE_INVALID);
                    }
                    p.comm.transmission = t;
                    Ok(())
                }
                3 | 5 if matches!(pdos, PdoKind::Tpdo) => {
                    u16_of(data)?;
                    Ok(())
                }
                0 => Err(AbortCode::READ_ONLY),
                _ => Err(AbortCode::NO_SUBINDEX),
            }
        }
    }

    fn pdo_read(&self, pdos: PdoKind, n: usize, mapping: bool, sub: u8) -> Result<Vec<u8>, AbortCode> {
        let p = match pdos {
            PdoKind::Rpdo => &self.rpdo[n],
            PdoKind::Tpdo => &self.tpdo[n],
        };
        if mapping {
            return match sub {
                0 => Ok(vec![p.count]),
                1..=8 => Ok(p.entries[sub as usize - 1].to_le_bytes().to_vec()),
                _ => Err(AbortCode::NO_SUBINDEX),
            };
        }
        match (pdos, sub) {
            (PdoKind::Rpdo, 0) => Ok(vec![2]),
            (PdoKind::Tpdo, 0) => Ok(vec![5]),
            (_, 1) => Ok(p.comm.cob_id.to_le_bytes().to_vec()),
            (_, 2) => Ok(vec![p.comm.transmission]),
            (PdoKind::Tpdo, 3 | 5) => Ok(vec![0, 0]),
            _ => Err(AbortCode::NO_SUBINDEX),
        }
    }
}

#[derive(Clone, Copy)]
enum PdoKind {
    Rpdo,
    Tpdo,
}

fn exact<const N: usize>(data: &[u8]) -> Result<[u8; N], AbortCode> {
    data.try_into().map_err(|_| AbortCode::LENGTH)
}
fn u8_of(d: &[u8]) -> Result<u8, AbortCode> {
    exact::<1>(d).map(|b| b[0])
}
fn u16_of(d: &[u8]) -> Result<u16, AbortCode> {
    exact::<2>(d).map(u16::from_le_bytes)
}
fn u32_of(d: &[u8]) -> Result<u32, AbortCode> {
    exact::<4>(d).map(u32::from_le_bytes)
}

impl ObjectDictionary for DriveObjects {
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        let only0 = |v: Vec<u8>| {
            if sub == 0 {
                Ok(v)
            } else {
                Err(AbortCode::NO_SUBINDEX)
            }
        };
        match index {
            0x1000 => only0(DEVICE_TYPE_SERVO.to_le_bytes().to_vec()),
            0x1001 => only0(vec![self.error_register]),
            0x1005 => only0(self.sync_cob_id.to_le_bytes().to_vec()),
            0x1006 => only0(self.cycle_period_us.to_le_bytes().to_vec()),
            0x1008 => only0(self.identity.name.as_bytes().to_vec()),
            0x1017 => only0(self.heartbeat_ms.to_le_bytes().to_vec()),
            0x1018 => match sub {
                0 => Ok(vec![4]),
                1 => Ok(self.identity.vendor_id.to_le_bytes().to_vec()),
                2 => Ok(self.identity.product_code.to_le_bytes().to_vec()),
                3 => Ok(self.identity.revision.to_le_bytes().to_vec()),
                4 => Ok(self.identity.serial.to_le_bytes().to_vec()),
                _ => Err(AbortCode::NO_SUBINDEX),
            },
            0x1400..=0x1403 => self.pdo_read(PdoKind::Rpdo, (index - 0x1400) as usize, false, sub),
            0x1600..=0x1603 => self.pdo_read(PdoKind::Rpdo, (index - 0x1600) as usize, true, sub),
            0x1800..=0x1803 => self.pdo_read(PdoKind::Tpdo, (index - 0x1800) as usize, false, sub),
            0x1A00..=0x1A03 => self.pdo_read(PdoKind::Tpdo, (index - 0x1A00) as usize, true, sub),
            0x6040 => only0(self.controlword.to_le_bytes().to_vec()),
            0x6041 => only0(self.statusword.to_le_bytes().to_vec()),
            0x6060 | 0x6061 => only0(vec![self.mode as u8]),
            0x6064 => only0(self.position.to_le_bytes().to_vec()),
            0x606C => only0(self.velocity.to_le_bytes().to_vec()),
            0x6071 => only0(self.target_torque.to_le_bytes().to_vec()),
            0x6076 => only0(self.rated_torque_mnm.to_le_bytes().to_vec()),
            0x6077 => only0(self.torque_actual.to_le_bytes().to_vec()),
            _ => Err(AbortCode::NO_OBJECT),
        }
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        let need0 = || {
            if sub == 0 {
                Ok(())
            } else {
                Err(AbortCode::NO_SUBINDEX)
            }
        };
        match index {
            0x1000 | 0x1001 | 0x1008 | 0x1018 | 0x6041 | 0x6061 | 0x6064 | 0x606C | 0x6076 | 0x6077 => {
                self.read(index, sub)?;
                Err(AbortCode::READ_ONLY)
            }
            0x1005 => {
                need0()?;
                let v = u32_of(data)?;
                if v & 0x7FF == 0 {
                    return Err(AbortCode::VALUE_INVALID);
                }
                self.sync_cob_id = v & 0x7FF;
                Ok(())
            }
            0x1006 => {
                need0()?;
                self.cycle_period_us = u32_of(data)?;
                Ok(())
            }
            0x1017 => {
                need0()?;
                self.heartbeat_ms = u16_of(data)?;
                Ok(())
            }
            0x1400..=0x1403 => self.pdo_write(PdoKind::Rpdo, (index - 0x1400) as usize, false, sub, data),
            0x1600..=0x1603 => self.pdo_write(PdoKind::Rpdo, (index - 0x1600) as usize, true, sub, data),
            0x1800..=0x1803 => self.pdo_write(PdoKind::Tpdo, (index - 0x1800) as usize, false, sub, data),
            0x1A00..=0x1A03 => self.pdo_write(PdoKind::Tpdo, (index - 0x1A00) as usize, true, sub, data),
            0x6040 => {
                need0()?;
                self.controlword = u16_of(data)?;
                self.controlword_written = true;
                Ok(())
            }
            0x6060 => {
                need0()?;
                let m = u8_of(data)? as i8;
                // Only cyclic synchronous torque is implemented by these drives.
                if m != MODE_CST {
                    return Err(AbortCode::VALUE_INVALID);
                }
                self.mode = m;
                Ok(())
            }
            0x6071 => {
                need0()?;
                self.target_torque = u16_of(data)? as i16;
                Ok(())
            }
            _ => Err(AbortCode::NO_OBJECT),
        }
    }
}
