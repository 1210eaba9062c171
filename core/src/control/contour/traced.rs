//! A contour given as a parametric curve and its spec: the spec as written, the
//! curve's table traced once when the set-up is read, and the [`Contour`] every
//! such contour shares (the signed-distance field of [`super::curve`] at the
//! foot of the tip). Each kind (`ellipse`, `superellipse`, `spline`) is a
//! [`CurveSpec`]: its curve, its field's parameters and its own checks.

use super::curve::{Curve, DistanceField, Foot, FootHint, Traced};
use super::{Contour, FieldAt};
use arm::{Mat2, Vec2};
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// What a curve contour's spec gives the shared code.
pub trait CurveSpec: Clone + PartialEq + std::fmt::Debug {
    /// The parametric curve it describes.
    type Curve: Curve;
    /// Table samples for the foot search (each kind says why its number is enough).
    const SAMPLES: usize;
    /// The curve.
    fn curve(&self) -> Self::Curve;
    /// The field's parameters c0, k0, μ, ε.
    fn field(&self) -> DistanceField;
    /// The spec's own problems, and whether the traced curve is sane enough for
    /// the field's width check (which needs its half width).
    fn shape_problems(&self, traced: &Traced<Self::Curve>) -> (Vec<(&'static str, String)>, bool);
}

/// A curve contour: the spec as written and its traced table (built once, when the
/// set-up is read, so that the real-time calls only look up and refine). It reads
/// and writes as its spec, and two are equal when their specs are.
#[derive(Clone)]
pub struct TracedContour<S: CurveSpec> {
    spec: S,
    traced: Traced<S::Curve>,
}

impl<S: CurveSpec> From<S> for TracedContour<S> {
    fn from(spec: S) -> Self {
        let traced = Traced::new(spec.curve(), S::SAMPLES);
        TracedContour { spec, traced }
    }
}

impl<S: CurveSpec> TracedContour<S> {
    /// The spec as written.
    pub fn spec(&self) -> &S {
        &self.spec
    }

    /// The traced curve (its foot queries, length, curvature).
    pub fn traced(&self) -> &Traced<S::Curve> {
        &self.traced
    }
}

impl<S: CurveSpec> TracedContour<S> {
    /// v, ∂v/∂y and e_c at a foot (zeros and −∞ without one).
    #[inline]
    fn field_of(&self, foot: Option<Foot>) -> FieldAt {
        match foot {
            Some(f) => {
                let field = self.spec.field();
                FieldAt { v: field.velocity(&f), dv: field.jacobian(&f), e_c: -f.d }
            }
            None => FieldAt { v: Vec2::zeros(), dv: Mat2::zeros(), e_c: f64::NEG_INFINITY },
        }
    }
}

impl<S: CurveSpec> PartialEq for TracedContour<S> {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

impl<S: CurveSpec> std::fmt::Debug for TracedContour<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.spec.fmt(f)
    }
}

impl<S: CurveSpec + Serialize> Serialize for TracedContour<S> {
    fn serialize<Z: Serializer>(&self, s: Z) -> Result<Z::Ok, Z::Error> {
        self.spec.serialize(s)
    }
}

impl<'de, S: CurveSpec + Deserialize<'de>> Deserialize<'de> for TracedContour<S> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        S::deserialize(d).map(TracedContour::from)
    }
}

impl<S: CurveSpec + JsonSchema> JsonSchema for TracedContour<S> {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        S::schema_name()
    }

    fn json_schema(g: &mut schemars::SchemaGenerator) -> schemars::Schema {
        S::json_schema(g)
    }
}

impl<S: CurveSpec> Contour for TracedContour<S> {
    fn velocity(&self, y: &Vec2) -> Vec2 {
        self.traced.foot(y).map_or_else(Vec2::zeros, |f| self.spec.field().velocity(&f))
    }

    fn jacobian(&self, y: &Vec2) -> Mat2 {
        self.traced.foot(y).map_or_else(Mat2::zeros, |f| self.spec.field().jacobian(&f))
    }

    /// −d: the signed distance, positive inside; −∞ for a position that is not finite.
    fn contouring_error(&self, y: &Vec2) -> f64 {
        self.traced.foot(y).map_or(f64::NEG_INFINITY, |f| -f.d)
    }

    fn polyline(&self, n: usize) -> Vec<Vec2> {
        self.traced.polyline(n)
    }

    /// One foot search for all three (each alone searches again).
    fn field_at(&self, y: &Vec2) -> FieldAt {
        self.field_of(self.traced.foot(y))
    }

    /// One foot search, from where the caller's last ended.
    #[inline]
    fn field_from(&self, y: &Vec2, hint: &mut FootHint) -> FieldAt {
        self.field_of(self.traced.foot_from(y, hint))
    }

    #[inline]
    fn contouring_error_from(&self, y: &Vec2, hint: &mut FootHint) -> f64 {
        self.traced.foot_from(y, hint).map_or(f64::NEG_INFINITY, |f| -f.d)
    }

    fn problems(&self) -> Vec<(&'static str, String)> {
        let (mut out, sane) = self.spec.shape_problems(&self.traced);
        out.extend(self.spec.field().problems(sane.then(|| self.traced.half_width())));
        out
    }
}
