//! The spectral volume: deapodized, zero-padded, real-FFT'd term volumes,
//! stored as a Hermitian half spectrum with a halo so the slice loop never
//! wraps an index.
//!
//! ## Layout
//! The padded grid is `M = (mx, my, mz)` (even, 5-smooth, at least
//! `sigma * n` per axis). Only `qx >= 0` of the real FFT is kept (the other
//! half is `F(-q) = conj F(q)`). Storage covers the signed index ranges
//! `qx in [-h, mx/2 + h]`, `qy in [-(my/2 + h), my/2 + h]`,
//! `qz in [-(mz/2 + h), mz/2 + h]` with halo `h = ceil(w/2) + 1`, filled by
//! periodicity and Hermitian symmetry, so a kernel stencil around any point
//! inside the Nyquist box reads a plain 3D block. Terms are interleaved per
//! cell, so one stencil serves every term. Cells are stored in bricks of
//! `8^3` (Morton order inside a brick, bricks in `[z][y][x]` order): a
//! slice plane at any orientation then touches compact blocks of memory
//! (a 64-byte line holds a `2x2x2` cube of one term) instead of long x
//! rows, which is what bounds an oblique slice of a large volume. The
//! storage index is separable, `X[x] + Y[y] + Z[z] + term`
//! ([`BrickIndex`]), so a stencil costs three table lookups per axis.
//!
//! ## What a value means
//! Sample `n` of the volume goes to padded position `p = n - floor(n_a/2)`
//! per axis, so the volume is centred at index 0 and the deapodization
//! `1 / phi_hat(p / M)` stays within `|p/M| <= 1/(2 sigma)`. The world position
//! of position `p` is `(p + eps) s` with `eps = 1/2` on even axes, 0 on odd
//! ones; the slicer applies the matching phase.

use std::sync::Arc;

use num_complex::Complex;
use rayon::prelude::*;
use realfft::RealFftPlanner;
use rustfft::FftPlanner;
use thiserror::Error;

use crate::kernel::{Kernel, KernelTable, MAX_WIDTH};
use crate::real::Real;
use crate::volume::{Volume, VolumeError};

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
}

/// A preprocessing stage, reported through the progress callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Real FFT along x of every row.
    RowsX,
    /// Complex FFT along y.
    ColumnsY,
    /// Complex FFT along z.
    ColumnsZ,
    /// Copy into the haloed half-spectrum layout.
    Layout,
}

