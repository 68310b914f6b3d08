//! The service end to end on loopback: the robot's loop against the in-process controller,
//! crashes at moments chosen by fault injection (before and after journaling, counted, never
//! timed) and restarts, retries, the race of two requests of one session (409), a journal the
//! controller no longer reproduces (500), a group commit failing part-way, bad input and
//! authentication. Every service binds a port itself (`--addr 127.0.0.1:0`) and the test
//! reads it from the printed address; only a restart binds the same port again.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use cell::drive::{self, Client, DriveSettings, WebbingRun};
use cell::session::SessionSpec;
use mpc::select::{AnyController, Band, Models};

const TOKEN: &str = "test-token-0123456789abcdef";

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cell-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn token_file(dir: &Path) -> PathBuf {
    let p = dir.join("TOKEN");
    std::fs::write(&p, format!("{TOKEN}\n")).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    p
}

/// The default model, trained once per test run by `cell train`.
fn model() -> &'static Path {
    static M: OnceLock<PathBuf> = OnceLock::new();
    M.get_or_init(|| {
        let d = scratch("model");
        let out = d.join("model.json");
        let st = Command::new(env!("CARGO_BIN_EXE_cell"))
            .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
            .args(["train", "--out", out.to_str().unwrap()])
            .status()
            .unwrap();
        assert!(st.success());
        out
    })
}

/// Any free port: `cell serve --addr 127.0.0.1:0` binds one itself and prints it, so no
/// port is picked, released and re-bound by the test (a race with other processes).
const ANY_PORT: u16 = 0;

/// A fault to inject into a started service (see `cell::server`'s fault injection).
#[derive(Clone, Copy, Debug)]
enum Fault {
    /// Abort right after journaling the n-th measurement, before its reply.
    AfterAppend(usize),
    /// Abort after deciding the n-th measurement, before journaling it.
    BeforeAppend(usize),
    /// The n-th group commit fails part-way (rolled back).
    FailBatch(usize),
    /// Every measurement waits this many ms between its decision and its journaling.
    PauseBeforeAppend(u64),
}

impl Fault {
    fn env(self) -> (&'static str, String) {
        match self {
            Fault::AfterAppend(n) => ("CELL_FAULT_ABORT_AFTER_APPEND", n.to_string()),
            Fault::BeforeAppend(n) => ("CELL_FAULT_ABORT_BEFORE_APPEND", n.to_string()),
            Fault::FailBatch(n) => (cell::journal::FAULT_FAIL_BATCH, n.to_string()),
            Fault::PauseBeforeAppend(ms) => ("CELL_FAULT_PAUSE_BEFORE_APPEND_MS", ms.to_string()),
        }
    }
}

