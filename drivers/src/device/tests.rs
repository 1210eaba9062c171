//! The device against CiA 301/402, one rule a test, byte-exact where a frame is
//! the answer.

use super::*;
use crate::canopen::sdo::{download_request, upload_request, AbortCode, SdoClient, SdoDone, SdoError};
use crate::eds::{Access, Eds};

const NODE: u8 = 1;

fn identity() -> Identity {
    Identity { vendor_id: 0x5A1, product_code: 0x402, revision: 0x1_0000, serial: 1001, name: "axis one".into() }
}

fn ms(t: u64) -> Instant {
    Instant::from_micros(t * 1000)
}

fn device_of(eds: &Eds, cfg: DeviceConfig) -> CstDevice {
    let od = DriveObjects::from_eds(eds, NODE, &identity(), 5_000).unwrap_or_else(|e| panic!("{e}"));
    let mut d = CstDevice::new(od, cfg);
    drain(&mut d);
    d
}

fn device() -> CstDevice {
    device_of(&profile::generic(), DeviceConfig::default())
}

fn drain(d: &mut CstDevice) -> Vec<String> {
    std::iter::from_fn(|| d.poll_frame()).map(|f| f.to_string()).collect()
}

/// Write `data` to `index:sub` by SDO; the reply frame.
fn write(d: &mut CstDevice, index: u16, sub: u8, data: &[u8]) -> String {
    d.handle_frame(&download_request(NODE, index, sub, data).unwrap(), Instant::ZERO);
    drain(d).join(" ")
}

fn write_u32(d: &mut CstDevice, index: u16, sub: u8, v: u32) -> String {
    write(d, index, sub, &v.to_le_bytes())
}

fn read(d: &mut CstDevice, index: u16, sub: u8) -> String {
    d.handle_frame(&upload_request(NODE, index, sub), Instant::ZERO);
    drain(d).join(" ")
}

/// A full SDO upload (expedited or segmented) through an SDO client.
fn upload(d: &mut CstDevice, index: u16, sub: u8) -> Result<Vec<u8>, SdoError> {
    let mut c = SdoClient::new(NODE, 50);
    c.upload(index, sub, Instant::ZERO).unwrap();
    for _ in 0..64 {
        let req = c.poll_frame().expect("the client asks");
        d.handle_frame(&req, Instant::ZERO);
        let reply = d.poll_frame().expect("the device answers");
        match c.handle_frame(&reply, Instant::ZERO) {
            Some(Ok(SdoDone::Uploaded { data, .. })) => return Ok(data),
            Some(Ok(other)) => panic!("{other:?}"),
            Some(Err(e)) => return Err(e),
            None => {}
        }
    }
    panic!("upload of {index:04X}:{sub:02X} never finished");
}

const OK: &str = "581#6000000000000000";

/// The confirmation of a write to `index:sub`.
fn ok(index: u16, sub: u8) -> String {
    let i = index.to_le_bytes();
    format!("581#60{:02X}{:02X}{:02X}00000000", i[0], i[1], sub)
}

fn sync(d: &mut CstDevice) -> i16 {
    assert!(d.handle_frame(&Frame::parse("080#").unwrap(), Instant::ZERO), "a SYNC in operational");
    let t = d.on_sync();
    d.transmit_tpdos();
    t
}

/// Operational and operation enabled in CST, target torque `torque`.
fn enabled(d: &mut CstDevice, torque: i16) {
    assert_eq!(write(d, 0x6060, 0, &[10]), ok(0x6060, 0));
    d.handle_frame(&nmt::encode(NmtCommand::Start, NODE), Instant::ZERO);
    let t = torque.to_le_bytes();
    for cw in [0x06u8, 0x07, 0x0F] {
        d.handle_frame(&Frame::new(0x201, &[cw, 0, t[0], t[1]]).unwrap(), Instant::ZERO);
        sync(d);
    }
    assert_eq!(d.power_state(), State::OperationEnabled);
    assert_eq!(sync(d), torque);
    drain(d);
}

#[test]
fn ok_frames_are_what_the_helper_builds() {
    assert_eq!(ok(0x0000, 0), OK);
    assert_eq!(ok(0x1600, 1), "581#6000160100000000");
}

