//! The set-up's contour as a trajectory: the desired tip y_d(t), ẏ_d(t), ÿ_d(t) of a
//! tip travelling the contour at a constant tangential speed, for the
//! time-parameterised baseline ([`super::baseline`]).
//!
//! The velocity field (9)–(10) needs no timing: v(y) says where to go from wherever
//! the tip is. A trajectory tracker needs a desired point at each instant, so the
//! contour is made one here, from the [`Contour`] trait alone (its polyline and its
//! field), and every contour kind works:
//!
//! - a fine polyline ([`SEGMENTS`] segments) is interpolated by a closed (periodic)
//!   cubic spline on its chord lengths: C², so ÿ_d is continuous;
//! - its arc length is tabulated at the knots (Gauss–Legendre per segment), and the
//!   point at arc length σ is found by Newton's method on the segment's arc length,
//!   so the tip moves at exactly the speed asked whatever the polyline's spacing;
//! - the speed is the field's own on the contour, c0 = |v| averaged over the polyline
//!   (every field here is c0·t on its contour, so the mean is c0 to rounding), and the
//!   direction is the field's (the polyline is reversed when it runs against v).
//!
//! At the arc σ(t) = σ0 + c0 t the tip then has ẏ_d = c0 T (T the unit tangent) and
//! ÿ_d = c0² κ N, normal to the contour with the magnitude of the curvature κ there:
//! c0²/r0 towards the centre on a circle, the acceleration the field's own flow has
//! on the contour (the `Setup::contour_torque` check).
//!
//! Where the tip starts off the contour (the paper's experiment starts 0.26 m away),
//! the tracker cannot be asked to be on it at once: [`Plan`] adds a smooth approach.

use super::contour::Contour;
use arm::Vec2;

/// Segments of the polyline the spline is fitted through: 2048 on the paper's
/// circle are 0.26 mm apart, and the spline's distance from the circle is then
/// O(h⁴κ³) ≈ 10⁻¹¹ m, far below the encoders' 2.8 µm at the tip.
pub const SEGMENTS: usize = 2048;

/// Gauss–Legendre nodes on [−1, 1], five points: exact for polynomials up to degree
/// 9; the speed |y'| along a spline segment is a smooth function nearly constant over
/// it, integrated to rounding.
const GL_X: [f64; 5] =
    [0.0, -0.538_469_310_105_683_1, 0.538_469_310_105_683_1, -0.906_179_845_938_664, 0.906_179_845_938_664];
/// Their weights.
const GL_W: [f64; 5] = [
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
    0.236_926_885_056_189_1,
];

/// The desired tip motion at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Desired {
    /// y_d, m.
    pub y: Vec2,
    /// ẏ_d, m/s.
    pub yd: Vec2,
    /// ÿ_d, m/s².
    pub ydd: Vec2,
}

/// A point of the spline and its first two derivatives in the chord parameter.
#[derive(Debug, Clone, Copy)]
struct Jet {
    p: Vec2,
    d1: Vec2,
    d2: Vec2,
}

/// The contour as a closed C² curve with an arc-length table, in the field's
/// direction of travel. Built once (it allocates); evaluated without allocating.
#[derive(Debug, Clone, PartialEq)]
pub struct ContourTrajectory {
    /// Chord-length knots u_0 = 0 … u_n (the closing knot included).
    knots: Vec<f64>,
    /// The n polyline points, in the direction of travel.
    points: Vec<Vec2>,
    /// The spline's second derivatives at the points.
    second: Vec<Vec2>,
    /// Arc length at each knot, n + 1 values, the last the contour's length.
    arc: Vec<f64>,
    /// Tangential speed c0, m/s.
    speed: f64,
}

impl ContourTrajectory {
    /// The trajectory of `contour`, travelled as its field travels it.
    ///
    /// Panics on a contour whose polyline has fewer than three distinct points (no
    /// validated contour has).
    pub fn new(contour: &dyn Contour) -> ContourTrajectory {
        let mut points: Vec<Vec2> = Vec::with_capacity(SEGMENTS + 1);
        for p in contour.polyline(SEGMENTS) {
            if points.last().is_none_or(|q: &Vec2| (p - q).norm() > 1e-12) {
                points.push(p);
            }
        }
        while points.len() > 1 && (points[0] - points[points.len() - 1]).norm() <= 1e-12 {
            points.pop();
        }
        let n = points.len();
        assert!(n >= 3, "a contour's polyline has at least three distinct points");
        // The field's direction: v against the polyline's central-difference tangents.
        let along: f64 =
            (0..n).map(|i| contour.velocity(&points[i]).dot(&(points[(i + 1) % n] - points[(i + n - 1) % n]))).sum();
        if along < 0.0 {
            points.reverse();
        }
        let speed = points.iter().map(|p| contour.velocity(p).norm()).sum::<f64>() / n as f64;
        let h: Vec<f64> = (0..n).map(|i| (points[(i + 1) % n] - points[i]).norm()).collect();
        let mut knots = Vec::with_capacity(n + 1);
        knots.push(0.0);
        for (i, &hi) in h.iter().enumerate() {
            knots.push(knots[i] + hi);
        }
        let second = periodic_spline(&points, &h);
        let mut t = ContourTrajectory { knots, points, second, arc: Vec::with_capacity(n + 1), speed };
        t.arc.push(0.0);
        for (i, &hi) in h.iter().enumerate() {
            let a = t.arc[i] + t.partial_arc(i, hi);
            t.arc.push(a);
        }
        t
    }

