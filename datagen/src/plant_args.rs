//! The plant's geometry, material, mesh and gripper as command-line flags.

use fe_plant::{FeError, GripperMode, PlantConfig, SectionKind, WidthProfile};

use crate::DatagenError;

/// The plant's geometry, material, mesh and gripper as command-line flags (units in the names).
///
/// Every flag is optional: a flag that is given overrides the base config (DESIGN.md's default
/// webbing, or the `[plant]` table of a `--config` file); a flag left out keeps the base value.
/// `--length-mm` without `--pivot-mm` puts the pivot at the new `L/2` (the default pivot);
/// `--length-mm` or `--thickness-mm` without `--elements` keeps the base mesh's density in
/// elements per thickness, rounded up to an even count (`fe_plant::config::mesh_at_density`;
/// `elements_for` for the default webbing), so that the plastic hinge stays resolved.
#[derive(Debug, Clone, Default, clap::Args)]
#[command(about = None, long_about = None)]
pub struct PlantArgs {
    /// Gripper kinematics: `pivot` (the robot's joint, default) or `free` (pure moment).
    #[arg(long, value_parser = ["pivot", "free"])]
    pub gripper: Option<String>,
    /// Free length L between the jaws in mm (default 6).
    #[arg(long)]
    pub length_mm: Option<f64>,
    /// Width b in mm, uniform along the length (default 2.5).
    #[arg(long)]
    pub width_mm: Option<f64>,
    /// Thickness t in mm (default 1).
    #[arg(long)]
    pub thickness_mm: Option<f64>,
    /// Material grade: al6061 (default), ti-grade2, ti-grade4, ti6al4v, ss316l (constants and
    /// sources in `fe_plant::Grade`); --youngs-gpa, --poisson, --yield-mpa override them.
    #[arg(long)]
    pub material: Option<String>,
    /// Young's modulus E in GPa (default 68.9, Al 6061).
    #[arg(long)]
    pub youngs_gpa: Option<f64>,
    /// Poisson's ratio (default 0.33).
    #[arg(long)]
    pub poisson: Option<f64>,
    /// Yield stress S in MPa (default 276).
    #[arg(long)]
    pub yield_mpa: Option<f64>,
    /// Linear hardening: plastic modulus H in MPa (d sigma / d eps_p; default 0, perfectly
    /// plastic; uniaxial section only).
    #[arg(long)]
    pub hardening_mpa: Option<f64>,
    /// How hardening moves the yield surface: isotropic (default), kinematic (Bauschinger) or
    /// mixed (half each).
    #[arg(long, value_parser = ["isotropic", "kinematic", "mixed"])]
    pub hardening: Option<String>,
    /// Pivot distance d behind the end in mm (pivot gripper; default L/2).
    #[arg(long)]
    pub pivot_mm: Option<f64>,
    /// Beam elements along L (default 8 for L/t = 6, scaled with L/t).
    #[arg(long)]
    pub elements: Option<usize>,
    /// Beam element formulation: `force` (flexibility-based, default) or `displacement`.
    #[arg(long, value_parser = ["force", "displacement"])]
    pub element: Option<String>,
    /// Fibers through the thickness (default 24).
    #[arg(long)]
    pub fibers: Option<usize>,
    /// Mesh verification [%]: repeat every bend on a 2x refined mesh and fail a bend whose
    /// released angle differs by more than this percentage of the springback (+ 0.01 deg).
    /// Off by default; about 5x the cost.
    #[arg(long)]
    pub verify_mesh_pct: Option<f64>,
    /// Fiber law: `uniaxial` (narrow strip, default) or `plane-strain` (wide webbing).
    #[arg(long, value_parser = ["uniaxial", "plane-strain"])]
    pub section: Option<String>,
    /// Which way the webbing is bent: `out-of-plane` (about the width axis, the paper's,
    /// default) or `in-plane` (about the thickness axis, the width as the depth).
    #[arg(long, value_parser = ["out-of-plane", "in-plane"])]
    pub mode: Option<String>,
    /// Beam theory of the force-based element: `euler-bernoulli` (default) or `timoshenko`
    /// (adds the elastic shear flexibility; for deep webbings, in plane).
    #[arg(long, value_parser = ["euler-bernoulli", "timoshenko"])]
    pub beam_theory: Option<String>,
}

/// The command-line flag that sets a [`PlantConfig`] field.
pub(crate) fn flag_of(field: &str) -> &'static str {
    match field {
        "youngs_modulus" => "youngs-gpa",
        "yield_stress" => "yield-mpa",
        "hardening_modulus" => "hardening-mpa",
        "poisson" => "poisson",
        "length" => "length-mm",
        "thickness" => "thickness-mm",
        "width" | "width.start" | "width.end" => "width-mm",
        "elements" => "elements",
        "fibers" => "fibers",
        "pivot_distance" => "pivot-mm",
        "solver.verify_mesh" => "verify-mesh-pct",
        "mode" => "mode",
        "beam_theory" => "beam-theory",
        _ => "config",
    }
}

impl PlantArgs {
    /// `true` when no plant flag is given (the base config is used as it is).
    pub fn is_empty(&self) -> bool {
        self.gripper.is_none()
            && self.length_mm.is_none()
            && self.width_mm.is_none()
            && self.thickness_mm.is_none()
            && self.material.is_none()
            && self.youngs_gpa.is_none()
            && self.poisson.is_none()
            && self.yield_mpa.is_none()
            && self.hardening_mpa.is_none()
            && self.hardening.is_none()
            && self.pivot_mm.is_none()
            && self.elements.is_none()
            && self.element.is_none()
            && self.fibers.is_none()
            && self.section.is_none()
            && self.verify_mesh_pct.is_none()
            && self.mode.is_none()
            && self.beam_theory.is_none()
    }

