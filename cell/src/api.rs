//! The service's API types, in one place: what a client sends and what it gets back
//! (the OpenAPI document, [`crate::server::openapi`], is generated from them), and the
//! checks of every field.

use mpc::select::ControllerId;
use mpc::{Next, Step};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::CellError;

/// Longest request id.
pub const MAX_REQUEST_ID: usize = 128;

/// Largest magnitude of a target or measured angle the service accepts \[deg\].
pub const MAX_ANGLE_DEG: f64 = 90.0;

/// Most bends a session may ask for.
pub const MAX_BENDS: usize = 50;

/// What `POST /v1/sessions` asks for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SessionSpec {
    /// Target angle \[deg\]; a negative target bends the other way.
    #[schema(minimum = -90.0, maximum = 90.0)]
    pub target_deg: f64,
    /// Controller id (`gp-chance-online`, `gp`, `gardiner`, ...; not `oracle`).
    #[schema(example = "gp-chance-online")]
    pub controller: String,
    /// The trained model: a file name in the service's models folder (`serve --models-dir`),
    /// or the path of the model it serves; none: the served model.
    #[serde(default)]
    pub model: Option<String>,
    /// Half-width of the band \[deg\].
    #[serde(default = "default_tolerance")]
    #[schema(default = default_tolerance, exclusive_minimum = 0.0, maximum = 10.0)]
    pub tolerance_deg: f64,
    /// Most bends.
    #[serde(default = "default_max_bends")]
    #[schema(default = default_max_bends, minimum = 1, maximum = 50)]
    pub max_bends: usize,
    /// A pre-bent webbing's plastic history: its largest loaded angle before this session
    /// \[deg\], in the target's bending direction (so never negative); none: flat and virgin.
    /// The history-aware controllers (`gph` ids) predict with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0, maximum = 90.0)]
    pub loaded_max_deg: Option<f64>,
    /// The client's id of this request: a retried creation with the same id returns the
    /// session it created (another body: 409).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_length = 1, max_length = 128)]
    pub request_id: Option<String>,
    /// The chance controllers' risk (`epsilon`, `delta`, `noise_deg`, `batch_spread_pct`,
    /// `max_measurements`; missing fields at their defaults, `batch_spread_pct` at the
    /// served dataset's grade's); none: the defaults. Refused for the other controllers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chance: Option<mpc::Risk>,
}

fn default_tolerance() -> f64 {
    mpc::defaults::TOLERANCE_DEG
}

fn default_max_bends() -> usize {
    mpc::defaults::MAX_BENDS
}

/// A request field that failed its check.
fn field(name: &'static str, what: String) -> CellError {
    CellError::Field { field: name, what }
}

/// Checks that `v` is a finite angle within [`MAX_ANGLE_DEG`].
pub fn check_angle(name: &'static str, v: f64) -> Result<(), CellError> {
    if !v.is_finite() || v.abs() > MAX_ANGLE_DEG {
        let shown = if v.abs() < 1e6 {
            format!("{v}")
        } else {
            format!("{v:e}")
        };
        return Err(field(
            name,
            format!("{shown} must be a finite angle within +-{MAX_ANGLE_DEG} deg"),
        ));
    }
    Ok(())
}

impl SessionSpec {
    /// This spec with the risk in force written out for a chance controller: the given
    /// fields, the defaults, and the batch spread given or else `grade_spread`
    /// ([`mpc::Risk::resolve`]); the other controllers' specs unchanged.
    pub fn resolved(self, grade_spread: Option<f64>) -> SessionSpec {
        match self.chance_in_force() {
            Some(r) => SessionSpec {
                chance: Some(r.resolve(grade_spread)),
                ..self
            },
            None => self,
        }
    }

    /// The chance controllers' risk in force (none for the other controllers).
    pub fn chance_in_force(&self) -> Option<mpc::Risk> {
        match self.controller.parse::<ControllerId>() {
            Ok(ControllerId::Chance { .. }) => Some(self.chance.unwrap_or_default()),
            _ => None,
        }
    }

