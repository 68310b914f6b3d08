//! Controllers by id: the stable names (`gardiner`, `gp`, `gph`, `gp-chance`,
//! `gp-chance-online`, `gph-chance`, `gph-chance-online`, `gardiner-chance`, `secant`,
//! `oracle`, `MODEL-TAIL-qrN[-mM]`) that the evaluation, the plate planner and the cell service
//! share, and the decision rule each names, built for one webbing's band.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::chance::{ChanceController, ChanceSettings};
use crate::controller::Controller;
use crate::model::{Gardiner, GpEnhanced, WithHistory};
use crate::online::OnlineChance;
use crate::problem::{MpcProblem, Tail};
use crate::secant::Secant;
use crate::session::Policy;
use crate::solver::{SolveStatus, SolverSettings};
use crate::MpcError;

/// The model an MPC controller predicts with (`gardiner`, `gp`, `gph` in flags and files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// Gardiner's closed form with the dataset's `c`.
    Gardiner,
    /// Gardiner + the GP trained on the dataset.
    Gp,
    /// Gardiner + the history-aware GP trained on the dataset (inputs `[x, u, h]`, `h` the
    /// webbing's largest loaded angle so far; [`GpEnhanced::train_history`]).
    #[serde(rename = "gph")]
    GpHistory,
}

impl ModelKind {
    /// The id used in flags, files and controller ids.
    pub fn id(self) -> &'static str {
        match self {
            ModelKind::Gardiner => "gardiner",
            ModelKind::Gp => "gp",
            ModelKind::GpHistory => "gph",
        }
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

impl FromStr for ModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "gardiner" => Ok(ModelKind::Gardiner),
            "gp" => Ok(ModelKind::Gp),
            "gph" => Ok(ModelKind::GpHistory),
            other => Err(format!("unknown model '{other}' (gardiner|gp|gph)")),
        }
    }
}

/// A controller, by its stable id (`gp-chance-online`, `gardiner-zero-qr1000`, ...): what the
/// evaluation, the plate planner and the cell service name it by; in files, the id's string.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum ControllerId {
    /// The paper's eq.-7 MPC: `gardiner-zero-qr10`, `gp-hold-qr1000`, ...; a suffix `-m2` or
    /// `-m3` plans that many bends (control horizon M, prediction horizon max(2, M)).
    Mpc {
        /// The model.
        model: ModelKind,
        /// The control-horizon convention.
        tail: Tail,
        /// `Q = Qf`, with `R = 1`.
        q_over_r: f64,
        /// Control horizon M (1: the paper's).
        m: usize,
    },
    /// `gardiner`, `gp`: the eq.-7 MPC with the paper's Table 3 as it stands (zero tail,
    /// Q/R = 10, M = 1), the same as `gardiner-zero-qr10` and `gp-zero-qr10`.
    Paper {
        /// The model.
        model: ModelKind,
    },
    /// The chance-constrained, bend-count controller ([`ChanceController`], default
    /// settings): `gp-chance`, `gph-chance`, `gardiner-chance`.
    Chance {
        /// The model.
        model: ModelKind,
        /// What it learns while it bends ([`Learning`]).
        learning: Learning,
    },
    /// The fewest bends that reach the band, by search on a clone of the true plant, without
    /// noise: a lower bound no controller can beat.
    Oracle,
    /// Aims `tolerance / 2` short of the target plus the springback it last measured (none
    /// before the first bend), corrects after every bend. Needs no model.
    Secant,
}

/// What a chance controller learns while it bends, from webbing to webbing of one batch (a
/// cell of the evaluation: its runs), starting again from the nominal model for every new
/// batch. `Online` and `Batch` exclude each other: both would take the same residuals as
/// evidence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Learning {
    /// Nothing (`gp-chance`).
    Fixed,
    /// `gp-chance-online`: the GP learns every measured bend (its measured start, input and
    /// measured result) by a rank-one extension of its factor, hyperparameters fixed; it
    /// forgets the oldest past [`ONLINE_MEMORY`] bends. What it learns is local: the residual
    /// near the bends it saw. Beside it the controller calibrates its predictive spread from
    /// the innovations of every bend ([`crate::Calibration`]): where its predictions missed by
    /// more than their stated spread, it widens the spread of every later one. `gp-chance-online-refitN`: its hyperparameters are also refitted
    /// by maximum likelihood on everything it holds after every `N` measured bends
    /// ([`crate::GpEnhanced::refit_hyperparameters`]).
    Online {
        /// Bends between refits of the hyperparameters (`None`: never).
        refit_every: Option<usize>,
    },
    /// `gp-chance-batch`, `gardiner-chance-batch`: the batch's springback scale, one number
    /// with its uncertainty ([`crate::BatchScale`]), from every measured bend; the model stays
    /// the nominal one. What it learns is global: a scale seen at one angle applies at all.
    Batch,
}

impl Learning {
    /// `gp-chance-online`'s learning, without refits.
    pub const ONLINE: Learning = Learning::Online { refit_every: None };

