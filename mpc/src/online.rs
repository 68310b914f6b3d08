//! The online chance controller (`gp-chance-online`, `gph-chance-online`,
//! `gp-chance-online-refitN`): the chance-constrained rule on its own copy of the GP, which
//! learns every measured bend (its measured start, input and measured result) by a rank-one
//! extension of its factor, hyperparameters fixed (or refitted every `N` bends), forgetting the
//! oldest past [`ONLINE_MEMORY`] bends; beside it the controller calibrates its predictive
//! spread from the innovations of every bend ([`crate::Calibration`]).

use crate::chance::{Calibration, ChanceController, ChanceSettings};
use crate::model::{GpEnhanced, Sample, WithHistory};
use crate::select::{problem, Band, Choice};
use crate::session::{check_history, Policy};
use crate::{MpcError, Tail};

/// Most bends `gp-chance-online` keeps learned; past it the oldest learned bend is dropped
/// (a refit of the remaining data with the same hyperparameters).
pub const ONLINE_MEMORY: usize = 400;

/// The online chance controller on one webbing.
#[derive(Debug, Clone)]
pub struct OnlineChance {
    /// The controller, owning its GP.
    pub ctl: ChanceController<WithHistory<GpEnhanced>>,
    /// Bends learned so far (at most [`ONLINE_MEMORY`]).
    pub learned: usize,
    /// Bends between refits of the hyperparameters (`None`: never).
    pub refit_every: Option<usize>,
    /// Bends measured since the batch began (the refits' clock).
    pub seen: usize,
}

impl OnlineChance {
    /// The rule on a copy of `gp` for the band `band`, learning from nothing yet.
    pub fn new(
        gp: GpEnhanced,
        band: &Band,
        settings: ChanceSettings,
        refit_every: Option<usize>,
    ) -> Result<Self, MpcError> {
        let p = problem(band.target, 1.0, Tail::Zero);
        Ok(Self {
            ctl: ChanceController::new(WithHistory::new(gp), p, band.tolerance, settings)?
                .calibrating(Calibration::default()),
            learned: 0,
            refit_every,
            seen: 0,
        })
    }

    /// The rule for the next webbing (band `band`), flat and virgin: what was learned stays
    /// (the GP's bends, the calibration, the refits' clock), the history not.
    pub fn next_webbing(self, band: &Band) -> Result<Self, MpcError> {
        let p = problem(band.target, 1.0, Tail::Zero);
        let cs = *self.ctl.settings();
        let calibration = self.ctl.calibration().cloned().unwrap_or_default();
        let model = WithHistory::new(self.ctl.into_model().model);
        Ok(Self {
            ctl: ChanceController::new(model, p, band.tolerance, cs)?.calibrating(calibration),
            ..self
        })
    }

    /// Adds one measured bend to the GP, dropping its oldest learned bend once
    /// [`ONLINE_MEMORY`] are held.
    fn learn(&mut self, x: f64, u: f64, x_next: f64) -> Result<(), MpcError> {
        let WithHistory { model, loaded_max } = self.ctl.model_mut();
        if self.learned >= ONLINE_MEMORY {
            let n0 = model.gp.len() - self.learned;
            model.gp = model.gp.refit(|i| i != n0)?;
            self.learned -= 1;
        }
        model.observe_at(Sample { x, u, x_next }, *loaded_max)?;
        self.learned += 1;
        Ok(())
    }
}

impl Policy for OnlineChance {
    fn choose(&mut self, xm: f64, band: &Band) -> Result<Choice, MpcError> {
        Policy::choose(&mut self.ctl, xm, band)
    }

    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), MpcError> {
        // The calibration judges the prediction the bend was chosen with, before the GP
        // learns it.
        self.ctl.observe(xm, u, xm_next)?;
        self.learn(xm, u, xm_next)?;
        self.seen += 1;
        if self
            .refit_every
            .is_some_and(|n| self.seen.is_multiple_of(n))
        {
            self.ctl.model_mut().model.refit_hyperparameters()?;
        }
        self.ctl.model_mut().bend(xm, u);
        Ok(())
    }

    fn start_history(&mut self, loaded_max: f64) -> Result<(), MpcError> {
        check_history(loaded_max)?;
        self.ctl.model_mut().loaded_max = loaded_max;
        Ok(())
    }
}
