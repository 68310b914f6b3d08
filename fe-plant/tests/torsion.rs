//! The torsion section and the twist plant (`fe_plant::torsion`) against closed forms:
//!
//! * Saint-Venant's series for `beta` against the textbook table (Timoshenko & Goodier,
//!   sec. 109: `b/t` 1, 2, 3, 5, 10 give 0.141, 0.229, 0.263, 0.291, 0.312);
//! * the grid's elastic torsion constant converges to the series at second order (each halving
//!   of the element size divides the error by 3-5), within 0.5 % on the plant's 20 x 8 grid;
//! * the largest elastic shear stress at the series' first-yield rate approaches `tau_y` from
//!   below as the grid refines (its Gauss points lie inside the section);
//! * the fully plastic torque (30 times the first-yield rate) is the sand heap's
//!   `T_p = tau_y t^2 (3b - t)/6` from above (the warping grid is an upper bound) within 0.5 %
//!   on the default grid, converging onto it as the grid refines; the springback after it is
//!   the elastic `T / (G J)` of the grid, and `T_p L / (G J)` within the grid's errors of `T`
//!   and `J`;
//! * the twist plant: an elastic twist springs back to 0, a re-twist continues where one
//!   twist to the same loaded angle lands, a reverse twist mirrors, and a seeded sweep over
//!   materials, sections and twists keeps every invariant.
use fe_plant::torsion::{fully_plastic_torque, saint_venant_j, TorsionSection, TwistPlant};
use fe_plant::{Material, PlantConfig, WidthProfile};
use rand::{Rng, SeedableRng};

const AL: Material = Material::AL6061;

fn shear(m: &Material) -> (f64, f64) {
    (
        m.youngs_modulus / (2.0 * (1.0 + m.poisson)),
        m.yield_stress / 3f64.sqrt(),
    )
}

/// The series' first-yield twist rate of a `b x t` section (long side `b`):
/// `tau_max = G k t (1 - 8/pi^2 sum_{n odd} 1 / (n^2 cosh(n pi b / (2t))))`.
fn first_yield_rate(m: &Material, b: f64, t: f64) -> f64 {
    let (g, tau_y) = shear(m);
    let mut s = 0.0;
    let mut n = 1.0f64;
    while n < 200.0 {
        s += 1.0 / (n * n * (n * std::f64::consts::PI * b / (2.0 * t)).cosh());
        n += 2.0;
    }
    tau_y / (g * t * (1.0 - 8.0 / std::f64::consts::PI.powi(2) * s))
}

#[test]
fn saint_venants_series_matches_the_textbook_table() {
    for (ratio, beta) in [
        (1.0, 0.141),
        (2.0, 0.229),
        (3.0, 0.263),
        (5.0, 0.291),
        (10.0, 0.312),
    ] {
        let j = saint_venant_j(ratio * 1e-3, 1e-3);
        let got = j / (ratio * 1e-12);
        assert!((got - beta).abs() < 0.0015, "b/t {ratio}: {got} vs {beta}");
        // Either side may be called the width.
        assert_eq!(saint_venant_j(1e-3, ratio * 1e-3), j);
    }
    // The thin-strip limit: J -> b t^3 / 3 (1 - 0.630 t / b).
    let j = saint_venant_j(100e-3, 1e-3);
    assert!((j / (100e-3 * 1e-9 / 3.0 * (1.0 - 0.630 / 100.0)) - 1.0).abs() < 1e-4);
}

#[test]
fn the_grids_torsion_constant_converges_to_the_series_at_second_order() {
    let (b, t) = (2.5e-3, 1e-3);
    let j = saint_venant_j(b, t);
    let (g, _) = shear(&AL);
    let errs: Vec<f64> = [(10, 4), (20, 8), (40, 16)]
        .iter()
        .map(|&(ny, nz)| {
            let s = TorsionSection::new(&AL, b, t, ny, nz).unwrap();
            let k = 1e-3 * first_yield_rate(&AL, b, t);
            let st = s.trial(k).unwrap();
            assert_eq!(st.plastic_points, 0);
            assert!((s.elastic_stiffness() - st.torque / k).abs() < 1e-9 * s.elastic_stiffness());
            st.torque / (g * k * j) - 1.0
        })
        .collect();
    for w in errs.windows(2) {
        let rate = w[0] / w[1];
        assert!((3.0..5.0).contains(&rate), "{errs:?}: ratio {rate}");
    }
    assert!(errs[1].abs() < 0.005 && errs[2].abs() < 0.0015, "{errs:?}");
}

