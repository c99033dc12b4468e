//! Interpolating the spectral volume at one frequency: the inner loop of
//! every frame.
//!
//! A frequency `w` (cycles per world unit) maps to padded-grid coordinates
//! `u_a = w_a s_a M_a`. Points with `u_x < 0` are read through Hermitian
//! symmetry (`F(-w) = conj F(w)`); the stencil is the `W^3` block of taps
//! around `u`, weights separable, and every term is accumulated from the
//! same block, so extra terms cost bandwidth, not weights.

use glam::DVec3;
use num_complex::Complex;

use crate::kernel::KernelTable;
use crate::real::Real;
use crate::spectrum::SpectralVolume;

/// Most terms one spectral volume can interleave.
pub const MAX_TERMS: usize = 32;

/// Precomputed per-axis conversion from world frequency to grid coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GridMap {
    /// `s_a M_a`: world frequency to grid coordinate.
    pub to_grid: [f64; 3],
    /// The stored band `|q_a| <= band_a` in grid coordinates (the Nyquist
    /// box `M_a / 2` unless the spectrum is cropped).
    pub band: [f64; 3],
}

impl GridMap {
    pub(crate) fn new<T: Real>(spec: &SpectralVolume<T>) -> Self {
        let s = spec.spacing();
        let g = spec.shape().grid;
        Self {
            to_grid: [s[0] * g[0] as f64, s[1] * g[1] as f64, s[2] * g[2] as f64],
            band: spec.shape().band.map(|b| b as f64 * (1.0 + 1e-12)),
        }
    }

    /// Whether `w` lies in the stored band (the volume's Nyquist box
    /// `|w_a s_a| <= 1/2` unless cropped).
    #[inline(always)]
    pub(crate) fn inside(&self, w: [f64; 3]) -> bool {
        (w[0] * self.to_grid[0]).abs() <= self.band[0]
            && (w[1] * self.to_grid[1]).abs() <= self.band[1]
            && (w[2] * self.to_grid[2]).abs() <= self.band[2]
    }
}

/// Where `u` is read: the stored half `u_x >= 0` holds it, or holds `-u`
/// (then `F(u) = conj F(-u)`, and `true`).
#[inline(always)]
fn stored_half(u: [f64; 3]) -> (bool, [f64; 3]) {
    let conj = u[0] < 0.0;
    (conj, if conj { [-u[0], -u[1], -u[2]] } else { u })
}

/// The storage offsets of the `W` taps per axis of the stencil whose first
/// taps are `q` (signed grid indices), from the brick index.
#[inline(always)]
fn stencil_offsets<T: Real, const W: usize>(spec: &SpectralVolume<T>, q: [i64; 3]) -> [&[usize; W]; 3] {
    let off = spec.shape().offset;
    let index = spec.index();
    let first = |a: usize| (q[a] + off[a] as i64) as usize;
    let (x0, y0, z0) = (first(0), first(1), first(2));
    [
        index.x[x0..x0 + W].try_into().expect("W taps"),
        index.y[y0..y0 + W].try_into().expect("W taps"),
        index.z[z0..z0 + W].try_into().expect("W taps"),
    ]
}

