//! What the ellipse, the superellipse and the spline share: a closed C² curve traced
//! once into a table, the closest point on it of any tip position (its foot), and the
//! velocity field built on the signed distance to it.
//!
//! # The field
//!
//! The circle's field (`circle.rs`) is v = −k(y) f ∇f + c(y) R∇f on f = ‖y − yc‖² − r0².
//! For any other contour the same form is taken on the signed distance d(y) (positive
//! outside), whose gradient is a unit vector, ‖∇d‖ = 1: with the foot p of y on the
//! contour, n the outward unit normal there and t the unit tangent in the direction of
//! travel,
//!
//! v(y) = −k0 φ(d) n + c0 ψ(d) t,  φ(d) = d / (|d| + ε),  ψ(d) = e^{−μ|d|}.
//!
//! On the contour (d = 0) v = c0 t: tangent, at the speed c0. Off it the normal part
//! points back at it from both sides, with a speed k0·|d|/(|d| + ε) that tends to k0
//! far away and reaches k0/2 at |d| = ε; the tangential part fades over 1/μ. It is the
//! circle's field with |f|‖∇f‖ replaced by |d|: near the paper's circle |f|‖∇f‖ ≈
//! 4 r0² |d| and μ|f| ≈ 2 r0 μ|d|, so ε = 1e-3 m³ / (4 r0²) = 34.6 mm and μ = 2 r0 ·
//! 300 m⁻² = 51 1/m reproduce the paper's field to first order in d. The kinematic loop
//! (9) follows v(y), and (13) needs ω̇_d, hence ∂v/∂y, derived below in closed form.
//!
//! # Its Jacobian
//!
//! Conventions: the curve p(s) is traced in the direction of travel, T = p'/‖p'‖, R the
//! 90° rotation (Rx = [−x2, x1]), o = +1 when the curve runs counter-clockwise and −1
//! clockwise (the sign of its area). The outward normal is n = −o R T (the inside is on
//! the left of a counter-clockwise curve). With κ_p = (p' × p'')/‖p'‖³ the curvature
//! signed to the left of travel, κ = o κ_p is positive where the contour bends towards
//! its inside (everywhere on a convex contour), and along the arc length σ
//!
//! dT/dσ = κ_p R T = −κ n,  dn/dσ = −o R dT/dσ = κ T.
//!
//! A point off the contour is y = p(σ) + d n(σ), so dy = (1 + κd) T dσ + n dd: the foot
//! moves by dσ = Tᵀdy / (1 + κd) and d by dd = nᵀdy. Hence
//!
//! ∂d/∂y = nᵀ,  ∂n/∂y = g T Tᵀ,  ∂t/∂y = −g n Tᵀ,  g = κ / (1 + κd),
//!
//! and with φ' = ε / (|d| + ε)² and ψ' = −μ sgn(d) e^{−μ|d|}
//!
//! ∂v/∂y = −k0 (φ' n nᵀ + φ g t tᵀ) + c0 (ψ' t nᵀ − ψ g n tᵀ).
//!
//! (For the circle, κ = 1/r0 and g = 1/‖y − yc‖: ∂n/∂y is the familiar (I − n nᵀ)/ρ.)
//! These hold wherever the foot is unique, which is everywhere but on the contour's
//! medial axis (points equally near two parts of it, such as an ellipse's centre, at
//! least the smallest radius of curvature deep inside); there d and the field have a
//! ridge, as the circle's field has at its centre. 1 + κd > 0 at every true foot: it
//! vanishes only at a centre of curvature, where g is held at κ/[`FOCAL_FLOOR`].
//! ψ(d) has a kink at d = 0, as the circle's e^{−μ|f|} has; there ψ' is taken as 0, the
//! mean of its two sides.
//!
//! # The closest point
//!
//! Every call in the real-time loop finds the foot without allocating: the nearest of
//! the table's samples (traced at construction) seeds a Newton iteration on the curve
//! parameter for a root of (p(s) − y)·p'(s), safeguarded by bisection inside the
//! bracket between the neighbouring samples, so that it converges whatever y is and
//! never leaves the bracket. The table is searched in blocks of [`BLOCK`] samples, each
//! with a bounding circle: a block none of whose samples can be within a chord of the
//! nearest one is skipped whole, so a call looks at a few dozen samples, not thousands.
//! Where a second local minimum of the sampled distance is within half a chord of the
//! best (near the medial axis two parts of the contour are almost equally near, and
//! the nearest sample may lie on the farther one), both are refined and the nearer
//! taken; farther ones cannot be nearer once refined, a sample lying within half a
//! chord of its part's foot.
//!
//! # From the previous foot
//!
//! In the loop the tip moves a fraction of a millimetre a period, so the sample
//! nearest the previous cycle's foot ([`FootHint`]) is within a chord or two of
//! this cycle's nearest. [`Traced::foot_from`] takes its distance δ as the bound:
//! the nearest sample is no farther than δ, and a second minimum that counts no
//! farther than δ + ½ chord, so every block whose bounding circle is farther than
//! δ + one chord (half a chord of margin for the rounding of the bounds) is
//! skipped, compared squared (no square root per block). That skips the full
//! search's first pass over the blocks (the bound from their circles) and scans
//! fewer blocks, and it finds the same two minima in the same order, hence
//! refines the same samples to the same foot, bit for bit: a hint only narrows
//! where to look, never what is found, and a wrong or stale one costs only time.

