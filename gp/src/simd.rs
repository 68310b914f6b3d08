//! The isotropic kernel's hot loops with the CPU's widest vectors, chosen at run time: AVX-512
//! (8 lanes) or AVX2 + FMA (4 lanes) on x86-64, the portable 4-lane code of [`crate::fastexp`]
//! elsewhere. A default x86-64 build may only assume SSE2 (2 lanes), so without run-time
//! dispatch the exp-bound sums below would run at a quarter of the speed of an AVX-512 core.
//!
//! Every routine computes the same quantities in all variants, with the same `exp` (Cody–Waite
//! reduction, the degree-11 polynomial `fastexp::EXP_POLY`, `2^k` in the exponent bits). The
//! vector variants fuse multiply-adds and sum in a different order, so they agree with the
//! portable code to a few ulp of each term, not bit for bit; on one machine the chosen
//! variant, and so every result, is fixed.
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
#![allow(unsafe_code)]
// SAFETY (the module's invariants): a `#[target_feature]` function is only called with an
// `Isa` that `supported` confirmed on this CPU; every vector load and store goes through a
// bounds-checked slice of exactly `N` elements (`load`, `store`).

use crate::fastexp::{exp4, exp4_flush};

/// Padding of the column layout: a multiple of every vector width used here.
pub(crate) const PAD: usize = 8;

/// Largest input dimension with a vector path; higher dimensions use the portable code.
const MAX_VEC_DIM: usize = 4;

/// The instruction sets with a vector path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Isa {
    /// The portable 4-lane code (vectorised to whatever the build targets).
    Portable,
    /// AVX2 with FMA, 4 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512F, 8 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The vector variants, widest first.
    #[cfg(target_arch = "x86_64")]
    const VECTOR: [Isa; 2] = [Isa::Avx512, Isa::Avx2];
    #[cfg(not(target_arch = "x86_64"))]
    const VECTOR: [Isa; 0] = [];

    /// This CPU can run the variant (`std` caches the detection).
    fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
        }
    }
}

/// The widest instruction set this CPU has, or the portable path when the environment variable
/// [`FORCE_ENV`] is `portable`; chosen once per process.
#[inline]
pub(crate) fn isa() -> Isa {
    static CHOSEN: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *CHOSEN.get_or_init(|| {
        if std::env::var(FORCE_ENV).is_ok_and(|v| v == "portable") {
            return Isa::Portable;
        }
        Isa::VECTOR
            .into_iter()
            .find(|v| v.supported())
            .unwrap_or(Isa::Portable)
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
        .chain(Isa::VECTOR.into_iter().filter(|v| v.supported()))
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
}

/// `(sum_i a_i e_i, [sum_i a_i e_i (x_d - x_{i,d})]_d)` with `e_i = exp(c |x - x_i|^2)`; the
/// gradient sums are written into `g[..dim]` when `grad` (`dim <= 8`).
pub(crate) fn rbf_sums(
    isa: Isa,
    t: Columns<'_>,
    x: &[f64],
    c: f64,
    a: &[f64],
    grad: bool,
    g: &mut [f64; 8],
) -> f64 {
    t.check(x, a);
    assert!(t.dim <= 8, "dim <= 8");
    match (isa, t.dim) {
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, 1..=MAX_VEC_DIM) => unsafe { avx512::rbf_sums(t, x, c, a, grad, g) },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, 1..=MAX_VEC_DIM) => unsafe { avx2::rbf_sums(t, x, c, a, grad, g) },
        _ => portable_rbf_sums(t, x, c, a, grad, g),
    }
}

/// `out_i = s exp(c |x - x_i|^2)` for `i < n_pad` (`out.len() >= n_pad`).
pub(crate) fn rbf_vector(isa: Isa, t: Columns<'_>, x: &[f64], c: f64, s: f64, out: &mut [f64]) {
    t.check(x, out);
    match (isa, t.dim) {
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, 1..=MAX_VEC_DIM) => unsafe { avx512::rbf_vector(t, x, c, s, out) },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, 1..=MAX_VEC_DIM) => unsafe { avx2::rbf_vector(t, x, c, s, out) },
        _ => portable_rbf_vector(t, x, c, s, out),
    }
}

