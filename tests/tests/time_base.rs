//! One time base for every channel: in lockstep, in real time and in HIL, each
//! message's `log_time` is the trial's start plus its record's trial time, and the
//! channels' first and last stamps agree (read with the `mcap` crate).

use std::path::PathBuf;
use system_tests::time_axis::assert_one_axis;
use system_tests::{gateway, text};

/// This test's folder `name` (see [`system_tests::tmpdir`]).
fn tmpdir(name: &str) -> PathBuf {
    system_tests::tmpdir(&format!("time-{name}"))
}

#[test]
fn lockstep_and_real_time_logs_share_one_time_axis() {
    let mut lockstep = None;
    for (how, extra) in [("lockstep", None), ("realtime", Some("--realtime"))] {
        let d = tmpdir(how);
        let mut args = vec!["trial", "--controller", "dahl", "--seconds", "1", "--out", d.to_str().unwrap()];
        if let Some(x) = extra {
            println!("host slack: {}", system_tests::REALTIME_SLACK.join(" "));
            args.push(x);
            args.extend(system_tests::REALTIME_SLACK);
        }
        let o = gateway(&args);
        assert!(o.status.success(), "{how}: {}", text(&o));
        let axis = assert_one_axis(&d.join("dahl.mcap"), how);
        let (first, last) = axis.span_s("/control").unwrap();
        let count = axis.spans["/control"].2;
        assert_eq!(count, 1000, "{how}: 1000 control records");
        match lockstep {
            // 1000 records a period apart: exactly so in lockstep.
            None => {
                assert!((last - first - 0.999).abs() < 1e-6, "{how}: {first} … {last}");
                lockstep = Some((first, last));
            }
            // On the wall clock each cycle wakes at or after its deadline (a missed
            // period is skipped, never caught up), so neither end is earlier than
            // lockstep's; the span itself may be shorter by the first wake's lateness.
            Some((l_first, l_last)) => {
                assert!(first >= l_first - 1e-9, "{how}: the first record {first} s before its deadline {l_first} s");
                assert!(last >= l_last - 1e-9, "{how}: the last record {last} s before its deadline {l_last} s");
            }
        }
    }
}
