//! The disturbances in the plant against facts that do not come from the plant's
//! own code: closed forms of the rigid-body model (a tip force's first
//! acceleration, a payload's gravity torque, an impact's conserved momentum, the
//! held tip's static deflection), the work-energy theorem under RK4, a blocked
//! joint's angle kept to the bit; and the emulator with disturbances: set-up
//! syntax and its messages, events, truth records, repeatable runs (twice the same,
//! and the same served over a bus as reached directly), no allocation.

use arm::{ArmParams, DahlParams, FrictionModel, Mat2, Vec2};
use drivers::bus::memory::MemoryBus;
use drivers::master::Master;
use drivers::rig::{Clock, Limits, Rig};
use drivers::time::Duration;
use sim_drive::config::SimSetup;
use sim_drive::disturbances::{
    DisturbanceEvent, DisturbanceKind, DisturbanceSpec, Effect, Schedule, HOLD_STIFFNESS_N_M,
};
use sim_drive::emulator::EmulatorEvent;
use sim_drive::{Emulator, EmulatorConfig, Pacing, Plant, PlantConfig, PlantState, TruthRecord};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[global_allocator]
static GLOBAL: drivers::alloc_count::Counting = drivers::alloc_count::Counting;

use drivers::alloc_count::allocations;

const CICESE_TOML: &str = include_str!("../../config/cicese-arm.toml");
const HOLD_TIP_TOML: &str = include_str!("../../config/disturbances/hold-tip.toml");

fn dahl() -> FrictionModel {
    FrictionModel::Dahl(DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] })
}

/// No friction at all: fv = 0 and σ0 = 0 (z moves, but exerts nothing).
fn frictionless() -> FrictionModel {
    FrictionModel::Dahl(DahlParams { fv: [0.0, 0.0], fc: [1.0, 1.0], sigma0: [0.0, 0.0] })
}

fn plant(arm: ArmParams, friction: FrictionModel, period: f64, substeps: u32) -> Plant {
    let cfg = PlantConfig {
        friction,
        substeps,
        counts_per_rev: [1_024_000, 655_360],
        torque_limit: [200.0, 15.0],
        q0_deg: [60.0, 100.0],
    };
    Plant::new(arm, &cfg, period)
}

fn at_rest(q: Vec2) -> PlantState {
    PlantState { q, qd: Vec2::zeros(), z: Vec2::zeros() }
}

fn spec(kind: DisturbanceKind, at_s: f64, duration_s: Option<f64>) -> DisturbanceSpec {
    DisturbanceSpec {
        kind,
        at_s,
        at_jitter_s: 0.0,
        duration_s,
        force: None,
        force_random: None,
        joint: None,
        mass_kg: None,
        stiffness_n_m: None,
        damping_n_s_m: None,
        max_force_n: None,
    }
}

fn tip_force(at_s: f64, duration_s: f64, f: [f64; 2]) -> DisturbanceSpec {
    DisturbanceSpec { force: Some(f), ..spec(DisturbanceKind::TipForce, at_s, Some(duration_s)) }
}

fn hold_joint(joint: u8, at_s: f64, duration_s: f64) -> DisturbanceSpec {
    DisturbanceSpec { joint: Some(joint), ..spec(DisturbanceKind::HoldJoint, at_s, Some(duration_s)) }
}

fn payload(at_s: f64, mass_kg: f64) -> DisturbanceSpec {
    DisturbanceSpec { mass_kg: Some(mass_kg), ..spec(DisturbanceKind::Payload, at_s, None) }
}

fn hold_tip(at_s: f64, duration_s: f64) -> DisturbanceSpec {
    spec(DisturbanceKind::HoldTip, at_s, Some(duration_s))
}

fn disturb(p: &mut Plant, list: &[DisturbanceSpec]) {
    let arm = *p.arm();
    p.set_disturbances(Schedule::resolve(list, 1, &arm).unwrap());
}

