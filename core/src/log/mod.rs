//! Trial logs: the records the loop produces. The logger thread that hands them to
//! the sinks is [`crate::sinks::logger`] (MCAP is one sink); the typed reader is the
//! `review` crate's.
//!
//! Channels: `/control` (one record per cycle), `/timing`, `/can` (raw frames both
//! ways), `/events` (state changes, faults, the safe stop). The whole config and the
//! versions are the `trial` metadata record, sealed with its own checksum
//! ([`checksum`]).

pub mod checksum;
pub mod items;
pub mod schema;
pub mod truth;

pub use items::{
    CanRecord, DisturbanceKind, Event, EventRecord, GatewayEvent, LogItem, LogLoss, PlantEvent, StopReason,
    TimingRecord,
};
pub use truth::{EmulatorTruth, TruthRecord};
