//! `gateway identify`: the joints' Dahl friction (fv, fc, σ0) fitted from a logged
//! trial, with uncertainties. Pure functions over `/control` records.
//!
//! The friction torque is what the rigid-body model (1) leaves of the torque that
//! acted: f = τ − M(q)q̈ − C(q, q̇)q̇ − g(q), with q̇ and q̈ from a local quadratic
//! (Savitzky–Golay) fit of the logged encoder angles, and τ the torque commanded one
//! to two periods before (the synchronous-PDO delay; the lag is chosen by the fit).
//! The Dahl model (3)–(4), f = σ0 z + fv q̇ with ż = q̇ − σ0/fc |q̇| z, is written
//! with w = σ0 z / fc ∈ [−1, 1]: f = fc w + fv q̇ and ẇ = κ(q̇ − |q̇| w), κ = σ0/fc.
//! For each κ on a grid, w follows from q̇ by the exact step and (fc, fv) by linear
//! least squares; the κ with the smallest residual wins, and σ0 = κ fc.

use crate::log::LoggedControl;
use arm::dynamics::{coriolis, gravity, inertia};
use arm::friction::dahl_step;
use arm::{ArmParams, Vec2};
use serde::Serialize;

/// Half-width of the derivative window, samples (±20 ms at 1 kHz).
pub const HALF_WINDOW: usize = 20;

/// One joint's fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointFit {
    /// Viscous coefficient, N·m·s/rad, and its standard error.
    pub fv: (f64, f64),
    /// Coulomb level, N·m, and its standard error.
    pub fc: (f64, f64),
    /// Bristle stiffness σ0, N·m/rad, and the range of the blocks' values.
    pub sigma0: (f64, f64, f64),
    /// RMS of what the fitted model leaves of f, N·m.
    pub residual_rms: f64,
    /// RMS of f itself, N·m.
    pub friction_rms: f64,
}

/// The whole fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identified {
    /// Per joint.
    pub joints: [JointFit; 2],
    /// Samples used.
    pub samples: usize,
    /// Torque lag chosen, periods (halves: the mean of two commands).
    pub lag_periods: f64,
}

/// q̇ and q̈ at the window's centre from a local quadratic fit of `q` (2m+1 samples,
/// spacing `t`): closed-form Savitzky–Golay weights.
pub fn sg_derivatives(q: &[f64], t: f64) -> (f64, f64) {
    let m = (q.len() / 2) as i64;
    let n = (2 * m + 1) as f64;
    let s2: f64 = (-m..=m).map(|j| (j * j) as f64).sum();
    let mean = s2 / n;
    let s4: f64 = (-m..=m).map(|j| ((j * j) as f64 - mean).powi(2)).sum();
    let (mut d1, mut d2) = (0.0, 0.0);
    for (k, j) in (-m..=m).enumerate() {
        d1 += j as f64 * q[k];
        d2 += ((j * j) as f64 - mean) * q[k];
    }
    (d1 / (s2 * t), 2.0 * d2 / (s4 * t * t))
}

