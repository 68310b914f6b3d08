//! Regression tests on the committed data (`data/`): the dataset is what its metadata says and
//! what the plant regenerates; every split's prediction RMSEs and likelihoods agree with
//! scikit-learn's fits of the same splits (`tests/sklearn_lml.json`, an outside reference);
//! the closed loops' step counts equal `tests/change_detectors.json`, which is labelled and kept
//! apart as what it is: the program's own earlier output, pinned to see a change.
use std::path::{Path, PathBuf};

use bench::control::{self, ControlSettings};
use bench::cv::{self, CvSettings};
use datagen::dataset;
use datagen::generate::run_planned_sequence;
use mpc::Tail;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The change detectors: the program's own earlier output (not a reference).
fn change_detectors() -> serde_json::Value {
    let text = std::fs::read_to_string(root().join("tests/change_detectors.json"))
        .expect("tests/change_detectors.json");
    serde_json::from_str(&text).expect("tests/change_detectors.json parses")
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
fn change_detectors_belong_to_the_committed_dataset() {
    // A regenerated dataset must come with regenerated change detectors (and a commit saying
    // why they moved), never with the old ones silently passing or failing.
    let ds = dataset::load(&root().join("data")).unwrap();
    assert_eq!(
        change_detectors()["data_sha256"].as_str(),
        Some(ds.meta.csv_sha256.as_str()),
        "tests/change_detectors.json was computed on another dataset"
    );
}

/// scikit-learn's reference (`tests/sklearn_lml.json`, written by
/// `tests/scripts/sklearn_lml_floor.py` from the splits `cargo run -p bench --example
/// cv_splits` prints): an outside fit and test of every split of the default cross-validation.
fn sklearn() -> serde_json::Value {
    let text = std::fs::read_to_string(root().join("tests/sklearn_lml.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The SHA-256 of the default splits as the reference script hashes them (compact JSON of
/// `[trials' training sets, trials' test sets, folds' training sets, folds' test sets]`).
fn splits_sha256(n: usize, s: &CvSettings) -> String {
    use bench::split::{kfold, shuffle_split};
    let trials = shuffle_split(n, s.test_fraction, s.trials, s.seed);
    let folds = kfold(n, s.folds, s.seed);
    let part = |v: &[(Vec<usize>, Vec<usize>)], test: bool| -> Vec<Vec<usize>> {
        v.iter()
            .map(|(a, b)| if test { b.clone() } else { a.clone() })
            .collect()
    };
    let canon = serde_json::to_string(&[
        part(&trials, false),
        part(&trials, true),
        part(&folds, false),
        part(&folds, true),
    ])
    .unwrap();
    dataset::sha256_hex(canon.as_bytes())
}

/// Gardiner's RMSE is a closed form on the data: the reference's numpy evaluation and ours
/// agree to rounding.
const GARDINER_RMSE_REL: f64 = 1e-9;
/// The GPs' test RMSEs against scikit-learn's fits of the same split, kernel, bounds and
/// restarts (relative). Both reach the same optimum on every split, so the predictions agree
/// to the optimisers' stopping tolerances (measured: at most 3e-7 for the paper's GP and 5e-6
/// for the history-aware one).
const GP_RMSE_REL: f64 = 1e-4;
const GP_HISTORY_RMSE_REL: f64 = 1e-4;

#[test]
fn prediction_rmse_matches_scikit_learn_and_the_gp_beats_gardiner() {
    let data = bench::data::load(&root().join("data/triplets.csv")).unwrap();
    let h = data.histories().unwrap();
    let s = CvSettings::default();
    let r = cv::run(&data.samples(), Some(&h), data.c, &s).unwrap();
    // The reference is for exactly this dataset, these splits (seed, test fraction) and this
    // restart count: a change of any of them fails here until the script is re-run.
    let sk = sklearn();
    let stale =
        "tests/sklearn_lml.json is for other data or splits: re-run tests/scripts/sklearn_lml_floor.py";
    assert_eq!(sk["csv_sha256"].as_str(), data.sha256.as_deref(), "{stale}");
    assert_eq!(sk["seed"].as_u64(), Some(s.seed), "{stale}");
    assert_eq!(sk["restarts"].as_u64(), Some(s.restarts as u64), "{stale}");
    assert_eq!(
        sk["test_fraction"].as_f64(),
        Some(s.test_fraction),
        "{stale}"
    );
    assert_eq!(sk["c_rad"].as_f64(), Some(data.c), "{stale}");
    assert_eq!(
        sk["splits_sha256"].as_str(),
        Some(splits_sha256(data.samples().len(), &s).as_str()),
        "{stale}"
    );
    let close = |what: &str, ours: f64, theirs: f64, rel: f64| {
        println!(
            "{what}: ours {ours:.6e}, scikit-learn {theirs:.6e}, {:+.3e} relative",
            ours / theirs - 1.0
        );
        assert!(
            (ours - theirs).abs() <= rel * theirs,
            "{what}: {ours} vs scikit-learn's {theirs} (tolerance {rel} relative)"
        );
    };
    for (name, splits) in [("trials", &r.trials), ("folds", &r.folds)] {
        let want = sk[name].as_array().unwrap();
        assert_eq!(want.len(), splits.len(), "{name}");
        for (i, (ours, w)) in splits.iter().zip(want).enumerate() {
            let at = format!("{name} {i}");
            let f = |k: &str| w[k].as_f64().unwrap();
            close(
                &format!("{at} Gardiner RMSE"),
                ours.gardiner_rad,
                f("gardiner_rad"),
                GARDINER_RMSE_REL,
            );
            close(
                &format!("{at} GP RMSE"),
                ours.gp_rad,
                f("gp_rad"),
                GP_RMSE_REL,
            );
            close(
                &format!("{at} history-aware GP RMSE"),
                ours.gp_history_rad.unwrap(),
                f("gp_history_rad"),
                GP_HISTORY_RMSE_REL,
            );
            // Every fit reaches at least the likelihood scikit-learn's reaches (a search that
            // lands in a weaker optimum fails here even if the RMSE holds).
            assert!(
                ours.lml >= f("lml") - SKLEARN_LML_TOL,
                "{at}: LML {} below scikit-learn's {}",
                ours.lml,
                f("lml")
            );
            // The paper's claim, on every split: the GP beats Gardiner, and the history-aware
            // GP beats the paper's GP.
            assert!(ours.gp_rad < ours.gardiner_rad, "{at}: {ours:?}");
            assert!(ours.gp_history_rad.unwrap() < ours.gp_rad, "{at}: {ours:?}");
        }
    }
    // The means the report states are the trials' means of those per-split values.
    let mean = |k: &str| {
        let v = sk["trials"].as_array().unwrap();
        v.iter().map(|t| t[k].as_f64().unwrap()).sum::<f64>() / v.len() as f64
    };
    close(
        "mean Gardiner RMSE",
        r.gardiner_rad.mean,
        mean("gardiner_rad"),
        GARDINER_RMSE_REL,
    );
    close("mean GP RMSE", r.gp_rad.mean, mean("gp_rad"), GP_RMSE_REL);
    let imp: f64 = r.trials.iter().map(|t| t.improvement_pct).sum::<f64>() / r.trials.len() as f64;
    assert!((r.improvement_pct.mean - imp).abs() < 1e-9);
    assert!(
        r.gp_history_rad.unwrap().mean < 0.75 * r.gp_rad.mean,
        "{:?} vs {:?}",
        r.gp_history_rad,
        r.gp_rad
    );
}

/// The floor is rounded to 1e-6 by the script; a fit at the same optimum may differ by
/// the optimisers' stopping tolerances.
const SKLEARN_LML_TOL: f64 = 1e-5;

#[test]
fn closed_loop_steps_match_their_change_detectors() {
    let g = change_detectors();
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
