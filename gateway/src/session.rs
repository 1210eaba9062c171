//! One trial on a bus: boot, set-up, enable, the control cycles, the safe stop.
//!
//! Per cycle (read → update → write): SYNC out, TPDOs in until the reply deadline,
//! counts → rad, controller step, torques saturated and converted, RPDOs out, the
//! cycle's records pushed into the ring (never blocking: a full ring counts a drop).
//! Nothing in [`Session::cycle`] allocates, locks or waits on the logger.

use crate::config::Setup;
use crate::control::{step, Controller, ControllerState, InnerLoop, Measurement};
use crate::log::{CanRecord, Event, LogItem, StopReason, TimingRecord};
use crate::record::ControlRecord;
use crate::rt::{monotonic_ns, thread_cpu_ns, Pacer};
use crate::safety::Supervisor;
use crate::trial::saturate;
use arm::Vec2;
use drivers::bus::{Bus, Incoming};
use drivers::master::{Master, MasterEvent, Phase};
use drivers::Frame;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// How cycles are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Wall clock: absolute 1 kHz deadlines (hardware).
    Realtime,
    /// Next cycle as soon as the drives answered (emulator in lockstep).
    Lockstep,
}

/// How the trial ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The reason for the safe stop.
    pub reason: StopReason,
    /// Control cycles run (while enabled).
    pub control_cycles: u64,
    /// All SYNC cycles, enable and stop included.
    pub cycles: u64,
    /// Periods missed (real-time pacing).
    pub overruns: u64,
    /// Log items the ring could not take.
    pub ring_drops: u64,
    /// True when every drive reached no torque in the safe stop.
    pub stopped_cleanly: bool,
    /// The master's own error, when it failed.
    pub master_error: Option<String>,
}

/// Everything one trial needs, owned, so the loop thread can take it.
pub struct Session<B: Bus> {
    bus: B,
    master: Master,
    ctrl: Controller,
    cstate: ControllerState,
    sup: Supervisor,
    ring: rtrb::Producer<LogItem>,
    drops: u64,
    pacing: Pacing,
    period: f64,
    reply_deadline_ns: u64,
    lockstep_timeout_ns: u64,
    control_cycles_target: u64,
    control_cycles: u64,
    t0_ns: u64,
    stop_reason: Option<StopReason>,
    master_error: Option<String>,
    last_q: Vec2,
    log_can: bool,
    torque_max: [f64; 2],
    missing: u32,
    stop_after: Option<u64>,
}

/// Trial time of a monotonic instant.
fn secs(t0: u64, now: u64) -> f64 {
    now.saturating_sub(t0) as f64 * 1e-9
}

impl<B: Bus> Session<B> {
    /// A session for `setup` with `inner`, for `seconds` of control.
    pub fn new(
        setup: &Setup,
        inner: InnerLoop,
        pacing: Pacing,
        seconds: f64,
        bus: B,
        ring: rtrb::Producer<LogItem>,
    ) -> Session<B> {
        let t0_ns = monotonic_ns();
        let master = Master::new(setup.bus.clone(), &setup.drives, (setup.period * 1e6).round() as u32, t0_ns / 1000);
        Session {
            bus,
            master,
            ctrl: setup.controller(inner),
            cstate: ControllerState::default(),
            sup: Supervisor::new(setup.limits, setup.bus.missing_reply_cycles, setup.runtime.saturation_stop_cycles),
            ring,
            drops: 0,
            pacing,
            period: setup.period,
            reply_deadline_ns: setup.runtime.reply_deadline_us as u64 * 1000,
            lockstep_timeout_ns: setup.runtime.lockstep_reply_timeout_ms as u64 * 1_000_000,
            control_cycles_target: (seconds / setup.period).round() as u64,
            control_cycles: 0,
            t0_ns,
            stop_reason: None,
            master_error: None,
            last_q: setup.q0(),
            log_can: true,
            torque_max: setup.limits.torque_max,
            missing: setup.bus.missing_reply_cycles,
            stop_after: None,
        }
    }

    /// The bus (to read an in-process emulator's truth afterwards).
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// Hand one item to the logger. Real time: never wait; a full ring counts a
    /// drop. Lockstep (no deadline to keep, and faster than the logger): wait for a
    /// slot, so that a lockstep trial's log is always whole.
    fn push(&mut self, mut item: LogItem) {
        loop {
            match self.ring.push(item) {
                Ok(()) => return,
                Err(rtrb::PushError::Full(back)) if self.pacing == Pacing::Lockstep && !self.ring.is_abandoned() => {
                    item = back;
                    std::thread::sleep(Duration::from_micros(100));
                }
                Err(_) => {
                    self.drops += 1;
                    return;
                }
            }
        }
    }

    fn now_us(&self) -> u64 {
        monotonic_ns() / 1000
    }

    fn flush(&mut self) -> Result<(), StopReason> {
        while let Some(f) = self.master.poll_frame() {
            self.bus.send(&f).map_err(|_| StopReason::Bus)?;
            if self.log_can {
                self.log_frame(&f, true);
            }
        }
        Ok(())
    }

