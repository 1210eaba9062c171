//! A closed periodic cubic spline through points given in the set-up, with the
//! signed-distance field of [`super::curve`].
//!
//! The spline is the periodic interpolating cubic (the "natural" one closed on itself:
//! C², second derivatives continuous across every point and across the closing one),
//! parametrised by chord length. C² is what the field needs: its Jacobian carries the
//! curvature, which must not jump (a jump in curvature is a jump in ∂v/∂y, hence in
//! ω̇_d and in the torque (13)). Catmull–Rom splines, centripetal or not, are only C¹:
//! their curvature jumps at every point. Chord-length knots keep the parameter close to
//! arc length, so the table is about evenly spaced along the contour.

use super::curve::{Curve, DistanceField, Jet, Traced, COORDINATE_MAX};
use super::traced::{CurveSpec, TracedContour};
use arm::range::within;
use arm::Vec2;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `[contour] kind = "spline"`: the points as written in the set-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplineSpec {
    /// The points the contour passes through, in the order of travel, m (the last is
    /// joined back to the first; do not repeat it).
    pub points: Vec<[f64; 2]>,
    /// Speed along the contour c0, m/s.
    pub c0: f64,
    /// Approach speed far from it k0, m/s.
    pub k0: f64,
    /// Decay of the tangential part away from it μ, 1/m.
    pub mu: f64,
    /// Distance at which the approach speed is k0/2, ε, m.
    pub eps: f64,
}

/// How many points. At least 4: through three, the periodic spline is a rounded
/// triangle whatever the points, the shape then set by the spline and not by them. At
/// most 256: the table the real-time loop searches every cycle grows with them.
pub const POINTS: (f64, f64) = (4.0, 256.0);

/// Two points closer than this are one point repeated, m: 1 mm is the size of the
/// loop's own contouring errors; a spline through two points that close turns sharply
/// or loops between them.
pub const POINT_SPACING_MIN: f64 = 1e-3;

/// The spline: knots (chord length, one more than the points, the last the period),
/// the points and their second derivatives.
#[derive(Debug, Clone, PartialEq)]
pub struct SplineCurve {
    knots: Vec<f64>,
    points: Vec<Vec2>,
    second: Vec<Vec2>,
}

impl SplineCurve {
    /// The periodic cubic through `points` (none when fewer than three): with h_i the
    /// chord from point i to i + 1 (cyclically) and M_i the second derivatives,
    /// h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1}
    ///   = 6 [(P_{i+1} − P_i)/h_i − (P_i − P_{i−1})/h_{i−1}],
    /// a cyclic, strictly diagonally dominant system: solvable for any distinct points.
    fn new(raw: &[[f64; 2]]) -> Self {
        let points: Vec<Vec2> = raw.iter().map(|p| Vec2::new(p[0], p[1])).collect();
        let m = points.len();
        let chord = |i: usize| (points[(i + 1) % m] - points[i]).norm();
        let mut knots = vec![0.0];
        for i in 0..m {
            knots.push(knots[i] + chord(i));
        }
        let mut second = vec![Vec2::zeros(); m];
        if m >= 3 {
            let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
            let mut b = nalgebra::DMatrix::<f64>::zeros(m, 2);
            for i in 0..m {
                let (prev, next) = ((i + m - 1) % m, (i + 1) % m);
                let (hp, hn) = (chord(prev), chord(i));
                a[(i, prev)] += hp;
                a[(i, i)] += 2.0 * (hp + hn);
                a[(i, next)] += hn;
                let rhs = 6.0 * ((points[next] - points[i]) / hn - (points[i] - points[prev]) / hp);
                b[(i, 0)] = rhs.x;
                b[(i, 1)] = rhs.y;
            }
            if let Some(x) = a.lu().solve(&b) {
                if x.iter().all(|v| v.is_finite()) {
                    for (i, s) in second.iter_mut().enumerate() {
                        *s = Vec2::new(x[(i, 0)], x[(i, 1)]);
                    }
                }
            }
        }
        SplineCurve { knots, points, second }
    }
}

impl Curve for SplineCurve {
    fn period(&self) -> f64 {
        self.knots.last().copied().unwrap_or(0.0)
    }

