//! Closed loops of Gardiner-MPC and GP-MPC on the FE plant.

use std::collections::BTreeMap;
use std::time::Instant;

use fe_plant::{BendingPlant, PlantConfig};
use mpc::{
    run_episode, Controller, Episode, Gardiner, GpEnhanced, MpcProblem, Outcome, Plant, Sample,
    SolverSettings, SpringbackModel, Stopping, Tail,
};
use serde::{Deserialize, Serialize};

use crate::BenchError;

/// The FE plant as the controller sees it: a fresh virgin webbing, bent and measured.
pub struct FePlant {
    plant: BendingPlant,
}

impl FePlant {
    /// A virgin webbing of `config`.
    pub fn new(config: PlantConfig) -> Result<Self, BenchError> {
        Ok(Self {
            plant: BendingPlant::new(config)?,
        })
    }
}

impl Plant for FePlant {
    fn bend(&mut self, u: f64) -> Result<f64, Box<dyn std::error::Error + Send + Sync>> {
        self.plant
            .bend(u)
            .map(|o| o.x_after)
            .map_err(|e| Box::new(e) as Box<dyn std::error::Error + Send + Sync>)
    }
}

pub use mpc::select::ModelKind;

/// Settings of the closed-loop study (`bench mpc`'s flags, the main job's and the `[mpc]`
/// section of the file).
#[derive(Debug, Clone, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlSettings {
    /// Target angle, in deg (also the upper state bound).
    #[arg(long = "target-deg", default_value_t = ControlSettings::default().target_deg)]
    pub target_deg: f64,
    /// Tolerance, in deg.
    #[arg(long = "tolerance-deg", default_value_t = ControlSettings::default().tolerance_deg)]
    pub tolerance_deg: f64,
    /// Most bends per webbing.
    #[arg(long = "max-bends", default_value_t = ControlSettings::default().max_bends)]
    pub max_bends: usize,
    /// Measurement noise sd of the noisy runs, in deg.
    #[arg(long = "noise-deg", default_value_t = ControlSettings::default().noise_deg)]
    pub noise_deg: f64,
    /// Noisy runs per configuration.
    #[arg(long, default_value_t = ControlSettings::default().runs)]
    pub runs: usize,
    /// Seed of the first noisy run (run `i` uses `seed + i`).
    #[arg(long, default_value_t = ControlSettings::default().seed)]
    pub seed: u64,
    /// Q/R values, comma separated (Q = Qf, R = 1).
    #[arg(long = "qr", value_delimiter = ',', default_values_t = ControlSettings::default().q_over_r)]
    pub q_over_r: Vec<f64>,
    /// Control-horizon conventions, comma separated: zero, hold.
    #[arg(long = "tail", value_delimiter = ',', default_values_t = ControlSettings::default().tails)]
    pub tails: Vec<Tail>,
    /// Models, comma separated: gardiner, gp.
    #[arg(long = "model", value_delimiter = ',', default_values_t = ControlSettings::default().models)]
    pub models: Vec<ModelKind>,
    /// Prediction horizon P.
    #[arg(long, default_value_t = ControlSettings::default().horizon)]
    pub horizon: usize,
    /// Control horizon M.
    #[arg(long = "control-horizon", default_value_t = ControlSettings::default().control_horizon)]
    pub control_horizon: usize,
    /// GP restarts of the control model's fit (trained on the whole dataset).
    #[arg(id = "mpc:restarts", long = "gp-restarts", default_value_t = ControlSettings::default().restarts)]
    pub restarts: usize,
    /// Seed of that fit.
    #[arg(long = "gp-seed", default_value_t = ControlSettings::default().gp_seed)]
    pub gp_seed: u64,
    /// The chance controllers' risk (`[mpc.chance]` in a file).
    #[command(flatten)]
    pub chance: mpc::Risk,
}

impl Default for ControlSettings {
    /// The paper's study: its problem (`MpcProblem::paper`, Table 3: target, tolerance,
    /// bends, horizons) with both models, both tails, Q/R 10 and 1000, 10 noisy runs at
    /// 0.08 deg, and the control model's default fit.
    fn default() -> Self {
        let p = MpcProblem::paper();
        let stop = Stopping::paper();
        Self {
            target_deg: p.x_ref.to_degrees(),
            tolerance_deg: stop.tolerance.to_degrees(),
            max_bends: stop.max_bends,
            noise_deg: mpc::defaults::NOISE_DEG,
            runs: 10,
            seed: 1,
            q_over_r: vec![p.q / p.r, 1000.0],
            tails: vec![Tail::Zero, Tail::Hold],
            models: vec![ModelKind::Gardiner, ModelKind::Gp],
            horizon: p.horizon,
            control_horizon: p.control_horizon,
            restarts: GpEnhanced::DEFAULT_RESTARTS,
            gp_seed: GpEnhanced::DEFAULT_SEED,
            chance: mpc::Risk::default(),
        }
    }
}