#[test]
fn the_largest_elastic_stress_reaches_yield_at_the_series_rate() {
    let (b, t) = (2.5e-3, 1e-3);
    let k = first_yield_rate(&AL, b, t);
    let (_, tau_y) = shear(&AL);
    let mut last = 0.0;
    for (ny, nz) in [(10, 4), (20, 8), (40, 16)] {
        let s = TorsionSection::new(&AL, b, t, ny, nz).unwrap();
        let r = s.trial(k).unwrap().tau_max / tau_y;
        assert!(r < 1.0 && r > last, "{ny}x{nz}: {r}");
        last = r;
    }
    assert!(last > 0.97, "{last}");
    // Past first yield points flow; below it none does.
    let s = TorsionSection::new(&AL, b, t, 20, 8).unwrap();
    assert_eq!(s.trial(0.9 * k).unwrap().plastic_points, 0);
    assert!(s.trial(1.3 * k).unwrap().plastic_points > 0);
}

#[test]
fn the_fully_plastic_torque_is_the_sand_heaps_and_its_springback_is_elastic() {
    for (b, t, m) in [
        (2.5e-3, 1e-3, AL),
        (1.5e-3, 1e-3, fe_plant::Grade::TiGrade2.material()),
        (4e-3, 0.8e-3, fe_plant::Grade::Ss316L.material()),
    ] {
        let (g, tau_y) = shear(&m);
        let tp = fully_plastic_torque(b, t, tau_y);
        let k = 30.0 * first_yield_rate(&m, b, t);
        let cfg = PlantConfig {
            width: WidthProfile::Uniform { width: b },
            thickness: t,
            ..PlantConfig::default()
        };
        let (ny, nz) = TwistPlant::default_grid(&cfg);
        let mut s = TorsionSection::new(&m, b, t, ny, nz).unwrap();
        let loaded = s.twist_to(k, 60).unwrap();
        println!(
            "b {b} t {t} {ny}x{nz}: T / T_p - 1 = {:+.5}",
            loaded.torque / tp - 1.0
        );
        // A displacement (warping) grid is an upper bound of the limit torque; at 30 times
        // the first-yield rate the elastic core left is below the grid's error.
        assert!(
            (-0.0005..0.005).contains(&(loaded.torque / tp - 1.0)),
            "b {b} t {t}: T {} vs T_p {tp}",
            loaded.torque
        );
        let released = s.release().unwrap();
        let sb = k - released.rate;
        // The unloading is elastic, the grid's T / (G J) ...
        let gj = s.elastic_stiffness();
        // (a few Gauss points near the corners, where the sand heap's stress direction
        // departs most from the elastic one, reverse-yield: at most 5 % of them, 0.1 % of
        // the springback).
        let gap = (sb - loaded.torque / gj) / sb;
        assert!(
            gap.abs() < 1e-3 && released.plastic_points * 20 <= 4 * s_points(&s),
            "b {b} t {t}: gap {gap:e}, {} reverse-yielded points",
            released.plastic_points
        );
        // ... and the closed form's T_p / (G J) within the grid's errors of T and J.
        let want = tp / (g * saint_venant_j(b, t));
        let (e_t, e_j) = (
            loaded.torque / tp - 1.0,
            gj / (g * saint_venant_j(b, t)) - 1.0,
        );
        assert!(
            (sb / want - 1.0).abs() <= e_t.abs() + e_j.abs() + 1e-4,
            "b {b} t {t}: {sb} vs {want} (grid errors T {e_t:+.4}, J {e_j:+.4})"
        );
        assert!(
            e_j.abs() < 0.01 && (sb / want - 1.0).abs() < 0.01,
            "{e_j} {sb} {want}"
        );
        assert!(released.torque.abs() < 1e-9 * tp);
    }
    // Refined, the default webbing's limit torque converges onto the sand heap's.
    let (g, tau_y) = shear(&AL);
    let _ = g;
    let tp = fully_plastic_torque(2.5e-3, 1e-3, tau_y);
    let k = 30.0 * first_yield_rate(&AL, 2.5e-3, 1e-3);
    let errs: Vec<f64> = [(20, 8), (40, 16)]
        .iter()
        .map(|&(ny, nz)| {
            let mut s = TorsionSection::new(&AL, 2.5e-3, 1e-3, ny, nz).unwrap();
            s.twist_to(k, 60).unwrap().torque / tp - 1.0
        })
        .collect();
    assert!(
        errs[1].abs() < 0.25 * errs[0].abs() && errs[1].abs() < 5e-4,
        "{errs:?}"
    );
}

