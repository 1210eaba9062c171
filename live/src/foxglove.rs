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
//!
//! Two rules keep these acceptable to Foxglove's own tools. Every field the
//! official schema (`@foxglove/schemas`, `jsonschema/`) requires is written, a
//! list of a primitive kind the arm does not draw as an empty list: a validator
//! of the official schema rejects an entity that leaves one out. And the schema
//! a channel embeds is self-contained, with no `$ref` into `$defs`: the Foxglove
//! app's JSON-schema parser reads a field's type where the field stands and does
//! not follow references, so a referenced type makes it drop the channel.

use schemars::generate::SchemaSettings;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The schema name Foxglove knows [`FrameTransforms`] by.
pub const FRAME_TRANSFORMS: &str = "foxglove.FrameTransforms";
/// The schema name Foxglove knows [`SceneUpdate`] by.
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// The JSON schema of `T`, as a channel advertises it: every sub-schema inlined
/// where it is used (no `$ref`, no `$defs`), as the gateway's record schemas are
/// (`gateway_core::log::schema`), since the Foxglove app does not resolve
/// references; and every property of every object required, as in Foxglove's
/// official schemas, since every field is always written (a field that reads
/// as empty when missing, for old logs, stays required of what is sent).
pub fn schema_of<T: JsonSchema>() -> String {
    let generator = SchemaSettings::draft07().with(|s| s.inline_subschemas = true).into_generator();
    let mut schema = generator.into_root_schema_for::<T>().to_value();
    require_every_property(&mut schema);
    schema.to_string()
}

/// Mark every property of every object schema in `v` required.
fn require_every_property(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            if let Some(serde_json::Value::Object(props)) = map.get("properties") {
                let names: Vec<serde_json::Value> = props.keys().cloned().map(serde_json::Value::String).collect();
                map.insert("required".into(), serde_json::Value::Array(names));
            }
            for (_, child) in map.iter_mut() {
                require_every_property(child);
            }
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(require_every_property),
        _ => {}
    }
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

/// `foxglove.CubePrimitive`: a box.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct CubePrimitive {
    /// Center.
    pub pose: Pose,
    /// Edge lengths along x, y, z, m.
    pub size: Vector3,
    /// Color.
    pub color: Color,
}

/// `foxglove.TriangleListPrimitive`: triangles, three points each.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TriangleListPrimitive {
    /// Origin of the points.
    pub pose: Pose,
    /// The vertices.
    pub points: Vec<Point3>,
    /// One color for all of them.
    pub color: Color,
    /// Per-vertex colors (empty: `color`).
    pub colors: Vec<Color>,
    /// Indices into `points` (empty: in order).
    pub indices: Vec<u32>,
}

/// `foxglove.ModelPrimitive`: a 3D model from a URL or embedded.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ModelPrimitive {
    /// Origin of the model.
    pub pose: Pose,
    /// Scale along each axis.
    pub scale: Vector3,
    /// Color, when `override_color`.
    pub color: Color,
    /// Draw in `color` rather than the model's own materials.
    pub override_color: bool,
    /// Where the model file is (or empty, with `data`).
    pub url: String,
    /// The media type of `data` (`model/gltf-binary`, …).
    pub media_type: String,
    /// The embedded model, base64 in the JSON encoding.
    pub data: String,
}

/// `foxglove.SceneEntity`: one drawn thing, replaced by the next entity with its
/// id. Every kind of primitive is written, the ones this project does not draw
/// (cubes, triangles, models) as empty lists: the official schema requires each.
/// Those three read as empty when missing, so logs written before they were
/// written still read.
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
    /// Cubes (none drawn).
    #[serde(default)]
    pub cubes: Vec<CubePrimitive>,
    /// Spheres.
    pub spheres: Vec<SpherePrimitive>,
    /// Cylinders.
    pub cylinders: Vec<CylinderPrimitive>,
    /// Lines.
    pub lines: Vec<LinePrimitive>,
    /// Triangles (none drawn).
    #[serde(default)]
    pub triangles: Vec<TriangleListPrimitive>,
    /// Texts.
    pub texts: Vec<TextPrimitive>,
    /// Models (none drawn).
    #[serde(default)]
    pub models: Vec<ModelPrimitive>,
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

    /// Every `$ref` and `$defs` in a schema, anywhere.
    fn references(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, c) in m {
                    if k == "$ref" || k == "$defs" || k == "definitions" {
                        out.push(k.clone());
                    }
                    references(c, out);
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|c| references(c, out)),
            _ => {}
        }
    }

    /// The advertised schemas read without following references: each nested
    /// type stands inline where it is used, an array's item type included.
    #[test]
    fn the_advertised_schemas_are_self_contained() {
        for text in [schema_of::<FrameTransforms>(), schema_of::<SceneUpdate>()] {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            let mut found = Vec::new();
            references(&v, &mut found);
            assert!(found.is_empty(), "{found:?} in {text}");
        }
        let tf: serde_json::Value = serde_json::from_str(&schema_of::<FrameTransforms>()).unwrap();
        let item = &tf["properties"]["transforms"]["items"];
        assert_eq!(item["type"], "object");
        assert_eq!(item["properties"]["rotation"]["properties"]["w"]["type"], "number");
    }

    /// An entity carries every list the official `foxglove.SceneEntity` requires
    /// (`@foxglove/schemas` 2.1.0), empty where unused, and the schema requires them.
    #[test]
    fn a_scene_entity_writes_every_required_field() {
        let official = [
            "timestamp",
            "frame_id",
            "id",
            "lifetime",
            "frame_locked",
            "metadata",
            "arrows",
            "cubes",
            "spheres",
            "cylinders",
            "lines",
            "triangles",
            "texts",
            "models",
        ];
        let v = serde_json::to_value(SceneEntity::default()).unwrap();
        for k in official {
            assert!(v.get(k).is_some(), "an entity lacks `{k}`: {v}");
        }
        assert_eq!(v["cubes"], serde_json::json!([]));
        let schema: serde_json::Value = serde_json::from_str(&schema_of::<SceneUpdate>()).unwrap();
        let required = &schema["properties"]["entities"]["items"]["required"];
        for k in official {
            assert!(
                required.as_array().unwrap().iter().any(|r| r == k),
                "the schema does not require `{k}`: {required}"
            );
        }
        assert_eq!(schema["required"], serde_json::json!(["deletions", "entities"]));
    }

    /// A `/scene` message written before cubes, triangles and models were written
    /// reads, those lists empty.
    #[test]
    fn an_entity_without_the_undrawn_lists_reads_as_empty() {
        let old = r#"{"deletions":[],"entities":[{"timestamp":{"sec":1,"nsec":2},"frame_id":"base","id":"trail",
            "lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[],"arrows":[],"spheres":[],
            "cylinders":[],"lines":[],"texts":[]}]}"#;
        let u: SceneUpdate = serde_json::from_str(old).unwrap();
        let e = &u.entities[0];
        assert_eq!(e.id, "trail");
        assert!(e.cubes.is_empty() && e.triangles.is_empty() && e.models.is_empty());
    }

    #[test]
    fn timestamps_split_and_join() {
        for ns in [0u64, 999_999_999, 1_000_000_000, 60_000_000_123] {
            assert_eq!(Timestamp::from_nanos(ns).nanos(), ns);
        }
    }
}
