//! Springback models: one-step predictions `x[k+1] = F(x[k], u[k])` with their derivatives.

use gp::{GaussianProcess, GpOptions, Hyper, Kernel};
use serde::{Deserialize, Serialize};

use crate::MpcError;

/// A one-step springback model, what the controller needs: `x[k+1] = F(x[k], u[k])` \[rad\] and
/// its partial derivatives. Implementations are cheap, allocation-free and never panic; a
/// prediction that cannot be made is NaN (the solver treats it as infeasible).
pub trait SpringbackModel: Send + Sync {
    /// `F(x, u)`: the post-springback angle after bending by `u` from the released angle `x`.
    fn predict(&self, x: f64, u: f64) -> f64;
    /// `(F, dF/dx, dF/du)` at `(x, u)`.
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64);
    /// Predictive variance of `F(x, u)` [rad^2] where the model has one.
    fn variance(&self, _x: f64, _u: f64) -> Option<f64> {
        None
    }
    /// An upper bound of [`SpringbackModel::variance`] over all inputs, where the model has
    /// one (a GP's prior variance); lets a caller skip variance evaluations that cannot matter.
    fn variance_bound(&self) -> Option<f64> {
        None
    }
    /// `(F(x, u), variance)` in one evaluation where the model can share the work.
    fn predict_mean_var(&self, x: f64, u: f64) -> (f64, Option<f64>) {
        (self.predict(x, u), self.variance(x, u))
    }
    /// A short name for tables (`gardiner`, `gp`).
    fn name(&self) -> &str;
}

impl<M: SpringbackModel + ?Sized> SpringbackModel for &M {
    fn predict(&self, x: f64, u: f64) -> f64 {
        (**self).predict(x, u)
    }
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64) {
        (**self).predict_grad(x, u)
    }
    fn variance(&self, x: f64, u: f64) -> Option<f64> {
        (**self).variance(x, u)
    }
    fn predict_mean_var(&self, x: f64, u: f64) -> (f64, Option<f64>) {
        (**self).predict_mean_var(x, u)
    }
    fn variance_bound(&self) -> Option<f64> {
        (**self).variance_bound()
    }
    fn name(&self) -> &str {
        (**self).name()
    }
}

/// Gardiner's springback of a virgin strip (EPP, pure bending) at loaded angle `a` \[rad\]:
/// `g(a) = 4 c^3 / a^2 + a - 3 c` for `|a| >= 2c`, `0` for `|a| < 2c`, odd in `a`.
#[inline]
pub fn gardiner(a: f64, c: f64) -> f64 {
    let m = a.abs();
    if m < 2.0 * c {
        0.0
    } else {
        a.signum() * (4.0 * c * c * c / (m * m) + m - 3.0 * c)
    }
}

/// `g'(a) = 1 - 8 c^3 / |a|^3` for `|a| >= 2c`, `0` inside; even in `a`, continuous at `2c`
/// (both sides 0), so `g` is `C^1`.
#[inline]
pub fn gardiner_slope(a: f64, c: f64) -> f64 {
    let m = a.abs();
    if m < 2.0 * c {
        0.0
    } else {
        1.0 - 8.0 * c * c * c / (m * m * m)
    }
}

/// The Gardiner model of an incremental bend (the paper's physics baseline): every bend is a
/// bend of a virgin strip, `x[k+1] = x[k] + g(u[k])`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gardiner {
    /// Gardiner constant `c = S L / (E t)` \[rad\].
    pub c: f64,
}

impl Gardiner {
    /// The model with constant `c` \[rad\]; `c` must be finite and positive.
    pub fn new(c: f64) -> Result<Self, MpcError> {
        if !c.is_finite() {
            return Err(MpcError::NotFinite {
                field: "c",
                value: c,
            });
        }
        if c <= 0.0 {
            return Err(MpcError::Invalid {
                field: "c",
                reason: format!("must be positive, got {c}"),
            });
        }
        Ok(Self { c })
    }
}

