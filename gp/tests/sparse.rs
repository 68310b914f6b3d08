//! The sparse GP (VFE / SGPR) against the exact GP and its own closed forms: with the inducing
//! inputs at the training inputs the bound is the exact log marginal likelihood and the
//! predictions are the exact ones; with fewer the bound lies below it; the bound's gradient
//! against central differences; the online update against a fit on all the data; restarts,
//! persistence and bad input.
use gp::{GaussianProcess, GpOptions, Hyper, Kernel, SparseGp, SparseOptions};

/// A smooth 2-D function with uniform noise (sd 0.05), `n` scattered points.
fn data(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut u = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut x = Vec::new();
    let mut y = Vec::new();
    for _ in 0..n {
        let (a, b) = (4.0 * u() - 2.0, 3.0 * u());
        x.extend([a, b]);
        y.push(
            (1.3 * a).sin() * (0.7 * b).cos() + 0.3 * a + 0.05 * 3f64.sqrt() * (2.0 * u() - 1.0),
        );
    }
    (x, y)
}

fn kernel(s2: f64, l: f64, n2: f64) -> Kernel {
    Kernel::constant_rbf_white(
        Hyper::new(s2, 1e-3, 1e3),
        Hyper::new(l, 1e-2, 1e2),
        Hyper::new(n2, 1e-6, 1.0),
    )
}

fn ard(s2: f64, l: [f64; 2], n2: f64) -> Kernel {
    Kernel::Sum(
        Box::new(Kernel::Product(
            Box::new(Kernel::Constant {
                variance: Hyper::new(s2, 1e-3, 1e3),
            }),
            Box::new(Kernel::Ard {
                length_scales: l.iter().map(|&v| Hyper::new(v, 1e-2, 1e2)).collect(),
            }),
        )),
        Box::new(Kernel::White {
            noise: Hyper::new(n2, 1e-6, 1.0),
        }),
    )
}

/// `kernel(1.1, 0.9, 0.02)` with the product's factors swapped: the same covariance, which the
/// bound's fast path does not recognise, so it goes through the kernel tree.
fn swapped() -> Kernel {
    Kernel::Sum(
        Box::new(Kernel::Product(
            Box::new(Kernel::Rbf {
                length_scale: Hyper::new(0.9, 1e-2, 1e2),
            }),
            Box::new(Kernel::Constant {
                variance: Hyper::new(1.1, 1e-3, 1e3),
            }),
        )),
        Box::new(Kernel::White {
            noise: Hyper::new(0.02, 1e-6, 1.0),
        }),
    )
}

fn fixed(inducing: usize, jitter: f64) -> SparseOptions {
    SparseOptions {
        inducing,
        optimize: false,
        jitter,
        ..SparseOptions::default()
    }
}

fn exact_fixed(k: Kernel, x: &[f64], y: &[f64], jitter: f64) -> GaussianProcess {
    let o = GpOptions {
        optimize: false,
        normalize_x: true,
        jitter,
        ..GpOptions::default()
    };
    GaussianProcess::fit(k, x, 2, y, &o).unwrap()
}

#[test]
fn with_every_training_input_inducing_the_bound_and_predictions_are_the_exact_gps() {
    let (x, y) = data(60);
    for k in [kernel(1.2, 0.8, 0.01), ard(0.7, [0.6, 1.4], 0.02)] {
        let jitter = 1e-9;
        let sp = SparseGp::fit(k.clone(), &x, 2, &y, None, &fixed(1000, jitter)).unwrap();
        assert_eq!(sp.inducing(), 60);
        let ex = exact_fixed(k, &x, &y, jitter);
        let (b, l) = (sp.bound().unwrap(), ex.log_marginal_likelihood());
        assert!(
            (b - l).abs() <= 1e-6 * l.abs().max(1.0),
            "bound {b} vs exact LML {l}"
        );
        for p in [[0.3, 1.1], [-1.7, 0.2], [1.9, 2.8], [3.0, 4.0]] {
            let (ms, vs) = sp.predict_mean_var(&p).unwrap();
            let (me, ve) = ex.predict_mean_var(&p).unwrap();
            assert!((ms - me).abs() <= 1e-6, "{p:?}: mean {ms} vs {me}");
            assert!(
                (vs - ve).abs() <= 1e-6 * ve.max(1e-3),
                "{p:?}: var {vs} vs {ve}"
            );
            assert!((sp.predict_mean(&p).unwrap() - ms).abs() < 1e-12);
        }
        assert!((sp.noise_variance() - ex.noise_variance()).abs() <= 1e-12 * ex.noise_variance());
    }
}

