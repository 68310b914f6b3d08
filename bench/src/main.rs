//! `bench`: the paper's evaluation. The binary parses and dispatches; each subcommand is a
//! module of [`bench::commands`].
//!
//! * `bench [--data FILE] [--out DIR]` (the main job): cross-validation, closed loops,
//!   timings, and the report in `target/report/` (`report.md`, `results.json`, CSVs, SVGs);
//! * `bench cv`, `bench mpc`, `bench eval`, `bench plate`, `bench print-config`
//!   (`bench CMD --help` lists each one's flags and their defaults).
//!
//! Each prints a short table. Errors exit with code 2.

use std::process::ExitCode;

use bench::commands::{self, all::MainJob, ConfigArg};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "bench",
    version,
    about = "springback-mpc: the paper's evaluation (prediction, control, timings)",
    args_conflicts_with_subcommands = true,
    allow_negative_numbers = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    all: MainJob,
}

#[derive(Subcommand)]
enum Command {
    /// Gardiner vs Gardiner + GP prediction RMSE over random splits and k-fold.
    #[command(allow_negative_numbers = true)]
    Cv(commands::cv::Cv),
    /// Closed loops of Gardiner-MPC and GP-MPC on the FE plant (plant flags change plant
    /// and model together: the matched study).
    #[command(allow_negative_numbers = true)]
    Mpc(commands::mpc::Mpc),
    /// Every controller on blind plant batches, starts, noise levels and targets (paired
    /// seeds); prints the pooled tables.
    #[command(allow_negative_numbers = true)]
    Eval(commands::eval::Eval),
    /// A whole plate bent to a target curve, webbing by webbing, under each strategy
    /// (re-targeting, fixed targets, reversed order); prints the table.
    #[command(allow_negative_numbers = true)]
    Plate(commands::plate::Plate),
    /// Print every setting as TOML (the defaults, or a --config file's over them): edit a
    /// copy and pass it with --config.
    PrintConfig {
        #[command(flatten)]
        config: ConfigArg,
    },
}

fn main() -> ExitCode {
    // The matches of the command that was run: a flag given there replaces the file's key.
    let (cli, m) = datagen::layers::parse::<Cli>();
    let m = &m;
    let r = match cli.command {
        None => cli.all.run(m),
        Some(Command::Cv(c)) => c.run(m),
        Some(Command::Mpc(c)) => c.run(m),
        Some(Command::Eval(c)) => c.run(m),
        Some(Command::Plate(c)) => c.run(m),
        Some(Command::PrintConfig { config }) => config.print(),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench: error: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_flags_are_consistent() {
        // Duplicate ids or long names across the flattened settings panic here.
        Cli::command().debug_assert();
    }
}
