//! What a Gaussian process asks of its covariance function, as one interface
//! (the crate-internal trait `Covariance`) that each kernel implements in its own way:
//!
//! * the Gram matrix `K = k(X, X) + jitter I` (lower triangle) and the likelihood gradient's
//!   contraction of each Gram derivative,
//!   `g_p = 1/2 alpha^T dK/dtheta_p alpha - 1/2 tr(K^-1 dK/dtheta_p)`, `alpha = K^-1 y`;
//! * the cross-covariance `k(X, x*)` of a test point, weighted sums `sum_i w_i k(x*, x_i)` and
//!   their input gradients;
//! * the prior `k(x*, x*)` of a test point and `k(x, x) + noise` of a training point.
//!
//! Two implementations: [`ScaledRbf`], `s2 exp(-1/2 sum_d (x_d - x'_d)^2 / l_d^2) + n2 delta`
//! with one length scale (isotropic, the paper's kernel) or one per input (ARD), with the
//! vectorised exponentials of `simd` and the pairwise squared distances shared by the
//! restarts of a fit; and the kernel tree itself ([`Kernel`]), one recursive evaluation per
//! pair, for every other kernel. [`Compiled::of`] chooses: a kernel that is a scaled RBF plus
//! optional white noise is recognised however its sums and products are ordered or nested,
//! and its gradient is reported in the tree's own order of hyperparameters.
//!
//! This is also the seam where sparse or online GPs plug in: they need the same
//! quantities of the same kernels.

use std::borrow::Cow;

use faer::Mat;

use crate::kernel::{sq_dist, Hyper, Kernel};
use crate::simd;

/// The training inputs a prediction reads: normalised rows (`n x dim`, row-major) and the
/// same inputs column by column, zero-padded to `n_pad` (a multiple of `simd::PAD`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Inputs<'a> {
    pub rows: &'a [f64],
    pub dim: usize,
    pub cols: simd::Columns<'a>,
}

impl Inputs<'_> {
    fn n(&self) -> usize {
        self.rows.len() / self.dim
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.dim..(i + 1) * self.dim]
    }
}

/// The training inputs of a likelihood evaluation with the pairwise quantities a kernel may
/// keep across evaluations: squared distances (`n x n`, column-major, symmetric) and
/// per-dimension squared differences (`dim` such blocks), each made on first use or shared by
/// the restarts of one fit; and a work column.
pub(crate) struct Pairs<'a> {
    pub x: &'a [f64],
    pub dim: usize,
    pub r2: Cow<'a, [f64]>,
    pub d2: Cow<'a, [f64]>,
    w: Vec<f64>,
}

impl<'a> Pairs<'a> {
    /// The pairs of `x` (`n x dim`, row-major), with precomputed `r2` ([`sq_dists`]) and `d2`
    /// ([`sq_diffs`]), either of which may be empty.
    pub fn new(x: &'a [f64], dim: usize, r2: &'a [f64], d2: &'a [f64]) -> Self {
        Self {
            x,
            dim,
            r2: Cow::Borrowed(r2),
            d2: Cow::Borrowed(d2),
            w: Vec::new(),
        }
    }

    fn n(&self) -> usize {
        self.x.len() / self.dim
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.x[i * self.dim..(i + 1) * self.dim]
    }
}

