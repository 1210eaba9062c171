//! The `sim_drive` binary's own outputs: the exported profile and the usage text.

use std::process::Command;

fn sim_drive(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim_drive")).args(args).output().expect("sim_drive runs");
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `config/drives/generic.eds` is what `--export-eds` prints: regenerate it with
/// `sim_drive --export-eds > config/drives/generic.eds` when the profile changes.
#[test]
fn the_shipped_generic_eds_is_the_export() {
    let (ok, out) = sim_drive(&["--export-eds"]);
    assert!(ok);
    let shipped = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/drives/generic.eds"))
        .expect("config/drives/generic.eds");
    assert!(out == shipped, "config/drives/generic.eds differs from `sim_drive --export-eds`");
    assert_eq!(out, drivers::device::profile::GENERIC_EDS);
    drivers::eds::Eds::parse(&out, "export").expect("the export reads as a data sheet");
}

#[test]
fn the_usage_names_every_option() {
    let (ok, out) = sim_drive(&["--help"]);
    assert!(ok);
    for opt in [
        "--iface",
        "--config",
        "--lockstep",
        "--fault",
        "--seed",
        "--truth",
        "--export-eds",
        "profile",
        "--bus-model",
        "--processing-delay-us",
        "--drift-ppm",
        "udp:",
    ] {
        assert!(out.contains(opt), "--help lacks {opt}: {out}");
    }
    for key in ["vendor_rpdo_watchdog_syncs", "vendor_rpdo_watchdog_ms", "sdo_reply_delay_ms"] {
        assert!(out.contains(key), "--help lacks [sim] {key}");
    }
    for key in ["[sim.bus]", "processing_delay_us", "drift_ppm", "mono_ns", "applied_mono_ns", "late_frames"] {
        assert!(out.contains(key), "--help lacks {key}");
    }
    let (ok, _) = sim_drive(&["--bogus"]);
    assert!(!ok);
}

/// The timing flags are checked before anything opens: a bad value names the
/// flag and its range.
#[test]
fn bad_timing_flags_are_refused_by_name() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cicese-arm.toml");
    for (flag, value, says) in [
        ("--bus-model", "maybe", "--bus-model: `maybe`: expected on, off or auto"),
        ("--processing-delay-us", "20000", "--processing-delay-us: 20000 µs: expected 0–10000"),
        ("--processing-delay-us", "-1", "--processing-delay-us: "),
        ("--drift-ppm", "9000", "--drift-ppm: 9000 ppm: expected -5000–5000"),
        ("--drift-ppm", "fast", "--drift-ppm: "),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_sim_drive"))
            .args(["--iface", "nosuchcan0", "--config", config, flag, value])
            .output()
            .expect("sim_drive runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(says), "{flag} {value}: {err}");
    }
}
