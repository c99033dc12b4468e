//! A volume whose full spectrum exceeds the memory budget still renders at
//! the resolution the image needs: a synthetic 512^3 volume, evaluated one
//! plane at a time (it is never held whole), is transformed into the band a
//! 256^2 image shows under a 1 GiB budget, and the frame is checked against
//! the closed-form projection.
//!
//! This file holds one test so the process's peak memory (VmHWM) is its alone.

use std::sync::Arc;

use fvr_core::phantom::{Blob, Phantom};
use fvr_core::plan::{Crop, PlanError, PlanRequest, RenderPlan};
use fvr_core::reference::taper_by_quadrature;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::volume::PlaneSource;
use fvr_core::{DVec3, ImageGeometry, View};
use glam::DMat3;

const N: usize = 512;

/// Axis-aligned Gaussian blobs sampled at the voxel centres, evaluated per
/// plane from separable per-axis tables (`N` values per blob and axis).
struct BlobVolume {
    phantom: Phantom,
    /// `[blob][axis][index]`.
    tables: Vec<[Vec<f32>; 3]>,
}

impl BlobVolume {
    fn new() -> Self {
        // Fixed blobs well inside the box, 6..30 voxels wide (1.7..8.7
        // pixels of the 256^2 image, so the image's band holds their spectra).
        let spec: [([f64; 3], [f64; 3], f64); 7] = [
            ([0.0, 0.0, 0.0], [30.0, 22.0, 26.0], 1.0),
            ([-90.0, 40.0, 20.0], [12.0, 18.0, 9.0], 0.8),
            ([100.0, -60.0, -30.0], [20.0, 8.0, 14.0], 1.5),
            ([30.0, 120.0, -80.0], [6.0, 6.0, 6.0], 2.0),
            ([-40.0, -110.0, 90.0], [16.0, 25.0, 10.0], -0.6),
            ([140.0, 90.0, 110.0], [9.0, 14.0, 20.0], 1.2),
            ([-130.0, -20.0, -120.0], [24.0, 10.0, 7.0], 0.9),
        ];
        let blobs: Vec<Blob> = spec
            .iter()
            .map(|&(c, s, a)| Blob::new(DVec3::from_array(c), DVec3::from_array(s), DMat3::IDENTITY, a))
            .collect();
        let centre = (N as f64 - 1.0) / 2.0;
        let tables = blobs
            .iter()
            .map(|b| {
                std::array::from_fn(|a| {
                    (0..N)
                        .map(|i| {
                            let x = i as f64 - centre - b.center[a];
                            let g = (-0.5 * (x / b.sigmas[a]).powi(2)).exp();
                            (if a == 2 { b.amplitude * g } else { g }) as f32
                        })
                        .collect()
                })
            })
            .collect();
        Self {
            phantom: Phantom {
                ellipsoids: Vec::new(),
                blobs,
            },
            tables,
        }
    }
}

impl PlaneSource for BlobVolume {
    fn dims(&self) -> [usize; 3] {
        [N; 3]
    }
    fn spacing(&self) -> [f64; 3] {
        [1.0; 3]
    }
    fn plane(&self, k: usize, out: &mut [f32]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        for [gx, gy, gz] in &self.tables {
            let wk = gz[k];
            if wk.abs() < 1e-30 {
                continue;
            }
            for (row, &gj) in out.chunks_exact_mut(N).zip(gy) {
                let w = wk * gj;
                for (o, &g) in row.iter_mut().zip(gx) {
                    *o += w * g;
                }
            }
        }
    }
}

