//! Depth cueing and the smoothed-gradient term against closed forms on
//! Gaussian blobs.
//!
//! Along a ray `o + t d` a Gaussian is a 1D Gaussian in `t` with mean
//! `t_bar = -(u.w)/|w|^2` (whitened origin `u`, whitened direction `w`),
//! so `integral (g0 - g1 t) b dt = (g0 - g1 t_bar) integral b dt` exactly.
//! The gradient term `integral g . grad b dt` is the derivative of the
//! projection with respect to the pixel position, taken here by central
//! differences of the closed-form line integral (error ~1e-10).

use std::sync::Arc;

use fvr_core::geometry::{ImageGeometry, View};
use fvr_core::image::{relative_rmse, Image};
use fvr_core::kernel::Kernel;
use fvr_core::phantom::{Blob, Phantom};
use fvr_core::renderer::{Emission, RenderError, Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, Volume};

const DIMS: [usize; 3] = [48, 56, 40];
const SPACING: [f64; 3] = [1.0, 0.8, 1.25];

fn scene() -> (Phantom, Volume) {
    let h = [24.0, 22.4, 25.0];
    let phantom = Phantom::blobs_with_sigmas(h, 6, 5, [2.5, 3.5]);
    let vol = phantom.sample(DIMS, SPACING, 1);
    (phantom, vol)
}

fn view() -> View {
    View::looking(DVec3::new(0.8, -0.45, -0.35)).unwrap()
}

/// Mean ray parameter of blob `b` along `o + t d` (unit `d`).
fn mean_t(b: &Blob, o: DVec3, d: DVec3) -> f64 {
    let winv = b.covariance().inverse();
    -(d.dot(winv * (o - b.center))) / d.dot(winv * d)
}

fn depth_cued_projection(phantom: &Phantom, view: &View, geom: &ImageGeometry, cue: f64, radius: f64) -> Image {
    let mut img = Image::new(geom.width, geom.height);
    let d = view.direction();
    let (w, _) = (geom.width, geom.height);
    for (i, px) in img.data_mut().iter_mut().enumerate() {
        let o = geom.pixel_center(view, i % w, i / w);
        let v: f64 = phantom
            .blobs
            .iter()
            .map(|b| {
                let g = 1.0 - cue * (mean_t(b, o, d) + radius) / (2.0 * radius);
                g * b.line_integral(o, d)
            })
            .sum();
        *px = v as f32;
    }
    img
}

