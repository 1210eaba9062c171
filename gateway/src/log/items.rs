//! What the real-time loop hands the logger: plain `Copy` values, one ring slot each.

use crate::record::ControlRecord;
use serde::{Deserialize, Serialize};

/// `/timing`: how one cycle went against the clock.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingRecord {
    /// Cycle number.
    pub cycle: u64,
    /// Trial time, s.
    pub t: f64,
    /// How late the loop woke after its deadline, µs (0 in lockstep).
    pub wake_latency_us: f64,
    /// Time from waking to the RPDOs sent, µs (wall clock: includes preemption).
    pub work_us: f64,
    /// CPU time the control thread spent in the cycle, µs.
    #[serde(default)]
    pub work_cpu_us: f64,
    /// Time spent waiting for the drives' TPDOs, µs.
    pub reply_wait_us: f64,
    /// Drives whose TPDO did not come in time this cycle (bit i = drive i).
    #[serde(default)]
    pub missing: u8,
    /// Periods missed so far (overruns, skipped rather than caught up).
    pub overruns: u64,
    /// Log items the ring could not take so far.
    pub ring_drops: u64,
}

/// `/can`: one frame on the bus, either way.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CanRecord {
    /// Trial time, s.
    pub t: f64,
    /// true = sent by the gateway.
    pub tx: bool,
    /// COB-ID.
    pub id: u16,
    /// Data bytes.
    pub data: [u8; 8],
    /// DLC.
    pub len: u8,
}

/// Why the trial ended: one reason, kept as plain data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum StopReason {
    /// The requested trial length was reached.
    Completed,
    /// SIGINT or SIGTERM.
    Signal,
    /// A drive's TPDO was missing for too many cycles.
    MissingReplies {
        /// Node id.
        node: u8,
        /// Cycles missed in a row.
        cycles: u32,
    },
    /// A drive's heartbeat timed out.
    HeartbeatLost {
        /// Node id.
        node: u8,
    },
    /// An emergency message.
    Emcy {
        /// Node id.
        node: u8,
        /// Error code.
        code: u16,
    },
    /// A drive reported Fault or left operation enabled.
    DriveState {
        /// Node id.
        node: u8,
        /// The statusword it sent.
        statusword: u16,
    },
    /// A joint left its limits.
    JointLimit {
        /// Joint (1 or 2).
        joint: u8,
    },
    /// The tip left the workspace box.
    Workspace,
    /// Torque saturated for too many consecutive cycles.
    TorqueSaturated {
        /// Joint (1 or 2).
        joint: u8,
        /// Cycles in a row.
        cycles: u32,
    },
    /// A drive rebooted or left NMT operational.
    NmtState {
        /// Node id.
        node: u8,
    },
    /// The controller could not compute a torque (singular posture).
    Singular,
    /// The CANopen master failed (enable sequence or set-up).
    Master,
    /// The bus itself failed (socket error, emulator gone).
    Bus,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::Completed => write!(f, "trial completed"),
            StopReason::Signal => write!(f, "stopped by signal"),
            StopReason::MissingReplies { node, cycles } => write!(f, "node {node}: no TPDO for {cycles} cycles"),
            StopReason::HeartbeatLost { node } => write!(f, "node {node}: heartbeat lost"),
            StopReason::Emcy { node, code } => write!(f, "node {node}: EMCY 0x{code:04X}"),
            StopReason::DriveState { node, statusword } => {
                write!(f, "node {node}: drive left operation enabled (statusword 0x{statusword:04X})")
            }
            StopReason::JointLimit { joint } => write!(f, "joint {joint} outside its limits"),
            StopReason::Workspace => write!(f, "tip outside the workspace"),
            StopReason::TorqueSaturated { joint, cycles } => {
                write!(f, "joint {joint}: torque saturated for {cycles} cycles")
            }
            StopReason::NmtState { node } => write!(f, "node {node}: left NMT operational"),
            StopReason::Singular => write!(f, "Jacobian singular: no torque can be computed"),
            StopReason::Master => write!(f, "CANopen master failed"),
            StopReason::Bus => write!(f, "CAN bus failed"),
        }
    }
}

/// `/events`: state changes, faults, EMCY.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// A drive's CiA 402 state changed.
    DriveState {
        /// Node id.
        node: u8,
        /// Statusword.
        statusword: u16,
    },
    /// An EMCY arrived.
    Emcy {
        /// Node id.
        node: u8,
        /// Error code.
        code: u16,
        /// Error register.
        register: u8,
    },
    /// A heartbeat timed out.
    HeartbeatLost {
        /// Node id.
        node: u8,
    },
    /// All drives operation enabled: control starts.
    Enabled,
    /// The safe stop began.
    SafeStop {
        /// Why.
        reason: StopReason,
    },
    /// All drives at no torque.
    Stopped,
}

/// One item for the logger.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogItem {
    /// `/control`.
    Control(ControlRecord),
    /// `/timing`.
    Timing(TimingRecord),
    /// `/can`.
    Can(CanRecord),
    /// `/events`, with the trial time.
    Event(f64, Event),
}
