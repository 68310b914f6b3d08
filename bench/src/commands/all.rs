//! The main job (`bench` without a subcommand): cross-validation, closed loops, the reduced
//! evaluation grid, the plate example, timings, and the report.
use std::path::PathBuf;

use clap::{ArgMatches, Args};

use std::time::Instant;

use super::{layered, load_data, mpc_settings, ConfigArg, DataArgs};
use crate::control::{self, ControlSettings};
use crate::cv::{self, CvSettings};
use crate::eval::{self, EvalSettings};
use crate::studies::{
    bar, control_study, cv_histories, eval_study, history_gp, log, models_of, plate_study,
};
use crate::{report, timing, BenchError};
use plate::{curve::Curve, PlateSettings};

/// The main job's flags.
#[derive(Args, Clone)]
pub struct MainJob {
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

fn run_all(a: &MainJob, m: &ArgMatches) -> Result<(), BenchError> {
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
    // The risk flags ([mpc.chance]) reach every chance controller the main job runs.
    let es = EvalSettings {
        runs: eval_runs,
        chance: ms.chance,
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
        chance: ms.chance,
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

impl MainJob {
    /// Runs the main job (`m`: the matches, to tell the flags given from the defaults).
    pub fn run(&self, m: &ArgMatches) -> Result<(), BenchError> {
        run_all(self, m)
    }
}
