//! Saint-Venant torsion of the webbing's rectangular section `b x t` with J2 plasticity: the
//! cross-section solver the twist mode is built on, and a small-rotation twist plant.
//!
//! **Kinematics.** A section twisted at the rate `k = d theta / ds` warps out of its plane by
//! `w(y, z)`; the shear strains are `g_y = dw/dy - k z`, `g_z = dw/dz + k y` (the only strains
//! of free, uniform torsion).
//! **Material.** `tau = G (g - g_p)` with `|tau| <= tau_y = S / sqrt(3)` (von Mises for pure
//! shear), elastic-perfectly plastic, backward-Euler radial return on the two shear components
//! (exact for perfect plasticity: `tau = tau_y n`, `n = tau_trial / |tau_trial|`), consistent
//! tangent `G tau_y / |tau_trial| (I - n n^T)`.
//! **Discretisation.** Bilinear quadrilaterals on an `ny x nz` grid over the section, 2 x 2
//! Gauss points, the warping `w` at the nodes, the centre node held (`w` is odd in `y` and
//! `z`); equilibrium `int grad(N_i) . tau dA = 0` by Newton-Raphson. The torque is
//! `T = int (y tau_z - z tau_y) dA`.
//!
//! Closed forms it is checked against (`tests/torsion.rs`): the elastic torque `T = G J k` with
//! Saint-Venant's series `J = beta b t^3`,
//! `beta = 1/3 (1 - 192 t / (pi^5 b) sum_{n odd} tanh(n pi b / (2 t)) / n^5)`; first yield at
//! `tau_max = tau_y` (mid-side of the long edge); the fully plastic torque of Nadai's sand-heap
//! analogy, `T_p = tau_y t^2 (3 b - t) / 6`; the springback after a fully plastic twist,
//! `T_p L / (G J)`.

use faer::prelude::Reborrow;
use nalgebra::{DMatrix, DVector};

use crate::error::{FeError, Phase};
use crate::material::Material;

/// Saint-Venant's torsion constant of a solid `b x t` rectangle (`b >= t` or not):
/// `J = beta b t^3` with `beta = 1/3 (1 - 192 t / (pi^5 b) sum_{n odd} tanh(n pi b / (2 t)) / n^5)`
/// for the long side `b` and the short side `t` (Timoshenko & Goodier, sec. 109).
pub fn saint_venant_j(b: f64, t: f64) -> f64 {
    let (long, short) = if b >= t { (b, t) } else { (t, b) };
    let mut sum = 0.0;
    let mut n = 1.0f64;
    while n < 200.0 {
        sum += (n * std::f64::consts::PI * long / (2.0 * short)).tanh() / n.powi(5);
        n += 2.0;
    }
    let beta = (1.0 - 192.0 * short / (std::f64::consts::PI.powi(5) * long) * sum) / 3.0;
    beta * long * short.powi(3)
}

/// The fully plastic torque of a `b x t` rectangle (Nadai's sand heap):
/// `T_p = tau_y t^2 (3 b - t) / 6` with `t` the short side.
pub fn fully_plastic_torque(b: f64, t: f64, tau_y: f64) -> f64 {
    let (long, short) = if b >= t { (b, t) } else { (t, b) };
    tau_y * short * short * (3.0 * long - short) / 6.0
}

/// The grid's stiffness pattern (every pair of nodes that share an element, sorted per
/// column) and its symbolic Cholesky factorisation, computed once per section.
#[derive(Debug, Clone)]
struct Pattern {
    sym: faer::sparse::SymbolicSparseColMat<usize>,
    llt: faer::sparse::linalg::solvers::SymbolicLlt<usize>,
}

impl Pattern {
    fn new(ny: usize, nz: usize) -> Option<Self> {
        let n = (ny + 1) * (nz + 1);
        let mut cols: Vec<Vec<usize>> = vec![Vec::new(); n];
        for j in 0..=nz {
            for i in 0..=ny {
                let a = j * (ny + 1) + i;
                for dj in -1i64..=1 {
                    for di in -1i64..=1 {
                        let (ii, jj) = (i as i64 + di, j as i64 + dj);
                        if (0..=ny as i64).contains(&ii) && (0..=nz as i64).contains(&jj) {
                            cols[a].push(jj as usize * (ny + 1) + ii as usize);
                        }
                    }
                }
            }
        }
        let mut col_ptr = vec![0usize];
        let mut row_idx = Vec::new();
        for c in &mut cols {
            c.sort_unstable();
            row_idx.extend_from_slice(c);
            col_ptr.push(row_idx.len());
        }
        let sym = faer::sparse::SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let llt = faer::sparse::linalg::solvers::SymbolicLlt::try_new(sym.rb(), faer::Side::Lower)
            .ok()?;
        Some(Self { sym, llt })
    }

