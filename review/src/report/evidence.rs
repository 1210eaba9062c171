//! The timing evidence of a trial and, for a HIL trial, what the emulated arm
//! really did: pure functions of the `/timing` and `/truth` records (and, for the
//! true contouring error, of the logged set-up's arm and contour).
//!
//! A contouring error measured from the encoders says what the loop saw; the
//! truth says what the arm did. A loop on a bus with latency can look good to
//! itself and still miss the contour, so the report puts the two side by side,
//! with the latencies that separate them.

use super::summary::{percentiles, Percentiles};
use crate::log::{TimingRecord, TruthRecord};
use arm::{ArmParams, Vec2};
use gateway_core::control::Contour;
use serde::Serialize;

/// A count over a trial, and the same per 10 000 cycles, so that trials of
/// different lengths compare.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Rate {
    /// How many in the whole trial.
    pub total: u64,
    /// `total` per 10 000 cycles logged in `/timing` (0 without cycles).
    pub per_10k_cycles: f64,
}

/// `total` against `cycles`.
pub fn rate(total: u64, cycles: u64) -> Rate {
    let per_10k_cycles = if cycles == 0 { 0.0 } else { total as f64 * 1e4 / cycles as f64 };
    Rate { total, per_10k_cycles }
}

/// The UDP link's losses (a CAN-over-UDP bus only).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct Datagrams {
    /// Datagrams missing by the peer's sequence numbers.
    pub lost: u64,
    /// Datagrams malformed or from another address, dropped.
    pub rejected: u64,
}

/// What `/timing` says about the loop's latencies and the replies it missed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct TimingEvidence {
    /// `/timing` records: the cycles the rates are per.
    pub cycles: u64,
    /// From the cycle's start on the bus (its SYNC, or its commands for a protocol
    /// without SYNC) to the last of the cycle's samples received, µs, over the
    /// cycles that had a sample (`feedback_us` > 0; n = 0 for a log from before
    /// the field).
    pub feedback_us: Percentiles,
    /// How old each joint's sample was when the controller ran on it, µs, over
    /// the cycles with a sample of that joint (`sample_age_us` > 0: 0 is logged
    /// for none). A missed reply leaves the previous sample in use, older.
    pub sample_age_us: [Percentiles; 2],
    /// Deadline misses: the periods skipped (`overruns` at the end).
    pub deadline_misses: Rate,
    /// Samples that missed their cycle's deadline and came later
    /// (`late_replies` at the end).
    pub late_replies: Rate,
    /// Cycles in which some drive's sample did not come in time (`missing` ≠ 0).
    pub missing_sample_cycles: Rate,
    /// The UDP link's losses, when it lost or dropped any.
    pub datagrams: Option<Datagrams>,
}

/// The timing evidence of `timing`. Cumulative counters are taken at their
/// largest (the last record's, read in order; a record lost from the ring does
/// not lower it).
pub fn timing_evidence(timing: &[TimingRecord]) -> TimingEvidence {
    let cycles = timing.len() as u64;
    let last = |f: fn(&TimingRecord) -> u64| timing.iter().map(f).max().unwrap_or(0);
    let mut feedback: Vec<f64> = timing.iter().map(|t| t.feedback_us).filter(|x| *x > 0.0).collect();
    let age = |j: usize| {
        let mut v: Vec<f64> = timing.iter().map(|t| t.sample_age_us[j]).filter(|x| *x > 0.0).collect();
        percentiles(&mut v)
    };
    let datagrams = Datagrams { lost: last(|t| t.datagrams_lost), rejected: last(|t| t.datagrams_rejected) };
    TimingEvidence {
        cycles,
        feedback_us: percentiles(&mut feedback),
        sample_age_us: [age(0), age(1)],
        deadline_misses: rate(last(|t| t.overruns), cycles),
        late_replies: rate(last(|t| t.late_replies), cycles),
        missing_sample_cycles: rate(timing.iter().filter(|t| t.missing != 0).count() as u64, cycles),
        datagrams: (datagrams != Datagrams::default()).then_some(datagrams),
    }
}

/// When each cycle's commands went out, trial time, s, ascending: the `/timing`
/// record's `t` (the cycle's wake) plus its `work_us` (which runs to the commands
/// sent: they go out at the end of the work).
pub fn command_times(timing: &[TimingRecord]) -> Vec<f64> {
    let mut sent: Vec<f64> = timing.iter().map(|t| t.t + t.work_us * 1e-6).filter(|s| s.is_finite()).collect();
    sent.sort_by(f64::total_cmp);
    sent
}

