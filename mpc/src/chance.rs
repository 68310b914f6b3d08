//! A chance-constrained, bend-count controller (`gp-chance`): it uses the model's predictive
//! variance, never aims where the webbing would overbend with more than a stated probability,
//! and chooses each bend to land in the band now rather than trading error against `R u^2`.
//!
//! The next angle is taken as Gaussian, `x[k+1] ~ N(mu(u), sigma(u)^2)` with
//! `mu(u) = F(x, u)` (the model's mean) and
//!
//! ```text
//! sigma(u)^2 = var_model(x, u) + sigma_meas^2 + (beta * s(u))^2,   s(u) = |x + u - mu(u)|,
//! ```
//!
//! the model's posterior variance (zero for Gardiner), the measurement noise of the angle the
//! prediction starts from, and a batch-to-batch term: a plate of another batch springs back by
//! a different fraction of the predicted springback `s(u)` (springback scales with
//! `c = S L / (E t)`, so a 10 % softer or thinner plate moves it by about 10 %). A controller
//! that calibrates itself (the online ones, [`Calibration`]) multiplies the model's two terms
//! by `kappa^2 >= 1`, learned from how far its predictions of the bends it measured missed:
//! `sigma(u)^2 = kappa^2 (var_model + (beta s)^2) + sigma_meas^2`.
//!
//! The decision, with `x_hi = x_ref + tol`, `x_lo = x_ref - tol` and `z = Phi^-1(1 - eps)`:
//!
//! 1. **Chance constraint**: `P(x[k+1] > x_hi) <= eps`, i.e. `mu(u) + z sigma(u) <= x_hi`.
//! 2. **Reach**: among feasible `u`, maximise `P(x_lo <= x[k+1] <= x_hi) =
//!    Phi((x_hi - mu)/sigma) - Phi((x_lo - mu)/sigma)`; take it if that probability is at least
//!    `p_reach`.
//! 3. **Approach**: otherwise the band cannot be reached now with that confidence; with a
//!    released angle that grows with the input, the bend that leaves the fewest bends to go is
//!    the largest feasible one, so take it: the next bend starts closer, from a state whose
//!    prediction is sharper.
//! 4. **Stop**: if the chosen bend's predicted change `mu(u) - x` is below `min_effect` (a bend
//!    below the re-yield threshold changes nothing), return `u = 0` with the reason, rather
//!    than spend bends that do nothing.
//!
//! 5. **Reach**: the input interval ends where the bend would load the webbing more than
//!    `extrapolation` (3 deg) past the largest loaded angle among the bends the model was
//!    trained on or has observed ([`SpringbackModel::loaded_range`]: a GP has one, Gardiner's
//!    law does not). Beyond its data a GP's mean returns to Gardiner's equation, which
//!    overestimates the pivot gripper's springback at large angles, while its variance stays
//!    at most its prior one: a confident, biased prediction. Within the reach the controller
//!    may stop short of a far target (it stops once the reach ends below the webbing's own
//!    largest loaded angle, where no bend leaves a permanent set); an online model's reach
//!    grows with each bend it observes.
//!
//! The solve is global on the input interval: a scan of `scan` points, then Brent's minimiser
//! refines the band probability between the best feasible scan point's neighbours, with the
//! feasibility boundary located by Brent's zero finder and taken from the feasible side.
//! With a model whose variance is bounded (a GP's prior variance), the scan is a branch and
//! bound: every point is first bounded by its mean alone (the sd lies between the one without
//! model variance and the one with the bound, and the band probability is bounded over
//! that interval), and the variance is evaluated best bound first until no remaining bound can
//! beat the best feasible point found, which is the point a scan of every variance finds. The
//! refinement then settles a maximum at the feasibility boundary with one point inside it,
//! and an interior maximum by searching on the exact mean with the variance interpolated
//! through the bracket's three exact points, evaluating only the maximiser exactly. The result
//! is tested against brute force on a dense grid of exact evaluations, against the scan of
//! every variance, and the constraint against Monte Carlo sampling.

use serde::{Deserialize, Serialize};

use crate::brent::{fmin, zeroin};
use crate::model::SpringbackModel;
use crate::problem::MpcProblem;
use crate::MpcError;

/// Standard normal CDF `Phi(z) = erfc(-z / sqrt 2) / 2`.
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}

/// Standard normal quantile `Phi^-1(p)` for `0 < p < 1`: Acklam's rational approximation
/// (relative error 1.15e-9) refined by one Halley step on `Phi`, accurate to about 1e-15.
pub fn normal_quantile(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return if p == 0.0 {
            f64::NEG_INFINITY
        } else if p == 1.0 {
            f64::INFINITY
        } else {
            f64::NAN
        };
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let lo = 0.02425;
    let x = if p < lo {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - lo {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // Halley step: e = Phi(x) - p, u = e sqrt(2 pi) exp(x^2 / 2).
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (0.5 * x * x).exp();
    x - u / (1.0 + 0.5 * x * u)
}

/// Settings of the chance-constrained controller; in files, a missing field takes its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChanceSettings {
    /// Largest accepted probability of passing `x_ref + tol` with one bend.
    pub epsilon: f64,
    /// Standard deviation of the angle measurement \[rad\].
    pub noise_sd: f64,
    /// Batch-to-batch spread of the springback, relative to the predicted springback.
    pub batch_rel_sd: f64,
    /// Band probability at which the controller aims into the band now; below it, it
    /// approaches with the largest feasible bend.
    pub p_reach: f64,
    /// Smallest predicted change of a bend worth making \[rad\].
    pub min_effect: f64,
    /// Scan points over the input interval.
    pub scan: usize,
    /// How far past the largest loaded angle its model has seen ([`SpringbackModel::loaded_range`])
    /// a bend may load the webbing \[rad\] (infinite: no limit). A GP's mean falls back to
    /// Gardiner's equation away from its data while its variance stays at most its prior one,
    /// so far past the data its predictive distribution is confident and biased: the limit
    /// keeps each bend within a known reach of what was measured, and an online model's reach
    /// grows with every bend it observes.
    #[serde(default = "default_extrapolation")]
    pub extrapolation: f64,
    /// The stopping test's risk ([`crate::confirm`]): the largest accepted probability that a
    /// webbing declared in the band is not.
    pub delta: f64,
    /// The stopping test's most measurements of one unmoved webbing (the first included).
    pub max_measurements: usize,
}

fn default_extrapolation() -> f64 {
    3f64.to_radians()
}

impl Default for ChanceSettings {
    /// `eps = 1 %`, the paper's sensor (0.08 deg), a 10 % batch spread of the springback,
    /// `p_reach = 0.5`, `min_effect = 0.05 deg`, 48 scan points, 3 deg of extrapolation;
    /// the stopping test's `delta = 1 %` and at most 4 measurements per state.
    fn default() -> Self {
        Self {
            epsilon: 0.01,
            noise_sd: crate::defaults::NOISE_DEG.to_radians(),
            batch_rel_sd: 0.10,
            p_reach: 0.5,
            min_effect: 0.05f64.to_radians(),
            scan: 48,
            extrapolation: default_extrapolation(),
            delta: crate::confirm::Confirm::default().delta,
            max_measurements: crate::confirm::Confirm::default().max_measurements,
        }
    }
}

impl ChanceSettings {
    /// The stopping test these settings give the session: `delta`, `max_measurements` and
    /// the sensor sd `noise_sd`.
    pub fn confirm(&self) -> crate::confirm::Confirm {
        crate::confirm::Confirm {
            delta: self.delta,
            noise_sd: self.noise_sd,
            max_measurements: self.max_measurements,
            use_prediction: false,
        }
    }

    /// Checks every field; the message names it.
    pub fn validate(&self) -> Result<(), MpcError> {
        let unit = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(MpcError::Invalid {
                    field,
                    reason: format!("must be in (0, 1), got {v}"),
                })
            }
        };
        unit("epsilon", self.epsilon)?;
        unit("p_reach", self.p_reach)?;
        for (field, v) in [
            ("noise_sd", self.noise_sd),
            ("batch_rel_sd", self.batch_rel_sd),
            ("min_effect", self.min_effect),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(MpcError::Invalid {
                    field,
                    reason: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        if self.extrapolation.is_nan() || self.extrapolation <= 0.0 {
            return Err(MpcError::Invalid {
                field: "extrapolation",
                reason: format!(
                    "must be > 0 (infinite: no limit), got {}",
                    self.extrapolation
                ),
            });
        }
        self.confirm().validate()?;
        if !(4..=100_000).contains(&self.scan) {
            return Err(MpcError::Invalid {
                field: "scan",
                reason: format!("must be in 4..=100000, got {}", self.scan),
            });
        }
        Ok(())
    }
}

/// Why the controller chose its bend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChanceMode {
    /// The measured angle is already in the band.
    Done,
    /// Aimed into the band (its probability is at least `p_reach`).
    Reach,
    /// Approached with the largest bend the chance constraint allows.
    Approach,
    /// No feasible bend has an effect: the controller stops short rather than risk an
    /// overbend or bend without effect.
    Stop,
}

/// One decision of the chance-constrained controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChanceDecision {
    /// The bend to apply now \[rad\] (0 when done or stopping).
    pub u: f64,
    /// Predicted mean of the next angle \[rad\].
    pub predicted: f64,
    /// Predicted standard deviation of the next angle \[rad\].
    pub sd: f64,
    /// Predicted probability of passing `x_ref + tol`.
    pub p_overbend: f64,
    /// Predicted probability of landing in the band.
    pub p_in_band: f64,
    /// Why.
    pub mode: ChanceMode,
    /// Model evaluations (mean and variance) the solve took.
    pub evaluations: usize,
}

