//! The per-frame stage: slice the spectral volume on the view's plane,
//! combine the terms, inverse 2D FFT, crop and scale to world units.
//!
//! A [`Renderer`] owns everything a frame touches (FFT plans, slice and
//! image buffers, per-thread scratch), built when the image geometry is
//! set; [`Renderer::render`] then allocates nothing.
//!
//! ## The frame
//! Slice bin `(k, l)` is the frequency `k du right + l dv up'` with
//! `du = 1/(mu P)`; only `k in [0, mu/2]` is sliced (the projection is
//! real). Frequencies outside the volume's Nyquist box are zero, and every
//! sample is multiplied by the band-edge window ([`crate::window`]): the
//! volume factor per sample, the image factor with the column and row
//! phases. The image FFT grid is `mu x mv` (even, 5-smooth) with pixel size
//! `P`; its period `mu P` holds the image, the projected volume and a margin
//! ([`crate::window::frame_margin`]) that keeps the window's tails from the
//! neighbouring copies below the spectrum's band tolerance, so a pixel does
//! not depend on the image size beyond it. The image is the projection of
//! the volume interpolated with the windowed-sinc kernel, filtered by the
//! image factor of the window and sampled at the pixel centres; on data
//! with no spectrum beyond 0.64 of either Nyquist frequency that is the
//! band-limited projection itself ([`alias_free_pixel_size`] says when the
//! image band holds the volume's).

use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::DVec3;
use num_complex::Complex;
use rayon::prelude::*;
use realfft::{ComplexToReal, RealFftPlanner};
use rustfft::{Fft, FftPlanner};
use thiserror::Error;

use crate::geometry::{ImageGeometry, View};
use crate::image::Image;
use crate::real::Real;
use crate::simd::{SimdLevel, Token};
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
use crate::slice::Lanes;
use crate::slice::{with_width, Gatherer, Portable, MAX_TERMS};
use crate::spectrum::{next_fast_even, SpectralVolume};
use crate::window;

/// Errors from rendering a frame.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RenderError {
    /// The output image does not match the renderer's geometry.
    #[error("output image is {got_w}x{got_h}, the renderer is set up for {want_w}x{want_h}")]
    ImageSize {
        /// Output width.
        got_w: usize,
        /// Output height.
        got_h: usize,
        /// Expected width.
        want_w: usize,
        /// Expected height.
        want_h: usize,
    },
    /// The CPU does not run the SIMD level asked for.
    #[error("this CPU does not run the {level} SIMD level (it runs: {})", SimdLevel::available().iter().map(|l| l.name()).collect::<Vec<_>>().join(", "))]
    SimdUnavailable {
        /// The level asked for.
        level: SimdLevel,
    },
    /// A batch's output does not hold one image per view.
    #[error("the output holds {got} values; {views} views of {width}x{height} need {}", views * width * height)]
    BatchSize {
        /// Values in the output.
        got: usize,
        /// Views in the batch.
        views: usize,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// The number of term weights does not match the spectrum's terms.
    #[error("{got} term weights given, the spectrum has {want} terms")]
    TermCount {
        /// Weights given.
        got: usize,
        /// Terms in the spectrum.
        want: usize,
    },
    /// Too many terms for one spectral volume.
    #[error("{0} terms exceed the limit of {MAX_TERMS}")]
    TooManyTerms(usize),
    /// A frame parameter is out of range or not finite.
    #[error("{name} = {value} is out of range: {expected}")]
    BadParameter {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
}

/// How a term enters the frame: its slice is multiplied by
/// `constant + 2 pi i (gradient . w)` before the terms are summed. The
/// second part is a derivative of the term in space (`gradient . grad f`),
/// which costs nothing extra in the frequency domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TermWeight {
    /// Real weight of the term itself.
    pub constant: f64,
    /// Weight vector of the term's spatial gradient.
    pub gradient: DVec3,
}

impl TermWeight {
    /// The term itself with weight `c`.
    pub const fn constant(c: f64) -> Self {
        Self {
            constant: c,
            gradient: DVec3::ZERO,
        }
    }
}

/// What a frame integrates along each ray: the weighted sum of the terms,
/// optionally depth-cued.
///
/// The emission is `g(x) sum_t (c_t f_t(x) + g_t . grad (G_s * f_t)(x))`
/// with `G_s` an isotropic Gaussian of std `gradient_smoothing` (world
/// units; 0 for none), applied to the gradient parts only, and the depth
/// cue `g(x) = 1 - C (view . x + R) / (2R)` with `R` the volume's bounding
/// radius: the front of the bounding sphere is weighted 1, the back
/// `1 - C`. Because `g` is linear in `x`, it is a derivative of the
/// spectrum along the view direction, taken with the kernel's derivative
/// on the same stencil: no extra volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Emission<'a> {
    /// One weight per term of the spectrum.
    pub weights: &'a [TermWeight],
    /// Std of the Gaussian applied to the gradient parts, world units.
    pub gradient_smoothing: f64,
    /// Depth-cue strength `C` in `[0, 1]`; 0 turns it off.
    pub depth_cue: f64,
}

impl<'a> Emission<'a> {
    /// The plain weighted sum of the terms (no depth cue, no smoothing).
    pub fn new(weights: &'a [TermWeight]) -> Self {
        Self {
            weights,
            gradient_smoothing: 0.0,
            depth_cue: 0.0,
        }
    }

    /// Checks the emission against a spectrum of `terms` terms: the depth
    /// cue in `[0, 1]`, finite non-negative smoothing, finite weights, one
    /// weight per term, at most [`MAX_TERMS`] terms. Every renderer (CPU
    /// or GPU) calls this before a frame.
    pub fn validate(&self, terms: usize) -> Result<(), RenderError> {
        let cue = self.depth_cue;
        if !(0.0..=1.0).contains(&cue) {
            return Err(RenderError::BadParameter {
                name: "depth cue",
                value: cue,
                expected: "between 0 and 1",
            });
        }
        let smooth = self.gradient_smoothing;
        if !(smooth.is_finite() && smooth >= 0.0) {
            return Err(RenderError::BadParameter {
                name: "gradient smoothing",
                value: smooth,
                expected: "finite and >= 0",
            });
        }
        if let Some(w) = self
            .weights
            .iter()
            .find(|w| !(w.constant.is_finite() && w.gradient.is_finite()))
        {
            return Err(RenderError::BadParameter {
                name: "term weight",
                value: if w.constant.is_finite() { f64::NAN } else { w.constant },
                expected: "finite constant and gradient",
            });
        }
        if terms > MAX_TERMS {
            return Err(RenderError::TooManyTerms(terms));
        }
        if self.weights.len() != terms {
            return Err(RenderError::TermCount {
                got: self.weights.len(),
                want: terms,
            });
        }
        Ok(())
    }
}

