//! Desired contours and their velocity fields: the seam between "where the tip
//! should go" and the controller that takes it there.
//!
//! A contour gives the field v(y) the kinematic loop (9) follows, its Jacobian
//! ∂v/∂y (for ω̇_d in (13), analytic so that ω̇_d is not a differenced, noisy ω_d),
//! the contouring error (a signed distance to the contour, the paper's figure of
//! merit) and a polyline for figures and for the reach check. Everything else —
//! validation of a set-up, metrics, the path figure — uses only this trait.
//!
//! A new contour is one file here implementing [`Contour`] plus one line in the
//! `contours!` list at the bottom of this file.

use arm::{Mat2, Vec2};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use circle::CircleField;
pub use curve::FootHint;

/// A closed desired contour with its velocity field.
pub trait Contour {
    /// The desired tip velocity v(y), m/s.
    fn velocity(&self, y: &Vec2) -> Vec2;
    /// ∂v/∂y at y, 1/s.
    fn jacobian(&self, y: &Vec2) -> Mat2;
    /// The contouring error at y: signed distance to the contour, m, positive on
    /// the inside.
    fn contouring_error(&self, y: &Vec2) -> f64;
    /// The contour as a closed polyline of about `n` segments (first point repeated
    /// last), m.
    fn polyline(&self, n: usize) -> Vec<Vec2>;
    /// Every parameter that cannot work: (field name, why).
    fn problems(&self) -> Vec<(&'static str, String)>;
    /// v(y), ∂v/∂y and e_c at once, as the control step needs them every cycle: a
    /// contour that finds the nearest point first (the curve contours) finds it once.
    #[inline]
    fn field_at(&self, y: &Vec2) -> FieldAt {
        FieldAt { v: self.velocity(y), dv: self.jacobian(y), e_c: self.contouring_error(y) }
    }
    /// [`Contour::field_at`], to the bit, for a caller that keeps `hint` from one
    /// call to the next (a controller, from cycle to cycle): a contour that searches
    /// for the nearest point (the curve contours) starts from where the last search
    /// ended ([`curve::Traced::foot_from`]). Others ignore it.
    #[inline]
    fn field_from(&self, y: &Vec2, hint: &mut FootHint) -> FieldAt {
        let _ = hint;
        self.field_at(y)
    }
    /// [`Contour::contouring_error`], to the bit, with `hint` as in
    /// [`Contour::field_from`].
    #[inline]
    fn contouring_error_from(&self, y: &Vec2, hint: &mut FootHint) -> f64 {
        let _ = hint;
        self.contouring_error(y)
    }
}

/// The field at one position: [`Contour::field_at`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldAt {
    /// v(y), m/s.
    pub v: Vec2,
    /// ∂v/∂y, 1/s.
    pub dv: Mat2,
    /// The contouring error, m.
    pub e_c: f64,
}

/// Points on the contour that lie outside the annulus `reach` (min, max distance
/// from the base) an arm can reach without stretching or folding: empty when the
/// whole contour is reachable.
pub fn unreachable_points(c: &dyn Contour, reach: (f64, f64)) -> Vec<Vec2> {
    c.polyline(REACH_CHECK_SEGMENTS).into_iter().filter(|p| p.norm() <= reach.0 || p.norm() >= reach.1).collect()
}

/// Segments of the polyline the reach check samples: 1° steps on a circle.
const REACH_CHECK_SEGMENTS: usize = 360;

