//! Closed loops on toy plants whose springback is known.
mod common;

use common::{brute_force, c};
use mpc::model::gardiner;
use mpc::{
    run_episode, Controller, Gardiner, MpcProblem, Outcome, Plant, SolverSettings, Stopping,
};

/// A plant that obeys the Gardiner model of an incremental bend exactly, with a springback
/// `scale` times Gardiner's (`scale = 1`: the model is exact).
struct ToyPlant {
    x: f64,
    scale: f64,
}

impl Plant for ToyPlant {
    fn bend(&mut self, u: f64) -> Result<f64, Box<dyn std::error::Error + Send + Sync>> {
        let springback = u - gardiner(u, c());
        self.x += u - self.scale * springback;
        Ok(self.x)
    }
}

/// The paper's stopping rules: within 0.65 deg, at most 5 bends.
const STOP: Stopping = Stopping {
    tolerance: 0.65 * std::f64::consts::PI / 180.0,
    max_bends: 5,
};

struct Broken;
impl Plant for Broken {
    fn bend(&mut self, _u: f64) -> Result<f64, Box<dyn std::error::Error + Send + Sync>> {
        Err("gripper slipped".into())
    }
}

fn controller(p: MpcProblem) -> Controller<Gardiner> {
    Controller::new(Gardiner::new(c()).unwrap(), p, SolverSettings::default()).unwrap()
}

#[test]
fn exact_model_and_aggressive_weights_converge_in_one_bend() {
    let mut c = controller(MpcProblem::paper_aggressive());
    let mut plant = ToyPlant { x: 0.0, scale: 1.0 };
    let ep = run_episode(&mut c, &mut plant, 0.0, &STOP, 0.0, 1).unwrap();
    assert_eq!(ep.outcome, Outcome::Converged { steps: 1 }, "{ep:?}");
    // The landing point is the model's prediction, just short of the target (R > 0).
    let d = ep.solves[0].decision;
    assert!((d.predicted - ep.states[1]).abs() < 1e-15);
    assert!(
        ep.final_error < 0.0 && ep.final_error.abs() < 0.02f64.to_radians(),
        "{ep:?}"
    );
}

/// The same loop with a brute-force optimiser: an independent oracle of the whole episode.
fn oracle_episode(p: &MpcProblem, scale: f64) -> (Vec<f64>, Option<usize>) {
    let model = Gardiner::new(c()).unwrap();
    let mut plant = ToyPlant { x: 0.0, scale };
    let mut inputs = Vec::new();
    let mut x = 0.0;
    for k in 0..STOP.max_bends {
        let (u, _) = brute_force(&model, p, x, 3001).unwrap();
        if u[0] == 0.0 {
            return (inputs, None);
        }
        x = plant.bend(u[0]).unwrap();
        inputs.push(u[0]);
        if (x - p.x_ref).abs() <= STOP.tolerance {
            return (inputs, Some(k + 1));
        }
    }
    (inputs, None)
}

#[test]
fn closed_loops_match_a_brute_force_oracle() {
    for (p, scale) in [
        (MpcProblem::paper(), 1.0),
        (MpcProblem::paper(), 0.85),
        (MpcProblem::paper_aggressive(), 0.85),
        (
            MpcProblem {
                tail: mpc::Tail::Hold,
                ..MpcProblem::paper()
            },
            0.85,
        ),
        (MpcProblem::paper_aggressive(), 1.25),
    ] {
        let mut c = controller(p);
        let mut plant = ToyPlant { x: 0.0, scale };
        let ep = run_episode(&mut c, &mut plant, 0.0, &STOP, 0.0, 1).unwrap();
        let (inputs, steps) = oracle_episode(&p, scale);
        assert_eq!(
            ep.outcome.steps_to_converge(),
            steps,
            "{p:?} scale {scale}: {ep:?}"
        );
        assert_eq!(ep.inputs.len(), inputs.len(), "{ep:?} vs {inputs:?}");
        for (a, b) in ep.inputs.iter().zip(&inputs) {
            assert!((a - b).abs() < 1e-5, "{a} vs oracle {b}");
        }
    }
}

#[test]
fn less_springback_than_modelled_lands_past_the_prediction() {
    // The plant keeps 15 % more of each bend's elastic part than Gardiner says, so the first
    // bend lands beyond the model's landing point; the episode then judges the measured angle:
    // within tolerance it converges, beyond it the target is passed (and the loop stops).
    let p = MpcProblem::paper_aggressive();
    let mut ctl = controller(p);
    let mut plant = ToyPlant {
        x: 0.0,
        scale: 0.85,
    };
    let ep = run_episode(&mut ctl, &mut plant, 0.0, &STOP, 0.0, 1).unwrap();
    let d = ep.solves[0].decision;
    let expect_x1 = d.u - 0.85 * (d.u - gardiner(d.u, c()));
    assert!((ep.states[1] - expect_x1).abs() < 1e-15);
    assert!(ep.states[1] > d.predicted);
    let want = if (expect_x1 - p.x_ref).abs() <= STOP.tolerance {
        Outcome::Converged { steps: 1 }
    } else {
        Outcome::TargetPassed { steps: 1 }
    };
    assert_eq!(ep.outcome, want, "{ep:?}");
}

#[test]
fn a_passed_target_ends_the_episode_with_its_own_status() {
    let mut c = controller(MpcProblem::paper());
    let mut plant = ToyPlant { x: 0.4, scale: 1.0 };
    let ep = run_episode(&mut c, &mut plant, 0.4, &STOP, 0.0, 1).unwrap();
    assert_eq!(ep.outcome, Outcome::TargetPassed { steps: 0 });
    assert!(ep.inputs.is_empty(), "no bend on an overbent webbing");
    let mut plant = Broken;
    let ep = run_episode(&mut c, &mut plant, 0.0, &STOP, 0.0, 1).unwrap();
    assert!(
        matches!(ep.outcome, Outcome::PlantFailed { steps: 0, ref reason } if reason.contains("slipped"))
    );
}

#[test]
fn noisy_episodes_are_reproducible_by_seed() {
    let p = MpcProblem::paper_aggressive();
    let sd = 0.08f64.to_radians();
    let run = |seed| {
        let mut c = controller(p);
        let mut plant = ToyPlant { x: 0.0, scale: 1.0 };
        run_episode(&mut c, &mut plant, 0.0, &STOP, sd, seed).unwrap()
    };
    let (mut a, mut b, other) = (run(5), run(5), run(6));
    for s in a.solves.iter_mut().chain(b.solves.iter_mut()) {
        s.time_s = 0.0; // wall time is the one thing that may differ
    }
    assert_eq!(a, b);
    assert_ne!(a.measured, other.measured);
    assert!((a.measured[0] - a.states[0]).abs() < 5.0 * sd);
    let mut c = controller(p);
    assert!(c.next_input(f64::NAN).is_err());
    let mut plant = ToyPlant { x: 0.0, scale: 1.0 };
    assert!(run_episode(&mut c, &mut plant, 0.0, &STOP, -1.0, 1).is_err());
}
