//! `sim_drive --live`: the plant's truth served to Foxglove while it runs, on
//! the same kind of watch-only server as the gateway's live view and with the
//! same arm topics (`/tf`, `/scene`), so one layout shows either: the gateway's
//! view is what the controller measured, this one what the arm really did.
//!
//! The serve loop hands each cycle's [`TruthRecord`] to a ring and never waits;
//! a thread of its own decimates, encodes and publishes. `/truth` carries the
//! record itself (true angles, velocities, friction state, torque).

use crate::emulator::TruthRecord;
use live::arm_view::{self, colors, Links, Trail};
use live::foxglove::{self as fx, FrameTransforms, SceneUpdate};
use live::{ChannelSpec, Config, Server};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Records the ring holds: a second at 1 kHz while the publisher is away.
const RING: usize = 1024;
/// The highest `/scene` rate, Hz (the gateway's too).
const SCENE_HZ: f64 = 20.0;

/// The running truth view: the ring's producer end and the publisher thread.
pub struct TruthView {
    ring: rtrb::Producer<TruthRecord>,
    dropped: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    addr: SocketAddr,
}

impl TruthView {
    /// Serve on `addr` every `every`-th cycle's truth of an arm with `links`, at
    /// control period `period`.
    pub fn start(addr: SocketAddr, every: u64, period: f64, links: Links) -> Result<TruthView, String> {
        let server = Server::start(Config::new(addr, "sim_drive (plant truth)", "sim_drive"))?;
        let addr = server.local_addr();
        let (ring, mut rx) = rtrb::RingBuffer::<TruthRecord>::new(RING);
        let done = Arc::new(AtomicBool::new(false));
        let d = done.clone();
        let every = every.max(1);
        let scene_every = ((1.0 / (SCENE_HZ * period)).ceil() as u64).div_ceil(every).max(1) * every;
        let thread = std::thread::Builder::new()
            .name("truth-view".into())
            .spawn(move || {
                let json = |t: &str, n: &str, s: String| server.advertise(ChannelSpec::json(t, n, s));
                let truth_ch = json("/truth", "TruthRecord", truth_schema());
                let tf_ch = json("/tf", fx::FRAME_TRANSFORMS, fx::schema_of::<FrameTransforms>());
                let scene_ch = json("/scene", fx::SCENE_UPDATE, fx::schema_of::<SceneUpdate>());
                let mut trail = Trail::new(4.0, 0.01);
                let mut buf = Vec::with_capacity(2048);
                loop {
                    let finishing = d.load(Ordering::Acquire);
                    while let Ok(r) = rx.pop() {
                        let ns = (r.t.max(0.0) * 1e9) as u64;
                        trail.push(r.t, links.tip(r.q));
                        if r.sync % every == 0 {
                            buf.clear();
                            if serde_json::to_writer(&mut buf, &r).is_ok() {
                                server.publish(truth_ch, ns, &buf);
                            }
                            buf.clear();
                            if serde_json::to_writer(&mut buf, &arm_view::transforms(ns, r.q, &links)).is_ok() {
                                server.publish(tf_ch, ns, &buf);
                            }
                        }
                        if r.sync % scene_every == 0 && server.subscribed(scene_ch) {
                            let width = 0.006 * (links.l1 + links.l2);
                            let scene = SceneUpdate {
                                deletions: vec![],
                                entities: vec![
                                    arm_view::link(ns, "link1", links.l1, &links),
                                    arm_view::link(ns, "link2", links.l2, &links),
                                    arm_view::polyline(ns, "trail", &trail.points(), false, width, colors::TRAIL),
                                ],
                            };
                            buf.clear();
                            if serde_json::to_writer(&mut buf, &scene).is_ok() {
                                server.publish(scene_ch, ns, &buf);
                            }
                        }
                    }
                    if finishing {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
                let st = server.stats();
                if st.accepted > 0 {
                    eprintln!(
                        "sim_drive: live: {} viewer(s) served, {} messages dropped at their queues",
                        st.accepted,
                        st.dropped()
                    );
                }
            })
            .map_err(|e| format!("cannot start the truth view's thread: {e}"))?;
        Ok(TruthView { ring, dropped: Arc::new(AtomicU64::new(0)), done, thread: Some(thread), addr })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Hand over one cycle's truth; never waits (a full ring drops it, counted).
    pub fn push(&mut self, r: &TruthRecord) {
        if self.ring.push(*r).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records the ring could not take.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for TruthView {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `/truth`'s JSON schema, written out: the record's fields and units.
fn truth_schema() -> String {
    let arr = |what: &str| serde_json::json!({"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2, "description": what});
    serde_json::json!({
        "title": "TruthRecord",
        "description": "The plant's truth at one cycle: what the emulated arm really did.",
        "type": "object",
        "properties": {
            "sync": {"type": "integer", "description": "Cycle number (1 = first)"},
            "t": {"type": "number", "description": "Simulated time, s"},
            "q": arr("True angles, rad"),
            "qd": arr("True velocities, rad/s"),
            "z": arr("Friction state z"),
            "tau": arr("Torque acting for the coming period, N·m"),
            "counts": {"type": "array", "items": {"type": "integer"}, "minItems": 2, "maxItems": 2, "description": "Encoder counts"},
            "disturbances": {"type": "integer", "description": "The [[disturbances]] acting: bit i for entry i"},
            "f_ext": arr("Force on the tip from outside (tip forces, a hand holding it), N, base frame"),
            "tau_ext": arr("Joint torques from outside the motors (J^T f_ext, a blocked joint's obstacle), N·m"),
            "mono_ns": {"type": "integer", "description": "Host CLOCK_MONOTONIC when the cycle began in the emulator (the SYNC's end of frame), ns"},
            "applied_mono_ns": {"type": "array", "items": {"type": "integer"}, "minItems": 2, "maxItems": 2, "description": "Per joint, when the torque in tau took effect, CLOCK_MONOTONIC ns (0: no command yet)"},
            "late_frames": {"type": "integer", "description": "Frames the modelled wire delivered more than a period after they were ready, so far"},
            "bus_load_percent": {"type": "number", "description": "The modelled wire's load so far, %"}
        },
        "required": ["sync", "t", "q", "qd", "z", "tau", "counts", "disturbances", "f_ext", "tau_ext", "mono_ns", "applied_mono_ns", "late_frames", "bus_load_percent"]
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written-out schema names every field the record serialises.
    #[test]
    fn the_truth_schema_matches_the_record() {
        let schema: serde_json::Value = serde_json::from_str(&truth_schema()).unwrap();
        let record = serde_json::to_value(TruthRecord::default()).unwrap();
        let fields: Vec<&String> = record.as_object().unwrap().keys().collect();
        let props = schema["properties"].as_object().unwrap();
        assert_eq!(props.len(), fields.len());
        for f in fields {
            assert!(props.contains_key(f), "{f} not in the schema");
        }
    }
}
