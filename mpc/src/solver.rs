//! The global solver of the bounded MPC problem with state constraints.
//!
//! The problem has at most [`MAX_CONTROL_HORIZON`] free inputs, each in a box, and its cost has
//! a few local minima (stop in the elastic dead zone, or bend past it). A local method started
//! on the wrong side stalls the loop, so the solver is global by construction:
//!
//! * **last free input** (the whole problem when `M = 1`): the cost `phi(u)` and the state
//!   slack `s(u) = max_j max(x_j - x_max, x_min - x_j)` are scanned on a uniform grid of the
//!   input box; at every grid point that is a local minimum among its feasible neighbours, and
//!   at every feasible point next to an infeasible one, the bracket is cut to the feasible set (the root of `s` by Brent's zero finder, from the
//!   feasible side) and the minimum inside it is refined as a root of `phi'` (exact derivative
//!   through the model's Jacobian) by Brent's zero finder. Where the end slopes and values of a
//!   sub-bracket contradict a monotone piece (both slopes positive but the right end lower, the
//!   signature of a basin narrower than the grid, e.g. between the elastic limit `2c` and a
//!   state bound), the bracket is bisected until the slope flips. The best feasible candidate
//!   wins (interior stationary point, feasibility boundary or box end: the KKT points of a 1-D
//!   problem);
//! * **earlier inputs** (`M > 1`): the same scan, four times finer, on the value function
//!   `V(u_i) = min` over the later inputs (solved exactly as above), refined by Brent's
//!   derivative-free minimiser.
//!
//! Model rollouts are the cost of a solve (two GP evaluations each for `P = 2`), so none is
//! spent twice or for nothing: every rollout carries the cost's derivative along the last
//! input and is remembered for the rest of the solve (refinements start at grid points);
//! a root search ends when its interpolation step falls below the tolerance instead of
//! evaluating one more point to shrink the bracket; and a feasibility boundary is located
//! to `1e-4` rad first, then to `tol_u` only where the cost does not fall from it into the
//! feasible set (only there can the boundary be the minimum; elsewhere the search goes on
//! inward from the coarse end, and the sliver it leaves out would have to hold a whole basin
//! of the cost to matter; the fitted GP's length scale in `u` is about 0.04 rad, 400 times
//! wider).
//!
//! This is a short hand-written method rather than a general NLP crate because the problem is
//! tiny (1 to 3 variables) and non-convex: a general local solver (IPOPT, PANOC) needs the same
//! global scan around it, and the scan plus bracketed 1-D refinement reaches the optimum to
//! the input tolerance `tol_u` in about twenty model rollouts without allocation.
//!
//! What "global" rests on: a basin narrower than a grid cell is found when it shows in the
//! slopes and values at the cell's ends (above); one that leaves no such trace is not. The
//! default grid (8 intervals over the input box) is checked against brute force on hundreds of
//! random states of both models, just short of the target included, where it matters; a
//! coarser grid (4) fails that test for the GP model.
//!
//! The result is always feasible when a feasible grid point exists; otherwise the input with
//! the smallest constraint violation is returned, flagged infeasible.

use serde::{Deserialize, Serialize};

use crate::brent::{fmin, zeroin};
use crate::model::SpringbackModel;
use crate::problem::{MpcProblem, Tail, MAX_CONTROL_HORIZON};
use crate::MpcError;

/// Solver settings; in files, a missing field takes its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSettings {
    /// Grid intervals per input over the input box (the scan that makes the solver global).
    pub grid: usize,
    /// Absolute tolerance on the inputs of the refinement \[rad\].
    pub tol_u: f64,
    /// Iteration limit of each 1-D refinement.
    pub max_iter: usize,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            grid: 8,
            tol_u: 1e-9,
            max_iter: 60,
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolveStatus {
    /// Every refinement met its tolerance within its iteration limit.
    pub converged: bool,
    /// The returned inputs satisfy the state bounds.
    pub feasible: bool,
    /// Model rollouts (cost evaluations) used.
    pub iterations: usize,
    /// Largest state-bound violation of the returned inputs \[rad\] (0 when feasible).
    pub violation: f64,
    /// Cost of the returned inputs.
    pub cost: f64,
}