#[test]
fn with_fewer_inducing_inputs_the_bound_lies_below_the_exact_likelihood_and_rises_with_m() {
    let (x, y) = data(200);
    let k = kernel(1.0, 0.7, 0.01);
    let exact = exact_fixed(k.clone(), &x, &y, 1e-6).log_marginal_likelihood();
    let mut last = f64::NEG_INFINITY;
    for m in [4, 8, 16, 32, 64] {
        let sp = SparseGp::fit(k.clone(), &x, 2, &y, None, &fixed(m, 1e-6)).unwrap();
        let b = sp.bound().unwrap();
        assert!(
            b <= exact + 1e-6,
            "m {m}: bound {b} above the exact {exact}"
        );
        // k-means inputs are not nested, so the bound need not rise at every m, but over a
        // doubling of m it does on this smooth function.
        assert!(b > last, "m {m}: bound {b} after {last}");
        last = b;
    }
    assert!(
        exact - last < 0.05 * exact.abs(),
        "64 inducing inputs: {last} vs {exact}"
    );
}

#[test]
fn bound_gradient_matches_central_differences() {
    let (x, y) = data(80);
    // The paper's kernels go through the bound's fast path; the same covariance with the
    // product's factors swapped goes through the kernel tree.
    let swapped = swapped();
    let fast = kernel(1.1, 0.9, 0.02);
    {
        let a = SparseGp::fit(fast.clone(), &x, 2, &y, None, &fixed(20, 1e-6)).unwrap();
        let b = SparseGp::fit(swapped.clone(), &x, 2, &y, None, &fixed(20, 1e-6)).unwrap();
        let (fa, ga) = a.bound_at(&fast.theta(), &x, &y).unwrap();
        let t = swapped.theta();
        let (fb, gb) = b.bound_at(&t, &x, &y).unwrap();
        // theta orders: [s2, l, n2] and [l, s2, n2].
        assert!((fa - fb).abs() < 1e-9 * fa.abs(), "{fa} vs {fb}");
        for (i, j) in [(0, 1), (1, 0), (2, 2)] {
            assert!(
                (ga[i] - gb[j]).abs() < 1e-7 * ga[i].abs().max(1.0),
                "{ga:?} vs {gb:?}"
            );
        }
    }
    for k in [fast, ard(0.8, [0.7, 1.3], 0.03), swapped] {
        let sp = SparseGp::fit(k.clone(), &x, 2, &y, None, &fixed(20, 1e-6)).unwrap();
        let theta = k.theta();
        let (_, g) = sp.bound_at(&theta, &x, &y).unwrap();
        for j in 0..theta.len() {
            let h = 1e-5;
            let (mut tp, mut tm) = (theta.clone(), theta.clone());
            tp[j] += h;
            tm[j] -= h;
            let fd = (sp.bound_at(&tp, &x, &y).unwrap().0 - sp.bound_at(&tm, &x, &y).unwrap().0)
                / (2.0 * h);
            assert!(
                (g[j] - fd).abs() <= 1e-5 * fd.abs().max(1.0),
                "theta {j}: analytic {} vs central difference {fd}",
                g[j]
            );
        }
    }
}

#[test]
fn online_updates_equal_a_fit_on_all_the_data() {
    let (x, y) = data(120);
    let k = kernel(1.0, 0.8, 0.01);
    let o = SparseOptions {
        normalize_x: false,
        normalize_y: false,
        ..fixed(16, 1e-6)
    };
    let base = SparseGp::fit(k.clone(), &x[..2 * 100], 2, &y[..100], None, &o).unwrap();
    let z = base.inducing_inputs();
    let mut online = base.clone();
    for i in 100..120 {
        online.add_observation(&x[2 * i..2 * i + 2], y[i]).unwrap();
    }
    assert_eq!(online.len(), 120);
    assert!(online.bound().is_none());
    let full = SparseGp::fit(k, &x, 2, &y, Some(&z), &o).unwrap();
    for p in [[0.1, 0.4], [-1.2, 2.2], [1.5, 1.5]] {
        let (a, va) = online.predict_mean_var(&p).unwrap();
        let (b, vb) = full.predict_mean_var(&p).unwrap();
        assert!((a - b).abs() <= 1e-9, "{p:?}: {a} vs {b}");
        assert!((va - vb).abs() <= 1e-9, "{p:?}: {va} vs {vb}");
    }
}

