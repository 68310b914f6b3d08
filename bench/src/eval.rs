//! `bench eval`: every controller on plates it was not trained on.
//!
//! The controllers keep the model trained on the nominal dataset (its Gardiner constant `c`
//! and its GP) while the plant they bend is one of several **batches** (yield stress,
//! thickness, Young's modulus, pivot distance, mesh, gripper), from a flat or a pre-bent
//! **start**, under Gaussian measurement **noise**, at several **targets**. Seeds are paired:
//! every controller of a condition sees the same plant and the same noise draws (the `k`-th
//! measurement of run `r` is the `k`-th draw of a stream keyed by the condition's name and
//! `r`), so differences between controllers are differences of the controllers.
//!
//! A run ends when the measured angle is within tolerance (the controller is done), when it
//! is beyond `target + tolerance` (the webbing is overbent and bending cannot undo it), when
//! the controller chooses not to bend, after `max_bends` bends, or when the plant fails; a
//! plant failure is counted as a failure, never as a number.
//!
//! Metrics per cell (controller x condition): overbent (the *true* angle ever beyond
//! `target + tolerance`), success (true final angle within tolerance), false convergence
//! (measured within tolerance, truly outside), stall (ended short, the controller chose not
//! to bend or its last bend moved the true angle by less than a tenth of the tolerance),
//! reverse bends, bends, true final error, the plastic work the bends dissipated (the fatigue
//! proxy, [`fe_plant::BendingPlant::plastic_work`]; the fibers' peak plastic strain is not
//! used because at a perfectly plastic hinge it is a point value that depends on the mesh),
//! the accumulated permanent rotation `sum_k |x[k+1] - x[k]|`, and the controller's solve
//! time. Counts carry Wilson 95 % intervals.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use fe_plant::{AnyPlant, Backend, PlantConfig, SolidSettings};
use mpc::MpcProblem;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::stats::{summarise, CellKey};
pub use crate::stats::{wilson95, Cell, Pooled};
use crate::BenchError;

/// Where a run starts: a flat webbing, or one pre-bent on the cell's plant by a sequence of
/// inputs before the controller takes over. In files, one start per string (`pre:14,8.8`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Start {
    /// A virgin, flat webbing.
    Flat,
    /// Pre-bent by these inputs \[deg\], in order (`pre:14,8.8`).
    Pre(Vec<f64>),
}

impl Start {
    /// The starts of the default grid, as the flag writes them.
    pub const DEFAULT: &'static str = "flat,pre:8,pre:14,pre:14,8.8,pre:25,-8";

    /// The starts of the default grid ([`Start::DEFAULT`]).
    pub fn all() -> Vec<Start> {
        Start::parse_list(Start::DEFAULT).unwrap_or_default()
    }

    /// Parses a comma-separated list of starts: a number continues the `pre:` list before
    /// it, so `flat,pre:8,pre:14,8.8` is three starts.
    pub fn parse_list(s: &str) -> Result<Vec<Start>, String> {
        let mut out: Vec<Start> = Vec::new();
        for tok in s.split(',').map(str::trim) {
            if tok == "flat" {
                out.push(Start::Flat);
            } else if let Some(v) = tok.strip_prefix("pre:") {
                out.push(Start::Pre(vec![parse_pre(v, s)?]));
            } else {
                match out.last_mut() {
                    Some(Start::Pre(v)) => v.push(parse_pre(tok, s)?),
                    _ => {
                        return Err(format!(
                            "'{tok}' in '{s}' is not a start (flat, or pre: followed by comma-separated inputs in deg)"
                        ))
                    }
                }
            }
        }
        if out.is_empty() {
            return Err("no start given".into());
        }
        Ok(out)
    }
}

fn parse_pre(v: &str, all: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x.abs() <= 90.0 => Ok(x),
        _ => Err(format!(
            "'{v}' in '{all}' is not a pre-bend input in deg (a number in [-90, 90])"
        )),
    }
}

impl FromStr for Start {
    type Err = String;
    /// One start (`flat`, `pre:14,8.8`).
    fn from_str(s: &str) -> Result<Self, String> {
        let mut v = Start::parse_list(s)?;
        match v.len() {
            1 => Ok(v.remove(0)),
            n => Err(format!(
                "'{s}' is {n} starts in one entry; write one per entry"
            )),
        }
    }
}

impl TryFrom<String> for Start {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Start> for String {
    fn from(s: Start) -> String {
        s.to_string()
    }
}

impl fmt::Display for Start {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Start::Flat => write!(f, "flat"),
            Start::Pre(v) => {
                let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
                write!(f, "pre:{}", s.join(","))
            }
        }
    }
}

