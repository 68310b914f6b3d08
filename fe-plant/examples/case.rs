//! Runs one webbing through a bend sequence on several meshes (a sweep case, by hand):
//! `cargo run --release -p fe-plant --example case -- E_GPa nu S_MPa L_mm b_mm t_mm d_mm|free uniaxial|plane-strain u1_deg,u2_deg,...`
use fe_plant::{BendingPlant, ElementKind, GripperMode, Material, PlantConfig, WidthProfile};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let f = |i: usize| a[i].parse::<f64>().expect("a number");
    let cfg = PlantConfig {
        material: Material {
            youngs_modulus: f(1) * 1e9,
            poisson: f(2),
            yield_stress: f(3) * 1e6,
            ..Material::AL6061
        },
        length: f(4) * 1e-3,
        width: WidthProfile::Uniform { width: f(5) * 1e-3 },
        thickness: f(6) * 1e-3,
        gripper: if a[7] == "free" {
            GripperMode::Free
        } else {
            GripperMode::Pivot {
                distance: f(7) * 1e-3,
            }
        },
        section: a[8].parse().expect("section"),
        ..PlantConfig::default()
    };
    let us: Vec<f64> = a[9]
        .split(',')
        .map(|s| s.parse::<f64>().expect("angle"))
        .collect();
    for kind in [ElementKind::Force, ElementKind::Displacement] {
        for (el, fi) in [(8, 24), (16, 24), (16, 48), (32, 48), (64, 48), (96, 96)] {
            let mut c = cfg;
            c.element = kind;
            c.elements = el;
            c.fibers = fi;
            let mut p = BendingPlant::new(c).expect("valid");
            let xs: Vec<String> = us
                .iter()
                .map(|u| match p.bend(u.to_radians()) {
                    Ok(o) => format!("{:.4}", o.x_after.to_degrees()),
                    Err(e) => format!("ERR({e})"),
                })
                .collect();
            println!("{kind:?} {el}x{fi}: {}", xs.join(" "));
        }
    }
}
