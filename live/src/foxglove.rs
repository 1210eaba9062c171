//! Foxglove's own message schemas, the few the arm's view uses, as plain serde
//! types in their JSON encoding.
//!
//! Foxglove's 3D panel draws a channel without configuration when its schema name
//! is one of its own (`foxglove.FrameTransforms`, `foxglove.SceneUpdate`) and the
//! fields follow its layout. The field names and order here are those of the
//! schemas' definitions (github.com/foxglove/foxglove-sdk, `schemas/`); in JSON a
//! timestamp is `{sec, nsec}`, an enum its integer value. The JSON schema a channel
//! advertises is derived from these types ([`schema_of`]), so what a client
//! validates against is what is sent.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The schema name Foxglove knows [`FrameTransforms`] by.
pub const FRAME_TRANSFORMS: &str = "foxglove.FrameTransforms";
/// The schema name Foxglove knows [`SceneUpdate`] by.
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// The JSON schema of `T`, as a channel advertises it.
pub fn schema_of<T: JsonSchema>() -> String {
    serde_json::to_string(&schemars::schema_for!(T)).unwrap_or_else(|_| "{}".into())
}

/// A point in time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Timestamp {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds within the second.
    pub nsec: u32,
}

impl Timestamp {
    /// From nanoseconds.
    pub fn from_nanos(ns: u64) -> Timestamp {
        Timestamp { sec: (ns / 1_000_000_000) as u32, nsec: (ns % 1_000_000_000) as u32 }
    }

    /// As nanoseconds.
    pub fn nanos(&self) -> u64 {
        self.sec as u64 * 1_000_000_000 + self.nsec as u64
    }
}

/// A time span (`foxglove.Duration`): seconds and nanoseconds.
pub type Duration = Timestamp;

/// A vector, m.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// A point, m.
pub type Point3 = Vector3;

/// A rotation as a unit quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::IDENTITY
    }
}

impl Quaternion {
    /// No rotation.
    pub const IDENTITY: Quaternion = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

    /// A rotation by `angle` (rad) about the z axis: the planar arm's joints.
    pub fn about_z(angle: f64) -> Quaternion {
        let (s, c) = (angle / 2.0).sin_cos();
        Quaternion { x: 0.0, y: 0.0, z: s, w: c }
    }

    /// The angle of a rotation about z, rad, in (−π, π].
    pub fn z_angle(&self) -> f64 {
        let a = 2.0 * self.z.atan2(self.w);
        if a > std::f64::consts::PI {
            a - 2.0 * std::f64::consts::PI
        } else if a <= -std::f64::consts::PI {
            a + 2.0 * std::f64::consts::PI
        } else {
            a
        }
    }
}

/// A position and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    /// Position, m.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

impl Pose {
    /// At `(x, y, z)`, not rotated.
    pub fn at(x: f64, y: f64, z: f64) -> Pose {
        Pose { position: Vector3 { x, y, z }, orientation: Quaternion::IDENTITY }
    }
}

/// An RGBA color, each in 0–1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity.
    pub a: f64,
}

/// `foxglove.FrameTransform`: where a child frame is in its parent.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransform {
    /// When.
    pub timestamp: Timestamp,
    /// The parent frame.
    pub parent_frame_id: String,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent, m.
    pub translation: Vector3,
    /// The child's rotation in the parent.
    pub rotation: Quaternion,
}

/// `foxglove.FrameTransforms`: several transforms in one message.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransforms {
    /// The transforms.
    pub transforms: Vec<FrameTransform>,
}

/// `foxglove.LinePrimitive` types.
pub mod line_type {
    /// Connected points: 0-1, 1-2, …
    pub const LINE_STRIP: i32 = 0;
    /// A strip closed back to its first point.
    pub const LINE_LOOP: i32 = 1;
    /// Separate segments: 0-1, 2-3, …
    pub const LINE_LIST: i32 = 2;
}

/// `foxglove.LinePrimitive`: a polyline.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct LinePrimitive {
    /// [`line_type`].
    #[serde(rename = "type")]
    pub kind: i32,
    /// Origin of the points.
    pub pose: Pose,
    /// Width, m (or pixels when `scale_invariant`).
    pub thickness: f64,
    /// Thickness in pixels rather than metres.
    pub scale_invariant: bool,
    /// The points.
    pub points: Vec<Point3>,
    /// One color for the whole line.
    pub color: Color,
    /// Per-point colors (empty: `color`).
    pub colors: Vec<Color>,
    /// Indices into `points` (empty: in order).
    pub indices: Vec<u32>,
}

/// `foxglove.ArrowPrimitive`: an arrow along the pose's +x.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ArrowPrimitive {
    /// Tail and direction (+x).
    pub pose: Pose,
    /// Shaft length, m.
    pub shaft_length: f64,
    /// Shaft diameter, m.
    pub shaft_diameter: f64,
    /// Head length, m.
    pub head_length: f64,
    /// Head diameter, m.
    pub head_diameter: f64,
    /// Color.
    pub color: Color,
}

