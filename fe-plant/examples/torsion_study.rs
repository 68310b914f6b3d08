//! The torsion section's convergence against its closed forms (`fe_plant::torsion`): the
//! elastic torsion constant against Saint-Venant's series, the largest elastic shear stress,
//! the fully plastic torque against the sand heap and the springback after it, per grid.
//! `cargo run --release -p fe-plant --example torsion_study`
use fe_plant::torsion::{fully_plastic_torque, saint_venant_j, TorsionSection};
use fe_plant::Material;

fn main() {
    let m = Material::AL6061;
    let (b, t) = (2.5e-3, 1.0e-3);
    let j = saint_venant_j(b, t);
    let g = m.youngs_modulus / (2.0 * (1.0 + m.poisson));
    let tau_y = m.yield_stress / 3f64.sqrt();
    let tp = fully_plastic_torque(b, t, tau_y);
    // The largest elastic shear stress, mid long side: tau = G k t (1 - 8/pi^2 sum 1/(n^2 cosh(n pi b / 2t))).
    let mut s = 0.0;
    let mut n = 1.0f64;
    while n < 200.0 {
        s += 1.0 / (n * n * (n * std::f64::consts::PI * b / (2.0 * t)).cosh());
        n += 2.0;
    }
    let k_yield = tau_y / (g * t * (1.0 - 8.0 / std::f64::consts::PI.powi(2) * s));
    println!("J = {j:.6e} m^4, T_p = {tp:.6e} N m, first-yield rate {k_yield:.4} rad/m");
    println!("| grid | J_fe / J - 1 | tau_max / tau_y at k_yield | T(30 k_y) / T_p - 1 | springback rate / (T_p / G J) - 1 | s |");
    println!("|---|---|---|---|---|---|");
    for (ny, nz) in [(10, 4), (20, 8), (40, 16), (60, 24)] {
        let t0 = std::time::Instant::now();
        let sec = TorsionSection::new(&m, b, t, ny, nz).unwrap();
        let e = sec.trial(0.01 * k_yield).unwrap();
        let jfe = e.torque / (g * 0.01 * k_yield);
        let ty = sec.trial(k_yield).unwrap().tau_max / tau_y;
        let mut p = sec.clone();
        let full = p.twist_to(30.0 * k_yield, 60).unwrap();
        let rel = p.release().unwrap();
        let sb = (30.0 * k_yield - rel.rate) / (tp / (g * j));
        println!(
            "| {ny}x{nz} | {:+.4} | {ty:.4} | {:+.4} | {:+.4} | {:.2} |",
            jfe / j - 1.0,
            full.torque / tp - 1.0,
            sb - 1.0,
            t0.elapsed().as_secs_f64()
        );
    }
}
