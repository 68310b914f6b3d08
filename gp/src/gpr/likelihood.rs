//! The log marginal likelihood and its gradient: the fast-path kernels as plain numbers, the
//! evaluator with its cached factorisation, and the training data one fit shares.

use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, Par};

use super::*;

/// The kernels with a fast path, as plain numbers: `s2 exp(-1/2 sum_d (x_d - x'_d)^2 / l_d^2)
/// (+ n2 delta)` with one length scale for every input (isotropic, the paper's) or one per
/// input (ARD).
#[derive(Debug, Clone)]
pub(super) struct Rbf {
    pub(super) variance: Hyper,
    pub(super) lengths: Vec<Hyper>,
    pub(super) noise: Option<Hyper>,
    pub(super) ard: bool,
}

impl Rbf {
    pub(super) fn of(kernel: &Kernel) -> Option<Self> {
        if let Some(iso) = kernel.as_iso_rbf() {
            return Some(Self {
                variance: iso.variance,
                lengths: vec![iso.length],
                noise: iso.noise,
                ard: false,
            });
        }
        kernel.as_ard_rbf().map(|a| Self {
            variance: a.variance,
            lengths: a.lengths,
            noise: a.noise,
            ard: true,
        })
    }

    /// The Gram diagonal's addition to `s2 E`: the noise and the jitter.
    pub(super) fn diag(&self, jitter: f64) -> f64 {
        self.noise.map_or(0.0, |h| h.value) + jitter
    }
}

/// The `(1/2 alpha^T M alpha, 1/2 tr(K^-1 M))` pairs of an [`Rbf`] kernel's gradient, `M` its
/// Gram derivative by the variance, each free length scale and the noise (up to the factors
/// `1 / l^2` and `n2`).
pub(super) struct RbfTraces {
    pub(super) variance: (f64, f64),
    pub(super) lengths: Vec<(f64, f64)>,
    pub(super) noise: (f64, f64),
}

/// Which evaluation the evaluator's factor holds, kept for its gradient.
pub(super) struct FactorCache {
    pub(super) theta: Vec<f64>,
    pub(super) neg_lml: f64,
    /// The generic path's Gram gradients were filled at this theta.
    pub(super) dk: bool,
    /// The evaluator's `inv` holds this factorisation's `K^-1`.
    pub(super) inverse: bool,
}

/// Log marginal likelihood of normalised data for one kernel, with gradient.
pub(super) struct Evaluator<'a> {
    pub(super) x: &'a [f64],
    pub(super) y: &'a [f64],
    pub(super) dim: usize,
    pub(super) jitter: f64,
    pub(super) k: Mat<f64>,
    /// Gram-matrix gradients of the generic path (allocated on first use).
    pub(super) dk: Vec<Mat<f64>>,
    pub(super) n_free: usize,
    /// Squared distances (`n x n`, column-major, symmetric) for the isotropic fast path: made
    /// on first use, or shared by the restarts of one fit.
    pub(super) r2: std::borrow::Cow<'a, [f64]>,
    /// Per-dimension squared differences (`dim` blocks of `n x n`, column-major) for the ARD
    /// fast path, made on first use or shared like `r2`; and a column of weighted sums.
    pub(super) d2: std::borrow::Cow<'a, [f64]>,
    pub(super) w: Vec<f64>,
    /// The factorisation of the last evaluation, and the theta it belongs to. A line search
    /// asks for the value at trial points and for the gradient only at the accepted one,
    /// which then reuses this factorisation.
    pub(super) fac: Factor,
    pub(super) cache: Option<FactorCache>,
    /// Work space of the gradient: `L^-1` and the lower triangle of `K^-1`.
    pub(super) inv: Inverse,
}

impl<'a> Evaluator<'a> {
    pub(super) fn new(x: &'a [f64], y: &'a [f64], dim: usize, jitter: f64, n_free: usize) -> Self {
        let n = y.len();
        Self {
            x,
            y,
            dim,
            jitter,
            k: Mat::zeros(n, n),
            dk: Vec::new(),
            n_free,
            r2: std::borrow::Cow::Owned(Vec::new()),
            d2: std::borrow::Cow::Owned(Vec::new()),
            w: Vec::new(),
            fac: Factor::new(n),
            cache: None,
            inv: Inverse::default(),
        }
    }

