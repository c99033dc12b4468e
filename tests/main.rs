//! The integration tests, one module per concern, in one test binary: each
//! binary links the whole crate graph at opt-level 3, so one binary instead of
//! one per file keeps the test build short.

mod common;

mod backend;
mod bench;
mod cache;
mod cli;
mod defaults;
mod paper;
