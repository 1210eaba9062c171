//! The report's picture of the arm's 3D scene: the log's last `/scene`, placed
//! with the `/tf` of its cycle, seen from above (the arm's plane, x–y of `base`).
//!
//! It draws the messages, not the model: every primitive goes where Foxglove's 3D
//! panel puts it, by composing the logged transforms from `base` to the entity's
//! frame and then the primitive's own pose. So the picture is a check of the
//! channel too: a wrong transform or a misplaced primitive shows here as it would
//! in the viewer. Sizes, lengths and colors are the logged ones.

use super::figures::{err, register_font};
use crate::log::SceneSnapshot;
use live::arm_view::BASE;
use live::foxglove::{line_type, Color as FxColor, FrameTransforms, Pose, Quaternion, SceneEntity, Vector3};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The picture's size in pixels: two square views side by side (equal axis
/// scales in each) under the title.
pub const SIZE: (u32, u32) = (1500, 790);

/// A rigid motion in 3D: `p ↦ rotation · p + translation`. The arm's own frames
/// rotate about z only, but the composition is the general one, so that the
/// picture shows what the messages say even when they say something else.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Unit quaternion (x, y, z, w).
    pub rotation: [f64; 4],
    /// m.
    pub translation: [f64; 3],
}

impl Rigid {
    /// No motion.
    pub const IDENTITY: Rigid = Rigid { rotation: [0.0, 0.0, 0.0, 1.0], translation: [0.0; 3] };

    /// From a logged translation and rotation; Err when the rotation is not one
    /// (zero or not finite): normalising it would make up a direction.
    pub fn new(translation: &Vector3, rotation: &Quaternion) -> Result<Rigid, String> {
        let q = [rotation.x, rotation.y, rotation.z, rotation.w];
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        let t = [translation.x, translation.y, translation.z];
        if !(n.is_finite() && n > 1e-9 && t.iter().all(|c| c.is_finite())) {
            return Err(format!("not a rigid motion: translation {t:?}, rotation {q:?}"));
        }
        Ok(Rigid { rotation: q.map(|c| c / n), translation: t })
    }

    /// From a pose (a primitive's place in its entity's frame).
    pub fn of_pose(p: &Pose) -> Result<Rigid, String> {
        Rigid::new(&p.position, &p.orientation)
    }

    /// `self ∘ inner`: first `inner`, then `self` (a child's pose in its parent's,
    /// composed with the parent's pose in the root).
    pub fn then(&self, inner: &Rigid) -> Rigid {
        let [ax, ay, az, aw] = self.rotation;
        let [bx, by, bz, bw] = inner.rotation;
        let rotation = [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ];
        let r = self.rotate(inner.translation);
        let t = self.translation;
        Rigid { rotation, translation: [t[0] + r[0], t[1] + r[1], t[2] + r[2]] }
    }

    /// The rotation applied to `v`.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = self.rotation;
        // v + 2w (u × v) + 2 u × (u × v), u the vector part.
        let c = [y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0]];
        let cc = [y * c[2] - z * c[1], z * c[0] - x * c[2], x * c[1] - y * c[0]];
        [v[0] + 2.0 * (w * c[0] + cc[0]), v[1] + 2.0 * (w * c[1] + cc[1]), v[2] + 2.0 * (w * c[2] + cc[2])]
    }

    /// The motion applied to point `p`.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotate(p);
        [r[0] + self.translation[0], r[1] + self.translation[1], r[2] + self.translation[2]]
    }
}

/// Where `frame` is in `base`: the logged transforms composed from `base` down.
/// Err when the frame does not hang from `base` (no transform names it as a
/// child, or the chain loops), as the 3D panel would not draw it either.
pub fn frame_pose(tf: &FrameTransforms, frame: &str) -> Result<Rigid, String> {
    // The newest transform of each child wins, as in a viewer's buffer.
    let mut parent_of: BTreeMap<&str, &live::foxglove::FrameTransform> = BTreeMap::new();
    for t in &tf.transforms {
        match parent_of.get(t.child_frame_id.as_str()) {
            Some(old) if old.timestamp.nanos() > t.timestamp.nanos() => {}
            _ => {
                parent_of.insert(t.child_frame_id.as_str(), t);
            }
        }
    }
    let mut pose = Rigid::IDENTITY;
    let mut at = frame;
    for _ in 0..=parent_of.len() {
        if at == BASE {
            return Ok(pose);
        }
        let t = parent_of.get(at).ok_or_else(|| format!("frame `{at}` has no transform to `{BASE}` in /tf"))?;
        let step =
            Rigid::new(&t.translation, &t.rotation).map_err(|e| format!("/tf {} → {}: {e}", t.parent_frame_id, at))?;
        pose = step.then(&pose);
        at = t.parent_frame_id.as_str();
    }
    Err(format!("frame `{frame}`: the /tf chain loops before it reaches `{BASE}`"))
}

/// A logged color for plotters.
fn rgba(c: &FxColor) -> RGBAColor {
    let byte = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    let a = if c.a.is_finite() { c.a.clamp(0.0, 1.0) } else { 1.0 };
    RGBColor(byte(c.r), byte(c.g), byte(c.b)).mix(a)
}

