//! Projected BFGS for small bound-constrained problems (the log-hyperparameters of a GP).
//!
//! Minimises `f(x)` over the box `lo <= x <= hi`. Each iteration: the variables at a bound whose
//! gradient pushes outward are held (the active set); on the others the search direction is
//! `d = -H g` with the dense BFGS inverse-Hessian `H` (reset to the identity when `d` is not a
//! descent direction); the step follows the projected path `P(x + a d)` from `a = 1` (from
//! `a = 1 / |d|` while `H` is the unscaled identity, as L-BFGS-B starts) with Armijo
//! backtracking, each trial step the minimiser of the quadratic through `f(x)`, the slope and
//! the rejected value, kept within `[0.1, 0.5]` of the last. Stops when the projected gradient
//! `|P(x - g) - x|_inf <= gtol` or when `f` stalls. Written here rather than taken from a crate because argmin's L-BFGS has no bounds,
//! and a dense BFGS on two to five variables is a page of code with no dependency.

/// Why the optimiser stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// Projected gradient below tolerance.
    Converged,
    /// Relative decrease of `f` below tolerance.
    Stalled,
    /// Iteration limit.
    MaxIterations,
}

/// Result of a minimisation.
#[derive(Debug, Clone)]
pub struct Minimum {
    /// Minimiser.
    pub x: Vec<f64>,
    /// `f(x)`.
    pub f: f64,
    /// Iterations.
    pub iterations: usize,
    /// Function evaluations.
    pub evaluations: usize,
    /// Why it stopped.
    pub termination: Termination,
}

fn project(x: &mut [f64], bounds: &[(f64, f64)]) {
    for (v, &(lo, hi)) in x.iter_mut().zip(bounds) {
        *v = v.clamp(lo, hi);
    }
}

