//! The isotropic kernel's hot loops, written once over [`pulp::Simd`] and run with the CPU's
//! widest vectors, chosen at run time: AVX-512 (8 lanes) or AVX2 + FMA (4 lanes) on x86-64,
//! pulp's native set elsewhere, one lane ([`pulp::Scalar`]) on request. A default x86-64 build
//! may only assume SSE2 (2 lanes), so without run-time dispatch the exp-bound sums below would
//! run at a quarter of the speed of an AVX-512 core. `pulp` compiles each variant with its
//! target features enabled, so the module holds no `unsafe`.
//!
//! Every variant computes the same quantities with the same `exp` (Cody–Waite reduction, the
//! degree-11 polynomial `fastexp::EXP_POLY`, `2^k` in the exponent bits). The vector variants
//! fuse multiply-adds and sum over their own lane count, so they agree with each other to a
//! few ulp of each term, not bit for bit; on one machine the chosen variant, and so every
//! result, is fixed.
//!
//! Kernels (`e_i = exp(c |x - x_i|^2)`, `c < 0`, inputs in column layout `cols[d * n_pad + i]`,
//! `n_pad` a multiple of [`PAD`], padded points with weight 0):
//! * [`rbf_sums`]: `sum_i a_i e_i` and `sum_i a_i e_i (x_d - x_{i,d})` (mean and its gradient);
//! * [`rbf_vector`]: `s e_i` for all `i` (the kernel vector of a prediction);
//! * [`scaled_exp_flush`]: `s exp(c r_i)` over a slice, `0` where `c r_i < -72` (Gram columns,
//!   see [`crate::fastexp::FLUSH_ARG`]);
//! * [`dot`]: `sum_i a_i b_i`;
//! * [`trace_sums`]: the four sums of a Gram column in the likelihood gradient's traces;
//! * [`forward_packed`], [`backward_packed`]: the triangular solves with a packed Cholesky
//!   factor (the predictive variance).

use crate::fastexp::{exp4_flush, EXP_POLY, FLUSH_ARG, LN2_HI, LN2_LO, MIN_ARG, ROUND};
use pulp::{Simd, WithSimd};

/// Padding of the column layout: a multiple of every vector width used here.
pub(crate) const PAD: usize = 8;

/// Largest input dimension with a vector path; higher dimensions take one lane at a time.
const MAX_VEC_DIM: usize = 8;

/// The instruction sets with a vector path, each holding pulp's proof that this CPU has it.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Isa {
    /// One lane at a time ([`pulp::Scalar`], unfused multiply-adds).
    Portable,
    /// AVX2 with FMA, 4 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2(pulp::x86::V3),
    /// AVX-512F, 8 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512(pulp::x86::V4),
    /// pulp's widest set for this target.
    #[cfg(not(target_arch = "x86_64"))]
    Native(pulp::Arch),
}

impl Isa {
    /// The vector variants this CPU can run, widest first.
    fn vector() -> Vec<Isa> {
        #[cfg(target_arch = "x86_64")]
        {
            let v4 = pulp::x86::V4::try_new().map(Isa::Avx512);
            let v3 = pulp::x86::V3::try_new().map(Isa::Avx2);
            v4.into_iter().chain(v3).collect()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            vec![Isa::Native(pulp::Arch::new())]
        }
    }

    /// Runs `op` with this variant's lanes.
    #[inline(always)]
    fn run<Op: WithSimd>(self, op: Op) -> Op::Output {
        match self {
            Isa::Portable => Simd::vectorize(pulp::Scalar::new(), op),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2(s) => Simd::vectorize(s, op),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(s) => Simd::vectorize(s, op),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Native(a) => a.dispatch(op),
        }
    }
}

/// The widest instruction set this CPU has; the environment variable [`FORCE_ENV`] set to
/// `portable` chooses the one-lane path, `avx2` the 4-lane one where the CPU has it (for
/// comparisons); chosen once per process.
#[inline]
pub(crate) fn isa() -> Isa {
    static CHOSEN: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *CHOSEN.get_or_init(|| {
        let vector = Isa::vector();
        match std::env::var(FORCE_ENV).as_deref() {
            Ok("portable") => Isa::Portable,
            #[cfg(target_arch = "x86_64")]
            Ok("avx2") => vector
                .into_iter()
                .find(|v| matches!(v, Isa::Avx2(_)))
                .unwrap_or(Isa::Portable),
            _ => vector.into_iter().next().unwrap_or(Isa::Portable),
        }
    })
}

