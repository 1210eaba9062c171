//! One MIT-mode drive, the device side, sans-IO: what an emulator puts behind a
//! physics plant.
//!
//! The emulator hands it every frame ([`MitDevice::handle_frame`]); for a frame
//! addressed to it, it sets the plant's state at that instant
//! ([`MitDevice::set_state`]) and has the device answer ([`MitDevice::reply`]),
//! as the firmware answers every frame, special frames and ignored commands
//! included. [`MitDevice::torque_nm`] is what the motor applies between frames.
//!
//! What this emulator decides where the protocol says nothing, said here so that
//! no behaviour is invented silently:
//! - The command is cleared on exit motor mode (and so is zero on entering it):
//!   a stale command from before an exit never applies.
//! - An error code ([`MitDevice::inject_error`]) takes the drive out of motor mode
//!   and is latched: enter motor mode is refused (and answered) until the code is
//!   cleared with `inject_error(0)`.
//! - The CAN timeout is the firmware's, off by default: when set, a drive in motor
//!   mode that hears no frame for that long leaves motor mode
//!   ([`MitEvent::CanTimeout`]); when off, it keeps its last command forever, and
//!   the emulator says so once after [`SILENCE_NOTICE`] ([`MitEvent::MasterSilent`]).

use super::config::{ReplyFormat, Wire};
use super::packing::{self, exact, Command, ModelRanges, Reply, Special};
use crate::time::{Duration, Instant};
use crate::Frame;
use std::collections::VecDeque;

/// How long a drive in motor mode, with torque and without a CAN timeout, hears
/// nothing before the emulator reports [`MitEvent::MasterSilent`].
pub const SILENCE_NOTICE: Duration = Duration::from_millis(100);

/// A drive's make-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitDeviceConfig {
    /// Its CAN id: commands to it come there.
    pub node: u8,
    /// The id it replies to.
    pub master_id: u8,
    /// Its model's ranges.
    pub ranges: ModelRanges,
    /// The reply it sends.
    pub reply: ReplyFormat,
    /// Packed (MIT mode) or exact (simulation only).
    pub wire: Wire,
    /// Its firmware CAN timeout, ms; 0 = off, the factory default.
    pub can_timeout_ms: u32,
}

/// What a frame addressed to the drive was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// A command, as the drive unpacked it (quantised); applied only in motor mode.
    Command(Command),
    /// Enter motor mode.
    Enter,
    /// Exit motor mode.
    Exit,
    /// Set the current position as zero.
    Zero,
}

/// What happened in the drive, for the emulator's log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MitEvent {
    /// Motor mode entered.
    EnteredMotorMode,
    /// Motor mode left on exit motor mode or an error.
    ExitedMotorMode,
    /// Enter motor mode refused: an error code is latched.
    EnterRefused {
        /// The code.
        error: u8,
    },
    /// The current position became zero.
    Zeroed,
    /// The firmware's CAN timeout ran out: motor mode left, torque off.
    CanTimeout {
        /// The timeout, ms.
        after_ms: u32,
    },
    /// No frame for [`SILENCE_NOTICE`] while in motor mode with torque, and no CAN
    /// timeout set: the firmware keeps applying its last command.
    MasterSilent {
        /// The torque it keeps applying, N·m.
        torque_nm: f64,
    },
}

/// One drive; see the module docs.
#[derive(Debug, Clone)]
pub struct MitDevice {
    cfg: MitDeviceConfig,
    motor: bool,
    /// The latched command, as unpacked (zero outside motor mode).
    command: Command,
    /// The true motor position at the drive's zero, rad.
    offset: f64,
    /// True motor position, rad, and velocity, rad/s.
    p: f64,
    v: f64,
    error: u8,
    temperature: i16,
    /// When the last frame addressed to it came.
    last_frame: Option<Instant>,
    silence_reported: bool,
    out: VecDeque<Frame>,
    events: VecDeque<MitEvent>,
    bad_frames: u64,
}

