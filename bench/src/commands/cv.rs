//! `bench cv`: Gardiner vs Gardiner + GP prediction RMSE over random splits and k-fold.
use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args};

use super::{layered, load_data, write_json, ConfigArg, DataArgs};
use crate::config::BenchConfig;
use crate::cv::{self, CvSettings};
use crate::studies::cv_histories;
use crate::{report, BenchError};

/// Gardiner vs Gardiner + GP prediction RMSE over random splits and k-fold.
#[derive(Args, Clone)]
pub struct Cv {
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
}

impl Cv {
    /// Runs the command (`m`: its matches, to tell the flags given from the defaults).
    pub fn run(&self, m: &ArgMatches) -> Result<(), BenchError> {
        let c = self.config.load()?;
        let mut s = layered(&c.cv, &self.cv, m, "cv")?;
        if let Some(r) = self.gp_restarts {
            s.restarts = r;
        }
        run_cv(&c, &self.data, &s, self.json.as_deref())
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
