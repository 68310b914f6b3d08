//! Online conditioning: `add_observation` (rank-one growth of the Cholesky factor) against a
//! factorisation from scratch of the same data with the same hyperparameters.
use gp::{GaussianProcess, GpOptions, Hyper, Kernel};
use rand::{Rng, SeedableRng};

/// The paper's kernel with wide bounds.
fn paper_kernel() -> Kernel {
    Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1e-2, 1e-10, 1.0),
    )
}

/// Normalised inputs and targets, `restarts` random restarts seeded by `seed`.
fn options(restarts: usize, seed: u64) -> GpOptions {
    GpOptions {
        restarts,
        seed,
        normalize_x: true,
        normalize_y: true,
        ..GpOptions::default()
    }
}

fn data(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut x = Vec::new();
    let mut y = Vec::new();
    for _ in 0..n {
        let a: f64 = rng.random_range(0.0..0.6);
        let b: f64 = rng.random_range(-0.2..0.6);
        x.extend([a, b]);
        y.push((3.0 * a).sin() * 0.01 + 0.004 * b * b + rng.random_range(-1e-4..1e-4));
    }
    (x, y)
}

#[test]
fn online_additions_equal_a_refit_from_scratch() {
    let (v, l, w) = (
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1.0, 1e-5, 1e5),
        Hyper::new(1e-2, 1e-10, 1.0),
    );
    // The paper's kernel (the isotropic fast path) and the same kernel written in another
    // order, which takes the generic path.
    check(Kernel::constant_rbf_white(v, l, w));
    check(Kernel::Sum(
        Box::new(Kernel::White { noise: w }),
        Box::new(Kernel::Product(
            Box::new(Kernel::Rbf { length_scale: l }),
            Box::new(Kernel::Constant { variance: v }),
        )),
    ));
}

fn check(kernel: Kernel) {
    let (x, y) = data(120, 3);
    let opts = options(2, 5);
    let mut online = GaussianProcess::fit(kernel, &x[..2 * 100], 2, &y[..100], &opts).unwrap();
    let theta = online.kernel().theta();
    for i in 100..120 {
        online.add_observation(&x[2 * i..2 * i + 2], y[i]).unwrap();
    }
    assert_eq!(online.len(), 120);
    assert_eq!(online.kernel().theta(), theta, "no hyperparameter moved");
    let fresh = online.refit(|_| true).unwrap();
    let (tx, _) = data(50, 99);
    for p in tx.chunks(2) {
        let a = online.predict(p).unwrap();
        let b = fresh.predict(p).unwrap();
        assert!(
            (a.mean - b.mean).abs() <= 1e-10 * (1.0 + b.mean.abs()),
            "{} {}",
            a.mean,
            b.mean
        );
        assert!(
            (a.variance - b.variance).abs() <= 1e-10 * (1.0 + b.variance),
            "{} {}",
            a.variance,
            b.variance
        );
        let m = online.predict_mean(p).unwrap();
        assert!((m - b.mean).abs() <= 1e-10 * (1.0 + b.mean.abs()));
        let (m2, v2) = online.predict_mean_var(p).unwrap();
        assert!((m2 - a.mean).abs() <= 1e-12 * (1.0 + a.mean.abs()));
        assert!((v2 - a.variance).abs() <= 1e-12 * (1.0 + a.variance));
    }
    assert!(
        (online.log_marginal_likelihood() - fresh.log_marginal_likelihood()).abs()
            <= 1e-8 * fresh.log_marginal_likelihood().abs()
    );
    // A new observation pulls the mean towards it by the gain var / (var + noise), in (0, 1),
    // and shrinks the variance there by the same factor: var' = var (1 - gain).
    let q = [0.3, 0.55];
    let before = online.predict(&q).unwrap();
    online.add_observation(&q, before.mean + 0.002).unwrap();
    let after = online.predict(&q).unwrap();
    let gain = (after.mean - before.mean) / 0.002;
    assert!(gain > 0.0 && gain < 1.0, "gain {gain}");
    let expect = before.variance * (1.0 - gain);
    assert!(
        (after.variance - expect).abs() <= 1e-6 * before.variance,
        "{} vs {expect}",
        after.variance
    );
    // Bad input is refused and leaves the model unchanged.
    assert!(online.add_observation(&[f64::NAN, 0.0], 0.0).is_err());
    assert!(online.add_observation(&[0.1, 0.1], f64::INFINITY).is_err());
    assert!(online.add_observation(&[0.1], 0.0).is_err());
    assert_eq!(online.len(), 121);
}

