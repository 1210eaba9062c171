//! The emulated ODrive axes and MIT-mode motors against masters that share no code
//! with the gateway: `tests/interop/*.py`, written from the vendors' published
//! protocol descriptions only, on python-can (Debian's python3-can), a third-party
//! CAN stack. `sim_drive` runs in real time here, as it would face a lab's own
//! scripts: the ODrive axes' estimates come on their own 1 ms timers.

use serde_json::Value;
use std::process::{Child, Command, Stdio};
use system_tests::{repo_root, vcan_ifaces, workspace_bin};

/// Debian's interpreter, where python3-can is installed (`.ci/run`).
const PYTHON: &str = "/usr/bin/python3";

fn sim_drive(iface: &str, config: &str) -> Child {
    let c = Command::new(workspace_bin("sim_drive"))
        .args(["--iface", iface, "--config"])
        .arg(repo_root().join("config").join(config))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start sim_drive");
    std::thread::sleep(std::time::Duration::from_millis(300));
    c
}

fn master(script: &str, args: &[&str]) -> Value {
    let o = Command::new(PYTHON)
        .arg(repo_root().join("tests/interop").join(script))
        .args(args)
        .output()
        .expect("python3 with python3-can (installed by .ci/run)");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{script}: {}\n{text}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{script}: {e}: {text}"))
}