#[test]
fn fitting_raises_the_bound_and_more_restarts_never_lower_it() {
    let (x, y) = data(150);
    let k = kernel(1.0, 1.0, 0.1);
    let start = SparseGp::fit(k.clone(), &x, 2, &y, None, &fixed(24, 1e-6))
        .unwrap()
        .bound()
        .unwrap();
    let fit = |restarts: usize| {
        let o = SparseOptions {
            inducing: 24,
            restarts,
            seed: 3,
            ..SparseOptions::default()
        };
        SparseGp::fit(k.clone(), &x, 2, &y, None, &o).unwrap()
    };
    let (b0, b4) = (fit(0).bound().unwrap(), fit(4).bound().unwrap());
    assert!(b0 > start + 1.0, "{b0} vs the start's {start}");
    assert!(b4 >= b0 - 1e-9, "{b4} vs {b0}");
    // The fitted model predicts the function: its RMSE on new points near the noise level.
    let (xt, yt) = data(300);
    let g = fit(4);
    let rmse = (yt
        .iter()
        .enumerate()
        .map(|(i, t)| (g.predict_mean(&xt[2 * i..2 * i + 2]).unwrap() - t).powi(2))
        .sum::<f64>()
        / yt.len() as f64)
        .sqrt();
    assert!(rmse < 0.1, "test RMSE {rmse}");
}

#[test]
fn save_and_load_round_trip() {
    let (x, y) = data(50);
    let g = SparseGp::fit(kernel(1.0, 0.8, 0.01), &x, 2, &y, None, &fixed(10, 1e-6)).unwrap();
    let back = SparseGp::from_json(&g.to_json().unwrap()).unwrap();
    for p in [[0.0, 0.0], [1.0, 2.0]] {
        assert_eq!(
            g.predict_mean_var(&p).unwrap(),
            back.predict_mean_var(&p).unwrap()
        );
    }
    assert!(SparseGp::from_json("{}").is_err());
}

#[test]
fn bad_input_gets_clear_errors() {
    let (x, mut y) = data(20);
    let o = fixed(8, 1e-6);
    let no_noise = Kernel::Product(
        Box::new(Kernel::Constant {
            variance: Hyper::new(1.0, 1e-3, 1e3),
        }),
        Box::new(Kernel::Rbf {
            length_scale: Hyper::new(1.0, 1e-2, 1e2),
        }),
    );
    let e = SparseGp::fit(no_noise, &x, 2, &y, None, &o).unwrap_err();
    assert!(e.to_string().contains("white-noise"), "{e}");
    assert!(SparseGp::fit(kernel(1.0, 1.0, 0.1), &x[..3], 2, &y, None, &o).is_err());
    let bad_m = SparseOptions {
        inducing: 0,
        ..o.clone()
    };
    assert!(SparseGp::fit(kernel(1.0, 1.0, 0.1), &x, 2, &y, None, &bad_m).is_err());
    assert!(SparseGp::fit(kernel(1.0, 1.0, 0.1), &x, 2, &y, Some(&[1.0, 2.0, 3.0]), &o).is_err());
    y[4] = f64::NAN;
    let e = SparseGp::fit(kernel(1.0, 1.0, 0.1), &x, 2, &y, None, &o).unwrap_err();
    assert!(e.to_string().contains("row 4"), "{e}");
}

#[test]
fn prediction_gradients_match_central_differences_and_refits_match_fits() {
    let (x, y) = data(90);
    let o = SparseOptions {
        inducing: 15,
        restarts: 1,
        ..SparseOptions::default()
    };
    let g = SparseGp::fit(ard(0.8, [0.7, 1.3], 0.03), &x, 2, &y, None, &o).unwrap();
    for p in [[0.2, 1.1], [-1.4, 2.5]] {
        let pr = g.predict(&p).unwrap();
        let mut mg = [0.0; 2];
        let m = g.predict_mean_grad(&p, &mut mg).unwrap();
        assert!((m - pr.mean).abs() < 1e-12);
        for d in 0..2 {
            let h = 1e-6;
            let (mut a, mut b) = (p, p);
            a[d] += h;
            b[d] -= h;
            let (ma, va) = g.predict_mean_var(&a).unwrap();
            let (mb, vb) = g.predict_mean_var(&b).unwrap();
            let (fm, fv) = ((ma - mb) / (2.0 * h), (va - vb) / (2.0 * h));
            assert!(
                (pr.mean_grad[d] - fm).abs() <= 1e-6 * fm.abs().max(1.0),
                "{p:?} {d}"
            );
            assert!((mg[d] - fm).abs() <= 1e-6 * fm.abs().max(1.0), "{p:?} {d}");
            assert!(
                (pr.variance_grad[d] - fv).abs() <= 1e-5 * fv.abs().max(1e-3),
                "{p:?} {d}: {} vs {fv}",
                pr.variance_grad[d]
            );
        }
        let (mv, vv) = g.predict_mean_var(&p).unwrap();
        assert!((mv - pr.mean).abs() < 1e-12 && (vv - pr.variance).abs() < 1e-12);
    }
    // A refit on every row is the model itself; dropping rows equals fitting without them
    // (same inducing inputs, hyperparameters and normalisation: fixed).
    let same = g.refit(|_| true).unwrap();
    let p = [0.5, 0.5];
    assert!((same.predict_mean(&p).unwrap() - g.predict_mean(&p).unwrap()).abs() < 1e-10);
    let raw = SparseOptions {
        normalize_x: false,
        normalize_y: false,
        ..fixed(15, 1e-6)
    };
    let all = SparseGp::fit(g.kernel().clone(), &x, 2, &y, None, &raw).unwrap();
    let dropped = all.refit(|i| i >= 10).unwrap();
    let direct = SparseGp::fit(
        g.kernel().clone(),
        &x[20..],
        2,
        &y[10..],
        Some(&all.inducing_inputs()),
        &raw,
    )
    .unwrap();
    assert!((dropped.predict_mean(&p).unwrap() - direct.predict_mean(&p).unwrap()).abs() < 1e-10);
    assert_eq!(dropped.len(), 80);
    // Refitting the hyperparameters from the optimum stays there.
    let again = g.refit_hyperparameters().unwrap();
    assert!(again.bound().unwrap() >= g.bound().unwrap() - 1e-6);
}

