//! The HTTP/JSON service (axum on tokio).
//!
//! Routes: `GET /` (the status page, [`crate::status`]: the token, the status cookie that
//! `POST /login` sets, or `--public-status` on loopback), `GET /healthz` and
//! `GET /openapi.json` (no authentication); `POST /v1/sessions`,
//! `GET /v1/sessions`, `GET /v1/sessions/{id}`, `POST /v1/sessions/{id}/measurements`
//! (`Authorization: Bearer <token>`, compared in constant time). Bodies are at most
//! [`BODY_LIMIT`] bytes and JSON with no unknown fields; every error is
//! `{"error": "...", "field": "..."?}` with 400 (malformed JSON), 401, 404, 409 (a request id
//! reused with another body, or a finished session), 413, 422 (a field out of range) or 500.

use std::sync::{Arc, Mutex};

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Query, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use mpc::select::Models;
use serde::Deserialize;
use subtle::ConstantTimeEq;

pub use crate::api::MAX_REQUEST_ID;
use crate::api::{
    Created, Decision, ErrorBody, MeasurementRequest, SessionList, SessionRecord, SessionSpec,
    SessionSummary,
};
use crate::journal::Journal;
use crate::session;
use crate::CellError;

/// Largest request body \[bytes\].
pub const BODY_LIMIT: usize = 16 * 1024;

/// Most sessions a page lists.
pub const MAX_PAGE: usize = 1000;

/// Fault injection for the crash tests, read from the environment (the tests choose the
/// moment by count, never by the clock):
///
/// * `CELL_FAULT_ABORT_AFTER_APPEND=N`: the process aborts right after journaling its `N`-th
///   measurement, before the reply leaves (the worst moment for a power cut);
/// * `CELL_FAULT_ABORT_BEFORE_APPEND=N`: it aborts after deciding its `N`-th measurement,
///   before journaling it (the decision is lost and must be decided again, equally);
/// * `CELL_FAULT_PAUSE_BEFORE_APPEND_MS=T`: every measurement waits `T` ms between its
///   decision and its journaling (so that two requests of one session overlap: the race).
///
/// The journal writer's own fault (a group commit failing part-way) is
/// [`crate::journal::FAULT_FAIL_BATCH`].
fn fault_count(var: &str, counter: &std::sync::atomic::AtomicUsize) {
    use std::sync::atomic::Ordering;
    let Some(n) = std::env::var(var)
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    else {
        return;
    };
    if counter.fetch_add(1, Ordering::SeqCst) + 1 == n {
        eprintln!("cell: fault injection ({var}): aborting at measurement {n}");
        std::process::abort();
    }
}

fn fault_after_append() {
    static APPENDS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    fault_count("CELL_FAULT_ABORT_AFTER_APPEND", &APPENDS);
}

fn fault_before_append() {
    static DECIDED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    fault_count("CELL_FAULT_ABORT_BEFORE_APPEND", &DECIDED);
    if let Some(ms) = std::env::var("CELL_FAULT_PAUSE_BEFORE_APPEND_MS")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
}

/// What the service holds: the journal, the models, the token.
pub struct AppState {
    /// The journal: reads and session creation.
    pub journal: Mutex<Journal>,
    /// The journal's measurement writer (group commit).
    pub writer: crate::journal::Writer,
    /// The models every session's controller is built from.
    pub models: Models,
    /// The model file the service loaded (`None`: trained from the default data).
    pub model_path: Option<String>,
    /// The relative springback spread of the served dataset's grade
    /// (`fe_plant::PlantConfig::springback_spread`), the chance controllers' prior batch
    /// spread when a session gives none; `None` (a model file, or a custom material): 10 %.
    pub batch_spread: Option<f64>,
    /// The folder of models a session may name (canonical), if the service has one.
    pub models_dir: Option<std::path::PathBuf>,
    /// The named models loaded so far (each read once and kept for the process's life).
    pub named: Mutex<std::collections::HashMap<String, Models>>,
    /// The bearer token.
    pub token: Vec<u8>,
    /// The status page's cookie value ([`crate::status::cookie_value`] of the token).
    pub status_cookie: String,
    /// Whether the status page is served without the token (loopback only).
    pub public_status: bool,
    /// The controller of each open session after its last journaled measurement.
    pub cache: Mutex<std::collections::HashMap<String, OpenSession>>,
}