/// The predictive distribution at one input.
#[derive(Debug, Clone, Copy)]
struct Point {
    u: f64,
    mu: f64,
    sd: f64,
    /// `mu + z sd - x_hi`: feasible when <= 0.
    g: f64,
    p_band: f64,
    /// The model variance in `sd` (NaN for a point bounded by its mean alone).
    var: f64,
}

/// A scan point bounded by its mean alone ([`ChanceController::screen`]).
#[derive(Debug, Clone, Copy)]
struct Screened {
    /// The point with the conservative sd.
    point: Point,
    /// Infeasible whatever the model variance.
    settled: bool,
    /// The largest band probability any sd the variance bound allows gives.
    ub: f64,
}

/// `P(lo <= X <= hi)` for `X ~ N(mu, sd^2)` (a point mass at `sd = 0`).
fn band_probability(mu: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    if sd > 0.0 {
        normal_cdf((hi - mu) / sd) - normal_cdf((lo - mu) / sd)
    } else if (lo..=hi).contains(&mu) {
        1.0
    } else {
        0.0
    }
}

/// The largest band probability over `sd` in `[s1, s2]`: inside the band it falls with `sd`
/// (at `s1`); outside, at distances `a < b` from the band's edges, `Phi(b/s) - Phi(a/s)` rises
/// then falls, with its maximum at `s* = sqrt((b^2 - a^2) / (2 ln(b/a)))`, clamped to the
/// interval.
fn band_max(mu: f64, s1: f64, s2: f64, lo: f64, hi: f64) -> f64 {
    let (a, b) = if mu < lo {
        (lo - mu, hi - mu)
    } else if mu > hi {
        (mu - hi, mu - lo)
    } else {
        return band_probability(mu, s1, lo, hi);
    };
    let s_star = ((b * b - a * a) / (2.0 * (b / a).ln())).sqrt();
    let s = if s_star.is_finite() {
        s_star.clamp(s1, s2)
    } else {
        s2
    };
    // A hair above the value, so that rounding never prunes the best point.
    band_probability(mu, s, lo, hi) * (1.0 + 1e-12) + 1e-15
}

/// What the controller believes of its batch's springback scale `lambda`: the plate's
/// springback is `lambda` times the model's, `x[k+1] = x + u - lambda s(u)` with
/// `s(u) = x + u - mu(u)`, and `lambda ~ N(mean, sd^2)`. The prior is `N(1, beta^2)` with `beta`
/// the settings' `batch_rel_sd`, so the predictive distribution
///
/// ```text
/// mu'(u) = mu(u) + (1 - mean) s(u),   var'(u) = mean^2 var_model(u) + (sd s(u))^2
/// ```
///
/// is, before any bend, the one of the module's equation (the batch term `(beta s)^2`), bit for
/// bit. Measured bends make it the conjugate posterior ([`BatchScale::update`]): the scale a
/// batch shows on one webbing carries to the next and to other angles (a scale on the
/// springback is, to first order, a scale on Gardiner's `c = S L / (E t)`).
///
/// One scale is a model, and it can be wrong: a GP extrapolating past its data misses the
/// springback of a second bend by a different factor than that of the first. Bends that
/// disagree with any single scale more than their noise allows would still sharpen the
/// posterior of the mean scale, while the next bend's own scale is as uncertain as that
/// disagreement. So each bend's scale is taken as the batch's plus a scatter `tau`
/// (a random effect), estimated from the bends as in DerSimonian and Laird's meta-analysis,
/// `tau^2 = max(0, (chi^2 - (n - 1)) / sum (s^2 / v))` with `chi^2` the bends' about the
/// posterior mean, and the scale's spread for a prediction is `sd = sqrt(sd_post^2 + tau^2)`.
/// Bends that agree with one scale give `tau = 0` and the exact posterior.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BatchScale {
    /// Posterior mean of `lambda`.
    pub mean: f64,
    /// Standard deviation of the next bend's scale: the posterior's, with the bends' scatter.
    pub sd: f64,
    /// Bends learned.
    pub bends: usize,
    /// The prior's mean and standard deviation.
    prior: (f64, f64),
    /// `sum s^2 / v`, `sum s s_obs / v`, `sum s_obs^2 / v` over the bends learned.
    sums: [f64; 3],
}

impl BatchScale {
    /// `N(1, rel_sd^2)`: what is known of a batch before its first bend.
    pub fn prior(rel_sd: f64) -> Self {
        Self {
            mean: 1.0,
            sd: rel_sd,
            bends: 0,
            prior: (1.0, rel_sd),
            sums: [0.0; 3],
        }
    }

    /// The posterior after one more bend whose model springback is `s` and measured
    /// springback `s_obs = lambda s + e`, `e ~ N(0, noise_var)` (Bayes with a Gaussian prior
    /// on a linear coefficient, over every bend learned), and the bends' scatter:
    ///
    /// ```text
    /// P = 1 / sd0^2 + sum s^2 / v,   mean = (mean0 / sd0^2 + sum s s_obs / v) / P,
    /// chi^2 = sum (s_obs - mean s)^2 / v,   tau^2 = max(0, (chi^2 - (n - 1)) / sum s^2 / v),
    /// sd = sqrt(1 / P + tau^2)
    /// ```
    ///
    /// A prior without spread (`sd0 = 0`), a bend without springback (`s = 0`) or an input that
    /// is not finite and positive (`noise_var`) leaves the belief as it is (the bend is not
    /// counted).
    pub fn update(self, s: f64, s_obs: f64, noise_var: f64) -> Self {
        let (m0, sd0) = self.prior;
        let informative = sd0 > 0.0
            && s != 0.0
            && s.is_finite()
            && s_obs.is_finite()
            && noise_var > 0.0
            && noise_var.is_finite();
        if !informative {
            return self;
        }
        let sums = [
            self.sums[0] + s * s / noise_var,
            self.sums[1] + s * s_obs / noise_var,
            self.sums[2] + s_obs * s_obs / noise_var,
        ];
        let prior_prec = 1.0 / (sd0 * sd0);
        let prec = prior_prec + sums[0];
        let mean = (m0 * prior_prec + sums[1]) / prec;
        let bends = self.bends + 1;
        let chi2 = (sums[2] - 2.0 * mean * sums[1] + mean * mean * sums[0]).max(0.0);
        let tau2 = ((chi2 - (bends - 1) as f64) / sums[0]).max(0.0);
        Self {
            mean,
            sd: (1.0 / prec + tau2).sqrt(),
            bends,
            prior: self.prior,
            sums,
        }
    }

