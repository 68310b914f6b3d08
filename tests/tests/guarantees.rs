//! The models' and controllers' stated guarantees against what the FE plant actually does:
//!
//! * the GP's calibrated 95 % predictive intervals (latent variance plus the fitted white
//!   noise, widened by the leave-one-sequence-out conformal scale) on held-out FE bends, drawn
//!   by datagen's plan with another seed than the training data's, must cover between 90 and
//!   98 % of the released angles (the plain Gaussian intervals are reported beside them);
//! * the chance controller's stated overbend probability of every bend, binned, against how
//!   often the FE plant overbent on that bend: each bin's mean stated probability must lie in
//!   the Wilson 95 % interval of the observed frequency. The plants are drawn from the
//!   uncertainty the controller assumes (a 10 % spread of the springback between webbings,
//!   through the yield stress; the paper's 0.08-deg sensor), so the statement can be checked;
//! * the stopping test's: of the webbings a chance controller declares in the band, at least
//!   `1 - delta` truly are (Wilson 95 % interval), on plates 30 % either side of the model's.
use std::path::{Path, PathBuf};

use bench::eval::wilson95;
use fe_plant::{BendingPlant, PlantConfig};
use mpc::select::{AnyController, Band, ControllerId, Models};
use mpc::GpEnhanced;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The main job's control model, trained on the committed data.
fn control_gp() -> (bench::data::Data, GpEnhanced) {
    let data = bench::data::load(&root().join("data/triplets.csv")).unwrap();
    let gp = bench::control::train_gp(
        &data.samples(),
        data.c,
        GpEnhanced::DEFAULT_RESTARTS,
        GpEnhanced::DEFAULT_SEED,
    )
    .unwrap();
    (data, gp)
}

#[test]
fn gp_95_percent_intervals_cover_held_out_fe_bends() {
    let (data, gp) = control_gp();
    // 1000 held-out bends of the same plan and plant, another seed: new webbings.
    let cfg = datagen::GenerateConfig {
        samples: 1000,
        seed: 77,
        threads: 1,
        plant: data.plant,
        ..Default::default()
    };
    let held = datagen::generate::run(&cfg, None, datagen::generate::Progress::Quiet).unwrap();
    assert!(held.rows.len() >= 990, "{} rows", held.rows.len());
    // The calibration: each committed sequence predicted without its own other bends.
    let seqs: Vec<usize> = data.rows.iter().map(|r| r.seq).collect();
    let scale = gp.calibration_scale(0.95, &seqs).unwrap();
    let cover = |scale: f64| {
        let inside = held
            .rows
            .iter()
            .filter(|r| {
                let h = GpEnhanced::default_history(r.x_k);
                let (lo, hi) = gp.interval_at(r.x_k, r.u_k, h, 0.95, scale).unwrap();
                (lo..=hi).contains(&r.x_next)
            })
            .count();
        inside as f64 / held.rows.len() as f64
    };
    let (raw, calibrated) = (cover(1.0), cover(scale));
    println!(
        "GP 95 % intervals on {} held-out FE bends: Gaussian {:.1} %, calibrated (scale {scale:.3}) {:.1} %",
        held.rows.len(),
        100.0 * raw,
        100.0 * calibrated
    );
    // The Gaussian intervals of a stationary, homoscedastic GP are too narrow on re-bends
    // inside the loaded range (whose residual depends on the history the inputs [x, u] do
    // not hold) and too wide on first bends: the calibration widens them to the spread the
    // training sequences show when each is left out, and must cover the stated 95 % within
    // [90, 98] %.
    assert!(
        scale > 1.0,
        "the committed GP's intervals are too narrow: {scale}"
    );
    assert!(calibrated > raw);
    assert!(
        (0.90..=0.98).contains(&calibrated),
        "calibrated coverage {:.1} % of {} held-out bends is outside [90, 98] %",
        100.0 * calibrated,
        held.rows.len()
    );
}

/// The chance controllers whose stated risk is checked: the GP-based ones. Gardiner's model
/// overestimates the pivot gripper's springback, so `gardiner-chance` states far less risk than
/// it takes (measured with this test's loop: 951 of 2,831 bends stated at 0.5-2 % overbent;
/// the README's evaluation has it at 33 % overbent): a known limit of that baseline, not a
/// guarantee it makes good.
const RELIABLE: [&str; 3] = ["gp-chance", "gp-chance-online", "gph-chance"];

