//! The closed loop: the plant interface a controller bends, and an episode runner with seeded
//! measurement noise (measure, decide, bend, until the band, a pass, a stop or the bend limit).

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::controller::{Controller, Decision};
use crate::model::SpringbackModel;
use crate::problem::Stopping;
use crate::MpcError;

/// The plant as the controller sees it: apply a bend, get the measured angle back. The FE
/// plant plugs in from the bench crate; the plant never sees the controller.
pub trait Plant {
    /// Applies the bending input `u` \[rad\] and returns the angle after release \[rad\].
    fn bend(&mut self, u: f64) -> Result<f64, Box<dyn std::error::Error + Send + Sync>>;
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Outcome {
    /// The measured angle came within tolerance after bend `steps` (0: it already was).
    Converged {
        /// Bends applied, the converging one included.
        steps: usize,
    },
    /// The measured angle passed the target beyond tolerance (the webbing is overbent; bending
    /// cannot undo it) after `steps` bends; the episode stops.
    TargetPassed {
        /// Bends applied.
        steps: usize,
    },
    /// The controller chose not to bend (input 0) while still outside tolerance.
    Stalled {
        /// Bends applied before.
        steps: usize,
    },
    /// `max_bends` bends applied without converging.
    MaxBends {
        /// Bends applied.
        steps: usize,
    },
    /// The plant failed on a bend.
    PlantFailed {
        /// Bends applied successfully before.
        steps: usize,
        /// The plant's error.
        reason: String,
    },
}

impl Outcome {
    /// Bends to convergence, `None` when it did not converge.
    pub fn steps_to_converge(&self) -> Option<usize> {
        match self {
            Outcome::Converged { steps } => Some(*steps),
            _ => None,
        }
    }
}

/// One solve of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolveRecord {
    /// The decision.
    pub decision: Decision,
    /// Wall time of the solve \[s\].
    pub time_s: f64,
}

/// A closed-loop run on one webbing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// True angles `x[0..]` \[rad\] (the plant's, before measurement noise).
    pub states: Vec<f64>,
    /// Measured angles \[rad\], one per state.
    pub measured: Vec<f64>,
    /// Inputs applied \[rad\].
    pub inputs: Vec<f64>,
    /// The solves, one per input (a last solve that chose not to bend included).
    pub solves: Vec<SolveRecord>,
    /// How it ended.
    pub outcome: Outcome,
    /// Final true error `x - x_ref` \[rad\].
    pub final_error: f64,
}

/// Runs the closed loop: measure, solve, bend, until the measured angle is within
/// `stop.tolerance` of the controller's target, the target is passed beyond it, the controller
/// stops, the plant fails, or `stop.max_bends` bends are used. The plant starts at the true
/// angle `x0`; measurements add zero-mean Gaussian noise of standard deviation `noise_sd`
/// \[rad\] drawn from ChaCha8 seeded with `seed`.
pub fn run_episode<M: SpringbackModel, P: Plant + ?Sized>(
    controller: &mut Controller<M>,
    plant: &mut P,
    x0: f64,
    stop: &Stopping,
    noise_sd: f64,
    seed: u64,
) -> Result<Episode, MpcError> {
    stop.validate()?;
    if !(noise_sd.is_finite() && noise_sd >= 0.0) {
        return Err(MpcError::Invalid {
            field: "noise_sd",
            reason: format!("must be finite and >= 0, got {noise_sd}"),
        });
    }
    let noise = Normal::new(0.0, noise_sd).map_err(|e| MpcError::Invalid {
        field: "noise_sd",
        reason: e.to_string(),
    })?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut measure = |x: f64| {
        if noise_sd > 0.0 {
            x + noise.sample(&mut rng)
        } else {
            x
        }
    };
    controller.reset();
    let p = *controller.problem();
    let mut ep = Episode {
        states: vec![x0],
        measured: vec![measure(x0)],
        inputs: Vec::new(),
        solves: Vec::new(),
        outcome: Outcome::MaxBends { steps: 0 },
        final_error: x0 - p.x_ref,
    };
    let judge = |xm: f64, steps: usize| -> Option<Outcome> {
        if (xm - p.x_ref).abs() <= stop.tolerance {
            Some(Outcome::Converged { steps })
        } else if xm > p.x_ref + stop.tolerance {
            Some(Outcome::TargetPassed { steps })
        } else {
            None
        }
    };
    if let Some(o) = judge(ep.measured[0], 0) {
        ep.outcome = o;
        return Ok(ep);
    }
    for k in 0..stop.max_bends {
        let xm = *ep.measured.last().unwrap_or(&x0);
        let t = Instant::now();
        let decision = controller.next_input(xm)?;
        ep.solves.push(SolveRecord {
            decision,
            time_s: t.elapsed().as_secs_f64(),
        });
        if decision.u == 0.0 {
            ep.outcome = Outcome::Stalled { steps: k };
            return Ok(ep);
        }
        let x = match plant.bend(decision.u) {
            Ok(x) => x,
            Err(e) => {
                ep.outcome = Outcome::PlantFailed {
                    steps: k,
                    reason: e.to_string(),
                };
                return Ok(ep);
            }
        };
        ep.inputs.push(decision.u);
        ep.states.push(x);
        ep.measured.push(measure(x));
        ep.final_error = x - p.x_ref;
        if let Some(o) = judge(*ep.measured.last().unwrap_or(&x), k + 1) {
            ep.outcome = o;
            return Ok(ep);
        }
    }
    ep.outcome = Outcome::MaxBends {
        steps: stop.max_bends,
    };
    Ok(ep)
}
