//! Rectangular fiber (layer) section: integrates the fiber law through the thickness.
//!
//! The section of width `b` and thickness `t` is cut into `n` equal layers at heights
//! `y_i = -t/2 + (i + 1/2) t/n` (midpoint rule), each of area `A_i = b t / n`. With the section
//! strains `(eps0, kappa)` each fiber sees `eps_i = eps0 - y_i kappa`, and
//!
//! ```text
//! N = sum_i sigma_i A_i,          M = -sum_i sigma_i y_i A_i,
//! k_s = sum_i Et_i A_i [[1, -y_i], [-y_i, y_i^2]]
//! ```
//!
//! so that an elastic section gives `N = E A eps0`, `M = E I_n kappa` with the layered inertia
//! `I_n = b t^3 / 12 (1 - 1/n^2)`. One routine ([`Section::evaluate`]) serves trial, tangent and
//! output, so they cannot drift apart.

use crate::fibers::{Fibers, FibersMut};
use crate::material::{
    epp_trial, on_yield_surface, plane_strain_trial, uniaxial_trial, FiberState, Material,
    SectionKind, YIELD_TOL,
};

/// Stress resultants and tangent of a section.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SectionResponse {
    /// Axial force `N` \[N\].
    pub axial: f64,
    /// Bending moment `M` [N m].
    pub moment: f64,
    /// Tangent `d(N, M) / d(eps0, kappa)`, row-major.
    pub tangent: [[f64; 2]; 2],
    /// How far the response is affine \[Pa\]: the smallest distance of any fiber's trial
    /// stress from its yield threshold, `min_i | |xi_i| - S (1 + YIELD_TOL) |` with
    /// `xi_i = sigma_tr,i - alpha_i`. A change of the section strains with
    /// `E (|d eps0| + y_max |d kappa|)` below it moves every `xi_i` by less, so no fiber
    /// changes branch (or sign of flow) and the response is `(N, M) + k_s (d eps0, d kappa)`
    /// exactly. Computed by the perfectly plastic uniaxial law only; 0 (never affine) for
    /// every other law.
    pub margin: f64,
    /// Whether every fiber is on its elastic branch (its state unchanged by the evaluation).
    /// Known for the perfectly plastic uniaxial law only; false for every other law.
    pub all_elastic: bool,
    /// With the trial states written: the sum over fibers of their plastic dissipation over
    /// the step \[J/m^3\] (times a fiber's volume, the plastic work), `sum_i w_i` with, for
    /// the uniaxial law, `w_i = (alpha_i + S_i sign(d eps_p,i)) d eps_p,i` between the
    /// committed and the trial state (`S_i` the yield radius there; plane strain:
    /// `S d eps_bar`); 0 when the trial states are not written.
    pub dissipation: f64,
}

impl SectionResponse {
    /// Adds one fiber's force `fa = sigma_i A_i` and stiffness `ka = Et_i A_i` at height `y`:
    /// `N += fa`, `M -= fa y`, `k_s += ka [[1, -y], [-y, y^2]]` (upper triangle).
    #[inline(always)]
    fn add_fiber(&mut self, fa: f64, ka: f64, y: f64) {
        self.axial += fa;
        self.moment -= fa * y;
        self.tangent[0][0] += ka;
        self.tangent[0][1] -= ka * y;
        self.tangent[1][1] += ka * y * y;
    }
}

/// A rectangular layered section at one integration point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// Material of every fiber.
    pub material: Material,
    /// Fiber law.
    pub kind: SectionKind,
    /// Width `b` \[m\].
    pub width: f64,
    /// Thickness `t` \[m\].
    pub thickness: f64,
    /// Number of layers through the thickness.
    pub fibers: usize,
}

impl Section {
    /// Height of fiber `i` above the mid-plane: `y_i = -t/2 + (i + 1/2) t / n`.
    #[inline]
    pub fn fiber_height(&self, i: usize) -> f64 {
        self.height_in_layers(i, self.layer_thickness())
    }

    /// Layer thickness `t / n`.
    fn layer_thickness(&self) -> f64 {
        self.thickness / self.fibers as f64
    }

    /// `y_i` for a given layer thickness `h` (computed once per section in the hot loop).
    #[inline]
    fn height_in_layers(&self, i: usize, h: f64) -> f64 {
        -0.5 * self.thickness + (i as f64 + 0.5) * h
    }

    /// The largest fiber height `y_max = t/2 - t/(2n)` (the outer fibers').
    pub fn outer_fiber_height(&self) -> f64 {
        self.fiber_height(0)
            .abs()
            .max(self.fiber_height(self.fibers - 1).abs())
    }

    /// Elastic bending stiffness of the layered section, `E_eff b t^3/12 (1 - 1/n^2)`.
    pub fn elastic_bending_stiffness(&self) -> f64 {
        let n = self.fibers as f64;
        self.material.effective_modulus(self.kind) * self.width * self.thickness.powi(3) / 12.0
            * (1.0 - 1.0 / (n * n))
    }

