//! The solid plant's verification tables (README, "The solid plant"): the beam and the
//! CalculiX solid side by side against Gardiner, the 10, 8, 5-deg sequence, and the solid's
//! mesh convergence. Markdown on stdout; cases run two at a time, one `ccx` thread each.
//!
//! `cargo run --release -p fe-plant --example solid_study -- [angles] [pivot] [sequence] [mesh]
//! [in-plane]` (all five without arguments). About 2 hours on two cores.

use std::time::Instant;

use fe_plant::analytic::gardiner;
use fe_plant::{BendingPlant, PlantConfig, SolidMesh, SolidPlant, SolidSettings};
use rayon::prelude::*;

/// Released angles and seconds of a bend sequence on one backend.
fn run(cfg: PlantConfig, solid: Option<SolidMesh>, inputs: &[f64]) -> (Vec<f64>, f64) {
    let t = Instant::now();
    let xs = match solid {
        None => {
            let mut p = BendingPlant::new(cfg).expect("valid config");
            inputs
                .iter()
                .map(|u| p.bend(u.to_radians()).map_or(f64::NAN, |o| o.x_after))
                .collect()
        }
        Some(mesh) => {
            let settings = SolidSettings {
                mesh,
                ..SolidSettings::default()
            };
            let mut p = SolidPlant::new(cfg, settings).expect("ccx runs");
            inputs
                .iter()
                .map(|u| match p.bend(u.to_radians()) {
                    Ok(o) => o.x_after,
                    Err(e) => {
                        eprintln!("solid {mesh} {inputs:?}: {e}");
                        f64::NAN
                    }
                })
                .collect()
        }
    };
    (xs, t.elapsed().as_secs_f64())
}

fn mode(free: bool) -> PlantConfig {
    if free {
        PlantConfig::default().free()
    } else {
        PlantConfig::default()
    }
}

/// The mesh of the first tables: the coarsest whose pure-moment springback is converged.
const MESH_4: SolidMesh = SolidMesh {
    length: 24,
    half_width: 2,
    thickness: 4,
};

fn angles() {
    let us = [3.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0];
    let mesh = MESH_4;
    let cases: Vec<(bool, f64)> = [true, false]
        .into_iter()
        .flat_map(|f| us.iter().map(move |&u| (f, u)))
        .collect();
    let rows: Vec<_> = cases
        .par_iter()
        .map(|&(free, u)| {
            let cfg = mode(free);
            let (b, tb) = run(cfg, None, &[u]);
            let (s, ts) = run(cfg, Some(mesh), &[u]);
            (free, u, b[0], tb, s[0], ts)
        })
        .collect();
    println!(
        "### Single bends of the default webbing, beam (8 el, 24 fibers) and solid ({mesh})\n"
    );
    println!(
        "| gripper | u [deg] | Gardiner x [deg] | beam x [deg] | solid x [deg] | beam springback vs solid | solid springback vs Gardiner | beam [s] | solid [s] |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let c = PlantConfig::default().gardiner_c();
    for (free, u, b, tb, s, ts) in rows {
        let g = gardiner(u.to_radians(), c).to_degrees();
        let (sb_b, sb_s, sb_g) = (u - b.to_degrees(), u - s.to_degrees(), u - g);
        let vs_g = if free {
            format!("{:+.2} %", 100.0 * (sb_s - sb_g) / sb_g)
        } else {
            "(not Gardiner's)".into()
        };
        println!(
            "| {} | {u} | {g:.3} | {:.3} | {:.3} | {:+.2} % | {vs_g} | {tb:.3} | {ts:.1} |",
            if free { "free" } else { "pivot" },
            b.to_degrees(),
            s.to_degrees(),
            100.0 * (sb_b - sb_s) / sb_s,
        );
    }
    println!();
}

/// Pivot bends on the default mesh (converged through the thickness).
fn pivot() {
    let us = [3.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0];
    let mesh = SolidMesh::default();
    let rows: Vec<_> = us
        .par_iter()
        .map(|&u| {
            let cfg = mode(false);
            (u, run(cfg, None, &[u]), run(cfg, Some(mesh), &[u]))
        })
        .collect();
    println!("### Pivot bends on the default solid mesh ({mesh})\n");
    println!("| u [deg] | beam x [deg] | solid x [deg] | beam springback vs solid | solid [s] |");
    println!("|---|---|---|---|---|");
    for (u, (b, _), (s, ts)) in rows {
        let (sb_b, sb_s) = (u - b[0].to_degrees(), u - s[0].to_degrees());
        println!(
            "| {u} | {:.3} | {:.3} | {:+.2} % | {ts:.1} |",
            b[0].to_degrees(),
            s[0].to_degrees(),
            100.0 * (sb_b - sb_s) / sb_s
        );
    }
    println!();
}

fn sequence() {
    let inputs = [10.0, 8.0, 5.0];
    let mesh = MESH_4;
    let rows: Vec<_> = [true, false]
        .par_iter()
        .map(|&free| {
            let cfg = mode(free);
            (free, run(cfg, None, &inputs), run(cfg, Some(mesh), &inputs))
        })
        .collect();
    println!("### The sequence 10, 8, 5 deg (released angle after each bend)\n");
    println!("| gripper | backend | after 10 | after +8 | after +5 | wall time [s] |");
    println!("|---|---|---|---|---|---|");
    for (free, (b, tb), (s, ts)) in rows {
        let g = if free { "free" } else { "pivot" };
        let f = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{:.3}", x.to_degrees()))
                .collect::<Vec<_>>()
                .join(" | ")
        };
        println!("| {g} | beam | {} | {tb:.3} |", f(&b));
        println!("| {g} | solid {mesh} | {} | {ts:.1} |", f(&s));
    }
    println!();
}

