//! The history-aware model (inputs `[x, u, h]`, `h` the largest loaded angle so far): it learns
//! a springback law that depends on the history, its gradients match finite differences, its
//! online update equals a refit, it round-trips through JSON, and the controllers carry each
//! webbing's `h` (and a model without the history input ignores it).
mod common;
use common::{c, gp_model, true_law};

use mpc::select::{AnyController, Band, ControllerId, Models};
use mpc::{Gardiner, GpEnhanced, MpcProblem, Sample, SpringbackModel, WithHistory};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A law with memory: the base law plus a term in the elastic reserve `h - x` (a webbing
/// re-bent well inside its last load keeps less of the bend).
fn law(x: f64, u: f64, h: f64) -> f64 {
    true_law(x, u) - 0.08 * (h - x) * u
}

/// Seeded states with histories `h >= x` drawn apart from `x`.
fn draws(n: usize, seed: u64) -> (Vec<Sample>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let x = rng.random_range(0.0..0.3);
            let h = x + rng.random_range(0.0..0.15);
            let u = rng.random_range(0.05..0.45);
            (
                Sample {
                    x,
                    u,
                    x_next: law(x, u, h),
                },
                h,
            )
        })
        .unzip()
}

fn trained(n: usize) -> (GpEnhanced, GpEnhanced) {
    let (s, h) = draws(n, 21);
    let opts = GpEnhanced::default_options(4);
    let g = Gardiner::new(c()).unwrap();
    let with = GpEnhanced::train_history(g, &s, &h, GpEnhanced::history_kernel(), &opts).unwrap();
    let without = GpEnhanced::train(g, &s, GpEnhanced::default_kernel(), &opts).unwrap();
    (with, without)
}

#[test]
fn the_history_input_learns_what_the_state_alone_cannot() {
    let (with, without) = trained(120);
    assert!(with.history && !without.history);
    assert_eq!(with.gp.dim(), 3);
    assert_eq!((with.name(), without.name()), ("gph", "gp"));
    let (test, h) = draws(300, 77);
    let rmse = |f: &dyn Fn(&Sample, f64) -> f64| {
        (test
            .iter()
            .zip(&h)
            .map(|(s, &h)| (f(s, h) - s.x_next).powi(2))
            .sum::<f64>()
            / test.len() as f64)
            .sqrt()
    };
    let e_with = rmse(&|s, h| with.predict_at(s.x, s.u, h));
    let e_without = rmse(&|s, _| without.predict(s.x, s.u));
    // The history term is up to 0.08 * 0.15 * 0.45 = 5.4e-3 rad, its sd about 1.3e-3 rad:
    // the state-only model cannot remove it, the history model must.
    assert!(
        e_without > 1e-3,
        "the two-input model is off by {e_without}"
    );
    assert!(e_with < 0.25 * e_without, "{e_with} vs {e_without}");
    // The learned history slope is the law's, -0.08 u, inside the data.
    for (x, u, hh) in [(0.1, 0.2, 0.15), (0.2, 0.35, 0.25)] {
        let d = 1e-4;
        let slope = (with.predict_at(x, u, hh + d) - with.predict_at(x, u, hh - d)) / (2.0 * d);
        assert!(
            (slope + 0.08 * u).abs() < 0.25 * 0.08 * u,
            "dF/dh at ({x}, {u}, {hh}): {slope} vs {}",
            -0.08 * u
        );
    }
    // The variance grows away from the histories the data holds.
    let v_in = with.variance_at(0.1, 0.2, 0.15).unwrap();
    let v_out = with.variance_at(0.1, 0.2, 0.6).unwrap();
    assert!(v_out > 10.0 * v_in, "{v_in} -> {v_out}");
}

#[test]
fn history_predictions_agree_with_finite_differences_and_with_each_other() {
    let (with, _) = trained(60);
    let step = 1e-6;
    for (x, u, h) in [
        (0.05, 0.1, 0.12),
        (0.2, 0.3, 0.21),
        (0.25, 0.05, 0.1), // x > h: the history is x and moves with it
        (0.0, 0.4, 0.02),  // (at x = h exactly, h = max(h, x) has a kink)
    ] {
        let m = WithHistory {
            model: &with,
            loaded_max: h,
        };
        let (f, fx, fu) = m.predict_grad(x, u);
        assert_eq!(f, m.predict(x, u));
        let (mu, var) = m.predict_mean_var(x, u);
        // Two evaluation paths of the same mean: equal to rounding.
        assert!((mu - f).abs() <= 1e-10, "{mu} vs {f}");
        assert_eq!(var, m.variance(x, u));
        let dx = (m.predict(x + step, u) - m.predict(x - step, u)) / (2.0 * step);
        let du = (m.predict(x, u + step) - m.predict(x, u - step)) / (2.0 * step);
        assert!(
            (fx - dx).abs() < 1e-5,
            "dF/dx at ({x}, {u}, {h}): {fx} vs {dx}"
        );
        assert!(
            (fu - du).abs() < 1e-5,
            "dF/du at ({x}, {u}, {h}): {fu} vs {du}"
        );
        // The bare model is the model at the smallest history its state allows.
        assert_eq!(with.predict(x, u), with.predict_at(x, u, x.max(0.0)));
    }
}