    /// Elastic tangent of the layered section, `diag(E_eff b t, E_eff b t^3/12 (1 - 1/n^2))`
    /// (the mid-plane is the centroid, so axial force and moment decouple).
    pub fn elastic_tangent(&self) -> nalgebra::Matrix2<f64> {
        let ea = self.material.effective_modulus(self.kind) * self.width * self.thickness;
        nalgebra::Matrix2::new(ea, 0.0, 0.0, self.elastic_bending_stiffness())
    }

    /// Number of fibers strictly inside their yield surface at the committed fiber states and
    /// section strains `(eps0, kappa)`: zero means the section yields through its whole
    /// thickness and, without hardening, has no tangent left.
    pub fn elastic_fibers(&self, committed: Fibers<'_>, eps0: f64, kappa: f64) -> usize {
        (0..committed.len())
            .filter(|&i| {
                !on_yield_surface(
                    &self.material,
                    self.kind,
                    committed.get(i),
                    eps0 - self.fiber_height(i) * kappa,
                )
            })
            .count()
    }

    /// Trial evaluation at section strains `(eps0, kappa)` from the committed fiber states.
    /// If `trial` is given, the fibers' trial states are written into it. Fiber by fiber, for
    /// states held one struct per fiber: the reference [`Section::evaluate_fibers`] is tested
    /// against (the same trial states, the resultants to rounding).
    pub fn evaluate(
        &self,
        committed: &[FiberState],
        eps0: f64,
        kappa: f64,
        trial: Option<&mut [FiberState]>,
    ) -> SectionResponse {
        debug_assert_eq!(committed.len(), self.fibers);
        self.by_fiber(|i| committed[i], eps0, kappa, trial)
    }

    /// [`Section::evaluate`] on fiber states held field by field ([`Fibers`]), the layout of
    /// the plant's mesh: the perfectly plastic uniaxial law (the default) runs on the CPU's
    /// widest vectors, chosen at run time, with the same answer on every instruction set;
    /// every other law runs fiber by fiber.
    pub fn evaluate_fibers(
        &self,
        committed: Fibers<'_>,
        eps0: f64,
        kappa: f64,
        trial: Option<FibersMut<'_>>,
    ) -> SectionResponse {
        debug_assert_eq!(committed.len(), self.fibers);
        if self.kind == SectionKind::Uniaxial && self.material.hardening_modulus == 0.0 {
            return self.integrate_epp_on(simd_arch(), committed, eps0, kappa, trial);
        }
        self.by_fiber(|i| committed.get(i), eps0, kappa, trial)
    }

    /// The section's fiber law, fiber by fiber, on the committed states `committed(i)`, the
    /// trial states into `trial` if given.
    #[inline(always)]
    fn by_fiber(
        &self,
        committed: impl Fn(usize) -> FiberState,
        eps0: f64,
        kappa: f64,
        trial: Option<impl TrialSink>,
    ) -> SectionResponse {
        let m = &self.material;
        let get = committed;
        match (self.kind, trial) {
            // Perfectly plastic (the default): the same law without the hardening terms.
            (SectionKind::Uniaxial, Some(t)) if m.hardening_modulus == 0.0 => {
                self.integrate(get, eps0, kappa, |st, eps| epp_trial(m, st, eps), t)
            }
            (SectionKind::Uniaxial, Some(t)) => {
                self.integrate(get, eps0, kappa, |st, eps| uniaxial_trial(m, st, eps), t)
            }
            (SectionKind::Uniaxial, None) => self.integrate(
                get,
                eps0,
                kappa,
                |st, eps| uniaxial_trial(m, st, eps),
                Discard,
            ),
            (SectionKind::PlaneStrain, Some(t)) => self.integrate(
                get,
                eps0,
                kappa,
                |st, eps| plane_strain_trial(m, st, eps),
                t,
            ),
            (SectionKind::PlaneStrain, None) => self.integrate(
                get,
                eps0,
                kappa,
                |st, eps| plane_strain_trial(m, st, eps),
                Discard,
            ),
        }
    }

