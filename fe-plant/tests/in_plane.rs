//! In-plane bending (`BendMode::InPlane`): the webbing bent about its thickness axis, the width
//! `b` its depth.
//!
//! * Gardiner under pure moment with `c = S L / (E b)`: `x = 4c^3/a^2 + a - 3c` within 1 % of
//!   the springback, at loaded angles 3c, 6c, 12c, over widths, lengths and materials.
//! * The in-plane webbing `b x t` is the out-of-plane webbing `t x b` (width and thickness
//!   exchanged), bend for bend and bit for bit, in both gripper modes, with reverse bends.
//! * The elastic limit: a virgin bend to half its first-yield angle `2c` springs back flat.
//! * The plant refuses what the mode cannot represent (a tapered width, the plane-strain
//!   section), naming the field, before any work.
mod common;
use common::*;
use fe_plant::analytic::gardiner;
use fe_plant::{BendMode, FeError, GripperMode, PlantConfig, SectionKind, WidthProfile};

fn in_plane(width: f64, length: f64, s: f64, e: f64) -> PlantConfig {
    let mut c = PlantConfig {
        width: WidthProfile::Uniform { width },
        length,
        elements: fe_plant::config::elements_for(length, width),
        mode: BendMode::InPlane,
        gripper: GripperMode::Pivot {
            distance: 0.5 * length,
        },
        ..PlantConfig::default()
    };
    c.material.yield_stress = s;
    c.material.youngs_modulus = e;
    c
}

#[test]
fn in_plane_free_bends_match_gardiner_with_the_width_as_depth() {
    let mut checked = 0;
    for b in [1.5e-3, 2.5e-3, 4e-3] {
        for l in [6e-3, 12e-3] {
            for (s, e) in [(276e6, 68.9e9), (275e6, 105e9), (880e6, 113.8e9)] {
                let cfg = in_plane(b, l, s, e).free();
                let c = cfg.gardiner_c();
                assert!((c - s * l / (e * b)).abs() < 1e-15, "c = S L / (E b)");
                for m in [3.0, 6.0, 12.0] {
                    let a = m * c;
                    let x = match plant(cfg).bend(a) {
                        Ok(o) => o.x_after,
                        Err(FeError::BeyondResolution { .. }) => continue,
                        Err(err) => panic!("b {b} L {l} S {s} at {m} c: {err}"),
                    };
                    let g = gardiner(a, c);
                    assert_close(
                        &format!("b {b} L {l} S {s} E {e}, a = {m} c"),
                        x,
                        g,
                        0.01 * (a - g),
                    );
                    checked += 1;
                }
                // Half the first-yield angle 2c is elastic: it springs back flat.
                let x = plant(cfg).bend(c).unwrap().x_after;
                assert!(x.abs() < 1e-9, "elastic bend left {x}");
            }
        }
    }
    assert!(checked >= 45, "only {checked} cases ran");
}

#[test]
fn the_in_plane_webbing_is_the_turned_out_of_plane_one_bit_for_bit() {
    for gripper in ["free", "pivot"] {
        let mut ip = in_plane(2.5e-3, 6e-3, 276e6, 68.9e9);
        ip.fibers = 48;
        if gripper == "free" {
            ip = ip.free();
        }
        let turned = PlantConfig {
            width: WidthProfile::Uniform {
                width: ip.thickness,
            },
            thickness: ip.width.min(),
            mode: BendMode::OutOfPlane,
            ..ip
        };
        assert_eq!(ip.bending_frame(), turned);
        assert_eq!(ip.gardiner_c(), turned.gardiner_c());
        let (mut a, mut b) = (plant(ip), plant(turned));
        assert_eq!(
            a.config().mode,
            BendMode::InPlane,
            "the plant keeps the user's config"
        );
        for u in [12.0f64, 6.0, -4.0, 20.0] {
            let (oa, ob) = (
                a.bend(u.to_radians()).unwrap(),
                b.bend(u.to_radians()).unwrap(),
            );
            assert_eq!(oa.x_after, ob.x_after, "{gripper} {u}");
            assert_eq!(oa.loaded_angle, ob.loaded_angle);
        }
        assert_eq!(a.end_pose(), b.end_pose());
        assert_eq!(a.plastic_work(), b.plastic_work());
    }
    // Out of plane the frame is the config itself.
    let d = PlantConfig::default();
    assert_eq!(d.bending_frame(), d);
}

#[test]
fn in_plane_bends_spring_back_less_than_out_of_plane_ones_by_the_depth() {
    // The default webbing (b = 2.5 t): the in-plane springback of a fully plastic bend is
    // about t / b of the out-of-plane one (`3 S L / (E h)` with the depth h).
    let oop = PlantConfig::default().free();
    let ip = PlantConfig {
        mode: BendMode::InPlane,
        fibers: 48,
        ..oop
    };
    let a = 20f64.to_radians();
    let s_oop = a - plant(oop).bend(a).unwrap().x_after;
    let s_ip = a - plant(ip).bend(a).unwrap().x_after;
    let ratio = s_ip / s_oop;
    // Gardiner's springback 3c - 4c^3/a^2 for both constants.
    let g = |c: f64| 3.0 * c - 4.0 * c.powi(3) / (a * a);
    let want = g(ip.gardiner_c()) / g(oop.gardiner_c());
    assert!((ratio - want).abs() < 0.01 * want, "{ratio} vs {want}");
    assert!((0.38..0.42).contains(&ratio), "{ratio}");
}

