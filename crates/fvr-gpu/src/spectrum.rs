//! The spectral volume on the GPU: one 3D `rg32float` texture per term
//! ([`SpectrumFormat::Complex32`]), or two terms per `rgba16float` texture
//! sampled with the hardware trilinear filter ([`SpectrumFormat::PackedHalf`]).

use fvr_core::kernel::{Kernel, KernelTable, MAX_WIDTH};
use fvr_core::slice::MAX_TERMS;
use fvr_core::spectrum::{SpectralVolume, SpectrumShape, TermSpectrum};
use half::f16;

use crate::context::GpuContext;
use crate::error::GpuError;

/// Bytes per texel: one complex f32 (`rg32float`), or two complex f16
/// (`rgba16float`): the same 8 bytes, so a packed texture holds twice the terms.
const TEXEL_BYTES: u64 = 8;

/// Most bytes one `write_texture` call stages (a few z slabs at a time, so
/// uploading a large spectrum never holds a second copy of it).
const UPLOAD_CHUNK: u64 = 32 << 20;

/// The largest magnitude a [`SpectrumFormat::PackedHalf`] term is scaled to:
/// `2^15`, half the f16 range (65504), so rounding the largest value can
/// never reach infinity, and a GPU that filters at f16 precision stays in
/// range too (a convex combination of texels is no larger than they are).
/// The price is one of the 29 binades of f16 normals at the bottom.
const HALF_TARGET: f64 = 32768.0;

/// How a [`GpuSpectrum`] holds its term spectra, and so which gather the
/// slice pass runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpectrumFormat {
    /// One `rg32float` texture per term, read texel by texel (`textureLoad`)
    /// over the kernel's `W^3` stencil with the CPU's tap polynomials: every
    /// kernel, the CPU slice to f32 rounding (relative RMSE below 1e-5).
    #[default]
    Complex32,
    /// Terms `2j` and `2j + 1` share one `rgba16float` texture (re, im, re,
    /// im; an odd last term is paired with zeros), sampled with the hardware
    /// trilinear filter: [`Kernel::Trilinear`] only (the filter is that
    /// kernel), half the texture memory of `Complex32` for two terms or
    /// more, and one filtered fetch per bin and pair of terms (six with the
    /// depth cue, whose kernel derivative is taken exactly from filtered
    /// samples on the faces of the cell) instead of eight loads per term.
    /// On lavapipe, where a filtered fetch costs about eight loads, plain
    /// frames slice 1.3x (one term) to 2.9x (16 terms) faster than
    /// `Complex32`, depth-cued ones slower (0.54x for one term, 0.83x for
    /// 16); on GPUs with texture units the fetch counts are what counts.
    ///
    /// Values are rounded to f16 (11 significant bits: relative error at most
    /// `2^-11 = 4.9e-4` per value) after each term is multiplied by a power
    /// of two that brings its largest magnitude into `(2^14, 2^15]`
    /// ([`GpuSpectrum::storage_scales`]), so spectra beyond the f16 range
    /// (65504; a 48^3 volume's DC term is easily 1e5) neither overflow to
    /// infinity nor lose their small values to f16 subnormals needlessly; the
    /// slice divides the scale back out of the term's coefficient, exactly
    /// (a power of two). The accuracy bound is measured in `tests/packed.rs`.
    PackedHalf,
}

impl SpectrumFormat {
    /// The texture format of this layout.
    pub fn texture_format(self) -> wgpu::TextureFormat {
        match self {
            SpectrumFormat::Complex32 => wgpu::TextureFormat::Rg32Float,
            SpectrumFormat::PackedHalf => wgpu::TextureFormat::Rgba16Float,
        }
    }

    /// Terms per texture.
    pub fn terms_per_texture(self) -> usize {
        match self {
            SpectrumFormat::Complex32 => 1,
            SpectrumFormat::PackedHalf => 2,
        }
    }
}