    /// The numeric Cholesky factor of the symmetric `k` on this pattern (`k` is zero off it);
    /// `None` if it is not positive definite.
    fn factor(&self, k: &DMatrix<f64>) -> Option<faer::sparse::linalg::solvers::Llt<usize, f64>> {
        let (cp, ri) = (self.sym.col_ptr(), self.sym.row_idx());
        let mut val = Vec::with_capacity(ri.len());
        for j in 0..cp.len() - 1 {
            for &i in &ri[cp[j]..cp[j + 1]] {
                val.push(k[(i, j)]);
            }
        }
        let m = faer::sparse::SparseColMatRef::new(self.sym.rb(), &val);
        faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(
            self.llt.clone(),
            m,
            faer::Side::Lower,
        )
        .ok()
    }
}

/// `k^-1 r` with a factor of [`Pattern::factor`].
fn solve(llt: &faer::sparse::linalg::solvers::Llt<usize, f64>, r: &DVector<f64>) -> DVector<f64> {
    use faer::prelude::Solve;
    let mut x = faer::Mat::<f64>::from_fn(r.len(), 1, |i, _| r[i]);
    llt.solve_in_place(x.as_mut());
    DVector::from_fn(r.len(), |i, _| x[(i, 0)])
}

/// The section's Newton iteration did not converge.
fn no_convergence(phase: Phase, iteration: usize, residual: f64) -> FeError {
    FeError::NoConvergence {
        phase,
        increment: 1,
        iteration,
        residual,
        step: 1.0,
        reached: 0.0,
    }
}

/// Gauss points of the 2 x 2 rule on `[-1, 1]`.
const GP: [f64; 2] = [-0.577_350_269_189_625_8, 0.577_350_269_189_625_8];

/// The section and its plastic state: a grid of `ny x nz` bilinear elements over `b x t`.
#[derive(Debug, Clone)]
pub struct TorsionSection {
    /// Width `b` \[m\] (along `y`).
    pub width: f64,
    /// Thickness `t` \[m\] (along `z`).
    pub thickness: f64,
    /// Shear modulus `G = E / (2 (1 + nu))` \[Pa\].
    pub shear_modulus: f64,
    /// Shear yield stress `tau_y = S / sqrt(3)` \[Pa\].
    pub tau_y: f64,
    ny: usize,
    nz: usize,
    /// Committed plastic shear strains, per element and Gauss point.
    gp_committed: Vec<[f64; 2]>,
    /// Committed nodal warping \[m\] at the committed twist rate.
    w_committed: Vec<f64>,
    /// The committed twist rate \[rad/m\].
    k_committed: f64,
    /// The elastic warping at unit twist rate (the predictor of every increment).
    w_unit: Vec<f64>,
    /// The elastic torsional stiffness `G J` of the grid \[N m^2\].
    gj: f64,
    /// The stiffness pattern and its symbolic factorisation.
    pattern: Pattern,
}

/// The section's response at a twist rate, before it is committed.
#[derive(Debug, Clone)]
pub struct TorsionState {
    /// Twist rate \[rad/m\].
    pub rate: f64,
    /// Torque \[N m\].
    pub torque: f64,
    /// `dT / dk` \[N m^2\] (the consistent tangent, the warping condensed).
    pub stiffness: f64,
    /// Gauss points on the yield surface.
    pub plastic_points: usize,
    /// The largest shear stress magnitude \[Pa\].
    pub tau_max: f64,
    w: Vec<f64>,
    gp: Vec<[f64; 2]>,
}

