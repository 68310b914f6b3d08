//! The invariants scikit-learn's `test_gpr.py` checks, ported: interpolation, likelihood
//! improvement, analytic gradient vs finite differences, std^2 = diag(cov), restarts never
//! lower the optimum, normalised vs raw fits, a hand-derived likelihood, prediction gradients,
//! and bad input.
use gp::{GaussianProcess, GpError, GpOptions, Hyper, Kernel, ScaledRbf};

/// `f(x) = x sin(x)` on 1-D points, as in scikit-learn's tests.
fn data_1d() -> (Vec<f64>, Vec<f64>) {
    let x = vec![1.0, 3.0, 5.0, 6.0, 7.0, 8.0];
    let y = x.iter().map(|v: &f64| v * v.sin()).collect();
    (x, y)
}

/// `data_2d` with deterministic pseudo-noise of sd ~0.05 on the targets, so that the noise
/// variance has an interior optimum (a well-posed likelihood, like measured data).
fn data_2d_noisy() -> (Vec<f64>, Vec<f64>) {
    let (x, mut y) = data_2d();
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    for v in &mut y {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v += 0.05 * 3f64.sqrt() * (2.0 * (s >> 11) as f64 / (1u64 << 53) as f64 - 1.0);
    }
    (x, y)
}

/// A 2-D smooth function on a scattered grid (like the springback residual's inputs).
fn data_2d() -> (Vec<f64>, Vec<f64>) {
    let mut x = Vec::new();
    let mut y = Vec::new();
    for i in 0..7 {
        for j in 0..6 {
            let a = i as f64 * 0.5 + 0.1 * j as f64;
            let b = j as f64 * 0.7 - 0.05 * i as f64;
            x.extend([a, b]);
            y.push((a * 0.8).sin() * (0.5 * b).cos() + 0.1 * a);
        }
    }
    (x, y)
}

fn rbf_kernel() -> Kernel {
    Kernel::Product(
        Box::new(Kernel::Constant {
            variance: Hyper::new(1.0, 1e-3, 1e3),
        }),
        Box::new(Kernel::Rbf {
            length_scale: Hyper::new(1.0, 1e-2, 1e2),
        }),
    )
}

fn noisy_kernel() -> Kernel {
    Kernel::constant_rbf_white(
        Hyper::new(1.0, 1e-3, 1e3),
        Hyper::new(1.0, 1e-2, 1e2),
        Hyper::new(1e-2, 1e-8, 1.0),
    )
}

/// `variance * ARD(lengths) + White(noise)` with the product's factors swapped, so that no fast
/// path recognises it: the generic kernel-tree evaluation. Its log-hyperparameters come in the
/// order lengths, variance, noise.
/// `s2 ARD(l) + n2 delta` with the factors in the other order and a fixed unit constant among
/// them: the same covariance, which the scaled-RBF recognition refuses (two constants), so it
/// goes through the kernel tree, an independent implementation of every quantity.
fn generic_ard(variance: Hyper, lengths: Vec<Hyper>, noise: Hyper) -> Kernel {
    Kernel::Sum(
        Box::new(Kernel::Product(
            Box::new(Kernel::Product(
                Box::new(Kernel::Ard {
                    length_scales: lengths,
                }),
                Box::new(Kernel::Constant {
                    variance: Hyper::fixed(1.0),
                }),
            )),
            Box::new(Kernel::Constant { variance }),
        )),
        Box::new(Kernel::White { noise }),
    )
}

fn ard_kernel() -> Kernel {
    Kernel::Sum(
        Box::new(Kernel::Product(
            Box::new(Kernel::Constant {
                variance: Hyper::new(1.0, 1e-3, 1e3),
            }),
            Box::new(Kernel::Ard {
                length_scales: vec![Hyper::new(1.0, 1e-2, 1e2), Hyper::new(1.0, 1e-2, 1e2)],
            }),
        )),
        Box::new(Kernel::White {
            noise: Hyper::new(1e-3, 1e-8, 1.0),
        }),
    )
}

fn opts(restarts: usize) -> GpOptions {
    GpOptions {
        restarts,
        ..GpOptions::default()
    }
}

#[test]
fn interpolates_noise_free_training_data() {
    let (x, y) = data_1d();
    for kernel in [rbf_kernel()] {
        let gp = GaussianProcess::fit(kernel, &x, 1, &y, &opts(3)).unwrap();
        for (xi, yi) in x.iter().zip(&y) {
            let p = gp.predict(&[*xi]).unwrap();
            assert!(
                (p.mean - yi).abs() < 1e-6 * (1.0 + yi.abs()),
                "{} vs {yi}",
                p.mean
            );
            assert!(p.std() < 1e-3, "std at a training point: {}", p.std());
        }
    }
}

