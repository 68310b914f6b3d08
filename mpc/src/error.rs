//! Errors of the mpc crate.

/// Everything that can go wrong building or running a controller.
#[derive(Debug, thiserror::Error)]
pub enum MpcError {
    /// The control horizon is longer than the prediction horizon (or either is zero).
    #[error("control horizon M = {control} must satisfy 1 <= M <= P = {prediction}")]
    Horizon {
        /// Prediction horizon P.
        prediction: usize,
        /// Control horizon M.
        control: usize,
    },
    /// A pair of bounds is reversed.
    #[error("reversed {which} bounds: min {min} > max {max}")]
    ReversedBounds {
        /// `"input"` or `"state"`.
        which: &'static str,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A weight is negative.
    #[error("weight {which} must be >= 0, got {value}")]
    NegativeWeight {
        /// `"Q"`, `"R"` or `"Qf"`.
        which: &'static str,
        /// The value.
        value: f64,
    },
    /// A setting is NaN or infinite.
    #[error("{field} must be finite, got {value}")]
    NotFinite {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// Any other invalid setting.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Training data for a model is unusable.
    #[error("training data: {0}")]
    Data(String),
    /// The Gaussian process failed.
    #[error(transparent)]
    Gp(#[from] gp::GpError),
    /// The plant failed to apply a bend.
    #[error("plant failed on bend {bend}: {reason}")]
    Plant {
        /// 0-based bend index.
        bend: usize,
        /// The plant's message.
        reason: String,
    },
}
