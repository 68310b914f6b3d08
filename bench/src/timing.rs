//! The timing table: medians of wall times of the pipeline's pieces.

use std::time::Instant;

use fe_plant::{BendingPlant, PlantConfig};
use mpc::{GpEnhanced, MpcProblem, Solver, SolverSettings, SpringbackModel};
use serde::{Deserialize, Serialize};

use crate::BenchError;

/// Median seconds of each piece (DESIGN.md's `timings`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// One 20 deg bend + release of a virgin webbing.
    pub fe_bend_s: f64,
    /// The 238-triplet default dataset (all cores).
    pub dataset_s: f64,
    /// One GP fit on the whole dataset with the configured restarts.
    pub gp_fit_s: f64,
    /// One posterior-mean prediction of the GP-enhanced model.
    pub gp_predict_s: f64,
    /// One MPC solve (P = 2, M = 1, GP-enhanced model).
    pub mpc_solve_s: f64,
    /// One MPC solve with the Gardiner model.
    pub mpc_solve_gardiner_s: f64,
    /// One noise-free closed-loop episode of GP-MPC on the FE plant.
    pub episode_s: f64,
}

/// Median of `v` (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> f64 {
    median(
        (0..reps)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(f());
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// Measures the pieces not already timed by the study (`gp_fit_s` and `episode_s` come from
/// it).
pub fn measure(
    plant: &PlantConfig,
    gp: &GpEnhanced,
    gp_fit_s: f64,
    episode_s: f64,
) -> Result<Timings, BenchError> {
    let mut bends = Vec::with_capacity(15);
    for _ in 0..15 {
        let mut p = BendingPlant::new(*plant)?;
        let t = Instant::now();
        p.bend(20f64.to_radians())?;
        bends.push(t.elapsed().as_secs_f64());
    }
    let cfg = datagen::GenerateConfig {
        plant: *plant,
        ..datagen::GenerateConfig::default()
    };
    let mut ds = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        datagen::generate::run(&cfg, None, datagen::generate::Progress::Quiet)?;
        ds.push(t.elapsed().as_secs_f64());
    }
    let pts: Vec<(f64, f64)> = (0..1000)
        .map(|i| {
            (
                0.3 * (i as f64) / 1000.0,
                0.5 * ((i * 37) % 1000) as f64 / 1000.0,
            )
        })
        .collect();
    let predict = median(
        (0..7)
            .map(|_| {
                let t = Instant::now();
                for &(x, u) in &pts {
                    std::hint::black_box(gp.predict(x, u));
                }
                t.elapsed().as_secs_f64() / pts.len() as f64
            })
            .collect(),
    );
    let p = MpcProblem::paper();
    let mut solver = Solver::new(SolverSettings::default());
    let states = [
        0.0,
        10f64.to_radians(),
        18.8f64.to_radians(),
        19.5f64.to_radians(),
    ];
    // One solve: the median over 100 solves from each of the states, virgin to near target.
    let mut solves = Vec::with_capacity(100 * states.len());
    for &x in &states {
        for _ in 0..100 {
            let t = Instant::now();
            std::hint::black_box(solver.solve(gp, &p, x, None)?);
            solves.push(t.elapsed().as_secs_f64());
        }
    }
    solver.solve(&gp.gardiner, &p, 0.0, None)?;
    let solve_g = time(2000, || solver.solve(&gp.gardiner, &p, 0.0, None));
    Ok(Timings {
        fe_bend_s: median(bends),
        dataset_s: median(ds),
        gp_fit_s,
        gp_predict_s: predict,
        mpc_solve_s: median(solves),
        mpc_solve_gardiner_s: solve_g,
        episode_s,
    })
}
