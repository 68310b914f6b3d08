//! The beam element: a displacement-based Euler-Bernoulli fiber element in its 3-dof basic
//! system, and the 2-D corotational transformation that carries it through large rotations.
//!
//! **Basic system** (no rigid-body modes): `v = (u_bar, th1_bar, th2_bar)`, the chord stretch
//! and the two end rotations relative to the chord, with basic forces `q = (N, M1, M2)`.
//! Along the element, at `xi = x/L0`, the section strains are
//!
//! ```text
//! eps0 = u_bar / L0,     kappa = ((6 xi - 4) th1_bar + (6 xi - 2) th2_bar) / L0,
//! q = sum_g w_g L0 b_g^T (N_g, M_g),    k_b = sum_g w_g L0 b_g^T k_s,g b_g
//! ```
//!
//! with Gauss-Legendre points on `[0, 1]` (a constant curvature is represented exactly, so a
//! pure moment is reproduced element by element).
//!
//! **Corotational transformation** (Crisfield, *Non-linear FE Analysis of Solids and
//! Structures*, vol. 1, ch. 7; Battini's notation): with the current chord length `Ln`,
//! direction `(c, s)` and rigid rotation `alpha`, `u_bar = Ln - L0`, `th_i_bar = th_i - alpha`,
//!
//! ```text
//! f = B^T q,    K = B^T k_b B + N/Ln z z^T + (M1 + M2)/Ln^2 (r z^T + z r^T),
//! r = (-c, -s, 0, c, s, 0),   z = (s, -c, 0, -s, c, 0),
//! B = [ r ; -z/Ln + (0,0,1,0,0,0) ; -z/Ln + (0,0,0,0,0,1) ]
//! ```
//!
//! so the element code never sees the kinematics and the kinematics never see the material.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, SMatrix, SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::fibers::{Fibers, FibersMut};
use crate::section::Section;

/// 6x6 element matrix in global coordinates.
pub type Mat6 = SMatrix<f64, 6, 6>;
/// 6-vector of element end displacements or forces `(u1, v1, th1, u2, v2, th2)`.
pub type Vec6 = SVector<f64, 6>;

/// Which beam element formulation the webbing is meshed with.
///
/// * `force` (default): the flexibility (force-based) element of Spacone, Filippou & Taucer
///   (1996) with element-level iterations (Neuenhofer & Filippou 1997). Its section forces
///   interpolate the basic forces exactly, `N(xi) = q0`, `M(xi) = (xi - 1) q1 + xi q2`, so
///   equilibrium holds everywhere along the element; the section deformations are integrated
///   for compatibility, `v = L0 sum_g w_g b_g^T e_g`, at 5 Gauss-Lobatto points (the ends,
///   where the moment peaks, are sampled). The only discretisation errors are the quadrature of
///   the curvature over the plastic zone and the chord's second-order (P-delta) effect inside
///   an element. Where a section yields through its whole thickness (the plastic hinge of the
///   pivot mode, under the chord's compression), the hinge's rotation concentrates at one
///   integration point and Newton converges less reliably than with the displacement element.
/// * `displacement`: the displacement-based element with a linear curvature field and 3 Gauss
///   points; it resolves a plastic hinge only as fast as the mesh is refined (first order: on
///   the default webbing at 30 deg, 8 elements are 7.5 % off the 4x refined springback).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElementKind {
    /// Force-based (flexibility) element, 5 Gauss-Lobatto points.
    #[default]
    Force,
    /// Displacement-based element, 3 Gauss-Legendre points.
    Displacement,
}

impl std::str::FromStr for ElementKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "force" => Ok(Self::Force),
            "displacement" => Ok(Self::Displacement),
            other => Err(format!(
                "unknown element kind '{other}' (expected 'force' or 'displacement')"
            )),
        }
    }
}

impl ElementKind {
    /// Integration points `xi` on `[0, 1]` and their weights (summing to 1).
    pub fn rule(self) -> (&'static [f64], &'static [f64]) {
        match self {
            ElementKind::Displacement => (&GAUSS_XI, &GAUSS_W),
            ElementKind::Force => (&LOBATTO_XI, &LOBATTO_W),
        }
    }

    /// Number of integration points per element.
    pub fn points(self) -> usize {
        self.rule().0.len()
    }
}

/// Integration points of the displacement-based element (Gauss-Legendre on `[0, 1]`).
pub const GAUSS_POINTS: usize = 3;
const GAUSS_XI: [f64; GAUSS_POINTS] = [
    0.5 - 0.387_298_334_620_741_7, // 0.5 (1 - sqrt(3/5))
    0.5,
    0.5 + 0.387_298_334_620_741_7,
];
const GAUSS_W: [f64; GAUSS_POINTS] = [5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0];

/// Integration points of the force-based element (Gauss-Lobatto on `[0, 1]`).
pub const LOBATTO_POINTS: usize = 5;
const LOBATTO_XI: [f64; LOBATTO_POINTS] = [
    0.0,
    0.5 - 0.327_326_835_353_988_6, // 0.5 (1 - sqrt(3/7))
    0.5,
    0.5 + 0.327_326_835_353_988_6,
    1.0,
];
const LOBATTO_W: [f64; LOBATTO_POINTS] = [
    1.0 / 20.0,
    49.0 / 180.0,
    32.0 / 90.0,
    49.0 / 180.0,
    1.0 / 20.0,
];

/// Result of the basic element: basic forces `q` and basic tangent `k_b`.
#[derive(Debug, Clone, Copy)]
pub struct BasicResponse {
    /// `(N, M1, M2)`.
    pub q: Vector3<f64>,
    /// `d q / d v`.
    pub k: Matrix3<f64>,
}

