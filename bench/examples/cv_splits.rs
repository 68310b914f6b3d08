//! Writes the default cross-validation's splits (4 shuffle splits, then 5 folds, as `bench cv`
//! draws them: training and test indices), the settings that drew them and Gardiner's `c` as
//! JSON, for an outside tool to fit and test the same splits: `tests/scripts/sklearn_lml_floor.py`
//! reads it to record scikit-learn's likelihood and test RMSEs on each split.
//!
//! `cargo run --release -p bench --example cv_splits > target/cv_splits.json`
use bench::cv::CvSettings;
use bench::split::{kfold, shuffle_split};

fn main() {
    let data = bench::data::load(std::path::Path::new("data/triplets.csv"))
        .expect("the committed dataset loads");
    let s = CvSettings::default();
    let n = data.samples().len();
    let part = |splits: &[(Vec<usize>, Vec<usize>)], test: bool| -> Vec<Vec<usize>> {
        splits
            .iter()
            .map(|(tr, te)| if test { te.clone() } else { tr.clone() })
            .collect()
    };
    let trials = shuffle_split(n, s.test_fraction, s.trials, s.seed);
    let folds = kfold(n, s.folds, s.seed);
    let out = serde_json::json!({
        "c_rad": data.c,
        "seed": s.seed,
        "restarts": s.restarts,
        "test_fraction": s.test_fraction,
        "trials": part(&trials, false),
        "trials_test": part(&trials, true),
        "folds": part(&folds, false),
        "folds_test": part(&folds, true),
    });
    println!("{out}");
}
