//! What the emulator reports: its [`Summary`] and, at every cycle, the plant's
//! truth ([`TruthRecord`]).
//!
//! Plain data below every other module of the crate: the fronts fill them through
//! their shared [`crate::front::Core`], the emulator hands them out, the serve
//! loop and the logs read them, and none of these needs the others for it.

use serde::Serialize;

/// What the emulator did, for its log and for tests.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Summary {
    /// Cycles handled: SYNCs, or rounds of commands for a protocol without SYNC.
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
    /// Cycles with torque applied on at least one joint.
    pub torque_syncs: u64,
    /// True joint angles at the end, rad.
    pub q: [f64; 2],
    /// True joint velocities at the end, rad/s.
    pub qd: [f64; 2],
    /// Torque acting at the end, N·m.
    pub tau: [f64; 2],
    /// Connection losses the drives noticed (heartbeat, RPDO deadline, watchdog).
    pub comm_losses: u64,
    /// The serve loop modelled the wire ([`crate::wire`]); the wire's figures
    /// below are 0 otherwise.
    pub bus_model: bool,
    /// Frames the modelled wire carried, both ways.
    pub wire_frames: u64,
    /// The modelled wire's load over the run: busy time (every frame's bits
    /// through its intermission) over elapsed time, %.
    pub bus_load_percent: f64,
    /// Frames the modelled wire delivered late: more than one period after they
    /// were ready ([`crate::wire`]).
    pub late_frames: u64,
    /// The longest a frame waited for the modelled wire (arbitration lost, the
    /// wire busy), µs.
    pub max_queueing_us: f64,
    /// The most frames waiting for the modelled wire at once.
    pub max_backlog: u64,
    /// Frames a full transmit queue of the modelled wire refused.
    pub wire_refused: u64,
    /// The drives' processing delay: a frame a drive sends in answer to one it
    /// received is ready this long after that one's end of frame, µs.
    pub processing_delay_us: u64,
    /// The drives' clock against the host's, ppm: the emulator's clock runs at
    /// (1 + ppm·10⁻⁶) of the host's.
    pub drift_ppm: f64,
}

/// The plant's truth at one cycle: what the arm really did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TruthRecord {
    /// Cycle number (1 = first).
    pub sync: u64,
    /// Simulated time, s.
    pub t: f64,
    /// True angles, rad.
    pub q: [f64; 2],
    /// True velocities, rad/s.
    pub qd: [f64; 2],
    /// Friction state z.
    pub z: [f64; 2],
    /// Torque acting from this instant for the coming period, N·m.
    pub tau: [f64; 2],
    /// Encoder counts sent (CiA 402), or the plant's counts at its resolution.
    pub counts: [i32; 2],
    /// The `[[disturbances]]` acting at the end of the period that ended here: bit
    /// i for entry i.
    pub disturbances: u16,
    /// The force on the tip from outside (tip forces, a hand holding it), N, base
    /// frame.
    pub f_ext: [f64; 2],
    /// Joint torques from outside the motors, N·m: Jᵀ f_ext plus, on a blocked
    /// joint, the obstacle's torque that keeps it still.
    pub tau_ext: [f64; 2],
    /// When this cycle began in the emulator, ns. Served by [`crate::run`]: the
    /// host's CLOCK_MONOTONIC (which another process on the host shares), at the
    /// end of frame of the SYNC on the modelled wire (without the model: when the
    /// SYNC came from the transport); for a protocol without SYNC, of the command
    /// that began the round. Reached directly: the instant the caller passed, on
    /// its own clock. In lockstep too, the same clock.
    pub mono_ns: u64,
    /// Per joint, when the torque in `tau` took effect, on the clock of
    /// `mono_ns`. CiA 402: the SYNC at which the drive applied the target torque
    /// its RPDO brought during the period before (cyclic synchronous mode delays
    /// a command one period), so equal to `mono_ns`. ODrive and MIT mode, whose
    /// commands act the moment they arrive: the end of frame of the joint's last
    /// torque command before this cycle began, or when a watchdog, a timeout or a
    /// fault last changed the torque. 0: no torque command yet.
    pub applied_mono_ns: [u64; 2],
    /// Frames the modelled wire delivered late so far (0 without the bus model).
    pub late_frames: u64,
    /// The modelled wire's load so far, % (0 without the bus model).
    pub bus_load_percent: f64,
}
