//! The solver's optimum against a brute-force grid search (M = 1 and M = 2, both models, both
//! tail conventions, many random states); constraints at the solution; warm starts.
mod common;

use common::{brute_force, c, gp_model};
use mpc::solver::evaluate;
use mpc::{Gardiner, MpcProblem, Solver, SolverSettings, SpringbackModel, Tail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn deg(v: f64) -> f64 {
    v.to_radians()
}

/// Random states: half uniform over the state box, half just short of the target, where
/// stopping and bending again past the dead zone compete.
fn states(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            if i % 2 == 0 {
                rng.random_range(0.0..deg(20.0))
            } else {
                rng.random_range(deg(16.5)..deg(19.9))
            }
        })
        .collect()
}

fn check<M: SpringbackModel>(model: &M, p: &MpcProblem, xs: &[f64], n_brute: usize) {
    let mut solver = Solver::new(SolverSettings::default());
    let m = p.control_horizon;
    for &x0 in xs {
        let status = solver.solve(model, p, x0, None).unwrap();
        let u = solver.inputs(m).to_vec();
        let (cost, slack) = evaluate(model, p, x0, &u).unwrap();
        assert!(
            u.iter().all(|v| *v >= p.u_min && *v <= p.u_max),
            "input box: {u:?}"
        );
        assert_eq!(status.cost, cost);
        match brute_force(model, p, x0, n_brute) {
            Some((ub, cb)) => {
                assert!(
                    status.feasible && slack <= 0.0,
                    "x0 {x0}: feasible exists, got {status:?}"
                );
                assert!(
                    cost <= cb * (1.0 + 1e-6),
                    "{} M={m} P={} {:?} x0 = {:.4} deg: solver {u:?} cost {cost:.12e} vs brute force {ub:?} {cb:.12e}",
                    model.name(),
                    p.horizon,
                    p.tail,
                    x0.to_degrees()
                );
                assert!(status.converged, "{status:?}");
            }
            None => assert!(!status.feasible || slack <= 0.0),
        }
    }
}

#[test]
fn m1_global_optimum_matches_brute_force_gardiner() {
    let model = Gardiner::new(c()).unwrap();
    for (qr, tail, horizon) in [
        (10.0, Tail::Zero, 2),
        (1000.0, Tail::Zero, 2),
        (10.0, Tail::Hold, 2),
        (1000.0, Tail::Hold, 3),
        (10.0, Tail::Zero, 4),
    ] {
        let p = MpcProblem {
            q: qr,
            qf: qr,
            tail,
            horizon,
            ..MpcProblem::paper()
        };
        check(&model, &p, &states(200, 1), 2001);
    }
}

#[test]
fn m1_global_optimum_matches_brute_force_gp() {
    let model = gp_model();
    for (qr, tail) in [(10.0, Tail::Zero), (1000.0, Tail::Hold), (10.0, Tail::Hold)] {
        let p = MpcProblem {
            q: qr,
            qf: qr,
            tail,
            ..MpcProblem::paper()
        };
        check(&model, &p, &states(60, 2), 801);
    }
}

#[test]
fn m2_global_optimum_matches_brute_force() {
    let g = Gardiner::new(c()).unwrap();
    let gp = gp_model();
    for (tail, horizon) in [(Tail::Zero, 2), (Tail::Hold, 3)] {
        let p = MpcProblem {
            control_horizon: 2,
            horizon,
            tail,
            ..MpcProblem::paper()
        };
        check(&g, &p, &states(12, 3), 161);
        check(&gp, &p, &states(4, 4), 81);
    }
}