/// Interpolates every term of `spec` at grid coordinates `u` (already
/// inside the Nyquist box) into `acc[..terms]`, with weights from `table`.
/// `NT` is the number of terms when known at compile time (the loops over
/// terms then unroll), 0 when it is read from the spectrum.
#[inline(always)]
pub(crate) fn gather<T: Real, const W: usize, const NT: usize>(
    spec: &SpectralVolume<T>,
    table: &KernelTable,
    u: [f64; 3],
    acc: &mut [Complex<T>],
) {
    let (conj, u) = stored_half(u);
    let (qx, wx) = table.weights::<W>(u[0]);
    let (qy, wy) = table.weights::<W>(u[1]);
    let (qz, wz) = table.weights::<W>(u[2]);
    let nt = if NT == 0 { spec.shape().terms } else { NT };
    debug_assert_eq!(nt, spec.shape().terms);
    let wx: [T; W] = wx.map(T::cast);
    let wy: [T; W] = wy.map(T::cast);
    let wz: [T; W] = wz.map(T::cast);
    let [xi, yi, zi] = stencil_offsets::<T, W>(spec, [qx, qy, qz]);
    let data = spec.data();
    let zero = Complex::new(T::zero(), T::zero());
    let acc = &mut acc[..nt];
    if nt == 1 {
        let mut sre = T::zero();
        let mut sim = T::zero();
        for (&zo, &wzt) in zi.iter().zip(wz.iter()) {
            for (&yo, &wyt) in yi.iter().zip(wy.iter()) {
                let base = zo + yo;
                let mut re = T::zero();
                let mut im = T::zero();
                for (&xo, &w) in xi.iter().zip(wx.iter()) {
                    let v = data[base + xo];
                    re = re + v.re * w;
                    im = im + v.im * w;
                }
                let wyz = wzt * wyt;
                sre = sre + re * wyz;
                sim = sim + im * wyz;
            }
        }
        acc[0] = if conj {
            Complex::new(sre, -sim)
        } else {
            Complex::new(sre, sim)
        };
    } else {
        acc.iter_mut().for_each(|a| *a = zero);
        let mut line = [zero; MAX_TERMS];
        let line = &mut line[..nt];
        for (&zo, &wzt) in zi.iter().zip(wz.iter()) {
            for (&yo, &wyt) in yi.iter().zip(wy.iter()) {
                let base = zo + yo;
                line.iter_mut().for_each(|a| *a = zero);
                for (&xo, &w) in xi.iter().zip(wx.iter()) {
                    let vals = &data[base + xo..base + xo + nt];
                    for (l, v) in line.iter_mut().zip(vals) {
                        l.re = l.re + v.re * w;
                        l.im = l.im + v.im * w;
                    }
                }
                let wyz = wzt * wyt;
                for (a, l) in acc.iter_mut().zip(line.iter()) {
                    a.re = a.re + l.re * wyz;
                    a.im = a.im + l.im * wyz;
                }
            }
        }
        if conj {
            acc.iter_mut().for_each(|a| *a = a.conj());
        }
    }
}

/// Like [`gather`], and also the directional derivative `dgrid . grad_u`
/// of every term's interpolant into `dacc[..terms]` (`dgrid` in grid
/// units: the direction's components times `to_grid`). The kernel weights'
/// derivatives come from the same table; the taps are read once.
#[inline(always)]
pub(crate) fn gather_with_derivative<T: Real, const W: usize, const NT: usize>(
    spec: &SpectralVolume<T>,
    table: &KernelTable,
    u: [f64; 3],
    dgrid: [f64; 3],
    acc: &mut [Complex<T>],
    dacc: &mut [Complex<T>],
) {
    // F(u) = conj F(-u), so grad F(u) = -conj (grad F)(-u).
    let (conj, u) = stored_half(u);
    let (qx, wx, dx) = table.weights_and_derivatives::<W>(u[0]);
    let (qy, wy, dy) = table.weights_and_derivatives::<W>(u[1]);
    let (qz, wz, dz) = table.weights_and_derivatives::<W>(u[2]);
    let nt = if NT == 0 { spec.shape().terms } else { NT };
    debug_assert_eq!(nt, spec.shape().terms);
    // Per x row the value sum r0 and the x-derivative sum r1; the row's
    // weights in the value and in the directional derivative:
    // value += wz wy r0, deriv += wz wy gx r1 + (gy wz dy + gz dz wy) r0.
    let wx: [T; W] = wx.map(T::cast);
    let dxs: [T; W] = dx.map(|v| T::cast(v * dgrid[0]));
    let [xi, yi, zi] = stencil_offsets::<T, W>(spec, [qx, qy, qz]);
    let data = spec.data();
    let zero = Complex::new(T::zero(), T::zero());
    let acc = &mut acc[..nt];
    let dacc = &mut dacc[..nt];
    acc.iter_mut().for_each(|a| *a = zero);
    dacc.iter_mut().for_each(|a| *a = zero);
    let mut r0 = [zero; MAX_TERMS];
    let mut r1 = [zero; MAX_TERMS];
    let (r0, r1) = (&mut r0[..nt], &mut r1[..nt]);
    for tz in 0..W {
        for ty in 0..W {
            let base = zi[tz] + yi[ty];
            r0.iter_mut().for_each(|a| *a = zero);
            r1.iter_mut().for_each(|a| *a = zero);
            for tx in 0..W {
                let o = base + xi[tx];
                let vals = &data[o..o + nt];
                let (w, d) = (wx[tx], dxs[tx]);
                for ((a, b), v) in r0.iter_mut().zip(r1.iter_mut()).zip(vals) {
                    a.re = a.re + v.re * w;
                    a.im = a.im + v.im * w;
                    b.re = b.re + v.re * d;
                    b.im = b.im + v.im * d;
                }
            }
            let wv = T::cast(wz[tz] * wy[ty]);
            let w1 = T::cast(dgrid[1] * wz[tz] * dy[ty] + dgrid[2] * dz[tz] * wy[ty]);
            for (((a, da), x0), x1) in acc.iter_mut().zip(dacc.iter_mut()).zip(r0.iter()).zip(r1.iter()) {
                a.re = a.re + x0.re * wv;
                a.im = a.im + x0.im * wv;
                da.re = da.re + x1.re * wv + x0.re * w1;
                da.im = da.im + x1.im * wv + x0.im * w1;
            }
        }
    }
    if conj {
        acc.iter_mut().for_each(|a| *a = a.conj());
        dacc.iter_mut().for_each(|a| *a = -a.conj());
    }
}

