//! The gateway: the velocity-field controller, its configuration, and trials.

pub mod config;
pub mod control;
pub mod metrics;
pub mod record;
pub mod trial;
