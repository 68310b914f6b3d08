//! Sparse GP regression: the variational free energy of Titsias (2009, "Variational learning of
//! inducing variables in sparse Gaussian processes", AISTATS), the collapsed bound known as
//! VFE or SGPR, with `m` inducing inputs `Z` for `n` training points.
//!
//! The kernel is the exact GP's ([`Kernel`]): a latent covariance `k` plus a white-noise term,
//! whose variance `s2` is the likelihood's noise (`beta = 1 / s2`). With `Kuu = k(Z, Z) +
//! jitter I = L L^T`, `Kuf = k(Z, X)`, `A = L^-1 Kuf`, `C = A A^T`, `B = I + beta C = L_B L_B^T`
//! and `c = L_B^-1 A y`:
//!
//! ```text
//! F = log N(y | 0, Qff + s2 I) - beta/2 tr(Kff - Qff),          Qff = Kfu Kuu^-1 Kuf
//!   = -1/2 ln|B| + n/2 ln beta - 1/2 (beta y'y - beta^2 c'c) - n/2 ln 2pi
//!     - beta/2 (sum_i k(x_i, x_i) - tr C)
//! ```
//!
//! `F <= log p(y)` of the exact GP with the same hyperparameters, with equality when `Z = X`
//! (and the jitters agree). Its gradient with respect to the log-hyperparameters goes through
//! the adjoints of the kernel matrices: with `P = Kuu + beta Kuf Kfu = L B L^T`,
//! `v = P^-1 Kuf y` and `r = y - beta Kfu v`,
//!
//! ```text
//! dF/dKuu = L^-T [(I - B^-1)/2 - beta C/2] L^-1 - beta^2/2 v v'
//! dF/dKuf = beta L^-T (I - B^-1) A + beta^2 v r'
//! dF/dk(x_i, x_i) = -beta/2
//! dF/dbeta = n/(2 beta) - tr(B^-1 C)/2 - (y'y - 2 beta c'c + beta^2 |Kfu v|^2)/2
//!            - (sum_i k(x_i, x_i) - tr C)/2
//! ```
//!
//! contracted with the kernel's own derivatives ([`Kernel::eval_grad`]). The optimal
//! variational posterior gives the predictions, `mean(x*) = beta k*' P^-1 Kuf y` (O(m) per
//! point with the weights kept) and `var(x*) = k** - |L^-1 k*|^2 + |L_P^-1 k*|^2` with
//! `L_P = L L_B` the factor of `P` (O(m^2)). A new observation adds `beta k k'` to `P` and
//! `k y` to `Kuf y`: a rank-one update of `L_P`, O(m^2), with the hyperparameters kept.
//!
//! Inducing inputs: all training inputs when `m >= n`, else k-means (k-means++ seeding from
//! the options' seed, then Lloyd's iterations) on the normalised inputs; or given.

use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Accum, Mat, Par, Side};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::GpError;
use crate::kernel::Kernel;
use crate::optim::{cauchy_step, minimize_box, Termination};

/// Fitting options of the sparse GP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SparseOptions {
    /// Inducing inputs `m` (all training inputs when `m >= n`).
    pub inducing: usize,
    /// Maximise the bound over the hyperparameters (else keep the kernel's values).
    pub optimize: bool,
    /// Random restarts after the first start (log-uniform inside the bounds).
    pub restarts: usize,
    /// Seed of the restarts and of the k-means seeding.
    pub seed: u64,
    /// Normalise inputs to zero mean and unit variance per dimension.
    pub normalize_x: bool,
    /// Normalise targets to zero mean and unit variance.
    pub normalize_y: bool,
    /// Jitter on the diagonal of `Kuu` (normalised units).
    pub jitter: f64,
    /// Lloyd iterations of the k-means initialisation.
    pub kmeans_iterations: usize,
    /// Optimiser iteration limit per start.
    pub max_iter: usize,
    /// Projected-gradient tolerance of the optimiser.
    pub gtol: f64,
    /// Relative-decrease tolerance of the optimiser.
    pub ftol: f64,
    /// Above this many training rows the starts search the bound of a seeded subsample of
    /// this many rows (the same inducing inputs), and only the best start is then searched on
    /// all the rows (0: every start on all the rows).
    pub restart_rows: usize,
}

impl Default for SparseOptions {
    /// 128 inducing inputs, 10 restarts, seed 0, normalised inputs and targets, jitter 1e-6,
    /// 25 Lloyd iterations, the exact GP's optimiser settings, restarts on 4,000 rows.
    fn default() -> Self {
        Self {
            inducing: 128,
            optimize: true,
            restarts: 10,
            seed: 0,
            normalize_x: true,
            normalize_y: true,
            jitter: 1e-6,
            kmeans_iterations: 25,
            max_iter: 200,
            gtol: 1e-5,
            ftol: 1e7 * f64::EPSILON,
            restart_rows: 4000,
        }
    }
}

/// A fitted sparse GP (VFE): the inducing inputs, the factors of `Kuu` and `P`, and the
/// prediction weights, in normalised units; predictions in raw units.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SparseGp {
    kernel: Kernel,
    options: SparseOptions,
    dim: usize,
    /// Training points seen (fit and online updates).
    n: usize,
    /// The raw training inputs (row-major `n x dim`, with every added observation).
    x_raw: Vec<f64>,
    /// The raw training targets.
    y_raw: Vec<f64>,
    x_mean: Vec<f64>,
    x_std: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    /// Normalised inducing inputs, row-major `m x dim`.
    z: Vec<f64>,
    /// `L` of `Kuu = L L^T`, column-major `m x m` (lower triangle).
    l_uu: Vec<f64>,
    /// `L_P` of `P = Kuu + beta Kuf Kfu`, column-major `m x m` (lower triangle).
    l_p: Vec<f64>,
    /// `Kuf y` (normalised targets).
    b: Vec<f64>,
    /// The mean's weights `beta P^-1 Kuf y`.
    w: Vec<f64>,
    /// The noise variance `s2` (normalised units).
    noise: f64,
    /// The bound at the fit (`None` after an online update).
    bound: Option<f64>,
    /// The search's report (not saved).
    #[serde(skip)]
    report: SparseReport,
}