    /// The evaluator with the squared distances `r2` ([`sq_dists`]) and per-dimension squared
    /// differences `d2` ([`sq_diffs`]) of its inputs, either may be empty (made on first use).
    pub(super) fn with_distances(mut self, r2: &'a [f64], d2: &'a [f64]) -> Self {
        self.r2 = std::borrow::Cow::Borrowed(r2);
        self.d2 = std::borrow::Cow::Borrowed(d2);
        self
    }

    pub(super) fn row(&self, i: usize) -> &[f64] {
        &self.x[i * self.dim..(i + 1) * self.dim]
    }

    /// Fills the Gram matrix (lower triangle mirrored) if `values`, and its theta-gradients if
    /// `grads`, in one pass over the pairs.
    pub(super) fn gram(&mut self, kernel: &Kernel, values: bool, grads: bool) {
        let n = self.y.len();
        if grads && self.dk.len() < self.n_free {
            self.dk = (0..self.n_free).map(|_| Mat::zeros(n, n)).collect();
        }
        let m = kernel.n_free();
        let mut g = vec![0.0; m];
        for j in 0..n {
            for i in j..n {
                let v = if grads {
                    let v = kernel.eval_grad(self.row(i), self.row(j), i == j, &mut g);
                    for (p, gp) in g.iter().enumerate() {
                        self.dk[p][(i, j)] = *gp;
                    }
                    v
                } else {
                    kernel.eval(self.row(i), self.row(j), i == j)
                };
                if values {
                    self.k[(i, j)] = v;
                    self.k[(j, i)] = v;
                }
            }
            if values {
                self.k[(j, j)] += self.jitter;
            }
        }
    }

    /// Fast Gram matrix of an [`Rbf`] kernel from the squared distances (isotropic, scaled by
    /// `1 / l^2`) or the per-dimension squared differences weighted by `1 / l_d^2` (ARD, summed
    /// per column), then `s2 exp(-r / 2)` with the CPU's widest vectors. Only the lower triangle
    /// is needed (the factorisation and the gradient read nothing else); each column starts a
    /// few rows above the diagonal where that makes its length a multiple of the vector width
    /// (the upper triangle is never read), so only the first columns have a scalar tail.
    pub(super) fn gram_rbf(&mut self, rbf: &Rbf) {
        let n = self.y.len();
        if !rbf.ard && self.r2.is_empty() {
            self.r2 = std::borrow::Cow::Owned(sq_dists(self.x, self.dim));
        }
        if rbf.ard && self.d2.is_empty() {
            self.d2 = std::borrow::Cow::Owned(sq_diffs(self.x, self.dim));
        }
        let inv_l2: Vec<f64> = rbf
            .lengths
            .iter()
            .map(|h| 1.0 / (h.value * h.value))
            .collect();
        let s2 = rbf.variance.value;
        let diag = rbf.diag(self.jitter);
        self.w.resize(n, 0.0);
        let isa = simd::isa();
        for j in 0..n {
            let start = n.saturating_sub((n - j).div_ceil(simd::PAD) * simd::PAD);
            let (c, r) = if rbf.ard {
                let w = &mut self.w[start..n];
                w.fill(0.0);
                for (d, c) in inv_l2.iter().enumerate() {
                    let col = &self.d2[(d * n + j) * n + start..(d * n + j + 1) * n];
                    for (wi, di) in w.iter_mut().zip(col) {
                        *wi += c * di;
                    }
                }
                (-0.5, &self.w[start..n])
            } else {
                let l = rbf.lengths[0].value;
                (-0.5 / (l * l), &self.r2[j * n + start..(j + 1) * n])
            };
            let col = &mut self.k.col_as_slice_mut(j)[start..];
            simd::scaled_exp_flush(isa, c, s2, r, col);
            col[j - start] += diag;
        }
    }

    /// The Gram matrix's lower triangle (by the [`Rbf`] fast path where the kernel allows),
    /// and with `grad` the generic path's theta-gradients.
    pub(super) fn fill(&mut self, kernel: &Kernel, grad: bool) {
        match Rbf::of(kernel) {
            Some(rbf) => self.gram_rbf(&rbf),
            None => self.gram(kernel, true, grad),
        }
    }

