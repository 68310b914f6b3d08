//! `bench mpc`: Closed loops of Gardiner-MPC and GP-MPC on the FE plant (plant flags change plant
use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args};

use super::{load_data, mpc_settings, write_json, ConfigArg, DataArgs};
use crate::config::BenchConfig;
use crate::control::{self, ControlSettings};
use crate::eval::{self, ControllerId, Design, EvalSettings, Start};
use crate::studies::{control_study, eval_study, history_gp, models_of};
use crate::{report, BenchError};

/// Closed loops of Gardiner-MPC and GP-MPC on the FE plant (plant flags change plant
/// and model together: the matched study).
#[derive(Args, Clone)]
pub struct Mpc {
    #[command(flatten)]
    config: ConfigArg,
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    mpc: MpcArgs,
    /// Write this part of results.json here.
    #[arg(long)]
    json: Option<PathBuf>,
}

impl Mpc {
    /// Runs the command (`m`: its matches, to tell the flags given from the defaults).
    pub fn run(&self, m: &ArgMatches) -> Result<(), BenchError> {
        let c = self.config.load()?;
        let s = mpc_settings(&c, &self.mpc.settings, m)?;
        run_mpc(
            &c,
            &self.data,
            &s,
            self.mpc.controllers.as_deref(),
            self.json.as_deref(),
        )
    }
}

/// The closed loops' flags: the settings and the controller ids that replace the study.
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
        batches: vec![eval::Batch::NOMINAL],
        starts: vec![Start::Flat],
        noise_deg,
        controllers,
        runs: s.runs,
        seed: s.seed,
        tolerance_deg: s.tolerance_deg,
        max_bends: s.max_bends,
        design: Design::Oat,
        chance: s.chance,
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
