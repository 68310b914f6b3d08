//! Fiber laws: elastic-perfectly plastic J2 plasticity for one fiber of the section.
//!
//! A fiber sees one total axial strain `eps` (along the beam). Each law is a *pure* trial
//! function: from the committed state and a total strain it returns the stress, the algorithmic
//! (consistent) tangent `d sigma / d eps` and the trial state. Nothing is mutated; the caller
//! commits the trial state only once the whole load increment has converged, and reverting is
//! dropping the trial (the OpenSees trial/commit discipline, without hidden mutable state).
//!
//! Two variants, chosen by [`SectionKind`]:
//!
//! * **uniaxial** (narrow strip, `sigma_y = sigma_z = 0`): `sigma = E (eps - eps_p)`,
//!   `|sigma| <= S`; the return map is exact for a monotone strain path within a step.
//! * **plane strain** (wide webbing, `eps_y = 0` across the width, `sigma_z = 0` through the
//!   thickness): von Mises `sigma_x^2 - sigma_x sigma_y + sigma_y^2 <= S^2` in the 2-D stress
//!   space `(sigma_x, sigma_y)`, backward-Euler radial return (Simo & Hughes, *Computational
//!   Inelasticity*, sec. 3.4, plane-stress return written in the eigenbasis shared by the
//!   elastic matrix and the projection `P`).

use serde::{Deserialize, Serialize};

/// Which fiber law the section uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SectionKind {
    /// Narrow strip: uniaxial stress in every fiber (the default; Gardiner's assumption).
    #[default]
    Uniaxial,
    /// Wide webbing: `eps_y = 0` across the width, 2-D J2 return map at every fiber.
    PlaneStrain,
}

impl std::str::FromStr for SectionKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "uniaxial" => Ok(Self::Uniaxial),
            "plane-strain" => Ok(Self::PlaneStrain),
            other => Err(format!(
                "unknown section kind '{other}' (expected 'uniaxial' or 'plane-strain')"
            )),
        }
    }
}

/// How linear hardening moves the yield surface (uniaxial section).
///
/// With the plastic modulus `H` (`d sigma / d eps_p` in monotone flow; the tangent modulus is
/// `E H / (E + H)`), a fraction `beta` of it grows the elastic range's radius with the
/// accumulated plastic strain and the rest shifts its centre (the back stress):
/// `|sigma - alpha| <= S + beta H eps_bar`, `d alpha = (1 - beta) H d eps_p`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Hardening {
    /// `beta = 1`: the elastic range grows; a reverse bend yields at minus the largest stress.
    #[default]
    Isotropic,
    /// `beta = 0`: the elastic range keeps its width `2 S` and moves (Bauschinger effect).
    Kinematic,
    /// `beta = 1/2`: half of each.
    Mixed,
}

impl Hardening {
    /// The isotropic fraction `beta`.
    pub fn isotropic_fraction(self) -> f64 {
        match self {
            Hardening::Isotropic => 1.0,
            Hardening::Kinematic => 0.0,
            Hardening::Mixed => 0.5,
        }
    }
}

impl std::str::FromStr for Hardening {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "isotropic" => Ok(Self::Isotropic),
            "kinematic" => Ok(Self::Kinematic),
            "mixed" => Ok(Self::Mixed),
            other => Err(format!(
                "unknown hardening '{other}' (expected isotropic, kinematic or mixed)"
            )),
        }
    }
}

/// Isotropic elastic-plastic material constants (SI: Pa): elastic-perfectly plastic by
/// default, with optional linear hardening.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Young's modulus `E` \[Pa\].
    pub youngs_modulus: f64,
    /// Poisson's ratio `nu` [-].
    pub poisson: f64,
    /// Uniaxial yield stress `S` \[Pa\].
    pub yield_stress: f64,
    /// Plastic hardening modulus `H` \[Pa\] (0: perfectly plastic, the default).
    #[serde(default)]
    pub hardening_modulus: f64,
    /// How the hardening moves the yield surface.
    #[serde(default)]
    pub hardening: Hardening,
}

impl Material {
    /// Al 6061 as in the paper: `E = 68.9 GPa`, `nu = 0.33`, `S = 276 MPa`, perfectly plastic.
    pub const AL6061: Material = Material {
        youngs_modulus: 68.9e9,
        poisson: 0.33,
        yield_stress: 276e6,
        hardening_modulus: 0.0,
        hardening: Hardening::Isotropic,
    };

    /// Effective axial modulus of a fiber: `E` (uniaxial) or `E / (1 - nu^2)` (plane strain).
    pub fn effective_modulus(&self, kind: SectionKind) -> f64 {
        match kind {
            SectionKind::Uniaxial => self.youngs_modulus,
            SectionKind::PlaneStrain => self.youngs_modulus / (1.0 - self.poisson * self.poisson),
        }
    }

