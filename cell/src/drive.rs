//! `cell drive`: the robot's side, played against the FE plant. For each webbing it opens a
//! session, then measures (the plant's released angle plus Gaussian noise), asks, bends by
//! the answer, and repeats until the service says done. A request that fails on the network
//! is retried with the same `request_id`, so a service restart between a measurement and its
//! reply costs no bend and changes no decision.
//!
//! The noise of webbing `w` is the stream `ChaCha8(seed + w)`, drawn once per measurement,
//! the first before any bend: the same draws as the in-process closed loop with that seed.

use std::time::Duration;

use fe_plant::{BendingPlant, PlantConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::session::{Decision, DoneReason, SessionSpec};
use crate::CellError;

/// Settings of a drive.
#[derive(Debug, Clone)]
pub struct DriveSettings {
    /// The service, e.g. `http://127.0.0.1:8750`.
    pub url: String,
    /// The bearer token.
    pub token: String,
    /// Webbings bent, one session each.
    pub webbings: usize,
    /// What each session asks for.
    pub spec: SessionSpec,
    /// Measurement noise sd \[deg\].
    pub noise_deg: f64,
    /// Seed of webbing 0's noise stream.
    pub seed: u64,
    /// The webbing's plant.
    pub plant: PlantConfig,
    /// How long to keep retrying a request that fails on the network.
    pub retry_for: Duration,
}

/// One webbing, as the robot saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WebbingRun {
    /// The session's id.
    pub session: String,
    /// Measured angles, the first before any bend \[deg\].
    pub measured_deg: Vec<f64>,
    /// The plant's true angles \[deg\].
    pub true_deg: Vec<f64>,
    /// The bends applied \[deg\].
    pub inputs_deg: Vec<f64>,
    /// Why the session finished.
    pub reason: Option<DoneReason>,
    /// Requests that were retried after a network failure.
    pub retries: usize,
}

/// A client of the service.
pub struct Client {
    agent: ureq::Agent,
    url: String,
    auth: String,
    retry_for: Duration,
}

impl Client {
    /// A client of `url` with `token`.
    pub fn new(url: &str, token: &str, retry_for: Duration) -> Self {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(30)))
            .build()
            .into();
        Self {
            agent,
            url: url.trim_end_matches('/').to_string(),
            auth: format!("Bearer {token}"),
            retry_for,
        }
    }

    /// POSTs `body` to `path`; retries network failures until `retry_for` has passed.
    /// Returns the status, the JSON reply, and the retries it took.
    pub fn post(
        &self,
        path: &str,
        body: &serde_json::Value,
    ) -> Result<(u16, serde_json::Value, usize), CellError> {
        let t0 = std::time::Instant::now();
        let mut retries = 0;
        loop {
            let r = self
                .agent
                .post(format!("{}{path}", self.url))
                .header("Authorization", &self.auth)
                .send_json(body);
            match r {
                Ok(mut resp) => {
                    let status = resp.status().as_u16();
                    let v: serde_json::Value = resp
                        .body_mut()
                        .read_json()
                        .map_err(|e| CellError::Io(format!("POST {path}: reply: {e}")))?;
                    return Ok((status, v, retries));
                }
                Err(e) => {
                    if t0.elapsed() > self.retry_for {
                        return Err(CellError::Io(format!("POST {path}: {e}")));
                    }
                    retries += 1;
                    std::thread::sleep(Duration::from_millis(50));
                }
            }
        }
    }

    /// GETs `path` (no retries).
    pub fn get(&self, path: &str) -> Result<(u16, serde_json::Value), CellError> {
        let mut resp = self
            .agent
            .get(format!("{}{path}", self.url))
            .header("Authorization", &self.auth)
            .call()
            .map_err(|e| CellError::Io(format!("GET {path}: {e}")))?;
        let status = resp.status().as_u16();
        let v = resp
            .body_mut()
            .read_json()
            .map_err(|e| CellError::Io(format!("GET {path}: reply: {e}")))?;
        Ok((status, v))
    }
}

fn expect(status: u16, want: u16, v: &serde_json::Value, what: &str) -> Result<(), CellError> {
    if status != want {
        return Err(CellError::Io(format!("{what}: HTTP {status}: {v}")));
    }
    Ok(())
}

/// Bends `s.webbings` webbings through the service.
pub fn drive(s: &DriveSettings) -> Result<Vec<WebbingRun>, CellError> {
    let client = Client::new(&s.url, &s.token, s.retry_for);
    let noise = Normal::new(0.0, s.noise_deg).map_err(|e| CellError::Field {
        field: "noise_deg",
        what: e.to_string(),
    })?;
    // A creation retried after a network failure must not open a second session: each
    // carries a request id unique to this drive.
    let nonce = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mut out = Vec::with_capacity(s.webbings);
    for w in 0..s.webbings {
        let spec = SessionSpec {
            request_id: Some(format!("drive-{nonce}-{}-{w}", std::process::id())),
            ..s.spec.clone()
        };
        let spec = serde_json::to_value(&spec).map_err(|e| CellError::Internal(e.to_string()))?;
        let (status, v, _) = client.post("/v1/sessions", &spec)?;
        expect(status, 201, &v, "POST /v1/sessions")?;
        let id = v["id"]
            .as_str()
            .ok_or_else(|| CellError::Io(format!("POST /v1/sessions: no id in {v}")))?
            .to_string();
        let mut rng = ChaCha8Rng::seed_from_u64(s.seed.wrapping_add(w as u64));
        let mut measure = |x_deg: f64| {
            if s.noise_deg > 0.0 {
                x_deg + noise.sample(&mut rng)
            } else {
                x_deg
            }
        };
        let mut plant = BendingPlant::new(s.plant)?;
        let mut run = WebbingRun {
            session: id.clone(),
            measured_deg: Vec::new(),
            true_deg: vec![plant.angle().to_degrees()],
            inputs_deg: Vec::new(),
            reason: None,
            retries: 0,
        };
        for k in 0.. {
            let m = measure(plant.angle().to_degrees());
            run.measured_deg.push(m);
            let body = serde_json::json!({ "angle_deg": m, "request_id": format!("{id}-{k}") });
            let path = format!("/v1/sessions/{id}/measurements");
            let (status, v, retries) = client.post(&path, &body)?;
            run.retries += retries;
            expect(status, 200, &v, &format!("POST {path}"))?;
            let d: Decision = serde_json::from_value(v.clone())
                .map_err(|e| CellError::Io(format!("POST {path}: {e}: {v}")))?;
            match d.kind {
                crate::api::DecisionKind::Done => {
                    run.reason = d.reason;
                    break;
                }
                // Measured again at the top of the loop, unmoved.
                crate::api::DecisionKind::Measure => continue,
                crate::api::DecisionKind::Bend => {}
            }
            let o = plant.bend(d.u_deg.to_radians())?;
            run.inputs_deg.push(d.u_deg);
            run.true_deg.push(o.x_after.to_degrees());
        }
        out.push(run);
    }
    Ok(out)
}
