//! The 3-D solid plant: the same webbing as a CalculiX (`ccx`) model of 20-node hexahedra,
//! behind the same bend interface as [`crate::BendingPlant`].
//!
//! The model (DESIGN.md, "solid backend"): the strip `L x b x t`, half its width by symmetry,
//! C3D20R elements, `NLGEOM`, von Mises plasticity with the plant's yield stress and optional
//! linear hardening (`sigma_y = S + H eps_p`, isotropic, kinematic or mixed). The clamped face
//! `x = 0` is fixed; the gripped face `x = L` is a `*RIGID BODY` whose rotation node is
//! turned about the width axis:
//!
//! * `free`: only the rotation is prescribed, the reference node (the face centre) translates
//!   freely, so the strip carries a pure moment;
//! * `pivot`: the reference node sits on the strip's axis `d` behind the face and is held
//!   during a bend, so the face turns on a circle of radius `d` about it. The rigid body
//!   carries the reference node, so after a release it is again `d` behind the face along the
//!   face's normal: the next bend re-grips at the released pose.
//!
//! A bend is two runs. The first replays the history and turns the gripper to the loaded
//! angle, which gives the gripper's reactions; the second replays the same steps and then
//! releases: the gripper's constraint is replaced by `*CLOAD`s equal to those reactions,
//! ramped to zero (an abrupt release fails on fine meshes). The released angle is the rotation
//! node's. The plastic history is carried by re-running every earlier bend (loading and
//! release, with the reactions recorded when it was first run), so bend `k` costs about `k`
//! times a virgin bend: CalculiX's restart files gave a different released angle than the
//! uninterrupted run (the README's solid section), so they are not used.
//!
//! The outcome is checked like the beam plant's: a finite state, the commanded loaded pose
//! (rotation, and in pivot mode the held pivot and the face on its circle), the rigid grip
//! (the face's own rotation, from its top and bottom nodes, equals the rigid body's), a
//! completed release, and the released angle within `[x_k, x_k + u]` (mirrored for `u < 0`).

mod ccx;
mod deck;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::config::{GripperMode, PlantConfig};
use crate::error::{FeError, Phase};
use crate::plant::{released_in_range, BendOutcome, EndLoad, EndPose, PathPoint};

use ccx::{solid_err, Frame, RunOutput};
use deck::{DeckBend, GripLoads, Probes, MM};

/// Element divisions of the solid: along the length, across the half width, through the
/// thickness.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolidMesh {
    /// Elements along the free length `L`.
    pub length: usize,
    /// Elements across the half width `b / 2`.
    pub half_width: usize,
    /// Elements through the thickness `t`.
    pub thickness: usize,
}

impl Default for SolidMesh {
    /// `24 x 2 x 8`. Along the length and across the width 24 and 2 divisions are converged
    /// (doubling either moves a 20-deg pivot bend's springback by 0.04 %); through the
    /// thickness the pivot mode converges slowly and not monotonically (2, 4, 6, 8, 12
    /// divisions: 3.283, 3.426, 3.548, 3.520, 3.504 deg), and 8 is within 0.5 % of 12. Under
    /// a pure moment every mesh from 12 x 1 x 2 up is within 0.4 % (the README's table).
    fn default() -> Self {
        Self {
            length: 24,
            half_width: 2,
            thickness: 8,
        }
    }
}

impl std::fmt::Display for SolidMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}x{}", self.length, self.half_width, self.thickness)
    }
}

impl std::str::FromStr for SolidMesh {
    type Err = String;
    /// `LxWxT`, e.g. `24x2x4`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(['x', 'X']).collect();
        let bad = || {
            format!(
                "'{s}' is not a mesh: expected LENGTHxHALF_WIDTHxTHICKNESS divisions, e.g. 24x2x4"
            )
        };
        if parts.len() != 3 {
            return Err(bad());
        }
        let n: Vec<usize> = parts
            .iter()
            .map(|p| p.trim().parse::<usize>().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            length: n[0],
            half_width: n[1],
            thickness: n[2],
        })
    }
}

