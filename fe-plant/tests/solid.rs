//! The CalculiX solid plant against closed forms, its own path independence, the beam plant,
//! and bad input. Needs `ccx` (Debian `calculix-ccx`; `scripts/test` installs it): without it
//! these tests fail and say so, they never pass vacuously.

use fe_plant::analytic::gardiner;
use fe_plant::{
    BendingPlant, FeError, GripperMode, Hardening, PlantConfig, SolidMesh, SolidPlant,
    SolidSettings,
};
use rand::{Rng, SeedableRng};

/// Fails (never skips) where CalculiX's `ccx` is missing, saying how to get it.
fn require_ccx() {
    let found = std::process::Command::new("ccx").arg("-v").output().is_ok();
    assert!(
        found,
        "no `ccx` on the PATH: install Debian's calculix-ccx (apt-get install calculix-ccx), \
         or run scripts/test, which installs it"
    );
}

/// The coarse mesh (12 x 1 x 2): a bend in about a second, 3.5 % of springback off the
/// converged mesh, so it serves the checks that do not depend on the mesh.
fn coarse() -> SolidSettings {
    SolidSettings {
        mesh: SolidMesh {
            length: 12,
            half_width: 1,
            thickness: 2,
        },
        ..SolidSettings::default()
    }
}

fn deg(x: f64) -> f64 {
    x.to_radians()
}

#[test]
fn elastic_bend_springs_back_fully_with_the_stiffness_between_beam_and_plate() {
    require_ccx();
    let cfg = PlantConfig::default().free();
    let mut p = SolidPlant::new(cfg, coarse()).unwrap();
    // 1 deg is below first yield, 2c = 2.75 deg.
    let u = deg(1.0);
    assert!(u < 2.0 * cfg.gardiner_c());
    let o = p.bend(u).unwrap();
    assert!(
        o.x_after.abs() < 1e-6,
        "an elastic bend left {} rad",
        o.x_after
    );
    let m = &cfg.material;
    let b = 2.5e-3;
    let ei = m.youngs_modulus * b * cfg.thickness.powi(3) / 12.0;
    let ratio = o.reaction.moment / (ei * u / cfg.length);
    // A narrow strip bends with E (anticlastic curvature free) and a wide plate with
    // E / (1 - nu^2); the clamp, which holds the section's Poisson contraction, puts the strip
    // between the two and, for b / t = 2.5, near the beam.
    let plate = 1.0 / (1.0 - m.poisson * m.poisson);
    assert!(
        ratio > 1.0 && ratio < 1.05 && ratio < plate,
        "M / (E I theta / L) = {ratio}"
    );
    // The gripper's net work over an elastic cycle vanishes (to the trapezoid's error).
    let stored = 0.5 * o.reaction.moment * u;
    assert!(o.plastic_work.abs() < 1e-4 * stored, "{} J", o.plastic_work);
}

#[test]
fn pure_moment_springback_is_gardiners_within_one_percent() {
    require_ccx();
    // A narrow strip under a pure moment is Gardiner's uniaxial bending (its assumptions
    // hold but for the 3-D stress state at the clamp). 24 x 2 x 4: under a pure moment the
    // thickness divisions beyond 4 change the springback by 0.2 % (the README's table).
    let cfg = PlantConfig::default().free();
    let settings = SolidSettings {
        mesh: SolidMesh {
            length: 24,
            half_width: 2,
            thickness: 4,
        },
        ..SolidSettings::default()
    };
    let mut p = SolidPlant::new(cfg, settings).unwrap();
    let u = deg(20.0);
    let o = p.bend(u).unwrap();
    let g = u - gardiner(u, cfg.gardiner_c());
    let sb = o.springback();
    assert!(
        ((sb - g) / g).abs() < 0.01,
        "springback {} deg, Gardiner {} deg",
        sb.to_degrees(),
        g.to_degrees()
    );
    assert!(o.fully_plastic_at.is_none());
    assert!(o.increments >= 14 && o.iterations >= o.increments);
}

