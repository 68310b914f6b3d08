//! One 20-degree bend + release of the default webbing (pivot gripper), from a virgin plant,
//! the same in `free` mode, on the evaluation's `fine-mesh` plant (4x the elements and the
//! fibers), bent in plane (pivot), and a 20-degree twist (`fe_plant::torsion`).
//! `cargo bench -p fe-plant`
use criterion::{criterion_group, criterion_main, Criterion};
use fe_plant::{BendingPlant, PlantConfig};
use std::hint::black_box;

fn bend(c: &mut Criterion) {
    for (name, cfg) in [
        ("bend_20deg_pivot_default", PlantConfig::default()),
        ("bend_20deg_free_default", PlantConfig::default().free()),
        ("bend_20deg_pivot_fine_mesh", {
            let mut c = PlantConfig::default();
            c.elements *= 4;
            c.fibers *= 4;
            c
        }),
        (
            "bend_20deg_pivot_in_plane",
            PlantConfig {
                mode: fe_plant::BendMode::InPlane,
                ..PlantConfig::default()
            },
        ),
    ] {
        let virgin = BendingPlant::new(cfg).unwrap();
        c.bench_function(name, |b| {
            b.iter(|| {
                let mut p = virgin.clone();
                black_box(p.bend(black_box(20f64.to_radians())).unwrap().x_after)
            })
        });
    }
}

/// A 20-degree twist + release of the default webbing on the default section grid (20 x 8).
fn twist(c: &mut Criterion) {
    let cfg = PlantConfig::default().free();
    let (ny, nz) = fe_plant::torsion::TwistPlant::default_grid(&cfg);
    let virgin = fe_plant::torsion::TwistPlant::new(&cfg, ny, nz).unwrap();
    c.bench_function("twist_20deg_default", |b| {
        b.iter(|| {
            let mut p = virgin.clone();
            black_box(p.twist(black_box(20f64.to_radians())).unwrap().x_after)
        })
    });
}

criterion_group!(benches, bend, twist);
criterion_main!(benches);
