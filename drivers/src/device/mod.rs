//! A CiA 402 drive in cyclic synchronous torque mode, device side, sans-IO.
//!
//! The node composes the CiA 301 objects (NMT slave, SDO server, SYNC consumer,
//! heartbeat producer, EMCY, PDOs) and the CiA 402 power state machine around a
//! [`DriveObjects`] dictionary. Physics stays outside: on each SYNC the owner asks
//! [`CstDevice::on_sync`] for the torque to apply and feeds back the encoder with
//! [`CstDevice::set_feedback`] before [`CstDevice::transmit_tpdos`].

pub mod objects;

/// The emulator's own dictionary as a CiA 306 EDS: the built-in generic profile.
pub const GENERIC_EDS: &str = include_str!("generic.eds");

use crate::canopen::emcy::{self, Emcy};
use crate::canopen::heartbeat::HeartbeatProducer;
use crate::canopen::nmt::{NmtAction, NmtSlave, NmtState};
use crate::canopen::sdo::SdoServer;
use crate::canopen::sync::SyncConsumer;
use crate::canopen::{cob, DecodeError};
use crate::cia402::{PowerStateMachine, State};
use crate::time::{Duration, Instant};
use crate::Frame;
pub use objects::{DriveObjects, Identity, DEVICE_TYPE_SERVO, MODE_CST};
use std::collections::VecDeque;

/// Error register 0x1001 bits.
const ERR_GENERIC: u8 = 0x01;
const ERR_COMMUNICATION: u8 = 0x10;

/// What the device noticed, for its owner's log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceEvent {
    /// NMT state changed.
    Nmt(NmtState),
    /// CiA 402 state changed.
    Power(State),
    /// An EMCY was sent.
    Emcy(u16),
    /// A frame addressed to this node was malformed and ignored.
    BadFrame(u16),
}

/// Counters of what the device ignored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeviceCounters {
    /// Malformed frames addressed to this node (wrong DLC, bad values).
    pub bad_frames: u64,
    /// RPDOs received outside NMT operational (ignored, per CiA 301).
    pub rpdo_not_operational: u64,
    /// SYNCs after which no RPDO had arrived.
    pub rpdo_missed_syncs: u64,
}

/// Behaviour settings of the emulated drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceConfig {
    /// Quick stop (and EMCY 0x8250) after this many SYNCs without an RPDO while
    /// operation enabled; 0 disables the watchdog.
    pub rpdo_timeout_syncs: u32,
    /// Quick stop (and EMCY 0x8250) after this much wall-clock time without an RPDO
    /// while operation enabled; zero disables it. SYNCs count time only while a
    /// master sends them: when the master dies, SYNCs stop too, and a real drive's
    /// communication watchdog still runs on its own clock.
    pub rpdo_timeout: Duration,
}

/// One emulated CiA 402 CST drive node.
#[derive(Debug, Clone)]
pub struct CstDevice {
    cfg: DeviceConfig,
    od: DriveObjects,
    power_on: DriveObjects,
    nmt: NmtSlave,
    sdo: SdoServer,
    power: PowerStateMachine,
    heartbeat: HeartbeatProducer,
    rpdo_since_sync: bool,
    last_rpdo: Instant,
    missed_syncs: u32,
    sync_count: u32,
    out: VecDeque<Frame>,
    events: VecDeque<DeviceEvent>,
    counters: DeviceCounters,
}

impl CstDevice {
    /// A drive that has just powered up: its boot-up message is queued.
    pub fn new(od: DriveObjects, cfg: DeviceConfig) -> CstDevice {
        let node = od.node;
        let mut d = CstDevice {
            cfg,
            power_on: od.clone(),
            od,
            nmt: NmtSlave::new(node),
            sdo: SdoServer::new(node),
            power: PowerStateMachine::new(),
            heartbeat: HeartbeatProducer::new(node, 0),
            rpdo_since_sync: false,
            last_rpdo: Instant::ZERO,
            missed_syncs: 0,
            sync_count: 0,
            out: VecDeque::with_capacity(64),
            events: VecDeque::with_capacity(64),
            counters: DeviceCounters::default(),
        };
        d.boot();
        d
    }