/// Every bend of `runs` webbings bent by `id` to targets in [10, 30] deg: (stated overbend
/// probability, overbent). Each webbing's springback differs from the nominal by the 10 %
/// spread the controller assumes (through the yield stress, to which the springback is
/// proportional to first order), and every angle is measured with the paper's sensor.
fn bends_of(
    id: ControllerId,
    models: &Models,
    plant: PlantConfig,
    runs: usize,
) -> Vec<(f64, bool)> {
    let noise = Normal::new(0.0f64, 0.08f64.to_radians()).unwrap();
    let spread = Normal::new(1.0f64, 0.10).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut bends = Vec::new();
    for _ in 0..runs {
        let target = (10.0 + 20.0 * rand::Rng::random::<f64>(&mut rng)).to_radians();
        let band = Band {
            target,
            tolerance: 0.65f64.to_radians(),
            u_max: 30f64.to_radians(),
            max_bends: 5,
        };
        let mut cfg = plant;
        cfg.material.yield_stress *= spread.sample(&mut rng).clamp(0.6, 1.4);
        let mut plant = BendingPlant::new(cfg).unwrap();
        let mut ctl = AnyController::new(id, models, &band).unwrap();
        let mut xm = noise.sample(&mut rng);
        for _ in 0..band.max_bends {
            if (xm - target).abs() <= band.tolerance {
                break;
            }
            let c = ctl.choose(xm, &band).unwrap();
            if c.u <= 0.0 {
                break;
            }
            let p = c.p_overbend.expect("a chance controller states its risk");
            let x = plant.bend(c.u).unwrap().x_after;
            bends.push((p, x > target + band.tolerance));
            let next = x + noise.sample(&mut rng);
            ctl.observe(xm, c.u, next).unwrap();
            xm = next;
        }
    }
    bends
}

#[test]
fn stated_overbend_probabilities_match_the_fe_plants_frequency() {
    let (data, gp) = control_gp();
    let h = data.histories().unwrap();
    let mut opts = GpEnhanced::default_options(GpEnhanced::DEFAULT_SEED);
    opts.restarts = GpEnhanced::DEFAULT_RESTARTS;
    let g = mpc::Gardiner::new(data.c).unwrap();
    let gph =
        GpEnhanced::train_history(g, &data.samples(), &h, GpEnhanced::history_kernel(), &opts)
            .unwrap();
    let models = Models {
        gp: Some(std::sync::Arc::new(gp.clone())),
        gp_history: Some(std::sync::Arc::new(gph.clone())),
        ..Models::gardiner(g)
    };
    let edges = [0.0, 1e-3, 5e-3, 2e-2, 1.0 + 1e-12];
    let mut failed = Vec::new();
    for name in RELIABLE {
        let bends = bends_of(name.parse().unwrap(), &models, data.plant, 3000);
        println!("{name}: stated p_overbend bin | bends | mean stated | observed | Wilson 95 %");
        let mut checked = 0;
        for w in edges.windows(2) {
            let bin: Vec<_> = bends.iter().filter(|b| b.0 >= w[0] && b.0 < w[1]).collect();
            let n = bin.len();
            if n == 0 {
                continue;
            }
            let k = bin.iter().filter(|b| b.1).count();
            let stated = bin.iter().map(|b| b.0).sum::<f64>() / n as f64;
            let ci = wilson95(k, n);
            println!(
                "  [{:.3}, {:.3}) | {n} | {stated:.4} | {k} ({:.4}) | [{:.4}, {:.4}]",
                w[0],
                w[1],
                k as f64 / n as f64,
                ci[0],
                ci[1]
            );
            // A bin of fewer than 100 bends says little either way.
            if n >= 100 {
                checked += 1;
                if !(ci[0]..=ci[1]).contains(&stated) {
                    failed.push(format!(
                        "{name}: bin [{}, {}): stated {stated:.4}, observed {k} of {n} \
                         (Wilson 95 % [{:.4}, {:.4}])",
                        w[0], w[1], ci[0], ci[1]
                    ));
                }
            }
        }
        assert!(
            checked >= 2,
            "{name}: only {checked} bins with 100 bends or more"
        );
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}

/// The stopping test's guarantee on the FE plant: of the webbings a chance controller
/// declares in the band, at least `1 - delta` truly are (within the Wilson interval). The
/// plates are drawn well outside what the model assumes (yield stress 0.7-1.3 times the
/// nominal), because the test's posterior uses the measurements alone.
#[test]
fn a_webbing_declared_in_the_band_is_in_it_at_the_stated_rate() {
    let (data, gp) = control_gp();
    let models = Models::of(gp);
    let id: ControllerId = "gp-chance".parse().unwrap();
    let delta = mpc::ChanceSettings::default().delta;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2027);
    let (mut declared, mut inside, mut measures) = (0usize, 0usize, 0usize);
    let runs: u64 = 600;
    for r in 0..runs {
        let target = (5.0 + 25.0 * rand::Rng::random::<f64>(&mut rng)).to_radians();
        let band = Band {
            target,
            tolerance: 0.65f64.to_radians(),
            u_max: 30f64.to_radians(),
            max_bends: 5,
        };
        let mut cfg = data.plant;
        cfg.material.yield_stress *= 0.7 + 0.6 * rand::Rng::random::<f64>(&mut rng);
        let mut plant = bench::control::FePlant::new(cfg).unwrap();
        let mut session = mpc::Session::open(id, &models, band, 0.0).unwrap();
        assert!(session.confirm().is_some(), "the chance ids confirm");
        let mut sensor = mpc::Sensor::new(0.08f64.to_radians(), 9000 + r).unwrap();
        let t = mpc::simulate(&mut session, &mut plant, 0.0, &mut sensor).unwrap();
        measures += session.measures();
        if t.end == mpc::End::Done(mpc::DoneReason::InBand) {
            declared += 1;
            inside += usize::from((t.final_state() - target).abs() <= band.tolerance);
        }
    }
    let ci = wilson95(inside, declared);
    println!(
        "declared in band: {declared} of {runs}; truly inside {inside} (Wilson 95 % \
         [{:.4}, {:.4}]); measure decisions {measures}",
        ci[0], ci[1]
    );
    assert!(declared as u64 >= runs / 2, "{declared} of {runs} declared");
    assert!(
        ci[1] >= 1.0 - delta,
        "{inside} of {declared} declared webbings inside: below 1 - delta = {}",
        1.0 - delta
    );
    assert!(measures > 0, "some webbings needed another measurement");
}

