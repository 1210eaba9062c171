//! `gateway probe`: a read-only scan of a CAN bus (node ids 1..127) before a
//! run, over SocketCAN: which nodes answer, who they are, their CiA 402
//! supported modes, statusword and NMT state; with `--config`, whether each
//! configured drive answers and has the objects the CiA 402 cyclic synchronous
//! torque set-up uses.
//!
//! The scan itself is [`drivers::probe::Prober`] (sans-IO, SDO uploads only:
//! no download, no NMT); this module runs it on the wall clock over a
//! [`Bus`] and prints what it found.

use crate::config::Setup;
use drivers::bus::iface;
use drivers::bus::{Bus, BusError, IdFilter, Incoming};
use drivers::probe::{Check, NodeReport, ProbeConfig, Prober, ReadOutcome};
use drivers::time::{Duration, Instant};
use drivers::units::JointUnits;
use serde::Serialize;
use std::path::PathBuf;

/// `gateway probe` options.
#[derive(clap::Args, Debug, Clone)]
pub struct ProbeArgs {
    /// SocketCAN interface to scan (e.g. can0, vcan0).
    #[arg(long, value_name = "IFACE")]
    pub iface: String,
    /// Set-up whose drives are checked: each must answer and have the objects
    /// of the CiA 402 CST set-up.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// SDO reply timeout of each read, ms; a node that does not answer 0x1000
    /// within it is taken as absent.
    #[arg(long, value_name = "N", default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub timeout_ms: u64,
    /// How long to listen for heartbeats and boot-ups, ms from the start.
    #[arg(long, value_name = "N", default_value_t = 1500, value_parser = clap::value_parser!(u64).range(0..=600_000))]
    pub listen_ms: u64,
}

/// The objects the CiA 402 CST set-up of a drive reads or writes, as checks.
/// One list for every drive today; it will come from the drive's profile.
pub fn cst_setup_objects() -> Vec<Check> {
    [
        (0x1000, 0, "device type"),
        (0x1005, 0, "COB-ID SYNC"),
        (0x1006, 0, "communication cycle period"),
        (0x1016, 1, "consumer heartbeat time"),
        (0x1017, 0, "producer heartbeat time"),
        (0x1018, 1, "vendor-ID"),
        (0x1029, 0, "error behaviour"),
        (0x1400, 1, "RPDO1 COB-ID"),
        (0x1400, 2, "RPDO1 transmission type"),
        (0x1600, 0, "RPDO1 mapping"),
        (0x1800, 1, "TPDO1 COB-ID"),
        (0x1800, 2, "TPDO1 transmission type"),
        (0x1A00, 0, "TPDO1 mapping"),
        (0x6007, 0, "abort connection option code"),
        (0x6040, 0, "controlword"),
        (0x6041, 0, "statusword"),
        (0x6060, 0, "modes of operation"),
        (0x6061, 0, "modes of operation display"),
        (0x6064, 0, "position actual value"),
        (0x6071, 0, "target torque"),
        (0x6076, 0, "motor rated torque"),
        (0x6077, 0, "torque actual value"),
        (0x60C2, 1, "interpolation time period"),
        (0x6502, 0, "supported drive modes"),
    ]
    .into_iter()
    .map(|(i, s, l)| Check::new(i, s, l))
    .collect()
}

/// Per configured drive, the objects its set-up will touch as its profile plans
/// it (every one the drive must have); where the profile cannot plan a set-up,
/// the objects a CiA 402 CST set-up uses.
pub fn profile_checks(setup: &Setup) -> Vec<(u8, Vec<Check>)> {
    let period = drivers::time::Duration::from_secs_f64(setup.period);
    let plans = drivers::master::setup_plans(&setup.bus, &setup.units(), &setup.drive_profiles(), period);
    setup
        .drives
        .iter()
        .zip(plans)
        .map(|(d, plan)| {
            let checks = match plan {
                Ok(plan) => {
                    let mut objects: Vec<(u16, u8)> = plan.steps.iter().map(|s| s.object()).collect();
                    objects.sort();
                    objects.dedup();
                    objects.into_iter().map(|(i, s)| Check::new(i, s, "the profile's set-up uses")).collect()
                }
                Err(_) => cst_setup_objects(),
            };
            (d.node, checks)
        })
        .collect()
}

