//! `bench plate`: A whole plate bent to a target curve, webbing by webbing, under each strategy
use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args};

use super::{layered, say_assumed_c, write_json, ConfigArg};
use crate::config::BenchConfig;
use crate::control;
use crate::eval::EvalSettings;
use crate::studies::{gp_said, history_gp_fit, log, models_of, plate_study};
use crate::{data, report, BenchError};
use plate::{curve::Curve, PlateSettings};

/// A whole plate bent to a target curve, webbing by webbing, under each strategy
/// (re-targeting, fixed targets, reversed order); prints the table.
#[derive(Args, Clone)]
pub struct Plate {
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
}

impl Plate {
    /// Runs the command (`m`: its matches, to tell the flags given from the defaults).
    pub fn run(&self, m: &ArgMatches) -> Result<(), BenchError> {
        let c = self.config.load()?;
        let path = self.data.clone().unwrap_or_else(|| c.data.clone());
        let s = self.plate.settings(&c, m)?;
        let fit = self.plate.fit(&c)?;
        run_plate(
            &path,
            &s,
            &fit,
            &PlateOutputs {
                json: self.json.as_deref(),
                plan: self.plan.as_deref(),
                figure: self.figure.as_deref(),
            },
            self.quiet,
        )
    }
}

/// The study's flags and the control model's fit.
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
