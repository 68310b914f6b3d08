//! Every setting of `bench` in one TOML file (`bench print-config` writes it, `--config FILE`
//! reads it): the defaults, then the file, then the flags. A file may hold only some keys;
//! a misspelt key is an error naming it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::control::ControlSettings;
use crate::cv::CvSettings;
use crate::eval::{Batch, ControllerId, Design, EvalSettings, Start};
use crate::BenchError;
use plate::{PlateSettings, Strategy};

/// The settings of the evaluation (`bench eval`) as written in a file: lists of the ids the
/// flags take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Targets \[deg\].
    pub targets_deg: Vec<f64>,
    /// Batch names (`nominal`, `S-10%`, ...).
    pub batches: Vec<String>,
    /// Starts, one per entry (`flat`, `pre:14,8.8`).
    pub starts: Vec<String>,
    /// Noise levels \[deg\].
    pub noise_deg: Vec<f64>,
    /// Controller ids.
    pub controllers: Vec<String>,
    /// Runs per noisy cell.
    pub runs: usize,
    /// Seed of the noise streams.
    pub seed: u64,
    /// Tolerance \[deg\].
    pub tolerance_deg: f64,
    /// Most bends per run.
    pub max_bends: usize,
    /// `oat` or `full`.
    pub design: Design,
    /// GP restarts of the control model.
    pub gp_restarts: usize,
    /// Seed of the control model's fit.
    pub gp_seed: u64,
    /// The control models' GP: exact, sparse or auto.
    pub gp: mpc::GpKind,
    /// Inducing inputs of the sparse GP.
    pub inducing: usize,
    /// Worker threads (0: all cores).
    pub threads: usize,
}

/// Most worker threads `bench` accepts.
pub const MAX_THREADS: usize = 1024;

impl Default for EvalConfig {
    fn default() -> Self {
        let s = EvalSettings::default();
        Self {
            targets_deg: s.targets_deg,
            batches: s.batches.iter().map(Batch::to_string).collect(),
            starts: s.starts.iter().map(Start::to_string).collect(),
            noise_deg: s.noise_deg,
            controllers: s.controllers.iter().map(ControllerId::to_string).collect(),
            runs: s.runs,
            seed: s.seed,
            tolerance_deg: s.tolerance_deg,
            max_bends: s.max_bends,
            design: s.design,
            gp_restarts: mpc::GpEnhanced::DEFAULT_RESTARTS,
            gp_seed: mpc::GpEnhanced::DEFAULT_SEED,
            gp: mpc::GpKind::Exact,
            inducing: mpc::GpFit::default().inducing,
            threads: 0,
        }
    }
}

impl EvalConfig {
    /// How the control models' GPs are fitted.
    pub fn gp_fit(&self) -> Result<mpc::GpFit, BenchError> {
        if self.inducing == 0 {
            return Err(BenchError::Input(
                "--inducing: the sparse GP needs at least 1 inducing input".into(),
            ));
        }
        Ok(mpc::GpFit {
            kind: self.gp,
            inducing: self.inducing,
        })
    }

