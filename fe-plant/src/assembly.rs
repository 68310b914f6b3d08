//! Assembly of the webbing mesh and the global Newton-Raphson solver.
//!
//! Unknowns are `(u, v, theta)` per node, node 0 at the held eyelet (`s = 0`, clamped) and node
//! `n` at the bent one (`s = L`). A solve finds the free displacements with
//! `f_int(d) = f_ext` for given prescribed values and nodal loads, by Newton-Raphson on the
//! free partition, `K_ff delta = -(f_int - f_ext)_f`. The mesh is a chain, so the tangent is
//! block tridiagonal in 3x3 node blocks and is factorised by block Gaussian elimination in
//! `O(n)` with fixed-size blocks (no dense global matrix). Clamped and prescribed dofs are
//! eliminated by replacing their rows and columns with the identity. Fiber states are committed only when the
//! increment has converged; a failed attempt leaves the committed state untouched.
//!
//! The residual is measured in units of a reference moment `M_ref = min(M_y, EI / L)` (the
//! first-yield moment, or that of a 1 rad elastic bend) and `M_ref / L` for forces, so the
//! tolerance is dimensionless and bounds the error of the moment anywhere along the webbing
//! (a nodal force `F` changes the moments by up to `F L`).

use nalgebra::{Matrix3, Vector3};

use crate::config::PlantConfig;
use crate::element::{
    basic_element, force_element, force_element_trial, Corotational, ElementKind, ForceState, Vec6,
    FORCE_PATH_VALUES,
};
use crate::fibers::FiberStates;
use crate::section::Section;

/// Degrees of freedom per node.
pub const DOF_PER_NODE: usize = 3;

/// Multiple of the machine epsilon, times the element forces summed at a dof, below which a
/// residual is rounding noise.
const ROUNDOFF_FACTOR: f64 = 64.0;

/// Iterations over which a residual that has not halved counts as stalled.
const STALL_WINDOW: usize = 3;

/// Regula falsi steps of the line search before a step is taken as it is.
const LINE_SEARCH_STEPS: usize = 8;

/// The line search ends where the energy's slope along the step has fallen to this fraction
/// of its value at the start (Crisfield's 0.8 is looser; the kinks of the EPP fibers want a
/// closer minimum).
const LINE_SEARCH_SLOPE: f64 = 0.5;

/// The line search's regula falsi stays this fraction of the bracket away from its ends.
const LINE_SEARCH_GUARD: f64 = 0.1;

/// The line search stops at a kink: a bracket narrower than this fraction of its upper end.
const LINE_SEARCH_BRACKET: f64 = 0.1;

/// Largest change of any nodal rotation in one Newton iteration \[rad\]. A longer step is scaled
/// down as a whole (a trust region): on a nearly singular tangent (a section close to fully
/// plastic) an unlimited Newton step can land on a spurious far-away equilibrium where every
/// fiber sits on its yield surface.
const MAX_ROTATION_STEP: f64 = 0.25;

/// A linear spring that ties the end node's dofs `(u, v, theta)` to an anchor: it adds
/// `K (d_end - anchor)` to the internal force and `K` to the tangent's end block. The release
/// uses it as the opening gripper's stiffness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EndSpring {
    /// Stiffness matrix (symmetric; N/m, N and N m/rad entries).
    pub stiffness: Matrix3<f64>,
    /// End displacements at which the spring is unstressed.
    pub anchor: Vector3<f64>,
}

/// Boundary conditions of one increment: prescribed dof values, nodal loads and springs.
#[derive(Debug, Clone, Default)]
pub(crate) struct Conditions {
    /// `(dof, value)` prescribed.
    pub prescribed: Vec<(usize, f64)>,
    /// `(dof, load)` applied.
    pub loads: Vec<(usize, f64)>,
    /// A spring between the end node and a fixed anchor.
    pub spring: Option<EndSpring>,
}

/// A failed Newton attempt: iterations done and the last scaled residual.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Diverged {
    pub iterations: usize,
    pub residual: f64,
}

/// The discretised webbing with its committed state.
#[derive(Debug, Clone)]
pub(crate) struct Beam {
    nodes: Vec<[f64; 2]>,
    /// Element formulation.
    kind: ElementKind,
    /// Sections, `[element][integration point]`.
    sections: Vec<Section>,
    /// Integration points per element.
    points: usize,
    fibers_per_element: usize,
    /// Committed force-based element states (empty for the displacement element).
    force_committed: Vec<ForceState>,
    /// Trial force-based element states.
    force_trial: Vec<ForceState>,
    committed: FiberStates,
    trial: FiberStates,
    /// Committed nodal displacements.
    pub disp: Vec<f64>,
    /// Internal force at the committed state.
    pub f_int: Vec<f64>,
    /// Sum of the magnitudes of the element forces at each dof (last assembly).
    f_abs: Vec<f64>,
    /// Length of the webbing \[m\].
    length: f64,
    /// Plastic work dissipated over every committed increment so far \[J\].
    pub plastic_work: f64,
    force_scale: f64,
    moment_scale: f64,
    /// The last assembly's `(kinematics, q, k_b)` per element ([`Beam::assemble_tangent`]).
    element_tangents: Vec<(Corotational, Vector3<f64>, Matrix3<f64>)>,
    /// Each element's shear flexibility `1 / (kappa G A L0)` (0 without Timoshenko's).
    shear: Vec<f64>,
}

