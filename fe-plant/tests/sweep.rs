//! The randomised physics sweep: seeded configurations over the whole legal range a user can
//! ask for (E 40-210 GPa, nu 0.25-0.40, S 100-1100 MPa, L/t 2-20, b/t 1-5, pivot d/L 0.1-1,
//! both grippers and sections), each bent through 1 to 6 bends of up to 40 deg, a quarter of the
//! later ones reversed; the mesh follows the default density (`config::elements_for`). The
//! in-plane sweep bends the same webbings about their thickness axis (`L/b` 1.5-20).
//!
//! Every bend either fails with a clear error (the loaded angle is beyond the fiber resolution,
//! with the fiber count that would do; or no convergence, with phase, increment and residual;
//! the plant keeps its state either way), or passes an independent re-check of the physical
//! invariants (released angle within `[x_k, x_k + u]` up to the stated pivot-mode drift, finite)
//! and is compared with a run refined 2x in elements and fibers:
//!
//! * `free` gripper (uniform moment; the mesh only resolves the geometry): within
//!   [`FREE_REL`] of the springback accumulated over the sequence plus [`REFINED_ABS`], on
//!   every bend;
//! * `pivot` gripper: the plastic hinges sit where the moment peaks, which an element end must
//!   resolve, and away from the default webbing (d/L = 0.5, L/t = 6) the springback still moves
//!   with the mesh by several percent (a stated limit; `--verify-mesh-pct` makes the plant say
//!   so per bend). Asserted are what the mechanics does guarantee: no bend is grossly off its
//!   refined run ([`PIVOT_MAX_REL`] of the accumulated springback; the 1000-case sweep's worst
//!   is 45 %), and the typical bend is converged (the median over a seed's bends within
//!   [`PIVOT_MEDIAN_REL`]; measured 0.01-1.2 % per CI seed, 0.37 % over 1000 cases). The
//!   default webbing's own convergence is asserted in `plant_truth.rs`.
//!
//! Cases run on every core, with the same tally on any thread count (they are drawn first and
//! their tallies merged in order). CI runs [`CASES_CI`] cases per test (four tests);
//! `cargo test --release -p fe-plant --test sweep -- --ignored --nocapture` runs [`CASES_FULL`]
//! and prints the tally.
mod common;
use common::*;
use fe_plant::{BendMode, FeError, GripperMode, Material, PlantConfig, SectionKind, WidthProfile};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CASES_CI: usize = 12;
const CASES_FULL: usize = 1000;
/// Free mode: relative tolerance on the accumulated springback (measured: at most 0.2 %).
const FREE_REL: f64 = 0.005;
/// Pivot mode: the largest distance of one bend to its refined run, relative to the
/// accumulated springback.
const PIVOT_MAX_REL: f64 = 0.5;
/// Pivot mode: the largest median (over one seed's compared bends) of that distance.
const PIVOT_MEDIAN_REL: f64 = 0.02;
/// Absolute part of the refined-run tolerance [rad].
const REFINED_ABS: f64 = 0.01 * std::f64::consts::PI / 180.0;

/// One drawn case: a configuration and its bend sequence (radians).
#[derive(Debug, Clone)]
struct Case {
    cfg: PlantConfig,
    bends: Vec<f64>,
}

fn draw(rng: &mut ChaCha8Rng) -> Case {
    let thickness = 1e-3;
    let length = thickness * rng.random_range(2.0..20.0);
    let width = thickness * rng.random_range(1.0..5.0);
    let material = Material {
        youngs_modulus: rng.random_range(40e9..210e9),
        poisson: rng.random_range(0.25..0.40),
        yield_stress: rng.random_range(100e6..1100e6),
        ..Material::AL6061
    };
    let section = if rng.random_bool(0.5) {
        SectionKind::Uniaxial
    } else {
        SectionKind::PlaneStrain
    };
    let gripper = if rng.random_bool(0.5) {
        GripperMode::Free
    } else {
        GripperMode::Pivot {
            distance: length * rng.random_range(0.1..1.0),
        }
    };
    let cfg = PlantConfig {
        material,
        section,
        length,
        thickness,
        elements: fe_plant::config::elements_for(length, thickness),
        width: WidthProfile::Uniform { width },
        gripper,
        ..PlantConfig::default()
    };
    let n = rng.random_range(1..=6);
    let bends = (0..n)
        .map(|i| {
            let mag = rng.random_range(0.5..40.0f64).to_radians();
            if i > 0 && rng.random_bool(0.25) {
                -mag
            } else {
                mag
            }
        })
        .collect();
    Case { cfg, bends }
}

