//! Independent references for the accuracy tests and `fvr bench`: the exact
//! spectrum of the samples by direct summation in f64, and what FVR renders
//! (the windowed projection, [`windowed_projection`]) built from it by a
//! fine quadrature and a direct inverse sum, sharing no code with the
//! renderer.
//!
//! These are slow (O(N^3) per frequency) and meant for small volumes.
//! [`project_emission`] is the spatial-domain reference for arbitrary
//! (e.g. analytically shaded) emission functions.

use glam::DVec3;
use num_complex::Complex;
use rayon::prelude::*;

use crate::geometry::{box_interval, ImageGeometry, View};
use crate::image::Image;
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

/// The band-edge taper of [`crate::window`] computed from its definition
/// rather than from `erfc`: the indicator of `|x| <= X_C` convolved with a
/// Gaussian of std `SIGMA`, by composite Gauss-Legendre quadrature of the
/// Gaussian over the indicator (panels of an eighth of a std, 4-point
/// Gauss-Legendre each: accurate to about 1e-15), and 0 beyond
/// the band edge `|x| > 1`.
pub fn taper_by_quadrature(x: f64) -> f64 {
    use crate::window::{SIGMA, X_C};
    if x.abs() > 1.0 {
        return 0.0;
    }
    // Only the part of the indicator within 12 std of x contributes.
    let (lo, hi) = ((x - 12.0 * SIGMA).max(-X_C), (x + 12.0 * SIGMA).min(X_C));
    if hi <= lo {
        return 0.0;
    }
    let norm = 1.0 / (SIGMA * (2.0 * std::f64::consts::PI).sqrt());
    // Panels of an eighth of a std: 4-point Gauss-Legendre is then exact
    // to rounding on the Gaussian (a third of a std leaves 1e-12).
    let pieces = ((hi - lo) / (SIGMA / 8.0)).ceil().max(1.0) as usize;
    let h = (hi - lo) / pieces as f64;
    let mut sum = 0.0;
    for p in 0..pieces {
        let mid = lo + (p as f64 + 0.5) * h;
        for (n, w) in GL4_NODES.iter().zip(&GL4_WEIGHTS) {
            let y = mid + 0.5 * h * n;
            sum += w * 0.5 * h * norm * (-0.5 * ((x - y) / SIGMA).powi(2)).exp();
        }
    }
    sum
}

