//! Case 7: the `pivot` gripper. There is no closed form: the end moves on a circle about a
//! pivot a distance `d` behind it, which shortens the chord by ~ `L u^2 / 12` more than a
//! circular arc would (for `d = L/2`), so the webbing is compressed (plastically at large `u`)
//! and carries a shear force, and the moment is not uniform. The test checks convergence
//! under mesh and fiber refinement for the default `d = L/2` and tabulates the springback
//! against the `free` gripper for several `u` and `d` (run with `--nocapture` to see it).
mod common;
use common::*;
use fe_plant::{GripperMode, PlantConfig};

fn pivot(d_over_l: f64, elements: usize, fibers: usize) -> PlantConfig {
    let mut cfg = PlantConfig::default();
    cfg.gripper = GripperMode::Pivot {
        distance: d_over_l * cfg.length,
    };
    cfg.elements = elements;
    cfg.fibers = fibers;
    cfg
}

#[test]
fn pivot_springback_converges_and_is_tabulated() {
    let base = PlantConfig::default();
    println!("u_deg  d/L   free_deg  pivot(8x24)  pivot(16x48)  pivot(32x96)  pivot/free");
    for u in [3.0, 5.0, 10.0, 20.0, 30.0] {
        let free = virgin_springback(base.free(), u);
        for d in [0.25, 0.5, 1.0] {
            let coarse = virgin_springback(pivot(d, base.elements, base.fibers), u);
            let mid = virgin_springback(pivot(d, 2 * base.elements, 2 * base.fibers), u);
            let fine = virgin_springback(pivot(d, 4 * base.elements, 4 * base.fibers), u);
            println!(
                "{u:5.1} {d:5.2} {:9.4} {:11.4} {:13.4} {:13.4} {:10.3}",
                free.to_degrees(),
                coarse.to_degrees(),
                mid.to_degrees(),
                fine.to_degrees(),
                fine / free
            );
            // With d = L/2 (the default) the mesh converges: the default mesh is within 1.5 % of
            // the 4x mesh and the 2x mesh within 0.5 %. Other d make a shear-dominated S-shape
            // with plastic hinges at one or both ends; the displacement-based element spreads a
            // hinge over one element, so those converge slowly (first order at best, 10-30 %
            // apart between 2x and 4x for d = L): tabulated, not asserted converged. At u = 30 deg
            // the chord compression (~2 %) localises plastically too: the default mesh is ~5 %
            // off there (tabulated; a known limit of the default mesh).
            if d == 0.5 && u <= 20.0 {
                assert_close(
                    "pivot springback, default vs 4x",
                    coarse,
                    fine,
                    0.015 * fine,
                );
                assert_close("pivot springback, 2x vs 4x", mid, fine, 0.005 * fine);
            }
            assert!(
                fine > 0.0 && fine < free,
                "u {u} d {d}: pivot {fine}, free {free}"
            );
            // Physics: with d = L/2 the end's circle matches a circular arc to first order in u,
            // so small bends are near-pure bending; other d add a shear force from the first
            // order on (the end lifts by d u instead of the arc's L u / 2), so the moment is
            // linear along the webbing and the springback differs even for small u.
            if u <= 5.0 && d == 0.5 {
                assert_close("pivot ~ free at small u", fine, free, 0.05 * free);
            }
            if u >= 20.0 && d <= 0.5 {
                assert!(fine < 0.95 * free, "u {u} d {d}: {fine} vs free {free}");
            }
        }
    }
}
