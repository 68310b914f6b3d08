//! The increments' start: each loading increment starts from the polynomial through the last
//! converged states, the cubic through four where no fiber flowed since the oldest (on an
//! elastic webbing, a yield stress no bend reaches: everywhere after the first three), the
//! quadratic through three elsewhere. The path is smooth, so the start's error is below what
//! one Newton iteration removes: nearly every increment after the first few, which have fewer
//! points to extrapolate from, converges in one iteration. The secant start needed two per
//! increment in pivot mode (its second-order error loads the stiff axial dofs beside the
//! moving end). The start's error grows with a power of the step: the test holds the
//! plane-strain default, 0.3125 deg, at which these counts were measured.
mod common;
use common::*;
use fe_plant::{Material, PlantConfig};

fn elastic(cfg: PlantConfig) -> PlantConfig {
    let mut c = PlantConfig {
        material: Material {
            yield_stress: 50e9,
            ..cfg.material
        },
        ..cfg
    };
    c.solver.max_increment = Some(fe_plant::config::DEFAULT_INCREMENT_PLANE_STRAIN);
    c
}

#[test]
fn an_elastic_bend_needs_about_one_newton_iteration_per_increment() {
    for (name, cfg) in [
        ("pivot", elastic(PlantConfig::default())),
        ("free", elastic(PlantConfig::default().free())),
    ] {
        for u_deg in [5.0, 20.0, 40.0] {
            let out = plant(cfg)
                .bend(f64::to_radians(u_deg))
                .expect("elastic bend");
            assert_eq!(out.cutbacks, 0, "{name} {u_deg} deg");
            // Loading and release increments, each at least one iteration; the first few
            // of each phase, and a few where the large rotation bends the path most, take
            // two. Measured: 1.1-1.4 per increment in pivot mode (the secant start: 2.0-2.1),
            // 1.1-1.2 in free mode (its prescribed path is linear).
            assert!(
                4 * out.iterations <= 6 * out.increments,
                "{name} {u_deg} deg: {} iterations for {} increments",
                out.iterations,
                out.increments
            );
            assert!(
                out.springback().abs() >= 0.999 * u_deg.to_radians(),
                "{name} {u_deg} deg: an elastic webbing springs back fully, got {}",
                out.springback().to_degrees()
            );
        }
    }
}
