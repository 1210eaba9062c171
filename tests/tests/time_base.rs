//! One time base for every channel: in lockstep, in real time and in HIL, each
//! message's `log_time` is the trial's start plus its record's trial time, and the
//! channels' first and last stamps agree (read with the `mcap` crate).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use system_tests::time_axis::{self, Axis};
use system_tests::workspace_bin;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gw-time-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn gateway(args: &[&str]) -> Output {
    Command::new(workspace_bin("gateway")).args(args).output().expect("run gateway")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The rules every trial's log keeps, whatever its pacing: the cycles begin at
/// trial time 0 (the boot's frames before it), `/control` and `/tf` start together,
/// and `/timing`, `/can` and `/events` end together, within two periods.
pub fn assert_one_axis(log: &Path, what: &str) -> Axis {
    let axis = time_axis::check(log).unwrap_or_else(|e| panic!("{what}: {e}"));
    let two = 2.0 * axis.period + 1e-9;
    let span = |topic: &str| axis.span_s(topic).unwrap_or_else(|| panic!("{what}: no {topic} in {:?}", axis.spans));
    let (control, tf, timing, can, events) =
        (span("/control"), span("/tf"), span("/timing"), span("/can"), span("/events"));
    println!("{what}: spans (s) {:?}", axis.spans.keys().map(|k| (k.as_str(), span(k))).collect::<Vec<_>>());
    assert!(can.0 <= 0.0, "{what}: the boot's frames come before trial time 0: {can:?}");
    assert!(timing.0 > 0.0 && timing.0 <= two + 0.002, "{what}: the first cycle is at about one period: {timing:?}");
    assert!((control.0 - tf.0).abs() <= two, "{what}: /control and /tf start together: {control:?} {tf:?}");
    assert!(control.0 >= timing.0, "{what}: control begins after the first cycle: {control:?} {timing:?}");
    for (name, s) in [("/can", can), ("/events", events)] {
        assert!((s.1 - timing.1).abs() <= two, "{what}: {name} ends with /timing: {s:?} {timing:?}");
    }
    assert!(timing.1 >= control.1, "{what}: the stop's cycles come after the last control record");
    axis
}

#[test]
fn lockstep_and_real_time_logs_share_one_time_axis() {
    for (how, extra) in [("lockstep", None), ("realtime", Some("--realtime"))] {
        let d = tmpdir(how);
        let mut args = vec!["trial", "--controller", "dahl", "--seconds", "1", "--out", d.to_str().unwrap()];
        args.extend(extra);
        let o = gateway(&args);
        assert!(o.status.success(), "{how}: {}", text(&o));
        let axis = assert_one_axis(&d.join("dahl.mcap"), how);
        // 1000 control records, a period apart: exactly so in lockstep; on the wall
        // clock at least so (a missed period is skipped, never caught up).
        let (first, last) = axis.span_s("/control").unwrap();
        match extra {
            None => assert!((last - first - 0.999).abs() < 1e-6, "{how}: {first} … {last}"),
            Some(_) => assert!(last - first >= 0.999 - 1e-6, "{how}: {first} … {last}"),
        }
    }
}