/// An error reply.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    error: String,
    field: Option<String>,
}

impl ApiError {
    fn new(status: StatusCode, error: impl Into<String>) -> Self {
        Self {
            status,
            error: error.into(),
            field: None,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.error,
            field: self.field,
        };
        (self.status, Json(body)).into_response()
    }
}

impl From<CellError> for ApiError {
    fn from(e: CellError) -> Self {
        let (status, field) = match &e {
            CellError::Field { field, .. } => {
                (StatusCode::UNPROCESSABLE_ENTITY, Some(field.to_string()))
            }
            CellError::Finished(_) => (StatusCode::CONFLICT, None),
            CellError::Conflict(_) => (StatusCode::CONFLICT, Some("request_id".into())),
            CellError::Mpc(_) => (StatusCode::UNPROCESSABLE_ENTITY, Some("controller".into())),
            _ => (StatusCode::INTERNAL_SERVER_ERROR, None),
        };
        Self {
            status,
            error: e.to_string(),
            field,
        }
    }
}

/// Parses a JSON body: 413 past the limit, 400 when it is not JSON, 422 when a field is
/// unknown, missing or of the wrong type (serde's message names it).
fn parse<T: for<'de> Deserialize<'de>>(body: Result<Bytes, BytesRejection>) -> Result<T, ApiError> {
    let body = body.map_err(|e| {
        let status = e.status();
        ApiError::new(status, format!("request body: {}", e.body_text()))
    })?;
    serde_json::from_slice(&body).map_err(|e| {
        use serde_json::error::Category;
        match e.classify() {
            Category::Data => {
                // serde names an unknown or missing field between backticks
                // ("unknown field `foo`", "missing field `angle_deg`"); a value of the wrong
                // type is reported with its position.
                let msg = e.to_string();
                let named = msg.starts_with("unknown field") || msg.starts_with("missing field");
                let field = named
                    .then(|| msg.split('`').nth(1).map(str::to_string))
                    .flatten();
                ApiError {
                    status: StatusCode::UNPROCESSABLE_ENTITY,
                    error: msg,
                    field,
                }
            }
            _ => ApiError::new(StatusCode::BAD_REQUEST, format!("malformed JSON: {e}")),
        }
    })
}

/// Longest model name a session may give.
const MAX_MODEL_NAME: usize = 128;

/// The models a session's controller is built from: the served model without `model` (or
/// with its own path), else the file `model` names in the models folder, read once and kept.
/// A name is a file name (letters, digits, `.`, `_`, `-`; not starting with `.`; ending in
/// `.json`) that resolves, links followed, inside the folder; anything else is 422 naming
/// `model`. Blocking (it may read a file).
fn session_models(st: &AppState, spec: &SessionSpec) -> Result<Models, ApiError> {
    let Some(name) = spec.model.as_deref() else {
        return Ok(st.models.clone());
    };
    if st.model_path.as_deref() == Some(name) {
        return Ok(st.models.clone());
    }
    let refuse = |why: String| ApiError {
        status: StatusCode::UNPROCESSABLE_ENTITY,
        error: format!("model '{name}': {why}"),
        field: Some("model".into()),
    };
    let Some(dir) = &st.models_dir else {
        return Err(refuse(format!(
            "this service has no models folder (serve --models-dir) and loaded {}",
            st.model_path
                .as_deref()
                .unwrap_or("the model trained from the default data")
        )));
    };
    let name_ok = (1..=MAX_MODEL_NAME).contains(&name.len())
        && !name.starts_with('.')
        && name.ends_with(".json")
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if !name_ok {
        return Err(refuse(format!(
            "a model is named by its file name in the models folder (letters, digits, '.', \
             '_', '-', ending in .json, at most {MAX_MODEL_NAME} characters)"
        )));
    }
    if let Some(m) = lock(&st.named)?.get(name) {
        return Ok(m.clone());
    }
    let path = dir
        .join(name)
        .canonicalize()
        .map_err(|_| refuse("no such model in the models folder".into()))?;
    if !path.starts_with(dir) {
        return Err(refuse("resolves outside the models folder".into()));
    }
    let gp = crate::read_model(&path).map_err(|e| refuse(e.to_string()))?;
    let mut named = lock(&st.named)?;
    // Read once and kept: every later session of this name shares it.
    let m = named
        .entry(name.to_string())
        .or_insert_with(|| Models::of(gp));
    Ok(m.clone())
}

