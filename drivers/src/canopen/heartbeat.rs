//! Heartbeat producer and consumer (CiA 301 §7.2.8.3.2; objects 0x1016, 0x1017).
//!
//! Time is an [`Instant`] on any monotonic clock, passed in by the caller.

use super::nmt::NmtState;
use super::{cob, DecodeError};
use crate::time::{Duration, Instant};
use crate::Frame;

/// Heartbeat producer: the node's NMT state every `period_ms` (0x1017; 0 = off).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeartbeatProducer {
    node: u8,
    period: Duration,
    next_due: Option<Instant>,
}

impl HeartbeatProducer {
    /// A producer for `node` with producer time `period_ms` (0 disables it).
    pub fn new(node: u8, period_ms: u16) -> HeartbeatProducer {
        HeartbeatProducer { node, period: Duration::from_millis(period_ms as u64), next_due: None }
    }

    /// Change the producer time (an SDO write to 0x1017).
    pub fn set_period_ms(&mut self, period_ms: u16) {
        self.period = Duration::from_millis(period_ms as u64);
        self.next_due = None;
    }

    /// Producer time, ms.
    pub fn period_ms(&self) -> u16 {
        self.period.as_millis() as u16
    }

    /// The heartbeat frame due at `now`, if one is.
    pub fn poll(&mut self, now: Instant, state: NmtState) -> Option<Frame> {
        if self.period.is_zero() {
            return None;
        }
        let due = *self.next_due.get_or_insert(now);
        if now < due {
            return None;
        }
        // Skip missed periods rather than bursting to catch up.
        let missed = (now - due).as_nanos() / self.period.as_nanos();
        self.next_due = Some(due + self.period.saturating_mul(missed + 1));
        Some(encode(self.node, state))
    }

    /// When the next heartbeat is due.
    pub fn next_deadline(&self) -> Option<Instant> {
        if self.period.is_zero() {
            None
        } else {
            self.next_due
        }
    }
}

/// The heartbeat frame: id 0x700 + node, DLC 1, the state byte.
pub fn encode(node: u8, state: NmtState) -> Frame {
    Frame::from_parts(cob::HEARTBEAT + node as u16, 1, [state.byte(), 0, 0, 0, 0, 0, 0, 0])
}

/// Decode a heartbeat frame into (node, state).
pub fn decode(f: &Frame) -> Result<(u8, NmtState), DecodeError> {
    let node = (f.id() & 0x7F) as u8;
    if f.id() & 0x780 != cob::HEARTBEAT || node == 0 {
        return Err(DecodeError::WrongId(f.id()));
    }
    if f.len() != 1 {
        return Err(DecodeError::Dlc { id: f.id(), got: f.len(), expected: "1" });
    }
    let b = f.data()[0];
    let state = NmtState::from_byte(b).ok_or(DecodeError::Value { id: f.id(), byte: 0, value: b })?;
    Ok((node, state))
}

/// What the consumer noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatEvent {
    /// The node sent its boot-up message (it has (re)started).
    BootUp,
    /// The node's reported state changed.
    StateChanged(NmtState),
    /// No heartbeat within the consumer time.
    Lost,
}

/// Heartbeat consumer for one node (0x1016:n = node << 16 | time_ms).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeartbeatConsumer {
    node: u8,
    timeout: Duration,
    last_seen: Option<Instant>,
    state: Option<NmtState>,
    lost: bool,
    /// False between [`HeartbeatConsumer::unwatch`] and the next
    /// [`HeartbeatConsumer::watch_from`].
    watching: bool,
}

impl HeartbeatConsumer {
    /// Watch `node`, declaring it lost after `timeout_ms` without a heartbeat.
    pub fn new(node: u8, timeout_ms: u16) -> HeartbeatConsumer {
        HeartbeatConsumer {
            node,
            timeout: Duration::from_millis(timeout_ms as u64),
            last_seen: None,
            state: None,
            lost: false,
            watching: true,
        }
    }

    /// The 0x1016 sub-entry value for this consumer.
    pub fn object_value(&self) -> u32 {
        (self.node as u32) << 16 | self.timeout.as_millis() as u32
    }

    /// Stop supervising until [`HeartbeatConsumer::watch_from`]: a node that has
    /// just booted produces no heartbeat until its 0x1017 is written.
    pub fn unwatch(&mut self) {
        self.last_seen = None;
        self.watching = false;
        self.lost = false;
    }

