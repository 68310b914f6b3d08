//! Textbook case 3: a virgin strip under pure moment (`free` gripper) springs back as
//! Gardiner's equation says, `x = g(a) = 4c^3/a^2 + a - 3c`, `c = S L / (E t)`; the layered
//! section converges to it as the fibers are doubled (midpoint rule, error ~ 1/n^2).
mod common;
use common::*;
use fe_plant::analytic::gardiner;
use fe_plant::PlantConfig;

const U_DEG: [f64; 9] = [3.0, 4.0, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0];

fn max_rel_error(fibers: usize) -> f64 {
    let mut cfg = PlantConfig::default().free();
    cfg.fibers = fibers;
    let c = cfg.gardiner_c();
    U_DEG
        .iter()
        .map(|&u| {
            let a = f64::to_radians(u);
            let exact = a - gardiner(a, c);
            ((virgin_springback(cfg, u) - exact) / exact).abs()
        })
        .fold(0.0, f64::max)
}

#[test]
fn virgin_free_bends_match_gardiner() {
    let cfg = PlantConfig::default().free();
    let c = cfg.gardiner_c();
    for u in U_DEG {
        let a = f64::to_radians(u);
        let exact = a - gardiner(a, c);
        let sb = virgin_springback(cfg, u);
        assert_close(
            &format!("springback at u = {u} deg"),
            sb,
            exact,
            0.01 * exact,
        );
    }
}

#[test]
fn springback_error_falls_as_fibers_double() {
    let errors: Vec<f64> = [12, 24, 48, 96].iter().map(|&n| max_rel_error(n)).collect();
    for w in errors.windows(2) {
        assert!(
            w[1] < w[0],
            "error must fall with doubled fibers: {errors:?}"
        );
    }
    assert!(errors[3] < 2e-4, "{errors:?}");
}