impl TorsionSection {
    /// A virgin section of `b x t` of `material` on an `ny x nz` grid (both even, at least 2:
    /// the centre node is held).
    pub fn new(
        material: &Material,
        width: f64,
        thickness: f64,
        ny: usize,
        nz: usize,
    ) -> Result<Self, FeError> {
        for (field, n) in [("torsion.ny", ny), ("torsion.nz", nz)] {
            if n < 2 || n % 2 != 0 || n > 256 {
                return Err(FeError::InvalidConfig {
                    field,
                    reason: format!("must be even and in 2..=256, got {n}"),
                });
            }
        }
        for (field, v) in [("width", width), ("thickness", thickness)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FeError::InvalidConfig {
                    field,
                    reason: format!("must be a positive number, got {v}"),
                });
            }
        }
        let g = material.youngs_modulus / (2.0 * (1.0 + material.poisson));
        let mut s = Self {
            width,
            thickness,
            shear_modulus: g,
            tau_y: material.yield_stress / 3f64.sqrt(),
            ny,
            nz,
            gp_committed: vec![[0.0; 2]; 4 * ny * nz],
            w_committed: vec![0.0; (ny + 1) * (nz + 1)],
            k_committed: 0.0,
            w_unit: Vec::new(),
            gj: 0.0,
            pattern: Pattern::new(ny, nz).ok_or(FeError::InvalidConfig {
                field: "torsion.grid",
                reason: format!("no symbolic factorisation of the {ny} x {nz} grid"),
            })?,
        };
        // The elastic warping at a twist rate small enough to stay elastic, per unit rate.
        let k_small = 1e-6 * s.tau_y / (g * width.max(thickness));
        s.w_unit = vec![0.0; s.w_committed.len()];
        let e = s.trial(k_small)?;
        s.w_unit = e.w.iter().map(|v| v / k_small).collect();
        s.gj = e.torque / k_small;
        Ok(s)
    }

    /// The grid `(ny, nz)`.
    pub fn grid(&self) -> (usize, usize) {
        (self.ny, self.nz)
    }

    /// The committed twist rate \[rad/m\].
    pub fn rate(&self) -> f64 {
        self.k_committed
    }

    fn node(&self, i: usize, j: usize) -> usize {
        j * (self.ny + 1) + i
    }

    fn centre(&self) -> usize {
        self.node(self.ny / 2, self.nz / 2)
    }

    /// Element size `(hy, hz)`.
    fn h(&self) -> (f64, f64) {
        (self.width / self.ny as f64, self.thickness / self.nz as f64)
    }

    /// Assembles, at twist rate `k` and nodal warping `w`, the residual `int B^T tau`, the
    /// tangent `int B^T C B` (only if `tangent`; else 0 x 0), the coupling
    /// `kc = int B^T C dg/dk` (which is also `dT/dw`: `C` is symmetric and the torque's arm
    /// is `dg/dk`), the torque, `dT/dk` at fixed warping, and the trial plastic state.
    #[allow(clippy::type_complexity)]
    fn assemble(
        &self,
        k: f64,
        w: &[f64],
        tangent: bool,
    ) -> (
        DVector<f64>,
        DMatrix<f64>,
        DVector<f64>,
        f64,
        f64,
        Vec<[f64; 2]>,
        usize,
        f64,
    ) {
        let n = w.len();
        let mut r = DVector::zeros(n);
        let m_t = if tangent { n } else { 0 };
        let mut kt = DMatrix::zeros(m_t, m_t);
        let mut kc = DVector::zeros(n);
        let (mut torque, mut dtdk) = (0.0, 0.0);
        let mut gp_new = vec![[0.0; 2]; self.gp_committed.len()];
        let (mut plastic, mut tau_max) = (0usize, 0.0f64);
        let (hy, hz) = self.h();
        let g = self.shear_modulus;
        let det = 0.25 * hy * hz;
        for ej in 0..self.nz {
            for ei in 0..self.ny {
                let nodes = [
                    self.node(ei, ej),
                    self.node(ei + 1, ej),
                    self.node(ei + 1, ej + 1),
                    self.node(ei, ej + 1),
                ];
                let y0 = -0.5 * self.width + ei as f64 * hy;
                let z0 = -0.5 * self.thickness + ej as f64 * hz;
                for (q, (&a, &bq)) in [
                    (GP[0], GP[0]),
                    (GP[1], GP[0]),
                    (GP[1], GP[1]),
                    (GP[0], GP[1]),
                ]
                .iter()
                .map(|(a, b)| (a, b))
                .enumerate()
                {
                    // Shape function derivatives of the bilinear element at (a, b).
                    let dn_da = [-(1.0 - bq), 1.0 - bq, 1.0 + bq, -(1.0 + bq)].map(|v| 0.25 * v);
                    let dn_db = [-(1.0 - a), -(1.0 + a), 1.0 + a, 1.0 - a].map(|v| 0.25 * v);
                    let dy: [f64; 4] = dn_da.map(|v| v * 2.0 / hy);
                    let dz: [f64; 4] = dn_db.map(|v| v * 2.0 / hz);
                    let y = y0 + 0.5 * hy * (1.0 + a);
                    let z = z0 + 0.5 * hz * (1.0 + bq);
                    let (mut wy, mut wz) = (0.0, 0.0);
                    for m in 0..4 {
                        wy += dy[m] * w[nodes[m]];
                        wz += dz[m] * w[nodes[m]];
                    }
                    let strain = [wy - k * z, wz + k * y];
                    let idx = 4 * (ej * self.ny + ei) + q;
                    let gpc = self.gp_committed[idx];
                    let tr = [g * (strain[0] - gpc[0]), g * (strain[1] - gpc[1])];
                    let mag = (tr[0] * tr[0] + tr[1] * tr[1]).sqrt();
                    let (tau, c) = if mag > self.tau_y {
                        plastic += 1;
                        let nv = [tr[0] / mag, tr[1] / mag];
                        let f = g * self.tau_y / mag;
                        let tau = [self.tau_y * nv[0], self.tau_y * nv[1]];
                        gp_new[idx] =
                            [gpc[0] + (tr[0] - tau[0]) / g, gpc[1] + (tr[1] - tau[1]) / g];
                        (
                            tau,
                            [
                                [f * (1.0 - nv[0] * nv[0]), -f * nv[0] * nv[1]],
                                [-f * nv[0] * nv[1], f * (1.0 - nv[1] * nv[1])],
                            ],
                        )
                    } else {
                        gp_new[idx] = gpc;
                        (tr, [[g, 0.0], [0.0, g]])
                    };
                    tau_max = tau_max.max((tau[0] * tau[0] + tau[1] * tau[1]).sqrt());
                    // dg/dk = (-z, y); the torque arm (-z, y) too: T = int (y tau_z - z tau_y).
                    let arm = [-z, y];
                    torque += det * (arm[0] * tau[0] + arm[1] * tau[1]);
                    let c_arm = [
                        c[0][0] * arm[0] + c[0][1] * arm[1],
                        c[1][0] * arm[0] + c[1][1] * arm[1],
                    ];
                    dtdk += det * (arm[0] * c_arm[0] + arm[1] * c_arm[1]);
                    for m in 0..4 {
                        let bm = [dy[m], dz[m]];
                        r[nodes[m]] += det * (bm[0] * tau[0] + bm[1] * tau[1]);
                        kc[nodes[m]] += det * (bm[0] * c_arm[0] + bm[1] * c_arm[1]);
                        if !tangent {
                            continue;
                        }
                        let cb = [
                            c[0][0] * bm[0] + c[0][1] * bm[1],
                            c[1][0] * bm[0] + c[1][1] * bm[1],
                        ];
                        for (p, &np) in nodes.iter().enumerate() {
                            let bp = [dy[p], dz[p]];
                            kt[(np, nodes[m])] += det * (bp[0] * cb[0] + bp[1] * cb[1]);
                        }
                    }
                }
            }
        }
        (r, kt, kc, torque, dtdk, gp_new, plastic, tau_max)
    }

    /// The section's equilibrium at twist rate `k` from the committed state (its plastic
    /// strains; the warping started from the committed one, scaled): Newton-Raphson on the
    /// warping to a residual below `1e-10 tau_y b t` per node. Nothing is committed.
    pub fn trial(&self, k: f64) -> Result<TorsionState, FeError> {
        if !k.is_finite() {
            return Err(FeError::InvalidConfig {
                field: "twist",
                reason: format!("the twist rate must be finite, got {k}"),
            });
        }
        let c = self.centre();
        // The elastic predictor: the committed warping plus the elastic warping of the step.
        let dk = k - self.k_committed;
        let mut w: Vec<f64> = self
            .w_committed
            .iter()
            .zip(&self.w_unit)
            .map(|(wc, wu)| wc + dk * wu)
            .collect();
        // The residual's scale: a yield stress over an element's side, times its area.
        let scale = self.tau_y * self.thickness;
        for it in 0..60 {
            let (r, kt, kc, torque, dtdk, gp, plastic, tau_max) = self.assemble(k, &w, true);
            let mut res = r.clone();
            res[c] = 0.0;
            let norm = res.amax();
            // Hold the centre node: its row and column become the identity.
            let mut kk = kt;
            for i in 0..kk.nrows() {
                kk[(c, i)] = 0.0;
                kk[(i, c)] = 0.0;
            }
            kk[(c, c)] = 1.0;
            // A fully plastic grid point has no stiffness along its stress: a small elastic
            // fraction on the diagonal keeps the matrix definite. It changes the Newton
            // direction only, not the residual, so not the converged state.
            for i in 0..kk.nrows() {
                kk[(i, i)] += 1e-8 * self.shear_modulus;
            }
            let Some(chol) = self.pattern.factor(&kk) else {
                return Err(no_convergence(Phase::Loading, it, norm / scale));
            };
            if norm <= 1e-10 * scale {
                // The condensed stiffness dT/dk = dT/dk|w - dT/dw K^-1 (K w_k), K w_k = kc.
                let mut kc0 = kc;
                kc0[c] = 0.0;
                let x = solve(&chol, &kc0);
                let stiffness = dtdk - kc0.dot(&x);
                return Ok(TorsionState {
                    rate: k,
                    torque,
                    stiffness,
                    plastic_points: plastic,
                    tau_max,
                    w,
                    gp,
                });
            }
            let dw = solve(&chol, &res);
            // Backtracking on the residual: the perfectly plastic tangent can overshoot.
            let mut step = 1.0;
            loop {
                let cand: Vec<f64> = w
                    .iter()
                    .zip(dw.iter())
                    .map(|(wi, d)| wi - step * d)
                    .collect();
                let (rc, ..) = self.assemble(k, &cand, false);
                let mut rc = rc;
                rc[c] = 0.0;
                if rc.amax() < norm || step < 1.0 / 64.0 {
                    w = cand;
                    break;
                }
                step *= 0.5;
            }
        }
        Err(no_convergence(Phase::Loading, 60, f64::NAN))
    }

    /// Commits a trial state of this section.
    pub fn commit(&mut self, s: TorsionState) {
        self.k_committed = s.rate;
        self.w_committed = s.w;
        self.gp_committed = s.gp;
    }

    /// Twists from the committed rate to `k` in `steps` equal increments, committing each
    /// (the plastic flow follows the path); returns the last state.
    pub fn twist_to(&mut self, k: f64, steps: usize) -> Result<TorsionState, FeError> {
        let k0 = self.k_committed;
        let steps = steps.max(1);
        let mut last = None;
        for i in 1..=steps {
            let ki = k0 + (k - k0) * i as f64 / steps as f64;
            let s = self.trial(ki)?;
            self.commit(s.clone());
            last = Some(s);
        }
        last.ok_or(FeError::InvalidConfig {
            field: "twist",
            reason: "no step".into(),
        })
    }

    /// The grid's elastic torsional stiffness `G J` \[N m^2\].
    pub fn elastic_stiffness(&self) -> f64 {
        self.gj
    }

    /// Releases the section: the twist rate at which the torque vanishes, from the committed
    /// state, by chord iterations on `T(k) = 0` with the elastic stiffness `G J` (unloading is
    /// elastic, so one chord step lands; where the residual stresses reverse-yield, the return
    /// map follows and the chord steps converge monotonically); commits it.
    pub fn release(&mut self) -> Result<TorsionState, FeError> {
        let mut s = self.trial(self.k_committed)?;
        for _ in 0..50 {
            if s.torque.abs() <= 1e-10 * self.tau_y * self.width * self.thickness.powi(2) {
                self.commit(s.clone());
                return Ok(s);
            }
            let k = s.rate - s.torque / self.gj;
            s = self.trial(k)?;
        }
        Err(no_convergence(
            Phase::Release,
            50,
            s.torque / (self.tau_y * self.width * self.thickness.powi(2)),
        ))
    }
}

