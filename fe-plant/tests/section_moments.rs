//! Textbook case 2: yield and fully plastic moments of a rectangular EPP section and the
//! elastic-plastic moment-curvature relation
//!
//! ```text
//! M_y = S b t^2 / 6,  M_p = S b t^2 / 4,  M(k) = M_p (1 - (k_y/k)^2 / 3) for k >= k_y = 2S/(E t)
//! ```
//! uniaxial; in plane strain the fiber's first-yield stress is `S / sqrt(1 - nu + nu^2)` (the
//! elastic `sigma_y = nu sigma_x` enters von Mises), its flow stress `2S/sqrt(3)` and its modulus
//! `E/(1-nu^2)`.
mod common;
use common::*;
use fe_plant::analytic::moment_curvature;
use fe_plant::material::FiberState;
use fe_plant::section::Section;
use fe_plant::{Material, SectionKind};

const B: f64 = 2.5e-3;
const T: f64 = 1e-3;

fn section(kind: SectionKind, fibers: usize) -> Section {
    Section {
        material: Material::AL6061,
        kind,
        width: B,
        thickness: T,
        fibers,
    }
}

/// Moment at curvature `k` after monotone loading from a virgin state in `steps` steps.
fn moment(sec: &Section, k: f64, steps: usize) -> f64 {
    let mut st = vec![FiberState::default(); sec.fibers];
    let mut trial = st.clone();
    let mut m = 0.0;
    for i in 1..=steps {
        m = sec
            .evaluate(&st, 0.0, k * i as f64 / steps as f64, Some(&mut trial))
            .moment;
        st.copy_from_slice(&trial);
    }
    m
}

#[test]
fn uniaxial_yield_and_plastic_moments() {
    let m = Material::AL6061;
    let s = m.yield_stress;
    let ky = 2.0 * s / (m.youngs_modulus * T);
    let fine = section(SectionKind::Uniaxial, 2000);
    let my = s * B * T * T / 6.0;
    let mp = s * B * T * T / 4.0;
    // Midpoint layers: I_n = I (1 - 1/n^2), so 2.5e-7 relative at n = 2000.
    assert_close("M_y", moment(&fine, ky, 1), my, 1e-6 * my);
    assert_close("M_p", moment(&fine, 1e4 * ky, 1), mp, 1e-6 * mp);
    for ratio in [1.2, 1.5, 2.0, 4.0, 8.0] {
        let k = ratio * ky;
        let exact = moment_curvature(k, B, T, m.youngs_modulus, s);
        assert_close(
            "M(k), 2000 fibers",
            moment(&fine, k, 1),
            exact,
            1e-5 * exact,
        );
        // The default 24 layers.
        let coarse = section(SectionKind::Uniaxial, 24);
        assert_close(
            "M(k), 24 fibers",
            moment(&coarse, k, 1),
            exact,
            4e-3 * exact,
        );
        // Rate independence: the EPP return map is exact on a monotone path.
        assert_close(
            "M(k) in 7 steps",
            moment(&fine, k, 7),
            moment(&fine, k, 1),
            1e-12 * exact,
        );
    }
}

#[test]
fn plane_strain_yield_and_plastic_moments() {
    let m = Material::AL6061;
    let kind = SectionKind::PlaneStrain;
    let nu = m.poisson;
    let e_ps = m.youngs_modulus / (1.0 - nu * nu);
    let s1 = m.yield_stress / (1.0 - nu + nu * nu).sqrt();
    let sf = 2.0 * m.yield_stress / 3f64.sqrt();
    assert_close("first yield stress", m.first_yield_stress(kind), s1, 1e-6);
    let fine = section(kind, 2000);
    let ky = 2.0 * s1 / (e_ps * T);
    let my = s1 * B * T * T / 6.0;
    assert_close("plane-strain M_y", moment(&fine, ky, 1), my, 1e-6 * my);
    // Elastic slope E/(1-nu^2) I.
    let k = 0.5 * ky;
    let ei = e_ps * B * T.powi(3) / 12.0;
    assert_close("plane-strain EI", moment(&fine, k, 1) / k, ei, 1e-6 * ei);
    // Fully plastic: every fiber at the flow stress 2S/sqrt(3) (approached asymptotically,
    // since sigma_y relaxes from nu sigma_x to sigma_x / 2 as the plastic strain grows).
    let mp = sf * B * T * T / 4.0;
    assert_close(
        "plane-strain M_p",
        moment(&fine, 1e3 * ky, 200),
        mp,
        2e-3 * mp,
    );
    // Monotone between the two.
    let mut last = 0.0;
    for i in 1..=40 {
        let mk = moment(&fine, ky * i as f64 * 0.25, 10);
        assert!(mk > last);
        last = mk;
    }
    assert!(last < mp);
}
