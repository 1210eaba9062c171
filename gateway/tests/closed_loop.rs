//! The paper's experiment, closed loop, in one process (Sec. 3, Figs. 5 and 7).

#![cfg(feature = "emulator")]

use arm::{FrictionModel, LuGreParams};
use gateway::config::Setup;
use gateway::control::dahl::DahlLoop;
use gateway::control::viscous::ViscousLoop;
use gateway::control::{FieldLoopRecord, FromSetup};
use gateway::emulated::{run_in_process, EmulatedSetup, LoopOutcome};
use gateway::metrics::{contouring, improvement_percent};
use sim_drive::PlantConfig;

/// Either inner loop against `plant`.
fn run(setup: &Setup, plant: &PlantConfig, name: &str, seconds: f64) -> LoopOutcome<FieldLoopRecord> {
    match name {
        "dahl" => run_in_process(setup, plant, DahlLoop::from_setup(setup), seconds),
        _ => run_in_process(setup, plant, ViscousLoop::from_setup(setup), seconds),
    }
}

const SECONDS: f64 = 10.0;

/// Steady-state (second half) peak and RMS |e_c| of both inner loops against `plant`:
/// (peak, RMS) of the steady state, m, viscous-only then Dahl.
fn figures(setup: &Setup, plant: &PlantConfig, label: &str) -> [(f64, f64); 2] {
    let mut peaks = [0.0; 2];
    let mut figs = [(0.0, 0.0); 2];
    for (i, inner) in ["viscous", "dahl"].into_iter().enumerate() {
        let out = run(setup, plant, inner, SECONDS);
        assert!(out.stopped.is_none(), "{label}/{inner}: stopped: {:?}", out.stopped);
        assert_eq!(out.records.len(), (SECONDS / setup.period).round() as usize);
        let s = contouring(&out.records, SECONDS / 2.0).unwrap();
        println!("{label:>22} {:>8}: steady peak |e_c| = {:.3} mm, RMS = {:.3} mm", inner, s.peak * 1e3, s.rms * 1e3);
        peaks[i] = s.peak;
        figs[i] = (s.peak, s.rms);
    }
    println!(
        "{label:>22} improvement: {:.1} % (paper: 2.4 mm → 0.86 mm, 64.16 %)",
        improvement_percent(peaks[0], peaks[1])
    );
    figs
}

/// The README's table row ("The paper's experiment"): peak / RMS in mm to three
/// decimals, viscous-only then Dahl, and the improvement in % to one. The
/// simulation is deterministic, so the printed figures are what the code gives.
fn assert_readme_row(f: [(f64, f64); 2], row: [&str; 5], label: &str) {
    let mm = |x: f64| format!("{:.3}", x * 1e3);
    let got = [mm(f[0].0), mm(f[0].1), mm(f[1].0), mm(f[1].1), format!("{:.1}", improvement_percent(f[0].0, f[1].0))];
    assert_eq!(got, row.map(str::to_string), "{label}: the README's row");
}

#[test]
fn paper_experiment_default_config() {
    let e = EmulatedSetup::embedded_default();
    let f = figures(&e.setup, &e.sim.plant, "default");
    assert_readme_row(f, ["3.100", "2.043", "0.369", "0.187", "88.1"], "default config");
    let (viscous, dahl) = (f[0].0, f[1].0);
    // Viscous-only lands in the millimetres, as in Fig. 5.
    assert!(viscous > 0.5e-3 && viscous < 10e-3, "viscous peak {viscous}");
    // Both loops keep the tip on the circle (well inside the 85 mm radius).
    assert!(dahl < 5e-3);
    // Dahl compensation clearly better: at least 50 % (the paper reports 64 %).
    assert!(improvement_percent(viscous, dahl) >= 50.0, "viscous {viscous}, dahl {dahl}");
}

#[test]
fn friction_estimates_twenty_percent_off() {
    let e = EmulatedSetup::embedded_default();
    let mut setup = e.setup.clone();
    for i in 0..2 {
        setup.control.friction.fv[i] *= 0.8;
        setup.control.friction.fc[i] *= 1.2;
        setup.control.friction.sigma0[i] *= 0.8;
    }
    let f = figures(&setup, &e.sim.plant, "estimates 20 % off");
    assert_readme_row(f, ["3.433", "2.352", "1.256", "0.801", "63.4"], "friction estimates 20 % off");
    assert!(f[1].0 < f[0].0, "viscous {}, dahl {}", f[0].0, f[1].0);
}

#[test]
fn lugre_plant_is_harder_but_dahl_still_wins() {
    let e = EmulatedSetup::embedded_default();
    let setup = &e.setup;
    let FrictionModel::Dahl(d) = e.sim.plant.friction else { panic!("default plant is Dahl") };
    let mut plant = e.sim.plant;
    plant.friction = FrictionModel::Lugre(LuGreParams {
        fv: d.fv,
        fc: d.fc,
        fs: [d.fc[0] * 1.3, d.fc[1] * 1.3],
        vs: [0.05, 0.05],
        sigma0: d.sigma0,
        sigma1: [0.5, 0.1],
    });
    let f = figures(setup, &plant, "LuGre plant");
    assert_readme_row(f, ["3.201", "2.136", "0.517", "0.304", "83.9"], "LuGre plant");
    assert!(f[1].0 < f[0].0, "viscous {}, dahl {}", f[0].0, f[1].0);
}

#[test]
fn two_runs_are_bit_identical() {
    let e = EmulatedSetup::embedded_default();
    let a = run(&e.setup, &e.sim.plant, "dahl", 2.0);
    let b = run(&e.setup, &e.sim.plant, "dahl", 2.0);
    assert_eq!(a.records.len(), b.records.len());
    for (x, y) in a.records.iter().zip(&b.records) {
        assert_eq!(x.q.map(f64::to_bits), y.q.map(f64::to_bits));
        assert_eq!(x.tau.map(f64::to_bits), y.tau.map(f64::to_bits));
        assert_eq!(x.ctrl.z_hat.map(f64::to_bits), y.ctrl.z_hat.map(f64::to_bits));
    }
}
