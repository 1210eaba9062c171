//! The serve loop with the bus model on: the drives' answers come back no earlier
//! than the wire and the drives' processing make possible (a lower bound from
//! causality only: a busy machine may add any delay, never remove one), the truth
//! carries the host's CLOCK_MONOTONIC, and the loop allocates nothing per frame.

#[global_allocator]
static GLOBAL: drivers::alloc_count::Counting = drivers::alloc_count::Counting;

use drivers::bus::memory::MemoryBus;
use drivers::bus::{Bus, Incoming};
use drivers::time::{Duration, Instant};
use drivers::Frame;
use sim_drive::config::SimSetup;
use sim_drive::link::{Link, LinkConfig};
use sim_drive::{Emulator, EmulatorConfig, Pacing, Summary, TruthRecord};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

const CICESE: &str = include_str!("../../config/cicese-arm.toml");

fn emulator() -> Emulator {
    let setup = SimSetup::parse(CICESE, "config/cicese-arm.toml").expect("shipped set-up");
    Emulator::new(EmulatorConfig::from_setup(&setup, Pacing::Realtime))
}

fn f(s: &str) -> Frame {
    Frame::parse(s).unwrap()
}

const PROCESSING: Duration = Duration::from_micros(100);

fn link() -> LinkConfig {
    LinkConfig::modelled(1_000_000, Duration::from_millis(1), PROCESSING, 0.0)
}

/// The next data frame on `port` within 2 s, and when it came.
fn next(port: &mut dyn Bus) -> (Frame, std::time::Instant) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        assert!(!left.is_zero(), "no frame from the emulator");
        if let Ok(Some(Incoming::Frame(x))) = port.recv_timeout(Duration::from(left)) {
            return (x, std::time::Instant::now());
        }
    }
}

/// The emulator served on one port of a memory bus, with the bus model on, in a
/// thread; `truth` gets every record in that thread.
fn serve(
    bus: &MemoryBus,
    stop: &Arc<AtomicBool>,
    mut truth: impl FnMut(&TruthRecord) + Send + 'static,
) -> std::thread::JoinHandle<Summary> {
    let mut port = bus.port(false, &sim_drive::run::acceptance(&[1, 2]));
    let s = stop.clone();
    std::thread::spawn(move || {
        let mut emu = emulator();
        sim_drive::run::serve_with(&mut emu, &mut port, &link(), &s, |t| truth(t), |_, _, _| {}).expect("memory bus")
    })
}

/// At 1 Mbit/s a SYNC takes 51 bit times (48 to its end of frame); the drives
/// answer 100 µs after that; TPDO1 of node 1 at the initial posture,
/// `181#4002AA9A02000000`, takes 120 bits (117 to its end), node 2's
/// `182#40021CC702000000` 121 (118), after node 1's (it wins arbitration):
/// node 1's TPDO can be back 48 + 100 + 117 = 265 µs after the SYNC was sent at
/// the earliest, node 2's 48 + 100 + 120 + 118 = 386 µs. (Bit strings in
/// `drivers::frame_bits`' tests; these two worked out the same way.)
#[test]
fn the_tpdos_come_back_no_earlier_than_the_wire_and_the_drives_allow() {
    let bus = MemoryBus::new();
    let stop = Arc::new(AtomicBool::new(false));
    let records = Arc::new(std::sync::Mutex::new(Vec::new()));
    let r = records.clone();
    let server = serve(&bus, &stop, move |t| r.lock().unwrap().push(*t));
    let mut gateway = bus.port(false, &[]);
    let boot: Vec<String> = (0..2).map(|_| next(&mut gateway).0.to_string()).collect();
    assert_eq!(boot, ["701#00", "702#00"], "the boot-up messages, lower id first");
    gateway.send(&f("000#0100")).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));

    let mono_before = sim_drive::run::mono_ns();
    let t0 = std::time::Instant::now();
    gateway.send(&f("080#")).unwrap();
    let (a, ta) = next(&mut gateway);
    let (b, tb) = next(&mut gateway);
    assert_eq!((a.to_string(), b.to_string()), ("181#4002AA9A02000000".into(), "182#40021CC702000000".into()));
    assert_eq!(
        [a, b].map(|x| drivers::frame_bits::bits_on_wire(&x)),
        [120, 121],
        "the counts worked out by hand above"
    );
    let (da, db) = (ta - t0, tb - t0);
    println!("TPDOs back after {da:?} and {db:?} (at least 265 µs and 386 µs)");
    assert!(da >= std::time::Duration::from_micros(265), "node 1's TPDO after {da:?}");
    assert!(db >= std::time::Duration::from_micros(386), "node 2's TPDO after {db:?}");

    stop.store(true, Ordering::Relaxed);
    let summary = server.join().expect("server");
    let records = records.lock().unwrap();
    let sync = records.first().expect("the SYNC's truth");
    // The cycle began at the SYNC's end of frame, 48 µs after it was sent at
    // the earliest, on CLOCK_MONOTONIC; CiA 402 applies the torque at the SYNC.
    assert!(sync.mono_ns >= mono_before + 48_000, "{} vs {mono_before}", sync.mono_ns);
    assert_eq!(sync.applied_mono_ns, [sync.mono_ns; 2]);
    assert_eq!(sync.late_frames, 0);
    println!("{summary:?}");
    assert!(summary.bus_model && summary.processing_delay_us == 100 && summary.drift_ppm == 0.0);
    // Boot-ups, NMT, SYNC, two TPDOs.
    assert_eq!((summary.wire_frames, summary.late_frames, summary.wire_refused), (6, 0, 0));
    assert!(summary.bus_load_percent > 0.0 && summary.bus_load_percent < 10.0, "{summary:?}");
}

