//! Textbook case 4: plastic memory under pure moment (`free` gripper, EPP).
//!
//! Exact oracle (DESIGN.md): re-bending is elastic up to the largest loaded angle so far, then
//! plastic as if bent once, so `x[k+1] = g(x[k] + u[k])` when `x[k] + u[k]` exceeds every
//! earlier loaded angle, else `x[k+1] = x[k]`. Two checks per bend: against Gardiner's `g`
//! (1 % of the springback, the fiber discretisation) and against the plant's own virgin bend
//! to the same peak angle (path independence, to solver tolerance).
//!
//! Masing's rule: after a reversal at `(theta_1, M_1)` the moment-rotation path of a reverse
//! bend is the virgin curve doubled about the reversal point,
//! `M(theta) = M_1 - 2 M_v((theta_1 - theta) / 2)`; it holds fiber by fiber for EPP.
mod common;
use common::*;
use fe_plant::analytic::{gardiner, moment_curvature};
use fe_plant::material::FiberState;
use fe_plant::section::Section;
use fe_plant::PlantConfig;
use rand::{Rng, SeedableRng};

#[test]
fn memory_oracle_holds_on_random_sequences() {
    let cfg = PlantConfig::default().free();
    let c = cfg.gardiner_c();
    let mut elastic_bends = 0;
    for seed in 0..6u64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut p = plant(cfg);
        let mut peak: f64 = 0.0;
        for _ in 0..6 {
            let x = p.angle();
            // Either a bend smaller than the previous springback (must be elastic) or a larger one.
            let u = if peak > 0.0 && rng.random_bool(0.35) {
                rng.random_range(0.05..0.95) * (peak - x)
            } else {
                f64::to_radians(rng.random_range(0.5..12.0))
            };
            let out = p.bend(u).unwrap();
            let a = x + u;
            if a > peak {
                peak = a;
                let oracle = gardiner(a, c);
                assert_close(
                    "x vs Gardiner oracle",
                    out.x_after,
                    oracle,
                    0.01 * (a - oracle) + 1e-12,
                );
                let virgin = plant(cfg).bend(a).unwrap().x_after;
                assert_close(
                    "x vs virgin bend to the same peak",
                    out.x_after,
                    virgin,
                    1e-8,
                );
            } else {
                elastic_bends += 1;
                assert_close("elastic re-bend returns to x", out.x_after, x, 1e-9);
            }
        }
    }
    assert!(
        elastic_bends >= 5,
        "the sequences must exercise elastic re-bends"
    );
}

#[test]
fn reverse_bend_follows_masing() {
    let cfg = PlantConfig::default().free();
    let l = cfg.length;
    let sec = Section {
        material: cfg.material,
        kind: cfg.section,
        width: 2.5e-3,
        thickness: cfg.thickness,
        fibers: cfg.fibers,
    };
    // Discrete virgin moment-curvature curve of the plant's own section.
    let virgin = |kappa: f64| {
        let st = vec![FiberState::default(); sec.fibers];
        sec.evaluate(&st, 0.0, kappa, None).moment
    };
    let mut p = plant(cfg);
    let fwd = p.bend(f64::to_radians(20.0)).unwrap();
    let (theta1, m1) = (fwd.loaded_angle, fwd.reaction.moment);
    assert_close(
        "forward moment = virgin curve",
        m1,
        virgin(theta1 / l),
        1e-6 * m1,
    );
    let x1 = p.angle();
    let rev = p.bend(f64::to_radians(-15.0) - x1).unwrap();
    let mut checked = 0;
    for pt in rev.path.iter().filter(|pt| pt.loading) {
        let theta = pt.end.theta;
        let masing = m1 - 2.0 * virgin((theta1 - theta) / (2.0 * l));
        assert_close(
            "reverse path vs Masing (discrete)",
            pt.load.moment,
            masing,
            1e-6 * m1,
        );
        // And the closed-form curve, to the 24-layer discretisation.
        let e = cfg.material.youngs_modulus;
        let s = cfg.material.yield_stress;
        let closed = moment_curvature(theta1 / l, 2.5e-3, cfg.thickness, e, s)
            - 2.0 * moment_curvature((theta1 - theta) / (2.0 * l), 2.5e-3, cfg.thickness, e, s);
        assert_close(
            "reverse path vs Masing (closed form)",
            pt.load.moment,
            closed,
            5e-3 * m1,
        );
        checked += 1;
    }
    assert!(checked >= 20);
    // The reverse bend yielded in reverse: the path passed 4c below the reversal angle.
    assert!(theta1 - rev.loaded_angle > 4.0 * cfg.gardiner_c());
}
