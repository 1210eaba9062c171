//! The controllers, behind one trait, and the contours they follow.
//!
//! The paper's hierarchical velocity-field controller (Moreno-Valenzuela & Kelly,
//! 2006): an outer kinematic loop (9)–(10) turns the contour's field v(y) into
//! desired joint velocities ω_d ([`field_loop`]); an inner joint-velocity loop turns
//! ω_d into torques, either with the Dahl friction observer (13)–(15) ([`dahl`]) or
//! with viscous compensation only (19)–(20) ([`viscous`]).
//!
//! Beside them, the time-parameterised baseline ([`baseline`]): the same contour as a
//! trajectory at the field's speed ([`trajectory`]), tracked in joint space by the
//! Slotine–Li law with either friction compensation ([`baseline_dahl`],
//! [`baseline_viscous`]). Every controller can step on the state predicted one
//! period ahead ([`delay`], `[control] delay_compensation`).
//!
//! A new controller is one file here implementing [`Controller`] and [`FromSetup`]
//! plus one line in the `controllers!` list at the bottom of this file.

pub mod baseline;
pub mod contour;
pub mod delay;
pub mod field_loop;
pub mod stability;
pub mod trajectory;

use crate::config::Setup;
use arm::Vec2;
use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use baseline::{BaselineGains, BaselineRecord};
pub use contour::{CircleField, Contour, ContourConfig};
pub use field_loop::{FieldLoop, FieldLoopRecord, FieldLoopState, Gains, OuterLoopSample};

/// What one cycle measures: joint angles from the encoders, already in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Joint angles, rad (quantised by the encoders).
    pub q: Vec2,
}

/// What one step gives: the torque, the part of the `/control` record every
/// controller fills, and the controller's own part.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Output<R> {
    /// Joint torques, N·m (before the gateway's saturation).
    pub tau: Vec2,
    /// The joint velocity the controller used, rad/s.
    pub qd: Vec2,
    /// Tip position y = h(q), m.
    pub y: Vec2,
    /// Contouring error at y, m.
    pub e_c: f64,
    /// The controller's own record fields.
    pub record: R,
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

/// A controller: its state, one step per period, its own record fields.
///
/// `step` must not allocate, lock or block: it runs in the real-time cycle.
pub trait Controller: Send + 'static {
    /// The controller's own part of the `/control` record, flattened into it; its
    /// JSON schema is derived from the type.
    type Record: Copy + Default + Serialize + DeserializeOwned + JsonSchema + Send + 'static;
    /// Its name in configs, logs and tables.
    fn name(&self) -> &'static str;
    /// One period: the measurement in, the torque and the record out.
    fn step(&mut self, m: &Measurement) -> Result<Output<Self::Record>, StepError>;
}

/// How a controller is made from a set-up.
pub trait FromSetup {
    /// The controller for `setup`, at rest before the first measurement.
    fn from_setup(setup: &Setup) -> Self;
}

/// Something to do with a controller whose type is chosen at run time (a trial
/// runs generic code for the concrete type, so the cycle has no dynamic dispatch).
pub trait WithController {
    /// What it gives back.
    type Out;
    /// Do it with `c`.
    fn run<C: Controller>(self, c: C) -> Self::Out;
}

/// Declares each controller's module, [`ControllerKind`] (the names a trial can
/// run) and how each is built.
macro_rules! controllers {
    ($($(#[$doc:meta])* $variant:ident => $module:ident::$ty:ident = $name:literal,)*) => {
        $(pub mod $module;)*

        /// The controllers a trial can name (`--controller`).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum ControllerKind {
            $($(#[$doc])* #[serde(rename = $name)] $variant,)*
        }

        impl ControllerKind {
            /// Every controller, in the order trials run them.
            pub const ALL: &'static [ControllerKind] = &[$(ControllerKind::$variant,)*];

            /// Its name in configs, logs and tables.
            pub fn name(self) -> &'static str {
                match self {
                    $(ControllerKind::$variant => $name,)*
                }
            }

            /// The controller of this name.
            pub fn from_name(name: &str) -> Option<ControllerKind> {
                ControllerKind::ALL.iter().copied().find(|k| k.name() == name)
            }

            /// Build it for `setup` and hand it to `w`.
            pub fn with<W: WithController>(self, setup: &Setup, w: W) -> W::Out {
                match self {
                    $(ControllerKind::$variant => w.run(<$module::$ty as FromSetup>::from_setup(setup)),)*
                }
            }
        }
    };
}

controllers! {
    /// PD with compensation plus the Dahl observer, (13)–(15).
    Dahl => dahl::DahlLoop = "dahl",
    /// PD with compensation of viscous friction only, (19)–(20).
    Viscous => viscous::ViscousLoop = "viscous",
    /// The contour as a trajectory, tracked by Slotine–Li with the Dahl observer.
    BaselineDahl => baseline_dahl::BaselineDahl = "baseline_dahl",
    /// The contour as a trajectory, tracked by Slotine–Li with viscous compensation.
    BaselineViscous => baseline_viscous::BaselineViscous = "baseline_viscous",
}
