//! The CLI refuses bad configs with one clear message each (a dozen kinds).

use std::process::Command;

fn check(text: &str) -> (bool, String) {
    let dir = std::env::temp_dir().join(format!("gw-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("c{}.toml", text.len()));
    std::fs::write(&p, text).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_gateway")).args(["check-config", p.to_str().unwrap()]).output().unwrap();
    let msg = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(msg.contains(p.to_str().unwrap()), "message names the file: {msg}");
    (o.status.success(), msg)
}

#[test]
fn a_dozen_bad_configs_each_get_a_clear_message() {
    let base = gateway::config::DEFAULT_TOML;
    let cases: [(&str, &str, &str); 14] = [
        ("m2 = 3.880", "m2 = 0.0", "arm.m2"),
        ("kv = [15.0, 40.0]", "kv = [15.0, -40.0]", "control.gains.kv[1]"),
        ("kv = [15.0, 40.0]", "kv = [15.0, 4000.0]", "unstable in discrete time"),
        ("q0_deg = [60.0, 100.0]", "q0_deg = [60.0, 0.0]", "singularity"),
        ("q0_deg = [60.0, 100.0]", "q0_deg = [200.0, 100.0]", "outside the joint limits"),
        ("substeps = 10", "substeps = 2", "plant.substeps"),
        ("node = 2 ", "node = 1 ", "used twice"),
        ("node = 2 ", "node = 200 ", "drives[1].node"),
        ("direction = 1 ", "direction = 0 ", "drives[0].direction"),
        ("rated_torque_mnm = 5000 ", "rated_torque_mnm = 0 ", "rated_torque_mnm"),
        ("heartbeat_timeout_ms = 350", "heartbeat_timeout_ms = 50", "bus.heartbeat_timeout_ms"),
        ("reply_deadline_us = 600", "reply_deadline_us = 1500", "runtime.reply_deadline_us"),
        ("radius = 0.085", "radius = 0.085\nspeed = 3", "unknown field `speed`"),
        ("counts_per_rev = 655360 ", "counts_per_rev = 65536 ", "differs from plant.counts_per_rev[1]"),
    ];
    for (from, to, want) in cases {
        assert!(base.contains(from), "the default config lacks `{from}`");
        let (ok, msg) = check(&base.replacen(from, to, 1));
        assert!(!ok, "`{to}` was accepted");
        assert!(msg.contains(want), "`{to}`: message lacks `{want}`:\n{msg}");
    }
    let (ok, msg) = check(base);
    assert!(ok, "{msg}");
}

#[test]
fn run_refuses_without_yes_and_without_config() {
    let o = Command::new(env!("CARGO_BIN_EXE_gateway")).args(["run", "--iface", "can0"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--config"));
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cicese-arm.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_gateway")).args(["run", "--config", cfg, "--iface", "can0", "--controller", "dahl"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--yes"), "{}", String::from_utf8_lossy(&o.stderr));
}