    /// The posterior's standard deviation of the batch's scale, without the bends' scatter.
    pub fn posterior_sd(&self) -> f64 {
        let (_, sd0) = self.prior;
        if self.bends == 0 {
            return sd0;
        }
        (1.0 / (1.0 / (sd0 * sd0) + self.sums[0])).sqrt()
    }

    /// `(mu', var', sd s)` for the loaded angle `loaded = x + u`, the model's mean `mu` and
    /// variance `var`: the predictive mean and model variance under the scale, and the batch
    /// term's standard deviation.
    fn apply(&self, loaded: f64, mu: f64, var: f64) -> (f64, f64, f64) {
        let s = loaded - mu;
        let b = self.sd * s.abs();
        if self.mean == 1.0 {
            (mu, var, b)
        } else {
            (mu + (1.0 - self.mean) * s, self.mean * self.mean * var, b)
        }
    }
}

/// Points of [`Calibration`]'s grid over `ln kappa^2`.
const CALIBRATION_GRID: usize = 91;
/// The grid's range of `ln kappa^2`: `kappa^2` from `e^-3` (0.05) to `e^6` (403).
const CALIBRATION_RANGE: (f64, f64) = (-3.0, 6.0);

/// What the controller has learned of its own predictive spread: how far the model's
/// stated uncertainty is to be trusted. The controller's prediction of each measured bend has
/// an innovation `e = x_meas[k+1] - mu(x_meas[k], u)` which, if the model is right, is
/// `N(0, V + 2 sigma_meas^2)` with `V` the model's part of the predictive variance (its
/// posterior variance and the batch term) and one measurement noise on each side. A model
/// that is confident and wrong (a GP beyond its data, a plate unlike the training plate in a
/// way one springback scale cannot express) shows innovations larger than that.
///
/// Only the upper side is an overbend: the constraint bounds `P(x[k+1] > x_hi)`, and a bend
/// that lands short of its prediction (a re-bend that stays elastic where the model expected a
/// permanent set) costs a bend, never the plate. So the calibration learns the spread above
/// the prediction alone: the innovation is taken as split normal (two half normals joined at
/// 0, Johnson, Kotz & Balakrishnan), `s_lo = sqrt(V + N)` below and
/// `s_hi = sqrt(kappa^2 V + N)` above, `N = 2 sigma_meas^2`, density
/// `2 / (sqrt(2 pi) (s_lo + s_hi)) exp(-e^2 / (2 s^2))`, with a log-normal prior on the upper
/// scale, `ln kappa^2 ~ N(0, prior_sd^2)` (median 1: the model's stated spread). A bend that
/// lands short counts only as a draw below the prediction (through the normalisation), however
/// far short. The posterior of `ln kappa^2` is kept exactly on a grid (`CALIBRATION_GRID`
/// points over `[-3, 6]`; Bayes' rule over every innovation seen):
///
/// ```text
/// log p(ln k2 | e_1..n) = -(ln k2)^2 / (2 prior_sd^2)
///                         - sum_i [ ln(s_lo,i + s_hi,i(k2)) + [e_i > 0] e_i^2 / (2 s_hi,i(k2)^2) ] + const,
/// scale = max(1, exp(E[ln k2 | e_1..n]))
/// ```
///
/// The controller multiplies the model's part of the variance by `scale` (the posterior's
/// geometric mean of `kappa^2`, so exactly 1 before any bend), and never by less than 1: the
/// calibration only widens what the model states, it never makes the controller bolder than
/// its model. It is learned from every bend of a batch and carried from webbing to webbing
/// with the online model, and it resets with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Unnormalised log posterior of `ln kappa^2` at the grid's points.
    log_post: Vec<f64>,
    /// Innovations learned.
    pub bends: usize,
    /// The present variance scale (at least 1).
    scale: f64,
}

/// The prior width of [`Calibration`], `sd(ln kappa^2)`: a variance off by a factor `e` is
/// a one-sigma surprise.
pub const CALIBRATION_PRIOR_SD: f64 = 1.0;

impl Default for Calibration {
    /// [`Calibration::prior`] with [`CALIBRATION_PRIOR_SD`].
    fn default() -> Self {
        Self::from_prior(CALIBRATION_PRIOR_SD)
    }
}

impl Calibration {
    /// The prior `ln kappa^2 ~ N(0, prior_sd^2)`: no evidence yet, scale 1. `prior_sd` must be
    /// finite and positive.
    pub fn prior(prior_sd: f64) -> Result<Self, MpcError> {
        if !(prior_sd.is_finite() && prior_sd > 0.0) {
            return Err(MpcError::Invalid {
                field: "calibration prior_sd",
                reason: format!("must be finite and > 0, got {prior_sd}"),
            });
        }
        Ok(Self::from_prior(prior_sd))
    }

    fn from_prior(prior_sd: f64) -> Self {
        let log_post = (0..CALIBRATION_GRID)
            .map(|j| {
                let l = Self::grid(j);
                -0.5 * (l / prior_sd).powi(2)
            })
            .collect();
        Self {
            log_post,
            bends: 0,
            scale: 1.0,
        }
    }

    /// `ln kappa^2` at grid point `j`.
    fn grid(j: usize) -> f64 {
        let (lo, hi) = CALIBRATION_RANGE;
        lo + (hi - lo) * j as f64 / (CALIBRATION_GRID - 1) as f64
    }

    /// Learns one innovation `e` \[rad\] whose model variance was `model_var` and whose
    /// measurement variance (both measurements) is `noise_var` \[rad^2\]. An input that is not
    /// finite, or a prediction without any stated variance, leaves the belief as it is.
    pub fn update(&mut self, e: f64, model_var: f64, noise_var: f64) {
        let usable = e.is_finite()
            && model_var.is_finite()
            && noise_var.is_finite()
            && model_var >= 0.0
            && noise_var >= 0.0
            && model_var + noise_var > 0.0;
        if !usable {
            return;
        }
        let s_lo = (model_var + noise_var).sqrt();
        for (j, lp) in self.log_post.iter_mut().enumerate() {
            let v_hi = Self::grid(j).exp() * model_var + noise_var;
            *lp -= (s_lo + v_hi.sqrt()).ln();
            if e > 0.0 {
                *lp -= 0.5 * e * e / v_hi;
            }
        }
        self.bends += 1;
        self.scale = self.log_scale_moments().0.exp().max(1.0);
    }

    /// The factor on the model's part of the predictive variance: `max(1, exp(E[ln k2]))`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The posterior mean and standard deviation of `ln kappa^2`.
    pub fn log_scale_moments(&self) -> (f64, f64) {
        let peak = self
            .log_post
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let (mut w, mut m1, mut m2) = (0.0, 0.0, 0.0);
        for (j, lp) in self.log_post.iter().enumerate() {
            let (f, l) = ((lp - peak).exp(), Self::grid(j));
            w += f;
            m1 += f * l;
            m2 += f * l * l;
        }
        let m = m1 / w;
        (m, (m2 / w - m * m).max(0.0).sqrt())
    }
}

