//! One controller period as a pure function of (state, measurement, config).

use super::field::{CircleField, VelocityField};
use arm::{dahl_step, ArmParams, DahlParams, Mat2, Vec2};
use serde::{Deserialize, Serialize};

/// Which joint-velocity loop closes the hierarchy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InnerLoop {
    /// PD with compensation plus the Dahl observer, (13)–(15).
    Dahl,
    /// PD with compensation of viscous friction only, (19)–(20).
    Viscous,
}

impl InnerLoop {
    /// Its name in configs, logs and tables.
    pub fn name(self) -> &'static str {
        match self {
            InnerLoop::Dahl => "dahl",
            InnerLoop::Viscous => "viscous",
        }
    }
}

/// Diagonal gains of the paper's Sec. 3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Kinematic gain K of (9), 1/s.
    pub k: [f64; 2],
    /// Integral gain Ki of (13) (K_f of (19)), 1/s².
    pub ki: [f64; 2],
    /// Velocity gain Kv of (13), 1/s (times the inertia scale, N·m·s/rad).
    pub kv: [f64; 2],
}

impl Gains {
    /// Λ = Kv⁻¹ Ki, the diagonal.
    pub fn lambda(&self) -> Vec2 {
        Vec2::new(self.ki[0] / self.kv[0], self.ki[1] / self.kv[1])
    }
}

/// Everything the controller knows that does not change during a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    /// The arm model used for M, C, g, h and J.
    pub arm: ArmParams,
    /// The controller's friction estimates (not the plant's truth).
    pub friction: DahlParams,
    /// Gains K, Ki, Kv.
    pub gains: Gains,
    /// The desired velocity field.
    pub field: CircleField,
    /// Which inner loop.
    pub inner: InnerLoop,
    /// Control period T, s; the integrators and the observer step with it.
    pub period: f64,
}

/// What one cycle measures: joint angles from the encoders, already in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Joint angles, rad (quantised by the encoders).
    pub q: Vec2,
}

/// The controller's memory between cycles.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerState {
    /// Velocity-field integral ρ of (10).
    pub rho: Vec2,
    /// Integral ξ of the joint-velocity error, (14)/(20).
    pub xi: Vec2,
    /// Dahl observer state ẑ of (15).
    pub z_hat: Vec2,
    /// Previous joint angles, for differencing.
    pub q_prev: Vec2,
    /// Previous tip position, for (10).
    pub y_prev: Vec2,
    /// Previous field value, for (10).
    pub v_prev: Vec2,
    /// False until the first measurement has been seen.
    pub started: bool,
}

/// Everything one step computes: the torque and what the `/control` log records.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutput {
    /// Joint torques, N·m.
    pub tau: Vec2,
    /// Estimated joint velocity, rad/s (backward difference of encoder angles).
    pub qd: Vec2,
    /// Tip position y = h(q), m.
    pub y: Vec2,
    /// Desired field v(y), m/s.
    pub v: Vec2,
    /// Desired joint velocity ω_d of (9), rad/s.
    pub omega_d: Vec2,
    /// ω̇_d, rad/s².
    pub omega_d_dot: Vec2,
    /// ρ of (10), m.
    pub rho: Vec2,
    /// ξ of (14), rad.
    pub xi: Vec2,
    /// ẑ of (15), rad (zero for the viscous loop).
    pub z_hat: Vec2,
    /// Contouring error e_c = r0 − ‖y − yc‖, m.
    pub e_c: f64,
}

/// Why a step could not produce a torque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepError {
    /// J(q) is singular (sin q2 ≈ 0): (9) has no J⁺.
    Singular {
        /// The offending angles, rad.
        q: Vec2,
    },
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::Singular { q } => {
                write!(f, "Jacobian singular at q = [{:.4}, {:.4}] rad (sin q2 ≈ 0)", q[0], q[1])
            }
        }
    }
}

fn diag(v: [f64; 2]) -> Mat2 {
    Mat2::new(v[0], 0.0, 0.0, v[1])
}

