//! Delay compensation (`[control] delay_compensation`), measured: the steady-state
//! (second half) peak |e_c| of both inner loops on the default set-up, with and
//! without it, with the controller's model exact and with every model parameter and
//! friction estimate 20 % off. Controller and plant stepped directly
//! (`run_in_process`, as `closed_loop.rs`), so that the controller's model can differ
//! from the plant's arm: the emulated plant takes the set-up's `[arm]` as its truth
//! and `[plant.friction]` as its friction, the controller the same `[arm]` and
//! `[control.friction]`; here the controller gets a scaled copy and the plant keeps
//! the true arm.
//!
//! Run with `--nocapture` for the table. What is asserted is what physics
//! guarantees: the prediction of the next sample from the model and the torque
//! acting is far nearer the sample than the sample it starts from (the delay is one
//! period, and the model knows the torque); and every loop stays on the contour.
//! Whether the compensation lowers the peak is measured, not asserted. With the
//! option off the default trial is unchanged to the bit (`trajectory_digest.rs`).

#![cfg(feature = "emulator")]

use arm::Vec2;
use gateway::config::Setup;
use gateway::control::baseline_dahl::BaselineDahl;
use gateway::control::baseline_viscous::BaselineViscous;
use gateway::control::dahl::DahlLoop;
use gateway::control::viscous::ViscousLoop;
use gateway::control::{delay, Controller, FromSetup};
use gateway::emulated::{run_in_process, EmulatedSetup};
use gateway::metrics::contouring;
use gateway::record::ControlRecord;

const SECONDS: f64 = 10.0;

/// The controller's model with every parameter 20 % off: M, C and g 20 % heavy (the
/// link masses and inertias scaled by 1.2; the lengths stay exact, since y = h(q)
/// and with it e_c are computed through them), and the friction estimates as in
/// `closed_loop.rs`: Fv and Σ0 20 % low, fC 20 % high.
fn twenty_percent_off(s: &Setup) -> Setup {
    let mut s = s.clone();
    for p in [&mut s.arm.m1, &mut s.arm.m2, &mut s.arm.i1, &mut s.arm.i2] {
        *p *= 1.2;
    }
    for i in 0..2 {
        s.control.friction.fv[i] *= 0.8;
        s.control.friction.fc[i] *= 1.2;
        s.control.friction.sigma0[i] *= 0.8;
    }
    s
}

fn with_delay_compensation(s: &Setup, on: bool) -> Setup {
    let mut s = s.clone();
    s.control.delay_compensation = on;
    s
}

/// The records of `name` built from `model` against the true plant of `truth`.
fn records(truth: &EmulatedSetup, model: &Setup, name: &str) -> Vec<ControlRecord<[f64; 2]>> {
    fn strip<C: Controller>(
        out: gateway::emulated::LoopOutcome<C::Record>,
        z: fn(&C::Record) -> [f64; 2],
    ) -> Vec<ControlRecord<[f64; 2]>> {
        assert!(out.stopped.is_none(), "stopped: {:?}", out.stopped);
        out.records
            .iter()
            .map(|r| ControlRecord {
                cycle: r.cycle,
                t: r.t,
                q: r.q,
                qd: r.qd,
                y: r.y,
                tau: r.tau,
                tau_cmd: r.tau_cmd,
                e_c: r.e_c,
                saturated: r.saturated,
                ctrl: z(&r.ctrl),
            })
            .collect()
    }
    let (s, p) = (&truth.setup, &truth.sim.plant);
    match name {
        "dahl" => strip::<DahlLoop>(run_in_process(s, p, DahlLoop::from_setup(model), SECONDS), |r| r.z_hat),
        "viscous" => strip::<ViscousLoop>(run_in_process(s, p, ViscousLoop::from_setup(model), SECONDS), |r| r.z_hat),
        "baseline_dahl" => {
            strip::<BaselineDahl>(run_in_process(s, p, BaselineDahl::from_setup(model), SECONDS), |r| r.z_hat)
        }
        _ => strip::<BaselineViscous>(run_in_process(s, p, BaselineViscous::from_setup(model), SECONDS), |r| r.z_hat),
    }
}

