//! The gateway: the velocity-field controller, its configuration, and trials.

pub mod config;
pub mod control;
pub mod identify;
pub mod log;
pub mod metrics;
pub mod record;
pub mod report;
pub mod rt;
pub mod run;
pub mod safety;
pub mod session;
pub mod trial;