/// Evaluates the displacement-based basic element of initial length `l0` at basic
/// deformations `v`, with the points and weights `(xi, w)` of [`ElementKind::rule`].
///
/// `sections[g]` is the section at point `g`, `committed` the element's fiber states laid
/// out `[g * fibers + i]`; when `trial` is given the trial states are written into it.
pub fn basic_element(
    sections: &[Section],
    (xi, w): (&[f64], &[f64]),
    l0: f64,
    v: Vector3<f64>,
    committed: Fibers<'_>,
    mut trial: Option<FibersMut<'_>>,
) -> BasicResponse {
    let mut q = Vector3::zeros();
    let mut k = Matrix3::zeros();
    let eps0 = v[0] / l0;
    let mut offset = 0;
    for (g, sec) in sections.iter().enumerate() {
        let wl = w[g] * l0;
        let b1 = (6.0 * xi[g] - 4.0) / l0;
        let b2 = (6.0 * xi[g] - 2.0) / l0;
        let kappa = b1 * v[1] + b2 * v[2];
        let nf = sec.fibers;
        let st = committed.sub(offset..offset + nf);
        let r = match trial.as_mut() {
            Some(t) => sec.evaluate_fibers(st, eps0, kappa, Some(t.sub(offset..offset + nf))),
            None => sec.evaluate_fibers(st, eps0, kappa, None),
        };
        offset += nf;
        // b_g = [[1/L0, 0, 0], [0, b1, b2]]
        let bg = [[1.0 / l0, 0.0, 0.0], [0.0, b1, b2]];
        let s = [r.axial, r.moment];
        for a in 0..3 {
            q[a] += wl * (bg[0][a] * s[0] + bg[1][a] * s[1]);
            for b in 0..3 {
                let mut acc = 0.0;
                for i in 0..2 {
                    for j in 0..2 {
                        acc += bg[i][a] * r.tangent[i][j] * bg[j][b];
                    }
                }
                k[(a, b)] += wl * acc;
            }
        }
    }
    BasicResponse { q, k }
}

/// The state of a force-based element between evaluations: its basic forces and the section
/// deformations `(eps0, kappa)` at its integration points. A small `Copy` value kept as a
/// trial / committed pair beside the fiber states.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceState {
    /// Basic forces `(N, M1, M2)`.
    pub q: [f64; 3],
    /// Section deformations `(eps0, kappa)` per integration point.
    pub e: [[f64; 2]; LOBATTO_POINTS],
    /// Each section's last evaluation from the committed fibers, as the last state
    /// determination left them ([`SectionRef`]): the next call reuses it wherever the section
    /// deformations stay within its reach. Valid only while the committed fibers are the ones
    /// it was computed from: a commit keeps those of sections whose fibers stayed elastic
    /// ([`ForceState::commit`]), a failed determination drops all ([`ForceState::forget`]).
    sections: Option<[SectionRef; LOBATTO_POINTS]>,
    /// The element stiffness `F^-1` from those references' flexibilities, while none has
    /// changed since it was computed.
    stiffness: Option<Matrix3<f64>>,
}

/// Values of a force-based element's state along a path ([`ForceState::path_values`]): its
/// basic forces and its sections' deformations.
pub const FORCE_PATH_VALUES: usize = 3 + 2 * LOBATTO_POINTS;

impl ForceState {
    /// The state's basic forces and section deformations `(q, e_0, ..., e_4)`, flattened: the
    /// values the ramp extrapolates along the path.
    pub fn path_values(&self) -> [f64; FORCE_PATH_VALUES] {
        let mut v = [0.0; FORCE_PATH_VALUES];
        v[..3].copy_from_slice(&self.q);
        for (g, e) in self.e.iter().enumerate() {
            v[3 + 2 * g..5 + 2 * g].copy_from_slice(e);
        }
        v
    }

    /// Sets the basic forces and section deformations from [`ForceState::path_values`]'
    /// layout (the start of the next determination; the remembered sections stay, since
    /// they depend on the committed fibers only).
    pub fn set_path_values(&mut self, v: &[f64; FORCE_PATH_VALUES]) {
        self.q.copy_from_slice(&v[..3]);
        for (g, e) in self.e.iter_mut().enumerate() {
            e.copy_from_slice(&v[3 + 2 * g..5 + 2 * g]);
        }
    }

    /// Drops the remembered section responses: called when a determination fails (every
    /// start is then tried afresh).
    pub fn forget(&mut self) {
        self.sections = None;
        self.stiffness = None;
    }

    /// At a commit: keeps the remembered responses of the sections whose every fiber was
    /// elastic at the converged state (their trial states are their committed ones,
    /// [`force_element_trial`], so the new committed fibers are the ones they were computed
    /// from) and drops the others (with the element stiffness, if any is dropped).
    pub fn commit(&mut self) {
        let Some(refs) = self.sections.as_mut() else {
            return;
        };
        let mut kept = 0;
        for r in refs.iter_mut() {
            if r.elastic {
                kept += 1;
            } else {
                *r = SectionRef::NONE;
            }
        }
        if kept == 0 {
            self.forget();
        } else if kept < LOBATTO_POINTS {
            self.stiffness = None;
        }
    }
}

/// One section's resultants `s = (N, M)` and regularised flexibility `f_s` at the element's
/// section deformations.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SectionEval {
    s: Vector2<f64>,
    fs: Matrix2<f64>,
}

/// One evaluation of a section from the committed fibers: the section deformations `e` it was
/// made at, its resultants `s`, tangent `k_s` and regularised flexibility `f_s`, and its reach
/// `r` (strain): for `e'` with `|e'_0 - e_0| + y_max |e'_1 - e_1| < r` no fiber changes branch
/// ([`crate::section::SectionResponse::margin`]), so the section's response there is
/// `s + k_s (e' - e)` with the same tangent, exactly (to rounding), without an evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SectionRef {
    e: [f64; 2],
    s: Vector2<f64>,
    ks: Matrix2<f64>,
    fs: Matrix2<f64>,
    reach: f64,
    /// Every fiber elastic (and so, within reach, at every point the reference serves).
    elastic: bool,
    /// `f_s` is `k_s^-1` itself, unregularised (see [`FLEXIBILITY_REGULARISATION`]).
    exact: bool,
}

impl SectionRef {
    /// No reference: it reaches nowhere, its own point included.
    const NONE: SectionRef = SectionRef {
        e: [f64::NAN; 2],
        s: Vector2::new(f64::NAN, f64::NAN),
        ks: Matrix2::new(f64::NAN, f64::NAN, f64::NAN, f64::NAN),
        fs: Matrix2::new(f64::NAN, f64::NAN, f64::NAN, f64::NAN),
        reach: f64::NEG_INFINITY,
        elastic: false,
        exact: false,
    };

    /// Whether `e` is within reach: `|e_0 - ref_0| + y_max |e_1 - ref_1| < reach`, or `e` is
    /// the reference's own point.
    #[inline]
    fn reaches(&self, e: [f64; 2], y_max: f64) -> bool {
        let d = [e[0] - self.e[0], e[1] - self.e[1]];
        d == [0.0; 2] || d[0].abs() + y_max * d[1].abs() < self.reach
    }

