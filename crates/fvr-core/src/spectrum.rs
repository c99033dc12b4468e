//! The spectral volume: deapodized, zero-padded, real-FFT'd term volumes,
//! stored as a Hermitian half spectrum with a halo so the slice loop never
//! wraps an index.
//!
//! ## Layout
//! The padded grid is `M = (mx, my, mz)` (even, 5-smooth, at least
//! `sigma * n` per axis). Only `qx >= 0` of the real FFT is kept (the other
//! half is `F(-q) = conj F(q)`). Storage covers the signed index ranges
//! `qx in [-h, Bx + h]`, `qy in [-(By + h), By + h]`,
//! `qz in [-(Bz + h), Bz + h]` with halo `h = ceil(w/2) + 1` and band
//! `B_a = M_a / 2` (the Nyquist box) or less ([`SpectrumShape::with_band`],
//! [`image_band`]), filled by periodicity and Hermitian symmetry, so a
//! kernel stencil around any point inside the band reads a plain 3D block.
//! Terms are interleaved per cell, so one stencil serves every term. Cells are stored in bricks of
//! `8^3` (Morton order inside a brick, bricks in `[z][y][x]` order): a
//! slice plane at any orientation then touches compact blocks of memory
//! (a 64-byte line holds a `2x2x2` cube of one term) instead of long x
//! rows, which is what bounds an oblique slice of a large volume. The
//! storage index is separable, `X[x] + Y[y] + Z[z] + term`
//! (`BrickIndex`), so a stencil costs three table lookups per axis.
//!
//! ## What a value means
//! Sample `n` of the volume goes to padded position `p = n - floor(n_a/2)`
//! per axis, so the volume is centred at index 0 and the deapodization
//! `1 / phi_hat(p / M)` stays within `|p/M| <= 1/(2 sigma)`. The world position
//! of position `p` is `(p + eps) s` with `eps = 1/2` on even axes, 0 on odd
//! ones; the slicer applies the matching phase.
//!
//! ## How it is computed
//! Per z plane (read through [`PlaneSource`], so a volume can be streamed):
//! background subtraction, normalisation, deapodization, zero padding, the
//! real FFT of each x row and the FFT of each y column, keeping only the
//! band's x and y values; then per kept y the FFT along z, keeping the
//! band's z values; then the layout. Nothing of full resolution in the
//! frequency domain is ever held unless the band is the whole box.

use std::sync::Arc;

use num_complex::Complex;
use rayon::prelude::*;
use realfft::RealFftPlanner;
use rustfft::FftPlanner;
use thiserror::Error;

use crate::kernel::{Kernel, KernelTable, MAX_WIDTH};
use crate::real::Real;
use crate::volume::{PlaneSource, PlaneStats, Volume, VolumeError};

/// Errors from building a spectral volume.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SpectrumError {
    /// No term volumes were given.
    #[error("a spectral volume needs at least one term volume")]
    NoTerms,
    /// Term volumes disagree in dimensions or spacing.
    #[error(
        "term volume {index} has dimensions {got:?}, spacing {got_spacing:?}; term 0 has {want:?}, {want_spacing:?}"
    )]
    Mismatch {
        /// Which term.
        index: usize,
        /// Its dimensions.
        got: [usize; 3],
        /// Its spacing.
        got_spacing: [f64; 3],
        /// Term 0's dimensions.
        want: [usize; 3],
        /// Term 0's spacing.
        want_spacing: [f64; 3],
    },
    /// The oversampling factor is out of range.
    #[error("oversampling factor {0} must be between 1 and 4")]
    BadOversampling(f64),
    /// The kernel is wider than supported.
    #[error("kernel width {0} is not supported (1..={MAX_WIDTH})")]
    BadKernel(usize),
    /// A term volume holds NaN or infinity.
    #[error("term {term}: {source}")]
    NonFinite {
        /// Which term.
        term: usize,
        /// The first bad voxel.
        source: VolumeError,
    },
    /// The spectrum would not fit the memory limit.
    #[error("the spectral volume needs {need} bytes, more than the limit of {limit} bytes")]
    TooLarge {
        /// Bytes needed.
        need: u64,
        /// The limit.
        limit: u64,
    },
    /// The parts given to [`SpectralVolume::from_parts`] do not make a
    /// spectral volume.
    #[error("inconsistent spectral volume parts: {0}")]
    Inconsistent(String),
}

