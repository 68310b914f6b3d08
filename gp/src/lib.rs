//! Exact Gaussian-process regression (filled by the gp issue).
