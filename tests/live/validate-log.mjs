#!/usr/bin/env node
// Checks trial logs with the official tools rather than the project's own reader.
//
// Usage: node validate-log.mjs FILE.mcap...
//
// Each file is read twice, by both official TypeScript MCAP readers (@mcap/core's
// indexed reader and its streaming reader, zstd chunks through fzstd); the two
// must agree on every channel's message count. Then, per channel:
//   - every embedded jsonschema schema is checked to be self-contained: no `$ref`
//     anywhere, and every field typed the way a schema parser that does not follow
//     references reads it (see `unreferencedParse`), as the Foxglove app's own
//     JSON-schema parser does, which drops a channel whose schema it cannot read;
//   - every message of a channel whose schema name is one of Foxglove's
//     (`foxglove.*`) is validated with ajv against that schema's official JSON
//     schema from @foxglove/schemas, and every other channel's message against
//     its own embedded schema.
//
// Prints one JSON object on stdout: per file, per topic, {schema, total, valid,
// stream_total, validated_against, schema_refs (where a `$ref` stands),
// schema_unreadable (what a reference-free parser refuses, `schema_error` when the
// schema itself is not a JSON schema), first_invalid}. Exit code 0 when it
// printed (the caller judges the counts), 1 when a file could not be read, 2 on
// bad usage.

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import Ajv from "ajv";
import { decompress } from "fzstd";
import { open, readFile } from "node:fs/promises";
import { createRequire } from "node:module";

// The schema package is CommonJS, its JSON schemas one object per type name.
const foxgloveSchemas = createRequire(import.meta.url)("@foxglove/schemas/jsonschema");

const files = process.argv.slice(2);
if (files.length === 0 || files.some((f) => f.startsWith("--"))) {
  process.stderr.write("usage: node validate-log.mjs FILE.mcap...\n");
  process.exit(2);
}

const decompressHandlers = {
  zstd: (buf, size) => decompress(buf, new Uint8Array(Number(size))),
};
const textDecoder = new TextDecoder();

/// The official JSON schema of a `foxglove.X` schema name, or undefined.
function officialSchema(name) {
  if (!name.startsWith("foxglove.")) return undefined;
  return foxgloveSchemas[name.slice("foxglove.".length)];
}

function newAjv() {
  const ajv = new Ajv({ strict: false, allErrors: false, logger: false });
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
function refs(schema, at = "", out = []) {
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
function unreferencedParse(schema) {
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

/// A random-access readable over a file, for the indexed reader.
async function fileReadable(path) {
  const fh = await open(path, "r");
  const { size } = await fh.stat();
  return {
    fh,
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await fh.read(buf, 0, buf.length, Number(offset));
      return buf;
    },
  };
}

/// Message counts per channel id through the streaming reader.
async function streamCounts(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(path));
  const counts = new Map();
  for (let r; (r = reader.nextRecord()); ) {
    if (r.type === "Message") counts.set(r.channelId, (counts.get(r.channelId) ?? 0) + 1);
  }
  if (!reader.done()) throw new Error(`${path}: the streaming reader did not reach the file's end`);
  return counts;
}

async function checkFile(path) {
  const readable = await fileReadable(path);
  try {
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    const ajv = newAjv();
    const topics = {};
    const byChannel = new Map();
    for (const [id, ch] of reader.channelsById) {
      const schema = reader.schemasById.get(ch.schemaId);
      const st = {
        schema: schema?.name ?? null,
        message_encoding: ch.messageEncoding,
        schema_encoding: schema?.encoding ?? null,
        validated_against: null,
        total: 0,
        valid: 0,
        stream_total: 0,
        schema_error: null,
        schema_refs: [],
        schema_unreadable: [],
        first_invalid: null,
      };
      let embedded;
      if (schema?.encoding === "jsonschema") {
        try {
          embedded = JSON.parse(textDecoder.decode(schema.data));
        } catch (e) {
          st.schema_error = `not JSON: ${e.message}`;
        }
      } else {
        st.schema_error = `schema encoding ${schema?.encoding}, not jsonschema`;
      }
      if (embedded) {
        st.schema_refs = refs(embedded);
        st.schema_unreadable = unreferencedParse(embedded);
      }
      const official = officialSchema(st.schema ?? "");
      let validate;
      try {
        if (official) {
          validate = ajv.compile(official);
          st.validated_against = "@foxglove/schemas";
        } else if (st.schema?.startsWith("foxglove.")) {
          st.validated_against = "none: no such schema in @foxglove/schemas";
        } else if (embedded) {
          validate = ajv.compile(embedded);
          st.validated_against = "embedded";
        }
      } catch (e) {
        st.validated_against = `none: schema does not compile: ${e.message}`;
      }
      topics[ch.topic] = st;
      byChannel.set(id, { st, validate });
    }
    for await (const m of reader.readMessages()) {
      const entry = byChannel.get(m.channelId);
      if (!entry) continue;
      const { st, validate } = entry;
      st.total++;
      let msg;
      try {
        msg = JSON.parse(textDecoder.decode(m.data));
      } catch (e) {
        if (st.first_invalid === null) st.first_invalid = { error: `not JSON: ${e.message}` };
        continue;
      }
      if (validate && validate(msg)) {
        st.valid++;
      } else if (st.first_invalid === null) {
        const e = validate?.errors?.[0];
        st.first_invalid = { error: e ? `${e.instancePath || "/"} ${e.message}` : "no validator" };
      }
    }
    for (const [id, n] of await streamCounts(path)) {
      const entry = byChannel.get(id);
      if (entry) entry.st.stream_total = n;
    }
    return { topics };
  } finally {
    await readable.fh.close();
  }
}

const out = {};
try {
  for (const f of files) out[f] = await checkFile(f);
} catch (e) {
  process.stderr.write(`validate-log.mjs: ${e.stack ?? e}\n`);
  process.exit(1);
}
process.stdout.write(JSON.stringify(out, null, 1) + "\n");
