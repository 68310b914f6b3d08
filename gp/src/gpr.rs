//! Exact GP regression: log marginal likelihood with its analytic gradient, maximum-likelihood
//! fitting with seeded restarts, prediction of mean, variance and their input gradients.
//!
//! With `K = k(X, X) + jitter I = L L^T` and `alpha = K^-1 y` (solved through `L`):
//!
//! ```text
//! log p(y | X, theta) = -1/2 y^T alpha - sum_i ln L_ii - n/2 ln(2 pi)
//! d/dtheta_j          =  1/2 tr((alpha alpha^T - K^-1) dK/dtheta_j)
//! mean(x*)  = k*^T alpha,          var(x*) = k(x*, x*) - v^T v,   v = L^-1 k*
//! dmean/dx* = sum_i alpha_i dk(x*, x_i)/dx*,   dvar/dx* = -2 sum_i (K^-1 k*)_i dk(x*, x_i)/dx*
//! ```
//! (Rasmussen & Williams, *Gaussian Processes for Machine Learning*, alg. 2.1 and eq. 5.9).
//! `K^-1` is formed from the factor only for the gradient's trace term. Inputs and targets can
//! be normalised to zero mean and unit variance; predictions are returned in original units.
//!
//! The kernel's own work (the Gram matrix, the gradient's contraction, cross-covariances) goes
//! through its [`Covariance`](crate::covariance) implementation.
//!
//! For the paper's kernel `s2 rbf(l) + n2 delta` (isotropic, or ARD with one length scale per
//! input) with free `s2` and `n2`, the maximum-likelihood search profiles the signal variance
//! out: at fixed `(l, lam = (n2 + jitter) / s2)` the best `s2` is `y^T (E + lam I)^-1 y / n`
//! (clamped into the bounds), so each start is a search over `(ln l, ln lam)` only, with the
//! same optimum as over all of them (the concentrated likelihood of kriging; derivation and
//! bounds in the `profile` submodule). Other kernels are searched over all their free
//! log-hyperparameters. Every local search begins with
//! L-BFGS-B's first iteration in the kernel's own log-hyperparameters
//! ([`crate::optim::cauchy_step`]), which decides the basin as scikit-learn's optimiser does.
//!
//! The model and its layouts are here; the jobs are submodules: `likelihood` (the evaluator
//! of `-log p` and its gradient), `fit` (the search, conditioning, online growth), `predict`,
//! `persist` (JSON) and `profile` (the concentrated likelihood).

use faer::Mat;
use serde::{Deserialize, Serialize};

use crate::covariance::{sq_diffs, sq_dists, Compiled, Covariance, Inputs, ScaledRbf};
use crate::error::GpError;
use crate::kernel::Kernel;
use crate::optim::{cauchy_step, minimize_box, Termination};
use crate::simd;

mod fit;
pub(crate) use fit::{check_data, check_line, check_point, normalisation, starts};
pub(crate) use persist::Normalisation;
mod likelihood;
mod persist;
mod predict;
pub use predict::normal_quantile;
mod profile;

#[cfg(test)]
use fit::search;
use likelihood::*;
use persist::SavedGp;
pub use predict::Prediction;

/// Fitting options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GpOptions {
    /// Optimise the hyperparameters by maximum likelihood (else keep the kernel's values).
    pub optimize: bool,
    /// Random restarts after the first start (drawn log-uniformly inside the bounds).
    pub restarts: usize,
    /// Seed of the restarts.
    pub seed: u64,
    /// Normalise inputs to zero mean and unit variance per dimension.
    pub normalize_x: bool,
    /// Normalise targets to zero mean and unit variance.
    pub normalize_y: bool,
    /// Jitter added to the Gram diagonal (scikit-learn's `alpha`).
    pub jitter: f64,
    /// Optimiser iteration limit per start.
    pub max_iter: usize,
    /// Stop when the largest projected-gradient component of `-log p` (log-hyperparameter
    /// space) is at most this (scipy L-BFGS-B's `pgtol`, as scikit-learn uses it).
    #[serde(default = "default_gtol")]
    pub gtol: f64,
    /// Stop when an iteration lowers `-log p` by at most `ftol * max(|f|, 1)` (scipy's
    /// `factr * eps` with scikit-learn's `factr = 1e7`).
    #[serde(default = "default_ftol")]
    pub ftol: f64,
    /// For `s2 rbf(l) + n2 delta` (isotropic or ARD) with free `s2` and `n2`, search the
    /// likelihood with the signal variance profiled out (the module docs): the same optimum,
    /// one variable fewer; for the isotropic kernel about half the evaluations. `false`
    /// searches all free log-hyperparameters, as scikit-learn does; other kernels always are.
    #[serde(default = "default_profile_variance")]
    pub profile_variance: bool,
}