/// Setting this environment variable to `portable` makes [`isa`] choose the portable path
/// whatever the CPU (read once per process): CI runs the GP and MPC tests so too, and every
/// variant is checked against the others on any machine.
pub(crate) const FORCE_ENV: &str = "SPRINGBACK_SIMD";

/// Every instruction set this CPU can run (for tests that compare the variants).
#[cfg(test)]
pub(crate) fn available() -> Vec<Isa> {
    std::iter::once(Isa::Portable)
        .chain(Isa::vector())
        .collect()
}

/// The column layout of a training set: `cols[d * n_pad + i] = x_{i,d}`, zero-padded.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Columns<'a> {
    pub cols: &'a [f64],
    pub n_pad: usize,
    pub dim: usize,
}

impl Columns<'_> {
    fn check(&self, xn: &[f64], w: &[f64]) {
        assert!(
            self.n_pad.is_multiple_of(PAD),
            "n_pad must be a multiple of PAD"
        );
        assert!(
            self.cols.len() >= self.dim * self.n_pad,
            "column layout too short"
        );
        assert!(
            xn.len() >= self.dim && w.len() >= self.n_pad,
            "argument too short"
        );
    }

    /// Column `d` as whole vectors of `S` (`n_pad` is a multiple of every lane count).
    #[inline(always)]
    fn column<S: Simd>(&self, d: usize) -> &[S::f64s] {
        S::as_simd_f64s(&self.cols[d * self.n_pad..][..self.n_pad]).0
    }
}

/// The exponent's scale: one `c` for every input (`c |x - x_i|^2`, isotropic), or one per
/// input (`sum_d c_d (x_d - x_{i,d})^2`, ARD with `c_d = -1 / (2 l_d^2)`).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Scale {
    /// Isotropic.
    Iso(f64),
    /// Per input dimension (the first `dim` entries are used).
    PerDim([f64; MAX_VEC_DIM]),
}

/// `(sum_i a_i e_i, [sum_i a_i e_i (x_d - x_{i,d})]_d)` with `e_i = exp(c |x - x_i|^2)` (or
/// the per-dimension [`Scale`]); the gradient sums are written into `g[..dim]` when `grad`
/// (`dim <= 8`).
pub(crate) fn rbf_sums(
    isa: Isa,
    t: Columns<'_>,
    x: &[f64],
    c: Scale,
    a: &[f64],
    grad: bool,
    g: &mut [f64; 8],
) -> f64 {
    t.check(x, a);
    assert!(t.dim <= MAX_VEC_DIM, "dim <= 8");
    isa.run(RbfSums {
        t,
        x,
        c,
        a,
        grad,
        g,
    })
}

/// `out_i = s exp(c |x - x_i|^2)` (or the per-dimension [`Scale`]) for `i < n_pad`
/// (`out.len() >= n_pad`).
pub(crate) fn rbf_vector(isa: Isa, t: Columns<'_>, x: &[f64], c: Scale, s: f64, out: &mut [f64]) {
    t.check(x, out);
    assert!(t.dim <= MAX_VEC_DIM, "dim <= 8");
    isa.run(RbfVector { t, x, c, s, out })
}

/// `out_i = exp(x_i)` (no flush; `out.len() == x.len()`).
pub(crate) fn exp_slice(isa: Isa, x: &[f64], out: &mut [f64]) {
    assert_eq!(x.len(), out.len(), "slice lengths");
    isa.run(ExpSlice { x, out })
}

/// `out_i = s exp(c r_i)`, exactly `0` where `c r_i <` [`FLUSH_ARG`](crate::fastexp::FLUSH_ARG)
/// (`out.len() == r.len()`).
pub(crate) fn scaled_exp_flush(isa: Isa, c: f64, s: f64, r: &[f64], out: &mut [f64]) {
    assert_eq!(r.len(), out.len(), "slice lengths");
    isa.run(ScaledExpFlush { c, s, r, out })
}

/// `[sum a_i e_i, sum p_i e_i, sum a_i e_i r_i, sum p_i e_i r_i]` (all four slices of one
/// length): one Gram column's share of the likelihood gradient's data and trace terms.
pub(crate) fn trace_sums(isa: Isa, a: &[f64], p: &[f64], e: &[f64], r: &[f64]) -> [f64; 4] {
    let n = a.len();
    assert!(
        p.len() == n && e.len() == n && r.len() == n,
        "slice lengths"
    );
    isa.run(TraceSums { a, p, e, r })
}