/// Every readable sub-index of the generic data sheet uploads as its default
/// (the owner's identity, name and rated torque in place of the sheet's), live
/// process values aside; every object it does not list is absent.
#[test]
fn the_device_serves_exactly_what_the_generic_sheet_says() {
    let eds = profile::generic();
    let mut d = device();
    let live = [0x6041u16, 0x6064, 0x606C, 0x6077];
    let mut checked = 0;
    for (&index, object) in &eds.objects {
        for (&sub, s) in &object.subs {
            let got = upload(&mut d, index, sub);
            if !s.access.readable() {
                assert!(matches!(got, Err(SdoError::Abort { code: AbortCode::WRITE_ONLY, .. })), "{index:04X}");
                continue;
            }
            let got = got.unwrap_or_else(|e| panic!("{e}"));
            let want: Vec<u8> = match (index, sub) {
                (0x1018, 1) => 0x5A1u32.to_le_bytes().to_vec(),
                (0x1018, 2) => 0x402u32.to_le_bytes().to_vec(),
                (0x1018, 3) => 0x1_0000u32.to_le_bytes().to_vec(),
                (0x1018, 4) => 1001u32.to_le_bytes().to_vec(),
                (0x1008, 0) => b"axis one".to_vec(),
                (0x6076, 0) => 5_000u32.to_le_bytes().to_vec(),
                (i, _) if live.contains(&i) => continue,
                _ => {
                    let v = s.default.map_or(0, |n| n.at(NODE)) as u64;
                    let w = s.data_type.bits().expect("numeric").div_ceil(8) as usize;
                    v.to_le_bytes()[..w].to_vec()
                }
            };
            assert_eq!(got, want, "{index:04X}sub{sub:X} {}", s.name);
            checked += 1;
        }
        let beyond = (0..=255u8).rev().find(|s| !object.subs.contains_key(s)).unwrap();
        assert!(
            matches!(upload(&mut d, index, beyond), Err(SdoError::Abort { code: AbortCode::NO_SUBINDEX, .. })),
            "{index:04X}sub{beyond:X}"
        );
    }
    assert!(checked > 120, "{checked} sub-indices");
    for index in (0..=0xFFFFu16).filter(|i| !eds.has(*i)) {
        let i = index.to_le_bytes();
        assert_eq!(read(&mut d, index, 0), format!("581#80{:02X}{:02X}0000000206", i[0], i[1]), "{index:04X}");
    }
}

#[test]
fn the_generic_sheet_has_what_the_emulator_promises() {
    let e = profile::generic();
    let sub = |i, s| e.sub(i, s).unwrap_or_else(|| panic!("{i:04X}sub{s:X}"));
    assert_eq!(e.device_info.get("nrofrxpdo").map(String::as_str), Some("4"));
    assert_eq!(sub(0x1006, 0).access, Access::Rw);
    assert_eq!(sub(0x1005, 0).access, Access::Rw);
    assert_eq!(e.objects[&0x1016].subs.len(), 3, "two consumer entries");
    assert_eq!(sub(0x6007, 0).default.map(|n| n.at(1)), Some(3), "quick stop");
    assert_eq!(sub(0x60C2, 2).default.map(|n| n.at(1)), Some(-3), "ms");
    assert_eq!(sub(0x6502, 0).default.map(|n| n.at(1)), Some(0x200), "CST, bit 9");
    assert!(sub(0x6071, 0).low.is_some() && sub(0x6071, 0).high.is_some());
    assert!(e.has(0x603F) && e.has(0x6072) && e.has(0x1029));
    let od = DriveObjects::new(3, identity(), 1000);
    assert_eq!((od.rpdo.len(), od.tpdo.len()), (4, 4));
    assert!(od.rpdo.iter().chain(&od.tpdo).all(|p| p.max_entries == 8));
    assert_eq!(od.tpdo[0].cob_id, 0x183);
    assert_eq!(od.rpdo[1].cob_id, 0x8000_0303);
}

#[test]
fn absent_objects_and_sub_indices() {
    let mut d = device();
    assert_eq!(read(&mut d, 0x2345, 0), "581#8045230000000206");
    assert_eq!(write(&mut d, 0x2345, 0, &[1]), "581#8045230000000206");
    assert_eq!(read(&mut d, 0x1018, 9), "581#8018100911000906");
    assert_eq!(write(&mut d, 0x6040, 1, &[0, 0]), "581#8040600111000906");
}

