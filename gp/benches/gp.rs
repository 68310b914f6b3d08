//! GP fit and predict on 238 two-dimensional points (the size of the springback dataset):
//! isotropic constant x RBF + white noise, 10 restarts and none, the ARD kernel with 10
//! restarts, and one-point predictions.
//! `cargo bench -p gp`
use criterion::{criterion_group, criterion_main, Criterion};
use gp::{GaussianProcess, GpOptions, Hyper, Kernel};
use std::hint::black_box;

/// 238 points over (x, u) in [0, 0.35] x [-0.17, 0.52] rad with a smooth residual and noise.
fn data() -> (Vec<f64>, Vec<f64>) {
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
    (x, y)
}

fn kernel() -> Kernel {
    Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1.0, 1e-3, 1e3),
        Hyper::new(1e-2, 1e-10, 1e1),
    )
}

fn bench(c: &mut Criterion) {
    let (x, y) = data();
    let mut g = c.benchmark_group("gp_238");
    g.sample_size(10);
    for restarts in [0, 10] {
        let opts = GpOptions {
            restarts,
            ..GpOptions::default()
        };
        g.bench_function(format!("fit_restarts_{restarts}"), |b| {
            b.iter(|| GaussianProcess::fit(kernel(), black_box(&x), 2, &y, &opts).unwrap())
        });
    }
    let ard = Kernel::Sum(
        Box::new(Kernel::Product(
            Box::new(Kernel::Constant {
                variance: Hyper::new(1.0, 1e-5, 1e5),
            }),
            Box::new(Kernel::Ard {
                length_scales: vec![Hyper::new(1.0, 1e-3, 1e3); 2],
            }),
        )),
        Box::new(Kernel::White {
            noise: Hyper::new(1e-2, 1e-10, 1e1),
        }),
    );
    g.bench_function("fit_ard_restarts_10", |b| {
        b.iter(|| {
            GaussianProcess::fit(ard.clone(), black_box(&x), 2, &y, &GpOptions::default()).unwrap()
        })
    });
    g.finish();
    let gp = GaussianProcess::fit(kernel(), &x, 2, &y, &GpOptions::default()).unwrap();
    eprintln!(
        "fitted kernel {:?}, log marginal likelihood {}",
        gp.kernel().theta(),
        gp.log_marginal_likelihood()
    );
    c.bench_function("predict_mean_one_point", |b| {
        b.iter(|| gp.predict_mean(black_box(&[0.1, 0.2])).unwrap())
    });
    c.bench_function("predict_mean_grad_one_point", |b| {
        let mut g = [0.0; 2];
        b.iter(|| {
            gp.predict_mean_grad(black_box(&[0.1, 0.2]), &mut g)
                .unwrap()
        })
    });
    c.bench_function("predict_mean_var_grads_one_point", |b| {
        b.iter(|| gp.predict(black_box(&[0.1, 0.2])).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
