//! Model derivatives against finite differences, Gardiner at the elastic limit, the tail
//! conventions, problem validation.
mod common;

use common::{c, gp_model, true_law};
use mpc::model::{gardiner, gardiner_slope};
use mpc::solver::{evaluate, predict_trajectory};
use mpc::{Gardiner, MpcError, MpcProblem, SpringbackModel, Tail};

fn fd_check<M: SpringbackModel>(model: &M, x: f64, u: f64, tol: f64) {
    let (f, fx, fu) = model.predict_grad(x, u);
    assert!((f - model.predict(x, u)).abs() <= 1e-15 * f.abs().max(1.0));
    let h = 1e-6;
    let dx = (model.predict(x + h, u) - model.predict(x - h, u)) / (2.0 * h);
    let du = (model.predict(x, u + h) - model.predict(x, u - h)) / (2.0 * h);
    assert!(
        (fx - dx).abs() < tol,
        "{} dF/dx at ({x}, {u}): {fx} vs fd {dx}",
        model.name()
    );
    assert!(
        (fu - du).abs() < tol,
        "{} dF/du at ({x}, {u}): {fu} vs fd {du}",
        model.name()
    );
}

#[test]
fn derivatives_match_finite_differences() {
    let g = Gardiner::new(c()).unwrap();
    let gp = gp_model();
    for x in [0.0, 0.1, 0.3] {
        // Away from the kink at |u| = 2c (where g is C^1 but not C^2).
        for u in [-0.15, -0.03, 0.01, 0.06, 0.2, 0.45] {
            fd_check(&g, x, u, 1e-8);
            fd_check(&gp, x, u, 1e-5);
        }
    }
}

#[test]
fn gardiner_is_continuous_and_c1_at_the_elastic_limit() {
    let a = 2.0 * c();
    for s in [1.0, -1.0] {
        let e = 1e-9;
        let inside = gardiner(s * (a - e), c());
        let outside = gardiner(s * (a + e), c());
        assert_eq!(inside, 0.0);
        assert!(outside.abs() < 1e-16, "g jumps at 2c: {outside}");
        assert_eq!(gardiner_slope(s * (a - e), c()), 0.0);
        assert!(gardiner_slope(s * (a + e), c()) < 1e-7, "g' jumps at 2c");
        assert_eq!(gardiner(s * a, c()), 0.0);
    }
    // Odd function, the textbook value at a = 4c: 4c^3/16c^2 + 4c - 3c = 1.25 c.
    assert!((gardiner(4.0 * c(), c()) - 1.25 * c()).abs() < 1e-16);
    assert_eq!(gardiner(-0.3, c()), -gardiner(0.3, c()));
    // Large bends: the permanent set is a - 3c + 4c^3/a^2.
    assert!((gardiner(1.0, c()) - (1.0 - 3.0 * c() + 4.0 * c() * c() * c())).abs() < 1e-15);
    assert!(Gardiner::new(0.0).is_err() && Gardiner::new(f64::NAN).is_err());
}

#[test]
fn gp_model_learns_the_residual() {
    let gp = gp_model();
    let g = Gardiner::new(c()).unwrap();
    let (mut e_gp, mut e_g) = (0.0f64, 0.0f64);
    for i in 0..50 {
        let x = 0.3 * (i as f64) / 50.0;
        let u = 0.05 + 0.4 * ((i * 7) % 50) as f64 / 50.0;
        let t = true_law(x, u);
        e_gp += (gp.predict(x, u) - t).powi(2);
        e_g += (g.predict(x, u) - t).powi(2);
    }
    assert!(
        e_gp.sqrt() < 0.2 * e_g.sqrt(),
        "GP RMS error {e_gp} vs Gardiner {e_g} (squared sums)"
    );
    assert!(gp.variance(0.1, 0.2).unwrap() >= 0.0);
}

