//! The MCAP sink: the trial log file.
//!
//! JSON messages with `jsonschema` schemas derived from the record types; zstd
//! chunks of at most 256 KiB, and a chunk is closed and flushed to the file at least
//! once a second, so a killed trial loses at most about a second.
//!
//! Beside the records, the arm's view in Foxglove's own schemas ([`crate::view`]):
//! `/tf` every [`TF_EVERY`] cycles and `/scene` every [`SCENE_EVERY`], so that the
//! log opened in Foxglove shows the arm in 3D as the live view did.

use super::{Sink, SinkStats, TrialInfo, TrialSink};
use crate::log::{schema, CanRecord, EventRecord, LogItem, TimingRecord};
use crate::record::ControlRecord;
use crate::trial_clock::TrialStart;
use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Largest chunk, bytes.
pub const CHUNK_BYTES: u64 = 256 * 1024;
/// Longest time between chunk flushes.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// The channels, in the order of [`super::LogStats::messages`], then the view's.
const TOPICS: [&str; 7] = ["/control", "/timing", "/can", "/events", crate::view::TF, crate::view::SCENE, "/truth"];

/// `/tf` in the log: every 10th cycle, 100 Hz at the paper's period (a 3D view
/// needs no more; every cycle would double the log).
pub const TF_EVERY: u64 = 10;
/// `/scene` in the log: every 100th cycle (a multiple of [`TF_EVERY`], so each
/// scene has the transforms of its own cycle).
pub const SCENE_EVERY: u64 = 100;

/// The name of the metadata record that says where trial time 0 lies.
pub const CLOCK_METADATA: &str = "clock";

/// The `clock` metadata: the start in UTC and in ns since the epoch, the host's
/// CLOCK_MONOTONIC then, and what trial time follows.
pub fn clock_metadata(s: &TrialStart) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("start_time_utc".into(), s.utc());
    m.insert("start_unix_ns".into(), s.unix_ns.to_string());
    m.insert("start_monotonic_ns".into(), s.monotonic_ns.to_string());
    m.insert(
        "time_base".into(),
        if s.wall_clock {
            "wall: trial time is CLOCK_MONOTONIC since the start; log_time = start_unix_ns + trial time"
        } else {
            "lockstep: trial time is the cycle count times the period; log_time = start_unix_ns + trial time"
        }
        .into(),
    );
    m
}

/// Writes a trial's records to one MCAP file.
pub struct McapSink<R> {
    w: Writer<BufWriter<File>>,
    channels: [u16; 7],
    seq: [u32; 7],
    view: Option<crate::view::ArmView>,
    start: TrialStart,
    buf: Vec<u8>,
    last_flush: Instant,
    timed_flushes: u64,
    path: PathBuf,
    record: PhantomData<fn(R)>,
}

impl<R: Serialize + JsonSchema> McapSink<R> {
    /// Create `path`, with the channels and the `trial` metadata (config, versions),
    /// sealed with its checksum.
    /// `view`: the arm's view to log beside the records (None: records only).
    pub fn create(
        path: &Path,
        metadata: &BTreeMap<String, String>,
        view: Option<crate::view::ArmView>,
    ) -> Result<McapSink<R>, String> {
        let at = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
        let f = File::create(path).map_err(|e| at(&e))?;
        let opts = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Level 1: the logs are mostly repeated JSON keys, which the fastest level
            // already takes to ~1/4; higher levels cost the logger CPU for little.
            .compression_level(1)
            // Compress in the logger thread itself: zstd's worker threads would be
            // unpinned threads competing with the control thread for its CPU.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(format!("servo-gateway {}", env!("CARGO_PKG_VERSION")));
        let mut w = opts.create(BufWriter::new(f)).map_err(|e| at(&e))?;
        let schemas = [
            ("ControlRecord", schema::of::<ControlRecord<R>>()),
            ("TimingRecord", schema::of::<TimingRecord>()),
            ("CanRecord", schema::of::<CanRecord>()),
            ("Event", schema::of::<EventRecord>()),
            (live::foxglove::FRAME_TRANSFORMS, live::foxglove::schema_of::<live::foxglove::FrameTransforms>()),
            (live::foxglove::SCENE_UPDATE, live::foxglove::schema_of::<live::foxglove::SceneUpdate>()),
            ("TruthRecord", schema::of::<crate::log::TruthRecord>()),
        ];
        let mut channels = [0u16; 7];
        for (k, (name, s)) in schemas.iter().enumerate() {
            let sid = w.add_schema(name, "jsonschema", s.as_bytes()).map_err(|e| at(&e))?;
            channels[k] = w.add_channel(sid, TOPICS[k], "json", &BTreeMap::new()).map_err(|e| at(&e))?;
        }
        // Sealed: the record lies outside every chunk, so no MCAP CRC covers it until
        // the file is finished (see `log::checksum`).
        let sealed = crate::log::checksum::seal(metadata);
        w.write_metadata(&Metadata { name: "trial".into(), metadata: sealed }).map_err(|e| at(&e))?;
        Ok(McapSink {
            w,
            channels,
            seq: [0; 7],
            view,
            start: TrialStart::default(),
            buf: Vec::with_capacity(1024),
            last_flush: Instant::now(),
            timed_flushes: 0,
            path: path.to_path_buf(),
            record: PhantomData,
        })
    }
}

