//! Emulated drive seconds per wall second: the lockstep emulator driven by the
//! CiA 402 master through the drivers' rig, in-process and (when run through
//! tests/with-vcan) over vcan.
//!
//!     cargo run --release -p system-tests --bin bench_emulator [-- CYCLES REPEATS]
//!     tests/with-vcan -- target/release/bench_emulator

use std::time::Instant;
use system_tests::rig::{emulator_config, hold_posture, run_master, setup, Drives};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let cycles = args.first().map_or(5000, |&c| c as u64);
    let repeats = args.get(1).copied().unwrap_or(5);
    let s = setup();
    let mut kinds = vec![("in-process (memory bus, 2 threads)", None)];
    if let Some(i) = std::env::var("CAN_IFACES").ok().and_then(|l| l.split(',').next().map(str::to_string)) {
        if !i.is_empty() {
            kinds.push(("over vcan (sim_drive process, lockstep)", Some(i)));
        }
    }
    let period = s.setup.period;
    println!("{cycles} cycles of {} ms per run, {repeats} runs each", period * 1e3);
    for (name, iface) in kinds {
        let mut rates = Vec::new();
        for _ in 0..repeats {
            let drives = match &iface {
                None => Drives::in_process(emulator_config(&s, &[])),
                Some(i) => Drives::vcan(i, &[]),
            };
            let mut bus = drives.endpoint();
            let t = Instant::now();
            let run = run_master(&s.setup, bus.as_mut(), cycles, hold_posture(&s.setup), |_| false);
            let wall = t.elapsed().as_secs_f64();
            drives.finish();
            // Set-up time is included; it is a small part of a few thousand cycles.
            rates.push(run.feedback.len() as f64 * period / wall);
        }
        rates.sort_by(f64::total_cmp);
        println!(
            "{name:<42} median {:>7.1} simulated s per wall s (min {:.1}, max {:.1})",
            gateway::metrics::quantile(&rates, 0.5),
            rates[0],
            rates[rates.len() - 1]
        );
    }
}