/// One controller period: (config, state, measurement) → (output, new state).
///
/// Pure: no I/O, no clock, no allocation, so it runs unchanged in the real-time loop,
/// in in-process trials and in tests.
pub fn step(c: &Controller, s: &ControllerState, m: &Measurement) -> Result<(StepOutput, ControllerState), StepError> {
    let t = c.period;
    let q = m.q;
    let y = arm::forward(&c.arm, &q);

    // Velocity is not measured: difference the encoder angles.
    let qd = if s.started { (q - s.q_prev) / t } else { Vec2::zeros() };

    // (10): ρ̇ = v(y) − ẏ, integrated as ρ⁺ = ρ + T v(y_prev) − (y − y_prev), so the
    // ẏ part is exact and needs no differentiated position.
    let rho = if s.started { s.rho + s.v_prev * t - (y - s.y_prev) } else { s.rho };

    let v = c.field.velocity(&y);
    let dv = c.field.jacobian(&y);
    let kmat = diag(c.gains.k);

    // (9) with J⁺ = J⁻¹ in place of the printed Jᵀ (see arm::jacobian_inverse).
    let j = arm::jacobian(&c.arm, &q);
    let j_inv = arm::jacobian_inverse(&c.arm, &q).ok_or(StepError::Singular { q })?;
    let w = v + kmat * rho;
    let omega_d = j_inv * w;

    // ω̇_d = J⁻¹(ẇ − J̇ ω_d), ẇ = (∂v/∂y) ẏ + K ρ̇, ẏ = J q̇: analytic, no differencing of ω_d.
    let y_dot = j * qd;
    let rho_dot = v - y_dot;
    let w_dot = dv * y_dot + kmat * rho_dot;
    let omega_d_dot = j_inv * (w_dot - arm::jacobian_dot(&c.arm, &q, &qd) * omega_d);

    // ω̃ = ω_d − q̇, and (14)/(20): ξ̇ = ω̃.
    let omega_tilde = omega_d - qd;
    let xi = s.xi + omega_tilde * t;

    let lambda = diag(c.gains.lambda().into());
    let mq = arm::inertia(&c.arm, &q);
    let cq = arm::coriolis(&c.arm, &q, &qd);
    let fv = diag(c.friction.fv);
    let kv = diag(c.gains.kv);
    let ki = diag(c.gains.ki);

    // (13) and (19) share everything but the Σ0 ẑ term:
    // τ = M[ω̇_d + Λω̃] + C[ω_d + Λξ] + g + Kv ω̃ + Ki ξ + Fv q̇ (+ Σ0 ẑ).
    let mut tau = mq * (omega_d_dot + lambda * omega_tilde)
        + cq * (omega_d + lambda * xi)
        + arm::gravity(&c.arm, &q)
        + kv * omega_tilde
        + ki * xi
        + fv * qd;

    let z_hat = match c.inner {
        InnerLoop::Dahl => {
            tau += diag(c.friction.sigma0) * s.z_hat;
            // (15): ẑ̇ = −Ψ(q̇) ẑ + ω_d + Λ ξ, stepped exactly over T.
            let psi = c.friction.psi(&qd);
            let u = omega_d + lambda * xi;
            Vec2::new(dahl_step(s.z_hat[0], u[0], psi[0], t), dahl_step(s.z_hat[1], u[1], psi[1], t))
        }
        InnerLoop::Viscous => Vec2::zeros(),
    };

    let out =
        StepOutput { tau, qd, y, v, omega_d, omega_d_dot, rho, xi, z_hat: s.z_hat, e_c: c.field.contouring_error(&y) };
    let next = ControllerState { rho, xi, z_hat, q_prev: q, y_prev: y, v_prev: v, started: true };
    Ok((out, next))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn controller(inner: InnerLoop) -> Controller {
        Controller {
            arm: ArmParams::CICESE,
            friction: DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] },
            gains: Gains { k: [10.0, 10.0], ki: [100.0, 400.0], kv: [15.0, 40.0] },
            field: CircleField::PAPER,
            inner,
            period: 1e-3,
        }
    }

    /// At rest at the start, with ρ = ξ = ẑ = 0, the torque is M ω̇_d + g + Kv ω_d + ...
    /// and ω_d = J⁻¹ v(y): the field mapped through J⁺, not Jᵀ.
    #[test]
    fn first_step_maps_field_through_inverse_jacobian() {
        let c = controller(InnerLoop::Viscous);
        let q = Vec2::new(60f64.to_radians(), 100f64.to_radians());
        let (out, next) = step(&c, &ControllerState::default(), &Measurement { q }).unwrap();
        let j = arm::jacobian(&c.arm, &q);
        assert!((j * out.omega_d - out.v).norm() < 1e-12);
        assert_eq!(out.qd, Vec2::zeros());
        assert!(next.started);
        // The viscous loop never moves ẑ.
        assert_eq!(next.z_hat, Vec2::zeros());
    }

    /// With the arm tracking ω_d exactly (the ideal (11)), (10) gives ρ̇ = −Kρ: a
    /// non-zero ρ decays at rate K, as the paper's kinematic analysis says, when the
    /// Jacobian is inverted rather than transposed.
    #[test]
    fn ideal_velocity_tracking_gives_rho_decay() {
        let c = controller(InnerLoop::Viscous);
        let mut q = Vec2::new(60f64.to_radians(), 100f64.to_radians());
        let mut s = ControllerState::default();
        let (out, s1) = step(&c, &s, &Measurement { q }).unwrap();
        s = s1;
        s.rho = Vec2::new(0.01, -0.02);
        let mut omega = out.omega_d;
        let rho0 = s.rho;
        let n = 100;
        for _ in 0..n {
            // The joints move at exactly the commanded ω_d over the period.
            q += omega * c.period;
            let (o, s2) = step(&c, &s, &Measurement { q }).unwrap();
            omega = o.omega_d;
            s = s2;
        }
        // ρ decays like e^{−K t} = e^{−1} after 0.1 s (to within the discretisation).
        let ratio = s.rho.norm() / rho0.norm();
        assert!((ratio - (-1.0f64).exp()).abs() < 0.01, "ρ ratio {ratio}");
    }

    #[test]
    fn singular_posture_is_an_error_not_a_panic() {
        let c = controller(InnerLoop::Dahl);
        let r = step(&c, &ControllerState::default(), &Measurement { q: Vec2::new(0.3, 0.0) });
        assert!(matches!(r, Err(StepError::Singular { .. })));
    }

    /// Dahl and viscous differ exactly by Σ0 ẑ.
    #[test]
    fn dahl_adds_sigma0_z_hat() {
        let q = Vec2::new(1.0, 1.5);
        let s = ControllerState {
            z_hat: Vec2::new(0.05, -0.02),
            q_prev: Vec2::new(0.999, 1.501),
            y_prev: arm::forward(&ArmParams::CICESE, &Vec2::new(0.999, 1.501)),
            started: true,
            ..Default::default()
        };
        let m = Measurement { q };
        let (a, _) = step(&controller(InnerLoop::Dahl), &s, &m).unwrap();
        let (b, _) = step(&controller(InnerLoop::Viscous), &s, &m).unwrap();
        let d = a.tau - b.tau;
        assert!((d - Vec2::new(72.0 * 0.05, 17.0 * -0.02)).norm() < 1e-12);
    }
}