/// Revision of the transform and storage layout of [`SpectralVolume`] and
/// of the term volumes it is built from: bump when either changes, so
/// cached spectra go stale (it is part of every [`crate::cache::CacheKey`]).
/// 2: the background is the border's median, in the spectrum and in the
/// smoothed gradient the shading terms come from.
pub const SPECTRUM_REVISION: u32 = 2;

/// Everything a [`SpectralVolume`] is made of, for
/// [`SpectralVolume::from_parts`] (the storage shape, index and kernel
/// table are derived from these).
#[derive(Debug, Clone)]
pub struct SpectrumParts<T: Real> {
    /// Dimensions of the source volume.
    pub dims: [usize; 3],
    /// Voxel spacing of the source volume.
    pub spacing: [f64; 3],
    /// Offset of padded position 0 from the world origin, in voxels: must
    /// be what [`SpectralVolume::build`] uses (1/2 on even axes, 0 on odd).
    pub center_shift: [f64; 3],
    /// The kernel the spectrum was deapodized for.
    pub kernel: Kernel,
    /// The oversampling factor.
    pub sigma: f64,
    /// The kept band, as [`SpectrumShape::band`] (clipped to the Nyquist
    /// box; `[usize::MAX; 3]` for the whole box).
    pub band: [usize; 3],
    /// Per-term background and scale, one per term.
    pub terms: Vec<TermSpectrum>,
    /// The stored values in the brick layout of
    /// `SpectrumShape::with_band(dims, sigma, kernel.width(), terms.len(), band)`.
    pub data: Vec<Complex<T>>,
}

/// A preprocessing stage, reported through the progress callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Per z plane: real FFT along x of every row, then complex FFT along y.
    Planes,
    /// Complex FFT along z.
    ColumnsZ,
    /// Copy into the haloed half-spectrum layout.
    Layout,
}

impl Stage {
    /// What the stage does, for progress messages.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Planes => "FFT along x and y",
            Stage::ColumnsZ => "FFT along z",
            Stage::Layout => "layout",
        }
    }
}

/// Progress of preprocessing: term `term` of `terms`, `stage`, and the
/// fraction of the whole job done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Term being transformed.
    pub term: usize,
    /// Number of terms.
    pub terms: usize,
    /// Stage within the term.
    pub stage: Stage,
    /// Overall fraction done, 0..=1.
    pub fraction: f64,
}

/// Per-term constants of a spectral volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TermSpectrum {
    /// The background (median of the border voxels) subtracted before the FFT.
    pub background: f64,
    /// The normalisation: the term was divided by this (its largest
    /// absolute deviation from the background) before the FFT, so values
    /// near 1e30 or 1e-30 neither overflow nor underflow.
    pub scale: f64,
}

/// The smallest even `m >= n` of the form `2^a 3^b 5^c` (fast for rustfft).
#[doc(hidden)]
pub fn next_fast_even(n: usize) -> usize {
    let mut m = n.max(2);
    loop {
        if m % 2 == 0 {
            let mut r = m;
            for p in [2, 3, 5] {
                while r % p == 0 {
                    r /= p;
                }
            }
            if r == 1 {
                return m;
            }
        }
        m += 1;
    }
}

/// The band (largest `|q_a|` per axis, grid index) that images of pixel
/// size `pixel_size` can show, for any view, of a volume of `spacing` on
/// the padded `grid`.
///
/// A frame samples the slice at `|u|, |v| <= 1/(2P)` along the image axes;
/// rotated into the volume, such a frequency has `|w_a| <= (|r_a| + |u_a|)
/// / (2P) <= sqrt(2) / (2P)` on each axis (`r_a^2 + u_a^2 <= 1`). In grid
/// index that is `sqrt(2) M_a s_a / (2P)`; the slicer treats frequencies
/// beyond the band as zero, so cropping to it changes no sample a frame of
/// that pixel size reads.
pub fn image_band(grid: [usize; 3], spacing: [f64; 3], pixel_size: f64) -> [usize; 3] {
    std::array::from_fn(|a| {
        let q = std::f64::consts::SQRT_2 * grid[a] as f64 * spacing[a] / (2.0 * pixel_size);
        // A hair over, so a sample on the edge (rounding) is never cut.
        if q.is_finite() && q < (grid[a] / 2) as f64 {
            (q * (1.0 + 1e-9)).ceil() as usize
        } else {
            grid[a] / 2
        }
    })
}

