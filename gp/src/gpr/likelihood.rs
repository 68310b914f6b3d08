//! The log marginal likelihood and its gradient: the evaluator with its cached factorisation,
//! and the training data one fit shares. The kernel's own work (the Gram matrix and the
//! gradient's contraction) is its [`Covariance`] implementation.

use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, Par};

use super::*;
use crate::covariance::{Compiled, Covariance, Pairs};

/// Which evaluation the evaluator's factor holds, kept for its gradient.
pub(super) struct FactorCache {
    pub(super) theta: Vec<f64>,
    pub(super) neg_lml: f64,
    /// The evaluator's `inv` holds this factorisation's `K^-1`.
    pub(super) inverse: bool,
}

/// Log marginal likelihood of normalised data for one kernel, with gradient.
pub(super) struct Evaluator<'a> {
    pub(super) y: &'a [f64],
    pub(super) jitter: f64,
    pub(super) k: Mat<f64>,
    /// The inputs and the pairwise quantities the kernel keeps across evaluations.
    pub(super) pairs: Pairs<'a>,
    /// The factorisation of the last evaluation, and the theta it belongs to. A line search
    /// asks for the value at trial points and for the gradient only at the accepted one,
    /// which then reuses this factorisation.
    pub(super) fac: Factor,
    pub(super) cache: Option<FactorCache>,
    /// Work space of the gradient: `L^-1` and the lower triangle of `K^-1`.
    pub(super) inv: Inverse,
}

impl<'a> Evaluator<'a> {
    pub(super) fn new(x: &'a [f64], y: &'a [f64], dim: usize, jitter: f64) -> Self {
        let n = y.len();
        Self {
            y,
            jitter,
            k: Mat::zeros(n, n),
            pairs: Pairs::new(x, dim, &[], &[]),
            fac: Factor::new(n),
            cache: None,
            inv: Inverse::default(),
        }
    }

    /// The Gram matrix's lower triangle, by the kernel's [`Covariance`].
    pub(super) fn fill(&mut self, kernel: &Kernel) {
        Compiled::of(kernel).gram(&mut self.pairs, self.jitter, &mut self.k);
    }

    /// Factors the Gram matrix at `kernel` (reusing the last factorisation when `theta` is the
    /// same) and returns `-log p`; with `grad`, also `K^-1`. `None` if the Gram matrix is not
    /// positive definite.
    pub(super) fn factorise(&mut self, kernel: &Kernel, grad: bool) -> Option<f64> {
        let theta = kernel.theta();
        if !matches!(&self.cache, Some(c) if c.theta == theta) {
            self.cache = None;
            self.fill(kernel);
            let lml = self.fac.factor(&self.k, self.y)?;
            if !lml.is_finite() {
                return None;
            }
            self.cache = Some(FactorCache {
                theta,
                neg_lml: -lml,
                inverse: false,
            });
        }
        let cache = self.cache.as_mut()?;
        if grad && !cache.inverse {
            self.inv.compute(self.fac.l.as_ref());
            cache.inverse = true;
        }
        Some(cache.neg_lml)
    }

    /// `-log p` and its gradient; `None` if the Gram matrix is not positive definite. A call
    /// for the gradient at the `theta` of the previous call reuses its factorisation.
    pub(super) fn neg_lml(&mut self, kernel: &Kernel, grad: Option<&mut [f64]>) -> Option<f64> {
        let neg_lml = self.factorise(kernel, grad.is_some())?;
        let Some(grad) = grad else {
            return Some(neg_lml);
        };
        // d(-log p)/dtheta = -(1/2 alpha^T dK alpha - 1/2 tr(K^-1 dK)).
        Compiled::of(kernel).lml_gradient(
            &self.pairs,
            self.jitter,
            &self.k,
            self.fac.alpha.col_as_slice(0),
            &self.inv.kinv,
            grad,
        )?;
        for g in grad.iter_mut() {
            *g = -*g;
        }
        Some(neg_lml)
    }
}

/// `K^-1 = L^-T L^-1` from the Cholesky factor, in buffers kept across evaluations: the
/// triangular inverse `L^-1` and the lower-triangular product `L^-T L^-1` (LAPACK's `potri`:
/// `trtri` then `lauum`, `n^3/3` flops each). Only the lower triangle of `kinv` is written; the
/// gradient's traces read nothing else. This is the work `Llt::inverse` does, without its
/// fresh allocations and the mirroring of the upper triangle, which at `n = 238` cost as much
/// as the arithmetic.
pub(super) struct Inverse {
    pub(super) l_inv: Mat<f64>,
    pub(super) kinv: Mat<f64>,
}