#[test]
fn restarts_on_a_subsample_reach_the_optimum_of_restarts_on_every_row() {
    let (x, y) = data(600);
    let fit = |restarts: usize, restart_rows: usize| {
        let o = SparseOptions {
            inducing: 24,
            restarts,
            restart_rows,
            seed: 5,
            ..SparseOptions::default()
        };
        SparseGp::fit(kernel(1.0, 1.0, 0.1), &x, 2, &y, None, &o).unwrap()
    };
    let all = fit(6, 0).bound().unwrap();
    let sub = fit(6, 150).bound().unwrap();
    let one = fit(0, 150).bound().unwrap();
    // The subsample picks the start; the search on every row then ends at the same optimum.
    assert!(
        (sub - all).abs() <= 1e-6 * all.abs(),
        "subsample {sub}, every row {all}"
    );
    assert!(sub >= one - 1e-6, "{sub} vs one start's {one}");
}

#[test]
fn the_kernel_tree_and_the_fast_path_predict_alike() {
    // The same covariance as the paper's kernel with the product's factors swapped goes through
    // the kernel tree everywhere; at the same fixed hyperparameters every prediction and
    // gradient agrees with the fast path's.
    let (x, y) = data(70);
    let fast = kernel(1.1, 0.9, 0.02);
    let swapped = swapped();
    let a = SparseGp::fit(fast, &x, 2, &y, None, &fixed(12, 1e-6)).unwrap();
    let mut b = SparseGp::fit(swapped, &x, 2, &y, None, &fixed(12, 1e-6)).unwrap();
    let mut a = a;
    for step in 0..2 {
        for p in [[0.4, 0.9], [-1.1, 2.0]] {
            let (pa, pb) = (a.predict(&p).unwrap(), b.predict(&p).unwrap());
            let close = |u: f64, v: f64| (u - v).abs() <= 1e-9 * (1.0 + u.abs());
            assert!(
                close(pa.mean, pb.mean) && close(pa.variance, pb.variance),
                "{step}"
            );
            for d in 0..2 {
                assert!(close(pa.mean_grad[d], pb.mean_grad[d]), "{step} {d}");
                assert!(
                    close(pa.variance_grad[d], pb.variance_grad[d]),
                    "{step} {d}"
                );
            }
            let (mut ga, mut gb) = ([0.0; 2], [0.0; 2]);
            let (ma, mb) = (
                a.predict_mean_grad(&p, &mut ga).unwrap(),
                b.predict_mean_grad(&p, &mut gb).unwrap(),
            );
            assert!(close(ma, mb) && close(ga[0], gb[0]) && close(ga[1], gb[1]));
        }
        a.add_observation(&[0.3, 1.2], 0.5).unwrap();
        b.add_observation(&[0.3, 1.2], 0.5).unwrap();
    }
}

#[test]
fn means_along_a_line_equal_the_point_by_point_means() {
    let (x, y) = data(90);
    for k in [
        kernel(1.1, 0.9, 0.02),
        ard(0.8, [0.7, 1.3], 0.03),
        swapped(),
    ] {
        let g = SparseGp::fit(k, &x, 2, &y, None, &fixed(20, 1e-6)).unwrap();
        for (dim, dt) in [(1, 0.01), (0, -0.03)] {
            let start = [0.3, 0.2];
            let mut line = vec![0.0; 48];
            g.predict_mean_line(&start, dim, dt, &mut line).unwrap();
            for (k, v) in line.iter().enumerate() {
                let mut p = start;
                p[dim] += k as f64 * dt;
                let m = g.predict_mean(&p).unwrap();
                assert!(
                    (v - m).abs() <= 1e-11 * (1.0 + m.abs()),
                    "dim {dim} k {k}: {v} vs {m}"
                );
            }
        }
        assert!(g
            .predict_mean_line(&[0.0, 0.0], 2, 0.1, &mut [0.0; 3])
            .is_err());
    }
}