/// Shape of the spectral storage for one plan: grid, halo, band, strides.
///
/// The stored range per axis is the band `|q_a| <= band_a` plus the halo.
/// The full band is the Nyquist box, `band_a = M_a / 2`; a cropped band
/// ([`SpectrumShape::with_band`]) keeps only the frequencies an image can
/// show ([`image_band`]), which is what lets a volume whose full spectrum
/// exceeds the memory budget render at the resolution the image needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpectrumShape {
    /// Padded grid `(mx, my, mz)`.
    pub grid: [usize; 3],
    /// Halo width in cells.
    pub halo: usize,
    /// Largest `|q_a|` (grid index) inside the band; `M_a / 2` when uncropped.
    pub band: [usize; 3],
    /// Stored extents `(nxs, nys, nzs)`.
    pub stored: [usize; 3],
    /// Stored extents rounded up to whole bricks.
    pub padded: [usize; 3],
    /// Storage index of signed grid index 0 per axis.
    pub offset: [usize; 3],
    /// Number of interleaved terms.
    pub terms: usize,
}

impl SpectrumShape {
    /// The shape for a volume of `dims` at oversampling `sigma` with a kernel
    /// of `width` taps, keeping the whole Nyquist box.
    pub fn new(dims: [usize; 3], sigma: f64, width: usize, terms: usize) -> Self {
        Self::with_band(dims, sigma, width, terms, [usize::MAX; 3])
    }

    /// The shape keeping only `|q_a| <= band_a` (clipped to the Nyquist box `M_a / 2`).
    pub fn with_band(dims: [usize; 3], sigma: f64, width: usize, terms: usize, band: [usize; 3]) -> Self {
        let grid = dims.map(|n| next_fast_even((sigma * n as f64).ceil() as usize));
        let halo = width.div_ceil(2) + 1;
        let band: [usize; 3] = std::array::from_fn(|a| band[a].min(grid[a] / 2));
        let stored = [
            band[0] + 1 + 2 * halo,
            2 * (band[1] + halo) + 1,
            2 * (band[2] + halo) + 1,
        ];
        let offset = [halo, band[1] + halo, band[2] + halo];
        let padded = stored.map(|n| n.div_ceil(BRICK) * BRICK);
        Self {
            grid,
            halo,
            band,
            stored,
            padded,
            offset,
            terms,
        }
    }

    /// Whether axis `a` keeps less than the Nyquist box.
    pub fn is_cropped(&self, a: usize) -> bool {
        self.band[a] < self.grid[a] / 2
    }

    /// Values of the 3D FFT kept per axis while transforming: `x` from 0
    /// (the real FFT's half), `y` and `z` signed. A cropped axis keeps its
    /// band plus the halo (real spectrum values the stencils at the band's
    /// edge read), an uncropped one the whole period.
    pub fn kept(&self) -> [usize; 3] {
        let [mx, my, mz] = self.grid;
        let x = if self.is_cropped(0) {
            (self.band[0] + self.halo).min(mx / 2) + 1
        } else {
            mx / 2 + 1
        };
        let signed = |a: usize, m: usize| {
            let e = self.band[a] + self.halo;
            if self.is_cropped(a) && 2 * e < m {
                2 * e + 1
            } else {
                m
            }
        };
        [x, signed(1, my), signed(2, mz)]
    }

    /// Complex values stored (whole bricks).
    pub fn len(&self) -> u64 {
        self.padded.iter().map(|&s| s as u64).product::<u64>() * self.terms as u64
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Bytes stored for a scalar of `scalar_bytes` bytes (4 for f32).
    pub fn bytes(&self, scalar_bytes: usize) -> u64 {
        self.len() * 2 * scalar_bytes as u64
    }
}

/// Side of a storage brick, in cells.
pub const BRICK: usize = 8;

/// The separable storage index of the brick layout: the value of term `t`
/// at stored cell `(xs, ys, zs)` is at `x[xs] + y[ys] + z[zs] + t`.
#[derive(Debug, Clone, PartialEq, Eq)]
#[doc(hidden)]
pub struct BrickIndex {
    /// Offset of each stored x.
    pub x: Vec<usize>,
    /// Offset of each stored y.
    pub y: Vec<usize>,
    /// Offset of each stored z.
    pub z: Vec<usize>,
}

impl BrickIndex {
    /// The tables for `shape`.
    pub fn new(shape: &SpectrumShape) -> Self {
        let nt = shape.terms;
        let b3 = BRICK * BRICK * BRICK;
        let [px, py, pz] = shape.padded;
        let (nbx, nby) = (px / BRICK, py / BRICK);
        // Morton order inside a brick: bit i of the coordinate goes to bit 3i + axis.
        let spread = |v: usize| (v & 1) | ((v & 2) << 2) | ((v & 4) << 4);
        let axis = |n: usize, stride: usize, shift: u32| -> Vec<usize> {
            (0..n)
                .map(|i| ((i / BRICK) * stride * b3 + (spread(i % BRICK) << shift)) * nt)
                .collect()
        };
        Self {
            x: axis(px, 1, 0),
            y: axis(py, nbx, 1),
            z: axis(pz, nbx * nby, 2),
        }
    }