    /// The id's suffix: `""`, `"-online"`, `"-online-refitN"`, `"-batch"`.
    pub fn suffix(self) -> String {
        match self {
            Learning::Fixed => String::new(),
            Learning::Online { refit_every: None } => "-online".into(),
            Learning::Online {
                refit_every: Some(n),
            } => format!("-online-refit{n}"),
            Learning::Batch => "-batch".into(),
        }
    }

    /// The learning of an id's suffix after `-chance` ([`Learning::suffix`]).
    fn parse(rest: &str) -> Option<Learning> {
        match rest {
            "" => Some(Learning::Fixed),
            "-online" => Some(Learning::ONLINE),
            "-batch" => Some(Learning::Batch),
            r => r
                .strip_prefix("-online-refit")
                .and_then(|n| n.parse::<usize>().ok())
                .filter(|&n| n > 0)
                .map(|n| Learning::Online {
                    refit_every: Some(n),
                }),
        }
    }
}

impl ControllerId {
    /// Every eq.-7 configuration of the paper's study (two models, two tails, Q/R 10 and
    /// 1000), the chance controllers (`gp-chance`, `gp-chance-online`, `gardiner-chance`,
    /// `gph-chance`, `gph-chance-online`), then `oracle` and `secant`.
    pub fn all() -> Vec<ControllerId> {
        let mut v = Vec::new();
        for model in [ModelKind::Gardiner, ModelKind::Gp] {
            for tail in [Tail::Zero, Tail::Hold] {
                for q_over_r in [10.0, 1000.0] {
                    v.push(ControllerId::Mpc {
                        model,
                        tail,
                        q_over_r,
                        m: 1,
                    });
                }
            }
        }
        for (model, learning) in [
            (ModelKind::Gp, Learning::Fixed),
            (ModelKind::Gp, Learning::ONLINE),
            (ModelKind::Gardiner, Learning::Fixed),
            (ModelKind::GpHistory, Learning::Fixed),
            (ModelKind::GpHistory, Learning::ONLINE),
            (ModelKind::Gp, Learning::Batch),
            (ModelKind::Gardiner, Learning::Batch),
        ] {
            v.push(ControllerId::Chance { model, learning });
        }
        v.push(ControllerId::Oracle);
        v.push(ControllerId::Secant);
        v
    }

    /// The model it predicts with (none for the oracle and the secant rule).
    pub fn model(&self) -> Option<ModelKind> {
        match self {
            ControllerId::Mpc { model, .. }
            | ControllerId::Paper { model }
            | ControllerId::Chance { model, .. } => Some(*model),
            ControllerId::Oracle | ControllerId::Secant => None,
        }
    }

    /// Whether it uses the GP trained on the dataset (`gp`, `gp-chance`, ...).
    pub fn needs_gp(&self) -> bool {
        self.model() == Some(ModelKind::Gp)
    }

    /// Whether it uses the history-aware GP (`gph`, `gph-chance`, ...).
    pub fn needs_history_gp(&self) -> bool {
        self.model() == Some(ModelKind::GpHistory)
    }

    /// Whether it learns from run to run (its runs in a cell are sequential).
    pub fn learns(&self) -> bool {
        matches!(
            self,
            ControllerId::Chance {
                learning: Learning::Online { .. } | Learning::Batch,
                ..
            }
        )
    }

    /// Deterministic controllers that see no noise (the oracle) run once per condition.
    pub fn sees_noise(&self) -> bool {
        !matches!(self, ControllerId::Oracle)
    }
}

impl fmt::Display for ControllerId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ControllerId::Chance { model, learning } => {
                write!(f, "{}-chance{}", model.id(), learning.suffix())
            }
            ControllerId::Mpc {
                model,
                tail,
                q_over_r,
                m,
            } => {
                write!(f, "{}-{tail}-qr{q_over_r}", model.id())?;
                if *m > 1 {
                    write!(f, "-m{m}")?;
                }
                Ok(())
            }
            ControllerId::Paper { model } => write!(f, "{}", model.id()),
            ControllerId::Oracle => write!(f, "oracle"),
            ControllerId::Secant => write!(f, "secant"),
        }
    }
}