fn mesh() {
    let meshes = [
        (12, 1, 2),
        (24, 2, 4),
        (48, 2, 4),
        (24, 1, 4),
        (24, 3, 4),
        (24, 2, 2),
        (24, 2, 6),
        (24, 2, 8),
        (24, 2, 12),
    ];
    let cases: Vec<(bool, SolidMesh)> = [true, false]
        .into_iter()
        .flat_map(|f| {
            meshes.iter().map(move |&(l, w, t)| {
                (
                    f,
                    SolidMesh {
                        length: l,
                        half_width: w,
                        thickness: t,
                    },
                )
            })
        })
        .collect();
    let rows: Vec<_> = cases
        .par_iter()
        .map(|&(free, m)| (free, m, run(mode(free), Some(m), &[20.0])))
        .collect();
    println!("### Solid mesh convergence: released angle after 20 deg\n");
    println!(
        "| gripper | mesh (length x half width x thickness) | x [deg] | springback [deg] | [s] |"
    );
    println!("|---|---|---|---|---|");
    for (free, m, (x, t)) in rows {
        println!(
            "| {} | {m} | {:.4} | {:.4} | {t:.1} |",
            if free { "free" } else { "pivot" },
            x[0].to_degrees(),
            20.0 - x[0].to_degrees()
        );
    }
    println!();
}

/// In-plane bending (`BendMode::InPlane`: the width the depth, L/b = 2.4): the beam (8
/// elements, 48 fibers: under a pure moment 24 fibers resolve only 25 deg in plane) against
/// the solid of the same strip, free on 24x2x4 and pivot on 24x2x8 (divisions through the
/// depth `b` last), and the pivot solid at 20 deg on 24x2x12; springback differences as a
/// fraction of the solid's.
fn in_plane() {
    let cfg = |free: bool| PlantConfig {
        mode: fe_plant::BendMode::InPlane,
        fibers: 48,
        ..mode(free)
    };
    let fine = SolidMesh {
        thickness: 12,
        ..SolidMesh::default()
    };
    let mut cases: Vec<(bool, f64, SolidMesh)> = Vec::new();
    for u in [5.0, 10.0, 20.0, 30.0] {
        cases.push((true, u, MESH_4));
        cases.push((false, u, SolidMesh::default()));
    }
    cases.push((false, 20.0, fine));
    let rows: Vec<_> = cases
        .par_iter()
        .map(|&(free, u, mesh)| {
            let (b, _) = run(cfg(free), None, &[u]);
            let (s, ts) = run(cfg(free), Some(mesh), &[u]);
            (free, u, mesh, b[0], s[0], ts)
        })
        .collect();
    println!("### In-plane bends of the default webbing (the width 2.5 mm the depth)\n");
    println!(
        "| gripper | u [deg] | solid mesh | Gardiner x [deg] | beam x [deg] | solid x [deg] | beam springback vs solid | solid [s] |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (free, u, mesh, b, s, ts) in rows {
        let c = cfg(free).gardiner_c();
        let g = gardiner(u.to_radians(), c).to_degrees();
        let (sb_b, sb_s) = (u - b.to_degrees(), u - s.to_degrees());
        println!(
            "| {} | {u} | {mesh} | {} | {:.3} | {:.3} | {:+.2} % | {ts:.1} |",
            if free { "free" } else { "pivot" },
            if free {
                format!("{g:.3}")
            } else {
                "(not Gardiner's)".into()
            },
            b.to_degrees(),
            s.to_degrees(),
            100.0 * (sb_b - sb_s) / sb_s
        );
    }
    println!();
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let all = args.is_empty();
    let want = |s: &str| all || args.iter().any(|a| a == s);
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build_global()
        .expect("one pool");
    if want("angles") {
        angles();
    }
    if want("pivot") {
        pivot();
    }
    if want("sequence") {
        sequence();
    }
    if want("mesh") {
        mesh();
    }
    if want("in-plane") {
        in_plane();
    }
}