/// The chance-constrained, bend-count controller over any [`SpringbackModel`]; the problem's
/// `x_ref` and input bounds are used (its weights and horizons are not), with the band
/// `x_ref +- tolerance` that the chance constraint keeps out of (above) and the objective aims
/// into.
#[derive(Debug, Clone)]
pub struct ChanceController<M> {
    model: M,
    problem: MpcProblem,
    tolerance: f64,
    settings: ChanceSettings,
    z: f64,
    batch: BatchScale,
    learns_batch: bool,
    calibration: Option<Calibration>,
}

impl<M: SpringbackModel> ChanceController<M> {
    /// A controller for the band `problem.x_ref +- tolerance` \[rad\]; problem, tolerance and
    /// settings are validated here.
    pub fn new(
        model: M,
        problem: MpcProblem,
        tolerance: f64,
        settings: ChanceSettings,
    ) -> Result<Self, MpcError> {
        problem.validate()?;
        crate::problem::validate_tolerance(tolerance)?;
        settings.validate()?;
        Ok(Self {
            model,
            problem,
            tolerance,
            settings,
            z: normal_quantile(1.0 - settings.epsilon),
            batch: BatchScale::prior(settings.batch_rel_sd),
            learns_batch: false,
            calibration: None,
        })
    }

    /// The same controller learning its batch's springback scale from every bend it is told
    /// of ([`ChanceController::observe`], [`BatchScale::update`]): `gp-chance-batch`.
    pub fn learning_batch(mut self) -> Self {
        self.learns_batch = true;
        self
    }

    /// The same controller calibrating its predictive spread from its innovations
    /// ([`Calibration`]), starting from `c` (the prior, or what a controller of the batch's
    /// earlier webbings learned): the online controllers.
    pub fn calibrating(mut self, c: Calibration) -> Self {
        self.calibration = Some(c);
        self
    }

    /// Its calibration, if it calibrates.
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    /// The factor on the model's part of the predictive variance (1 without calibration).
    fn variance_scale(&self) -> f64 {
        self.calibration.as_ref().map_or(1.0, Calibration::scale)
    }

    /// Whether it learns the batch's scale.
    pub fn learns_batch(&self) -> bool {
        self.learns_batch
    }

    /// What it believes of the batch's springback scale.
    pub fn batch(&self) -> BatchScale {
        self.batch
    }

    /// Starts from a belief about the batch (what a controller of the batch's earlier webbings
    /// learned).
    pub fn with_batch(mut self, batch: BatchScale) -> Self {
        self.batch = batch;
        self
    }

    /// Learns from one measured bend, from the measured `xm` by `u` to the measured `xm_next`
    /// \[rad\], with the model as it predicted the bend (call it before the model learns the
    /// bend): if it learns the batch's scale, the model's springback there,
    /// `s = xm + u - mu(xm, u)`, against the measured `xm + u - xm_next`, with the model's
    /// variance (scaled by the present scale squared) and the noise of both measurements; if
    /// it calibrates, the innovation `xm_next - mu'(xm, u)` of its own predictive
    /// distribution ([`Calibration`]). Otherwise nothing.
    pub fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        if !self.learns_batch && self.calibration.is_none() {
            return Ok(());
        }
        for (field, value) in [("xm", xm), ("u", u), ("xm_next", xm_next)] {
            if !value.is_finite() {
                return Err(MpcError::NotFinite { field, value });
            }
        }
        let (mu, var) = self.model.predict_mean_var(xm, u);
        let var = var.unwrap_or(0.0).max(0.0);
        let noise2 = 2.0 * self.settings.noise_sd * self.settings.noise_sd;
        if let Some(c) = self.calibration.as_mut() {
            let (mu_b, var_b, b) = self.batch.apply(xm + u, mu, var);
            c.update(xm_next - mu_b, var_b + b * b, noise2);
        }
        if self.learns_batch {
            let lambda = self.batch.mean;
            let noise = lambda * lambda * var + noise2;
            self.batch = self.batch.update(xm + u - mu, xm + u - xm_next, noise);
        }
        Ok(())
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The model, to update it between bends (online learning).
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// The model, handed on (to a controller of the next webbing, with what it learned).
    pub fn into_model(self) -> M {
        self.model
    }

    /// The problem.
    pub fn problem(&self) -> &MpcProblem {
        &self.problem
    }

    /// The band's half-width \[rad\].
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The settings.
    pub fn settings(&self) -> &ChanceSettings {
        &self.settings
    }

    fn point(&self, x: f64, u: f64) -> Point {
        let (mu, var) = self.model.predict_mean_var(x, u);
        self.point_from(x, u, mu, var.unwrap_or(0.0).max(0.0))
    }

    /// The point at `u` with mean `mu` and model variance `var_m`.
    /// The model's `mu` and `var_m` pass through the batch's scale ([`BatchScale`]); the
    /// point keeps the model's own variance (`var`, what the refinement interpolates).
    fn point_from(&self, x: f64, u: f64, mu: f64, var_m: f64) -> Point {
        let (mu, var_scaled, b) = self.batch.apply(x + u, mu, var_m);
        let k = self.variance_scale();
        let sd = (k * var_scaled + self.settings.noise_sd.powi(2) + k * b * b).sqrt();
        let hi = self.problem.x_ref + self.tolerance;
        let lo = self.problem.x_ref - self.tolerance;
        Point {
            u,
            mu,
            sd,
            g: mu + self.z * sd - hi,
            p_band: band_probability(mu, sd, lo, hi),
            var: var_m,
        }
    }

    /// A scan point bounded by the mean alone, given the model's variance bound `v_max`: the
    /// true sd lies in `[sd_lo, sd_hi]` (no model variance, the bound). The point is returned
    /// with the conservative `sd_hi` (its `g` an upper bound of the true one, its band
    /// probability a value the true sd could give), with `settled` when `mu + z sd_lo > x_hi`
    /// makes it infeasible whatever the variance, and with `ub`, the largest band probability
    /// any sd in the interval gives ([`band_max`]).
    fn screen(&self, x: f64, u: f64, mu: f64, v_max: f64) -> Screened {
        let (mu, v_max, b) = self.batch.apply(x + u, mu, v_max);
        let k = self.variance_scale();
        let base = self.settings.noise_sd.powi(2) + k * b * b;
        let (sd_lo, sd_hi) = (base.sqrt(), (base + k * v_max.max(0.0)).sqrt());
        let hi = self.problem.x_ref + self.tolerance;
        let lo = self.problem.x_ref - self.tolerance;
        let g_lo = mu + self.z * sd_lo - hi;
        let settled = g_lo > 0.0;
        let point = if settled {
            Point {
                u,
                mu,
                sd: sd_lo,
                g: g_lo,
                p_band: 0.0,
                var: f64::NAN,
            }
        } else {
            Point {
                u,
                mu,
                sd: sd_hi,
                g: mu + self.z * sd_hi - hi,
                p_band: band_probability(mu, sd_hi, lo, hi),
                var: f64::NAN,
            }
        };
        Screened {
            point,
            settled,
            ub: if settled {
                0.0
            } else {
                band_max(mu, sd_lo, sd_hi, lo, hi)
            },
        }
    }