#[test]
fn access_types() {
    let mut d = device();
    // ro and const are not written (0x06010002).
    assert_eq!(write(&mut d, 0x6041, 0, &[0, 0]), "581#8041600002000106");
    assert_eq!(write(&mut d, 0x1008, 0, &[0x41]), "581#8008100002000106");
    assert_eq!(write_u32(&mut d, 0x1018, 1, 7), "581#8018100102000106");
    // A wo object is not read (0x06010001).
    let wo = format!("{}[2000]\nDataType=0x0007\nAccessType=wo\nDefaultValue=0\n", profile::GENERIC_EDS);
    let mut d = device_of(&Eds::parse(&wo, "wo.eds").unwrap(), DeviceConfig::default());
    assert_eq!(read(&mut d, 0x2000, 0), "581#8000200001000106");
    assert_eq!(write_u32(&mut d, 0x2000, 0, 5), ok(0x2000, 0));
}

#[test]
fn lengths_that_do_not_match_the_type() {
    let mut d = device();
    assert_eq!(write(&mut d, 0x6040, 0, &[6]), "581#8040600013000706", "too short");
    assert_eq!(write(&mut d, 0x6040, 0, &[6, 0, 0]), "581#8040600012000706", "too long");
    assert_eq!(write(&mut d, 0x1017, 0, &[100]), "581#8017100013000706");
    assert_eq!(write(&mut d, 0x1006, 0, &[0xE8, 0x03]), "581#8006100013000706");
}

#[test]
fn values_outside_the_limits() {
    let mut d = device();
    assert_eq!(write(&mut d, 0x6071, 0, &10_001i16.to_le_bytes()), "581#8071600031000906");
    assert_eq!(write(&mut d, 0x6071, 0, &(-10_001i16).to_le_bytes()), "581#8071600032000906");
    assert_eq!(write(&mut d, 0x6071, 0, &(-10_000i16).to_le_bytes()), ok(0x6071, 0));
    assert_eq!(write(&mut d, 0x6007, 0, &4i16.to_le_bytes()), "581#8007600031000906");
    assert_eq!(write(&mut d, 0x6007, 0, &(-1i16).to_le_bytes()), "581#8007600032000906");
    assert_eq!(write(&mut d, 0x1029, 1, &[3]), "581#8029100131000906");
    assert_eq!(write(&mut d, 0x1600, 0, &[9]), "581#8000160031000906");
}

#[test]
fn mode_10_only_when_0x6502_has_bit_9() {
    let mut d = device();
    assert_eq!(write(&mut d, 0x6060, 0, &[8]), "581#8060600030000906", "CSP is not supported here");
    assert_eq!(write(&mut d, 0x6060, 0, &[10]), ok(0x6060, 0));
    assert_eq!(read(&mut d, 0x6061, 0), "581#4F6160000A000000");
    let no_cst = profile::GENERIC_EDS.replace("DefaultValue=0x00000200", "DefaultValue=0x000001A5");
    let mut d = device_of(&Eds::parse(&no_cst, "csp.eds").unwrap(), DeviceConfig::default());
    assert_eq!(write(&mut d, 0x6060, 0, &[10]), "581#8060600030000906");
    assert_eq!(write(&mut d, 0x6060, 0, &[8]), ok(0x6060, 0));
}