#[derive(Debug, Default)]
struct Tally {
    bends: usize,
    compared: usize,
    beyond_resolution: usize,
    no_convergence: usize,
    /// Bends that passed the checks while the refined run failed (nothing to compare with).
    unverified: usize,
    /// Largest free-mode distance to the refined run, relative to the accumulated springback.
    free_worst: f64,
    /// Pivot-mode distances to the refined run, relative to the accumulated springback.
    pivot: Vec<f64>,
}

impl Tally {
    /// Adds `other`'s counts (cases are merged in their drawing order, so the tally does not
    /// depend on how many threads ran them).
    fn merge(&mut self, other: Tally) {
        self.bends += other.bends;
        self.compared += other.compared;
        self.beyond_resolution += other.beyond_resolution;
        self.no_convergence += other.no_convergence;
        self.unverified += other.unverified;
        self.free_worst = self.free_worst.max(other.free_worst);
        self.pivot.extend(other.pivot);
    }

    fn pivot_quantile(&self, q: f64) -> f64 {
        let mut v = self.pivot.clone();
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    }
}

/// Runs one case on the default and the refined mesh; panics on any wrong answer.
fn run_case(id: usize, case: &Case, tally: &mut Tally) {
    let mut coarse = plant(case.cfg);
    let mut fine_cfg = case.cfg;
    fine_cfg.elements = (2 * fine_cfg.elements).min(fe_plant::config::MAX_ELEMENTS);
    fine_cfg.fibers *= 2;
    let mut fine = plant(fine_cfg);
    let free = case.cfg.gripper == GripperMode::Free;
    let mut sb_sum = 0.0;
    for (k, &u) in case.bends.iter().enumerate() {
        tally.bends += 1;
        let x0 = coarse.angle();
        let out = match coarse.bend(u) {
            Ok(out) => out,
            Err(FeError::BeyondResolution { needed, fibers, .. }) => {
                assert!(needed > fibers, "case {id}: {needed} fibers asked for");
                assert_eq!(coarse.angle(), x0, "case {id}: state kept");
                tally.beyond_resolution += 1;
                return;
            }
            Err(e @ FeError::NoConvergence { .. }) => {
                assert_eq!(coarse.angle(), x0, "case {id}: state kept");
                assert!(e.to_string().contains("increment"), "{e}");
                tally.no_convergence += 1;
                return;
            }
            Err(e) => panic!("case {id} bend {k}: {e}\n{case:?}"),
        };
        // The plant checked the range; check it again from outside, independently.
        let (lo, hi) = if u > 0.0 { (x0, x0 + u) } else { (x0 + u, x0) };
        let slack = 5e-3 * u.abs() + 1e-7;
        assert!(
            out.x_after >= lo - slack && out.x_after <= hi + slack && out.x_after.is_finite(),
            "case {id} bend {k}: released {} outside [{lo}, {hi}]\n{case:?}",
            out.x_after
        );
        let Ok(reference) = fine.bend(u) else {
            tally.unverified += 1;
            return;
        };
        tally.compared += 1;
        sb_sum += out.springback().abs().max(reference.springback().abs());
        let diff = (out.x_after - reference.x_after).abs();
        let rel = (diff - REFINED_ABS).max(0.0) / sb_sum.max(f64::MIN_POSITIVE);
        if free {
            tally.free_worst = tally.free_worst.max(rel);
            assert!(
                rel <= FREE_REL,
                "case {id} bend {k}: {} vs refined {} deg\n{case:?}",
                out.x_after.to_degrees(),
                reference.x_after.to_degrees(),
            );
        } else {
            assert!(
                rel <= PIVOT_MAX_REL,
                "case {id} bend {k}: pivot {} vs refined {} deg\n{case:?}",
                out.x_after.to_degrees(),
                reference.x_after.to_degrees(),
            );
            tally.pivot.push(rel);
        }
    }
}

