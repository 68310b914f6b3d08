//! Times one likelihood evaluation on 238 points. `cargo run --release -p gp --example profile`
use gp::{GaussianProcess, GpOptions, Hyper, Kernel};
fn main() {
    let n = 238;
    let x: Vec<f64> = (0..2 * n)
        .map(|i| ((i * 7919) % 1000) as f64 / 1000.0)
        .collect();
    let y: Vec<f64> = (0..n)
        .map(|i| (x[2 * i] * 3.0).sin() + x[2 * i + 1])
        .collect();
    let k = Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1.0, 1e-3, 1e3),
        Hyper::new(1e-2, 1e-10, 1e1),
    );
    let gp = GaussianProcess::fit(
        k,
        &x,
        2,
        &y,
        &GpOptions {
            optimize: false,
            ..GpOptions::default()
        },
    )
    .unwrap();
    let th = gp.kernel().theta();
    let t = std::time::Instant::now();
    for _ in 0..20 {
        std::hint::black_box(gp.lml_at(&th).unwrap());
    }
    println!("lml+grad: {:?} per eval", t.elapsed() / 20);
    let t = std::time::Instant::now();
    let r = GaussianProcess::fit(
        gp.kernel().clone(),
        &x,
        2,
        &y,
        &GpOptions {
            restarts: 0,
            ..GpOptions::default()
        },
    )
    .unwrap();
    println!(
        "fit: {:?}, lml {}",
        t.elapsed(),
        r.log_marginal_likelihood()
    );
}