    fn boot(&mut self) {
        self.nmt = NmtSlave::new(self.od.node);
        self.heartbeat.set_period_ms(self.od.heartbeat_ms);
        self.out.push_back(self.nmt.boot_up_frame());
        self.events.push_back(DeviceEvent::Nmt(NmtState::PreOperational));
        self.sync_power();
    }

    /// Node id.
    pub fn node(&self) -> u8 {
        self.od.node
    }

    /// The object dictionary.
    pub fn objects(&self) -> &DriveObjects {
        &self.od
    }

    /// NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt.state()
    }

    /// CiA 402 state.
    pub fn power_state(&self) -> State {
        self.power.state()
    }

    /// Ignored-input counters.
    pub fn counters(&self) -> DeviceCounters {
        self.counters
    }

    /// Next frame to transmit.
    pub fn poll_frame(&mut self) -> Option<Frame> {
        self.out.pop_front()
    }

    /// Next event.
    pub fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.events.pop_front()
    }

    fn sync_power(&mut self) {
        let sw = self.power.statusword();
        if sw != self.od.statusword {
            self.od.statusword = sw;
            self.events.push_back(DeviceEvent::Power(self.power.state()));
        }
    }

    fn bad(&mut self, id: u16) {
        self.counters.bad_frames += 1;
        self.events.push_back(DeviceEvent::BadFrame(id));
    }

    /// Send an EMCY with `code`, setting the error register bits `reg` (bit 0,
    /// generic error, is set with any error, as CiA 301 requires).
    pub fn emergency(&mut self, code: u16, reg: u8) {
        self.od.error_register |= reg | ERR_GENERIC;
        let e = Emcy { code, register: self.od.error_register, manufacturer: [0; 5] };
        self.out.push_back(e.encode(self.od.node));
        self.events.push_back(DeviceEvent::Emcy(code));
    }

    /// A drive fault (CiA 402 transition 13): EMCY, then fault reaction → fault.
    pub fn inject_fault(&mut self, code: u16) {
        self.power.fault();
        self.sync_power();
        self.emergency(code, ERR_GENERIC);
    }

    /// Feed one received frame. Returns `true` for a SYNC: the owner must then run
    /// [`CstDevice::on_sync`], update the physics and [`CstDevice::transmit_tpdos`].
    pub fn handle_frame(&mut self, f: &Frame, now: Instant) -> bool {
        let node = self.od.node;
        let id = f.id();
        if id == cob::NMT {
            match self.nmt.handle_frame(f) {
                Ok(NmtAction::None) => {}
                Ok(NmtAction::ResetNode) => {
                    self.od = self.power_on.clone();
                    self.power = PowerStateMachine::new();
                    self.boot();
                }
                Ok(NmtAction::ResetCommunication) => {
                    let keep = self.od.clone();
                    self.od = DriveObjects { identity: keep.identity.clone(), ..self.power_on.clone() };
                    // Application objects (0x6000+) survive a communication reset.
                    self.od.mode = keep.mode;
                    self.od.target_torque = keep.target_torque;
                    self.od.controlword = keep.controlword;
                    self.od.position = keep.position;
                    self.boot();
                }
                Err(_) => self.bad(id),
            }
            self.events.push_back(DeviceEvent::Nmt(self.nmt.state()));
            return false;
        }
        if self.nmt.state() == NmtState::Stopped {
            return false; // only NMT is served while stopped
        }
        if id == cob::SDO_RX + node as u16 {
            if let Some(reply) = self.sdo.handle_frame(f, &mut self.od) {
                self.out.push_back(reply);
            }
            if self.od.controlword_written {
                self.od.controlword_written = false;
                self.power.handle_controlword(self.od.controlword);
                self.sync_power();
            }
            if self.heartbeat.period_ms() != self.od.heartbeat_ms {
                self.heartbeat.set_period_ms(self.od.heartbeat_ms);
            }
            return false;
        }
        match SyncConsumer::new(self.od.sync_cob_id as u16).handle_frame(f) {
            Ok(Some(_)) => return self.nmt.state() == NmtState::Operational,
            Ok(None) => {}
            Err(DecodeError::Dlc { .. } | DecodeError::Value { .. } | DecodeError::WrongId(_)) => {
                self.bad(id);
                return false;
            }
        }
        for n in 0..4 {
            let p = self.od.rpdo[n];
            if !p.comm.is_valid() || p.comm.id() != id {
                continue;
            }
            if self.nmt.state() != NmtState::Operational {
                self.counters.rpdo_not_operational += 1;
                return false;
            }
            let mut values = [(0u16, 0u32); 8];
            let mut k = 0;
            let r = p.mapping().unpack(f, |e, v| {
                values[k] = (e.index, v);
                k += 1;
            });
            if r.is_err() {
                self.bad(id);
                self.emergency(emcy::PDO_LENGTH, ERR_COMMUNICATION);
                return false;
            }
            for (index, v) in &values[..k] {
                match index {
                    0x6040 => {
                        self.od.controlword = *v as u16;
                        self.power.handle_controlword(*v as u16);
                    }
                    0x6071 => self.od.target_torque = *v as u16 as i16,
                    0x6060 if *v as u8 as i8 == MODE_CST => self.od.mode = MODE_CST,
                    _ => {}
                }
            }
            self.rpdo_since_sync = true;
            self.last_rpdo = now;
            self.sync_power();
        }
        false
    }

    /// At a SYNC: finish pending state reactions, run the RPDO watchdog, and return
    /// the target torque (per-mille) that takes effect for the coming period: the
    /// last RPDO's, or zero unless operation enabled.
    pub fn on_sync(&mut self) -> i16 {
        self.sync_count = self.sync_count.wrapping_add(1);
        // Reactions that take one cycle on a real drive.
        self.power.fault_reaction_complete();
        self.power.quick_stop_complete();
        if self.rpdo_since_sync {
            self.missed_syncs = 0;
        } else {
            self.missed_syncs += 1;
            self.counters.rpdo_missed_syncs += 1;
            let limit = self.cfg.rpdo_timeout_syncs;
            if limit > 0 && self.missed_syncs == limit && self.power.state() == State::OperationEnabled {
                self.power.handle_controlword(crate::cia402::controlword::QUICK_STOP);
                self.emergency(emcy::RPDO_TIMEOUT, ERR_COMMUNICATION);
            }
        }
        self.rpdo_since_sync = false;
        self.sync_power();
        if self.power.state().torque_enabled() && self.od.mode == MODE_CST {
            self.od.target_torque
        } else {
            0
        }
    }

    /// Set the process values the next TPDOs carry.
    pub fn set_feedback(&mut self, position: i32, velocity: i32, torque_actual: i16) {
        self.od.position = position;
        self.od.velocity = velocity;
        self.od.torque_actual = torque_actual;
    }

    /// Queue the synchronous TPDOs due at this SYNC (operational only).
    pub fn transmit_tpdos(&mut self) {
        if self.nmt.state() != NmtState::Operational {
            return;
        }
        for n in 0..4 {
            let p = self.od.tpdo[n];
            let t = p.comm.transmission as u32;
            if !p.comm.is_valid() || p.count == 0 || t == 0 || t > 240 || !self.sync_count.is_multiple_of(t) {
                continue;
            }
            let od = &self.od;
            self.out.push_back(p.mapping().pack(p.comm.id(), |e| od.pdo_value(e.index)));
        }
    }

    /// Heartbeat due at `now`, if any.
    pub fn handle_timeout(&mut self, now: Instant) {
        if let Some(f) = self.heartbeat.poll(now, self.nmt.state()) {
            self.out.push_back(f);
        }
        let limit = self.cfg.rpdo_timeout;
        if !limit.is_zero() && self.power.state() == State::OperationEnabled && now - self.last_rpdo > limit {
            self.power.handle_controlword(crate::cia402::controlword::QUICK_STOP);
            self.emergency(emcy::RPDO_TIMEOUT, ERR_COMMUNICATION);
        }
    }

    /// When the heartbeat or the RPDO watchdog is next due.
    pub fn next_deadline(&self) -> Option<Instant> {
        let watchdog = (!self.cfg.rpdo_timeout.is_zero() && self.power.state() == State::OperationEnabled)
            .then(|| self.last_rpdo + self.cfg.rpdo_timeout + Duration::from_nanos(1));
        match (self.heartbeat.next_deadline(), watchdog) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}
