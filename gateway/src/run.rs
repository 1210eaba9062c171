//! Running trials: the loop thread, the logger, the emulator (in-process or a
//! `sim_drive` child on SocketCAN), signals, and the closing figures.

use crate::config::Setup;
use crate::control::InnerLoop;
use crate::log::{read_log_with, LogStats, Logger, StopReason};
use crate::metrics::{contouring, ContouringSummary};
use crate::session::{Outcome, Pacing, Session};
use drivers::bus::socketcan::{check_interface, SocketCanBus};
use drivers::bus::Bus;
use sim_drive::direct::DirectBus;
use sim_drive::{EmulatorConfig, Pacing as SimPacing};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where the drives are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Drives {
    /// The emulator in this process (no CAN needed).
    InProcess,
    /// A `sim_drive --lockstep` child on this SocketCAN interface.
    EmulatorOn(String),
    /// Real drives on this interface (real-time pacing).
    Hardware(String),
}

/// One trial to run.
#[derive(Debug, Clone)]
pub struct TrialSpec {
    /// The set-up.
    pub setup: Setup,
    /// The set-up as TOML (logged as metadata, handed to `sim_drive`).
    pub setup_toml: String,
    /// Inner loop.
    pub inner: InnerLoop,
    /// Control time, s.
    pub seconds: f64,
    /// The log file to write.
    pub log_path: PathBuf,
    /// Where the drives are.
    pub drives: Drives,
    /// Pace emulated drives on the wall clock at the real period (with the runtime
    /// settings), as on hardware, instead of lockstep: a rehearsal of the real-time
    /// loop without hardware, whose `/timing` shows this machine's latencies.
    pub realtime: bool,
}

/// What a trial produced.
#[derive(Debug, Clone)]
pub struct TrialResult {
    /// The log file.
    pub log_path: PathBuf,
    /// How the loop ended.
    pub outcome: Outcome,
    /// What the logger wrote.
    pub log_stats: LogStats,
    /// Steady-state contouring figures from the logged `/control` records.
    pub contouring: Option<ContouringSummary>,
    /// Control records read back from the log.
    pub records: usize,
    /// Wall time, s.
    pub wall: f64,
    /// Warnings (real-time settings not applied, …).
    pub warnings: Vec<String>,
    /// The emulator's summary line, when there was one.
    pub emulator: Option<String>,
}

/// The emulator config a set-up describes, in lockstep.
pub fn emulator_config(setup: &Setup) -> EmulatorConfig {
    EmulatorConfig {
        arm: setup.arm,
        plant: setup.plant,
        drives: [setup.drives[0], setup.drives[1]],
        period: setup.period,
        pacing: SimPacing::Lockstep,
        rpdo_timeout_syncs: setup.sim.rpdo_timeout_syncs,
        rpdo_timeout_ms: setup.sim.rpdo_timeout_ms,
        faults: setup.faults.clone(),
        seed: setup.sim.seed,
    }
}

fn metadata(spec: &TrialSpec) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("config".into(), spec.setup_toml.clone());
    m.insert("controller".into(), spec.inner.name().into());
    m.insert("seconds".into(), spec.seconds.to_string());
    m.insert("period".into(), spec.setup.period.to_string());
    m.insert("bitrate".into(), spec.setup.bus.bitrate.to_string());
    m.insert("drives".into(), format!("{:?}", spec.drives));
    m.insert("gateway_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("mcap_crate".into(), "0.26".into());
    m
}

/// `sim_drive` next to this executable, or on PATH.
pub fn sim_drive_binary() -> PathBuf {
    if let Ok(exe) = std::env::current_exe() {
        for dir in [exe.parent(), exe.parent().and_then(|d| d.parent())].into_iter().flatten() {
            let p = dir.join("sim_drive");
            if p.exists() {
                return p;
            }
        }
    }
    PathBuf::from("sim_drive")
}

fn start_emulator(iface: &str, setup_toml: &str, log_path: &Path) -> Result<(Child, PathBuf), String> {
    let cfg = log_path.with_extension("sim.toml");
    std::fs::write(&cfg, setup_toml).map_err(|e| format!("{}: {e}", cfg.display()))?;
    let bin = sim_drive_binary();
    let child = Command::new(&bin)
        .args(["--iface", iface, "--lockstep", "--config"])
        .arg(&cfg)
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", bin.display()))?;
    // The emulated drives send boot-up on start; the master resets them anyway.
    std::thread::sleep(Duration::from_millis(200));
    Ok((child, cfg))
}

fn stop_child(mut child: Child) -> String {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait_with_output().map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string()).unwrap_or_default()
}

