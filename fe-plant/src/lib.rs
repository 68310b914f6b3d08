//! # fe-plant
//!
//! A reduced-order, geometrically nonlinear finite-element plant of one webbing of a
//! craniomaxillofacial fixation plate: 2-D corotational Euler-Bernoulli beam elements
//! (force-based by default, displacement-based as an option) with fiber integration through
//! the thickness and a J2 law at every fiber: elastic-perfectly plastic by default, with
//! linear isotropic, kinematic or mixed hardening as options, and the constants of the metals
//! plates are made of ([`Grade`]).
//!
//! Layers, one responsibility each (DESIGN.md): [`material`] (fiber law, trial/commit) →
//! [`section`] (fiber integration) → [`element`] (basic system and corotational transformation)
//! → `assembly` (global Newton-Raphson) → [`plant`] (gripper kinematics, bend/release/measure).
//!
//! ```
//! use fe_plant::{BendingPlant, PlantConfig};
//! let mut plant = BendingPlant::new(PlantConfig::default()).unwrap();
//! let out = plant.bend(10f64.to_radians()).unwrap();
//! assert!(out.x_after > 0.0 && out.x_after < out.loaded_angle);
//! ```
//!
//! Internally everything is SI (m, Pa, rad).

pub mod analytic;
mod any;
mod assembly;
pub mod config;
pub mod element;
pub mod error;
pub mod fibers;
pub mod material;
pub mod plant;
pub mod section;
pub mod solid;
#[cfg(test)]
mod test_util;
pub mod torsion;

pub use any::{AnyPlant, Backend};
pub use config::{BeamTheory, BendMode, GripperMode, PlantConfig, SolverSettings, WidthProfile};
pub use element::ElementKind;
pub use error::{FeError, Phase};
pub use material::{Grade, GradeRange, Hardening, Material, SectionKind, THICKNESS_TOLERANCE};
pub use plant::{BendOutcome, BendingPlant, EndLoad, EndPose, PathPoint};
pub use solid::{SolidMesh, SolidPlant, SolidSettings};
