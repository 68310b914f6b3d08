//! Workspace-level regression tests on the committed data live in `tests/tests/`; the golden
//! values they compare against are in `tests/golden.json`.
