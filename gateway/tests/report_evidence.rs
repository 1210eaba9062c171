//! `gateway report`'s timing evidence and true contouring error against values
//! worked out here by hand, on synthetic logs written through the MCAP sink:
//! a HIL-like log (with `/truth`), a lockstep-like one (without), and one from
//! before the timing fields (all zero).

use gateway::config::{Setup, DEFAULT_TOML};
use gateway::control::{ContourConfig, FieldLoopRecord};
use gateway::log::{LogItem, LoggedControl, Sink, TimingRecord, TruthRecord};
use gateway::report::report;
use gateway::sinks::mcap::McapSink;
use gateway::trial_clock::TrialStart;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The control period of the embedded config, s.
const T: f64 = 1e-3;
/// Cycles in each synthetic log.
const N: u64 = 4000;
/// The steady-state window asked for, s.
const FROM: f64 = 2.0;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gw-report-evidence-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The embedded set-up, parsed once.
fn setup() -> &'static Setup {
    static SETUP: OnceLock<Setup> = OnceLock::new();
    SETUP.get_or_init(|| Setup::parse(DEFAULT_TOML, "embedded").unwrap())
}

/// The embedded config's circle: centre and radius.
fn circle() -> ([f64; 2], f64) {
    match &setup().contour {
        ContourConfig::Circle(c) => (c.center, c.radius),
        other => panic!("the embedded contour is a circle, not {}", other.kind()),
    }
}

/// The tip of the embedded arm (l1 = l2 = 0.45 m, q1 from the downward vertical),
/// written out here rather than taken from the `arm` crate.
fn tip(q: [f64; 2]) -> [f64; 2] {
    let (l1, l2) = (0.45, 0.45);
    [l1 * q[0].sin() + l2 * (q[0] + q[1]).sin(), -l1 * q[0].cos() - l2 * (q[0] + q[1]).cos()]
}

/// Signed distance of `y` to the circle, positive inside.
fn e_c(y: [f64; 2]) -> f64 {
    let (c, r) = circle();
    r - (y[0] - c[0]).hypot(y[1] - c[1])
}

/// Cycle k's measured record: the tip going round the circle at 0.65 m/s,
/// 0.5 mm off it in and out; q from the arm's inverse kinematics (elbow as the
/// embedded start, q2 > 0).
fn control(k: u64) -> LoggedControl {
    let (c, r) = circle();
    let t = k as f64 * T + 10e-6;
    let a = 0.65 / r * t;
    let rr = r + 0.5e-3 * (7.0 * t).sin();
    let y = [c[0] + rr * a.cos(), c[1] + rr * a.sin()];
    let q = arm::inverse(&setup().arm, &arm::Vec2::new(y[0], y[1]), 1.0).unwrap();
    let q = [q[0], q[1]];
    let y = tip(q);
    LoggedControl { cycle: k, t, q, y, e_c: e_c(y), ..Default::default() }
}

/// Cycle k's `/timing`: wake 10 µs into the period, work 400–490 µs (cycle
/// 2000's 1200 µs, its commands out after the next period began), feedback
/// 100–199 µs (none in every 400th cycle), sample ages 10–19 µs (joint 1) and
/// 2.5 µs (joint 2, none in the first 10 cycles); counters that rise at known
/// cycles.
fn timing(k: u64) -> TimingRecord {
    TimingRecord {
        cycle: k,
        t: k as f64 * T + 10e-6,
        work_us: if k == 2000 { 1200.0 } else { 400.0 + 10.0 * (k % 10) as f64 },
        feedback_us: if k % 400 == 399 { 0.0 } else { 100.0 + (k % 100) as f64 },
        sample_age_us: [10.0 + (k % 10) as f64, if k < 10 { 0.0 } else { 2.5 }],
        missing: u8::from([100, 200, 300, 1000, 2000, 3000].contains(&k)),
        overruns: if k < 1000 {
            0
        } else if k < 2500 {
            1
        } else {
            3
        },
        late_replies: k / 400,
        datagrams_lost: if k >= 3000 { 2 } else { 0 },
        datagrams_rejected: u64::from(k >= 3500),
        frames_sent: 3 * (k + 1),
        ..Default::default()
    }
}

