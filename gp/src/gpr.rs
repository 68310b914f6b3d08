//! Exact GP regression: log marginal likelihood with its analytic gradient, maximum-likelihood
//! fitting with seeded restarts, prediction of mean, variance and their input gradients.
//!
//! With `K = k(X, X) + jitter I = L L^T` and `alpha = K^-1 y` (solved through `L`):
//!
//! ```text
//! log p(y | X, theta) = -1/2 y^T alpha - sum_i ln L_ii - n/2 ln(2 pi)
//! d/dtheta_j          =  1/2 tr((alpha alpha^T - K^-1) dK/dtheta_j)
//! mean(x*)  = k*^T alpha,          var(x*) = k(x*, x*) - v^T v,   v = L^-1 k*
//! dmean/dx* = sum_i alpha_i dk(x*, x_i)/dx*,   dvar/dx* = -2 sum_i (K^-1 k*)_i dk(x*, x_i)/dx*
//! ```
//! (Rasmussen & Williams, *Gaussian Processes for Machine Learning*, alg. 2.1 and eq. 5.9).
//! `K^-1` is formed from the factor only for the gradient's trace term. Inputs and targets can
//! be normalised to zero mean and unit variance; predictions are returned in original units.
//!
//! For the paper's kernel `s2 rbf(l) + n2 delta` (isotropic, or ARD with one length scale per
//! input) with free `s2` and `n2`, the maximum-likelihood search profiles the signal variance
//! out: at fixed `(l, lam = (n2 + jitter) / s2)` the best `s2` is `y^T (E + lam I)^-1 y / n`
//! (clamped into the bounds), so each start is a search over `(ln l, ln lam)` only, with the
//! same optimum as over all of them (the concentrated likelihood of kriging; derivation and
//! bounds in the `profile` submodule). Other kernels are searched over all their free
//! log-hyperparameters. Every local search begins with
//! L-BFGS-B's first iteration in the kernel's own log-hyperparameters
//! ([`crate::optim::cauchy_step`]), which decides the basin as scikit-learn's optimiser does.

use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, Par};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::GpError;
use crate::kernel::{sq_dist, Hyper, Kernel};
use crate::optim::{cauchy_step, minimize_box, Termination};
use crate::simd;

mod profile;

/// Fitting options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GpOptions {
    /// Optimise the hyperparameters by maximum likelihood (else keep the kernel's values).
    pub optimize: bool,
    /// Random restarts after the first start (drawn log-uniformly inside the bounds).
    pub restarts: usize,
    /// Seed of the restarts.
    pub seed: u64,
    /// Normalise inputs to zero mean and unit variance per dimension.
    pub normalize_x: bool,
    /// Normalise targets to zero mean and unit variance.
    pub normalize_y: bool,
    /// Jitter added to the Gram diagonal (scikit-learn's `alpha`).
    pub jitter: f64,
    /// Optimiser iteration limit per start.
    pub max_iter: usize,
    /// Stop when the largest projected-gradient component of `-log p` (log-hyperparameter
    /// space) is at most this (scipy L-BFGS-B's `pgtol`, as scikit-learn uses it).
    #[serde(default = "default_gtol")]
    pub gtol: f64,
    /// Stop when an iteration lowers `-log p` by at most `ftol * max(|f|, 1)` (scipy's
    /// `factr * eps` with scikit-learn's `factr = 1e7`).
    #[serde(default = "default_ftol")]
    pub ftol: f64,
    /// For `s2 rbf(l) + n2 delta` (isotropic or ARD) with free `s2` and `n2`, search the
    /// likelihood with the signal variance profiled out (the module docs): the same optimum,
    /// one variable fewer; for the isotropic kernel about half the evaluations. `false`
    /// searches all free log-hyperparameters, as scikit-learn does; other kernels always are.
    #[serde(default = "default_profile_variance")]
    pub profile_variance: bool,
}

fn default_profile_variance() -> bool {
    true
}

fn default_gtol() -> f64 {
    1e-5
}

fn default_ftol() -> f64 {
    1e7 * f64::EPSILON
}

impl Default for GpOptions {
    fn default() -> Self {
        Self {
            optimize: true,
            restarts: 10,
            seed: 0,
            normalize_x: false,
            normalize_y: true,
            jitter: 1e-10,
            max_iter: 200,
            gtol: default_gtol(),
            ftol: default_ftol(),
            profile_variance: default_profile_variance(),
        }
    }
}

