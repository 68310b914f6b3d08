//! The plant away from its defaults: every case that once returned an impossible angle with
//! no error now returns a possible one that agrees with a refined run, or a clear error where
//! the discretisation cannot answer.
//!
//! ```text
//!   released angle x[k+1] in [x[k], x[k] + u]       (the plant checks it on every bend)
//!   refined run (2x elements, 2x fibers, 4x release increments) within a stated tolerance
//! ```
//!
//! The refined-run tolerance is 1.5 % of the springback in pivot mode (the displacement-based
//! element's hinge error at the default mesh, see the README's convergence table) plus 0.01 deg.
mod common;
use common::*;
use fe_plant::analytic::gardiner;
use fe_plant::{BendOutcome, FeError, GripperMode, PlantConfig, SectionKind};

fn bend(cfg: PlantConfig, u_deg: f64) -> BendOutcome {
    plant(cfg)
        .bend(u_deg.to_radians())
        .unwrap_or_else(|e| panic!("bend of {u_deg} deg failed: {e}"))
}

fn refined(mut cfg: PlantConfig) -> PlantConfig {
    cfg.elements *= 2;
    cfg.fibers *= 2;
    cfg.solver.release_increments *= 4;
    cfg
}

/// The released angle lies in `[0, u]`, and a refined run agrees within `rel` of the
/// springback plus 0.01 deg.
fn check_against_refined(what: &str, cfg: PlantConfig, u_deg: f64, rel: f64) -> f64 {
    let out = bend(cfg, u_deg);
    let u = u_deg.to_radians();
    assert!(
        out.x_after >= -1e-7 && out.x_after <= u + 1e-7,
        "{what}: {} deg outside [0, {u_deg}]",
        out.x_after.to_degrees()
    );
    let fine = bend(refined(cfg), u_deg);
    let tol = rel * fine.springback().abs() + 0.01f64.to_radians();
    assert_close(
        &format!("{what}: released angle vs refined run"),
        out.x_after,
        fine.x_after,
        tol,
    );
    out.x_after
}

fn with_length(length: f64) -> PlantConfig {
    let mut cfg = PlantConfig::default();
    cfg.length = length;
    cfg.elements = fe_plant::config::elements_for(length, cfg.thickness);
    cfg.gripper = GripperMode::Pivot {
        distance: 0.5 * length,
    };
    cfg
}

#[test]
fn yield_297_mpa_springs_back_like_its_neighbours() {
    // Was 51.54 deg after a 20-deg bend: the dead-load release let the compressed, hinged
    // strip collapse. Springback must now vary smoothly with S (it grows roughly like c).
    let at = |s: f64| {
        let mut cfg = PlantConfig::default();
        cfg.material.yield_stress = s * 1e6;
        check_against_refined(&format!("S = {s} MPa"), cfg, 20.0, 0.015)
    };
    let xs: Vec<f64> = [276.0, 290.0, 297.0, 300.0, 303.6, 310.0]
        .iter()
        .map(|&s| at(s))
        .collect();
    for w in xs.windows(2) {
        assert!(w[1] < w[0], "more yield stress, more springback: {xs:?}");
        assert!((w[0] - w[1]).to_degrees() < 0.3, "no jump: {xs:?}");
    }
}

#[test]
fn yield_303_6_mpa_all_inputs_18_to_26_deg() {
    let mut cfg = PlantConfig::default();
    cfg.material.yield_stress = 303.6e6;
    let mut last = f64::NEG_INFINITY;
    for i in 0..33 {
        let u = 18.0 + 0.25 * i as f64;
        let x = bend(cfg, u).x_after;
        assert!(x > last, "released angle must grow with u: {u} deg -> {x}");
        assert!(x < u.to_radians());
        last = x;
    }
}

#[test]
fn thin_webbing_bends_within_the_elastic_limit_spring_back_flat() {
    // t = 0.2 mm: c = S L / (E t) = 6.9 deg, so a 5-deg bend is elastic (it gave 8.63 deg).
    let mut cfg = PlantConfig::default();
    cfg.thickness = 0.2e-3;
    cfg.elements = fe_plant::config::elements_for(cfg.length, cfg.thickness);
    assert!(5f64.to_radians() < 2.0 * cfg.gardiner_c());
    for (elements, release) in [(8, 2), (16, 2), (8, 8), (40, 1)] {
        let mut c = cfg;
        c.elements = elements;
        c.solver.release_increments = release;
        assert_close("elastic thin bend", bend(c, 5.0).x_after, 0.0, 1e-8);
    }
    // Past the elastic limit it agrees with its refinement.
    check_against_refined("t = 0.2 mm, u = 30", cfg, 30.0, 0.015);
}

#[test]
fn long_webbings_are_similar_to_thin_ones() {
    // The beam problem depends on L/t and d/L only (and E, S): L = 30 mm, t = 1 mm is the
    // default strip at t = 0.2 mm scaled by 5, so both release to the same angle.
    let long = check_against_refined("L = 30 mm", with_length(30e-3), 20.0, 0.015);
    let mut thin = PlantConfig::default();
    thin.thickness = 0.2e-3;
    thin.elements = fe_plant::config::elements_for(thin.length, thin.thickness);
    assert_close(
        "L = 30 mm vs t = 0.2 mm",
        long,
        bend(thin, 20.0).x_after,
        1e-9,
    );
    check_against_refined("L = 13 mm", with_length(13e-3), 10.0, 0.015);
}

