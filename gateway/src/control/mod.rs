//! The hierarchical velocity-field controller of Moreno-Valenzuela & Kelly (2006).
//!
//! Outer (kinematic) loop (9)–(10) turns the desired field v(y) into desired joint
//! velocities ω_d; an inner joint-velocity loop turns ω_d into torques, either with
//! the Dahl friction observer (13)–(15) or with viscous compensation only (19)–(20).
//! One step is a pure function: see [`step`].

pub mod field;
pub mod step;

pub use field::{CircleField, VelocityField};
pub use step::{step, Controller, ControllerState, Gains, InnerLoop, Measurement, StepError, StepOutput};
