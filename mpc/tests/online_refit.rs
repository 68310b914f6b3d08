//! `gp-chance-online-refitN`: the online GP's hyperparameters are refitted after every N
//! measured bends, and only then; the id round-trips; the refitted controller decides as a
//! controller built on the refitted model.
mod common;
use common::{gp_model, true_law};

use mpc::{AnyController, Band, ControllerId, Gardiner, Learning, Models, MpcProblem};

#[test]
fn the_online_gp_refits_its_hyperparameters_every_n_bends() {
    let id: ControllerId = "gp-chance-online-refit3".parse().unwrap();
    assert_eq!(
        id,
        ControllerId::Chance {
            model: mpc::ModelKind::Gp,
            learning: Learning::Online {
                refit_every: Some(3)
            },
        }
    );
    assert_eq!(id.to_string(), "gp-chance-online-refit3");
    assert!(id.learns());
    for bad in [
        "gp-chance-online-refit0",
        "gp-chance-online-refit",
        "gardiner-chance-online",
        "gp-chance-offline",
    ] {
        assert!(bad.parse::<ControllerId>().is_err(), "{bad}");
    }
    let gp = gp_model();
    let models = Models {
        gardiner: Gardiner::new(common::c()).unwrap(),
        gp: Some(std::sync::Arc::new(gp.clone())),
        gp_history: None,
    };
    let band = Band {
        target: 20f64.to_radians(),
        tolerance: 0.65f64.to_radians(),
        u_max: MpcProblem::paper().u_max,
        max_bends: 5,
    };
    let theta = |c: &AnyController| match c {
        AnyController::ChanceOnline(c) => c.ctl.model().model.gp.kernel().theta(),
        _ => panic!("not the online rule"),
    };
    let mut refitting = AnyController::new(id, &models, &band).unwrap();
    let plain_id: ControllerId = "gp-chance-online".parse().unwrap();
    let mut plain = AnyController::new(plain_id, &models, &band).unwrap();
    let theta0 = theta(&refitting);
    // A batch 15 % softer than the model: bends whose residuals the nominal fit has not seen.
    let plant = |x: f64, u: f64| x + u - 0.85 * (x + u - true_law(x, u));
    let mut thetas = Vec::new();
    for k in 0..6 {
        let x = 0.01 * k as f64;
        let u = 0.12 + 0.05 * k as f64;
        let next = plant(x, u);
        refitting.observe(x, u, next).unwrap();
        plain.observe(x, u, next).unwrap();
        thetas.push(theta(&refitting));
    }
    // Hyperparameters move at the 3rd and 6th bends only; the plain online GP's never.
    assert_eq!(thetas[0], theta0);
    assert_eq!(thetas[1], theta0);
    assert_ne!(thetas[2], theta0);
    assert_eq!(thetas[3], thetas[2]);
    assert_eq!(thetas[4], thetas[2]);
    assert_ne!(thetas[5], thetas[2]);
    assert_eq!(theta(&plain), theta0);
    // The same bends on a copy of the nominal model, refitted after the 3rd and the 6th.
    let mut replay = gp.clone();
    for k in 0..6 {
        let x = 0.01 * k as f64;
        let u = 0.12 + 0.05 * k as f64;
        replay
            .observe(mpc::Sample {
                x,
                u,
                x_next: plant(x, u),
            })
            .unwrap();
        if (k + 1) % 3 == 0 {
            replay.refit_hyperparameters().unwrap();
        }
    }
    assert_eq!(thetas[5], replay.gp.kernel().theta());
    // The decision after the refits is the one of a controller on the replayed model, with
    // the calibration the bends taught it (the softer batch's bends missed the nominal
    // prediction, so its spread widened).
    let x = 0.1;
    let (u_r, p_r) = refitting.decide(x, &band).unwrap();
    let calibration = match &refitting {
        AnyController::ChanceOnline(c) => c.ctl.calibration().unwrap().clone(),
        _ => unreachable!(),
    };
    assert_eq!(calibration.bends, 6);
    let mut fresh = AnyController::new(plain_id, &models, &band).unwrap();
    if let AnyController::ChanceOnline(c) = &mut fresh {
        c.ctl.model_mut().model = replay.clone();
        c.ctl = c.ctl.clone().calibrating(calibration);
    }
    let (u_f, p_f) = fresh.decide(x, &band).unwrap();
    assert_eq!(
        (u_r.to_bits(), p_r.to_bits()),
        (u_f.to_bits(), p_f.to_bits())
    );
}
