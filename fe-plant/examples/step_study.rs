//! Released angle and time of one bend sequence against the loading increment:
//! `cargo run --release -p fe-plant --example step_study`
use fe_plant::{BendingPlant, PlantConfig};
use std::time::Instant;

fn main() {
    for seq in [
        vec![5.0],
        vec![20.0],
        vec![30.0],
        vec![14.0, 8.8],
        vec![25.0, -8.0],
    ] {
        for inc in [0.3125, 0.625, 1.25, 2.5, 5.0] {
            let mut c = PlantConfig::default();
            c.solver.max_increment = f64::to_radians(inc);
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
                "{seq:?} inc {inc:6.4}: {} in {:.2} ms",
                xs.join(", "),
                t.elapsed().as_secs_f64() * 1e3
            );
        }
    }
}