impl Stage {
    /// What the stage does, for progress messages.
    pub fn name(self) -> &'static str {
        match self {
            Stage::RowsX => "FFT along x",
            Stage::ColumnsY => "FFT along y",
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
    /// The background (mean of the border voxels) subtracted before the FFT.
    pub background: f64,
    /// The normalisation: the term was divided by this (its largest
    /// absolute deviation from the background) before the FFT, so values
    /// near 1e30 or 1e-30 neither overflow nor underflow.
    pub scale: f64,
}

/// The smallest even `m >= n` of the form `2^a 3^b 5^c` (fast for rustfft).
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

/// Shape of the spectral storage for one plan: grid, halo, strides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpectrumShape {
    /// Padded grid `(mx, my, mz)`.
    pub grid: [usize; 3],
    /// Halo width in cells.
    pub halo: usize,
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
    /// The shape for a volume of `dims` at oversampling `sigma` with a kernel of `width` taps.
    pub fn new(dims: [usize; 3], sigma: f64, width: usize, terms: usize) -> Self {
        let grid = dims.map(|n| next_fast_even((sigma * n as f64).ceil() as usize));
        let halo = width.div_ceil(2) + 1;
        let stored = [
            grid[0] / 2 + 1 + 2 * halo,
            grid[1] + 2 * halo + 1,
            grid[2] + 2 * halo + 1,
        ];
        let offset = [halo, grid[1] / 2 + halo, grid[2] / 2 + halo];
        let padded = stored.map(|n| n.div_ceil(BRICK) * BRICK);
        Self {
            grid,
            halo,
            stored,
            padded,
            offset,
            terms,
        }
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
    terms: Vec<TermSpectrum>,
    data: Vec<Complex<T>>,
}

impl<T: Real> SpectralVolume<T> {
    /// Transforms `volumes` (one per term, equal dimensions and spacing) for
    /// slicing with `kernel` at oversampling `sigma`. `progress` is called
    /// from the building thread between stages.
    pub fn build(
        volumes: &[&Volume],
        kernel: Kernel,
        sigma: f64,
        mut progress: impl FnMut(Progress),
    ) -> Result<Self, SpectrumError> {
        let first = *volumes.first().ok_or(SpectrumError::NoTerms)?;
        let dims = first.dims();
        let spacing = first.spacing();
        for (index, v) in volumes.iter().enumerate() {
            if v.dims() != dims || v.spacing() != spacing {
                return Err(SpectrumError::Mismatch {
                    index,
                    got: v.dims(),
                    got_spacing: v.spacing(),
                    want: dims,
                    want_spacing: spacing,
                });
            }
            v.check_finite()
                .map_err(|source| SpectrumError::NonFinite { term: index, source })?;
        }
        if !(1.0..=4.0).contains(&sigma) {
            return Err(SpectrumError::BadOversampling(sigma));
        }
        let width = kernel.width();
        if width == 0 || width > MAX_WIDTH {
            return Err(SpectrumError::BadKernel(width));
        }
        let nt = volumes.len();
        let shape = SpectrumShape::new(dims, sigma, width, nt);
        let total = shape.len();
        // Zeroed by the allocator (calloc): untouched pages cost nothing, so
        // the layout pass is the first and only write of each page.
        let data: Vec<Complex<T>> = bytemuck::zeroed_vec(total as usize);
        let center_shift = dims.map(|n| if n % 2 == 0 { 0.5 } else { 0.0 });
        let table = KernelTable::new(kernel);
        let mut sv = Self {
            shape,
            index: BrickIndex::new(&shape),
            dims,
            spacing,
            center_shift,
            kernel,
            table,
            sigma,
            terms: Vec::with_capacity(nt),
            data,
        };
        let deapod = sv.deapodization();
        // Pass buffers reused by every term: allocating them per term costs
        // a page fault and a zeroing per page of each, every time.
        let mut buffers = PassBuffers::default();
        for (t, v) in volumes.iter().enumerate() {
            let background = v.border_mean();
            let dev = v
                .as_slice()
                .iter()
                .fold(0.0f64, |m, &x| m.max((x as f64 - background).abs()));
            let scale = if dev > 0.0 { dev } else { 1.0 };
            let term = TermSpectrum { background, scale };
            sv.terms.push(term);
            let mut report = |stage: Stage, within: f64| {
                progress(Progress {
                    term: t,
                    terms: nt,
                    stage,
                    fraction: (t as f64 + within) / nt as f64,
                })
            };
            sv.transform_term(t, v, term, &deapod, &mut buffers, &mut report);
        }
        Ok(sv)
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
        v: &Volume,
        TermSpectrum { background, scale }: TermSpectrum,
        deapod: &[Vec<f64>; 3],
        buffers: &mut PassBuffers<T>,
        report: &mut dyn FnMut(Stage, f64),
    ) {
        let [nx, ny, nz] = self.dims;
        let [mx, my, mz] = self.shape.grid;
        let mxh = mx / 2 + 1;
        let zero = Complex::new(T::zero(), T::zero());
        let src = v.as_slice();
        let inv = 1.0 / scale;
        let (cx, cy, cz) = (nx / 2, ny / 2, nz / 2);

        // Stage A: x rows -> real FFT. a[k][j][x], nz*ny rows of mxh.
        report(Stage::RowsX, 0.0);
        let r2c = RealFftPlanner::<T>::new().plan_fft_forward(mx);
        // Every pass below overwrites its whole buffer, so reused buffers
        // need no clearing.
        let PassBuffers { a, b, c } = buffers;
        a.resize(nz * ny * mxh, zero);
        b.resize(nz * my * mxh, zero);
        c.resize(my * mz * mxh, zero);
        par_units_reporting(
            a,
            mxh,
            || (r2c.make_input_vec(), r2c.make_scratch_vec()),
            |(row, scratch), r, out| {
                let (k, j) = (r / ny, r % ny);
                let w_jk = deapod[1][j] * deapod[2][k] * inv;
                row.iter_mut().for_each(|x| *x = T::zero());
                let line = &src[(k * ny + j) * nx..(k * ny + j + 1) * nx];
                for (i, &x) in line.iter().enumerate() {
                    let p = (i + mx - cx) % mx;
                    row[p] = T::cast((x as f64 - background) * deapod[0][i] * w_jk);
                }
                r2c.process_with_scratch(row, out, scratch)
                    .expect("buffer sizes come from the plan");
            },
            |f| report(Stage::RowsX, 0.25 * f),
        );

        // Stage B: y columns. b[k][y][x], nz planes of my*mxh.
        report(Stage::ColumnsY, 0.25);
        let fft_y = FftPlanner::<T>::new().plan_fft_forward(my);
        par_units_reporting(
            b,
            my * mxh,
            || (vec![zero; mxh * my], vec![zero; fft_y.get_inplace_scratch_len()]),
            |(buf, scratch), k, plane| {
                buf.iter_mut().for_each(|c| *c = zero);
                for j in 0..ny {
                    let y = (j + my - cy) % my;
                    let row = &a[(k * ny + j) * mxh..(k * ny + j + 1) * mxh];
                    for (x, &c) in row.iter().enumerate() {
                        buf[x * my + y] = c;
                    }
                }
                fft_y.process_with_scratch(buf, scratch);
                for x in 0..mxh {
                    for y in 0..my {
                        plane[y * mxh + x] = buf[x * my + y];
                    }
                }
            },
            |f| report(Stage::ColumnsY, 0.25 + 0.25 * f),
        );

        // Stage C: z columns. c[y][z][x], my slabs of mz*mxh.
        report(Stage::ColumnsZ, 0.5);
        let fft_z = FftPlanner::<T>::new().plan_fft_forward(mz);
        par_units_reporting(
            c,
            mz * mxh,
            || (vec![zero; mxh * mz], vec![zero; fft_z.get_inplace_scratch_len()]),
            |(buf, scratch), y, slab| {
                buf.iter_mut().for_each(|c| *c = zero);
                for k in 0..nz {
                    let z = (k + mz - cz) % mz;
                    let row = &b[(k * my + y) * mxh..(k * my + y + 1) * mxh];
                    for (x, &v) in row.iter().enumerate() {
                        buf[x * mz + z] = v;
                    }
                }
                fft_z.process_with_scratch(buf, scratch);
                for x in 0..mxh {
                    for z in 0..mz {
                        slab[z * mxh + x] = buf[x * mz + z];
                    }
                }
            },
            |f| report(Stage::ColumnsZ, 0.5 + 0.35 * f),
        );

        // Layout: every stored (zs, ys) row from c, with periodic y/z halos
        // and Hermitian x halos.
        report(Stage::Layout, 0.85);
        let sh = self.shape;
        let [nxs, nys, nzs] = sh.stored;
        let [ox, oy, oz] = sh.offset;
        let [px, py, _] = sh.padded;
        let index = &self.index;
        let slab = BRICK * py * px * sh.terms;
        let wrap = |s: i64, m: usize| s.rem_euclid(m as i64) as usize;
        self.data.par_chunks_mut(slab).enumerate().for_each(|(zb, out)| {
            let base = index.z[zb * BRICK];
            for zs in zb * BRICK..((zb + 1) * BRICK).min(nzs) {
                let zsig = zs as i64 - oz as i64;
                let z = wrap(zsig, mz);
                let zneg = wrap(-zsig, mz);
                let zo = index.z[zs] - base + t;
                for ys in 0..nys {
                    let ysig = ys as i64 - oy as i64;
                    let y = wrap(ysig, my);
                    let yneg = wrap(-ysig, my);
                    let row = &c[(y * mz + z) * mxh..(y * mz + z + 1) * mxh];
                    let mirror = &c[(yneg * mz + zneg) * mxh..(yneg * mz + zneg + 1) * mxh];
                    let yo = zo + index.y[ys];
                    for xs in 0..nxs {
                        let xsig = xs as i64 - ox as i64;
                        let xw = xsig.rem_euclid(mx as i64) as usize;
                        let value = if xw < mxh { row[xw] } else { mirror[mx - xw].conj() };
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

/// The intermediate arrays of the three FFT passes, kept across terms.
struct PassBuffers<T: Real> {
    a: Vec<Complex<T>>,
    b: Vec<Complex<T>>,
    c: Vec<Complex<T>>,
}

impl<T: Real> Default for PassBuffers<T> {
    fn default() -> Self {
        Self {
            a: Vec::new(),
            b: Vec::new(),
            c: Vec::new(),
        }
    }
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
