//! The drives the tests, benches and fuzz targets run the rig with: the paper's
//! two joints (shoulder 1,024,000 counts/rev and 50 N·m rated, elbow 655,360 and
//! 5 N·m) behind a CANopen master with hardware-like timeouts for a virtual clock.
//! Each user overrides what its case is about.

use crate::device::{CstDevice, DeviceConfig, DriveObjects, Identity};
use crate::master::BusConfig;
use crate::units::JointUnits;

/// A drive at `node` with `counts_per_rev` and `rated_torque_mnm`, not reversed,
/// no offset.
pub fn joint(node: u8, counts_per_rev: u32, rated_torque_mnm: u32) -> JointUnits {
    JointUnits { node, counts_per_rev, rated_torque_mnm, direction: 1, zero_offset_counts: 0 }
}

/// The two joints, nodes 1 and 2.
pub fn two_joints() -> [JointUnits; 2] {
    [joint(1, 1_024_000, 50_000), joint(2, 655_360, 5_000)]
}

/// The master's settings: SDO 50 ms, boot 500 ms, enable step 50 ms, heartbeat
/// 100 ms consumed at 300 ms, 3 missed replies, vendor id unchecked.
pub fn bus_config() -> BusConfig {
    BusConfig {
        protocol: "cia402".into(),
        iface: "rig".into(),
        bitrate: 1_000_000,
        sdo_timeout_ms: 50,
        boot_timeout_ms: 500,
        enable_step_timeout_ms: 50,
        heartbeat_ms: 100,
        heartbeat_timeout_ms: 300,
        missing_reply_cycles: 3,
        vendor_id: None,
        node_id: 127,
        gateway_heartbeat_ms: 20,
        gateway_heartbeat_timeout_ms: 100,
        abort_connection: 3,
        comm_error_behaviour: 0,
        rpdo_event_timer_ms: 0,
    }
}

/// An emulated drive for `u` serving the generic profile with `vendor_id`, whose
/// manufacturer-specific watchdog quick-stops it after
/// `vendor_rpdo_watchdog_syncs` SYNCs without an RPDO (0 = never, as a standard
/// drive).
pub fn device(u: &JointUnits, vendor_id: u32, vendor_rpdo_watchdog_syncs: u32) -> CstDevice {
    let id = Identity {
        vendor_id,
        product_code: 402,
        revision: 1,
        serial: u.node as u32,
        name: format!("drive {}", u.node),
    };
    CstDevice::new(
        DriveObjects::new(u.node, id, u.rated_torque_mnm),
        DeviceConfig { vendor_rpdo_watchdog_syncs, ..DeviceConfig::default() },
    )
}
