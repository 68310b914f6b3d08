//! `datagen slurm`: the dataset as a SLURM job array, one shard per array task, and a merge
//! that runs once every task has succeeded.
//!
//! Written into the job folder:
//! * `run.toml`: every setting, so each task runs exactly the same run;
//! * `array.sbatch`: `--array=1-N`; task `K` runs `datagen generate --config run.toml
//!   --shard K/N --out shard-K` (requeued on pre-emption, it resumes from its checkpoint);
//! * `merge.sbatch`: `datagen merge shard-1 ... shard-N --out dataset`;
//! * `submit.sh`: submits the array, then the merge with `--dependency=afterok:<array>`.
//!
//! The time limit of a task comes from a measured per-bend time and the plan: the sequence
//! lengths of every shard are known before any work, and a bend `k` (1-based) of a sequence
//! costs 1 beam bend, or `(4k - 1) / 3` virgin solid bends (the solid replays the history in
//! both of its runs: `2k - 1` and `2k` steps against a virgin bend's 3).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use fe_plant::{AnyPlant, Backend};

use crate::generate::{GenerateConfig, Shard};
use crate::DatagenError;

/// Resources and paths of the job.
#[derive(Debug, Clone)]
pub struct SlurmSettings {
    /// Number of array tasks (shards).
    pub shards: usize,
    /// The job folder (scripts, logs, shards, the merged dataset).
    pub dir: PathBuf,
    /// CPUs per task; each task runs that many sequences at a time.
    pub cpus_per_task: usize,
    /// Memory per task \[MB\].
    pub mem_mb: usize,
    /// Partition (`None`: the cluster's default).
    pub partition: Option<String>,
    /// Seconds per virgin bend; `None`: measured here on one 20-degree bend.
    pub bend_seconds: Option<f64>,
    /// The datagen binary the tasks run.
    pub datagen: PathBuf,
}

/// What [`write()`] produced.
#[derive(Debug, Clone)]
pub struct SlurmJob {
    /// Seconds per virgin bend used for the estimate.
    pub bend_seconds: f64,
    /// Estimated seconds of the longest task (before the safety factor).
    pub longest_task_s: f64,
    /// The time limit written, `D-HH:MM:SS`.
    pub time_limit: String,
    /// The submit script.
    pub submit: PathBuf,
}

/// Cost of bend `k` (1-based) of a sequence, in virgin bends.
pub fn bend_cost(backend: Backend, k: usize) -> f64 {
    match backend {
        Backend::Beam => 1.0,
        Backend::Solid => (4.0 * k as f64 - 1.0) / 3.0,
    }
}

/// Seconds of one 20-degree bend of a virgin webbing of `cfg` (the solid: both runs).
pub fn measure_bend_seconds(cfg: &GenerateConfig) -> Result<f64, DatagenError> {
    let mut plant =
        AnyPlant::new(cfg.plant, cfg.backend, &cfg.solid).map_err(|e| DatagenError::Flag {
            flag: "config",
            reason: e.to_string(),
        })?;
    let t = std::time::Instant::now();
    plant
        .bend(20f64.to_radians())
        .map_err(|source| DatagenError::Bend {
            step: 0,
            u_deg: 20.0,
            source,
        })?;
    Ok(t.elapsed().as_secs_f64())
}

