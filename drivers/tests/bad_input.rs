//! Bad input from the bus: typed errors and counters, never a panic.

use drivers::canopen::emcy::Emcy;
use drivers::canopen::heartbeat::{self, HeartbeatConsumer};
use drivers::canopen::nmt::{self, NmtCommand, NmtSlave};
use drivers::canopen::pdo::{MapEntry, PdoMapping};
use drivers::canopen::sdo::{download_request, upload_request, AbortCode, SdoClient, SdoServer};
use drivers::canopen::sync::SyncConsumer;
use drivers::cia402::{EnableDriver, PowerStateMachine, State, Target};
use drivers::device::{CstDevice, DeviceConfig, DriveObjects, Identity};
use drivers::drive::DriveSet;
use drivers::master::{BusConfig, Master};
use drivers::time::{Duration, Instant};
use drivers::units::JointUnits;
use drivers::Frame;
use proptest::prelude::*;

fn device(node: u8) -> CstDevice {
    let id = Identity { vendor_id: 1, product_code: 2, revision: 3, serial: 4, name: "drive".into() };
    let mut d = CstDevice::new(
        DriveObjects::new(node, id, 5_000),
        DeviceConfig { vendor_rpdo_watchdog_syncs: 3, ..DeviceConfig::default() },
    );
    while d.poll_frame().is_some() {}
    d
}

fn sdo(d: &mut CstDevice, f: Frame) -> String {
    d.handle_frame(&f, Instant::ZERO);
    d.poll_frame().map(|f| f.to_string()).unwrap_or_default()
}

#[test]
fn device_answers_bad_sdo_as_the_standard_says() {
    let mut d = device(1);
    // Missing object, missing sub-index, read-only, too long (0x06070012), invalid mode.
    assert_eq!(sdo(&mut d, upload_request(1, 0x2345, 0)), "581#8045230000000206");
    assert_eq!(sdo(&mut d, upload_request(1, 0x1018, 9)), "581#8018100911000906");
    assert_eq!(sdo(&mut d, download_request(1, 0x6041, 0, &[0, 0]).unwrap()), "581#8041600002000106");
    assert_eq!(sdo(&mut d, download_request(1, 0x6060, 0, &[10, 0]).unwrap()), "581#8060600012000706");
    assert_eq!(sdo(&mut d, download_request(1, 0x6060, 0, &[1]).unwrap()), "581#8060600030000906");
    // Only CST (mode 10) is accepted; then 0x6061 shows it.
    assert_eq!(sdo(&mut d, download_request(1, 0x6060, 0, &[10]).unwrap()), "581#6060600000000000");
    assert_eq!(sdo(&mut d, upload_request(1, 0x6061, 0)), "581#4F6160000A000000");
    // Remapping a valid PDO is refused (0x08000022, not in the present state);
    // mapping a non-mappable object too (0x06040041).
    assert_eq!(sdo(&mut d, download_request(1, 0x1600, 0, &[0]).unwrap()), "581#8000160022000008");
    sdo(&mut d, download_request(1, 0x1400, 1, &0x8000_0201u32.to_le_bytes()).unwrap());
    sdo(&mut d, download_request(1, 0x1600, 0, &[0]).unwrap());
    assert_eq!(
        sdo(&mut d, download_request(1, 0x1600, 1, &0x1000_0020u32.to_le_bytes()).unwrap()),
        "581#8000160141000406"
    );
    // Identity and the name (segmented) are there.
    assert_eq!(sdo(&mut d, upload_request(1, 0x1018, 1)), "581#4318100101000000");
    assert_eq!(sdo(&mut d, upload_request(1, 0x1000, 0)), "581#4300100092010200");
    // SDO for another node: silence.
    assert_eq!(sdo(&mut d, upload_request(2, 0x1000, 0)), "");
}

#[test]
fn device_ignores_rpdo_before_operational_and_counts_bad_dlc() {
    let mut d = device(1);
    // Pre-operational: the RPDO is ignored and counted.
    d.handle_frame(&Frame::parse("201#0F00C800").unwrap(), Instant::ZERO);
    assert_eq!(d.counters().rpdo_not_operational, 1);
    assert_eq!(d.objects().target_torque, 0);
    d.handle_frame(&nmt::encode(NmtCommand::Start, 1), Instant::ZERO);
    // Wrong DLC: counted, EMCY 0x8210, nothing applied.
    d.handle_frame(&Frame::parse("201#0F00C8").unwrap(), Instant::ZERO);
    assert_eq!(d.counters().bad_frames, 1);
    assert_eq!(d.poll_frame().unwrap().to_string(), "081#1082110000000000");
    assert_eq!(d.objects().target_torque, 0);
    // NMT for another node changes nothing.
    d.handle_frame(&nmt::encode(NmtCommand::Stop, 7), Instant::ZERO);
    assert_eq!(d.nmt_state(), drivers::canopen::nmt::NmtState::Operational);
    // A SYNC with 2 bytes is malformed.
    assert!(!d.handle_frame(&Frame::parse("080#0102").unwrap(), Instant::ZERO));
    assert_eq!(d.counters().bad_frames, 2);
}