    /// The response at `e` if it is within reach (or `e` itself).
    #[inline]
    fn at(&self, e: [f64; 2], y_max: f64) -> Option<SectionEval> {
        self.reaches(e, y_max).then(|| SectionEval {
            s: self.s + self.ks * Vector2::new(e[0] - self.e[0], e[1] - self.e[1]),
            fs: self.fs,
        })
    }
}

/// The part of a section's margin kept back for rounding, as a fraction of the yield stress:
/// the trial stresses the margin is computed from carry rounding errors of order
/// `eps E |eps|`, below `1e-9 S` for any strain below `1e6 S / E`.
const MARGIN_ROUNDING: f64 = 1e-9;

/// Iterations of the force-based element's state determination before it gives up.
const FORCE_ITERATIONS: usize = 15;

/// Flexibility regularisation: `f_s = (k_s + delta k_el)^-1` with `delta` this fraction of the
/// elastic section stiffness, so that a section whose every fiber flows (a singular
/// perfectly plastic tangent) still gives an iteration direction. It changes the iteration
/// matrix only, never the section forces, so converged states are exact. A section whose
/// tangent is far from singular, `det k_s >= EXACT_FLEXIBILITY det k_el`, takes `f_s = k_s^-1`
/// itself instead, which makes the element's Newton step exact where it is linear.
const FLEXIBILITY_REGULARISATION: f64 = 1e-9;

/// The least `det k_s / det k_el` at which a section's flexibility is its tangent's exact
/// inverse ([`FLEXIBILITY_REGULARISATION`]). Above it the smaller eigenvalue of `k_s` is at
/// least about 1e-6 of the elastic one, so the regularisation would have changed `f_s` by at
/// most about 1e-3 of itself; two elastic fibers symmetric about the middle of 24 give about
/// `(2/24)^4 = 5e-5`, one elastic fiber or none give 0 (regularised).
const EXACT_FLEXIBILITY: f64 = 1e-6;

/// Tolerance of the element's state determination: the sections' unbalance and the last
/// force correction, as fractions of the reference moment and force.
const FORCE_TOLERANCE: f64 = 1e-10;

/// State determination of the force-based basic element (Neuenhofer & Filippou 1997): for the
/// basic deformations `v`, find `q` and section deformations `e_g` with
///
/// ```text
/// s_g(e_g) = b_g q  (every section in equilibrium with q),   v = L0 sum_g w_g b_g^T e_g,
/// b_g = [[1, 0, 0], [0, xi_g - 1, xi_g]],
/// ```
///
/// by Newton on both: with `f_g = k_s,g^-1`, the unbalance `r_g = b_g q - s_g(e_g)` and the
/// flexibility `F = L0 sum w_g b_g^T f_g b_g`,
/// `dq = F^-1 (v - L0 sum w_g b_g^T (e_g + f_g r_g))`, `e_g += f_g (r_g + b_g dq)`, `q += dq`,
/// until the unbalance and the force correction `dq` are below `FORCE_TOLERANCE` (1e-10) of the
/// reference moment `m_ref` (the webbing's, see `assembly`) and of the axial force
/// `6 m_ref / t` that stresses the outer fibers as much, or until a step was exact: every
/// section's response affine on the step (within its reference's reach, where no fiber
/// changes branch) with `f_g = k_s,g^-1`, so that the equations were linear and one Newton
/// step solved them. The consistent tangent is `k_b = F^-1` at the converged
/// state. Every fiber is evaluated from its committed state (backward Euler over the whole
/// increment), so the answer does not depend on the starting point: Newton starts from
/// `state` (the last trial), and if that fails, from `committed` in 2, 4, ... 32 sub-steps
/// of `v`. `state` receives the converged state; the fibers' trial states are not written
/// (the iterations evaluate the sections' resultants only): [`force_element_trial`] writes
/// them for the state an increment converges to. `sections` and `rule` are the element's
/// [`LOBATTO_POINTS`] points ([`ElementKind::Force`]'s rule). `None` if no start converges,
/// or for any other number of points.
#[allow(clippy::too_many_arguments)]
pub fn force_element(
    sections: &[Section],
    rule: (&[f64], &[f64]),
    l0: f64,
    v: Vector3<f64>,
    committed: Fibers<'_>,
    state: &mut ForceState,
    committed_state: &ForceState,
    m_ref: f64,
    shear: f64,
) -> Option<BasicResponse> {
    // A failed attempt leaves `q` and `e` as they were.
    if let Some((r, _)) = force_iterations(sections, rule, l0, v, committed, state, m_ref, shear) {
        return Some(r);
    }
    state.forget();
    let (xi, w) = rule;
    let mut v_c = Vector3::zeros();
    for g in 0..sections.len() {
        let bg = force_interpolation(xi[g]);
        v_c += bg.transpose()
            * Vector2::new(committed_state.e[g][0], committed_state.e[g][1])
            * (w[g] * l0);
    }
    let gamma = shear * (committed_state.q[1] + committed_state.q[2]);
    v_c[1] += gamma;
    v_c[2] += gamma;
    for n in [2usize, 4, 8, 16, 32] {
        let mut s = *committed_state;
        let mut last = None;
        for j in 1..=n {
            let vj = v_c + (v - v_c) * (j as f64 / n as f64);
            last = force_iterations(sections, rule, l0, vj, committed, &mut s, m_ref, shear)
                .map(|(r, _)| r);
            if last.is_none() {
                break;
            }
        }
        if last.is_some() {
            *state = s;
            return last;
        }
    }
    None
}

/// The force interpolation of the force-based element at `xi`: the section forces
/// `(N, M) = b(xi) q` with `b = [[1, 0, 0], [0, xi - 1, xi]]`.
fn force_interpolation(xi: f64) -> Matrix2x3<f64> {
    Matrix2x3::new(1.0, 0.0, 0.0, 0.0, xi - 1.0, xi)
}