impl FromStr for ControllerId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "oracle" => return Ok(ControllerId::Oracle),
            "secant" => return Ok(ControllerId::Secant),
            "gardiner" => {
                return Ok(ControllerId::Paper {
                    model: ModelKind::Gardiner,
                })
            }
            "gp" | "gph" => return Ok(ControllerId::Paper { model: s.parse()? }),
            _ => {}
        }
        let bad = || {
            format!(
                "unknown controller '{s}' (gardiner, gp, gph, oracle, secant, MODEL-chance[-online[-refitN]|-batch] with MODEL gp|gph (gardiner: -chance, -chance-batch), e.g. gp-chance-online, or MODEL-TAIL-qrN[-mM] with MODEL gardiner|gp|gph, TAIL zero|hold, e.g. gp-zero-qr1000)"
            )
        };
        if let Some((model, rest)) = s.split_once("-chance") {
            let model: ModelKind = model.parse().map_err(|_| bad())?;
            let learning = Learning::parse(rest).ok_or_else(bad)?;
            if model == ModelKind::Gardiner && matches!(learning, Learning::Online { .. }) {
                return Err(bad());
            }
            return Ok(ControllerId::Chance { model, learning });
        }
        let mut it = s.splitn(3, '-');
        let (m, t, q) = match (it.next(), it.next(), it.next()) {
            (Some(m), Some(t), Some(q)) => (m, t, q),
            _ => return Err(bad()),
        };
        let model: ModelKind = m.parse().map_err(|_| bad())?;
        let tail: Tail = t.parse().map_err(|_| bad())?;
        let (q, m) = match q.split_once("-m") {
            Some((q, m)) => (q, m.parse::<usize>().map_err(|_| bad())?),
            None => (q, 1),
        };
        if !(1..=crate::problem::MAX_CONTROL_HORIZON).contains(&m) {
            return Err(format!(
                "controller '{s}': the control horizon must be 1..={}",
                crate::problem::MAX_CONTROL_HORIZON
            ));
        }
        let q_over_r: f64 = q
            .strip_prefix("qr")
            .and_then(|v| v.parse().ok())
            .ok_or_else(bad)?;
        if !(q_over_r.is_finite() && q_over_r > 0.0) {
            return Err(format!("controller '{s}': Q/R must be finite and > 0"));
        }
        Ok(ControllerId::Mpc {
            model,
            tail,
            q_over_r,
            m,
        })
    }
}

impl TryFrom<String> for ControllerId {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<ControllerId> for String {
    fn from(id: ControllerId) -> String {
        id.to_string()
    }
}

/// A controller as a value: its id, the settings of the chance rules and the eq.-7 problem's
/// settings (each rule refuses the other's non-default settings), in files
/// `{id = "gp-chance", chance = {epsilon = 0.05}}` or
/// `{id = "gp-zero-qr1000", problem = {horizon = 4}}` (missing fields at their defaults) or
/// just the id's string. Every caller that builds a controller ([`AnyController::new`],
/// [`crate::Session::open`]) takes one; an id is a spec with the default settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControllerSpec {
    /// The rule.
    pub id: ControllerId,
    /// The chance controllers' settings ([`ChanceSettings`]).
    pub chance: ChanceSettings,
    /// The eq.-7 controllers' problem settings ([`ProblemSettings`]).
    pub problem: ProblemSettings,
}

/// What an eq.-7 controller's problem takes beyond its id (which names the model, the tail,
/// `Q/R` and the control horizon `M`): the prediction horizon and the solver.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProblemSettings {
    /// Prediction horizon `P` (`M <= P <= 10`; `None`: `max(2, M)`, as [`mpc_problem`]).
    pub horizon: Option<usize>,
    /// The global solver's scan and refinement.
    pub solver: SolverSettings,
}

/// A spec's table in a file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecTable {
    id: ControllerId,
    #[serde(default)]
    chance: ChanceSettings,
    #[serde(default)]
    problem: ProblemSettings,
}

impl<'de> Deserialize<'de> for ControllerSpec {
    /// The id's string, or a table `{id, chance, problem}` (serde's messages name the bad
    /// field).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = ControllerSpec;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a controller id, or a table {id, chance, problem}")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ControllerSpec, E> {
                v.parse::<ControllerId>().map(Into::into).map_err(E::custom)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<ControllerSpec, A::Error> {
                let t = SpecTable::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
                Ok(ControllerSpec {
                    id: t.id,
                    chance: t.chance,
                    problem: t.problem,
                })
            }
        }
        d.deserialize_any(Visitor)
    }
}

impl From<ControllerId> for ControllerSpec {
    fn from(id: ControllerId) -> Self {
        Self {
            id,
            chance: ChanceSettings::default(),
            problem: ProblemSettings::default(),
        }
    }
}

impl ControllerSpec {
    /// Checks the settings (the id is valid by construction): the chance settings, and that
    /// each part is left at its defaults by the rules that do not use it.
    pub fn validate(&self) -> Result<(), MpcError> {
        self.chance.validate()?;
        let eq7 = matches!(
            self.id,
            ControllerId::Mpc { .. } | ControllerId::Paper { .. }
        );
        let chance = matches!(self.id, ControllerId::Chance { .. });
        let unused = |part: &'static str, what: &str| {
            Err(MpcError::Invalid {
                field: part,
                reason: format!("'{}' {what}; leave it out", self.id),
            })
        };
        if !eq7 && self.problem != ProblemSettings::default() {
            return unused("problem", "is not an eq.-7 MPC and has no problem settings");
        }
        if !chance && self.chance != ChanceSettings::default() {
            return unused(
                "chance",
                "is not a chance controller and has no chance settings",
            );
        }
        let s = &self.problem.solver;
        if !(2..=1000).contains(&s.grid) {
            return unused(
                "problem.solver.grid",
                &format!("needs 2..=1000, not {}", s.grid),
            );
        }
        if !(s.tol_u.is_finite() && s.tol_u > 0.0 && s.tol_u < 1e-2) {
            return unused(
                "problem.solver.tol_u",
                &format!("needs a value in (0, 0.01) rad, not {}", s.tol_u),
            );
        }
        if !(1..=10_000).contains(&s.max_iter) {
            return unused(
                "problem.solver.max_iter",
                &format!("needs 1..=10000, not {}", s.max_iter),
            );
        }
        if let (Some(p), ControllerId::Mpc { m, .. }) = (self.problem.horizon, self.id) {
            if !(m..=10).contains(&p) {
                return unused(
                    "problem.horizon",
                    &format!(
                        "has control horizon {m}: the prediction horizon needs {m}..=10, not {p}"
                    ),
                );
            }
        }
        Ok(())
    }
}

