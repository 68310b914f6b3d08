//! Fits the springback residual GP on a dataset CSV (`seq,step,x_k_rad,u_k_rad,x_next_rad`) and
//! prints the fit time and likelihood:
//! `cargo run --release -p gp --example fit_real -- [FILE [C]]` (C defaults to the dataset's
//! own, from the meta.json beside it).
use gp::{GaussianProcess, GpOptions, Hyper, Kernel};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let file = args.get(1).map_or("data/triplets.csv", String::as_str);
    // Gardiner's c: the argument, else the dataset's own (meta.json beside the CSV, written by
    // datagen from the plant that generated the data).
    let c: f64 = match args.get(2) {
        Some(s) => s.parse().expect("C must be a number [rad]"),
        None => {
            let meta = std::path::Path::new(file).with_file_name("meta.json");
            let text = std::fs::read_to_string(&meta)
                .unwrap_or_else(|e| panic!("no C given and {}: {e}", meta.display()));
            let v: serde_json::Value = serde_json::from_str(&text).expect("meta.json parses");
            v["gardiner_c_rad"]
                .as_f64()
                .expect("meta.json has gardiner_c_rad")
        }
    };
    let text = std::fs::read_to_string(file).expect("read the CSV");
    let mut x = Vec::new();
    let mut y = Vec::new();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|s| s.parse().unwrap()).collect();
        let (xk, u, xn) = (v[2], v[3], v[4]);
        let m = u.abs();
        let g = if m < 2.0 * c {
            0.0
        } else {
            u.signum() * (4.0 * c * c * c / (m * m) + m - 3.0 * c)
        };
        x.extend([xk, u]);
        y.push(xn - xk - g);
    }
    let k = Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1e-2, 1e-10, 1.0),
    );
    for restarts in [0, 10] {
        let opts = GpOptions {
            restarts,
            seed: 2024,
            normalize_x: true,
            ..GpOptions::default()
        };
        let t = std::time::Instant::now();
        let gp = GaussianProcess::fit(k.clone(), &x, 2, &y, &opts).unwrap();
        println!(
            "restarts {restarts}: {:?}, lml {:.10}, theta {:?}",
            t.elapsed(),
            gp.log_marginal_likelihood(),
            gp.kernel().theta()
        );
    }
}
