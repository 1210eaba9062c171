//! Two emulated CiA 402 CST drives on one bus with the arm behind them, sans-IO.
//!
//! Frames and time in, frames out; the same object runs over vcan, over the
//! in-memory bus and in tests.

use crate::faults::{FaultKind, FaultSpec, SplitMix};
use crate::plant::{Plant, PlantConfig};
use arm::{ArmParams, Vec2};
use drivers::canopen::cob;
use drivers::device::{profile, CstDevice, DeviceConfig, DeviceEvent, DriveObjects, Identity};
use drivers::eds::Eds;
use drivers::eds::EdsError;
use drivers::time::{Duration, Instant};
use drivers::units::JointUnits;
use drivers::Frame;
use serde::Serialize;
use std::collections::VecDeque;

/// How the physics advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Every SYNC advances exactly one period: deterministic on any machine.
    Lockstep,
    /// The physics follows the time between SYNCs (microsecond clock passed in).
    Realtime,
}

/// Everything the emulator needs.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    /// The arm.
    pub arm: ArmParams,
    /// The plant's truth.
    pub plant: PlantConfig,
    /// The drives: node ids, rated torques, direction, offsets. Each drive's
    /// encoder resolution is the plant's (`plant.counts_per_rev`).
    pub drives: [JointUnits; 2],
    /// Nominal period, s.
    pub period: f64,
    /// Lockstep or real time.
    pub pacing: Pacing,
    /// The data sheet each drive serves (see [`EmulatorConfig::generic_profiles`]).
    pub profiles: [Eds; 2],
    /// A manufacturer-specific watchdog no standard drive has unless configured:
    /// quick stop after this many SYNCs without an RPDO (0 = off).
    pub vendor_rpdo_watchdog_syncs: u32,
    /// The same watchdog on the drive's own clock, ms (0 = off): it fires also when
    /// the master dies and SYNCs stop.
    pub vendor_rpdo_watchdog_ms: u64,
    /// Each SDO reply leaves this many ms after its request (0 = at once).
    pub sdo_reply_delay_ms: u64,
    /// Faults to inject.
    pub faults: Vec<FaultSpec>,
    /// Seed of the fault generator.
    pub seed: u64,
}

impl EmulatorConfig {
    /// The built-in generic profile for both drives.
    pub fn generic_profiles() -> [Eds; 2] {
        [profile::generic(), profile::generic()]
    }

    /// The emulator a `sim_drive` set-up file describes: its drives, profiles and
    /// `[sim]`, `[[faults]]` sections, paced as `pacing`.
    pub fn from_setup(setup: &crate::config::SimSetup, pacing: Pacing) -> EmulatorConfig {
        let sim = &setup.sections.sim;
        let profile = |i: usize| setup.profiles.get(i).cloned().unwrap_or_else(profile::generic);
        EmulatorConfig {
            arm: setup.arm,
            plant: setup.sections.plant,
            drives: [setup.drives[0], setup.drives[1]],
            period: setup.period,
            pacing,
            profiles: [profile(0), profile(1)],
            vendor_rpdo_watchdog_syncs: sim.vendor_rpdo_watchdog_syncs,
            vendor_rpdo_watchdog_ms: sim.vendor_rpdo_watchdog_ms,
            sdo_reply_delay_ms: sim.sdo_reply_delay_ms,
            faults: setup.sections.faults.clone(),
            seed: sim.seed,
        }
    }
}

/// What the emulator did, for its log and for tests.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Summary {
    /// SYNCs handled.
    pub syncs: u64,
    /// Simulated time, s.
    pub sim_time: f64,
    /// Frames sent (after faults).
    pub sent: u64,
    /// Frames a fault swallowed.
    pub dropped: u64,
    /// Frames received.
    pub received: u64,
    /// Frames addressed to a drive that it found malformed.
    pub bad_frames: u64,
    /// SYNCs with torque applied on at least one joint.
    pub torque_syncs: u64,
    /// True joint angles at the end, rad.
    pub q: [f64; 2],
    /// True joint velocities at the end, rad/s.
    pub qd: [f64; 2],
    /// Torque acting at the end, N·m.
    pub tau: [f64; 2],
    /// Connection losses the drives noticed (heartbeat, RPDO deadline, watchdog).
    pub comm_losses: u64,
}