    /// Axial stress at first yield of a virgin fiber: `S` (uniaxial) or, in plane strain where
    /// the elastic `sigma_y = nu sigma_x`, `S / sqrt(1 - nu + nu^2)`.
    pub fn first_yield_stress(&self, kind: SectionKind) -> f64 {
        match kind {
            SectionKind::Uniaxial => self.yield_stress,
            SectionKind::PlaneStrain => {
                let nu = self.poisson;
                self.yield_stress / (1.0 - nu + nu * nu).sqrt()
            }
        }
    }

    /// Axial stress of a fiber in steady plastic flow: `S` (uniaxial) or `2 S / sqrt(3)` in
    /// plane strain (plastic incompressibility makes `sigma_y -> sigma_x / 2`).
    pub fn flow_stress(&self, kind: SectionKind) -> f64 {
        match kind {
            SectionKind::Uniaxial => self.yield_stress,
            SectionKind::PlaneStrain => 2.0 * self.yield_stress / 3f64.sqrt(),
        }
    }
}

/// The metals fixation plates are made of, with typical room-temperature constants (the
/// annealed or mill-annealed condition plates are formed in). Values and sources:
///
/// | id | alloy | E \[GPa\] | nu | S \[MPa\] | source |
/// |---|---|---|---|---|---|
/// | `al6061` | Al 6061-T6 (the paper's) | 68.9 | 0.33 | 276 | ASM Aerospace Specification Metals, Al 6061-T6 data sheet |
/// | `ti-grade2` | CP titanium grade 2 | 105 | 0.37 | 275 | ASTM F67 grade 2 minimum yield; ASM Handbook vol. 2, CP Ti |
/// | `ti-grade4` | CP titanium grade 4 | 105 | 0.37 | 483 | ASTM F67 grade 4 minimum yield; ASM Handbook vol. 2, CP Ti |
/// | `ti6al4v` | Ti-6Al-4V ELI, annealed | 113.8 | 0.342 | 880 | ASM Aerospace Specification Metals, Ti-6Al-4V annealed (ASTM F136 minimum 795) |
/// | `ss316l` | 316L stainless, annealed | 193 | 0.27 | 290 | AK Steel 316L product data (annealed sheet); ASTM F138 annealed minimum 170 |
///
/// The yield stresses are typical or specified minima, not a batch's: the blind-batch
/// evaluation varies them, and a controller must not rely on them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Grade {
    /// Al 6061-T6, the paper's material (the default).
    #[serde(rename = "al6061")]
    Al6061,
    /// Commercially pure titanium, grade 2.
    #[serde(rename = "ti-grade2")]
    TiGrade2,
    /// Commercially pure titanium, grade 4.
    #[serde(rename = "ti-grade4")]
    TiGrade4,
    /// Ti-6Al-4V (ELI), annealed.
    #[serde(rename = "ti6al4v")]
    Ti6Al4V,
    /// 316L stainless steel, annealed.
    #[serde(rename = "ss316l")]
    Ss316L,
}

impl Grade {
    /// Every grade, in the order of the table above.
    pub const ALL: [Grade; 5] = [
        Grade::Al6061,
        Grade::TiGrade2,
        Grade::TiGrade4,
        Grade::Ti6Al4V,
        Grade::Ss316L,
    ];

