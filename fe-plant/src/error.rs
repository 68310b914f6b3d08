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
    /// A finished bend broke a physical invariant; the plant keeps its state from before the
    /// bend. Never a number: the result is discarded.
    #[error("physics check `{check}` failed after the {phase} phase: {detail}")]
    Invariant {
        /// Which check (`released-angle-range`, `finite-state`, `released-equilibrium`,
        /// `loaded-pose`; the solid plant adds `rigid-grip`).
        check: &'static str,
        /// Phase the check belongs to.
        phase: Phase,
        /// The values that broke it, in degrees where they are angles.
        detail: String,
    },
    /// The bend asks for more than the fiber section can represent: a loaded angle at which
    /// every fiber of a section is plastic, so the perfectly plastic tangent is singular and
    /// the answer would depend on the fiber count.
    #[error(
        "the loaded angle {loaded_deg:.3} deg is beyond what {fibers} fibers resolve for this \
         perfectly plastic webbing ({why}): use at least {needed} fibers, or a hardening \
         modulus > 0"
    )]
    BeyondResolution {
        /// The loaded angle asked for \[deg\].
        loaded_deg: f64,
        /// Why: where and at what the section yields through.
        why: String,
        /// Fibers in the section.
        fibers: usize,
        /// Fibers that would resolve the loaded angle.
        needed: usize,
    },
    /// Mesh verification (`solver.verify_mesh`) found the answer mesh-dependent: the released
    /// angle differs from a 2x refined run's by more than the stated fraction of the
    /// springback, or the refined run failed. The plant keeps its state from before the bend.
    #[error(
        "the released angle {x_deg:.4} deg depends on the mesh: {detail} (tolerance \
         {tolerance_deg:.4} deg); refine the mesh (--elements, --fibers) or relax \
         solver.verify_mesh"
    )]
    MeshSensitive {
        /// Released angle on the plant's mesh \[deg\].
        x_deg: f64,
        /// What the refined run gave.
        detail: String,
        /// Allowed difference \[deg\].
        tolerance_deg: f64,
    },
    /// A bending input is not a finite number.
    #[error("invalid bending input u = {0} rad: must be finite")]
    InvalidInput(f64),
    /// Newton-Raphson failed even at the smallest allowed step.
    #[error(
        "no convergence in the {phase} phase at increment {increment} (step {step:.3e} of the \
         phase, reached {reached:.6} of it), iteration {iteration}: scaled residual {residual:.3e} \
         (a smaller load step, solver.max_increment, or the displacement-based element may \
         converge)"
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
    /// The solid backend (CalculiX) could not be run, failed, or left results that cannot be
    /// read. The plant keeps its state from before the bend.
    #[error("solid backend: {detail}")]
    Solid {
        /// What happened, with the phase of the bend and the folder of the failed run.
        detail: String,
    },
}
