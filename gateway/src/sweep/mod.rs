//! Sweeps: many trials of one experiment over model error, friction, gains,
//! contours and noise, for the distribution of the contouring error rather than one
//! number.
//!
//! A spec ([`spec`]) names a base set-up and axes (grids and random draws of any
//! field by its dotted path) and a sweep seed; trial `i` is one generated set-up,
//! checked by the same validation as a hand-written one ([`EmulatedSetup::parse`]),
//! and run with each of the spec's controllers (by default the paper's two inner
//! loops, so that the Dahl loop's improvement over viscous-only is a metric of the
//! trial). A refused set-up is listed in its row with the reason and not run.
//!
//! Trials run in this process on `--jobs` threads that take indices from a shared
//! counter; rows are sorted by index before they are written ([`results`]), so the
//! result file does not depend on the jobs. `--shard K/N` runs the indices with
//! `i mod N = K` into its own file and `gateway sweep merge DIR` joins the shards:
//! the merged file is byte for byte the unsharded one, which is what lets any batch
//! system (a Slurm job array, a Kubernetes Indexed Job; `deploy/`) run a sweep.

pub mod draw;
pub mod results;
pub mod spec;
pub mod trial;

use crate::emulated::EmulatedSetup;
use results::Row;
use spec::SweepSpec;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// `gateway sweep`: run a sweep, or merge its shards.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep spec (base set-up, axes, seed; see config/sweeps/).
    #[arg(value_name = "SPEC.toml", required = true)]
    pub spec: Option<PathBuf>,
    /// Directory for results.csv (or the shard's file), the report and the logs.
    #[arg(long, value_name = "DIR", required = true)]
    pub out: Option<PathBuf>,
    /// Run trial INDEX alone (the same numbers as in the whole sweep).
    #[arg(long, value_name = "INDEX", conflicts_with = "shard")]
    pub only: Option<u64>,
    /// Run only the trials with index mod N = K, into results-shard-K-of-N.csv.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<(u64, u64)>,
    /// Trials at once (default: every core).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: Option<u64>,
    /// Keep every trial's MCAP log in DIR/logs (about 5 MB per loop and trial).
    #[arg(long)]
    pub keep_logs: bool,
}

/// `gateway sweep merge DIR`.
#[derive(clap::Subcommand, Debug)]
pub enum SweepCommand {
    /// Join DIR's shard files into results.csv and write the report.
    Merge {
        /// The sweep's output directory, with results-shard-K-of-N.csv files.
        dir: PathBuf,
    },
    /// Write the report again from DIR's results.csv (after a merge by hand, or an
    /// edit of the figures).
    Report {
        /// The sweep's output directory, with results.csv and sweep.json.
        dir: PathBuf,
    },
}

/// `K/N` with K < N.
fn parse_shard(s: &str) -> Result<(u64, u64), String> {
    let (k, n) = s.split_once('/').ok_or_else(|| format!("`{s}`: expected K/N, e.g. 0/4"))?;
    let (k, n) = (k.trim().parse::<u64>(), n.trim().parse::<u64>());
    match (k, n) {
        (Ok(k), Ok(n)) if n > 0 && k < n => Ok((k, n)),
        _ => Err(format!("`{s}`: expected K/N with 0 ≤ K < N")),
    }
}

pub use review::sweep_files::{read_manifest, Manifest, MANIFEST};

/// What a sweep run did.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Rows written.
    pub rows: Vec<Row>,
    /// The file they went to.
    pub file: PathBuf,
    /// Refused trials, with the reasons.
    pub refused: Vec<(u64, String)>,
    /// Wall time, s.
    pub wall: f64,
    /// Log bytes written (all loops).
    pub log_bytes: u64,
}

/// The options of a run, past the command line.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output directory.
    pub out: PathBuf,
    /// One trial only.
    pub only: Option<u64>,
    /// (K, N).
    pub shard: Option<(u64, u64)>,
    /// Worker threads.
    pub jobs: usize,
    /// Keep the MCAP logs.
    pub keep_logs: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
}