/// The CiA 301 remap of RPDO1, then of TPDO1, accepted step by step, and in
/// effect.
#[test]
fn a_set_up_in_the_standard_order_is_accepted() {
    let mut d = device();
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x8000_0201), ok(0x1400, 1));
    assert_eq!(write(&mut d, 0x1600, 0, &[0]), ok(0x1600, 0));
    for (s, e) in [0x6040_0010u32, 0x6071_0010, 0x6060_0008].into_iter().enumerate() {
        assert_eq!(write_u32(&mut d, 0x1600, s as u8 + 1, e), ok(0x1600, s as u8 + 1));
    }
    assert_eq!(write(&mut d, 0x1600, 0, &[3]), ok(0x1600, 0));
    assert_eq!(write(&mut d, 0x1400, 2, &[1]), ok(0x1400, 2));
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x201), ok(0x1400, 1));
    assert_eq!(write_u32(&mut d, 0x1800, 1, 0x8000_0181), ok(0x1800, 1));
    assert_eq!(write(&mut d, 0x1A00, 0, &[0]), ok(0x1A00, 0));
    assert_eq!(write_u32(&mut d, 0x1A00, 1, 0x6041_0010), ok(0x1A00, 1));
    assert_eq!(write_u32(&mut d, 0x1A00, 2, 0x6061_0008), ok(0x1A00, 2));
    assert_eq!(write(&mut d, 0x1A00, 0, &[2]), ok(0x1A00, 0));
    assert_eq!(write_u32(&mut d, 0x1800, 1, 0x181), ok(0x1800, 1));
    // The RPDO now carries the mode too: 5 bytes.
    d.handle_frame(&nmt::encode(NmtCommand::Start, NODE), Instant::ZERO);
    d.handle_frame(&Frame::parse("201#060064000A").unwrap(), Instant::ZERO);
    assert_eq!((d.objects().mode, d.objects().target_torque), (10, 100));
    sync(&mut d);
    assert_eq!(drain(&mut d), vec!["181#31020A"], "statusword (ready to switch on), mode");
}

/// Each step out of the CiA 301 order is refused with the exact abort frame.
#[test]
fn a_set_up_in_the_wrong_order_is_refused_with_the_abort_code() {
    let mut d = device();
    // Mapping entries (and sub 0) written while the PDO is valid: 0x08000022.
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6040_0010), "581#8000160122000008");
    assert_eq!(write(&mut d, 0x1600, 0, &[0]), "581#8000160022000008");
    // Transmission type and COB-ID changed while valid: 0x08000022.
    assert_eq!(write(&mut d, 0x1400, 2, &[2]), "581#8000140222000008");
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x301), "581#8000140122000008");
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x201), ok(0x1400, 1), "the same COB-ID is no change");
    // Invalid now; entries before sub 0 = 0: 0x08000022.
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x8000_0201), ok(0x1400, 1));
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6040_0010), "581#8000160122000008");
    assert_eq!(write(&mut d, 0x1600, 0, &[0]), ok(0x1600, 0));
    // Not mappable, or not there, or not of its length: 0x06040041.
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6041_0010), "581#8000160141000406", "statusword into an RPDO");
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6076_0020), "581#8000160141000406", "not PDO-mappable");
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x2000_0020), "581#8000160141000406", "no such object");
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6071_0020), "581#8000160141000406", "32 bits of an I16");
    // The refused entries left the old ones: sub 0 = 2 maps them again.
    assert_eq!(write(&mut d, 0x1600, 0, &[2]), ok(0x1600, 0));
    assert_eq!(read(&mut d, 0x1600, 1), "581#4300160110004060");
    // More than 64 bits: 0x06040042.
    assert_eq!(write_u32(&mut d, 0x1800, 1, 0x8000_0181), ok(0x1800, 1));
    assert_eq!(write(&mut d, 0x1A00, 0, &[0]), ok(0x1A00, 0));
    for (s, e) in [0x6064_0020u32, 0x606C_0020, 0x6041_0010].into_iter().enumerate() {
        assert_eq!(write_u32(&mut d, 0x1A00, s as u8 + 1, e), ok(0x1A00, s as u8 + 1));
    }
    assert_eq!(write(&mut d, 0x1A00, 0, &[3]), "581#80001A0042000406");
    // The TPDO's inhibit time only while invalid.
    assert_eq!(write(&mut d, 0x1A00, 0, &[2]), ok(0x1A00, 0));
    assert_eq!(write(&mut d, 0x1800, 3, &[10, 0]), ok(0x1800, 3));
    assert_eq!(write_u32(&mut d, 0x1800, 1, 0x181), ok(0x1800, 1));
    assert_eq!(write(&mut d, 0x1800, 3, &[20, 0]), "581#8000180322000008");
    // Extended ids and id 0 are not PDO COB-IDs: 0x06090030.
    assert_eq!(write_u32(&mut d, 0x1401, 1, 0xA000_0000), "581#8001140130000906");
}

