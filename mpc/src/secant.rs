//! The secant rule (`secant`): no model; it aims `tolerance / 2` short of the target plus the
//! springback it last measured (none before the first bend) and corrects after every bend:
//! `u = clamp(x_ref - tol / 2 + s_last - x_m, 0, u_max)`, `s_last = x_m + u - x_m,next`.

use crate::select::{Band, Choice};
use crate::session::Policy;
use crate::MpcError;

/// The secant rule's state: the springback of its last bend.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Secant {
    /// The springback of the last bend, measured \[rad\] (none before the first).
    pub last_springback: Option<f64>,
}

impl Policy for Secant {
    fn choose(&mut self, xm: f64, band: &Band) -> Result<Choice, MpcError> {
        let aim = band.target - 0.5 * band.tolerance;
        let u = (aim + self.last_springback.unwrap_or(0.0) - xm).clamp(0.0, band.u_max);
        Ok(Choice {
            u,
            // It expects to land on its aim once it has measured a springback.
            predicted: if self.last_springback.is_some() {
                aim
            } else {
                f64::NAN
            },
            predicted_sd: None,
            p_overbend: None,
            status: None,
        })
    }

    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        self.last_springback = Some(xm + u - xm_next);
        Ok(())
    }
}
