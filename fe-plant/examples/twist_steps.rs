//! The twist plant's loading step: a 20-deg twist of the default webbing released from
//! 20 x 8 sections loaded in 1 to 80 steps (`fe_plant::torsion`).
//! `cargo run --release -p fe-plant --example twist_steps`
use fe_plant::torsion::TorsionSection;
use fe_plant::PlantConfig;

fn main() {
    let cfg = PlantConfig::default();
    let k = 20f64.to_radians() / cfg.length;
    println!("| steps | step [deg] | released [deg] | difference from 80 steps [deg] | ms |");
    println!("|---|---|---|---|---|");
    let mut reference = None;
    for steps in [80usize, 40, 20, 10, 5, 2, 1] {
        let t = std::time::Instant::now();
        let mut s = TorsionSection::new(&cfg.material, 2.5e-3, cfg.thickness, 20, 8).unwrap();
        s.twist_to(k, steps).unwrap();
        let x = s.release().unwrap().rate * cfg.length;
        let ms = 1e3 * t.elapsed().as_secs_f64();
        let r = *reference.get_or_insert(x);
        println!(
            "| {steps} | {:.2} | {:.6} | {:+.2e} | {ms:.1} |",
            20.0 / steps as f64,
            x.to_degrees(),
            (x - r).to_degrees()
        );
    }
}