/// What the frame passes need to know about the spectrum, copied from it.
#[derive(Debug, Clone)]
pub(crate) struct SpectrumInfo {
    pub shape: SpectrumShape,
    pub spacing: [f64; 3],
    pub center_shift: [f64; 3],
    pub terms: Vec<TermSpectrum>,
    pub kernel: Kernel,
    pub degree: usize,
    pub bounding_radius: f64,
    /// The spectrum's band tolerance (the frame margin follows it).
    pub band_tolerance: f64,
    /// The spectrum's skip edge (where the slice stops).
    pub skip_edge: f64,
    /// Half-extent of the volume's cell box per axis (the background's chord).
    pub half_extent: [f64; 3],
    /// How the terms are stored (which gather the slice runs).
    pub format: SpectrumFormat,
    /// Per term: the texture holds the term's values times this power of
    /// two (1 for [`SpectrumFormat::Complex32`]); the slice divides it out
    /// of the term's coefficient.
    pub storage_scales: Vec<f64>,
}

impl SpectrumInfo {
    /// The spectrum facts the CPU renderer's per-frame constants take
    /// (`fvr_core::renderer::SliceConstants`).
    pub fn facts(&self) -> fvr_core::renderer::SpectrumFacts {
        fvr_core::renderer::SpectrumFacts {
            grid: self.shape.grid,
            band: self.shape.band,
            spacing: self.spacing,
            center_shift: self.center_shift,
            bounding_radius: self.bounding_radius,
            scale_ref: self.terms.iter().fold(0.0f64, |m, t| m.max(t.scale)),
            band_tolerance: self.band_tolerance,
            skip_edge: self.skip_edge,
        }
    }
}

/// Checks that a spectrum of `shape` fits a device with `limits`: each
/// term's texture side against `max_texture_dimension_3d`, the kernel width
/// and term count against what the shaders handle. Call it with
/// [`GpuContext::limits`] before building a spectrum for the GPU.
pub fn check_spectrum_fits(limits: &wgpu::Limits, shape: &SpectrumShape, kernel_width: usize) -> Result<(), GpuError> {
    let side = *shape.stored.iter().max().expect("three axes") as u64;
    if side > limits.max_texture_dimension_3d as u64 {
        return Err(GpuError::ExceedsLimit {
            what: format!(
                "a term texture of {}x{}x{} texels (grid {:?} with halo {})",
                shape.stored[0], shape.stored[1], shape.stored[2], shape.grid, shape.halo
            ),
            need: side,
            limit_name: "max_texture_dimension_3d",
            limit: limits.max_texture_dimension_3d as u64,
        });
    }
    if shape.terms == 0 || shape.terms > MAX_TERMS {
        return Err(GpuError::Unsupported(format!(
            "{} term volumes (1..={MAX_TERMS})",
            shape.terms
        )));
    }
    if kernel_width == 0 || kernel_width > MAX_WIDTH {
        return Err(GpuError::Unsupported(format!("kernel width {kernel_width}")));
    }
    Ok(())
}

/// The descriptor of one term texture of a spectrum with stored extents
/// `stored` in `format` (the upload and [`check_spectrum_allocates`] share
/// it, so the check allocates what the upload will).
fn term_texture_descriptor<'a>(
    label: &'a str,
    stored: [usize; 3],
    format: SpectrumFormat,
) -> wgpu::TextureDescriptor<'a> {
    let [nxs, nys, nzs] = stored;
    wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: nxs as u32,
            height: nys as u32,
            depth_or_array_layers: nzs as u32,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D3,
        format: format.texture_format(),
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    }
}

/// Bytes of the term textures a spectrum of `shape` takes in `format`.
pub fn spectrum_texture_bytes(shape: &SpectrumShape, format: SpectrumFormat) -> u64 {
    let [nxs, nys, nzs] = shape.stored;
    shape.terms.div_ceil(format.terms_per_texture()) as u64 * (nxs * nys * nzs) as u64 * TEXEL_BYTES
}

