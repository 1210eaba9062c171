//! The emulated drives in-process (memory bus): boot, set-up, enable, cycles,
//! faults, bad input, lockstep determinism.

use drivers::canopen::emcy::{Emcy, DEVICE_SPECIFIC, RPDO_TIMEOUT};
use drivers::drive::{DriveEvent, FaultDetail, Phase, PowerState};
use drivers::time::Duration;
use drivers::Frame;
use gateway::config::Setup;
use sim_drive::{FaultKind, FaultSpec};
use system_tests::rig::{drain_log, emulator_config, hold_posture, run_master, setup, Drives};

fn fault(kind: FaultKind, node: u8, at_cycle: u64) -> FaultSpec {
    FaultSpec { kind, node, at_cycle, fraction: 1.0, cycles: 3 }
}

#[test]
fn master_boots_configures_enables_and_cycles_both_drives() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    let run = run_master(&s.setup, bus.as_mut(), 1000, hold_posture(&s.setup), |_| false);
    assert_eq!(run.phase, Phase::Stopped, "{:?}", run.events);
    assert_eq!(run.feedback.len(), 1000, "{:?}", run.events);
    assert_eq!(run.missing_cycles, 0);
    assert!(run.events.contains(&DriveEvent::Enabled) && run.events.contains(&DriveEvent::Stopped));
    // Gravity compensation through per-mille torques held the arm within a few mrad.
    let q0 = s.q0();
    let last = run.feedback.last().unwrap();
    assert!((last[0].q - q0[0]).abs() < 0.02 && (last[1].q - q0[1]).abs() < 0.02, "drifted to {last:?}");
    let log = drain_log(tap.as_mut());
    let text: Vec<String> = log.iter().map(|f| f.to_string()).collect();
    assert!(text.iter().any(|l| l == "701#00") && text.iter().any(|l| l == "702#00"), "boot-ups");
    assert!(text.iter().any(|l| l == "000#0101") && text.iter().any(|l| l == "000#0102"), "NMT start");
    assert!(text.iter().filter(|l| *l == "080#").count() >= 1000, "SYNCs");
    assert!(log.iter().any(|f| f.id() == 0x181 && f.len() == 8), "TPDO1 node 1, 8 bytes");
    assert!(log.iter().any(|f| f.id() == 0x202 && f.len() == 4), "RPDO1 node 2, 4 bytes");
    let summary = drives.finish();
    assert!(summary.contains("syncs"), "{summary}");
}

#[test]
fn lockstep_is_deterministic() {
    let s = setup();
    let mut traces = Vec::new();
    for _ in 0..2 {
        let drives = Drives::in_process(emulator_config(&s, &[]));
        let mut bus = drives.endpoint();
        // No torque: the arm falls from q(0) under gravity, which exercises the physics.
        let run = run_master(&s.setup, bus.as_mut(), 500, |_| [0.0, 0.0], |_| false);
        // Angles are the encoder counts through one fixed scaling: equal to the
        // bit exactly when the counts are.
        traces.push(run.feedback.iter().map(|f| [f[0].q, f[1].q]).collect::<Vec<_>>());
        drives.finish();
    }
    assert_eq!(traces[0].len(), 500);
    assert_eq!(traces[0], traces[1]);
    assert_ne!(traces[0][0], traces[0][499], "the arm moved");
}

#[test]
fn drive_fault_sends_emcy_and_reports_fault() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[fault(FaultKind::Fault, 2, 200)]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    let run = run_master(&s.setup, bus.as_mut(), 1000, hold_posture(&s.setup), |e| {
        matches!(e, DriveEvent::Fault { .. } | DriveEvent::DriveState { state: PowerState::Fault, .. })
    });
    let emcy = run.events.iter().find_map(|e| match e {
        DriveEvent::Fault { drive, detail: FaultDetail::Emcy { code, .. } } => Some((*drive, *code)),
        _ => None,
    });
    assert_eq!(emcy, Some((2, DEVICE_SPECIFIC)), "{:?}", run.events);
    assert_eq!(run.phase, Phase::Stopped);
    let log = drain_log(tap.as_mut());
    let e = log.iter().find(|f| f.id() == 0x082).expect("EMCY on 0x082");
    assert_eq!(Emcy::decode(e).unwrap().1.register & 0x01, 0x01, "generic error bit");
    // The faulted drive reports Fault (0x0008 under mask 0x4F) in its TPDO.
    assert!(log.iter().any(|f| f.id() == 0x182 && f.data()[0] & 0x4F == 0x08), "statusword fault");
    drives.finish();
}

