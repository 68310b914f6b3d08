//! Plant configuration: material, geometry, mesh, fibers, gripper and solver settings, with one
//! validation pass that names the offending field.

use serde::{Deserialize, Serialize};

use crate::element::ElementKind;
use crate::error::FeError;
use crate::material::{Grade, Material, SectionKind};

/// Width of the webbing along its axis `s in [0, L]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum WidthProfile {
    /// Constant width `b` \[m\].
    Uniform {
        /// Width \[m\].
        width: f64,
    },
    /// Width varying linearly from `start` at the held eyelet (`s = 0`) to `end` at the bent one.
    Linear {
        /// Width at `s = 0` \[m\].
        start: f64,
        /// Width at `s = L` \[m\].
        end: f64,
    },
}

impl WidthProfile {
    /// Width at arc-length fraction `xi = s / L`.
    pub fn at(&self, xi: f64) -> f64 {
        match *self {
            WidthProfile::Uniform { width } => width,
            WidthProfile::Linear { start, end } => start + (end - start) * xi,
        }
    }

    /// Smallest width along the axis.
    pub fn min(&self) -> f64 {
        match *self {
            WidthProfile::Uniform { width } => width,
            WidthProfile::Linear { start, end } => start.min(end),
        }
    }
}

/// Which way the webbing is bent (`--mode`, `plant.mode`).
///
/// * `out-of-plane` (the default, the paper's bend): about the width axis, the fibers through
///   the thickness `t`, the section's depth;
/// * `in-plane`: about the thickness axis, in the plate's own plane: the depth is the width
///   `b`, the fibers are integrated across it, each the full thickness `t` broad. The
///   webbing is a thin strip in its plane stress state (the uniaxial fiber law), and with
///   `L / b` about 2.4 a deep beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BendMode {
    /// About the width axis (through the thickness).
    #[default]
    OutOfPlane,
    /// About the thickness axis (across the width).
    InPlane,
}

impl BendMode {
    /// Every mode, in the order of the docs.
    pub const ALL: [BendMode; 2] = [BendMode::OutOfPlane, BendMode::InPlane];

    /// The id used on command lines and in files.
    pub fn id(self) -> &'static str {
        match self {
            BendMode::OutOfPlane => "out-of-plane",
            BendMode::InPlane => "in-plane",
        }
    }

    /// Whether this is the default mode (`out-of-plane`; a file then omits it).
    pub fn is_default(&self) -> bool {
        *self == BendMode::OutOfPlane
    }
}

impl std::fmt::Display for BendMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.id())
    }
}

impl std::str::FromStr for BendMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        BendMode::ALL
            .into_iter()
            .find(|m| m.id() == s)
            .ok_or_else(|| format!("unknown mode '{s}' (expected out-of-plane or in-plane)"))
    }
}

/// The beam theory of the force-based element (`--beam-theory`, `plant.beam_theory`).
///
/// * `euler-bernoulli` (the default): sections stay normal to the axis; the shear force does
///   no work;
/// * `timoshenko`: each element adds the elastic shear flexibility of its constant shear
///   force `V = (M_i + M_j) / L0`, complementary energy `V^2 L0 / (2 kappa G A)`, to its
///   basic flexibility, with Cowper's `kappa = 10 (1 + nu) / (12 + 11 nu)` of a rectangle,
///   `G = E / (2 (1 + nu))` and `A` the section's area. The shear stays elastic (the fiber
///   law knows the axial stress alone): a deep webbing's elastic shear compliance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamTheory {
    /// Plane sections normal to the axis.
    #[default]
    EulerBernoulli,
    /// With the elastic shear flexibility.
    Timoshenko,
}

impl BeamTheory {
    /// Whether this is the default (`euler-bernoulli`; a file then omits it).
    pub fn is_default(&self) -> bool {
        *self == BeamTheory::EulerBernoulli
    }
}

impl std::str::FromStr for BeamTheory {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "euler-bernoulli" => Ok(BeamTheory::EulerBernoulli),
            "timoshenko" => Ok(BeamTheory::Timoshenko),
            other => Err(format!(
                "unknown beam theory '{other}' (expected euler-bernoulli or timoshenko)"
            )),
        }
    }
}

