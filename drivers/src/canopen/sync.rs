//! SYNC producer and consumer (CiA 301 §7.2.5; objects 0x1005, 0x1006, 0x1019).

use super::{cob, DecodeError};
use crate::Frame;

/// SYNC producer: one frame per communication cycle period (0x1006).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncProducer {
    cob_id: u16,
    /// 0x1019: 0 = no counter (DLC 0); 2..=240 = counter 1..=N (DLC 1).
    overflow: u8,
    counter: u8,
}

impl SyncProducer {
    /// A producer on `cob_id` with counter overflow value `overflow` (0 = no counter).
    pub fn new(cob_id: u16, overflow: u8) -> SyncProducer {
        let overflow = if overflow == 1 || overflow > 240 { 0 } else { overflow };
        SyncProducer { cob_id, overflow, counter: 0 }
    }

    /// The next SYNC frame.
    pub fn next_frame(&mut self) -> Frame {
        if self.overflow == 0 {
            return Frame::from_parts(self.cob_id, 0, [0; 8]);
        }
        self.counter = if self.counter >= self.overflow { 1 } else { self.counter + 1 };
        Frame::from_parts(self.cob_id, 1, [self.counter, 0, 0, 0, 0, 0, 0, 0])
    }
}

impl Default for SyncProducer {
    fn default() -> Self {
        SyncProducer::new(cob::SYNC, 0)
    }
}

/// A received SYNC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sync {
    /// The counter, when the producer sends one.
    pub counter: Option<u8>,
}

/// SYNC consumer: recognises SYNC frames on its COB-ID.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncConsumer {
    cob_id: u16,
}

impl SyncConsumer {
    /// A consumer on `cob_id` (0x080 by default).
    pub fn new(cob_id: u16) -> SyncConsumer {
        SyncConsumer { cob_id }
    }

    /// `Ok(Some)` for a SYNC, `Ok(None)` for other ids, `Err` for a malformed SYNC.
    pub fn handle_frame(&self, f: &Frame) -> Result<Option<Sync>, DecodeError> {
        if f.id() != self.cob_id {
            return Ok(None);
        }
        match f.len() {
            0 => Ok(Some(Sync { counter: None })),
            1 => Ok(Some(Sync { counter: Some(f.data()[0]) })),
            n => Err(DecodeError::Dlc { id: f.id(), got: n, expected: "0 or 1" }),
        }
    }
}

impl Default for SyncConsumer {
    fn default() -> Self {
        SyncConsumer::new(cob::SYNC)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_frames() {
        let mut p = SyncProducer::default();
        assert_eq!(p.next_frame().to_string(), "080#");
        let mut p = SyncProducer::new(0x80, 3);
        let s: Vec<String> = (0..4).map(|_| p.next_frame().to_string()).collect();
        assert_eq!(s, ["080#01", "080#02", "080#03", "080#01"]);
    }

    #[test]
    fn consumer() {
        let c = SyncConsumer::default();
        assert_eq!(c.handle_frame(&Frame::parse("080#").unwrap()), Ok(Some(Sync { counter: None })));
        assert_eq!(c.handle_frame(&Frame::parse("080#07").unwrap()), Ok(Some(Sync { counter: Some(7) })));
        assert_eq!(c.handle_frame(&Frame::parse("081#").unwrap()), Ok(None));
        assert!(c.handle_frame(&Frame::parse("080#0102").unwrap()).is_err());
    }
}
