//! `datagen bend`: output format, physics through the CLI, and bad flags (exit code 2, the
//! flag named on stderr, nothing on stdout).
mod common;
use common::datagen;

#[test]
fn bend_prints_csv_sequence() {
    let (code, stdout, _) = datagen(&["bend", "--u-deg", "10,8,5"]);
    assert_eq!(code, 0);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines[0], "step,x_k_deg,u_k_deg,x_next_deg");
    assert_eq!(lines.len(), 4);
    let rows: Vec<Vec<f64>> = lines[1..]
        .iter()
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], k as f64);
        assert!(
            r[3] > r[1] && r[3] < r[1] + r[2],
            "springs back part way: {r:?}"
        );
        if k > 0 {
            assert_eq!(r[1], rows[k - 1][3], "x_k is the previous x_next");
        }
    }
}

#[test]
fn free_gripper_matches_gardiner_through_cli() {
    let (code, stdout, _) = datagen(&["bend", "--u-deg", "10", "--gripper", "free"]);
    assert_eq!(code, 0);
    let x: f64 = stdout
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(3)
        .unwrap()
        .parse()
        .unwrap();
    let c = 276e6 * 6e-3 / (68.9e9 * 1e-3);
    let a = 10f64.to_radians();
    let g = (4.0 * c * c * c / (a * a) + a - 3.0 * c).to_degrees();
    assert!((x - g).abs() < 0.01 * (10.0 - g), "{x} vs {g}");
}

#[test]
fn bad_flags_exit_2_and_name_the_flag() {
    for (args, flag) in [
        (vec!["--thickness-mm", "-1"], "--thickness-mm"),
        (vec!["--width-mm", "0"], "--width-mm"),
        (vec!["--length-mm", "NaN"], "--length-mm"),
        (vec!["--youngs-gpa", "-3"], "--youngs-gpa"),
        (vec!["--poisson", "0.7"], "--poisson"),
        (vec!["--yield-mpa", "inf"], "--yield-mpa"),
        (vec!["--pivot-mm", "6.5"], "--pivot-mm"),
        (vec!["--gripper", "free", "--pivot-mm", "2"], "--pivot-mm"),
        (vec!["--elements", "0"], "--elements"),
        (vec!["--fibers", "1"], "--fibers"),
        (vec!["--section", "plane"], "--section"),
        (vec!["--gripper", "hand"], "--gripper"),
    ] {
        let mut all = vec!["bend", "--u-deg", "10"];
        all.extend(args.iter());
        let (code, stdout, stderr) = datagen(&all);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(
            stderr.contains(flag),
            "{args:?}: stderr does not name {flag}: {stderr}"
        );
        assert!(stdout.is_empty(), "{args:?}: nothing on stdout");
    }
    // The value is quoted as the user typed it, in the flag's unit, not in SI.
    for (args, quoted) in [
        (
            vec!["--thickness-mm", "-1"],
            "--thickness-mm: -1 is not a positive number of mm",
        ),
        (
            vec!["--yield-mpa", "0"],
            "--yield-mpa: 0 is not a positive number of MPa",
        ),
        (
            vec!["--youngs-gpa", "-3"],
            "--youngs-gpa: -3 is not a positive number of GPa",
        ),
        (
            vec!["--poisson", "0.7"],
            "--poisson: 0.7 is not in (-1, 0.5)",
        ),
    ] {
        let mut all = vec!["bend", "--u-deg", "10"];
        all.extend(args.iter());
        let (_, _, stderr) = datagen(&all);
        assert!(stderr.contains(quoted), "{args:?}: {stderr}");
    }
    for list in ["10,abc", "10,NaN", ""] {
        let (code, stdout, stderr) = datagen(&["bend", "--u-deg", list]);
        assert_eq!(code, 2, "{list}");
        assert!(stderr.contains("--u-deg"), "{stderr}");
        assert!(stdout.is_empty());
    }
}

