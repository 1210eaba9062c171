//! One time axis for every channel of a trial's log, checked from the file with
//! the `mcap` crate (not the gateway's reader): every message's `log_time` is the
//! trial's start (the `clock` metadata) plus the trial time its record carries,
//! and the channels describe the same moments.

use std::collections::BTreeMap;
use std::path::Path;

/// The first and last `log_time` of each channel, ns after the trial's start,
/// and the period.
#[derive(Debug, Default)]
pub struct Axis {
    /// Topic → (first, last, count), ns relative to trial time 0.
    pub spans: BTreeMap<String, (i64, i64, u64)>,
    /// The trial's start, ns since the Unix epoch.
    pub start_unix_ns: u64,
    /// The control period, s.
    pub period: f64,
}

impl Axis {
    /// The span of `topic`, s: (first, last).
    pub fn span_s(&self, topic: &str) -> Option<(f64, f64)> {
        self.spans.get(topic).map(|&(a, b, _)| (a as f64 * 1e-9, b as f64 * 1e-9))
    }
}

fn ns_of_stamp(v: &serde_json::Value) -> Option<u64> {
    Some(v.get("sec")?.as_u64()? * 1_000_000_000 + v.get("nsec")?.as_u64()?)
}

/// Check the log at `path` and give its channels' spans. Errors name the
/// message that breaks the rule.
pub fn check(path: &Path) -> Result<Axis, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let summary = mcap::Summary::read(&bytes).map_err(|e| e.to_string())?.ok_or("no summary")?;
    let mut axis = Axis::default();
    let mut clock = None;
    let mut trial = None;
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, idx).map_err(|e| e.to_string())?;
        match m.name.as_str() {
            "clock" => clock = Some(m.metadata),
            "trial" => trial = Some(m.metadata),
            _ => {}
        }
    }
    let clock = clock.ok_or("no `clock` metadata")?;
    let start: u64 = clock.get("start_unix_ns").and_then(|v| v.parse().ok()).ok_or("clock: no start_unix_ns")?;
    // 2020-01-01T00:00:00Z: a start before it is not a real epoch time.
    if start < 1_577_836_800_000_000_000 {
        return Err(format!("start_unix_ns {start} is not an epoch time of this century"));
    }
    if !clock.get("start_time_utc").is_some_and(|u| u.ends_with('Z') && u.len() == 30) {
        return Err(format!("start_time_utc {:?} is not RFC 3339 UTC with ns", clock.get("start_time_utc")));
    }
    axis.start_unix_ns = start;
    axis.period = trial.and_then(|t| t.get("period").and_then(|p| p.parse().ok())).ok_or("trial: no period")?;
    let mut control_t = Vec::new();
    let mut timing_t = std::collections::HashSet::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| e.to_string())? {
        let m = m.map_err(|e| e.to_string())?;
        let topic = m.channel.topic.clone();
        let rel = m.log_time as i64 - start as i64;
        let e = axis.spans.entry(topic.clone()).or_insert((rel, rel, 0));
        e.0 = e.0.min(rel);
        e.1 = e.1.max(rel);
        e.2 += 1;
        let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| format!("{topic}: {e}"))?;
        let stamped = match topic.as_str() {
            "/tf" => v["transforms"].as_array().and_then(|a| a.first()).and_then(|x| ns_of_stamp(&x["timestamp"])),
            "/scene" => v["entities"].as_array().and_then(|a| a.first()).and_then(|x| ns_of_stamp(&x["timestamp"])),
            _ => {
                let t = v["t"].as_f64().ok_or_else(|| format!("{topic}: a message without t"))?;
                Some((start as i128 + (t * 1e9).round() as i128) as u64)
            }
        };
        match stamped {
            Some(ns) if ns == m.log_time => {}
            other => {
                return Err(format!(
                    "{topic} message {}: log_time {} but its own time says {other:?}",
                    m.sequence, m.log_time
                ))
            }
        }
        match topic.as_str() {
            "/control" => control_t.push(v["t"].as_f64().unwrap_or_default().to_bits()),
            "/timing" => {
                timing_t.insert(v["t"].as_f64().unwrap_or_default().to_bits());
            }
            _ => {}
        }
    }
    // Each control cycle's /timing record carries the same trial time.
    if let Some(t) = control_t.iter().find(|t| !timing_t.contains(t)) {
        return Err(format!("/control at t = {} s has no /timing record at that time", f64::from_bits(*t)));
    }
    Ok(axis)
}

/// The rules every trial's log keeps, whatever its pacing: the cycles begin at
/// trial time 0 (the boot's frames before it), `/control` and `/tf` start together,
/// and `/timing`, `/can` and `/events` end together, within two periods.
pub fn assert_one_axis(log: &Path, what: &str) -> Axis {
    let axis = check(log).unwrap_or_else(|e| panic!("{what}: {e}"));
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
    if let Some(truth) = axis.span_s("/truth") {
        // The emulator's cycles are the gateway's: each begins at the plant when
        // its SYNC (or command) has crossed the link and the modelled wire. They
        // start with the first cycle, and cover the last control cycle; in the
        // stop they may end earlier than /timing (MIT mode's exit frames are no
        // round of commands to the motors), never later.
        assert!(
            (truth.0 - timing.0).abs() <= two,
            "{what}: /truth's first stamp {} s, /timing's {} s",
            truth.0,
            timing.0
        );
        assert!(
            truth.1 >= control.1 - two && truth.1 <= timing.1 + two,
            "{what}: /truth's last stamp {} s, the last /control {} s, /timing's last {} s",
            truth.1,
            control.1,
            timing.1
        );
    }
    axis
}
