//! Independent references for the accuracy tests and `fvr bench`: the exact
//! spectrum of the samples by direct summation in f64, and the exact
//! band-limited projection image built from it by a direct inverse DFT.
//!
//! These are slow (O(N^3) per frequency) and meant for small volumes.

use num_complex::Complex;

use crate::geometry::{box_chord, ImageGeometry, View};
use crate::image::Image;
use crate::renderer::FrameGrid;
use crate::volume::Volume;

/// `V sum_n (f[n] - background) exp(-2 pi i w.x_n)` by direct summation in
/// f64 (separable per axis), `w` in cycles per world unit.
pub fn dtft(volume: &Volume, background: f64, w: [f64; 3]) -> Complex<f64> {
    let [nx, ny, nz] = volume.dims();
    let tau = 2.0 * std::f64::consts::PI;
    let axis = |n: usize, a: usize| -> Vec<Complex<f64>> {
        (0..n)
            .map(|i| {
                let x = volume.world_position(
                    if a == 0 { i as f64 } else { 0.0 },
                    if a == 1 { i as f64 } else { 0.0 },
                    if a == 2 { i as f64 } else { 0.0 },
                )[a];
                Complex::from_polar(1.0, -tau * w[a] * x)
            })
            .collect()
    };
    let (ex, ey, ez) = (axis(nx, 0), axis(ny, 1), axis(nz, 2));
    let data = volume.as_slice();
    let mut total = Complex::new(0.0, 0.0);
    for k in 0..nz {
        let mut plane = Complex::new(0.0, 0.0);
        for j in 0..ny {
            let row = &data[(k * ny + j) * nx..(k * ny + j + 1) * nx];
            let mut line = Complex::new(0.0, 0.0);
            for (v, e) in row.iter().zip(&ex) {
                line += e * (*v as f64 - background);
            }
            plane += line * ey[j];
        }
        total += plane * ez[k];
    }
    total * volume.voxel_volume()
}

/// Whether `w` is inside the Nyquist box of `volume`.
pub fn in_nyquist_box(volume: &Volume, w: [f64; 3]) -> bool {
    let s = volume.spacing();
    (0..3).all(|a| (w[a] * s[a]).abs() <= 0.5 + 1e-12)
}

/// The exact band-limited projection on the renderer's frame grid: the
/// exact spectrum on the whole slice plane (zero outside the Nyquist box),
/// inverse-transformed by a direct sum with the trapezoid rule at the image
/// Nyquist, plus the background times the chord length.
pub fn band_limited_projection(volume: &Volume, view: &View, image: &ImageGeometry) -> Image {
    let grid = FrameGrid::new(*image, volume.bounding_radius());
    let (mu, mv) = (grid.mu as i64, grid.mv as i64);
    let p = image.pixel_size;
    let (du, dv) = (1.0 / (mu as f64 * p), 1.0 / (mv as f64 * p));
    let bg = volume.border_mean();
    let (right, up) = (view.right(), view.up());
    let tau = 2.0 * std::f64::consts::PI;
    // Full plane k in [-mu/2, mu/2], l in [-mv/2, mv/2], trapezoid weights.
    let ks: Vec<i64> = (-mu / 2..=mu / 2).collect();
    let ls: Vec<i64> = (-mv / 2..=mv / 2).collect();
    let wt = |i: i64, half: i64| if i.abs() == half { 0.5 } else { 1.0 };
    let mut spec = vec![Complex::new(0.0, 0.0); ks.len() * ls.len()];
    for (li, &l) in ls.iter().enumerate() {
        for (ki, &k) in ks.iter().enumerate() {
            let w = right * (k as f64 * du) + up * (l as f64 * dv);
            let w = w.to_array();
            if in_nyquist_box(volume, w) {
                spec[li * ks.len() + ki] = dtft(volume, bg, w) * (wt(k, mu / 2) * wt(l, mv / 2));
            }
        }
    }
    let (wd, ht) = (image.width, image.height);
    let mut out = Image::new(wd, ht);
    // Separable inverse: first over k for each l and column c, then over l.
    let mut partial = vec![Complex::new(0.0, 0.0); ls.len() * wd];
    for c in 0..wd {
        let (sc, _) = image.pixel_offset(c as f64, 0.0);
        let e: Vec<Complex<f64>> = ks
            .iter()
            .map(|&k| Complex::from_polar(1.0, tau * k as f64 * du * sc))
            .collect();
        for li in 0..ls.len() {
            let row = &spec[li * ks.len()..(li + 1) * ks.len()];
            partial[li * wd + c] = row.iter().zip(&e).map(|(a, b)| a * b).sum();
        }
    }
    let h = volume.half_extent();
    for r in 0..ht {
        let (_, tr) = image.pixel_offset(0.0, r as f64);
        let e: Vec<Complex<f64>> = ls
            .iter()
            .map(|&l| Complex::from_polar(1.0, tau * l as f64 * dv * tr))
            .collect();
        for c in 0..wd {
            let v: Complex<f64> = (0..ls.len()).map(|li| partial[li * wd + c] * e[li]).sum();
            let chord = box_chord(image.pixel_center(view, c, r), view.direction(), h);
            out.data_mut()[r * wd + c] = (v.re * du * dv + bg * chord) as f32;
        }
    }
    out
}