impl Beam {
    /// Builds the straight, stress-free mesh along `x` from a validated config.
    pub fn new(cfg: &PlantConfig) -> Self {
        let ne = cfg.elements;
        let le = cfg.length / ne as f64;
        let nodes = (0..=ne).map(|i| [i as f64 * le, 0.0]).collect();
        let kind = cfg.element;
        let (rule, _) = kind.rule();
        let sections = (0..ne)
            .flat_map(|e| {
                rule.iter().map(move |&xg| Section {
                    material: cfg.material,
                    kind: cfg.section,
                    width: cfg.width.at((e as f64 + xg) / ne as f64),
                    thickness: cfg.thickness,
                    fibers: cfg.fibers,
                })
            })
            .collect();
        let points = kind.points();
        let fpe = points * cfg.fibers;
        let n_force = if kind == ElementKind::Force { ne } else { 0 };
        // Reference moment: the first-yield moment, or the moment of a 1 rad elastic bend if
        // that is smaller (a nearly elastic material must not get a huge tolerance).
        let b = cfg.width.min();
        let t = cfg.thickness;
        let my = cfg.material.first_yield_stress(cfg.section) * b * t * t / 6.0;
        let m_elastic =
            cfg.material.effective_modulus(cfg.section) * b * t.powi(3) / 12.0 / cfg.length;
        let my = my.min(m_elastic);
        let ndof = DOF_PER_NODE * (ne + 1);
        // Timoshenko: 1 / (kappa G A L0) per element, at the element's mid-length width,
        // with Cowper's kappa of a rectangle.
        let shear = (0..ne)
            .map(|e| match cfg.beam_theory {
                crate::config::BeamTheory::EulerBernoulli => 0.0,
                crate::config::BeamTheory::Timoshenko => {
                    let nu = cfg.material.poisson;
                    let kappa = 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu);
                    let g = cfg.material.youngs_modulus / (2.0 * (1.0 + nu));
                    let area = cfg.width.at((e as f64 + 0.5) / ne as f64) * cfg.thickness;
                    1.0 / (kappa * g * area * le)
                }
            })
            .collect();
        Self {
            nodes,
            kind,
            sections,
            points,
            fibers_per_element: fpe,
            force_committed: vec![ForceState::default(); n_force],
            force_trial: vec![ForceState::default(); n_force],
            committed: FiberStates::new(ne * fpe),
            trial: FiberStates::new(ne * fpe),
            disp: vec![0.0; ndof],
            f_int: vec![0.0; ndof],
            f_abs: vec![0.0; ndof],
            length: cfg.length,
            plastic_work: 0.0,
            force_scale: my / cfg.length,
            moment_scale: my,
            element_tangents: Vec::with_capacity(ne),
            shear,
        }
    }

    /// Number of global unknowns.
    pub fn ndof(&self) -> usize {
        self.disp.len()
    }

    /// Index of the end node's first dof.
    pub fn end_dof(&self) -> usize {
        self.ndof() - DOF_PER_NODE
    }

    /// Initial coordinates of the end node.
    pub fn end_node(&self) -> [f64; 2] {
        self.nodes[self.nodes.len() - 1]
    }

    /// The start of an increment to `target` from converged points `(lambda_j, d_j)`, newest
    /// first: the Lagrange polynomial through them (a secant through two, the quadratic through
    /// three, the cubic through four, [`lagrange_weights`]), not of the displacements but of
    /// the chain's own coordinates: each node's rotation, each element's chord length `l_e` and
    /// its chord's rotation `a_e` from the newest point's (`atan2` of their cross and dot
    /// products, so any winding is fine). The positions are rebuilt from the clamp,
    /// `p_{e+1} = p_e + l_e (cos, sin)(a_e)`. Where the end's position is `prescribed`, the gap
    /// `g` between it and the rebuilt end is spread along the strip, node `i` moved by
    /// `g s_i / L` (`s_i` its distance from the clamp).
    ///
    /// Why not the displacements themselves: a part of the strip that rotates moves its nodes
    /// on arcs, which a polynomial in the displacements misses at order `p` in the step, and the
    /// stiff axial springs turn that miss into force residuals of the order of the reference
    /// moment (one more Newton iteration per increment). A rotation is linear in `a_e`, and the
    /// chord lengths barely change: once a plastic hinge has formed, the quadratic start's
    /// residual falls from 8e-2 to 1e-4 and its increments converge in one iteration.
    pub fn extrapolate(
        &self,
        points: &[(f64, &[f64])],
        target: f64,
        prescribed: &[(usize, f64)],
        out: &mut [f64],
    ) {
        let w = lagrange_weights(points, target);
        let w = &w[..points.len()];
        let newest = points[0].1;
        let mix = |i: usize| -> f64 { points.iter().zip(w).map(|(&(_, d), &w)| w * d[i]).sum() };
        for i in (2..out.len()).step_by(DOF_PER_NODE) {
            out[i] = mix(i);
        }
        let position = |d: &[f64], i: usize| -> [f64; 2] {
            [
                self.nodes[i][0] + d[DOF_PER_NODE * i],
                self.nodes[i][1] + d[DOF_PER_NODE * i + 1],
            ]
        };
        let chord = |d: &[f64], e: usize| -> [f64; 2] {
            let (a, b) = (position(d, e), position(d, e + 1));
            [b[0] - a[0], b[1] - a[1]]
        };
        // The clamp's (fixed) position, then element by element.
        let n = self.nodes.len();
        let mut p = [mix(0) + self.nodes[0][0], mix(1) + self.nodes[0][1]];
        out[0] = p[0] - self.nodes[0][0];
        out[1] = p[1] - self.nodes[0][1];
        // Lengths from squares: chords are far from overflow or underflow in metres.
        let norm = |c: [f64; 2]| (c[0] * c[0] + c[1] * c[1]).sqrt();
        for e in 0..n - 1 {
            let c0 = chord(newest, e);
            let l0 = norm(c0);
            // The newest point's own turn is 0.
            let (mut length, mut turn) = (w[0] * l0, 0.0);
            for (&(_, d), &wj) in points.iter().zip(w).skip(1) {
                let c = chord(d, e);
                length += wj * norm(c);
                turn += wj * (c0[0] * c[1] - c0[1] * c[0]).atan2(c0[0] * c[0] + c0[1] * c[1]);
            }
            let (sn, cs) = turn.sin_cos();
            let scale = length / l0;
            p[0] += scale * (cs * c0[0] - sn * c0[1]);
            p[1] += scale * (sn * c0[0] + cs * c0[1]);
            out[DOF_PER_NODE * (e + 1)] = p[0] - self.nodes[e + 1][0];
            out[DOF_PER_NODE * (e + 1) + 1] = p[1] - self.nodes[e + 1][1];
        }
        // The prescribed end position's gap, spread in proportion to the distance from the
        // clamp along the (initially straight) strip.
        let end = self.end_dof();
        let mut gap = [0.0; 2];
        for &(i, v) in prescribed {
            if (end..end + 2).contains(&i) {
                gap[i - end] = v - out[i];
            }
        }
        if gap != [0.0; 2] {
            let reach = self.nodes[n - 1][0] - self.nodes[0][0];
            for i in 1..n {
                let f = (self.nodes[i][0] - self.nodes[0][0]) / reach;
                out[DOF_PER_NODE * i] += f * gap[0];
                out[DOF_PER_NODE * i + 1] += f * gap[1];
            }
        }
    }

    /// The committed states of the force-based elements, [`ForceState::path_values`] one
    /// after the other (empty for the displacement element): a point of the path the ramp
    /// extrapolates each increment's element start from ([`Beam::solve`]).
    pub fn element_path(&self) -> Vec<f64> {
        self.force_committed
            .iter()
            .flat_map(|st| st.path_values())
            .collect()
    }

    /// The volume of one fiber of section `k`, `w_g l_e b t / n` \[m^3\].
    fn fiber_volume(&self, k: usize) -> f64 {
        let (_, w) = self.kind.rule();
        let le = self.length / (self.sections.len() / self.points) as f64;
        let sec = &self.sections[k];
        w[k % self.points] * le * sec.width * sec.thickness / sec.fibers as f64
    }

    /// Plastic work of the trial increment [J]: `sum` over fibers of their volume
    /// ([`Beam::fiber_volume`]) times [`crate::material::fiber_dissipation`], fiber by fiber
    /// (the displacement element's; the force-based one's comes with its trial states,
    /// [`Beam::write_trial_fibers`]).
    fn increment_plastic_work(&self) -> f64 {
        let mut sum = 0.0;
        let mut base = 0;
        for (k, sec) in self.sections.iter().enumerate() {
            let vol = self.fiber_volume(k);
            let range = base..base + sec.fibers;
            let (a, b) = (self.committed.view(range.clone()), self.trial.view(range));
            for i in 0..sec.fibers {
                // Most fibers do not flow in an increment: their dissipation is 0.
                if a.eps_p_x[i] == b.eps_p_x[i] && a.eps_p_y[i] == b.eps_p_y[i] {
                    continue;
                }
                sum += vol
                    * crate::material::fiber_dissipation(
                        &sec.material,
                        sec.kind,
                        a.get(i),
                        b.get(i),
                    );
            }
            base += sec.fibers;
        }
        sum
    }

    /// Writes the fibers' trial states of the converged force-based elements
    /// ([`force_element_trial`]; the state determination evaluates resultants only). The
    /// displacement-based element writes them as it is assembled.
    ///
    /// Returns the increment's plastic work \[J\]: for the force-based element, each
    /// section's dissipation from its trial states times its fibers' volume; for the
    /// displacement element, [`Beam::increment_plastic_work`].
    fn write_trial_fibers(&mut self) -> f64 {
        if self.kind != ElementKind::Force {
            return self.increment_plastic_work();
        }
        let fpe = self.fibers_per_element;
        let mut work = 0.0;
        for (e, state) in self.force_trial.iter().enumerate() {
            let secs = &self.sections[e * self.points..(e + 1) * self.points];
            let st = self.committed.view(e * fpe..(e + 1) * fpe);
            let mut tr = self.trial.view_mut(e * fpe..(e + 1) * fpe);
            let dissipation = force_element_trial(secs, st, &mut tr, state);
            for (g, d) in dissipation.iter().enumerate().take(self.points) {
                if *d != 0.0 {
                    work += self.fiber_volume(e * self.points + g) * d;
                }
            }
        }
        work
    }

    /// Committed fiber states, `[element][integration point][fiber]`.
    pub fn fiber_states(&self) -> &FiberStates {
        &self.committed
    }

    fn element_dofs(e: usize) -> std::ops::Range<usize> {
        DOF_PER_NODE * e..DOF_PER_NODE * e + 6
    }

    /// Assembles `f_int(d)`, keeping each element's kinematics, basic forces and basic
    /// tangent for [`Beam::assemble_tangent`] (Newton needs `K` only where it does not stop).
    /// The displacement-based element writes the fibers' trial states.
    fn assemble(&mut self, d: &[f64], spring: Option<&EndSpring>, f: &mut [f64]) {
        f.fill(0.0);
        self.f_abs.fill(0.0);
        self.element_tangents.clear();
        let fpe = self.fibers_per_element;
        let rule = self.kind.rule();
        for e in 0..self.nodes.len() - 1 {
            let r = Self::element_dofs(e);
            let de = Vec6::from_column_slice(&d[r.clone()]);
            let cr = Corotational::new(self.nodes[e], self.nodes[e + 1], &de);
            let l0 = self.nodes[e + 1][0] - self.nodes[e][0];
            let secs = &self.sections[e * self.points..(e + 1) * self.points];
            let st = self.committed.view(e * fpe..(e + 1) * fpe);
            let b = match self.kind {
                ElementKind::Displacement => {
                    let tr = self.trial.view_mut(e * fpe..(e + 1) * fpe);
                    basic_element(secs, rule, l0, cr.v, st, Some(tr))
                }
                ElementKind::Force => {
                    let (trial_state, committed_state) =
                        (&mut self.force_trial[e], &self.force_committed[e]);
                    let m_ref = self.moment_scale;
                    match force_element(
                        secs,
                        rule,
                        l0,
                        cr.v,
                        st,
                        trial_state,
                        committed_state,
                        m_ref,
                        self.shear[e],
                    ) {
                        Some(b) => b,
                        None => {
                            // No element state for this v: a non-finite residual makes the
                            // Newton attempt fail and the step be cut.
                            f.fill(f64::NAN);
                            return;
                        }
                    }
                }
            };
            let fe = cr.force(&b.q);
            let fm = cr.force_magnitude(&b.q);
            for i in 0..6 {
                f[r.start + i] += fe[i];
                self.f_abs[r.start + i] += fm[i];
            }
            self.element_tangents.push((cr, b.q, b.k));
        }
        if let Some(sp) = spring {
            let e = self.end_dof();
            let force = sp.stiffness * (BlockTri::block(d, e / DOF_PER_NODE) - sp.anchor);
            for i in 0..DOF_PER_NODE {
                f[e + i] += force[i];
            }
        }
    }

    /// The tangent `K(d)` at the last [`Beam::assemble`]'s `d`, into `k`: false (and `k`
    /// unusable) if that assembly stopped at an element without a state.
    fn assemble_tangent(&self, spring: Option<&EndSpring>, k: &mut BlockTri) -> bool {
        if self.element_tangents.len() != self.nodes.len() - 1 {
            return false;
        }
        k.clear();
        for (e, (cr, q, kb)) in self.element_tangents.iter().enumerate() {
            let ke = cr.tangent(q, kb);
            k.diag[e] += ke.fixed_view::<3, 3>(0, 0);
            k.upper[e] += ke.fixed_view::<3, 3>(0, 3);
            k.lower[e] += ke.fixed_view::<3, 3>(3, 0);
            k.diag[e + 1] += ke.fixed_view::<3, 3>(3, 3);
        }
        if let Some(sp) = spring {
            let last = k.diag.len() - 1;
            k.diag[last] += sp.stiffness;
        }
        true
    }

    fn scale(&self, dof: usize) -> f64 {
        if dof % DOF_PER_NODE == 2 {
            self.moment_scale
        } else {
            self.force_scale
        }
    }

    /// Largest scaled residual over the free dofs; NaN if any entry is not a number
    /// (`f64::max` alone would skip it).
    fn residual_max(&self, free: &[usize], f: &[f64], f_ext: &[f64]) -> f64 {
        free.iter()
            .map(|&i| ((f[i] - f_ext[i]) / self.scale(i)).abs())
            .fold(0.0, |m, r| {
                if r.is_nan() || m.is_nan() {
                    f64::NAN
                } else {
                    m.max(r)
                }
            })
    }

    /// The committed section strains `(eps0, kappa)` of every integration point of element
    /// `e`, with the point's position `xi` along the element.
    fn section_strains(&self, e: usize) -> Vec<(f64, f64, f64)> {
        let (xi, _) = self.kind.rule();
        match self.kind {
            ElementKind::Force => (0..self.points)
                .map(|g| {
                    let s = self.force_committed[e].e[g];
                    (xi[g], s[0], s[1])
                })
                .collect(),
            ElementKind::Displacement => {
                let de = Vec6::from_column_slice(&self.disp[Self::element_dofs(e)]);
                let cr = Corotational::new(self.nodes[e], self.nodes[e + 1], &de);
                let l0 = self.nodes[e + 1][0] - self.nodes[e][0];
                (0..self.points)
                    .map(|g| {
                        let b1 = (6.0 * xi[g] - 4.0) / l0;
                        let b2 = (6.0 * xi[g] - 2.0) / l0;
                        (xi[g], cr.v[0] / l0, b1 * cr.v[1] + b2 * cr.v[2])
                    })
                    .collect()
            }
        }
    }

    /// The first integration point (arc length `s` \[m\] and curvature [1/m]) whose section
    /// yields through its whole thickness at the committed state, if any.
    pub fn fully_plastic_section(&self) -> Option<(f64, f64)> {
        let fpe = self.fibers_per_element;
        for e in 0..self.nodes.len() - 1 {
            let l0 = self.nodes[e + 1][0] - self.nodes[e][0];
            for (g, (xi, eps0, kappa)) in self.section_strains(e).into_iter().enumerate() {
                let sec = &self.sections[e * self.points + g];
                let nf = sec.fibers;
                let st = self
                    .committed
                    .view(e * fpe + g * nf..e * fpe + (g + 1) * nf);
                if sec.elastic_fibers(st, eps0, kappa) == 0 {
                    return Some((self.nodes[e][0] + xi * l0, kappa));
                }
            }
        }
        None
    }

    /// Basic forces `(N, M1, M2)` of element `e` at the committed state.
    pub fn basic_forces(&self, e: usize) -> Vector3<f64> {
        if self.kind == ElementKind::Force {
            return Vector3::from_column_slice(&self.force_committed[e].q);
        }
        let de = Vec6::from_column_slice(&self.disp[Self::element_dofs(e)]);
        let cr = Corotational::new(self.nodes[e], self.nodes[e + 1], &de);
        let l0 = self.nodes[e + 1][0] - self.nodes[e][0];
        let fpe = self.fibers_per_element;
        let st = self.committed.view(e * fpe..(e + 1) * fpe);
        let secs = &self.sections[e * self.points..(e + 1) * self.points];
        basic_element(secs, self.kind.rule(), l0, cr.v, st, None).q
    }

    /// Solves one increment: dofs of node 0 clamped, the prescribed dofs of `bc` set to their
    /// values, its nodal loads and springs applied, every other dof free, starting from `guess`
    /// if given (else from the committed state with a tangent predictor). Commits on
    /// convergence and returns the number of Newton iterations.
    ///
    /// Converged means the scaled residual's largest entry is at most `tolerance`, or at most
    /// `ROUNDOFF_FACTOR eps` times the largest scaled element contribution at any dof when that
    /// floor is higher (the residual of a fine mesh is a sum of element forces much larger
    /// than itself, and cannot be computed more accurately than they are), or, once Newton has
    /// stalled (the residual has not halved in `STALL_WINDOW` iterations), at most `tolerance`
    /// in units of `M_ref / l_e` for the forces: the level at which fibers' yield kinks make
    /// Newton cycle on fine meshes.
    pub fn solve(
        &mut self,
        bc: &Conditions,
        guess: Option<&[f64]>,
        element_guess: Option<&[f64]>,
        tolerance: f64,
        max_iterations: usize,
    ) -> Result<usize, Diverged> {
        let n = self.ndof();
        // Every attempt starts the element iterations from the committed state, or from the
        // element states extrapolated with the start (in [`Beam::element_path`]'s layout).
        self.force_trial.copy_from_slice(&self.force_committed);
        if let Some(g) = element_guess {
            for (st, v) in self
                .force_trial
                .iter_mut()
                .zip(g.chunks_exact(FORCE_PATH_VALUES))
            {
                // Every exact chunk is one state's values.
                if let Ok(v) = v.try_into() {
                    st.set_path_values(v);
                }
            }
        }
        let mut d = self.disp.clone();
        let mut is_free = vec![true; n];
        is_free[..DOF_PER_NODE].fill(false);
        // Increments of the prescribed values, applied through the tangent predictor.
        let mut jump = vec![0.0; n];
        for &(i, v) in &bc.prescribed {
            jump[i] = v - d[i];
            is_free[i] = false;
        }
        let mut predictor = jump.iter().any(|&x| x != 0.0);
        if let Some(g) = guess {
            // An extrapolated start (from the previous increments) replaces the tangent predictor.
            d.copy_from_slice(g);
            for &(i, v) in &bc.prescribed {
                d[i] = v;
            }
            predictor = false;
        }
        let free: Vec<usize> = (0..n).filter(|&i| is_free[i]).collect();
        let mut f_ext = vec![0.0; n];
        for &(i, p) in &bc.loads {
            f_ext[i] += p;
        }
        let spring = bc.spring.as_ref();
        let mut f = vec![0.0; n];
        let mut k = BlockTri::new(n / DOF_PER_NODE);
        let mut rhs = vec![0.0; n];
        let mut delta = vec![0.0; n];
        let mut residual = f64::NAN;
        self.assemble(&d, spring, &mut f);
        if predictor {
            if !self.assemble_tangent(spring, &mut k) {
                return Err(Diverged {
                    iterations: 0,
                    residual,
                });
            }
            // Tangent predictor from the converged state: the prescribed increment enters as a
            // load, K_ff delta_f = f_ext - f - K_fp delta_p, so the free dofs follow the imposed
            // motion instead of one element absorbing all of it.
            k.mul_vec(&jump, &mut rhs);
            for i in 0..n {
                rhs[i] = if is_free[i] {
                    f_ext[i] - f[i] - rhs[i]
                } else {
                    0.0
                };
            }
            if !k.solve_constrained(&is_free, &mut rhs, &mut delta) {
                return Err(Diverged {
                    iterations: 0,
                    residual,
                });
            }
            self.limit_step(&free, &mut delta);
            for i in 0..n {
                d[i] += delta[i] + jump[i];
            }
            self.assemble(&d, spring, &mut f);
        }
        let mut d_try = d.clone();
        let mut history = [f64::INFINITY; STALL_WINDOW];
        for it in 0..=max_iterations {
            residual = self.residual_max(&free, &f, &f_ext);
            if !residual.is_finite() {
                break;
            }
            // Stalled: no halving over the last iterations. Newton then cycles across fibers'
            // yield kinks, whose force residual at a node is a moment error divided by the
            // element length; judged in those units (M_ref / l_e for forces), it is converged.
            let stalled = it >= STALL_WINDOW && residual > 0.5 * history[it % STALL_WINDOW];
            history[it % STALL_WINDOW] = residual;
            let kink_tolerance = tolerance * self.elements_per_length();
            if residual <= tolerance.max(self.roundoff_floor(&free))
                || (stalled && residual <= kink_tolerance)
            {
                self.plastic_work += self.write_trial_fibers();
                // The trial states become the committed ones; the buffer left behind is
                // stale, and every state in it is written again before the next commit
                // (`write_trial_fibers`, or the displacement element's assembly).
                std::mem::swap(&mut self.committed, &mut self.trial);
                self.force_committed.copy_from_slice(&self.force_trial);
                // The sections' remembered responses were computed from the old committed
                // fibers: only those of sections whose fibers did not change stay.
                for st in self
                    .force_committed
                    .iter_mut()
                    .chain(self.force_trial.iter_mut())
                {
                    st.commit();
                }
                // The stored internal force is the webbing's own, without the springs.
                if let Some(sp) = spring {
                    let e = self.end_dof();
                    let force = sp.stiffness * (BlockTri::block(&d, e / DOF_PER_NODE) - sp.anchor);
                    for i in 0..DOF_PER_NODE {
                        f[e + i] -= force[i];
                    }
                }
                self.disp = d;
                self.f_int = f;
                return Ok(it + usize::from(predictor));
            }
            if it == max_iterations {
                break;
            }
            for i in 0..n {
                rhs[i] = if is_free[i] { f_ext[i] - f[i] } else { 0.0 };
            }
            if !self.assemble_tangent(spring, &mut k)
                || !k.solve_constrained(&is_free, &mut rhs, &mut delta)
            {
                break;
            }
            self.limit_step(&free, &mut delta);
            // Line search on the energy along the Newton direction: its slope is
            // `s(alpha) = delta . (f_int - f_ext)(d + alpha delta)` (the incremental problem of
            // a backward-Euler J2 update is variational), negative at 0. Take the full step if
            // the slope there is small or still negative, else find where it changes sign by
            // Illinois regula falsi, each trial kept a tenth of the bracket from its ends. A
            // residual-norm line search lets Newton cycle between two sides of a fiber's yield
            // kink on fine meshes; the energy cannot cycle. At a kink the slope jumps across
            // zero and never becomes small: once the bracket is a tenth of its upper end wide,
            // the search stops at its lower end (the energy still falling). Unguarded, a full
            // step whose slope is thousands of times the start's made each trial double a
            // tiny one, and all eight were spent short of the kink.
            let slope =
                |f: &[f64]| -> f64 { free.iter().map(|&i| delta[i] * (f[i] - f_ext[i])).sum() };
            let s0 = slope(&f);
            let mut eval = |alpha: f64, d_try: &mut Vec<f64>, f: &mut Vec<f64>| {
                for i in 0..n {
                    d_try[i] = d[i] + alpha * delta[i];
                }
                self.assemble(d_try, spring, f);
                slope(f)
            };
            // A step into a state the elements cannot take (a non-finite slope) is halved.
            let mut a1 = 1.0;
            let mut s1 = eval(a1, &mut d_try, &mut f);
            for _ in 0..LINE_SEARCH_STEPS {
                if s1.is_finite() {
                    break;
                }
                a1 *= 0.5;
                s1 = eval(a1, &mut d_try, &mut f);
            }
            if s0 < 0.0 && s1.is_finite() && s1 > LINE_SEARCH_SLOPE * s0.abs() {
                let (mut a_lo, mut s_lo, mut a_hi, mut s_hi) = (0.0, s0, a1, s1);
                let mut side = 0;
                let mut met = false;
                for _ in 0..LINE_SEARCH_STEPS {
                    // Regula falsi, kept off the bracket's ends (a slope that jumps at a
                    // fiber's kink would otherwise creep towards it from one side).
                    let guard = LINE_SEARCH_GUARD * (a_hi - a_lo);
                    let alpha = ((a_lo * s_hi - a_hi * s_lo) / (s_hi - s_lo))
                        .clamp(a_lo + guard, a_hi - guard);
                    let sa = eval(alpha, &mut d_try, &mut f);
                    if !sa.is_finite() || sa.abs() <= LINE_SEARCH_SLOPE * s0.abs() {
                        met = true;
                        break;
                    }
                    if sa < 0.0 {
                        (a_lo, s_lo) = (alpha, sa);
                        if side == -1 {
                            s_hi *= 0.5;
                        }
                        side = -1;
                    } else {
                        (a_hi, s_hi) = (alpha, sa);
                        if side == 1 {
                            s_lo *= 0.5;
                        }
                        side = 1;
                    }
                    if a_hi - a_lo <= LINE_SEARCH_BRACKET * a_hi {
                        break;
                    }
                }
                // The minimum is at a kink the slope jumps across (or was not reached): take
                // the bracket's lower end, where the energy is still falling.
                if !met && side == 1 && a_lo > 0.0 {
                    eval(a_lo, &mut d_try, &mut f);
                }
            }
            std::mem::swap(&mut d, &mut d_try);
        }
        Err(Diverged {
            iterations: max_iterations,
            residual,
        })
    }

    /// The end node's tangent stiffness at the committed state with the clamp held and every
    /// interior dof condensed out, `S = K_ee - K_ei K_ii^-1 K_ie` (global axes). `None` if the
    /// interior is singular.
    pub fn end_stiffness(&mut self) -> Option<Matrix3<f64>> {
        let n = self.ndof();
        let d = self.disp.clone();
        let mut f = vec![0.0; n];
        let mut k = BlockTri::new(n / DOF_PER_NODE);
        self.assemble(&d, None, &mut f);
        if !self.assemble_tangent(None, &mut k) {
            return None;
        }
        let mut free = vec![true; n];
        free[..DOF_PER_NODE].fill(false);
        if !k.factor(&free) {
            return None;
        }
        k.last_schur()
    }

    /// Largest scaled residual of the committed state under no load and no prescribed dof
    /// but the clamp, and the rounding floor it is judged against (the released equilibrium's
    /// check).
    pub fn unloaded_residual(&mut self) -> (f64, f64) {
        let n = self.ndof();
        let d = self.disp.clone();
        let mut f = vec![0.0; n];
        self.assemble(&d, None, &mut f);
        let free: Vec<usize> = (DOF_PER_NODE..n).collect();
        let zero = vec![0.0; n];
        (
            self.residual_max(&free, &f, &zero),
            self.roundoff_floor(&free),
        )
    }

    /// `L / l_e`, the number of elements (all are equally long).
    fn elements_per_length(&self) -> f64 {
        (self.nodes.len() - 1) as f64
    }

    /// Scales a Newton correction down as a whole so that no free rotation changes by more
    /// than [`MAX_ROTATION_STEP`] and no free translation by more than that times the length.
    fn limit_step(&self, free: &[usize], delta: &mut [f64]) {
        let mut ratio: f64 = 1.0;
        for &i in free {
            let limit = if i % DOF_PER_NODE == 2 {
                MAX_ROTATION_STEP
            } else {
                MAX_ROTATION_STEP * self.length
            };
            ratio = ratio.max(delta[i].abs() / limit);
        }
        if ratio > 1.0 {
            for &i in free {
                delta[i] /= ratio;
            }
        }
    }

    /// The residual's rounding floor: `ROUNDOFF_FACTOR eps` times the largest scaled sum of
    /// element force magnitudes at a free dof (as last assembled).
    fn roundoff_floor(&self, free: &[usize]) -> f64 {
        let largest = free
            .iter()
            .map(|&i| self.f_abs[i] / self.scale(i))
            .fold(0.0, f64::max);
        ROUNDOFF_FACTOR * f64::EPSILON * largest
    }
}

