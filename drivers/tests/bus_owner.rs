//! The master owns its bus: frames only it may send, or that command its drives,
//! are reported as foreign; implausible samples are reported; the safe stop
//! reaches zero torque over SDO and NMT when a stranger has taken the drives out
//! of NMT operational; the master's own heartbeat and the set-up's master-loss
//! objects; a profile without 0x1006 is set up without it, end to end against
//! the strict emulator serving that profile.

use drivers::device::{CstDevice, DeviceConfig, DriveObjects, Identity};
use drivers::drive::{DriveEvent, DriveSet, ForeignKind, ImplausibleKind, Phase, StopStep};
use drivers::eds::Eds;
use drivers::master::{BusConfig, Master};
use drivers::profile::Profile;
use drivers::rig::{fixture, Clock, CstDevices, Devices, Direct, Rig, Side};
use drivers::time::Duration;
use drivers::units::JointUnits;
use drivers::Frame;

const PERIOD: Duration = Duration::from_micros(1000);

type TestRig = Rig<Master, Direct<CstDevices>>;

fn units() -> [JointUnits; 2] {
    fixture::two_joints()
}

fn bus_config() -> BusConfig {
    BusConfig { iface: "mem".into(), ..fixture::bus_config() }
}

/// Two devices serving `profile`, and a master that knows it, up and running.
fn running(profile: &Profile) -> TestRig {
    let devices = units()
        .iter()
        .map(|u| {
            let id = Identity { vendor_id: 1, product_code: 2, revision: 3, serial: u.node as u32, name: "d".into() };
            let od = DriveObjects::from_eds(profile.eds(), u.node, &id, u.rated_torque_mnm).unwrap();
            CstDevice::new(od, DeviceConfig::default())
        })
        .collect();
    let clock = Clock::virtual_time(PERIOD);
    let master =
        Master::with_profiles(bus_config(), &units(), &[profile.clone(), profile.clone()], PERIOD, clock.now());
    let mut r = Rig::direct(master, CstDevices::new(devices), clock).with_tap();
    r.bring_up().unwrap_or_else(|e| panic!("{e:?}: {:?}", r.events()));
    for _ in 0..20 {
        r.cycle(&[1.0, 0.5]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Running, "{:?}", r.events());
    r
}

/// A frame from another node: the devices hear it, and so does the master.
fn inject(r: &mut TestRig, f: &str) {
    let f = Frame::parse(f).unwrap();
    let now = r.now();
    r.devices_mut().handle_frame(&f, now);
    r.drives_mut().handle_frame(&f, now);
}

fn foreign_events(r: &mut TestRig) -> Vec<(ForeignKind, u16, Option<u8>)> {
    r.cycle(&[0.0, 0.0]).unwrap();
    r.events()
        .iter()
        .filter_map(|e| match e {
            DriveEvent::Foreign { kind, id, drive, .. } => Some((*kind, *id, *drive)),
            _ => None,
        })
        .collect()
}

#[test]
fn frames_only_the_master_sends_are_foreign() {
    let cases = [
        ("000#0201", ForeignKind::Nmt, 0x000, Some(1)),
        ("000#8000", ForeignKind::Nmt, 0x000, None),
        ("080#", ForeignKind::Sync, 0x080, None),
        ("201#0F00F401", ForeignKind::Rpdo, 0x201, Some(1)),
        ("302#0F000000", ForeignKind::Rpdo, 0x302, Some(2)),
        ("77F#05", ForeignKind::Heartbeat, 0x77F, None),
        ("282#0000", ForeignKind::Tpdo, 0x282, Some(2)),
        ("601#2B716000F4010000", ForeignKind::SdoWrite, 0x601, Some(1)),
        ("602#4041600000000000", ForeignKind::SdoRead, 0x602, Some(2)),
    ];
    for (f, kind, id, drive) in cases {
        let mut r = running(&Profile::generic());
        // Only the master sees it here: what counts is that it is noticed.
        let fr = Frame::parse(f).unwrap();
        let now = r.now();
        r.drives_mut().handle_frame(&fr, now);
        assert_eq!(foreign_events(&mut r), vec![(kind, id, drive)], "{f}");
        assert_eq!(kind.is_command(), kind != ForeignKind::SdoRead);
    }
}

#[test]
fn unrelated_traffic_is_counted_and_changes_nothing() {
    let mut a = running(&Profile::generic());
    let mut b = running(&Profile::generic());
    for k in 0..500u32 {
        let f = match k % 3 {
            0 => format!("{:03X}#{:02X}", 0x183 + (k % 100), k as u8),
            1 => format!("{:08X}#01", 0x1234_5600 + k),
            _ => format!("{:03X}#", 0x600 + 3 + (k % 120)),
        };
        inject(&mut b, &f);
    }
    for _ in 0..50 {
        a.cycle(&[1.0, 0.5]).unwrap();
        b.cycle(&[1.0, 0.5]).unwrap();
        assert_eq!(a.drives().feedback(0), b.drives().feedback(0));
        assert_eq!(a.drives().feedback(1), b.drives().feedback(1));
    }
    assert_eq!(b.drives().unrelated_frames(), 500);
    assert!(!b.events().iter().any(|e| matches!(e, DriveEvent::Foreign { .. })), "{:?}", b.events());
}

#[test]
fn two_samples_in_a_cycle_are_implausible_unless_one_is_late() {
    let mut r = running(&Profile::generic());
    // A late sample of the previous cycle, then this cycle's: ridden through.
    r.begin_cycle().unwrap();
    let again = r.frames().iter().rev().find(|t| t.frame.id() == 0x181).unwrap().frame;
    r.end_cycle(&[0.0, 0.0]).unwrap();
    r.begin_cycle().unwrap();
    assert!(!r.events().iter().any(|e| matches!(e, DriveEvent::Implausible { .. })));
    // Now a copy of drive 1's sample in the same cycle as the real one.
    let now = r.now();
    r.drives_mut().handle_frame(&again, now);
    r.end_cycle(&[0.0, 0.0]).unwrap();
    assert!(
        r.events().contains(&DriveEvent::Implausible { drive: 1, kind: ImplausibleKind::TwoSamplesInACycle }),
        "{:?}",
        r.events()
    );
}

/// After a stranger's NMT command, PDOs no longer reach the drives: the stop goes
/// over SDO (after enter-pre-operational where they were stopped) and is confirmed
/// from each statusword.
fn stop_after_nmt(cmd: &str, expect_pre_operational: bool) {
    let mut r = running(&Profile::generic());
    inject(&mut r, cmd);
    r.cycle(&[0.0, 0.0]).unwrap();
    assert!(r.events().iter().any(|e| matches!(e, DriveEvent::Foreign { kind: ForeignKind::Nmt, .. })));
    let from = r.frames().len();
    r.safe_stop();
    for _ in 0..200 {
        if r.drives().phase() == Phase::Stopped {
            break;
        }
        r.cycle(&[0.0, 0.0]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Stopped, "{:?}", r.events());
    assert!(r.events().contains(&DriveEvent::Stopped), "{:?}", r.events());
    for n in [1u8, 2] {
        assert!(r.events().iter().any(|e| matches!(e, DriveEvent::TorqueOff { drive, .. } if *drive == n)));
        assert!(r.events().contains(&DriveEvent::StopFallback { drive: n, step: StopStep::Sdo }));
        assert_eq!(
            r.events().contains(&DriveEvent::StopFallback { drive: n, step: StopStep::NmtPreOperational }),
            expect_pre_operational
        );
    }
    let sent: Vec<String> =
        r.frames()[from..].iter().filter(|t| t.from == Side::Drives).map(|t| t.frame.to_string()).collect();
    for node in [1, 2] {
        if expect_pre_operational {
            assert!(sent.contains(&format!("000#800{node}")), "enter pre-operational for node {node}: {sent:?}");
        }
        assert!(sent.contains(&format!("60{node}#2B40600002000000")), "quick stop by SDO: {sent:?}");
        assert!(sent.contains(&format!("60{node}#2B40600000000000")), "disable voltage by SDO: {sent:?}");
        assert!(sent.contains(&format!("60{node}#4041600000000000")), "statusword read: {sent:?}");
    }
    for i in 0..2 {
        let d = r.devices().device(i);
        assert!(!d.power_state().torque_enabled(), "drive {i}: {:?}", d.power_state());
        assert_eq!(d.applied_torque(), 0);
        assert!(r.drives().torque_off(i));
    }
}

#[test]
fn a_foreign_nmt_stop_still_ends_at_zero_torque() {
    stop_after_nmt("000#0200", true);
}

#[test]
fn a_foreign_nmt_pre_operational_still_ends_at_zero_torque() {
    stop_after_nmt("000#8000", false);
}

/// Devices of which one can be made deaf and mute: nothing reaches it, nothing
/// it sends gets out.
struct Muting {
    inner: CstDevices,
    mute: Option<u8>,
}

impl Devices for Muting {
    fn handle_frame(&mut self, f: &Frame, now: drivers::time::Instant) {
        let addressed = |n: u8| f.id() & 0x7F == n as u16 || (f.id() == 0 && f.data().get(1) == Some(&n));
        if self.mute.is_some_and(|n| addressed(n) || f.id() == 0x080) {
            // Only the other drive hears it.
            for i in 0..self.inner.len() {
                if Some(self.inner.device(i).node()) != self.mute {
                    let sync = self.inner.device_mut(i).handle_frame(f, now);
                    if sync {
                        self.inner.device_mut(i).on_sync();
                        self.inner.device_mut(i).transmit_tpdos();
                    }
                }
            }
            return;
        }
        self.inner.handle_frame(f, now);
    }
    fn handle_timeout(&mut self, now: drivers::time::Instant) {
        self.inner.handle_timeout(now);
    }
    fn poll_frame(&mut self) -> Option<Frame> {
        loop {
            let f = self.inner.poll_frame()?;
            if self.mute.is_none_or(|n| f.id() & 0x7F != n as u16) {
                return Some(f);
            }
        }
    }
}

#[test]
fn a_drive_that_never_confirms_is_reset_and_the_stop_says_so() {
    let profile = Profile::generic();
    let devices = units()
        .iter()
        .map(|u| {
            let id = Identity { vendor_id: 1, product_code: 2, revision: 3, serial: 0, name: "d".into() };
            CstDevice::new(
                DriveObjects::from_eds(profile.eds(), u.node, &id, u.rated_torque_mnm).unwrap(),
                DeviceConfig::default(),
            )
        })
        .collect();
    let clock = Clock::virtual_time(PERIOD);
    let master = Master::new(bus_config(), &units(), PERIOD, clock.now());
    let mut r = Rig::direct(master, Muting { inner: CstDevices::new(devices), mute: None }, clock).with_tap();
    r.bring_up().unwrap();
    for _ in 0..20 {
        r.cycle(&[1.0, 0.5]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Running);
    r.devices_mut().mute = Some(2);
    r.safe_stop();
    for _ in 0..3000 {
        if r.drives().phase() == Phase::Stopped {
            break;
        }
        r.cycle(&[0.0, 0.0]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Stopped, "{:?}", r.events());
    // Drive 1 stopped over its PDOs; drive 2: SDO, pre-operational, SDO again,
    // reset, then nothing: the stop says it could not confirm zero torque there.
    assert!(r.events().iter().any(|e| matches!(e, DriveEvent::TorqueOff { drive: 1, .. })));
    for step in [StopStep::Sdo, StopStep::NmtPreOperational, StopStep::NmtReset, StopStep::Unconfirmed] {
        assert!(r.events().contains(&DriveEvent::StopFallback { drive: 2, step }), "{step:?}: {:?}", r.events());
    }
    let failed = r.events().iter().find_map(|e| match e {
        DriveEvent::Failed { drive, message } => Some((*drive, message.clone())),
        _ => None,
    });
    assert_eq!(failed, Some((Some(2), "zero torque not confirmed at node 2".to_string())));
    assert!(!r.events().contains(&DriveEvent::Stopped));
    assert!(r.drives().torque_off(0) && !r.drives().torque_off(1));
}

#[test]
fn the_master_produces_its_heartbeat_and_the_set_up_makes_the_drives_watch_it() {
    let r = running(&Profile::generic());
    let frames: Vec<String> =
        r.frames().iter().filter(|t| t.from == Side::Drives).map(|t| t.frame.to_string()).collect();
    let hb = frames.iter().filter(|f| *f == "77F#05").count();
    assert!(hb >= 1, "the gateway's heartbeat (node 127, operational) goes out: {hb}");
    for node in [1, 2] {
        // 0x1016:1 = 127 << 16 | 100 ms, 0x6007 = 3 quick stop, 0x1029:1 = 0.
        assert!(frames.contains(&format!("60{node}#23161001 64007F00").replace(' ', "")), "{frames:?}");
        assert!(frames.contains(&format!("60{node}#2B07600003000000")), "0x6007");
        assert!(frames.contains(&format!("60{node}#2F29100100000000")), "0x1029:1");
    }
}

fn epos4_like() -> Profile {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/drives/epos4-like.eds");
    Profile::from_eds(Eds::load(&path).unwrap())
}

#[test]
fn an_epos4_like_drive_is_set_up_without_0x1006_and_runs() {
    let p = epos4_like();
    let r = running(&p);
    let frames: Vec<String> =
        r.frames().iter().filter(|t| t.from == Side::Drives).map(|t| t.frame.to_string()).collect();
    assert!(!frames.iter().any(|f| f.starts_with("601#23061000")), "no write of 0x1006");
    // 0x60C2: 1 × 10^-3 s.
    assert!(frames.contains(&"601#2FC2600101000000".to_string()), "{frames:?}");
    assert!(frames.contains(&"601#2FC26002FD000000".to_string()), "{frames:?}");
    let plans = drivers::master::setup_plans(&bus_config(), &units(), &[p.clone(), p], PERIOD);
    let notes: Vec<String> = plans[0].as_ref().unwrap().notes.iter().map(|n| n.to_string()).collect();
    assert!(notes.iter().any(|n| n == "0x1006 absent: SYNC period not written"), "{notes:?}");
}

/// Each SDO answered 20 ms late and the drives' heartbeat off until 0x1017 is
/// written: the set-up still finishes, and the drives enable.
#[test]
fn a_slow_set_up_still_boots_and_enables() {
    let profile = Profile::generic();
    let devices = units()
        .iter()
        .map(|u| {
            let id = Identity { vendor_id: 1, product_code: 2, revision: 3, serial: 0, name: "d".into() };
            let od = DriveObjects::from_eds(profile.eds(), u.node, &id, u.rated_torque_mnm).unwrap();
            CstDevice::new(od, DeviceConfig { sdo_reply_delay: Duration::from_millis(20), ..DeviceConfig::default() })
        })
        .collect();
    let clock = Clock::virtual_time(PERIOD);
    let cfg = BusConfig { sdo_timeout_ms: 100, ..bus_config() };
    let master = Master::new(cfg, &units(), PERIOD, clock.now());
    let mut r = Rig::direct(master, CstDevices::new(devices), clock).with_tap();
    r.bring_up().unwrap_or_else(|e| panic!("{e:?}: {:?}", r.events()));
    let took = r.now();
    for _ in 0..20 {
        r.cycle(&[0.0, 0.0]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Running, "{:?}", r.events());
    let steps = r.drives().plan(0).len() as u64;
    assert!(took.as_nanos() >= steps * 20_000_000, "{steps} steps at 20 ms each took only {took:?}");
}
