//! The textbook cases beyond the default webbing: looped over section kinds, thicknesses,
//! yield stresses, moduli, lengths and meshes, each against its closed form.
//!
//! * Gardiner under pure moment (uniaxial): `x = g(a) = 4c^3/a^2 + a - 3c`, `c = S L/(E t)`,
//!   within 1 % of the springback (the 24-fiber midpoint rule), at loaded angles 3c, 6c, 12c.
//! * Plane strain under pure moment has no closed form, but its fiber law lies between two
//!   elastic-perfectly plastic ones with the plane-strain modulus `E' = E/(1 - nu^2)`: first
//!   yield at `S1 = S / sqrt(1 - nu + nu^2)` and saturation at `S2 = 2S/sqrt 3`. Gardiner's `g`
//!   falls as `c` grows (`dg/dc = 3 (4c^2/a^2 - 1) < 0` past yield), so
//!   `g(a, c2) <= x <= g(a, c1)` with `c_i = S_i L / (E' t)`.
//! * The elastic limit: a virgin bend to half the first-yield angle `2c` springs back flat.
//! * Symmetry: a reverse bend mirrors the forward one.
mod common;
use common::*;
use fe_plant::analytic::gardiner;
use fe_plant::material::SectionKind;
use fe_plant::{FeError, GripperMode, PlantConfig};

/// Thickness [m], yield stress [Pa], Young's modulus [Pa], length [m]: 3 x 3 x 3 x 2 webbings.
fn webbings() -> Vec<PlantConfig> {
    let mut v = Vec::new();
    for t in [0.5e-3, 1.0e-3, 1.5e-3] {
        for s in [150e6, 276e6, 600e6] {
            for e in [68.9e9, 113.8e9, 193e9] {
                for l in [4e-3, 10e-3] {
                    let base = PlantConfig::default();
                    let mut c = PlantConfig {
                        thickness: t,
                        length: l,
                        elements: fe_plant::config::elements_for(l, t),
                        ..base
                    };
                    c.material.yield_stress = s;
                    c.material.youngs_modulus = e;
                    // The default pivot, at L/2, where a small bend is a uniform moment. (With
                    // d != L/2 the end also moves sideways and a shear makes the moment
                    // linear along the webbing, `EI/L (6 d/L - 2) u` at the clamp: at
                    // d = 0.75 L it yields at 0.8 c.)
                    c.gripper = GripperMode::Pivot { distance: 0.5 * l };
                    v.push(c);
                }
            }
        }
    }
    v
}

/// The released angle of a virgin bend to `a`, or `None` where the plant refuses it before
/// any work (beyond what the fiber count resolves, a stated limit).
fn released(cfg: PlantConfig, a: f64) -> Option<f64> {
    match plant(cfg).bend(a) {
        Ok(o) => Some(o.x_after),
        Err(FeError::BeyondResolution { .. }) => None,
        Err(e) => panic!("{cfg:?} at {a} rad: {e}"),
    }
}

#[test]
fn free_bends_match_gardiner_over_materials_and_geometries() {
    let mut checked = 0;
    for base in webbings() {
        for elements in [4, 16] {
            let mut cfg = base.free();
            cfg.elements = elements;
            let c = cfg.gardiner_c();
            for m in [3.0, 6.0, 12.0] {
                let a = m * c;
                if a > 45f64.to_radians() {
                    continue;
                }
                let Some(x) = released(cfg, a) else { continue };
                let g = gardiner(a, c);
                assert_close(
                    &format!(
                        "t {} S {} E {} L {} n {elements}, a = {m} c",
                        cfg.thickness,
                        cfg.material.yield_stress,
                        cfg.material.youngs_modulus,
                        cfg.length
                    ),
                    x,
                    g,
                    0.01 * (a - g),
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 300, "only {checked} cases ran");
}

#[test]
fn plane_strain_free_bends_lie_between_their_two_gardiner_bounds() {
    let mut checked = 0;
    for base in webbings() {
        let mut cfg = base.free();
        cfg.section = SectionKind::PlaneStrain;
        let m = cfg.material;
        let e = m.effective_modulus(SectionKind::PlaneStrain);
        let c1 = m.first_yield_stress(SectionKind::PlaneStrain) * cfg.length / (e * cfg.thickness);
        let c2 = m.flow_stress(SectionKind::PlaneStrain) * cfg.length / (e * cfg.thickness);
        for k in [3.0, 6.0, 12.0] {
            let a = k * c2;
            if a > 45f64.to_radians() {
                continue;
            }
            let Some(x) = released(cfg, a) else { continue };
            let (lo, hi) = (gardiner(a, c2), gardiner(a, c1));
            // The fiber discretisation's 1 % of the springback on either side.
            let slack = 0.01 * (a - lo);
            assert!(
                x >= lo - slack && x <= hi + slack,
                "t {} S {} E {} L {}, a = {k} c2: x = {x} outside [{lo}, {hi}]",
                cfg.thickness,
                m.yield_stress,
                m.youngs_modulus,
                cfg.length
            );
            checked += 1;
        }
    }
    assert!(checked >= 150, "only {checked} cases ran");
}

#[test]
fn elastic_bends_spring_back_flat_and_reverse_bends_mirror() {
    let (mut pairs, mut mirrored) = (0usize, 0usize);
    for base in webbings() {
        for section in [SectionKind::Uniaxial, SectionKind::PlaneStrain] {
            for cfg in [base, base.free()] {
                let mut cfg = cfg;
                cfg.section = section;
                let what = format!(
                    "{section:?} {:?} t {} S {} E {} L {}",
                    cfg.gripper,
                    cfg.thickness,
                    cfg.material.yield_stress,
                    cfg.material.youngs_modulus,
                    cfg.length
                );
                // First yield at the loaded angle 2c in pure bending (c with the first-yield
                // stress); half of it stays elastic under the pivot's added compression too.
                let m = cfg.material;
                let c1 = m.first_yield_stress(section) * cfg.length
                    / (m.effective_modulus(section) * cfg.thickness);
                let u = 0.5 * 2.0 * c1;
                let x = released(cfg, u).expect("an elastic bend is always resolved");
                assert_close(&format!("{what}: elastic bend"), x, 0.0, 1e-9 * u.max(1.0));
                let u = (8.0 * c1).min(30f64.to_radians());
                pairs += 1;
                match (released(cfg, u), released(cfg, -u)) {
                    (Some(f), Some(r)) => {
                        assert_close(&format!("{what}: mirrored bend"), r, -f, 1e-9);
                        mirrored += 1;
                    }
                    // The fiber resolution is symmetric: one side refused, the other not,
                    // is itself a broken mirror.
                    (None, None) => {}
                    (f, r) => panic!("{what}: +u gave {f:?}, -u gave {r:?}"),
                }
            }
        }
    }
    // A pair the plant refuses on both sides (beyond the fiber resolution) is counted, not
    // compared; most pairs must be compared.
    println!("{mirrored} of {pairs} mirrored pairs compared");
    assert!(
        mirrored * 10 >= pairs * 9,
        "only {mirrored} of {pairs} mirrored pairs resolved on both sides"
    );
}
