//! Mesh, fiber and increment convergence study of the plant (the study behind the defaults).
//!
//! `cargo run --release -p fe-plant --example convergence`
use fe_plant::analytic::gardiner;
use fe_plant::{BendingPlant, GripperMode, PlantConfig};

fn springback(cfg: PlantConfig, u_deg: f64) -> f64 {
    let mut p = BendingPlant::new(cfg).expect("valid config");
    p.bend(u_deg.to_radians())
        .expect("bend converges")
        .springback()
}

fn main() {
    let base = PlantConfig::default();
    let c = base.gardiner_c();
    println!("Gardiner c = {c:.6} rad = {:.4} deg", c.to_degrees());
    println!("\n# free mode: springback error vs Gardiner, by fibers (elements = 4)");
    println!("fibers,u_deg,springback_deg,gardiner_deg,rel_err");
    for fibers in [12, 24, 48, 96] {
        for u in [5.0, 10.0, 20.0, 30.0] {
            let mut cfg = base.free();
            cfg.fibers = fibers;
            cfg.elements = 4;
            let sb = springback(cfg, u);
            let g = u.to_radians() - gardiner(u.to_radians(), c);
            println!(
                "{fibers},{u},{:.6},{:.6},{:.3e}",
                sb.to_degrees(),
                g.to_degrees(),
                (sb - g) / g
            );
        }
    }
    println!("\n# pivot mode (d = L/2): springback by elements and fibers, u = 20 deg");
    println!("elements,fibers,springback_deg,iterations,increments");
    for elements in [4, 8, 12, 16, 24, 48] {
        for fibers in [12, 24, 48] {
            let mut cfg = base;
            cfg.elements = elements;
            cfg.fibers = fibers;
            let mut p = BendingPlant::new(cfg).unwrap();
            let o = p.bend(20f64.to_radians()).unwrap();
            println!(
                "{elements},{fibers},{:.6},{},{}",
                o.springback().to_degrees(),
                o.iterations,
                o.increments
            );
        }
    }
    println!("\n# pivot mode: springback by load increment size, u = 20 deg");
    for inc in [5.0, 2.5, 1.0, 0.5, 0.25] {
        let mut cfg = base;
        cfg.solver.max_increment = Some(f64::to_radians(inc));
        println!("{inc},{:.6}", springback(cfg, 20.0).to_degrees());
    }
    println!("\n# pivot vs free: springback (deg) for several u and d");
    println!("u_deg,free,d=L/4,d=L/2,d=L");
    for u in [3.0, 5.0, 10.0, 20.0, 30.0] {
        let f = springback(base.free(), u);
        let mut row = format!("{u},{:.4}", f.to_degrees());
        for d in [0.25, 0.5, 1.0] {
            let mut cfg = base;
            cfg.gripper = GripperMode::Pivot {
                distance: d * base.length,
            };
            row += &format!(",{:.4}", springback(cfg, u).to_degrees());
        }
        println!("{row}");
    }
}
