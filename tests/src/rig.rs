//! The emulated drives on either bus, in-process (memory bus, emulator thread) or
//! over vcan (a `sim_drive` child process), and the CiA 402 master from `drivers`
//! run against them through the one harness every test and bench uses,
//! [`drivers::rig`].

use drivers::bus::memory::MemoryBus;
use drivers::bus::socketcan::SocketCanBus;
use drivers::bus::{Bus, Incoming};
use drivers::drive::{DriveEvent, JointFeedback, Phase};
use drivers::master::Master;
use drivers::rig::{Clock, Limits, Rig, Run};
use drivers::time::Duration;
use drivers::Frame;
use gateway::config::Setup;
use gateway::emulated::EmulatedSetup;
use sim_drive::{Emulator, EmulatorConfig, FaultSpec, Summary};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The default set-up (the paper's arm) with its emulator sections, wall-clock
/// timeouts widened: these tests run many emulators at once on a small shared
/// machine, and what they check must not hinge on how fast a thread gets scheduled.
pub fn setup() -> EmulatedSetup {
    let mut s =
        EmulatedSetup::load(&crate::repo_root().join("config/cicese-arm.toml")).unwrap_or_else(|e| panic!("{e}"));
    s.setup.bus.sdo_timeout_ms = 2000;
    s.setup.bus.boot_timeout_ms = 10_000;
    s.setup.bus.enable_step_timeout_ms = 5000;
    // The drives watch the gateway's heartbeat on the wall clock: that reaction
    // is tested on its own; elsewhere a test thread scheduled late must not
    // quick-stop the drives (nor the vendor watchdog, off unless a test turns it on).
    s.setup.bus.gateway_heartbeat_timeout_ms = 3000;
    s.sim.sim.vendor_rpdo_watchdog_ms = 0;
    s
}

/// The emulator's config for `setup`, lockstep, with `faults` in place of the
/// file's: each test injects exactly the faults it is about.
pub fn emulator_config(setup: &EmulatedSetup, faults: &[FaultSpec]) -> EmulatorConfig {
    EmulatorConfig { faults: faults.to_vec(), ..setup.emulator_config() }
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
        std::thread::sleep(std::time::Duration::from_millis(300));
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

/// The rig's bounds for `setup`: the bus config's reply supervision, the default
/// set-up, stop and spare bounds.
pub fn limits(setup: &Setup) -> Limits {
    Limits { missing_reply_cycles: setup.bus.missing_reply_cycles, ..Limits::default() }
}

/// A master for `setup`'s drives, made at `clock.now()`.
pub fn master(setup: &Setup, clock: &Clock) -> Master {
    Master::with_profiles(
        setup.bus.clone(),
        &setup.units(),
        &setup.drive_profiles(),
        Duration::from_secs_f64(setup.period),
        clock.now(),
    )
}

/// [`Rig::run`] of a master for `setup` over `bus`, on the wall clock (the
/// emulated drives keep their own time behind the bus): boot, configure, enable,
/// `cycles` running cycles with `torque(feedback)`, the safe stop. `stop_when`
/// begins the safe stop early when it returns true for an event.
///
/// Panics when the set-up does not finish within [`Limits::set_up`] or the run
/// outlasts its spare cycles without stopping: either is a hang, not a result.
pub fn run_master(
    setup: &Setup,
    bus: &mut dyn Bus,
    cycles: u64,
    mut torque: impl FnMut(&[JointFeedback]) -> [f64; 2],
    stop_when: impl FnMut(&DriveEvent) -> bool,
) -> Run {
    let clock = Clock::wall();
    let limits = limits(setup);
    let run = Rig::over_bus(master(setup, &clock), bus, clock)
        .with_limits(limits)
        .run(cycles, |fb, tau| tau.copy_from_slice(&torque(fb)), stop_when)
        .expect("bus");
    assert!(!matches!(run.phase, Phase::Booting | Phase::Configuring), "set-up did not finish: {:?}", run.events);
    assert!(
        run.phase == Phase::Stopped || run.cycles < cycles + limits.spare_cycles,
        "the run did not end: {:?}",
        run.events.last()
    );
    run
}

/// Read everything an observer endpoint has, until it has been quiet for 50 ms.
pub fn drain_log(tap: &mut dyn Bus) -> Vec<Frame> {
    let mut v = Vec::new();
    while let Ok(Some(x)) = tap.recv_timeout(Duration::from_millis(50)) {
        if let Incoming::Frame(f) = x {
            v.push(f);
        }
    }
    v
}

/// Gravity compensation from the joints' angles: keeps the arm where it is, so a
/// run shows that torque went through the whole chain.
pub fn hold_posture(setup: &Setup) -> impl FnMut(&[JointFeedback]) -> [f64; 2] + '_ {
    move |fb| {
        let q = arm::Vec2::new(fb[0].q, fb[1].q);
        let g = arm::gravity(&setup.arm, &q);
        [g[0], g[1]]
    }
}