    /// The tangential speed c0, m/s: the field's on the contour.
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// The contour's length, m.
    pub fn length(&self) -> f64 {
        self.arc[self.arc.len() - 1]
    }

    /// Segments of the spline.
    fn segments(&self) -> usize {
        self.points.len()
    }

    /// The spline on segment `i` at `b` from its first knot (0 ≤ b ≤ h_i).
    #[inline]
    fn jet(&self, i: usize, b: f64) -> Jet {
        let n = self.segments();
        let h = self.knots[i + 1] - self.knots[i];
        let a = h - b;
        let (p0, p1) = (self.points[i], self.points[(i + 1) % n]);
        let (m0, m1) = (self.second[i], self.second[(i + 1) % n]);
        Jet {
            p: (m0 * a.powi(3) + m1 * b.powi(3)) / (6.0 * h)
                + (p0 / h - m0 * h / 6.0) * a
                + (p1 / h - m1 * h / 6.0) * b,
            d1: (m1 * b * b - m0 * a * a) / (2.0 * h) + (p1 - p0) / h - (m1 - m0) * h / 6.0,
            d2: (m0 * a + m1 * b) / h,
        }
    }

    /// Arc length along segment `i` from its first knot to `b`.
    #[inline]
    fn partial_arc(&self, i: usize, b: f64) -> f64 {
        let half = 0.5 * b;
        (0..5).map(|k| GL_W[k] * self.jet(i, half * (1.0 + GL_X[k])).d1.norm()).sum::<f64>() * half
    }

    /// The segment holding arc length `s` (0 ≤ s < length): the last knot at or
    /// before it, by bisection.
    fn segment_at(&self, s: f64) -> usize {
        let (mut lo, mut hi) = (0, self.segments());
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.arc[mid] <= s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// The desired motion at arc length `s` (any real: it wraps round the contour),
    /// travelled at c0: y on the contour, ẏ = c0 T, ÿ = c0² κ N.
    ///
    /// With the spline's jet (p, p', p'') in its chord parameter u and u̇ = c0/|p'|,
    /// ẏ = p' u̇ = c0 p'/|p'| and ÿ = c0² (p'' − (p''·T) T)/|p'|²: the tangential part
    /// of ÿ vanishes identically (the speed is constant), whatever |p'| is.
    pub fn at_arc(&self, s: f64) -> Desired {
        let s = s.rem_euclid(self.length());
        let i = self.segment_at(s);
        let h = self.knots[i + 1] - self.knots[i];
        let r = s - self.arc[i];
        let mut b = (h * r / (self.arc[i + 1] - self.arc[i])).clamp(0.0, h);
        // Newton on A(b) = r, A' = |p'|: the arc is within 10⁻⁵ of the chord, so two
        // iterations reach rounding; four are taken.
        for _ in 0..4 {
            let speed = self.jet(i, b).d1.norm();
            b = (b - (self.partial_arc(i, b) - r) / speed).clamp(0.0, h);
        }
        let j = self.jet(i, b);
        let norm = j.d1.norm();
        let t = j.d1 / norm;
        let c0 = self.speed;
        Desired { y: j.p, yd: c0 * t, ydd: c0 * c0 * (j.d2 - j.d2.dot(&t) * t) / (norm * norm) }
    }

    /// Arc length of the contour's point nearest to `y`.
    ///
    /// The nearest polyline point, then Newton's method on (p − y)·p' = 0 in each of
    /// its two segments (kept inside them), the nearer foot taken.
    pub fn nearest_arc(&self, y: &Vec2) -> f64 {
        let n = self.segments();
        let k = (0..n)
            .min_by(|&a, &b| (self.points[a] - y).norm_squared().total_cmp(&(self.points[b] - y).norm_squared()))
            .unwrap_or(0);
        let mut best = (f64::INFINITY, 0.0);
        for i in [(k + n - 1) % n, k] {
            let h = self.knots[i + 1] - self.knots[i];
            let mut b = if i == k { 0.0 } else { h };
            for _ in 0..8 {
                let j = self.jet(i, b);
                let e = j.p - y;
                let slope = j.d1.norm_squared() + e.dot(&j.d2);
                if slope <= 0.0 {
                    break;
                }
                b = (b - e.dot(&j.d1) / slope).clamp(0.0, h);
            }
            let d = (self.jet(i, b).p - y).norm();
            if d < best.0 {
                best = (d, self.arc[i] + self.partial_arc(i, b));
            }
        }
        best.1
    }
}

/// The second derivatives of the periodic cubic spline through `p` with spacings
/// `h` (h_i from p_i to p_{i+1}, cyclic): the solution of
/// h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} = 6 (Δ_i − Δ_{i−1}),
/// Δ_i = (p_{i+1} − p_i)/h_i, by Gauss–Seidel. The system is strictly diagonally
/// dominant (each diagonal twice its row's other entries), so every sweep at least
/// halves the error: 100 sweeps reach rounding from zero.
fn periodic_spline(p: &[Vec2], h: &[f64]) -> Vec<Vec2> {
    let n = p.len();
    let slope = |i: usize| (p[(i + 1) % n] - p[i]) / h[i];
    let rhs: Vec<Vec2> = (0..n).map(|i| 6.0 * (slope(i) - slope((i + n - 1) % n))).collect();
    let mut m = vec![Vec2::zeros(); n];
    for _ in 0..100 {
        for i in 0..n {
            let (hl, hr) = (h[(i + n - 1) % n], h[i]);
            m[i] = (rhs[i] - hl * m[(i + n - 1) % n] - hr * m[(i + 1) % n]) / (2.0 * (hl + hr));
        }
    }
    m
}

/// A quintic y(τ) = Σ c_j τ^j, 0 ≤ τ ≤ T: the smoothest polynomial joining two
/// states (position, velocity, acceleration) in a given time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Quintic {
    c: [Vec2; 6],
}