/// How the bound's maximisation went: per start, its bound and termination.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseReport {
    /// Bound at the end of each start (`-inf` where the start failed).
    pub bounds: Vec<f64>,
    /// Why each start stopped (`None`: no search).
    pub terminations: Vec<Option<Termination>>,
    /// The winning start.
    pub best: Option<usize>,
}

/// `v <- L^-1 v` for the lower-triangular `L` stored column-major `m x m` in `l` (forward
/// substitution by columns, contiguous reads).
fn forward(l: &[f64], v: &mut [f64]) {
    let m = v.len();
    for j in 0..m {
        let col = &l[j * m..(j + 1) * m];
        v[j] /= col[j];
        let vj = v[j];
        for i in j + 1..m {
            v[i] -= col[i] * vj;
        }
    }
}

/// `v <- L^-T v` for the same storage (back substitution by columns).
fn backward_t(l: &[f64], v: &mut [f64]) {
    let m = v.len();
    for j in (0..m).rev() {
        let col = &l[j * m..(j + 1) * m];
        let s: f64 = (j + 1..m).map(|i| col[i] * v[i]).sum();
        v[j] = (v[j] - s) / col[j];
    }
}

fn from_mat(a: &Mat<f64>) -> Vec<f64> {
    let m = a.nrows();
    (0..m * m).map(|k| a[(k % m, k / m)]).collect()
}

/// The noise variance of `kernel` (its white-noise part: `k(x, x)` of a training point less
/// that of a test point) and its gradient with respect to the free log-hyperparameters.
fn noise_of(kernel: &Kernel, x: &[f64]) -> (f64, Vec<f64>) {
    let p = kernel.n_free();
    let (mut gs, mut gd) = (vec![0.0; p], vec![0.0; p]);
    let s = kernel.eval_grad(x, x, true, &mut gs) - kernel.eval_grad(x, x, false, &mut gd);
    (s, gs.iter().zip(&gd).map(|(a, b)| a - b).collect())
}

/// The kernels the bound evaluates without walking the kernel tree: `s2 exp(-1/2 sum_d
/// (a_d - b_d)^2 / l_d^2) + n2 delta` (the paper's isotropic kernel and the ARD one), every
/// hyperparameter free, so the log-hyperparameters are `[ln s2, ln l_1.. , ln n2]`. Its
/// derivatives follow from the covariance itself: `dk/d ln s2 = k`, `dk/d ln l_d = k (a_d -
/// b_d)^2 / l_d^2`.
struct FastRbf {
    s2: f64,
    /// `1 / l_d^2` for every input dimension (the isotropic kernel repeats its one).
    inv_l2: Vec<f64>,
    /// Whether the length scale is one for all dimensions.
    iso: bool,
}

impl FastRbf {
    fn of(kernel: &Kernel, dim: usize) -> Option<Self> {
        let Kernel::Sum(a, b) = kernel else {
            return None;
        };
        let Kernel::White { noise } = b.as_ref() else {
            return None;
        };
        let Kernel::Product(c, r) = a.as_ref() else {
            return None;
        };
        let Kernel::Constant { variance } = c.as_ref() else {
            return None;
        };
        if noise.fixed || variance.fixed {
            return None;
        }
        let (inv_l2, iso) = match r.as_ref() {
            Kernel::Rbf { length_scale } if !length_scale.fixed => (
                vec![1.0 / (length_scale.value * length_scale.value); dim],
                true,
            ),
            Kernel::Ard { length_scales }
                if length_scales.len() == dim && length_scales.iter().all(|l| !l.fixed) =>
            {
                (
                    length_scales
                        .iter()
                        .map(|l| 1.0 / (l.value * l.value))
                        .collect(),
                    false,
                )
            }
            _ => return None,
        };
        Some(Self {
            s2: variance.value,
            inv_l2,
            iso,
        })
    }

    /// `k(a, b)` of the latent part.
    #[inline]
    fn k(&self, a: &[f64], b: &[f64]) -> f64 {
        let r2: f64 = a
            .iter()
            .zip(b)
            .zip(&self.inv_l2)
            .map(|((x, y), w)| (x - y) * (x - y) * w)
            .sum();
        self.s2 * (-0.5 * r2).exp()
    }

    /// Adds `w dk(a, b)/d theta` for `k = k(a, b)` into `g` (`[ln s2, ln l.., ln n2]`).
    #[inline]
    fn add_grad(&self, a: &[f64], b: &[f64], k: f64, w: f64, g: &mut [f64]) {
        let wk = w * k;
        g[0] += wk;
        if self.iso {
            let r2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
            g[1] += wk * r2 * self.inv_l2[0];
        } else {
            for (d, ((x, y), il)) in a.iter().zip(b).zip(&self.inv_l2).enumerate() {
                g[1 + d] += wk * (x - y) * (x - y) * il;
            }
        }
    }
}

/// The normalised data of one fit.
struct Data<'a> {
    x: &'a [f64],
    y: &'a [f64],
    z: &'a [f64],
    dim: usize,
    jitter: f64,
}

/// The factors at one kernel: what the bound, its gradient and the posterior need.
struct Factors {
    kuf: Mat<f64>,
    l: Mat<f64>,
    lb: Mat<f64>,
    c: Mat<f64>,
    cvec: Mat<f64>,
    beta: f64,
    bound: f64,
}