/// The models a controller is built from: Gardiner with the training data's `c`, and the
/// GP-enhanced models when they were trained, shared (a clone shares the same models; a
/// controller holds its own reference, so it lives as long as anyone needs it).
#[derive(Debug, Clone)]
pub struct Models {
    /// Gardiner with the training data's `c`.
    pub gardiner: Gardiner,
    /// The GP-enhanced model, when a controller needs it.
    pub gp: Option<Arc<GpEnhanced>>,
    /// The history-aware GP-enhanced model (`gph` ids), when a controller needs it.
    pub gp_history: Option<Arc<GpEnhanced>>,
}

impl Models {
    /// Gardiner with constant `gardiner` alone.
    pub fn gardiner(gardiner: Gardiner) -> Self {
        Self {
            gardiner,
            gp: None,
            gp_history: None,
        }
    }

    /// The models of a service or study that has trained `gp`: a history-aware model serves
    /// the `gph` ids, another the `gp` ids; Gardiner's `c` is the model's.
    pub fn of(gp: GpEnhanced) -> Self {
        let gardiner = gp.gardiner;
        let history = gp.history;
        let gp = Arc::new(gp);
        Self {
            gardiner,
            gp: (!history).then(|| Arc::clone(&gp)),
            gp_history: history.then_some(gp),
        }
    }

    /// The GP model of `kind` (`None` for Gardiner), or an error naming the missing one.
    fn gp_of(&self, kind: ModelKind, id: ControllerId) -> Result<&Arc<GpEnhanced>, MpcError> {
        let (m, what) = match kind {
            ModelKind::GpHistory => (&self.gp_history, "a history-aware GP model"),
            _ => (&self.gp, "a GP model"),
        };
        m.as_ref().ok_or_else(|| MpcError::Invalid {
            field: "controller",
            reason: format!("'{id}' needs {what} and none was trained"),
        })
    }
}

pub use crate::online::ONLINE_MEMORY;

/// One webbing's band and bounds \[rad\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Target angle.
    pub target: f64,
    /// Half-width of the band around it.
    pub tolerance: f64,
    /// Largest input.
    pub u_max: f64,
    /// Most bends.
    pub max_bends: usize,
}

/// The chance controller's problem (and the eq.-7 one at M = 1): [`mpc_problem`].
pub fn problem(target: f64, q: f64, tail: Tail) -> MpcProblem {
    mpc_problem(target, q, tail, 1)
}

/// The eq.-7 problem of a webbing: the paper's Table 3 with this target (also the state bound),
/// `Q = Qf = q`, `R = 1`, control horizon `m` and prediction horizon `max(2, m)`.
pub fn mpc_problem(target: f64, q: f64, tail: Tail, m: usize) -> MpcProblem {
    MpcProblem {
        horizon: m.max(2),
        control_horizon: m,
        q,
        qf: q,
        r: 1.0,
        x_ref: target,
        x_max: target,
        tail,
        ..MpcProblem::paper()
    }
}

/// The decision rule of a controller id, built for one webbing's band ([`AnyController::new`]):
/// each variant is its rule's own type, which implements [`Policy`] (called once per bend
/// with the measured angle, [`Policy::choose`], and told what the bend did,
/// [`Policy::observe`]). The GP rules carry the webbing's plastic history (its largest loaded
/// angle, from the measured angles and the inputs; [`WithHistory`]), which the history-aware
/// model (`gph` ids) predicts with; a pre-bent webbing states it with
/// [`Policy::start_history`].
#[derive(Debug, Clone)]
pub enum AnyController {
    /// An eq.-7 MPC on Gardiner's model.
    Gardiner(Controller<Gardiner>),
    /// An eq.-7 MPC on a GP-enhanced model.
    Gp(Controller<WithHistory<Arc<GpEnhanced>>>),
    /// The chance-constrained controller on Gardiner's model.
    ChanceGardiner(ChanceController<Gardiner>),
    /// The chance-constrained controller on a GP-enhanced model.
    ChanceGp(ChanceController<WithHistory<Arc<GpEnhanced>>>),
    /// `gp-chance-online`, `gph-chance-online`: its own copy of the GP, which learns every
    /// measured bend ([`OnlineChance`]).
    ChanceOnline(Box<OnlineChance>),
    /// The secant rule ([`Secant`]).
    Secant(Secant),
}

