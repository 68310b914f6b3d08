//! Prediction: posterior mean, variance and their input gradients, one point or a batch, on
//! the isotropic fast path or through the kernel tree.

use faer::Mat;

use super::*;

impl GaussianProcess {
    /// The isotropic fast path: `sum_i alpha_i s2 exp(-|x - x_i|^2 / (2 l^2))` over normalised
    /// inputs ([`simd::rbf_sums`]), and, with `grad`, its gradient
    /// `-sum_i alpha_i k_i (x - x_i) / l^2` written into `grad` (length `dim <= 8`).
    fn iso_sum(&self, s2: f64, l2: f64, xn: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let mut g = [0.0; 8];
        let m = simd::rbf_sums(
            simd::isa(),
            self.columns(),
            xn,
            -0.5 / l2,
            &self.alpha_pad,
            grad.is_some(),
            &mut g,
        );
        if let Some(out) = grad {
            for (o, gd) in out.iter_mut().zip(g) {
                *o = -s2 * gd / l2;
            }
        }
        s2 * m
    }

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
            .map(|(a, xi)| (a * self.kernel.eval(&xn, xi, false)).abs())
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
        let mut m = 0.0;
        if let Some((s2, l2)) = self.iso.filter(|_| self.dim <= 8) {
            m = self.iso_sum(s2, l2, xn, None);
        } else {
            for (a, xi) in self.alpha.iter().zip(self.x.chunks_exact(self.dim)) {
                m += a * self.kernel.eval(xn, xi, false);
            }
        }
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
        let mut m = 0.0;
        if let Some((s2, l2)) = self.iso.filter(|_| self.dim <= 8) {
            m = self.iso_sum(s2, l2, xn, Some(g));
        } else {
            for (a, xi) in self.alpha.iter().zip(self.x.chunks_exact(self.dim)) {
                m += a * self.kernel.eval(xn, xi, false);
                self.kernel.add_grad_input(xn, xi, *a, g);
            }
        }
        for ((o, gi), s) in grad.iter_mut().zip(g.iter()).zip(&self.x_std) {
            *o = self.y_std * gi / s;
        }
        Ok(self.y_mean + self.y_std * m)
    }

    /// Posterior mean and variance at `x`, with their gradients with respect to `x`:
    /// `var(x) = k(x, x) - k*' K^-1 k*` through `v = L^-1 k*`, and
    /// `dvar/dx = -2 (K^-1 k*)' dk*/dx`.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        self.check_point(x)?;
        if let Some((s2, l2)) = self.iso.filter(|_| self.dim <= 8) {
            return Ok(self.predict_iso(s2, l2, x));
        }
        let n = self.len();
        let mut xn = vec![0.0; self.dim];
        self.normalise(x, &mut xn);
        let mut ks = self.kernel_vector(&xn);
        let mean_n: f64 = (0..n).map(|i| self.alpha[i] * ks[i]).sum();
        // Gradient of the mean.
        let mut gm = vec![0.0; self.dim];
        for i in 0..n {
            self.kernel.add_grad_input(
                &xn,
                &self.x[i * self.dim..(i + 1) * self.dim],
                self.alpha[i],
                &mut gm,
            );
        }
        // v = L^-1 k*, w = L^-T v = K^-1 k*.
        let isa = simd::isa();
        simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut ks);
        let vv: f64 = ks.iter().map(|v| v * v).sum();
        let prior = self.kernel.eval(&xn, &xn, false);
        let var_n = (prior - vv).max(0.0);
        simd::backward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut ks);
        let mut gv = vec![0.0; self.dim];
        for i in 0..n {
            self.kernel.add_grad_input(
                &xn,
                &self.x[i * self.dim..(i + 1) * self.dim],
                -2.0 * ks[i],
                &mut gv,
            );
        }
        Ok(self.to_raw(mean_n, var_n, &gm, &gv))
    }

    /// The prior variance `k(x, x)` of the latent function in raw units (white noise
    /// excluded), an upper bound of the posterior variance; every kernel of this crate is
    /// stationary, so it is the same at every `x`.
    pub fn prior_variance(&self) -> f64 {
        let z = vec![0.0; self.dim];
        self.y_std * self.y_std * self.kernel.eval(&z, &z, false)
    }

    /// Posterior mean and variance at `x` without gradients, `(mean, var)` in raw units: one
    /// kernel vector and one triangular solve, `var = k(x, x) - |L^-1 k*|^2` (about half the
    /// work of [`GaussianProcess::predict`]).
    pub fn predict_mean_var(&self, x: &[f64]) -> Result<(f64, f64), GpError> {
        self.check_point(x)?;
        let mut xn = vec![0.0; self.dim];
        self.normalise(x, &mut xn);
        let (mean_n, var_n) = if let Some((s2, l2)) = self.iso.filter(|_| self.dim <= 8) {
            let isa = simd::isa();
            let mut k = vec![0.0; self.alpha_pad.len()];
            simd::rbf_vector(isa, self.columns(), &xn, -0.5 / l2, s2, &mut k);
            k.truncate(self.len());
            let mean_n = simd::dot(isa, &k, &self.alpha);
            simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut k);
            (mean_n, (s2 - simd::dot(isa, &k, &k)).max(0.0))
        } else {
            let mut ks = self.kernel_vector(&xn);
            let mean_n: f64 = self.alpha.iter().zip(&ks).map(|(a, k)| a * k).sum();
            simd::forward_packed(simd::isa(), &self.chol_rows, &self.chol_inv_diag, &mut ks);
            let vv: f64 = ks.iter().map(|v| v * v).sum();
            (mean_n, (self.kernel.eval(&xn, &xn, false) - vv).max(0.0))
        };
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

    /// [`GaussianProcess::predict`] for the isotropic kernel: the kernel vector with the
    /// vectorised exp, and the two triangular solves over the rows of the packed factor (dot
    /// products forward, scaled subtractions backward).
    fn predict_iso(&self, s2: f64, l2: f64, x: &[f64]) -> Prediction {
        let n = self.len();
        let dim = self.dim;
        let mut xn = vec![0.0; dim];
        self.normalise(x, &mut xn);
        // k*_i = s2 exp(-|x - x_i|^2 / (2 l^2)).
        let isa = simd::isa();
        let mut k = vec![0.0; self.alpha_pad.len()];
        simd::rbf_vector(isa, self.columns(), &xn, -0.5 / l2, s2, &mut k);
        k.truncate(n);
        let mean_n = simd::dot(isa, &k, &self.alpha);
        // v = L^-1 k*, then w = L^-T v = K^-1 k*, both by rows of the packed factor.
        let mut v = k.clone();
        simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut v);
        let vv = simd::dot(isa, &v, &v);
        let var_n = (s2 - vv).max(0.0);
        let mut w = v;
        simd::backward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut w);
        // Gradients: dk*_i/dx = -k*_i (x - x_i) / l^2.
        let mut gm = vec![0.0; dim];
        let mut gv = vec![0.0; dim];
        for i in 0..n {
            let xi = &self.x[i * dim..(i + 1) * dim];
            let a = k[i] / l2;
            for d in 0..dim {
                let diff = xn[d] - xi[d];
                gm[d] -= self.alpha[i] * a * diff;
                gv[d] += 2.0 * w[i] * a * diff;
            }
        }
        self.to_raw(mean_n, var_n, &gm, &gv)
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
            self.kernel
                .eval(&pts[j], &self.x[i * self.dim..(i + 1) * self.dim], false)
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
            let prior = self.kernel.eval(&pts[a], &pts[b], false);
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
