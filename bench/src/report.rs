//! The report: `report.md`, `results.json`, CSVs and SVG figures in one folder, each file
//! written to a temporary name and renamed when complete.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mpc::Tail;
use serde_json::json;

use crate::control::ControlReport;
use crate::cv::{CvReport, SplitResult};
use crate::timing::Timings;
use crate::BenchError;

/// Writes `bytes` to `path` via a temporary file in the same folder (datagen's atomic write).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), BenchError> {
    Ok(datagen::dataset::write_atomic(path, bytes)?)
}

/// Writes the plate study's plan CSV and figure into `out`.
fn put_plate(
    out: &Path,
    p: &plate::PlateReport,
    files: &mut Vec<PathBuf>,
) -> Result<(), BenchError> {
    let csv = out.join("plate_plan.csv");
    write_atomic(&csv, p.plan_csv().as_bytes())?;
    files.push(csv);
    let svg = out.join("plate.svg");
    plate_figure(&svg, p)?;
    files.push(svg);
    Ok(())
}

/// Draws the plate study's figure into `path` (atomically).
pub fn plate_figure(path: &Path, p: &plate::PlateReport) -> Result<(), BenchError> {
    figure(path, |t| crate::plots::plate(t, p))
}

/// A deferred figure drawing into the given path.
type Drawer<'a> = Box<dyn FnOnce(&Path) -> Result<(), BenchError> + 'a>;

/// Draws a figure into a temporary file and renames it.
fn figure(
    path: &Path,
    draw: impl FnOnce(&Path) -> Result<(), BenchError>,
) -> Result<(), BenchError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("fig.svg");
    let tmp = dir.join(format!(".{name}.tmp-{}.svg", std::process::id()));
    if let Err(e) = draw(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| BenchError::Io(path.to_path_buf(), e.to_string()))
}

/// `results.json`'s `rmse` object.
pub fn rmse_json(cv: &CvReport) -> serde_json::Value {
    let kf = |f: fn(&SplitResult) -> f64| {
        crate::cv::MeanSd::of(&cv.folds.iter().map(f).collect::<Vec<_>>())
    };
    let mut v = json!({
        "gardiner_rad": cv.gardiner_rad.mean,
        "gp_rad": cv.gp_rad.mean,
        "improvement_pct": cv.improvement_pct.mean,
        "gardiner_sd_rad": cv.gardiner_rad.sd,
        "gp_sd_rad": cv.gp_rad.sd,
        "improvement_sd_pct": cv.improvement_pct.sd,
        "trials": cv.trials,
        "kfold": {
            "folds": cv.folds,
            "gardiner_rad": kf(|r| r.gardiner_rad),
            "gp_rad": kf(|r| r.gp_rad),
            "improvement_pct": kf(|r| r.improvement_pct),
        },
        "settings": cv.settings,
        "c_rad": cv.c_rad,
    });
    if let Some(h) = cv.gp_history_rad {
        v["gp_history_rad"] = json!(h.mean);
        v["gp_history_sd_rad"] = json!(h.sd);
        if let Some(f) = cv
            .folds
            .iter()
            .map(|r| r.gp_history_rad)
            .collect::<Option<Vec<f64>>>()
        {
            v["kfold"]["gp_history_rad"] = json!(crate::cv::MeanSd::of(&f));
        }
    }
    v
}

/// The headline comparison of the default experiment (first Q/R, `zero` tail, noise-free).
#[derive(Debug, Clone, PartialEq)]
pub struct Headline {
    /// GP-MPC bends to convergence.
    pub gp: Option<usize>,
    /// Gardiner-MPC bends to convergence.
    pub gardiner: Option<usize>,
    /// Q/R of the default experiment.
    pub q_over_r: f64,
    /// The sentence.
    pub text: String,
}

fn steps_txt(s: Option<usize>) -> String {
    s.map_or("not converged".into(), |n| n.to_string())
}

/// The headline of a study.
pub fn headline(rep: &ControlReport) -> Option<Headline> {
    let qr = *rep.settings.q_over_r.first()?;
    let tail = if rep.settings.tails.contains(&Tail::Zero) {
        Tail::Zero
    } else {
        *rep.settings.tails.first()?
    };
    let gp = rep.get("gp", tail, qr)?;
    let g = rep.get("gardiner", tail, qr)?;
    let (a, b) = (gp.steps_noise_free(), g.steps_noise_free());
    let text = match (a, b) {
        (Some(n), Some(m)) => format!(
            "GP-MPC needs {n} bend{}, Gardiner-MPC {m}: {} (Q/R = {qr}, {tail} tail, noise-free)",
            if n == 1 { "" } else { "s" },
            match n.cmp(&m) {
                std::cmp::Ordering::Less => format!(
                    "{:.0} % fewer bends with the GP",
                    100.0 * (m - n) as f64 / m as f64
                ),
                std::cmp::Ordering::Equal => "no saving".to_string(),
                std::cmp::Ordering::Greater => format!(
                    "the GP needs {:.0} % more bends",
                    100.0 * (n - m) as f64 / m as f64
                ),
            }
        ),
        _ => format!(
            "GP-MPC: {}, Gardiner-MPC: {} (Q/R = {qr}, {tail} tail, noise-free, at most {} bends)",
            a.map_or(
                format!("not converged ({:?})", gp.outcome_noise_free()),
                |n| format!("{n} bends")
            ),
            b.map_or(
                format!("not converged ({:?})", g.outcome_noise_free()),
                |n| format!("{n} bends")
            ),
            rep.settings.max_bends
        ),
    };
    Some(Headline {
        gp: a,
        gardiner: b,
        q_over_r: qr,
        text,
    })
}

