//! The circle of the paper's experiment and its velocity field (Fig. 4).

use super::Contour;
use arm::range::{above, within};
use arm::{Mat2, Vec2};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The circle field (Cervantes/Kelly/Moreno form), drawn in the paper's Fig. 4.
///
/// f(y) = ‖y − yc‖² − r0², ∇f = 2(y − yc),
/// v(y) = −k(y) f ∇f + c(y) [−∂f/∂y2, ∂f/∂y1]ᵀ,
/// k(y) = k0 / (|f| ‖∇f‖ + ε), c(y) = c0 e^{−μ|f|} / ‖∇f‖.
/// On the circle the flow is tangential at speed c0; far from it the approach speed
/// tends to k0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CircleField {
    /// Centre yc, m.
    pub center: [f64; 2],
    /// Radius r0, m.
    pub radius: f64,
    /// Speed along the circle c0, m/s.
    pub c0: f64,
    /// Approach speed far from the circle k0, m/s.
    pub k0: f64,
    /// Decay of the tangential part away from the circle μ, m⁻².
    pub mu: f64,
    /// Regulariser ε of k(y), m³.
    pub eps: f64,
}

/// The 90° rotation R with R·∇f = [−∂f/∂y2, ∂f/∂y1]ᵀ.
const ROT: Mat2 = Mat2::new(0.0, -1.0, 1.0, 0.0);

/// Largest |yc| coordinate, m: twice the longest link (3 m) is the farthest any
/// two-link arm of the allowed lengths reaches; the reach check refines it for this arm.
const CENTRE_MAX: f64 = 6.0;

/// Radius r0, m: from 1 mm, the size of the loop's own contouring errors (the paper's
/// Dahl loop holds 0.86 mm peak), to 3 m, across which no two-link arm reaches.
const RADIUS: (f64, f64) = (1e-3, 3.0);

/// c0 and k0, m/s: speeds of the tip. At least 1 mm/s (slower, the joints creep in
/// stick-slip and a lap of the paper's circle takes minutes); at most 5 m/s, beyond
/// the fastest direct-drive arms (the paper runs the circle at 0.65 m/s).
const TIP_SPEED: (f64, f64) = (1e-3, 5.0);

/// The tangential part c0 e^{−μ|f|} must survive contouring errors of this size, m:
/// the paper's loops err by up to 2.4 mm, so a band narrower than 1 mm would stop the
/// tip whenever it is off the circle.
const TANGENTIAL_BAND_MIN: f64 = 1e-3;

fn bad_radius(r: f64) -> bool {
    within(r, RADIUS.0, RADIUS.1, "", "").is_some()
}

impl CircleField {
    /// μ, m⁻²: 0 (the tangential part everywhere) up to where it fades within
    /// [`TANGENTIAL_BAND_MIN`] of the circle. Near it |f| ≈ 2 r0 d at a distance d, so
    /// c0 e^{−μ|f|} halves at d = ln 2 / (2 r0 μ); d ≥ 1 mm is μ ≤ ln 2 / (2 r0 · 1 mm)
    /// (4077 m⁻² for the paper's 85 mm circle, which uses 300).
    fn mu_problem(&self, r0: f64) -> Option<String> {
        let hi = std::f64::consts::LN_2 / (2.0 * r0 * TANGENTIAL_BAND_MIN);
        let why = "the tangential speed c0·e^(−μ|f|) must not halve within 1 mm of the circle: μ ≤ ln 2/(2 r0 · 1 mm)";
        within(self.mu, 0.0, hi, "m⁻²", why)
    }

    /// ε, m³: positive (k(y) is k0/(|f|‖∇f‖ + ε), infinite on the circle without it)
    /// and small against |f|·‖∇f‖ near the circle, which at a distance d is ≈ 4 r0² d.
    /// The approach speed k0·|f|‖∇f‖/(|f|‖∇f‖ + ε) reaches k0/2 at d = ε/(4 r0²);
    /// that must be within a radius of the circle, so ε ≤ 4 r0³ (2.46e-3 m³ for the
    /// paper's circle, which uses 1e-3). With more, k(y) is flat over the whole circle
    /// and the field hardly pulls the tip onto it (ε = 2³¹ m³ leaves a 260 mm error).
    /// How small ε may be depends on the period (`Setup::field_rate_problems`).
    fn eps_problem(&self, r0: f64) -> Option<String> {
        let why = "positive, and at most 4·r0³: the approach speed must reach k0/2 within a radius of the circle, \
                   at d = ε/(4 r0²)";
        above(self.eps, 0.0, 4.0 * r0.powi(3), "m³", why)
    }
}