/// One twist of a [`TwistPlant`]: the angles before, loaded and after release \[rad\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistOutcome {
    /// Released twist angle before \[rad\].
    pub x_before: f64,
    /// The input \[rad\].
    pub u: f64,
    /// Twist angle while gripped, `x_before + u` \[rad\].
    pub loaded_angle: f64,
    /// Released twist angle after \[rad\].
    pub x_after: f64,
    /// Torque at the loaded angle \[N m\].
    pub torque: f64,
    /// Gauss points on the yield surface at the loaded angle.
    pub plastic_points: usize,
}

impl TwistOutcome {
    /// The springback `loaded_angle - x_after` \[rad\].
    pub fn springback(&self) -> f64 {
        self.loaded_angle - self.x_after
    }
}

/// The largest twist-angle increment of a [`TwistPlant`]'s loading \[rad\] (4 deg). The
/// released angle converges linearly in the step: a 20-deg twist of the default webbing
/// lands 2.1e-4 deg (0.006 % of its springback) from its 0.25-deg-step value at 4-deg steps,
/// 6.4e-4 deg in one step (`cargo run --release -p fe-plant --example twist_steps`).
pub const TWIST_INCREMENT: f64 = 4.0 * std::f64::consts::PI / 180.0;

/// A webbing twisted about its own axis by a gripper that turns its end by `u` and lets go:
/// uniform (free) Saint-Venant torsion of the free length `L` at the rate `k = theta / L`,
/// its section a [`TorsionSection`] that remembers its plastic strains from twist to twist.
///
/// Small rotations: the twist rate enters the strains linearly, the ends are free to warp and
/// to shorten, so the Wagner stresses of a strip twisted with its ends held axially (the outer
/// fibres' `(k r)^2 / 2`, about 0.3 % strain at 20 deg over the default 6 mm) are not
/// modelled: this is the free-gripper twist.
#[derive(Debug, Clone)]
pub struct TwistPlant {
    section: TorsionSection,
    length: f64,
    bends: usize,
}

