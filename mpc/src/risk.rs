//! The risk a user sets for the chance controllers, in the units of the command line and
//! the files (degrees, percent): `--epsilon`, `--delta`, `--controller-noise-deg`,
//! `--batch-spread-pct`, `--max-measurements`, and in a file the table `chance` of a
//! command's section (`[eval.chance]`). [`Risk::settings`] turns it into
//! [`ChanceSettings`]; [`Risk::spec`] gives it to a chance id (the other rules take none).

use serde::{Deserialize, Serialize};

use crate::chance::ChanceSettings;
use crate::select::{ControllerId, ControllerSpec};
use crate::MpcError;

/// The chance controllers' risk settings ([module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Risk {
    /// Largest accepted probability that one bend passes the band (the chance constraint).
    #[cfg_attr(feature = "cli", arg(id = "chance.epsilon", long = "epsilon",
        default_value_t = Risk::default().epsilon))]
    pub epsilon: f64,
    /// Largest accepted probability that a webbing declared in the band is not (the
    /// stopping test).
    #[cfg_attr(feature = "cli", arg(id = "chance.delta", long = "delta",
        default_value_t = Risk::default().delta))]
    pub delta: f64,
    /// The sensor sd the controller assumes, in deg.
    #[cfg_attr(feature = "cli", arg(id = "chance.noise_deg", long = "controller-noise-deg",
        default_value_t = Risk::default().noise_deg))]
    pub noise_deg: f64,
    /// The prior lot-to-lot spread of the springback, sd in % of it [default: the spread of
    /// the plant's grade (its specified yield stress and modulus ranges, thickness +-5 %);
    /// 10 % for a custom material].
    #[cfg_attr(
        feature = "cli",
        arg(id = "chance.batch_spread_pct", long = "batch-spread-pct")
    )]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_spread_pct: Option<f64>,
    /// Most measurements of one unmoved webbing before the controller decides without a
    /// confirmation (the first included).
    #[cfg_attr(feature = "cli", arg(id = "chance.max_measurements", long = "max-measurements",
        default_value_t = Risk::default().max_measurements))]
    pub max_measurements: usize,
}

impl Default for Risk {
    /// [`ChanceSettings::default`] in degrees and percent; the batch spread left to the
    /// plant ([`Risk::resolve`]).
    fn default() -> Self {
        let c = ChanceSettings::default();
        Self {
            epsilon: c.epsilon,
            delta: c.delta,
            noise_deg: crate::defaults::NOISE_DEG,
            batch_spread_pct: None,
            max_measurements: c.max_measurements,
        }
    }
}

impl Risk {
    /// These settings with the batch spread in force: the one given, else `grade_spread`
    /// (the plant grade's relative springback spread, `fe_plant::PlantConfig::springback_spread`),
    /// else [`ChanceSettings::default`]'s 10 %.
    pub fn resolve(self, grade_spread: Option<f64>) -> Risk {
        Risk {
            batch_spread_pct: Some(self.batch_spread_pct.unwrap_or_else(|| {
                100.0 * grade_spread.unwrap_or(ChanceSettings::default().batch_rel_sd)
            })),
            ..self
        }
    }

    /// The batch spread these settings use, in % ([`Risk::resolve`] without a grade).
    pub fn batch_spread(&self) -> f64 {
        self.resolve(None).batch_spread_pct.unwrap_or_default()
    }

    /// `base` with these settings (radians and fractions), checked; an error names the
    /// setting.
    pub fn settings(&self, base: ChanceSettings) -> Result<ChanceSettings, MpcError> {
        let s = ChanceSettings {
            epsilon: self.epsilon,
            delta: self.delta,
            noise_sd: self.noise_deg.to_radians(),
            batch_rel_sd: self.batch_spread() / 100.0,
            max_measurements: self.max_measurements,
            ..base
        };
        let spread = self.batch_spread();
        if !(spread.is_finite() && (0.0..=100.0).contains(&spread)) {
            return Err(MpcError::Invalid {
                field: "batch_spread_pct",
                reason: format!("must be in [0, 100] %, got {spread}"),
            });
        }
        if !(self.noise_deg.is_finite() && (0.0..=5.0).contains(&self.noise_deg)) {
            return Err(MpcError::Invalid {
                field: "noise_deg",
                reason: format!("must be in [0, 5] deg, got {}", self.noise_deg),
            });
        }
        s.validate()?;
        Ok(s)
    }

