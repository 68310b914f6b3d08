//! One sparse-GP fit for the side-by-side with GPflow's SGPR (`gp/scripts/gpflow_sgpr.py`):
//! the residual targets `x[k+1] - x[k] - g(u[k])` of the first `n` rows of a dataset's 80/20
//! split, inputs `[x[k], u[k]]`, the paper's kernel from its default start, m k-means inducing
//! inputs kept fixed, one optimisation (no restarts). Writes the data, the inducing inputs and
//! our bound, hyperparameters and fit time to `target/sgpr_ref/` for the script.
//!
//! ```sh
//! cargo run --release -p bench --example sparse_reference -- target/big20k/triplets.csv 16000 128
//! python3 gp/scripts/gpflow_sgpr.py target/sgpr_ref
//! ```
use std::io::Write;
use std::time::Instant;

use gp::{SparseGp, SparseOptions};
use mpc::{Gardiner, GpEnhanced, SpringbackModel};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        eprintln!("usage: sparse_reference DATA.csv N M");
        std::process::exit(2);
    }
    let data = bench::data::load(std::path::Path::new(&args[1])).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let n: usize = args[2].parse().expect("N");
    let m: usize = args[3].parse().expect("M");
    let samples = data.samples();
    let split = bench::split::shuffle_split(samples.len(), 0.2, 1, mpc::defaults::GP_SEED);
    let rows: Vec<usize> = split[0].0.iter().copied().take(n).collect();
    let g = Gardiner::new(data.c).unwrap();
    let x: Vec<f64> = rows
        .iter()
        .flat_map(|&i| [samples[i].x, samples[i].u])
        .collect();
    let y: Vec<f64> = rows
        .iter()
        .map(|&i| samples[i].x_next - g.predict(samples[i].x, samples[i].u))
        .collect();
    let kernel = GpEnhanced::default_kernel();
    let fixed = SparseOptions {
        inducing: m,
        optimize: false,
        ..SparseOptions::default()
    };
    // The inducing inputs (k-means from the default seed), then one optimisation with them.
    let z = SparseGp::fit(kernel.clone(), &x, 2, &y, None, &fixed)
        .unwrap()
        .inducing_inputs();
    let once = SparseOptions {
        inducing: m,
        restarts: 0,
        ..SparseOptions::default()
    };
    let t = Instant::now();
    let fit = SparseGp::fit(kernel, &x, 2, &y, Some(&z), &once).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let dir = std::path::Path::new("target/sgpr_ref");
    std::fs::create_dir_all(dir).unwrap();
    let write = |name: &str, rows: &mut dyn Iterator<Item = String>| {
        let mut f = std::fs::File::create(dir.join(name)).unwrap();
        for r in rows {
            writeln!(f, "{r}").unwrap();
        }
    };
    write(
        "x.csv",
        &mut x.chunks(2).map(|r| format!("{:e},{:e}", r[0], r[1])),
    );
    write("y.csv", &mut y.iter().map(|v| format!("{v:e}")));
    write(
        "z.csv",
        &mut z.chunks(2).map(|r| format!("{:e},{:e}", r[0], r[1])),
    );
    let theta: Vec<f64> = fit.kernel().theta().iter().map(|t| t.exp()).collect();
    let ours = serde_json::json!({
        "n": n, "m": m,
        "bound": fit.bound(),
        "fit_s": secs,
        "hyperparameters": {"variance": theta[0], "lengthscale": theta[1], "noise": theta[2]},
        "threads": rayon::current_num_threads(),
    });
    std::fs::write(dir.join("ours.json"), ours.to_string()).unwrap();
    println!("ours: n {n}, m {m}: bound {:.6}, {secs:.3} s, variance {:.5}, lengthscale {:.5}, noise {:.3e}",
        fit.bound().unwrap(), theta[0], theta[1], theta[2]);
}
