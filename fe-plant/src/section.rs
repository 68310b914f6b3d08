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

use crate::material::{
    epp_trial, on_yield_surface, plane_strain_trial, uniaxial_trial, FiberState, Material,
    SectionKind,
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
    pub fn elastic_fibers(&self, committed: &[FiberState], eps0: f64, kappa: f64) -> usize {
        committed
            .iter()
            .enumerate()
            .filter(|&(i, &st)| {
                !on_yield_surface(
                    &self.material,
                    self.kind,
                    st,
                    eps0 - self.fiber_height(i) * kappa,
                )
            })
            .count()
    }

    /// Trial evaluation at section strains `(eps0, kappa)` from the committed fiber states.
    /// If `trial` is given, the fibers' trial states are written into it.
    pub fn evaluate(
        &self,
        committed: &[FiberState],
        eps0: f64,
        kappa: f64,
        trial: Option<&mut [FiberState]>,
    ) -> SectionResponse {
        debug_assert_eq!(committed.len(), self.fibers);
        let m = &self.material;
        match (self.kind, trial) {
            // Perfectly plastic (the default): the same law without the hardening terms.
            (SectionKind::Uniaxial, Some(t)) if m.hardening_modulus == 0.0 => {
                self.integrate(committed, eps0, kappa, |st, eps| epp_trial(m, st, eps), t)
            }
            (SectionKind::Uniaxial, Some(t)) => self.integrate(
                committed,
                eps0,
                kappa,
                |st, eps| uniaxial_trial(m, st, eps),
                t,
            ),
            (SectionKind::Uniaxial, None) => self.integrate(
                committed,
                eps0,
                kappa,
                |st, eps| uniaxial_trial(m, st, eps),
                Discard,
            ),
            (SectionKind::PlaneStrain, Some(t)) => self.integrate(
                committed,
                eps0,
                kappa,
                |st, eps| plane_strain_trial(m, st, eps),
                t,
            ),
            (SectionKind::PlaneStrain, None) => self.integrate(
                committed,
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
    fn integrate(
        &self,
        committed: &[FiberState],
        eps0: f64,
        kappa: f64,
        law: impl Fn(FiberState, f64) -> crate::material::FiberResponse,
        mut sink: impl TrialSink,
    ) -> SectionResponse {
        let area = self.width * self.thickness / self.fibers as f64;
        // The layer thickness once per section (the same arithmetic as `fiber_height`).
        let h = self.layer_thickness();
        let mut out = SectionResponse::default();
        for (i, &st) in committed.iter().enumerate() {
            let y = self.height_in_layers(i, h);
            let r = law(st, eps0 - y * kappa);
            let fa = r.stress * area;
            let ka = r.tangent * area;
            out.axial += fa;
            out.moment -= fa * y;
            out.tangent[0][0] += ka;
            out.tangent[0][1] -= ka * y;
            out.tangent[1][1] += ka * y * y;
            sink.put(i, r.state);
        }
        out.tangent[1][0] = out.tangent[0][1];
        out
    }
}

/// Where [`Section::integrate`] puts the fibers' trial states: a slice, or nowhere.
trait TrialSink {
    fn put(&mut self, i: usize, state: FiberState);
}

impl TrialSink for &mut [FiberState] {
    #[inline(always)]
    fn put(&mut self, i: usize, state: FiberState) {
        self[i] = state;
    }
}

/// Discards the trial states (an output-only evaluation).
struct Discard;

impl TrialSink for Discard {
    #[inline(always)]
    fn put(&mut self, _: usize, _: FiberState) {}
}

#[cfg(test)]
mod tests {
    use super::*;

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
