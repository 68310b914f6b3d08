//! A perfectly plastic webbing's re-bend can have two equilibrium paths: the collapse load of
//! perfect plasticity is unique, its mechanism is not. Sequence 41 of the default dataset
//! (6.24 deg, then 17.38 deg from the released 2.42 deg) ends at 16.309 or at 16.333 deg on
//! every mesh, step and fiber count tried; which one Newton follows depends on its path (the
//! tolerance, the step). Any hardening makes the answer unique.

use fe_plant::{BendingPlant, PlantConfig};

/// The two bends of dataset sequence 41 \[rad\].
const SEQUENCE_41: [f64; 2] = [0.1089110979370578, 0.3032532854189194];

/// The released angle after the sequence \[deg\], for hardening `h` \[Pa\] and solver settings.
fn rebend(h: f64, increment_deg: f64, tolerance: f64) -> f64 {
    let mut c = PlantConfig::default();
    c.material.hardening_modulus = h;
    c.solver.max_increment = Some(increment_deg.to_radians());
    c.solver.tolerance = tolerance;
    let mut p = BendingPlant::new(c).expect("valid config");
    let mut x = f64::NAN;
    for u in SEQUENCE_41 {
        x = p.bend(u).expect("the plant's checks pass").x_after;
    }
    x.to_degrees()
}

fn spread(v: &[f64]) -> f64 {
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    hi - lo
}

#[test]
fn a_hardening_re_bend_has_one_answer_and_a_perfectly_plastic_one_two_close_ones() {
    let settings = [(0.3125, 1e-8), (0.15625, 1e-8), (0.3125, 1e-10)];
    // H = 100 MPa (0.15 % of E): the settings agree to 1e-4 deg (measured); 1e-3 is asserted.
    let hard: Vec<f64> = settings.iter().map(|&(i, t)| rebend(100e6, i, t)).collect();
    assert!(spread(&hard) <= 1e-3, "hardening: {hard:?}");
    // H = 0: the two paths are 0.024 deg apart (measured: 16.3086, 16.3327, 16.3086); every
    // answer passes the plant's checks and none leaves the pair.
    let epp: Vec<f64> = settings.iter().map(|&(i, t)| rebend(0.0, i, t)).collect();
    assert!(spread(&epp) <= 0.03, "perfectly plastic: {epp:?}");
    // Hardening raises the stresses at the same loaded angle, so the webbing springs back
    // more: a lower released angle (measured 0.053 deg), by more than the paths' spread.
    assert!(
        hard.iter().all(|&h| epp.iter().all(|&e| h < e - 0.03)),
        "{hard:?} vs {epp:?}"
    );
}
