//! The `/control` record: one plain `Copy` value per cycle, its schema derived
//! from the type.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What one control cycle did, in SI units; the `/control` channel of the trial log.
///
/// The fields every controller has, plus the controller's own part `R`
/// ([`crate::control::Controller::Record`]), flattened so that a field path reads
/// `/control.z_hat` in Foxglove. Plain data, preallocated in the ring, so pushing it
/// never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ControlRecord<R> {
    /// Cycle number since control started.
    pub cycle: u64,
    /// Trial time, s.
    pub t: f64,
    /// Measured joint angles, rad.
    pub q: [f64; 2],
    /// Joint velocities the controller used, rad/s.
    pub qd: [f64; 2],
    /// Tip position, m.
    pub y: [f64; 2],
    /// Torque sent to the drives, N·m: after the gateway's saturation and the bus's
    /// quantisation (whole per-mille of rated torque on CiA 402).
    pub tau: [f64; 2],
    /// The controller's torque after the gateway's saturation, before quantisation, N·m
    /// (absent from logs older than this field: zero).
    #[serde(default)]
    pub tau_cmd: [f64; 2],
    /// Contouring error, m (positive inside the contour).
    pub e_c: f64,
    /// Joints whose command was saturated this cycle (bit 0 = joint 1).
    pub saturated: u8,
    /// The controller's own fields.
    #[serde(flatten)]
    pub ctrl: R,
}
