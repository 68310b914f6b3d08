//! The CalculiX input deck of the strip: a structured C3D20R mesh of half the width, the
//! clamp, the symmetry plane, the rigid gripper and one `*STEP` per phase of every bend.
//!
//! Coordinates (mm): the strip runs along `x` from the clamp (`x = 0`) to the gripped face
//! (`x = L`), its thickness along `z` (`-t/2 .. t/2`), its half width along `y` (`0 .. b(x)/2`,
//! the `y = 0` plane the symmetry plane). Bending is in the `x-z` plane, so the beam plant's
//! angle `theta` (counter-clockwise from `x` toward the beam's `y`, here `z`) is minus the
//! rigid body's rotation about `y`.

use std::fmt::Write as _;

use crate::config::{GripperMode, PlantConfig};
use crate::material::Hardening;

use super::SolidMesh;

/// Metres to the deck's millimetres.
pub(crate) const MM: f64 = 1e3;
/// Pascals to the deck's megapascals (N/mm^2).
pub(crate) const MPA: f64 = 1e-6;

/// The gripper's loads at the end of a bend's loading (half model, the deck's units and axes),
/// which the release ramps to zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GripLoads {
    /// Moment about `y` on the rotation node \[N mm\].
    pub my: f64,
    /// Force along `x` on the reference node \[N\] (pivot mode; 0 in free mode).
    pub fx: f64,
    /// Force along `z` on the reference node \[N\] (pivot mode; 0 in free mode).
    pub fz: f64,
}

/// One bend as the deck replays it: the loaded angle the gripper turns the face to
/// (absolute, the beam's sign \[rad\]) and, once known, the loads its release ramps down.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DeckBend {
    /// Loaded angle `x_k + u_k` \[rad\].
    pub loaded: f64,
    /// The release, or `None` for a deck that ends loaded (the first pass of a bend).
    pub release: Option<GripLoads>,
}

/// Node numbers the result parser needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Probes {
    /// The rigid body's reference node (the pivot, or the face centre in free mode).
    pub reference: usize,
    /// The rigid body's rotation node.
    pub rotation: usize,
    /// End-face nodes on the symmetry plane: bottom (`z = -t/2`), centre, top.
    pub face: [usize; 3],
    /// Initial coordinates (mm) in the bending plane `(x, z)` of the reference node and of
    /// the face nodes.
    pub reference_xz: [f64; 2],
    /// Initial `(x, z)` of the three face nodes (mm).
    pub face_xz: [[f64; 2]; 3],
}

/// A structured 20-node hexahedral mesh on the grid of `(2 nx + 1) (2 ny + 1) (2 nz + 1)`
/// points, keeping the points with at most one odd index (corners and mid-edge nodes).
struct Grid {
    nx: usize,
    ny: usize,
    nz: usize,
    ids: Vec<usize>,
}

impl Grid {
    fn new(mesh: &SolidMesh) -> Self {
        let (nx, ny, nz) = (mesh.length, mesh.half_width, mesh.thickness);
        let mut ids = vec![0; (2 * nx + 1) * (2 * ny + 1) * (2 * nz + 1)];
        let mut next = 0;
        for k in 0..=2 * nz {
            for j in 0..=2 * ny {
                for i in 0..=2 * nx {
                    if (i % 2) + (j % 2) + (k % 2) < 2 {
                        next += 1;
                        ids[(k * (2 * ny + 1) + j) * (2 * nx + 1) + i] = next;
                    }
                }
            }
        }
        Self { nx, ny, nz, ids }
    }

    fn id(&self, i: usize, j: usize, k: usize) -> usize {
        self.ids[(k * (2 * self.ny + 1) + j) * (2 * self.nx + 1) + i]
    }

    fn nodes(&self) -> impl Iterator<Item = (usize, usize, usize, usize)> + '_ {
        let (nx, ny, nz) = (self.nx, self.ny, self.nz);
        (0..=2 * nz).flat_map(move |k| {
            (0..=2 * ny).flat_map(move |j| {
                (0..=2 * nx).filter_map(move |i| {
                    let id = self.id(i, j, k);
                    (id > 0).then_some((id, i, j, k))
                })
            })
        })
    }

    fn count(&self) -> usize {
        self.ids.iter().filter(|&&id| id > 0).count()
    }
}