/// Cost, slack and (optionally) the derivative of the cost along one input of a rollout.
#[derive(Debug, Clone, Copy)]
struct Eval {
    cost: f64,
    slack: f64,
    dcost: f64,
}

impl Eval {
    /// No rollout (an empty memo slot).
    const NONE: Eval = Eval {
        cost: f64::INFINITY,
        slack: f64::INFINITY,
        dcost: f64::NAN,
    };
}

/// Rolls the model out over the horizon from `x0` with the free inputs `u` (length `M`).
/// `deriv = Some(i)` also returns `d cost / d u_i`. `slack <= 0` means feasible.
fn rollout<M: SpringbackModel + ?Sized>(
    model: &M,
    p: &MpcProblem,
    x0: f64,
    u: &[f64],
    deriv: Option<usize>,
) -> Eval {
    let m = p.control_horizon;
    let mut x = x0;
    let mut dx = 0.0;
    let mut cost = 0.0;
    let mut dcost = 0.0;
    let mut slack = f64::NEG_INFINITY;
    for j in 0..p.horizon {
        let (uj, duj) = if j < m {
            (u[j], if deriv == Some(j) { 1.0 } else { 0.0 })
        } else {
            match p.tail {
                Tail::Zero => (0.0, 0.0),
                Tail::Hold => (u[m - 1], if deriv == Some(m - 1) { 1.0 } else { 0.0 }),
            }
        };
        let e = x - p.x_ref;
        cost += p.q * e * e + p.r * uj * uj;
        if deriv.is_some() {
            dcost += 2.0 * p.q * e * dx + 2.0 * p.r * uj * duj;
            let (f, fx, fu) = model.predict_grad(x, uj);
            dx = fx * dx + fu * duj;
            x = f;
        } else {
            x = model.predict(x, uj);
        }
        slack = slack.max(x - p.x_max).max(p.x_min - x);
    }
    let e = x - p.x_ref;
    cost += p.qf * e * e;
    dcost += 2.0 * p.qf * e * dx;
    if !(cost.is_finite() && slack.is_finite()) {
        return Eval {
            cost: f64::INFINITY,
            slack: f64::INFINITY,
            dcost: f64::NAN,
        };
    }
    Eval { cost, slack, dcost }
}

/// Scan refinement of the inputs before the last (see [`Solver`]).
const OUTER_GRID_FACTOR: usize = 4;

/// Merit for derivative-free refinement: the cost where feasible, a huge value growing with the
/// violation elsewhere.
#[inline]
fn merit(cost: f64, slack: f64) -> f64 {
    if slack <= 0.0 {
        cost
    } else if slack.is_finite() {
        1e200 * (1.0 + slack)
    } else {
        f64::MAX
    }
}

/// `true` when `(c1, s1)` is better than `(c2, s2)`: feasible beats infeasible, then lower cost
/// (feasible) or lower violation (infeasible).
#[inline]
fn better(c1: f64, s1: f64, c2: f64, s2: f64) -> bool {
    match (s1 <= 0.0, s2 <= 0.0) {
        (true, false) => true,
        (false, true) => false,
        (true, true) => c1 < c2,
        (false, false) => s1 < s2,
    }
}

/// What one solve holds fixed: the model, the problem, the measured state, the number of free
/// inputs and the warm start (NaN where there is none).
struct Ctx<'a, M: ?Sized> {
    model: &'a M,
    p: &'a MpcProblem,
    x0: f64,
    m: usize,
    warm: [f64; MAX_CONTROL_HORIZON],
}