#[test]
fn a_pure_moment_rebend_is_a_virgin_bend_to_the_same_loaded_angle() {
    require_ccx();
    // Under a pure moment the released state depends only on the largest curvature: a
    // re-bend past it replays the history (here through the replayed first bend and its
    // recorded release) and lands where a single bend to the same loaded angle lands.
    let cfg = PlantConfig::default().free();
    let mut twice = SolidPlant::new(cfg, coarse()).unwrap();
    twice.bend(deg(10.0)).unwrap();
    let second = twice.bend(deg(8.0)).unwrap();
    assert_eq!(twice.bends(), 2);
    let mut once = SolidPlant::new(cfg, coarse()).unwrap();
    let single = once.bend(second.loaded_angle).unwrap();
    let diff = (second.x_after - single.x_after).abs();
    assert!(diff < deg(1e-4), "{} deg apart", diff.to_degrees());
    // A re-bend below the largest loaded angle is elastic: it returns to where it started.
    let before = twice.angle();
    let small = twice.bend(deg(1.0)).unwrap();
    assert!(
        (small.x_after - before).abs() < deg(1e-4),
        "{} -> {} deg",
        before.to_degrees(),
        small.x_after.to_degrees()
    );
}

#[test]
fn the_pivot_gripper_turns_the_face_on_its_circle_and_regrips_at_the_released_pose() {
    require_ccx();
    let cfg = PlantConfig::default();
    let GripperMode::Pivot { distance } = cfg.gripper else {
        panic!("the default gripper is the pivot");
    };
    let mut p = SolidPlant::new(cfg, coarse()).unwrap();
    for u in [10.0, 8.0, -5.0] {
        let start = p.end_pose();
        let pivot = start.behind(distance);
        let o = p.bend(deg(u)).unwrap();
        for q in o.path.iter().filter(|q| q.loading) {
            let r = (q.end.x - pivot.0).hypot(q.end.y - pivot.1);
            assert!((r - distance).abs() < 1e-8, "{r} m from the pivot");
        }
        // The loaded face is where the commanded rotation about the pivot puts it.
        let (s, c) = deg(u).sin_cos();
        let (rx, ry) = (start.x - pivot.0, start.y - pivot.1);
        let want = (pivot.0 + c * rx - s * ry, pivot.1 + s * rx + c * ry);
        let miss = (o.loaded_end.x - want.0).hypot(o.loaded_end.y - want.1);
        assert!(miss < 1e-8, "loaded face {miss} m off its commanded place");
        // The springback is against the bend, and smaller than it.
        assert!(o.springback() * u > 0.0 && o.springback().abs() < deg(u.abs()));
        // Turning about a fixed pivot compresses the chord when the bend adds curvature and
        // stretches it when it takes curvature away (the beam plant's reactions have the same
        // signs: -101, -144, +112 N on this sequence).
        let (sn, cs) = o.loaded_end.theta.sin_cos();
        let along = o.reaction.fx * cs + o.reaction.fy * sn;
        assert!(along * u < 0.0, "axial reaction {along} N after {u} deg");
    }
    assert_eq!(p.bends(), 3);
}

#[test]
fn the_hardening_laws_shift_a_reverse_bend_as_in_the_beam() {
    require_ccx();
    // After +20 deg, a -10 deg reverse bend: the Bauschinger effect (kinematic hardening)
    // yields the reverse bend earlier, so it ends lower than with isotropic hardening, and
    // mixed hardening (half each) in between. The solid and the beam model the same laws in
    // different stress states (3-D against uniaxial): each shift from isotropic agrees within
    // 20 % (the coarse mesh gives 7 %).
    let ends = |solid: bool| -> Vec<f64> {
        [Hardening::Isotropic, Hardening::Mixed, Hardening::Kinematic]
            .into_iter()
            .map(|h| {
                let mut cfg = PlantConfig::default().free();
                cfg.material.hardening_modulus = 2000e6;
                cfg.material.hardening = h;
                if solid {
                    let mut p = SolidPlant::new(cfg, coarse()).unwrap();
                    p.bend(deg(20.0)).unwrap();
                    p.bend(deg(-10.0)).unwrap().x_after
                } else {
                    let mut p = BendingPlant::new(cfg).unwrap();
                    p.bend(deg(20.0)).unwrap();
                    p.bend(deg(-10.0)).unwrap().x_after
                }
            })
            .collect()
    };
    let (s, b) = (ends(true), ends(false));
    assert!(s[0] > s[1] && s[1] > s[2], "solid iso/mixed/kin ends {s:?}");
    assert!(
        s[0] - s[2] > deg(0.3),
        "Bauschinger shift {} deg",
        (s[0] - s[2]).to_degrees()
    );
    for k in [1, 2] {
        let (ds, db) = (s[0] - s[k], b[0] - b[k]);
        assert!(
            ((ds - db) / db).abs() < 0.2,
            "law {k}: solid {} deg, beam {} deg",
            ds.to_degrees(),
            db.to_degrees()
        );
    }
}