fn write_set(out: &mut String, name: &str, ids: impl Iterator<Item = usize>) {
    let _ = writeln!(out, "*NSET,NSET={name}");
    let ids: Vec<usize> = ids.collect();
    for chunk in ids.chunks(12) {
        let line: Vec<String> = chunk.iter().map(|i| i.to_string()).collect();
        let _ = writeln!(out, "{},", line.join(","));
    }
}

/// The model definition (mesh, sets, material, rigid gripper) and the node numbers of the
/// probes. Only the plant's geometry, material and gripper are used: the solid has no fiber
/// section, element formulation or beam solver settings.
pub(crate) fn model(config: &PlantConfig, mesh: &SolidMesh) -> (String, Probes) {
    let g = Grid::new(mesh);
    let (l, t) = (config.length * MM, config.thickness * MM);
    let (nx, ny, nz) = (g.nx as f64, g.ny as f64, g.nz as f64);
    let x_of = |i: usize| l * i as f64 / (2.0 * nx);
    let z_of = |k: usize| -0.5 * t + t * k as f64 / (2.0 * nz);
    // The half width may taper along the strip: y scales with b(x) / 2.
    let y_of = |i: usize, j: usize| {
        0.5 * config.width.at(i as f64 / (2.0 * nx)) * MM * j as f64 / (2.0 * ny)
    };
    let mut out = String::with_capacity(64 * g.count() + 4096);
    out.push_str("*HEADING\nspringback-mpc solid webbing (mm, N, MPa)\n*NODE\n");
    for (id, i, j, k) in g.nodes() {
        let _ = writeln!(
            out,
            "{id},{:.12e},{:.12e},{:.12e}",
            x_of(i),
            y_of(i, j),
            z_of(k)
        );
    }
    let n = g.count();
    let (reference, rotation) = (n + 1, n + 2);
    let reference_x = match config.gripper {
        GripperMode::Free => l,
        GripperMode::Pivot { distance } => l - distance * MM,
    };
    let _ = writeln!(out, "{reference},{reference_x:.12e},0,0");
    let _ = writeln!(out, "{rotation},{l:.12e},0,0");
    out.push_str("*ELEMENT,TYPE=C3D20R,ELSET=STRIP\n");
    let mut element = 0;
    for kk in 0..g.nz {
        for jj in 0..g.ny {
            for ii in 0..g.nx {
                let (i, j, k) = (2 * ii, 2 * jj, 2 * kk);
                // Corners (bottom face counter-clockwise, then top), mid-edges of the bottom
                // and top faces, then the vertical mid-edges: CalculiX's C3D20 order.
                let p = [
                    (i, j, k),
                    (i + 2, j, k),
                    (i + 2, j + 2, k),
                    (i, j + 2, k),
                    (i, j, k + 2),
                    (i + 2, j, k + 2),
                    (i + 2, j + 2, k + 2),
                    (i, j + 2, k + 2),
                    (i + 1, j, k),
                    (i + 2, j + 1, k),
                    (i + 1, j + 2, k),
                    (i, j + 1, k),
                    (i + 1, j, k + 2),
                    (i + 2, j + 1, k + 2),
                    (i + 1, j + 2, k + 2),
                    (i, j + 1, k + 2),
                    (i, j, k + 1),
                    (i + 2, j, k + 1),
                    (i + 2, j + 2, k + 1),
                    (i, j + 2, k + 1),
                ];
                let ids: Vec<String> = p
                    .iter()
                    .map(|&(a, b, c)| g.id(a, b, c).to_string())
                    .collect();
                element += 1;
                let _ = writeln!(out, "{element},{},", ids[..15].join(","));
                let _ = writeln!(out, "{}", ids[15..].join(","));
            }
        }
    }
    let end = 2 * g.nx;
    write_set(
        &mut out,
        "CLAMP",
        g.nodes().filter(|n| n.1 == 0).map(|n| n.0),
    );
    // The gripped face's nodes belong to the rigid body: the symmetry condition reaches them
    // through the reference node's y and the rotation node's x and z, held below.
    write_set(
        &mut out,
        "SYM",
        g.nodes().filter(|n| n.2 == 0 && n.1 < end).map(|n| n.0),
    );
    write_set(
        &mut out,
        "GRIP",
        g.nodes().filter(|n| n.1 == end).map(|n| n.0),
    );
    let face = [g.id(end, 0, 0), g.id(end, 0, g.nz), g.id(end, 0, 2 * g.nz)];
    write_set(&mut out, "FACE", face.into_iter());
    write_set(&mut out, "REFN", std::iter::once(reference));
    write_set(&mut out, "ROTN", std::iter::once(rotation));
    let m = &config.material;
    let (e, s, h) = (
        m.youngs_modulus * MPA,
        m.yield_stress * MPA,
        m.hardening_modulus * MPA,
    );
    let _ = writeln!(
        out,
        "*MATERIAL,NAME=WEBBING\n*ELASTIC\n{e:.12e},{:.12e}",
        m.poisson
    );
    // Linear hardening sigma_y = S + H eps_p as a two-point table reaching far beyond any
    // bend's plastic strain (the table is held constant past its last point). Mixed: the
    // kinematic table (`*PLASTIC, HARDENING=COMBINED`) and the isotropic one (`*CYCLIC
    // HARDENING`) carry H / 2 each, the beam's beta = 1/2.
    let far = 10.0;
    let table = |out: &mut String, h: f64| {
        let _ = writeln!(out, "{s:.12e},0.0");
        if h > 0.0 {
            let _ = writeln!(out, "{:.12e},{far:.1}", s + h * far);
        }
    };
    match m.hardening {
        _ if h == 0.0 => {
            out.push_str("*PLASTIC\n");
            table(&mut out, 0.0);
        }
        Hardening::Isotropic => {
            out.push_str("*PLASTIC\n");
            table(&mut out, h);
        }
        Hardening::Kinematic => {
            out.push_str("*PLASTIC,HARDENING=KINEMATIC\n");
            table(&mut out, h);
        }
        Hardening::Mixed => {
            out.push_str("*PLASTIC,HARDENING=COMBINED\n");
            table(&mut out, 0.5 * h);
            out.push_str("*CYCLIC HARDENING\n");
            table(&mut out, 0.5 * h);
        }
    }
    out.push_str("*SOLID SECTION,ELSET=STRIP,MATERIAL=WEBBING\n");
    let _ = writeln!(
        out,
        "*RIGID BODY,NSET=GRIP,REF NODE={reference},ROT NODE={rotation}"
    );
    out.push_str("*AMPLITUDE,NAME=RELEASE\n0.0,1.0,1.0,0.0\n");
    let probes = Probes {
        reference,
        rotation,
        face,
        reference_xz: [reference_x, 0.0],
        face_xz: [[l, -0.5 * t], [l, 0.0], [l, 0.5 * t]],
    };
    (out, probes)
}

