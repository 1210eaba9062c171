//! Trial logs: MCAP with JSON messages and jsonschema schemas.
//!
//! Channels: `/control` (one record per cycle), `/timing`, `/can` (raw frames both
//! ways), `/events` (state changes, faults, EMCY). The whole config and the
//! versions are the `trial` metadata record.

pub mod items;
pub mod read;
pub mod schema;
pub mod writer;

pub use items::{CanRecord, Event, LogItem, StopReason, TimingRecord};
pub use read::{read_log, read_log_with, TrialLog};
pub use writer::{LogStats, Logger};
