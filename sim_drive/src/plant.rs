//! The arm with friction, integrated between SYNCs, and the disturbances the world
//! puts on it ([`crate::disturbances`]).

use crate::disturbances::{DisturbanceEvent, External, Schedule};
use arm::{coriolis, gravity, inertia, ArmParams, FrictionModel, Mat2, Vec2};
use serde::{Deserialize, Serialize};

/// The plant's truth: how the emulated arm really behaves. Kept apart from the
/// controller's estimates so that a trial can make them disagree.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Friction of the real joints (Dahl or LuGre).
    pub friction: FrictionModel,
    /// RK4 sub-steps per period (at least 10), torque held across them.
    pub substeps: u32,
    /// Encoder resolution per joint, counts per revolution.
    pub counts_per_rev: [u32; 2],
    /// Peak torque each motor can give, N·m; commands beyond it are clipped.
    pub torque_limit: [f64; 2],
    /// Initial posture, degrees.
    pub q0_deg: [f64; 2],
}

/// The continuous state: joint angles, joint velocities, bristle deflections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Joint angles, rad.
    pub q: Vec2,
    /// Joint velocities, rad/s.
    pub qd: Vec2,
    /// Friction internal state z of (3), rad.
    pub z: Vec2,
}

/// The arm as two synchronous drives see it.
///
/// CANopen synchronous RPDOs take effect at the next SYNC (CiA 301): a torque
/// written after SYNC k is latched at SYNC k+1 and held until SYNC k+2. So a torque
/// computed from the position sampled at SYNC k acts one whole period later, a delay
/// the paper's analysis leaves out and this plant keeps.
#[derive(Debug, Clone)]
pub struct Plant {
    arm: ArmParams,
    friction: FrictionModel,
    state: PlantState,
    period: f64,
    substeps: u32,
    counts_per_rev: [u32; 2],
    torque_limit: [f64; 2],
    /// The torque latched at the last SYNC, acting now.
    active: Vec2,
    /// The torque last commanded, to be latched at the next SYNC.
    pending: Vec2,
    synced: bool,
    time: f64,
    /// The disturbances, resolved; none unless [`Plant::set_disturbances`].
    disturbances: Schedule,
}

impl Plant {
    /// A plant at rest in the configured initial posture, bristles relaxed.
    pub fn new(arm: ArmParams, cfg: &PlantConfig, period: f64) -> Plant {
        let q = Vec2::new(cfg.q0_deg[0].to_radians(), cfg.q0_deg[1].to_radians());
        Plant {
            arm,
            friction: cfg.friction,
            state: PlantState { q, qd: Vec2::zeros(), z: Vec2::zeros() },
            period,
            substeps: cfg.substeps.max(1),
            counts_per_rev: cfg.counts_per_rev,
            torque_limit: cfg.torque_limit,
            active: Vec2::zeros(),
            pending: Vec2::zeros(),
            synced: false,
            time: 0.0,
            disturbances: Schedule::none(),
        }
    }

    /// The disturbances this plant goes through (resolved from `[[disturbances]]`
    /// and the seed), from the next step on.
    pub fn set_disturbances(&mut self, s: Schedule) {
        self.disturbances = s;
    }

    /// The disturbances and their state.
    pub fn disturbances(&self) -> &Schedule {
        &self.disturbances
    }

    /// The next start or end of a disturbance not yet taken.
    pub fn poll_disturbance_event(&mut self) -> Option<DisturbanceEvent> {
        self.disturbances.poll_event()
    }

    /// The arm as it is now (with any payload picked up).
    pub fn arm(&self) -> &ArmParams {
        &self.arm
    }

