//! The gateway: the controllers and the contours they follow, the set-up, the
//! real-time session over any drive protocol, safety, telemetry sinks and trial
//! logs, and their offline review.
//!
//! The emulated drives come in only through the `emulator` feature ([`emulated`]),
//! which `gateway trial` uses; a gateway for real drives builds without it.

pub mod bus_faults;
pub mod config;
pub mod control;
#[cfg(feature = "emulator")]
pub mod emulated;
pub mod identify;
pub mod log;
pub mod metrics;
pub mod probe;
pub mod protocols;
pub mod record;
pub mod replay;
pub mod report;
pub mod rt;
pub mod run;
pub mod safety;
pub mod session;
pub mod sinks;
#[cfg(feature = "emulator")]
pub mod sweep;
pub mod trial_clock;
pub mod view;