/// The plant's cycle k: it begins 50 µs into the period (the SYNC's end of
/// frame), except cycle 3000's, 850 µs in (a SYNC held up on the wire); each
/// joint's torque takes effect then (CiA 402); its joint angles are the measured
/// ones turned by `offset`.
fn truth(k: u64, offset: [f64; 2]) -> TruthRecord {
    let t = k as f64 * T + if k == 3000 { 850e-6 } else { 50e-6 };
    let q = control(k).q;
    TruthRecord {
        t,
        sync: k + 1,
        plant_t: k as f64 * T,
        q: [q[0] + offset[0], q[1] + offset[1]],
        applied_t: [Some(t); 2],
        late_frames: k / 1000,
        bus_load_percent: 40.0 + k as f64 * 1e-3,
        ..Default::default()
    }
}

/// Write a log of `N` cycles through the MCAP sink, with the embedded config as
/// its verified metadata; `truth`: the plant's records, if any.
fn write_log(path: &Path, timing: impl Fn(u64) -> TimingRecord, truth: Option<[f64; 2]>) {
    let mut meta = BTreeMap::new();
    meta.insert("config".to_string(), DEFAULT_TOML.to_string());
    meta.insert("controller".to_string(), "dahl".to_string());
    let mut sink: McapSink<FieldLoopRecord> = McapSink::create(path, &meta, None).unwrap();
    let start = TrialStart { unix_ns: 1_790_000_000_000_000_000, monotonic_ns: 5_000_000_000, wall_clock: true };
    sink.write(&LogItem::Start(start)).unwrap();
    for k in 0..N {
        sink.write(&LogItem::Control(control(k))).unwrap();
        sink.write(&LogItem::Timing(timing(k))).unwrap();
    }
    if let Some(offset) = truth {
        for k in 0..N {
            sink.write(&LogItem::Truth(self::truth(k, offset))).unwrap();
        }
    }
    Box::new(sink).finish().unwrap();
}

fn json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn close(a: &serde_json::Value, b: f64, tol: f64) -> bool {
    a.as_f64().is_some_and(|a| (a - b).abs() <= tol)
}