impl TwistPlant {
    /// A virgin, untwisted webbing of `config`'s material, uniform width, thickness and length
    /// on an `ny x nz` section grid ([`TwistPlant::default_grid`]; on the default webbing's
    /// 20 x 8 the torsion constant is within 0.5 % and the fully plastic torque within 0.2 %,
    /// `examples/torsion_study.rs`).
    pub fn new(config: &crate::PlantConfig, ny: usize, nz: usize) -> Result<Self, FeError> {
        config.validate()?;
        let crate::WidthProfile::Uniform { width } = config.width else {
            return Err(FeError::InvalidConfig {
                field: "width",
                reason: "the twist plant needs a uniform width".into(),
            });
        };
        Ok(Self {
            section: TorsionSection::new(&config.material, width, config.thickness, ny, nz)?,
            length: config.length,
            bends: 0,
        })
    }

    /// The default section grid of `config`: 8 elements through the thickness and square
    /// elements across the width (an even count, at least 2).
    pub fn default_grid(config: &crate::PlantConfig) -> (usize, usize) {
        let nz = 8;
        let ratio = config.width.min() / config.thickness;
        let half = (0.5 * nz as f64 * ratio).round().max(1.0) as usize;
        ((2 * half).min(256), nz)
    }

    /// The released twist angle \[rad\].
    pub fn angle(&self) -> f64 {
        self.section.rate() * self.length
    }

