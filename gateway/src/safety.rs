//! Safety supervision: every fault becomes one stop reason, and the one safe stop.

use crate::config::Limits;
use crate::log::StopReason;
use arm::Vec2;
use drivers::cia402::State;
use drivers::master::{Master, MasterEvent};

/// Watches each cycle and each master event for a reason to stop.
#[derive(Debug, Clone)]
pub struct Supervisor {
    limits: Limits,
    missing_reply_cycles: u32,
    saturation_stop_cycles: u32,
    saturated_run: [u32; 2],
}

impl Supervisor {
    /// With the configured limits.
    pub fn new(limits: Limits, missing_reply_cycles: u32, saturation_stop_cycles: u32) -> Supervisor {
        Supervisor { limits, missing_reply_cycles, saturation_stop_cycles, saturated_run: [0; 2] }
    }

    /// A master event that ends the trial, if it is one. `running` is true once the
    /// drives are enabled (before that, state changes are the enable sequence).
    pub fn check_event(&self, e: &MasterEvent, running: bool) -> Option<StopReason> {
        match e {
            MasterEvent::Emcy(node, emcy) if !emcy.is_reset() => {
                Some(StopReason::Emcy { node: *node, code: emcy.code })
            }
            MasterEvent::HeartbeatLost(node) => Some(StopReason::HeartbeatLost { node: *node }),
            MasterEvent::DriveState(node, s) if running && *s != State::OperationEnabled => {
                Some(StopReason::DriveState { node: *node, statusword: s.statusword() })
            }
            MasterEvent::DriveState(node, State::Fault) => {
                Some(StopReason::DriveState { node: *node, statusword: State::Fault.statusword() })
            }
            MasterEvent::NmtState(node, _) => Some(StopReason::NmtState { node: *node }),
            MasterEvent::Failed(_) => Some(StopReason::Master),
            _ => None,
        }
    }

    /// Check one running cycle: replies, joint and workspace limits, saturation.
    pub fn check_cycle(&mut self, master: &Master, q: &Vec2, y: &Vec2, saturated: u8) -> Option<StopReason> {
        for i in 0..master.drive_count() {
            let missed = master.missed_cycles(i);
            if missed >= self.missing_reply_cycles {
                return Some(StopReason::MissingReplies { node: master.units(i).node, cycles: missed });
            }
        }
        let l = &self.limits;
        for i in 0..2 {
            let deg = q[i].to_degrees();
            if deg < l.q_min_deg[i] || deg > l.q_max_deg[i] {
                return Some(StopReason::JointLimit { joint: i as u8 + 1 });
            }
        }
        if (0..2).any(|i| y[i] < l.workspace_min[i] || y[i] > l.workspace_max[i]) {
            return Some(StopReason::Workspace);
        }
        for i in 0..2 {
            if saturated & (1 << i) != 0 {
                self.saturated_run[i] += 1;
                if self.saturated_run[i] >= self.saturation_stop_cycles {
                    return Some(StopReason::TorqueSaturated { joint: i as u8 + 1, cycles: self.saturated_run[i] });
                }
            } else {
                self.saturated_run[i] = 0;
            }
        }
        None
    }
}