/// `sum_i a_i b_i` over the common length.
pub(crate) fn dot(isa: Isa, a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    isa.run(Dot {
        a: &a[..n],
        b: &b[..n],
    })
}

/// Solves `L v = b` in place (`x` holds `b`, then `v`), `L` lower triangular with its rows
/// packed (`rows[i (i + 1) / 2..][..=i]` is row `i`) and `inv_diag[i] = 1 / L_ii`:
/// `v_i = (b_i - sum_{j<i} L_ij v_j) / L_ii`, a dot product per row.
pub(crate) fn forward_packed(isa: Isa, rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    check_packed(rows, inv_diag, x);
    isa.run(Packed {
        rows,
        inv_diag,
        x,
        forward: true,
    })
}

/// Solves `L' w = v` in place with the packed rows of [`forward_packed`], by rows: once `w_i`
/// is known, `w_i L_ij` leaves equation `j < i` (a scaled subtraction per row).
pub(crate) fn backward_packed(isa: Isa, rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    check_packed(rows, inv_diag, x);
    isa.run(Packed {
        rows,
        inv_diag,
        x,
        forward: false,
    })
}

fn check_packed(rows: &[f64], inv_diag: &[f64], x: &[f64]) {
    let n = x.len();
    assert!(
        rows.len() >= n * (n + 1) / 2 && inv_diag.len() >= n,
        "packed factor too short"
    );
}

/// `exp(x)` for `x <= 0`: the reduction and polynomial of `fastexp::exp4`, lane-wise.
#[inline(always)]
fn exp<S: Simd>(s: S, x: S::f64s) -> S::f64s {
    let v = s.max_f64s(x, s.splat_f64s(MIN_ARG));
    let t = s.mul_add_e_f64s(
        v,
        s.splat_f64s(std::f64::consts::LOG2_E),
        s.splat_f64s(ROUND),
    );
    let k = s.sub_f64s(t, s.splat_f64s(ROUND));
    let r = s.negate_mul_add_e_f64s(k, s.splat_f64s(LN2_HI), v);
    let r = s.negate_mul_add_e_f64s(k, s.splat_f64s(LN2_LO), r);
    let mut p = s.splat_f64s(EXP_POLY[0]);
    for ci in &EXP_POLY[1..] {
        p = s.mul_add_e_f64s(p, r, s.splat_f64s(*ci));
    }
    s.mul_f64s(p, pow2_from_round(s, t))
}

/// `2^k` from `t = k + ROUND` (the low bits of `t` hold `k`): the biased exponent `k + 1023`
/// moved to bit 52 (a multiplication by `2^52`, as pulp has no 64-bit lane shift).
#[inline(always)]
fn pow2_from_round<S: Simd>(s: S, t: S::f64s) -> S::f64s {
    let biased = s.sub_u64s(
        s.transmute_u64s_f64s(t),
        s.splat_u64s(ROUND.to_bits().wrapping_sub(1023)),
    );
    s.transmute_f64s_u64s(s.mul_u64s(biased, s.splat_u64s(1 << 52)))
}

/// The lanes summed pairwise in a fixed order (`((a0 + a1) + (a2 + a3)) + ...`); written out
/// per lane count so that it inlines (f64 vectors have 1, 2, 4 or 8 lanes).
#[inline(always)]
fn hsum<S: Simd>(v: S::f64s) -> f64 {
    let a = bytemuck::cast_slice::<S::f64s, f64>(std::slice::from_ref(&v));
    match *a {
        [a0] => a0,
        [a0, a1] => a0 + a1,
        [a0, a1, a2, a3] => (a0 + a1) + (a2 + a3),
        [a0, a1, a2, a3, a4, a5, a6, a7] => ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)),
        _ => a.iter().sum(),
    }
}

/// `exp(c |x - x_i|^2)` for the lanes of vector `j`, the differences `x_d - x_{i,d}` left in
/// `diff`.
#[inline(always)]
fn block<S: Simd, const D: usize>(
    s: S,
    cols: &[&[S::f64s]; D],
    xs: &[S::f64s; D],
    cv: S::f64s,
    j: usize,
    diff: &mut [S::f64s; D],
) -> S::f64s {
    let mut d2 = s.splat_f64s(0.0);
    for d in 0..D {
        diff[d] = s.sub_f64s(xs[d], cols[d][j]);
        d2 = s.mul_add_e_f64s(diff[d], diff[d], d2);
    }
    exp(s, s.mul_f64s(d2, cv))
}