/// The largest pixel size at which the image's Nyquist band holds the whole
/// spectrum of the volume along both image axes: `1 / sum_a |e_a| / s_a`,
/// minimised over `e = right, up'`. With coarser pixels FVR's image is the
/// projection low-passed at the image Nyquist (ideal anti-aliasing), which
/// differs from point line integrals where the projection has detail
/// finer than a pixel.
pub fn alias_free_pixel_size(view: &View, spacing: [f64; 3]) -> f64 {
    let band = |e: DVec3| (e.x.abs() / spacing[0]) + (e.y.abs() / spacing[1]) + (e.z.abs() / spacing[2]);
    1.0 / band(view.right()).max(band(view.up()))
}

/// Wall-clock time of each stage of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameTimings {
    /// Slicing and term combination.
    pub slice: Duration,
    /// Inverse 2D FFT.
    pub inverse_fft: Duration,
    /// Crop, scale and background.
    pub finish: Duration,
}

impl FrameTimings {
    /// Whole frame.
    pub fn total(&self) -> Duration {
        self.slice + self.inverse_fft + self.finish
    }
}

/// The FFT grid of a frame, derived from the image geometry and the volume's extent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameGrid {
    /// Image geometry.
    pub image: ImageGeometry,
    /// FFT size along image-right.
    pub mu: usize,
    /// FFT size along image-up.
    pub mv: usize,
}

impl FrameGrid {
    /// The smallest fast grid whose period holds the image, the projected
    /// volume (bounding sphere of `radius`) and `margin` world units between
    /// them and the nearest copy.
    pub fn new(image: ImageGeometry, radius: f64, margin: f64) -> Self {
        let p = image.pixel_size;
        let margin = if margin.is_finite() { margin.max(0.0) } else { 0.0 };
        let need = |side: usize| {
            let r = ((radius + margin) / p).ceil() as usize;
            next_fast_even(side.max(r + side.div_ceil(2) + 2))
        };
        Self {
            image,
            mu: need(image.width),
            mv: need(image.height),
        }
    }
}

impl FrameGrid {
    /// The grid of a spectrum's frames: the margin meets the spectrum's band
    /// tolerance ([`SpectralVolume::band_tolerance`]) for its spacing and
    /// the image's pixel size.
    pub fn for_spectrum(image: ImageGeometry, facts: &SpectrumFacts) -> Self {
        Self::for_tolerance(image, facts.bounding_radius, facts.spacing, facts.band_tolerance)
    }

    /// The grid whose margin meets `band_tolerance` for a volume of
    /// `spacing` and bounding sphere `radius` (what [`FrameGrid::for_spectrum`]
    /// gives, from a plan before any spectrum exists).
    pub fn for_tolerance(image: ImageGeometry, radius: f64, spacing: [f64; 3], band_tolerance: f64) -> Self {
        let margin = window::frame_margin(band_tolerance, spacing, image.pixel_size);
        Self::new(image, radius, margin)
    }

    /// Slice samples a frame of `view` computes for a volume of `spacing`:
    /// the bins of the half plane `k in [0, mu/2]` inside the volume's
    /// Nyquist box (the rest are zero), each one stencil gather.
    pub fn slice_samples(&self, view: &View, spacing: [f64; 3]) -> u64 {
        let p = self.image.pixel_size;
        let (du, dv) = (1.0 / (self.mu as f64 * p), 1.0 / (self.mv as f64 * p));
        let half = (self.mv / 2) as i64;
        let (right, up) = (view.right(), view.up());
        // In cycles per sample the box is |u_a| <= 1/2.
        let step = [up.x * dv * spacing[0], up.y * dv * spacing[1], up.z * dv * spacing[2]];
        (0..=self.mu / 2)
            .map(|k| {
                let w = right * (k as f64 * du);
                let u0 = [w.x * spacing[0], w.y * spacing[1], w.z * spacing[2]];
                let (lo, hi) = inside_range(u0, step, [0.5; 3], half);
                (hi - lo + 1).max(0) as u64
            })
            .sum()
    }
}

/// What a spectrum contributes to a frame's constants: enough for a
/// renderer that holds only an upload of the spectrum (the GPU path).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectrumFacts {
    /// Padded grid `(mx, my, mz)`.
    pub grid: [usize; 3],
    /// The stored band, [`SpectrumShape::band`](crate::spectrum::SpectrumShape::band).
    pub band: [usize; 3],
    /// Voxel spacing.
    pub spacing: [f64; 3],
    /// [`SpectralVolume::center_shift`].
    pub center_shift: [f64; 3],
    /// [`SpectralVolume::bounding_radius`].
    pub bounding_radius: f64,
    /// The largest term scale (coefficients are relative to it).
    pub scale_ref: f64,
    /// [`SpectralVolume::band_tolerance`].
    pub band_tolerance: f64,
    /// [`SpectralVolume::skip_edge`].
    pub skip_edge: f64,
}

impl SpectrumFacts {
    /// The facts of `spec`.
    pub fn of<T: Real>(spec: &SpectralVolume<T>) -> Self {
        Self {
            grid: spec.shape().grid,
            band: spec.shape().band,
            spacing: spec.spacing(),
            center_shift: spec.center_shift(),
            bounding_radius: spec.bounding_radius(),
            scale_ref: spec.terms().iter().fold(0.0f64, |m, t| m.max(t.scale)),
            band_tolerance: spec.band_tolerance(),
            skip_edge: spec.skip_edge(),
        }
    }
}

/// A term's coefficient on the slice: `constant + i G (per_k k + per_l l)`,
/// and `beta` for the depth cue's gradient part (see
/// `SliceConstants`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TermCoef {
    /// Real weight, relative to the largest term scale.
    pub constant: f64,
    /// Gradient part per slice column.
    pub per_k: f64,
    /// Gradient part per signed slice row.
    pub per_l: f64,
    /// Depth cue of the gradient part.
    pub beta: f64,
}

