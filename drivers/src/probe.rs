//! A read-only scan of a CANopen bus: which node ids answer, who they are and
//! what state they are in, before any master touches them.
//!
//! Sans-IO like the master: frames and [`Instant`]s in, frames out
//! ([`Prober::handle_frame`], [`Prober::handle_timeout`], [`Prober::poll_frame`],
//! [`Prober::next_deadline`]). For each node id it uploads 0x1000 device type
//! (CiA 301 7.5.2) with a short timeout, several nodes in flight at once; a node
//! that answers is then read for its identity (0x1018 sub 1..4), its name (0x1008,
//! a segmented upload, CiA 301 7.2.4.3), its CiA 402 supported drive modes
//! (0x6502) and statusword (0x6041), and any extra [`Check`]s the caller gives
//! for it. Heartbeats and boot-ups (0x700 + node, CiA 301 7.2.8.3.2) heard during
//! the listening window give each node's NMT state.
//!
//! The scan only ever sends SDO upload requests, upload-segment requests and
//! the aborts of its own transfers: no SDO download and no NMT command, so it
//! changes nothing on a bus where drives may be running. An abort or a timeout
//! of one read is recorded in the node's report, never fatal.

use crate::canopen::cob;
use crate::canopen::heartbeat;
use crate::canopen::nmt::NmtState;
use crate::canopen::sdo::{abort_frame, AbortCode, SdoClient, SdoDone, SdoError};
use crate::cia402::State;
use crate::time::{Duration, Instant};
use crate::Frame;
use serde::Serialize;
use std::collections::VecDeque;

/// The longest value the scan uploads, bytes: a device name is tens of bytes.
pub const MAX_UPLOAD_BYTES: usize = 1024;

/// How a scan runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeConfig {
    /// Node ids to scan (1..=127; others are ignored).
    pub nodes: Vec<u8>,
    /// SDO reply timeout of every read. A node that does not answer 0x1000 in
    /// this time is taken as absent: short, since most ids of a bus are empty.
    pub sdo_timeout: Duration,
    /// Nodes whose reads are in progress at once.
    pub in_flight: usize,
    /// How long the scan listens for heartbeats, from its start: long enough
    /// for the slowest producer time in use (0x1017) to show every node once.
    pub listen: Duration,
}

impl Default for ProbeConfig {
    /// Nodes 1..=127, 20 ms SDO timeout, 16 nodes in flight (a full scan of
    /// empty ids takes 8 × 20 ms), 1.5 s of listening.
    fn default() -> ProbeConfig {
        ProbeConfig {
            nodes: (1..=127).collect(),
            sdo_timeout: Duration::from_millis(20),
            in_flight: 16,
            listen: Duration::from_millis(1500),
        }
    }
}

/// One extra upload a caller wants of a node: what a configured drive's set-up
/// needs, to know before the set-up whether the drive has it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Check {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// What the object is, for the report.
    pub label: String,
}

impl Check {
    /// A check of `index:sub` called `label`.
    pub fn new(index: u16, sub: u8, label: impl Into<String>) -> Check {
        Check { index, sub, label: label.into() }
    }

    /// `0x1006`, or `0x1018:1` for a sub-index other than 0.
    pub fn object(&self) -> String {
        object_name(self.index, self.sub)
    }
}

fn object_name(index: u16, sub: u8) -> String {
    if sub == 0 {
        format!("0x{index:04X}")
    } else {
        format!("0x{index:04X}:{sub}")
    }
}

/// How one upload ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum ReadOutcome {
    /// The value's bytes, little-endian as on the bus, in hex.
    Value {
        /// E.g. `92010200` for 0x00020192.
        hex: String,
    },
    /// The node has no such object or sub-index (abort 0x06020000 or 0x06090011).
    Absent {
        /// The abort code and its meaning.
        abort: String,
    },
    /// Any other abort (CiA 301 Table 22).
    Aborted {
        /// The abort code and its meaning.
        abort: String,
    },
    /// No reply within the SDO timeout.
    TimedOut,
    /// A reply that does not fit the transfer.
    Protocol {
        /// The reply, candump form.
        frame: String,
    },
}

/// One upload and its outcome.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Read {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// What was read.
    pub label: String,
    /// How it ended.
    #[serde(flatten)]
    pub outcome: ReadOutcome,
}

impl Read {
    /// `0x1006`, or `0x1018:1` for a sub-index other than 0.
    pub fn object(&self) -> String {
        object_name(self.index, self.sub)
    }

    /// The note of a read that did not give a value: `"<label> 0x6502 absent"`,
    /// `"<label> 0x6041: abort …"`, `"<label> 0x1008 timed out"`; `None` for a value.
    pub fn note(&self) -> Option<String> {
        let what = format!("{} {}", self.label, self.object());
        match &self.outcome {
            ReadOutcome::Value { .. } => None,
            ReadOutcome::Absent { .. } => Some(format!("{what} absent")),
            ReadOutcome::Aborted { abort } => Some(format!("{what}: abort {abort}")),
            ReadOutcome::TimedOut => Some(format!("{what} timed out")),
            ReadOutcome::Protocol { frame } => Some(format!("{what}: unexpected reply {frame}")),
        }
    }

