//! The loading increment's study behind the sections' default steps
//! (`fe_plant::config::DEFAULT_INCREMENT_UNIAXIAL`, `DEFAULT_INCREMENT_PLANE_STRAIN`):
//! `cargo run --release -p fe-plant --example step_study`
//!
//! 1. Released angle and time of bend sequences of the default webbing against the step.
//! 2. The springback of a virgin 20-deg bend along the yield stress (the sweep of
//!    `tests/continuity.rs` around where it is most sensitive), for both sections, against the
//!    step: a smooth column converges in the step; an entry out of line with both its
//!    neighbours in S and in the step is another equilibrium path.
use fe_plant::{BendingPlant, PlantConfig, SectionKind};
use std::time::Instant;

const STEPS_DEG: [f64; 5] = [0.078125, 0.15625, 0.3125, 0.625, 1.25];

fn main() {
    println!("# default webbing (uniaxial, pivot): released angles [deg] and time by step");
    for seq in [
        vec![5.0],
        vec![20.0],
        vec![30.0],
        vec![14.0, 8.8],
        vec![25.0, -8.0],
    ] {
        for inc in STEPS_DEG {
            let mut c = PlantConfig::default();
            c.solver.max_increment = Some(f64::to_radians(inc));
            let mut p = BendingPlant::new(c).expect("valid");
            let t = Instant::now();
            let mut xs = Vec::new();
            for &u in &seq {
                match p.bend(f64::to_radians(u)) {
                    Ok(o) => xs.push(format!("{:.7}", o.x_after.to_degrees())),
                    Err(e) => xs.push(format!("ERR {e}")),
                }
            }
            println!(
                "{seq:?} inc {inc:8.6}: {} in {:.2} ms",
                xs.join(", "),
                t.elapsed().as_secs_f64() * 1e3
            );
        }
    }
    for section in [SectionKind::Uniaxial, SectionKind::PlaneStrain] {
        println!("\n# {section:?}, pivot, 20 deg: springback [deg] by yield stress (rows) and step [deg] (columns)");
        println!("S_MPa,{}", STEPS_DEG.map(|s| s.to_string()).join(","));
        for s in [330.0, 335.0, 340.0, 345.0, 350.0, 355.0, 360.0] {
            let mut row = format!("{s}");
            for inc in STEPS_DEG {
                let mut c = PlantConfig {
                    section,
                    ..PlantConfig::default()
                };
                c.material.yield_stress = s * 1e6;
                c.solver.max_increment = Some(f64::to_radians(inc));
                let sb = BendingPlant::new(c)
                    .expect("valid")
                    .bend(20f64.to_radians())
                    .map(|o| format!("{:.5}", o.springback().to_degrees()))
                    .unwrap_or_else(|e| format!("ERR {e}"));
                row += &format!(",{sb}");
            }
            println!("{row}");
        }
    }
}