/// A block-tridiagonal matrix of 3x3 node blocks: `diag[i] = K[i,i]`, `upper[i] = K[i,i+1]`,
/// `lower[i] = K[i+1,i]`.
#[derive(Debug, Clone)]
pub(crate) struct BlockTri {
    diag: Vec<Matrix3<f64>>,
    upper: Vec<Matrix3<f64>>,
    lower: Vec<Matrix3<f64>>,
    /// Scratch: inverses of the eliminated diagonal blocks.
    pivots: Vec<Matrix3<f64>>,
}

impl BlockTri {
    fn new(nodes: usize) -> Self {
        Self {
            diag: vec![Matrix3::zeros(); nodes],
            upper: vec![Matrix3::zeros(); nodes - 1],
            lower: vec![Matrix3::zeros(); nodes - 1],
            pivots: vec![Matrix3::zeros(); nodes],
        }
    }

    fn clear(&mut self) {
        for m in self
            .diag
            .iter_mut()
            .chain(&mut self.upper)
            .chain(&mut self.lower)
        {
            m.fill(0.0);
        }
    }

    fn block(v: &[f64], i: usize) -> Vector3<f64> {
        Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2])
    }

    /// `y = K x`.
    fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        let n = self.diag.len();
        for i in 0..n {
            let mut yi = self.diag[i] * Self::block(x, i);
            if i > 0 {
                yi += self.lower[i - 1] * Self::block(x, i - 1);
            }
            if i + 1 < n {
                yi += self.upper[i] * Self::block(x, i + 1);
            }
            y[3 * i..3 * i + 3].copy_from_slice(yi.as_slice());
        }
    }

    /// Replaces the constrained rows and columns (`free[i] == false`) by the identity and
    /// eliminates forward, storing the inverses of the Schur complements
    /// `D'_i = D_i - L_{i-1} D'_{i-1}^-1 U_{i-1}`. `false` if a pivot block is singular.
    fn factor(&mut self, free: &[bool]) -> bool {
        let n = self.diag.len();
        let mask = |i: usize| Vector3::new(free[3 * i], free[3 * i + 1], free[3 * i + 2]);
        let apply = |m: &mut Matrix3<f64>, rows: Vector3<bool>, cols: Vector3<bool>| {
            for r in 0..3 {
                for c in 0..3 {
                    if !rows[r] || !cols[c] {
                        m[(r, c)] = 0.0;
                    }
                }
            }
        };
        for i in 0..n {
            let mi = mask(i);
            apply(&mut self.diag[i], mi, mi);
            for r in 0..3 {
                if !mi[r] {
                    self.diag[i][(r, r)] = 1.0;
                }
            }
            if i + 1 < n {
                let mj = mask(i + 1);
                apply(&mut self.upper[i], mi, mj);
                apply(&mut self.lower[i], mj, mi);
            }
        }
        for i in 0..n {
            let mut di = self.diag[i];
            if i > 0 {
                di -= self.lower[i - 1] * self.pivots[i - 1] * self.upper[i - 1];
            }
            let Some(inv) = di.try_inverse() else {
                return false;
            };
            if !inv.iter().all(|v| v.is_finite()) {
                return false;
            }
            self.pivots[i] = inv;
        }
        true
    }

    /// Solves `K_ff x_f = b_f` with `x = 0` on the constrained dofs (`free[i] == false`, where
    /// `b` must be zero): [`Self::factor`], then forward and back substitution. `false` if a
    /// pivot block is singular.
    fn solve_constrained(&mut self, free: &[bool], b: &mut [f64], x: &mut [f64]) -> bool {
        if !self.factor(free) {
            return false;
        }
        let n = self.diag.len();
        // Forward: y_i = b_i - L_{i-1} D'_{i-1}^-1 y_{i-1}.
        let mut prev_y = Vector3::zeros();
        for i in 0..n {
            let mut yi = Self::block(b, i);
            if i > 0 {
                yi -= self.lower[i - 1] * (self.pivots[i - 1] * prev_y);
            }
            b[3 * i..3 * i + 3].copy_from_slice(yi.as_slice());
            prev_y = yi;
        }
        // Back substitution: x_i = D'_i^-1 (y_i - U_i x_{i+1}).
        let mut next = Vector3::zeros();
        for i in (0..n).rev() {
            let mut yi = Self::block(b, i);
            if i + 1 < n {
                yi -= self.upper[i] * next;
            }
            let xi = self.pivots[i] * yi;
            x[3 * i..3 * i + 3].copy_from_slice(xi.as_slice());
            next = xi;
        }
        true
    }

    /// The stiffness of the last node with every other node's dofs condensed out (the last
    /// Schur complement `D'_{n-1}`), after [`Self::factor`].
    fn last_schur(&self) -> Option<Matrix3<f64>> {
        self.pivots.last()?.try_inverse()
    }
}