/// A line primitive in `base`, projected: one or more polylines.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedLine {
    /// Polylines in the plane, m (a loop's first point repeated at its end).
    pub paths: Vec<Vec<[f64; 2]>>,
    /// Width: m, or pixels when `pixels`.
    pub thickness: f64,
    /// `thickness` is in pixels (the primitive's `scale_invariant`).
    pub pixels: bool,
    /// The line's color.
    pub color: FxColor,
}

/// A cylinder in `base`, projected: its axis's two ends and its diameters there.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedCylinder {
    /// The bottom (−z) and top (+z) centres in the plane, m.
    pub ends: [[f64; 2]; 2],
    /// Diameters at the bottom and the top, m.
    pub diameters: [f64; 2],
    /// Color.
    pub color: FxColor,
}

/// A sphere (ellipsoid) in `base`, projected: its outline in the plane.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedSphere {
    /// Centre, m.
    pub center: [f64; 2],
    /// The equator (the pose's x–y ellipse), m.
    pub outline: Vec<[f64; 2]>,
    /// Color.
    pub color: FxColor,
}

/// An arrow in `base`, projected.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedArrow {
    /// Tail, m.
    pub tail: [f64; 2],
    /// Where the shaft meets the head, m.
    pub neck: [f64; 2],
    /// The head's point, m.
    pub tip: [f64; 2],
    /// Shaft and head diameters, m.
    pub diameters: [f64; 2],
    /// Color.
    pub color: FxColor,
}

/// One entity's primitives, in `base`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlacedEntity {
    /// The entity's id.
    pub id: String,
    /// Lines.
    pub lines: Vec<PlacedLine>,
    /// Cylinders.
    pub cylinders: Vec<PlacedCylinder>,
    /// Spheres.
    pub spheres: Vec<PlacedSphere>,
    /// Arrows.
    pub arrows: Vec<PlacedArrow>,
}

/// A scene placed in `base`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlacedScene {
    /// The entities that could be placed, in the scene's order.
    pub entities: Vec<PlacedEntity>,
    /// The scene's time: its newest entity's timestamp, s.
    pub t: f64,
    /// The newest transform's time, s (the scene's own cycle's, in a log that
    /// writes `/tf` with every `/scene`).
    pub tf_t: Option<f64>,
    /// What could not be placed, and why (the rest is drawn).
    pub problems: Vec<String>,
}

fn plane(p: [f64; 3]) -> [f64; 2] {
    [p[0], p[1]]
}

