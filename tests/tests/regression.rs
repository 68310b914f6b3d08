//! Regression tests on the committed data (`data/`): the dataset is what its metadata says and
//! what the plant regenerates; prediction RMSEs and closed-loop step counts equal the golden
//! values of `tests/golden.json`.
use std::path::{Path, PathBuf};

use bench::control::{self, ControlSettings};
use bench::cv::{self, CvSettings};
use datagen::dataset;
use datagen::generate::run_planned_sequence;
use mpc::Tail;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn golden() -> serde_json::Value {
    let text = std::fs::read_to_string(root().join("tests/golden.json")).expect("golden.json");
    serde_json::from_str(&text).expect("golden.json parses")
}

#[test]
fn committed_dataset_matches_its_metadata() {
    let ds = dataset::load(&root().join("data")).expect("data/ loads and its SHA-256 matches");
    assert_eq!(ds.rows.len(), 238);
    assert_eq!(ds.meta.rows, 238);
    assert_eq!(ds.meta.samples, 238);
    assert!(ds.meta.lost.is_empty());
    assert_eq!(ds.meta.shard, None);
    let bytes = std::fs::read(root().join("data").join(dataset::CSV_FILE)).unwrap();
    assert_eq!(dataset::sha256_hex(&bytes), ds.meta.csv_sha256);
}

#[test]
fn no_committed_row_moves_against_its_bend_beyond_the_re_yield_drift() {
    // A bend that extends the webbing's loaded range (past the largest loaded angle so far,
    // or below the smallest) must move the released angle its own way. A re-bend inside that
    // range is elastic in a pure moment; under the pivot's (N, M) path it can re-yield fibers
    // that the residual stresses left at yield near the neutral axis, and the angle then
    // drifts back by a small fraction of the input (`cargo run --release -p fe-plant
    // --example drift`). Measured on the committed rows: at most 1.1e-4 of |u|; the bound
    // here is 1e-3 of |u|, and the plant's own check allows 5e-3.
    let ds = dataset::load(&root().join("data")).unwrap();
    let (mut inside, mut worst) = (0, 0.0f64);
    let mut range = (0.0f64, 0.0f64);
    for (i, r) in ds.rows.iter().enumerate() {
        if r.step == 0 {
            range = (0.0, 0.0);
        }
        let loaded = r.x_k + r.u_k;
        let against = -(r.x_next - r.x_k) * r.u_k.signum();
        let extends = loaded > range.1 || loaded < range.0;
        let at = format!("row {} (seq {} step {})", i + 1, r.seq, r.step);
        if extends {
            assert!(
                against <= 1e-9,
                "{at}: a bend past the loaded range moved back {against} rad"
            );
        } else {
            inside += 1;
            worst = worst.max(against / r.u_k.abs());
            assert!(
                against <= 1e-3 * r.u_k.abs(),
                "{at}: a re-bend moved back {against} rad for u = {} rad",
                r.u_k
            );
        }
        range = (range.0.min(loaded), range.1.max(loaded));
    }
    assert!(
        inside >= 20,
        "only {inside} re-bends inside the loaded range"
    );
    assert!(
        worst > 0.0,
        "the pivot's re-yield drift is real and must show"
    );
}

#[test]
fn every_sequence_regenerates_byte_identical() {
    // The committed data are the plant's own output: every sequence is regenerated from its
    // plan and seed and must match byte for byte (about a second in release).
    let ds = dataset::load(&root().join("data")).unwrap();
    let m = &ds.meta;
    let lengths = m.plan.sequence_lengths(m.samples, m.seed);
    assert_eq!(lengths.len(), m.sequences);
    for seq in 0..m.sequences {
        let regen = run_planned_sequence(&m.plant, &m.plan, m.seed, seq, lengths[seq]);
        assert!(regen.lost.is_none());
        let committed: Vec<_> = ds.rows.iter().filter(|r| r.seq == seq).copied().collect();
        assert_eq!(
            dataset::csv_bytes(&regen.rows),
            dataset::csv_bytes(&committed),
            "sequence {seq}"
        );
    }
}

#[test]
fn golden_values_belong_to_the_committed_dataset() {
    // A regenerated dataset must come with regenerated golden values (and a commit saying
    // why they moved), never with the old ones silently passing or failing.
    let ds = dataset::load(&root().join("data")).unwrap();
    assert_eq!(
        golden()["data_sha256"].as_str(),
        Some(ds.meta.csv_sha256.as_str()),
        "tests/golden.json was computed on another dataset"
    );
}