#[test]
fn pdos_run_in_operational_only() {
    let mut d = device();
    d.handle_frame(&Frame::parse("201#0F00C800").unwrap(), Instant::ZERO);
    assert_eq!((d.counters().rpdo_not_operational, d.objects().target_torque), (1, 0));
    assert!(!d.handle_frame(&Frame::parse("080#").unwrap(), Instant::ZERO), "no SYNC work before operational");
    d.transmit_tpdos();
    assert!(drain(&mut d).is_empty(), "no TPDO before operational");
    d.handle_frame(&nmt::encode(NmtCommand::Start, NODE), Instant::ZERO);
    sync(&mut d);
    assert_eq!(drain(&mut d), vec!["181#4002000000000000"]);
    d.handle_frame(&nmt::encode(NmtCommand::Stop, NODE), Instant::ZERO);
    d.handle_frame(&Frame::parse("201#0F00C800").unwrap(), Instant::ZERO);
    assert!(!d.handle_frame(&Frame::parse("080#").unwrap(), Instant::ZERO));
    assert_eq!(d.objects().target_torque, 0);
}

#[test]
fn no_heartbeat_until_0x1017_is_written() {
    let mut d = device();
    for t in 0..100 {
        d.handle_timeout(ms(t * 100));
    }
    assert!(drain(&mut d).is_empty());
    assert_eq!(d.next_deadline(), None);
    assert_eq!(write(&mut d, 0x1017, 0, &100u16.to_le_bytes()), ok(0x1017, 0));
    d.handle_timeout(ms(10_000));
    d.handle_timeout(ms(10_050));
    d.handle_timeout(ms(10_100));
    assert_eq!(drain(&mut d), vec!["701#7F", "701#7F"]);
    // A reset of communication takes 0x1017 back to its power-on 0.
    d.handle_frame(&nmt::encode(NmtCommand::ResetCommunication, NODE), Instant::ZERO);
    assert_eq!(drain(&mut d), vec!["701#00"]);
    assert_eq!(read(&mut d, 0x1017, 0), "581#4B17100000000000");
    d.handle_timeout(ms(20_000));
    assert!(drain(&mut d).is_empty());
}

/// 0x1016 sub 1 = node 127, 100 ms: watching starts with its first heartbeat;
/// at the loss EMCY 0x8130 (register: generic + communication), quick stop
/// (0x6007 = 3), pre-operational (0x1029 = 0), zero torque.
#[test]
fn heartbeat_loss_quick_stops_by_default() {
    let mut d = device();
    enabled(&mut d, 300);
    assert_eq!(write_u32(&mut d, 0x1016, 1, 0x007F_0064), ok(0x1016, 1));
    d.handle_timeout(ms(5_000));
    assert!(drain(&mut d).is_empty(), "no watching before the first heartbeat");
    assert_eq!(d.next_deadline(), None);
    let hb = Frame::parse("77F#05").unwrap();
    d.handle_frame(&hb, ms(6_000));
    d.handle_frame(&hb, ms(6_090));
    d.handle_timeout(ms(6_190));
    assert!(drain(&mut d).is_empty(), "100 ms after the last heartbeat is in time");
    while d.poll_event().is_some() {}
    d.handle_timeout(ms(6_191));
    assert_eq!(drain(&mut d), vec!["081#3081110000000000"]);
    let events: Vec<_> = std::iter::from_fn(|| d.poll_event()).collect();
    assert!(events.contains(&DeviceEvent::CommunicationLost {
        cause: CommLoss::Heartbeat { producer: 127 },
        action: LossAction::QuickStop
    }));
    assert_eq!((d.power_state(), d.applied_torque()), (State::QuickStopActive, 0));
    assert_eq!(d.nmt_state(), NmtState::PreOperational);
    assert_eq!(read(&mut d, 0x603F, 0), "581#4B3F600030810000");
    assert_eq!(read(&mut d, 0x1001, 0), "581#4F01100011000000");
}

