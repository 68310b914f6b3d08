//! The stopping test "done means probably done": a webbing is declared in its band only when
//! the posterior probability that its **true** angle lies in the band is at least `1 - delta`.
//!
//! After a bend the true angle `x` has the prior the rule predicted for it, `N(mu, s^2)`
//! (the chance rules state `mu` and `s`: model, batch and the previous measurement's noise;
//! a rule that states no spread, or the first measurement of a webbing, gives a flat prior).
//! The `n` measurements `y_i = x + e_i`, `e_i ~ N(0, sigma^2)` independent, of the unmoved
//! webbing give the Gaussian posterior
//!
//! ```text
//! 1/v = 1/s^2 + n/sigma^2,     m = v (mu/s^2 + sum(y_i)/sigma^2)
//! P_in = Phi((x_hi - m)/sqrt(v)) - Phi((x_lo - m)/sqrt(v)),   P_over = 1 - Phi((x_hi - m)/sqrt(v))
//! ```
//!
//! ([`Posterior::of`]). The session ([`crate::Session::with_confirm`]) then ends the webbing in
//! the band when `P_in >= 1 - delta / L` (`L = max_measurements`: a union bound over the up to
//! `L` looks at one state, so that an angle outside the band passes any of them with
//! probability at most about `delta`), past it when `P_over >= 1 - delta`; asks for another
//! measurement (`measure`, no bend) while the angle is probably not short of the band
//! (`P_in + P_over >= 1/2`: a bend could only make it worse) and fewer than `L` were taken;
//! otherwise it lets the rule bend from the posterior mean (or stop: an unconfirmed webbing
//! ends as `controller-stopped`, never `in-band`).
//!
//! The prior is flat by default (`use_prediction = false`): the rule's prediction is the
//! model's, biased exactly on the batches where confirming matters (the measurement is in
//! `docs/controller.md`).

use serde::{Deserialize, Serialize};

use crate::chance::normal_cdf;
use crate::MpcError;

/// Settings of the stopping test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Confirm {
    /// Largest accepted probability that a webbing declared in the band is not.
    pub delta: f64,
    /// Standard deviation of one measurement \[rad\] (0: an exact sensor, whose one
    /// measurement decides).
    pub noise_sd: f64,
    /// Most measurements of one unmoved webbing (the first included), `>= 1`.
    pub max_measurements: usize,
    /// Whether the rule's prediction of the bend is the prior of the angle after it (false:
    /// a flat prior, the measurements alone).
    pub use_prediction: bool,
}

impl Default for Confirm {
    /// `delta = 1 %`, the paper's sensor (0.08 deg), at most 4 measurements per state, a flat
    /// prior.
    fn default() -> Self {
        Self {
            delta: 0.01,
            noise_sd: crate::defaults::NOISE_DEG.to_radians(),
            max_measurements: 4,
            use_prediction: false,
        }
    }
}

impl Confirm {
    /// Checks every field; the message names it.
    pub fn validate(&self) -> Result<(), MpcError> {
        if !(self.delta.is_finite() && self.delta > 0.0 && self.delta < 0.5) {
            return Err(MpcError::Invalid {
                field: "delta",
                reason: format!("must be in (0, 0.5), got {}", self.delta),
            });
        }
        if !(self.noise_sd.is_finite() && self.noise_sd >= 0.0) {
            return Err(MpcError::Invalid {
                field: "noise_sd",
                reason: format!("must be finite and >= 0, got {}", self.noise_sd),
            });
        }
        if !(1..=100).contains(&self.max_measurements) {
            return Err(MpcError::Invalid {
                field: "max_measurements",
                reason: format!("must be in 1..=100, got {}", self.max_measurements),
            });
        }
        Ok(())
    }
}

/// The posterior of a webbing's true angle given its measurements ([module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posterior {
    /// Posterior mean `m` \[rad\].
    pub mean: f64,
    /// Posterior standard deviation `sqrt(v)` \[rad\].
    pub sd: f64,
}

impl Posterior {
    /// The posterior from the prior `(mu, s)` (none: flat) and the measurements `ys` with
    /// noise sd `sigma` (0: exact, the measurements' mean with sd 0); `None` without
    /// measurements.
    pub fn of(prior: Option<(f64, f64)>, ys: &[f64], sigma: f64) -> Option<Self> {
        if ys.is_empty() {
            return None;
        }
        if sigma <= 0.0 {
            return Some(Self {
                mean: ys.iter().sum::<f64>() / ys.len() as f64,
                sd: 0.0,
            });
        }
        let w = 1.0 / (sigma * sigma);
        let (mut prec, mut num) = (ys.len() as f64 * w, ys.iter().sum::<f64>() * w);
        if let Some((mu, s)) = prior.filter(|(mu, s)| mu.is_finite() && s.is_finite() && *s > 0.0) {
            prec += 1.0 / (s * s);
            num += mu / (s * s);
        }
        Some(Self {
            mean: num / prec,
            sd: prec.recip().sqrt(),
        })
    }

