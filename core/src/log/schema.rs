//! JSON schemas of the log channels, derived from the record types (`jsonschema`
//! encoding, so Foxglove plots them by field path).

use schemars::generate::SchemaSettings;
use schemars::JsonSchema;

/// The schema of `T` as JSON text, every sub-schema inlined: Foxglove resolves field
/// paths in one self-contained schema.
pub fn of<T: JsonSchema>() -> String {
    let generator = SchemaSettings::draft07().with(|s| s.inline_subschemas = true).into_generator();
    generator.into_root_schema_for::<T>().to_value().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::FieldLoopRecord;
    use crate::log::{CanRecord, EventRecord, TimingRecord};
    use crate::record::ControlRecord;
    use serde_json::Value;

    fn props(schema: &str) -> Value {
        let v: Value = serde_json::from_str(schema).unwrap();
        v["properties"].clone()
    }

    /// The schema lists every field the record serialises, flattened controller
    /// fields included, so Foxglove offers each as a path.
    #[test]
    fn control_schema_matches_the_record() {
        let p = props(&of::<ControlRecord<FieldLoopRecord>>());
        let json: Value = serde_json::to_value(ControlRecord::<FieldLoopRecord>::default()).unwrap();
        for key in json.as_object().unwrap().keys() {
            assert!(p.get(key).is_some(), "schema lacks `{key}`: {p}");
        }
        assert_eq!(p["q"]["type"], "array");
        assert_eq!(p["q"]["minItems"], 2);
        assert!(p.get("z_hat").is_some() && p.get("e_c").is_some());
    }

    #[test]
    fn other_schemas_are_self_contained() {
        for s in [of::<TimingRecord>(), of::<CanRecord>(), of::<EventRecord>()] {
            assert!(!s.contains("$ref"), "{s}");
            let v: Value = serde_json::from_str(&s).unwrap();
            assert!(v.is_object());
        }
        assert!(props(&of::<TimingRecord>()).get("work_cpu_us").is_some());
    }
}