/// Markdown table of the study's steps.
pub fn steps_table(rep: &ControlReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| model | tail | Q/R | bends, noise-free | outcome | final error [deg] | bends, {} noisy runs (sd {} deg) | converged | mean final abs error [deg] |",
        rep.settings.runs, rep.settings.noise_deg
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for r in &rep.results {
        let noisy: Vec<String> = r
            .steps_noisy
            .iter()
            .map(|v| v.map_or("-".into(), |n| n.to_string()))
            .collect();
        let conv = r.steps_noisy.iter().filter(|v| v.is_some()).count();
        let mfe = if r.final_errors_noisy_deg.is_empty() {
            "-".to_string()
        } else {
            format!(
                "{:.3}",
                r.final_errors_noisy_deg
                    .iter()
                    .map(|e| e.abs())
                    .sum::<f64>()
                    / r.final_errors_noisy_deg.len() as f64
            )
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:+.3} | {} | {}/{} | {} |",
            r.model,
            r.tail,
            r.q_over_r,
            steps_txt(r.steps_noise_free()),
            outcome_txt(r.outcome_noise_free()),
            r.final_error_deg(),
            noisy.join(" "),
            conv,
            r.steps_noisy.len(),
            mfe
        );
    }
    s
}

fn outcome_txt(o: &mpc::Outcome) -> String {
    match o {
        mpc::Outcome::Converged { steps } => format!("converged after {steps}"),
        mpc::Outcome::TargetPassed { steps } => format!("target passed after {steps}"),
        mpc::Outcome::Stalled { steps } => format!("stopped short after {steps}"),
        mpc::Outcome::MaxBends { steps } => format!("max bends ({steps})"),
        mpc::Outcome::PlantFailed { steps, reason } => {
            format!("plant failed after {steps}: {reason}")
        }
    }
}

/// Markdown table of the CV.
pub fn cv_table(cv: &CvReport) -> String {
    let mut s = String::new();
    let hist = cv.gp_history_rad.is_some();
    let _ = writeln!(
        s,
        "| split | n train / test | Gardiner RMSE [rad] | GP RMSE [rad] | improvement [%] |{}",
        if hist {
            " history-aware GP RMSE [rad] |"
        } else {
            ""
        }
    );
    let _ = writeln!(s, "|---|---|---|---|---|{}", if hist { "---|" } else { "" });
    let row = |s: &mut String, label: &str, i: usize, r: &SplitResult| {
        let _ = writeln!(
            s,
            "| {label} {} | {} / {} | {:.5} | {:.5} | {:.1} |{}",
            i + 1,
            r.n_train,
            r.n_test,
            r.gardiner_rad,
            r.gp_rad,
            r.improvement_pct,
            r.gp_history_rad
                .map_or(String::new(), |h| format!(" {h:.5} |"))
        );
    };
    for (i, r) in cv.trials.iter().enumerate() {
        row(&mut s, "trial", i, r);
    }
    let _ =
        writeln!(
        s,
        "| **mean ± sd ({})** | | **{:.5} ± {:.5}** | **{:.5} ± {:.5}** | **{:.1} ± {:.1}** |{}",
        if cv.trials.is_empty() {
            "folds"
        } else {
            "trials"
        },
        cv.gardiner_rad.mean,
        cv.gardiner_rad.sd,
        cv.gp_rad.mean,
        cv.gp_rad.sd,
        cv.improvement_pct.mean,
        cv.improvement_pct.sd,
        cv.gp_history_rad
            .map_or(String::new(), |h| format!(" **{:.5} ± {:.5}** |", h.mean, h.sd))
    );
    for (i, r) in cv.folds.iter().enumerate() {
        row(&mut s, "fold", i, r);
    }
    s
}

/// Markdown timing table.
pub fn timing_table(t: &Timings) -> String {
    let rows = [
        ("FE bend (20 deg bend + release)", t.fe_bend_s),
        ("dataset (238 triplets, all cores)", t.dataset_s),
        ("GP fit (whole dataset, configured restarts)", t.gp_fit_s),
        ("GP-enhanced prediction (one point)", t.gp_predict_s),
        ("MPC solve, GP-enhanced (P = 2, M = 1)", t.mpc_solve_s),
        ("MPC solve, Gardiner (P = 2, M = 1)", t.mpc_solve_gardiner_s),
        ("closed-loop episode, GP-MPC on the FE plant", t.episode_s),
    ];
    let mut s = String::from("| piece | median |\n|---|---|\n");
    for (name, v) in rows {
        let _ = writeln!(s, "| {name} | {} |", fmt_time(v));
    }
    s
}

/// Seconds in the unit that reads best.
pub fn fmt_time(v: f64) -> String {
    if !v.is_finite() {
        "n/a".into()
    } else if v >= 1.0 {
        format!("{v:.2} s")
    } else if v >= 1e-3 {
        format!("{:.2} ms", v * 1e3)
    } else {
        format!("{:.2} us", v * 1e6)
    }
}