    fn log_frame(&mut self, f: &Frame, tx: bool) {
        let mut data = [0u8; 8];
        data[..f.len()].copy_from_slice(f.data());
        let t = secs(self.t0_ns, monotonic_ns());
        self.push(LogItem::Can(CanRecord { t, tx, id: f.id(), data, len: f.len() as u8 }));
    }

    fn receive(&mut self, timeout: Duration) -> Result<bool, StopReason> {
        match self.bus.recv_timeout(timeout) {
            Ok(Some(Incoming::Frame(f))) => {
                if self.log_can {
                    self.log_frame(&f, false);
                }
                self.master.handle_frame(&f, self.now_us());
                Ok(true)
            }
            Ok(Some(Incoming::BusError { .. })) => Ok(true),
            Ok(None) => Ok(false),
            Err(_) => Err(StopReason::Bus),
        }
    }

    fn events(&mut self) {
        let running = self.master.phase() == Phase::Running;
        while let Some(e) = self.master.poll_event() {
            let t = secs(self.t0_ns, monotonic_ns());
            let logged = match &e {
                MasterEvent::DriveState(node, s) => Some(Event::DriveState { node: *node, statusword: s.statusword() }),
                MasterEvent::Emcy(node, x) => Some(Event::Emcy { node: *node, code: x.code, register: x.register }),
                MasterEvent::HeartbeatLost(node) => Some(Event::HeartbeatLost { node: *node }),
                MasterEvent::Enabled => Some(Event::Enabled),
                MasterEvent::Stopped => Some(Event::Stopped),
                _ => None,
            };
            if let Some(ev) = logged {
                self.push(LogItem::Event(t, ev));
            }
            if let MasterEvent::Failed(err) = &e {
                // Set-up and enable failures only: the loop is ending, so the text may
                // be built now.
                if self.master_error.is_none() {
                    self.master_error = Some(err.to_string());
                }
            }
            if let Some(r) = self.sup.check_event(&e, running) {
                self.begin_stop(r);
            }
        }
    }

    /// Start the safe stop for `reason` (the first reason wins).
    pub fn begin_stop(&mut self, reason: StopReason) {
        if self.stop_reason.is_none() {
            self.stop_reason = Some(reason);
            let t = secs(self.t0_ns, monotonic_ns());
            self.push(LogItem::Event(t, Event::SafeStop { reason }));
            self.master.safe_stop(self.now_us());
        }
    }

    /// Boot and configure the drives (SDO set-up); returns when cycles must start.
    pub fn bring_up(&mut self, stop: &AtomicBool) -> Result<(), StopReason> {
        while matches!(self.master.phase(), Phase::Booting | Phase::Configuring) {
            self.flush()?;
            self.receive(Duration::from_millis(1))?;
            self.master.handle_timeout(self.now_us());
            self.events();
            if stop.load(Ordering::Relaxed) {
                self.begin_stop(StopReason::Signal);
            }
        }
        self.flush()?;
        match self.stop_reason {
            Some(r) if self.master.phase() == Phase::Stopped => Err(r),
            _ => Ok(()),
        }
    }