impl ControlSettings {
    /// The MPC problem of one configuration: the paper's Table 3 with this target (also the
    /// upper state bound, as in the paper), horizons, `Q = Qf = q_over_r`, `R = 1` and the tail
    /// convention.
    pub fn problem(&self, q_over_r: f64, tail: Tail) -> MpcProblem {
        MpcProblem {
            horizon: self.horizon,
            control_horizon: self.control_horizon,
            q: q_over_r,
            qf: q_over_r,
            r: 1.0,
            x_ref: self.target_deg.to_radians(),
            x_max: self.target_deg.to_radians(),
            tail,
            ..MpcProblem::paper()
        }
    }

    /// When each episode stops: this tolerance and bend budget.
    pub fn stopping(&self) -> Stopping {
        Stopping {
            tolerance: self.tolerance_deg.to_radians(),
            max_bends: self.max_bends,
        }
    }

    /// Checks the settings before any work.
    pub fn validate(&self) -> Result<(), BenchError> {
        self.chance.validate().map_err(BenchError::Input)?;
        if self.models.is_empty() || self.tails.is_empty() || self.q_over_r.is_empty() {
            return Err(BenchError::Input(
                "--model, --tail and --qr each need at least one value".into(),
            ));
        }
        if self.models.contains(&ModelKind::GpHistory) {
            return Err(BenchError::Input(
                "--model gph: the model grid runs the paper's episodes without a webbing history; \
                 run the history-aware model as --controllers gph,gph-zero-qr1000,gph-chance"
                    .into(),
            ));
        }
        // In the units the user typed, before any conversion.
        let range = |flag: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
            let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
            if ok {
                Ok(())
            } else {
                Err(BenchError::Input(format!(
                    "--{flag}: {} is not in {}{}, {}]",
                    num(v),
                    if open_lo { "(" } else { "[" },
                    num(lo),
                    num(hi)
                )))
            }
        };
        range("target-deg", self.target_deg, 0.0, 90.0, true)?;
        range("tolerance-deg", self.tolerance_deg, 0.0, 10.0, true)?;
        range("noise-deg", self.noise_deg, 0.0, 5.0, false)?;
        for &qr in &self.q_over_r {
            range("qr", qr, 0.0, 1e9, true)?;
        }
        if !(1..=50).contains(&self.max_bends) {
            return Err(BenchError::Input(format!(
                "--max-bends: {} is not in 1..=50",
                self.max_bends
            )));
        }
        if self.runs > 1_000_000 {
            return Err(BenchError::Input(format!(
                "--runs: {} is above 1000000",
                self.runs
            )));
        }
        fn dup<T: PartialEq + std::fmt::Display>(flag: &str, v: &[T]) -> Result<(), BenchError> {
            for (i, a) in v.iter().enumerate() {
                if v[..i].contains(a) {
                    return Err(BenchError::Input(format!(
                        "--{flag}: '{a}' is listed twice"
                    )));
                }
            }
            Ok(())
        }
        dup("model", &self.models)?;
        dup("tail", &self.tails)?;
        dup("qr", &self.q_over_r)?;
        for &qr in &self.q_over_r {
            self.problem(qr, Tail::Zero).validate()?;
        }
        Ok(())
    }
}

/// A number as a user would type it: plain, or in exponent form when very large or small.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && (v.abs() >= 1e7 || v.abs() < 1e-4) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The result of one configuration (model, tail, Q/R).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigResult {
    /// Model name.
    pub model: String,
    /// Tail convention.
    pub tail: Tail,
    /// Q/R.
    pub q_over_r: f64,
    /// Bends to convergence of each noisy run.
    pub steps_noisy: Vec<Option<usize>>,
    /// Final true errors of the noisy runs \[deg\].
    pub final_errors_noisy_deg: Vec<f64>,
    /// The noise-free episode.
    pub episode: Episode,
    /// The noisy episodes, in run order (for the figures; not in results.json).
    #[serde(skip)]
    pub noisy: Vec<Episode>,
    /// Wall time of the noise-free episode \[s\].
    pub episode_s: f64,
}

