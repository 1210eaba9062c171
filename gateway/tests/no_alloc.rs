//! The control cycle allocates nothing: a counting global allocator, armed on the
//! control thread only, around 2000 running cycles (controller, drive protocol —
//! CiA 402, ODrive, MIT mode — ring pushes, and the in-process emulator behind the
//! bus).

#![cfg(feature = "emulator")]

use drivers::alloc_count::{allocs, counting};
use drivers::drive::Phase;
use drivers::time::Duration;
use gateway::control::dahl::DahlLoop;
use gateway::control::FromSetup;
use gateway::emulated::EmulatedSetup;
use gateway::rt::{now, Pacing, Wake};
use gateway::session::Session;
use sim_drive::direct::DirectBus;
use std::sync::atomic::AtomicBool;

#[global_allocator]
static GLOBAL: drivers::alloc_count::Counting = drivers::alloc_count::Counting;

/// A session on `e`'s in-process emulated drives, brought up and run 100 cycles
/// (enabling, and warming up anything lazy), then 2000 cycles counted: the
/// allocations on this thread meanwhile, the log items pushed, and the phase after.
fn counted_cycles(e: &EmulatedSetup) -> (u64, usize, Phase) {
    let (n, logged, phase, _) = counted_cycles_with(e, false);
    (n, logged, phase)
}

/// [`counted_cycles`], with the plant's events handed to the session as
/// `gateway trial` does when `plant_events`; also the plant events logged.
fn counted_cycles_with(e: &EmulatedSetup, plant_events: bool) -> (u64, usize, Phase, usize) {
    let setup = &e.setup;
    let (producer, mut consumer) = rtrb::RingBuffer::new(setup.runtime.ring_capacity);
    let (plant_tx, mut plant_rx) = rtrb::RingBuffer::new(32);
    let mut bus = DirectBus::new(e.emulator_config());
    if plant_events {
        bus = bus.with_disturbance_events(plant_tx);
    }
    let mut s = Session::new(setup, DahlLoop::from_setup(setup), Pacing::Lockstep, 10.0, bus, producer).unwrap();
    if plant_events {
        s = s.with_plant_events(Box::new(move || plant_rx.pop().ok().map(|e| gateway::emulated::plant_event(&e))));
    }
    let wake = || Wake { at: now(), late: Duration::ZERO, overruns: 0 };
    let stop = AtomicBool::new(false);
    s.bring_up(&stop).expect("set-up");
    for _ in 0..100 {
        assert!(s.cycle(wake(), &stop));
    }
    assert_eq!(s.drives().phase(), Phase::Running, "{}: enabled within 100 cycles", setup.name);
    let before = consumer.slots();
    let n0 = allocs();
    counting(true);
    for _ in 0..2000 {
        s.cycle(wake(), &stop);
    }
    counting(false);
    let (n, logged, phase) = (allocs() - n0, consumer.slots() - before, s.drives().phase());
    let mut plant = 0;
    while let Ok(item) = consumer.pop() {
        if let gateway::log::LogItem::Event(gateway::log::EventRecord {
            event: gateway::log::Event::Plant(_), ..
        }) = item
        {
            plant += 1;
        }
    }
    (n, logged, phase, plant)
}

#[test]
fn running_cycles_do_not_allocate() {
    let (n, logged, _) = counted_cycles(&EmulatedSetup::embedded_default());
    // The cycles did run and log: about 8 items each (control, timing, 5 frames).
    assert!(logged >= 2000 * 7, "only {logged} log items in 2000 cycles");
    assert_eq!(n, 0, "{n} allocations in 2000 control cycles");
    drivers::alloc_count::assert_counting();
}

const SETUPS: [&str; 2] = [
    concat!(env!("CARGO_MANIFEST_DIR"), "/../config/odrive-arm.toml"),
    concat!(env!("CARGO_MANIFEST_DIR"), "/../config/mit-ak80-arm.toml"),
];

/// The same on the other protocols' set-ups (one global allocator per test
/// binary: here, beside the CiA 402 one).
#[test]
fn running_cycles_do_not_allocate_on_odrive_and_mit() {
    for path in SETUPS {
        let (n, logged, phase) = counted_cycles(&EmulatedSetup::load(std::path::Path::new(path)).unwrap());
        // The cycles did run and log: about 6 items each (control, timing, 2 commands,
        // 2 replies or estimates), and the trial is still running.
        assert!(logged >= 2000 * 6, "{path}: only {logged} log items in 2000 cycles");
        assert_eq!(phase, Phase::Running, "{path}: still running");
        assert_eq!(n, 0, "{path}: {n} allocations in 2000 control cycles");
    }
    drivers::alloc_count::assert_counting();
}

/// Disturbances in the plant (a tip force, then the tip held) begin and end
/// within the counted cycles, their events pass from the emulator to the log:
/// still nothing allocated.
#[test]
fn running_cycles_with_disturbances_do_not_allocate() {
    let text = format!(
        "{}\n[[disturbances]]\nkind = \"tip_force\"\nat_s = 1.6\nduration_s = 0.1\nforce_random = {{ magnitude = 5.0 }}\n\
         \n[[disturbances]]\nkind = \"hold_tip\"\nat_s = 1.8\nduration_s = 0.02\n",
        gateway::config::DEFAULT_TOML
    );
    let e = EmulatedSetup::parse(&text, "disturbed.toml").unwrap_or_else(|e| panic!("{e}"));
    let (n, logged, phase, plant) = counted_cycles_with(&e, true);
    assert_eq!(phase, Phase::Running, "still running");
    assert!(logged >= 2000 * 7, "only {logged} log items in 2000 cycles");
    assert_eq!(plant, 4, "two starts and two ends logged");
    assert_eq!(n, 0, "{n} allocations in 2000 disturbed control cycles");
    drivers::alloc_count::assert_counting();
}