/// `foxglove.SpherePrimitive`: an ellipsoid.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SpherePrimitive {
    /// Center.
    pub pose: Pose,
    /// Diameters along x, y, z, m.
    pub size: Vector3,
    /// Color.
    pub color: Color,
}

/// `foxglove.CylinderPrimitive`: a cylinder along the pose's z.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct CylinderPrimitive {
    /// Center.
    pub pose: Pose,
    /// Diameters along x and y, length along z, m.
    pub size: Vector3,
    /// Bottom diameter's ratio to size (1: a cylinder).
    pub bottom_scale: f64,
    /// Top diameter's ratio to size.
    pub top_scale: f64,
    /// Color.
    pub color: Color,
}

/// `foxglove.TextPrimitive`: a label.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TextPrimitive {
    /// Where.
    pub pose: Pose,
    /// Always face the camera.
    pub billboard: bool,
    /// Size.
    pub font_size: f64,
    /// Size in pixels rather than metres.
    pub scale_invariant: bool,
    /// Color.
    pub color: Color,
    /// The text.
    pub text: String,
}

/// `foxglove.KeyValuePair`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct KeyValuePair {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `foxglove.SceneEntity`: one drawn thing, replaced by the next entity with its
/// id. The kinds of primitive this project does not draw (cubes, triangles,
/// models) are always empty and left out of the type; Foxglove reads a missing
/// list as empty.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntity {
    /// When.
    pub timestamp: Timestamp,
    /// The frame its primitives are in.
    pub frame_id: String,
    /// Its id: an entity replaces the one with its id.
    pub id: String,
    /// How long it is shown (zero: until replaced or deleted).
    pub lifetime: Duration,
    /// Moves with its frame after `timestamp` (true) or stays where the frame was.
    pub frame_locked: bool,
    /// Labels for the viewer.
    pub metadata: Vec<KeyValuePair>,
    /// Arrows.
    pub arrows: Vec<ArrowPrimitive>,
    /// Spheres.
    pub spheres: Vec<SpherePrimitive>,
    /// Cylinders.
    pub cylinders: Vec<CylinderPrimitive>,
    /// Lines.
    pub lines: Vec<LinePrimitive>,
    /// Texts.
    pub texts: Vec<TextPrimitive>,
}

/// `foxglove.SceneEntityDeletion` types.
pub mod deletion_type {
    /// The entity with the deletion's id.
    pub const MATCHING_ID: i32 = 0;
    /// Every entity.
    pub const ALL: i32 = 1;
}

/// `foxglove.SceneEntityDeletion`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntityDeletion {
    /// Entities older than this go.
    pub timestamp: Timestamp,
    /// [`deletion_type`].
    #[serde(rename = "type")]
    pub kind: i32,
    /// The id, for `MATCHING_ID`.
    pub id: String,
}

/// `foxglove.SceneUpdate`: deletions, then entities added or replaced.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SceneUpdate {
    /// Entities to remove.
    pub deletions: Vec<SceneEntityDeletion>,
    /// Entities to add or replace.
    pub entities: Vec<SceneEntity>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_transform_has_foxgloves_json_layout() {
        let t = FrameTransform {
            timestamp: Timestamp::from_nanos(1_500_000_001),
            parent_frame_id: "base".into(),
            child_frame_id: "link1".into(),
            translation: Vector3 { x: 0.0, y: 0.0, z: 0.0 },
            rotation: Quaternion::about_z(std::f64::consts::PI),
        };
        let v = serde_json::to_value(&t).unwrap();
        assert_eq!(v["timestamp"], serde_json::json!({"sec": 1, "nsec": 500_000_001}));
        assert_eq!(v["parent_frame_id"], "base");
        assert!((v["rotation"]["z"].as_f64().unwrap() - 1.0).abs() < 1e-15);
        assert!(v["rotation"]["w"].as_f64().unwrap().abs() < 1e-15);
        let line = LinePrimitive { kind: line_type::LINE_LOOP, ..Default::default() };
        assert_eq!(serde_json::to_value(&line).unwrap()["type"], 1, "an enum is its integer, under `type`");
    }

    #[test]
    fn z_angles_come_back_from_their_quaternions() {
        for k in -40..=40 {
            let a = k as f64 * 0.0785;
            let back = Quaternion::about_z(a).z_angle();
            assert!((back - a).abs() < 1e-15, "{a} → {back}");
        }
    }

    #[test]
    fn timestamps_split_and_join() {
        for ns in [0u64, 999_999_999, 1_000_000_000, 60_000_000_123] {
            assert_eq!(Timestamp::from_nanos(ns).nanos(), ns);
        }
    }
}