impl AnyController {
    /// The rule as a [`Policy`].
    fn rule(&mut self) -> &mut dyn Policy {
        match self {
            AnyController::Gardiner(c) => c,
            AnyController::Gp(c) => c,
            AnyController::ChanceGardiner(c) => c,
            AnyController::ChanceGp(c) => c,
            AnyController::ChanceOnline(c) => c.as_mut(),
            AnyController::Secant(c) => c,
        }
    }

    /// The bend to apply at the measured angle `xm` \[rad\] and the angle the rule expects
    /// after it (NaN when it expects none), 0 when it chooses not to bend.
    pub fn decide(&mut self, xm: f64, lim: &Band) -> Result<(f64, f64), MpcError> {
        self.choose(xm, lim).map(|c| (c.u, c.predicted))
    }

    /// [`AnyController::decide`] with the chance controllers' overbend probability.
    pub fn choose(&mut self, xm: f64, lim: &Band) -> Result<Choice, MpcError> {
        self.rule().choose(xm, lim)
    }

    /// What the rule learns from one bend: from the measured `xm` by `u` to the measured
    /// `xm_next` (the secant rule its springback, the online controller the whole bend, the
    /// batch learners their batch's springback scale, every GP rule the webbing's history
    /// `h <- max(h, xm + u)`).
    pub fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        self.rule().observe(xm, u, xm_next)
    }

    /// States the plastic history of a webbing bent before this rule took over: its largest
    /// loaded angle so far `loaded_max` \[rad\] (0 for a flat, virgin webbing, the default).
    /// The history-aware model predicts with it; the other rules ignore it.
    pub fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        self.rule().start_history(loaded_max)
    }

    /// The webbing's plastic history as the rule holds it \[rad\] (`None` for the rules
    /// without a GP).
    pub fn loaded_max(&self) -> Option<f64> {
        match self {
            AnyController::ChanceOnline(c) => Some(c.ctl.model().loaded_max),
            AnyController::Gp(c) => Some(c.model().loaded_max),
            AnyController::ChanceGp(c) => Some(c.model().loaded_max),
            _ => None,
        }
    }

    /// The rule of `spec` for the next webbing of the same plate, with limits `lim`: a rule
    /// that learns keeps what it learned (the online GP, or the batch's scale); the others
    /// start afresh.
    pub fn next_webbing(
        self,
        spec: impl Into<ControllerSpec>,
        models: &Models,
        lim: &Band,
    ) -> Result<AnyController, MpcError> {
        let spec = spec.into();
        match self {
            AnyController::ChanceOnline(c) => {
                Ok(AnyController::ChanceOnline(Box::new(c.next_webbing(lim)?)))
            }
            // A rule that learns its batch's scale hands it on.
            AnyController::ChanceGp(c) if c.learns_batch() => {
                match AnyController::new(spec, models, lim)? {
                    AnyController::ChanceGp(n) => {
                        Ok(AnyController::ChanceGp(n.with_batch(c.batch())))
                    }
                    other => Ok(other),
                }
            }
            AnyController::ChanceGardiner(c) if c.learns_batch() => {
                match AnyController::new(spec, models, lim)? {
                    AnyController::ChanceGardiner(n) => {
                        Ok(AnyController::ChanceGardiner(n.with_batch(c.batch())))
                    }
                    other => Ok(other),
                }
            }
            _ => AnyController::new(spec, models, lim),
        }
    }
}

/// One decision of any rule \[rad\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The bend to apply (0: the rule chooses not to bend).
    pub u: f64,
    /// The angle the rule expects after it (NaN when it states none).
    pub predicted: f64,
    /// The standard deviation of the true angle after it, as the rule predicts it (the
    /// chance rules: model, batch and measurement; `None` when the rule states none): the
    /// prior of the stopping test ([`crate::confirm`]).
    pub predicted_sd: Option<f64>,
    /// The chance controllers' predicted probability of passing `target + tolerance`.
    pub p_overbend: Option<f64>,
    /// The eq.-7 solve's status (`None` for the other rules).
    pub status: Option<SolveStatus>,
}