/// The global MPC solver. Holds its scan buffers (allocated once), so a solve does not
/// allocate.
#[derive(Debug, Clone)]
pub struct Solver {
    settings: SolverSettings,
    /// Current free inputs.
    u: [f64; MAX_CONTROL_HORIZON],
    /// Scan values per level: cost and slack at the grid points.
    cost: Vec<Vec<f64>>,
    slack: Vec<Vec<f64>>,
    evals: usize,
    converged: bool,
    /// The last rollouts of this solve (a ring of [`MEMO`]) and how many were stored.
    memo: [([f64; MAX_CONTROL_HORIZON], Eval); MEMO],
    memo_len: usize,
}

/// Tolerance \[rad\] of the first search for a feasibility boundary (see `Solver::boundary`):
/// 0.006 deg, far below the resolution of a bend and of the models.
const BOUNDARY_COARSE: f64 = 1e-4;

/// Rollouts remembered within a solve.
const MEMO: usize = 32;

impl Solver {
    /// A solver with `settings` (`grid >= 2`, `tol_u > 0`, `max_iter >= 1`; smaller values are
    /// raised to these).
    pub fn new(settings: SolverSettings) -> Self {
        let settings = SolverSettings {
            grid: settings.grid.max(2),
            tol_u: if settings.tol_u > 0.0 {
                settings.tol_u
            } else {
                1e-11
            },
            max_iter: settings.max_iter.max(1),
        };
        let n = OUTER_GRID_FACTOR * settings.grid + 1;
        Self {
            settings,
            u: [0.0; MAX_CONTROL_HORIZON],
            cost: vec![vec![0.0; n]; MAX_CONTROL_HORIZON],
            slack: vec![vec![0.0; n]; MAX_CONTROL_HORIZON],
            evals: 0,
            converged: true,
            memo: [([f64::NAN; MAX_CONTROL_HORIZON], Eval::NONE); MEMO],
            memo_len: 0,
        }
    }