impl Default for Inverse {
    fn default() -> Self {
        Self {
            l_inv: Mat::new(),
            kinv: Mat::new(),
        }
    }
}

impl Inverse {
    pub(super) fn compute(&mut self, l: faer::MatRef<'_, f64>) {
        use faer::linalg::matmul::triangular::{matmul, BlockStructure};
        let n = l.nrows();
        if self.kinv.nrows() != n {
            self.l_inv = Mat::zeros(n, n);
            self.kinv = Mat::zeros(n, n);
        }
        faer::linalg::triangular_inverse::invert_lower_triangular(self.l_inv.as_mut(), l, Par::Seq);
        matmul(
            self.kinv.as_mut(),
            BlockStructure::TriangularLower,
            faer::Accum::Replace,
            self.l_inv.transpose(),
            BlockStructure::TriangularUpper,
            self.l_inv.as_ref(),
            BlockStructure::TriangularLower,
            1.0,
            Par::Seq,
        );
    }
}

/// The Cholesky factorisation `K = L L^T` of a Gram matrix, `alpha = K^-1 y` and
/// `log p = -1/2 y^T alpha - sum_i ln L_ii - n/2 ln(2 pi)`, in buffers kept across evaluations
/// (at `n = 238` a fresh factor's allocation and zeroing cost a sixth of the factorisation).
pub(super) struct Factor {
    /// `L` in the lower triangle; the strict upper triangle stays zero.
    pub(super) l: Mat<f64>,
    /// `alpha`, `n x 1`.
    pub(super) alpha: Mat<f64>,
    pub(super) mem: faer::dyn_stack::MemBuffer,
}

impl Factor {
    pub(super) fn new(n: usize) -> Self {
        use faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch;
        Self {
            l: Mat::zeros(n, n),
            alpha: Mat::zeros(n, 1),
            mem: faer::dyn_stack::MemBuffer::new(cholesky_in_place_scratch::<f64>(
                n,
                Par::Seq,
                Default::default(),
            )),
        }
    }

    /// Factors the lower triangle of `k` and solves for `alpha`; returns `log p`, or `None` if
    /// `k` is not positive definite (numerically).
    pub(super) fn factor(&mut self, k: &Mat<f64>, y: &[f64]) -> Option<f64> {
        use faer::linalg::cholesky::llt::factor::cholesky_in_place;
        use faer::linalg::triangular_solve::solve_upper_triangular_in_place;
        let n = y.len();
        for j in 0..n {
            self.l.col_as_slice_mut(j)[j..].copy_from_slice(&k.col_as_slice(j)[j..]);
        }
        cholesky_in_place(
            self.l.as_mut(),
            Default::default(),
            Par::Seq,
            faer::dyn_stack::MemStack::new(&mut self.mem),
            Default::default(),
        )
        .ok()?;
        self.alpha.col_as_slice_mut(0).copy_from_slice(y);
        solve_lower_triangular_in_place(self.l.as_ref(), self.alpha.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.l.transpose(), self.alpha.as_mut(), Par::Seq);
        let alpha = self.alpha.col_as_slice(0);
        let data_fit: f64 = (0..n).map(|i| y[i] * alpha[i]).sum();
        let log_det: f64 = (0..n).map(|i| self.l[(i, i)].ln()).sum();
        Some(-0.5 * data_fit - log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln())
    }
}

/// The normalised training data of one fit, shared by its restarts: inputs (`n x dim`,
/// row-major), targets, and the squared distances of the [`ScaledRbf`](crate::covariance::ScaledRbf)
/// kernel (each empty if the kernel does not use it).
pub(super) struct Data<'a> {
    pub(super) x: &'a [f64],
    pub(super) y: &'a [f64],
    pub(super) dim: usize,
    pub(super) r2: &'a [f64],
    /// Per-dimension squared differences of the ARD fast path (empty if the kernel has none).
    pub(super) d2: &'a [f64],
}

impl<'a> Data<'a> {
    pub(super) fn evaluator(&self, jitter: f64) -> Evaluator<'a> {
        let mut ev = Evaluator::new(self.x, self.y, self.dim, jitter);
        ev.pairs = Pairs::new(self.x, self.dim, self.r2, self.d2);
        ev
    }
}