#[test]
fn state_bounds_hold_and_infeasible_states_get_the_least_violating_input() {
    let model = Gardiner::new(c()).unwrap();
    // A narrow state box: the optimum sits on the bound x <= 12 deg.
    let p = MpcProblem {
        x_max: deg(12.0),
        q: 1000.0,
        qf: 1000.0,
        ..MpcProblem::paper()
    };
    let mut solver = Solver::new(SolverSettings::default());
    let st = solver.solve(&model, &p, deg(3.0), None).unwrap();
    assert!(st.feasible && st.converged, "{st:?}");
    let u = solver.inputs(1)[0];
    let x1 = model.predict(deg(3.0), u);
    assert!(x1 <= p.x_max, "x1 = {x1} above the bound");
    assert!(p.x_max - x1 < 1e-9, "the bound is active: {}", p.x_max - x1);
    let (ub, cb) = brute_force(&model, &p, deg(3.0), 2001).unwrap();
    assert!(st.cost <= cb * (1.0 + 1e-6), "{st:?} vs {ub:?} {cb}");

    // Already above the bound: no input is feasible; the solver says so and returns the input
    // of least violation (no bend).
    let st = solver.solve(&model, &p, deg(14.0), None).unwrap();
    assert!(!st.feasible);
    assert!((st.violation - deg(2.0)).abs() < 1e-12, "{st:?}");
    assert_eq!(solver.inputs(1)[0], 0.0);
}

#[test]
fn warm_start_gives_the_same_optimum() {
    let model = Gardiner::new(c()).unwrap();
    let p = MpcProblem::paper();
    let mut solver = Solver::new(SolverSettings::default());
    for x0 in states(20, 9) {
        let cold = solver.solve(&model, &p, x0, None).unwrap();
        let u = solver.inputs(1)[0];
        for w in [0.0, deg(5.0), deg(29.0), u] {
            let warm = solver.solve(&model, &p, x0, Some(&[w])).unwrap();
            assert!(
                warm.cost <= cold.cost * (1.0 + 1e-12),
                "{warm:?} vs {cold:?}"
            );
        }
    }
}

#[test]
fn a_local_solver_on_the_wrong_side_would_stall_here() {
    // Just short of the target with the paper's weights the cost has two local minima: stop
    // (u = 0) and bend again past the dead zone. Show both exist and the solver picks the
    // global one (checked against brute force above); here: the two are within 10 % of each
    // other for some state, i.e. the test states exercise the hard case.
    let model = Gardiner::new(c()).unwrap();
    let p = MpcProblem::paper();
    let mut hard = 0;
    for x0 in states(60, 1).into_iter().skip(1).step_by(2) {
        let (c0, _) = evaluate(&model, &p, x0, &[0.0]).unwrap();
        let (ub, cb) = brute_force(&model, &p, x0, 2001).unwrap();
        if ub[0] > 2.0 * c() && (c0 - cb) / cb < 0.1 {
            hard += 1;
        }
    }
    assert!(hard >= 3, "only {hard} states with two competing minima");
}

#[test]
fn the_solver_refuses_what_it_cannot_solve_and_names_it() {
    // A problem is validated by the solver itself (it used to clamp M silently), and the
    // measured state and a warm start must be numbers.
    let g = Gardiner::new(c()).unwrap();
    let mut solver = Solver::new(SolverSettings::default());
    let p = MpcProblem::paper();
    let cases: [(MpcProblem, f64, Option<&[f64]>, &str); 5] = [
        (
            MpcProblem {
                control_horizon: 4,
                horizon: 4,
                ..p
            },
            0.0,
            None,
            "control_horizon",
        ),
        (
            MpcProblem {
                control_horizon: 0,
                ..p
            },
            0.0,
            None,
            "horizon",
        ),
        (MpcProblem { u_min: 1.0, ..p }, 0.0, None, "input bounds"),
        (p, f64::NAN, None, "x0"),
        (p, 0.0, Some(&[f64::INFINITY]), "warm"),
    ];
    for (q, x0, warm, field) in cases {
        let e = solver.solve(&g, &q, x0, warm).unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
    assert!(solver.solve(&g, &p, 0.0, None).unwrap().feasible);
}