/// Creates the term textures of a spectrum of `shape` in `format` and drops
/// them again, so a device that cannot hold them says so before the
/// spectrum is built, not after minutes of preprocessing. Two refusals that
/// the limits do not show are caught: one texture over the driver's largest
/// allocation (Vulkan's `maxMemoryAllocationSize`, 2 GiB on lavapipe, about
/// 4 GiB on some drivers: a 512^3 volume's term at oversampling 2 is 4.3
/// GiB), and too little memory for all of them. Nothing is uploaded or
/// cleared (wgpu zeroes a texture on first use), so this costs the
/// allocations alone. [`check_spectrum_fits`] runs first, so the
/// textures are only created when the limits allow them.
pub fn check_spectrum_allocates(
    ctx: &GpuContext,
    shape: &SpectrumShape,
    kernel_width: usize,
    format: SpectrumFormat,
) -> Result<(), GpuError> {
    check_spectrum_fits(&ctx.limits(), shape, kernel_width)?;
    let count = shape.terms.div_ceil(format.terms_per_texture());
    let [nxs, nys, nzs] = shape.stored;
    let total = spectrum_texture_bytes(shape, format);
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    let mut held = Vec::with_capacity(count);
    for j in 0..count {
        let what = format!(
            "creating texture {} of {count} of the spectrum ({nxs}x{nys}x{nzs} {:?}, {:.2} GiB each, {:.2} GiB in all)",
            j + 1,
            format.texture_format(),
            gib(total / count as u64),
            gib(total)
        );
        let texture = ctx.scoped(&what, || {
            ctx.device.create_texture(&term_texture_descriptor(
                "fvr spectrum allocation check",
                shape.stored,
                format,
            ))
        })?;
        held.push(texture);
    }
    for t in held {
        t.destroy();
    }
    Ok(())
}

/// A [`SpectralVolume<f32>`] uploaded for the compute passes: 3D textures of
/// the stored (haloed) extents `(nxs, nys, nzs)`, texel `(xs, ys, zs)`
/// holding the value of stored cell `(xs, ys, zs)` (plain `[z][y][x]`
/// order), laid out as the [`SpectrumFormat`] says: term `t` in texture `t`
/// (`Complex32`) or in channels `2 (t % 2)..` of texture `t / 2`
/// (`PackedHalf`); plus the kernel's tap-weight series in a storage buffer.
#[derive(Debug)]
pub struct GpuSpectrum {
    pub(crate) info: SpectrumInfo,
    textures: Vec<wgpu::Texture>,
    pub(crate) views: Vec<wgpu::TextureView>,
    pub(crate) cheb: wgpu::Buffer,
    bytes: u64,
}

impl GpuSpectrum {
    /// Uploads `spectrum` as [`SpectrumFormat::Complex32`], after checking
    /// it against the device's limits (see [`check_spectrum_fits`]); running
    /// out of memory on the way is [`GpuError::OutOfMemory`].
    pub fn upload(ctx: &GpuContext, spectrum: &SpectralVolume<f32>) -> Result<Self, GpuError> {
        Self::upload_with(ctx, spectrum, SpectrumFormat::Complex32)
    }