/// Runs `f` on the journal in a blocking thread.
async fn with_journal<T: Send + 'static>(
    st: &Arc<AppState>,
    f: impl FnOnce(&AppState, &mut Journal) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let st = Arc::clone(st);
    tokio::task::spawn_blocking(move || {
        let mut j = st.journal.lock().map_err(|_| {
            ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "journal lock poisoned")
        })?;
        f(&st, &mut j)
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("worker: {e}")))?
}

/// Opens a session: the webbing's target and controller.
#[utoipa::path(post, path = "/v1/sessions", request_body = SessionSpec,
    security(("bearer" = [])),
    responses(
        (status = 201, description = "created", body = Created),
        (status = 400, description = "malformed JSON", body = ErrorBody),
        (status = 401, description = "no or wrong token", body = ErrorBody),
        (status = 409, description = "request_id reused with another body", body = ErrorBody),
        (status = 413, description = "body too large", body = ErrorBody),
        (status = 422, description = "a field out of range", body = ErrorBody)))]
async fn create_session(
    State(st): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let spec: SessionSpec = parse(body)?;
    spec.validate()?;
    // The risk in force goes into the journaled spec, so that a replay needs nothing else.
    let spec = spec.resolved(st.batch_spread);
    let st2 = Arc::clone(&st);
    // The controller must be buildable (a GP id needs the GP); a new session's is cached, so
    // its first measurement needs no journal read. The creation shares the writer's group
    // commit with the measurements.
    let rec = tokio::task::spawn_blocking(move || -> Result<_, ApiError> {
        let models = session_models(&st2, &spec)?;
        let stepper = session::Stepper::new(&spec, &models)?;
        let (rec, created) = st2.writer.create(spec)?;
        if created {
            lock(&st2.cache)?.insert(
                rec.id.clone(),
                OpenSession {
                    stepper,
                    request_ids: Default::default(),
                },
            );
        }
        Ok(rec)
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("worker: {e}")))??;
    Ok((
        StatusCode::CREATED,
        Json(Created {
            id: rec.id.clone(),
            session: rec,
        }),
    )
        .into_response())
}

/// One measurement of the session's webbing, and the next bend.
#[utoipa::path(post, path = "/v1/sessions/{id}/measurements", request_body = MeasurementRequest,
    params(("id" = String, Path, description = "the session's id")),
    security(("bearer" = [])),
    responses(
        (status = 200, description = "the decision", body = Decision),
        (status = 400, description = "malformed JSON", body = ErrorBody),
        (status = 401, description = "no or wrong token", body = ErrorBody),
        (status = 404, description = "no such session", body = ErrorBody),
        (status = 409, description = "request_id reused with another body, or the session is finished", body = ErrorBody),
        (status = 413, description = "body too large", body = ErrorBody),
        (status = 422, description = "a field out of range", body = ErrorBody)))]
