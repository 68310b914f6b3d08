//! Prediction accuracy: Gardiner vs Gardiner + GP (and the history-aware GP, where the data
//! give each row's history) over random splits and k-fold.

use crate::split::{kfold, shuffle_split};
use mpc::{Gardiner, GpEnhanced, Sample, SpringbackModel};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::BenchError;

/// Settings of the cross-validation (`bench cv`'s flags, the main job's and the `[cv]`
/// section of the file).
#[derive(Debug, Clone, Copy, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CvSettings {
    /// Random train/test splits (the paper's 4 trials).
    #[arg(long, default_value_t = CvSettings::default().trials)]
    pub trials: usize,
    /// Test fraction of each split.
    #[arg(long = "test-fraction", default_value_t = CvSettings::default().test_fraction)]
    pub test_fraction: f64,
    /// Folds of the k-fold run (0 or 1: none).
    #[arg(long, default_value_t = CvSettings::default().folds)]
    pub folds: usize,
    /// Seed of the splits (and, offset by the split index, of the GP restarts).
    #[arg(id = "cv:seed", long = "cv-seed", default_value_t = CvSettings::default().seed)]
    pub seed: u64,
    /// GP restarts per fit.
    #[arg(long, default_value_t = CvSettings::default().restarts)]
    pub restarts: usize,
    /// The residual GP: exact, sparse, or auto (exact up to 2,000 training rows, sparse
    /// above; the output says which).
    #[arg(long, default_value_t = CvSettings::default().gp)]
    pub gp: mpc::GpKind,
    /// Inducing inputs of the sparse GP.
    #[arg(long, default_value_t = CvSettings::default().inducing)]
    pub inducing: usize,
}

/// GP restarts per cross-validation fit. The likelihood has several local optima: with 10
/// restarts the fit of fold 5 on the committed data stops at LML 33.2 where scikit-learn's
/// reaches 59.5; 20 reach it on every split (the regression test's floor).
pub const CV_RESTARTS: usize = 20;

impl Default for CvSettings {
    fn default() -> Self {
        Self {
            trials: 4,
            test_fraction: 0.2,
            folds: 5,
            seed: mpc::GpEnhanced::DEFAULT_SEED,
            restarts: CV_RESTARTS,
            gp: mpc::GpKind::Exact,
            inducing: mpc::GpFit::default().inducing,
        }
    }
}

/// One split's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SplitResult {
    /// Training samples.
    pub n_train: usize,
    /// Test samples.
    pub n_test: usize,
    /// Gardiner RMSE of `x[k+1]` on the test set \[rad\].
    pub gardiner_rad: f64,
    /// Gardiner + GP RMSE on the test set \[rad\].
    pub gp_rad: f64,
    /// `100 (1 - gp / gardiner)`.
    pub improvement_pct: f64,
    /// Log marginal likelihood of the fitted GP.
    pub lml: f64,
    /// The history-aware GP's RMSE on the test set \[rad\] (inputs `[x, u, h]`, the same
    /// split and seed), when the data give the histories.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gp_history_rad: Option<f64>,
}

/// Mean and sample standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanSd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub sd: f64,
}

impl MeanSd {
    /// Of `v`.
    pub fn of(v: &[f64]) -> Self {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = if v.len() > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self { mean, sd }
    }
}

/// The cross-validation report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CvReport {
    /// Settings used.
    pub settings: CvSettings,
    /// Gardiner constant used \[rad\].
    pub c_rad: f64,
    /// The random splits.
    pub trials: Vec<SplitResult>,
    /// The folds.
    pub folds: Vec<SplitResult>,
    /// Mean ± sd over the trials of the Gardiner RMSE \[rad\].
    pub gardiner_rad: MeanSd,
    /// Mean ± sd over the trials of the GP RMSE \[rad\].
    pub gp_rad: MeanSd,
    /// Mean ± sd over the trials of the improvement [%].
    pub improvement_pct: MeanSd,
    /// Mean ± sd over the trials of the history-aware GP's RMSE \[rad\], when evaluated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gp_history_rad: Option<MeanSd>,
    /// Out-of-fold predictions of every sample (k-fold): `(x_next, gardiner, gp)` \[rad\].
    pub out_of_fold: Vec<[f64; 3]>,
}

/// Test predictions of one split: `(sample index, Gardiner, GP)` \[rad\].
type Predictions = Vec<(usize, f64, f64)>;

fn rmse(e: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = e.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    (s / n.max(1) as f64).sqrt()
}