/// The command.
pub fn main(a: SweepArgs) -> Result<(), String> {
    match a.command {
        Some(SweepCommand::Merge { dir }) => return merge(&dir),
        Some(SweepCommand::Report { dir }) => {
            let r = crate::report::sweep::report(&dir)?;
            println!("wrote the report: {}", r.display());
            return Ok(());
        }
        None => {}
    }
    let (Some(spec_path), Some(out)) = (a.spec, a.out) else {
        return Err("sweep: SPEC.toml and --out DIR are needed".into());
    };
    let spec = SweepSpec::load(&spec_path)?;
    let jobs =
        a.jobs.map(|j| j as usize).unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let stop = Arc::new(AtomicBool::new(false));
    crate::run::watch_signals(stop.clone());
    let opts =
        RunOptions { out: out.clone(), only: a.only, shard: a.shard, jobs, keep_logs: a.keep_logs, progress: true };
    let s = run(&spec, &opts, &stop)?;
    for (i, why) in &s.refused {
        eprintln!("gateway: trial {i} refused: {why}");
    }
    let ran = s.rows.len() - s.refused.len();
    println!(
        "{}: {} trials ({} refused) in {:.1} s, {:.2} trials/s on {} jobs; wrote {}",
        spec.path.display(),
        s.rows.len(),
        s.refused.len(),
        s.wall,
        ran as f64 / s.wall.max(1e-9),
        jobs,
        s.file.display()
    );
    if opts.only.is_some() {
        let header = results::header(&spec);
        print!("{}", results::line(&header));
        for r in &s.rows {
            print!("{}", results::line(&r.cells));
        }
    } else if opts.shard.is_none() {
        let r = crate::report::sweep::report(&out)?;
        println!("wrote the report: {}", r.display());
    }
    Ok(())
}

/// `gateway sweep merge DIR`: join the shards, then the report.
fn merge(dir: &Path) -> Result<(), String> {
    let manifest = read_manifest(dir)?;
    let m = results::merge(dir, Some(manifest.trials))?;
    println!("merged {} shards, {} rows into {}", m.shards, m.rows, dir.join(results::RESULTS).display());
    let r = crate::report::sweep::report(dir)?;
    println!("wrote the report: {}", r.display());
    Ok(())
}