    /// Uploads `spectrum` in `format`. [`SpectrumFormat::PackedHalf`] needs
    /// a [`Kernel::Trilinear`] spectrum (any other kernel is
    /// [`GpuError::Unsupported`], naming it: the hardware filter is the
    /// trilinear kernel and nothing else), an adapter that filters
    /// `rgba16float` (core WebGPU guarantees it; checked anyway) and finite
    /// values; the limits are those of `Complex32` (same texture sides,
    /// half the textures).
    pub fn upload_with(
        ctx: &GpuContext,
        spectrum: &SpectralVolume<f32>,
        format: SpectrumFormat,
    ) -> Result<Self, GpuError> {
        let shape = *spectrum.shape();
        let kernel = spectrum.kernel();
        check_spectrum_fits(&ctx.limits(), &shape, kernel.width())?;
        if format == SpectrumFormat::PackedHalf {
            if kernel != Kernel::Trilinear {
                return Err(GpuError::Unsupported(format!(
                    "the packed half-float spectrum (hardware trilinear filter) needs the trilinear kernel; \
                     this spectrum was built for {}",
                    kernel.describe()
                )));
            }
            let features = ctx
                .adapter
                .get_texture_format_features(wgpu::TextureFormat::Rgba16Float);
            let usages = wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST;
            if !features.allowed_usages.contains(usages)
                || !features.flags.contains(wgpu::TextureFormatFeatureFlags::FILTERABLE)
            {
                return Err(GpuError::Unsupported(format!(
                    "{} cannot sample rgba16float textures with a linear filter",
                    ctx.describe()
                )));
            }
        }
        let [nxs, nys, nzs] = shape.stored;
        let table = spectrum.kernel_table();
        let cheb = chebyshev_taps(table);
        let cheb_buffer = ctx.scoped("creating the kernel-tap buffer", || {
            let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr kernel taps (Chebyshev)"),
                size: (cheb.len() * 4) as u64,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            ctx.queue.write_buffer(&buffer, 0, bytemuck::cast_slice(&cheb));
            buffer
        })?;
        let index = spectrum.index();
        let data = spectrum.data();
        // Stored cell (xs, ys, zs) of term t is data[cell(zs, ys, t) + index.x[xs]].
        let row_of = |zs: usize, ys: usize, t: usize| index.z[zs] + index.y[ys] + t;
        let storage_scales = match format {
            SpectrumFormat::Complex32 => vec![1.0; shape.terms],
            SpectrumFormat::PackedHalf => {
                let mut peak = vec![0.0f32; shape.terms];
                for zs in 0..nzs {
                    for ys in 0..nys {
                        for (t, m) in peak.iter_mut().enumerate() {
                            let row = row_of(zs, ys, t);
                            for &xo in &index.x[..nxs] {
                                let v = data[row + xo];
                                // NaN fails max() silently; keep it visible.
                                *m = if v.re.is_finite() && v.im.is_finite() {
                                    m.max(v.re.abs()).max(v.im.abs())
                                } else {
                                    f32::INFINITY
                                };
                            }
                        }
                    }
                }
                peak.iter()
                    .enumerate()
                    .map(|(t, &m)| {
                        half_scale(m as f64).ok_or_else(|| {
                            GpuError::Unsupported(format!(
                                "term {t}'s largest spectrum magnitude {m:e} is non-finite or beyond what a \
                                 power-of-two scale 2^±{MAX_HALF_EXP} brings into the f16 range"
                            ))
                        })
                    })
                    .collect::<Result<Vec<f64>, GpuError>>()?
            }
        };
        let per_texture = format.terms_per_texture();
        let count = shape.terms.div_ceil(per_texture);
        let slab = (nxs * nys) as u64 * TEXEL_BYTES;
        let per_chunk = (UPLOAD_CHUNK / slab).clamp(1, nzs as u64) as usize;
        let mut textures = Vec::with_capacity(count);
        let mut views = Vec::with_capacity(count);
        let mut staging: Vec<u8> = Vec::with_capacity(per_chunk * slab as usize);
        for j in 0..count {
            let first = j * per_texture;
            let last = (first + per_texture).min(shape.terms) - 1;
            let name = if first == last {
                format!("term {first}")
            } else {
                format!("terms {first}-{last}")
            };
            let label = format!("fvr spectrum {name}");
            let texture = ctx.scoped(&format!("creating the {nxs}x{nys}x{nzs} texture of {name}"), || {
                ctx.device
                    .create_texture(&term_texture_descriptor(&label, shape.stored, format))
            })?;
            for z0 in (0..nzs).step_by(per_chunk) {
                let z1 = (z0 + per_chunk).min(nzs);
                staging.clear();
                for zs in z0..z1 {
                    for ys in 0..nys {
                        match format {
                            SpectrumFormat::Complex32 => {
                                let row = row_of(zs, ys, first);
                                for &xo in &index.x[..nxs] {
                                    let v = data[row + xo];
                                    staging.extend_from_slice(bytemuck::bytes_of(&[v.re, v.im]));
                                }
                            }
                            SpectrumFormat::PackedHalf => {
                                // The scales are powers of two: v * s is exact in f32,
                                // so each value is rounded once, to nearest even.
                                let s0 = storage_scales[first] as f32;
                                let row0 = row_of(zs, ys, first);
                                let second =
                                    (last > first).then(|| (row_of(zs, ys, last), storage_scales[last] as f32));
                                for &xo in &index.x[..nxs] {
                                    let a = data[row0 + xo];
                                    let b = second
                                        .map_or(num_complex::Complex::new(0.0, 0.0), |(row1, s1)| data[row1 + xo] * s1);
                                    let texel = [a.re * s0, a.im * s0, b.re, b.im].map(|x| f16::from_f32(x).to_bits());
                                    staging.extend_from_slice(bytemuck::bytes_of(&texel));
                                }
                            }
                        }
                    }
                }
                ctx.scoped(&format!("uploading {name}"), || {
                    ctx.queue.write_texture(
                        wgpu::TexelCopyTextureInfo {
                            texture: &texture,
                            mip_level: 0,
                            origin: wgpu::Origin3d {
                                x: 0,
                                y: 0,
                                z: z0 as u32,
                            },
                            aspect: wgpu::TextureAspect::All,
                        },
                        &staging,
                        wgpu::TexelCopyBufferLayout {
                            offset: 0,
                            bytes_per_row: Some((nxs as u64 * TEXEL_BYTES) as u32),
                            rows_per_image: Some(nys as u32),
                        },
                        wgpu::Extent3d {
                            width: nxs as u32,
                            height: nys as u32,
                            depth_or_array_layers: (z1 - z0) as u32,
                        },
                    )
                })?;
            }
            views.push(texture.create_view(&wgpu::TextureViewDescriptor {
                label: Some(&format!("fvr spectrum {name} view")),
                ..Default::default()
            }));
            textures.push(texture);
        }
        let index = ctx.queue.submit([]);
        ctx.wait(Some(index), "uploading the spectrum")?;
        Ok(Self {
            info: SpectrumInfo {
                shape,
                spacing: spectrum.spacing(),
                center_shift: spectrum.center_shift(),
                terms: spectrum.terms().to_vec(),
                kernel,
                degree: table.degree(),
                bounding_radius: spectrum.bounding_radius(),
                band_tolerance: spectrum.band_tolerance(),
                skip_edge: spectrum.skip_edge(),
                half_extent: spectrum.half_extent(),
                format,
                storage_scales,
            },
            bytes: spectrum_texture_bytes(&shape, format),
            textures,
            views,
            cheb: cheb_buffer,
        })
    }

