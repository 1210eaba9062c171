//! Profiles: the CiA 306 data sheets a device serves, the built-in generic one
//! included, and what a sheet must hold for this device to serve it.

use super::pdo::Live;
use crate::eds::{DataType, Eds, EdsError};

/// The emulator's own dictionary as a CiA 306 EDS: a CiA 402 servo drive in
/// cyclic synchronous torque mode with four RPDOs and four TPDOs of up to eight
/// entries, heartbeat consumer (0x1016), error behaviour (0x1029) and abort
/// connection option code (0x6007).
pub const GENERIC_EDS: &str = include_str!("generic.eds");

/// The name a config gives the built-in profile.
pub const GENERIC: &str = "generic";

/// The built-in generic profile, parsed.
pub fn generic() -> Eds {
    Eds::parse(GENERIC_EDS, "generic.eds").expect("the built-in generic profile reads (tested)")
}

/// Objects without which the device cannot work: CiA 301's mandatory ones
/// (§7.5.2: 0x1000, 0x1001, 0x1018) and the CiA 402 objects of the cyclic
/// synchronous torque mode the device runs (controlword, statusword, modes of
/// operation, target torque).
pub const REQUIRED: [(u16, &str); 7] = [
    (0x1000, "device type"),
    (0x1001, "error register"),
    (0x1018, "identity"),
    (0x6040, "controlword"),
    (0x6041, "statusword"),
    (0x6060, "modes of operation"),
    (0x6071, "target torque"),
];

/// Can `eds` be served at `node`? The required objects present, each process
/// value of its CiA 402 data type, a DCF commissioned for this node.
pub fn check(eds: &Eds, node: u8) -> Result<(), EdsError> {
    let err = |line: usize, message: String| EdsError { origin: eds.origin.clone(), line, message };
    if !(1..=127).contains(&node) {
        return Err(err(0, format!("node id {node}: CANopen node ids are 1..=127")));
    }
    if let Some(n) = eds.node_id.filter(|n| *n != node) {
        return Err(err(0, format!("the DCF is commissioned for node {n}, the drive is node {node}")));
    }
    for (index, name) in REQUIRED {
        if !eds.has(index) {
            return Err(err(0, format!("no object 0x{index:04X} ({name}), which a CiA 402 CST drive needs")));
        }
    }
    for (_, index, bits) in Live::ALL {
        let Some(s) = eds.sub(index, 0) else { continue };
        let want = match index {
            0x6060 | 0x6061 | 0x6064 | 0x606C | 0x6071 | 0x6077 => DataType::Integer(bits),
            _ => DataType::Unsigned(bits),
        };
        if s.data_type != want {
            return Err(err(s.line, format!("[{index:04X}] is {:?}; CiA 301/402 make it {want:?}", s.data_type)));
        }
    }
    Ok(())
}

/// `[DeviceInfo] NrOfRXPDO` / `NrOfTXPDO` (`key` in lower case), when given.
pub fn declared_pdos(eds: &Eds, key: &str) -> Option<u16> {
    let v = eds.device_info.get(key)?;
    crate::eds::parse_number(v).ok().and_then(|n| u16::try_from(n.at(0)).ok())
}