    fn bytes(&self) -> Option<Vec<u8>> {
        match &self.outcome {
            ReadOutcome::Value { hex } => {
                (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).ok()).collect()
            }
            _ => None,
        }
    }
}

/// What the scan found out about one node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct NodeReport {
    /// Node id.
    pub node: u8,
    /// True when the node answered an SDO request (with a value or an abort).
    pub answered: bool,
    /// 0x1000 device type.
    pub device_type: Option<u32>,
    /// The device type in words: `CiA 402 servo drive`, `CiA 401`, ….
    pub profile: Option<String>,
    /// 0x1018:1 vendor-ID.
    pub vendor_id: Option<u32>,
    /// The vendor's name, when the scan knows the vendor-ID.
    pub vendor: Option<&'static str>,
    /// 0x1018:2 product code.
    pub product_code: Option<u32>,
    /// 0x1018:3 revision number.
    pub revision: Option<u32>,
    /// 0x1018:4 serial number.
    pub serial: Option<u32>,
    /// 0x1008 manufacturer device name.
    pub name: Option<String>,
    /// 0x6502 supported drive modes.
    pub supported_modes: Option<u32>,
    /// The modes of 0x6502, by their CiA 402 abbreviations.
    pub modes: Vec<&'static str>,
    /// 0x6041 statusword.
    pub statusword: Option<u16>,
    /// The CiA 402 power state the statusword shows.
    pub power_state: Option<&'static str>,
    /// The last NMT state a heartbeat reported.
    pub nmt_state: Option<&'static str>,
    /// True when the node sent a boot-up message during the scan.
    pub boot_up_seen: bool,
    /// Every standard read, in order.
    pub reads: Vec<Read>,
    /// The caller's extra checks, in order (their notes: [`NodeReport::check_notes`]).
    pub checks: Vec<Read>,
    /// What did not read among the standard reads, and malformed heartbeats, in words.
    pub notes: Vec<String>,
}

impl NodeReport {
    fn new(node: u8) -> NodeReport {
        NodeReport {
            node,
            answered: false,
            device_type: None,
            profile: None,
            vendor_id: None,
            vendor: None,
            product_code: None,
            revision: None,
            serial: None,
            name: None,
            supported_modes: None,
            modes: Vec::new(),
            statusword: None,
            power_state: None,
            nmt_state: None,
            boot_up_seen: false,
            reads: Vec::new(),
            checks: Vec::new(),
            notes: Vec::new(),
        }
    }

    /// The objects among the checks that the node does not have
    /// (`0x1006`, `0x1018:1`), for "which objects of the set-up are absent".
    pub fn absent_checks(&self) -> Vec<&Read> {
        self.checks.iter().filter(|r| matches!(r.outcome, ReadOutcome::Absent { .. })).collect()
    }

    /// The notes of the checks that gave no value: `"<label> 0x1006 absent"`, ….
    pub fn check_notes(&self) -> Vec<String> {
        self.checks.iter().filter_map(Read::note).collect()
    }

    fn record(&mut self, read: Read) {
        let u32_of = |b: &[u8]| (b.len() == 4).then(|| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        let bytes = read.bytes();
        if let Some(b) = &bytes {
            match (read.index, read.sub) {
                (0x1000, 0) => {
                    self.device_type = u32_of(b);
                    self.profile = self.device_type.map(profile_name);
                }
                (0x1018, 1) => {
                    self.vendor_id = u32_of(b);
                    self.vendor = self.vendor_id.and_then(vendor_name);
                }
                (0x1018, 2) => self.product_code = u32_of(b),
                (0x1018, 3) => self.revision = u32_of(b),
                (0x1018, 4) => self.serial = u32_of(b),
                (0x1008, 0) => {
                    // A visible string (CiA 301 7.1.6.3): ASCII, padded with NULs by some drives.
                    let s: String = b.iter().take_while(|&&c| c != 0).map(|&c| c as char).collect();
                    self.name = Some(s.trim_end().to_string());
                }
                (0x6502, 0) => {
                    self.supported_modes = u32_of(b);
                    self.modes = self.supported_modes.map(drive_modes).unwrap_or_default();
                }
                (0x6041, 0) if b.len() == 2 => {
                    let sw = u16::from_le_bytes([b[0], b[1]]);
                    self.statusword = Some(sw);
                    self.power_state = Some(State::from_statusword(sw).map_or("unknown state", state_name));
                }
                _ => {}
            }
        }
        let wrong_size = bytes.is_some()
            && match (read.index, read.sub) {
                (0x1000, 0) => self.device_type.is_none(),
                (0x1018, 1..=4) => u32_of(bytes.as_deref().unwrap_or_default()).is_none(),
                (0x6502, 0) => self.supported_modes.is_none(),
                (0x6041, 0) => self.statusword.is_none(),
                _ => false,
            };
        if wrong_size {
            let n = bytes.map_or(0, |b| b.len());
            self.notes.push(format!("{} {}: {n} bytes", read.label, object_name(read.index, read.sub)));
        }
        self.notes.extend(read.note());
        self.reads.push(read);
    }
}

/// CiA 402 0x6502 bits (CiA 402-2, supported drive modes) by their abbreviations;
/// bits 16..31 are manufacturer-specific.
pub fn drive_modes(bits: u32) -> Vec<&'static str> {
    const NAMES: [(u32, &str); 10] = [
        (0, "pp"),
        (1, "vl"),
        (2, "pv"),
        (3, "tq"),
        (5, "hm"),
        (6, "ip"),
        (7, "csp"),
        (8, "csv"),
        (9, "cst"),
        (10, "cstca"),
    ];
    let mut v: Vec<&str> = NAMES.iter().filter(|(b, _)| bits & 1 << b != 0).map(|(_, n)| *n).collect();
    if bits & 0xFFFF_0000 != 0 {
        v.push("manufacturer");
    }
    v
}

