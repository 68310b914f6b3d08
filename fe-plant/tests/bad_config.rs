//! Case 8: every invalid config field gets its own error naming it; nothing panics.
use fe_plant::{BendingPlant, FeError, GripperMode, PlantConfig, WidthProfile};

/// A change that makes one field of a valid config invalid.
type Mutation = Box<dyn Fn(&mut PlantConfig)>;

fn field_of(cfg: PlantConfig) -> &'static str {
    match BendingPlant::new(cfg) {
        Err(FeError::InvalidConfig { field, .. }) => field,
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
}

#[test]
fn invalid_fields_are_named() {
    let base = PlantConfig::default();
    let cases: Vec<(&str, Mutation)> = vec![
        (
            "youngs_modulus",
            Box::new(|c| c.material.youngs_modulus = -1.0),
        ),
        (
            "youngs_modulus",
            Box::new(|c| c.material.youngs_modulus = f64::NAN),
        ),
        ("yield_stress", Box::new(|c| c.material.yield_stress = 0.0)),
        ("poisson", Box::new(|c| c.material.poisson = 0.5)),
        ("poisson", Box::new(|c| c.material.poisson = f64::INFINITY)),
        ("length", Box::new(|c| c.length = -6e-3)),
        ("thickness", Box::new(|c| c.thickness = -1e-3)),
        ("thickness", Box::new(|c| c.thickness = f64::NAN)),
        (
            "width",
            Box::new(|c| c.width = WidthProfile::Uniform { width: 0.0 }),
        ),
        (
            "width.end",
            Box::new(|c| {
                c.width = WidthProfile::Linear {
                    start: 1e-3,
                    end: -1.0,
                }
            }),
        ),
        ("elements", Box::new(|c| c.elements = 0)),
        ("fibers", Box::new(|c| c.fibers = 1)),
        (
            "pivot_distance",
            Box::new(|c| c.gripper = GripperMode::Pivot { distance: 0.0 }),
        ),
        (
            "pivot_distance",
            Box::new(|c| c.gripper = GripperMode::Pivot { distance: 7e-3 }),
        ),
        (
            "solver.max_increment",
            Box::new(|c| c.solver.max_increment = Some(0.0)),
        ),
        (
            "solver.tolerance",
            Box::new(|c| c.solver.tolerance = f64::NAN),
        ),
        (
            "solver.release_increments",
            Box::new(|c| c.solver.release_increments = 0),
        ),
        (
            "solver.max_iterations",
            Box::new(|c| c.solver.max_iterations = 0),
        ),
        (
            "solver.max_cutbacks",
            Box::new(|c| c.solver.max_cutbacks = 99),
        ),
    ];
    for (field, mutate) in cases {
        let mut cfg = base;
        mutate(&mut cfg);
        assert_eq!(field_of(cfg), field);
        let msg = BendingPlant::new(cfg).unwrap_err().to_string();
        assert!(msg.contains(field), "{msg}");
    }
    assert!(BendingPlant::new(base).is_ok());
}

#[test]
fn non_finite_input_is_rejected_and_state_kept() {
    let mut p = BendingPlant::new(PlantConfig::default()).unwrap();
    p.bend(10f64.to_radians()).unwrap();
    let x = p.angle();
    assert!(matches!(p.bend(f64::NAN), Err(FeError::InvalidInput(_))));
    assert!(matches!(
        p.bend(f64::INFINITY),
        Err(FeError::InvalidInput(_))
    ));
    assert_eq!(p.angle(), x);
    assert_eq!(p.bends(), 1);
}

#[test]
fn unresolvable_bend_is_refused_before_work() {
    // Two fibers in free mode: at a uniform curvature both yield once the loaded angle passes
    // (n - 1) 2 eps_y L / t = 2c (2.75 deg), and the perfectly plastic tangent is singular. The
    // plant says so before any work, with the fiber count that would do.
    let mut cfg = PlantConfig::default().free();
    cfg.fibers = 2;
    let c = cfg.gardiner_c();
    let mut p = BendingPlant::new(cfg).unwrap();
    let before = p.end_pose();
    match p.bend(30f64.to_radians()) {
        Err(e @ FeError::BeyondResolution { needed, .. }) => {
            let limit = format!("{:.3} deg", (2.0 * c).to_degrees());
            assert!(e.to_string().contains(&limit), "{e} should state {limit}");
            // 30 deg / (2c per fiber) = 10.9 -> 12 fibers.
            assert_eq!(needed, 12);
        }
        other => panic!("expected BeyondResolution, got {other:?}"),
    }
    assert_eq!(p.end_pose(), before);
    // With the fibers it asked for, the same bend works.
    let mut cfg = PlantConfig::default().free();
    cfg.fibers = 12;
    assert!(BendingPlant::new(cfg)
        .unwrap()
        .bend(30f64.to_radians())
        .is_ok());
}

#[test]
fn impossible_bend_reports_context_and_keeps_state() {
    // One Newton iteration and no cutbacks cannot reach a plastic increment: the error must
    // carry the phase and increment, and the state must survive.
    let mut cfg = PlantConfig::default();
    cfg.solver.max_iterations = 1;
    cfg.solver.max_cutbacks = 0;
    let mut p = BendingPlant::new(cfg).unwrap();
    let before = p.end_pose();
    match p.bend(30f64.to_radians()) {
        Err(FeError::NoConvergence {
            phase, increment, ..
        }) => {
            assert_eq!(phase, fe_plant::Phase::Loading);
            assert!(increment >= 1);
        }
        other => panic!("expected NoConvergence, got {other:?}"),
    }
    assert_eq!(p.end_pose(), before);
    assert_eq!(p.bends(), 0);
}