/// No settings: the log file is the trial's.
impl<R> super::SinkSettings for McapSink<R> {}

impl<R: Serialize + JsonSchema + Send + 'static> TrialSink<R> for McapSink<R> {
    /// Every trial writes its log.
    fn for_trial(t: &TrialInfo<'_>) -> Result<Option<Self>, String> {
        McapSink::create(t.log_path, t.metadata, Some(crate::view::ArmView::of(t.arm, t.contour))).map(Some)
    }
}

impl<R> McapSink<R> {
    /// Trial time 0 is known: stamp on it from now on, and record it as the
    /// `clock` metadata (sealed like `trial`).
    fn start(&mut self, s: TrialStart) -> Result<(), String> {
        self.start = s;
        if let Some(v) = self.view.as_mut() {
            v.set_start(s);
        }
        let sealed = crate::log::checksum::seal(&clock_metadata(&s));
        self.w
            .write_metadata(&Metadata { name: CLOCK_METADATA.into(), metadata: sealed })
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// The view's messages for record `r`, on their cycles.
    fn view_messages<C: Serialize>(
        &mut self,
        view: &crate::view::ArmView,
        r: &ControlRecord<C>,
        ns: u64,
    ) -> Result<(), String> {
        if r.cycle.is_multiple_of(TF_EVERY) {
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &view.transforms(r)).map_err(|e| e.to_string())?;
            self.put(4, ns)?;
        }
        if r.cycle.is_multiple_of(SCENE_EVERY) {
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &view.scene(r)).map_err(|e| e.to_string())?;
            self.put(5, ns)?;
        }
        Ok(())
    }

    /// Write `self.buf` as the next message of channel `k`.
    fn put(&mut self, k: usize, ns: u64) -> Result<(), String> {
        let header = MessageHeader { channel_id: self.channels[k], sequence: self.seq[k], log_time: ns, publish_time: ns };
        self.seq[k] = self.seq[k].wrapping_add(1);
        self.w.write_to_known_channel(&header, &self.buf).map_err(|e| format!("{}: {e}", self.path.display()))
    }
}

impl<R: Serialize + JsonSchema> Sink<R> for McapSink<R> {
    fn name(&self) -> &'static str {
        "mcap"
    }

    fn write(&mut self, item: &LogItem<R>) -> Result<(), String> {
        self.buf.clear();
        let (k, r) = match item {
            LogItem::Control(r) => (0, serde_json::to_writer(&mut self.buf, r)),
            LogItem::Timing(r) => (1, serde_json::to_writer(&mut self.buf, r)),
            LogItem::Can(r) => (2, serde_json::to_writer(&mut self.buf, r)),
            LogItem::Event(r) => (3, serde_json::to_writer(&mut self.buf, r)),
            LogItem::Truth(r) => (6, serde_json::to_writer(&mut self.buf, r)),
            LogItem::Start(s) => return self.start(*s),
        };
        r.map_err(|e| e.to_string())?;
        let ns = self.start.log_time_ns(item.t());
        self.put(k, ns)?;
        if let LogItem::Control(r) = item {
            if let Some(mut view) = self.view.take() {
                view.observe(r);
                let written = self.view_messages(&view, r, ns);
                self.view = Some(view);
                written?;
            }
        }
        Ok(())
    }

    fn tick(&mut self) -> Result<(), String> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.w.flush().map_err(|e| format!("{}: {e}", self.path.display()))?;
            self.timed_flushes += 1;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<SinkStats, String> {
        self.w.finish().map_err(|e| format!("{}: {e}", self.path.display()))?;
        let McapSink { w, path, timed_flushes, .. } = *self;
        drop(w);
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        Ok(SinkStats { name: "mcap", bytes, timed_flushes })
    }
}