    /// The id used on the command line and in config files.
    pub fn id(self) -> &'static str {
        match self {
            Grade::Al6061 => "al6061",
            Grade::TiGrade2 => "ti-grade2",
            Grade::TiGrade4 => "ti-grade4",
            Grade::Ti6Al4V => "ti6al4v",
            Grade::Ss316L => "ss316l",
        }
    }

    /// The grade's constants (SI).
    pub fn material(self) -> Material {
        let (e, nu, s) = match self {
            Grade::Al6061 => return Material::AL6061,
            Grade::TiGrade2 => (105e9, 0.37, 275e6),
            Grade::TiGrade4 => (105e9, 0.37, 483e6),
            Grade::Ti6Al4V => (113.8e9, 0.342, 880e6),
            Grade::Ss316L => (193e9, 0.27, 290e6),
        };
        Material {
            youngs_modulus: e,
            poisson: nu,
            yield_stress: s,
            ..Material::AL6061
        }
    }

    /// The grade's supply range: the lowest and highest yield stress and modulus a lot may
    /// have. Where the standard sets a maximum yield stress it is used; where it sets only a
    /// minimum, the upper end is the typical value plus the same margin
    /// (`typical + (typical - minimum)`); the modulus is the table's value +-2 % (texture
    /// and lot: CP titanium is quoted at 103-107 GPa). Sources:
    ///
    /// | id | S \[MPa\] | E \[GPa\] | source |
    /// |---|---|---|---|
    /// | `al6061` | 240-312 | 67.5-70.3 | ASTM B209 6061-T6 sheet minimum 240; typical 276 (ASM) |
    /// | `ti-grade2` | 275-450 | 102.9-107.1 | ASTM B265 grade 2: 275 minimum, 450 maximum |
    /// | `ti-grade4` | 483-655 | 102.9-107.1 | ASTM F67 grade 4 minimum 483; ASTM B265 grade 4 maximum 655 |
    /// | `ti6al4v` | 795-965 | 111.5-116.1 | ASTM F136 minimum 795; typical 880 (ASM) |
    /// | `ss316l` | 170-410 | 189.1-196.9 | ASTM F138 annealed minimum 170; annealed sheet typical 290 (AK Steel) |
    pub fn range(self) -> GradeRange {
        let (s, source) = match self {
            Grade::Al6061 => (
                [240e6, 312e6],
                "ASTM B209 6061-T6 sheet minimum 240 MPa; typical 276 MPa (ASM)",
            ),
            Grade::TiGrade2 => (
                [275e6, 450e6],
                "ASTM B265 grade 2: 275 MPa minimum, 450 MPa maximum",
            ),
            Grade::TiGrade4 => (
                [483e6, 655e6],
                "ASTM F67 grade 4 minimum 483 MPa; ASTM B265 grade 4 maximum 655 MPa",
            ),
            Grade::Ti6Al4V => (
                [795e6, 965e6],
                "ASTM F136 minimum 795 MPa; typical 880 MPa (ASM)",
            ),
            Grade::Ss316L => (
                [170e6, 410e6],
                "ASTM F138 annealed minimum 170 MPa; annealed sheet typical 290 MPa (AK Steel)",
            ),
        };
        let e = self.material().youngs_modulus;
        GradeRange {
            yield_stress: s,
            youngs_modulus: [0.98 * e, 1.02 * e],
            source,
        }
    }
}

/// The spread of one grade's supply: the yield stress and Young's modulus a lot may have
/// ([`Grade::range`]), in Pa.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GradeRange {
    /// Lowest and highest yield stress \[Pa\].
    pub yield_stress: [f64; 2],
    /// Lowest and highest Young's modulus \[Pa\].
    pub youngs_modulus: [f64; 2],
    /// Where the range comes from.
    pub source: &'static str,
}

/// The thickness tolerance of a plate's sheet, relative (+-5 %), that [`GradeRange::springback_spread`]
/// and the random plates of the blind evaluation assume.
pub const THICKNESS_TOLERANCE: f64 = 0.05;

impl GradeRange {
    /// The relative spread (standard deviation of the log) of the springback of a lot drawn
    /// from this range against any fixed plate of the grade, for a sheet thickness within
    /// `+-thickness_tol`: the fully plastic springback of a webbing is
    /// `M_p L / (E I) = 3 S L / (E t)`, so `ln(springback) = ln S - ln E - ln t + const`, and
    /// with `S`, `E` and `t` independent and uniform over their ranges
    ///
    /// `sd = sqrt(var ln S + var ln E + var ln t)`, `var ln X = E[ln^2 X] - E[ln X]^2` for
    /// `X ~ U[a, b]`, `E[ln X] = [x ln x - x]_a^b / (b - a)`,
    /// `E[ln^2 X] = [x (ln^2 x - 2 ln x + 2)]_a^b / (b - a)`.
    pub fn springback_spread(&self, thickness_tol: f64) -> f64 {
        let t = thickness_tol.abs();
        (log_uniform_var(self.yield_stress)
            + log_uniform_var(self.youngs_modulus)
            + log_uniform_var([1.0 - t, 1.0 + t]))
        .sqrt()
    }
}

/// `var ln X` for `X ~ U[a, b]`, `0 < a <= b` (zero for `a = b`).
fn log_uniform_var([a, b]: [f64; 2]) -> f64 {
    // Relative to the midpoint `m`, `X = m (1 + y)`, `y ~ U[-h, h]`; for a narrow range the
    // primitives cancel, and the series `var ln(1 + y) = h^2 / 3 + 7 h^4 / 45 + O(h^6)` holds.
    let m = 0.5 * (a + b);
    let h = 0.5 * (b - a) / m;
    if h < 1e-2 {
        return h * h / 3.0 + 7.0 * h.powi(4) / 45.0;
    }
    let (a, b) = (a / m, b / m);
    let m1 = |x: f64| x * x.ln() - x;
    let m2 = |x: f64| x * (x.ln().powi(2) - 2.0 * x.ln() + 2.0);
    let mean = (m1(b) - m1(a)) / (b - a);
    let sq = (m2(b) - m2(a)) / (b - a);
    (sq - mean * mean).max(0.0)
}

impl std::str::FromStr for Grade {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Grade::ALL.into_iter().find(|g| g.id() == s).ok_or_else(|| {
            let ids: Vec<&str> = Grade::ALL.iter().map(|g| g.id()).collect();
            format!(
                "unknown material '{s}' (expected one of {})",
                ids.join(", ")
            )
        })
    }
}

