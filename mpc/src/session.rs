//! One webbing's closed loop as a state machine: [`Session::step`] takes each measured angle
//! and answers with the next bend or why the webbing is done.
//!
//! The session owns everything the loop decides besides the bend itself, once for every
//! caller (the simulated closed loop [`crate::episode::simulate`], `bench eval`, `bench mpc`,
//! the plate planner and the robot cell's service):
//!
//! * the **stopping rules**, checked on every measurement `x_m` in this order: in the band
//!   (`|x_m - x_ref| <= tol`: [`DoneReason::InBand`]), past it (`x_m > x_ref + tol`: bending
//!   cannot undo it, [`DoneReason::Overbent`]), out of bends ([`DoneReason::OutOfBends`]), and
//!   a rule that declines to bend (`u = 0`: [`DoneReason::ControllerStopped`]);
//! * the **mirroring** of a negative target: the rule always bends toward positive angles, the
//!   session multiplies measurements and bends by the target's sign `s`
//!   (`x_rule = s x_plant`, `u_plant = s u_rule`; a virgin webbing is symmetric);
//! * the **learning hand-off**: before the decision at measurement `k >= 1` the rule observes
//!   the bend from measurement `k - 1` by input `u[k-1]` to measurement `k`, and
//!   [`Session::next_webbing`] hands what a learning rule learned to the next webbing;
//! * the **replay**: a session's decisions are a pure function of its settings and the
//!   measured angles, so [`Session::replay`] rebuilds them (the cell's journal does).

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::select::{AnyController, Band, Choice, ControllerSpec, Models};
use crate::MpcError;

/// A decision rule the session calls once per bend, in the rule's frame (targets and angles
/// positive): the eq.-7 MPC, the chance controllers, the secant rule, any caller's own.
pub trait Policy {
    /// The bend to apply at the measured angle `xm` \[rad\] for the webbing's band; `u = 0`
    /// when the rule chooses not to bend.
    fn choose(&mut self, xm: f64, band: &Band) -> Result<Choice, MpcError>;

    /// What the rule learns from one bend: from the measured `xm` by `u` to the measured
    /// `xm_next` \[rad\].
    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError>;

    /// States the plastic history of a webbing bent before the session: its largest loaded
    /// angle so far \[rad\] (0: flat and virgin). Rules without a history model ignore it.
    fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        check_history(loaded_max)
    }
}

/// A stated plastic history must be finite.
pub(crate) fn check_history(loaded_max: f64) -> Result<(), MpcError> {
    if loaded_max.is_finite() {
        Ok(())
    } else {
        Err(MpcError::NotFinite {
            field: "loaded_max",
            value: loaded_max,
        })
    }
}

impl<P: Policy + ?Sized> Policy for &mut P {
    fn choose(&mut self, xm: f64, band: &Band) -> Result<Choice, MpcError> {
        (**self).choose(xm, band)
    }
    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        (**self).observe(xm, u, xm_next)
    }
    fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        (**self).start_history(loaded_max)
    }
}

impl Policy for AnyController {
    fn choose(&mut self, xm: f64, band: &Band) -> Result<Choice, MpcError> {
        AnyController::choose(self, xm, band)
    }
    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        AnyController::observe(self, xm, u, xm_next)
    }
    fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        AnyController::start_history(self, loaded_max)
    }
}

/// Why a webbing is done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum DoneReason {
    /// The measured angle is within tolerance.
    InBand,
    /// The measured angle is past the band: bending cannot undo it.
    Overbent,
    /// Every bend allowed was used.
    OutOfBends,
    /// The rule chose not to bend (no bend it may make has an effect or is safe).
    ControllerStopped,
}

/// What the loop does after a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next {
    /// Bend by `u` \[rad\], in the plant's frame (signed as the target).
    Bend {
        /// The input.
        u: f64,
    },
    /// The webbing is done.
    Done(DoneReason),
}

/// A decision the rule was asked for, in the plant's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decided {
    /// The rule's choice, mirrored to the plant's frame (`u` 0 when it declined).
    pub choice: Choice,
    /// Wall time of the decision \[s\].
    pub solve_s: f64,
}

/// The session's answer to one measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Bend or done.
    pub next: Next,
    /// The rule's decision, when it was asked (not when a stopping rule ended the webbing
    /// first).
    pub decided: Option<Decided>,
    /// Bends asked for so far, a bend this step asks for included (when done: the bends
    /// made).
    pub bends: usize,
}

