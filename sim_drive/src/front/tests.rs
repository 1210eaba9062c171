//! The fronts' timing models against the emulator: when the plant advances and
//! when samples go out, in lockstep and in real time.

use crate::emulator::{DriveModels, Emulator, EmulatorConfig, Pacing};
use crate::front::mit::MitDrives;
use crate::front::odrive::OdriveDrives;
use crate::plant::PlantConfig;
use arm::{ArmParams, DahlParams, FrictionModel};
use drivers::mit::{MitDrive, MitSettings};
use drivers::odrive::frames::{Message, RxSdo, SdoOpcode};
use drivers::odrive::{Endpoints, OdriveAxis, OdriveSettings};
use drivers::time::Instant;
use drivers::Frame;

const ENDPOINTS: Endpoints = Endpoints {
    watchdog_timeout: 153,
    enable_watchdog: 154,
    encoder_msg_rate_ms: 336,
    heartbeat_msg_rate_ms: 335,
    current_state: 142,
};

fn plant() -> PlantConfig {
    PlantConfig {
        friction: FrictionModel::Dahl(DahlParams { fv: [0.01, 0.01], fc: [0.05, 0.04], sigma0: [2.0, 1.5] }),
        substeps: 20,
        counts_per_rev: [16384, 16384],
        torque_limit: [3.5, 3.5],
        q0_deg: [60.0, 100.0],
    }
}

fn emulator(drives: DriveModels, pacing: Pacing) -> Emulator {
    Emulator::new(EmulatorConfig {
        arm: ArmParams::CICESE,
        plant: plant(),
        drives,
        period: 1e-3,
        pacing,
        faults: Vec::new(),
        disturbances: Vec::new(),
        seed: 1,
    })
}

fn odrive(pacing: Pacing) -> Emulator {
    let axis = |node| OdriveAxis { node, direction: 1, zero_offset_turns: 0.0 };
    let d = OdriveDrives { settings: OdriveSettings::with_endpoints(ENDPOINTS), axes: [axis(1), axis(2)] };
    emulator(DriveModels::Odrive(d), pacing)
}

fn us(t: u64) -> Instant {
    Instant::from_micros(t)
}

/// Every frame the emulator has for the bus, by id.
fn drain(e: &mut Emulator) -> Vec<Frame> {
    std::iter::from_fn(|| e.poll_frame()).collect()
}

fn estimates(frames: &[Frame]) -> usize {
    frames.iter().filter(|f| f.id() & 0x1F == 0x09).count()
}

fn torque(node: u8, t: f32) -> Frame {
    Message::SetInputTorque(t).encode(node)
}

/// Real time: with `encoder_msg_rate_ms` = 1, each axis sends its estimates
/// every millisecond of the wall clock on its own, with no command at all: the
/// samples are the drive's timer's, not the gateway's cycle's.
#[test]
fn odrive_estimates_follow_the_axes_timer_in_real_time() {
    let mut e = odrive(Pacing::Realtime);
    for node in [1, 2] {
        let w = RxSdo { opcode: SdoOpcode::Write, endpoint: 336, value: 1u32.to_le_bytes() };
        e.handle_frame(&Message::RxSdo(w).encode(node), us(0));
    }
    drain(&mut e);
    let mut times = Vec::new();
    for t in (0..=10_000).step_by(100) {
        e.handle_timeout(us(t));
        let f = drain(&mut e);
        for _ in 0..estimates(&f) {
            times.push(t);
        }
    }
    // Two axes, 0, 1, …, 10 ms: 11 each.
    assert_eq!(times.len(), 22, "{times:?}");
    assert!(times.chunks(2).enumerate().all(|(k, c)| c == [k as u64 * 1000, k as u64 * 1000]), "{times:?}");
    // The plant followed the wall clock meanwhile (an arm at rest, no torque: its time moves).
    assert!((e.plant().time() - 0.010).abs() < 1e-9, "{}", e.plant().time());
}

/// Lockstep: nothing moves on the wall clock; each round of Set_Input_Torque
/// (one per axis) advances the plant one period, and the estimates of the new
/// state go out once per round, at its first command.
#[test]
fn odrive_lockstep_advances_one_period_per_round_of_commands() {
    let mut e = odrive(Pacing::Lockstep);
    for node in [1, 2] {
        let w = RxSdo { opcode: SdoOpcode::Write, endpoint: 336, value: 1u32.to_le_bytes() };
        e.handle_frame(&Message::RxSdo(w).encode(node), us(0));
    }
    drain(&mut e);
    e.handle_timeout(us(50_000));
    assert_eq!(estimates(&drain(&mut e)), 0, "no estimates on the wall clock in lockstep");
    for round in 0..5u64 {
        e.handle_frame(&torque(1, 0.0), us(round * 7));
        let first = drain(&mut e);
        e.handle_frame(&torque(2, 0.0), us(round * 7 + 1));
        let second = drain(&mut e);
        assert_eq!((estimates(&first), estimates(&second)), (2, 0), "round {round}");
        // The first round starts the clock; each later one is a period.
        assert!((e.plant().time() - round as f64 * 1e-3).abs() < 1e-12, "round {round}: {}", e.plant().time());
    }
    assert_eq!(e.summary().syncs, 5);
}