/// The per-frame constants of a slice, in f64: the phases, the term
/// coefficients, the depth cue and the gradient smoothing. Every renderer
/// (the CPU one here, the GPU mirror) derives its frame from these, so the
/// two compute the same frame.
///
/// With `I_t` the interpolated term and `J_t` its derivative along the
/// view, each term enters the slice as
/// `(c_t + i G g_t.w') (a0 I_t + i a1 J_t) + G beta_t I_t`, where
/// `G = exp(-2 pi^2 s^2 |w|^2)` is the gradient smoothing (separable on the
/// slice: a k factor times an l factor), `a0 = 1 - C/2 - C (d.shift)/D`,
/// `a1 = -C / (2 pi D)` and `beta_t = C (g_t . d) / D`, `D = 2R`. The
/// phases are the half-voxel offset of even axes and the half-pixel offset
/// of even image sides, both linear in frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
#[doc(hidden)]
pub struct SliceConstants {
    /// Frequency step per slice column and row (cycles per world unit).
    pub du: f64,
    /// See `du`.
    pub dv: f64,
    /// The phase of column `k` is `exp(2 pi i k theta_u)`, of signed row `l` `exp(2 pi i l theta_v)`.
    pub theta_u: f64,
    /// See `theta_u`.
    pub theta_v: f64,
    /// `mv / 2`: signed rows run over `[-half_v, half_v]`.
    pub half_v: i64,
    /// World frequency to grid coordinates, per axis.
    pub to_grid: [f64; 3],
    /// Grid step per slice row.
    pub step: [f64; 3],
    /// Depth cue constants (`a0 = 1`, `a1 = 0` without one).
    pub a0: f64,
    /// See `a0`.
    pub a1: f64,
    /// The view direction in grid units (for the kernel derivative).
    pub dgrid: [f64; 3],
    /// Whether the depth cue is on.
    pub depth_cue: bool,
    /// `2 / M_a`: grid coordinates to units of the volume's Nyquist
    /// frequency, for the window's volume factor.
    pub inv_half: [f64; 3],
    cue: f64,
    depth: f64,
    pixel_size: f64,
    smoothing: f64,
    scale_ref: f64,
    voxel_volume: f64,
    /// The frame grid row of image row 0 (`ceil(H / 2) - 1`).
    top: i64,
    /// Image columns left of the grid's column 0 (`W / 2`).
    half_w: usize,
    right: DVec3,
    up: DVec3,
    dir: DVec3,
    half_grid: [f64; 3],
    /// Half-widths of the window's pass box in grid cells (`PASS M_a / 2`):
    /// inside it the volume factor is 1.
    pass_grid: [f64; 3],
}

impl SliceConstants {
    /// The constants of a frame of `view` on `grid` of `emission` (already
    /// validated with [`Emission::validate`]).
    pub fn new(facts: &SpectrumFacts, grid: &FrameGrid, view: &View, emission: &Emission<'_>) -> Self {
        let img = grid.image;
        let (mu, mv) = (grid.mu, grid.mv);
        let p = img.pixel_size;
        let du = 1.0 / (mu as f64 * p);
        let dv = 1.0 / (mv as f64 * p);
        let (right, up, dir) = (view.right(), view.up(), view.direction());
        let (eps, s) = (facts.center_shift, facts.spacing);
        let shift = DVec3::new(eps[0] * s[0], eps[1] * s[1], eps[2] * s[2]);
        let delta_u = if img.width % 2 == 0 { 0.5 } else { 0.0 };
        let delta_v = if img.height % 2 == 0 { 0.5 } else { 0.0 };
        let tau = 2.0 * std::f64::consts::PI;
        let cue = emission.depth_cue;
        let depth = 2.0 * facts.bounding_radius;
        let g = facts.grid;
        let to_grid = [s[0] * g[0] as f64, s[1] * g[1] as f64, s[2] * g[2] as f64];
        let step_w = up * dv;
        Self {
            du,
            dv,
            theta_u: delta_u / mu as f64 - du * right.dot(shift),
            theta_v: delta_v / mv as f64 - dv * up.dot(shift),
            half_v: (mv / 2) as i64,
            to_grid,
            step: [step_w.x * to_grid[0], step_w.y * to_grid[1], step_w.z * to_grid[2]],
            a0: 1.0 - cue / 2.0 - cue * dir.dot(shift) / depth,
            a1: -cue / (tau * depth),
            dgrid: [dir.x * to_grid[0], dir.y * to_grid[1], dir.z * to_grid[2]],
            depth_cue: cue > 0.0,
            inv_half: g.map(|m| 2.0 / m as f64),
            cue,
            depth,
            pixel_size: p,
            smoothing: emission.gradient_smoothing,
            scale_ref: facts.scale_ref,
            voxel_volume: s.iter().product(),
            top: img.height.div_ceil(2) as i64 - 1,
            half_w: img.width / 2,
            right,
            up,
            dir,
            // The in-box range stops where the window falls below its
            // skip level (window::skip_edge), or at the stored band.
            half_grid: std::array::from_fn(|a| (facts.band[a] as f64).min(facts.skip_edge * g[a] as f64 / 2.0)),
            pass_grid: g.map(|m| window::PASS * m as f64 / 2.0),
        }
    }

    /// The coefficient of a term of `scale` with `weight`.
    pub fn term_coef(&self, weight: &TermWeight, scale: f64) -> TermCoef {
        let r = scale / self.scale_ref;
        let g = weight.gradient * (2.0 * std::f64::consts::PI * r);
        TermCoef {
            constant: weight.constant * r,
            per_k: g.dot(self.right) * self.du,
            per_l: g.dot(self.up) * self.dv,
            beta: self.cue * (weight.gradient * r).dot(self.dir) / self.depth,
        }
    }

    /// The largest term scale: the image is scaled back by it.
    pub fn scale_ref(&self) -> f64 {
        self.scale_ref
    }

    /// What the finish pass needs, the CPU's and the GPU's alike: the
    /// inverse FFT's scale to world units (`du dv V scale_ref`), the
    /// background the frame's `weights` give the terms of `backgrounds`
    /// (added back along each ray's depth-cued chord), and where image row
    /// 0 and column 0 sit on the frame grid.
    pub fn finish(&self, weights: &[TermWeight], backgrounds: impl IntoIterator<Item = f64>) -> FinishConstants {
        FinishConstants {
            scale: self.du * self.dv * self.voxel_volume * self.scale_ref,
            background: weights.iter().zip(backgrounds).map(|(w, b)| w.constant * b).sum(),
            top: self.top,
            half_w: self.half_w,
        }
    }

    /// The depth cue as `g(t) = g0 - g1 t` along a ray (t = view . x):
    /// `(1 - C/2, C/D)`, `(1, 0)` without one.
    pub fn cue_line(&self) -> (f64, f64) {
        (1.0 - self.cue / 2.0, self.cue / self.depth)
    }

    /// Phase of slice column `k` times the window's image factor there,
    /// `T(2 P k du) = T(2k / mu)`.
    pub fn phase_u(&self, k: usize) -> Complex<f64> {
        let w = window::taper(2.0 * k as f64 * self.du * self.pixel_size);
        Complex::from_polar(w, 2.0 * std::f64::consts::PI * k as f64 * self.theta_u)
    }

    /// Phase of signed slice row `l` times the window's image factor there.
    pub fn phase_v(&self, l: i64) -> Complex<f64> {
        let w = window::taper(2.0 * l as f64 * self.dv * self.pixel_size);
        Complex::from_polar(w, 2.0 * std::f64::consts::PI * l as f64 * self.theta_v)
    }

    /// The window's volume factor at grid coordinates `u`.
    #[inline(always)]
    pub fn volume_window(&self, u: [f64; 3]) -> f64 {
        window::volume_factor(u, self.inv_half)
    }

    /// Gradient smoothing factor of column `k`.
    pub fn gauss_u(&self, k: usize) -> f64 {
        self.gauss(k as f64 * self.du)
    }

