//! Textbook case: linear hardening under pure moment (`free` gripper, uniaxial section).
//!
//! ```text
//! sigma(eps) = E eps                       |eps| <= eps_y = S / E
//!            = S + E_t (eps - eps_y)       beyond,  E_t = E H / (E + H)
//! M(kappa) = 2 b [ E kappa y_e^3 / 3 + (S - E_t eps_y) (t^2/4 - y_e^2) / 2
//!                  + E_t kappa (t^3/8 - y_e^3) / 3 ],   y_e = eps_y / kappa
//! ```
//!
//! Every hardening kind gives the same monotone response; the release is elastic, so the
//! released angle is `a - M L / (E I_n)` (the elastic arc, exact at large rotation).
mod common;
use common::*;
use fe_plant::section::Section;
use fe_plant::{Hardening, PlantConfig, WidthProfile};

fn bilinear_moment(kappa: f64, b: f64, t: f64, e: f64, s: f64, h: f64) -> f64 {
    let et = e * h / (e + h);
    let ey = s / e;
    let ye = (ey / kappa).min(t / 2.0);
    2.0 * b
        * (e * kappa * ye.powi(3) / 3.0
            + (s - et * ey) * (t * t / 4.0 - ye * ye) / 2.0
            + et * kappa * (t.powi(3) / 8.0 - ye.powi(3)) / 3.0)
}

#[test]
fn linear_hardening_moment_and_springback_match_closed_form() {
    let h = 2e9;
    for kind in [Hardening::Isotropic, Hardening::Kinematic, Hardening::Mixed] {
        let mut cfg = PlantConfig::default().free();
        cfg.material.hardening_modulus = h;
        cfg.material.hardening = kind;
        cfg.fibers = 48;
        let WidthProfile::Uniform { width } = cfg.width else {
            unreachable!()
        };
        let m = cfg.material;
        let ei = Section {
            material: m,
            kind: cfg.section,
            width,
            thickness: cfg.thickness,
            fibers: cfg.fibers,
        }
        .elastic_bending_stiffness();
        for u_deg in [10.0, 20.0, 30.0] {
            let a = f64::to_radians(u_deg);
            let out = plant(cfg).bend(a).unwrap();
            let kappa = a / cfg.length;
            let exact = bilinear_moment(
                kappa,
                width,
                cfg.thickness,
                m.youngs_modulus,
                m.yield_stress,
                h,
            );
            // Midpoint layers: the moment's error falls as 1/n^2 (0.1 % at 48 fibers).
            assert_close(
                &format!("{kind:?} moment at {u_deg} deg"),
                out.reaction.moment,
                exact,
                2e-3 * exact,
            );
            assert_close(
                &format!("{kind:?} released angle at {u_deg} deg"),
                out.x_after,
                a - out.reaction.moment * cfg.length / ei,
                1e-7,
            );
        }
    }
}

#[test]
fn hardening_bends_past_the_perfectly_plastic_resolution_limit() {
    // Without hardening 4 fibers resolve only (4 - 1) 2c = 8.3 deg in free mode; with it the
    // section keeps a tangent and the bend is allowed, and more springback than the EPP one
    // on a finer section (the moment keeps growing).
    let mut cfg = PlantConfig::default().free();
    cfg.fibers = 4;
    assert!(matches!(
        plant(cfg).bend(20f64.to_radians()),
        Err(fe_plant::FeError::BeyondResolution { .. })
    ));
    cfg.material.hardening_modulus = 2e9;
    let hard = plant(cfg).bend(20f64.to_radians()).unwrap();
    let epp = plant(PlantConfig::default().free())
        .bend(20f64.to_radians())
        .unwrap();
    assert!(hard.springback() > epp.springback());
}

#[test]
fn pivot_bends_with_hardening_converge_and_stay_in_range() {
    for kind in [Hardening::Isotropic, Hardening::Kinematic, Hardening::Mixed] {
        let mut cfg = PlantConfig::default();
        cfg.material.hardening_modulus = 1e9;
        cfg.material.hardening = kind;
        let mut p = plant(cfg);
        for u in [20.0, -8.0, 12.0] {
            let x0 = p.angle();
            let out = p.bend(f64::to_radians(u)).unwrap();
            let (lo, hi) = if u > 0.0 {
                (x0, out.loaded_angle)
            } else {
                (out.loaded_angle, x0)
            };
            assert!(
                out.x_after > lo - 1e-3 && out.x_after < hi + 1e-3,
                "{kind:?} {u}"
            );
        }
    }
}

#[test]
fn plane_strain_hardening_is_refused_with_the_field() {
    let mut cfg = PlantConfig {
        section: fe_plant::SectionKind::PlaneStrain,
        ..PlantConfig::default()
    };
    cfg.material.hardening_modulus = 1e9;
    match fe_plant::BendingPlant::new(cfg) {
        Err(fe_plant::FeError::InvalidConfig { field, .. }) => {
            assert_eq!(field, "hardening_modulus")
        }
        other => panic!("expected an error, got {other:?}"),
    }
}
