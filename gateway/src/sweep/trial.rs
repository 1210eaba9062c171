//! One trial of a sweep: one controller on one generated set-up, in the caller's
//! thread, its metrics from the records its log holds.
//!
//! The same session, sinks and logger as `gateway trial` in this process (lockstep,
//! the emulated drives reached directly), so a sweep trial of the default set-up
//! logs the records `gateway trial` logs. The loop runs in the worker's own thread
//! rather than a control thread polled by it, since a sweep keeps every core busy
//! with trials anyway and the poll would leave a core idle between them.

use crate::control::{Controller, ControllerKind, WithController};
use crate::emulated::EmulatedSetup;
use crate::log::{read_log_with, Logger, StopReason};
use crate::metrics::{contouring, ContouringSummary};
use crate::rt::Pacing;
use crate::run::{sinks, Drives, TrialSpec};
use crate::session::Session;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64};

/// What one controller's trial gave, from its logged `/control` records.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopMetrics {
    /// Steady-state (second half of the logged time) peak and RMS e_c, as
    /// `gateway trial` and `gateway report` compute them; `None` without records.
    pub contouring: Option<ContouringSummary>,
    /// Share of the logged cycles in which a joint's command was saturated, %.
    pub saturated_pct: f64,
    /// How the loop ended.
    pub stop: StopReason,
    /// Log bytes written.
    pub log_bytes: u64,
}

/// The stop reason's short name (`completed`, `torque_saturated`, …): the tag of
/// its serialised form, one word for a CSV cell.
pub fn stop_name(r: &StopReason) -> String {
    serde_json::to_value(r)
        .ok()
        .and_then(|v| v.get("reason").and_then(|s| s.as_str()).map(str::to_string))
        .unwrap_or_else(|| "unknown".into())
}

/// Run `kind` on `setup` (text `text`, for the log) and read its log back; the log
/// is deleted afterwards unless `keep`.
pub fn run_loop(
    setup: &EmulatedSetup,
    text: &str,
    kind: ControllerKind,
    log_path: &Path,
    keep: bool,
    stop: &AtomicBool,
) -> Result<LoopMetrics, String> {
    let spec = TrialSpec {
        setup: setup.setup.clone(),
        sim: Some(setup.sim.clone()),
        setup_toml: setup.setup.with_absolute_profiles(text),
        controller: kind,
        seconds: setup.setup.trial.seconds,
        log_path: log_path.to_path_buf(),
        drives: Drives::InProcess,
        realtime: false,
    };
    let r = kind.with(&setup.setup, Loop { spec: &spec, emulated: setup, stop });
    if !keep {
        let _ = std::fs::remove_file(log_path);
    }
    r
}

struct Loop<'a> {
    spec: &'a TrialSpec,
    emulated: &'a EmulatedSetup,
    stop: &'a AtomicBool,
}

impl WithController for Loop<'_> {
    type Out = Result<LoopMetrics, String>;

    fn run<C: Controller>(self, ctrl: C) -> Self::Out {
        let Loop { spec, emulated, stop } = self;
        if let Some(dir) = spec.log_path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        let (producer, consumer) = rtrb::RingBuffer::new(spec.setup.runtime.ring_capacity);
        let logger = Logger::start(consumer, sinks::<C::Record>(spec)?)?;
        let bus = sim_drive::direct::DirectBus::new(emulated.emulator_config());
        let session = Session::new(&spec.setup, ctrl, Pacing::Lockstep, spec.seconds, bus, producer)?;
        let (outcome, _) = session.run(stop, &AtomicU64::new(0));
        let stats = logger.finish()?;
        let log = read_log_with(&spec.log_path, false)?;
        let seconds_logged = log.control.last().map_or(0.0, |r| r.t);
        let saturated = log.control.iter().filter(|r| r.saturated != 0).count();
        Ok(LoopMetrics {
            contouring: contouring(&log.control, seconds_logged.min(spec.seconds) / 2.0),
            saturated_pct: if log.control.is_empty() {
                0.0
            } else {
                100.0 * saturated as f64 / log.control.len() as f64
            },
            stop: outcome.reason,
            log_bytes: stats.bytes,
        })
    }
}

/// Where trial `index`'s log for `kind` goes in `dir`.
pub fn log_path(dir: &Path, index: u64, kind: ControllerKind) -> PathBuf {
    dir.join("logs").join(format!("{index:06}-{}.mcap", kind.name()))
}