impl Quintic {
    /// From (p0, v0, a0) at τ = 0 to (p1, v1, a1) at τ = T.
    fn joining(start: &Desired, end: &Desired, t: f64) -> Quintic {
        let (p0, v0, a0) = (start.y, start.yd, start.ydd);
        let (p1, v1, a1) = (end.y, end.yd, end.ydd);
        let d = p1 - p0;
        Quintic {
            c: [
                p0,
                v0,
                a0 / 2.0,
                (20.0 * d - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t * t) / (2.0 * t.powi(3)),
                (-30.0 * d + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t * t) / (2.0 * t.powi(4)),
                (12.0 * d - 6.0 * (v1 + v0) * t - (a0 - a1) * t * t) / (2.0 * t.powi(5)),
            ],
        }
    }

    fn at(&self, tau: f64) -> Desired {
        let c = &self.c;
        Desired {
            y: c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5])))),
            yd: c[1] + tau * (2.0 * c[2] + tau * (3.0 * c[3] + tau * (4.0 * c[4] + tau * 5.0 * c[5]))),
            ydd: 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5])),
        }
    }
}

/// The timing of one trial's trajectory, fixed at the first measurement y0: a smooth
/// approach from y0 at rest onto the contour, then the contour at c0.
///
/// The contour part passes the contour's point nearest y0 (arc σ*) at T_a/2 and runs
/// on at c0: σ(t) = σ* + c0 (t − T_a/2), so the trajectory "starts where the tip
/// starts", shifted in time by the half of the approach in which a tip starting from
/// rest would gain the speed. Over [0, T_a] the quintic joins y0 (at rest, no
/// acceleration) to the contour motion at T_a (position, velocity and acceleration):
/// y_d is C² throughout.
///
/// T_a = max(2D/|v(y0)|, L/(π c0)), D the distance from y0 to the contour and L its
/// length. The first: a minimum-jerk move over D peaks at 1.875 D/T_a, so the
/// approach goes at about the field's own speed where the tip starts (the field
/// takes the same path at |v(y0)|, k0 far away); the second: reaching c0 from rest
/// takes at least a π-th of a lap (c0/T_a ≤ c0²/(2R) with R = L/2π, half the
/// centripetal acceleration of a circle as long, so the start asks no more of the
/// arm than following the contour does), and it is the whole approach for a tip that
/// starts on the contour. On the paper's set-up (D = 0.26 m, |v(y0)| = 0.30 m/s) the
/// approach takes 1.76 s; the steady state (the second half of the trial) is on the
/// contour.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Plan {
    approach: Quintic,
    /// T_a, s.
    duration: f64,
    /// Arc length where the approach joins the contour, m.
    join: f64,
}