/// How a slice sample sums its stencil: the portable loops, or vectors
/// across the interleaved terms ([`Lanes`]).
pub(crate) trait Gatherer<T: Real>: Copy {
    /// [`gather`].
    fn gather(self, spec: &SpectralVolume<T>, table: &KernelTable, u: [f64; 3], acc: &mut [Complex<T>]);
    /// [`gather_with_derivative`].
    fn gather_with_derivative(
        self,
        spec: &SpectralVolume<T>,
        table: &KernelTable,
        u: [f64; 3],
        dgrid: [f64; 3],
        acc: &mut [Complex<T>],
        dacc: &mut [Complex<T>],
    );
    /// Starts loading the stencil of the sample at `u` (inside the band)
    /// into the cache, ahead of its gather; changes no value.
    #[inline(always)]
    fn prefetch(self, spec: &SpectralVolume<T>, u: [f64; 3]) {
        let _ = (spec, u);
    }
}

/// Hints every cache line of the stencil at `u` (inside the band), so
/// that its loads are under way before the gather needs them: a slice
/// sample's `W^2` rows of cells lie at unrelated addresses, and waiting on
/// them one sample at a time is what bounds the frame (docs/PERFORMANCE.md).
/// A line shared with the previous cell is hinted once.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
fn prefetch_stencil<T: Real, const W: usize>(
    spec: &SpectralVolume<T>,
    hint: crate::simd::CacheHint,
    data: &[f32],
    u: [f64; 3],
) {
    if !crate::simd::CacheHint::HINTS {
        return;
    }
    let (_, m) = stored_half(u);
    let [xi, yi, zi] = stencil_offsets::<T, W>(spec, m.map(|x| spec.kernel().first_tap(x)));
    let mut last = usize::MAX;
    for &zo in zi {
        for &yo in yi {
            for &xo in xi {
                let at = 2 * (zo + yo + xo);
                if at / LINE_FLOATS != last {
                    last = at / LINE_FLOATS;
                    hint.touch(data, at);
                }
            }
        }
    }
}

/// Floats in a 64-byte cache line.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
const LINE_FLOATS: usize = 16;

/// The portable loops, `W` taps per axis, `NT` terms (0: read at run time).
#[derive(Clone, Copy)]
pub(crate) struct Portable<const W: usize, const NT: usize>;

impl<T: Real, const W: usize, const NT: usize> Gatherer<T> for Portable<W, NT> {
    #[inline(always)]
    fn gather(self, spec: &SpectralVolume<T>, table: &KernelTable, u: [f64; 3], acc: &mut [Complex<T>]) {
        gather::<T, W, NT>(spec, table, u, acc)
    }
    #[inline(always)]
    fn gather_with_derivative(
        self,
        spec: &SpectralVolume<T>,
        table: &KernelTable,
        u: [f64; 3],
        dgrid: [f64; 3],
        acc: &mut [Complex<T>],
        dacc: &mut [Complex<T>],
    ) {
        gather_with_derivative::<T, W, NT>(spec, table, u, dgrid, acc, dacc)
    }
}

