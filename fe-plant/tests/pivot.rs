//! Case 7: the `pivot` gripper. There is no closed form: the end moves on a circle about a
//! pivot a distance `d` behind it, which shortens the chord by ~ `L u^2 / 12` more than a
//! circular arc would (for `d = L/2`), so the webbing is compressed (plastically at large `u`)
//! and carries a shear force, and the moment is not uniform. The test checks convergence
//! under mesh and fiber refinement for several `u` and `d` (1 % of the 4x refined springback)
//! and tabulates the springback against the `free` gripper (run with `--nocapture` to see it).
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
    const DS: [f64; 3] = [0.25, 0.5, 1.0];
    const US: [f64; 5] = [3.0, 5.0, 10.0, 20.0, 30.0];
    // Rows whose three meshes all converged (so every check below ran on them), per d.
    let mut checked = [0usize; DS.len()];
    for u in US {
        let free = virgin_springback(base.free(), u);
        for (di, d) in DS.into_iter().enumerate() {
            // An S-shaped webbing (d != L/2) can stall the force-based element's Newton at the
            // fibers' kinks on some meshes: a clear NoConvergence, never a number. Such rows
            // print NaN, are left out of the physics checks below and are counted: at most one
            // u per d may be left out (measured: none is).
            let run = |elements: usize, fibers: usize| -> f64 {
                let mut p = plant(pivot(d, elements, fibers));
                match p.bend(u.to_radians()) {
                    Ok(o) => o.springback(),
                    Err(e @ fe_plant::FeError::NoConvergence { .. }) if d != 0.5 => {
                        println!("u {u} d {d} {elements}x{fibers}: {e}");
                        f64::NAN
                    }
                    Err(e) => panic!("u {u} d {d} {elements}x{fibers}: {e}"),
                }
            };
            let coarse = run(base.elements, base.fibers);
            let mid = run(2 * base.elements, 2 * base.fibers);
            let fine = run(4 * base.elements, 4 * base.fibers);
            println!(
                "{u:5.1} {d:5.2} {:9.4} {:11.4} {:13.4} {:13.4} {:10.3}",
                free.to_degrees(),
                coarse.to_degrees(),
                mid.to_degrees(),
                fine.to_degrees(),
                fine / free
            );
            // The mesh converges. For d = L/2 (the default) and d = L the default mesh and the
            // 2x mesh are within 1 % of the 4x mesh up to 30 deg (the plant's accuracy target;
            // the README's mesh table has every u to 45 deg for d = L/2; measured: 0.3 % at
            // most). The S-shaped webbing of d = L/4 is not converged on the default mesh past
            // 10 deg (measured: 1.3 % at 20 deg and 2.7 % at 30 deg, the 2x mesh 0.2 % and
            // 1.2 %; README "Known limits"): there the error must fall with the mesh, to at
            // most 0.6 of the default's on the 2x mesh, and stay within 3 %.
            if fine.is_nan() {
                continue;
            }
            checked[di] += usize::from(!(coarse.is_nan() || mid.is_nan()));
            let err = |v: f64| (v - fine).abs() / fine;
            if d == 0.25 {
                if !(coarse.is_nan() || mid.is_nan()) {
                    assert!(
                        err(coarse) <= 0.03 && err(mid) <= (0.6 * err(coarse)).max(0.01),
                        "u {u} d {d}: default {coarse}, 2x {mid}, 4x {fine}"
                    );
                }
            } else {
                for (what, v) in [("default vs 4x", coarse), ("2x vs 4x", mid)] {
                    if !v.is_nan() {
                        assert_close(
                            &format!("pivot springback at u {u}, d/L {d}, {what}"),
                            v,
                            fine,
                            0.01 * fine,
                        );
                    }
                }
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
    println!(
        "rows checked on all three meshes, per d/L {DS:?}: {checked:?} of {}",
        US.len()
    );
    for (d, n) in DS.iter().zip(checked) {
        assert!(
            n + 1 >= US.len(),
            "d/L {d}: only {n} of {} rows converged on all three meshes",
            US.len()
        );
    }
}
