//! Master and device sides over the in-memory bus: boot, set-up, enable, 1000
//! cycles, safe stop.

use drivers::bus::memory::{MemoryBus, MemoryPort};
use drivers::bus::{Bus, Incoming};
use drivers::cia402::State;
use drivers::device::{CstDevice, DeviceConfig, DriveObjects, Identity};
use drivers::master::{BusConfig, Master, MasterError, MasterEvent, Phase};
use drivers::units::JointUnits;
use drivers::Frame;

fn bus_config() -> BusConfig {
    BusConfig {
        iface: "vcan0".into(),
        bitrate: 1_000_000,
        sdo_timeout_ms: 50,
        boot_timeout_ms: 500,
        enable_step_timeout_ms: 50,
        heartbeat_ms: 100,
        heartbeat_timeout_ms: 300,
        missing_reply_cycles: 3,
        vendor_id: Some(0x00AB_CDEF),
    }
}

fn units(node: u8, cpr: u32, rated: u32) -> JointUnits {
    JointUnits { node, counts_per_rev: cpr, rated_torque_mnm: rated, direction: 1, zero_offset_counts: 0 }
}

fn device(u: &JointUnits) -> CstDevice {
    let id = Identity {
        vendor_id: 0x00AB_CDEF,
        product_code: 402,
        revision: 1,
        serial: u.node as u32,
        name: format!("drive {}", u.node),
    };
    CstDevice::new(
        DriveObjects::new(u.node, id, u.rated_torque_mnm),
        DeviceConfig { rpdo_timeout_syncs: 5, rpdo_timeout_us: 0 },
    )
}

/// Everything on one thread: a master, two devices, an observer recording the bus.
struct Rig {
    master: Master,
    mport: MemoryPort,
    devices: Vec<(CstDevice, MemoryPort)>,
    tap: MemoryPort,
    log: Vec<Frame>,
    now: u64,
    events: Vec<MasterEvent>,
    /// A device "position" that moves, so the TPDOs carry something.
    position: [i32; 2],
}

impl Rig {
    fn new() -> Rig {
        let bus = MemoryBus::new();
        let u = [units(1, 1_024_000, 50_000), units(2, 655_360, 5_000)];
        let tap = bus.port(false, &[]);
        let devices = u.iter().map(|u| (device(u), bus.port(false, &[]))).collect();
        Rig {
            master: Master::new(bus_config(), &u, 1000, 0),
            mport: bus.port(false, &[]),
            devices,
            tap,
            log: Vec::new(),
            now: 0,
            events: Vec::new(),
            position: [1000, -2000],
        }
    }

    /// Move frames until the bus is quiet.
    fn pump(&mut self) {
        for _ in 0..1000 {
            let mut moved = false;
            while let Some(f) = self.master.poll_frame() {
                self.mport.send(&f).unwrap();
                moved = true;
            }
            for (i, (d, p)) in self.devices.iter_mut().enumerate() {
                d.handle_timeout(self.now);
                while let Some(f) = d.poll_frame() {
                    p.send(&f).unwrap();
                    moved = true;
                }
                while let Some(Incoming::Frame(f)) = p.try_recv().unwrap() {
                    if d.handle_frame(&f, self.now) {
                        d.on_sync();
                        self.position[i] += 7;
                        d.set_feedback(self.position[i], 0, 0);
                        d.transmit_tpdos();
                    }
                    moved = true;
                }
            }
            while let Some(Incoming::Frame(f)) = self.mport.try_recv().unwrap() {
                self.master.handle_frame(&f, self.now);
                moved = true;
            }
            self.master.handle_timeout(self.now);
            while let Some(e) = self.master.poll_event() {
                self.events.push(e);
            }
            if !moved {
                break;
            }
        }
        while let Some(Incoming::Frame(f)) = self.tap.try_recv().unwrap() {
            self.log.push(f);
        }
    }

    fn cycle(&mut self, torques: [f64; 2]) {
        self.now += 1000;
        self.master.begin_cycle();
        self.pump();
        self.master.end_cycle(&torques, self.now);
        self.pump();
    }
}

