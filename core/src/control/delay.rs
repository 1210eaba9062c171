//! Delay compensation: the state one period ahead, predicted with the controller's
//! own model, for the controllers to step on (`[control] delay_compensation`).
//!
//! Synchronous PDOs apply a torque at the SYNC after the one whose sample it was
//! computed from (CiA 301; the emulator's plant keeps this, `sim_drive::plant`): the
//! torque τ_k computed from q(t_k) acts over [t_{k+1}, t_{k+2}], while τ_{k−1}, sent
//! last cycle, acts over [t_k, t_{k+1}]. The paper's analysis, (16)–(18), has no such
//! delay. With the model (2)–(4) and τ_{k−1} known, the state at t_{k+1} is
//! predictable, and a step on that state computes the torque for the time it acts.
//!
//! Velocity is not measured: q̇_k is the backward difference (q_k − q_{k−1})/T, the
//! mean velocity over the last period. Over a period at constant acceleration a
//! (Störmer–Verlet), q_{k+1} = 2q_k − q_{k−1} + T² a, that is
//!
//! q̂_{k+1} = q_k + T (q̇_k + T a),  a = M(q_k)⁻¹ (τ_{k−1} − C(q_k, q̇_k) q̇_k − g(q_k) − f̂),
//!
//! with f̂ the controller's friction estimate (Fv q̇ for (19), Fv q̇ + Σ0 ẑ for (13)),
//! and the step's own differenced velocity is then (q̂_{k+1} − q_k)/T = q̇_k + T a:
//! the same estimate one period later. Prediction errors come from the model's
//! parameters, the friction the estimate lacks, and the change of acceleration within
//! the period (O(T³ ȧ)).

use arm::{ArmParams, Vec2};

/// What the prediction keeps between cycles: the last measured sample and the
/// torque computed from it, which the drives apply over the coming period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Predictor {
    /// The last measured joint angles, rad (not the predicted ones).
    pub q_prev: Vec2,
    /// The torque of the last step, N·m: the one acting until the next SYNC.
    pub tau_prev: Vec2,
    /// False until a sample has been seen (no velocity, nothing to predict from).
    pub started: bool,
}

impl Predictor {
    /// Remember this cycle's measured sample and the torque computed from it.
    #[inline(always)]
    pub fn record(&mut self, q: Vec2, tau: Vec2) {
        *self = Predictor { q_prev: q, tau_prev: tau, started: true };
    }
}

/// q̂ one period ahead of the sample `q`, whose differenced velocity is `qd`, with
/// `tau` acting over the period and `friction` the controller's estimate of the
/// joints' friction torque (see the module's equations).
///
/// M(q) is symmetric positive definite for every posture, so the 2×2 solve cannot
/// fail; no allocation.
#[inline(always)]
pub fn predict(arm: &ArmParams, period: f64, q: Vec2, qd: Vec2, tau: Vec2, friction: Vec2) -> Vec2 {
    let m = arm::inertia(arm, &q);
    let rhs = tau - arm::coriolis(arm, &q, &qd) * qd - arm::gravity(arm, &q) - friction;
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    let a = Vec2::new((m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1]) / det, (m[(0, 0)] * rhs[1] - m[(1, 0)] * rhs[0]) / det);
    q + (qd + a * period) * period
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At constant acceleration the prediction is exact: an arm in free fall from
    /// rest under gravity alone, sampled twice, is predicted at the third sample
    /// to within the change of M⁻¹g over the period.
    #[test]
    fn free_fall_is_predicted() {
        let arm = ArmParams::CICESE;
        let t = 1e-3;
        let q0 = Vec2::new(0.5, 1.2);
        let m = arm::inertia(&arm, &q0);
        let a = -m.try_inverse().unwrap() * arm::gravity(&arm, &q0);
        // Exact for constant a: q(t) = q0 + a t²/2.
        let q = |k: f64| q0 + a * (k * t).powi(2) / 2.0;
        let qd = (q(2.0) - q(1.0)) / t;
        let p = predict(&arm, t, q(2.0), qd, Vec2::zeros(), Vec2::zeros());
        // The acceleration changes with q by O(|a| t²) over the samples.
        assert!((p - q(3.0)).norm() < 1e-9, "predicted {p}, true {}", q(3.0));
        // Without the acceleration term the error is T²|a|.
        assert!((q(2.0) + qd * t - q(3.0)).norm() > 0.5 * t * t * a.norm());
    }

    #[test]
    fn the_predictor_remembers_the_measured_sample() {
        let mut p = Predictor::default();
        assert!(!p.started);
        p.record(Vec2::new(1.0, 2.0), Vec2::new(3.0, 4.0));
        assert_eq!(p, Predictor { q_prev: Vec2::new(1.0, 2.0), tau_prev: Vec2::new(3.0, 4.0), started: true });
    }
}