    /// The textures: one per term (`Complex32`) or per pair of terms (`PackedHalf`).
    pub fn textures(&self) -> &[wgpu::Texture] {
        &self.textures
    }

    /// How the terms are stored.
    pub fn format(&self) -> SpectrumFormat {
        self.info.format
    }

    /// Per term, the power of two its stored values were multiplied by (all
    /// 1 for `Complex32`; for `PackedHalf` the one that puts the term's
    /// largest magnitude in `(2^14, 2^15]`). The slice undoes it.
    pub fn storage_scales(&self) -> &[f64] {
        &self.info.storage_scales
    }

    /// The storage shape of the spectrum this came from.
    pub fn shape(&self) -> &SpectrumShape {
        &self.info.shape
    }

    /// The kernel the spectrum was deapodized for.
    pub fn kernel(&self) -> Kernel {
        self.info.kernel
    }

    /// Bytes of texture memory the terms occupy.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
}

/// Scales of [`half_scale`] stay within `2^-MAX_HALF_EXP..=2^MAX_HALF_EXP`,
/// so `s` and `1 / s` are far from the ends of f32 and a coefficient times
/// `1 / s` stays representable.
const MAX_HALF_EXP: i32 = 64;

/// The power of two `s` with `peak * s` in `(HALF_TARGET / 2, HALF_TARGET]`
/// (1 for an all-zero term); `None` for a non-finite peak or one that needs
/// a scale beyond `2^±MAX_HALF_EXP` (peaks outside about `9e-16..6e23`; a
/// term normalised to its largest deviation has spectrum values no larger
/// than its voxel count times its deapodization, so neither happens in
/// practice, and refusing beats overflowing to infinity or flushing to zero).
fn half_scale(peak: f64) -> Option<f64> {
    if !peak.is_finite() {
        return None;
    }
    if peak == 0.0 {
        return Some(1.0);
    }
    // log2 can be off by one at exact powers of two: settle by comparison.
    let mut e = (HALF_TARGET / peak).log2().floor() as i32;
    while peak * 2f64.powi(e) > HALF_TARGET {
        e -= 1;
    }
    while peak * 2f64.powi(e + 1) <= HALF_TARGET {
        e += 1;
    }
    (e.abs() <= MAX_HALF_EXP).then(|| 2f64.powi(e))
}

