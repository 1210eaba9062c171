//! NMT: network management commands and the node state machine (CiA 301 §7.3.2).

use super::{cob, DecodeError};
use crate::Frame;

/// NMT command specifiers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    /// 0x01 start remote node.
    Start,
    /// 0x02 stop remote node.
    Stop,
    /// 0x80 enter pre-operational.
    EnterPreOperational,
    /// 0x81 reset node.
    ResetNode,
    /// 0x82 reset communication.
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier byte.
    pub fn cs(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    fn from_cs(cs: u8) -> Option<NmtCommand> {
        Some(match cs {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            _ => return None,
        })
    }
}

/// NMT command frame: id 0x000, DLC 2, `[cs, node]`, node 0 = all nodes.
pub fn encode(cmd: NmtCommand, node: u8) -> Frame {
    Frame::from_parts(cob::NMT, 2, [cmd.cs(), node, 0, 0, 0, 0, 0, 0])
}

/// Decode an NMT command frame into (command, addressed node; 0 = all).
pub fn decode(f: &Frame) -> Result<(NmtCommand, u8), DecodeError> {
    if f.id() != cob::NMT {
        return Err(DecodeError::WrongId(f.id()));
    }
    if f.len() != 2 {
        return Err(DecodeError::Dlc { id: f.id(), got: f.len(), expected: "2" });
    }
    let d = f.data();
    let cmd = NmtCommand::from_cs(d[0]).ok_or(DecodeError::Value { id: f.id(), byte: 0, value: d[0] })?;
    Ok((cmd, d[1]))
}

/// NMT states as the heartbeat reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    /// 0x00: boot-up (sent once, after initialisation).
    BootUp,
    /// 0x04: stopped.
    Stopped,
    /// 0x05: operational (PDOs run).
    Operational,
    /// 0x7F: pre-operational (SDO only).
    PreOperational,
}

impl NmtState {
    /// The heartbeat state byte.
    pub fn byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// The state of a heartbeat byte (bit 7 is the toggle of node guarding, ignored).
    pub fn from_byte(b: u8) -> Option<NmtState> {
        Some(match b & 0x7F {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }
}

/// What a node must do after an NMT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtAction {
    /// Nothing beyond the state change.
    None,
    /// Reset the application and communication objects, then boot up again.
    ResetNode,
    /// Reset the communication objects, then boot up again.
    ResetCommunication,
}

/// The device side NMT state machine of one node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NmtSlave {
    node: u8,
    state: NmtState,
}

impl NmtSlave {
    /// A node that has just initialised: it is pre-operational and owes a boot-up
    /// message ([`NmtSlave::boot_up_frame`]).
    pub fn new(node: u8) -> NmtSlave {
        NmtSlave { node, state: NmtState::PreOperational }
    }

    /// The node's current state.
    pub fn state(&self) -> NmtState {
        self.state
    }

    /// The boot-up message: id 0x700 + node, DLC 1, `00`.
    pub fn boot_up_frame(&self) -> Frame {
        Frame::from_parts(cob::HEARTBEAT + self.node as u16, 1, [0; 8])
    }

    /// Apply an NMT frame; commands for other nodes change nothing.
    pub fn handle_frame(&mut self, f: &Frame) -> Result<NmtAction, DecodeError> {
        let (cmd, node) = decode(f)?;
        if node != 0 && node != self.node {
            return Ok(NmtAction::None);
        }
        Ok(match cmd {
            NmtCommand::Start => {
                self.state = NmtState::Operational;
                NmtAction::None
            }
            NmtCommand::Stop => {
                self.state = NmtState::Stopped;
                NmtAction::None
            }
            NmtCommand::EnterPreOperational => {
                self.state = NmtState::PreOperational;
                NmtAction::None
            }
            NmtCommand::ResetNode => {
                self.state = NmtState::PreOperational;
                NmtAction::ResetNode
            }
            NmtCommand::ResetCommunication => {
                self.state = NmtState::PreOperational;
                NmtAction::ResetCommunication
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_frames() {
        assert_eq!(encode(NmtCommand::Start, 1).to_string(), "000#0101");
        assert_eq!(encode(NmtCommand::Start, 0).to_string(), "000#0100");
        assert_eq!(encode(NmtCommand::Stop, 2).to_string(), "000#0202");
        assert_eq!(encode(NmtCommand::EnterPreOperational, 1).to_string(), "000#8001");
        assert_eq!(encode(NmtCommand::ResetNode, 0).to_string(), "000#8100");
        assert_eq!(encode(NmtCommand::ResetCommunication, 5).to_string(), "000#8205");
        assert_eq!(NmtSlave::new(3).boot_up_frame().to_string(), "703#00");
    }

    #[test]
    fn node_state_machine() {
        let mut n = NmtSlave::new(1);
        assert_eq!(n.state(), NmtState::PreOperational);
        n.handle_frame(&encode(NmtCommand::Start, 1)).unwrap();
        assert_eq!(n.state(), NmtState::Operational);
        // Commands for another node are ignored.
        n.handle_frame(&encode(NmtCommand::Stop, 2)).unwrap();
        assert_eq!(n.state(), NmtState::Operational);
        n.handle_frame(&encode(NmtCommand::Stop, 0)).unwrap();
        assert_eq!(n.state(), NmtState::Stopped);
        n.handle_frame(&encode(NmtCommand::EnterPreOperational, 1)).unwrap();
        assert_eq!(n.state(), NmtState::PreOperational);
        assert_eq!(n.handle_frame(&encode(NmtCommand::ResetNode, 1)).unwrap(), NmtAction::ResetNode);
        assert_eq!(n.handle_frame(&encode(NmtCommand::ResetCommunication, 0)).unwrap(), NmtAction::ResetCommunication);
    }

    #[test]
    fn bad_frames_are_errors() {
        assert!(matches!(decode(&Frame::parse("000#01").unwrap()), Err(DecodeError::Dlc { .. })));
        assert!(matches!(decode(&Frame::parse("000#0301").unwrap()), Err(DecodeError::Value { .. })));
        assert!(matches!(decode(&Frame::parse("001#0101").unwrap()), Err(DecodeError::WrongId(1))));
    }
}
