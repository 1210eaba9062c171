//! The ODrive (CANSimple) and MIT-mode set-ups over vcan against a `sim_drive
//! --lockstep` child: the same trajectory as in-process, every injected fault
//! ends in the safe stop, and a SIGKILLed gateway leaves each drive doing what its
//! real firmware does (ODrive: the watchdog idles the axes; MIT mode: the motors
//! keep their last command unless their CAN timeout is set), said on
//! `sim_drive`'s stderr.

use drivers::bus::socketcan::SocketCanBus;
use drivers::bus::{Bus, IdFilter, Incoming};
use drivers::mit::{Command as MitCommand, MitSettings, Special};
use drivers::odrive::frames::{axis_error, axis_state, cmd, Message};
use drivers::Frame;
use gateway::log::read_log;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use system_tests::{repo_root, vcan_ifaces, workspace_bin};

const ODRIVE: &str = "config/odrive-arm.toml";
const MIT: &str = "config/mit-ak80-arm.toml";

/// The emulator cycle (round of commands) the faults start at.
const AT: u64 = 1500;
/// `bus.missing_reply_cycles` of both shipped set-ups.
const MISSING_REPLY_CYCLES: u64 = 5;
/// Timing slack for this VM (QEMU without KVM), which stalls whole for up to
/// ~250 ms at times, once in a while: added to every bound on a reaction time.
const VM_SLACK_MS: f64 = 150.0;

