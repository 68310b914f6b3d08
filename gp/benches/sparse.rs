//! The sparse GP (VFE, m = 128 inducing inputs) on 4,000 two-dimensional points of the same
//! smooth residual as the exact GP's bench: one fit without restarts, and the per-point costs
//! the controllers pay (mean, mean + variance + gradients, an online update).
//! `cargo bench -p gp --bench sparse`
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use gp::{Hyper, Kernel, SparseGp, SparseOptions};
use std::hint::black_box;

fn data(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut x = Vec::new();
    let mut y = Vec::new();
    for _ in 0..n {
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
    let (x, y) = data(4000);
    let once = SparseOptions {
        inducing: 128,
        restarts: 0,
        ..SparseOptions::default()
    };
    let mut g = c.benchmark_group("sparse_4000_m128");
    g.sample_size(10);
    g.bench_function("fit_restarts_0", |b| {
        b.iter(|| SparseGp::fit(kernel(), black_box(&x), 2, &y, None, &once).unwrap())
    });
    g.finish();
    let gp = SparseGp::fit(kernel(), &x, 2, &y, None, &once).unwrap();
    c.bench_function("sparse_predict_mean_one_point", |b| {
        b.iter(|| gp.predict_mean(black_box(&[0.1, 0.2])).unwrap())
    });
    c.bench_function("sparse_predict_mean_var_one_point", |b| {
        b.iter(|| gp.predict_mean_var(black_box(&[0.1, 0.2])).unwrap())
    });
    c.bench_function("sparse_predict_mean_var_grads_one_point", |b| {
        b.iter(|| gp.predict(black_box(&[0.1, 0.2])).unwrap())
    });
    c.bench_function("sparse_add_observation", |b| {
        b.iter_batched(
            || gp.clone(),
            |mut g| g.add_observation(black_box(&[0.12, 0.21]), 0.004).unwrap(),
            BatchSize::LargeInput,
        )
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