impl ConfigResult {
    /// Bends to convergence without noise (`None`: did not converge).
    pub fn steps_noise_free(&self) -> Option<usize> {
        self.episode.outcome.steps_to_converge()
    }

    /// How the noise-free episode ended.
    pub fn outcome_noise_free(&self) -> &Outcome {
        &self.episode.outcome
    }

    /// Final true error of the noise-free episode \[deg\].
    pub fn final_error_deg(&self) -> f64 {
        self.episode.final_error.to_degrees()
    }
}

/// The whole closed-loop study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlReport {
    /// Settings.
    pub settings: ControlSettings,
    /// One entry per (model, tail, Q/R), in that nesting order.
    pub results: Vec<ConfigResult>,
    /// Wall time of the control GP's fit \[s\].
    pub gp_fit_s: f64,
}

impl ControlReport {
    /// The entry of one configuration.
    pub fn get(&self, model: &str, tail: Tail, q_over_r: f64) -> Option<&ConfigResult> {
        self.results
            .iter()
            .find(|r| r.model == model && r.tail == tail && r.q_over_r == q_over_r)
    }

    /// `results.json`'s `mpc` object: model -> tail -> Q/R -> steps and errors.
    pub fn to_json(&self) -> serde_json::Value {
        let mut out: BTreeMap<String, BTreeMap<String, BTreeMap<String, serde_json::Value>>> =
            BTreeMap::new();
        for r in &self.results {
            out.entry(r.model.clone())
                .or_default()
                .entry(r.tail.to_string())
                .or_default()
                .insert(
                    format!("{}", r.q_over_r),
                    serde_json::json!({
                        "steps_noise_free": r.steps_noise_free(),
                        "outcome_noise_free": r.outcome_noise_free(),
                        "steps_noisy": r.steps_noisy,
                        "final_error_deg": r.final_error_deg(),
                        "final_errors_noisy_deg": r.final_errors_noisy_deg,
                        "inputs_deg": r.episode.inputs.iter().map(|u| u.to_degrees()).collect::<Vec<_>>(),
                        "states_deg": r.episode.states.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
                    }),
                );
        }
        serde_json::to_value(out).unwrap_or(serde_json::Value::Null)
    }
}

/// Fewest triplets the control GP is trained on (as cross-validation needs).
pub const MIN_TRAINING_ROWS: usize = 5;

/// Trains the control GP on every sample (the exact GP).
pub fn train_gp(
    samples: &[Sample],
    c: f64,
    restarts: usize,
    seed: u64,
) -> Result<GpEnhanced, BenchError> {
    train_gp_fit(samples, c, restarts, seed, mpc::GpFit::default())
}

/// [`train_gp`] with the GP `fit` says (exact, sparse or auto; [`GpEnhanced::train_fit`]).
pub fn train_gp_fit(
    samples: &[Sample],
    c: f64,
    restarts: usize,
    seed: u64,
    fit: mpc::GpFit,
) -> Result<GpEnhanced, BenchError> {
    let opts = control_options(samples, restarts, seed)?;
    Ok(GpEnhanced::train_fit(
        Gardiner::new(c)?,
        samples,
        None,
        GpEnhanced::default_kernel(),
        &opts,
        fit,
    )?)
}

/// Trains the history-aware control GP ([`GpEnhanced::train_history`], inputs `[x, u, h]`,
/// [`GpEnhanced::history_kernel`]) on every sample with its history.
pub fn train_history_gp(
    samples: &[Sample],
    histories: &[f64],
    c: f64,
    restarts: usize,
    seed: u64,
) -> Result<GpEnhanced, BenchError> {
    train_history_gp_fit(samples, histories, c, restarts, seed, mpc::GpFit::default())
}

/// [`train_history_gp`] with the GP `fit` says.
pub fn train_history_gp_fit(
    samples: &[Sample],
    histories: &[f64],
    c: f64,
    restarts: usize,
    seed: u64,
    fit: mpc::GpFit,
) -> Result<GpEnhanced, BenchError> {
    let opts = control_options(samples, restarts, seed)?;
    Ok(GpEnhanced::train_fit(
        Gardiner::new(c)?,
        samples,
        Some(histories),
        GpEnhanced::history_kernel(),
        &opts,
        fit,
    )?)
}