    /// The load from outside the motors at this instant: the force on the tip and
    /// the joint torques it and the blocked joints' obstacles exert, with the
    /// torque that acts from now. Zero while no disturbance acts.
    pub fn external(&self) -> External {
        let d = &self.disturbances;
        if !d.any_active() {
            return External::default();
        }
        let s = &self.state;
        let f_tip = d.force_on_tip(&self.arm, &s.q, &s.qd);
        let from_force = arm::jacobian(&self.arm, &s.q).transpose() * f_tip;
        let rhs = free_torque(&self.arm, &self.friction, s, &self.active) + from_force;
        let m = inertia(&self.arm, &s.q);
        // M q̈ = rhs + λ: on a blocked joint, λ is what the obstacle adds.
        let lambda = m * constrained_qdd(&m, &rhs, d.held()) - rhs;
        let held = d.held();
        let tau = from_force + Vec2::new(if held[0] { lambda[0] } else { 0.0 }, if held[1] { lambda[1] } else { 0.0 });
        External { f_tip, tau }
    }

    /// The true state (for tests and the emulator's own log; the gateway never sees it).
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Replace the true state (tests start the arm where they need it).
    pub fn set_state(&mut self, s: PlantState) {
        self.state = s;
    }

    /// Simulated time since the first SYNC, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The torque acting on the arm now, after saturation, N·m.
    pub fn applied_torque(&self) -> Vec2 {
        self.active
    }

    /// A torque command (an RPDO) that takes effect at the next SYNC.
    pub fn command_torque(&mut self, tau: Vec2) {
        self.pending = tau;
    }

    /// Joint `i`'s drive stopped applying torque now (a connection loss took its
    /// power stage off or quick-stopped it): none acts from here, nor after the
    /// next SYNC.
    pub fn cut_torque(&mut self, i: usize) {
        self.active[i] = 0.0;
        self.pending[i] = 0.0;
    }

    /// Joint `i`'s torque changes now, not at a SYNC: a drive that applies each
    /// command as it arrives (ODrive, MIT mode). Clipped to the motor's peak.
    pub fn set_torque_now(&mut self, i: usize, tau: f64) {
        let t = if tau.is_finite() { tau.clamp(-self.torque_limit[i], self.torque_limit[i]) } else { 0.0 };
        self.active[i] = t;
        self.pending[i] = t;
    }

    /// Drop any commanded torque (drive disabled or quick stop): nothing acts after
    /// the next SYNC.
    pub fn release(&mut self) {
        self.pending = Vec2::zeros();
    }

    /// A SYNC: advance the physics over the period that just ended (torque held),
    /// latch the pending command as the torque for the next period, and return the
    /// encoder counts sampled at this instant.
    pub fn on_sync(&mut self) -> [i32; 2] {
        self.on_sync_after(self.period)
    }

    /// A SYNC `dt` seconds after the previous one (real-time pacing: the time
    /// between SYNCs is what the bus gave, not the nominal period).
    pub fn on_sync_after(&mut self, dt: f64) -> [i32; 2] {
        if self.synced {
            self.advance(dt);
        }
        self.synced = true;
        self.active = Vec2::new(
            self.pending[0].clamp(-self.torque_limit[0], self.torque_limit[0]),
            self.pending[1].clamp(-self.torque_limit[1], self.torque_limit[1]),
        );
        self.encoder_counts()
    }

    /// Encoder counts of the current angles: an incremental encoder reports the
    /// whole counts passed, so the angle is floored to the resolution.
    pub fn encoder_counts(&self) -> [i32; 2] {
        let c = |i: usize| {
            let n = self.counts_per_rev[i] as f64;
            let v = (self.state.q[i] * n / std::f64::consts::TAU + 1e-9).floor();
            v.clamp(i32::MIN as f64, i32::MAX as f64) as i32
        };
        [c(0), c(1)]
    }

    /// Counts to radians with this plant's resolution.
    pub fn counts_to_rad(&self, counts: [i32; 2]) -> Vec2 {
        Vec2::new(
            counts[0] as f64 * std::f64::consts::TAU / self.counts_per_rev[0] as f64,
            counts[1] as f64 * std::f64::consts::TAU / self.counts_per_rev[1] as f64,
        )
    }