async fn measurement(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let req: MeasurementRequest = parse(body)?;
    session::check_angle("angle_deg", req.angle_deg)?;
    if req.request_id.is_empty() || req.request_id.len() > MAX_REQUEST_ID {
        return Err(ApiError {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            error: format!("request_id must have 1..={MAX_REQUEST_ID} characters"),
            field: Some("request_id".into()),
        });
    }
    let text = serde_json::to_string(&req)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    let st2 = Arc::clone(&st);
    let reply = tokio::task::spawn_blocking(move || decide_measurement(&st2, &id, &req, &text))
        .await
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("worker: {e}")))??;
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        reply,
    )
        .into_response())
}

fn lock<T>(m: &Mutex<T>) -> Result<std::sync::MutexGuard<'_, T>, ApiError> {
    m.lock()
        .map_err(|_| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "lock poisoned"))
}

/// The stored reply of a retried request (same body), or 409 (another body).
fn retried(stored: &str, reply: String, text: &str, request_id: &str) -> Result<String, ApiError> {
    if stored == text {
        return Ok(reply);
    }
    Err(ApiError {
        status: StatusCode::CONFLICT,
        error: format!("request_id '{request_id}' was used with another body: {stored}"),
        field: Some("request_id".into()),
    })
}

/// An open session as the service keeps it between two measurements: its controller after
/// the last journaled measurement and the request ids journaled so far (a retry is answered
/// from the journal).
pub struct OpenSession {
    stepper: session::Stepper,
    request_ids: std::collections::HashSet<String>,
}

/// A measurement. An open session's next measurement is decided from its cached controller
/// without reading the journal; a retried request id, a session not in the cache (after a
/// restart, or while another request of it is in flight) or a finished one are read from the
/// journal, and the controller is rebuilt by replaying it, which must reproduce every
/// journaled decision. The controller steps outside every lock, and the decision is journaled
/// (the writer refuses a measurement number or request id already there) before it is
/// returned.
fn decide_measurement(
    st: &AppState,
    id: &str,
    req: &MeasurementRequest,
    text: &str,
) -> Result<String, ApiError> {
    let cached = lock(&st.cache)?.remove(id);
    let mut open = match cached {
        Some(o) if !o.request_ids.contains(&req.request_id) => o,
        cached => {
            let (rec, stored) = {
                let j = lock(&st.journal)?;
                let rec = j.session(id)?.ok_or_else(|| {
                    ApiError::new(StatusCode::NOT_FOUND, format!("no session '{id}'"))
                })?;
                let stored = j.find_request(id, &req.request_id)?;
                (rec, stored)
            };
            if let Some((stored, reply)) = stored {
                // A retry changes nothing: the cached controller goes back as it was.
                if let Some(o) = cached {
                    lock(&st.cache)?.insert(id.to_string(), o);
                }
                return retried(&stored, reply, text, &req.request_id);
            }
            if rec.done() {
                let why = rec.history.last().and_then(|e| e.decision.reason);
                return Err(ApiError::new(
                    StatusCode::CONFLICT,
                    format!("session '{id}' is finished ({why:?})"),
                ));
            }
            match cached.filter(|o| o.stepper.taken() == rec.history.len()) {
                Some(o) => o,
                None => replayed(st, id, &rec)?,
            }
        }
    };
    let k = open.stepper.taken();
    let d = open.stepper.step(req.angle_deg)?;
    let reply = serde_json::to_string(&d)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    fault_before_append();
    let appended = st.writer.append(crate::journal::Append {
        session: id.to_string(),
        k,
        request_id: req.request_id.clone(),
        request: text.to_string(),
        reply: reply.clone(),
    });
    match appended? {
        crate::journal::Appended::Done => {}
        crate::journal::Appended::Retried { request, reply } => {
            return retried(&request, reply, text, &req.request_id);
        }
        crate::journal::Appended::Raced => {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                format!("another measurement of session '{id}' was journaled first; measure again"),
            ));
        }
    }
    fault_after_append();
    if !d.done {
        open.request_ids.insert(req.request_id.clone());
        lock(&st.cache)?.insert(id.to_string(), open);
    }
    Ok(reply)
}

