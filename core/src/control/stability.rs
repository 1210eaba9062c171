//! The joint-velocity loops against their sampling: the field loop's gains and
//! the trajectory baseline's must give a loop that is stable in discrete time with
//! the one-period delay of synchronous PDOs. The controllers' own check of their
//! `[control]` gains, on the gains and a small [`LoopContext`] (the arm's inertia
//! and the period), not the set-up.

use super::{BaselineGains, Gains};
use arm::{ArmParams, Mat2, Vec2};
use setup::Problem;

/// What the stability checks need beyond the gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopContext {
    /// The arm: its inertia M(q) sets how fast a velocity gain acts.
    pub arm: ArmParams,
    /// Control period T, s.
    pub period: f64,
}

impl LoopContext {
    /// Every loop these gains (and `[control.baseline]`, when written) make
    /// unstable, by the field to change.
    pub fn problems(&self, gains: &Gains, baseline: Option<&BaselineGains>) -> Vec<Problem> {
        let mut out = Vec::new();
        self.field_loop_problems(gains, &mut out);
        self.baseline_problems(gains, baseline, &mut out);
        out
    }

    /// Refuse gains whose joint-velocity loop is unstable in discrete time.
    ///
    /// In the inner loop the velocity error decays at rate a/T with
    /// a = T·(λmax(M⁻¹Kv) + Λ) (from (16), ignoring the slow integral part). The loop
    /// sees the torque one period late (synchronous PDOs) and a velocity differenced
    /// over the last period, so per period v⁺⁺ = v⁺ − a (v + v⁻)/2, whose
    /// characteristic polynomial is z³ − z² + (a/2) z + a/2. Its roots must lie inside
    /// the unit circle; that holds for a below about 0.83, while a naïve
    /// delay-free analysis would allow 2.
    fn field_loop_problems(&self, gains: &Gains, out: &mut Vec<Problem>) {
        let (a_max, kv_over_m) = self.velocity_loop_ratio(gains);
        let radius = delayed_loop_spectral_radius(a_max);
        if radius >= 1.0 {
            let i = if kv_over_m[1] > kv_over_m[0] { 1 } else { 0 };
            out.push(Problem::new(
                format!("control.gains.kv[{i}]"),
                format!(
                    "the joint-velocity loop is unstable in discrete time at T = {} ms: \
                     Kv{n}·T/M{n}{n} ≈ {:.2} and T·(λmax(M⁻¹Kv) + Λ) = {:.2}; with the one-period \
                     PDO delay and differenced velocity the loop has a pole of modulus {:.2} > 1 \
                     (stable only below {:.2}). Lower the gains or shorten the period",
                    self.period * 1e3,
                    kv_over_m[i] * self.period,
                    a_max,
                    radius,
                    critical_gain_ratio(),
                    n = i + 1
                ),
            ));
        }
    }

    /// The inner loop's per-period decay a = T·(λmax(M⁻¹Kv) + Λmax), worst over the
    /// elbow angle (M does not depend on q1), and the worst Kvᵢ·(M⁻¹)ᵢᵢ per joint.
    pub fn velocity_loop_ratio(&self, g: &Gains) -> (f64, [f64; 2]) {
        self.loop_ratio(g.kv, g.lambda().max())
    }

    /// [`LoopContext::velocity_loop_ratio`] for a velocity gain `kv` and rate `lambda_max`.
    fn loop_ratio(&self, kv_diag: [f64; 2], lambda_max: f64) -> (f64, [f64; 2]) {
        let kv = Mat2::new(kv_diag[0], 0.0, 0.0, kv_diag[1]);
        let (mut a_max, mut kv_over_m) = (0.0f64, [0.0f64; 2]);
        for k in 0..=72 {
            let q = Vec2::new(0.0, (k as f64 * 5.0).to_radians());
            let Some(mi) = arm::inertia(&self.arm, &q).try_inverse() else {
                continue;
            };
            let eig = (mi * kv).eigenvalues().map(|e| e.max()).unwrap_or(f64::INFINITY);
            a_max = a_max.max(self.period * (eig + lambda_max));
            for (i, r) in kv_over_m.iter_mut().enumerate() {
                *r = r.max(kv_diag[i] * mi[(i, i)]);
            }
        }
        (a_max, kv_over_m)
    }

    /// `[control.baseline]`'s gains against the same delayed-loop bound as the field
    /// loop's ([`LoopContext::field_loop_problems`]): the tracker's sliding variable s obeys
    /// M ṡ = −(C + K_D) s, as ω̃ + Λξ does in (16) with Kv, and q̃ follows at Λ, so
    /// a = T·(λmax(M⁻¹K_D) + Λmax). Without the table the gains are the field loop's
    /// rates (K_D = Kv, Λ = K), and a K faster than the field loop's own Λ is named.
    fn baseline_problems(&self, gains: &Gains, baseline: Option<&BaselineGains>, out: &mut Vec<Problem>) {
        let b = baseline.copied().unwrap_or_else(|| BaselineGains::matching(gains));
        if baseline.is_none() && out.iter().any(|p| p.field.starts_with("control.gains.kv")) {
            return; // the same Kv, already refused
        }
        let (a, kd_over_m) = self.loop_ratio(b.kd, b.lambda().max());
        let radius = delayed_loop_spectral_radius(a);
        if radius >= 1.0 {
            let i = if kd_over_m[1] > kd_over_m[0] { 1 } else { 0 };
            out.push(Problem::new(
                match baseline {
                    Some(_) => format!("control.baseline.kd[{i}]"),
                    None => "control.gains.k".into(),
                },
                format!(
                    "the trajectory baseline's joint loop{} is unstable in discrete time at T = {} ms: \
                     T·(λmax(M⁻¹K_D) + Λ) = {:.2}; with the one-period PDO delay and differenced velocity the loop \
                     has a pole of modulus {:.2} > 1 (stable only below {:.2}). Lower the gains or shorten the period",
                    if baseline.is_some() { "" } else { " (Λ = K, K_D = Kv without [control.baseline])" },
                    self.period * 1e3,
                    a,
                    radius,
                    critical_gain_ratio()
                ),
            ));
        }
    }
}

/// Largest root modulus of z³ − z² + (a/2) z + a/2 (see [`LoopContext::field_loop_problems`]).
pub fn delayed_loop_spectral_radius(a: f64) -> f64 {
    let companion = nalgebra::Matrix3::new(1.0, -a / 2.0, -a / 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    companion.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
}

/// The a at which the delayed loop loses stability (bisection on the root modulus).
pub fn critical_gain_ratio() -> f64 {
    let (mut lo, mut hi) = (0.0, 2.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if delayed_loop_spectral_radius(mid) < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delayed_loop_boundary() {
        assert!(delayed_loop_spectral_radius(0.1) < 1.0);
        assert!(delayed_loop_spectral_radius(3.15) > 1.0);
        let c = critical_gain_ratio();
        assert!(c > 0.3 && c < 1.0, "critical a = {c}");
        assert!((delayed_loop_spectral_radius(c) - 1.0).abs() < 1e-6);
    }
}