/// `out_i = s exp(c r_i)`, exactly `0` where `c r_i <` [`FLUSH_ARG`](crate::fastexp::FLUSH_ARG)
/// (`out.len() == r.len()`).
pub(crate) fn scaled_exp_flush(isa: Isa, c: f64, s: f64, r: &[f64], out: &mut [f64]) {
    assert_eq!(r.len(), out.len(), "slice lengths");
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::scaled_exp_flush(c, s, r, out) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { avx2::scaled_exp_flush(c, s, r, out) },
        Isa::Portable => portable_scaled_exp_flush(c, s, r, out),
    }
}

/// `[sum a_i e_i, sum p_i e_i, sum a_i e_i r_i, sum p_i e_i r_i]` (all four slices of one
/// length): one Gram column's share of the likelihood gradient's data and trace terms.
pub(crate) fn trace_sums(isa: Isa, a: &[f64], p: &[f64], e: &[f64], r: &[f64]) -> [f64; 4] {
    let n = a.len();
    assert!(
        p.len() == n && e.len() == n && r.len() == n,
        "slice lengths"
    );
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::trace_sums(a, p, e, r) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { avx2::trace_sums(a, p, e, r) },
        Isa::Portable => portable_trace_sums(a, p, e, r),
    }
}

/// `sum_i a_i b_i` over the common length.
pub(crate) fn dot(isa: Isa, a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::dot(a, b) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { avx2::dot(a, b) },
        Isa::Portable => portable_dot(a, b),
    }
}

/// Solves `L v = b` in place (`x` holds `b`, then `v`), `L` lower triangular with its rows
/// packed (`rows[i (i + 1) / 2..][..=i]` is row `i`) and `inv_diag[i] = 1 / L_ii`:
/// `v_i = (b_i - sum_{j<i} L_ij v_j) / L_ii`, a dot product per row.
pub(crate) fn forward_packed(isa: Isa, rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    check_packed(rows, inv_diag, x);
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::forward_packed(rows, inv_diag, x) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { avx2::forward_packed(rows, inv_diag, x) },
        Isa::Portable => {
            for i in 0..x.len() {
                let row = &rows[i * (i + 1) / 2..][..i];
                x[i] = (x[i] - portable_dot(row, &x[..i])) * inv_diag[i];
            }
        }
    }
}

/// Solves `L' w = v` in place with the packed rows of [`forward_packed`], by rows: once `w_i`
/// is known, `w_i L_ij` leaves equation `j < i` (a scaled subtraction per row).
pub(crate) fn backward_packed(isa: Isa, rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    check_packed(rows, inv_diag, x);
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::backward_packed(rows, inv_diag, x) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { avx2::backward_packed(rows, inv_diag, x) },
        Isa::Portable => {
            for i in (0..x.len()).rev() {
                x[i] *= inv_diag[i];
                let (head, tail) = x.split_at_mut(i);
                let wi = tail[0];
                for (b, a) in head.iter_mut().zip(&rows[i * (i + 1) / 2..][..i]) {
                    *b -= wi * a;
                }
            }
        }
    }
}

fn check_packed(rows: &[f64], inv_diag: &[f64], x: &[f64]) {
    let n = x.len();
    assert!(
        rows.len() >= n * (n + 1) / 2 && inv_diag.len() >= n,
        "packed factor too short"
    );
}

#[inline(always)]
fn lane4(s: &[f64], j: usize) -> [f64; 4] {
    [s[j], s[j + 1], s[j + 2], s[j + 3]]
}

/// `exp(c |x - x_i|^2)` for the four points `j..j + 4`, the differences `x_d - x_{i,d}` left
/// in `diff`.
#[inline(always)]
fn portable_block(
    t: Columns<'_>,
    x: &[f64],
    c: f64,
    j: usize,
    diff: &mut [[f64; 4]; 8],
) -> [f64; 4] {
    let mut d2 = [0.0; 4];
    for d in 0..t.dim {
        let col = lane4(&t.cols[d * t.n_pad..], j);
        for l in 0..4 {
            let v = x[d] - col[l];
            d2[l] += v * v;
            diff[d][l] = v;
        }
    }
    exp4(d2.map(|v| v * c))
}