#[test]
fn likelihood_rises_after_fitting() {
    // The noise-free kernel on the 1-D data, the noisy ones on noisy 2-D data: with noise-free
    // targets the noise variance runs to its lower bound, the Gram matrix's condition number
    // to ~1e11, and the likelihood's round-off (~1e-5) then stops any line search short of a
    // 1e-3 gradient.
    let (x1, y1) = data_1d();
    let (x2, y2) = data_2d_noisy();
    for (kernel, x, y, dim) in [
        (rbf_kernel(), &x1, &y1, 1),
        (noisy_kernel(), &x2, &y2, 2),
        (ard_kernel(), &x2, &y2, 2),
    ] {
        let fixed = GaussianProcess::fit(
            kernel.clone(),
            x,
            dim,
            y,
            &GpOptions {
                optimize: false,
                ..opts(0)
            },
        )
        .unwrap();
        let fitted = GaussianProcess::fit(kernel, x, dim, y, &opts(2)).unwrap();
        assert!(fitted.log_marginal_likelihood() > fixed.log_marginal_likelihood());
        // At the optimum the gradient vanishes or points out of the box at an active bound.
        let theta = fitted.kernel().theta();
        let bounds = fitted.kernel().log_bounds();
        let (_, g) = fitted.lml_at(&theta).unwrap();
        for ((t, gj), (lo, hi)) in theta.iter().zip(&g).zip(&bounds) {
            let at_lo = (t - lo).abs() < 1e-6 && *gj < 0.0;
            let at_hi = (t - hi).abs() < 1e-6 && *gj > 0.0;
            assert!(
                gj.abs() < 1e-3 || at_lo || at_hi,
                "gradient {gj} at theta {t} in ({lo}, {hi})"
            );
        }
    }
}

#[test]
fn analytic_lml_gradient_matches_finite_differences() {
    // The noise-free kernel on the well-conditioned 1-D data, the noisy ones on the 2-D data
    // (a noise-free Gram matrix of 42 smooth points is too ill-conditioned for these checks).
    let (x1, y1) = data_1d();
    let (x2, y2) = data_2d();
    for (kernel, x, y, dim) in [
        (rbf_kernel(), &x1, &y1, 1),
        (noisy_kernel(), &x2, &y2, 2),
        (ard_kernel(), &x2, &y2, 2),
    ] {
        let gp = GaussianProcess::fit(
            kernel,
            x,
            dim,
            y,
            &GpOptions {
                optimize: false,
                ..opts(0)
            },
        )
        .unwrap();
        let theta0 = gp.kernel().theta();
        for shift in [0.0, 0.3, -0.4] {
            let theta: Vec<f64> = theta0.iter().map(|t| t + shift).collect();
            let (_, g) = gp.lml_at(&theta).unwrap();
            for j in 0..theta.len() {
                let h = 1e-5;
                let f = |d: f64| {
                    let mut t = theta.clone();
                    t[j] += d;
                    gp.lml_at(&t).unwrap().0
                };
                let fd = (f(h) - f(-h)) / (2.0 * h);
                assert!(
                    (g[j] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                    "d/dtheta_{j}: {} vs fd {fd}",
                    g[j]
                );
            }
        }
    }
}

#[test]
fn std_squared_equals_covariance_diagonal() {
    let (x, y) = data_2d();
    let gp = GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &opts(1)).unwrap();
    let test = [0.3, 0.2, 1.7, 2.2, 3.9, -0.4, 2.5, 1.0];
    let (mean, cov) = gp.predict_cov(&test).unwrap();
    for (i, p) in test.chunks(2).enumerate() {
        let pr = gp.predict(p).unwrap();
        assert!(
            (pr.variance - cov[(i, i)]).abs() < 1e-10,
            "{} vs {}",
            pr.variance,
            cov[(i, i)]
        );
        let scale = gp.mean_roundoff_scale(p).unwrap();
        assert!((pr.mean - mean[i]).abs() < 1e-14 * scale.max(1.0));
        // The fast path sums in another order with a SIMD exp: compare on the sum's own
        // round-off scale (sum of |alpha_i k_i|), not the mean's.
        let scale = gp.mean_roundoff_scale(p).unwrap();
        let d = (gp.predict_mean(p).unwrap() - mean[i]).abs();
        eprintln!("mean diff {d:e}, round-off scale {scale:e}");
        assert!(d < 1e-14 * scale.max(1.0), "{d} vs scale {scale}");
    }
}

#[test]
fn more_restarts_never_lower_the_optimum() {
    let (x, y) = data_2d();
    let mut last = f64::NEG_INFINITY;
    for restarts in [0, 1, 3, 6] {
        let gp = GaussianProcess::fit(ard_kernel(), &x, 2, &y, &opts(restarts)).unwrap();
        let lml = gp.log_marginal_likelihood();
        assert!(lml >= last - 1e-9, "restarts {restarts}: {lml} < {last}");
        last = lml;
    }
}

#[test]
fn normalised_and_raw_fits_agree() {
    // With a fitted signal variance, normalising y only reparametrises the model (scikit-learn's
    // test_y_normalization): the predictions agree.
    let (x, y) = data_2d();
    let y_shifted: Vec<f64> = y.iter().map(|v| 3.0 * v + 0.5).collect();
    let raw = GaussianProcess::fit(
        noisy_kernel(),
        &x,
        2,
        &y_shifted,
        &GpOptions {
            normalize_y: false,
            ..opts(3)
        },
    )
    .unwrap();
    let norm = GaussianProcess::fit(
        noisy_kernel(),
        &x,
        2,
        &y_shifted,
        &GpOptions {
            normalize_y: true,
            normalize_x: true,
            ..opts(3)
        },
    )
    .unwrap();
    for p in [[0.3, 0.2], [1.7, 2.2], [2.5, 1.0]] {
        let (a, b) = (raw.predict(&p).unwrap(), norm.predict(&p).unwrap());
        assert!((a.mean - b.mean).abs() < 2e-2, "{} vs {}", a.mean, b.mean);
    }
}

