//! Writes the default cross-validation's training sets (4 shuffle splits, then 5 folds, as
//! `bench cv` draws them) and Gardiner's `c` as JSON, for an outside tool to fit the same
//! training sets: `tests/scripts/sklearn_lml_floor.py` reads it to record scikit-learn's
//! likelihood on each split.
//!
//! `cargo run --release -p bench --example cv_splits > target/cv_splits.json`
use bench::cv::CvSettings;
use bench::split::{kfold, shuffle_split};

fn main() {
    let data = bench::data::load(std::path::Path::new("data/triplets.csv"))
        .expect("the committed dataset loads");
    let s = CvSettings::default();
    let n = data.samples().len();
    let train = |splits: Vec<(Vec<usize>, Vec<usize>)>| -> Vec<Vec<usize>> {
        splits.into_iter().map(|(train, _)| train).collect()
    };
    let out = serde_json::json!({
        "c_rad": data.c,
        "restarts": s.restarts,
        "trials": train(shuffle_split(n, s.test_fraction, s.trials, s.seed)),
        "folds": train(kfold(n, s.folds, s.seed)),
    });
    println!("{out}");
}
