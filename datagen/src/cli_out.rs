//! Standard output for the project's binaries (`datagen`, `bench`): what a Unix tool does when
//! its reader goes away or the disk fills.

use std::io::Write;

/// Writes `text` to stdout and flushes it. A closed pipe (`datagen check | head -1`) ends the
/// program quietly with exit code 0, as Unix tools do; any other write error (`> /dev/full`) is
/// reported on stderr as `PROGRAM: error: writing to stdout: ...` with exit code 1. Files the
/// program has finished writing stay as they are. For binaries only: it ends the process.
pub fn emit(program: &str, text: &str) {
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        // stderr may be gone too; nothing more can be done then.
        let _ = writeln!(
            std::io::stderr(),
            "{program}: error: writing to stdout: {e}"
        );
        std::process::exit(1);
    }
}
