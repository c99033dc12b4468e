//! The integration tests, one module per concern, in one test binary: each
//! binary links the whole crate graph at opt-level 3, so one binary instead of
//! one per file keeps the test build short.
//!
//! `big_volume` is its own binary: it reads the process's peak memory.

mod common;

mod accuracy;
mod band;
mod cache;
mod depth_cue;
mod dicom;
mod geometry;
mod hard_cases;
mod io;
mod nrrd;
mod phantom;
mod pipeline;
mod raycast;
mod sh;
mod shading;
mod simd;
mod tolerance;
