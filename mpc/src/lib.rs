//! # mpc
//!
//! Springback models and the nonlinear model predictive controller of incremental bending
//! (DESIGN.md; the paper's eq. 7 and Table 3).
//!
//! * [`model`]: the [`SpringbackModel`] trait (`x[k+1] = F(x[k], u[k])` with derivatives),
//!   [`Gardiner`] (`F = x + g(u)`) and [`GpEnhanced`] (`F = x + g(u) + m(x, u)`, or
//!   `m(x, u, h)` with the plastic history `h` that [`WithHistory`] carries);
//! * [`problem`]: [`MpcProblem`] (horizons, weights, bounds, reference, tail convention),
//!   validated once, and the closed loop's [`Stopping`] rules (tolerance, bend budget);
//! * [`solver`]: the global scan + bracketed refinement solver, allocation-free, always
//!   feasible where a feasible input exists;
//! * [`chance`]: [`ChanceController`] (`gp-chance`), which bounds the probability of an
//!   overbend with the model's predictive variance and picks the bend most likely to land in
//!   the band;
//! * [`defaults`]: the paper's experiment (band, sensor, bend budget, target, input bound),
//!   stated once;
//! * [`controller`]: [`Controller::next_input`] once per bend;
//! * [`select`]: every controller by its stable id ([`ControllerId`], [`AnyController`]),
//!   built from shared [`Models`];
//! * [`session`]: one webbing's closed loop as a state machine ([`Session::step`]: a
//!   measurement in, the next bend or why it is done out), which owns the stopping rules, the
//!   mirroring of negative targets, the hand-off to the next webbing and the replay, for every
//!   caller;
//! * [`episode`]: the [`Plant`] trait, a seeded [`Sensor`] and [`simulate`], a session driven
//!   against a plant (the simulator beside the controller, not inside it); [`run_episode`] in
//!   the paper's record.
//!
//! Angles are radians throughout.
//!
//! ```
//! use mpc::{Controller, Gardiner, MpcProblem, Plant, SolverSettings};
//!
//! // The paper's problem (Table 3) with the Gardiner model of the default webbing, whose
//! // constant c = S L / (E t) the plant derives (from its section and material).
//! let model = Gardiner::new(fe_plant::PlantConfig::default().gardiner_c())?;
//! let mut ctl = Controller::new(model, MpcProblem::paper(), SolverSettings::default())?;
//! // Once per bend: the measured angle in, the bend to apply out.
//! let d = ctl.next_input(0.0)?;
//! assert!(d.status.feasible && d.status.converged);
//! assert!(d.u > 20f64.to_radians() && d.predicted <= MpcProblem::paper().x_max);
//!
//! // Or the whole loop against a plant (here one that obeys the model exactly).
//! struct Exact(f64, Gardiner);
//! impl Plant for Exact {
//!     fn bend(&mut self, u: f64) -> Result<f64, Box<dyn std::error::Error + Send + Sync>> {
//!         self.0 += mpc::model::gardiner(u, self.1.c);
//!         Ok(self.0)
//!     }
//! }
//! let mut ctl = Controller::new(model, MpcProblem::paper_aggressive(), SolverSettings::default())?;
//! let stop = mpc::Stopping::paper();
//! let ep = mpc::run_episode(&mut ctl, &mut Exact(0.0, model), 0.0, &stop, 0.0, 1)?;
//! assert_eq!(ep.outcome, mpc::Outcome::Converged { steps: 1 });
//! # Ok::<(), mpc::MpcError>(())
//! ```

pub mod brent;
pub mod chance;
pub mod confirm;
pub mod controller;
pub mod defaults;
pub mod episode;
mod error;
pub mod model;
pub mod online;
pub mod problem;
pub mod risk;
pub mod secant;
pub mod select;
pub mod session;
pub mod solver;

pub use chance::{
    BatchScale, Calibration, ChanceController, ChanceDecision, ChanceMode, ChanceSettings,
};
pub use confirm::{Confirm, Posterior};
pub use controller::{Controller, Decision};
pub use episode::{
    run_episode, simulate, End, Episode, Outcome, Plant, Sensor, SolveRecord, Trace,
};
pub use error::MpcError;
pub use model::{
    Gardiner, GpEnhanced, GpFit, GpKind, Memory, Sample, SpringbackModel, WithHistory,
};
pub use online::OnlineChance;
pub use problem::{MpcProblem, Stopping, Tail};
pub use risk::Risk;
pub use secant::Secant;
pub use select::{
    AnyController, Band, Choice, ControllerId, ControllerSpec, Learning, ModelKind, Models,
    ProblemSettings,
};
pub use session::{Decided, DoneReason, Next, Policy, Session, Step};
pub use solver::{SolveStatus, Solver, SolverSettings};
