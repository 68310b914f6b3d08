//! Mesh convergence of the springback for both element formulations, pivot and free mode,
//! u = 5..45 deg: each row gives the springback on meshes of 2, 4, 8, 16, 32, 64 elements
//! (fibers fixed at the default) and the default mesh's distance to the 4x refined answer.
//!
//! `cargo run --release -p fe-plant --example mesh_study`
use fe_plant::{BendingPlant, ElementKind, PlantConfig};

fn springback(cfg: PlantConfig, u_deg: f64) -> Result<f64, String> {
    let mut p = BendingPlant::new(cfg).map_err(|e| e.to_string())?;
    p.bend(u_deg.to_radians())
        .map(|o| o.springback().to_degrees())
        .map_err(|e| e.to_string())
}

fn main() {
    let meshes = [2usize, 4, 8, 16, 32, 64];
    println!(
        "element,gripper,u_deg,{},default_vs_4x_pct",
        meshes.map(|m| format!("sb_{m}el_deg")).join(",")
    );
    for kind in [ElementKind::Force, ElementKind::Displacement] {
        for free in [false, true] {
            for u in [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0] {
                let mut base = if free {
                    PlantConfig::default().free()
                } else {
                    PlantConfig::default()
                };
                base.element = kind;
                let sb: Vec<Result<f64, String>> = meshes
                    .iter()
                    .map(|&m| {
                        let mut c = base;
                        c.elements = m;
                        springback(c, u)
                    })
                    .collect();
                let at = |m: usize| sb[meshes.iter().position(|&x| x == m).unwrap()].clone();
                let rel = match (at(base.elements), at(4 * base.elements)) {
                    (Ok(a), Ok(b)) => format!("{:+.3}", 100.0 * (a - b) / b),
                    _ => "-".into(),
                };
                let cells: Vec<String> = sb
                    .iter()
                    .map(|r| match r {
                        Ok(v) => format!("{v:.5}"),
                        Err(_) => "fail".into(),
                    })
                    .collect();
                println!(
                    "{kind:?},{},{u},{},{rel}",
                    if free { "free" } else { "pivot" },
                    cells.join(",")
                );
            }
        }
    }
}