/// Settings of the solid backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolidSettings {
    /// Element divisions.
    pub mesh: SolidMesh,
    /// Initial (and largest) increments per loading step: the step's increment is at most
    /// `1 / loading_increments` of it.
    pub loading_increments: usize,
    /// Increments per release step.
    pub release_increments: usize,
    /// Threads of one `ccx` run (its equation solver and element loops). A dataset runs one
    /// plant per worker, so the default is 1.
    pub threads: usize,
    /// The CalculiX binary (`ccx` on the `PATH` by default).
    pub ccx: String,
    /// Where each run's folder is made (the system's temporary folder by default).
    pub work_dir: Option<PathBuf>,
    /// Keep every run's folder (deck, `.dat`, `.sta`); by default only a failed run's is kept.
    pub keep_files: bool,
    /// Longest one `ccx` run may take \[s\] before it is stopped and the bend fails.
    pub timeout_s: f64,
}

impl Default for SolidSettings {
    fn default() -> Self {
        Self {
            mesh: SolidMesh::default(),
            loading_increments: 10,
            release_increments: 4,
            threads: 1,
            ccx: "ccx".into(),
            work_dir: None,
            keep_files: false,
            timeout_s: 3600.0,
        }
    }
}

impl SolidSettings {
    /// Checks every field; the error names the first invalid one.
    pub fn validate(&self) -> Result<(), FeError> {
        let range = |field: &'static str, v: usize, max: usize| {
            if v == 0 || v > max {
                Err(FeError::InvalidConfig {
                    field,
                    reason: format!("must be between 1 and {max}, got {v}"),
                })
            } else {
                Ok(())
            }
        };
        range("solid.mesh.length", self.mesh.length, 400)?;
        range("solid.mesh.half_width", self.mesh.half_width, 32)?;
        range("solid.mesh.thickness", self.mesh.thickness, 32)?;
        range("solid.loading_increments", self.loading_increments, 1000)?;
        range("solid.release_increments", self.release_increments, 1000)?;
        range("solid.threads", self.threads, 256)?;
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0) {
            return Err(FeError::InvalidConfig {
                field: "solid.timeout_s",
                reason: format!(
                    "must be a positive number of seconds, got {}",
                    self.timeout_s
                ),
            });
        }
        if self.ccx.trim().is_empty() {
            return Err(FeError::InvalidConfig {
                field: "solid.ccx",
                reason: "must name the CalculiX binary".into(),
            });
        }
        Ok(())
    }
}

/// The CalculiX version `program -v` reports (e.g. `2.20`).
pub fn ccx_version(program: &str) -> Result<String, FeError> {
    let mut cmd = std::process::Command::new(program);
    cmd.arg("-v");
    let out = ccx::retry_busy(|| cmd.output()).map_err(|e| ccx::not_runnable(program, &e))?;
    let text = String::from_utf8_lossy(&out.stdout);
    text.split_whitespace()
        .skip_while(|w| *w != "Version")
        .nth(1)
        .map(str::to_string)
        .ok_or_else(|| {
            solid_err(format!(
                "`{program} -v` printed no version: {}",
                text.trim()
            ))
        })
}

/// The solid plant of one webbing, with its history of bends. `Clone` it to try a bend on a
/// copy (each copy runs in its own folders).
#[derive(Debug, Clone)]
pub struct SolidPlant {
    config: PlantConfig,
    /// The config in the bending plane's frame ([`PlantConfig::bending_frame`]): the strip
    /// the deck meshes, bent about its width axis (in plane: the strip `L x t x b`).
    frame: PlantConfig,
    settings: SolidSettings,
    model: String,
    probes: Probes,
    history: Vec<DeckBend>,
    angle: f64,
    pose: EndPose,
    plastic_work: f64,
}