/// The Lagrange weights of the polynomial through the points `(lambda_j, .)` at `target`,
/// `w_j = prod_{m != j} (target - lambda_m) / (lambda_j - lambda_m)` (at most four points; the
/// weights past the points' count are 0).
pub(crate) fn lagrange_weights(points: &[(f64, &[f64])], target: f64) -> [f64; 4] {
    debug_assert!((2..=4).contains(&points.len()));
    let mut weights = [0.0f64; 4];
    for (j, w) in weights.iter_mut().enumerate().take(points.len()) {
        *w = points
            .iter()
            .enumerate()
            .filter(|&(m, _)| m != j)
            .map(|(_, &(lm, _))| (target - lm) / (points[j].0 - lm))
            .product();
    }
    weights
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path through the chain's coordinates (see [`Beam::extrapolate`]), polynomials of
    /// `lambda` of `degree`: chord angles (up to about 0.5 rad), chord lengths (strains of
    /// 1e-3) and the nodal rotations but the clamp's, as displacements.
    fn chain_path(beam: &Beam, lambda: f64, degree: usize) -> Vec<f64> {
        let n = beam.nodes.len();
        let le = beam.nodes[1][0] - beam.nodes[0][0];
        let poly = |i: usize| -> f64 {
            (0..=degree)
                .map(|k| (0.5 - 0.1 * i as f64 + 0.3 * k as f64) * lambda.powi(k as i32))
                .sum()
        };
        let mut d = vec![0.0; DOF_PER_NODE * n];
        let mut p = beam.nodes[0];
        for e in 0..n - 1 {
            let (angle, length) = (0.4 * poly(e), le * (1.0 + 1e-3 * poly(e + 3)));
            p = [p[0] + length * angle.cos(), p[1] + length * angle.sin()];
            d[DOF_PER_NODE * (e + 1)] = p[0] - beam.nodes[e + 1][0];
            d[DOF_PER_NODE * (e + 1) + 1] = p[1] - beam.nodes[e + 1][1];
        }
        // The clamp (node 0) does not move.
        for i in 1..n {
            d[DOF_PER_NODE * i + 2] = poly(i + 1);
        }
        d
    }

    /// Largest difference of two displacement vectors, translations in units of the length.
    fn path_error(beam: &Beam, a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .enumerate()
            .map(|(i, (x, y))| {
                let unit = if i % DOF_PER_NODE == 2 {
                    1.0
                } else {
                    beam.length
                };
                (x - y).abs() / unit
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_start_reproduces_polynomial_chain_paths_with_unequal_steps() {
        // A chain path of degree p - 1 through p converged points spaced as after cutbacks,
        // a step on: exact for the secant (p = 2), the quadratic (3) and the cubic (4), with
        // the end free and with its position prescribed on the path; the degree above each is
        // not reproduced (the test can fail).
        let beam = Beam::new(&PlantConfig::default());
        let end = beam.end_dof();
        let lambdas = [0.75, 0.5, 0.0, -0.5];
        let target = 0.875;
        let mut out = vec![0.0; beam.ndof()];
        for p in 2..=4 {
            for (degree, exact) in [(p - 1, true), (p, false)] {
                let paths: Vec<Vec<f64>> = lambdas[..p]
                    .iter()
                    .map(|&l| chain_path(&beam, l, degree))
                    .collect();
                let points: Vec<(f64, &[f64])> = lambdas[..p]
                    .iter()
                    .zip(&paths)
                    .map(|(&l, d)| (l, d.as_slice()))
                    .collect();
                let want = chain_path(&beam, target, degree);
                let on_path = [(end, want[end]), (end + 1, want[end + 1])];
                for prescribed in [&[][..], &on_path[..]] {
                    beam.extrapolate(&points, target, prescribed, &mut out);
                    let err = path_error(&beam, &out, &want);
                    if exact {
                        assert!(err <= 1e-14, "{p} points, degree {degree}: {err:e}");
                    } else {
                        assert!(err > 1e-6, "{p} points, degree {degree}: {err:e}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_start_spreads_the_prescribed_ends_gap_along_the_strip() {
        // The end prescribed off the extrapolated path by g: the start puts the end there and
        // moves node i by g s_i / L; rotations and the clamp stay.
        let beam = Beam::new(&PlantConfig::default());
        let (n, end) = (beam.nodes.len(), beam.end_dof());
        let paths: Vec<Vec<f64>> = [0.5, 0.25, 0.0]
            .iter()
            .map(|&l| chain_path(&beam, l, 2))
            .collect();
        let points: Vec<(f64, &[f64])> = [0.5, 0.25, 0.0]
            .iter()
            .zip(&paths)
            .map(|(&l, d)| (l, d.as_slice()))
            .collect();
        let want = chain_path(&beam, 0.75, 2);
        let gap = [1e-5 * beam.length, -2e-5 * beam.length];
        let prescribed = [(end, want[end] + gap[0]), (end + 1, want[end + 1] + gap[1])];
        let mut out = vec![0.0; beam.ndof()];
        beam.extrapolate(&points, 0.75, &prescribed, &mut out);
        let mut moved = want.clone();
        for i in 0..n {
            let f = beam.nodes[i][0] / beam.length;
            moved[DOF_PER_NODE * i] += f * gap[0];
            moved[DOF_PER_NODE * i + 1] += f * gap[1];
        }
        assert!(path_error(&beam, &out, &moved) <= 1e-14);
        assert!((out[end] - prescribed[0].1).abs() <= 1e-15 * beam.length);
        assert!((out[end + 1] - prescribed[1].1).abs() <= 1e-15 * beam.length);
        assert_eq!(&out[..DOF_PER_NODE], &[0.0; DOF_PER_NODE]);
    }

    #[test]
    fn the_start_follows_a_rigid_rotation_that_displacements_miss() {
        // The whole strip turning about the clamp, 0.1 rad per step: on the chain's coordinates
        // the secant is exact; on the displacements (their Lagrange polynomial, the same
        // weights) the end misses the arc by about L dphi^2.
        let beam = Beam::new(&PlantConfig::default());
        let turned = |phi: f64| -> Vec<f64> {
            let mut d = vec![0.0; beam.ndof()];
            for (i, x) in beam.nodes.iter().enumerate() {
                d[DOF_PER_NODE * i] = x[0] * (phi.cos() - 1.0);
                d[DOF_PER_NODE * i + 1] = x[0] * phi.sin();
                d[DOF_PER_NODE * i + 2] = phi;
            }
            d
        };
        let (a, b) = (turned(0.1), turned(0.0));
        let points = [(1.0, a.as_slice()), (0.0, b.as_slice())];
        let want = turned(0.2);
        let mut out = vec![0.0; beam.ndof()];
        beam.extrapolate(&points, 2.0, &[], &mut out);
        assert!(path_error(&beam, &out, &want) <= 1e-15);
        let w = lagrange_weights(&points, 2.0);
        let linear: Vec<f64> = (0..beam.ndof())
            .map(|i| w[0] * a[i] + w[1] * b[i])
            .collect();
        let miss = path_error(&beam, &linear, &want);
        assert!((0.005..0.02).contains(&miss), "{miss:e}");
    }

    #[test]
    fn block_tridiagonal_solve_works() {
        // Random diagonally dominant block-tridiagonal system against a dense solve.
        let nodes = 7;
        let n = 3 * nodes;
        let mut k = BlockTri::new(nodes);
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for i in 0..nodes {
            for r in 0..3 {
                for c in 0..3 {
                    k.diag[i][(r, c)] = rnd() + if r == c { 4.0 } else { 0.0 };
                    dense[(3 * i + r, 3 * i + c)] = k.diag[i][(r, c)];
                    if i + 1 < nodes {
                        k.upper[i][(r, c)] = rnd();
                        k.lower[i][(r, c)] = rnd();
                        dense[(3 * i + r, 3 * i + 3 + c)] = k.upper[i][(r, c)];
                        dense[(3 * i + 3 + r, 3 * i + c)] = k.lower[i][(r, c)];
                    }
                }
            }
        }
        let x_true: Vec<f64> = (0..n).map(|_| rnd()).collect();
        let mut b = vec![0.0; n];
        k.mul_vec(&x_true, &mut b);
        let bd = &dense * nalgebra::DVector::from_column_slice(&x_true);
        for i in 0..n {
            assert!((b[i] - bd[i]).abs() < 1e-12);
        }
        let free = vec![true; n];
        let mut x = vec![0.0; n];
        assert!(k.solve_constrained(&free, &mut b, &mut x));
        for i in 0..n {
            assert!((x[i] - x_true[i]).abs() < 1e-12, "{i}");
        }
    }
}
