//! Two CiA 402 drives in cyclic synchronous torque mode: the plant advances at
//! each SYNC, the torque the drive latched acts for the coming period, and the
//! encoder counts sampled at the SYNC go out in the TPDOs.

use super::{Core, FrameClass};
use drivers::canopen::cob;
use drivers::device::{CstDevice, DeviceConfig, DeviceEvent, DriveObjects, Identity};
use drivers::eds::{Eds, EdsError};
use drivers::time::{Duration, Instant};
use drivers::units::JointUnits;
use drivers::Frame;

/// The CiA 402 drives of an emulator: their units, data sheets and the
/// emulator's options beyond the standard.
#[derive(Debug, Clone, PartialEq)]
pub struct CiaDrives {
    /// Node ids, rated torques, direction, offsets. Each drive's encoder
    /// resolution is the plant's (`plant.counts_per_rev`).
    pub units: [JointUnits; 2],
    /// The data sheet each drive serves.
    pub profiles: [Eds; 2],
    /// A manufacturer-specific watchdog no standard drive has unless configured:
    /// quick stop after this many SYNCs without an RPDO (0 = off).
    pub vendor_rpdo_watchdog_syncs: u32,
    /// The same watchdog on the drive's own clock, ms (0 = off): it fires also when
    /// the master dies and SYNCs stop.
    pub vendor_rpdo_watchdog_ms: u64,
    /// Each SDO reply leaves this many ms after its request (0 = at once).
    pub sdo_reply_delay_ms: u64,
}

/// The two devices.
pub struct CiaFront {
    devices: [CstDevice; 2],
    units: [JointUnits; 2],
}

impl CiaFront {
    /// Two drives that have just powered up (boot-up messages queued), each with
    /// the plant's encoder resolution.
    pub fn new(d: &CiaDrives, counts_per_rev: [u32; 2]) -> Result<CiaFront, EdsError> {
        let units = [0, 1].map(|i| JointUnits { counts_per_rev: counts_per_rev[i], ..d.units[i] });
        let device_cfg = DeviceConfig {
            vendor_rpdo_watchdog_syncs: d.vendor_rpdo_watchdog_syncs,
            vendor_rpdo_watchdog: Duration::from_millis(d.vendor_rpdo_watchdog_ms),
            sdo_reply_delay: Duration::from_millis(d.sdo_reply_delay_ms),
        };
        let mut devices = Vec::with_capacity(2);
        for i in 0..2 {
            let u = &d.units[i];
            let identity = Identity {
                vendor_id: 0x0000_05A1,
                product_code: 0x0000_0402,
                revision: 0x0001_0000,
                serial: 1000 + u.node as u32,
                name: format!("sim_drive CST axis {} (node {})", i + 1, u.node),
            };
            let od = DriveObjects::from_eds(&d.profiles[i], u.node, &identity, u.rated_torque_mnm)?;
            devices.push(CstDevice::new(od, device_cfg));
        }
        let devices: [CstDevice; 2] = devices.try_into().unwrap_or_else(|_| unreachable!("two drives"));
        Ok(CiaFront { devices, units })
    }

    /// Device `i`.
    pub fn device(&self, i: usize) -> &CstDevice {
        &self.devices[i]
    }

    /// Joint `i`'s node id.
    pub fn node(&self, i: usize) -> u8 {
        self.devices[i].node()
    }

    /// Put the plant's state (through the faults) in the devices' TPDO objects.
    pub fn set_feedback(&mut self, core: &mut Core) -> [i32; 2] {
        let st = *core.plant.state();
        let tau = core.plant.applied_torque();
        let mut counts = [0i32; 2];
        for i in 0..2 {
            let u = &self.units[i];
            let c = u.rad_to_counts(core.reported_q(i, self.devices[i].node()));
            counts[i] = c;
            let vel = (u.direction as f64 * st.qd[i] * u.counts_per_rev as f64 / std::f64::consts::TAU).round();
            let (tq, _) = u.torque_to_permille(tau[i]);
            self.devices[i].set_feedback(c, vel.clamp(i32::MIN as f64, i32::MAX as f64) as i32, tq);
        }
        counts
    }

