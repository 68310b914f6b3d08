//! # bench
//!
//! The paper's evaluation from committed data: prediction accuracy of Gardiner vs
//! Gardiner + GP ([`cv`]), closed loops of Gardiner-MPC and GP-MPC on the FE plant
//! ([`control`]), the blind evaluation's grid and runner ([`eval`]) and its statistics
//! ([`stats`]), a timing table ([`timing`]), and the report with figures ([`report`],
//! [`plots`]); the whole plate is the `plate` crate's. The binary `bench` runs it all
//! (`cargo run --release -p bench`) or a part (`bench cv`, `bench mpc`, `bench eval`,
//! `bench plate`).

use std::path::PathBuf;

pub mod commands;
pub mod config;
pub mod control;
pub mod cv;
pub mod data;
pub mod eval;
pub mod plots;
pub mod report;
pub mod split;
pub mod stats;
pub mod studies;
pub mod timing;

/// Errors of the harness.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Bad input (flags, data).
    #[error("{0}")]
    Input(String),
    /// The dataset.
    #[error(transparent)]
    Data(#[from] datagen::DatagenError),
    /// The FE plant.
    #[error(transparent)]
    Plant(#[from] fe_plant::FeError),
    /// The GP.
    #[error(transparent)]
    Gp(#[from] gp::GpError),
    /// The controller.
    #[error(transparent)]
    Mpc(#[from] mpc::MpcError),
    /// A file.
    #[error("{path}: {reason}", path = .0.display(), reason = .1)]
    Io(PathBuf, String),
    /// A figure.
    #[error("plot: {0}")]
    Plot(String),
}

impl From<plate::PlateError> for BenchError {
    fn from(e: plate::PlateError) -> Self {
        match e {
            plate::PlateError::Input(s) => BenchError::Input(s),
            plate::PlateError::Io(p, s) => BenchError::Io(p, s),
            plate::PlateError::Plant(e) => BenchError::Plant(e),
            plate::PlateError::Mpc(e) => BenchError::Mpc(e),
        }
    }
}
