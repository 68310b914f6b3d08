//! The stacked (multi-fidelity) GP-enhanced model: a GP on the residuals of a frozen base
//! model learns what expensive data adds, with variance the sum of the two GPs', gradients
//! that match finite differences, and online updates against the base's prediction.
mod common;
use common::{c, gp_model, true_law};

use mpc::{GpEnhanced, Sample, SpringbackModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The "high-fidelity" plant: the base's true law plus a smooth offset that grows with the
/// bend (a stiffer 3-D webbing keeps less of each bend).
fn high(x: f64, u: f64) -> f64 {
    true_law(x, u) - 0.03 * u * u - 0.002
}

fn samples(n: usize, seed: u64) -> Vec<Sample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let x = rng.random_range(0.0..0.3);
            let u = rng.random_range(0.05..0.5);
            Sample {
                x,
                u,
                x_next: high(x, u),
            }
        })
        .collect()
}

/// The RMSE of `m`'s predictions on `test` [rad].
fn rmse(m: &GpEnhanced, test: &[Sample]) -> f64 {
    (test
        .iter()
        .map(|s| (m.predict(s.x, s.u) - s.x_next).powi(2))
        .sum::<f64>()
        / test.len() as f64)
        .sqrt()
}

fn stacked() -> GpEnhanced {
    let mut opts = GpEnhanced::default_options(5);
    opts.restarts = 2;
    GpEnhanced::train_on(
        gp_model(),
        &samples(30, 7),
        GpEnhanced::default_kernel(),
        &opts,
    )
    .unwrap()
}

#[test]
fn thirty_expensive_bends_correct_the_cheap_model() {
    let base = gp_model();
    let top = stacked();
    let test = samples(200, 99);
    let rmse = |m: &GpEnhanced| rmse(m, &test);
    let (b, t) = (rmse(&base), rmse(&top));
    // The offset is 0.002-0.0095 rad over the range; the stacked model removes most of it.
    assert!(b > 0.003, "the base is off by {b} rad");
    assert!(t < 0.2 * b, "stacked {t} rad against the base's {b} rad");
    assert!(top.base.is_some());
    assert_eq!(top.gardiner.c, c());
}

#[test]
fn variance_is_the_sum_and_gradients_match_finite_differences() {
    let top = stacked();
    let base = top.base.as_deref().unwrap();
    for &(x, u) in &[(0.0, 0.1), (0.1, 0.3), (0.25, 0.45), (0.05, 0.6)] {
        let v = top.variance(x, u).unwrap();
        let own = top.gp.predict_mean_var(&[x, u]).unwrap().1;
        let vb = base.variance(x, u).unwrap();
        assert!(
            (v - (own + vb)).abs() <= 1e-12 * v.max(1e-30),
            "{v} vs {own} + {vb}"
        );
        let (m, vv) = top.predict_mean_var(x, u);
        assert!((m - top.predict(x, u)).abs() < 1e-14 && (vv.unwrap() - v).abs() < 1e-16);
        let (f, fx, fu) = top.predict_grad(x, u);
        assert!((f - m).abs() < 1e-14);
        let h = 1e-6;
        let dx = (top.predict(x + h, u) - top.predict(x - h, u)) / (2.0 * h);
        let du = (top.predict(x, u + h) - top.predict(x, u - h)) / (2.0 * h);
        assert!(
            (fx - dx).abs() < 1e-6 * (1.0 + dx.abs()),
            "dF/dx {fx} vs {dx}"
        );
        assert!(
            (fu - du).abs() < 1e-6 * (1.0 + du.abs()),
            "dF/du {fu} vs {du}"
        );
    }
    let bound = top.variance_bound().unwrap();
    assert!((bound - top.gp.prior_variance() - base.variance_bound().unwrap()).abs() < 1e-15);
}

#[test]
fn an_observed_bend_is_learned_against_the_base_and_survives_serde() {
    let mut top = stacked();
    // Saved and loaded as fitted, the stacked model predicts the same bits. (After online
    // updates a saved GP re-normalises its data on load, so it is compared before them.)
    let back: GpEnhanced = serde_json::from_str(&serde_json::to_string(&top).unwrap()).unwrap();
    assert_eq!(back.predict(0.1, 0.2), top.predict(0.1, 0.2));
    assert_eq!(back.variance(0.1, 0.2), top.variance(0.1, 0.2));
    let (x, u) = (0.12, 0.33);
    let truth = high(x, u) + 0.004;
    let before = (top.predict(x, u) - truth).abs();
    top.observe(Sample {
        x,
        u,
        x_next: truth,
    })
    .unwrap();
    let after = (top.predict(x, u) - truth).abs();
    assert!(after < 0.5 * before, "{before} -> {after} rad");
    // A plain model's file has no `base` key: files written before stacking still load.
    let plain = serde_json::to_value(gp_model()).unwrap();
    assert!(plain.get("base").is_none());
}

#[test]
fn the_stacked_model_takes_either_gp() {
    // A sparse residual GP (16 inducing inputs for 30 bends) on the exact base, and the
    // exact one on the same base: both remove most of the base's offset.
    use mpc::{GpFit, GpKind};
    let base = gp_model();
    let test = samples(200, 99);
    let rmse = |m: &GpEnhanced| rmse(m, &test);
    let mut opts = GpEnhanced::default_options(5);
    opts.restarts = 2;
    let fit = GpFit {
        kind: GpKind::Sparse,
        inducing: 16,
    };
    let top = GpEnhanced::train_on_fit(
        base.clone(),
        &samples(30, 7),
        GpEnhanced::default_kernel(),
        &opts,
        fit,
    )
    .unwrap();
    assert_eq!(top.gp.kind(), "sparse");
    let (b, t) = (rmse(&base), rmse(&top));
    assert!(
        t < 0.2 * b,
        "sparse stacked {t} rad against the base's {b} rad"
    );
    println!(
        "base {b}, exact stacked {}, sparse stacked {t} rad",
        rmse(&stacked())
    );
    // Its variance is the sum of the two GPs' too.
    let (x, u) = (0.1, 0.3);
    let v = top.variance(x, u).unwrap();
    let vb = base.variance(x, u).unwrap();
    assert!(v > vb, "{v} vs the base's {vb}");
}
