//! Criterion benchmarks of the whole pipeline on the committed data: FE bend, the 238-triplet
//! dataset, GP fit (10 restarts) and predict, MPC solve (P = 2, M = 1) with both models, and
//! one closed-loop episode of GP-MPC on the FE plant.
use std::hint::black_box;
use std::path::Path;

use bench::control::{train_gp, FePlant};
use criterion::{criterion_group, criterion_main, Criterion};
use fe_plant::BendingPlant;
use mpc::{run_episode, Controller, MpcProblem, Solver, SolverSettings, SpringbackModel, Stopping};

fn pipeline(c: &mut Criterion) {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv");
    let data = bench::data::load(&file).expect("committed data");
    let samples = data.samples();

    c.bench_function("fe_bend_20deg", |b| {
        b.iter_batched(
            || BendingPlant::new(data.plant).unwrap(),
            |mut p| p.bend(black_box(20f64.to_radians())).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });

    let mut g = c.benchmark_group("slow");
    g.sample_size(10);
    let cfg = datagen::GenerateConfig {
        plant: data.plant,
        ..datagen::GenerateConfig::default()
    };
    g.bench_function("dataset_238", |b| {
        b.iter(|| datagen::generate::run(&cfg, None, datagen::generate::Progress::Quiet).unwrap())
    });
    g.bench_function("gp_fit_238_10_restarts", |b| {
        b.iter(|| train_gp(&samples, data.c, 10, mpc::defaults::GP_SEED).unwrap())
    });
    g.finish();

    let gp = train_gp(&samples, data.c, 10, mpc::defaults::GP_SEED).unwrap();
    c.bench_function("gp_predict_one_point", |b| {
        b.iter(|| gp.predict(black_box(0.2), black_box(0.1)))
    });
    let p = MpcProblem::paper();
    let mut solver = Solver::new(SolverSettings::default());
    for (name, x0) in [("virgin", 0.0), ("near_target", 18.8f64.to_radians())] {
        c.bench_function(&format!("mpc_solve_gp_{name}"), |b| {
            b.iter(|| solver.solve(&gp, &p, black_box(x0), None).unwrap())
        });
        c.bench_function(&format!("mpc_solve_gardiner_{name}"), |b| {
            b.iter(|| solver.solve(&gp.gardiner, &p, black_box(x0), None).unwrap())
        });
    }
    let mut ctl = Controller::new(&gp, p, SolverSettings::default()).unwrap();
    c.bench_function("episode_gp_mpc_fe_plant", |b| {
        b.iter(|| {
            let mut plant = FePlant::new(data.plant).unwrap();
            run_episode(&mut ctl, &mut plant, 0.0, &Stopping::paper(), 0.0, 0).unwrap()
        })
    });
}

criterion_group!(benches, pipeline);
criterion_main!(benches);
