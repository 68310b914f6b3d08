//! `cell`: the controller as a service for the robot cell.
//!
//! * `cell serve [--config FILE] [--addr 127.0.0.1:8750] [--db cell.sqlite] [--token-file TOKEN]
//!   [--model FILE | --data data/triplets.csv] [--models-dir DIR] [--public-status]`;
//! * `cell train [--data data/triplets.csv] --out model.json [--history] [--gp exact|sparse|auto]
//!   [--inducing 128] [--gp-restarts 10]`: the default model (or the history-aware one), saved;
//! * `cell drive --url URL --token-file FILE [--webbings N] [--target-deg 20] [--controller ID]
//!   [--noise-deg 0.08] [--seed 1]`: the robot against the FE plant;
//! * `cell load --url URL --token-file FILE [--sessions 64] [--seconds 60] [--think-ms 100]
//!   [--think-dist exponential|fixed]`: a bounded load test, requests/s and latency quantiles.
//!
//! Errors exit with code 2.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use cell::drive::{self, DriveSettings};
use cell::session::SessionSpec;
use cell::{CellError, ServeConfig};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cell",
    version,
    about = "springback-mpc: the controller as a service for the robot cell (one call per bend)",
    allow_negative_numbers = true
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the controller over HTTP/JSON, journaled in SQLite.
    Serve {
        /// Settings file (TOML: addr, db, token_file, model, data, models_dir, public_status);
        /// flags given override it.
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        serve: ServeConfig,
    },
    /// Train the default model (the main job's control GP) and save it.
    Train {
        /// The dataset (meta.json beside it) [default: data/triplets.csv].
        #[arg(long, default_value = "data/triplets.csv")]
        data: PathBuf,
        /// Where to write the model (JSON).
        #[arg(long)]
        out: PathBuf,
        /// The history-aware model instead (inputs `[x, u, h]`, for the `gph` controller ids).
        #[arg(long)]
        history: bool,
        /// The GP: exact, sparse, or auto (exact up to 2,000 rows, sparse above; said on
        /// stderr).
        #[arg(long, default_value_t = mpc::GpKind::Exact)]
        gp: mpc::GpKind,
        /// Inducing inputs of the sparse GP.
        #[arg(long, default_value_t = mpc::GpFit::default().inducing)]
        inducing: usize,
        /// Seeded restarts of the fit.
        #[arg(long = "gp-restarts", default_value_t = mpc::GpEnhanced::DEFAULT_RESTARTS)]
        gp_restarts: usize,
    },
    /// A bounded load test of a running service: N robots for S seconds; prints requests/s
    /// and the decisions' latency quantiles.
    Load {
        /// The service.
        #[arg(long, default_value = cell::DEFAULT_URL)]
        url: String,
        /// The bearer token's file.
        #[arg(long = "token-file", default_value = "TOKEN")]
        token_file: PathBuf,
        /// Concurrent robots (sessions at a time).
        #[arg(long, default_value_t = 64)]
        sessions: usize,
        /// How long, in s.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        /// Controller id.
        #[arg(long, default_value = "gp-chance-online")]
        controller: String,
        /// Target angle, in deg.
        #[arg(long = "target-deg", default_value_t = mpc::defaults::TARGET_DEG)]
        target_deg: f64,
        /// Each robot's wait between a decision and its next measurement (its bend), in ms
        /// (0: back to back).
        #[arg(long = "think-ms", default_value_t = 100.0)]
        think_ms: f64,
        /// How each wait is drawn: `exponential` with that mean, robots starting at random
        /// within one mean (unsynchronised, as in a cell), or `fixed` (all together).
        #[arg(long = "think-dist", default_value = "exponential")]
        think_dist: cell::load::ThinkDist,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Play the robot against the FE plant: measure, ask, bend, repeat.
    Drive {
        /// The service.
        #[arg(long, default_value = cell::DEFAULT_URL)]
        url: String,
        /// The bearer token's file.
        #[arg(long = "token-file", default_value = "TOKEN")]
        token_file: PathBuf,
        /// Webbings to bend (one session each).
        #[arg(long, default_value_t = 1)]
        webbings: usize,
        /// Target angle, in deg.
        #[arg(long = "target-deg", default_value_t = mpc::defaults::TARGET_DEG)]
        target_deg: f64,
        /// Controller id.
        #[arg(long, default_value = "gp-chance-online")]
        controller: String,
        /// Band half-width, in deg.
        #[arg(long = "tolerance-deg", default_value_t = mpc::defaults::TOLERANCE_DEG)]
        tolerance_deg: f64,
        /// Most bends per webbing.
        #[arg(long = "max-bends", default_value_t = mpc::defaults::MAX_BENDS)]
        max_bends: usize,
        /// Measurement noise sd, in deg.
        #[arg(long = "noise-deg", default_value_t = mpc::defaults::NOISE_DEG)]
        noise_deg: f64,
        /// Seed of webbing 0's noise (webbing w: seed + w).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Keep retrying a request that fails on the network for this long, in s.
        #[arg(long = "retry-s", default_value_t = 30.0)]
        retry_s: f64,
    },
}

