//! The per-frame stage: slice the spectral volume on the view's plane,
//! combine the terms, inverse 2D FFT, crop and scale to world units.
//!
//! A [`Renderer`] owns everything a frame touches (FFT plans, slice and
//! image buffers, per-thread scratch), built when the image geometry is
//! set; [`Renderer::render`] then allocates nothing.
//!
//! ## The frame
//! The image FFT grid is `mu x mv` (even, 5-smooth) with pixel size `P`, so
//! its period `mu P` exceeds the projected extent of the volume plus the
//! image: no copy of the volume wraps into the image. Slice bin `(k, l)` is
//! the frequency `k du right + l dv up'` with `du = 1/(mu P)`; only
//! `k in [0, mu/2]` is sliced (the projection is real). Frequencies outside
//! the volume's Nyquist box are zero (the band-limited volume), and the
//! image Nyquist bins take the mean of both sides (trapezoid rule), so the
//! image is the band-limited projection sampled at the pixel centres.

use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::DVec3;
use num_complex::Complex;
use rayon::prelude::*;
use realfft::{ComplexToReal, RealFftPlanner};
use rustfft::{Fft, FftPlanner};
use thiserror::Error;

use crate::geometry::{box_chord, ImageGeometry, View};
use crate::image::Image;
use crate::real::Real;
use crate::slice::{gather, with_width, GridMap, MAX_TERMS};
use crate::spectrum::{next_fast_even, SpectralVolume};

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
        Self { constant: c, gradient: DVec3::ZERO }
    }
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
    /// The smallest fast grid whose period holds the image and the projected
    /// volume (bounding sphere of `radius`) without wrap-around.
    pub fn new(image: ImageGeometry, radius: f64) -> Self {
        let p = image.pixel_size;
        let need = |side: usize| {
            let r = (radius / p).ceil() as usize;
            next_fast_even(side.max(r + side.div_ceil(2) + 2))
        };
        Self { image, mu: need(image.width), mv: need(image.height) }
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
    chords: Vec<f32>,
}

/// Column blocks per parallel slice task, and rows per tile.
const K_BLOCK: usize = 8;
const L_BLOCK: usize = 32;

impl<T: Real> FrameBuffers<T> {
    fn new(grid: FrameGrid) -> Self {
        let (mu, mv) = (grid.mu, grid.mv);
        let ku = mu / 2 + 1;
        let zero = Complex::new(T::zero(), T::zero());
        let ifft_v = FftPlanner::<T>::new().plan_fft_inverse(mv);
        let c2r = RealFftPlanner::<T>::new().plan_fft_inverse(mu);
        let chunks = (rayon::current_num_threads() * 4).max(1);
        let scratch_v = (0..chunks).map(|_| vec![zero; ifft_v.get_inplace_scratch_len()]).collect();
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
            chords: vec![0.0; grid.image.width * grid.image.height],
        }
    }
}

/// Renders views of one spectral volume. Build once per (volume, plan),
/// call [`Renderer::set_geometry`] when the image size or zoom changes and
/// [`Renderer::render`] per frame.
pub struct Renderer<T: Real> {
    spectrum: Arc<SpectralVolume<T>>,
    frame: FrameBuffers<T>,
}

impl<T: Real> Renderer<T> {
    /// A renderer for `spectrum` producing images of `image` geometry.
    pub fn new(spectrum: Arc<SpectralVolume<T>>, image: ImageGeometry) -> Self {
        let grid = FrameGrid::new(image, spectrum.bounding_radius());
        Self { spectrum, frame: FrameBuffers::new(grid) }
    }

