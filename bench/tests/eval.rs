//! `bench eval`'s invariants on a small grid: paired noise, thread-count independence, the
//! oracle as a lower bound, metrics recomputed from the runs, and plant failures counted.
use std::path::Path;

use bench::eval::{self, Batch, ControllerId, Design, EvalReport, EvalSettings, Models, Start};
use fe_plant::PlantConfig;
use mpc::{Gardiner, GpEnhanced};

fn gp() -> (GpEnhanced, f64) {
    let data =
        bench::data::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv"))
            .expect("the committed dataset");
    let g = bench::control::train_gp(&data.samples(), data.c, 0, 2024).expect("fit");
    (g, data.c)
}

fn settings() -> EvalSettings {
    EvalSettings {
        targets_deg: vec![12.0, 35.0],
        batches: vec![Batch::NOMINAL, Batch::yield_pct(-20.0)],
        starts: vec![Start::Flat, Start::Pre(vec![6.0])],
        noise_deg: vec![0.08, 0.0],
        controllers: vec![
            "gp-zero-qr1000".parse().unwrap(),
            "gardiner-zero-qr10".parse().unwrap(),
            "gp-chance".parse().unwrap(),
            "gp-chance-online".parse().unwrap(),
            ControllerId::Oracle,
            ControllerId::Secant,
        ],
        runs: 3,
        design: Design::Oat,
        ..EvalSettings::default()
    }
}

fn run_with(threads: usize, s: &EvalSettings, gp: &GpEnhanced, c: f64) -> EvalReport {
    let models = Models {
        gardiner: Gardiner::new(c).unwrap(),
        gp: Some(std::sync::Arc::new(gp.clone())),
        gp_history: None,
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| eval::run(&PlantConfig::default(), &models, s, &|| {}))
        .expect("eval")
}