/// The table: for each model (exact, 20 % off) and loop, the steady-state peak
/// (and RMS) |e_c| without and with the compensation. The paper's two inner loops
/// are the table asked for; the trajectory baselines are shown beside them.
#[test]
fn delay_compensation_table() {
    let truth = EmulatedSetup::embedded_default();
    let models = [("model exact", truth.setup.clone()), ("model 20 % off", twenty_percent_off(&truth.setup))];
    let loops = ["dahl", "viscous", "baseline_dahl", "baseline_viscous"];
    println!("steady-state |e_c| (t ≥ {} s), mm, peak (RMS): without → with delay compensation", SECONDS / 2.0);
    println!("{:>16} {}", "", loops.map(|l| format!("{l:>34}")).join(""));
    for (label, model) in &models {
        let mut row = String::new();
        for name in loops {
            let window = |on| contouring(&records(&truth, &with_delay_compensation(model, on), name), SECONDS / 2.0);
            let (a, b) = (window(false).unwrap(), window(true).unwrap());
            let (off, on) = (a.peak, b.peak);
            let cell = format!("{:.3} ({:.3}) → {:.3} ({:.3})", a.peak * 1e3, a.rms * 1e3, b.peak * 1e3, b.rms * 1e3);
            row += &format!("{cell:>34}");
            // Every loop follows the contour, compensated or not: within a quarter of
            // the circle's radius (none diverges or stops).
            let bound = 0.25 * 0.085;
            assert!(off < bound && on < bound, "{label} {name}: {off} m without, {on} m with");
        }
        println!("{label:>16} {row}");
    }
}

/// The prediction is the next sample's: on the exact model, q̂_{k+1} from q_k, the
/// differenced q̇_k, the torque sent at k − 1 and the loop's friction estimate lies
/// far nearer q_{k+1} than q_k does (by the whole motion of a period, T q̇), for both
/// inner loops. The Dahl loop's, whose model knows the plant's friction, is also
/// nearer than the kinematic extrapolation q_k + T q̇_k, which leaves out the
/// acceleration T² M⁻¹(τ − C q̇ − g − f); the viscous loop's model lacks the bristle
/// friction Σ0 z (up to fC, 7.2 N·m at the shoulder), and its prediction is only
/// printed: on the default set-up it is no nearer than the extrapolation (and that
/// loop's contouring error does not improve with the compensation either).
#[test]
fn the_prediction_is_the_next_sample() {
    let truth = EmulatedSetup::embedded_default();
    let s = &truth.setup;
    for name in ["dahl", "viscous"] {
        let r = records(&truth, &with_delay_compensation(s, true), name);
        let (mut predicted, mut held, mut extrapolated) = (0.0, 0.0, 0.0);
        // From the steady state on: a loop in motion, its observer settled.
        let from = r.len() / 2;
        for k in from..r.len() - 1 {
            let q = Vec2::from(r[k].q);
            let qd = (q - Vec2::from(r[k - 1].q)) / s.period;
            let f = &s.control.friction;
            let z = Vec2::from(r[k].ctrl);
            let friction = Vec2::new(f.fv[0] * qd[0] + f.sigma0[0] * z[0], f.fv[1] * qd[1] + f.sigma0[1] * z[1]);
            let q_hat = delay::predict(&s.arm, s.period, q, qd, Vec2::from(r[k - 1].tau), friction);
            let next = Vec2::from(r[k + 1].q);
            predicted += (q_hat - next).norm();
            held += (q - next).norm();
            extrapolated += (q + qd * s.period - next).norm();
        }
        let n = (r.len() - 1 - from) as f64;
        println!(
            "{name}: mean |q_next − q̂| = {:.3e} rad; |q_next − q| = {:.3e} rad, |q_next − (q + T q̇)| = {:.3e} rad",
            predicted / n,
            held / n,
            extrapolated / n
        );
        assert!(predicted < 0.05 * held, "{name}: prediction {predicted}, hold {held}");
        if name == "dahl" {
            assert!(predicted < extrapolated, "{name}: prediction {predicted}, extrapolation {extrapolated}");
        }
    }
}
