//! The WGSL sources, one file per compute pass in the workspace's
//! top-level `shaders/` directory, compiled into the crate.

/// The slice pass: one invocation per slice bin `(k, l)`, one dispatch per
/// group of up to 8 term textures, the stencil and tap weights computed once
/// per bin for the whole group (`slice_terms_*` for `rg32float`,
/// `slice_pairs_*` for two terms per `rgba16float` texture through the
/// hardware filter).
pub const SLICE: &str = include_str!("../../../shaders/slice.wgsl");

/// Batched 1D FFTs (mixed-radix Stockham in workgroup memory; four-step in
/// two passes for longer lines) and the complex-to-real inverse of a
/// Hermitian half spectrum.
pub const FFT: &str = include_str!("../../../shaders/fft.wgsl");

/// Crop, world-unit scaling and the background's chord: the frame's image.
pub const FINISH: &str = include_str!("../../../shaders/finish.wgsl");

/// Window, gamma and colormap into an `rgba8unorm` texture.
pub const TONEMAP: &str = include_str!("../../../shaders/tonemap.wgsl");

/// The trilinear filter's weight precision ([`crate::filter`]): a linear
/// ramp texture sampled at given points.
pub const FILTER_PROBE: &str = include_str!("../../../shaders/filter_probe.wgsl");

/// Every shader, by file name (the CPU-only naga test validates each).
pub const ALL: &[(&str, &str)] = &[
    ("fft.wgsl", FFT),
    ("filter_probe.wgsl", FILTER_PROBE),
    ("finish.wgsl", FINISH),
    ("slice.wgsl", SLICE),
    ("tonemap.wgsl", TONEMAP),
];