#[test]
fn hand_derived_likelihood_of_two_points() {
    // k = s2 exp(-r^2/(2 l^2)) + n2 delta; two points at distance 1, s2 = 1, l = 1, n2 = 0.1.
    // K = [[1.1, e], [e, 1.1]], e = exp(-1/2); det = 1.21 - e^2;
    // y^T K^-1 y for y = (1, -1): 2 (1.1 + e) / det.
    let k = Kernel::constant_rbf_white(Hyper::fixed(1.0), Hyper::fixed(1.0), Hyper::fixed(0.1));
    let gp = GaussianProcess::fit(
        k,
        &[0.0, 1.0],
        1,
        &[1.0, -1.0],
        &GpOptions {
            normalize_y: false,
            jitter: 0.0,
            ..opts(0)
        },
    )
    .unwrap();
    let e = (-0.5f64).exp();
    let det = 1.21 - e * e;
    let quad = 2.0 * (1.1 + e) / det;
    let lml = -0.5 * quad - 0.5 * det.ln() - (2.0 * std::f64::consts::PI).ln();
    assert!(
        (gp.log_marginal_likelihood() - lml).abs() < 1e-12,
        "{} vs {lml}",
        gp.log_marginal_likelihood()
    );
}

#[test]
fn prediction_gradients_match_finite_differences() {
    let (x, y) = data_2d();
    for (kernel, nx) in [(noisy_kernel(), true), (ard_kernel(), false)] {
        let gp = GaussianProcess::fit(
            kernel,
            &x,
            2,
            &y,
            &GpOptions {
                normalize_x: nx,
                ..opts(1)
            },
        )
        .unwrap();
        for p in [[0.31, 0.22], [1.7, 2.2], [2.9, 3.1]] {
            let pr = gp.predict(&p).unwrap();
            for d in 0..2 {
                // Five-point stencil with a moderate step: the near-interpolating posterior
                // mean cancels large alpha_i k_i terms, so a tiny step drowns in round-off.
                let h = 1e-4;
                let at = |t: f64| {
                    let mut a = p;
                    a[d] += t;
                    gp.predict(&a).unwrap()
                };
                let (p2, p1, m1, m2) = (at(2.0 * h), at(h), at(-h), at(-2.0 * h));
                let fm = (-p2.mean + 8.0 * p1.mean - 8.0 * m1.mean + m2.mean) / (12.0 * h);
                let fv = (-p2.variance + 8.0 * p1.variance - 8.0 * m1.variance + m2.variance)
                    / (12.0 * h);
                assert!(
                    (pr.mean_grad[d] - fm).abs() < 1e-6 * (1.0 + fm.abs()),
                    "mean grad {d}: {} vs {fm}",
                    pr.mean_grad[d]
                );
                assert!(
                    (pr.variance_grad[d] - fv).abs() < 1e-6 * (1.0 + fv.abs()),
                    "var grad {d}: {} vs {fv}",
                    pr.variance_grad[d]
                );
            }
        }
    }
}

#[test]
fn save_and_load_round_trip() {
    let (x, y) = data_2d();
    let gp = GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &opts(2)).unwrap();
    let back = GaussianProcess::from_json(&gp.to_json().unwrap()).unwrap();
    assert_eq!(back.kernel(), gp.kernel());
    for p in [[0.3, 0.2], [1.7, 2.2]] {
        assert_eq!(back.predict(&p).unwrap(), gp.predict(&p).unwrap());
    }
    assert!(matches!(
        GaussianProcess::from_json("{not json"),
        Err(GpError::Io(_))
    ));
}

#[test]
fn bad_input_gets_clear_errors() {
    let k = rbf_kernel;
    let o = opts(0);
    // A theta of the wrong length is an error and leaves the kernel as it was.
    let mut kk = noisy_kernel();
    let before = kk.theta();
    assert!(matches!(kk.set_theta(&[0.0]), Err(GpError::Options(_))));
    assert_eq!(kk.theta(), before);
    assert_eq!(
        GaussianProcess::fit(k(), &[], 1, &[], &o).unwrap_err(),
        GpError::EmptyData
    );
    assert!(matches!(
        GaussianProcess::fit(k(), &[1.0, 2.0, 3.0], 2, &[1.0, 2.0], &o),
        Err(GpError::ShapeMismatch { .. })
    ));
    assert_eq!(
        GaussianProcess::fit(k(), &[1.0, f64::NAN], 1, &[1.0, 2.0], &o).unwrap_err(),
        GpError::NonFinite {
            what: "input",
            row: 1
        }
    );
    assert_eq!(
        GaussianProcess::fit(k(), &[1.0, 2.0], 1, &[1.0, f64::INFINITY], &o).unwrap_err(),
        GpError::NonFinite {
            what: "target",
            row: 1
        }
    );
    // Duplicate inputs with different targets and no noise: the jitter ladder rescues the
    // factorisation and reports the jitter it needed.
    let dup = GaussianProcess::fit(
        k(),
        &[1.0, 1.0, 2.0],
        1,
        &[0.0, 1.0, 2.0],
        &GpOptions {
            optimize: false,
            jitter: 0.0,
            ..o.clone()
        },
    )
    .unwrap();
    assert!(dup.jitter_used() > 0.0);
    let bad_kernel = Kernel::Rbf {
        length_scale: Hyper::new(-1.0, 1e-2, 1e2),
    };
    assert!(matches!(
        GaussianProcess::fit(bad_kernel, &[1.0], 1, &[1.0], &o),
        Err(GpError::Kernel(_))
    ));
    let gp = GaussianProcess::fit(k(), &[1.0, 2.0], 1, &[1.0, 2.0], &o).unwrap();
    assert!(matches!(
        gp.predict(&[1.0, 2.0]),
        Err(GpError::ShapeMismatch { .. })
    ));
    assert!(matches!(
        gp.predict_mean(&[f64::NAN]),
        Err(GpError::NonFinite { .. })
    ));
}