/// Everything the main job produced.
pub struct Inputs<'a> {
    /// The data file.
    pub data: &'a crate::data::Data,
    /// Cross-validation.
    pub cv: &'a CvReport,
    /// Closed loops.
    pub control: &'a ControlReport,
    /// Timings.
    pub timings: &'a Timings,
    /// The control GP, for the residual maps.
    pub gp: &'a mpc::GpEnhanced,
    /// The evaluation on blind plates (the main job's reduced grid).
    pub eval: &'a crate::eval::EvalReport,
    /// The whole-plate example.
    pub plate: &'a plate::PlateReport,
    /// Wall time of the main job so far \[s\].
    pub wall_s: f64,
}

/// Writes the report into `out`; returns the files written.
pub fn write(out: &Path, r: &Inputs<'_>) -> Result<Vec<PathBuf>, BenchError> {
    std::fs::create_dir_all(out).map_err(|e| BenchError::Io(out.to_path_buf(), e.to_string()))?;
    let mut files = Vec::new();
    let mut put = |name: &str, bytes: Vec<u8>| -> Result<(), BenchError> {
        let p = out.join(name);
        write_atomic(&p, &bytes)?;
        files.push(p);
        Ok(())
    };
    // CSVs.
    let mut s = String::from(
        "split,index,n_train,n_test,gardiner_rad,gp_rad,improvement_pct,lml,gp_history_rad\n",
    );
    for (kind, v) in [("trial", &r.cv.trials), ("fold", &r.cv.folds)] {
        for (i, t) in v.iter().enumerate() {
            let _ = writeln!(
                s,
                "{kind},{},{},{},{},{},{},{},{}",
                i + 1,
                t.n_train,
                t.n_test,
                t.gardiner_rad,
                t.gp_rad,
                t.improvement_pct,
                t.lml,
                t.gp_history_rad.map_or(String::new(), |h| h.to_string())
            );
        }
    }
    put("cv.csv", s.into_bytes())?;
    let mut s = String::from("x_k_rad,u_k_rad,x_next_fe_rad,x_next_gardiner_rad,x_next_gp_rad\n");
    for (row, p) in r.data.rows.iter().zip(&r.cv.out_of_fold) {
        let _ = writeln!(s, "{},{},{},{},{}", row.x_k, row.u_k, p[0], p[1], p[2]);
    }
    put("parity.csv", s.into_bytes())?;
    let mut s =
        String::from("model,tail,q_over_r,run,noise_sd_deg,bend,x_true_deg,x_measured_deg,u_deg\n");
    for c in &r.control.results {
        let e = &c.episode;
        for k in 0..e.states.len() {
            let u = if k < e.inputs.len() {
                e.inputs[k].to_degrees().to_string()
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "{},{},{},noise-free,0,{k},{},{},{u}",
                c.model,
                c.tail,
                c.q_over_r,
                e.states[k].to_degrees(),
                e.measured[k].to_degrees()
            );
        }
    }
    put("episodes.csv", s.into_bytes())?;
    let mut s = String::from("model,tail,q_over_r,run,steps\n");
    for c in &r.control.results {
        let _ = writeln!(
            s,
            "{},{},{},noise-free,{}",
            c.model,
            c.tail,
            c.q_over_r,
            c.steps_noise_free()
                .map_or(String::new(), |n| n.to_string())
        );
        for (i, v) in c.steps_noisy.iter().enumerate() {
            let _ = writeln!(
                s,
                "{},{},{},{},{}",
                c.model,
                c.tail,
                c.q_over_r,
                i,
                v.map_or(String::new(), |n| n.to_string())
            );
        }
    }
    put("steps.csv", s.into_bytes())?;
    // The residual field.
    let (xlo, xhi) = r
        .data
        .rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t.x_k), b.max(t.x_k))
        });
    let (ulo, uhi) = r
        .data
        .rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t.u_k), b.max(t.u_k))
        });
    let n = 41;
    let xs: Vec<f64> = (0..n)
        .map(|i| xlo + (xhi - xlo) * i as f64 / (n - 1) as f64)
        .collect();
    let us: Vec<f64> = (0..n)
        .map(|i| ulo + (uhi - ulo) * i as f64 / (n - 1) as f64)
        .collect();
    let mut mean = vec![vec![0.0; n]; n];
    let mut sd = vec![vec![0.0; n]; n];
    let mut s = String::from("x_k_rad,u_k_rad,residual_mean_rad,residual_sd_rad\n");
    for (i, &x) in xs.iter().enumerate() {
        for (j, &u) in us.iter().enumerate() {
            let p = r.gp.gp.predict(&[x, u])?;
            mean[i][j] = p.mean.to_degrees();
            sd[i][j] = p.std().to_degrees();
            let _ = writeln!(s, "{x},{u},{},{}", p.mean, p.std());
        }
    }
    put("residual_grid.csv", s.into_bytes())?;
    // Figures.
    let xs_d: Vec<f64> = xs.iter().map(|v| v.to_degrees()).collect();
    let us_d: Vec<f64> = us.iter().map(|v| v.to_degrees()).collect();
    let pts: Vec<(f64, f64)> = r
        .data
        .rows
        .iter()
        .map(|t| (t.x_k.to_degrees(), t.u_k.to_degrees()))
        .collect();
    let figs: [(&str, Drawer<'_>); 4] = [
        (
            "parity.svg",
            Box::new(|p| crate::plots::parity(p, &r.cv.out_of_fold)),
        ),
        (
            "residual.svg",
            Box::new(|p| {
                crate::plots::residual_maps(
                    p,
                    &[
                        crate::plots::Field {
                            title: "GP residual mean",
                            xs: &xs_d,
                            us: &us_d,
                            values: &mean,
                        },
                        crate::plots::Field {
                            title: "GP residual sd",
                            xs: &xs_d,
                            us: &us_d,
                            values: &sd,
                        },
                    ],
                    &pts,
                )
            }),
        ),
        (
            "trajectories.svg",
            Box::new(|p| crate::plots::episodes(p, r.control, false)),
        ),
        (
            "inputs.svg",
            Box::new(|p| crate::plots::episodes(p, r.control, true)),
        ),
    ];
    for (name, draw) in figs {
        let p = out.join(name);
        figure(&p, draw)?;
        files.push(p);
    }
    let p = out.join("increments.svg");
    figure(&p, |t| crate::plots::increments(t, &r.data.rows, r.data.c))?;
    files.push(p);
    // Fig. 11: the paper's configuration (GP, Q/R = 10, zero tail) when it ran.
    let fig11 = r
        .control
        .results
        .iter()
        .find(|c| c.model == "gp" && c.tail == Tail::Zero && c.q_over_r == 10.0)
        .or_else(|| r.control.results.iter().find(|c| c.model == "gp"));
    if let Some(c) = fig11.filter(|c| !c.noisy.is_empty()) {
        let p = out.join("noisy_runs.svg");
        let title = format!(
            "{} noisy GP-MPC runs ({} tail, Q/R = {}, sd {} deg)",
            c.noisy.len(),
            c.tail,
            c.q_over_r,
            r.control.settings.noise_deg
        );
        figure(&p, |t| {
            crate::plots::noisy_runs(
                t,
                &title,
                &c.noisy,
                r.control.settings.target_deg,
                r.control.settings.tolerance_deg,
            )
        })?;
        files.push(p);
    }
    files.extend(write_eval_files(out, r.eval)?);
    put_plate(out, r.plate, &mut files)?;
    // results.json
    let head = headline(r.control);
    let results = json!({
        "rmse": rmse_json(r.cv),
        "mpc": r.control.to_json(),
        "headline": head.as_ref().map(|h| json!({"gp_steps": h.gp, "gardiner_steps": h.gardiner, "q_over_r": h.q_over_r, "text": h.text})),
        "timings": r.timings,
        "eval": r.eval.to_json(),
        "plate": r.plate.to_json(),
        "settings": {
            "data": r.data.path.display().to_string(),
            "data_sha256": r.data.sha256,
            "rows": r.data.rows.len(),
            "c_rad": r.data.c,
            "c_source": r.data.c_source,
            "plant": r.data.plant,
            "cv": r.cv.settings,
            "control": r.control.settings,
            "gp_kernel": r.gp.gp.kernel(),
            "gp_lml": r.gp.gp.log_marginal_likelihood(),
        },
        "versions": {"springback-mpc": env!("CARGO_PKG_VERSION")},
        "wall_time_s": r.wall_s,
    });
    let text = serde_json::to_string_pretty(&results)
        .map_err(|e| BenchError::Io(out.join("results.json"), e.to_string()))?
        + "\n";
    write_atomic(&out.join("results.json"), text.as_bytes())?;
    files.push(out.join("results.json"));
    // report.md
    let mut md = String::new();
    let _ = writeln!(md, "# springback-mpc: evaluation report\n");
    let _ = writeln!(
        md,
        "Data: `{}` ({} triplets, SHA-256 `{}`); Gardiner c = {:.5} rad ({:.3} deg) from {}.\n",
        r.data.path.display(),
        r.data.rows.len(),
        r.data.sha256.as_deref().unwrap_or("n/a"),
        r.data.c,
        r.data.c.to_degrees(),
        r.data.c_source
    );
    let _ = writeln!(md, "## Headline\n");
    if let Some(h) = &head {
        let _ = writeln!(md, "**{}.**\n", h.text);
    }
    let _ = writeln!(md, "| quantity | paper | measured here |\n|---|---|---|");
    let _ = writeln!(
        md,
        "| springback RMSE, Gardiner | 0.020 rad | {:.4} ± {:.4} rad |",
        r.cv.gardiner_rad.mean, r.cv.gardiner_rad.sd
    );
    let _ = writeln!(
        md,
        "| springback RMSE, Gardiner + GP | 0.007 rad | {:.4} ± {:.4} rad |",
        r.cv.gp_rad.mean, r.cv.gp_rad.sd
    );
    let _ = writeln!(
        md,
        "| RMSE improvement | 63.6 % | {:.1} ± {:.1} % |",
        r.cv.improvement_pct.mean, r.cv.improvement_pct.sd
    );
    if let Some(h) = r.cv.gp_history_rad {
        let _ = writeln!(
            md,
            "| springback RMSE, Gardiner + history-aware GP (`gph`) | (not in the paper) | {:.4} ± {:.4} rad |",
            h.mean, h.sd
        );
    }
    if let Some(h) = &head {
        let _ = writeln!(
            md,
            "| bends to 20 ± 0.65 deg, GP-MPC | 3 | {} |",
            steps_txt(h.gp)
        );
        let _ = writeln!(
            md,
            "| bends to 20 ± 0.65 deg, Gardiner-MPC | 5 | {} |",
            steps_txt(h.gardiner)
        );
    }
    let _ = writeln!(
        md,
        "\nThe numbers are what this plant and these settings give; nothing is tuned to the paper's. \
         The FE plant is a 2-D corotational beam of the default webbing in the `pivot` gripper, whose \
         springback differs from Gardiner's by the axial compression of the pivot kinematics (DESIGN.md), \
         not the paper's 3-D solid model, so the size of the Gardiner error, and with it what the GP can \
         gain, differ from the paper's.\n"
    );
    let _ = writeln!(md, "## 1. Prediction: Gardiner vs Gardiner + GP\n");
    let _ = writeln!(
        md,
        "{} random {:.0}/{:.0} splits (seed {}) and {}-fold; GP: constant x RBF + white noise, ML with {} restarts.\n",
        r.cv.settings.trials,
        100.0 * (1.0 - r.cv.settings.test_fraction),
        100.0 * r.cv.settings.test_fraction,
        r.cv.settings.seed,
        r.cv.settings.folds,
        r.cv.settings.restarts
    );
    md.push_str(&cv_table(r.cv));
    let _ = writeln!(md, "\nFigures: `parity.svg` (out-of-fold predictions), `residual.svg` (the GP residual over (x, u) with its sd, trained on all data).\n");
    let _ = writeln!(md, "## 2. Control: closed loops on the FE plant\n");
    let s = &r.control.settings;
    let _ = writeln!(
        md,
        "Target {} ± {} deg, at most {} bends, P = {}, M = {}, R = 1, Q = Qf = Q/R, fresh virgin webbing per run; noisy runs: sd {} deg, seeds {}..{}.\n",
        s.target_deg, s.tolerance_deg, s.max_bends, s.horizon, s.control_horizon, s.noise_deg, s.seed, s.seed + s.runs as u64 - 1
    );
    md.push_str(&steps_table(r.control));
    let _ = writeln!(md, "\nFigures: `trajectories.svg`, `inputs.svg` (noise-free episodes). Data: `episodes.csv`, `steps.csv`.\n");
    let _ = writeln!(md, "Figures: `noisy_runs.svg` (the paper's Fig. 11: the noisy GP-MPC runs, mean ± sd per bend), `increments.svg` (the paper's Fig. 7: the data's `x[k+1] - x[k]` against `u[k]` with Gardiner's curve).\n");
    let _ = writeln!(
        md,
        "## 3. Evaluation on plates the model has not seen (reduced grid)\n"
    );
    let _ = writeln!(
        md,
        "The controllers keep the model trained on this dataset (its c and GP) while the plant changes. This is the main job's reduced grid: targets 10, 20, 30, 35 deg; batches nominal, S-20%, S+20%, free-gripper; starts flat and pre:14,8.8; noise 0.08 deg; {} runs per cell. The full grid: `cargo run --release -p bench -- eval --json eval.json --figures eval/`.\n",
        r.eval.runs_per_cell
    );
    md.push_str(&eval_markdown(r.eval));
    let _ = writeln!(md, "\nFigures: `overbend.svg` and `success.svg` (overbend and success probability per controller and batch, heatmaps with Wilson 95 % intervals), `bends.svg` (how runs end). Data: `eval_cells.csv`, `eval_runs.csv`.\n");
    let _ = writeln!(md, "## 4. The whole plate\n");
    let _ = writeln!(
        md,
        "A plate bent webbing by webbing to a contour: the planner places the eyelets on the curve, bends from eyelet 0 outward and re-targets the webbings not yet bent from the angles it measured (`retarget`); compared with every webbing bent to its original target (`fixed`) and with the reversed order (`reversed`). The main job's example; the study: `cargo run --release -p bench -- plate --curve mandible --runs 20`.\n"
    );
    md.push_str(&plate_table(r.plate));
    let _ = writeln!(md, "\nFigure: `plate.svg` (the curve, the flat plate, the bent plates, each eyelet's distance to the curve). Data: `plate_plan.csv` (every bend, as a robot follows it).\n");
    let _ = writeln!(md, "## 5. Timings\n");
    md.push_str(&timing_table(r.timings));
    let _ = writeln!(md, "\nMain job wall time: {:.1} s.", r.wall_s);
    write_atomic(&out.join("report.md"), md.as_bytes())?;
    files.push(out.join("report.md"));
    Ok(files)
}