    /// Storage offset of stored cell `(xs, ys, zs)` (term 0).
    #[inline(always)]
    pub fn at(&self, xs: usize, ys: usize, zs: usize) -> usize {
        self.x[xs] + self.y[ys] + self.z[zs]
    }
}

/// Deapodized, padded, Fourier-transformed term volumes (see the module docs).
#[derive(Debug, Clone)]
pub struct SpectralVolume<T: Real> {
    shape: SpectrumShape,
    index: BrickIndex,
    dims: [usize; 3],
    spacing: [f64; 3],
    center_shift: [f64; 3],
    kernel: Kernel,
    table: KernelTable,
    sigma: f64,
    band_tolerance: f64,
    skip_edge: f64,
    terms: Vec<TermSpectrum>,
    data: Vec<Complex<T>>,
}

impl<T: Real> SpectralVolume<T> {
    /// Transforms `volumes` (one per term, equal dimensions and spacing) for
    /// slicing with `kernel` at oversampling `sigma`, keeping the whole
    /// Nyquist box. `progress` is called from the building thread between
    /// stages.
    pub fn build(
        volumes: &[&Volume],
        kernel: Kernel,
        sigma: f64,
        progress: impl FnMut(Progress),
    ) -> Result<Self, SpectrumError> {
        let sources: Vec<&dyn PlaneSource> = volumes.iter().map(|v| *v as &dyn PlaneSource).collect();
        Self::build_band(&sources, kernel, sigma, [usize::MAX; 3], progress)
    }

    /// Transforms term volumes read plane by plane, keeping only
    /// `|q_a| <= band_a` (clipped to the Nyquist box; [`image_band`] gives
    /// the band an image can show). Each z plane is transformed along x and
    /// y and cropped at once, so the working memory is the cropped band
    /// times the number of planes, never the full spectrum: a 512^3 volume
    /// for a 256^2 image needs about a tenth of its full spectrum.
    pub fn build_band(
        sources: &[&dyn PlaneSource],
        kernel: Kernel,
        sigma: f64,
        band: [usize; 3],
        mut progress: impl FnMut(Progress),
    ) -> Result<Self, SpectrumError> {
        let first = *sources.first().ok_or(SpectrumError::NoTerms)?;
        let dims = first.dims();
        let spacing = first.spacing();
        for (index, v) in sources.iter().enumerate() {
            if v.dims() != dims || v.spacing() != spacing {
                return Err(SpectrumError::Mismatch {
                    index,
                    got: v.dims(),
                    got_spacing: v.spacing(),
                    want: dims,
                    want_spacing: spacing,
                });
            }
        }
        if !(1.0..=4.0).contains(&sigma) {
            return Err(SpectrumError::BadOversampling(sigma));
        }
        let width = kernel.width();
        if width == 0 || width > MAX_WIDTH {
            return Err(SpectrumError::BadKernel(width));
        }
        // Every term is checked before any is transformed (in parallel: a
        // volume's check is one read of its summary).
        let stats = sources
            .par_iter()
            .enumerate()
            .map(|(term, v)| v.stats().map_err(|source| SpectrumError::NonFinite { term, source }))
            .collect::<Result<Vec<PlaneStats>, _>>()?;
        let nt = sources.len();
        let shape = SpectrumShape::with_band(dims, sigma, width, nt, band);
        let total = shape.len();
        // Zeroed by the allocator (calloc): untouched pages cost nothing, so
        // the layout pass is the first and only write of each page.
        let data: Vec<Complex<T>> = bytemuck::zeroed_vec(total as usize);
        let mut sv = Self::assemble(shape, dims, spacing, kernel, sigma, Vec::with_capacity(nt), data);
        let deapod = sv.deapodization();
        // Pass buffers reused by every term: allocating them per term costs
        // a page fault and a zeroing per page of each, every time.
        let mut buffers = PassBuffers::default();
        for (t, (v, st)) in sources.iter().zip(&stats).enumerate() {
            let dev = st.max_deviation();
            let scale = if dev > 0.0 { dev } else { 1.0 };
            let term = TermSpectrum {
                background: st.background,
                scale,
            };
            sv.terms.push(term);
            let mut report = |stage: Stage, within: f64| {
                progress(Progress {
                    term: t,
                    terms: nt,
                    stage,
                    fraction: (t as f64 + within) / nt as f64,
                })
            };
            sv.transform_term(t, *v, term, &deapod, &mut buffers, &mut report);
        }
        Ok(sv)
    }

