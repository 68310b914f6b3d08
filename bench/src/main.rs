//! `bench`: the paper's evaluation.
//!
//! * `bench [--data FILE] [--out DIR]` (the main job): cross-validation, closed loops,
//!   timings, and the report in `target/report/` (`report.md`, `results.json`, CSVs, SVGs);
//! * `bench cv --data FILE [--trials N] [--folds K] [--seed S] [--restarts R] [--json FILE]`;
//! * `bench mpc [--data FILE] [--runs N] [--target-deg D] [--noise-deg SD] [--qr 10,1000]
//!   [--tail zero,hold] [--model gardiner,gp] [--seed S] [--json FILE]`.
//!
//! Each prints a short table. Errors exit with code 2.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use bench::control::{self, ControlSettings};
use bench::cv::{self, CvSettings};
use bench::eval::{self, Batch, ControllerId, Design, EvalSettings, Start};
use bench::{data, report, timing, BenchError};
use clap::{Args, Parser, Subcommand};
use datagen::PlantArgs;
use mpc::Tail;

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
struct DataArgs {
    /// The dataset CSV (`meta.json` beside it supplies the plant and c).
    #[arg(long, default_value = "data/triplets.csv")]
    data: PathBuf,
    /// Plant flags: override the plant of meta.json (or define it without one).
    #[command(flatten)]
    plant: PlantArgs,
}

#[derive(Args, Clone)]
struct CvArgs {
    /// Random train/test splits.
    #[arg(long, default_value_t = 4)]
    trials: usize,
    /// Test fraction of each split.
    #[arg(long, default_value_t = 0.2)]
    test_fraction: f64,
    /// Folds of the k-fold run (0 or 1: none).
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Seed of the splits and the GP restarts.
    #[arg(long = "cv-seed", default_value_t = 2024)]
    cv_seed: u64,
    /// GP restarts per fit.
    #[arg(long, default_value_t = bench::cv::CV_RESTARTS)]
    restarts: usize,
}