/// `exp(sum_d c_d (x_d - x_{i,d})^2)` for the lanes of vector `j` (the ARD form of
/// [`block`]), the differences left in `diff`.
#[inline(always)]
fn block_ard<S: Simd, const D: usize>(
    s: S,
    cols: &[&[S::f64s]; D],
    xs: &[S::f64s; D],
    cw: &[S::f64s; D],
    j: usize,
    diff: &mut [S::f64s; D],
) -> S::f64s {
    let mut arg = s.splat_f64s(0.0);
    for d in 0..D {
        diff[d] = s.sub_f64s(xs[d], cols[d][j]);
        arg = s.mul_add_e_f64s(s.mul_f64s(cw[d], diff[d]), diff[d], arg);
    }
    exp(s, arg)
}

/// The exponent of vector `j` by either [`Scale`]: the isotropic kernel keeps its own
/// arithmetic (bit for bit what it computed before the per-dimension form existed).
#[inline(always)]
fn block_scaled<S: Simd, const D: usize>(
    s: S,
    cols: &[&[S::f64s]; D],
    xs: &[S::f64s; D],
    c: &Splat<S, D>,
    j: usize,
    diff: &mut [S::f64s; D],
) -> S::f64s {
    match c {
        Splat::Iso(cv) => block(s, cols, xs, *cv, j, diff),
        Splat::PerDim(cw) => block_ard(s, cols, xs, cw, j, diff),
    }
}

/// A [`Scale`] in vector registers.
enum Splat<S: Simd, const D: usize> {
    Iso(S::f64s),
    PerDim([S::f64s; D]),
}

impl<S: Simd, const D: usize> Splat<S, D> {
    #[inline(always)]
    fn of(s: S, c: Scale) -> Self {
        match c {
            Scale::Iso(c) => Splat::Iso(s.splat_f64s(c)),
            Scale::PerDim(c) => Splat::PerDim(std::array::from_fn(|d| s.splat_f64s(c[d]))),
        }
    }
}

/// Calls `$body::<D>` with the input dimension as a constant (1 to 8).
macro_rules! by_dim {
    ($dim:expr, $f:ident, $($arg:expr),*) => {
        match $dim {
            1 => $f::<S, 1>($($arg),*),
            2 => $f::<S, 2>($($arg),*),
            3 => $f::<S, 3>($($arg),*),
            4 => $f::<S, 4>($($arg),*),
            5 => $f::<S, 5>($($arg),*),
            6 => $f::<S, 6>($($arg),*),
            7 => $f::<S, 7>($($arg),*),
            _ => $f::<S, 8>($($arg),*),
        }
    };
}

struct RbfSums<'a> {
    t: Columns<'a>,
    x: &'a [f64],
    c: Scale,
    a: &'a [f64],
    grad: bool,
    g: &'a mut [f64; 8],
}

impl WithSimd for RbfSums<'_> {
    type Output = f64;
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> f64 {
        by_dim!(self.t.dim, rbf_sums_d, s, self)
    }
}

#[inline(always)]
fn rbf_sums_d<S: Simd, const D: usize>(s: S, k: RbfSums<'_>) -> f64 {
    let cols: [&[S::f64s]; D] = std::array::from_fn(|d| k.t.column::<S>(d));
    let xs: [S::f64s; D] = std::array::from_fn(|d| s.splat_f64s(k.x[d]));
    let av = S::as_simd_f64s(&k.a[..k.t.n_pad]).0;
    let cv = Splat::<S, D>::of(s, k.c);
    let mut acc = s.splat_f64s(0.0);
    let mut gacc = [s.splat_f64s(0.0); D];
    let mut diff = [s.splat_f64s(0.0); D];
    for (j, aj) in av.iter().enumerate() {
        let w = s.mul_f64s(*aj, block_scaled(s, &cols, &xs, &cv, j, &mut diff));
        acc = s.add_f64s(acc, w);
        if k.grad {
            for d in 0..D {
                gacc[d] = s.mul_add_e_f64s(w, diff[d], gacc[d]);
            }
        }
    }
    if k.grad {
        for d in 0..D {
            k.g[d] = hsum::<S>(gacc[d]);
        }
    }
    hsum::<S>(acc)
}

struct RbfVector<'a> {
    t: Columns<'a>,
    x: &'a [f64],
    c: Scale,
    s: f64,
    out: &'a mut [f64],
}

impl WithSimd for RbfVector<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        by_dim!(self.t.dim, rbf_vector_d, s, self)
    }
}