    /// The fiber integration of [`Section::evaluate`] for one fiber law, monomorphised so that
    /// the law is inlined into the loop: `N = sum sigma_i A_i`, `M = -sum sigma_i y_i A_i`,
    /// `k_s = sum Et_i A_i [[1, -y_i], [-y_i, y_i^2]]`.
    #[inline(always)]
    fn integrate<S: TrialSink>(
        &self,
        committed: impl Fn(usize) -> FiberState,
        eps0: f64,
        kappa: f64,
        law: impl Fn(FiberState, f64) -> crate::material::FiberResponse,
        mut sink: S,
    ) -> SectionResponse {
        let area = self.width * self.thickness / self.fibers as f64;
        // The layer thickness once per section (the same arithmetic as `fiber_height`).
        let h = self.layer_thickness();
        let mut out = SectionResponse::default();
        for i in 0..self.fibers {
            let st = committed(i);
            let y = self.height_in_layers(i, h);
            let r = law(st, eps0 - y * kappa);
            out.add_fiber(r.stress * area, r.tangent * area, y);
            if S::WRITES {
                out.dissipation +=
                    crate::material::fiber_dissipation(&self.material, self.kind, st, r.state);
            }
            sink.put(i, r.state);
        }
        out.tangent[1][0] = out.tangent[0][1];
        out
    }
}

impl Section {
    /// [`Section::integrate`] for the perfectly plastic uniaxial law ([`epp_trial`]) on
    /// fibers held field by field, the plant's inner loop, on the instruction set `isa`
    /// ([`EppSection`]).
    fn integrate_epp_on(
        &self,
        isa: impl Isa,
        committed: Fibers<'_>,
        eps0: f64,
        kappa: f64,
        trial: Option<FibersMut<'_>>,
    ) -> SectionResponse {
        isa.run(EppSection {
            section: self,
            committed,
            eps0,
            kappa,
            trial,
        })
    }
}

/// The instruction set the section runs on, detected once: AVX2 (4 lanes) where the CPU has
/// it, else one lane at a time; off x86, pulp's run-time choice (at most 2 `f64` lanes).
/// Wider vectors (AVX-512) are not used: the resultants' [`SUM_LANES`] partial sums fill one
/// AVX2 vector, and the answer must not depend on the machine.
#[derive(Debug, Clone, Copy)]
enum SectionIsa {
    #[cfg(target_arch = "x86_64")]
    Avx2(pulp::x86::V3),
    #[cfg(not(target_arch = "x86_64"))]
    Native(pulp::Arch),
    Scalar,
}

fn simd_arch() -> SectionIsa {
    static ARCH: std::sync::OnceLock<SectionIsa> = std::sync::OnceLock::new();
    *ARCH.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = pulp::x86::V3::try_new() {
            return SectionIsa::Avx2(v3);
        }
        #[cfg(not(target_arch = "x86_64"))]
        return SectionIsa::Native(pulp::Arch::new());
        #[allow(unreachable_code)]
        SectionIsa::Scalar
    })
}

/// An instruction set to run [`EppSection`] on: [`simd_arch`]'s choice, or one lane at a time.
trait Isa: Copy {
    fn run(self, op: EppSection<'_, '_>) -> SectionResponse;
}

impl Isa for SectionIsa {
    #[inline(always)]
    fn run(self, op: EppSection<'_, '_>) -> SectionResponse {
        match self {
            #[cfg(target_arch = "x86_64")]
            SectionIsa::Avx2(v3) => pulp::Simd::vectorize(v3, op),
            #[cfg(not(target_arch = "x86_64"))]
            SectionIsa::Native(arch) => arch.dispatch(op),
            SectionIsa::Scalar => pulp::Simd::vectorize(pulp::Scalar::new(), op),
        }
    }
}

impl Isa for pulp::Scalar {
    #[inline(always)]
    fn run(self, op: EppSection<'_, '_>) -> SectionResponse {
        pulp::Simd::vectorize(self, op)
    }
}

/// AVX2 + FMA, 4 lanes, for the tests whatever the CPU's choice.
#[cfg(all(test, target_arch = "x86_64"))]
impl Isa for pulp::x86::V3 {
    #[inline(always)]
    fn run(self, op: EppSection<'_, '_>) -> SectionResponse {
        pulp::Simd::vectorize(self, op)
    }
}

/// Lane indices `0, 1, ...` (the widest vector used has 4 `f64` lanes).
const IOTA: [f64; SUM_LANES] = [0.0, 1.0, 2.0, 3.0];

/// Partial sums of [`EppSection`]'s resultants: a multiple of every lane count used, so that
/// the sums, and the section's answer, are the same on every instruction set.
const SUM_LANES: usize = 4;