impl AnyController {
    /// The decision rule of `spec` (an id, or an id with chance settings) for a webbing with
    /// band `lim`: eq.-7 ids get [`mpc_problem`], the chance ids [`problem`] with the spec's
    /// [`ChanceSettings`] (an id's: the defaults).
    pub fn new(
        spec: impl Into<ControllerSpec>,
        models: &Models,
        lim: &Band,
    ) -> Result<Self, MpcError> {
        let spec = spec.into();
        spec.validate()?;
        let ControllerSpec {
            id,
            chance: cs,
            problem: ps,
        } = spec;
        let gp = |kind| {
            models
                .gp_of(kind, id)
                .map(|g| WithHistory::new(Arc::clone(g)))
        };
        let tol = lim.tolerance;
        Ok(match id {
            ControllerId::Oracle => {
                return Err(MpcError::Invalid {
                    field: "controller",
                    reason: "the oracle searches the plant; it has no decision rule".into(),
                })
            }
            ControllerId::Secant => AnyController::Secant(Secant::default()),
            ControllerId::Chance { model, learning } => {
                let p = problem(lim.target, 1.0, Tail::Zero);
                match (model, learning) {
                    (ModelKind::Gardiner, Learning::Online { .. }) => {
                        return Err(MpcError::Invalid {
                            field: "controller",
                            reason: format!("'{id}': Gardiner's model has no GP to learn with"),
                        })
                    }
                    (ModelKind::Gardiner, _) => AnyController::ChanceGardiner(with_learning(
                        ChanceController::new(models.gardiner, p, tol, cs)?,
                        learning,
                    )),
                    (kind, Learning::Fixed | Learning::Batch) => AnyController::ChanceGp(
                        with_learning(ChanceController::new(gp(kind)?, p, tol, cs)?, learning),
                    ),
                    (kind, Learning::Online { refit_every }) => {
                        let own = GpEnhanced::clone(models.gp_of(kind, id)?);
                        AnyController::ChanceOnline(Box::new(OnlineChance::new(
                            own,
                            lim,
                            cs,
                            refit_every,
                        )?))
                    }
                }
            }
            ControllerId::Paper { model } => {
                return AnyController::new(
                    ControllerSpec {
                        id: ControllerId::Mpc {
                            model,
                            tail: Tail::Zero,
                            q_over_r: 10.0,
                            m: 1,
                        },
                        chance: cs,
                        problem: ps,
                    },
                    models,
                    lim,
                )
            }
            ControllerId::Mpc {
                model,
                tail,
                q_over_r,
                m,
            } => {
                let mut p = mpc_problem(lim.target, q_over_r, tail, m);
                if let Some(h) = ps.horizon {
                    p.horizon = h;
                }
                match model {
                    ModelKind::Gardiner => {
                        AnyController::Gardiner(Controller::new(models.gardiner, p, ps.solver)?)
                    }
                    kind => AnyController::Gp(Controller::new(gp(kind)?, p, ps.solver)?),
                }
            }
        })
    }
}

