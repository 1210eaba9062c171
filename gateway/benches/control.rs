//! One controller step, and a whole simulated 10 s trial.

use arm::Vec2;
use criterion::{criterion_group, criterion_main, Criterion};
use gateway::config::Setup;
use gateway::control::{step, ControllerState, InnerLoop, Measurement};
use gateway::trial::run_in_process;
use std::hint::black_box;

fn controller_step(c: &mut Criterion) {
    let setup = Setup::embedded_default();
    for inner in [InnerLoop::Dahl, InnerLoop::Viscous] {
        let ctrl = setup.controller(inner);
        // A state mid-trial: started, with non-zero integrators.
        let q0 = setup.q0();
        let (_, s) = step(&ctrl, &ControllerState::default(), &Measurement { q: q0 }).unwrap();
        let m = Measurement { q: q0 + Vec2::new(1e-4, -2e-4) };
        c.bench_function(&format!("controller step ({})", inner.name()), |b| {
            b.iter(|| step(black_box(&ctrl), black_box(&s), black_box(&m)).unwrap())
        });
    }
}

fn whole_trial(c: &mut Criterion) {
    let setup = Setup::embedded_default();
    let mut g = c.benchmark_group("trial");
    g.sample_size(20);
    g.bench_function("10 s simulated, dahl", |b| {
        b.iter(|| run_in_process(&setup, &setup.plant, InnerLoop::Dahl, 10.0))
    });
    g.finish();
}

criterion_group!(benches, controller_step, whole_trial);
criterion_main!(benches);
