//! # datagen
//!
//! Runs the FE plant to produce the springback dataset of triplets `(x[k], u[k], x[k+1])`.
//!
//! * [`plan`]: the sampling plan (sequence lengths and input mixture, one seeded stream per
//!   sequence);
//! * [`checkpoint`]: per-sequence checkpoints, so an interrupted run resumes;
//! * [`generate`]: the settings ([`GenerateConfig`], TOML), the parallel run, shards and merge;
//! * [`slurm`]: the run as a SLURM job array and its merge;
//! * [`dataset`]: the files (`triplets.csv`, `meta.json`): validated reading, atomic writing,
//!   summary (used by bench and the workspace tests);
//! * [`PlantArgs`]: the plant's command-line flags shared by every subcommand, and
//!   [`run_sequence`] for `datagen bend`.

use std::path::PathBuf;

use fe_plant::{AnyPlant, Backend, BendOutcome, FeError, PlantConfig, SolidSettings};

pub mod checkpoint;
pub mod cli_out;
pub mod dataset;
pub mod generate;
pub mod job;
pub mod layers;
pub mod plan;
mod plant_args;
pub mod slurm;
mod solid_args;

pub use dataset::{Dataset, Meta, Triplet};
pub use generate::{GenerateConfig, Shard};
pub use plan::SamplingPlan;
pub use plant_args::PlantArgs;
pub use solid_args::BackendArgs;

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
    /// A setting of the config has an invalid value.
    #[error("invalid config value `{field}`: {reason}")]
    Config {
        /// The field, dotted (e.g. `plan.max_bends`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A TOML config file could not be parsed (unknown key, wrong type, syntax).
    #[error("config file {}: {reason}", path.display())]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and key.
        reason: String,
    },
    /// A file or folder could not be read or written.
    #[error("{}: {reason}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A dataset file is malformed.
    #[error("{}{}: {reason}", .path.display(), line_suffix(*.line))]
    Data {
        /// The file.
        path: PathBuf,
        /// 1-based line (0: the file as a whole).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Shards cannot be merged.
    #[error("merge: {0}")]
    Merge(String),
    /// More sequences were lost to FE failures than allowed.
    #[error("{lost} sequences lost to FE failures, more than --max-lost {allowed} (by default a quarter of the sequences); nothing written (first: {first})")]
    TooManyLost {
        /// Sequences lost.
        lost: usize,
        /// Allowed.
        allowed: usize,
        /// The first failure.
        first: String,
    },
    /// The FE plant failed on a bend.
    #[error("bend {step} (u = {u_deg} deg) failed: {source}")]
    Bend {
        /// 0-based index of the bend in its sequence.
        step: usize,
        /// The bending input \[deg\].
        u_deg: f64,
        /// The plant's error.
        source: FeError,
    },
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

/// Runs one bend sequence `u_deg` on a virgin webbing of `cfg`, handing every outcome to
/// `each` as it comes (so a caller can print the bends that succeeded before one fails), and
/// returning them all; the first failure ends the sequence with its error.
pub fn run_sequence_with(
    cfg: PlantConfig,
    u_deg: &[f64],
    each: impl FnMut(usize, &BendOutcome) -> Result<(), DatagenError>,
) -> Result<Vec<BendOutcome>, DatagenError> {
    run_sequence_on(cfg, Backend::Beam, &SolidSettings::default(), u_deg, each)
}

/// [`run_sequence_with`] on either backend (`solid` is used by the solid only).
pub fn run_sequence_on(
    cfg: PlantConfig,
    backend: Backend,
    solid: &SolidSettings,
    u_deg: &[f64],
    mut each: impl FnMut(usize, &BendOutcome) -> Result<(), DatagenError>,
) -> Result<Vec<BendOutcome>, DatagenError> {
    let mut plant = AnyPlant::new(cfg, backend, solid).map_err(|e| DatagenError::Flag {
        flag: match e {
            FeError::Solid { .. } => "ccx",
            _ => "config",
        },
        reason: e.to_string(),
    })?;
    let mut out = Vec::with_capacity(u_deg.len());
    for (step, &u) in u_deg.iter().enumerate() {
        let o = plant
            .bend(u.to_radians())
            .map_err(|source| DatagenError::Bend {
                step,
                u_deg: u,
                source,
            })?;
        each(step, &o)?;
        out.push(o);
    }
    Ok(out)
}

/// Runs one bend sequence `u_deg` on a virgin webbing of `cfg`, returning every outcome.
pub fn run_sequence(cfg: PlantConfig, u_deg: &[f64]) -> Result<Vec<BendOutcome>, DatagenError> {
    run_sequence_with(cfg, u_deg, |_, _| Ok(()))
}

/// `:N` for a line number, nothing for 0 (the file as a whole).
fn line_suffix(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}")
    }
}