struct Server {
    child: Child,
    url: String,
    /// The port it bound (a restart binds it again: the robot keeps its URL).
    port: u16,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `cell serve` on `port` ([`ANY_PORT`]: one the service binds itself) with the
/// journal `db`, aborting after journaling measurement `abort_after` if given; waits until it
/// listens.
fn serve(dir: &Path, db: &Path, port: u16, abort_after: Option<usize>) -> Server {
    let faults: Vec<Fault> = abort_after.map(Fault::AfterAppend).into_iter().collect();
    serve_full(dir, db, port, &faults, &[])
}

/// [`serve`] with more `cell serve` arguments.
fn serve_with(dir: &Path, db: &Path, port: u16, fault: Option<usize>, extra: &[&str]) -> Server {
    let faults: Vec<Fault> = fault.map(Fault::AfterAppend).into_iter().collect();
    serve_full(dir, db, port, &faults, extra)
}

/// [`serve`] with any faults and arguments. A restart on a given port retries while the port
/// of its killed predecessor is being released.
fn serve_full(dir: &Path, db: &Path, port: u16, faults: &[Fault], extra: &[&str]) -> Server {
    for _ in 0..20 {
        if let Some(s) = try_serve(dir, db, port, faults, extra) {
            return s;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("cell serve did not start on port {port}");
}

fn try_serve(dir: &Path, db: &Path, port: u16, faults: &[Fault], extra: &[&str]) -> Option<Server> {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cell"));
    cmd.args([
        "serve",
        "--addr",
        &format!("127.0.0.1:{port}"),
        "--db",
        db.to_str().unwrap(),
        "--token-file",
        token_file(dir).to_str().unwrap(),
    ])
    .args(extra)
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    if !extra.contains(&"--model") {
        cmd.args(["--model", model().to_str().unwrap()]);
    }
    for f in faults {
        let (k, v) = f.env();
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    let bound = loop {
        line.clear();
        if err.read_line(&mut line).unwrap_or(0) == 0 {
            let _ = child.wait();
            return None;
        }
        if let Some(a) = line.trim().strip_prefix("cell: listening on ") {
            break a.to_string();
        }
    };
    // Keep draining its stderr so that it never blocks on a full pipe.
    std::thread::spawn(move || {
        let mut sink = String::new();
        while err.read_line(&mut sink).unwrap_or(0) > 0 {
            sink.clear();
        }
    });
    let port: u16 = bound.rsplit(':').next().unwrap().parse().unwrap();
    Some(Server {
        child,
        url: format!("http://{bound}"),
        port,
    })
}

fn settings(url: &str, webbings: usize, controller: &str, seed: u64) -> DriveSettings {
    DriveSettings {
        url: url.into(),
        token: TOKEN.into(),
        webbings,
        spec: SessionSpec {
            target_deg: 20.0,
            controller: controller.into(),
            model: None,
            tolerance_deg: 0.65,
            max_bends: 5,
            loaded_max_deg: None,
            request_id: None,
            chance: None,
        },
        noise_deg: 0.08,
        seed,
        plant: fe_plant::PlantConfig::default(),
        retry_for: Duration::from_secs(60),
    }
}

/// The robot's loop in process, on the controller directly (as bench's closed loop runs it),
/// with the same noise draws as `cell drive`.
fn in_process(s: &DriveSettings, w: usize) -> (Vec<f64>, Vec<f64>) {
    in_process_with(s, w, model())
}

/// [`in_process`] with the model in `file`.
fn in_process_with(s: &DriveSettings, w: usize, file: &Path) -> (Vec<f64>, Vec<f64>) {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let gp = cell::read_model(file).unwrap();
    let models = Models {
        gardiner: gp.gardiner,
        gp: Some(std::sync::Arc::new(gp.clone())),
        gp_history: None,
    };
    let band = Band {
        target: s.spec.target_deg.to_radians(),
        tolerance: s.spec.tolerance_deg.to_radians(),
        u_max: mpc::MpcProblem::paper().u_max,
        max_bends: s.spec.max_bends,
    };
    let mut ctl = AnyController::new(
        s.spec.controller.parse::<mpc::ControllerId>().unwrap(),
        &models,
        &band,
    )
    .unwrap();
    let noise = rand_distr::Normal::new(0.0, s.noise_deg).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed + w as u64);
    let mut plant = fe_plant::BendingPlant::new(s.plant).unwrap();
    let mut measured = vec![plant.angle().to_degrees() + noise.sample(&mut rng)];
    let mut inputs = Vec::new();
    for _ in 0..band.max_bends {
        let xm = measured.last().unwrap().to_radians();
        if (xm - band.target).abs() <= band.tolerance || xm > band.target + band.tolerance {
            break;
        }
        let (u, _) = ctl.decide(xm, &band).unwrap();
        if u == 0.0 {
            break;
        }
        let x = plant.bend(u).unwrap().x_after;
        inputs.push(u.to_degrees());
        measured.push(x.to_degrees() + noise.sample(&mut rng));
        ctl.observe(xm, u, measured.last().unwrap().to_radians())
            .unwrap();
    }
    (inputs, measured)
}

#[test]
fn a_driven_session_bends_as_the_in_process_controller() {
    let d = scratch("e2e");
    let srv = serve(&d, &d.join("cell.sqlite"), ANY_PORT, None);
    for controller in ["gp-chance-online", "gp", "secant"] {
        let s = settings(&srv.url, 2, controller, 7);
        let runs = drive::drive(&s).unwrap();
        for (w, r) in runs.iter().enumerate() {
            let (inputs, measured) = in_process(&s, w);
            assert_eq!(r.inputs_deg.len(), inputs.len(), "{controller} webbing {w}");
            for (a, b) in r.inputs_deg.iter().zip(&inputs) {
                assert!((a - b).abs() < 1e-9, "{controller} webbing {w}: {a} vs {b}");
            }
            for (a, b) in r.measured_deg.iter().zip(&measured) {
                assert!((a - b).abs() < 1e-9, "{controller} webbing {w}: {a} vs {b}");
            }
        }
    }
    // The journal holds every measurement and decision, in order.
    let c = Client::new(&srv.url, TOKEN, Duration::ZERO);
    let (status, v) = c.get("/v1/sessions/s000001").unwrap();
    assert_eq!(status, 200);
    let h = v["history"].as_array().unwrap();
    assert!(
        h.len() >= 2 && h.last().unwrap()["decision"]["done"] == true,
        "{v}"
    );
    let (status, v) = c.get("/v1/sessions?limit=4").unwrap();
    assert_eq!(status, 200);
    assert_eq!(v["sessions"].as_array().unwrap().len(), 4);
    assert_eq!(v["next"], "s000004");
    let (_, v) = c.get("/v1/sessions?after=s000004").unwrap();
    assert_eq!(v["sessions"].as_array().unwrap().len(), 2);
    assert!(v["next"].is_null());
}

fn same_runs(a: &[WebbingRun], b: &[WebbingRun]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.session, y.session);
        assert_eq!(x.inputs_deg, y.inputs_deg, "{}", x.session);
        assert_eq!(x.measured_deg, y.measured_deg, "{}", x.session);
        assert_eq!(x.reason, y.reason);
    }
}

/// Every session's journal: one measurement per bend plus the first and each `measure`
/// decision's, request ids unique.
fn journal_is_tight(url: &str, runs: &[WebbingRun]) {
    let c = Client::new(url, TOKEN, Duration::ZERO);
    for r in runs {
        let (_, v) = c.get(&format!("/v1/sessions/{}", r.session)).unwrap();
        let h = v["history"].as_array().unwrap();
        assert_eq!(h.len(), r.measured_deg.len(), "{}: {v}", r.session);
        let measures = h
            .iter()
            .filter(|e| e["decision"]["kind"] == "measure")
            .count();
        assert_eq!(
            h.len(),
            r.inputs_deg.len() + 1 + measures,
            "{}: {v}",
            r.session
        );
        let bends = h
            .iter()
            .filter(|e| e["decision"]["u_deg"].as_f64().unwrap() != 0.0)
            .count();
        assert_eq!(
            bends,
            r.inputs_deg.len(),
            "{}: no duplicate bend",
            r.session
        );
    }
}

#[test]
fn a_crash_between_journal_and_reply_changes_nothing() {
    let d = scratch("crash-reply");
    let reference = {
        let srv = serve(&d, &d.join("ref.sqlite"), ANY_PORT, None);
        drive::drive(&settings(&srv.url, 3, "gp-chance-online", 11)).unwrap()
    };
    // The service dies right after journaling its 2nd, then (restarted) its 3rd measurement,
    // each time before the reply: the robot retries the same request and gets the stored one.
    let db = d.join("cell.sqlite");
    let mut srv = serve(&d, &db, ANY_PORT, Some(2));
    let port = srv.port;
    let s = settings(&srv.url, 3, "gp-chance-online", 11);
    let robot = std::thread::spawn(move || drive::drive(&s));
    for fault in [Some(3), None] {
        let st = srv.child.wait().unwrap();
        assert!(!st.success(), "the fault aborts the service");
        srv = serve(&d, &db, port, fault);
    }
    let runs = robot.join().unwrap().unwrap();
    assert!(
        runs.iter().map(|r| r.retries).sum::<usize>() >= 2,
        "{runs:?}"
    );
    same_runs(&runs, &reference);
    journal_is_tight(&srv.url, &runs);
}

#[test]
fn crashes_at_seeded_moments_lose_no_session_and_change_no_decision() {
    // The service aborts (as under kill -9 or a power cut) at moments drawn from a seeded
    // generator: before or after journaling its n-th measurement since its (re)start, n in
    // 1..=8. 50 webbings take about 200 measurements, so every drawn fault fires while the
    // robot runs: the moments are chosen by count, not by the clock.
    use rand::{Rng, SeedableRng};
    let d = scratch("crash-seeded");
    let n = 50;
    let reference = {
        let srv = serve(&d, &d.join("ref.sqlite"), ANY_PORT, None);
        drive::drive(&settings(&srv.url, n, "gp-chance-online", 3)).unwrap()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let mut draw = || {
        let k = rng.random_range(1..=8);
        if rng.random_bool(0.5) {
            Fault::BeforeAppend(k)
        } else {
            Fault::AfterAppend(k)
        }
    };
    let db = d.join("cell.sqlite");
    let mut srv = serve_full(&d, &db, ANY_PORT, &[draw()], &[]);
    let port = srv.port;
    let s = settings(&srv.url, n, "gp-chance-online", 3);
    let robot = std::thread::spawn(move || drive::drive(&s));
    let crashes = 8;
    for i in 0..crashes {
        let st = srv.child.wait().unwrap();
        assert!(!st.success(), "crash {i}: the fault aborts the service");
        let next: Vec<Fault> = if i + 1 < crashes {
            vec![draw()]
        } else {
            vec![]
        };
        srv = serve_full(&d, &db, port, &next, &[]);
    }
    let runs = robot.join().unwrap().unwrap();
    assert!(
        runs.iter().map(|r| r.retries).sum::<usize>() >= crashes,
        "every crash costs the robot a retry"
    );
    same_runs(&runs, &reference);
    journal_is_tight(&srv.url, &runs);
    let c = Client::new(&srv.url, TOKEN, Duration::ZERO);
    let (_, v) = c.get("/v1/sessions").unwrap();
    assert_eq!(
        v["sessions"].as_array().unwrap().len(),
        n,
        "no session lost or doubled"
    );
}

#[cfg(unix)]
#[test]
fn a_session_names_a_model_of_the_models_folder() {
    let d = scratch("models-dir");
    let dir = d.join("models");
    std::fs::create_dir_all(&dir).unwrap();
    // A second model: the served one with a 10 % larger Gardiner constant, which bends
    // otherwise; and a model outside the folder, reached by a link inside it.
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model()).unwrap()).unwrap();
    let c = v["gardiner"]["c"].as_f64().unwrap();
    v["gardiner"]["c"] = serde_json::json!(1.1 * c);
    let soft = dir.join("soft-batch_7.json");
    std::fs::write(&soft, v.to_string()).unwrap();
    std::fs::copy(model(), d.join("outside.json")).unwrap();
    let _ = std::fs::remove_file(dir.join("link.json"));
    std::os::unix::fs::symlink(d.join("outside.json"), dir.join("link.json")).unwrap();
    std::fs::write(dir.join("broken.json"), "{}").unwrap();
    let db = d.join("cell.sqlite");
    let args = ["--models-dir", dir.to_str().unwrap()];
    let mut srv = serve_with(&d, &db, ANY_PORT, None, &args);
    let port = srv.port;
    // Refused before any session exists, each naming the field.
    let (u, t) = (srv.url.clone(), Some(TOKEN));
    for name in [
        "../outside.json",
        "link.json",
        "nope.json",
        ".hidden.json",
        "soft-batch_7",
        "broken.json",
        "/etc/passwd",
    ] {
        let body = format!(r#"{{"target_deg": 20, "controller": "gp", "model": "{name}"}}"#);
        let (st, v) = raw(&u, "POST", "/v1/sessions", t, Some(&body));
        assert_eq!(
            (st, v["field"].as_str()),
            (422, Some("model")),
            "{name}: {v}"
        );
    }
    // Sessions on the named model bend as the in-process controller with that model, through
    // SIGKILLs of the service (each restart rebuilds them from the journal and that model).
    let mut s = settings(&srv.url, 20, "gp-chance-online", 5);
    s.spec.model = Some("soft-batch_7.json".into());
    let s2 = s.clone();
    // Two crashes under the robot (after its 5th and, restarted, its 7th journaled
    // measurement: 20 webbings take about 80), each restart rebuilding the sessions.
    drop(srv);
    srv = serve_with(&d, &db, port, Some(5), &args);
    let robot = std::thread::spawn(move || drive::drive(&s2));
    for fault in [Some(7), None] {
        let st = srv.child.wait().unwrap();
        assert!(
            !st.success(),
            "the fault aborts the service under the robot"
        );
        srv = serve_with(&d, &db, port, fault, &args);
    }
    let runs = robot.join().unwrap().unwrap();
    let mut differs = false;
    for (w, r) in runs.iter().enumerate() {
        let (inputs, _) = in_process_with(&s, w, &soft);
        assert_eq!(r.inputs_deg.len(), inputs.len(), "webbing {w}");
        for (a, b) in r.inputs_deg.iter().zip(&inputs) {
            assert!((a - b).abs() < 1e-9, "webbing {w}: {a} vs {b}");
        }
        let (served, _) = in_process(&s, w);
        differs |= (served[0] - inputs[0]).abs() > 1e-3;
    }
    assert!(differs, "the named model must be the one bending");
    journal_is_tight(&srv.url, &runs);
}

#[test]
fn a_pre_bent_webbing_states_its_history_to_the_history_aware_model() {
    let d = scratch("history");
    let dir = d.join("models");
    std::fs::create_dir_all(&dir).unwrap();
    let hist = dir.join("history.json");
    let st = Command::new(env!("CARGO_BIN_EXE_cell"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args(["train", "--history", "--out", hist.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success());
    let gph = cell::read_model(&hist).unwrap();
    assert!(gph.history && gph.gp.dim() == 3);
    let args = ["--models-dir", dir.to_str().unwrap()];
    let srv = serve_with(&d, &d.join("cell.sqlite"), ANY_PORT, None, &args);
    let (u, t) = (srv.url.clone(), Some(TOKEN));
    // A webbing pre-bent by 14 deg, measured.
    let mut plant = fe_plant::BendingPlant::new(fe_plant::PlantConfig::default()).unwrap();
    let x0 = plant.bend(14f64.to_radians()).unwrap().x_after.to_degrees();
    let decide = |body: &str| {
        let (st, v) = raw(&u, "POST", "/v1/sessions", t, Some(body));
        assert_eq!(st, 201, "{v}");
        let path = format!("/v1/sessions/{}/measurements", v["id"].as_str().unwrap());
        let m = format!(r#"{{"angle_deg": {x0}, "request_id": "m0"}}"#);
        let (st, v) = raw(&u, "POST", &path, t, Some(&m));
        assert_eq!(st, 200, "{v}");
        v["u_deg"].as_f64().unwrap()
    };
    let told = decide(
        r#"{"target_deg": 20, "controller": "gph-chance", "model": "history.json", "loaded_max_deg": 14}"#,
    );
    let untold =
        decide(r#"{"target_deg": 20, "controller": "gph-chance", "model": "history.json"}"#);
    // The in-process controller with the same history decides the same bend.
    let models = Models {
        gardiner: gph.gardiner,
        gp: None,
        gp_history: Some(std::sync::Arc::new(gph.clone())),
    };
    let band = Band {
        target: 20f64.to_radians(),
        tolerance: 0.65f64.to_radians(),
        u_max: mpc::MpcProblem::paper().u_max,
        max_bends: 5,
    };
    let mut ctl = AnyController::new(
        "gph-chance".parse::<mpc::ControllerId>().unwrap(),
        &models,
        &band,
    )
    .unwrap();
    ctl.start_history(14f64.to_radians()).unwrap();
    let (u_in, _) = ctl.decide(x0.to_radians(), &band).unwrap();
    assert!(
        (told - u_in.to_degrees()).abs() < 1e-9,
        "{told} vs {}",
        u_in.to_degrees()
    );
    assert!(
        (told - untold).abs() > 1e-3,
        "the history must matter: {told} vs {untold}"
    );
    // A history model serves only the gph ids; a bad history is named.
    for (body, field) in [
        (
            r#"{"target_deg": 20, "controller": "gp-chance", "model": "history.json"}"#,
            "controller",
        ),
        (
            r#"{"target_deg": 20, "controller": "gph-chance", "model": "history.json", "loaded_max_deg": -3}"#,
            "loaded_max_deg",
        ),
    ] {
        let (st, v) = raw(&u, "POST", "/v1/sessions", t, Some(body));
        assert_eq!((st, v["field"].as_str()), (422, Some(field)), "{body}: {v}");
    }
}

#[test]
fn a_short_load_run_reports_what_it_measured() {
    let d = scratch("load");
    let srv = serve(&d, &d.join("cell.sqlite"), ANY_PORT, None);
    let json = d.join("load.json");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_cell"))
            .args(["load", "--url", &srv.url, "--token-file"])
            .arg(token_file(&d))
            .args(["--sessions", "3", "--seconds", "1.5", "--think-ms", "5"])
            .args(extra)
            .output()
            .unwrap()
    };
    for dist in ["exponential", "fixed"] {
        let out = run(&["--think-dist", dist, "--json", json.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(
            (r["think_dist"].as_str(), r["failed"].as_u64()),
            (Some(dist), Some(0))
        );
        let (p50, p99, max) = (
            r["p50_ms"].as_f64().unwrap(),
            r["p99_ms"].as_f64().unwrap(),
            r["max_ms"].as_f64().unwrap(),
        );
        assert!(r["decisions"].as_u64().unwrap() > 10, "{r}");
        assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{r}");
        assert!(r["completed"].as_u64().unwrap() >= 1, "{r}");
    }
    let out = run(&["--think-dist", "gaussian"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--think-dist"));
}

/// A raw request: (status, JSON body).
fn raw(
    url: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> (u16, serde_json::Value) {
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    let full = format!("{url}{path}");
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut resp = match (method, body) {
        ("GET", _) => {
            let mut r = agent.get(&full);
            if let Some(a) = &auth {
                r = r.header("Authorization", a);
            }
            r.call().unwrap()
        }
        (_, b) => {
            let mut r = agent.post(&full).header("Content-Type", "application/json");
            if let Some(a) = &auth {
                r = r.header("Authorization", a);
            }
            r.send(b.unwrap_or("")).unwrap()
        }
    };
    let status = resp.status().as_u16();
    let text = resp.body_mut().read_to_string().unwrap_or_default();
    (
        status,
        serde_json::from_str(&text).unwrap_or(serde_json::Value::String(text)),
    )
}

#[test]
fn bad_requests_get_their_status_and_name_the_field() {
    let d = scratch("bad");
    let srv = serve(&d, &d.join("cell.sqlite"), ANY_PORT, None);
    let u = srv.url.as_str();
    let t = Some(TOKEN);
    assert_eq!(raw(u, "GET", "/healthz", None, None).0, 200);
    let (s, v) = raw(u, "GET", "/openapi.json", None, None);
    assert_eq!(s, 200);
    assert!(v["openapi"].as_str().unwrap().starts_with("3."), "{v}");
    assert!(v["paths"]["/v1/sessions/{id}/measurements"]["post"].is_object());
    // Authentication.
    assert_eq!(raw(u, "GET", "/v1/sessions", None, None).0, 401);
    assert_eq!(
        raw(
            u,
            "GET",
            "/v1/sessions",
            Some("wrong-token-0123456789"),
            None
        )
        .0,
        401
    );
    let spec = r#"{"target_deg": 20, "controller": "gp-chance-online"}"#;
    assert_eq!(raw(u, "POST", "/v1/sessions", None, Some(spec)).0, 401);
    // Sessions.
    let (s, v) = raw(u, "POST", "/v1/sessions", t, Some(spec));
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    // The risk in force is journaled in full: a model file does not name its material, so
    // the batch spread is the 10 % fallback unless the session gives one.
    assert_eq!(v["session"]["chance"]["batch_spread_pct"], 10.0, "{v}");
    assert_eq!(
        v["session"]["spec"]["chance"]["batch_spread_pct"], 10.0,
        "{v}"
    );
    let given =
        r#"{"target_deg": 20, "controller": "gp-chance", "chance": {"batch_spread_pct": 14.5}}"#;
    let (s, g) = raw(u, "POST", "/v1/sessions", t, Some(given));
    assert_eq!(
        (s, &g["session"]["chance"]["batch_spread_pct"]),
        (201, &serde_json::json!(14.5)),
        "{g}"
    );
    let (_, got) = raw(
        u,
        "GET",
        &format!("/v1/sessions/{}", g["id"].as_str().unwrap()),
        t,
        None,
    );
    assert_eq!(got["chance"]["batch_spread_pct"], 14.5, "{got}");
    // A creation retried with its request id gets the same session; another spec under it
    // is 409 naming the field, and creates nothing.
    let keyed = r#"{"target_deg": 15, "controller": "gp-chance-online", "request_id": "c1"}"#;
    let (s1, v1) = raw(u, "POST", "/v1/sessions", t, Some(keyed));
    let (s2, v2) = raw(u, "POST", "/v1/sessions", t, Some(keyed));
    assert_eq!((s1, s2), (201, 201), "{v1} {v2}");
    assert_eq!(v1["id"], v2["id"]);
    assert_ne!(v1["id"].as_str(), Some(id.as_str()));
    let other = r#"{"target_deg": 16, "controller": "gp-chance-online", "request_id": "c1"}"#;
    let (s, v) = raw(u, "POST", "/v1/sessions", t, Some(other));
    assert_eq!((s, v["field"].as_str()), (409, Some("request_id")), "{v}");
    let (_, page) = raw(u, "GET", "/v1/sessions", t, None);
    assert_eq!(page["sessions"].as_array().map(Vec::len), Some(3), "{page}");
    for (body, status, field) in [
        (
            r#"{"target_deg": 20, "controller": "pid"}"#,
            422,
            "controller",
        ),
        (
            r#"{"target_deg": 20, "controller": "oracle"}"#,
            422,
            "controller",
        ),
        (
            r#"{"target_deg": 1e308, "controller": "gp"}"#,
            422,
            "target_deg",
        ),
        (
            r#"{"target_deg": 20, "controller": "gp", "max_bends": 0}"#,
            422,
            "max_bends",
        ),
        (
            r#"{"target_deg": 20, "controller": "gp", "colour": 1}"#,
            422,
            "colour",
        ),
        (r#"{"target_deg": 20}"#, 422, "controller"),
        (
            r#"{"target_deg": 20, "controller": "gp", "model": "/etc/passwd"}"#,
            422,
            "model",
        ),
    ] {
        let (s, v) = raw(u, "POST", "/v1/sessions", t, Some(body));
        assert_eq!(s, status, "{body}: {v}");
        assert_eq!(v["field"], field, "{body}: {v}");
    }
    assert_eq!(
        raw(u, "POST", "/v1/sessions", t, Some("{\"target_deg\": ")).0,
        400
    );
    assert_eq!(raw(u, "POST", "/v1/sessions", t, Some("NaN")).0, 400);
    // Measurements.
    let m = format!("/v1/sessions/{id}/measurements");
    for (body, status, field) in [
        (
            r#"{"angle_deg": 1e308, "request_id": "a"}"#,
            422,
            Some("angle_deg"),
        ),
        (
            r#"{"angle_deg": -91, "request_id": "a"}"#,
            422,
            Some("angle_deg"),
        ),
        (
            r#"{"angle_deg": 1, "request_id": ""}"#,
            422,
            Some("request_id"),
        ),
        (r#"{"angle_deg": 1}"#, 422, Some("request_id")),
        (
            r#"{"angle_deg": 1, "request_id": "a", "x": 2}"#,
            422,
            Some("x"),
        ),
        (r#"{"angle_deg": NaN, "request_id": "a"}"#, 400, None),
        (r#"{"angle_deg": 1,"#, 400, None),
        (r#"{"angle_deg": "one", "request_id": "a"}"#, 422, None),
    ] {
        let (s, v) = raw(u, "POST", &m, t, Some(body));
        assert_eq!(s, status, "{body}: {v}");
        if let Some(f) = field {
            assert_eq!(v["field"], f, "{body}: {v}");
        }
        assert!(v["error"].is_string(), "{body}: {v}");
    }
    let big = format!(
        r#"{{"angle_deg": 1, "request_id": "{}"}}"#,
        "x".repeat(20_000)
    );
    assert_eq!(raw(u, "POST", &m, t, Some(&big)).0, 413);
    assert_eq!(
        raw(
            u,
            "POST",
            "/v1/sessions/s999999/measurements",
            t,
            Some(r#"{"angle_deg": 0, "request_id": "a"}"#)
        )
        .0,
        404
    );
    assert_eq!(raw(u, "GET", "/v1/sessions/s999999", t, None).0, 404);
    assert_eq!(raw(u, "GET", "/v1/sessions?limit=0", t, None).0, 422);
    assert_eq!(raw(u, "GET", "/nowhere", None, None).0, 404);
    // Retries: the same id and body get the stored reply; another body is 409.
    let first = r#"{"angle_deg": 0.01, "request_id": "m0"}"#;
    let (s1, v1) = raw(u, "POST", &m, t, Some(first));
    let (s2, v2) = raw(u, "POST", &m, t, Some(first));
    assert_eq!((s1, s2), (200, 200));
    assert_eq!(v1, v2);
    assert!(
        v1["u_deg"].as_f64().unwrap() > 20.0 && v1["bend"] == 1,
        "{v1}"
    );
    let (s, v) = raw(
        u,
        "POST",
        &m,
        t,
        Some(r#"{"angle_deg": 0.02, "request_id": "m0"}"#),
    );
    assert_eq!(s, 409, "{v}");
    // In the band: done; a measurement after that is 409.
    let (s, v) = raw(
        u,
        "POST",
        &m,
        t,
        Some(r#"{"angle_deg": 19.9, "request_id": "m1"}"#),
    );
    assert_eq!(s, 200);
    assert_eq!(
        (
            v["done"].as_bool(),
            v["reason"].as_str(),
            v["u_deg"].as_f64()
        ),
        (Some(true), Some("in-band"), Some(0.0))
    );
    assert_eq!(
        raw(
            u,
            "POST",
            &m,
            t,
            Some(r#"{"angle_deg": 19.9, "request_id": "m2"}"#)
        )
        .0,
        409
    );
    // The session's history holds the two measurements, nothing of the refused ones.
    let (_, v) = raw(u, "GET", &format!("/v1/sessions/{id}"), t, None);
    assert_eq!(v["history"].as_array().unwrap().len(), 2, "{v}");
}

#[test]
fn the_service_refuses_to_start_with_a_readable_token_or_a_bad_config() {
    let d = scratch("start");
    let tok = token_file(&d);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tok, std::fs::Permissions::from_mode(0o644)).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_cell"))
            .args([
                "serve",
                "--addr",
                "127.0.0.1:0",
                "--token-file",
                tok.to_str().unwrap(),
                "--model",
                model().to_str().unwrap(),
                "--db",
                d.join("x.sqlite").to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains("readable by everyone"), "{e}");
    }
    let short = d.join("SHORT");
    std::fs::write(&short, "abc\n").unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&short, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let out = Command::new(env!("CARGO_BIN_EXE_cell"))
        .args(["serve", "--token-file", short.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 16"));
    let cfg = d.join("cell.toml");
    std::fs::write(&cfg, "adress = \"x\"\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cell"))
        .args(["serve", "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("adress"));
}

/// A request with extra headers and a body, no redirect followed: (status, headers, text).
fn http(
    url: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<(&str, &str)>,
) -> (u16, Vec<(String, String)>, String) {
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .max_redirects(0)
        .build()
        .into();
    let full = format!("{url}{path}");
    let mut resp = match (method, body) {
        ("GET", None) => {
            let mut r = agent.get(&full);
            for (k, v) in headers {
                r = r.header(*k, *v);
            }
            r.call().unwrap()
        }
        (_, b) => {
            let (ctype, text) = b.unwrap_or(("text/plain", ""));
            let mut r = agent.post(&full).header("Content-Type", ctype);
            for (k, v) in headers {
                r = r.header(*k, *v);
            }
            r.send(text).unwrap()
        }
    };
    let status = resp.status().as_u16();
    let hs = resp
        .headers()
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_str().unwrap_or("").to_string()))
        .collect();
    let text = resp.body_mut().read_to_string().unwrap_or_default();
    (status, hs, text)
}

#[test]
fn the_status_page_is_behind_the_token_unless_public_on_loopback() {
    let d = scratch("status-auth");
    let srv = serve(&d, &d.join("cell.sqlite"), ANY_PORT, None);
    let u = srv.url.as_str();
    let spec = r#"{"target_deg": 17.5, "controller": "secant"}"#;
    let (s, v) = raw(u, "POST", "/v1/sessions", Some(TOKEN), Some(spec));
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let m = format!("/v1/sessions/{id}/measurements");
    let (s, _) = raw(
        u,
        "POST",
        &m,
        Some(TOKEN),
        Some(r#"{"angle_deg": 3.25, "request_id": "a"}"#),
    );
    assert_eq!(s, 200);
    let shows_data = |text: &str| text.contains(&id) || text.contains("3.25");
    // Without the token: the prompt, and nothing of the sessions.
    let (s, _, text) = http(u, "GET", "/", &[], None);
    assert_eq!(s, 401);
    assert!(
        text.contains("name=\"token\"") && !shows_data(&text),
        "{text}"
    );
    let wrong_cookie = format!("{}={}", cell::status::COOKIE, "0".repeat(64));
    let (s, _, text) = http(u, "GET", "/", &[("Cookie", &wrong_cookie)], None);
    assert_eq!(s, 401);
    assert!(!shows_data(&text));
    // With the bearer token: the page.
    let bearer = format!("Bearer {TOKEN}");
    let (s, _, text) = http(u, "GET", "/", &[("Authorization", &bearer)], None);
    assert_eq!(s, 200);
    assert!(shows_data(&text), "{text}");
    // The prompt: a wrong token is 401 and sets nothing; the token sets the read-only cookie.
    let form = "application/x-www-form-urlencoded";
    let (s, hs, text) = http(
        u,
        "POST",
        "/login",
        &[],
        Some((form, "token=not-the-token")),
    );
    assert_eq!(s, 401);
    assert!(hs.iter().all(|(k, _)| k != "set-cookie") && !shows_data(&text));
    let (s, hs, _) = http(
        u,
        "POST",
        "/login",
        &[],
        Some((form, &format!("token={TOKEN}"))),
    );
    assert_eq!(s, 303);
    let set = hs
        .iter()
        .find(|(k, _)| k == "set-cookie")
        .map(|(_, v)| v.clone())
        .expect("a cookie is set");
    assert!(
        set.contains("HttpOnly") && set.contains("SameSite=Strict"),
        "{set}"
    );
    let cookie = set.split(';').next().unwrap().to_string();
    assert!(
        !cookie.contains(TOKEN),
        "the cookie is not the token: {cookie}"
    );
    let (s, _, text) = http(u, "GET", "/", &[("Cookie", &cookie)], None);
    assert_eq!(s, 200);
    assert!(shows_data(&text));
    // The cookie opens the page only, never the API.
    let (s, _, _) = http(u, "GET", "/v1/sessions", &[("Cookie", &cookie)], None);
    assert_eq!(s, 401);
    drop(srv);
    // Public on loopback; refused, before any work, anywhere else.
    let srv = serve_with(
        &d,
        &d.join("cell.sqlite"),
        ANY_PORT,
        None,
        &["--public-status"],
    );
    let (s, _, text) = http(&srv.url, "GET", "/", &[], None);
    assert_eq!(s, 200);
    assert!(shows_data(&text));
    drop(srv);
    let out = Command::new(env!("CARGO_BIN_EXE_cell"))
        .args([
            "serve",
            "--addr",
            "0.0.0.0:0",
            "--public-status",
            "--token-file",
            token_file(&d).to_str().unwrap(),
            "--model",
            model().to_str().unwrap(),
            "--db",
            d.join("public.sqlite").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("public_status") && e.contains("loopback"), "{e}");
    assert!(!d.join("public.sqlite").exists(), "refused before any work");
}

/// Creates a session of `spec` (JSON) on `url`; its id.
fn create(url: &str, spec: &str) -> String {
    let (s, v) = raw(url, "POST", "/v1/sessions", Some(TOKEN), Some(spec));
    assert_eq!(s, 201, "{v}");
    v["id"].as_str().unwrap().to_string()
}

/// Posts measurement `angle_deg` with `request_id` to session `id`: (status, reply).
fn measure(url: &str, id: &str, angle_deg: f64, request_id: &str) -> (u16, serde_json::Value) {
    let body = serde_json::json!({"angle_deg": angle_deg, "request_id": request_id}).to_string();
    raw(
        url,
        "POST",
        &format!("/v1/sessions/{id}/measurements"),
        Some(TOKEN),
        Some(&body),
    )
}

/// A session's journaled history.
fn history(url: &str, id: &str) -> Vec<serde_json::Value> {
    let (s, v) = raw(url, "GET", &format!("/v1/sessions/{id}"), Some(TOKEN), None);
    assert_eq!(s, 200, "{v}");
    v["history"].as_array().unwrap().clone()
}

const SPEC: &str = r#"{"target_deg": 20, "controller": "gp-chance-online"}"#;

#[test]
fn a_measurement_overtaken_by_another_of_its_session_is_409_and_journals_nothing() {
    // Every measurement waits 300 ms between its decision and its journaling, so a second
    // request of the same session, sent 100 ms after the first, decides the same measurement
    // number from the journal and loses the race to journal it.
    let d = scratch("race");
    let srv = serve_full(
        &d,
        &d.join("cell.sqlite"),
        ANY_PORT,
        &[Fault::PauseBeforeAppend(300)],
        &[],
    );
    let u = srv.url.clone();
    let id = create(&u, SPEC);
    assert_eq!(measure(&u, &id, 0.0, "m0").0, 200);
    let (first, second) = std::thread::scope(|sc| {
        let a = sc.spawn(|| measure(&u, &id, 12.5, "a"));
        std::thread::sleep(Duration::from_millis(100));
        let b = sc.spawn(|| measure(&u, &id, 12.6, "b"));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(first.0, 200, "{}", first.1);
    assert_eq!(second.0, 409, "{}", second.1);
    assert!(
        second.1["error"]
            .as_str()
            .unwrap()
            .contains("journaled first"),
        "{}",
        second.1
    );
    let h = history(&u, &id);
    assert_eq!(h.len(), 2, "the loser journals nothing");
    assert_eq!(h[1]["request_id"], "a");
    // Measured again (the same request id: it was never journaled), it is the next
    // measurement.
    let (s, v) = measure(&u, &id, 12.6, "b");
    assert_eq!(s, 200, "{v}");
    assert_eq!(history(&u, &id).len(), 3);
}

#[test]
fn two_robots_posting_to_one_session_at_once_get_journaled_replies_or_409() {
    let d = scratch("two-robots");
    let srv = serve(&d, &d.join("cell.sqlite"), ANY_PORT, None);
    let u = srv.url.clone();
    for round in 0..3 {
        let id = create(&u, SPEC);
        assert_eq!(measure(&u, &id, 0.0, "m0").0, 200);
        let barrier = std::sync::Barrier::new(8);
        let replies: Vec<(String, u16, serde_json::Value)> = std::thread::scope(|sc| {
            let hs: Vec<_> = (0..8)
                .map(|r| {
                    let (u, id, barrier) = (&u, &id, &barrier);
                    sc.spawn(move || {
                        let rid = format!("robot{r}");
                        barrier.wait();
                        let (s, v) = measure(u, id, 11.0 + 0.1 * r as f64, &rid);
                        (rid, s, v)
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        // Each request either was journaled, and its reply is the journaled decision of its
        // measurement, or was refused (overtaken, or the session had finished) and left no
        // trace; never an error of the service.
        let h = history(&u, &id);
        let ok: Vec<_> = replies.iter().filter(|(_, s, _)| *s == 200).collect();
        println!("round {round}: {} of 8 journaled", ok.len());
        assert!(!ok.is_empty(), "round {round}: one of them must win");
        assert_eq!(h.len(), 1 + ok.len(), "round {round}: {replies:?}");
        for (rid, s, v) in &replies {
            match s {
                200 => {
                    let e = h.iter().find(|e| e["request_id"] == *rid).unwrap();
                    assert_eq!(&e["decision"], v, "round {round} {rid}");
                }
                409 => assert!(h.iter().all(|e| e["request_id"] != *rid)),
                _ => panic!("round {round} {rid}: HTTP {s}: {v}"),
            }
        }
    }
}

#[test]
fn a_group_commit_failing_part_way_fails_every_waiting_request_and_writes_nothing() {
    // Six sessions are created one by one (six group commits); the first measurement of each
    // is then posted at once, and the writer's 7th group commit, the first that holds
    // measurements, fails after its first item.
    let d = scratch("batch-fail");
    let srv = serve_full(
        &d,
        &d.join("cell.sqlite"),
        ANY_PORT,
        &[Fault::FailBatch(7)],
        &[],
    );
    let u = srv.url.clone();
    let ids: Vec<String> = (0..6).map(|_| create(&u, SPEC)).collect();
    let barrier = std::sync::Barrier::new(ids.len());
    let first: Vec<(u16, serde_json::Value)> = std::thread::scope(|sc| {
        let hs: Vec<_> = ids
            .iter()
            .map(|id| {
                let (u, barrier) = (&u, &barrier);
                sc.spawn(move || {
                    barrier.wait();
                    measure(u, id, 0.0, "m0")
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let failed = first.iter().filter(|(s, _)| *s == 500).count();
    println!(
        "{failed} of {} first measurements in the failed group commit",
        ids.len()
    );
    assert!(failed >= 1, "{first:?}");
    for (id, (s, v)) in ids.iter().zip(&first) {
        let h = history(&u, id);
        match s {
            200 => assert_eq!(h.len(), 1, "{id}"),
            500 => {
                assert!(
                    v["error"].as_str().unwrap().contains("group commit failed"),
                    "{v}"
                );
                assert!(h.is_empty(), "{id}: a failed commit left {h:?}");
            }
            _ => panic!("{id}: HTTP {s}: {v}"),
        }
    }
    // The writer goes on: the failed requests, retried, are journaled and decide as the
    // others did (the same spec and angle).
    for (id, (s, _)) in ids.iter().zip(&first) {
        if *s == 500 {
            let (s, v) = measure(&u, id, 0.0, "m0");
            assert_eq!(s, 200, "{v}");
            assert_eq!(history(&u, id).len(), 1);
        }
    }
    let decisions: Vec<_> = ids
        .iter()
        .map(|id| history(&u, id)[0]["decision"].clone())
        .collect();
    assert!(decisions.windows(2).all(|w| w[0] == w[1]), "{decisions:?}");
}

#[test]
fn a_journal_the_controller_no_longer_reproduces_is_500_never_another_answer() {
    // A session journaled under one model, then served by another (a Gardiner constant 10 %
    // larger): the replay after the restart decides otherwise, which is an error.
    let d = scratch("replay-mismatch");
    let db = d.join("cell.sqlite");
    let srv = serve(&d, &db, ANY_PORT, None);
    let u = srv.url.clone();
    let id = create(&u, SPEC);
    assert_eq!(measure(&u, &id, 0.0, "m0").0, 200);
    let (s, v) = measure(&u, &id, 14.0, "m1");
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["done"], false, "{v}");
    let port = srv.port;
    drop(srv);
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model()).unwrap()).unwrap();
    let c = m["gardiner"]["c"].as_f64().unwrap();
    m["gardiner"]["c"] = serde_json::json!(1.1 * c);
    let other = d.join("other.json");
    std::fs::write(&other, m.to_string()).unwrap();
    let srv = serve_with(&d, &db, port, None, &["--model", other.to_str().unwrap()]);
    let (s, v) = measure(&srv.url, &id, 17.0, "m2");
    assert_eq!(s, 500, "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("no longer reproduces journaled decision"),
        "{v}"
    );
    assert_eq!(history(&srv.url, &id).len(), 2, "nothing journaled");
}

#[test]
fn a_sparse_model_trained_by_cell_train_is_served_and_bends_as_in_process() {
    let d = scratch("sparse-model");
    let file = d.join("sparse.json");
    let out = Command::new(env!("CARGO_BIN_EXE_cell"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "train",
            "--out",
            file.to_str().unwrap(),
            "--gp",
            "sparse",
            "--inducing",
            "48",
            "--gp-restarts",
            "1",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("trained the sparse GP on 238 rows, 48 inducing inputs"),
        "{e}"
    );
    let gp = cell::read_model(&file).unwrap();
    assert_eq!(gp.gp.kind(), "sparse");
    let srv = serve_with(
        &d,
        &d.join("cell.sqlite"),
        ANY_PORT,
        None,
        &["--model", file.to_str().unwrap()],
    );
    let s = settings(&srv.url, 2, "gp-chance-online", 9);
    let runs = drive::drive(&s).unwrap();
    for (w, r) in runs.iter().enumerate() {
        let (inputs, _) = in_process_with(&s, w, &file);
        assert_eq!(r.inputs_deg.len(), inputs.len(), "webbing {w}");
        for (a, b) in r.inputs_deg.iter().zip(&inputs) {
            assert!((a - b).abs() < 1e-9, "webbing {w}: {a} vs {b}");
        }
    }
    // A bad GP kind is refused by the flag.
    let out = Command::new(env!("CARGO_BIN_EXE_cell"))
        .args(["train", "--out", "x.json", "--gp", "dense"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--gp"));
}