fn loop_thread<B: Bus + Send + 'static>(
    session: Session<B>,
    realtime: Option<crate::rt::RuntimeConfig>,
    stop: Arc<AtomicBool>,
    progress: Arc<AtomicU64>,
) -> std::thread::JoinHandle<(Outcome, Vec<String>)> {
    std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            let warnings = realtime.map(|r| crate::rt::apply(&r)).unwrap_or_default();
            let (outcome, _) = session.run(&stop, &progress);
            (outcome, warnings)
        })
        .expect("spawn the control thread")
}

/// Run one trial. `stop` ends it early (signals); `on_progress` sees control cycles.
pub fn run_trial(
    spec: &TrialSpec,
    stop: Arc<AtomicBool>,
    mut on_progress: impl FnMut(u64),
) -> Result<TrialResult, String> {
    let started = Instant::now();
    // Before any file or frame: an interface that is missing or down is refused.
    if let Drives::EmulatorOn(iface) | Drives::Hardware(iface) = &spec.drives {
        check_interface(iface)?;
    }
    if let Some(dir) = spec.log_path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let (producer, consumer) = rtrb::RingBuffer::new(spec.setup.runtime.ring_capacity);
    let logger = Logger::start(&spec.log_path, metadata(spec), consumer)?;
    let progress = Arc::new(AtomicU64::new(0));
    let (pacing, rt) =
        if spec.realtime { (Pacing::Realtime, Some(spec.setup.runtime)) } else { (Pacing::Lockstep, None) };
    let mut child = None;
    let mut sim_cfg = None;
    let handle = match &spec.drives {
        Drives::InProcess => {
            let bus = DirectBus::new(emulator_config(&spec.setup));
            let s = Session::new(&spec.setup, spec.inner, pacing, spec.seconds, bus, producer);
            loop_thread(s, rt, stop.clone(), progress.clone())
        }
        Drives::EmulatorOn(iface) => {
            let bus = SocketCanBus::open(iface, &[], false).map_err(|e| e.to_string())?;
            let (c, cfg) = start_emulator(iface, &spec.setup_toml, &spec.log_path)?;
            child = Some(c);
            sim_cfg = Some(cfg);
            let s = Session::new(&spec.setup, spec.inner, pacing, spec.seconds, bus, producer);
            loop_thread(s, rt, stop.clone(), progress.clone())
        }
        Drives::Hardware(iface) => {
            let bus = SocketCanBus::open(iface, &[], false).map_err(|e| e.to_string())?;
            let s = Session::new(&spec.setup, spec.inner, Pacing::Realtime, spec.seconds, bus, producer);
            loop_thread(s, Some(spec.setup.runtime), stop.clone(), progress.clone())
        }
    };
    while !handle.is_finished() {
        on_progress(progress.load(Ordering::Relaxed));
        if let Some(c) = child.as_mut() {
            // A dead emulator shows up in the loop as missing replies; nothing else
            // to do here but not wait for it.
            let _ = c.try_wait();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    on_progress(progress.load(Ordering::Relaxed));
    let (outcome, warnings) = handle.join().map_err(|_| "the control thread panicked".to_string())?;
    let emulator = child.map(stop_child);
    if let Some(cfg) = sim_cfg {
        let _ = std::fs::remove_file(cfg);
    }
    let log_stats = logger.finish()?;
    let log = read_log_with(&spec.log_path, false)?;
    let seconds_logged = log.control.last().map_or(0.0, |r| r.t);
    let contouring = contouring(&log.control, seconds_logged.min(spec.seconds) / 2.0);
    Ok(TrialResult {
        log_path: spec.log_path.clone(),
        records: log.control.len(),
        outcome,
        log_stats,
        contouring,
        wall: started.elapsed().as_secs_f64(),
        warnings,
        emulator,
    })
}

/// True for the reasons a completed trial ends with.
pub fn is_clean(reason: StopReason) -> bool {
    reason == StopReason::Completed
}

/// Install SIGINT/SIGTERM handling on a small tokio runtime: the flag is set and the
/// loop goes into the safe stop.
pub fn watch_signals(stop: Arc<AtomicBool>) {
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
            rt.block_on(async move {
                use tokio::signal::unix::{signal, SignalKind};
                let (Ok(mut int), Ok(mut term)) = (signal(SignalKind::interrupt()), signal(SignalKind::terminate()))
                else {
                    return;
                };
                tokio::select! {
                    _ = int.recv() => {}
                    _ = term.recv() => {}
                }
                stop.store(true, Ordering::Relaxed);
            });
        })
        .ok();
}
