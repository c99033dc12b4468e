//! Independent references for the accuracy tests and `fvr bench`: the exact
//! spectrum of the samples by direct summation in f64, and the exact
//! band-limited projection image built from it by a direct inverse DFT.
//!
//! These are slow (O(N^3) per frequency) and meant for small volumes.
//! [`project_emission`] is the spatial-domain reference for arbitrary
//! (e.g. analytically shaded) emission functions.

use glam::DVec3;
use num_complex::Complex;
use rayon::prelude::*;

use crate::geometry::{box_chord, box_interval, ImageGeometry, View};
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

/// Gauss-Legendre nodes on `[-1, 1]` (4 points, degree 7 exact).
const GL4_NODES: [f64; 4] = [
    -0.861_136_311_594_052_6,
    -0.339_981_043_584_856_3,
    0.339_981_043_584_856_3,
    0.861_136_311_594_052_6,
];
/// The matching weights (sum 2).
const GL4_WEIGHTS: [f64; 4] = [
    0.347_854_845_137_453_8,
    0.652_145_154_862_546_1,
    0.652_145_154_862_546_1,
    0.347_854_845_137_453_8,
];

/// The line integral of `emission` along every pixel ray, in f64: pixel
/// `(c, r)` at index `r * width + c` (row 0 on top, as in [`Image`]).
///
/// Each ray starts at [`ImageGeometry::pixel_center`] and runs along
/// `view.direction()`; it is clipped to the box `[-h, h]` (`half_extent`)
/// and its chord of length `L` is split into `ceil(L * samples_per_unit)`
/// equal panels, each integrated by 4-point Gauss-Legendre (exact for
/// polynomials of degree 7 per panel), accumulated in f64; rows run in
/// parallel. A ray that misses the box gets 0.
///
/// # Panics
/// If `samples_per_unit` is not positive and finite.
pub fn project_emission_f64(
    view: &View,
    image: &ImageGeometry,
    half_extent: [f64; 3],
    emission: impl Fn(DVec3) -> f64 + Sync,
    samples_per_unit: f64,
) -> Vec<f64> {
    assert!(
        samples_per_unit.is_finite() && samples_per_unit > 0.0,
        "samples_per_unit {samples_per_unit} must be positive and finite"
    );
    let d = view.direction();
    let mut out = vec![0.0f64; image.len()];
    out.par_chunks_mut(image.width).enumerate().for_each(|(r, row)| {
        for (c, px) in row.iter_mut().enumerate() {
            let o = image.pixel_center(view, c, r);
            let (t0, t1) = box_interval(o, d, half_extent);
            if t1 <= t0 {
                continue;
            }
            let panels = ((t1 - t0) * samples_per_unit).ceil().max(1.0) as usize;
            let h = (t1 - t0) / panels as f64;
            let mut sum = 0.0;
            for k in 0..panels {
                let mid = t0 + (k as f64 + 0.5) * h;
                let mut panel = 0.0;
                for (x, w) in GL4_NODES.iter().zip(&GL4_WEIGHTS) {
                    panel += w * emission(o + (mid + 0.5 * h * x) * d);
                }
                sum += panel;
            }
            *px = sum * 0.5 * h;
        }
    });
    out
}

/// [`project_emission_f64`] rounded to an [`Image`] (`f32`): the
/// spatial-domain reference for renders of an arbitrary emission, e.g. an
/// analytically shaded phantom.
///
/// # Panics
/// If `samples_per_unit` is not positive and finite.
pub fn project_emission(
    view: &View,
    image: &ImageGeometry,
    half_extent: [f64; 3],
    emission: impl Fn(DVec3) -> f64 + Sync,
    samples_per_unit: f64,
) -> Image {
    let values = project_emission_f64(view, image, half_extent, emission, samples_per_unit);
    Image::from_vec(
        image.width,
        image.height,
        values.into_iter().map(|v| v as f32).collect(),
    )
}
