//! The bending gripper and the stateful plant: grip, rotate, hold, release, measure.
//!
//! One bend `u` from the released pose `(p_e, theta_e)` of the end `s = L`:
//!
//! * **loading** in increments `phi = u * lambda`, `lambda: 0 -> 1`:
//!   `free`: `theta_n = theta_e + phi` (translations free, no load);
//!   `pivot`: the pivot `P = p_e - d (cos theta_e, sin theta_e)` is fixed for the bend and
//!   `p_n = P + R(phi) (p_e - P)`, `theta_n = theta_e + phi`;
//! * **hold**: the material is rate independent, so holding changes nothing;
//! * **release**: the grip becomes a spring `K(lambda) = S (1 - lambda) / lambda` anchored at
//!   the loaded pose, `S` the webbing's condensed end stiffness, `lambda: 0 -> 1` (the
//!   dead-load ramp `(1 - lambda) R` for a linear webbing; see `release`);
//! * **measure**: `x[k+1] = theta_n`, the rotation of the end section relative to the clamp;
//! * **check**: the released angle within `[x_k, x_k + u]` (mirrored for `u < 0`, with a stated
//!   tolerance), a finite state, the unloaded equilibrium, the commanded loaded pose; a
//!   violation is [`FeError::Invariant`]; with `solver.verify_mesh`, agreement with a 2x refined
//!   twin ([`FeError::MeshSensitive`]).
//!
//! Both phases cut their step in half when Newton fails and give up with a
//! [`FeError::NoConvergence`] (phase, increment, iteration, residual) after
//! `solver.max_cutbacks` halvings. On any error the plant is left at its last converged state
//! of the previous bend (the failed bend is not committed).

use serde::Serialize;

use nalgebra::{Matrix3, Vector3};

use crate::assembly::{lagrange_weights, Beam, Conditions, EndSpring};
use crate::config::{GripperMode, PlantConfig};
use crate::error::{FeError, Phase};
use crate::material::FiberState;

/// Position and rotation of the end section `s = L`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EndPose {
    /// x coordinate \[m\] (the webbing starts along x from the clamp at the origin).
    pub x: f64,
    /// y coordinate \[m\].
    pub y: f64,
    /// Rotation relative to the clamped end \[rad\].
    pub theta: f64,
}

impl EndPose {
    /// The point a distance `d` \[m\] behind the end on its tangent,
    /// `(x - d cos theta, y - d sin theta)`: the pivot gripper's pivot for a bend from here.
    pub fn behind(&self, d: f64) -> (f64, f64) {
        (self.x - d * self.theta.cos(), self.y - d * self.theta.sin())
    }
}

/// Loads the gripper applies to the end node (global axes, moment about the end node).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EndLoad {
    /// Force along x \[N\].
    pub fx: f64,
    /// Force along y \[N\].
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
    /// Pre-bending angle `x[k]` \[rad\].
    pub x_before: f64,
    /// Bending input `u[k]` \[rad\].
    pub u: f64,
    /// Post-springback angle `x[k+1]` \[rad\].
    pub x_after: f64,
    /// Loaded angle `x[k] + u[k]` \[rad\].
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
    /// Arc length \[m\] of the first section that yields through its whole thickness at the
    /// loaded state, if one does: a plastic hinge of the perfectly plastic webbing (in pivot
    /// mode typically under the chord's compression). Its rotation is concentrated at an
    /// integration point, so local strains there depend on the mesh while the angles converge.
    pub fully_plastic_at: Option<f64>,
    /// Plastic work this bend dissipated \[J\].
    pub plastic_work: f64,
}

impl BendOutcome {
    /// Springback `x[k] + u[k] - x[k+1]` \[rad\].
    pub fn springback(&self) -> f64 {
        self.loaded_angle - self.x_after
    }
}