#[test]
fn the_loss_reaction_follows_0x6007_and_0x1029() {
    let cases: [(i16, u8, State, NmtState, i16); 4] = [
        (0, 1, State::OperationEnabled, NmtState::Operational, 300),
        (1, 2, State::FaultReactionActive, NmtState::Stopped, 0),
        (2, 1, State::SwitchOnDisabled, NmtState::Operational, 0),
        (3, 0, State::QuickStopActive, NmtState::PreOperational, 0),
    ];
    for (option, behaviour, power, nmt_state, torque) in cases {
        let mut d = device();
        enabled(&mut d, 300);
        assert_eq!(write(&mut d, 0x6007, 0, &option.to_le_bytes()), ok(0x6007, 0));
        assert_eq!(write(&mut d, 0x1029, 1, &[behaviour]), ok(0x1029, 1));
        assert_eq!(write_u32(&mut d, 0x1016, 2, 0x0005_0032), ok(0x1016, 2));
        d.handle_frame(&Frame::parse("705#05").unwrap(), ms(0));
        d.handle_timeout(ms(51));
        assert_eq!(drain(&mut d), vec!["081#3081110000000000"], "0x6007 = {option}");
        assert_eq!((d.power_state(), d.nmt_state(), d.applied_torque()), (power, nmt_state, torque), "{option}");
    }
}

#[test]
fn one_consumer_entry_per_producer() {
    let mut d = device();
    assert_eq!(write_u32(&mut d, 0x1016, 1, 0x007F_0064), ok(0x1016, 1));
    assert_eq!(write_u32(&mut d, 0x1016, 2, 0x007F_00C8), "581#8016100243000406");
    assert_eq!(write_u32(&mut d, 0x1016, 2, 0x0100_00C8), "581#8016100230000906", "reserved bits");
    assert_eq!(write_u32(&mut d, 0x1016, 1, 0x007F_00C8), ok(0x1016, 1), "the same entry may change");
}

/// 0x1400 sub 5 = 50 ms: watching from the first RPDO in operational; the
/// deadline missed → EMCY 0x8250 and the 0x6007 action.
#[test]
fn rpdo_deadline_monitoring() {
    let mut d = device();
    assert_eq!(write(&mut d, 0x1400, 5, &50u16.to_le_bytes()), ok(0x1400, 5));
    enabled(&mut d, 300);
    d.handle_frame(&Frame::parse("201#0F002C01").unwrap(), ms(1_000));
    d.handle_timeout(ms(1_050));
    assert!(drain(&mut d).is_empty());
    assert_eq!(d.next_deadline(), Some(ms(1_050) + Duration::from_nanos(1)));
    d.handle_timeout(ms(1_051));
    assert_eq!(drain(&mut d), vec!["081#5082110000000000"]);
    assert_eq!((d.power_state(), d.applied_torque()), (State::QuickStopActive, 0));
    d.handle_timeout(ms(2_000));
    assert!(drain(&mut d).is_empty(), "reported once");
}

#[test]
fn no_private_watchdog_by_default() {
    let mut d = device();
    enabled(&mut d, 300);
    for _ in 0..1000 {
        assert_eq!(sync(&mut d), 300);
    }
    d.handle_timeout(ms(60_000));
    assert_eq!(d.power_state(), State::OperationEnabled);
    let mut d = device_of(
        &profile::generic(),
        DeviceConfig { vendor_rpdo_watchdog: Duration::from_millis(100), ..DeviceConfig::default() },
    );
    enabled(&mut d, 300);
    d.handle_timeout(ms(101));
    assert_eq!(drain(&mut d), vec!["081#5082110000000000"]);
    assert_eq!(d.power_state(), State::QuickStopActive);
}

#[test]
fn sdo_replies_wait_their_delay() {
    let cfg = DeviceConfig { sdo_reply_delay: Duration::from_millis(5), ..DeviceConfig::default() };
    let mut d = device_of(&profile::generic(), cfg);
    d.handle_frame(&upload_request(NODE, 0x1000, 0), ms(10));
    assert!(drain(&mut d).is_empty());
    assert_eq!((d.next_deadline(), d.next_sdo_reply()), (Some(ms(15)), Some(ms(15))));
    d.handle_timeout(ms(14));
    assert!(drain(&mut d).is_empty());
    d.handle_timeout(ms(15));
    assert_eq!(drain(&mut d), vec!["581#4300100092010200"]);
    assert_eq!(d.next_deadline(), None);
}

#[test]
fn max_torque_limits_what_is_applied() {
    let mut d = device();
    enabled(&mut d, 3000);
    assert_eq!(write(&mut d, 0x6072, 0, &2000u16.to_le_bytes()), ok(0x6072, 0));
    assert_eq!(sync(&mut d), 2000);
}

