//! The receding-horizon controller, called once per bend (the closed loop that calls it is
//! [`crate::episode`]).

use serde::{Deserialize, Serialize};

use crate::model::{Memory, SpringbackModel};
use crate::problem::{MpcProblem, MAX_CONTROL_HORIZON};
use crate::select::{Band, Choice};
use crate::session::{check_history, Policy};
use crate::solver::{SolveStatus, Solver, SolverSettings};
use crate::MpcError;

/// One controller decision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// The input to apply now, `u[k]` \[rad\].
    pub u: f64,
    /// The model's prediction of the angle after it, `F(x[k], u[k])` \[rad\].
    pub predicted: f64,
    /// How the solve went.
    pub status: SolveStatus,
}

/// A nonlinear MPC for incremental bending: holds the model, the validated problem and the
/// solver, and warm-starts each solve from the previous plan shifted by one bend.
#[derive(Debug, Clone)]
pub struct Controller<M> {
    model: M,
    problem: MpcProblem,
    solver: Solver,
    plan: [f64; MAX_CONTROL_HORIZON],
    has_plan: bool,
}

impl<M: SpringbackModel> Controller<M> {
    /// A controller; the problem is validated here, once.
    pub fn new(model: M, problem: MpcProblem, settings: SolverSettings) -> Result<Self, MpcError> {
        problem.validate()?;
        Ok(Self {
            model,
            problem,
            solver: Solver::new(settings),
            plan: [0.0; MAX_CONTROL_HORIZON],
            has_plan: false,
        })
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The model, to update it between bends (a webbing's history, online learning).
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// The problem.
    pub fn problem(&self) -> &MpcProblem {
        &self.problem
    }

    /// Forgets the warm start (a new webbing).
    pub fn reset(&mut self) {
        self.has_plan = false;
    }

    /// Solves the problem from the measured angle `x_measured` \[rad\] and returns the input to
    /// apply now. Errors only on a non-finite measurement.
    pub fn next_input(&mut self, x_measured: f64) -> Result<Decision, MpcError> {
        if !x_measured.is_finite() {
            return Err(MpcError::NotFinite {
                field: "x_measured",
                value: x_measured,
            });
        }
        let m = self.problem.control_horizon;
        // Receding horizon: the previous plan shifted by one, its last input repeated.
        let mut warm = [f64::NAN; MAX_CONTROL_HORIZON];
        if self.has_plan {
            for j in 0..m {
                warm[j] = self.plan[(j + 1).min(m - 1)];
            }
        }
        let status = self.solver.solve(
            &self.model,
            &self.problem,
            x_measured,
            if self.has_plan {
                Some(&warm[..m])
            } else {
                None
            },
        )?;
        let u = self.solver.inputs(m);
        self.plan[..m].copy_from_slice(u);
        self.has_plan = true;
        let u0 = u[0];
        Ok(Decision {
            u: u0,
            predicted: self.model.predict(x_measured, u0),
            status,
        })
    }
}

impl<M: SpringbackModel + Memory> Policy for Controller<M> {
    /// The eq.-7 MPC's decision at `xm` (its own problem's bounds; the band's are the
    /// session's).
    fn choose(&mut self, xm: f64, _band: &Band) -> Result<Choice, MpcError> {
        let d = self.next_input(xm)?;
        Ok(Choice {
            u: d.u,
            predicted: d.predicted,
            predicted_sd: None,
            p_overbend: None,
            status: Some(d.status),
        })
    }

    /// The eq.-7 MPC learns nothing from a bend; its model records the webbing's history.
    fn observe(&mut self, xm: f64, u: f64, _xm_next: f64) -> Result<(), MpcError> {
        self.model.record_bend(xm, u);
        Ok(())
    }

    fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        check_history(loaded_max)?;
        self.model.set_loaded_max(loaded_max);
        Ok(())
    }
}

// The closed loop's items, where they were before they got their own module.
pub use crate::episode::{run_episode, Episode, Outcome, Plant, SolveRecord};
