//! Trial logs: the records the loop produces, the logger thread that hands them to
//! the sinks ([`crate::sinks`], MCAP is one), and the typed reader.
//!
//! Channels: `/control` (one record per cycle), `/timing`, `/can` (raw frames both
//! ways), `/events` (state changes, faults, the safe stop). The whole config and the
//! versions are the `trial` metadata record, sealed with its own checksum
//! ([`checksum`]). The reader ([`read`], over [`framing`]) uses only what verifies.

pub mod checksum;
pub mod framing;
pub mod items;
pub mod legacy;
pub mod logger;
pub mod read;
pub mod schema;
pub mod truth;

pub use crate::sinks::{Sink, SinkStats};
pub use items::{
    CanRecord, DisturbanceKind, Event, EventRecord, GatewayEvent, LogItem, PlantEvent, StopReason, TimingRecord,
};
pub use logger::{LogStats, Logger};
pub use read::{
    read_log, read_log_bytes, read_log_with, LogState, LoggedControl, MetadataCheck, SceneSnapshot, TrialLog,
};
pub use truth::{EmulatorTruth, TruthRecord};