/// Committed plastic state of one fiber: the plastic strains `(eps_p_x, eps_p_y)`
/// (`eps_p_y` is zero for the uniaxial law). A small `Copy` value.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FiberState {
    /// Plastic strain along the beam axis.
    pub eps_p_x: f64,
    /// Plastic strain across the width (plane strain only).
    pub eps_p_y: f64,
    /// Back stress `alpha` \[Pa\] (kinematic hardening, uniaxial).
    pub back_stress: f64,
    /// Accumulated plastic strain `eps_bar` (isotropic hardening, uniaxial).
    pub eps_bar: f64,
}

/// Result of a trial evaluation of one fiber.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiberResponse {
    /// Axial stress `sigma_x` \[Pa\].
    pub stress: f64,
    /// Algorithmic tangent `d sigma_x / d eps_x` \[Pa\].
    pub tangent: f64,
    /// Trial state, to be committed when the increment converges.
    pub state: FiberState,
}

/// Relative tolerance of the yield check: a trial stress within `YIELD_TOL` of the yield
/// surface is elastic. A fiber that has just flowed sits on the surface up to rounding, and the
/// tangent it contributes at the start of the next increment must be the elastic one (the
/// release unloads it); an exact test would give it the plastic tangent by the sign of a
/// rounding error.
pub const YIELD_TOL: f64 = 1e-10;

/// `true` when a fiber at total axial strain `eps` with the committed state `committed` sits on
/// its yield surface (its elastic stress reaches `1 - 1e-7` of the yield stress in the von
/// Mises sense): the state a converged increment leaves in a fiber that flowed.
pub fn on_yield_surface(
    mat: &Material,
    kind: SectionKind,
    committed: FiberState,
    eps: f64,
) -> bool {
    let level = (1.0 - 1e-7) * mat.yield_stress;
    match kind {
        SectionKind::Uniaxial => (mat.youngs_modulus * (eps - committed.eps_p_x)).abs() >= level,
        SectionKind::PlaneStrain => {
            let nu = mat.poisson;
            let ce = mat.youngs_modulus / (1.0 - nu * nu);
            let ex = eps - committed.eps_p_x;
            let ey = -committed.eps_p_y;
            let sx = ce * (ex + nu * ey);
            let sy = ce * (nu * ex + ey);
            sx * sx - sx * sy + sy * sy >= level * level
        }
    }
}

/// Trial evaluation of one fiber: total axial strain `eps` from the committed state `committed`.
#[inline]
pub fn fiber_trial(
    mat: &Material,
    kind: SectionKind,
    committed: FiberState,
    eps: f64,
) -> FiberResponse {
    match kind {
        SectionKind::Uniaxial => uniaxial_trial(mat, committed, eps),
        SectionKind::PlaneStrain => plane_strain_trial(mat, committed, eps),
    }
}

/// Uniaxial return map with linear hardening (`H = 0`: perfectly plastic):
/// `sigma_tr = E (eps - eps_p)`, `xi = sigma_tr - alpha`, `R = S + beta H eps_bar`; if
/// `|xi| > R`, `dg = (|xi| - R) / (E + H)`, `eps_p += dg sign(xi)`, `alpha += (1 - beta) H dg
/// sign(xi)`, `eps_bar += dg`, stress on the updated surface and tangent `E H / (E + H)`; else
/// elastic with tangent `E`.
#[inline]
pub(crate) fn uniaxial_trial(mat: &Material, committed: FiberState, eps: f64) -> FiberResponse {
    let e = mat.youngs_modulus;
    let h = mat.hardening_modulus;
    let beta = mat.hardening.isotropic_fraction();
    let radius = mat.yield_stress + beta * h * committed.eps_bar;
    let trial = e * (eps - committed.eps_p_x);
    let xi = trial - committed.back_stress;
    if xi.abs() <= radius * (1.0 + YIELD_TOL) {
        FiberResponse {
            stress: trial,
            tangent: e,
            state: committed,
        }
    } else {
        let sign = xi.signum();
        let d_gamma = (xi.abs() - radius) / (e + h);
        let back_stress = committed.back_stress + (1.0 - beta) * h * d_gamma * sign;
        FiberResponse {
            // On the moved, grown surface: alpha + (S + beta H eps_bar) sign (exactly S sign
            // without hardening).
            stress: back_stress + (radius + beta * h * d_gamma) * sign,
            tangent: e * h / (e + h),
            state: FiberState {
                eps_p_x: committed.eps_p_x + d_gamma * sign,
                eps_p_y: 0.0,
                back_stress,
                eps_bar: committed.eps_bar + d_gamma,
            },
        }
    }
}

