//! The baseline with viscous friction compensation only: the Slotine–Li law plus
//! Fv q̇, the friction term of (19).

use super::baseline::{BaselineController, Compensation};
use arm::{DahlParams, Vec2};

/// Trajectory tracking with viscous compensation only, the baseline beside (19)–(20).
pub type BaselineViscous = BaselineController<ViscousOnly>;

/// Fv q̇, as in (19); no observer (ẑ stays zero).
#[derive(Debug, Clone, Copy)]
pub struct ViscousOnly;

impl Compensation for ViscousOnly {
    const NAME: &'static str = "baseline_viscous";

    fn torque(f: &DahlParams, _z_hat: Vec2, qd: Vec2) -> Vec2 {
        Vec2::new(f.fv[0] * qd[0], f.fv[1] * qd[1])
    }

    fn observe(_: &DahlParams, _: Vec2, _: Vec2, _: Vec2, _: f64) -> Vec2 {
        Vec2::zeros()
    }
}