#[test]
fn in_plane_refuses_what_it_cannot_represent() {
    let tapered = PlantConfig {
        mode: BendMode::InPlane,
        width: WidthProfile::Linear {
            start: 2.5e-3,
            end: 2e-3,
        },
        ..PlantConfig::default()
    };
    let plane_strain = PlantConfig {
        mode: BendMode::InPlane,
        section: SectionKind::PlaneStrain,
        ..PlantConfig::default()
    };
    for cfg in [tapered, plane_strain] {
        match fe_plant::BendingPlant::new(cfg) {
            Err(FeError::InvalidConfig { field, .. }) => assert_eq!(field, "mode"),
            other => panic!("{other:?}"),
        }
    }
    assert_eq!("in-plane".parse::<BendMode>(), Ok(BendMode::InPlane));
    assert!("twist".parse::<BendMode>().unwrap_err().contains("twist"));
    // A file without `mode` is out of plane; the default mode is not written.
    let d = PlantConfig::default();
    let text = serde_json::to_string(&d).unwrap();
    assert!(!text.contains("mode\":\"out"), "{text}");
    let back: PlantConfig = serde_json::from_str(&text).unwrap();
    assert_eq!(back, d);
    let ip = PlantConfig {
        mode: BendMode::InPlane,
        ..d
    };
    let text = serde_json::to_string(&ip).unwrap();
    assert!(text.contains("\"mode\":\"in-plane\""), "{text}");
    assert_eq!(serde_json::from_str::<PlantConfig>(&text).unwrap(), ip);
}

/// The end load of a small elastic pivot bend (`d = 0.75 L`: the end also moves sideways, so
/// the webbing carries a shear force) against the cantilever's closed form, clamped at 0,
/// end rotation `theta` and end deflection `d theta`:
/// `[L/EI, L^2/2EI; L^2/2EI, L^3/3EI + f_s] [M; V] = [theta; d theta]`, with the shear
/// compliance `f_s = L / (kappa G A)` (Timoshenko, Cowper's `kappa`) or 0 (Euler-Bernoulli).
/// In plane (depth 2.5 mm over 6 mm) the two theories differ by several percent, and each
/// plant matches its own.
#[test]
fn timoshenkos_shear_flexibility_matches_the_deep_cantilever() {
    let (l, b, t): (f64, f64, f64) = (6e-3, 2.5e-3, 1e-3);
    let d = 0.75 * l;
    let m = PlantConfig::default().material;
    let (e, nu) = (m.youngs_modulus, m.poisson);
    let ei = e * t * b.powi(3) / 12.0;
    let kappa = 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu);
    let kga = kappa * e / (2.0 * (1.0 + nu)) * b * t;
    let theta = 0.2 * (m.yield_stress * l / (e * b));
    let closed = |fs: f64| {
        let (a11, a12, a22) = (l / ei, l * l / (2.0 * ei), l.powi(3) / (3.0 * ei) + fs);
        let det = a11 * a22 - a12 * a12;
        let (rhs1, rhs2) = (theta, d * theta);
        (
            (a22 * rhs1 - a12 * rhs2) / det,
            (a11 * rhs2 - a12 * rhs1) / det,
        )
    };
    let mut got = Vec::new();
    for (theory, fs) in [
        (fe_plant::BeamTheory::EulerBernoulli, 0.0),
        (fe_plant::BeamTheory::Timoshenko, l / kga),
    ] {
        let cfg = PlantConfig {
            mode: BendMode::InPlane,
            beam_theory: theory,
            elements: 16,
            gripper: GripperMode::Pivot { distance: d },
            ..PlantConfig::default()
        };
        let o = plant(cfg).bend(theta).unwrap();
        assert!(o.x_after.abs() < 1e-9, "elastic: {}", o.x_after);
        let (mw, vw) = closed(fs);
        let (mg, vg) = (o.reaction.moment.abs(), o.reaction.fy.abs());
        // The end moment is a small difference here (`d = 0.75 L`): its tolerance is on the
        // load's scale `V L` (the geometric nonlinearity of the 0.1-deg bend is 2e-5 N m).
        assert_close(
            &format!("{theory:?} moment"),
            mg,
            mw.abs(),
            0.005 * vw.abs() * l,
        );
        assert_close(&format!("{theory:?} shear"), vg, vw.abs(), 0.01 * vw.abs());
        got.push(vg);
    }
    assert!(
        (got[0] / got[1] - 1.0).abs() > 0.03,
        "the theories differ: {got:?}"
    );
    // Without a shear force (a pure moment) the two are one.
    let free = |theory| {
        let cfg = PlantConfig {
            mode: BendMode::InPlane,
            beam_theory: theory,
            fibers: 48,
            ..PlantConfig::default().free()
        };
        plant(cfg).bend(20f64.to_radians()).unwrap().x_after
    };
    let (a, b2) = (
        free(fe_plant::BeamTheory::EulerBernoulli),
        free(fe_plant::BeamTheory::Timoshenko),
    );
    assert!((a - b2).abs() < 1e-9, "{a} vs {b2}");
}