/// A cycle as a gateway sends it: SYNC, then both RPDOs.
const CYCLE: [&str; 3] = ["080#", "201#0F00E803", "202#0F00E803"];

/// The serve loop's steady state allocates nothing: 1000 cycles against the
/// emulator served on a memory bus with the bus model on, counted in the
/// serving thread (from its 200th truth record to its 1200th).
#[test]
fn the_serve_loop_with_the_bus_model_does_not_allocate() {
    let bus = MemoryBus::new();
    let stop = Arc::new(AtomicBool::new(false));
    let counted = Arc::new(AtomicU64::new(u64::MAX));
    let c = counted.clone();
    let mut before = 0;
    let server = serve(&bus, &stop, move |t| {
        if t.sync == 200 {
            before = drivers::alloc_count::allocs();
            drivers::alloc_count::counting(true);
        }
        if t.sync == 1200 {
            drivers::alloc_count::counting(false);
            c.store(drivers::alloc_count::allocs() - before, Ordering::Relaxed);
        }
    });
    let mut gateway = bus.port(false, &[]);
    for _ in 0..2 {
        next(&mut gateway);
    }
    gateway.send(&f("000#0100")).unwrap();
    // Heartbeats every 10 ms on both drives: their timers run too.
    for sdo in ["601#2B1710000A000000", "602#2B1710000A000000"] {
        gateway.send(&f(sdo)).unwrap();
        while next(&mut gateway).0.id() & 0x780 != 0x580 {} // the reply, past heartbeats
    }
    let frames: Vec<Frame> = CYCLE.iter().map(|s| f(s)).collect();
    for _ in 0..1250 {
        for x in &frames {
            gateway.send(x).unwrap();
        }
        let mut tpdos = 0;
        while tpdos < 2 {
            if next(&mut gateway).0.id() & 0x780 == 0x180 {
                tpdos += 1;
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let summary = server.join().expect("server");
    assert!(summary.syncs >= 1250 && summary.wire_frames > 5000, "{summary:?}");
    assert_eq!(counted.load(Ordering::Relaxed), 0, "allocations in the serving thread over 1000 cycles");
    drivers::alloc_count::assert_counting();
}

/// The same loop on made-up instants, through the [`Link`] alone: a 1 ms cycle
/// of SYNC and RPDOs, the emulator's deadlines and the wire's deliveries woken
/// for exactly; everything the drives send is on the transport at its end of
/// frame, and nothing allocates.
#[test]
fn the_link_on_virtual_time_delivers_at_end_of_frame_without_allocating() {
    let mut emu = emulator();
    let mut link = Link::new(link(), 0);
    link.start(&mut emu);
    let mut out: Vec<(Instant, Frame)> = Vec::with_capacity(16_384);
    let run = |emu: &mut Emulator, link: &mut Link, from: u64, cycles: u64, out: &mut Vec<(Instant, Frame)>| {
        let frames = CYCLE.map(f);
        for k in from..from + cycles {
            let start = Instant::from_micros(1000 * k);
            for x in &frames {
                link.receive(emu, x, start);
            }
            let end = Instant::from_micros(1000 * (k + 1));
            let mut now = start;
            loop {
                link.handle_timeout(emu, now);
                while let Some(x) = link.poll_transmit(emu) {
                    if out.len() < out.capacity() {
                        out.push((now, x));
                    }
                }
                while link.poll_truth(emu).is_some() {}
                match link.next_deadline(emu) {
                    Some(d) if d < end && d > now => now = d,
                    _ => break,
                }
            }
        }
    };
    link.receive(&mut emu, &f("000#0100"), Instant::ZERO);
    link.receive(&mut emu, &f("601#2B1710000A000000"), Instant::ZERO);
    run(&mut emu, &mut link, 1, 100, &mut out);
    let n = drivers::alloc_count::allocations(|| run(&mut emu, &mut link, 101, 1000, &mut out));
    assert_eq!(n, 0, "allocations in 1000 cycles");
    drivers::alloc_count::assert_counting();
    // Node 1's TPDO can be on the transport 48 + 100 + 117 = 265 µs into its
    // cycle at the earliest (the SYNC's end of frame, the processing delay, its
    // own bits to end of frame); here the RPDOs, waiting since the cycle began,
    // take the wire first, and it comes later still.
    let tpdo1: Vec<u64> = out.iter().filter(|(_, x)| x.id() == 0x181).map(|(t, _)| t.as_nanos() % 1_000_000).collect();
    assert!(tpdo1.len() >= 1100);
    assert!(tpdo1.iter().all(|&t| t >= 265_000), "{:?}", &tpdo1[..10]);
    let s = link.wire_stats().unwrap();
    assert_eq!((s.late, s.dropped, s.backlog), (0, 0, 0), "{s:?}");
}