fn render(vol: &Volume, kernel: Kernel, emission: &Emission<'_>, geom: ImageGeometry) -> Image {
    let spec = Arc::new(SpectralVolume::<f64>::build(&[vol], kernel, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut img = r.new_image();
    r.render_emission(&view(), emission, &mut img).unwrap();
    img
}

#[test]
fn depth_cue_matches_closed_form() {
    // Target 1e-4 with the accurate kernel; es8 measures ~1e-7 (f64), so the
    // bound is 1e-6 to catch regressions. Trilinear is reported beside it,
    // bounded by its slice error (~1e-2 here).
    let (phantom, vol) = scene();
    let radius = vol.bounding_radius();
    let geom = ImageGeometry::covering(72, 64, radius).unwrap();
    for cue in [0.5, 1.0] {
        let exact = depth_cued_projection(&phantom, &view(), &geom, cue, radius);
        let w = [TermWeight::constant(1.0)];
        let em = Emission {
            weights: &w,
            gradient_smoothing: 0.0,
            depth_cue: cue,
        };
        let e8 = relative_rmse(
            render(&vol, Kernel::exp_semicircle(8, 2.0), &em, geom).data(),
            exact.data(),
        );
        let e6 = relative_rmse(
            render(&vol, Kernel::exp_semicircle(6, 2.0), &em, geom).data(),
            exact.data(),
        );
        let el = relative_rmse(render(&vol, Kernel::Trilinear, &em, geom).data(), exact.data());
        println!("depth cue {cue}: es8 {e8:.2e}, es6 {e6:.2e}, trilinear {el:.2e} (bound 1e-6 for es8)");
        assert!(e8 <= 1e-6, "es8 {e8:e}");
        assert!(el <= 5e-2, "trilinear {el:e}");
        // The cue must matter: the uncued image is far from the cued truth.
        let plain = relative_rmse(
            render(&vol, Kernel::exp_semicircle(8, 2.0), &Emission::new(&w), geom).data(),
            exact.data(),
        );
        assert!(plain > 100.0 * e8, "cue {cue} changed nothing: {plain:e}");
    }
}

#[test]
fn depth_cued_background_is_integrated_exactly() {
    // A constant volume: the image is c x the integral of g over the chord;
    // FVR's part is zero, so only the run-wise chord integral is tested.
    let c = 0.7f32;
    let vol = Volume::from_vec(DIMS, SPACING, vec![c; DIMS.iter().product()]).unwrap();
    let radius = vol.bounding_radius();
    let geom = ImageGeometry::covering(50, 44, radius).unwrap();
    let cue = 0.8;
    let w = [TermWeight::constant(1.0)];
    let em = Emission {
        weights: &w,
        gradient_smoothing: 0.0,
        depth_cue: cue,
    };
    let h = vol.half_extent();
    for d in [DVec3::new(0.8, -0.45, -0.35), DVec3::Z, DVec3::new(1.0, 1.0, 0.0)] {
        let v = View::looking(d).unwrap();
        let spec = Arc::new(SpectralVolume::<f64>::build(&[&vol], Kernel::Trilinear, 2.0, |_| {}).unwrap());
        let mut r = Renderer::new(spec, geom);
        let mut img = r.new_image();
        r.render_emission(&v, &em, &mut img).unwrap();
        let mut worst = 0.0f64;
        for (i, &px) in img.data().iter().enumerate() {
            let o = geom.pixel_center(&v, i % geom.width, i / geom.width);
            let (t0, t1) = fvr_core::geometry::box_interval(o, v.direction(), h);
            let want = if t1 > t0 {
                let g = |t: f64| 1.0 - cue * (t + radius) / (2.0 * radius);
                c as f64 * (t1 - t0) * 0.5 * (g(t0) + g(t1))
            } else {
                0.0
            };
            worst = worst.max((px as f64 - want).abs() / (c as f64 * 2.0 * radius));
        }
        println!("constant volume, depth cue {cue}, view {d}: worst error {worst:.2e} of c D");
        assert!(worst < 1e-6, "{worst:e}");
    }
}

#[test]
fn smoothed_gradient_term_matches_closed_form() {
    // Emission g . grad (G_s * f): on blobs, the projection's derivative
    // along the in-plane part of g of the smoothed blobs' projection.
    // Bound 1e-6 with es8 (measured ~5e-8; derivatives weight high
    // frequencies up, so this is looser than the plain slice).
    let (phantom, vol) = scene();
    let s = 1.5;
    // Smoothing a Gaussian by G_s adds s^2 I to its covariance and keeps
    // its mass; its line integral in closed form from the precision matrix.
    let smoothed: Vec<(DVec3, glam::DMat3, f64)> = phantom
        .blobs
        .iter()
        .map(|b| {
            let cov = b.covariance() + glam::DMat3::from_diagonal(DVec3::splat(s * s));
            let amp = b.amplitude * b.covariance().determinant().sqrt() / cov.determinant().sqrt();
            (b.center, cov.inverse(), amp)
        })
        .collect();
    let line = |o: DVec3, d: DVec3| -> f64 {
        smoothed
            .iter()
            .map(|&(c, q, amp)| {
                let (a, b, cc) = (d.dot(q * d), d.dot(q * (o - c)), (o - c).dot(q * (o - c)));
                amp * (std::f64::consts::TAU / a).sqrt() * (-0.5 * (cc - b * b / a)).exp()
            })
            .sum()
    };
    let radius = vol.bounding_radius();
    let geom = ImageGeometry::covering(72, 64, radius).unwrap();
    let v = view();
    let gvec = DVec3::new(0.3, -1.1, 0.7);
    let mut exact = Image::new(geom.width, geom.height);
    let hstep = 1e-4;
    for (i, px) in exact.data_mut().iter_mut().enumerate() {
        let o = geom.pixel_center(&v, i % geom.width, i / geom.width);
        let p = |o: DVec3| line(o, v.direction());
        let dr = (p(o + hstep * v.right()) - p(o - hstep * v.right())) / (2.0 * hstep);
        let du = (p(o + hstep * v.up()) - p(o - hstep * v.up())) / (2.0 * hstep);
        *px = (gvec.dot(v.right()) * dr + gvec.dot(v.up()) * du) as f32;
    }
    let w = [TermWeight {
        constant: 0.0,
        gradient: gvec,
    }];
    let em = Emission {
        weights: &w,
        gradient_smoothing: s,
        depth_cue: 0.0,
    };
    let e8 = relative_rmse(
        render(&vol, Kernel::exp_semicircle(8, 2.0), &em, geom).data(),
        exact.data(),
    );
    println!("smoothed gradient term (s = {s}): es8 {e8:.2e} (bound 1e-6)");
    assert!(e8 <= 1e-6, "{e8:e}");
}

#[test]
fn bad_frame_parameters_are_errors() {
    let (_, vol) = scene();
    let geom = ImageGeometry::covering(16, 16, vol.bounding_radius()).unwrap();
    let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], Kernel::Trilinear, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut img = r.new_image();
    let w = [TermWeight::constant(1.0)];
    for (cue, s) in [
        (1.5, 0.0),
        (-0.1, 0.0),
        (f64::NAN, 0.0),
        (0.0, -1.0),
        (0.0, f64::INFINITY),
    ] {
        let em = Emission {
            weights: &w,
            gradient_smoothing: s,
            depth_cue: cue,
        };
        let err = r.render_emission(&view(), &em, &mut img).unwrap_err();
        assert!(matches!(err, RenderError::BadParameter { .. }), "{err}");
        println!("{err}");
    }
}