/// The stencil sum in `f32` vectors of the level `S`: a cell's terms are
/// `2 nt` consecutive floats, read as `NV` vectors from the cell's start
/// (lanes past its terms hold the next cells' values and are dropped), so
/// each tap is `NV` loads and `NV` fused multiply-adds whatever the term
/// count. Samples whose stencil reaches the end of the storage take the
/// portable loops.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[derive(Clone, Copy)]
pub(crate) struct Lanes<'a, S: pulp::Simd, const W: usize, const NV: usize> {
    pub simd: S,
    /// The spectrum's values as interleaved floats.
    pub data: &'a [f32],
    /// The prefetch of the next samples' stencils.
    pub hint: crate::simd::CacheHint,
}

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
impl<S: pulp::Simd, const W: usize, const NV: usize> Lanes<'_, S, W, NV> {
    /// Floats read per tap.
    const SPAN: usize = NV * S::F32_LANES;

    /// Whether every tap's `SPAN` floats lie in the storage.
    #[inline(always)]
    fn fits(&self, xi: &[usize; W], yi: &[usize; W], zi: &[usize; W]) -> bool {
        let max = |a: &[usize; W]| a.iter().fold(0, |m, &v| m.max(v));
        2 * (max(xi) + max(yi) + max(zi)) + Self::SPAN <= self.data.len()
    }

    /// The `NV` vectors of the cell at storage offset `cell` (in complex
    /// values).
    #[inline(always)]
    fn load(&self, cell: usize) -> &[S::f32s] {
        let o = 2 * cell;
        S::as_simd_f32s(&self.data[o..o + Self::SPAN]).0
    }
}

/// Each weight in every lane. A loop, not a closure: closures do not
/// inline into the level's target-feature context, and the splats would
/// become calls.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
fn splat_all<S: pulp::Simd, const W: usize>(simd: S, w: [f64; W]) -> [S::f32s; W] {
    let mut out = [simd.splat_f32s(0.0); W];
    for (o, &x) in out.iter_mut().zip(w.iter()) {
        *o = simd.splat_f32s(x as f32);
    }
    out
}

/// The first `nt` complex values of `v`, conjugated when `conj`.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
fn unpack<T: Real, V: bytemuck::Pod>(v: &[V], nt: usize, conj: bool, out: &mut [Complex<T>]) {
    let flat: &[f32] = bytemuck::cast_slice(v);
    let sign = if conj { -1.0 } else { 1.0 };
    for (o, pair) in out[..nt].iter_mut().zip(flat.chunks_exact(2)) {
        *o = Complex::new(T::cast(pair[0] as f64), T::cast((sign * pair[1]) as f64));
    }
}

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
impl<T: Real, S: pulp::Simd, const W: usize, const NV: usize> Gatherer<T> for Lanes<'_, S, W, NV> {
    #[inline(always)]
    fn gather(self, spec: &SpectralVolume<T>, table: &KernelTable, u: [f64; 3], acc: &mut [Complex<T>]) {
        let (conj, um) = stored_half(u);
        let (qx, wx) = table.weights::<W>(um[0]);
        let (qy, wy) = table.weights::<W>(um[1]);
        let (qz, wz) = table.weights::<W>(um[2]);
        let [xi, yi, zi] = stencil_offsets::<T, W>(spec, [qx, qy, qz]);
        if !self.fits(xi, yi, zi) {
            return gather::<T, W, 0>(spec, table, u, acc);
        }
        let simd = self.simd;
        let zero = simd.splat_f32s(0.0);
        let wxs = splat_all(simd, wx);
        let mut sum = [zero; NV];
        for (&zo, &wzt) in zi.iter().zip(wz.iter()) {
            for (&yo, &wyt) in yi.iter().zip(wy.iter()) {
                let base = zo + yo;
                let mut line = [zero; NV];
                for (&xo, &w) in xi.iter().zip(wxs.iter()) {
                    let v = self.load(base + xo);
                    for (l, &x) in line.iter_mut().zip(v) {
                        *l = simd.mul_add_e_f32s(x, w, *l);
                    }
                }
                let wyz = simd.splat_f32s((wzt * wyt) as f32);
                for (a, &l) in sum.iter_mut().zip(line.iter()) {
                    *a = simd.mul_add_e_f32s(l, wyz, *a);
                }
            }
        }
        unpack(&sum, spec.shape().terms, conj, acc);
    }

    #[inline(always)]
    fn prefetch(self, spec: &SpectralVolume<T>, u: [f64; 3]) {
        prefetch_stencil::<T, W>(spec, self.hint, self.data, u)
    }

    #[inline(always)]
    fn gather_with_derivative(
        self,
        spec: &SpectralVolume<T>,
        table: &KernelTable,
        u: [f64; 3],
        dgrid: [f64; 3],
        acc: &mut [Complex<T>],
        dacc: &mut [Complex<T>],
    ) {
        let (conj, um) = stored_half(u);
        let (qx, wx, dx) = table.weights_and_derivatives::<W>(um[0]);
        let (qy, wy, dy) = table.weights_and_derivatives::<W>(um[1]);
        let (qz, wz, dz) = table.weights_and_derivatives::<W>(um[2]);
        let [xi, yi, zi] = stencil_offsets::<T, W>(spec, [qx, qy, qz]);
        if !self.fits(xi, yi, zi) {
            return gather_with_derivative::<T, W, 0>(spec, table, u, dgrid, acc, dacc);
        }
        let simd = self.simd;
        let zero = simd.splat_f32s(0.0);
        // As in gather_with_derivative: per x row the value sum r0 and the
        // x-derivative sum r1, combined with the row's two weights.
        let wxs = splat_all(simd, wx);
        let dxs = splat_all(simd, dx.map(|d| d * dgrid[0]));
        let mut sum = [zero; NV];
        let mut dsum = [zero; NV];
        for tz in 0..W {
            for ty in 0..W {
                let base = zi[tz] + yi[ty];
                let mut r0 = [zero; NV];
                let mut r1 = [zero; NV];
                for tx in 0..W {
                    let v = self.load(base + xi[tx]);
                    for ((a, b), &x) in r0.iter_mut().zip(r1.iter_mut()).zip(v) {
                        *a = simd.mul_add_e_f32s(x, wxs[tx], *a);
                        *b = simd.mul_add_e_f32s(x, dxs[tx], *b);
                    }
                }
                let wv = simd.splat_f32s((wz[tz] * wy[ty]) as f32);
                let w1 = simd.splat_f32s((dgrid[1] * wz[tz] * dy[ty] + dgrid[2] * dz[tz] * wy[ty]) as f32);
                for n in 0..NV {
                    sum[n] = simd.mul_add_e_f32s(r0[n], wv, sum[n]);
                    dsum[n] = simd.mul_add_e_f32s(r1[n], wv, simd.mul_add_e_f32s(r0[n], w1, dsum[n]));
                }
            }
        }
        let nt = spec.shape().terms;
        unpack(&sum, nt, conj, acc);
        // grad F(u) = -conj (grad F)(-u): the derivative's real part flips.
        unpack(&dsum, nt, false, dacc);
        if conj {
            dacc[..nt].iter_mut().for_each(|a| *a = -a.conj());
        }
    }
}

