//! Running CalculiX on a deck and reading its `.dat` and `.sta` files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::error::FeError;

/// One printed increment: the values `*NODE PRINT` wrote at one total time.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Frame {
    /// Total time (the step number at a step's end).
    pub time: f64,
    /// Displacement (`U`) of each printed node.
    pub u: BTreeMap<usize, [f64; 3]>,
    /// Reaction (`RF`) of each printed node.
    pub rf: BTreeMap<usize, [f64; 3]>,
}

/// The solver's statistics of one step (from the `.sta` file).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct StepStats {
    /// Converged increments.
    pub increments: usize,
    /// Newton iterations of the converged increments.
    pub iterations: usize,
    /// Attempts beyond the first (cut-backs).
    pub cutbacks: usize,
}

/// What one run left.
#[derive(Debug, Clone, Default)]
pub(crate) struct RunOutput {
    /// Printed increments in time order.
    pub frames: Vec<Frame>,
    /// Per-step statistics, keyed by the 1-based step number.
    pub steps: BTreeMap<usize, StepStats>,
    /// The `*ERROR` and `*WARNING` lines of the solver's output.
    pub errors: Vec<String>,
    /// The last step the `.sta` file reports (0: none).
    pub last_step: usize,
    /// The total time the last increment reached.
    pub last_time: f64,
}

static RUN: AtomicUsize = AtomicUsize::new(0);

/// A fresh folder for one run under `root` (the system's temporary folder by default).
pub(crate) fn work_dir(root: Option<&Path>) -> Result<PathBuf, FeError> {
    let base = root
        .map(Path::to_path_buf)
        .unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!(
        "springback-solid-{}-{}",
        std::process::id(),
        RUN.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).map_err(|e| solid_err(format!("{}: {e}", dir.display())))?;
    Ok(dir)
}

pub(crate) fn solid_err(detail: String) -> FeError {
    FeError::Solid { detail }
}

/// Runs `start` again (up to 20 times, 10 ms apart) while it fails with "text file busy"
/// (`ETXTBSY`): a binary or wrapper script that was just written is briefly held open for
/// writing by any process forked meanwhile, in this program or another, until that process
/// calls `exec`. Any other error is returned at once.
pub(crate) fn retry_busy<T>(mut start: impl FnMut() -> std::io::Result<T>) -> std::io::Result<T> {
    let mut tries = 0;
    loop {
        match start() {
            Err(e) if e.kind() == std::io::ErrorKind::ExecutableFileBusy && tries < 20 => {
                tries += 1;
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            other => return other,
        }
    }
}

/// The error of a CalculiX binary that cannot be started, with how to get one.
pub(crate) fn not_runnable(program: &str, e: &std::io::Error) -> FeError {
    solid_err(format!(
        "could not run `{program}` ({e}): install CalculiX (Debian: apt-get install \
         calculix-ccx) or name its binary in solid.ccx"
    ))
}

/// Runs `program -i job` in `dir` on `deck` with `threads` threads, for at most `timeout`,
/// and reads the results.
pub(crate) fn run(
    program: &str,
    threads: usize,
    timeout: std::time::Duration,
    dir: &Path,
    deck: &str,
) -> Result<RunOutput, FeError> {
    let inp = dir.join("job.inp");
    std::fs::write(&inp, deck).map_err(|e| solid_err(format!("{}: {e}", inp.display())))?;
    // A stale result of an earlier run in the same folder must not be read as this one's.
    for ext in ["dat", "sta", "cvg", "frd", "log"] {
        let _ = std::fs::remove_file(dir.join(format!("job.{ext}")));
    }
    let n = threads.to_string();
    // The solver's output goes to a file in the folder (kept with a failed run), so waiting
    // for it cannot block on a full pipe, and a run past `timeout` is killed.
    let log_path = dir.join("job.log");
    let log = std::fs::File::create(&log_path)
        .map_err(|e| solid_err(format!("{}: {e}", log_path.display())))?;
    let err_log = log
        .try_clone()
        .map_err(|e| solid_err(format!("{}: {e}", log_path.display())))?;
    let mut cmd = Command::new(program);
    cmd.arg("-i")
        .arg("job")
        .current_dir(dir)
        .env("OMP_NUM_THREADS", &n)
        .env("CCX_NPROC_EQUATION_SOLVER", &n)
        .env("CCX_NPROC_RESULTS", &n)
        .env("CCX_NPROC_STIFFNESS", &n)
        .stdin(std::process::Stdio::null())
        .stdout(log)
        .stderr(err_log);
    let mut child = retry_busy(|| cmd.spawn()).map_err(|e| not_runnable(program, &e))?;
    let started = std::time::Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if started.elapsed() > timeout => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(solid_err(format!(
                    "`{program}` ran past the time limit of {} s (solid.timeout_s) and was \
                     stopped; deck and results kept in {}",
                    timeout.as_secs(),
                    dir.display()
                )));
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(20)),
            Err(e) => return Err(solid_err(format!("waiting for `{program}`: {e}"))),
        }
    };
    let text = std::fs::read_to_string(&log_path).unwrap_or_default();
    let errors: Vec<String> = text
        .lines()
        .filter(|l| l.contains("*ERROR"))
        .map(|l| l.trim().to_string())
        .collect();
    let dat = std::fs::read_to_string(dir.join("job.dat")).unwrap_or_default();
    let sta = std::fs::read_to_string(dir.join("job.sta")).unwrap_or_default();
    let frames = parse_dat(&dat)?;
    let (steps, last_step, last_time) = parse_sta(&sta);
    if errors.is_empty() && !status.success() {
        return Err(solid_err(format!(
            "`{program}` exited with {status} in {}",
            dir.display()
        )));
    }
    Ok(RunOutput {
        frames,
        steps,
        errors,
        last_step,
        last_time,
    })
}

