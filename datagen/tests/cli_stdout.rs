//! Both binaries on a closed pipe and a full disk: a closed pipe ends quietly with exit 0 (as
//! Unix tools do), a write error is reported with exit 1, never a panic.
use std::path::Path;
use std::process::{Command, Stdio};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// Runs `exe args` with stdout a pipe whose reading end is already closed.
fn closed_pipe(exe: &str, args: &[&str]) -> (i32, String) {
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let out = Command::new(exe)
        .current_dir(root())
        .args(args)
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn full_disk(exe: &str, args: &[&str]) -> (i32, String) {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full");
    let out = Command::new(exe)
        .current_dir(root())
        .args(args)
        .stdout(full)
        .stderr(Stdio::piped())
        .output()
        .expect("run");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn datagen_exe() -> String {
    env!("CARGO_BIN_EXE_datagen").to_string()
}

#[test]
fn a_closed_pipe_ends_quietly() {
    for args in [
        vec!["check"],
        vec!["print-config"],
        vec!["bend", "--u-deg", "10,8"],
    ] {
        let (code, err) = closed_pipe(&datagen_exe(), &args);
        assert_eq!(code, 0, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn a_full_disk_is_an_error_with_exit_1() {
    for args in [vec!["check"], vec!["print-config"]] {
        let (code, err) = full_disk(&datagen_exe(), &args);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(
            err.contains("datagen: error: writing to stdout") && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}