use arm::range::{above, within};
use arm::{Mat2, Vec2};

/// A point of a curve and its first two derivatives in the curve's parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet {
    /// p(s), m.
    pub p: Vec2,
    /// p'(s).
    pub d1: Vec2,
    /// p''(s).
    pub d2: Vec2,
}

/// A closed, regular C² curve in the direction of travel: p(s + period) = p(s),
/// p'(s) ≠ 0. `jet` takes any finite s (it wraps) and allocates nothing.
pub trait Curve {
    /// The parameter's period.
    fn period(&self) -> f64;
    /// p, p', p'' at s.
    fn jet(&self, s: f64) -> Jet;
}

/// The foot of a tip position on the contour: its closest point and the contour's
/// local frame there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Foot {
    /// The curve parameter of the foot.
    pub s: f64,
    /// The foot, m.
    pub p: Vec2,
    /// Unit tangent in the direction of travel.
    pub t: Vec2,
    /// Outward unit normal.
    pub n: Vec2,
    /// Curvature, 1/m: positive where the contour bends towards its inside.
    pub kappa: f64,
    /// Signed distance from the contour, m: positive outside.
    pub d: f64,
}

/// 1 + κd at most this small in g = κ/(1 + κd): only within 0.1 % of the radius of
/// curvature from a centre of curvature, a point of the medial axis, where the
/// distance itself has a ridge.
pub const FOCAL_FLOOR: f64 = 1e-3;

/// Newton–bisection steps at most per candidate: bisection alone halves the bracket
/// of two table intervals 60 times, to below a double's resolution of the parameter.
const MAX_STEPS: usize = 60;

/// Samples per block of the coarse search: 16 makes a table of 2048 samples 128
/// blocks, and the samples looked at about as many as the blocks.
pub const BLOCK: usize = 16;

/// Where the last foot search of a caller ended: the table sample nearest its
/// foot, to bound the next one ([`Traced::foot_from`]). The default has none (the
/// next search is the full one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FootHint {
    sample: Option<u32>,
}

/// The two smallest local minima of the sampled distance (squared distance,
/// sample), in the order of the samples.
type Minima = ((f64, usize), (f64, usize));

/// A curve traced into a dense table of samples at construction.
#[derive(Clone)]
pub struct Traced<C> {
    /// The curve itself.
    pub curve: C,
    /// Sample parameters, uniform over one period.
    s: Vec<f64>,
    /// Sample points.
    p: Vec<Vec2>,
    /// Each block's bounding circle (centre, radius, m) over its samples and the
    /// first of the next block's.
    blocks: Vec<(Vec2, f64)>,
    /// The longest chord between neighbouring samples, m.
    chord_max: f64,
    /// Chord length from the first sample to each, m (one more than the samples: the
    /// last is the whole length).
    arc: Vec<f64>,
    /// +1 counter-clockwise, −1 clockwise, 0 for no curve (a degenerate or non-finite
    /// one, which its problems refuse).
    orientation: f64,
    /// Enclosed area, m² (positive).
    area: f64,
}

