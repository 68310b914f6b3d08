//! One-dimensional root and minimum finders (Brent 1973, *Algorithms for Minimization
//! without Derivatives*, ch. 4 and 5), shared by the MPC solver and the chance-constrained
//! controller.

/// Brent's zero finder (Brent 1973, `zeroin`) for `f` on `[a, b]` with `f(a) f(b) <= 0`, given
/// `fa = f(a)`, `fb = f(b)`. Returns the final bracket `(a, fa, b, fb)` with `|b - a|` within
/// the tolerance (or the iteration limit reached) and whether it converged.
///
/// `accept(fb)` may end the search one evaluation early: when the interpolation step from
/// the best point `b` is shorter than the tolerance (the root is estimated within it of `b`),
/// Brent's method would evaluate `b` plus the tolerance only to shrink the bracket; if
/// `accept(fb)` holds, `b` is returned as converged instead (the returned pair is then
/// `(b, fb, b, fb)`).
pub fn zeroin(
    mut f: impl FnMut(f64) -> f64,
    a0: f64,
    fa0: f64,
    b0: f64,
    fb0: f64,
    tol: f64,
    max_iter: usize,
    accept: impl Fn(f64) -> bool,
) -> (f64, f64, f64, f64, bool) {
    let (mut a, mut fa, mut b, mut fb) = (a0, fa0, b0, fb0);
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..max_iter {
        if fb.signum() == fc.signum() && fb != 0.0 && fc != 0.0 {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return (c, fc, b, fb, true);
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut pp, mut qq);
            if a == c {
                pp = 2.0 * xm * s;
                qq = 1.0 - s;
            } else {
                let q0 = fa / fc;
                let r = fb / fc;
                pp = s * (2.0 * xm * q0 * (q0 - r) - (b - a) * (r - 1.0));
                qq = (q0 - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if pp > 0.0 {
                qq = -qq;
            }
            pp = pp.abs();
            if 2.0 * pp < (3.0 * xm * qq - (tol1 * qq).abs()).min((e * qq).abs()) {
                e = d;
                d = pp / qq;
                if d.abs() <= tol1 && accept(fb) {
                    return (b, fb, b, fb, true);
                }
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = f(b);
    }
    (c, fc, b, fb, false)
}

/// Brent's derivative-free minimiser (Brent 1973, `fmin`) of `f` on `[a, b]`. Returns
/// `(x, f(x), converged)`.
pub fn fmin(
    mut f: impl FnMut(f64) -> f64,
    mut a: f64,
    mut b: f64,
    tol: f64,
    max_iter: usize,
) -> (f64, f64, bool) {
    const CG: f64 = 0.381_966_011_250_105_1;
    let mut v = a + CG * (b - a);
    let mut w = v;
    let mut x = v;
    let mut e: f64 = 0.0;
    let mut d: f64 = 0.0;
    let mut fx = f(x);
    let mut fv = fx;
    let mut fw = fx;
    for _ in 0..max_iter {
        let xm = 0.5 * (a + b);
        let tol1 = f64::EPSILON.sqrt() * x.abs() + tol / 3.0;
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            return (x, fx, true);
        }
        let mut golden = true;
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let etemp = e;
            e = d;
            if p.abs() < (0.5 * q * etemp).abs() && p > q * (a - x) && p < q * (b - x) {
                d = p / q;
                let uu = x + d;
                if uu - a < tol2 || b - uu < tol2 {
                    d = tol1.copysign(xm - x);
                }
                golden = false;
            }
        }
        if golden {
            e = if x >= xm { a - x } else { b - x };
            d = CG * e;
        }
        let uu = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = f(uu);
        if fu <= fx {
            if uu >= x {
                a = x;
            } else {
                b = x;
            }
            v = w;
            fv = fw;
            w = x;
            fw = fx;
            x = uu;
            fx = fu;
        } else {
            if uu < x {
                a = uu;
            } else {
                b = uu;
            }
            if fu <= fw || w == x {
                v = w;
                fv = fw;
                w = uu;
                fw = fu;
            } else if fu <= fv || v == x || v == w {
                v = uu;
                fv = fu;
            }
        }
    }
    (x, fx, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeroin_finds_roots_to_tolerance() {
        let f = |x: f64| x * x * x - 2.0 * x - 5.0;
        let (_, _, b, _, ok) = zeroin(f, 2.0, f(2.0), 3.0, f(3.0), 1e-14, 100, |_| false);
        assert!(ok);
        assert!((b - 2.094_551_481_542_326_5).abs() < 1e-13);
        // Ending on a short interpolation step saves an evaluation and stays within tolerance.
        let counted = |early: bool| {
            let mut n = 0;
            let r = zeroin(
                |x| {
                    n += 1;
                    f(x)
                },
                2.0,
                f(2.0),
                3.0,
                f(3.0),
                1e-10,
                100,
                |_| early,
            );
            (r, n)
        };
        let (_, n_full) = counted(false);
        let ((a, _, b, _, ok), n_early) = counted(true);
        assert!(ok && a == b);
        assert!((b - 2.094_551_481_542_326_5).abs() < 1e-10);
        assert!(n_early < n_full, "{n_early} vs {n_full} evaluations");
    }

    #[test]
    fn fmin_finds_a_bracketed_minimum() {
        let (x, fx, ok) = fmin(|x: f64| (x - 0.3).powi(2) + 1.0, -1.0, 2.0, 1e-12, 100);
        assert!(ok);
        assert!((x - 0.3).abs() < 1e-7);
        assert!((fx - 1.0).abs() < 1e-13);
    }
}