/// Peak resident memory of this process (Linux), in bytes.
fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn a_512_cubed_volume_renders_in_the_image_band_under_a_1_gib_budget() {
    let source = BlobVolume::new();
    let radius = source.phantom_radius();
    let geom = ImageGeometry::covering(256, 256, radius).unwrap();
    let limit = 1u64 << 30;
    let request = PlanRequest {
        memory_limit: limit,
        oversampling: Some(2.0),
        ..Default::default()
    };
    // The whole spectrum does not fit the budget...
    let whole = RenderPlan::choose([N; 3], 1, &request);
    let Err(PlanError::TooLarge { need, .. }) = whole else {
        panic!("the whole spectrum should exceed 1 GiB: {whole:?}")
    };
    // ...the band the image shows does.
    let plan = RenderPlan::choose(
        [N; 3],
        1,
        &PlanRequest {
            crop: Some(Crop {
                pixel_size: geom.pixel_size,
                spacing: [1.0; 3],
                always: false,
            }),
            ..request
        },
    )
    .unwrap();
    assert!(plan.is_cropped() && plan.spectrum_bytes() <= limit);
    let before = peak_rss();
    let t = std::time::Instant::now();
    let sources: [&dyn PlaneSource; 1] = [&source];
    let spectrum =
        SpectralVolume::<f32>::build_band(&sources, plan.kernel, plan.sigma, plan.shape.band, |_| {}).unwrap();
    let t_build = t.elapsed();
    assert_eq!(spectrum.bytes(), plan.spectrum_bytes());
    let mut renderer = Renderer::new(Arc::new(spectrum), geom);
    let mut image = renderer.new_image();
    // The reference's sums, window off, on the blobs whose spectra the
    // image's band holds (every std at least 9 voxels), against the
    // closed-form line integrals.
    let wide = Phantom {
        ellipsoids: Vec::new(),
        blobs: source
            .phantom
            .blobs
            .iter()
            .filter(|b| b.sigmas.min_element() >= 9.0)
            .cloned()
            .collect(),
    };
    let check_view = View::looking(DVec3::new(1.0, -0.5, -0.3)).unwrap();
    let sums = windowed_blobs(&wide.blobs, &check_view, &geom, false);
    let lines = wide.project(&check_view, &geom);
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (&a, &b) in sums.iter().zip(lines.data()) {
        num += (a - f64::from(b)).powi(2);
        den += f64::from(b).powi(2);
    }
    let self_check = (num / den).sqrt();
    println!("reference check: the sums without the window vs the line integrals of {} wide blobs: {self_check:.1e} (bound 1e-7, f32 line integrals)", wide.blobs.len());
    assert!(self_check < 1e-7, "{self_check:e}");
    let (mut worst, mut window_share) = (0.0f64, 0.0f64);
    for d in [[1.0, -0.5, -0.3], [0.2, 0.9, -0.4], [0.0, 0.0, 1.0]] {
        let view = View::looking(DVec3::from_array(d)).unwrap();
        renderer
            .render(&view, &[TermWeight::constant(1.0)], &mut image)
            .unwrap();
        let exact = windowed_blobs(&source.phantom.blobs, &view, &geom, true);
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (&a, &b) in image.data().iter().zip(&exact) {
            num += (a as f64 - b).powi(2);
            den += b * b;
        }
        worst = worst.max((num / den).sqrt());
        // The window's share: the plain projection differs from the target.
        let plain = source.phantom.project(&view, &geom);
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (&a, &b) in plain.data().iter().zip(&exact) {
            num += (a as f64 - b).powi(2);
            den += b * b;
        }
        window_share = window_share.max((num / den).sqrt());
    }
    let peak = peak_rss();
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    println!(
        "512^3 -> 256^2, {} at sigma {}: band {:?} of {:?}; spectrum {:.0} MiB, predicted peak {:.0} MiB \
         (whole spectrum {:.0} MiB, budget {:.0} MiB); built in {:.1} s; peak RSS {} (before the build {}); \
         worst relative RMSE vs the windowed closed form {worst:.2e} (the unwindowed projection differs from it by {window_share:.2e})",
        plan.kernel.describe(),
        plan.sigma,
        plan.shape.band,
        plan.shape.grid.map(|m| m / 2),
        mib(plan.spectrum_bytes()),
        mib(plan.peak_bytes([N; 3])),
        mib(need),
        mib(limit),
        t_build.as_secs_f64(),
        peak.map_or("unknown".into(), |p| format!("{:.0} MiB", mib(p))),
        before.map_or("unknown".into(), |p| format!("{:.0} MiB", mib(p))),
    );
    // The plan's predicted error bounds the frame against its exact target.
    // The blobs are not smooth at the band's scale: the cropped band samples
    // them at 512/210 = 2.4 voxels, so the narrowest are 2.5 samples wide and
    // the kernel's white-noise figure is the right bound (measured 8.0e-4
    // against 1.39e-3; the window changes the image by only 1.0e-6 here).
    assert!(worst <= plan.predicted_error, "{worst:e} > {:e}", plan.predicted_error);
    if let Some(p) = peak {
        // Everything this process ever held stays below half the whole
        // spectrum: the full-resolution spectrum never existed.
        assert!(p < need / 2, "peak {:.0} MiB", mib(p));
    }
}