/// A configured drive against the scan.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ConfiguredDrive {
    /// Joint number, 1-based, in the config's order.
    pub joint: usize,
    /// Its node id.
    pub node: u8,
    /// True when the node answered an SDO request.
    pub answered: bool,
    /// The set-up's objects it does not have: `communication cycle period 0x1006`.
    pub absent: Vec<String>,
    /// The set-up's objects that did not read for another reason (abort, timeout).
    pub unread: Vec<String>,
}

/// Everything `gateway probe` found.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeReport {
    /// The interface scanned.
    pub iface: String,
    /// Every node that answered, was heard or was configured, by node id.
    pub nodes: Vec<NodeReport>,
    /// The config's drives, when a config was given.
    pub configured: Vec<ConfiguredDrive>,
    /// Error frames the controller reported during the scan.
    pub bus_errors: u64,
    /// How long the scan took, s.
    pub seconds: f64,
}

/// Run a scan over `bus` on the wall clock until it is done. Gives the reports
/// and the number of bus error frames received.
pub fn scan(
    bus: &mut dyn Bus,
    cfg: ProbeConfig,
    checks: Vec<(u8, Vec<Check>)>,
) -> Result<(Vec<NodeReport>, u64), BusError> {
    let start = std::time::Instant::now();
    let now = || Instant::ZERO + Duration::from(start.elapsed());
    let mut prober = Prober::new(cfg, checks, now());
    let mut errors = 0;
    loop {
        while let Some(f) = prober.poll_frame() {
            bus.send(&f)?;
        }
        let t = now();
        if prober.is_done(t) {
            return Ok((prober.report(), errors));
        }
        // Wake for the next deadline, or at least every 50 ms.
        let wait = prober.next_deadline().map_or(Duration::from_millis(50), |d| d.saturating_since(t));
        match bus.recv_timeout(wait.min(Duration::from_millis(50)))? {
            Some(Incoming::Frame(f)) => prober.handle_frame(&f, now()),
            Some(Incoming::BusError { .. }) => errors += 1,
            None => {}
        }
        prober.handle_timeout(now());
    }
}

/// Each configured drive against the reports of a scan with
/// [`cst_setup_objects`] checked on its node.
pub fn configured(drives: &[JointUnits], nodes: &[NodeReport]) -> Vec<ConfiguredDrive> {
    drives
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let r = nodes.iter().find(|r| r.node == d.node);
            let answered = r.is_some_and(|r| r.answered);
            let (mut absent, mut unread) = (Vec::new(), Vec::new());
            for c in r.map(|r| r.checks.as_slice()).unwrap_or_default() {
                let what = format!("{} {}", c.label, c.object());
                match &c.outcome {
                    ReadOutcome::Value { .. } => {}
                    ReadOutcome::Absent { .. } => absent.push(what),
                    _ => unread.extend(c.note()),
                }
            }
            ConfiguredDrive { joint: i + 1, node: d.node, answered, absent, unread }
        })
        .collect()
}

/// `gateway probe`: check the interface, scan, print; fails only when the scan
/// could not run.
pub fn run(a: ProbeArgs) -> Result<(), String> {
    let setup = a.config.as_deref().map(Setup::load).transpose().map_err(|e| e.to_string())?;
    let canopen = |s: &Setup| crate::protocols::find(&s.bus.protocol).is_some_and(|p| p.canopen);
    if let Some(s) = setup.as_ref().filter(|s| !canopen(s)) {
        // The scan's SDO uploads go to 0x601–0x67F: on a bus of ODrive axes those
        // ids are commands to nodes 48–51 (id = node << 5 | cmd), and MIT-mode
        // motors answer any frame on their id. Read-only on CANopen is not
        // read-only there.
        return Err(format!(
            "probe scans CANopen nodes (CiA 402); the set-up's drives speak `{}`, for which its SDO requests \
             could be commands: not probing",
            s.bus.protocol
        ));
    }
    iface::check(&a.iface)?;
    let drives = setup.as_ref().map(|s| s.units()).unwrap_or_default();
    let checks = setup.as_ref().map(profile_checks).unwrap_or_default();
    let cfg = ProbeConfig {
        sdo_timeout: Duration::from_millis(a.timeout_ms),
        listen: Duration::from_millis(a.listen_ms),
        ..ProbeConfig::default()
    };
    // Only what the scan reads: SDO replies and heartbeats.
    let filters = [IdFilter { id: 0x580, mask: 0x780 }, IdFilter { id: 0x700, mask: 0x780 }];
    let mut bus = iface::open(&a.iface, &filters, false).map_err(|e| e.to_string())?;
    if let Some(w) = bus.warning() {
        eprintln!("gateway: warning: {w}");
    }
    let started = std::time::Instant::now();
    let (nodes, bus_errors) = scan(&mut bus, cfg, checks).map_err(|e| format!("probe: {e}"))?;
    let report = ProbeReport {
        iface: a.iface.clone(),
        configured: configured(&drives, &nodes),
        nodes,
        bus_errors,
        seconds: started.elapsed().as_secs_f64(),
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
    } else {
        let origin = a.config.as_ref().map(|p| p.display().to_string());
        print!("{}", table(&report, origin.as_deref()));
    }
    Ok(())
}