/// Refuses output paths that cannot be written before any work: a file's folder must exist
/// and the path must not be a folder; a figures folder must be creatable.
pub fn check_output_paths(json: Option<&Path>, dir: Option<&Path>) -> Result<(), BenchError> {
    if let Some(p) = json {
        if p.is_dir() {
            return Err(BenchError::Io(
                p.to_path_buf(),
                "--json names a folder, not a file".into(),
            ));
        }
        let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(d) = parent {
            if !d.is_dir() {
                return Err(BenchError::Io(
                    p.to_path_buf(),
                    format!("--json: the folder {} does not exist", d.display()),
                ));
            }
        }
    }
    if let Some(d) = dir {
        if d.exists() && !d.is_dir() {
            return Err(BenchError::Io(
                d.to_path_buf(),
                "--figures names a file, not a folder".into(),
            ));
        }
    }
    Ok(())
}

fn pct_ci(k: usize, n: usize) -> String {
    if n == 0 {
        return "-".into();
    }
    let [lo, hi] = crate::eval::wilson95(k, n);
    format!(
        "{:.0} [{:.0}-{:.0}]",
        100.0 * k as f64 / n as f64,
        100.0 * lo,
        100.0 * hi
    )
}

/// One pooled table: rows are controllers, columns the groups, entries `cell(pooled)`.
fn pooled_table(
    e: &crate::eval::EvalReport,
    keep: impl Fn(&crate::eval::Cell) -> bool,
    group: impl Fn(&crate::eval::Cell) -> String,
    head: &str,
    cell: impl Fn(&crate::eval::Pooled) -> String,
) -> String {
    let (groups, pooled) = e.pool(keep, group);
    let mut s = String::new();
    if groups.is_empty() {
        let _ = writeln!(s, "(no cells)");
        return s;
    }
    let _ = writeln!(s, "| {head} | {} |", groups.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(groups.len()));
    for c in e.controllers() {
        let row: Vec<String> = groups
            .iter()
            .map(|g| {
                pooled
                    .get(&(c.clone(), g.clone()))
                    .map_or("-".into(), &cell)
            })
            .collect();
        let _ = writeln!(s, "| {c} | {} |", row.join(" | "));
    }
    s
}