/// The fibers' trial states of a force-based element at the converged `state` of
/// [`force_element`]: each section evaluated from its committed fibers at the section
/// deformations `state.e` (the evaluation the state determination converged on, so the same
/// trial states), written into `trial`; a section whose converged response came from a
/// reference with every fiber elastic keeps its committed states (copied). Returns each
/// section's plastic dissipation over the step ([`SectionResponse::dissipation`], 0 where
/// the states were copied).
///
/// [`SectionResponse::dissipation`]: crate::section::SectionResponse::dissipation
pub fn force_element_trial(
    sections: &[Section],
    committed: Fibers<'_>,
    trial: &mut FibersMut<'_>,
    state: &ForceState,
) -> [f64; LOBATTO_POINTS] {
    let mut dissipation = [0.0; LOBATTO_POINTS];
    let mut offset = 0;
    for (g, sec) in sections.iter().enumerate() {
        let nf = sec.fibers;
        if state.sections.is_some_and(|r| r[g].elastic) {
            trial
                .sub(offset..offset + nf)
                .copy_from(committed.sub(offset..offset + nf));
            offset += nf;
            continue;
        }
        dissipation[g] = sec
            .evaluate_fibers(
                committed.sub(offset..offset + nf),
                state.e[g][0],
                state.e[g][1],
                Some(trial.sub(offset..offset + nf)),
            )
            .dissipation;
        offset += nf;
    }
    dissipation
}

/// The Newton iterations of [`force_element`] from `state`, and how many it took. `shear` is
/// the element's shear flexibility `1 / (kappa G A L0)` (0: Euler-Bernoulli): the basic
/// deformations gain `gamma (0, 1, 1)`, `gamma = shear (q1 + q2)`, and the flexibility
/// `shear [[0, 0, 0], [0, 1, 1], [0, 1, 1]]`.
#[allow(clippy::too_many_arguments)]
fn force_iterations(
    sections: &[Section],
    (xi, w): (&[f64], &[f64]),
    l0: f64,
    v: Vector3<f64>,
    committed: Fibers<'_>,
    state: &mut ForceState,
    m_ref: f64,
    shear: f64,
) -> Option<(BasicResponse, usize)> {
    // The element's five points as fixed arrays: every loop below has a constant trip count.
    let sections: &[Section; LOBATTO_POINTS] = sections.try_into().ok()?;
    let xi: &[f64; LOBATTO_POINTS] = xi.try_into().ok()?;
    let w: &[f64; LOBATTO_POINTS] = w.try_into().ok()?;
    let np = LOBATTO_POINTS;
    // The moment scale and the axial force that gives the same outer-fiber stress.
    let inv_m = 1.0 / m_ref;
    let inv_n = sections[0].thickness / (6.0 * m_ref);
    let ForceState {
        q: state_q,
        e: state_e,
        sections: refs,
        stiffness,
    } = state;
    let mut q = Vector3::from_column_slice(state_q);
    let mut e = *state_e;
    let mut de = [[0.0f64; 2]; LOBATTO_POINTS];
    let mut evals = [SectionEval {
        s: Vector2::zeros(),
        fs: Matrix2::zeros(),
    }; LOBATTO_POINTS];
    // `refs` holds each section's last evaluation (this call's or the last determination's),
    // reused within its reach: the same committed fibers, the same branch of every fiber.
    // Every evaluation is kept, converged or not (it is one of the committed fibers'
    // responses). The outer fibers' heights, once per call:
    let y_max = sections.map(|sec| sec.outer_fiber_height());
    for iteration in 1..=FORCE_ITERATIONS {
        let mut v_e = Vector3::zeros();
        let mut unbalance: f64 = 0.0;
        let mut offset = 0;
        // Without references at the start of an iteration, all of its sections are evaluated.
        let remembered = refs.is_some();
        for g in 0..np {
            let sec = &sections[g];
            let nf = sec.fibers;
            let reused = refs
                .as_ref()
                .filter(|_| remembered)
                .and_then(|r| r[g].at(e[g], y_max[g]));
            let ev = match reused {
                Some(ev) => ev,
                None => {
                    let r = sec.evaluate_fibers(
                        committed.sub(offset..offset + nf),
                        e[g][0],
                        e[g][1],
                        None,
                    );
                    let ks = Matrix2::new(
                        r.tangent[0][0],
                        r.tangent[0][1],
                        r.tangent[1][0],
                        r.tangent[1][1],
                    );
                    let k_el = sec.elastic_tangent();
                    let exact = ks[(0, 0)] * ks[(1, 1)] - ks[(0, 1)] * ks[(1, 0)]
                        >= EXACT_FLEXIBILITY * (k_el[(0, 0)] * k_el[(1, 1)]);
                    let fs = if exact {
                        symmetric_inverse_2(&ks)?
                    } else {
                        symmetric_inverse_2(&(ks + k_el * FLEXIBILITY_REGULARISATION))?
                    };
                    let new = SectionRef {
                        e: e[g],
                        s: Vector2::new(r.axial, r.moment),
                        ks,
                        fs,
                        exact,
                        reach: ((r.margin - MARGIN_ROUNDING * sec.material.yield_stress)
                            / sec.material.youngs_modulus)
                            .max(0.0),
                        elastic: r.all_elastic,
                    };
                    match refs.as_mut() {
                        Some(all) => all[g] = new,
                        // The first evaluation of this call (none remembered): every
                        // section is evaluated in this iteration.
                        None => *refs = Some([new; LOBATTO_POINTS]),
                    }
                    *stiffness = None;
                    SectionEval {
                        s: new.s,
                        fs: new.fs,
                    }
                }
            };
            offset += nf;
            evals[g] = ev;
            // b_g q and b_g^T (e + f_s r) written out, with b_g = [[1, 0, 0], [0, a, b]]
            // (a = xi - 1, b = xi).
            let (a, b) = (xi[g] - 1.0, xi[g]);
            let res = Vector2::new(q[0] - ev.s[0], (a * q[1] + b * q[2]) - ev.s[1]);
            unbalance = unbalance
                .max((res[0] * inv_n).abs())
                .max((res[1] * inv_m).abs());
            let d = ev.fs * res;
            de[g] = [d[0], d[1]];
            let wl = w[g] * l0;
            let (v0, v1) = (e[g][0] + d[0], e[g][1] + d[1]);
            v_e[0] += v0 * wl;
            v_e[1] += (a * v1) * wl;
            v_e[2] += (b * v1) * wl;
        }
        if !unbalance.is_finite() {
            return None;
        }
        if shear != 0.0 {
            let gamma = shear * (q[1] + q[2]);
            v_e[1] += gamma;
            v_e[2] += gamma;
        }
        // The flexibility F = L0 sum_g w_g b_g^T f_s,g b_g changes only with a reference; its
        // upper triangle `f_el = (F00, F01, F02, F11, F12, F22)` (the f_s are symmetric).
        let k = match *stiffness {
            Some(k) => k,
            None => {
                let mut f_el = [0.0f64; 6];
                for g in 0..np {
                    let (a, b) = (xi[g] - 1.0, xi[g]);
                    let (fs, wl) = (evals[g].fs, w[g] * l0);
                    let (f00, f01, f11) = (fs[(0, 0)] * wl, fs[(0, 1)] * wl, fs[(1, 1)] * wl);
                    f_el[0] += f00;
                    f_el[1] += f01 * a;
                    f_el[2] += f01 * b;
                    f_el[3] += f11 * (a * a);
                    f_el[4] += f11 * (a * b);
                    f_el[5] += f11 * (b * b);
                }
                f_el[3] += shear;
                f_el[4] += shear;
                f_el[5] += shear;
                let k = symmetric_inverse_3(&f_el)?;
                *stiffness = Some(k);
                k
            }
        };
        let dq = k * (v - v_e);
        let small = (dq[0] * inv_n)
            .abs()
            .max((dq[1] * inv_m).abs())
            .max((dq[2] * inv_m).abs());
        if unbalance <= FORCE_TOLERANCE && small <= FORCE_TOLERANCE {
            *state_q = [q[0], q[1], q[2]];
            *state_e = e;
            return Some((BasicResponse { q, k }, iteration));
        }
        for g in 0..np {
            let step = evals[g].fs * (force_interpolation(xi[g]) * dq);
            e[g][0] += de[g][0] + step[0];
            e[g][1] += de[g][1] + step[1];
        }
        q += dq;
        // Every section's response this iteration was its reference's affine extension, with
        // `f_s = k_s^-1`: the element's equations are linear between here and the new point,
        // so if every section's new deformations are still within its reference's reach (the
        // same branch of every fiber), this Newton step was exact and the new state solves
        // them (to rounding), with the tangent `k` of the same references.
        let linear = refs
            .as_ref()
            .is_some_and(|r| (0..np).all(|g| r[g].exact && r[g].reaches(e[g], y_max[g])));
        if linear {
            *state_q = [q[0], q[1], q[2]];
            *state_e = e;
            return Some((BasicResponse { q, k }, iteration));
        }
    }
    None
}