/// Parses the `*NODE PRINT` blocks of a `.dat` file: a header
/// ` displacements (vx,vy,vz) for set ROTN and time  0.1000000E+01`, a blank line, then one
/// row `node v1 v2 v3` per node. Blocks with the same time form one frame.
pub(crate) fn parse_dat(text: &str) -> Result<Vec<Frame>, FeError> {
    let mut frames: Vec<Frame> = Vec::new();
    let mut current: Option<(bool, f64)> = None;
    for (number, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.is_empty() {
            continue;
        }
        if let Some(pos) = trimmed.find(" and time ") {
            let kind = if trimmed.starts_with("displacements") {
                Some(true)
            } else if trimmed.starts_with("forces") {
                Some(false)
            } else {
                None
            };
            let time: f64 = trimmed[pos + " and time ".len()..]
                .trim()
                .parse()
                .map_err(|_| solid_err(format!("job.dat:{}: unreadable time", number + 1)))?;
            current = kind.map(|k| (k, time));
            if let Some((_, t)) = current {
                if frames.last().is_none_or(|f| f.time != t) {
                    frames.push(Frame {
                        time: t,
                        ..Frame::default()
                    });
                }
            }
            continue;
        }
        let Some((is_u, _)) = current else {
            continue;
        };
        let fields: Vec<&str> = trimmed.split_whitespace().collect();
        let parsed = (fields.len() == 4)
            .then(|| {
                let id = fields[0].parse::<usize>().ok()?;
                let mut v = [0.0; 3];
                for (slot, f) in v.iter_mut().zip(&fields[1..]) {
                    *slot = f.parse::<f64>().ok()?;
                }
                Some((id, v))
            })
            .flatten();
        match parsed {
            Some((id, v)) => {
                let frame = frames.last_mut().expect("a block header opened a frame");
                if is_u {
                    frame.u.insert(id, v);
                } else {
                    frame.rf.insert(id, v);
                }
            }
            // Anything else ends the block (ccx writes other tables too).
            None => current = None,
        }
    }
    Ok(frames)
}