    /// On segment i (knots u_i, u_{i+1}, h = u_{i+1} − u_i, A = u_{i+1} − u, B = u − u_i):
    /// S = M_i A³/(6h) + M_{i+1} B³/(6h) + (P_i/h − M_i h/6) A + (P_{i+1}/h − M_{i+1} h/6) B.
    #[inline]
    fn jet(&self, u: f64) -> Jet {
        let m = self.points.len();
        let period = self.period();
        if m == 0 || period.is_nan() || period <= 0.0 {
            return Jet { p: Vec2::zeros(), d1: Vec2::zeros(), d2: Vec2::zeros() };
        }
        let w = u.rem_euclid(period);
        let i = self.knots[1..m].partition_point(|&k| k <= w).min(m - 1);
        let (u0, u1) = (self.knots[i], self.knots[i + 1]);
        let h = u1 - u0;
        let (a, b) = (u1 - w, w - u0);
        let (p0, p1) = (self.points[i], self.points[(i + 1) % m]);
        let (m0, m1) = (self.second[i], self.second[(i + 1) % m]);
        let (c0, c1) = (p0 / h - m0 * (h / 6.0), p1 / h - m1 * (h / 6.0));
        Jet {
            p: m0 * (a * a * a / (6.0 * h)) + m1 * (b * b * b / (6.0 * h)) + c0 * a + c1 * b,
            d1: -m0 * (a * a / (2.0 * h)) + m1 * (b * b / (2.0 * h)) - c0 + c1,
            d2: m0 * (a / h) + m1 * (b / h),
        }
    }
}

/// The spline contour: its spec and its traced table.
pub type Spline = TracedContour<SplineSpec>;

impl CurveSpec for SplineSpec {
    type Curve = SplineCurve;

    /// Evenly in chord length over the whole contour: 8 per segment at the most
    /// points, under 0.3 mm apart on the shipped 0.5 m contour, fine against its
    /// tightest bend, so that near any tip the sampled distance has one local minimum
    /// per part of the contour.
    const SAMPLES: usize = 2048;

    fn curve(&self) -> SplineCurve {
        SplineCurve::new(&self.points)
    }

    fn field(&self) -> DistanceField {
        DistanceField { c0: self.c0, k0: self.k0, mu: self.mu, eps: self.eps }
    }

    fn shape_problems(&self, traced: &Traced<SplineCurve>) -> (Vec<(&'static str, String)>, bool) {
        let out = self.point_problems(traced);
        let sane = out.is_empty() && traced.is_curve();
        (out, sane)
    }
}

impl SplineSpec {
    /// The points' own problems: how many, where, none repeated, and the curve through
    /// them simple (not crossing itself).
    fn point_problems(&self, traced: &Traced<SplineCurve>) -> Vec<(&'static str, String)> {
        let pts = &self.points;
        let mut out = Vec::new();
        let why = "three points close into a rounded triangle whatever they are; the real-time search grows with \
                   the points";
        if let Some(w) = within(pts.len() as f64, POINTS.0, POINTS.1, "points", why) {
            out.push(("points", w));
            return out;
        }
        for (i, p) in pts.iter().enumerate() {
            for v in p {
                if let Some(w) = within(*v, -COORDINATE_MAX, COORDINATE_MAX, "m", "no two-link arm reaches further") {
                    out.push(("points", format!("points[{i}]: {w}")));
                }
            }
        }
        if !out.is_empty() {
            return out;
        }
        for j in 0..pts.len() {
            for i in 0..j {
                let gap = (Vec2::from(pts[j]) - Vec2::from(pts[i])).norm();
                if gap < POINT_SPACING_MIN {
                    out.push((
                        "points",
                        format!(
                            "points[{j}] = ({}, {}) m is {:.2} mm from points[{i}]: a repeated point (expected at \
                             least 1 mm apart, the size of the loop's own errors; a spline through two points that \
                             close turns sharply or loops there; the contour closes by itself, do not repeat the \
                             first point last)",
                            pts[j][0],
                            pts[j][1],
                            gap * 1e3
                        ),
                    ));
                }
            }
        }
        if !out.is_empty() {
            return out;
        }
        if let Some(x) = traced.self_crossing() {
            out.push((
                "points",
                format!(
                    "the spline through the points crosses itself near ({:.3}, {:.3}) m: a contour must be a simple \
                     closed curve, with an inside and an outside for the sign of e_c (reorder the points)",
                    x.x, x.y
                ),
            ));
        }
        out
    }
}