#[test]
fn timing_evidence_equals_the_hand_computed() {
    let d = dir("timing");
    let log = d.join("hil.mcap");
    write_log(&log, timing, Some([0.0, 0.0]));
    report(std::slice::from_ref(&log), &d.join("rep"), Some(FROM)).unwrap();
    let j = json(&d.join("rep"));
    let e = &j["trials"][0]["timing_evidence"];
    assert_eq!(e["cycles"], 4000);
    // Feedback: 100..199 µs, 40 cycles each, less the 10 cycles without a sample
    // (all at 199): 3990 samples. Nearest rank: the median is the 1995th, in the
    // 50th value (ranks 1961..2000: 149 µs); p99 the ceil(3950.1) = 3951st, in the
    // 99th (3921..3960: 198 µs); the largest 199 µs.
    let f = &e["feedback_us"];
    assert_eq!(
        (f["n"].as_u64(), f["median"].as_f64(), f["p99"].as_f64(), f["max"].as_f64()),
        (Some(3990), Some(149.0), Some(198.0), Some(199.0))
    );
    // Joint 1's age: 10..19 µs, 400 cycles each: the 2000th is 14, the 3960th 19.
    let a = &e["sample_age_us"];
    assert_eq!(
        (a[0]["n"].as_u64(), a[0]["median"].as_f64(), a[0]["p99"].as_f64(), a[0]["max"].as_f64()),
        (Some(4000), Some(14.0), Some(19.0), Some(19.0))
    );
    // Joint 2's: 2.5 µs in the 3990 cycles with a sample.
    assert_eq!((a[1]["n"].as_u64(), a[1]["median"].as_f64(), a[1]["max"].as_f64()), (Some(3990), Some(2.5), Some(2.5)));
    // Per 10 000 of 4000 cycles: × 2.5.
    assert_eq!(e["deadline_misses"], serde_json::json!({ "total": 3, "per_10k_cycles": 7.5 }));
    assert_eq!(e["late_replies"], serde_json::json!({ "total": 9, "per_10k_cycles": 22.5 }));
    assert_eq!(e["missing_sample_cycles"], serde_json::json!({ "total": 6, "per_10k_cycles": 15.0 }));
    assert_eq!(e["datagrams"], serde_json::json!({ "lost": 2, "rejected": 1 }));

    // Sent → applied. Commands go out at k ms + 10 µs + 400 + 10·(k mod 10) µs;
    // the plant's cycle k applies at k ms + 50 µs, after cycle k − 1's commands
    // and before cycle k's: 640 − 10·((k − 1) mod 10) µs for k = 1..3999 (cycle 0
    // has no command before it), on both joints. Two exceptions: cycle 2000's
    // commands left at 2001.21 ms, after cycle 2001 began, whose newest command
    // is then cycle 1999's: 2001.05 − 1999.50 ms = 1550 µs; and cycle 3000 began
    // late (850 µs in), after its own commands: 3000.85 − 3000.41 ms = 440 µs.
    // Of the 7998: 440 µs twice, 550 µs 796 times, 560 … 630 µs 800 times each,
    // 640 µs 798 times, 1550 µs twice. The 3999th is among the 600s (ranks
    // 3999..4798), the ceil(7918.02) = 7919th among the 640s (7199..7996).
    let tr = &j["trials"][0]["truth"];
    let p = &tr["applied_delay_us"];
    assert_eq!(p["n"].as_u64(), Some(7998));
    // The times are sums of ms and µs: equal to the µs to rounding.
    for (k, want) in [("median", 600.0), ("p99", 640.0), ("max", 1550.0)] {
        assert!(close(&p[k], want, 1e-6), "{k}: {} vs {want}", p[k]);
    }
    // The modelled wire: its last record's.
    assert_eq!(tr["late_frames"].as_u64(), Some(3));
    assert!(close(&tr["bus_load_percent"], 40.0 + 3999.0 * 1e-3, 1e-12), "{}", tr["bus_load_percent"]);
    assert_eq!(tr["records"], 4000);
    // The window: 2.0 s to one period past the last /control record, cycles 2000..3999.
    assert_eq!(tr["window_records"], 2000);
    let md = std::fs::read_to_string(d.join("rep/summary.md")).unwrap();
    for line in [
        "median 149.0, p99 198.0, max 199.0 (3990 cycles with a sample)",
        "deadline misses 3 (7.50 per 10 000 cycles)",
        "late replies 9 (22.50 per 10 000 cycles)",
        "cycles with a sample missing 6 (15.00 per 10 000 cycles)",
        "UDP datagrams: 2 lost, 1 rejected",
        "median 600.0, p99 640.0, max 1550.0 (7998 applications)",
        "load 44.0 %, 3 frames late",
    ] {
        assert!(md.contains(line), "{line} not in:\n{md}");
    }
}

#[test]
fn true_contouring_error_of_the_measured_arm_is_the_measured_one() {
    let d = dir("same");
    let log = d.join("hil.mcap");
    write_log(&log, timing, Some([0.0, 0.0]));
    let r = report(std::slice::from_ref(&log), &d.join("rep"), Some(FROM)).unwrap();
    let t = &r.trials[0];
    let tr = t.truth.unwrap();
    // Recomputed here from the records written.
    let win: Vec<f64> = (0..N).map(control).filter(|c| c.t >= FROM).map(|c| c.e_c).collect();
    let peak = win.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    let rms = (win.iter().map(|e| e * e).sum::<f64>() / win.len() as f64).sqrt();
    assert!(peak > 4e-4, "the measured error is not trivial: {peak}");
    assert!((t.peak_ec.unwrap() - peak).abs() < 1e-12 && (t.rms_ec.unwrap() - rms).abs() < 1e-12);
    assert!((tr.peak_ec.unwrap() - peak).abs() < 1e-12, "{:?} vs {peak}", tr.peak_ec);
    assert!((tr.rms_ec.unwrap() - rms).abs() < 1e-12, "{:?} vs {rms}", tr.rms_ec);
}

