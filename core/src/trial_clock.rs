//! One time base for every channel of a trial's log.
//!
//! Trial time 0 is the instant the cycles begin (the end of the drives' boot and
//! set-up). Every record the session logs, `/control`, `/timing`, `/can`,
//! `/events` alike, carries its trial time in `t`, and every sink stamps
//! `log_time` = the trial's start in ns since the Unix epoch plus that time, so
//! Foxglove lays all channels on one axis and two trials of one day are told
//! apart. What happens before the start (boot, SDO set-up) has negative times.
//!
//! Real-time pacing: trial time is CLOCK_MONOTONIC since the start, read when
//! the thing happened. Lockstep: the emulated plant advances one period per
//! cycle, whatever the wall clock does, so trial time is the cycle's number times
//! the period, plus, within a cycle, the wall time since its wake capped below a
//! period (it orders the cycle's frames, and keeps them inside their cycle). A
//! lockstep trial's `/control` times are then the same on every run and every
//! transport, as its trajectory is.
//!
//! Sans-IO: instants are passed in; the clock reads nothing itself.

use crate::rt::Pacing;
use drivers::time::{Duration, Instant};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Where a trial's time 0 lies on the host's clocks: the `clock` metadata of its
/// log, and the first item the sinks are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TrialStart {
    /// Trial time 0 in ns since the Unix epoch (CLOCK_REALTIME then).
    pub unix_ns: u64,
    /// Trial time 0 on the host's CLOCK_MONOTONIC, ns (what an emulator child on
    /// the same host stamps its truth with).
    pub monotonic_ns: u64,
    /// True when trial time follows the wall clock (real time, HIL); false in
    /// lockstep, where it is the cycle count times the period.
    pub wall_clock: bool,
}

impl TrialStart {
    /// `log_time` of an item at trial time `t` s: the start plus `t`, never
    /// before the epoch.
    pub fn log_time_ns(&self, t: f64) -> u64 {
        // In integers: an epoch time in ns needs 61 bits, more than an f64 holds
        // exactly (its step there is 256 ns).
        let ns = self.unix_ns as i128 + (t * 1e9).round() as i128;
        ns.clamp(0, u64::MAX as i128) as u64
    }

    /// The start as UTC, RFC 3339 with nanoseconds (`2026-12-23T22:27:52.123456789Z`).
    pub fn utc(&self) -> String {
        utc_rfc3339(self.unix_ns)
    }

    /// Trial time, s, of an instant on the host's CLOCK_MONOTONIC (ns).
    pub fn t_of_monotonic(&self, ns: u64) -> f64 {
        (ns as i128 - self.monotonic_ns as i128) as f64 * 1e-9
    }
}

/// `ns` since the Unix epoch as RFC 3339 UTC. Written here (a civil-from-days
/// conversion, Howard Hinnant's algorithm) rather than pulling a date crate into
/// the real-time core for one line of metadata.
pub fn utc_rfc3339(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:09}Z", rem / 3600, rem % 3600 / 60, rem % 60, ns % 1_000_000_000)
}

/// The session's trial clock.
#[derive(Debug, Clone, Copy)]
pub struct TrialClock {
    pacing: Pacing,
    period: Duration,
    /// When the session began: times before the start are measured from here
    /// until the start is known, then moved (see [`TrialClock::start`]).
    origin: Instant,
    zero: Option<Instant>,
    /// Cycles begun since the start.
    cycles: u64,
    wake: Instant,
    cycle_t: f64,
}

impl TrialClock {
    /// A clock for a session that begins at `origin`.
    pub fn new(pacing: Pacing, period: Duration, origin: Instant) -> TrialClock {
        TrialClock { pacing, period, origin, zero: None, cycles: 0, wake: origin, cycle_t: 0.0 }
    }

    /// Set trial time 0 at `now` (on CLOCK_MONOTONIC, with the epoch time
    /// `unix_ns` read at the same moment). Returns the start, and how far to move
    /// the times given before it (add to each): they were measured from the
    /// session's origin.
    pub fn start(&mut self, now: Instant, unix_ns: u64) -> (TrialStart, f64) {
        self.zero = Some(now);
        self.wake = now;
        let shift = -(now - self.origin).as_secs_f64();
        let start = TrialStart { unix_ns, monotonic_ns: now.as_nanos(), wall_clock: self.pacing == Pacing::Realtime };
        (start, shift)
    }

