//! `bench`: the paper's evaluation.
//!
//! * `bench [--data FILE] [--out DIR]` (the main job): cross-validation, closed loops,
//!   timings, and the report in `target/report/` (`report.md`, `results.json`, CSVs, SVGs);
//! * `bench cv --data FILE [--trials N] [--folds K] [--seed S] [--restarts R] [--json FILE]`;
//! * `bench mpc [--data FILE] [--runs N] [--target-deg D] [--noise-deg SD] [--qr 10,1000]
//!   [--tail zero,hold] [--model gardiner,gp] [--seed S] [--json FILE]`.
//!
//! Each prints a short table. Errors exit with code 2.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use bench::config::{BenchConfig, EvalConfig};
use bench::control::{self, ControlSettings};
use bench::cv::{self, CvSettings};
use bench::eval::{self, ControllerId, Design, EvalSettings, Start};
use bench::studies::{
    bar, control_study, cv_histories, eval_study, gp_said, history_gp, history_gp_fit, log,
    models_of, plate_study,
};
use bench::{data, report, timing, BenchError};
use clap::{Args, Parser, Subcommand};
use datagen::PlantArgs;
use mpc::Tail;
use plate::{curve::Curve, PlateSettings, Strategy};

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

#[derive(Parser)]
#[command(
    name = "bench",
    version,
    about = "springback-mpc: the paper's evaluation (prediction, control, timings)",
    args_conflicts_with_subcommands = true,
    allow_negative_numbers = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    all: AllArgs,
}

#[derive(Args, Clone)]
struct ConfigArg {
    /// Settings file (TOML, see `bench print-config`): defaults < file < flags; a file may
    /// hold only some keys.
    #[arg(long)]
    config: Option<PathBuf>,
}

impl ConfigArg {
    fn load(&self) -> Result<BenchConfig, BenchError> {
        BenchConfig::load(self.config.as_deref())
    }
}