    /// Each numeric flag checked in the unit the user typed it in, so that a message quotes
    /// the value as given (`--thickness-mm: -1 ...`, not the metres it becomes).
    fn check_units(&self) -> Result<(), DatagenError> {
        let positive = [
            ("length-mm", self.length_mm, "mm"),
            ("width-mm", self.width_mm, "mm"),
            ("thickness-mm", self.thickness_mm, "mm"),
            ("youngs-gpa", self.youngs_gpa, "GPa"),
            ("yield-mpa", self.yield_mpa, "MPa"),
            ("pivot-mm", self.pivot_mm, "mm"),
        ];
        for (flag, v, unit) in positive {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(DatagenError::Flag {
                        flag,
                        reason: format!("{v} is not a positive number of {unit}"),
                    });
                }
            }
        }
        for (flag, v) in [
            ("hardening-mpa", self.hardening_mpa),
            ("verify-mesh-pct", self.verify_mesh_pct),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(DatagenError::Flag {
                        flag,
                        reason: format!("{v} must be finite and >= 0"),
                    });
                }
            }
        }
        if let Some(v) = self.poisson {
            if !(v.is_finite() && v > -1.0 && v < 0.5) {
                return Err(DatagenError::Flag {
                    flag: "poisson",
                    reason: format!("{v} is not in (-1, 0.5)"),
                });
            }
        }
        Ok(())
    }

    /// DESIGN.md's default webbing with these flags applied, validated.
    pub fn to_config(&self) -> Result<PlantConfig, DatagenError> {
        self.apply(PlantConfig::default())
    }

    /// `base` with the given flags applied, validated; an invalid value is reported with its
    /// flag.
    pub fn apply(&self, base: PlantConfig) -> Result<PlantConfig, DatagenError> {
        self.check_units()?;
        let mut cfg = base;
        if let Some(v) = self.length_mm {
            cfg.length = v * 1e-3;
        }
        if let Some(v) = self.width_mm {
            cfg.width = WidthProfile::Uniform { width: v * 1e-3 };
        }
        if let Some(v) = self.thickness_mm {
            cfg.thickness = v * 1e-3;
        }
        if let Some(m) = &self.material {
            let grade: fe_plant::Grade = m.parse().map_err(|reason| DatagenError::Flag {
                flag: "material",
                reason,
            })?;
            cfg.material = grade.material();
        }
        if let Some(v) = self.youngs_gpa {
            cfg.material.youngs_modulus = v * 1e9;
        }
        if let Some(v) = self.poisson {
            cfg.material.poisson = v;
        }
        if let Some(v) = self.yield_mpa {
            cfg.material.yield_stress = v * 1e6;
        }
        if let Some(v) = self.hardening_mpa {
            cfg.material.hardening_modulus = v * 1e6;
        }
        if let Some(h) = &self.hardening {
            cfg.material.hardening = h.parse().map_err(|reason| DatagenError::Flag {
                flag: "hardening",
                reason,
            })?;
        }
        if let Some(v) = self.elements {
            cfg.elements = v;
        } else if self.length_mm.is_some() || self.thickness_mm.is_some() {
            let density = base.elements as f64 * base.thickness / base.length;
            cfg.elements = fe_plant::config::mesh_at_density(density, cfg.length, cfg.thickness);
        }
        if let Some(s) = &self.element {
            cfg.element = s.parse().map_err(|reason| DatagenError::Flag {
                flag: "element",
                reason,
            })?;
        }
        if let Some(v) = self.fibers {
            cfg.fibers = v;
        }
        if let Some(v) = self.verify_mesh_pct {
            cfg.solver.verify_mesh = v / 100.0;
        }
        if let Some(t) = &self.beam_theory {
            cfg.beam_theory = t.parse().map_err(|reason| DatagenError::Flag {
                flag: "beam-theory",
                reason,
            })?;
        }
        if let Some(m) = &self.mode {
            cfg.mode = m.parse().map_err(|reason| DatagenError::Flag {
                flag: "mode",
                reason,
            })?;
        }
        if let Some(s) = &self.section {
            cfg.section = s
                .parse::<SectionKind>()
                .map_err(|reason| DatagenError::Flag {
                    flag: "section",
                    reason,
                })?;
        }
        let gripper = self.gripper.as_deref().unwrap_or(match base.gripper {
            GripperMode::Free => "free",
            GripperMode::Pivot { .. } => "pivot",
        });
        cfg.gripper = match gripper {
            "free" => {
                if self.pivot_mm.is_some() {
                    return Err(DatagenError::Flag {
                        flag: "pivot-mm",
                        reason: "only applies to --gripper pivot".into(),
                    });
                }
                GripperMode::Free
            }
            "pivot" => {
                let distance = match (self.pivot_mm, base.gripper) {
                    (Some(d), _) => d * 1e-3,
                    (None, GripperMode::Pivot { distance }) if self.length_mm.is_none() => distance,
                    _ => 0.5 * cfg.length,
                };
                GripperMode::Pivot { distance }
            }
            other => {
                return Err(DatagenError::Flag {
                    flag: "gripper",
                    reason: format!("unknown gripper '{other}'"),
                })
            }
        };
        validate_plant(&cfg)?;
        Ok(cfg)
    }
}

/// Validates a plant config, naming the flag of an invalid field.
pub(crate) fn validate_plant(cfg: &PlantConfig) -> Result<(), DatagenError> {
    cfg.validate().map_err(|e| match e {
        FeError::InvalidConfig { field, reason } => DatagenError::Flag {
            flag: flag_of(field),
            reason: format!("{reason} (config field `plant.{field}`)"),
        },
        other => DatagenError::Flag {
            flag: "config",
            reason: other.to_string(),
        },
    })
}
