//! Direct kinematics (5), the analytical Jacobian (6), its time derivative and inverse.

use crate::{ArmParams, Mat2, Vec2};

/// Tip position y = h(q) (5): `[l1 s1 + l2 s12, −l1 c1 − l2 c12]`, with q1 from the
/// downward vertical.
pub fn forward(p: &ArmParams, q: &Vec2) -> Vec2 {
    let (s1, c1) = q[0].sin_cos();
    let (s12, c12) = (q[0] + q[1]).sin_cos();
    Vec2::new(p.l1 * s1 + p.l2 * s12, -p.l1 * c1 - p.l2 * c12)
}

/// Analytical Jacobian J(q) = ∂h/∂q of (6).
pub fn jacobian(p: &ArmParams, q: &Vec2) -> Mat2 {
    let (s1, c1) = q[0].sin_cos();
    let (s12, c12) = (q[0] + q[1]).sin_cos();
    Mat2::new(p.l1 * c1 + p.l2 * c12, p.l2 * c12, p.l1 * s1 + p.l2 * s12, p.l2 * s12)
}

/// J̇(q, q̇), needed for the analytic ω̇_d of (13): d/dt J⁻¹ = −J⁻¹ J̇ J⁻¹.
pub fn jacobian_dot(p: &ArmParams, q: &Vec2, qd: &Vec2) -> Mat2 {
    let (s1, c1) = q[0].sin_cos();
    let (s12, c12) = (q[0] + q[1]).sin_cos();
    let w1 = qd[0];
    let w12 = qd[0] + qd[1];
    Mat2::new(
        -p.l1 * s1 * w1 - p.l2 * s12 * w12,
        -p.l2 * s12 * w12,
        p.l1 * c1 * w1 + p.l2 * c12 * w12,
        p.l2 * c12 * w12,
    )
}

/// det J / (l1 l2) = sin q2: 0 at the singular (stretched or folded) postures, ±1 at
/// the best-conditioned ones.
pub fn singularity_measure(q: &Vec2) -> f64 {
    q[1].sin()
}

/// The right pseudo-inverse J⁺ = Jᵀ(JJᵀ)⁻¹, which for this square arm is J⁻¹.
///
/// The paper prints (9) with Jᵀ, but its own next step ("substituting (9) into (6)
/// leads to ρ̇ = −Kρ") and the closed loop (16) hold only for J⁺. Returns `None` at a
/// singular posture (|det J| below `1e-9·l1·l2`).
pub fn jacobian_inverse(p: &ArmParams, q: &Vec2) -> Option<Mat2> {
    let j = jacobian(p, q);
    let det = j.determinant();
    if det.abs() < 1e-9 * p.l1 * p.l2 {
        return None;
    }
    Some(Mat2::new(j[(1, 1)], -j[(0, 1)], -j[(1, 0)], j[(0, 0)]) / det)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const P: ArmParams = ArmParams::CICESE;

    #[test]
    fn hanging_straight_down() {
        let y = forward(&P, &Vec2::zeros());
        assert!((y - Vec2::new(0.0, -0.9)).norm() < 1e-15);
    }

    #[test]
    fn determinant_is_l1_l2_sin_q2() {
        for q2 in [-2.0, -0.3, 0.0, 0.7, 1.745] {
            let q = Vec2::new(0.4, q2);
            let d = jacobian(&P, &q).determinant();
            assert!((d - P.l1 * P.l2 * q2.sin()).abs() < 1e-14);
        }
        assert!(jacobian_inverse(&P, &Vec2::new(0.3, 0.0)).is_none());
    }

    proptest! {
        /// J is ∂h/∂q: central differences agree to O(δ²).
        #[test]
        fn jacobian_matches_finite_differences(q1 in -3.0..3.0f64, q2 in -3.0..3.0f64) {
            let q = Vec2::new(q1, q2);
            let d = 1e-6;
            let j = jacobian(&P, &q);
            for k in 0..2 {
                let mut e = Vec2::zeros();
                e[k] = d;
                let col = (forward(&P, &(q + e)) - forward(&P, &(q - e))) / (2.0 * d);
                prop_assert!((col - j.column(k)).norm() < 1e-8);
            }
        }

        /// J̇ is the time derivative of J along q(t) = q + q̇ t.
        #[test]
        fn jacobian_dot_matches_finite_differences(
            q1 in -3.0..3.0f64, q2 in -3.0..3.0f64, w1 in -5.0..5.0f64, w2 in -5.0..5.0f64
        ) {
            let q = Vec2::new(q1, q2);
            let qd = Vec2::new(w1, w2);
            let d = 1e-6;
            let fd = (jacobian(&P, &(q + qd * d)) - jacobian(&P, &(q - qd * d))) / (2.0 * d);
            prop_assert!((fd - jacobian_dot(&P, &q, &qd)).norm() < 1e-7);
        }

        #[test]
        fn inverse_is_inverse(q1 in -3.0..3.0f64, q2 in 0.1..3.0f64) {
            let q = Vec2::new(q1, q2);
            let ji = jacobian_inverse(&P, &q).unwrap();
            prop_assert!((ji * jacobian(&P, &q) - Mat2::identity()).norm() < 1e-9);
        }
    }
}