fn quote(p: &Path) -> String {
    let s = p.to_string_lossy();
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `D-HH:MM:SS`.
fn limit(seconds: f64) -> String {
    // Whole minutes.
    let s = (seconds / 60.0).ceil() as u64 * 60;
    format!(
        "{}-{:02}:{:02}:{:02}",
        s / 86_400,
        (s / 3600) % 24,
        (s / 60) % 60,
        s % 60
    )
}

/// Writes the job folder for `cfg` (its `out` is ignored: the merged dataset goes to
/// `DIR/dataset`). Files are written whole through temporary files.
pub fn write(cfg: &GenerateConfig, s: &SlurmSettings) -> Result<SlurmJob, DatagenError> {
    if s.shards == 0 {
        return Err(DatagenError::Flag {
            flag: "shards",
            reason: "must be at least 1".into(),
        });
    }
    let lengths = cfg.plan.sequence_lengths(cfg.samples, cfg.seed);
    if s.shards > lengths.len() {
        return Err(DatagenError::Flag {
            flag: "shards",
            reason: format!(
                "{} shards for {} sequences: at most one shard per sequence",
                s.shards,
                lengths.len()
            ),
        });
    }
    if s.cpus_per_task == 0 || s.cpus_per_task > crate::generate::MAX_THREADS {
        return Err(DatagenError::Flag {
            flag: "cpus-per-task",
            reason: format!("must be between 1 and {}", crate::generate::MAX_THREADS),
        });
    }
    if s.mem_mb == 0 {
        return Err(DatagenError::Flag {
            flag: "mem-mb",
            reason: "must be at least 1".into(),
        });
    }
    let bend_seconds = match s.bend_seconds {
        Some(v) if v.is_finite() && v > 0.0 => v,
        Some(v) => {
            return Err(DatagenError::Flag {
                flag: "bend-seconds",
                reason: format!("{v} is not a positive number of seconds"),
            })
        }
        None => measure_bend_seconds(cfg)?,
    };
    // The longest task: its sequences' costs, run `cpus_per_task` at a time.
    let longest_task_s = (1..=s.shards)
        .map(|k| {
            let r = Shard {
                index: k,
                count: s.shards,
            }
            .range(lengths.len());
            let units: f64 = lengths[r]
                .iter()
                .map(|&n| (1..=n).map(|b| bend_cost(cfg.backend, b)).sum::<f64>())
                .sum();
            units * bend_seconds / s.cpus_per_task as f64
        })
        .fold(0.0, f64::max);
    // Twice the estimate (a loaded node, slower bends of a larger angle) and ten minutes for
    // start-up and the file writes.
    let time_limit = limit(2.0 * longest_task_s + 600.0);
    std::fs::create_dir_all(s.dir.join("logs")).map_err(|e| DatagenError::Io {
        path: s.dir.join("logs"),
        reason: e.to_string(),
    })?;
    let dir = s.dir.canonicalize().map_err(|e| DatagenError::Io {
        path: s.dir.clone(),
        reason: e.to_string(),
    })?;
    let mut run = cfg.clone();
    run.out = dir.join("dataset");
    run.threads = s.cpus_per_task;
    let exe = quote(&s.datagen);
    let partition = s
        .partition
        .as_ref()
        .map(|p| format!("#SBATCH --partition={p}\n"))
        .unwrap_or_default();
    let n = s.shards;
    let mut array = String::new();
    let _ = write!(
        array,
        "#!/bin/bash\n\
         # springback-mpc dataset: {samples} triplets, seed {seed}, backend {backend}, as {n} shards.\n\
         # Estimated {est:.0} s for the longest task ({bend_seconds:.3} s per virgin bend); the\n\
         # limit is twice that plus 10 minutes. A requeued task resumes from its checkpoint.\n\
         #SBATCH --job-name=springback-datagen\n\
         #SBATCH --array=1-{n}\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --mem={mem}M\n\
         #SBATCH --time={time_limit}\n\
         #SBATCH --requeue\n\
         #SBATCH --output={logs}/shard-%a.out\n\
         {partition}\
         set -euo pipefail\n\
         K=\"${{SLURM_ARRAY_TASK_ID:?run as a SLURM array task}}\"\n\
         exec {exe} generate --config {toml} --shard \"$K/{n}\" --out {dir}/shard-\"$K\" --threads {cpus} --quiet\n",
        samples = cfg.samples,
        seed = cfg.seed,
        backend = cfg.backend,
        est = longest_task_s,
        cpus = s.cpus_per_task,
        mem = s.mem_mb,
        logs = quote(&dir.join("logs")).trim_matches('\''),
        toml = quote(&dir.join("run.toml")),
        dir = quote(&dir),
    );
    let shards: Vec<String> = (1..=n)
        .map(|k| quote(&dir.join(format!("shard-{k}"))))
        .collect();
    let merge = format!(
        "#!/bin/bash\n\
         # Joins the {n} shards once every array task has succeeded (submit.sh sets the\n\
         # dependency).\n\
         #SBATCH --job-name=springback-merge\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem={mem}M\n\
         #SBATCH --time=0-00:30:00\n\
         #SBATCH --output={logs}/merge.out\n\
         {partition}\
         set -euo pipefail\n\
         exec {exe} merge {shards} --out {out}\n",
        mem = s.mem_mb,
        logs = quote(&dir.join("logs")).trim_matches('\''),
        shards = shards.join(" "),
        out = quote(&dir.join("dataset")),
    );
    let submit = format!(
        "#!/bin/bash\n\
         # Submits the array, then the merge once every task has succeeded.\n\
         set -euo pipefail\n\
         array=$(sbatch --parsable {a})\n\
         merge=$(sbatch --parsable --dependency=afterok:\"${{array%%;*}}\" {m})\n\
         echo \"array job $array, merge job $merge\"\n",
        a = quote(&dir.join("array.sbatch")),
        m = quote(&dir.join("merge.sbatch")),
    );
    for (name, text, exec) in [
        ("run.toml", run.to_toml(), false),
        ("array.sbatch", array, true),
        ("merge.sbatch", merge, true),
        ("submit.sh", submit, true),
    ] {
        write_file(&dir.join(name), &text, exec)?;
    }
    Ok(SlurmJob {
        bend_seconds,
        longest_task_s,
        time_limit,
        submit: dir.join("submit.sh"),
    })
}

fn write_file(path: &Path, text: &str, exec: bool) -> Result<(), DatagenError> {
    let io = |e: std::io::Error| DatagenError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let tmp = path.with_extension("tmp-datagen");
    std::fs::write(&tmp, text).map_err(io)?;
    #[cfg(unix)]
    if exec {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o755)).map_err(io)?;
    }
    #[cfg(not(unix))]
    let _ = exec;
    std::fs::rename(&tmp, path).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_are_days_hours_minutes_seconds() {
        assert_eq!(limit(59.2), "0-00:01:00");
        assert_eq!(limit(3.0 * 86_400.0 + 3723.0), "3-01:03:00");
    }

    #[test]
    fn a_solid_bend_costs_its_replayed_steps() {
        assert_eq!(bend_cost(Backend::Solid, 1), 1.0);
        assert_eq!(bend_cost(Backend::Solid, 4), 5.0);
        assert_eq!(bend_cost(Backend::Beam, 4), 1.0);
    }
}