/// One section of [`Section::integrate_epp_on`]: every fiber's return map on whole vectors
/// (the elastic and the plastic answer are both computed and one selected, so no yield kink
/// costs a branch), the law of [`epp_trial`] lane by lane:
/// `sigma_tr = E (eps0 - y kappa - ep)`, `xi = sigma_tr - back`; elastic if
/// `|xi| <= S (1 + YIELD_TOL)`, else `dg = (|xi| - S) / E`, `sigma = back + S sign(xi)`,
/// `ep += dg sign(xi)`, `py = 0`, `bar += dg`, each lane the scalar law's operations in its
/// order without fused multiply-adds (`S sign(xi)` is `S` with the sign bit of `xi`, the same
/// bits; the trial states are [`epp_trial`]'s bit for bit). The
/// resultants are `A sum_i (sigma_i, sigma_i y_i)` and `E A sum_i m_i (1, y_i, y_i^2)` with
/// `m_i = 1` for an elastic fiber and 0 for a flowing one (equal layers, `A = b t / n`), each
/// sum over the first `4 floor(n / 4)` fibers in [`SUM_LANES`] partial sums (fiber `i` into
/// sum `i mod 4`, combined pairwise in one fixed order), then over the last `n mod 4` fibers
/// one at a time with [`epp_trial`] itself: the same answer on every instruction set and lane
/// count (tests), equal to the fiber-by-fiber sum to rounding.
struct EppSection<'s, 'f> {
    section: &'s Section,
    committed: Fibers<'f>,
    eps0: f64,
    kappa: f64,
    trial: Option<FibersMut<'f>>,
}

impl pulp::WithSimd for EppSection<'_, '_> {
    type Output = SectionResponse;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> SectionResponse {
        // Two loops: without trial states to write, the return map's plastic increment and
        // every store drop out.
        if self.trial.is_some() {
            self.run::<S, true>(simd)
        } else {
            self.run::<S, false>(simd)
        }
    }
}

