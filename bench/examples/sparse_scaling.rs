//! The sparse GP against the exact one as the data grow: for each training size `n` (the first
//! `n` rows of an 80/20 split of a dataset), the fit time, the test RMSE of `x[k+1]`, the
//! coverage of the 95 % predictive intervals of the measured angle on the test rows, and the
//! bound or likelihood; the exact GP up to `--exact-max` rows. Gardiner's RMSE beside them.
//!
//! ```sh
//! cargo run --release -p datagen -- generate --samples 20000 --out target/big20k --quiet
//! cargo run --release -p bench --example sparse_scaling -- target/big20k/triplets.csv \
//!     [--sizes 238,1000,3000,10000,16000] [--inducing 128] [--restarts 10] [--exact-max 3000]
//! ```
use std::time::Instant;

use mpc::{Gardiner, GpEnhanced, GpFit, GpKind, Sample, SpringbackModel};

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(file) = args.get(1) else {
        eprintln!("usage: sparse_scaling DATA.csv [--sizes N,...] [--inducing M] [--restarts R] [--exact-max N]");
        std::process::exit(2);
    };
    let data = bench::data::load(std::path::Path::new(file)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let sizes: Vec<usize> = arg(&args, "--sizes", "238,1000,3000,10000,16000".to_string())
        .split(',')
        .filter_map(|v| v.parse().ok())
        .collect();
    let m: usize = arg(&args, "--inducing", 128);
    let restarts: usize = arg(&args, "--restarts", 10);
    let exact_max: usize = arg(&args, "--exact-max", 3000);
    let samples = data.samples();
    let split = bench::split::shuffle_split(samples.len(), 0.2, 1, mpc::defaults::GP_SEED);
    let (train, test) = &split[0];
    let test: Vec<Sample> = test.iter().map(|&i| samples[i]).collect();
    let g = Gardiner::new(data.c).unwrap();
    let rmse = |f: &dyn Fn(f64, f64) -> f64| {
        (test
            .iter()
            .map(|s| (f(s.x, s.u) - s.x_next).powi(2))
            .sum::<f64>()
            / test.len() as f64)
            .sqrt()
    };
    println!(
        "{} rows; {} test rows; Gardiner RMSE {:.5} rad; m = {m}, {restarts} restarts; {} threads",
        samples.len(),
        test.len(),
        rmse(&|x, u| g.predict(x, u)),
        rayon::current_num_threads()
    );
    println!("| n | GP | fit [s] | test RMSE [rad] | 95 % coverage | bound or LML |");
    println!("|---|---|---|---|---|---|");
    for &n in &sizes {
        let n = n.min(train.len());
        let tr: Vec<Sample> = train[..n].iter().map(|&i| samples[i]).collect();
        for kind in [GpKind::Exact, GpKind::Sparse] {
            if kind == GpKind::Exact && n > exact_max {
                continue;
            }
            let mut opts = GpEnhanced::default_options(mpc::defaults::GP_SEED);
            opts.restarts = restarts;
            let t = Instant::now();
            let model = GpEnhanced::train_fit(
                g,
                &tr,
                None,
                GpEnhanced::default_kernel(),
                &opts,
                GpFit { kind, inducing: m },
            )
            .unwrap();
            let fit_s = t.elapsed().as_secs_f64();
            let inside = test
                .iter()
                .filter(|s| {
                    let h = GpEnhanced::default_history(s.x);
                    model
                        .interval_at(s.x, s.u, h, 0.95, 1.0)
                        .is_some_and(|(lo, hi)| (lo..=hi).contains(&s.x_next))
                })
                .count();
            println!(
                "| {n} | {} | {fit_s:.2} | {:.5} | {:.1} % | {:.1} |",
                kind.name(),
                rmse(&|x, u| model.predict(x, u)),
                100.0 * inside as f64 / test.len() as f64,
                model.gp.log_marginal_likelihood()
            );
        }
    }
}