fn events(p: &mut Plant) -> Vec<DisturbanceEvent> {
    std::iter::from_fn(|| p.poll_disturbance_event()).collect()
}

/// A tip force on the arm at rest, gravity and friction off, accelerates it at
/// q̈ = M(q)⁻¹ J(q)ᵀ F (the rigid-body model, (2) with τ = Jᵀ F): after one
/// sub-step h from rest, q̇ = q̈ h and q = q̈ h²/2 up to terms in h³ (q̈ changes
/// only as q does).
#[test]
fn a_tip_force_accelerates_the_arm_at_rest_as_m_inverse_j_transpose_f() {
    let arm = ArmParams { g: 0.0, ..ArmParams::CICESE };
    let h = 1e-4;
    let q0 = Vec2::new(0.7, 1.9);
    let f = [12.0, -20.0];
    let mut p = plant(arm, frictionless(), h, 1);
    p.set_state(at_rest(q0));
    disturb(&mut p, &[tip_force(0.0, 1.0, f)]);
    p.advance(h);
    let m = arm::inertia(&arm, &q0);
    let want = m.try_inverse().unwrap() * arm::jacobian(&arm, &q0).transpose() * Vec2::from(f);
    let got = p.state().qd / h;
    println!("q̈ after one sub-step {got:?}, closed form {want:?}");
    assert!((got - want).norm() < 1e-6 * want.norm(), "{got} vs {want}");
    assert!((p.state().q - q0 - want * (h * h / 2.0)).norm() < 1e-6 * want.norm() * h * h);
    // The truth's external load: F on the tip, Jᵀ F at the joints.
    let ext = p.external();
    assert_eq!(ext.f_tip, Vec2::from(f));
    let jt_f = arm::jacobian(&arm, &p.state().q).transpose() * Vec2::from(f);
    assert!((ext.tau - jt_f).norm() < 1e-12);
}

/// With friction off and no motor torque, a constant tip force F acting from
/// t0 to t1 changes the arm's energy K + U by the work it does, F·(y(t1) − y(t0));
/// before and after, the energy stays. RK4 at 0.1 ms holds both to 1e-7 of the
/// energy scale m·g·l.
#[test]
fn a_tip_force_changes_the_energy_by_its_work() {
    let mut p = plant(ArmParams::CICESE, frictionless(), 1e-3, 10);
    p.set_state(PlantState { q: Vec2::new(1.2, -0.7), qd: Vec2::new(0.5, 2.0), z: Vec2::zeros() });
    let f = Vec2::new(15.0, -25.0);
    disturb(&mut p, &[tip_force(0.1, 0.3, f.into())]);
    let tip = |p: &Plant| arm::forward(p.arm(), &p.state().q);
    let e0 = p.energy();
    for _ in 0..100 {
        p.advance(1e-3);
    }
    let (e1, y1) = (p.energy(), tip(&p));
    for _ in 0..300 {
        p.advance(1e-3);
    }
    let (e2, y2) = (p.energy(), tip(&p));
    for _ in 0..100 {
        p.advance(1e-3);
    }
    let e3 = p.energy();
    let work = f.dot(&(y2 - y1));
    let scale = ArmParams::CICESE.lumped()[3];
    println!("work {work:.6} J, ΔE {:.6} J, drift before {:.2e}, after {:.2e}", e2 - e1, e1 - e0, e3 - e2);
    assert!(work.abs() > 0.5, "the force did work: {work} J");
    assert!(((e2 - e1) - work).abs() < 1e-7 * scale, "ΔE {} vs work {work}", e2 - e1);
    assert!((e1 - e0).abs() < 1e-7 * scale && (e3 - e2).abs() < 1e-7 * scale);
    let ev = events(&mut p);
    assert!(matches!(ev[..], [DisturbanceEvent::Started { index: 0, .. }, DisturbanceEvent::Ended { index: 0, .. }]));
    assert!((ev[0].t() - 0.1).abs() < 1e-9 && (ev[1].t() - 0.4).abs() < 1e-9, "{ev:?}");
}