/// The device type (0x1000: profile number in bits 0..15, additional
/// information above) in words.
pub fn profile_name(device_type: u32) -> String {
    let profile = device_type & 0xFFFF;
    let extra = (device_type >> 16) & 0xFF;
    match (profile, extra) {
        (402, 0x01) => "CiA 402 frequency converter".into(),
        (402, 0x02) => "CiA 402 servo drive".into(),
        (402, t) => format!("CiA 402 (type 0x{t:02X})"),
        (0, _) => "no standard profile".into(),
        (p, _) => format!("CiA {p}"),
    }
}

/// Vendor-IDs (CiA's register, 0x1018:1) of the drives this project meets.
pub fn vendor_name(vendor_id: u32) -> Option<&'static str> {
    match vendor_id {
        0x0000_009A => Some("Elmo"),
        0x0000_00FB => Some("maxon"),
        _ => None,
    }
}

/// A CiA 402 power state in the words of the standard.
pub fn state_name(s: State) -> &'static str {
    match s {
        State::NotReadyToSwitchOn => "not ready to switch on",
        State::SwitchOnDisabled => "switch on disabled",
        State::ReadyToSwitchOn => "ready to switch on",
        State::SwitchedOn => "switched on",
        State::OperationEnabled => "operation enabled",
        State::QuickStopActive => "quick stop active",
        State::FaultReactionActive => "fault reaction active",
        State::Fault => "fault",
    }
}

/// An NMT state in the words of CiA 301.
pub fn nmt_name(s: NmtState) -> &'static str {
    match s {
        NmtState::BootUp => "boot-up",
        NmtState::Stopped => "stopped",
        NmtState::Operational => "operational",
        NmtState::PreOperational => "pre-operational",
    }
}

/// The reads of every node that answers 0x1000, after it.
fn standard_reads() -> [Check; 7] {
    [
        Check::new(0x1018, 1, "vendor-ID"),
        Check::new(0x1018, 2, "product code"),
        Check::new(0x1018, 3, "revision"),
        Check::new(0x1018, 4, "serial number"),
        Check::new(0x1008, 0, "device name"),
        Check::new(0x6502, 0, "supported drive modes"),
        Check::new(0x6041, 0, "statusword"),
    ]
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Not started yet.
    Queued,
    /// Uploading 0x1000.
    Discovering,
    /// Answered: working through its reads.
    Reading,
    /// No answer to 0x1000.
    Silent,
    /// Every read done.
    Done,
}

/// Whose read it is: the scan's own (into the report's fields) or the caller's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Standard,
    Extra,
}

/// One node id's part of the scan.
#[derive(Debug, Clone)]
struct NodeScan {
    /// Its own SDO client: one transfer at a time per server (CiA 301 7.2.4).
    client: SdoClient,
    phase: Phase,
    /// Reads still to do, after `current`.
    queue: VecDeque<(Check, Kind)>,
    current: Option<(Check, Kind)>,
    /// The caller's checks of this node.
    extra: Vec<Check>,
    report: NodeReport,
    /// Asked again once after a late reply.
    retried: bool,
    /// In the scan at all.
    scanned: bool,
    /// Replies received for the read in progress.
    replies: usize,
}

/// The scan, sans-IO.
#[derive(Debug, Clone)]
pub struct Prober {
    cfg: ProbeConfig,
    /// One entry per node id 0..=127 (0 unused).
    nodes: Vec<NodeScan>,
    /// Ids still to start, in order.
    pending: VecDeque<u8>,
    listen_until: Instant,
    out: VecDeque<Frame>,
    sdo_done_at: Option<Instant>,
}

