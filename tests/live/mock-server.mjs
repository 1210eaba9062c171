#!/usr/bin/env node
// A stand-in for `gateway trial --live`, for checking watch.mjs itself: the same
// channels, timestamps, decimation and handling of misbehaving clients as the
// gateway's contract, on the package's own FoxgloveServer, with a made-up
// trajectory. It is not a test of the gateway; selftest.mjs runs watch.mjs
// against it.
//
// Usage: node mock-server.mjs [--port P] [--seconds S] [--rate HZ|all] [--log FILE] [--trials N]
// Prints `mock: live view: ws://127.0.0.1:PORT` on stderr when listening, runs
// S seconds of 1 kHz cycles on the wall clock, writes every cycle's
// [cycle, t, q0, q1] to FILE (the stand-in for the MCAP log), then closes. With
// --trials N, N such trials one after the other, each on channels of its own
// (the log then holds the last).

import wsProtocol from "@foxglove/ws-protocol";
import { WebSocketServer } from "ws";

// The package is CommonJS: its classes come through the default export.
const { FoxgloveServer } = wsProtocol;

const args = process.argv.slice(2);
const arg = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : dflt;
};
const port = Number(arg("--port", "0"));
const seconds = Number(arg("--seconds", "3"));
const rate = arg("--rate", "100");
const logFile = arg("--log", undefined);
const trials = Number(arg("--trials", "1"));
const n = rate === "all" ? 1 : Math.round(1000 / Number(rate));
const l1 = 0.45;
const l2 = 0.45;
const SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

const controlSchema = {
  $schema: "https://json-schema.org/draft/2020-12/schema",
  title: "ControlRecord",
  type: "object",
  properties: {
    cycle: { type: "integer", format: "uint64", minimum: 0 },
    t: { type: "number", format: "double" },
    q: { type: "array", items: { type: "number" }, minItems: 2, maxItems: 2 },
    qd: { type: "array", items: { type: "number" }, minItems: 2, maxItems: 2 },
    y: { type: "array", items: { type: "number" }, minItems: 2, maxItems: 2 },
    tau: { type: "array", items: { type: "number" }, minItems: 2, maxItems: 2 },
    tau_cmd: { type: "array", items: { type: "number" }, minItems: 2, maxItems: 2 },
    e_c: { type: "number" },
    saturated: { type: "integer", format: "uint8", minimum: 0 },
  },
  required: ["cycle", "t", "q", "qd", "y", "tau", "tau_cmd", "e_c", "saturated"],
};
const vec3 = { type: "object", properties: { x: { type: "number" }, y: { type: "number" }, z: { type: "number" } }, required: ["x", "y", "z"] };
const tfSchema = {
  title: "foxglove.FrameTransforms",
  type: "object",
  properties: {
    transforms: {
      type: "array",
      items: {
        type: "object",
        properties: {
          timestamp: {
            type: "object",
            properties: { sec: { type: "integer", minimum: 0 }, nsec: { type: "integer", minimum: 0, maximum: 999999999 } },
            required: ["sec", "nsec"],
          },
          parent_frame_id: { type: "string" },
          child_frame_id: { type: "string" },
          translation: vec3,
          rotation: {
            type: "object",
            properties: { x: { type: "number" }, y: { type: "number" }, z: { type: "number" }, w: { type: "number" } },
            required: ["x", "y", "z", "w"],
          },
        },
        required: ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
      },
    },
  },
  required: ["transforms"],
};
const timingSchema = { type: "object", properties: { cycle: { type: "integer" } }, required: ["cycle"] };

const server = new FoxgloveServer({ name: "mock gateway", capabilities: [] });
// The channels of one trial: each trial advertises its own, as the gateway does.
const advertiseAll = () => ({
  control: server.addChannel({ topic: "/control", encoding: "json", schemaName: "ControlRecord", schemaEncoding: "jsonschema", schema: JSON.stringify(controlSchema) }),
  timing: server.addChannel({ topic: "/timing", encoding: "json", schemaName: "TimingRecord", schemaEncoding: "jsonschema", schema: JSON.stringify(timingSchema) }),
  events: server.addChannel({ topic: "/events", encoding: "json", schemaName: "Event", schemaEncoding: "jsonschema", schema: "{}" }),
  tf: server.addChannel({ topic: "/tf", encoding: "json", schemaName: "foxglove.FrameTransforms", schemaEncoding: "jsonschema", schema: JSON.stringify(tfSchema) }),
  scene: server.addChannel({ topic: "/scene", encoding: "json", schemaName: "foxglove.SceneUpdate", schemaEncoding: "jsonschema", schema: "{}" }),
});
let ch = advertiseAll();
let channelIds = new Set(Object.values(ch));

const wss = new WebSocketServer({
  host: "127.0.0.1",
  port,
  handleProtocols: (protocols) => SUPPORTED(protocols),
});
function SUPPORTED(protocols) {
  for (const p of protocols) if (SUBPROTOCOLS.includes(p)) return p;
  return false;
}