/// The supports every step re-states (`*BOUNDARY, OP=NEW` clears the previous step's):
/// the clamp, the symmetry plane, and the gripper's out-of-plane freedoms.
const SUPPORTS: &str = "CLAMP,1,3,0.0\nSYM,2,2,0.0\nREFN,2,2,0.0\nROTN,1,1,0.0\nROTN,3,3,0.0\n";

/// What every step prints to the `.dat` file, at every increment.
const PRINTS: &str = "*NODE PRINT,NSET=ROTN\nU,RF\n*NODE PRINT,NSET=REFN\nU,RF\n\
                      *NODE PRINT,NSET=FACE\nU\n";

/// The whole deck: the model, then a loading step (and a release step, when its loads are
/// known) per bend. Each step has a period of 1, so step `s` (1-based) ends at total time `s`.
///
/// Loading: the rotation node's `y` rotation is ramped from its value at the end of the
/// previous step to `-loaded`; in pivot mode the reference node (the pivot, `d` behind the
/// face along its current normal: the rigid body carries it) is held where the last release
/// left it (`*BOUNDARY, FIXED`), so the face turns on a circle about it. Release: the gripper's
/// constraint is removed and its loads, applied as `*CLOAD`s, ramp from the loaded reactions
/// to zero (amplitude `RELEASE`).
pub(crate) fn deck(
    model: &str,
    config: &PlantConfig,
    bends: &[DeckBend],
    loading_increments: usize,
    release_increments: usize,
) -> String {
    let pivot = matches!(config.gripper, GripperMode::Pivot { .. });
    let mut out = String::with_capacity(model.len() + 800 * bends.len());
    out.push_str(model);
    let step = |out: &mut String, n: usize| {
        let inc = 1.0 / n as f64;
        let _ = writeln!(
            out,
            "*STEP,NLGEOM,INC=10000\n*STATIC\n{inc:.12e},1.0,{:.12e},{inc:.12e}",
            inc * 1e-6
        );
    };
    for b in bends {
        step(&mut out, loading_increments);
        out.push_str("*BOUNDARY,OP=NEW\n");
        out.push_str(SUPPORTS);
        let _ = writeln!(out, "ROTN,2,2,{:.12e}", -b.loaded);
        if pivot {
            out.push_str("*BOUNDARY,FIXED\nREFN,1,1\nREFN,3,3\n");
        }
        out.push_str(PRINTS);
        out.push_str("*END STEP\n");
        if let Some(r) = b.release {
            step(&mut out, release_increments);
            out.push_str("*BOUNDARY,OP=NEW\n");
            out.push_str(SUPPORTS);
            out.push_str("*CLOAD,OP=NEW,AMPLITUDE=RELEASE\n");
            let _ = writeln!(out, "ROTN,2,{:.12e}", r.my);
            if pivot {
                let _ = writeln!(out, "REFN,1,{:.12e}\nREFN,3,{:.12e}", r.fx, r.fz);
            }
            out.push_str(PRINTS);
            out.push_str("*END STEP\n");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_numbers_corners_and_mid_edges_only() {
        let mesh = SolidMesh {
            length: 3,
            half_width: 2,
            thickness: 2,
        };
        let g = Grid::new(&mesh);
        // A structured 20-node mesh of nx ny nz bricks has
        // (nx+1)(ny+1)(nz+1) corners + nx(ny+1)(nz+1) + ny(nx+1)(nz+1) + nz(nx+1)(ny+1) edges.
        let (a, b, c) = (3, 2, 2);
        let expect = (a + 1) * (b + 1) * (c + 1)
            + a * (b + 1) * (c + 1)
            + b * (a + 1) * (c + 1)
            + c * (a + 1) * (b + 1);
        assert_eq!(g.count(), expect);
        let ids: Vec<usize> = g.nodes().map(|n| n.0).collect();
        assert_eq!(ids, (1..=expect).collect::<Vec<_>>());
        assert_eq!(g.id(1, 1, 0), 0, "a face centre is not a node of C3D20");
    }

    #[test]
    fn every_element_uses_twenty_distinct_nodes() {
        let mesh = SolidMesh {
            length: 2,
            half_width: 1,
            thickness: 2,
        };
        let (text, probes) = model(&PlantConfig::default(), &mesh);
        let body: Vec<&str> = text
            .split("*ELEMENT,TYPE=C3D20R,ELSET=STRIP\n")
            .nth(1)
            .unwrap()
            .split("*NSET")
            .next()
            .unwrap()
            .lines()
            .collect();
        assert_eq!(body.len(), 2 * 4);
        for pair in body.chunks(2) {
            let all = format!("{}{}", pair[0], pair[1]);
            let mut ids: Vec<usize> = all.split(',').skip(1).map(|s| s.parse().unwrap()).collect();
            assert_eq!(ids.len(), 20);
            ids.sort();
            ids.dedup();
            assert_eq!(ids.len(), 20);
            assert!(ids.iter().all(|&i| i > 0 && i < probes.reference));
        }
    }
}