#[test]
fn a_shoulder_offset_turns_the_tip_about_the_base() {
    // Joint 1 turned by δ turns the tip about the base (the origin) by δ, at the
    // same distance: ‖y'‖ = ‖y‖, and by the law of cosines
    // ‖y' − c‖² = ‖y‖² + ‖c‖² − 2‖y‖‖c‖ cos(φ + δ − φ_c), φ = atan2(y), φ_c = atan2(c).
    let delta = 0.004;
    let d = dir("offset");
    let log = d.join("hil.mcap");
    write_log(&log, timing, Some([delta, 0.0]));
    let r = report(std::slice::from_ref(&log), &d.join("rep"), Some(FROM)).unwrap();
    let tr = r.trials[0].truth.unwrap();
    let (c, radius) = circle();
    let truth_e: Vec<f64> = (0..N)
        .filter(|k| truth(*k, [delta, 0.0]).t >= FROM)
        .map(|k| {
            let y = control(k).y;
            let (ny, nc) = (y[0].hypot(y[1]), c[0].hypot(c[1]));
            let gap = y[1].atan2(y[0]) + delta - c[1].atan2(c[0]);
            radius - (ny * ny + nc * nc - 2.0 * ny * nc * gap.cos()).sqrt()
        })
        .collect();
    assert_eq!(truth_e.len(), 2000);
    let peak = truth_e.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    let rms = (truth_e.iter().map(|e| e * e).sum::<f64>() / truth_e.len() as f64).sqrt();
    // δ·‖y‖ ≈ 1 mm of arc: the true error is far from the measured.
    assert!(peak > 1e-3 && (peak - r.trials[0].peak_ec.unwrap()).abs() > 5e-4, "{peak}");
    assert!((tr.peak_ec.unwrap() - peak).abs() < 1e-10, "{:?} vs {peak}", tr.peak_ec);
    assert!((tr.rms_ec.unwrap() - rms).abs() < 1e-10, "{:?} vs {rms}", tr.rms_ec);
    assert!(r.markdown.contains(&format!("peak |e_c| {:.3} mm (measured", peak * 1e3)), "{}", r.markdown);
}

/// The text of `name`.svg in `out`, and whether its PNG was written.
fn figure(r: &gateway::report::Report, out: &Path, name: &str) -> Option<String> {
    let (png, svg) = (out.join(format!("{name}.png")), out.join(format!("{name}.svg")));
    let written = r.files.contains(&png) && r.files.contains(&svg) && png.exists() && svg.exists();
    written.then(|| std::fs::read_to_string(svg).unwrap())
}

#[test]
fn figures_where_they_apply() {
    let d = dir("figures");
    let (hil, lockstep, old) = (d.join("hil.mcap"), d.join("lockstep.mcap"), d.join("old.mcap"));
    write_log(&hil, timing, Some([0.0, 0.0]));
    write_log(&lockstep, timing, None);
    // A log from before the timing evidence: its fields read as zero.
    write_log(&old, |k| TimingRecord { cycle: k, t: k as f64 * T, work_us: 5.0, ..Default::default() }, None);

    let out = d.join("hil");
    let r = report(std::slice::from_ref(&hil), &out, Some(FROM)).unwrap();
    let timing_svg = figure(&r, &out, "timing").expect("timing figure");
    for panel in ["feedback [µs]", "sample age [µs]", "torque sent → applied [µs]"] {
        assert!(timing_svg.contains(panel), "{panel} panel missing from the HIL log's timing figure");
    }
    let truth_svg = figure(&r, &out, "truth_error").expect("truth_error figure for a log with /truth");
    assert!(truth_svg.contains("dahl measured") && truth_svg.contains("dahl true"));

    let out = d.join("lockstep");
    let r = report(std::slice::from_ref(&lockstep), &out, Some(FROM)).unwrap();
    assert!(figure(&r, &out, "truth_error").is_none() && !out.join("truth_error.png").exists());
    let timing_svg = figure(&r, &out, "timing").expect("timing figure");
    assert!(timing_svg.contains("feedback [µs]") && timing_svg.contains("sample age [µs]"));
    assert!(!timing_svg.contains("sent → applied"), "no truth, no sent → applied panel");
    assert!(r.trials[0].truth.is_none());
    assert!(!r.markdown.contains("/truth"), "{}", r.markdown);

    let out = d.join("old");
    let r = report(std::slice::from_ref(&old), &out, Some(FROM)).unwrap();
    let timing_svg = figure(&r, &out, "timing").expect("timing figure of an old log");
    assert!(timing_svg.contains("wake-up latency") && !timing_svg.contains("feedback [µs]"));
    assert!(figure(&r, &out, "truth_error").is_none());
    let e = &r.trials[0].timing_evidence;
    assert_eq!(
        (e.cycles, e.feedback_us.n, e.sample_age_us[0].n, e.late_replies.total, e.datagrams),
        (N, 0, 0, 0, None)
    );
    assert!(r.markdown.contains("none (cycles with a sample: 0)"), "{}", r.markdown);
}