    /// Integrate `dt` seconds with the active torque held, in RK4 sub-steps. Each
    /// disturbance begins and ends between sub-steps (see [`crate::disturbances`]).
    pub fn advance(&mut self, dt: f64) {
        let h = dt / self.substeps as f64;
        let scheduled = !self.disturbances.is_empty();
        for k in 0..self.substeps {
            if scheduled {
                let t = self.time + k as f64 * h;
                self.disturbances.begin_substep(t, h, &self.state.q, &mut self.state.qd, &mut self.arm);
            }
            let ext = self.disturbances.any_active().then_some(&self.disturbances);
            self.state = rk4(&self.arm, &self.friction, &self.state, &self.active, h, ext);
            if scheduled {
                self.disturbances.end_substep(&self.arm, &self.state.q, &self.state.qd);
            }
        }
        self.time += dt;
    }

    /// Total mechanical energy plus the energy stored in the bristles, J.
    pub fn energy(&self) -> f64 {
        let s = &self.state;
        arm::kinetic_energy(&self.arm, &s.q, &s.qd)
            + arm::potential_energy(&self.arm, &s.q)
            + self.friction.bristle_energy(&s.z)
    }
}

/// The joint torque the arm has for acceleration without disturbances:
/// τ − C q̇ − g − f(z, q̇), N·m.
fn free_torque(arm: &ArmParams, fr: &FrictionModel, s: &PlantState, tau: &Vec2) -> Vec2 {
    tau - coriolis(arm, &s.q, &s.qd) * s.qd - gravity(arm, &s.q) - fr.force(&s.z, &s.qd)
}

/// M q̈ = rhs on the joints not `held`; a held joint does not accelerate (its
/// velocity is zero and stays so: the obstacle takes whatever torque it gets).
fn constrained_qdd(m: &Mat2, rhs: &Vec2, held: [bool; 2]) -> Vec2 {
    match held {
        [false, false] => {
            // M is symmetric positive definite for every q, so the 2×2 solve cannot fail.
            let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
            Vec2::new((m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1]) / det, (m[(0, 0)] * rhs[1] - m[(1, 0)] * rhs[0]) / det)
        }
        [true, false] => Vec2::new(0.0, rhs[1] / m[(1, 1)]),
        [false, true] => Vec2::new(rhs[0] / m[(0, 0)], 0.0),
        [true, true] => Vec2::zeros(),
    }
}

/// Right-hand side of (2)–(3): q̈ = M⁻¹(τ − C q̇ − g − f(z, q̇)), ż from the model;
/// with disturbances acting (`ext`), the forces on the tip add Jᵀ F to τ and the
/// blocked joints do not accelerate.
fn derivative(arm: &ArmParams, fr: &FrictionModel, s: &PlantState, tau: &Vec2, ext: Option<&Schedule>) -> PlantState {
    let m = inertia(arm, &s.q);
    let rhs = free_torque(arm, fr, s, tau);
    let qdd = match ext {
        None => constrained_qdd(&m, &rhs, [false, false]),
        Some(d) => constrained_qdd(&m, &(rhs + d.force_torque(arm, &s.q, &s.qd)), d.held()),
    };
    PlantState { q: s.qd, qd: qdd, z: fr.z_dot(&s.z, &s.qd) }
}

