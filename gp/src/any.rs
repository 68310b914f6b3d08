//! Either GP behind one interface: the exact GP ([`GaussianProcess`]) or the sparse one
//! ([`SparseGp`]), for the models that take either. Saved as the model itself (untagged), so an
//! exact model's file is the exact GP's file.

use serde::{Deserialize, Serialize};

use crate::error::GpError;
use crate::gpr::{GaussianProcess, Prediction};
use crate::kernel::Kernel;
use crate::sparse::SparseGp;

/// An exact or a sparse GP.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
#[allow(clippy::large_enum_variant)]
pub enum AnyGp {
    /// The exact GP.
    Exact(GaussianProcess),
    /// The sparse (VFE) GP.
    Sparse(SparseGp),
}

impl From<GaussianProcess> for AnyGp {
    fn from(g: GaussianProcess) -> Self {
        AnyGp::Exact(g)
    }
}

impl From<SparseGp> for AnyGp {
    fn from(g: SparseGp) -> Self {
        AnyGp::Sparse(g)
    }
}

macro_rules! both {
    ($self:expr, $g:ident => $e:expr) => {
        match $self {
            AnyGp::Exact($g) => $e,
            AnyGp::Sparse($g) => $e,
        }
    };
}

impl AnyGp {
    /// `exact` or `sparse`.
    pub fn kind(&self) -> &'static str {
        match self {
            AnyGp::Exact(_) => "exact",
            AnyGp::Sparse(_) => "sparse",
        }
    }

    /// The exact GP, if it is one.
    pub fn as_exact(&self) -> Option<&GaussianProcess> {
        match self {
            AnyGp::Exact(g) => Some(g),
            AnyGp::Sparse(_) => None,
        }
    }

    /// The sparse GP, if it is one.
    pub fn as_sparse(&self) -> Option<&SparseGp> {
        match self {
            AnyGp::Sparse(g) => Some(g),
            AnyGp::Exact(_) => None,
        }
    }

    /// The posterior mean at `x`.
    #[inline]
    pub fn predict_mean(&self, x: &[f64]) -> Result<f64, GpError> {
        both!(self, g => g.predict_mean(x))
    }

    /// The posterior mean and its input gradient.
    #[inline]
    pub fn predict_mean_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64, GpError> {
        both!(self, g => g.predict_mean_grad(x, grad))
    }

    /// The posterior mean and latent variance.
    #[inline]
    pub fn predict_mean_var(&self, x: &[f64]) -> Result<(f64, f64), GpError> {
        both!(self, g => g.predict_mean_var(x))
    }

    /// Mean, variance and their input gradients.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        both!(self, g => g.predict(x))
    }

    /// Posterior means along a line: `out[k]` at `x` with input `dim` moved by `k dt`
    /// ([`GaussianProcess::predict_mean_line`], [`SparseGp::predict_mean_line`]).
    pub fn predict_mean_line(
        &self,
        x: &[f64],
        dim: usize,
        dt: f64,
        out: &mut [f64],
    ) -> Result<(), GpError> {
        match self {
            AnyGp::Exact(g) => g.predict_mean_line(x, dim, dt, out),
            AnyGp::Sparse(g) => g.predict_mean_line(x, dim, dt, out),
        }
    }

    /// The latent function's prior variance.
    pub fn prior_variance(&self) -> f64 {
        both!(self, g => g.prior_variance())
    }

    /// The white-noise variance of an observation.
    pub fn noise_variance(&self) -> f64 {
        both!(self, g => g.noise_variance())
    }

    /// Learns one observation, hyperparameters kept.
    pub fn add_observation(&mut self, x: &[f64], y: f64) -> Result<(), GpError> {
        both!(self, g => g.add_observation(x, y))
    }

    /// The hyperparameters fitted again on every point held, from the present ones.
    pub fn refit_hyperparameters(&self) -> Result<Self, GpError> {
        Ok(both!(self, g => g.refit_hyperparameters()?.into()))
    }

    /// The model on the rows `keep` selects, settings kept.
    pub fn refit(&self, keep: impl Fn(usize) -> bool) -> Result<Self, GpError> {
        Ok(both!(self, g => g.refit(keep)?.into()))
    }

    /// The exact GP's leave-one-group-out calibration scale
    /// ([`GaussianProcess::conformal_scale`]); the sparse GP has none yet.
    pub fn conformal_scale(&self, level: f64, groups: &[usize]) -> Result<f64, GpError> {
        match self {
            AnyGp::Exact(g) => g.conformal_scale(level, groups),
            AnyGp::Sparse(_) => Err(GpError::Options(
                "the calibration scale is the exact GP's (leave-one-group-out in closed form)"
                    .into(),
            )),
        }
    }

    /// The exact GP's log marginal likelihood, or the sparse GP's bound at its fit (NaN
    /// after an online update).
    pub fn log_marginal_likelihood(&self) -> f64 {
        match self {
            AnyGp::Exact(g) => g.log_marginal_likelihood(),
            AnyGp::Sparse(g) => g.bound().unwrap_or(f64::NAN),
        }
    }

    /// The kernel.
    pub fn kernel(&self) -> &Kernel {
        both!(self, g => g.kernel())
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        both!(self, g => g.dim())
    }

    /// Training points held.
    pub fn len(&self) -> usize {
        both!(self, g => g.len())
    }

    /// Never true for a fitted model.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The raw training inputs, row-major.
    pub fn training_inputs(&self) -> &[f64] {
        both!(self, g => g.training_inputs())
    }
}
