//! The WGSL sources, one file per compute pass in the workspace's
//! top-level `shaders/` directory, compiled into the crate.

/// The slice pass: one invocation per slice bin `(k, l)`, one dispatch per term.
pub const SLICE: &str = include_str!("../../../shaders/slice.wgsl");

/// Batched 1D FFTs (mixed-radix Stockham in workgroup memory) and the
/// complex-to-real inverse of a Hermitian half spectrum.
pub const FFT: &str = include_str!("../../../shaders/fft.wgsl");

/// Every shader, by file name (the CPU-only naga test validates each).
pub const ALL: &[(&str, &str)] = &[("fft.wgsl", FFT), ("slice.wgsl", SLICE)];
