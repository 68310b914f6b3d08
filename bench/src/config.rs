//! Every setting of `bench` in one TOML file (`bench print-config` writes it, `--config FILE`
//! reads it): the defaults, then the file, then the flags. A file may hold only some keys;
//! a misspelt key is an error naming it. Each section is the very settings struct whose
//! fields are also the command's flags ([`datagen::layers`] merges the layers).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::control::ControlSettings;
use crate::cv::CvSettings;
use crate::eval::EvalSettings;
use crate::BenchError;
use plate::PlateSettings;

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
    pub eval: EvalSettings,
    /// The plate study (`bench plate`; the main job's example takes its curve and
    /// controller).
    pub plate: PlateSettings,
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
            eval: EvalSettings::default(),
            plate: PlateSettings::default(),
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
    use clap::{Args, FromArgMatches};

    /// `T` parsed from no flags: the defaults the help shows.
    fn from_no_flags<T: Args + FromArgMatches>() -> T {
        let m = T::augment_args(clap::Command::new("t"))
            .try_get_matches_from(["t"])
            .unwrap();
        T::from_arg_matches(&m).unwrap()
    }

    #[test]
    fn the_flags_defaults_are_the_settings_defaults() {
        assert_eq!(from_no_flags::<CvSettings>(), CvSettings::default());
        assert_eq!(
            from_no_flags::<ControlSettings>(),
            ControlSettings::default()
        );
        assert_eq!(from_no_flags::<EvalSettings>(), EvalSettings::default());
        assert_eq!(from_no_flags::<PlateSettings>(), PlateSettings::default());
    }

    #[test]
    fn the_printed_config_reads_back_and_a_partial_one_keeps_the_defaults() {
        let d = BenchConfig::default();
        let back: BenchConfig = toml::from_str(&d.to_toml()).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.eval, EvalSettings::default());
        assert_eq!(back.plate, PlateSettings::default());
        let p: BenchConfig = toml::from_str("[mpc]\nruns = 3\n[eval]\nruns = 7\n").unwrap();
        assert_eq!((p.mpc.runs, p.eval.runs), (3, 7));
        assert_eq!(p.mpc.target_deg, d.mpc.target_deg);
        assert_eq!(p.cv, d.cv);
        let e = toml::from_str::<BenchConfig>("[mpc]\nrun = 3\n").unwrap_err();
        assert!(e.to_string().contains("run"), "{e}");
    }
}