fn portable_rbf_sums(
    t: Columns<'_>,
    x: &[f64],
    c: f64,
    a: &[f64],
    grad: bool,
    g: &mut [f64; 8],
) -> f64 {
    let dim = t.dim;
    let mut acc = [0.0; 4];
    let mut gacc = [[0.0; 4]; 8];
    let mut diff = [[0.0; 4]; 8];
    for j in (0..t.n_pad).step_by(4) {
        let e = portable_block(t, x, c, j, &mut diff);
        let al = lane4(a, j);
        let mut w = [0.0; 4];
        for l in 0..4 {
            w[l] = al[l] * e[l];
            acc[l] += w[l];
        }
        if grad {
            for d in 0..dim {
                for l in 0..4 {
                    gacc[d][l] += w[l] * diff[d][l];
                }
            }
        }
    }
    let hsum = |v: [f64; 4]| (v[0] + v[1]) + (v[2] + v[3]);
    if grad {
        for d in 0..dim {
            g[d] = hsum(gacc[d]);
        }
    }
    hsum(acc)
}

fn portable_rbf_vector(t: Columns<'_>, x: &[f64], c: f64, s: f64, out: &mut [f64]) {
    let mut diff = [[0.0; 4]; 8];
    for j in (0..t.n_pad).step_by(4) {
        let e = portable_block(t, x, c, j, &mut diff);
        for l in 0..4 {
            out[j + l] = s * e[l];
        }
    }
}

