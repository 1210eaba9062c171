//! The drives in front of the plant, one module per protocol: how each hears the
//! gateway's frames, when the plant advances, and what each sends back. The
//! plant, the fault schedule and the truth log are shared ([`Core`]).

pub mod cia402;
pub mod mit;
pub mod odrive;

use crate::disturbances::MAX_DISTURBANCES;
use crate::emulator::{EmulatorEvent, Pacing, Summary, TruthRecord};
use crate::faults::{FaultKind, FaultSpec, SplitMix};
use crate::plant::Plant;
use drivers::time::Instant;
use std::collections::VecDeque;

/// What a drive's frame is, for the faults that pick some frames only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameClass {
    /// The drive's liveness message (`no-heartbeat` drops it).
    Heartbeat,
    /// A sample of the arm (`delay` holds it back).
    Sample,
    /// Anything else (SDO replies, EMCY, boot-up).
    Other,
}

/// Everything the fronts share: the plant, the fault schedule, the truth log.
pub struct Core {
    /// The arm.
    pub plant: Plant,
    /// Nominal period, s.
    pub period: f64,
    /// Lockstep or real time.
    pub pacing: Pacing,
    faults: Vec<FaultSpec>,
    fault_fired: Vec<bool>,
    frozen: [Option<f64>; 2],
    last_step: Option<Instant>,
    /// Seeded generator of the fault patterns.
    pub rng: SplitMix,
    /// What happened so far.
    pub summary: Summary,
    /// One record per cycle, for the emulator's own log.
    pub truth: VecDeque<TruthRecord>,
    /// What the drives noticed (connection losses), for the emulator's log.
    pub events: VecDeque<(u8, EmulatorEvent)>,
    /// When each joint's torque took effect (`TruthRecord::applied_mono_ns`);
    /// `None` before any command.
    pub applied_at: [Option<Instant>; 2],
}

impl Core {
    /// A core around `plant`.
    pub fn new(plant: Plant, period: f64, pacing: Pacing, faults: Vec<FaultSpec>, seed: u64) -> Core {
        Core {
            plant,
            period,
            pacing,
            fault_fired: vec![false; faults.len()],
            faults,
            frozen: [None; 2],
            last_step: None,
            rng: SplitMix::new(seed),
            summary: Summary::default(),
            truth: VecDeque::with_capacity(16),
            // Room for every disturbance's start and end beside the drives' events,
            // so that queuing them never allocates.
            events: VecDeque::with_capacity(16 + 2 * MAX_DISTURBANCES),
            applied_at: [None; 2],
        }
    }

    /// Keep a drive's event for the log (the oldest 1024 while nobody reads them).
    pub fn push_event(&mut self, node: u8, e: EmulatorEvent) {
        if self.events.len() < 1024 {
            self.events.push_back((node, e));
        }
    }

    /// Move the plant's disturbance starts and ends to the events (node 0: the
    /// plant's, no drive's).
    pub fn take_disturbance_events(&mut self) {
        while let Some(e) = self.plant.poll_disturbance_event() {
            self.push_event(0, EmulatorEvent::Disturbance(e));
        }
    }

    /// The cycle count faults are scheduled on (SYNCs, or command rounds).
    pub fn cycle(&self) -> u64 {
        self.summary.syncs
    }

    /// True when a fault of `kind` is active on `node` now.
    pub fn active(&self, kind: FaultKind, node: u8) -> bool {
        let cycle = self.cycle();
        self.faults.iter().any(|f| f.kind == kind && f.node == node && cycle >= f.at_cycle)
    }

    /// The active fault of `kind` on `node`, with its parameters.
    pub fn fault_param(&self, kind: FaultKind, node: u8) -> Option<FaultSpec> {
        let cycle = self.cycle();
        self.faults.iter().copied().find(|f| f.kind == kind && f.node == node && cycle >= f.at_cycle)
    }

    /// The nodes whose one-shot `fault` (a drive error) is due now, each once.
    pub fn due_drive_faults(&mut self) -> impl Iterator<Item = u8> + '_ {
        let cycle = self.summary.syncs;
        self.faults.iter().zip(self.fault_fired.iter_mut()).filter_map(move |(f, fired)| {
            (f.kind == FaultKind::Fault && cycle >= f.at_cycle && !*fired).then(|| {
                *fired = true;
                f.node
            })
        })
    }

    /// The angle joint `i`'s encoder reports: the true one, or where it stopped
    /// while a `freeze` fault is active on `node`.
    pub fn reported_q(&mut self, i: usize, node: u8) -> f64 {
        let live = self.plant.state().q[i];
        if self.active(FaultKind::Freeze, node) {
            *self.frozen[i].get_or_insert(live)
        } else {
            live
        }
    }

    /// Start a new cycle without stepping (the drives that advance the plant as
    /// commands arrive count their rounds with it).
    pub fn begin_cycle(&mut self) {
        self.summary.syncs += 1;
    }

    /// The time since the last step, by the pacing: one period in lockstep, the
    /// wall time between steps (at most 0.1 s) in real time. Starts a new cycle.
    pub fn step_dt(&mut self, now: Instant) -> f64 {
        self.summary.syncs += 1;
        let dt = match (self.pacing, self.last_step) {
            (Pacing::Realtime, Some(last)) => (now - last).as_secs_f64().min(0.1),
            _ => self.period,
        };
        self.last_step = Some(now);
        dt
    }

    /// Joint `i`'s torque from `now`: `tau` in the plant, and `now` as when it
    /// took effect if a command set it (`command`) or it changed.
    pub fn set_torque_now(&mut self, i: usize, tau: f64, now: Instant, command: bool) {
        let before = self.plant.applied_torque()[i];
        self.plant.set_torque_now(i, tau);
        if command || self.plant.applied_torque()[i] != before {
            self.applied_at[i] = Some(now);
        }
    }

    /// Keep this cycle's truth (the newest 4096 while nobody reads them); the
    /// cycle began at `now`.
    pub fn record_truth(&mut self, counts: [i32; 2], now: Instant) {
        let st = *self.plant.state();
        if self.truth.len() < 4096 {
            let ext = self.plant.external();
            self.truth.push_back(TruthRecord {
                sync: self.summary.syncs,
                t: self.plant.time(),
                q: st.q.into(),
                qd: st.qd.into(),
                z: st.z.into(),
                tau: self.plant.applied_torque().into(),
                counts,
                disturbances: self.plant.disturbances().active_mask(),
                f_ext: ext.f_tip.into(),
                tau_ext: ext.tau.into(),
                mono_ns: now.as_nanos(),
                applied_mono_ns: self.applied_at.map(|t| t.map_or(0, Instant::as_nanos)),
                late_frames: 0,
                bus_load_percent: 0.0,
            });
        }
    }

    /// Count a cycle with torque on the arm.
    pub fn count_torque(&mut self) {
        if self.plant.applied_torque() != arm::Vec2::zeros() {
            self.summary.torque_syncs += 1;
        }
    }
}

#[cfg(test)]
mod tests;