/// Minimises `fg(x, grad) -> f` over the box `bounds` from `x0`. `fg` writes the gradient
/// when given a buffer; the line search asks for values only at its trial points and for the
/// gradient at the accepted one (called right after its value, so a caller can reuse work).
///
/// Stops when the projected gradient's largest component is at most `gtol`, or when an
/// iteration lowers `f` by at most `ftol * max(|f_k|, |f_k+1|, 1)` (scipy's L-BFGS-B
/// criteria, `pgtol` and `factr * eps`).
pub fn minimize_box(
    mut fg: impl FnMut(&[f64], Option<&mut [f64]>) -> f64,
    x0: &[f64],
    bounds: &[(f64, f64)],
    max_iter: usize,
    gtol: f64,
    ftol: f64,
) -> Minimum {
    let n = x0.len();
    let mut x = x0.to_vec();
    project(&mut x, bounds);
    let mut g = vec![0.0; n];
    let mut f = fg(&x, Some(&mut g));
    let mut evaluations = 1;
    let mut h = identity(n);
    // `h` is the identity itself, not yet scaled by a curvature pair.
    let mut unscaled = true;
    let mut xt = vec![0.0; n];
    let mut gt = vec![0.0; n];
    let mut x2 = vec![0.0; n];
    let mut d = vec![0.0; n];
    let mut termination = Termination::MaxIterations;
    let mut iterations = 0;
    while iterations < max_iter {
        // Projected gradient and active set.
        let mut pg: f64 = 0.0;
        let mut free = vec![true; n];
        for i in 0..n {
            let (lo, hi) = bounds[i];
            let step = (x[i] - g[i]).clamp(lo, hi) - x[i];
            pg = pg.max(step.abs());
            if (x[i] <= lo && g[i] > 0.0) || (x[i] >= hi && g[i] < 0.0) {
                free[i] = false;
            }
        }
        if pg <= gtol {
            termination = Termination::Converged;
            break;
        }
        iterations += 1;
        let mut slope = direction(&h, &g, &free, &mut d);
        if slope >= 0.0 {
            h = identity(n);
            unscaled = true;
            slope = direction(&h, &g, &free, &mut d);
        }
        // Armijo backtracking along the projected path. Projection can turn a quasi-Newton
        // step uphill (a variable on its bound with an inward gradient that the direction
        // pushes outward); then the search restarts once along the projected steepest descent,
        // which always descends.
        // The first trial step is 1 on a quasi-Newton direction, and `1 / |d|` on the unscaled
        // steepest descent of the first iteration or after a reset (as L-BFGS-B starts), whose
        // length carries the gradient's units rather than the variables'.
        let alpha0 = if unscaled {
            (1.0 / norm(&d)).min(1.0)
        } else {
            1.0
        };
        let mut alpha = alpha0;
        let mut accepted = false;
        let mut ft = f;
        let mut reset = false;
        for _ in 0..40 {
            for i in 0..n {
                xt[i] = x[i] + alpha * d[i];
            }
            project(&mut xt, bounds);
            let decrease: f64 = (0..n).map(|i| g[i] * (xt[i] - x[i])).sum();
            if decrease >= 0.0 {
                if reset {
                    break;
                }
                reset = true;
                h = identity(n);
                unscaled = true;
                let _ = direction(&h, &g, &free, &mut d);
                alpha = (1.0 / norm(&d)).min(1.0);
                continue;
            }
            ft = fg(&xt, None);
            evaluations += 1;
            if ft.is_finite() && ft <= f + 1e-4 * decrease {
                accepted = true;
                ft = fg(&xt, Some(&mut gt));
                break;
            }
            alpha *= backtrack(f, ft, decrease);
        }
        if !accepted {
            termination = Termination::Stalled;
            break;
        }
        // Accepted at the full step while the slope along d is still steep (the curvature
        // condition of Wolfe fails): the quasi-Newton scale is too small, so extrapolate by
        // doubling while the value keeps falling; without this a start on a flat ridge crawls
        // (one full step per iteration, each far too short).
        if alpha == alpha0 {
            let mut slope_t: f64 = (0..n).map(|i| gt[i] * d[i]).sum();
            let mut a = 1.0;
            for _ in 0..30 {
                if slope_t >= 0.9 * slope {
                    break;
                }
                a *= 2.0;
                for i in 0..n {
                    x2[i] = x[i] + a * d[i];
                }
                project(&mut x2, bounds);
                if x2 == xt {
                    break;
                }
                let decrease: f64 = (0..n).map(|i| g[i] * (x2[i] - x[i])).sum();
                let f2 = fg(&x2, None);
                evaluations += 1;
                if !(f2.is_finite() && f2 < ft && f2 <= f + 1e-4 * decrease) {
                    break;
                }
                ft = fg(&x2, Some(&mut gt));
                xt.copy_from_slice(&x2);
                slope_t = (0..n).map(|i| gt[i] * d[i]).sum();
            }
        }
        // BFGS update of the inverse Hessian with s = xt - x, y = gt - g (skipped if s'y <= 0).
        let s: Vec<f64> = (0..n).map(|i| xt[i] - x[i]).collect();
        let y: Vec<f64> = (0..n).map(|i| gt[i] - g[i]).collect();
        let sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
        let yy: f64 = y.iter().map(|v| v * v).sum();
        if sy > 1e-12 * yy.sqrt() * s.iter().map(|v| v * v).sum::<f64>().sqrt() {
            if unscaled {
                // Scale the initial Hessian guess (Nocedal & Wright eq. 6.20).
                h = identity(n);
                let gamma = sy / yy;
                h.iter_mut().for_each(|v| *v *= gamma);
            }
            bfgs_update(&mut h, &s, &y, sy);
            unscaled = false;
        }
        let df = f - ft;
        x.copy_from_slice(&xt);
        g.copy_from_slice(&gt);
        f = ft;
        if df.abs() <= ftol * f.abs().max(ft.abs()).max(1.0) {
            termination = Termination::Stalled;
            break;
        }
    }
    Minimum {
        x,
        f,
        iterations,
        evaluations,
        termination,
    }
}

