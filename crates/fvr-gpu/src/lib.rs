//! # fvr-gpu: Fourier volume rendering on the GPU (wgpu compute)
//!
//! The same [`SpectralVolume`](fvr_core::spectrum::SpectralVolume) the CPU
//! renderer slices, uploaded as 3D textures ([`GpuSpectrum`]: one
//! `rg32float` texture per term, or two terms per `rgba16float` texture for
//! the hardware trilinear filter, [`SpectrumFormat`]), and the frame's
//! compute passes, whose WGSL lives in the workspace's top-level `shaders/`
//! directory ([`shaders`]). [`GpuRenderer`] runs them all and leaves the
//! frame on the GPU, as an f32 image buffer and a tone-mapped `rgba8unorm`
//! texture:
//!
//! * [`GpuSlicer`]: the slice of the Hermitian half plane `k in [0, mu/2]`,
//!   `l` signed, exactly as `fvr_core::renderer` computes it: in-box test,
//!   kernel weights (the CPU's [`KernelTable`](fvr_core::kernel::KernelTable)
//!   polynomials, re-expanded in Chebyshev form for f32), Hermitian
//!   conjugation for `u_x < 0`, the term combination `c_t + i G g_t . w`,
//!   the depth cue's kernel derivative, the phases and the trapezoid rule at
//!   the image Nyquist row. Output: a storage buffer of complex f32 `[k][l]`.
//! * [`GpuFrameFft`]: the frame's inverse 2D FFT on that buffer (complex
//!   along `v`, complex-to-real along `u`), built on [`GpuFft`], batched
//!   mixed-radix (2, 3, 5) Stockham FFTs in workgroup memory, and for lines
//!   longer than a workgroup holds, the four-step algorithm in two passes
//!   through global memory.
//! * The finish pass (crop, world units, the background's depth-cued chord)
//!   and the tone map (`fvr_core::tonemap`: window, gamma, colormap).
//!
//! Per-pass GPU times come from timestamp queries ([`GpuFrameTimings`])
//! where the device has them.
//!
//! Devices come from [`GpuContext::new`], which honours `WGPU_BACKEND`,
//! `WGPU_ADAPTER_NAME` and `WGPU_POWER_PREF` as wgpu's own tools do; tests use
//! `test_context`, which prefers a software adapter (Mesa's lavapipe),
//! skips loudly when there is none, and fails when `FVR_REQUIRE_GPU=1`.
//!
//! Everything that could exceed a device limit (3D texture size, buffer
//! sizes) is checked before it is created, and creation runs inside wgpu
//! error scopes, so a plan that does not fit is a [`GpuError`], never a
//! device loss.

mod backend;
mod context;
mod error;
mod fft;
pub mod filter;
mod frame;
mod layout;
mod renderer;
pub mod shaders;
mod slice;
mod spectrum;
mod timing;

pub use backend::{Backend, Device, Renderer, OVERSAMPLINGS};
pub use context::{test_context, GpuContext, GpuOptions, POLL_TIMEOUT};
pub use error::GpuError;
pub use fft::{is_5_smooth, FftBinding, FftWorkgroup, GpuFft, GpuFrameFft, Lines, FFT_WORKGROUP_ENV};
pub use filter::FilterPrecision;
pub use renderer::{FrameWorkgroups, GpuFrameTimings, GpuRenderer};
pub use slice::{GpuSlicer, SliceWorkgroup, SLICE_WORKGROUP_ENV};
pub use spectrum::{
    check_spectrum_allocates, check_spectrum_fits, spectrum_texture_bytes, GpuSpectrum, SpectrumFormat,
};

/// Re-exported so callers name the same wgpu this crate was built with.
pub use wgpu;