fn default_profile_variance() -> bool {
    true
}

fn default_gtol() -> f64 {
    1e-5
}

fn default_ftol() -> f64 {
    1e7 * f64::EPSILON
}

impl Default for GpOptions {
    fn default() -> Self {
        Self {
            optimize: true,
            restarts: 10,
            seed: 0,
            normalize_x: false,
            normalize_y: true,
            jitter: 1e-10,
            max_iter: 200,
            gtol: default_gtol(),
            ftol: default_ftol(),
            profile_variance: default_profile_variance(),
        }
    }
}

/// A fitted Gaussian process.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "SavedGp", into = "SavedGp")]
pub struct GaussianProcess {
    kernel: Kernel,
    options: GpOptions,
    dim: usize,
    /// Raw training inputs, row-major `n x dim`, and targets.
    x_raw: Vec<f64>,
    y_raw: Vec<f64>,
    /// Normalisation.
    x_mean: Vec<f64>,
    x_std: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    /// Normalised inputs.
    x: Vec<f64>,
    alpha: Vec<f64>,
    jitter_used: f64,
    lml: f64,
    /// The kernel as the covariance interface evaluates it (recognised or as a tree).
    cov: Compiled,
    /// Column layout for the vectorised kernels: normalised inputs column by column
    /// (`dim x n_pad`) and `alpha`, both zero-padded to a multiple of `simd::PAD` (padded
    /// terms have `alpha = 0`).
    xt_pad: Vec<f64>,
    alpha_pad: Vec<f64>,
    /// The Cholesky factor `L` (`K + jitter I = L L^T`), its rows packed (row `i` holds
    /// `L[i, 0..=i]` from offset `i (i + 1) / 2`), so forward substitution is a sequence of
    /// contiguous dot products and an added observation appends one row. The only copy of
    /// the factor the model keeps.
    chol_rows: Vec<f64>,
    /// `1 / L_ii`.
    chol_inv_diag: Vec<f64>,
    /// The whitened targets `z = L^-1 y_n` (`alpha = L^-T z`): an added observation extends
    /// them by one entry instead of a forward solve.
    whitened: Vec<f64>,
    /// How the hyperparameter search of the fit went (`None` without one: fixed
    /// hyperparameters, a refit, a model loaded from JSON).
    fit_report: Option<FitReport>,
}

/// How one start of the maximum-likelihood search ended.
#[derive(Debug, Clone, PartialEq)]
pub struct StartReport {
    /// Where it started: the kernel's free log-hyperparameters.
    pub start: Vec<f64>,
    /// Where it ended.
    pub theta: Vec<f64>,
    /// The log marginal likelihood there (the final factorisation's: jitter on the diagonal);
    /// `-inf` where the Gram matrix was not positive definite.
    pub lml: f64,
    /// Why its local search stopped (`None`: it never left the first step, no positive
    /// definite point on its path).
    pub termination: Option<Termination>,
    /// Iterations of the local search.
    pub iterations: usize,
    /// Per free hyperparameter: the end point is on a bound of its box (within 1e-6 in log
    /// space), where the likelihood may want to go further than the bounds allow.
    pub at_bound: Vec<bool>,
}

/// The maximum-likelihood search of a fit: every start (the kernel's own first, then the
/// seeded restarts) and which one the fit kept.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FitReport {
    /// One entry per start, in start order.
    pub starts: Vec<StartReport>,
    /// Index of the start the fit kept (the highest likelihood, the first among equals).
    pub best: Option<usize>,
}

/// What a conditioned GP consists of, before its fast-path layouts are built.
struct Conditioned {
    kernel: Kernel,
    options: GpOptions,
    dim: usize,
    x_raw: Vec<f64>,
    y_raw: Vec<f64>,
    x_mean: Vec<f64>,
    x_std: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    x: Vec<f64>,
    alpha: Vec<f64>,
    chol: Mat<f64>,
    jitter_used: f64,
}

/// Value the optimiser sees when the Gram matrix is not positive definite: finite and worse
/// than any likelihood a data set of this size can have, so the line search backs away.
const BAD_NEG_LML: f64 = 1e300;