    /// Gradient smoothing factor of signed row `l`.
    pub fn gauss_v(&self, l: i64) -> f64 {
        self.gauss(l as f64 * self.dv)
    }

    fn gauss(&self, f: f64) -> f64 {
        let s = self.smoothing;
        (-2.0 * std::f64::consts::PI.powi(2) * s * s * f * f).exp()
    }

    /// Column `k`'s grid coordinates at row 0 and its in-box signed row
    /// range `[lo, hi]` (empty when `lo > hi`).
    pub fn column(&self, k: usize) -> ([f64; 3], i64, i64) {
        let w = self.right * (k as f64 * self.du);
        let u0 = [w.x * self.to_grid[0], w.y * self.to_grid[1], w.z * self.to_grid[2]];
        let (lo, hi) = inside_range(u0, self.step, self.half_grid, self.half_v);
        (u0, lo, hi)
    }

    /// The signed row range of the column from `u0` inside the window's pass
    /// box, where the volume factor is 1 (empty when `lo > hi`).
    pub fn pass_range(&self, u0: [f64; 3]) -> (i64, i64) {
        inside_range(u0, self.step, self.pass_grid, self.half_v)
    }
}

/// Preallocated per-frame state for one image geometry.
struct FrameBuffers<T: Real> {
    grid: FrameGrid,
    /// Slice, `[k][l]`, `ku * mv`, then the v-inverse in place.
    slice: Vec<Complex<T>>,
    /// Transposed rows `[b][k]`, `mv * ku`.
    rows: Vec<Complex<T>>,
    /// Real image grid `[b][a]`, `mv * mu`.
    real: Vec<T>,
    ifft_v: Arc<dyn Fft<T>>,
    c2r: Arc<dyn ComplexToReal<T>>,
    scratch_v: Vec<Vec<Complex<T>>>,
    scratch_c2r: Vec<Vec<Complex<T>>>,
    phase_u: Vec<Complex<T>>,
    phase_v: Vec<Complex<T>>,
    /// Gradient smoothing per slice column and per signed row.
    gauss_u: Vec<f64>,
    gauss_v: Vec<f64>,
}

/// Column blocks per parallel slice task, and rows per tile.
const K_BLOCK: usize = 16;
const L_BLOCK: usize = 32;
/// How many samples ahead along a slice row the SIMD levels prefetch a
/// stencil (2, 8 and 16 measured on one thread, SH order 2 with es4: 8
/// and 16 alike, 2 gained less).
const PREFETCH_AHEAD: i64 = 16;

impl<T: Real> FrameBuffers<T> {
    fn new(grid: FrameGrid) -> Self {
        let (mu, mv) = (grid.mu, grid.mv);
        let ku = mu / 2 + 1;
        let zero = Complex::new(T::zero(), T::zero());
        let ifft_v = FftPlanner::<T>::new().plan_fft_inverse(mv);
        let c2r = RealFftPlanner::<T>::new().plan_fft_inverse(mu);
        let chunks = (rayon::current_num_threads() * 4).max(1);
        let scratch_v = (0..chunks)
            .map(|_| vec![zero; ifft_v.get_inplace_scratch_len()])
            .collect();
        let scratch_c2r = (0..chunks).map(|_| c2r.make_scratch_vec()).collect();
        Self {
            grid,
            slice: vec![zero; ku * mv],
            rows: vec![zero; mv * ku],
            real: vec![T::zero(); mv * mu],
            ifft_v,
            c2r,
            scratch_v,
            scratch_c2r,
            phase_u: vec![zero; ku],
            phase_v: vec![zero; mv + 1],
            gauss_u: vec![1.0; ku],
            gauss_v: vec![1.0; mv + 1],
        }
    }
}

/// Renders views of one spectral volume. Build once per (volume, plan),
/// call [`Renderer::set_geometry`] when the image size or zoom changes and
/// [`Renderer::render`] per frame.
pub struct Renderer<T: Real> {
    spectrum: Arc<SpectralVolume<T>>,
    frame: FrameBuffers<T>,
    /// The SIMD level the slice runs at ([`SimdLevel::detect`] by default).
    token: Token,
}

impl<T: Real> Renderer<T> {
    /// A renderer for `spectrum` producing images of `image` geometry.
    pub fn new(spectrum: Arc<SpectralVolume<T>>, image: ImageGeometry) -> Self {
        let grid = FrameGrid::for_spectrum(image, &SpectrumFacts::of(&*spectrum));
        Self {
            spectrum,
            frame: FrameBuffers::new(grid),
            token: Token::new(SimdLevel::detect()).unwrap_or(Token::Portable),
        }
    }

    /// Runs the slice at `level` (every level renders the same frame to
    /// `f32` rounding; [`SimdLevel::detect`] picks the fastest).
    pub fn set_simd(&mut self, level: SimdLevel) -> Result<(), RenderError> {
        self.token = Token::new(level).ok_or(RenderError::SimdUnavailable { level })?;
        Ok(())
    }

    /// The SIMD level the slice runs at.
    pub fn simd(&self) -> SimdLevel {
        self.token.level()
    }

    /// Changes the image geometry (reallocates the frame buffers if it differs).
    pub fn set_geometry(&mut self, image: ImageGeometry) {
        if image != self.frame.grid.image {
            self.frame = FrameBuffers::new(FrameGrid::for_spectrum(image, &SpectrumFacts::of(&*self.spectrum)));
        }
    }

    /// The image geometry frames are rendered at.
    pub fn geometry(&self) -> ImageGeometry {
        self.frame.grid.image
    }

    /// The frame's FFT grid.
    pub fn frame_grid(&self) -> FrameGrid {
        self.frame.grid
    }

    /// The spectral volume.
    pub fn spectrum(&self) -> &Arc<SpectralVolume<T>> {
        &self.spectrum
    }

    /// A zero image of the renderer's geometry.
    pub fn new_image(&self) -> Image {
        let g = self.frame.grid.image;
        Image::new(g.width, g.height)
    }

    /// Renders `view` with one weight per term into `out`. Allocates nothing.
    pub fn render(
        &mut self,
        view: &View,
        weights: &[TermWeight],
        out: &mut Image,
    ) -> Result<FrameTimings, RenderError> {
        self.render_emission(view, &Emission::new(weights), out)
    }

