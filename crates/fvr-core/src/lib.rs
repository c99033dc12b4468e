//! # fvr-core: Fourier volume rendering on the CPU
//!
//! Pure CPU math and I/O (no GPU, no GUI): volumes and their loaders, the FFT
//! preprocessing into spectral volumes, slicing with accurate interpolation
//! kernels, the inverse 2D FFT to an image, and a reference ray caster.
//!
//! ## Conventions
//! * **Axes and storage.** A [`Volume`] has dimensions `(nx, ny, nz)` and
//!   spacing `(sx, sy, sz)` in world units (mm for medical data); `i` (x) is
//!   the fastest index in memory, as in NIfTI and raw files.
//! * **Placement.** Sample `(i, j, k)` sits at world
//!   `((i-(nx-1)/2) sx, (j-(ny-1)/2) sy, (k-(nz-1)/2) sz)`: centred at the origin.
//! * **Views.** See [`geometry`]: `direction` is the way rays travel,
//!   `right = normalize(direction x up)`, `up' = right x direction`, pixel
//!   `(c, r)` at `(c-(W-1)/2) P right + ((H-1)/2-r) P up'`, row 0 on top.
//! * **Values.** A pixel is the line integral of the volume along its ray, in
//!   world length units times the volume's value unit.
//! * **Fourier transform.** Frequencies are in cycles per world unit.
//!   The forward transform is `F(w) = integral f(x) exp(-2 pi i w.x) dx` (negative
//!   exponent, no normalisation); the inverse has the positive exponent and
//!   the `1/N` (or the frequency-cell area) on the way back. The discrete
//!   spectrum of the samples is `F(w) = V sum_n f[n] exp(-2 pi i w.x_n)` with `V`
//!   the voxel volume, which is the transform of the band-limited (sinc)
//!   interpolant of the samples inside the Nyquist box `|w_a| <= 1/(2 s_a)`.
//! * **What a frame renders.** The slice of that spectrum times the
//!   band-edge window of [`window`] (1 up to 0.64 of the volume's and the
//!   image's Nyquist frequencies, a Gaussian-smoothed edge to 1e-9 at them),
//!   inverse-transformed at the pixel centres: the projection of the samples
//!   interpolated with the window's kernel. It is independent of the image
//!   size to within the tolerance, and equal to the band-limited projection
//!   on data without spectrum near Nyquist. [`reference::windowed_projection`]
//!   computes it independently of the renderer.
//!
//! ## Rendering in ten lines
//! ```
//! use std::sync::Arc;
//! use fvr_core::phantom::{self, PhantomKind};
//! use fvr_core::plan::{PlanRequest, RenderPlan};
//! use fvr_core::renderer::{Renderer, TermWeight};
//! use fvr_core::spectrum::SpectralVolume;
//! use fvr_core::{io, DVec3, ImageGeometry, View};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let (_, volume) = phantom::build(PhantomKind::Spheres, [64, 64, 64], [1.0; 3]);
//! let request = PlanRequest { tolerance: Some(1e-4), ..Default::default() };
//! let plan = RenderPlan::choose(volume.dims(), 1, &request)?;
//! let spectrum = SpectralVolume::<f32>::build(&[&volume], plan.kernel, plan.sigma, |_| {})?;
//! let geometry = ImageGeometry::covering(256, 256, volume.bounding_radius())?;
//! let mut renderer = Renderer::new(Arc::new(spectrum), geometry);
//! let mut image = renderer.new_image();
//! let view = View::looking(DVec3::new(1.0, -0.5, -0.3))?;
//! renderer.render(&view, &[TermWeight::constant(1.0)], &mut image)?;
//! io::save_image(&image, &std::env::temp_dir().join("fvr-doc.png"), &Default::default())?;
//! # Ok(()) }
//! ```
//!
//! ## Entry point
//! [`Fvr`] prepares a volume and a shading scene once (term volumes, plan,
//! spectrum in the plan's precision, spectral cache) and gives a
//! [`FrameRenderer`] per image geometry; every error is [`Error`](enum@Error). See
//! [`pipeline`].
//!
//! ## Data flow
//! `Volume` -> (terms) -> [`spectrum::SpectralVolume`] (background,
//! deapodization, padding, real 3D FFT, haloed half spectrum) ->
//! [`renderer::Renderer`] per frame: slice with the kernel
//! ([`mod@slice`]), combine terms, inverse 2D FFT, crop, scale -> [`Image`].
//! [`raycast`] is the spatial-domain reference renderer; [`mod@reference`]
//! holds the direct-summation references the tests use.

pub mod cache;
pub mod defaults;
pub mod error;
pub mod geometry;
pub mod gradient;
pub mod image;
pub mod io;
pub mod kernel;
pub mod phantom;
pub mod pipeline;
pub mod plan;
pub mod raycast;
pub mod real;
pub mod reference;
pub mod renderer;
pub mod sh;
pub mod shading;
pub mod simd;
pub mod slice;
pub mod spectrum;
pub mod tonemap;
pub mod volume;
pub mod window;

pub use error::{Error, Result};
pub use geometry::{GeometryError, ImageGeometry, View};
pub use image::Image;
pub use pipeline::{FrameRenderer, Fvr, Prepared};
pub use real::Real;
pub use volume::{Volume, VolumeError, VolumeSummary};

/// Re-exported so callers build views without naming glam themselves.
pub use glam::DVec3;