#[test]
fn hundreds_of_additions_keep_the_variance_of_a_fresh_factorisation() {
    // Every addition grows the factor and the whitened targets by one row; after 300 of them
    // on a model fitted on 20 points, the mean and the variance must still be those of a
    // factorisation from scratch of all 320 (no drift accumulates).
    let (x, y) = data(320, 11);
    let opts = options(1, 3);
    let mut online = GaussianProcess::fit(paper_kernel(), &x[..40], 2, &y[..20], &opts).unwrap();
    for i in 20..320 {
        online.add_observation(&x[2 * i..2 * i + 2], y[i]).unwrap();
    }
    let fresh = online.refit(|_| true).unwrap();
    let prior = fresh.prior_variance();
    let (tx, _) = data(40, 12);
    for p in tx.chunks(2) {
        let (m, v) = online.predict_mean_var(p).unwrap();
        let b = fresh.predict(p).unwrap();
        assert!(
            (m - b.mean).abs() <= 1e-10 * (1.0 + b.mean.abs()),
            "{m} vs {}",
            b.mean
        );
        assert!(
            (v - b.variance).abs() <= 1e-9 * prior,
            "variance {v} vs {} (prior {prior})",
            b.variance
        );
    }
}

#[test]
fn a_grown_model_saves_and_loads_as_itself() {
    // add_observation keeps the fit's normalisation; a save and load must keep it too (it used
    // to be recomputed from the grown data, which moved predictions by ~1e-6).
    let x: Vec<f64> = (0..30).map(|i| i as f64 / 29.0).collect();
    let y: Vec<f64> = x.iter().map(|v| (5.0 * v).sin()).collect();
    let k = Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-3, 1e3),
        Hyper::new(0.3, 1e-2, 1e2),
        Hyper::new(1e-4, 1e-10, 1e-1),
    );
    let opts = GpOptions {
        normalize_x: true,
        ..GpOptions::default()
    };
    let mut gp = GaussianProcess::fit(k, &x, 1, &y, &opts).unwrap();
    // Observations far from the data's mean shift what a recomputed normalisation would be.
    for i in 0..10 {
        let xi = 1.0 + 0.05 * i as f64;
        gp.add_observation(&[xi], 2.0 + (5.0 * xi).sin()).unwrap();
    }
    let back = GaussianProcess::from_json(&gp.to_json().unwrap()).unwrap();
    let fresh = gp.refit(|_| true).unwrap();
    for p in [0.1, 0.5, 0.97, 1.2, 1.6] {
        let (a, b, c) = (
            gp.predict(&[p]).unwrap(),
            back.predict(&[p]).unwrap(),
            fresh.predict(&[p]).unwrap(),
        );
        assert_eq!(b, c, "the load conditions as a refit does");
        let scale = gp.mean_roundoff_scale(&[p]).unwrap().max(1.0);
        assert!((a.mean - b.mean).abs() < 1e-10 * scale, "{a:?} vs {b:?}");
        assert!((a.variance - b.variance).abs() < 1e-10, "{a:?} vs {b:?}");
    }
    assert_eq!(back.len(), 40);
    // A file from before the normalisation was stored still loads (recomputed, as then).
    let mut v: serde_json::Value = serde_json::from_str(&gp.to_json().unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("normalisation");
    let old = GaussianProcess::from_json(&v.to_string()).unwrap();
    assert_eq!(old.len(), 40);
    // A broken one is refused.
    v["normalisation"] =
        serde_json::json!({"x_mean": [0.0], "x_std": [0.0], "y_mean": 0.0, "y_std": 1.0});
    assert!(GaussianProcess::from_json(&v.to_string()).is_err());
}

#[test]
fn a_hyperparameter_refit_of_a_grown_model_is_a_fit_of_its_data() {
    // A model fitted on 60 points and grown by 40 observations whose law differs (a larger
    // amplitude, as a batch off the training data): the refit from its own hyperparameters
    // is the maximum-likelihood fit of all 100 points from that start (the same kernel,
    // bit for bit), its likelihood at least the grown model's, and its noise estimate moved.
    let (x, mut y) = data(100, 7);
    for v in &mut y[60..] {
        *v *= 3.0;
    }
    let opts = options(2, 5);
    let mut grown = GaussianProcess::fit(paper_kernel(), &x[..120], 2, &y[..60], &opts).unwrap();
    for i in 60..100 {
        grown.add_observation(&x[2 * i..2 * i + 2], y[i]).unwrap();
    }
    let refit = grown.refit_hyperparameters().unwrap();
    let direct = GaussianProcess::fit(
        grown.kernel().clone(),
        &x,
        2,
        &y,
        &GpOptions {
            restarts: 0,
            ..opts.clone()
        },
    )
    .unwrap();
    assert_eq!(refit.kernel().theta(), direct.kernel().theta());
    assert_eq!(
        refit.log_marginal_likelihood().to_bits(),
        direct.log_marginal_likelihood().to_bits()
    );
    // The grown model's likelihood is that of its data with its hyperparameters after a
    // renormalisation; compare on one footing, the refit's normalisation.
    let at_start = refit.lml_at(&grown.kernel().theta()).unwrap().0;
    assert!(
        refit.log_marginal_likelihood() >= at_start - 1e-9,
        "{} < {at_start}",
        refit.log_marginal_likelihood()
    );
    assert_ne!(refit.kernel().theta(), grown.kernel().theta());
    assert_eq!(refit.len(), 100);
}
