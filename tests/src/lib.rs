//! perch-tests: end-to-end tests across the perch crates live in `tests/tests/`.
