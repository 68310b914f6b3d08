//! Times one-point predictions on 238 points. `cargo run --release -p gp --example predict_speed`
use gp::{GaussianProcess, GpOptions, Hyper, Kernel};
use std::hint::black_box;
fn main() {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut x = Vec::new();
    let mut y = Vec::new();
    for _ in 0..238 {
        let a = 0.35 * rnd();
        let b = -0.17 + 0.69 * rnd();
        x.extend([a, b]);
        y.push(0.02 * (b / 0.2).tanh() * (1.0 + 2.0 * a) + 0.002 * (rnd() - 0.5));
    }
    let k = Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1.0, 1e-3, 1e3),
        Hyper::new(1e-2, 1e-10, 1e1),
    );
    let opts = GpOptions {
        normalize_x: true,
        ..GpOptions::default()
    };
    let gp = GaussianProcess::fit(k, &x, 2, &y, &opts).unwrap();
    println!(
        "theta {:?} lml {}",
        gp.kernel().theta(),
        gp.log_marginal_likelihood()
    );
    {
        let mut g = [0.0; 2];
        let m = gp.predict_mean_grad(&[0.1, 0.2], &mut g).unwrap();
        let p = gp.predict(&[0.1, 0.2]).unwrap();
        println!("check {m:e} {g:?} {p:?}");
    }
    let n = 200_000;
    let mut g = [0.0; 2];
    let mut acc = 0.0;
    for rep in 0..3 {
        let t = std::time::Instant::now();
        for i in 0..n {
            let q = [0.1 + 1e-7 * i as f64, 0.2];
            acc += gp.predict_mean_grad(black_box(&q), &mut g).unwrap() + g[1];
        }
        let a = t.elapsed() / n;
        let t = std::time::Instant::now();
        for i in 0..n {
            let q = [0.1 + 1e-7 * i as f64, 0.2];
            acc += gp.predict_mean(black_box(&q)).unwrap();
        }
        let b = t.elapsed() / n;
        let t = std::time::Instant::now();
        for i in 0..n / 10 {
            let q = [0.1 + 1e-7 * i as f64, 0.2];
            acc += gp.predict(black_box(&q)).unwrap().variance;
        }
        let c = t.elapsed() / (n / 10);
        println!("rep {rep}: mean_grad {a:?}  mean {b:?}  predict {c:?}");
    }
    println!("{acc}");
}