#[test]
fn device_quick_stops_when_rpdos_stop() {
    let mut d = device(1);
    d.handle_frame(&download_request(1, 0x6060, 0, &[10]).unwrap(), Instant::ZERO);
    d.handle_frame(&nmt::encode(NmtCommand::Start, 0), Instant::ZERO);
    for cw in [0x06u16, 0x07, 0x0F] {
        let f = Frame::new(0x201, &[cw as u8, 0, 100, 0]).unwrap();
        d.handle_frame(&f, Instant::ZERO);
        assert!(d.handle_frame(&Frame::parse("080#").unwrap(), Instant::ZERO));
        d.on_sync();
    }
    assert_eq!(d.power_state(), State::OperationEnabled);
    d.handle_frame(&Frame::new(0x201, &[0x0F, 0, 100, 0]).unwrap(), Instant::ZERO);
    assert_eq!(d.on_sync(), 100, "the torque of the last RPDO applies");
    while d.poll_frame().is_some() {}
    assert_eq!(d.on_sync(), 100);
    assert_eq!(d.on_sync(), 100);
    assert_eq!(d.on_sync(), 0, "third SYNC without an RPDO: quick stop");
    assert_eq!(d.power_state(), State::QuickStopActive);
    assert_eq!(d.poll_frame().unwrap().to_string(), "081#5082110000000000");
    d.on_sync();
    assert_eq!(d.power_state(), State::SwitchOnDisabled);
}

#[test]
fn tpdo_layout_is_byte_exact() {
    let mut d = device(2);
    d.handle_frame(&nmt::encode(NmtCommand::Start, 2), Instant::ZERO);
    d.handle_frame(&Frame::parse("080#").unwrap(), Instant::ZERO);
    d.on_sync();
    d.set_feedback(-123_456, 0, -250);
    d.transmit_tpdos();
    // statusword 0x0240 (switch on disabled, remote), position, torque actual.
    assert_eq!(d.poll_frame().unwrap().to_string(), "182#4002C01DFEFF06FF");
}

fn any_frame() -> impl Strategy<Value = Frame> {
    (0u16..0x800, proptest::collection::vec(any::<u8>(), 0..=8)).prop_map(|(id, d)| Frame::new(id, &d).unwrap())
}

/// Frames near the ids in use, so the decoders are actually exercised.
fn near_frame() -> impl Strategy<Value = Frame> {
    let ids = prop_oneof![
        Just(0x000u16),
        Just(0x080),
        Just(0x081),
        Just(0x181),
        Just(0x201),
        Just(0x581),
        Just(0x601),
        Just(0x701),
        0u16..0x800
    ];
    (ids, proptest::collection::vec(any::<u8>(), 0..=8)).prop_map(|(id, d)| Frame::new(id, &d).unwrap())
}

proptest! {
    #[test]
    fn decoders_never_panic(f in any_frame()) {
        let _ = nmt::decode(&f);
        let _ = heartbeat::decode(&f);
        let _ = Emcy::decode(&f);
        let _ = SyncConsumer::default().handle_frame(&f);
        let m = PdoMapping::new(&[MapEntry::new(0x6041, 0, 16), MapEntry::new(0x6064, 0, 32)]).unwrap();
        let _ = m.unpack(&f, |_, _| {});
        let _ = Frame::parse(&f.to_string()).map(|g| assert_eq!(g, f));
    }

    #[test]
    fn state_machines_never_panic(frames in proptest::collection::vec(near_frame(), 1..200)) {
        let mut dev = device(1);
        let mut nmt_slave = NmtSlave::new(1);
        let mut hb = HeartbeatConsumer::new(1, 100);
        let mut client = SdoClient::new(1, 50);
        let mut server = SdoServer::new(1);
        let mut od = DriveObjects::new(1, Identity { vendor_id: 0, product_code: 0, revision: 0, serial: 0, name: "x".repeat(40) }, 1000);
        let mut psm = PowerStateMachine::new();
        let mut drv = EnableDriver::new(Target::Enabled, 10, Instant::ZERO);
        let cfg = BusConfig {
        protocol: "cia402".into(),
            iface: "x".into(), bitrate: 1_000_000, sdo_timeout_ms: 5, boot_timeout_ms: 50,
            enable_step_timeout_ms: 5, heartbeat_ms: 10, heartbeat_timeout_ms: 30,
            missing_reply_cycles: 3, vendor_id: None,
            ..drivers::rig::fixture::bus_config()
        };
        let units = [JointUnits { node: 1, counts_per_rev: 1000, rated_torque_mnm: 1000, direction: 1, zero_offset_counts: 0 }];
        let mut master = Master::new(cfg, &units, Duration::from_micros(1000), Instant::ZERO);
        let _ = client.upload(0x1008, 0, Instant::ZERO);
        for (k, f) in frames.iter().enumerate() {
            let now = Instant::from_micros(k as u64 * 1000);
            if dev.handle_frame(f, now) {
                dev.on_sync();
                dev.transmit_tpdos();
            }
            dev.handle_timeout(now);
            while dev.poll_frame().is_some() {}
            let _ = nmt_slave.handle_frame(f);
            let _ = hb.handle_frame(f, now);
            hb.handle_timeout(now);
            let _ = client.handle_frame(f, now);
            let _ = client.handle_timeout(now);
            while client.poll_frame().is_some() {}
            let _ = server.handle_frame(f, &mut od);
            if f.len() >= 2 {
                let cw = u16::from_le_bytes([f.data()[0], f.data()[1]]);
                psm.handle_controlword(cw);
                let _ = drv.handle_statusword(cw, now);
            }
            master.handle_frame(f, now);
            master.handle_timeout(now);
            master.begin_cycle(now);
            master.end_cycle(&[f64::NAN], now);
            while master.poll_frame().is_some() {}
            while master.poll_event().is_some() {}
        }
        prop_assert!(dev.counters().bad_frames <= frames.len() as u64);
        let _ = AbortCode::GENERAL.to_string();
    }
}