/// A fitted Gaussian process.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "SavedGp", into = "SavedGp")]
pub struct GaussianProcess {
    kernel: Kernel,
    options: GpOptions,
    dim: usize,
    /// Raw training inputs, row-major `n x dim`, and targets.
    x_raw: Vec<f64>,
    y_raw: Vec<f64>,
    /// Normalisation.
    x_mean: Vec<f64>,
    x_std: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    /// Normalised inputs.
    x: Vec<f64>,
    alpha: Vec<f64>,
    jitter_used: f64,
    lml: f64,
    /// `(variance, length^2)` when the kernel is `constant * rbf [+ white]` (fast path).
    iso: Option<(f64, f64)>,
    /// Fast path layout: normalised inputs column by column (`dim x n_pad`) and `alpha`,
    /// both padded with zeros to a multiple of 4 (padded terms have `alpha = 0`).
    xt_pad: Vec<f64>,
    alpha_pad: Vec<f64>,
    /// The Cholesky factor `L` (`K + jitter I = L L^T`), its rows packed (row `i` holds
    /// `L[i, 0..=i]` from offset `i (i + 1) / 2`), so forward substitution is a sequence of
    /// contiguous dot products and an added observation appends one row. The only copy of
    /// the factor the model keeps.
    chol_rows: Vec<f64>,
    /// `1 / L_ii`.
    chol_inv_diag: Vec<f64>,
    /// The whitened targets `z = L^-1 y_n` (`alpha = L^-T z`): an added observation extends
    /// them by one entry instead of a forward solve.
    whitened: Vec<f64>,
    /// How the hyperparameter search of the fit went (`None` without one: fixed
    /// hyperparameters, a refit, a model loaded from JSON).
    fit_report: Option<FitReport>,
}

