//! The live sink: the trial served to Foxglove while it runs, over Foxglove's
//! WebSocket protocol ([`live::Server`]).
//!
//! It runs in the logger thread like every sink, so the control thread never
//! waits for it: a viewer that cannot keep up loses messages at its own queue,
//! counted, and the loop and the other viewers do not notice. Channels: the log's
//! `/control`, `/timing` and `/events`, and the arm's `/tf` and `/scene`
//! ([`crate::view`]), with the same schemas and timestamps as in the MCAP file, so
//! a layout made on the live view works on the log and back. The per-cycle
//! channels go out at `rate_hz` (decimated by cycle number); `/scene` at most
//! [`SCENE_HZ`]; every event. `/can` is in the log only.
//!
//! Settings: `[sinks.live]` (`gateway trial --live [ADDR] --live-rate HZ|all` writes
//! it): `addr` (loopback unless another address is named; then a warning),
//! `rate_hz` (a number, or `"all"`), `max_clients`, `queue` (messages per client).
//! One server serves every trial of the process (both loops of `gateway trial`):
//! a viewer stays connected from one trial to the next, and sees the channels
//! advertised anew for each.

use super::{Sink, SinkStats, TrialInfo, TrialSink};
use crate::log::{schema, EventRecord, LogItem, TimingRecord};
use crate::record::ControlRecord;
use crate::trial_clock::TrialStart;
use crate::view::{self, ArmView};
use live::foxglove::{self as fx, FrameTransforms, SceneUpdate};
use live::{ChannelId, ChannelSpec, Config, Server};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::marker::PhantomData;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

pub use live::DEFAULT_ADDR;
/// The default rate of the per-cycle channels, Hz: smooth plots, a tenth of the
/// data.
pub const DEFAULT_RATE_HZ: f64 = 100.0;
/// The highest rate of `/scene`, Hz: a whole scene (contour, trail, arrows) is
/// tens of kilobytes, and a 3D view needs no more.
pub const SCENE_HZ: f64 = 20.0;

/// `[sinks.live]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LiveSettings {
    /// Where to listen: `host:port`, or a port alone (on 127.0.0.1).
    #[serde(default = "default_addr")]
    pub addr: String,
    /// Rate of `/control`, `/timing` and `/tf`: Hz, or `"all"` (every cycle).
    #[serde(default)]
    pub rate_hz: Rate,
    /// Most viewers at once.
    #[serde(default = "default_max_clients")]
    pub max_clients: usize,
    /// Messages queued per viewer before its newest are dropped.
    #[serde(default = "default_queue")]
    pub queue: usize,
}

fn default_addr() -> String {
    DEFAULT_ADDR.into()
}
fn default_max_clients() -> usize {
    8
}
fn default_queue() -> usize {
    4096
}

/// A live rate: Hz, or every cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum Rate {
    /// Hz.
    Hz(f64),
    /// `"all"`: every cycle.
    Every(AllCycles),
}

/// The word `all`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum AllCycles {
    /// Every cycle.
    All,
}

impl Default for Rate {
    fn default() -> Self {
        Rate::Hz(DEFAULT_RATE_HZ)
    }
}

impl Rate {
    /// From the command line: `all` or a number of Hz.
    pub fn parse(s: &str) -> Result<Rate, String> {
        match s {
            "all" => Ok(Rate::Every(AllCycles::All)),
            _ => s.parse::<f64>().map(Rate::Hz).map_err(|_| format!("`{s}`: a rate in Hz, or `all`")),
        }
    }

    /// Send every how many cycles, at control period `period`; an error names
    /// the field.
    pub fn every(self, period: f64) -> Result<u64, String> {
        match self {
            Rate::Every(_) => Ok(1),
            Rate::Hz(hz) if hz.is_finite() && hz > 0.0 && hz <= 1.0 / period * (1.0 + 1e-9) => {
                Ok(((1.0 / (hz * period)).round() as u64).max(1))
            }
            Rate::Hz(hz) => Err(format!(
                "sinks.live.rate_hz: {hz} Hz: expected above 0 and at most the control rate, {} Hz (or \"all\")",
                1.0 / period
            )),
        }
    }
}