// Each client reaches FoxgloveServer through a filter that applies the
// gateway's rules: a misbehaving client gets an error status and is closed; a
// subscription to an unknown channel gets an error status and is dropped.
wss.on("connection", (ws, req) => {
  const name = `${req.socket.remoteAddress}:${req.socket.remotePort}`;
  const proxy = {
    binaryType: "arraybuffer",
    protocol: ws.protocol,
    send: (d) => ws.readyState === ws.OPEN && ws.send(d),
    close: () => ws.close(),
    onmessage: null,
    onclose: null,
  };
  const reject = (code, why) => {
    process.stderr.write(`mock: live: client ${name}: ${why}; closed\n`);
    ws.send(JSON.stringify({ op: "status", level: 2, message: why }));
    ws.close(code, why.slice(0, 100));
  };
  ws.on("message", (data, isBinary) => {
    if (isBinary) return reject(1003, "binary messages are not accepted (watch-only server)");
    let msg;
    try {
      msg = JSON.parse(data.toString());
    } catch {
      return reject(1003, "message is not JSON");
    }
    if (msg.op === "subscribe") {
      const ok = [];
      for (const s of msg.subscriptions ?? []) {
        if (channelIds.has(s.channelId)) ok.push(s);
        else ws.send(JSON.stringify({ op: "status", level: 2, message: `unknown channel ${s.channelId}` }));
      }
      if (ok.length) proxy.onmessage?.({ data: JSON.stringify({ ...msg, subscriptions: ok }) });
      return;
    }
    if (msg.op === "unsubscribe") return proxy.onmessage?.({ data: data.toString() });
    reject(1008, `op ${JSON.stringify(msg.op)} is not supported (watch-only server)`);
  });
  ws.on("close", (code, reason) => proxy.onclose?.({ code, reason: reason.toString(), wasClean: true }));
  server.handleConnection(proxy, name);
});
server.on("error", (e) => process.stderr.write(`mock: live: ${e.message}\n`));

wss.on("listening", () => {
  process.stderr.write(`mock: live view: ws://127.0.0.1:${wss.address().port} (${seconds} s, every ${n} cycles)\n`);
  run();
});

const enc = (o) => new TextEncoder().encode(JSON.stringify(o));
const rot = (a) => ({ x: 0, y: 0, z: Math.sin(a / 2), w: Math.cos(a / 2) });

async function trial(k) {
  if (k > 0) {
    for (const id of channelIds) server.removeChannel(id);
    ch = advertiseAll();
    channelIds = new Set(Object.values(ch));
  }
  const records = [];
  const total = Math.round(seconds * 1000);
  const start = performance.now();
  let cycle = 0;
  let lastScene = -Infinity;
  // Each trial's arm moves differently, so a part of a stream names its trial.
  const q0 = 0.3 + 0.1 * k;
  while (cycle < total) {
    // Catch up with the wall clock at 1 kHz, one batch per timer tick.
    const due = Math.min(total, Math.floor(performance.now() - start) + 1);
    for (; cycle < due; cycle++) {
      const t = cycle * 0.001;
      const q = [q0 + 0.5 * Math.sin(2 * t) + 1e-17 * cycle, -1.1 + 0.25 * Math.cos(3 * t) / 3];
      records.push([cycle, t, q[0], q[1]]);
      const ts = BigInt(Math.trunc(t * 1e9));
      if (cycle % n === 0) {
        server.sendMessage(ch.control, ts, enc({ cycle, t, q, qd: [0, 0], y: [0, 0], tau: [0, 0], tau_cmd: [0, 0], e_c: 0, saturated: 0 }));
        server.sendMessage(ch.timing, ts, enc({ cycle }));
        const stamp = { sec: Number(ts / 1000000000n), nsec: Number(ts % 1000000000n) };
        server.sendMessage(ch.tf, ts, enc({
          transforms: [
            { timestamp: stamp, parent_frame_id: "base", child_frame_id: "link1", translation: { x: 0, y: 0, z: 0 }, rotation: rot(q[0]) },
            { timestamp: stamp, parent_frame_id: "link1", child_frame_id: "link2", translation: { x: l1, y: 0, z: 0 }, rotation: rot(q[1]) },
            { timestamp: stamp, parent_frame_id: "link2", child_frame_id: "tip", translation: { x: l2, y: 0, z: 0 }, rotation: { x: 0, y: 0, z: 0, w: 1 } },
          ],
        }));
      }
      if (t - lastScene >= 0.05) {
        lastScene = t;
        server.sendMessage(ch.scene, ts, enc({ entities: [] }));
      }
    }
    await new Promise((r) => setTimeout(r, 1));
  }
  return records;
}

async function run() {
  let records = [];
  for (let k = 0; k < trials; k++) records = await trial(k);
  if (logFile) {
    const fs = await import("node:fs");
    fs.writeFileSync(logFile, JSON.stringify(records));
  }
  for (const c of wss.clients) c.close(1001, "trial over");
  wss.close();
  setTimeout(() => process.exit(0), 200);
}