use mpc::select::{AnyController, Band as Limits};
pub use mpc::select::{ControllerId, ModelKind, Models, ONLINE_MEMORY};
use mpc::Session;
use plate::webbing::{fnv1a, run_closed_loop, FirstBend, Oracle};
pub use plate::webbing::{Batch, RunRecord, INTERPOLATION_LIMIT_DEG};

/// How the grid's axes are crossed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Design {
    /// Every target, crossed with each axis varied alone around the core condition (the
    /// first batch, start and noise level): batches at the core start and noise, starts on
    /// the core batch at the core noise, noise levels on the core batch from the core start.
    Oat,
    /// The full factorial: every batch x start x noise x target.
    Full,
}

impl fmt::Display for Design {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Design::Oat => "oat",
            Design::Full => "full",
        })
    }
}

impl FromStr for Design {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "oat" => Ok(Design::Oat),
            "full" => Ok(Design::Full),
            o => Err(format!("unknown design '{o}' (oat|full)")),
        }
    }
}

/// Settings of an evaluation (`bench eval`'s flags and the `[eval]` section of its file).
#[derive(Debug, Clone, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalSettings {
    /// Targets, in deg, comma separated; those above 30 are reported as extrapolation.
    #[arg(long = "targets-deg", value_delimiter = ',',
          default_values_t = EvalSettings::default().targets_deg)]
    pub targets_deg: Vec<f64>,
    /// Plant batches, comma separated (nominal, fine-mesh, free-gripper, S|t|E|d and a signed
    /// percentage such as S-10%, factors joined by & such as S-20%&t+5%, random:N for N
    /// plates drawn from the grade's ranges); the first is the core of the `oat` design.
    #[arg(long, value_delimiter = ',', default_values_t = EvalSettings::default().batches)]
    pub batches: Vec<Batch>,
    /// Starts, comma separated: flat, pre:U1[,U2...] (inputs in deg); the first is the core.
    #[arg(long, value_parser = Start::parse_list, default_value = Start::DEFAULT)]
    pub starts: ::std::vec::Vec<Start>,
    /// Measurement noise sd, in deg, comma separated; the first is the core.
    #[arg(long = "noise-deg", value_delimiter = ',',
          default_values_t = EvalSettings::default().noise_deg)]
    pub noise_deg: Vec<f64>,
    /// Controllers, comma separated: gardiner, gp, gph, MODEL-TAIL-qrN[-mM] (gardiner|gp|gph,
    /// zero|hold), gp-chance, gp-chance-online, gph-chance, gph-chance-online,
    /// gardiner-chance, oracle, secant (gph: the history-aware GP).
    #[arg(long, value_delimiter = ',', default_values_t = EvalSettings::default().controllers)]
    pub controllers: Vec<ControllerId>,
    /// Runs per noisy cell (a noise-free cell is deterministic and runs once).
    #[arg(long, default_value_t = EvalSettings::default().runs)]
    pub runs: usize,
    /// Seed of the noise streams.
    #[arg(long, default_value_t = EvalSettings::default().seed)]
    pub seed: u64,
    /// Tolerance, in deg.
    #[arg(long = "tolerance-deg", default_value_t = mpc::defaults::TOLERANCE_DEG)]
    pub tolerance_deg: f64,
    /// Most bends per run.
    #[arg(long = "max-bends", default_value_t = mpc::defaults::MAX_BENDS)]
    pub max_bends: usize,
    /// oat: each axis varied alone around the core, crossed with every target; full: the
    /// full factorial.
    #[arg(long, default_value_t = Design::Oat)]
    pub design: Design,
    /// GP restarts of the control model.
    #[arg(long = "gp-restarts", default_value_t = mpc::GpEnhanced::DEFAULT_RESTARTS)]
    pub gp_restarts: usize,
    /// Seed of the control model's fit.
    #[arg(long = "gp-seed", default_value_t = mpc::defaults::GP_SEED)]
    pub gp_seed: u64,
    /// The control models' GP: exact, sparse, or auto (exact up to 2,000 training rows).
    #[arg(long, default_value_t = mpc::GpKind::Exact)]
    pub gp: mpc::GpKind,
    /// Inducing inputs of the sparse GP.
    #[arg(long, default_value_t = mpc::GpFit::default().inducing)]
    pub inducing: usize,
    /// Worker threads (0: all cores); the results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// The plant the controllers bend: the beam (default) or the CalculiX solid (sim-to-real:
    /// the controllers keep their beam-trained models); `bench eval --plant` sets it.
    #[arg(skip)]
    #[serde(skip)]
    pub backend: Backend,
    /// The solid's settings (with `backend = Solid`).
    #[arg(skip)]
    #[serde(skip)]
    pub solid: SolidSettings,
    /// The chance controllers' risk (`[eval.chance]` in a file).
    #[command(flatten)]
    pub chance: mpc::Risk,
}