#[test]
fn prediction_rmse_matches_golden_and_the_gp_beats_gardiner() {
    let g = golden();
    let data = bench::data::load(&root().join("data/triplets.csv")).unwrap();
    let h = data.histories().unwrap();
    let r = cv::run(&data.samples(), Some(&h), data.c, &CvSettings::default()).unwrap();
    let gr = &g["rmse"];
    let rel = gr["rel_tol"].as_f64().unwrap();
    let abs_imp = gr["improvement_abs_tol_pct"].as_f64().unwrap();
    let want_g = gr["gardiner_rad"].as_f64().unwrap();
    let want_gp = gr["gp_rad"].as_f64().unwrap();
    let want_imp = gr["improvement_pct"].as_f64().unwrap();
    assert!(r.gp_rad.mean < r.gardiner_rad.mean, "{r:?}");
    for t in &r.trials {
        assert!(t.gp_rad < t.gardiner_rad, "every trial: {t:?}");
    }
    assert!(
        (r.gardiner_rad.mean - want_g).abs() <= rel * want_g,
        "Gardiner RMSE {} vs golden {want_g}",
        r.gardiner_rad.mean
    );
    assert!(
        (r.gp_rad.mean - want_gp).abs() <= rel * want_gp,
        "GP RMSE {} vs golden {want_gp}",
        r.gp_rad.mean
    );
    assert!(
        (r.improvement_pct.mean - want_imp).abs() <= abs_imp,
        "improvement {} vs golden {want_imp}",
        r.improvement_pct.mean
    );
    // The history-aware GP (inputs x, u and the largest loaded angle so far) on the same
    // splits: its golden value, and better than the paper's GP on the mean and on every fold.
    let hist = r
        .gp_history_rad
        .expect("the committed data give every row's history");
    let want_h = gr["gp_history_rad"].as_f64().unwrap();
    assert!(
        (hist.mean - want_h).abs() <= rel * want_h,
        "history-aware GP RMSE {} vs golden {want_h}",
        hist.mean
    );
    assert!(
        hist.mean < 0.75 * r.gp_rad.mean,
        "{hist:?} vs {:?}",
        r.gp_rad
    );
    for f in &r.folds {
        assert!(f.gp_history_rad.unwrap() < f.gp_rad, "every fold: {f:?}");
    }
    // Every split's fit reaches at least the likelihood scikit-learn's reaches (an outside
    // reference: a search that lands in a weaker optimum fails here even if the RMSE holds).
    // The floor is the committed output of tests/scripts/sklearn_lml_floor.py, for exactly
    // the committed dataset.
    let sk: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("tests/sklearn_lml.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        sk["csv_sha256"].as_str(),
        data.sha256.as_deref(),
        "tests/sklearn_lml.json is for another dataset: re-run tests/scripts/sklearn_lml_floor.py"
    );
    for (name, splits) in [("trials", &r.trials), ("folds", &r.folds)] {
        let want = sk[name].as_array().unwrap();
        assert_eq!(want.len(), splits.len(), "{name}");
        for (i, (s, w)) in splits.iter().zip(want).enumerate() {
            let w = w.as_f64().unwrap();
            assert!(
                s.lml >= w - SKLEARN_LML_TOL,
                "{name} {i}: LML {} below scikit-learn's {w}",
                s.lml
            );
        }
    }
}

/// The floor is rounded to 1e-6 by the script; a fit at the same optimum may differ by
/// the optimisers' stopping tolerances.
const SKLEARN_LML_TOL: f64 = 1e-5;

#[test]
fn closed_loop_steps_match_golden() {
    let g = golden();
    let data = bench::data::load(&root().join("data/triplets.csv")).unwrap();
    let s = ControlSettings {
        runs: 0,
        ..ControlSettings::default()
    };
    let gp = control::train_gp(&data.samples(), data.c, s.restarts, s.gp_seed).unwrap();
    let rep = control::run(&data.plant, data.c, Some(&gp), 0.0, &s, &|| {}).unwrap();
    for (key, want) in g["steps_noise_free"].as_object().unwrap() {
        let parts: Vec<&str> = key.split('/').collect();
        let tail: Tail = parts[1].parse().unwrap();
        let qr: f64 = parts[2].parse().unwrap();
        let r = rep.get(parts[0], tail, qr).unwrap();
        assert_eq!(
            r.steps_noise_free().map(|v| v as u64),
            want.as_u64(),
            "{key}: {:?}",
            r.outcome_noise_free()
        );
    }
    // Why the default experiment (Q/R = 10, zero tail) favours Gardiner-MPC here: both
    // controllers aim short of the target (R > 0); the GP model lands where it aims, while
    // Gardiner's overestimate of the pivot-gripper springback carries its first bend into the
    // band. The GP's first-bend prediction error is far smaller than Gardiner's.
    let first_err = |m: &str| {
        let r = rep.get(m, Tail::Zero, 10.0).unwrap();
        (r.episode.states[1] - r.episode.solves[0].decision.predicted)
            .to_degrees()
            .abs()
    };
    assert!(
        first_err("gp") < 0.1,
        "GP first-bend prediction error {} deg",
        first_err("gp")
    );
    assert!(
        first_err("gardiner") > 0.5,
        "Gardiner first-bend prediction error {} deg",
        first_err("gardiner")
    );
    // With the aggressive weights the accurate model converges in one bend and Gardiner-MPC
    // overbends the webbing.
    let gp_aggr = rep.get("gp", Tail::Zero, 1000.0).unwrap();
    assert_eq!(gp_aggr.steps_noise_free(), Some(1));
    let g_aggr = rep.get("gardiner", Tail::Zero, 1000.0).unwrap();
    assert!(matches!(
        g_aggr.outcome_noise_free(),
        mpc::Outcome::TargetPassed { .. }
    ));
}
