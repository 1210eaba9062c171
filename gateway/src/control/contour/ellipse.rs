//! An ellipse, with the signed-distance field of [`super::curve`].

use super::curve::{frame_is_sane, frame_problems, rotation, Curve, DistanceField, Jet, Traced};
use super::Contour;
use arm::{Mat2, Vec2};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `[contour] kind = "ellipse"`: the ellipse as written in the set-up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EllipseSpec {
    /// Centre, m.
    pub center: [f64; 2],
    /// Semi-axes a (along the rotated y1 axis) and b, m.
    pub semi_axes: [f64; 2],
    /// Rotation of the a axis from y1, counter-clockwise, degrees.
    #[serde(default)]
    pub rotation_deg: f64,
    /// Speed along the ellipse c0, m/s.
    pub c0: f64,
    /// Approach speed far from it k0, m/s.
    pub k0: f64,
    /// Decay of the tangential part away from it μ, 1/m.
    pub mu: f64,
    /// Distance at which the approach speed is k0/2, ε, m.
    pub eps: f64,
}

/// The ellipse y = centre + R(θ0)·[a cos s, b sin s], s ∈ [0, 2π): counter-clockwise,
/// as the paper's circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EllipseCurve {
    centre: Vec2,
    axes: [f64; 2],
    rot: Mat2,
}

impl Curve for EllipseCurve {
    fn period(&self) -> f64 {
        std::f64::consts::TAU
    }

    #[inline]
    fn jet(&self, s: f64) -> Jet {
        let (sn, cs) = s.sin_cos();
        let [a, b] = self.axes;
        Jet {
            p: self.centre + self.rot * Vec2::new(a * cs, b * sn),
            d1: self.rot * Vec2::new(-a * sn, b * cs),
            d2: self.rot * Vec2::new(-a * cs, -b * sn),
        }
    }
}

/// The ellipse contour: its spec and its traced table (built once, when the set-up is
/// read, so that the real-time calls only look up and refine).
#[derive(Clone, Serialize, Deserialize, JsonSchema)]
#[serde(from = "EllipseSpec", into = "EllipseSpec")]
pub struct Ellipse {
    spec: EllipseSpec,
    traced: Traced<EllipseCurve>,
}

/// Table samples: 0.35° of the parameter apart, under 0.5 mm of arc on the shipped
/// ellipse, fine against its smallest radius of curvature (36 mm): near any tip the
/// sampled distance has one local minimum per part of the contour, and the true one
/// lies between the neighbours of that sample, where the Newton search looks.
const SAMPLES: usize = 1024;

impl From<EllipseSpec> for Ellipse {
    fn from(spec: EllipseSpec) -> Self {
        let curve = EllipseCurve {
            centre: Vec2::new(spec.center[0], spec.center[1]),
            axes: spec.semi_axes,
            rot: rotation(spec.rotation_deg),
        };
        Ellipse { spec, traced: Traced::new(curve, SAMPLES) }
    }
}

impl From<Ellipse> for EllipseSpec {
    fn from(e: Ellipse) -> Self {
        e.spec
    }
}

impl PartialEq for Ellipse {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

impl std::fmt::Debug for Ellipse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.spec.fmt(f)
    }
}

impl Ellipse {
    /// The spec as written.
    pub fn spec(&self) -> &EllipseSpec {
        &self.spec
    }

    /// The traced curve (its foot queries, length, curvature).
    pub fn traced(&self) -> &Traced<EllipseCurve> {
        &self.traced
    }

    fn field(&self) -> DistanceField {
        let s = &self.spec;
        DistanceField { c0: s.c0, k0: s.k0, mu: s.mu, eps: s.eps }
    }
}

impl Contour for Ellipse {
    fn velocity(&self, y: &Vec2) -> Vec2 {
        self.traced.foot(y).map_or_else(Vec2::zeros, |f| self.field().velocity(&f))
    }

    fn jacobian(&self, y: &Vec2) -> Mat2 {
        self.traced.foot(y).map_or_else(Mat2::zeros, |f| self.field().jacobian(&f))
    }

    /// −d: the signed distance, positive inside; −∞ for a position that is not finite.
    fn contouring_error(&self, y: &Vec2) -> f64 {
        self.traced.foot(y).map_or(f64::NEG_INFINITY, |f| -f.d)
    }

    fn polyline(&self, n: usize) -> Vec<Vec2> {
        self.traced.polyline(n)
    }

    fn problems(&self) -> Vec<(&'static str, String)> {
        let s = &self.spec;
        let mut out = frame_problems(s.center, s.semi_axes, s.rotation_deg);
        let sane = frame_is_sane(s.center, s.semi_axes, s.rotation_deg);
        out.extend(self.field().problems(sane.then(|| self.traced.half_width())));
        out
    }
}
