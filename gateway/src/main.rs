//! `gateway`: trials against the emulator, runs on real drives, config checks.

use gateway::config::{Setup, DEFAULT_TOML};
use gateway::control::InnerLoop;
use gateway::metrics::improvement_percent;
use gateway::run::{run_trial, watch_signals, Drives, TrialResult, TrialSpec};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

const USAGE: &str = "\
usage:
  gateway trial [--config FILE] [--controller dahl|viscous|both] [--seconds S] [--out DIR] [--iface IFACE] [--realtime]
      The paper's experiment against the emulated drives: in this process by default
      (no CAN needed), or over SocketCAN against a `sim_drive --lockstep` child with
      --iface. Writes DIR/dahl.mcap and DIR/viscous.mcap (default DIR: trials/) and
      prints the contouring-error table from the logged /control records.
      --realtime paces the loop at 1 kHz on the wall clock with the [runtime]
      settings, as on hardware (a rehearsal: /timing shows this machine's latencies).
  gateway run --config FILE --iface IFACE [--controller dahl|viscous] [--seconds S] [--out DIR] --yes
      Real drives: real-time 1 kHz pacing, SCHED_FIFO/mlockall when permitted.
      Refuses an invalid config; enables nothing without --yes.
  gateway check-config FILE
      Validate a config and list every problem.
  gateway report FILE.mcap [FILE2.mcap ...] [--out DIR] [--steady-from S]
      Review trial logs (truncated ones too): summary.md, summary.json and the
      figures (PNG and SVG) in DIR (default: report/ beside the first log); with
      two or more logs, a comparison against the first.
  gateway identify FILE.mcap [--skip S]
      Fit each joint's Dahl friction (fv, fc, σ0) from a logged trial, with
      uncertainties, and print a [control.friction] snippet for the config.
";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("trial") => trial(&args[1..], false),
        Some("run") => trial(&args[1..], true),
        Some("check-config") => check_config(&args[1..]),
        Some("report") => report(&args[1..]),
        Some("identify") => identify(&args[1..]),
        Some("-h" | "--help" | "help") => {
            print!("{USAGE}");
            Ok(())
        }
        _ => Err(format!("expected a command\n{USAGE}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gateway: {}", e.trim_end());
            ExitCode::FAILURE
        }
    }
}

struct Args {
    config: Option<PathBuf>,
    inner: Vec<InnerLoop>,
    seconds: Option<f64>,
    out: PathBuf,
    iface: Option<String>,
    yes: bool,
    realtime: bool,
}

fn parse(args: &[String]) -> Result<Args, String> {
    let mut out = Args {
        config: None,
        inner: vec![InnerLoop::Dahl, InnerLoop::Viscous],
        seconds: None,
        out: PathBuf::from("trials"),
        iface: None,
        yes: false,
        realtime: false,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--config" => out.config = Some(PathBuf::from(value()?)),
            "--controller" => {
                out.inner = match value()?.as_str() {
                    "dahl" => vec![InnerLoop::Dahl],
                    "viscous" => vec![InnerLoop::Viscous],
                    "both" => vec![InnerLoop::Dahl, InnerLoop::Viscous],
                    other => return Err(format!("--controller: expected dahl, viscous or both, got `{other}`")),
                }
            }
            "--seconds" => {
                let v = value()?;
                let s: f64 = v.parse().map_err(|_| format!("--seconds: not a number: `{v}`"))?;
                if !(s.is_finite() && s > 0.0) {
                    return Err(format!("--seconds: must be positive, got {s}"));
                }
                out.seconds = Some(s);
            }
            "--out" => out.out = PathBuf::from(value()?),
            "--iface" => out.iface = Some(value()?),
            "--yes" => out.yes = true,
            "--realtime" => out.realtime = true,
            other => return Err(format!("unknown option `{other}`\n{USAGE}")),
        }
    }
    Ok(out)
}

/// A progress bar on stderr: redrawn in place on a terminal, a line per quarter
/// otherwise (CI logs).
fn progress_bar(label: &str, done: u64, total: u64, last: &mut Option<u64>) {
    // SAFETY: isatty only inspects the descriptor.
    let tty = unsafe { libc::isatty(2) } == 1;
    let pct = (done * 100).checked_div(total).map_or(100, |p| p.min(100));
    let due = match *last {
        None => true,
        Some(l) if tty => pct != l,
        Some(l) => pct >= l + 25 || (pct == 100 && l != 100),
    };
    if due {
        *last = Some(pct);
        let n = (pct / 5) as usize;
        eprint!("\r  {label:<8} [{}{}] {pct:>3}%", "#".repeat(n), ".".repeat(20 - n));
        if pct == 100 || !tty {
            eprintln!();
        }
        let _ = std::io::stderr().flush();
    }
}

