//! A CANopen master from `drivers`, written for these tests, run against the
//! emulated drives on either bus: in-process (memory bus, emulator thread) or over
//! vcan (a `sim_drive` child process).

use drivers::bus::memory::MemoryBus;
use drivers::bus::socketcan::SocketCanBus;
use drivers::bus::{Bus, Incoming};
use drivers::master::{DriveFeedback, Master, MasterEvent, Phase};
use drivers::Frame;
use gateway::config::Setup;
use sim_drive::{Emulator, EmulatorConfig, FaultSpec, Pacing, Summary};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The default set-up (the paper's arm), with wall-clock timeouts widened: these
/// tests run many emulators at once on a small shared machine, and what they check
/// must not hinge on how fast a thread gets scheduled.
pub fn setup() -> Setup {
    let mut s = Setup::load(&crate::repo_root().join("config/cicese-arm.toml")).unwrap_or_else(|e| panic!("{e}"));
    s.bus.sdo_timeout_ms = 2000;
    s.bus.boot_timeout_ms = 10_000;
    s.bus.enable_step_timeout_ms = 5000;
    // The drives' wall-clock RPDO watchdog is tested on its own; elsewhere a test
    // thread that is scheduled late must not quick-stop the drives.
    s.sim.rpdo_timeout_ms = 0;
    s
}

/// The emulator's config for `setup`, lockstep, with `faults`.
pub fn emulator_config(setup: &Setup, faults: &[FaultSpec]) -> EmulatorConfig {
    EmulatorConfig {
        arm: setup.arm,
        plant: setup.plant,
        drives: [setup.drives[0], setup.drives[1]],
        period: setup.period,
        pacing: Pacing::Lockstep,
        rpdo_timeout_syncs: setup.sim.rpdo_timeout_syncs,
        rpdo_timeout_ms: setup.sim.rpdo_timeout_ms,
        faults: faults.to_vec(),
        seed: setup.sim.seed,
    }
}

/// Emulated drives somewhere on a bus.
pub enum Drives {
    /// A thread serving the emulator on a memory bus.
    InProcess {
        /// The bus.
        bus: MemoryBus,
        /// Set to stop the thread.
        stop: Arc<AtomicBool>,
        /// The thread, giving the emulator's summary.
        thread: Option<JoinHandle<Summary>>,
    },
    /// A `sim_drive` process on a SocketCAN interface.
    Vcan {
        /// The interface.
        iface: String,
        /// The process.
        child: Child,
    },
}

impl Drives {
    /// Start the emulator in this process.
    pub fn in_process(cfg: EmulatorConfig) -> Drives {
        let bus = MemoryBus::new();
        let mut port = bus.port(false, &[]);
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut emu = Emulator::new(cfg);
            sim_drive::run::serve(&mut emu, &mut port, &s, |_| {}).expect("memory bus")
        });
        Drives::InProcess { bus, stop, thread: Some(thread) }
    }

    /// Start `sim_drive --lockstep` on `iface` with the default config and `args`.
    pub fn vcan(iface: &str, args: &[&str]) -> Drives {
        let config = crate::repo_root().join("config/cicese-arm.toml");
        let child = Command::new(crate::workspace_bin("sim_drive"))
            .args(["--iface", iface, "--config"])
            .arg(&config)
            .arg("--lockstep")
            .args(args)
            .stdout(Stdio::piped())
            .spawn()
            .expect("start sim_drive");
        // Its boot-up messages go out at start; give it a moment to open the socket.
        std::thread::sleep(Duration::from_millis(300));
        Drives::Vcan { iface: iface.to_string(), child }
    }

    /// A bus endpoint for a master or an observer.
    pub fn endpoint(&self) -> Box<dyn Bus> {
        match self {
            Drives::InProcess { bus, .. } => Box::new(bus.port(false, &[])),
            Drives::Vcan { iface, .. } => Box::new(SocketCanBus::open(iface, &[], false).expect("open vcan")),
        }
    }

    /// Stop the emulator; returns its summary line (JSON for the process).
    pub fn finish(mut self) -> String {
        match &mut self {
            Drives::InProcess { stop, thread, .. } => {
                stop.store(true, Ordering::Relaxed);
                let s = thread.take().expect("thread").join().expect("emulator thread");
                format!("{s:?}")
            }
            Drives::Vcan { child, .. } => {
                // SIGTERM: sim_drive ends cleanly and prints its summary.
                signal(child, libc::SIGTERM);
                let mut out = String::new();
                if let Some(mut so) = child.stdout.take() {
                    use std::io::Read;
                    let _ = so.read_to_string(&mut out);
                }
                let _ = child.wait();
                out
            }
        }
    }
}

/// Send `sig` to a child process.
pub fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill(2) with a pid this process spawned and has not yet reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

impl Drop for Drives {
    /// A test that panics must not leave `sim_drive` running on the bus.
    fn drop(&mut self) {
        match self {
            Drives::Vcan { child, .. } => {
                if let Ok(None) = child.try_wait() {
                    signal(child, libc::SIGKILL);
                    let _ = child.wait();
                }
            }
            Drives::InProcess { stop, thread, .. } => {
                stop.store(true, Ordering::Relaxed);
                if let Some(t) = thread.take() {
                    let _ = t.join();
                }
            }
        }
    }
}

