//! Cross-crate integration tests live in `tests/tests/`; the fuzz harness they share with the
//! `fuzz` example lives here.

pub mod fuzz;