fn finite(p: &[f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

/// A size the picture can use: finite and not negative, else nothing.
fn size(v: f64) -> f64 {
    if v.is_finite() {
        v.max(0.0)
    } else {
        0.0
    }
}

/// Place one entity's primitives: the frame's pose in `base` composed with each
/// primitive's pose.
fn place_entity(tf: &FrameTransforms, e: &SceneEntity) -> Result<PlacedEntity, String> {
    // Frame-locked or not, the entity is drawn at its frame's pose of this cycle:
    // the transforms are those of the scene's own cycle.
    let frame = frame_pose(tf, &e.frame_id)?;
    let at = |pose: &Pose| Rigid::of_pose(pose).map(|p| frame.then(&p));
    let mut out = PlacedEntity { id: e.id.clone(), ..Default::default() };
    for l in &e.lines {
        let m = at(&l.pose)?;
        let pts: Vec<[f64; 2]> = if l.indices.is_empty() {
            l.points.iter().map(|p| plane(m.apply([p.x, p.y, p.z]))).collect()
        } else {
            l.indices
                .iter()
                .filter_map(|&i| l.points.get(i as usize))
                .map(|p| plane(m.apply([p.x, p.y, p.z])))
                .collect()
        };
        let paths = match l.kind {
            line_type::LINE_LIST => pts.chunks_exact(2).map(|s| s.to_vec()).collect(),
            line_type::LINE_LOOP if pts.len() > 2 => vec![pts.iter().chain(pts.first()).copied().collect()],
            _ => vec![pts],
        };
        let color = l.colors.first().copied().filter(|_| l.colors.len() == l.points.len()).unwrap_or(l.color);
        out.lines.push(PlacedLine { paths, thickness: size(l.thickness), pixels: l.scale_invariant, color });
    }
    for c in &e.cylinders {
        let m = at(&c.pose)?;
        let half = size(c.size.z) / 2.0;
        let d = size(c.size.x).max(size(c.size.y));
        out.cylinders.push(PlacedCylinder {
            ends: [plane(m.apply([0.0, 0.0, -half])), plane(m.apply([0.0, 0.0, half]))],
            diameters: [d * size(c.bottom_scale), d * size(c.top_scale)],
            color: c.color,
        });
    }
    for s in &e.spheres {
        let m = at(&s.pose)?;
        let (a, b) = (size(s.size.x) / 2.0, size(s.size.y) / 2.0);
        let outline = (0..48)
            .map(|k| {
                let th = k as f64 / 48.0 * std::f64::consts::TAU;
                plane(m.apply([a * th.cos(), b * th.sin(), 0.0]))
            })
            .collect();
        out.spheres.push(PlacedSphere { center: plane(m.apply([0.0; 3])), outline, color: s.color });
    }
    for a in &e.arrows {
        let m = at(&a.pose)?;
        let shaft = size(a.shaft_length);
        out.arrows.push(PlacedArrow {
            tail: plane(m.apply([0.0; 3])),
            neck: plane(m.apply([shaft, 0.0, 0.0])),
            tip: plane(m.apply([shaft + size(a.head_length), 0.0, 0.0])),
            diameters: [size(a.shaft_diameter), size(a.head_diameter)],
            color: a.color,
        });
    }
    Ok(out)
}

/// Place every entity of `snap` in `base`. An entity whose frame or pose does not
/// resolve is left out and named in [`PlacedScene::problems`].
pub fn place(snap: &SceneSnapshot) -> PlacedScene {
    let mut out = PlacedScene::default();
    let newest = |ns: Option<u64>| ns.map(|n| n as f64 * 1e-9);
    out.t = newest(snap.scene.entities.iter().map(|e| e.timestamp.nanos()).max()).unwrap_or(0.0);
    out.tf_t = newest(snap.transforms.transforms.iter().map(|t| t.timestamp.nanos()).max());
    for e in &snap.scene.entities {
        match place_entity(&snap.transforms, e) {
            Ok(p) => out.entities.push(p),
            Err(why) => out.problems.push(format!("/scene entity `{}` not drawn: {why}", e.id)),
        }
    }
    out
}

/// The legend's words for the arm view's entities ([`gateway_core::view`]); another
/// entity is listed by its id.
fn describe(id: &str) -> String {
    match id {
        "link1" | "link2" => "links (cylinders) and joints (spheres)".into(),
        "contour" => "desired contour".into(),
        "trail" => "the tip's trail".into(),
        "field" => "velocity field v(y) near the tip".into(),
        other => other.into(),
    }
}

/// Every point the picture must hold, with the room each needs around it, m.
fn extent(s: &PlacedScene) -> Vec<([f64; 2], f64)> {
    let mut pts = Vec::new();
    for e in &s.entities {
        for l in &e.lines {
            let r = if l.pixels { 0.0 } else { l.thickness / 2.0 };
            pts.extend(l.paths.iter().flatten().map(|p| (*p, r)));
        }
        for c in &e.cylinders {
            pts.extend([(c.ends[0], c.diameters[0] / 2.0), (c.ends[1], c.diameters[1] / 2.0)]);
        }
        for sp in &e.spheres {
            pts.extend(sp.outline.iter().map(|p| (*p, 0.0)));
        }
        pts.extend(arrow_extent(e));
    }
    pts.retain(|(p, r)| finite(p) && r.is_finite());
    pts
}

/// The arrows' points, with the room their heads need.
fn arrow_extent(e: &PlacedEntity) -> impl Iterator<Item = ([f64; 2], f64)> + '_ {
    e.arrows.iter().flat_map(|a| [(a.tail, a.diameters[0] / 2.0), (a.tip, 0.0), (a.neck, a.diameters[1] / 2.0)])
}

/// The farthest a point may be from `base` and still size the window, m: an
/// arm's scene is metres across, and a point a damaged or crafted log puts
/// light-years away would leave nothing else visible (and axes that cannot be
/// laid out). Such points are still drawn where they fall in the window.
const REACH: f64 = 1e3;

/// Margin and label areas of a view, pixels.
const MARGIN: f64 = 10.0;
const X_LABELS: f64 = 40.0;
const Y_LABELS: f64 = 60.0;

/// A window on the plane: centre and half its width and height, m.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    mid: [f64; 2],
    half_x: f64,
    half_y: f64,
}

impl Window {
    /// The square around `pts` (each with its room), `margin` of the side added.
    fn around(pts: impl IntoIterator<Item = ([f64; 2], f64)>, margin: f64) -> Option<Window> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let near = |p: &[f64; 2], r: f64| p[0].abs() <= REACH && p[1].abs() <= REACH && (0.0..=REACH).contains(&r);
        for (p, r) in pts.into_iter().filter(|(p, r)| near(p, *r)) {
            for i in 0..2 {
                lo[i] = lo[i].min(p[i] - r);
                hi[i] = hi[i].max(p[i] + r);
            }
        }
        if !(lo[0].is_finite() && lo[1].is_finite() && hi[0].is_finite() && hi[1].is_finite()) {
            return None;
        }
        let half = ((hi[0] - lo[0]).max(hi[1] - lo[1]) / 2.0 * (1.0 + 2.0 * margin)).max(1e-3);
        Some(Window { mid: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0], half_x: half, half_y: half })
    }

    fn lo(&self) -> [f64; 2] {
        [self.mid[0] - self.half_x, self.mid[1] - self.half_y]
    }

    fn hi(&self) -> [f64; 2] {
        [self.mid[0] + self.half_x, self.mid[1] + self.half_y]
    }
}

