//! In-plane pivot bends with and without Timoshenko's shear flexibility, and the share of the
//! gripper's force in its load (`F L / M` at the loaded state, `F` the force's magnitude).
//! `cargo run --release -p fe-plant --example shear_study`
use fe_plant::{BeamTheory, BendMode, BendingPlant, PlantConfig};

fn main() {
    println!("| u [deg] | x, Euler-Bernoulli [deg] | x, Timoshenko [deg] | springback change | F L / M, loaded |");
    println!("|---|---|---|---|---|");
    for u in [5.0f64, 10.0, 20.0, 30.0] {
        let run = |theory| {
            let cfg = PlantConfig {
                mode: BendMode::InPlane,
                beam_theory: theory,
                fibers: 48,
                ..PlantConfig::default()
            };
            BendingPlant::new(cfg)
                .unwrap()
                .bend(u.to_radians())
                .unwrap()
        };
        let (eb, ti) = (run(BeamTheory::EulerBernoulli), run(BeamTheory::Timoshenko));
        let l = PlantConfig::default().length;
        let share = ti.reaction.fy.hypot(ti.reaction.fx) * l / ti.reaction.moment.abs();
        println!(
            "| {u} | {:.5} | {:.5} | {:+.4} % | {share:.3} |",
            eb.x_after.to_degrees(),
            ti.x_after.to_degrees(),
            100.0 * (ti.springback() - eb.springback()) / eb.springback()
        );
    }
}