impl<C: Curve> Traced<C> {
    /// `curve` traced at `samples` points, uniform in its parameter.
    pub fn new(curve: C, samples: usize) -> Self {
        let period = curve.period();
        let n = samples.max(8);
        let ok = period.is_finite() && period > 0.0;
        let s: Vec<f64> = if ok { (0..n).map(|k| k as f64 * period / n as f64).collect() } else { Vec::new() };
        let p: Vec<Vec2> = s.iter().map(|&s| curve.jet(s).p).collect();
        let mut arc = Vec::with_capacity(p.len() + 1);
        let mut twice_area = 0.0;
        let mut length = 0.0;
        for k in 0..p.len() {
            arc.push(length);
            let (a, b) = (p[k], p[(k + 1) % p.len()]);
            length += (b - a).norm();
            twice_area += a.x * b.y - b.x * a.y;
        }
        arc.push(length);
        let finite = p.iter().all(|q| q.x.is_finite() && q.y.is_finite()) && twice_area.is_finite();
        let orientation = if finite && twice_area != 0.0 && length > 0.0 { twice_area.signum() } else { 0.0 };
        let blocks = (0..p.len().div_ceil(BLOCK))
            .map(|b| {
                let members: Vec<Vec2> = (b * BLOCK..=((b + 1) * BLOCK).min(p.len())).map(|k| p[k % p.len()]).collect();
                let centre = members.iter().sum::<Vec2>() / members.len() as f64;
                (centre, members.iter().map(|q| (q - centre).norm()).fold(0.0, f64::max))
            })
            .collect();
        let chord_max = (0..p.len()).map(|k| (p[(k + 1) % p.len()] - p[k]).norm()).fold(0.0, f64::max);
        Traced { curve, s, p, blocks, chord_max, arc, orientation, area: 0.5 * twice_area.abs() }
    }

    /// Whether the table traced a curve at all (finite, enclosing an area).
    pub fn is_curve(&self) -> bool {
        self.orientation != 0.0
    }

    /// +1 when the contour is travelled counter-clockwise, −1 clockwise.
    pub fn orientation(&self) -> f64 {
        self.orientation
    }

    /// The contour's length, m (of the table's chords: short by κ²h³/24 per chord h).
    pub fn length(&self) -> f64 {
        self.arc.last().copied().unwrap_or(0.0)
    }

    /// The enclosed area, m² (of the table's polygon).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// 2·area/length: the radius of a circle, about the half-width of a slender
    /// contour; the size the field's ε is measured against.
    pub fn half_width(&self) -> f64 {
        2.0 * self.area / self.length()
    }

    /// The curve's frame at parameter s, at signed distance `d` along the normal.
    fn frame(&self, s: f64, jet: &Jet, y: &Vec2) -> Foot {
        let speed = jet.d1.norm();
        let t = jet.d1 / speed;
        let left = Vec2::new(-t.y, t.x);
        let n = -self.orientation * left;
        let kappa = self.orientation * (jet.d1.x * jet.d2.y - jet.d1.y * jet.d2.x) / (speed * speed * speed);
        Foot { s, p: jet.p, t, n, kappa, d: (y - jet.p).dot(&n) }
    }

    /// The foot of y on the contour; `None` when y is not finite or there is no curve.
    /// The full search (see the module's doc).
    #[inline]
    pub fn foot(&self, y: &Vec2) -> Option<Foot> {
        if !(y.x.is_finite() && y.y.is_finite() && self.is_curve()) {
            return None;
        }
        let (best, second) = self.full_minima(y);
        self.foot_of(y, best, second)
    }

    /// The foot of y, as [`Traced::foot`] finds it to the bit, searched from where
    /// `hint` says the last search ended (see the module's doc); `hint` is left at
    /// this search's nearest sample. A hint from another position, however far,
    /// or from another contour's table, gives the same foot, only later.
    #[inline]
    pub fn foot_from(&self, y: &Vec2, hint: &mut FootHint) -> Option<Foot> {
        if !(y.x.is_finite() && y.y.is_finite() && self.is_curve()) {
            return None;
        }
        let n = self.p.len();
        let (best, second) = match hint.sample.map(|k| k as usize).filter(|&k| k < n) {
            Some(k) => {
                // The hint's sample is no nearer than the nearest: every sample that
                // can count is within its distance and half a chord.
                let bound = (self.p[k] - y).norm() + self.chord_max;
                self.minima(y, |c, r| (y - c).norm_squared() > (bound + r) * (bound + r))
            }
            None => self.full_minima(y),
        };
        if best.1 != usize::MAX {
            hint.sample = u32::try_from(best.1).ok();
        }
        self.foot_of(y, best, second)
    }

