//! # plate
//!
//! A whole plate bent to a target curve, webbing by webbing (`bench plate` runs it).
//!
//! The surgeon's input is a contour ([`curve::Curve`]); the plate is a chain of `n`
//! eyelets joined by `n - 1` webbings ([`chain::Chain`]), each webbing its own FE plant
//! with its own plastic history. The planner places the eyelets on the curve at the fixed
//! pitch ([`chain::place`]), which gives each webbing its target angle, and refuses a curve
//! whose angles lie beyond reach before any bend. Then, per [`Strategy`], it bends the
//! webbings one after the other, each with a controller of the evaluation
//! ([`ControllerId`]), mirrored for a webbing that turns right; after each webbing it may
//! re-target the webbings not yet bent from the angle it *measured* ([`chain::retarget`]).
//!
//! The planner's order is from eyelet 0 (the reference, held on the curve's first point)
//! outward: then every error of a finished webbing can be absorbed by the ones after it,
//! and the only error left at eyelet `i + 1` is webbing `i`'s own. That makes the per-webbing
//! band follow from the eyelet tolerance: `band = tolerance_mm / (p - h)`, the lever from
//! the hinge to the eyelet it places. Bending every webbing to its original target cannot
//! absorb anything, so that strategy keeps the single-webbing band (`tolerance_deg`), as an
//! operator would without a planner.
//!
//! A controller that learns (`gp-chance-online`) carries what it learned from one webbing to
//! the next of the same plate. Measurement noise streams are keyed by (run, webbing), and the
//! plants of a run are the same for every strategy (paired comparison).
//!
//! Each webbing's closed loop is [`webbing::run_closed_loop`], an [`mpc::Session`] driven
//! against the webbing's plant; `bench eval` runs the same loop on its grid.

pub mod chain;
pub mod curve;

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use fe_plant::{BendingPlant, PlantConfig};
use mpc::{MpcProblem, Session};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use chain::{Chain, Placement};
use curve::Curve;
use mpc::select::{AnyController, Band as Limits, ControllerId, Models};
use webbing::{
    fnv1a, run_closed_loop, Batch, Mirrored, Oracle, RunRecord, Webbing, INTERPOLATION_LIMIT_DEG,
};

mod error;
pub mod webbing;

pub use error::PlateError;

/// The curve `bench plate` bends to when none is given.
pub const DEFAULT_CURVE: &str = "mandible";

/// How the webbings are bent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// The planner's order (from eyelet 0 outward), re-targeting the rest after every
    /// webbing, bands from the eyelet tolerance.
    Retarget,
    /// The planner's order, every webbing to its original target within the single-webbing
    /// band.
    Fixed,
    /// The reversed order (from the last webbing inward), re-targeting, bands from the
    /// eyelet tolerance.
    Reversed,
}

impl Strategy {
    /// Every strategy, the planner's first.
    pub fn all() -> Vec<Strategy> {
        vec![Strategy::Retarget, Strategy::Fixed, Strategy::Reversed]
    }

    fn retargets(self) -> bool {
        !matches!(self, Strategy::Fixed)
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Strategy::Retarget => "retarget",
            Strategy::Fixed => "fixed",
            Strategy::Reversed => "reversed",
        })
    }
}

impl FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "retarget" => Ok(Strategy::Retarget),
            "fixed" => Ok(Strategy::Fixed),
            "reversed" => Ok(Strategy::Reversed),
            _ => Err(format!(
                "unknown strategy '{s}' (retarget, fixed, reversed)"
            )),
        }
    }
}