#[inline(always)]
fn rbf_vector_d<S: Simd, const D: usize>(s: S, k: RbfVector<'_>) {
    let cols: [&[S::f64s]; D] = std::array::from_fn(|d| k.t.column::<S>(d));
    let xs: [S::f64s; D] = std::array::from_fn(|d| s.splat_f64s(k.x[d]));
    let (cv, sv) = (Splat::<S, D>::of(s, k.c), s.splat_f64s(k.s));
    let mut diff = [s.splat_f64s(0.0); D];
    let out = S::as_mut_simd_f64s(&mut k.out[..k.t.n_pad]).0;
    for (j, o) in out.iter_mut().enumerate() {
        *o = s.mul_f64s(sv, block_scaled(s, &cols, &xs, &cv, j, &mut diff));
    }
}

struct ScaledExpFlush<'a> {
    c: f64,
    s: f64,
    r: &'a [f64],
    out: &'a mut [f64],
}

impl WithSimd for ScaledExpFlush<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let (cv, sv, lim) = (
            s.splat_f64s(self.c),
            s.splat_f64s(self.s),
            s.splat_f64s(FLUSH_ARG),
        );
        let zero = s.splat_f64s(0.0);
        let (rv, rt) = S::as_simd_f64s(self.r);
        let (ov, ot) = S::as_mut_simd_f64s(self.out);
        for (o, q) in ov.iter_mut().zip(rv) {
            let v = s.mul_f64s(cv, *q);
            let e = s.select_f64s(s.greater_than_or_equal_f64s(v, lim), exp(s, v), zero);
            *o = s.mul_f64s(sv, e);
        }
        scalar_tail(self.c, self.s, rt, ot);
    }
}

struct ExpSlice<'a> {
    x: &'a [f64],
    out: &'a mut [f64],
}

impl WithSimd for ExpSlice<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let (xv, xt) = S::as_simd_f64s(self.x);
        let (ov, ot) = S::as_mut_simd_f64s(self.out);
        for (o, x) in ov.iter_mut().zip(xv) {
            *o = exp(s, *x);
        }
        for (o, x) in ot.chunks_mut(4).zip(xt.chunks(4)) {
            let mut t = [0.0; 4];
            t[..x.len()].copy_from_slice(x);
            let e = crate::fastexp::exp4(t);
            o.copy_from_slice(&e[..o.len()]);
        }
    }
}

/// The entries of [`scaled_exp_flush`] after the last full vector (any number, four at a time).
#[inline]
fn scalar_tail(c: f64, s: f64, r: &[f64], out: &mut [f64]) {
    for (o, q) in out.chunks_mut(4).zip(r.chunks(4)) {
        let mut t = [0.0; 4];
        for (a, b) in t.iter_mut().zip(q) {
            *a = c * b;
        }
        let e = exp4_flush(t);
        for (a, b) in o.iter_mut().zip(e) {
            *a = s * b;
        }
    }
}

struct TraceSums<'a> {
    a: &'a [f64],
    p: &'a [f64],
    e: &'a [f64],
    r: &'a [f64],
}

impl WithSimd for TraceSums<'_> {
    type Output = [f64; 4];
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> [f64; 4] {
        let (av, at) = S::as_simd_f64s(self.a);
        let (pv, pt) = S::as_simd_f64s(self.p);
        let (ev, et) = S::as_simd_f64s(self.e);
        let (rv, rt) = S::as_simd_f64s(self.r);
        let z = s.splat_f64s(0.0);
        let (mut s0, mut s1, mut s2, mut s3) = (z, z, z, z);
        for (((a, p), e), r) in av.iter().zip(pv).zip(ev).zip(rv) {
            let ae = s.mul_f64s(*a, *e);
            let pe = s.mul_f64s(*p, *e);
            s0 = s.add_f64s(s0, ae);
            s1 = s.add_f64s(s1, pe);
            s2 = s.mul_add_e_f64s(ae, *r, s2);
            s3 = s.mul_add_e_f64s(pe, *r, s3);
        }
        let mut out = [hsum::<S>(s0), hsum::<S>(s1), hsum::<S>(s2), hsum::<S>(s3)];
        trace_tail(&mut out, at, pt, et, rt);
        out
    }
}

/// The terms of [`trace_sums`] after the last full vector, added to `out`.
#[inline]
fn trace_tail(out: &mut [f64; 4], a: &[f64], p: &[f64], e: &[f64], r: &[f64]) {
    for (((a, p), e), r) in a.iter().zip(p).zip(e).zip(r) {
        let (ae, pe) = (a * e, p * e);
        out[0] += ae;
        out[1] += pe;
        out[2] += ae * r;
        out[3] += pe * r;
    }
}

