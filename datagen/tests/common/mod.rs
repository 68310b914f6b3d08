//! What the `datagen` command-line tests share.
use std::process::Command;

/// Runs the `datagen` binary with `args`: `(exit code, stdout, stderr)`.
pub fn datagen(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_datagen"))
        .args(args)
        .output()
        .expect("run datagen");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