impl Step {
    /// Whether the webbing is done.
    pub fn is_done(&self) -> bool {
        matches!(self.next, Next::Done(_))
    }
}

/// One webbing's closed loop ([module docs](self)): a rule, its band in the rule's frame, the
/// target's sign, and what was measured and asked so far.
#[derive(Debug, Clone)]
pub struct Session<P> {
    policy: P,
    band: Band,
    sign: f64,
    bends: usize,
    /// The last measurement and input asked for, in the rule's frame, and whether it ended
    /// the webbing.
    last: Option<(f64, f64, bool)>,
    taken: usize,
}

/// Checks a band: finite target and input bound, positive tolerance and bound, a bend budget.
fn validate_band(band: &Band) -> Result<(), MpcError> {
    for (field, value) in [("target", band.target), ("u_max", band.u_max)] {
        if !value.is_finite() {
            return Err(MpcError::NotFinite { field, value });
        }
    }
    crate::problem::validate_tolerance(band.tolerance)?;
    if band.u_max <= 0.0 {
        return Err(MpcError::Invalid {
            field: "u_max",
            reason: format!("must be positive, got {}", band.u_max),
        });
    }
    if band.max_bends == 0 {
        return Err(MpcError::Invalid {
            field: "max_bends",
            reason: "must be at least 1".into(),
        });
    }
    Ok(())
}

impl<P: Policy> Session<P> {
    /// A session of `policy` on a webbing whose band, in the rule's frame, is `band`, the
    /// plant's frame being the rule's times `sign` (+1 or -1). The band is validated here.
    pub fn new(policy: P, band: Band, sign: f64) -> Result<Self, MpcError> {
        validate_band(&band)?;
        if sign != 1.0 && sign != -1.0 {
            return Err(MpcError::Invalid {
                field: "sign",
                reason: format!("must be +1 or -1, got {sign}"),
            });
        }
        Ok(Self {
            policy,
            band,
            sign,
            bends: 0,
            last: None,
            taken: 0,
        })
    }

    /// A session for a signed target `band.target` (the plant's frame): a negative target
    /// is bent as its mirror image.
    pub fn signed(policy: P, band: Band) -> Result<Self, MpcError> {
        let (band, sign) = rule_frame(band)?;
        Self::new(policy, band, sign)
    }

    /// The decision at the next measured angle `measured` \[rad\], in the plant's frame (the
    /// rule first observes the bend that led to it). A measurement after the webbing is done
    /// is refused ([`MpcError::Invalid`] on `measured`).
    pub fn step(&mut self, measured: f64) -> Result<Step, MpcError> {
        if !measured.is_finite() {
            return Err(MpcError::NotFinite {
                field: "measured",
                value: measured,
            });
        }
        let (band, sign) = (self.band, self.sign);
        let xm = sign * measured;
        if let Some((xm_prev, u_prev, done)) = self.last {
            if done {
                return Err(MpcError::Invalid {
                    field: "measured",
                    reason: format!(
                        "the webbing is done after {} measurements; no more are taken",
                        self.taken
                    ),
                });
            }
            self.policy.observe(xm_prev, u_prev, xm)?;
        }
        let done = |reason, bends| Step {
            next: Next::Done(reason),
            decided: None,
            bends,
        };
        let step = if (xm - band.target).abs() <= band.tolerance {
            done(DoneReason::InBand, self.bends)
        } else if xm > band.target + band.tolerance {
            done(DoneReason::Overbent, self.bends)
        } else if self.bends >= band.max_bends {
            done(DoneReason::OutOfBends, self.bends)
        } else {
            let t = Instant::now();
            let c = self.policy.choose(xm, &band)?;
            let solve_s = t.elapsed().as_secs_f64();
            if !c.u.is_finite() {
                return Err(MpcError::NotFinite {
                    field: "u",
                    value: c.u,
                });
            }
            let decided = Some(Decided {
                choice: Choice {
                    u: sign * c.u,
                    predicted: sign * c.predicted,
                    ..c
                },
                solve_s,
            });
            if c.u == 0.0 {
                Step {
                    decided,
                    ..done(DoneReason::ControllerStopped, self.bends)
                }
            } else {
                self.bends += 1;
                Step {
                    next: Next::Bend { u: sign * c.u },
                    decided,
                    bends: self.bends,
                }
            }
        };
        let u = match step.next {
            Next::Bend { u } => sign * u,
            Next::Done(_) => 0.0,
        };
        self.last = Some((xm, u, step.is_done()));
        self.taken += 1;
        Ok(step)
    }

