//! `bench_hil`: lockstep against HIL, side by side in one run, each protocol, the
//! paper's two loops: the steady-state tip error (measured by the encoders and,
//! in HIL, true from the emulator's truth), the cycle's latency (SYNC or commands
//! out → the last sample in, p50 / p99 / max), deadline misses, late replies,
//! missing samples and the modelled wire's late frames per 10 000 cycles.
//!
//!   bench_hil [--seconds S] [--rounds R]
//!
//! Rounds interleave lockstep and HIL trials of every protocol, so a noisy
//! neighbour spreads over both; each figure is the median over the rounds.

use gateway::log::read_log;
use gateway::report::review;
use std::path::{Path, PathBuf};
use std::process::Command;
use system_tests::{repo_root, workspace_bin};

const SETUPS: [(&str, &str); 3] =
    [("CiA 402", "cicese-arm.toml"), ("ODrive", "odrive-arm.toml"), ("MIT", "mit-ak80-arm.toml")];

/// What one trial's log gave.
#[derive(Debug, Clone, Default)]
struct Row {
    completed: bool,
    peak_mm: f64,
    rms_mm: f64,
    true_peak_mm: Option<f64>,
    true_rms_mm: Option<f64>,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    misses_10k: f64,
    late_10k: f64,
    missing_10k: f64,
    wire_late_10k: Option<f64>,
    applied_p50_us: Option<f64>,
}

fn trial(cfg: &str, hil: bool, seconds: f64, out: &Path) -> Result<Vec<(String, Row)>, String> {
    let _ = std::fs::remove_dir_all(out);
    let mut cmd = Command::new(workspace_bin("gateway"));
    cmd.args(["trial", "--config"]).arg(repo_root().join("config").join(cfg));
    cmd.args(["--seconds", &seconds.to_string(), "--out"]).arg(out);
    if hil {
        cmd.arg("--hil");
    }
    cmd.args(system_tests::HIL_SLACK);
    // After the slack's own budget, so that this one holds: a bench rides stalls out.
    cmd.args(["--set", &format!("runtime.stall_budget_periods={}", system_tests::BENCH_STALL_BUDGET)]);
    let o = cmd.output().map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for name in ["dahl", "viscous"] {
        let path = out.join(format!("{name}.mcap"));
        let log = read_log(&path).map_err(|e| format!("{cfg} {name}: {e}\n{}", String::from_utf8_lossy(&o.stderr)))?;
        let r = review(&log, &path.display().to_string(), None).summary;
        let ev = &r.timing_evidence;
        let per = |x: f64| if ev.cycles > 0 { x * 1e4 / ev.cycles as f64 } else { 0.0 };
        let truth = r.truth.as_ref();
        rows.push((
            name.to_string(),
            Row {
                completed: log.stop_reason() == Some(gateway::log::StopReason::Completed),
                peak_mm: r.peak_ec.unwrap_or(f64::NAN) * 1e3,
                rms_mm: r.rms_ec.unwrap_or(f64::NAN) * 1e3,
                true_peak_mm: truth.and_then(|t| t.peak_ec).map(|x| x * 1e3),
                true_rms_mm: truth.and_then(|t| t.rms_ec).map(|x| x * 1e3),
                p50_us: ev.feedback_us.median,
                p99_us: ev.feedback_us.p99,
                max_us: ev.feedback_us.max,
                misses_10k: ev.deadline_misses.per_10k_cycles,
                late_10k: ev.late_replies.per_10k_cycles,
                missing_10k: ev.missing_sample_cycles.per_10k_cycles,
                wire_late_10k: truth.map(|t| per(t.late_frames as f64)),
                applied_p50_us: truth.map(|t| t.applied_delay_us.median),
            },
        ));
    }
    Ok(rows)
}

/// The median of the finite values ([`gateway::metrics::median`]).
fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    gateway::metrics::median(&v)
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: &str, d: f64| {
        args.iter().position(|a| a == k).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(d)
    };
    let (seconds, rounds) = (arg("--seconds", 10.0), arg("--rounds", 3.0) as usize);
    let dir: PathBuf = std::env::temp_dir().join(format!("bench-hil-{}", std::process::id()));
    // (protocol, mode, loop) → rows over the rounds.
    let mut all: std::collections::BTreeMap<(usize, bool, String), Vec<Row>> = Default::default();
    for round in 0..rounds {
        for (k, (_, cfg)) in SETUPS.iter().enumerate() {
            for hil in [false, true] {
                let out = dir.join(format!("{round}-{k}-{hil}"));
                for (name, row) in trial(cfg, hil, seconds, &out)? {
                    all.entry((k, hil, name)).or_default().push(row);
                }
            }
        }
        eprintln!("bench_hil: round {} of {rounds} done", round + 1);
    }
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    println!(
        "lockstep vs HIL ({seconds} s trials, median of {rounds} rounds, {cpus} CPUs; HIL: sim_drive on its own clock, \
         bus model at the set-up's bit rate, UDP link on loopback; host slack {})\n",
        system_tests::HIL_SLACK.join(" ")
    );
    println!(
        "| protocol | loop | mode | completed | peak / RMS e_c measured | peak / RMS e_c true | latency p50 / p99 / max | \
         sent→applied p50 | deadline misses | late replies | missing samples | wire late frames |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for ((k, hil, name), rows) in &all {
        let m = |f: fn(&Row) -> f64| median(rows.iter().map(f).collect());
        let mo = |f: fn(&Row) -> Option<f64>| {
            let v: Vec<f64> = rows.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| median(v))
        };
        let done = rows.iter().filter(|r| r.completed).count();
        let truth = match (mo(|r| r.true_peak_mm), mo(|r| r.true_rms_mm)) {
            (Some(p), Some(r)) => format!("{p:.3} / {r:.3} mm"),
            _ => "–".into(),
        };
        println!(
            "| {} | {name} | {} | {done}/{} | {:.3} / {:.3} mm | {truth} | {:.0} / {:.0} / {:.0} µs | {} | {:.1} | {:.1} | {:.1} | {} |",
            SETUPS[*k].0,
            if *hil { "HIL" } else { "lockstep" },
            rows.len(),
            m(|r| r.peak_mm),
            m(|r| r.rms_mm),
            m(|r| r.p50_us),
            m(|r| r.p99_us),
            m(|r| r.max_us),
            mo(|r| r.applied_p50_us).map_or("–".into(), |x| format!("{x:.0} µs")),
            m(|r| r.misses_10k),
            m(|r| r.late_10k),
            m(|r| r.missing_10k),
            mo(|r| r.wire_late_10k).map_or("–".into(), |x| format!("{x:.1}")),
        );
    }
    println!("\n(misses, late replies, missing samples and late frames: per 10 000 cycles)");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