/// A blocked joint keeps its angle to the bit and its velocity at zero while the
/// other joint falls under gravity; released, it moves again.
#[test]
fn a_held_joint_keeps_its_angle_exactly_while_the_other_moves() {
    for joint in [1u8, 2] {
        let mut p = plant(ArmParams::CICESE, dahl(), 1e-3, 10);
        p.set_state(at_rest(Vec2::new(1.0, 1.2)));
        disturb(&mut p, &[hold_joint(joint, 0.2, 0.5)]);
        let (i, other) = (joint as usize - 1, 2 - joint as usize);
        for _ in 0..200 {
            p.advance(1e-3);
        }
        let (held_at, other_at) = (p.state().q[i], p.state().q[other]);
        assert!(p.state().qd[i].abs() > 0.05, "joint {joint} was moving before: {:?}", p.state());
        for _ in 0..500 {
            p.advance(1e-3);
            assert_eq!(p.state().q[i], held_at, "joint {joint} held");
            assert_eq!(p.state().qd[i], 0.0);
            assert!(p.disturbances().held()[i]);
        }
        assert!((p.state().q[other] - other_at).abs() > 0.01, "the other joint moved: {:?}", p.state());
        for _ in 0..50 {
            p.advance(1e-3);
        }
        assert!(!p.disturbances().held()[i]);
        assert!((p.state().q[i] - held_at).abs() > 1e-4, "joint {joint} free again");
        let ev = events(&mut p);
        assert_eq!(ev.len(), 2);
        assert_eq!(
            ev[0],
            DisturbanceEvent::Started {
                index: 0,
                t: ev[0].t(),
                effect: Effect::HoldJoint { joint: i },
                tip: match ev[0] {
                    DisturbanceEvent::Started { tip, .. } => tip,
                    _ => unreachable!(),
                }
            }
        );
    }
}

/// The obstacle's impulse acts on the blocked joint only, so the other joint's
/// generalized momentum (M q̇) is the same just before and after the impact
/// (a sub-step of 1 ns, gravity and friction off: nothing else acts meanwhile).
#[test]
fn blocking_a_moving_joint_conserves_the_other_joints_momentum() {
    let arm = ArmParams { g: 0.0, ..ArmParams::CICESE };
    let h = 1e-9;
    let (q, qd) = (Vec2::new(0.4, 1.3), Vec2::new(1.5, -2.0));
    for joint in [1u8, 2] {
        let mut p = plant(arm, frictionless(), h, 1);
        p.set_state(PlantState { q, qd, z: Vec2::zeros() });
        disturb(&mut p, &[hold_joint(joint, 0.0, 1.0)]);
        p.advance(h);
        let (i, other) = (joint as usize - 1, 2 - joint as usize);
        let m = arm::inertia(&arm, &q);
        let (before, after) = (m * qd, m * p.state().qd);
        assert_eq!(p.state().qd[i], 0.0);
        assert!((before[other] - after[other]).abs() < 1e-6, "{before} → {after}");
        assert!(p.energy() < arm::kinetic_energy(&arm, &q, &qd), "an inelastic impact loses energy");
    }
}