/// An EPOS4-like sheet: no 0x1006, 0x1005 const, RPDO communication sub 0..2
/// only, 0x6071 within ±2000, 0x6502 = 0x3A5.
const EPOS4_LIKE: &str = "\
[DeviceInfo]
VendorNumber=0x000000FB
NrOfRXPDO=1
NrOfTXPDO=1
[1000]
ParameterName=Device type
ObjectType=0x7
DataType=0x0007
AccessType=ro
DefaultValue=0x00020192
[1001]
DataType=0x0005
AccessType=ro
[1005]
DataType=0x0007
AccessType=const
DefaultValue=0x80
[1018]
ObjectType=0x9
SubNumber=2
[1018sub0]
DataType=0x0005
AccessType=ro
DefaultValue=1
[1018sub1]
DataType=0x0007
AccessType=ro
DefaultValue=0xFB
[1400]
ObjectType=0x9
[1400sub0]
DataType=0x0005
AccessType=ro
DefaultValue=2
[1400sub1]
DataType=0x0007
AccessType=rw
DefaultValue=$NODEID+0x200
[1400sub2]
DataType=0x0005
AccessType=rw
DefaultValue=1
[1600]
ObjectType=0x9
[1600sub0]
DataType=0x0005
AccessType=rw
DefaultValue=0
LowLimit=0
HighLimit=8
[1600sub1]
DataType=0x0007
AccessType=rw
[1600sub2]
DataType=0x0007
AccessType=rw
[1800]
ObjectType=0x9
[1800sub1]
DataType=0x0007
AccessType=rw
DefaultValue=$NODEID+0x80000180
[1800sub2]
DataType=0x0005
AccessType=rw
DefaultValue=1
[1A00]
ObjectType=0x9
[1A00sub0]
DataType=0x0005
AccessType=rw
DefaultValue=0
[1A00sub1]
DataType=0x0007
AccessType=rw
[6040]
DataType=0x0006
AccessType=rww
PDOMapping=1
[6041]
DataType=0x0006
AccessType=ro
PDOMapping=1
[6060]
DataType=0x0002
AccessType=rw
[6071]
DataType=0x0003
AccessType=rww
PDOMapping=1
LowLimit=-2000
HighLimit=2000
[6076]
DataType=0x0007
AccessType=rw
[6502]
DataType=0x0007
AccessType=ro
DefaultValue=0x000003A5
";

#[test]
fn an_epos4_like_sheet_is_served_as_it_says() {
    let eds = Eds::parse(EPOS4_LIKE, "epos4-like.eds").unwrap();
    let mut d = device_of(&eds, DeviceConfig::default());
    assert_eq!(write_u32(&mut d, 0x1006, 0, 1000), "581#8006100000000206", "no 0x1006");
    assert_eq!(write_u32(&mut d, 0x1005, 0, 0x80), "581#8005100002000106", "const");
    assert_eq!(read(&mut d, 0x1400, 5), "581#8000140511000906", "no event timer");
    assert_eq!(write(&mut d, 0x6071, 0, &2001i16.to_le_bytes()), "581#8071600031000906");
    assert_eq!(read(&mut d, 0x1018, 1), "581#43181001A1050000", "the owner's vendor id over the sheet's");
    assert_eq!(read(&mut d, 0x6076, 0), "581#4376600088130000", "rated torque 5000");
    assert_eq!(write(&mut d, 0x6060, 0, &[10]), ok(0x6060, 0), "CST: bit 9 of 0x3A5");
    assert_eq!(write(&mut d, 0x6060, 0, &[8]), ok(0x6060, 0), "CSP: bit 7");
    assert_eq!(write(&mut d, 0x6060, 0, &[4]), "581#8060600030000906", "no profile torque mode");
    assert_eq!(read(&mut d, 0x1016, 0), "581#8016100000000206", "no heartbeat consumer");
    assert_eq!((d.objects().rpdo.len(), d.objects().tpdo.len()), (1, 1));
    assert_eq!(d.objects().rpdo[0].max_entries, 2, "the entries present");
    assert_eq!(d.objects().tpdo[0].max_entries, 1);
    // The master's RPDO1 remap works within the two entries.
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x8000_0201), ok(0x1400, 1));
    assert_eq!(write(&mut d, 0x1600, 0, &[0]), ok(0x1600, 0));
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6040_0010), ok(0x1600, 1));
    assert_eq!(write_u32(&mut d, 0x1600, 2, 0x6071_0010), ok(0x1600, 2));
    assert_eq!(write(&mut d, 0x1600, 0, &[3]), "581#8000160031000906");
    assert_eq!(write(&mut d, 0x1600, 0, &[2]), ok(0x1600, 0));
    assert_eq!(write_u32(&mut d, 0x1400, 1, 0x201), ok(0x1400, 1));
    assert_eq!(write_u32(&mut d, 0x1600, 1, 0x6060_0008), "581#8000160122000008");
}