    /// The decision from the measured angle `x_measured` \[rad\].
    pub fn next_input(&self, x_measured: f64) -> Result<ChanceDecision, MpcError> {
        if !x_measured.is_finite() {
            return Err(MpcError::NotFinite {
                field: "x_measured",
                value: x_measured,
            });
        }
        let x = x_measured;
        let p = &self.problem;
        let mut evals = 0usize;
        let mut at = |u: f64| {
            evals += 1;
            self.point(x, u)
        };
        let decide = |pt: Point, mode: ChanceMode, evals: usize| {
            let u = if matches!(mode, ChanceMode::Done | ChanceMode::Stop) {
                0.0
            } else {
                pt.u
            };
            ChanceDecision {
                u,
                predicted: pt.mu,
                sd: pt.sd,
                p_overbend: if pt.sd > 0.0 {
                    1.0 - normal_cdf((p.x_ref + self.tolerance - pt.mu) / pt.sd)
                } else {
                    f64::from(u8::from(pt.mu > p.x_ref + self.tolerance))
                },
                p_in_band: pt.p_band,
                mode,
                evaluations: evals,
            }
        };
        if (x - p.x_ref).abs() <= self.tolerance {
            let pt = at(0.0);
            return Ok(decide(pt, ChanceMode::Done, evals));
        }
        // The reach: no bend loads the webbing farther than `extrapolation` past the largest
        // loaded angle of the model's bends.
        let e = self.settings.extrapolation;
        let u_max = match self.model.loaded_range() {
            Some(seen) if e.is_finite() => p.u_max.min(seen + e - x),
            _ => p.u_max,
        };
        // Stop short when even the smallest bend would load it past the reach, or when the
        // reach ends below the webbing's own largest loaded angle (every bend within it would
        // reload the webbing elastically and leave no permanent set).
        let spent = u_max < p.u_max && self.model.history().is_some_and(|h| x + u_max <= h);
        if u_max.is_nan() || u_max <= p.u_min || spent {
            let pt = at(p.u_min);
            return Ok(decide(pt, ChanceMode::Stop, evals));
        }
        let n = self.settings.scan;
        let grid_u = |i: usize| p.u_min + (u_max - p.u_min) * i as f64 / (n - 1) as f64;
        // The scan. With a variance bound, every point is first bounded by its mean alone and
        // the variance is evaluated best bound first (branch and bound): a point whose largest
        // possible band probability is below the best feasible one evaluated cannot be the
        // best. The best point is the one a scan of every variance finds; the others keep
        // their conservative bounds (`exact[i]` false) until the refinement needs them.
        let bound = self.model.variance_bound();
        let (mut grid, mut exact, settled): (Vec<Point>, Vec<bool>, Vec<bool>) = match bound {
            None => (
                (0..n).map(|i| at(grid_u(i))).collect(),
                vec![true; n],
                vec![false; n],
            ),
            Some(v) => {
                // The scan's means in one pass along the line of inputs.
                let mut mus = vec![0.0; n];
                let du = (u_max - p.u_min) / (n - 1) as f64;
                self.model.predict_line(x, p.u_min, du, &mut mus);
                let sc: Vec<Screened> = (0..n)
                    .map(|i| self.screen(x, grid_u(i), mus[i], v))
                    .collect();
                let mut grid: Vec<Point> = sc.iter().map(|c| c.point).collect();
                let settled: Vec<bool> = sc.iter().map(|c| c.settled).collect();
                let mut exact = vec![false; n];
                let mut order: Vec<usize> = (0..n).filter(|&i| !settled[i]).collect();
                order.sort_by(|&a, &b| sc[b].ub.total_cmp(&sc[a].ub).then(a.cmp(&b)));
                let mut best_p = f64::NEG_INFINITY;
                for i in order {
                    if sc[i].ub < best_p {
                        break;
                    }
                    grid[i] = at(grid[i].u);
                    exact[i] = true;
                    if grid[i].g <= 0.0 {
                        best_p = best_p.max(grid[i].p_band);
                    }
                }
                (grid, exact, settled)
            }
        };
        // Every point not settled was evaluated until a feasible one was: the best is exact,
        // and a neighbour left bounded cannot beat it.
        let best_i = (0..n)
            .filter(|&i| grid[i].g <= 0.0)
            .max_by(|&a, &b| grid[a].p_band.total_cmp(&grid[b].p_band));
        // A point whose feasibility or band probability the refinement needs, made exact
        // (a settled point is infeasible whatever its variance).
        let mut resolve = |at: &mut dyn FnMut(f64) -> Point, i: usize| {
            if !exact[i] && !settled[i] {
                grid[i] = at(grid[i].u);
                exact[i] = true;
            }
            grid[i]
        };
        let Some(bi) = best_i else {
            // Even the smallest bend breaks the constraint.
            let first = resolve(&mut at, 0);
            return Ok(decide(first, ChanceMode::Stop, evals));
        };
        let mid = resolve(&mut at, bi);
        let below = resolve(&mut at, bi.saturating_sub(1));
        let above = resolve(&mut at, (bi + 1).min(n - 1));
        // Refine between the neighbours, clipped to the feasible side.
        let (mut lo, mut hi) = (below, above);
        if lo.g > 0.0 {
            lo = boundary(&mut at, mid, lo);
        }
        let clipped = hi.g > 0.0;
        if clipped {
            hi = boundary(&mut at, mid, hi);
        }
        // With a variance model, the interior search runs on the exact mean and the variance
        // interpolated through the bracket's three exact points; its maximiser is then
        // evaluated exactly.
        let surrogate = bound.and_then(|_| Quadratic::through(lo, mid, hi));
        let cheap = |u: f64| {
            surrogate.map(|q| self.point_from(x, u, self.model.predict(x, u), q.at(u).max(0.0)))
        };
        let mut best = golden(&mut at, &cheap, lo, hi, mid, clipped);
        if best.p_band < self.settings.p_reach {
            // Approach: the largest feasible input (from the top, each point's feasibility
            // made exact until a feasible one).
            let mut last = bi;
            for i in (0..n).rev() {
                if resolve(&mut at, i).g <= 0.0 {
                    last = i;
                    break;
                }
            }
            let feasible = resolve(&mut at, last);
            best = if last + 1 < n {
                let above = resolve(&mut at, last + 1);
                boundary(&mut at, feasible, above)
            } else {
                feasible
            };
            let best = at(best.u);
            let mode = if best.mu - x < self.settings.min_effect {
                ChanceMode::Stop
            } else {
                ChanceMode::Approach
            };
            return Ok(decide(best, mode, evals));
        }
        let mode = if best.mu - x < self.settings.min_effect {
            ChanceMode::Stop
        } else {
            ChanceMode::Reach
        };
        Ok(decide(best, mode, evals))
    }
}

/// The quadratic through three points `(u, var)` of exact evaluations (a line or a constant
/// where they coincide).
#[derive(Debug, Clone, Copy)]
struct Quadratic {
    u: [f64; 3],
    v: [f64; 3],
    n: usize,
}

impl Quadratic {
    /// Through the distinct inputs of `a`, `b`, `c`; `None` if a variance is not exact.
    fn through(a: Point, b: Point, c: Point) -> Option<Self> {
        let mut q = Quadratic {
            u: [0.0; 3],
            v: [0.0; 3],
            n: 0,
        };
        for p in [a, b, c] {
            if !p.var.is_finite() {
                return None;
            }
            if q.u[..q.n].iter().all(|&u| (u - p.u).abs() > 1e-12) {
                q.u[q.n] = p.u;
                q.v[q.n] = p.var;
                q.n += 1;
            }
        }
        Some(q)
    }

    /// Lagrange's form at `u`.
    fn at(&self, u: f64) -> f64 {
        (0..self.n)
            .map(|i| {
                (0..self.n).filter(|&j| j != i).fold(self.v[i], |acc, j| {
                    acc * (u - self.u[j]) / (self.u[i] - self.u[j])
                })
            })
            .sum()
    }
}

/// Resolution of the band-probability maximisation \[rad\] (6e-4 deg, a thousandth of the
/// tolerance band; an interior maximum is flat, so it costs `P''/2 du^2`, about 1e-7).
const U_TOL: f64 = 1e-5;