/// The per-controller table of `bench mpc --controllers`: one row per controller and noise
/// level, with success and overbend rates and their Wilson 95 % intervals,
/// the bends taken and the mean true final error.
pub fn controllers_table(e: &crate::eval::EvalReport) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "| controller | noise sd [deg] | runs | success % [95 % CI] | overbent % [95 % CI] | bends mean | median | p90 | stalled | mean abs true error [deg] | solve [us] |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for c in &e.cells {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.2} | {} | {} | {} | {:.3} | {:.0} |",
            c.controller,
            c.noise_deg,
            c.runs,
            pct_ci(c.success, c.runs),
            pct_ci(c.overbent, c.runs),
            c.bends_mean,
            c.bends_median,
            c.bends_p90,
            c.stalled,
            c.true_error_abs_mean_deg,
            c.solve_us_mean
        );
    }
    md
}

/// The evaluation's pooled tables (markdown), as `bench eval` prints them and report.md
/// holds them. Intervals are Wilson 95 % over the pooled runs.
pub fn eval_markdown(e: &crate::eval::EvalReport) -> String {
    let mut md = String::new();
    let core_condition =
        |c: &crate::eval::Cell| c.start == e.core_start && c.noise_deg == e.core_noise_deg;
    let runs: usize = e.cells.iter().map(|c| c.runs).sum();
    if let Some(mesh) = &e.solid_mesh {
        let _ = writeln!(
            md,
            "Plant: the CalculiX solid (C3D20R, mesh {mesh}); the controllers keep their beam-trained models (sim-to-real).\n"
        );
    }
    if let Some((path, rows)) = &e.fidelity_data {
        let _ = writeln!(
            md,
            "Model of the GP controllers: multi-fidelity, the beam-trained model plus a GP on the residuals of {rows} bends of `{path}`.\n"
        );
    }
    let _ = writeln!(
        md,
        "Design `{}`, {} cells, {} runs ({} per noisy cell, noise-free cells and the oracle run once), tolerance {} deg, seed {}, {:.1} s. Core condition: start `{}`, noise {} deg.\n",
        serde_json::to_value(e.design).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default(),
        e.cells.len(),
        runs,
        e.runs_per_cell,
        e.tolerance_deg,
        e.seed,
        e.wall_s,
        e.core_start,
        e.core_noise_deg
    );
    let entry = |p: &crate::eval::Pooled| {
        format!(
            "{} · {} · {:.2}",
            pct_ci(p.overbent, p.runs),
            pct_ci(p.success, p.runs),
            p.bends_mean()
        )
    };
    let _ = writeln!(
        md,
        "Each entry: overbent % [95 % CI] · success % [95 % CI] · mean bends.\n"
    );
    let _ = writeln!(
        md,
        "**Per batch** (core start and noise, targets up to {} deg pooled):\n",
        crate::eval::INTERPOLATION_LIMIT_DEG
    );
    md.push_str(&pooled_table(
        e,
        |c| e.is_core(c),
        |c| c.batch.clone(),
        "controller \\ batch",
        entry,
    ));
    let _ = writeln!(
        md,
        "\n**Per target** (core start and noise, every batch pooled; targets above {} deg are extrapolation):\n",
        crate::eval::INTERPOLATION_LIMIT_DEG
    );
    md.push_str(&pooled_table(
        e,
        |c| core_condition(c),
        |c| {
            if c.extrapolation {
                format!("{} (extrapolation)", c.target_deg)
            } else {
                format!("{}", c.target_deg)
            }
        },
        "controller \\ target [deg]",
        entry,
    ));
    let first_batch = e.batches.first().cloned().unwrap_or_default();
    let _ = writeln!(
        md,
        "\n**Per start** (batch `{first_batch}`, core noise, targets up to {} deg pooled; a start already at or past a target's band leaves that target out):\n",
        crate::eval::INTERPOLATION_LIMIT_DEG
    );
    md.push_str(&pooled_table(
        e,
        |c| c.batch == first_batch && c.noise_deg == e.core_noise_deg && !c.extrapolation,
        |c| c.start.clone(),
        "controller \\ start",
        entry,
    ));
    let _ = writeln!(
        md,
        "\n**Per noise level** (batch `{first_batch}`, core start, targets up to {} deg pooled):\n",
        crate::eval::INTERPOLATION_LIMIT_DEG
    );
    md.push_str(&pooled_table(
        e,
        |c| c.batch == first_batch && c.start == e.core_start && !c.extrapolation,
        |c| format!("sd {} deg", c.noise_deg),
        "controller \\ noise",
        entry,
    ));
    let _ = writeln!(
        md,
        "\n**Other failure modes** (every cell pooled): false convergence (measured in the band, truly outside), stalls, plant failures, reverse bends.\n"
    );
    let _ = writeln!(
        md,
        "| controller | runs | false converged | stalled | plant failed | reverse bends | mean plastic work [mJ] | mean permanent rotation [deg] | solve [us] |\n|---|---|---|---|---|---|---|---|---|"
    );
    for c in e.controllers() {
        let cells: Vec<&crate::eval::Cell> = e.cells.iter().filter(|x| x.controller == c).collect();
        let n: usize = cells.iter().map(|x| x.runs).sum();
        let sum = |f: fn(&crate::eval::Cell) -> usize| cells.iter().map(|x| f(x)).sum::<usize>();
        let w = |f: fn(&crate::eval::Cell) -> f64| {
            let (a, b) = cells
                .iter()
                .filter(|x| f(x).is_finite())
                .fold((0.0, 0usize), |(a, b), x| {
                    (a + f(x) * x.runs as f64, b + x.runs)
                });
            a / b.max(1) as f64
        };
        let _ = writeln!(
            md,
            "| {c} | {n} | {} | {} | {} | {} | {:.2} | {:.2} | {:.1} |",
            sum(|x| x.false_converged),
            sum(|x| x.stalled),
            sum(|x| x.plant_failed),
            sum(|x| x.reverse_bends),
            w(|x| x.plastic_work_mean_mj),
            w(|x| x.plastic_rotation_mean_deg),
            w(|x| x.solve_us_mean)
        );
    }
    md.push_str(&eval_winners(e));
    if !e.skipped.is_empty() {
        let _ = writeln!(md, "\nConditions without runs: {}.", e.skipped.len());
        for k in &e.skipped {
            let _ = writeln!(
                md,
                "- `{}`, `{}`, target {} deg: {}",
                k.batch, k.start, k.target_deg, k.reason
            );
        }
    }
    md
}

