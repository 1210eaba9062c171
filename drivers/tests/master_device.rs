//! Master and device sides through the rig: boot, set-up, enable, 1000 cycles,
//! safe stop, and the ways the set-up fails.

use drivers::cia402::State;
use drivers::device::CstDevice;
use drivers::drive::{DriveEvent, DriveSet, Phase};
use drivers::master::{BusConfig, Master, MasterError};
use drivers::rig::{fixture, Clock, CstDevices, Direct, Rig, RigError};
use drivers::time::{Duration, Instant};
use drivers::units::JointUnits;
use drivers::Frame;

const PERIOD: Duration = Duration::from_micros(1000);

fn bus_config() -> BusConfig {
    BusConfig { iface: "vcan0".into(), vendor_id: Some(0x00AB_CDEF), ..fixture::bus_config() }
}

fn us(t: u64) -> Instant {
    Instant::from_micros(t)
}

fn device(u: &JointUnits) -> CstDevice {
    fixture::device(u, 0x00AB_CDEF, 5)
}

/// A device "position" that moves 7 counts per SYNC, so the TPDOs carry something.
type Moving = fn(usize, i16, &mut CstDevice);

fn moving(_: usize, _: i16, d: &mut CstDevice) {
    let p = d.objects().position + 7;
    d.set_feedback(p, 0, 0);
}

type TestRig = Rig<Master, Direct<CstDevices<Moving>>>;

/// Two devices (nodes 1 and 2, starting at 1000 and −2000 counts) and a master
/// that believes they are `master_units`, on a virtual clock, the tap on.
fn rig_with(master_units: &[JointUnits]) -> TestRig {
    let u = [fixture::joint(1, 1_024_000, 50_000), fixture::joint(2, 655_360, 5_000)];
    let devices = u
        .iter()
        .zip([1000, -2000])
        .map(|(u, p)| {
            let mut d = device(u);
            d.set_feedback(p, 0, 0);
            d
        })
        .collect();
    let clock = Clock::virtual_time(PERIOD);
    let master = Master::new(bus_config(), master_units, PERIOD, clock.now());
    Rig::direct(master, CstDevices::with_plant(devices, moving as Moving), clock).with_tap()
}

fn rig() -> TestRig {
    rig_with(&[fixture::joint(1, 1_024_000, 50_000), fixture::joint(2, 655_360, 5_000)])
}

fn log(r: &TestRig, from: usize) -> Vec<String> {
    r.frames()[from..].iter().map(|t| t.frame.to_string()).collect()
}