/// The plant's truth at one SYNC: what the arm really did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TruthRecord {
    /// SYNC number (1 = first).
    pub sync: u64,
    /// Simulated time, s.
    pub t: f64,
    /// True angles, rad.
    pub q: [f64; 2],
    /// True velocities, rad/s.
    pub qd: [f64; 2],
    /// Friction state z.
    pub z: [f64; 2],
    /// Torque latched at this SYNC for the coming period, N·m.
    pub tau: [f64; 2],
    /// Encoder counts sent in the TPDOs.
    pub counts: [i32; 2],
}

/// The two drives and the arm.
pub struct Emulator {
    cfg: EmulatorConfig,
    plant: Plant,
    devices: [CstDevice; 2],
    units: [JointUnits; 2],
    rng: SplitMix,
    last_sync: Option<Instant>,
    frozen: [Option<i32>; 2],
    fault_fired: Vec<bool>,
    delayed: VecDeque<(u64, u8, Frame)>,
    out: VecDeque<Frame>,
    events: VecDeque<(u8, DeviceEvent)>,
    truth: VecDeque<TruthRecord>,
    summary: Summary,
}

impl Emulator {
    /// Two drives that have just powered up (boot-up messages queued). The
    /// profiles must be servable (a [`crate::config::SimSetup`] checked them when
    /// it read the file; see [`Emulator::try_new`] otherwise).
    pub fn new(cfg: EmulatorConfig) -> Emulator {
        Emulator::try_new(cfg).unwrap_or_else(|e| panic!("a drive's profile cannot be served: {e}"))
    }

    /// Two drives that have just powered up, or why a drive's profile cannot be
    /// served (naming the data sheet and line).
    pub fn try_new(cfg: EmulatorConfig) -> Result<Emulator, EdsError> {
        let units = [0, 1].map(|i| JointUnits { counts_per_rev: cfg.plant.counts_per_rev[i], ..cfg.drives[i] });
        let device_cfg = DeviceConfig {
            vendor_rpdo_watchdog_syncs: cfg.vendor_rpdo_watchdog_syncs,
            vendor_rpdo_watchdog: Duration::from_millis(cfg.vendor_rpdo_watchdog_ms),
            sdo_reply_delay: Duration::from_millis(cfg.sdo_reply_delay_ms),
        };
        let mut devices = Vec::with_capacity(2);
        for i in 0..2 {
            let u = &cfg.drives[i];
            let identity = Identity {
                vendor_id: 0x0000_05A1,
                product_code: 0x0000_0402,
                revision: 0x0001_0000,
                serial: 1000 + u.node as u32,
                name: format!("sim_drive CST axis {} (node {})", i + 1, u.node),
            };
            let od = DriveObjects::from_eds(&cfg.profiles[i], u.node, &identity, u.rated_torque_mnm)?;
            devices.push(CstDevice::new(od, device_cfg));
        }
        let devices: [CstDevice; 2] = devices.try_into().unwrap_or_else(|_| unreachable!("two drives"));
        let plant = Plant::new(cfg.arm, &cfg.plant, cfg.period);
        let mut e = Emulator {
            rng: SplitMix::new(cfg.seed),
            fault_fired: vec![false; cfg.faults.len()],
            cfg,
            plant,
            devices,
            units,
            last_sync: None,
            frozen: [None; 2],
            delayed: VecDeque::with_capacity(64),
            out: VecDeque::with_capacity(64),
            events: VecDeque::with_capacity(16),
            truth: VecDeque::with_capacity(16),
            summary: Summary::default(),
        };
        e.set_feedback();
        e.collect(false);
        Ok(e)
    }