impl Data<'_> {
    fn n(&self) -> usize {
        self.y.len()
    }
    fn m(&self) -> usize {
        self.z.len() / self.dim
    }
    fn xi(&self, i: usize) -> &[f64] {
        &self.x[i * self.dim..(i + 1) * self.dim]
    }
    fn za(&self, a: usize) -> &[f64] {
        &self.z[a * self.dim..(a + 1) * self.dim]
    }

    /// `Kuf`, `m x n`.
    fn kuf(&self, kernel: &Kernel) -> Mat<f64> {
        if let Some(f) = FastRbf::of(kernel, self.dim) {
            // Four inducing inputs at a time through the crate's vectorised exp.
            let (m, n) = (self.m(), self.n());
            let mut out = Mat::<f64>::zeros(m, n);
            for i in 0..n {
                let x = self.xi(i);
                let col = out.col_as_slice_mut(i);
                for (a0, chunk) in col.chunks_mut(4).enumerate() {
                    let mut r = [0.0f64; 4];
                    for (j, rj) in r.iter_mut().enumerate().take(chunk.len()) {
                        let z = self.za(4 * a0 + j);
                        let r2: f64 = z
                            .iter()
                            .zip(x)
                            .zip(&f.inv_l2)
                            .map(|((p, q), w)| (p - q) * (p - q) * w)
                            .sum();
                        *rj = -0.5 * r2;
                    }
                    let e = crate::fastexp::exp4(r);
                    for (c, ej) in chunk.iter_mut().zip(e) {
                        *c = f.s2 * ej;
                    }
                }
            }
            return out;
        }
        Mat::from_fn(self.m(), self.n(), |a, i| {
            kernel.eval(self.za(a), self.xi(i), false)
        })
    }

    /// The bound and its factors, or `None` where a factorisation fails or the noise is not
    /// positive.
    fn factors(&self, kernel: &Kernel) -> Option<Factors> {
        let (n, m) = (self.n(), self.m());
        let (s2, _) = noise_of(kernel, self.xi(0));
        if !(s2.is_finite() && s2 > 0.0) {
            return None;
        }
        let beta = 1.0 / s2;
        let mut kuu = Mat::from_fn(m, m, |a, b| kernel.eval(self.za(a), self.za(b), false));
        for a in 0..m {
            kuu[(a, a)] += self.jitter;
        }
        let l = kuu.llt(Side::Lower).ok()?.L().to_owned();
        let kuf = self.kuf(kernel);
        let mut a = kuf.clone();
        solve_lower_triangular_in_place(l.as_ref(), a.as_mut(), Par::Seq);
        let mut c = Mat::<f64>::zeros(m, m);
        faer::linalg::matmul::matmul(
            c.as_mut(),
            Accum::Replace,
            a.as_ref(),
            a.transpose(),
            1.0,
            Par::Seq,
        );
        let bm = Mat::from_fn(m, m, |i, j| {
            beta * c[(i, j)] + if i == j { 1.0 } else { 0.0 }
        });
        let lb = bm.llt(Side::Lower).ok()?.L().to_owned();
        let ycol = Mat::from_fn(n, 1, |i, _| self.y[i]);
        let mut cvec = &a * &ycol;
        solve_lower_triangular_in_place(lb.as_ref(), cvec.as_mut(), Par::Seq);
        let yty: f64 = self.y.iter().map(|v| v * v).sum();
        let ctc: f64 = (0..m).map(|i| cvec[(i, 0)].powi(2)).sum();
        let tr_c: f64 = (0..m).map(|i| c[(i, i)]).sum();
        let kff: f64 = (0..n)
            .map(|i| kernel.eval(self.xi(i), self.xi(i), false))
            .sum();
        let log_det_b: f64 = 2.0 * (0..m).map(|i| lb[(i, i)].ln()).sum::<f64>();
        let nf = n as f64;
        let bound = -0.5 * log_det_b + 0.5 * nf * beta.ln()
            - 0.5 * (beta * yty - beta * beta * ctc)
            - 0.5 * nf * (2.0 * std::f64::consts::PI).ln()
            - 0.5 * beta * (kff - tr_c);
        bound.is_finite().then_some(Factors {
            kuf,
            l,
            lb,
            c,
            cvec,
            beta,
            bound,
        })
    }

    /// `-F` and, with a buffer, its gradient with respect to the kernel's free
    /// log-hyperparameters; `None` where the bound cannot be evaluated.
    fn neg_bound(&self, kernel: &Kernel, grad: Option<&mut [f64]>) -> Option<f64> {
        let f = self.factors(kernel)?;
        let Some(grad) = grad else {
            return Some(-f.bound);
        };
        let (n, m, p) = (self.n(), self.m(), kernel.n_free());
        let beta = f.beta;
        // v = L^-T L_B^-T c.
        let mut v = f.cvec.clone();
        solve_upper_triangular_in_place(f.lb.transpose(), v.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(f.l.transpose(), v.as_mut(), Par::Seq);
        // B^-1 from its factor.
        let mut binv = Mat::<f64>::identity(m, m);
        solve_lower_triangular_in_place(f.lb.as_ref(), binv.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(f.lb.transpose(), binv.as_mut(), Par::Seq);
        // dF/dKuu = L^-T inner L^-1 - beta^2/2 v v'.
        let inner = Mat::from_fn(m, m, |i, j| {
            0.5 * ((if i == j { 1.0 } else { 0.0 }) - binv[(i, j)]) - 0.5 * beta * f.c[(i, j)]
        });
        let mut t = inner;
        // t <- L^-T t L^-1: solve L^T X = t, then X L = ... (X L^-1 = (L^-T X^T)^T).
        solve_upper_triangular_in_place(f.l.transpose(), t.as_mut(), Par::Seq);
        let mut tt = t.transpose().to_owned();
        solve_upper_triangular_in_place(f.l.transpose(), tt.as_mut(), Par::Seq);
        let s_uu = Mat::from_fn(m, m, |i, j| {
            0.5 * (tt[(i, j)] + tt[(j, i)]) - 0.5 * beta * beta * v[(i, 0)] * v[(j, 0)]
        });
        // dF/dKuf = beta L^-T (I - B^-1) A + beta^2 v r'.
        // S_uf's first term is beta L^-T (I - B^-1) L^-1 Kuf: the m x m product first, then one
        // m x m by m x n product.
        let mut mm = Mat::from_fn(m, m, |i, j| (if i == j { 1.0 } else { 0.0 }) - binv[(i, j)]);
        solve_upper_triangular_in_place(f.l.transpose(), mm.as_mut(), Par::Seq);
        let mut mt = mm.transpose().to_owned();
        solve_upper_triangular_in_place(f.l.transpose(), mt.as_mut(), Par::Seq);
        let mut s_uf = mt.transpose() * &f.kuf;
        let kfu_v = f.kuf.transpose() * &v;
        for i in 0..n {
            let r = self.y[i] - beta * kfu_v[(i, 0)];
            for a in 0..m {
                s_uf[(a, i)] = beta * s_uf[(a, i)] + beta * beta * v[(a, 0)] * r;
            }
        }
        // dF/dbeta.
        let yty: f64 = self.y.iter().map(|v| v * v).sum();
        let ctc: f64 = (0..m).map(|i| f.cvec[(i, 0)].powi(2)).sum();
        let tr_c: f64 = (0..m).map(|i| f.c[(i, i)]).sum();
        let tr_binv_c: f64 = (0..m)
            .map(|i| (0..m).map(|j| binv[(i, j)] * f.c[(j, i)]).sum::<f64>())
            .sum();
        let kfu_v2: f64 = (0..n).map(|i| kfu_v[(i, 0)].powi(2)).sum();
        let mut kff = 0.0;
        let mut dkff = vec![0.0; p];
        let mut g = vec![0.0; p];
        for i in 0..n {
            kff += kernel.eval_grad(self.xi(i), self.xi(i), false, &mut g);
            for (d, gj) in dkff.iter_mut().zip(&g) {
                *d += gj;
            }
        }
        let nf = n as f64;
        let df_dbeta = 0.5 * nf / beta
            - 0.5 * tr_binv_c
            - 0.5 * (yty - 2.0 * beta * ctc + beta * beta * kfu_v2)
            - 0.5 * (kff - tr_c);
        // Contractions with the kernel's derivatives.
        let mut df = vec![0.0; p];
        if let Some(fk) = FastRbf::of(kernel, self.dim) {
            for a in 0..m {
                for b in 0..=a {
                    let w = if a == b {
                        s_uu[(a, a)]
                    } else {
                        2.0 * s_uu[(a, b)]
                    };
                    let k = fk.k(self.za(a), self.za(b));
                    fk.add_grad(self.za(a), self.za(b), k, w, &mut df);
                }
            }
            for i in 0..n {
                for a in 0..m {
                    fk.add_grad(self.za(a), self.xi(i), f.kuf[(a, i)], s_uf[(a, i)], &mut df);
                }
            }
        } else {
            self.contract_generic(kernel, &s_uu, &s_uf, &mut df);
        }
        let (_, ds2) = noise_of(kernel, self.xi(0));
        for j in 0..p {
            df[j] += -0.5 * beta * dkff[j] - df_dbeta * beta * beta * ds2[j];
        }
        for (o, d) in grad.iter_mut().zip(&df) {
            *o = -d;
        }
        Some(-f.bound)
    }

    /// `df += sum_ab S_uu dKuu/dtheta + sum_ai S_uf dKuf/dtheta` through the kernel tree.
    fn contract_generic(&self, kernel: &Kernel, s_uu: &Mat<f64>, s_uf: &Mat<f64>, df: &mut [f64]) {
        let (n, m) = (self.n(), self.m());
        let mut g = vec![0.0; kernel.n_free()];
        for a in 0..m {
            for b in 0..=a {
                kernel.eval_grad(self.za(a), self.za(b), false, &mut g);
                let w = if a == b {
                    s_uu[(a, a)]
                } else {
                    2.0 * s_uu[(a, b)]
                };
                for (d, gj) in df.iter_mut().zip(&g) {
                    *d += w * gj;
                }
            }
        }
        for i in 0..n {
            for a in 0..m {
                kernel.eval_grad(self.za(a), self.xi(i), false, &mut g);
                let w = s_uf[(a, i)];
                for (d, gj) in df.iter_mut().zip(&g) {
                    *d += w * gj;
                }
            }
        }
    }
}

/// A value the optimiser backs away from.
const BAD: f64 = 1e300;

/// k-means on the rows of `x` (`n x dim`, row-major): k-means++ seeding from `ChaCha8(seed)`,
/// then `iterations` Lloyd steps (an empty cluster keeps its centre). Returns `k x dim`.
fn kmeans(x: &[f64], dim: usize, k: usize, seed: u64, iterations: usize) -> Vec<f64> {
    let n = x.len() / dim;
    let row = |i: usize| &x[i * dim..(i + 1) * dim];
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut centres: Vec<f64> = row(rng.random_range(0..n)).to_vec();
    let mut best: Vec<f64> = (0..n).map(|i| d2(row(i), &centres[..dim])).collect();
    while centres.len() < k * dim {
        let total: f64 = best.iter().sum();
        let pick = if total > 0.0 {
            let mut t = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, b) in best.iter().enumerate() {
                if t < *b {
                    pick = i;
                    break;
                }
                t -= b;
            }
            pick
        } else {
            rng.random_range(0..n)
        };
        let c = row(pick).to_vec();
        for (i, b) in best.iter_mut().enumerate() {
            *b = b.min(d2(row(i), &c));
        }
        centres.extend(c);
    }
    let mut assign = vec![0usize; n];
    for _ in 0..iterations {
        for (i, a) in assign.iter_mut().enumerate() {
            let r = row(i);
            let mut bd = f64::INFINITY;
            for c in 0..k {
                let d = d2(r, &centres[c * dim..(c + 1) * dim]);
                if d < bd {
                    bd = d;
                    *a = c;
                }
            }
        }
        let mut sum = vec![0.0; k * dim];
        let mut count = vec![0usize; k];
        for (i, &a) in assign.iter().enumerate() {
            count[a] += 1;
            for d in 0..dim {
                sum[a * dim + d] += row(i)[d];
            }
        }
        for c in 0..k {
            if count[c] > 0 {
                for d in 0..dim {
                    centres[c * dim + d] = sum[c * dim + d] / count[c] as f64;
                }
            }
        }
    }
    centres
}