/// Calls `$body` with the const kernel width `$w` bound to the runtime width.
macro_rules! with_width {
    ($width:expr, $w:ident, $body:expr) => {
        match $width {
            1 => {
                const $w: usize = 1;
                $body
            }
            2 => {
                const $w: usize = 2;
                $body
            }
            3 => {
                const $w: usize = 3;
                $body
            }
            4 => {
                const $w: usize = 4;
                $body
            }
            5 => {
                const $w: usize = 5;
                $body
            }
            6 => {
                const $w: usize = 6;
                $body
            }
            7 => {
                const $w: usize = 7;
                $body
            }
            8 => {
                const $w: usize = 8;
                $body
            }
            9 => {
                const $w: usize = 9;
                $body
            }
            10 => {
                const $w: usize = 10;
                $body
            }
            11 => {
                const $w: usize = 11;
                $body
            }
            12 => {
                const $w: usize = 12;
                $body
            }
            13 => {
                const $w: usize = 13;
                $body
            }
            14 => {
                const $w: usize = 14;
                $body
            }
            15 => {
                const $w: usize = 15;
                $body
            }
            16 => {
                const $w: usize = 16;
                $body
            }
            other => unreachable!("kernel width {other} is checked when the spectrum is built"),
        }
    };
}
pub(crate) use with_width;

impl<T: Real> SpectralVolume<T> {
    /// The interpolated continuous spectrum of every term at world frequency
    /// `w`: `F_t(w) = V scale_t sum_n f_t[n] exp(-2 pi i w.x_n)` of the
    /// background-subtracted term, zero outside the Nyquist box (or the
    /// cropped band, [`crate::spectrum::image_band`]). This is
    /// the value the slicer puts on the plane (before the image phase), for
    /// tests and probes; frames use the batched path.
    ///
    /// # Panics
    /// If `out` is shorter than the number of terms.
    pub fn evaluate(&self, w: [f64; 3], out: &mut [Complex<f64>]) {
        self.evaluate_with_derivative(w, DVec3::ZERO, out, &mut [Complex::new(0.0, 0.0); MAX_TERMS]);
    }