impl SpringbackModel for Gardiner {
    #[inline]
    fn predict(&self, x: f64, u: f64) -> f64 {
        x + gardiner(u, self.c)
    }
    #[inline]
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64) {
        (x + gardiner(u, self.c), 1.0, gardiner_slope(u, self.c))
    }
    fn name(&self) -> &str {
        "gardiner"
    }
}

/// One training sample `(x[k], u[k], x[k+1])` \[rad\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Pre-bending angle.
    pub x: f64,
    /// Bending input.
    pub u: f64,
    /// Post-springback angle.
    pub x_next: f64,
}

/// The GP-enhanced model: `x[k+1] = x[k] + g(u[k]) + m(x[k], u[k])`, where `m` is the posterior
/// mean of a GP trained on the Gardiner residuals `x[k+1] - (x[k] + g(u[k]))` with inputs
/// `[x[k], u[k]]`.
///
/// Stacked (multi-fidelity, [`GpEnhanced::train_on`]): the prior mean is another, frozen
/// GP-enhanced model `F_0` trained on cheaper data (the beam plant), and the GP learns what the
/// expensive data (the solid plant) adds: `x[k+1] = F_0(x[k], u[k]) + d(x[k], u[k])`, with
/// variance `var F_0 + var d` (the two GPs independent: Kennedy and O'Hagan's autoregressive
/// model with the scale fixed at 1).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GpEnhanced {
    /// The physics part (of the base model, for a stacked one).
    pub gardiner: Gardiner,
    /// The residual GP (inputs `[x, u]` in rad, target in rad): of Gardiner, or of the base.
    pub gp: GaussianProcess,
    /// The frozen lower-fidelity model whose prediction is this one's prior mean (`None`:
    /// Gardiner's equation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<Box<GpEnhanced>>,
}

impl GpEnhanced {
    /// The paper's kernel: constant x isotropic RBF + white noise, with scikit-learn's default
    /// bounds (`1e-5..1e5`) on the signal variance and length scale, and noise in `1e-10..1`
    /// (normalised units).
    pub fn default_kernel() -> Kernel {
        Kernel::constant_rbf_white(
            Hyper::new(1.0, 1e-5, 1e5),
            Hyper::new(1.0, 1e-5, 1e5),
            Hyper::new(1e-2, 1e-10, 1.0),
        )
    }

    /// Seeded restarts of the default fit.
    pub const DEFAULT_RESTARTS: usize = 10;

    /// Seed of the default fit (the project's seed, as the dataset's).
    pub const DEFAULT_SEED: u64 = 2024;

    /// Default fit options: [`Self::DEFAULT_RESTARTS`] seeded restarts, inputs and targets
    /// normalised.
    pub fn default_options(seed: u64) -> GpOptions {
        GpOptions {
            restarts: Self::DEFAULT_RESTARTS,
            seed,
            normalize_x: true,
            normalize_y: true,
            ..GpOptions::default()
        }
    }

    /// Trains the residual GP on `samples` with the Gardiner model `gardiner`.
    pub fn train(
        gardiner: Gardiner,
        samples: &[Sample],
        kernel: Kernel,
        options: &GpOptions,
    ) -> Result<Self, MpcError> {
        let gp = fit_residuals(samples, |x, u| gardiner.predict(x, u), kernel, options)?;
        Ok(Self {
            gardiner,
            gp,
            base: None,
        })
    }

    /// The stacked model: a GP trained on the residuals `x_next - F_0(x, u)` of `samples`
    /// against the frozen `base` model `F_0` (multi-fidelity: `base` from many cheap bends,
    /// `samples` a few dozen expensive ones).
    pub fn train_on(
        base: GpEnhanced,
        samples: &[Sample],
        kernel: Kernel,
        options: &GpOptions,
    ) -> Result<Self, MpcError> {
        let gp = fit_residuals(samples, |x, u| base.predict(x, u), kernel, options)?;
        Ok(Self {
            gardiner: base.gardiner,
            gp,
            base: Some(Box::new(base)),
        })
    }