    /// The steps for the measured angles `measured` (the first before any bend), one per
    /// measurement, as [`Session::step`] takes them.
    pub fn replay(&mut self, measured: &[f64]) -> Result<Vec<Step>, MpcError> {
        measured.iter().map(|&m| self.step(m)).collect()
    }

    /// Measurements taken.
    pub fn taken(&self) -> usize {
        self.taken
    }

    /// Bends asked for.
    pub fn bends(&self) -> usize {
        self.bends
    }

    /// Whether the webbing is done.
    pub fn is_done(&self) -> bool {
        self.last.is_some_and(|l| l.2)
    }

    /// The band in the rule's frame.
    pub fn band(&self) -> &Band {
        &self.band
    }

    /// The plant's frame relative to the rule's: +1, or -1 for a negative target.
    pub fn sign(&self) -> f64 {
        self.sign
    }

    /// The rule.
    pub fn policy(&self) -> &P {
        &self.policy
    }

    /// The rule, to change it between webbings.
    pub fn policy_mut(&mut self) -> &mut P {
        &mut self.policy
    }

    /// The rule, ending the session.
    pub fn into_policy(self) -> P {
        self.policy
    }
}

/// +1 for a target `>= 0`, -1 below.
fn sign_of(target: f64) -> f64 {
    if target < 0.0 {
        -1.0
    } else {
        1.0
    }
}

impl Session<AnyController> {
    /// The session of controller `spec` (an id, or an id with chance settings) on a webbing
    /// with the signed target `band.target` (plant's frame) and plastic history `loaded_max`
    /// \[rad\], in the bending direction (0: flat and virgin).
    pub fn open(
        spec: impl Into<ControllerSpec>,
        models: &Models,
        band: Band,
        loaded_max: f64,
    ) -> Result<Self, MpcError> {
        let (rule_band, sign) = rule_frame(band)?;
        Self::started(
            AnyController::new(spec, models, &rule_band)?,
            rule_band,
            sign,
            loaded_max,
        )
    }

    /// The session of the next webbing (signed target `band.target`, history `loaded_max`),
    /// with what this one's rule learned ([`AnyController::next_webbing`]: the online GP and
    /// its calibration, or the batch's scale; the other rules start afresh).
    pub fn next_webbing(
        self,
        spec: impl Into<ControllerSpec>,
        models: &Models,
        band: Band,
        loaded_max: f64,
    ) -> Result<Self, MpcError> {
        let (rule_band, sign) = rule_frame(band)?;
        let ctl = self.policy.next_webbing(spec, models, &rule_band)?;
        Self::started(ctl, rule_band, sign, loaded_max)
    }

    /// The session of `ctl` on a webbing with history `loaded_max`.
    fn started(
        mut ctl: AnyController,
        band: Band,
        sign: f64,
        loaded_max: f64,
    ) -> Result<Self, MpcError> {
        ctl.start_history(loaded_max)?;
        Session::new(ctl, band, sign)
    }
}