    /// Grid intervals of level `i` of `m`: the last free input uses `grid` (its refinement
    /// sees slopes and detects basins narrower than a cell); earlier inputs, refined without
    /// derivatives, use four times as many.
    fn grid_at(&self, i: usize, m: usize) -> usize {
        if i + 1 == m {
            self.settings.grid
        } else {
            OUTER_GRID_FACTOR * self.settings.grid
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> SolverSettings {
        self.settings
    }

    /// The free inputs of the last solve (length `M` of the problem solved).
    pub fn inputs(&self, m: usize) -> &[f64] {
        &self.u[..m.min(MAX_CONTROL_HORIZON)]
    }

    /// Solves `problem` from the measured state `x0`, optionally warm-started from a previous
    /// plan `warm` (its first `M` values, clamped to the input bounds; the cell around it is
    /// refined as well as the scan's candidates). Returns the status; the inputs are in
    /// [`Solver::inputs`]. An invalid problem ([`MpcProblem::validate`]: bounds, weights,
    /// horizons up to [`MAX_CONTROL_HORIZON`]) or a non-finite `x0` or warm start is an error
    /// naming the field, before any work.
    pub fn solve<M: SpringbackModel + ?Sized>(
        &mut self,
        model: &M,
        problem: &MpcProblem,
        x0: f64,
        warm: Option<&[f64]>,
    ) -> Result<SolveStatus, MpcError> {
        problem.validate()?;
        if !x0.is_finite() {
            return Err(MpcError::NotFinite {
                field: "x0",
                value: x0,
            });
        }
        if let Some(&v) = warm.and_then(|w| w.iter().find(|v| !v.is_finite())) {
            return Err(MpcError::NotFinite {
                field: "warm",
                value: v,
            });
        }
        self.evals = 0;
        self.converged = true;
        self.memo_len = 0;
        let m = problem.control_horizon;
        let mut w = [f64::NAN; MAX_CONTROL_HORIZON];
        if let Some(ws) = warm {
            for (a, b) in w.iter_mut().zip(ws) {
                *a = b.clamp(problem.u_min, problem.u_max);
            }
        }
        for i in 0..m {
            self.u[i] = if w[i].is_finite() {
                w[i]
            } else {
                problem.u_min
            };
        }
        let cx = Ctx {
            model,
            p: problem,
            x0,
            m,
            warm: w,
        };
        let (cost, slack) = self.level(&cx, 0);
        let violation = slack.max(0.0);
        Ok(SolveStatus {
            converged: self.converged,
            feasible: slack <= 0.0,
            iterations: self.evals,
            violation: if violation.is_finite() {
                violation
            } else {
                f64::INFINITY
            },
            cost,
        })
    }

    /// The rollout of the current inputs with the derivative along the last free input (all
    /// rollouts of a solve vary the last input; the derivative costs little more than the
    /// value). A rollout of inputs seen in the last [`MEMO`] rollouts of this solve is not
    /// repeated: refinements start at grid points, and their final answer is a point they
    /// evaluated.
    fn eval<M: SpringbackModel + ?Sized>(&mut self, cx: &Ctx<'_, M>) -> Eval {
        let m = cx.m;
        let stored = self.memo_len.min(MEMO);
        if let Some((_, e)) = self.memo[..stored]
            .iter()
            .find(|(k, _)| k[..m] == self.u[..m])
        {
            return *e;
        }
        self.evals += 1;
        let e = rollout(cx.model, cx.p, cx.x0, &self.u[..m], Some(m - 1));
        self.memo[self.memo_len % MEMO] = (self.u, e);
        self.memo_len += 1;
        e
    }

    /// Optimises input `i` (and, recursively, the later ones) with the earlier inputs fixed.
    /// Leaves the optimum in `self.u[i..m]` and returns its `(cost, slack)`.
    fn level<M: SpringbackModel + ?Sized>(&mut self, cx: &Ctx<'_, M>, i: usize) -> (f64, f64) {
        let (lo, hi) = (cx.p.u_min, cx.p.u_max);
        let k_max = self.grid_at(i, cx.m);
        let at = |k: usize| lo + (hi - lo) * (k as f64) / (k_max as f64);
        let last = i + 1 == cx.m;
        // Scan.
        for k in 0..=k_max {
            self.u[i] = at(k);
            let (c, s) = if last {
                let e = self.eval(cx);
                (e.cost, e.slack)
            } else {
                self.level(cx, i + 1)
            };
            self.cost[i][k] = c;
            self.slack[i][k] = s;
        }
        // Best grid point (the fallback when nothing is feasible).
        let mut best_k = 0;
        for k in 1..=k_max {
            if better(
                self.cost[i][k],
                self.slack[i][k],
                self.cost[i][best_k],
                self.slack[i][best_k],
            ) {
                best_k = k;
            }
        }
        let mut best = (at(best_k), self.cost[i][best_k], self.slack[i][best_k]);
        if hi > lo && self.slack[i][best_k] <= 0.0 {
            for k in 0..=k_max {
                if self.slack[i][k] > 0.0 {
                    continue;
                }
                let c = self.cost[i][k];
                let left_ok = k == 0 || self.slack[i][k - 1] > 0.0 || c <= self.cost[i][k - 1];
                let right_ok = k == k_max || self.slack[i][k + 1] > 0.0 || c <= self.cost[i][k + 1];
                // A feasibility boundary next to a feasible point may hide a minimum on the
                // boundary itself: examine it whatever the grid values say.
                let at_boundary = (k > 0 && self.slack[i][k - 1] > 0.0)
                    || (k < k_max && self.slack[i][k + 1] > 0.0);
                if !(at_boundary || left_ok && right_ok) {
                    continue;
                }
                let cand = self.refine_around(cx, i, k);
                if better(cand.1, cand.2, best.1, best.2) {
                    best = cand;
                }
            }
            // The warm start's cell, if the scan did not already refine around it.
            if w_in(cx.warm[i], lo, hi) {
                let k = (((cx.warm[i] - lo) / (hi - lo)) * k_max as f64).floor() as usize;
                let k = k.min(k_max - 1);
                if self.slack[i][k] <= 0.0 && self.slack[i][k + 1] <= 0.0 {
                    let cand = if last {
                        let mid = cx.warm[i];
                        self.refine_last(cx, i, at(k), mid, at(k + 1))
                    } else {
                        self.refine_outer(cx, i, at(k), at(k + 1))
                    };
                    if better(cand.1, cand.2, best.1, best.2) {
                        best = cand;
                    }
                }
            }
        }
        // Leave the winner (and its later inputs) in place.
        self.u[i] = best.0;
        if last {
            (best.1, best.2)
        } else {
            self.level(cx, i + 1)
        }
    }

    /// Refines the grid local minimum `k` of level `i`: the bracket between its neighbours, cut
    /// to the feasible set.
    fn refine_around<M: SpringbackModel + ?Sized>(
        &mut self,
        cx: &Ctx<'_, M>,
        i: usize,
        k: usize,
    ) -> (f64, f64, f64) {
        let (lo, hi) = (cx.p.u_min, cx.p.u_max);
        let k_max = self.grid_at(i, cx.m);
        let at = |k: usize| lo + (hi - lo) * (k as f64) / (k_max as f64);
        let uk = at(k);
        let left = if k == 0 {
            uk
        } else if self.slack[i][k - 1] <= 0.0 {
            at(k - 1)
        } else {
            let sk = self.slack[i][k];
            let sl = self.slack[i][k - 1];
            self.boundary(cx, i, uk, sk, at(k - 1), sl)
        };
        let right = if k == k_max {
            uk
        } else if self.slack[i][k + 1] <= 0.0 {
            at(k + 1)
        } else {
            let sk = self.slack[i][k];
            let sr = self.slack[i][k + 1];
            self.boundary(cx, i, uk, sk, at(k + 1), sr)
        };
        if i + 1 == cx.m {
            self.refine_last(cx, i, left, uk, right)
        } else {
            self.refine_outer(cx, i, left, right)
        }
    }

    /// The feasible end of the feasibility boundary between `u_in` (feasible, slack `s_in`)
    /// and `u_out` (infeasible).
    ///
    /// For the last free input the root of the slack is first found to [`BOUNDARY_COARSE`];
    /// it is refined to `tol_u` only where the boundary can be the minimum of its side, i.e.
    /// where the cost does not fall from it into the feasible set (`phi' >= 0` at a boundary
    /// with the feasible side to its right, `phi' <= 0` to its left). Elsewhere the refinement
    /// searches the feasible bracket from the coarse end, which costs more than the boundary
    /// by less than `|phi'|` times the sliver it leaves out.
    fn boundary<M: SpringbackModel + ?Sized>(
        &mut self,
        cx: &Ctx<'_, M>,
        i: usize,
        u_in: f64,
        s_in: f64,
        u_out: f64,
        s_out: f64,
    ) -> f64 {
        let (tol, it) = (self.settings.tol_u, self.settings.max_iter);
        let last = i + 1 == cx.m;
        let s_out = if s_out.is_finite() { s_out } else { 1.0 };
        let slack = |s: &mut Self, u: f64| {
            s.u[i] = u;
            let v = if last {
                s.eval(cx).slack
            } else {
                s.level(cx, i + 1).1
            };
            if v.is_finite() {
                v
            } else {
                1.0
            }
        };
        let feasible_end = |a: f64, fa: f64, b: f64, fb: f64| {
            if fb <= 0.0 {
                b
            } else if fa <= 0.0 {
                a
            } else {
                u_in
            }
        };
        let mut bracket = (u_in, s_in, u_out, s_out);
        if last && tol < BOUNDARY_COARSE {
            let (a, fa, b, fb, ok) = zeroin(
                |u| slack(self, u),
                u_in,
                s_in,
                u_out,
                s_out,
                BOUNDARY_COARSE,
                it,
                |s| s <= 0.0,
            );
            let end = feasible_end(a, fa, b, fb);
            self.u[i] = end;
            let d = self.eval(cx).dcost;
            // The feasible side lies towards u_in.
            let falls_inward = if u_in > u_out { d < 0.0 } else { d > 0.0 };
            if ok && falls_inward {
                return end;
            }
            if fa.signum() != fb.signum() || fa == 0.0 || fb == 0.0 {
                bracket = (a, fa, b, fb);
            }
        }
        let (a, fa, b, fb, ok) = zeroin(
            |u| slack(self, u),
            bracket.0,
            bracket.1,
            bracket.2,
            bracket.3,
            tol,
            it,
            |s| s <= 0.0,
        );
        self.converged &= ok;
        feasible_end(a, fa, b, fb)
    }

    /// Minimum of the cost over the feasible bracket `[a, b]` around the grid point `mid` for
    /// the last free input: the best of the two ends and of every root of `phi'` where it
    /// changes sign from - to + on `[a, mid]` or `[mid, b]`.
    fn refine_last<M: SpringbackModel + ?Sized>(
        &mut self,
        cx: &Ctx<'_, M>,
        i: usize,
        a: f64,
        mid: f64,
        b: f64,
    ) -> (f64, f64, f64) {
        let mut pts = [(a, 0.0, 0.0, 0.0); 3];
        let mut n = 0;
        for u in [a, mid, b] {
            if n > 0 && u <= pts[n - 1].0 {
                continue;
            }
            self.u[i] = u;
            let e = self.eval(cx);
            pts[n] = (u, e.cost, e.slack, e.dcost);
            n += 1;
        }
        let mut best = (pts[0].0, pts[0].1, pts[0].2);
        for q in &pts[1..n] {
            if better(q.1, q.2, best.1, best.2) {
                best = (q.0, q.1, q.2);
            }
        }
        for w in 0..n.saturating_sub(1) {
            let (mut ua, mut fa, mut da) = (pts[w].0, pts[w].1, pts[w].3);
            let (mut ub, mut fb, mut db) = (pts[w + 1].0, pts[w + 1].1, pts[w + 1].3);
            // The end slopes and values must be consistent with a monotone piece; where they
            // are not, a minimum hides inside: bisect for the point where the slope flips.
            //  (+, +) with phi(b) < phi(a): the cost rises, falls, rises; find phi' < 0.
            //  (-, -) with phi(b) > phi(a): it falls, rises, falls; find phi' > 0.
            //  A zero slope (u = 0 in the elastic dead zone) counts as the rising side.
            let mut probes = 0;
            while ((da >= 0.0 && db > 0.0 && fb < fa) || (da < 0.0 && db <= 0.0 && fb > fa))
                && probes < self.settings.max_iter
                && ub - ua > self.settings.tol_u
            {
                probes += 1;
                let q = 0.5 * (ua + ub);
                self.u[i] = q;
                let e = self.eval(cx);
                if better(e.cost, e.slack, best.1, best.2) {
                    best = (q, e.cost, e.slack);
                }
                let rising = da >= 0.0;
                if (rising && e.dcost < 0.0) || (!rising && e.dcost > 0.0) {
                    // Found the flip: keep the (-, +) half.
                    if rising {
                        (ua, fa, da) = (q, e.cost, e.dcost);
                    } else {
                        (ub, fb, db) = (q, e.cost, e.dcost);
                    }
                    break;
                }
                // Keep the half that still shows the inconsistency.
                let left_shows = if rising { e.cost < fa } else { e.cost > fa };
                if left_shows {
                    (ub, fb, db) = (q, e.cost, e.dcost);
                } else {
                    (ua, fa, da) = (q, e.cost, e.dcost);
                }
            }
            let _ = (fa, fb);
            if !(da < 0.0 && db > 0.0) {
                continue;
            }
            let (tol, it) = (self.settings.tol_u, self.settings.max_iter);
            let (c, fc, d, fd, ok) = zeroin(
                |u| {
                    self.u[i] = u;
                    self.eval(cx).dcost
                },
                ua,
                da,
                ub,
                db,
                tol,
                it,
                |_| true,
            );
            self.converged &= ok;
            let u = if fd.abs() <= fc.abs() { d } else { c };
            self.u[i] = u;
            let e = self.eval(cx);
            if better(e.cost, e.slack, best.1, best.2) {
                best = (u, e.cost, e.slack);
            }
        }
        best
    }

    /// Minimum of the value function over `[a, b]` for an earlier input (derivative-free).
    fn refine_outer<M: SpringbackModel + ?Sized>(
        &mut self,
        cx: &Ctx<'_, M>,
        i: usize,
        a: f64,
        b: f64,
    ) -> (f64, f64, f64) {
        let value = |s: &mut Self, u: f64| {
            s.u[i] = u;
            s.level(cx, i + 1)
        };
        let (ca, sa) = value(self, a);
        let mut best = (a, ca, sa);
        if b > a {
            let (cb, sb) = value(self, b);
            if better(cb, sb, best.1, best.2) {
                best = (b, cb, sb);
            }
            let (tol, it) = (self.settings.tol_u, self.settings.max_iter);
            let (u, _, ok) = fmin(
                |u| {
                    let (c, s) = value(self, u);
                    merit(c, s)
                },
                a,
                b,
                tol,
                it,
            );
            self.converged &= ok;
            let (c, s) = value(self, u);
            if better(c, s, best.1, best.2) {
                best = (u, c, s);
            }
        }
        best
    }
}

#[inline]
fn w_in(w: f64, lo: f64, hi: f64) -> bool {
    w.is_finite() && w >= lo && w <= hi && hi > lo
}

fn check_lengths(problem: &MpcProblem, u: &[f64], out: Option<&[f64]>) -> Result<(), MpcError> {
    let m = problem.control_horizon;
    if m == 0 || u.len() != m {
        return Err(MpcError::Invalid {
            field: "u",
            reason: format!("needs the M = {m} free inputs, got {}", u.len()),
        });
    }
    if let Some(o) = out {
        if o.len() < problem.horizon {
            return Err(MpcError::Invalid {
                field: "out",
                reason: format!(
                    "needs room for P = {} states, got {}",
                    problem.horizon,
                    o.len()
                ),
            });
        }
    }
    Ok(())
}

/// The cost and slack of the free inputs `u` (length `M`) from `x0`: what the solver
/// minimises, exposed for checks and brute-force oracles. `slack <= 0` means the state bounds
/// hold.
pub fn evaluate<M: SpringbackModel + ?Sized>(
    model: &M,
    problem: &MpcProblem,
    x0: f64,
    u: &[f64],
) -> Result<(f64, f64), MpcError> {
    check_lengths(problem, u, None)?;
    let e = rollout(model, problem, x0, u, None);
    Ok((e.cost, e.slack))
}

/// The predicted states `x[k+1..=k+P]` of the free inputs `u` (length `M`) from `x0`, with the
/// tail convention applied, written into `out` (length at least `P`).
pub fn predict_trajectory<M: SpringbackModel + ?Sized>(
    model: &M,
    problem: &MpcProblem,
    x0: f64,
    u: &[f64],
    out: &mut [f64],
) -> Result<(), MpcError> {
    check_lengths(problem, u, Some(out))?;
    let m = problem.control_horizon;
    let mut x = x0;
    for (j, o) in out.iter_mut().enumerate().take(problem.horizon) {
        let uj = if j < m {
            u[j]
        } else {
            match problem.tail {
                Tail::Zero => 0.0,
                Tail::Hold => u[m - 1],
            }
        };
        x = model.predict(x, uj);
        *o = x;
    }
    Ok(())
}