/// The control GP's fit options (mpc's defaults with `restarts` and `seed`), once the data
/// are enough to fit it.
fn control_options(
    samples: &[Sample],
    restarts: usize,
    seed: u64,
) -> Result<gp::GpOptions, BenchError> {
    if samples.len() < MIN_TRAINING_ROWS {
        return Err(BenchError::Input(format!(
            "the control GP needs at least {MIN_TRAINING_ROWS} triplets, the data has {}",
            samples.len()
        )));
    }
    let mut opts = GpEnhanced::default_options(seed);
    opts.restarts = restarts;
    Ok(opts)
}

/// The multi-fidelity model: `base` (trained on the beam's data) with a GP on the residuals of
/// `samples` (bends of another plant, the solid) against it, the same kernel and options as
/// [`train_gp`].
pub fn train_on(
    base: GpEnhanced,
    samples: &[Sample],
    restarts: usize,
    seed: u64,
) -> Result<GpEnhanced, BenchError> {
    train_on_fit(base, samples, restarts, seed, mpc::GpFit::default())
}

/// [`train_on`] with the residual GP `fit` says (the base may hold either GP).
pub fn train_on_fit(
    base: GpEnhanced,
    samples: &[Sample],
    restarts: usize,
    seed: u64,
    fit: mpc::GpFit,
) -> Result<GpEnhanced, BenchError> {
    if samples.len() < MIN_TRAINING_ROWS {
        return Err(BenchError::Input(format!(
            "--fidelity-data: the residual GP needs at least {MIN_TRAINING_ROWS} triplets, the \
             data has {}",
            samples.len()
        )));
    }
    let mut opts = GpEnhanced::default_options(seed);
    opts.restarts = restarts;
    Ok(GpEnhanced::train_on_fit(
        base,
        samples,
        GpEnhanced::default_kernel(),
        &opts,
        fit,
    )?)
}

fn run_config<M: SpringbackModel + mpc::Memory>(
    model: M,
    plant: &PlantConfig,
    s: &ControlSettings,
    q_over_r: f64,
    tail: Tail,
    tick: &dyn Fn(),
) -> Result<ConfigResult, BenchError> {
    let name = model.name().to_string();
    let mut ctl = Controller::new(model, s.problem(q_over_r, tail), SolverSettings::default())?;
    let t = Instant::now();
    let stop = s.stopping();
    let ep = run_episode(&mut ctl, &mut FePlant::new(*plant)?, 0.0, &stop, 0.0, 0)?;
    let episode_s = t.elapsed().as_secs_f64();
    tick();
    let mut steps_noisy = Vec::with_capacity(s.runs);
    let mut errs = Vec::with_capacity(s.runs);
    let mut noisy = Vec::with_capacity(s.runs);
    for run in 0..s.runs {
        let e = run_episode(
            &mut ctl,
            &mut FePlant::new(*plant)?,
            0.0,
            &stop,
            s.noise_deg.to_radians(),
            s.seed.wrapping_add(run as u64),
        )?;
        steps_noisy.push(e.outcome.steps_to_converge());
        errs.push(e.final_error.to_degrees());
        noisy.push(e);
        tick();
    }
    Ok(ConfigResult {
        model: name,
        tail,
        q_over_r,
        steps_noisy,
        final_errors_noisy_deg: errs,
        episode: ep,
        noisy,
        episode_s,
    })
}

/// Number of episodes the study runs (for progress bars).
pub fn episodes(s: &ControlSettings) -> usize {
    s.models.len() * s.tails.len() * s.q_over_r.len() * (1 + s.runs)
}

/// Runs every configuration on fresh FE webbings. `gp` is the control GP (trained on the whole
/// dataset) when the study includes the GP model.
pub fn run(
    plant: &PlantConfig,
    c: f64,
    gp: Option<&GpEnhanced>,
    gp_fit_s: f64,
    s: &ControlSettings,
    tick: &dyn Fn(),
) -> Result<ControlReport, BenchError> {
    s.validate()?;
    let g = Gardiner::new(c)?;
    let mut results = Vec::new();
    for m in &s.models {
        for &tail in &s.tails {
            for &qr in &s.q_over_r {
                let r = match m {
                    ModelKind::Gp => {
                        let gp = gp.ok_or_else(|| {
                            BenchError::Input("the GP model was not trained".into())
                        })?;
                        run_config(gp, plant, s, qr, tail, tick)?
                    }
                    ModelKind::Gardiner => run_config(g, plant, s, qr, tail, tick)?,
                    ModelKind::GpHistory => {
                        return Err(BenchError::Input(
                            "--model gph: refused by the settings' validation".into(),
                        ))
                    }
                };
                results.push(r);
            }
        }
    }
    Ok(ControlReport {
        settings: s.clone(),
        results,
        gp_fit_s,
    })
}