impl CvArgs {
    fn settings(&self) -> CvSettings {
        CvSettings {
            trials: self.trials,
            test_fraction: self.test_fraction,
            folds: self.folds,
            seed: self.cv_seed,
            restarts: self.restarts,
        }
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

#[derive(Args, Clone)]
struct MpcArgs {
    /// Noisy runs per configuration.
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Target angle [deg] (also the upper state bound).
    #[arg(long, default_value_t = 20.0)]
    target_deg: f64,
    /// Tolerance [deg].
    #[arg(long, default_value_t = 0.65)]
    tolerance_deg: f64,
    /// Most bends per webbing.
    #[arg(long, default_value_t = 5)]
    max_bends: usize,
    /// Measurement noise sd of the noisy runs [deg].
    #[arg(long, default_value_t = 0.08)]
    noise_deg: f64,
    /// Q/R values, comma separated (Q = Qf, R = 1).
    #[arg(long, default_value = "10,1000")]
    qr: String,
    /// Control-horizon conventions, comma separated: zero, hold.
    #[arg(long, default_value = "zero,hold")]
    tail: String,
    /// Models, comma separated: gardiner, gp.
    #[arg(long, default_value = "gardiner,gp")]
    model: String,
    /// Seed of the first noisy run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Prediction horizon P.
    #[arg(long, default_value_t = 2)]
    horizon: usize,
    /// Control horizon M.
    #[arg(long, default_value_t = 1)]
    control_horizon: usize,
    /// GP restarts of the control model.
    #[arg(long = "gp-restarts", default_value_t = 10)]
    gp_restarts: usize,
    /// Seed of the control model's fit.
    #[arg(long, default_value_t = 2024)]
    gp_seed: u64,
}

impl MpcArgs {
    fn settings(&self) -> Result<ControlSettings, BenchError> {
        let s = ControlSettings {
            target_deg: self.target_deg,
            tolerance_deg: self.tolerance_deg,
            max_bends: self.max_bends,
            noise_deg: self.noise_deg,
            runs: self.runs,
            seed: self.seed,
            q_over_r: parse_list("qr", &self.qr, |v| {
                v.parse::<f64>()
                    .map_err(|_| format!("'{v}' is not a number"))
            })?,
            tails: parse_list("tail", &self.tail, |v| v.parse::<Tail>())?,
            models: parse_list("model", &self.model, |v| Ok(v.to_string()))?,
            horizon: self.horizon,
            control_horizon: self.control_horizon,
            restarts: self.gp_restarts,
            gp_seed: self.gp_seed,
        };
        s.validate()?;
        Ok(s)
    }
}

#[derive(Args, Clone)]
struct EvalArgs {
    /// Targets [deg], comma separated; those above 30 are reported as extrapolation.
    #[arg(long = "targets-deg", default_value = "5,10,15,20,25,30,35,40")]
    targets_deg: String,
    /// Plant batches, comma separated (nominal, S-10%, ..., fine-mesh, free-gripper); the
    /// first is the core of the `oat` design.
    #[arg(
        long,
        default_value = "nominal,S-10%,S+10%,S-20%,S+20%,t-5%,t+5%,E-5%,E+5%,d-20%,d+20%,fine-mesh,free-gripper"
    )]
    batches: String,
    /// Starts, comma separated: flat, pre:U1[,U2...] (inputs in deg); the first is the core.
    #[arg(long, default_value = "flat,pre:8,pre:14,pre:14,8.8,pre:25,-8")]
    starts: String,
    /// Measurement noise sd [deg], comma separated; the first is the core.
    #[arg(long = "noise-deg", default_value = "0.08,0,0.2")]
    noise_deg: String,
    /// Controllers, comma separated: MODEL-TAIL-qrN (gardiner|gp, zero|hold), gp-chance,
    /// gp-chance-online, gardiner-chance, oracle, secant.
    #[arg(
        long,
        default_value = "gardiner-zero-qr10,gardiner-zero-qr1000,gardiner-hold-qr10,gardiner-hold-qr1000,gp-zero-qr10,gp-zero-qr1000,gp-hold-qr10,gp-hold-qr1000,gp-chance,gp-chance-online,gardiner-chance,oracle,secant"
    )]
    controllers: String,
    /// Runs per noisy cell (a noise-free cell is deterministic and runs once).
    #[arg(long, default_value_t = 100)]
    runs: usize,
    /// Seed of the noise streams.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Tolerance [deg].
    #[arg(long = "tolerance-deg", default_value_t = 0.65)]
    tolerance_deg: f64,
    /// Most bends per run.
    #[arg(long = "max-bends", default_value_t = 5)]
    max_bends: usize,
    /// oat: each axis varied alone around the core, crossed with every target; full: the
    /// full factorial.
    #[arg(long, default_value = "oat")]
    design: String,
    /// GP restarts of the control model.
    #[arg(long = "gp-restarts", default_value_t = 10)]
    gp_restarts: usize,
    /// Seed of the control model's fit.
    #[arg(long = "gp-seed", default_value_t = 2024)]
    gp_seed: u64,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

/// Most worker threads `--threads` accepts.
const MAX_THREADS: usize = 1024;