/// One classical RK4 step of the whole state.
///
/// The bristle state is integrated with the rest: over a sub-step h ≤ 0.1 ms the
/// stiffness ψh = σ0/fc·|q̇|·h stays far below RK4's stability limit (≈ 2.8) for
/// any speed the arm can reach (|q̇| < 2700 rad/s here).
fn rk4(arm: &ArmParams, fr: &FrictionModel, s: &PlantState, tau: &Vec2, h: f64, ext: Option<&Schedule>) -> PlantState {
    let add =
        |a: &PlantState, k: &PlantState, c: f64| PlantState { q: a.q + k.q * c, qd: a.qd + k.qd * c, z: a.z + k.z * c };
    let k1 = derivative(arm, fr, s, tau, ext);
    let k2 = derivative(arm, fr, &add(s, &k1, 0.5 * h), tau, ext);
    let k3 = derivative(arm, fr, &add(s, &k2, 0.5 * h), tau, ext);
    let k4 = derivative(arm, fr, &add(s, &k3, h), tau, ext);
    PlantState {
        q: s.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * (h / 6.0),
        qd: s.qd + (k1.qd + (k2.qd + k3.qd) * 2.0 + k4.qd) * (h / 6.0),
        z: s.z + (k1.z + (k2.z + k3.z) * 2.0 + k4.z) * (h / 6.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arm::DahlParams;

    fn cfg(friction: FrictionModel) -> PlantConfig {
        PlantConfig {
            friction,
            substeps: 10,
            counts_per_rev: [1_024_000, 655_360],
            torque_limit: [200.0, 15.0],
            q0_deg: [60.0, 100.0],
        }
    }

    fn frictionless() -> FrictionModel {
        // Tiny σ0/fc and fv: the bristle term is negligible, so energy is conserved.
        FrictionModel::Dahl(DahlParams { fv: [0.0, 0.0], fc: [1.0, 1.0], sigma0: [0.0, 0.0] })
    }

    /// The frictionless, unforced arm conserves E = K + U over a simulated minute.
    /// RK4 at h = 0.1 ms has a local error O(h⁵); the stated tolerance is 1e-6 of
    /// the energy scale m g l (≈ 40 J).
    #[test]
    fn energy_conserved_without_friction() {
        let mut p = Plant::new(ArmParams::CICESE, &cfg(frictionless()), 1e-3);
        p.set_state(PlantState { q: Vec2::new(1.2, -0.7), qd: Vec2::new(0.5, 2.0), z: Vec2::zeros() });
        let e0 = p.energy();
        let mut worst: f64 = 0.0;
        for _ in 0..60_000 {
            p.on_sync();
            worst = worst.max((p.energy() - e0).abs());
        }
        let scale = ArmParams::CICESE.lumped()[3];
        println!("energy drift over 60 s: {worst:.3e} J (scale {scale:.1} J)");
        assert!(worst < 1e-6 * scale, "drift {worst} J");
        // And the arm really moved: this is not a trivial rest state.
        assert!(p.state().qd.norm() > 0.1);
    }

    /// With Dahl friction the total energy (including ½σ0z²) never rises and the
    /// arm comes to rest.
    #[test]
    fn friction_dissipates() {
        let f = FrictionModel::Dahl(DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] });
        let mut p = Plant::new(ArmParams::CICESE, &cfg(f), 1e-3);
        p.set_state(PlantState { q: Vec2::new(1.2, -0.7), qd: Vec2::new(0.5, 2.0), z: Vec2::zeros() });
        let e0 = p.energy();
        let mut prev = e0;
        for _ in 0..20_000 {
            p.on_sync();
            let e = p.energy();
            assert!(e <= prev + 1e-9, "energy rose from {prev} to {e}");
            prev = e;
        }
        assert!(prev < e0 - 1.0, "dissipated only {} J", e0 - prev);
    }

    /// A torque commanded after SYNC k acts only from SYNC k+1.
    #[test]
    fn torque_acts_one_sync_later() {
        let mut p = Plant::new(ArmParams::CICESE, &cfg(frictionless()), 1e-3);
        p.on_sync();
        p.command_torque(Vec2::new(10.0, 1.0));
        assert_eq!(p.applied_torque(), Vec2::zeros());
        p.on_sync();
        assert_eq!(p.applied_torque(), Vec2::new(10.0, 1.0));
        p.command_torque(Vec2::new(500.0, -50.0));
        p.on_sync();
        assert_eq!(p.applied_torque(), Vec2::new(200.0, -15.0));
    }

    #[test]
    fn encoder_floors_to_counts() {
        let p = Plant::new(ArmParams::CICESE, &cfg(frictionless()), 1e-3);
        let c = p.encoder_counts();
        // 60° of 1,024,000 counts/rev = 170,666.67 → 170,666; 100° of 655,360 → 182,044.4 → 182,044.
        assert_eq!(c, [170_666, 182_044]);
        let q = p.counts_to_rad(c);
        assert!((q[0] - 60f64.to_radians()).abs() < std::f64::consts::TAU / 1_024_000.0);
    }
}
