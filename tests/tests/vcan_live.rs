//! `sim_drive --live` over vcan: the plant's truth served to a WebSocket viewer
//! while a master runs the drives. The viewer gets the truth at the selected rate,
//! and the arm's `/tf` carries the very angles of the `/truth` record of its cycle.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::rig::{hold_posture, run_master, setup};
use system_tests::{repo_root, vcan_ifaces, workspace_bin};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

/// Cycles the master runs.
const CYCLES: u64 = 2000;
/// `--live-rate 100` at 1 kHz: every 10th cycle.
const EVERY: u64 = 10;

#[test]
#[ignore = "vcan: run through tests/with-vcan (see README)"]
fn sim_drive_serves_the_plants_truth_live() {
    let iface = vcan_ifaces(1)[0].clone();
    let mut child = Command::new(workspace_bin("sim_drive"))
        .args(["--iface", &iface, "--lockstep", "--live", "127.0.0.1:0", "--live-rate", "100", "--config"])
        .arg(repo_root().join("config/cicese-arm.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start sim_drive");
    // Its stderr names the address; the rest of it is drained so it never blocks.
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(at) = line.find("ws://") {
                let _ = tx.send(line[at..].split_whitespace().next().unwrap_or("").to_string());
            }
        }
    });
    let url = rx.recv_timeout(Duration::from_secs(20)).expect("sim_drive printed its live address");

    // The viewer: subscribe to /truth and /tf, collect until the server closes.
    let viewer = std::thread::spawn(move || {
        let mut req = url.as_str().into_client_request().unwrap();
        req.headers_mut().insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
        let (mut ws, _) = tungstenite::connect(req).expect("connect to sim_drive's live view");
        let mut channels: BTreeMap<u64, String> = BTreeMap::new();
        let mut got: BTreeMap<&'static str, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
        let until = Instant::now() + Duration::from_secs(120);
        while Instant::now() < until {
            match ws.read() {
                Ok(Message::Text(t)) => {
                    let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                    if v["op"] == "advertise" {
                        let mut subs = Vec::new();
                        for c in v["channels"].as_array().unwrap() {
                            let (id, topic) = (c["id"].as_u64().unwrap(), c["topic"].as_str().unwrap().to_string());
                            if topic == "/truth" || topic == "/tf" {
                                subs.push(serde_json::json!({"id": id, "channelId": id}));
                            }
                            channels.insert(id, topic);
                        }
                        let sub = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(Message::text(sub.to_string())).unwrap();
                    }
                }
                Ok(Message::Binary(b)) => {
                    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as u64;
                    let ns = u64::from_le_bytes(b[5..13].try_into().unwrap());
                    let v: serde_json::Value = serde_json::from_slice(&b[13..]).unwrap();
                    let key = if channels[&sub] == "/truth" { "/truth" } else { "/tf" };
                    got.entry(key).or_default().push((ns, v));
                }
                Ok(Message::Close(_)) | Err(_) => break,
                Ok(_) => {}
            }
        }
        got
    });
    std::thread::sleep(Duration::from_millis(500));

    let s = setup();
    let mut bus = drivers::bus::socketcan::SocketCanBus::open(&iface, &[], false).unwrap();
    let run = run_master(&s.setup, &mut bus, CYCLES, hold_posture(&s.setup), |_| false);
    assert!(run.cycles >= CYCLES, "the master ran {} cycles", run.cycles);
    system_tests::rig::signal(&child, libc::SIGTERM);
    let _ = child.wait();
    let got = viewer.join().unwrap();

    let truth = got.get("/truth").cloned().unwrap_or_default();
    let tf = got.get("/tf").cloned().unwrap_or_default();
    assert!(!truth.is_empty() && !tf.is_empty(), "the viewer got /truth ({}) and /tf ({})", truth.len(), tf.len());
    let syncs: Vec<u64> = truth.iter().map(|(_, v)| v["sync"].as_u64().unwrap()).collect();
    assert!(syncs.iter().all(|s| s % EVERY == 0), "only every {EVERY}th cycle");
    let (first, last) = (syncs[0], *syncs.last().unwrap());
    let expected = (last - first) / EVERY + 1;
    let share = truth.len() as f64 / expected as f64;
    println!("sim_drive live: /truth {} of {expected} ({:.1} %), /tf {}", truth.len(), 100.0 * share, tf.len());
    assert!(share >= 0.95, "{:.1} % of /truth received", 100.0 * share);
    assert!(last >= CYCLES / 2, "the viewer saw the run (last cycle {last})");
    // /tf carries the true angles of the /truth record with its timestamp.
    let by_time: BTreeMap<u64, &serde_json::Value> = truth.iter().map(|(ns, v)| (*ns, v)).collect();
    let mut matched = 0;
    for (ns, v) in &tf {
        let Some(r) = by_time.get(ns) else { continue };
        for (k, t) in v["transforms"].as_array().unwrap()[..2].iter().enumerate() {
            let (z, w) = (t["rotation"]["z"].as_f64().unwrap(), t["rotation"]["w"].as_f64().unwrap());
            let q = r["q"][k].as_f64().unwrap();
            // base → link1 turns by q1 − 90° (q1 from the downward vertical).
            let offset = if k == 0 { live::arm_view::LINK1_AT_ZERO } else { 0.0 };
            let back = 2.0 * z.atan2(w) - offset;
            let d = (back - q + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            assert!(d.abs() < 1e-12, "joint {}: /tf {back} vs /truth {q} at {ns} ns", k + 1);
        }
        matched += 1;
    }
    assert!(matched as f64 >= 0.95 * truth.len() as f64, "{matched} /tf matched to /truth of {}", truth.len());
}
