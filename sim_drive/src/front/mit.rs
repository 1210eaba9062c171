//! Two MIT-mode motors (`drivers::mit::device`): each frame addressed to a motor
//! is answered at once with its state (one-for-one), and a command takes effect
//! the moment it arrives.
//!
//! Lockstep: a round of frames (one per motor) is one period: the plant advances
//! at the first frame of each round, so a trial is the same on any machine. Real
//! time: the plant follows the wall clock, advanced to each frame's arrival. The
//! firmware's CAN timeout (when the set-up gives the motors one) runs on the wall
//! clock in both.

use super::{Core, FrameClass};
use crate::emulator::{EmulatorEvent, Pacing};
use crate::FaultKind;
use drivers::mit::device::{MitDevice, MitDeviceConfig, MitEvent, Received};
use drivers::mit::{MitDrive, MitSettings};
use drivers::time::Instant;
use drivers::Frame;

/// The error code a `fault` injects: 2, over-current (CubeMars).
pub const INJECTED_ERROR: u8 = 2;

/// The MIT-mode motors of an emulator, as the set-up describes them.
#[derive(Debug, Clone, PartialEq)]
pub struct MitDrives {
    /// `[protocol.mit]`: the models' ranges, reply format, wire, master id.
    pub settings: MitSettings,
    /// The motors, joint order.
    pub drives: [MitDrive; 2],
    /// The emulated firmware's CAN timeout, ms (`[sim] mit_can_timeout_ms`; 0 =
    /// off, the factory default: a motor keeps its last command when the gateway
    /// dies).
    pub can_timeout_ms: u32,
}

impl MitDrives {
    /// Motor `i`'s device configuration, or why its model is unknown.
    fn device_config(&self, i: usize) -> Result<MitDeviceConfig, String> {
        let d = &self.drives[i];
        let ranges = *self
            .settings
            .models
            .get(&d.model)
            .ok_or_else(|| format!("drives[{i}].model: `{}` is not in protocol.mit.models", d.model))?;
        Ok(MitDeviceConfig {
            node: d.node,
            master_id: self.settings.master_id,
            ranges,
            reply: self.settings.reply,
            wire: self.settings.wire,
            can_timeout_ms: self.can_timeout_ms,
        })
    }
}

/// The two motors.
pub struct MitFront {
    devices: [MitDevice; 2],
    drives: [MitDrive; 2],
    /// The motor had a frame in the current round.
    answered: [bool; 2],
    started: bool,
    /// Real time: when the plant was last advanced.
    advanced: Option<Instant>,
}

impl MitFront {
    /// Two motors at rest out of motor mode.
    pub fn new(d: &MitDrives) -> Result<MitFront, String> {
        let devices = [MitDevice::new(d.device_config(0)?), MitDevice::new(d.device_config(1)?)];
        Ok(MitFront { devices, drives: d.drives.clone(), answered: [false; 2], started: false, advanced: None })
    }

    /// Motor `i`'s id.
    pub fn node(&self, i: usize) -> u8 {
        self.devices[i].node()
    }

    /// Motor `i`.
    pub fn device(&self, i: usize) -> &MitDevice {
        &self.devices[i]
    }

    /// Motor `i`'s torque on the plant from `now`; `command`: a command frame
    /// set it (it took effect now even if unchanged).
    fn apply_torque(&mut self, core: &mut Core, i: usize, now: Instant, command: bool) {
        let tau = self.drives[i].direction as f64 * self.devices[i].torque_nm();
        core.set_torque_now(i, tau, now, command);
    }

    /// A round begins: in lockstep the plant advances one period; faults due fire.
    fn round(&mut self, core: &mut Core, now: Instant) {
        let dt = core.step_dt(now);
        if core.pacing == Pacing::Lockstep && self.started {
            core.plant.advance(dt);
        }
        self.started = true;
        let due: Vec<u8> = core.due_drive_faults().collect();
        for node in due {
            if let Some(i) = self.devices.iter().position(|d| d.node() == node) {
                self.devices[i].inject_error(INJECTED_ERROR);
                self.apply_torque(core, i, now, false);
            }
        }
        core.count_torque();
        let counts = core.plant.encoder_counts();
        core.record_truth(counts, now);
        self.answered = [false; 2];
    }

    /// Feed one frame: the motor it addresses answers with its state now, and
    /// applies the command from now.
    pub fn handle_frame(&mut self, core: &mut Core, f: &Frame, now: Instant) {
        for i in 0..2 {
            if core.active(FaultKind::Silent, self.devices[i].node()) {
                continue; // a cut cable hears nothing either
            }
            let Some(received) = self.devices[i].handle_frame(f, now) else { continue };
            let command = matches!(received, Received::Command(_));
            // Rounds (the gateway's cycles) begin with its first command: the
            // probes of its boot are not cycles, and the plant waits for them.
            let cycling = self.started || command;
            if core.pacing == Pacing::Realtime && cycling {
                if let Some(last) = self.advanced {
                    core.plant.advance(now.saturating_since(last).as_secs_f64().min(0.1));
                }
                self.advanced = Some(now);
            }
            if cycling && (!self.started || self.answered[i]) {
                self.round(core, now);
            }
            self.answered[i] = cycling;
            let d = &self.drives[i];
            let q = core.reported_q(i, d.node);
            let qd = core.plant.state().qd[i];
            let dir = d.direction as f64;
            self.devices[i].set_state(d.zero_offset_rad + dir * q, dir * qd);
            self.devices[i].reply();
            self.apply_torque(core, i, now, command);
        }
        self.drain(core);
    }

    /// The CAN timeouts.
    pub fn handle_timeout(&mut self, core: &mut Core, now: Instant) {
        for i in 0..2 {
            self.devices[i].handle_timeout(now);
            self.apply_torque(core, i, now, false);
        }
        self.drain(core);
    }

    fn drain(&mut self, core: &mut Core) {
        for i in 0..2 {
            while let Some(e) = self.devices[i].poll_event() {
                if matches!(e, MitEvent::CanTimeout { .. } | MitEvent::MasterSilent { .. }) {
                    core.summary.comm_losses += 1;
                }
                core.push_event(self.devices[i].node(), EmulatorEvent::Mit(e));
            }
        }
    }

    /// The next reply a motor sends, with its id and class (every one is a sample).
    pub fn poll_frame(&mut self) -> Option<(u8, FrameClass, Frame)> {
        self.devices.iter_mut().find_map(|d| {
            let node = d.node();
            d.poll_frame().map(|f| (node, FrameClass::Sample, f))
        })
    }

    /// When a motor next needs `handle_timeout`.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.devices.iter().filter_map(|d| d.next_deadline()).min()
    }

    /// Frames addressed to a motor that it found malformed.
    pub fn bad_frames(&self) -> u64 {
        self.devices.iter().map(|d| d.bad_frames()).sum()
    }
}