#[test]
fn sheets_the_device_cannot_serve_are_named() {
    let no_cw = EPOS4_LIKE.replace("[6040]\nDataType=0x0006\nAccessType=rww\nPDOMapping=1\n", "");
    let e = DriveObjects::from_eds(&Eds::parse(&no_cw, "x.eds").unwrap(), 1, &identity(), 1).unwrap_err();
    assert!(e.to_string().contains("x.eds") && e.message.contains("0x6040"), "{e}");
    let wrong = EPOS4_LIKE.replace("[6071]\nDataType=0x0003", "[6071]\nDataType=0x0004");
    let e = DriveObjects::from_eds(&Eds::parse(&wrong, "x.eds").unwrap(), 1, &identity(), 1).unwrap_err();
    let line = wrong.lines().position(|l| l == "[6071]").unwrap() + 1;
    assert_eq!(e.line, line, "{e}");
    let missing = EPOS4_LIKE.replace("NrOfRXPDO=1", "NrOfRXPDO=4");
    let e = DriveObjects::from_eds(&Eds::parse(&missing, "x.eds").unwrap(), 1, &identity(), 1).unwrap_err();
    assert!(e.message.contains("NrOfRXPDO=4"), "{e}");
    let bad_map = EPOS4_LIKE.replace(
        "[1A00sub0]\nDataType=0x0005\nAccessType=rw\nDefaultValue=0",
        "[1A00sub0]\nDataType=0x0005\nAccessType=rw\nDefaultValue=1",
    );
    let e = DriveObjects::from_eds(&Eds::parse(&bad_map, "x.eds").unwrap(), 1, &identity(), 1).unwrap_err();
    assert!(e.message.contains("[1A00]") && e.message.contains("0x06040041"), "{e}");
    let dcf = format!("{EPOS4_LIKE}[DeviceComissioning]\nNodeID=2\n");
    let e = DriveObjects::from_eds(&Eds::parse(&dcf, "x.dcf").unwrap(), 1, &identity(), 1).unwrap_err();
    assert!(e.message.contains("node 2"), "{e}");
}

/// An Elmo-like vendor object: UNSIGNED64, PDO-mappable, one entry filling an
/// RPDO; bit 30 of the COB-ID (no RTR) is the standard's, and accepted.
#[test]
fn a_64_bit_entry_fills_a_pdo() {
    let sheet =
        format!("{}[2012]\nDataType=0x001B\nAccessType=rww\nDefaultValue=0\nPDOMapping=1\n", profile::GENERIC_EDS);
    let mut d = device_of(&Eds::parse(&sheet, "elmo-like.eds").unwrap(), DeviceConfig::default());
    assert_eq!(write(&mut d, 0x1601, 0, &[0]), ok(0x1601, 0));
    assert_eq!(write_u32(&mut d, 0x1601, 1, 0x2012_0040), ok(0x1601, 1));
    assert_eq!(write(&mut d, 0x1601, 0, &[1]), ok(0x1601, 0));
    assert_eq!(write_u32(&mut d, 0x1401, 1, 0x4000_0301), ok(0x1401, 1));
    d.handle_frame(&nmt::encode(NmtCommand::Start, NODE), Instant::ZERO);
    d.handle_frame(&Frame::parse("301#0102030405060708").unwrap(), Instant::ZERO);
    assert_eq!(d.objects().value(0x2012, 0), Some(0x0807_0605_0403_0201));
    assert_eq!(upload(&mut d, 0x2012, 0).unwrap(), vec![1, 2, 3, 4, 5, 6, 7, 8]);
}