/// A session's controller rebuilt from its journal: every journaled measurement is stepped
/// again, and each decision must be the journaled one.
fn replayed(
    st: &AppState,
    id: &str,
    rec: &crate::journal::SessionRecord,
) -> Result<OpenSession, ApiError> {
    let models = session_models(st, &rec.spec)?;
    let mut s = session::Stepper::new(&rec.spec, &models)?;
    for e in &rec.history {
        let d = s.step(e.angle_deg)?;
        // A changed model or code between restarts is an error, never a different answer.
        if d != e.decision {
            return Err(ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                format!(
                    "session '{id}': the controller no longer reproduces journaled decision {} ({:?} vs {d:?})",
                    e.k, e.decision
                ),
            ));
        }
    }
    Ok(OpenSession {
        stepper: s,
        request_ids: rec.history.iter().map(|e| e.request_id.clone()).collect(),
    })
}

/// A session with every measurement and decision.
#[utoipa::path(get, path = "/v1/sessions/{id}",
    params(("id" = String, Path, description = "the session's id")),
    security(("bearer" = [])),
    responses(
        (status = 200, description = "the session", body = SessionRecord),
        (status = 401, description = "no or wrong token", body = ErrorBody),
        (status = 404, description = "no such session", body = ErrorBody)))]
async fn get_session(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let rec = with_journal(&st, move |_, j| {
        j.session(&id)?
            .ok_or_else(|| ApiError::new(StatusCode::NOT_FOUND, format!("no session '{id}'")))
    })
    .await?;
    Ok(Json(rec).into_response())
}

/// `GET /v1/sessions`'s query.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct Page {
    /// List the sessions created after this one.
    after: Option<String>,
    /// Most sessions listed (default 100).
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<usize>,
}

/// The sessions, in creation order, a page at a time.
#[utoipa::path(get, path = "/v1/sessions", params(Page),
    security(("bearer" = [])),
    responses(
        (status = 200, description = "a page of sessions", body = SessionList),
        (status = 401, description = "no or wrong token", body = ErrorBody),
        (status = 422, description = "a parameter out of range", body = ErrorBody)))]
async fn list_sessions(
    State(st): State<Arc<AppState>>,
    page: Result<Query<Page>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(page) =
        page.map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, e.body_text()))?;
    let limit = page.limit.unwrap_or(100);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            error: format!("limit must be 1..={MAX_PAGE}"),
            field: Some("limit".into()),
        });
    }
    let v = with_journal(&st, move |_, j| {
        let ids = j.list(page.after.as_deref(), limit)?;
        let mut sessions = Vec::with_capacity(ids.len());
        for id in &ids {
            if let Some(r) = j.session(id)? {
                sessions.push(SessionSummary::of(&r));
            }
        }
        let next = (ids.len() == limit).then(|| ids.last().cloned()).flatten();
        Ok(SessionList { sessions, next })
    })
    .await?;
    Ok(Json(v).into_response())
}

/// Whether `headers` carry the bearer token.
fn has_token(st: &AppState, headers: &header::HeaderMap) -> bool {
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .is_some_and(|t| bool::from(t.as_bytes().ct_eq(&st.token)))
}

/// Whether `headers` carry the status page's cookie.
fn has_status_cookie(st: &AppState, headers: &header::HeaderMap) -> bool {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .any(|(k, v)| {
            k == crate::status::COOKIE
                && bool::from(v.as_bytes().ct_eq(st.status_cookie.as_bytes()))
        })
}

/// `POST /login`'s form.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
struct Login {
    /// The bearer token.
    token: String,
}

/// The status page's token prompt: the right token sets the read-only status cookie and
/// goes back to the page; a wrong one gets the prompt again (401).
/// The status page's sign-in: the token in a form.
#[utoipa::path(post, path = "/login", security(),
    request_body(content = Login, content_type = "application/x-www-form-urlencoded"),
    responses(
        (status = 303, description = "signed in: the read-only status cookie is set, back to /"),
        (status = 401, description = "wrong token: the prompt again")))]