#[test]
fn boot_configure_enable_run_and_stop() {
    let mut r = Rig::new();
    r.pump();
    assert_eq!(r.master.phase(), Phase::Enabling, "events: {:?}", r.events);
    for n in [1, 2] {
        assert!(r.events.contains(&MasterEvent::BootUp(n)));
        assert!(r.events.contains(&MasterEvent::Configured(n)));
    }
    // The set-up went out as the standard's bytes.
    let log: Vec<String> = r.log.iter().map(|f| f.to_string()).collect();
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
        assert!(log.iter().any(|l| l == want), "missing {want} in the bus log");
    }
    // Enable over PDOs, with zero torque.
    for _ in 0..10 {
        r.cycle([5.0, 1.0]);
    }
    assert_eq!(r.master.phase(), Phase::Running, "events: {:?}", r.events);
    assert!(r.events.contains(&MasterEvent::Enabled));
    let enable_log: Vec<String> = r.log.iter().map(|f| f.to_string()).collect();
    assert!(enable_log.iter().any(|l| l == "201#06000000"), "shutdown then ...");
    assert!(enable_log.iter().any(|l| l == "201#07000000"));
    assert!(enable_log.iter().any(|l| l == "201#0F000000"), "enable with zero torque");
    for (d, _) in &r.devices {
        assert_eq!(d.power_state(), State::OperationEnabled);
    }
    // 1000 cycles: every cycle SYNC, both TPDOs, both RPDOs; torque arrives.
    let before = r.log.len();
    for k in 0..1000 {
        r.cycle([10.0, -0.5]);
        assert!(r.master.replies_complete(), "cycle {k}: a TPDO is missing");
    }
    assert_eq!(r.log.len() - before, 5 * 1000 + heartbeats(&r.log[before..]));
    // 10 N·m of 50 N·m rated = 200 ‰ = 0x00C8; -0.5 of 5 N·m = -100 ‰ = 0xFF9C.
    assert!(r.log[before..].iter().any(|f| f.to_string() == "201#0F00C800"));
    assert!(r.log[before..].iter().any(|f| f.to_string() == "202#0F009CFF"));
    assert_eq!(r.devices[0].0.objects().target_torque, 200);
    let fb = r.master.feedback(0);
    assert_eq!(fb.position, r.position[0]);
    assert!((fb.q - r.position[0] as f64 * std::f64::consts::TAU / 1_024_000.0).abs() < 1e-12);
    // Safe stop: quick stop, then disable voltage; torque zero meanwhile.
    r.master.safe_stop(r.now);
    for _ in 0..10 {
        r.cycle([10.0, -0.5]);
    }
    assert_eq!(r.master.phase(), Phase::Stopped, "events: {:?}", r.events);
    assert!(r.events.contains(&MasterEvent::Stopped));
    let tail: Vec<String> = r.log[before..].iter().map(|f| f.to_string()).collect();
    assert!(tail.iter().any(|l| l == "201#02000000"), "quick stop with zero torque");
    for (d, _) in &mut r.devices {
        assert!(!d.power_state().torque_enabled());
        assert_eq!(d.on_sync(), 0);
    }
    assert_eq!(r.master.bad_frames(), 0);
}

fn heartbeats(frames: &[Frame]) -> usize {
    frames.iter().filter(|f| f.id() & 0x780 == 0x700).count()
}

fn failure(m: &mut Master) -> Option<MasterError> {
    let mut failed = None;
    while let Some(e) = m.poll_event() {
        if let MasterEvent::Failed(e) = e {
            failed.get_or_insert(e);
        }
    }
    failed
}

#[test]
fn a_device_that_never_boots_times_out() {
    let u = [units(1, 1_024_000, 50_000), units(9, 655_360, 5_000)];
    let mut m = Master::new(bus_config(), &u, 1000, 0);
    // Node 1 boots; node 9 does not exist.
    let mut dev = device(&u[0]);
    while let Some(f) = dev.poll_frame() {
        m.handle_frame(&f, 10);
    }
    // Node 1's first SDO is answered at once, so only the boot deadline runs out.
    while let Some(f) = m.poll_frame() {
        dev.handle_frame(&f, 20);
        while let Some(r) = dev.poll_frame() {
            m.handle_frame(&r, 30);
        }
    }
    m.handle_timeout(400_000);
    assert_eq!(failure(&mut m), None);
    m.handle_timeout(600_000);
    assert_eq!(failure(&mut m), Some(MasterError::BootTimeout { node: 9, ms: 500 }));
    assert_eq!(m.phase(), Phase::Stopped);
}

#[test]
fn a_device_that_stops_answering_sdo_times_out_with_an_abort() {
    let u = [units(1, 1_024_000, 50_000)];
    let mut m = Master::new(bus_config(), &u, 1000, 0);
    let mut dev = device(&u[0]);
    while let Some(f) = dev.poll_frame() {
        m.handle_frame(&f, 10);
    }
    let sent: Vec<Frame> = std::iter::from_fn(|| m.poll_frame()).collect();
    assert_eq!(sent.last().unwrap().to_string(), "601#4000100000000000", "reads 0x1000 first");
    m.handle_timeout(60_011);
    let e = failure(&mut m).unwrap();
    assert!(e.to_string().contains("1000:00 timed out after 50 ms"), "{e}");
    assert_eq!(m.poll_frame().unwrap().to_string(), "601#8000100000000405", "abort 0x05040000");
}

#[test]
fn wrong_rated_torque_stops_the_set_up_with_a_named_check() {
    let mut r = Rig::new();
    // The master believes drive 2 is rated 6 N·m; the drive says 5.
    let u = [units(1, 1_024_000, 50_000), units(2, 655_360, 6_000)];
    r.master = Master::new(bus_config(), &u, 1000, 0);
    r.pump();
    let failed: Vec<_> = r.events.iter().filter(|e| matches!(e, MasterEvent::Failed(_))).collect();
    assert_eq!(failed.len(), 1, "{:?}", r.events);
    let msg = match failed[0] {
        MasterEvent::Failed(e) => e.to_string(),
        _ => unreachable!(),
    };
    assert!(msg.contains("node 2") && msg.contains("6076:00") && msg.contains("0x1770"), "{msg}");
    assert_eq!(r.master.phase(), Phase::Stopped);
}