    /// [`SpectralVolume::evaluate`] and the directional derivative
    /// `d . grad_w F_t(w)` of each term (zero outside the Nyquist box).
    ///
    /// # Panics
    /// If `out` or `dout` is shorter than the number of terms.
    pub fn evaluate_with_derivative(&self, w: [f64; 3], d: DVec3, out: &mut [Complex<f64>], dout: &mut [Complex<f64>]) {
        let map = GridMap::new(self);
        let nt = self.shape().terms;
        assert!(
            out.len() >= nt && dout.len() >= nt,
            "evaluate needs one output per term"
        );
        let zero = Complex::new(0.0, 0.0);
        if !map.inside(w) {
            out[..nt].iter_mut().for_each(|o| *o = zero);
            dout[..nt].iter_mut().for_each(|o| *o = zero);
            return;
        }
        let g = map.to_grid;
        let u = [w[0] * g[0], w[1] * g[1], w[2] * g[2]];
        let dgrid = [d.x * g[0], d.y * g[1], d.z * g[2]];
        let mut acc = [Complex::new(T::zero(), T::zero()); MAX_TERMS];
        let mut dacc = acc;
        with_width!(
            self.kernel().width(),
            W,
            gather_with_derivative::<T, W, 0>(self, self.kernel_table(), u, dgrid, &mut acc, &mut dacc)
        );
        let eps = self.center_shift();
        let s = self.spacing();
        let shift = DVec3::new(eps[0] * s[0], eps[1] * s[1], eps[2] * s[2]);
        let tau = 2.0 * std::f64::consts::PI;
        let phase = Complex::from_polar(1.0, -tau * shift.dot(DVec3::from_array(w)));
        // d/dw of the phase: -2 pi i (d . shift).
        let dphase = Complex::new(0.0, -tau * d.dot(shift));
        let v = self.voxel_volume();
        for t in 0..nt {
            let k = v * self.terms()[t].scale;
            let a = Complex::new(acc[t].re.widen(), acc[t].im.widen());
            let da = Complex::new(dacc[t].re.widen(), dacc[t].im.widen());
            out[t] = a * phase * k;
            dout[t] = (da + a * dphase) * phase * k;
        }
    }
}

#[cfg(all(test, any(target_arch = "x86_64", target_arch = "aarch64")))]
mod tests {
    use super::*;
    use crate::kernel::Kernel;
    use crate::simd::{SimdLevel, Token};
    use crate::volume::Volume;

    /// `[vector value, vector value beside the derivative, vector
    /// derivative, portable value, portable derivative]` at one point.
    type Sums = [[Complex<f32>; MAX_TERMS]; 5];