/// [`uniaxial_trial`] at `H = 0` (elastic-perfectly plastic, the default material), with the
/// hardening terms dropped: `sigma_tr = E (eps - eps_p)`; if `|sigma_tr - alpha| > S`,
/// `dg = (|xi| - S) / E`, `eps_p += dg sign(xi)`, `eps_bar += dg`, `sigma = alpha + S sign(xi)`,
/// tangent 0; else elastic. Bit for bit the general law's answer when `H = 0` (a test), and
/// the inner loop of every default section evaluation.
#[inline(always)]
pub(crate) fn epp_trial(mat: &Material, committed: FiberState, eps: f64) -> FiberResponse {
    let e = mat.youngs_modulus;
    let s = mat.yield_stress;
    let trial = e * (eps - committed.eps_p_x);
    let xi = trial - committed.back_stress;
    if xi.abs() <= s * (1.0 + YIELD_TOL) {
        FiberResponse {
            stress: trial,
            tangent: e,
            state: committed,
        }
    } else {
        let sign = xi.signum();
        let d_gamma = (xi.abs() - s) / e;
        FiberResponse {
            stress: committed.back_stress + s * sign,
            tangent: 0.0,
            state: FiberState {
                eps_p_x: committed.eps_p_x + d_gamma * sign,
                eps_p_y: 0.0,
                back_stress: committed.back_stress,
                eps_bar: committed.eps_bar + d_gamma,
            },
        }
    }
}

/// Plastic work per unit volume of one converged increment of a fiber, from its committed
/// state `a` to its new state `b` (backward Euler, so the work is that of the stress the
/// return map ends on): uniaxial, `sigma dEps_p` with `sigma = alpha + (S + beta H eps_bar) sign`
/// on the moved and grown surface; plane strain (perfectly plastic), `S dEps_bar` with
/// `dEps_bar = sqrt(2/3 (dx^2 + dy^2 + (dx + dy)^2))` (`eps_p_z = -(eps_p_x + eps_p_y)`).
pub(crate) fn fiber_dissipation(
    mat: &Material,
    kind: SectionKind,
    a: FiberState,
    b: FiberState,
) -> f64 {
    let dx = b.eps_p_x - a.eps_p_x;
    let dy = b.eps_p_y - a.eps_p_y;
    if dx == 0.0 && dy == 0.0 {
        return 0.0;
    }
    match kind {
        SectionKind::Uniaxial => {
            let beta = mat.hardening.isotropic_fraction();
            let radius = mat.yield_stress + beta * mat.hardening_modulus * b.eps_bar;
            (b.back_stress + radius * dx.signum()) * dx
        }
        SectionKind::PlaneStrain => {
            let d_bar = (2.0 / 3.0 * (dx * dx + dy * dy + (dx + dy) * (dx + dy))).sqrt();
            mat.yield_stress * d_bar
        }
    }
}