    /// The validated evaluation settings; a bad entry is named by its flag and value.
    pub fn settings(&self) -> Result<EvalSettings, BenchError> {
        let each = |flag: &str, v: &[String]| -> Result<Vec<String>, BenchError> {
            if v.is_empty() {
                return Err(BenchError::Input(format!("--{flag}: no value given")));
            }
            Ok(v.to_vec())
        };
        let batches = each("batches", &self.batches)?
            .iter()
            .map(|b| {
                b.parse::<Batch>()
                    .map_err(|e| BenchError::Input(format!("--batches: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut starts = Vec::new();
        for s in each("starts", &self.starts)? {
            let v =
                Start::parse_list(&s).map_err(|e| BenchError::Input(format!("--starts: {e}")))?;
            if v.len() != 1 {
                return Err(BenchError::Input(format!(
                    "--starts: '{s}' is {} starts in one entry; write one per entry",
                    v.len()
                )));
            }
            starts.extend(v);
        }
        let controllers = each("controllers", &self.controllers)?
            .iter()
            .map(|c| {
                c.parse::<ControllerId>()
                    .map_err(|e| BenchError::Input(format!("--controllers: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let s = EvalSettings {
            targets_deg: self.targets_deg.clone(),
            batches,
            starts,
            noise_deg: self.noise_deg.clone(),
            controllers,
            runs: self.runs,
            seed: self.seed,
            tolerance_deg: self.tolerance_deg,
            max_bends: self.max_bends,
            design: self.design,
            ..EvalSettings::default()
        };
        s.validate()?;
        if self.threads > MAX_THREADS {
            return Err(BenchError::Input(format!(
                "--threads: {} is above the maximum {MAX_THREADS}",
                self.threads
            )));
        }
        Ok(s)
    }
}

/// The settings of the plate study (`bench plate`) as written in a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlateConfig {
    /// The curve: a built-in name or a CSV path.
    pub curve: String,
    /// Controller id.
    pub controller: String,
    /// Eyelets (0: as many as the curve holds).
    pub eyelets: usize,
    /// Pitch \[mm\].
    pub pitch_mm: f64,
    /// Eyelet centre to hinge \[mm\] (0: half the pitch).
    pub hinge_mm: f64,
    /// Eyelet tolerance \[mm\].
    pub tolerance_mm: f64,
    /// Band of `fixed` \[deg\].
    pub tolerance_deg: f64,
    /// Largest target angle \[deg\].
    pub reach_deg: f64,
    /// Most bends per webbing.
    pub max_bends: usize,
    /// Measurement noise sd \[deg\].
    pub noise_deg: f64,
    /// Measurements averaged per finished webbing.
    pub measurements: usize,
    /// Plates per strategy.
    pub runs: usize,
    /// Seed.
    pub seed: u64,
    /// Strategy names.
    pub strategies: Vec<String>,
    /// Batch name.
    pub batch: String,
    /// Per-webbing yield scatter, sd \[%\].
    pub scatter_pct: f64,
}

impl Default for PlateConfig {
    fn default() -> Self {
        let s = PlateSettings::default();
        Self {
            curve: plate::DEFAULT_CURVE.to_string(),
            controller: s.controller.to_string(),
            eyelets: s.eyelets.unwrap_or(0),
            pitch_mm: s.pitch_mm,
            hinge_mm: s.hinge_mm.unwrap_or(0.0),
            tolerance_mm: s.tolerance_mm,
            tolerance_deg: s.tolerance_deg,
            reach_deg: s.reach_deg,
            max_bends: s.max_bends,
            noise_deg: s.noise_deg,
            measurements: s.measurements,
            runs: s.runs,
            seed: s.seed,
            strategies: s.strategies.iter().map(Strategy::to_string).collect(),
            batch: s.batch.to_string(),
            scatter_pct: s.scatter_pct,
        }
    }
}

impl PlateConfig {
    /// The settings the file describes (not yet validated: the flags go over them first).
    pub fn settings(&self) -> Result<PlateSettings, BenchError> {
        let key = |k: &str, e: String| BenchError::Input(format!("[plate] {k}: {e}"));
        Ok(PlateSettings {
            eyelets: (self.eyelets > 0).then_some(self.eyelets),
            pitch_mm: self.pitch_mm,
            hinge_mm: (self.hinge_mm != 0.0).then_some(self.hinge_mm),
            tolerance_mm: self.tolerance_mm,
            tolerance_deg: self.tolerance_deg,
            reach_deg: self.reach_deg,
            max_bends: self.max_bends,
            noise_deg: self.noise_deg,
            measurements: self.measurements,
            runs: self.runs,
            seed: self.seed,
            controller: self
                .controller
                .parse::<ControllerId>()
                .map_err(|e| key("controller", e))?,
            strategies: self
                .strategies
                .iter()
                .map(|v| v.parse::<Strategy>().map_err(|e| key("strategies", e)))
                .collect::<Result<_, _>>()?,
            batch: self.batch.parse::<Batch>().map_err(|e| key("batch", e))?,
            scatter_pct: self.scatter_pct,
        })
    }
}

/// Every setting of `bench`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BenchConfig {
    /// The dataset CSV.
    pub data: PathBuf,
    /// Report folder of the main job.
    pub out: PathBuf,
    /// Runs per noisy cell of the main job's reduced evaluation grid.
    pub main_eval_runs: usize,
    /// Plates per strategy of the main job's plate example.
    pub main_plate_runs: usize,
    /// Cross-validation.
    pub cv: CvSettings,
    /// Closed loops (`bench mpc` and the main job).
    pub mpc: ControlSettings,
    /// The blind evaluation (`bench eval`).
    pub eval: EvalConfig,
    /// The plate study (`bench plate`; the main job's example takes its curve and
    /// controller).
    pub plate: PlateConfig,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            data: PathBuf::from("data/triplets.csv"),
            out: PathBuf::from("target/report"),
            main_eval_runs: 5,
            main_plate_runs: 2,
            cv: CvSettings::default(),
            mpc: ControlSettings::default(),
            eval: EvalConfig::default(),
            plate: PlateConfig::default(),
        }
    }
}

impl BenchConfig {
    /// Reads a (possibly partial) config file.
    pub fn read(path: &Path) -> Result<Self, BenchError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| BenchError::Io(path.to_path_buf(), e.to_string()))?;
        toml::from_str(&text).map_err(|e| BenchError::Io(path.to_path_buf(), e.to_string()))
    }

    /// The defaults, or the file's settings over them.
    pub fn load(path: Option<&Path>) -> Result<Self, BenchError> {
        path.map_or_else(|| Ok(Self::default()), Self::read)
    }

    /// The config as commented TOML (what `bench print-config` writes).
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).unwrap_or_default();
        format!(
            "# bench settings (DESIGN.md). Edit a copy and pass it with --config FILE; flags\n\
             # override it, and keys left out keep their defaults. Unknown keys are an error.\n\
             # Angles in degrees; [mpc] is the main job's and bench mpc's closed loops,\n\
             # [eval] is bench eval's grid, main_eval_runs the main job's reduced grid,\n\
             # [plate] is bench plate's study (eyelets = 0: as many as the curve holds;\n\
             # hinge_mm = 0: half the pitch), main_plate_runs the main job's example.\n\n{body}"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_config_reads_back_and_a_partial_one_keeps_the_defaults() {
        let d = BenchConfig::default();
        let back: BenchConfig = toml::from_str(&d.to_toml()).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.eval.settings().unwrap(), EvalSettings::default());
        assert_eq!(back.plate.settings().unwrap(), PlateSettings::default());
        let p: BenchConfig = toml::from_str("[mpc]\nruns = 3\n[eval]\nruns = 7\n").unwrap();
        assert_eq!((p.mpc.runs, p.eval.runs), (3, 7));
        assert_eq!(p.mpc.target_deg, d.mpc.target_deg);
        assert_eq!(p.cv, d.cv);
        let e = toml::from_str::<BenchConfig>("[mpc]\nrun = 3\n").unwrap_err();
        assert!(e.to_string().contains("run"), "{e}");
    }
}