fn gateway(args: &[&str]) -> Output {
    Command::new(workspace_bin("gateway")).args(args).output().expect("run gateway")
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gwp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn shipped(config: &str) -> String {
    std::fs::read_to_string(repo_root().join(config)).unwrap()
}

/// `text` with each `from` replaced by `to`; each `from` must be there exactly once.
fn edited(mut text: String, edits: &[(&str, &str)]) -> String {
    for (from, to) in edits {
        assert_eq!(text.matches(from).count(), 1, "the config has `{from}` once");
        text = text.replacen(from, to, 1);
    }
    text
}

/// A value of a set-up's `[protocol.<name>]` table.
fn protocol_value(text: &str, protocol: &str, key: &str) -> toml::Value {
    let t: toml::Table = toml::from_str(text).unwrap();
    t["protocol"][protocol][key].clone()
}

/// `text` with VM slack on the lockstep reply wait: a cycle whose samples are
/// later than `runtime.lockstep_reply_timeout_ms` counts them missing, and a VM
/// stall longer than the shipped wait (150 ms ODrive, 250 ms MIT) would change the
/// trajectory. 600 ms stays below the drives' own timeouts (the set-up check).
fn lockstep_wait_slack(text: String) -> String {
    let t: toml::Table = toml::from_str(&text).unwrap();
    let wait = t["runtime"]["lockstep_reply_timeout_ms"].clone();
    edited(text, &[(&format!("lockstep_reply_timeout_ms = {wait}"), "lockstep_reply_timeout_ms = 600")])
}

/// The ODrive set-up with VM slack at boot: in this VM the gateway's `sim_drive`
/// child has been seen to take more than the default `boot_timeout_ms` (2000 ms)
/// to send its first heartbeat.
fn odrive_booting_in_the_vm(text: String) -> String {
    edited(
        text,
        &[(
            "[protocol.odrive]\n",
            "[protocol.odrive]\nboot_timeout_ms = 5000  # VM slack: a slow child start\n\
             sdo_timeout_ms = 500  # VM slack: a read-back behind a stall\n",
        )],
    )
}

/// The ODrive set-up with VM slack: the shipped watchdog and heartbeat timeout
/// are shorter than, or about, this VM's worst whole-machine stall (~250 ms), and
/// either would end a trial that is otherwise fine (and so, with them raised,
/// would the lockstep reply wait). What these tests compare is the trajectory and
/// the stop, not those timers (the SIGKILL test runs the shipped watchdog).
fn odrive_with_vm_slack() -> String {
    let text = shipped(ODRIVE);
    let (hb, wd) = (
        protocol_value(&text, "odrive", "heartbeat_timeout_ms"),
        protocol_value(&text, "odrive", "watchdog_timeout_ms"),
    );
    let text = edited(
        text,
        &[
            (&format!("heartbeat_timeout_ms = {hb}"), "heartbeat_timeout_ms = 900"),
            (&format!("watchdog_timeout_ms = {wd}"), "watchdog_timeout_ms = 900"),
        ],
    );
    lockstep_wait_slack(odrive_booting_in_the_vm(text))
}

/// The MIT-mode set-up with VM slack: at boot (the gateway starts probing 200 ms
/// after it spawned its `sim_drive` child, and in this VM the child has been seen
/// to take more than the default `boot_timeout_ms`, 1000 ms, to start answering),
/// and on the lockstep reply wait.
fn mit_with_vm_slack() -> String {
    lockstep_wait_slack(edited(
        shipped(MIT),
        &[("[protocol.mit]\n", "[protocol.mit]\nboot_timeout_ms = 5000  # VM slack: a slow child start\n")],
    ))
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The lines of the closing table that carry figures.
fn table_rows(out: &str) -> Vec<&str> {
    out.lines().filter(|l| ["  dahl  ", "  viscous  ", "  better  "].iter().any(|p| l.starts_with(p))).collect()
}

/// The emulator's summary line of a trial's output, and its JSON.
fn sim_summary(out: &str) -> (String, serde_json::Value) {
    let line = out
        .lines()
        .find(|l| l.contains("sim_drive: {"))
        .unwrap_or_else(|| panic!("no sim_drive summary in:\n{out}"))
        .to_string();
    let v: serde_json::Value =
        serde_json::from_str(&line[line.find('{').unwrap()..]).unwrap_or_else(|e| panic!("{e}: {line}"));
    (line, v)
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn odrive_and_mit_trials_over_vcan_match_in_process() {
    let iface = vcan_ifaces(1)[0].clone();
    for (name, setup) in [("odrive", odrive_with_vm_slack()), ("mit", mit_with_vm_slack())] {
        let dir = tmpdir(&format!("same-{name}"));
        let cfg = write(&dir, &format!("{name}.toml"), &setup);
        let (a, b) = (dir.join("inproc"), dir.join("vcan"));
        let run = |out: &Path, over: Option<&str>| {
            let mut args = vec!["trial", "--config", cfg.to_str().unwrap(), "--seconds", "3"];
            args.extend(["--out", out.to_str().unwrap()]);
            if let Some(i) = over {
                args.extend(["--iface", i]);
            }
            let t0 = Instant::now();
            let o = gateway(&args);
            (o, t0.elapsed())
        };
        let ((o1, w1), (o2, w2)) = (run(&a, None), run(&b, Some(&iface)));
        assert!(o1.status.success(), "{name} in-process: {}", text(&o1));
        assert!(o2.status.success(), "{name} over vcan: {}", text(&o2));
        let (s1, s2) = (String::from_utf8_lossy(&o1.stdout), String::from_utf8_lossy(&o2.stdout));
        for (how, s, w) in [("in-process", &s1, w1), ("over vcan", &s2, w2)] {
            println!("{name} {how} ({w:.1?}):");
            for r in table_rows(s) {
                println!("{r}");
            }
        }
        for loop_ in ["dahl.mcap", "viscous.mcap"] {
            let (la, lb) = (read_log(&a.join(loop_)).unwrap(), read_log(&b.join(loop_)).unwrap());
            assert!(la.complete && lb.complete, "{name} {loop_}: logs complete");
            assert_eq!(la.control.len(), 3000, "{name} {loop_}");
            assert_eq!(la.control.len(), lb.control.len(), "{name} {loop_}");
            system_tests::assert_same_trajectory(&la, &lb, &format!("{name} {loop_}"));
            // The closing table's figures are the logged records' figures.
            let s = gateway::metrics::contouring(&lb.control, gateway::metrics::steady_from(&lb.control, 3.0)).unwrap();
            let printed = format!("{:.3} mm", s.peak * 1e3);
            assert!(s2.contains(&printed), "{name}: table lacks {printed}:\n{}", text(&o2));
            let slowest = lb.timing.iter().map(|t| t.reply_wait_us).fold(0.0, f64::max);
            println!(
                "{name} {loop_}: 3000 cycles bit-identical; peak e_c {printed}; slowest lockstep reply {slowest:.0} µs"
            );
        }
    }
}

/// How the plant's torque must end after a fault.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TorqueEnd {
    /// None on either joint.
    Off,
    /// None on joint 1; joint 2's motor, which hears nothing, keeps its last
    /// command (MIT mode without a CAN timeout: the real firmware's behaviour).
    KeptOnJoint2,
    /// None on joint 1; joint 2's axis, which hears nothing, has torque until its
    /// own watchdog runs out, which with the VM slack (900 ms) is after the gateway
    /// has stopped the emulator: its torque is off only if it said so.
    Joint2UntilItsWatchdog,
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn every_fault_of_each_protocol_ends_in_the_safe_stop() {
    let iface = vcan_ifaces(1)[0].clone();
    let fault = |kind: &str| {
        let fraction = if kind == "drop" { "fraction = 1.0\n" } else { "" };
        format!("\n[[faults]]\nkind = \"{kind}\"\nnode = 2\nat_cycle = {AT}\n{fraction}")
    };
    let missing = "missing_replies|heartbeat_lost";
    let replies = MISSING_REPLY_CYCLES + 2;
    // (label, set-up, expected reasons, control cycles allowed after AT, torque at the end)
    let cases: Vec<(&str, String, &str, u64, TorqueEnd)> = vec![
        // An axis error shows in the axis's next heartbeat, every 10 ms (on the
        // emulator's clock in lockstep: ten rounds), so the stop may come up to one
        // heartbeat later than the three cycles a fault in a reply needs.
        ("odrive fault", odrive_with_vm_slack() + &fault("fault"), "drive_fault|drive_state", 10 + 3, TorqueEnd::Off),
        // A silent axis (cut cable) is missed both ways; whichever of the reply and
        // heartbeat timeouts runs out first names it. It hears nothing either: only
        // its own watchdog (900 ms here) takes its torque off.
        (
            "odrive silent",
            odrive_with_vm_slack() + &fault("silent"),
            missing,
            replies,
            TorqueEnd::Joint2UntilItsWatchdog,
        ),
        // Every frame of the axis lost: it still hears the stop.
        ("odrive drop", odrive_with_vm_slack() + &fault("drop"), missing, replies, TorqueEnd::Off),
        // A motor's error code comes in its next reply, one cycle after the fault.
        ("mit fault", mit_with_vm_slack() + &fault("fault"), "drive_fault", 3, TorqueEnd::Off),
        // Motors send no heartbeat: only the replies count.
        ("mit silent", mit_with_vm_slack() + &fault("silent"), "missing_replies", replies, TorqueEnd::KeptOnJoint2),
        // Every reply lost: the motor still hears the stop's exit motor mode.
        ("mit drop", mit_with_vm_slack() + &fault("drop"), "missing_replies", replies, TorqueEnd::Off),
    ];
    for (i, (label, setup, reason, within, torque)) in cases.iter().enumerate() {
        let dir = tmpdir(&format!("fault{i}"));
        let cfg = write(&dir, "setup.toml", setup);
        let t0 = Instant::now();
        let o = gateway(&[
            "trial",
            "--config",
            cfg.to_str().unwrap(),
            "--controller",
            "dahl",
            "--seconds",
            "4",
            "--out",
            dir.to_str().unwrap(),
            "--iface",
            &iface,
        ]);
        let wall = t0.elapsed();
        let out = text(&o);
        let log = read_log(&dir.join("dahl.mcap")).unwrap_or_else(|e| panic!("{label}: {e}\n{out}"));
        let got = log.stop_reason().map(|r| r.name()).unwrap_or_default();
        let (line, sim) = sim_summary(&out);
        let tau: Vec<f64> = sim["tau"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let n = log.control.len() as u64;
        println!(
            "{label}: stopped for {got} after {n} control cycles ({:+} from {AT}, {within} allowed); emulator {} rounds; tau {tau:?}; {wall:.1?}",
            n as i64 - AT as i64,
            sim["syncs"]
        );
        assert!(!o.status.success(), "{label}: the trial should not complete:\n{out}");
        assert!(log.complete, "{label}: log not finalised");
        assert!(reason.split('|').any(|r| r == got), "{label}: stopped for {got:?}, expected {reason}:\n{out}");
        if got == "missing_replies" {
            let missed = log.timing.iter().filter(|t| t.missing & 0b10 != 0).count();
            assert!(missed >= 1, "{label}: no missed reply of node 2 logged");
        }
        match torque {
            TorqueEnd::Off => assert!(line.contains("\"tau\":[0.0,0.0]"), "{label}: torque at the end: {line}"),
            TorqueEnd::KeptOnJoint2 => {
                assert_eq!(tau[0], 0.0, "{label}: the motor that hears the stop leaves motor mode: {line}");
                assert_ne!(tau[1], 0.0, "{label}: a cut cable, no CAN timeout: the motor keeps its command: {line}");
                assert!(
                    out.contains("node 2: no frame from the master and no CAN timeout set: the motor keeps applying"),
                    "{label}: the emulator says so:\n{out}"
                );
            }
            TorqueEnd::Joint2UntilItsWatchdog => {
                assert_eq!(tau[0], 0.0, "{label}: the axis that hears the stop idles: {line}");
                let expired = out.contains("node 2: watchdog expired");
                assert_eq!(
                    tau[1] == 0.0,
                    expired,
                    "{label}: joint 2's torque off if and only if its watchdog ran out: {line}"
                );
            }
        }
        // Control cycle c runs at emulator cycle c + (its enable rounds): the
        // fault's cycle is at most AT in control cycles.
        assert!(n <= AT + within, "{label}: {n} control cycles, the stop was due within {within} of {AT}");
        assert!(n + 50 > AT, "{label}: stopped long before the fault ({n} cycles)");
    }
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn no_heartbeat_fault_is_refused_for_mit_motors() {
    let iface = vcan_ifaces(1)[0].clone();
    let dir = tmpdir("mit-nohb");
    let cfg =
        write(&dir, "setup.toml", &(shipped(MIT) + "\n[[faults]]\nkind = \"no-heartbeat\"\nnode = 2\nat_cycle = 0\n"));
    let mut listener = SocketCanBus::open(&iface, &[], false).unwrap();
    let o = gateway(&["trial", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--iface", &iface]);
    let out = text(&o);
    let heard = listener.recv_timeout(drivers::time::Duration::from_millis(500)).unwrap();
    assert!(!o.status.success(), "{out}");
    assert!(!dir.join("dahl.mcap").exists() && !dir.join("viscous.mcap").exists(), "a trial started:\n{out}");
    assert_eq!(heard, None, "the refused set-up put a frame on the bus:\n{out}");
    assert!(out.contains("faults[0]"), "the message names the fault: {out}");
    assert!(out.contains(cfg.to_str().unwrap()), "the message names the file: {out}");
    println!("refused: {}", out.trim());
}

/// A `gateway trial` of the Dahl loop in the background, stderr read line by line
/// as it comes (its `sim_drive` child writes there too).
struct Background {
    child: Child,
    dir: PathBuf,
    lines: mpsc::Receiver<(Instant, String)>,
    seen: Vec<(Instant, String)>,
}

impl Background {
    fn start(iface: &str, dir: &Path, cfg: &Path, seconds: u32) -> Background {
        let mut child = Command::new(workspace_bin("gateway"))
            .args(["trial", "--config", cfg.to_str().unwrap(), "--controller", "dahl"])
            .args(["--seconds", &seconds.to_string(), "--out", dir.to_str().unwrap(), "--iface", iface])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if tx.send((Instant::now(), line)).is_err() {
                    break;
                }
            }
        });
        Background { child, dir: dir.to_path_buf(), lines, seen: Vec::new() }
    }

    /// Every stderr line so far, with its arrival.
    fn lines(&mut self) -> &[(Instant, String)] {
        while let Ok(l) = self.lines.try_recv() {
            self.seen.push(l);
        }
        &self.seen
    }

    /// SIGKILL, and its instant; `None` when the trial had ended already.
    fn sigkill(&mut self) -> Option<Instant> {
        if self.child.try_wait().unwrap().is_some() {
            return None;
        }
        self.child.kill().unwrap(); // SIGKILL
        let at = Instant::now();
        self.child.wait().unwrap();
        Some(at)
    }

    /// Stop the orphaned `sim_drive`.
    fn stop_sim(&self) {
        let sim_cfg = self.dir.join("dahl.sim.toml");
        let _ = Command::new("pkill").args(["-TERM", "-f", sim_cfg.to_str().unwrap()]).status();
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.stop_sim();
    }
}

/// Read `bus` until `deadline` or until `f` says done; `f` sees each frame with
/// its arrival.
fn listen(bus: &mut SocketCanBus, deadline: Instant, mut f: impl FnMut(&Frame, Instant) -> bool) -> bool {
    while Instant::now() < deadline {
        if let Ok(Some(Incoming::Frame(fr))) = bus.recv_timeout(drivers::time::Duration::from_millis(5)) {
            if f(&fr, Instant::now()) {
                return true;
            }
        }
    }
    false
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn sigkill_of_the_gateway_odrive_watchdog_idles_the_axes() {
    // The shipped set-up: the axes' watchdog and heartbeat rate as it has them
    // (only the boot given VM slack).
    let iface = vcan_ifaces(1)[0].clone();
    let dir = tmpdir("kill-odrive");
    let setup = odrive_booting_in_the_vm(shipped(ODRIVE));
    let watchdog_ms = protocol_value(&setup, "odrive", "watchdog_timeout_ms").as_integer().unwrap() as f64;
    let heartbeat_ms = protocol_value(&setup, "odrive", "heartbeat_rate_ms").as_integer().unwrap() as f64;
    let cfg = write(&dir, "setup.toml", &setup);
    let set_input_torque = [1u16, 2].map(|n| n << 5 | cmd::SET_INPUT_TORQUE as u16);
    let heartbeat = [1u16, 2].map(|n| n << 5 | cmd::HEARTBEAT as u16);
    assert_eq!((set_input_torque, heartbeat), ([0x02E, 0x04E], [0x021, 0x041]));
    // Only what the timing needs, filtered in the kernel: a listener that took
    // every frame of a lockstep trial would fall behind and time them late.
    let filters: Vec<IdFilter> = set_input_torque.iter().chain(&heartbeat).map(|&id| IdFilter::exact(id)).collect();
    let mut listener = SocketCanBus::open(&iface, &filters, false).unwrap();
    let mut trial = Background::start(&iface, &dir, &cfg, 60);
    let torque_of = |f: &Frame| match Message::decode(f) {
        Ok((node, Message::SetInputTorque(t))) => Some((node as usize, t)),
        _ => None,
    };
    let running = listen(&mut listener, Instant::now() + Duration::from_secs(30), |f, _| {
        torque_of(f).is_some_and(|(_, t)| t != 0.0)
    });
    assert!(running, "no torque on the bus within 30 s: {:#?}", trial.lines());
    // Two seconds of running, reading all the while so that no backlog is left
    // to read (and mistime) after the kill.
    let mut last_torque = [None::<Instant>; 2];
    listen(&mut listener, Instant::now() + Duration::from_secs(2), |f, now| {
        if let Some((node, _)) = torque_of(f) {
            last_torque[node - 1] = Some(now);
        }
        false
    });
    let killed = trial.sigkill().unwrap_or_else(|| panic!("the trial ended before the kill: {:#?}", trial.lines()));
    // Each axis's first heartbeat that says IDLE with WATCHDOG_TIMER_EXPIRED.
    let mut expired = [None::<(Instant, u32)>; 2];
    let mut heartbeats_after = [0usize; 2];
    listen(&mut listener, Instant::now() + Duration::from_secs(3), |f, now| {
        match Message::decode(f) {
            // Frames sent before the kill may still have been queued when it came.
            Ok((node, Message::SetInputTorque(_))) => last_torque[node as usize - 1] = Some(now),
            Ok((node, Message::Heartbeat(h))) => {
                let i = node as usize - 1;
                heartbeats_after[i] += 1;
                let idle = h.axis_state == axis_state::IDLE && h.axis_error & axis_error::WATCHDOG_TIMER_EXPIRED != 0;
                if idle && expired[i].is_none() {
                    expired[i] = Some((now, h.axis_error));
                }
            }
            _ => {}
        }
        expired.iter().all(Option::is_some)
    });
    std::thread::sleep(Duration::from_millis(200)); // the stderr lines of the same moment
    let lines = trial.lines().to_vec();
    trial.stop_sim();
    let last = last_torque.map(|t| t.expect("torques heard"));
    let last_any = *last.iter().max().unwrap();
    println!("the last Set_Input_Torque read {:.1} ms after the kill", ms(last_any.saturating_duration_since(killed)));
    let bound = watchdog_ms + heartbeat_ms + VM_SLACK_MS;
    // The emulator's own word: each axis's watchdog ran out.
    for node in [1usize, 2] {
        let said = lines.iter().find(|(t, l)| *t >= killed && l.contains(&format!("node {node}: watchdog expired")));
        let (at, l) = said.unwrap_or_else(|| panic!("axis {node}: no \"watchdog expired\" on stderr: {lines:#?}"));
        println!(
            "axis {node}: stderr {:.1} ms after its last Set_Input_Torque heard: {}",
            ms(at.saturating_duration_since(last[node - 1])),
            l.trim()
        );
    }
    // And what any tool on the bus sees: the axes' heartbeats say so. The
    // watchdog, one heartbeat period, and VM slack after the gateway's last command.
    for (i, e) in expired.iter().enumerate() {
        let node = i + 1;
        let (t, error) = e.unwrap_or_else(|| {
            panic!(
                "axis {node}: no heartbeat with IDLE and WATCHDOG_TIMER_EXPIRED within 3 s of the kill \
                 ({} heartbeats heard after it); stderr {lines:#?}",
                heartbeats_after[i]
            )
        });
        let after = ms(t.saturating_duration_since(last_any));
        println!(
            "axis {node}: heartbeat {} IDLE {after:.1} ms after the last Set_Input_Torque heard ({:.1} ms after its own)",
            axis_error::describe(error),
            ms(t.saturating_duration_since(last[i]))
        );
        assert!(after <= bound, "axis {node}: idle {after:.1} ms after the gateway's last command, {bound} allowed");
    }
    let log = read_log(&dir.join("dahl.mcap")).expect("a killed trial's log still opens");
    assert!(!log.complete, "a SIGKILLed writer cannot have written the footer");
}

/// A Dahl trial on `cfg` SIGKILLed once both motors have had non-zero torque
/// commands for `run`: the trial, the kill's instant, and each motor's last
/// command frame heard on the bus. `None` when the trial ended before the kill.
fn mit_trial_killed(iface: &str, dir: &Path, cfg: &Path, run: Duration) -> Option<(Background, Instant, [Instant; 2])> {
    let setup = std::fs::read_to_string(cfg).unwrap();
    let table: toml::Table = toml::from_str(&setup).unwrap();
    let settings: MitSettings = table["protocol"]["mit"].clone().try_into().unwrap();
    let models: Vec<&str> = table["drives"].as_array().unwrap().iter().map(|d| d["model"].as_str().unwrap()).collect();
    let ranges = [settings.models[models[0]], settings.models[models[1]]];
    // Each motor's command id (its node): the gateway's frames only.
    let mut listener = SocketCanBus::open(iface, &[IdFilter::exact(0x001), IdFilter::exact(0x002)], false).unwrap();
    let mut trial = Background::start(iface, dir, cfg, 60);
    let motor = |f: &Frame| (f.id() as usize).checked_sub(1).filter(|i| *i < 2);
    let torque_of = |f: &Frame| -> Option<(usize, f64)> {
        let data: [u8; 8] = f.data().try_into().ok()?;
        let i = motor(f)?;
        Special::decode(&data).is_none().then(|| (i, MitCommand::unpack(&data, &ranges[i]).t))
    };
    let mut nonzero = [false; 2];
    let running = listen(&mut listener, Instant::now() + Duration::from_secs(30), |f, _| {
        if let Some((i, t)) = torque_of(f) {
            nonzero[i] |= t != 0.0;
        }
        nonzero == [true, true]
    });
    assert!(running, "no torque commands on the bus within 30 s: {:#?}", trial.lines());
    let mut last = [Instant::now(); 2];
    let mut note = |f: &Frame, now: Instant| {
        if let Some(i) = motor(f) {
            last[i] = now;
        }
        false
    };
    listen(&mut listener, Instant::now() + run, &mut note);
    let killed = trial.sigkill()?;
    // Frames sent before the kill may still have been queued when it came.
    listen(&mut listener, Instant::now() + Duration::from_millis(30), &mut note);
    Some((trial, killed, last))
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn sigkill_of_the_gateway_mit_factory_firmware_keeps_the_last_command() {
    // The shipped set-up: drive_can_timeout_ms = 0 and sim.mit_can_timeout_ms = 0,
    // the motors' factory firmware.
    let iface = vcan_ifaces(1)[0].clone();
    let dir = tmpdir("kill-mit");
    let setup = mit_with_vm_slack();
    assert!(setup.contains("drive_can_timeout_ms = 0") && setup.contains("mit_can_timeout_ms = 0"));
    let cfg = write(&dir, "setup.toml", &setup);
    let (mut trial, killed, _) =
        mit_trial_killed(&iface, &dir, &cfg, Duration::from_secs(2)).expect("the trial ran until the kill");
    std::thread::sleep(Duration::from_secs(1));
    let lines: Vec<(Instant, String)> = trial.lines().iter().filter(|(t, _)| *t >= killed).cloned().collect();
    trial.stop_sim();
    for node in [1, 2] {
        let says = format!("node {node}: no frame from the master and no CAN timeout set: the motor keeps applying ");
        let (at, l) = lines
            .iter()
            .find(|(_, l)| l.contains(&says))
            .unwrap_or_else(|| panic!("motor {node}: nothing said of the silent master: {lines:#?}"));
        let rest = &l[l.find(&says).unwrap() + says.len()..];
        let torque: f64 = rest.trim_end_matches("N·m").trim().parse().unwrap_or_else(|e| panic!("{e}: {l}"));
        println!("motor {node}: {:.1} ms after the kill: {}", ms(at.duration_since(killed)), l.trim());
        assert_ne!(torque, 0.0, "motor {node}: {l}");
    }
    assert!(!lines.iter().any(|(_, l)| l.contains("CAN timeout after")), "no CAN timeout is set: {lines:#?}");
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn sigkill_of_the_gateway_mit_can_timeout_takes_the_torque_off() {
    let iface = vcan_ifaces(1)[0].clone();
    // The motors' CAN timeout at 50 ms, declared and emulated. The set-up check
    // wants the lockstep reply wait (plus the other missed cycles) below it, or a
    // healthy motor's timeout would run out while the gateway waits on a silent
    // one: 40 ms.
    let setup = edited(
        mit_with_vm_slack(),
        &[
            ("drive_can_timeout_ms = 0", "drive_can_timeout_ms = 50"),
            ("mit_can_timeout_ms = 0", "mit_can_timeout_ms = 50"),
            ("lockstep_reply_timeout_ms = 600", "lockstep_reply_timeout_ms = 40"),
        ],
    );
    // A VM stall longer than 50 ms before the kill runs the motors' timeout out
    // (or, past 40 ms and four more cycles, ends the trial) for reasons that are
    // this machine's: such a run is said and run again, the kill coming half a
    // second into the torque to make one less likely.
    for attempt in 1..=8 {
        let dir = tmpdir(&format!("kill-mit-timeout{attempt}"));
        let cfg = write(&dir, "setup.toml", &setup);
        let Some((mut trial, killed, last)) = mit_trial_killed(&iface, &dir, &cfg, Duration::from_millis(500)) else {
            println!("attempt {attempt}: the trial ended before the kill (a VM stall): again");
            continue;
        };
        std::thread::sleep(Duration::from_secs(1));
        let all = trial.lines().to_vec();
        trial.stop_sim();
        let early: Vec<&String> =
            all.iter().filter(|(t, l)| *t < killed && l.contains("CAN timeout")).map(|(_, l)| l).collect();
        if !early.is_empty() {
            println!("attempt {attempt}: a CAN timeout before the kill (a VM stall over 50 ms): {early:?}; again");
            continue;
        }
        for node in [1usize, 2] {
            let says = format!("node {node}: CAN timeout after 50 ms: motor mode left, torque off");
            let (at, l) = all
                .iter()
                .find(|(t, l)| *t >= killed && l.contains(&says))
                .unwrap_or_else(|| panic!("motor {node}: no CAN timeout after the kill: {all:#?}"));
            let after = ms(at.saturating_duration_since(last[node - 1]));
            println!(
                "motor {node}: {after:.1} ms after its last command heard ({:.1} ms after the kill): {}",
                ms(at.saturating_duration_since(killed)),
                l.trim()
            );
            // The CAN timeout, and VM slack.
            assert!(after <= 50.0 + VM_SLACK_MS, "motor {node}: torque off {after:.1} ms after the last command");
        }
        return;
    }
    panic!("eight attempts disturbed by VM stalls");
}