    /// Supervise from `now`: the heartbeat is due within the consumer time.
    pub fn watch_from(&mut self, now: Instant) {
        self.last_seen = Some(now);
        self.watching = true;
        self.lost = false;
    }

    /// The last reported state.
    pub fn state(&self) -> Option<NmtState> {
        self.state
    }

    /// True once the heartbeat has timed out (until the next one arrives).
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// Feed a frame; frames of other nodes or kinds give `Ok(None)`.
    pub fn handle_frame(&mut self, f: &Frame, now: Instant) -> Result<Option<HeartbeatEvent>, DecodeError> {
        if f.id() != cob::HEARTBEAT + self.node as u16 {
            return Ok(None);
        }
        let (_, state) = decode(f)?;
        if self.watching {
            self.last_seen = Some(now);
        }
        self.lost = false;
        let prev = self.state.replace(state);
        Ok(match state {
            NmtState::BootUp => Some(HeartbeatEvent::BootUp),
            s if prev != Some(s) => Some(HeartbeatEvent::StateChanged(s)),
            _ => None,
        })
    }

    /// Check the deadline; reports `Lost` once per loss. Monitoring starts with
    /// the first heartbeat received (CiA 301).
    pub fn handle_timeout(&mut self, now: Instant) -> Option<HeartbeatEvent> {
        let last = self.last_seen?;
        if !self.timeout.is_zero() && !self.lost && now - last > self.timeout {
            self.lost = true;
            return Some(HeartbeatEvent::Lost);
        }
        None
    }

    /// When the consumer next needs `handle_timeout`.
    pub fn next_deadline(&self) -> Option<Instant> {
        match (self.last_seen, self.lost, self.timeout) {
            (Some(t), false, d) if !d.is_zero() => Some(t + d + Duration::from_nanos(1)),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn us(t: u64) -> Instant {
        Instant::from_micros(t)
    }

    #[test]
    fn golden_frames() {
        assert_eq!(encode(1, NmtState::Operational).to_string(), "701#05");
        assert_eq!(encode(2, NmtState::PreOperational).to_string(), "702#7F");
        assert_eq!(encode(3, NmtState::Stopped).to_string(), "703#04");
        assert_eq!(encode(4, NmtState::BootUp).to_string(), "704#00");
        assert_eq!(HeartbeatConsumer::new(2, 100).object_value(), 0x0002_0064);
    }

    #[test]
    fn producer_period_and_skipping() {
        let mut p = HeartbeatProducer::new(1, 100);
        assert!(p.poll(us(0), NmtState::PreOperational).is_some());
        assert!(p.poll(us(50_000), NmtState::PreOperational).is_none());
        assert!(p.poll(us(100_000), NmtState::PreOperational).is_some());
        // A long stall gives one frame, not a burst.
        assert!(p.poll(us(1_000_000), NmtState::Operational).is_some());
        assert!(p.poll(us(1_000_001), NmtState::Operational).is_none());
        assert_eq!(p.next_deadline(), Some(us(1_100_000)));
        let mut off = HeartbeatProducer::new(1, 0);
        assert!(off.poll(us(0), NmtState::Operational).is_none());
    }

    #[test]
    fn consumer_detects_loss_and_recovery() {
        let mut c = HeartbeatConsumer::new(1, 100);
        assert_eq!(c.handle_timeout(us(10_000_000)), None, "not monitoring before the first heartbeat");
        let hb = encode(1, NmtState::PreOperational);
        assert_eq!(c.handle_frame(&hb, us(0)), Ok(Some(HeartbeatEvent::StateChanged(NmtState::PreOperational))));
        assert_eq!(c.handle_frame(&hb, us(90_000)), Ok(None));
        assert_eq!(c.handle_timeout(us(150_000)), None);
        assert_eq!(c.handle_timeout(us(190_001)), Some(HeartbeatEvent::Lost));
        assert_eq!(c.handle_timeout(us(300_000)), None, "reported once");
        assert!(c.is_lost());
        assert_eq!(c.handle_frame(&encode(1, NmtState::BootUp), us(400_000)), Ok(Some(HeartbeatEvent::BootUp)));
        assert!(!c.is_lost());
        // Other nodes' heartbeats are not ours.
        assert_eq!(c.handle_frame(&encode(2, NmtState::Operational), us(0)), Ok(None));
        assert!(c.handle_frame(&Frame::parse("701#0505").unwrap(), us(0)).is_err());
        assert!(c.handle_frame(&Frame::parse("701#33").unwrap(), us(0)).is_err());
    }
}