impl LiveSettings {
    /// The socket address: `host:port`, or a port on loopback.
    pub fn socket_addr(&self) -> Result<SocketAddr, String> {
        live::parse_addr(&self.addr).map_err(|e| format!("sinks.live.addr: {e}"))
    }
}

/// The process's servers, by the address asked for: each trial of the process
/// that asks for one address gets the one server.
static SERVERS: Mutex<Vec<(String, Arc<Server>)>> = Mutex::new(Vec::new());

fn server_for(s: &LiveSettings) -> Result<Arc<Server>, String> {
    let mut servers = SERVERS.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, srv)) = servers.iter().find(|(a, _)| *a == s.addr) {
        return Ok(srv.clone());
    }
    let mut cfg = Config::new(s.socket_addr()?, "servo gateway", "gateway");
    cfg.max_clients = s.max_clients.max(1);
    cfg.queue = s.queue.max(1);
    let srv = Arc::new(Server::start(cfg)?);
    eprintln!(
        "gateway: live view: ws://{} (in Foxglove: Open connection → Foxglove WebSocket; watch only)",
        srv.local_addr()
    );
    servers.push((s.addr.clone(), srv.clone()));
    Ok(srv)
}

/// The figures of every live server of the process (viewers, what each was
/// sent and lost).
pub fn server_stats() -> Vec<live::ServerStats> {
    SERVERS.lock().unwrap_or_else(|e| e.into_inner()).iter().map(|(_, s)| s.stats()).collect()
}

/// Close every live server of the process: each viewer is told it goes away.
/// Called when the command's trials are over.
pub fn close_servers() {
    let servers = std::mem::take(&mut *SERVERS.lock().unwrap_or_else(|e| e.into_inner()));
    for (_, srv) in servers {
        let st = srv.stats();
        if st.accepted > 0 || st.refused > 0 {
            eprintln!(
                "gateway: live: {} viewer(s) served, {} refused, {} closed for what they sent, {} messages dropped at \
                 their queues",
                st.accepted,
                st.refused,
                st.closed_for_messages,
                st.dropped()
            );
        }
        drop(srv);
    }
}

/// Channels of one trial, in this order.
const TOPICS: [&str; 5] = ["/control", "/timing", "/events", view::TF, view::SCENE];

/// Serves one trial's records to the live server's viewers.
pub struct LiveSink<R> {
    server: Arc<Server>,
    channels: [ChannelId; 5],
    every: u64,
    scene_every: u64,
    view: ArmView,
    start: TrialStart,
    buf: Vec<u8>,
    record: PhantomData<fn(R)>,
}

impl<R> super::SinkSettings for LiveSink<R> {
    /// The table as [`LiveSettings`], its rate against the control rate, its
    /// address one the server can listen on.
    fn settings_problems(value: &toml::Value, period: f64) -> Vec<(String, String)> {
        let s: LiveSettings = match setup::read_as(value) {
            Ok(s) => s,
            Err(e) => return vec![(e.key, e.message)],
        };
        let mut out = Vec::new();
        let strip = |m: String, key: &str| m.strip_prefix(&format!("sinks.live.{key}: ")).map(str::to_string).unwrap_or(m);
        if let Err(m) = s.rate_hz.every(period) {
            out.push(("rate_hz".to_string(), strip(m, "rate_hz")));
        }
        if let Err(m) = s.socket_addr() {
            out.push(("addr".to_string(), strip(m, "addr")));
        }
        out
    }
}

