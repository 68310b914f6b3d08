//! The crate's error type: every failure says where it happened.

use std::fmt;

/// Which phase of a bend a solver failure happened in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The gripper turns the end (prescribed motion).
    Loading,
    /// The end reactions are ramped to zero (load control).
    Release,
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Phase::Loading => "loading",
            Phase::Release => "release",
        })
    }
}

/// Errors of the FE plant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeError {
    /// A configuration field is invalid.
    #[error("invalid config field `{field}`: {reason}")]
    InvalidConfig {
        /// Name of the field (as in the config file and the CLI flag without dashes).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A bending input is not a finite number.
    #[error("invalid bending input u = {0} rad: must be finite")]
    InvalidInput(f64),
    /// Newton-Raphson failed even at the smallest allowed step.
    #[error(
        "no convergence in the {phase} phase at increment {increment} (step {step:.3e} of the \
         phase, reached {reached:.6} of it), iteration {iteration}: scaled residual {residual:.3e}"
    )]
    NoConvergence {
        /// Phase of the bend.
        phase: Phase,
        /// 1-based index of the increment that failed.
        increment: usize,
        /// Iterations done in the last attempt.
        iteration: usize,
        /// Scaled residual norm of the last iterate (NaN if it blew up).
        residual: f64,
        /// Size of the last attempted step, as a fraction of the phase.
        step: f64,
        /// Fraction of the phase that had converged.
        reached: f64,
    },
}
