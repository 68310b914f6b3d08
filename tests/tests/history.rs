//! The history-aware model on the FE plant: a webbing bent before the controller takes over
//! (the evaluation's pre-bent starts) is predicted from its released angle and its largest
//! loaded angle so far; the paper's two-input model sees only the angle. Both models are
//! trained on the committed data as the main job trains them.
use std::path::{Path, PathBuf};

use fe_plant::{BendingPlant, PlantConfig};
use mpc::{GpEnhanced, SpringbackModel};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// RMS of the first-bend prediction errors [deg] of `predict(x, u, h)` after each history in
/// `pre` (inputs in deg, bent on a fresh default webbing), over first bends of 2-14 deg.
fn first_bend_rms(pre: &[&[f64]], predict: &dyn Fn(f64, f64, f64) -> f64) -> f64 {
    let mut se = 0.0;
    let mut n = 0;
    for us in pre {
        for u_deg in [2.0, 4.0, 6.0, 8.0, 10.0, 14.0] {
            let mut p = BendingPlant::new(PlantConfig::default()).unwrap();
            let mut h = 0.0f64;
            for &v in *us {
                h = h.max(p.angle() + v.to_radians());
                p.bend(v.to_radians()).unwrap();
            }
            let x = p.angle();
            let u = f64::to_radians(u_deg);
            let truth = p.bend(u).unwrap().x_after;
            se += (predict(x, u, h) - truth).to_degrees().powi(2);
            n += 1;
        }
    }
    (se / n as f64).sqrt()
}

#[test]
fn pre_bent_webbings_are_predicted_from_their_history() {
    let data = bench::data::load(&root().join("data/triplets.csv")).unwrap();
    let restarts = GpEnhanced::DEFAULT_RESTARTS;
    let seed = GpEnhanced::DEFAULT_SEED;
    let gp = bench::control::train_gp(&data.samples(), data.c, restarts, seed).unwrap();
    let h = data.histories().unwrap();
    let gph =
        bench::control::train_history_gp(&data.samples(), &h, data.c, restarts, seed).unwrap();
    let plain = |x: f64, u: f64, _h: f64| gp.predict(x, u);
    let hist = |x: f64, u: f64, h: f64| gph.predict_at(x, u, h);
    // The evaluation's pre-bent starts: further bends, a re-bend, a reverse bend.
    let pre: [&[f64]; 4] = [&[8.0], &[14.0], &[14.0, 8.8], &[25.0, -8.0]];
    let (e_plain, e_hist) = (first_bend_rms(&pre, &plain), first_bend_rms(&pre, &hist));
    // Measured: 0.140 and 0.067 deg. The history removes at least 40 % of the error and
    // brings it below the measurement noise's 0.08 deg.
    assert!(
        e_hist < 0.6 * e_plain,
        "history-aware {e_hist} deg vs {e_plain} deg"
    );
    assert!(e_hist < 0.08, "history-aware {e_hist} deg");
    // From flat, where the two models see the same thing, both stay accurate.
    let flat: [&[f64]; 1] = [&[]];
    let (f_plain, f_hist) = (first_bend_rms(&flat, &plain), first_bend_rms(&flat, &hist));
    // (Measured: 0.002 and 0.008 deg.)
    assert!(
        f_plain < 0.02 && f_hist < 0.02,
        "flat: {f_plain} and {f_hist} deg"
    );
}