/// Settings of a plate study (`bench plate`'s flags and the `[plate]` section of its file).
#[derive(Debug, Clone, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlateSettings {
    /// The target curve: a CSV with the header `x_mm,y_mm`, or a built-in: arc, mandible,
    /// s-curve (a file of such a name: write ./NAME).
    #[arg(long, default_value = DEFAULT_CURVE)]
    pub curve: String,
    /// The controller of every webbing, as `bench eval` names them.
    #[arg(long, default_value_t = PlateSettings::default().controller)]
    pub controller: ControllerId,
    /// Eyelets [default: as many as the curve holds; 0 in a file].
    #[arg(long)]
    #[serde(with = "zero_is_none")]
    pub eyelets: Option<usize>,
    /// Eyelet centre to centre on the flat plate, in mm.
    #[arg(long = "pitch-mm", default_value_t = PlateSettings::default().pitch_mm)]
    pub pitch_mm: f64,
    /// Eyelet centre to the webbing's hinge, in mm, at most half the pitch [default: half the
    /// pitch; 0 in a file].
    #[arg(long = "hinge-mm")]
    #[serde(with = "zero_is_none")]
    pub hinge_mm: Option<f64>,
    /// Eyelet tolerance of the re-targeting strategies, in mm: each webbing's band is it
    /// over the hinge's lever.
    #[arg(long = "tolerance-mm", default_value_t = PlateSettings::default().tolerance_mm)]
    pub tolerance_mm: f64,
    /// Single-webbing band of the `fixed` strategy, in deg.
    #[arg(long = "tolerance-deg", default_value_t = PlateSettings::default().tolerance_deg)]
    pub tolerance_deg: f64,
    /// Largest target angle of a webbing, in deg (the controllers' model covers loaded
    /// angles up to the training data's).
    #[arg(long = "reach-deg", default_value_t = PlateSettings::default().reach_deg)]
    pub reach_deg: f64,
    /// Most bends per webbing.
    #[arg(long = "max-bends", default_value_t = PlateSettings::default().max_bends)]
    pub max_bends: usize,
    /// Measurement noise sd, in deg.
    #[arg(long = "noise-deg", default_value_t = PlateSettings::default().noise_deg)]
    pub noise_deg: f64,
    /// Measurements of a finished webbing averaged for the re-targeting: the controller's
    /// last and `measurements - 1` more of the unmoved webbing (independent noise draws,
    /// as the noise model has them; a real camera's repeated images share its calibration
    /// error, which averaging does not remove).
    #[arg(long, default_value_t = PlateSettings::default().measurements)]
    pub measurements: usize,
    /// Plates bent per strategy (noise seeds).
    #[arg(long, default_value_t = PlateSettings::default().runs)]
    pub runs: usize,
    /// Seed of the noise streams and the per-webbing scatter.
    #[arg(long, default_value_t = PlateSettings::default().seed)]
    pub seed: u64,
    /// Strategies, comma separated: retarget, fixed, reversed.
    #[arg(long, value_delimiter = ',', default_values_t = PlateSettings::default().strategies)]
    pub strategies: Vec<Strategy>,
    /// The plate's material batch against the nominal plant the model was trained on, as
    /// `bench eval` names them (`random:N`: plate `r` is lot `r mod N` of the grade).
    #[arg(long, default_value_t = PlateSettings::default().batch)]
    pub batch: Batch,
    /// Per-webbing scatter of the yield stress, sd in % of it (0: every webbing alike);
    /// draws are clamped to 3 sd.
    #[arg(long = "scatter-pct", default_value_t = PlateSettings::default().scatter_pct)]
    pub scatter_pct: f64,
    /// The chance controllers' risk (`[plate.chance]` in a file).
    #[command(flatten)]
    pub chance: mpc::Risk,
}

/// An optional count or length written as 0 in a file when it is absent.
mod zero_is_none {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// A value that has a zero (`0`, `0.0`).
    pub trait Zero: Copy + PartialEq + Default {}
    impl Zero for usize {}
    impl Zero for f64 {}

    pub fn serialize<T: Zero + Serialize, S: Serializer>(
        v: &Option<T>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        v.unwrap_or_default().serialize(s)
    }

    pub fn deserialize<'de, T: Zero + Deserialize<'de>, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<T>, D::Error> {
        let v = T::deserialize(d)?;
        Ok((v != T::default()).then_some(v))
    }
}

impl Default for PlateSettings {
    fn default() -> Self {
        Self {
            curve: DEFAULT_CURVE.to_string(),
            eyelets: None,
            pitch_mm: 8.0,
            hinge_mm: None,
            tolerance_mm: 0.1,
            tolerance_deg: mpc::defaults::TOLERANCE_DEG,
            reach_deg: INTERPOLATION_LIMIT_DEG,
            max_bends: mpc::defaults::MAX_BENDS,
            noise_deg: mpc::defaults::NOISE_DEG,
            measurements: 1,
            runs: 10,
            seed: 1,
            controller: ControllerId::Chance {
                model: mpc::ModelKind::Gp,
                learning: mpc::select::Learning::ONLINE,
            },
            strategies: Strategy::all(),
            batch: Batch::NOMINAL,
            scatter_pct: 0.0,
            chance: mpc::Risk::default(),
        }
    }
}