impl Prober {
    /// A scan of `cfg.nodes` starting at `now`, with `extra` checks per node
    /// (a node with checks is scanned even if `cfg.nodes` lacks it). The first
    /// requests are ready for [`Prober::poll_frame`].
    pub fn new(cfg: ProbeConfig, extra: Vec<(u8, Vec<Check>)>, now: Instant) -> Prober {
        let timeout_ms = cfg.sdo_timeout.as_millis().max(1);
        let nodes = (0..=127u8)
            .map(|n| NodeScan {
                client: SdoClient::new(n, timeout_ms),
                phase: Phase::Queued,
                queue: VecDeque::new(),
                current: None,
                extra: Vec::new(),
                report: NodeReport::new(n),
                retried: false,
                scanned: false,
                replies: 0,
            })
            .collect();
        let mut p = Prober {
            listen_until: now + cfg.listen,
            cfg,
            nodes,
            pending: VecDeque::new(),
            out: VecDeque::new(),
            sdo_done_at: None,
        };
        let valid = |n: &u8| (1..=127).contains(n);
        for (node, checks) in extra.into_iter().filter(|(n, _)| valid(n)) {
            p.nodes[node as usize].extra.extend(checks);
            p.nodes[node as usize].scanned = true;
        }
        for n in p.cfg.nodes.clone().into_iter().filter(valid) {
            p.nodes[n as usize].scanned = true;
        }
        p.pending = (1..=127u8).filter(|n| p.nodes[*n as usize].scanned).collect();
        p.fill(now);
        p
    }

    /// The next frame to send.
    pub fn poll_frame(&mut self) -> Option<Frame> {
        self.out.pop_front()
    }

    /// When [`Prober::handle_timeout`] is next needed: the earliest SDO timeout
    /// while reads are in flight, else the end of the listening window.
    pub fn next_deadline(&self) -> Option<Instant> {
        let sdo = self.nodes.iter().filter_map(|n| n.client.next_deadline()).min();
        Some(sdo.unwrap_or(self.listen_until))
    }

    /// True when every read has finished (the listening window may still be open).
    pub fn reads_done(&self) -> bool {
        self.sdo_done_at.is_some()
    }

    /// When the last read finished.
    pub fn reads_done_at(&self) -> Option<Instant> {
        self.sdo_done_at
    }

    /// True when the reads are done and the listening window has closed.
    pub fn is_done(&self, now: Instant) -> bool {
        self.reads_done() && now >= self.listen_until
    }

    /// Feed a received frame: SDO replies (0x580 + node) and heartbeats
    /// (0x700 + node); anything else is ignored.
    pub fn handle_frame(&mut self, f: &Frame, now: Instant) {
        let id = f.id();
        let node = (id & 0x7F) as u8;
        if node == 0 || id == Frame::NOT_STANDARD {
            return;
        }
        match id & 0x780 {
            cob::HEARTBEAT => self.heartbeat(node, f),
            cob::SDO_TX => {
                let scan = &mut self.nodes[node as usize];
                if scan.phase == Phase::Silent && !scan.retried {
                    // A reply after the timeout: the node is there but slow. Ask
                    // it again, once, rather than report it absent.
                    scan.retried = true;
                    scan.phase = Phase::Queued;
                    self.pending.push_front(node);
                    self.sdo_done_at = None;
                    self.fill(now);
                    return;
                }
                match scan.client.handle_frame(f, now) {
                    Some(result) => self.finish(node, result, now),
                    None if scan.current.is_some() => {
                        scan.replies += 1;
                        if scan.replies > MAX_UPLOAD_BYTES / 7 {
                            self.give_up(node, f, now);
                            return;
                        }
                    }
                    None => {}
                }
                self.drain(node);
            }
            _ => {}
        }
    }

    /// Run the SDO timeouts due at `now`.
    pub fn handle_timeout(&mut self, now: Instant) {
        for node in 1..=127u8 {
            let scan = &mut self.nodes[node as usize];
            if let Some(result) = scan.client.handle_timeout(now) {
                if scan.phase == Phase::Discovering {
                    // An expedited upload leaves no state in a server: the abort
                    // the client queued would only load the bus for an id
                    // nobody holds.
                    while scan.client.poll_frame().is_some() {}
                }
                self.finish(node, result, now);
                self.drain(node);
            }
        }
    }

    /// What the scan found: every node that answered, was heard, or had checks,
    /// by node id.
    pub fn report(&self) -> Vec<NodeReport> {
        self.nodes
            .iter()
            .filter(|n| {
                n.report.answered || n.report.nmt_state.is_some() || n.report.boot_up_seen || !n.extra.is_empty()
            })
            .map(|n| n.report.clone())
            .collect()
    }

    fn heartbeat(&mut self, node: u8, f: &Frame) {
        let report = &mut self.nodes[node as usize].report;
        match heartbeat::decode(f) {
            Ok((_, NmtState::BootUp)) => {
                // CiA 301 7.3.2.2: a node enters pre-operational right after its boot-up message.
                report.boot_up_seen = true;
                report.nmt_state = Some(nmt_name(NmtState::PreOperational));
            }
            Ok((_, s)) => report.nmt_state = Some(nmt_name(s)),
            Err(e) => {
                let note = format!("heartbeat {f}: {e}");
                if !report.notes.contains(&note) {
                    report.notes.push(note);
                }
            }
        }
    }

