//! The CAN controller's faults as the session counts and logs them.
//!
//! A damaged bus reports one bus error per damaged frame: thousands a second,
//! more than the log ring (and a reader) can take. Every fault is counted here;
//! per kind, the first of each [`LOG_INTERVAL`] is logged, carrying the count of
//! those left out since the previous one like it, so that the log says how many
//! there were without holding each one. The controller's state changes are told
//! apart (warning, error passive, back to error active: each its own first of the
//! second), so a warning never hides the error passive that follows it. At most
//! 12 events a second, whatever the storm. Sans-IO: time comes in as an argument.

use drivers::bus::errors::crtl;
use drivers::bus::{BusFault, BusFaultKind};
use drivers::time::{Duration, Instant};

/// At most one logged fault of each kind per this interval.
pub const LOG_INTERVAL: Duration = Duration::from_millis(1000);

/// What [`BusFaultLog::note`] says to log about the fault it was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ToLog {
    /// Faults of this kind so far, this one included.
    pub count: u64,
    /// Faults of this kind since the previous logged one, not logged.
    pub unlogged: u64,
}

const KINDS: usize = BusFaultKind::ALL.len();
/// Each kind is one slot, except the controller's reports: one slot per state
/// (overflow or unspecified, warning, error passive, back to error active).
const SLOTS: usize = KINDS + 3;

/// The slot `f` is limited in.
fn slot(f: &BusFault) -> usize {
    match *f {
        BusFault::Crtl { status } if status & (crtl::RX_PASSIVE | crtl::TX_PASSIVE) != 0 => KINDS,
        BusFault::Crtl { status } if status & (crtl::RX_WARNING | crtl::TX_WARNING) != 0 => KINDS + 1,
        BusFault::Crtl { status } if status & crtl::ACTIVE != 0 => KINDS + 2,
        _ => f.kind().index(),
    }
}

/// Per-kind counts, and per slot the time it was last logged.
#[derive(Debug, Clone, Default)]
pub struct BusFaultLog {
    count: [u64; KINDS],
    last: [Option<Instant>; SLOTS],
    unlogged: [u64; SLOTS],
}

impl BusFaultLog {
    /// Nothing counted yet.
    pub fn new() -> BusFaultLog {
        BusFaultLog::default()
    }

    /// Count one fault `f` at `now`; what to log about it, when it is to be
    /// logged (the first like it, or the first [`LOG_INTERVAL`] after the previous
    /// logged one like it).
    pub fn note(&mut self, f: &BusFault, now: Instant) -> Option<ToLog> {
        let k = f.kind().index();
        let s = slot(f);
        self.count[k] += 1;
        match self.last[s] {
            Some(at) if now.saturating_since(at) < LOG_INTERVAL => {
                self.unlogged[s] += 1;
                None
            }
            _ => {
                self.last[s] = Some(now);
                let unlogged = std::mem::take(&mut self.unlogged[s]);
                Some(ToLog { count: self.count[k], unlogged })
            }
        }
    }

    /// Faults of `kind` so far.
    pub fn count(&self, kind: BusFaultKind) -> u64 {
        self.count[kind.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_ms(ms: u64) -> Instant {
        Instant::from_nanos(ms * 1_000_000)
    }

    #[test]
    fn a_storm_logs_the_first_of_each_second_with_the_count_left_out() {
        let mut log = BusFaultLog::new();
        // 10 bus errors a millisecond for 2.5 s: 25,000 faults.
        let mut logged = Vec::new();
        for ms in 0..2500 {
            for _ in 0..10 {
                if let Some(l) = log.note(&BusFault::BusError, at_ms(ms)) {
                    logged.push((ms, l));
                }
            }
        }
        assert_eq!(
            logged,
            vec![
                (0, ToLog { count: 1, unlogged: 0 }),
                (1000, ToLog { count: 10_001, unlogged: 9_999 }),
                (2000, ToLog { count: 20_001, unlogged: 9_999 }),
            ]
        );
        assert_eq!(log.count(BusFaultKind::BusError), 25_000);
        assert_eq!(log.count(BusFaultKind::BusOff), 0);
    }

    #[test]
    fn each_kind_has_its_own_interval() {
        let mut log = BusFaultLog::new();
        let prot = BusFault::Prot { kind: 0x04, location: 0x08 };
        assert_eq!(log.note(&BusFault::BusError, at_ms(0)), Some(ToLog { count: 1, unlogged: 0 }));
        assert_eq!(log.note(&BusFault::BusError, at_ms(1)), None);
        assert_eq!(log.note(&prot, at_ms(1)), Some(ToLog { count: 1, unlogged: 0 }));
        // A violation elsewhere in the frame is the same kind, in the same slot.
        assert_eq!(log.note(&BusFault::Prot { kind: 0x01, location: 0x0A }, at_ms(1)), None);
        // Another kind in the same second is logged: a bus-off is never hidden
        // behind a storm of bus errors.
        assert_eq!(log.note(&BusFault::BusOff, at_ms(2)), Some(ToLog { count: 1, unlogged: 0 }));
        assert_eq!(log.note(&BusFault::BusError, at_ms(1000)), Some(ToLog { count: 3, unlogged: 1 }));
    }

    #[test]
    fn the_controller_states_are_told_apart() {
        let mut log = BusFaultLog::new();
        let warning = BusFault::Crtl { status: crtl::TX_WARNING };
        let passive = BusFault::Crtl { status: crtl::TX_PASSIVE | crtl::TX_WARNING };
        let active = BusFault::Crtl { status: crtl::ACTIVE };
        assert_eq!(log.note(&warning, at_ms(0)), Some(ToLog { count: 1, unlogged: 0 }));
        assert_eq!(log.note(&passive, at_ms(5)), Some(ToLog { count: 2, unlogged: 0 }));
        assert_eq!(log.note(&active, at_ms(9)), Some(ToLog { count: 3, unlogged: 0 }));
        // Flapping between warning and active: once a second each.
        for ms in 10..1000 {
            let f = if ms % 2 == 0 { warning } else { active };
            assert_eq!(log.note(&f, at_ms(ms)), None, "{ms} ms");
        }
        assert_eq!(log.note(&warning, at_ms(1000)), Some(ToLog { count: 994, unlogged: 495 }));
        assert_eq!(
            log.note(&BusFault::Crtl { status: crtl::RX_OVERFLOW }, at_ms(1000)),
            Some(ToLog { count: 995, unlogged: 0 })
        );
        assert_eq!(log.count(BusFaultKind::Crtl), 995);
    }
}