    /// True once [`TrialClock::start`] was called.
    pub fn started(&self) -> bool {
        self.zero.is_some()
    }

    /// A cycle begins at `wake`: its trial time is the wake's (real time) or its
    /// number times the period (lockstep; the first cycle is at one period, as a
    /// paced loop's first deadline is).
    pub fn begin_cycle(&mut self, wake: Instant) {
        self.cycles += 1;
        self.wake = wake;
        self.cycle_t = match (self.pacing, self.zero) {
            (Pacing::Lockstep, _) => self.cycles as f64 * self.period.as_secs_f64(),
            (Pacing::Realtime, Some(z)) => (wake - z).as_secs_f64(),
            (Pacing::Realtime, None) => (wake - self.origin).as_secs_f64(),
        };
    }

    /// The trial time of the current cycle (its wake), s.
    pub fn cycle_t(&self) -> f64 {
        self.cycle_t
    }

    /// The trial time of `now`, s; before the start, the time since the session
    /// began (to be moved by the shift [`TrialClock::start`] gives).
    pub fn at(&self, now: Instant) -> f64 {
        match (self.zero, self.pacing) {
            (None, _) => (now - self.origin).as_secs_f64(),
            (Some(z), Pacing::Realtime) => (now - z).as_secs_f64(),
            (Some(_), Pacing::Lockstep) => {
                // Within the cycle, capped just below a period: the next cycle's
                // items come after this one's, whatever the wall clock did.
                let cap = self.period.as_secs_f64() * (1.0 - 1e-3);
                self.cycle_t + (now - self.wake).as_secs_f64().min(cap)
            }
        }
    }
}

/// The host's CLOCK_REALTIME now, ns since the Unix epoch.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_micros(1000);

    fn ms(t: u64) -> Instant {
        Instant::from_micros(t * 1000)
    }

    #[test]
    fn utc_of_known_instants() {
        assert_eq!(utc_rfc3339(0), "1970-01-01T00:00:00.000000000Z");
        // 2000-02-29 12:34:56.5 UTC (a leap day of a century leap year): 951827696 s.
        assert_eq!(utc_rfc3339(951_827_696_500_000_000), "2000-02-29T12:34:56.500000000Z");
        // 2026-12-23T00:00:00Z = 1797984000 s.
        assert_eq!(utc_rfc3339(1_797_984_000_000_000_000), "2026-12-23T00:00:00.000000000Z");
    }

    /// Lockstep: cycles at k·T whatever the wall clock did; items within a cycle
    /// ordered and kept inside it; times before the start move by the shift.
    #[test]
    fn lockstep_times_are_cycles_times_the_period() {
        let mut c = TrialClock::new(Pacing::Lockstep, P, ms(100));
        let before = c.at(ms(150));
        assert_eq!(before, 0.05);
        let (s, shift) = c.start(ms(400), 5_000_000_000);
        assert_eq!((s.wall_clock, s.monotonic_ns), (false, 400_000_000));
        // What was logged 250 ms before the start lands at −0.25 s.
        assert!((before + shift + 0.25).abs() < 1e-12, "{shift}");
        c.begin_cycle(ms(400) + Duration::from_micros(30));
        assert_eq!(c.cycle_t(), 0.001);
        let inside = c.at(ms(400) + Duration::from_micros(130));
        assert!((inside - 0.0011).abs() < 1e-12, "{inside}");
        // A stall of 50 ms inside the cycle stays inside it.
        assert!(c.at(ms(450)) < 0.002);
        c.begin_cycle(ms(451));
        assert_eq!(c.cycle_t(), 0.002);
        assert_eq!(s.log_time_ns(-0.3), 4_700_000_000);
        assert_eq!(s.log_time_ns(0.002), 5_002_000_000);
    }

    #[test]
    fn real_time_follows_the_monotonic_clock() {
        let mut c = TrialClock::new(Pacing::Realtime, P, ms(100));
        let (s, _) = c.start(ms(200), 1);
        c.begin_cycle(ms(203));
        assert_eq!(c.cycle_t(), 0.003);
        assert_eq!(c.at(ms(250)), 0.05);
        assert!(s.wall_clock);
        assert!((s.t_of_monotonic(210_000_000) - 0.01).abs() < 1e-12);
    }
}
