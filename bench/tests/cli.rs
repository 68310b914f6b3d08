//! The `bench` command lines: each part, the main job's files, and bad input.
use std::path::{Path, PathBuf};
use std::process::Command;

fn bench(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args(args)
        .output()
        .expect("run bench");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("bench-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn cv_prints_a_table_and_writes_its_json() {
    let d = scratch("cv");
    let json = d.join("cv.json");
    let (code, out, e) = bench(&[
        "cv",
        "--data",
        "data/triplets.csv",
        "--trials",
        "2",
        "--folds",
        "0",
        "--restarts",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("trial 2") && out.contains("mean ± sd"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = &v["rmse"];
    assert!(r["gp_rad"].as_f64().unwrap() < r["gardiner_rad"].as_f64().unwrap());
    assert_eq!(r["trials"].as_array().unwrap().len(), 2);
}

#[test]
fn cv_without_meta_takes_c_from_the_plant_flags() {
    let d = scratch("nometa");
    let csv = d.join("mine.csv");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv"),
        &csv,
    )
    .unwrap();
    let run = |extra: &[&str]| {
        let mut a = vec![
            "cv",
            "--data",
            csv.to_str().unwrap(),
            "--trials",
            "1",
            "--folds",
            "0",
            "--restarts",
            "0",
        ];
        a.extend_from_slice(extra);
        bench(&a)
    };
    let (code, out_default, e) = run(&[]);
    assert_eq!(code, 0, "{e}");
    let (code, out_thin, e) = run(&["--thickness-mm", "0.8"]);
    assert_eq!(code, 0, "{e}");
    assert!(out_default.contains("c = 0.02403"), "{out_default}");
    assert!(
        out_thin.contains("c = 0.03004"),
        "c = S L/(E t) with t = 0.8 mm: {out_thin}"
    );
}

#[test]
fn mpc_runs_the_chosen_configurations() {
    let d = scratch("mpc");
    let json = d.join("mpc.json");
    let (code, out, e) = bench(&[
        "mpc",
        "--model",
        "gardiner",
        "--qr",
        "10,1000",
        "--tail",
        "zero",
        "--runs",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("| gardiner | zero | 10 |") && out.contains("| gardiner | zero | 1000 |"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let e10 = &v["mpc"]["gardiner"]["zero"]["10"];
    assert_eq!(e10["steps_noisy"].as_array().unwrap().len(), 2);
    // Gardiner-MPC at Q/R = 10 reaches the 20-deg band in one bend on the matched plant.
    assert_eq!(e10["steps_noise_free"].as_u64(), Some(1), "{e10}");
    assert!(
        e10["final_error_deg"].as_f64().unwrap().abs() <= 0.65,
        "{e10}"
    );
}

#[test]
fn mpc_runs_controllers_by_id_on_the_matched_plant() {
    let d = scratch("mpc-ids");
    let json = d.join("ids.json");
    let (code, out, e) = bench(&[
        "mpc",
        "--controllers",
        "gp-chance,secant,oracle",
        "--runs",
        "3",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    for row in [
        "| gp-chance | 0.08 | 3 |",
        "| secant | 0 | 1 |",
        "| oracle | 0 | 1 |",
    ] {
        assert!(out.contains(row), "{row} missing in\n{out}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cells = v["controllers"]["cells"].as_array().unwrap();
    // Three controllers at the noisy level and without noise.
    assert_eq!(cells.len(), 6);
    let cell = |id: &str, noise: f64| {
        cells
            .iter()
            .find(|c| c["controller"] == id && c["noise_deg"].as_f64() == Some(noise))
            .unwrap_or_else(|| panic!("no {id} cell at {noise}"))
    };
    for c in cells {
        assert_eq!(
            (c["target_deg"].as_f64(), c["batch"].as_str()),
            (Some(20.0), Some("nominal"))
        );
    }
    let chance = cell("gp-chance", 0.0);
    let oracle = cell("oracle", 0.0);
    assert_eq!(
        (chance["success"].as_u64(), chance["overbent"].as_u64()),
        (Some(1), Some(0))
    );
    // Nobody reaches the band in fewer bends than the oracle.
    let bends = |c: &serde_json::Value| {
        c["bends_mean"]
            .as_f64()
            .unwrap_or_else(|| panic!("no bends_mean: {c}"))
    };
    assert!(bends(oracle) >= 1.0 && bends(oracle) <= bends(chance));
    assert_eq!(cell("gp-chance", 0.08)["runs"].as_u64(), Some(3));
}

#[test]
fn main_job_writes_the_report() {
    let d = scratch("all");
    let (code, out, e) = bench(&[
        "--out",
        d.to_str().unwrap(),
        "--trials",
        "1",
        "--folds",
        "2",
        "--restarts",
        "0",
        "--gp-restarts",
        "0",
        "--runs",
        "1",
        "--qr",
        "10",
        "--eval-runs",
        "1",
        "-q",
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("springback RMSE") && out.contains("GP-MPC"),
        "{out}"
    );
    // Every table: its header, at least the rows this run must produce (one trial and two
    // folds; the 238 committed samples; a 41 x 41 residual grid; 8 configurations), every row
    // as wide as the header, every number finite.
    for (f, header, min_rows) in [
        (
            "cv.csv",
            "split,index,n_train,n_test,gardiner_rad,gp_rad",
            3,
        ),
        (
            "parity.csv",
            "x_k_rad,u_k_rad,x_next_fe_rad,x_next_gardiner_rad,x_next_gp_rad",
            238,
        ),
        (
            "episodes.csv",
            "model,tail,q_over_r,run,noise_sd_deg,bend,x_true_deg",
            8,
        ),
        ("steps.csv", "model,tail,q_over_r,run,steps", 8),
        (
            "residual_grid.csv",
            "x_k_rad,u_k_rad,residual_mean_rad,residual_sd_rad",
            1681,
        ),
        (
            "eval_cells.csv",
            "controller,batch,target_deg,start,noise_deg",
            50,
        ),
        (
            "eval_runs.csv",
            "controller,batch,target_deg,start,noise_deg,run,bend",
            50,
        ),
        // Two plates per strategy on the mandible, 15 webbings each, at least one bend each.
        (
            "plate_plan.csv",
            "strategy,run,webbing,bend,target_deg,u_deg,predicted_deg,measured_deg,true_deg",
            3 * 2 * 15,
        ),
    ] {
        let mut rd = csv::Reader::from_path(d.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        let head = rd.headers().unwrap().iter().collect::<Vec<_>>().join(",");
        assert!(head.starts_with(header), "{f}: header {head}");
        let width = rd.headers().unwrap().len();
        let mut rows = 0;
        for (i, rec) in rd.records().enumerate() {
            let rec = rec.unwrap_or_else(|e| panic!("{f} record {}: {e}", i + 1));
            rows += 1;
            assert_eq!(rec.len(), width, "{f} record {}: {rec:?}", i + 1);
            for v in &rec {
                if let Ok(x) = v.parse::<f64>() {
                    assert!(x.is_finite(), "{f} record {}: {v}", i + 1);
                }
            }
        }
        assert!(rows >= min_rows, "{f}: {rows} rows");
    }
    // Every figure: a complete SVG with marks and labelled axes.
    for f in [
        "parity.svg",
        "residual.svg",
        "trajectories.svg",
        "inputs.svg",
        "increments.svg",
        "noisy_runs.svg",
        "overbend.svg",
        "success.svg",
        "bends.svg",
        "plate.svg",
    ] {
        let svg = std::fs::read_to_string(d.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(
            svg.contains("<svg") && svg.trim_end().ends_with("</svg>"),
            "{f}: not a complete SVG"
        );
        let marks = ["<path", "<polyline", "<circle", "<rect", "<line"]
            .iter()
            .map(|m| svg.matches(m).count())
            .sum::<usize>();
        assert!(marks >= 50, "{f}: {marks} marks");
        assert!(
            svg.matches("<text").count() >= 10,
            "{f}: axis labels missing"
        );
    }
    // The heatmaps: one labelled row per controller and column per batch of the evaluation,
    // a filled cell and a percentage for each pooled (controller, batch), within the grid.
    let mut rd = csv::Reader::from_path(d.join("eval_cells.csv")).unwrap();
    let (mut ctls, mut batches) = (Vec::<String>::new(), Vec::<String>::new());
    for rec in rd.records() {
        let rec = rec.unwrap();
        for (v, i) in [(&mut ctls, 0), (&mut batches, 1)] {
            if !v.iter().any(|x| x == &rec[i]) {
                v.push(rec[i].to_string());
            }
        }
    }
    for f in ["overbend.svg", "success.svg"] {
        let svg = std::fs::read_to_string(d.join(f)).unwrap();
        for name in ctls.iter().chain(&batches) {
            assert!(
                svg.contains(&format!(">\n{name}\n</text>")),
                "{f}: no label {name}"
            );
        }
        let pct = svg.matches(" %\n</text>").count();
        assert!(
            pct >= ctls.len() * batches.len(),
            "{f}: {pct} percentages for {} x {} cells",
            ctls.len(),
            batches.len()
        );
    }
    let report = std::fs::read_to_string(d.join("report.md")).unwrap();
    for section in [
        "## Headline",
        "## 1. Prediction",
        "## 2. Control",
        "## 3. Evaluation",
        "## 4. The whole plate",
        "## 5. Timings",
    ] {
        assert!(report.contains(section), "report.md lacks {section}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("results.json")).unwrap()).unwrap();
    assert!(v["rmse"]["trials"].is_array(), "rmse.trials");
    // One split of the committed data: Gardiner's RMSE is the paper's order (0.02 rad), the
    // GP's below it, the improvement their ratio.
    let rm = |k: &str| v["rmse"][k]["mean"].as_f64().or(v["rmse"][k].as_f64());
    let (g, gp, imp) = (
        rm("gardiner_rad").unwrap(),
        rm("gp_rad").unwrap(),
        rm("improvement_pct").unwrap(),
    );
    assert!((0.005..0.05).contains(&g), "Gardiner RMSE {g}");
    assert!(gp > 0.0 && gp < g, "GP RMSE {gp} vs Gardiner {g}");
    assert!(imp > 0.0 && imp < 100.0, "improvement {imp}");
    for k in [
        "fe_bend_s",
        "dataset_s",
        "gp_fit_s",
        "gp_predict_s",
        "mpc_solve_s",
        "episode_s",
    ] {
        let t = v["timings"][k].as_f64().unwrap();
        // Medians in seconds: positive, and no single operation of this run takes a minute.
        assert!(t > 0.0 && t < 60.0, "timings.{k} = {t}");
    }
    for m in ["gardiner", "gp"] {
        for t in ["zero", "hold"] {
            let e = &v["mpc"][m][t]["10"];
            assert!(
                e.get("steps_noise_free").is_some() && e["steps_noisy"].is_array(),
                "{m}/{t}"
            );
        }
    }
    // The reduced evaluation: 4 targets x (4 batches + 1 pre-bent start) x 17 controllers,
    // less the pre-bent start's 10-deg target, which it has passed.
    let cells = v["eval"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 19 * 17, "{}", v["eval"]["skipped"]);
    assert_eq!(v["eval"]["skipped"].as_array().unwrap().len(), 1);
    let md = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(md.contains("Which controller wins where") && md.contains("| free-gripper |"));
    // The plate example: the three strategies on 16 eyelets of the mandible.
    let plate = &v["plate"];
    assert_eq!(plate["curve"], "mandible");
    assert_eq!(plate["eyelets"], 16);
    let names: Vec<&str> = plate["strategies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["strategy"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["retarget", "fixed", "reversed"]);
    assert_eq!(plate["runs"].as_array().unwrap().len(), 6);
    // The re-targeting band is the eyelet tolerance over the lever from the hinge to the next
    // eyelet (a closed form of the plate's settings).
    let f = |k: &str| plate[k].as_f64().unwrap();
    let band = (f("tolerance_mm") / (f("pitch_mm") - f("hinge_mm"))).to_degrees();
    assert!(md.contains(&format!("| retarget | {band:.2} |")), "{md}");
    let svg = std::fs::read_to_string(d.join("parity.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("<circle"),
        "an SVG with points"
    );
    assert!(
        std::fs::read_dir(&d).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with('.')),
        "no temporaries left"
    );
}

#[test]
fn bad_input_exits_2_with_a_named_flag() {
    for (args, needle) in [
        (vec!["mpc", "--tail", "sideways"], "--tail"),
        (vec!["mpc", "--model", "neural"], "--model"),
        (vec!["mpc", "--model", "gph"], "--controllers gph"),
        (vec!["mpc", "--qr", "ten"], "--qr"),
        (vec!["mpc", "--noise-deg", "-1"], "--noise-deg"),
        (
            vec!["mpc", "--horizon", "1", "--control-horizon", "2"],
            "control horizon",
        ),
        (vec!["cv", "--data", "no/such.csv"], "no/such.csv"),
        (vec!["cv", "--test-fraction", "1.5"], "--test-fraction"),
        (vec!["cv", "--trials", "0", "--folds", "0"], "--trials 0"),
        (vec!["cv", "--folds", "1000"], "--folds"),
        (
            vec!["cv", "--thickness-mm", "-1"],
            "--thickness-mm: -1 is not a positive number of mm",
        ),
        (
            vec!["mpc", "--tolerance-deg", "-1"],
            "--tolerance-deg: -1 is not in (0, 10]",
        ),
        (
            vec!["mpc", "--target-deg", "-20"],
            "--target-deg: -20 is not in (0, 90]",
        ),
        (vec!["mpc", "--target-deg", "1000"], "--target-deg: 1000"),
        (
            vec!["mpc", "--qr", "1e308"],
            "--qr: 1e308 is not in (0, 1e9]",
        ),
        (vec!["mpc", "--noise-deg", "100"], "--noise-deg: 100"),
        (
            vec!["mpc", "--model", "gp,gp"],
            "--model: 'gp' is listed twice",
        ),
        (vec!["mpc", "--json", "no/such/dir/m.json"], "no/such/dir"),
        (
            vec!["mpc", "--controllers", "gp,pid"],
            "'--controllers <CONTROLLERS>': unknown controller 'pid'",
        ),
        (vec!["cv", "--json", "no/such/dir/c.json"], "no/such/dir"),
        (vec!["eval", "--batches", "nominal,S-1O%"], "S-1O%"),
        (vec!["eval", "--batches", "nominal,nominal"], "--batches"),
        (vec!["eval", "--starts", "flat,pre:abc"], "--starts"),
        (vec!["eval", "--controllers", "gp-zero-qr10,pid"], "'pid'"),
        (vec!["eval", "--targets-deg", "20,-5"], "--targets-deg"),
        (vec!["eval", "--noise-deg", "0.08,nan"], "--noise-deg"),
        (vec!["eval", "--runs", "0"], "--runs"),
        (vec!["eval", "--design", "latin"], "--design"),
        (vec!["eval", "--threads", "100000"], "--threads"),
        (vec!["eval", "--json", "no/such/dir/e.json"], "no/such/dir"),
    ] {
        let (code, _, e) = bench(&args);
        assert_eq!(code, 2, "{args:?}: {e}");
        assert!(e.contains(needle), "{args:?}: {e}");
    }
}

#[test]
fn cv_holds_triplets_from_elsewhere_to_the_format_and_the_plant_free_physics() {
    // Measured data: sequences that start bent (the first bend of each dropped), steps that
    // skip, re-measured x_k that differ slightly from the previous x_next.
    let d = scratch("outside");
    let src =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv"))
            .unwrap();
    let mut out = String::from("seq,step,x_k_rad,u_k_rad,x_next_rad\n");
    for (i, line) in src.lines().skip(1).enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        if v[1] == "0" {
            continue;
        }
        let x: f64 = v[2].parse().unwrap();
        let step: usize = v[1].parse().unwrap();
        out.push_str(&format!(
            "{},{},{},{},{}\n",
            v[0],
            2 * step,
            x + 1e-6 * ((i % 3) as f64 - 1.0),
            v[3],
            v[4]
        ));
    }
    let csv = d.join("measured.csv");
    std::fs::write(&csv, &out).unwrap();
    let (code, stdout, e) = bench(&[
        "cv",
        "--data",
        csv.to_str().unwrap(),
        "--trials",
        "1",
        "--folds",
        "0",
        "--restarts",
        "0",
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(stdout.contains("trial 1"), "{stdout}");
    // Without meta.json the Gardiner constant is DESIGN.md's default webbing's: said, not silent.
    assert!(
        e.contains("no meta.json")
            && e.contains("0.02403 rad assumed")
            && e.contains("--gardiner-c"),
        "{e}"
    );
    // Given, it is not assumed (and a c that is none is refused by name).
    let cv_c = |c: &str| {
        bench(&[
            "cv",
            "--data",
            csv.to_str().unwrap(),
            "--trials",
            "1",
            "--folds",
            "0",
            "--restarts",
            "0",
            "--gardiner-c",
            c,
        ])
    };
    let (code, _, e) = cv_c("0.024");
    assert_eq!(code, 0, "{e}");
    assert!(!e.contains("assumed"), "{e}");
    let (code, _, e) = cv_c("-1");
    assert_eq!(code, 2);
    assert!(e.contains("--gardiner-c"), "{e}");
    // The physics that needs no plant: a released angle 2.9 deg past its loaded angle is no
    // bend of any webbing, and is refused with its line (within the stated measurement
    // tolerance a noisy reading passes).
    let mut lines: Vec<String> = out.lines().map(str::to_string).collect();
    let mut v: Vec<String> = lines[5].split(',').map(str::to_string).collect();
    let (x, u): (f64, f64) = (v[2].parse().unwrap(), v[3].parse().unwrap());
    let past = |deg: f64| x + u + deg.to_radians() * u.signum();
    v[4] = format!("{}", past(2.9));
    lines[5] = v.join(",");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let (code, _, e) = cv_c("0.024");
    assert_eq!(code, 2, "{e}");
    assert!(
        e.contains("measured.csv:6:") && e.contains("released-angle-range"),
        "{e}"
    );
    v[4] = format!("{}", past(0.3));
    lines[5] = v.join(",");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let (code, _, e) = cv_c("0.024");
    assert_eq!(code, 0, "within the 0.5-deg measurement tolerance: {e}");
    let (code, _, e) = bench(&[
        "cv",
        "--data",
        csv.to_str().unwrap(),
        "--trials",
        "1",
        "--folds",
        "0",
        "--restarts",
        "0",
        "--measurement-tol-deg",
        "0.1",
    ]);
    assert_eq!(code, 2, "past a 0.1-deg tolerance: {e}");
    assert!(e.contains("measured.csv:6:"), "{e}");
    std::fs::write(&csv, &out).unwrap();
    // The format is still checked: a row out of order is named by its line.
    let mut lines: Vec<&str> = out.lines().collect();
    lines.swap(2, 3);
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let (code, _, e) = bench(&[
        "cv",
        "--data",
        csv.to_str().unwrap(),
        "--trials",
        "1",
        "--folds",
        "0",
    ]);
    assert_eq!(code, 2);
    assert!(
        e.contains("measured.csv:4:") && e.contains("ordered"),
        "{e}"
    );
}

#[test]
fn eval_runs_a_small_grid_and_writes_every_cell() {
    let d = scratch("eval");
    let json = d.join("eval.json");
    let figs = d.join("figs");
    let (code, out, e) = bench(&[
        "eval",
        "--targets-deg",
        "15",
        "--batches",
        "nominal,d+20%",
        "--starts",
        "flat",
        "--noise-deg",
        "0.08",
        "--controllers",
        "gp-zero-qr1000,secant,oracle",
        "--runs",
        "2",
        "--gp-restarts",
        "0",
        "--threads",
        "2",
        "-q",
        "--json",
        json.to_str().unwrap(),
        "--figures",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("| d+20% |") && out.contains("Per batch"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cells = v["eval"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2 * 3);
    let runs: Vec<u64> = cells.iter().map(|c| c["runs"].as_u64().unwrap()).collect();
    assert_eq!(runs, [2, 2, 1, 2, 2, 1]);
    for f in [
        "eval_cells.csv",
        "eval_runs.csv",
        "overbend.svg",
        "success.svg",
        "bends.svg",
    ] {
        assert!(figs.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(figs.join("eval_cells.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 6);
}

#[test]
fn a_closed_pipe_ends_quietly_and_a_full_disk_exits_1() {
    let run = |stdout: std::process::Stdio| {
        let out = Command::new(env!("CARGO_BIN_EXE_bench"))
            .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
            .args([
                "mpc", "--runs", "0", "--qr", "10", "--model", "gardiner", "--tail", "zero",
            ])
            .stdout(stdout)
            .stderr(std::process::Stdio::piped())
            .output()
            .expect("run bench");
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let (code, err) = run(writer.into());
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let (code, err) = run(full.into());
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("bench: error: writing to stdout"), "{err}");
}

#[test]
fn impossible_data_is_refused_before_work() {
    let d = scratch("baddata");
    // Degrees in a radian column.
    let deg = d.join("deg.csv");
    std::fs::write(
        &deg,
        "seq,step,x_k_rad,u_k_rad,x_next_rad\n0,0,0,20,16.5\n1,0,0,10,6.1\n",
    )
    .unwrap();
    let (code, _, e) = bench(&["cv", "--data", deg.to_str().unwrap()]);
    assert_eq!(code, 2, "{e}");
    assert!(
        e.contains("deg.csv:2: u_k_rad = 20 is beyond +-pi rad"),
        "{e}"
    );
    // Three rows are too few to train the control GP on.
    let few = d.join("few.csv");
    let all =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv"))
            .unwrap();
    std::fs::write(
        &few,
        all.lines().take(4).collect::<Vec<_>>().join("\n") + "\n",
    )
    .unwrap();
    let (code, _, e) = bench(&["mpc", "--data", few.to_str().unwrap(), "--runs", "1"]);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("at least 5 triplets, the data has 3"), "{e}");
}

#[test]
fn kfold_runs_alone_and_zero_noisy_runs_print_no_mean() {
    let (code, out, e) = bench(&["cv", "--trials", "0", "--folds", "3", "--restarts", "0"]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("mean ± sd (folds)") && out.contains("fold 3"),
        "{out}"
    );
    let (code, out, e) = bench(&[
        "mpc", "--runs", "0", "--qr", "10", "--model", "gardiner", "--tail", "zero",
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        !out.contains("-0.000") && out.contains("| 0/0 | - |"),
        "{out}"
    );
}

#[test]
fn config_files_layer_under_the_flags_and_print_config_reads_back() {
    let d = scratch("config");
    let (code, toml, e) = bench(&["print-config"]);
    assert_eq!(code, 0, "{e}");
    for key in [
        "[cv]",
        "[mpc]",
        "[eval]",
        "main_eval_runs = 5",
        "runs = 100",
    ] {
        assert!(toml.contains(key), "{key} in\n{toml}");
    }
    // The printed file reads back unchanged.
    let full = d.join("full.toml");
    std::fs::write(&full, &toml).unwrap();
    let (code, again, e) = bench(&["print-config", "--config", full.to_str().unwrap()]);
    assert_eq!(code, 0, "{e}");
    assert_eq!(again, toml);
    // A partial file: only the keys it names change; a flag beats the file.
    let part = d.join("part.toml");
    std::fs::write(
        &part,
        "[mpc]\nruns = 1\nmodels = [\"gardiner\"]\ntails = [\"zero\"]\nq_over_r = [10.0]\n",
    )
    .unwrap();
    let (code, out, e) = bench(&["mpc", "--config", part.to_str().unwrap()]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("bends, 1 noisy runs") && out.lines().count() == 3,
        "{out}"
    );
    let (code, out, e) = bench(&["mpc", "--config", part.to_str().unwrap(), "--runs", "2"]);
    assert_eq!(code, 0, "{e}");
    assert!(out.contains("bends, 2 noisy runs"), "{out}");
    // The eval section, and a misspelt key named.
    let ev = d.join("eval.toml");
    std::fs::write(
        &ev,
        "[eval]\ntargets_deg = [12.0]\nbatches = [\"S+10%\"]\nstarts = [\"flat\"]\nnoise_deg = [0.0]\ncontrollers = [\"secant\"]\n",
    )
    .unwrap();
    let (code, out, e) = bench(&["eval", "--config", ev.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("| S+10% |") && out.contains("| secant |"),
        "{out}"
    );
    std::fs::write(&ev, "[eval]\nrun = 3\n").unwrap();
    let (code, _, e) = bench(&["eval", "--config", ev.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(e.contains("unknown field `run`"), "{e}");
}

#[test]
fn help_opens_with_the_program_and_docs_point_inside_the_repository() {
    let (code, out, _) = bench(&["--help"]);
    assert_eq!(code, 0);
    assert!(
        out.starts_with("springback-mpc: the paper's evaluation"),
        "{out}"
    );
    // A clone has DESIGN.md, not the brief outside the repository it was written from.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    assert!(root.join("DESIGN.md").exists());
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with('.') || name == "target" {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else if [".rs", ".md", ".toml", ".py"]
                .iter()
                .any(|x| name.ends_with(x))
            {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                assert!(
                    !text.contains(&format!("..{}shared", '/')),
                    "{} cites a file outside the repository",
                    p.display()
                );
            }
        }
    }
}

/// A curve file in a scratch folder.
fn curve_file(d: &Path, name: &str, body: &str) -> String {
    let p = d.join(name);
    std::fs::write(&p, body).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn plate_bends_a_curve_from_a_file_and_writes_its_plan() {
    let d = scratch("plate");
    // A circular arc of radius 40 mm sampled every 0.1 degree, as a user would export it.
    let mut body = String::from("x_mm,y_mm\n");
    for i in 0..=1000 {
        let a = (0.1 * f64::from(i)).to_radians();
        body += &format!("{:.6},{:.6}\n", 40.0 * a.sin(), 40.0 * (1.0 - a.cos()));
    }
    let curve = curve_file(&d, "arc.csv", &body);
    let (json, plan, svg) = (
        d.join("plate.json"),
        d.join("plan.csv"),
        d.join("plate.svg"),
    );
    let (code, out, e) = bench(&[
        "plate",
        "--curve",
        &curve,
        "--controller",
        "gardiner-chance",
        "--eyelets",
        "6",
        "--runs",
        "2",
        "--json",
        json.to_str().unwrap(),
        "--plan",
        plan.to_str().unwrap(),
        "--figure",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("| retarget |") && out.contains("| fixed |"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let p = &v["plate"];
    assert_eq!(p["eyelets"], 6);
    // Every webbing of an arc of radius R turns by 2 atan(h / R) (hinge h = 4 mm), to
    // within what the chords leave: an eyelet on a chord is off the circle by up to the
    // sagitta R (1 - cos 0.05 deg) = 1.5e-5 mm, which turns the next webbing by up to that
    // over the lever h, and the chain carries each such error on (its midway hinges neither
    // damp nor grow them): at most 5 of them in 5 webbings.
    let want = 2.0 * (4.0f64 / 40.0).atan().to_degrees();
    let chord = 5.0 * (40.0 * (1.0 - 0.05f64.to_radians().cos()) / 4.0).to_degrees();
    for t in p["targets_deg"].as_array().unwrap() {
        let t = t.as_f64().unwrap();
        assert!((t - want).abs() < chord, "{t} vs {want} (chords: {chord})");
    }
    for s in p["strategies"].as_array().unwrap() {
        assert_eq!(s["runs"], 2);
        assert_eq!(s["failed"], 0);
        assert_eq!(s["overbent"], 0, "{s}");
        assert!(s["bends_total"].as_u64().unwrap() >= 2 * 5, "{s}");
    }
    let plan = std::fs::read_to_string(&plan).unwrap();
    let rows = plan.lines().count() - 1;
    let bends: u64 = p["strategies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["bends_total"].as_u64().unwrap())
        .sum();
    assert_eq!(rows as u64, bends, "one plan row per bend");
    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(svg.trim_end().ends_with("</svg>") && svg.contains("<circle"));
}

#[test]
fn bad_curves_are_refused_naming_the_line() {
    let d = scratch("plate-bad");
    let cases = [
        ("short.csv", "x_mm,y_mm\n0,0\n", "at least 2 points"),
        ("nan.csv", "x_mm,y_mm\n0,0\n1,0\n2,NaN\n", "nan.csv:4: y_mm"),
        (
            "text.csv",
            "x_mm,y_mm\n0,0\n1,zero\n",
            "text.csv:3: y_mm 'zero'",
        ),
        (
            "header.csv",
            "x,y\n0,0\n1,0\n",
            "the header must be `x_mm,y_mm`",
        ),
        (
            "cross.csv",
            "x_mm,y_mm\n0,0\n20,0\n20,10\n10,10\n10,-10\n",
            "cross.csv:5: the curve crosses itself",
        ),
        (
            "repeat.csv",
            "x_mm,y_mm\n0,0\n5,0\n5,0\n30,0\n",
            "repeat.csv:4: repeats",
        ),
        // A right-angle corner: the webbing there would have to turn about 45 deg.
        (
            "corner.csv",
            "x_mm,y_mm\n0,0\n20,0\n20,20\n",
            "corner.csv:3: webbing 2 must turn",
        ),
    ];
    for (name, body, want) in cases {
        let f = curve_file(&d, name, body);
        let (code, _, e) = bench(&["plate", "--curve", &f, "--runs", "1"]);
        assert_eq!(code, 2, "{name}: {e}");
        assert!(e.contains(want), "{name}: {e}");
    }
    // Too short for the plate asked for, and an unknown strategy or controller.
    let f = curve_file(&d, "line.csv", "x_mm,y_mm\n0,0\n30,0\n");
    let (code, _, e) = bench(&["plate", "--curve", &f, "--eyelets", "6"]);
    assert_eq!(code, 2);
    assert!(
        e.contains("too short for the plate") && e.contains("the plate has 6"),
        "{e}"
    );
    let (code, _, e) = bench(&["plate", "--curve", "arc", "--strategies", "forward"]);
    assert_eq!(code, 2);
    assert!(e.contains("--strategies") && e.contains("forward"), "{e}");
    let (code, _, e) = bench(&["plate", "--curve", "arc", "--controller", "pid"]);
    assert_eq!(code, 2);
    assert!(e.contains("--controller") && e.contains("pid"), "{e}");
    let (code, _, e) = bench(&["plate", "--curve", "no/such.csv"]);
    assert_eq!(code, 2);
    assert!(e.contains("no/such.csv"), "{e}");
}

#[test]
fn eval_on_the_solid_plant_runs_its_grid_and_says_so() {
    // Sim-to-real on the CalculiX solid (coarse mesh: the plumbing, not the numbers; the
    // README table is a finer run). Needs ccx (scripts/test installs it).
    let refused = |args: &[&str], needle: &str| {
        let mut all = vec!["eval", "-q"];
        all.extend(args);
        let (code, _, e) = bench(&all);
        assert_eq!(code, 2, "{args:?}");
        assert!(e.contains(needle), "{e}");
    };
    refused(&["--solid-mesh", "12x1x2"], "--plant solid");
    refused(&["--plant", "solid", "--controllers", "oracle"], "oracle");
    refused(&["--plant", "solid", "--batches", "fine-mesh"], "fine-mesh");
    refused(
        &["--plant", "solid", "--solid-mesh", "0x1x2"],
        "--solid-mesh",
    );
    let d = scratch("eval-solid");
    let json = d.join("eval.json");
    let (code, out, e) = bench(&[
        "eval",
        "--plant",
        "solid",
        "--solid-mesh",
        "6x1x2",
        "--targets-deg",
        "15",
        "--controllers",
        "gardiner,secant",
        "--runs",
        "1",
        "-q",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        out.contains("CalculiX solid") && out.contains("6x1x2"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["eval"]["backend"], "solid");
    let cells = v["eval"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2);
    assert!(cells
        .iter()
        .all(|c| c["batch"] == "nominal" && c["runs"] == 1));
}

#[test]
fn eval_with_fidelity_data_learns_the_other_plant_on_top_of_the_beam_model() {
    // Multi-fidelity plumbing on the beam (fast): 24 bends of a 20 %-softer plant, learned on
    // top of the nominal model, improve what the GP controller does on that plant.
    let d = scratch("fidelity");
    let mut cfg = datagen::GenerateConfig {
        samples: 24,
        seed: 5,
        threads: 1,
        ..Default::default()
    };
    cfg.plant.material.yield_stress *= 0.8;
    let out = datagen::generate::run(&cfg, None, datagen::generate::Progress::Quiet).unwrap();
    let dir = d.join("soft");
    std::fs::create_dir_all(&dir).unwrap();
    datagen::dataset::write(&dir, &out.rows, out.meta).unwrap();
    let csv = dir.join("triplets.csv");
    let run = |fidelity: bool| {
        let json = d.join(format!("eval-{fidelity}.json"));
        let mut args = vec![
            "eval",
            "--targets-deg",
            "20",
            "--batches",
            "S-20%",
            "--noise-deg",
            "0",
            "--starts",
            "flat",
            "--controllers",
            "gp-zero-qr1000",
            "--gp-restarts",
            "0",
            "-q",
            "--json",
            json.to_str().unwrap(),
        ];
        if fidelity {
            args.extend(["--fidelity-data", csv.to_str().unwrap()]);
        }
        let (code, out, e) = bench(&args);
        assert_eq!(code, 0, "{e}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (out, v["eval"].clone())
    };
    let (_, plain) = run(false);
    let (md, multi) = run(true);
    assert!(plain.get("fidelity_data").is_none());
    assert_eq!(multi["fidelity_data"][1], 24);
    assert!(md.contains("multi-fidelity"), "{md}");
    let err = |v: &serde_json::Value| v["cells"][0]["true_error_abs_mean_deg"].as_f64().unwrap();
    // The beam-trained model overbends the 20 %-softer plant (its springback is smaller);
    // learned on top of it, the soft plant's 24 bends bring the webbing into the band
    // (measured: 0.69 deg overbent against 0.09 deg inside).
    let cell = |v: &serde_json::Value, k: &str| v["cells"][0][k].as_u64().unwrap();
    assert_eq!((cell(&plain, "overbent"), cell(&plain, "success")), (1, 0));
    assert_eq!((cell(&multi, "overbent"), cell(&multi, "success")), (0, 1));
    assert!(
        err(&multi) < 0.5 * err(&plain),
        "the fidelity data must improve the final error: {} vs {}",
        err(&multi),
        err(&plain)
    );
    // Too few rows, or no GP controller to use them: refused.
    let (code, _, e) = bench(&[
        "eval",
        "--controllers",
        "secant",
        "--fidelity-data",
        csv.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 2);
    assert!(e.contains("--fidelity-data"), "{e}");
}

/// The Wilson score interval at 95 %, written out here as the independent check of the
/// report's intervals: `(p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`.
fn wilson(k: usize, n: usize) -> [f64; 2] {
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    [(c - h).max(0.0), (c + h).min(1.0)]
}

#[test]
fn eval_aggregates_are_what_eval_runs_csv_holds() {
    // Every aggregate of every cell is recomputed from the per-bend CSV the evaluation writes
    // (true and measured angles, inputs), with the definitions of DESIGN.md: overbent (a true
    // angle ever past target + tolerance), success (the true final angle within tolerance),
    // false convergence (the final measurement inside, the truth outside), bends (mean,
    // median, nearest-rank p90, histogram), reverse bends, the final error, and the Wilson
    // intervals.
    let d = scratch("eval-recompute");
    let json = d.join("eval.json");
    let figs = d.join("figs");
    let (code, _, e) = bench(&[
        "eval",
        "--targets-deg",
        "15,25",
        "--batches",
        "nominal,S-20%,t+5%",
        "--starts",
        "flat,pre:14,8.8",
        "--noise-deg",
        "0.2",
        "--controllers",
        "gp-chance,gardiner,secant,gp-zero-qr1000",
        "--runs",
        "8",
        "-q",
        "--json",
        json.to_str().unwrap(),
        "--figures",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{e}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let tol = v["eval"]["tolerance_deg"].as_f64().unwrap();
    // (controller, batch, target, start, noise) -> run -> [(x_true, x_measured, u,
    // measurements of the state, the run's end on its last state)]
    type Key = (String, String, String, String, String);
    type Bend = (f64, f64, Option<f64>, usize, String);
    let mut runs: std::collections::BTreeMap<Key, Vec<Vec<Bend>>> = Default::default();
    let mut rdr = csv::Reader::from_path(figs.join("eval_runs.csv")).unwrap();
    for rec in rdr.records() {
        let r = rec.unwrap();
        let key: Key = (
            r[0].into(),
            r[1].into(),
            r[2].into(),
            r[3].into(),
            r[4].into(),
        );
        let (run, bend): (usize, usize) = (r[5].parse().unwrap(), r[6].parse().unwrap());
        let f = |i: usize| r[i].parse::<f64>().unwrap();
        let u = (!r[9].is_empty()).then(|| f(9));
        let rs = runs.entry(key).or_default();
        if run == rs.len() {
            rs.push(Vec::new());
        }
        assert_eq!(rs[run].len(), bend, "bends in order");
        rs[run].push((f(7), f(8), u, r[11].parse().unwrap(), r[12].to_string()));
    }
    let cells = v["eval"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), runs.len(), "one cell per CSV group");
    let mut noisy_cells = 0;
    for c in cells {
        let s = |k: &str| c[k].as_str().unwrap().to_string();
        let num = |k: &str| c[k].as_f64().unwrap();
        let int = |k: &str| c[k].as_u64().unwrap() as usize;
        let fmt = |x: f64| format!("{x}");
        let key: Key = (
            s("controller"),
            s("batch"),
            fmt(num("target_deg")),
            s("start"),
            fmt(num("noise_deg")),
        );
        let rs = runs
            .get(&key)
            .unwrap_or_else(|| panic!("no runs of {key:?}"));
        let at = format!("{key:?}");
        let target = num("target_deg");
        let n = rs.len();
        noisy_cells += usize::from(n > 1);
        assert_eq!(int("runs"), n, "{at}");
        assert_eq!(
            int("plant_failed"),
            0,
            "{at}: the grid is inside the plant's range"
        );
        let last = |r: &[Bend]| r.last().unwrap().clone();
        let over = rs
            .iter()
            .filter(|r| r.iter().any(|b| b.0 > target + tol))
            .count();
        let ok = rs
            .iter()
            .filter(|r| (last(r).0 - target).abs() <= tol)
            .count();
        // Declared in the band (the run's end), truly outside.
        let false_conv = rs
            .iter()
            .filter(|r| last(r).4 == "in-band" && (last(r).0 - target).abs() > tol)
            .count();
        // Without the stopping test (one measurement a state), "in band" is the last
        // measurement within tolerance.
        for r in rs.iter().filter(|r| r.iter().all(|b| b.3 == 1)) {
            let l = last(r);
            if l.4 == "in-band" {
                assert!((l.1 - target).abs() <= tol, "{at}: {r:?}");
            }
        }
        let extra: usize = rs.iter().flatten().map(|b| b.3 - 1).sum();
        assert!(
            (num("measurements_mean") - extra as f64 / n as f64).abs() < 1e-12,
            "{at}"
        );
        assert_eq!(int("overbent"), over, "{at}");
        assert_eq!(int("success"), ok, "{at}");
        assert_eq!(int("false_converged"), false_conv, "{at}");
        let mut bends: Vec<usize> = rs
            .iter()
            .map(|r| r.iter().filter(|b| b.2.is_some()).count())
            .collect();
        let reverse: usize = rs
            .iter()
            .flatten()
            .filter(|b| b.2.is_some_and(|u| u < 0.0))
            .count();
        assert_eq!(int("reverse_bends"), reverse, "{at}");
        let mean = bends.iter().sum::<usize>() as f64 / n as f64;
        assert!((num("bends_mean") - mean).abs() < 1e-12, "{at}");
        let hist = c["bends_hist"].as_array().unwrap();
        for (k, h) in hist.iter().enumerate() {
            let want = bends.iter().filter(|b| **b == k).count();
            assert_eq!(h.as_u64().unwrap() as usize, want, "{at}: bends = {k}");
        }
        bends.sort_unstable();
        let p90 = bends[((0.9 * n as f64).ceil() as usize).max(1) - 1];
        assert_eq!(num("bends_p90"), p90 as f64, "{at}");
        let median = if n % 2 == 1 {
            bends[n / 2] as f64
        } else {
            0.5 * (bends[n / 2 - 1] + bends[n / 2]) as f64
        };
        assert_eq!(num("bends_median"), median, "{at}");
        let err = rs.iter().map(|r| (last(r).0 - target).abs()).sum::<f64>() / n as f64;
        assert!((num("true_error_abs_mean_deg") - err).abs() < 1e-9, "{at}");
        for (k, ci) in [("overbent_ci95", over), ("success_ci95", ok)] {
            let want = wilson(ci, n);
            let got = c[k].as_array().unwrap();
            for (g, w) in got.iter().zip(want) {
                assert!((g.as_f64().unwrap() - w).abs() < 1e-12, "{at} {k}");
            }
        }
    }
    assert!(noisy_cells >= 20, "{noisy_cells} cells with several runs");
    // The grid exercises both sides of each count (measured: 35 of 224 runs overbent, 5
    // falsely converged, 188 successful).
    let total = |k: &str| cells.iter().map(|c| c[k].as_u64().unwrap()).sum::<u64>();
    assert!(total("overbent") > 0 && total("false_converged") > 0);
    assert!(total("success") > 0 && total("success") < total("runs"));
}

#[test]
fn cv_fits_the_sparse_gp_on_request_and_says_which_gp_it_fitted() {
    let run = |gp: &str, extra: &[&str]| {
        let mut a = vec![
            "cv",
            "--trials",
            "1",
            "--folds",
            "0",
            "--gp-restarts",
            "0",
            "--gp",
            gp,
        ];
        a.extend(extra);
        bench(&a)
    };
    let (code, exact, e) = run("exact", &[]);
    assert_eq!(code, 0, "{e}");
    assert!(exact.starts_with("GP: exact\n"), "{exact}");
    let (code, auto, e) = run("auto", &[]);
    assert_eq!(code, 0, "{e}");
    assert!(
        auto.starts_with("GP: exact (auto: 190 training rows, sparse above 2000)"),
        "{auto}"
    );
    // With every training row inducing, the sparse fit is the exact one: the same table.
    let (code, full, e) = run("sparse", &["--inducing", "1000"]);
    assert_eq!(code, 0, "{e}");
    assert!(
        full.starts_with("GP: sparse with 1000 inducing inputs\n"),
        "{full}"
    );
    let table = |s: &str| s.lines().skip(1).map(str::to_string).collect::<Vec<_>>();
    let gp_rmse = |s: &str| -> f64 {
        let row = s.lines().find(|l| l.starts_with("| trial 1")).unwrap();
        row.split('|').nth(4).unwrap().trim().parse().unwrap()
    };
    assert!(
        (gp_rmse(&full) - gp_rmse(&exact)).abs() <= 2e-5,
        "{:?}\n{:?}",
        table(&full),
        table(&exact)
    );
    // 32 inducing inputs: an approximation, still far better than Gardiner's 0.013 rad.
    let (code, small, e) = run("sparse", &["--inducing", "32"]);
    assert_eq!(code, 0, "{e}");
    assert!(gp_rmse(&small) < 0.004, "{small}");
    let (code, _, e) = run("sparse", &["--inducing", "0"]);
    assert_eq!(code, 2);
    assert!(e.contains("--inducing"), "{e}");
    let (code, _, e) = run("dense", &[]);
    assert_eq!(code, 2);
    assert!(
        e.contains("--gp") && e.contains("exact, sparse, auto"),
        "{e}"
    );
}

#[test]
fn eval_and_plate_fit_the_gp_the_flags_name() {
    let d = scratch("gp-flags");
    let (code, out, e) = bench(&[
        "eval",
        "--targets-deg",
        "20",
        "--batches",
        "nominal",
        "--starts",
        "flat",
        "--noise-deg",
        "0",
        "--controllers",
        "gp-chance-online,gph-chance",
        "--gp",
        "sparse",
        "--inducing",
        "64",
        "--gp-restarts",
        "0",
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(
        e.contains("fitting the control GP on all data (sparse, 64 inducing inputs)")
            && e.contains("history-aware control GP on all data (sparse, 64 inducing inputs)"),
        "{e}"
    );
    assert!(out.contains("| gp-chance-online |"), "{out}");
    let (code, _, e) = bench(&[
        "plate",
        "--curve",
        "mandible",
        "--runs",
        "1",
        "--strategies",
        "retarget",
        "--plan",
        d.join("plan.csv").to_str().unwrap(),
        "--gp",
        "auto",
        "--gp-restarts",
        "0",
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(e.contains("(exact, auto on 238 rows)"), "{e}");
    let (code, _, e) = bench(&["eval", "--gp", "sparse", "--inducing", "0", "-q"]);
    assert_eq!(code, 2);
    assert!(e.contains("--inducing"), "{e}");
}

#[test]
fn a_mode_other_than_the_datasets_is_refused_naming_both() {
    let (code, out, e) = bench(&["mpc", "--mode", "in-plane", "--runs", "1"]);
    assert_ne!(code, 0);
    assert!(out.is_empty(), "{out}");
    assert!(
        e.contains("--mode in-plane") && e.contains("out-of-plane") && e.contains("datagen --mode"),
        "{e}"
    );
}