    /// Gathers at `u` with the vector loops of the level and the portable ones.
    struct Both<'a> {
        spec: &'a SpectralVolume<f32>,
        u: [f64; 3],
        dgrid: [f64; 3],
    }

    impl pulp::WithSimd for Both<'_> {
        type Output = Sums;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, simd: S) -> Sums {
            let (spec, u, dgrid) = (self.spec, self.u, self.dgrid);
            let table = spec.kernel_table();
            let data: &[f32] = bytemuck::cast_slice(spec.data());
            let mut out = [[Complex::new(0.0f32, 0.0); MAX_TERMS]; 5];
            let nv = (2 * spec.shape().terms).div_ceil(S::F32_LANES);
            macro_rules! run {
                ($w:literal, $nv:literal) => {{
                    let lanes = Lanes::<S, $w, $nv> {
                        simd,
                        data,
                        hint: crate::simd::CacheHint::new(),
                    };
                    let [a, b, c, d, e] = &mut out;
                    // The hint reads the same stencil's offsets: it must
                    // not step outside them at the band's corners.
                    Gatherer::<f32>::prefetch(lanes, spec, u);
                    lanes.gather(spec, table, u, a);
                    lanes.gather_with_derivative(spec, table, u, dgrid, b, c);
                    Portable::<$w, 0>.gather_with_derivative(spec, table, u, dgrid, d, e);
                }};
            }
            // The vector counts the frame's loops use (renderer::SliceOp).
            match (spec.kernel().width(), nv) {
                (2, 1) => run!(2, 1),
                (2, 2) => run!(2, 2),
                (2, 3 | 4) => run!(2, 4),
                (4, 1) => run!(4, 1),
                (4, 2) => run!(4, 2),
                (4, 3 | 4) => run!(4, 4),
                (6, 1) => run!(6, 1),
                (6, 2) => run!(6, 2),
                (6, 3 | 4) => run!(6, 4),
                #[cfg(target_arch = "aarch64")]
                (2, 5..=8) => run!(2, 8),
                #[cfg(target_arch = "aarch64")]
                (4, 5..=8) => run!(4, 8),
                #[cfg(target_arch = "aarch64")]
                (6, 5..=8) => run!(6, 8),
                other => panic!("no vector loop for {other:?}"),
            }
            out
        }
    }

    /// The vector loops (and their prefetch) against the portable ones at
    /// every SIMD level the machine has, for 1, 3, 7 and 14 terms (14: up
    /// to 8 NEON vectors a cell, 4 of AVX2, 2 of AVX-512) and three kernel
    /// widths, at random points, both signs of `u_x` (the Hermitian half)
    /// and the band's corners (whose stencils reach the storage's end,
    /// where the vector loops hand over to the portable ones). Bound: 2e-6
    /// of the largest magnitude of the term's values over the points (f32
    /// sums of up to 216 products in another order).
    #[test]
    fn vector_gathers_match_the_portable_loops() {
        let n = 12;
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let vols: Vec<Volume> = (0..14)
            .map(|_| {
                let v: Vec<f32> = (0..n * n * n).map(|_| (next() - 0.3) as f32).collect();
                Volume::from_vec([n, n, n], [1.0, 1.2, 0.9], v).unwrap()
            })
            .collect();
        let levels: Vec<Token> = SimdLevel::available()
            .into_iter()
            .filter(|&l| l != SimdLevel::Portable)
            .filter_map(Token::new)
            .collect();
        if levels.is_empty() {
            eprintln!("no vector level on this CPU: nothing to compare");
            return;
        }
        let mut worst = 0.0f64;
        for kernel in [Kernel::Trilinear, Kernel::KeysCubic, Kernel::exp_semicircle(6, 2.0)] {
            for nt in [1usize, 3, 7, 14] {
                let refs: Vec<&Volume> = vols[..nt].iter().collect();
                let spec = SpectralVolume::<f32>::build(&refs, kernel, 2.0, |_| {}).unwrap();
                let band = spec.shape().band.map(|b| b as f64);
                let mut points: Vec<[f64; 3]> = (0..300)
                    .map(|_| std::array::from_fn(|a| (2.0 * next() - 1.0) * band[a]))
                    .collect();
                for corner in 0..8 {
                    let sign = |bit: usize| if corner >> bit & 1 == 1 { 1.0 } else { -1.0 };
                    points.push([sign(0) * band[0], sign(1) * band[1], sign(2) * band[2]]);
                }
                let dgrid = [0.3, -0.5, 0.8];
                for &token in &levels {
                    let sums: Vec<Sums> = points
                        .iter()
                        .map(|&u| {
                            let op = Both { spec: &spec, u, dgrid };
                            match token {
                                #[cfg(target_arch = "x86_64")]
                                Token::Avx2(s) => pulp::Simd::vectorize(s, op),
                                #[cfg(target_arch = "x86_64")]
                                Token::Avx512(s) => pulp::Simd::vectorize(s, op),
                                #[cfg(target_arch = "aarch64")]
                                Token::Neon(s) => pulp::Simd::vectorize(s, op),
                                Token::Portable => unreachable!(),
                            }
                        })
                        .collect();
                    for t in 0..nt {
                        let scale = |i: usize| sums.iter().map(|s| s[i][t].norm() as f64).fold(0.0, f64::max);
                        let (sv, sd) = (scale(3), scale(4));
                        for s in &sums {
                            let d = |a: Complex<f32>, b: Complex<f32>| (a - b).norm() as f64;
                            let e = (d(s[0][t], s[3][t]) / sv)
                                .max(d(s[1][t], s[3][t]) / sv)
                                .max(d(s[2][t], s[4][t]) / sd);
                            worst = worst.max(e);
                            assert!(
                                e < 2e-6,
                                "{:?}, {kernel:?}, {nt} terms, term {t}: {e:.2e} of the largest value",
                                token.level()
                            );
                        }
                    }
                }
            }
        }
        eprintln!("vector gathers against the portable loops: worst {worst:.2e} of the largest value (bound 2e-6)");
    }
}
