//! Workspace-level regression tests live in `tests/tests/`.