    /// Renders `view` of `emission` into `out`. Allocates nothing.
    pub fn render_emission(
        &mut self,
        view: &View,
        emission: &Emission<'_>,
        out: &mut Image,
    ) -> Result<FrameTimings, RenderError> {
        let spec = &*self.spectrum;
        let nt = spec.shape().terms;
        emission.validate(nt)?;
        let weights = emission.weights;
        let f = &mut self.frame;
        let img = f.grid.image;
        if out.width() != img.width || out.height() != img.height {
            return Err(RenderError::ImageSize {
                got_w: out.width(),
                got_h: out.height(),
                want_w: img.width,
                want_h: img.height,
            });
        }
        let t0 = Instant::now();
        let (mu, mv) = (f.grid.mu, f.grid.mv);
        let ku = mu / 2 + 1;
        let sc = SliceConstants::new(&SpectrumFacts::of(spec), &f.grid, view, emission);
        let half_v = sc.half_v;
        for (k, ph) in f.phase_u.iter_mut().enumerate() {
            let c = sc.phase_u(k);
            *ph = Complex::new(T::cast(c.re), T::cast(c.im));
        }
        for (i, ph) in f.phase_v.iter_mut().enumerate() {
            let c = sc.phase_v(i as i64 - half_v);
            *ph = Complex::new(T::cast(c.re), T::cast(c.im));
        }
        let mut coef = [TermCoef::default(); MAX_TERMS];
        for (t, w) in weights.iter().enumerate() {
            coef[t] = sc.term_coef(w, spec.terms()[t].scale);
        }
        for (k, gk) in f.gauss_u.iter_mut().enumerate() {
            *gk = sc.gauss_u(k);
        }
        for (i, gl) in f.gauss_v.iter_mut().enumerate() {
            *gl = sc.gauss_v(i as i64 - half_v);
        }
        let ctx = SliceContext {
            sc: &sc,
            coef: &coef[..nt],
            gauss_u: &f.gauss_u,
            gauss_v: &f.gauss_v,
            mv,
            phase_u: &f.phase_u,
            phase_v: &f.phase_v,
        };
        let token = self.token;
        f.slice
            .par_chunks_mut(K_BLOCK * mv)
            .enumerate()
            .for_each(|(blk, chunk)| slice_chunk(token, spec, &ctx, blk * K_BLOCK, chunk));
        let t1 = Instant::now();

        // Inverse FFT along v for every k (contiguous columns).
        let per = ku.div_ceil(f.scratch_v.len()).max(1);
        let ifft_v = &f.ifft_v;
        f.slice
            .par_chunks_mut(per * mv)
            .zip(f.scratch_v.par_iter_mut())
            .for_each(|(chunk, scratch)| {
                ifft_v.process_with_scratch(chunk, scratch);
            });
        // Transpose to rows along u; the k = 0 and k = mu/2 columns take
        // their real part (the trapezoid rule at the image Nyquist column).
        let slice = &f.slice;
        f.rows.par_chunks_mut(ku).enumerate().for_each(|(b, row)| {
            for (k, r) in row.iter_mut().enumerate() {
                *r = slice[k * mv + b];
            }
            row[0].im = T::zero();
            row[ku - 1].im = T::zero();
        });
        let per = mv.div_ceil(f.scratch_c2r.len()).max(1);
        let c2r = &f.c2r;
        f.rows
            .par_chunks_mut(per * ku)
            .zip(f.real.par_chunks_mut(per * mu))
            .zip(f.scratch_c2r.par_iter_mut())
            .for_each(|((rows, real), scratch)| {
                for (row, out) in rows.chunks_exact_mut(ku).zip(real.chunks_exact_mut(mu)) {
                    c2r.process_with_scratch(row, out, scratch)
                        .expect("Nyquist imaginary parts are zeroed");
                }
            });
        let t2 = Instant::now();

        // Crop, scale, add the background back (constant x chord length).
        let FinishConstants {
            scale: g,
            background,
            top,
            half_w,
        } = sc.finish(weights, spec.terms().iter().map(|t| t.background));
        // The background's depth-cued chord integral: g is linear in t.
        let cue_line = sc.cue_line();
        let wd = img.width;
        let chord = ChordLine::new(view, &img, spec.half_extent());
        let real = &f.real;
        out.data_mut().par_chunks_mut(wd).enumerate().for_each(|(r, orow)| {
            // Column c reads grid index c - W/2 (mod mu): two contiguous runs.
            let b = (top - r as i64).rem_euclid(mv as i64) as usize;
            let src = &real[b * mu..(b + 1) * mu];
            let (left, right) = orow.split_at_mut(half_w);
            for (o, &v) in left.iter_mut().zip(&src[mu - half_w..]) {
                *o = (v.widen() * g) as f32;
            }
            for (o, &v) in right.iter_mut().zip(src) {
                *o = (v.widen() * g) as f32;
            }
            if background != 0.0 {
                chord.add_row(r, background, cue_line, orow);
            }
        });
        let t3 = Instant::now();
        Ok(FrameTimings {
            slice: t1 - t0,
            inverse_fft: t2 - t1,
            finish: t3 - t2,
        })
    }
}

/// The finish pass's constants ([`SliceConstants::finish`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[doc(hidden)]
pub struct FinishConstants {
    /// Grid values times this are world units.
    pub scale: f64,
    /// The density-like constant removed before the FFT, times the weights.
    pub background: f64,
    /// The grid row of image row 0 (rows go down, `v` up).
    pub top: i64,
    /// Image column `c` reads grid column `c - half_w` (mod `mu`).
    pub half_w: usize,
}

/// Chord length of the pixel rays through the volume box, evaluated with
/// the per-axis slab bounds linear in the pixel indices (branch-free, so
/// the per-pixel loop vectorises).
struct ChordLine {
    /// Per axis: ray-parameter slab centre at pixel (0, 0) and its steps per
    /// column and row (zero for an axis parallel to the rays).
    base: [f64; 3],
    dc: [f64; 3],
    dr: [f64; 3],
    /// Half-width of each slab in ray-parameter units (`h_a / |d_a|`),
    /// infinite for an axis parallel to the rays.
    half: [f64; 3],
    /// Pixel-centre coordinate per axis and its steps, for the parallel
    /// axes' in-slab test.
    o0: [f64; 3],
    oc: [f64; 3],
    or: [f64; 3],
    /// Slab half-width for the in-slab test: `h_a` on parallel axes,
    /// infinite on the others (which always pass).
    h: [f64; 3],
}

impl ChordLine {
    fn new(view: &View, img: &ImageGeometry, h: [f64; 3]) -> Self {
        let d = view.direction().to_array();
        let o0 = img.pixel_center(view, 0, 0).to_array();
        let (pc, pr) = (view.right() * img.pixel_size, -view.up() * img.pixel_size);
        let (oc, or) = (pc.to_array(), pr.to_array());
        let mut s = Self {
            base: [0.0; 3],
            dc: [0.0; 3],
            dr: [0.0; 3],
            half: [f64::INFINITY; 3],
            o0,
            oc,
            or,
            h: [f64::INFINITY; 3],
        };
        for a in 0..3 {
            if d[a].abs() < 1e-300 {
                s.h[a] = h[a];
            } else {
                // The slab centre along the ray is at t = -o_a / d_a.
                s.base[a] = -o0[a] / d[a];
                s.dc[a] = -oc[a] / d[a];
                s.dr[a] = -or[a] / d[a];
                s.half[a] = h[a] / d[a].abs();
            }
        }
        s
    }