/// Per batch (core start and noise, in-range targets): the controller with the fewest
/// overbent runs, then the most successes, then the fewest bends, oracle excluded; "no clear
/// winner" when the runner-up's overbent and success intervals overlap the winner's.
fn eval_winners(e: &crate::eval::EvalReport) -> String {
    let (groups, pooled) = e.pool(|c| e.is_core(c), |c| c.batch.clone());
    let mut s = String::from(
        "\n**Which controller wins where** (per batch: fewest overbent, then most successes, then fewest bends; the oracle is the bound, not a contender):\n\n| batch | best | overbent % | success % | bends | runner-up | clear? |\n|---|---|---|---|---|---|---|\n",
    );
    for g in &groups {
        let mut v: Vec<(&String, &crate::eval::Pooled)> = pooled
            .iter()
            .filter(|((c, gg), _)| gg == g && c != "oracle")
            .map(|((c, _), p)| (c, p))
            .collect();
        v.sort_by(|a, b| {
            let fa = a.1.overbent as f64 / a.1.runs.max(1) as f64;
            let fb = b.1.overbent as f64 / b.1.runs.max(1) as f64;
            let sa = a.1.success as f64 / a.1.runs.max(1) as f64;
            let sb = b.1.success as f64 / b.1.runs.max(1) as f64;
            fa.total_cmp(&fb)
                .then(sb.total_cmp(&sa))
                .then(a.1.bends_mean().total_cmp(&b.1.bends_mean()))
        });
        let Some((best, p)) = v.first() else { continue };
        let (runner, clear) = match v.get(1) {
            Some((r, q)) => {
                let ob = crate::eval::wilson95(p.overbent, p.runs);
                let ob2 = crate::eval::wilson95(q.overbent, q.runs);
                let su = crate::eval::wilson95(p.success, p.runs);
                let su2 = crate::eval::wilson95(q.success, q.runs);
                let overlap = |a: [f64; 2], b: [f64; 2]| a[0] <= b[1] && b[0] <= a[1];
                (
                    r.to_string(),
                    if overlap(ob, ob2) && overlap(su, su2) {
                        "no clear winner"
                    } else {
                        "yes"
                    },
                )
            }
            None => ("-".into(), "-"),
        };
        let _ = writeln!(
            s,
            "| {g} | {best} | {} | {} | {:.2} | {runner} | {clear} |",
            pct_ci(p.overbent, p.runs),
            pct_ci(p.success, p.runs),
            p.bends_mean()
        );
    }
    s
}

