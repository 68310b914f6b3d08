//! # datagen
//!
//! Runs the FE plant to produce bend data. Today: the plant's command-line settings
//! ([`PlantArgs`]) shared by every `datagen` subcommand, and one bend sequence
//! ([`run_sequence`], `datagen bend`). The parallel dataset generator comes with the datagen
//! issue.

use fe_plant::{
    BendOutcome, BendingPlant, FeError, GripperMode, PlantConfig, SectionKind, WidthProfile,
};

/// Errors of datagen, each naming the flag or item at fault.
#[derive(Debug, thiserror::Error)]
pub enum DatagenError {
    /// A command-line flag has an invalid value.
    #[error("invalid value for --{flag}: {reason}")]
    Flag {
        /// The flag, without dashes.
        flag: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The FE plant failed on a bend.
    #[error("bend {step} (u = {u_deg} deg) failed: {source}")]
    Bend {
        /// 0-based index of the bend in its sequence.
        step: usize,
        /// The bending input [deg].
        u_deg: f64,
        /// The plant's error.
        source: FeError,
    },
}

/// The plant's geometry, material, mesh and gripper as command-line flags (units in the names).
/// Every flag defaults to DESIGN.md's default webbing.
#[derive(Debug, Clone, clap::Args)]
pub struct PlantArgs {
    /// Gripper kinematics: `pivot` (the robot's joint) or `free` (pure moment).
    #[arg(long, default_value = "pivot", value_parser = ["pivot", "free"])]
    pub gripper: String,
    /// Free length L between the jaws [mm].
    #[arg(long, default_value_t = 6.0)]
    pub length_mm: f64,
    /// Width b [mm].
    #[arg(long, default_value_t = 2.5)]
    pub width_mm: f64,
    /// Thickness t [mm].
    #[arg(long, default_value_t = 1.0)]
    pub thickness_mm: f64,
    /// Young's modulus E [GPa].
    #[arg(long, default_value_t = 68.9)]
    pub youngs_gpa: f64,
    /// Poisson's ratio.
    #[arg(long, default_value_t = 0.33)]
    pub poisson: f64,
    /// Yield stress S [MPa].
    #[arg(long, default_value_t = 276.0)]
    pub yield_mpa: f64,
    /// Pivot distance d behind the end [mm] (pivot gripper; default L/2).
    #[arg(long)]
    pub pivot_mm: Option<f64>,
    /// Beam elements along L.
    #[arg(long, default_value_t = fe_plant::config::DEFAULT_ELEMENTS)]
    pub elements: usize,
    /// Fibers through the thickness.
    #[arg(long, default_value_t = fe_plant::config::DEFAULT_FIBERS)]
    pub fibers: usize,
    /// Fiber law: `uniaxial` (narrow strip) or `plane-strain` (wide webbing).
    #[arg(long, default_value = "uniaxial", value_parser = ["uniaxial", "plane-strain"])]
    pub section: String,
}

/// The command-line flag that sets a [`PlantConfig`] field.
fn flag_of(field: &str) -> &'static str {
    match field {
        "youngs_modulus" => "youngs-gpa",
        "yield_stress" => "yield-mpa",
        "poisson" => "poisson",
        "length" => "length-mm",
        "thickness" => "thickness-mm",
        "width" | "width.start" | "width.end" => "width-mm",
        "elements" => "elements",
        "fibers" => "fibers",
        "pivot_distance" => "pivot-mm",
        _ => "config",
    }
}

impl PlantArgs {
    /// The validated plant config; an invalid value is reported with its flag.
    pub fn to_config(&self) -> Result<PlantConfig, DatagenError> {
        let mut cfg = PlantConfig {
            length: self.length_mm * 1e-3,
            width: WidthProfile::Uniform {
                width: self.width_mm * 1e-3,
            },
            thickness: self.thickness_mm * 1e-3,
            material: fe_plant::Material {
                youngs_modulus: self.youngs_gpa * 1e9,
                poisson: self.poisson,
                yield_stress: self.yield_mpa * 1e6,
            },
            elements: self.elements,
            fibers: self.fibers,
            ..PlantConfig::default()
        };
        cfg.section = self
            .section
            .parse::<SectionKind>()
            .map_err(|reason| DatagenError::Flag {
                flag: "section",
                reason,
            })?;
        cfg.gripper = match self.gripper.as_str() {
            "free" => {
                if self.pivot_mm.is_some() {
                    return Err(DatagenError::Flag {
                        flag: "pivot-mm",
                        reason: "only applies to --gripper pivot".into(),
                    });
                }
                GripperMode::Free
            }
            "pivot" => GripperMode::Pivot {
                distance: self.pivot_mm.map_or(0.5 * cfg.length, |d| d * 1e-3),
            },
            other => {
                return Err(DatagenError::Flag {
                    flag: "gripper",
                    reason: format!("unknown gripper '{other}'"),
                })
            }
        };
        cfg.validate().map_err(|e| match e {
            FeError::InvalidConfig { field, reason } => DatagenError::Flag {
                flag: flag_of(field),
                reason,
            },
            other => DatagenError::Flag {
                flag: "config",
                reason: other.to_string(),
            },
        })?;
        Ok(cfg)
    }
}

/// Parses a comma-separated list of bending inputs in degrees, e.g. `10,8,5`.
pub fn parse_inputs_deg(list: &str) -> Result<Vec<f64>, DatagenError> {
    let bad = |reason: String| DatagenError::Flag {
        flag: "u-deg",
        reason,
    };
    if list.trim().is_empty() {
        return Err(bad("needs at least one input".into()));
    }
    list.split(',')
        .enumerate()
        .map(|(i, s)| {
            let v: f64 = s
                .trim()
                .parse()
                .map_err(|_| bad(format!("item {} ('{}') is not a number", i + 1, s.trim())))?;
            if !v.is_finite() {
                return Err(bad(format!("item {} is not finite", i + 1)));
            }
            Ok(v)
        })
        .collect()
}

/// Runs one bend sequence `u_deg` on a virgin webbing of `cfg`, returning every outcome.
pub fn run_sequence(cfg: PlantConfig, u_deg: &[f64]) -> Result<Vec<BendOutcome>, DatagenError> {
    let mut plant = BendingPlant::new(cfg).map_err(|e| DatagenError::Flag {
        flag: "config",
        reason: e.to_string(),
    })?;
    u_deg
        .iter()
        .enumerate()
        .map(|(step, &u)| {
            plant
                .bend(u.to_radians())
                .map_err(|source| DatagenError::Bend {
                    step,
                    u_deg: u,
                    source,
                })
        })
        .collect()
}