    /// The full search's minima: every block that may hold a sample within a
    /// chord of the nearest one's distance bound (the blocks' own circles).
    #[inline]
    fn full_minima(&self, y: &Vec2) -> Minima {
        // No sample is farther than this from y in the block that holds the nearest,
        // so a block whose every sample is farther by a chord more cannot hold it, nor
        // a contender.
        let near = self.blocks.iter().map(|(c, r)| (y - c).norm() + r).fold(f64::INFINITY, f64::min);
        let reach = near + self.chord_max;
        self.minima(y, |c, r| (y - c).norm() - r > reach)
    }

    /// The two smallest local minima of the sampled distance over the blocks
    /// `skip` (centre, radius) does not rule out, in the order of the samples.
    #[inline(always)]
    fn minima(&self, y: &Vec2, skip: impl Fn(&Vec2, f64) -> bool) -> Minima {
        let n = self.p.len();
        let dist = |k: usize| (self.p[k % n] - y).norm_squared();
        // The two smallest local minima of the sampled distance (NaN is never one).
        let (mut best, mut second) = ((f64::INFINITY, usize::MAX), (f64::INFINITY, usize::MAX));
        for (b, (c, r)) in self.blocks.iter().enumerate() {
            if skip(c, *r) {
                continue;
            }
            let (start, end) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
            let (mut prev, mut cur) = (dist(start + n - 1), dist(start));
            for k in start..end {
                let next = dist(k + 1);
                if cur <= prev && cur <= next {
                    if cur < best.0 {
                        second = best;
                        best = (cur, k);
                    } else if cur < second.0 {
                        second = (cur, k);
                    }
                }
                (prev, cur) = (cur, next);
            }
        }
        (best, second)
    }

    /// The foot from the two minima: the best refined, and the second too when it
    /// may be the nearer once refined.
    #[inline]
    fn foot_of(&self, y: &Vec2, best: (f64, usize), second: (f64, usize)) -> Option<Foot> {
        if best.1 == usize::MAX {
            return None;
        }
        let mut foot = self.refine(y, best.1);
        // A sample lies within half a chord of its part's foot: a second minimum
        // sampled farther than the best by more cannot be the nearer once refined.
        if second.1 != usize::MAX && second.0.sqrt() <= best.0.sqrt() + 0.5 * self.chord_max {
            let other = self.refine(y, second.1);
            if (other.p - y).norm_squared() < (foot.p - y).norm_squared() {
                foot = other;
            }
        }
        Some(foot)
    }

    /// The local minimum of ‖p(s) − y‖ between the samples around sample k. The
    /// bracket moves towards the sign change of g = (p − y)·p' from − to + (a minimum;
    /// a maximum repels it), or to the bracket's end that is lower. The result is not
    /// compared with the sample's own distance: within a few table steps of the foot
    /// the two differ by less than the rounding of the distance itself.
    fn refine(&self, y: &Vec2, k: usize) -> Foot {
        let n = self.p.len();
        let period = self.curve.period();
        let s0 = self.s[k];
        let before = if k == 0 { s0 + period - self.s[n - 1] } else { s0 - self.s[k - 1] };
        let after = if k + 1 == n { period - s0 } else { self.s[k + 1] - s0 };
        let (mut lo, mut hi) = (s0 - before, s0 + after);
        let mut s = s0;
        let mut jet = self.curve.jet(s);
        for _ in 0..MAX_STEPS {
            // g = ½ d‖p − y‖²/ds, h = dg/ds.
            let r = jet.p - y;
            let g = r.dot(&jet.d1);
            let h = jet.d1.norm_squared() + r.dot(&jet.d2);
            if g > 0.0 {
                hi = s;
            } else if g < 0.0 {
                lo = s;
            } else {
                break;
            }
            let newton = s - g / h;
            // Newton where it stays in the bracket (its ends included: near the root
            // the step may round onto one), else bisection.
            let next = if h > 0.0 && newton >= lo && newton <= hi { newton } else { 0.5 * (lo + hi) };
            // Converged to a few ulps of the parameter (the foot to under 1e-15 of the
            // contour's size), or bracketed as tightly.
            if (next - s).abs() <= 1e-15 * period || hi - lo <= f64::EPSILON * (s.abs() + period) {
                break;
            }
            s = next;
            jet = self.curve.jet(s);
        }
        self.frame(s.rem_euclid(period), &jet, y)
    }

