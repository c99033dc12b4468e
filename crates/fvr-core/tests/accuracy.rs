//! FVR accuracy against independent references: the exact spectrum of the
//! samples (direct f64 DTFT), the exact band-limited projection built from
//! it, and closed-form projections of Gaussians.

use std::sync::Arc;

use fvr_core::kernel::Kernel;
use fvr_core::reference::{dtft, in_nyquist_box, windowed_projection};
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, ImageGeometry, Real, View, Volume};
use num_complex::Complex;

/// A smooth anisotropic test volume: two Gaussians, off-centre, on a
/// non-cubic grid with anisotropic spacing, plus a constant background.
fn test_volume(dims: [usize; 3], spacing: [f64; 3], background: f64) -> Volume {
    let h = [
        dims[0] as f64 * spacing[0] / 2.0,
        dims[1] as f64 * spacing[1] / 2.0,
        dims[2] as f64 * spacing[2] / 2.0,
    ];
    Volume::from_fn(dims, spacing, |x, y, z| {
        let g1 = (-0.5
            * ((x - 0.1 * h[0]).powi(2) / (0.18 * h[0]).powi(2)
                + (y + 0.15 * h[1]).powi(2) / (0.12 * h[1]).powi(2)
                + z.powi(2) / (0.2 * h[2]).powi(2)))
        .exp();
        let g2 = 0.6
            * (-0.5 * ((x + 0.25 * h[0]).powi(2) + (y - 0.2 * h[1]).powi(2) + (z - 0.1 * h[2]).powi(2))
                / (0.1 * h[0].min(h[1]).min(h[2])).powi(2))
            .exp();
        background + g1 + g2
    })
    .unwrap()
}

/// A random-valued volume (fixed seed): the hardest case for the kernels,
/// since its spectrum is flat up to the Nyquist box.
fn random_volume(dims: [usize; 3], spacing: [f64; 3], seed: u64) -> Volume {
    let mut s = seed;
    let n = dims.iter().product();
    let values = (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f32 / (1u64 << 53) as f32 - 0.5
        })
        .collect();
    Volume::from_vec(dims, spacing, values).unwrap()
}

/// Points on an oblique plane through the origin, inside the Nyquist box.
fn plane_points(volume: &Volume, view: &View, n: usize) -> Vec<[f64; 3]> {
    let s = volume.spacing();
    let band = 0.5 / s.iter().cloned().fold(0.0, f64::max);
    let mut pts = Vec::new();
    for a in 0..n {
        for b in 0..n {
            let fa = (a as f64 / (n - 1) as f64 - 0.5) * 2.0 * band * 0.999;
            let fb = (b as f64 / (n - 1) as f64 - 0.5) * 2.0 * band * 0.999;
            let w = (view.right() * fa + view.up() * fb).to_array();
            if in_nyquist_box(volume, w) {
                pts.push(w);
            }
        }
    }
    pts
}

/// Relative RMSE of the interpolated spectrum against the direct DTFT.
fn slice_error<T: Real>(volume: &Volume, kernel: Kernel, sigma: f64, view: &View) -> (f64, f64) {
    let spec = SpectralVolume::<T>::build(&[volume], kernel, sigma, |_| {}).unwrap();
    let bg = volume.background();
    let mut num = 0.0;
    let mut den = 0.0;
    let mut max_err: f64 = 0.0;
    let mut max_ref: f64 = 0.0;
    let mut out = [Complex::new(0.0, 0.0)];
    for w in plane_points(volume, view, 23) {
        spec.evaluate(w, &mut out);
        let exact = dtft(volume, bg, w);
        num += (out[0] - exact).norm_sqr();
        den += exact.norm_sqr();
        max_err = max_err.max((out[0] - exact).norm());
        max_ref = max_ref.max(exact.norm());
    }
    ((num / den).sqrt(), max_err / max_ref)
}

fn oblique() -> View {
    View::new(DVec3::new(0.53, -0.71, 0.46), DVec3::new(0.1, 0.3, 1.0)).unwrap()
}