    /// The plant (truth).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// A drive, by index (config order).
    pub fn device(&self, i: usize) -> &CstDevice {
        &self.devices[i]
    }

    /// What happened so far.
    pub fn summary(&self) -> Summary {
        let mut s = self.summary;
        let st = self.plant.state();
        s.q = st.q.into();
        s.qd = st.qd.into();
        s.tau = self.plant.applied_torque().into();
        s.sim_time = self.plant.time();
        s.bad_frames = self.devices.iter().map(|d| d.counters().bad_frames).sum();
        s
    }

    /// Next frame to put on the bus.
    pub fn poll_frame(&mut self) -> Option<Frame> {
        let f = self.out.pop_front();
        if f.is_some() {
            self.summary.sent += 1;
        }
        f
    }

    /// Next truth record (one per SYNC), for the emulator's own log.
    pub fn poll_truth(&mut self) -> Option<TruthRecord> {
        self.truth.pop_front()
    }

    fn active(&self, kind: FaultKind, node: u8) -> bool {
        let cycle = self.summary.syncs;
        self.cfg.faults.iter().any(|f| f.kind == kind && f.node == node && cycle >= f.at_cycle)
    }

    fn fault_param(&self, kind: FaultKind, node: u8) -> Option<FaultSpec> {
        let cycle = self.summary.syncs;
        self.cfg.faults.iter().copied().find(|f| f.kind == kind && f.node == node && cycle >= f.at_cycle)
    }

    /// The next connection loss a drive noticed: (node, event), for the
    /// emulator's log. Each is a [`DeviceEvent::CommunicationLost`].
    pub fn poll_event(&mut self) -> Option<(u8, DeviceEvent)> {
        self.events.pop_front()
    }

    /// Take the drives' events: a connection loss whose action stops the torque
    /// takes the torque off the arm at once (the drive's power stage is off, or
    /// its quick stop has begun), not only at the next SYNC, which may never come.
    fn drain_events(&mut self) {
        for i in 0..2 {
            while let Some(e) = self.devices[i].poll_event() {
                if let DeviceEvent::CommunicationLost { action, .. } = e {
                    self.summary.comm_losses += 1;
                    if action.stops_torque() {
                        self.plant.cut_torque(i);
                    }
                    if self.events.len() < 1024 {
                        self.events.push_back((self.devices[i].node(), e));
                    }
                }
            }
        }
    }

    /// Move the devices' frames to the bus, through the active faults.
    fn collect(&mut self, at_sync: bool) {
        self.drain_events();
        let cycle = self.summary.syncs;
        if at_sync {
            // Release TPDOs whose delay has run out, before this SYNC's own.
            while let Some(&(due, _, f)) = self.delayed.front() {
                if due > cycle {
                    break;
                }
                self.delayed.pop_front();
                self.out.push_back(f);
            }
        }
        for i in 0..2 {
            let node = self.devices[i].node();
            while let Some(f) = self.devices[i].poll_frame() {
                if self.active(FaultKind::Silent, node)
                    || (self.active(FaultKind::NoHeartbeat, node)
                        // Heartbeats stop; the boot-up message (state 0x00) still goes out.
                        && f.id() == cob::HEARTBEAT + node as u16
                        && f.data() != [0])
                {
                    self.summary.dropped += 1;
                    continue;
                }
                if let Some(d) = self.fault_param(FaultKind::Drop, node) {
                    if self.rng.next_f64() < d.fraction {
                        self.summary.dropped += 1;
                        continue;
                    }
                }
                if let Some(d) = self.fault_param(FaultKind::Delay, node) {
                    if f.id() == cob::TPDO[0] + node as u16 {
                        self.delayed.push_back((cycle + d.cycles as u64, node, f));
                        continue;
                    }
                }
                self.out.push_back(f);
            }
        }
    }