/// The serialised form: kernel, options, raw data and the jitter; the factorisation is
/// recomputed on load (deterministically) rather than stored.
#[derive(Serialize, Deserialize)]
struct SavedGp {
    kernel: Kernel,
    options: GpOptions,
    dim: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    jitter_used: f64,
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

/// The kernels with a fast path, as plain numbers: `s2 exp(-1/2 sum_d (x_d - x'_d)^2 / l_d^2)
/// (+ n2 delta)` with one length scale for every input (isotropic, the paper's) or one per
/// input (ARD).
#[derive(Debug, Clone)]
struct Rbf {
    variance: Hyper,
    lengths: Vec<Hyper>,
    noise: Option<Hyper>,
    ard: bool,
}

impl Rbf {
    fn of(kernel: &Kernel) -> Option<Self> {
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
    fn diag(&self, jitter: f64) -> f64 {
        self.noise.map_or(0.0, |h| h.value) + jitter
    }
}

/// The `(1/2 alpha^T M alpha, 1/2 tr(K^-1 M))` pairs of an [`Rbf`] kernel's gradient, `M` its
/// Gram derivative by the variance, each free length scale and the noise (up to the factors
/// `1 / l^2` and `n2`).
struct RbfTraces {
    variance: (f64, f64),
    lengths: Vec<(f64, f64)>,
    noise: (f64, f64),
}

/// Which evaluation the evaluator's factor holds, kept for its gradient.
struct FactorCache {
    theta: Vec<f64>,
    neg_lml: f64,
    /// The generic path's Gram gradients were filled at this theta.
    dk: bool,
    /// The evaluator's `inv` holds this factorisation's `K^-1`.
    inverse: bool,
}

/// Log marginal likelihood of normalised data for one kernel, with gradient.
struct Evaluator<'a> {
    x: &'a [f64],
    y: &'a [f64],
    dim: usize,
    jitter: f64,
    k: Mat<f64>,
    /// Gram-matrix gradients of the generic path (allocated on first use).
    dk: Vec<Mat<f64>>,
    n_free: usize,
    /// Squared distances (`n x n`, column-major, symmetric) for the isotropic fast path: made
    /// on first use, or shared by the restarts of one fit.
    r2: std::borrow::Cow<'a, [f64]>,
    /// Per-dimension squared differences (`dim` blocks of `n x n`, column-major) for the ARD
    /// fast path, made on first use or shared like `r2`; and a column of weighted sums.
    d2: std::borrow::Cow<'a, [f64]>,
    w: Vec<f64>,
    /// The factorisation of the last evaluation, and the theta it belongs to. A line search
    /// asks for the value at trial points and for the gradient only at the accepted one,
    /// which then reuses this factorisation.
    fac: Factor,
    cache: Option<FactorCache>,
    /// Work space of the gradient: `L^-1` and the lower triangle of `K^-1`.
    inv: Inverse,
}

impl<'a> Evaluator<'a> {
    fn new(x: &'a [f64], y: &'a [f64], dim: usize, jitter: f64, n_free: usize) -> Self {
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
    fn with_distances(mut self, r2: &'a [f64], d2: &'a [f64]) -> Self {
        self.r2 = std::borrow::Cow::Borrowed(r2);
        self.d2 = std::borrow::Cow::Borrowed(d2);
        self
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.x[i * self.dim..(i + 1) * self.dim]
    }

    /// Fills the Gram matrix (lower triangle mirrored) if `values`, and its theta-gradients if
    /// `grads`, in one pass over the pairs.
    fn gram(&mut self, kernel: &Kernel, values: bool, grads: bool) {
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
    fn gram_rbf(&mut self, rbf: &Rbf) {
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
    fn fill(&mut self, kernel: &Kernel, grad: bool) {
        match Rbf::of(kernel) {
            Some(rbf) => self.gram_rbf(&rbf),
            None => self.gram(kernel, true, grad),
        }
    }

    /// Factors the Gram matrix at `kernel` (reusing the last factorisation when `theta` is the
    /// same) and returns `-log p`; with `grad`, also `K^-1` and the generic path's Gram
    /// gradients. `None` if the Gram matrix is not positive definite.
    fn factorise(&mut self, kernel: &Kernel, grad: bool) -> Option<f64> {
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
    fn rbf_traces(&self, diag: f64, r2: &[f64]) -> [(f64, f64); 3] {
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
    fn rbf_gradient_traces(&self, rbf: &Rbf, diag: f64) -> Option<RbfTraces> {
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
    fn neg_lml(&mut self, kernel: &Kernel, grad: Option<&mut [f64]>) -> Option<f64> {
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
fn sq_dists(x: &[f64], dim: usize) -> Vec<f64> {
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
fn sq_diffs(x: &[f64], dim: usize) -> Vec<f64> {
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
struct Inverse {
    l_inv: Mat<f64>,
    kinv: Mat<f64>,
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
    fn compute(&mut self, l: faer::MatRef<'_, f64>) {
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
struct Factor {
    /// `L` in the lower triangle; the strict upper triangle stays zero.
    l: Mat<f64>,
    /// `alpha`, `n x 1`.
    alpha: Mat<f64>,
    mem: faer::dyn_stack::MemBuffer,
}

impl Factor {
    fn new(n: usize) -> Self {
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
    fn factor(&mut self, k: &Mat<f64>, y: &[f64]) -> Option<f64> {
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

/// How one start of the maximum-likelihood search ended.
#[derive(Debug, Clone, PartialEq)]
pub struct StartReport {
    /// Where it started: the kernel's free log-hyperparameters.
    pub start: Vec<f64>,
    /// Where it ended.
    pub theta: Vec<f64>,
    /// The log marginal likelihood there (the final factorisation's: jitter on the diagonal);
    /// `-inf` where the Gram matrix was not positive definite.
    pub lml: f64,
    /// Why its local search stopped (`None`: it never left the first step, no positive
    /// definite point on its path).
    pub termination: Option<Termination>,
    /// Iterations of the local search.
    pub iterations: usize,
    /// Per free hyperparameter: the end point is on a bound of its box (within 1e-6 in log
    /// space), where the likelihood may want to go further than the bounds allow.
    pub at_bound: Vec<bool>,
}

/// The maximum-likelihood search of a fit: every start (the kernel's own first, then the
/// seeded restarts) and which one the fit kept.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FitReport {
    /// One entry per start, in start order.
    pub starts: Vec<StartReport>,
    /// Index of the start the fit kept (the highest likelihood, the first among equals).
    pub best: Option<usize>,
}

/// What a conditioned GP consists of, before its fast-path layouts are built.
struct Conditioned {
    kernel: Kernel,
    options: GpOptions,
    dim: usize,
    x_raw: Vec<f64>,
    y_raw: Vec<f64>,
    x_mean: Vec<f64>,
    x_std: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    x: Vec<f64>,
    alpha: Vec<f64>,
    chol: Mat<f64>,
    jitter_used: f64,
}

/// Value the optimiser sees when the Gram matrix is not positive definite: finite and worse
/// than any likelihood a data set of this size can have, so the line search backs away.
const BAD_NEG_LML: f64 = 1e300;

impl GaussianProcess {
    /// Fits a GP to inputs `x` (row-major, `n x dim`) and targets `y`.
    pub fn fit(
        kernel: Kernel,
        x: &[f64],
        dim: usize,
        y: &[f64],
        opts: &GpOptions,
    ) -> Result<Self, GpError> {
        let n = y.len();
        if n == 0 {
            return Err(GpError::EmptyData);
        }
        if dim == 0 || x.len() != n * dim {
            return Err(GpError::ShapeMismatch {
                inputs: x.len(),
                dim,
                targets: n,
            });
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(GpError::NonFinite {
                what: "input",
                row: i / dim,
            });
        }
        if let Some(i) = y.iter().position(|v| !v.is_finite()) {
            return Err(GpError::NonFinite {
                what: "target",
                row: i,
            });
        }
        kernel.validate().map_err(GpError::Kernel)?;
        if let Some(d) = kernel.input_dim() {
            if d != dim {
                return Err(GpError::Kernel(format!(
                    "ARD kernel has {d} length scales for {dim} inputs"
                )));
            }
        }
        if !(opts.jitter.is_finite() && opts.jitter >= 0.0) {
            return Err(GpError::Options(format!(
                "jitter must be >= 0, got {}",
                opts.jitter
            )));
        }
        // Normalisation.
        let (x_mean, x_std) = if opts.normalize_x {
            column_stats(x, dim)
        } else {
            (vec![0.0; dim], vec![1.0; dim])
        };
        let (y_mean, y_std) = if opts.normalize_y {
            let m = y.iter().sum::<f64>() / n as f64;
            let s = (y.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64).sqrt();
            (m, if s > 0.0 { s } else { 1.0 })
        } else {
            (0.0, 1.0)
        };
        let xn: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| (v - x_mean[i % dim]) / x_std[i % dim])
            .collect();
        let yn: Vec<f64> = y.iter().map(|v| (v - y_mean) / y_std).collect();

        let r2 = if kernel.as_iso_rbf().is_some() {
            sq_dists(&xn, dim)
        } else {
            Vec::new()
        };
        let d2 = if kernel.as_ard_rbf().is_some() {
            sq_diffs(&xn, dim)
        } else {
            Vec::new()
        };
        let data = Data {
            x: &xn,
            y: &yn,
            dim,
            r2: &r2,
            d2: &d2,
        };
        let mut kernel = kernel;
        let mut report = None;
        if opts.optimize && kernel.n_free() > 0 {
            let (k, r) = optimize(kernel, &data, opts);
            kernel = k;
            report = Some(r);
        }
        // Final factorisation with the jitter ladder.
        let mut jitter = opts.jitter;
        let mut ev = data.evaluator(jitter, 0);
        ev.fill(&kernel, false);
        let scale = (0..n).map(|i| ev.k[(i, i)]).sum::<f64>() / n as f64;
        let mut attempt = 0;
        let lml = loop {
            if let Some(lml) = ev.fac.factor(&ev.k, &yn) {
                break lml;
            }
            attempt += 1;
            if attempt > 8 {
                return Err(GpError::NotPositiveDefinite { jitter });
            }
            jitter = (jitter * 10.0).max(1e-10 * scale.max(f64::MIN_POSITIVE));
            ev.jitter = jitter;
            ev.fill(&kernel, false);
        };
        let Factor { l: chol, alpha, .. } = ev.fac;
        let mut gp = Self::assemble(
            Conditioned {
                kernel,
                options: opts.clone(),
                dim,
                x_raw: x.to_vec(),
                y_raw: y.to_vec(),
                x_mean,
                x_std,
                y_mean,
                y_std,
                x: xn,
                alpha: alpha.col_as_slice(0).to_vec(),
                chol,
                jitter_used: jitter,
            },
            lml,
        );
        gp.fit_report = report;
        Ok(gp)
    }

    /// Builds the model and its fast-path layouts from a conditioned state.
    fn assemble(c: Conditioned, lml: f64) -> Self {
        let n = c.alpha.len();
        let dim = c.dim;
        let iso = c
            .kernel
            .as_iso_rbf()
            .map(|k| (k.variance.value, k.length.value * k.length.value));
        let n_pad = n.div_ceil(simd::PAD) * simd::PAD;
        let mut xt_pad = vec![0.0; dim * n_pad];
        for i in 0..n {
            for d in 0..dim {
                xt_pad[d * n_pad + i] = c.x[i * dim + d];
            }
        }
        let mut alpha_pad = c.alpha.clone();
        alpha_pad.resize(n_pad, 0.0);
        let mut chol_rows = Vec::with_capacity(n * (n + 1) / 2);
        for i in 0..n {
            for j in 0..=i {
                chol_rows.push(c.chol[(i, j)]);
            }
        }
        let chol_inv_diag: Vec<f64> = (0..n).map(|i| 1.0 / c.chol[(i, i)]).collect();
        let mut whitened: Vec<f64> = c.y_raw.iter().map(|v| (v - c.y_mean) / c.y_std).collect();
        simd::forward_packed(simd::isa(), &chol_rows, &chol_inv_diag, &mut whitened);
        Self {
            iso,
            whitened,
            fit_report: None,
            xt_pad,
            alpha_pad,
            chol_rows,
            chol_inv_diag,
            kernel: c.kernel,
            options: c.options,
            dim,
            x_raw: c.x_raw,
            y_raw: c.y_raw,
            x_mean: c.x_mean,
            x_std: c.x_std,
            y_mean: c.y_mean,
            y_std: c.y_std,
            x: c.x,
            alpha: c.alpha,
            jitter_used: c.jitter_used,
            lml,
        }
    }

    /// `log p = -1/2 y^T alpha - sum_i ln L_ii - n/2 ln(2 pi)` of normalised targets, with the
    /// factor's packed rows.
    fn lml_of(yn: &[f64], alpha: &[f64], chol_rows: &[f64]) -> f64 {
        let n = yn.len();
        let fit: f64 = yn.iter().zip(alpha).map(|(y, a)| y * a).sum();
        let log_det: f64 = (0..n).map(|i| chol_rows[i * (i + 1) / 2 + i].ln()).sum();
        -0.5 * fit - log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    /// `k(X, x)` at a normalised point, through the kernel tree (the generic path).
    fn kernel_vector(&self, xn: &[f64]) -> Vec<f64> {
        self.x
            .chunks(self.dim)
            .map(|xi| self.kernel.eval(xn, xi, false))
            .collect()
    }

    fn normalised_targets(&self, y: &[f64]) -> Vec<f64> {
        y.iter().map(|v| (v - self.y_mean) / self.y_std).collect()
    }

    /// Conditions on one more observation `(x, y)` (raw units) with the hyperparameters, the
    /// normalisation and the jitter kept: the Cholesky factor grows by one row,
    /// `l = L^-1 k(X, x)`, `d = sqrt(k(x, x) + jitter - l^T l)`, the whitened targets
    /// `z = L^-1 y` grow by `(y - l^T z) / d`, and `alpha = L^-T z` is solved again through the
    /// grown factor: two triangular solves, O(n^2) in all, in place. No hyperparameter is refitted
    /// (see [`GaussianProcess::refit`]).
    pub fn add_observation(&mut self, x: &[f64], y: f64) -> Result<(), GpError> {
        self.check_point(x)?;
        if !y.is_finite() {
            return Err(GpError::NonFinite {
                what: "target",
                row: self.len(),
            });
        }
        let n = self.len();
        let dim = self.dim;
        let isa = simd::isa();
        let mut xn = vec![0.0; dim];
        self.normalise(x, &mut xn);
        // l = L^-1 k*, through the packed rows.
        let mut l = match self.iso.filter(|_| dim <= 8) {
            Some((s2, l2)) => {
                let mut k = vec![0.0; self.alpha_pad.len()];
                simd::rbf_vector(isa, self.columns(), &xn, -0.5 / l2, s2, &mut k);
                k.truncate(n);
                k
            }
            None => (0..n)
                .map(|i| {
                    self.kernel
                        .eval(&xn, &self.x[i * dim..(i + 1) * dim], false)
                })
                .collect(),
        };
        simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut l);
        let d2 = self.kernel.eval(&xn, &xn, true) + self.jitter_used - simd::dot(isa, &l, &l);
        if !(d2 > 0.0 && d2.is_finite()) {
            return Err(GpError::NotPositiveDefinite {
                jitter: self.jitter_used,
            });
        }
        let d = d2.sqrt();
        // Grow the factor by its row n.
        self.chol_rows.extend_from_slice(&l);
        self.chol_rows.push(d);
        self.chol_inv_diag.push(1.0 / d);
        // Data and the column layout of the fast path.
        self.x_raw.extend_from_slice(x);
        self.y_raw.push(y);
        self.x.extend_from_slice(&xn);
        let n_pad = (n + 1).div_ceil(simd::PAD) * simd::PAD;
        if n_pad == self.alpha_pad.len() {
            for (dd, v) in xn.iter().enumerate() {
                self.xt_pad[dd * n_pad + n] = *v;
            }
        } else {
            self.xt_pad = vec![0.0; dim * n_pad];
            for i in 0..=n {
                for dd in 0..dim {
                    self.xt_pad[dd * n_pad + i] = self.x[i * dim + dd];
                }
            }
        }
        // alpha = L^-T z, with z = L^-1 y_n grown by its last entry: the forward solve's row
        // n, (y_n - l . z) / d, the same arithmetic as a solve from scratch.
        let yn = self.normalised_targets(&self.y_raw);
        let z_new = (yn[n] - simd::dot(isa, &l, &self.whitened)) * self.chol_inv_diag[n];
        self.whitened.push(z_new);
        let mut alpha = self.whitened.clone();
        simd::backward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut alpha);
        self.lml = Self::lml_of(&yn, &alpha, &self.chol_rows);
        self.alpha_pad.clone_from(&alpha);
        self.alpha_pad.resize(n_pad, 0.0);
        self.alpha = alpha;
        Ok(())
    }

    /// The same model conditioned from scratch, O(n^3), on its data with its hyperparameters,
    /// normalisation and jitter: the reference [`GaussianProcess::add_observation`] is tested
    /// against, and a way to drop observations (`keep` selects the rows kept).
    pub fn refit(&self, keep: impl Fn(usize) -> bool) -> Result<Self, GpError> {
        let dim = self.dim;
        let rows: Vec<usize> = (0..self.len()).filter(|&i| keep(i)).collect();
        if rows.is_empty() {
            return Err(GpError::EmptyData);
        }
        let x_raw: Vec<f64> = rows
            .iter()
            .flat_map(|&i| self.x_raw[i * dim..(i + 1) * dim].iter().copied())
            .collect();
        let y_raw: Vec<f64> = rows.iter().map(|&i| self.y_raw[i]).collect();
        let x: Vec<f64> = rows
            .iter()
            .flat_map(|&i| self.x[i * dim..(i + 1) * dim].iter().copied())
            .collect();
        let n = rows.len();
        let mut k = Mat::zeros(n, n);
        for j in 0..n {
            for i in j..n {
                let v = self.kernel.eval(
                    &x[i * dim..(i + 1) * dim],
                    &x[j * dim..(j + 1) * dim],
                    i == j,
                );
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
            k[(j, j)] += self.jitter_used;
        }
        let yn = self.normalised_targets(&y_raw);
        let mut fac = Factor::new(n);
        let lml = fac.factor(&k, &yn).ok_or(GpError::NotPositiveDefinite {
            jitter: self.jitter_used,
        })?;
        let Factor { l: chol, alpha, .. } = fac;
        Ok(Self::assemble(
            Conditioned {
                kernel: self.kernel.clone(),
                options: self.options.clone(),
                dim,
                x_raw,
                y_raw,
                x_mean: self.x_mean.clone(),
                x_std: self.x_std.clone(),
                y_mean: self.y_mean,
                y_std: self.y_std,
                x,
                alpha: alpha.col_as_slice(0).to_vec(),
                chol,
                jitter_used: self.jitter_used,
            },
            lml,
        ))
    }

    /// How the fit's maximum-likelihood search went: every start, its termination reason and
    /// the hyperparameters that ended on a bound (`None` when the fit did not search).
    pub fn fit_report(&self) -> Option<&FitReport> {
        self.fit_report.as_ref()
    }

    /// The fitted kernel.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    /// Log marginal likelihood of the (normalised) training targets at the fitted kernel.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }

    /// Jitter finally added to the Gram diagonal (the ladder may have raised it).
    pub fn jitter_used(&self) -> f64 {
        self.jitter_used
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.alpha.len()
    }

    /// True if there are no training points (never, for a fitted GP).
    pub fn is_empty(&self) -> bool {
        self.alpha.is_empty()
    }

    /// Log marginal likelihood (and its gradient) of the training data at log-hyperparameters
    /// `theta` of this GP's kernel, on the data as normalised at fit time.
    pub fn lml_at(&self, theta: &[f64]) -> Result<(f64, Vec<f64>), GpError> {
        let mut k = self.kernel.clone();
        k.set_theta(theta)?;
        let yn: Vec<f64> = self
            .y_raw
            .iter()
            .map(|v| (v - self.y_mean) / self.y_std)
            .collect();
        let mut ev = Evaluator::new(&self.x, &yn, self.dim, self.options.jitter, k.n_free());
        let mut g = vec![0.0; k.n_free()];
        match ev.neg_lml(&k, Some(&mut g)) {
            Some(v) => Ok((-v, g.iter().map(|x| -x).collect())),
            None => Err(GpError::NotPositiveDefinite {
                jitter: self.options.jitter,
            }),
        }
    }

    fn normalise(&self, x: &[f64], out: &mut [f64]) {
        for d in 0..self.dim {
            out[d] = (x[d] - self.x_mean[d]) / self.x_std[d];
        }
    }

    fn check_point(&self, x: &[f64]) -> Result<(), GpError> {
        if x.len() != self.dim {
            return Err(GpError::ShapeMismatch {
                inputs: x.len(),
                dim: self.dim,
                targets: 1,
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(GpError::NonFinite {
                what: "test input",
                row: 0,
            });
        }
        Ok(())
    }

    /// The padded column layout of the normalised inputs.
    fn columns(&self) -> simd::Columns<'_> {
        simd::Columns {
            cols: &self.xt_pad,
            n_pad: self.alpha_pad.len(),
            dim: self.dim,
        }
    }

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

    /// Saves the model (kernel, options, training data) as JSON.
    pub fn to_json(&self) -> Result<String, GpError> {
        serde_json::to_string_pretty(self).map_err(|e| GpError::Io(e.to_string()))
    }

    /// Loads a model saved by [`GaussianProcess::to_json`] (refactorises, does not re-optimise).
    pub fn from_json(s: &str) -> Result<Self, GpError> {
        serde_json::from_str(s).map_err(|e| GpError::Io(e.to_string()))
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

fn column_stats(x: &[f64], dim: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len() / dim;
    let mut mean = vec![0.0; dim];
    let mut std = vec![0.0; dim];
    for r in x.chunks(dim) {
        for d in 0..dim {
            mean[d] += r[d] / n as f64;
        }
    }
    for r in x.chunks(dim) {
        for d in 0..dim {
            std[d] += (r[d] - mean[d]).powi(2) / n as f64;
        }
    }
    for s in &mut std {
        *s = if *s > 0.0 { s.sqrt() } else { 1.0 };
    }
    (mean, std)
}

/// The normalised training data of one fit, shared by its restarts: inputs (`n x dim`,
/// row-major), targets, and the squared distances of the [`Rbf`] fast path (each empty if the
/// kernel does not use it).
struct Data<'a> {
    x: &'a [f64],
    y: &'a [f64],
    dim: usize,
    r2: &'a [f64],
    /// Per-dimension squared differences of the ARD fast path (empty if the kernel has none).
    d2: &'a [f64],
}

impl<'a> Data<'a> {
    fn evaluator(&self, jitter: f64, n_free: usize) -> Evaluator<'a> {
        let ev = Evaluator::new(self.x, self.y, self.dim, jitter, n_free);
        ev.with_distances(self.r2, self.d2)
    }
}

/// One local search of `-log p` from the kernel's log-hyperparameters `start`: L-BFGS-B's
/// first iteration ([`cauchy_step`]), then the projected BFGS of [`minimize_box`] over the
/// profiled likelihood if `profile` is given (the `profile` module), else over all free
/// log-hyperparameters. Returns the minimum and the kernel's log-hyperparameters there.
///
/// The first iteration is taken in the kernel's own coordinates, as scikit-learn's optimiser
/// takes it, because where it lands decides the basin: from the default start
/// `(1, 1, 1e-2)` the profiled search alone can stay in a weak local optimum that this first
/// step leaves, as L-BFGS-B does (the README has the measurement against scikit-learn).
/// The end of one local search: its objective, log-hyperparameters, and how it stopped.
struct Searched {
    f: f64,
    theta: Vec<f64>,
    termination: Option<Termination>,
    iterations: usize,
}

fn search(
    kernel: &Kernel,
    profile: Option<&profile::Profile>,
    data: &Data<'_>,
    start: &[f64],
    opts: &GpOptions,
) -> Searched {
    let bounds = kernel.log_bounds();
    let mut ev = data.evaluator(opts.jitter, bounds.len());
    let mut work = kernel.clone();
    let mut f = |theta: &[f64], g: Option<&mut [f64]>| {
        // The optimiser's vectors have the kernel's length by construction.
        if work.set_theta(theta).is_err() {
            return BAD_NEG_LML;
        }
        // Not positive definite: a finite bad value (the gradient buffer is left as it is; the
        // line search asks for gradients only at accepted points).
        ev.neg_lml(&work, g).unwrap_or(BAD_NEG_LML)
    };
    let (first, f_first) = match cauchy_step(&mut f, start, &bounds) {
        Some(step) => step,
        None => (start.to_vec(), f64::INFINITY),
    };
    let Some(p) = profile else {
        let r = minimize_box(f, &first, &bounds, opts.max_iter, opts.gtol, opts.ftol);
        return Searched {
            f: r.f,
            theta: r.x,
            termination: Some(r.termination),
            iterations: r.iterations,
        };
    };
    // The profiled likelihood has the jitter inside lam: the same buffers, without it.
    ev.jitter = 0.0;
    ev.cache = None;
    let fp =
        |z: &[f64], g: Option<&mut [f64]>| p.neg_lml(&mut ev, z, g).map_or(BAD_NEG_LML, |(f, _)| f);
    let r = minimize_box(
        fp,
        &p.to_search(&first),
        &p.bounds(),
        opts.max_iter,
        opts.gtol,
        opts.ftol,
    );
    if r.f >= BAD_NEG_LML && f_first < BAD_NEG_LML {
        // No positive-definite point in the profiled search (it starts from the first step's
        // point, where the profiled value is at most `f_first`): keep the first step.
        return Searched {
            f: f_first,
            theta: first,
            termination: None,
            iterations: r.iterations,
        };
    }
    // The hyperparameters at the minimum (from the cached factorisation if the optimiser's
    // last call was there).
    let theta = p
        .neg_lml(&mut ev, &r.x, None)
        .map_or_else(|| first.clone(), |(_, t)| t);
    Searched {
        f: r.f,
        theta,
        termination: Some(r.termination),
        iterations: r.iterations,
    }
}

/// Maximum likelihood: the kernel's own values as the first start, then `restarts` starts drawn
/// log-uniformly in the bounds from `ChaCha8(seed)`; the best optimum wins. The draws are a
/// prefix-stable stream, so more restarts can only raise the optimum.
fn optimize(kernel: Kernel, data: &Data<'_>, opts: &GpOptions) -> (Kernel, FitReport) {
    let bounds = kernel.log_bounds();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let mut starts = vec![kernel.theta()];
    for _ in 0..opts.restarts {
        starts.push(
            bounds
                .iter()
                .map(|&(lo, hi)| {
                    if hi > lo {
                        rng.random_range(lo..hi)
                    } else {
                        lo
                    }
                })
                .collect(),
        );
    }
    // The starts run in parallel, each with its own evaluator; the best is chosen in start
    // order (strictly lower wins), so the result does not depend on the thread count.
    use rayon::prelude::*;
    let profile = if opts.profile_variance {
        profile::Profile::new(&kernel, opts.jitter)
    } else {
        None
    };
    let results: Vec<Searched> = starts
        .par_iter()
        .map(|s| search(&kernel, profile.as_ref(), data, s, opts))
        .collect();
    // Ranked by the likelihood the fit ends with (the Gram matrix with the jitter on its
    // diagonal), not by each search's own objective: the profiled search keeps the jitter
    // inside its variance, and two optima within ~1e-6 of each other could swap order.
    let mut ev = data.evaluator(opts.jitter, 0);
    let mut report = FitReport::default();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for (i, (r, start)) in results.into_iter().zip(starts).enumerate() {
        let mut exact = BAD_NEG_LML;
        let mut k = kernel.clone();
        if r.f < BAD_NEG_LML && k.set_theta(&r.theta).is_ok() {
            exact = ev.neg_lml(&k, None).unwrap_or(BAD_NEG_LML);
        }
        if exact < BAD_NEG_LML && best.as_ref().is_none_or(|(bf, _)| exact < *bf) {
            best = Some((exact, r.theta.clone()));
            report.best = Some(i);
        }
        let at_bound = r
            .theta
            .iter()
            .zip(&bounds)
            .map(|(&t, &(lo, hi))| (t - lo).abs() <= 1e-6 || (hi - t).abs() <= 1e-6)
            .collect();
        report.starts.push(StartReport {
            start,
            theta: r.theta,
            lml: if exact < BAD_NEG_LML {
                -exact
            } else {
                f64::NEG_INFINITY
            },
            termination: r.termination,
            iterations: r.iterations,
            at_bound,
        });
    }
    let mut out = kernel;
    if let Some((_, theta)) = best {
        // The best start's vector has the kernel's length by construction.
        let _ = out.set_theta(&theta);
    }
    (out, report)
}
