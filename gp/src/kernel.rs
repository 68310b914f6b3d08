//! Covariance functions with hyperparameters in log space.
//!
//! Every hyperparameter `h` is optimised as `theta = ln h` inside `[ln lo, ln hi]` unless it is
//! fixed. A kernel evaluates `k(a, b)` together with `dk/dtheta` (all free log-hyperparameters,
//! in the order of [`Kernel::theta`]) and `dk/da` (for the controller's prediction gradients).
//!
//! | kernel | `k(a, b)` | `dk/d ln h` |
//! |---|---|---|
//! | `Constant { variance: s2 }` | `s2` | `s2` |
//! | `Rbf { length_scale: l }` | `exp(-|a-b|^2 / (2 l^2))` | `k |a-b|^2 / l^2` |
//! | `Ard { length_scales: l_d }` | `exp(-sum_d (a_d-b_d)^2 / (2 l_d^2))` | `k (a_d-b_d)^2 / l_d^2` |
//! | `White { noise: s2n }` | `s2n [a and b are the same training point]` | `k` |
//! | `Sum(k1, k2)` | `k1 + k2` | `(g1, g2)` |
//! | `Product(k1, k2)` | `k1 k2` | `(g1 k2, k1 g2)` |

use serde::{Deserialize, Serialize};

/// One positive hyperparameter with its bounds and a fixed flag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hyper {
    /// Current value (> 0).
    pub value: f64,
    /// Bounds `(lo, hi)` of the value, `0 < lo <= hi`.
    pub bounds: (f64, f64),
    /// If true, the optimiser leaves it alone.
    pub fixed: bool,
}

impl Hyper {
    /// A free hyperparameter with the given value and bounds.
    pub fn new(value: f64, lo: f64, hi: f64) -> Self {
        Self {
            value,
            bounds: (lo, hi),
            fixed: false,
        }
    }

    /// A fixed hyperparameter.
    pub fn fixed(value: f64) -> Self {
        Self {
            value,
            bounds: (value, value),
            fixed: true,
        }
    }
}

/// A covariance function.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    /// Constant `sigma_f^2`.
    Constant {
        /// The signal variance.
        variance: Hyper,
    },
    /// Isotropic squared exponential with one length scale.
    Rbf {
        /// The length scale.
        length_scale: Hyper,
    },
    /// Squared exponential with one length scale per input (automatic relevance determination).
    Ard {
        /// Length scale of every input dimension.
        length_scales: Vec<Hyper>,
    },
    /// Independent noise on the training targets.
    White {
        /// The noise variance.
        noise: Hyper,
    },
    /// Sum of two kernels.
    Sum(Box<Kernel>, Box<Kernel>),
    /// Product of two kernels.
    Product(Box<Kernel>, Box<Kernel>),
}

impl Kernel {
    /// `variance * RBF(length) + White(noise)`, the paper's kernel with a noise term.
    pub fn constant_rbf_white(variance: Hyper, length: Hyper, noise: Hyper) -> Self {
        Kernel::Sum(
            Box::new(Kernel::Product(
                Box::new(Kernel::Constant { variance }),
                Box::new(Kernel::Rbf {
                    length_scale: length,
                }),
            )),
            Box::new(Kernel::White { noise }),
        )
    }

    fn hypers(&self, out: &mut Vec<Hyper>) {
        match self {
            Kernel::Constant { variance: h }
            | Kernel::Rbf { length_scale: h }
            | Kernel::White { noise: h } => out.push(*h),
            Kernel::Ard { length_scales } => out.extend(length_scales.iter().copied()),
            Kernel::Sum(a, b) | Kernel::Product(a, b) => {
                a.hypers(out);
                b.hypers(out);
            }
        }
    }

    fn hypers_mut(&mut self, f: &mut impl FnMut(&mut Hyper)) {
        match self {
            Kernel::Constant { variance: h }
            | Kernel::Rbf { length_scale: h }
            | Kernel::White { noise: h } => f(h),
            Kernel::Ard { length_scales } => length_scales.iter_mut().for_each(f),
            Kernel::Sum(a, b) | Kernel::Product(a, b) => {
                a.hypers_mut(f);
                b.hypers_mut(f);
            }
        }
    }

    /// All hyperparameters in order (fixed ones included).
    pub fn hyperparameters(&self) -> Vec<Hyper> {
        let mut v = Vec::new();
        self.hypers(&mut v);
        v
    }