    /// Factors the Gram matrix at `kernel` (reusing the last factorisation when `theta` is the
    /// same) and returns `-log p`; with `grad`, also `K^-1` and the generic path's Gram
    /// gradients. `None` if the Gram matrix is not positive definite.
    pub(super) fn factorise(&mut self, kernel: &Kernel, grad: bool) -> Option<f64> {
        let generic = Rbf::of(kernel).is_none();
        let theta = kernel.theta();
        if matches!(&self.cache, Some(c) if c.theta == theta) {
            // The value was asked for here first: the generic path's Gram gradients are all
            // the gradient still needs (the factorisation stays).
            if grad && generic && !self.cache.as_ref().is_some_and(|c| c.dk) {
                self.gram(kernel, false, true);
                if let Some(c) = self.cache.as_mut() {
                    c.dk = true;
                }
            }
        } else {
            self.cache = None;
            self.fill(kernel, grad);
            let lml = self.fac.factor(&self.k, self.y)?;
            if !lml.is_finite() {
                return None;
            }
            self.cache = Some(FactorCache {
                theta,
                neg_lml: -lml,
                dk: grad && generic,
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

    /// Halves of the likelihood gradient's two terms for the isotropic or ARD kernel, from the
    /// last factorisation and its `K^-1`: for `M` = `s2 E`, `s2 E o R^2` and `I` (`E` the
    /// kernel's exponential, `R^2` the squared distances `r2`, `n x n` column-major: all of
    /// them for the isotropic kernel, one dimension's for ARD), the pair
    /// `(1/2 alpha^T M alpha, 1/2 tr(K^-1 M))`, summed over the lower triangle. `s2 E` is read
    /// off the Gram matrix as `K - diag I`.
    pub(super) fn rbf_traces(&self, diag: f64, r2: &[f64]) -> [(f64, f64); 3] {
        let n = self.y.len();
        let alpha = self.fac.alpha.col_as_slice(0);
        let kinv = &self.inv.kinv;
        let isa = simd::isa();
        let (mut ds, mut ts, mut dl, mut tl, mut dn, mut tn) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for j in 0..n {
            let aj = alpha[j];
            let pjj = kinv[(j, j)];
            let se = self.k[(j, j)] - diag;
            ds += 0.5 * aj * aj * se;
            ts += 0.5 * pjj * se;
            dn += 0.5 * aj * aj;
            tn += 0.5 * pjj;
            let below = j + 1..n;
            let [a, t, ar, tr] = simd::trace_sums(
                isa,
                &alpha[below.clone()],
                &kinv.col_as_slice(j)[below.clone()],
                &self.k.col_as_slice(j)[below.clone()],
                &r2[j * n + j + 1..(j + 1) * n],
            );
            ds += aj * a;
            ts += t;
            dl += aj * ar;
            tl += tr;
        }
        [(ds, ts), (dl, tl), (dn, tn)]
    }

    /// The [`rbf_traces`](Self::rbf_traces) pairs of an [`Rbf`] kernel whose Gram matrix this
    /// factorisation holds, with `diag` its diagonal's addition: the variance's, one per free
    /// length scale (over all squared distances for the isotropic kernel, over its
    /// dimension's for ARD), and the noise's.
    pub(super) fn rbf_gradient_traces(&self, rbf: &Rbf, diag: f64) -> Option<RbfTraces> {
        let nn = self.y.len() * self.y.len();
        let mut shared = None;
        let mut lengths = Vec::with_capacity(rbf.lengths.len());
        for (d, h) in rbf.lengths.iter().enumerate() {
            if h.fixed && shared.is_some() {
                continue;
            }
            let r2 = if rbf.ard {
                &self.d2[d * nn..(d + 1) * nn]
            } else {
                &self.r2[..]
            };
            let [v, l, noise] = self.rbf_traces(diag, r2);
            shared.get_or_insert((v, noise));
            if !h.fixed {
                lengths.push(l);
            }
        }
        let (variance, noise) = shared?;
        Some(RbfTraces {
            variance,
            lengths,
            noise,
        })
    }

    /// `-log p` and its gradient; `None` if the Gram matrix is not positive definite. A call
    /// for the gradient at the `theta` of the previous call reuses its factorisation.
    pub(super) fn neg_lml(&mut self, kernel: &Kernel, grad: Option<&mut [f64]>) -> Option<f64> {
        let n = self.y.len();
        let neg_lml = self.factorise(kernel, grad.is_some())?;
        let Some(grad) = grad else {
            return Some(neg_lml);
        };
        let kinv = &self.inv.kinv;
        let alpha = &self.fac.alpha;
        if let Some(rbf) = Rbf::of(kernel) {
            // d(-log p)/dtheta = -(1/2 alpha^T dK alpha - 1/2 tr(K^-1 dK)) with
            // dK/dln s2 = s2 E, dK/dln l_d = s2 E o R_d^2 / l_d^2, dK/dln n2 = n2 I.
            let RbfTraces {
                variance: (ds, ts),
                lengths,
                noise: (dn, tn),
            } = self.rbf_gradient_traces(&rbf, rbf.diag(self.jitter))?;
            let mut it = grad.iter_mut();
            if !rbf.variance.fixed {
                *it.next()? = ts - ds;
            }
            let free = rbf.lengths.iter().filter(|h| !h.fixed);
            for ((dl, tl), h) in lengths.into_iter().zip(free) {
                *it.next()? = (tl - dl) / (h.value * h.value);
            }
            if let Some(h) = rbf.noise {
                if !h.fixed {
                    *it.next()? = (tn - dn) * h.value;
                }
            }
        } else {
            for (p, gp) in grad.iter_mut().enumerate() {
                let dk = &self.dk[p];
                // 1/2 sum_ij (a_i a_j - Kinv_ij) dK_ij over the symmetric matrix, lower triangle.
                let mut s = 0.0;
                for j in 0..n {
                    let aj = alpha[(j, 0)];
                    s += 0.5 * (aj * aj - kinv[(j, j)]) * dk[(j, j)];
                    for i in j + 1..n {
                        s += (alpha[(i, 0)] * aj - kinv[(i, j)]) * dk[(i, j)];
                    }
                }
                *gp = -s;
            }
        }
        Some(neg_lml)
    }
}

/// Squared distances of the rows of `x` (`n x dim`, row-major): `n x n`, column-major, symmetric.
pub(super) fn sq_dists(x: &[f64], dim: usize) -> Vec<f64> {
    let n = x.len() / dim;
    let row = |i: usize| &x[i * dim..(i + 1) * dim];
    let mut r2 = vec![0.0; n * n];
    for j in 0..n {
        for i in j + 1..n {
            let d = sq_dist(row(i), row(j));
            r2[j * n + i] = d;
            r2[i * n + j] = d;
        }
    }
    r2
}

/// Squared differences of the rows of `x` (`n x dim`, row-major) per dimension: block `d`
/// (`n x n`, column-major, symmetric) holds `(x_id - x_jd)^2`.
pub(super) fn sq_diffs(x: &[f64], dim: usize) -> Vec<f64> {
    let n = x.len() / dim;
    let mut d2 = vec![0.0; dim * n * n];
    for d in 0..dim {
        let block = &mut d2[d * n * n..(d + 1) * n * n];
        for j in 0..n {
            for i in j + 1..n {
                let v = (x[i * dim + d] - x[j * dim + d]).powi(2);
                block[j * n + i] = v;
                block[i * n + j] = v;
            }
        }
    }
    d2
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
/// row-major), targets, and the squared distances of the [`Rbf`] fast path (each empty if the
/// kernel does not use it).
pub(super) struct Data<'a> {
    pub(super) x: &'a [f64],
    pub(super) y: &'a [f64],
    pub(super) dim: usize,
    pub(super) r2: &'a [f64],
    /// Per-dimension squared differences of the ARD fast path (empty if the kernel has none).
    pub(super) d2: &'a [f64],
}

impl<'a> Data<'a> {
    pub(super) fn evaluator(&self, jitter: f64, n_free: usize) -> Evaluator<'a> {
        let ev = Evaluator::new(self.x, self.y, self.dim, jitter, n_free);
        ev.with_distances(self.r2, self.d2)
    }
}
