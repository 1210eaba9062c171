//! The planar two-link arm in Foxglove's schemas: its frames from the joint
//! angles, and the scene's pieces (links, lines, arrows). Pure functions: the
//! same angles give the same messages, live or written to a log.
//!
//! Frames: `base` (the shoulder axis, z up out of the arm's plane) → `link1`
//! (rotated by q1 − 90° about z: the arm's q1 is measured from the downward
//! vertical, so link1's x axis, along the link, points down at q1 = 0) → `link2`
//! (at l1 along link1's x, rotated by q2) → `tip` (at l2 along link2's x): the
//! paper's forward kinematics (5), y = (l1 s1 + l2 s12, −l1 c1 − l2 c12).

use crate::foxglove::*;
use std::collections::VecDeque;

/// The frame every scene entity that does not move with a link is drawn in.
pub const BASE: &str = "base";

/// The arm's link lengths, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Links {
    /// Shoulder to elbow.
    pub l1: f64,
    /// Elbow to tip.
    pub l2: f64,
}

impl Links {
    /// The tip at angles `q`, m: (5).
    pub fn tip(&self, q: [f64; 2]) -> [f64; 2] {
        let (s1, c1) = q[0].sin_cos();
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        [self.l1 * s1 + self.l2 * s12, -self.l1 * c1 - self.l2 * c12]
    }

    /// The elbow at angles `q`, m.
    pub fn elbow(&self, q: [f64; 2]) -> [f64; 2] {
        let (s1, c1) = q[0].sin_cos();
        [self.l1 * s1, -self.l1 * c1]
    }
}

/// The rotation of `link1` in `base` at q1 = 0: the link hangs down.
pub const LINK1_AT_ZERO: f64 = -std::f64::consts::FRAC_PI_2;

/// base → link1 → link2 → tip at angles `q` (rad), stamped `ns`.
pub fn transforms(ns: u64, q: [f64; 2], links: &Links) -> FrameTransforms {
    let timestamp = Timestamp::from_nanos(ns);
    let frame = |parent: &str, child: &str, x: f64, angle: f64| FrameTransform {
        timestamp,
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Vector3 { x, y: 0.0, z: 0.0 },
        rotation: Quaternion::about_z(angle),
    };
    FrameTransforms {
        transforms: vec![
            frame(BASE, "link1", 0.0, q[0] + LINK1_AT_ZERO),
            frame("link1", "link2", links.l1, q[1]),
            frame("link2", "tip", links.l2, 0.0),
        ],
    }
}

/// Colors of the scene.
pub mod colors {
    use crate::foxglove::Color;
    /// The links.
    pub const LINK: Color = Color { r: 0.55, g: 0.6, b: 0.68, a: 1.0 };
    /// The joints.
    pub const JOINT: Color = Color { r: 0.2, g: 0.22, b: 0.25, a: 1.0 };
    /// The desired contour.
    pub const CONTOUR: Color = Color { r: 0.1, g: 0.45, b: 0.85, a: 1.0 };
    /// The tip's trail.
    pub const TRAIL: Color = Color { r: 0.9, g: 0.35, b: 0.1, a: 1.0 };
    /// The velocity field's arrows.
    pub const FIELD: Color = Color { r: 0.15, g: 0.65, b: 0.3, a: 0.9 };
}

/// Link and joint thickness, m: a few percent of a link, so the drawn arm reads
/// as an arm whatever its size.
fn thickness(links: &Links) -> f64 {
    0.04 * links.l1.max(links.l2)
}

/// One link drawn in its own frame (`link1` or `link2`): a cylinder along x from
/// the joint, and the joint as a sphere. Frame-locked, so the 3D panel moves it
/// with the frame's transforms alone.
pub fn link(ns: u64, frame: &str, length: f64, links: &Links) -> SceneEntity {
    let d = thickness(links);
    let along_x = Quaternion { x: 0.0, y: std::f64::consts::FRAC_1_SQRT_2, z: 0.0, w: std::f64::consts::FRAC_1_SQRT_2 };
    SceneEntity {
        timestamp: Timestamp::from_nanos(ns),
        frame_id: frame.into(),
        id: frame.into(),
        frame_locked: true,
        cylinders: vec![CylinderPrimitive {
            pose: Pose { position: Vector3 { x: length / 2.0, y: 0.0, z: 0.0 }, orientation: along_x },
            size: Vector3 { x: d, y: d, z: length },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: colors::LINK,
        }],
        spheres: vec![SpherePrimitive {
            pose: Pose::at(0.0, 0.0, 0.0),
            size: Vector3 { x: 1.6 * d, y: 1.6 * d, z: 1.6 * d },
            color: colors::JOINT,
        }],
        ..Default::default()
    }
}