#[derive(Args, Clone)]
struct DataArgs {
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

/// Sets `$dst` to `$src` when the flag was given.
macro_rules! over {
    ($dst:expr, $src:expr) => {
        if let Some(v) = $src.clone() {
            $dst = v;
        }
    };
}

#[derive(Args, Clone)]
struct CvArgs {
    /// Random train/test splits [default: 4].
    #[arg(long)]
    trials: Option<usize>,
    /// Test fraction of each split [default: 0.2].
    #[arg(long)]
    test_fraction: Option<f64>,
    /// Folds of the k-fold run (0 or 1: none) [default: 5].
    #[arg(long)]
    folds: Option<usize>,
    /// Seed of the splits and the GP restarts [default: 2024].
    #[arg(long = "cv-seed")]
    cv_seed: Option<u64>,
    /// GP restarts per fit [default: 20].
    #[arg(long)]
    restarts: Option<usize>,
    /// The residual GP: exact, sparse, or auto (exact up to 2,000 training rows, sparse
    /// above; the output says which) [default: exact].
    #[arg(long)]
    gp: Option<mpc::GpKind>,
    /// Inducing inputs of the sparse GP [default: 128].
    #[arg(long)]
    inducing: Option<usize>,
}

impl CvArgs {
    fn settings(&self, cfg: &BenchConfig) -> CvSettings {
        let mut s = cfg.cv;
        over!(s.trials, self.trials);
        over!(s.test_fraction, self.test_fraction);
        over!(s.folds, self.folds);
        over!(s.seed, self.cv_seed);
        over!(s.restarts, self.restarts);
        over!(s.gp, self.gp);
        over!(s.inducing, self.inducing);
        s
    }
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

fn parse_list<T>(
    flag: &str,
    s: &str,
    f: impl Fn(&str) -> Result<T, String>,
) -> Result<Vec<T>, BenchError> {
    s.split(',')
        .map(|v| f(v.trim()).map_err(|e| BenchError::Input(format!("--{flag}: {e}"))))
        .collect()
}

fn numbers(flag: &str, s: &str) -> Result<Vec<f64>, BenchError> {
    parse_list(flag, s, |v| {
        v.parse::<f64>()
            .map_err(|_| format!("'{v}' is not a number"))
    })
}

#[derive(Args, Clone)]
struct MpcArgs {
    /// Noisy runs per configuration [default: 10].
    #[arg(long)]
    runs: Option<usize>,
    /// Target angle [deg] (also the upper state bound) [default: 20].
    #[arg(long)]
    target_deg: Option<f64>,
    /// Tolerance [deg] [default: 0.65].
    #[arg(long)]
    tolerance_deg: Option<f64>,
    /// Most bends per webbing [default: 5].
    #[arg(long)]
    max_bends: Option<usize>,
    /// Measurement noise sd of the noisy runs [deg] [default: 0.08].
    #[arg(long)]
    noise_deg: Option<f64>,
    /// Q/R values, comma separated (Q = Qf, R = 1) [default: 10,1000].
    #[arg(long)]
    qr: Option<String>,
    /// Control-horizon conventions, comma separated: zero, hold [default: zero,hold].
    #[arg(long)]
    tail: Option<String>,
    /// Models, comma separated: gardiner, gp [default: gardiner,gp].
    #[arg(long)]
    model: Option<String>,
    /// Seed of the first noisy run [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Prediction horizon P [default: 2].
    #[arg(long)]
    horizon: Option<usize>,
    /// Control horizon M [default: 1].
    #[arg(long)]
    control_horizon: Option<usize>,
    /// GP restarts of the control model [default: 10].
    #[arg(long = "gp-restarts")]
    gp_restarts: Option<usize>,
    /// Seed of the control model's fit [default: 2024].
    #[arg(long)]
    gp_seed: Option<u64>,
    /// Controller ids, comma separated, as `bench eval` names them (gp-chance,
    /// gp-chance-online, gph-chance, gph-chance-online, gardiner-chance, oracle, secant,
    /// gardiner, gp, gph, MODEL-TAIL-qrN[-mM]):
    /// run these on the matched plant instead of the model x tail x Q/R study, one noise-free
    /// and `--runs` noisy episodes each, with paired noise draws.
    #[arg(long)]
    controllers: Option<String>,
}

impl MpcArgs {
    fn settings(&self, cfg: &BenchConfig) -> Result<ControlSettings, BenchError> {
        let mut s = cfg.mpc.clone();
        over!(s.target_deg, self.target_deg);
        over!(s.tolerance_deg, self.tolerance_deg);
        over!(s.max_bends, self.max_bends);
        over!(s.noise_deg, self.noise_deg);
        over!(s.runs, self.runs);
        over!(s.seed, self.seed);
        if let Some(v) = &self.qr {
            s.q_over_r = numbers("qr", v)?;
        }
        if let Some(v) = &self.tail {
            s.tails = parse_list("tail", v, |t| t.parse::<Tail>())?;
        }
        if let Some(v) = &self.model {
            s.models = parse_list("model", v, |m| m.parse::<control::ModelKind>())?;
        }
        over!(s.horizon, self.horizon);
        over!(s.control_horizon, self.control_horizon);
        over!(s.restarts, self.gp_restarts);
        over!(s.gp_seed, self.gp_seed);
        s.validate()?;
        Ok(s)
    }
}

#[derive(Args, Clone)]
struct EvalArgs {
    /// Targets [deg], comma separated; those above 30 are reported as extrapolation
    /// [default: 5,10,15,20,25,30,35,40].
    #[arg(long = "targets-deg")]
    targets_deg: Option<String>,
    /// Plant batches, comma separated; the first is the core of the `oat` design [default:
    /// nominal,S-10%,S+10%,S-20%,S+20%,t-5%,t+5%,E-5%,E+5%,d-20%,d+20%,fine-mesh,free-gripper].
    #[arg(long)]
    batches: Option<String>,
    /// Starts, comma separated: flat, pre:U1[,U2...] (inputs in deg); the first is the core
    /// [default: flat,pre:8,pre:14,pre:14,8.8,pre:25,-8].
    #[arg(long)]
    starts: Option<String>,
    /// Measurement noise sd [deg], comma separated; the first is the core [default:
    /// 0.08,0,0.2].
    #[arg(long = "noise-deg")]
    noise_deg: Option<String>,
    /// Controllers, comma separated: gardiner, gp, gph, MODEL-TAIL-qrN[-mM] (gardiner|gp|gph,
    /// zero|hold), gp-chance, gp-chance-online, gph-chance, gph-chance-online,
    /// gardiner-chance, oracle, secant (gph: the history-aware GP) [default: the eight eq.-7
    /// configurations, the five chance controllers, oracle, secant].
    #[arg(long)]
    controllers: Option<String>,
    /// Runs per noisy cell (a noise-free cell is deterministic and runs once) [default: 100].
    #[arg(long)]
    runs: Option<usize>,
    /// Seed of the noise streams [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Tolerance [deg] [default: 0.65].
    #[arg(long = "tolerance-deg")]
    tolerance_deg: Option<f64>,
    /// Most bends per run [default: 5].
    #[arg(long = "max-bends")]
    max_bends: Option<usize>,
    /// oat: each axis varied alone around the core, crossed with every target; full: the
    /// full factorial [default: oat].
    #[arg(long)]
    design: Option<String>,
    /// GP restarts of the control model [default: 10].
    #[arg(long = "gp-restarts")]
    gp_restarts: Option<usize>,
    /// Seed of the control model's fit [default: 2024].
    #[arg(long = "gp-seed")]
    gp_seed: Option<u64>,
    /// The control models' GP: exact, sparse, or auto (exact up to 2,000 training rows)
    /// [default: exact].
    #[arg(long)]
    gp: Option<mpc::GpKind>,
    /// Inducing inputs of the sparse GP [default: 128].
    #[arg(long)]
    inducing: Option<usize>,
    /// Worker threads (0: all cores) [default: 0].
    #[arg(long)]
    threads: Option<usize>,
    /// The plant the controllers bend: beam, or solid (CalculiX; sim-to-real: the models stay
    /// beam-trained). `solid` has its own small grid: targets 10,20, batch nominal, start
    /// flat, noise 0.08, 3 runs, controllers gardiner,gp,gp-chance,gp-chance-online,secant;
    /// the grid flags override it [default: beam].
    #[arg(long, value_parser = ["beam", "solid"])]
    plant: Option<String>,
    /// Solid mesh, LENGTHxHALF_WIDTHxTHICKNESS divisions [default: 24x2x8].
    #[arg(long = "solid-mesh")]
    solid_mesh: Option<String>,
    /// The CalculiX binary [default: ccx].
    #[arg(long)]
    ccx: Option<String>,
    /// Multi-fidelity: a dataset (triplets.csv) of the evaluated plant, e.g. a few dozen
    /// solid bends from `datagen generate --backend solid`; the GP controllers' model becomes
    /// the beam-trained one plus a GP on these bends' residuals against it
    /// (`mpc::GpEnhanced::train_on`).
    #[arg(long = "fidelity-data")]
    fidelity_data: Option<PathBuf>,
}

impl EvalArgs {
    /// `s` on the plant of `--plant`: for the solid, its small grid where no grid flag is given.
    fn on_plant(&self, mut s: EvalSettings) -> Result<EvalSettings, BenchError> {
        if self.plant.as_deref() != Some("solid") {
            if self.solid_mesh.is_some() || self.ccx.is_some() {
                return Err(BenchError::Input(
                    "--solid-mesh and --ccx apply to --plant solid".into(),
                ));
            }
            return Ok(s);
        }
        let small = EvalSettings::solid();
        if self.targets_deg.is_none() {
            s.targets_deg = small.targets_deg;
        }
        if self.batches.is_none() {
            s.batches = small.batches;
        }
        if self.starts.is_none() {
            s.starts = small.starts;
        }
        if self.noise_deg.is_none() {
            s.noise_deg = small.noise_deg;
        }
        if self.controllers.is_none() {
            s.controllers = small.controllers;
        }
        if self.runs.is_none() {
            s.runs = small.runs;
        }
        s.backend = fe_plant::Backend::Solid;
        if let Some(m) = &self.solid_mesh {
            s.solid.mesh = m
                .parse()
                .map_err(|e| BenchError::Input(format!("--solid-mesh: {e}")))?;
        }
        if let Some(c) = &self.ccx {
            s.solid.ccx = c.clone();
        }
        s.validate()?;
        fe_plant::solid::ccx_version(&s.solid.ccx)
            .map_err(|e| BenchError::Input(format!("--ccx: {e}")))?;
        Ok(s)
    }

