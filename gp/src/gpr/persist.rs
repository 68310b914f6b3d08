//! Persistence: a fitted model as JSON (kernel, options, data, normalisation and jitter; the
//! factorisation is recomputed on load).

use serde::{Deserialize, Serialize};

use super::*;

/// The serialised form: kernel, options, raw data, the normalisation and the jitter; the
/// factorisation is recomputed on load (deterministically) rather than stored. The
/// normalisation is the one of the fit: a model grown by
/// [`GaussianProcess::add_observation`] keeps it, so a load must not recompute it from the
/// grown data. Files written before it was stored (no `normalisation`) get it recomputed, as
/// then.
#[derive(Serialize, Deserialize)]
pub(super) struct SavedGp {
    pub(super) kernel: Kernel,
    pub(super) options: GpOptions,
    pub(super) dim: usize,
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) jitter_used: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) normalisation: Option<Normalisation>,
}

/// Input and target normalisation: `(x_d - x_mean_d) / x_std_d`, `(y - y_mean) / y_std`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Normalisation {
    pub(crate) x_mean: Vec<f64>,
    pub(crate) x_std: Vec<f64>,
    pub(crate) y_mean: f64,
    pub(crate) y_std: f64,
}

impl Normalisation {
    /// Raw inputs (`n x dim`, row-major) in normalised units.
    pub(crate) fn inputs(&self, x: &[f64]) -> Vec<f64> {
        let dim = self.x_mean.len();
        x.iter()
            .enumerate()
            .map(|(i, v)| (v - self.x_mean[i % dim]) / self.x_std[i % dim])
            .collect()
    }

    /// Raw targets in normalised units.
    pub(crate) fn targets(&self, y: &[f64]) -> Vec<f64> {
        y.iter().map(|v| (v - self.y_mean) / self.y_std).collect()
    }

    /// Every entry finite, the scales positive, one per input.
    fn check(&self, dim: usize) -> Result<(), GpError> {
        let ok = self.x_mean.len() == dim
            && self.x_std.len() == dim
            && self.x_mean.iter().all(|v| v.is_finite())
            && self.x_std.iter().all(|v| v.is_finite() && *v > 0.0)
            && self.y_mean.is_finite()
            && self.y_std.is_finite()
            && self.y_std > 0.0;
        if ok {
            Ok(())
        } else {
            Err(GpError::Io(format!(
                "normalisation: {dim} finite means and positive scales expected, got {self:?}"
            )))
        }
    }
}

impl From<GaussianProcess> for SavedGp {
    fn from(g: GaussianProcess) -> Self {
        SavedGp {
            kernel: g.kernel,
            options: g.options,
            dim: g.dim,
            x: g.x_raw,
            y: g.y_raw,
            jitter_used: g.jitter_used,
            normalisation: Some(Normalisation {
                x_mean: g.x_mean,
                x_std: g.x_std,
                y_mean: g.y_mean,
                y_std: g.y_std,
            }),
        }
    }
}

impl TryFrom<SavedGp> for GaussianProcess {
    type Error = GpError;
    fn try_from(s: SavedGp) -> Result<Self, GpError> {
        let optimize = s.options.optimize;
        let mut opts = s.options;
        opts.optimize = false;
        opts.jitter = s.jitter_used;
        // The checks of a fit (shapes, finite data, the kernel) first.
        let fitted = GaussianProcess::fit(s.kernel, &s.x, s.dim, &s.y, &opts)?;
        let mut gp = match s.normalisation {
            Some(norm) if fitted.normalisation() != norm => {
                norm.check(s.dim)?;
                GaussianProcess::condition(
                    fitted.kernel.clone(),
                    fitted.options.clone(),
                    s.dim,
                    s.x,
                    s.y,
                    norm,
                    s.jitter_used,
                )?
            }
            _ => fitted,
        };
        gp.options.optimize = optimize;
        Ok(gp)
    }
}

impl GaussianProcess {
    /// The normalisation of the fit.
    pub(super) fn normalisation(&self) -> Normalisation {
        Normalisation {
            x_mean: self.x_mean.clone(),
            x_std: self.x_std.clone(),
            y_mean: self.y_mean,
            y_std: self.y_std,
        }
    }

    /// Saves the model (kernel, options, training data) as JSON.
    pub fn to_json(&self) -> Result<String, GpError> {
        serde_json::to_string_pretty(self).map_err(|e| GpError::Io(e.to_string()))
    }

    /// Loads a model saved by [`GaussianProcess::to_json`] (refactorises, does not re-optimise).
    pub fn from_json(s: &str) -> Result<Self, GpError> {
        serde_json::from_str(s).map_err(|e| GpError::Io(e.to_string()))
    }
}