    /// Adds `value x integral of (g0 - g1 t) dt` over each pixel's chord
    /// to every pixel of row `r` (`t` the ray parameter, 0 on the image
    /// plane through the origin): the chord length when `g = (1, 0)`.
    fn add_row(&self, r: usize, value: f64, (g0, g1): (f64, f64), row: &mut [f32]) {
        let rf = r as f64;
        let m: [f64; 3] = std::array::from_fn(|a| self.base[a] + rf * self.dr[a]);
        let (d, h) = (self.dc, self.half);
        // The chord is positive where every slab's upper end exceeds every
        // other slab's lower end: six linear conditions in c. Their
        // intersection (widened by a pixel; the loop clamps at zero anyway)
        // is the only run of the row that needs work.
        let (mut lo_c, mut hi_c) = (-1.0f64, row.len() as f64);
        for a in 0..3 {
            for b in 0..3 {
                if a == b || !(h[a].is_finite() && h[b].is_finite()) {
                    continue;
                }
                let alpha = m[a] + h[a] - m[b] + h[b];
                let beta = d[a] - d[b];
                if beta.abs() < 1e-300 {
                    if alpha <= 0.0 {
                        return;
                    }
                } else if beta > 0.0 {
                    lo_c = lo_c.max(-alpha / beta);
                } else {
                    hi_c = hi_c.min(-alpha / beta);
                }
            }
        }
        if lo_c.is_nan() || hi_c.is_nan() || lo_c > hi_c {
            return;
        }
        let c0 = (lo_c.floor() - 1.0).max(0.0) as usize;
        let c1 = ((hi_c.ceil() + 2.0).max(0.0) as usize).min(row.len());
        let parallel = self.h.iter().any(|h| h.is_finite());
        if !parallel {
            // chord(c) = min_a U_a(c) - max_b L_b(c) with lines U_a, L_a of
            // slope d_a: linear between the crossings of the U lines and of
            // the L lines. Each run between breakpoints is one line.
            let mut cuts = [0.0f64; 8];
            let mut n = 0;
            for (a, b) in [(0, 1), (0, 2), (1, 2)] {
                let slope = d[b] - d[a];
                if slope.abs() > 1e-300 {
                    cuts[n] = (m[a] - m[b] + h[a] - h[b]) / slope;
                    cuts[n + 1] = (m[a] - m[b] - h[a] + h[b]) / slope;
                    n += 2;
                }
            }
            let cuts = &mut cuts[..n];
            cuts.sort_unstable_by(f64::total_cmp);
            let mut start = c0;
            for cut in cuts.iter().map(Some).chain([None]) {
                let end = match cut {
                    // Pixels strictly before the cut use this run's line.
                    Some(x) => (x.ceil().max(0.0) as usize).clamp(start, c1),
                    None => c1,
                };
                if end > start {
                    let mid = (start + end - 1) as f64 * 0.5;
                    let ua = (0..3)
                        .min_by(|&x, &y| (m[x] + h[x] + d[x] * mid).total_cmp(&(m[y] + h[y] + d[y] * mid)))
                        .unwrap_or(0);
                    let lb = (0..3)
                        .max_by(|&x, &y| (m[x] - h[x] + d[x] * mid).total_cmp(&(m[y] - h[y] + d[y] * mid)))
                        .unwrap_or(0);
                    let (a0, a1) = (m[ua] + h[ua] - m[lb] + h[lb], d[ua] - d[lb]);
                    // Chord midpoint t, linear on the run too.
                    let (b0, b1) = (0.5 * (m[ua] + h[ua] + m[lb] - h[lb]), 0.5 * (d[ua] + d[lb]));
                    for (c, o) in row[start..end].iter_mut().enumerate() {
                        let cf = (start + c) as f64;
                        let chord = a0 + a1 * cf;
                        let chord = if chord > 0.0 { chord } else { 0.0 };
                        let weight = g0 - g1 * (b0 + b1 * cf);
                        *o = (*o as f64 + value * chord * weight) as f32;
                    }
                    start = end;
                }
            }
            return;
        }
        let max = |x: f64, y: f64| if x > y { x } else { y };
        let min = |x: f64, y: f64| if x < y { x } else { y };
        for (c, o) in row.iter_mut().enumerate().take(c1).skip(c0) {
            let cf = c as f64;
            let (m0, m1, m2) = (m[0] + cf * d[0], m[1] + cf * d[1], m[2] + cf * d[2]);
            let lo = max(max(m0 - h[0], m1 - h[1]), m2 - h[2]);
            let hi = min(min(m0 + h[0], m1 + h[1]), m2 + h[2]);
            let mut chord = max(hi - lo, 0.0) * (g0 - g1 * 0.5 * (hi + lo));
            if parallel {
                // Rays parallel to a face: inside that slab or not at all.
                for a in 0..3 {
                    if (self.o0[a] + cf * self.oc[a] + rf * self.or[a]).abs() > self.h[a] {
                        chord = 0.0;
                    }
                }
            }
            *o = (*o as f64 + value * chord) as f32;
        }
    }
}

/// What every slice task reads (public only for [`Real::slice_simd`]).
#[doc(hidden)]
pub struct SliceContext<'a, T: Real> {
    sc: &'a SliceConstants,
    coef: &'a [TermCoef],
    gauss_u: &'a [f64],
    gauss_v: &'a [f64],
    mv: usize,
    phase_u: &'a [Complex<T>],
    phase_v: &'a [Complex<T>],
}

/// The signed range `[lo, hi]` of `l` for which `u0 + l step` stays in the
/// Nyquist box `|u_a| <= M_a / 2`, clipped to `[-half, half]`.
fn inside_range(u0: [f64; 3], step: [f64; 3], half_grid: [f64; 3], half: i64) -> (i64, i64) {
    let mut lo = -half as f64;
    let mut hi = half as f64;
    for a in 0..3 {
        let lim = half_grid[a] * (1.0 + 1e-12);
        if step[a].abs() < 1e-300 {
            if u0[a].abs() > lim {
                return (1, 0);
            }
        } else {
            let t1 = (-lim - u0[a]) / step[a];
            let t2 = (lim - u0[a]) / step[a];
            lo = lo.max(t1.min(t2));
            hi = hi.min(t1.max(t2));
        }
    }
    (lo.ceil() as i64, hi.floor() as i64)
}

/// Slices `chunk` at the level of `token`: `f32` spectra with kernels of
/// 2, 4 or 6 taps (trilinear, Keys cubic, es4 and es6: the default plan
/// and the 1e-5 one) and up to four vectors of terms per cell (eight of
/// NEON's four lanes) take the
/// vector loops, the rest the portable ones (each combination compiled
/// is a copy of the slice loop, so only the common ones are).
fn slice_chunk<T: Real>(
    token: Token,
    spec: &SpectralVolume<T>,
    ctx: &SliceContext<'_, T>,
    k0: usize,
    chunk: &mut [Complex<T>],
) {
    if T::slice_simd(token, spec, ctx, k0, chunk) {
        return;
    }
    portable_chunk(spec, ctx, k0, chunk)
}