/// Run the trials of `spec` that `opts` selects on `opts.jobs` threads and write
/// their rows. `stop` (a signal) ends the sweep: no new trial starts, the running
/// ones end in their safe stop, and no result file is written.
pub fn run(spec: &SweepSpec, opts: &RunOptions, stop: &AtomicBool) -> Result<Summary, String> {
    let total = spec.trials().unwrap_or(0);
    let indices: Vec<u64> = match (opts.only, opts.shard) {
        (Some(i), _) if i >= total => {
            return Err(format!(
                "--only {i}: {} has {total} trials (0–{})",
                spec.path.display(),
                total.saturating_sub(1)
            ))
        }
        (Some(i), _) => vec![i],
        (None, Some((k, n))) => (k..total).step_by(n as usize).collect(),
        (None, None) => (0..total).collect(),
    };
    std::fs::create_dir_all(&opts.out).map_err(|e| format!("{}: {e}", opts.out.display()))?;
    let manifest = Manifest {
        spec: spec.path.display().to_string(),
        trials: total,
        axes: spec.axes.iter().flat_map(|a| a.columns()).collect(),
        controllers: spec.controllers.iter().map(|c| c.name().to_string()).collect(),
    };
    let mpath = opts.out.join(MANIFEST);
    let mtext = serde_json::to_string_pretty(&manifest).map_err(|e| e.to_string())? + "\n";
    std::fs::write(&mpath, mtext).map_err(|e| format!("{}: {e}", mpath.display()))?;

    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let rows: Mutex<Vec<(Row, Option<String>, u64)>> = Mutex::new(Vec::with_capacity(indices.len()));
    let failure: Mutex<Option<String>> = Mutex::new(None);
    let jobs = opts.jobs.clamp(1, indices.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                if stop.load(Ordering::Relaxed) || failure.lock().map_or(true, |f| f.is_some()) {
                    return;
                }
                let Some(&index) = indices.get(next.fetch_add(1, Ordering::Relaxed)) else { return };
                match run_one(spec, index, opts, stop) {
                    Ok(r) => {
                        if let Ok(mut rows) = rows.lock() {
                            rows.push(r);
                        }
                    }
                    Err(e) => {
                        if let Ok(mut f) = failure.lock() {
                            f.get_or_insert(e);
                        }
                        return;
                    }
                }
                done.fetch_add(1, Ordering::Relaxed);
            });
        }
        if opts.progress {
            let mut bar = Progress::new(indices.len());
            while done.load(Ordering::Relaxed) < indices.len()
                && !stop.load(Ordering::Relaxed)
                && failure.lock().is_ok_and(|f| f.is_none())
            {
                bar.show(done.load(Ordering::Relaxed), started.elapsed().as_secs_f64());
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
            bar.show(done.load(Ordering::Relaxed), started.elapsed().as_secs_f64());
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    if stop.load(Ordering::Relaxed) {
        return Err(format!(
            "interrupted after {} of {} trials; no result file written",
            done.load(Ordering::Relaxed),
            indices.len()
        ));
    }
    let collected = rows.into_inner().map_err(|_| "a sweep worker panicked".to_string())?;
    let mut refused: Vec<(u64, String)> =
        collected.iter().filter_map(|(r, why, _)| why.clone().map(|w| (r.index, w))).collect();
    refused.sort();
    let log_bytes = collected.iter().map(|r| r.2).sum();
    let mut rows: Vec<Row> = collected.into_iter().map(|r| r.0).collect();
    let file = match opts.shard {
        Some((k, n)) => results::shard_file(&opts.out, k, n),
        None => opts.out.join(results::RESULTS),
    };
    results::write(&file, &results::header(spec), &mut rows)?;
    if !opts.keep_logs {
        // Only the (now empty) directory the logs passed through.
        let _ = std::fs::remove_dir(opts.out.join("logs"));
    }
    Ok(Summary { rows, file, refused, wall: started.elapsed().as_secs_f64(), log_bytes })
}

/// One trial: its set-up generated and checked, then each controller on it. An
/// `Err` is a failure of the machinery (a file that cannot be written), which ends
/// the sweep; a refused set-up is a row.
fn run_one(
    spec: &SweepSpec,
    index: u64,
    opts: &RunOptions,
    stop: &AtomicBool,
) -> Result<(Row, Option<String>, u64), String> {
    let values = spec.trial(index)?;
    let origin = spec.base_origin.clone();
    let outcome = match EmulatedSetup::parse(&values.text, &origin) {
        Err(e) => Err(e.problems.iter().map(|p| format!("{}: {}", p.field, p.message)).collect::<Vec<_>>().join("; ")),
        Ok(setup) => {
            let mut loops = Vec::new();
            for kind in &spec.controllers {
                let path = trial::log_path(&opts.out, index, *kind);
                loops.push(trial::run_loop(&setup, &values.text, *kind, &path, opts.keep_logs, stop)?);
            }
            Ok(loops)
        }
    };
    let bytes = outcome.as_ref().map_or(0, |l| l.iter().map(|m| m.log_bytes).sum());
    let row = results::row(spec, &values, &outcome);
    Ok((row, outcome.err(), bytes))
}

/// The progress bar: redrawn in place on a terminal, a line per tenth otherwise.
struct Progress {
    total: usize,
    tty: bool,
    last: Option<usize>,
}

impl Progress {
    fn new(total: usize) -> Progress {
        // SAFETY: isatty only inspects the descriptor.
        let tty = unsafe { libc::isatty(2) } == 1;
        Progress { total, tty, last: None }
    }

    fn show(&mut self, done: usize, elapsed: f64) {
        let pct = (done * 100).checked_div(self.total).unwrap_or(100).min(100);
        let due = match self.last {
            None => true,
            Some(l) if self.tty => done != l,
            Some(l) => {
                pct >= (l * 100).checked_div(self.total).unwrap_or(100) + 10 || (done == self.total && l != done)
            }
        };
        if !due {
            return;
        }
        self.last = Some(done);
        let eta = if done == 0 {
            "–".to_string()
        } else {
            let left = elapsed / done as f64 * (self.total - done) as f64;
            format!("{}:{:02}", (left / 60.0) as u64, (left % 60.0) as u64)
        };
        let n = pct / 5;
        eprint!(
            "\r  sweep [{}{}] {done}/{} {pct:>3}%  {:.1} trials/s  left {eta}   ",
            "#".repeat(n),
            ".".repeat(20 - n),
            self.total,
            done as f64 / elapsed.max(1e-9)
        );
        if done == self.total || !self.tty {
            eprintln!();
        }
        let _ = std::io::stderr().flush();
    }
}
