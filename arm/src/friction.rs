//! Joint friction: Dahl with viscous (3)–(4), its stable exact step, and LuGre.

use crate::Vec2;
use serde::{Deserialize, Serialize};

/// Dahl + viscous friction per joint, (3)–(4):
/// ż = −Ψ(q̇) z + q̇, f = Σ0 z + Fv q̇, Ψ = diag(σ0ᵢ/fcᵢ |q̇ᵢ|).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DahlParams {
    /// Viscous coefficients Fv, N·m·s/rad.
    pub fv: [f64; 2],
    /// Coulomb levels fC, N·m.
    pub fc: [f64; 2],
    /// Bristle stiffness Σ0, N·m/rad.
    pub sigma0: [f64; 2],
}

/// LuGre friction per joint (Canudas de Wit et al. 1995): a Dahl bristle with a
/// Stribeck curve and micro-damping σ1, so the plant can be made harder than the
/// Dahl model the controller assumes.
/// ż = q̇ − σ0 |q̇| / s(q̇) z, s(v) = fc + (fs − fc) e^{−(v/vs)²},
/// f = σ0 z + σ1 ż + fv q̇.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LuGreParams {
    /// Viscous coefficients, N·m·s/rad.
    pub fv: [f64; 2],
    /// Coulomb levels, N·m.
    pub fc: [f64; 2],
    /// Static (break-away) levels, N·m.
    pub fs: [f64; 2],
    /// Stribeck velocities, rad/s.
    pub vs: [f64; 2],
    /// Bristle stiffness, N·m/rad.
    pub sigma0: [f64; 2],
    /// Bristle damping, N·m·s/rad.
    pub sigma1: [f64; 2],
}

/// The friction a plant has: the paper's Dahl model or the harder LuGre model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase", deny_unknown_fields)]
pub enum FrictionModel {
    /// Dahl + viscous, (3)–(4).
    Dahl(DahlParams),
    /// LuGre (Stribeck + σ1).
    Lugre(LuGreParams),
}

impl DahlParams {
    /// Ψ(q̇) of (3), the diagonal as a vector.
    pub fn psi(&self, qd: &Vec2) -> Vec2 {
        Vec2::new(self.sigma0[0] / self.fc[0] * qd[0].abs(), self.sigma0[1] / self.fc[1] * qd[1].abs())
    }

    /// Friction torque (4): f = Σ0 z + Fv q̇.
    pub fn force(&self, z: &Vec2, qd: &Vec2) -> Vec2 {
        Vec2::new(self.sigma0[0] * z[0] + self.fv[0] * qd[0], self.sigma0[1] * z[1] + self.fv[1] * qd[1])
    }

    /// Every field that is not positive and finite, by name.
    pub fn problems(&self) -> Vec<(&'static str, usize, f64)> {
        let mut out = Vec::new();
        for (name, v) in [("fv", self.fv), ("fc", self.fc), ("sigma0", self.sigma0)] {
            for (i, x) in v.iter().enumerate() {
                if !(x.is_finite() && *x > 0.0) {
                    out.push((name, i, *x));
                }
            }
        }
        out
    }
}

impl LuGreParams {
    /// Stribeck curve s(v).
    fn stribeck(&self, i: usize, v: f64) -> f64 {
        self.fc[i] + (self.fs[i] - self.fc[i]) * (-(v / self.vs[i]).powi(2)).exp()
    }
}

impl FrictionModel {
    /// Bristle state derivative ż.
    pub fn z_dot(&self, z: &Vec2, qd: &Vec2) -> Vec2 {
        match self {
            FrictionModel::Dahl(p) => qd - p.psi(qd).component_mul(z),
            FrictionModel::Lugre(p) => {
                Vec2::from_fn(|i, _| qd[i] - p.sigma0[i] * qd[i].abs() / p.stribeck(i, qd[i]) * z[i])
            }
        }
    }

    /// Friction torque opposing motion.
    pub fn force(&self, z: &Vec2, qd: &Vec2) -> Vec2 {
        match self {
            FrictionModel::Dahl(p) => p.force(z, qd),
            FrictionModel::Lugre(p) => {
                let zd = self.z_dot(z, qd);
                Vec2::from_fn(|i, _| p.sigma0[i] * z[i] + p.sigma1[i] * zd[i] + p.fv[i] * qd[i])
            }
        }
    }

    /// Bristle stiffness σ0 (for the stored-energy term ½σ0 z²).
    pub fn sigma0(&self) -> [f64; 2] {
        match self {
            FrictionModel::Dahl(p) => p.sigma0,
            FrictionModel::Lugre(p) => p.sigma0,
        }
    }

    /// Potential energy stored in the bristles, ½ Σ σ0ᵢ zᵢ².
    pub fn bristle_energy(&self, z: &Vec2) -> f64 {
        let s = self.sigma0();
        0.5 * (s[0] * z[0] * z[0] + s[1] * z[1] * z[1])
    }
}

