//! The SDO set-up a master runs on each drive before starting it.

use crate::canopen::cob;
use crate::canopen::pdo::{MapEntry, PdoComm};
use crate::device::MODE_CST;

/// What a read must show.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// 0x1000: low 16 bits are profile 402.
    Profile402,
    /// Exactly this value.
    Equals(u32),
    /// Anything (recorded only).
    Any,
}

/// One SDO step of the set-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Write `len` bytes of `value` (little-endian) to `index:sub`.
    Write {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Value.
        value: u32,
        /// Size in bytes (1, 2 or 4).
        len: u8,
    },
    /// Read `index:sub` and check it.
    Read {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The check.
        expect: Expect,
    },
}

/// The RPDO1 mapping the master uses: controlword, target torque (4 bytes).
pub const RPDO1_MAP: [MapEntry; 2] = [MapEntry::new(0x6040, 0, 16), MapEntry::new(0x6071, 0, 16)];
/// The TPDO1 mapping the master uses: statusword, position actual, torque actual
/// (8 bytes). Velocity is derived on the host: a second TPDO with 0x606C would
/// raise the bus load from about 52 % to about 70 % at 1 kHz.
pub const TPDO1_MAP: [MapEntry; 3] =
    [MapEntry::new(0x6041, 0, 16), MapEntry::new(0x6064, 0, 32), MapEntry::new(0x6077, 0, 16)];

const fn w(index: u16, sub: u8, value: u32, len: u8) -> Step {
    Step::Write { index, sub, value, len }
}

/// The set-up of one drive: check the profile and rated torque, CST mode, cycle
/// period, zero torque, PDO1 remapped both ways (transmission type 1), heartbeat.
pub fn drive_setup(
    node: u8,
    cycle_period_us: u32,
    heartbeat_ms: u16,
    rated_torque_mnm: u32,
    vendor_id: Option<u32>,
) -> Vec<Step> {
    let n = node as u32;
    let rpdo = cob::RPDO[0] as u32 + n;
    let tpdo = cob::TPDO[0] as u32 + n;
    let mut s = vec![Step::Read { index: 0x1000, sub: 0, expect: Expect::Profile402 }];
    s.push(Step::Read { index: 0x1018, sub: 1, expect: vendor_id.map_or(Expect::Any, Expect::Equals) });
    s.push(Step::Read { index: 0x6076, sub: 0, expect: Expect::Equals(rated_torque_mnm) });
    s.extend([
        w(0x6071, 0, 0, 2),
        w(0x6060, 0, MODE_CST as u8 as u32, 1),
        Step::Read { index: 0x6061, sub: 0, expect: Expect::Equals(MODE_CST as u8 as u32) },
        w(0x1006, 0, cycle_period_us, 4),
        // RPDO1: invalidate, clear, map, count, type 1, validate.
        w(0x1400, 1, PdoComm::INVALID | rpdo, 4),
        w(0x1600, 0, 0, 1),
    ]);
    for (i, e) in RPDO1_MAP.iter().enumerate() {
        s.push(w(0x1600, i as u8 + 1, e.to_u32(), 4));
    }
    s.extend([w(0x1600, 0, RPDO1_MAP.len() as u32, 1), w(0x1400, 2, 1, 1), w(0x1400, 1, rpdo, 4)]);
    s.extend([w(0x1800, 1, PdoComm::INVALID | tpdo, 4), w(0x1A00, 0, 0, 1)]);
    for (i, e) in TPDO1_MAP.iter().enumerate() {
        s.push(w(0x1A00, i as u8 + 1, e.to_u32(), 4));
    }
    s.extend([w(0x1A00, 0, TPDO1_MAP.len() as u32, 1), w(0x1800, 2, 1, 1), w(0x1800, 1, tpdo, 4)]);
    s.push(w(0x1017, 0, heartbeat_ms as u32, 2));
    s
}