    /// Reassembles a spectral volume from its parts (as a cache stores
    /// them), checking that they fit together: positive finite spacing,
    /// sigma in 1..=4, a supported kernel width with a finite shape parameter,
    /// the centre shift [`SpectralVolume::build`] uses, at least one term
    /// with finite background and finite positive scale, and exactly
    /// [`SpectrumShape::len`] values for the band. It does not (cannot cheaply) check the
    /// values themselves.
    pub fn from_parts(parts: SpectrumParts<T>) -> Result<Self, SpectrumError> {
        let SpectrumParts {
            dims,
            spacing,
            center_shift,
            kernel,
            sigma,
            band,
            terms,
            data,
        } = parts;
        let bad = |reason: String| Err(SpectrumError::Inconsistent(reason));
        if dims.contains(&0) {
            return bad(format!("dimensions {dims:?} contain a zero"));
        }
        if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return bad(format!("voxel spacing {spacing:?} must be positive and finite"));
        }
        if !(1.0..=4.0).contains(&sigma) {
            return Err(SpectrumError::BadOversampling(sigma));
        }
        let width = kernel.width();
        if width == 0 || width > MAX_WIDTH {
            return Err(SpectrumError::BadKernel(width));
        }
        if let Kernel::ExpSemicircle { beta, .. } = kernel {
            if !beta.is_finite() {
                return bad(format!("exp-semicircle beta {beta} must be finite"));
            }
        }
        let want_shift = center_shift_of(dims);
        if center_shift.map(f64::to_bits) != want_shift.map(f64::to_bits) {
            return bad(format!(
                "centre shift {center_shift:?} differs from {want_shift:?} for dimensions {dims:?}"
            ));
        }
        if terms.is_empty() {
            return Err(SpectrumError::NoTerms);
        }
        if let Some((t, term)) = terms
            .iter()
            .enumerate()
            .find(|(_, t)| !(t.background.is_finite() && t.scale.is_finite() && t.scale > 0.0))
        {
            return bad(format!(
                "term {t} has background {} and scale {}: both must be finite, the scale positive",
                term.background, term.scale
            ));
        }
        // Bounds absurd dimensions before SpectrumShape searches for fast
        // grid sizes (slow past that) and multiplies extents (would overflow).
        const MAX_AXIS: usize = 1 << 30;
        if dims.iter().any(|&n| n > MAX_AXIS) {
            return bad(format!("dimensions {dims:?} exceed {MAX_AXIS} samples on an axis"));
        }
        let shape = SpectrumShape::with_band(dims, sigma, width, terms.len(), band);
        let need = shape
            .padded
            .iter()
            .try_fold(terms.len() as u128, |n, &p| n.checked_mul(p as u128));
        if need != Some(data.len() as u128) {
            return bad(format!(
                "{} values given; dimensions {dims:?}, sigma {sigma}, kernel width {width}, band {:?} and {} terms need {}",
                data.len(),
                shape.band,
                terms.len(),
                need.map_or_else(|| "more than 2^128".to_string(), |n| n.to_string())
            ));
        }
        Ok(Self::assemble(shape, dims, spacing, kernel, sigma, terms, data))
    }

    /// The volume of checked parts, with the index, kernel table and centre
    /// shift derived from them (`build` and `from_parts` both end here).
    fn assemble(
        shape: SpectrumShape,
        dims: [usize; 3],
        spacing: [f64; 3],
        kernel: Kernel,
        sigma: f64,
        terms: Vec<TermSpectrum>,
        data: Vec<Complex<T>>,
    ) -> Self {
        Self {
            shape,
            index: BrickIndex::new(&shape),
            dims,
            spacing,
            center_shift: center_shift_of(dims),
            kernel,
            table: KernelTable::new(kernel, sigma),
            sigma,
            band_tolerance: default_band_tolerance(kernel, sigma),
            skip_edge: crate::window::skip_edge(default_band_tolerance(kernel, sigma)),
            terms,
            data,
        }
    }

    /// Per-axis deapodization factors `1 / phi_hat((n - floor(n/2)) / M)`.
    fn deapodization(&self) -> [Vec<f64>; 3] {
        let g = self.shape.grid;
        let k = self.kernel;
        std::array::from_fn(|a| {
            let n = self.dims[a];
            let c = n / 2;
            (0..n)
                .map(|i| 1.0 / k.transform((i as f64 - c as f64) / g[a] as f64))
                .collect()
        })
    }