fn run(cli: Cli, m: &clap::ArgMatches) -> Result<(), CellError> {
    match cli.command {
        Command::Serve { config, serve } => {
            let file = match config {
                Some(p) => ServeConfig::read(&p)?,
                None => ServeConfig::default(),
            };
            let c = datagen::layers::over(&file, &serve, m, "serve").map_err(CellError::Io)?;
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .map_err(|e| CellError::Io(format!("runtime: {e}")))?;
            rt.block_on(cell::serve(&c))
        }
        Command::Load {
            url,
            token_file,
            sessions,
            seconds,
            controller,
            target_deg,
            think_ms,
            think_dist,
            json,
        } => {
            if !(think_ms.is_finite() && (0.0..=10_000.0).contains(&think_ms)) {
                return Err(CellError::Field {
                    field: "--think-ms",
                    what: format!("{think_ms} must lie in [0, 10000]"),
                });
            }
            let token = String::from_utf8(cell::read_token(&token_file)?)
                .map_err(|e| CellError::Io(format!("token: {e}")))?;
            let spec = SessionSpec {
                target_deg,
                controller,
                model: None,
                tolerance_deg: mpc::defaults::TOLERANCE_DEG,
                max_bends: mpc::defaults::MAX_BENDS,
                loaded_max_deg: None,
                request_id: None,
                chance: None,
            };
            let c = fe_plant::PlantConfig::default().gardiner_c();
            let r = cell::load::run(
                &url,
                &token,
                &spec,
                c,
                sessions,
                seconds,
                Duration::from_secs_f64(think_ms / 1e3),
                think_dist,
            )?;
            println!("| robots | think [ms] | think | s | sessions done | decisions | requests/s | p50 [ms] | p99 [ms] | max [ms] | failed |");
            println!("|---|---|---|---|---|---|---|---|---|---|---|");
            println!(
                "| {} | {} | {} | {:.1} | {} | {} | {:.0} | {:.2} | {:.2} | {:.2} | {} |",
                r.sessions,
                r.think_ms,
                r.think_dist,
                r.wall_s,
                r.completed,
                r.decisions,
                r.requests_per_s,
                r.p50_ms,
                r.p99_ms,
                r.max_ms,
                r.failed
            );
            if let Some(p) = json {
                let text = serde_json::to_string_pretty(&r)
                    .map_err(|e| CellError::Io(e.to_string()))?
                    + "\n";
                datagen::dataset::write_atomic(&p, text.as_bytes())?;
            }
            Ok(())
        }
        Command::Train {
            data,
            out,
            history,
            gp,
            inducing,
            gp_restarts,
        } => {
            let s = cell::TrainSettings {
                fit: mpc::GpFit { kind: gp, inducing },
                restarts: gp_restarts,
            };
            let gp = cell::train_with(&data, history, &s)?;
            eprintln!(
                "cell: trained the {} GP on {} rows{}",
                gp.gp.kind(),
                gp.gp.len(),
                gp.gp.as_sparse().map_or(String::new(), |g| format!(
                    ", {} inducing inputs",
                    g.inducing()
                ))
            );
            let text = serde_json::to_string(&gp).map_err(|e| CellError::Io(e.to_string()))?;
            datagen::dataset::write_atomic(&out, text.as_bytes())?;
            eprintln!("cell: wrote {}", out.display());
            Ok(())
        }
        Command::Drive {
            url,
            token_file,
            webbings,
            target_deg,
            controller,
            tolerance_deg,
            max_bends,
            noise_deg,
            seed,
            retry_s,
        } => {
            if !(noise_deg.is_finite() && (0.0..=5.0).contains(&noise_deg)) {
                return Err(CellError::Field {
                    field: "--noise-deg",
                    what: format!("{noise_deg} must lie in [0, 5]"),
                });
            }
            if !(retry_s.is_finite() && retry_s >= 0.0) {
                return Err(CellError::Field {
                    field: "--retry-s",
                    what: format!("{retry_s} must be >= 0"),
                });
            }
            let token = String::from_utf8(cell::read_token(&token_file)?)
                .map_err(|e| CellError::Io(format!("token: {e}")))?;
            let s = DriveSettings {
                url,
                token,
                webbings,
                spec: SessionSpec {
                    target_deg,
                    controller,
                    model: None,
                    tolerance_deg,
                    max_bends,
                    loaded_max_deg: None,
                    request_id: None,
                    chance: None,
                },
                noise_deg,
                seed,
                plant: fe_plant::PlantConfig::default(),
                retry_for: Duration::from_secs_f64(retry_s),
            };
            s.spec.validate()?;
            let runs = drive::drive(&s)?;
            println!("| webbing | session | bends | final true [deg] | final measured [deg] | end | retries |");
            println!("|---|---|---|---|---|---|---|");
            for (w, r) in runs.iter().enumerate() {
                println!(
                    "| {w} | {} | {} | {:.3} | {:.3} | {} | {} |",
                    r.session,
                    r.inputs_deg.len(),
                    r.true_deg.last().copied().unwrap_or(f64::NAN),
                    r.measured_deg.last().copied().unwrap_or(f64::NAN),
                    r.reason
                        .map(|x| serde_json::to_value(x).unwrap_or_default().to_string())
                        .unwrap_or_default(),
                    r.retries
                );
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    // The matches of the command that was run: a flag given there replaces the file's key.
    let (cli, m) = datagen::layers::parse::<Cli>();
    let m = &m;
    match run(cli, m) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("cell: error: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{CommandFactory, FromArgMatches};

    #[test]
    fn the_flags_are_consistent_and_serves_defaults_are_its_settings() {
        Cli::command().debug_assert();
        let m = Cli::command()
            .try_get_matches_from(["cell", "serve"])
            .unwrap();
        let Command::Serve { serve, .. } = Cli::from_arg_matches(&m).unwrap().command else {
            panic!("serve parses as Serve");
        };
        assert_eq!(serve, ServeConfig::default());
        // A flag given replaces the file's key; the others keep the file's.
        let file = ServeConfig {
            db: "journal.sqlite".into(),
            addr: "127.0.0.1:9000".into(),
            ..ServeConfig::default()
        };
        let m = Cli::command()
            .try_get_matches_from(["cell", "serve", "--addr", "127.0.0.1:8750"])
            .unwrap();
        let Command::Serve { serve, .. } = Cli::from_arg_matches(&m).unwrap().command else {
            panic!("serve parses as Serve");
        };
        let sub = m.subcommand_matches("serve").unwrap();
        let c = datagen::layers::over(&file, &serve, sub, "serve").unwrap();
        assert_eq!(c.addr, "127.0.0.1:8750");
        assert_eq!(c.db, std::path::PathBuf::from("journal.sqlite"));
    }
}
