//! The plastic work the plant reports, against its closed form for a pure moment.
//!
//! Under a pure end moment (`free` gripper) a virgin strip bends to a uniform curvature
//! `kappa = a / L` at loaded angle `a`; with the section's `n` layers at heights `y_i`, each of
//! area `A_i = b t / n`, the perfectly plastic fibers beyond the elastic core have
//! `|eps_p| = |kappa y_i| - eps_y` (monotone loading; the release is elastic for a rectangle),
//! so `W_p = sum_i A_i L S max(0, |kappa y_i| - eps_y)` exactly, whatever the mesh.
use fe_plant::{BendingPlant, ElementKind, GripperMode, PlantConfig};

fn closed_form(cfg: &PlantConfig, a: f64) -> f64 {
    let n = cfg.fibers;
    let (t, l) = (cfg.thickness, cfg.length);
    let b = cfg.width.at(0.5);
    let s = cfg.material.yield_stress;
    let eps_y = s / cfg.material.youngs_modulus;
    let kappa = a / l;
    (0..n)
        .map(|i| {
            let y = -0.5 * t + (i as f64 + 0.5) * t / n as f64;
            b * t / n as f64 * l * s * (kappa * y.abs() - eps_y).max(0.0)
        })
        .sum()
}

#[test]
fn plastic_work_of_a_pure_moment_bend_is_the_closed_form() {
    for kind in [ElementKind::Force, ElementKind::Displacement] {
        for elements in [4, 8, 16] {
            for u_deg in [2.0, 5.0, 10.0, 20.0, 40.0] {
                let cfg = PlantConfig {
                    gripper: GripperMode::Free,
                    element: kind,
                    elements,
                    ..PlantConfig::default()
                };
                let mut p = BendingPlant::new(cfg).unwrap();
                let u = f64::to_radians(u_deg);
                let o = p.bend(u).unwrap();
                let exact = closed_form(&cfg, u);
                assert!(
                    (o.plastic_work - exact).abs() <= 1e-6 * exact + 1e-15,
                    "{kind:?} {elements} el, {u_deg} deg: {} J vs {exact} J",
                    o.plastic_work
                );
                assert_eq!(o.plastic_work, p.plastic_work());
                if u_deg == 2.0 {
                    // Below 2c = 2.75 deg: elastic, no plastic work at all.
                    assert_eq!(exact, 0.0);
                    assert_eq!(o.plastic_work, 0.0);
                }
            }
        }
    }
}

#[test]
fn plastic_work_accumulates_and_a_pivot_bend_is_mesh_objective() {
    // A re-bend below the previous loaded angle is elastic under a pure moment: no work.
    let free = PlantConfig {
        gripper: GripperMode::Free,
        ..PlantConfig::default()
    };
    let mut p = BendingPlant::new(free).unwrap();
    let first = p.bend(20f64.to_radians()).unwrap().plastic_work;
    let x = p.angle();
    let small = 20f64.to_radians() - x - 0.1f64.to_radians();
    let again = p.bend(small).unwrap();
    assert!(
        again.plastic_work.abs() <= 1e-12 * first,
        "{}",
        again.plastic_work
    );
    assert!((p.plastic_work() - first).abs() <= 1e-12 * first);
    // In pivot mode the hinge's peak strain depends on the mesh; the work converges.
    let works: Vec<f64> = [8, 16, 32]
        .iter()
        .map(|&elements| {
            let cfg = PlantConfig {
                elements,
                ..PlantConfig::default()
            };
            let mut p = BendingPlant::new(cfg).unwrap();
            p.bend(20f64.to_radians()).unwrap().plastic_work
        })
        .collect();
    let spread = (works[0] - works[2]).abs() / works[2];
    assert!(works.iter().all(|w| *w > 0.0 && w.is_finite()), "{works:?}");
    // 0.049009, 0.048977, 0.048964 J at 8, 16, 32 elements: 0.09 % apart.
    assert!(spread < 0.01, "8 vs 32 elements: {works:?}");
}
