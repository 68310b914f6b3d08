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

use crate::confirm::{Confirm, Posterior};
use crate::select::{AnyController, Band, Choice, ControllerId, ControllerSpec, Models};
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

impl DoneReason {
    /// The name files and the cell's replies give it (`in-band`, `overbent`, `out-of-bends`,
    /// `controller-stopped`).
    pub fn name(self) -> &'static str {
        match self {
            DoneReason::InBand => "in-band",
            DoneReason::Overbent => "overbent",
            DoneReason::OutOfBends => "out-of-bends",
            DoneReason::ControllerStopped => "controller-stopped",
        }
    }
}

/// What the loop does after a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next {
    /// Bend by `u` \[rad\], in the plant's frame (signed as the target).
    Bend {
        /// The input.
        u: f64,
    },
    /// Measure the unmoved webbing again (the stopping test, [`crate::confirm`], cannot yet
    /// tell whether it is in the band; a measurement is far cheaper than a bend and does
    /// not fatigue the webbing).
    Measure,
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
    /// The angle the last decision took (the measurement, or the posterior mean), the input
    /// asked for (0 for a measure or an end), in the rule's frame, and whether it ended the
    /// webbing.
    last: Option<(f64, f64, bool)>,
    taken: usize,
    /// The stopping test, if any ([`crate::confirm`]).
    confirm: Option<Confirm>,
    /// The measurements of the unmoved webbing since the last bend, in the rule's frame.
    repeats: Vec<f64>,
    /// The rule's predicted mean and sd of the true angle after the last bend (the test's
    /// prior), in the rule's frame.
    prior: Option<(f64, f64)>,
    /// Whether the last step asked for a measurement.
    measuring: bool,
    /// Measurements asked for ([`Next::Measure`]).
    measures: usize,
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
            confirm: None,
            repeats: Vec::new(),
            prior: None,
            measuring: false,
            measures: 0,
        })
    }

    /// This session with the stopping test `c` ([`crate::confirm`]): in the band only when the
    /// posterior probability of the true angle being there is at least
    /// `1 - delta / max_measurements`, asking
    /// for more measurements ([`Next::Measure`]) while it cannot tell. Without it a single
    /// measurement in the band ends the webbing (the paper's rule).
    pub fn with_confirm(mut self, c: Confirm) -> Result<Self, MpcError> {
        c.validate()?;
        self.confirm = Some(c);
        Ok(self)
    }

    /// The stopping test in force.
    pub fn confirm(&self) -> Option<&Confirm> {
        self.confirm.as_ref()
    }

    /// Measurements asked for beyond the one after each bend ([`Next::Measure`]).
    pub fn measures(&self) -> usize {
        self.measures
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
            if self.measuring {
                self.repeats.push(xm);
            } else {
                self.policy.observe(xm_prev, u_prev, xm)?;
                self.repeats.clear();
                self.repeats.push(xm);
            }
        } else {
            self.repeats.clear();
            self.repeats.push(xm);
        }
        let done = |reason, bends| Step {
            next: Next::Done(reason),
            decided: None,
            bends,
        };
        let (lo, hi) = (band.target - band.tolerance, band.target + band.tolerance);
        // The angle decided on: the measurement, or with the stopping test the posterior
        // mean of the repeated measurements, and whether the test ends or measures first.
        let (x, test) = match self.confirm {
            None => (
                xm,
                if (xm - band.target).abs() <= band.tolerance {
                    Some(done(DoneReason::InBand, self.bends))
                } else if xm > hi {
                    Some(done(DoneReason::Overbent, self.bends))
                } else {
                    None
                },
            ),
            Some(c) => {
                let prior = self.prior.filter(|_| c.use_prediction);
                let post =
                    Posterior::of(prior, &self.repeats, c.noise_sd).ok_or(MpcError::Invalid {
                        field: "measured",
                        reason: "no measurement of the webbing".into(),
                    })?;
                let (p_in, p_over) = (post.p_between(lo, hi), post.p_above(hi));
                let test = if p_in >= 1.0 - c.delta / c.max_measurements as f64 {
                    Some(done(DoneReason::InBand, self.bends))
                } else if p_over >= 1.0 - c.delta {
                    Some(done(DoneReason::Overbent, self.bends))
                } else if self.repeats.len() < c.max_measurements && p_in + p_over >= 0.5 {
                    Some(Step {
                        next: Next::Measure,
                        decided: None,
                        bends: self.bends,
                    })
                } else if post.mean > hi {
                    Some(done(DoneReason::Overbent, self.bends))
                } else {
                    None
                };
                (post.mean, test)
            }
        };
        let step = if let Some(t) = test {
            t
        } else if self.bends >= band.max_bends {
            done(DoneReason::OutOfBends, self.bends)
        } else {
            let t = Instant::now();
            let c = self.policy.choose(x, &band)?;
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
                self.prior = c.predicted_sd.map(|sd| (c.predicted, sd));
                Step {
                    next: Next::Bend { u: sign * c.u },
                    decided,
                    bends: self.bends,
                }
            }
        };
        let u = match step.next {
            Next::Bend { u } => sign * u,
            Next::Measure | Next::Done(_) => 0.0,
        };
        self.measuring = step.next == Next::Measure;
        self.measures += usize::from(self.measuring);
        self.last = Some((x, u, step.is_done()));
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
        let spec = spec.into();
        Self::started(
            AnyController::new(spec, models, &rule_band)?,
            &spec,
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
        let spec = spec.into();
        let ctl = self.policy.next_webbing(spec, models, &rule_band)?;
        Self::started(ctl, &spec, rule_band, sign, loaded_max)
    }

    /// The session of `ctl` (built from `spec`) on a webbing with history `loaded_max`: the
    /// chance rules with their stopping test ([`crate::chance::ChanceSettings::confirm`]).
    fn started(
        mut ctl: AnyController,
        spec: &ControllerSpec,
        band: Band,
        sign: f64,
        loaded_max: f64,
    ) -> Result<Self, MpcError> {
        ctl.start_history(loaded_max)?;
        let s = Session::new(ctl, band, sign)?;
        match spec.id {
            ControllerId::Chance { .. } => s.with_confirm(spec.chance.confirm()),
            _ => Ok(s),
        }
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

    /// A rule that always bends by `u` and predicts `predicted` with spread `sd`.
    #[derive(Debug, Clone, Copy)]
    struct Fixed {
        u: f64,
        predicted: f64,
        sd: Option<f64>,
    }

    impl Policy for Fixed {
        fn choose(&mut self, _xm: f64, _band: &Band) -> Result<Choice, MpcError> {
            Ok(Choice {
                u: self.u,
                predicted: self.predicted,
                predicted_sd: self.sd,
                p_overbend: None,
                status: None,
            })
        }
        fn observe(&mut self, _xm: f64, _u: f64, _xm_next: f64) -> Result<(), MpcError> {
            Ok(())
        }
    }

    /// A confirming session of [`Fixed`] (20 +- 0.65 deg, sensor 0.08 deg, delta 1 %,
    /// at most 4 measurements per state), after its first bend from 0.
    fn confirming(sd_deg: Option<f64>) -> Session<Fixed> {
        let r = f64::to_radians;
        let rule = Fixed {
            u: r(22.0),
            predicted: r(20.0),
            sd: sd_deg.map(r),
        };
        let mut s = Session::new(rule, band(20.0), 1.0)
            .unwrap()
            .with_confirm(Confirm {
                delta: 0.01,
                noise_sd: r(0.08),
                max_measurements: 4,
                use_prediction: false,
            })
            .unwrap();
        assert!(matches!(s.step(0.0).unwrap().next, Next::Bend { .. }));
        s
    }

    #[test]
    fn the_stopping_test_measures_until_the_posterior_can_tell() {
        let r = f64::to_radians;
        let steps = |s: &mut Session<Fixed>, m: f64, n: usize| -> Vec<Next> {
            (0..n).map(|_| s.step(r(m)).unwrap().next).collect()
        };
        // 0.15 deg inside the upper edge: P_in = Phi(0.15 / (0.08 / sqrt n)) is 0.970, 0.996
        // and 0.99942 for n = 1..3, against 1 - delta / 4 = 0.9975: two more measurements.
        let mut s = confirming(None);
        let got = steps(&mut s, 20.5, 3);
        assert_eq!(
            got,
            [Next::Measure, Next::Measure, Next::Done(DoneReason::InBand)]
        );
        assert_eq!((s.measures(), s.bends(), s.taken()), (2, 1, 4));
        // 0.03 deg inside: still unsure after 4 (Phi(0.75) = 0.77): the rule is asked and
        // declines here; never "in band".
        let mut s = Session::new(
            Fixed {
                u: 0.0,
                ..*confirming(None).policy()
            },
            band(20.0),
            1.0,
        )
        .unwrap()
        .with_confirm(*confirming(None).confirm().unwrap())
        .unwrap();
        let got = steps(&mut s, 20.62, 4);
        assert_eq!(got[..3], [Next::Measure; 3]);
        assert_eq!(got[3], Next::Done(DoneReason::ControllerStopped));
        // 0.1 deg past the edge: measured until the posterior says past it.
        let mut s = confirming(None);
        let got = steps(&mut s, 20.75, 4);
        assert_eq!(got[3], Next::Done(DoneReason::Overbent), "{got:?}");
        // Clearly short: the rule bends at once.
        let mut s = confirming(None);
        assert!(matches!(s.step(r(18.0)).unwrap().next, Next::Bend { .. }));
        // With the rule's prediction (20 +- 0.1 deg) as the prior, a measurement 0.1 deg
        // inside the edge is confirmed at once (posterior 20.335 +- 0.0625 deg); by default
        // the prediction is not used.
        let mut s = confirming(Some(0.1));
        assert_eq!(s.step(r(20.55)).unwrap().next, Next::Measure);
        let c = Confirm {
            use_prediction: true,
            ..*s.confirm().unwrap()
        };
        let mut s = Session::new(*confirming(Some(0.1)).policy(), band(20.0), 1.0)
            .unwrap()
            .with_confirm(c)
            .unwrap();
        s.step(0.0).unwrap();
        assert_eq!(
            s.step(r(20.55)).unwrap().next,
            Next::Done(DoneReason::InBand)
        );
        // Without the test, one measurement in the band ends the webbing (the paper's rule).
        let mut s = Session::new(*confirming(None).policy(), band(20.0), 1.0).unwrap();
        s.step(0.0).unwrap();
        assert_eq!(
            s.step(r(20.62)).unwrap().next,
            Next::Done(DoneReason::InBand)
        );
    }

    #[test]
    fn a_confirming_session_replays_its_measure_decisions() {
        let r = f64::to_radians;
        // n = 1: P_in = Phi(2.5) = 0.9938 < 0.9975; n = 2: mean 20.46, sd 0.057 deg,
        // Phi(3.36): done on the last.
        let measured = [0.0, r(20.45), r(20.47)];
        let mut a = confirming(None);
        // `confirming` took the first measurement: replay the rest on it and all on a fresh
        // session of the same settings.
        let rest = a.replay(&measured[1..]).unwrap();
        let mut b = Session::new(*a.policy(), band(20.0), 1.0)
            .unwrap()
            .with_confirm(*a.confirm().unwrap())
            .unwrap();
        let all = b.replay(&measured).unwrap();
        assert_eq!(all[1..], rest[..]);
        assert_eq!(rest[0].next, Next::Measure);
        assert_eq!(rest[1].next, Next::Done(DoneReason::InBand));
        assert!(b.is_done() && b.step(r(20.0)).is_err());
    }

    #[test]
    fn a_reasons_name_is_its_serialised_form() {
        for r in [
            DoneReason::InBand,
            DoneReason::Overbent,
            DoneReason::OutOfBends,
            DoneReason::ControllerStopped,
        ] {
            let v = serde_json::to_value(r).unwrap();
            assert_eq!(v.as_str(), Some(r.name()));
        }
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
