//! `datagen`: runs the FE plant from the command line.
//!
//! * `datagen [generate] [--out DIR] [--samples N] [--seed S] [--threads N] [--config FILE]
//!   [--shard K/N] [--quiet] [plant flags]` writes the dataset (`triplets.csv`, `meta.json`);
//! * `datagen print-config` writes the default settings as TOML;
//! * `datagen merge DIR... --out DIR` joins shards;
//! * `datagen slurm --shards N --dir DIR [generate flags]` writes a SLURM job array (one
//!   `--shard K/N` per task), its dependent merge and `submit.sh`;
//! * `datagen check [DIR]` validates a dataset and prints a summary;
//! * `datagen bend --u-deg 10,8,5 [plant flags]` bends a virgin webbing through the sequence
//!   and prints CSV `step,x_k_deg,u_k_deg,x_next_deg`.
//!
//! Every subcommand that bends takes `--backend beam|solid` (the solid: CalculiX, with
//! `--solid-mesh`, `--solid-threads`, `--solid-increments`, `--ccx`, `--solid-keep`).
//!
//! Every error exits with code 2 and names the flag, field, file or line at fault.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{ArgMatches, Args, Parser, Subcommand};
use datagen::generate::{self, GenerateConfig, Progress, Shard};
use datagen::{dataset, parse_inputs_deg, run_sequence_on, BackendArgs, DatagenError, PlantArgs};

/// `println!` through [`datagen::cli_out::emit`]: a closed pipe ends quietly, a write error exits 1.
macro_rules! outln {
    ($($a:tt)*) => {
        datagen::cli_out::emit("datagen", &format!("{}\n", format_args!($($a)*)))
    };
}

/// `print!` through [`datagen::cli_out::emit`].
macro_rules! out {
    ($($a:tt)*) => {
        datagen::cli_out::emit("datagen", &format!($($a)*))
    };
}

#[derive(Parser)]
#[command(
    name = "datagen",
    version,
    about = "FE bend data for springback-mpc",
    args_conflicts_with_subcommands = true,
    allow_negative_numbers = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    generate: GenerateArgs,
}