#[test]
fn boot_configure_enable_run_and_stop() {
    let mut r = rig();
    r.set_up().unwrap();
    assert_eq!(r.drives().phase(), Phase::Ready, "events: {:?}", r.events());
    r.enable();
    assert_eq!(r.drives().phase(), Phase::Enabling, "events: {:?}", r.events());
    for n in [1, 2] {
        assert!(r.events().contains(&DriveEvent::BootUp { drive: n }));
        assert!(r.events().contains(&DriveEvent::Configured { drive: n }));
    }
    // The set-up went out as the standard's bytes.
    let setup = log(&r, 0);
    for want in [
        "000#8201",             // NMT reset communication, node 1
        "701#00",               // boot-up
        "601#2F6060000A000000", // modes of operation = CST
        "581#6060600000000000", // its confirmation
        "601#4061600000000000", // modes display read
        "581#4F6160000A000000", // = 10
        "601#23061000E8030000", // 0x1006 = 1000 µs
        "601#2300140101020080", // RPDO1 COB-ID invalid
        "601#2F00160000000000", // RPDO1 mapping cleared
        "601#2300160110004060", // RPDO1 map 1: controlword
        "601#2300160210007160", // RPDO1 map 2: target torque
        "601#2F00160002000000", // two entries
        "601#2F00140201000000", // transmission type 1
        "601#2300140101020000", // RPDO1 valid on 0x201
        "602#23001A0220006460", // TPDO1 map 2 of node 2: position actual
        "601#2B17100064000000", // heartbeat 100 ms
        "000#0101",             // NMT start
    ] {
        assert!(setup.iter().any(|l| l == want), "missing {want} in the bus log");
    }
    // Enable over PDOs, with zero torque.
    for _ in 0..10 {
        r.cycle(&[5.0, 1.0]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Running, "events: {:?}", r.events());
    assert!(r.events().contains(&DriveEvent::Enabled));
    let enable_log = log(&r, 0);
    assert!(enable_log.iter().any(|l| l == "201#06000000"), "shutdown then ...");
    assert!(enable_log.iter().any(|l| l == "201#07000000"));
    assert!(enable_log.iter().any(|l| l == "201#0F000000"), "enable with zero torque");
    for i in 0..2 {
        assert_eq!(r.devices().device(i).power_state(), State::OperationEnabled);
    }
    // 1000 cycles: every cycle SYNC, both TPDOs, both RPDOs; torque arrives.
    let before = r.frames().len();
    for k in 0..1000 {
        r.cycle(&[10.0, -0.5]).unwrap();
        assert!(r.drives().replies_complete(), "cycle {k}: a TPDO is missing");
    }
    let frames: Vec<Frame> = r.frames()[before..].iter().map(|t| t.frame).collect();
    assert_eq!(frames.len(), 5 * 1000 + heartbeats(&frames));
    // 10 N·m of 50 N·m rated = 200 ‰ = 0x00C8; -0.5 of 5 N·m = -100 ‰ = 0xFF9C.
    assert!(frames.iter().any(|f| f.to_string() == "201#0F00C800"));
    assert!(frames.iter().any(|f| f.to_string() == "202#0F009CFF"));
    assert_eq!(r.devices().device(0).objects().target_torque, 200);
    let position = r.devices().device(0).objects().position;
    assert_eq!(position, 1000 + 7 * 1010, "one step per SYNC of the enable and the run");
    assert_eq!(r.drives().process_data(0).position, position);
    let fb = r.drives().feedback(0);
    assert!((fb.q - position as f64 * std::f64::consts::TAU / 1_024_000.0).abs() < 1e-12);
    assert_eq!(fb.age, 0);
    // Safe stop: quick stop, then disable voltage; torque zero meanwhile.
    r.safe_stop();
    for _ in 0..10 {
        r.cycle(&[10.0, -0.5]).unwrap();
    }
    assert_eq!(r.drives().phase(), Phase::Stopped, "events: {:?}", r.events());
    assert!(r.events().contains(&DriveEvent::Stopped));
    let tail = log(&r, before);
    assert!(tail.iter().any(|l| l == "201#02000000"), "quick stop with zero torque");
    for i in 0..2 {
        let d = r.devices_mut().device_mut(i);
        assert!(!d.power_state().torque_enabled());
        assert_eq!(d.on_sync(), 0);
    }
    assert_eq!(r.drives().bad_frames(), 0);
}

fn heartbeats(frames: &[Frame]) -> usize {
    frames.iter().filter(|f| f.id() & 0x780 == 0x700).count()
}

/// The first failure the master reported: the drive it blames and the message.
fn failure(m: &mut Master) -> Option<(Option<u8>, String)> {
    let mut failed = None;
    while let Some(e) = m.poll_event() {
        if let DriveEvent::Failed { drive, message } = e {
            failed.get_or_insert((drive, message));
        }
    }
    failed
}

#[test]
fn a_device_that_never_boots_times_out() {
    let u = [fixture::joint(1, 1_024_000, 50_000), fixture::joint(9, 655_360, 5_000)];
    let mut m = Master::new(bus_config(), &u, PERIOD, Instant::ZERO);
    // Node 1 boots; node 9 does not exist.
    let mut dev = device(&u[0]);
    while let Some(f) = dev.poll_frame() {
        m.handle_frame(&f, us(10));
    }
    // Node 1's first SDO is answered at once, so only the boot deadline runs out.
    while let Some(f) = m.poll_frame() {
        dev.handle_frame(&f, us(20));
        while let Some(r) = dev.poll_frame() {
            m.handle_frame(&r, us(30));
        }
    }
    m.handle_timeout(us(400_000));
    assert_eq!(failure(&mut m), None);
    m.handle_timeout(us(600_000));
    let want = MasterError::BootTimeout { node: 9, ms: 500 }.to_string();
    assert_eq!(failure(&mut m), Some((Some(9), want)));
    assert_eq!(m.phase(), Phase::Stopped);
}

#[test]
fn a_device_that_never_boots_stops_the_rigs_set_up() {
    // The same through the rig: its virtual clock runs the boot deadline out.
    let u = [fixture::joint(1, 1_024_000, 50_000), fixture::joint(9, 655_360, 5_000)];
    let clock = Clock::virtual_time(PERIOD);
    let master = Master::new(bus_config(), &u, PERIOD, clock.now());
    let mut r = Rig::direct(master, CstDevices::new(vec![device(&u[0])]), clock);
    assert!(matches!(r.set_up(), Err(RigError::SetUpStopped)));
    let want = MasterError::BootTimeout { node: 9, ms: 500 }.to_string();
    assert!(r.events().contains(&DriveEvent::Failed { drive: Some(9), message: want }), "{:?}", r.events());
    let waited = r.now() - Instant::ZERO;
    assert!(waited > Duration::from_millis(500) && waited <= Duration::from_millis(502), "{waited:?}");
}

#[test]
fn a_device_that_stops_answering_sdo_times_out_with_an_abort() {
    let u = [fixture::joint(1, 1_024_000, 50_000)];
    let mut m = Master::new(bus_config(), &u, PERIOD, Instant::ZERO);
    let mut dev = device(&u[0]);
    while let Some(f) = dev.poll_frame() {
        m.handle_frame(&f, us(10));
    }
    let sent: Vec<Frame> = std::iter::from_fn(|| m.poll_frame()).collect();
    assert_eq!(sent.last().unwrap().to_string(), "601#4000100000000000", "reads 0x1000 first");
    m.handle_timeout(us(60_011));
    let (drive, e) = failure(&mut m).unwrap();
    assert_eq!(drive, Some(1));
    assert!(e.contains("1000:00 timed out after 50 ms"), "{e}");
    // The gateway's own heartbeat (0x77F, operational) is due by now too.
    let after: Vec<String> = std::iter::from_fn(|| m.poll_frame()).map(|f| f.to_string()).collect();
    assert_eq!(after, ["77F#05", "601#8000100000000405"], "heartbeat, then abort 0x05040000");
}

#[test]
fn wrong_rated_torque_stops_the_set_up_with_a_named_check() {
    // The master believes drive 2 is rated 6 N·m; the drive says 5.
    let mut r = rig_with(&[fixture::joint(1, 1_024_000, 50_000), fixture::joint(2, 655_360, 6_000)]);
    assert!(matches!(r.set_up(), Err(RigError::SetUpStopped)));
    let failed: Vec<_> = r.events().iter().filter(|e| matches!(e, DriveEvent::Failed { .. })).collect();
    assert_eq!(failed.len(), 1, "{:?}", r.events());
    let DriveEvent::Failed { drive, message } = failed[0] else { unreachable!() };
    assert_eq!(*drive, Some(2));
    assert!(message.contains("node 2") && message.contains("6076:00") && message.contains("0x1770"), "{message}");
    assert_eq!(r.drives().phase(), Phase::Stopped);
}