    fn set_feedback(&mut self) -> [i32; 2] {
        let st = *self.plant.state();
        let tau = self.plant.applied_torque();
        let mut counts = [0i32; 2];
        for i in 0..2 {
            let u = &self.units[i];
            let live = u.rad_to_counts(st.q[i]);
            let c = if self.active(FaultKind::Freeze, self.devices[i].node()) {
                *self.frozen[i].get_or_insert(live)
            } else {
                live
            };
            counts[i] = c;
            let vel = (u.direction as f64 * st.qd[i] * u.counts_per_rev as f64 / std::f64::consts::TAU).round();
            let (tq, _) = u.torque_to_permille(tau[i]);
            self.devices[i].set_feedback(c, vel.clamp(i32::MIN as f64, i32::MAX as f64) as i32, tq);
        }
        counts
    }

    /// Feed one frame from the bus at time `now`.
    pub fn handle_frame(&mut self, f: &Frame, now: Instant) {
        self.summary.received += 1;
        let mut sync = false;
        for i in 0..2 {
            if self.active(FaultKind::Silent, self.devices[i].node()) {
                continue; // a cut cable hears nothing either
            }
            sync |= self.devices[i].handle_frame(f, now);
        }
        if sync {
            self.on_sync(now);
        }
        self.collect(sync);
    }

    /// A SYNC: advance the physics over the period that ended with the torque that
    /// acted in it, latch each drive's new target torque, sample the encoders, and
    /// send the TPDOs.
    fn on_sync(&mut self, now: Instant) {
        self.summary.syncs += 1;
        let cycle = self.summary.syncs;
        for (k, f) in self.cfg.faults.iter().enumerate() {
            if f.kind == FaultKind::Fault && cycle >= f.at_cycle && !self.fault_fired[k] {
                self.fault_fired[k] = true;
                if let Some(d) = self.devices.iter_mut().find(|d| d.node() == f.node) {
                    d.inject_fault(drivers::canopen::emcy::DEVICE_SPECIFIC);
                }
            }
        }
        let mut tau = Vec2::zeros();
        for i in 0..2 {
            // A drive outside operation enabled gives 0 (no torque), as a real one.
            let permille = self.devices[i].on_sync();
            tau[i] = self.units[i].permille_to_torque(permille);
        }
        let dt = match (self.cfg.pacing, self.last_sync) {
            (Pacing::Realtime, Some(last)) => (now - last).as_secs_f64().min(0.1),
            _ => self.cfg.period,
        };
        self.last_sync = Some(now);
        self.plant.command_torque(tau);
        self.plant.on_sync_after(dt);
        if self.plant.applied_torque() != Vec2::zeros() {
            self.summary.torque_syncs += 1;
        }
        let counts = self.set_feedback();
        for d in &mut self.devices {
            d.transmit_tpdos();
        }
        let st = *self.plant.state();
        if self.truth.len() < 4096 {
            self.truth.push_back(TruthRecord {
                sync: cycle,
                t: self.plant.time(),
                q: st.q.into(),
                qd: st.qd.into(),
                z: st.z.into(),
                tau: self.plant.applied_torque().into(),
                counts,
            });
        }
    }

    /// Heartbeats due at `now`.
    pub fn handle_timeout(&mut self, now: Instant) {
        for d in &mut self.devices {
            d.handle_timeout(now);
        }
        self.collect(false);
    }

    /// When a drive next needs [`Emulator::handle_timeout`] (heartbeats, delayed
    /// SDO replies, heartbeat consumers, RPDO deadlines, watchdogs).
    pub fn next_deadline(&self) -> Option<Instant> {
        self.devices.iter().filter_map(|d| d.next_deadline()).min()
    }

    /// When the next delayed SDO reply is due, if one waits.
    pub fn next_sdo_reply(&self) -> Option<Instant> {
        self.devices.iter().filter_map(|d| d.next_sdo_reply()).min()
    }
}