fn identify(args: &[String]) -> Result<(), String> {
    let (mut file, mut skip) = (None, 0.5);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--skip" => {
                let v = it.next().ok_or("--skip needs a time in s")?;
                skip = v.parse().map_err(|_| format!("--skip: not a number: `{v}`"))?;
            }
            o if o.starts_with("--") => return Err(format!("unknown option `{o}`\n{USAGE}")),
            f => file = Some(PathBuf::from(f)),
        }
    }
    let file = file.ok_or_else(|| format!("identify: give a log file\n{USAGE}"))?;
    let log = gateway::log::read_log_with(&file, false)?;
    let name = file.display().to_string();
    if !log.complete {
        eprintln!("gateway: note: {name}: truncated log, fitting the {} records recovered", log.control.len());
    }
    let (setup, notes) =
        gateway::report::logged_setup(&log, &name).map_err(|e| format!("{e}: the arm model is unknown"))?;
    for n in notes {
        eprintln!("gateway: note: {n}");
    }
    let id = gateway::identify::identify(&log.control, &setup.arm, setup.period, skip)
        .map_err(|e| format!("{name}: {e}"))?;
    for (j, f) in id.joints.iter().enumerate() {
        println!(
            "joint {}: fv {:.3} ± {:.3} N·m·s/rad, fc {:.3} ± {:.3} N·m, σ0 {:.1} N·m/rad ({:.1}–{:.1}); residual {:.3} of {:.3} N·m RMS",
            j + 1,
            f.fv.0,
            f.fv.1,
            f.fc.0,
            f.fc.1,
            f.sigma0.0,
            f.sigma0.1,
            f.sigma0.2,
            f.residual_rms,
            f.friction_rms
        );
    }
    println!("\n{}", gateway::identify::config_snippet(&id, &name));
    Ok(())
}

fn report(args: &[String]) -> Result<(), String> {
    let (mut logs, mut out, mut from) = (Vec::new(), None, None);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => out = Some(PathBuf::from(it.next().ok_or("--out needs a directory")?)),
            "--steady-from" => {
                let v = it.next().ok_or("--steady-from needs a time in s")?;
                let s: f64 = v.parse().map_err(|_| format!("--steady-from: not a number: `{v}`"))?;
                if !(s.is_finite() && s >= 0.0) {
                    return Err(format!("--steady-from: must be ≥ 0, got {s}"));
                }
                from = Some(s);
            }
            o if o.starts_with("--") => return Err(format!("unknown option `{o}`\n{USAGE}")),
            f => logs.push(PathBuf::from(f)),
        }
    }
    if logs.is_empty() {
        return Err(format!("report: give at least one log file\n{USAGE}"));
    }
    let out = out.unwrap_or_else(|| logs[0].parent().unwrap_or(std::path::Path::new(".")).join("report"));
    let r = gateway::report::report(&logs, &out, from)?;
    for n in &r.notes {
        eprintln!("gateway: note: {n}");
    }
    print!("{}", r.markdown);
    println!("wrote {} files to {}", r.files.len(), out.display());
    Ok(())
}