pub use datagen::job::MAX_THREADS;

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            targets_deg: vec![5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0],
            batches: Batch::all(),
            starts: Start::all(),
            noise_deg: vec![mpc::defaults::NOISE_DEG, 0.0, 0.2],
            controllers: ControllerId::all(),
            runs: 100,
            seed: 1,
            tolerance_deg: mpc::defaults::TOLERANCE_DEG,
            max_bends: mpc::defaults::MAX_BENDS,
            design: Design::Oat,
            gp_restarts: mpc::GpEnhanced::DEFAULT_RESTARTS,
            gp_seed: mpc::defaults::GP_SEED,
            gp: mpc::GpKind::Exact,
            inducing: mpc::GpFit::default().inducing,
            threads: 0,
            backend: Backend::Beam,
            solid: SolidSettings::default(),
            chance: mpc::Risk::default(),
        }
    }
}

impl EvalSettings {
    /// The reduced grid of the main job: targets 10, 20, 30, 35 deg; batches `nominal`,
    /// `S-20%`, `S+20%`, `free-gripper`; starts `flat` and `pre:14,8.8`; noise 0.08 deg;
    /// 5 runs per cell; one-factor-at-a-time.
    pub fn reduced() -> Self {
        Self {
            targets_deg: vec![10.0, 20.0, 30.0, 35.0],
            batches: vec![
                Batch::NOMINAL,
                Batch::yield_pct(-20.0),
                Batch::yield_pct(20.0),
                Batch::FREE_GRIPPER,
            ],
            starts: vec![Start::Flat, Start::Pre(vec![14.0, 8.8])],
            noise_deg: vec![mpc::defaults::NOISE_DEG],
            runs: 5,
            ..Self::default()
        }
    }

    /// The small grid of the solid plant (`bench eval --plant solid`): targets 10 and 20 deg,
    /// batch `nominal`, start `flat`, noise 0.08 deg, 3 runs per cell, the controllers
    /// `gardiner`, `gp`, `gp-chance`, `gp-chance-online` and `secant` (the oracle's search
    /// would cost hundreds of solid bends a run).
    pub fn solid() -> Self {
        Self {
            targets_deg: vec![10.0, 20.0],
            batches: vec![Batch::NOMINAL],
            starts: vec![Start::Flat],
            noise_deg: vec![mpc::defaults::NOISE_DEG],
            controllers: ["gardiner", "gp", "gp-chance", "gp-chance-online", "secant"]
                .iter()
                .filter_map(|c| c.parse().ok())
                .collect(),
            runs: 3,
            backend: Backend::Solid,
            ..Self::default()
        }
    }

    /// How the control models' GPs are fitted.
    pub fn gp_fit(&self) -> Result<mpc::GpFit, BenchError> {
        if self.inducing == 0 {
            return Err(BenchError::Input(
                "--inducing: the sparse GP needs at least 1 inducing input".into(),
            ));
        }
        Ok(mpc::GpFit {
            kind: self.gp,
            inducing: self.inducing,
        })
    }

    /// Checks the settings before any work; messages name the flag and quote the value.
    pub fn validate(&self) -> Result<(), BenchError> {
        let bad = |m: String| Err(BenchError::Input(m));
        self.chance.validate().map_err(BenchError::Input)?;
        if self.threads > MAX_THREADS {
            return bad(format!(
                "--threads: {} is above the maximum {MAX_THREADS}",
                self.threads
            ));
        }
        self.gp_fit()?;
        if self.targets_deg.is_empty()
            || self.batches.is_empty()
            || self.starts.is_empty()
            || self.noise_deg.is_empty()
            || self.controllers.is_empty()
        {
            return bad("--targets-deg, --batches, --starts, --noise-deg and --controllers each need at least one value".into());
        }
        for &t in &self.targets_deg {
            if !(t.is_finite() && t > 0.0 && t <= 90.0) {
                return bad(format!("--targets-deg: {t} is not in (0, 90] deg"));
            }
        }
        for &n in &self.noise_deg {
            if !(n.is_finite() && (0.0..=5.0).contains(&n)) {
                return bad(format!("--noise-deg: {n} is not in [0, 5] deg"));
            }
        }
        if !(self.tolerance_deg.is_finite()
            && self.tolerance_deg > 0.0
            && self.tolerance_deg < 10.0)
        {
            return bad(format!(
                "--tolerance-deg: {} is not in (0, 10) deg",
                self.tolerance_deg
            ));
        }
        if self.runs == 0 {
            return bad("--runs: 0 runs measure nothing; give at least 1".into());
        }
        if self.runs > 1_000_000 {
            return bad(format!("--runs: {} is above 1000000", self.runs));
        }
        if self.max_bends == 0 || self.max_bends > 50 {
            return bad(format!("--max-bends: {} is not in 1..=50", self.max_bends));
        }
        let mut seen = Vec::new();
        for c in &self.controllers {
            let id = c.to_string();
            if seen.contains(&id) {
                return bad(format!("--controllers: '{id}' is listed twice"));
            }
            seen.push(id);
        }
        let mut seen = Vec::new();
        for b in &self.batches {
            let id = b.to_string();
            if seen.contains(&id) {
                return bad(format!("--batches: '{id}' is listed twice"));
            }
            seen.push(id);
        }
        if self.backend == Backend::Solid {
            if self.batches.iter().any(|b| b.fine_mesh) {
                return bad(
                    "--batches: fine-mesh refines the beam's elements and fibers; the \
                            solid plant's mesh is --solid-mesh"
                        .into(),
                );
            }
            if self.controllers.contains(&ControllerId::Oracle) {
                return bad(
                    "--controllers: the oracle searches on clones of the plant, \
                            hundreds of bends a run: evaluate it on the beam plant"
                        .into(),
                );
            }
            self.solid
                .validate()
                .map_err(|e| BenchError::Input(format!("--solid-mesh: {e}")))?;
        }
        Ok(())
    }