/// A polyline in the base frame (closed when `closed`), `thickness` m wide.
pub fn polyline(ns: u64, id: &str, points: &[[f64; 2]], closed: bool, thickness: f64, color: Color) -> SceneEntity {
    SceneEntity {
        timestamp: Timestamp::from_nanos(ns),
        frame_id: BASE.into(),
        id: id.into(),
        lines: vec![LinePrimitive {
            kind: if closed { line_type::LINE_LOOP } else { line_type::LINE_STRIP },
            pose: Pose::at(0.0, 0.0, 0.0),
            thickness,
            points: points.iter().map(|p| Point3 { x: p[0], y: p[1], z: 0.0 }).collect(),
            color,
            ..Default::default()
        }],
        ..Default::default()
    }
}

/// Arrows in the base frame: each from a point along a vector, drawn `scale` m
/// per unit of the vector (m/s for a velocity field). Zero vectors are left out.
pub fn arrows(ns: u64, id: &str, field: &[([f64; 2], [f64; 2])], scale: f64, links: &Links) -> SceneEntity {
    let d = 0.25 * thickness(links);
    SceneEntity {
        timestamp: Timestamp::from_nanos(ns),
        frame_id: BASE.into(),
        id: id.into(),
        arrows: field
            .iter()
            .filter(|(_, v)| v[0] != 0.0 || v[1] != 0.0)
            .map(|(p, v)| {
                let len = scale * v[0].hypot(v[1]);
                ArrowPrimitive {
                    pose: Pose {
                        position: Vector3 { x: p[0], y: p[1], z: 0.0 },
                        orientation: Quaternion::about_z(v[1].atan2(v[0])),
                    },
                    shaft_length: 0.7 * len,
                    shaft_diameter: d,
                    head_length: 0.3 * len,
                    head_diameter: 2.5 * d,
                    color: colors::FIELD,
                }
            })
            .collect(),
        ..Default::default()
    }
}

/// The tip's recent path: one point per `spacing` seconds of trial time, the
/// last `length` seconds of them.
#[derive(Debug, Clone)]
pub struct Trail {
    points: VecDeque<[f64; 2]>,
    capacity: usize,
    spacing: f64,
    last: Option<f64>,
}

impl Trail {
    /// A trail of `length` s, a point every `spacing` s.
    pub fn new(length: f64, spacing: f64) -> Trail {
        let capacity = ((length / spacing).ceil() as usize).max(2);
        Trail { points: VecDeque::with_capacity(capacity), capacity, spacing, last: None }
    }

    /// The tip at trial time `t`: kept when `spacing` has passed since the last
    /// point kept.
    pub fn push(&mut self, t: f64, tip: [f64; 2]) {
        // A relative margin: trial times are sums of periods, and 0.011 − 0.001
        // falls short of 0.01 in binary.
        if self.last.is_some_and(|l| t - l < self.spacing * (1.0 - 1e-9)) {
            return;
        }
        if self.points.len() == self.capacity {
            self.points.pop_front();
        }
        self.points.push_back(tip);
        self.last = Some(t);
    }

    /// The points, oldest first.
    pub fn points(&self) -> Vec<[f64; 2]> {
        self.points.iter().copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Composing the three transforms as rigid motions puts the tip where the
    /// forward kinematics says, for any angles.
    #[test]
    fn the_frames_compose_to_the_forward_kinematics() {
        let links = Links { l1: 0.45, l2: 0.45 };
        for (a, b) in [(0.0, 0.0), (1.047, 1.745), (-2.9, 2.9), (3.0, -0.3)] {
            let tf = transforms(7, [a, b], &links);
            let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
            for t in &tf.transforms {
                x += heading.cos() * t.translation.x - heading.sin() * t.translation.y;
                y += heading.sin() * t.translation.x + heading.cos() * t.translation.y;
                heading += t.rotation.z_angle();
            }
            // (5), written out: y = (l1 s1 + l2 s12, −l1 c1 − l2 c12).
            let tip = [0.45 * a.sin() + 0.45 * (a + b).sin(), -0.45 * a.cos() - 0.45 * (a + b).cos()];
            assert!((x - tip[0]).abs() < 1e-12 && (y - tip[1]).abs() < 1e-12, "{:?} vs {tip:?}", (x, y));
            assert_eq!(links.tip([a, b]), tip);
            assert_eq!(tf.transforms[2].child_frame_id, "tip");
        }
    }

    #[test]
    fn a_trail_keeps_its_spacing_and_length() {
        let mut trail = Trail::new(1.0, 0.01);
        for k in 0..5000 {
            let t = k as f64 * 0.001;
            trail.push(t, [t, 0.0]);
        }
        let p = trail.points();
        assert_eq!(p.len(), 100);
        assert!((p[99][0] - 4.99).abs() < 1e-9 && (p[0][0] - 4.0).abs() < 1e-9, "{:?} … {:?}", p[0], p[99]);
    }

    #[test]
    fn arrows_point_along_their_vectors() {
        let links = Links { l1: 0.5, l2: 0.5 };
        let e = arrows(0, "field", &[([0.1, 0.2], [0.0, 0.3]), ([0.0, 0.0], [0.0, 0.0])], 0.5, &links);
        assert_eq!(e.arrows.len(), 1, "a zero vector has no arrow");
        let a = &e.arrows[0];
        assert!((a.pose.orientation.z_angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((a.shaft_length + a.head_length - 0.15).abs() < 1e-15);
    }
}