/// What a master run saw.
#[derive(Debug, Default)]
pub struct MasterRun {
    /// Feedback of both drives, per cycle run.
    pub feedback: Vec<[DriveFeedback; 2]>,
    /// Everything the master reported.
    pub events: Vec<MasterEvent>,
    /// The phase at the end.
    pub phase: Option<Phase>,
    /// Cycles in which a drive's TPDO was missing.
    pub missing_cycles: u64,
    /// Cycle at which the safe stop began, if it did.
    pub stop_cycle: Option<u64>,
}

/// Drive the master over `bus`: boot, configure, enable, then `cycles` cycles with
/// `torque(feedback)`, then the safe stop. `stop_when` ends the run early (safe stop)
/// when it returns true for an event.
pub fn run_master(
    setup: &Setup,
    bus: &mut dyn Bus,
    cycles: usize,
    mut torque: impl FnMut(&[DriveFeedback; 2]) -> [f64; 2],
    mut stop_when: impl FnMut(&MasterEvent, &Master) -> bool,
) -> MasterRun {
    let start = Instant::now();
    let now = || start.elapsed().as_micros() as u64;
    let mut m = Master::new(setup.bus.clone(), &setup.drives, (setup.period * 1e6) as u32, now());
    let mut run = MasterRun::default();
    let mut stopping = false;
    let flush = |m: &mut Master, bus: &mut dyn Bus| {
        while let Some(f) = m.poll_frame() {
            bus.send(&f).expect("send");
        }
    };
    let drain = |m: &mut Master,
                 run: &mut MasterRun,
                 stopping: &mut bool,
                 stop_when: &mut dyn FnMut(&MasterEvent, &Master) -> bool| {
        while let Some(e) = m.poll_event() {
            if !*stopping && stop_when(&e, m) {
                *stopping = true;
                run.stop_cycle = Some(m.cycle());
                m.safe_stop(now());
            }
            if matches!(e, MasterEvent::Failed(_)) {
                *stopping = true;
            }
            run.events.push(e);
        }
    };
    // Boot and set-up: frames both ways until the master wants cycles.
    let deadline = Instant::now() + Duration::from_secs(20);
    while m.phase() == Phase::Booting || m.phase() == Phase::Configuring {
        flush(&mut m, bus);
        if let Ok(Some(Incoming::Frame(f))) = bus.recv_timeout(Duration::from_millis(5)) {
            m.handle_frame(&f, now());
        }
        m.handle_timeout(now());
        drain(&mut m, &mut run, &mut stopping, &mut stop_when);
        assert!(Instant::now() < deadline, "set-up did not finish: {:?}", run.events);
    }
    // Cycles (enable, run, stop).
    let mut k = 0usize;
    let mut stop_cycles = 0;
    while m.phase() != Phase::Stopped {
        m.begin_cycle();
        flush(&mut m, bus);
        let wait_until = Instant::now() + Duration::from_millis(300);
        while !m.replies_complete() && Instant::now() < wait_until {
            match bus.recv_timeout(Duration::from_millis(20)) {
                Ok(Some(Incoming::Frame(f))) => m.handle_frame(&f, now()),
                Ok(_) => {}
                Err(e) => panic!("bus: {e}"),
            }
        }
        // Late frames of this cycle (EMCY after the TPDO) are read before deciding.
        while let Ok(Some(Incoming::Frame(f))) = bus.try_recv() {
            m.handle_frame(&f, now());
        }
        m.handle_timeout(now());
        let fb = [*m.feedback(0), *m.feedback(1)];
        if !m.replies_complete() {
            run.missing_cycles += 1;
        }
        m.end_cycle(&torque(&fb), now());
        flush(&mut m, bus);
        if m.phase() == Phase::Running {
            run.feedback.push(fb);
            k += 1;
            if k >= cycles && !stopping {
                stopping = true;
                m.safe_stop(now());
            }
        }
        if !stopping
            && (0..2).any(|i| m.missed_cycles(i) >= setup.bus.missing_reply_cycles)
            && matches!(m.phase(), Phase::Running | Phase::Enabling)
        {
            stopping = true;
            run.stop_cycle = Some(m.cycle());
            m.safe_stop(now());
        }
        drain(&mut m, &mut run, &mut stopping, &mut stop_when);
        if stopping {
            stop_cycles += 1;
            if stop_cycles > 200 {
                break;
            }
        }
        assert!(m.cycle() < (cycles as u64 + 400), "the run did not end: {:?}", run.events.last());
    }
    run.phase = Some(m.phase());
    run
}

/// Read everything an observer endpoint has, as candump-style lines.
pub fn drain_log(tap: &mut dyn Bus) -> Vec<Frame> {
    let mut v = Vec::new();
    while let Ok(Some(x)) = tap.recv_timeout(Duration::from_millis(50)) {
        if let Incoming::Frame(f) = x {
            v.push(f);
        }
    }
    v
}

/// Gravity compensation from the drives' positions: keeps the arm where it is,
/// so a run shows that torque went through the whole chain.
pub fn hold_posture(setup: &Setup) -> impl FnMut(&[DriveFeedback; 2]) -> [f64; 2] + '_ {
    move |fb| {
        let q = arm::Vec2::new(fb[0].q, fb[1].q);
        let g = arm::gravity(&setup.arm, &q);
        [g[0], g[1]]
    }
}
