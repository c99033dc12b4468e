//! The spectral volume on the GPU: one 3D `rg32float` texture per term.

use fvr_core::kernel::{Kernel, KernelTable, MAX_WIDTH};
use fvr_core::slice::MAX_TERMS;
use fvr_core::spectrum::{SpectralVolume, SpectrumShape, TermSpectrum};

use crate::context::GpuContext;
use crate::error::GpuError;

/// Bytes per texel: one complex f32 (`rg32float`).
const TEXEL_BYTES: u64 = 8;

/// Most bytes one `write_texture` call stages (a few z slabs at a time, so
/// uploading a large spectrum never holds a second copy of it).
const UPLOAD_CHUNK: u64 = 32 << 20;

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

/// A [`SpectralVolume<f32>`] uploaded for the compute passes: term `t` is
/// the 3D texture `textures()[t]` of the stored (haloed) extents
/// `(nxs, nys, nzs)`, texel `(xs, ys, zs)` holding the complex value of
/// stored cell `(xs, ys, zs)` (plain `[z][y][x]` order, read with
/// `textureLoad`), plus the kernel's tap-weight series in a storage buffer.
#[derive(Debug)]
pub struct GpuSpectrum {
    pub(crate) info: SpectrumInfo,
    textures: Vec<wgpu::Texture>,
    pub(crate) views: Vec<wgpu::TextureView>,
    pub(crate) cheb: wgpu::Buffer,
    bytes: u64,
}

impl GpuSpectrum {
    /// Uploads `spectrum`, after checking it against the device's limits
    /// (see [`check_spectrum_fits`]); running out of memory on the way is
    /// [`GpuError::OutOfMemory`].
    pub fn upload(ctx: &GpuContext, spectrum: &SpectralVolume<f32>) -> Result<Self, GpuError> {
        let shape = *spectrum.shape();
        let kernel = spectrum.kernel();
        check_spectrum_fits(&ctx.limits(), &shape, kernel.width())?;
        let [nxs, nys, nzs] = shape.stored;
        let size = wgpu::Extent3d {
            width: nxs as u32,
            height: nys as u32,
            depth_or_array_layers: nzs as u32,
        };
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
        let slab = (nxs * nys) as u64 * TEXEL_BYTES;
        let per_chunk = (UPLOAD_CHUNK / slab).clamp(1, nzs as u64) as usize;
        let mut textures = Vec::with_capacity(shape.terms);
        let mut views = Vec::with_capacity(shape.terms);
        let mut staging: Vec<[f32; 2]> = Vec::with_capacity(per_chunk * nxs * nys);
        for t in 0..shape.terms {
            let label = format!("fvr spectrum term {t}");
            let texture = ctx.scoped(&format!("creating the {nxs}x{nys}x{nzs} texture of term {t}"), || {
                ctx.device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(&label),
                    size,
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D3,
                    format: wgpu::TextureFormat::Rg32Float,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                    view_formats: &[],
                })
            })?;
            for z0 in (0..nzs).step_by(per_chunk) {
                let z1 = (z0 + per_chunk).min(nzs);
                staging.clear();
                for zs in z0..z1 {
                    for ys in 0..nys {
                        let row = index.z[zs] + index.y[ys] + t;
                        staging.extend(index.x[..nxs].iter().map(|&xo| {
                            let v = data[row + xo];
                            [v.re, v.im]
                        }));
                    }
                }
                ctx.scoped(&format!("uploading term {t}"), || {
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
                        bytemuck::cast_slice(&staging),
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
                label: Some(&format!("fvr spectrum term {t} view")),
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
            },
            bytes: shape.terms as u64 * (nxs * nys * nzs) as u64 * TEXEL_BYTES,
            textures,
            views,
            cheb: cheb_buffer,
        })
    }

    /// The term textures.
    pub fn textures(&self) -> &[wgpu::Texture] {
        &self.textures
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
            let table = KernelTable::new(kernel);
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