/// A signed band in the rule's frame, and its sign.
fn rule_frame(band: Band) -> Result<(Band, f64), MpcError> {
    validate_band(&band)?;
    Ok((
        Band {
            target: band.target.abs(),
            ..band
        },
        sign_of(band.target),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::select::ControllerId;
    use crate::Gardiner;

    fn band(target_deg: f64) -> Band {
        Band {
            target: target_deg.to_radians(),
            tolerance: 0.65f64.to_radians(),
            u_max: 30f64.to_radians(),
            max_bends: 5,
        }
    }

    fn gardiner_models() -> Models {
        Models::gardiner(Gardiner::new(0.024).unwrap())
    }

    fn open(target_deg: f64, id: &str) -> Session<AnyController> {
        Session::open(
            id.parse::<ControllerId>().unwrap(),
            &gardiner_models(),
            band(target_deg),
            0.0,
        )
        .unwrap()
    }

    #[test]
    fn the_stopping_rules_in_their_order() {
        let r = f64::to_radians;
        let mut s = open(20.0, "gardiner-chance");
        let first = s.step(0.0).unwrap();
        let Next::Bend { u } = first.next else {
            panic!("{first:?}");
        };
        assert!(u > r(20.0) && first.bends == 1 && first.decided.is_some());
        let p = first.decided.unwrap().choice.p_overbend.unwrap();
        assert!((0.0..=0.01 + 1e-9).contains(&p), "{p}");
        let d = s.step(r(19.8)).unwrap();
        assert_eq!(
            (d.next, d.bends, d.decided),
            (Next::Done(DoneReason::InBand), 1, None)
        );
        assert!(s.is_done() && s.step(r(19.9)).is_err());
        let mut s = open(20.0, "gardiner-chance");
        s.step(0.0).unwrap();
        assert_eq!(
            s.step(r(21.0)).unwrap().next,
            Next::Done(DoneReason::Overbent)
        );
        // Out of bends: the budget is checked after the band, before the rule is asked.
        let mut s = Session::open(
            "secant".parse::<ControllerId>().unwrap(),
            &gardiner_models(),
            Band {
                max_bends: 1,
                ..band(20.0)
            },
            0.0,
        )
        .unwrap();
        s.step(0.0).unwrap();
        let d = s.step(r(10.0)).unwrap();
        assert_eq!(
            (d.next, d.decided),
            (Next::Done(DoneReason::OutOfBends), None)
        );
    }

    #[test]
    fn a_negative_target_is_the_mirror_image() {
        let r = f64::to_radians;
        let (mut pos, mut neg) = (open(15.0, "secant"), open(-15.0, "secant"));
        for m in [0.0, 11.0, 13.9] {
            let (a, b) = (pos.step(r(m)).unwrap(), neg.step(-r(m)).unwrap());
            match (a.next, b.next) {
                (Next::Bend { u: ua }, Next::Bend { u: ub }) => {
                    assert_eq!(ua.to_bits(), (-ub).to_bits())
                }
                other => panic!("{other:?}"),
            }
        }
        assert_eq!((pos.sign(), neg.sign()), (1.0, -1.0));
        assert_eq!(pos.band(), neg.band());
    }

    #[test]
    fn a_replay_is_the_steps_again_and_prefix_stable() {
        let r = f64::to_radians;
        let m = [0.0, r(11.0), r(13.9)];
        let all = open(15.0, "secant").replay(&m).unwrap();
        for k in 1..=m.len() {
            let part = open(15.0, "secant").replay(&m[..k]).unwrap();
            for (a, b) in part.iter().zip(&all) {
                assert_eq!(a.next, b.next);
                assert_eq!(a.bends, b.bends);
            }
        }
        // The secant rule corrects by the springback it measured: aim 15 - 0.325 + (u0 - 11).
        let (Next::Bend { u: u0 }, Next::Bend { u: u1 }) = (all[0].next, all[1].next) else {
            panic!("{all:?}");
        };
        let expect = r(15.0) - r(0.325) + (u0 - r(11.0)) - r(11.0);
        assert!((u1 - expect).abs() < 1e-12, "{u1} vs {expect}");
    }

    #[test]
    fn bad_bands_and_measurements_name_their_field() {
        let models = gardiner_models();
        let id: ControllerId = "secant".parse().unwrap();
        for (b, field) in [
            (
                Band {
                    tolerance: 0.0,
                    ..band(20.0)
                },
                "tolerance",
            ),
            (
                Band {
                    target: f64::NAN,
                    ..band(20.0)
                },
                "target",
            ),
            (
                Band {
                    max_bends: 0,
                    ..band(20.0)
                },
                "max_bends",
            ),
            (
                Band {
                    u_max: -1.0,
                    ..band(20.0)
                },
                "u_max",
            ),
        ] {
            let e = Session::open(id, &models, b, 0.0).err().unwrap();
            assert!(e.to_string().contains(field), "{field}: {e}");
        }
        let e = Session::open(id, &models, band(20.0), f64::NAN)
            .err()
            .unwrap();
        assert!(e.to_string().contains("loaded_max"), "{e}");
        let e = open(20.0, "secant").step(f64::INFINITY).err().unwrap();
        assert!(e.to_string().contains("measured"), "{e}");
    }
}
