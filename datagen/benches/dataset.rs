//! Criterion benchmark: the default 238-triplet dataset on 1 and 2 threads (DESIGN.md plan).
use criterion::{criterion_group, criterion_main, Criterion};
use datagen::generate::{run, GenerateConfig, Progress};

fn dataset(c: &mut Criterion) {
    let mut g = c.benchmark_group("dataset_238");
    g.sample_size(10);
    for threads in [1usize, 2] {
        let cfg = GenerateConfig {
            threads,
            ..GenerateConfig::default()
        };
        g.bench_function(format!("threads_{threads}"), |b| {
            b.iter(|| run(&cfg, None, Progress::Quiet).expect("dataset run"))
        });
    }
    g.finish();
}

criterion_group!(benches, dataset);
criterion_main!(benches);
