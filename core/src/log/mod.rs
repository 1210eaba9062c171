//! Trial logs: the records the loop produces, the logger thread that hands them to
//! the sinks ([`crate::sinks`], MCAP is one). The typed reader is the `review` crate's.
//!
//! Channels: `/control` (one record per cycle), `/timing`, `/can` (raw frames both
//! ways), `/events` (state changes, faults, the safe stop). The whole config and the
//! versions are the `trial` metadata record, sealed with its own checksum
//! ([`checksum`]).

pub mod checksum;
pub mod items;
pub mod logger;
pub mod schema;
pub mod truth;

pub use crate::sinks::{Sink, SinkStats};
pub use items::{
    CanRecord, DisturbanceKind, Event, EventRecord, GatewayEvent, LogItem, PlantEvent, StopReason, TimingRecord,
};
pub use logger::{LogStats, Logger};
pub use truth::{EmulatorTruth, TruthRecord};
