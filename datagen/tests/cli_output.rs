//! What `datagen` does to its output folder when something is wrong: bounded threads and
//! sizes refused before any folder is made, a second writer locked out, a merge that would
//! overwrite one of its shards refused, and nothing left behind by a failed run.
mod common;
use common::datagen;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("datagen-out-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn absurd_threads_and_sizes_are_refused_before_any_folder_exists() {
    let d = scratch("bounds");
    let out = d.join("new");
    for (args, flag, value) in [
        (vec!["--threads", "100000"], "--threads", "100000"),
        (vec!["--threads", "99999999999"], "--threads", "99999999999"),
        (
            vec!["--samples", "1000000000000"],
            "--samples",
            "1000000000000",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", out.to_str().unwrap(), "-q"]);
        let (code, stdout, err) = datagen(&a);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(flag) && err.contains(value), "{args:?}: {err}");
        assert!(stdout.is_empty());
        assert!(!out.exists(), "{args:?} created {}", out.display());
    }
}

#[test]
fn a_second_writer_is_locked_out_and_names_the_holder() {
    let d = scratch("lock");
    let out = d.join("data");
    std::fs::create_dir_all(&out).unwrap();
    // Hold the folder's lock as a running datagen would.
    let lock = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(out.join(datagen::dataset::LOCK_FILE))
        .unwrap();
    lock.try_lock().unwrap();
    std::fs::write(out.join(datagen::dataset::LOCK_FILE), "4242").unwrap();
    let (code, _, err) = datagen(&["--samples", "20", "--out", out.to_str().unwrap(), "-q"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("another datagen run (process 4242)"), "{err}");
    assert!(!out.join("triplets.csv").exists());
    drop(lock);
    // Released: the next run writes, and leaves no lock file behind.
    let (code, _, err) = datagen(&["--samples", "20", "--out", out.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("triplets.csv").exists());
    assert!(!out.join(datagen::dataset::LOCK_FILE).exists());
}

#[test]
fn merge_refuses_to_overwrite_a_shard_and_a_failed_merge_leaves_nothing() {
    let d = scratch("merge");
    let (s1, s2) = (d.join("s1"), d.join("s2"));
    for (k, s) in [("1/2", &s1), ("2/2", &s2)] {
        let (code, _, err) = datagen(&[
            "--samples",
            "30",
            "--shard",
            k,
            "--out",
            s.to_str().unwrap(),
            "-q",
        ]);
        assert_eq!(code, 0, "{err}");
    }
    let before = std::fs::read(s1.join("triplets.csv")).unwrap();
    let (code, _, err) = datagen(&[
        "merge",
        s1.to_str().unwrap(),
        s2.to_str().unwrap(),
        "--out",
        s1.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--out") && err.contains("one of the shards"),
        "{err}"
    );
    assert_eq!(std::fs::read(s1.join("triplets.csv")).unwrap(), before);
    let m = d.join("merged");
    let (code, _, err) = datagen(&[
        "merge",
        s1.to_str().unwrap(),
        d.join("missing").to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(!m.exists(), "a failed merge left {}", m.display());
    let (code, _, err) = datagen(&[
        "merge",
        s1.to_str().unwrap(),
        s2.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(m.join("triplets.csv").exists() && !m.join(datagen::dataset::LOCK_FILE).exists());
}

#[test]
fn a_run_that_loses_most_sequences_fails_without_max_lost() {
    // Yield 5 MPa under a pure moment: most bends are beyond the fiber resolution.
    let d = scratch("lost");
    let out = d.join("x");
    let (code, _, err) = datagen(&[
        "--samples",
        "40",
        "--yield-mpa",
        "5",
        "--gripper",
        "free",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("more than --max-lost 3") && err.contains("quarter"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
    // Accepted when the user says so.
    let (code, _, err) = datagen(&[
        "--samples",
        "40",
        "--yield-mpa",
        "5",
        "--gripper",
        "free",
        "--max-lost",
        "100",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("triplets.csv").exists());
}

#[test]
fn a_partial_config_takes_the_defaults_for_the_rest() {
    let d = scratch("partial");
    let cfg = d.join("study.toml");
    std::fs::write(
        &cfg,
        "samples = 12\n[plant]\nthickness = 0.0009\n[plant.solver]\ntolerance = 1e-9\n",
    )
    .unwrap();
    let (code, toml, err) = datagen(&["print-config", "--config", cfg.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for line in [
        "samples = 12",
        "thickness = 0.0009",
        "seed = 2024",
        "out = \"data\"",
    ] {
        assert!(toml.lines().any(|l| l.trim() == line), "{line} in\n{toml}");
    }
    let out = d.join("o");
    let (code, stdout, err) = datagen(&[
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("12 rows"), "{stdout}");
    // A misspelt key is still an error naming it.
    std::fs::write(&cfg, "sample = 12\n").unwrap();
    let (code, _, err) = datagen(&["print-config", "--config", cfg.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("sample"), "{err}");
}

#[test]
fn check_refuses_metadata_that_contradicts_itself_and_quotes_lines_sensibly() {
    let d = scratch("check");
    let data = d.join("d");
    let src = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../data"));
    std::fs::create_dir_all(&data).unwrap();
    for f in ["triplets.csv", "meta.json"] {
        std::fs::copy(src.join(f), data.join(f)).unwrap();
    }
    let (code, _, err) = datagen(&["check", data.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // c that its own plant does not give.
    let meta = std::fs::read_to_string(data.join("meta.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&meta).unwrap();
    v["gardiner_c_rad"] = serde_json::json!(0.5);
    std::fs::write(data.join("meta.json"), v.to_string()).unwrap();
    let (code, _, err) = datagen(&["check", data.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("gardiner_c_rad = 0.5 contradicts"), "{err}");
    // A changed CSV: the whole file is named, without a line 0.
    std::fs::write(data.join("meta.json"), meta).unwrap();
    let mut csv = std::fs::read_to_string(data.join("triplets.csv")).unwrap();
    csv = csv.replacen("0,0,0,", "0,0,0.0,", 1);
    std::fs::write(data.join("triplets.csv"), csv).unwrap();
    let (code, _, err) = datagen(&["check", data.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("triplets.csv: SHA-256") && !err.contains(":0:"),
        "{err}"
    );
}

#[test]
fn help_opens_with_the_program_and_one_thread_is_singular() {
    for args in [vec!["--help"], vec!["help"]] {
        let (code, out, _) = datagen(&args);
        assert_eq!(code, 0);
        assert!(out.starts_with("FE bend data for springback-mpc"), "{out}");
    }
    let d = scratch("one-thread");
    let (code, out, err) = datagen(&[
        "--samples",
        "10",
        "--threads",
        "1",
        "--out",
        d.join("o").to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains(" on 1 thread, "), "{out}");
}