impl SparseGp {
    /// Fits the sparse GP of `kernel` (a latent covariance plus a white-noise term) to the
    /// `n` points `x` (row-major `n x dim`) and targets `y`: the inducing inputs as the module
    /// describes (or `inducing`, raw units, row-major `m x dim`, when given), then the bound
    /// maximised over the kernel's free log-hyperparameters from its own values and
    /// `restarts` seeded starts; the best bound wins (in start order, so the result does not
    /// depend on the thread count).
    pub fn fit(
        kernel: Kernel,
        x: &[f64],
        dim: usize,
        y: &[f64],
        inducing: Option<&[f64]>,
        opts: &SparseOptions,
    ) -> Result<Self, GpError> {
        kernel.validate().map_err(GpError::Kernel)?;
        let n = y.len();
        crate::gpr::check_data(x, dim, y)?;
        if !(opts.jitter.is_finite() && opts.jitter >= 0.0) || opts.inducing == 0 {
            return Err(GpError::Options(format!(
                "inducing inputs must be >= 1 (got {}) and the jitter finite and >= 0 (got {})",
                opts.inducing, opts.jitter
            )));
        }
        let (s2, _) = noise_of(&kernel, &x[..dim]);
        if s2.is_nan() || s2 <= 0.0 {
            return Err(GpError::Kernel(
                "the sparse GP needs a white-noise term (its likelihood's noise variance)".into(),
            ));
        }
        let norm = crate::gpr::normalisation(x, dim, y, opts.normalize_x, opts.normalize_y);
        let z: Vec<f64> = match inducing {
            Some(zr) => {
                if zr.is_empty() || zr.len() % dim != 0 {
                    return Err(GpError::Options(format!(
                        "{} inducing values do not form rows of dimension {dim}",
                        zr.len()
                    )));
                }
                if let Some(i) = zr.iter().position(|v| !v.is_finite()) {
                    return Err(GpError::NonFinite {
                        what: "inducing inputs",
                        row: i / dim,
                    });
                }
                norm.inputs(zr)
            }
            None if opts.inducing >= n => norm.inputs(x),
            None => kmeans(
                &norm.inputs(x),
                dim,
                opts.inducing,
                opts.seed,
                opts.kmeans_iterations,
            ),
        };
        Self::fit_normalised(kernel, x, dim, y, z, norm, opts)
    }