/// The inverse of the symmetric `[[a, b], [b, d]]` (`m`'s upper triangle) by its adjugate
/// over one determinant; `None` if that is zero or not finite.
#[inline]
fn symmetric_inverse_2(m: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let (a, b, d) = (m[(0, 0)], m[(0, 1)], m[(1, 1)]);
    let det = a * d - b * b;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let r = 1.0 / det;
    let off = -b * r;
    Some(Matrix2::new(d * r, off, off, a * r))
}

/// The inverse of the symmetric 3x3 matrix with upper triangle `(F00, F01, F02, F11, F12,
/// F22)` by its cofactors over one determinant; `None` if that is zero or not finite.
#[inline]
fn symmetric_inverse_3(f: &[f64; 6]) -> Option<Matrix3<f64>> {
    let [f00, f01, f02, f11, f12, f22] = *f;
    let c00 = f11 * f22 - f12 * f12;
    let c01 = f02 * f12 - f01 * f22;
    let c02 = f01 * f12 - f02 * f11;
    let det = f00 * c00 + f01 * c01 + f02 * c02;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let r = 1.0 / det;
    let c11 = (f00 * f22 - f02 * f02) * r;
    let c12 = (f01 * f02 - f00 * f12) * r;
    let c22 = (f00 * f11 - f01 * f01) * r;
    let (c00, c01, c02) = (c00 * r, c01 * r, c02 * r);
    Some(Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, c22))
}

/// Corotational kinematics of one element: basic deformations and the transformation.
#[derive(Debug, Clone, Copy)]
pub struct Corotational {
    /// Basic deformations `(u_bar, th1_bar, th2_bar)`.
    pub v: Vector3<f64>,
    /// Current chord length `Ln`.
    pub ln: f64,
    r: Vec6,
    z: Vec6,
}

impl Corotational {
    /// Kinematics of an element with initial end coordinates `x1, x2` and global end
    /// displacements `d = (u1, v1, th1, u2, v2, th2)`.
    pub fn new(x1: [f64; 2], x2: [f64; 2], d: &Vec6) -> Self {
        let dx0 = x2[0] - x1[0];
        let dy0 = x2[1] - x1[1];
        let (du, dv) = (d[3] - d[0], d[4] - d[1]);
        let (dx, dy) = (dx0 + du, dy0 + dv);
        // Millimetre lengths: the squares neither overflow nor underflow.
        let l0 = (dx0 * dx0 + dy0 * dy0).sqrt();
        let ln = (dx * dx + dy * dy).sqrt();
        let inv = 1.0 / ln;
        let (c, s) = (dx * inv, dy * inv);
        // Rigid rotation of the chord, alpha = beta - beta0, in (-pi, pi]: the angle from the
        // initial chord to the current one.
        let alpha = (dx0 * dy - dy0 * dx).atan2(dx0 * dx + dy0 * dy);
        // u_bar = Ln - L0 = (Ln^2 - L0^2) / (Ln + L0), the difference of squares from the
        // relative displacement without cancellation.
        let u_bar = (du * (dx + dx0) + dv * (dy + dy0)) / (ln + l0);
        let v = Vector3::new(u_bar, d[2] - alpha, d[5] - alpha);
        let r = Vec6::from_column_slice(&[-c, -s, 0.0, c, s, 0.0]);
        let z = Vec6::from_column_slice(&[s, -c, 0.0, -s, c, 0.0]);
        Self { v, ln, r, z }
    }

    /// Row `i` of `B = d v / d d`.
    fn b_row(&self, i: usize) -> Vec6 {
        match i {
            0 => self.r,
            _ => {
                let mut row = -self.z / self.ln;
                row[if i == 1 { 2 } else { 5 }] += 1.0;
                row
            }
        }
    }

    /// Global internal force `f = B^T q`.
    pub fn force(&self, q: &Vector3<f64>) -> Vec6 {
        let mut f = Vec6::zeros();
        for i in 0..3 {
            f += self.b_row(i) * q[i];
        }
        f
    }

    /// Entrywise `|B|^T |q|`: the size of the terms whose sum is `f = B^T q`, a bound on what
    /// rounding can leave in a residual assembled from them.
    pub fn force_magnitude(&self, q: &Vector3<f64>) -> Vec6 {
        let mut f = Vec6::zeros();
        for i in 0..3 {
            f += self.b_row(i).abs() * q[i].abs();
        }
        f
    }

