//! The MPC problem (paper eq. 7), validated once when built, and the closed loop's stopping
//! rules ([`Stopping`]), which are not part of the optimisation.

use serde::{Deserialize, Serialize};

use crate::MpcError;

/// What the inputs after the control horizon `M` are in the prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Tail {
    /// Zero: no further bend (the default; `u` is a relative rotation).
    #[default]
    Zero,
    /// Held equal to the M-th input (MATLAB nlmpc): bend again by the same amount.
    Hold,
}

impl std::str::FromStr for Tail {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "zero" => Ok(Tail::Zero),
            "hold" => Ok(Tail::Hold),
            o => Err(format!(
                "unknown control-horizon convention '{o}' (zero|hold)"
            )),
        }
    }
}

impl std::fmt::Display for Tail {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Tail::Zero => "zero",
            Tail::Hold => "hold",
        })
    }
}

/// The problem solved at every bend (angles in rad):
///
/// `min_u sum_{j=0}^{P-1} [Q (x[k+j] - x_ref)^2 + R u[k+j]^2] + Qf (x[k+P] - x_ref)^2`
///
/// subject to `x[k+j+1] = F(x[k+j], u[k+j])`, `u_min <= u[k+j] <= u_max` for the `M` free
/// inputs, `x_min <= x[k+j] <= x_max` for `j = 1..P`, and the inputs after the `M`-th given by
/// [`Tail`]. Only `u[k]` is applied. When the closed loop stops is not part of the problem: see
/// [`Stopping`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MpcProblem {
    /// Prediction horizon P.
    pub horizon: usize,
    /// Control horizon M (`1 <= M <= P`).
    pub control_horizon: usize,
    /// Stage weight on the tracking error.
    pub q: f64,
    /// Stage weight on the input.
    pub r: f64,
    /// Terminal weight on the tracking error.
    pub qf: f64,
    /// Lower input bound \[rad\].
    pub u_min: f64,
    /// Upper input bound \[rad\].
    pub u_max: f64,
    /// Lower state bound \[rad\].
    pub x_min: f64,
    /// Upper state bound \[rad\].
    pub x_max: f64,
    /// Target angle \[rad\].
    pub x_ref: f64,
    /// Inputs after the control horizon.
    pub tail: Tail,
}

impl MpcProblem {
    /// The paper's Table 3: Q = 10, R = 1, Qf = 10, u in [0, 30] deg, x in [0, 20] deg,
    /// x_ref = 20 deg, P = 2, M = 1, `zero` tail (its stopping rules: [`Stopping::paper`]).
    pub fn paper() -> Self {
        Self {
            horizon: 2,
            control_horizon: 1,
            q: 10.0,
            r: 1.0,
            qf: 10.0,
            u_min: 0.0,
            u_max: crate::defaults::U_MAX_DEG.to_radians(),
            x_min: 0.0,
            x_max: crate::defaults::TARGET_DEG.to_radians(),
            x_ref: crate::defaults::TARGET_DEG.to_radians(),
            tail: Tail::Zero,
        }
    }

    /// The paper's problem with the aggressive weights `Q = Qf = 1000`, `R = 1`.
    pub fn paper_aggressive() -> Self {
        Self {
            q: 1000.0,
            qf: 1000.0,
            ..Self::paper()
        }
    }

    /// Checks the problem: each kind of mistake is its own error.
    pub fn validate(&self) -> Result<(), MpcError> {
        for (field, value) in [
            ("Q", self.q),
            ("R", self.r),
            ("Qf", self.qf),
            ("u_min", self.u_min),
            ("u_max", self.u_max),
            ("x_min", self.x_min),
            ("x_max", self.x_max),
            ("x_ref", self.x_ref),
        ] {
            if !value.is_finite() {
                return Err(MpcError::NotFinite { field, value });
            }
        }
        if self.horizon == 0 || self.control_horizon == 0 || self.control_horizon > self.horizon {
            return Err(MpcError::Horizon {
                prediction: self.horizon,
                control: self.control_horizon,
            });
        }
        if self.control_horizon > MAX_CONTROL_HORIZON {
            return Err(MpcError::Invalid {
                field: "control_horizon",
                reason: format!(
                    "at most {MAX_CONTROL_HORIZON} (the global solver scans the input box), got {}",
                    self.control_horizon
                ),
            });
        }
        if self.horizon > MAX_HORIZON {
            return Err(MpcError::Invalid {
                field: "horizon",
                reason: format!("at most {MAX_HORIZON}, got {}", self.horizon),
            });
        }
        for (which, value) in [("Q", self.q), ("R", self.r), ("Qf", self.qf)] {
            if value < 0.0 {
                return Err(MpcError::NegativeWeight { which, value });
            }
        }
        if self.u_min > self.u_max {
            return Err(MpcError::ReversedBounds {
                which: "input",
                min: self.u_min,
                max: self.u_max,
            });
        }
        if self.x_min > self.x_max {
            return Err(MpcError::ReversedBounds {
                which: "state",
                min: self.x_min,
                max: self.x_max,
            });
        }
        Ok(())
    }
}

/// When a closed loop on one webbing stops: it converges at the first bend after which the
/// measured angle is within `tolerance` of the target, is overbent when it is beyond
/// `target + tolerance`, and stops after `max_bends` bends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stopping {
    /// Convergence tolerance on `|x - x_ref|` \[rad\].
    pub tolerance: f64,
    /// Most bends per webbing.
    pub max_bends: usize,
}

impl Stopping {
    /// The paper's: within 0.65 deg, at most 5 bends.
    pub fn paper() -> Self {
        Self {
            tolerance: crate::defaults::TOLERANCE_DEG.to_radians(),
            max_bends: crate::defaults::MAX_BENDS,
        }
    }

    /// Checks the rules: a positive, finite tolerance and at least one bend.
    pub fn validate(&self) -> Result<(), MpcError> {
        validate_tolerance(self.tolerance)?;
        if self.max_bends == 0 {
            return Err(MpcError::Invalid {
                field: "max_bends",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// A band half-width: positive and finite.
pub(crate) fn validate_tolerance(tolerance: f64) -> Result<(), MpcError> {
    if !tolerance.is_finite() {
        return Err(MpcError::NotFinite {
            field: "tolerance",
            value: tolerance,
        });
    }
    if tolerance <= 0.0 {
        return Err(MpcError::Invalid {
            field: "tolerance",
            reason: format!("must be positive, got {tolerance}"),
        });
    }
    Ok(())
}

/// Largest control horizon the global solver accepts (its scan grows as `grid^M`).
pub const MAX_CONTROL_HORIZON: usize = 3;
/// Largest prediction horizon.
pub const MAX_HORIZON: usize = 16;
