//! `datagen slurm`: the scripts it writes, run as SLURM would run them (each array task with
//! its `SLURM_ARRAY_TASK_ID`, then the merge), give a dataset byte-identical to a local run.
//! `scripts/slurm-local.sh` runs the same job on a real single-node SLURM.
mod common;
use common::datagen;

use std::process::Command;

#[test]
fn the_job_array_run_task_by_task_equals_a_local_run() {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("springback-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let (job, local) = (d.join("job"), d.join("local"));
    let common = ["--samples", "40", "--seed", "7", "--gripper", "free"];
    let mut args = vec!["slurm", "--shards", "3", "--dir", job.to_str().unwrap()];
    args.extend(common);
    let (code, stdout, e) = datagen(&args);
    assert_eq!(code, 0, "{e}");
    assert!(stdout.contains("3-task job array"), "{stdout}");
    let array = std::fs::read_to_string(job.join("array.sbatch")).unwrap();
    assert!(array.contains("#SBATCH --array=1-3"), "{array}");
    assert!(array.contains("--shard \"$K/3\""), "{array}");
    let submit = std::fs::read_to_string(job.join("submit.sh")).unwrap();
    assert!(submit.contains("--dependency=afterok:"), "{submit}");
    // A task without its array id refuses to run.
    let out = Command::new("bash")
        .arg(job.join("array.sbatch"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    // Tasks in reverse order, as a scheduler may run them, then the merge.
    for k in [3, 1, 2] {
        let out = Command::new("bash")
            .arg(job.join("array.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .output()
            .unwrap();
        assert!(out.status.success(), "task {k}: {out:?}");
    }
    let out = Command::new("bash")
        .arg(job.join("merge.sbatch"))
        .output()
        .unwrap();
    assert!(out.status.success(), "merge: {out:?}");
    let mut args = vec!["generate", "-q", "--out", local.to_str().unwrap()];
    args.extend(common);
    let (code, _, e) = datagen(&args);
    assert_eq!(code, 0, "{e}");
    for f in ["triplets.csv", "meta.json"] {
        assert_eq!(
            std::fs::read(job.join("dataset").join(f)).unwrap(),
            std::fs::read(local.join(f)).unwrap(),
            "{f}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn flags_the_array_sets_are_refused_and_shards_are_checked() {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("springback-slurm-bad-{}", std::process::id()));
    let dir = d.to_str().unwrap();
    for (extra, flag) in [
        (vec!["--shard", "1/2"], "--shard"),
        (vec!["--out", "x"], "--out"),
        (vec!["--threads", "2"], "--threads"),
    ] {
        let mut args = vec!["slurm", "--shards", "2", "--dir", dir];
        args.extend(&extra);
        let (code, _, e) = datagen(&args);
        assert_eq!(code, 2, "{extra:?}");
        assert!(e.contains(flag), "{e}");
    }
    let (code, _, e) = datagen(&["slurm", "--shards", "0", "--dir", dir]);
    assert_eq!(code, 2);
    assert!(e.contains("--shards"), "{e}");
    let (code, _, e) = datagen(&["slurm", "--shards", "9999", "--samples", "20", "--dir", dir]);
    assert_eq!(code, 2);
    assert!(e.contains("--shards") && e.contains("sequences"), "{e}");
    let (code, _, e) = datagen(&[
        "slurm",
        "--shards",
        "2",
        "--bend-seconds",
        "-1",
        "--dir",
        dir,
    ]);
    assert_eq!(code, 2);
    assert!(e.contains("--bend-seconds"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}