/// The emulator as the device side of a [`drivers::rig::Rig`], reached directly.
impl drivers::rig::Devices for Emulator {
    fn handle_frame(&mut self, f: &Frame, now: Instant) {
        Emulator::handle_frame(self, f, now);
    }

    fn handle_timeout(&mut self, now: Instant) {
        Emulator::handle_timeout(self, now);
    }

    fn poll_frame(&mut self) -> Option<Frame> {
        Emulator::poll_frame(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::PlantConfig;
    use arm::{DahlParams, FrictionModel};
    use drivers::drive::DriveEvent;
    use drivers::master::{BusConfig, Master};
    use drivers::rig::{Clock, Limits, Rig, Run};

    const PERIOD: Duration = Duration::from_micros(1000);

    fn config(faults: Vec<FaultSpec>) -> EmulatorConfig {
        let unit = |node, counts_per_rev, rated_torque_mnm| JointUnits {
            node,
            counts_per_rev,
            rated_torque_mnm,
            direction: 1,
            zero_offset_counts: 0,
        };
        EmulatorConfig {
            arm: ArmParams::CICESE,
            plant: PlantConfig {
                friction: FrictionModel::Dahl(DahlParams {
                    fv: [2.288, 0.175],
                    fc: [7.17, 1.734],
                    sigma0: [72.0, 17.0],
                }),
                substeps: 10,
                counts_per_rev: [1_024_000, 655_360],
                torque_limit: [200.0, 15.0],
                q0_deg: [60.0, 100.0],
            },
            drives: [unit(1, 1_024_000, 50_000), unit(2, 655_360, 5_000)],
            period: PERIOD.as_secs_f64(),
            pacing: Pacing::Lockstep,
            profiles: EmulatorConfig::generic_profiles(),
            vendor_rpdo_watchdog_syncs: 0,
            vendor_rpdo_watchdog_ms: 0,
            sdo_reply_delay_ms: 0,
            faults,
            seed: 1,
        }
    }

    fn bus() -> BusConfig {
        BusConfig {
            protocol: "cia402".into(),
            iface: "direct".into(),
            bitrate: 1_000_000,
            sdo_timeout_ms: 100,
            boot_timeout_ms: 3000,
            enable_step_timeout_ms: 200,
            heartbeat_ms: 100,
            heartbeat_timeout_ms: 350,
            missing_reply_cycles: 5,
            vendor_id: Some(0x0000_05A1),
            ..drivers::rig::fixture::bus_config()
        }
    }

    /// The master against the emulator, reached directly on the virtual clock,
    /// holding the arm against gravity.
    fn run(cycles: u64, faults: Vec<FaultSpec>) -> (Run, Summary) {
        let cfg = config(faults);
        let clock = Clock::virtual_time(PERIOD);
        let master = Master::new(bus(), &cfg.drives, PERIOD, clock.now());
        let limits = Limits { missing_reply_cycles: bus().missing_reply_cycles, ..Limits::default() };
        let mut rig = Rig::direct(master, Emulator::new(cfg), clock).with_limits(limits);
        let hold = |fb: &[drivers::drive::JointFeedback], tau: &mut [f64]| {
            let g = arm::gravity(&ArmParams::CICESE, &Vec2::new(fb[0].q, fb[1].q));
            tau.copy_from_slice(&[g[0], g[1]]);
        };
        let run = rig.run(cycles, hold, |_| false).expect("direct link");
        (run, rig.devices().summary())
    }

    #[test]
    fn a_rig_runs_the_master_against_the_emulator_deterministically() {
        let (run, summary) = run(500, Vec::new());
        assert_eq!(run.phase, drivers::drive::Phase::Stopped, "{:?}", run.events);
        assert_eq!((run.feedback.len(), run.missing_cycles, run.stop_cycle), (500, 0, None));
        assert!(run.events.contains(&DriveEvent::Enabled) && run.events.contains(&DriveEvent::Stopped));
        assert_eq!(summary.syncs, run.cycles, "one SYNC per cycle");
        assert!(summary.torque_syncs >= 499, "gravity compensation went through: {summary:?}");
        // Held: the arm stays near its initial posture.
        let last = run.feedback.last().unwrap();
        assert!((last[0].q - 60f64.to_radians()).abs() < 0.05, "{last:?}");
        assert_eq!(run, self::run(500, Vec::new()).0);
    }

    #[test]
    fn a_silent_drive_stops_the_rigs_run() {
        let silent = FaultSpec { kind: FaultKind::Silent, node: 1, at_cycle: 200, fraction: 0.0, cycles: 0 };
        let (run, _) = run(2000, vec![silent]);
        let stop = run.stop_cycle.unwrap_or_else(|| panic!("no stop: {:?}", run.events));
        assert!((200..220).contains(&stop), "{stop}");
        assert!(run.missing_cycles >= 5);
    }

    fn ms(t: u64) -> Instant {
        Instant::from_micros(t * 1000)
    }

    /// Node 1 consumes node 127's heartbeat (0x1016 sub 1 = 127, 100 ms) and is
    /// enabled with 1000 ‰ (50 N·m); the heartbeat stops: EMCY 0x8130, the
    /// 0x6007 quick stop, and the arm has no torque from that moment, not from a
    /// SYNC that a dead master never sends.
    #[test]
    fn a_lost_master_heartbeat_takes_the_torque_off_at_once() {
        let mut e = Emulator::new(config(Vec::new()));
        let send = |e: &mut Emulator, f: &str, t: Instant| e.handle_frame(&Frame::parse(f).unwrap(), t);
        send(&mut e, "601#2F6060000A000000", ms(0));
        send(&mut e, "601#2316100164007F00", ms(0));
        send(&mut e, "000#0100", ms(0));
        for cw in ["06", "07", "0F"] {
            send(&mut e, &format!("201#{cw}00E803"), ms(0));
            send(&mut e, "080#", ms(0));
        }
        send(&mut e, "080#", ms(1));
        assert_eq!(e.plant().applied_torque()[0], 50.0);
        while e.poll_frame().is_some() {}
        send(&mut e, "77F#05", ms(10));
        e.handle_timeout(ms(110));
        assert_eq!(e.poll_event(), None, "in time");
        e.handle_timeout(ms(111));
        assert_eq!(e.plant().applied_torque()[0], 0.0);
        let lost = drivers::device::DeviceEvent::CommunicationLost {
            cause: drivers::device::CommLoss::Heartbeat { producer: 127 },
            action: drivers::device::LossAction::QuickStop,
        };
        assert_eq!(e.poll_event(), Some((1, lost)));
        assert_eq!(e.poll_frame().map(|f| f.to_string()).as_deref(), Some("081#3081110000000000"));
        assert_eq!((e.summary().comm_losses, e.device(0).power_state()), (1, drivers::cia402::State::QuickStopActive));
    }

    /// `sdo_reply_delay_ms`: the reply comes that late, on the wall clock, also
    /// through the in-process bus.
    #[test]
    fn sdo_replies_come_after_the_configured_delay() {
        use drivers::bus::{Bus, Incoming};
        let mut cfg = config(Vec::new());
        cfg.sdo_reply_delay_ms = 20;
        let mut b = crate::direct::DirectBus::new(cfg);
        while b.recv_timeout(Duration::ZERO).unwrap().is_some() {}
        let start = std::time::Instant::now();
        b.send(&drivers::canopen::sdo::upload_request(1, 0x1000, 0)).unwrap();
        assert_eq!(b.recv_timeout(Duration::ZERO).unwrap(), None, "not yet");
        let reply = b.recv_timeout(Duration::from_millis(2000)).unwrap();
        assert!(start.elapsed() >= std::time::Duration::from_millis(20));
        assert!(matches!(reply, Some(Incoming::Frame(f)) if f.to_string() == "581#4300100092010200"), "{reply:?}");
    }
}
