//! `bench eval`: Every controller on blind plant batches, starts, noise levels and targets (paired
use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args};

use super::{layered, say_assumed_c, write_json, ConfigArg};
use crate::config::BenchConfig;
use crate::control;
use crate::eval::{ControllerId, EvalSettings};
use crate::studies::{eval_study, gp_said, history_gp_fit, log, models_of};
use crate::{data, report, BenchError};

/// Every controller on blind plant batches, starts, noise levels and targets (paired
/// seeds); prints the pooled tables.
#[derive(Args, Clone)]
pub struct Eval {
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
}

impl Eval {
    /// Runs the command (`m`: its matches, to tell the flags given from the defaults).
    pub fn run(&self, m: &ArgMatches) -> Result<(), BenchError> {
        let c = self.config.load()?;
        let path = self.data.clone().unwrap_or_else(|| c.data.clone());
        let s = self.eval.settings(&c, m)?;
        run_eval(
            &path,
            &s,
            &self.eval,
            self.json.as_deref(),
            self.figures.as_deref(),
            self.quiet,
        )
    }
}

/// The grid's flags and the plant's.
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