fn mit(pacing: Pacing) -> Emulator {
    let motor = |node, model: &str| MitDrive { node, model: model.into(), direction: 1, zero_offset_rad: 0.0 };
    let d = MitDrives {
        settings: MitSettings::default(),
        drives: [motor(1, "AK80-9"), motor(2, "AK60-6")],
        can_timeout_ms: 0,
    };
    emulator(DriveModels::Mit(d), pacing)
}

/// A pure zero-torque command to motor `node` (AK80-9 and AK60-6 share p, v,
/// kp, kd ranges; t = 0 packs to the same code's neighbourhood either way).
fn zero(node: u8) -> Frame {
    let model = if node == 1 { "AK80-9" } else { "AK60-6" };
    let r = drivers::mit::ModelRanges::cubemars(model).expect("a CubeMars model");
    drivers::mit::packing::command_frame(node, &drivers::mit::Command::torque(0.0), &r)
}

/// MIT mode: every frame to a motor is answered at once, one reply each, with
/// the state at that instant; in lockstep a round (one frame per motor) is a
/// period of the plant.
#[test]
fn mit_replies_one_for_one_and_a_round_is_a_period() {
    let mut e = mit(Pacing::Lockstep);
    let exit = drivers::mit::Special::Exit;
    // The boot probes (exit motor mode) are answered but are not cycles.
    e.handle_frame(&exit.frame(1), us(0));
    assert_eq!((drain(&mut e).len(), e.summary().syncs), (1, 0));
    for round in 0..4u64 {
        for node in [1u8, 2] {
            e.handle_frame(&zero(node), us(round * 3));
            let replies = drain(&mut e);
            assert_eq!(replies.len(), 1, "round {round} motor {node}: {replies:?}");
            assert_eq!((replies[0].id(), replies[0].data()[0]), (0, node), "to the master id, from the motor");
        }
        assert!((e.plant().time() - round as f64 * 1e-3).abs() < 1e-12, "round {round}");
    }
    // Real time: the plant follows the frames' arrival on the wall clock.
    let mut r = mit(Pacing::Realtime);
    r.handle_frame(&zero(1), us(0));
    r.handle_frame(&zero(1), us(2500));
    assert!((r.plant().time() - 0.0025).abs() < 1e-12, "{}", r.plant().time());
}

/// Lockstep: the axes' heartbeats follow the rounds (a drive error is heard a
/// fixed number of cycles later); when the rounds stop (the gateway died), they
/// go on on the wall clock, as a real axis's do, so a tool on the bus sees the
/// axis idle after its watchdog.
#[test]
fn odrive_heartbeats_go_on_when_the_rounds_stop() {
    let mut e = odrive(Pacing::Lockstep);
    for node in [1, 2] {
        let w = RxSdo { opcode: SdoOpcode::Write, endpoint: 335, value: 10u32.to_le_bytes() };
        e.handle_frame(&Message::RxSdo(w).encode(node), us(0));
    }
    drain(&mut e);
    let heartbeats = |f: &[Frame]| f.iter().filter(|f| f.id() & 0x1F == 0x01).count();
    // 100 rounds at 10 µs of wall time each: 100 ms of the emulator's clock, so
    // ten heartbeats per axis, whatever the wall clock did.
    let mut n = 0;
    for round in 0..100u64 {
        e.handle_frame(&torque(1, 0.0), us(round * 10));
        e.handle_frame(&torque(2, 0.0), us(round * 10 + 5));
        e.handle_timeout(us(round * 10 + 6));
        n += heartbeats(&drain(&mut e));
    }
    assert!((18..=22).contains(&n), "{n} heartbeats in 100 rounds");
    // Then nothing from the gateway for 0.3 s of wall time.
    let mut n = 0;
    for t in (1..=300).map(|ms| 1000 + ms * 1000) {
        e.handle_timeout(us(t));
        n += heartbeats(&drain(&mut e));
    }
    assert!(n >= 2 * 25, "{n} heartbeats in 0.3 s without rounds");
}
