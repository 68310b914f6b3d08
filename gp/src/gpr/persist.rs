//! Persistence: a fitted model as JSON (kernel, options, data and jitter; the factorisation
//! is recomputed on load).

use serde::{Deserialize, Serialize};

use super::*;

/// The serialised form: kernel, options, raw data and the jitter; the factorisation is
/// recomputed on load (deterministically) rather than stored.
#[derive(Serialize, Deserialize)]
pub(super) struct SavedGp {
    pub(super) kernel: Kernel,
    pub(super) options: GpOptions,
    pub(super) dim: usize,
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) jitter_used: f64,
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
        }
    }
}

impl TryFrom<SavedGp> for GaussianProcess {
    type Error = GpError;
    fn try_from(s: SavedGp) -> Result<Self, GpError> {
        let mut opts = s.options;
        opts.optimize = false;
        opts.jitter = s.jitter_used;
        let mut gp = GaussianProcess::fit(s.kernel, &s.x, s.dim, &s.y, &opts)?;
        gp.options.optimize = true;
        Ok(gp)
    }
}

impl GaussianProcess {
    /// Saves the model (kernel, options, training data) as JSON.
    pub fn to_json(&self) -> Result<String, GpError> {
        serde_json::to_string_pretty(self).map_err(|e| GpError::Io(e.to_string()))
    }

    /// Loads a model saved by [`GaussianProcess::to_json`] (refactorises, does not re-optimise).
    pub fn from_json(s: &str) -> Result<Self, GpError> {
        serde_json::from_str(s).map_err(|e| GpError::Io(e.to_string()))
    }
}