impl EppSection<'_, '_> {
    /// The loop of [`EppSection`], writing the trial states if `WRITE`.
    #[inline(always)]
    fn run<S: pulp::Simd, const WRITE: bool>(self, simd: S) -> SectionResponse {
        let lanes = S::F64_LANES;
        if lanes > SUM_LANES {
            // Wider than the partial sums (never chosen by `simd_arch`): one lane at a time.
            return pulp::Simd::vectorize(pulp::Scalar::new(), self);
        }
        let sec = self.section;
        let m = &sec.material;
        let h = sec.layer_thickness();
        let area = sec.width * sec.thickness / sec.fibers as f64;
        let splat = |v: f64| simd.splat_f64s(v);
        let (e, s, radius) = (
            splat(m.youngs_modulus),
            splat(m.yield_stress),
            splat(m.yield_stress * (1.0 + YIELD_TOL)),
        );
        let (eps0, kappa) = (splat(self.eps0), splat(self.kappa));
        let (zero, one, nan, sign_bit) = (splat(0.0), splat(1.0), splat(f64::NAN), splat(-0.0));
        let (half, lh, bottom, step) = (
            splat(0.5),
            splat(h),
            splat(-0.5 * sec.thickness),
            splat(lanes as f64),
        );
        let c = self.committed;
        let (ep_v, _) = S::as_simd_f64s(c.eps_p_x);
        let (py_v, _) = S::as_simd_f64s(c.eps_p_y);
        let (back_v, _) = S::as_simd_f64s(c.back_stress);
        let (bar_v, _) = S::as_simd_f64s(c.eps_bar);
        let mut trial = self.trial;
        // The five sums in SUM_LANES partial sums: fiber i joins partial sum i mod SUM_LANES,
        // held as `per` vectors of `lanes` lanes each.
        let per = SUM_LANES / lanes;
        let mut acc = [[zero; SUM_LANES]; 5];
        // With trial states: each flowing fiber's dissipation, `(alpha + S sign(dx)) dx` with
        // `dx` the change of its plastic strain as stored (0 for the others), in the same
        // partial sums.
        let mut work = [zero; SUM_LANES];
        let mut margin = splat(f64::INFINITY);
        let blocks = sec.fibers / SUM_LANES;
        // The whole vectors, sliced once (no bounds check in the loop); lanes <= SUM_LANES, so
        // IOTA's first `lanes` entries are one whole vector.
        let nvec = blocks * per;
        let (ep_v, back_v) = (&ep_v[..nvec], &back_v[..nvec]);
        let (py_v, bar_v) = (&py_v[..nvec], &bar_v[..nvec]);
        let mut idx = S::as_simd_f64s(&IOTA[..lanes]).0[0];
        {
            let mut out = trial.as_mut().filter(|_| WRITE).map(|t| {
                (
                    &mut S::as_mut_simd_f64s(t.eps_p_x).0[..nvec],
                    &mut S::as_mut_simd_f64s(t.eps_p_y).0[..nvec],
                    &mut S::as_mut_simd_f64s(t.eps_bar).0[..nvec],
                )
            });
            // Block by block, the `per` vectors of a block unrolled: every partial sum's index
            // is then a constant, so the sums live in registers.
            for (blk, (eps_p, back)) in ep_v
                .chunks_exact(per)
                .zip(back_v.chunks_exact(per))
                .enumerate()
            {
                for k in 0..per {
                    let (ep, back) = (eps_p[k], back[k]);
                    // y_i = -t/2 + (i + 1/2) h, as `Section::height_in_layers`.
                    let y = simd.add_f64s(bottom, simd.mul_f64s(simd.add_f64s(idx, half), lh));
                    idx = simd.add_f64s(idx, step);
                    let sigma = simd.mul_f64s(
                        e,
                        simd.sub_f64s(simd.sub_f64s(eps0, simd.mul_f64s(y, kappa)), ep),
                    );
                    let xi = simd.sub_f64s(sigma, back);
                    let abs = simd.abs_f64s(xi);
                    // Flowing: outside the surface (false for NaN, whose trial stress is kept).
                    let plastic = simd.greater_than_f64s(abs, radius);
                    // alpha + S sign(xi), with S's sign taken from xi's sign bit (S > 0).
                    let stress = simd.select_f64s(
                        plastic,
                        simd.add_f64s(back, simd.or_f64s(simd.and_f64s(xi, sign_bit), s)),
                        sigma,
                    );
                    let elastic = simd.select_f64s(plastic, zero, one);
                    let ey = simd.mul_f64s(elastic, y);
                    margin = simd.min_f64s(simd.abs_f64s(simd.sub_f64s(abs, radius)), margin);
                    for (a, v) in acc.iter_mut().zip([
                        stress,
                        simd.mul_f64s(stress, y),
                        elastic,
                        ey,
                        simd.mul_f64s(ey, y),
                    ]) {
                        a[k] = simd.add_f64s(a[k], v);
                    }
                    if let Some((t_ep, t_py, t_bar)) = out.as_mut() {
                        let j = blk * per + k;
                        let elastic = simd.less_than_or_equal_f64s(abs, radius);
                        // sign(xi) as `f64::signum`: +-1 by the sign bit, NaN for NaN.
                        let sign = simd.select_f64s(
                            simd.equal_f64s(xi, xi),
                            simd.or_f64s(simd.and_f64s(xi, sign_bit), one),
                            nan,
                        );
                        let d_gamma = simd.div_f64s(simd.sub_f64s(abs, s), e);
                        let new_ep = simd.select_f64s(
                            elastic,
                            ep,
                            simd.add_f64s(ep, simd.mul_f64s(d_gamma, sign)),
                        );
                        t_ep[j] = new_ep;
                        let dx = simd.sub_f64s(new_ep, ep);
                        let w = simd.mul_f64s(
                            simd.add_f64s(back, simd.or_f64s(simd.and_f64s(dx, sign_bit), s)),
                            dx,
                        );
                        work[k] = simd.add_f64s(work[k], w);
                        t_py[j] = simd.select_f64s(elastic, py_v[j], zero);
                        t_bar[j] =
                            simd.select_f64s(elastic, bar_v[j], simd.add_f64s(bar_v[j], d_gamma));
                    }
                }
            }
        }
        // The partial sums in one fixed order, whatever the lane count.
        let mut totals = [0.0f64; 5];
        for (t, a) in totals.iter_mut().zip(&acc) {
            let mut p = [0.0f64; SUM_LANES];
            for (k, v) in a[..per].iter().enumerate() {
                S::as_mut_simd_f64s(&mut p[k * lanes..(k + 1) * lanes]).0[0] = *v;
            }
            *t = (p[0] + p[1]) + (p[2] + p[3]);
        }
        let mut dissipation = {
            let mut p = [0.0f64; SUM_LANES];
            for (k, v) in work[..per].iter().enumerate() {
                S::as_mut_simd_f64s(&mut p[k * lanes..(k + 1) * lanes]).0[0] = *v;
            }
            (p[0] + p[1]) + (p[2] + p[3])
        };
        // The minimum is exact, so its order does not matter.
        let mut margin = simd.reduce_min_f64s(margin);
        let radius_s = m.yield_stress * (1.0 + YIELD_TOL);
        // The fibers after the last whole block, one at a time.
        for i in blocks * SUM_LANES..sec.fibers {
            let y = sec.height_in_layers(i, h);
            let eps = self.eps0 - y * self.kappa;
            let st = c.get(i);
            let xi = m.youngs_modulus * (eps - st.eps_p_x) - st.back_stress;
            margin = margin.min((xi.abs() - radius_s).abs());
            let r = epp_trial(m, st, eps);
            let elastic = if r.tangent == 0.0 { 0.0 } else { 1.0 };
            totals[0] += r.stress;
            totals[1] += r.stress * y;
            totals[2] += elastic;
            totals[3] += elastic * y;
            totals[4] += elastic * y * y;
            if let Some(t) = trial.as_mut() {
                dissipation +=
                    crate::material::fiber_dissipation(m, SectionKind::Uniaxial, st, r.state);
                t.set(i, r.state);
            }
        }
        if let Some(t) = trial.as_mut() {
            t.back_stress.copy_from_slice(c.back_stress);
        }
        let e_area = m.youngs_modulus * area;
        let mut out = SectionResponse {
            axial: area * totals[0],
            moment: -(area * totals[1]),
            tangent: [
                [e_area * totals[2], -(e_area * totals[3])],
                [0.0, e_area * totals[4]],
            ],
            margin: 0.0,
            // The elastic fibers' count is a sum of ones, exact.
            all_elastic: totals[2] == sec.fibers as f64,
            dissipation: if WRITE { dissipation } else { 0.0 },
        };
        out.tangent[1][0] = out.tangent[0][1];
        // A non-finite response is never extended.
        if out.axial.is_finite() && out.moment.is_finite() {
            out.margin = margin;
        }
        out
    }
}