struct Dot<'a> {
    a: &'a [f64],
    b: &'a [f64],
}

impl WithSimd for Dot<'_> {
    type Output = f64;
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> f64 {
        dot_in(s, self.a, self.b)
    }
}

/// `sum_i a_i b_i` (equal lengths) with two accumulators over pairs of vectors, then one
/// vector, then the scalar tail.
#[inline(always)]
fn dot_in<S: Simd>(s: S, a: &[f64], b: &[f64]) -> f64 {
    let (av, at) = S::as_simd_f64s(a);
    let (bv, bt) = S::as_simd_f64s(b);
    let z = s.splat_f64s(0.0);
    let (mut s0, mut s1) = (z, z);
    let (ap, bp) = (av.chunks_exact(2), bv.chunks_exact(2));
    let (ar, br) = (ap.remainder(), bp.remainder());
    for (x, y) in ap.zip(bp) {
        s0 = s.mul_add_e_f64s(x[0], y[0], s0);
        s1 = s.mul_add_e_f64s(x[1], y[1], s1);
    }
    if let (Some(x), Some(y)) = (ar.first(), br.first()) {
        s0 = s.mul_add_e_f64s(*x, *y, s0);
    }
    let mut sum = hsum::<S>(s.add_f64s(s0, s1));
    for (x, y) in at.iter().zip(bt) {
        sum += x * y;
    }
    sum
}

struct Packed<'a> {
    rows: &'a [f64],
    inv_diag: &'a [f64],
    x: &'a mut [f64],
    forward: bool,
}

impl WithSimd for Packed<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let (rows, inv_diag, x) = (self.rows, self.inv_diag, self.x);
        if self.forward {
            forward_blocked(s, rows, inv_diag, x);
        } else {
            for i in (0..x.len()).rev() {
                x[i] *= inv_diag[i];
                let (head, tail) = x.split_at_mut(i);
                sub_scaled_in(s, tail[0], &rows[i * (i + 1) / 2..][..i], head);
            }
        }
    }
}

/// Rows per block of [`forward_blocked`].
const FORWARD_BLOCK: usize = 8;

/// Forward substitution by blocks of [`FORWARD_BLOCK`] rows: each block's products with the
/// solution already known, `sum_{j < i0} L_ij v_j`, are accumulated for all its rows at once
/// (independent sums, so the vector units overlap them instead of waiting on one row's
/// reduction after another), then the block's own triangle is solved row by row. The rows
/// after the last full block take one dot product each.
#[inline(always)]
fn forward_blocked<S: Simd>(s: S, rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    const B: usize = FORWARD_BLOCK;
    let n = x.len();
    let row = |i: usize| &rows[i * (i + 1) / 2..][..i];
    let full = n / B * B;
    for i0 in (0..full).step_by(B) {
        let (known, block) = x.split_at_mut(i0);
        // sum_{j < i0} L_ij v_j for the block's rows i = i0 + r.
        let mut partial = [0.0; B];
        if i0 > 0 {
            let (kv, kt) = S::as_simd_f64s(known);
            let split: [(&[S::f64s], &[f64]); B] =
                std::array::from_fn(|r| S::as_simd_f64s(&row(i0 + r)[..i0]));
            let mut acc = [s.splat_f64s(0.0); B];
            for (j, xj) in kv.iter().enumerate() {
                for r in 0..B {
                    acc[r] = s.mul_add_e_f64s(split[r].0[j], *xj, acc[r]);
                }
            }
            for r in 0..B {
                let mut t = hsum::<S>(acc[r]);
                for (a, b) in split[r].1.iter().zip(kt) {
                    t += a * b;
                }
                partial[r] = t;
            }
        }
        for r in 0..B {
            let i = i0 + r;
            let own = &row(i)[i0..];
            let mut t = partial[r];
            for (a, b) in own.iter().zip(&block[..r]) {
                t += a * b;
            }
            block[r] = (block[r] - t) * inv_diag[i];
        }
    }
    for i in full..n {
        x[i] = (x[i] - dot_in(s, row(i), &x[..i])) * inv_diag[i];
    }
}

