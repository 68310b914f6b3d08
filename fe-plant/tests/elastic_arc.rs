//! Textbook case 1: an elastic cantilever under an end moment curls into a circular arc of
//! radius `R = EI / M` (Bernoulli-Euler, exact for large rotations).
//!
//! ```text
//!  clamp |=====================>  M        tip: x = R sin(theta), y = R (1 - cos(theta)),
//!                                           theta = L / R = M L / (EI)
//! ```
//! The `free` gripper prescribes the end rotation `theta` with free translations, so the
//! reaction is a pure moment. The material is made elastic by a huge yield stress.
mod common;
use common::*;
use fe_plant::section::Section;
use fe_plant::{PlantConfig, WidthProfile};

#[test]
fn end_moment_curls_cantilever_into_arc() {
    let mut cfg = PlantConfig::default().free();
    cfg.material.yield_stress = 1e15;
    cfg.elements = 20;
    let l = cfg.length;
    let WidthProfile::Uniform { width } = cfg.width else {
        unreachable!()
    };
    let ei = Section {
        material: cfg.material,
        kind: cfg.section,
        width,
        thickness: cfg.thickness,
        fibers: cfg.fibers,
    }
    .elastic_bending_stiffness();
    for theta_deg in [15.0, 45.0, 90.0] {
        let theta = f64::to_radians(theta_deg);
        let mut p = plant(cfg);
        let out = p.bend(theta).unwrap();
        let r = l / theta;
        // Chord-vs-arc discretisation error of one element is (theta/n)^2/24 of its length.
        let tol_pos = 5e-4 * l;
        assert_close("tip x", out.loaded_end.x, r * theta.sin(), tol_pos);
        assert_close("tip y", out.loaded_end.y, r * (1.0 - theta.cos()), tol_pos);
        assert_close("tip rotation", out.loaded_end.theta, theta, 1e-12);
        // Constant curvature is exact in the element: M = EI theta / L to solver tolerance.
        let m = ei * theta / l;
        assert_close("end moment", out.reaction.moment, m, 1e-6 * m);
        assert_close("end force x", out.reaction.fx, 0.0, 1e-6 * m / l);
        assert_close("end force y", out.reaction.fy, 0.0, 1e-6 * m / l);
        // Elastic: springs back to flat.
        assert_close("released angle", out.x_after, 0.0, 1e-9);
        assert_close("released tip x", out.released_end.x, l, 1e-9 * l);
    }
}