    /// Log of the free hyperparameters.
    pub fn theta(&self) -> Vec<f64> {
        self.hyperparameters()
            .iter()
            .filter(|h| !h.fixed)
            .map(|h| h.value.ln())
            .collect()
    }

    /// Log-bounds of the free hyperparameters.
    pub fn log_bounds(&self) -> Vec<(f64, f64)> {
        self.hyperparameters()
            .iter()
            .filter(|h| !h.fixed)
            .map(|h| (h.bounds.0.ln(), h.bounds.1.ln()))
            .collect()
    }

    /// Sets the free hyperparameters from their logs, in the order of [`Kernel::theta`]; a
    /// `theta` of another length is an error and changes nothing.
    pub fn set_theta(&mut self, theta: &[f64]) -> Result<(), crate::GpError> {
        if theta.len() != self.n_free() {
            return Err(crate::GpError::Options(format!(
                "theta has {} entries, the kernel {} free hyperparameters",
                theta.len(),
                self.n_free()
            )));
        }
        let mut it = theta.iter();
        self.hypers_mut(&mut |h| {
            if !h.fixed {
                if let Some(v) = it.next() {
                    h.value = v.exp();
                }
            }
        });
        Ok(())
    }

    /// Number of free hyperparameters (no allocation: it is called in the Gram loop).
    pub fn n_free(&self) -> usize {
        match self {
            Kernel::Constant { variance: h }
            | Kernel::Rbf { length_scale: h }
            | Kernel::White { noise: h } => usize::from(!h.fixed),
            Kernel::Ard { length_scales } => length_scales.iter().filter(|h| !h.fixed).count(),
            Kernel::Sum(a, b) | Kernel::Product(a, b) => a.n_free() + b.n_free(),
        }
    }

    /// Input dimension the kernel requires, if it fixes one (ARD).
    pub fn input_dim(&self) -> Option<usize> {
        match self {
            Kernel::Ard { length_scales } => Some(length_scales.len()),
            Kernel::Sum(a, b) | Kernel::Product(a, b) => a.input_dim().or_else(|| b.input_dim()),
            _ => None,
        }
    }

    /// `k(a, b)`; `same` says whether `a` and `b` are the same training point (white noise).
    #[inline]
    pub fn eval(&self, a: &[f64], b: &[f64], same: bool) -> f64 {
        match self {
            Kernel::Constant { variance } => variance.value,
            Kernel::Rbf { length_scale } => {
                let l = length_scale.value;
                (-0.5 * sq_dist(a, b) / (l * l)).exp()
            }
            Kernel::Ard { length_scales } => {
                let mut s = 0.0;
                for ((x, y), l) in a.iter().zip(b).zip(length_scales) {
                    let d = (x - y) / l.value;
                    s += d * d;
                }
                (-0.5 * s).exp()
            }
            Kernel::White { noise } => {
                if same {
                    noise.value
                } else {
                    0.0
                }
            }
            Kernel::Sum(k1, k2) => k1.eval(a, b, same) + k2.eval(a, b, same),
            Kernel::Product(k1, k2) => k1.eval(a, b, same) * k2.eval(a, b, same),
        }
    }

    /// `k(a, b)` and `dk / dtheta` written into `grad` (length `n_free()`).
    pub fn eval_grad(&self, a: &[f64], b: &[f64], same: bool, grad: &mut [f64]) -> f64 {
        match self {
            Kernel::Constant { variance } => {
                if !variance.fixed {
                    grad[0] = variance.value;
                }
                variance.value
            }
            Kernel::Rbf { length_scale } => {
                let l = length_scale.value;
                let r2 = sq_dist(a, b) / (l * l);
                let k = (-0.5 * r2).exp();
                if !length_scale.fixed {
                    grad[0] = k * r2;
                }
                k
            }
            Kernel::Ard { length_scales } => {
                let k = self.eval(a, b, same);
                let mut j = 0;
                for ((x, y), l) in a.iter().zip(b).zip(length_scales) {
                    if !l.fixed {
                        let d = (x - y) / l.value;
                        grad[j] = k * d * d;
                        j += 1;
                    }
                }
                k
            }
            Kernel::White { noise } => {
                let k = if same { noise.value } else { 0.0 };
                if !noise.fixed {
                    grad[0] = k;
                }
                k
            }
            Kernel::Sum(k1, k2) => {
                let n1 = k1.n_free();
                let (g1, g2) = grad.split_at_mut(n1);
                k1.eval_grad(a, b, same, g1) + k2.eval_grad(a, b, same, g2)
            }
            Kernel::Product(k1, k2) => {
                let n1 = k1.n_free();
                let (g1, g2) = grad.split_at_mut(n1);
                let v1 = k1.eval_grad(a, b, same, g1);
                let v2 = k2.eval_grad(a, b, same, g2);
                g1.iter_mut().for_each(|g| *g *= v2);
                g2.iter_mut().for_each(|g| *g *= v1);
                v1 * v2
            }
        }
    }

