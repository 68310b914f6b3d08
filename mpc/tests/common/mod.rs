//! Shared test fixtures: a GP-enhanced model trained on a synthetic springback law, and a
//! brute-force oracle of the MPC problem.
#![allow(dead_code)]

use mpc::model::gardiner;
use mpc::solver::evaluate;
use mpc::{Gardiner, GpEnhanced, MpcProblem, Sample, SpringbackModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The default webbing's Gardiner constant \[rad\], from the plant (`c = S L / (E t)`).
pub fn c() -> f64 {
    fe_plant::PlantConfig::default().gardiner_c()
}

/// A synthetic "true" plant: 10 % more permanent set than Gardiner (less springback, as the
/// pivot gripper gives) plus a small state dependence; continuous, like the real plant.
pub fn true_law(x: f64, u: f64) -> f64 {
    let g = gardiner(u, c());
    x + 1.1 * g + 0.004 * (3.0 * x).sin() * u
}

/// A GP-enhanced model trained on 80 seeded samples of [`true_law`].
pub fn gp_model() -> GpEnhanced {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let samples: Vec<Sample> = (0..80)
        .map(|_| {
            let x = rng.random_range(0.0..0.36);
            let u = rng.random_range(-0.05..0.53);
            Sample {
                x,
                u,
                x_next: true_law(x, u),
            }
        })
        .collect();
    let mut opts = GpEnhanced::default_options(3);
    opts.restarts = 2;
    GpEnhanced::train(
        Gardiner::new(c()).unwrap(),
        &samples,
        GpEnhanced::default_kernel(),
        &opts,
    )
    .unwrap()
}

/// Brute force: the best feasible point of a uniform grid with `n` points per input, then
/// three zooms (a grid of the same size over +-2 cells around the best point).
pub fn brute_force<M: SpringbackModel>(
    model: &M,
    p: &MpcProblem,
    x0: f64,
    n: usize,
) -> Option<(Vec<f64>, f64)> {
    let m = p.control_horizon;
    let mut lo = vec![p.u_min; m];
    let mut hi = vec![p.u_max; m];
    let mut best: Option<(Vec<f64>, f64)> = None;
    for _round in 0..4 {
        let mut idx = vec![0usize; m];
        let mut u = vec![0.0; m];
        loop {
            for d in 0..m {
                u[d] = lo[d] + (hi[d] - lo[d]) * idx[d] as f64 / (n - 1) as f64;
            }
            let (c, s) = evaluate(model, p, x0, &u).unwrap();
            if s <= 0.0 && best.as_ref().is_none_or(|b| c < b.1) {
                best = Some((u.clone(), c));
            }
            let mut d = 0;
            loop {
                if d == m {
                    break;
                }
                idx[d] += 1;
                if idx[d] < n {
                    break;
                }
                idx[d] = 0;
                d += 1;
            }
            if d == m {
                break;
            }
        }
        let b = best.as_ref()?;
        for d in 0..m {
            let h = 2.0 * (hi[d] - lo[d]) / (n - 1) as f64;
            lo[d] = (b.0[d] - h).max(p.u_min);
            hi[d] = (b.0[d] + h).min(p.u_max);
        }
    }
    best
}