impl PlateSettings {
    /// Checks every field, naming its flag.
    pub fn validate(&self) -> Result<(), PlateError> {
        self.chance.validate().map_err(PlateError::Input)?;
        let bad = |flag: &str, what: String| Err(PlateError::Input(format!("--{flag}: {what}")));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.tolerance_mm) {
            return bad(
                "tolerance-mm",
                format!("{} must be finite and > 0", self.tolerance_mm),
            );
        }
        if !pos(self.tolerance_deg) {
            return bad(
                "tolerance-deg",
                format!("{} must be finite and > 0", self.tolerance_deg),
            );
        }
        if !(pos(self.reach_deg) && self.reach_deg < 90.0) {
            return bad(
                "reach-deg",
                format!("{} must lie in (0, 90)", self.reach_deg),
            );
        }
        if !(1..=50).contains(&self.max_bends) {
            return bad("max-bends", format!("{} must be 1..=50", self.max_bends));
        }
        if !(self.noise_deg.is_finite() && (0.0..=5.0).contains(&self.noise_deg)) {
            return bad(
                "noise-deg",
                format!("{} must lie in [0, 5]", self.noise_deg),
            );
        }
        if !(1..=100).contains(&self.measurements) {
            return bad(
                "measurements",
                format!("{} must be 1..=100", self.measurements),
            );
        }
        if !(1..=10_000).contains(&self.runs) {
            return bad("runs", format!("{} must be 1..=10000", self.runs));
        }
        if self.strategies.is_empty() {
            return bad("strategies", "none given".into());
        }
        if !(self.scatter_pct.is_finite() && (0.0..=20.0).contains(&self.scatter_pct)) {
            return bad(
                "scatter-pct",
                format!("{} must lie in [0, 20]", self.scatter_pct),
            );
        }
        if let Some(n) = self.eyelets {
            if !(2..=200).contains(&n) {
                return bad("eyelets", format!("{n} must be 2..=200"));
            }
        }
        Chain::new(self.pitch_mm, self.hinge())?;
        Ok(())
    }

    fn hinge(&self) -> f64 {
        self.hinge_mm.unwrap_or(0.5 * self.pitch_mm)
    }

    /// The chain these settings describe.
    pub fn chain(&self) -> Result<Chain, PlateError> {
        Chain::new(self.pitch_mm, self.hinge())
    }

    /// The band of a webbing under `strategy` \[rad\].
    pub fn band(&self, strategy: Strategy) -> f64 {
        match strategy {
            Strategy::Fixed => self.tolerance_deg.to_radians(),
            Strategy::Retarget | Strategy::Reversed => {
                self.tolerance_mm / (self.pitch_mm - self.hinge())
            }
        }
    }
}

/// The plan: where the eyelets go and each webbing's target, checked against the reach.
pub fn plan(curve: &Curve, s: &PlateSettings) -> Result<Placement, PlateError> {
    s.validate()?;
    let chain = s.chain()?;
    let placed = chain::place(curve, &chain, s.eyelets)?;
    chain::check_reach(curve, &chain, &placed, s.reach_deg.to_radians())?;
    Ok(placed)
}

/// One bend of the plan, as a robot program follows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BendRow {
    /// Strategy.
    pub strategy: String,
    /// Plate (noise seed) index.
    pub run: usize,
    /// Webbing index (0: between eyelets 0 and 1).
    pub webbing: usize,
    /// Bend number on this webbing (1, 2, ...).
    pub bend: usize,
    /// The webbing's target when it was bent \[deg\].
    pub target_deg: f64,
    /// Input \[deg\], signed in the plate's frame.
    pub u_deg: f64,
    /// The controller's predicted angle after it \[deg\] (empty when it stated none).
    pub predicted_deg: f64,
    /// The measured angle after it \[deg\].
    pub measured_deg: f64,
    /// The true angle after it \[deg\] (the simulator's; a robot does not see it).
    pub true_deg: f64,
}

/// One plate bent under one strategy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlateRun {
    /// Strategy.
    pub strategy: String,
    /// Plate index.
    pub run: usize,
    /// RMS distance of eyelets 1..n to the curve \[mm\].
    pub rms_mm: f64,
    /// Largest distance of an eyelet to the curve \[mm\].
    pub max_mm: f64,
    /// Every eyelet's distance to the curve, eyelet 1 first \[mm\].
    pub deviation_mm: Vec<f64>,
    /// Bends applied.
    pub bends: usize,
    /// Webbings whose true angle ever passed their target by more than their band.
    pub overbent: usize,
    /// True released angle of every webbing \[deg\].
    pub angles_deg: Vec<f64>,
    /// Every webbing's target when it was bent \[deg\].
    pub targets_deg: Vec<f64>,
    /// The eyelet centres \[mm\].
    pub centres_mm: Vec<[f64; 2]>,
    /// A plant failure (the run counts as failed).
    pub plant_failed: Option<String>,
    /// Time the run took \[s\].
    pub time_s: f64,
}

