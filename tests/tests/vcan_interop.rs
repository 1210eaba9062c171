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
        // 2 ms command rate: about a thousand a second (the VM's timers are coarse).
        let e = &out["estimates"][n];
        let rate = e["count"].as_f64().unwrap() / e["seconds"].as_f64().unwrap();
        println!("axis {n}: {rate:.0} estimates per second");
        assert!((400.0..=1100.0).contains(&rate), "axis {n}: {rate} estimates/s");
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