/// Trains on `train`, tests on `test`; returns the result and the test predictions.
fn one_split(
    samples: &[Sample],
    histories: Option<&[f64]>,
    g: Gardiner,
    train: &[usize],
    test: &[usize],
    restarts: usize,
    seed: u64,
    fit: mpc::GpFit,
) -> Result<(SplitResult, Predictions), BenchError> {
    let tr: Vec<Sample> = train.iter().map(|&i| samples[i]).collect();
    let mut opts = GpEnhanced::default_options(seed);
    opts.restarts = restarts;
    let model = GpEnhanced::train_fit(g, &tr, None, GpEnhanced::default_kernel(), &opts, fit)?;
    let preds: Predictions = test
        .iter()
        .map(|&i| {
            let s = samples[i];
            (i, g.predict(s.x, s.u), model.predict(s.x, s.u))
        })
        .collect();
    let gr = rmse(preds.iter().map(|&(i, p, _)| p - samples[i].x_next));
    let gpr = rmse(preds.iter().map(|&(i, _, p)| p - samples[i].x_next));
    let gp_history_rad = match histories {
        Some(h) => {
            let th: Vec<f64> = train.iter().map(|&i| h[i]).collect();
            let m =
                GpEnhanced::train_fit(g, &tr, Some(&th), GpEnhanced::history_kernel(), &opts, fit)?;
            Some(rmse(test.iter().map(|&i| {
                let s = samples[i];
                m.predict_at(s.x, s.u, h[i]) - s.x_next
            })))
        }
        None => None,
    };
    Ok((
        SplitResult {
            n_train: train.len(),
            n_test: test.len(),
            gardiner_rad: gr,
            gp_rad: gpr,
            improvement_pct: 100.0 * (1.0 - gpr / gr),
            lml: model.gp.log_marginal_likelihood(),
            gp_history_rad,
        },
        preds,
    ))
}

/// Runs the random splits and the k-fold, the fits in parallel (each with its own seed, so the
/// result does not depend on the thread count). With `histories` (each sample's plastic
/// history, [`crate::data::Data::histories`]) the history-aware GP is fitted and tested on
/// every split too.
pub fn run(
    samples: &[Sample],
    histories: Option<&[f64]>,
    c: f64,
    s: &CvSettings,
) -> Result<CvReport, BenchError> {
    if samples.len() < 5 {
        return Err(BenchError::Input(format!(
            "cross-validation needs at least 5 samples, got {}",
            samples.len()
        )));
    }
    if s.trials == 0 && s.folds < 2 {
        return Err(BenchError::Input(
            "--trials 0 and --folds below 2 measure nothing: give at least one trial or two folds"
                .into(),
        ));
    }
    if s.folds > samples.len() {
        return Err(BenchError::Input(format!(
            "--folds {} exceeds the {} samples",
            s.folds,
            samples.len()
        )));
    }
    if !(s.test_fraction > 0.0 && s.test_fraction < 1.0) {
        return Err(BenchError::Input(format!(
            "--test-fraction must be in (0, 1), got {}",
            s.test_fraction
        )));
    }
    if s.inducing == 0 {
        return Err(BenchError::Input(
            "--inducing: the sparse GP needs at least 1 inducing input".into(),
        ));
    }
    if histories.is_some_and(|h| h.len() != samples.len()) {
        return Err(BenchError::Input(
            "cross-validation: one history per sample is needed".into(),
        ));
    }
    let g = Gardiner::new(c)?;
    let n = samples.len();
    let mut jobs: Vec<(bool, Vec<usize>, Vec<usize>)> =
        shuffle_split(n, s.test_fraction, s.trials, s.seed)
            .into_iter()
            .map(|(a, b)| (true, a, b))
            .collect();
    if s.folds >= 2 {
        jobs.extend(
            kfold(n, s.folds, s.seed)
                .into_iter()
                .map(|(a, b)| (false, a, b)),
        );
    }
    let results: Vec<Result<(SplitResult, Predictions), BenchError>> = jobs
        .par_iter()
        .enumerate()
        .map(|(j, (_, tr, te))| {
            one_split(
                samples,
                histories,
                g,
                tr,
                te,
                s.restarts,
                s.seed.wrapping_add(j as u64),
                mpc::GpFit {
                    kind: s.gp,
                    inducing: s.inducing,
                },
            )
        })
        .collect();
    let mut trials = Vec::new();
    let mut folds = Vec::new();
    let mut oof = vec![[f64::NAN; 3]; n];
    for ((is_trial, _, _), r) in jobs.iter().zip(results) {
        let (res, preds) = r?;
        if *is_trial {
            trials.push(res);
        } else {
            folds.push(res);
            for (i, pg, pp) in preds {
                oof[i] = [samples[i].x_next, pg, pp];
            }
        }
    }
    // The summary is over the random splits, or over the folds when there are none.
    let summary = if trials.is_empty() { &folds } else { &trials };
    let col = |f: fn(&SplitResult) -> f64| summary.iter().map(f).collect::<Vec<f64>>();
    Ok(CvReport {
        settings: *s,
        c_rad: c,
        gardiner_rad: MeanSd::of(&col(|r| r.gardiner_rad)),
        gp_rad: MeanSd::of(&col(|r| r.gp_rad)),
        improvement_pct: MeanSd::of(&col(|r| r.improvement_pct)),
        gp_history_rad: summary
            .iter()
            .map(|r| r.gp_history_rad)
            .collect::<Option<Vec<f64>>>()
            .filter(|v| !v.is_empty())
            .map(|v| MeanSd::of(&v)),
        trials,
        folds,
        out_of_fold: if s.folds >= 2 { oof } else { Vec::new() },
    })
}