#[test]
fn zero_and_hold_tails_give_the_predictions_they_define() {
    let g = Gardiner::new(c()).unwrap();
    let x0 = 0.05;
    let u = [0.12];
    let mut out = [0.0; 3];
    let zero = MpcProblem {
        horizon: 3,
        ..MpcProblem::paper()
    };
    predict_trajectory(&g, &zero, x0, &u, &mut out).unwrap();
    let x1 = x0 + gardiner(0.12, c());
    assert_eq!(out, [x1, x1, x1], "zero: no further bend");
    let hold = MpcProblem {
        tail: Tail::Hold,
        ..zero
    };
    predict_trajectory(&g, &hold, x0, &u, &mut out).unwrap();
    let x2 = x1 + gardiner(0.12, c());
    assert_eq!(
        out,
        [x1, x2, x2 + gardiner(0.12, c())],
        "hold: bend again by u"
    );
    // The costs: sum_{j<P} Q e_j^2 + R u_j^2 + Qf e_P^2.
    let e = |x: f64| x - zero.x_ref;
    let (cost, _) = evaluate(&g, &zero, x0, &u).unwrap();
    let want = 10.0 * (e(x0).powi(2) + e(x1).powi(2) + e(x1).powi(2))
        + 0.12f64.powi(2)
        + 10.0 * e(x1).powi(2);
    assert!((cost - want).abs() < 1e-14, "{cost} vs {want}");
    let (cost, _) = evaluate(&g, &hold, x0, &u).unwrap();
    assert!(
        evaluate(&g, &hold, x0, &[0.1, 0.2]).is_err(),
        "M = 1 takes one input"
    );
    assert!(
        predict_trajectory(&g, &hold, x0, &u, &mut [0.0; 2]).is_err(),
        "room for P states"
    );
    let want = 10.0 * (e(x0).powi(2) + e(x1).powi(2) + e(x2).powi(2))
        + 3.0 * 0.12f64.powi(2)
        + 10.0 * e(x2 + gardiner(0.12, c())).powi(2);
    assert!((cost - want).abs() < 1e-14, "{cost} vs {want}");
}

#[test]
fn problem_validation_names_each_mistake() {
    let p = MpcProblem::paper();
    assert!(p.validate().is_ok());
    let cases: Vec<(MpcProblem, &str)> = vec![
        (
            MpcProblem {
                control_horizon: 3,
                ..p
            },
            "Horizon",
        ),
        (MpcProblem { horizon: 0, ..p }, "Horizon"),
        (
            MpcProblem {
                control_horizon: 0,
                ..p
            },
            "Horizon",
        ),
        (
            MpcProblem {
                u_min: 0.5,
                u_max: 0.1,
                ..p
            },
            "ReversedBounds",
        ),
        (
            MpcProblem {
                x_min: 0.5,
                x_max: 0.1,
                ..p
            },
            "ReversedBounds",
        ),
        (MpcProblem { q: -1.0, ..p }, "NegativeWeight"),
        (MpcProblem { r: -1.0, ..p }, "NegativeWeight"),
        (MpcProblem { qf: -1.0, ..p }, "NegativeWeight"),
        (
            MpcProblem {
                x_ref: f64::NAN,
                ..p
            },
            "NotFinite",
        ),
        (
            MpcProblem {
                u_max: f64::INFINITY,
                ..p
            },
            "NotFinite",
        ),
    ];
    for (bad, kind) in cases {
        let e = bad.validate().unwrap_err();
        let name = match e {
            MpcError::Horizon { .. } => "Horizon",
            MpcError::ReversedBounds { .. } => "ReversedBounds",
            MpcError::NegativeWeight { .. } => "NegativeWeight",
            MpcError::NotFinite { .. } => "NotFinite",
            MpcError::Invalid { .. } => "Invalid",
            _ => "other",
        };
        assert_eq!(name, kind, "{bad:?}: {e}");
        assert!(!e.to_string().is_empty());
    }
    let e = MpcProblem { r: -2.0, ..p }
        .validate()
        .unwrap_err()
        .to_string();
    assert!(e.contains("R") && e.contains("-2"), "{e}");
    // The closed loop's stopping rules, checked on their own.
    let stop = mpc::Stopping::paper();
    assert!(stop.validate().is_ok());
    for (bad, field) in [
        (
            mpc::Stopping {
                tolerance: 0.0,
                ..stop
            },
            "tolerance",
        ),
        (
            mpc::Stopping {
                tolerance: f64::NAN,
                ..stop
            },
            "tolerance",
        ),
        (
            mpc::Stopping {
                max_bends: 0,
                ..stop
            },
            "max_bends",
        ),
    ] {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{bad:?}: {e}");
    }
}