impl EvalArgs {
    fn settings(&self) -> Result<EvalSettings, BenchError> {
        let num = |flag: &str, s: &str| {
            parse_list(flag, s, |v| {
                v.parse::<f64>()
                    .map_err(|_| format!("'{v}' is not a number"))
            })
        };
        let s = EvalSettings {
            targets_deg: num("targets-deg", &self.targets_deg)?,
            batches: parse_list("batches", &self.batches, |v| v.parse::<Batch>())?,
            starts: Start::parse_list(&self.starts)
                .map_err(|e| BenchError::Input(format!("--starts: {e}")))?,
            noise_deg: num("noise-deg", &self.noise_deg)?,
            controllers: parse_list("controllers", &self.controllers, |v| {
                v.parse::<ControllerId>()
            })?,
            runs: self.runs,
            seed: self.seed,
            tolerance_deg: self.tolerance_deg,
            max_bends: self.max_bends,
            design: self
                .design
                .parse::<Design>()
                .map_err(|e| BenchError::Input(format!("--design: {e}")))?,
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

#[derive(Args, Clone)]
struct AllArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Report folder.
    #[arg(long, default_value = "target/report")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    cv: CvArgs,
    #[command(flatten)]
    mpc: MpcArgs,
    /// Runs per noisy cell of the main job's reduced evaluation grid.
    #[arg(long = "eval-runs", default_value_t = 5)]
    eval_runs: usize,
}

#[derive(Subcommand)]
enum Command {
    /// Gardiner vs Gardiner + GP prediction RMSE over random splits and k-fold.
    #[command(allow_negative_numbers = true)]
    Cv {
        #[command(flatten)]
        data: DataArgs,
        #[command(flatten)]
        cv: CvArgs,
        /// Write this part of results.json here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Closed loops of Gardiner-MPC and GP-MPC on the FE plant.
    #[command(allow_negative_numbers = true)]
    Mpc {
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
        /// The nominal dataset the controllers' models are trained on.
        #[arg(long, default_value = "data/triplets.csv")]
        data: PathBuf,
        #[command(flatten)]
        eval: EvalArgs,
        /// Write `{"eval": ...}` (every cell) here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the figures and the per-run CSV into this folder.
        #[arg(long)]
        figures: Option<PathBuf>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.command {
        None => run_all(&cli.all),
        Some(Command::Cv { data, cv, json }) => run_cv(&data, &cv, json.as_deref()),
        Some(Command::Mpc { data, mpc, json }) => run_mpc(&data, &mpc, json.as_deref()),
        Some(Command::Eval {
            data,
            eval,
            json,
            figures,
            quiet,
        }) => run_eval(&data, &eval, json.as_deref(), figures.as_deref(), quiet),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn bar(n: usize, quiet: bool, what: &str) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let b = indicatif::ProgressBar::new(n as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template("{msg:12} [{bar:40}] {pos}/{len} ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b.set_message(what.to_string());
    Some(b)
}

fn log(quiet: bool, msg: &str) {
    if !quiet && !std::io::stderr().is_terminal() {
        eprintln!("bench: {msg}");
    }
}

fn print_cv(r: &cv::CvReport) {
    outln!("Prediction of x[k+1] (c = {:.5} rad)", r.c_rad);
    out!("{}", report::cv_table(r));
}

fn run_cv(d: &DataArgs, a: &CvArgs, json: Option<&Path>) -> Result<(), BenchError> {
    let s = a.settings();
    report::check_output_paths(json, None)?;
    let data = data::load(&d.data, &d.plant)?;
    let r = cv::run(&data.samples(), data.c, &s)?;
    print_cv(&r);
    if let Some(p) = json {
        let v = serde_json::json!({ "rmse": report::rmse_json(&r) });
        report::write_atomic(
            p,
            (serde_json::to_string_pretty(&v).unwrap_or_default() + "\n").as_bytes(),
        )?;
    }
    Ok(())
}

fn control_study(
    data: &data::Data,
    s: &ControlSettings,
    quiet: bool,
) -> Result<(control::ControlReport, Option<mpc::GpEnhanced>), BenchError> {
    let (gp, fit_s) = if s.models.iter().any(|m| m == "gp") {
        log(quiet, "fitting the control GP on all data");
        let t = Instant::now();
        let gp = control::train_gp(&data.samples(), data.c, s.restarts, s.gp_seed)?;
        (Some(gp), t.elapsed().as_secs_f64())
    } else {
        (None, f64::NAN)
    };
    let b = bar(control::episodes(s), quiet, "closed loops");
    log(
        quiet,
        &format!(
            "{} closed-loop episodes on the FE plant",
            control::episodes(s)
        ),
    );
    let tick = || {
        if let Some(b) = &b {
            b.inc(1);
        }
    };
    let r = control::run(&data.plant, data.c, gp.as_ref(), fit_s, s, &tick)?;
    if let Some(b) = b {
        b.finish_and_clear();
    }
    Ok((r, gp))
}

fn run_mpc(d: &DataArgs, a: &MpcArgs, json: Option<&Path>) -> Result<(), BenchError> {
    let s = a.settings()?;
    report::check_output_paths(json, None)?;
    let data = data::load(&d.data, &d.plant)?;
    let (r, _) = control_study(&data, &s, false)?;
    out!("{}", report::steps_table(&r));
    if let Some(h) = report::headline(&r) {
        outln!("{}", h.text);
    }
    if let Some(p) = json {
        let v = serde_json::json!({ "mpc": r.to_json(), "settings": r.settings });
        report::write_atomic(
            p,
            (serde_json::to_string_pretty(&v).unwrap_or_default() + "\n").as_bytes(),
        )?;
    }
    Ok(())
}

/// Runs the evaluation in a pool of `threads` workers (0: all cores) with a progress bar.
fn eval_study(
    data: &data::Data,
    gp: Option<&mpc::GpEnhanced>,
    s: &EvalSettings,
    threads: usize,
    quiet: bool,
) -> Result<eval::EvalReport, BenchError> {
    let models = eval::Models {
        gardiner: mpc::Gardiner::new(data.c)?,
        gp,
    };
    let n = eval::planned_runs(s);
    log(quiet, &format!("evaluation: {n} closed-loop runs"));
    let b = bar(n, quiet, "evaluation");
    let tick = || {
        if let Some(b) = &b {
            b.inc(1);
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| BenchError::Input(format!("--threads: {e}")))?;
    let r = pool.install(|| eval::run(&data.plant, &models, s, &tick))?;
    if let Some(b) = b {
        b.finish_and_clear();
    }
    Ok(r)
}

fn run_eval(
    data_path: &Path,
    a: &EvalArgs,
    json: Option<&Path>,
    figures: Option<&Path>,
    quiet: bool,
) -> Result<(), BenchError> {
    let s = a.settings()?;
    report::check_output_paths(json, figures)?;
    let data = data::load(data_path, &PlantArgs::default())?;
    let gp = if s.controllers.iter().any(ControllerId::needs_gp) {
        log(quiet, "fitting the control GP on all data");
        Some(control::train_gp(
            &data.samples(),
            data.c,
            a.gp_restarts,
            a.gp_seed,
        )?)
    } else {
        None
    };
    let r = eval_study(&data, gp.as_ref(), &s, a.threads, quiet)?;
    out!("{}", report::eval_markdown(&r));
    if let Some(dir) = figures {
        report::write_eval_files(dir, &r)?;
    }
    if let Some(p) = json {
        let v = serde_json::json!({ "eval": r.to_json() });
        report::write_atomic(
            p,
            (serde_json::to_string_pretty(&v).unwrap_or_default() + "\n").as_bytes(),
        )?;
    }
    Ok(())
}

fn run_all(a: &AllArgs) -> Result<(), BenchError> {
    let t0 = Instant::now();
    let cs = a.cv.settings();
    let ms = a.mpc.settings()?;
    let data = data::load(&a.data.data, &a.data.plant)?;
    std::fs::create_dir_all(&a.out).map_err(|e| {
        BenchError::Io(
            a.out.clone(),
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
    let cvr = cv::run(&data.samples(), data.c, &cs)?;
    if let Some(b) = spin {
        b.finish_and_clear();
    }
    let (ctl, gp) = control_study(&data, &ms, a.quiet)?;
    let gp = match gp {
        Some(g) => g,
        None => control::train_gp(&data.samples(), data.c, ms.restarts, ms.gp_seed)?,
    };
    let es = EvalSettings {
        runs: a.eval_runs,
        ..EvalSettings::reduced()
    };
    let ev = eval_study(&data, Some(&gp), &es, 0, a.quiet)?;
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
        &a.out,
        &report::Inputs {
            data: &data,
            cv: &cvr,
            control: &ctl,
            timings: &t,
            gp: &gp,
            eval: &ev,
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
    if let Some(h) = report::headline(&ctl) {
        outln!("  {} (paper: 3 vs 5)", h.text);
    }
    out!("{}", report::steps_table(&ctl));
    out!("{}", report::timing_table(&t));
    outln!(
        "  report: {} ({} files), {:.1} s",
        a.out.join("report.md").display(),
        files.len(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