/// A strategy's statistics over its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrategySummary {
    /// Strategy.
    pub strategy: String,
    /// The per-webbing band \[deg\].
    pub band_deg: f64,
    /// Plates.
    pub runs: usize,
    /// Mean over the plates of their RMS eyelet deviation \[mm\].
    pub rms_mm: f64,
    /// Worst RMS of a plate \[mm\].
    pub rms_mm_worst: f64,
    /// Largest eyelet deviation over every plate \[mm\].
    pub max_mm: f64,
    /// Mean bends per plate.
    pub bends_mean: f64,
    /// Bends over every plate.
    pub bends_total: usize,
    /// Overbent webbings over every plate.
    pub overbent: usize,
    /// Plates whose every eyelet is within the eyelet tolerance.
    pub within_tolerance: usize,
    /// Plates a plant failure stopped.
    pub failed: usize,
    /// Time over every plate \[s\].
    pub time_s: f64,
}

/// A plate study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlateReport {
    /// The curve's name.
    pub curve: String,
    /// The curve's points \[mm\].
    pub curve_mm: Vec<[f64; 2]>,
    /// Eyelets.
    pub eyelets: usize,
    /// Pitch \[mm\].
    pub pitch_mm: f64,
    /// Eyelet centre to hinge \[mm\].
    pub hinge_mm: f64,
    /// Controller id.
    pub controller: String,
    /// Material batch.
    pub batch: String,
    /// Eyelet tolerance \[mm\].
    pub tolerance_mm: f64,
    /// Measurement noise sd \[deg\].
    pub noise_deg: f64,
    /// Measurements averaged per finished webbing.
    pub measurements: usize,
    /// Seed.
    pub seed: u64,
    /// Target angle of every webbing as planned \[deg\].
    pub targets_deg: Vec<f64>,
    /// The planned eyelet centres \[mm\].
    pub planned_mm: Vec<[f64; 2]>,
    /// Eyelet 0's heading \[deg\] (the flat plate's direction).
    pub heading_deg: f64,
    /// Per strategy.
    pub strategies: Vec<StrategySummary>,
    /// Every plate.
    pub runs: Vec<PlateRun>,
    /// Every bend.
    pub plan: Vec<BendRow>,
    /// The chance controllers' risk in force.
    #[serde(default)]
    pub chance: mpc::Risk,
    /// Wall time \[s\].
    pub wall_s: f64,
}

impl PlateReport {
    /// `results.json`'s `plate` object (without the per-bend plan, which is the CSV).
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let Some(o) = v.as_object_mut() {
            o.remove("plan");
        }
        v
    }

    /// The bending plan as CSV: `strategy,run,webbing,bend,target_deg,u_deg,predicted_deg,
    /// measured_deg,true_deg`.
    pub fn plan_csv(&self) -> String {
        let mut s = String::from(
            "strategy,run,webbing,bend,target_deg,u_deg,predicted_deg,measured_deg,true_deg\n",
        );
        let num = |v: f64| {
            if v.is_finite() {
                format!("{v:.6}")
            } else {
                String::new()
            }
        };
        for r in &self.plan {
            s += &format!(
                "{},{},{},{},{},{},{},{},{}\n",
                r.strategy,
                r.run,
                r.webbing,
                r.bend,
                num(r.target_deg),
                num(r.u_deg),
                num(r.predicted_deg),
                num(r.measured_deg),
                num(r.true_deg)
            );
        }
        s
    }
}

/// The plants of plate `run`: the batch's webbing (for `random:N`, plate `run mod N` of
/// it), each with its yield scattered.
fn plants(
    lots: &[PlantConfig],
    s: &PlateSettings,
    run: usize,
    n: usize,
) -> Result<Vec<PlantConfig>, PlateError> {
    let base = lots[run % lots.len()];
    (0..n)
        .map(|j| {
            let mut c = base;
            if s.scatter_pct > 0.0 {
                let mut rng =
                    ChaCha8Rng::seed_from_u64(s.seed ^ fnv1a(&format!("scatter|{run}|{j}")));
                let z: f64 = StandardNormal.sample(&mut rng);
                c.material.yield_stress *= 1.0 + s.scatter_pct / 100.0 * z.clamp(-3.0, 3.0);
            }
            c.validate()
                .map_err(|e| PlateError::Input(format!("--scatter-pct: webbing {j}: {e}")))?;
            Ok(c)
        })
        .collect()
}