/// What FVR renders, computed independently of the renderer: the
/// projection along `view` of the depth-cued samples interpolated with
/// the band-edge window's kernel, filtered by the window's image factor
/// (see [`crate::window`]), at the pixel centres of `image`, plus the
/// background (the border median) times the depth-cued chord through the
/// volume's cell box.
///
/// The slice spectrum `F_g(w) = V sum_n g(x_n) (f[n] - b) exp(-2 pi i w.x_n)`
/// (direct summation in f64, `g` the depth cue `1 - C (view.x + R) / (2R)`,
/// [`crate::renderer::Emission`]) times the window
/// `prod_a T(2 s_a w_a) T(2 P u) T(2 P v)` (taper by
/// [`taper_by_quadrature`]) is integrated over the plane by the midpoint
/// rule on a square lattice of step `1 / L`, where the period `L` leaves
/// `6` envelope stds of the window's kernel (`sqrt(s_max^2 + P^2) / (pi
/// SIGMA)` world units, far beyond any frame margin) between the image and
/// the nearest copy, and each pixel is a direct sum over the lattice. The
/// integrand is smooth and vanishes (to 1.1e-9 of the spectrum) at the
/// edge of its support, so the rule converges faster than any power of
/// the step; only the copies' tails (below 1e-12 at that period) and the
/// 1.1e-9 jump remain. Nothing here is the renderer's: no frame grid, no
/// kernel, no FFT, a different lattice and rule.
///
/// Slow (voxels x lattice points): meant for volumes of a few 10^4 voxels.
pub fn windowed_projection(volume: &Volume, view: &View, image: &ImageGeometry, depth_cue: f64) -> Image {
    use crate::window::SIGMA;
    let s = volume.spacing();
    let p = image.pixel_size;
    let s_max = s.iter().fold(0.0f64, |m, &v| m.max(v));
    let std = (s_max * s_max + p * p).sqrt() / (std::f64::consts::PI * SIGMA);
    let radius = volume.bounding_radius();
    let half_img = 0.5 * p * image.width.max(image.height) as f64;
    let period = radius + half_img + 6.0 * std;
    let step = 1.0 / period;
    let (right, up, dir) = (view.right(), view.up(), view.direction());
    // The support: |u|, |v| <= 1/(2P), and the Nyquist box's extent along each image axis.
    let extent = |e: DVec3| (e.x.abs() / s[0] + e.y.abs() / s[1] + e.z.abs() / s[2]) * 0.5;
    let umax = extent(right).min(0.5 / p);
    let vmax = extent(up).min(0.5 / p);
    let nu = (umax / step).ceil() as i64;
    let nv = (vmax / step).ceil() as i64;
    let us: Vec<f64> = (-nu..nu).map(|i| (i as f64 + 0.5) * step).collect();
    let vs: Vec<f64> = (-nv..nv).map(|j| (j as f64 + 0.5) * step).collect();
    let bg = volume.background();
    let depth = 2.0 * radius;
    // Depth-cued samples g(x_n) (f[n] - b) in f64, and each axis's world coordinates.
    let [nx, ny, nz] = volume.dims();
    let coords = |n: usize, a: usize| -> Vec<f64> {
        (0..n)
            .map(|i| {
                let mut q = [0.0; 3];
                q[a] = i as f64;
                volume.world_position(q[0], q[1], q[2])[a]
            })
            .collect()
    };
    let (xs, ys, zs) = (coords(nx, 0), coords(ny, 1), coords(nz, 2));
    let data = volume.as_slice();
    let mut cued = vec![0.0f64; nx * ny * nz];
    for (p, c) in cued.iter_mut().enumerate() {
        let x = DVec3::new(xs[p % nx], ys[(p / nx) % ny], zs[p / (nx * ny)]);
        let g = 1.0 - depth_cue * (dir.dot(x) + radius) / depth;
        *c = (data[p] as f64 - bg) * g;
    }
    let voxel = volume.voxel_volume();
    let exact = |w: DVec3| -> Complex<f64> {
        let tau = 2.0 * std::f64::consts::PI;
        let phases = |c: &[f64], wa: f64| -> Vec<Complex<f64>> {
            c.iter().map(|&x| Complex::from_polar(1.0, -tau * wa * x)).collect()
        };
        let (ex, ey, ez) = (phases(&xs, w.x), phases(&ys, w.y), phases(&zs, w.z));
        let mut total = Complex::new(0.0, 0.0);
        for (k, ezk) in ez.iter().enumerate() {
            let mut plane = Complex::new(0.0, 0.0);
            for (j, eyj) in ey.iter().enumerate() {
                let row = &cued[(k * ny + j) * nx..(k * ny + j + 1) * nx];
                let mut line = Complex::new(0.0, 0.0);
                for (v, e) in row.iter().zip(&ex) {
                    line += e * *v;
                }
                plane += line * eyj;
            }
            total += plane * ezk;
        }
        total * voxel
    };
    let spec: Vec<Complex<f64>> = vs
        .par_iter()
        .flat_map_iter(|&v| {
            us.iter()
                .map(|&u| {
                    let w = right * u + up * v;
                    let win = taper_by_quadrature(2.0 * s[0] * w.x)
                        * taper_by_quadrature(2.0 * s[1] * w.y)
                        * taper_by_quadrature(2.0 * s[2] * w.z)
                        * taper_by_quadrature(2.0 * p * u)
                        * taper_by_quadrature(2.0 * p * v);
                    if win == 0.0 {
                        Complex::new(0.0, 0.0)
                    } else {
                        exact(w) * win
                    }
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let (wd, ht) = (image.width, image.height);
    let tau = 2.0 * std::f64::consts::PI;
    // Separable inverse: over u for each v and column, then over v.
    let mut partial = vec![Complex::new(0.0, 0.0); vs.len() * wd];
    for c in 0..wd {
        let (sc, _) = image.pixel_offset(c as f64, 0.0);
        let e: Vec<Complex<f64>> = us.iter().map(|&u| Complex::from_polar(1.0, tau * u * sc)).collect();
        for vi in 0..vs.len() {
            let row = &spec[vi * us.len()..(vi + 1) * us.len()];
            partial[vi * wd + c] = row.iter().zip(&e).map(|(a, b)| a * b).sum();
        }
    }
    let h = volume.half_extent();
    let mut out = Image::new(wd, ht);
    for r in 0..ht {
        let (_, tr) = image.pixel_offset(0.0, r as f64);
        let e: Vec<Complex<f64>> = vs.iter().map(|&v| Complex::from_polar(1.0, tau * v * tr)).collect();
        for c in 0..wd {
            let val: Complex<f64> = (0..vs.len()).map(|vi| partial[vi * wd + c] * e[vi]).sum();
            let o = image.pixel_center(view, c, r);
            let (t0, t1) = box_interval(o, dir, h);
            // The background's depth-cued chord: integral of g along the ray.
            let chord = if t1 > t0 {
                let g_at = |t: f64| 1.0 - depth_cue * (dir.dot(o) + t + radius) / depth;
                (t1 - t0) * 0.5 * (g_at(t0) + g_at(t1))
            } else {
                0.0
            };
            out.data_mut()[r * wd + c] = (val.re * step * step + bg * chord) as f32;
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
