//! The drive protocols a set-up can name in `[bus] protocol`: how each is built,
//! and what each checks of a set-up.
//!
//! A protocol is a sans-IO [`DriveSet`] in `drivers`; a new one is its module there
//! plus one entry in [`PROTOCOLS`]. Its own settings, if it has any beyond the
//! common `[bus]` (`protocol`, `iface`, `bitrate`, `missing_reply_cycles`), are the
//! set-up's `[protocol.<name>]` table ([`Setup::protocol_settings`]), read by its
//! `build` and judged by its `problems`.

use crate::config::{Problem, Setup};
use drivers::drive::DriveSet;
use drivers::master::Master;
use drivers::time::{Duration, Instant};

/// Builds the drives of a set-up, clocks starting at `now`.
pub type Build = fn(setup: &Setup, now: Instant) -> Box<dyn DriveSet + Send>;

/// One protocol.
#[derive(Clone, Copy)]
pub struct Protocol {
    /// Its name in `[bus] protocol`.
    pub name: &'static str,
    /// The drives of a set-up.
    pub build: Build,
    /// What it refuses in a set-up whose values are each sane (its own timing, the
    /// load its frame set puts on the bus, …), by field.
    pub problems: fn(setup: &Setup) -> Vec<Problem>,
}

/// Every protocol, by its name in configs.
pub const PROTOCOLS: &[Protocol] = &[
    // CiA 402 drives in cyclic synchronous torque mode behind a CANopen master.
    Protocol {
        name: "cia402",
        build: |s, now| Box::new(Master::with_profiles(s.bus.clone(), &s.units(), &s.drive_profiles(), period(s), now)),
        problems: Setup::canopen_problems,
    },
];

/// The protocol a set-up names, if it is one of [`PROTOCOLS`].
pub fn find(name: &str) -> Option<&'static Protocol> {
    PROTOCOLS.iter().find(|p| p.name == name)
}

/// The names, for messages.
pub fn names() -> Vec<&'static str> {
    PROTOCOLS.iter().map(|p| p.name).collect()
}

/// The set-up's control period.
pub fn period(setup: &Setup) -> Duration {
    Duration::from_secs_f64(setup.period)
}