#[test]
fn slice_error_stays_within_the_error_model_on_white_noise() {
    // White noise has a flat spectrum up to the Nyquist box: the worst case
    // for aliasing. The error model (Kernel::predicted_error) is what
    // --tolerance relies on, so the measured error must not exceed it.
    let vol = random_volume([17, 22, 13], [1.0, 0.8, 1.3], 7);
    let view = oblique();
    let kernels = [
        (Kernel::Trilinear, 2.0),
        (Kernel::KeysCubic, 2.0),
        (Kernel::exp_semicircle(4, 2.0), 2.0),
        (Kernel::exp_semicircle(6, 2.0), 2.0),
        (Kernel::exp_semicircle(8, 2.0), 2.0),
        (Kernel::exp_semicircle(6, 1.5), 1.5),
    ];
    for (kernel, sigma) in kernels {
        let (rmse, maxe) = slice_error::<f64>(&vol, kernel, sigma, &view);
        let predicted = kernel.predicted_error(sigma);
        println!(
            "noise {:<32} sigma={sigma}: rel RMSE {rmse:.3e}, rel max {maxe:.3e} (model {predicted:.3e})",
            kernel.describe()
        );
        assert!(
            rmse <= predicted,
            "{kernel:?}: {rmse:e} above the model's {predicted:e}"
        );
    }
}

#[test]
fn slice_matches_direct_dtft_on_smooth_data() {
    // Bounds from the issue: trilinear sigma=2 about 5e-2, es6 <= 1e-5,
    // es8 <= 1e-7 in f64 and at the f32 floor (1e-6) in f32.
    for (dims, spacing) in [([17, 22, 13], [1.0, 0.8, 1.3]), ([31, 24, 28], [0.7, 1.0, 0.9])] {
        let vol = test_volume(dims, spacing, 0.3);
        let view = oblique();
        let cases: [(Kernel, f64); 3] = [
            (Kernel::Trilinear, 5e-2),
            (Kernel::exp_semicircle(6, 2.0), 1e-5),
            (Kernel::exp_semicircle(8, 2.0), 1e-7),
        ];
        for (kernel, bound) in cases {
            let (rmse, maxe) = slice_error::<f64>(&vol, kernel, 2.0, &view);
            println!(
                "smooth {dims:?} {:<32} f64: rel RMSE {rmse:.3e}, rel max {maxe:.3e} (bound {bound:.0e})",
                kernel.describe()
            );
            assert!(rmse <= bound, "{kernel:?}: {rmse:e} > {bound:e}");
        }
        let (e6, _) = slice_error::<f32>(&vol, Kernel::exp_semicircle(6, 2.0), 2.0, &view);
        let (e8, _) = slice_error::<f32>(&vol, Kernel::exp_semicircle(8, 2.0), 2.0, &view);
        println!("smooth {dims:?} f32: es6 {e6:.3e} (bound 1e-5), es8 {e8:.3e} (f32 floor, bound 1e-6)");
        assert!(e6 <= 1e-5 && e8 <= 1e-6);
    }
}

#[test]
fn image_matches_windowed_projection() {
    let vol = test_volume([20, 26, 15], [1.0, 0.8, 1.3], 0.25);
    for (view, (w, h)) in [
        (oblique(), (33, 28)),
        (View::looking(DVec3::new(1.0, 1.0, 1.0)).unwrap(), (32, 32)),
    ] {
        let geom = ImageGeometry::covering(w, h, vol.bounding_radius()).unwrap();
        let exact = windowed_projection(&vol, &view, &geom, 0.0);
        for (kernel, bound) in [(Kernel::Trilinear, 3e-3), (Kernel::exp_semicircle(6, 2.0), 2e-6)] {
            let spec = Arc::new(SpectralVolume::<f64>::build(&[&vol], kernel, 2.0, |_| {}).unwrap());
            let mut r = Renderer::new(spec, geom);
            let mut img = r.new_image();
            r.render(&view, &[TermWeight::constant(1.0)], &mut img).unwrap();
            let e = fvr_core::image::relative_rmse(img.data(), exact.data());
            println!(
                "{w}x{h} {}: image rel RMSE vs the windowed projection {e:.3e} (bound {bound:.0e})",
                kernel.describe()
            );
            assert!(e <= bound);
        }
    }
}
