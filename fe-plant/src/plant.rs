//! The bending gripper and the stateful plant: grip, rotate, hold, release, measure.
//!
//! One bend `u` from the released pose `(p_e, theta_e)` of the end `s = L`:
//!
//! * **loading** in increments `phi = u * lambda`, `lambda: 0 -> 1`:
//!   `free`: `theta_n = theta_e + phi` (translations free, no load);
//!   `pivot`: the pivot `P = p_e - d (cos theta_e, sin theta_e)` is fixed for the bend and
//!   `p_n = P + R(phi) (p_e - P)`, `theta_n = theta_e + phi`;
//! * **hold**: the material is rate independent, so holding changes nothing;
//! * **release**: the prescribed end dofs become free and carry their reactions `R` as loads,
//!   ramped `(1 - lambda) R`, `lambda: 0 -> 1`;
//! * **measure**: `x[k+1] = theta_n`, the rotation of the end section relative to the clamp.
//!
//! Both phases cut their step in half when Newton fails and give up with a
//! [`FeError::NoConvergence`] (phase, increment, iteration, residual) after
//! `solver.max_cutbacks` halvings; the plant is then left at its last converged state of the
//! previous bend (the failed bend is not committed).

use serde::Serialize;

use crate::assembly::Beam;
use crate::config::{GripperMode, PlantConfig};
use crate::error::{FeError, Phase};
use crate::material::FiberState;

/// Position and rotation of the end section `s = L`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EndPose {
    /// x coordinate [m] (the webbing starts along x from the clamp at the origin).
    pub x: f64,
    /// y coordinate [m].
    pub y: f64,
    /// Rotation relative to the clamped end [rad].
    pub theta: f64,
}

/// Loads the gripper applies to the end node (global axes, moment about the end node).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EndLoad {
    /// Force along x [N].
    pub fx: f64,
    /// Force along y [N].
    pub fy: f64,
    /// Moment [N m].
    pub moment: f64,
}

/// One converged increment of a bend, for plots and path checks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathPoint {
    /// `true` while the gripper holds, `false` during release.
    pub loading: bool,
    /// End pose at this increment.
    pub end: EndPose,
    /// Load on the end (the gripper's reaction while loading, the ramped load on release).
    pub load: EndLoad,
}

/// Everything one bend produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BendOutcome {
    /// Pre-bending angle `x[k]` [rad].
    pub x_before: f64,
    /// Bending input `u[k]` [rad].
    pub u: f64,
    /// Post-springback angle `x[k+1]` [rad].
    pub x_after: f64,
    /// Loaded angle `x[k] + u[k]` [rad].
    pub loaded_angle: f64,
    /// End pose while the gripper holds.
    pub loaded_end: EndPose,
    /// End pose after release.
    pub released_end: EndPose,
    /// Gripper reaction at the end of loading.
    pub reaction: EndLoad,
    /// Largest `|moment|` the gripper applied during the bend [N m].
    pub peak_moment: f64,
    /// Converged increments (loading + release).
    pub increments: usize,
    /// Newton iterations in all converged increments.
    pub iterations: usize,
    /// Step halvings after failed attempts.
    pub cutbacks: usize,
    /// Converged increments in order.
    pub path: Vec<PathPoint>,
}

impl BendOutcome {
    /// Springback `x[k] + u[k] - x[k+1]` [rad].
    pub fn springback(&self) -> f64 {
        self.loaded_angle - self.x_after
    }
}

/// The FE plant of one webbing, with its plastic history. `Clone` it to try a bend on a copy.
#[derive(Debug, Clone)]
pub struct BendingPlant {
    config: PlantConfig,
    beam: Beam,
    bends: usize,
}

#[derive(Default)]
struct Stats {
    increments: usize,
    iterations: usize,
    cutbacks: usize,
}

impl BendingPlant {
    /// A virgin, flat webbing. Fails with [`FeError::InvalidConfig`] naming the bad field.
    pub fn new(config: PlantConfig) -> Result<Self, FeError> {
        config.validate()?;
        Ok(Self {
            beam: Beam::new(&config),
            config,
            bends: 0,
        })
    }

    /// The plant's configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// Current released angle `x[k]` [rad].
    pub fn angle(&self) -> f64 {
        self.end_pose().theta
    }

    /// Number of bends applied so far.
    pub fn bends(&self) -> usize {
        self.bends
    }

    /// Current end pose.
    pub fn end_pose(&self) -> EndPose {
        let e = self.beam.end_dof();
        let x0 = self.beam.end_node();
        EndPose {
            x: x0[0] + self.beam.disp[e],
            y: x0[1] + self.beam.disp[e + 1],
            theta: self.beam.disp[e + 2],
        }
    }

    /// Committed fiber states, laid out `[element][gauss point][fiber]`.
    pub fn fiber_states(&self) -> &[FiberState] {
        self.beam.fiber_states()
    }

    /// Basic forces `(N, M1, M2)` of every element at the committed state.
    pub fn element_forces(&self) -> Vec<[f64; 3]> {
        (0..self.config.elements)
            .map(|e| {
                let q = self.beam.basic_forces(e);
                [q[0], q[1], q[2]]
            })
            .collect()
    }

    fn end_load(&self) -> EndLoad {
        let e = self.beam.end_dof();
        EndLoad {
            fx: self.beam.f_int[e],
            fy: self.beam.f_int[e + 1],
            moment: self.beam.f_int[e + 2],
        }
    }