/// `poly` clipped to the window (Sutherland–Hodgman): plotters would pull the
/// points outside onto the border and so draw a shape that is not there.
fn clip_polygon(poly: Vec<(f64, f64)>, w: &Window) -> Vec<(f64, f64)> {
    let (lo, hi) = (w.lo(), w.hi());
    let mut out = poly;
    // Each edge: axis, bound, keep the side below (false) or above (true).
    for (axis, bound, above) in [(0, lo[0], true), (0, hi[0], false), (1, lo[1], true), (1, hi[1], false)] {
        let inside = |p: &(f64, f64)| {
            let v = if axis == 0 { p.0 } else { p.1 };
            if above {
                v >= bound
            } else {
                v <= bound
            }
        };
        let cut = |a: &(f64, f64), b: &(f64, f64)| {
            let (va, vb) = if axis == 0 { (a.0, b.0) } else { (a.1, b.1) };
            let s = (bound - va) / (vb - va);
            (a.0 + s * (b.0 - a.0), a.1 + s * (b.1 - a.1))
        };
        let input = std::mem::take(&mut out);
        for (k, b) in input.iter().enumerate() {
            let a = &input[(k + input.len() - 1) % input.len()];
            match (inside(a), inside(b)) {
                (true, true) => out.push(*b),
                (true, false) => out.push(cut(a, b)),
                (false, true) => out.extend([cut(a, b), *b]),
                (false, false) => {}
            }
        }
    }
    out
}

/// `path` clipped to the window (Liang–Barsky per segment): the runs inside.
fn clip_path(path: &[[f64; 2]], w: &Window) -> Vec<Vec<(f64, f64)>> {
    let (lo, hi) = (w.lo(), w.hi());
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut open = false;
    for s in path.windows(2).filter(|s| finite(&s[0]) && finite(&s[1])) {
        let (a, b) = (s[0], s[1]);
        let d = [b[0] - a[0], b[1] - a[1]];
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let mut visible = true;
        for (p, q) in [(-d[0], a[0] - lo[0]), (d[0], hi[0] - a[0]), (-d[1], a[1] - lo[1]), (d[1], hi[1] - a[1])] {
            if p == 0.0 {
                visible &= q >= 0.0;
            } else if p < 0.0 {
                t0 = t0.max(q / p);
            } else {
                t1 = t1.min(q / p);
            }
        }
        if !visible || t0 > t1 {
            open = false;
            continue;
        }
        let at = |t: f64| (a[0] + t * d[0], a[1] + t * d[1]);
        if !open || t0 > 0.0 {
            runs.push(vec![at(t0)]);
        }
        if let Some(run) = runs.last_mut() {
            run.push(at(t1));
        }
        open = t1 >= 1.0;
    }
    runs
}

/// A band of width `w0` at `a` to `w1` at `b` (a cylinder's or a shaft's top
/// view); None when the ends coincide in the plane (seen end on).
fn band(a: [f64; 2], b: [f64; 2], w0: f64, w1: f64) -> Option<Vec<(f64, f64)>> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.hypot(dy);
    if !(n.is_finite() && n > 1e-12) {
        return None;
    }
    let (px, py) = (-dy / n, dx / n);
    let (h0, h1) = (w0 / 2.0, w1 / 2.0);
    Some(vec![
        (a[0] + px * h0, a[1] + py * h0),
        (b[0] + px * h1, b[1] + py * h1),
        (b[0] - px * h1, b[1] - py * h1),
        (a[0] - px * h0, a[1] - py * h0),
    ])
}

/// A circle of diameter `d` at `c`, as a polygon in metres.
fn disc(c: [f64; 2], d: f64) -> Vec<[f64; 2]> {
    (0..32)
        .map(|k| {
            let th = k as f64 / 32.0 * std::f64::consts::TAU;
            [c[0] + d / 2.0 * th.cos(), c[1] + d / 2.0 * th.sin()]
        })
        .collect()
}

fn pairs(p: &[[f64; 2]]) -> Vec<(f64, f64)> {
    p.iter().filter(|q| finite(q)).map(|q| (q[0], q[1])).collect()
}

/// One layer of the picture: solid shapes of one entity, in one color.
struct Solids {
    id: String,
    color: RGBAColor,
    shapes: Vec<Vec<(f64, f64)>>,
    /// Arrow shafts' centre lines with their diameters, m: drawn a pixel wide
    /// where the shaft is thinner than that, so that no arrow vanishes.
    spines: Vec<([f64; 2], [f64; 2], f64)>,
}