/// `c`, learning its batch's scale if `learning` is [`Learning::Batch`].
fn with_learning<M: crate::SpringbackModel>(
    c: ChanceController<M>,
    learning: Learning,
) -> ChanceController<M> {
    if learning == Learning::Batch {
        c.learning_batch()
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_ids_round_trip() {
        for c in ControllerId::all() {
            let s = c.to_string();
            assert_eq!(s.parse::<ControllerId>().unwrap(), c, "{s}");
        }
        assert_eq!(ControllerId::all()[0].to_string(), "gardiner-zero-qr10");
        assert_eq!("gp".parse::<ControllerId>().unwrap().to_string(), "gp");
        assert!(!"gardiner".parse::<ControllerId>().unwrap().needs_gp());
        for bad in [
            "gp-",
            "gp-zero",
            "gp-zero-10",
            "gp-tail-qr10",
            "lqr-zero-qr1",
            "gp-zero-qr-1",
        ] {
            assert!(bad.parse::<ControllerId>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_specs_problem_reaches_the_eq7_rule_and_is_refused_elsewhere() {
        let models = Models::gardiner(Gardiner::new(0.024).unwrap());
        let band = band_20();
        let spec: ControllerSpec = serde_json::from_str(
            r#"{"id": "gardiner-zero-qr10", "problem": {"horizon": 4, "solver": {"grid": 16}}}"#,
        )
        .unwrap();
        assert_eq!(spec.problem.horizon, Some(4));
        assert_eq!(spec.problem.solver.grid, 16);
        assert_eq!(
            spec.problem.solver.max_iter,
            SolverSettings::default().max_iter
        );
        let AnyController::Gardiner(c) = AnyController::new(spec, &models, &band).unwrap() else {
            panic!("gardiner-zero-qr10 is an eq.-7 MPC on Gardiner's model");
        };
        assert_eq!(c.problem().horizon, 4);
        let id = |s: &str| ControllerId::from_str(s).unwrap();
        let AnyController::Gardiner(d) =
            AnyController::new(id("gardiner"), &models, &band).unwrap()
        else {
            panic!("gardiner is the paper's MPC");
        };
        assert_eq!(d.problem().horizon, 2);
        for (bad, field) in [
            (
                r#"{"id": "gp-chance", "problem": {"horizon": 3}}"#,
                "problem",
            ),
            (r#"{"id": "secant", "problem": {"horizon": 3}}"#, "problem"),
            (
                r#"{"id": "gardiner", "chance": {"epsilon": 0.2}}"#,
                "chance",
            ),
            (
                r#"{"id": "gardiner-zero-qr10-m3", "problem": {"horizon": 2}}"#,
                "problem.horizon",
            ),
            (
                r#"{"id": "gardiner", "problem": {"horizon": 11}}"#,
                "problem.horizon",
            ),
            (
                r#"{"id": "gardiner", "problem": {"solver": {"grid": 1}}}"#,
                "problem.solver.grid",
            ),
            (
                r#"{"id": "gardiner", "problem": {"solver": {"tol_u": 0}}}"#,
                "problem.solver.tol_u",
            ),
        ] {
            let spec: ControllerSpec = serde_json::from_str(bad).unwrap();
            let e = AnyController::new(spec, &models, &band).err().unwrap();
            assert!(
                matches!(&e, MpcError::Invalid { field: f, .. } if *f == field),
                "{bad}: {e}"
            );
        }
        let e = serde_json::from_str::<ControllerSpec>(r#"{"id": "gp", "problem": {"horizn": 3}}"#)
            .err()
            .unwrap();
        assert!(e.to_string().contains("horizn"), "{e}");
    }

    #[test]
    fn a_spec_is_an_id_or_a_table_and_its_settings_reach_the_rule() {
        let spec: ControllerSpec = serde_json::from_str(r#""gp-chance""#).unwrap();
        assert_eq!(
            spec,
            ControllerSpec::from(ControllerId::from_str("gp-chance").unwrap())
        );
        let spec: ControllerSpec =
            serde_json::from_str(r#"{"id": "gardiner-chance", "chance": {"epsilon": 0.2}}"#)
                .unwrap();
        assert_eq!(spec.chance.epsilon, 0.2);
        assert_eq!(spec.chance.scan, ChanceSettings::default().scan);
        let back: ControllerSpec =
            serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
        assert_eq!(back, spec);
        for (bad, names) in [
            (r#""pid""#, "pid"),
            (r#"{"id": "gp", "chanse": {}}"#, "chanse"),
            // serde_json names a nested value by its position.
            (r#"{"id": "gp", "chance": {"epsilon": "x"}}"#, "column 38"),
            (r#"{"chance": {}}"#, "id"),
        ] {
            let e = serde_json::from_str::<ControllerSpec>(bad)
                .err()
                .unwrap()
                .to_string();
            assert!(e.contains(names), "{bad}: {e}");
        }
        // A larger accepted overbend risk bends further at once, never less far; an invalid
        // one is refused by name.
        let models = Models::gardiner(Gardiner::new(0.024).unwrap());
        let band = band_20();
        let u = |eps: f64| {
            let spec = ControllerSpec {
                chance: ChanceSettings {
                    epsilon: eps,
                    ..ChanceSettings::default()
                },
                ..spec
            };
            let mut c = AnyController::new(spec, &models, &band).unwrap();
            c.choose(0.0, &band).unwrap()
        };
        let (cautious, bold) = (u(0.01), u(0.3));
        assert!(bold.u > cautious.u, "{bold:?} vs {cautious:?}");
        assert!(cautious.p_overbend.unwrap() <= 0.01 + 1e-9);
        assert!(bold.p_overbend.unwrap() <= 0.3 + 1e-9);
        let bad = ControllerSpec {
            chance: ChanceSettings {
                epsilon: 1.5,
                ..ChanceSettings::default()
            },
            ..spec
        };
        let e = AnyController::new(bad, &models, &band).err().unwrap();
        assert!(e.to_string().contains("epsilon"), "{e}");
    }

    /// A 20-deg target with the paper's band, input bound and bend budget.
    fn band_20() -> Band {
        Band {
            target: 20f64.to_radians(),
            tolerance: 0.65f64.to_radians(),
            u_max: MpcProblem::paper().u_max,
            max_bends: 5,
        }
    }

    /// An exact plant: Gardiner's law with `c`, its springback times `scale` (a batch), and
    /// the memory of a perfectly plastic strip (the released angle follows the largest loaded
    /// angle; a re-bend inside it is elastic).
    fn gardiner_plant(c: f64, scale: f64, x: f64, u: f64, loaded_max: &mut f64) -> f64 {
        let a = x + u;
        if a > *loaded_max {
            *loaded_max = a;
            let g = crate::model::gardiner(a, c);
            if scale == 1.0 {
                g
            } else {
                a - scale * (a - g)
            }
        } else {
            x
        }
    }

    #[test]
    fn the_batch_learner_is_the_fixed_rule_until_it_learns() {
        // Before its first bend `gardiner-chance-batch` decides as `gardiner-chance`, bit for
        // bit, at every angle.
        let models = Models::gardiner(Gardiner::new(0.024).unwrap());
        let band = band_20();
        let mut fixed = AnyController::new(
            "gardiner-chance".parse::<ControllerId>().unwrap(),
            &models,
            &band,
        )
        .unwrap();
        let mut batch = AnyController::new(
            "gardiner-chance-batch".parse::<ControllerId>().unwrap(),
            &models,
            &band,
        )
        .unwrap();
        let bits = |c: Choice| {
            (
                c.u.to_bits(),
                c.predicted.to_bits(),
                c.p_overbend.map(f64::to_bits),
            )
        };
        for deg in [0.0, 3.0, 10.0, 17.5, 19.0, 19.6] {
            let x = f64::to_radians(deg);
            let (a, b) = (
                fixed.choose(x, &band).unwrap(),
                batch.choose(x, &band).unwrap(),
            );
            assert_eq!(bits(a), bits(b), "{deg} deg");
        }
    }

    #[test]
    fn the_batch_learner_finds_a_softer_batch_and_keeps_it() {
        // A batch that springs back 0.8 times Gardiner's (an exact plant with plastic memory):
        // webbing after webbing, `gardiner-chance-batch` learns the scale from its bends,
        // carries it on, never overbends, needs no more bends than on its first webbing, and
        // lands near the target; the fixed rule keeps its prior and its margin. (A batch
        // beyond the prior's 10 % spread, such as 0.65, overbends both on the first webbing.)
        let (c, lambda) = (0.024, 0.8);
        let models = Models::gardiner(Gardiner::new(c).unwrap());
        let band = band_20();
        for name in ["gardiner-chance-batch", "gardiner-chance"] {
            let id: ControllerId = name.parse().unwrap();
            let mut ctl = AnyController::new(id, &models, &band).unwrap();
            let (mut bends_per_webbing, mut errors) = (Vec::new(), Vec::new());
            for webbing in 0..5 {
                if webbing > 0 {
                    ctl = ctl.next_webbing(id, &models, &band).unwrap();
                }
                let (mut x, mut loaded_max, mut bends) = (0.0, 0.0, 0);
                while (x - band.target).abs() > band.tolerance && bends < band.max_bends {
                    let (u, _) = ctl.decide(x, &band).unwrap();
                    if u == 0.0 {
                        break;
                    }
                    let next = gardiner_plant(c, lambda, x, u, &mut loaded_max);
                    ctl.observe(x, u, next).unwrap();
                    x = next;
                    bends += 1;
                }
                assert!(x <= band.target + band.tolerance, "{name} overbent: {x}");
                assert!((x - band.target).abs() <= band.tolerance, "{name}: {x}");
                bends_per_webbing.push(bends);
                errors.push((x - band.target).abs());
            }
            let AnyController::ChanceGardiner(c) = &ctl else {
                panic!("{name}: not the chance rule");
            };
            let b = c.batch();
            if name == "gardiner-chance-batch" {
                assert!(b.bends >= 5, "{b:?}");
                assert!((b.mean - lambda).abs() < 0.01, "{b:?}");
                assert!(b.sd < 0.02, "{b:?}");
                assert!(
                    bends_per_webbing[1..]
                        .iter()
                        .all(|&n| n <= bends_per_webbing[0]),
                    "{bends_per_webbing:?}"
                );
                // Aimed with the learned scale, the later webbings land near the target (the
                // first, aimed with the prior's margin, 0.5 deg above it).
                assert!(
                    errors[1..].iter().all(|&e| e < 0.1f64.to_radians()),
                    "{errors:?}"
                );
            } else {
                assert_eq!(b, crate::BatchScale::prior(0.10));
                // The fixed rule lands where its prior margin puts it, every time.
                assert!(
                    errors.iter().all(|&e| e > 0.4f64.to_radians()),
                    "{errors:?}"
                );
            }
        }
    }

    #[test]
    fn every_rule_bends_an_exact_plant_into_its_band() {
        let c = 0.024;
        let models = Models::gardiner(Gardiner::new(c).unwrap());
        let band = band_20();
        // (The paper's Q/R = 10 aims short and then declines a re-bend whose R u^2 costs more
        // than the error it removes: it is not among these.)
        for id in ["gardiner-zero-qr1000", "gardiner-chance", "secant"] {
            let id: ControllerId = id.parse().unwrap();
            let mut ctl = AnyController::new(id, &models, &band).unwrap();
            let mut x = 0.0;
            let mut loaded_max = 0.0;
            let mut bends = 0;
            while (x - band.target).abs() > band.tolerance && bends < band.max_bends {
                let (u, predicted) = ctl.decide(x, &band).unwrap();
                assert!(u > 0.0 && u <= band.u_max, "{id}: {u}");
                let next = gardiner_plant(c, 1.0, x, u, &mut loaded_max);
                if id.to_string() != "secant" || bends > 0 {
                    // A model-based rule predicts the exact plant; the secant rule aims.
                    assert!(predicted.is_finite(), "{id}");
                }
                ctl.observe(x, u, next).unwrap();
                x = next;
                bends += 1;
            }
            assert!((x - band.target).abs() <= band.tolerance, "{id}: {x}");
            assert!(x <= band.target + band.tolerance, "{id} overbent");
        }
        // A GP id without a GP, and the oracle, are refused by name.
        for id in ["gp", "gp-chance-online", "gph-chance", "oracle"] {
            let e = AnyController::new(id.parse::<ControllerId>().unwrap(), &models, &band)
                .err()
                .unwrap()
                .to_string();
            assert!(e.contains("controller"), "{id}: {e}");
        }
    }
}
