//! The floating-point type a spectral pipeline runs in.
//!
//! Everything numeric in the frame path is generic over [`Real`], so the
//! same code runs in `f32` (the default: half the memory, twice the
//! bandwidth) and in `f64` (for accuracy studies where the f32 floor of
//! about 1e-7 would hide the kernel's own error).

use num_traits::{Float, FloatConst};

/// `f32` or `f64`: what the FFTs, the spectral volumes and the slices use.
pub trait Real: rustfft::FftNum + Float + FloatConst + Default + std::iter::Sum + bytemuck::Pod + 'static {
    /// Converts an `f64` (rounding for `f32`).
    fn cast(x: f64) -> Self;
    /// Widens to `f64`.
    fn widen(self) -> f64;
    /// A short name for reports ("f32" or "f64").
    const NAME: &'static str;
}

impl Real for f32 {
    #[inline(always)]
    fn cast(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn widen(self) -> f64 {
        self as f64
    }
    const NAME: &'static str = "f32";
}

impl Real for f64 {
    #[inline(always)]
    fn cast(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn widen(self) -> f64 {
        self
    }
    const NAME: &'static str = "f64";
}