#[test]
fn a_seeded_sweep_of_plants_and_inputs_gives_checked_bends_or_errors() {
    require_ccx();
    // Random webbings (grade, thickness, length, gripper) and two random bends each over
    // the legal range: every result passed the plant's checks (a bend that breaks one is an
    // error, never a number), so here the outcomes are checked once more from outside.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    let mut bent = 0;
    for case in 0..5 {
        let mut cfg = PlantConfig::default();
        let grades = fe_plant::Grade::ALL;
        cfg = cfg.with_grade(grades[rng.random_range(0..grades.len())]);
        cfg.thickness = rng.random_range(0.6e-3..1.2e-3);
        cfg.length = rng.random_range(4e-3..8e-3);
        cfg.gripper = if rng.random_bool(0.5) {
            GripperMode::Free
        } else {
            GripperMode::Pivot {
                distance: 0.5 * cfg.length,
            }
        };
        let mut p = SolidPlant::new(cfg, coarse()).unwrap();
        for _ in 0..2 {
            let u = deg(rng.random_range(-30.0..30.0));
            let x0 = p.angle();
            match p.bend(u) {
                Ok(o) => {
                    assert!(o.x_after.is_finite() && o.reaction.moment.is_finite());
                    let (lo, hi) = if u > 0.0 { (x0, x0 + u) } else { (x0 + u, x0) };
                    let tol = 1e-6 + 5e-3 * u.abs();
                    assert!(
                        o.x_after >= lo - tol && o.x_after <= hi + tol,
                        "case {case}: {cfg:?} u {} deg from {} deg gave {} deg",
                        u.to_degrees(),
                        x0.to_degrees(),
                        o.x_after.to_degrees()
                    );
                    assert_eq!(p.angle(), o.x_after);
                    bent += 1;
                }
                Err(e) => {
                    // An error leaves the plant as it was.
                    assert_eq!(p.angle(), x0, "case {case}: {e}");
                }
            }
        }
    }
    // The sweep checks bends, not only refusals.
    assert!(bent >= 5, "only {bent} of 10 bends succeeded");
}

#[test]
fn a_clone_bends_without_touching_the_original() {
    require_ccx();
    let mut p = SolidPlant::new(PlantConfig::default().free(), coarse()).unwrap();
    p.bend(deg(12.0)).unwrap();
    let mut q = p.clone();
    q.bend(deg(5.0)).unwrap();
    assert_eq!(p.bends(), 1);
    assert_eq!(q.bends(), 2);
    assert!(q.angle() > p.angle());
    // A zero input changes nothing and runs nothing.
    let o = p.bend(0.0).unwrap();
    assert_eq!(o.x_after, p.angle());
    assert_eq!(p.bends(), 1);
}

