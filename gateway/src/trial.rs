//! Closed-loop trials against the emulated plant, in one process.

use crate::config::Setup;
use crate::control::{step, ControllerState, InnerLoop, Measurement, StepError};
use crate::record::ControlRecord;
use arm::Vec2;
use sim_drive::{Plant, PlantConfig};

/// What a trial produced.
#[derive(Debug, Clone)]
pub struct TrialOutcome {
    /// One record per cycle.
    pub records: Vec<ControlRecord>,
    /// Why the trial ended early, if it did.
    pub stopped: Option<StepError>,
}

/// Saturate a torque command to the gateway's limits; bit i set when joint i clipped.
pub fn saturate(tau: Vec2, max: [f64; 2]) -> ([f64; 2], u8) {
    let mut out = [0.0; 2];
    let mut flags = 0u8;
    for i in 0..2 {
        out[i] = tau[i].clamp(-max[i], max[i]);
        if out[i] != tau[i] {
            flags |= 1 << i;
        }
    }
    (out, flags)
}

/// Run `seconds` of the set-up's experiment with the given inner loop against
/// `plant_cfg` (normally `setup.plant`; tests pass a harder or mismatched plant).
///
/// Each cycle: SYNC (the plant advances one period and latches the last torque),
/// encoder counts → rad, one controller step, torque saturated and commanded for the
/// next SYNC. This is the same data path the gateway runs over CAN.
pub fn run_in_process(setup: &Setup, plant_cfg: &PlantConfig, inner: InnerLoop, seconds: f64) -> TrialOutcome {
    let ctrl = setup.controller(inner);
    let mut plant = Plant::new(setup.arm, plant_cfg, setup.period);
    let mut state = ControllerState::default();
    let cycles = (seconds / setup.period).round() as u64;
    let mut records = Vec::with_capacity(cycles as usize);
    for k in 0..cycles {
        let counts = plant.on_sync();
        let q = plant.counts_to_rad(counts);
        match step(&ctrl, &state, &Measurement { q }) {
            Ok((out, next)) => {
                let (tau, sat) = saturate(out.tau, setup.limits.torque_max);
                plant.command_torque(Vec2::from(tau));
                records.push(ControlRecord::from_step(k, k as f64 * setup.period, q.into(), &out, tau, sat));
                state = next;
            }
            Err(e) => {
                plant.release();
                return TrialOutcome { records, stopped: Some(e) };
            }
        }
    }
    TrialOutcome { records, stopped: None }
}