#[derive(Args, Debug, Clone)]
struct GenerateArgs {
    #[command(flatten)]
    settings: GenerateConfig,
    /// TOML file with every setting (see `datagen print-config`); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write only shard K of N (K from 1), e.g. `--shard 3/8`.
    #[arg(long)]
    shard: Option<String>,
    /// Fail, writing nothing, if more than this many sequences are lost to FE failures
    /// (default: a quarter of the run's sequences).
    #[arg(long)]
    max_lost: Option<usize>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    plant: PlantArgs,
    #[command(flatten)]
    backend: BackendArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Generate the dataset (the default command).
    #[command(allow_negative_numbers = true)]
    Generate(GenerateArgs),
    /// Print the settings (defaults, --config file, flags) as TOML; edit a copy, pass it with
    /// --config.
    #[command(allow_negative_numbers = true)]
    PrintConfig(GenerateArgs),
    /// Join shard folders into one dataset.
    Merge {
        /// The shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Validate a dataset (schema, values, ordering, checksum) and print a summary.
    Check {
        /// The dataset folder.
        #[arg(default_value = "data")]
        dir: PathBuf,
    },
    /// Write a SLURM job array into --dir: one shard per array task, a merge that depends on
    /// them, and submit.sh; task time limits from a measured per-bend time.
    #[command(allow_negative_numbers = true)]
    Slurm {
        /// Number of array tasks (shards).
        #[arg(long)]
        shards: usize,
        /// Job folder: scripts, logs, shards and the merged dataset (DIR/dataset).
        #[arg(long)]
        dir: PathBuf,
        /// CPUs per task (each task runs that many sequences at a time).
        #[arg(long, default_value_t = 1)]
        cpus_per_task: usize,
        /// Memory per task in MB.
        #[arg(long, default_value_t = 2000)]
        mem_mb: usize,
        /// SLURM partition (default: the cluster's).
        #[arg(long)]
        partition: Option<String>,
        /// Seconds per virgin bend for the time limit (default: measured here on one bend).
        #[arg(long)]
        bend_seconds: Option<f64>,
        /// The datagen binary the tasks run, on a path every node sees (default: this one).
        #[arg(long)]
        datagen_bin: Option<PathBuf>,
        #[command(flatten)]
        generate: GenerateArgs,
    },
    /// Run one bend sequence on a virgin webbing; CSV to stdout.
    #[command(allow_negative_numbers = true)]
    Bend {
        /// Bending inputs [deg], comma separated, applied in order.
        #[arg(long, allow_hyphen_values = true)]
        u_deg: String,
        #[command(flatten)]
        plant: PlantArgs,
        #[command(flatten)]
        backend: BackendArgs,
    },
}

fn main() -> ExitCode {
    // The matches of the command that was run: a flag given there replaces the file's key.
    let (cli, m) = datagen::layers::parse::<Cli>();
    let m = &m;
    match run(cli, m) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("datagen: error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Defaults, then the config file, then the flags given (`m`: the command's matches).
fn settings(a: &GenerateArgs, m: &ArgMatches) -> Result<GenerateConfig, DatagenError> {
    let file = match &a.config {
        Some(path) => GenerateConfig::read(path)?,
        None => GenerateConfig::default(),
    };
    let mut cfg = datagen::layers::over(&file, &a.settings, m, "generate").map_err(|reason| {
        DatagenError::ConfigFile {
            path: a.config.clone().unwrap_or_default(),
            reason,
        }
    })?;
    cfg.plant = a.plant.apply(cfg.plant)?;
    (cfg.backend, cfg.solid) = a.backend.apply(cfg.backend, cfg.solid)?;
    cfg.validate()?;
    Ok(cfg)
}

fn run(cli: Cli, m: &ArgMatches) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
        None => generate_cmd(&cli.generate, m),
        Some(Command::Generate(a)) => generate_cmd(&a, m),
        Some(Command::PrintConfig(a)) => {
            out!("{}", settings(&a, m)?.to_toml());
            Ok(())
        }
        Some(Command::Merge { dirs, out }) => {
            let same = |a: &std::path::Path, b: &std::path::Path| match (
                a.canonicalize(),
                b.canonicalize(),
            ) {
                (Ok(x), Ok(y)) => x == y,
                _ => false,
            };
            if let Some(d) = dirs.iter().find(|d| same(d, &out)) {
                return Err(DatagenError::Flag {
                    flag: "out",
                    reason: format!(
                        "{} is one of the shards being merged; merge into another folder",
                        d.display()
                    ),
                }
                .into());
            }
            let merged = generate::merge(&dirs)?;
            let claim = dataset::OutputClaim::take(&out)?;
            let meta = dataset::write(&out, &merged.rows, merged.meta)?;
            claim.commit();
            outln!(
                "merged {} shards into {}: {} rows, {} sequences lost, sha256 {}",
                dirs.len(),
                out.join(dataset::CSV_FILE).display(),
                meta.rows,
                meta.lost.len(),
                meta.csv_sha256
            );
            Ok(())
        }
        Some(Command::Slurm {
            shards,
            dir,
            cpus_per_task,
            mem_mb,
            partition,
            bend_seconds,
            datagen_bin,
            generate,
        }) => {
            for (given, flag) in [
                (generate.shard.is_some(), "shard"),
                (datagen::layers::given(m, "out"), "out"),
                (datagen::layers::given(m, "threads"), "threads"),
            ] {
                if given {
                    return Err(DatagenError::Flag {
                        flag,
                        reason: "is set by the job array (--shards, --dir, --cpus-per-task)".into(),
                    }
                    .into());
                }
            }
            let cfg = settings(&generate, m)?;
            let datagen = match datagen_bin {
                Some(p) => p,
                None => std::env::current_exe().map_err(|e| DatagenError::Io {
                    path: PathBuf::from("datagen"),
                    reason: e.to_string(),
                })?,
            };
            let job = datagen::slurm::write(
                &cfg,
                &datagen::slurm::SlurmSettings {
                    shards,
                    dir,
                    cpus_per_task,
                    mem_mb,
                    partition,
                    bend_seconds,
                    datagen,
                },
            )?;
            outln!(
                "wrote a {shards}-task job array: {:.3} s per virgin bend, longest task about {:.0} s, time limit {}; submit with {}",
                job.bend_seconds,
                job.longest_task_s,
                job.time_limit,
                job.submit.display()
            );
            Ok(())
        }
        Some(Command::Check { dir }) => {
            let ds = dataset::load(&dir)?;
            print_summary(&ds);
            Ok(())
        }
        Some(Command::Bend {
            u_deg,
            plant,
            backend,
        }) => {
            let inputs = parse_inputs_deg(&u_deg)?;
            let cfg = plant.to_config()?;
            let (backend, solid) = backend.apply(Default::default(), Default::default())?;
            if backend == fe_plant::Backend::Solid {
                // Before the header: a missing CalculiX prints nothing on stdout.
                fe_plant::solid::ccx_version(&solid.ccx).map_err(|e| DatagenError::Flag {
                    flag: "ccx",
                    reason: e.to_string(),
                })?;
            }
            // Rows are printed as the bends succeed: a later failure still shows them.
            outln!("step,x_k_deg,u_k_deg,x_next_deg");
            run_sequence_on(cfg, backend, &solid, &inputs, |k, o| {
                outln!(
                    "{},{},{},{}",
                    k,
                    o.x_before.to_degrees(),
                    o.u.to_degrees(),
                    o.x_after.to_degrees()
                );
                Ok(())
            })?;
            Ok(())
        }
    }
}

fn generate_cmd(a: &GenerateArgs, m: &ArgMatches) -> Result<(), Box<dyn std::error::Error>> {
    let cfg = settings(a, m)?;
    let shard: Option<Shard> = a.shard.as_deref().map(str::parse).transpose()?;
    generate::check_size(&cfg, shard)?;
    let claim = dataset::OutputClaim::take(&cfg.out)?;
    let progress = if a.quiet {
        Progress::Quiet
    } else if std::io::stderr().is_terminal() {
        Progress::Bar
    } else {
        Progress::Lines
    };
    let checkpoint = datagen::checkpoint::Checkpoint::open(
        &cfg.out,
        &datagen::checkpoint::fingerprint(&cfg, shard),
    )?;
    let (out, resumed) = generate::run_checkpointed(&cfg, shard, progress, Some(&checkpoint))?;
    if resumed > 0 && !a.quiet {
        eprintln!(
            "datagen: resumed {resumed} finished sequences from {}",
            cfg.out.join(datagen::checkpoint::CHECKPOINT_FILE).display()
        );
    }
    const SHOWN: usize = 5;
    for l in out.meta.lost.iter().take(SHOWN) {
        eprintln!(
            "datagen: sequence {} lost at step {} of {}: {}",
            l.seq, l.step, l.planned, l.error
        );
    }
    if !out.meta.lost.is_empty() {
        let missing: usize = out.meta.lost.iter().map(|l| l.planned - l.step).sum();
        eprintln!(
            "datagen: {} of {} sequences lost to FE failures{} ({} planned triplets not generated; all in meta.json)",
            out.meta.lost.len(),
            out.meta.shard.map_or(out.meta.sequences, |s| s.end_seq - s.first_seq),
            if out.meta.lost.len() > SHOWN { format!(", {} not shown", out.meta.lost.len() - SHOWN) } else { String::new() },
            missing
        );
    }
    let run_sequences = out
        .meta
        .shard
        .map_or(out.meta.sequences, |s| s.end_seq - s.first_seq);
    let allowed = a.max_lost.unwrap_or(run_sequences / 4);
    if out.meta.lost.len() > allowed {
        // A finished run's verdict, not an interruption: nothing to resume, nothing left.
        checkpoint.finish();
        let l = &out.meta.lost[0];
        return Err(DatagenError::TooManyLost {
            lost: out.meta.lost.len(),
            allowed,
            first: format!("sequence {} step {}: {}", l.seq, l.step, l.error),
        }
        .into());
    }
    let meta = dataset::write(&cfg.out, &out.rows, out.meta)?;
    checkpoint.finish();
    claim.commit();
    let shard_txt = meta
        .shard
        .map(|s| {
            format!(
                " (shard {}/{}: sequences {}..{})",
                s.index, s.count, s.first_seq, s.end_seq
            )
        })
        .unwrap_or_default();
    outln!(
        "wrote {}{}: {} rows, {} sequences lost, {:.2} s on {} thread{}, sha256 {}",
        cfg.out.join(dataset::CSV_FILE).display(),
        shard_txt,
        meta.rows,
        meta.lost.len(),
        meta.wall_time_s,
        meta.threads,
        if meta.threads == 1 { "" } else { "s" },
        meta.csv_sha256
    );
    Ok(())
}

fn print_summary(ds: &dataset::Dataset) {
    let s = dataset::summarize(&ds.rows, ds.meta.gardiner_c_rad);
    let m = &ds.meta;
    outln!(
        "dataset {}: OK (schema, values, ordering, SHA-256)",
        ds.dir.display()
    );
    outln!(
        "  rows {} in {} sequences ({} lost); seed {}; {} of {} planned triplets",
        s.rows,
        s.sequences,
        m.lost.len(),
        m.seed,
        s.rows,
        m.samples
    );
    if let Some(sh) = m.shard {
        outln!(
            "  shard {}/{}: sequences {}..{}",
            sh.index,
            sh.count,
            sh.first_seq,
            sh.end_seq
        );
    }
    outln!(
        "  x_k  in [{:8.3}, {:8.3}] deg",
        s.x_range.0.to_degrees(),
        s.x_range.1.to_degrees()
    );
    outln!(
        "  u_k  in [{:8.3}, {:8.3}] deg",
        s.u_range.0.to_degrees(),
        s.u_range.1.to_degrees()
    );
    outln!(
        "  Gardiner c = {:.5} rad ({:.3} deg); inputs |u| < 2c: {:.1} %; bends with no permanent set: {:.1} %; reverse bends: {:.1} %",
        m.gardiner_c_rad,
        m.gardiner_c_rad.to_degrees(),
        100.0 * s.elastic_input_fraction,
        100.0 * s.no_set_fraction,
        100.0 * s.reverse_fraction
    );
    outln!(
        "  RMS residual against Gardiner x[k] + g(u[k]): {:.5} rad ({:.3} deg)",
        s.gardiner_rms_rad,
        s.gardiner_rms_rad.to_degrees()
    );
}

#[cfg(test)]
mod cli_tests {
    use super::*;
    use clap::{CommandFactory, FromArgMatches};

    #[test]
    fn the_flags_are_consistent_and_their_defaults_are_the_settings() {
        Cli::command().debug_assert();
        let m = Cli::command().try_get_matches_from(["datagen"]).unwrap();
        let cli = Cli::from_arg_matches(&m).unwrap();
        assert_eq!(cli.generate.settings, GenerateConfig::default());
        assert_eq!(
            settings(&cli.generate, &m).unwrap(),
            GenerateConfig::default()
        );
    }
}