/// The solids in the order a flat arm seen from above stacks them (everything
/// is at z = 0, so the 3D panel's depth cannot order them): arrows, then links,
/// then joints.
fn solids(s: &PlacedScene) -> Vec<Solids> {
    let mut out = Vec::new();
    let first = |c: Option<&FxColor>| rgba(c.unwrap_or(&FxColor { r: 0.0, g: 0.0, b: 0.0, a: 1.0 }));
    for e in &s.entities {
        let mut shapes = Vec::new();
        let mut spines = Vec::new();
        for a in e.arrows.iter().filter(|a| finite(&a.tail) && finite(&a.neck) && finite(&a.tip)) {
            spines.push((a.tail, a.neck, a.diameters[0]));
            shapes.extend(band(a.tail, a.neck, a.diameters[0], a.diameters[0]));
            shapes.extend(band(a.neck, a.tip, a.diameters[1], 0.0));
        }
        if !shapes.is_empty() || !spines.is_empty() {
            let color = first(e.arrows.first().map(|a| &a.color));
            out.push(Solids { id: e.id.clone(), color, shapes, spines });
        }
    }
    for e in &s.entities {
        let shapes: Vec<Vec<(f64, f64)>> = e
            .cylinders
            .iter()
            .filter(|c| finite(&c.ends[0]) && finite(&c.ends[1]))
            .map(|c| {
                band(c.ends[0], c.ends[1], c.diameters[0], c.diameters[1])
                    .unwrap_or_else(|| pairs(&disc(c.ends[0], c.diameters[0].max(c.diameters[1]))))
            })
            .collect();
        if !shapes.is_empty() {
            let color = first(e.cylinders.first().map(|c| &c.color));
            out.push(Solids { id: e.id.clone(), color, shapes, spines: vec![] });
        }
    }
    for e in &s.entities {
        let shapes: Vec<Vec<(f64, f64)>> = e.spheres.iter().map(|sp| pairs(&sp.outline)).collect();
        if !shapes.is_empty() {
            let color = first(e.spheres.first().map(|sp| &sp.color));
            out.push(Solids { id: e.id.clone(), color, shapes, spines: vec![] });
        }
    }
    out
}

/// The corner of `w` with the fewest of `pts` under a legend-sized box (a third
/// of the side wide, a quarter high): where the legend hides least.
fn emptiest_corner(pts: &[([f64; 2], f64)], w: &Window) -> SeriesLabelPosition {
    let (lo, hi) = (w.lo(), w.hi());
    let (bw, bh) = (2.0 * w.half_x * 0.45, 2.0 * w.half_y * 0.25);
    let corners = [
        (SeriesLabelPosition::UpperRight, [hi[0] - bw, hi[1] - bh], [hi[0], hi[1]]),
        (SeriesLabelPosition::UpperLeft, [lo[0], hi[1] - bh], [lo[0] + bw, hi[1]]),
        (SeriesLabelPosition::LowerRight, [hi[0] - bw, lo[1]], [hi[0], lo[1] + bh]),
        (SeriesLabelPosition::LowerLeft, [lo[0], lo[1]], [lo[0] + bw, lo[1] + bh]),
    ];
    let under = |a: [f64; 2], b: [f64; 2]| {
        pts.iter().filter(|(p, r)| p[0] + r >= a[0] && p[0] - r <= b[0] && p[1] + r >= a[1] && p[1] - r <= b[1]).count()
    };
    corners
        .into_iter()
        .min_by_key(|(_, a, b)| under(*a, *b))
        .map(|(pos, _, _)| pos)
        .unwrap_or(SeriesLabelPosition::UpperRight)
}

/// Draw the placed scene on `area` as seen through window `w`, captioned
/// `caption`, with the legend when `legend`.
fn draw_view<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &PlacedScene,
    w: &Window,
    caption: &str,
    legend: bool,
) -> Result<(), String> {
    // The caption above, then a plotting area whose window has the area's own
    // aspect: one metre is as many pixels across as up.
    let area = area.titled(caption, ("sans-serif", 16)).map_err(err)?;
    let (aw, ah) = area.dim_in_pixel();
    let (pw, ph) = ((aw as f64 - 2.0 * MARGIN - Y_LABELS).max(1.0), (ah as f64 - 2.0 * MARGIN - X_LABELS).max(1.0));
    let w = Window { mid: w.mid, half_x: w.half_x * (pw / ph).max(1.0), half_y: w.half_y * (ph / pw).max(1.0) };
    let w = &w;
    let (lo, hi) = (w.lo(), w.hi());
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN as u32)
        .x_label_area_size(X_LABELS as u32)
        .y_label_area_size(Y_LABELS as u32)
        .build_cartesian_2d(lo[0]..hi[0], lo[1]..hi[1])
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("x [m] (base)")
        .y_desc("y [m] (base)")
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    // Pixels per metre, the same on both axes: for the lines, whose width the
    // backends take in pixels.
    let (xs, _) = chart.plotting_area().get_pixel_range();
    let ppm = (xs.end - xs.start) as f64 / (2.0 * w.half_x);
    let width = |l: &PlacedLine| {
        let px = if l.pixels { l.thickness } else { l.thickness * ppm };
        px.round().clamp(1.0, 80.0) as u32
    };
    let mut labelled: Vec<String> = Vec::new();
    let mut label = |what: String| {
        let new = legend && !labelled.contains(&what);
        if new {
            labelled.push(what.clone());
        }
        new.then_some(what)
    };
    for e in &s.entities {
        for l in &e.lines {
            let c = rgba(&l.color);
            let style = c.stroke_width(width(l));
            let runs: Vec<PathElement<(f64, f64)>> =
                l.paths.iter().flat_map(|p| clip_path(p, w)).map(|run| PathElement::new(run, style)).collect();
            let series = chart.draw_series(runs).map_err(err)?;
            if let Some(what) = label(describe(&e.id)) {
                series.label(what).legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3)));
            }
        }
    }
    for layer in solids(s) {
        let c = layer.color;
        let spines: Vec<PathElement<(f64, f64)>> = layer
            .spines
            .iter()
            .filter(|(_, _, d)| d * ppm < 1.5)
            .flat_map(|(a, b, _)| clip_path(&[*a, *b], w))
            .map(|run| PathElement::new(run, c.stroke_width(1)))
            .collect();
        chart.draw_series(spines).map_err(err)?;
        let shapes: Vec<Polygon<(f64, f64)>> = layer
            .shapes
            .into_iter()
            .map(|p| clip_polygon(p, w))
            .filter(|p| p.len() >= 3)
            .map(|p| Polygon::new(p, c.filled()))
            .collect();
        let series = chart.draw_series(shapes).map_err(err)?;
        if let Some(what) = label(describe(&layer.id)) {
            series.label(what).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.filled()));
        }
    }
    if !labelled.is_empty() {
        chart
            .configure_series_labels()
            .position(emptiest_corner(&extent(s), w))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// Draw the placed scene on `root`, titled `title`: the whole scene and, when
/// it has arrows, a view around them at their own scale (the field's arrows
/// are a few centimetres in a picture of a whole arm).
pub fn draw_scene<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: &PlacedScene,
    title: &str,
) -> Result<(), String> {
    register_font();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 18)).map_err(err)?;
    let whole = Window::around(extent(s), 0.025).unwrap_or(Window { mid: [0.0, 0.0], half_x: 1.0, half_y: 1.0 });
    let near = Window::around(s.entities.iter().flat_map(arrow_extent), 0.1).filter(|n| n.half_x < 0.5 * whole.half_x);
    let Some(near) = near else {
        return draw_view(&root, s, &whole, "the whole scene", true);
    };
    let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
    draw_view(&left, s, &whole, "the whole scene", true)?;
    draw_view(&right, s, &near, &format!("around the field's arrows (×{:.0})", whole.half_x / near.half_x), false)
}