/// Squared distances of the rows of `x` (`n x dim`, row-major): `n x n`, column-major, symmetric.
pub(crate) fn sq_dists(x: &[f64], dim: usize) -> Vec<f64> {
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
pub(crate) fn sq_diffs(x: &[f64], dim: usize) -> Vec<f64> {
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

/// A covariance function as the GP evaluates it (see the module notes). Test points are never
/// "the same" as a training point: white noise acts only on a training point's own pair.
pub(crate) trait Covariance {
    /// `k(a, b)` of two test points (no white noise).
    fn k(&self, a: &[f64], b: &[f64]) -> f64;

    /// `k(x, x)` of a test point, the prior variance of the latent function (no noise).
    fn prior(&self, x: &[f64]) -> f64 {
        self.k(x, x)
    }

    /// `k(x, x)` of `x` as a training point, white noise included.
    fn k_same(&self, x: &[f64]) -> f64;

    /// `out_i = k(x, x_i)` for every training input (`out.len() >=` the padded length; the
    /// padded entries are left at `0` or set to the kernel of the padding, never read).
    fn cross(&self, t: &Inputs<'_>, x: &[f64], out: &mut [f64]);

    /// `sum_i w_i k(x, x_i)` and, with `grad` (length `dim`), its gradient in `x`
    /// (`w` zero-padded to the padded length).
    fn weighted_sum(&self, t: &Inputs<'_>, x: &[f64], w: &[f64], grad: Option<&mut [f64]>) -> f64;

    /// `out_k = sum_i w_i k(x_k, x_i)` at the points `x_k` = `x` with input `dim` set to
    /// `x[dim] + k dt`, `k < out.len()`, where the kernel has a cheaper form than one
    /// [`Covariance::weighted_sum`] per point; `false` (nothing written) where it has none.
    fn line_sums(
        &self,
        _t: &Inputs<'_>,
        _x: &[f64],
        _dim: usize,
        _dt: f64,
        _w: &[f64],
        _out: &mut [f64],
    ) -> bool {
        false
    }

    /// `gm += sum_i wm_i dk(x, x_i)/dx` and `gv += sum_i wv_i dk(x, x_i)/dx`, with `kx` the
    /// cross-covariance of [`Covariance::cross`].
    #[allow(clippy::too_many_arguments)]
    fn input_gradients(
        &self,
        t: &Inputs<'_>,
        x: &[f64],
        kx: &[f64],
        wm: &[f64],
        wv: &[f64],
        gm: &mut [f64],
        gv: &mut [f64],
    );

    /// The lower triangle of `K = k(X, X) + jitter I` into `k` (`n x n`; the strict upper
    /// triangle is not written, or written with values nothing reads).
    fn gram(&self, pairs: &mut Pairs<'_>, jitter: f64, k: &mut Mat<f64>);

    /// `out_p = 1/2 alpha^T dK/dtheta_p alpha - 1/2 tr(K^-1 dK/dtheta_p)` for every free
    /// log-hyperparameter (the gradient of `log p`), from the Gram matrix `k` this kernel
    /// filled with `jitter`, `alpha = K^-1 y` and the lower triangle of `K^-1`. `None` if a
    /// quantity it needs is missing.
    fn lml_gradient(
        &self,
        pairs: &Pairs<'_>,
        jitter: f64,
        k: &Mat<f64>,
        alpha: &[f64],
        kinv: &Mat<f64>,
        out: &mut [f64],
    ) -> Option<()>;
}

impl Covariance for Kernel {
    fn k(&self, a: &[f64], b: &[f64]) -> f64 {
        self.eval(a, b, false)
    }

    fn k_same(&self, x: &[f64]) -> f64 {
        self.eval(x, x, true)
    }

    fn cross(&self, t: &Inputs<'_>, x: &[f64], out: &mut [f64]) {
        for i in 0..t.n() {
            out[i] = self.eval(x, t.row(i), false);
        }
    }

    fn weighted_sum(&self, t: &Inputs<'_>, x: &[f64], w: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let mut m = 0.0;
        match grad {
            None => {
                for i in 0..t.n() {
                    m += w[i] * self.eval(x, t.row(i), false);
                }
            }
            Some(g) => {
                g.fill(0.0);
                for i in 0..t.n() {
                    m += w[i] * self.eval(x, t.row(i), false);
                    self.add_grad_input(x, t.row(i), w[i], g);
                }
            }
        }
        m
    }

    fn input_gradients(
        &self,
        t: &Inputs<'_>,
        x: &[f64],
        _kx: &[f64],
        wm: &[f64],
        wv: &[f64],
        gm: &mut [f64],
        gv: &mut [f64],
    ) {
        for i in 0..t.n() {
            self.add_grad_input(x, t.row(i), wm[i], gm);
        }
        for i in 0..t.n() {
            self.add_grad_input(x, t.row(i), wv[i], gv);
        }
    }

    fn gram(&self, pairs: &mut Pairs<'_>, jitter: f64, k: &mut Mat<f64>) {
        let n = pairs.n();
        for j in 0..n {
            for i in j..n {
                let v = self.eval(pairs.row(i), pairs.row(j), i == j);
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
            k[(j, j)] += jitter;
        }
    }

    /// `1/2 sum_ij (alpha_i alpha_j - Kinv_ij) dK_ij` over the symmetric matrix, from its lower
    /// triangle, with `dK_ij` evaluated pair by pair through the tree.
    fn lml_gradient(
        &self,
        pairs: &Pairs<'_>,
        _jitter: f64,
        _k: &Mat<f64>,
        alpha: &[f64],
        kinv: &Mat<f64>,
        out: &mut [f64],
    ) -> Option<()> {
        let n = pairs.n();
        let m = self.n_free();
        if out.len() != m {
            return None;
        }
        let mut g = vec![0.0; m];
        out.fill(0.0);
        for j in 0..n {
            let aj = alpha[j];
            for i in j..n {
                self.eval_grad(pairs.row(i), pairs.row(j), i == j, &mut g);
                let wij = if i == j {
                    0.5 * (aj * aj - kinv[(j, j)])
                } else {
                    alpha[i] * aj - kinv[(i, j)]
                };
                for (o, gp) in out.iter_mut().zip(&g) {
                    *o += wij * gp;
                }
            }
        }
        Some(())
    }
}

/// Which hyperparameter of a [`ScaledRbf`] a free log-hyperparameter is, in the order of the
/// kernel tree it was recognised in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// The signal variance `s2`.
    Variance,
    /// The length scale of input `d` (the only one, `d = 0`, for the isotropic kernel).
    Length(usize),
    /// The white-noise variance `n2`.
    Noise,
}

/// `s2 exp(-1/2 sum_d (x_d - x'_d)^2 / l_d^2) + n2 [same training point]`: one length scale for
/// every input (isotropic, `ard == false`) or one per input (ARD); without a constant factor
/// `s2` is a fixed 1, without a white term there is no noise.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaledRbf {
    /// Signal variance.
    pub variance: Hyper,
    /// The length scale (isotropic) or one per input dimension (ARD).
    pub lengths: Vec<Hyper>,
    /// White-noise variance, if the kernel has that term.
    pub noise: Option<Hyper>,
    /// One length scale per input.
    pub ard: bool,
    /// The free hyperparameters in the kernel tree's order ([`Kernel::theta`]).
    pub slots: Vec<Slot>,
}

/// The gradient halves `(1/2 alpha^T M alpha, 1/2 tr(K^-1 M))` of a [`ScaledRbf`] kernel, `M`
/// its Gram derivative by the variance, each free length scale and the noise (up to the factors
/// `1 / l^2` and `n2`).
pub(crate) struct RbfTraces {
    pub variance: (f64, f64),
    pub lengths: Vec<(f64, f64)>,
    pub noise: (f64, f64),
}

impl ScaledRbf {
    /// The kernel as a scaled RBF, if it is one: a sum (in any order and nesting) of one
    /// product term and at most one `White`, the product (in any order and nesting) of at most
    /// one `Constant` and exactly one `Rbf` or `Ard`.
    pub fn of(kernel: &Kernel) -> Option<Self> {
        let mut terms = Vec::new();
        flatten(kernel, true, &mut terms);
        let mut product = None;
        let mut noise = None;
        for t in terms {
            match t {
                Kernel::White { noise: h } if noise.is_none() => noise = Some(*h),
                Kernel::White { .. } => return None,
                other if product.is_none() => product = Some(other),
                _ => return None,
            }
        }
        let mut factors = Vec::new();
        flatten(product?, false, &mut factors);
        let mut variance = None;
        let mut lengths = None;
        for f in factors {
            match f {
                Kernel::Constant { variance: h } if variance.is_none() => variance = Some(*h),
                Kernel::Rbf { length_scale } if lengths.is_none() => {
                    lengths = Some((vec![*length_scale], false));
                }
                Kernel::Ard { length_scales } if lengths.is_none() => {
                    lengths = Some((length_scales.clone(), true));
                }
                _ => return None,
            }
        }
        let (lengths, ard) = lengths?;
        let mut slots = Vec::new();
        slots_of(kernel, &mut slots);
        Some(Self {
            variance: variance.unwrap_or(Hyper::fixed(1.0)),
            lengths,
            noise,
            ard,
            slots,
        })
    }

    /// The free hyperparameters are in the order `Constant * Rbf|Ard (+ White)` gives them:
    /// variance, lengths, noise.
    pub fn is_standard_order(&self) -> bool {
        self.slots.windows(2).all(|w| rank(w[0]) < rank(w[1]))
    }

    /// The Gram diagonal's addition to `s2 E`: the noise and the jitter.
    pub(crate) fn diag(&self, jitter: f64) -> f64 {
        self.noise.map_or(0.0, |h| h.value) + jitter
    }

    /// `exp(-1/2 sum_d (a_d - b_d)^2 / l_d^2)`, as the kernel tree evaluates it.
    fn unit(&self, a: &[f64], b: &[f64]) -> f64 {
        if self.ard {
            let mut s = 0.0;
            for ((x, y), l) in a.iter().zip(b).zip(&self.lengths) {
                let d = (x - y) / l.value;
                s += d * d;
            }
            (-0.5 * s).exp()
        } else {
            let l = self.lengths[0].value;
            (-0.5 * sq_dist(a, b) / (l * l)).exp()
        }
    }

    /// The vectorised path (at most 8 inputs): the signal variance, the exponent's
    /// [`simd::Scale`] (`-1 / (2 l^2)`, or `-1 / (2 l_d^2)` per input for ARD) and each input's
    /// `1 / l_d^2`.
    fn fast(&self, dim: usize) -> Option<(f64, simd::Scale, [f64; 8])> {
        if dim > 8 || (self.ard && self.lengths.len() != dim) {
            return None;
        }
        let mut inv = [0.0; 8];
        for (d, v) in inv.iter_mut().enumerate().take(dim) {
            let l = self.lengths[if self.ard { d } else { 0 }].value;
            *v = 1.0 / (l * l);
        }
        let scale = if self.ard {
            let mut c = [0.0; 8];
            for d in 0..dim {
                c[d] = -0.5 * inv[d];
            }
            simd::Scale::PerDim(c)
        } else {
            let l = self.lengths[0].value;
            simd::Scale::Iso(-0.5 / (l * l))
        };
        Some((self.variance.value, scale, inv))
    }

    /// The [`RbfTraces`] of the Gram matrix `k` this kernel filled (its diagonal's addition
    /// `diag`): the variance's, one per free length scale (over all squared distances for the
    /// isotropic kernel, over its dimension's for ARD), and the noise's. `s2 E` is read off `k`
    /// as `K - diag I`.
    pub(crate) fn traces(
        &self,
        pairs: &Pairs<'_>,
        diag: f64,
        k: &Mat<f64>,
        alpha: &[f64],
        kinv: &Mat<f64>,
    ) -> Option<RbfTraces> {
        let n = pairs.n();
        let nn = n * n;
        let mut shared = None;
        let mut lengths = Vec::with_capacity(self.lengths.len());
        for (d, h) in self.lengths.iter().enumerate() {
            if h.fixed && shared.is_some() {
                continue;
            }
            let r2 = if self.ard {
                pairs.d2.get(d * nn..(d + 1) * nn)?
            } else {
                pairs.r2.get(..nn)?
            };
            let [v, l, noise] = traces_with(diag, r2, k, alpha, kinv);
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
}

/// The position of a slot in the standard order.
fn rank(s: Slot) -> usize {
    match s {
        Slot::Variance => 0,
        Slot::Length(d) => 1 + d,
        Slot::Noise => usize::MAX,
    }
}

/// The leaves of `k`'s nested sums (`sum`) or products into `out`, in tree order.
fn flatten<'a>(k: &'a Kernel, sum: bool, out: &mut Vec<&'a Kernel>) {
    match k {
        Kernel::Sum(a, b) if sum => {
            flatten(a, sum, out);
            flatten(b, sum, out);
        }
        Kernel::Product(a, b) if !sum => {
            flatten(a, sum, out);
            flatten(b, sum, out);
        }
        other => out.push(other),
    }
}

/// The slots of the free hyperparameters of a recognised kernel, in tree order.
fn slots_of(k: &Kernel, out: &mut Vec<Slot>) {
    match k {
        Kernel::Constant { variance: h } if !h.fixed => out.push(Slot::Variance),
        Kernel::Rbf { length_scale: h } if !h.fixed => out.push(Slot::Length(0)),
        Kernel::White { noise: h } if !h.fixed => out.push(Slot::Noise),
        Kernel::Ard { length_scales } => out.extend(
            length_scales
                .iter()
                .enumerate()
                .filter(|(_, h)| !h.fixed)
                .map(|(d, _)| Slot::Length(d)),
        ),
        Kernel::Sum(a, b) | Kernel::Product(a, b) => {
            slots_of(a, out);
            slots_of(b, out);
        }
        _ => {}
    }
}

/// For `M` = `s2 E`, `s2 E o R^2` and `I` (`E` the kernel's exponential, `R^2` the squared
/// distances `r2`, `n x n` column-major), the pairs `(1/2 alpha^T M alpha, 1/2 tr(K^-1 M))`,
/// summed over the lower triangle; `s2 E` is `K - diag I`.
fn traces_with(
    diag: f64,
    r2: &[f64],
    k: &Mat<f64>,
    alpha: &[f64],
    kinv: &Mat<f64>,
) -> [(f64, f64); 3] {
    let n = alpha.len();
    let isa = simd::isa();
    let (mut ds, mut ts, mut dl, mut tl, mut dn, mut tn) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for j in 0..n {
        let aj = alpha[j];
        let pjj = kinv[(j, j)];
        let se = k[(j, j)] - diag;
        ds += 0.5 * aj * aj * se;
        ts += 0.5 * pjj * se;
        dn += 0.5 * aj * aj;
        tn += 0.5 * pjj;
        let below = j + 1..n;
        let [a, t, ar, tr] = simd::trace_sums(
            isa,
            &alpha[below.clone()],
            &kinv.col_as_slice(j)[below.clone()],
            &k.col_as_slice(j)[below.clone()],
            &r2[j * n + j + 1..(j + 1) * n],
        );
        ds += aj * a;
        ts += t;
        dl += aj * ar;
        tl += tr;
    }
    [(ds, ts), (dl, tl), (dn, tn)]
}

impl Covariance for ScaledRbf {
    fn k(&self, a: &[f64], b: &[f64]) -> f64 {
        self.variance.value * self.unit(a, b)
    }

    fn prior(&self, _x: &[f64]) -> f64 {
        self.variance.value
    }

    fn k_same(&self, _x: &[f64]) -> f64 {
        self.variance.value + self.noise.map_or(0.0, |h| h.value)
    }

    fn cross(&self, t: &Inputs<'_>, x: &[f64], out: &mut [f64]) {
        match self.fast(t.dim) {
            Some((s2, c, _)) => simd::rbf_vector(simd::isa(), t.cols, x, c, s2, out),
            None => {
                for i in 0..t.n() {
                    out[i] = self.k(x, t.row(i));
                }
            }
        }
    }

    /// `s2 sum_i w_i e_i` and `-s2 sum_i w_i e_i (x_d - x_{i,d}) / l_d^2` by
    /// [`simd::rbf_sums`].
    fn weighted_sum(&self, t: &Inputs<'_>, x: &[f64], w: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let Some((s2, c, inv_l2)) = self.fast(t.dim) else {
            let mut m = 0.0;
            let mut g = grad;
            if let Some(g) = g.as_deref_mut() {
                g.fill(0.0);
            }
            for i in 0..t.n() {
                let xi = t.row(i);
                let e = self.unit(x, xi);
                m += w[i] * (self.variance.value * e);
                if let Some(g) = g.as_deref_mut() {
                    self.add_input_grad(x, xi, e, w[i] * self.variance.value, g);
                }
            }
            return m;
        };
        let mut g = [0.0; 8];
        let m = simd::rbf_sums(simd::isa(), t.cols, x, c, w, grad.is_some(), &mut g);
        if let Some(out) = grad {
            for ((o, gd), il2) in out.iter_mut().zip(g).zip(inv_l2) {
                *o = if self.ard {
                    -s2 * gd * il2
                } else {
                    // (The isotropic kernel's own arithmetic, kept bit for bit.)
                    -s2 * gd / (self.lengths[0].value * self.lengths[0].value)
                };
            }
        }
        s2 * m
    }

    /// Along a line the exponential factorises: with `c` the line's input's `-1 / (2 l^2)`,
    /// `t_k = t_0 + k dt` and `e_{k,i} = exp(c (t_k - t_i)^2)`, the recurrences
    /// `e_{k+1,i} = e_{k,i} r_{k,i}` and `r_{k+1,i} = r_{k,i} q` with
    /// `r_{0,i} = exp(c (2 (t_0 - t_i) dt + dt^2))` and `q = exp(2 c dt^2)` give every point with
    /// two multiplications per training point instead of an exponential (the other inputs' part
    /// is one exponential per training point for the whole line). Each step adds a few
    /// rounding errors: after `m` points about `m^2` ulp of each term, `3e-13` of the round-off
    /// scale at 48 points. Declined (`false`) for a line so long or a length scale so short that
    /// a starting factor could leave the floating-point range.
    fn line_sums(
        &self,
        t: &Inputs<'_>,
        x: &[f64],
        dim: usize,
        dt: f64,
        w: &[f64],
        out: &mut [f64],
    ) -> bool {
        let n = t.n();
        if dim >= t.dim || out.is_empty() || !dt.is_finite() {
            return false;
        }
        let Some((s2, scale, _)) = self.fast(t.dim) else {
            return false;
        };
        let c = |d: usize| match scale {
            simd::Scale::Iso(c) => c,
            simd::Scale::PerDim(c) => c[d],
        };
        let cl = c(dim);
        let q = (2.0 * cl * dt * dt).exp();
        let n_pad = t.cols.n_pad;
        // The line's start: e_{0,i} = s2 exp(sum_d c_d (x_d - x_{i,d})^2), vectorised; the
        // ratios' arguments, checked before any exponential.
        let mut e = vec![0.0; n_pad];
        simd::rbf_vector(simd::isa(), t.cols, x, scale, s2, &mut e);
        let mut ar = vec![0.0; n_pad];
        for i in 0..n {
            let dl = x[dim] - t.row(i)[dim];
            // The recurrence's factors must stay representable: a start below e^-600 could
            // underflow where the line later passes the point, a ratio beyond e^600 overflow.
            // (A term that underflows through the other inputs' part is below e^-745 all
            // along the line: its flush is exact to the sum's rounding.)
            ar[i] = cl * (2.0 * dl * dt + dt * dt);
            if cl * dl * dl < -600.0 || ar[i].abs() > 600.0 {
                return false;
            }
            e[i] *= w[i];
        }
        e[n..].fill(0.0);
        let mut r = vec![0.0; n_pad];
        simd::exp_slice(simd::isa(), &ar, &mut r);
        // By blocks of eight training points kept in registers over the whole line, each
        // point's eight partial sums reduced at the end.
        let m = out.len();
        let mut acc = vec![[0.0f64; 8]; m];
        for (eb, rb) in e.chunks_exact(8).zip(r.chunks_exact(8)) {
            let mut ev: [f64; 8] = std::array::from_fn(|j| eb[j]);
            let mut rv: [f64; 8] = std::array::from_fn(|j| rb[j]);
            for a in acc.iter_mut() {
                for j in 0..8 {
                    a[j] += ev[j];
                    ev[j] *= rv[j];
                    rv[j] *= q;
                }
            }
        }
        for (o, a) in out.iter_mut().zip(&acc) {
            *o = ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
        }
        true
    }

    /// `dk_i/dx = -k_i (x - x_i) / l^2` (per dimension `l_d^2` for ARD), from the
    /// cross-covariance.
    fn input_gradients(
        &self,
        t: &Inputs<'_>,
        x: &[f64],
        kx: &[f64],
        wm: &[f64],
        wv: &[f64],
        gm: &mut [f64],
        gv: &mut [f64],
    ) {
        if let Some((_, _, inv_l2)) = self.fast(t.dim) {
            let l = self.lengths[0].value;
            let l2 = l * l;
            for i in 0..t.n() {
                let xi = t.row(i);
                if self.ard {
                    for d in 0..t.dim {
                        let a = kx[i] * inv_l2[d] * (x[d] - xi[d]);
                        gm[d] -= wm[i] * a;
                        gv[d] -= wv[i] * a;
                    }
                } else {
                    let a = kx[i] / l2;
                    for d in 0..t.dim {
                        let diff = x[d] - xi[d];
                        gm[d] -= wm[i] * a * diff;
                        gv[d] -= wv[i] * a * diff;
                    }
                }
            }
            return;
        }
        for i in 0..t.n() {
            let xi = t.row(i);
            let e = self.unit(x, xi);
            self.add_input_grad(x, xi, e, wm[i] * self.variance.value, gm);
            self.add_input_grad(x, xi, e, wv[i] * self.variance.value, gv);
        }
    }

    /// From the squared distances (isotropic, scaled by `1 / l^2`) or the per-dimension
    /// squared differences weighted by `1 / l_d^2` (ARD, summed per column), then
    /// `s2 exp(-r / 2)` with the CPU's widest vectors. Each column starts a few rows above the
    /// diagonal where that makes its length a multiple of the vector width (the upper triangle
    /// is never read), so only the first columns have a scalar tail.
    fn gram(&self, pairs: &mut Pairs<'_>, jitter: f64, k: &mut Mat<f64>) {
        let n = pairs.n();
        if !self.ard && pairs.r2.is_empty() {
            pairs.r2 = Cow::Owned(sq_dists(pairs.x, pairs.dim));
        }
        if self.ard && pairs.d2.is_empty() {
            pairs.d2 = Cow::Owned(sq_diffs(pairs.x, pairs.dim));
        }
        let inv_l2: Vec<f64> = self
            .lengths
            .iter()
            .map(|h| 1.0 / (h.value * h.value))
            .collect();
        let s2 = self.variance.value;
        let diag = self.diag(jitter);
        pairs.w.resize(n, 0.0);
        let isa = simd::isa();
        for j in 0..n {
            let start = n.saturating_sub((n - j).div_ceil(simd::PAD) * simd::PAD);
            let (c, r) = if self.ard {
                let w = &mut pairs.w[start..n];
                w.fill(0.0);
                for (d, c) in inv_l2.iter().enumerate() {
                    let col = &pairs.d2[(d * n + j) * n + start..(d * n + j + 1) * n];
                    for (wi, di) in w.iter_mut().zip(col) {
                        *wi += c * di;
                    }
                }
                (-0.5, &pairs.w[start..n])
            } else {
                let l = self.lengths[0].value;
                (-0.5 / (l * l), &pairs.r2[j * n + start..(j + 1) * n])
            };
            let col = &mut k.col_as_slice_mut(j)[start..];
            simd::scaled_exp_flush(isa, c, s2, r, col);
            col[j - start] += diag;
        }
    }

    /// `dK/dln s2 = s2 E`, `dK/dln l_d = s2 E o R_d^2 / l_d^2`, `dK/dln n2 = n2 I`, through
    /// [`ScaledRbf::traces`], written in the tree's order of hyperparameters.
    fn lml_gradient(
        &self,
        pairs: &Pairs<'_>,
        jitter: f64,
        k: &Mat<f64>,
        alpha: &[f64],
        kinv: &Mat<f64>,
        out: &mut [f64],
    ) -> Option<()> {
        if out.len() != self.slots.len() {
            return None;
        }
        let RbfTraces {
            variance: (ds, ts),
            lengths,
            noise: (dn, tn),
        } = self.traces(pairs, self.diag(jitter), k, alpha, kinv)?;
        let free: Vec<usize> = (0..self.lengths.len())
            .filter(|&d| !self.lengths[d].fixed)
            .collect();
        for (o, slot) in out.iter_mut().zip(&self.slots) {
            *o = match *slot {
                Slot::Variance => ds - ts,
                Slot::Length(d) => {
                    let j = free.iter().position(|&f| f == d)?;
                    let (dl, tl) = lengths[j];
                    let l = self.lengths[d].value;
                    (dl - tl) / (l * l)
                }
                Slot::Noise => (dn - tn) * self.noise?.value,
            };
        }
        Some(())
    }
}

impl ScaledRbf {
    /// `g -= scale e (x - x_i) / l_d^2`: the input gradient of `s2 e` with `scale = w s2`, as the
    /// kernel tree computes it.
    fn add_input_grad(&self, x: &[f64], xi: &[f64], e: f64, scale: f64, g: &mut [f64]) {
        for d in 0..x.len() {
            let l = if self.ard {
                self.lengths[d].value
            } else {
                self.lengths[0].value
            };
            g[d] -= scale * e * (x[d] - xi[d]) / (l * l);
        }
    }
}

/// A kernel ready to evaluate: recognised as a [`ScaledRbf`] or evaluated as a tree.
#[derive(Debug, Clone, PartialEq)]
pub enum Compiled {
    /// The scaled RBF with its vectorised paths.
    Rbf(ScaledRbf),
    /// Any other kernel, through its tree.
    Tree(Kernel),
}

impl Compiled {
    /// The covariance of `kernel` (see the module notes for which kernels are recognised).
    pub fn of(kernel: &Kernel) -> Self {
        match ScaledRbf::of(kernel) {
            Some(r) => Compiled::Rbf(r),
            None => Compiled::Tree(kernel.clone()),
        }
    }

    /// The kernel tree always, whatever its shape: the independent reference the tests hold
    /// the recognised kernels to.
    pub fn tree(kernel: &Kernel) -> Self {
        Compiled::Tree(kernel.clone())
    }

    /// The scaled RBF, if this kernel was recognised as one.
    pub fn as_rbf(&self) -> Option<&ScaledRbf> {
        match self {
            Compiled::Rbf(r) => Some(r),
            Compiled::Tree(_) => None,
        }
    }

    fn inner(&self) -> &dyn Covariance {
        match self {
            Compiled::Rbf(r) => r,
            Compiled::Tree(k) => k,
        }
    }
}

impl Covariance for Compiled {
    fn k(&self, a: &[f64], b: &[f64]) -> f64 {
        self.inner().k(a, b)
    }
    fn prior(&self, x: &[f64]) -> f64 {
        self.inner().prior(x)
    }
    fn k_same(&self, x: &[f64]) -> f64 {
        self.inner().k_same(x)
    }
    fn cross(&self, t: &Inputs<'_>, x: &[f64], out: &mut [f64]) {
        self.inner().cross(t, x, out)
    }
    fn weighted_sum(&self, t: &Inputs<'_>, x: &[f64], w: &[f64], grad: Option<&mut [f64]>) -> f64 {
        self.inner().weighted_sum(t, x, w, grad)
    }
    fn line_sums(
        &self,
        t: &Inputs<'_>,
        x: &[f64],
        dim: usize,
        dt: f64,
        w: &[f64],
        out: &mut [f64],
    ) -> bool {
        self.inner().line_sums(t, x, dim, dt, w, out)
    }
    fn input_gradients(
        &self,
        t: &Inputs<'_>,
        x: &[f64],
        kx: &[f64],
        wm: &[f64],
        wv: &[f64],
        gm: &mut [f64],
        gv: &mut [f64],
    ) {
        self.inner().input_gradients(t, x, kx, wm, wv, gm, gv)
    }
    fn gram(&self, pairs: &mut Pairs<'_>, jitter: f64, k: &mut Mat<f64>) {
        self.inner().gram(pairs, jitter, k)
    }
    fn lml_gradient(
        &self,
        pairs: &Pairs<'_>,
        jitter: f64,
        k: &Mat<f64>,
        alpha: &[f64],
        kinv: &Mat<f64>,
        out: &mut [f64],
    ) -> Option<()> {
        self.inner()
            .lml_gradient(pairs, jitter, k, alpha, kinv, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(v: f64) -> Hyper {
        Hyper::new(v, 1e-3, 1e3)
    }

    #[test]
    fn a_scaled_rbf_is_recognised_in_any_order_with_its_slots() {
        let (s, l, n) = (h(1.3), h(0.7), h(0.01));
        let standard = Kernel::constant_rbf_white(s, l, n);
        let r = ScaledRbf::of(&standard).unwrap();
        assert_eq!(r.slots, [Slot::Variance, Slot::Length(0), Slot::Noise]);
        assert!(r.is_standard_order() && !r.ard);
        // White first, Rbf before Constant.
        let swapped = Kernel::Sum(
            Box::new(Kernel::White { noise: n }),
            Box::new(Kernel::Product(
                Box::new(Kernel::Rbf { length_scale: l }),
                Box::new(Kernel::Constant { variance: s }),
            )),
        );
        let r2 = ScaledRbf::of(&swapped).unwrap();
        assert_eq!(r2.slots, [Slot::Noise, Slot::Length(0), Slot::Variance]);
        assert!(!r2.is_standard_order());
        assert_eq!((r2.variance, r2.noise), (s, Some(n)));
        // ARD with a fixed length scale, no noise, no constant.
        let ard = Kernel::Ard {
            length_scales: vec![h(0.5), Hyper::fixed(2.0)],
        };
        let r3 = ScaledRbf::of(&ard).unwrap();
        assert_eq!(r3.slots, [Slot::Length(0)]);
        assert!(r3.ard && r3.variance.fixed && r3.noise.is_none());
        // Not a scaled RBF: two constants, two RBFs, two noises, a sum inside the product.
        let c = || Box::new(Kernel::Constant { variance: s });
        let rbf = || Box::new(Kernel::Rbf { length_scale: l });
        let w = || Box::new(Kernel::White { noise: n });
        for k in [
            Kernel::Product(c(), Box::new(Kernel::Product(c(), rbf()))),
            Kernel::Product(rbf(), rbf()),
            Kernel::Sum(Box::new(Kernel::Sum(rbf(), w())), w()),
            Kernel::Product(c(), Box::new(Kernel::Sum(rbf(), w()))),
            Kernel::Constant { variance: s },
        ] {
            assert!(ScaledRbf::of(&k).is_none(), "{k:?}");
        }
    }

    /// Every quantity of the interface, recognised kernel against its own tree, for the
    /// standard and a reordered isotropic kernel and an ARD kernel: the Gram matrix, the
    /// likelihood gradient's contraction (in tree order), the cross-covariance, the weighted
    /// sums and their gradients.
    #[test]
    fn recognised_kernels_agree_with_their_tree() {
        let (s, l, n) = (h(1.3), h(0.7), h(0.01));
        let swapped = Kernel::Sum(
            Box::new(Kernel::White { noise: n }),
            Box::new(Kernel::Product(
                Box::new(Kernel::Rbf { length_scale: l }),
                Box::new(Kernel::Constant { variance: s }),
            )),
        );
        let ard = Kernel::Sum(
            Box::new(Kernel::Product(
                Box::new(Kernel::Ard {
                    length_scales: vec![h(0.4), Hyper::fixed(1.1), h(0.9)],
                }),
                Box::new(Kernel::Constant { variance: s }),
            )),
            Box::new(Kernel::White { noise: n }),
        );
        let dim = 3;
        let m: usize = 21;
        let x: Vec<f64> = (0..m * dim)
            .map(|i| ((i * 37 % 101) as f64 / 101.0 - 0.5) * 2.0)
            .collect();
        let n_pad = m.div_ceil(simd::PAD) * simd::PAD;
        let mut cols = vec![0.0; dim * n_pad];
        for i in 0..m {
            for d in 0..dim {
                cols[d * n_pad + i] = x[i * dim + d];
            }
        }
        let t = Inputs {
            rows: &x,
            dim,
            cols: simd::Columns {
                cols: &cols,
                n_pad,
                dim,
            },
        };
        for kernel in [Kernel::constant_rbf_white(s, l, n), swapped, ard] {
            let fast = Compiled::of(&kernel);
            assert!(fast.as_rbf().is_some(), "{kernel:?}");
            let tree = Compiled::tree(&kernel);
            let mut kf = Mat::zeros(m, m);
            let mut kt = Mat::zeros(m, m);
            fast.gram(&mut Pairs::new(&x, dim, &[], &[]), 1e-8, &mut kf);
            tree.gram(&mut Pairs::new(&x, dim, &[], &[]), 1e-8, &mut kt);
            for j in 0..m {
                for i in j..m {
                    assert!((kf[(i, j)] - kt[(i, j)]).abs() < 1e-14, "K[{i},{j}]");
                }
            }
            // Any symmetric K^-1 stand-in and alpha exercise the contraction.
            let alpha: Vec<f64> = (0..m).map(|i| (i as f64 * 0.3).sin()).collect();
            let kinv = Mat::from_fn(m, m, |i, j| 1.0 / (1.0 + (i + j) as f64));
            let nf = kernel.n_free();
            let (mut gf, mut gt) = (vec![0.0; nf], vec![0.0; nf]);
            let mut pairs = Pairs::new(&x, dim, &[], &[]);
            fast.gram(&mut pairs, 1e-8, &mut kf);
            fast.lml_gradient(&pairs, 1e-8, &kf, &alpha, &kinv, &mut gf)
                .unwrap();
            tree.lml_gradient(&pairs, 1e-8, &kt, &alpha, &kinv, &mut gt)
                .unwrap();
            for p in 0..nf {
                assert!(
                    (gf[p] - gt[p]).abs() < 1e-11 * (1.0 + gt[p].abs()),
                    "{kernel:?} gradient {p}: {} vs {}",
                    gf[p],
                    gt[p]
                );
            }
            let xs = [0.2, -0.1, 0.4];
            let (mut cf, mut ct) = (vec![0.0; n_pad], vec![0.0; n_pad]);
            fast.cross(&t, &xs, &mut cf);
            tree.cross(&t, &xs, &mut ct);
            let w: Vec<f64> = (0..n_pad)
                .map(|i| if i < m { (i as f64).cos() } else { 0.0 })
                .collect();
            let (mut sf, mut st) = (vec![0.0; dim], vec![0.0; dim]);
            let mf = fast.weighted_sum(&t, &xs, &w, Some(&mut sf));
            let mt = tree.weighted_sum(&t, &xs, &w, Some(&mut st));
            assert!((mf - mt).abs() < 1e-13, "{mf} vs {mt}");
            let (mut gmf, mut gvf, mut gmt, mut gvt) = (
                vec![0.0; dim],
                vec![0.0; dim],
                vec![0.0; dim],
                vec![0.0; dim],
            );
            fast.input_gradients(&t, &xs, &cf, &w, &alpha, &mut gmf, &mut gvf);
            tree.input_gradients(&t, &xs, &ct, &w, &alpha, &mut gmt, &mut gvt);
            for i in 0..m {
                assert!((cf[i] - ct[i]).abs() < 1e-14, "k*[{i}]");
            }
            for d in 0..dim {
                assert!((sf[d] - st[d]).abs() < 1e-12, "sum grad {d}");
                assert!((gmf[d] - gmt[d]).abs() < 1e-12, "mean grad {d}");
                assert!((gvf[d] - gvt[d]).abs() < 1e-12, "var grad {d}");
            }
            assert_eq!(fast.prior(&xs), tree.prior(&xs));
            assert!((fast.k_same(&xs) - tree.k_same(&xs)).abs() < 1e-15);
        }
    }
}
