//! Prediction: posterior mean, variance and their input gradients, one point or a batch,
//! through the kernel's [`Covariance`](crate::covariance) implementation.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::Mat;

use super::*;

impl GaussianProcess {
    /// The round-off scale of the posterior mean at `x`: `y_std * sum_i |alpha_i k(x, x_i)|`.
    /// The mean is a sum of terms of this size that cancel near the data (a near-interpolating
    /// GP has large `alpha`), so any two evaluation orders agree to a few `1e-16` of it, not of
    /// the mean itself.
    pub fn mean_roundoff_scale(&self, x: &[f64]) -> Result<f64, GpError> {
        self.check_point(x)?;
        let mut xn = vec![0.0; self.dim];
        self.normalise(x, &mut xn);
        let s: f64 = self
            .alpha
            .iter()
            .zip(self.x.chunks_exact(self.dim))
            .map(|(a, xi)| (a * self.cov.k(&xn, xi)).abs())
            .sum();
        Ok(self.y_std * s)
    }

    /// Posterior mean at `x` (length `dim`): `m(x) = y_mean + y_std * sum_i alpha_i k(x, x_i)`
    /// with `alpha = K^-1 y` (normalised). Allocation-free for `dim <= 8`.
    pub fn predict_mean(&self, x: &[f64]) -> Result<f64, GpError> {
        self.check_point(x)?;
        let mut xn = [0.0; 8];
        let mut buf;
        let xn: &mut [f64] = if self.dim <= 8 {
            &mut xn[..self.dim]
        } else {
            buf = vec![0.0; self.dim];
            &mut buf
        };
        self.normalise(x, xn);
        let m = self
            .cov
            .weighted_sum(&self.inputs(), xn, &self.alpha_pad, None);
        Ok(self.y_mean + self.y_std * m)
    }

    /// Posterior mean at `x` and its gradient `dm/dx` written into `grad` (length `dim`):
    /// `dm/dx = y_std * sum_i alpha_i dk(x, x_i)/dx`, in raw input units. Allocation-free for
    /// `dim <= 8`; this is what a controller calls in its inner loop.
    pub fn predict_mean_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64, GpError> {
        self.check_point(x)?;
        if grad.len() != self.dim {
            return Err(GpError::ShapeMismatch {
                inputs: grad.len(),
                dim: self.dim,
                targets: 1,
            });
        }
        let mut xs = [0.0; 8];
        let mut gs = [0.0; 8];
        let (mut b1, mut b2);
        let (xn, g): (&mut [f64], &mut [f64]) = if self.dim <= 8 {
            (&mut xs[..self.dim], &mut gs[..self.dim])
        } else {
            b1 = vec![0.0; self.dim];
            b2 = vec![0.0; self.dim];
            (&mut b1, &mut b2)
        };
        self.normalise(x, xn);
        let m = self
            .cov
            .weighted_sum(&self.inputs(), xn, &self.alpha_pad, Some(g));
        for ((o, gi), s) in grad.iter_mut().zip(g.iter()).zip(&self.x_std) {
            *o = self.y_std * gi / s;
        }
        Ok(self.y_mean + self.y_std * m)
    }