#[test]
fn gp_enhanced_model_round_trips_through_json() {
    // A robot cell trains once and loads the model at start-up.
    let gp = gp_model();
    let text = serde_json::to_string(&gp).unwrap();
    let back: mpc::GpEnhanced = serde_json::from_str(&text).unwrap();
    for (x, u) in [(0.0, 0.2), (0.15, 0.05), (0.3, 0.4)] {
        assert_eq!(gp.predict(x, u), back.predict(x, u));
        assert_eq!(gp.predict_grad(x, u), back.predict_grad(x, u));
    }
    assert_eq!(back.gardiner, gp.gardiner);
}

#[test]
fn a_sparse_gp_model_predicts_and_controls_as_the_exact_one_it_approximates() {
    use mpc::{ChanceController, ChanceSettings, GpEnhanced, GpFit, GpKind, Sample};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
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
    let g = Gardiner::new(c()).unwrap();
    let mut opts = GpEnhanced::default_options(3);
    opts.restarts = 2;
    let train = |kind, inducing| {
        let fit = GpFit { kind, inducing };
        GpEnhanced::train_fit(g, &samples, None, GpEnhanced::default_kernel(), &opts, fit).unwrap()
    };
    let exact = train(GpKind::Exact, 0);
    // Every sample inducing: the same model to the optimisers' tolerance.
    let full = train(GpKind::Sparse, 1000);
    assert_eq!(full.gp.kind(), "sparse");
    // 24 inducing inputs: an approximation within the noise of this smooth law.
    let small = train(GpKind::Sparse, 24);
    assert_eq!(
        train(GpKind::Auto, 0).gp.kind(),
        "exact",
        "80 samples: auto is exact"
    );
    for (x, u) in [(0.0, 0.35), (0.1, 0.2), (0.3, 0.05), (0.05, 0.5)] {
        let (e, f, s) = (exact.predict(x, u), full.predict(x, u), small.predict(x, u));
        assert!(
            (e - f).abs() < 2e-4,
            "({x}, {u}): exact {e}, sparse with every input {f}"
        );
        assert!(
            (e - s).abs() < 1e-3,
            "({x}, {u}): exact {e}, 24 inducing {s}"
        );
        assert!((s - true_law(x, u)).abs() < 2e-3);
        fd_check(&small, x, u, 1e-6);
        assert!(small.variance(x, u).is_some_and(|v| v >= 0.0));
    }
    // A chance controller runs on it and chooses nearly the exact model's first bend.
    let p = mpc::select::problem(0.3, 1.0, Tail::Zero);
    let tol = 0.65f64.to_radians();
    let ce = ChanceController::new(&exact, p, tol, ChanceSettings::default()).unwrap();
    let cs = ChanceController::new(&small, p, tol, ChanceSettings::default()).unwrap();
    let (de, ds) = (ce.next_input(0.0).unwrap(), cs.next_input(0.0).unwrap());
    assert!(
        (de.u - ds.u).abs() < 0.2f64.to_radians(),
        "{de:?} vs {ds:?}"
    );
    // Online learning and persistence work on the sparse model too.
    let mut online = small.clone();
    online
        .observe(Sample {
            x: 0.1,
            u: 0.2,
            x_next: true_law(0.1, 0.2),
        })
        .unwrap();
    assert_eq!(online.gp.len(), 81);
    let back: GpEnhanced = serde_json::from_str(&serde_json::to_string(&online).unwrap()).unwrap();
    assert_eq!(back.predict(0.2, 0.3), online.predict(0.2, 0.3));
    let exact_back: GpEnhanced =
        serde_json::from_str(&serde_json::to_string(&exact).unwrap()).unwrap();
    assert_eq!(exact_back.gp.kind(), "exact");
}