/// The FE plant of one webbing, with its plastic history. `Clone` it to try a bend on a copy.
#[derive(Debug, Clone)]
pub struct BendingPlant {
    config: PlantConfig,
    /// The config in the bending plane's frame ([`PlantConfig::bending_frame`]): what the
    /// beam is built from and the physics reads.
    frame: PlantConfig,
    beam: Beam,
    bends: usize,
    /// The 2x refined twin that mesh verification bends alongside (`solver.verify_mesh > 0`).
    shadow: Option<Box<BendingPlant>>,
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
        let shadow = if config.solver.verify_mesh > 0.0 {
            let mut fine = config;
            fine.elements = (2 * config.elements).min(crate::config::MAX_ELEMENTS);
            fine.fibers *= 2;
            fine.solver.verify_mesh = 0.0;
            Some(Box::new(BendingPlant::new(fine)?))
        } else {
            None
        };
        let frame = config.bending_frame();
        Ok(Self {
            beam: Beam::new(&frame),
            config,
            frame,
            bends: 0,
            shadow,
        })
    }

    /// The plant's configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// Current released angle `x[k]` \[rad\].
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

    /// Plastic work dissipated in the webbing over every bend so far \[J\]: per converged
    /// increment, every fiber's volume times `sigma . d eps_p` of its return map (see
    /// `material::fiber_dissipation`). A mesh-objective measure of what the bends cost the
    /// metal, unlike a point's peak plastic strain at a perfectly plastic hinge.
    pub fn plastic_work(&self) -> f64 {
        self.beam.plastic_work
    }

    /// Committed fiber states, laid out `[element][integration point][fiber]` (a copy: the
    /// mesh holds them field by field, [`crate::fibers::FiberStates`]).
    pub fn fiber_states(&self) -> Vec<FiberState> {
        self.beam.fiber_states().to_vec()
    }

    /// Basic forces `(N, M1, M2)` of every element at the committed state.
    pub fn element_forces(&self) -> Vec<[f64; 3]> {
        (0..self.frame.elements)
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

    /// Applies bend `u` \[rad\] (relative to the current released pose) and releases.
    /// On error the plant keeps its state from before the bend.
    pub fn bend(&mut self, u: f64) -> Result<BendOutcome, FeError> {
        if !u.is_finite() {
            return Err(FeError::InvalidInput(u));
        }
        let backup = self.beam.clone();
        let shadow_backup = self.shadow.clone();
        let result = self.bend_inner(u).and_then(|out| self.verify(out));
        if result.is_err() {
            self.beam = backup;
            self.shadow = shadow_backup;
        } else {
            self.bends += 1;
        }
        result
    }

    /// Mesh verification: the shadow plant bends too, and the two released angles must agree
    /// within `verify_mesh` of the larger springback plus 0.01 deg.
    fn verify(&mut self, out: BendOutcome) -> Result<BendOutcome, FeError> {
        let Some(shadow) = self.shadow.as_mut() else {
            return Ok(out);
        };
        let tol_of = |sb: f64| self.frame.solver.verify_mesh * sb + 0.01f64.to_radians();
        match shadow.bend(out.u) {
            Err(e) => Err(FeError::MeshSensitive {
                x_deg: out.x_after.to_degrees(),
                detail: format!("the 2x refined run failed: {e}"),
                tolerance_deg: tol_of(out.springback().abs()).to_degrees(),
            }),
            Ok(fine) => {
                let tol = tol_of(out.springback().abs().max(fine.springback().abs()));
                if (out.x_after - fine.x_after).abs() <= tol {
                    Ok(out)
                } else {
                    Err(FeError::MeshSensitive {
                        x_deg: out.x_after.to_degrees(),
                        detail: format!(
                            "a 2x refined run gives {:.4} deg",
                            fine.x_after.to_degrees()
                        ),
                        tolerance_deg: tol.to_degrees(),
                    })
                }
            }
        }
    }

    fn bend_inner(&mut self, u: f64) -> Result<BendOutcome, FeError> {
        let start = self.end_pose();
        let work_before = self.beam.plastic_work;
        self.check_resolution(start.theta + u)?;
        let e = self.beam.end_dof();
        let mut stats = Stats::default();
        let mut path = Vec::new();
        let mut peak: f64 = 0.0;
        let gripper = self.frame.gripper;
        let pivot = match gripper {
            GripperMode::Free => None,
            GripperMode::Pivot { distance } => Some(start.behind(distance)),
        };
        // The commanded end pose after a rotation phi.
        let commanded = |phi: f64| -> EndPose {
            let theta = start.theta + phi;
            match pivot {
                None => EndPose {
                    x: f64::NAN,
                    y: f64::NAN,
                    theta,
                },
                Some((px, py)) => {
                    let (sn, cs) = phi.sin_cos();
                    let (rx, ry) = (start.x - px, start.y - py);
                    EndPose {
                        x: px + cs * rx - sn * ry,
                        y: py + sn * rx + cs * ry,
                        theta,
                    }
                }
            }
        };
        if u != 0.0 {
            // Loading: prescribed end motion.
            let x0 = self.beam.end_node();
            let n_inc = (u.abs() / self.frame.max_increment()).ceil().max(1.0) as usize;
            self.ramp(
                Phase::Loading,
                n_inc,
                &mut stats,
                |lam| {
                    let p = commanded(u * lam);
                    let prescribed = match pivot {
                        None => vec![(e + 2, p.theta)],
                        Some(_) => vec![(e, p.x - x0[0]), (e + 1, p.y - x0[1]), (e + 2, p.theta)],
                    };
                    Conditions {
                        prescribed,
                        ..Conditions::default()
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
        let fully_plastic_at = self.beam.fully_plastic_section().map(|(s, _)| s);
        self.check_loaded_pose(&loaded_end, &commanded(u))?;

        if u != 0.0 {
            self.release(&loaded_end, &mut stats, &mut path)?;
        }
        let released_end = self.end_pose();
        let out = BendOutcome {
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
            fully_plastic_at,
            plastic_work: self.beam.plastic_work - work_before,
        };
        self.check_released(&out)?;
        Ok(out)
    }

    /// Release: the gripper opens. Its grip becomes a spring anchored at the loaded pose whose
    /// stiffness falls from infinity to zero, `K(lambda) = S (1 - lambda) / lambda`, with `S`
    /// the webbing's own end stiffness at the loaded state (the tangent with every interior dof
    /// condensed out, restricted to the released dofs); the last increment (`lambda = 1`)
    /// leaves the end free and unloaded. For a linear webbing the end load is then exactly the
    /// dead-load ramp `(1 - lambda) R`, so the release is proportional; but a loaded webbing
    /// that softens under dead loads (the compressed, plastically hinged strip of the pivot
    /// mode, or a slender one past its buckling load) stays on its equilibrium path, because
    /// the spring adds its stiffness to the tangent while it carries the load. Where `S` is
    /// not positive definite (the loaded webbing would buckle under its own reactions), the
    /// spring uses the diagonal of `|S|` instead.
    fn release(
        &mut self,
        loaded: &EndPose,
        stats: &mut Stats,
        path: &mut Vec<PathPoint>,
    ) -> Result<(), FeError> {
        let x0 = self.beam.end_node();
        let anchor = Vector3::new(loaded.x - x0[0], loaded.y - x0[1], loaded.theta);
        let full = self
            .beam
            .end_stiffness()
            .unwrap_or_else(|| self.straight_end_stiffness());
        let stiffness = match self.frame.gripper {
            GripperMode::Pivot { .. } => full,
            // Only the rotation is held: the stiffness against it with the translations free,
            // 1 / (S^-1)_thth.
            GripperMode::Free => {
                let k = full
                    .try_inverse()
                    .map(|f| 1.0 / f[(2, 2)])
                    .filter(|k| k.is_finite() && *k > 0.0)
                    .unwrap_or(full[(2, 2)].abs());
                let mut m = Matrix3::zeros();
                m[(2, 2)] = k;
                m
            }
        };
        let stiffness = if stiffness.cholesky().is_some() || self.frame.gripper == GripperMode::Free
        {
            stiffness
        } else {
            Matrix3::from_diagonal(&stiffness.diagonal().abs())
        };
        let n_rel = self.frame.solver.release_increments;
        self.ramp(
            Phase::Release,
            n_rel,
            stats,
            |lam| Conditions {
                spring: (lam < 1.0).then(|| EndSpring {
                    stiffness: stiffness * ((1.0 - lam) / lam),
                    anchor,
                }),
                ..Conditions::default()
            },
            |plant, _| {
                // The gripper's load is what the webbing's end carries: its internal force.
                path.push(PathPoint {
                    loading: false,
                    end: plant.end_pose(),
                    load: plant.end_load(),
                });
            },
        )
    }

    /// The end stiffness of the straight elastic strip (a cantilever): axial `EA/L`, and in
    /// bending `12 EI/L^3`, `-6 EI/L^2`, `4 EI/L`, in global axes (the fallback when the
    /// loaded webbing's own is singular).
    fn straight_end_stiffness(&self) -> Matrix3<f64> {
        let cfg = &self.frame;
        let e = cfg.material.effective_modulus(cfg.section);
        let (b, t, l) = (cfg.width.min(), cfg.thickness, cfg.length);
        let ei = e * b * t.powi(3) / 12.0;
        Matrix3::new(
            e * b * t / l,
            0.0,
            0.0,
            0.0,
            12.0 * ei / l.powi(3),
            -6.0 * ei / l.powi(2),
            0.0,
            -6.0 * ei / l.powi(2),
            4.0 * ei / l,
        )
    }

    /// Rejects, before any work, a loaded angle the fiber section cannot represent: in `free`
    /// mode and without hardening, a uniform curvature `kappa = |a| / L` yields the innermost
    /// fibers (at `+-t / (2 n)`) once `kappa t / (2 n) >= eps_y`, i.e. past
    /// `|a| = 2 n eps_y L / t` (`2 n c` for the uniaxial law), and the tangent of a fully
    /// plastic section is singular.
    fn check_resolution(&self, loaded: f64) -> Result<(), FeError> {
        let cfg = &self.frame;
        // With hardening a fully plastic section keeps a tangent: nothing to refuse.
        if cfg.gripper != GripperMode::Free || cfg.material.hardening_modulus > 0.0 {
            return Ok(());
        }
        let m = &cfg.material;
        let eps_y = m.first_yield_stress(cfg.section) / m.effective_modulus(cfg.section);
        let per_fiber = 2.0 * eps_y * cfg.length / cfg.thickness;
        // One fiber short of the limit: the last elastic fiber must carry the tangent.
        let limit = (cfg.fibers as f64 - 1.0) * per_fiber;
        if loaded.abs() <= limit {
            return Ok(());
        }
        Err(FeError::BeyondResolution {
            loaded_deg: loaded.to_degrees(),
            why: format!(
                "under a pure moment every fiber of the section yields past {:.3} deg",
                limit.to_degrees()
            ),
            fibers: cfg.fibers,
            needed: (loaded.abs() / per_fiber).floor() as usize + 2,
        })
    }

    /// The loaded pose must be the commanded one (rotation always; position in pivot mode).
    fn check_loaded_pose(&self, got: &EndPose, want: &EndPose) -> Result<(), FeError> {
        let tol_angle = 1e-9;
        let tol_pos = 1e-9 * self.frame.length;
        let finite = got.x.is_finite() && got.y.is_finite() && got.theta.is_finite();
        let off = !finite
            || (got.theta - want.theta).abs() > tol_angle
            || (want.x.is_finite()
                && ((got.x - want.x).abs() > tol_pos || (got.y - want.y).abs() > tol_pos));
        if off {
            return Err(FeError::Invariant {
                check: "loaded-pose",
                phase: Phase::Loading,
                detail: format!(
                    "end at ({:e} m, {:e} m, {} deg), commanded ({:e} m, {:e} m, {} deg)",
                    got.x,
                    got.y,
                    got.theta.to_degrees(),
                    want.x,
                    want.y,
                    want.theta.to_degrees()
                ),
            });
        }
        Ok(())
    }

    /// The checks every released bend must pass: a finite state, an unloaded equilibrium
    /// within the solver's acceptance (`tolerance` times the number of elements: the stalled
    /// Newton's criterion, see `assembly`), and a released angle between the start and the loaded angle,
    /// `x_k - tol <= x_{k+1} <= x_k + u + tol` for `u > 0` (mirrored for `u < 0`), with
    /// `tol = ANGLE_TOL_ABS + rel |u|`, `rel` [`ANGLE_TOL_REL_FREE`] or [`ANGLE_TOL_REL_PIVOT`].
    fn check_released(&mut self, out: &BendOutcome) -> Result<(), FeError> {
        let finite_state = self.beam.disp.iter().all(|v| v.is_finite())
            && self.beam.f_int.iter().all(|v| v.is_finite())
            && self.beam.fiber_states().plastic_strains_finite()
            && [out.reaction.fx, out.reaction.fy, out.reaction.moment]
                .iter()
                .all(|v| v.is_finite());
        if !finite_state {
            return Err(FeError::Invariant {
                check: "finite-state",
                phase: Phase::Release,
                detail: "a displacement, force, reaction or fiber state is not finite".into(),
            });
        }
        // The loosest the solver accepts: the tolerance in units of M_ref / l_e for forces
        // once Newton stalls at the fibers' kinks (or the rounding floor, if higher).
        let (residual, floor) = self.beam.unloaded_residual();
        let tol = (self.frame.solver.tolerance * self.frame.elements as f64).max(floor);
        if residual.is_nan() || residual > tol {
            return Err(FeError::Invariant {
                check: "released-equilibrium",
                phase: Phase::Release,
                detail: format!("scaled residual {residual:.3e} above tolerance {tol:.3e}"),
            });
        }
        released_in_range(out, self.frame.gripper, ANGLE_TOL_ABS)
    }

    /// Runs a phase `lambda: 0 -> 1` in `n` nominal increments, halving a failed step (and
    /// growing it back after a success) until `max_cutbacks` halvings.
    fn ramp(
        &mut self,
        phase: Phase,
        n: usize,
        stats: &mut Stats,
        bc: impl Fn(f64) -> Conditions,
        mut on_step: impl FnMut(&Self, f64),
    ) -> Result<(), FeError> {
        let s = self.frame.solver;
        let nominal = 1.0 / n as f64;
        let min_step = nominal / 2f64.powi(s.max_cutbacks as i32);
        let mut lam = 0.0;
        let mut step = nominal;
        let mut increment = 0;
        // The three converged points before the current one, newest first, for the start's
        // extrapolation, and whether the increment that ended at each (and at the current
        // one, `elastic[0]`) dissipated nothing.
        let mut history: [Option<Converged>; 3] = [None, None, None];
        let mut elastic = [false; 3];
        let mut guess = vec![0.0; self.beam.ndof()];
        let mut element_guess = Vec::new();
        while lam < 1.0 {
            let target = if lam + step >= 1.0 - 1e-12 {
                1.0
            } else {
                lam + step
            };
            let conditions = bc(target);
            let elements = self.beam.element_path();
            // The points the start goes through: no fiber flowed since the oldest of four, the
            // path is smooth (elastic, with geometric nonlinearity only) and the cubic through
            // them is the closer start; where fibers yield, the path has kinks that the cubic
            // amplifies: the quadratic through three; the secant through two after the first
            // increment.
            let known = history.iter().take_while(|h| h.is_some()).count();
            let points = match known {
                3 if elastic.iter().all(|&e| e) => 4,
                0 => 1,
                k => (k + 1).min(3),
            };
            let start = if points > 1 {
                let mut disp = [(lam, self.beam.disp.as_slice()); 4];
                let mut elem = [(lam, elements.as_slice()); 4];
                // The first `known` entries are the converged points, in order.
                for (j, h) in history.iter().flatten().take(points - 1).enumerate() {
                    disp[j + 1] = (h.lambda, h.disp.as_slice());
                    elem[j + 1] = (h.lambda, h.elements.as_slice());
                }
                self.beam
                    .extrapolate(&disp[..points], target, &conditions.prescribed, &mut guess);
                // The element states along the same polynomial (Lagrange): the elements'
                // iterations start near their answer instead of an increment behind it.
                let w = lagrange_weights(&elem[..points], target);
                element_guess.clear();
                element_guess.extend((0..elements.len()).map(|i| {
                    elem[..points]
                        .iter()
                        .zip(&w)
                        .map(|(&(_, v), &wj)| wj * v[i])
                        .sum::<f64>()
                }));
                Some(guess.as_slice())
            } else {
                None
            };
            let before = self.beam.disp.clone();
            let work_before = self.beam.plastic_work;
            let element_start = start.map(|_| element_guess.as_slice());
            match self.beam.solve(
                &conditions,
                start,
                element_start,
                s.tolerance,
                s.max_iterations,
            ) {
                Ok(it) => {
                    increment += 1;
                    stats.increments += 1;
                    stats.iterations += it;
                    history.rotate_right(1);
                    history[0] = Some(Converged {
                        lambda: lam,
                        disp: before,
                        elements,
                    });
                    elastic.rotate_right(1);
                    elastic[0] = self.beam.plastic_work == work_before;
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

/// A converged point of a ramp: its `lambda`, displacements and element states
/// ([`Beam::element_path`]).
struct Converged {
    lambda: f64,
    disp: Vec<f64>,
    elements: Vec<f64>,
}

/// The released-angle range check of every bend, shared by the beam and the solid plants:
/// `x_k - tol <= x_{k+1} <= x_k + u + tol` for `u > 0` (mirrored for `u < 0`), with
/// `tol = abs + rel |u|`, `rel` [`ANGLE_TOL_REL_FREE`] or [`ANGLE_TOL_REL_PIVOT`].
pub(crate) fn released_in_range(
    out: &BendOutcome,
    gripper: GripperMode,
    abs: f64,
) -> Result<(), FeError> {
    let rel = match gripper {
        GripperMode::Free => ANGLE_TOL_REL_FREE,
        GripperMode::Pivot { .. } => ANGLE_TOL_REL_PIVOT,
    };
    let tol = abs + rel * out.u.abs();
    let (lo, hi) = if out.u >= 0.0 {
        (out.x_before, out.loaded_angle)
    } else {
        (out.loaded_angle, out.x_before)
    };
    if out.x_after >= lo - tol && out.x_after <= hi + tol {
        return Ok(());
    }
    Err(FeError::Invariant {
        check: "released-angle-range",
        phase: Phase::Release,
        detail: format!(
            "released angle {} deg outside [{}, {}] deg (start {} deg, input {} deg)",
            out.x_after.to_degrees(),
            lo.to_degrees(),
            hi.to_degrees(),
            out.x_before.to_degrees(),
            out.u.to_degrees()
        ),
    })
}

/// Absolute part of the released-angle range check's tolerance \[rad\].
pub const ANGLE_TOL_ABS: f64 = 1e-7;
/// Relative part (of `|u|`) of the released-angle range check's tolerance in `free` mode: under
/// a pure moment a re-bend below the largest earlier loaded angle retraces the unloading path
/// exactly, so only the solver's tolerance is allowed.
pub const ANGLE_TOL_REL_FREE: f64 = 1e-6;
/// Relative part (of `|u|`) of the released-angle range check's tolerance in `pivot` mode. A
/// re-bend's path of axial force and moment differs from the unloading path before it, so
/// fibers left on the yield surface by the residual stresses (near the neutral axis, where
/// the springback's elastic stress change is small) re-yield under the chord's compression,
/// and the angle drifts against a bend smaller than the springback by a fraction of it: after
/// 30 deg on the default webbing, 1.0e-3 of any re-bend up to 0.6 deg and 2.0e-3 at 1.5 deg
/// (`cargo run --release -p fe-plant --example drift`). The bound keeps that physics, with
/// room for other webbings, and rejects anything larger.
pub const ANGLE_TOL_REL_PIVOT: f64 = 5e-3;