#[test]
fn silent_drive_misses_replies_and_stops_the_run() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[fault(FaultKind::Silent, 1, 300)]));
    let mut bus = drives.endpoint();
    let run = run_master(&s.setup, bus.as_mut(), 2000, hold_posture(&s.setup), |_| false);
    let stop = run.stop_cycle.unwrap_or_else(|| panic!("the missing replies did not stop the run: {:?}", run.events));
    assert!(run.missing_cycles >= s.setup.bus.missing_reply_cycles as u64);
    // Set-up and enabling take some cycles; the run stopped soon after 300 SYNCs.
    assert!(stop < 300 + 20 + s.setup.bus.missing_reply_cycles as u64 + 5, "stopped at {stop}");
    drives.finish();
}

#[test]
fn frozen_encoder_repeats_its_position() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[fault(FaultKind::Freeze, 1, 100)]));
    let mut bus = drives.endpoint();
    let run = run_master(&s.setup, bus.as_mut(), 400, |_| [0.0, 0.0], |_| false);
    // The angle is the encoder count scaled: it repeats exactly when the count does.
    let tail: Vec<f64> = run.feedback[200..].iter().map(|f| f[0].q).collect();
    assert!(tail.windows(2).all(|w| w[0] == w[1]), "node 1 position kept changing");
    let moving: Vec<f64> = run.feedback[200..].iter().map(|f| f[1].q).collect();
    assert!(moving.windows(2).any(|w| w[0] != w[1]), "node 2 should still move");
    drives.finish();
}

#[test]
fn delayed_tpdos_arrive_cycles_late() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[fault(FaultKind::Delay, 2, 0)]));
    let mut bus = drives.endpoint();
    // Every cycle node 2's reply is 3 SYNCs late: the master sees it as missing.
    let run = run_master(&s.setup, bus.as_mut(), 100, |_| [0.0, 0.0], |_| false);
    assert!(run.missing_cycles > 0 || run.stop_cycle.is_some(), "{:?}", run.events);
    drives.finish();
}

#[test]
fn dropped_frames_are_lost_at_the_given_rate() {
    let s = setup();
    let mut f = fault(FaultKind::Drop, 1, 0);
    f.fraction = 0.2;
    let drives = Drives::in_process(emulator_config(&s, &[f]));
    let mut bus = drives.endpoint();
    // Boot frames are lost too, so the set-up may fail: both outcomes end in Stopped.
    let run = run_master(&s.setup, bus.as_mut(), 200, |_| [0.0, 0.0], |_| false);
    assert_eq!(run.phase, Phase::Stopped);
    let summary = drives.finish();
    assert!(!summary.contains("dropped: 0,"), "{summary}");
}

#[test]
fn no_heartbeat_is_lost_heartbeat() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[fault(FaultKind::NoHeartbeat, 2, 0)]));
    let mut bus = drives.endpoint();
    let mut saw = false;
    // Long enough, in wall time, for the consumer time to run out.
    let run = run_master(
        &s.setup,
        bus.as_mut(),
        100_000,
        |_| [0.0, 0.0],
        |e| {
            saw |= *e == DriveEvent::HeartbeatLost { drive: 2 };
            matches!(e, DriveEvent::HeartbeatLost { .. })
        },
    );
    assert!(saw || run.events.contains(&DriveEvent::HeartbeatLost { drive: 2 }), "{:?}", run.events.last());
    drives.finish();
}