#[test]
fn mean_gradient_fast_path_matches_the_full_prediction_and_finite_differences() {
    let (x, y) = data_2d();
    for kernel in [noisy_kernel(), ard_kernel()] {
        let gp = GaussianProcess::fit(kernel, &x, 2, &y, &opts(1)).unwrap();
        for p in [[0.3, 0.2], [1.7, 2.2], [3.9, -0.4]] {
            let full = gp.predict(&p).unwrap();
            let mut g = [0.0; 2];
            let m = gp.predict_mean_grad(&p, &mut g).unwrap();
            assert_eq!(m, gp.predict_mean(&p).unwrap(), "same mean, same bits");
            let scale = gp.mean_roundoff_scale(&p).unwrap();
            assert!(
                (m - full.mean).abs() <= 1e-14 * scale.max(1.0),
                "{m} vs {}",
                full.mean
            );
            for d in 0..2 {
                // Both are the same cancelling sum in a different order: round-off is relative
                // to the largest term, at least the gradient's largest component.
                let scale = full
                    .mean_grad
                    .iter()
                    .fold(scale.max(1.0), |a, v| a.max(v.abs()));
                assert!(
                    (g[d] - full.mean_grad[d]).abs() < 1e-10 * scale,
                    "{g:?} vs {:?}",
                    full.mean_grad
                );
                // Five-point stencil, moderate step (the near-interpolating mean cancels large
                // alpha_i k_i terms; see prediction_gradients_match_finite_differences).
                let h = 1e-4;
                let at = |t: f64| {
                    let mut a = p;
                    a[d] += t;
                    gp.predict_mean(&a).unwrap()
                };
                let fd = (-at(2.0 * h) + 8.0 * at(h) - 8.0 * at(-h) + at(-2.0 * h)) / (12.0 * h);
                assert!(
                    (g[d] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                    "d{d}: {} vs fd {fd}",
                    g[d]
                );
            }
        }
        let mut wrong = [0.0; 3];
        assert!(gp.predict_mean_grad(&[0.0, 0.0], &mut wrong).is_err());
    }
}

#[test]
fn parallel_restarts_give_the_same_fit_on_any_thread_count() {
    let (x, y) = data_2d_noisy();
    let fit = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &opts(6)).unwrap())
    };
    let (a, b, c) = (fit(1), fit(2), fit(3));
    assert_eq!(a.kernel().theta(), b.kernel().theta());
    assert_eq!(a.kernel().theta(), c.kernel().theta());
    assert_eq!(a.log_marginal_likelihood(), c.log_marginal_likelihood());
}

#[test]
fn isotropic_fast_paths_agree_with_the_generic_kernel_evaluation() {
    // The same covariance written as ARD with equal length scales and a unit constant (no fast
    // path recognises it) goes through the generic kernel-tree evaluation: an independent
    // implementation of every prediction.
    let (x, y) = data_2d_noisy();
    let (v, l, n) = (1.7, 0.8, 0.02);
    let iso = Kernel::constant_rbf_white(Hyper::fixed(v), Hyper::fixed(l), Hyper::fixed(n));
    let ard = generic_ard(
        Hyper::fixed(v),
        vec![Hyper::fixed(l), Hyper::fixed(l)],
        Hyper::fixed(n),
    );
    assert!(ScaledRbf::of(&ard).is_none());
    let o = GpOptions {
        optimize: false,
        normalize_x: true,
        ..opts(0)
    };
    let a = GaussianProcess::fit(iso, &x, 2, &y, &o).unwrap();
    let b = GaussianProcess::fit(ard, &x, 2, &y, &o).unwrap();
    assert!((a.log_marginal_likelihood() - b.log_marginal_likelihood()).abs() < 1e-9);
    for p in [[0.3, 0.2], [1.7, 2.2], [3.9, -0.4], [10.0, 10.0]] {
        let (pa, pb) = (a.predict(&p).unwrap(), b.predict(&p).unwrap());
        let scale = b.mean_roundoff_scale(&p).unwrap().max(1.0);
        assert!(
            (pa.mean - pb.mean).abs() < 1e-13 * scale,
            "{pa:?} vs {pb:?}"
        );
        assert!((a.predict_mean(&p).unwrap() - pb.mean).abs() < 1e-13 * scale);
        assert!(
            (pa.variance - pb.variance).abs() < 1e-10 * pb.variance.max(1e-6),
            "{pa:?} vs {pb:?}"
        );
        for d in 0..2 {
            assert!(
                (pa.mean_grad[d] - pb.mean_grad[d]).abs() < 1e-12 * scale,
                "{pa:?} vs {pb:?}"
            );
            assert!(
                (pa.variance_grad[d] - pb.variance_grad[d]).abs()
                    < 1e-9 * pb.variance_grad[d].abs().max(1e-6),
                "{pa:?} vs {pb:?}"
            );
        }
        let mut g = [0.0; 2];
        let m = a.predict_mean_grad(&p, &mut g).unwrap();
        assert!((m - pb.mean).abs() < 1e-13 * scale);
        assert!(
            (g[0] - pb.mean_grad[0]).abs() < 1e-12 * scale
                && (g[1] - pb.mean_grad[1]).abs() < 1e-12 * scale
        );
    }
}

