//! What several test binaries share: a control session on in-process emulated
//! drives, its cycles counted by the counting allocator.

use drivers::alloc_count::{allocs, counting};
use drivers::drive::Phase;
use drivers::time::Duration;
use gateway::control::Controller;
use gateway::emulated::EmulatedSetup;
use gateway::rt::{now, Pacing, Wake};
use gateway::session::Session;
use sim_drive::direct::DirectBus;
use std::sync::atomic::AtomicBool;

/// A session of `ctrl` on `e`'s in-process emulated drives, brought up and run 100
/// cycles (enabling, and warming up anything lazy), then 2000 cycles counted: the
/// allocations on this thread meanwhile, and the phase after. The test binary
/// installs `drivers::alloc_count::Counting` as its global allocator.
pub fn counted_cycles<C: Controller>(e: &EmulatedSetup, ctrl: C) -> (u64, Phase) {
    let setup = &e.setup;
    let (producer, _consumer) = rtrb::RingBuffer::new(setup.runtime.ring_capacity);
    let bus = DirectBus::new(e.emulator_config());
    let mut s = Session::new(setup, ctrl, Pacing::Lockstep, 10.0, bus, producer).unwrap();
    let wake = || Wake { at: now(), late: Duration::ZERO, overruns: 0 };
    let stop = AtomicBool::new(false);
    s.bring_up(&stop).expect("set-up");
    for _ in 0..100 {
        assert!(s.cycle(wake(), &stop));
    }
    let n0 = allocs();
    counting(true);
    for _ in 0..2000 {
        s.cycle(wake(), &stop);
    }
    counting(false);
    (allocs() - n0, s.drives().phase())
}