/// Random lots of `plant`'s grade (`fe_plant::Grade::range`: Al 6061-T6 yield 240-312 MPa,
/// CP titanium grade 2 275-450 MPa; modulus +-2 %, sheet +-5 %) and seeded targets 5-30 deg.
fn grade_lots(plant: &PlantConfig, n: usize, seed: u64) -> Vec<(PlantConfig, f64)> {
    let lots = format!("random:{n}")
        .parse::<plate::webbing::Batch>()
        .unwrap()
        .plants(plant, seed)
        .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    lots.into_iter()
        .map(|p| {
            (
                p,
                (5.0 + 25.0 * rand::Rng::random::<f64>(&mut rng)).to_radians(),
            )
        })
        .collect()
}

/// The committed plate (Al 6061-T6) and a titanium grade 2 plate, each with the control
/// model trained on its own dataset (datagen's default plan, the committed data's seed).
fn graded_plants() -> Vec<(&'static str, PlantConfig, Models)> {
    let (data, gp) = control_gp();
    let ti = PlantConfig::default().with_grade(fe_plant::Grade::TiGrade2);
    let cfg = datagen::GenerateConfig {
        plant: ti,
        threads: 1,
        ..Default::default()
    };
    let rows = datagen::generate::run(&cfg, None, datagen::generate::Progress::Quiet)
        .unwrap()
        .rows;
    let samples = bench::data::samples_of(&rows);
    let ti_gp = bench::control::train_gp(
        &samples,
        ti.gardiner_c(),
        GpEnhanced::DEFAULT_RESTARTS,
        GpEnhanced::DEFAULT_SEED,
    )
    .unwrap();
    vec![
        ("al6061", data.plant, Models::of(gp)),
        ("ti-grade2", ti, Models::of(ti_gp)),
    ]
}

/// The chance controllers' risk with `plant`'s grade spread.
fn graded_spec(plant: &PlantConfig, id: &str) -> mpc::ControllerSpec {
    mpc::Risk::default()
        .resolve(plant.springback_spread())
        .spec(id.parse().unwrap())
        .unwrap()
}

fn band_of(target: f64) -> Band {
    Band {
        target,
        tolerance: 0.65f64.to_radians(),
        u_max: 30f64.to_radians(),
        max_bends: 5,
    }
}