    /// The file's (or the default) evaluation settings with the given flags over them.
    fn config(&self, cfg: &BenchConfig) -> Result<EvalConfig, BenchError> {
        let mut e = cfg.eval.clone();
        let split = |s: &str| s.split(',').map(|v| v.trim().to_string()).collect();
        if let Some(v) = &self.targets_deg {
            e.targets_deg = numbers("targets-deg", v)?;
        }
        if let Some(v) = &self.batches {
            e.batches = split(v);
        }
        if let Some(v) = &self.starts {
            e.starts = Start::parse_list(v)
                .map_err(|err| BenchError::Input(format!("--starts: {err}")))?
                .iter()
                .map(Start::to_string)
                .collect();
        }
        if let Some(v) = &self.noise_deg {
            e.noise_deg = numbers("noise-deg", v)?;
        }
        if let Some(v) = &self.controllers {
            e.controllers = split(v);
        }
        over!(e.runs, self.runs);
        over!(e.seed, self.seed);
        over!(e.tolerance_deg, self.tolerance_deg);
        over!(e.max_bends, self.max_bends);
        if let Some(v) = &self.design {
            e.design = v
                .parse::<Design>()
                .map_err(|err| BenchError::Input(format!("--design: {err}")))?;
        }
        over!(e.gp_restarts, self.gp_restarts);
        over!(e.gp_seed, self.gp_seed);
        over!(e.gp, self.gp);
        over!(e.inducing, self.inducing);
        over!(e.threads, self.threads);
        Ok(e)
    }
}

#[derive(Args, Clone)]
struct PlateArgs {
    /// The target curve: a CSV with the header `x_mm,y_mm`, or a built-in: arc, mandible,
    /// s-curve (a file of such a name: write ./NAME) [default: mandible].
    #[arg(long)]
    curve: Option<String>,
    /// The controller of every webbing, as `bench eval` names them [default:
    /// gp-chance-online].
    #[arg(long)]
    controller: Option<String>,
    /// Eyelets [default: as many as the curve holds].
    #[arg(long)]
    eyelets: Option<usize>,
    /// Eyelet centre to centre on the flat plate, in mm [default: 8].
    #[arg(long = "pitch-mm")]
    pitch_mm: Option<f64>,
    /// Eyelet centre to the webbing's hinge, in mm, at most half the pitch [default: half the
    /// pitch].
    #[arg(long = "hinge-mm")]
    hinge_mm: Option<f64>,
    /// Eyelet tolerance of the re-targeting strategies, in mm: each webbing's band is it
    /// over the hinge's lever [default: 0.1].
    #[arg(long = "tolerance-mm")]
    tolerance_mm: Option<f64>,
    /// Band of the `fixed` strategy, in deg [default: 0.65].
    #[arg(long = "tolerance-deg")]
    tolerance_deg: Option<f64>,
    /// Largest target angle of a webbing, in deg [default: 30].
    #[arg(long = "reach-deg")]
    reach_deg: Option<f64>,
    /// Most bends per webbing [default: 5].
    #[arg(long = "max-bends")]
    max_bends: Option<usize>,
    /// Measurement noise sd, in deg [default: 0.08].
    #[arg(long = "noise-deg")]
    noise_deg: Option<f64>,
    /// Measurements of a finished webbing averaged before re-targeting (independent noise
    /// draws) [default: 1].
    #[arg(long)]
    measurements: Option<usize>,
    /// Plates bent per strategy (noise seeds) [default: 10].
    #[arg(long)]
    runs: Option<usize>,
    /// Seed of the noise streams and the scatter [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Strategies, comma separated: retarget, fixed, reversed [default: all three].
    #[arg(long)]
    strategies: Option<String>,
    /// The plate's material batch, as `bench eval` names them (the model stays nominal)
    /// [default: nominal].
    #[arg(long)]
    batch: Option<String>,
    /// Per-webbing scatter of the yield stress, sd in % [default: 0].
    #[arg(long = "scatter-pct")]
    scatter_pct: Option<f64>,
    /// GP restarts of the control model [default: 10].
    #[arg(long = "gp-restarts")]
    gp_restarts: Option<usize>,
    /// Seed of the control model's fit [default: 2024].
    #[arg(long = "gp-seed")]
    gp_seed: Option<u64>,
    /// The control models' GP: exact, sparse, or auto (exact up to 2,000 training rows)
    /// [default: exact].
    #[arg(long)]
    gp: Option<mpc::GpKind>,
    /// Inducing inputs of the sparse GP [default: 128].
    #[arg(long)]
    inducing: Option<usize>,
}

impl PlateArgs {
    /// The file's (or the default) plate settings with the given flags over them, and the
    /// curve's name.
    fn settings(&self, cfg: &BenchConfig) -> Result<(PlateSettings, String), BenchError> {
        let mut s = cfg.plate.settings()?;
        if let Some(c) = &self.controller {
            s.controller = c
                .parse::<ControllerId>()
                .map_err(|e| BenchError::Input(format!("--controller: {e}")))?;
        }
        s.eyelets = self.eyelets.or(s.eyelets);
        over!(s.pitch_mm, self.pitch_mm);
        s.hinge_mm = self.hinge_mm.or(s.hinge_mm);
        over!(s.tolerance_mm, self.tolerance_mm);
        over!(s.tolerance_deg, self.tolerance_deg);
        over!(s.reach_deg, self.reach_deg);
        over!(s.max_bends, self.max_bends);
        over!(s.noise_deg, self.noise_deg);
        over!(s.measurements, self.measurements);
        over!(s.runs, self.runs);
        over!(s.seed, self.seed);
        over!(s.scatter_pct, self.scatter_pct);
        if let Some(v) = &self.strategies {
            s.strategies = parse_list("strategies", v, |t| t.parse::<Strategy>())?;
        }
        if let Some(b) = &self.batch {
            s.batch = b
                .parse::<eval::Batch>()
                .map_err(|e| BenchError::Input(format!("--batch: {e}")))?;
        }
        s.validate()?;
        let curve = self
            .curve
            .clone()
            .unwrap_or_else(|| cfg.plate.curve.clone());
        Ok((s, curve))
    }
}

#[derive(Args, Clone)]
struct AllArgs {
    #[command(flatten)]
    config: ConfigArg,
    #[command(flatten)]
    data: DataArgs,
    /// Report folder [default: target/report].
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar or progress lines.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    cv: CvArgs,
    #[command(flatten)]
    mpc: MpcArgs,
    /// Runs per noisy cell of the main job's reduced evaluation grid [default: 5].
    #[arg(long = "eval-runs")]
    eval_runs: Option<usize>,
}

#[derive(Subcommand)]
enum Command {
    /// Gardiner vs Gardiner + GP prediction RMSE over random splits and k-fold.
    #[command(allow_negative_numbers = true)]
    Cv {
        #[command(flatten)]
        config: ConfigArg,
        #[command(flatten)]
        data: DataArgs,
        #[command(flatten)]
        cv: CvArgs,
        /// GP restarts per fit, as --restarts (the name `bench eval`, `bench plate` and `cell
        /// train` give it) [default: 20].
        #[arg(long = "gp-restarts", conflicts_with = "restarts")]
        gp_restarts: Option<usize>,
        /// Write this part of results.json here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Closed loops of Gardiner-MPC and GP-MPC on the FE plant (plant flags change plant
    /// and model together: the matched study).
    #[command(allow_negative_numbers = true)]
    Mpc {
        #[command(flatten)]
        config: ConfigArg,
        #[command(flatten)]
        data: DataArgs,
        #[command(flatten)]
        mpc: MpcArgs,
        /// Write this part of results.json here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Every controller on blind plant batches, starts, noise levels and targets (paired
    /// seeds); prints the pooled tables.
    #[command(allow_negative_numbers = true)]
    Eval {
        #[command(flatten)]
        config: ConfigArg,
        /// The nominal dataset the controllers' models are trained on [default:
        /// data/triplets.csv].
        #[arg(long)]
        data: Option<PathBuf>,
        #[command(flatten)]
        eval: EvalArgs,
        /// Write `{"eval": ...}` (every cell) here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the figures and the per-run CSV into this folder.
        #[arg(long)]
        figures: Option<PathBuf>,
        /// No progress bar or progress lines.
        #[arg(long, short)]
        quiet: bool,
    },
    /// A whole plate bent to a target curve, webbing by webbing, under each strategy
    /// (re-targeting, fixed targets, reversed order); prints the table.
    #[command(allow_negative_numbers = true)]
    Plate {
        #[command(flatten)]
        config: ConfigArg,
        /// The nominal dataset the controllers' models are trained on [default:
        /// data/triplets.csv].
        #[arg(long)]
        data: Option<PathBuf>,
        #[command(flatten)]
        plate: PlateArgs,
        /// Write `{"plate": ...}` here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the bending plan (every bend) as CSV here.
        #[arg(long)]
        plan: Option<PathBuf>,
        /// Write the figure (SVG) here.
        #[arg(long)]
        figure: Option<PathBuf>,
        /// No progress lines.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Print every setting as TOML (the defaults, or a --config file's over them): edit a
    /// copy and pass it with --config.
    PrintConfig {
        #[command(flatten)]
        config: ConfigArg,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.command {
        None => run_all(&cli.all),
        Some(Command::Cv {
            config,
            data,
            mut cv,
            gp_restarts,
            json,
        }) => {
            if gp_restarts.is_some() {
                cv.restarts = gp_restarts;
            }
            config
                .load()
                .and_then(|c| run_cv(&c, &data, &cv, json.as_deref()))
        }
        Some(Command::Mpc {
            config,
            data,
            mpc,
            json,
        }) => config
            .load()
            .and_then(|c| run_mpc(&c, &data, &mpc, json.as_deref())),
        Some(Command::Eval {
            config,
            data,
            eval,
            json,
            figures,
            quiet,
        }) => config.load().and_then(|c| {
            let path = data.unwrap_or_else(|| c.data.clone());
            run_eval(&c, &path, &eval, json.as_deref(), figures.as_deref(), quiet)
        }),
        Some(Command::Plate {
            config,
            data,
            plate,
            json,
            plan,
            figure,
            quiet,
        }) => config.load().and_then(|c| {
            let path = data.unwrap_or_else(|| c.data.clone());
            run_plate(
                &c,
                &path,
                &plate,
                &PlateOutputs {
                    json: json.as_deref(),
                    plan: plan.as_deref(),
                    figure: figure.as_deref(),
                },
                quiet,
            )
        }),
        Some(Command::PrintConfig { config }) => config.load().map(|c| {
            out!("{}", c.to_toml());
        }),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn print_cv(r: &cv::CvReport) {
    outln!("Prediction of x[k+1] (c = {:.5} rad)", r.c_rad);
    out!("{}", report::cv_table(r));
}

fn run_cv(
    cfg: &BenchConfig,
    d: &DataArgs,
    a: &CvArgs,
    json: Option<&Path>,
) -> Result<(), BenchError> {
    let s = a.settings(cfg);
    report::check_output_paths(json, None)?;
    let data = load_data(cfg, d)?;
    let h = cv_histories(&data, false);
    let r = cv::run(&data.samples(), h.as_deref(), data.c, &s)?;
    let n_train = r
        .trials
        .first()
        .or(r.folds.first())
        .map_or(0, |t| t.n_train);
    let kind = s.gp.resolve(n_train);
    outln!(
        "GP: {}{}{}",
        kind.name(),
        if kind == mpc::GpKind::Sparse {
            format!(" with {} inducing inputs", s.inducing)
        } else {
            String::new()
        },
        if s.gp == mpc::GpKind::Auto {
            format!(
                " (auto: {n_train} training rows, sparse above {})",
                mpc::GpKind::AUTO_SPARSE_ABOVE
            )
        } else {
            String::new()
        }
    );
    print_cv(&r);
    if let Some(p) = json {
        let v = serde_json::json!({ "rmse": report::rmse_json(&r) });
        write_json(p, &v)?;
    }
    Ok(())
}

fn run_mpc(
    cfg: &BenchConfig,
    d: &DataArgs,
    a: &MpcArgs,
    json: Option<&Path>,
) -> Result<(), BenchError> {
    let s = a.settings(cfg)?;
    report::check_output_paths(json, None)?;
    if let Some(ids) = &a.controllers {
        return run_mpc_controllers(cfg, d, &s, ids, json);
    }
    let data = load_data(cfg, d)?;
    let (r, _) = control_study(&data, &s, false)?;
    out!("{}", report::steps_table(&r));
    if let Some(h) = report::headline(&r) {
        outln!("{}", h.text);
    }
    if let Some(p) = json {
        let v = serde_json::json!({ "mpc": r.to_json(), "settings": r.settings });
        write_json(p, &v)?;
    }
    Ok(())
}

/// `bench mpc --controllers`: the listed controllers on the matched plant (the plant flags
/// change the plant and the models' Gardiner constant together), through the evaluation's
/// engine on a one-cell grid per noise level: batch `nominal` of that plant, start `flat`,
/// the study's target, tolerance, bends, runs and seed.
fn run_mpc_controllers(
    cfg: &BenchConfig,
    d: &DataArgs,
    s: &ControlSettings,
    ids: &str,
    json: Option<&Path>,
) -> Result<(), BenchError> {
    let controllers = ids
        .split(',')
        .map(|c| {
            c.trim()
                .parse::<ControllerId>()
                .map_err(|e| BenchError::Input(format!("--controllers: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut noise_deg = vec![s.noise_deg];
    if s.noise_deg != 0.0 {
        noise_deg.push(0.0);
    }
    let es = EvalSettings {
        targets_deg: vec![s.target_deg],
        batches: vec![eval::Batch::Nominal],
        starts: vec![Start::Flat],
        noise_deg,
        controllers,
        runs: s.runs,
        seed: s.seed,
        tolerance_deg: s.tolerance_deg,
        max_bends: s.max_bends,
        design: Design::Oat,
        ..EvalSettings::default()
    };
    es.validate()?;
    let data = load_data(cfg, d)?;
    let gp = if es.controllers.iter().any(ControllerId::needs_gp) {
        Some(control::train_gp(
            &data.samples(),
            data.c,
            s.restarts,
            s.gp_seed,
        )?)
    } else {
        None
    };
    let gph = history_gp(&data, &es.controllers, s.restarts, s.gp_seed, true)?;
    let r = eval_study(&data, &models_of(&data, gp, gph)?, &es, 0, false)?;
    out!("{}", report::controllers_table(&r));
    if let Some(p) = json {
        let v = serde_json::json!({ "controllers": r.to_json() });
        write_json(p, &v)?;
    }
    Ok(())
}

fn run_eval(
    cfg: &BenchConfig,
    data_path: &Path,
    a: &EvalArgs,
    json: Option<&Path>,
    figures: Option<&Path>,
    quiet: bool,
) -> Result<(), BenchError> {
    let e = a.config(cfg)?;
    let s = a.on_plant(e.settings()?)?;
    report::check_output_paths(json, figures)?;
    let data = data::load(data_path)?;
    say_assumed_c(&data);
    let fit = e.gp_fit()?;
    let mut gp = if s.controllers.iter().any(ControllerId::needs_gp) {
        log(
            quiet,
            &format!(
                "fitting the control GP on all data ({})",
                gp_said(fit, &data.rows)
            ),
        );
        Some(control::train_gp_fit(
            &data.samples(),
            data.c,
            e.gp_restarts,
            e.gp_seed,
            fit,
        )?)
    } else {
        None
    };
    let gph = history_gp_fit(&data, &s.controllers, e.gp_restarts, e.gp_seed, fit, quiet)?;
    let mut fidelity = None;
    if let Some(path) = &a.fidelity_data {
        if gph.is_some() {
            return Err(BenchError::Input(
                "--fidelity-data: the history-aware controllers (gph ids) have no multi-fidelity model; list gp ids only".into(),
            ));
        }
        let hi = data::load(path)?;
        fidelity = Some((path.display().to_string(), hi.samples().len()));
        let Some(base) = gp.take() else {
            return Err(BenchError::Input(
                "--fidelity-data: no GP controller is listed to use it".into(),
            ));
        };
        log(
            quiet,
            &format!(
                "multi-fidelity: a GP on {} bends of {} against the beam-trained model",
                hi.samples().len(),
                path.display()
            ),
        );
        gp = Some(control::train_on_fit(
            base,
            &hi.samples(),
            e.gp_restarts,
            e.gp_seed,
            fit,
        )?);
    }
    let mut r = eval_study(&data, &models_of(&data, gp, gph)?, &s, e.threads, quiet)?;
    r.fidelity_data = fidelity;
    out!("{}", report::eval_markdown(&r));
    if let Some(dir) = figures {
        report::write_eval_files(dir, &r)?;
    }
    if let Some(p) = json {
        let v = serde_json::json!({ "eval": r.to_json() });
        write_json(p, &v)?;
    }
    Ok(())
}

/// Where `bench plate` writes its files.
struct PlateOutputs<'a> {
    json: Option<&'a Path>,
    plan: Option<&'a Path>,
    figure: Option<&'a Path>,
}

fn run_plate(
    cfg: &BenchConfig,
    data_path: &Path,
    a: &PlateArgs,
    out: &PlateOutputs<'_>,
    quiet: bool,
) -> Result<(), BenchError> {
    let (s, curve) = a.settings(cfg)?;
    for p in [out.json, out.plan, out.figure].into_iter().flatten() {
        report::check_output_paths(Some(p), None)?;
    }
    let curve = Curve::resolve(&curve)?;
    // The plan (and the reach) is checked before the model is trained.
    plate::plan(&curve, &s)?;
    let data = data::load(data_path)?;
    say_assumed_c(&data);
    let restarts = a.gp_restarts.unwrap_or(cfg.eval.gp_restarts);
    let seed = a.gp_seed.unwrap_or(cfg.eval.gp_seed);
    let fit = EvalConfig {
        gp: a.gp.unwrap_or(cfg.eval.gp),
        inducing: a.inducing.unwrap_or(cfg.eval.inducing),
        ..EvalConfig::default()
    }
    .gp_fit()?;
    let gp = if s.controller.needs_gp() {
        log(
            quiet,
            &format!(
                "fitting the control GP on all data ({})",
                gp_said(fit, &data.rows)
            ),
        );
        Some(control::train_gp_fit(
            &data.samples(),
            data.c,
            restarts,
            seed,
            fit,
        )?)
    } else {
        None
    };
    let gph = history_gp_fit(&data, &[s.controller], restarts, seed, fit, quiet)?;
    let r = plate_study(&data, &models_of(&data, gp, gph)?, &curve, &s, quiet)?;
    out!("{}", report::plate_table(&r));
    if let Some(p) = out.plan {
        report::write_atomic(p, r.plan_csv().as_bytes())?;
    }
    if let Some(p) = out.figure {
        report::plate_figure(p, &r)?;
    }
    if let Some(p) = out.json {
        let v = serde_json::json!({ "plate": r.to_json() });
        write_json(p, &v)?;
    }
    Ok(())
}

fn run_all(a: &AllArgs) -> Result<(), BenchError> {
    let t0 = Instant::now();
    let cfg = a.config.load()?;
    let cs = a.cv.settings(&cfg);
    let ms = a.mpc.settings(&cfg)?;
    let out_dir = a.out.clone().unwrap_or_else(|| cfg.out.clone());
    let eval_runs = a.eval_runs.unwrap_or(cfg.main_eval_runs);
    let data = load_data(&cfg, &a.data)?;
    std::fs::create_dir_all(&out_dir).map_err(|e| {
        BenchError::Io(
            out_dir.clone(),
            format!("cannot create the report folder: {e}"),
        )
    })?;
    log(
        a.quiet,
        &format!(
            "cross-validation: {} splits + {} folds",
            cs.trials, cs.folds
        ),
    );
    let spin = bar(1, a.quiet, "cv");
    let h = cv_histories(&data, a.quiet);
    let cvr = cv::run(&data.samples(), h.as_deref(), data.c, &cs)?;
    if let Some(b) = spin {
        b.finish_and_clear();
    }
    let (ctl, gp) = control_study(&data, &ms, a.quiet)?;
    let gp = match gp {
        Some(g) => g,
        None => control::train_gp(&data.samples(), data.c, ms.restarts, ms.gp_seed)?,
    };
    let es = EvalSettings {
        runs: eval_runs,
        ..EvalSettings::reduced()
    };
    let gph = history_gp(&data, &es.controllers, ms.restarts, ms.gp_seed, a.quiet)?;
    let gp = std::sync::Arc::new(gp);
    let models = eval::Models {
        gp: Some(std::sync::Arc::clone(&gp)),
        ..models_of(&data, None, gph)?
    };
    let ev = eval_study(&data, &models, &es, 0, a.quiet)?;
    let ps = PlateSettings {
        runs: cfg.main_plate_runs,
        ..cfg.plate.settings()?
    };
    ps.validate()?;
    let curve = Curve::resolve(&cfg.plate.curve)?;
    let plate_r = plate_study(&data, &models, &curve, &ps, a.quiet)?;
    log(a.quiet, "timings");
    let episode_s = timing::median(
        ctl.results
            .iter()
            .filter(|r| r.model == "gp")
            .map(|r| r.episode_s)
            .collect(),
    );
    let t = timing::measure(&data.plant, &gp, ctl.gp_fit_s, episode_s)?;
    let wall = t0.elapsed().as_secs_f64();
    let files = report::write(
        &out_dir,
        &report::Inputs {
            data: &data,
            cv: &cvr,
            control: &ctl,
            timings: &t,
            gp: &gp,
            eval: &ev,
            plate: &plate_r,
            wall_s: wall,
        },
    )?;
    outln!(
        "springback-mpc evaluation ({} triplets from {})",
        data.rows.len(),
        data.path.display()
    );
    outln!(
        "  springback RMSE: Gardiner {:.4} ± {:.4} rad, Gardiner + GP {:.4} ± {:.4} rad, improvement {:.1} ± {:.1} % (paper: 0.020, 0.007, 63.6 %)",
        cvr.gardiner_rad.mean, cvr.gardiner_rad.sd, cvr.gp_rad.mean, cvr.gp_rad.sd, cvr.improvement_pct.mean, cvr.improvement_pct.sd
    );
    if let Some(h) = cvr.gp_history_rad {
        outln!(
            "  with the plastic history as a third input (gph): {:.4} ± {:.4} rad",
            h.mean,
            h.sd
        );
    }
    if let Some(h) = report::headline(&ctl) {
        outln!("  {} (paper: 3 vs 5)", h.text);
    }
    out!("{}", report::steps_table(&ctl));
    out!("{}", report::timing_table(&t));
    outln!(
        "  report: {} ({} files), {:.1} s",
        out_dir.join("report.md").display(),
        files.len(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