/// An in-plane case: the webbing of [`draw`] bent about its thickness axis (the uniaxial
/// section, the width the depth), with `L/b` drawn over 1.5-20 as `L/t` is out of plane and
/// the mesh at the default density in elements per depth.
fn draw_in_plane(rng: &mut ChaCha8Rng) -> Case {
    let mut case = draw(rng);
    let width = case.cfg.width.min();
    let length = width * rng.random_range(1.5..20.0);
    case.cfg.length = length;
    if let GripperMode::Pivot { distance } = &mut case.cfg.gripper {
        *distance = length * rng.random_range(0.1..1.0);
    }
    case.cfg.section = SectionKind::Uniaxial;
    case.cfg.mode = BendMode::InPlane;
    case.cfg.elements = fe_plant::config::elements_for(length, width);
    case
}

/// The first `cases` cases of `seed`, drawn in order (a case's draw does not depend on how
/// the ones before it ran); in plane if `in_plane`.
fn cases(seed: u64, cases: usize, in_plane: bool) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..cases)
        .map(|_| {
            if in_plane {
                draw_in_plane(&mut rng)
            } else {
                draw(&mut rng)
            }
        })
        .collect()
}

/// Runs the first `n` cases of `seed` on rayon's threads (progress on stderr every 50) and
/// merges their tallies in drawing order.
fn sweep(seed: u64, n: usize, in_plane: bool) -> Tally {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let done = AtomicUsize::new(0);
    let tallies: Vec<Tally> = cases(seed, n, in_plane)
        .par_iter()
        .enumerate()
        .map(|(id, case)| {
            let mut t = Tally::default();
            run_case(id, case, &mut t);
            let k = done.fetch_add(1, Ordering::Relaxed) + 1;
            if k.is_multiple_of(50) {
                eprintln!("sweep: {k}/{n} cases");
            }
            t
        })
        .collect();
    let mut tally = Tally::default();
    for t in tallies {
        tally.merge(t);
    }
    tally
}

fn report(what: &str, t: &Tally) {
    println!(
        "{what}: {} bends, {} compared with the refined run, {} beyond the fiber resolution, \
         {} without convergence, {} unverified; free mode worst {:.4}; pivot mode median {:.4}, \
         p90 {:.4}, max {:.4} (of the accumulated springback)",
        t.bends,
        t.compared,
        t.beyond_resolution,
        t.no_convergence,
        t.unverified,
        t.free_worst,
        t.pivot_quantile(0.5),
        t.pivot_quantile(0.9),
        t.pivot_quantile(1.0),
    );
}

fn check(seed: u64) {
    check_mode(seed, false);
}

fn check_mode(seed: u64, in_plane: bool) {
    let t = sweep(seed, CASES_CI, in_plane);
    let mode = if in_plane { "in-plane" } else { "out-of-plane" };
    report(&format!("{mode} seed {seed}"), &t);
    // The sweep must exercise the plant, not only its refusals, in both gripper modes.
    assert!(t.compared >= t.bends / 2, "{t:?}");
    assert!(!t.pivot.is_empty(), "no pivot bend compared: {t:?}");
    assert!(
        t.pivot_quantile(0.5) <= PIVOT_MEDIAN_REL,
        "pivot mode's median distance to the refined run {:.4}: {t:?}",
        t.pivot_quantile(0.5)
    );
}

#[test]
fn sweep_seed_1() {
    check(1);
}

#[test]
fn sweep_seed_2() {
    check(2);
}

#[test]
fn sweep_seed_3() {
    check(3);
}

#[test]
fn sweep_seed_4() {
    check(4);
}

#[test]
fn sweep_in_plane_seed_5() {
    check_mode(5, true);
}

#[test]
fn sweep_in_plane_seed_6() {
    check_mode(6, true);
}

#[test]
#[ignore = "a thousand cases; run with --ignored --nocapture for the README tally"]
fn sweep_full() {
    let start = std::time::Instant::now();
    let t = sweep(2026, CASES_FULL, false);
    report(&format!("{CASES_FULL} cases"), &t);
    let t = sweep(2026, CASES_FULL, true);
    report(&format!("{CASES_FULL} in-plane cases"), &t);
    println!(
        "{:.0} s on {} threads",
        start.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
}