/// The end pose and the gripper's load of one printed increment, in the beam plant's axes
/// and SI units, for the full width.
struct State {
    end: EndPose,
    /// The load about the end (as [`EndLoad`]).
    load: EndLoad,
    /// The rigid body's reference node `(x, y)` \[m\].
    reference: [f64; 2],
    /// Moment about the reference node \[N m\] (conjugate to the rotation).
    moment_ref: f64,
    /// The face's own rotation from its top and bottom nodes \[rad\].
    face_theta: f64,
}

impl SolidPlant {
    /// A virgin, flat webbing. Fails with [`FeError::InvalidConfig`] naming the bad field, or
    /// [`FeError::Solid`] when the CalculiX binary cannot be run.
    ///
    /// Of the config, the solid uses the material, the geometry (a linear width profile
    /// tapers the mesh), the mode (in plane it meshes the strip with its width as the
    /// depth: [`PlantConfig::bending_frame`]) and the gripper; it has no fiber section (`section`: the 3-D stress
    /// state follows from the geometry), elements, fibers or beam solver settings.
    pub fn new(config: PlantConfig, settings: SolidSettings) -> Result<Self, FeError> {
        config.validate()?;
        settings.validate()?;
        ccx_version(&settings.ccx)?;
        let frame = config.bending_frame();
        let (model, probes) = deck::model(&frame, &settings.mesh);
        Ok(Self {
            config,
            frame,
            settings,
            model,
            probes,
            history: Vec::new(),
            angle: 0.0,
            pose: EndPose {
                x: config.length,
                y: 0.0,
                theta: 0.0,
            },
            plastic_work: 0.0,
        })
    }

    /// The plant's configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// The solid backend's settings.
    pub fn settings(&self) -> &SolidSettings {
        &self.settings
    }

    /// Current released angle `x[k]` \[rad\].
    pub fn angle(&self) -> f64 {
        self.angle
    }

    /// Number of bends applied so far.
    pub fn bends(&self) -> usize {
        self.history.len()
    }

    /// The gripper's net work over all bends so far \[J\] (see [`BendOutcome::plastic_work`]).
    pub fn plastic_work(&self) -> f64 {
        self.plastic_work
    }

    /// The input deck that replays the history so far (for inspection or a run by hand).
    pub fn deck(&self) -> String {
        self.deck_of(&self.history)
    }

    fn deck_of(&self, bends: &[DeckBend]) -> String {
        deck::deck(
            &self.model,
            &self.frame,
            bends,
            self.settings.loading_increments,
            self.settings.release_increments,
        )
    }

    /// The end pose after the last release (the straight strip's before the first bend).
    pub fn end_pose(&self) -> EndPose {
        self.pose
    }

    /// Applies bend `u` \[rad\] from the current released pose and releases. On error the
    /// plant keeps its state from before the bend and the failed run's folder is kept (its
    /// path is in the message).
    ///
    /// [`BendOutcome::plastic_work`] is, for the solid, the gripper's net work over the bend
    /// (`sum M d theta + F . d r` at the reference node, loading and release): the plastic
    /// dissipation plus the change of the locked-in elastic energy of the residual stresses.
    /// [`BendOutcome::fully_plastic_at`] is `None` (a solid has no section to yield through);
    /// `iterations` and `cutbacks` count CalculiX's Newton iterations and extra attempts of
    /// the new bend's two steps.
    pub fn bend(&mut self, u: f64) -> Result<BendOutcome, FeError> {
        if !u.is_finite() {
            return Err(FeError::InvalidInput(u));
        }
        if u == 0.0 {
            return Ok(BendOutcome {
                x_before: self.angle,
                u,
                x_after: self.angle,
                loaded_angle: self.angle,
                loaded_end: self.pose,
                released_end: self.pose,
                reaction: EndLoad::default(),
                peak_moment: 0.0,
                increments: 0,
                iterations: 0,
                cutbacks: 0,
                path: Vec::new(),
                fully_plastic_at: None,
                plastic_work: 0.0,
            });
        }
        let dir = ccx::work_dir(self.settings.work_dir.as_deref())?;
        let result = self.bend_in(u, &dir);
        if result.is_ok() && !self.settings.keep_files {
            let _ = std::fs::remove_dir_all(&dir);
        }
        let (out, loads) = result?;
        self.history.push(DeckBend {
            loaded: out.loaded_angle,
            release: Some(loads),
        });
        self.angle = out.x_after;
        self.pose = out.released_end;
        self.plastic_work += out.plastic_work;
        Ok(out)
    }