fn portable_scaled_exp_flush(c: f64, s: f64, r: &[f64], out: &mut [f64]) {
    let mut oc = out.chunks_exact_mut(4);
    let mut rc = r.chunks_exact(4);
    for (o, q) in (&mut oc).zip(&mut rc) {
        let e = exp4_flush([c * q[0], c * q[1], c * q[2], c * q[3]]);
        for l in 0..4 {
            o[l] = s * e[l];
        }
    }
    scalar_tail(c, s, rc.remainder(), oc.into_remainder());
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

fn portable_trace_sums(a: &[f64], p: &[f64], e: &[f64], r: &[f64]) -> [f64; 4] {
    let mut acc = [[0.0; 4]; 4];
    let body = a.len() / 4 * 4;
    for j in (0..body).step_by(4) {
        for l in 0..4 {
            let i = j + l;
            let (ae, pe) = (a[i] * e[i], p[i] * e[i]);
            acc[0][l] += ae;
            acc[1][l] += pe;
            acc[2][l] += ae * r[i];
            acc[3][l] += pe * r[i];
        }
    }
    let mut out = acc.map(|v| (v[0] + v[1]) + (v[2] + v[3]));
    trace_tail(&mut out, &a[body..], &p[body..], &e[body..], &r[body..]);
    out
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

fn portable_dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// The vector kernels, written once over the lane operations each instruction-set module
/// defines ([`lane_ops`] plus `flush` and `hsum`). Every entry point is compiled with `$feat`
/// enabled, and everything it calls is inlined into it.
#[cfg(target_arch = "x86_64")]
macro_rules! vector_kernels {
    ($feat:literal, $n:expr) => {
        use super::{scalar_tail, trace_tail, Columns};
        use crate::fastexp::{EXP_POLY, FLUSH_ARG, LN2_HI, LN2_LO, MIN_ARG, ROUND};

        const N: usize = $n;

        /// `exp(x)` for `x <= 0`: the same reduction and polynomial as `fastexp::exp4`.
        #[inline(always)]
        fn exp(x: V) -> V {
            let v = max(x, splat(MIN_ARG));
            let t = fma(v, splat(std::f64::consts::LOG2_E), splat(ROUND));
            let k = sub(t, splat(ROUND));
            let r = fnma(k, splat(LN2_HI), v);
            let r = fnma(k, splat(LN2_LO), r);
            let mut p = splat(EXP_POLY[0]);
            for ci in &EXP_POLY[1..] {
                p = fma(p, r, splat(*ci));
            }
            mul(p, pow2_from_round(t, ROUND))
        }

        /// `exp(c |x - x_i|^2)` for the `N` points from `j`, the differences `x_d - x_{i,d}`
        /// left in `diff`.
        #[inline(always)]
        fn block<const D: usize>(
            t: Columns<'_>,
            xs: &[V; D],
            cv: V,
            j: usize,
            diff: &mut [V; D],
        ) -> V {
            let mut d2 = splat(0.0);
            for d in 0..D {
                diff[d] = sub(xs[d], load(&t.cols[d * t.n_pad + j..]));
                d2 = fma(diff[d], diff[d], d2);
            }
            exp(mul(d2, cv))
        }

        #[inline(always)]
        fn rbf_sums_d<const D: usize>(
            t: Columns<'_>,
            x: &[f64],
            c: f64,
            a: &[f64],
            grad: bool,
            g: &mut [f64; 8],
        ) -> f64 {
            let xs: [V; D] = std::array::from_fn(|d| splat(x[d]));
            let cv = splat(c);
            let mut acc = splat(0.0);
            let mut gacc = [splat(0.0); D];
            let mut diff = [splat(0.0); D];
            for j in (0..t.n_pad).step_by(N) {
                let w = mul(load(&a[j..]), block(t, &xs, cv, j, &mut diff));
                acc = add(acc, w);
                if grad {
                    for d in 0..D {
                        gacc[d] = fma(w, diff[d], gacc[d]);
                    }
                }
            }
            if grad {
                for d in 0..D {
                    g[d] = hsum(gacc[d]);
                }
            }
            hsum(acc)
        }

        #[target_feature(enable = $feat)]
        pub(super) fn rbf_sums(
            t: Columns<'_>,
            x: &[f64],
            c: f64,
            a: &[f64],
            grad: bool,
            g: &mut [f64; 8],
        ) -> f64 {
            match t.dim {
                1 => rbf_sums_d::<1>(t, x, c, a, grad, g),
                2 => rbf_sums_d::<2>(t, x, c, a, grad, g),
                3 => rbf_sums_d::<3>(t, x, c, a, grad, g),
                _ => rbf_sums_d::<4>(t, x, c, a, grad, g),
            }
        }

        #[inline(always)]
        fn rbf_vector_d<const D: usize>(
            t: Columns<'_>,
            x: &[f64],
            c: f64,
            s: f64,
            out: &mut [f64],
        ) {
            let xs: [V; D] = std::array::from_fn(|d| splat(x[d]));
            let (cv, sv) = (splat(c), splat(s));
            let mut diff = [splat(0.0); D];
            for j in (0..t.n_pad).step_by(N) {
                store(&mut out[j..], mul(sv, block(t, &xs, cv, j, &mut diff)));
            }
        }

        #[target_feature(enable = $feat)]
        pub(super) fn rbf_vector(t: Columns<'_>, x: &[f64], c: f64, s: f64, out: &mut [f64]) {
            match t.dim {
                1 => rbf_vector_d::<1>(t, x, c, s, out),
                2 => rbf_vector_d::<2>(t, x, c, s, out),
                3 => rbf_vector_d::<3>(t, x, c, s, out),
                _ => rbf_vector_d::<4>(t, x, c, s, out),
            }
        }

        #[target_feature(enable = $feat)]
        pub(super) fn scaled_exp_flush(c: f64, s: f64, r: &[f64], out: &mut [f64]) {
            let (cv, sv, lim) = (splat(c), splat(s), splat(FLUSH_ARG));
            let body = r.len() / N * N;
            for j in (0..body).step_by(N) {
                let v = mul(cv, load(&r[j..]));
                store(&mut out[j..], mul(sv, flush(v, lim, exp(v))));
            }
            scalar_tail(c, s, &r[body..], &mut out[body..]);
        }

        #[target_feature(enable = $feat)]
        pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
            dot_in(a, b)
        }

        #[target_feature(enable = $feat)]
        pub(super) fn trace_sums(a: &[f64], p: &[f64], e: &[f64], r: &[f64]) -> [f64; 4] {
            let body = a.len() / N * N;
            let (mut s0, mut s1, mut s2, mut s3) = (splat(0.0), splat(0.0), splat(0.0), splat(0.0));
            for j in (0..body).step_by(N) {
                let ev = load(&e[j..]);
                let ae = mul(load(&a[j..]), ev);
                let pe = mul(load(&p[j..]), ev);
                let rv = load(&r[j..]);
                s0 = add(s0, ae);
                s1 = add(s1, pe);
                s2 = fma(ae, rv, s2);
                s3 = fma(pe, rv, s3);
            }
            let mut out = [hsum(s0), hsum(s1), hsum(s2), hsum(s3)];
            trace_tail(&mut out, &a[body..], &p[body..], &e[body..], &r[body..]);
            out
        }

        #[target_feature(enable = $feat)]
        pub(super) fn forward_packed(rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
            for i in 0..x.len() {
                let row = &rows[i * (i + 1) / 2..][..i];
                x[i] = (x[i] - dot_in(row, &x[..i])) * inv_diag[i];
            }
        }

        #[target_feature(enable = $feat)]
        pub(super) fn backward_packed(rows: &[f64], inv_diag: &[f64], x: &mut [f64]) {
            for i in (0..x.len()).rev() {
                x[i] *= inv_diag[i];
                let (head, tail) = x.split_at_mut(i);
                sub_scaled_in(tail[0], &rows[i * (i + 1) / 2..][..i], head);
            }
        }

        #[inline(always)]
        fn dot_in(a: &[f64], b: &[f64]) -> f64 {
            let body = a.len() / (2 * N) * (2 * N);
            let (mut s0, mut s1) = (splat(0.0), splat(0.0));
            for j in (0..body).step_by(2 * N) {
                s0 = fma(load(&a[j..]), load(&b[j..]), s0);
                s1 = fma(load(&a[j + N..]), load(&b[j + N..]), s1);
            }
            let mut body = body;
            if a.len() - body >= N {
                s0 = fma(load(&a[body..]), load(&b[body..]), s0);
                body += N;
            }
            let mut s = hsum(add(s0, s1));
            for (x, y) in a[body..].iter().zip(&b[body..]) {
                s += x * y;
            }
            s
        }

        #[inline(always)]
        fn sub_scaled_in(s: f64, x: &[f64], y: &mut [f64]) {
            let body = x.len() / N * N;
            let sv = splat(s);
            for j in (0..body).step_by(N) {
                let v = fnma(sv, load(&x[j..]), load(&y[j..]));
                store(&mut y[j..], v);
            }
            for (b, a) in y[body..].iter_mut().zip(&x[body..]) {
                *b -= s * a;
            }
        }
    };
}

/// The arithmetic lane operations of one instruction set, from its intrinsics: `splat`,
/// `load` and `store` of the first `N` values of a slice (bounds-checked), `add`, `sub`, `mul`,
/// `fma(a, b, c) = a b + c`, `fnma(a, b, c) = c - a b`, `max`, and `pow2_from_round`.
#[cfg(target_arch = "x86_64")]
macro_rules! lane_ops {
    ($set1:ident, $loadu:ident, $storeu:ident, $add:ident, $sub:ident, $mul:ident,
     $fmadd:ident, $fnmadd:ident, $max:ident, $as_int:ident, $sub_i:ident, $set1_i:ident,
     $add_i:ident, $shl_i:ident, $as_float:ident) => {
        /// `2^k` from `t = k + ROUND` (the low bits of `t` hold `k`).
        #[inline(always)]
        fn pow2_from_round(t: V, round: f64) -> V {
            unsafe {
                let k = $sub_i($as_int(t), $set1_i(round.to_bits() as i64));
                $as_float($shl_i::<52>($add_i(k, $set1_i(1023))))
            }
        }
        #[inline(always)]
        fn splat(v: f64) -> V {
            unsafe { $set1(v) }
        }
        #[inline(always)]
        fn load(s: &[f64]) -> V {
            let s = &s[..N];
            unsafe { $loadu(s.as_ptr()) }
        }
        #[inline(always)]
        fn store(s: &mut [f64], v: V) {
            let s = &mut s[..N];
            unsafe { $storeu(s.as_mut_ptr(), v) }
        }
        #[inline(always)]
        fn add(a: V, b: V) -> V {
            unsafe { $add(a, b) }
        }
        #[inline(always)]
        fn sub(a: V, b: V) -> V {
            unsafe { $sub(a, b) }
        }
        #[inline(always)]
        fn mul(a: V, b: V) -> V {
            unsafe { $mul(a, b) }
        }
        #[inline(always)]
        fn fma(a: V, b: V, c: V) -> V {
            unsafe { $fmadd(a, b, c) }
        }
        #[inline(always)]
        fn fnma(a: V, b: V, c: V) -> V {
            unsafe { $fnmadd(a, b, c) }
        }
        #[inline(always)]
        fn max(a: V, b: V) -> V {
            unsafe { $max(a, b) }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;
    type V = __m512d;

    lane_ops!(
        _mm512_set1_pd,
        _mm512_loadu_pd,
        _mm512_storeu_pd,
        _mm512_add_pd,
        _mm512_sub_pd,
        _mm512_mul_pd,
        _mm512_fmadd_pd,
        _mm512_fnmadd_pd,
        _mm512_max_pd,
        _mm512_castpd_si512,
        _mm512_sub_epi64,
        _mm512_set1_epi64,
        _mm512_add_epi64,
        _mm512_slli_epi64,
        _mm512_castsi512_pd
    );
    /// `e` where `v >= lim`, `0` where `v < lim`.
    #[inline(always)]
    fn flush(v: V, lim: V, e: V) -> V {
        unsafe { _mm512_maskz_mov_pd(_mm512_cmp_pd_mask::<_CMP_GE_OQ>(v, lim), e) }
    }
    /// The lanes summed pairwise in a fixed order.
    #[inline(always)]
    fn hsum(v: V) -> f64 {
        let mut a = [0.0; 8];
        unsafe { _mm512_storeu_pd(a.as_mut_ptr(), v) };
        ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
    }

    vector_kernels!("avx512f", 8);
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    type V = __m256d;

    lane_ops!(
        _mm256_set1_pd,
        _mm256_loadu_pd,
        _mm256_storeu_pd,
        _mm256_add_pd,
        _mm256_sub_pd,
        _mm256_mul_pd,
        _mm256_fmadd_pd,
        _mm256_fnmadd_pd,
        _mm256_max_pd,
        _mm256_castpd_si256,
        _mm256_sub_epi64,
        _mm256_set1_epi64x,
        _mm256_add_epi64,
        _mm256_slli_epi64,
        _mm256_castsi256_pd
    );
    /// `e` where `v >= lim`, `0` where `v < lim`.
    #[inline(always)]
    fn flush(v: V, lim: V, e: V) -> V {
        unsafe { _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(v, lim), e) }
    }
    /// The lanes summed pairwise in a fixed order.
    #[inline(always)]
    fn hsum(v: V) -> f64 {
        let mut a = [0.0; 4];
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        (a[0] + a[1]) + (a[2] + a[3])
    }

    vector_kernels!("avx2,fma", 4);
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
                for (q, c) in [(0.3, -0.5), (-1.1, -6.2), (0.0, -1e-4), (1.7, -400.0)] {
                    let x: Vec<f64> = (0..dim).map(|d| q + 0.1 * d as f64).collect();
                    let mut g = [0.0; 8];
                    let m = rbf_sums(isa, t, &x, c, &a, true, &mut g);
                    let mut k = vec![0.0; n_pad];
                    rbf_vector(isa, t, &x, c, 2.5, &mut k);
                    // Per term: a few ulp of exp, plus the argument's rounding (about one ulp
                    // of |c r^2|) magnified by |c r^2|; sums add n ulp of their scale.
                    let eps = f64::EPSILON;
                    let (mut mr, mut tol) = (0.0, 0.0);
                    let mut gr = [0.0; 8];
                    let mut gtol = [0.0; 8];
                    for i in 0..n_pad {
                        let r2: f64 = (0..dim).map(|d| (x[d] - cols[d * n_pad + i]).powi(2)).sum();
                        // exp clamps its argument at -708 (fastexp's convention).
                        let v = (c * r2).max(-708.0);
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