/// The vector loops for an `f32` spectrum at the level of `token`
/// (`false` for the portable level). Not generic, so its copies of the
/// slice loop compile once, here, and not again in every crate that
/// renders.
#[inline(never)]
pub(crate) fn slice_simd_f32(
    token: Token,
    spec: &SpectralVolume<f32>,
    ctx: &SliceContext<'_, f32>,
    k0: usize,
    chunk: &mut [Complex<f32>],
) -> bool {
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    {
        // The trait's `vectorize` (the tokens' own takes a closure).
        use pulp::Simd;
        let data: &[f32] = bytemuck::cast_slice(spec.data());
        let op = SliceOp {
            spec,
            ctx,
            k0,
            chunk,
            data,
        };
        match token {
            #[cfg(target_arch = "x86_64")]
            Token::Avx2(s) => Simd::vectorize(s, op),
            #[cfg(target_arch = "x86_64")]
            Token::Avx512(s) => Simd::vectorize(s, op),
            #[cfg(target_arch = "aarch64")]
            Token::Neon(s) => Simd::vectorize(s, op),
            Token::Portable => return false,
        }
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        let _ = (token, spec, ctx, k0, chunk);
        false
    }
}

/// The portable loops: shading models' term counts with the fast kernels
/// get loops over terms fixed at compile time. Never inlined, so that the
/// SIMD levels' fallbacks share this one copy.
#[inline(never)]
fn portable_chunk<T: Real>(spec: &SpectralVolume<T>, ctx: &SliceContext<'_, T>, k0: usize, chunk: &mut [Complex<T>]) {
    let (width, nt) = (spec.kernel().width(), spec.shape().terms);
    match (width, nt) {
        (2, 1) => slice_block::<T, 1, _>(spec, ctx, k0, chunk, Portable::<2, 1>),
        (2, 2) => slice_block::<T, 2, _>(spec, ctx, k0, chunk, Portable::<2, 2>),
        (2, 7) => slice_block::<T, 7, _>(spec, ctx, k0, chunk, Portable::<2, 7>),
        (4, 1) => slice_block::<T, 1, _>(spec, ctx, k0, chunk, Portable::<4, 1>),
        (4, 2) => slice_block::<T, 2, _>(spec, ctx, k0, chunk, Portable::<4, 2>),
        (4, 7) => slice_block::<T, 7, _>(spec, ctx, k0, chunk, Portable::<4, 7>),
        _ => with_width!(width, W, slice_block::<T, 0, _>(spec, ctx, k0, chunk, Portable::<W, 0>)),
    }
}

/// One chunk's slice under a SIMD level's target features.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
struct SliceOp<'a, 'c, T: Real> {
    spec: &'a SpectralVolume<T>,
    ctx: &'a SliceContext<'c, T>,
    k0: usize,
    chunk: &'a mut [Complex<T>],
    data: &'a [f32],
}

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
impl<T: Real> pulp::WithSimd for SliceOp<'_, '_, T> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let SliceOp {
            spec,
            ctx,
            k0,
            chunk,
            data,
        } = self;
        let nv = (2 * spec.shape().terms).div_ceil(S::F32_LANES);
        let hint = crate::simd::CacheHint::new();
        macro_rules! lanes {
            ($w:literal, $nv:literal) => {
                slice_block::<T, 0, _>(spec, ctx, k0, chunk, Lanes::<S, $w, $nv> { simd, data, hint })
            };
        }
        // One term fills two lanes of a vector: the portable loops over
        // taps do better, compiled here with the level's instructions.
        macro_rules! single {
            ($w:literal) => {
                slice_block::<T, 1, _>(spec, ctx, k0, chunk, Portable::<$w, 1>)
            };
        }
        match (spec.kernel().width(), nv) {
            (2, _) if spec.shape().terms == 1 => single!(2),
            (4, _) if spec.shape().terms == 1 => single!(4),
            (6, _) if spec.shape().terms == 1 => single!(6),
            (2, 1) => lanes!(2, 1),
            (2, 2) => lanes!(2, 2),
            (2, 3 | 4) => lanes!(2, 4),
            (4, 1) => lanes!(4, 1),
            (4, 2) => lanes!(4, 2),
            (4, 3 | 4) => lanes!(4, 4),
            (6, 1) => lanes!(6, 1),
            (6, 2) => lanes!(6, 2),
            (6, 3 | 4) => lanes!(6, 4),
            // NEON's 4 lanes: relightable GCHS (14 terms) and SH order 4
            // (16) need up to 8 vectors a cell (x86's levels 4 or 2).
            #[cfg(target_arch = "aarch64")]
            (2, 5..=8) => lanes!(2, 8),
            #[cfg(target_arch = "aarch64")]
            (4, 5..=8) => lanes!(4, 8),
            #[cfg(target_arch = "aarch64")]
            (6, 5..=8) => lanes!(6, 8),
            _ => portable_chunk(spec, ctx, k0, chunk),
        }
    }
}