    /// Feed one frame; a SYNC advances the plant.
    pub fn handle_frame(&mut self, core: &mut Core, f: &Frame, now: Instant) {
        let mut sync = false;
        for d in &mut self.devices {
            if core.active(crate::FaultKind::Silent, d.node()) {
                continue; // a cut cable hears nothing either
            }
            sync |= d.handle_frame(f, now);
        }
        if sync {
            self.on_sync(core, now);
        }
        self.drain_events(core);
    }

    /// A SYNC: advance the physics over the period that ended with the torque that
    /// acted in it, latch each drive's new target torque, sample the encoders, and
    /// send the TPDOs.
    fn on_sync(&mut self, core: &mut Core, now: Instant) {
        let dt = core.step_dt(now);
        let due: Vec<u8> = core.due_drive_faults().collect();
        for node in due {
            if let Some(d) = self.devices.iter_mut().find(|d| d.node() == node) {
                d.inject_fault(drivers::canopen::emcy::DEVICE_SPECIFIC);
            }
        }
        let mut tau = arm::Vec2::zeros();
        for i in 0..2 {
            // A drive outside operation enabled gives 0 (no torque), as a real one.
            let permille = self.devices[i].on_sync();
            tau[i] = self.units[i].permille_to_torque(permille);
        }
        core.plant.command_torque(tau);
        core.plant.on_sync_after(dt);
        core.count_torque();
        let counts = self.set_feedback(core);
        for d in &mut self.devices {
            d.transmit_tpdos();
        }
        // The torque latched now acts from this SYNC.
        core.applied_at = [Some(now); 2];
        core.record_truth(counts, now);
    }

    /// Heartbeats, delayed SDO replies, consumers and watchdogs due at `now`.
    pub fn handle_timeout(&mut self, core: &mut Core, now: Instant) {
        for d in &mut self.devices {
            d.handle_timeout(now);
        }
        self.drain_events(core);
    }

    /// Take the drives' events: a connection loss whose action stops the torque
    /// takes the torque off the arm at once (the drive's power stage is off, or
    /// its quick stop has begun), not only at the next SYNC, which may never come.
    fn drain_events(&mut self, core: &mut Core) {
        for i in 0..2 {
            while let Some(e) = self.devices[i].poll_event() {
                if let DeviceEvent::CommunicationLost { action, .. } = e {
                    core.summary.comm_losses += 1;
                    if action.stops_torque() {
                        core.plant.cut_torque(i);
                    }
                    core.push_event(self.devices[i].node(), crate::emulator::EmulatorEvent::Cia(e));
                }
            }
        }
    }

    /// The next frame a drive sends, with its node and class.
    pub fn poll_frame(&mut self) -> Option<(u8, FrameClass, Frame)> {
        self.devices.iter_mut().find_map(|d| {
            let node = d.node();
            d.poll_frame().map(|f| {
                let class = if f.id() == cob::HEARTBEAT + node as u16 && f.data() != [0] {
                    // The boot-up message (state 0x00) is not a heartbeat: it still goes out.
                    FrameClass::Heartbeat
                } else if f.id() == cob::TPDO[0] + node as u16 {
                    FrameClass::Sample
                } else {
                    FrameClass::Other
                };
                (node, class, f)
            })
        })
    }

    /// When a drive next needs `handle_timeout`.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.devices.iter().filter_map(|d| d.next_deadline()).min()
    }

    /// When the next delayed SDO reply is due, if one waits.
    pub fn next_sdo_reply(&self) -> Option<Instant> {
        self.devices.iter().filter_map(|d| d.next_sdo_reply()).min()
    }

    /// Frames addressed to a drive that it found malformed.
    pub fn bad_frames(&self) -> u64 {
        self.devices.iter().map(|d| d.counters().bad_frames).sum()
    }
}
