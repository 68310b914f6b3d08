//! Springback models: one-step predictions `x[k+1] = F(x[k], u[k])` with their derivatives.

use std::borrow::Borrow;

use gp::{AnyGp, GaussianProcess, GpOptions, Hyper, Kernel, SparseGp, SparseOptions};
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
    /// `out[k] = F(x, u0 + k du)`: the predictions along a line of inputs (a controller's
    /// scan), where the model can share the work between the points.
    fn predict_line(&self, x: f64, u0: f64, du: f64, out: &mut [f64]) {
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.predict(x, u0 + k as f64 * du);
        }
    }
    /// Where the model's predictions come from data (a GP): the largest loaded angle
    /// `x_i + u_i` \[rad\] among the bends it was trained on or has observed. Past it the
    /// model extrapolates. `None` for a law that holds everywhere it is defined (Gardiner's
    /// equation).
    fn loaded_range(&self) -> Option<f64> {
        None
    }
    /// The webbing's own largest loaded angle so far \[rad\], where the model carries it
    /// ([`WithHistory`]): a bend that loads it no farther leaves no permanent set.
    fn history(&self) -> Option<f64> {
        None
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
    fn predict_line(&self, x: f64, u0: f64, du: f64, out: &mut [f64]) {
        (**self).predict_line(x, u0, du, out)
    }
    fn loaded_range(&self) -> Option<f64> {
        (**self).loaded_range()
    }
    fn history(&self) -> Option<f64> {
        (**self).history()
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

/// Which GP a model's residual is fitted with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GpKind {
    /// The exact GP (O(n^3) fit, O(n) mean, O(n^2) variance).
    #[default]
    Exact,
    /// The sparse VFE GP with inducing inputs (O(n m^2) fit, O(m) mean, O(m^2) variance).
    Sparse,
    /// Exact up to [`GpKind::AUTO_SPARSE_ABOVE`] training points, sparse above.
    Auto,
}

impl GpKind {
    /// Above this many training points `auto` fits the sparse GP.
    pub const AUTO_SPARSE_ABOVE: usize = 2000;

    /// The kind fitted for `n` training points (`auto` resolved).
    pub fn resolve(self, n: usize) -> GpKind {
        match self {
            GpKind::Auto if n > Self::AUTO_SPARSE_ABOVE => GpKind::Sparse,
            GpKind::Auto => GpKind::Exact,
            k => k,
        }
    }

    /// `exact`, `sparse` or `auto`.
    pub fn name(self) -> &'static str {
        match self {
            GpKind::Exact => "exact",
            GpKind::Sparse => "sparse",
            GpKind::Auto => "auto",
        }
    }
}

impl std::fmt::Display for GpKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for GpKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "exact" => Ok(GpKind::Exact),
            "sparse" => Ok(GpKind::Sparse),
            "auto" => Ok(GpKind::Auto),
            _ => Err(format!("'{s}' is not a GP kind (exact, sparse, auto)")),
        }
    }
}

/// How a residual GP is fitted: its kind and, for the sparse GP, the inducing inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GpFit {
    /// The kind.
    pub kind: GpKind,
    /// Inducing inputs of the sparse GP.
    pub inducing: usize,
}

impl Default for GpFit {
    /// The exact GP (the paper's); 128 inducing inputs when sparse.
    fn default() -> Self {
        Self {
            kind: GpKind::Exact,
            inducing: 128,
        }
    }
}

