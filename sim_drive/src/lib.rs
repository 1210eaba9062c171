//! The emulated drives and the plant behind them.
//!
//! `plant` is the arm with friction as a sampled system, the way two CiA 402 drives
//! in cyclic synchronous torque mode see it: torque applied at a SYNC, held for one
//! period, encoder counts latched at the next SYNC.

pub mod plant;

pub use plant::{Plant, PlantConfig, PlantState};