    /// The fit on raw data `x`, `y` with the normalised inducing inputs `z` and the
    /// normalisation `norm` given.
    fn fit_normalised(
        kernel: Kernel,
        x: &[f64],
        dim: usize,
        y: &[f64],
        z: Vec<f64>,
        norm: crate::gpr::Normalisation,
        opts: &SparseOptions,
    ) -> Result<Self, GpError> {
        let n = y.len();
        let (xn, yn) = (norm.inputs(x), norm.targets(y));
        let crate::gpr::Normalisation {
            x_mean,
            x_std,
            y_mean,
            y_std,
        } = norm;
        let data = Data {
            x: &xn,
            y: &yn,
            z: &z,
            dim,
            jitter: opts.jitter,
        };
        let (kernel, report) = if opts.optimize && kernel.n_free() > 0 {
            optimise(kernel, &data, opts)
        } else {
            (kernel, SparseReport::default())
        };
        let f = data.factors(&kernel).ok_or(GpError::NotPositiveDefinite {
            jitter: opts.jitter,
        })?;
        let m = data.m();
        let lp = &f.l * &f.lb;
        let ycol = Mat::from_fn(n, 1, |i, _| yn[i]);
        let b = &f.kuf * &ycol;
        let (noise, _) = noise_of(&kernel, &xn[..dim]);
        let mut gp = Self {
            kernel,
            options: opts.clone(),
            dim,
            n,
            x_raw: x.to_vec(),
            y_raw: y.to_vec(),
            x_mean,
            x_std,
            y_mean,
            y_std,
            z,
            l_uu: from_mat(&f.l),
            l_p: from_mat(&lp),
            b: (0..m).map(|i| b[(i, 0)]).collect(),
            w: Vec::new(),
            noise,
            bound: Some(f.bound),
            report,
        };
        gp.update_weights();
        Ok(gp)
    }

    /// `w = beta P^-1 b` through `L_P`.
    fn update_weights(&mut self) {
        let mut w = self.b.clone();
        forward(&self.l_p, &mut w);
        backward_t(&self.l_p, &mut w);
        for wi in &mut w {
            *wi /= self.noise;
        }
        self.w = w;
    }

    fn normalise(&self, x: &[f64]) -> Vec<f64> {
        (0..self.dim)
            .map(|d| (x[d] - self.x_mean[d]) / self.x_std[d])
            .collect()
    }

    fn check(&self, x: &[f64]) -> Result<(), GpError> {
        crate::gpr::check_point(x, self.dim)
    }

