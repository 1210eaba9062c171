//! The baseline with the paper's Dahl friction compensation: the Slotine–Li law
//! plus Fv q̇ + Σ0 ẑ, with ẑ from the observer (15) driven by the reference velocity.

use super::baseline::{BaselineController, Compensation};
use arm::{dahl_step, DahlParams, Vec2};

/// Trajectory tracking with the Dahl observer, the baseline beside (13)–(15).
pub type BaselineDahl = BaselineController<DahlObserver>;

/// Fv q̇ + Σ0 ẑ, as in (13), and the observer (15).
#[derive(Debug, Clone, Copy)]
pub struct DahlObserver;

impl Compensation for DahlObserver {
    const NAME: &'static str = "baseline_dahl";

    /// (4) with the observer's ẑ: Fv q̇ + Σ0 ẑ.
    fn torque(f: &DahlParams, z_hat: Vec2, qd: Vec2) -> Vec2 {
        f.force(&z_hat, &qd)
    }

    /// (15) with the baseline's reference velocity q̇_r = q̇_d − Λq̃ in place of
    /// ω_d + Λξ (the same quantity in (13): the velocity the law's model terms are
    /// built on), stepped exactly over T.
    fn observe(f: &DahlParams, z_hat: Vec2, qd: Vec2, qd_r: Vec2, period: f64) -> Vec2 {
        let psi = f.psi(&qd);
        Vec2::new(dahl_step(z_hat[0], qd_r[0], psi[0], period), dahl_step(z_hat[1], qd_r[1], psi[1], period))
    }
}