/// Writes the evaluation's files into `dir`: `eval_cells.csv` (one row per cell),
/// `eval_runs.csv` (every bend of every run), `overbend.svg` and `success.svg` (controller x
/// batch heatmaps) and `bends.svg`.
pub fn write_eval_files(
    dir: &Path,
    e: &crate::eval::EvalReport,
) -> Result<Vec<PathBuf>, BenchError> {
    std::fs::create_dir_all(dir)
        .map_err(|err| BenchError::Io(dir.to_path_buf(), err.to_string()))?;
    let mut files = Vec::new();
    let mut s = String::from(
        "controller,batch,target_deg,start,noise_deg,extrapolation,start_deg,runs,overbent,overbent_lo,overbent_hi,success,success_lo,success_hi,bends_mean,bends_median,bends_p90,true_error_abs_mean_deg,false_converged,stalled,reverse_bends,plant_failed,plastic_work_mean_mj,plastic_rotation_mean_deg,solve_us_mean,measurements_mean\n",
    );
    for c in &e.cells {
        let _ = writeln!(
            s,
            "{},{},{},\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.controller,
            c.batch,
            c.target_deg,
            c.start,
            c.noise_deg,
            c.extrapolation,
            c.start_deg,
            c.runs,
            c.overbent,
            c.overbent_ci95[0],
            c.overbent_ci95[1],
            c.success,
            c.success_ci95[0],
            c.success_ci95[1],
            c.bends_mean,
            c.bends_median,
            c.bends_p90,
            c.true_error_abs_mean_deg,
            c.false_converged,
            c.stalled,
            c.reverse_bends,
            c.plant_failed,
            c.plastic_work_mean_mj,
            c.plastic_rotation_mean_deg,
            c.solve_us_mean,
            c.measurements_mean
        );
    }
    let p = dir.join("eval_cells.csv");
    write_atomic(&p, s.as_bytes())?;
    files.push(p);
    let mut s = String::from(
        "controller,batch,target_deg,start,noise_deg,run,bend,x_true_deg,x_measured_deg,u_deg,predicted_deg,measurements,end\n",
    );
    for (c, runs) in e.cells.iter().zip(&e.runs) {
        for (i, r) in runs.iter().enumerate() {
            for k in 0..r.states_deg.len() {
                let u = r.inputs_deg.get(k).map_or(String::new(), |u| u.to_string());
                // The angle the controller expected after this bend (none stated: empty).
                let p = r
                    .predicted_deg
                    .get(k)
                    .filter(|p| p.is_finite())
                    .map_or(String::new(), |p| p.to_string());
                // Measurements of this state; the run's end on its last row.
                let n = r.measured_counts.get(k).copied().unwrap_or(1);
                let end = if k + 1 == r.states_deg.len() {
                    r.end.as_str()
                } else {
                    ""
                };
                let _ = writeln!(
                    s,
                    "{},{},{},\"{}\",{},{i},{k},{},{},{u},{p},{n},{end}",
                    c.controller,
                    c.batch,
                    c.target_deg,
                    c.start,
                    c.noise_deg,
                    r.states_deg[k],
                    r.measured_deg.get(k).copied().unwrap_or(f64::NAN)
                );
            }
        }
    }
    let p = dir.join("eval_runs.csv");
    write_atomic(&p, s.as_bytes())?;
    files.push(p);
    for (name, what) in [
        ("overbend.svg", crate::plots::Outcome::Overbent),
        ("success.svg", crate::plots::Outcome::Success),
    ] {
        let p = dir.join(name);
        figure(&p, |t| crate::plots::outcome_heatmap(t, e, what))?;
        files.push(p);
    }
    let p = dir.join("bends.svg");
    figure(&p, |t| crate::plots::bends_distribution(t, e))?;
    files.push(p);
    Ok(files)
}

