//! The floating-point type a spectral pipeline runs in.
//!
//! Everything numeric in the frame path is generic over [`Real`], so the
//! same code runs in `f32` (the default: half the memory, twice the
//! bandwidth) and in `f64` (for accuracy studies where the f32 floor of
//! about 1e-7 would hide the kernel's own error).

use num_complex::Complex;
use num_traits::{Float, FloatConst};

use crate::renderer::SliceContext;
use crate::simd::Token;
use crate::spectrum::SpectralVolume;

/// `f32` or `f64`: what the FFTs, the spectral volumes and the slices use.
pub trait Real: rustfft::FftNum + Float + FloatConst + Default + std::iter::Sum + bytemuck::Pod + 'static {
    /// Converts an `f64` (rounding for `f32`).
    fn cast(x: f64) -> Self;
    /// Widens to `f64`.
    fn widen(self) -> f64;
    /// A short name for reports ("f32" or "f64").
    const NAME: &'static str;
    /// Slices one chunk of a frame with the vector loops of `token`'s
    /// level where they serve this precision (`false`: the portable loops
    /// do it). A method of the concrete type, so the loops compile once,
    /// in this crate.
    #[doc(hidden)]
    fn slice_simd(
        token: Token,
        spec: &SpectralVolume<Self>,
        ctx: &SliceContext<'_, Self>,
        k0: usize,
        chunk: &mut [Complex<Self>],
    ) -> bool;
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
    fn slice_simd(
        token: Token,
        spec: &SpectralVolume<Self>,
        ctx: &SliceContext<'_, Self>,
        k0: usize,
        chunk: &mut [Complex<Self>],
    ) -> bool {
        crate::renderer::slice_simd_f32(token, spec, ctx, k0, chunk)
    }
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
    fn slice_simd(
        _: Token,
        _: &SpectralVolume<Self>,
        _: &SliceContext<'_, Self>,
        _: usize,
        _: &mut [Complex<Self>],
    ) -> bool {
        false
    }
}
