//! The chance controller on a GP model: its branch-and-bound scan (the variance evaluated only
//! where it can matter) decides exactly as a scan that evaluates every variance, with fewer
//! evaluations, and its decision is the optimum of a dense grid of exact evaluations.
mod common;
use common::gp_model;

use mpc::{ChanceController, ChanceMode, ChanceSettings, MpcProblem, SpringbackModel, Stopping};

/// The model with its variance bound hidden: the controller then evaluates every scan
/// point's variance.
struct NoBound<M>(M);

impl<M: SpringbackModel> SpringbackModel for NoBound<M> {
    fn predict(&self, x: f64, u: f64) -> f64 {
        self.0.predict(x, u)
    }
    fn predict_grad(&self, x: f64, u: f64) -> (f64, f64, f64) {
        self.0.predict_grad(x, u)
    }
    fn variance(&self, x: f64, u: f64) -> Option<f64> {
        self.0.variance(x, u)
    }
    fn predict_mean_var(&self, x: f64, u: f64) -> (f64, Option<f64>) {
        self.0.predict_mean_var(x, u)
    }
    fn loaded_range(&self) -> Option<f64> {
        self.0.loaded_range()
    }
    fn name(&self) -> &str {
        "no-bound"
    }
}

fn problem(target_deg: f64) -> MpcProblem {
    MpcProblem {
        x_ref: target_deg.to_radians(),
        x_max: target_deg.to_radians(),
        ..MpcProblem::paper()
    }
}

/// Settings that exercise every mode: the defaults, a tight batch spread (the band reached
/// inside the interval), a wide one (approach), a small epsilon.
fn settings() -> Vec<ChanceSettings> {
    let d = ChanceSettings::default();
    vec![
        d,
        ChanceSettings {
            batch_rel_sd: 0.02,
            ..d
        },
        ChanceSettings {
            batch_rel_sd: 0.3,
            ..d
        },
        ChanceSettings { epsilon: 1e-4, ..d },
    ]
}

#[test]
fn the_bounded_scan_decides_as_the_full_scan_with_fewer_evaluations() {
    let gp = gp_model();
    let tol = Stopping::paper().tolerance;
    let (mut fewer, mut cases) = (0, 0);
    let mut modes = std::collections::BTreeSet::new();
    for s in settings() {
        for target in [5.0, 10.0, 17.0, 20.0, 26.0, 29.0] {
            for x_deg in [0.0, 1.0, 3.0, 8.0, 12.5, 16.0, 19.0, 25.0] {
                if x_deg >= target - 0.65 {
                    continue;
                }
                let x = f64::to_radians(x_deg);
                let fast = ChanceController::new(&gp, problem(target), tol, s).unwrap();
                let full = ChanceController::new(NoBound(&gp), problem(target), tol, s).unwrap();
                let (a, b) = (fast.next_input(x).unwrap(), full.next_input(x).unwrap());
                let case = format!("target {target}, x {x_deg}, {s:?}");
                assert_eq!(a.mode, b.mode, "{case}");
                // The same point, up to the searches' resolutions (the interior maximiser's
                // 1e-5 rad, found on an interpolated variance; the boundary's 1e-8 rad, which
                // the zero finder may reach from a bound instead of the exact value), and never
                // a worse one beyond what the boundary's resolution costs (dP/du <= 30 per rad).
                let interior = a.p_overbend < 0.999 * s.epsilon;
                let du = if interior { 1e-5 } else { 1e-8 };
                assert!((a.u - b.u).abs() <= du, "{case}: {a:?} vs {b:?}");
                assert!(a.p_in_band >= b.p_in_band - 1e-6, "{case}: {a:?} vs {b:?}");
                assert!(a.p_overbend <= s.epsilon * (1.0 + 1e-9), "{case}: {a:?}");
                assert!(a.evaluations <= b.evaluations, "{case}");
                fewer += usize::from(a.evaluations < b.evaluations);
                cases += 1;
                modes.insert(format!("{:?}", a.mode));
            }
        }
    }
    assert!(fewer * 2 > cases, "{fewer} of {cases} cheaper");
    for m in ["Reach", "Approach"] {
        assert!(modes.contains(m), "{m} not exercised: {modes:?}");
    }
}

#[test]
fn the_decision_is_the_optimum_of_a_dense_grid_of_exact_evaluations() {
    let gp = gp_model();
    let tol = Stopping::paper().tolerance;
    for target in [5.0, 20.0, 29.0] {
        for x_deg in [0.0, 12.5, 19.0] {
            if x_deg >= target - 0.65 {
                continue;
            }
            let c = ChanceController::new(&gp, problem(target), tol, ChanceSettings::default())
                .unwrap();
            let s = c.settings();
            let x = f64::to_radians(x_deg);
            let d = c.next_input(x).unwrap();
            // The predictive distribution as the module defines it, on 2001 inputs.
            let (hi, lo) = (c.problem().x_ref + tol, c.problem().x_ref - tol);
            let z = mpc::chance::normal_quantile(1.0 - s.epsilon);
            let (mut best_p, mut last_feasible) = (-1.0f64, f64::NAN);
            let n = 2000;
            // Over the inputs within the model's reach.
            let seen = gp.loaded_range().unwrap();
            let u_hi = c.problem().u_max.min(seen + s.extrapolation - x);
            for i in 0..=n {
                let u = u_hi * i as f64 / n as f64;
                let (mu, var) = gp.predict_mean_var(x, u);
                let b = s.batch_rel_sd * (x + u - mu).abs();
                let sd = (var.unwrap() + s.noise_sd.powi(2) + b * b).sqrt();
                if mu + z * sd <= hi {
                    let p = mpc::chance::normal_cdf((hi - mu) / sd)
                        - mpc::chance::normal_cdf((lo - mu) / sd);
                    best_p = best_p.max(p);
                    last_feasible = u;
                }
            }
            let case = format!("target {target}, x {x_deg}: {d:?}");
            assert!(d.p_overbend <= s.epsilon * (1.0 + 1e-9), "{case}");
            match d.mode {
                ChanceMode::Reach => assert!(d.p_in_band >= best_p - 1e-9, "{case}: {best_p}"),
                ChanceMode::Approach => {
                    assert!(best_p < s.p_reach, "{case}: {best_p}");
                    let step = u_hi / n as f64;
                    assert!(
                        (d.u - last_feasible).abs() <= step,
                        "{case}: {last_feasible}"
                    );
                }
                m => panic!("{case}: {m:?}"),
            }
        }
    }
}

