//! The crate's error type.

/// Errors of GP fitting and prediction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpError {
    /// No training data.
    #[error("no training data")]
    EmptyData,
    /// Inputs, dimension and targets do not fit together.
    #[error("shape mismatch: {inputs} input values for dimension {dim} and {targets} targets")]
    ShapeMismatch {
        /// Number of input values given.
        inputs: usize,
        /// Input dimension.
        dim: usize,
        /// Number of targets.
        targets: usize,
    },
    /// A NaN or infinite value.
    #[error("non-finite {what} in row {row}")]
    NonFinite {
        /// Which array.
        what: &'static str,
        /// Row index (0-based).
        row: usize,
    },
    /// The Gram matrix is not positive definite even with the largest jitter of the ladder
    /// (e.g. duplicate inputs with no noise term).
    #[error("Gram matrix not positive definite (jitter up to {jitter:e}); duplicate inputs without a noise kernel?")]
    NotPositiveDefinite {
        /// The largest jitter tried.
        jitter: f64,
    },
    /// An invalid kernel.
    #[error("invalid kernel: {0}")]
    Kernel(String),
    /// Invalid options.
    #[error("invalid options: {0}")]
    Options(String),
    /// Serialisation failure.
    #[error("model file: {0}")]
    Io(String),
}