/// Resolution of the feasibility boundary \[rad\]. Where the band probability peaks at the
/// constraint (it grows with `u` up to the boundary) an error `du` there costs `dP/du du`
/// (about 30 per rad at a 5-deg target), so the boundary is located to 1e-8 rad: Brent's
/// zero finder converges superlinearly and this costs one or two evaluations over 1e-5.
const BOUNDARY_TOL: f64 = 1e-8;

/// The feasibility boundary between a feasible point and an infeasible one (either may have
/// the larger input): Brent's zero finder on `g(u)` to [`BOUNDARY_TOL`], returning the
/// feasible point nearest the boundary among those it evaluated (never worse than `feasible`).
fn boundary(at: &mut impl FnMut(f64) -> Point, feasible: Point, infeasible: Point) -> Point {
    let mut best = feasible;
    let mut f = |u: f64| {
        let p = at(u);
        if p.g <= 0.0 && (p.u - infeasible.u).abs() < (best.u - infeasible.u).abs() {
            best = p;
        }
        p.g
    };
    // A feasible best point within the tolerance of the root ends the search.
    zeroin(
        &mut f,
        feasible.u,
        feasible.g,
        infeasible.u,
        infeasible.g,
        BOUNDARY_TOL,
        60,
        |g| g <= 0.0,
    );
    best
}

/// Maximises the band probability on `[lo, hi]` (both feasible) by Brent's minimiser of its
/// negative to [`U_TOL`], infeasible interior points counting as worst; returns the best point
/// it evaluated, never worse than `lo`, `hi` or `start`. With `hi` on the feasibility
/// boundary (`at_boundary`), where the band probability usually still grows, one point
/// `U_TOL` inside settles it: under the unimodality the minimiser assumes too, a probability
/// that grows into the boundary and is there at least `start`'s peaks at the boundary.
///
/// Inside the bracket, with a `cheap` surrogate of the points (exact mean, interpolated
/// variance), the minimiser runs on it and only its maximiser is evaluated exactly: the band
/// probability is flat at an interior maximum, so the surrogate's small shift of the
/// maximiser costs a second-order amount.
fn golden(
    at: &mut impl FnMut(f64) -> Point,
    cheap: &impl Fn(f64) -> Option<Point>,
    lo: Point,
    hi: Point,
    start: Point,
    at_boundary: bool,
) -> Point {
    let score = |p: &Point| if p.g <= 0.0 { p.p_band } else { -1.0 };
    let mut best = [lo, hi, start]
        .into_iter()
        .max_by(|x, y| score(x).total_cmp(&score(y)))
        .unwrap_or(start);
    if hi.u - lo.u <= 1e-12 {
        return best;
    }
    if at_boundary && score(&hi) >= score(&start) && hi.u - U_TOL > lo.u {
        let inside = at(hi.u - U_TOL);
        if score(&inside) <= score(&hi) {
            return hi;
        }
        if score(&inside) > score(&best) {
            best = inside;
        }
    }
    if cheap(lo.u).is_some() {
        let (u, _, _) = fmin(
            |u| cheap(u).map_or(1.0, |p| -score(&p)),
            lo.u,
            hi.u,
            U_TOL,
            60,
        );
        let p = at(u);
        if score(&p) > score(&best) {
            best = p;
        }
        return best;
    }
    fmin(
        |u| {
            let p = at(u);
            if score(&p) > score(&best) {
                best = p;
            }
            -score(&p)
        },
        lo.u,
        hi.u,
        U_TOL,
        60,
    );
    best
}

impl<M: SpringbackModel + crate::model::Memory> crate::session::Policy for ChanceController<M> {
    /// The chance decision at `xm` (its own band); the input 0 when it stops or is done.
    fn choose(
        &mut self,
        xm: f64,
        _band: &crate::select::Band,
    ) -> Result<crate::select::Choice, MpcError> {
        let d = self.next_input(xm)?;
        Ok(match d.mode {
            ChanceMode::Done | ChanceMode::Stop => crate::select::Choice {
                u: 0.0,
                predicted: f64::NAN,
                predicted_sd: None,
                p_overbend: None,
                status: None,
            },
            ChanceMode::Reach | ChanceMode::Approach => crate::select::Choice {
                u: d.u,
                predicted: d.predicted,
                predicted_sd: Some(d.sd),
                p_overbend: Some(d.p_overbend),
                status: None,
            },
        })
    }