    /// Checks the settings; an error names the flag (`--epsilon: must be in (0, 1), got 0`).
    pub fn validate(&self) -> Result<(), String> {
        self.settings(ChanceSettings::default())
            .map(|_| ())
            .map_err(|e| match e {
                MpcError::Invalid { field, reason } => format!("--{}: {reason}", Self::flag(field)),
                e => e.to_string(),
            })
    }

    /// The flag of a field (`noise_sd` and `noise_deg`: `controller-noise-deg`).
    pub fn flag(field: &str) -> &'static str {
        match field {
            "epsilon" => "epsilon",
            "delta" => "delta",
            "noise_sd" | "noise_deg" => "controller-noise-deg",
            "batch_rel_sd" | "batch_spread_pct" => "batch-spread-pct",
            "max_measurements" => "max-measurements",
            _ => "chance",
        }
    }

    /// The spec of `id` with these settings if it is a chance controller (the others take
    /// none: the id alone).
    pub fn spec(&self, id: ControllerId) -> Result<ControllerSpec, MpcError> {
        Ok(match id {
            ControllerId::Chance { .. } => ControllerSpec {
                chance: self.settings(ChanceSettings::default())?,
                ..id.into()
            },
            _ => id.into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_risk_is_the_default_chance_settings_and_reaches_only_chance_ids() {
        let d = Risk::default();
        let s = d.settings(ChanceSettings::default()).unwrap();
        assert!((s.noise_sd - ChanceSettings::default().noise_sd).abs() < 1e-18);
        assert!((s.batch_rel_sd - 0.10).abs() < 1e-15);
        let r = Risk {
            epsilon: 0.05,
            delta: 0.02,
            noise_deg: 0.2,
            batch_spread_pct: Some(30.0),
            max_measurements: 2,
        };
        let id = |s: &str| s.parse::<ControllerId>().unwrap();
        let spec = r.spec(id("gp-chance-online")).unwrap();
        assert_eq!(
            (
                spec.chance.epsilon,
                spec.chance.delta,
                spec.chance.max_measurements
            ),
            (0.05, 0.02, 2)
        );
        assert!((spec.chance.noise_sd - 0.2f64.to_radians()).abs() < 1e-18);
        assert!((spec.chance.batch_rel_sd - 0.3).abs() < 1e-15);
        assert_eq!(r.spec(id("secant")).unwrap(), id("secant").into());
        for (bad, field) in [
            (Risk { epsilon: 0.0, ..d }, "epsilon"),
            (Risk { delta: 0.6, ..d }, "delta"),
            (
                Risk {
                    noise_deg: -1.0,
                    ..d
                },
                "noise_deg",
            ),
            (
                Risk {
                    batch_spread_pct: Some(200.0),
                    ..d
                },
                "batch_spread_pct",
            ),
            (
                Risk {
                    max_measurements: 0,
                    ..d
                },
                "max_measurements",
            ),
        ] {
            let e = bad.settings(ChanceSettings::default()).unwrap_err();
            assert!(
                matches!(e, MpcError::Invalid { field: f, .. } if f == field),
                "{e}"
            );
        }
    }

    #[test]
    fn the_batch_spread_is_the_users_else_the_grades_else_ten_percent() {
        let d = Risk::default();
        assert_eq!(d.batch_spread_pct, None);
        assert_eq!(d.resolve(None).batch_spread_pct, Some(10.0));
        let graded = d.resolve(Some(0.145));
        assert!((graded.batch_spread_pct.unwrap() - 14.5).abs() < 1e-12);
        let s = graded.settings(ChanceSettings::default()).unwrap();
        assert!((s.batch_rel_sd - 0.145).abs() < 1e-15);
        let given = Risk {
            batch_spread_pct: Some(3.0),
            ..d
        };
        assert_eq!(given.resolve(Some(0.145)), given);
        // Resolved once, it stays: what results.json records is what the run used.
        assert_eq!(graded.resolve(Some(0.5)), graded);
    }
}