/// Least squares of y on two regressors: (coefficients, RSS).
fn ls2(a: &[(f64, f64)], y: &[f64]) -> ([f64; 2], f64) {
    let (mut s11, mut s12, mut s22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (&(x1, x2), &v) in a.iter().zip(y) {
        s11 += x1 * x1;
        s12 += x1 * x2;
        s22 += x2 * x2;
        b1 += x1 * v;
        b2 += x2 * v;
    }
    let det = s11 * s22 - s12 * s12;
    if det.abs() < 1e-300 {
        return ([0.0; 2], f64::INFINITY);
    }
    let c = [(s22 * b1 - s12 * b2) / det, (s11 * b2 - s12 * b1) / det];
    let rss: f64 = a.iter().zip(y).map(|(&(x1, x2), &v)| (v - c[0] * x1 - c[1] * x2).powi(2)).sum();
    (c, rss)
}

/// The normalised Dahl state w for velocities `qd` at spacing `t`, from w = 0.
fn dahl_w(qd: &[f64], kappa: f64, t: f64) -> Vec<f64> {
    let mut w = 0.0;
    qd.iter()
        .map(|&v| {
            let now = w;
            w = dahl_step(w, kappa * v, kappa * v.abs(), t);
            now
        })
        .collect()
}

/// Best (fc, fv, κ, RSS) for one joint: friction `y` at samples `used` of the
/// velocities `v_all`, over the κ grid.
fn fit_joint(v_all: &[f64], y: &[f64], used: &[usize], t: f64) -> (f64, f64, f64, f64) {
    let at = |log_kappa: f64| {
        let kappa = 10f64.powf(log_kappa);
        let w = dahl_w(v_all, kappa, t);
        let a: Vec<(f64, f64)> = used.iter().map(|&k| (w[k], v_all[k])).collect();
        let (c, rss) = ls2(&a, y);
        (c[0], c[1], kappa, rss)
    };
    // A coarse grid over 0.3 … 1260 rad⁻¹ (0.03 decades, 7 %), then a fine one
    // (0.002 decades, 0.5 %) around the best point.
    let pick = |a: (f64, f64, f64, f64), b: (f64, f64, f64, f64)| if b.3 < a.3 { b } else { a };
    let coarse = (0..=120).map(|i| at(-0.5 + i as f64 * 0.03)).fold((0.0, 0.0, 1.0, f64::INFINITY), pick);
    let centre = coarse.2.log10();
    (-15..=15).map(|i| at(centre + i as f64 * 0.002)).fold(coarse, pick)
}

/// Mean and standard error of the mean.
fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

/// Number of contiguous blocks the data are cut into for the uncertainties.
pub const BLOCKS: usize = 5;

/// The stretches of `records` in which each follows the one before by one period
/// `t` (within half a period): a gap is records lost (a damaged chunk of the log,
/// or ring drops), across which neither the derivatives nor the Dahl state can be
/// carried.
pub fn contiguous_runs(records: &[LoggedControl], t: f64) -> Vec<std::ops::Range<usize>> {
    let mut runs = Vec::new();
    let mut start = 0;
    for k in 1..=records.len() {
        if k == records.len() || (records[k].t - records[k - 1].t - t).abs() > 0.5 * t {
            runs.push(start..k);
            start = k;
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// Fit joint friction from `records` (one control period `t` apart, without gaps:
/// see [`contiguous_runs`]) with the arm model `arm`; samples before `skip`
/// seconds (from the first record) and saturated cycles are left out.
///
/// The values are the fit on all the data; their uncertainties come from fitting
/// [`BLOCKS`] contiguous stretches of the trial apart (standard error of the block
/// values; for σ0 the blocks' range), which covers the noise and how the fit moves
/// with the motion, not errors of the rigid-body model itself.
pub fn identify(records: &[LoggedControl], arm: &ArmParams, t: f64, skip: f64) -> Result<Identified, String> {
    let m = HALF_WINDOW;
    if records.len() < 2 * m + 200 {
        return Err(format!("{} control records: too few to fit (at least {})", records.len(), 2 * m + 200));
    }
    if let [first, _, ..] = &contiguous_runs(records, t)[..] {
        return Err(format!(
            "the control records are not one period apart after t = {:.3} s (records lost): fit a gap-free stretch",
            records[first.end - 1].t
        ));
    }
    // Derivatives at every sample the window fits around.
    let idx: Vec<usize> = (m + 4..records.len() - m).collect();
    let mut qd = vec![Vec2::zeros(); records.len()];
    let mut qdd = vec![Vec2::zeros(); records.len()];
    for &k in &idx {
        for j in 0..2 {
            let win: Vec<f64> = records[k - m..=k + m].iter().map(|r| r.q[j]).collect();
            let (d1, d2) = sg_derivatives(&win, t);
            qd[k][j] = d1;
            qdd[k][j] = d2;
        }
    }
    // Torque that acted around sample k for a lag of `half` half-periods.
    let tau_at = |k: usize, half: usize| -> Vec2 {
        let a = Vec2::from(records[k - half / 2].tau);
        if half.is_multiple_of(2) {
            a
        } else {
            (a + Vec2::from(records[k - half / 2 - 1].tau)) * 0.5
        }
    };
    let used: Vec<usize> =
        idx.iter().copied().filter(|&k| records[k].t - records[0].t >= skip && records[k].saturated == 0).collect();
    if used.len() < 100 * BLOCKS {
        return Err(format!(
            "only {} usable samples after {skip} s (unsaturated), at least {}",
            used.len(),
            100 * BLOCKS
        ));
    }
    let v_all: [Vec<f64>; 2] = [0, 1].map(|j| qd.iter().map(|x| x[j]).collect());
    // Friction at every sample, for a torque lag.
    let friction = |half: usize| -> Vec<Vec2> {
        (0..records.len())
            .map(|k| {
                if k < m + 4 || k >= records.len() - m {
                    return Vec2::zeros();
                }
                let (q, v, a) = (Vec2::from(records[k].q), qd[k], qdd[k]);
                tau_at(k, half) - inertia(arm, &q) * a - coriolis(arm, &q, &v) * v - gravity(arm, &q)
            })
            .collect()
    };
    // The lag the data fit best, on all samples.
    let mut lag = (0usize, f64::INFINITY);
    for half in 0..=6 {
        let f = friction(half);
        let mut score = 0.0;
        for j in 0..2 {
            let y: Vec<f64> = used.iter().map(|&k| f[k][j]).collect();
            let ms = y.iter().map(|x| x * x).sum::<f64>().max(1e-12);
            score += fit_joint(&v_all[j], &y, &used, t).3 / ms;
        }
        if score < lag.1 {
            lag = (half, score);
        }
    }
    let f = friction(lag.0);
    let blocks: Vec<&[usize]> = used.chunks(used.len().div_ceil(BLOCKS)).collect();
    let joints = [0, 1].map(|j| {
        let y: Vec<f64> = used.iter().map(|&k| f[k][j]).collect();
        let (fc, fv, kappa, rss) = fit_joint(&v_all[j], &y, &used, t);
        let per: Vec<(f64, f64, f64)> = blocks
            .iter()
            .map(|b| {
                let yb: Vec<f64> = b.iter().map(|&k| f[k][j]).collect();
                let (fc, fv, kappa, _) = fit_joint(&v_all[j], &yb, b, t);
                (fc, fv, kappa * fc)
            })
            .collect();
        let s0: Vec<f64> = per.iter().map(|p| p.2).collect();
        JointFit {
            fc: (fc, mean_se(&per.iter().map(|p| p.0).collect::<Vec<_>>()).1),
            fv: (fv, mean_se(&per.iter().map(|p| p.1).collect::<Vec<_>>()).1),
            sigma0: (
                kappa * fc,
                s0.iter().copied().fold(f64::INFINITY, f64::min),
                s0.iter().copied().fold(0.0, f64::max),
            ),
            residual_rms: (rss / y.len() as f64).sqrt(),
            friction_rms: (y.iter().map(|x| x * x).sum::<f64>() / y.len() as f64).sqrt(),
        }
    });
    Ok(Identified { joints, samples: used.len(), lag_periods: lag.0 as f64 / 2.0 })
}

/// The fit as a `[control.friction]` snippet for the config.
pub fn config_snippet(id: &Identified, source: &str) -> String {
    let [a, b] = &id.joints;
    format!(
        "[control.friction]             # identified from {source} ({} samples, torque lag {} periods)\n\
         fv = [{:.3}, {:.3}]            # N·m·s/rad  (± {:.3}, {:.3})\n\
         fc = [{:.3}, {:.3}]            # N·m        (± {:.3}, {:.3})\n\
         sigma0 = [{:.1}, {:.1}]          # N·m/rad    (blocks of the trial: {:.1}–{:.1} and {:.1}–{:.1})\n",
        id.samples,
        id.lag_periods,
        a.fv.0,
        b.fv.0,
        a.fv.1,
        b.fv.1,
        a.fc.0,
        b.fc.0,
        a.fc.1,
        b.fc.1,
        a.sigma0.0,
        b.sigma0.0,
        a.sigma0.1,
        a.sigma0.2,
        b.sigma0.1,
        b.sigma0.2
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn savitzky_golay_is_exact_on_quadratics() {
        let t = 1e-3;
        let q: Vec<f64> = (-20..=20).map(|j| 0.3 + 2.0 * (j as f64 * t) - 4.5 * (j as f64 * t).powi(2)).collect();
        let (d1, d2) = sg_derivatives(&q, t);
        assert!((d1 - 2.0).abs() < 1e-9, "{d1}");
        assert!((d2 + 9.0).abs() < 1e-6, "{d2}");
    }

    #[test]
    fn gaps_split_the_records_into_runs() {
        let t = 1e-3;
        let recs: Vec<LoggedControl> = (0..100)
            .filter(|k| !(40..50).contains(k))
            .map(|k| LoggedControl { t: k as f64 * t, ..Default::default() })
            .collect();
        assert_eq!(contiguous_runs(&recs, t), vec![0..40, 40..90]);
        assert_eq!(contiguous_runs(&recs[..40], t), vec![0..40]);
        assert!(contiguous_runs(&[], t).is_empty());
    }

    #[test]
    fn least_squares_recovers_a_noise_free_dahl_friction() {
        // f = fc w + fv q̇ generated with κ = 10: the fit on the same regressors is exact.
        let t = 1e-3;
        let qd: Vec<f64> = (0..3000).map(|k| 2.0 * (k as f64 * t * 6.0).sin()).collect();
        let w = dahl_w(&qd, 10.0, t);
        let y: Vec<f64> = w.iter().zip(&qd).map(|(w, v)| 7.17 * w + 2.288 * v).collect();
        let a: Vec<(f64, f64)> = w.iter().copied().zip(qd.iter().copied()).collect();
        let (c, rss) = ls2(&a, &y);
        assert!((c[0] - 7.17).abs() < 1e-9 && (c[1] - 2.288).abs() < 1e-9 && rss < 1e-15, "{c:?} {rss}");
        assert!(w.iter().all(|x| x.abs() <= 1.0 + 1e-12), "w stays in [−1, 1]");
    }
}
