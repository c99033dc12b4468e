//! The CPU side of the frame, in f64 with rustfft, that the GPU tests
//! compare against: the inverse 2D FFT of a slice and the crop and scale.
#![allow(dead_code)]

use fvr_core::renderer::FrameGrid;
use fvr_core::spectrum::SpectralVolume;
use num_complex::Complex;
use rustfft::FftPlanner;

/// The frame's inverse 2D FFT of a slice `[k][l]` (`k in [0, mu/2]`) as the
/// CPU renderer does it: complex inverse along v per column, the k = 0 and
/// k = mu/2 columns' real parts, complex-to-real along u. The real grid
/// `[b][a]`, unnormalised.
pub fn inverse_2d(slice: &[Complex<f64>], mu: usize, mv: usize) -> Vec<f64> {
    let ku = mu / 2 + 1;
    let mut planner = FftPlanner::<f64>::new();
    let ifft_v = planner.plan_fft_inverse(mv);
    let ifft_u = planner.plan_fft_inverse(mu);
    let mut cols = slice.to_vec();
    for col in cols.chunks_exact_mut(mv) {
        ifft_v.process(col);
    }
    let mut real = vec![0.0f64; mv * mu];
    let mut row = vec![Complex::new(0.0, 0.0); mu];
    for b in 0..mv {
        for k in 0..ku {
            let mut v = cols[k * mv + b];
            if k == 0 || k == ku - 1 {
                v.im = 0.0;
            }
            row[k] = v;
            if k > 0 && k < mu - k {
                row[mu - k] = v.conj();
            }
        }
        ifft_u.process(&mut row);
        for a in 0..mu {
            real[b * mu + a] = row[a].re;
        }
    }
    real
}

/// The CPU renderer's inverse FFT, crop and scale of an f32 slice (background 0).
pub fn image_from_slice(slice: &[Complex<f32>], grid: &FrameGrid, spec: &SpectralVolume<f32>) -> Vec<f32> {
    let wide: Vec<Complex<f64>> = slice.iter().map(|c| Complex::new(c.re as f64, c.im as f64)).collect();
    crop(&inverse_2d(&wide, grid.mu, grid.mv), grid, spec)
}

/// The CPU renderer's crop and scale of the real grid `[b][a]` (background 0).
pub fn crop(real: &[f64], grid: &FrameGrid, spec: &SpectralVolume<f32>) -> Vec<f32> {
    // Written out here rather than taken from `SliceConstants::finish`,
    // which both renderers use: the reference must not share it.
    let (mu, mv) = (grid.mu, grid.mv);
    let p = grid.image.pixel_size;
    let (du, dv) = (1.0 / (mu as f64 * p), 1.0 / (mv as f64 * p));
    let scale_ref = spec.terms().iter().fold(0.0f64, |m, t| m.max(t.scale));
    let g = du * dv * spec.voxel_volume() * scale_ref;
    let (wd, ht) = (grid.image.width, grid.image.height);
    let half_w = (wd / 2) as i64;
    let top = ht.div_ceil(2) as i64 - 1;
    let mut out = vec![0.0f32; wd * ht];
    for r in 0..ht {
        let b = (top - r as i64).rem_euclid(mv as i64) as usize;
        for c in 0..wd {
            let a = (c as i64 - half_w).rem_euclid(mu as i64) as usize;
            out[r * wd + c] = (real[b * mu + a] * g) as f32;
        }
    }
    out
}
