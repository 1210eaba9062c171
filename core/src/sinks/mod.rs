//! Telemetry sinks: where the logger thread sends what the control loop recorded.
//!
//! The control thread pushes [`LogItem`]s into a ring and never waits; the logger
//! thread ([`logger::Logger`]) drains the ring and hands every item to each sink
//! in turn. The MCAP file ([`mcap::McapSink`]) is one sink; a new one (a live viewer,
//! a network stream) is one file here implementing [`Sink`] and [`TrialSink`] plus
//! one line in the `sinks!` list at the bottom of this file, and touches no control
//! code. Its settings, if it has any, are the set-up's `[sinks.<name>]` table. A
//! sink that fails is dropped and the others go on ([`logger::LogStats`]).

pub mod logger;

pub use logger::{LogStats, Logger};

use crate::log::LogItem;
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// A consumer of the trial's records, run in the logger thread (never the control
/// thread): it may allocate, write files and talk to the network.
pub trait Sink<R>: Send {
    /// Its name, for messages and statistics.
    fn name(&self) -> &'static str;
    /// Take one item.
    fn write(&mut self, item: &LogItem<R>) -> Result<(), String>;
    /// Called on every pass of the logger, with or without items: time-based work
    /// (flushing) goes here.
    fn tick(&mut self) -> Result<(), String> {
        Ok(())
    }
    /// The trial is over: write what is left and close.
    fn finish(self: Box<Self>) -> Result<SinkStats, String>;
}

/// What a sink reports at the end.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SinkStats {
    /// The sink's name.
    pub name: &'static str,
    /// Bytes it wrote (a file's size), when that means something.
    pub bytes: u64,
    /// Flushes forced by time rather than by size.
    pub timed_flushes: u64,
}

/// What a trial tells its sinks when it starts.
#[derive(Debug, Clone, Copy)]
pub struct TrialInfo<'a> {
    /// The trial's log file.
    pub log_path: &'a Path,
    /// The `trial` metadata: config, controller, versions.
    pub metadata: &'a BTreeMap<String, String>,
    /// The control period, s.
    pub period: f64,
    /// The arm and the contour, for the sinks that draw the scene.
    pub arm: &'a arm::ArmParams,
    /// The contour the arm follows.
    pub contour: &'a crate::control::contour::ContourConfig,
    /// The set-up's `[sinks.*]` tables: a sink's own settings
    /// ([`TrialInfo::settings`]).
    pub sinks: &'a BTreeMap<String, toml::Value>,
}

impl TrialInfo<'_> {
    /// The `[sinks.<name>]` table of the set-up, if it has one.
    pub fn settings(&self, name: &str) -> Option<&toml::Value> {
        self.sinks.get(name)
    }
}

/// A sink that decides for itself, from the trial, whether and how to start.
pub trait TrialSink<R>: Sink<R> + Sized + 'static {
    /// The sink for this trial, or `None` when the trial does not ask for it.
    fn for_trial(t: &TrialInfo<'_>) -> Result<Option<Self>, String>;
}

/// A sink's own `[sinks.<name>]` table, judged by the sink for `check-config`
/// before any trial starts it.
pub trait SinkSettings {
    /// Every problem of the table, as (key below the table, or empty for the
    /// table itself; why), at control period `period` s. By default a sink has no
    /// settings, and a table for it would go unread.
    fn settings_problems(value: &toml::Value, _period: f64) -> Vec<(String, String)> {
        match value.as_table() {
            Some(t) if t.is_empty() => Vec::new(),
            _ => vec![(String::new(), "this sink has no settings: the table would go unread".into())],
        }
    }
}

/// Declares each sink's module, [`for_trial`], which starts every sink a trial
/// asks for, and [`settings_problems`], which asks each its table's problems. A
/// sink behind a cargo feature (`if "feature"`) is still a known name without it,
/// so that a set-up asking for it gets an error saying what the build lacks rather
/// than "no such sink".
macro_rules! sinks {
    ($($(#[$doc:meta])* $module:ident::$ty:ident $(if $feature:literal)?,)*) => {
        $($(#[$doc])* $(#[cfg(feature = $feature)])? pub mod $module;)*

        /// Every sink's name: its module's, and its `[sinks.<name>]` table.
        pub const NAMES: &[&str] = &[$(stringify!($module),)*];

        /// Every sink `t` asks for, started.
        pub fn for_trial<R: Serialize + JsonSchema + Send + 'static>(
            t: &TrialInfo<'_>,
        ) -> Result<Vec<Box<dyn Sink<R>>>, String> {
            let mut out: Vec<Box<dyn Sink<R>>> = Vec::new();
            $(
                $(#[cfg(feature = $feature)])?
                if let Some(s) = <$module::$ty<R> as TrialSink<R>>::for_trial(t)? {
                    out.push(Box::new(s));
                }
                $(
                    #[cfg(not(feature = $feature))]
                    if t.settings(stringify!($module)).is_some() {
                        return Err(format!(
                            "[sinks.{}]: this gateway was built without its `{}` feature",
                            stringify!($module),
                            $feature
                        ));
                    }
                )?
            )*
            Ok(out)
        }

        /// The problems of `[sinks.<name>]` (`value`), by field path, as the sink
        /// called `name` judges them; `None` when no sink is called so.
        pub fn settings_problems(name: &str, value: &toml::Value, period: f64) -> Option<Vec<(String, String)>> {
            $(
                if name == stringify!($module) {
                    $(#[cfg(feature = $feature)])?
                    let problems = <$module::$ty<()> as SinkSettings>::settings_problems(value, period);
                    $(
                        #[cfg(not(feature = $feature))]
                        let problems = {
                            let _ = (value, period);
                            vec![(String::new(), format!("this gateway was built without its `{}` feature", $feature))]
                        };
                    )?
                    let field = |k: String| if k.is_empty() { format!("sinks.{name}") } else { format!("sinks.{name}.{k}") };
                    return Some(problems.into_iter().map(|(k, why)| (field(k), why)).collect());
                }
            )*
            None
        }
    };
}

sinks! {
    /// The trial log file.
    mcap::McapSink,
    /// The live view (Foxglove WebSocket), when `[sinks.live]` asks for it.
    live::LiveSink if "live",
}
