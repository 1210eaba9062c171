//! Sweep throughput: trials per second on 1 and on 2 worker threads (the speed-up),
//! and the cost per trial of keeping each trial's MCAP log against writing only its
//! result row. Medians of interleaved rounds.
//!
//!     cargo run --release -p system-tests --bin bench_sweep [-- SAMPLES ROUNDS]
//!
//! The trials are those of `config/sweeps/friction-error.toml` (the paper's 10 s
//! experiment, both inner loops per trial), its first SAMPLES indices (default 16).
//! Without `--keep-logs` the records go to a sink that keeps the metrics' fields in
//! memory; with it, to the MCAP file, read back for the metrics. The load average is
//! printed beside the figures: on a shared machine the 2-job rate is what was left.

use gateway::sweep::spec::SweepSpec;
use gateway::sweep::{run, RunOptions};
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn median(v: Vec<f64>) -> f64 {
    gateway::metrics::median(&v)
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let samples = args.first().copied().unwrap_or(16) as u64;
    let rounds = args.get(1).copied().unwrap_or(3);
    let spec_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sweeps/friction-error.toml");
    let mut spec = SweepSpec::load(&spec_path).unwrap_or_else(|e| panic!("{e}"));
    spec.samples = samples;
    let dir = std::env::temp_dir().join(format!("bench-sweep-{}", std::process::id()));
    let stop = AtomicBool::new(false);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "{samples} trials of {} (10 s each, {} loops per trial), {rounds} rounds, {cores} cores here",
        spec_path.file_name().unwrap_or_default().to_string_lossy(),
        spec.controllers.len()
    );
    // (jobs, keep logs)
    let cases = [(1, false), (2, false), (1, true), (2, true)];
    let load =
        || std::fs::read_to_string("/proc/loadavg").unwrap_or_default().split(' ').next().unwrap_or("?").to_string();
    let load_before = load();
    let mut walls: Vec<Vec<f64>> = vec![Vec::new(); cases.len()];
    let mut bytes = 0u64;
    for _ in 0..rounds {
        for (c, &(jobs, keep_logs)) in cases.iter().enumerate() {
            let _ = std::fs::remove_dir_all(&dir);
            let o = RunOptions { out: dir.clone(), only: None, shard: None, jobs, keep_logs, progress: false };
            let s = run(&spec, &o, &stop).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s.rows.len() as u64, samples);
            walls[c].push(s.wall);
            if keep_logs {
                bytes = s.log_bytes;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let rate = |c: usize| samples as f64 / median(walls[c].clone());
    let per = |c: usize| median(walls[c].clone()) / samples as f64 * 1e3;
    println!("load average {load_before} before, {} after", load());
    println!("| what | median |");
    println!("|---|---|");
    println!("| trials/s, 1 job, result row only | {:.2} ({:.0} ms per trial) |", rate(0), per(0));
    println!("| trials/s, 2 jobs, result row only | {:.2} ({:.0} ms per trial) |", rate(1), per(1));
    println!("| speed-up, 2 jobs / 1 | {:.2} |", rate(1) / rate(0));
    println!("| trials/s, 1 job, keeping the logs | {:.2} ({:.0} ms per trial) |", rate(2), per(2));
    println!("| trials/s, 2 jobs, keeping the logs | {:.2} ({:.0} ms per trial) |", rate(3), per(3));
    println!(
        "| keeping the logs / row only, 1 job | {:.2}× the time ({:+.0} ms per trial) |",
        per(2) / per(0),
        per(2) - per(0)
    );
    println!("| log bytes kept per trial | {:.1} MB |", bytes as f64 / samples as f64 / 1e6);
}
