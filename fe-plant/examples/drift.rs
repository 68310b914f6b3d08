//! How far a pivot-mode re-bend smaller than the springback moves the webbing against the
//! bend (fibers left at yield by the residual stresses re-yield under the chord's compression):
//! the measurement behind `fe_plant::plant::ANGLE_TOL_REL_PIVOT`.
//!
//! `cargo run --release -p fe-plant --example drift`
use fe_plant::{BendingPlant, PlantConfig};

fn main() {
    println!("pre_deg,u_deg,drift_deg,drift_over_u");
    for pre in [10.0f64, 20.0, 30.0, 35.0] {
        for u in [0.05f64, 0.1, 0.3, 0.6, 1.0, 1.5, 2.0] {
            let mut p = BendingPlant::new(PlantConfig::default()).expect("default config");
            p.bend(pre.to_radians()).expect("pre-bend");
            let x0 = p.angle();
            match p.bend(u.to_radians()) {
                Ok(o) => println!(
                    "{pre},{u},{:.3e},{:.2e}",
                    (o.x_after - x0).to_degrees(),
                    (o.x_after - x0) / o.u
                ),
                Err(e) => println!("{pre},{u},error: {e},"),
            }
        }
    }
}