    /// `k(Z, x)` of a normalised point.
    fn k_u(&self, xn: &[f64]) -> Vec<f64> {
        if let Some(f) = FastRbf::of(&self.kernel, self.dim) {
            return self.z.chunks(self.dim).map(|za| f.k(za, xn)).collect();
        }
        self.z
            .chunks(self.dim)
            .map(|za| self.kernel.eval(za, xn, false))
            .collect()
    }

    /// The posterior mean at `x` (raw units), O(m).
    pub fn predict_mean(&self, x: &[f64]) -> Result<f64, GpError> {
        self.check(x)?;
        let k = self.k_u(&self.normalise(x));
        let mean: f64 = k.iter().zip(&self.w).map(|(a, b)| a * b).sum();
        Ok(self.y_mean + self.y_std * mean)
    }

    /// The posterior mean and the latent variance at `x` (raw units, white noise excluded),
    /// O(m^2): `k** - |L^-1 k*|^2 + |L_P^-1 k*|^2`.
    pub fn predict_mean_var(&self, x: &[f64]) -> Result<(f64, f64), GpError> {
        self.check(x)?;
        let xn = self.normalise(x);
        let k = self.k_u(&xn);
        let mean: f64 = k.iter().zip(&self.w).map(|(a, b)| a * b).sum();
        let solve = |l: &[f64]| {
            let mut v = k.clone();
            forward(l, &mut v);
            v.iter().map(|x| x * x).sum::<f64>()
        };
        let var =
            (self.kernel.eval(&xn, &xn, false) - solve(&self.l_uu) + solve(&self.l_p)).max(0.0);
        Ok((
            self.y_mean + self.y_std * mean,
            self.y_std * self.y_std * var,
        ))
    }

    /// Posterior means along a line: `out[k] = m(x_k)`, `x_k` = `x` with input `dim` set to
    /// `x[dim] + k dt` (raw units). For the paper's kernels each inducing input's covariance
    /// along the line is `exp(a + b k + c k^2)`, evaluated by the recurrence of its ratio
    /// (two exponentials per inducing input, then products: an error of about `k` ulp after
    /// `k` points); other kernels, one [`Self::predict_mean`] per point.
    pub fn predict_mean_line(
        &self,
        x: &[f64],
        dim: usize,
        dt: f64,
        out: &mut [f64],
    ) -> Result<(), GpError> {
        crate::gpr::check_line(x, self.dim, dim, dt)?;
        let Some(f) = FastRbf::of(&self.kernel, self.dim) else {
            let mut p = x.to_vec();
            for (k, o) in out.iter_mut().enumerate() {
                p[dim] = x[dim] + k as f64 * dt;
                *o = self.predict_mean(&p)?;
            }
            return Ok(());
        };
        let xn = self.normalise(x);
        let dtn = dt / self.x_std[dim];
        let w_d = f.inv_l2[dim];
        out.fill(0.0);
        for (za, wa) in self.z.chunks(self.dim).zip(&self.w) {
            // -1/2 r2(k) = a + b k + c k^2 with the line's offset d = x_dim - z_dim.
            let r2: f64 = za
                .iter()
                .zip(&xn)
                .zip(&f.inv_l2)
                .map(|((p, q), w)| (q - p) * (q - p) * w)
                .sum();
            let d = xn[dim] - za[dim];
            let (a, b, c) = (-0.5 * r2, -d * dtn * w_d, -0.5 * dtn * dtn * w_d);
            let mut term = wa * f.s2 * a.exp();
            let mut ratio = (b + c).exp();
            let step = (2.0 * c).exp();
            for o in out.iter_mut() {
                *o += term;
                term *= ratio;
                ratio *= step;
            }
        }
        for o in out.iter_mut() {
            *o = self.y_mean + self.y_std * *o;
        }
        Ok(())
    }

    /// The noise variance of an observation in raw units.
    pub fn noise_variance(&self) -> f64 {
        self.noise * self.y_std * self.y_std
    }

    /// Learns one observation `(x, y)` with the hyperparameters, the inducing inputs and the
    /// normalisation kept: `P += beta k k'` by a rank-one update of its factor and
    /// `Kuf y += k y`, O(m^2). Equals a fit on all the data with the same (fixed) settings.
    pub fn add_observation(&mut self, x: &[f64], y: f64) -> Result<(), GpError> {
        self.check(x)?;
        if !y.is_finite() {
            return Err(GpError::NonFinite {
                what: "targets",
                row: 0,
            });
        }
        let k = self.k_u(&self.normalise(x));
        let yn = (y - self.y_mean) / self.y_std;
        let m = k.len();
        // Rank-one Cholesky update of L_P with sqrt(beta) k (Golub & Van Loan, alg. 6.5.4
        // in its column form), in place in the column-major storage.
        let l = &mut self.l_p;
        let mut v: Vec<f64> = k.iter().map(|ki| ki / self.noise.sqrt()).collect();
        for j in 0..m {
            let col = &mut l[j * m..(j + 1) * m];
            let ljj = col[j];
            let r = (ljj * ljj + v[j] * v[j]).sqrt();
            let (c, s) = (r / ljj, v[j] / ljj);
            col[j] = r;
            for i in j + 1..m {
                col[i] = (col[i] + s * v[i]) / c;
                v[i] = c * v[i] - s * col[i];
            }
        }
        for (bi, ki) in self.b.iter_mut().zip(&k) {
            *bi += ki * yn;
        }
        self.n += 1;
        self.x_raw.extend_from_slice(x);
        self.y_raw.push(y);
        self.bound = None;
        self.update_weights();
        Ok(())
    }