/// A point mass m at the tip adds m·g·(its horizontal lever) to each joint's
/// gravity torque: Δg = m g [l1 s1 + l2 s12, l2 s12] (the gradient of m g y2).
/// The arm at rest, its motors giving the unloaded arm's gravity plus that closed
/// form, does not move once the payload is on; given the unloaded gravity alone,
/// it sags.
#[test]
fn a_payload_shifts_the_gravity_torque_by_m_g_times_its_lever() {
    let a = ArmParams::CICESE;
    let q = Vec2::new(75f64.to_radians(), 40f64.to_radians());
    let m = 1.5;
    let (s1, s12) = (q[0].sin(), (q[0] + q[1]).sin());
    let dg = Vec2::new(m * a.g * (a.l1 * s1 + a.l2 * s12), m * a.g * a.l2 * s12);
    for (tau, still) in [(arm::gravity(&a, &q) + dg, true), (arm::gravity(&a, &q), false)] {
        let mut p = plant(a, frictionless(), 1e-3, 10);
        p.set_state(at_rest(q));
        disturb(&mut p, &[payload(0.0, m)]);
        p.command_torque(tau);
        p.on_sync();
        for _ in 0..100 {
            p.on_sync();
        }
        let shift = arm::gravity(p.arm(), &q) - arm::gravity(&a, &q);
        assert!((shift - dg).norm() < 1e-12, "{shift} vs {dg}");
        let moved = (p.state().q - q).norm();
        println!("payload {m} kg, τ {}: moved {moved:.3e} rad in 0.1 s", if still { "g + Δg" } else { "g" });
        if still {
            assert!(moved < 1e-9 && p.state().qd.norm() < 1e-8, "{:?}", p.state());
        } else {
            assert!(moved > 1e-3, "{:?}", p.state());
        }
    }
}

/// A mass at rest grabbed by the moving tip: the inelastic grab conserves the
/// arm's generalized momentum, M'(q) q̇⁺ = M(q) q̇⁻, M' the arm with the mass.
#[test]
fn a_payload_grabbed_in_motion_conserves_generalized_momentum() {
    let a = ArmParams { g: 0.0, ..ArmParams::CICESE };
    let (q, qd) = (Vec2::new(0.4, 1.3), Vec2::new(1.5, -2.0));
    let h = 1e-9;
    let mut p = plant(a, frictionless(), h, 1);
    p.set_state(PlantState { q, qd, z: Vec2::zeros() });
    disturb(&mut p, &[payload(0.0, 2.0)]);
    p.advance(h);
    let before = arm::inertia(&a, &q) * qd;
    let after = arm::inertia(p.arm(), &q) * p.state().qd;
    assert!((before - after).norm() < 1e-6, "{before} → {after}");
    assert!(p.state().qd.norm() < qd.norm());
}

/// The hand holding the tip (K = 50 MN/m by default) lets it move less than 1 mm
/// under the motors' peak torques in every sign combination, grabbing the arm at
/// rest or moving along the paper's circle at the field's 0.65 m/s; at rest under
/// a constant torque, the tip's offset from the grab point is the closed form
/// F/K with F = −J⁻ᵀ(τ − g(q)) (the torque balance τ − g + Jᵀ F = 0).
#[test]
fn the_held_tip_moves_less_than_a_millimetre_under_the_peak_torques() {
    let a = ArmParams::CICESE;
    // Where catching the arm is hardest on the paper's circle (centre (0.26, 0) m,
    // radius 85 mm; 170° from its rightmost point), moving along it at 0.65 m/s
    // either way.
    let th = 170f64.to_radians();
    let on_circle = Vec2::new(0.26 + 0.085 * th.cos(), 0.085 * th.sin());
    let q_circle = arm::inverse(&a, &on_circle, 1.0).unwrap();
    let tangent = Vec2::new(-th.sin(), th.cos()) * 0.65;
    let qd_circle = arm::jacobian_inverse(&a, &q_circle).unwrap() * tangent;
    let rest = at_rest(Vec2::new(60f64.to_radians(), 100f64.to_radians()));
    let starts = [
        ("at rest", frictionless(), rest),
        ("at rest", dahl(), rest),
        ("moving", dahl(), PlantState { q: q_circle, qd: qd_circle, z: Vec2::zeros() }),
        ("moving back", dahl(), PlantState { q: q_circle, qd: -qd_circle, z: Vec2::zeros() }),
    ];
    for (how, friction, start) in starts {
        let name = if friction == frictionless() { "frictionless" } else { "dahl" };
        let q0 = start.q;
        for sign in [[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]] {
            let tau = Vec2::new(200.0 * sign[0], 15.0 * sign[1]);
            let mut p = plant(a, friction, 1e-3, 10);
            p.set_state(start);
            disturb(&mut p, &[hold_tip(0.0, 0.5)]);
            p.command_torque(tau);
            p.on_sync();
            let grab = arm::forward(p.arm(), &q0);
            let mut worst: f64 = 0.0;
            for _ in 0..499 {
                p.on_sync();
                worst = worst.max((arm::forward(p.arm(), &p.state().q) - grab).norm());
            }
            let q = p.state().q;
            let g = arm::gravity(p.arm(), &q);
            let f = -(arm::jacobian(p.arm(), &q).transpose().try_inverse().unwrap() * (tau - g));
            let offset = grab - arm::forward(p.arm(), &q);
            let k = HOLD_STIFFNESS_N_M;
            if name == "frictionless" {
                assert!((offset - f / k).norm() < 0.01 * (f / k).norm(), "{offset} vs {}", f / k);
                assert!((p.external().f_tip - f).norm() < 0.01 * f.norm(), "{} vs {f}", p.external().f_tip);
            }
            assert!(worst < 1e-3, "{how}, {name} {tau:?}: the tip moved {worst} m");
            for _ in 0..100 {
                p.on_sync();
            }
            let ev = events(&mut p);
            let DisturbanceEvent::Ended { peak_deflection_m, peak_force_n, .. } = ev[1] else { panic!("{ev:?}") };
            println!(
                "{how}, {name}, τ = {tau:?}: tip within {:.3} mm (closed form at rest {:.3} mm), hand up to \
                 {peak_force_n:.0} N",
                worst * 1e3,
                f.norm() / k * 1e3
            );
            assert!((peak_deflection_m - worst).abs() < 1e-4, "{peak_deflection_m} vs {worst}");
            let away = (arm::forward(p.arm(), &p.state().q) - grab).norm();
            assert!(away > 0.01, "released, the arm moves off: {away} m");
        }
    }
}

