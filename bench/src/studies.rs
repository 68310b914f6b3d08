//! The studies the `bench` commands run, with their progress on stderr: the control GPs
//! trained on a dataset and the models built from them, the closed-loop study, the blind
//! evaluation in a worker pool and the plate study. The binary parses the flags into
//! settings and calls these; what they print to stdout and write is the report's.

use std::io::IsTerminal;
use std::time::Instant;

use crate::control::{self, ControlSettings};
use crate::eval::{self, ControllerId, EvalSettings};
use crate::{data, BenchError};
use plate::{curve::Curve, PlateSettings};

/// A progress bar of `n` steps on a terminal's stderr (none when quiet or not a terminal).
pub fn bar(n: usize, quiet: bool, what: &str) -> Option<indicatif::ProgressBar> {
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

/// A progress line on stderr when it is not a terminal (a log), unless quiet.
pub fn log(quiet: bool, msg: &str) {
    if !quiet && !std::io::stderr().is_terminal() {
        eprintln!("bench: {msg}");
    }
}

/// The histories the cross-validation's history-aware GP needs, or none (said on stderr) for
/// data that do not give them.
pub fn cv_histories(data: &data::Data, quiet: bool) -> Option<Vec<f64>> {
    match data.histories() {
        Ok(h) => Some(h),
        Err(e) => {
            log(
                quiet,
                &format!("cross-validation without the history-aware GP: {e}"),
            );
            None
        }
    }
}

/// The closed-loop study: the control GP fitted on all of `data` when the study uses it, then
/// every configuration's episodes on the FE plant.
pub fn control_study(
    data: &data::Data,
    s: &ControlSettings,
    quiet: bool,
) -> Result<(control::ControlReport, Option<mpc::GpEnhanced>), BenchError> {
    let (gp, fit_s) = if s.models.contains(&control::ModelKind::Gp) {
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

/// The history-aware control GP trained on all of `data` (its histories from the
/// `loaded_max_k_rad` column or the sequences replayed), when one of `controllers` uses it.
pub fn history_gp(
    data: &data::Data,
    controllers: &[ControllerId],
    restarts: usize,
    seed: u64,
    quiet: bool,
) -> Result<Option<mpc::GpEnhanced>, BenchError> {
    history_gp_fit(
        data,
        controllers,
        restarts,
        seed,
        mpc::GpFit::default(),
        quiet,
    )
}

/// [`history_gp`] with the GP `fit` says.
pub fn history_gp_fit(
    data: &data::Data,
    controllers: &[ControllerId],
    restarts: usize,
    seed: u64,
    fit: mpc::GpFit,
    quiet: bool,
) -> Result<Option<mpc::GpEnhanced>, BenchError> {
    if !controllers.iter().any(ControllerId::needs_history_gp) {
        return Ok(None);
    }
    let h = data.histories()?;
    log(
        quiet,
        &format!(
            "fitting the history-aware control GP on all data ({})",
            gp_said(fit, &h)
        ),
    );
    control::train_history_gp_fit(&data.samples(), &h, data.c, restarts, seed, fit).map(Some)
}

/// Which GP `fit` fits on `rows` (`auto` resolved), as the logs say it.
pub fn gp_said<T>(fit: mpc::GpFit, rows: &[T]) -> String {
    let kind = fit.kind.resolve(rows.len());
    let mut s = kind.name().to_string();
    if kind == mpc::GpKind::Sparse {
        s += &format!(", {} inducing inputs", fit.inducing);
    }
    if fit.kind == mpc::GpKind::Auto {
        s += &format!(", auto on {} rows", rows.len());
    }
    s
}

/// The controllers' models: Gardiner with the data's `c` and the GPs trained on the data.
pub fn models_of(
    data: &data::Data,
    gp: Option<mpc::GpEnhanced>,
    gp_history: Option<mpc::GpEnhanced>,
) -> Result<eval::Models, BenchError> {
    Ok(eval::Models {
        gardiner: mpc::Gardiner::new(data.c)?,
        gp: gp.map(std::sync::Arc::new),
        gp_history: gp_history.map(std::sync::Arc::new),
    })
}

/// Runs the evaluation in a pool of `threads` workers (0: all cores) with a progress bar.
pub fn eval_study(
    data: &data::Data,
    models: &eval::Models,
    s: &EvalSettings,
    threads: usize,
    quiet: bool,
) -> Result<eval::EvalReport, BenchError> {
    let n = eval::planned_runs(s);
    log(quiet, &format!("evaluation: at most {n} closed-loop runs"));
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
    let r = pool.install(|| eval::run(&data.plant, models, s, &tick))?;
    if let Some(b) = b {
        b.finish_and_clear();
    }
    Ok(r)
}

/// The plate study on the nominal dataset's plant with its models.
pub fn plate_study(
    data: &data::Data,
    models: &eval::Models,
    curve: &Curve,
    s: &PlateSettings,
    quiet: bool,
) -> Result<plate::PlateReport, BenchError> {
    log(
        quiet,
        &format!(
            "plate: {} plates x {} strategies on `{}`",
            s.runs,
            s.strategies.len(),
            curve.name()
        ),
    );
    let b = bar(s.runs * s.strategies.len(), quiet, "plates");
    let tick = || {
        if let Some(b) = &b {
            b.inc(1);
        }
    };
    let r = plate::run(curve, &data.plant, models, s, &tick)?;
    if let Some(b) = b {
        b.finish_and_clear();
    }
    Ok(r)
}
