//! One webbing's session: the controller's decisions as a pure function of the session's
//! settings and the angles measured so far.
//!
//! Nothing of a session lives only in memory: its decisions are recomputed from the journal
//! by replaying the controller over the measured angles ([`replay`]), the same calls in the
//! same order as the in-process closed loop (`bench`'s): before the decision at measurement
//! `k >= 1`, the controller observes the bend from measurement `k - 1` by input `u[k-1]` to
//! measurement `k`. So a restarted service returns exactly the decisions it returned before,
//! and a learning controller's state is rebuilt from the journal.

use mpc::select::{AnyController, Band, Models};
use mpc::{MpcProblem, Session};

pub use crate::api::{
    check_angle, Decision, DecisionKind, DoneReason, SessionSpec, MAX_ANGLE_DEG, MAX_BENDS,
};
use crate::CellError;

/// A session's controller between two measurements: the closed loop's state machine
/// ([`mpc::Session`]) on the session's band. [`replay`] steps it over the journal; the
/// service keeps it in memory for an open session so that the next measurement costs one
/// decision instead of a replay.
pub struct Stepper {
    session: Session<AnyController>,
}

impl Stepper {
    /// A session's controller before its first measurement.
    pub fn new(spec: &SessionSpec, models: &Models) -> Result<Self, CellError> {
        let controller = spec.controller_spec()?;
        let band = Band {
            target: spec.target_deg.to_radians(),
            tolerance: spec.tolerance_deg.to_radians(),
            u_max: MpcProblem::paper().u_max,
            max_bends: spec.max_bends,
        };
        let loaded_max = spec.loaded_max_deg.unwrap_or(0.0).to_radians();
        Ok(Self {
            session: Session::open(controller, models, band, loaded_max)?,
        })
    }

    /// Measurements taken.
    pub fn taken(&self) -> usize {
        self.session.taken()
    }

    /// The decision at the next measured angle `m` \[deg\] (the controller first observes the
    /// bend that led to it).
    pub fn step(&mut self, m: f64) -> Result<Decision, CellError> {
        check_angle("angle_deg", m)?;
        if self.session.is_done() {
            return Err(CellError::Finished(self.session.taken()));
        }
        let step = self.session.step(m.to_radians()).map_err(|e| match e {
            mpc::MpcError::NotFinite { field: "u", value } => CellError::Internal(format!(
                "the controller returned a non-finite input {value}"
            )),
            e => CellError::Mpc(e),
        })?;
        Ok(Decision::of(&step))
    }
}