/// L-BFGS-B's first iteration (Byrd, Lu, Nocedal & Zhu, SIAM J. Sci. Comput. 16, 1995, with
/// `B = I`; scipy's `fmin_l_bfgs_b` on a boxed problem): from `x`, the segment to the projected
/// steepest-descent point `P(x - g)`, searched from its far end by backtracking until Armijo's
/// condition `f(x + a d) <= f(x) + 1e-4 a g.d` holds, each trial step the minimiser of the
/// quadratic through `f(x)`, the slope and the last value (kept within `[0.1, 0.5]` of the last
/// step). Far from the optimum `|g|` is large and `P(x - g)` is a corner of the box, so this
/// first look spans the box along the gradient before any curvature is known; it is what lets
/// scikit-learn's fits leave the basin of their starting values. Returns the accepted point and
/// its value, or `None` when no trial lowers `f` (a stationary point, or a start where `f` is
/// not finite).
pub fn cauchy_step(
    mut fg: impl FnMut(&[f64], Option<&mut [f64]>) -> f64,
    x0: &[f64],
    bounds: &[(f64, f64)],
) -> Option<(Vec<f64>, f64)> {
    let n = x0.len();
    let mut x = x0.to_vec();
    project(&mut x, bounds);
    let mut g = vec![0.0; n];
    let f = fg(&x, Some(&mut g));
    if !f.is_finite() || g.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let d: Vec<f64> = (0..n)
        .map(|i| (x[i] - g[i]).clamp(bounds[i].0, bounds[i].1) - x[i])
        .collect();
    let slope: f64 = (0..n).map(|i| g[i] * d[i]).sum();
    if slope >= 0.0 {
        return None;
    }
    let mut alpha: f64 = 1.0;
    let mut xt = vec![0.0; n];
    for _ in 0..40 {
        for i in 0..n {
            // On the segment, so inside the box; the clamp only guards rounding.
            xt[i] = (x[i] + alpha * d[i]).clamp(bounds[i].0, bounds[i].1);
        }
        let ft = fg(&xt, None);
        let decrease = alpha * slope;
        if ft.is_finite() && ft <= f + 1e-4 * decrease {
            return Some((xt, ft));
        }
        alpha *= backtrack(f, ft, decrease);
    }
    None
}

