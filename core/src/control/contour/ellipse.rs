//! An ellipse, with the signed-distance field of [`super::curve`].

use super::curve::{frame_is_sane, frame_problems, rotation, Curve, DistanceField, Jet, Traced};
use super::traced::{CurveSpec, TracedContour};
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

/// The ellipse contour: its spec and its traced table.
pub type Ellipse = TracedContour<EllipseSpec>;

impl CurveSpec for EllipseSpec {
    type Curve = EllipseCurve;

    /// 0.35° of the parameter apart, under 0.5 mm of arc on the shipped ellipse,
    /// fine against its smallest radius of curvature (36 mm): near any tip the
    /// sampled distance has one local minimum per part of the contour, and the true
    /// one lies between the neighbours of that sample, where the Newton search looks.
    const SAMPLES: usize = 1024;

    fn curve(&self) -> EllipseCurve {
        EllipseCurve {
            centre: Vec2::new(self.center[0], self.center[1]),
            axes: self.semi_axes,
            rot: rotation(self.rotation_deg),
        }
    }

    fn field(&self) -> DistanceField {
        DistanceField { c0: self.c0, k0: self.k0, mu: self.mu, eps: self.eps }
    }

    fn shape_problems(&self, _: &Traced<EllipseCurve>) -> (Vec<(&'static str, String)>, bool) {
        let (c, ax, rot) = (self.center, self.semi_axes, self.rotation_deg);
        (frame_problems(c, ax, rot), frame_is_sane(c, ax, rot))
    }
}