    /// The controller as a value: the id with the risk for a chance controller.
    pub fn controller_spec(&self) -> Result<mpc::ControllerSpec, CellError> {
        let id = self.validate()?;
        self.chance
            .unwrap_or_default()
            .spec(id)
            .map_err(|e| field("chance", e.to_string()))
    }

    /// Checks every field and parses the controller id.
    pub fn validate(&self) -> Result<ControllerId, CellError> {
        check_angle("target_deg", self.target_deg)?;
        if !(self.tolerance_deg.is_finite()
            && self.tolerance_deg > 0.0
            && self.tolerance_deg <= 10.0)
        {
            return Err(field(
                "tolerance_deg",
                format!("{} must lie in (0, 10]", self.tolerance_deg),
            ));
        }
        if !(1..=MAX_BENDS).contains(&self.max_bends) {
            return Err(field(
                "max_bends",
                format!("{} must be 1..={MAX_BENDS}", self.max_bends),
            ));
        }
        if let Some(h) = self.loaded_max_deg {
            check_angle("loaded_max_deg", h)?;
            if h < 0.0 {
                return Err(field(
                    "loaded_max_deg",
                    format!("{h} must be >= 0 (the largest loaded angle in the target's bending direction)"),
                ));
            }
        }
        if let Some(r) = &self.request_id {
            if r.is_empty() || r.len() > MAX_REQUEST_ID {
                return Err(field(
                    "request_id",
                    format!("must have 1..={MAX_REQUEST_ID} characters"),
                ));
            }
        }
        let id: ControllerId = self
            .controller
            .parse()
            .map_err(|e: String| field("controller", e))?;
        if id == ControllerId::Oracle {
            return Err(field(
                "controller",
                "the oracle searches a simulated plant; a cell has none".into(),
            ));
        }
        if let Some(r) = &self.chance {
            if !matches!(id, ControllerId::Chance { .. }) {
                return Err(field(
                    "chance",
                    format!("'{id}' is not a chance controller and takes no risk settings"),
                ));
            }
            r.validate().map_err(|e| field("chance", e))?;
        }
        Ok(id)
    }
}

pub use mpc::DoneReason;

/// What the robot does after a decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DecisionKind {
    /// Bend by `u_deg`, then measure.
    Bend,
    /// Measure the unmoved webbing again (`u_deg` is 0): the controller cannot yet tell
    /// whether it is in the band (`mpc::confirm`).
    Measure,
    /// The session is finished (`reason` says why).
    Done,
}

/// The reply to one measurement.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Decision {
    /// What to do: bend, measure again, or nothing more.
    pub kind: DecisionKind,
    /// The bend to apply now \[deg\], signed as the target (0 when measuring or done).
    pub u_deg: f64,
    /// The controller's predicted angle after it \[deg\] (null when it states none).
    pub predicted_deg: Option<f64>,
    /// The chance controllers' predicted probability of passing the band (null for others).
    pub p_overbend: Option<f64>,
    /// Whether the session is finished.
    pub done: bool,
    /// The bend this decision asks for (1 for the first); when measuring, the bends made so
    /// far; when done, the bends made.
    pub bend: usize,
    /// Why it is finished.
    pub reason: Option<DoneReason>,
}

/// A decision as written; journals from before `kind` existed lack it (they hold only bends
/// and ends, told apart by `done`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DecisionFields {
    #[serde(default)]
    kind: Option<DecisionKind>,
    u_deg: f64,
    predicted_deg: Option<f64>,
    p_overbend: Option<f64>,
    done: bool,
    bend: usize,
    reason: Option<DoneReason>,
}

impl<'de> Deserialize<'de> for Decision {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let f = DecisionFields::deserialize(d)?;
        Ok(Decision {
            kind: f.kind.unwrap_or(if f.done {
                DecisionKind::Done
            } else {
                DecisionKind::Bend
            }),
            u_deg: f.u_deg,
            predicted_deg: f.predicted_deg,
            p_overbend: f.p_overbend,
            done: f.done,
            bend: f.bend,
            reason: f.reason,
        })
    }
}