    /// The posterior mean at `x` and its input gradient written into `grad` (raw units),
    /// `dm/dx = y_std sum_a w_a dk(x, z_a)/dx / x_std`, O(m).
    pub fn predict_mean_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64, GpError> {
        self.check(x)?;
        if grad.len() != self.dim {
            return Err(GpError::ShapeMismatch {
                inputs: grad.len(),
                dim: self.dim,
                targets: 1,
            });
        }
        let xn = self.normalise(x);
        grad.fill(0.0);
        let mut mean = 0.0;
        if let Some(f) = FastRbf::of(&self.kernel, self.dim) {
            for (za, wa) in self.z.chunks(self.dim).zip(&self.w) {
                let k = f.k(za, &xn);
                mean += wa * k;
                for d in 0..self.dim {
                    grad[d] -= wa * k * (xn[d] - za[d]) * f.inv_l2[d];
                }
            }
        } else {
            for (za, wa) in self.z.chunks(self.dim).zip(&self.w) {
                mean += wa * self.kernel.eval(za, &xn, false);
                self.kernel.add_grad_input(&xn, za, *wa, grad);
            }
        }
        for (g, sd) in grad.iter_mut().zip(&self.x_std) {
            *g *= self.y_std / sd;
        }
        Ok(self.y_mean + self.y_std * mean)
    }

    /// Mean, latent variance and their input gradients at `x` (raw units), O(m^2):
    /// `dvar/dx = -2 (Kuu^-1 k*)' dk*/dx + 2 (P^-1 k*)' dk*/dx` (a stationary kernel's
    /// `k(x, x)` does not move).
    pub fn predict(&self, x: &[f64]) -> Result<crate::Prediction, GpError> {
        self.check(x)?;
        let xn = self.normalise(x);
        let k = self.k_u(&xn);
        let half = |l: &[f64]| {
            let mut v = k.clone();
            forward(l, &mut v);
            let q: f64 = v.iter().map(|x| x * x).sum();
            backward_t(l, &mut v);
            (q, v)
        };
        let (q_uu, kuu_k) = half(&self.l_uu);
        let (q_p, p_k) = half(&self.l_p);
        let var = (self.kernel.eval(&xn, &xn, false) - q_uu + q_p).max(0.0);
        let mut mg = vec![0.0; self.dim];
        let mut vg = vec![0.0; self.dim];
        let mut mean = 0.0;
        let fast = FastRbf::of(&self.kernel, self.dim);
        for (a, za) in self.z.chunks(self.dim).enumerate() {
            mean += self.w[a] * k[a];
            let wv = 2.0 * (p_k[a] - kuu_k[a]);
            match &fast {
                // dk(x, z)/dx_d = -k (x_d - z_d) / l_d^2.
                Some(f) => {
                    for d in 0..self.dim {
                        let g = -k[a] * (xn[d] - za[d]) * f.inv_l2[d];
                        mg[d] += self.w[a] * g;
                        vg[d] += wv * g;
                    }
                }
                None => {
                    self.kernel.add_grad_input(&xn, za, self.w[a], &mut mg);
                    self.kernel.add_grad_input(&xn, za, wv, &mut vg);
                }
            }
        }
        let s2 = self.y_std * self.y_std;
        Ok(crate::Prediction {
            mean: self.y_mean + self.y_std * mean,
            variance: s2 * var,
            mean_grad: mg
                .iter()
                .zip(&self.x_std)
                .map(|(g, sd)| g * self.y_std / sd)
                .collect(),
            variance_grad: vg
                .iter()
                .zip(&self.x_std)
                .map(|(g, sd)| g * s2 / sd)
                .collect(),
        })
    }

    /// The prior variance `k(x, x)` of the latent function in raw units (stationary kernels).
    pub fn prior_variance(&self) -> f64 {
        let z = vec![0.0; self.dim];
        self.y_std * self.y_std * self.kernel.eval(&z, &z, false)
    }

    /// The raw training inputs (row-major, with every added observation).
    pub fn training_inputs(&self) -> &[f64] {
        &self.x_raw
    }

    /// The same model fitted again on the rows `keep` selects, with its hyperparameters,
    /// inducing inputs and normalisation (a way to drop observations).
    pub fn refit(&self, keep: impl Fn(usize) -> bool) -> Result<Self, GpError> {
        self.refit_with(keep, false)
    }

    /// The bound maximised again on every point the model holds, from its present
    /// hyperparameters, without restarts, with its inducing inputs and normalisation.
    pub fn refit_hyperparameters(&self) -> Result<Self, GpError> {
        self.refit_with(|_| true, true)
    }

    fn refit_with(&self, keep: impl Fn(usize) -> bool, optimize: bool) -> Result<Self, GpError> {
        let dim = self.dim;
        let rows: Vec<usize> = (0..self.y_raw.len()).filter(|&i| keep(i)).collect();
        if rows.is_empty() {
            return Err(GpError::EmptyData);
        }
        let x: Vec<f64> = rows
            .iter()
            .flat_map(|&i| self.x_raw[i * dim..(i + 1) * dim].iter().copied())
            .collect();
        let y: Vec<f64> = rows.iter().map(|&i| self.y_raw[i]).collect();
        let opts = SparseOptions {
            optimize,
            restarts: 0,
            ..self.options.clone()
        };
        let norm = crate::gpr::Normalisation {
            x_mean: self.x_mean.clone(),
            x_std: self.x_std.clone(),
            y_mean: self.y_mean,
            y_std: self.y_std,
        };
        let mut out = Self::fit_normalised(
            self.kernel.clone(),
            &x,
            dim,
            &y,
            self.z.clone(),
            norm,
            &opts,
        )?;
        out.options = self.options.clone();
        Ok(out)
    }

    /// The variational bound at the fit (normalised targets, as the exact GP's likelihood);
    /// `None` after an online update.
    pub fn bound(&self) -> Option<f64> {
        self.bound
    }