    fn drain(&mut self, node: u8) {
        while let Some(f) = self.nodes[node as usize].client.poll_frame() {
            self.out.push_back(f);
        }
    }

    fn active(&self) -> usize {
        self.nodes.iter().filter(|n| matches!(n.phase, Phase::Discovering | Phase::Reading)).count()
    }

    /// Start queued nodes up to the in-flight limit; note when all is done.
    fn fill(&mut self, now: Instant) {
        while self.active() < self.cfg.in_flight.max(1) {
            let Some(node) = self.pending.pop_front() else { break };
            let scan = &mut self.nodes[node as usize];
            scan.phase = Phase::Discovering;
            scan.current = Some((Check::new(0x1000, 0, "device type"), Kind::Standard));
            // The client is idle here: a node is started once (twice after a late reply).
            let _ = scan.client.upload(0x1000, 0, now);
            self.drain(node);
        }
        if self.pending.is_empty() && self.active() == 0 && self.sdo_done_at.is_none() {
            self.sdo_done_at = Some(now);
        }
    }

    /// A segmented upload longer than any value the scan reads (a server that
    /// never sets the last-segment bit): drop the transfer, abort it with
    /// 0x05040005 "out of memory" (CiA 301 Table 22), go on with the next read.
    fn give_up(&mut self, node: u8, f: &Frame, now: Instant) {
        let timeout_ms = self.cfg.sdo_timeout.as_millis().max(1);
        let scan = &mut self.nodes[node as usize];
        scan.client = SdoClient::new(node, timeout_ms);
        if let Some((check, _)) = &scan.current {
            self.out.push_back(abort_frame(cob::SDO_RX + node as u16, check.index, check.sub, AbortCode(0x0504_0005)));
        }
        let outcome = ReadOutcome::Protocol { frame: format!("{f}: longer than {MAX_UPLOAD_BYTES} bytes, aborted") };
        self.finish_with(node, outcome, now);
    }

    fn finish(&mut self, node: u8, result: Result<SdoDone, SdoError>, now: Instant) {
        let outcome = match result {
            Ok(SdoDone::Uploaded { data, .. }) => {
                ReadOutcome::Value { hex: data.iter().map(|b| format!("{b:02X}")).collect() }
            }
            Ok(SdoDone::Downloaded { .. }) => ReadOutcome::Protocol { frame: "download confirmation".into() },
            Err(SdoError::Abort { code, .. }) if matches!(code, AbortCode::NO_OBJECT | AbortCode::NO_SUBINDEX) => {
                ReadOutcome::Absent { abort: code.to_string() }
            }
            Err(SdoError::Abort { code, .. }) => ReadOutcome::Aborted { abort: code.to_string() },
            Err(SdoError::Timeout { .. }) => ReadOutcome::TimedOut,
            Err(SdoError::Protocol { frame, .. }) => ReadOutcome::Protocol { frame: frame.to_string() },
            Err(e @ (SdoError::Busy(_) | SdoError::Size(_))) => ReadOutcome::Protocol { frame: e.to_string() },
        };
        self.finish_with(node, outcome, now);
    }

    fn finish_with(&mut self, node: u8, outcome: ReadOutcome, now: Instant) {
        let scan = &mut self.nodes[node as usize];
        let Some((check, kind)) = scan.current.take() else { return };
        scan.replies = 0;
        let read = Read { index: check.index, sub: check.sub, label: check.label, outcome };
        if scan.phase == Phase::Discovering {
            if read.outcome == ReadOutcome::TimedOut {
                scan.phase = Phase::Silent;
                self.fill(now);
                return;
            }
            scan.report.answered = true;
            scan.phase = Phase::Reading;
            scan.queue = standard_reads().into_iter().map(|c| (c, Kind::Standard)).collect();
            scan.queue.extend(scan.extra.iter().cloned().map(|c| (c, Kind::Extra)));
        }
        match kind {
            Kind::Standard => scan.report.record(read),
            Kind::Extra => scan.report.checks.push(read),
        }
        self.next_read(node, now);
    }