    /// `dk(a, b) / da` added into `out` times `scale` (`a` a test point, never "same").
    pub fn add_grad_input(&self, a: &[f64], b: &[f64], scale: f64, out: &mut [f64]) {
        match self {
            Kernel::Constant { .. } | Kernel::White { .. } => {}
            Kernel::Rbf { length_scale } => {
                let l2 = length_scale.value * length_scale.value;
                let k = (-0.5 * sq_dist(a, b) / l2).exp();
                for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
                    *o -= scale * k * (x - y) / l2;
                }
            }
            Kernel::Ard { length_scales } => {
                let k = self.eval(a, b, false);
                for (((o, x), y), l) in out.iter_mut().zip(a).zip(b).zip(length_scales) {
                    *o -= scale * k * (x - y) / (l.value * l.value);
                }
            }
            Kernel::Sum(k1, k2) => {
                k1.add_grad_input(a, b, scale, out);
                k2.add_grad_input(a, b, scale, out);
            }
            Kernel::Product(k1, k2) => {
                let v1 = k1.eval(a, b, false);
                let v2 = k2.eval(a, b, false);
                k1.add_grad_input(a, b, scale * v2, out);
                k2.add_grad_input(a, b, scale * v1, out);
            }
        }
    }

    /// Checks values against bounds; an error names the offending hyperparameter by index.
    pub fn validate(&self) -> Result<(), String> {
        for (i, h) in self.hyperparameters().iter().enumerate() {
            let (lo, hi) = h.bounds;
            if !(h.value.is_finite() && h.value > 0.0) {
                return Err(format!(
                    "hyperparameter {i}: value {} must be positive and finite",
                    h.value
                ));
            }
            let bounds_ok = lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi;
            if !h.fixed && !bounds_ok {
                return Err(format!(
                    "hyperparameter {i}: bounds ({lo}, {hi}) must satisfy 0 < lo <= hi"
                ));
            }
        }
        Ok(())
    }
}

/// Squared Euclidean distance.
#[inline]
pub fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kernels() -> Vec<Kernel> {
        vec![
            Kernel::constant_rbf_white(
                Hyper::new(1.3, 1e-3, 1e3),
                Hyper::new(0.7, 1e-2, 1e2),
                Hyper::new(1e-2, 1e-8, 1.0),
            ),
            Kernel::Product(
                Box::new(Kernel::Constant {
                    variance: Hyper::new(0.4, 1e-3, 1e3),
                }),
                Box::new(Kernel::Ard {
                    length_scales: vec![Hyper::new(0.5, 1e-2, 1e2), Hyper::fixed(2.0)],
                }),
            ),
        ]
    }

    #[test]
    fn theta_gradient_matches_finite_differences() {
        let a = [0.3, -0.2];
        let b = [0.1, 0.5];
        for k in kernels() {
            for same in [false, true] {
                let mut g = vec![0.0; k.n_free()];
                k.eval_grad(&a, &b, same, &mut g);
                let th = k.theta();
                for j in 0..th.len() {
                    let h = 1e-6;
                    let f = |d: f64| {
                        let mut kk = k.clone();
                        let mut t = th.clone();
                        t[j] += d;
                        kk.set_theta(&t).unwrap();
                        kk.eval(&a, &b, same)
                    };
                    let fd = (f(h) - f(-h)) / (2.0 * h);
                    assert!((g[j] - fd).abs() < 1e-8, "{j}: {} vs {fd}", g[j]);
                }
            }
        }
    }

    #[test]
    fn input_gradient_matches_finite_differences() {
        let a = [0.3, -0.2];
        let b = [0.1, 0.5];
        for k in kernels() {
            let mut g = vec![0.0; 2];
            k.add_grad_input(&a, &b, 1.0, &mut g);
            for d in 0..2 {
                let h = 1e-6;
                let mut ap = a;
                ap[d] += h;
                let mut am = a;
                am[d] -= h;
                let fd = (k.eval(&ap, &b, false) - k.eval(&am, &b, false)) / (2.0 * h);
                assert!((g[d] - fd).abs() < 1e-8, "{d}: {} vs {fd}", g[d]);
            }
        }
    }
}
