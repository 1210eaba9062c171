//! `gateway`: run trials, check configs.

use gateway::config::Setup;
use gateway::control::InnerLoop;
use gateway::metrics::{contouring, improvement_percent};
use gateway::trial::run_in_process;
use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "\
usage:
  gateway trial [--config FILE] [--controller dahl|viscous|both] [--seconds S]
      Run the paper's experiment against the emulated arm in this process and
      print the contouring-error table (default: the embedded cicese-arm.toml,
      both inner loops, the config's trial length).
  gateway check-config FILE
      Validate a config and list every problem.
";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("trial") => trial(&args[1..]),
        Some("check-config") => check_config(&args[1..]),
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

/// Options of `gateway trial`.
struct TrialArgs {
    config: Option<PathBuf>,
    inner: Vec<InnerLoop>,
    seconds: Option<f64>,
}

fn parse_trial(args: &[String]) -> Result<TrialArgs, String> {
    let mut out = TrialArgs { config: None, inner: vec![InnerLoop::Dahl, InnerLoop::Viscous], seconds: None };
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
            other => return Err(format!("trial: unknown option `{other}`\n{USAGE}")),
        }
    }
    Ok(out)
}

fn load(config: Option<&PathBuf>) -> Result<Setup, String> {
    match config {
        Some(p) => Setup::load(p).map_err(|e| e.to_string()),
        None => Ok(Setup::embedded_default()),
    }
}

fn trial(args: &[String]) -> Result<(), String> {
    let a = parse_trial(args)?;
    let setup = load(a.config.as_ref())?;
    let seconds = a.seconds.unwrap_or(setup.trial.seconds);
    println!("{}: {seconds} s at {} Hz, in-process emulated drives", setup.name, 1.0 / setup.period);
    let mut rows = Vec::new();
    for inner in &a.inner {
        let started = std::time::Instant::now();
        let out = run_in_process(&setup, &setup.plant, *inner, seconds);
        let wall = started.elapsed().as_secs_f64();
        if let Some(e) = out.stopped {
            return Err(format!("{} trial stopped at cycle {}: {e}", inner.name(), out.records.len()));
        }
        let s = contouring(&out.records, seconds / 2.0).ok_or("trial produced no steady-state records")?;
        rows.push((*inner, s.peak, s.rms, wall));
    }
    println!();
    println!("steady state (t ≥ {:.1} s)   peak |e_c|    RMS e_c    paper peak   wall", seconds / 2.0);
    for (inner, peak, rms, wall) in &rows {
        let paper = match inner {
            InnerLoop::Dahl => "0.86 mm",
            InnerLoop::Viscous => "2.40 mm",
        };
        println!(
            "  {:<24} {:>8.3} mm  {:>7.3} mm   {:>9}  {:>5.2} s",
            inner.name(),
            peak * 1e3,
            rms * 1e3,
            paper,
            wall
        );
    }
    let peak_of = |k: InnerLoop| rows.iter().find(|r| r.0 == k).map(|r| r.1);
    if let (Some(v), Some(d)) = (peak_of(InnerLoop::Viscous), peak_of(InnerLoop::Dahl)) {
        println!("  improvement (peak)       {:>8.1} %                  64.16 %", improvement_percent(v, d));
    }
    Ok(())
}

fn check_config(args: &[String]) -> Result<(), String> {
    let [file] = args else {
        return Err(format!("check-config takes one FILE\n{USAGE}"));
    };
    let setup = Setup::load(std::path::Path::new(file)).map_err(|e| e.to_string())?;
    let (a, crit) = setup.stability_margin();
    println!("{file}: ok ({})", setup.name);
    println!("  inner-loop ratio T·(λmax(M⁻¹Kv) + Λ) = {a:.3} (stable below {crit:.3})");
    Ok(())
}