impl Plan {
    /// The plan for a tip first measured at `y0`; allocates nothing.
    pub fn new(traj: &ContourTrajectory, contour: &dyn Contour, y0: Vec2) -> Plan {
        let c0 = traj.speed();
        let nearest = traj.nearest_arc(&y0);
        let distance = (traj.at_arc(nearest).y - y0).norm();
        let field = contour.velocity(&y0).norm();
        let pace = if field > 1e-3 * c0 { field } else { c0 };
        let duration = (2.0 * distance / pace).max(traj.length() / (std::f64::consts::PI * c0));
        let join = nearest + 0.5 * c0 * duration;
        let start = Desired { y: y0, yd: Vec2::zeros(), ydd: Vec2::zeros() };
        Plan { approach: Quintic::joining(&start, &traj.at_arc(join), duration), duration, join }
    }

    /// T_a: when the trajectory is on the contour, s after the first measurement.
    pub fn approach_time(&self) -> f64 {
        self.duration
    }

    /// The desired motion `t` seconds after the first measurement.
    pub fn desired(&self, traj: &ContourTrajectory, t: f64) -> Desired {
        if t < self.duration {
            self.approach.at(t.max(0.0))
        } else {
            traj.at_arc(self.join + traj.speed() * (t - self.duration))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::contour::{CircleField, ContourConfig};

    fn circle() -> (ContourConfig, ContourTrajectory) {
        let c = ContourConfig::Circle(CircleField::PAPER);
        let t = ContourTrajectory::new(&c);
        (c, t)
    }

    /// On the circle: y_d on it, |ẏ_d| = c0 along the field, ÿ_d = c0²/r0 towards
    /// the centre; the length is 2π r0.
    #[test]
    fn the_circle_at_constant_speed() {
        let (c, t) = circle();
        let f = CircleField::PAPER;
        assert!((t.speed() - f.c0).abs() < 1e-12, "c0 {}", t.speed());
        assert!((t.length() - std::f64::consts::TAU * f.radius).abs() < 1e-9, "length {}", t.length());
        for k in 0..1000 {
            let d = t.at_arc(k as f64 * 0.001_37);
            assert!(c.contouring_error(&d.y).abs() < 1e-9, "e_c {}", c.contouring_error(&d.y));
            assert!((d.yd.norm() - f.c0).abs() < 1e-12);
            assert!(d.yd.dot(&c.velocity(&d.y)) > 0.0, "the field's direction");
            let inward = (f.centre() - d.y).normalize();
            let a = f.c0 * f.c0 / f.radius;
            assert!((d.ydd - a * inward).norm() < 1e-4 * a, "ÿ {} against {}", d.ydd, a * inward);
        }
    }

    /// ẏ_d and ÿ_d are the derivatives of y_d: central differences in time agree.
    #[test]
    fn derivatives_are_consistent() {
        let (_, t) = circle();
        let (c0, dt) = (t.speed(), 1e-4);
        for k in 0..50 {
            let s = k as f64 * 0.0107;
            let (a, b, m) = (t.at_arc(s - c0 * dt), t.at_arc(s + c0 * dt), t.at_arc(s));
            assert!(((b.y - a.y) / (2.0 * dt) - m.yd).norm() < 1e-6);
            assert!(((b.yd - a.yd) / (2.0 * dt) - m.ydd).norm() < 1e-3);
        }
    }

    #[test]
    fn the_nearest_point_is_found() {
        let (_, t) = circle();
        let f = CircleField::PAPER;
        for k in 0..36 {
            let a = k as f64 * 10f64.to_radians() + 0.01;
            let y = f.centre() + 0.2 * Vec2::new(a.cos(), a.sin());
            let foot = t.at_arc(t.nearest_arc(&y)).y;
            let want = f.centre() + f.radius * Vec2::new(a.cos(), a.sin());
            assert!((foot - want).norm() < 1e-9, "{foot} against {want}");
        }
    }

    /// The plan starts at y0 at rest and joins the contour motion smoothly.
    #[test]
    fn the_approach_joins_the_contour() {
        let (c, t) = circle();
        let y0 = Vec2::new(0.5436, 0.1979);
        let p = Plan::new(&t, &c, y0);
        let d0 = p.desired(&t, 0.0);
        assert!((d0.y - y0).norm() < 1e-15 && d0.yd.norm() == 0.0 && d0.ydd.norm() == 0.0);
        let ta = p.approach_time();
        assert!(ta > 1.5 && ta < 2.0, "T_a {ta}");
        // 2 ns apart: the position moves by 1.3 nm at c0.
        let (a, b) = (p.desired(&t, ta - 1e-9), p.desired(&t, ta + 1e-9));
        assert!((a.y - b.y).norm() < 2e-9 && (a.yd - b.yd).norm() < 1e-6 && (a.ydd - b.ydd).norm() < 1e-4);
        assert!(c.contouring_error(&p.desired(&t, ta + 0.3).y).abs() < 1e-9);
    }
}