#[test]
fn predictions_along_a_line_are_the_predictions_point_by_point() {
    let (with, _) = trained(60);
    let plain = gp_model();
    let (u0, du) = (0.0, 0.52 / 47.0);
    for (x, h) in [(0.0, 0.0), (0.1, 0.15), (0.3, 0.31)] {
        let hist = WithHistory {
            model: &with,
            loaded_max: h,
        };
        let models: [&dyn SpringbackModel; 3] = [&hist, &with, &plain];
        for m in models {
            let mut line = vec![0.0; 48];
            m.predict_line(x, u0, du, &mut line);
            for (k, &v) in line.iter().enumerate() {
                let want = m.predict(x, u0 + k as f64 * du);
                // The GP's line recurrence: 1e-12 of the mean's round-off scale, far inside.
                assert!(
                    (v - want).abs() <= 1e-11,
                    "{} at ({x}, {k}): {v} vs {want}",
                    m.name()
                );
            }
        }
    }
}

#[test]
fn a_model_without_the_history_input_ignores_it() {
    let gp = gp_model();
    for h in [0.0, 0.1, 0.5] {
        let m = WithHistory {
            model: &gp,
            loaded_max: h,
        };
        for (x, u) in [(0.0, 0.2), (0.15, 0.05), (0.3, 0.4)] {
            assert_eq!(m.predict(x, u), gp.predict(x, u));
            assert_eq!(m.predict_grad(x, u), gp.predict_grad(x, u));
            assert_eq!(m.predict_mean_var(x, u), gp.predict_mean_var(x, u));
        }
    }
}

#[test]
fn an_online_update_with_history_equals_a_refit_and_the_model_round_trips() {
    let (mut with, _) = trained(40);
    let (new, hs) = draws(5, 303);
    for (s, &h) in new.iter().zip(&hs) {
        with.observe_at(*s, h).unwrap();
    }
    assert_eq!(with.gp.len(), 45);
    // The same data factorised from scratch with the same hyperparameters.
    let fresh = with.gp.refit(|_| true).unwrap();
    for (x, u, h) in [(0.1, 0.2, 0.15), (0.28, 0.4, 0.4), (0.0, 0.1, 0.0)] {
        let a = with.gp.predict_mean_var(&[x, u, h]).unwrap();
        let b = fresh.predict_mean_var(&[x, u, h]).unwrap();
        assert!(
            (a.0 - b.0).abs() <= 1e-10 && (a.1 - b.1).abs() <= 1e-10,
            "{a:?} vs {b:?}"
        );
    }
    // A bad history is refused before it reaches the GP.
    let e = with.observe_at(new[0], f64::NAN).unwrap_err().to_string();
    assert!(e.contains("history"), "{e}");
    assert_eq!(with.gp.len(), 45);
    // Persisted and read back: the history input comes with it.
    let text = serde_json::to_string(&with).unwrap();
    assert!(text.contains("\"history\":true"));
    let back: GpEnhanced = serde_json::from_str(&text).unwrap();
    assert!(back.history);
    // (A read-back model is factorised afresh: the refit's predictions, to 1e-10.)
    let (a, b) = (
        back.predict_at(0.1, 0.2, 0.15),
        with.predict_at(0.1, 0.2, 0.15),
    );
    assert!((a - b).abs() <= 1e-10, "{a} vs {b}");
    // A two-input model's file does not name it and reads back as two-input.
    let plain = serde_json::to_string(&gp_model()).unwrap();
    assert!(!plain.contains("history"));
    assert!(!serde_json::from_str::<GpEnhanced>(&plain).unwrap().history);
}

#[test]
fn the_controllers_carry_each_webbings_history() {
    let (with, _) = trained(60);
    let models = Models {
        gardiner: Gardiner::new(c()).unwrap(),
        gp: None,
        gp_history: Some(std::sync::Arc::new(with.clone())),
    };
    let band = Band {
        target: 15f64.to_radians(),
        tolerance: 0.65f64.to_radians(),
        u_max: MpcProblem::paper().u_max,
        max_bends: 5,
    };
    for id in ["gph", "gph-chance", "gph-chance-online"] {
        let id: ControllerId = id.parse().unwrap();
        assert!(id.needs_history_gp() && !id.needs_gp(), "{id}");
        assert_eq!(id.to_string().parse::<ControllerId>().unwrap(), id);
        let mut ctl = AnyController::new(id, &models, &band).unwrap();
        assert_eq!(ctl.loaded_max(), Some(0.0), "{id}: a new webbing is virgin");
        ctl.start_history(0.2).unwrap();
        assert_eq!(ctl.loaded_max(), Some(0.2));
        // A bend inside the history leaves it; one past it raises it to the loaded angle.
        ctl.observe(0.15, 0.03, 0.15).unwrap();
        assert_eq!(ctl.loaded_max(), Some(0.2), "{id}");
        ctl.observe(0.15, 0.1, 0.22).unwrap();
        assert_eq!(ctl.loaded_max(), Some(0.15 + 0.1), "{id}");
        assert!(ctl.start_history(f64::INFINITY).is_err());
        // The decision depends on the history it was told.
        let mut a = AnyController::new(id, &models, &band).unwrap();
        let mut b = AnyController::new(id, &models, &band).unwrap();
        a.start_history(0.1).unwrap();
        b.start_history(0.22).unwrap();
        let (ua, _) = a.decide(0.1, &band).unwrap();
        let (ub, _) = b.decide(0.1, &band).unwrap();
        assert!(ua > 0.0 && ub > 0.0 && ua != ub, "{id}: {ua} vs {ub}");
        // The next webbing of a plate starts virgin again.
        let next = ctl.next_webbing(id, &models, &band).unwrap();
        assert_eq!(next.loaded_max(), Some(0.0), "{id}");
    }
    // Without a history model the gph ids are refused by name.
    let e = AnyController::new(
        "gph-chance".parse::<mpc::ControllerId>().unwrap(),
        &Models::gardiner(Gardiner::new(c()).unwrap()),
        &band,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("history-aware"), "{e}");
}