/// Where [`Section::integrate`] puts the fibers' trial states: a slice, or nowhere.
trait TrialSink {
    /// Whether the states are kept (and the step's dissipation is wanted).
    const WRITES: bool = true;
    fn put(&mut self, i: usize, state: FiberState);
}

impl TrialSink for &mut [FiberState] {
    #[inline(always)]
    fn put(&mut self, i: usize, state: FiberState) {
        self[i] = state;
    }
}

impl TrialSink for FibersMut<'_> {
    #[inline(always)]
    fn put(&mut self, i: usize, state: FiberState) {
        self.set(i, state);
    }
}

/// Discards the trial states (an output-only evaluation).
struct Discard;

impl TrialSink for Discard {
    const WRITES: bool = false;
    #[inline(always)]
    fn put(&mut self, _: usize, _: FiberState) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fibers::FiberStates;

    fn section(kind: SectionKind, fibers: usize) -> Section {
        Section {
            material: Material::AL6061,
            kind,
            width: 2.5e-3,
            thickness: 1.0e-3,
            fibers,
        }
    }

    #[test]
    fn elastic_section_works() {
        let s = section(SectionKind::Uniaxial, 20);
        let st = vec![FiberState::default(); 20];
        let kappa = 1e-3;
        let r = s.evaluate(&st, 0.0, kappa, None);
        assert!((r.moment - s.elastic_bending_stiffness() * kappa).abs() < 1e-12 * r.moment.abs());
        assert!(r.axial.abs() < 1e-12);
        let ea = Material::AL6061.youngs_modulus * 2.5e-6;
        assert!((r.tangent[0][0] - ea).abs() < 1e-9 * ea);
    }