    /// The fitted kernel.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    /// Inducing inputs `m`.
    pub fn inducing(&self) -> usize {
        self.b.len()
    }

    /// The inducing inputs in raw units, row-major `m x dim`.
    pub fn inducing_inputs(&self) -> Vec<f64> {
        self.z
            .chunks(self.dim)
            .flat_map(|r| {
                (0..self.dim)
                    .map(|d| r[d] * self.x_std[d] + self.x_mean[d])
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// Training points seen.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Never true for a fitted model.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// How the search went.
    pub fn report(&self) -> &SparseReport {
        &self.report
    }

    /// The bound and its gradient with respect to the free log-hyperparameters `theta` of this
    /// model's kernel, on new data `x`, `y` normalised as this model's and its inducing inputs
    /// (for tests and studies of the bound).
    pub fn bound_at(
        &self,
        theta: &[f64],
        x: &[f64],
        y: &[f64],
    ) -> Result<(f64, Vec<f64>), GpError> {
        let mut k = self.kernel.clone();
        k.set_theta(theta)?;
        let xn: Vec<f64> = x.chunks(self.dim).flat_map(|r| self.normalise(r)).collect();
        let yn: Vec<f64> = y.iter().map(|v| (v - self.y_mean) / self.y_std).collect();
        let data = Data {
            x: &xn,
            y: &yn,
            z: &self.z,
            dim: self.dim,
            jitter: self.options.jitter,
        };
        let mut g = vec![0.0; k.n_free()];
        let f = data
            .neg_bound(&k, Some(&mut g))
            .ok_or(GpError::NotPositiveDefinite {
                jitter: self.options.jitter,
            })?;
        Ok((-f, g.iter().map(|v| -v).collect()))
    }

    /// Saves the model as JSON.
    pub fn to_json(&self) -> Result<String, GpError> {
        serde_json::to_string(self).map_err(|e| GpError::Io(e.to_string()))
    }

    /// Loads a model [`SparseGp::to_json`] wrote.
    pub fn from_json(text: &str) -> Result<Self, GpError> {
        let gp: Self = serde_json::from_str(text).map_err(|e| GpError::Io(e.to_string()))?;
        let m = gp.b.len();
        if gp.dim == 0
            || gp.z.len() != m * gp.dim
            || gp.l_uu.len() != m * m
            || gp.l_p.len() != m * m
            || gp.w.len() != m
            || gp.x_mean.len() != gp.dim
            || gp.x_std.len() != gp.dim
            || gp.x_raw.len() != gp.y_raw.len() * gp.dim
        {
            return Err(GpError::Io("sparse GP file: inconsistent sizes".into()));
        }
        Ok(gp)
    }
}

/// Maximises the bound from the kernel's values and `restarts` seeded starts, in parallel;
/// the best in start order wins. Above `restart_rows` training rows the starts search a
/// seeded subsample's bound and the best of them is searched again on all the rows.
fn optimise(kernel: Kernel, data: &Data<'_>, opts: &SparseOptions) -> (Kernel, SparseReport) {
    use rayon::prelude::*;
    let bounds = kernel.log_bounds();
    let starts = crate::gpr::starts(&kernel, opts.restarts, opts.seed);
    let n = data.n();
    let sub = (opts.restart_rows > 0 && n > opts.restart_rows && starts.len() > 1).then(|| {
        // A seeded draw of restart_rows rows without replacement (a partial Fisher-Yates
        // shuffle), kept in their order.
        let mut idx: Vec<usize> = (0..n).collect();
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5eed_5ab5_a3b1_e000);
        for i in 0..opts.restart_rows {
            let j = r.random_range(i..n);
            idx.swap(i, j);
        }
        let mut rows = idx[..opts.restart_rows].to_vec();
        rows.sort_unstable();
        let x: Vec<f64> = rows
            .iter()
            .flat_map(|&i| data.xi(i).iter().copied())
            .collect();
        let y: Vec<f64> = rows.iter().map(|&i| data.y[i]).collect();
        (x, y)
    });
    let searched = match &sub {
        Some((x, y)) => Data {
            x,
            y,
            z: data.z,
            dim: data.dim,
            jitter: data.jitter,
        },
        None => Data { ..*data },
    };
    let search = |d: &Data<'_>, s: &[f64], first_step: bool| {
        let mut work = kernel.clone();
        let mut f = |theta: &[f64], g: Option<&mut [f64]>| {
            if work.set_theta(theta).is_err() {
                return BAD;
            }
            d.neg_bound(&work, g).unwrap_or(BAD)
        };
        let first = if first_step {
            cauchy_step(&mut f, s, &bounds).map_or_else(|| s.to_vec(), |(x, _)| x)
        } else {
            s.to_vec()
        };
        let r = minimize_box(f, &first, &bounds, opts.max_iter, opts.gtol, opts.ftol);
        (r.f, r.x, Some(r.termination))
    };
    let results: Vec<(f64, Vec<f64>, Option<Termination>)> = starts
        .par_iter()
        .map(|s| search(&searched, s, true))
        .collect();
    let mut report = SparseReport::default();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for (i, (f, theta, term)) in results.into_iter().enumerate() {
        report
            .bounds
            .push(if f < BAD { -f } else { f64::NEG_INFINITY });
        report.terminations.push(term);
        if f < BAD && best.as_ref().is_none_or(|(bf, _)| f < *bf) {
            best = Some((f, theta));
            report.best = Some(i);
        }
    }
    if sub.is_some() {
        if let Some((_, theta)) = &best {
            let (f, t, _) = search(data, theta, false);
            if f < BAD {
                best = Some((f, t));
            }
        }
    }
    let mut out = kernel;
    if let Some((_, theta)) = best {
        let _ = out.set_theta(&theta);
    }
    (out, report)
}