    fn transform_term(
        &mut self,
        t: usize,
        v: &dyn PlaneSource,
        TermSpectrum { background, scale }: TermSpectrum,
        deapod: &[Vec<f64>; 3],
        buffers: &mut PassBuffers<T>,
        report: &mut dyn FnMut(Stage, f64),
    ) {
        let [nx, ny, nz] = self.dims;
        let [mx, my, mz] = self.shape.grid;
        let mxh = mx / 2 + 1;
        let sh = self.shape;
        let [kx, ky, kz] = sh.kept();
        let zero = Complex::new(T::zero(), T::zero());
        let inv = 1.0 / scale;
        let (cx, cy, cz) = (nx / 2, ny / 2, nz / 2);
        // Kept index -> FFT output index, per signed axis: the whole period
        // in FFT order, or the band (plus halo) centred on 0.
        let from_fft = |kept: usize, m: usize| -> Vec<usize> {
            if kept == m {
                (0..m).collect()
            } else {
                let e = (kept / 2) as i64;
                (0..kept as i64)
                    .map(|i| (i - e).rem_euclid(m as i64) as usize)
                    .collect()
            }
        };
        let (ymap, zmap) = (from_fft(ky, my), from_fft(kz, mz));

        // Stage AB, per z plane: x rows (real FFT, kept x values), then y
        // columns (kept y values). b[k][y][x], nz planes of ky * kx.
        report(Stage::Planes, 0.0);
        let r2c = RealFftPlanner::<T>::new().plan_fft_forward(mx);
        let fft_y = FftPlanner::<T>::new().plan_fft_forward(my);
        // Every pass below overwrites its whole buffer, so reused buffers
        // need no clearing.
        let PassBuffers { b, c } = buffers;
        // Allocated zeroed (untouched pages cost nothing), so each page is
        // first written by the parallel passes, not by one thread here.
        for (buf, len) in [(&mut *b, nz * ky * kx), (&mut *c, ky * kz * kx)] {
            if buf.len() != len {
                *buf = bytemuck::zeroed_vec(len);
            }
        }
        par_units_reporting(
            b,
            ky * kx,
            || PlaneScratch {
                input: vec![0.0f32; nx * ny],
                row: r2c.make_input_vec(),
                spec: r2c.make_output_vec(),
                scratch: r2c.make_scratch_vec(),
                columns: vec![zero; kx * my],
                fft_scratch: vec![zero; fft_y.get_inplace_scratch_len()],
            },
            |st, k, plane| {
                v.plane(k, &mut st.input);
                st.columns.iter_mut().for_each(|c| *c = zero);
                for j in 0..ny {
                    let w_jk = deapod[1][j] * deapod[2][k] * inv;
                    st.row.iter_mut().for_each(|x| *x = T::zero());
                    for (i, &x) in st.input[j * nx..(j + 1) * nx].iter().enumerate() {
                        let p = (i + mx - cx) % mx;
                        st.row[p] = T::cast((x as f64 - background) * deapod[0][i] * w_jk);
                    }
                    r2c.process_with_scratch(&mut st.row, &mut st.spec, &mut st.scratch)
                        .expect("buffer sizes come from the plan");
                    let y = (j + my - cy) % my;
                    for (x, &c) in st.spec[..kx].iter().enumerate() {
                        st.columns[x * my + y] = c;
                    }
                }
                fft_y.process_with_scratch(&mut st.columns, &mut st.fft_scratch);
                for x in 0..kx {
                    let col = &st.columns[x * my..(x + 1) * my];
                    for (yk, &y) in ymap.iter().enumerate() {
                        plane[yk * kx + x] = col[y];
                    }
                }
            },
            |f| report(Stage::Planes, 0.5 * f),
        );
        debug_assert!(kx <= mxh);

        // Stage C: z columns. c[y][z][x], ky slabs of kz * kx.
        report(Stage::ColumnsZ, 0.5);
        let fft_z = FftPlanner::<T>::new().plan_fft_forward(mz);
        let planes: &[Complex<T>] = b;
        par_units_reporting(
            c,
            kz * kx,
            || (vec![zero; kx * mz], vec![zero; fft_z.get_inplace_scratch_len()]),
            |(buf, scratch), yk, slab| {
                buf.iter_mut().for_each(|c| *c = zero);
                for k in 0..nz {
                    let z = (k + mz - cz) % mz;
                    let row = &planes[(k * ky + yk) * kx..(k * ky + yk + 1) * kx];
                    for (x, &v) in row.iter().enumerate() {
                        buf[x * mz + z] = v;
                    }
                }
                fft_z.process_with_scratch(buf, scratch);
                for x in 0..kx {
                    let col = &buf[x * mz..(x + 1) * mz];
                    for (zk, &z) in zmap.iter().enumerate() {
                        slab[zk * kx + x] = col[z];
                    }
                }
            },
            |f| report(Stage::ColumnsZ, 0.5 + 0.35 * f),
        );

        if t + 1 == self.shape.terms {
            // The plane pass is done for good: free it before the layout
            // touches the spectrum's pages, so the two never coexist.
            *b = Vec::new();
        }

        // Layout: every stored (zs, ys) row from c, with periodic y/z halos
        // on uncropped axes and Hermitian x halos.
        report(Stage::Layout, 0.85);
        let [nxs, nys, nzs] = sh.stored;
        let [ox, oy, oz] = sh.offset;
        let [px, py, _] = sh.padded;
        let index = &self.index;
        let slab = BRICK * py * px * sh.terms;
        // Signed grid index -> kept index.
        let kept_index = |q: i64, kept: usize, m: usize| -> usize {
            if kept == m {
                q.rem_euclid(m as i64) as usize
            } else {
                (q + (kept / 2) as i64) as usize
            }
        };
        let c: &[Complex<T>] = c;
        let x_whole = kx == mxh;
        self.data.par_chunks_mut(slab).enumerate().for_each(|(zb, out)| {
            let base = index.z[zb * BRICK];
            for zs in zb * BRICK..((zb + 1) * BRICK).min(nzs) {
                let zsig = zs as i64 - oz as i64;
                let z = kept_index(zsig, kz, mz);
                let zneg = kept_index(-zsig, kz, mz);
                let zo = index.z[zs] - base + t;
                for ys in 0..nys {
                    let ysig = ys as i64 - oy as i64;
                    let y = kept_index(ysig, ky, my);
                    let yneg = kept_index(-ysig, ky, my);
                    let row = &c[(y * kz + z) * kx..(y * kz + z + 1) * kx];
                    let mirror = &c[(yneg * kz + zneg) * kx..(yneg * kz + zneg + 1) * kx];
                    let yo = zo + index.y[ys];
                    for xs in 0..nxs {
                        let xsig = xs as i64 - ox as i64;
                        let value = if x_whole {
                            // The whole half period: halos wrap periodically,
                            // and past the half they are Hermitian mirrors.
                            let xw = xsig.rem_euclid(mx as i64) as usize;
                            if xw < kx {
                                row[xw]
                            } else {
                                mirror[mx - xw].conj()
                            }
                        } else if xsig < 0 {
                            mirror[(-xsig) as usize].conj()
                        } else {
                            row[xsig as usize]
                        };
                        out[yo + index.x[xs]] = value;
                    }
                }
            }
        });
        report(Stage::Layout, 1.0);
    }