#[test]
fn profiled_and_full_searches_reach_the_same_optimum() {
    // The variance profiled out or searched with the others, isotropic and ARD: on noisy 2-D
    // data, with restarts, the same maximum of the same likelihood (to the optimiser's
    // tolerance) at the same hyperparameters, with the noise interior to its bounds.
    let (x, y) = data_2d_noisy();
    for kernel in [noisy_kernel(), ard_kernel()] {
        let fit = |profile_variance| {
            GaussianProcess::fit(
                kernel.clone(),
                &x,
                2,
                &y,
                &GpOptions {
                    profile_variance,
                    ..opts(4)
                },
            )
            .unwrap()
        };
        let (p, f) = (fit(true), fit(false));
        let (lp, lf) = (p.log_marginal_likelihood(), f.log_marginal_likelihood());
        assert!((lp - lf).abs() < 1e-6 * lf.abs().max(1.0), "{lp} vs {lf}");
        let (tp, tf) = (p.kernel().theta(), f.kernel().theta());
        for (a, b) in tp.iter().zip(&tf) {
            assert!((a - b).abs() < 1e-3, "{tp:?} vs {tf:?}");
        }
        let ln_noise = tp[tp.len() - 1];
        assert!(
            ln_noise > 1e-8f64.ln() + 1.0 && ln_noise < -1.0,
            "noise at a bound: {ln_noise}"
        );
    }
}

#[test]
fn ard_fast_path_agrees_with_the_generic_kernel_evaluation() {
    // Unequal length scales (a mixed-up dimension would show), likelihood and gradient of the
    // fast path against the kernel tree with the factors swapped, at several points.
    let (x, y) = data_2d_noisy();
    let fast = ard_kernel();
    let h = |v: f64| Hyper::new(v, 1e-3, 1e3);
    let slow = generic_ard(h(1.0), vec![h(1.0), h(1.0)], h(1e-3));
    assert!(ScaledRbf::of(&fast).is_some_and(|r| r.ard) && ScaledRbf::of(&slow).is_none());
    let o = GpOptions {
        optimize: false,
        normalize_x: true,
        ..opts(0)
    };
    let a = GaussianProcess::fit(fast, &x, 2, &y, &o).unwrap();
    let b = GaussianProcess::fit(slow, &x, 2, &y, &o).unwrap();
    // fast: (s2, l1, l2, n2); generic: (l1, l2, s2, n2).
    for t in [
        [0.3, -0.5, 0.4, -4.0],
        [-1.0, 0.8, -0.7, -2.0],
        [1.5, -1.2, 1.1, -6.0],
    ] {
        let (fa, ga) = a.lml_at(&t).unwrap();
        let (fb, gb) = b.lml_at(&[t[1], t[2], t[0], t[3]]).unwrap();
        assert!(
            (fa - fb).abs() < 1e-9 * fa.abs().max(1.0),
            "{t:?}: {fa} vs {fb}"
        );
        let gb = [gb[2], gb[0], gb[1], gb[3]];
        for j in 0..4 {
            assert!(
                (ga[j] - gb[j]).abs() < 1e-8 * (1.0 + gb[j].abs()),
                "{t:?} component {j}: {} vs {}",
                ga[j],
                gb[j]
            );
        }
    }
}