/// The plate study's table (markdown), one row per strategy.
pub fn plate_table(p: &plate::PlateReport) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "Curve `{}`: {} eyelets at {} mm (hinge {} mm), controller `{}`, batch `{}`, noise {} deg ({} measurement{} per finished webbing), {} plate{} per strategy, eyelet tolerance {} mm, seed {}.\n",
        p.curve,
        p.eyelets,
        p.pitch_mm,
        p.hinge_mm,
        p.controller,
        p.batch,
        p.noise_deg,
        p.measurements,
        if p.measurements == 1 { "" } else { "s" },
        p.strategies.first().map_or(0, |s| s.runs),
        if p.strategies.first().map_or(0, |s| s.runs) == 1 { "" } else { "s" },
        p.tolerance_mm,
        p.seed
    );
    let _ = writeln!(
        md,
        "| strategy | band [deg] | RMS deviation [mm] (mean / worst plate) | max deviation [mm] | plates within tolerance | bends per plate | overbent webbings | failed | time [s] |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for s in &p.strategies {
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.3} / {:.3} | {:.3} | {}/{} | {:.1} | {} | {} | {:.1} |",
            s.strategy,
            s.band_deg,
            s.rms_mm,
            s.rms_mm_worst,
            s.max_mm,
            s.within_tolerance,
            s.runs,
            s.bends_mean,
            s.overbent,
            s.failed,
            s.time_s
        );
    }
    md
}