#[test]
fn no_bend_loads_the_webbing_past_the_models_reach() {
    let gp = gp_model();
    let tol = Stopping::paper().tolerance;
    let d = ChanceSettings::default();
    let e = d.extrapolation;
    // The reach is measured from the largest loaded angle x_i + u_i of the training bends.
    let seen = gp.loaded_range().unwrap();
    let brute = gp
        .gp
        .training_inputs()
        .chunks_exact(2)
        .fold(f64::NEG_INFINITY, |m, z| m.max(z[0] + z[1]));
    assert_eq!(seen, brute);
    let x = seen - 8f64.to_radians();
    let reach = seen + e;
    // A target whose band needs a load past the reach: the bend stops at the reach, and is
    // the best one within it (a dense grid of exact evaluations over the shortened interval).
    let target = reach.to_degrees();
    let c = ChanceController::new(&gp, problem(target), tol, d).unwrap();
    let dec = c.next_input(x).unwrap();
    assert!(x + dec.u <= reach + 1e-12, "{dec:?}");
    assert!(x + dec.u >= reach - 1e-3, "the reach binds: {dec:?}");
    let (hi, lo) = (c.problem().x_ref + tol, c.problem().x_ref - tol);
    let z = mpc::chance::normal_quantile(1.0 - d.epsilon);
    let (mut best_p, mut last_feasible) = (-1.0f64, f64::NAN);
    let n = 2000;
    for i in 0..=n {
        let u = (reach - x) * i as f64 / n as f64;
        let (mu, var) = gp.predict_mean_var(x, u);
        let b = d.batch_rel_sd * (x + u - mu).abs();
        let sd = (var.unwrap() + d.noise_sd.powi(2) + b * b).sqrt();
        if mu + z * sd <= hi {
            best_p = best_p.max(
                mpc::chance::normal_cdf((hi - mu) / sd) - mpc::chance::normal_cdf((lo - mu) / sd),
            );
            last_feasible = u;
        }
    }
    match dec.mode {
        ChanceMode::Reach => assert!(dec.p_in_band >= best_p - 1e-9, "{dec:?}: {best_p}"),
        ChanceMode::Approach => {
            assert!(best_p < d.p_reach, "{dec:?}: {best_p}");
            assert!(
                (dec.u - last_feasible).abs() <= (reach - x) / n as f64,
                "{dec:?}"
            );
        }
        m => panic!("{dec:?}: {m:?}"),
    }
    let unlimited = ChanceController::new(
        &gp,
        problem(target),
        tol,
        ChanceSettings {
            extrapolation: f64::INFINITY,
            ..d
        },
    )
    .unwrap();
    let far = unlimited.next_input(x).unwrap();
    assert!(
        x + far.u > reach + 1e-3,
        "without a limit it loads past: {far:?}"
    );
    // Past the reach: no bend; and none once the reach ends below the webbing's own largest
    // loaded angle (every bend within it would leave no permanent set).
    let x = reach + 0.5f64.to_radians();
    let c = ChanceController::new(&gp, problem(x.to_degrees() + 10.0), tol, d).unwrap();
    let stop = c.next_input(x).unwrap();
    assert_eq!((stop.u, stop.mode), (0.0, ChanceMode::Stop), "{stop:?}");
    let x = reach - 2f64.to_radians();
    let target = x.to_degrees() + 6.0;
    let fresh = ChanceController::new(&gp, problem(target), tol, d).unwrap();
    assert!(fresh.next_input(x).unwrap().u > 0.0);
    let spent = ChanceController::new(
        mpc::WithHistory {
            model: &gp,
            loaded_max: reach + 1f64.to_radians(),
        },
        problem(target),
        tol,
        d,
    )
    .unwrap();
    let stop = spent.next_input(x).unwrap();
    assert_eq!((stop.u, stop.mode), (0.0, ChanceMode::Stop), "{stop:?}");
    // An observed bend past the data extends the reach to its loaded angle.
    let mut online = gp.clone();
    let (x, u) = (seen - 1f64.to_radians(), 4f64.to_radians());
    online
        .observe(mpc::Sample {
            x,
            u,
            x_next: common::true_law(x, u),
        })
        .unwrap();
    assert_eq!(online.loaded_range(), Some(x + u));
}

#[test]
fn a_non_positive_reach_is_refused_by_name() {
    let gp = gp_model();
    for bad in [0.0, -1.0, f64::NAN] {
        let s = ChanceSettings {
            extrapolation: bad,
            ..ChanceSettings::default()
        };
        let Err(e) = ChanceController::new(&gp, problem(20.0), Stopping::paper().tolerance, s)
        else {
            panic!("extrapolation {bad} accepted");
        };
        assert!(e.to_string().contains("extrapolation"), "{e}");
    }
}