/// Bends one plate under one strategy; `webbing(j)` makes webbing `j`'s plant.
fn bend_plate<W: Webbing>(
    curve: &Curve,
    placed: &Placement,
    webbing: &dyn Fn(usize) -> Result<W, PlateError>,
    models: &Models,
    s: &PlateSettings,
    strategy: Strategy,
    run: usize,
) -> Result<(PlateRun, Vec<BendRow>), PlateError> {
    let t0 = Instant::now();
    let chain = s.chain()?;
    let n = placed.bends.len();
    let band = s.band(strategy);
    let reach = s.reach_deg.to_radians();
    let u_max = MpcProblem::paper().u_max;
    let order: Vec<usize> = match strategy {
        Strategy::Reversed => (0..n).rev().collect(),
        Strategy::Retarget | Strategy::Fixed => (0..n).collect(),
    };
    let mut targets = placed.bends.clone();
    let mut reached_measured = placed.bends.clone();
    let mut done = vec![false; n];
    let mut true_angles = vec![0.0; n];
    let mut bent_targets = vec![0.0; n];
    let mut rows = Vec::new();
    let mut overbent = 0;
    let mut bends = 0;
    let mut plant_failed = None;
    let mut session: Option<Session<AnyController>> = None;
    for &j in &order {
        let target = targets[j];
        bent_targets[j] = target.to_degrees();
        let lim = Limits {
            target,
            tolerance: band,
            u_max,
            max_bends: s.max_bends,
        };
        let plant = webbing(j)?;
        let seed = s.seed ^ fnv1a(&format!("plate|{run}|{j}"));
        let rec: RunRecord = if s.controller == ControllerId::Oracle {
            // The oracle searches its own copy of the webbing, seen in the rule's frame.
            let sign = if target < 0.0 { -1.0 } else { 1.0 };
            let oracle = Oracle::new(Mirrored {
                plant: plant.clone(),
                sign,
            });
            let mut o = Session::signed(oracle, lim)?;
            run_closed_loop(&mut o, plant, 0.0, seed, None)?
        } else {
            let mut p = match session.take() {
                Some(p) => p.next_webbing(s.chance.spec(s.controller)?, models, lim, 0.0)?,
                None => Session::open(s.chance.spec(s.controller)?, models, lim, 0.0)?,
            };
            let rec = run_closed_loop(&mut p, plant, s.noise_deg.to_radians(), seed, None)?;
            session = Some(p);
            rec
        };
        for (k, &u) in rec.inputs_deg.iter().enumerate() {
            rows.push(BendRow {
                strategy: strategy.to_string(),
                run,
                webbing: j,
                bend: k + 1,
                target_deg: target.to_degrees(),
                u_deg: u,
                predicted_deg: rec.predicted_deg[k],
                measured_deg: rec.measured_deg[k + 1],
                true_deg: rec.states_deg[k + 1],
            });
        }
        bends += rec.bends();
        overbent += usize::from(rec.overbent);
        let last = |v: &[f64]| v.last().copied().unwrap_or(0.0);
        true_angles[j] = last(&rec.states_deg).to_radians();
        reached_measured[j] = last(&rec.measured_deg).to_radians();
        if s.measurements > 1 && s.noise_deg > 0.0 {
            let mut rng =
                ChaCha8Rng::seed_from_u64(s.seed ^ fnv1a(&format!("remeasure|{run}|{j}")));
            let sd = s.noise_deg.to_radians();
            let extra: f64 = (1..s.measurements)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    true_angles[j] + sd * z
                })
                .sum();
            reached_measured[j] = (reached_measured[j] + extra) / s.measurements as f64;
        }
        done[j] = true;
        if let Some(e) = rec.plant_failed {
            plant_failed = Some(format!("webbing {j}: {e}"));
            break;
        }
        if strategy.retargets() {
            let free: Vec<usize> = (0..n).filter(|&i| !done[i]).collect();
            if !free.is_empty() {
                let mut guess = reached_measured.clone();
                for &i in &free {
                    guess[i] = targets[i];
                }
                let r = chain::retarget(curve, &chain, placed, &guess, &free);
                for &i in &free {
                    targets[i] = r.bends[i].clamp(-reach, reach);
                }
            }
        }
    }
    let (centres, _) = chain.planar(placed.origin, placed.heading, &true_angles);
    let deviation_mm = chain::deviations(curve, &chain, placed, &true_angles);
    let m = deviation_mm.len().max(1) as f64;
    let rms_mm = (deviation_mm.iter().map(|d| d * d).sum::<f64>() / m).sqrt();
    let max_mm = deviation_mm.iter().fold(0.0f64, |a, &d| a.max(d));
    Ok((
        PlateRun {
            strategy: strategy.to_string(),
            run,
            rms_mm,
            max_mm,
            deviation_mm,
            bends,
            overbent,
            angles_deg: true_angles.iter().map(|a| a.to_degrees()).collect(),
            targets_deg: bent_targets,
            centres_mm: centres,
            plant_failed,
            time_s: t0.elapsed().as_secs_f64(),
        },
        rows,
    ))
}

