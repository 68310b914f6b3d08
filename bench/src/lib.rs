//! Evaluation harness (filled by the bench issue).