fn stop(c: Child) -> String {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
    let o = c.wait_with_output().expect("sim_drive ends");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn an_independent_odrive_master_drives_the_emulated_axes() {
    let iface = vcan_ifaces(1)[0].clone();
    let sim = sim_drive(&iface, "odrive-arm.toml");
    // The shipped set-up's encoder_msg_rate_ms endpoint id.
    let out = master("odrive_master.py", &[&iface, "336"]);
    let log = stop(sim);
    println!("{out}\n{log}");
    for n in ["1", "2"] {
        // Power-on: idle, no error; the written rate reads back; closed loop and idle
        // on request, as the heartbeats say.
        assert_eq!(out["heartbeats"][n], serde_json::json!({"error": 0, "state": 1}), "axis {n}");
        assert_eq!(out["read_back"][n], serde_json::json!({"endpoint": 336, "value": 1}), "axis {n}");
        assert_eq!(out["states"][n], 8, "axis {n} in closed loop");
        assert_eq!(out["states"][format!("{n}_after")], 1, "axis {n} idle again");
        // The estimates come on the axis's own 1 ms timer, whatever the master's
        // 2 ms command rate: about a thousand a second, never more than the timer
        // gives. The lower bound is only "a steady stream": in the emulated VM on
        // a loaded host both the timer and the Python master fall behind (320 a
        // second was seen at load 5), and a rate is a benchmark's figure, not a test's.
        let e = &out["estimates"][n];
        let rate = e["count"].as_f64().unwrap() / e["seconds"].as_f64().unwrap();
        println!("axis {n}: {rate:.0} estimates per second");
        assert!((200.0..=1100.0).contains(&rate), "axis {n}: {rate} estimates/s");
    }
    // 0.4 N·m on the shoulder of a planar arm at rest: it turns, positive.
    let e = &out["estimates"]["1"];
    assert!(e["last_pos"].as_f64().unwrap() > e["first_pos"].as_f64().unwrap() + 1e-3, "{e}");
    assert!(e["last_vel"].as_f64().unwrap() > 0.0, "{e}");
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn an_independent_mit_master_drives_the_emulated_motors() {
    let iface = vcan_ifaces(1)[0].clone();
    let sim = sim_drive(&iface, "mit-ak80-arm.toml");
    let out = master("mit_master.py", &[&iface]);
    let log = stop(sim);
    println!("{out}\n{log}");
    for (n, t, quantum) in [("1", 1.0, 36.0 / 4095.0), ("2", -0.5, 30.0 / 4095.0)] {
        // Every frame is answered once, to the master id, starting with the motor's id.
        assert_eq!(out["enter"][n].as_array().map(Vec::len), Some(1), "motor {n}: one reply to enter motor mode");
        let r = &out["replies"][n];
        assert_eq!((r["count"].as_u64(), r["one_each"].as_bool()), (Some(100), Some(true)), "motor {n}: {r}");
        assert_eq!(r["id"].as_u64(), n.parse::<u64>().ok(), "motor {n}");
        // CubeMars' 8 bytes: temperature (raw − 40 °C) and no error.
        assert_eq!((r["len"].as_u64(), r["temperature"].as_i64(), r["error"].as_u64()), (Some(8), Some(25), Some(0)));
        // The torque it reports is the one commanded, to the 12-bit quantum.
        let got = r["last_t"].as_f64().unwrap();
        assert!((got - t).abs() <= quantum, "motor {n}: reports {got} N·m for {t}");
        assert!(r["last_p"].as_f64() != r["first_p"].as_f64(), "motor {n}: the arm moved: {r}");
        // Exit motor mode: answered, torque off.
        let exit = &out["exit"][n][0];
        assert!(exit["t"].as_f64().unwrap().abs() <= quantum, "motor {n} after exit: {exit}");
    }
}

/// The other way round: the gateway's MIT-mode driver (`drivers::mit::Mit`, built
/// from the shipped set-up as the gateway builds it) against two motors that share
/// no code with it (`tests/interop/mit_motors.py`, from the protocol's published
/// packing, on python-can). Python in the emulated VM cannot answer within a 1 ms
/// period, so the cycles run over the bus in lockstep (`drivers::rig`: each cycle
/// waits for the motors' replies, up to 300 ms): the driver probes them, enters
/// motor mode, sends 300 cycles of torques and ends in its safe stop, each motor's
/// exit confirmed from its reply.
#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn the_mit_driver_drives_independent_motors() {
    use drivers::drive::{DriveEvent, DriveSet, Phase};
    use drivers::rig::{Clock, Limits, Rig};
    use std::io::BufRead;
    let iface = vcan_ifaces(1)[0].clone();
    let mut motors = Command::new(PYTHON)
        .arg(repo_root().join("tests/interop/mit_motors.py"))
        .arg(&iface)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 with python3-can");
    // Python takes its time to start in the VM: wait for its word.
    let mut err = std::io::BufReader::new(motors.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "mit_motors.py: {line}");

    let setup = gateway::config::Setup::load(&repo_root().join("config/mit-ak80-arm.toml")).unwrap();
    let (settings, drives) = gateway::protocols::mit_parts(&setup.protocol_inputs()).unwrap();
    let period = drivers::time::Duration::from_millis(1);
    let clock = Clock::wall();
    let mit = drivers::mit::Mit::new(&settings, &drives, period, 5, clock.now()).unwrap();
    // The MIT set-up's ranges: what the motors will unpack.
    let quantised = [1.0, -0.5].map(|t| [mit.quantise_torque(0, t), mit.quantise_torque(1, t)]);
    let mut bus = drivers::bus::socketcan::SocketCanBus::open(&iface, &[], false).unwrap();
    let limits = Limits { missing_reply_cycles: 5, ..Limits::default() };
    let mut rig = Rig::over_bus(mit, &mut bus, clock).with_limits(limits);
    let run = rig.run(300, |_, tau| tau.copy_from_slice(&[1.0, -0.5]), |_| false).expect("the bus");

    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(motors.id() as libc::pid_t, libc::SIGTERM) };
    let m = motors.wait_with_output().unwrap();
    let seen: Value = serde_json::from_str(String::from_utf8_lossy(&m.stdout).trim()).expect("the motors' summary");
    println!("{seen}\n{:?}", run.events);
    assert_eq!(run.phase, Phase::Stopped, "{:?}", run.events);
    assert_eq!((run.feedback.len(), run.missing_cycles), (300, 0), "{:?}", run.events);
    for want in
        [DriveEvent::Enabled, DriveEvent::TorqueOff { drive: 1, raw: 0 }, DriveEvent::TorqueOff { drive: 2, raw: 0 }]
    {
        assert!(run.events.contains(&want), "no {want:?} in {:?}", run.events);
    }
    // The samples are the motors' own reports: the start posture they hold.
    let last = run.feedback.last().unwrap();
    assert!((last[0].q - 60f64.to_radians()).abs() < 0.001 && (last[1].q - 100f64.to_radians()).abs() < 0.001);
    for (n, tau) in [("1", quantised[0][0]), ("2", quantised[1][1])] {
        let s = &seen[n];
        // Entered once, the driver's torques applied (kp = kd = 0: pure torque), the
        // motor's unpacking equal to the driver's own quantisation, exited, no torque after.
        assert_eq!(s["enter"], 1, "motor {n}: {s}");
        assert!(s["exit"].as_u64() >= Some(1), "motor {n}: {s}");
        assert!(s["commands"].as_u64() >= Some(300) && s["nonzero"].as_u64() >= Some(299), "motor {n}: {s}");
        assert_eq!(s["kp_kd"], serde_json::json!([0.0, 0.0]), "motor {n}: {s}");
        assert!(s["max_abs_t"].as_f64().is_some_and(|t| (t - tau.abs()).abs() < 1e-9), "motor {n}: {s} against {tau}");
        assert!(s["after_exit_t"].as_f64().is_some_and(|t| t.abs() < 0.01), "motor {n}: {s}");
    }
}