fn hex32(v: Option<u32>) -> String {
    v.map_or("–".into(), |v| format!("0x{v:08X}"))
}

/// The report as a table, then each node's notes and the configured drives.
pub fn table(r: &ProbeReport, config: Option<&str>) -> String {
    let answered: Vec<&NodeReport> = r.nodes.iter().filter(|n| n.answered || n.nmt_state.is_some()).collect();
    let mut out = String::new();
    if answered.is_empty() {
        out += &format!("no node answered on {} ({:.2} s)\n", r.iface, r.seconds);
    } else {
        let head = ["node", "device type", "vendor", "product", "revision", "serial", "name", "modes", "state", "NMT"];
        let mut rows: Vec<Vec<String>> = vec![head.iter().map(|s| s.to_string()).collect()];
        for n in &answered {
            let device = match (&n.device_type, &n.profile) {
                (Some(t), Some(p)) => format!("0x{t:08X} {p}"),
                _ => "–".into(),
            };
            let vendor = match (n.vendor_id, n.vendor) {
                (Some(v), Some(name)) => format!("0x{v:08X} {name}"),
                (v, _) => hex32(v),
            };
            let state = match (n.statusword, n.power_state) {
                (Some(sw), Some(s)) => format!("{s} (0x{sw:04X})"),
                _ => "–".into(),
            };
            let nmt = match (n.nmt_state, n.boot_up_seen) {
                (Some(s), true) => format!("{s}, boot-up seen"),
                (Some(s), false) => s.to_string(),
                (None, _) => "–".into(),
            };
            let modes = if n.modes.is_empty() { "–".into() } else { n.modes.join(" ") };
            rows.push(vec![
                n.node.to_string(),
                device,
                vendor,
                hex32(n.product_code),
                hex32(n.revision),
                hex32(n.serial),
                n.name.clone().unwrap_or_else(|| "–".into()),
                modes,
                state,
                nmt,
            ]);
        }
        let widths: Vec<usize> =
            (0..head.len()).map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0)).collect();
        for row in &rows {
            let cells: Vec<String> = row.iter().zip(&widths).map(|(s, w)| format!("{s:<w$}")).collect();
            out += cells.join("  ").trim_end();
            out += "\n";
        }
        for n in &answered {
            for note in n.notes.iter().filter(|_| n.answered) {
                out += &format!("node {}: {note}\n", n.node);
            }
            if !n.answered {
                out += &format!("node {}: heard, but no SDO answer\n", n.node);
            }
        }
        let count = answered.iter().filter(|n| n.answered).count();
        out += &format!(
            "{count} node{} answered on {} ({:.2} s)\n",
            if count == 1 { "" } else { "s" },
            r.iface,
            r.seconds
        );
    }
    if r.bus_errors > 0 {
        out += &format!("{} bus error frames during the scan (wiring, termination, bit rate?)\n", r.bus_errors);
    }
    if let Some(origin) = config {
        out += &format!("configured drives ({origin}):\n");
        for d in &r.configured {
            out += &format!("  joint {}, node {}: ", d.joint, d.node);
            if !d.answered {
                out += "did not answer\n";
                continue;
            }
            if d.absent.is_empty() && d.unread.is_empty() {
                out += "answered; every object of the CST set-up present\n";
                continue;
            }
            out += "answered";
            if !d.absent.is_empty() {
                out += &format!("; CST set-up objects absent: {}", d.absent.join(", "));
            }
            if !d.unread.is_empty() {
                out += &format!("; not read: {}", d.unread.join(", "));
            }
            out += "\n";
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivers::bus::memory::MemoryBus;
    use drivers::canopen::sdo::{AbortCode, ObjectDictionary};
    use drivers::rig::{fixture, CstDevices, Devices};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    #[test]
    fn scan_over_a_memory_bus_and_the_configured_drives() {
        // The two emulated drives in a thread on their own port, as on a bus.
        let bus = MemoryBus::new();
        let mut port = bus.port(false, &[]);
        let mut theirs = bus.port(false, &[]);
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = stop.clone();
        let t = std::thread::spawn(move || {
            let u = fixture::two_joints();
            let mut d = CstDevices::new(u.iter().map(|u| fixture::device(u, 0xFB, 0)).collect());
            let start = std::time::Instant::now();
            while !stop2.load(Ordering::Relaxed) {
                let now = Instant::ZERO + Duration::from(start.elapsed());
                d.handle_timeout(now);
                while let Some(f) = d.poll_frame() {
                    theirs.send(&f).unwrap();
                }
                if let Ok(Some(Incoming::Frame(f))) = theirs.recv_timeout(Duration::from_millis(1)) {
                    d.handle_frame(&f, now);
                }
            }
        });
        let cfg = ProbeConfig { listen: Duration::from_millis(100), ..ProbeConfig::default() };
        let drives = [fixture::joint(1, 1000, 1000), fixture::joint(5, 1000, 1000)];
        let checks = drives.iter().map(|d| (d.node, cst_setup_objects())).collect();
        let (nodes, errors) = scan(&mut port, cfg, checks).unwrap();
        stop.store(true, Ordering::Relaxed);
        t.join().unwrap();
        assert_eq!(errors, 0);
        assert_eq!(nodes.iter().map(|n| n.node).collect::<Vec<_>>(), vec![1, 2, 5]);
        assert_eq!(nodes[0].vendor, Some("maxon"));
        let c = configured(&drives, &nodes);
        assert!(c[0].answered && !c[1].answered);
        // Absent: exactly what the emulated drive's dictionary does not hold.
        let mut od = fixture::device(&drives[0], 0xFB, 0).objects().clone();
        let want: Vec<String> = cst_setup_objects()
            .iter()
            .filter(|c| matches!(od.read(c.index, c.sub), Err(AbortCode::NO_OBJECT | AbortCode::NO_SUBINDEX)))
            .map(|c| format!("{} {}", c.label, c.object()))
            .collect();
        assert_eq!(c[0].absent, want);
        assert!(c[0].unread.is_empty(), "{:?}", c[0].unread);
        let report = ProbeReport { iface: "mem".into(), configured: c, nodes, bus_errors: 0, seconds: 0.2 };
        let text = table(&report, Some("cfg.toml"));
        assert!(text.contains("joint 2, node 5: did not answer"), "{text}");
        if want.is_empty() {
            assert!(text.contains("joint 1, node 1: answered; every object of the CST set-up present"), "{text}");
        } else {
            assert!(text.contains(&format!("CST set-up objects absent: {}", want.join(", "))), "{text}");
        }
        assert!(text.contains("0x00020192 CiA 402 servo drive"), "{text}");
        assert!(text.contains("switch on disabled (0x0240)"), "{text}");
        assert!(text.contains("2 nodes answered on mem"), "{text}");
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["nodes"][0]["device_type"], 0x0002_0192);
        assert_eq!(json["configured"][1]["answered"], false);
    }

    #[test]
    fn the_set_up_list_names_each_object_once() {
        let list = cst_setup_objects();
        let mut seen: Vec<(u16, u8)> = list.iter().map(|c| (c.index, c.sub)).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), list.len());
        assert!(seen.contains(&(0x1006, 0)) && seen.contains(&(0x60C2, 1)) && seen.contains(&(0x1A00, 0)));
    }
}