#[test]
fn bad_settings_and_inputs_are_refused_with_their_field() {
    let err = |r: Result<SolidPlant, FeError>| r.expect_err("must be refused").to_string();
    let mut s = coarse();
    s.mesh.length = 0;
    assert!(err(SolidPlant::new(PlantConfig::default(), s)).contains("solid.mesh.length"));
    let mut s = coarse();
    s.threads = 0;
    assert!(err(SolidPlant::new(PlantConfig::default(), s)).contains("solid.threads"));
    let mut s = coarse();
    s.ccx = "/nonexistent/ccx".into();
    let e = err(SolidPlant::new(PlantConfig::default(), s));
    assert!(
        e.contains("calculix-ccx") && e.contains("/nonexistent/ccx"),
        "{e}"
    );
    let cfg = PlantConfig {
        thickness: -1.0,
        ..PlantConfig::default()
    };
    assert!(err(SolidPlant::new(cfg, coarse())).contains("thickness"));
    assert!("24x2".parse::<SolidMesh>().is_err());
    assert!("24x2xq".parse::<SolidMesh>().is_err());
    assert_eq!(
        "12X1x2".parse::<SolidMesh>().unwrap(),
        SolidMesh {
            length: 12,
            half_width: 1,
            thickness: 2
        }
    );
    require_ccx();
    let mut p = SolidPlant::new(PlantConfig::default(), coarse()).unwrap();
    assert!(matches!(p.bend(f64::NAN), Err(FeError::InvalidInput(_))));
    assert_eq!(p.bends(), 0);
}

#[cfg(unix)]
#[test]
fn a_failing_solver_is_an_error_naming_the_phase_and_the_plant_keeps_its_state() {
    use std::os::unix::fs::PermissionsExt;
    // A stand-in for ccx that reports a version, then fails every run the way CalculiX
    // reports a diverged increment (on stdout, with exit code 0).
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("springback-fake-ccx-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fake = dir.join("ccx");
    std::fs::write(
        &fake,
        "#!/bin/sh\nif [ \"$1\" = -v ]; then echo 'This is Version 2.20'; exit 201; fi\n\
         printf 'SUMMARY OF JOB INFORMATION\\n     1          1     1     3  0.100000E+00  \
         0.100000E+00  0.100000E+00\\n' > job.sta\necho ' *ERROR: too many cutbacks'\n",
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let settings = SolidSettings {
        ccx: fake.to_string_lossy().into_owned(),
        work_dir: Some(dir.clone()),
        ..coarse()
    };
    let mut p = SolidPlant::new(PlantConfig::default(), settings).unwrap();
    let e = p.bend(deg(10.0)).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, FeError::Solid { .. }), "{e:?}");
    assert!(
        text.contains("loading phase of bend 1") && text.contains("0.100 of the step"),
        "{text}"
    );
    assert!(text.contains("too many cutbacks"), "{text}");
    assert_eq!((p.bends(), p.angle()), (0, 0.0));
    // The failed run's folder is kept for a look, and named.
    let kept = text
        .rsplit("kept in ")
        .next()
        .unwrap()
        .trim_end_matches(')');
    assert!(
        std::path::Path::new(kept).join("job.inp").exists(),
        "{kept}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn a_solver_past_its_time_limit_is_stopped_and_the_bend_fails() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("springback-slow-ccx-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fake = dir.join("ccx");
    std::fs::write(
        &fake,
        "#!/bin/sh\nif [ \"$1\" = -v ]; then echo 'This is Version 2.20'; exit 201; fi\nexec sleep 30\n",
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let settings = SolidSettings {
        ccx: fake.to_string_lossy().into_owned(),
        work_dir: Some(dir.clone()),
        timeout_s: 0.5,
        ..coarse()
    };
    let mut p = SolidPlant::new(PlantConfig::default(), settings).unwrap();
    let t = std::time::Instant::now();
    let e = p.bend(deg(10.0)).unwrap_err().to_string();
    assert!(
        t.elapsed().as_secs_f64() < 10.0,
        "not stopped: {:?}",
        t.elapsed()
    );
    assert!(
        e.contains("time limit") && e.contains("solid.timeout_s"),
        "{e}"
    );
    assert_eq!(p.bends(), 0);
    let mut s = coarse();
    s.timeout_s = f64::NAN;
    assert!(SolidPlant::new(PlantConfig::default(), s)
        .unwrap_err()
        .to_string()
        .contains("solid.timeout_s"));
    let _ = std::fs::remove_dir_all(&dir);
}