    #[test]
    fn vector_sections_are_the_fiber_by_fiber_sum() {
        // The plant's section (fibers field by field, the perfectly plastic law on whole
        // vectors of this CPU's widest instruction set, and one lane at a time): the same bits
        // on both, the fiber-by-fiber routine's trial states bit for bit and its resultants to
        // rounding. Committed states from random plastic histories
        // (a share of fibers left on the yield surface, where the tolerance decides), section
        // strains from elastic to far past yield, fiber counts below, at and above the chunk.
        let mut uniform = crate::test_util::uniform(0x2545_f491_4f6c_dd1d);
        let m = Material::AL6061;
        let e_y = m.yield_stress / m.youngs_modulus;
        for fibers in [2, 7, 24, 32, 33, 97] {
            let s = section(SectionKind::Uniaxial, fibers);
            let k_y = 2.0 * e_y / s.thickness;
            for _ in 0..300 {
                let committed: Vec<FiberState> = (0..fibers)
                    .map(|_| {
                        let eps_p_x = 3.0 * e_y * uniform();
                        let st = FiberState {
                            eps_p_x,
                            eps_bar: eps_p_x.abs() * (1.0 + uniform().abs()),
                            ..FiberState::default()
                        };
                        if uniform() > 0.6 {
                            st
                        } else {
                            let to_surface = m.yield_stress * uniform().signum() / m.youngs_modulus;
                            epp_trial(&m, st, eps_p_x + to_surface).state
                        }
                    })
                    .collect();
                let soa = FiberStates::from_states(&committed);
                let eps0 = 2.0 * e_y * uniform();
                let kappa = 6.0 * k_y * uniform();
                let mut want = committed.clone();
                let r_want = s.evaluate(&committed, eps0, kappa, Some(&mut want));
                let mut simd = FiberStates::new(fibers);
                let mut lane = FiberStates::new(fibers);
                let r_simd = s.evaluate_fibers(soa.all(), eps0, kappa, Some(simd.all_mut()));
                let r_lane = s.integrate_epp_on(
                    pulp::Scalar::new(),
                    soa.all(),
                    eps0,
                    kappa,
                    Some(lane.all_mut()),
                );
                let r_none = s.evaluate_fibers(soa.all(), eps0, kappa, None);
                let r_lane_none =
                    s.integrate_epp_on(pulp::Scalar::new(), soa.all(), eps0, kappa, None);
                let bits = |r: &SectionResponse| {
                    [
                        r.axial,
                        r.moment,
                        r.tangent[0][0],
                        r.tangent[0][1],
                        r.tangent[1][0],
                        r.tangent[1][1],
                    ]
                    .map(f64::to_bits)
                };
                // Every instruction set, and the output-only call, give the same bits.
                assert_eq!(bits(&r_simd), bits(&r_lane), "{fibers} fibers");
                #[cfg(target_arch = "x86_64")]
                if let Some(v3) = pulp::x86::V3::try_new() {
                    let mut avx2 = FiberStates::new(fibers);
                    let r = s.integrate_epp_on(v3, soa.all(), eps0, kappa, Some(avx2.all_mut()));
                    assert_eq!(bits(&r), bits(&r_simd), "{fibers} fibers, AVX2");
                    assert_eq!(r.dissipation.to_bits(), r_simd.dissipation.to_bits());
                    assert_eq!(avx2, simd);
                }
                assert_eq!(bits(&r_simd), bits(&r_none), "{fibers} fibers");
                assert_eq!(bits(&r_lane), bits(&r_lane_none), "{fibers} fibers");
                // The fiber-by-fiber sum, to the rounding of two orders of summation:
                // (n - 1) eps times the sum of the terms' magnitudes, each.
                let area = s.width * s.thickness / fibers as f64;
                let mut mag = [0.0f64; 4];
                for (i, &st) in committed.iter().enumerate() {
                    let y = s.fiber_height(i);
                    let f = epp_trial(&m, st, eps0 - y * kappa);
                    let (fa, ka) = (f.stress * area, f.tangent * area);
                    for (g, v) in mag.iter_mut().zip([fa, fa * y, ka * y, ka * y * y]) {
                        *g += v.abs();
                    }
                }
                let tol = |g: f64| 2.0 * fibers as f64 * f64::EPSILON * g;
                let pairs = [
                    (r_simd.axial, r_want.axial, mag[0]),
                    (r_simd.moment, r_want.moment, mag[1]),
                    (
                        r_simd.tangent[0][0],
                        r_want.tangent[0][0],
                        s.elastic_tangent()[(0, 0)],
                    ),
                    (r_simd.tangent[0][1], r_want.tangent[0][1], mag[2]),
                    (r_simd.tangent[1][1], r_want.tangent[1][1], mag[3]),
                ];
                for (k, (got, want, g)) in pairs.into_iter().enumerate() {
                    assert!(
                        (got - want).abs() <= tol(g),
                        "{fibers} fibers, resultant {k}: {got:e} vs {want:e}"
                    );
                }
                assert_eq!(
                    r_simd.tangent[1][0].to_bits(),
                    r_simd.tangent[0][1].to_bits()
                );
                // The step's dissipation: the same bits on every instruction set, 0 without
                // trial states, and the sum of each fiber's (the fiber-by-fiber routine's, and
                // `fiber_dissipation` between the committed and the trial states) to rounding.
                assert_eq!(r_simd.dissipation.to_bits(), r_lane.dissipation.to_bits());
                assert_eq!((r_none.dissipation, r_lane_none.dissipation), (0.0, 0.0));
                let w: Vec<f64> = committed
                    .iter()
                    .zip(&want)
                    .map(|(&a, &b)| crate::material::fiber_dissipation(&m, s.kind, a, b))
                    .collect();
                let sum: f64 = w.iter().sum();
                let size: f64 = w.iter().map(|x| x.abs()).sum();
                assert!(
                    (r_simd.dissipation - sum).abs() <= tol(size),
                    "{fibers} fibers: dissipation {:e} vs {sum:e}",
                    r_simd.dissipation
                );
                assert!((r_want.dissipation - sum).abs() <= tol(size));
                let want = FiberStates::from_states(&want);
                assert_eq!(simd, want);
                assert_eq!(lane, want);
            }
        }
    }