    /// Twists applied so far.
    pub fn bends(&self) -> usize {
        self.bends
    }

    /// The section.
    pub fn section(&self) -> &TorsionSection {
        &self.section
    }

    /// Twists by `u` from the released angle (in increments of at most [`TWIST_INCREMENT`]),
    /// releases, and checks the result before it returns: the released angle lies between the
    /// start and the loaded angle, the torque is finite. On any error the plant keeps its
    /// state.
    pub fn twist(&mut self, u: f64) -> Result<TwistOutcome, FeError> {
        if !u.is_finite() {
            return Err(FeError::InvalidConfig {
                field: "u",
                reason: format!("the twist must be finite, got {u}"),
            });
        }
        let before = self.section.clone();
        let x0 = self.angle();
        let loaded = x0 + u;
        let out = (|| {
            let steps = (u.abs() / TWIST_INCREMENT).ceil().max(1.0) as usize;
            let s = self.section.twist_to(loaded / self.length, steps)?;
            let r = self.section.release()?;
            Ok::<_, FeError>((s, r))
        })();
        let (s, r) = match out {
            Ok(v) => v,
            Err(e) => {
                self.section = before;
                return Err(e);
            }
        };
        let x = r.rate * self.length;
        let (lo, hi) = if u >= 0.0 { (x0, loaded) } else { (loaded, x0) };
        let slack = 1e-9 * u.abs().max(1e-3);
        if !(x.is_finite() && s.torque.is_finite() && x >= lo - slack && x <= hi + slack) {
            self.section = before;
            return Err(FeError::Invariant {
                check: "released-angle-range",
                phase: Phase::Release,
                detail: format!(
                    "released twist {:.6} deg outside [{:.6}, {:.6}] deg (torque {:e} N m)",
                    x.to_degrees(),
                    lo.to_degrees(),
                    hi.to_degrees(),
                    s.torque
                ),
            });
        }
        self.bends += 1;
        Ok(TwistOutcome {
            x_before: x0,
            u,
            loaded_angle: loaded,
            x_after: x,
            torque: s.torque,
            plastic_points: s.plastic_points,
        })
    }
}