/// The GP-enhanced model: `x[k+1] = x[k] + g(u[k]) + m(x[k], u[k])`, where `m` is the posterior
/// mean of a GP trained on the Gardiner residuals `x[k+1] - (x[k] + g(u[k]))` with inputs
/// `[x[k], u[k]]`.
///
/// History-aware ([`GpEnhanced::train_history`], `history = true`): the GP has a third input,
/// the webbing's plastic history `h[k]`, its largest loaded angle so far (`max(0, max_{j<k}
/// (x[j] + u[j]))`): `x[k+1] = x[k] + g(u[k]) + m(x[k], u[k], h[k])`. The state `x` alone does
/// not say how far the strip was loaded before (a strip re-bent inside its last load is
/// elastic; one released from a reverse bend is not virgin); `h` does, for monotone and
/// reverse histories alike. [`WithHistory`] carries a webbing's `h` beside the model; the
/// model used bare takes the smallest history consistent with its state, `h = max(0, x)`.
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
    /// The residual GP (inputs `[x, u]` in rad, target in rad): of Gardiner, or of the base;
    /// exact or sparse.
    pub gp: AnyGp,
    /// The frozen lower-fidelity model whose prediction is this one's prior mean (`None`:
    /// Gardiner's equation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<Box<GpEnhanced>>,
    /// Whether the GP's inputs are `[x, u, h]` with the plastic history `h` (a model file
    /// without the field has inputs `[x, u]`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub history: bool,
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

    /// The history-aware model's kernel: constant x RBF with one length scale per input
    /// (`x`, `u`, `h`: automatic relevance determination, since `h` and `x` move together on
    /// monotone histories and apart after re-bends) + white noise, with the bounds of
    /// [`Self::default_kernel`] except the noise's floor, `1e-4` of the normalised target
    /// variance (a noise sd of 1 % of the residuals' spread). With three length scales the
    /// likelihood has interpolating optima (a short length scale in `x`, noise near 0) that
    /// generalise worse than the smooth ones; the floor keeps the fit off them.
    pub fn history_kernel() -> Kernel {
        Kernel::Sum(
            Box::new(Kernel::Product(
                Box::new(Kernel::Constant {
                    variance: Hyper::new(1.0, 1e-5, 1e5),
                }),
                Box::new(Kernel::Ard {
                    length_scales: vec![Hyper::new(1.0, 1e-5, 1e5); 3],
                }),
            )),
            Box::new(Kernel::White {
                noise: Hyper::new(1e-2, 1e-4, 1.0),
            }),
        )
    }

    /// Seeded restarts of the default fit.
    pub const DEFAULT_RESTARTS: usize = 10;

    /// Seed of the default fit (the project's seed, as the dataset's).
    pub const DEFAULT_SEED: u64 = crate::defaults::GP_SEED;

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
        Self::train_with(gardiner, samples, None, kernel, options)
    }

    /// The history-aware model: a GP on the Gardiner residuals of `samples` with inputs
    /// `[x, u, h]`, `loaded_max[i]` the history `h` of sample `i` \[rad\] (a dataset's
    /// `loaded_max_k_rad` column, or its sequences replayed from flat).
    pub fn train_history(
        gardiner: Gardiner,
        samples: &[Sample],
        loaded_max: &[f64],
        kernel: Kernel,
        options: &GpOptions,
    ) -> Result<Self, MpcError> {
        if loaded_max.len() != samples.len() {
            return Err(MpcError::Data(format!(
                "{} histories for {} samples",
                loaded_max.len(),
                samples.len()
            )));
        }
        Self::train_with(gardiner, samples, Some(loaded_max), kernel, options)
    }

    /// A GP on the Gardiner residuals of `samples`, with the histories `loaded_max` as a third
    /// input when given.
    fn train_with(
        gardiner: Gardiner,
        samples: &[Sample],
        loaded_max: Option<&[f64]>,
        kernel: Kernel,
        options: &GpOptions,
    ) -> Result<Self, MpcError> {
        Self::train_fit(
            gardiner,
            samples,
            loaded_max,
            kernel,
            options,
            GpFit::default(),
        )
    }

    /// [`Self::train`] (with `loaded_max`, [`Self::train_history`]) with the GP `fit` says:
    /// the exact GP, or the sparse one with `fit.inducing` inducing inputs and the restarts,
    /// seed, normalisation and optimiser settings of `options`; `auto` picks by the number
    /// of samples ([`GpKind::resolve`]).
    pub fn train_fit(
        gardiner: Gardiner,
        samples: &[Sample],
        loaded_max: Option<&[f64]>,
        kernel: Kernel,
        options: &GpOptions,
        fit: GpFit,
    ) -> Result<Self, MpcError> {
        if let Some(h) = loaded_max {
            if h.len() != samples.len() {
                return Err(MpcError::Data(format!(
                    "{} histories for {} samples",
                    h.len(),
                    samples.len()
                )));
            }
        }
        let prior = |x, u| gardiner.predict(x, u);
        let gp = fit_residuals(samples, loaded_max, prior, kernel, options, fit)?;
        Ok(Self {
            gardiner,
            gp,
            base: None,
            history: loaded_max.is_some(),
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
        Self::train_on_fit(base, samples, kernel, options, GpFit::default())
    }

    /// [`Self::train_on`] with the residual GP `fit` says (exact, sparse or auto); the base
    /// may hold either GP too.
    pub fn train_on_fit(
        base: GpEnhanced,
        samples: &[Sample],
        kernel: Kernel,
        options: &GpOptions,
        fit: GpFit,
    ) -> Result<Self, MpcError> {
        let gp = fit_residuals(
            samples,
            None,
            |x, u| base.predict(x, u),
            kernel,
            options,
            fit,
        )?;
        Ok(Self {
            gardiner: base.gardiner,
            gp,
            base: Some(Box::new(base)),
            history: false,
        })
    }

    /// The GP's input at `(x, u)` with history `h` (ignored without the history input), and
    /// its length.
    #[inline]
    fn input(&self, x: f64, u: f64, h: f64) -> ([f64; 3], usize) {
        if self.history {
            ([x, u, h], 3)
        } else {
            ([x, u, 0.0], 2)
        }
    }

    /// The history a bare model assumes at `x`: the smallest consistent one, `max(0, x)`.
    #[inline]
    pub fn default_history(x: f64) -> f64 {
        x.max(0.0)
    }

    /// `F(x, u; h)` \[rad\]: the prediction for a webbing with history `h` (the largest loaded
    /// angle so far; taken as at least `x`, since a released angle never exceeds the load that
    /// made it). NaN when the GP cannot predict.
    pub fn predict_at(&self, x: f64, u: f64, h: f64) -> f64 {
        let (z, d) = self.input(x, u, h.max(x));
        self.prior(x, u) + self.gp.predict_mean(&z[..d]).unwrap_or(f64::NAN)
    }

    /// `(F, dF/dx, dF/du)` at `(x, u; h)`; where `x > h`, the history is `x` and moves with it.
    pub fn predict_grad_at(&self, x: f64, u: f64, h: f64) -> (f64, f64, f64) {
        let (f, fx, fu) = match &self.base {
            Some(b) => b.predict_grad(x, u),
            None => self.gardiner.predict_grad(x, u),
        };
        let (z, d) = self.input(x, u, h.max(x));
        let mut g = [0.0; 3];
        match self.gp.predict_mean_grad(&z[..d], &mut g[..d]) {
            Ok(m) => {
                let gx = if d == 3 && x > h { g[0] + g[2] } else { g[0] };
                (f + m, fx + gx, fu + g[1])
            }
            Err(_) => (f64::NAN, f64::NAN, f64::NAN),
        }
    }

    /// `(F(x, u; h), variance)`: the mean and the predictive variance \[rad^2\] in one
    /// evaluation.
    pub fn predict_mean_var_at(&self, x: f64, u: f64, h: f64) -> (f64, Option<f64>) {
        let (m0, v0) = match &self.base {
            Some(b) => b.predict_mean_var(x, u),
            None => (self.gardiner.predict(x, u), Some(0.0)),
        };
        let (z, d) = self.input(x, u, h.max(x));
        match (self.gp.predict_mean_var(&z[..d]), v0) {
            (Ok((m, v)), Some(v0)) => (m0 + m, Some(v0 + v)),
            _ => (f64::NAN, None),
        }
    }

    /// `out[k] = F(x, u0 + k du; h)`: the GP's means along the line in one pass
    /// ([`gp::GaussianProcess::predict_mean_line`]), the prior point by point. NaN where the
    /// GP cannot predict.
    pub fn predict_line_at(&self, x: f64, u0: f64, du: f64, h: f64, out: &mut [f64]) {
        let (z, d) = self.input(x, u0, h.max(x));
        if self.gp.predict_mean_line(&z[..d], 1, du, out).is_err() {
            out.fill(f64::NAN);
            return;
        }
        match &self.base {
            Some(b) => {
                let mut p = vec![0.0; out.len()];
                b.predict_line(x, u0, du, &mut p);
                for (o, pk) in out.iter_mut().zip(p) {
                    *o += pk;
                }
            }
            None => {
                for (k, o) in out.iter_mut().enumerate() {
                    *o += self.gardiner.predict(x, u0 + k as f64 * du);
                }
            }
        }
    }

    /// The calibration factor of this model's predictive intervals at `level` (for example
    /// 0.95): [`gp::GaussianProcess::conformal_scale`] of the residual GP, each training bend
    /// predicted without the bends of its own group (`groups[i]`, e.g. the sequence of
    /// training sample `i`, so that each webbing is predicted as a new one would be). 1 when
    /// the Gaussian intervals are right; the committed data's GP needs about 1.3.
    pub fn calibration_scale(&self, level: f64, groups: &[usize]) -> Result<f64, MpcError> {
        Ok(self.gp.conformal_scale(level, groups)?)
    }

    /// The predictive interval of a *measured* released angle after the bend `(x, u; h)` at
    /// `level` \[rad\]: `F +- scale z_((1+level)/2) sqrt(var + s2n)`, with the latent
    /// variance ([`Self::variance_at`]) and the residual GP's white noise `s2n`; `scale` 1 for
    /// the Gaussian interval, [`Self::calibration_scale`] for the calibrated one. `None` when
    /// the GP cannot predict or `level` is not in (0, 1).
    pub fn interval_at(
        &self,
        x: f64,
        u: f64,
        h: f64,
        level: f64,
        scale: f64,
    ) -> Option<(f64, f64)> {
        if !(level > 0.0 && level < 1.0 && scale.is_finite() && scale > 0.0) {
            return None;
        }
        let (m, v) = self.predict_mean_var_at(x, u, h);
        let v = v? + self.gp.noise_variance();
        let half = scale * gp::normal_quantile(0.5 * (1.0 + level)) * v.sqrt();
        m.is_finite().then_some((m - half, m + half))
    }

    /// The predictive variance of `F(x, u; h)` \[rad^2\].
    pub fn variance_at(&self, x: f64, u: f64, h: f64) -> Option<f64> {
        let (z, d) = self.input(x, u, h.max(x));
        let own = self.gp.predict_mean_var(&z[..d]).ok().map(|p| p.1)?;
        match &self.base {
            Some(b) => b.variance(x, u).map(|v| v + own),
            None => Some(own),
        }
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
    /// normalisation kept). A history-aware model takes the bend's history as
    /// [`Self::default_history`]; [`Self::observe_at`] states it.
    pub fn observe(&mut self, s: Sample) -> Result<(), MpcError> {
        self.observe_at(s, Self::default_history(s.x))
    }

    /// [`Self::observe`] for a webbing whose history before the bend was `h` \[rad\].
    pub fn observe_at(&mut self, s: Sample, h: f64) -> Result<(), MpcError> {
        if !(s.x.is_finite() && s.u.is_finite() && s.x_next.is_finite() && h.is_finite()) {
            return Err(MpcError::Data(format!(
                "observed bend is not finite: {s:?}, history {h}"
            )));
        }
        let r = s.x_next - self.prior(s.x, s.u);
        let (z, d) = self.input(s.x, s.u, h.max(s.x));
        self.gp.add_observation(&z[..d], r)?;
        Ok(())
    }

    /// Refits the GP's hyperparameters by maximum likelihood on every bend it holds (the
    /// trained data and the observed bends), from the present ones, without restarts
    /// ([`gp::GaussianProcess::refit_hyperparameters`]).
    pub fn refit_hyperparameters(&mut self) -> Result<(), MpcError> {
        self.gp = self.gp.refit_hyperparameters()?;
        Ok(())
    }

    /// The largest loaded angle `x_i + u_i` \[rad\] of every bend the model holds: its GP's
    /// training data and observed bends, and its base model's.
    pub fn loaded_max_seen(&self) -> f64 {
        let own = self
            .gp
            .training_inputs()
            .chunks_exact(self.gp.dim())
            .map(|z| z[0] + z[1])
            .fold(f64::NEG_INFINITY, f64::max);
        match &self.base {
            Some(b) => own.max(b.loaded_max_seen()),
            None => own,
        }
    }

    /// The GP residual `m(x, u)` alone \[rad\] (a history-aware model's at
    /// [`Self::default_history`]).
    pub fn residual(&self, x: f64, u: f64) -> f64 {
        let (z, d) = self.input(x, u, Self::default_history(x));
        self.gp.predict_mean(&z[..d]).unwrap_or(f64::NAN)
    }
}

/// A GP on the residuals `x_next - prior(x, u)` of `samples`, inputs `[x, u]`, or `[x, u, h]`
/// with the histories `loaded_max` (each at least its sample's `x`), exact or sparse as `fit`
/// says.
fn fit_residuals(
    samples: &[Sample],
    loaded_max: Option<&[f64]>,
    prior: impl Fn(f64, f64) -> f64,
    kernel: Kernel,
    options: &GpOptions,
    fit: GpFit,
) -> Result<AnyGp, MpcError> {
    if samples.is_empty() {
        return Err(MpcError::Data("no samples".into()));
    }
    let dim = if loaded_max.is_some() { 3 } else { 2 };
    let mut x = Vec::with_capacity(dim * samples.len());
    let mut y = Vec::with_capacity(samples.len());
    for (i, s) in samples.iter().enumerate() {
        if !(s.x.is_finite() && s.u.is_finite() && s.x_next.is_finite()) {
            return Err(MpcError::Data(format!("sample {i} is not finite: {s:?}")));
        }
        x.extend([s.x, s.u]);
        if let Some(h) = loaded_max {
            if !h[i].is_finite() {
                return Err(MpcError::Data(format!(
                    "history of sample {i} is not finite: {}",
                    h[i]
                )));
            }
            x.push(h[i].max(s.x));
        }
        y.push(s.x_next - prior(s.x, s.u));
    }
    Ok(match fit.kind.resolve(samples.len()) {
        GpKind::Sparse => {
            let so = SparseOptions {
                inducing: fit.inducing,
                optimize: options.optimize,
                restarts: options.restarts,
                seed: options.seed,
                normalize_x: options.normalize_x,
                normalize_y: options.normalize_y,
                max_iter: options.max_iter,
                gtol: options.gtol,
                ftol: options.ftol,
                ..SparseOptions::default()
            };
            SparseGp::fit(kernel, &x, dim, &y, None, &so)?.into()
        }
        _ => GaussianProcess::fit(kernel, &x, dim, &y, options)?.into(),
    })
}

impl SpringbackModel for GpEnhanced {
    #[inline]
    fn predict(&self, x: f64, u: f64) -> f64 {
        self.predict_at(x, u, Self::default_history(x))
    }
    #[inline]
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64) {
        self.predict_grad_at(x, u, Self::default_history(x))
    }
    fn variance(&self, x: f64, u: f64) -> Option<f64> {
        self.variance_at(x, u, Self::default_history(x))
    }
    fn variance_bound(&self) -> Option<f64> {
        let own = self.gp.prior_variance();
        match &self.base {
            Some(b) => b.variance_bound().map(|v| v + own),
            None => Some(own),
        }
    }
    fn predict_mean_var(&self, x: f64, u: f64) -> (f64, Option<f64>) {
        self.predict_mean_var_at(x, u, Self::default_history(x))
    }
    fn predict_line(&self, x: f64, u0: f64, du: f64, out: &mut [f64]) {
        self.predict_line_at(x, u0, du, Self::default_history(x), out)
    }
    fn loaded_range(&self) -> Option<f64> {
        Some(self.loaded_max_seen())
    }
    fn name(&self) -> &str {
        if self.history {
            "gph"
        } else {
            "gp"
        }
    }
}

/// A model's memory of the webbing it predicts for, which a decision rule keeps up to date
/// after every bend ([`crate::Policy::observe`]): the plastic history `h` of
/// [`WithHistory`]; nothing for the models without one (Gardiner's law, a bare GP).
pub trait Memory {
    /// Records a bend by `u` from the released angle `x` \[rad\] (`h <- max(h, x + u)`).
    fn record_bend(&mut self, _x: f64, _u: f64) {}
    /// States the history of a webbing bent before: its largest loaded angle `h` \[rad\].
    fn set_loaded_max(&mut self, _loaded_max: f64) {}
}

impl Memory for Gardiner {}
impl Memory for GpEnhanced {}
impl<M: ?Sized> Memory for &M {}

impl<M: Borrow<GpEnhanced>> Memory for WithHistory<M> {
    fn record_bend(&mut self, x: f64, u: f64) {
        self.bend(x, u);
    }
    fn set_loaded_max(&mut self, loaded_max: f64) {
        self.loaded_max = loaded_max;
    }
}

/// A GP-enhanced model beside one webbing's plastic history `h` (its largest loaded angle so
/// far \[rad\], 0 for a flat virgin webbing): predicts `F(x, u; h)` for a history-aware model
/// and is the model itself for one without the history input. `bend` keeps `h` up to date.
#[derive(Debug, Clone)]
pub struct WithHistory<M> {
    /// The model (owned, or borrowed: anything that borrows as a [`GpEnhanced`]).
    pub model: M,
    /// The webbing's largest loaded angle so far \[rad\].
    pub loaded_max: f64,
}

impl<M: Borrow<GpEnhanced>> WithHistory<M> {
    /// The model for a flat, virgin webbing (`h = 0`).
    pub fn new(model: M) -> Self {
        Self {
            model,
            loaded_max: 0.0,
        }
    }

    /// Records a bend by `u` from the released angle `x`: `h <- max(h, x + u)`.
    pub fn bend(&mut self, x: f64, u: f64) {
        if (x + u).is_finite() {
            self.loaded_max = self.loaded_max.max(x + u);
        }
    }
}

impl<M: Borrow<GpEnhanced> + Send + Sync> SpringbackModel for WithHistory<M> {
    #[inline]
    fn predict(&self, x: f64, u: f64) -> f64 {
        self.model.borrow().predict_at(x, u, self.loaded_max)
    }
    #[inline]
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64) {
        self.model.borrow().predict_grad_at(x, u, self.loaded_max)
    }
    fn variance(&self, x: f64, u: f64) -> Option<f64> {
        self.model.borrow().variance_at(x, u, self.loaded_max)
    }
    fn variance_bound(&self) -> Option<f64> {
        self.model.borrow().variance_bound()
    }
    fn predict_mean_var(&self, x: f64, u: f64) -> (f64, Option<f64>) {
        self.model
            .borrow()
            .predict_mean_var_at(x, u, self.loaded_max)
    }
    fn loaded_range(&self) -> Option<f64> {
        self.model.borrow().loaded_range()
    }
    fn history(&self) -> Option<f64> {
        Some(self.loaded_max)
    }
    fn name(&self) -> &str {
        self.model.borrow().name()
    }
}
