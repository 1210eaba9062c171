//! A superellipse |x/a|ⁿ + |y/b|ⁿ = 1 (n = 4: a rounded rectangle), with the
//! signed-distance field of [`super::curve`].

use super::curve::{frame_problems, rotation, Curve, DistanceField, Jet, Traced};
use super::traced::{CurveSpec, TracedContour};
use arm::range::within;
use arm::{Mat2, Vec2};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `[contour] kind = "superellipse"`: the superellipse as written in the set-up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SuperellipseSpec {
    /// Centre, m.
    pub center: [f64; 2],
    /// Semi-axes a (along the rotated y1 axis) and b, m.
    pub semi_axes: [f64; 2],
    /// Exponent n: 2 is the ellipse, 4 a rounded rectangle, larger ones squarer.
    pub exponent: f64,
    /// Rotation of the a axis from y1, counter-clockwise, degrees.
    #[serde(default)]
    pub rotation_deg: f64,
    /// Speed along the contour c0, m/s.
    pub c0: f64,
    /// Approach speed far from it k0, m/s.
    pub k0: f64,
    /// Decay of the tangential part away from it μ, 1/m.
    pub mu: f64,
    /// Distance at which the approach speed is k0/2, ε, m.
    pub eps: f64,
}

/// Exponent n. Below 2 the curvature is infinite where the contour crosses its axes
/// (near y = 0, x ≈ a(1 − |y/b|ⁿ/n), whose second derivative grows as |y|ⁿ⁻²): no
/// finite torque follows it. From 2 to 3 it is finite but changes infinitely fast
/// there: ∂v/∂y is continuous, not differentiable, which (13) does not need. At 100 the corners' radius of curvature is already about
/// a/70 (1.2 mm on an 85 mm semi-axis): beyond, it is a rectangle, whose corners no
/// torque limit takes at speed.
pub const EXPONENT: (f64, f64) = (2.0, 100.0);

/// The superellipse in polar form about its centre: p(θ) = centre + R(θ0)·r(θ)[cos θ,
/// sin θ], r = G^{−1/n}, G = |cos θ/a|ⁿ + |sin θ/b|ⁿ, θ ∈ [0, 2π): counter-clockwise.
/// The usual form a·sgn(cos θ)|cos θ|^{2/n} has an infinite derivative on the axes for
/// n > 2; the polar one is regular (‖p'‖ ≥ r > 0) and, for n ≥ 2, twice continuously
/// differentiable, as the closest-point search needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuperellipseCurve {
    centre: Vec2,
    axes: [f64; 2],
    n: f64,
    rot: Mat2,
}

impl Curve for SuperellipseCurve {
    fn period(&self) -> f64 {
        std::f64::consts::TAU
    }

    /// With A = |c/a|ⁿ, B = |s/b|ⁿ (c = cos θ, s = sin θ): A' = −n (s/a) sgn(c) |c/a|ⁿ⁻¹,
    /// A'' = −n (|c/a|ⁿ − (n−1)(s/a)² |c/a|ⁿ⁻²), B' = n (c/b) sgn(s) |s/b|ⁿ⁻¹,
    /// B'' = n ((n−1)(c/b)² |s/b|ⁿ⁻² − |s/b|ⁿ); r' = −r G'/(nG),
    /// r'' = (r/n)((1/n + 1)(G'/G)² − G''/G); p' = r'u + r u⊥, p'' = (r'' − r)u + 2r'u⊥.
    /// Every power is of a ratio at most 1 (|c/a| and |s/b| over their larger), so
    /// nothing overflows for any exponent in range.
    #[inline]
    fn jet(&self, theta: f64) -> Jet {
        let (s, c) = theta.sin_cos();
        let ([a, b], n) = (self.axes, self.n);
        let (ca, sb) = (c.abs() / a, s.abs() / b);
        let m = ca.max(sb);
        let (x, z) = (ca / m, sb / m);
        // xⁿ⁻², xⁿ⁻¹, xⁿ (and z's) from one power each: the jet is the search's cost.
        let (x2, z2) = (x.powf(n - 2.0), z.powf(n - 2.0));
        let (x1, z1) = (x2 * x, z2 * z);
        let (x0, z0) = (x1 * x, z1 * z);
        let w = x0 + z0; // G / mⁿ, in [1, 2]
        let r = 1.0 / (m * w.powf(1.0 / n));
        let (sa, cb) = (s / a, c / b);
        let gp = n / (m * w) * (-sa * c.signum() * x1 + cb * s.signum() * z1);
        let gpp = n / w * (-(x0 - (n - 1.0) * sa * sa / (m * m) * x2) + ((n - 1.0) * cb * cb / (m * m) * z2 - z0));
        let rp = -r * gp / n;
        let rpp = r / n * ((1.0 / n + 1.0) * gp * gp - gpp);
        let u = Vec2::new(c, s);
        let up = Vec2::new(-s, c);
        Jet {
            p: self.centre + self.rot * (r * u),
            d1: self.rot * (rp * u + r * up),
            d2: self.rot * ((rpp - r) * u + 2.0 * rp * up),
        }
    }
}

/// The superellipse contour: its spec and its traced table.
pub type Superellipse = TracedContour<SuperellipseSpec>;

impl CurveSpec for SuperellipseSpec {
    type Curve = SuperellipseCurve;

    /// 0.18° apart, several across the tightest corner the exponent allows (at
    /// n = 100 the corner turns within about 1° of θ), so that near any tip the
    /// sampled distance has one local minimum per part of the contour.
    const SAMPLES: usize = 2048;

    fn curve(&self) -> SuperellipseCurve {
        SuperellipseCurve {
            centre: Vec2::new(self.center[0], self.center[1]),
            axes: self.semi_axes,
            n: self.exponent,
            rot: rotation(self.rotation_deg),
        }
    }

    fn field(&self) -> DistanceField {
        DistanceField { c0: self.c0, k0: self.k0, mu: self.mu, eps: self.eps }
    }

    fn shape_problems(&self, _: &Traced<SuperellipseCurve>) -> (Vec<(&'static str, String)>, bool) {
        let mut out = frame_problems(self.center, self.semi_axes, self.rotation_deg);
        let why = "2 is the ellipse, below it the curvature is infinite on the axes; at 100 the corners' radius is \
                   about a/70, beyond it a rectangle no torque takes round its corners";
        out.extend(within(self.exponent, EXPONENT.0, EXPONENT.1, "", why).map(|w| ("exponent", w)));
        let sane = out.is_empty();
        (out, sane)
    }
}
