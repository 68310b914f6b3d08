//! Case 5: elastic bends, zero bends and mirrored bends.
mod common;
use common::*;
use fe_plant::{GripperMode, PlantConfig};

fn configs() -> [PlantConfig; 2] {
    [PlantConfig::default(), PlantConfig::default().free()]
}

#[test]
fn bend_below_elastic_limit_springs_back() {
    for cfg in configs() {
        let two_c = 2.0 * cfg.gardiner_c();
        // Virgin bend below 2c (first yield): back to flat.
        let mut p = plant(cfg);
        let out = p.bend(0.9 * two_c).unwrap();
        assert_close("virgin elastic bend", out.x_after, 0.0, 1e-9);
        // After a plastic bend, a bend smaller than its springback: back to the previous angle.
        let mut p = plant(cfg);
        let first = p.bend(f64::to_radians(15.0)).unwrap();
        let states = p.fiber_states().to_vec();
        let out = p.bend(0.5 * first.springback()).unwrap();
        match cfg.gripper {
            // Pure moment: the re-bend retraces the unloading path, exactly elastic.
            GripperMode::Free => {
                assert_close("elastic re-bend", out.x_after, first.x_after, 1e-9);
                assert_eq!(p.fiber_states(), &states[..]);
            }
            // Pivot: the re-bend's (N, M) path differs from the unloading path (hardly any chord
            // compression at a 2 deg bend), so fibers that unloaded from the yield surface under
            // combined compression and bending can re-yield slightly. The angle then moves by a
            // tiny fraction of the re-bend, and only because the plastic state changed (an
            // elastic corotational beam is conservative and returns exactly).
            GripperMode::Pivot { .. } => {
                let moved = out.x_after - first.x_after;
                assert!(moved.abs() < 1e-3 * out.u, "moved {moved} for u {}", out.u);
                if moved.abs() > 1e-9 {
                    assert_ne!(p.fiber_states(), &states[..]);
                }
            }
        }
    }
}

#[test]
fn zero_bend_changes_nothing() {
    for cfg in configs() {
        let mut p = plant(cfg);
        p.bend(f64::to_radians(12.0)).unwrap();
        let before = p.clone();
        let out = p.bend(0.0).unwrap();
        assert_eq!(out.x_after, before.angle());
        assert_eq!(p.end_pose(), before.end_pose());
        assert_eq!(p.fiber_states(), before.fiber_states());
    }
}

#[test]
fn negative_bend_mirrors_positive() {
    for cfg in configs() {
        let mut pos = plant(cfg);
        let mut neg = plant(cfg);
        for u in [8.0, 3.0, 12.0, -5.0] {
            let a = pos.bend(f64::to_radians(u)).unwrap();
            let b = neg.bend(f64::to_radians(-u)).unwrap();
            assert_close("mirrored angle", b.x_after, -a.x_after, 1e-9);
            assert_close("mirrored y", b.released_end.y, -a.released_end.y, 1e-12);
            assert_close("mirrored x", b.released_end.x, a.released_end.x, 1e-12);
        }
    }
}

#[test]
fn clone_is_a_what_if_copy() {
    let mut p = plant(PlantConfig::default());
    p.bend(f64::to_radians(10.0)).unwrap();
    let mut copy = p.clone();
    let trial = copy.bend(f64::to_radians(6.0)).unwrap();
    let real = p.bend(f64::to_radians(6.0)).unwrap();
    assert_eq!(trial.x_after, real.x_after);
    assert!(matches!(p.config().gripper, GripperMode::Pivot { .. }));
}