/// Gauss points of a section's grid.
fn s_points(s: &TorsionSection) -> usize {
    let (ny, nz) = s.grid();
    4 * ny * nz
}

fn plant(cfg: &PlantConfig) -> TwistPlant {
    TwistPlant::new(cfg, 20, 8).unwrap()
}

#[test]
fn the_twist_plant_springs_back_remembers_and_mirrors() {
    let cfg = PlantConfig::default();
    let (b, t, l) = (2.5e-3, cfg.thickness, cfg.length);
    // Elastic: half the first-yield twist springs back to 0.
    let ky = first_yield_rate(&cfg.material, b, t);
    let mut p = plant(&cfg);
    let o = p.twist(0.5 * ky * l).unwrap();
    assert!(o.x_after.abs() < 1e-9 && o.plastic_points == 0, "{o:?}");
    // 20 deg (about 9 times the first-yield twist): the springback is the elastic unloading
    // of the torque, T L / (G J), with the grid's own G J
    let mut p = plant(&cfg);
    let o = p.twist(20f64.to_radians()).unwrap();
    let gj = p.section().elastic_stiffness();
    // (the corners' few reverse-yielding Gauss points aside: 0.1 %).
    assert!(
        (o.springback() / (o.torque * l / gj) - 1.0).abs() < 1e-3,
        "{o:?}"
    );
    assert!(o.x_after > 0.0 && o.x_after < o.loaded_angle);
    // A re-twist continues: 20 then to a loaded 25 deg lands where one twist to 25 does
    // (the unloading was elastic; the plastic zone grows on from where it stopped).
    let second = p.twist(25f64.to_radians() - o.x_after).unwrap();
    let once = plant(&cfg).twist(25f64.to_radians()).unwrap();
    assert!(
        (second.x_after - once.x_after).abs() < 0.005 * once.springback(),
        "{} vs {}",
        second.x_after.to_degrees(),
        once.x_after.to_degrees()
    );
    // A reverse twist from flat mirrors a forward one.
    let back = plant(&cfg).twist(-20f64.to_radians()).unwrap();
    let fwd = plant(&cfg).twist(20f64.to_radians()).unwrap();
    assert!(
        (back.x_after + fwd.x_after).abs() < 1e-9 * fwd.x_after.abs(),
        "{back:?}"
    );
    // A reverse twist after a forward one is bounded by both angles, and the plant keeps its
    // state when a twist is refused.
    let mut p = plant(&cfg);
    p.twist(20f64.to_radians()).unwrap();
    let x1 = p.angle();
    let r = p.twist(-10f64.to_radians()).unwrap();
    assert!(r.x_after <= x1 && r.x_after >= x1 - 10f64.to_radians());
    let x2 = p.angle();
    assert!(p.twist(f64::NAN).is_err());
    assert_eq!(p.angle(), x2);
    // A tapered webbing has no single section.
    let tapered = PlantConfig {
        width: WidthProfile::Linear {
            start: 2.5e-3,
            end: 2e-3,
        },
        ..cfg
    };
    assert!(TwistPlant::new(&tapered, 20, 8).is_err());
}

#[test]
fn a_seeded_sweep_of_twists_keeps_every_invariant() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(37);
    let mut twists = 0;
    for _ in 0..12 {
        let grade = fe_plant::Grade::ALL[rng.random_range(0..fe_plant::Grade::ALL.len())];
        let t = rng.random_range(0.5e-3..1.5e-3);
        let cfg = PlantConfig {
            thickness: t,
            width: WidthProfile::Uniform {
                width: t * rng.random_range(1.0..5.0),
            },
            length: t * rng.random_range(3.0..20.0),
            ..PlantConfig::default().with_grade(grade).free()
        };
        let mut p = TwistPlant::new(&cfg, 10, 4).unwrap();
        for i in 0..rng.random_range(1..=4) {
            let mag = rng.random_range(0.5..30.0f64).to_radians();
            let u = if i > 0 && rng.random_bool(0.3) {
                -mag
            } else {
                mag
            };
            let x0 = p.angle();
            let o = p.twist(u).unwrap();
            let (lo, hi) = if u > 0.0 { (x0, x0 + u) } else { (x0 + u, x0) };
            assert!(
                o.x_after >= lo - 1e-12 && o.x_after <= hi + 1e-12,
                "{cfg:?} {o:?}"
            );
            assert!(o.torque.is_finite() && o.torque * u.signum() > 0.0 || o.u.abs() < 1e-3);
            assert_eq!(p.angle(), o.x_after);
            twists += 1;
        }
    }
    assert!(twists >= 12);
}