    /// Global tangent `K = B^T k_b B + N/Ln z z^T + (M1+M2)/Ln^2 (r z^T + z r^T)`, with
    /// `B^T (k_b B)` as two small dense products.
    pub fn tangent(&self, q: &Vector3<f64>, kb: &Matrix3<f64>) -> Mat6 {
        let b = SMatrix::<f64, 3, 6>::from_rows(&[
            self.b_row(0).transpose(),
            self.b_row(1).transpose(),
            self.b_row(2).transpose(),
        ]);
        let mut k = b.transpose() * (kb * b);
        let g_axial = q[0] / self.ln;
        let g_moment = (q[1] + q[2]) / (self.ln * self.ln);
        let (r, z) = (&self.r, &self.z);
        for j in 0..6 {
            for i in 0..6 {
                k[(i, j)] += (z[i] * z[j]) * g_axial + (r[i] * z[j] + r[j] * z[i]) * g_moment;
            }
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fibers::FiberStates;
    use crate::material::{Material, SectionKind};

    fn sections() -> [Section; GAUSS_POINTS] {
        [Section {
            material: Material::AL6061,
            kind: SectionKind::Uniaxial,
            width: 2.5e-3,
            thickness: 1e-3,
            fibers: 12,
        }; GAUSS_POINTS]
    }

    fn element_force(d: &Vec6, st: &FiberStates) -> (Vec6, Mat6) {
        let x1 = [0.0, 0.0];
        let x2 = [0.6e-3, 0.0];
        let cr = Corotational::new(x1, x2, d);
        let b = basic_element(
            &sections(),
            ElementKind::Displacement.rule(),
            0.6e-3,
            cr.v,
            st.all(),
            None,
        );
        (cr.force(&b.q), cr.tangent(&b.q, &b.k))
    }

    #[test]
    fn rigid_body_motion_is_stress_free() {
        let st = FiberStates::new(36);
        let th: f64 = 1.1;
        let l = 0.6e-3;
        // Rigid rotation by th about node 1 plus a translation.
        let d = Vec6::from_column_slice(&[
            1e-4,
            -2e-4,
            th,
            1e-4 + l * (th.cos() - 1.0),
            -2e-4 + l * th.sin(),
            th,
        ]);
        let (f, _) = element_force(&d, &st);
        assert!(f.norm() < 1e-9, "{f}");
    }

    #[test]
    fn corotational_tangent_matches_finite_differences() {
        // A committed plastic state and a large-rotation, plastically loaded configuration.
        let zero = FiberStates::new(36);
        let mut st = zero.clone();
        let secs = sections();
        let cr0 = Corotational::new(
            [0.0, 0.0],
            [0.6e-3, 0.0],
            &Vec6::from_column_slice(&[0.0, 0.0, -0.02, 0.0, 0.0, 0.02]),
        );
        basic_element(
            &secs,
            ElementKind::Displacement.rule(),
            0.6e-3,
            cr0.v,
            zero.all(),
            Some(st.all_mut()),
        );
        let d = Vec6::from_column_slice(&[1e-5, 2e-5, 0.31, -4e-5, 2.1e-4, 0.36]);
        let (_, k) = element_force(&d, &st);
        // Scale rows and columns to moment units (translations times the element length) so
        // that force and moment entries are compared on one scale.
        let unit = |a: usize| if a == 2 || a == 5 { 1.0 } else { 0.6e-3 };
        let scaled = |m: &Mat6, i: usize, j: usize| m[(i, j)] * unit(i) * unit(j);
        let mut scale = 0.0f64;
        for i in 0..6 {
            for j in 0..6 {
                scale = scale.max(scaled(&k, i, j).abs());
            }
        }
        for j in 0..6 {
            let h = 1e-6 * unit(j);
            let f = |t: f64| {
                let mut dd = d;
                dd[j] += t;
                element_force(&dd, &st).0
            };
            let fd = (-f(2.0 * h) + f(h) * 8.0 - f(-h) * 8.0 + f(-2.0 * h)) / (12.0 * h);
            for i in 0..6 {
                let err = (k[(i, j)] - fd[i]).abs() * unit(i) * unit(j);
                assert!(
                    err < 1e-6 * scale,
                    "K[{i},{j}] = {} vs fd {}",
                    k[(i, j)],
                    fd[i]
                );
            }
        }
    }

    fn force_sections() -> [Section; LOBATTO_POINTS] {
        [Section {
            material: Material::AL6061,
            kind: SectionKind::Uniaxial,
            width: 2.5e-3,
            thickness: 1e-3,
            fibers: 24,
        }; LOBATTO_POINTS]
    }

    fn force_q(v: Vector3<f64>, committed: &FiberStates, start: &ForceState) -> BasicResponse {
        let mut state = *start;
        force_element(
            &force_sections(),
            ElementKind::Force.rule(),
            0.75e-3,
            v,
            committed.all(),
            &mut state,
            start,
            0.115,
            0.0,
        )
        .expect("element state determination converges")
    }

    #[test]
    fn force_element_elastic_flexibility_is_exact() {
        // Elastic sections: F = L/(EA) on the axial dof, L/(EI) [[1/3, -1/6], [-1/6, 1/3]] in
        // bending (Lobatto's 5 points integrate the quadratic exactly).
        let zero = FiberStates::new(LOBATTO_POINTS * 24);
        let l = 0.75e-3;
        let sec = force_sections()[0];
        let ea = sec.elastic_tangent()[(0, 0)];
        let ei = sec.elastic_bending_stiffness();
        let v = Vector3::new(1e-8, -1e-5, 2e-5);
        let r = force_q(v, &zero, &ForceState::default());
        let k_exact = Matrix3::new(
            ea / l,
            0.0,
            0.0,
            0.0,
            4.0 * ei / l,
            2.0 * ei / l,
            0.0,
            2.0 * ei / l,
            4.0 * ei / l,
        );
        for i in 0..3 {
            for j in 0..3 {
                let scale = k_exact[(i, i)].max(k_exact[(j, j)]);
                assert!(
                    (r.k[(i, j)] - k_exact[(i, j)]).abs() < 1e-8 * scale,
                    "k[{i},{j}] = {} vs {}",
                    r.k[(i, j)],
                    k_exact[(i, j)]
                );
            }
        }
        let q = k_exact * v;
        assert!((r.q - q).norm() < 1e-8 * q.norm());
    }

    /// A committed plastic state: the element bent well past yield from virgin fibers, its
    /// converged state and fibers kept.
    fn plastic_element() -> (FiberStates, ForceState) {
        let zero = FiberStates::new(LOBATTO_POINTS * 24);
        let mut committed = zero.clone();
        let mut st = ForceState::default();
        force_element(
            &force_sections(),
            ElementKind::Force.rule(),
            0.75e-3,
            Vector3::new(-2e-6, -0.02, 0.03),
            zero.all(),
            &mut st,
            &ForceState::default(),
            0.115,
            0.0,
        )
        .unwrap();
        force_element_trial(&force_sections(), zero.all(), &mut committed.all_mut(), &st);
        assert_ne!(committed, zero, "the element yields");
        (committed, st)
    }

    #[test]
    fn force_element_tangent_matches_finite_differences() {
        let (committed, st) = plastic_element();
        for v in [
            Vector3::new(-3e-6, -0.025, 0.035),
            Vector3::new(-1e-6, -0.015, 0.02),
            Vector3::new(1e-6, -0.021, 0.029),
        ] {
            let r = force_q(v, &committed, &st);
            let h = [1e-11, 1e-7, 1e-7];
            for j in 0..3 {
                let q = |dv: f64| {
                    let mut vv = v;
                    vv[j] += dv;
                    force_q(vv, &committed, &st).q
                };
                let fd = (q(h[j]) - q(-h[j])) / (2.0 * h[j]);
                for i in 0..3 {
                    let scale =
                        r.k[(i, i)].abs().max(r.k[(j, j)].abs()).sqrt() * r.k[(j, j)].abs().sqrt();
                    assert!(
                        (r.k[(i, j)] - fd[i]).abs() < 1e-5 * scale,
                        "k[{i},{j}] = {} vs fd {}",
                        r.k[(i, j)],
                        fd[i]
                    );
                }
            }
        }
    }

    #[test]
    fn remembered_sections_give_the_evaluated_answer() {
        // A converged determination remembers its sections' evaluations. From that state, the
        // same `v` gives bit for bit what fresh evaluations give; another `v` reuses every
        // section whose deformations stay within its reach (affinely, the same branch of every
        // fiber) and gives the fresh answer to rounding: q, tangent, element state and the
        // fibers' trial states.
        let zero = FiberStates::new(LOBATTO_POINTS * 24);
        let secs = force_sections();
        let run = |v: Vector3<f64>, state: &mut ForceState, trial: &mut FiberStates| {
            let r = force_element(
                &secs,
                ElementKind::Force.rule(),
                0.75e-3,
                v,
                zero.all(),
                state,
                &ForceState::default(),
                0.115,
                0.0,
            )
            .expect("converges");
            force_element_trial(&secs, zero.all(), &mut trial.all_mut(), state);
            r
        };
        let v0 = Vector3::new(-2e-6, -0.02, 0.03);
        let mut state = ForceState::default();
        let mut trial = zero.clone();
        run(v0, &mut state, &mut trial);
        let refs = state.sections.expect("remembered");
        let close = |a: &[f64], b: &[f64], scale: f64| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-12 * scale.max(x.abs()))
        };
        let mut reused_somewhere = false;
        for (k, v) in [
            v0,
            v0 * (1.0 + 1e-6),
            Vector3::new(-2.5e-6, -0.022, 0.033),
            Vector3::new(0.0, -0.01, 0.01),
        ]
        .into_iter()
        .enumerate()
        {
            let (mut a, mut ta) = (state, trial.clone());
            let (mut b, mut tb) = (state, trial.clone());
            b.forget();
            let (ra, rb) = (run(v, &mut a, &mut ta), run(v, &mut b, &mut tb));
            if k == 0 {
                assert_eq!(ra.q, rb.q);
                assert_eq!(ra.k, rb.k);
                assert_eq!((a.q, a.e), (b.q, b.e));
                assert_eq!(ta, tb);
                continue;
            }
            // Sections still referenced at the old evaluation were not evaluated again.
            let kept = a.sections.expect("remembered");
            reused_somewhere |= kept.iter().zip(&refs).any(|(n, o)| n.e == o.e);
            let q_scale = rb.q.amax();
            assert!(close(ra.q.as_slice(), rb.q.as_slice(), q_scale), "{k}: q");
            assert!(
                close(ra.k.as_slice(), rb.k.as_slice(), rb.k.amax()),
                "{k}: k"
            );
            let flat = |s: &ForceState| s.e.concat();
            let e_scale = flat(&b).iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(close(&flat(&a), &flat(&b), e_scale), "{k}: e");
            let (fa, fb) = (ta.all(), tb.all());
            assert!(close(fa.eps_p_x, fb.eps_p_x, 1e-3), "{k}: plastic strains");
            assert!(close(fa.eps_bar, fb.eps_bar, 1e-3), "{k}: plastic strains");
        }
        assert!(reused_somewhere, "no section was reused");
    }

