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

use bench::config::BenchConfig;
use bench::control::{self, ControlSettings};
use bench::cv::{self, CvSettings};
use bench::eval::{self, ControllerId, Design, EvalSettings, Start};
use bench::studies::{
    bar, control_study, cv_histories, eval_study, gp_said, history_gp, history_gp_fit, log,
    models_of, plate_study,
};
use bench::{data, report, timing, BenchError};
use clap::{ArgMatches, Args, CommandFactory, FromArgMatches, Parser, Subcommand};
use datagen::PlantArgs;
use plate::{curve::Curve, PlateSettings};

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

/// `settings` (the parsed flags, every flag's default filled in) over the file's `section`:
/// only the flags given on the command line replace the file's keys.
fn layered<T: serde::Serialize + serde::de::DeserializeOwned>(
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

#[derive(Args, Clone)]
struct MpcArgs {
    #[command(flatten)]
    settings: ControlSettings,
    /// Controller ids, comma separated, as `bench eval` names them (gp-chance,
    /// gp-chance-online, gph-chance, gph-chance-online, gardiner-chance, oracle, secant,
    /// gardiner, gp, gph, MODEL-TAIL-qrN[-mM]):
    /// run these on the matched plant instead of the model x tail x Q/R study, one noise-free
    /// and `--runs` noisy episodes each, with paired noise draws.
    #[arg(long, value_delimiter = ',')]
    controllers: Option<Vec<ControllerId>>,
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

#[derive(Args, Clone)]
struct EvalArgs {
    #[command(flatten)]
    grid: EvalSettings,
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
    /// The file's `[eval]` with the given flags over it, on the plant of `--plant`: for the
    /// solid, its small grid where no grid flag is given.
    fn settings(&self, cfg: &BenchConfig, m: &ArgMatches) -> Result<EvalSettings, BenchError> {
        let mut s = layered(&cfg.eval, &self.grid, m, "eval")?;
        if self.plant.as_deref() != Some("solid") {
            if self.solid_mesh.is_some() || self.ccx.is_some() {
                return Err(BenchError::Input(
                    "--solid-mesh and --ccx apply to --plant solid".into(),
                ));
            }
            s.validate()?;
            return Ok(s);
        }
        let small = EvalSettings::solid();
        let flag = |id: &str| datagen::layers::given(m, id);
        if !flag("targets_deg") {
            s.targets_deg = small.targets_deg;
        }
        if !flag("batches") {
            s.batches = small.batches;
        }
        if !flag("starts") {
            s.starts = small.starts;
        }
        if !flag("noise_deg") {
            s.noise_deg = small.noise_deg;
        }
        if !flag("controllers") {
            s.controllers = small.controllers;
        }
        if !flag("runs") {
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
}

#[derive(Args, Clone)]
struct PlateArgs {
    #[command(flatten)]
    settings: PlateSettings,
    /// GP restarts of the control model [default: the `[eval]` section's, 10].
    #[arg(long = "gp-restarts")]
    gp_restarts: Option<usize>,
    /// Seed of the control model's fit [default: the `[eval]` section's, 2024].
    #[arg(long = "gp-seed")]
    gp_seed: Option<u64>,
    /// The control models' GP: exact, sparse, or auto (exact up to 2,000 training rows)
    /// [default: the `[eval]` section's, exact].
    #[arg(long)]
    gp: Option<mpc::GpKind>,
    /// Inducing inputs of the sparse GP [default: the `[eval]` section's, 128].
    #[arg(long)]
    inducing: Option<usize>,
}

impl PlateArgs {
    /// The file's `[plate]` with the given flags over it, checked.
    fn settings(&self, cfg: &BenchConfig, m: &ArgMatches) -> Result<PlateSettings, BenchError> {
        let s = layered(&cfg.plate, &self.settings, m, "plate")?;
        s.validate()?;
        Ok(s)
    }

    /// How the control model is fitted: these flags over the file's `[eval]`.
    fn fit(&self, cfg: &BenchConfig) -> Result<EvalSettings, BenchError> {
        let e = EvalSettings {
            gp_restarts: self.gp_restarts.unwrap_or(cfg.eval.gp_restarts),
            gp_seed: self.gp_seed.unwrap_or(cfg.eval.gp_seed),
            gp: self.gp.unwrap_or(cfg.eval.gp),
            inducing: self.inducing.unwrap_or(cfg.eval.inducing),
            ..EvalSettings::default()
        };
        e.gp_fit()?;
        Ok(e)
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
    cv: CvSettings,
    #[command(flatten)]
    mpc: ControlSettings,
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
        cv: CvSettings,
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
    let matches = Cli::command().get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    // The matches of the command that was run: a flag given there replaces the file's key.
    let m = matches.subcommand().map_or(&matches, |(_, m)| m);
    let r = match cli.command {
        None => run_all(&cli.all, m),
        Some(Command::Cv {
            config,
            data,
            cv,
            gp_restarts,
            json,
        }) => config.load().and_then(|c| {
            let mut s = layered(&c.cv, &cv, m, "cv")?;
            if let Some(r) = gp_restarts {
                s.restarts = r;
            }
            run_cv(&c, &data, &s, json.as_deref())
        }),
        Some(Command::Mpc {
            config,
            data,
            mpc,
            json,
        }) => config.load().and_then(|c| {
            let s = mpc_settings(&c, &mpc.settings, m)?;
            run_mpc(&c, &data, &s, mpc.controllers.as_deref(), json.as_deref())
        }),
        Some(Command::Eval {
            config,
            data,
            eval,
            json,
            figures,
            quiet,
        }) => config.load().and_then(|c| {
            let path = data.unwrap_or_else(|| c.data.clone());
            let s = eval.settings(&c, m)?;
            run_eval(&path, &s, &eval, json.as_deref(), figures.as_deref(), quiet)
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
            let s = plate.settings(&c, m)?;
            let fit = plate.fit(&c)?;
            run_plate(
                &path,
                &s,
                &fit,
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
    s: &CvSettings,
    json: Option<&Path>,
) -> Result<(), BenchError> {
    report::check_output_paths(json, None)?;
    let data = load_data(cfg, d)?;
    let h = cv_histories(&data, false);
    let r = cv::run(&data.samples(), h.as_deref(), data.c, s)?;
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
    s: &ControlSettings,
    controllers: Option<&[ControllerId]>,
    json: Option<&Path>,
) -> Result<(), BenchError> {
    report::check_output_paths(json, None)?;
    if let Some(ids) = controllers {
        return run_mpc_controllers(cfg, d, s, ids, json);
    }
    let data = load_data(cfg, d)?;
    let (r, _) = control_study(&data, s, false)?;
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
    controllers: &[ControllerId],
    json: Option<&Path>,
) -> Result<(), BenchError> {
    let controllers = controllers.to_vec();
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
    data_path: &Path,
    s: &EvalSettings,
    a: &EvalArgs,
    json: Option<&Path>,
    figures: Option<&Path>,
    quiet: bool,
) -> Result<(), BenchError> {
    let e = s;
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
    let mut r = eval_study(&data, &models_of(&data, gp, gph)?, s, e.threads, quiet)?;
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
    data_path: &Path,
    s: &PlateSettings,
    e: &EvalSettings,
    out: &PlateOutputs<'_>,
    quiet: bool,
) -> Result<(), BenchError> {
    for p in [out.json, out.plan, out.figure].into_iter().flatten() {
        report::check_output_paths(Some(p), None)?;
    }
    let curve = Curve::resolve(&s.curve)?;
    // The plan (and the reach) is checked before the model is trained.
    plate::plan(&curve, s)?;
    let data = data::load(data_path)?;
    say_assumed_c(&data);
    let (restarts, seed) = (e.gp_restarts, e.gp_seed);
    let fit = e.gp_fit()?;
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
    let r = plate_study(&data, &models_of(&data, gp, gph)?, &curve, s, quiet)?;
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

fn run_all(a: &AllArgs, m: &ArgMatches) -> Result<(), BenchError> {
    let t0 = Instant::now();
    let cfg = a.config.load()?;
    let cs = layered(&cfg.cv, &a.cv, m, "cv")?;
    let ms = mpc_settings(&cfg, &a.mpc, m)?;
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
        ..cfg.plate.clone()
    };
    ps.validate()?;
    let curve = Curve::resolve(&ps.curve)?;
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
