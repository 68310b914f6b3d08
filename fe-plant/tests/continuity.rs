//! Continuity: the springback of one 20-deg bend along fine sweeps of the yield stress and of
//! the thickness, for both grippers and both section kinds. Physics: springback grows with
//! `S` and falls with `t` (Gardiner's `c = S L / (E t)`), smoothly. A wrong answer that the
//! invariants cannot see (a collapse at one yield stress, a mesh that changes character with
//! the thickness) shows as a step out of line with its neighbours: every step must have the
//! sign of the physics and lie within a factor 2 of both neighbouring steps.
mod common;
use common::*;
use fe_plant::material::SectionKind;
use fe_plant::PlantConfig;

const POINTS: usize = 41;

/// Springback [rad] of a virgin 20-deg bend at each value of the swept parameter.
fn sweep(base: PlantConfig, set: impl Fn(&mut PlantConfig, f64), values: &[f64]) -> Vec<f64> {
    values
        .iter()
        .map(|&v| {
            let mut c = base;
            set(&mut c, v);
            virgin_springback(c, 20.0)
        })
        .collect()
}

fn check_smooth(what: &str, values: &[f64], sb: &[f64], sign: f64) {
    let steps: Vec<f64> = sb.windows(2).map(|w| w[1] - w[0]).collect();
    for (i, d) in steps.iter().enumerate() {
        assert!(
            d * sign > 0.0,
            "{what}: springback moves against the physics between {} and {}: {} -> {} deg",
            values[i],
            values[i + 1],
            sb[i].to_degrees(),
            sb[i + 1].to_degrees()
        );
        for j in [i.wrapping_sub(1), i + 1] {
            if let Some(n) = steps.get(j) {
                let r = d.abs() / n.abs();
                assert!(
                    (0.5..=2.0).contains(&r),
                    "{what}: a step of {:.4} deg at {} beside {:.4} deg (ratio {r:.2})",
                    d.to_degrees(),
                    values[i],
                    n.to_degrees()
                );
            }
        }
    }
}

fn configs() -> Vec<(String, PlantConfig)> {
    let mut v = Vec::new();
    for kind in [SectionKind::Uniaxial, SectionKind::PlaneStrain] {
        for (name, c) in [
            ("pivot", PlantConfig::default()),
            ("free", PlantConfig::default().free()),
        ] {
            let mut c = c;
            c.section = kind;
            v.push((format!("{name} {kind:?}"), c));
        }
    }
    v
}

#[test]
fn springback_is_smooth_in_the_yield_stress() {
    let s: Vec<f64> = (0..POINTS).map(|i| 200e6 + 5e6 * i as f64).collect();
    for (name, base) in configs() {
        let sb = sweep(base, |c, v| c.material.yield_stress = v, &s);
        check_smooth(&format!("{name}, S sweep [Pa]"), &s, &sb, 1.0);
    }
}

#[test]
fn springback_is_smooth_in_the_thickness() {
    // The mesh follows the thickness (the default density), as for any geometry flag.
    let t: Vec<f64> = (0..POINTS).map(|i| 0.6e-3 + 0.02e-3 * i as f64).collect();
    for (name, base) in configs() {
        let sb = sweep(
            base,
            |c, v| {
                c.thickness = v;
                c.elements = fe_plant::config::elements_for(c.length, v);
            },
            &t,
        );
        check_smooth(&format!("{name}, t sweep [m]"), &t, &sb, -1.0);
    }
}