    /// Posterior mean and variance at `x`, with their gradients with respect to `x`:
    /// `var(x) = k(x, x) - k*' K^-1 k*` through `v = L^-1 k*` and `w = L^-T v = K^-1 k*` (both
    /// by rows of the packed factor: dot products forward, scaled subtractions backward), and
    /// `dvar/dx = -2 w' dk*/dx`.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        self.check_point(x)?;
        let dim = self.dim;
        let mut xn = vec![0.0; dim];
        self.normalise(x, &mut xn);
        let k = self.kernel_vector(&xn);
        let isa = simd::isa();
        let mean_n = simd::dot(isa, &k, &self.alpha);
        let mut v = k.clone();
        simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut v);
        let vv = simd::dot(isa, &v, &v);
        let var_n = (self.cov.prior(&xn) - vv).max(0.0);
        let mut w = v;
        simd::backward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut w);
        // The variance's weights -2 w (a sign and a power of two: exact).
        for wi in &mut w {
            *wi *= -2.0;
        }
        let mut gm = vec![0.0; dim];
        let mut gv = vec![0.0; dim];
        self.cov
            .input_gradients(&self.inputs(), &xn, &k, &self.alpha, &w, &mut gm, &mut gv);
        Ok(self.to_raw(mean_n, var_n, &gm, &gv))
    }

    /// The prior variance `k(x, x)` of the latent function in raw units (white noise
    /// excluded), an upper bound of the posterior variance; every kernel of this crate is
    /// stationary, so it is the same at every `x`.
    pub fn prior_variance(&self) -> f64 {
        let z = vec![0.0; self.dim];
        self.y_std * self.y_std * self.cov.prior(&z)
    }

    /// The white-noise variance of an observation in raw units, `s2n y_std^2` (`k(x, x)` of a
    /// training point less that of a test point; 0 without a white kernel). A new
    /// observation's predictive variance is the latent variance
    /// ([`GaussianProcess::predict_mean_var`]) plus this.
    pub fn noise_variance(&self) -> f64 {
        let z = vec![0.0; self.dim];
        self.y_std * self.y_std * (self.cov.k_same(&z) - self.cov.prior(&z)).max(0.0)
    }

    /// `L^-1 e_c` for every column `c` (zero above row `c`), column by column: the factor's
    /// inverse, from which `K^-1 = L^-T L^-1` has entries `[K^-1]_ij = (L^-1 e_i) . (L^-1 e_j)`.
    fn inverse_factor_columns(&self) -> Vec<Vec<f64>> {
        let n = self.len();
        let row = |i: usize| &self.chol_rows[i * (i + 1) / 2..i * (i + 1) / 2 + i + 1];
        (0..n)
            .map(|c| {
                let mut v = vec![0.0; n];
                for j in c..n {
                    let lj = row(j);
                    let s =
                        if j == c { 1.0 } else { 0.0 } - (c..j).map(|k| lj[k] * v[k]).sum::<f64>();
                    v[j] = s * self.chol_inv_diag[j];
                }
                v
            })
            .collect()
    }

    /// The leave-one-out predictive distribution of every training target, `(mean, var)` in
    /// raw units: [`GaussianProcess::loo_grouped`] with every point its own group
    /// (Rasmussen & Williams 2006, eq. 5.12: `mean_-i = y_i - alpha_i / [K^-1]_ii`,
    /// `var_-i = 1 / [K^-1]_ii`).
    pub fn loo(&self) -> Vec<(f64, f64)> {
        let groups: Vec<usize> = (0..self.len()).collect();
        self.loo_grouped(&groups).unwrap_or_default()
    }

    /// The leave-one-group-out predictive distribution of every training target, `(mean,
    /// var)` in raw units, in closed form from the factor: with `K` the training Gram matrix
    /// (noise and jitter included), `alpha = K^-1 y` and `A = [K^-1]_BB` the block of the
    /// group `B` a point belongs to, the targets of `B` predicted from all other points have
    /// mean `y_B - A^-1 alpha_B` and covariance `A^-1` (of *observations*: white noise
    /// included); each point gets its marginal. `groups[i]` names point `i`'s group (for
    /// example the bend sequence a row belongs to, so that a sequence is predicted without
    /// its own other bends, as a new webbing is). O(n^3) for the factor's inverse, then one
    /// small solve per group. Hyperparameters and normalisation stay those of the full fit
    /// (as [`GaussianProcess::refit`] without the group would keep them).
    pub fn loo_grouped(&self, groups: &[usize]) -> Result<Vec<(f64, f64)>, GpError> {
        let n = self.len();
        if groups.len() != n {
            return Err(GpError::Options(format!(
                "{} group labels for {n} training points",
                groups.len()
            )));
        }
        let cols = self.inverse_factor_columns();
        let kinv = |i: usize, j: usize| -> f64 {
            let (a, b) = (&cols[i], &cols[j]);
            (i.max(j)..n).map(|k| a[k] * b[k]).sum()
        };
        let mut members: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for (i, &g) in groups.iter().enumerate() {
            members.entry(g).or_default().push(i);
        }
        let mut out = vec![(f64::NAN, f64::NAN); n];
        for idx in members.values() {
            let b = idx.len();
            let a = Mat::<f64>::from_fn(b, b, |r, c| kinv(idx[r], idx[c]));
            let llt = a
                .llt(faer::Side::Lower)
                .map_err(|_| GpError::NotPositiveDefinite {
                    jitter: self.jitter_used,
                })?;
            let cov = llt.inverse();
            let alpha_b = Mat::<f64>::from_fn(b, 1, |r, _| self.alpha[idx[r]]);
            let shift = llt.solve(&alpha_b);
            for (r, &i) in idx.iter().enumerate() {
                let y_n = (self.y_raw[i] - self.y_mean) / self.y_std;
                out[i] = (
                    self.y_mean + self.y_std * (y_n - shift[(r, 0)]),
                    self.y_std * self.y_std * cov[(r, r)],
                );
            }
        }
        Ok(out)
    }

    /// The factor by which the Gaussian predictive intervals at `level` must be widened so
    /// that they cover the training targets' leave-one-group-out residuals at that level: the
    /// split-conformal quantile (rank `ceil((n + 1) level)`) of `|y_i - mean_-i| / sd_-i`
    /// over [`GaussianProcess::loo_grouped`], divided by the normal quantile
    /// `z_((1 + level) / 2)`. About 1 for a model whose intervals are right; above 1 where
    /// they are too narrow (e.g. a stationary noise level where the residual's spread varies).
    /// An interval `mean +- scale z sqrt(var + noise)` then covers a new observation
    /// exchangeable with the training groups with probability about `level`.
    pub fn conformal_scale(&self, level: f64, groups: &[usize]) -> Result<f64, GpError> {
        if !(level.is_finite() && level > 0.0 && level < 1.0) {
            return Err(GpError::Options(format!(
                "coverage level must lie in (0, 1), got {level}"
            )));
        }
        let mut z: Vec<f64> = self
            .loo_grouped(groups)?
            .iter()
            .zip(&self.y_raw)
            .map(|(&(m, v), &y)| (y - m).abs() / v.sqrt())
            .collect();
        let n = z.len();
        let rank = ((n + 1) as f64 * level).ceil() as usize;
        if rank > n {
            return Err(GpError::Options(format!(
                "{n} training points cannot calibrate a {level} interval (needs at least {})",
                (level / (1.0 - level)).ceil()
            )));
        }
        z.sort_by(f64::total_cmp);
        Ok(z[rank - 1] / normal_quantile(0.5 * (1.0 + level)))
    }

    /// Posterior mean and variance at `x` without gradients, `(mean, var)` in raw units: one
    /// kernel vector and one triangular solve, `var = k(x, x) - |L^-1 k*|^2` (about half the
    /// work of [`GaussianProcess::predict`]).
    pub fn predict_mean_var(&self, x: &[f64]) -> Result<(f64, f64), GpError> {
        self.check_point(x)?;
        let mut xn = vec![0.0; self.dim];
        self.normalise(x, &mut xn);
        let isa = simd::isa();
        let mut k = self.kernel_vector(&xn);
        let mean_n = simd::dot(isa, &k, &self.alpha);
        simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut k);
        let var_n = (self.cov.prior(&xn) - simd::dot(isa, &k, &k)).max(0.0);
        Ok((
            self.y_mean + self.y_std * mean_n,
            self.y_std * self.y_std * var_n,
        ))
    }

    /// A prediction in normalised units (mean, variance, their gradients) in raw units.
    fn to_raw(&self, mean_n: f64, var_n: f64, gm: &[f64], gv: &[f64]) -> Prediction {
        let s2 = self.y_std * self.y_std;
        Prediction {
            mean: self.y_mean + self.y_std * mean_n,
            variance: s2 * var_n,
            mean_grad: gm
                .iter()
                .zip(&self.x_std)
                .map(|(g, s)| self.y_std * g / s)
                .collect(),
            variance_grad: gv
                .iter()
                .zip(&self.x_std)
                .map(|(g, s)| s2 * g / s)
                .collect(),
        }
    }

    /// Posterior means along a line: `out[k] = m(x_k)`, `x_k` = `x` with input `dim` set to
    /// `x[dim] + k dt` (raw units), `k < out.len()`. The scaled RBF kernels evaluate the whole
    /// line by the recurrence of their exponential (about `m^2` ulp of the mean's round-off
    /// scale after `m` points; [`Self::mean_roundoff_scale`]); other kernels, or lines that
    /// recurrence declines, one [`Self::predict_mean`] per point.
    pub fn predict_mean_line(
        &self,
        x: &[f64],
        dim: usize,
        dt: f64,
        out: &mut [f64],
    ) -> Result<(), GpError> {
        super::check_line(x, self.dim, dim, dt)?;
        let mut xn = vec![0.0; self.dim];
        self.normalise(x, &mut xn);
        let dtn = dt / self.x_std[dim];
        if self
            .cov
            .line_sums(&self.inputs(), &xn, dim, dtn, &self.alpha_pad, out)
        {
            for o in out.iter_mut() {
                *o = self.y_mean + self.y_std * *o;
            }
            return Ok(());
        }
        let mut p = x.to_vec();
        for (k, o) in out.iter_mut().enumerate() {
            p[dim] = x[dim] + k as f64 * dt;
            *o = self.predict_mean(&p)?;
        }
        Ok(())
    }

    /// Posterior means at many points (row-major `m x dim`).
    pub fn predict_mean_batch(&self, x: &[f64]) -> Result<Vec<f64>, GpError> {
        if !x.len().is_multiple_of(self.dim) {
            return Err(GpError::ShapeMismatch {
                inputs: x.len(),
                dim: self.dim,
                targets: x.len() / self.dim,
            });
        }
        x.chunks(self.dim).map(|p| self.predict_mean(p)).collect()
    }

    /// Posterior mean vector and full covariance matrix at `m` points (row-major `m x dim`).
    pub fn predict_cov(&self, x: &[f64]) -> Result<(Vec<f64>, Mat<f64>), GpError> {
        if !x.len().is_multiple_of(self.dim) {
            return Err(GpError::ShapeMismatch {
                inputs: x.len(),
                dim: self.dim,
                targets: x.len() / self.dim,
            });
        }
        let m = x.len() / self.dim;
        let n = self.len();
        let pts: Vec<Vec<f64>> = x
            .chunks(self.dim)
            .map(|p| {
                let mut q = vec![0.0; self.dim];
                self.normalise(p, &mut q);
                q
            })
            .collect();
        let mut v = Mat::from_fn(n, m, |i, j| {
            self.cov
                .k(&pts[j], &self.x[i * self.dim..(i + 1) * self.dim])
        });
        let mean: Vec<f64> = (0..m)
            .map(|j| {
                self.y_mean + self.y_std * (0..n).map(|i| self.alpha[i] * v[(i, j)]).sum::<f64>()
            })
            .collect();
        let isa = simd::isa();
        for j in 0..m {
            simd::forward_packed(
                isa,
                &self.chol_rows,
                &self.chol_inv_diag,
                v.col_as_slice_mut(j),
            );
        }
        let s2 = self.y_std * self.y_std;
        let cov = Mat::from_fn(m, m, |a, b| {
            let prior = self.cov.k(&pts[a], &pts[b]);
            let vv: f64 = (0..n).map(|i| v[(i, a)] * v[(i, b)]).sum();
            s2 * (prior - vv)
        });
        Ok((mean, cov))
    }
}

