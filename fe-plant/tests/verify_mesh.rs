//! Mesh verification (`solver.verify_mesh`): a plant that says when its answer depends on the
//! mesh. Every bend is repeated on a 2x refined twin; a disagreement beyond the stated fraction
//! of the springback is `FeError::MeshSensitive` and the plant keeps its state.
mod common;
use common::*;
use fe_plant::{FeError, GripperMode, Material, PlantConfig, SectionKind, WidthProfile};

#[test]
fn default_webbing_passes_verification_with_the_same_answer() {
    let mut cfg = PlantConfig::default();
    cfg.solver.verify_mesh = 0.01;
    let mut checked = plant(cfg);
    let mut plain = plant(PlantConfig::default());
    for u in [20.0, 5.0, 8.0] {
        let a = checked.bend(f64::to_radians(u)).unwrap();
        let b = plain.bend(f64::to_radians(u)).unwrap();
        assert_eq!(
            a.x_after, b.x_after,
            "verification must not change the answer"
        );
    }
}

#[test]
fn a_mesh_sensitive_bend_is_an_error_and_the_state_is_kept() {
    // A sweep case: short pivot distance (d/L = 0.22), plane strain. Its second bend (to a
    // loaded 30.5 deg) releases to 26.39 deg on the default 12 elements x 24 fibers and to
    // 26.12 deg on 24 x 48 (tests/sweep.rs found it; on 11 x 24 and 22 x 48, before the
    // default meshes were made even, 26.60 and 26.04).
    let length = 8.17e-3;
    let mut cfg = PlantConfig {
        material: Material {
            youngs_modulus: 52.02e9,
            poisson: 0.3043,
            yield_stress: 118.86e6,
            ..Material::AL6061
        },
        section: SectionKind::PlaneStrain,
        length,
        width: WidthProfile::Uniform { width: 4.176e-3 },
        elements: fe_plant::config::elements_for(length, 1e-3),
        gripper: GripperMode::Pivot {
            distance: 1.7756e-3,
        },
        ..PlantConfig::default()
    };
    // The oracle: the same two bends on a plant refined 2x in elements and fibers, run
    // independently of the verification.
    let mut fine_cfg = cfg;
    fine_cfg.elements = (2 * fine_cfg.elements).min(fe_plant::config::MAX_ELEMENTS);
    fine_cfg.fibers *= 2;
    let mut fine = plant(fine_cfg);
    fine.bend(f64::to_radians(7.759)).unwrap();
    let refined = fine
        .bend(f64::to_radians(22.755))
        .unwrap()
        .x_after
        .to_degrees();
    cfg.solver.verify_mesh = 0.02;
    let mut p = plant(cfg);
    p.bend(f64::to_radians(7.759)).unwrap();
    let x1 = p.angle();
    match p.bend(f64::to_radians(22.755)) {
        Err(e @ FeError::MeshSensitive { .. }) => {
            let text = e.to_string();
            let want = format!("a 2x refined run gives {refined:.4} deg");
            assert!(text.contains(&want), "{text} (want {want})");
            assert!(text.contains("refine the mesh"), "{text}");
        }
        other => panic!("expected MeshSensitive, got {other:?}"),
    }
    assert_eq!(p.angle(), x1, "state kept");
    assert_eq!(p.bends(), 1);
}

#[test]
fn negative_verification_tolerance_is_refused() {
    let mut cfg = PlantConfig::default();
    cfg.solver.verify_mesh = -1.0;
    assert!(matches!(
        fe_plant::BendingPlant::new(cfg),
        Err(FeError::InvalidConfig {
            field: "solver.verify_mesh",
            ..
        })
    ));
}