    /// Applies bend `u` [rad] (relative to the current released pose) and releases.
    /// On error the plant keeps its state from before the bend.
    pub fn bend(&mut self, u: f64) -> Result<BendOutcome, FeError> {
        if !u.is_finite() {
            return Err(FeError::InvalidInput(u));
        }
        let backup = self.beam.clone();
        let result = self.bend_inner(u);
        if result.is_err() {
            self.beam = backup;
        } else {
            self.bends += 1;
        }
        result
    }

    fn bend_inner(&mut self, u: f64) -> Result<BendOutcome, FeError> {
        let start = self.end_pose();
        let e = self.beam.end_dof();
        let mut stats = Stats::default();
        let mut path = Vec::new();
        let mut peak: f64 = 0.0;
        let s = self.config.solver;
        if u != 0.0 {
            // Loading: prescribed end motion.
            let gripper = self.config.gripper;
            let x0 = self.beam.end_node();
            let n_inc = (u.abs() / s.max_increment).ceil().max(1.0) as usize;
            self.ramp(
                Phase::Loading,
                n_inc,
                &mut stats,
                |lam| {
                    let phi = u * lam;
                    let theta = start.theta + phi;
                    match gripper {
                        GripperMode::Free => (vec![(e + 2, theta)], vec![]),
                        GripperMode::Pivot { distance } => {
                            let px = start.x - distance * start.theta.cos();
                            let py = start.y - distance * start.theta.sin();
                            let (sn, cs) = phi.sin_cos();
                            let rx = start.x - px;
                            let ry = start.y - py;
                            let x = px + cs * rx - sn * ry;
                            let y = py + sn * rx + cs * ry;
                            (
                                vec![(e, x - x0[0]), (e + 1, y - x0[1]), (e + 2, theta)],
                                vec![],
                            )
                        }
                    }
                },
                |plant, _| {
                    let load = plant.end_load();
                    peak = peak.max(load.moment.abs());
                    path.push(PathPoint {
                        loading: true,
                        end: plant.end_pose(),
                        load,
                    });
                },
            )?;
        }
        let loaded_end = self.end_pose();
        let reaction = self.end_load();
        if u != 0.0 {
            // Release: the gripper's reactions become loads ramped to zero.
            let r = match self.config.gripper {
                GripperMode::Free => vec![(e + 2, reaction.moment)],
                GripperMode::Pivot { .. } => vec![
                    (e, reaction.fx),
                    (e + 1, reaction.fy),
                    (e + 2, reaction.moment),
                ],
            };
            let n_rel = s.release_increments;
            self.ramp(
                Phase::Release,
                n_rel,
                &mut stats,
                |lam| {
                    (
                        vec![],
                        r.iter().map(|&(i, p)| (i, (1.0 - lam) * p)).collect(),
                    )
                },
                |plant, lam| {
                    let ramp = 1.0 - lam;
                    path.push(PathPoint {
                        loading: false,
                        end: plant.end_pose(),
                        load: EndLoad {
                            fx: reaction.fx * ramp,
                            fy: reaction.fy * ramp,
                            moment: reaction.moment * ramp,
                        },
                    });
                },
            )?;
        }
        let released_end = self.end_pose();
        Ok(BendOutcome {
            x_before: start.theta,
            u,
            x_after: released_end.theta,
            loaded_angle: start.theta + u,
            loaded_end,
            released_end,
            reaction,
            peak_moment: peak,
            increments: stats.increments,
            iterations: stats.iterations,
            cutbacks: stats.cutbacks,
            path,
        })
    }

    /// Runs a phase `lambda: 0 -> 1` in `n` nominal increments, halving a failed step (and
    /// growing it back after a success) until `max_cutbacks` halvings.
    fn ramp(
        &mut self,
        phase: Phase,
        n: usize,
        stats: &mut Stats,
        bc: impl Fn(f64) -> (Vec<(usize, f64)>, Vec<(usize, f64)>),
        mut on_step: impl FnMut(&Self, f64),
    ) -> Result<(), FeError> {
        let s = self.config.solver;
        let nominal = 1.0 / n as f64;
        let min_step = nominal / 2f64.powi(s.max_cutbacks as i32);
        let mut lam = 0.0;
        let mut step = nominal;
        let mut increment = 0;
        // Previous converged point (lambda, displacements) for the secant extrapolation.
        let mut previous: Option<(f64, Vec<f64>)> = None;
        let mut guess = vec![0.0; self.beam.ndof()];
        while lam < 1.0 {
            let target = if lam + step >= 1.0 - 1e-12 {
                1.0
            } else {
                lam + step
            };
            let (pres, loads) = bc(target);
            let start = previous.as_ref().map(|(lp, dp)| {
                let ratio = (target - lam) / (lam - lp);
                for ((g, &dn), &dp) in guess.iter_mut().zip(&self.beam.disp).zip(dp) {
                    *g = dn + ratio * (dn - dp);
                }
                guess.as_slice()
            });
            let before = self.beam.disp.clone();
            match self
                .beam
                .solve(&pres, &loads, start, s.tolerance, s.max_iterations)
            {
                Ok(it) => {
                    increment += 1;
                    stats.increments += 1;
                    stats.iterations += it;
                    previous = Some((lam, before));
                    lam = target;
                    step = (step * 2.0).min(nominal);
                    on_step(self, lam);
                }
                Err(div) => {
                    stats.cutbacks += 1;
                    step *= 0.5;
                    if step < min_step {
                        return Err(FeError::NoConvergence {
                            phase,
                            increment: increment + 1,
                            iteration: div.iterations,
                            residual: div.residual,
                            step: step * 2.0,
                            reached: lam,
                        });
                    }
                }
            }
        }
        Ok(())
    }
}
