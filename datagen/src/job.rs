//! What a generation job is: its settings ([`GenerateConfig`]), the part of the plan a shard
//! runs ([`Shard`]) and what one sequence produced ([`SequenceResult`]). The generator
//! ([`crate::generate`]) runs jobs; the checkpoint ([`crate::checkpoint`]) records them.

use std::path::{Path, PathBuf};

use fe_plant::{Backend, PlantConfig, SolidSettings};
use serde::{Deserialize, Serialize};

use crate::dataset::{LostSequence, Triplet};
use crate::plan::SamplingPlan;
use crate::plant_args::validate_plant;
use crate::DatagenError;

/// Most worker threads a run accepts.
pub const MAX_THREADS: usize = 1024;

/// Default master seed of the committed dataset.
pub const DEFAULT_SEED: u64 = 2024;
/// Default number of triplets (the paper's 238).
pub const DEFAULT_SAMPLES: usize = 238;

/// Every setting of a dataset run: the TOML file of `--config` (unknown keys are an error) and
/// what `datagen print-config` writes. Plan angles are in degrees, the plant in SI units.
/// The flags are the top-level keys' (the plant's and the backend's flags, in the user's
/// units, are [`crate::PlantArgs`] and [`crate::BackendArgs`]).
#[derive(Debug, Clone, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenerateConfig {
    /// Output folder.
    #[arg(long, default_value_os_t = GenerateConfig::default().out)]
    pub out: PathBuf,
    /// Number of triplets.
    #[arg(long, default_value_t = GenerateConfig::default().samples)]
    pub samples: usize,
    /// Master seed; sequence `i` is drawn from stream `i` of ChaCha8 seeded with it.
    #[arg(long, default_value_t = GenerateConfig::default().seed)]
    pub seed: u64,
    /// Worker threads; 0 means all cores.
    #[arg(long, default_value_t = GenerateConfig::default().threads)]
    pub threads: usize,
    /// The sampling plan.
    #[arg(skip)]
    pub plan: SamplingPlan,
    /// The plant.
    #[arg(skip)]
    pub plant: PlantConfig,
    /// Which model bends it (`beam`, the default, or `solid`).
    #[arg(skip)]
    pub backend: Backend,
    /// The CalculiX solid's settings (used with `backend = "solid"`).
    #[arg(skip)]
    pub solid: SolidSettings,
    /// Also write the history column `loaded_max_k_rad`: each webbing's largest loaded angle
    /// before the bend (the 5-column file stays the default; [`crate::dataset::add_history`]).
    #[arg(long = "history-column")]
    pub history_column: bool,
}

impl Default for GenerateConfig {
    fn default() -> Self {
        Self {
            out: PathBuf::from("data"),
            samples: DEFAULT_SAMPLES,
            seed: DEFAULT_SEED,
            threads: 0,
            plan: SamplingPlan::default(),
            plant: PlantConfig::default(),
            backend: Backend::Beam,
            solid: SolidSettings::default(),
            history_column: false,
        }
    }
}

impl GenerateConfig {
    /// Parses a TOML config; an unknown key or a wrong type is an error naming it.
    pub fn from_toml(path: &Path, text: &str) -> Result<Self, DatagenError> {
        toml::from_str(text).map_err(|e| DatagenError::ConfigFile {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// Reads a TOML config file.
    pub fn read(path: &Path) -> Result<Self, DatagenError> {
        let text = std::fs::read_to_string(path).map_err(|e| DatagenError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Self::from_toml(path, &text)
    }

    /// The config as commented TOML (what `datagen print-config` writes).
    pub fn to_toml(&self) -> String {
        let mut body = toml::to_string(self).unwrap_or_default();
        if !body.ends_with('\n') {
            body.push('\n');
        }
        format!(
            "# datagen settings (DESIGN.md). Edit a copy and pass it with --config FILE;\n\
             # flags given on the command line override it. Unknown keys are an error.\n\
             # out: output folder; threads = 0: all cores; history_column: also write\n\
             # loaded_max_k_rad (each webbing's largest loaded angle before the bend).\n\
             # [plan]: angles in degrees. [plant]: SI units (m, Pa, rad).\n\
             # [plant.solver] max_increment (rad), when unset: the section's own loading\n\
             # increment, 0.625 deg uniaxial, 0.3125 deg plane-strain.\n\n{body}"
        )
    }

    /// Checks every setting, naming the first invalid one.
    pub fn validate(&self) -> Result<(), DatagenError> {
        if self.samples == 0 {
            return Err(DatagenError::Flag {
                flag: "samples",
                reason: "must be at least 1".into(),
            });
        }
        if self.threads > MAX_THREADS {
            return Err(DatagenError::Flag {
                flag: "threads",
                reason: format!(
                    "{} is above the maximum {MAX_THREADS} (0 means all cores)",
                    self.threads
                ),
            });
        }
        self.plan.validate()?;
        validate_plant(&self.plant)?;
        crate::solid_args::validate_solid(&self.solid)
    }

    /// Number of worker threads this config asks for.
    pub fn thread_count(&self) -> usize {
        if self.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            self.threads
        }
    }
}

/// Shard `K` of `N` (`K` from 1), parsed from `K/N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K, from 1.
    pub index: usize,
    /// N.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = DatagenError;
    fn from_str(s: &str) -> Result<Self, DatagenError> {
        let bad = |reason: String| DatagenError::Flag {
            flag: "shard",
            reason,
        };
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| bad(format!("expected K/N (e.g. 2/8), got '{s}'")))?;
        let k: usize = k
            .trim()
            .parse()
            .map_err(|_| bad(format!("K in '{s}' is not a positive integer")))?;
        let n: usize = n
            .trim()
            .parse()
            .map_err(|_| bad(format!("N in '{s}' is not a positive integer")))?;
        if n == 0 {
            return Err(bad(format!("N must be at least 1, got '{s}'")));
        }
        if k == 0 || k > n {
            return Err(bad(format!("K must be in 1..={n}, got '{s}'")));
        }
        Ok(Shard { index: k, count: n })
    }
}

impl Shard {
    /// The sequences of this shard out of `sequences`: contiguous, balanced blocks.
    pub fn range(&self, sequences: usize) -> std::ops::Range<usize> {
        let lo = (self.index - 1) * sequences / self.count;
        let hi = self.index * sequences / self.count;
        lo..hi
    }
}

/// What one sequence produced.
#[derive(Debug, Clone)]
pub struct SequenceResult {
    /// The rows, in step order.
    pub rows: Vec<Triplet>,
    /// Set when a bend failed and the sequence ended early.
    pub lost: Option<LostSequence>,
}
