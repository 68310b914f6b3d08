//! The simulated closed loop: the plant interface a controller bends, a seeded sensor, and
//! [`simulate`], which drives a [`Session`] (whose stopping rules end it) against a plant;
//! [`run_episode`] is the eq.-7 controller's loop in the paper's record.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::controller::{Controller, Decision};
use crate::model::SpringbackModel;
use crate::problem::Stopping;
use crate::select::Band;
use crate::session::{Decided, DoneReason, Next, Policy, Session};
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

/// A sensor with zero-mean Gaussian noise of standard deviation `sd` \[rad\], drawn from
/// ChaCha8 seeded with `seed` (one draw per measurement; `sd = 0` measures exactly).
#[derive(Debug, Clone)]
pub struct Sensor {
    sd: f64,
    noise: Normal<f64>,
    rng: ChaCha8Rng,
}

impl Sensor {
    /// A sensor of noise sd `sd` \[rad\] (finite, `>= 0`) and stream `seed`.
    pub fn new(sd: f64, seed: u64) -> Result<Self, MpcError> {
        if !(sd.is_finite() && sd >= 0.0) {
            return Err(MpcError::Invalid {
                field: "noise_sd",
                reason: format!("must be finite and >= 0, got {sd}"),
            });
        }
        let noise = Normal::new(0.0, sd).map_err(|e| MpcError::Invalid {
            field: "noise_sd",
            reason: e.to_string(),
        })?;
        Ok(Self {
            sd,
            noise,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The measurement of the true angle `x` \[rad\]: `x + n`, `n ~ N(0, sd^2)`.
    pub fn measure(&mut self, x: f64) -> f64 {
        if self.sd > 0.0 {
            x + self.noise.sample(&mut self.rng)
        } else {
            x
        }
    }
}

/// How a simulated closed loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// The session finished.
    Done(DoneReason),
    /// The plant failed on a bend (or on a rule's search of a clone of it, the oracle's).
    PlantFailed(String),
}

/// A simulated closed loop on one webbing, in the plant's frame \[rad\].
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// True angles, the start included.
    pub states: Vec<f64>,
    /// Measured angles, the first of each state.
    pub measured: Vec<f64>,
    /// Every measurement in the order the session took it (the repeated measurements of an
    /// unmoved webbing, [`Next::Measure`], included): what [`Session::replay`] takes.
    pub measurements: Vec<f64>,
    /// Measurements taken of each state (1, or more where the session asked to measure
    /// again).
    pub measured_counts: Vec<usize>,
    /// Inputs applied (a bend the plant failed on excluded).
    pub inputs: Vec<f64>,
    /// The rule's predicted angle after each input (NaN where it stated none).
    pub predicted: Vec<f64>,
    /// Every decision the rule was asked for (one declining to bend included).
    pub decisions: Vec<Decided>,
    /// How it ended.
    pub end: End,
}

impl Trace {
    /// The last true angle.
    pub fn final_state(&self) -> f64 {
        self.states.last().copied().unwrap_or(f64::NAN)
    }
}

/// The simulated closed loop: the plant starts at the true angle `x0`; measure (with
/// `sensor`), [`Session::step`], bend, until the session is done or the plant fails. A rule's
/// [`MpcError::Plant`] (a search on a clone of the plant) ends the loop as a plant failure;
/// any other error is returned.
pub fn simulate<P: Policy, W: Plant + ?Sized>(
    session: &mut Session<P>,
    plant: &mut W,
    x0: f64,
    sensor: &mut Sensor,
) -> Result<Trace, MpcError> {
    let first = sensor.measure(x0);
    let mut t = Trace {
        states: vec![x0],
        measured: vec![first],
        measurements: vec![first],
        measured_counts: vec![1],
        inputs: Vec::new(),
        predicted: Vec::new(),
        decisions: Vec::new(),
        end: End::Done(DoneReason::OutOfBends),
    };
    loop {
        let xm = t.measurements.last().copied().unwrap_or(x0);
        let step = match session.step(xm) {
            Ok(s) => s,
            Err(MpcError::Plant { reason, .. }) => {
                t.end = End::PlantFailed(reason);
                return Ok(t);
            }
            Err(e) => return Err(e),
        };
        t.decisions.extend(step.decided);
        let u = match step.next {
            Next::Done(reason) => {
                t.end = End::Done(reason);
                return Ok(t);
            }
            Next::Measure => {
                t.measurements.push(sensor.measure(t.final_state()));
                if let Some(n) = t.measured_counts.last_mut() {
                    *n += 1;
                }
                continue;
            }
            Next::Bend { u } => u,
        };
        match plant.bend(u) {
            Ok(x) => {
                t.inputs.push(u);
                t.predicted
                    .push(step.decided.map_or(f64::NAN, |d| d.choice.predicted));
                t.states.push(x);
                let m = sensor.measure(x);
                t.measured.push(m);
                t.measurements.push(m);
                t.measured_counts.push(1);
            }
            Err(e) => {
                t.end = End::PlantFailed(e.to_string());
                return Ok(t);
            }
        }
    }
}

/// Runs the eq.-7 controller's closed loop ([`simulate`] with a [`Session`] whose band is
/// the problem's `x_ref +- stop.tolerance`, unmirrored, and `stop.max_bends`): measure,
/// solve, bend, until the measured angle is within tolerance, the target is passed beyond
/// it, the controller stops, the plant fails, or the bends are used. The plant starts at the
/// true angle `x0`; measurements add zero-mean Gaussian noise of standard deviation
/// `noise_sd` \[rad\] drawn from ChaCha8 seeded with `seed` ([`Sensor`]).
pub fn run_episode<M: SpringbackModel + crate::model::Memory, P: Plant + ?Sized>(
    controller: &mut Controller<M>,
    plant: &mut P,
    x0: f64,
    stop: &Stopping,
    noise_sd: f64,
    seed: u64,
) -> Result<Episode, MpcError> {
    stop.validate()?;
    let mut sensor = Sensor::new(noise_sd, seed)?;
    controller.reset();
    let p = *controller.problem();
    let band = Band {
        target: p.x_ref,
        tolerance: stop.tolerance,
        u_max: p.u_max,
        max_bends: stop.max_bends,
    };
    let mut session = Session::new(&mut *controller, band, 1.0)?;
    let t = simulate(&mut session, plant, x0, &mut sensor)?;
    let steps = t.inputs.len();
    let final_error = t.final_state() - p.x_ref;
    let outcome = match t.end {
        End::Done(DoneReason::InBand) => Outcome::Converged { steps },
        End::Done(DoneReason::Overbent) => Outcome::TargetPassed { steps },
        End::Done(DoneReason::ControllerStopped) => Outcome::Stalled { steps },
        End::Done(DoneReason::OutOfBends) => Outcome::MaxBends { steps },
        End::PlantFailed(reason) => Outcome::PlantFailed { steps, reason },
    };
    // The eq.-7 controller states its solve's status with every decision.
    let solves = t
        .decisions
        .iter()
        .filter_map(|d| {
            Some(SolveRecord {
                decision: Decision {
                    u: d.choice.u,
                    predicted: d.choice.predicted,
                    status: d.choice.status?,
                },
                time_s: d.solve_s,
            })
        })
        .collect();
    Ok(Episode {
        final_error,
        states: t.states,
        measured: t.measured,
        inputs: t.inputs,
        solves,
        outcome,
    })
}