impl Decision {
    /// The reply for one step of the controller's session ([`mpc::Session::step`]).
    pub fn of(step: &Step) -> Self {
        match step.next {
            Next::Done(reason) => Decision {
                kind: DecisionKind::Done,
                u_deg: 0.0,
                predicted_deg: None,
                p_overbend: None,
                done: true,
                bend: step.bends,
                reason: Some(reason),
            },
            Next::Measure => Decision {
                kind: DecisionKind::Measure,
                u_deg: 0.0,
                predicted_deg: None,
                p_overbend: None,
                done: false,
                bend: step.bends,
                reason: None,
            },
            Next::Bend { u } => {
                let c = step.decided.map(|d| d.choice);
                Decision {
                    kind: DecisionKind::Bend,
                    u_deg: u.to_degrees(),
                    predicted_deg: c
                        .map(|c| c.predicted)
                        .filter(|p| p.is_finite())
                        .map(f64::to_degrees),
                    p_overbend: c.and_then(|c| c.p_overbend).filter(|p| p.is_finite()),
                    done: false,
                    bend: step.bends,
                    reason: None,
                }
            }
        }
    }
}

/// One journaled measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Entry {
    /// 0 for the measurement before the first bend.
    pub k: usize,
    /// The client's request id.
    pub request_id: String,
    /// The measured angle \[deg\].
    pub angle_deg: f64,
    /// The decision returned.
    pub decision: Decision,
    /// When it was journaled \[ms since the Unix epoch\].
    pub ts_ms: i64,
}

/// A session as the journal holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionRecord {
    /// Its id.
    pub id: String,
    /// When it was created \[ms since the Unix epoch\].
    pub created_ms: i64,
    /// What was asked for.
    pub spec: SessionSpec,
    /// The chance controllers' risk in force (the spec's, or the defaults; none for the
    /// other controllers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chance: Option<mpc::Risk>,
    /// Every measurement and decision, in order.
    pub history: Vec<Entry>,
}

impl SessionRecord {
    /// Whether its last decision finished it.
    pub fn done(&self) -> bool {
        self.history.last().is_some_and(|e| e.decision.done)
    }
}

/// `POST /v1/sessions/{id}/measurements`'s body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MeasurementRequest {
    /// The measured angle \[deg\].
    #[schema(minimum = -90.0, maximum = 90.0)]
    pub angle_deg: f64,
    /// The client's id of this request: a retry with the same id gets the stored reply.
    #[schema(min_length = 1, max_length = 128)]
    pub request_id: String,
}

/// `POST /v1/sessions`'s reply (201).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Created {
    /// The session's id.
    pub id: String,
    /// The session as journaled.
    pub session: SessionRecord,
}

/// One session of `GET /v1/sessions`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionSummary {
    /// Its id.
    pub id: String,
    /// When it was created \[ms since the Unix epoch\].
    pub created_ms: i64,
    /// Target angle \[deg\].
    pub target_deg: f64,
    /// Controller id.
    pub controller: String,
    /// Measurements journaled.
    pub measurements: usize,
    /// Bends asked for.
    pub bends: usize,
    /// Whether its last decision finished it.
    pub done: bool,
    /// The last measured angle \[deg\] (null before the first measurement).
    pub last_angle_deg: Option<f64>,
}

impl SessionSummary {
    /// The summary of a journaled session.
    pub fn of(r: &SessionRecord) -> Self {
        Self {
            id: r.id.clone(),
            created_ms: r.created_ms,
            target_deg: r.spec.target_deg,
            controller: r.spec.controller.clone(),
            measurements: r.history.len(),
            bends: r.history.iter().filter(|e| e.decision.u_deg != 0.0).count(),
            done: r.done(),
            last_angle_deg: r.history.last().map(|e| e.angle_deg),
        }
    }
}

/// `GET /v1/sessions`'s reply: a page of sessions in creation order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionList {
    /// The page.
    pub sessions: Vec<SessionSummary>,
    /// The id to pass as `after` for the next page (null on the last).
    pub next: Option<String>,
}

/// Every error reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorBody {
    /// What went wrong.
    pub error: String,
    /// The request field it names, when one is to blame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}