fn trial(args: &[String], hardware: bool) -> Result<(), String> {
    let a = parse(args)?;
    let (setup, text) = match &a.config {
        Some(p) => {
            let s = Setup::load(p).map_err(|e| e.to_string())?;
            (s, std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?)
        }
        None if hardware => return Err("run: --config FILE is required for real drives".into()),
        None => (Setup::embedded_default(), DEFAULT_TOML.to_string()),
    };
    let drives = match (&a.iface, hardware) {
        (None, false) => Drives::InProcess,
        (Some(i), false) => Drives::EmulatorOn(i.clone()),
        (Some(i), true) => Drives::Hardware(i.clone()),
        (None, true) => return Err("run: --iface IFACE is required (e.g. can0)".into()),
    };
    if hardware {
        if a.inner.len() != 1 {
            return Err("run: choose one --controller (dahl or viscous) for real drives".into());
        }
        if !a.yes {
            return Err(format!(
                "run: this enables the drives on {} and moves the arm. The config is valid. \
                 Clear the workspace and repeat with --yes.",
                a.iface.as_deref().unwrap_or("?")
            ));
        }
    }
    let seconds = a.seconds.unwrap_or(setup.trial.seconds);
    let stop = Arc::new(AtomicBool::new(false));
    watch_signals(stop.clone());
    let realtime = hardware || a.realtime;
    let pacing = if realtime { "real time" } else { "lockstep" };
    let where_ = match &drives {
        Drives::InProcess => format!("emulated drives in this process ({pacing})"),
        Drives::EmulatorOn(i) => format!("sim_drive --lockstep on {i} ({pacing})"),
        Drives::Hardware(i) => format!("drives on {i}, real time"),
    };
    println!("{}: {seconds} s at {} Hz, {where_}", setup.name, 1.0 / setup.period);
    let mut results: Vec<(InnerLoop, TrialResult)> = Vec::new();
    for inner in &a.inner {
        let spec = TrialSpec {
            setup: setup.clone(),
            setup_toml: text.clone(),
            inner: *inner,
            seconds,
            log_path: a.out.join(format!("{}.mcap", inner.name())),
            drives: drives.clone(),
            realtime,
        };
        let total = (seconds / setup.period).round() as u64;
        let mut last = None;
        let r = run_trial(&spec, stop.clone(), |k| progress_bar(inner.name(), k, total, &mut last))?;
        for w in &r.warnings {
            eprintln!("gateway: warning: {w}");
        }
        if let Some(e) = &r.emulator {
            println!("  {} sim_drive: {e}", inner.name());
        }
        if r.outcome.reason != gateway::log::StopReason::Completed {
            println!(
                "  {} safe stop after {} control cycles: {} (drives {})",
                inner.name(),
                r.outcome.control_cycles,
                r.outcome.reason,
                if r.outcome.stopped_cleanly { "at no torque" } else { "did not confirm the stop" }
            );
        }
        results.push((*inner, r));
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
    }
    print_table(&results, seconds);
    let failed: Vec<String> = results
        .iter()
        .filter(|(_, r)| r.outcome.reason != gateway::log::StopReason::Completed)
        .map(|(i, r)| {
            let detail = r.outcome.master_error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default();
            format!("{} trial: safe stop: {}{detail}; log {}", i.name(), r.outcome.reason, r.log_path.display())
        })
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(failed.join("\n"))
    }
}

fn print_table(results: &[(InnerLoop, TrialResult)], seconds: f64) {
    println!();
    println!("steady state (t ≥ {:.1} s, from the logged /control records)", seconds / 2.0);
    println!(
        "  {:<9} {:>12} {:>10} {:>12}   {:<8} {:>8} {:>9}  log",
        "loop", "peak |e_c|", "RMS e_c", "paper peak", "end", "records", "wall"
    );
    for (inner, r) in results {
        let paper = match inner {
            InnerLoop::Dahl => "0.86 mm",
            InnerLoop::Viscous => "2.40 mm",
        };
        let (peak, rms) = r.contouring.map_or(("-".into(), "-".into()), |c| {
            (format!("{:.3} mm", c.peak * 1e3), format!("{:.3} mm", c.rms * 1e3))
        });
        let end = if r.outcome.reason == gateway::log::StopReason::Completed { "complete" } else { "stopped" };
        println!(
            "  {:<9} {:>12} {:>10} {:>12}   {:<8} {:>8} {:>7.2} s  {} ({} kB)",
            inner.name(),
            peak,
            rms,
            paper,
            end,
            r.records,
            r.wall,
            r.log_path.display(),
            r.log_stats.bytes / 1024
        );
    }
    let peak = |k: InnerLoop| results.iter().find(|r| r.0 == k).and_then(|r| r.1.contouring).map(|c| c.peak);
    let rms = |k: InnerLoop| results.iter().find(|r| r.0 == k).and_then(|r| r.1.contouring).map(|c| c.rms);
    if let (Some(v), Some(d)) = (peak(InnerLoop::Viscous), peak(InnerLoop::Dahl)) {
        let rms_imp = match (rms(InnerLoop::Viscous), rms(InnerLoop::Dahl)) {
            (Some(a), Some(b)) => format!("{:.1} %", improvement_percent(a, b)),
            _ => "-".into(),
        };
        println!("  {:<9} {:>10.1} % {:>10} {:>12}", "better", improvement_percent(v, d), rms_imp, "64.16 %");
    }
}

fn check_config(args: &[String]) -> Result<(), String> {
    let [file] = args else { return Err(format!("check-config takes one FILE\n{USAGE}")) };
    let setup = Setup::load(std::path::Path::new(file)).map_err(|e| e.to_string())?;
    let (a, crit) = setup.stability_margin();
    println!("{file}: ok ({})", setup.name);
    println!("  inner-loop ratio T·(λmax(M⁻¹Kv) + Λ) = {a:.3} (stable below {crit:.3})");
    for (i, d) in setup.drives.iter().enumerate() {
        println!(
            "  joint {}: node {}, {} counts/rev, 1 ‰ = {:.4} N·m, limit ±{} N·m",
            i + 1,
            d.node,
            d.counts_per_rev,
            d.rated_torque_mnm as f64 * 1e-6,
            setup.limits.torque_max[i]
        );
    }
    Ok(())
}