/// What the frame renders for axis-aligned blobs, in closed form: each
/// blob's projection spectrum (a Gaussian, `a (2 pi)^{3/2} s_x s_y s_z
/// exp(-2 pi^2 sum s_a^2 w_a^2)` at `w = u right + v up`, phase `-2 pi i w.c`)
/// times the band-edge window (`T(2 P u) T(2 P v) prod_a T(2 w_a)` from the
/// taper's definition), inverted by midpoint sums over `|u|, |v| <= 1/(2P)`
/// in f64. The integrand is smooth, so the sums converge fast; their
/// period, four image widths, leaves the window's tails (a Gaussian
/// envelope of std `P / (pi SIGMA)`, 44 voxels here) far outside the image.
/// The pixel coordinates along `right` and `up` are separable, so the sums
/// are two matrix products.
fn windowed_blobs(blobs: &[Blob], view: &View, geom: &ImageGeometry, windowed: bool) -> Vec<f64> {
    use num_complex::Complex;
    use std::f64::consts::PI;
    let p = geom.pixel_size;
    let (right, up) = (view.right(), view.up());
    let band = 0.5 / p;
    let period = 4.0 * p * geom.width.max(geom.height) as f64;
    let n = (band * period).ceil() as i64;
    let step = band / n as f64;
    let freqs: Vec<f64> = (-n..n).map(|i| (i as f64 + 0.5) * step).collect();
    let image_factor: Vec<f64> = freqs
        .iter()
        .map(|&u| {
            if windowed {
                taper_by_quadrature(2.0 * p * u)
            } else {
                1.0
            }
        })
        .collect();
    let volume_factor = |w: DVec3| -> f64 {
        // Unit spacing: the factor is 1 (to 1e-60) while every |2 w_a| < 0.5.
        w.to_array()
            .iter()
            .map(|&x| {
                if !windowed || (2.0 * x).abs() < 0.5 {
                    1.0
                } else {
                    taper_by_quadrature(2.0 * x)
                }
            })
            .product()
    };
    let m = freqs.len();
    // S[i][j]: the windowed spectrum at (u_i, v_j).
    let mut spectrum = vec![Complex::new(0.0, 0.0); m * m];
    for (i, &u) in freqs.iter().enumerate() {
        for (j, &v) in freqs.iter().enumerate() {
            let w = u * right + v * up;
            let mut sum = Complex::new(0.0, 0.0);
            for b in blobs {
                let s = b.sigmas;
                let mag =
                    b.amplitude * (2.0 * PI).powf(1.5) * s.x * s.y * s.z * (-2.0 * PI * PI * (s * s).dot(w * w)).exp();
                sum += Complex::from_polar(mag, -2.0 * PI * w.dot(b.center));
            }
            spectrum[i * m + j] = sum * (image_factor[i] * image_factor[j] * volume_factor(w) * step * step);
        }
    }
    // Pixel coordinates along right (per column) and up (per row).
    let xs: Vec<f64> = (0..geom.width)
        .map(|c| geom.pixel_center(view, c, 0).dot(right))
        .collect();
    let ys: Vec<f64> = (0..geom.height)
        .map(|r| geom.pixel_center(view, 0, r).dot(up))
        .collect();
    // G[c][j] = sum_i e^{2 pi i u_i x_c} S[i][j].
    let mut g = vec![Complex::new(0.0, 0.0); geom.width * m];
    for (c, &x) in xs.iter().enumerate() {
        let row = &mut g[c * m..(c + 1) * m];
        for (i, &u) in freqs.iter().enumerate() {
            let e = Complex::from_polar(1.0, 2.0 * PI * u * x);
            for (o, &sv) in row.iter_mut().zip(&spectrum[i * m..(i + 1) * m]) {
                *o += e * sv;
            }
        }
    }
    let mut out = vec![0.0; geom.len()];
    for (r, &y) in ys.iter().enumerate() {
        let ev: Vec<Complex<f64>> = freqs
            .iter()
            .map(|&v| Complex::from_polar(1.0, 2.0 * PI * v * y))
            .collect();
        for c in 0..geom.width {
            let gc = &g[c * m..(c + 1) * m];
            out[r * geom.width + c] = gc.iter().zip(&ev).map(|(a, b)| (a * b).re).sum();
        }
    }
    out
}

impl BlobVolume {
    fn phantom_radius(&self) -> f64 {
        (3.0f64).sqrt() * N as f64 / 2.0
    }
}
