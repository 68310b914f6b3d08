//! Per-sequence checkpoints: a run killed part way (as a pre-empted cluster job is) resumes
//! where it stopped, and the dataset is byte-identical to an uninterrupted run's.
mod common;
use common::datagen;

use std::path::{Path, PathBuf};
use std::process::Command;

use datagen::checkpoint::{CHECKPOINT_FILE, FAULT_ABORT_AFTER};

fn scratch(name: &str) -> PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("springback-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs datagen with the abort hook set: it dies (SIGABRT) after `after` sequences.
fn interrupted(args: &[&str], after: usize) -> std::process::ExitStatus {
    Command::new(env!("CARGO_BIN_EXE_datagen"))
        .args(args)
        .env(FAULT_ABORT_AFTER, after.to_string())
        .output()
        .expect("run datagen")
        .status
}

fn argv(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn records(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join(CHECKPOINT_FILE))
        .unwrap()
        .lines()
        .count()
        - 1
}

#[test]
fn an_interrupted_run_resumes_and_writes_the_same_bytes() {
    let d = scratch("resume");
    let (reference, out) = (d.join("ref"), d.join("run"));
    let base = ["--samples", "60", "--threads", "2", "-q"];
    let with = |dir: &Path| {
        let mut a: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        a.extend(["--out".into(), dir.to_string_lossy().into_owned()]);
        a
    };
    let (code, _, e) = datagen(&argv(&with(&reference)));
    assert_eq!(code, 0, "{e}");

    let status = interrupted(&argv(&with(&out)), 4);
    assert!(!status.success(), "the hook must kill the run");
    assert!(
        !out.join("triplets.csv").exists(),
        "nothing written by a killed run"
    );
    let kept = records(&out);
    assert!(kept >= 4, "{kept} sequences checkpointed");
    // A torn last line, as a kill in the middle of a write leaves it, is dropped.
    let ck = out.join(CHECKPOINT_FILE);
    let mut text = std::fs::read_to_string(&ck).unwrap();
    text.push_str("{\"seq\":99,\"rows\":[[0.1,");
    std::fs::write(&ck, text).unwrap();

    // Without -q the resumed count is reported.
    let mut a = with(&out);
    a.retain(|s| s != "-q");
    let (code, _, e) = datagen(&argv(&a));
    assert_eq!(code, 0, "{e}");
    assert!(
        e.contains(&format!("resumed {kept} finished sequences")),
        "{e}"
    );
    for f in ["triplets.csv", "meta.json"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(reference.join(f)).unwrap(),
            "{f} differs from the uninterrupted run's"
        );
    }
    assert!(
        !ck.exists(),
        "the checkpoint is removed once the dataset is written"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_checkpoint_of_other_settings_is_refused_not_mixed_in() {
    let d = scratch("other");
    let out = d.join("run");
    let o = out.to_string_lossy().into_owned();
    let status = interrupted(&["--samples", "40", "--seed", "1", "-q", "--out", &o], 2);
    assert!(!status.success());
    let (code, _, e) = datagen(&["--samples", "40", "--seed", "2", "-q", "--out", &o]);
    assert_eq!(code, 2);
    assert!(
        e.contains(CHECKPOINT_FILE) && e.contains("other settings"),
        "{e}"
    );
    assert!(!out.join("triplets.csv").exists());
    // The thread count is not a setting of the rows: it resumes.
    let (code, _, e) = datagen(&[
        "--samples",
        "40",
        "--seed",
        "1",
        "--threads",
        "1",
        "--out",
        &o,
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(e.contains("resumed"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}