#[test]
fn ard_fast_predictions_agree_with_the_generic_kernel_evaluation() {
    // Three inputs with unequal length scales: the vectorised ARD cross-covariance, weighted
    // sums and input gradients against the kernel tree, at points inside and outside the data.
    let mut s = 7u64;
    let mut rnd = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = 37;
    let x: Vec<f64> = (0..3 * n).map(|_| 2.0 * rnd() - 1.0).collect();
    let y: Vec<f64> = (0..n)
        .map(|i| (2.0 * x[3 * i]).sin() + 0.3 * x[3 * i + 1] - x[3 * i + 2].powi(2))
        .collect();
    let fixed = |v: f64| Hyper::new(v, 1e-3, 1e3);
    let lengths = vec![fixed(0.4), fixed(1.3), fixed(0.8)];
    let fast = Kernel::Sum(
        Box::new(Kernel::Product(
            Box::new(Kernel::Constant {
                variance: fixed(1.7),
            }),
            Box::new(Kernel::Ard {
                length_scales: lengths.clone(),
            }),
        )),
        Box::new(Kernel::White { noise: fixed(1e-4) }),
    );
    let slow = generic_ard(fixed(1.7), lengths, fixed(1e-4));
    assert!(ScaledRbf::of(&fast).is_some_and(|r| r.ard) && ScaledRbf::of(&slow).is_none());
    let o = GpOptions {
        optimize: false,
        normalize_x: true,
        ..opts(0)
    };
    let a = GaussianProcess::fit(fast, &x, 3, &y, &o).unwrap();
    let b = GaussianProcess::fit(slow, &x, 3, &y, &o).unwrap();
    for q in [[0.1, -0.2, 0.3], [0.9, 0.9, -0.9], [2.5, -1.5, 0.0]] {
        let (pa, pb) = (a.predict(&q).unwrap(), b.predict(&q).unwrap());
        let close = |u: f64, v: f64, what: &str| {
            assert!(
                (u - v).abs() <= 1e-10 * (1.0 + v.abs()),
                "{q:?} {what}: {u} vs {v}"
            );
        };
        close(pa.mean, pb.mean, "mean");
        close(pa.variance, pb.variance, "variance");
        for d in 0..3 {
            close(pa.mean_grad[d], pb.mean_grad[d], "mean gradient");
            close(
                pa.variance_grad[d],
                pb.variance_grad[d],
                "variance gradient",
            );
        }
        let mut g = [0.0; 3];
        close(
            a.predict_mean_grad(&q, &mut g).unwrap(),
            pb.mean,
            "mean with gradient",
        );
        for d in 0..3 {
            close(g[d], pb.mean_grad[d], "weighted-sum gradient");
        }
        let (m, v) = a.predict_mean_var(&q).unwrap();
        close(m, pb.mean, "mean of mean_var");
        close(v, pb.variance, "variance of mean_var");
    }
}

#[test]
fn the_fit_reports_every_start_and_the_bounds_it_ends_on() {
    // Every start is reported in start order with its end point and termination; the kept
    // start is the highest likelihood and is the model's own.
    let (x, y) = data_2d_noisy();
    let gp = GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &opts(4)).unwrap();
    let r = gp.fit_report().expect("a fit that searched reports it");
    assert_eq!(r.starts.len(), 5);
    assert_eq!(
        r.starts[0].start,
        noisy_kernel().theta(),
        "the kernel's own start first"
    );
    let best = r.best.expect("some start succeeded");
    let top = r
        .starts
        .iter()
        .map(|s| s.lml)
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(r.starts[best].lml, top);
    assert!(
        r.starts[..best].iter().all(|s| s.lml < top),
        "first among equals"
    );
    assert!((top - gp.log_marginal_likelihood()).abs() <= 1e-9 * top.abs());
    // The kernel keeps exp(theta) and gives back its log: equal up to that round trip.
    for (a, b) in r.starts[best].theta.iter().zip(gp.kernel().theta()) {
        assert!(
            (a - b).abs() <= 2.0 * f64::EPSILON * b.abs().max(1.0),
            "{a} vs {b}"
        );
    }
    for s in &r.starts {
        assert_eq!(s.at_bound.len(), 3);
        assert!(s.termination.is_some(), "{s:?}");
    }
    // Noise-free data push the noise variance to its lower bound, and the report says so.
    let (x, y) = data_2d();
    let gp = GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &opts(0)).unwrap();
    let r = gp.fit_report().unwrap();
    assert_eq!(r.starts[0].at_bound, vec![false, false, true], "{r:?}");
    // No search, no report; nor after a refit.
    let fixed = GpOptions {
        optimize: false,
        ..opts(0)
    };
    assert!(GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &fixed)
        .unwrap()
        .fit_report()
        .is_none());
    assert!(gp.refit(|_| true).unwrap().fit_report().is_none());
}