/// How the bending gripper moves the end `s = L` (see DESIGN.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "kebab-case")]
pub enum GripperMode {
    /// Only the end rotation is prescribed; its translations are free (pure moment).
    Free,
    /// The end rotates rigidly about a pivot fixed in space for the bend, on the end tangent a
    /// distance `distance` behind the end, located afresh at every grip.
    Pivot {
        /// Pivot distance `d` behind the end \[m\].
        distance: f64,
    },
}

/// Newton-Raphson and stepping settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// Largest gripper rotation per loading increment \[rad\]; unset (`None`, the default):
    /// the section's own, [`DEFAULT_INCREMENT_UNIAXIAL`] or [`DEFAULT_INCREMENT_PLANE_STRAIN`]
    /// ([`PlantConfig::max_increment`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_increment: Option<f64>,
    /// Number of equal increments of the release ramp.
    pub release_increments: usize,
    /// Convergence tolerance on the scaled residual (moments by `M_ref = min(M_y, EI/L)`,
    /// forces by `M_ref / L`).
    pub tolerance: f64,
    /// Newton iterations per attempt before the step is cut.
    pub max_iterations: usize,
    /// Number of successive halvings of a step before giving up.
    pub max_cutbacks: usize,
    /// Mesh verification (0: off, the default). When positive, every bend is repeated on a
    /// shadow plant refined 2x in elements and fibers, and a released angle that differs from
    /// it by more than this fraction of the springback (plus 0.01 deg) is an error, not a
    /// number. About 5x the cost of a bend.
    #[serde(default)]
    pub verify_mesh: f64,
}

/// The loading increment of the uniaxial section when none is set: 0.625 deg (0.0109 rad).
/// Its springback converges smoothly in the step: a 20-deg bend of the default webbing moves by
/// 3.5e-4 deg from 0.3125-deg steps, and by at most 0.005 deg from 0.078-deg steps along the
/// yield-stress sweep of `tests/continuity.rs`
/// (`cargo run --release -p fe-plant --example step_study`).
pub const DEFAULT_INCREMENT_UNIAXIAL: f64 = 0.625 * std::f64::consts::PI / 180.0;

/// The loading increment of the plane-strain section when none is set: 0.3125 deg. Its
/// perfectly plastic pivot webbing has nearby equilibrium paths (its collapse mechanism is not
/// unique), and at 0.625-deg steps Newton follows another one at 355 MPa, 0.04 deg of
/// springback away from what every other step gives (`tests/continuity.rs`).
pub const DEFAULT_INCREMENT_PLANE_STRAIN: f64 = 0.3125 * std::f64::consts::PI / 180.0;

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            max_increment: None,
            release_increments: 2,
            tolerance: 1e-8,
            max_iterations: 25,
            max_cutbacks: 12,
            verify_mesh: 0.0,
        }
    }
}

/// Everything that defines a [`crate::BendingPlant`]. Defaults: the paper's Al 6061 webbing,
/// `L = 6 mm`, `b = 2.5 mm`, `t = 1 mm`, `pivot` gripper with `d = L/2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Material constants.
    pub material: Material,
    /// Fiber law.
    pub section: SectionKind,
    /// Free length `L` between the jaws \[m\].
    pub length: f64,
    /// Width along the axis.
    pub width: WidthProfile,
    /// Thickness `t` \[m\].
    pub thickness: f64,
    /// Beam element formulation (`force`, the default, or `displacement`).
    #[serde(default)]
    pub element: ElementKind,
    /// Number of beam elements along `L`.
    pub elements: usize,
    /// Number of fibers (layers) through the thickness.
    pub fibers: usize,
    /// Gripper kinematics.
    pub gripper: GripperMode,
    /// Solver settings.
    pub solver: SolverSettings,
    /// Which way the webbing is bent; a file without it: `out-of-plane`.
    #[serde(default, skip_serializing_if = "BendMode::is_default")]
    pub mode: BendMode,
    /// The force-based element's beam theory; a file without it: `euler-bernoulli`.
    #[serde(default, skip_serializing_if = "BeamTheory::is_default")]
    pub beam_theory: BeamTheory,
}