/// Parses a `.sta` file: rows `STEP INC ATT ITRS TOT-TIME STEP-TIME INC-TIME`, one per
/// converged increment; returns per-step statistics, the last step and the last total time.
pub(crate) fn parse_sta(text: &str) -> (BTreeMap<usize, StepStats>, usize, f64) {
    let mut steps: BTreeMap<usize, StepStats> = BTreeMap::new();
    let (mut last_step, mut last_time) = (0, 0.0);
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 7 {
            continue;
        }
        let ints: Option<Vec<usize>> = f[..4].iter().map(|s| s.parse().ok()).collect();
        let (Some(ints), Ok(total)) = (ints, f[4].parse::<f64>()) else {
            continue;
        };
        let s = steps.entry(ints[0]).or_default();
        s.increments += 1;
        s.iterations += ints[3];
        s.cutbacks += ints[2].saturating_sub(1);
        last_step = ints[0];
        last_time = total;
    }
    (steps, last_step, last_time)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DAT: &str = "
 displacements (vx,vy,vz) for set ROTN and time  0.1000000E+01

       243  0.000000E+00 -3.490659E-01  0.000000E+00

 forces (fx,fy,fz) for set ROTN and time  0.1000000E+01

       243  4.108223E+01 -8.714128E+01  5.532786E+00

 displacements (vx,vy,vz) for set FACE and time  0.1000000E+01

        25  5.573315E-02  0.000000E+00  1.067795E+00
       203 -2.862870E-01  0.000000E+00  1.007488E+00

 displacements (vx,vy,vz) for set ROTN and time  0.2000000E+01

       243  0.000000E+00 -2.776604E-01  0.000000E+00
";

    #[test]
    fn dat_blocks_group_into_frames_by_time() {
        let f = parse_dat(DAT).unwrap();
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].time, 1.0);
        assert_eq!(f[0].u[&243], [0.0, -3.490659E-01, 0.0]);
        assert_eq!(f[0].rf[&243][1], -8.714128E+01);
        assert_eq!(f[0].u[&203][0], -2.862870E-01);
        assert_eq!(f[0].u.len(), 3);
        assert_eq!(f[1].time, 2.0);
        assert!(f[1].rf.is_empty());
    }

    #[test]
    fn sta_rows_count_increments_iterations_and_cutbacks() {
        let sta = "SUMMARY OF JOB INFORMATION
  STEP      INC     ATT  ITRS     TOT TIME     STEP TIME      INC TIME
     1          1     1     3  0.100000E+00  0.100000E+00  0.100000E+00
     1          2     3     5  0.200000E+00  0.200000E+00  0.100000E+00
     2          1     1     4  0.125000E+01  0.250000E+00  0.250000E+00
";
        let (steps, last, time) = parse_sta(sta);
        assert_eq!(
            steps[&1],
            StepStats {
                increments: 2,
                iterations: 8,
                cutbacks: 2
            }
        );
        assert_eq!(steps[&2].increments, 1);
        assert_eq!((last, time), (2, 1.25));
    }

    #[test]
    fn a_busy_executable_is_retried_and_other_errors_are_not() {
        use std::io::{Error, ErrorKind};
        let mut calls = 0;
        let r = retry_busy(|| {
            calls += 1;
            if calls < 4 {
                Err(Error::from(ErrorKind::ExecutableFileBusy))
            } else {
                Ok(calls)
            }
        });
        assert_eq!(r.unwrap(), 4);
        let mut calls = 0;
        let r: std::io::Result<()> = retry_busy(|| {
            calls += 1;
            Err(Error::from(ErrorKind::NotFound))
        });
        assert_eq!((r.unwrap_err().kind(), calls), (ErrorKind::NotFound, 1));
        let mut calls = 0;
        let r: std::io::Result<()> = retry_busy(|| {
            calls += 1;
            Err(Error::from(ErrorKind::ExecutableFileBusy))
        });
        assert_eq!(
            (r.unwrap_err().kind(), calls),
            (ErrorKind::ExecutableFileBusy, 21)
        );
    }
}