fn released_deg(args: &[&str]) -> f64 {
    let (code, stdout, stderr) = datagen(args);
    assert_eq!(code, 0, "{stderr}");
    stdout
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(3)
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn geometry_flags_keep_the_mesh_density_and_element_is_selectable() {
    // --length-mm alone scales the mesh with L/t (8 elements per 6 t): the same answer as
    // giving that mesh explicitly, which a fixed 8 elements would not be.
    let auto = released_deg(&["bend", "--u-deg", "20", "--length-mm", "12"]);
    let n = fe_plant::config::elements_for(12e-3, 1e-3).to_string();
    assert_eq!(n, "16");
    let explicit = released_deg(&[
        "bend",
        "--u-deg",
        "20",
        "--length-mm",
        "12",
        "--elements",
        &n,
    ]);
    assert_eq!(auto, explicit);
    let coarse = released_deg(&[
        "bend",
        "--u-deg",
        "20",
        "--length-mm",
        "12",
        "--elements",
        "8",
    ]);
    assert_ne!(auto, coarse);
    // The displacement-based element is there for comparison: at 20 deg on the default
    // webbing it is within 1 % of the springback of the force-based one.
    let fb = released_deg(&["bend", "--u-deg", "20"]);
    let db = released_deg(&["bend", "--u-deg", "20", "--element", "displacement"]);
    assert!((fb - db).abs() < 0.01 * (20.0 - fb), "{fb} vs {db}");
    let (code, _, stderr) = datagen(&["bend", "--u-deg", "20", "--element", "mixed"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--element"), "{stderr}");
}

#[test]
fn material_grades_set_the_constants_and_flags_override_them() {
    // Grade 2 titanium: E 105 GPa, S 275 MPa, so c = S L / (E t) = 0.01571 rad; a free bend
    // follows Gardiner with that c.
    let x = released_deg(&[
        "bend",
        "--u-deg",
        "10",
        "--gripper",
        "free",
        "--material",
        "ti-grade2",
    ]);
    let c = 275e6 * 6e-3 / (105e9 * 1e-3);
    let a = 10f64.to_radians();
    let g = (4.0 * c * c * c / (a * a) + a - 3.0 * c).to_degrees();
    assert!((x - g).abs() < 0.01 * (10.0 - g), "{x} vs {g}");
    // A flag after the grade overrides its constant.
    let same = released_deg(&[
        "bend",
        "--u-deg",
        "10",
        "--gripper",
        "free",
        "--youngs-gpa",
        "105",
        "--poisson",
        "0.37",
        "--yield-mpa",
        "275",
    ]);
    assert_eq!(x, same);
    let (code, _, stderr) = datagen(&["bend", "--u-deg", "10", "--material", "unobtainium"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("--material") && stderr.contains("ti6al4v"),
        "{stderr}"
    );
}

#[test]
fn hardening_flags_reach_the_plant() {
    // Kinematic hardening: after a 20-deg bend, a reverse bend yields earlier than with
    // isotropic hardening (Bauschinger), so it keeps more of the reverse rotation.
    let rev = |kind: &str| -> f64 {
        let (code, stdout, stderr) = datagen(&[
            "bend",
            "--u-deg",
            "20,-6",
            "--gripper",
            "free",
            "--hardening-mpa",
            "3000",
            "--hardening",
            kind,
        ]);
        assert_eq!(code, 0, "{stderr}");
        let rows: Vec<Vec<f64>> = stdout
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        rows[1][1] - rows[1][3]
    };
    let (kin, iso) = (rev("kinematic"), rev("isotropic"));
    assert!(
        kin > iso + 0.1,
        "reverse set: kinematic {kin} deg, isotropic {iso} deg"
    );
    let (code, _, stderr) = datagen(&[
        "bend",
        "--u-deg",
        "10",
        "--hardening-mpa",
        "100",
        "--section",
        "plane-strain",
    ]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--hardening-mpa"), "{stderr}");
}

#[test]
fn verify_mesh_flag_fails_a_mesh_sensitive_bend_with_exit_2() {
    let args = [
        "bend",
        "--u-deg",
        "7.759,22.755",
        "--youngs-gpa",
        "52.02",
        "--poisson",
        "0.3043",
        "--yield-mpa",
        "118.86",
        "--length-mm",
        "8.17",
        "--width-mm",
        "4.176",
        "--pivot-mm",
        "1.7756",
        "--section",
        "plane-strain",
        "--verify-mesh-pct",
        "2",
    ];
    let (code, stdout, stderr) = datagen(&args);
    assert_eq!(code, 2, "{stdout}");
    assert!(
        stderr.contains("bend 1") && stderr.contains("depends on the mesh"),
        "{stderr}"
    );
    // The bend that passed is printed before the one that failed.
    let rows: Vec<&str> = stdout.lines().collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    assert!(rows[1].starts_with("0,0,7.759"), "{stdout}");
    let (code, _, stderr) = datagen(&["bend", "--u-deg", "10", "--verify-mesh-pct", "-1"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--verify-mesh-pct"), "{stderr}");
}

#[test]
fn in_plane_bends_through_the_cli_match_gardiner_with_the_width_as_depth() {
    // c = S L / (E b) with the default b = 2.5 mm.
    let c = 276e6 * 6e-3 / (68.9e9 * 2.5e-3);
    let x = released_deg(&[
        "bend",
        "--u-deg",
        "10",
        "--gripper",
        "free",
        "--mode",
        "in-plane",
    ]);
    let a = 10f64.to_radians();
    let g = (4.0 * c * c * c / (a * a) + a - 3.0 * c).to_degrees();
    assert!((x - g).abs() < 0.01 * (10.0 - g), "{x} vs {g}");
    // Out of plane is the default, and the flag says so.
    assert_eq!(
        released_deg(&["bend", "--u-deg", "10"]),
        released_deg(&["bend", "--u-deg", "10", "--mode", "out-of-plane"])
    );
    let (code, _, stderr) = datagen(&["bend", "--u-deg", "10", "--mode", "twist"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--mode"), "{stderr}");
}
