//! `gateway probe` over vcan: two emulated drives (`sim_drive`, serving the
//! EPOS4-like profile) and one node that is no drive at all (a CiA 401 I/O module
//! answered by this test) are all found; with `--config` naming the generic
//! profile, the probe names the object the drives lack (0x1006); and nothing the
//! probe sends writes an object or changes an NMT state.

use drivers::bus::socketcan::SocketCanBus;
use drivers::bus::{Bus, Incoming};
use drivers::Frame;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use system_tests::{repo_root, vcan_ifaces, workspace_bin};

/// Node 5: device type 0x00000191 (CiA 401), everything else absent; heartbeats
/// every 100 ms in operational.
fn unknown_node(iface: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut bus = SocketCanBus::open(&iface, &[], false).unwrap();
        let mut next_hb = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if Instant::now() >= next_hb {
                let _ = bus.send(&Frame::new(0x705, &[0x05]).unwrap());
                next_hb += Duration::from_millis(100);
            }
            if let Ok(Some(Incoming::Frame(f))) = bus.recv_timeout(drivers::time::Duration::from_millis(5)) {
                if f.id() == 0x605 && f.data().len() == 8 && f.data()[0] == 0x40 {
                    let (i, s) = (&f.data()[1..3], f.data()[3]);
                    let reply = if i == [0x00, 0x10] && s == 0 {
                        [0x43, 0x00, 0x10, 0x00, 0x91, 0x01, 0x00, 0x00]
                    } else {
                        [0x80, i[0], i[1], s, 0x00, 0x00, 0x02, 0x06]
                    };
                    let _ = bus.send(&Frame::new(0x585, &reply).unwrap());
                }
            }
        }
    })
}

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn probe_finds_both_drives_and_a_stranger_and_names_what_a_drive_lacks() {
    let iface = vcan_ifaces(1)[0].clone();
    let dir = std::env::temp_dir().join(format!("gw-probe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The emulated drives serve the EPOS4-like sheet (no 0x1006) ...
    let sheet = repo_root().join("config/drives/epos4-like.eds");
    let base = std::fs::read_to_string(repo_root().join("config/cicese-arm.toml")).unwrap();
    let quoted = toml::Value::String(sheet.display().to_string()).to_string();
    let epos: String = base
        .split_inclusive('\n')
        .map(|l| if l.starts_with("profile = ") { format!("profile = {quoted}\n") } else { l.to_string() })
        .collect::<String>()
        .replacen("torque_max = [200.0, 15.0]", "torque_max = [100.0, 10.0]", 1);
    let sim_cfg = dir.join("epos4.toml");
    std::fs::write(&sim_cfg, epos).unwrap();
    let mut sim = Command::new(workspace_bin("sim_drive"))
        .args(["--iface", &iface, "--config", sim_cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stranger = unknown_node(iface.clone(), stop.clone());
    let mut listener = SocketCanBus::open(&iface, &[], false).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    while let Ok(Some(_)) = listener.try_recv() {}
    // ... the config the probe is given says generic (which has 0x1006).
    let o = Command::new(workspace_bin("gateway"))
        .args(["probe", "--iface", &iface, "--json", "--config"])
        .arg(repo_root().join("config/cicese-arm.toml"))
        .output()
        .unwrap();
    let table = Command::new(workspace_bin("gateway"))
        .args(["probe", "--iface", &iface, "--config"])
        .arg(repo_root().join("config/cicese-arm.toml"))
        .output()
        .unwrap();
    // Everything the probes sent, as the listener saw it.
    let mut sent = Vec::new();
    while let Ok(Some(Incoming::Frame(f))) = listener.recv_timeout(drivers::time::Duration::from_millis(100)) {
        sent.push(f);
    }
    stop.store(true, Ordering::Relaxed);
    stranger.join().unwrap();
    unsafe { libc::kill(sim.id() as libc::pid_t, libc::SIGTERM) };
    let _ = sim.wait();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{}{}", out, String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    let nodes = report["nodes"].as_array().unwrap();
    let node = |n: u64| nodes.iter().find(|x| x["node"] == n).unwrap_or_else(|| panic!("node {n} missing: {out}"));
    for n in [1, 2] {
        let d = node(n);
        assert_eq!(d["device_type"].as_u64(), Some(0x0002_0192), "{d}");
        assert!(d["name"].as_str().is_some_and(|s| !s.is_empty()), "{d}");
        assert!(d["modes"].as_array().unwrap().iter().any(|m| m == "cst"), "{d}");
        // No master has set their heartbeat (0x1017 = 0 at power-on): state unknown.
        assert!(d["nmt_state"].is_null(), "{d}");
    }
    assert_eq!(node(5)["device_type"].as_u64(), Some(0x191), "the stranger: {}", node(5));
    assert_eq!(node(5)["nmt_state"].as_str(), Some("operational"));
    // With the config: the drives lack 0x1006, which the generic profile's set-up writes.
    for d in report["configured"].as_array().unwrap() {
        assert_eq!(d["answered"], true, "{d}");
        let absent: Vec<&str> = d["absent"].as_array().unwrap().iter().filter_map(|a| a.as_str()).collect();
        assert!(absent.iter().any(|a| a.contains("0x1006")), "{d}");
    }
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("0x1006"), "the table names the missing object:\n{text}");
    // Read-only: no SDO download request, no NMT command, from the probe.
    for f in &sent {
        assert_ne!(f.id(), 0x000, "NMT sent: {f}");
        if (0x601..=0x67F).contains(&f.id()) {
            let ccs = f.data()[0] >> 5;
            assert!((2..=4).contains(&ccs), "not an upload or abort: {f}");
        }
    }
    println!("{text}");
}