/// The decisions for the measured angles `measured_deg` (the first before any bend), one per
/// measurement, the way the in-process closed loop takes them. A measurement after a decision
/// that finished the session is an error.
pub fn replay(
    spec: &SessionSpec,
    models: &Models,
    measured_deg: &[f64],
) -> Result<Vec<Decision>, CellError> {
    let mut st = Stepper::new(spec, models)?;
    measured_deg.iter().map(|&m| st.step(m)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(target: f64, controller: &str) -> SessionSpec {
        SessionSpec {
            target_deg: target,
            controller: controller.into(),
            model: None,
            tolerance_deg: 0.65,
            max_bends: 5,
            loaded_max_deg: None,
            request_id: None,
            chance: None,
        }
    }

    fn models() -> Models {
        Models::gardiner(mpc::Gardiner::new(0.024).unwrap())
    }

    #[test]
    fn a_session_ends_in_band_past_it_or_out_of_bends() {
        let m = models();
        let s = spec(20.0, "gardiner-chance");
        let d = replay(&s, &m, &[0.0]).unwrap();
        assert!(!d[0].done && d[0].u_deg > 20.0 && d[0].bend == 1, "{d:?}");
        let p = d[0].p_overbend.unwrap();
        assert!((0.0..=0.01 + 1e-9).contains(&p), "{p}");
        let d = replay(&s, &m, &[0.0, 19.8]).unwrap();
        assert_eq!(d[1].reason, Some(DoneReason::InBand));
        assert_eq!((d[1].u_deg, d[1].done), (0.0, true));
        let d = replay(&s, &m, &[0.0, 21.0]).unwrap();
        assert_eq!(d[1].reason, Some(DoneReason::Overbent));
        assert!(matches!(
            replay(&s, &m, &[0.0, 19.8, 19.9]),
            Err(CellError::Finished(2))
        ));
        // A negative target: the same decisions, mirrored.
        let neg = replay(&spec(-20.0, "gardiner-chance"), &m, &[0.0]).unwrap();
        assert_eq!(neg[0].u_deg, -replay(&s, &m, &[0.0]).unwrap()[0].u_deg);
    }

    #[test]
    fn the_session_bodys_risk_reaches_the_decision_and_the_record() {
        let m = models();
        let first = |chance: Option<mpc::Risk>| {
            let s = SessionSpec {
                chance,
                ..spec(20.0, "gardiner-chance")
            };
            replay(&s, &m, &[0.0]).unwrap()[0].u_deg
        };
        let bold = mpc::Risk {
            epsilon: 0.3,
            ..mpc::Risk::default()
        };
        assert!(
            first(Some(bold)) > first(None),
            "a larger accepted risk bends further"
        );
        assert_eq!(first(Some(mpc::Risk::default())), first(None));
        let s = SessionSpec {
            chance: Some(bold),
            ..spec(20.0, "gardiner-chance")
        };
        assert_eq!(s.chance_in_force(), Some(bold));
        assert_eq!(
            spec(20.0, "gp-chance").chance_in_force(),
            Some(mpc::Risk::default())
        );
        assert_eq!(spec(20.0, "gp").chance_in_force(), None);
        // The served grade's spread fills a missing batch spread, and a wider prior makes
        // the first bend more cautious; a given spread and a non-chance spec stay.
        let ti = fe_plant::Grade::TiGrade2
            .range()
            .springback_spread(fe_plant::THICKNESS_TOLERANCE);
        let r = spec(20.0, "gardiner-chance").resolved(Some(ti));
        assert_eq!(r.chance.and_then(|c| c.batch_spread_pct), Some(100.0 * ti));
        assert!(
            first(r.chance) < first(None),
            "a wider batch prior bends less at first"
        );
        let given = SessionSpec {
            chance: Some(mpc::Risk {
                batch_spread_pct: Some(3.0),
                ..bold
            }),
            ..spec(20.0, "gardiner-chance")
        };
        assert_eq!(given.clone().resolved(Some(ti)), given);
        assert_eq!(spec(20.0, "gp").resolved(Some(ti)), spec(20.0, "gp"));
        assert_eq!(
            spec(20.0, "gp-chance").resolved(None).chance_in_force(),
            Some(mpc::Risk {
                batch_spread_pct: Some(10.0),
                ..mpc::Risk::default()
            })
        );
    }

    #[test]
    fn replay_is_deterministic_and_prefix_stable() {
        let m = models();
        let s = spec(15.0, "secant");
        let all = replay(&s, &m, &[0.0, 11.0, 13.9]).unwrap();
        for k in 1..=3 {
            let part = replay(&s, &m, &[0.0, 11.0, 13.9][..k]).unwrap();
            assert_eq!(part[..], all[..k]);
        }
        // The secant rule corrects by the springback it measured: aim 15 - 0.325 + (u0 - 11).
        let u0 = all[0].u_deg;
        assert!((all[1].u_deg - (15.0 - 0.325 + (u0 - 11.0) - 11.0)).abs() < 1e-9);
    }

    #[test]
    fn bad_specs_name_their_field() {
        let m = models();
        for (s, f) in [
            (spec(f64::NAN, "gp"), "target_deg"),
            (spec(120.0, "gp"), "target_deg"),
            (spec(20.0, "pid"), "controller"),
            (spec(20.0, "oracle"), "controller"),
            (
                SessionSpec {
                    max_bends: 0,
                    ..spec(20.0, "gp")
                },
                "max_bends",
            ),
            (
                SessionSpec {
                    loaded_max_deg: Some(-1.0),
                    ..spec(20.0, "gph-chance")
                },
                "loaded_max_deg",
            ),
            (
                SessionSpec {
                    loaded_max_deg: Some(f64::NAN),
                    ..spec(20.0, "gph-chance")
                },
                "loaded_max_deg",
            ),
            (
                SessionSpec {
                    tolerance_deg: -1.0,
                    ..spec(20.0, "gp")
                },
                "tolerance_deg",
            ),
            (
                SessionSpec {
                    chance: Some(mpc::Risk::default()),
                    ..spec(20.0, "gp")
                },
                "chance",
            ),
            (
                SessionSpec {
                    chance: Some(mpc::Risk {
                        delta: 0.0,
                        ..mpc::Risk::default()
                    }),
                    ..spec(20.0, "gp-chance-online")
                },
                "chance",
            ),
        ] {
            match s.validate() {
                Err(CellError::Field { field, .. }) => assert_eq!(field, f),
                other => panic!("{f}: {other:?}"),
            }
        }
        match replay(&spec(20.0, "gardiner"), &m, &[f64::INFINITY]) {
            Err(CellError::Field { field, .. }) => assert_eq!(field, "angle_deg"),
            other => panic!("{other:?}"),
        }
        // A GP controller on a service without a GP.
        assert!(matches!(
            replay(&spec(20.0, "gp"), &m, &[0.0]),
            Err(CellError::Mpc(_))
        ));
    }
}