/// Boot and configure both drives with a short run, which leaves them stopped, then
/// enable them again by hand (shutdown, switch on, enable operation: one RPDO each,
/// then a SYNC) and leave the bus to the test.
fn reenable_by_hand(s: &Setup, bus: &mut dyn drivers::bus::Bus) {
    let run = run_master(s, bus, 50, hold_posture(s), |_| false);
    assert_eq!(run.phase, Phase::Stopped, "{:#?}", &run.events[run.events.len().saturating_sub(12)..]);
    for cw in [0x06u8, 0x07, 0x0F] {
        for node in [1u16, 2] {
            bus.send(&Frame::new(0x200 + node, &[cw, 0, 0, 0]).unwrap()).unwrap();
        }
        bus.send(&Frame::new(0x080, &[]).unwrap()).unwrap();
    }
}

fn emcy_codes(log: &[Frame]) -> Vec<u16> {
    log.iter()
        .filter(|f| f.id() == 0x081 || f.id() == 0x082)
        .filter_map(|f| Emcy::decode(f).ok())
        .map(|e| e.1.code)
        .collect()
}

/// A standard drive does not stop by itself when RPDOs stop: without a heartbeat
/// consumer or an RPDO event timer set up, and with no vendor watchdog, it keeps
/// its state and sends no EMCY.
#[test]
fn standard_drives_keep_going_when_rpdos_stop() {
    let s = setup();
    assert_eq!(s.sim.sim.vendor_rpdo_watchdog_syncs, 0, "off in the shipped config");
    let drives = Drives::in_process(emulator_config(&s, &[]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    reenable_by_hand(&s.setup, bus.as_mut());
    for _ in 0..50 {
        bus.send(&Frame::new(0x080, &[]).unwrap()).unwrap();
    }
    let log = drain_log(tap.as_mut());
    assert_eq!(emcy_codes(&log), Vec::<u16>::new(), "{log:?}");
    // Still operation enabled: statusword 0x0237 in the last TPDOs.
    let last = log.iter().rev().find(|f| f.id() == 0x181).expect("TPDOs go on");
    assert_eq!(u16::from_le_bytes([last.data()[0], last.data()[1]]) & 0x6F, 0x27, "{last}");
    drives.finish();
}

#[test]
fn vendor_rpdo_watchdog_quick_stops_with_emcy_8250() {
    let mut s = setup();
    s.sim.sim.vendor_rpdo_watchdog_syncs = 10;
    let drives = Drives::in_process(emulator_config(&s, &[]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    // Then a SYNC storm without RPDOs from the enabled drives.
    reenable_by_hand(&s.setup, bus.as_mut());
    for _ in 0..(s.sim.sim.vendor_rpdo_watchdog_syncs + 2) {
        bus.send(&Frame::new(0x080, &[]).unwrap()).unwrap();
    }
    let log = drain_log(tap.as_mut());
    assert_eq!(emcy_codes(&log), vec![RPDO_TIMEOUT, RPDO_TIMEOUT], "{log:?}");
    drives.finish();
}

#[test]
fn vendor_rpdo_watchdog_on_wall_time_quick_stops_when_syncs_stop_too() {
    // A master that dies takes its SYNCs with it: the vendor watchdog, where
    // configured, must still run on the drives' own clock.
    let mut s = setup();
    s.sim.sim.vendor_rpdo_watchdog_ms = 100;
    let drives = Drives::in_process(emulator_config(&s, &[]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    reenable_by_hand(&s.setup, bus.as_mut());
    let enabled = std::time::Instant::now();
    // Then silence: no SYNC, no RPDO. The EMCYs come after ≥ 100 ms.
    let mut emcys = Vec::new();
    while emcys.len() < 2 && enabled.elapsed() < std::time::Duration::from_secs(5) {
        if let Ok(Some(drivers::bus::Incoming::Frame(f))) = tap.recv_timeout(Duration::from_millis(20)) {
            if (f.id() == 0x081 || f.id() == 0x082) && Emcy::decode(&f).is_ok_and(|e| e.1.code == RPDO_TIMEOUT) {
                emcys.push((f.id(), enabled.elapsed()));
            }
        }
    }
    assert_eq!(emcys.len(), 2, "both drives quick-stop: {emcys:?}");
    for (_, after) in &emcys {
        assert!(*after >= std::time::Duration::from_millis(100), "watchdog fired early: {emcys:?}");
    }
    drives.finish();
}

/// The standard way a drive notices a dead master (CiA 301 §7.2.8.3.2.2): each
/// drive consumes the master's heartbeat (0x1016 sub 1 = node 127, 100 ms); the
/// heartbeat stops, and each sends EMCY 0x8130, quick-stops (0x6007 = 3) and goes
/// pre-operational (0x1029 = 0): no more TPDOs.
#[test]
fn drives_that_consume_the_master_heartbeat_stop_when_it_stops() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    reenable_by_hand(&s.setup, bus.as_mut());
    // The master's own set-up wrote 0x1016 too: only what follows counts.
    drain_log(tap.as_mut());
    for node in [1u8, 2] {
        let entry = (127u32 << 16 | 100).to_le_bytes();
        bus.send(&drivers::canopen::sdo::download_request(node, 0x1016, 1, &entry).unwrap()).unwrap();
    }
    bus.send(&Frame::parse("77F#05").unwrap()).unwrap();
    let silent = std::time::Instant::now();
    let mut emcys = Vec::new();
    let mut confirmed = 0;
    while emcys.len() < 2 && silent.elapsed() < std::time::Duration::from_secs(5) {
        if let Ok(Some(drivers::bus::Incoming::Frame(f))) = tap.recv_timeout(Duration::from_millis(20)) {
            confirmed += (f.to_string() == format!("58{}#6016100100000000", f.id() & 0xF)) as usize;
            if let Ok((node, e)) = Emcy::decode(&f) {
                emcys.push((node, e.code, silent.elapsed()));
            }
        }
    }
    assert_eq!(confirmed, 2, "both drives took the entry");
    assert_eq!(emcys.len(), 2, "{emcys:?}");
    for (_, code, after) in &emcys {
        assert_eq!(*code, drivers::canopen::emcy::HEARTBEAT_ERROR, "{emcys:?}");
        assert!(*after >= std::time::Duration::from_millis(100), "lost early: {emcys:?}");
    }
    bus.send(&Frame::new(0x080, &[]).unwrap()).unwrap();
    let log = drain_log(tap.as_mut());
    assert!(!log.iter().any(|f| f.id() == 0x181 || f.id() == 0x182), "pre-operational: no TPDO: {log:?}");
    drives.finish();
}

#[test]
fn bad_input_from_the_bus_is_answered_and_survived() {
    let s = setup();
    let drives = Drives::in_process(emulator_config(&s, &[]));
    let mut tap = drives.endpoint();
    let mut bus = drives.endpoint();
    std::thread::sleep(std::time::Duration::from_millis(50));
    drain_log(tap.as_mut());
    for f in [
        "601#4000200000000000", // SDO upload of a missing object
        "601#2F6060000100000",  // (odd, fixed below)
    ] {
        if let Ok(fr) = Frame::parse(f) {
            bus.send(&fr).unwrap();
        }
    }
    for f in [
        "601#2F60600001000000", // mode 1: not CST → invalid value
        "601#2F",               // SDO with DLC 1
        "201#0F00C800",         // RPDO before operational
        "000#0109",             // NMT start for node 9 (not ours)
        "080#010203",           // malformed SYNC
        "602#4018100700000000", // 0x1018 sub 7
    ] {
        bus.send(&Frame::parse(f).unwrap()).unwrap();
    }
    let log: Vec<String> = drain_log(tap.as_mut()).iter().map(|f| f.to_string()).collect();
    for want in ["581#8000200000000206", "581#8060600030000906", "581#8000000001000405", "582#8018100711000906"] {
        assert!(log.iter().any(|l| l == want), "missing {want}: {log:?}");
    }
    // No TPDO: nobody is operational; and the emulator still serves a full run.
    assert!(!log.iter().any(|l| l.starts_with("181#")));
    let run = run_master(&s.setup, bus.as_mut(), 100, hold_posture(&s.setup), |_| false);
    assert_eq!(run.feedback.len(), 100, "{:?}", run.events);
    let summary = drives.finish();
    // Each drive hears the malformed SYNC and counts it.
    assert!(summary.contains("bad_frames: 2"), "the malformed SYNC is counted: {summary}");
}