/// Default number of elements (see the convergence study in the README and issue note).
pub const DEFAULT_ELEMENTS: usize = 8;
/// The length-to-thickness ratio of the default webbing, `L / t = 6`.
pub const DEFAULT_SLENDERNESS: f64 = 6.0;

/// The default mesh for a webbing of `length` and `thickness`: the default webbing's density,
/// [`DEFAULT_ELEMENTS`] per [`DEFAULT_SLENDERNESS`] thicknesses ([`mesh_at_density`]).
pub fn elements_for(length: f64, thickness: f64) -> usize {
    mesh_at_density(
        DEFAULT_ELEMENTS as f64 / DEFAULT_SLENDERNESS,
        length,
        thickness,
    )
}

/// A mesh of `density` elements per thickness along a webbing of `length` and `thickness`:
/// `ceil(density L / t)` rounded up to an even count, at least 4 and at most
/// [`MAX_ELEMENTS`]. A plastic hinge is a few thicknesses long whatever the length, so a fixed
/// element count under-resolves long webbings. Even, because the pivot gripper's webbing forms
/// a hinge at mid-length, which a node must resolve: with an element across it, the
/// springback of a 20-deg bend is 1.5-3 % off the converged value whatever the element count
/// (odd meshes converge to it from one side, even ones within 0.3 %), and it jumped by that
/// much wherever a thickness change moved the count from even to odd.
pub fn mesh_at_density(density: f64, length: f64, thickness: f64) -> usize {
    // `- 1e-9`: a ratio that is an integer up to rounding (8 / 0.8) does not gain an element.
    let n = (density * length / thickness - 1e-9).ceil();
    if n.is_finite() {
        let n = n.clamp(4.0, MAX_ELEMENTS as f64) as usize;
        n + n % 2
    } else {
        DEFAULT_ELEMENTS
    }
}

/// Largest number of elements accepted (finer pivot-mode meshes of the perfectly plastic
/// webbing stall at the fibers' yield kinks).
pub const MAX_ELEMENTS: usize = 96;
/// Default number of fibers (see the convergence study in the README and issue note).
pub const DEFAULT_FIBERS: usize = 24;

impl Default for PlantConfig {
    fn default() -> Self {
        let length = 6.0e-3;
        Self {
            material: Material::AL6061,
            section: SectionKind::Uniaxial,
            length,
            width: WidthProfile::Uniform { width: 2.5e-3 },
            thickness: 1.0e-3,
            element: ElementKind::default(),
            elements: DEFAULT_ELEMENTS,
            fibers: DEFAULT_FIBERS,
            gripper: GripperMode::Pivot {
                distance: 0.5 * length,
            },
            solver: SolverSettings::default(),
            mode: BendMode::OutOfPlane,
            beam_theory: BeamTheory::EulerBernoulli,
        }
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), FeError> {
    if !v.is_finite() {
        return Err(FeError::InvalidConfig {
            field,
            reason: format!("must be a finite number, got {v}"),
        });
    }
    if v <= 0.0 {
        return Err(FeError::InvalidConfig {
            field,
            reason: format!("must be positive, got {v}"),
        });
    }
    Ok(())
}

impl PlantConfig {
    /// The loading increment \[rad\]: `solver.max_increment` if set, else the section's default
    /// ([`DEFAULT_INCREMENT_UNIAXIAL`], [`DEFAULT_INCREMENT_PLANE_STRAIN`]).
    pub fn max_increment(&self) -> f64 {
        self.solver.max_increment.unwrap_or(match self.section {
            SectionKind::Uniaxial => DEFAULT_INCREMENT_UNIAXIAL,
            SectionKind::PlaneStrain => DEFAULT_INCREMENT_PLANE_STRAIN,
        })
    }

    /// The same config with its loading increment set to the one it resolves to
    /// ([`PlantConfig::max_increment`]): what a record of the run (`meta.json`) holds.
    pub fn resolved(mut self) -> Self {
        self.solver.max_increment = Some(self.max_increment());
        self
    }

