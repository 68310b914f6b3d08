//! The subcommands of `bench`, one module each: its flags (the settings structs flattened
//! with the command's own) and what it runs. The binary only parses and dispatches.
//!
//! * [`all`]: the main job (`bench`): cross-validation, closed loops, the reduced grid, the
//!   plate example, timings and the report;
//! * [`cv`] (`bench cv`), [`mpc`] (`bench mpc`), [`eval`] (`bench eval`),
//!   [`plate`] (`bench plate`).

use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args};
use datagen::PlantArgs;

use crate::config::BenchConfig;
use crate::control::ControlSettings;
use crate::{data, report, BenchError};

/// `println!` through [`datagen::cli_out::emit`]: a closed pipe ends quietly, a write error exits 1.
macro_rules! outln {
    ($($a:tt)*) => {
        datagen::cli_out::emit("bench", &format!("{}\n", format_args!($($a)*)))
    };
}

/// `print!` through [`datagen::cli_out::emit`].
macro_rules! out {
    ($($a:tt)*) => {
        datagen::cli_out::emit("bench", &format!($($a)*))
    };
}

pub mod all;
pub mod cv;
pub mod eval;
pub mod mpc;
pub mod plate;

/// The settings file's flag (`--config FILE`).
#[derive(Args, Clone)]
pub struct ConfigArg {
    /// Settings file (TOML, see `bench print-config`): defaults < file < flags; a file may
    /// hold only some keys.
    #[arg(long)]
    config: Option<PathBuf>,
}

impl ConfigArg {
    /// `bench print-config`: every setting as TOML, the file's (if any) over the defaults.
    pub fn print(&self) -> Result<(), BenchError> {
        let c = self.load()?;
        out!("{}", c.to_toml());
        Ok(())
    }

    fn load(&self) -> Result<BenchConfig, BenchError> {
        BenchConfig::load(self.config.as_deref())
    }
}

/// The dataset's flags: the file, the plant over its `meta.json`, `c`, the measurement
/// tolerance.
#[derive(Args, Clone)]
pub struct DataArgs {
    /// The dataset CSV (`meta.json` beside it supplies the plant and c) [default:
    /// data/triplets.csv].
    #[arg(long)]
    data: Option<PathBuf>,
    /// Plant flags: override the plant of meta.json (or define it without one).
    #[command(flatten)]
    plant: PlantArgs,
    /// Gardiner constant c = S L / (E t) of data from elsewhere [rad] [default: from meta.json,
    /// or the plant flags; without either, DESIGN.md's default webbing, said on stderr].
    #[arg(long = "gardiner-c")]
    gardiner_c: Option<f64>,
    /// How far a released angle of data without meta.json may lie outside [x_k, x_k + u_k]
    /// (measurement error) [deg] [default: 0.5].
    #[arg(long = "measurement-tol-deg")]
    measurement_tol_deg: Option<f64>,
}

impl DataArgs {
    fn path(&self, cfg: &BenchConfig) -> PathBuf {
        self.data.clone().unwrap_or_else(|| cfg.data.clone())
    }
}

/// `settings` (the parsed flags, every flag's default filled in) over the file's `section`:
/// only the flags given on the command line replace the file's keys.
fn layered<T: serde::Serialize + serde::de::DeserializeOwned + Args>(
    file: &T,
    flags: &T,
    m: &ArgMatches,
    section: &str,
) -> Result<T, BenchError> {
    datagen::layers::over(file, flags, m, section).map_err(BenchError::Input)
}

/// Writes `v` as pretty JSON (with a final newline) to `path`, atomically.
fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), BenchError> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default() + "\n";
    report::write_atomic(path, text.as_bytes())
}

/// The dataset of `args` with the plant flags, if any, applied to its plant and `--gardiner-c`,
/// if given, as its Gardiner constant. An assumed `c` is said on stderr.
fn load_data(cfg: &BenchConfig, args: &DataArgs) -> Result<data::Data, BenchError> {
    let path = args.path(cfg);
    let tol = args
        .measurement_tol_deg
        .unwrap_or(data::MEASUREMENT_TOL_DEG);
    let mut d = data::load_with(&path, tol)?;
    // The rows were bent in their dataset's mode: a model of them cannot control another.
    if let (Some(m), true) = (&args.plant.mode, d.sha256.is_some()) {
        if *m != d.plant.mode.id() {
            return Err(BenchError::Input(format!(
                "--mode {m}: {} was bent {} (its meta.json); generate data of this mode with \
                 `datagen --mode {m}` and pass it with --data",
                path.display(),
                d.plant.mode
            )));
        }
    }
    if !args.plant.is_empty() {
        let plant = args.plant.apply(d.plant)?;
        d = d.with_plant(plant);
    }
    if let Some(c) = args.gardiner_c {
        d = d.with_c(c)?;
    }
    say_assumed_c(&d);
    Ok(d)
}

/// Says on stderr where `c` came from when it is assumed (data without `meta.json`).
fn say_assumed_c(d: &data::Data) {
    if d.c_assumed() {
        eprintln!(
            "bench: {}: no meta.json beside it; Gardiner c = {:.5} rad assumed from {} \
             (give --gardiner-c RAD or the plant flags)",
            d.path.display(),
            d.c,
            data::ASSUMED_C_SOURCE
        );
    }
}

/// The closed-loop settings: the file's `[mpc]` with the given flags over it, checked.
fn mpc_settings(
    cfg: &BenchConfig,
    flags: &ControlSettings,
    m: &ArgMatches,
) -> Result<ControlSettings, BenchError> {
    let s = layered(&cfg.mpc, flags, m, "mpc")?;
    s.validate()?;
    Ok(s)
}
