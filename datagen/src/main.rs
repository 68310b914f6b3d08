//! `datagen`: runs the FE plant from the command line.
//!
//! `datagen bend --u-deg 10,8,5 [--gripper free|pivot] [geometry and material flags]` bends a
//! virgin webbing through the sequence and prints CSV `step,x_k_deg,u_k_deg,x_next_deg`.

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use datagen::{parse_inputs_deg, run_sequence, PlantArgs};

#[derive(Parser)]
#[command(name = "datagen", version, about = "FE bend data for springback-mpc")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one bend sequence on a virgin webbing; CSV to stdout.
    #[command(allow_negative_numbers = true)]
    Bend {
        /// Bending inputs [deg], comma separated, applied in order.
        #[arg(long, allow_hyphen_values = true)]
        u_deg: String,
        #[command(flatten)]
        plant: PlantArgs,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("datagen: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
        Command::Bend { u_deg, plant } => {
            let inputs = parse_inputs_deg(&u_deg)?;
            let cfg = plant.to_config()?;
            let outcomes = run_sequence(cfg, &inputs)?;
            let mut out = std::io::stdout().lock();
            writeln!(out, "step,x_k_deg,u_k_deg,x_next_deg")?;
            for (k, o) in outcomes.iter().enumerate() {
                writeln!(
                    out,
                    "{},{},{},{}",
                    k,
                    o.x_before.to_degrees(),
                    o.u.to_degrees(),
                    o.x_after.to_degrees()
                )?;
            }
            Ok(())
        }
    }
}
