//! The paper's experiment, stated once: the band, the sensor, the bend budget, the target and
//! the input bound of its Table 3 and closed loops, in the units the flags and files use
//! (degrees), and the seed of the GP fits. The problem ([`crate::MpcProblem::paper`]), the
//! stopping rules ([`crate::Stopping::paper`]), the evaluation, the plate planner, the cell
//! service and their help texts read them from here.

/// Half-width of the target band \[deg\]: a webbing is done within `target +- 0.65 deg`.
pub const TOLERANCE_DEG: f64 = 0.65;

/// Standard deviation of the angle sensor's Gaussian noise \[deg\].
pub const NOISE_DEG: f64 = 0.08;

/// Most bends per webbing.
pub const MAX_BENDS: usize = 5;

/// The paper's target angle \[deg\].
pub const TARGET_DEG: f64 = 20.0;

/// Largest bending input \[deg\] (the input bound `u_max`).
pub const U_MAX_DEG: f64 = 30.0;

/// Seed of the GP hyperparameter search's restarts.
pub const GP_SEED: u64 = 2024;