    /// The conditions `(batch, start, noise)` of the design, each crossed with every target.
    fn conditions(&self) -> Vec<(usize, usize, usize)> {
        let mut v = Vec::new();
        match self.design {
            Design::Full => {
                for b in 0..self.batches.len() {
                    for s in 0..self.starts.len() {
                        for n in 0..self.noise_deg.len() {
                            v.push((b, s, n));
                        }
                    }
                }
            }
            Design::Oat => {
                for b in 0..self.batches.len() {
                    v.push((b, 0, 0));
                }
                for s in 1..self.starts.len() {
                    v.push((0, s, 0));
                }
                for n in 1..self.noise_deg.len() {
                    v.push((0, 0, n));
                }
            }
        }
        v
    }
}

/// A condition left out, with the reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    /// Batch name.
    pub batch: String,
    /// Start.
    pub start: String,
    /// Target \[deg\].
    pub target_deg: f64,
    /// Why.
    pub reason: String,
}

/// The evaluation's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// One record per controller x condition, in grid order.
    pub cells: Vec<Cell>,
    /// Conditions without runs (a start already within tolerance of, or past, the target; a
    /// pre-bend the plant could not make).
    pub skipped: Vec<Skipped>,
    /// Every run, in the cells' order (for the CSV and the figures).
    #[serde(skip)]
    pub runs: Vec<Vec<RunRecord>>,
    /// The design.
    pub design: Design,
    /// Runs per noisy cell.
    pub runs_per_cell: usize,
    /// Tolerance \[deg\].
    pub tolerance_deg: f64,
    /// Noise seed.
    pub seed: u64,
    /// The core start (the first given).
    pub core_start: String,
    /// The core noise level (the first given) \[deg\].
    pub core_noise_deg: f64,
    /// Batches in the order given.
    pub batches: Vec<String>,
    /// The plant the controllers bent (`beam` or `solid`).
    #[serde(default)]
    pub backend: Backend,
    /// The solid's mesh, `LxWxT` (solid evaluations only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solid_mesh: Option<String>,
    /// Multi-fidelity: the dataset whose residuals against the beam-trained model the GP
    /// controllers' model learned, and its rows (`bench eval --fidelity-data`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fidelity_data: Option<(String, usize)>,
    /// The chance controllers' risk in force.
    #[serde(default)]
    pub chance: mpc::Risk,
    /// Wall time \[s\].
    pub wall_s: f64,
}

/// A unit of work: runs of one controller on one condition, in order. A learning controller
/// carries what it learned from run to run (the webbings of one batch), so its runs form one
/// job; every other run is a job of its own.
struct Job {
    cell: usize,
    controller: ControllerId,
    plant: usize,
    target: f64,
    noise_sd: f64,
    seeds: Vec<u64>,
    /// The run is deterministic: made with the first seed, its record repeated per seed.
    replicate: bool,
}

/// Runs of one cell: `runs` for a controller that sees the noise at a noise level above 0
/// and for every controller on a `random:N` batch (its runs bend the batch's plates in
/// turn), one otherwise (a deterministic run).
fn cell_runs(s: &EvalSettings, c: ControllerId, batch: usize, noise_deg: f64) -> usize {
    if (c.sees_noise() && noise_deg > 0.0) || s.batches[batch].random > 0 {
        s.runs
    } else {
        1
    }
}

