//! The smoothed gradient `grad (G_s * f)` of a volume, computed spectrally.
//!
//! Shading needs a gradient that is smooth enough to give stable normals
//! and consistent with the linear term the slicer takes from the spectrum
//! itself (`2 pi i w G(w) F(w)`), so it is computed the same way: the
//! background-subtracted volume is zero-padded (by the Gaussian's support
//! plus a voxel, so the circular convolution never wraps), real-FFT'd,
//! multiplied by `2 pi i w_a exp(-2 pi^2 s^2 |w|^2)` per axis and
//! transformed back. Nyquist bins of even axes are zeroed in the
//! derivative (they have no odd part). Values are at the voxel centres, in
//! the volume's value unit per world unit.

use num_complex::Complex;
use rayon::prelude::*;
use realfft::RealFftPlanner;
use rustfft::{Fft, FftPlanner};
use thiserror::Error;

use crate::spectrum::next_fast_even;
use crate::volume::{Volume, VolumeError};

/// Errors from computing a smoothed gradient.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GradientError {
    /// The smoothing width is not finite or is negative.
    #[error("gradient smoothing {0} must be finite and >= 0 (world units)")]
    BadSmoothing(f64),
    /// The volume holds NaN or infinity.
    #[error(transparent)]
    NonFinite(#[from] VolumeError),
}

/// The three components of a smoothed gradient, as volumes on the input grid.
#[derive(Debug, Clone)]
pub struct Gradient {
    /// `d/dx`, `d/dy`, `d/dz` of `G_s * f`.
    pub components: [Volume; 3],
    /// The smoothing std `s` in world units.
    pub smoothing: f64,
}

impl Gradient {
    /// The gradient vector at voxel `(i, j, k)` (x fastest).
    #[inline]
    pub fn at_index(&self, index: usize) -> [f64; 3] {
        std::array::from_fn(|a| self.components[a].as_slice()[index] as f64)
    }
}

/// `grad (G_s * f)` for a Gaussian of std `s` world units (`s = 0`: the
/// band-limited gradient of the samples). `progress` gets the fraction
/// done, 0..=1.
pub fn smoothed_gradient(volume: &Volume, s: f64, mut progress: impl FnMut(f64)) -> Result<Gradient, GradientError> {
    if !(s.is_finite() && s >= 0.0) {
        return Err(GradientError::BadSmoothing(s));
    }
    volume.check_finite()?;
    let dims = volume.dims();
    let spacing = volume.spacing();
    // Zero padding: the Gaussian's support (5 s) plus a voxel on each axis.
    let pad: [usize; 3] = std::array::from_fn(|a| dims[a] + (5.0 * s / spacing[a]).ceil() as usize + 2);
    let grid = pad.map(next_fast_even);
    let [nx, ny, nz] = dims;
    let [px, py, pz] = grid;
    let pxh = px / 2 + 1;
    let background = volume.background();
    let src = volume.as_slice();
    let zero = Complex::new(0.0f32, 0.0);
    progress(0.0);

    // Forward: x rows (real to complex), then y columns per z plane, then a
    // transpose to [y][z][x] and z columns per y slab.
    let r2c = RealFftPlanner::<f32>::new().plan_fft_forward(px);
    let mut a: Vec<Complex<f32>> = bytemuck::zeroed_vec(pz * py * pxh);
    a.par_chunks_mut(pxh).enumerate().for_each_init(
        || (r2c.make_input_vec(), r2c.make_scratch_vec()),
        |(row, scratch), (r, out)| {
            let (k, j) = (r / py, r % py);
            row.iter_mut().for_each(|v| *v = 0.0);
            if k < nz && j < ny {
                let line = &src[(k * ny + j) * nx..(k * ny + j + 1) * nx];
                for (o, &v) in row.iter_mut().zip(line) {
                    *o = (v as f64 - background) as f32;
                }
            }
            r2c.process_with_scratch(row, out, scratch)
                .expect("sizes from the plan");
        },
    );
    progress(0.1);
    let mut planner = FftPlanner::<f32>::new();
    let (fy, iy) = (planner.plan_fft_forward(py), planner.plan_fft_inverse(py));
    let (fz, iz) = (planner.plan_fft_forward(pz), planner.plan_fft_inverse(pz));
    columns(&mut a, py, pxh, &*fy);
    progress(0.2);
    let mut spec: Vec<Complex<f32>> = bytemuck::zeroed_vec(py * pz * pxh);
    transpose_planes(&a, &mut spec, pz, py, pxh);
    drop(a);
    columns(&mut spec, pz, pxh, &*fz);
    progress(0.3);

    // Per axis: multiply, inverse z, transpose back, inverse y, inverse x.
    let c2r = RealFftPlanner::<f32>::new().plan_fft_inverse(px);
    let tau = std::f64::consts::TAU;
    let freq = |q: usize, n: usize, sp: f64| -> (f64, bool) {
        let signed = if q <= n / 2 { q as f64 } else { q as f64 - n as f64 };
        (signed / (n as f64 * sp), n % 2 == 0 && q == n / 2)
    };
    let gauss = |w2: f64| (-2.0 * std::f64::consts::PI.powi(2) * s * s * w2).exp();
    let norm = 1.0 / (px * py * pz) as f64;
    let mut work: Vec<Complex<f32>> = bytemuck::zeroed_vec(spec.len());
    let mut back: Vec<Complex<f32>> = bytemuck::zeroed_vec(pz * py * pxh);
    let components: [Volume; 3] = std::array::from_fn(|axis| {
        // work[y][z][x] = spec * 2 pi i w_axis G(w) / N
        work.par_chunks_mut(pz * pxh).enumerate().for_each(|(y, slab)| {
            let (wy, ny_q) = freq(y, py, spacing[1]);
            for z in 0..pz {
                let (wz, nz_q) = freq(z, pz, spacing[2]);
                for x in 0..pxh {
                    let (wx, nx_q) = freq(x, px, spacing[0]);
                    let (w, nyq) = match axis {
                        0 => (wx, nx_q),
                        1 => (wy, ny_q),
                        _ => (wz, nz_q),
                    };
                    let i = z * pxh + x;
                    slab[i] = if nyq {
                        zero
                    } else {
                        let f = tau * w * gauss(wx * wx + wy * wy + wz * wz) * norm;
                        let v = spec[y * pz * pxh + i];
                        Complex::new((-(v.im as f64) * f) as f32, (v.re as f64 * f) as f32)
                    };
                }
            }
        });
        columns(&mut work, pz, pxh, &*iz);
        transpose_planes(&work, &mut back, py, pz, pxh);
        columns(&mut back, py, pxh, &*iy);
        let mut out: Vec<f32> = bytemuck::zeroed_vec(nx * ny * nz);
        out.par_chunks_mut(nx).enumerate().for_each_init(
            || (c2r.make_input_vec(), c2r.make_output_vec(), c2r.make_scratch_vec()),
            |(row, real, scratch), (r, line)| {
                let (k, j) = (r / ny, r % ny);
                row.copy_from_slice(&back[(k * py + j) * pxh..(k * py + j + 1) * pxh]);
                row[0].im = 0.0;
                row[pxh - 1].im = 0.0;
                c2r.process_with_scratch(row, real, scratch)
                    .expect("sizes from the plan");
                line.copy_from_slice(&real[..nx]);
            },
        );
        progress(0.3 + 0.7 * (axis + 1) as f64 / 3.0);
        Volume::from_vec(dims, spacing, out).expect("dimensions of a valid volume")
    });
    Ok(Gradient {
        components,
        smoothing: s,
    })
}