    /// Changes the image geometry (reallocates the frame buffers if it differs).
    pub fn set_geometry(&mut self, image: ImageGeometry) {
        if image != self.frame.grid.image {
            self.frame = FrameBuffers::new(FrameGrid::new(image, self.spectrum.bounding_radius()));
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
    pub fn render(&mut self, view: &View, weights: &[TermWeight], out: &mut Image) -> Result<FrameTimings, RenderError> {
        let spec = &*self.spectrum;
        let nt = spec.shape().terms;
        if nt > MAX_TERMS {
            return Err(RenderError::TooManyTerms(nt));
        }
        if weights.len() != nt {
            return Err(RenderError::TermCount { got: weights.len(), want: nt });
        }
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
        let p = img.pixel_size;
        let du = 1.0 / (mu as f64 * p);
        let dv = 1.0 / (mv as f64 * p);
        let right = view.right();
        let up = view.up();

        // Phases: the half-voxel offset of even axes and the half-pixel
        // offset of even image sides, both linear in frequency.
        let eps = spec.center_shift();
        let s = spec.spacing();
        let shift = DVec3::new(eps[0] * s[0], eps[1] * s[1], eps[2] * s[2]);
        let delta_u = if img.width % 2 == 0 { 0.5 } else { 0.0 };
        let delta_v = if img.height % 2 == 0 { 0.5 } else { 0.0 };
        let tau = 2.0 * std::f64::consts::PI;
        let theta_u = delta_u / mu as f64 - du * right.dot(shift);
        let theta_v = delta_v / mv as f64 - dv * up.dot(shift);
        for (k, ph) in f.phase_u.iter_mut().enumerate() {
            let c = Complex::from_polar(1.0, tau * k as f64 * theta_u);
            *ph = Complex::new(T::cast(c.re), T::cast(c.im));
        }
        let half_v = (mv / 2) as i64;
        for (i, ph) in f.phase_v.iter_mut().enumerate() {
            let l = i as i64 - half_v;
            let c = Complex::from_polar(1.0, tau * l as f64 * theta_v);
            *ph = Complex::new(T::cast(c.re), T::cast(c.im));
        }

        // Term coefficients, relative to the largest term scale.
        let scale_ref = spec.terms().iter().fold(0.0f64, |m, t| m.max(t.scale));
        let mut coef = [(0.0f64, DVec3::ZERO); MAX_TERMS];
        for (t, w) in weights.iter().enumerate() {
            let r = spec.terms()[t].scale / scale_ref;
            coef[t] = (w.constant * r, w.gradient * (tau * r));
        }
        let coef = &coef[..nt];
        let map = GridMap::new(spec);

        // Slice: parallel over blocks of k, tiles of l inside.
        let phase_u = &f.phase_u;
        let phase_v = &f.phase_v;
        let width = spec.kernel().width();
        f.slice.par_chunks_mut(K_BLOCK * mv).enumerate().for_each(|(blk, chunk)| {
            let k0 = blk * K_BLOCK;
            let rows_here = chunk.len() / mv;
            let zero = Complex::new(T::zero(), T::zero());
            let mut acc = [zero; MAX_TERMS];
            let mut sample = |w: DVec3| -> Complex<f64> {
                let wa = w.to_array();
                if !map.inside(wa) {
                    return Complex::new(0.0, 0.0);
                }
                let u = [wa[0] * map.to_grid[0], wa[1] * map.to_grid[1], wa[2] * map.to_grid[2]];
                with_width!(width, W, gather::<T, W>(spec, u, &mut acc));
                let mut sum = Complex::new(0.0, 0.0);
                for (t, &(c, g)) in coef.iter().enumerate() {
                    let a = Complex::new(acc[t].re.widen(), acc[t].im.widen());
                    sum += a * Complex::new(c, g.dot(w));
                }
                sum
            };
            for l0 in (0..mv).step_by(L_BLOCK) {
                let l1 = (l0 + L_BLOCK).min(mv);
                for kk in 0..rows_here {
                    let k = k0 + kk;
                    let wk = right * (k as f64 * du);
                    let row = &mut chunk[kk * mv..(kk + 1) * mv];
                    for (l, out) in row[l0..l1].iter_mut().enumerate().map(|(i, o)| (i + l0, o)) {
                        let ls = if l as i64 >= half_v { l as i64 - mv as i64 } else { l as i64 };
                        let mut v = sample(wk + up * (ls as f64 * dv)) * phase_u[k].to_f64c() * phase_v[(ls + half_v) as usize].to_f64c();
                        if ls == -half_v {
                            // Image Nyquist row: mean of the two sides.
                            let vp = sample(wk + up * (half_v as f64 * dv))
                                * phase_u[k].to_f64c()
                                * phase_v[(2 * half_v) as usize].to_f64c();
                            v = (v + vp) * 0.5;
                        }
                        *out = Complex::new(T::cast(v.re), T::cast(v.im));
                    }
                }
            }
        });
        let t1 = Instant::now();

        // Inverse FFT along v for every k (contiguous columns).
        let per = ku.div_ceil(f.scratch_v.len()).max(1);
        let ifft_v = &f.ifft_v;
        f.slice.par_chunks_mut(per * mv).zip(f.scratch_v.par_iter_mut()).for_each(|(chunk, scratch)| {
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
                    c2r.process_with_scratch(row, out, scratch).expect("Nyquist imaginary parts are zeroed");
                }
            });
        let t2 = Instant::now();

        // Crop, scale, add the background back (constant x chord length).
        let g = du * dv * spec.voxel_volume() * scale_ref;
        let background: f64 = weights.iter().zip(spec.terms()).map(|(w, t)| w.constant * t.background).sum();
        let (wd, ht) = (img.width, img.height);
        let half_w = (wd / 2) as i64;
        let top = (ht.div_ceil(2) as i64) - 1;
        let dir = view.direction();
        let h = spec.half_extent();
        let real = &f.real;
        let chords = &mut f.chords;
        let add_bg = background != 0.0;
        out.data_mut()
            .par_chunks_mut(wd)
            .zip(chords.par_chunks_mut(wd))
            .enumerate()
            .for_each(|(r, (orow, crow))| {
                let b = (top - r as i64).rem_euclid(mv as i64) as usize;
                let src = &real[b * mu..(b + 1) * mu];
                for (c, (o, ch)) in orow.iter_mut().zip(crow.iter_mut()).enumerate() {
                    let a = (c as i64 - half_w).rem_euclid(mu as i64) as usize;
                    let mut v = src[a].widen() * g;
                    if add_bg {
                        let centre = img.pixel_center(view, c, r);
                        *ch = box_chord(centre, dir, h) as f32;
                        v += background * *ch as f64;
                    }
                    *o = v as f32;
                }
            });
        let t3 = Instant::now();
        Ok(FrameTimings { slice: t1 - t0, inverse_fft: t2 - t1, finish: t3 - t2 })
    }
}

trait ToF64C {
    fn to_f64c(self) -> Complex<f64>;
}
impl<T: Real> ToF64C for Complex<T> {
    #[inline(always)]
    fn to_f64c(self) -> Complex<f64> {
        Complex::new(self.re.widen(), self.im.widen())
    }
}