    /// The prior mean: the base model's prediction, or Gardiner's.
    #[inline]
    fn prior(&self, x: f64, u: f64) -> f64 {
        match &self.base {
            Some(b) => b.predict(x, u),
            None => self.gardiner.predict(x, u),
        }
    }

    /// Learns one measured bend: its residual against the prior mean (Gardiner's
    /// `x_next - (x + g(u))`, or the base model's) joins the GP's
    /// data by [`gp::GaussianProcess::add_observation`] (O(n^2); hyperparameters and
    /// normalisation kept).
    pub fn observe(&mut self, s: Sample) -> Result<(), MpcError> {
        if !(s.x.is_finite() && s.u.is_finite() && s.x_next.is_finite()) {
            return Err(MpcError::Data(format!(
                "observed bend is not finite: {s:?}"
            )));
        }
        let r = s.x_next - self.prior(s.x, s.u);
        self.gp.add_observation(&[s.x, s.u], r)?;
        Ok(())
    }

    /// The GP residual `m(x, u)` alone \[rad\].
    pub fn residual(&self, x: f64, u: f64) -> f64 {
        self.gp.predict_mean(&[x, u]).unwrap_or(f64::NAN)
    }
}

/// A GP on the residuals `x_next - prior(x, u)` of `samples`, inputs `[x, u]`.
fn fit_residuals(
    samples: &[Sample],
    prior: impl Fn(f64, f64) -> f64,
    kernel: Kernel,
    options: &GpOptions,
) -> Result<GaussianProcess, MpcError> {
    if samples.is_empty() {
        return Err(MpcError::Data("no samples".into()));
    }
    let mut x = Vec::with_capacity(2 * samples.len());
    let mut y = Vec::with_capacity(samples.len());
    for (i, s) in samples.iter().enumerate() {
        if !(s.x.is_finite() && s.u.is_finite() && s.x_next.is_finite()) {
            return Err(MpcError::Data(format!("sample {i} is not finite: {s:?}")));
        }
        x.extend([s.x, s.u]);
        y.push(s.x_next - prior(s.x, s.u));
    }
    Ok(GaussianProcess::fit(kernel, &x, 2, &y, options)?)
}

impl SpringbackModel for GpEnhanced {
    #[inline]
    fn predict(&self, x: f64, u: f64) -> f64 {
        self.prior(x, u) + self.residual(x, u)
    }
    #[inline]
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64) {
        let (f, fx, fu) = match &self.base {
            Some(b) => b.predict_grad(x, u),
            None => self.gardiner.predict_grad(x, u),
        };
        let mut g = [0.0; 2];
        match self.gp.predict_mean_grad(&[x, u], &mut g) {
            Ok(m) => (f + m, fx + g[0], fu + g[1]),
            Err(_) => (f64::NAN, f64::NAN, f64::NAN),
        }
    }
    fn variance(&self, x: f64, u: f64) -> Option<f64> {
        let own = self.gp.predict_mean_var(&[x, u]).ok().map(|p| p.1)?;
        match &self.base {
            Some(b) => b.variance(x, u).map(|v| v + own),
            None => Some(own),
        }
    }
    fn variance_bound(&self) -> Option<f64> {
        let own = self.gp.prior_variance();
        match &self.base {
            Some(b) => b.variance_bound().map(|v| v + own),
            None => Some(own),
        }
    }
    fn predict_mean_var(&self, x: f64, u: f64) -> (f64, Option<f64>) {
        let (m0, v0) = match &self.base {
            Some(b) => b.predict_mean_var(x, u),
            None => (self.gardiner.predict(x, u), Some(0.0)),
        };
        match (self.gp.predict_mean_var(&[x, u]), v0) {
            (Ok((m, v)), Some(v0)) => (m0 + m, Some(v0 + v)),
            _ => (f64::NAN, None),
        }
    }
    fn name(&self) -> &str {
        "gp"
    }
}