impl<R: Serialize + JsonSchema + Send + 'static> TrialSink<R> for LiveSink<R> {
    /// Only when the set-up has `[sinks.live]`.
    fn for_trial(t: &TrialInfo<'_>) -> Result<Option<Self>, String> {
        let Some(v) = t.settings("live") else { return Ok(None) };
        let s: LiveSettings = v.clone().try_into().map_err(|e| format!("[sinks.live]: {e}"))?;
        let every = s.rate_hz.every(t.period)?;
        // /scene on cycles that also carry /tf, at most SCENE_HZ.
        let scene_min = (1.0 / (SCENE_HZ * t.period)).ceil() as u64;
        let scene_every = scene_min.div_ceil(every).max(1) * every;
        let server = server_for(&s)?;
        let schemas = [
            ("ControlRecord", schema::of::<ControlRecord<R>>()),
            ("TimingRecord", schema::of::<TimingRecord>()),
            ("Event", schema::of::<EventRecord>()),
            (fx::FRAME_TRANSFORMS, fx::schema_of::<FrameTransforms>()),
            (fx::SCENE_UPDATE, fx::schema_of::<SceneUpdate>()),
        ];
        let channels = std::array::from_fn(|k| server.advertise(ChannelSpec::json(TOPICS[k], schemas[k].0, schemas[k].1.clone())));
        Ok(Some(LiveSink {
            server,
            channels,
            every,
            scene_every,
            view: ArmView::of(t.arm, t.contour),
            start: TrialStart::default(),
            buf: Vec::with_capacity(4096),
            record: PhantomData,
        }))
    }
}

impl<R> LiveSink<R> {
    /// Encode `value` and send it on channel `k`, if anyone listens.
    fn send<T: Serialize>(&mut self, k: usize, ns: u64, value: impl FnOnce(&ArmView) -> T) -> Result<(), String> {
        if !self.server.subscribed(self.channels[k]) {
            return Ok(());
        }
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &value(&self.view)).map_err(|e| e.to_string())?;
        self.server.publish(self.channels[k], ns, &self.buf);
        Ok(())
    }
}

impl<R: Serialize> Sink<R> for LiveSink<R> {
    fn name(&self) -> &'static str {
        "live"
    }

    fn write(&mut self, item: &LogItem<R>) -> Result<(), String> {
        let ns = self.start.log_time_ns(item.t());
        match item {
            LogItem::Start(s) => {
                self.start = *s;
                self.view.set_start(*s);
            }
            LogItem::Control(r) => {
                self.view.observe(r);
                if r.cycle.is_multiple_of(self.every) {
                    self.send(0, ns, |_| r)?;
                    self.send(3, ns, |v| v.transforms(r))?;
                }
                if r.cycle.is_multiple_of(self.scene_every) {
                    self.send(4, ns, |v| v.scene(r))?;
                }
            }
            LogItem::Timing(r) if r.cycle.is_multiple_of(self.every) => self.send(1, ns, |_| r)?,
            LogItem::Event(e) => self.send(2, ns, |_| e)?,
            LogItem::Timing(_) | LogItem::Can(_) | LogItem::Truth(_) => {}
        }
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<SinkStats, String> {
        for ch in self.channels {
            self.server.unadvertise(ch);
        }
        Ok(SinkStats { name: "live", bytes: 0, timed_flushes: 0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_become_cycle_steps_or_clear_errors() {
        assert_eq!(Rate::Hz(100.0).every(0.001), Ok(10));
        assert_eq!(Rate::parse("all").unwrap().every(0.001), Ok(1));
        assert_eq!(Rate::Hz(1000.0).every(0.001), Ok(1));
        let e = Rate::Hz(5000.0).every(0.001).unwrap_err();
        assert!(e.starts_with("sinks.live.rate_hz: 5000 Hz"), "{e}");
        assert!(Rate::Hz(0.0).every(0.001).is_err());
        assert!(Rate::parse("fast").is_err());
    }

    #[test]
    fn a_bad_address_names_the_field() {
        let s = LiveSettings { addr: "example:80".into(), rate_hz: Rate::default(), max_clients: 8, queue: 16 };
        assert!(s.socket_addr().unwrap_err().starts_with("sinks.live.addr: `example:80`"));
    }

    #[test]
    fn the_settings_table_reads_both_rate_forms() {
        let t: LiveSettings = toml::from_str("rate_hz = \"all\"").unwrap();
        assert_eq!(t.rate_hz, Rate::Every(AllCycles::All));
        let t: LiveSettings = toml::from_str("rate_hz = 50").unwrap();
        assert_eq!(t.rate_hz.every(0.001), Ok(20));
        assert_eq!(t.addr, DEFAULT_ADDR);
    }
}