    #[test]
    fn a_step_on_which_every_section_stays_affine_solves_the_element() {
        // From a converged plastic state, a change of v small enough that no fiber changes
        // branch: the first iteration's step is exact and ends the determination. Its answer
        // satisfies the element's equations (each section, evaluated afresh, in equilibrium
        // with b q; the deformations compatible with v) to rounding, and is the answer that
        // iterations from the committed state reach.
        let (committed, start) = plastic_element();
        let secs = force_sections();
        let (rule, l0, m_ref) = (ElementKind::Force.rule(), 0.75e-3, 0.115);
        let determine = |v: Vector3<f64>, state: &mut ForceState| {
            force_iterations(&secs, rule, l0, v, committed.all(), state, m_ref, 0.0)
                .expect("converges")
        };
        let v1 = Vector3::new(-2.2e-6, -0.021, 0.031);
        let mut state = start;
        state.forget();
        determine(v1, &mut state);
        let solves = |v: Vector3<f64>, st: &ForceState, q: Vector3<f64>| {
            let (xi, w) = rule;
            let mut v_e = Vector3::zeros();
            for (g, sec) in secs.iter().enumerate() {
                let e = st.e[g];
                let r = sec.evaluate_fibers(
                    committed.all().sub(g * 24..(g + 1) * 24),
                    e[0],
                    e[1],
                    None,
                );
                let bq = force_interpolation(xi[g]) * q;
                assert!((r.axial - bq[0]).abs() <= 1e-9 * 6.0 * m_ref / secs[g].thickness);
                assert!((r.moment - bq[1]).abs() <= 1e-9 * m_ref, "{g}");
                v_e +=
                    force_interpolation(xi[g]).transpose() * Vector2::new(e[0], e[1]) * (w[g] * l0);
            }
            assert!((v_e - v).amax() <= 1e-12 * v.amax(), "{v_e} against {v}");
        };
        for dv in [
            Vector3::new(1e-12, 1e-9, -1e-9),
            Vector3::new(-1e-11, -2e-8, 1e-8),
        ] {
            let v2 = v1 + dv;
            let mut near = state;
            let (r, iterations) = determine(v2, &mut near);
            assert_eq!(iterations, 1, "{dv}");
            solves(v2, &near, r.q);
            let mut far = start;
            far.forget();
            let (rf, iterations_far) = determine(v2, &mut far);
            assert!(iterations_far > 1);
            assert!(
                (r.q - rf.q).amax() <= 1e-10 * m_ref,
                "{} against {}",
                r.q,
                rf.q
            );
        }
    }