/// One exact step of ż = −ψ z + u over `t` seconds with ψ ≥ 0 and u held:
/// z⁺ = e^{−ψt} z + (1 − e^{−ψt})/ψ · u (→ z + u·t as ψ → 0).
///
/// Forward Euler, z⁺ = z + t(u − ψz), diverges once ψt > 2; at 1 ms and speed the
/// Dahl Ψ(q̇) of (3) gets there (σ0/fc ≈ 10 rad⁻¹ here, so |q̇| > 200 rad/s, and far
/// sooner for stiffer bristles). The exact solution is bounded by |u|/ψ for any ψt,
/// and it is what the observer (15) and the plant's state use.
pub fn dahl_step(z: f64, u: f64, psi: f64, t: f64) -> f64 {
    let x = psi * t;
    let gain = if x < 1e-9 { t * (1.0 - 0.5 * x) } else { -(-x).exp_m1() / psi };
    (-x).exp() * z + gain * u
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fine-step RK4 reference for ż = −ψ z + u.
    fn reference(z0: f64, u: f64, psi: f64, t: f64, n: usize) -> f64 {
        let h = t / n as f64;
        let f = |z: f64| -psi * z + u;
        let mut z = z0;
        for _ in 0..n {
            let k1 = f(z);
            let k2 = f(z + 0.5 * h * k1);
            let k3 = f(z + 0.5 * h * k2);
            let k4 = f(z + h * k3);
            z += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        z
    }

    #[test]
    fn exact_step_matches_fine_reference() {
        for &(z0, u, psi) in
            &[(0.0, 1.0, 10.0), (0.05, -2.0, 3.0), (-0.1, 0.5, 0.0), (0.02, 0.0, 150.0), (1e-3, 3.0, 1e-12)]
        {
            let t = 1e-3;
            let exact = dahl_step(z0, u, psi, t);
            let fine = reference(z0, u, psi, t, 10_000);
            assert!((exact - fine).abs() <= 1e-12 * (1.0 + fine.abs()), "z0={z0} u={u} ψ={psi}: {exact} vs {fine}");
        }
    }

    /// Over many steps along a time-varying speed (so ψ and u change each step) the
    /// exact step agrees with a fine integration of the same piecewise-constant input.
    #[test]
    fn many_steps_along_a_trajectory() {
        let p = DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] };
        let t = 1e-3;
        let (mut z, mut zr) = (0.0, 0.0);
        for k in 0..2000 {
            let qd = 2.0 * (k as f64 * 0.01).sin();
            let psi = p.sigma0[0] / p.fc[0] * f64::abs(qd);
            z = dahl_step(z, qd, psi, t);
            zr = reference(zr, qd, psi, t, 200);
        }
        assert!((z - zr).abs() < 1e-10, "{z} vs {zr}");
    }

    /// At ψT ≫ 2 forward Euler blows up; the exact step stays within |u|/ψ.
    #[test]
    fn stays_bounded_where_euler_diverges() {
        let (psi, u, t) = (50_000.0, 3.0, 1e-3); // ψT = 50
        let (mut z, mut ze) = (0.0f64, 0.0f64);
        for _ in 0..100 {
            z = dahl_step(z, u, psi, t);
            ze += t * (u - psi * ze);
        }
        assert!(z.abs() <= u / psi * (1.0 + 1e-12), "exact z = {z}");
        assert!((z - u / psi).abs() < 1e-15);
        assert!(!ze.is_finite() || ze.abs() > 1e50, "Euler stayed bounded: {ze}");
    }

    /// The friction torque of (4) saturates at the Coulomb level in steady sliding:
    /// z → fc/σ0 · sign(q̇), so f → fc sign(q̇) + fv q̇.
    #[test]
    fn steady_sliding_reaches_coulomb_level() {
        let p = DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] };
        let qd = Vec2::new(0.5, -0.8);
        let mut z = Vec2::zeros();
        for _ in 0..20_000 {
            let psi = p.psi(&qd);
            z = Vec2::new(dahl_step(z[0], qd[0], psi[0], 1e-3), dahl_step(z[1], qd[1], psi[1], 1e-3));
        }
        let f = p.force(&z, &qd);
        assert!((f[0] - (7.17 + 2.288 * 0.5)).abs() < 1e-9);
        assert!((f[1] - (-1.734 - 0.175 * 0.8)).abs() < 1e-9);
    }

    /// LuGre with fs = fc and σ1 = 0 is Dahl.
    #[test]
    fn lugre_reduces_to_dahl() {
        let d = DahlParams { fv: [2.288, 0.175], fc: [7.17, 1.734], sigma0: [72.0, 17.0] };
        let l = LuGreParams { fv: d.fv, fc: d.fc, fs: d.fc, vs: [0.1, 0.1], sigma0: d.sigma0, sigma1: [0.0, 0.0] };
        let z = Vec2::new(0.03, -0.05);
        let qd = Vec2::new(0.7, -1.3);
        let (fd, fl) = (FrictionModel::Dahl(d), FrictionModel::Lugre(l));
        assert!((fd.z_dot(&z, &qd) - fl.z_dot(&z, &qd)).norm() < 1e-14);
        assert!((fd.force(&z, &qd) - fl.force(&z, &qd)).norm() < 1e-14);
    }
}
