//! `--backend solid` through the command line: `datagen bend` gives the library's solid plant's
//! angles, `datagen generate` writes a dataset that records its backend and does not depend on
//! the worker count, and bad solid flags exit 2 naming the flag. Needs CalculiX's `ccx`
//! (`scripts/test` installs it); without it the runs fail and say how to get it.
mod common;
use common::datagen;

use fe_plant::{PlantConfig, SolidMesh, SolidPlant, SolidSettings};

/// Fails (never skips) where CalculiX's `ccx` is missing, saying how to get it.
fn require_ccx() {
    let found = std::process::Command::new("ccx").arg("-v").output().is_ok();
    assert!(
        found,
        "no `ccx` on the PATH: install Debian's calculix-ccx (apt-get install calculix-ccx), \
         or run scripts/test, which installs it"
    );
}

/// The coarsest mesh that still bends like a strip (about 0.3 s a bend): for plumbing tests.
const MESH: &str = "6x1x2";

#[test]
fn bend_on_the_solid_backend_is_the_solid_plant() {
    require_ccx();
    let (code, stdout, stderr) = datagen(&[
        "bend",
        "--u-deg",
        "10,-4",
        "--backend",
        "solid",
        "--solid-mesh",
        MESH,
        "--gripper",
        "free",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let xs: Vec<f64> = stdout
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    let settings = SolidSettings {
        mesh: MESH.parse::<SolidMesh>().unwrap(),
        ..SolidSettings::default()
    };
    let mut p = SolidPlant::new(PlantConfig::default().free(), settings).unwrap();
    for (x, u) in xs.iter().zip([10.0f64, -4.0]) {
        let o = p.bend(u.to_radians()).unwrap();
        assert_eq!(*x, o.x_after.to_degrees());
    }
    // The beam gives another number for the same bend: the flag reached the plant.
    let (_, beam, _) = datagen(&["bend", "--u-deg", "10", "--gripper", "free"]);
    assert_ne!(beam.lines().nth(1), stdout.lines().nth(1));
}

#[test]
fn a_solid_dataset_records_its_backend_and_does_not_depend_on_the_thread_count() {
    require_ccx();
    let root = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("springback-solid-gen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = |threads: &str| {
        let out = root.join(format!("t{threads}"));
        let (code, _, stderr) = datagen(&[
            "generate",
            "--backend",
            "solid",
            "--solid-mesh",
            MESH,
            "--samples",
            "6",
            "--threads",
            threads,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{stderr}");
        let csv = std::fs::read_to_string(out.join("triplets.csv")).unwrap();
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("meta.json")).unwrap()).unwrap();
        (csv, meta)
    };
    let (one, meta) = run("1");
    let (two, _) = run("2");
    assert_eq!(one, two, "the rows depend on the worker count");
    assert_eq!(one.lines().count(), 7);
    assert_eq!(meta["backend"], "solid");
    assert_eq!(meta["solid"]["mesh"]["length"], 6);
    assert!(meta["solid"]["ccx_version"]
        .as_str()
        .unwrap()
        .starts_with('2'));
    // `datagen check` reads it back.
    let (code, stdout, stderr) = datagen(&["check", root.join("t1").to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("rows 6"), "{stdout}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_solid_flags_exit_2_and_name_the_flag_with_nothing_on_stdout() {
    for (args, flag) in [
        (vec!["--solid-mesh", "24x2"], "--solid-mesh"),
        (vec!["--solid-mesh", "0x2x4"], "--solid-mesh"),
        (vec!["--solid-threads", "0"], "--solid-threads"),
        (
            vec!["--backend", "solid", "--ccx", "/nonexistent/ccx"],
            "--ccx",
        ),
    ] {
        let mut all = vec!["bend", "--u-deg", "10"];
        all.extend(&args);
        let (code, stdout, stderr) = datagen(&all);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(flag), "{args:?}: {stderr}");
        assert!(stdout.is_empty(), "{args:?}: {stdout}");
    }
    let (code, _, stderr) = datagen(&["bend", "--u-deg", "10", "--backend", "shell"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--backend"), "{stderr}");
}