/// The first bend of a lot the controller knows only by its grade: with the prior batch
/// spread of the grade's specified ranges, the first bend overbends at most `epsilon` of the
/// time (the Wilson interval of the FE plant's frequency reaches down to `epsilon`), and the
/// bends' stated probabilities are at most `epsilon`.
#[test]
fn the_first_bend_of_an_unknown_lot_of_the_grade_overbends_at_most_epsilon() {
    for (grade, plant, models) in graded_plants() {
        let spec = graded_spec(&plant, "gp-chance");
        let eps = spec.chance.epsilon;
        let (mut over, mut stated) = (0usize, 0.0f64);
        let lots = grade_lots(&plant, 400, 31);
        for (i, (cfg, target)) in lots.iter().enumerate() {
            let band = band_of(*target);
            let mut ctl = AnyController::new(spec, &models, &band).unwrap();
            let mut sensor = mpc::Sensor::new(0.08f64.to_radians(), 500 + i as u64).unwrap();
            let c = mpc::Policy::choose(&mut ctl, sensor.measure(0.0), &band).unwrap();
            let p = c.p_overbend.unwrap();
            assert!(p <= eps + 1e-12, "{grade}: stated {p}");
            stated += p;
            let mut plant = BendingPlant::new(*cfg).unwrap();
            plant.bend(c.u).unwrap();
            over += usize::from(plant.angle() > target + band.tolerance);
        }
        let ci = wilson95(over, lots.len());
        println!(
            "{grade} (batch spread {:.2} %): first bends of {} lots, {over} overbent (Wilson \
             95 % [{:.4}, {:.4}]); mean stated probability {:.4}",
            100.0 * spec.chance.batch_rel_sd,
            lots.len(),
            ci[0],
            ci[1],
            stated / lots.len() as f64
        );
        assert!(
            ci[0] <= eps,
            "{grade}: {over} of {} first bends overbent",
            lots.len()
        );
    }
}

/// A policy that bends `fraction` of its rule's first choice (a probe that measures the lot),
/// then leaves every decision to the rule, which observes the probe as any bend.
struct Probe {
    rule: AnyController,
    fraction: f64,
    probed: bool,
}

impl mpc::Policy for Probe {
    fn choose(&mut self, xm: f64, band: &Band) -> Result<mpc::Choice, mpc::MpcError> {
        let c = self.rule.choose(xm, band)?;
        if self.probed {
            return Ok(c);
        }
        self.probed = true;
        Ok(mpc::Choice {
            u: self.fraction * c.u,
            predicted: f64::NAN,
            predicted_sd: None,
            p_overbend: None,
            status: None,
        })
    }
    fn observe(&mut self, xm: f64, u: f64, xm_next: f64) -> Result<(), mpc::MpcError> {
        self.rule.observe(xm, u, xm_next)
    }
}

/// Why the chance controllers never probe: on lots of the grade, a first bend that only
/// measures the lot (a fraction of the cautious full bend the controller picks) costs more
/// bends on average than the cautious bend, which measures the lot as well (its springback
/// is as sensitive to the yield stress: the fully plastic springback is `3 S L / (E t)`) and
/// ends nearer the band. Each lot is bent both ways with the same sensor stream.
#[test]
fn a_probe_first_bend_costs_bends_on_an_unknown_lot() {
    for (grade, plant, models) in graded_plants() {
        for id in ["gp-chance", "gp-chance-online"] {
            let spec = graded_spec(&plant, id);
            let lots = grade_lots(&plant, 60, 77);
            let bends = |fraction: Option<f64>| -> (f64, usize) {
                let (mut total, mut over) = (0usize, 0usize);
                for (i, (cfg, target)) in lots.iter().enumerate() {
                    let band = band_of(*target);
                    let rule = AnyController::new(spec, &models, &band).unwrap();
                    let mut plant = bench::control::FePlant::new(*cfg).unwrap();
                    let mut sensor =
                        mpc::Sensor::new(0.08f64.to_radians(), 700 + i as u64).unwrap();
                    let t = match fraction {
                        None => {
                            let mut s = mpc::Session::new(rule, band, 1.0)
                                .unwrap()
                                .with_confirm(spec.chance.confirm())
                                .unwrap();
                            mpc::simulate(&mut s, &mut plant, 0.0, &mut sensor).unwrap()
                        }
                        Some(fraction) => {
                            let probe = Probe {
                                rule,
                                fraction,
                                probed: false,
                            };
                            let mut s = mpc::Session::new(probe, band, 1.0)
                                .unwrap()
                                .with_confirm(spec.chance.confirm())
                                .unwrap();
                            mpc::simulate(&mut s, &mut plant, 0.0, &mut sensor).unwrap()
                        }
                    };
                    total += t.inputs.iter().filter(|u| **u != 0.0).count();
                    over += usize::from(t.final_state() > target + band.tolerance);
                }
                (total as f64 / lots.len() as f64, over)
            };
            let (full, full_over) = bends(None);
            for fraction in [0.3, 0.6, 0.85] {
                let (probed, probed_over) = bends(Some(fraction));
                println!(
                    "{grade} {id}: cautious first bend {full:.3} bends ({full_over} overbent); \
                     probe of {fraction} of it {probed:.3} ({probed_over} overbent)"
                );
                assert!(
                    full <= probed,
                    "{grade} {id}: a probe of {fraction} saves bends: {probed:.3} < {full:.3}"
                );
            }
        }
    }
}