    /// The storage shape.
    pub fn shape(&self) -> &SpectrumShape {
        &self.shape
    }
    /// Dimensions of the source volume.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Voxel spacing of the source volume.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    /// Offset `eps` of padded position 0 from the world origin, in voxels.
    pub fn center_shift(&self) -> [f64; 3] {
        self.center_shift
    }
    /// The kernel the spectrum was deapodized for.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
    /// The kernel's fast weight table.
    pub fn kernel_table(&self) -> &KernelTable {
        &self.table
    }
    /// The requested oversampling factor (the grid may be a little finer per axis).
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    /// The error frames of this spectrum allow the band-edge window's
    /// periodization ([`crate::window::band_edge_error`]): renderers size
    /// their frame margin for it. Defaults to the kernel's predicted error
    /// (so the window never dominates); a plan sets its share of the
    /// tolerance with [`SpectralVolume::with_band_tolerance`].
    pub fn band_tolerance(&self) -> f64 {
        self.band_tolerance
    }
    /// The spectrum with frames held to `tolerance` for the band-edge term
    /// (clamped to `[1e-15, 1]`; a NaN keeps the current value).
    pub fn with_band_tolerance(mut self, tolerance: f64) -> Self {
        if !tolerance.is_nan() {
            self.band_tolerance = tolerance.clamp(1e-15, 1.0);
            self.skip_edge = crate::window::skip_edge(self.band_tolerance);
        }
        self
    }
    /// Where frames stop slicing, in units of the Nyquist frequency
    /// ([`crate::window::skip_edge`] of the band tolerance, solved once
    /// here rather than per frame).
    pub fn skip_edge(&self) -> f64 {
        self.skip_edge
    }
    /// Per-term background and scale.
    pub fn terms(&self) -> &[TermSpectrum] {
        &self.terms
    }
    /// The stored values, in the brick layout of [`SpectralVolume::index`].
    pub fn data(&self) -> &[Complex<T>] {
        &self.data
    }
    /// The storage index of [`SpectralVolume::data`].
    pub fn index(&self) -> &BrickIndex {
        &self.index
    }
    /// Term `t` at signed grid index `q` (inside the stored range), as stored
    /// (normalised, background-subtracted, deapodized).
    ///
    /// # Panics
    /// If `q` is outside the stored range or `t` is not a term.
    pub fn stored_value(&self, q: [i64; 3], t: usize) -> Complex<T> {
        assert!(t < self.shape.terms, "term {t} out of range");
        let s: [usize; 3] = std::array::from_fn(|a| {
            let v = q[a] + self.shape.offset[a] as i64;
            assert!(
                v >= 0 && (v as usize) < self.shape.stored[a],
                "grid index {q:?} outside the stored range"
            );
            v as usize
        });
        self.data[self.index.at(s[0], s[1], s[2]) + t]
    }
    /// Bytes held by the spectrum.
    pub fn bytes(&self) -> u64 {
        (self.data.len() * std::mem::size_of::<Complex<T>>()) as u64
    }
    /// Volume of one voxel cell.
    pub fn voxel_volume(&self) -> f64 {
        self.spacing.iter().product()
    }
    /// Half-extent of the volume's cell box per axis, `n_a s_a / 2`.
    pub fn half_extent(&self) -> [f64; 3] {
        std::array::from_fn(|a| self.dims[a] as f64 * self.spacing[a] / 2.0)
    }
    /// Radius of the volume's bounding sphere (the cell box's half diagonal).
    pub fn bounding_radius(&self) -> f64 {
        (0..3)
            .map(|a| (self.dims[a] as f64 * self.spacing[a] / 2.0).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// The band-edge share of a spectrum's error when no plan sets one: the
/// kernel's own predicted error.
fn default_band_tolerance(kernel: Kernel, sigma: f64) -> f64 {
    kernel.predicted_error(sigma).clamp(1e-15, 1.0)
}

/// Offset `eps` of padded position 0 from the world origin, in voxels:
/// 1/2 on even axes (the centre falls between two samples), 0 on odd ones.
fn center_shift_of(dims: [usize; 3]) -> [f64; 3] {
    dims.map(|n| if n % 2 == 0 { 0.5 } else { 0.0 })
}

/// The intermediate arrays of the FFT passes, kept across terms.
struct PassBuffers<T: Real> {
    b: Vec<Complex<T>>,
    c: Vec<Complex<T>>,
}

impl<T: Real> Default for PassBuffers<T> {
    fn default() -> Self {
        Self {
            b: Vec::new(),
            c: Vec::new(),
        }
    }
}

/// Per-thread buffers of the plane pass.
struct PlaneScratch<T: Real> {
    input: Vec<f32>,
    row: Vec<T>,
    spec: Vec<Complex<T>>,
    scratch: Vec<Complex<T>>,
    columns: Vec<Complex<T>>,
    fft_scratch: Vec<Complex<T>>,
}

/// Runs `body(state, index, unit)` over the `unit`-sized chunks of `data`
/// in parallel, in eight sequential groups, calling `tick` with the
/// fraction done after each group (so progress moves while a stage runs).
fn par_units_reporting<E, S>(
    data: &mut [E],
    unit: usize,
    init: impl Fn() -> S + Sync + Send,
    body: impl Fn(&mut S, usize, &mut [E]) + Sync + Send,
    mut tick: impl FnMut(f64),
) where
    E: Send,
    S: Send,
{
    let units = data.len() / unit.max(1);
    let per_group = units.div_ceil(8).max(1);
    for (g, group) in data.chunks_mut(per_group * unit).enumerate() {
        let base = g * per_group;
        group
            .par_chunks_mut(unit)
            .enumerate()
            .for_each_init(&init, |s, (i, chunk)| body(s, base + i, chunk));
        tick(((g + 1) * per_group).min(units) as f64 / units.max(1) as f64);
    }
}

/// A shared, immutable spectral volume (the renderer and a GPU upload can hold it together).
pub type SharedSpectrum<T> = Arc<SpectralVolume<T>>;
