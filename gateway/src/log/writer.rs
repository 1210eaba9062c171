//! The logger thread: drains the ring into an MCAP file.
//!
//! zstd chunks of at most 256 KiB, and a chunk is closed and flushed to the file at
//! least once a second, so a killed trial loses at most about a second.

use super::items::LogItem;
use super::schema;
use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Largest chunk, bytes.
pub const CHUNK_BYTES: u64 = 256 * 1024;
/// Longest time between chunk flushes.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// What the logger wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LogStats {
    /// Messages per channel: control, timing, can, events.
    pub messages: [u64; 4],
    /// Chunks flushed because a second passed.
    pub timed_flushes: u64,
    /// File size at the end, bytes.
    pub bytes: u64,
    /// CPU time the logger thread used, s (its share of the trial is the logging
    /// cost a host pays beside the control thread).
    pub cpu_seconds: f64,
}

/// Channel ids in the file.
struct Channels {
    control: u16,
    timing: u16,
    can: u16,
    events: u16,
}

fn open(path: &Path, metadata: &BTreeMap<String, String>) -> Result<(Writer<BufWriter<File>>, Channels), String> {
    let f = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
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
    let mut w = opts.create(BufWriter::new(f)).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut ch = |topic: &str, name: &str, s: String| -> Result<u16, String> {
        let sid = w.add_schema(name, "jsonschema", s.as_bytes()).map_err(|e| e.to_string())?;
        w.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(|e| e.to_string())
    };
    let channels = Channels {
        control: ch("/control", "ControlRecord", schema::control())?,
        timing: ch("/timing", "TimingRecord", schema::timing())?,
        can: ch("/can", "CanRecord", schema::can())?,
        events: ch("/events", "Event", schema::events())?,
    };
    w.write_metadata(&Metadata { name: "trial".into(), metadata: metadata.clone() }).map_err(|e| e.to_string())?;
    Ok((w, channels))
}

/// A running logger thread.
pub struct Logger {
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<LogStats, String>>>,
    path: PathBuf,
}

impl Logger {
    /// Start writing `path` from `ring`; `metadata` (config, versions) goes in first.
    pub fn start(
        path: &Path,
        metadata: BTreeMap<String, String>,
        mut ring: rtrb::Consumer<LogItem>,
    ) -> Result<Logger, String> {
        let (mut w, ch) = open(path, &metadata)?;
        let done = Arc::new(AtomicBool::new(false));
        let d = done.clone();
        let p = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("logger".into())
            .spawn(move || {
                let mut stats = LogStats::default();
                let mut seq = [0u32; 4];
                let mut last_flush = Instant::now();
                let mut buf = Vec::with_capacity(1024);
                loop {
                    let finishing = d.load(Ordering::Acquire);
                    let mut n = 0;
                    while let Ok(item) = ring.pop() {
                        n += 1;
                        buf.clear();
                        let (k, chan, t) = match &item {
                            LogItem::Control(r) => (0, ch.control, serde_json::to_writer(&mut buf, r).map(|_| r.t)),
                            LogItem::Timing(r) => (1, ch.timing, serde_json::to_writer(&mut buf, r).map(|_| r.t)),
                            LogItem::Can(r) => (2, ch.can, serde_json::to_writer(&mut buf, r).map(|_| r.t)),
                            LogItem::Event(t, e) => {
                                let v = serde_json::to_value(e).map(|mut v| {
                                    v["t"] = serde_json::json!(t);
                                    v
                                });
                                (3, ch.events, v.and_then(|v| serde_json::to_writer(&mut buf, &v)).map(|_| *t))
                            }
                        };
                        let t = t.map_err(|e| e.to_string())?;
                        let ns = (t.max(0.0) * 1e9) as u64;
                        let header =
                            MessageHeader { channel_id: chan, sequence: seq[k], log_time: ns, publish_time: ns };
                        seq[k] = seq[k].wrapping_add(1);
                        w.write_to_known_channel(&header, &buf).map_err(|e| format!("{}: {e}", p.display()))?;
                        stats.messages[k] += 1;
                        if n % 4096 == 0 && last_flush.elapsed() >= FLUSH_EVERY {
                            break;
                        }
                    }
                    if last_flush.elapsed() >= FLUSH_EVERY {
                        w.flush().map_err(|e| format!("{}: {e}", p.display()))?;
                        stats.timed_flushes += 1;
                        last_flush = Instant::now();
                    }
                    if finishing && ring.is_empty() {
                        break;
                    }
                    if n == 0 {
                        std::thread::sleep(Duration::from_millis(2));
                    }
                }
                w.finish().map_err(|e| format!("{}: {e}", p.display()))?;
                drop(w);
                stats.cpu_seconds = crate::rt::thread_cpu_ns() as f64 * 1e-9;
                stats.bytes = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
                Ok(stats)
            })
            .map_err(|e| e.to_string())?;
        Ok(Logger { done, thread: Some(thread), path: path.to_path_buf() })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Drain what is left, write the summary and close the file.
    pub fn finish(mut self) -> Result<LogStats, String> {
        self.done.store(true, Ordering::Release);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err("logger thread panicked".into()),
            None => Err("logger already finished".into()),
        }
    }
}