    /// One SYNC cycle, all phases (enable, control, stop); `wake_ns` is when the
    /// cycle started and `latency_ns` how late that was. Returns false when the drives
    /// are stopped and the trial is over.
    pub fn cycle(&mut self, wake_ns: u64, latency_ns: u64, overruns: u64, stop: &AtomicBool) -> bool {
        if self.master.phase() == Phase::Stopped {
            return false;
        }
        let cpu0 = thread_cpu_ns();
        if stop.load(Ordering::Relaxed) {
            self.begin_stop(StopReason::Signal);
        }
        self.master.begin_cycle();
        if let Err(r) = self.flush() {
            self.begin_stop(r);
            return false;
        }
        // Read: TPDOs until all came or the reply deadline. Lockstep waits long for
        // them, except in the safe stop (paced on the wall clock, see `run`) and once
        // a drive has missed a reply: determinism is gone then, and the misses must
        // add up to `missing_reply_cycles` before the other drive's own RPDO
        // watchdog runs out.
        let all_answering = (0..self.master.drive_count()).all(|i| self.master.missed_cycles(i) == 0);
        let deadline = match self.pacing {
            Pacing::Lockstep if self.stop_reason.is_none() && all_answering => wake_ns + self.lockstep_timeout_ns,
            _ => wake_ns + self.reply_deadline_ns,
        };
        let wait_start = monotonic_ns();
        while !self.master.replies_complete() {
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            match self.receive(Duration::from_nanos((deadline - now).min(10_000_000))) {
                Ok(true) => {}
                Ok(false) => {
                    // A long wait (lockstep, a drive not answering): keep the heartbeat
                    // consumer running, so a dead drive is named while we wait for it.
                    self.master.handle_timeout(self.now_us());
                    self.events();
                    if self.stop_reason.is_some() {
                        break;
                    }
                }
                Err(r) => {
                    self.begin_stop(r);
                    break;
                }
            }
        }
        // Frames that came with the replies (EMCY, heartbeats) are read too.
        while let Ok(true) = self.receive(Duration::ZERO) {}
        let reply_wait = monotonic_ns() - wait_start;
        self.master.handle_timeout(self.now_us());
        self.events();

        // Update: the controller, only while enabled and not stopping.
        let running = self.master.phase() == Phase::Running && self.stop_reason.is_none();
        let mut torques = [0.0f64; 2];
        if running {
            let fresh = self.master.replies_complete();
            let q = if fresh { Vec2::new(self.master.feedback(0).q, self.master.feedback(1).q) } else { self.last_q };
            self.last_q = q;
            match step(&self.ctrl, &self.cstate, &Measurement { q }) {
                Ok((out, next)) => {
                    self.cstate = next;
                    let (tau, sat) = saturate(out.tau, self.sup_limits_torque());
                    torques = tau;
                    let t = self.control_cycles as f64 * self.period;
                    let rec = ControlRecord::from_step(self.control_cycles, t, q.into(), &out, tau, sat);
                    self.push(LogItem::Control(rec));
                    if let Some(r) = self.sup.check_cycle(&self.master, &q, &out.y, sat) {
                        self.begin_stop(r);
                        torques = [0.0; 2];
                    }
                }
                Err(_) => {
                    self.begin_stop(StopReason::Singular);
                }
            }
            self.control_cycles += 1;
            if self.control_cycles >= self.control_cycles_target {
                self.begin_stop(StopReason::Completed);
            }
        } else if matches!(self.master.phase(), Phase::Enabling) {
            for i in 0..self.master.drive_count() {
                if self.master.missed_cycles(i) >= self.sup_missing() {
                    let node = self.master.units(i).node;
                    let cycles = self.master.missed_cycles(i);
                    self.begin_stop(StopReason::MissingReplies { node, cycles });
                }
            }
        } else if self.master.phase() == Phase::Stopping && self.master.cycle() > self.stop_budget() {
            // Drives that never confirm the stop: give up on the bus; they quick-stop
            // on RPDO timeout themselves.
            return false;
        }

        // Write: the RPDOs (zero torque unless running).
        let missing = self.master.end_cycle(&torques, self.now_us()).missing;
        if let Err(r) = self.flush() {
            self.begin_stop(r);
        }
        self.events();
        let done = monotonic_ns();
        let t = secs(self.t0_ns, done);
        let timing = TimingRecord {
            cycle: self.master.cycle(),
            t,
            wake_latency_us: latency_ns as f64 * 1e-3,
            work_us: (done - wake_ns) as f64 * 1e-3,
            work_cpu_us: thread_cpu_ns().saturating_sub(cpu0) as f64 * 1e-3,
            reply_wait_us: reply_wait as f64 * 1e-3,
            missing,
            overruns,
            ring_drops: self.drops,
        };
        self.push(LogItem::Timing(timing));
        self.master.phase() != Phase::Stopped
    }

    fn sup_limits_torque(&self) -> [f64; 2] {
        self.torque_max
    }

    fn sup_missing(&self) -> u32 {
        self.missing
    }

    fn stop_budget(&self) -> u64 {
        self.stop_after.unwrap_or(u64::MAX)
    }

    /// Run the whole trial: set-up, cycles paced as configured, safe stop.
    /// `progress` receives the control cycle count as it goes.
    pub fn run(mut self, stop: &AtomicBool, progress: &AtomicU64) -> (Outcome, Self) {
        let outcome_early = self.bring_up(stop).err();
        let mut overruns = 0;
        if outcome_early.is_none() {
            let period = Duration::from_secs_f64(self.period);
            let mut pacer = Pacer::new(period);
            loop {
                if self.stop_reason.is_some() && self.stop_after.is_none() {
                    self.stop_after = Some(self.master.cycle() + 500);
                    if self.pacing == Pacing::Lockstep {
                        // The stop is paced on the wall clock: the drives' and the
                        // master's timeouts are in real time, and a drive that no
                        // longer answers must not cost a lockstep wait per cycle.
                        pacer = Pacer::new(period);
                    }
                }
                let (wake, late) = match self.pacing {
                    Pacing::Lockstep if self.stop_reason.is_none() => (monotonic_ns(), 0),
                    _ => {
                        let late = pacer.wait();
                        if self.pacing == Pacing::Realtime {
                            overruns = pacer.overruns();
                        }
                        (monotonic_ns(), late)
                    }
                };
                let more = self.cycle(wake, late, overruns, stop);
                progress.store(self.control_cycles, Ordering::Relaxed);
                if !more {
                    break;
                }
            }
        }
        let outcome = Outcome {
            reason: self.stop_reason.or(outcome_early).unwrap_or(StopReason::Master),
            control_cycles: self.control_cycles,
            cycles: self.master.cycle(),
            overruns,
            ring_drops: self.drops,
            stopped_cleanly: self.master.phase() == Phase::Stopped
                && (0..self.master.drive_count())
                    .all(|i| self.master.drive_state(i).is_none_or(|s| !s.torque_enabled())),
            master_error: self.master_error.take(),
        };
        (outcome, self)
    }
}