    /// The contour as a closed polyline of `n` segments (first point repeated last),
    /// evenly spaced in length, every point on the curve.
    pub fn polyline(&self, n: usize) -> Vec<Vec2> {
        let n = n.max(3);
        if !self.is_curve() {
            return vec![Vec2::zeros(); n + 1];
        }
        let period = self.curve.period();
        let (len, m) = (self.length(), self.p.len());
        let mut out = Vec::with_capacity(n + 1);
        let mut k = 0;
        for j in 0..n {
            let a = j as f64 / n as f64 * len;
            while k + 1 < m && self.arc[k + 1] <= a {
                k += 1;
            }
            let chord = self.arc[k + 1] - self.arc[k];
            let frac = if chord > 0.0 { (a - self.arc[k]) / chord } else { 0.0 };
            out.push(self.curve.jet(self.s[k] + frac * period / m as f64).p);
        }
        out.push(out[0]);
        out
    }

    /// The largest curvature on the contour, 1/m, and where (over the table).
    pub fn curvature_max(&self) -> (f64, Vec2) {
        let mut worst = (0.0, self.p.first().copied().unwrap_or_else(Vec2::zeros));
        for &s in &self.s {
            let jet = self.curve.jet(s);
            let speed = jet.d1.norm();
            let k = (jet.d1.x * jet.d2.y - jet.d1.y * jet.d2.x).abs() / (speed * speed * speed);
            if k > worst.0 || !k.is_finite() {
                worst = (k, jet.p);
            }
        }
        worst
    }

    /// Where the contour crosses or touches itself, if it does: a point where two
    /// chords of the table that are not neighbours meet.
    pub fn self_crossing(&self) -> Option<Vec2> {
        let n = self.p.len();
        let seg = |k: usize| (self.p[k], self.p[(k + 1) % n]);
        for i in 0..n {
            let (a, b) = seg(i);
            let (lo, hi) = (a.inf(&b), a.sup(&b));
            for j in i + 2..n {
                if i == 0 && j == n - 1 {
                    continue;
                }
                let (c, d) = seg(j);
                if c.inf(&d).x > hi.x || c.inf(&d).y > hi.y || c.sup(&d).x < lo.x || c.sup(&d).y < lo.y {
                    continue;
                }
                if let Some(x) = crossing(a, b, c, d) {
                    return Some(x);
                }
            }
        }
        None
    }
}

/// Where segments ab and cd meet, if they do.
fn crossing(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> Option<Vec2> {
    let cross = |u: Vec2, v: Vec2| u.x * v.y - u.y * v.x;
    let (r, q) = (b - a, d - c);
    let den = cross(r, q);
    if den == 0.0 {
        // Parallel: they meet only if collinear and overlapping.
        if cross(c - a, r) != 0.0 {
            return None;
        }
        let rr = r.norm_squared();
        let (t0, t1) = ((c - a).dot(&r) / rr, (d - a).dot(&r) / rr);
        return (t0.min(t1) <= 1.0 && t0.max(t1) >= 0.0).then_some(c);
    }
    let t = cross(c - a, q) / den;
    let u = cross(c - a, r) / den;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then(|| a + t * r)
}

/// The field's constants on a signed-distance contour (see the module's doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceField {
    /// Speed along the contour c0, m/s.
    pub c0: f64,
    /// Approach speed far from the contour k0, m/s.
    pub k0: f64,
    /// Decay of the tangential part μ, 1/m.
    pub mu: f64,
    /// Distance ε at which the approach speed is k0/2, m.
    pub eps: f64,
}

/// c0 and k0, m/s: as the circle's (`circle.rs`): from 1 mm/s, below which friction's
/// stick-slip is all there is, to 5 m/s, beyond the fastest direct-drive arms.
const TIP_SPEED: (f64, f64) = (1e-3, 5.0);

/// The tangential part must not halve within this distance of the contour, m: the
/// paper's loops err by up to 2.4 mm, so a narrower band would stop the tip whenever
/// it is off the contour (as the circle's).
const TANGENTIAL_BAND_MIN: f64 = 1e-3;

impl DistanceField {
    /// v(y) at y's foot.
    #[inline]
    pub fn velocity(&self, f: &Foot) -> Vec2 {
        let phi = f.d / (f.d.abs() + self.eps);
        let psi = (-self.mu * f.d.abs()).exp();
        -self.k0 * phi * f.n + self.c0 * psi * f.t
    }