    /// Start the node's next read; a check of an object already read takes
    /// that read's outcome instead of asking again.
    fn next_read(&mut self, node: u8, now: Instant) {
        let scan = &mut self.nodes[node as usize];
        while let Some((check, kind)) = scan.queue.pop_front() {
            let known = scan
                .report
                .reads
                .iter()
                .chain(&scan.report.checks)
                .find(|r| (r.index, r.sub) == (check.index, check.sub));
            if let (Kind::Extra, Some(r)) = (kind, known) {
                let read = Read { index: check.index, sub: check.sub, label: check.label, outcome: r.outcome.clone() };
                scan.report.checks.push(read);
                continue;
            }
            let _ = scan.client.upload(check.index, check.sub, now);
            scan.current = Some((check, kind));
            self.drain(node);
            return;
        }
        scan.phase = Phase::Done;
        self.fill(now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::heartbeat::HeartbeatProducer;
    use crate::canopen::sdo::{ObjectDictionary, SdoServer};
    use crate::rig::{fixture, CstDevices, Devices};

    fn ms(t: u64) -> Instant {
        Instant::from_micros(t * 1000)
    }

    /// A node of another profile (CiA 401 I/O): it answers 0x1000 and aborts
    /// every other read with "object does not exist", and is operational.
    struct Unknown {
        sdo: SdoServer,
        heartbeat: HeartbeatProducer,
        out: VecDeque<Frame>,
    }

    struct UnknownOd;

    impl ObjectDictionary for UnknownOd {
        fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
            match (index, sub) {
                (0x1000, 0) => Ok(0x0000_0191u32.to_le_bytes().to_vec()),
                _ => Err(AbortCode::NO_OBJECT),
            }
        }
        fn write(&mut self, _: u16, _: u8, _: &[u8]) -> Result<(), AbortCode> {
            Err(AbortCode::READ_ONLY)
        }
    }

    impl Unknown {
        fn new(node: u8) -> Unknown {
            Unknown { sdo: SdoServer::new(node), heartbeat: HeartbeatProducer::new(node, 100), out: VecDeque::new() }
        }
    }

    impl Devices for Unknown {
        fn handle_frame(&mut self, f: &Frame, _: Instant) {
            self.out.extend(self.sdo.handle_frame(f, &mut UnknownOd));
        }
        fn handle_timeout(&mut self, now: Instant) {
            self.out.extend(self.heartbeat.poll(now, NmtState::Operational));
        }
        fn poll_frame(&mut self) -> Option<Frame> {
            self.out.pop_front()
        }
    }

    /// Route frames between the prober and the nodes on a virtual clock until
    /// the scan is done; every frame the prober sent, in order.
    fn run(p: &mut Prober, nodes: &mut [&mut dyn Devices], mut now: Instant) -> (Vec<Frame>, Instant) {
        let mut sent = Vec::new();
        for _ in 0..1_000_000 {
            let mut moved = false;
            while let Some(f) = p.poll_frame() {
                sent.push(f);
                for n in nodes.iter_mut() {
                    n.handle_frame(&f, now);
                }
            }
            for n in nodes.iter_mut() {
                n.handle_timeout(now);
                while let Some(f) = n.poll_frame() {
                    p.handle_frame(&f, now);
                    moved = true;
                }
            }
            p.handle_timeout(now);
            if p.is_done(now) {
                return (sent, now);
            }
            if !moved && p.out.is_empty() {
                // Nothing in flight: on to the next deadline, at most 10 ms (the heartbeats).
                let next = p.next_deadline().unwrap_or(now + Duration::from_millis(10));
                now = next.min(now + Duration::from_millis(10)).max(now + Duration::from_micros(100));
            }
        }
        panic!("the scan never finished");
    }

    fn drives() -> CstDevices {
        let u = fixture::two_joints();
        CstDevices::new(u.iter().map(|u| fixture::device(u, 0x00AB_CDEF, 0)).collect())
    }

    #[test]
    fn scans_two_drives_and_an_unknown_node_without_writing_anything() {
        let mut devices = drives();
        let mut unknown = Unknown::new(9);
        let checks = vec![
            Check::new(0x1006, 0, "communication cycle period"),
            Check::new(0x6502, 0, "supported drive modes"),
            Check::new(0x1018, 9, "identity"),
            Check::new(0x1029, 0, "error behaviour"),
        ];
        let extra = vec![(1, checks.clone()), (3, checks)];
        let mut p = Prober::new(ProbeConfig::default(), extra, Instant::ZERO);
        let mut od = devices.device(0).objects().clone();
        let (sent, end) = run(&mut p, &mut [&mut devices, &mut unknown], Instant::ZERO);
        let report = p.report();
        let ids: Vec<u8> = report.iter().map(|r| r.node).collect();
        assert_eq!(ids, vec![1, 2, 3, 9], "the three nodes, and the configured one that is absent");

        for (r, node) in report[..2].iter().zip([1u8, 2]) {
            assert!(r.answered);
            assert_eq!(r.device_type, Some(0x0002_0192));
            assert_eq!(r.profile.as_deref(), Some("CiA 402 servo drive"));
            assert_eq!((r.vendor_id, r.vendor), (Some(0x00AB_CDEF), None));
            assert_eq!((r.product_code, r.revision, r.serial), (Some(402), Some(1), Some(node as u32)));
            assert_eq!(r.name.as_deref(), Some(format!("drive {node}").as_str()), "0x1008, segmented");
            assert_eq!((r.statusword, r.power_state), (Some(0x0240), Some("switch on disabled")));
            assert_eq!((r.nmt_state, r.boot_up_seen), (Some("pre-operational"), true));
            // 0x6502 as the emulated drive's dictionary holds it, or its absence noted.
            match od.read(0x6502, 0) {
                Ok(v) => assert_eq!(r.supported_modes, Some(u32::from_le_bytes(v.try_into().unwrap()))),
                Err(_) => {
                    assert_eq!(r.supported_modes, None);
                    assert!(r.notes.contains(&"supported drive modes 0x6502 absent".to_string()), "{:?}", r.notes);
                }
            }
        }
        // Each check's outcome is what the dictionary answers: a value, or absent
        // for abort 0x06020000 / 0x06090011.
        let d1 = &report[0];
        assert_eq!(d1.checks.len(), 4);
        for c in &d1.checks {
            match od.read(c.index, c.sub) {
                Ok(v) => {
                    let hex: String = v.iter().map(|b| format!("{b:02X}")).collect();
                    assert_eq!(c.outcome, ReadOutcome::Value { hex }, "{}", c.object());
                }
                Err(AbortCode::NO_OBJECT | AbortCode::NO_SUBINDEX) => {
                    assert!(matches!(c.outcome, ReadOutcome::Absent { .. }), "{}", c.object());
                    assert!(d1.check_notes().contains(&format!("{} {} absent", c.label, c.object())), "{d1:?}");
                }
                Err(e) => panic!("{}: {e}", c.object()),
            }
        }
        assert_eq!(d1.checks[2].outcome, ReadOutcome::Absent { abort: AbortCode::NO_SUBINDEX.to_string() });
        assert!(d1.check_notes().contains(&"identity 0x1018:9 absent".to_string()), "{d1:?}");
        assert!(!d1.notes.iter().any(|n| n.starts_with("identity")), "checks are not the standard reads' notes");
        assert!(report[1].checks.is_empty(), "checks only where asked");

        let absent = &report[2];
        assert!(!absent.answered && absent.device_type.is_none() && absent.checks.is_empty());

        let u = &report[3];
        assert!(u.answered);
        assert_eq!((u.device_type, u.profile.as_deref()), (Some(0x191), Some("CiA 401")));
        assert_eq!((u.vendor_id, u.name.as_deref(), u.statusword), (None, None, None));
        assert_eq!(u.nmt_state, Some("operational"));
        assert!(!u.boot_up_seen);
        assert!(u.notes.contains(&"vendor-ID 0x1018:1 absent".to_string()), "{:?}", u.notes);
        assert_eq!(u.reads.len(), 8, "0x1000 and the seven reads after it");

        // Read-only, byte by byte: every frame an SDO request to a node's server
        // (0x600 + node, 8 bytes) with command specifier 2 (initiate upload, 0x40),
        // 3 (upload segment, 0x60/0x70) or 4 (abort, 0x80): never 0 or 1
        // (download), never NMT (0x000), and nothing else.
        for f in &sent {
            let d = f.data();
            assert!((0x601..=0x67F).contains(&f.id()) && d.len() == 8, "{f}");
            match d[0] {
                0x40 => assert_eq!(d[4..8], [0; 4], "{f}"),
                0x60 | 0x70 => assert_eq!(d[1..8], [0; 7], "{f}"),
                _ => panic!("{f}: not an upload request"),
            }
        }
        let discovery: Vec<&Frame> = sent.iter().filter(|f| f.data()[..4] == [0x40, 0x00, 0x10, 0x00]).collect();
        assert_eq!(discovery.len(), 127, "0x1000 asked of every node once");
        assert_eq!(discovery[0].to_string(), "601#4000100000000000");
        assert!(!sent.iter().any(|f| f.data()[0] == 0x80), "no abort: every transfer finished or was a bare 0x1000");
        let segments = sent.iter().filter(|f| f.id() == 0x601 && f.data()[0] & 0xE0 == 0x60).count();
        assert_eq!(segments, 1, "\"drive 1\" is 7 bytes: one segment");
        // The SDO part of a full scan is quick: 127 ids, 16 at a time, 20 ms each.
        let reads = p.reads_done_at().unwrap();
        assert!(reads < ms(250), "reads done at {reads:?}");
        assert!(end >= ms(1500), "then listens for heartbeats");
    }

    #[test]
    fn a_late_reply_gets_the_node_asked_again() {
        let mut p = Prober::new(
            ProbeConfig { nodes: vec![4], listen: Duration::ZERO, ..ProbeConfig::default() },
            vec![],
            Instant::ZERO,
        );
        assert_eq!(p.poll_frame().unwrap().to_string(), "604#4000100000000000");
        p.handle_timeout(ms(21));
        assert!(p.poll_frame().is_none(), "no abort to an id that never answered");
        assert!(p.is_done(ms(21)) && p.report().is_empty());
        // The answer comes after the timeout: the node is there.
        p.handle_frame(&Frame::parse("584#4300100092010200").unwrap(), ms(22));
        assert!(!p.reads_done());
        assert_eq!(p.poll_frame().unwrap().to_string(), "604#4000100000000000");
        p.handle_frame(&Frame::parse("584#4300100092010200").unwrap(), ms(23));
        assert_eq!(p.poll_frame().unwrap().to_string(), "604#4018100100000000", "then 0x1018:1");
        assert_eq!(p.report()[0].device_type, Some(0x0002_0192));
    }

    #[test]
    fn timeouts_and_bad_replies_are_recorded_not_fatal() {
        let cfg = ProbeConfig { nodes: vec![7], listen: Duration::ZERO, ..ProbeConfig::default() };
        let mut p = Prober::new(cfg, vec![(7, vec![Check::new(0x1006, 0, "cycle")])], Instant::ZERO);
        p.poll_frame();
        p.handle_frame(&Frame::parse("587#4300100092010200").unwrap(), ms(1));
        // 0x1018:1 answers with 2 bytes, 0x1018:2 with a general error, the rest time out.
        assert_eq!(p.poll_frame().unwrap().to_string(), "607#4018100100000000");
        p.handle_frame(&Frame::parse("587#4B18100134120000").unwrap(), ms(2));
        p.poll_frame();
        p.handle_frame(&Frame::parse("587#8018100200000008").unwrap(), ms(3));
        let mut t = 3;
        while !p.reads_done() {
            while p.poll_frame().is_some() {}
            t += 21;
            p.handle_timeout(ms(t));
        }
        // Heartbeats with a wrong DLC are noted once.
        p.handle_frame(&Frame::parse("707#7F7F").unwrap(), ms(t));
        p.handle_frame(&Frame::parse("707#7F7F").unwrap(), ms(t));
        let r = &p.report()[0];
        assert_eq!((r.vendor_id, r.product_code), (None, None));
        assert!(r.notes.contains(&"vendor-ID 0x1018:1: 2 bytes".to_string()), "{:?}", r.notes);
        assert!(r.notes.iter().any(|n| n.starts_with("product code 0x1018:2: abort 0x08000000")), "{:?}", r.notes);
        assert!(r.notes.contains(&"device name 0x1008 timed out".to_string()), "{:?}", r.notes);
        assert_eq!(r.check_notes(), vec!["cycle 0x1006 timed out".to_string()]);
        assert_eq!(r.notes.iter().filter(|n| n.starts_with("heartbeat 707#7F7F")).count(), 1, "{:?}", r.notes);
        assert_eq!(r.checks.len(), 1);
    }

    #[test]
    fn an_endless_segmented_upload_is_aborted() {
        let cfg = ProbeConfig { nodes: vec![3], listen: Duration::ZERO, ..ProbeConfig::default() };
        let mut p = Prober::new(cfg, vec![], Instant::ZERO);
        p.poll_frame();
        p.handle_frame(&Frame::parse("583#4300100092010200").unwrap(), ms(1));
        for sub in 1..=4 {
            assert_eq!(p.poll_frame().unwrap().data()[3], sub);
            p.handle_frame(&Frame::parse(&format!("583#431810{sub:02X}01000000")).unwrap(), ms(1));
        }
        assert_eq!(p.poll_frame().unwrap().to_string(), "603#4008100000000000");
        // Segmented, size not indicated; then segments that never end.
        p.handle_frame(&Frame::parse("583#4008100000000000").unwrap(), ms(2));
        let mut toggle = 0u8;
        let mut last = String::new();
        for _ in 0..1000 {
            let Some(f) = p.poll_frame() else { break };
            last = f.to_string();
            if f.data()[0] != 0x60 | toggle << 4 {
                break;
            }
            p.handle_frame(
                &Frame::new(0x583, &[toggle << 4, b'x', b'x', b'x', b'x', b'x', b'x', b'x']).unwrap(),
                ms(2),
            );
            toggle ^= 1;
        }
        assert_eq!(last, "603#8008100005000405", "abort 0x05040005 out of memory");
        let r = &p.report()[0];
        assert!(r.name.is_none());
        assert!(r.notes.iter().any(|n| n.contains("longer than 1024 bytes")), "{:?}", r.notes);
        assert_eq!(p.poll_frame().unwrap().to_string(), "603#4002650000000000", "then 0x6502");
    }

    #[test]
    fn words_for_modes_profiles_and_states() {
        assert_eq!(drive_modes(0x3A5), vec!["pp", "pv", "hm", "csp", "csv", "cst"]);
        assert_eq!(drive_modes(0x3ED), vec!["pp", "pv", "tq", "hm", "ip", "csp", "csv", "cst"]);
        assert_eq!(drive_modes(0x1_0000), vec!["manufacturer"]);
        assert_eq!(profile_name(0x0002_0192), "CiA 402 servo drive");
        assert_eq!(profile_name(0x0000_0191), "CiA 401");
        assert_eq!(vendor_name(0xFB), Some("maxon"));
        assert_eq!(nmt_name(NmtState::Stopped), "stopped");
        assert_eq!(Check::new(0x1400, 2, "x").object(), "0x1400:2");
    }
}