    /// Runs `bends` in `dir` and checks that every step up to `steps` finished; a failure
    /// names the phase of the new bend (bend `k`, 1-based, is steps `2k - 1` and `2k`).
    fn run(
        &self,
        dir: &std::path::Path,
        bends: &[DeckBend],
        steps: usize,
    ) -> Result<RunOutput, FeError> {
        let out = ccx::run(
            &self.settings.ccx,
            self.settings.threads,
            std::time::Duration::from_secs_f64(self.settings.timeout_s),
            dir,
            &self.deck_of(bends),
        )?;
        let done = out
            .frames
            .last()
            .is_some_and(|f| (f.time - steps as f64).abs() < 1e-9);
        if out.errors.is_empty() && done {
            return Ok(out);
        }
        let k = self.history.len() + 1;
        // The .sta file lists the converged increments: the step after the last one that
        // finished, or the one in progress, is the one that failed.
        let (step, reached) = if out.last_step == 0 {
            (1, 0.0)
        } else {
            let r = out.last_time - (out.last_step - 1) as f64;
            if r >= 1.0 - 1e-9 {
                (out.last_step + 1, 0.0)
            } else {
                (out.last_step, r)
            }
        };
        let what = if step + 1 < 2 * k {
            format!("the replay of bend {} (step {step})", step.div_ceil(2))
        } else if step % 2 == 1 {
            format!("the {} phase of bend {k}", Phase::Loading)
        } else {
            format!("the {} phase of bend {k}", Phase::Release)
        };
        let why = if out.errors.is_empty() {
            "the run stopped early".to_string()
        } else {
            out.errors.join("; ")
        };
        Err(solid_err(format!(
            "{what} failed at {:.3} of the step: {why} (a finer mesh or more increments, \
             solid.loading_increments, may converge; deck and results kept in {})",
            reached.clamp(0.0, 1.0),
            dir.display()
        )))
    }

