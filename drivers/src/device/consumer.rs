//! The device as a heartbeat consumer (CiA 301 §7.2.8.3.2.2, object 0x1016): one
//! monitor per used entry `node << 16 | time_ms`, each watching from the first
//! heartbeat its producer sends after the entry was written.

use super::objects::DriveObjects;
use crate::canopen::heartbeat::{HeartbeatConsumer, HeartbeatEvent};
use crate::canopen::{cob, DecodeError};
use crate::time::Instant;
use crate::Frame;

/// The monitors of one device's 0x1016 entries.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Consumers {
    /// (0x1016 sub-index, its monitor when the entry is in use).
    entries: Vec<(u8, Option<HeartbeatConsumer>)>,
}

impl Consumers {
    /// Monitors for the entries `od` holds now, none of them watching yet.
    pub fn of(od: &DriveObjects) -> Consumers {
        let entries =
            od.consumer_subs().map(|s| (s, od.consumer(s).map(|(n, ms)| HeartbeatConsumer::new(n, ms)))).collect();
        Consumers { entries }
    }

    /// Entry `sub` was written: its monitor starts over, waiting for the first
    /// heartbeat.
    pub fn update(&mut self, od: &DriveObjects, sub: u8) {
        if let Some(e) = self.entries.iter_mut().find(|e| e.0 == sub) {
            e.1 = od.consumer(sub).map(|(n, ms)| HeartbeatConsumer::new(n, ms));
        }
    }

    /// True for a heartbeat id (0x701..=0x77F).
    pub fn is_heartbeat(f: &Frame) -> bool {
        f.id() > cob::HEARTBEAT && f.id() <= cob::HEARTBEAT + 0x7F
    }

    /// Feed a heartbeat frame; a malformed one from a watched producer is an error.
    pub fn handle_frame(&mut self, f: &Frame, now: Instant) -> Result<(), DecodeError> {
        for c in self.entries.iter_mut().filter_map(|e| e.1.as_mut()) {
            c.handle_frame(f, now)?;
        }
        Ok(())
    }

    /// The producer whose heartbeat has just been lost, if one has (each loss is
    /// reported once; watching resumes with its next heartbeat).
    pub fn handle_timeout(&mut self, now: Instant) -> Option<u8> {
        self.entries.iter_mut().filter_map(|e| e.1.as_mut()).find_map(|c| {
            matches!(c.handle_timeout(now), Some(HeartbeatEvent::Lost)).then(|| (c.object_value() >> 16) as u8)
        })
    }

    /// When a monitor next runs out.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.entries.iter().filter_map(|e| e.1.as_ref()?.next_deadline()).min()
    }
}