impl MitDevice {
    /// A drive at rest out of motor mode, at 25 °C, no error.
    pub fn new(cfg: MitDeviceConfig) -> MitDevice {
        MitDevice {
            cfg,
            motor: false,
            command: Command::default(),
            offset: 0.0,
            p: 0.0,
            v: 0.0,
            error: 0,
            temperature: 25,
            last_frame: None,
            silence_reported: false,
            out: VecDeque::with_capacity(8),
            events: VecDeque::with_capacity(8),
            bad_frames: 0,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &MitDeviceConfig {
        &self.cfg
    }

    /// Its CAN id.
    pub fn node(&self) -> u8 {
        self.cfg.node
    }

    /// True in motor mode.
    pub fn in_motor_mode(&self) -> bool {
        self.motor
    }

    /// The latched command (zero outside motor mode).
    pub fn command(&self) -> Command {
        self.command
    }

    /// The position it reports, rad: the true one less its zero.
    pub fn position(&self) -> f64 {
        self.p - self.offset
    }

    /// Frames addressed to it that it could not read.
    pub fn bad_frames(&self) -> u64 {
        self.bad_frames
    }

    /// Feed one frame from the bus. `Some` for a frame addressed to it: the
    /// emulator then sets the state and calls [`MitDevice::reply`].
    pub fn handle_frame(&mut self, f: &Frame, now: Instant) -> Option<Received> {
        if f.is_extended() || f.is_remote() || f.raw_id() != self.cfg.node as u32 {
            return None;
        }
        let data = f.data();
        if data.len() != 8 {
            self.bad_frames += 1;
            return None;
        }
        if let Some(s) = Special::decode(data) {
            self.heard(now);
            return Some(match s {
                Special::Enter => {
                    if self.error != 0 {
                        self.events.push_back(MitEvent::EnterRefused { error: self.error });
                    } else if !self.motor {
                        self.motor = true;
                        self.command = Command::default();
                        self.events.push_back(MitEvent::EnteredMotorMode);
                    }
                    Received::Enter
                }
                Special::Exit => {
                    self.leave_motor_mode(MitEvent::ExitedMotorMode);
                    Received::Exit
                }
                Special::Zero => {
                    self.offset = self.p;
                    self.events.push_back(MitEvent::Zeroed);
                    Received::Zero
                }
            });
        }
        let cmd = match self.cfg.wire {
            Wire::Packed => {
                let mut b = [0u8; 8];
                b.copy_from_slice(data);
                Command::unpack(&b, &self.cfg.ranges)
            }
            Wire::Exact => match exact::decode_command(data) {
                Ok(t) => Command::torque(t),
                Err(_) => {
                    self.bad_frames += 1;
                    return None;
                }
            },
        };
        self.heard(now);
        // Outside motor mode the firmware ignores commands (and still answers).
        if self.motor {
            self.command = cmd;
        }
        Some(Received::Command(cmd))
    }

    fn heard(&mut self, now: Instant) {
        self.last_frame = Some(now);
        self.silence_reported = false;
    }

    fn leave_motor_mode(&mut self, why: MitEvent) {
        self.command = Command::default();
        if self.motor {
            self.motor = false;
            self.events.push_back(why);
        }
    }

    /// The true motor position (rad) and velocity (rad/s) now; the drive reports
    /// the position less the zero it was given.
    pub fn set_state(&mut self, p_rad: f64, v_rad_s: f64) {
        self.p = p_rad;
        self.v = v_rad_s;
    }

    /// What the motor applies now, N·m: in motor mode
    /// `kp·(p_des − p) + kd·(v_des − v) + t_ff` from the unpacked command and the
    /// current state, clamped to the model's torque range; 0 outside motor mode.
    pub fn torque_nm(&self) -> f64 {
        if !self.motor {
            return 0.0;
        }
        let c = &self.command;
        let t = c.kp * (c.p - self.position()) + c.kd * (c.v - self.v) + c.t;
        let [lo, hi] = self.cfg.ranges.t;
        t.clamp(lo, hi)
    }

    /// Queue the reply with the current state and torque.
    pub fn reply(&mut self) {
        let (p, v) = (self.position(), self.v);
        match self.cfg.wire {
            Wire::Packed => {
                let cubemars = self.cfg.reply == ReplyFormat::Cubemars;
                let r = Reply {
                    id: self.cfg.node,
                    p,
                    v,
                    t: self.torque_nm(),
                    temperature_c: cubemars.then_some(self.temperature),
                    error: cubemars.then_some(self.error),
                };
                self.out.push_back(packing::reply_frame(self.cfg.master_id, &r, &self.cfg.ranges));
            }
            Wire::Exact => {
                for f in exact::reply_frames(self.cfg.master_id, self.cfg.node, p, v) {
                    self.out.push_back(f);
                }
            }
        }
    }

    /// The CAN timeout when set; the notice of a silent master when it is not.
    pub fn handle_timeout(&mut self, now: Instant) {
        let Some(last) = self.last_frame else { return };
        if !self.motor {
            return;
        }
        let quiet = now.saturating_since(last);
        let timeout = self.cfg.can_timeout_ms;
        if timeout > 0 {
            if quiet >= Duration::from_millis(timeout as u64) {
                self.leave_motor_mode(MitEvent::CanTimeout { after_ms: timeout });
            }
        } else if !self.silence_reported && quiet >= SILENCE_NOTICE {
            let torque_nm = self.torque_nm();
            if torque_nm != 0.0 {
                self.silence_reported = true;
                self.events.push_back(MitEvent::MasterSilent { torque_nm });
            }
        }
    }

    /// When [`MitDevice::handle_timeout`] next has work.
    pub fn next_deadline(&self) -> Option<Instant> {
        let last = self.last_frame.filter(|_| self.motor)?;
        match self.cfg.can_timeout_ms {
            0 if self.silence_reported => None,
            0 => Some(last + SILENCE_NOTICE),
            ms => Some(last + Duration::from_millis(ms as u64)),
        }
    }

    /// Next frame to send.
    pub fn poll_frame(&mut self) -> Option<Frame> {
        self.out.pop_front()
    }

    /// Next event.
    pub fn poll_event(&mut self) -> Option<MitEvent> {
        self.events.pop_front()
    }

    /// Set the error code the replies carry (0 clears it); a code takes the drive
    /// out of motor mode.
    pub fn inject_error(&mut self, code: u8) {
        self.error = code;
        if code != 0 {
            self.leave_motor_mode(MitEvent::ExitedMotorMode);
        }
    }

    /// Set the temperature the replies carry, °C.
    pub fn set_temperature(&mut self, c: i16) {
        self.temperature = c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device(can_timeout_ms: u32, wire: Wire) -> MitDevice {
        MitDevice::new(MitDeviceConfig {
            node: 1,
            master_id: 0,
            ranges: ModelRanges::cubemars("AK80-9").unwrap(),
            reply: ReplyFormat::Cubemars,
            wire,
            can_timeout_ms,
        })
    }

    fn at(ms: u64) -> Instant {
        Instant::ZERO + Duration::from_millis(ms)
    }

    fn torque(d: &mut MitDevice, t: f64, now: Instant) -> Option<Received> {
        let r = ModelRanges::cubemars("AK80-9").unwrap();
        d.handle_frame(&packing::command_frame(1, &Command::torque(t), &r), now)
    }

    #[test]
    fn commands_apply_only_in_motor_mode_and_every_frame_is_answered() {
        let mut d = device(0, Wire::Packed);
        assert!(matches!(torque(&mut d, 5.0, at(0)), Some(Received::Command(_))));
        assert_eq!(d.torque_nm(), 0.0);
        assert_eq!(d.handle_frame(&Special::Enter.frame(1), at(1)), Some(Received::Enter));
        assert_eq!(d.poll_event(), Some(MitEvent::EnteredMotorMode));
        torque(&mut d, 5.0, at(2));
        let r = ModelRanges::cubemars("AK80-9").unwrap();
        assert_eq!(d.torque_nm(), r.to_float(packing::Field::T, r.to_uint(packing::Field::T, 5.0)));
        d.set_state(0.3, -1.0);
        d.reply();
        let f = d.poll_frame().unwrap();
        assert_eq!((f.raw_id(), f.len(), f.data()[0], f.data()[6], f.data()[7]), (0, 8, 1, 65, 0));
        // Not addressed to it, or unreadable: no answer.
        assert_eq!(d.handle_frame(&Special::Exit.frame(2), at(3)), None);
        assert_eq!(d.handle_frame(&Frame::new(1, &[0; 3]).unwrap(), at(3)), None);
        assert_eq!(d.bad_frames(), 1);
        assert_eq!(d.handle_frame(&Special::Exit.frame(1), at(4)), Some(Received::Exit));
        assert!(!d.in_motor_mode() && d.torque_nm() == 0.0);
    }

    #[test]
    fn gains_act_on_the_zeroed_position() {
        let mut d = device(0, Wire::Packed);
        d.set_state(2.0, 0.0);
        d.handle_frame(&Special::Zero.frame(1), at(0));
        assert_eq!(d.position(), 0.0);
        d.handle_frame(&Special::Enter.frame(1), at(0));
        let r = ModelRanges::cubemars("AK80-9").unwrap();
        let c = Command { p: 0.5, v: 0.0, kp: 10.0, kd: 0.0, t: 0.0 };
        d.handle_frame(&packing::command_frame(1, &c, &r), at(1));
        let u = d.command();
        d.set_state(2.0, 0.0);
        assert!((d.torque_nm() - (u.kp * u.p + u.t)).abs() < 1e-12);
        // kp = 10 packs to 81 of 4095 (9.89 N·m/rad): the gains are coarse too.
        assert!((d.torque_nm() - 5.0).abs() < 0.1);
    }

    #[test]
    fn an_error_exits_motor_mode_and_is_latched() {
        let mut d = device(0, Wire::Packed);
        d.handle_frame(&Special::Enter.frame(1), at(0));
        d.inject_error(2);
        assert!(!d.in_motor_mode());
        d.handle_frame(&Special::Enter.frame(1), at(1));
        assert!(!d.in_motor_mode());
        let ev: Vec<_> = std::iter::from_fn(|| d.poll_event()).collect();
        assert_eq!(ev, [MitEvent::EnteredMotorMode, MitEvent::ExitedMotorMode, MitEvent::EnterRefused { error: 2 }]);
        d.inject_error(0);
        d.handle_frame(&Special::Enter.frame(1), at(2));
        assert!(d.in_motor_mode());
    }

    #[test]
    fn can_timeout_on_and_off() {
        let mut on = device(20, Wire::Packed);
        on.handle_frame(&Special::Enter.frame(1), at(0));
        torque(&mut on, 3.0, at(1));
        assert_eq!(on.next_deadline(), Some(at(21)));
        on.handle_timeout(at(20));
        assert!(on.in_motor_mode());
        on.handle_timeout(at(21));
        assert!(!on.in_motor_mode() && on.torque_nm() == 0.0);
        assert_eq!(on.poll_event(), Some(MitEvent::EnteredMotorMode));
        assert_eq!(on.poll_event(), Some(MitEvent::CanTimeout { after_ms: 20 }));

        let mut off = device(0, Wire::Packed);
        off.handle_frame(&Special::Enter.frame(1), at(0));
        torque(&mut off, 3.0, at(1));
        off.poll_event();
        let kept = off.torque_nm();
        off.handle_timeout(at(100));
        assert_eq!(off.poll_event(), None);
        off.handle_timeout(at(101));
        assert_eq!(off.poll_event(), Some(MitEvent::MasterSilent { torque_nm: kept }));
        off.handle_timeout(at(10_000));
        assert_eq!(off.poll_event(), None, "said once");
        assert!(off.in_motor_mode() && off.torque_nm() == kept && kept > 2.9);
    }

    #[test]
    fn exact_wire() {
        let mut d = device(0, Wire::Exact);
        d.handle_frame(&Special::Enter.frame(1), at(0));
        assert!(d.in_motor_mode(), "special frames are as in MIT mode");
        d.handle_frame(&exact::command_frame(1, 1.234_567_89), at(1));
        assert_eq!(d.torque_nm(), 1.234_567_89);
        d.handle_frame(&exact::command_frame(1, 1e6), at(1));
        assert_eq!(d.torque_nm(), 18.0);
        d.set_state(0.1, 0.2);
        d.reply();
        let (p, v) = (d.poll_frame().unwrap(), d.poll_frame().unwrap());
        assert_eq!(exact::decode_reply(&p), Some((0, 1, Ok(exact::Part::Position(0.1)))));
        assert_eq!(exact::decode_reply(&v), Some((0, 1, Ok(exact::Part::Velocity(0.2)))));
        assert_eq!(d.handle_frame(&Frame::new(1, &f64::NAN.to_le_bytes()).unwrap(), at(2)), None);
    }
}
