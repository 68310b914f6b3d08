//! Shared helpers of the verification tests.
#![allow(dead_code)]

use fe_plant::{BendingPlant, PlantConfig};

/// Asserts `|a - b| <= tol` and that neither is NaN, with a message naming the quantity.
pub fn assert_close(what: &str, a: f64, b: f64, tol: f64) {
    assert!(
        a.is_finite() && b.is_finite() && (a - b).abs() <= tol,
        "{what}: {a} vs {b} (|diff| = {:e} > tol {tol:e})",
        (a - b).abs()
    );
}

/// A plant of `cfg`, which must be valid.
pub fn plant(cfg: PlantConfig) -> BendingPlant {
    BendingPlant::new(cfg).expect("valid config")
}

/// Springback of one virgin bend `u_deg`.
pub fn virgin_springback(cfg: PlantConfig, u_deg: f64) -> f64 {
    plant(cfg)
        .bend(u_deg.to_radians())
        .expect("bend converges")
        .springback()
}