/// Mean, variance and their input gradients at one point (original units).
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Posterior mean.
    pub mean: f64,
    /// Posterior variance (of the latent function plus any white-noise term's absence: the
    /// white kernel does not act between a test point and the training points).
    pub variance: f64,
    /// `d mean / d x`.
    pub mean_grad: Vec<f64>,
    /// `d variance / d x`.
    pub variance_grad: Vec<f64>,
}

impl Prediction {
    /// Posterior standard deviation.
    pub fn std(&self) -> f64 {
        self.variance.sqrt()
    }
}

/// The standard normal quantile `Phi^-1(p)` for `p` in (0, 1): Newton's method on the lower
/// tail `Phi(z) = erfc(-z / sqrt 2) / 2` (accurate relative to `p` there), the upper tail by
/// symmetry, `Phi^-1(p) = -Phi^-1(1 - p)`.
pub fn normal_quantile(p: f64) -> f64 {
    if p > 0.5 {
        return -normal_quantile(1.0 - p);
    }
    let mut z = 0.0f64;
    for _ in 0..200 {
        let cdf = 0.5 * libm::erfc(-z / std::f64::consts::SQRT_2);
        let pdf = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let step = (cdf - p) / pdf.max(f64::MIN_POSITIVE);
        // Damped far in the tail, where the density is tiny.
        z -= step.clamp(-1.0, 1.0);
        if step.abs() < 1e-15 * (1.0 + z.abs()) {
            break;
        }
    }
    z
}
