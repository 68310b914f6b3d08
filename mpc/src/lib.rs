//! # mpc
//!
//! Springback models and the nonlinear model predictive controller of incremental bending
//! (DESIGN.md; the paper's eq. 7 and Table 3).
//!
//! * [`model`]: the [`SpringbackModel`] trait (`x[k+1] = F(x[k], u[k])` with derivatives),
//!   [`Gardiner`] (`F = x + g(u)`) and [`GpEnhanced`] (`F = x + g(u) + m(x, u)`);
//! * [`problem`]: [`MpcProblem`] (horizons, weights, bounds, reference, tolerance, tail
//!   convention), validated once;
//! * [`solver`]: the global scan + bracketed refinement solver, allocation-free, always
//!   feasible where a feasible input exists;
//! * [`controller`]: [`Controller::next_input`] once per bend, the [`Plant`] trait, and
//!   [`run_episode`], the closed loop with seeded measurement noise.
//!
//! Angles are radians throughout.

pub mod controller;
mod error;
pub mod model;
pub mod problem;
pub mod solver;

pub use controller::{run_episode, Controller, Decision, Episode, Outcome, Plant};
pub use error::MpcError;
pub use model::{Gardiner, GpEnhanced, Sample, SpringbackModel};
pub use problem::{MpcProblem, Tail};
pub use solver::{SolveStatus, Solver, SolverSettings};