    fn bend_in(&self, u: f64, dir: &std::path::Path) -> Result<(BendOutcome, GripLoads), FeError> {
        let x0 = self.angle;
        let loaded = x0 + u;
        let m = self.history.len();
        let (load_end, release_end) = ((2 * m + 1) as f64, (2 * m + 2) as f64);
        let pivot = matches!(self.frame.gripper, GripperMode::Pivot { .. });
        let mut bends = self.history.clone();
        bends.push(DeckBend {
            loaded,
            release: None,
        });
        // Pass 1: the reactions at the loaded pose.
        let first = self.run(dir, &bends, 2 * m + 1)?;
        let held = first.frames.last().expect("run() checked the last frame");
        let rf = |node: usize| held.rf.get(&node).copied().unwrap_or([0.0; 3]);
        let loads = GripLoads {
            my: rf(self.probes.rotation)[1],
            fx: if pivot {
                rf(self.probes.reference)[0]
            } else {
                0.0
            },
            fz: if pivot {
                rf(self.probes.reference)[2]
            } else {
                0.0
            },
        };
        if ![loads.my, loads.fx, loads.fz].iter().all(|v| v.is_finite()) {
            return Err(FeError::Invariant {
                check: "finite-state",
                phase: Phase::Loading,
                detail: format!("the gripper's reactions are not finite: {loads:?}"),
            });
        }
        // Pass 2: the same steps, then the release.
        bends.last_mut().expect("pushed above").release = Some(loads);
        let second = self.run(dir, &bends, 2 * m + 2)?;
        let frames: Vec<&Frame> = second
            .frames
            .iter()
            .filter(|f| f.time > load_end - 1.0 + 1e-9)
            .collect();
        let mut path = Vec::with_capacity(frames.len());
        let mut states = Vec::with_capacity(frames.len());
        let reaction_state = self.state(held, None)?;
        for f in &frames {
            let loading = f.time <= load_end + 1e-9;
            // During the release the gripper's load is its `*CLOAD`s on the amplitude ramp.
            let ramp = (!loading).then_some(1.0 - (f.time - load_end));
            let s = self.state(f, ramp.map(|r| (r, &reaction_state)))?;
            path.push(PathPoint {
                loading,
                end: s.end,
                load: s.load,
            });
            states.push((loading, s));
        }
        let at = |t: f64| {
            frames
                .iter()
                .position(|f| (f.time - t).abs() < 1e-9)
                .map(|i| &states[i].1)
        };
        let (Some(loaded_state), Some(released)) = (at(load_end), at(release_end)) else {
            return Err(solid_err(format!(
                "the results in {} lack the loaded or the released increment",
                dir.display()
            )));
        };
        let peak_moment = states
            .iter()
            .filter(|(l, _)| *l)
            .map(|(_, s)| s.load.moment.abs())
            .fold(0.0, f64::max);
        // The gripper's work, trapezoidal over the printed increments from the unloaded start.
        let mut work = 0.0;
        let (mut theta, mut r, mut m_prev, mut f_prev) =
            (x0, self.reference_at_start(), 0.0, [0.0, 0.0]);
        for (_, s) in &states {
            let f = [s.load.fx, s.load.fy];
            work += 0.5 * (s.moment_ref + m_prev) * (s.end.theta - theta)
                + 0.5 * (f[0] + f_prev[0]) * (s.reference[0] - r[0])
                + 0.5 * (f[1] + f_prev[1]) * (s.reference[1] - r[1]);
            theta = s.end.theta;
            r = s.reference;
            m_prev = s.moment_ref;
            f_prev = f;
        }
        let count = |step: f64| {
            second
                .steps
                .get(&(step as usize))
                .copied()
                .unwrap_or_default()
        };
        let (a, b) = (count(load_end), count(release_end));
        let out = BendOutcome {
            x_before: x0,
            u,
            x_after: released.end.theta,
            loaded_angle: loaded,
            loaded_end: loaded_state.end,
            released_end: released.end,
            reaction: reaction_state.load,
            peak_moment,
            increments: a.increments + b.increments,
            iterations: a.iterations + b.iterations,
            cutbacks: a.cutbacks + b.cutbacks,
            path,
            fully_plastic_at: None,
            plastic_work: work,
        };
        self.check(&out, loaded_state, &states)?;
        Ok((out, loads))
    }

    /// Where the reference node is before the bend \[m\]: the pivot `d` behind the released
    /// face along its normal, or the face centre in free mode.
    fn reference_at_start(&self) -> [f64; 2] {
        let d = match self.frame.gripper {
            GripperMode::Free => 0.0,
            GripperMode::Pivot { distance } => distance,
        };
        let (x, y) = self.pose.behind(d);
        [x, y]
    }