#[test]
fn plane_strain_free_bends_stay_finite_and_near_gardiner() {
    // Was +-1e146..1e155 for 59 of 240 angles: the fibers' on-surface plastic tangent made
    // the first release iteration nearly singular. Under a pure moment the plane-strain
    // section springs back about as Gardiner says with its own c (E/(1-nu^2), 2S/sqrt(3));
    // not exactly, since a plane-strain fiber yields at S/sqrt(1-nu+nu^2) and reaches the
    // flow stress only gradually: measured within 4 % of the springback at 10-60 deg.
    let mut cfg = PlantConfig::default().free();
    cfg.section = SectionKind::PlaneStrain;
    let c = cfg.gardiner_c();
    let mut last = f64::NEG_INFINITY;
    for i in 1..=240 {
        let u_deg = 0.25 * i as f64;
        let out = bend(cfg, u_deg);
        assert!(out.x_after > last - 1e-9, "monotone in u at {u_deg} deg");
        last = out.x_after;
        let a = u_deg.to_radians();
        if u_deg >= 10.0 {
            let exact = a - gardiner(a, c);
            let rel = (out.springback() - exact).abs() / exact;
            assert!(
                rel < 0.04,
                "u = {u_deg}: springback {} vs {exact}",
                out.springback()
            );
        }
    }
}

#[test]
fn plane_strain_pivot_bends_agree_with_refinement() {
    let cfg = PlantConfig {
        section: SectionKind::PlaneStrain,
        ..PlantConfig::default()
    };
    // Was 48.6 deg after 45.25. At 45 deg the plane-strain section is fiber-limited (its
    // fibers reach the flow stress only gradually): 24 -> 48 fibers moves the angle by 0.06 deg,
    // 8 -> 16 elements by 0.013 deg; the refined run doubles both, hence 3 %.
    check_against_refined("plane strain 45.25", cfg, 45.25, 0.03);
    // Was x = u with a NaN reaction after 74 s, on the displacement-based element's 64 x 200
    // mesh: it now converges there, to within 1 % of the springback of 32 x 96.
    let mut fine = cfg;
    fine.element = fe_plant::ElementKind::Displacement;
    fine.elements = 64;
    fine.fibers = 200;
    let out = bend(fine, 30.0);
    assert!(out.reaction.moment.is_finite() && out.reaction.fx.is_finite());
    let mut mid = fine;
    mid.elements = 32;
    mid.fibers = 96;
    assert_close(
        "64 x 200 vs 32 x 96",
        out.x_after,
        bend(mid, 30.0).x_after,
        0.01 * out.springback(),
    );
}

#[test]
fn meshes_up_to_the_limit_converge_and_finer_ones_are_refused() {
    let mut cfg = PlantConfig {
        elements: fe_plant::config::MAX_ELEMENTS,
        ..PlantConfig::default()
    };
    let finest = bend(cfg, 20.0);
    cfg.elements = 48;
    assert_close(
        "96 vs 48 elements",
        finest.x_after,
        bend(cfg, 20.0).x_after,
        0.005 * finest.springback(),
    );
    cfg.elements = 128;
    match fe_plant::BendingPlant::new(cfg) {
        Err(FeError::InvalidConfig { field, reason }) => {
            assert_eq!(field, "elements");
            assert!(reason.contains("96"), "{reason}");
        }
        other => panic!("expected an elements error, got {other:?}"),
    }
}

#[test]
fn free_bends_beyond_the_fiber_resolution_are_refused_then_work_with_more_fibers() {
    let cases = [(70.0, 276e6), (2.6, 10e6)];
    for (u_deg, s) in cases {
        let mut cfg = PlantConfig::default().free();
        cfg.material.yield_stress = s;
        let needed = match plant(cfg).bend(f64::to_radians(u_deg)) {
            Err(FeError::BeyondResolution { needed, .. }) => needed,
            other => panic!("u = {u_deg}, S = {s}: expected BeyondResolution, got {other:?}"),
        };
        cfg.fibers = needed.max(2 * needed.div_ceil(2));
        let out = bend(cfg, u_deg);
        // Pure moment on a virgin strip: Gardiner is exact up to the midpoint rule's
        // I (1 - 1/n^2) and the layered yield (within 1 % at these fiber counts).
        let a = u_deg.to_radians();
        let exact = a - gardiner(a, cfg.gardiner_c());
        assert_close(
            "springback vs Gardiner",
            out.springback(),
            exact,
            0.01 * exact,
        );
    }
}

#[test]
fn the_release_path_does_not_change_the_released_angle() {
    // The spring release is proportional (its stiffness is the webbing's own end stiffness),
    // and the default webbing unloads elastically: any number of release increments lands on
    // the same zero-load equilibrium, to the solver's tolerance.
    let at = |n: usize| {
        let mut cfg = PlantConfig::default();
        cfg.solver.release_increments = n;
        bend(cfg, 20.0).x_after
    };
    let one = at(1);
    for n in [2, 4, 16] {
        assert_close(&format!("{n} release increments"), at(n), one, 1e-9);
    }
}