/// Number of runs [`run`] will make (for a progress bar): `runs` per cell of a controller that
/// sees the noise at a noise level above 0 or of a `random:N` batch, one per other cell. An
/// upper bound: a target that a pre-bent start already reaches (known only once the start is
/// bent) is skipped.
pub fn planned_runs(s: &EvalSettings) -> usize {
    s.conditions()
        .iter()
        .map(|&(b, _, n)| {
            s.controllers
                .iter()
                .map(|&c| cell_runs(s, c, b, s.noise_deg[n]))
                .sum::<usize>()
        })
        .sum::<usize>()
        * s.targets_deg.len()
}

/// Runs the evaluation: pre-bends every (batch, start) once, then every run of every cell in
/// parallel (rayon's current pool); results are the same for any thread count. `tick` is
/// called once per finished run.
pub fn run(
    nominal: &PlantConfig,
    models: &Models,
    s: &EvalSettings,
    tick: &(dyn Fn() + Sync),
) -> Result<EvalReport, BenchError> {
    s.validate()?;
    // The chance controllers' batch spread in force: the user's, else the grade's.
    let resolved = EvalSettings {
        chance: s.chance.resolve(nominal.springback_spread()),
        ..s.clone()
    };
    let s = &resolved;
    let t0 = Instant::now();
    if s.controllers.iter().any(ControllerId::needs_gp) && models.gp.is_none() {
        return Err(BenchError::Input(
            "a GP controller is listed but no GP model was trained".into(),
        ));
    }
    if s.controllers.iter().any(ControllerId::needs_history_gp) && models.gp_history.is_none() {
        return Err(BenchError::Input(
            "a history-aware controller (gph) is listed but no history-aware GP was trained".into(),
        ));
    }
    // Each batch's plates: one, or a random:N batch's N.
    // A random:N batch of a custom material has no ranges to draw from: its conditions are
    // skipped, with the reason (the default grid holds one), while any other batch that
    // does not apply is an error before any work.
    let custom = nominal.grade().is_none();
    let configs: Vec<Vec<PlantConfig>> = s
        .batches
        .iter()
        .map(|b| {
            if b.random > 0 && custom {
                Ok(Vec::new())
            } else {
                b.plants(nominal, s.seed)
            }
        })
        .collect::<Result<_, _>>()?;
    let conditions = s.conditions();
    // Start plants per (batch, start, plate) the design uses.
    let mut pairs: Vec<(usize, usize, usize)> = conditions
        .iter()
        .flat_map(|&(b, st, _)| (0..configs[b].len()).map(move |k| (b, st, k)))
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    // Each start plant with its plastic history (the largest loaded angle of its pre-bends),
    // which the controllers are told as the cell's robot would know it.
    let starts: Vec<Result<(AnyPlant, f64), String>> = pairs
        .par_iter()
        .map(|&(b, st, k)| -> Result<(AnyPlant, f64), String> {
            let mut p =
                AnyPlant::new(configs[b][k], s.backend, &s.solid).map_err(|e| e.to_string())?;
            let mut loaded_max = 0.0f64;
            if let Start::Pre(us) = &s.starts[st] {
                for &u in us {
                    loaded_max = loaded_max.max(p.angle() + u.to_radians());
                    p.bend(u.to_radians())
                        .map_err(|e| format!("pre-bend {u} deg of '{}': {e}", s.starts[st]))?;
                }
            }
            Ok((p, loaded_max))
        })
        .collect();
    let plant_of = |b: usize, st: usize, k: usize| pairs.binary_search(&(b, st, k)).unwrap_or(0);
    let tol = s.tolerance_deg.to_radians();
    let mut keys: Vec<(CellKey, f64)> = Vec::new();
    let mut skipped = Vec::new();
    let mut jobs = Vec::new();
    for &(b, st, n) in &conditions {
        for &target_deg in &s.targets_deg {
            let (batch, start) = (s.batches[b].to_string(), s.starts[st].to_string());
            // The batch's plates' start plants (one, or a random:N batch's N).
            let plates: Vec<usize> = (0..configs[b].len()).map(|k| plant_of(b, st, k)).collect();
            let mut x0s = Vec::with_capacity(plates.len());
            let mut failed = plates.is_empty().then(|| {
                "the plant's material is custom (no fe_plant::Grade has its constants): \
                 there are no grade ranges to draw random plates from"
                    .to_string()
            });
            for &pi in &plates {
                match &starts[pi] {
                    Ok((p, _)) => x0s.push(p.angle()),
                    Err(e) => {
                        failed = Some(e.clone());
                        break;
                    }
                }
            }
            if let Some(reason) = failed {
                skipped.push(Skipped {
                    batch,
                    start,
                    target_deg,
                    reason,
                });
                continue;
            }
            let x0_max = x0s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let x0 = x0s.iter().sum::<f64>() / x0s.len() as f64;
            let target = target_deg.to_radians();
            if x0_max >= target - tol {
                // One record per (batch, start, target), whatever the noise levels.
                if !skipped.iter().any(|k: &Skipped| {
                    k.batch == batch && k.start == start && k.target_deg == target_deg
                }) {
                    skipped.push(Skipped {
                        batch,
                        start,
                        target_deg,
                        reason: format!(
                            "the start is at {:.3} deg, not short of the band {target_deg} - {} deg",
                            x0_max.to_degrees(),
                            s.tolerance_deg
                        ),
                    });
                }
                continue;
            }
            let noise_deg = s.noise_deg[n];
            let condition = format!("{batch}|{start}|{target_deg}|{noise_deg}");
            for &c in &s.controllers {
                let cell = keys.len();
                keys.push((
                    CellKey {
                        controller: c.to_string(),
                        batch: batch.clone(),
                        target_deg,
                        start: start.clone(),
                        noise_deg,
                    },
                    x0.to_degrees(),
                ));
                let runs = cell_runs(s, c, b, noise_deg);
                // A run that neither sees noise nor learns is the same on every visit of
                // its plate: it is made once per plate and its record repeated.
                let replicate = !(c.learns() || c.sees_noise() && noise_deg > 0.0);
                // Run r bends plate r mod N; the cell's runs are listed plate by plate.
                for (k, &pi) in plates.iter().enumerate() {
                    let seeds: Vec<u64> = (k..runs)
                        .step_by(plates.len())
                        .map(|r| s.seed ^ fnv1a(&format!("{condition}|{r}")))
                        .collect();
                    if seeds.is_empty() {
                        continue;
                    }
                    let mut push = |seeds: Vec<u64>| {
                        jobs.push(Job {
                            cell,
                            controller: c,
                            plant: pi,
                            target,
                            noise_sd: noise_deg.to_radians(),
                            seeds,
                            replicate,
                        })
                    };
                    if c.learns() || replicate {
                        push(seeds);
                    } else {
                        for sd in seeds {
                            push(vec![sd]);
                        }
                    }
                }
            }
        }
    }
    let u_max = MpcProblem::paper().u_max;
    let first_bends: Vec<FirstBend<AnyPlant>> =
        pairs.iter().map(|_| FirstBend::at(u_max)).collect();
    let results: Vec<Result<Vec<RunRecord>, BenchError>> = jobs
        .par_iter()
        .map(|j| {
            let (start, loaded_max) = match &starts[j.plant] {
                Ok((p, h)) => (p, *h),
                Err(e) => return Err(BenchError::Input(e.clone())),
            };
            let lim = Limits {
                target: j.target,
                tolerance: tol,
                u_max,
                max_bends: s.max_bends,
            };
            let mut out = Vec::with_capacity(j.seeds.len());
            let first = Some(&first_bends[j.plant]);
            if j.controller == ControllerId::Oracle {
                let oracle = Oracle::new(start.clone());
                let mut session = Session::new(oracle, lim, 1.0)?;
                let rec = run_closed_loop(&mut session, start.clone(), 0.0, 0, first)?;
                for _ in &j.seeds {
                    out.push(rec.clone());
                    tick();
                }
                return Ok(out);
            }
            // A learning rule's runs are webbings of one batch, in order: what it learned
            // goes on to the next; each webbing has its own history.
            let mut session: Option<Session<AnyController>> = None;
            for &seed in &j.seeds {
                if j.replicate && !out.is_empty() {
                    out.push(out[0].clone());
                    tick();
                    continue;
                }
                let spec = s.chance.spec(j.controller)?;
                let mut s = match session.take() {
                    Some(s) => s.next_webbing(spec, models, lim, loaded_max)?,
                    None => Session::open(spec, models, lim, loaded_max)?,
                };
                out.push(run_closed_loop(
                    &mut s,
                    start.clone(),
                    j.noise_sd,
                    seed,
                    first,
                )?);
                session = Some(s);
                tick();
            }
            Ok(out)
        })
        .collect();
    let mut per_cell: Vec<Vec<RunRecord>> = vec![Vec::new(); keys.len()];
    for (j, r) in jobs.iter().zip(results) {
        per_cell[j.cell].extend(r?);
    }
    let cells = keys
        .iter()
        .zip(&per_cell)
        .map(|((k, x0), runs)| summarise(k, *x0, runs, s.max_bends))
        .collect();
    Ok(EvalReport {
        cells,
        skipped,
        runs: per_cell,
        design: s.design,
        runs_per_cell: s.runs,
        tolerance_deg: s.tolerance_deg,
        seed: s.seed,
        core_start: s.starts[0].to_string(),
        core_noise_deg: s.noise_deg[0],
        batches: s.batches.iter().map(Batch::to_string).collect(),
        backend: s.backend,
        solid_mesh: (s.backend == Backend::Solid).then(|| s.solid.mesh.to_string()),
        fidelity_data: None,
        chance: s.chance,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

impl EvalReport {
    /// Controllers in first-seen order.
    pub fn controllers(&self) -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        for c in &self.cells {
            if !v.contains(&c.controller) {
                v.push(c.controller.clone());
            }
        }
        v
    }

    /// Pools the cells that `keep` selects, per controller and per `group` key (in the
    /// groups' first-seen order).
    pub fn pool(
        &self,
        keep: impl Fn(&Cell) -> bool,
        group: impl Fn(&Cell) -> String,
    ) -> (Vec<String>, BTreeMap<(String, String), Pooled>) {
        let mut groups: Vec<String> = Vec::new();
        let mut out: BTreeMap<(String, String), Pooled> = BTreeMap::new();
        for c in self.cells.iter().filter(|c| keep(c)) {
            let g = group(c);
            if !groups.contains(&g) {
                groups.push(g.clone());
            }
            out.entry((c.controller.clone(), g)).or_default().add(c);
        }
        (groups, out)
    }

    /// Whether `c` is at the core start and noise level with an in-range target: the cells
    /// the per-batch tables and figures pool.
    pub fn is_core(&self, c: &Cell) -> bool {
        c.start == self.core_start && c.noise_deg == self.core_noise_deg && !c.extrapolation
    }

    /// `results.json`'s `eval` object.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed dataset and the control GP fitted on it (no restarts).
    fn committed_data_and_gp() -> (crate::data::Data, mpc::GpEnhanced) {
        let d = crate::data::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv"),
        )
        .unwrap();
        let gp = crate::control::train_gp(&d.samples(), d.c, 0, 1).unwrap();
        (d, gp)
    }

    #[test]
    fn the_online_controller_carries_what_it_learned_to_the_next_webbing() {
        let (d, gp) = committed_data_and_gp();
        let n0 = gp.gp.len();
        let models = Models::of(gp);
        let id: ControllerId = "gp-chance-online".parse().unwrap();
        let lim = |deg: f64| Limits {
            target: deg.to_radians(),
            tolerance: 0.65f64.to_radians(),
            u_max: MpcProblem::paper().u_max,
            max_bends: 5,
        };
        let mut s = Session::open(id, &models, lim(15.0), 0.0).unwrap();
        let plant = fe_plant::BendingPlant::new(d.plant).unwrap();
        let r = run_closed_loop(&mut s, plant.clone(), 0.0, 1, None).unwrap();
        assert!(r.success && r.bends() >= 1, "{r:?}");
        let learned = |p: &AnyController| match p {
            AnyController::ChanceOnline(c) => (c.ctl.model().model.gp.len(), c.learned),
            _ => panic!("not the online controller"),
        };
        let p = s.into_policy();
        assert_eq!(learned(&p), (n0 + r.bends(), r.bends()));
        // The next webbing, at another target: the same GP, the new target.
        let q = p.next_webbing(id, &models, &lim(22.0)).unwrap();
        assert_eq!(learned(&q), (n0 + r.bends(), r.bends()));
        match &q {
            AnyController::ChanceOnline(c) => {
                assert_eq!(c.ctl.problem().x_ref, 22f64.to_radians());
            }
            _ => unreachable!(),
        }
        // A controller that does not learn starts afresh.
        let id: ControllerId = "gp-chance".parse().unwrap();
        let p = AnyController::new(id, &models, &lim(15.0)).unwrap();
        assert!(matches!(
            p.next_webbing(id, &models, &lim(22.0)).unwrap(),
            AnyController::ChanceGp(_)
        ));
    }

    #[test]
    fn a_memoised_first_bend_is_the_bend_itself() {
        // Noisy runs to 40 deg open with the input bound: with the memo every run's record is
        // the one without it (the solve time aside), the memo holds the bound's bend, and a
        // bend by another input is not taken from it.
        let (d, gp) = committed_data_and_gp();
        let models = Models::of(gp);
        let lim = Limits {
            target: 40f64.to_radians(),
            tolerance: 0.65f64.to_radians(),
            u_max: MpcProblem::paper().u_max,
            max_bends: 5,
        };
        let plant = fe_plant::BendingPlant::new(d.plant).unwrap();
        let memo = FirstBend::at(lim.u_max);
        for id in ["gp-chance", "gardiner-zero-qr10"] {
            let id: ControllerId = id.parse().unwrap();
            for seed in 1..4 {
                let mut a = Session::open(id, &models, lim, 0.0).unwrap();
                let mut b = Session::open(id, &models, lim, 0.0).unwrap();
                let mut with =
                    run_closed_loop(&mut a, plant.clone(), 0.0014, seed, Some(&memo)).unwrap();
                let without = run_closed_loop(&mut b, plant.clone(), 0.0014, seed, None).unwrap();
                with.solve_s = without.solve_s;
                assert_eq!(with, without, "{id} seed {seed}");
            }
        }
        let (x, after) = memo.bend(&plant, lim.u_max).unwrap().unwrap();
        let mut fresh = plant.clone();
        assert_eq!(
            fresh.bend(lim.u_max).unwrap().x_after.to_bits(),
            x.to_bits()
        );
        assert_eq!(after.angle().to_bits(), fresh.angle().to_bits());
        assert!(memo.bend(&plant, 0.5 * lim.u_max).is_none());
    }

    #[test]
    fn a_random_batch_bends_its_plates_in_turn_with_the_grades_spread() {
        let d = crate::data::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv"),
        )
        .unwrap();
        let models = Models::gardiner(mpc::Gardiner::new(d.c).unwrap());
        let s = EvalSettings {
            targets_deg: vec![15.0],
            batches: vec!["random:3".parse().unwrap()],
            starts: vec![Start::Flat],
            noise_deg: vec![0.08],
            controllers: ["oracle", "secant"].map(|c| c.parse().unwrap()).to_vec(),
            runs: 6,
            ..EvalSettings::default()
        };
        assert_eq!(
            planned_runs(&s),
            12,
            "every controller makes `runs` runs on the plates"
        );
        let r = run(&d.plant, &models, &s, &|| ()).unwrap();
        assert_eq!(r.cells.len(), 2);
        // The spread in force is the grade's, written to the report.
        let want = 100.0 * d.plant.springback_spread().unwrap();
        assert_eq!(r.chance.batch_spread_pct, Some(want));
        let plates = Batch::plants(&s.batches[0], &d.plant, s.seed).unwrap();
        for (cell, runs) in r.cells.iter().zip(&r.runs) {
            assert_eq!(runs.len(), 6, "{}", cell.controller);
            // Listed plate by plate: runs 2k and 2k+1 bend plate k; the plates differ, so
            // their runs do.
            if cell.controller == "oracle" {
                for k in 0..3 {
                    assert_eq!(
                        runs[2 * k],
                        runs[2 * k + 1],
                        "the oracle is made once per plate"
                    );
                }
            }
            assert_ne!(
                runs[0].states_deg, runs[2].states_deg,
                "{}",
                cell.controller
            );
            assert_ne!(
                runs[2].states_deg, runs[4].states_deg,
                "{}",
                cell.controller
            );
        }
        // Plate k's runs are the runs of that plate as the nominal one.
        for k in 0..3 {
            let alone = EvalSettings {
                batches: vec![Batch::NOMINAL],
                controllers: vec![ControllerId::Oracle],
                ..s.clone()
            };
            let one = run(&plates[k], &models, &alone, &|| ()).unwrap();
            let (mut a, mut b) = (one.runs[0][0].clone(), r.runs[0][2 * k].clone());
            (a.solve_s, b.solve_s) = (0.0, 0.0);
            assert_eq!(a, b, "plate {k}");
        }
        // On a custom material a random batch is skipped, naming why; the others run.
        let mixed = EvalSettings {
            batches: vec!["random:3".parse().unwrap(), Batch::NOMINAL],
            ..s.clone()
        };
        let r = run(&plates[0], &models, &mixed, &|| ()).unwrap();
        assert!(r.cells.iter().all(|c| c.batch == "nominal") && !r.cells.is_empty());
        assert!(
            r.skipped
                .iter()
                .any(|k| k.batch == "random:3" && k.reason.contains("custom")),
            "{:?}",
            r.skipped
        );
    }

    #[test]
    fn starts_parse_with_commas_inside() {
        let v = Start::parse_list("flat,pre:8,pre:14,pre:14,8.8,pre:25,-8").unwrap();
        assert_eq!(v, Start::all());
        let names: Vec<String> = v.iter().map(Start::to_string).collect();
        assert_eq!(
            names,
            ["flat", "pre:8", "pre:14", "pre:14,8.8", "pre:25,-8"]
        );
        assert!(Start::parse_list("8,flat").is_err());
        assert!(Start::parse_list("pre:x").is_err());
        assert!(Start::parse_list("flat,pre:200").is_err());
    }

    #[test]
    fn designs_cross_the_axes_as_documented() {
        let s = EvalSettings::default();
        let b = s.batches.len();
        assert_eq!(b, 22);
        let oat = s.conditions();
        // Each batch at the core start and noise, the other 4 starts and 2 noise levels on
        // the core batch.
        assert_eq!(oat.len(), b + 4 + 2);
        assert!(oat.iter().all(|&(b, st, n)| [b != 0, st != 0, n != 0]
            .iter()
            .filter(|x| **x)
            .count()
            <= 1));
        let full = EvalSettings {
            design: Design::Full,
            ..s
        }
        .conditions();
        assert_eq!(full.len(), b * 5 * 3);
    }
}