async fn login(
    State(st): State<Arc<AppState>>,
    form: Result<axum::Form<Login>, axum::extract::rejection::FormRejection>,
) -> Response {
    let ok = form
        .as_ref()
        .is_ok_and(|f| bool::from(f.token.trim().as_bytes().ct_eq(&st.token)));
    if !ok {
        return (
            StatusCode::UNAUTHORIZED,
            axum::response::Html(crate::status::login_page(true)),
        )
            .into_response();
    }
    let cookie = format!(
        "{}={}; HttpOnly; SameSite=Strict; Path=/",
        crate::status::COOKIE,
        st.status_cookie
    );
    (
        StatusCode::SEE_OTHER,
        [
            (header::LOCATION, "/".to_string()),
            (header::SET_COOKIE, cookie),
        ],
    )
        .into_response()
}

/// The status page (HTML): open sessions and the ten last finished. Without the token or
/// the status cookie, the token prompt (401); public with `--public-status` on loopback.
#[utoipa::path(get, path = "/", security(("bearer" = []), ("statusCookie" = [])),
    responses(
        (status = 200, description = "the status page", content_type = "text/html"),
        (status = 401, description = "the token prompt", content_type = "text/html")))]
async fn status_page(
    State(st): State<Arc<AppState>>,
    headers: header::HeaderMap,
) -> Result<Response, ApiError> {
    if !(st.public_status || has_token(&st, &headers) || has_status_cookie(&st, &headers)) {
        return Ok((
            StatusCode::UNAUTHORIZED,
            axum::response::Html(crate::status::login_page(false)),
        )
            .into_response());
    }
    let html = with_journal(&st, |_, j| {
        let mut out = Vec::new();
        for id in j.status_ids(crate::status::RECENT_FINISHED)? {
            if let Some(r) = j.session(&id)? {
                out.push(r);
            }
        }
        Ok(crate::status::page(&out))
    })
    .await?;
    Ok(axum::response::Html(html).into_response())
}

async fn auth(State(st): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    if !has_token(&st, req.headers()) {
        let mut r = ApiError::new(
            StatusCode::UNAUTHORIZED,
            "missing or wrong bearer token (Authorization: Bearer <token>)",
        )
        .into_response();
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            header::HeaderValue::from_static("Bearer"),
        );
        return r;
    }
    next.run(req).await
}

/// Liveness: `ok`.
#[utoipa::path(get, path = "/healthz", security(),
    responses((status = 200, description = "alive", body = String, content_type = "text/plain")))]
async fn healthz() -> &'static str {
    "ok\n"
}

/// This document.
#[utoipa::path(get, path = "/openapi.json", security(),
    responses((status = 200, description = "the service's OpenAPI document")))]
async fn openapi_json() -> Json<serde_json::Value> {
    Json(openapi())
}

/// The service's security schemes: the bearer token, and the status page's cookie.
struct Security;

impl utoipa::Modify for Security {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{
            ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme,
        };
        let c = doc.components.get_or_insert_with(Default::default);
        c.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
        c.add_security_scheme(
            "statusCookie",
            SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::new(crate::status::COOKIE))),
        );
    }
}

/// The service's OpenAPI document, generated from its routes and API types
/// ([`crate::api`]).
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "springback-mpc cell",
        description = "One call per bend: the measured angle in, the next bend out. Journaled in SQLite."
    ),
    paths(
        healthz,
        openapi_json,
        status_page,
        login,
        create_session,
        list_sessions,
        get_session,
        measurement
    ),
    modifiers(&Security)
)]
struct ApiDoc;