/// Torque sent → applied delays, µs: for each joint and each instant `a` at
/// which the emulated drive's torque took effect (`applied_t` in `/truth`), the
/// time since the latest command the gateway sent at or before `a`
/// ([`command_times`]): a − max{s ≤ a}.
///
/// An instant repeated by consecutive `/truth` records (a torque held over
/// cycles, no new command) is one application and counts once. An instant before
/// the first command sent (a CiA 402 drive applies zero at its first SYNCs) has
/// no command to measure from and is left out.
///
/// What it means: the age of the newest command at the moment a torque took
/// effect. When that newest command is the one that acted, as on a bus that
/// delivers every command before the next instant, it is the command's latency
/// from leaving the gateway to acting on the arm: the wire, the drive's
/// processing and, on CiA 402, the wait for the next SYNC (cyclic synchronous
/// mode applies a command one period late). A command still on the wire at `a`,
/// or lost, makes it the age of a newer command than the one that acted, so
/// smaller than that command's latency; a torque changed by a drive's own
/// watchdog or fault (ODrive, MIT mode) counts from the last command before it.
pub fn applied_delays_us(timing: &[TimingRecord], truth: &[TruthRecord]) -> Vec<f64> {
    let sent = command_times(timing);
    let mut out = Vec::new();
    let mut previous: [Option<f64>; 2] = [None; 2];
    for r in truth {
        for (prev, applied) in previous.iter_mut().zip(r.applied_t) {
            let Some(a) = applied else { continue };
            if *prev == Some(a) {
                continue;
            }
            *prev = Some(a);
            // The commands sent at or before a: the first `n` of the sorted times.
            let n = sent.partition_point(|s| *s <= a);
            if n > 0 {
                out.push((a - sent[n - 1]) * 1e6);
            }
        }
    }
    out
}

/// The true contouring error of each `/truth` record, (t, e_c) in s and m: the
/// tip by forward kinematics from the true joint angles and `arm` (the logged
/// set-up's, which the emulated plant shares), its signed distance to `contour`
/// as the controller computes `e_c` from the encoders'.
pub fn true_contouring_errors(truth: &[TruthRecord], arm: &ArmParams, contour: &dyn Contour) -> Vec<(f64, f64)> {
    truth
        .iter()
        .map(|r| {
            let y = arm::forward(arm, &Vec2::new(r.q[0], r.q[1]));
            (r.t, contour.contouring_error(&y))
        })
        .collect()
}

/// Peak |e| and RMS e of the errors `e` with from ≤ t < until; None when none.
pub fn peak_rms_between(e: &[(f64, f64)], from: f64, until: f64) -> Option<(f64, f64, usize)> {
    let w: Vec<f64> = e.iter().filter(|(t, _)| *t >= from && *t < until).map(|(_, x)| *x).collect();
    (!w.is_empty()).then(|| {
        let peak = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let rms = (w.iter().map(|x| x * x).sum::<f64>() / w.len() as f64).sqrt();
        (peak, rms, w.len())
    })
}

/// What `/truth` says (a HIL trial's emulated arm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct TruthFigures {
    /// `/truth` records (the emulator's cycles).
    pub records: usize,
    /// Torque sent → applied, µs ([`applied_delays_us`]; n: the applications
    /// measured, both joints).
    pub applied_delay_us: Percentiles,
    /// The modelled wire's load at the last record, % (its mean so far; 0 without
    /// the bus model).
    pub bus_load_percent: f64,
    /// Frames the modelled wire delivered late, at the last record.
    pub late_frames: u64,
    /// `/truth` records in the steady-state window: from the measured figure's
    /// start to one period past the last `/control` record (the plant's cycles
    /// after the loop stopped are the safe stop, not steady state).
    pub window_records: usize,
    /// Peak |e_c| of the true tip in that window, m (None: no set-up to compute
    /// it by, or no record in the window).
    pub peak_ec: Option<f64>,
    /// RMS e_c of the true tip in that window, m.
    pub rms_ec: Option<f64>,
}