/// The picture's title: what it is and the log time of the snapshot (and of the
/// transforms, should they be of another time).
pub fn title(s: &PlacedScene, label: Option<&str>) -> String {
    let who = label.map(|l| format!("{l}: ")).unwrap_or_default();
    let frames = match s.tf_t {
        Some(t) if (t - s.t).abs() > 1e-6 => format!(", frames of t = {t:.3} s"),
        _ => String::new(),
    };
    format!("{who}the arm's scene from the log's last /scene, t = {:.3} s{frames}: top view of the arm's plane", s.t)
}

/// Write `<name>.png` and `<name>.svg` of `snap` into `dir`; returns the files
/// and what could not be drawn.
pub fn draw_files(
    dir: &Path,
    name: &str,
    snap: &SceneSnapshot,
    label: Option<&str>,
) -> Result<(Vec<PathBuf>, Vec<String>), String> {
    let placed = place(snap);
    let title = title(&placed, label);
    let png = dir.join(format!("{name}.png"));
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        draw_scene(&root, &placed, &title)?;
        root.present().map_err(err)?;
    }
    let svg = dir.join(format!("{name}.svg"));
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        draw_scene(&root, &placed, &title)?;
        root.present().map_err(err)?;
    }
    Ok((vec![png, svg], placed.problems))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gateway_core::config::Setup;
    use gateway_core::record::ControlRecord;
    use gateway_core::view::ArmView;
    use live::foxglove::FrameTransform;

    /// The view of the default set-up after `seconds` of the tip moving along an
    /// arc to angles `q`, as the log carries it, and the last record.
    fn snapshot(q: [f64; 2], seconds: f64) -> (Setup, SceneSnapshot, ControlRecord<()>) {
        let setup = Setup::embedded_default();
        let mut view = ArmView::of(&setup.arm, &setup.contour);
        let mut r = ControlRecord::<()>::default();
        let n = (seconds * 1000.0) as u64;
        for k in 0..=n {
            let qk = [q[0] - 0.3 + 0.3 * k as f64 / n as f64, q[1]];
            let y = arm::forward(&setup.arm, &arm::Vec2::new(qk[0], qk[1]));
            r = ControlRecord { cycle: k, t: k as f64 * 1e-3, q: qk, y: [y.x, y.y], ..Default::default() };
            view.observe(&r);
        }
        let snap = SceneSnapshot { transforms: view.transforms(&r), scene: view.scene(&r) };
        (setup, snap, r)
    }

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12
    }

    fn entity<'a>(p: &'a PlacedScene, id: &str) -> &'a PlacedEntity {
        p.entities.iter().find(|e| e.id == id).unwrap_or_else(|| panic!("no entity {id}"))
    }

    /// Does cylinder `c` run from `a` to `b` (either end its top)?
    fn spans(c: &PlacedCylinder, a: [f64; 2], b: [f64; 2]) -> bool {
        (close(c.ends[0], a) && close(c.ends[1], b)) || (close(c.ends[0], b) && close(c.ends[1], a))
    }

    fn origin(tf: &FrameTransforms, frame: &str) -> [f64; 2] {
        plane(frame_pose(tf, frame).unwrap().translation)
    }

    /// A chain built by hand composes to the planar two-link kinematics, and a
    /// rotation out of the plane turns z into x as a cylinder's pose needs.
    #[test]
    fn frames_compose_as_rigid_motions() {
        let (l1, l2) = (0.3, 0.2);
        for (a, b) in [(0.0, 0.0), (1.0, 1.7), (-2.9, 2.9), (3.0, -0.3)] {
            let step = |parent: &str, child: &str, x: f64, angle: f64| FrameTransform {
                parent_frame_id: parent.into(),
                child_frame_id: child.into(),
                translation: Vector3 { x, y: 0.0, z: 0.0 },
                rotation: Quaternion::about_z(angle),
                ..Default::default()
            };
            // Listed child first: the order of the list must not matter.
            let tf = FrameTransforms {
                transforms: vec![step("l2", "end", l2, 0.0), step("l1", "l2", l1, b), step(BASE, "l1", 0.0, a)],
            };
            let want = [l1 * a.cos() + l2 * (a + b).cos(), l1 * a.sin() + l2 * (a + b).sin()];
            assert!(close(origin(&tf, "end"), want), "{:?} vs {want:?}", origin(&tf, "end"));
            let heading = frame_pose(&tf, "end").unwrap().rotate([1.0, 0.0, 0.0]);
            assert!(close([heading[0], heading[1]], [(a + b).cos(), (a + b).sin()]));
        }
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let tilt = Rigid::new(&Vector3::default(), &Quaternion { x: 0.0, y: h, z: 0.0, w: h }).unwrap();
        let turn = Rigid::new(&Vector3 { x: 1.0, y: 2.0, z: 0.0 }, &Quaternion::about_z(0.5)).unwrap();
        let p = turn.then(&tilt).apply([0.0, 0.0, 2.0]);
        assert!(close([p[0], p[1]], [1.0 + 2.0 * 0.5f64.cos(), 2.0 + 2.0 * 0.5f64.sin()]) && p[2].abs() < 1e-12);
    }

    /// Each logged link reaches from its joint to the next frame, the joints are
    /// at the frames' origins, and the trail ends and the field is centred at
    /// the logged tip.
    #[test]
    fn the_links_reach_from_joint_to_joint() {
        for q in [[1.0471975511965976, 1.7453292519943295], [-2.5, 0.4], [0.2, -1.9]] {
            let (_, snap, r) = snapshot(q, 0.5);
            let placed = place(&snap);
            assert!(placed.problems.is_empty(), "{:?}", placed.problems);
            let tf = &snap.transforms;
            let (shoulder, elbow, tip) = (origin(tf, "link1"), origin(tf, "link2"), origin(tf, "tip"));
            let (l1, l2) = (&entity(&placed, "link1").cylinders[0], &entity(&placed, "link2").cylinders[0]);
            assert!(spans(l1, shoulder, elbow), "link1 {:?}, joints {shoulder:?} {elbow:?}", l1.ends);
            assert!(spans(l2, elbow, tip), "link2 {:?}, joints {elbow:?} {tip:?}", l2.ends);
            assert!(close(entity(&placed, "link1").spheres[0].center, shoulder));
            assert!(close(entity(&placed, "link2").spheres[0].center, elbow));
            let trail = &entity(&placed, "trail").lines[0].paths[0];
            assert!(close(*trail.last().unwrap(), r.y));
            assert!(entity(&placed, "field").arrows.iter().any(|a| close(a.tail, r.y)), "no arrow at the tip");
        }
    }

    /// The drawn arm ends where the log says its tip is: the link2 cylinder's
    /// far end at the forward kinematics (5) of the logged angles.
    #[test]
    fn the_drawn_tip_is_the_forward_kinematics() {
        for q in [[1.0471975511965976, 1.7453292519943295], [-2.5, 0.4], [0.2, -1.9]] {
            let (setup, snap, _) = snapshot(q, 0.5);
            let tip = arm::forward(&setup.arm, &arm::Vec2::new(q[0], q[1]));
            let placed = place(&snap);
            let l2 = &entity(&placed, "link2").cylinders[0];
            assert!(l2.ends.iter().any(|e| close(*e, [tip.x, tip.y])), "link2 {:?}, tip {tip:?}", l2.ends);
        }
    }

    /// Arrows are drawn with their logged lengths and directions.
    #[test]
    fn arrows_keep_their_logged_lengths_and_directions() {
        let (_, snap, _) = snapshot([0.9, 1.6], 0.2);
        let placed = place(&snap);
        let logged = &snap.scene.entities.iter().find(|e| e.id == "field").unwrap().arrows;
        let drawn = &entity(&placed, "field").arrows;
        assert_eq!(logged.len(), drawn.len());
        for (l, d) in logged.iter().zip(drawn) {
            let len = (d.tip[0] - d.tail[0]).hypot(d.tip[1] - d.tail[1]);
            assert!((len - l.shaft_length - l.head_length).abs() < 1e-12);
            let heading = (d.tip[1] - d.tail[1]).atan2(d.tip[0] - d.tail[0]);
            let off = (heading - l.pose.orientation.z_angle()).rem_euclid(std::f64::consts::TAU);
            // The angle between them, folded into [0, π].
            let off = off.min(std::f64::consts::TAU - off);
            assert!(off < 1e-9, "{heading} vs {}", l.pose.orientation.z_angle());
        }
    }

    #[test]
    fn a_frame_off_the_tree_is_named_and_the_rest_drawn() {
        let (_, mut snap, _) = snapshot([1.0, 1.0], 0.1);
        snap.scene.entities[0].frame_id = "elsewhere".into();
        for (parent, child) in [("a", "b"), ("b", "a")] {
            snap.transforms.transforms.push(FrameTransform {
                parent_frame_id: parent.into(),
                child_frame_id: child.into(),
                ..Default::default()
            });
        }
        let placed = place(&snap);
        assert_eq!(placed.entities.len(), snap.scene.entities.len() - 1);
        assert!(placed.problems[0].contains("elsewhere"), "{:?}", placed.problems);
        assert!(frame_pose(&snap.transforms, "a").unwrap_err().contains("loops"));
    }

    /// `gateway report` draws the scene of a log that has one, and of a log
    /// without (written before the view channels) nothing, and no error.
    #[test]
    fn the_report_draws_a_scene_only_from_a_log_with_one() {
        use crate::log::LogItem;
        use gateway_core::sinks::mcap::McapSink;
        use gateway_core::sinks::Sink;
        let setup = Setup::embedded_default();
        let dir = std::env::temp_dir().join(format!("gateway-scene-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, with_view) in [("with", true), ("without", false)] {
            let view = with_view.then(|| ArmView::of(&setup.arm, &setup.contour));
            let path = dir.join(format!("{name}.mcap"));
            let mut sink =
                McapSink::<gateway_core::control::FieldLoopRecord>::create(&path, &Default::default(), view).unwrap();
            for k in 0..300u64 {
                let q = [1.0 + 1e-3 * k as f64, 1.7];
                let y = arm::forward(&setup.arm, &arm::Vec2::new(q[0], q[1]));
                let r = ControlRecord { cycle: k, t: k as f64 * 1e-3, q, y: [y.x, y.y], ..Default::default() };
                sink.write(&LogItem::Control(r)).unwrap();
            }
            Box::new(sink).finish().unwrap();
            let out = dir.join(name);
            let r = crate::report::report(&[path], &out, None).unwrap();
            let drawn = r.files.contains(&out.join("scene.png")) && r.files.contains(&out.join("scene.svg"));
            assert_eq!(drawn, with_view, "{name}: {:?}", r.files);
            assert_eq!(out.join("scene.png").exists(), with_view);
            assert!(!r.notes.iter().any(|n| n.contains("/scene")), "{:?}", r.notes);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A damaged or crafted log's scene (points beyond f64's range, sizes not
    /// numbers, a zero quaternion) is drawn as far as it can be, never a panic.
    #[test]
    fn a_wild_scene_is_drawn_without_error() {
        let (_, mut snap, _) = snapshot([1.0, 1.0], 0.1);
        let e = &mut snap.scene.entities;
        e[2].lines[0].points[0].x = 1.7e308;
        e[2].lines[0].points[1].y = -1.7e308;
        e[2].lines[0].thickness = f64::NAN;
        e[0].cylinders[0].size.z = f64::INFINITY;
        e[1].spheres[0].pose.orientation = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 };
        e[4].arrows[0].head_diameter = -1.0;
        let dir = std::env::temp_dir().join(format!("gateway-scene-wild-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (_, problems) = draw_files(&dir, "scene", &snap, Some("wild")).unwrap();
        assert!(problems.iter().any(|p| p.contains("link2")), "the bad rotation is named: {problems:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_figure_is_drawn() {
        let (_, snap, _) = snapshot([1.0471975511965976, 1.7453292519943295], 4.5);
        let dir = std::env::temp_dir().join(format!("gateway-scene-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (files, problems) = draw_files(&dir, "scene", &snap, None).unwrap();
        assert!(problems.is_empty(), "{problems:?}");
        assert_eq!(files, [dir.join("scene.png"), dir.join("scene.svg")]);
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("<polygon") && svg.contains("<polyline"), "shapes and lines drawn");
        assert!(svg.contains("t = 4.500 s"), "the snapshot's time in the title");
        assert!(svg.contains("desired contour") && svg.contains("velocity field"), "a legend");
        // The PNG holds the links' grey and the trail's orange, not just a frame.
        let png = image::open(&files[0]).unwrap().to_rgb8();
        let count = |c: [u8; 3]| png.pixels().filter(|p| p.0.iter().zip(c).all(|(a, b)| a.abs_diff(b) < 8)).count();
        assert!(count([140, 153, 173]) > 2000, "links: {} pixels", count([140, 153, 173]));
        assert!(count([230, 89, 26]) > 500, "trail: {} pixels", count([230, 89, 26]));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