/// Declares each contour's module, the config enum of every contour
/// (`[contour] kind = "…"`) and its dispatch; one line per contour.
macro_rules! contours {
    ($($(#[$doc:meta])* $variant:ident($module:ident::$ty:ident) = $name:literal,)*) => {
        $(pub mod $module;)*

        /// `[contour]`: which contour, with its parameters (`kind` names it).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
        #[serde(tag = "kind", rename_all = "snake_case")]
        pub enum ContourConfig {
            $($(#[$doc])* #[serde(rename = $name)] $variant($module::$ty),)*
        }

        impl ContourConfig {
            /// The contour itself.
            pub fn get(&self) -> &dyn Contour {
                match self {
                    $(ContourConfig::$variant(c) => c,)*
                }
            }

            /// Its `kind` in configs.
            pub fn kind(&self) -> &'static str {
                match self {
                    $(ContourConfig::$variant(_) => $name,)*
                }
            }
        }

        impl Contour for ContourConfig {
            #[inline]
            fn velocity(&self, y: &Vec2) -> Vec2 {
                match self {
                    $(ContourConfig::$variant(c) => c.velocity(y),)*
                }
            }
            #[inline]
            fn jacobian(&self, y: &Vec2) -> Mat2 {
                match self {
                    $(ContourConfig::$variant(c) => c.jacobian(y),)*
                }
            }
            #[inline]
            fn contouring_error(&self, y: &Vec2) -> f64 {
                match self {
                    $(ContourConfig::$variant(c) => c.contouring_error(y),)*
                }
            }
            fn polyline(&self, n: usize) -> Vec<Vec2> {
                self.get().polyline(n)
            }
            fn problems(&self) -> Vec<(&'static str, String)> {
                self.get().problems()
            }
            #[inline]
            fn field_at(&self, y: &Vec2) -> FieldAt {
                match self {
                    $(ContourConfig::$variant(c) => c.field_at(y),)*
                }
            }
            #[inline]
            fn field_from(&self, y: &Vec2, hint: &mut FootHint) -> FieldAt {
                match self {
                    $(ContourConfig::$variant(c) => c.field_from(y, hint),)*
                }
            }
            #[inline]
            fn contouring_error_from(&self, y: &Vec2, hint: &mut FootHint) -> f64 {
                match self {
                    $(ContourConfig::$variant(c) => c.contouring_error_from(y, hint),)*
                }
            }
        }
    };
}

/// The closed-curve machinery the signed-distance contours share (not a contour).
pub mod curve;
pub mod traced;

contours! {
    /// The circle of the paper's experiment (Fig. 4).
    Circle(circle::CircleField) = "circle",
    /// An ellipse: centre, semi-axes, rotation.
    Ellipse(ellipse::Ellipse) = "ellipse",
    /// A superellipse |x/a|ⁿ + |y/b|ⁿ = 1 (n = 4: a rounded rectangle).
    Superellipse(superellipse::Superellipse) = "superellipse",
    /// A closed periodic cubic spline through the set-up's points.
    Spline(spline::Spline) = "spline",
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_circle_polyline_lies_on_the_circle_and_closes() {
        let c = ContourConfig::Circle(CircleField::PAPER);
        let p = c.polyline(64);
        assert_eq!(p.len(), 65);
        assert!((p[0] - p[64]).norm() < 1e-12);
        assert!(p.iter().all(|y| c.contouring_error(y).abs() < 1e-12));
        assert_eq!(c.kind(), "circle");
    }

    #[test]
    fn reach_is_checked_on_the_polyline() {
        let c = CircleField::PAPER;
        // The paper's circle spans 0.175..0.345 m from the base.
        assert!(unreachable_points(&c, (0.1, 0.5)).is_empty());
        assert!(!unreachable_points(&c, (0.1, 0.3)).is_empty());
        assert!(!unreachable_points(&c, (0.2, 0.5)).is_empty());
    }

    #[test]
    fn config_names_the_kind() {
        let t: ContourConfig = toml::from_str(
            "kind = \"circle\"\ncenter = [0.26, 0.0]\nradius = 0.085\nc0 = 0.65\nk0 = 0.3\nmu = 300.0\neps = 1e-3",
        )
        .unwrap();
        assert_eq!(t, ContourConfig::Circle(CircleField::PAPER));
        assert!(toml::from_str::<ContourConfig>("kind = \"square\"").is_err());
    }
}