    /// `P(lo <= x <= hi)` (a point mass at `sd = 0`).
    pub fn p_between(&self, lo: f64, hi: f64) -> f64 {
        if self.sd > 0.0 {
            (normal_cdf((hi - self.mean) / self.sd) - normal_cdf((lo - self.mean) / self.sd))
                .max(0.0)
        } else {
            f64::from(u8::from((lo..=hi).contains(&self.mean)))
        }
    }

    /// `P(x > hi)` (a point mass at `sd = 0`).
    pub fn p_above(&self, hi: f64) -> f64 {
        if self.sd > 0.0 {
            1.0 - normal_cdf((hi - self.mean) / self.sd)
        } else {
            f64::from(u8::from(self.mean > hi))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn the_posterior_is_the_conjugate_gaussian_one() {
        // One measurement, flat prior: N(y, sigma^2).
        let p = Posterior::of(None, &[0.3], 0.01).unwrap();
        assert!((p.mean - 0.3).abs() < 1e-15 && (p.sd - 0.01).abs() < 1e-15);
        // Prior N(0, 0.02^2) and two measurements 0.01 and 0.03, sigma 0.01: precision
        // 1/4e-4 + 2/1e-4 = 22500, mean (0/4e-4 + 0.04/1e-4) / 22500 = 400/22500.
        let p = Posterior::of(Some((0.0, 0.02)), &[0.01, 0.03], 0.01).unwrap();
        assert!((p.sd - (1.0f64 / 22500.0).sqrt()).abs() < 1e-15);
        assert!((p.mean - 400.0 / 22500.0).abs() < 1e-15);
        assert!(Posterior::of(Some((0.0, 0.02)), &[], 0.01).is_none());
        // A degenerate prior is ignored.
        let p = Posterior::of(Some((f64::NAN, 0.02)), &[0.1], 0.01).unwrap();
        assert!((p.mean - 0.1).abs() < 1e-15);
    }

    #[test]
    fn the_band_probability_matches_quadrature_and_monte_carlo() {
        let p = Posterior {
            mean: 0.349,
            sd: 0.0015,
        };
        let (lo, hi) = (0.3377, 0.3604);
        // Trapezoid quadrature of the Gaussian density over [lo, hi].
        let n = 20_000;
        let h = (hi - lo) / n as f64;
        let f = |x: f64| {
            (-(x - p.mean).powi(2) / (2.0 * p.sd * p.sd)).exp()
                / (p.sd * (2.0 * std::f64::consts::PI).sqrt())
        };
        let q: f64 = (0..=n)
            .map(|i| {
                let w = if i == 0 || i == n { 0.5 } else { 1.0 };
                w * f(lo + i as f64 * h)
            })
            .sum::<f64>()
            * h;
        assert!(
            (p.p_between(lo, hi) - q).abs() < 1e-7,
            "{} vs {q}",
            p.p_between(lo, hi)
        );
        let below = normal_cdf((lo - p.mean) / p.sd);
        assert!((below + p.p_between(lo, hi) + p.p_above(hi) - 1.0).abs() < 1e-12);
        // Monte Carlo of the true angle: draw x from a prior, measure it twice, and keep the
        // draws whose posterior says "in the band with 99 %": at least 99 % of them are.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mu, s, sigma) = (0.355, 0.004, 0.0014);
        let prior = Normal::new(mu, s).unwrap();
        let noise = Normal::new(0.0, sigma).unwrap();
        let (mut declared, mut inside) = (0usize, 0usize);
        for _ in 0..200_000 {
            let x = prior.sample(&mut rng);
            let ys = [x + noise.sample(&mut rng), x + noise.sample(&mut rng)];
            let post = Posterior::of(Some((mu, s)), &ys, sigma).unwrap();
            if post.p_between(lo, hi) >= 0.99 {
                declared += 1;
                inside += usize::from((lo..=hi).contains(&x));
            }
        }
        let frac = inside as f64 / declared as f64;
        let (_, wilson_hi) = wilson(inside, declared);
        assert!(declared > 10_000, "{declared}");
        assert!(wilson_hi >= 0.99, "{inside}/{declared} = {frac}");
    }

    /// The 95 % Wilson interval of `k` successes in `n`.
    fn wilson(k: usize, n: usize) -> (f64, f64) {
        let (k, n, z) = (k as f64, n as f64, 1.959_963_985);
        let p = k / n;
        let c = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
        let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
        (c - h, c + h)
    }

    #[test]
    fn bad_settings_are_named() {
        for (c, field) in [
            (
                Confirm {
                    delta: 0.0,
                    ..Confirm::default()
                },
                "delta",
            ),
            (
                Confirm {
                    noise_sd: -1.0,
                    ..Confirm::default()
                },
                "noise_sd",
            ),
            (
                Confirm {
                    max_measurements: 0,
                    ..Confirm::default()
                },
                "max_measurements",
            ),
        ] {
            let e = c.validate().unwrap_err();
            assert!(
                matches!(e, MpcError::Invalid { field: f, .. } if f == field),
                "{e}"
            );
        }
        assert!(Confirm::default().validate().is_ok());
    }
}
