//! Link lengths, masses and inertias of the arm.

use serde::{Deserialize, Serialize};

/// Physical parameters of a two-link arm (SI units).
///
/// For the CICESE direct-drive arm these are the published values of the paper's
/// ref. [11]; they reproduce that paper's lumped parameters
/// θ = [2.352, 0.0838, 0.1019, 38.47, 1.827].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    /// Length of link 1, m.
    pub l1: f64,
    /// Length of link 2, m.
    pub l2: f64,
    /// Distance from joint 1 to the centre of mass of link 1, m.
    pub lc1: f64,
    /// Distance from joint 2 to the centre of mass of link 2, m.
    pub lc2: f64,
    /// Mass of link 1, kg.
    pub m1: f64,
    /// Mass of link 2, kg.
    pub m2: f64,
    /// Inertia of link 1 about its centre of mass, kg·m².
    pub i1: f64,
    /// Inertia of link 2 about its centre of mass, kg·m².
    pub i2: f64,
    /// Gravitational acceleration, m/s².
    pub g: f64,
}

/// A parameter that cannot describe a physical arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    /// The offending field, as named in the config file.
    pub field: &'static str,
    /// Why it was refused.
    pub reason: String,
}

impl std::fmt::Display for ParamError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for ParamError {}

impl ArmParams {
    /// The CICESE two-link direct-drive arm of the paper's experiments.
    pub const CICESE: ArmParams =
        ArmParams { l1: 0.45, l2: 0.45, lc1: 0.091, lc2: 0.048, m1: 23.902, m2: 3.880, i1: 1.266, i2: 0.093, g: 9.81 };

    /// The smaller CICESE "Pelican" arm (Kelly, Santibáñez & Loría 2005, Table 5.1).
    pub const PELICAN: ArmParams = ArmParams {
        l1: 0.26,
        l2: 0.26,
        lc1: 0.0983,
        lc2: 0.0229,
        m1: 6.5225,
        m2: 2.0458,
        i1: 0.1213,
        i2: 0.0116,
        g: 9.81,
    };

    /// Every problem with these parameters (empty when they describe a physical arm).
    pub fn problems(&self) -> Vec<ParamError> {
        let mut out = Vec::new();
        let positive =
            [("l1", self.l1), ("l2", self.l2), ("m1", self.m1), ("m2", self.m2), ("i1", self.i1), ("i2", self.i2)];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                out.push(ParamError { field, reason: format!("must be a positive finite number, got {v}") });
            }
        }
        for (field, v) in [("lc1", self.lc1), ("lc2", self.lc2), ("g", self.g)] {
            if !(v.is_finite() && v >= 0.0) {
                out.push(ParamError { field, reason: format!("must be a non-negative finite number, got {v}") });
            }
        }
        out
    }

    /// Lumped parameters θ of ref. [11]:
    /// θ1 = m1 lc1² + m2 l1² + m2 lc2² + I1 + I2, θ2 = m2 l1 lc2, θ3 = m2 lc2² + I2,
    /// θ4 = m1 lc1 + m2 l1 (times g in g(q)), θ5 = m2 lc2 (times g).
    pub fn lumped(&self) -> [f64; 5] {
        [
            self.m1 * self.lc1.powi(2) + self.m2 * (self.l1.powi(2) + self.lc2.powi(2)) + self.i1 + self.i2,
            self.m2 * self.l1 * self.lc2,
            self.m2 * self.lc2.powi(2) + self.i2,
            (self.m1 * self.lc1 + self.m2 * self.l1) * self.g,
            self.m2 * self.lc2 * self.g,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published lumped parameters of ref. [11] follow from the link parameters.
    #[test]
    fn cicese_reproduces_published_lumped_parameters() {
        let th = ArmParams::CICESE.lumped();
        let published = [2.352, 0.0838, 0.1019, 38.47, 1.827];
        for (a, b) in th.iter().zip(published) {
            assert!((a - b).abs() / b < 0.01, "{a} vs published {b}");
        }
    }

    #[test]
    fn problems_name_the_field() {
        let mut p = ArmParams::CICESE;
        p.m2 = -1.0;
        p.l1 = f64::NAN;
        let fields: Vec<_> = p.problems().iter().map(|e| e.field).collect();
        assert_eq!(fields, vec!["l1", "m2"]);
        assert!(ArmParams::CICESE.problems().is_empty());
    }
}