#[test]
fn a_reordered_kernel_takes_the_fast_path_with_its_own_gradient_order() {
    // White first and Rbf before Constant: the same covariance as the paper's kernel, which
    // the recognition must find (a kernel tree's order used to decide the fast path silently).
    // Same arithmetic, so the same likelihood and predictions bit for bit; the gradient comes
    // in the tree's own order (noise, length, variance).
    let (x, y) = data_2d_noisy();
    let (v, l, n) = (
        Hyper::new(1.7, 1e-3, 1e3),
        Hyper::new(0.8, 1e-3, 1e3),
        Hyper::new(0.02, 1e-8, 1.0),
    );
    let standard = Kernel::constant_rbf_white(v, l, n);
    let reordered = Kernel::Sum(
        Box::new(Kernel::White { noise: n }),
        Box::new(Kernel::Product(
            Box::new(Kernel::Rbf { length_scale: l }),
            Box::new(Kernel::Constant { variance: v }),
        )),
    );
    assert!(ScaledRbf::of(&reordered).is_some_and(|r| !r.is_standard_order()));
    let o = GpOptions {
        optimize: false,
        normalize_x: true,
        ..opts(0)
    };
    let a = GaussianProcess::fit(standard, &x, 2, &y, &o).unwrap();
    let b = GaussianProcess::fit(reordered, &x, 2, &y, &o).unwrap();
    assert_eq!(a.log_marginal_likelihood(), b.log_marginal_likelihood());
    for p in [[0.3, 0.2], [1.7, 2.2], [10.0, 10.0]] {
        assert_eq!(a.predict(&p).unwrap(), b.predict(&p).unwrap());
    }
    let (la, ga) = a.lml_at(&a.kernel().theta()).unwrap();
    let (lb, gb) = b.lml_at(&b.kernel().theta()).unwrap();
    assert_eq!(la, lb);
    assert_eq!([gb[2], gb[1], gb[0]], [ga[0], ga[1], ga[2]]);
    // And the fit searches both to the same optimum.
    let fit = |k: Kernel| GaussianProcess::fit(k, &x, 2, &y, &opts(2)).unwrap();
    let (fa, fb) = (fit(a.kernel().clone()), fit(b.kernel().clone()));
    let (ta, tb) = (fa.kernel().theta(), fb.kernel().theta());
    assert!((fa.log_marginal_likelihood() - fb.log_marginal_likelihood()).abs() < 1e-6);
    for (p, q) in ta.iter().zip([tb[2], tb[1], tb[0]]) {
        assert!((p - q).abs() < 1e-3, "{ta:?} vs {tb:?}");
    }
}

#[test]
fn means_along_a_line_match_the_means_point_by_point() {
    // The recurrence of the exponential along a line against one prediction per point, for
    // the isotropic and the ARD kernel and along every input; a kernel tree and a length
    // scale short enough to leave the recurrence's range take the point-by-point path.
    let mut s = 11u64;
    let mut rnd = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = 61;
    let x: Vec<f64> = (0..3 * n).map(|_| 0.5 * rnd()).collect();
    let y: Vec<f64> = (0..n)
        .map(|i| (9.0 * x[3 * i]).sin() + 4.0 * x[3 * i + 1] * x[3 * i + 2])
        .collect();
    let fixed = |v: f64| Hyper::new(v, 1e-4, 1e3);
    let scaled = |inner: Kernel| {
        Kernel::Sum(
            Box::new(Kernel::Product(
                Box::new(Kernel::Constant {
                    variance: fixed(2.0),
                }),
                Box::new(inner),
            )),
            Box::new(Kernel::White { noise: fixed(1e-6) }),
        )
    };
    let iso = scaled(Kernel::Rbf {
        length_scale: fixed(0.3),
    });
    let ard = scaled(Kernel::Ard {
        length_scales: vec![fixed(0.2), fixed(0.9), fixed(0.45)],
    });
    let short = scaled(Kernel::Rbf {
        length_scale: fixed(0.004),
    });
    let tree = generic_ard(
        fixed(2.0),
        vec![fixed(0.2), fixed(0.9), fixed(0.45)],
        fixed(1e-6),
    );
    let o = GpOptions {
        optimize: false,
        normalize_x: true,
        ..opts(0)
    };
    for (name, kernel) in [("iso", iso), ("ard", ard), ("short", short), ("tree", tree)] {
        let gp = GaussianProcess::fit(kernel, &x, 3, &y, &o).unwrap();
        for dim in 0..3 {
            let start = [0.05, -0.1, 0.3];
            let dt = 0.6 / 47.0;
            let mut line = vec![0.0; 48];
            gp.predict_mean_line(&start, dim, dt, &mut line).unwrap();
            let mut p = start;
            for (k, &m) in line.iter().enumerate() {
                p[dim] = start[dim] + k as f64 * dt;
                let want = gp.predict_mean(&p).unwrap();
                let scale = gp.mean_roundoff_scale(&p).unwrap();
                if matches!(name, "short" | "tree") {
                    assert_eq!(m, want, "{name} dim {dim} point {k}: the per-point path");
                } else {
                    assert!(
                        (m - want).abs() <= 1e-12 * scale + 1e-15 * want.abs(),
                        "{name} dim {dim} point {k}: {m} vs {want} (scale {scale})"
                    );
                }
            }
        }
        let mut out = [0.0; 3];
        assert!(gp.predict_mean_line(&[0.0; 3], 3, 0.1, &mut out).is_err());
        assert!(gp
            .predict_mean_line(&[0.0; 3], 0, f64::NAN, &mut out)
            .is_err());
        assert!(gp.predict_mean_line(&[0.0; 2], 0, 0.1, &mut out).is_err());
    }
}