/// The OpenAPI 3.1 description of the service, generated from the routes and the API types.
pub fn openapi() -> serde_json::Value {
    use utoipa::OpenApi;
    // The descriptions are the types' doc comments, whose brackets are escaped for rustdoc.
    let text = ApiDoc::openapi()
        .to_json()
        .unwrap_or_default()
        .replace("\\\\[", "[")
        .replace("\\\\]", "]");
    serde_json::from_str(&text).unwrap_or(serde_json::Value::Null)
}

/// The service's routes over `state`.
pub fn router(state: Arc<AppState>) -> Router {
    let v1 = Router::new()
        .route("/v1/sessions", post(create_session).get(list_sessions))
        .route("/v1/sessions/{id}", get(get_session))
        .route("/v1/sessions/{id}/measurements", post(measurement))
        .layer(middleware::from_fn_with_state(Arc::clone(&state), auth));
    Router::new()
        .route("/", get(status_page))
        .route("/login", post(login))
        .route("/healthz", get(healthz))
        .route("/openapi.json", get(openapi_json))
        .merge(v1)
        .fallback(|| async { ApiError::new(StatusCode::NOT_FOUND, "no such route") })
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_openapi_document_states_the_limits_the_code_checks() {
        let v = openapi();
        assert!(
            v["openapi"].as_str().unwrap().starts_with("3."),
            "{}",
            v["openapi"]
        );
        for (path, method) in [
            ("/", "get"),
            ("/login", "post"),
            ("/healthz", "get"),
            ("/openapi.json", "get"),
            ("/v1/sessions", "post"),
            ("/v1/sessions", "get"),
            ("/v1/sessions/{id}", "get"),
            ("/v1/sessions/{id}/measurements", "post"),
        ] {
            assert!(v["paths"][path][method].is_object(), "{method} {path}");
        }
        let s = &v["components"]["schemas"];
        let spec = &s["SessionSpec"]["properties"];
        let max = crate::session::MAX_ANGLE_DEG;
        for p in [
            &spec["target_deg"],
            &s["MeasurementRequest"]["properties"]["angle_deg"],
        ] {
            assert_eq!(
                (p["minimum"].as_f64(), p["maximum"].as_f64()),
                (Some(-max), Some(max))
            );
        }
        assert_eq!(spec["loaded_max_deg"]["maximum"].as_f64(), Some(max));
        assert_eq!(
            spec["max_bends"]["maximum"].as_u64(),
            Some(crate::session::MAX_BENDS as u64)
        );
        assert_eq!(
            spec["max_bends"]["default"].as_u64(),
            Some(mpc::defaults::MAX_BENDS as u64)
        );
        assert_eq!(
            spec["tolerance_deg"]["default"].as_f64(),
            Some(mpc::defaults::TOLERANCE_DEG)
        );
        for p in [
            &spec["request_id"],
            &s["MeasurementRequest"]["properties"]["request_id"],
        ] {
            assert_eq!(p["maxLength"].as_u64(), Some(MAX_REQUEST_ID as u64));
        }
        assert_eq!(s["SessionSpec"]["additionalProperties"], false);
        assert_eq!(s["MeasurementRequest"]["additionalProperties"], false);
        let limit = v["paths"]["/v1/sessions"]["get"]["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "limit")
            .unwrap();
        assert_eq!(limit["schema"]["maximum"].as_u64(), Some(MAX_PAGE as u64));
        // Every reason the closed loop gives, as it is serialised.
        let reasons: Vec<String> = [
            mpc::DoneReason::InBand,
            mpc::DoneReason::Overbent,
            mpc::DoneReason::OutOfBends,
            mpc::DoneReason::ControllerStopped,
        ]
        .iter()
        .map(|r| {
            serde_json::to_value(r)
                .unwrap()
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
        let listed: Vec<String> = s["DoneReason"]["enum"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap().to_string())
            .collect();
        assert_eq!(listed, reasons);
        assert!(v["components"]["securitySchemes"]["bearer"].is_object());
        let text = v.to_string();
        assert!(
            !text.contains("\\\\["),
            "rustdoc escapes left in the descriptions"
        );
    }
}