/// The truth figures of a log (None: it has no `/truth`). `window` is the
/// steady state, from ≤ t < until; `arm_contour`, from the logged set-up, gives
/// the true contouring error.
pub fn truth_figures(
    timing: &[TimingRecord],
    truth: &[TruthRecord],
    window: (f64, f64),
    arm_contour: Option<(&ArmParams, &dyn Contour)>,
) -> Option<TruthFigures> {
    let last = truth.last()?;
    let mut delays = applied_delays_us(timing, truth);
    let e = arm_contour.map(|(arm, contour)| true_contouring_errors(truth, arm, contour));
    let pr = e.as_deref().and_then(|e| peak_rms_between(e, window.0, window.1));
    let window_records = truth.iter().filter(|r| r.t >= window.0 && r.t < window.1).count();
    Some(TruthFigures {
        records: truth.len(),
        applied_delay_us: percentiles(&mut delays),
        bus_load_percent: last.bus_load_percent,
        late_frames: last.late_frames,
        window_records,
        peak_ec: pr.map(|p| p.0),
        rms_ec: pr.map(|p| p.1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use gateway_core::control::contour::CircleField;

    fn timing(t: f64, work_us: f64) -> TimingRecord {
        TimingRecord { t, work_us, ..Default::default() }
    }

    fn applied(t: f64, a: [Option<f64>; 2]) -> TruthRecord {
        TruthRecord { t, applied_t: a, ..Default::default() }
    }

    #[test]
    fn rates_per_ten_thousand_cycles() {
        assert_eq!(rate(3, 4000), Rate { total: 3, per_10k_cycles: 7.5 });
        assert_eq!(rate(0, 0), Rate { total: 0, per_10k_cycles: 0.0 });
    }

    #[test]
    fn timing_evidence_of_known_cycles() {
        // 10 cycles: feedback 10..90 µs in 9 of them, none in the 10th; joint 2
        // never had a sample; two cycles missed a reply, one came late.
        let recs: Vec<TimingRecord> = (0..10u64)
            .map(|k| TimingRecord {
                t: k as f64 * 1e-3,
                feedback_us: if k == 9 { 0.0 } else { 10.0 * (k + 1) as f64 },
                sample_age_us: [5.0 + k as f64, 0.0],
                missing: if k == 3 || k == 7 { 1 } else { 0 },
                late_replies: u64::from(k >= 4),
                overruns: u64::from(k >= 8) * 2,
                ..Default::default()
            })
            .collect();
        let e = timing_evidence(&recs);
        assert_eq!(e.cycles, 10);
        // Nearest rank over 9 samples: the median is the 5th, p99 the 9th.
        assert_eq!(
            (e.feedback_us.n, e.feedback_us.median, e.feedback_us.p99, e.feedback_us.max),
            (9, 50.0, 90.0, 90.0)
        );
        assert_eq!((e.sample_age_us[0].n, e.sample_age_us[0].median, e.sample_age_us[0].max), (10, 9.0, 14.0));
        assert_eq!(e.sample_age_us[1].n, 0);
        assert_eq!(e.deadline_misses, Rate { total: 2, per_10k_cycles: 2000.0 });
        assert_eq!(e.late_replies, Rate { total: 1, per_10k_cycles: 1000.0 });
        assert_eq!(e.missing_sample_cycles, Rate { total: 2, per_10k_cycles: 2000.0 });
        assert_eq!(e.datagrams, None);
        let mut udp = recs.clone();
        udp[5].datagrams_rejected = 1;
        assert_eq!(timing_evidence(&udp).datagrams, Some(Datagrams { lost: 0, rejected: 1 }));
        // A log from before the fields: no latencies, nothing missed.
        let old = timing_evidence(&[TimingRecord::default(); 3]);
        assert_eq!((old.feedback_us.n, old.sample_age_us[0].n, old.late_replies.total), (0, 0, 0));
    }

    #[test]
    fn sent_to_applied_from_the_latest_command_before() {
        // Commands out at 1.4, 2.4, 3.4 ms (wake + 400 µs of work); records out of
        // order are sorted.
        let t = [timing(2e-3, 400.0), timing(1e-3, 400.0), timing(3e-3, 400.0)];
        assert_eq!(command_times(&t).len(), 3);
        let truth = [
            // Before any command: not measured.
            applied(1.05e-3, [Some(1.05e-3), None]),
            // Joint 1 at the next SYNC (650 µs after 1.4 ms); joint 2 on arrival.
            applied(2.05e-3, [Some(2.05e-3), Some(1.52e-3)]),
            // Joint 2 held: the same instant again counts once.
            applied(3.05e-3, [Some(3.05e-3), Some(1.52e-3)]),
            // Exactly at a sending time: that command, 0 µs.
            applied(3.5e-3, [Some(3e-3 + 400.0 * 1e-6), None]),
        ];
        let d = applied_delays_us(&t, &truth);
        let want = [650.0, 120.0, 650.0, 0.0];
        assert_eq!(d.len(), want.len(), "{d:?}");
        for (a, b) in d.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{d:?}");
        }
        assert!(applied_delays_us(&[], &truth).is_empty());
    }

    #[test]
    fn true_error_of_an_arm_turned_about_its_base() {
        // Turning joint 1 by δ turns the tip about the base by δ: from the circle's
        // point nearest the base, (yc − r0, 0), the tip goes to ρ(cos δ, sin δ),
        // ρ = yc − r0, at a distance √(ρ² + yc² − 2ρ·yc·cos δ) from the centre.
        let arm = ArmParams::CICESE;
        let c = CircleField::PAPER;
        let rho = c.center[0] - c.radius;
        let q = arm::kinematics::inverse(&arm, &Vec2::new(rho, 0.0), 1.0).unwrap();
        let delta = 0.01;
        let r = TruthRecord { t: 1.0, q: [q[0] + delta, q[1]], ..Default::default() };
        let e = true_contouring_errors(&[r], &arm, &c);
        let d = (rho * rho + c.center[0].powi(2) - 2.0 * rho * c.center[0] * delta.cos()).sqrt();
        assert!((e[0].1 - (c.radius - d)).abs() < 1e-12, "{e:?} vs {}", c.radius - d);
        let (peak, rms, n) = peak_rms_between(&e, 0.0, 2.0).unwrap();
        assert_eq!(n, 1);
        assert!((peak - (c.radius - d).abs()).abs() < 1e-12 && (rms - peak).abs() < 1e-15);
        assert!(peak_rms_between(&e, 1.5, 2.0).is_none());
    }
}
