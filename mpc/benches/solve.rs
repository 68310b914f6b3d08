//! Criterion benchmark: one MPC solve with P = 2, M = 1 (the paper's problem) for the Gardiner
//! and the GP-enhanced model (GP on 238 synthetic samples of a springback law, the dataset's
//! size), cold and warm-started, from a virgin webbing and from just short of the target; the
//! chance controller's decision with the two-input and the history-aware (`gph`) model, and with
//! a sparse model (4,000 samples, 128 inducing inputs).
use criterion::{criterion_group, criterion_main, Criterion};
use mpc::model::gardiner;
use mpc::{
    ChanceController, ChanceSettings, Gardiner, GpEnhanced, MpcProblem, Sample, Solver,
    SolverSettings, Stopping,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// The default webbing's Gardiner constant [rad], from the plant.
fn gardiner_c() -> f64 {
    fe_plant::PlantConfig::default().gardiner_c()
}

fn gp_model() -> GpEnhanced {
    gp_model_n(238)
}

fn gp_model_n(n: usize) -> GpEnhanced {
    gp_model_fit(n, mpc::GpFit::default())
}

/// The model of [`gp_model_n`] fitted with the GP `fit` says (exact or sparse).
fn gp_model_fit(n: usize, fit: mpc::GpFit) -> GpEnhanced {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let samples: Vec<Sample> = (0..n)
        .map(|_| {
            let x: f64 = rng.random_range(0.0..0.36);
            let u: f64 = rng.random_range(-0.05..0.53);
            let g = gardiner(u, gardiner_c());
            Sample {
                x,
                u,
                x_next: x + 1.1 * g + 0.004 * (3.0 * x).sin() * u,
            }
        })
        .collect();
    GpEnhanced::train_fit(
        Gardiner::new(gardiner_c()).unwrap(),
        &samples,
        None,
        GpEnhanced::default_kernel(),
        &GpEnhanced::default_options(1),
        fit,
    )
    .unwrap()
}

/// The history-aware model on the same law with histories `h` drawn up to 3 deg above `x`
/// (the law does not depend on them: the cost of the third input is what is measured).
fn gph_model() -> GpEnhanced {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let (samples, h): (Vec<Sample>, Vec<f64>) = (0..238)
        .map(|_| {
            let x: f64 = rng.random_range(0.0..0.36);
            let u: f64 = rng.random_range(-0.05..0.53);
            let g = gardiner(u, gardiner_c());
            let s = Sample {
                x,
                u,
                x_next: x + 1.1 * g + 0.004 * (3.0 * x).sin() * u,
            };
            (s, x + rng.random_range(0.0..0.05))
        })
        .unzip();
    GpEnhanced::train_history(
        Gardiner::new(gardiner_c()).unwrap(),
        &samples,
        &h,
        GpEnhanced::history_kernel(),
        &GpEnhanced::default_options(1),
    )
    .unwrap()
}

fn solve(c: &mut Criterion) {
    let p = MpcProblem::paper();
    let g = Gardiner::new(gardiner_c()).unwrap();
    let gp = gp_model();
    let mut solver = Solver::new(SolverSettings::default());
    for (name, x0) in [("virgin", 0.0), ("near_target", 18.8f64.to_radians())] {
        c.bench_function(&format!("mpc_solve_p2_m1_gardiner_{name}"), |b| {
            b.iter(|| solver.solve(&g, &p, black_box(x0), None).unwrap())
        });
        c.bench_function(&format!("mpc_solve_p2_m1_gp_{name}"), |b| {
            b.iter(|| solver.solve(&gp, &p, black_box(x0), None).unwrap())
        });
        let st = solver.solve(&gp, &p, x0, None).unwrap();
        eprintln!("gp {name}: {st:?}");
    }
}

/// One `gp-chance` decision (scan + refinement) from a virgin webbing and from 1.5 deg short,
/// and one online update of a GP holding 300 points.
fn chance(c: &mut Criterion) {
    let gp = gp_model();
    let ctl = ChanceController::new(
        &gp,
        MpcProblem::paper(),
        Stopping::paper().tolerance,
        ChanceSettings::default(),
    )
    .unwrap();
    for (name, x0) in [("virgin", 0.0), ("near_target", 18.5f64.to_radians())] {
        c.bench_function(&format!("gp_chance_decision_{name}"), |b| {
            b.iter(|| ctl.next_input(black_box(x0)).unwrap())
        });
        eprintln!("gp-chance {name}: {:?}", ctl.next_input(x0).unwrap());
    }
    let gph = gph_model();
    let ctl = ChanceController::new(
        mpc::WithHistory {
            model: &gph,
            loaded_max: 0.0,
        },
        MpcProblem::paper(),
        Stopping::paper().tolerance,
        ChanceSettings::default(),
    )
    .unwrap();
    c.bench_function("gph_chance_decision_virgin", |b| {
        b.iter(|| ctl.next_input(black_box(0.0)).unwrap())
    });
    // The same decision on a sparse model of 4,000 samples with 128 inducing inputs.
    let sparse = gp_model_fit(
        4000,
        mpc::GpFit {
            kind: mpc::GpKind::Sparse,
            inducing: 128,
        },
    );
    let ctl = ChanceController::new(
        &sparse,
        MpcProblem::paper(),
        Stopping::paper().tolerance,
        ChanceSettings::default(),
    )
    .unwrap();
    c.bench_function("sparse_chance_decision_virgin", |b| {
        b.iter(|| ctl.next_input(black_box(0.0)).unwrap())
    });
    let base = gp_model_n(300);
    let s = Sample {
        x: 0.2,
        u: 0.05,
        x_next: 0.21,
    };
    c.bench_function("gp_online_update_n300", |b| {
        b.iter_batched(
            || base.clone(),
            |mut m| {
                m.observe(black_box(s)).unwrap();
                m
            },
            criterion::BatchSize::LargeInput,
        )
    });
}

/// One closed-loop step of a chance session with the stopping test: the first decision of a
/// virgin webbing (the test, then the chance decision), and a measurement near the band's
/// edge answered by the test alone (`measure`).
fn session(c: &mut Criterion) {
    let models = mpc::Models::of(gp_model());
    let band = mpc::Band {
        target: 20f64.to_radians(),
        tolerance: Stopping::paper().tolerance,
        u_max: MpcProblem::paper().u_max,
        max_bends: 5,
    };
    let id: mpc::ControllerId = "gp-chance".parse().unwrap();
    let fresh = mpc::Session::open(id, &models, band, 0.0).unwrap();
    c.bench_function("gp_chance_session_step_virgin", |b| {
        b.iter_batched(
            || fresh.clone(),
            |mut s| s.step(black_box(0.0)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let mut bent = fresh.clone();
    bent.step(0.0).unwrap();
    let edge = 20.5f64.to_radians();
    assert_eq!(bent.clone().step(edge).unwrap().next, mpc::Next::Measure);
    c.bench_function("gp_chance_session_step_measure", |b| {
        b.iter_batched(
            || bent.clone(),
            |mut s| s.step(black_box(edge)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, solve, chance, session);
criterion_main!(benches);