impl CircleField {
    /// The field of the paper's experiment (see the design notes for the constants).
    pub const PAPER: CircleField =
        CircleField { center: [0.26, 0.0], radius: 0.085, c0: 0.65, k0: 0.3, mu: 300.0, eps: 1e-3 };

    /// Centre as a vector.
    pub fn centre(&self) -> Vec2 {
        Vec2::new(self.center[0], self.center[1])
    }
}

impl Contour for CircleField {
    /// The contouring error e_c = r0 − ‖y − yc‖ (positive inside the circle).
    fn contouring_error(&self, y: &Vec2) -> f64 {
        self.radius - (y - self.centre()).norm()
    }

    fn polyline(&self, n: usize) -> Vec<Vec2> {
        let n = n.max(3);
        (0..=n)
            .map(|k| {
                let a = k as f64 / n as f64 * std::f64::consts::TAU;
                self.centre() + self.radius * Vec2::new(a.cos(), a.sin())
            })
            .collect()
    }

    fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let mut bad = |field, problem: Option<String>| out.extend(problem.map(|why| (field, why)));
        for (i, field) in ["center[0]", "center[1]"].into_iter().enumerate() {
            bad(field, within(self.center[i], -CENTRE_MAX, CENTRE_MAX, "m", "no two-link arm reaches further"));
        }
        bad("radius", within(self.radius, RADIUS.0, RADIUS.1, "m", "from the size of the loop's errors to an arm's reach"));
        let (lo, hi) = TIP_SPEED;
        let speed = "a tip speed: from 1 mm/s, below which friction's stick-slip is all there is, to the 5 m/s of \
                     the fastest direct-drive arms";
        bad("c0", within(self.c0, lo, hi, "m/s", speed));
        bad("k0", within(self.k0, lo, hi, "m/s", speed));
        // μ and ε are scaled by the radius; with a radius out of range each is checked
        // against the radius that allows it most (the smallest for μ, the largest for ε).
        let known = !bad_radius(self.radius);
        bad("mu", self.mu_problem(if known { self.radius } else { RADIUS.0 }));
        bad("eps", self.eps_problem(if known { self.radius } else { RADIUS.1 }));
        out
    }

    fn velocity(&self, y: &Vec2) -> Vec2 {
        let d = y - self.centre();
        let f = d.norm_squared() - self.radius * self.radius;
        let grad = 2.0 * d;
        let n = grad.norm();
        if n == 0.0 {
            // At the centre ∇f = 0 and the field is undefined; the normal part's limit
            // is zero speed, which is what a stopped arm there would do.
            return Vec2::zeros();
        }
        let k = self.k0 / (f.abs() * n + self.eps);
        let c = self.c0 * (-self.mu * f.abs()).exp() / n;
        -k * f * grad + c * (ROT * grad)
    }

    fn jacobian(&self, y: &Vec2) -> Mat2 {
        let d = y - self.centre();
        let dn = d.norm();
        if dn == 0.0 {
            return Mat2::zeros();
        }
        let f = d.norm_squared() - self.radius * self.radius;
        let s = f.signum();
        let g = 2.0 * d; // ∇f; ∂(∇f)/∂y = 2I
        let n = 2.0 * dn; // ‖∇f‖
        let grad_n = d / dn * 2.0; // ∇‖∇f‖
                                   // Normal part: v₁ = A ∇f, A = −k0 f / D, D = |f| n + ε.
        let den = f.abs() * n + self.eps;
        let a = -self.k0 * f / den;
        let grad_den = s * g * n + f.abs() * grad_n;
        let grad_a = -self.k0 * (g * den - f * grad_den) / (den * den);
        let j_normal = g * grad_a.transpose() + Mat2::identity() * (2.0 * a);
        // Tangential part: v₂ = B R∇f, B = c0 e^{−μ|f|} / n.
        let b = self.c0 * (-self.mu * f.abs()).exp() / n;
        let grad_b = b * (-self.mu * s * g - grad_n / n);
        let t = ROT * g;
        let j_tangent = t * grad_b.transpose() + ROT * (2.0 * b);
        j_normal + j_tangent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// An edit, the field it breaks and how its message begins.
    type Edit = (fn(&mut CircleField), &'static str, &'static str);

    const F: CircleField = CircleField::PAPER;

    #[test]
    fn on_the_circle_speed_c0_and_tangent() {
        for k in 0..36 {
            let a = k as f64 * 10f64.to_radians();
            let y = F.centre() + F.radius * Vec2::new(a.cos(), a.sin());
            let v = F.velocity(&y);
            let radial = (y - F.centre()).normalize();
            assert!((v.norm() - F.c0).abs() < 1e-12, "speed {}", v.norm());
            assert!(v.dot(&radial).abs() < 1e-12);
            // Counter-clockwise: v ∥ R·radial.
            assert!((v.normalize() - ROT * radial).norm() < 1e-12);
        }
    }

    #[test]
    fn flows_into_the_circle_from_both_sides() {
        for k in 0..24 {
            let a = k as f64 * 15f64.to_radians();
            let u = Vec2::new(a.cos(), a.sin());
            for r in [0.005, 0.03, 0.06, 0.08, 0.09, 0.12, 0.3, 1.0] {
                let y = F.centre() + r * u;
                let radial_speed = F.velocity(&y).dot(&u);
                if r < F.radius {
                    assert!(radial_speed > 0.0, "r={r}: {radial_speed}");
                } else {
                    assert!(radial_speed < 0.0, "r={r}: {radial_speed}");
                }
            }
        }
        // Far away the approach speed tends to k0.
        let far = F.centre() + Vec2::new(3.0, 0.0);
        assert!((F.velocity(&far).norm() - F.k0).abs() < 1e-3);
    }

    #[test]
    fn the_paper_field_is_in_range() {
        assert!(F.problems().is_empty(), "{:?}", F.problems());
    }

    /// One value out of each range, with the field named and the range stated.
    #[test]
    fn absurd_fields_are_refused() {
        let cases: [Edit; 8] = [
            (|f| f.k0 = 1e-9, "k0", "1e-9 m/s: expected 0.001–5"),
            (|f| f.eps = 2147483648.0, "eps", "2147483648 m³: expected 0–0.002457"),
            (|f| f.eps = 0.0, "eps", "0 m³: expected 0–0.002457"),
            (|f| f.mu = 1e12, "mu", "1000000000000 m⁻²: expected 0–4077"),
            (|f| f.mu = -1.0, "mu", "-1 m⁻²: expected 0–4077"),
            (|f| f.radius = 1e-6, "radius", "1e-6 m: expected 0.001–3"),
            (|f| f.c0 = 300.0, "c0", "300 m/s: expected 0.001–5"),
            (|f| f.center[1] = f64::INFINITY, "center[1]", "inf m: expected -6–6"),
        ];
        for (edit, field, want) in cases {
            let mut f = F;
            edit(&mut f);
            let p = f.problems();
            assert_eq!(p.len(), 1, "{p:?}");
            assert_eq!(p[0].0, field);
            assert!(p[0].1.starts_with(want), "{}", p[0].1);
        }
    }

    proptest! {
        /// ∂v/∂y against central differences, away from the circle itself where |f|
        /// has its kink.
        #[test]
        fn jacobian_matches_finite_differences(r in 0.005..0.5f64, a in 0.0..std::f64::consts::TAU) {
            prop_assume!((r - F.radius).abs() > 2e-3);
            let y = F.centre() + r * Vec2::new(a.cos(), a.sin());
            let h = 1e-7;
            let j = F.jacobian(&y);
            for k in 0..2 {
                let mut e = Vec2::zeros();
                e[k] = h;
                let fd = (F.velocity(&(y + e)) - F.velocity(&(y - e))) / (2.0 * h);
                let tol = 1e-5 * (1.0 + j.norm());
                prop_assert!((fd - j.column(k)).norm() < tol, "col {}: fd {} vs {}", k, fd, j.column(k));
            }
        }
    }
}