/// In-place FFT along the first axis of every `[rows][cols]` block of
/// `data` (blocks in parallel): columns are gathered, transformed together
/// and scattered back.
fn columns(data: &mut [Complex<f32>], rows: usize, cols: usize, fft: &dyn Fft<f32>) {
    let zero = Complex::new(0.0f32, 0.0);
    data.par_chunks_mut(rows * cols).for_each_init(
        || (vec![zero; rows * cols], vec![zero; fft.get_inplace_scratch_len()]),
        |(buf, scratch), block| {
            for r in 0..rows {
                for c in 0..cols {
                    buf[c * rows + r] = block[r * cols + c];
                }
            }
            fft.process_with_scratch(buf, scratch);
            for r in 0..rows {
                for c in 0..cols {
                    block[r * cols + c] = buf[c * rows + r];
                }
            }
        },
    );
}

/// `dst[b][a][x] = src[a][b][x]` for `src` of shape `[na][nb][nx]`.
fn transpose_planes(src: &[Complex<f32>], dst: &mut [Complex<f32>], na: usize, nb: usize, nx: usize) {
    dst.par_chunks_mut(na * nx).enumerate().for_each(|(b, slab)| {
        for a in 0..na {
            slab[a * nx..(a + 1) * nx].copy_from_slice(&src[(a * nb + b) * nx..(a * nb + b + 1) * nx]);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Gaussian blob: its smoothed gradient is analytic (covariance
    /// `sigma^2 + s^2`, mass kept).
    #[test]
    fn matches_the_analytic_gradient_of_a_smoothed_gaussian() {
        let dims = [40, 36, 30];
        let spacing = [1.0, 1.2, 0.9];
        let c = [1.3, -2.1, 0.7];
        let sig = 2.5;
        let vol = Volume::from_fn(dims, spacing, |x, y, z| {
            let r2 = (x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2);
            (-0.5 * r2 / (sig * sig)).exp()
        })
        .unwrap();
        for s in [0.0, 1.5] {
            let g = smoothed_gradient(&vol, s, |_| {}).unwrap();
            let v2 = sig * sig + s * s;
            let amp = (sig * sig / v2).powf(1.5);
            let (mut err, mut norm) = (0.0f64, 0.0f64);
            let mut n = 0;
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        let p = vol.world_position(i as f64, j as f64, k as f64);
                        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                        let val = amp * (-0.5 * r2 / v2).exp();
                        let got = g.at_index(n);
                        for a in 0..3 {
                            let want = -d[a] / v2 * val;
                            err += (got[a] - want).powi(2);
                            norm += want * want;
                        }
                        n += 1;
                    }
                }
            }
            let rel = (err / norm).sqrt();
            println!("smoothed gradient, s = {s}: rel RMSE {rel:.2e} (bound 1e-5)");
            // The blob's own truncation at the box (~exp(-0.5 (12.8/2.5)^2) of
            // the peak) and f32 storage limit this (measured ~1e-6).
            assert!(rel < 1e-5, "{rel:e}");
        }
    }

    #[test]
    fn constant_volume_has_zero_gradient_and_bad_smoothing_is_an_error() {
        let vol = Volume::from_vec([5, 4, 3], [1.0; 3], vec![2.5; 60]).unwrap();
        let g = smoothed_gradient(&vol, 1.0, |_| {}).unwrap();
        for c in &g.components {
            assert!(c.as_slice().iter().all(|v| v.abs() < 1e-6));
        }
        assert_eq!(
            smoothed_gradient(&vol, -1.0, |_| {}).unwrap_err(),
            GradientError::BadSmoothing(-1.0)
        );
    }
}
