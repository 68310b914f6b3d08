//! Workspace-level regression tests on the committed data live in `tests/tests/`. Their
//! references come from outside the program (`tests/sklearn_lml.json`: scikit-learn's fits of
//! the same splits, written by `tests/scripts/sklearn_lml_floor.py`); `tests/change_detectors.json`
//! holds the program's own earlier step counts, labelled as change detectors and kept apart.