/// The first tap and the `W` tap weights of `table` at `u`, into `out`.
fn table_weights(table: &KernelTable, u: f64, out: &mut [f64]) {
    macro_rules! widths {
        ($($w:literal)*) => {
            match out.len() {
                $($w => out.copy_from_slice(&table.weights::<$w>(u).1),)*
                other => unreachable!("kernel width {other} is checked before upload"),
            }
        };
    }
    widths!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
}

/// The CPU table's tap polynomials (in `z = 2x - 1`) as Chebyshev series,
/// `[d * W + t]` for `d = 0..=degree`, followed by those of their
/// derivatives with respect to `u` (`dz/du = 2`), `d = 0..degree`.
///
/// A polynomial of degree `n - 1` is its Chebyshev interpolant at `n`
/// Chebyshev nodes, so sampling the table there gives its series exactly
/// (to rounding) without access to its monomial coefficients; Clenshaw's
/// recurrence then evaluates it stably in f32, where the monomial form of a
/// degree-20 fit would lose digits to cancellation.
pub(crate) fn chebyshev_taps(table: &KernelTable) -> Vec<f32> {
    use std::f64::consts::PI;
    let w = table.kernel().width();
    let deg = table.degree();
    let n = deg + 1;
    let mut values = vec![0.0f64; n * w]; // [j * w + t]
    let mut tap = vec![0.0f64; w];
    for j in 0..n {
        let z = (PI * (j as f64 + 0.5) / n as f64).cos();
        // x = (z + 1)/2 in (0, 1): the stencil starts at tap 0.
        let u = w as f64 / 2.0 - 1.0 + (z + 1.0) / 2.0;
        table_weights(table, u, &mut tap);
        values[j * w..(j + 1) * w].copy_from_slice(&tap);
    }
    let mut coef = vec![0.0f64; n * w]; // [d * w + t]
    for d in 0..n {
        for t in 0..w {
            let s: f64 = (0..n)
                .map(|j| values[j * w + t] * (PI * d as f64 * (j as f64 + 0.5) / n as f64).cos())
                .sum();
            coef[d * w + t] = s * 2.0 / n as f64 * if d == 0 { 0.5 } else { 1.0 };
        }
    }
    // Derivative series: b_{d-1} = b_{d+1} + 2 d a_d, b_0 halved; times dz/du = 2.
    let mut deriv = vec![0.0f64; deg * w];
    for t in 0..w {
        let mut b = vec![0.0f64; n + 1];
        for d in (1..n).rev() {
            b[d - 1] = b[d + 1] + 2.0 * d as f64 * coef[d * w + t];
        }
        b[0] *= 0.5;
        for d in 0..deg {
            deriv[d * w + t] = 2.0 * b[d];
        }
    }
    coef.iter().chain(deriv.iter()).map(|&c| c as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Chebyshev form (evaluated in f64 here) reproduces the CPU table's
    /// weights and derivatives across the stencil position.
    #[test]
    fn chebyshev_taps_match_the_table() {
        for kernel in [
            Kernel::Nearest,
            Kernel::Trilinear,
            Kernel::KeysCubic,
            Kernel::exp_semicircle(4, 2.0),
            Kernel::exp_semicircle(6, 2.0),
            Kernel::exp_semicircle(8, 2.0),
        ] {
            let table = KernelTable::new(kernel, 2.0);
            let w = kernel.width();
            let deg = table.degree();
            let c = chebyshev_taps(&table);
            let eval = |base: usize, n: usize, t: usize, z: f64| {
                let (mut b1, mut b2) = (0.0f64, 0.0f64);
                for d in (1..n).rev() {
                    let b0 = 2.0 * z * b1 - b2 + c[base + d * w + t] as f64;
                    b2 = b1;
                    b1 = b0;
                }
                z * b1 - b2 + c[base + t] as f64
            };
            let mut worst = 0.0f64;
            let mut worst_d = 0.0f64;
            let mut tap = vec![0.0; w];
            for i in 1..=200 {
                let x = i as f64 / 200.0;
                let u = 3.0 + w as f64 / 2.0 - 1.0 + x;
                table_weights(&table, u, &mut tap);
                let z = 2.0 * x - 1.0;
                for t in 0..w {
                    worst = worst.max((eval(0, deg + 1, t, z) - tap[t]).abs());
                    let du = 1e-6;
                    let mut hi = vec![0.0; w];
                    let mut lo = vec![0.0; w];
                    if i < 200 && i > 1 {
                        table_weights(&table, u + du, &mut hi);
                        table_weights(&table, u - du, &mut lo);
                        let fd = (hi[t] - lo[t]) / (2.0 * du);
                        worst_d = worst_d.max((eval((deg + 1) * w, deg, t, z) - fd).abs());
                    }
                }
            }
            println!(
                "{}: degree {deg}, Chebyshev (f32 coefficients) vs table {worst:.1e}, derivative vs finite difference {worst_d:.1e}",
                kernel.describe()
            );
            assert!(worst < 1e-6, "{kernel:?}: {worst}");
            assert!(worst_d < 1e-4 * (w as f64), "{kernel:?}: {worst_d}");
        }
    }

    /// The upload's f32 -> f16 rounding is round-to-nearest-even on known
    /// values: exact ones, ties either way, the top of the range, subnormals.
    #[test]
    fn f16_conversion_rounds_to_nearest_even() {
        let bits = |x: f32| f16::from_f32(x).to_bits();
        assert_eq!(bits(0.0), 0x0000);
        assert_eq!(bits(-0.0), 0x8000);
        assert_eq!(bits(1.0), 0x3c00);
        assert_eq!(bits(-2.0), 0xc000);
        assert_eq!(bits(65504.0), 0x7bff);
        assert_eq!(bits(32768.0), 0x7800);
        // 1 + 2^-11 is halfway between 1 and 1 + 2^-10: to even (1).
        assert_eq!(bits(1.0 + 2f32.powi(-11)), 0x3c00);
        // 1 + 3 * 2^-11 is halfway between 1 + 2^-10 and 1 + 2^-9: to even (0x3c02).
        assert_eq!(bits(1.0 + 3.0 * 2f32.powi(-11)), 0x3c02);
        // Just above a tie rounds up.
        assert_eq!(bits(1.0 + 2f32.powi(-11) + 2f32.powi(-20)), 0x3c01);
        // 65520 is the tie between 65504 and 2^16: to even, infinity; the
        // scale keeps every value at or below 2^15 so this never happens.
        assert_eq!(bits(65519.0), 0x7bff);
        assert_eq!(bits(65520.0), 0x7c00);
        // Smallest subnormal 2^-24, and half of it ties to 0.
        assert_eq!(bits(2f32.powi(-24)), 0x0001);
        assert_eq!(bits(2f32.powi(-25)), 0x0000);
        assert_eq!(bits(0.1), 0x2e66);
    }

    #[test]
    fn half_scale_brings_the_peak_into_the_top_binade() {
        for peak in [1e-15, 1e-3, 0.75, 1.0, 16384.0, 16385.0, 32768.0, 65504.0, 1.2e5, 1e23] {
            let s = half_scale(peak).expect("finite");
            assert_eq!(s.log2().fract(), 0.0, "{s} is a power of two");
            let scaled = peak * s;
            assert!(scaled > HALF_TARGET / 2.0 && scaled <= HALF_TARGET, "{peak}: {scaled}");
        }
        assert_eq!(half_scale(0.0), Some(1.0));
        assert_eq!(half_scale(f64::INFINITY), None);
        assert_eq!(half_scale(f64::NAN), None);
        // Out of the scale range: refused, not overflowed or flushed.
        assert_eq!(half_scale(1e-300), None);
        assert_eq!(half_scale(3e38), None);
    }

    #[test]
    fn oversized_spectrum_is_refused() {
        let limits = wgpu::Limits {
            max_texture_dimension_3d: 64,
            ..wgpu::Limits::default()
        };
        let shape = SpectrumShape::new([48, 48, 48], 2.0, 6, 1);
        let err = check_spectrum_fits(&limits, &shape, 6).expect_err("107 texels > 64");
        let text = err.to_string();
        println!("{text}");
        assert!(text.contains("max_texture_dimension_3d"), "{text}");
        let small = SpectrumShape::new([16, 16, 16], 2.0, 4, 1);
        check_spectrum_fits(&limits, &small, 4).expect("fits");
    }
}