impl GaussianProcess {
    /// Builds the model and its fast-path layouts from a conditioned state.
    fn assemble(c: Conditioned, lml: f64) -> Self {
        let n = c.alpha.len();
        let dim = c.dim;
        let cov = Compiled::of(&c.kernel);
        let n_pad = n.div_ceil(simd::PAD) * simd::PAD;
        let mut xt_pad = vec![0.0; dim * n_pad];
        for i in 0..n {
            for d in 0..dim {
                xt_pad[d * n_pad + i] = c.x[i * dim + d];
            }
        }
        let mut alpha_pad = c.alpha.clone();
        alpha_pad.resize(n_pad, 0.0);
        let mut chol_rows = Vec::with_capacity(n * (n + 1) / 2);
        for i in 0..n {
            for j in 0..=i {
                chol_rows.push(c.chol[(i, j)]);
            }
        }
        let chol_inv_diag: Vec<f64> = (0..n).map(|i| 1.0 / c.chol[(i, i)]).collect();
        let mut whitened: Vec<f64> = c.y_raw.iter().map(|v| (v - c.y_mean) / c.y_std).collect();
        simd::forward_packed(simd::isa(), &chol_rows, &chol_inv_diag, &mut whitened);
        Self {
            cov,
            whitened,
            fit_report: None,
            xt_pad,
            alpha_pad,
            chol_rows,
            chol_inv_diag,
            kernel: c.kernel,
            options: c.options,
            dim,
            x_raw: c.x_raw,
            y_raw: c.y_raw,
            x_mean: c.x_mean,
            x_std: c.x_std,
            y_mean: c.y_mean,
            y_std: c.y_std,
            x: c.x,
            alpha: c.alpha,
            jitter_used: c.jitter_used,
            lml,
        }
    }

    /// `log p = -1/2 y^T alpha - sum_i ln L_ii - n/2 ln(2 pi)` of normalised targets, with the
    /// factor's packed rows.
    fn lml_of(yn: &[f64], alpha: &[f64], chol_rows: &[f64]) -> f64 {
        let n = yn.len();
        let fit: f64 = yn.iter().zip(alpha).map(|(y, a)| y * a).sum();
        let log_det: f64 = (0..n).map(|i| chol_rows[i * (i + 1) / 2 + i].ln()).sum();
        -0.5 * fit - log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    /// `k(X, x)` at a normalised point (length `n`).
    fn kernel_vector(&self, xn: &[f64]) -> Vec<f64> {
        let mut k = vec![0.0; self.alpha_pad.len()];
        self.cov.cross(&self.inputs(), xn, &mut k);
        k.truncate(self.len());
        k
    }

    fn normalised_targets(&self, y: &[f64]) -> Vec<f64> {
        y.iter().map(|v| (v - self.y_mean) / self.y_std).collect()
    }

    /// How the fit's maximum-likelihood search went: every start, its termination reason and
    /// the hyperparameters that ended on a bound (`None` when the fit did not search).
    pub fn fit_report(&self) -> Option<&FitReport> {
        self.fit_report.as_ref()
    }

    /// The fitted kernel.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    /// Log marginal likelihood of the (normalised) training targets at the fitted kernel.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }

    /// Jitter finally added to the Gram diagonal (the ladder may have raised it).
    pub fn jitter_used(&self) -> f64 {
        self.jitter_used
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The raw training inputs (as given, with every added observation), row-major
    /// `len() x dim()`.
    pub fn training_inputs(&self) -> &[f64] {
        &self.x_raw
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.alpha.len()
    }

    /// True if there are no training points (never, for a fitted GP).
    pub fn is_empty(&self) -> bool {
        self.alpha.is_empty()
    }

    fn normalise(&self, x: &[f64], out: &mut [f64]) {
        for d in 0..self.dim {
            out[d] = (x[d] - self.x_mean[d]) / self.x_std[d];
        }
    }

    fn check_point(&self, x: &[f64]) -> Result<(), GpError> {
        fit::check_point(x, self.dim)
    }

    /// The normalised training inputs in both layouts.
    fn inputs(&self) -> Inputs<'_> {
        Inputs {
            rows: &self.x,
            dim: self.dim,
            cols: simd::Columns {
                cols: &self.xt_pad,
                n_pad: self.alpha_pad.len(),
                dim: self.dim,
            },
        }
    }
}