/// Slices `chunk` (rows `k0..` of the `[k][l]` slice buffer): per column the
/// in-box range is found once, then every sample is one stencil gather,
/// the term combination and the phase. Tiles of `L_BLOCK` keep the
/// stencils of neighbouring samples in cache.
#[inline(always)]
fn slice_block<T: Real, const NT: usize, G: Gatherer<T>>(
    spec: &SpectralVolume<T>,
    ctx: &SliceContext<'_, T>,
    k0: usize,
    chunk: &mut [Complex<T>],
    g: G,
) {
    let mv = ctx.mv;
    let half_v = (mv / 2) as i64;
    let rows_here = chunk.len() / mv;
    let table = spec.kernel_table();
    let step = ctx.sc.step;
    let zero = Complex::new(T::zero(), T::zero());
    let nt = if NT == 0 { ctx.coef.len() } else { NT };
    let single = nt == 1 && ctx.coef[0].per_k == 0.0 && ctx.coef[0].per_l == 0.0;
    // Term coefficients in the working precision: constant, per k, per l, beta.
    let mut cc = [T::zero(); MAX_TERMS];
    let mut ck = [T::zero(); MAX_TERMS];
    let mut cl = [T::zero(); MAX_TERMS];
    let mut cb = [T::zero(); MAX_TERMS];
    for (t, c) in ctx.coef.iter().enumerate() {
        (cc[t], ck[t], cl[t], cb[t]) = (T::cast(c.constant), T::cast(c.per_k), T::cast(c.per_l), T::cast(c.beta));
    }
    let c0 = cc[0];
    let mut acc = [zero; MAX_TERMS];
    let mut u0s = [[0.0f64; 3]; K_BLOCK];
    let mut ranges = [(1i64, 0i64); K_BLOCK];
    let mut passes = [(1i64, 0i64); K_BLOCK];
    for kk in 0..rows_here {
        let (u0, lo, hi) = ctx.sc.column(k0 + kk);
        u0s[kk] = u0;
        ranges[kk] = (lo, hi);
        // Rows strictly inside the pass box skip the window (inside_range
        // widens by 1e-12, so the edges are taken at the full test).
        let (plo, phi) = ctx.sc.pass_range(u0);
        passes[kk] = (plo.saturating_add(1), phi.saturating_sub(1));
    }
    let mut dacc = [zero; MAX_TERMS];
    let sampling = Sampling {
        spec,
        ctx,
        table,
        g,
        step,
        half_v,
        nt,
        single,
        c0,
        cc: &cc,
        ck: &ck,
        cl: &cl,
        cb: &cb,
    };
    for l0 in (0..mv).step_by(L_BLOCK) {
        let l1 = (l0 + L_BLOCK).min(mv);
        for kk in 0..rows_here {
            let k = k0 + kk;
            let (lo, hi) = ranges[kk];
            let pass = passes[kk];
            let u0 = u0s[kk];
            let pu = ctx.phase_u[k];
            let row = &mut chunk[kk * mv + l0..kk * mv + l1];
            for (i, out) in row.iter_mut().enumerate() {
                let l = l0 + i;
                let ls = if l as i64 >= half_v {
                    l as i64 - mv as i64
                } else {
                    l as i64
                };
                let ahead = ls + PREFETCH_AHEAD;
                if ahead >= lo && ahead <= hi {
                    let la = ahead as f64;
                    sampling
                        .g
                        .prefetch(spec, [u0[0] + la * step[0], u0[1] + la * step[1], u0[2] + la * step[2]]);
                }
                let mut v = if ls >= lo && ls <= hi {
                    sample::<T, NT, G>(&sampling, u0, k, ls, pass, &mut acc, &mut dacc)
                } else {
                    zero
                };
                if ls == -half_v {
                    // Image Nyquist row: the mean of both sides.
                    let vp = if half_v >= lo && half_v <= hi {
                        sample::<T, NT, G>(&sampling, u0, k, half_v, pass, &mut acc, &mut dacc)
                    } else {
                        zero
                    };
                    v = (v + vp) * T::cast(0.5);
                }
                *out = v * pu;
            }
        }
    }
}

/// What [`sample`] reads: the slice task's constants.
struct Sampling<'a, 'c, T: Real, G> {
    spec: &'a SpectralVolume<T>,
    ctx: &'a SliceContext<'c, T>,
    table: &'a crate::kernel::KernelTable,
    g: G,
    step: [f64; 3],
    half_v: i64,
    nt: usize,
    single: bool,
    c0: T,
    cc: &'a [T; MAX_TERMS],
    ck: &'a [T; MAX_TERMS],
    cl: &'a [T; MAX_TERMS],
    cb: &'a [T; MAX_TERMS],
}

/// One slice sample: the stencil gather, the term combination and the
/// phase. A function, not a closure, so that it inlines into the SIMD
/// level's target-feature context (a closure keeps its own features).
#[inline(always)]
fn sample<T: Real, const NT: usize, G: Gatherer<T>>(
    s: &Sampling<'_, '_, T, G>,
    u0: [f64; 3],
    k: usize,
    ls: i64,
    pass: (i64, i64),
    acc: &mut [Complex<T>; MAX_TERMS],
    dacc: &mut [Complex<T>; MAX_TERMS],
) -> Complex<T> {
    let Sampling {
        spec,
        ctx,
        table,
        g,
        step,
        half_v,
        nt,
        single,
        c0,
        cc,
        ck,
        cl,
        cb,
    } = *s;
    let zero = Complex::new(T::zero(), T::zero());
    let lf = ls as f64;
    let li = (ls + half_v) as usize;
    let u = [u0[0] + lf * step[0], u0[1] + lf * step[1], u0[2] + lf * step[2]];
    let (kt, lt) = (T::cast(k as f64), T::cast(lf));
    // sum_t c_t X_t + i G sum_t (k ck_t + l cl_t) X_t (+ G sum_t beta_t I_t).
    let v = if ctx.sc.depth_cue {
        let dt = ctx.sc;
        g.gather_with_derivative(spec, table, u, dt.dgrid, acc, dacc);
        let gs = T::cast(ctx.gauss_u[k] * ctx.gauss_v[li]);
        let (a0, a1) = (T::cast(dt.a0), T::cast(dt.a1));
        let (mut sa, mut sg, mut sb) = (zero, zero, zero);
        for t in 0..nt {
            let (a, da) = (acc[t], dacc[t]);
            // a0 I + i a1 J
            let b = Complex::new(a0 * a.re - a1 * da.im, a0 * a.im + a1 * da.re);
            sa = sa + b * cc[t];
            sg = sg + b * (ck[t] * kt + cl[t] * lt);
            sb = sb + a * cb[t];
        }
        sa + (Complex::new(-sg.im, sg.re) + sb) * gs
    } else {
        g.gather(spec, table, u, acc);
        if single {
            acc[0] * c0
        } else {
            let gs = T::cast(ctx.gauss_u[k] * ctx.gauss_v[li]);
            let (mut sa, mut sg) = (zero, zero);
            for t in 0..nt {
                sa = sa + acc[t] * cc[t];
                sg = sg + acc[t] * (ck[t] * kt + cl[t] * lt);
            }
            sa + Complex::new(-sg.im, sg.re) * gs
        }
    };
    // The window's volume factor (1 inside the pass box).
    if ls >= pass.0 && ls <= pass.1 {
        return v * ctx.phase_v[li];
    }
    let win = ctx.sc.volume_window(u);
    if win != 1.0 {
        v * (ctx.phase_v[li] * T::cast(win))
    } else {
        v * ctx.phase_v[li]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::box_chord;

    /// The run-wise chord of every pixel against the direct slab
    /// intersection, for oblique, diagonal and axis-parallel views.
    #[test]
    fn chord_rows_match_direct_intersection() {
        let h = [20.0, 13.5, 31.25];
        let img = ImageGeometry::new(67, 54, 1.1).expect("geometry");
        let views = [
            DVec3::new(1.0, -0.4, -0.3),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(-0.2, 0.9, 0.05),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.0, 1.0, 1.0),
            DVec3::new(1.0, 0.0, 0.0),
        ];
        let mut worst = 0.0f64;
        for d in views {
            let view = View::looking(d).expect("view");
            let chord = ChordLine::new(&view, &img, h);
            let mut row = vec![0.0f32; img.width];
            for r in 0..img.height {
                row.iter_mut().for_each(|v| *v = 0.0);
                chord.add_row(r, 1.0, (1.0, 0.0), &mut row);
                for (c, &got) in row.iter().enumerate() {
                    let want = box_chord(img.pixel_center(&view, c, r), view.direction(), h);
                    worst = worst.max((got as f64 - want).abs() / 70.0);
                }
            }
        }
        println!("chord rows: worst error {worst:.2e} of the longest chord");
        assert!(worst < 1e-6, "chord error {worst:e}");
    }
}
