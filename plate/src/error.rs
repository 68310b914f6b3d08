//! Errors of the plate crate.

use std::path::PathBuf;

/// Everything that can go wrong planning or bending a plate.
#[derive(Debug, thiserror::Error)]
pub enum PlateError {
    /// Bad input (a curve, a setting), with the field, flag or line it names.
    #[error("{0}")]
    Input(String),
    /// A file.
    #[error("{path}: {reason}", path = .0.display(), reason = .1)]
    Io(PathBuf, String),
    /// The FE plant.
    #[error(transparent)]
    Plant(#[from] fe_plant::FeError),
    /// The controller.
    #[error(transparent)]
    Mpc(#[from] mpc::MpcError),
}