#[test]
fn small_grid_keeps_its_invariants() {
    let (gp, c) = gp();
    let s = settings();
    let one = run_with(1, &s, &gp, c);
    let two = run_with(2, &s, &gp, c);
    // Same cells and runs whatever the thread count (timings aside).
    assert_eq!(one.cells.len(), two.cells.len());
    assert_eq!(one.runs.len(), two.runs.len());
    for (a, b) in one.runs.iter().flatten().zip(two.runs.iter().flatten()) {
        assert_eq!(a.states_deg, b.states_deg);
        assert_eq!(a.measured_deg, b.measured_deg);
        assert_eq!(a.inputs_deg, b.inputs_deg);
    }
    // OAT: (nominal, flat, 0.08), (S-20%, flat, 0.08), (nominal, pre:6, 0.08),
    // (nominal, flat, 0) at two targets, six controllers each.
    assert_eq!(one.cells.len(), 4 * 2 * 6, "{:?}", one.skipped);
    // Nothing skipped: the progress bar's total is the runs made.
    assert!(one.skipped.is_empty(), "{:?}", one.skipped);
    assert_eq!(
        eval::planned_runs(&s),
        one.runs.iter().map(Vec::len).sum::<usize>()
    );
    let tol = s.tolerance_deg;
    let mut noisy_first = std::collections::BTreeMap::new();
    for (cell, runs) in one.cells.iter().zip(&one.runs) {
        let key = format!(
            "{}|{}|{}|{}",
            cell.batch, cell.start, cell.target_deg, cell.noise_deg
        );
        let expect_runs = if cell.noise_deg > 0.0 && cell.controller != "oracle" {
            3
        } else {
            1
        };
        assert_eq!(cell.runs, expect_runs, "{key} {}", cell.controller);
        assert_eq!(runs.len(), cell.runs);
        assert_eq!(cell.extrapolation, cell.target_deg > 30.0);
        // Metrics recomputed from the runs' true states.
        let over = runs
            .iter()
            .filter(|r| r.states_deg.iter().any(|x| *x > cell.target_deg + tol))
            .count();
        assert_eq!(cell.overbent, over, "{key} {}", cell.controller);
        let ok = runs
            .iter()
            .filter(|r| {
                r.plant_failed.is_none()
                    && (r.states_deg.last().unwrap() - cell.target_deg).abs() <= tol
            })
            .count();
        assert_eq!(cell.success, ok);
        assert!(cell.overbent_ci95[0] <= cell.overbent as f64 / cell.runs as f64);
        assert!(cell.overbent_ci95[1] >= cell.overbent as f64 / cell.runs as f64);
        assert_eq!(cell.bends_hist.iter().sum::<usize>(), cell.runs);
        for r in runs {
            // Plastic work: none without a bend, some for any bend from flat to 12 deg or more.
            assert!(r.plastic_work_mj.is_finite() && r.plastic_work_mj >= 0.0);
            if r.inputs_deg.is_empty() {
                assert_eq!(r.plastic_work_mj, 0.0);
            } else if cell.start == "flat" && r.plant_failed.is_none() {
                assert!(r.plastic_work_mj > 0.0, "{r:?}");
            }
            assert_eq!(r.states_deg.len(), r.inputs_deg.len() + 1);
            assert_eq!(r.measured_deg.len(), r.states_deg.len());
            assert!(r.states_deg.iter().all(|x| x.is_finite()));
            assert!(r.inputs_deg.iter().all(|u| (0.0..=30.0 + 1e-9).contains(u)));
        }
        // Paired noise: every controller of a noisy condition sees the same first
        // measurement error in run i.
        if cell.noise_deg > 0.0 && cell.controller != "oracle" {
            let errs: Vec<f64> = runs
                .iter()
                .map(|r| r.measured_deg[0] - r.states_deg[0])
                .collect();
            assert!(errs.iter().all(|e| *e != 0.0 && e.abs() < 1.0), "{errs:?}");
            let prev = noisy_first
                .entry(key.clone())
                .or_insert_with(|| errs.clone());
            assert_eq!(*prev, errs, "{key}: {} sees other noise", cell.controller);
        }
    }
    // The oracle is a lower bound: no successful run of any controller used fewer bends
    // than the oracle needed in the same condition, and the oracle succeeds everywhere.
    let oracle: Vec<_> = one
        .cells
        .iter()
        .zip(&one.runs)
        .filter(|(c, _)| c.controller == "oracle")
        .collect();
    for (oc, orun) in &oracle {
        assert_eq!(
            oc.success, 1,
            "oracle {} {} {}",
            oc.batch, oc.start, oc.target_deg
        );
        let need = orun[0].bends();
        for (c, runs) in one.cells.iter().zip(&one.runs) {
            if c.batch == oc.batch && c.start == oc.start && c.target_deg == oc.target_deg {
                for r in runs.iter().filter(|r| r.success) {
                    assert!(r.bends() >= need, "{} beat the oracle", c.controller);
                }
            }
        }
    }
    // 35 deg needs two bends from flat under u <= 30 deg.
    assert!(oracle
        .iter()
        .any(|(c, r)| c.target_deg == 35.0 && c.start == "flat" && r[0].bends() == 2));
    // The JSON records carry the documented fields.
    let v = one.to_json();
    let cell = &v["cells"][0];
    for k in [
        "controller",
        "batch",
        "target_deg",
        "start",
        "noise_deg",
        "runs",
        "overbent",
        "overbent_ci95",
        "success",
        "success_ci95",
        "bends_mean",
        "bends_p90",
        "true_error_abs_mean_deg",
        "false_converged",
        "stalled",
        "reverse_bends",
    ] {
        assert!(!cell[k].is_null(), "eval.cells[0].{k}");
    }
}

#[test]
fn a_plant_that_fails_counts_as_a_failure() {
    // A free-gripped webbing with a yield strain 20x smaller: a 12-deg target needs a loaded
    // angle past every fiber's yield (beyond the fiber resolution), which the plant refuses.
    let (gp, c) = gp();
    let mut nominal = PlantConfig::default();
    nominal.material.yield_stress *= 0.05;
    let s = EvalSettings {
        targets_deg: vec![12.0],
        batches: vec![Batch::FREE_GRIPPER],
        starts: vec![Start::Flat],
        noise_deg: vec![0.0],
        controllers: vec![ControllerId::Secant, ControllerId::Oracle],
        runs: 1,
        ..EvalSettings::default()
    };
    let models = Models {
        gardiner: Gardiner::new(c).unwrap(),
        gp: Some(std::sync::Arc::new(gp.clone())),
        gp_history: None,
    };
    let r = eval::run(&nominal, &models, &s, &|| {}).expect("eval");
    assert_eq!(r.cells.len(), 2);
    for cell in &r.cells {
        assert_eq!((cell.plant_failed, cell.success), (1, 0), "{cell:?}");
        assert!(
            cell.plant_error
                .as_deref()
                .unwrap_or("")
                .contains("fibers resolve"),
            "{cell:?}"
        );
        assert!(cell.true_error_abs_mean_deg.is_nan());
    }
}