    /// The batch's scale (when it learns one) from the prediction before the bend moved the
    /// history; then the model records the bend.
    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        ChanceController::observe(self, xm, u, xm_next)?;
        self.model_mut().record_bend(xm, u);
        Ok(())
    }

    fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        crate::session::check_history(loaded_max)?;
        self.model_mut().set_loaded_max(loaded_max);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_batch_posterior_is_bayes_rule_on_a_grid() {
        // Three bends against the posterior of lambda computed by quadrature of prior times
        // likelihood on a fine grid: mean and sd to 1e-9.
        let prior = BatchScale::prior(0.1);
        let obs = [
            (0.061, 0.050, 2.0e-6),
            (0.058, 0.049, 4.0e-6),
            (0.0012, 0.0011, 3.0e-6),
        ];
        let mut b = prior;
        for &(s, s_obs, var) in &obs {
            b = b.update(s, s_obs, var);
        }
        let log_post = |l: f64| {
            let mut lp = -0.5 * ((l - 1.0) / 0.1).powi(2);
            for &(s, s_obs, var) in &obs {
                lp -= 0.5 * (s_obs - l * s).powi(2) / var;
            }
            lp
        };
        let (lo, hi, n) = (0.5, 1.2, 400_000);
        let h = (hi - lo) / n as f64;
        let peak = log_post(b.mean);
        let (mut w, mut m1, mut m2) = (0.0, 0.0, 0.0);
        for i in 0..=n {
            let l = lo + i as f64 * h;
            let f = (log_post(l) - peak).exp() * if i == 0 || i == n { 0.5 } else { 1.0 };
            w += f;
            m1 += f * l;
            m2 += f * l * l;
        }
        let mean = m1 / w;
        let sd = (m2 / w - mean * mean).sqrt();
        assert!((b.mean - mean).abs() < 1e-9, "{} vs {mean}", b.mean);
        assert!(
            (b.posterior_sd() - sd).abs() < 1e-9,
            "{} vs {sd}",
            b.posterior_sd()
        );
        assert!(b.sd >= b.posterior_sd());
        assert_eq!(b.bends, 3);
        // What cannot inform the scale leaves the belief as it was.
        assert_eq!(b.update(0.0, 0.01, 1e-6), b);
        assert_eq!(b.update(0.05, f64::NAN, 1e-6), b);
        assert_eq!(b.update(0.05, 0.04, 0.0), b);
        assert_eq!(
            BatchScale::prior(0.0).update(0.05, 0.04, 1e-6),
            BatchScale::prior(0.0)
        );
    }

    #[test]
    fn bends_that_disagree_with_one_scale_widen_it() {
        // First bends at scale 1.0, second bends at 0.63 (what an extrapolating GP shows at
        // 40 deg), repeated: the posterior of the mean alone shrinks to +-0.02 about 0.8; the
        // scatter keeps the next bend's spread at the disagreement's size (+-0.18). Agreeing
        // bends give no scatter.
        let (noise, s1, s2) = (2.8e-5, 0.058, 0.066);
        let mut mixed = BatchScale::prior(0.1);
        let mut agreeing = BatchScale::prior(0.1);
        for _ in 0..10 {
            mixed = mixed
                .update(s1, 1.0 * s1, noise)
                .update(s2, 0.63 * s2, noise);
            agreeing = agreeing
                .update(s1, 0.8 * s1, noise)
                .update(s2, 0.8 * s2, noise);
        }
        assert!(mixed.posterior_sd() < 0.02, "{mixed:?}");
        assert!(mixed.sd > 0.15, "{mixed:?}");
        // (The prior still pulls a hair towards 1: 0.8 + 0.2 P0 / P.)
        let (p0, p) = (100.0, 100.0 + 20.0 * 0.5 * (s1 * s1 + s2 * s2) / noise);
        assert!(
            (agreeing.mean - (0.8 + 0.2 * p0 / p)).abs() < 1e-12,
            "{agreeing:?}"
        );
        assert_eq!(agreeing.sd, agreeing.posterior_sd());
    }

    #[test]
    fn the_batch_posterior_covers_the_true_scale() {
        // Calibration, by Monte Carlo: batches with scales drawn from the prior, each seen
        // through 4 noisy bends; the true scale falls within 2 posterior sd in about 95 % of
        // them (the posterior is exact for this model), and within 2 widened sd at least as
        // often (the scatter only widens).
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut uniform = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let mut normal = move || {
            let (a, b) = (uniform(), uniform());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let (trials, noise_sd) = (4000, 0.002);
        let (mut inside, mut widened) = (0, 0);
        for _ in 0..trials {
            let lambda = 1.0 + 0.1 * normal();
            let mut b = BatchScale::prior(0.1);
            for k in 0..4 {
                let s = 0.02 + 0.01 * k as f64;
                b = b.update(s, lambda * s + noise_sd * normal(), noise_sd * noise_sd);
            }
            inside += usize::from((b.mean - lambda).abs() <= 2.0 * b.posterior_sd());
            widened += usize::from((b.mean - lambda).abs() <= 2.0 * b.sd);
            assert!(b.sd >= b.posterior_sd());
        }
        let rate = inside as f64 / trials as f64;
        // 95.45 % expected; 4000 trials give a standard error of 0.33 %.
        assert!((rate - 0.9545).abs() < 0.015, "coverage {rate}");
        assert!(
            widened >= inside && (widened as f64) < 0.999 * trials as f64,
            "{widened}"
        );
    }

    /// A seeded xorshift stream of standard normal draws (Box-Muller).
    fn normals(seed: u64) -> impl FnMut() -> f64 {
        let mut x = seed;
        let mut uniform = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        move || {
            let (a, b) = (uniform(), uniform());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        }
    }

    #[test]
    fn the_calibration_is_bayes_rule() {
        // Innovations of unequal model and noise variances against the posterior of
        // ln kappa^2 by quadrature of prior times likelihood on a fine grid over the same
        // range: its mean and sd, to 1e-6 (the 91-point grid's sum of a smooth density).
        let obs = [(0.9, 0.25, 0.02), (-0.3, 0.16, 0.02), (1.4, 0.36, 0.05)];
        let mut c = Calibration::prior(0.7).unwrap();
        assert_eq!(c.scale(), 1.0);
        for &(e, v, n) in &obs {
            c.update(e, v, n);
        }
        assert_eq!(c.bends, 3);
        // The split normal's density, written out (not the implementation's terms).
        let density = |e: f64, v: f64, n: f64, l: f64| {
            let (lo, hi) = ((v + n).sqrt(), (l.exp() * v + n).sqrt());
            let s = if e > 0.0 { hi } else { lo };
            2.0 / ((2.0 * std::f64::consts::PI).sqrt() * (lo + hi)) * (-0.5 * e * e / (s * s)).exp()
        };
        let log_post = |l: f64| {
            let mut lp = -0.5 * (l / 0.7f64).powi(2);
            for &(e, v, n) in &obs {
                lp += density(e, v, n, l).ln();
            }
            lp
        };
        let (lo, hi, n) = (-3.0, 6.0, 200_000);
        let h = (hi - lo) / n as f64;
        let (mut w, mut m1, mut m2) = (0.0, 0.0, 0.0);
        for i in 0..=n {
            let l = lo + i as f64 * h;
            let f = log_post(l).exp() * if i == 0 || i == n { 0.5 } else { 1.0 };
            w += f;
            m1 += f * l;
            m2 += f * l * l;
        }
        let mean = m1 / w;
        let sd = (m2 / w - mean * mean).sqrt();
        let (m, s) = c.log_scale_moments();
        assert!((m - mean).abs() < 1e-6, "{m} vs {mean}");
        assert!((s - sd).abs() < 1e-6, "{s} vs {sd}");
        assert!(
            mean > 0.5,
            "these innovations are too large for the model: {mean}"
        );
        // A bend far short of its prediction never widens the spread.
        let mut short = Calibration::default();
        short.update(-5.0, 0.25, 0.02);
        assert!(short.log_scale_moments().0 < 0.0 && short.scale() == 1.0);
        assert!((c.scale() - mean.exp()).abs() < 1e-5 * mean.exp());
        // Unusable inputs are not counted.
        for (e, v, n) in [(f64::NAN, 0.1, 0.1), (0.1, -1.0, 0.1), (0.1, 0.0, 0.0)] {
            c.update(e, v, n);
        }
        assert_eq!(c.bends, 3);
        assert!(Calibration::prior(0.0).is_err() && Calibration::prior(f64::NAN).is_err());
    }

    #[test]
    fn the_calibration_posterior_is_calibrated() {
        // Upper scales drawn from the prior, each seen through 8 innovations drawn from the
        // split normal: the posterior mean's squared error averages the posterior variance
        // (exact for exact Bayes; the range's truncation at 3 prior sd below and 6 above is
        // negligible), and a model whose variance is right keeps its scale near 1.
        let mut normal = normals(0x2545_f491_4f6c_dd1d);
        // Phi of a standard normal draw is uniform on (0, 1).
        let mut uniform = {
            let mut z = normals(0x9e37_79b9_7f4a_7c15);
            move || normal_cdf(z())
        };
        // A draw of the split normal with the scales `lo` below and `hi` above 0: above with
        // probability hi / (lo + hi), the half normal of its side.
        let split = |lo: f64, hi: f64, z: f64, p: f64| {
            if p < hi / (lo + hi) {
                hi * z.abs()
            } else {
                -lo * z.abs()
            }
        };
        let trials = 3000;
        let (mut sq_err, mut post_var) = (0.0, 0.0);
        for _ in 0..trials {
            let l = CALIBRATION_PRIOR_SD * normal();
            let mut c = Calibration::default();
            for k in 0..8 {
                let v = 0.05 + 0.02 * k as f64;
                let n = 0.01;
                let e = split(
                    (v + n).sqrt(),
                    (l.exp() * v + n).sqrt(),
                    normal(),
                    uniform(),
                );
                c.update(e, v, n);
            }
            let (m, s) = c.log_scale_moments();
            sq_err += (m - l).powi(2);
            post_var += s * s;
        }
        let ratio = sq_err / post_var;
        // The ratio's sampling error with 3000 trials is about 3 %.
        assert!(
            (ratio - 1.0).abs() < 0.1,
            "MSE / posterior variance = {ratio}"
        );
        // Right variances: the geometric mean stays near 1 after 50 bends.
        let mut c = Calibration::default();
        for _ in 0..50 {
            c.update((0.1f64 + 0.01).sqrt() * normal(), 0.1, 0.01);
        }
        let (m, s) = c.log_scale_moments();
        assert!(m.abs() < 3.0 * s && s < 0.3, "{m} +- {s}");
        // The upper variance understated fourfold: the scale finds it.
        let mut c = Calibration::default();
        for _ in 0..50 {
            let e = split(0.11f64.sqrt(), 0.41f64.sqrt(), normal(), uniform());
            c.update(e, 0.1, 0.01);
        }
        let (m, s) = c.log_scale_moments();
        assert!((m - 4f64.ln()).abs() < 3.0 * s, "{m} +- {s}");
        // Only the lower one (bends that land short): the scale stays 1.
        let mut c = Calibration::default();
        for _ in 0..50 {
            let e = split(0.41f64.sqrt(), 0.11f64.sqrt(), normal(), uniform());
            c.update(e, 0.1, 0.01);
        }
        assert_eq!(c.scale(), 1.0, "{:?}", c.log_scale_moments());
    }

    use crate::model::Gardiner;
    use crate::problem::Stopping;

    #[test]
    fn a_controller_that_missed_widens_its_spread() {
        // Before any bend a calibrating controller decides bit for bit as the plain one; after
        // bends that landed several of their sd above its prediction it aims lower, and its
        // stated overbend probability still honours eps under the widened spread.
        let model = Gardiner::new(0.0785).unwrap();
        let plain = controller(model, 20.0);
        let mut cal = controller(model, 20.0).calibrating(Calibration::default());
        let a = plain.next_input(0.0).unwrap();
        assert_eq!(a, cal.next_input(0.0).unwrap());
        for xm in [0.0, 0.001, 0.002] {
            let d = cal.next_input(xm).unwrap();
            cal.observe(xm, d.u, d.predicted + 4.0 * d.sd).unwrap();
        }
        let c = cal.calibration().unwrap();
        assert_eq!(c.bends, 3);
        assert!(c.scale() > 4.0, "{}", c.scale());
        let b = cal.next_input(0.0).unwrap();
        assert!(b.u < a.u && b.predicted < a.predicted, "{b:?} vs {a:?}");
        assert!(b.sd > 1.9 * a.sd, "{} vs {}", b.sd, a.sd);
        assert!(
            b.p_overbend <= cal.settings().epsilon * (1.0 + 1e-9),
            "{b:?}"
        );
        // The plain controller ignores what it is told.
        let mut p2 = plain.clone();
        p2.observe(0.0, 0.3, 0.3).unwrap();
        assert_eq!(p2.next_input(0.0).unwrap(), a);
    }

    #[test]
    fn quantiles_match_tables() {
        // Abramowitz & Stegun 26.2 / any table of the standard normal.
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959_963_984_540_054),
            (0.99, 2.326_347_874_040_841),
            (0.999, 3.090_232_306_167_813),
            (0.01, -2.326_347_874_040_841),
            (1e-6, -4.753_424_308_822_899),
        ] {
            let q = normal_quantile(p);
            assert!((q - z).abs() < 1e-12, "{p}: {q} vs {z}");
            assert!((normal_cdf(q) - p).abs() < 1e-15 + 1e-12 * p);
        }
        assert!(normal_quantile(0.0).is_infinite() && normal_quantile(1.5).is_nan());
    }

    fn controller(model: Gardiner, target_deg: f64) -> ChanceController<Gardiner> {
        let p = MpcProblem {
            x_ref: target_deg.to_radians(),
            x_max: target_deg.to_radians(),
            ..MpcProblem::paper()
        };
        ChanceController::new(
            model,
            p,
            Stopping::paper().tolerance,
            ChanceSettings::default(),
        )
        .unwrap()
    }

    #[test]
    fn settings_name_the_bad_field() {
        for (s, field) in [
            (
                ChanceSettings {
                    epsilon: 0.0,
                    ..Default::default()
                },
                "epsilon",
            ),
            (
                ChanceSettings {
                    noise_sd: f64::NAN,
                    ..Default::default()
                },
                "noise_sd",
            ),
            (
                ChanceSettings {
                    scan: 2,
                    ..Default::default()
                },
                "scan",
            ),
        ] {
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
    }

    #[test]
    fn the_decision_is_the_global_optimum_of_a_dense_grid() {
        let g = Gardiner::new(fe_plant::PlantConfig::default().gardiner_c()).unwrap();
        for target in [5.0, 10.0, 20.0, 29.0, 35.0] {
            for x_deg in [0.0, 2.0, 9.0, 15.0] {
                if x_deg >= target - 0.65 {
                    continue;
                }
                let c = controller(g, target);
                let x = f64::to_radians(x_deg);
                let d = c.next_input(x).unwrap();
                // Brute force over 20001 inputs.
                let (mut best_p, mut last_feasible) = (-1.0f64, f64::NAN);
                for i in 0..=20_000 {
                    let u = c.problem.u_max * i as f64 / 20_000.0;
                    let pt = c.point(x, u);
                    if pt.g <= 0.0 {
                        best_p = best_p.max(pt.p_band);
                        last_feasible = u;
                    }
                }
                let here = c.point(x, d.u.max(0.0));
                match d.mode {
                    ChanceMode::Reach => {
                        assert!(here.g <= 0.0, "infeasible decision");
                        assert!(
                            d.p_in_band >= best_p - 1e-6,
                            "target {target}, x {x_deg}: {} < brute force {best_p}",
                            d.p_in_band
                        );
                    }
                    ChanceMode::Approach => {
                        assert!(best_p < 0.5 + 1e-6, "band reachable: {best_p}");
                        assert!(
                            (d.u - last_feasible).abs() <= c.problem.u_max / 20_000.0 + 1e-9,
                            "approach {} vs largest feasible {last_feasible}",
                            d.u
                        );
                    }
                    m => panic!("target {target}, x {x_deg}: unexpected {m:?}"),
                }
            }
        }
    }

    #[test]
    fn the_chance_constraint_holds_under_monte_carlo() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        // At the constraint's boundary the overbend probability must be eps: sample the
        // predicted Gaussian and count.
        let g = Gardiner::new(fe_plant::PlantConfig::default().gardiner_c()).unwrap();
        let c = ChanceController::new(
            g,
            MpcProblem {
                x_ref: 20f64.to_radians(),
                x_max: 20f64.to_radians(),
                ..MpcProblem::paper()
            },
            Stopping::paper().tolerance,
            ChanceSettings {
                epsilon: 0.05,
                p_reach: 0.999_999,
                ..Default::default()
            },
        )
        .unwrap();
        let d = c.next_input(0.0).unwrap();
        assert_eq!(d.mode, ChanceMode::Approach, "{d:?}");
        // On the boundary to the refinement's resolution, from the feasible side.
        assert!(d.p_overbend <= 0.05 && d.p_overbend > 0.049, "{d:?}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 400_000;
        let dist = Normal::new(d.predicted, d.sd).unwrap();
        let over = (0..n)
            .filter(|_| dist.sample(&mut rng) > c.problem.x_ref + c.tolerance)
            .count();
        let f = over as f64 / n as f64;
        // Binomial sd at p = 0.05, n = 4e5: 3.4e-4; 4 sd.
        assert!(
            (f - d.p_overbend).abs() < 1.4e-3,
            "Monte Carlo {f} vs {}",
            d.p_overbend
        );
    }

    #[test]
    fn a_state_with_no_effective_safe_bend_stops() {
        // Already 0.7 deg short, no model variance: a tiny batch spread still allows reaching
        // the band, but a huge one forbids every effective bend.
        let g = Gardiner::new(fe_plant::PlantConfig::default().gardiner_c()).unwrap();
        let p = MpcProblem {
            x_ref: 20f64.to_radians(),
            x_max: 20f64.to_radians(),
            ..MpcProblem::paper()
        };
        let wide = ChanceController::new(
            g,
            p,
            Stopping::paper().tolerance,
            ChanceSettings {
                noise_sd: 2f64.to_radians(),
                ..Default::default()
            },
        )
        .unwrap();
        let d = wide.next_input(19.3f64.to_radians()).unwrap();
        assert_eq!((d.mode, d.u), (ChanceMode::Stop, 0.0), "{d:?}");
        let done = wide.next_input(19.8f64.to_radians()).unwrap();
        assert_eq!((done.mode, done.u), (ChanceMode::Done, 0.0));
    }
}