    #[test]
    fn a_commit_keeps_the_references_of_elastic_sections_only() {
        // An element bent in double curvature, its middle section elastic and the others
        // flowing, converged and committed: the elastic
        // sections' references stay (their fibers did not change), the others go. From the
        // kept references and the new committed fibers, a nearby v gives the answer of a
        // determination with none remembered, to rounding, and reuses a kept reference.
        let zero = FiberStates::new(LOBATTO_POINTS * 24);
        let secs = force_sections();
        let (rule, l0, m_ref) = (ElementKind::Force.rule(), 0.75e-3, 0.115);
        let v0 = Vector3::new(-1e-7, 0.004, 0.004);
        let mut state = ForceState::default();
        force_element(
            &secs,
            rule,
            l0,
            v0,
            zero.all(),
            &mut state,
            &ForceState::default(),
            m_ref,
            0.0,
        )
        .expect("converges");
        let mut committed = zero.clone();
        force_element_trial(&secs, zero.all(), &mut committed.all_mut(), &state);
        let before = state.sections.expect("remembered");
        let mut kept = state;
        kept.commit();
        let after = kept.sections.expect("some section stays elastic");
        let elastic: Vec<bool> = before.iter().map(|r| r.elastic).collect();
        assert!(
            elastic.contains(&true) && elastic.contains(&false),
            "{elastic:?}"
        );
        for g in 0..LOBATTO_POINTS {
            if elastic[g] {
                assert_eq!(after[g], before[g], "{g}");
            } else {
                assert!(
                    !after[g].reaches(after[g].e, 1.0) && !after[g].elastic,
                    "{g}"
                );
            }
        }
        assert_eq!(kept.stiffness, None);
        let v1 = v0 * (1.0 + 1e-4);
        let (mut a, mut b) = (kept, kept);
        b.forget();
        let ra = force_element(
            &secs,
            rule,
            l0,
            v1,
            committed.all(),
            &mut a,
            &kept,
            m_ref,
            0.0,
        )
        .unwrap();
        let rb = force_element(
            &secs,
            rule,
            l0,
            v1,
            committed.all(),
            &mut b,
            &kept,
            m_ref,
            0.0,
        )
        .unwrap();
        assert!(
            (ra.q - rb.q).amax() <= 1e-12 * rb.q.amax(),
            "{} against {}",
            ra.q,
            rb.q
        );
        assert!((ra.k - rb.k).amax() <= 1e-9 * rb.k.amax());
        let reused = a.sections.expect("remembered");
        assert!((0..LOBATTO_POINTS).any(|g| elastic[g] && reused[g].e == before[g].e));
    }

    #[test]
    fn path_values_carry_the_forces_and_deformations_and_nothing_else() {
        // The ramp extrapolates these values and starts the next determination there: they
        // must round-trip q and e exactly and leave the remembered sections alone.
        let (_, st) = plastic_element();
        let v = st.path_values();
        assert_eq!(&v[..3], &st.q);
        let mut other = ForceState::default();
        other.set_path_values(&v);
        assert_eq!((other.q, other.e), (st.q, st.e));
        let mut kept = st;
        kept.set_path_values(&[0.0; FORCE_PATH_VALUES]);
        assert_eq!(kept.sections, st.sections);
        assert_eq!((kept.q, kept.e), ([0.0; 3], [[0.0; 2]; LOBATTO_POINTS]));
    }

    #[test]
    fn the_trial_states_are_the_sections_own_at_the_converged_state() {
        // force_element_trial copies the committed states of sections whose reference is all
        // elastic and evaluates the others: either way the states a fresh evaluation of each
        // section at the converged deformations writes, bit for bit.
        let zero = FiberStates::new(LOBATTO_POINTS * 24);
        let secs = force_sections();
        let (committed, _) = plastic_element();
        let mut copied = 0;
        // Further loading, and unloading (every fiber elastic).
        for v in [
            Vector3::new(-2e-6, -0.0201, 0.0301),
            Vector3::new(-1e-6, -0.021, 0.032),
            Vector3::new(-2e-6, -0.0195, 0.0295),
        ] {
            let mut state = ForceState::default();
            force_element(
                &secs,
                ElementKind::Force.rule(),
                0.75e-3,
                v,
                committed.all(),
                &mut state,
                &ForceState::default(),
                0.115,
                0.0,
            )
            .unwrap();
            let mut got = zero.clone();
            force_element_trial(&secs, committed.all(), &mut got.all_mut(), &state);
            let mut want = zero.clone();
            for (g, sec) in secs.iter().enumerate() {
                let r = g * 24..(g + 1) * 24;
                sec.evaluate_fibers(
                    committed.view(r.clone()),
                    state.e[g][0],
                    state.e[g][1],
                    Some(want.view_mut(r)),
                );
            }
            assert_eq!(got, want);
            copied += state.sections.unwrap().iter().filter(|r| r.elastic).count();
        }
        assert!(copied > 0, "no section was copied");
    }

    #[test]
    fn force_element_answer_does_not_depend_on_its_start() {
        // The fibers are evaluated from their committed states, so any start that converges
        // gives the same element state.
        let zero = FiberStates::new(LOBATTO_POINTS * 24);
        let v = Vector3::new(-2e-6, -0.02, 0.03);
        let a = force_q(v, &zero, &ForceState::default());
        let near = ForceState {
            q: [a.q[0] * 0.9, a.q[1] * 1.1, a.q[2] * 0.95],
            ..ForceState::default()
        };
        let b = force_q(v, &zero, &near);
        assert!((a.q - b.q).norm() < 1e-9 * a.q.norm(), "{} vs {}", a.q, b.q);
    }
}