#[test]
fn noise_variance_is_the_white_kernel_in_raw_units() {
    // With fixed hyperparameters the white noise is known: s2n in normalised units, times the
    // targets' variance when they are normalised; an observation's predictive variance at a
    // point is the latent variance plus it; a kernel without white noise has none. Both the
    // fast path (constant x RBF + white) and the generic kernel tree.
    let (x, y) = data_2d_noisy();
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let y_var = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    for kernel in [
        Kernel::constant_rbf_white(Hyper::fixed(1.3), Hyper::fixed(0.7), Hyper::fixed(0.04)),
        generic_ard(
            Hyper::fixed(1.3),
            vec![Hyper::fixed(0.7); 2],
            Hyper::fixed(0.04),
        ),
    ] {
        for normalize_y in [false, true] {
            let o = GpOptions {
                optimize: false,
                normalize_y,
                ..opts(0)
            };
            let gp = GaussianProcess::fit(kernel.clone(), &x, 2, &y, &o).unwrap();
            let want = if normalize_y { 0.04 * y_var } else { 0.04 };
            assert!(
                (gp.noise_variance() - want).abs() <= 1e-12 * want,
                "{normalize_y}: {} vs {want}",
                gp.noise_variance()
            );
        }
    }
    let gp = GaussianProcess::fit(
        rbf_kernel(),
        &x,
        2,
        &y,
        &GpOptions {
            optimize: false,
            ..opts(0)
        },
    )
    .unwrap();
    assert_eq!(gp.noise_variance(), 0.0);
}

#[test]
fn leave_one_out_closed_form_equals_refits_without_the_point() {
    // The oracle: the model conditioned from scratch on the other n - 1 points with the same
    // hyperparameters, normalisation and jitter (`refit`), predicting the left-out target's
    // observation (latent variance plus white noise). Fitted kernels, both input sizes.
    for (x, dim, y, kernel) in [
        {
            let (x, y) = data_2d_noisy();
            (x, 2, y, noisy_kernel())
        },
        {
            let (x, y) = data_2d_noisy();
            (x, 2, y, ard_kernel())
        },
    ] {
        let gp = GaussianProcess::fit(kernel, &x, dim, &y, &opts(2)).unwrap();
        let loo = gp.loo();
        assert_eq!(loo.len(), y.len());
        for i in [0, 7, y.len() / 2, y.len() - 1] {
            let other = gp.refit(|j| j != i).unwrap();
            let (m, v) = other.predict_mean_var(&x[i * dim..(i + 1) * dim]).unwrap();
            let v = v + other.noise_variance();
            assert!(
                (loo[i].0 - m).abs() <= 1e-8 * (1.0 + m.abs()),
                "row {i}: LOO mean {} vs refit {m}",
                loo[i].0
            );
            assert!(
                (loo[i].1 - v).abs() <= 1e-7 * v,
                "row {i}: LOO variance {} vs refit {v}",
                loo[i].1
            );
        }
        // Groups of up to four neighbouring rows, each predicted from the rest.
        let groups: Vec<usize> = (0..y.len()).map(|i| (i * 7 / 3) / 4).collect();
        let lgo = gp.loo_grouped(&groups).unwrap();
        for g in [0, groups[y.len() / 2], groups[y.len() - 1]] {
            let other = gp.refit(|j| groups[j] != g).unwrap();
            for i in (0..y.len()).filter(|&i| groups[i] == g) {
                let (m, v) = other.predict_mean_var(&x[i * dim..(i + 1) * dim]).unwrap();
                let v = v + other.noise_variance();
                assert!(
                    (lgo[i].0 - m).abs() <= 1e-8 * (1.0 + m.abs()),
                    "group {g} row {i}"
                );
                assert!((lgo[i].1 - v).abs() <= 1e-7 * v, "group {g} row {i}");
            }
        }
        assert!(gp.loo_grouped(&groups[1..]).is_err(), "one label per point");
    }
}

#[test]
fn conformal_scale_is_the_loo_quantile_over_the_normal_one() {
    // The normal quantile against tabulated values (relative to the rounding of p itself,
    // which moves the quantile by dp / pdf(z): 6e-12 at p = 1 - 1e-6).
    for (p, z) in [
        (0.5, 0.0),
        (0.975, 1.959_963_984_540_054),
        (0.995, 2.575_829_303_548_901),
        (0.025, -1.959_963_984_540_054),
        (0.999_999, 4.753_424_308_822_899),
    ] {
        let q = gp::normal_quantile(p);
        assert!((q - z).abs() < 1e-11, "{p}: {q} vs {z}");
    }
    // The scale, recomputed from the LOO predictions by sorting.
    let (x, y) = data_2d_noisy();
    let gp = GaussianProcess::fit(noisy_kernel(), &x, 2, &y, &opts(2)).unwrap();
    let mut z: Vec<f64> = gp
        .loo()
        .iter()
        .zip(&y)
        .map(|(&(m, v), &t)| (t - m).abs() / v.sqrt())
        .collect();
    z.sort_by(f64::total_cmp);
    let n = z.len();
    let k = ((n + 1) as f64 * 0.9).ceil() as usize;
    let want = z[k - 1] / 1.644_853_626_951_472_2;
    let each: Vec<usize> = (0..n).collect();
    assert!((gp.conformal_scale(0.9, &each).unwrap() - want).abs() < 1e-12);
    // Noise of the stated size (uniform, sd 0.05, fitted with a white kernel): the Gaussian
    // intervals are about right, so the scale is near 1.
    let s = gp.conformal_scale(0.9, &each).unwrap();
    assert!((0.7..1.4).contains(&s), "{s}");
    assert!(
        gp.conformal_scale(1.0, &each).is_err() && gp.conformal_scale(f64::NAN, &each).is_err()
    );
}