/// Runs a plate study: every strategy on `runs` plates (in parallel, the same results for
/// any thread count); `tick` is called once per finished plate.
pub fn run(
    curve: &Curve,
    nominal: &PlantConfig,
    models: &Models,
    s: &PlateSettings,
    tick: &(dyn Fn() + Sync),
) -> Result<PlateReport, PlateError> {
    let t0 = Instant::now();
    let placed = plan(curve, s)?;
    if s.controller.needs_gp() && models.gp.is_none() {
        return Err(PlateError::Input(format!(
            "--controller {}: needs a GP model and none was trained",
            s.controller
        )));
    }
    let n = placed.bends.len();
    // The chance controllers' batch spread in force: the user's, else the grade's.
    let resolved = PlateSettings {
        chance: s.chance.resolve(nominal.springback_spread()),
        ..s.clone()
    };
    let s = &resolved;
    let lots = s.batch.plants(nominal, s.seed)?;
    let configs: Vec<Vec<PlantConfig>> = (0..s.runs)
        .map(|r| plants(&lots, s, r, n))
        .collect::<Result<_, _>>()?;
    let jobs: Vec<(Strategy, usize)> = s
        .strategies
        .iter()
        .flat_map(|&st| (0..s.runs).map(move |r| (st, r)))
        .collect();
    let results: Vec<Result<(PlateRun, Vec<BendRow>), PlateError>> = jobs
        .par_iter()
        .map(|&(st, r)| {
            let make = |j: usize| Ok(BendingPlant::new(configs[r][j])?);
            let out = bend_plate(curve, &placed, &make, models, s, st, r);
            tick();
            out
        })
        .collect();
    let mut runs = Vec::new();
    let mut rows = Vec::new();
    for r in results {
        let (pr, br) = r?;
        runs.push(pr);
        rows.extend(br);
    }
    let strategies = s
        .strategies
        .iter()
        .map(|&st| {
            let mine: Vec<&PlateRun> = runs
                .iter()
                .filter(|r| r.strategy == st.to_string())
                .collect();
            let k = mine.len().max(1) as f64;
            StrategySummary {
                strategy: st.to_string(),
                band_deg: s.band(st).to_degrees(),
                runs: mine.len(),
                rms_mm: mine.iter().map(|r| r.rms_mm).sum::<f64>() / k,
                rms_mm_worst: mine.iter().fold(0.0f64, |a, r| a.max(r.rms_mm)),
                max_mm: mine.iter().fold(0.0f64, |a, r| a.max(r.max_mm)),
                bends_mean: mine.iter().map(|r| r.bends as f64).sum::<f64>() / k,
                bends_total: mine.iter().map(|r| r.bends).sum(),
                overbent: mine.iter().map(|r| r.overbent).sum(),
                within_tolerance: mine
                    .iter()
                    .filter(|r| r.plant_failed.is_none() && r.max_mm <= s.tolerance_mm)
                    .count(),
                failed: mine.iter().filter(|r| r.plant_failed.is_some()).count(),
                time_s: mine.iter().map(|r| r.time_s).sum(),
            }
        })
        .collect();
    let chain = s.chain()?;
    Ok(PlateReport {
        curve: curve.name().to_string(),
        curve_mm: curve.points().to_vec(),
        eyelets: n + 1,
        pitch_mm: chain.pitch,
        hinge_mm: chain.hinge,
        controller: s.controller.to_string(),
        batch: s.batch.to_string(),
        tolerance_mm: s.tolerance_mm,
        noise_deg: s.noise_deg,
        measurements: s.measurements,
        seed: s.seed,
        targets_deg: placed.bends.iter().map(|b| b.to_degrees()).collect(),
        planned_mm: placed.centres.clone(),
        heading_deg: placed.heading.to_degrees(),
        strategies,
        runs,
        plan: rows,
        chance: s.chance,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A webbing that obeys Gardiner's law exactly, with the memory of an elastic-perfectly
    /// plastic strip under pure moment: the released angle depends only on the largest
    /// loaded angle `a` so far, `x = g(a)` ([`mpc::model::gardiner`]), and a re-bend that
    /// stays inside it is elastic.
    #[derive(Clone)]
    struct Exact {
        c: f64,
        x: f64,
        loaded_max: f64,
        /// Added to every plastic bend's released angle (0: the law exactly).
        extra: f64,
    }

    impl Exact {
        fn new(c: f64, extra: f64) -> Self {
            Self {
                c,
                x: 0.0,
                loaded_max: 0.0,
                extra,
            }
        }
    }

    impl Webbing for Exact {
        fn angle(&self) -> f64 {
            self.x
        }
        fn bend(&mut self, u: f64) -> Result<f64, fe_plant::FeError> {
            let a = self.x + u;
            if a.abs() > self.loaded_max {
                self.loaded_max = a.abs();
                self.x = mpc::model::gardiner(a, self.c) + a.signum() * self.extra;
            }
            Ok(self.x)
        }
        fn plastic_work(&self) -> f64 {
            0.0
        }
    }

    /// The eq.-7 MPC with Q/R = 1e12: with an exact model it aims at the target to within
    /// `u R / (Q + Qf)`, about 1e-13 rad here, and its solver's input tolerance, 1e-9 rad.
    const AIM_EXACT: &str = "gardiner-zero-qr1e12";

    /// What [`AIM_EXACT`] leaves: 1e-9 rad per webbing (the solver's input tolerance,
    /// `g' <= 1`) \[deg\], and over a chain of at most 100 mm \[mm\].
    const ANGLE_TOL_DEG: f64 = 1e-9 * 180.0 / std::f64::consts::PI;
    const EYELET_TOL_MM: f64 = 100.0 * 1e-9;

    fn settings(controller: &str) -> PlateSettings {
        PlateSettings {
            controller: controller.parse().unwrap(),
            noise_deg: 0.0,
            runs: 1,
            ..PlateSettings::default()
        }
    }

    #[test]
    fn a_random_batchs_plates_are_its_lots_in_turn() {
        let s = PlateSettings {
            batch: "random:2".parse().unwrap(),
            scatter_pct: 0.0,
            ..settings("gp-chance-online")
        };
        let nominal = PlantConfig::default();
        let lots = s.batch.plants(&nominal, s.seed).unwrap();
        assert_eq!(lots.len(), 2);
        let plate = |r: usize| plants(&lots, &s, r, 3).unwrap();
        assert_eq!(
            plate(0),
            vec![lots[0]; 3],
            "every webbing of plate 0 is lot 0"
        );
        assert_eq!(plate(1), vec![lots[1]; 3]);
        assert_eq!(plate(2), plate(0), "plate 2 is lot 0 again");
        assert_ne!(lots[0], lots[1]);
    }

    #[test]
    fn a_plate_that_obeys_the_model_lands_on_the_curve() {
        let c = 0.024;
        let curve = Curve::builtin("s-curve").unwrap();
        let models = Models {
            gardiner: mpc::Gardiner::new(c).unwrap(),
            gp: None,
            gp_history: None,
        };
        let s = settings(AIM_EXACT);
        let placed = plan(&curve, &s).unwrap();
        let make = |_: usize| Ok(Exact::new(c, 0.0));
        for st in Strategy::all() {
            let (r, rows) = bend_plate(&curve, &placed, &make, &models, &s, st, 0).unwrap();
            assert_eq!(r.overbent, 0);
            // The controller aims at the target with an exact model: every webbing lands on
            // it to the solver's tolerance, and so does every eyelet, whichever order.
            for (a, t) in r.angles_deg.iter().zip(&r.targets_deg) {
                assert!((a - t).abs() < ANGLE_TOL_DEG, "{st}: {a} vs {t}");
            }
            assert!(r.max_mm < EYELET_TOL_MM, "{st}: {:?}", r.deviation_mm);
            // One bend per webbing that needs one; the inflections' small angles need none.
            let needs = r
                .targets_deg
                .iter()
                .filter(|t| t.abs() > s.band(st).to_degrees())
                .count();
            assert_eq!(r.bends, needs, "{st}");
            assert_eq!(rows.len(), r.bends);
            // Left and right turns both occur, each bent in its own direction.
            assert!(rows.iter().any(|b| b.u_deg < 0.0) && rows.iter().any(|b| b.u_deg > 0.0));
            for b in &rows {
                assert!(b.u_deg.signum() == b.target_deg.signum(), "{b:?}");
            }
        }
    }

    #[test]
    fn retargeting_absorbs_a_webbing_that_missed() {
        // The same exact plate, but webbing 2 comes out 1 deg past what the model says
        // (within the band of the re-targeting strategies, outside fixed's).
        let c = 0.024;
        let curve = Curve::builtin("arc").unwrap();
        let models = Models {
            gardiner: mpc::Gardiner::new(c).unwrap(),
            gp: None,
            gp_history: None,
        };
        let s = PlateSettings {
            eyelets: Some(8),
            ..settings(AIM_EXACT)
        };
        let placed = plan(&curve, &s).unwrap();
        let make = |j: usize| Ok(Exact::new(c, if j == 2 { 1f64.to_radians() } else { 0.0 }));
        let (re, _) =
            bend_plate(&curve, &placed, &make, &models, &s, Strategy::Retarget, 0).unwrap();
        let (fx, _) = bend_plate(&curve, &placed, &make, &models, &s, Strategy::Fixed, 0).unwrap();
        // Re-targeting: only eyelet 3, which webbing 2 places, is off (by about lever x
        // error = 4 mm x 1 deg minus the curve's slope); every later eyelet is back on the
        // curve. Fixed targets: every eyelet after webbing 2 swings off.
        let lever = 4.0 * 1f64.to_radians();
        assert!(
            re.deviation_mm[2] > 0.5 * lever && re.deviation_mm[2] < lever,
            "{:?}",
            re.deviation_mm
        );
        for (i, d) in re.deviation_mm.iter().enumerate() {
            if i != 2 {
                assert!(*d < EYELET_TOL_MM, "eyelet {}: {d}", i + 1);
            }
        }
        for d in &fx.deviation_mm[3..] {
            assert!(*d > lever, "{:?}", fx.deviation_mm);
        }
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let plant = PlantConfig::default();
        let models = Models {
            gardiner: mpc::Gardiner::new(plant.gardiner_c()).unwrap(),
            gp: None,
            gp_history: None,
        };
        let s = PlateSettings {
            eyelets: Some(4),
            runs: 2,
            scatter_pct: 5.0,
            controller: "gardiner-chance".parse().unwrap(),
            ..PlateSettings::default()
        };
        let curve = Curve::builtin("s-curve").unwrap();
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut r = pool
                .install(|| run(&curve, &plant, &models, &s, &|| {}))
                .unwrap();
            r.wall_s = 0.0;
            for x in &mut r.runs {
                x.time_s = 0.0;
            }
            for x in &mut r.strategies {
                x.time_s = 0.0;
            }
            r
        };
        let one = on(1);
        assert_eq!(one, on(2));
        // The scatter gives each webbing of a plate its own yield, the same for every
        // strategy: the paired plates bend the same webbings.
        assert_eq!(one.runs.len(), 3 * 2);
        assert!(one
            .plan
            .iter()
            .all(|b| b.u_deg.is_finite() && b.true_deg.is_finite()));
    }

    #[test]
    fn bad_settings_name_their_flag() {
        let refused = |s: PlateSettings, flag: &str| {
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(flag), "{e}");
        };
        let d = PlateSettings::default;
        refused(
            PlateSettings {
                tolerance_mm: 0.0,
                ..d()
            },
            "--tolerance-mm",
        );
        refused(
            PlateSettings {
                tolerance_deg: f64::NAN,
                ..d()
            },
            "--tolerance-deg",
        );
        refused(
            PlateSettings {
                hinge_mm: Some(9.0),
                ..d()
            },
            "--hinge-mm",
        );
        refused(
            PlateSettings {
                pitch_mm: -1.0,
                ..d()
            },
            "--pitch-mm",
        );
        refused(
            PlateSettings {
                strategies: vec![],
                ..d()
            },
            "--strategies",
        );
        refused(
            PlateSettings {
                measurements: 0,
                ..d()
            },
            "--measurements",
        );
        refused(
            PlateSettings {
                eyelets: Some(1),
                ..d()
            },
            "--eyelets",
        );
        refused(
            PlateSettings {
                noise_deg: -0.1,
                ..d()
            },
            "--noise-deg",
        );
        refused(
            PlateSettings {
                scatter_pct: 50.0,
                ..d()
            },
            "--scatter-pct",
        );
        assert!(d().validate().is_ok());
        let curve = Curve::builtin("arc").unwrap();
        let s = PlateSettings {
            reach_deg: 10.0,
            ..PlateSettings::default()
        };
        let e = plan(&curve, &s).unwrap_err().to_string();
        assert!(
            e.contains("arc:") && e.contains("webbing 0 must turn 15.1"),
            "{e}"
        );
        assert_eq!("reversed".parse::<Strategy>(), Ok(Strategy::Reversed));
        assert!("forward".parse::<Strategy>().is_err());
    }
}