/// `y -= w x` (equal lengths).
#[inline(always)]
fn sub_scaled_in<S: Simd>(s: S, w: f64, x: &[f64], y: &mut [f64]) {
    let wv = s.splat_f64s(w);
    let (xv, xt) = S::as_simd_f64s(x);
    let (yv, yt) = S::as_mut_simd_f64s(y);
    for (b, a) in yv.iter_mut().zip(xv) {
        *b = s.negate_mul_add_e_f64s(wv, *a, *b);
    }
    for (b, a) in yt.iter_mut().zip(xt) {
        *b -= w * a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(n_pad: usize, dim: usize) -> (Vec<f64>, Vec<f64>) {
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let mut rnd = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let cols: Vec<f64> = (0..dim * n_pad).map(|_| 4.0 * rnd() - 2.0).collect();
        let a: Vec<f64> = (0..n_pad).map(|_| 200.0 * rnd() - 100.0).collect();
        (cols, a)
    }

    /// Each variant against a libm reference, term by term: the sums to a few ulp of
    /// `sum |a_i e_i|` (their round-off scale), the vectors and exps to a few ulp each.
    #[test]
    fn every_variant_matches_the_libm_reference() {
        for isa in available() {
            for dim in 1..=6 {
                let n_pad = 240;
                let (cols, a) = data(n_pad, dim);
                let t = Columns {
                    cols: &cols,
                    n_pad,
                    dim,
                };
                // Isotropic, and per dimension (ARD: each input its own scale).
                let cases = [(0.3, -0.5), (-1.1, -6.2), (0.0, -1e-4), (1.7, -400.0)]
                    .into_iter()
                    .flat_map(|(q, c)| [(q, c, false), (q, c, true)]);
                for (q, c, ard) in cases {
                    let cd = |d: usize| if ard { c * (1.0 + 0.7 * d as f64) } else { c };
                    let scale = if ard {
                        Scale::PerDim(std::array::from_fn(cd))
                    } else {
                        Scale::Iso(c)
                    };
                    let x: Vec<f64> = (0..dim).map(|d| q + 0.1 * d as f64).collect();
                    let mut g = [0.0; 8];
                    let m = rbf_sums(isa, t, &x, scale, &a, true, &mut g);
                    let mut k = vec![0.0; n_pad];
                    rbf_vector(isa, t, &x, scale, 2.5, &mut k);
                    // Per term: a few ulp of exp, plus the argument's rounding (about one ulp
                    // of |c r^2|) magnified by |c r^2|; sums add n ulp of their scale.
                    let eps = f64::EPSILON;
                    let (mut mr, mut tol) = (0.0, 0.0);
                    let mut gr = [0.0; 8];
                    let mut gtol = [0.0; 8];
                    for i in 0..n_pad {
                        let arg: f64 = (0..dim)
                            .map(|d| cd(d) * (x[d] - cols[d * n_pad + i]).powi(2))
                            .sum();
                        // exp clamps its argument at -708 (fastexp's convention).
                        let v = arg.max(-708.0);
                        let e = v.exp();
                        let rel = (8.0 + 4.0 * v.abs()) * eps;
                        assert!(
                            (k[i] - 2.5 * e).abs() <= rel * 2.5 * e,
                            "{isa:?} dim {dim}: k[{i}] = {} vs {}",
                            k[i],
                            2.5 * e
                        );
                        mr += a[i] * e;
                        tol += (a[i] * e).abs() * (rel + n_pad as f64 * eps);
                        for d in 0..dim {
                            let term = a[i] * e * (x[d] - cols[d * n_pad + i]);
                            gr[d] += term;
                            gtol[d] += term.abs() * (rel + n_pad as f64 * eps);
                        }
                    }
                    assert!((m - mr).abs() <= tol, "{isa:?} dim {dim}: {m} vs {mr}");
                    for d in 0..dim {
                        assert!(
                            (g[d] - gr[d]).abs() <= gtol[d],
                            "{isa:?} dim {dim} grad {d}: {} vs {}",
                            g[d],
                            gr[d]
                        );
                    }
                }
            }
            // Exps over slices of every tail length, with the flush below FLUSH_ARG.
            for (len, c) in (0..=17)
                .chain([37])
                .flat_map(|l| [(l, -1.0), (l, -40.0), (l, -20.0)])
            {
                let r: Vec<f64> = (0..len).map(|i| i as f64 * 0.71).collect();
                let mut out = vec![f64::NAN; r.len()];
                scaled_exp_flush(isa, c, 3.0, &r, &mut out);
                for (o, ri) in out.iter().zip(&r) {
                    let v = c * ri;
                    let want = if v < crate::fastexp::FLUSH_ARG {
                        0.0
                    } else {
                        3.0 * v.exp()
                    };
                    assert!(
                        (o - want).abs() <= 8.0 * f64::EPSILON * want,
                        "{isa:?}: exp({v}) = {o} vs {want}"
                    );
                }
                // And without the flush, both signs (a line's ratios grow or shrink).
                let x: Vec<f64> = r
                    .iter()
                    .map(|ri| c * ri * if len % 2 == 0 { 1.0 } else { -0.3 })
                    .collect();
                let mut out = vec![f64::NAN; x.len()];
                exp_slice(isa, &x, &mut out);
                for (o, v) in out.iter().zip(&x) {
                    let want = v.exp();
                    let rel = (8.0 + 4.0 * v.abs()) * f64::EPSILON;
                    assert!(
                        (o - want).abs() <= rel * want,
                        "{isa:?}: exp({v}) = {o} vs {want}"
                    );
                }
            }
            let u: Vec<f64> = (0..53).map(|i| (i as f64).sin()).collect();
            let w: Vec<f64> = (0..53).map(|i| (i as f64 * 0.3).cos()).collect();
            let want: f64 = u.iter().zip(&w).map(|(p, q)| p * q).sum();
            let scale: f64 = u.iter().zip(&w).map(|(p, q)| (p * q).abs()).sum();
            assert!(
                (dot(isa, &u, &w) - want).abs() <= 1e-15 * scale,
                "{isa:?} dot"
            );
        }
    }

    /// The packed triangular solves of every variant against the residuals they must zero:
    /// `L v = b` and `L' w = v` hold to round-off for a well-conditioned factor of every size
    /// around the vector widths.
    #[test]
    fn packed_triangular_solves_zero_their_residuals() {
        for isa in available() {
            for n in [0, 1, 2, 7, 8, 9, 16, 17, 33, 70] {
                let l = |i: usize, j: usize| {
                    if i == j {
                        2.0 + (i % 3) as f64
                    } else {
                        ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5
                    }
                };
                let rows: Vec<f64> = (0..n).flat_map(|i| (0..=i).map(move |j| l(i, j))).collect();
                let inv: Vec<f64> = (0..n).map(|i| 1.0 / l(i, i)).collect();
                let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
                let mut v = b.clone();
                forward_packed(isa, &rows, &inv, &mut v);
                let vmax = v.iter().fold(1.0f64, |m, x| m.max(x.abs()));
                for i in 0..n {
                    let r: f64 = (0..=i).map(|j| l(i, j) * v[j]).sum::<f64>() - b[i];
                    assert!(
                        r.abs() < 1e-13 * vmax * n as f64,
                        "{isa:?} n {n}: L v - b = {r}"
                    );
                }
                let mut w = v.clone();
                backward_packed(isa, &rows, &inv, &mut w);
                let wmax = w.iter().fold(1.0f64, |m, x| m.max(x.abs()));
                for j in 0..n {
                    let r: f64 = (j..n).map(|i| l(i, j) * w[i]).sum::<f64>() - v[j];
                    assert!(
                        r.abs() < 1e-13 * wmax * n as f64,
                        "{isa:?} n {n}: L' w - v = {r}"
                    );
                }
            }
        }
    }

    /// The gradient's column sums of every variant against a plain loop, for every length
    /// around the vector widths, to a few ulp of the sums of absolute terms.
    #[test]
    fn trace_sums_of_every_variant_match_a_plain_loop() {
        for isa in available() {
            for n in (0..=20).chain([37, 64, 237]) {
                let f = |k: f64| {
                    (0..n)
                        .map(|i| ((i as f64 + 1.0) * k).sin())
                        .collect::<Vec<_>>()
                };
                let (a, p, r) = (f(0.7), f(1.3), f(2.9));
                let e: Vec<f64> = f(0.2).iter().map(|v| v.abs()).collect();
                let got = trace_sums(isa, &a, &p, &e, &r);
                let mut want = [0.0; 4];
                let mut scale = [0.0; 4];
                for i in 0..n {
                    let t = [
                        a[i] * e[i],
                        p[i] * e[i],
                        a[i] * e[i] * r[i],
                        p[i] * e[i] * r[i],
                    ];
                    for q in 0..4 {
                        want[q] += t[q];
                        scale[q] += t[q].abs();
                    }
                }
                for q in 0..4 {
                    assert!(
                        (got[q] - want[q]).abs() <= 4.0 * f64::EPSILON * scale[q],
                        "{isa:?} n {n} sum {q}: {} vs {}",
                        got[q],
                        want[q]
                    );
                }
            }
        }
    }
}