    /// The same config with the `free` (pure moment) gripper.
    pub fn free(mut self) -> Self {
        self.gripper = GripperMode::Free;
        self
    }

    /// The config in the bending plane's own frame, the one the beam and the solid are built
    /// from: the section's depth (through which its fibers are integrated and about whose
    /// mid-plane it bends) as `thickness`, its breadth as `width`, the mode `out-of-plane`.
    /// Out of plane that is the config itself; in plane the width `b` is the depth and the
    /// thickness `t` the breadth (a uniform width; [`PlantConfig::validate`] refuses a
    /// tapered one in plane).
    pub fn bending_frame(&self) -> PlantConfig {
        match self.mode {
            BendMode::OutOfPlane => *self,
            BendMode::InPlane => PlantConfig {
                width: WidthProfile::Uniform {
                    width: self.thickness,
                },
                thickness: self.width.min(),
                mode: BendMode::OutOfPlane,
                ..*self
            },
        }
    }

    /// Gardiner constant `c = S L / (E h)` \[rad\] for the section's depth `h` (the thickness
    /// `t` out of plane, the width `b` in plane), with the effective modulus and flow stress
    /// of the section kind (`E/(1-nu^2)` and `2S/sqrt(3)` in plane strain).
    pub fn gardiner_c(&self) -> f64 {
        self.material.flow_stress(self.section) * self.length
            / (self.material.effective_modulus(self.section) * self.bending_frame().thickness)
    }

    /// The same config with the constants of `grade`.
    pub fn with_grade(mut self, grade: Grade) -> Self {
        self.material = grade.material();
        self
    }

    /// The named grade whose constants the material has exactly, if any (`None`: custom).
    pub fn grade(&self) -> Option<Grade> {
        Grade::ALL
            .into_iter()
            .find(|g| g.material() == self.material)
    }

    /// The relative spread of the springback between lots of this plant's grade
    /// ([`crate::GradeRange::springback_spread`] with the sheet's tolerance
    /// [`crate::THICKNESS_TOLERANCE`]); `None` for a custom material.
    pub fn springback_spread(&self) -> Option<f64> {
        self.grade()
            .map(|g| g.range().springback_spread(crate::THICKNESS_TOLERANCE))
    }

