// Shared by validate-log.mjs (a trial's MCAP log) and watch.mjs (the live view):
// the checks of a channel's schema that stand for Foxglove's own tools.
//
// - `officialSchema`: the JSON schema of a `foxglove.*` schema name from the
//   official package (@foxglove/schemas), to validate messages against.
// - `refs` and `unreferencedParse`: whether an embedded schema is self-contained,
//   as a parser that does not follow references (the Foxglove app's) needs.
// - `newAjv`: ajv with the formats schemars writes for Rust number types.

import Ajv from "ajv";
import Ajv2019 from "ajv/dist/2019.js";
import Ajv2020 from "ajv/dist/2020.js";
import { createRequire } from "node:module";

// The schema package is CommonJS, its JSON schemas one object per type name.
const foxgloveSchemas = createRequire(import.meta.url)("@foxglove/schemas/jsonschema");

/// The official JSON schema of a `foxglove.X` schema name, or undefined.
export function officialSchema(name) {
  if (!name.startsWith("foxglove.")) return undefined;
  return foxgloveSchemas[name.slice("foxglove.".length)];
}

/// ajv for `schema`'s dialect (its `$schema`; draft-07, the official schemas',
/// when it has none), the Rust number formats checked as the ranges they name.
export function newAjv(schema = {}) {
  const dialect = typeof schema.$schema === "string" ? schema.$schema : "";
  const Cls = dialect.includes("2020-12") ? Ajv2020 : dialect.includes("2019-09") ? Ajv2019 : Ajv;
  const ajv = new Cls({ strict: false, allErrors: false, logger: false });
  // Formats schemars writes for Rust number types: checked as what they name.
  const int = (lo, hi) => ({ type: "number", validate: (x) => Number.isInteger(x) && x >= lo && x <= hi });
  for (const [f, lo, hi] of [
    ["uint8", 0, 255],
    ["uint16", 0, 65535],
    ["uint32", 0, 4294967295],
    ["uint64", 0, Number.MAX_SAFE_INTEGER],
    ["uint", 0, Number.MAX_SAFE_INTEGER],
    ["int8", -128, 127],
    ["int16", -32768, 32767],
    ["int32", -2147483648, 2147483647],
    ["int64", Number.MIN_SAFE_INTEGER, Number.MAX_SAFE_INTEGER],
    ["int", Number.MIN_SAFE_INTEGER, Number.MAX_SAFE_INTEGER],
  ]) {
    ajv.addFormat(f, int(lo, hi));
  }
  ajv.addFormat("double", { type: "number", validate: (x) => Number.isFinite(x) });
  ajv.addFormat("float", { type: "number", validate: (x) => Number.isFinite(x) });
  return ajv;
}

/// Every place in `schema` a `$ref` stands, as JSON pointers.
export function refs(schema, at = "", out = []) {
  if (schema && typeof schema === "object") {
    for (const [k, v] of Object.entries(schema)) {
      if (k === "$ref") out.push(`${at}/$ref`);
      else refs(v, `${at}/${k}`, out);
    }
  }
  return out;
}

/// Reads `schema` the way a JSON-schema parser that knows only inline types does
/// (the Foxglove app's: it turns a schema into message definitions field by field,
/// and refuses a field whose `type` it cannot see, such as one that is only a
/// `$ref`): the root and every nested object must say `"type": "object"`, every
/// property a `type` among boolean, string, number, integer, object, array (or,
/// for an enum, a `oneOf` of numeric consts), and every array its `items`' type.
/// Returns the fields it could not read, one message each.
export function unreferencedParse(schema) {
  const errors = [];
  const scalar = new Set(["boolean", "string", "number", "integer"]);
  const isEnum = (s) => Array.isArray(s?.oneOf) && s.oneOf.every((alt) => typeof alt?.const === "number");
  const object = (s, path) => {
    if (s?.type !== "object") {
      errors.push(`${path || "(root)"}: type ${JSON.stringify(s?.type)}, not object`);
      return;
    }
    for (const [name, field] of Object.entries(s.properties ?? {})) {
      const p = path ? `${path}.${name}` : name;
      if (isEnum(field)) continue;
      if (scalar.has(field?.type)) continue;
      if (field?.type === "object") {
        object(field, p);
      } else if (field?.type === "array") {
        const item = field.items;
        if (isEnum(item) || scalar.has(item?.type)) continue;
        if (item?.type === "object") object(item, `${p}[]`);
        else errors.push(`Unsupported type ${item?.type} for array item ${p}`);
      } else {
        errors.push(`Unsupported type ${JSON.stringify(field?.type)} for field ${p}`);
      }
    }
  };
  object(schema, "");
  return errors;
}