/// A hand that gives way above 50 N never holds with more, and the tip slides
/// through it under torques that would need more.
#[test]
fn a_hand_that_gives_way_transmits_at_most_its_force() {
    let q0 = Vec2::new(60f64.to_radians(), 100f64.to_radians());
    let mut p = plant(ArmParams::CICESE, dahl(), 1e-3, 10);
    p.set_state(at_rest(q0));
    let weak = DisturbanceSpec { max_force_n: Some(50.0), ..hold_tip(0.0, 0.3) };
    disturb(&mut p, &[weak]);
    p.command_torque(Vec2::new(150.0, 12.0));
    p.on_sync();
    let grab = arm::forward(p.arm(), &q0);
    for _ in 0..300 {
        p.on_sync();
        assert!(p.external().f_tip.norm() <= 50.0 + 1e-9, "{}", p.external().f_tip);
    }
    assert!((arm::forward(p.arm(), &p.state().q) - grab).norm() > 0.01, "the tip slid through the hand");
}

/// The set-up file's `[[disturbances]]`: read with the rest of the emulator's
/// sections, each mistake named by its field and range.
#[test]
fn the_set_up_reads_disturbances_and_names_each_mistake() {
    let s = SimSetup::parse(HOLD_TIP_TOML, "config/disturbances/hold-tip.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.sections.disturbances, vec![hold_tip(20.0, 0.5)]);
    let with = |entry: &str| format!("{CICESE_TOML}\n[[disturbances]]\n{entry}\n");
    let ok = with("kind = \"tip_force\"\nat_s = 5.0\nduration_s = 0.5\nforce = [0.0, -20.0]");
    let s = SimSetup::parse(&ok, "t.toml").unwrap();
    assert_eq!(s.sections.disturbances, vec![tip_force(5.0, 0.5, [0.0, -20.0])]);
    let random = with(
        "kind = \"tip_force\"\nat_s = 5.0\nat_jitter_s = 0.1\nduration_s = 0.5\nforce_random = { magnitude = 20.0 }",
    );
    assert!(SimSetup::parse(&random, "t.toml").is_ok());
    let cases = [
        ("kind = \"hold_tip\"\nat_s = -1.0\nduration_s = 0.5", "disturbances[0].at_s: -1 s: expected 0–86400"),
        ("kind = \"hold_joint\"\nat_s = 1.0\nduration_s = 0.5\njoint = 3", "disturbances[0].joint: 3: expected 1–2"),
        (
            "kind = \"hold_joint\"\nat_s = 1.0\nduration_s = 0.5",
            "disturbances[0].joint: missing: a hold_joint needs joint",
        ),
        ("kind = \"payload\"\nat_s = 1.0\nmass_kg = 0.0", "disturbances[0].mass_kg: 0 kg: expected 0–500"),
        ("kind = \"payload\"\nat_s = 1.0\nmass_kg = 497.0", "disturbances[0].mass_kg: 497 kg: expected 0–496.1"),
        ("kind = \"tip_force\"\nat_s = 1.0\nduration_s = 0.5", "disturbances[0].force: missing"),
        (
            "kind = \"tip_force\"\nat_s = 1.0\nduration_s = 0.0001\nforce = [1.0, 0.0]",
            "disturbances[0].duration_s: 0.0001 s: expected 0.001–86400",
        ),
        (
            "kind = \"tip_force\"\nat_s = 1.0\nduration_s = 1.0\nforce = [1e6, 0.0]",
            "disturbances[0].force[0]: 1000000 N: expected -5000–5000",
        ),
        (
            "kind = \"hold_tip\"\nat_s = 1.0\nduration_s = 1.0\nstiffness_n_m = 1e9",
            "disturbances[0].stiffness_n_m: K = 1000000000 N/m",
        ),
        (
            "kind = \"hold_tip\"\nat_s = 1.0\nduration_s = 1.0\nmass_kg = 1.0",
            "disturbances[0].mass_kg: a hold_tip has no mass_kg",
        ),
        ("kind = \"push\"\nat_s = 1.0", "unknown variant `push`"),
        ("kind = \"hold_tip\"\nat_s = 1.0\nduration = 1.0", "unknown field `duration`"),
    ];
    for (entry, want) in cases {
        let e = SimSetup::parse(&with(entry), "t.toml").expect_err(entry);
        assert!(e.contains(want), "`{entry}`: {e}");
    }
}

/// The emulator as the gateway runs it: the paper's set-up with `extra` appended,
/// lockstep.
fn emulator_config(extra: &str) -> EmulatorConfig {
    let text = format!("{CICESE_TOML}\n{extra}\n");
    let s = SimSetup::parse(&text, "t.toml").unwrap_or_else(|e| panic!("{e}"));
    EmulatorConfig::from_setup(&s, Pacing::Lockstep)
}

const EVERY_KIND: &str = r#"
[[disturbances]]
kind = "tip_force"
at_s = 0.3
at_jitter_s = 0.05
duration_s = 0.2
force_random = { magnitude = 30.0 }

[[disturbances]]
kind = "hold_joint"
joint = 2
at_s = 0.7
duration_s = 0.1

[[disturbances]]
kind = "hold_tip"
at_s = 1.0
duration_s = 0.2

[[disturbances]]
kind = "payload"
at_s = 1.4
mass_kg = 1.0
"#;

/// What the master saw in each cycle (angles, bit for bit) and the plant's truth.
type Trace = (Vec<[u64; 2]>, Vec<TruthRecord>, Vec<(u8, EmulatorEvent)>);

/// Joint-space PD about the start posture with the unloaded arm's gravity, from
/// the angles the drives report: the same torques for the same samples.
fn hold_start(fb: &[drivers::drive::JointFeedback], tau: &mut [f64]) {
    let q0 = Vec2::new(60f64.to_radians(), 100f64.to_radians());
    let q = Vec2::new(fb[0].q, fb[1].q);
    let g = arm::gravity(&ArmParams::CICESE, &q);
    let kp = Mat2::new(400.0, 0.0, 0.0, 40.0);
    let t = g + kp * (q0 - q);
    tau[0] = t[0].clamp(-200.0, 200.0);
    tau[1] = t[1].clamp(-15.0, 15.0);
}

fn angles(run: &drivers::rig::Run) -> Vec<[u64; 2]> {
    run.feedback.iter().map(|f| [f[0].q.to_bits(), f[1].q.to_bits()]).collect()
}

fn master(clock: &Clock) -> Master {
    let units = drivers::rig::fixture::two_joints();
    // Wall-clock timeouts widened: over the bus the drives watch the master's
    // heartbeat on the wall clock, and a test thread scheduled late on a busy
    // machine must not quick-stop them.
    let bus = drivers::master::BusConfig {
        sdo_timeout_ms: 2000,
        boot_timeout_ms: 10_000,
        enable_step_timeout_ms: 5000,
        heartbeat_timeout_ms: 5000,
        gateway_heartbeat_timeout_ms: 5000,
        ..drivers::rig::fixture::bus_config()
    };
    Master::new(bus, &units, Duration::from_micros(1000), clock.now())
}

const CYCLES: u64 = 1800;

/// The master against the emulator reached directly, on a virtual clock.
fn direct(cfg: EmulatorConfig) -> Trace {
    let clock = Clock::virtual_time(Duration::from_micros(1000));
    let mut rig = Rig::direct(master(&clock), Emulator::new(cfg), clock);
    let mut truth = Vec::new();
    let mut ev = Vec::new();
    let run = rig.run(CYCLES, hold_start, |_| false).expect("direct link");
    let emu = rig.devices_mut();
    while let Some(t) = emu.poll_truth() {
        truth.push(t);
    }
    while let Some(e) = emu.poll_event() {
        ev.push(e);
    }
    (angles(&run), truth, ev)
}

/// The records without their clock fields (`mono_ns`, `applied_mono_ns`): the
/// plant's physics alone.
fn physics(records: &[TruthRecord]) -> Vec<TruthRecord> {
    records.iter().map(|r| TruthRecord { mono_ns: 0, applied_mono_ns: [0; 2], ..*r }).collect()
}

/// The same emulator served on a memory bus by `sim_drive`'s own loop (the one
/// it runs on vcan), the master over the bus on the wall clock.
fn served(cfg: EmulatorConfig) -> Trace {
    let bus = MemoryBus::new();
    let mut port = bus.port(false, &[]);
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let server = std::thread::spawn(move || {
        let mut emu = Emulator::new(cfg);
        let (mut truth, mut ev) = (Vec::new(), Vec::new());
        sim_drive::run::serve_logged(&mut emu, &mut port, &s, |t| truth.push(*t), |n, e, _| ev.push((n, e.clone())))
            .expect("memory bus");
        (truth, ev)
    });
    let mut link = bus.port(false, &[]);
    let clock = Clock::wall();
    let limits = Limits { set_up: Duration::from_millis(20_000), ..Limits::default() };
    let mut rig = Rig::over_bus(master(&clock), &mut link, clock).with_limits(limits);
    let run = rig.run(CYCLES, hold_start, |_| false).expect("memory bus");
    drop(rig);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (truth, ev) = server.join().expect("server");
    (angles(&run), truth, ev)
}

/// Every kind at once, with random elements: two runs are bit-identical, and the
/// emulator served on a bus by `sim_drive`'s loop gives the master the very
/// samples it gives reached directly (the in-process trial). Each disturbance's
/// start and end come out as node-0 events, and the truth records carry the
/// active ones and the load.
#[test]
fn trials_with_disturbances_repeat_bit_for_bit_directly_and_over_a_bus() {
    let cfg = emulator_config(EVERY_KIND);
    let a = direct(cfg.clone());
    let b = direct(cfg.clone());
    assert_eq!(a.0, b.0, "two direct runs");
    assert_eq!(a.1, b.1);
    let c = served(cfg.clone());
    assert_eq!(a.0.len(), c.0.len());
    let first = a.0.iter().zip(&c.0).position(|(x, y)| x != y);
    assert_eq!(first, None, "served over a bus: the same samples");
    // The same truth, but for when each cycle began: the virtual clock's
    // instants directly, CLOCK_MONOTONIC's over the bus.
    assert_eq!(physics(&a.1), physics(&c.1), "and the same truth");
    let mono: Vec<u64> = c.1.iter().map(|r| r.mono_ns).collect();
    assert!(mono.windows(2).all(|w| w[0] < w[1]), "one cycle after another on the host's clock");
    assert!(c.1.iter().all(|r| r.applied_mono_ns == [r.mono_ns; 2]), "CiA 402: applied at the SYNC");
    assert_eq!(a.1[10].mono_ns, 11_000_000, "directly: the virtual clock's instant of SYNC 11");
    assert_eq!(a.2, c.2, "and the same events");
    let starts: Vec<(u8, f64)> =
        a.2.iter()
            .filter_map(|(n, e)| match e {
                EmulatorEvent::Disturbance(d @ DisturbanceEvent::Started { .. }) => Some((*n, d.t())),
                _ => None,
            })
            .collect();
    println!("starts {starts:?}");
    assert_eq!(starts.len(), 4);
    assert!(starts.iter().all(|(n, _)| *n == 0));
    assert!((0.3..0.35).contains(&starts[0].1), "jittered onset {}", starts[0].1);
    let ends = a.2.iter().filter(|(_, e)| matches!(e, EmulatorEvent::Disturbance(DisturbanceEvent::Ended { .. })));
    assert_eq!(ends.count(), 3, "the payload stays");
    for (bit, at) in [(0, 0.4), (1, 0.75), (2, 1.1), (3, 1.6)] {
        let r = a.1.iter().find(|r| r.t >= at).expect("truth there");
        assert_eq!(r.disturbances, 1 << bit, "at {at} s: {r:?}");
        if bit == 0 {
            assert!((Vec2::from(r.f_ext).norm() - 30.0).abs() < 1e-9, "{r:?}");
        }
        if bit == 1 {
            assert_eq!(r.qd[1], 0.0);
            assert_ne!(r.tau_ext[1], 0.0, "the obstacle's torque: {r:?}");
        }
    }
    // Another seed draws another direction and onset.
    let other = direct(EmulatorConfig { seed: 2, ..cfg });
    assert_ne!(a.1, other.1);
}

/// Disturbances beginning and ending cost no allocation in the emulator's cycle
/// (the master's SYNC, the plant's step, the drives' samples, the events queued).
#[test]
fn disturbances_do_not_allocate_in_the_cycle() {
    let cfg = emulator_config(EVERY_KIND);
    let clock = Clock::virtual_time(Duration::from_micros(1000));
    let mut rig = Rig::direct(master(&clock), Emulator::new(cfg), clock);
    rig.bring_up().expect("set-up");
    let mut tau = [0.0; 2];
    let mut fb = [drivers::drive::JointFeedback::default(); 2];
    let mut cycle = |rig: &mut Rig<Master, drivers::rig::Direct<Emulator>>| {
        rig.cycle(&tau).expect("direct link");
        for (j, f) in fb.iter_mut().enumerate() {
            *f = drivers::drive::DriveSet::feedback(rig.drives(), j);
        }
        hold_start(&fb, &mut tau);
        let emu = rig.devices_mut();
        while emu.poll_truth().is_some() {}
        while emu.poll_event().is_some() {}
    };
    for _ in 0..100 {
        cycle(&mut rig);
    }
    let n = allocations(|| {
        for _ in 0..1700 {
            cycle(&mut rig);
        }
    });
    let s = rig.devices().summary();
    assert!(s.sim_time > 1.7, "the disturbances' times were passed: {s:?}");
    assert_eq!(n, 0, "allocations in 1700 cycles with disturbances");
    drivers::alloc_count::assert_counting();
}