    /// ∂v/∂y at y's foot.
    #[inline]
    pub fn jacobian(&self, f: &Foot) -> Mat2 {
        let a = f.d.abs() + self.eps;
        let (phi, dphi) = (f.d / a, self.eps / (a * a));
        let psi = (-self.mu * f.d.abs()).exp();
        let sign = if f.d > 0.0 {
            1.0
        } else if f.d < 0.0 {
            -1.0
        } else {
            0.0
        };
        let dpsi = -self.mu * sign * psi;
        let g = f.kappa / (1.0 + f.kappa * f.d).max(FOCAL_FLOOR);
        let (n, t) = (f.n, f.t);
        -self.k0 * (dphi * n * n.transpose() + phi * g * t * t.transpose())
            + self.c0 * (dpsi * t * n.transpose() - psi * g * n * t.transpose())
    }

    /// Every constant out of range, as (field, why); `half_width` is the contour's
    /// ([`Traced::half_width`]), when its shape is sane.
    pub fn problems(&self, half_width: Option<f64>) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let mut bad = |field, problem: Option<String>| out.extend(problem.map(|why| (field, why)));
        let (lo, hi) = TIP_SPEED;
        let speed = "a tip speed: from 1 mm/s, below which friction's stick-slip is all there is, to the 5 m/s of \
                     the fastest direct-drive arms";
        bad("c0", within(self.c0, lo, hi, "m/s", speed));
        bad("k0", within(self.k0, lo, hi, "m/s", speed));
        let why = "the tangential speed c0·e^(−μ|d|) must not halve within 1 mm of the contour: μ ≤ ln 2 / 1 mm";
        bad("mu", within(self.mu, 0.0, std::f64::consts::LN_2 / TANGENTIAL_BAND_MIN, "1/m", why));
        // Without a sane shape, the most generous bound: the largest contour's.
        let width = half_width.unwrap_or(3.0);
        let why = "positive, and at most the contour's half-width 2·area/length: the approach speed \
                   k0·|d|/(|d| + ε) reaches k0/2 at d = ε, which must be near the contour, not across it";
        bad("eps", above(self.eps, 0.0, width, "m", why));
        out
    }
}

/// A centre or point coordinate, m: twice the longest link (3 m) is the farthest any
/// two-link arm of the allowed lengths reaches (as the circle's centre).
pub const COORDINATE_MAX: f64 = 6.0;

/// A semi-axis, m: from 1 mm, the size of the loop's own contouring errors, to 3 m,
/// across which no two-link arm reaches (as the circle's radius).
pub const SEMI_AXIS: (f64, f64) = (1e-3, 3.0);

/// A rotation, degrees: one turn either way.
pub const ROTATION_MAX_DEG: f64 = 360.0;

/// Problems of a centre, semi-axes and rotation (the ellipse's and the superellipse's).
pub fn frame_problems(center: [f64; 2], semi_axes: [f64; 2], rotation_deg: f64) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let mut bad = |field, problem: Option<String>| out.extend(problem.map(|why| (field, why)));
    for (i, field) in ["center[0]", "center[1]"].into_iter().enumerate() {
        bad(field, within(center[i], -COORDINATE_MAX, COORDINATE_MAX, "m", "no two-link arm reaches further"));
    }
    let why = "from the size of the loop's errors to an arm's reach";
    for (i, field) in ["semi_axes[0]", "semi_axes[1]"].into_iter().enumerate() {
        bad(field, within(semi_axes[i], SEMI_AXIS.0, SEMI_AXIS.1, "m", why));
    }
    bad("rotation_deg", within(rotation_deg, -ROTATION_MAX_DEG, ROTATION_MAX_DEG, "°", "one turn either way"));
    out
}

/// The rotation by `deg` degrees.
pub fn rotation(deg: f64) -> Mat2 {
    let (s, c) = deg.to_radians().sin_cos();
    Mat2::new(c, -s, s, c)
}

/// Whether every coordinate, semi-axis and rotation is in range (the shape can be
/// traced and measured).
pub fn frame_is_sane(center: [f64; 2], semi_axes: [f64; 2], rotation_deg: f64) -> bool {
    frame_problems(center, semi_axes, rotation_deg).is_empty()
}
