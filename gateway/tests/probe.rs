//! `gateway probe` on the command line: its help, and the clear refusals before
//! it touches a bus (the scan over vcan against `sim_drive` is a vcan test).

use std::process::Command;

fn gateway(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_gateway")).args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn help_lists_every_option() {
    let (ok, out, err) = gateway(&["probe", "--help"]);
    assert!(ok, "{err}");
    for opt in ["--iface <IFACE>", "--config <FILE>", "--json", "--timeout-ms <N>", "--listen-ms <N>"] {
        assert!(out.contains(opt), "help lacks {opt}:\n{out}");
    }
    assert!(out.contains("[default: 20]") && out.contains("[default: 1500]"), "{out}");
    assert!(out.contains("no download, no NMT"), "{out}");
    let (ok, out, _) = gateway(&["--help"]);
    assert!(ok && out.contains("probe"), "{out}");
}

#[test]
fn a_missing_interface_is_named() {
    let (ok, out, err) = gateway(&["probe", "--iface", "nosuchcan7"]);
    assert!(!ok);
    assert!(out.is_empty(), "{out}");
    assert_eq!(err.trim(), "gateway: interface nosuchcan7: no such network interface (see `ip link show`)", "{err}");
}

#[test]
fn a_network_interface_that_is_not_can_is_refused() {
    if !std::path::Path::new("/sys/class/net/lo").exists() {
        eprintln!("no loopback interface here: skipped");
        return;
    }
    let (ok, _, err) = gateway(&["probe", "--iface", "lo"]);
    assert!(!ok);
    assert!(err.contains("interface lo: not a CAN interface (link type 772, CAN is 280)"), "{err}");
}

#[test]
fn bad_options_are_refused_by_name() {
    let (ok, _, err) = gateway(&["probe"]);
    assert!(!ok && err.contains("--iface"), "{err}");
    let (ok, _, err) = gateway(&["probe", "--iface", "vcan0", "--timeout-ms", "0"]);
    assert!(!ok && err.contains("--timeout-ms"), "{err}");
}