    /// One printed increment in the beam plant's axes and SI units for the full width. With
    /// `ramp = Some((r, held))` the load is the release's, `r` times the loaded reactions.
    fn state(&self, f: &Frame, ramp: Option<(f64, &State)>) -> Result<State, FeError> {
        let p = &self.probes;
        let u = |node: usize| {
            f.u.get(&node).copied().ok_or_else(|| {
                solid_err(format!("no displacement of node {node} at time {}", f.time))
            })
        };
        let rf = |node: usize| f.rf.get(&node).copied().unwrap_or([0.0; 3]);
        let (ur, uref) = (u(p.rotation)?, u(p.reference)?);
        let faces = [u(p.face[0])?, u(p.face[1])?, u(p.face[2])?];
        let pos = |xz: [f64; 2], d: [f64; 3]| [(xz[0] + d[0]) / MM, (xz[1] + d[2]) / MM];
        let [bottom, centre, top] = [
            pos(p.face_xz[0], faces[0]),
            pos(p.face_xz[1], faces[1]),
            pos(p.face_xz[2], faces[2]),
        ];
        let theta = -ur[1];
        let face_theta = (-(top[0] - bottom[0])).atan2(top[1] - bottom[1]);
        let reference = pos(p.reference_xz, uref);
        let (moment_ref, force) = match ramp {
            Some((r, held)) => (r * held.moment_ref, [r * held.load.fx, r * held.load.fy]),
            None => {
                let pivot = matches!(self.frame.gripper, GripperMode::Pivot { .. });
                let fr = rf(p.reference);
                let force = if pivot {
                    [2.0 * fr[0], 2.0 * fr[2]]
                } else {
                    [0.0, 0.0]
                };
                (-2.0 * rf(p.rotation)[1] / MM, force)
            }
        };
        // The moment about the face centre: M_end = M_ref + (r_ref - r_end) x F.
        let arm = [reference[0] - centre[0], reference[1] - centre[1]];
        let moment = moment_ref + arm[0] * force[1] - arm[1] * force[0];
        Ok(State {
            end: EndPose {
                x: centre[0],
                y: centre[1],
                theta,
            },
            load: EndLoad {
                fx: force[0],
                fy: force[1],
                moment,
            },
            reference,
            moment_ref,
            face_theta,
        })
    }

    /// The physics checks of one bend (see the module's documentation).
    fn check(
        &self,
        out: &BendOutcome,
        loaded: &State,
        states: &[(bool, State)],
    ) -> Result<(), FeError> {
        let finite = states.iter().all(|(_, s)| {
            [
                s.end.x,
                s.end.y,
                s.end.theta,
                s.load.fx,
                s.load.fy,
                s.load.moment,
                s.face_theta,
            ]
            .iter()
            .all(|v| v.is_finite())
        });
        if !finite {
            return Err(FeError::Invariant {
                check: "finite-state",
                phase: Phase::Release,
                detail: "a printed displacement or reaction is not finite".into(),
            });
        }
        // The .dat file prints 7 significant digits: angles of order 1 rad to about 1e-7, a
        // face rotation from two nodes a thickness apart to about 1e-6 mm / t.
        let t_mm = self.frame.thickness * MM;
        let print_angle = 1e-6;
        let print_face = 1e-5 + 2e-6 / t_mm;
        let print_pos = 1e-5 / MM;
        for (loading, s) in states {
            if (s.face_theta - s.end.theta).abs() > print_face {
                return Err(FeError::Invariant {
                    check: "rigid-grip",
                    phase: if *loading {
                        Phase::Loading
                    } else {
                        Phase::Release
                    },
                    detail: format!(
                        "the gripped face turned {} deg, the gripper {} deg",
                        s.face_theta.to_degrees(),
                        s.end.theta.to_degrees()
                    ),
                });
            }
        }
        let start = self.reference_at_start();
        let mut off = (loaded.end.theta - out.loaded_angle).abs() > print_angle;
        if let GripperMode::Pivot { distance } = self.frame.gripper {
            let moved = (loaded.reference[0] - start[0]).hypot(loaded.reference[1] - start[1]);
            let radius =
                (loaded.end.x - loaded.reference[0]).hypot(loaded.end.y - loaded.reference[1]);
            off |= moved > print_pos || (radius - distance).abs() > print_pos;
        }
        if off {
            return Err(FeError::Invariant {
                check: "loaded-pose",
                phase: Phase::Loading,
                detail: format!(
                    "face at ({:e} m, {:e} m, {} deg) about the reference node at ({:e} m, \
                     {:e} m), commanded {} deg about ({:e} m, {:e} m)",
                    loaded.end.x,
                    loaded.end.y,
                    loaded.end.theta.to_degrees(),
                    loaded.reference[0],
                    loaded.reference[1],
                    out.loaded_angle.to_degrees(),
                    start[0],
                    start[1]
                ),
            });
        }
        released_in_range(out, self.frame.gripper, print_angle)
    }
}