    /// Checks every field; the error names the first invalid one.
    pub fn validate(&self) -> Result<(), FeError> {
        let m = &self.material;
        positive("youngs_modulus", m.youngs_modulus)?;
        positive("yield_stress", m.yield_stress)?;
        if !m.hardening_modulus.is_finite() || m.hardening_modulus < 0.0 {
            return Err(FeError::InvalidConfig {
                field: "hardening_modulus",
                reason: format!("must be a finite number >= 0, got {}", m.hardening_modulus),
            });
        }
        if m.hardening_modulus > 0.0 && self.section == SectionKind::PlaneStrain {
            return Err(FeError::InvalidConfig {
                field: "hardening_modulus",
                reason: "hardening is implemented for the uniaxial section only; use \
                         --section uniaxial or a hardening modulus of 0"
                    .into(),
            });
        }
        if !m.poisson.is_finite() || m.poisson <= -1.0 || m.poisson >= 0.5 {
            return Err(FeError::InvalidConfig {
                field: "poisson",
                reason: format!("must lie in (-1, 0.5), got {}", m.poisson),
            });
        }
        positive("length", self.length)?;
        positive("thickness", self.thickness)?;
        match self.width {
            WidthProfile::Uniform { width } => positive("width", width)?,
            WidthProfile::Linear { start, end } => {
                positive("width.start", start)?;
                positive("width.end", end)?;
            }
        }
        if self.beam_theory == BeamTheory::Timoshenko && self.element != ElementKind::Force {
            return Err(FeError::InvalidConfig {
                field: "beam_theory",
                reason: "the Timoshenko shear flexibility is implemented in the force-based \
                         element only; use --element force"
                    .into(),
            });
        }
        if self.mode == BendMode::InPlane {
            if let WidthProfile::Linear { .. } = self.width {
                return Err(FeError::InvalidConfig {
                    field: "mode",
                    reason: "in-plane bending needs a uniform width (a tapered webbing's depth \
                             would vary along it)"
                        .into(),
                });
            }
            if self.section == SectionKind::PlaneStrain {
                return Err(FeError::InvalidConfig {
                    field: "mode",
                    reason: "in-plane bending loads the thin strip in plane stress: use the \
                             uniaxial section"
                        .into(),
                });
            }
        }
        if self.elements == 0 || self.elements > MAX_ELEMENTS {
            return Err(FeError::InvalidConfig {
                field: "elements",
                reason: format!(
                    "must be between 1 and {MAX_ELEMENTS}, got {} (on finer meshes the \
                     perfectly plastic hinge localises in one element and Newton stalls at \
                     the fibers' yield kinks)",
                    self.elements
                ),
            });
        }
        if self.fibers < 2 || self.fibers > 10_000 {
            return Err(FeError::InvalidConfig {
                field: "fibers",
                reason: format!("must be between 2 and 10000, got {}", self.fibers),
            });
        }
        if let GripperMode::Pivot { distance } = self.gripper {
            positive("pivot_distance", distance)?;
            if distance > self.length {
                return Err(FeError::InvalidConfig {
                    field: "pivot_distance",
                    reason: format!(
                        "the pivot must lie on the strip, 0 < d <= L = {} m, got {distance}",
                        self.length
                    ),
                });
            }
        }
        let s = &self.solver;
        if let Some(inc) = s.max_increment {
            positive("solver.max_increment", inc)?;
        }
        positive("solver.tolerance", s.tolerance)?;
        if !s.verify_mesh.is_finite() || s.verify_mesh < 0.0 {
            return Err(FeError::InvalidConfig {
                field: "solver.verify_mesh",
                reason: format!("must be a finite fraction >= 0, got {}", s.verify_mesh),
            });
        }
        if s.release_increments == 0 {
            return Err(FeError::InvalidConfig {
                field: "solver.release_increments",
                reason: "must be at least 1".into(),
            });
        }
        if s.max_iterations == 0 {
            return Err(FeError::InvalidConfig {
                field: "solver.max_iterations",
                reason: "must be at least 1".into(),
            });
        }
        if s.max_cutbacks > 40 {
            return Err(FeError::InvalidConfig {
                field: "solver.max_cutbacks",
                reason: format!("must be at most 40, got {}", s.max_cutbacks),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loading_step_is_the_sections_unless_set() {
        let c = PlantConfig::default();
        assert_eq!(c.solver.max_increment, None);
        assert_eq!(c.max_increment(), DEFAULT_INCREMENT_UNIAXIAL);
        assert!((DEFAULT_INCREMENT_UNIAXIAL.to_degrees() - 0.625).abs() < 1e-12);
        let ps = PlantConfig {
            section: SectionKind::PlaneStrain,
            ..c
        };
        assert_eq!(ps.max_increment(), DEFAULT_INCREMENT_PLANE_STRAIN);
        assert!((DEFAULT_INCREMENT_PLANE_STRAIN.to_degrees() - 0.3125).abs() < 1e-12);
        // A set step is kept whatever the section; `resolved` records the one in use.
        let mut set = ps;
        set.solver.max_increment = Some(1e-3);
        assert_eq!(set.max_increment(), 1e-3);
        assert_eq!(
            ps.resolved().solver.max_increment,
            Some(DEFAULT_INCREMENT_PLANE_STRAIN)
        );
        assert_eq!(set.resolved(), set);
        // Unset, the field is absent from a record, and a record without it reads as unset.
        let json = serde_json::to_string(&c).unwrap();
        assert!(!json.contains("max_increment"), "{json}");
        assert_eq!(serde_json::from_str::<PlantConfig>(&json).unwrap(), c);
        let json = serde_json::to_string(&set).unwrap();
        assert_eq!(serde_json::from_str::<PlantConfig>(&json).unwrap(), set);
        let mut bad = c;
        bad.solver.max_increment = Some(-1.0);
        assert!(matches!(
            bad.validate(),
            Err(FeError::InvalidConfig {
                field: "solver.max_increment",
                ..
            })
        ));
    }
}
