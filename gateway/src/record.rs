//! The `/control` record: one plain `Copy` value per cycle.

use crate::control::StepOutput;
use serde::Serialize;

/// What one control cycle did, in SI units; the `/control` channel of the trial log.
///
/// Plain data, preallocated in the ring, so pushing it never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ControlRecord {
    /// Cycle number since the trial started.
    pub cycle: u64,
    /// Trial time, s.
    pub t: f64,
    /// Measured joint angles, rad.
    pub q: [f64; 2],
    /// Estimated joint velocities, rad/s.
    pub qd: [f64; 2],
    /// Tip position, m.
    pub y: [f64; 2],
    /// Desired field v(y), m/s.
    pub v: [f64; 2],
    /// Desired joint velocity ω_d, rad/s.
    pub omega_d: [f64; 2],
    /// Torque sent (after saturation), N·m.
    pub tau: [f64; 2],
    /// ρ of (10), m.
    pub rho: [f64; 2],
    /// ξ of (14), rad.
    pub xi: [f64; 2],
    /// ẑ of (15), rad.
    pub z_hat: [f64; 2],
    /// Contouring error, m.
    pub e_c: f64,
    /// Joints whose command was saturated this cycle (bit 0 = joint 1).
    pub saturated: u8,
}

impl ControlRecord {
    /// The record of one step at cycle `cycle`, with the torque actually sent.
    pub fn from_step(cycle: u64, t: f64, q: [f64; 2], out: &StepOutput, tau: [f64; 2], saturated: u8) -> Self {
        ControlRecord {
            cycle,
            t,
            q,
            qd: out.qd.into(),
            y: out.y.into(),
            v: out.v.into(),
            omega_d: out.omega_d.into(),
            tau,
            rho: out.rho.into(),
            xi: out.xi.into(),
            z_hat: out.z_hat.into(),
            e_c: out.e_c,
            saturated,
        }
    }
}
