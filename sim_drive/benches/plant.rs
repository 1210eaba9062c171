//! One plant period: 10 RK4 sub-steps of the arm with Dahl friction.

use arm::{ArmParams, DahlParams, FrictionModel, Vec2};
use criterion::{criterion_group, criterion_main, Criterion};
use sim_drive::{Plant, PlantConfig};
use std::hint::black_box;

fn plant_period(c: &mut Criterion) {
    let cfg = PlantConfig {
        friction: FrictionModel::Dahl(DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] }),
        substeps: 10,
        counts_per_rev: [1_024_000, 655_360],
        torque_limit: [200.0, 15.0],
        q0_deg: [60.0, 100.0],
    };
    let mut p = Plant::new(ArmParams::CICESE, &cfg, 1e-3);
    p.on_sync();
    c.bench_function("plant period (10 RK4 sub-steps)", |b| {
        b.iter(|| {
            p.command_torque(black_box(Vec2::new(20.0, 1.0)));
            black_box(p.on_sync())
        })
    });
}

criterion_group!(benches, plant_period);
criterion_main!(benches);