/// The factor that shortens a rejected step: the minimiser of the quadratic through `f` (at
/// 0), the predicted decrease `decrease` (the slope times the step) and `ft` (at the step),
/// kept within `[0.1, 0.5]` (Nocedal & Wright sec. 3.5); `0.5` when `ft` is not finite or the
/// quadratic has no minimum.
fn backtrack(f: f64, ft: f64, decrease: f64) -> f64 {
    let curvature = ft - f - decrease;
    if ft.is_finite() && curvature > 0.0 {
        (-0.5 * decrease / curvature).clamp(0.1, 0.5)
    } else {
        0.5
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn identity(n: usize) -> Vec<f64> {
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        h[i * n + i] = 1.0;
    }
    h
}

/// `d = -H g` on the free variables (zero on the active ones); returns `g . d`.
fn direction(h: &[f64], g: &[f64], free: &[bool], d: &mut [f64]) -> f64 {
    let n = g.len();
    let mut slope = 0.0;
    for i in 0..n {
        d[i] = 0.0;
        if free[i] {
            for j in 0..n {
                if free[j] {
                    d[i] -= h[i * n + j] * g[j];
                }
            }
        }
        slope += g[i] * d[i];
    }
    slope
}

/// `H <- (I - rho s y') H (I - rho y s') + rho s s'`, `rho = 1 / (s'y)`.
fn bfgs_update(h: &mut [f64], s: &[f64], y: &[f64], sy: f64) {
    let n = s.len();
    let rho = 1.0 / sy;
    let hy: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| h[i * n + j] * y[j]).sum())
        .collect();
    let yhy: f64 = y.iter().zip(&hy).map(|(a, b)| a * b).sum();
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] +=
                -rho * (hy[i] * s[j] + s[i] * hy[j]) + (rho * rho * yhy + rho) * s[i] * s[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rosenbrock_minimum_is_found() {
        let f = |x: &[f64], g: Option<&mut [f64]>| {
            let (a, b) = (x[0], x[1]);
            if let Some(g) = g {
                g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
                g[1] = 200.0 * (b - a * a);
            }
            (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
        };
        let m = minimize_box(
            f,
            &[-1.2, 1.0],
            &[(-5.0, 5.0), (-5.0, 5.0)],
            500,
            1e-9,
            1e-15,
        );
        assert!(
            (m.x[0] - 1.0).abs() < 1e-6 && (m.x[1] - 1.0).abs() < 1e-6,
            "{m:?}"
        );
    }

    #[test]
    fn active_bound_is_respected() {
        // min (x-3)^2 + (y+1)^2 on [0,2] x [0,2]: (2, 0).
        let f = |x: &[f64], g: Option<&mut [f64]>| {
            if let Some(g) = g {
                g[0] = 2.0 * (x[0] - 3.0);
                g[1] = 2.0 * (x[1] + 1.0);
            }
            (x[0] - 3.0).powi(2) + (x[1] + 1.0).powi(2)
        };
        let m = minimize_box(f, &[1.0, 1.0], &[(0.0, 2.0), (0.0, 2.0)], 100, 1e-10, 1e-15);
        assert_eq!(m.x, vec![2.0, 0.0]);
        assert_eq!(m.termination, Termination::Converged);
    }

    #[test]
    fn backtracking_interpolates_to_the_minimiser_of_a_quadratic() {
        // f = 100 (x - 0.01)^2 from 0: the first trial step 1/|d| = 0.5 overshoots to 1, the
        // interpolated ones go to 0.1 (clamped at a tenth) and then exactly to 0.01; plain
        // halving would take seven trials and still miss it.
        let f = |x: &[f64], g: Option<&mut [f64]>| {
            if let Some(g) = g {
                g[0] = 200.0 * (x[0] - 0.01);
            }
            100.0 * (x[0] - 0.01).powi(2)
        };
        let m = minimize_box(f, &[0.0], &[(-5.0, 5.0)], 100, 1e-12, 0.0);
        assert!((m.x[0] - 0.01).abs() < 1e-15, "{m:?}");
        assert_eq!((m.iterations, m.evaluations), (1, 4), "{m:?}");
        assert_eq!(m.termination, Termination::Converged);
    }

    #[test]
    fn cauchy_step_searches_back_from_the_box_corner() {
        // f = (x - 1)^2 + 10 (y - 1)^2 on [-4, 4]^2 from (0, 0): g = (-2, -20), P(x - g) is
        // the corner (2, 4); the quadratic backtrack along the segment to it lands where
        // Armijo holds, lowering f, inside the box and on the segment.
        let f = |x: &[f64], g: Option<&mut [f64]>| {
            if let Some(g) = g {
                g[0] = 2.0 * (x[0] - 1.0);
                g[1] = 20.0 * (x[1] - 1.0);
            }
            (x[0] - 1.0).powi(2) + 10.0 * (x[1] - 1.0).powi(2)
        };
        let (x, fx) = cauchy_step(f, &[0.0, 0.0], &[(-4.0, 4.0), (-4.0, 4.0)]).expect("a step");
        let a = x[0] / 2.0;
        assert!(
            a > 0.0 && a < 1.0 && (x[1] - 4.0 * a).abs() < 1e-15,
            "{x:?}"
        );
        assert!(
            fx < 11.0 - 1e-4 * a * (2.0 * 2.0 + 20.0 * 4.0),
            "{x:?}: {fx}"
        );
        // Along the segment f = 164 a^2 - 84 a + 11 is a quadratic, so the one interpolation
        // from a = 1 lands on its minimiser a = 42 / 164 (inside the [0.1, 0.5] safeguard).
        assert!((a - 42.0 / 164.0).abs() < 1e-12, "{a}");
        // At a stationary point there is no step.
        let g0 = |x: &[f64], g: Option<&mut [f64]>| {
            if let Some(g) = g {
                g[0] = 2.0 * x[0];
            }
            x[0] * x[0]
        };
        assert!(cauchy_step(g0, &[0.0], &[(-1.0, 1.0)]).is_none());
    }
}
