//! The gateway owns its bus: a second master's frames, spoofed samples and random
//! traffic over vcan, each against a running trial (`gateway trial --iface`, a
//! lockstep `sim_drive` child). Every command or impersonation ends in the safe
//! stop naming the frame within 3 cycles, with zero torque confirmed at both
//! drives, whatever NMT state the stranger left them in; unrelated traffic
//! leaves the trajectory unchanged.

use drivers::bus::socketcan::SocketCanBus;
use drivers::bus::{Bus, Incoming};
use drivers::drive::{DriveEvent, ForeignKind};
use drivers::Frame;
use gateway::log::{read_log, Event, GatewayEvent, StopReason, TrialLog};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{vcan_ifaces, workspace_bin};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gw-own-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A Dahl trial of `seconds` over `iface` in the background.
fn trial(iface: &str, dir: &Path, seconds: u32) -> Child {
    Command::new(workspace_bin("gateway"))
        .args(["trial", "--controller", "dahl", "--seconds", &seconds.to_string(), "--out", dir.to_str().unwrap()])
        .args(["--iface", iface])
        .args(system_tests::VM_CIA_SLACK)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Wait until the trial has run `RUNNING_CYCLES` cycles with drive 1 enabled
/// (its RPDOs carry enable operation): the frames below come mid-trial, not at
/// its first cycle. A trial that ends first is reported with its output.
fn wait_running(bus: &mut SocketCanBus, child: &mut Child) {
    let until = Instant::now() + Duration::from_secs(60);
    let mut enabled = 0;
    while Instant::now() < until {
        if let Ok(Some(Incoming::Frame(f))) = bus.recv_timeout(drivers::time::Duration::from_millis(50)) {
            if f.id() == 0x201 && f.data().len() == 4 && f.data()[0] == 0x0F {
                enabled += 1;
                if enabled == RUNNING_CYCLES {
                    return;
                }
            }
        }
        if let Ok(Some(status)) = child.try_wait() {
            let mut out = String::new();
            for pipe in [
                child.stdout.take().map(|p| Box::new(p) as Box<dyn std::io::Read>),
                child.stderr.take().map(|p| Box::new(p) as Box<dyn std::io::Read>),
            ]
            .into_iter()
            .flatten()
            {
                let mut p = pipe;
                let _ = p.read_to_string(&mut out);
            }
            panic!("the trial ended ({status}) after {enabled} enabled cycles, before the test's frames:\n{out}");
        }
    }
    panic!("the trial did not run {RUNNING_CYCLES} enabled cycles within 60 s ({enabled} seen)");
}

/// Enabled cycles a trial runs before a test sends its frames.
const RUNNING_CYCLES: u32 = 500;

fn send(bus: &mut SocketCanBus, id: u16, data: &[u8]) {
    bus.send(&Frame::new(id, data).unwrap()).unwrap();
}

fn finish(child: Child) -> String {
    let o = child.wait_with_output().unwrap();
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// SYNCs the gateway sent between the first received frame with `id` (and, when
/// given, first byte) and its safe-stop event: the cycles it took to react.
fn cycles_to_stop(log: &TrialLog, id: u32, first: Option<u8>) -> usize {
    let seen = log
        .can
        .iter()
        .find(|c| !c.tx && c.id == id && first.is_none_or(|b| c.data[0] == b))
        .unwrap_or_else(|| panic!("the log has no received 0x{id:03X}"))
        .t;
    let stop = log
        .events
        .iter()
        .find(|e| matches!(e.event, Event::Gateway(GatewayEvent::SafeStop { .. })))
        .expect("a safe-stop event")
        .t;
    log.can.iter().filter(|c| c.tx && c.id == 0x080 && c.t >= seen && c.t <= stop).count()
}

/// Both drives' torque off, confirmed by the gateway (statusword or restart).
fn torque_off_confirmed(log: &TrialLog) -> Vec<u8> {
    let mut off: Vec<u8> = log
        .events
        .iter()
        .filter_map(|e| match e.event {
            Event::Drive(DriveEvent::TorqueOff { drive, .. }) => Some(drive),
            _ => None,
        })
        .collect();
    off.sort();
    off.dedup();
    off
}

/// One foreign-master case: start a trial, send `frames` once it runs, and check
/// the stop names `kind` on `id`, within 3 cycles, with both drives confirmed off.
fn foreign_case(name: &str, kind: ForeignKind, frames: &[(u16, &[u8])]) {
    let iface = vcan_ifaces(1)[0].clone();
    let dir = tmpdir(name);
    let mut bus = SocketCanBus::open(&iface, &[], false).unwrap();
    let mut child = trial(&iface, &dir, 60);
    wait_running(&mut bus, &mut child);
    for (id, data) in frames {
        send(&mut bus, *id, data);
    }
    let out = finish(child);
    let log = read_log(&dir.join("dahl.mcap")).expect("log readable");
    assert!(log.complete, "{name}: log finalised\n{out}");
    let (id, data) = frames[0];
    match log.stop_reason() {
        Some(StopReason::ForeignFrame { kind: k, id: i, .. }) => {
            assert_eq!((k, i), (kind, id), "{name}: the reason names the frame\n{out}")
        }
        other => panic!("{name}: stopped for {other:?}\n{out}"),
    }
    let n = cycles_to_stop(&log, id as u32, data.first().copied());
    assert!(n <= 3, "{name}: {n} cycles from the frame to the safe stop");
    assert_eq!(torque_off_confirmed(&log), vec![1, 2], "{name}: zero torque confirmed at both drives\n{out}");
    assert!(log.drives_stopped(), "{name}: the log says the drives stopped\n{out}");
    println!("{name}: stopped {n} cycles after the frame; {} control records", log.control.len());
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_foreign_rpdo_stops_the_trial() {
    // Enable operation and 25 N·m (500 ‰ of 50 N·m) on drive 1's RPDO1.
    foreign_case("rpdo", ForeignKind::Rpdo, &[(0x201, &[0x0F, 0x00, 0xF4, 0x01])]);
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_second_sync_producer_stops_the_trial() {
    foreign_case("sync", ForeignKind::Sync, &[(0x080, &[])]);
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_foreign_sdo_write_stops_the_trial() {
    // Expedited download of 0x6071 = 500 to node 1.
    foreign_case("sdo", ForeignKind::SdoWrite, &[(0x601, &[0x2B, 0x71, 0x60, 0x00, 0xF4, 0x01, 0x00, 0x00])]);
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_spoofed_tpdo_stops_the_trial() {
    // Operation enabled, a position 10° off, 200 N·m: one more TPDO1 of node 1.
    let counts = (10.0 / 360.0 * 1_024_000.0) as i32 + 170_000;
    let mut d = vec![0x27, 0x02];
    d.extend_from_slice(&counts.to_le_bytes());
    d.extend_from_slice(&4000i16.to_le_bytes());
    let iface = vcan_ifaces(1)[0].clone();
    let dir = tmpdir("tpdo");
    let mut bus = SocketCanBus::open(&iface, &[], false).unwrap();
    let mut child = trial(&iface, &dir, 60);
    wait_running(&mut bus, &mut child);
    send(&mut bus, 0x181, &d);
    let out = finish(child);
    let log = read_log(&dir.join("dahl.mcap")).expect("log readable");
    assert!(log.complete, "{out}");
    assert!(
        matches!(log.stop_reason(), Some(StopReason::ImplausibleFeedback { drive: 1, .. })),
        "stopped for {:?}\n{out}",
        log.stop_reason()
    );
    assert_eq!(torque_off_confirmed(&log), vec![1, 2], "{out}");
    let n = cycles_to_stop(&log, 0x181, Some(0x27));
    assert!(n <= 3, "{n} cycles from the spoofed sample to the safe stop");
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_foreign_nmt_stop_still_ends_at_zero_torque() {
    foreign_case("nmt-stop", ForeignKind::Nmt, &[(0x000, &[0x02, 0x00])]);
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_foreign_nmt_pre_operational_still_ends_at_zero_torque() {
    foreign_case("nmt-preop", ForeignKind::Nmt, &[(0x000, &[0x80, 0x00])]);
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn a_foreign_sdo_read_is_ridden_through() {
    let iface = vcan_ifaces(1)[0].clone();
    let dir = tmpdir("sdo-read");
    let mut bus = SocketCanBus::open(&iface, &[], false).unwrap();
    let mut child = trial(&iface, &dir, 3);
    wait_running(&mut bus, &mut child);
    // Upload 0x6041 from node 2.
    send(&mut bus, 0x602, &[0x40, 0x41, 0x60, 0x00, 0, 0, 0, 0]);
    let out = finish(child);
    let log = read_log(&dir.join("dahl.mcap")).expect("log readable");
    assert_eq!(log.stop_reason(), Some(StopReason::Completed), "{out}");
    assert!(
        log.events.iter().any(|e| matches!(
            e.event,
            Event::Drive(DriveEvent::Foreign { kind: ForeignKind::SdoRead, id: 0x602, .. })
        )),
        "the read is logged"
    );
}

/// 100,000 random frames on ids no drive or the gateway uses, at 5,000 a second
/// (about what a 1 Mbit/s bus has room for beside the trial's own frames), leave a
/// lockstep trial's trajectory exactly as it is without them.
#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn random_unrelated_traffic_leaves_the_trajectory_unchanged() {
    let iface = vcan_ifaces(1)[0].clone();
    let (a, b) = (tmpdir("quiet"), tmpdir("noisy"));
    let seconds = 60;
    let out_a = finish(trial(&iface, &a, seconds));
    // One socket sees the trial start; the sender hears nothing (a kernel filter
    // on an id nobody uses), so it spends its time sending.
    let mut watch = SocketCanBus::open(&iface, &[drivers::bus::IdFilter::exact(0x201)], false).unwrap();
    let mut bus = SocketCanBus::open(&iface, &[drivers::bus::IdFilter::exact(0x7FE)], false).unwrap();
    let mut noisy = trial(&iface, &b, seconds);
    wait_running(&mut watch, &mut noisy);
    drop(watch);
    let mut rng = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let (start, mut sent) = (Instant::now(), 0u32);
    while sent < 100_000 {
        let r = next();
        // Function codes 2..=15 with node ids 3..=126: nobody's in this set-up
        // (drives 1 and 2, the gateway 127), and never NMT or SYNC; and 29-bit ids.
        let node = 3 + (r % 124) as u16;
        let fc = 2 + ((r >> 8) % 14) as u16;
        let len = ((r >> 16) % 9) as usize;
        let data = (r >> 24).to_le_bytes();
        let f = if r >> 60 == 0 {
            Frame::new_extended(((r >> 20) as u32) & 0x1FFF_FFFF, &data[..len]).unwrap()
        } else {
            Frame::new(fc << 7 | node, &data[..len]).unwrap()
        };
        if bus.send(&f).is_ok() {
            sent += 1;
        } else {
            std::thread::sleep(Duration::from_micros(100));
        }
        // Paced by the hundred: frame k goes out by k / 5,000 s, not earlier.
        if sent.is_multiple_of(100) {
            let due = Duration::from_micros(sent as u64 * 200);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
    }
    let took = start.elapsed();
    let still_running = noisy.try_wait().unwrap().is_none();
    let out_b = finish(noisy);
    let (la, lb) = (read_log(&a.join("dahl.mcap")).unwrap(), read_log(&b.join("dahl.mcap")).unwrap());
    assert_eq!(la.stop_reason(), Some(StopReason::Completed), "{out_a}");
    assert_eq!(lb.stop_reason(), Some(StopReason::Completed), "{out_b}");
    assert!(still_running, "the trial ended before the 100,000 frames were sent ({took:?}): lengthen it\n{out_b}");
    assert_eq!(la.control.len(), lb.control.len());
    if let Some((x, _)) = la.control.iter().zip(&lb.control).find(|(x, y)| (x.q, x.tau) != (y.q, y.tau)) {
        let c = x.cycle;
        let near =
            |l: &TrialLog| l.timing.iter().filter(|t| t.cycle + 5 > c && t.cycle < c + 3).copied().collect::<Vec<_>>();
        println!("first difference at cycle {c}\nquiet timing {:?}\nnoisy timing {:?}", near(&la), near(&lb));
    }
    for (x, y) in la.control.iter().zip(&lb.control) {
        assert_eq!((x.q, x.tau), (y.q, y.tau), "cycle {}", x.cycle);
    }
    let heard = lb.can.iter().filter(|c| !c.tx && (c.extended || (3..=126).contains(&(c.id & 0x7F)))).count();
    println!(
        "{sent} random frames in {:?}, {heard} of them logged by the gateway; trajectory unchanged",
        start.elapsed()
    );
    assert!(heard >= 99_000, "the noise reached the gateway during the trial ({heard} frames logged)");
}
