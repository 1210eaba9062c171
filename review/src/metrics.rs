//! Figures of merit computed from `/control` records, and the one quantile
//! definition every figure of the project uses (report, sweep report, benches).

use gateway_core::record::ControlRecord;

/// Contouring-error figures over the steady-state window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContouringSummary {
    /// Start of the window, s.
    pub from: f64,
    /// Peak |e_c| in the window, m.
    pub peak: f64,
    /// RMS e_c in the window, m.
    pub rms: f64,
    /// Records in the window.
    pub samples: usize,
}

/// Peak and RMS contouring error from `from` seconds on (the paper's steady state is
/// the second half of a 10 s trial). `None` when no record falls in the window.
pub fn contouring<R>(records: &[ControlRecord<R>], from: f64) -> Option<ContouringSummary> {
    let (mut peak, mut sq, mut n) = (0.0f64, 0.0f64, 0usize);
    for r in records.iter().filter(|r| r.t >= from) {
        peak = peak.max(r.e_c.abs());
        sq += r.e_c * r.e_c;
        n += 1;
    }
    (n > 0).then(|| ContouringSummary { from, peak, rms: (sq / n as f64).sqrt(), samples: n })
}

/// Seconds of control the records cover: from the first record's trial time to
/// the last's (a log's `/control` starts at the first control cycle, a few
/// enable cycles after trial time 0; logs from before the one time base start at 0).
pub fn control_seconds<R>(records: &[ControlRecord<R>]) -> f64 {
    match (records.first(), records.last()) {
        (Some(a), Some(b)) => b.t - a.t,
        _ => 0.0,
    }
}

/// Where the steady-state window of a trial of `seconds` starts, in trial time:
/// halfway through the control that was logged (at most `seconds` of it), from
/// the first control record. What `gateway trial` and the sweeps report.
pub fn steady_from<R>(records: &[ControlRecord<R>], seconds: f64) -> f64 {
    let t0 = records.first().map_or(0.0, |r| r.t);
    t0 + control_seconds(records).min(seconds) / 2.0
}

/// Improvement of `better` over `base` in %: 100·(base − better)/base (the paper's
/// 64.16 % is this with the peaks 2.4 mm and 0.86 mm).
pub fn improvement_percent(base: f64, better: f64) -> f64 {
    100.0 * (base - better) / base
}

/// The `q`-quantile (0 ≤ q ≤ 1) of `sorted` (ascending) by nearest rank: the
/// smallest sample with at least a share `q` of the sample at or below it (Hyndman
/// and Fan's definition 1). Always one of the samples, never an interpolated value
/// between them: a p99 latency is a latency that happened. NaN when empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// [`quantile`] of an unsorted sample, which it sorts (NaNs last).
pub fn quantile_of(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    quantile(v, q)
}

/// The median by [`quantile`].
pub fn median(v: &[f64]) -> f64 {
    quantile_of(&mut v.to_vec(), 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles_are_samples() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        // Rank ⌈q·n⌉: 0.5 → 5th, 0.95 → 10th, 0.91 → 10th, 0.9 → 9th, 0 → the first.
        assert_eq!(quantile(&v, 0.5), 5.0);
        assert_eq!(quantile(&v, 0.9), 9.0);
        assert_eq!(quantile(&v, 0.91), 10.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 10.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert!(quantile(&[], 0.5).is_nan());
        // 1000 samples: p99 is the 990th, p99.9 the 999th.
        let w: Vec<f64> = (1..=1000).map(f64::from).collect();
        assert_eq!((quantile(&w, 0.99), quantile(&w, 0.999)), (990.0, 999.0));
    }

    #[test]
    fn paper_improvement() {
        assert!((improvement_percent(2.4, 0.86) - 64.1667).abs() < 1e-3);
    }

    #[test]
    fn window_peak_and_rms() {
        let recs: Vec<ControlRecord<()>> = (0..10)
            .map(|k| ControlRecord { t: k as f64, e_c: if k % 2 == 0 { 0.003 } else { -0.004 }, ..Default::default() })
            .collect();
        let s = contouring(&recs, 5.0).unwrap();
        assert_eq!(s.samples, 5);
        assert_eq!(s.peak, 0.004);
        let rms = ((2.0 * 0.003f64.powi(2) + 3.0 * 0.004f64.powi(2)) / 5.0).sqrt();
        assert!((s.rms - rms).abs() < 1e-15);
        assert!(contouring(&recs, 11.0).is_none());
    }
}