    #[test]
    fn the_response_is_affine_within_the_margin_and_not_beyond() {
        // Random plastic histories (a share of fibers on the yield surface) and section
        // strains from elastic to far past yield. Within the margin (|d eps0| + y_max |d kappa|
        // below margin / E, in a random direction) no fiber changes branch: the tangent is the
        // same bits and the resultants are the affine extension to rounding. Beyond it by
        // 1e-6 along eps0 towards the closest fiber's threshold, that fiber changes branch and
        // the tangent changes: the margin is the distance, not a bound below it.
        let mut uniform = crate::test_util::uniform(0x9e37_79b9_7f4a_7c15);
        let m = Material::AL6061;
        let e_y = m.yield_stress / m.youngs_modulus;
        let radius = m.yield_stress * (1.0 + YIELD_TOL);
        let (mut affine, mut beyond) = (0, 0);
        for fibers in [7, 24, 33] {
            let s = section(SectionKind::Uniaxial, fibers);
            let y_max = s.outer_fiber_height();
            let k_y = 2.0 * e_y / s.thickness;
            for _ in 0..300 {
                let committed: Vec<FiberState> = (0..fibers)
                    .map(|_| {
                        let st = FiberState {
                            eps_p_x: 3.0 * e_y * uniform(),
                            ..FiberState::default()
                        };
                        if uniform() > 0.5 {
                            st
                        } else {
                            let to_surface = m.yield_stress * uniform().signum() / m.youngs_modulus;
                            epp_trial(&m, st, st.eps_p_x + to_surface).state
                        }
                    })
                    .collect();
                let soa = FiberStates::from_states(&committed);
                let (eps0, kappa) = (2.0 * e_y * uniform(), 6.0 * k_y * uniform());
                let r = s.evaluate_fibers(soa.all(), eps0, kappa, None);
                assert!(r.margin >= 0.0 && r.margin.is_finite());
                // The closest fiber, by the law's own arithmetic.
                let xi = |i: usize, e0: f64| {
                    let eps = e0 - s.fiber_height(i) * kappa;
                    m.youngs_modulus * (eps - committed[i].eps_p_x) - committed[i].back_stress
                };
                let (closest, d_min) = (0..fibers)
                    .map(|i| (i, (xi(i, eps0).abs() - radius).abs()))
                    .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
                assert_eq!(d_min, r.margin);
                let reach = r.margin / m.youngs_modulus * (1.0 - 1e-6);
                if reach > 1e-9 * e_y {
                    affine += 1;
                    let (a, b) = (uniform(), uniform());
                    let norm = a.abs() + y_max * b.abs() * k_y / e_y;
                    let (d0, d1) = (reach * a / norm, reach * b * k_y / e_y / norm);
                    let q = s.evaluate_fibers(soa.all(), eps0 + d0, kappa + d1, None);
                    assert_eq!(q.tangent, r.tangent);
                    let n = r.axial + r.tangent[0][0] * d0 + r.tangent[0][1] * d1;
                    let mm = r.moment + r.tangent[1][0] * d0 + r.tangent[1][1] * d1;
                    let scale = s.width * s.thickness * m.yield_stress;
                    assert!((q.axial - n).abs() <= 1e-12 * scale, "{} vs {n}", q.axial);
                    assert!((q.moment - mm).abs() <= 1e-12 * scale * s.thickness);
                }
                if r.margin > 1e-6 * m.yield_stress {
                    beyond += 1;
                    let x0 = xi(closest, eps0);
                    // Towards the threshold: outwards if inside it, inwards if beyond.
                    let towards = if x0.abs() < radius {
                        x0.signum()
                    } else {
                        -x0.signum()
                    };
                    let d0 = towards * r.margin / m.youngs_modulus * (1.0 + 1e-6);
                    let q = s.evaluate_fibers(soa.all(), eps0 + d0, kappa, None);
                    assert_ne!(q.tangent, r.tangent, "the closest fiber changes branch");
                }
            }
        }
        assert!(
            affine > 300 && beyond > 300,
            "{affine} affine, {beyond} beyond"
        );
    }

    #[test]
    fn section_tangent_matches_finite_differences() {
        for kind in [SectionKind::Uniaxial, SectionKind::PlaneStrain] {
            let s = section(kind, 16);
            let zero = vec![FiberState::default(); 16];
            let mut st = zero.clone();
            // Committed state after a plastic excursion with some axial strain.
            s.evaluate(&zero, 2e-4, 30.0, Some(&mut st));
            for &(e0, k) in &[(1e-4, 12.3), (-3e-4, -7.1), (5e-5, 41.0)] {
                let r = s.evaluate(&st, e0, k, None);
                let he = 1e-10;
                let hk = 1e-5;
                let f = |a: f64, b: f64| {
                    let q = s.evaluate(&st, a, b, None);
                    [q.axial, q.moment]
                };
                let de = {
                    let (p, m) = (f(e0 + he, k), f(e0 - he, k));
                    [(p[0] - m[0]) / (2.0 * he), (p[1] - m[1]) / (2.0 * he)]
                };
                let dk = {
                    let (p, m) = (f(e0, k + hk), f(e0, k - hk));
                    [(p[0] - m[0]) / (2.0 * hk), (p[1] - m[1]) / (2.0 * hk)]
                };
                let ea = r.tangent[0][0].abs().max(1.0);
                assert!((r.tangent[0][0] - de[0]).abs() < 1e-4 * ea, "{kind:?}");
                assert!(
                    (r.tangent[1][0] - de[1]).abs() < 1e-4 * ea * 1e-3,
                    "{kind:?}"
                );
                let ei = s.elastic_bending_stiffness();
                assert!(
                    (r.tangent[0][1] - dk[0]).abs() < 1e-4 * ei * 1e3,
                    "{kind:?}"
                );
                assert!((r.tangent[1][1] - dk[1]).abs() < 1e-4 * ei, "{kind:?}");
            }
        }
    }
}