/// Plane strain (`eps_y = 0`, `sigma_z = 0`) J2 return map.
///
/// With `f = 1/2 sigma^T P sigma - S^2/3`, `P = 1/3 [[2,-1],[-1,2]]`, plane-stress elasticity
/// `C = E/(1-nu^2) [[1,nu],[nu,1]]`, the backward-Euler update `sigma = (I + dg C P)^-1 sigma_tr`
/// is diagonal in the basis `a = (x+y)/sqrt2`, `b = (x-y)/sqrt2`:
/// `sigma_a = sigma_a_tr / (1 + dg E / (3 (1-nu)))`, `sigma_b = sigma_b_tr / (1 + 2 G dg)`,
/// and `dg >= 0` solves `sigma_a^2/6 + sigma_b^2/2 = S^2/3` (scalar Newton, convex, monotone).
/// Consistent tangent: `C_ep = Xi - (Xi P sigma)(Xi P sigma)^T / (sigma^T P Xi P sigma)` with
/// `Xi = (C^-1 + dg P)^-1`; the fiber tangent is its `xx` entry (the width strain is fixed).
pub(crate) fn plane_strain_trial(mat: &Material, committed: FiberState, eps: f64) -> FiberResponse {
    let e = mat.youngs_modulus;
    let nu = mat.poisson;
    let s = mat.yield_stress;
    let ce = e / (1.0 - nu * nu);
    // Elastic strain (total eps_y is zero).
    let ex = eps - committed.eps_p_x;
    let ey = -committed.eps_p_y;
    let sx_tr = ce * (ex + nu * ey);
    let sy_tr = ce * (nu * ex + ey);
    let f_tr = sx_tr * sx_tr - sx_tr * sy_tr + sy_tr * sy_tr - s * s;
    if f_tr <= 2.0 * YIELD_TOL * s * s {
        return FiberResponse {
            stress: sx_tr,
            tangent: ce,
            state: committed,
        };
    }
    let r2 = std::f64::consts::FRAC_1_SQRT_2;
    let a_tr = (sx_tr + sy_tr) * r2;
    let b_tr = (sx_tr - sy_tr) * r2;
    let ka = e / (3.0 * (1.0 - nu)); // eigenvalue of C P on a
    let kb = e / (1.0 + nu); // 2G, eigenvalue of C P on b
    let target = s * s / 3.0;
    // phi(dg) = a^2/6 + b^2/2 - S^2/3, decreasing and convex in dg: Newton from 0 converges
    // monotonically from below.
    let mut dg = 0.0f64;
    for _ in 0..60 {
        let da = 1.0 + ka * dg;
        let db = 1.0 + kb * dg;
        let phi = a_tr * a_tr / (6.0 * da * da) + b_tr * b_tr / (2.0 * db * db) - target;
        let dphi = -a_tr * a_tr * ka / (3.0 * da * da * da) - b_tr * b_tr * kb / (db * db * db);
        let step = phi / dphi;
        dg -= step;
        // Relative to dg itself: dg is a plastic multiplier of order (plastic strain) / S,
        // some 1e-12 1/Pa, so a test against 1 would stop after the first step.
        if step.abs() <= 1e-15 * dg.abs() || phi.abs() <= 1e-15 * target {
            break;
        }
    }
    let a = a_tr / (1.0 + ka * dg);
    let b = b_tr / (1.0 + kb * dg);
    let sx = (a + b) * r2;
    let sy = (a - b) * r2;
    // Plastic strain increment dg * P sigma.
    let psx = (2.0 * sx - sy) / 3.0;
    let psy = (2.0 * sy - sx) / 3.0;
    // Xi = (C^-1 + dg P)^-1, diagonal in (a, b): eigenvalues of C are E/(1-nu) and 2G, of P 1/3, 1.
    let xa = 1.0 / ((1.0 - nu) / e + dg / 3.0);
    let xb = 1.0 / ((1.0 + nu) / e + dg);
    // Xi in (x, y): Xi = xa v_a v_a^T + xb v_b v_b^T.
    let xi_xx = 0.5 * (xa + xb);
    let xi_xy = 0.5 * (xa - xb);
    let xi_yy = xi_xx;
    // n = Xi P sigma
    let nx = xi_xx * psx + xi_xy * psy;
    let ny = xi_xy * psx + xi_yy * psy;
    let denom = psx * nx + psy * ny;
    let tangent = xi_xx - nx * nx / denom;
    FiberResponse {
        stress: sx,
        tangent,
        state: FiberState {
            eps_p_x: committed.eps_p_x + dg * psx,
            eps_p_y: committed.eps_p_y + dg * psy,
            ..committed
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_tangent(kind: SectionKind, st: FiberState, eps: f64) -> f64 {
        let m = Material::AL6061;
        let h = 1e-9;
        let f = |e: f64| fiber_trial(&m, kind, st, e).stress;
        (-f(eps + 2.0 * h) + 8.0 * f(eps + h) - 8.0 * f(eps - h) + f(eps - 2.0 * h)) / (12.0 * h)
    }

    #[test]
    fn perfectly_plastic_law_is_the_general_law_at_zero_hardening() {
        // A seeded sweep over committed states (plastic strain, back stress, accumulated
        // strain) and total strains from deep elastic to far past yield, every hardening kind.
        let mut uniform = crate::test_util::uniform(0x9e37_79b9_7f4a_7c15);
        let e_y = Material::AL6061.yield_stress / Material::AL6061.youngs_modulus;
        for hardening in [Hardening::Isotropic, Hardening::Kinematic, Hardening::Mixed] {
            let m = Material {
                hardening,
                ..Material::AL6061
            };
            for _ in 0..20_000 {
                let st = FiberState {
                    eps_p_x: 5.0 * e_y * uniform(),
                    eps_p_y: 0.0,
                    back_stress: if uniform() > 0.0 {
                        0.0
                    } else {
                        1e8 * uniform()
                    },
                    eps_bar: 10.0 * e_y * uniform().abs(),
                };
                // Include the yield surface itself, where the tolerance decides.
                let eps = if uniform() > 0.8 {
                    st.eps_p_x
                        + (st.back_stress + m.yield_stress * uniform().signum()) / m.youngs_modulus
                } else {
                    8.0 * e_y * uniform()
                };
                let (a, b) = (epp_trial(&m, st, eps), uniaxial_trial(&m, st, eps));
                assert_eq!(a, b, "{hardening:?} {st:?} eps {eps}");
                assert_eq!(a.stress.to_bits(), b.stress.to_bits());
            }
        }
    }

    #[test]
    fn uniaxial_return_works() {
        let m = Material::AL6061;
        let ey = m.yield_stress / m.youngs_modulus;
        let r = fiber_trial(&m, SectionKind::Uniaxial, FiberState::default(), 3.0 * ey);
        assert_eq!(r.stress, m.yield_stress);
        assert_eq!(r.tangent, 0.0);
        assert!((r.state.eps_p_x - 2.0 * ey).abs() < 1e-15);
        // Unloading from the committed state is elastic down to -S.
        let u = fiber_trial(&m, SectionKind::Uniaxial, r.state, ey);
        assert!((u.stress + m.yield_stress).abs() < 1e-6 * m.yield_stress);
    }

    #[test]
    fn plane_strain_yield_surface_works() {
        let m = Material::AL6061;
        let kind = SectionKind::PlaneStrain;
        let mut st = FiberState::default();
        // First yield at sigma_x = S / sqrt(1 - nu + nu^2).
        let e_eff = m.effective_modulus(kind);
        let sy1 = m.first_yield_stress(kind);
        let r = fiber_trial(&m, kind, st, 0.999 * sy1 / e_eff);
        assert!((r.tangent - e_eff).abs() < 1e-6 * e_eff);
        // Monotone straining: stress rises to the flow stress 2S/sqrt(3) and stays on the surface.
        let mut last = 0.0;
        for i in 1..=400 {
            let eps = i as f64 * 0.0002;
            let r = fiber_trial(&m, kind, st, eps);
            assert!(
                r.stress >= last - 1e-6,
                "stress must not drop on monotone loading"
            );
            last = r.stress;
            st = r.state;
        }
        assert!((last - m.flow_stress(kind)).abs() < 1e-3 * m.flow_stress(kind));
    }

    #[test]
    fn consistent_tangent_matches_finite_differences() {
        let m = Material::AL6061;
        for kind in [SectionKind::Uniaxial, SectionKind::PlaneStrain] {
            let ey = m.yield_stress / m.youngs_modulus;
            // A committed plastic state from a previous excursion.
            let st = fiber_trial(&m, kind, FiberState::default(), 4.0 * ey).state;
            let mut checked = 0;
            for i in -40..=80 {
                let eps = i as f64 * 0.137 * ey;
                let r = fiber_trial(&m, kind, st, eps);
                // Skip points within the stencil of the elastic/plastic kink.
                let elastic = |e: f64| fiber_trial(&m, kind, st, e).state == st;
                if elastic(eps - 3e-9) != elastic(eps + 3e-9) {
                    continue;
                }
                checked += 1;
                let fd = fd_tangent(kind, st, eps);
                let scale = m.youngs_modulus;
                assert!(
                    (r.tangent - fd).abs() < 1e-5 * scale,
                    "{kind:?} eps={eps}: analytic {} fd {}",
                    r.tangent,
                    fd
                );
            }
            assert!(checked > 100);
        }
    }

    #[test]
    fn grade_ranges_hold_the_table_and_their_spread_matches_quadrature() {
        // var ln X of X ~ U[a, b] by the midpoint rule (an oracle independent of the
        // closed-form primitives).
        let quad = |[a, b]: [f64; 2]| {
            let n = 20_000;
            let xs: Vec<f64> = (0..n)
                .map(|i| (a + (b - a) * (i as f64 + 0.5) / n as f64).ln())
                .collect();
            let m = xs.iter().sum::<f64>() / n as f64;
            xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64
        };
        for g in Grade::ALL {
            let (r, m) = (g.range(), g.material());
            assert!(r.yield_stress[0] <= m.yield_stress && m.yield_stress <= r.yield_stress[1]);
            assert!(
                r.youngs_modulus[0] < m.youngs_modulus && m.youngs_modulus < r.youngs_modulus[1]
            );
            assert!(!r.source.is_empty());
            let t = THICKNESS_TOLERANCE;
            let want =
                (quad(r.yield_stress) + quad(r.youngs_modulus) + quad([1.0 - t, 1.0 + t])).sqrt();
            let got = r.springback_spread(t);
            assert!(
                (got - want).abs() < 1e-6 * want,
                "{}: {got} vs {want}",
                g.id()
            );
        }
        // A narrow range: var ln X -> (b - a)^2 / (12 m^2), no cancellation.
        let narrow = GradeRange {
            yield_stress: [1e8, 1e8 * (1.0 + 1e-6)],
            youngs_modulus: [7e10, 7e10],
            source: "test",
        };
        let sd = narrow.springback_spread(0.0);
        assert!((sd - 1e-6 / 12f64.sqrt()).abs() < 1e-9, "{sd}");
        // Either side of the switch to the series, and a wide range.
        for h in [0.005, 0.0099, 0.0101, 0.3] {
            let r = [1.0 - h, 1.0 + h];
            let (got, want) = (log_uniform_var(r), quad(r));
            assert!((got - want).abs() < 1e-6 * want, "h = {h}: {got} vs {want}");
        }
        // Titanium grade 2's wide yield range spreads its springback about 14.5 %.
        let ti = Grade::TiGrade2
            .range()
            .springback_spread(THICKNESS_TOLERANCE);
        assert!((0.14..0.15).contains(&ti), "{ti}");
    }

    #[test]
    fn grades_parse_validate_and_are_recognised() {
        for g in Grade::ALL {
            assert_eq!(g.id().parse::<Grade>(), Ok(g));
            let cfg = crate::PlantConfig::default().with_grade(g);
            cfg.validate().unwrap();
            assert_eq!(cfg.grade(), Some(g));
            // Every grade yields before 1 % strain and stays below its modulus / 100.
            let m = g.material();
            assert!(m.yield_stress / m.youngs_modulus < 0.01);
        }
        assert_eq!(crate::PlantConfig::default().grade(), Some(Grade::Al6061));
        let mut custom = crate::PlantConfig::default();
        custom.material.yield_stress = 300e6;
        assert_eq!(custom.grade(), None);
        let err = "ti".parse::<Grade>().unwrap_err();
        assert!(err.contains("ti-grade2") && err.contains("ss316l"), "{err}");
    }

    fn hardening(kind: Hardening) -> Material {
        Material {
            hardening_modulus: 2e9,
            hardening: kind,
            ..Material::AL6061
        }
    }

    /// Loads a fiber to `eps1` (plastic), then strains it back in small steps; returns the
    /// stress at the loaded point and the first stress at which the unloading yields.
    fn reverse_yield(m: &Material, eps1: f64) -> (f64, f64) {
        let kind = SectionKind::Uniaxial;
        let loaded = fiber_trial(m, kind, FiberState::default(), eps1);
        let mut eps = eps1;
        loop {
            eps -= 1e-7;
            let r = fiber_trial(m, kind, loaded.state, eps);
            if r.state != loaded.state {
                return (loaded.stress, r.stress);
            }
        }
    }

    #[test]
    fn linear_hardening_monotone_and_reverse_yield_works() {
        let e = Material::AL6061.youngs_modulus;
        let s = Material::AL6061.yield_stress;
        let h = 2e9;
        let ey = s / e;
        let eps1 = 5.0 * ey;
        for kind in [Hardening::Isotropic, Hardening::Kinematic, Hardening::Mixed] {
            let m = hardening(kind);
            // Monotone: sigma = S + E_t (eps - eps_y), E_t = E H / (E + H), for every kind.
            let et = e * h / (e + h);
            let r = fiber_trial(&m, SectionKind::Uniaxial, FiberState::default(), eps1);
            assert!(
                (r.stress - (s + et * (eps1 - ey))).abs() < 1e-9 * s,
                "{kind:?}"
            );
            assert!((r.tangent - et).abs() < 1e-9 * et);
            // Reverse yield: kinematic after a stress range of 2 S (Bauschinger), isotropic
            // at minus the largest stress, mixed half way.
            let (s1, back) = reverse_yield(&m, eps1);
            let want = match kind {
                Hardening::Kinematic => s1 - 2.0 * s,
                Hardening::Isotropic => -s1,
                Hardening::Mixed => s1 - 2.0 * s - (s1 - s),
            };
            assert!(
                (back - want).abs() < 2e-6 * s + e * 1e-7,
                "{kind:?}: {back} vs {want}"
            );
        }
        // H = 0 is the perfectly plastic law exactly.
        let epp = fiber_trial(
            &Material::AL6061,
            SectionKind::Uniaxial,
            FiberState::default(),
            eps1,
        );
        assert_eq!(epp.stress, s);
        assert_eq!(epp.tangent, 0.0);
    }

    #[test]
    fn hardening_tangent_matches_finite_differences() {
        for kind in [Hardening::Isotropic, Hardening::Kinematic, Hardening::Mixed] {
            let m = hardening(kind);
            let ey = m.yield_stress / m.youngs_modulus;
            let st = fiber_trial(&m, SectionKind::Uniaxial, FiberState::default(), 4.0 * ey).state;
            for i in -40..=80 {
                let eps = i as f64 * 0.137 * ey;
                let f = |x: f64| fiber_trial(&m, SectionKind::Uniaxial, st, x).stress;
                let elastic = |x: f64| fiber_trial(&m, SectionKind::Uniaxial, st, x).state == st;
                if elastic(eps - 3e-9) != elastic(eps + 3e-9) {
                    continue;
                }
                let h = 1e-9;
                let fd = (-f(eps + 2.0 * h) + 8.0 * f(eps + h) - 8.0 * f(eps - h)
                    + f(eps - 2.0 * h))
                    / (12.0 * h);
                let r = fiber_trial(&m, SectionKind::Uniaxial, st, eps);
                assert!(
                    (r.tangent - fd).abs() < 1e-5 * m.youngs_modulus,
                    "{kind:?} {eps}"
                );
            }
        }
    }
}
