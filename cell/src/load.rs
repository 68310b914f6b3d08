//! `cell load`: a bounded load test on a running service. `sessions` robots in parallel, each
//! opening a session after another for `seconds`: it measures, asks, and "bends" on a
//! stand-in plant (Gardiner's law with the model's `c` and memory, so the service, not an FE
//! solve, is what is measured) until the service says done. Reports requests per second and
//! the latency quantiles of the decisions (`POST .../measurements`).
//!
//! A robot's bend between a decision and its next measurement (the think time) is either the
//! same every time (`fixed`) or drawn from an exponential distribution with that mean
//! (`exponential`, the default), each robot starting after a uniform delay in `[0, mean)`:
//! robots of a real cell are not synchronised, while fixed think times from a common start
//! keep all of them asking within the same millisecond, a burst the service must queue.

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_distr::Distribution;
use serde::Serialize;

use crate::drive::Client;
use crate::session::SessionSpec;
use crate::CellError;

/// How a robot's think time is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ThinkDist {
    /// The mean every time, all robots starting together.
    Fixed,
    /// Exponential with that mean, each robot starting after a uniform delay below it.
    #[default]
    Exponential,
}

impl std::str::FromStr for ThinkDist {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fixed" => Ok(ThinkDist::Fixed),
            "exponential" => Ok(ThinkDist::Exponential),
            o => Err(format!(
                "unknown think-time distribution '{o}' (fixed|exponential)"
            )),
        }
    }
}

impl std::fmt::Display for ThinkDist {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ThinkDist::Fixed => "fixed",
            ThinkDist::Exponential => "exponential",
        })
    }
}

/// What a load run measured.
#[derive(Debug, Clone, Serialize)]
pub struct LoadReport {
    /// Concurrent robots.
    pub sessions: usize,
    /// Each robot's (mean) wait between a decision and its next measurement \[ms\].
    pub think_ms: f64,
    /// How the wait is drawn.
    pub think_dist: ThinkDist,
    /// Sessions completed.
    pub completed: usize,
    /// Decision requests made.
    pub decisions: usize,
    /// Wall time \[s\].
    pub wall_s: f64,
    /// Requests per second (session creations and decisions).
    pub requests_per_s: f64,
    /// Decision latency quantiles \[ms\].
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
    /// Requests that failed (not 200/201).
    pub failed: usize,
}

/// One robot's loop until `deadline`: (decision latencies [s], sessions done, requests, failures).
fn robot(
    client: &Client,
    spec: &serde_json::Value,
    c: f64,
    deadline: Instant,
    tag: usize,
    think: Duration,
    dist: ThinkDist,
) -> (Vec<f64>, usize, usize, usize) {
    let mut lat = Vec::new();
    let (mut done, mut requests, mut failed) = (0, 0, 0);
    // Seeded per robot: a run's schedule is reproducible.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x10ad ^ tag as u64);
    let mean = think.as_secs_f64();
    let exp = rand_distr::Exp::<f64>::new(1.0).ok();
    let wait = |rng: &mut rand_chacha::ChaCha8Rng| match (dist, exp) {
        (ThinkDist::Exponential, Some(e)) if mean > 0.0 => {
            // Capped at 10 means (a probability of e^-10) so a run stays bounded.
            Duration::from_secs_f64(mean * e.sample(rng).min(10.0))
        }
        _ => think,
    };
    if dist == ThinkDist::Exponential && mean > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(mean * rng.random::<f64>()));
    }
    while Instant::now() < deadline {
        requests += 1;
        let Ok((201, v, _)) = client.post("/v1/sessions", spec) else {
            failed += 1;
            continue;
        };
        let Some(id) = v["id"].as_str().map(str::to_string) else {
            failed += 1;
            continue;
        };
        let (mut x, mut loaded_max) = (0.0f64, 0.0f64);
        for k in 0..64 {
            let body = serde_json::json!({"angle_deg": x.to_degrees(), "request_id": format!("l{tag}-{k}")});
            let t = Instant::now();
            let r = client.post(&format!("/v1/sessions/{id}/measurements"), &body);
            lat.push(t.elapsed().as_secs_f64());
            requests += 1;
            let d = match r {
                Ok((200, d, _)) => d,
                other => {
                    if failed < 3 {
                        eprintln!("cell load: a decision failed: {other:?}");
                    }
                    failed += 1;
                    break;
                }
            };
            if d["done"] == true {
                done += 1;
                break;
            }
            std::thread::sleep(wait(&mut rng));
            let u = d["u_deg"].as_f64().unwrap_or(0.0).to_radians();
            if x + u > loaded_max {
                loaded_max = x + u;
                x = mpc::model::gardiner(x + u, c);
            }
        }
    }
    (lat, done, requests, failed)
}

/// Runs `sessions` robots against `url` for `seconds`.
pub fn run(
    url: &str,
    token: &str,
    spec: &SessionSpec,
    c: f64,
    sessions: usize,
    seconds: f64,
    think: Duration,
    dist: ThinkDist,
) -> Result<LoadReport, CellError> {
    if !(1..=256).contains(&sessions) {
        return Err(CellError::Field {
            field: "--sessions",
            what: format!("{sessions} must be 1..=256"),
        });
    }
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 600.0) {
        return Err(CellError::Field {
            field: "--seconds",
            what: format!("{seconds} must lie in (0, 600]"),
        });
    }
    spec.validate()?;
    let body = serde_json::to_value(spec).map_err(|e| CellError::Internal(e.to_string()))?;
    let t0 = Instant::now();
    let deadline = t0 + Duration::from_secs_f64(seconds);
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..sessions)
            .map(|i| {
                let body = &body;
                s.spawn(move || {
                    let client = Client::new(url, token, Duration::ZERO);
                    robot(&client, body, c, deadline, i, think, dist)
                })
            })
            .collect();
        handles.into_iter().filter_map(|h| h.join().ok()).collect()
    });
    let wall = t0.elapsed().as_secs_f64();
    let mut lat: Vec<f64> = results.iter().flat_map(|r| r.0.iter().copied()).collect();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if lat.is_empty() {
            f64::NAN
        } else {
            let i = ((p * lat.len() as f64).ceil() as usize).clamp(1, lat.len()) - 1;
            1e3 * lat[i]
        }
    };
    let requests: usize = results.iter().map(|r| r.2).sum();
    Ok(LoadReport {
        sessions,
        think_ms: 1e3 * think.as_secs_f64(),
        think_dist: dist,
        completed: results.iter().map(|r| r.1).sum(),
        decisions: lat.len(),
        wall_s: wall,
        requests_per_s: requests as f64 / wall,
        p50_ms: q(0.5),
        p99_ms: q(0.99),
        max_ms: lat.last().map_or(f64::NAN, |v| 1e3 * v),
        failed: results.iter().map(|r| r.3).sum(),
    })
}
