//! Cases that must not break or lose accuracy: odd and prime sizes,
//! anisotropic spacing, axis and diagonal views, tiny volumes, constant
//! and impulse volumes, a Nyquist checkerboard, extreme magnitudes, and
//! non-finite input. References: the exact band-limited projection (direct
//! f64 DTFT + direct inverse DFT) and closed forms.

use std::sync::Arc;

use fvr_core::geometry::box_chord;
use fvr_core::image::{relative_max_error, relative_rmse};
use fvr_core::kernel::Kernel;
use fvr_core::phantom::Phantom;
use fvr_core::plan::{PlanRequest, RenderPlan};
use fvr_core::reference::windowed_projection;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::{SpectralVolume, SpectrumError};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};

fn render(vol: &Volume, kernel: Kernel, view: &View, geom: ImageGeometry) -> Image {
    let spec = Arc::new(SpectralVolume::<f64>::build(&[vol], kernel, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut img = r.new_image();
    r.render(view, &[TermWeight::constant(1.0)], &mut img).unwrap();
    img
}

fn es6() -> Kernel {
    Kernel::exp_semicircle(6, 2.0)
}

fn views() -> Vec<(&'static str, View)> {
    vec![
        ("+x", View::looking(DVec3::X).unwrap()),
        ("-y", View::looking(-DVec3::Y).unwrap()),
        ("+z", View::looking(DVec3::Z).unwrap()),
        ("diagonal", View::looking(DVec3::new(1.0, 1.0, 1.0)).unwrap()),
        (
            "oblique",
            View::new(DVec3::new(-0.3, 0.8, 0.52), DVec3::new(0.2, 0.1, 1.0)).unwrap(),
        ),
    ]
}

fn smooth(dims: [usize; 3], spacing: [f64; 3]) -> Volume {
    let h: Vec<f64> = (0..3).map(|a| dims[a] as f64 * spacing[a] / 2.0).collect();
    Volume::from_fn(dims, spacing, |x, y, z| {
        0.2 + (-0.5 * ((x - 0.1 * h[0]) / (0.22 * h[0])).powi(2)
            - 0.5 * ((y + 0.1 * h[1]) / (0.16 * h[1])).powi(2)
            - 0.5 * (z / (0.2 * h[2])).powi(2))
        .exp()
    })
    .unwrap()
}

#[test]
fn prime_non_cubic_anisotropic_every_view() {
    // 31x47x23 (primes), spacing (0.9, 0.6, 1.4): es6 must stay at its
    // error level on every view: its kernel error (1.3e-5 predicted, white
    // noise) and its band-edge share (the same by default); smooth data
    // measure far less, so the bound is the kernel's figure alone.
    let vol = smooth([31, 47, 23], [0.9, 0.6, 1.4]);
    let bound = es6().predicted_error(2.0);
    for (name, view) in views() {
        let geom = ImageGeometry::covering(37, 30, vol.bounding_radius()).unwrap();
        let exact = windowed_projection(&vol, &view, &geom, 0.0);
        let img = render(&vol, es6(), &view, geom);
        let e = relative_rmse(img.data(), exact.data());
        println!("31x47x23 {name:>8}: es6 rel RMSE {e:.3e} (bound {bound:.2e})");
        assert!(e <= bound, "{name}: {e:e}");
    }
}

#[test]
fn constant_and_tiny_volumes_give_value_times_chord() {
    // The background is the border median, added back as value x chord
    // length of the voxel-cell box: exact for constant volumes (bound 1e-6).
    for (dims, spacing) in [
        ([1, 1, 1], [2.0, 1.0, 0.5]),
        ([9, 4, 13], [1.0, 1.3, 0.7]),
        ([2, 2, 2], [1.0, 1.0, 1.0]),
    ] {
        let vol = Volume::from_vec(dims, spacing, vec![3.5; dims.iter().product()]).unwrap();
        for (name, view) in views() {
            let geom = ImageGeometry::covering(16, 16, vol.bounding_radius()).unwrap();
            let img = render(&vol, es6(), &view, geom);
            let want: Vec<f32> = (0..16 * 16)
                .map(|p| {
                    (3.5 * box_chord(
                        geom.pixel_center(&view, p % 16, p / 16),
                        view.direction(),
                        vol.half_extent(),
                    )) as f32
                })
                .collect();
            let e = relative_max_error(img.data(), &want);
            assert!(e <= 1e-6, "{dims:?} {name}: {e:e}");
        }
    }
}

#[test]
fn two_cubed_and_single_voxel_match_the_exact_projection() {
    let v2 = Volume::from_vec(
        [2, 2, 2],
        [1.0, 1.0, 1.0],
        vec![1.0, 0.0, 0.5, 2.0, -1.0, 0.25, 0.0, 3.0],
    )
    .unwrap();
    let mut impulse = vec![0.0f32; 15 * 12 * 17];
    impulse[(8 * 12 + 5) * 15 + 7] = 1.0;
    let v1 = Volume::from_vec([15, 12, 17], [1.0, 0.8, 1.1], impulse).unwrap();
    // Both have flat spectra (white), so the bound is the error model's
    // worst-case prediction for es6 at sigma 2, its kernel error (1.3e-5);
    // the band-edge share the spectrum defaults to (the same figure) would
    // double it, but the measured errors stay under the kernel's alone.
    let bound = es6().predicted_error(2.0);
    for (label, vol) in [("2x2x2", &v2), ("impulse", &v1)] {
        for (name, view) in views() {
            let geom = ImageGeometry::covering(20, 18, vol.bounding_radius()).unwrap();
            let exact = windowed_projection(vol, &view, &geom, 0.0);
            let img = render(vol, es6(), &view, geom);
            let e = relative_rmse(img.data(), exact.data());
            println!("{label:>8} {name:>8}: es6 rel RMSE {e:.3e} (bound {bound:.2e})");
            assert!(e <= bound, "{label} {name}: {e:e}");
        }
    }
}

#[test]
fn nyquist_checkerboard_matches_the_exact_projection() {
    // (-1)^(i+j+k): all energy at the corner of the Nyquist box, the worst
    // case for the box test and the halo. Compared in absolute terms,
    // scaled by the largest exact value.
    let dims = [12, 10, 14];
    let vals = (0..dims.iter().product::<usize>())
        .map(|p| {
            let (i, j, k) = (p % 12, (p / 12) % 10, p / 120);
            if (i + j + k) % 2 == 0 {
                1.0
            } else {
                -1.0
            }
        })
        .collect();
    let vol = Volume::from_vec(dims, [1.0, 1.0, 1.0], vals).unwrap();
    for (name, view) in views() {
        let geom = ImageGeometry::new(24, 24, 0.5).unwrap();
        let exact = windowed_projection(&vol, &view, &geom, 0.0);
        let img = render(&vol, es6(), &view, geom);
        assert!(img.data().iter().all(|v| v.is_finite()));
        // Along an axis the exact projection vanishes (even sizes), so the
        // error is measured against the data's scale: max|f| x diameter.
        let scale = 2.0 * vol.bounding_radius() * vol.max_abs();
        let e = img
            .data()
            .iter()
            .zip(exact.data())
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .fold(0.0, f64::max)
            / scale;
        println!("checkerboard {name:>8}: es6 max error / (max|f| D) {e:.3e} (bound 1e-5)");
        assert!(e <= 1e-5, "{name}: {e:e}");
    }
}

#[test]
fn extreme_magnitudes_neither_overflow_nor_underflow() {
    // f32 spectra: values near 1e30 would overflow an unnormalised FFT of
    // 20^3 voxels times the frame sums, 1e-30 would underflow; the
    // normalisation keeps both at the f32 accuracy of the unit case.
    let base = smooth([20, 18, 22], [1.0, 1.0, 1.0]);
    let view = views()[4].1;
    let geom = ImageGeometry::covering(32, 32, base.bounding_radius()).unwrap();
    let spec = |v: &Volume| Arc::new(SpectralVolume::<f32>::build(&[v], es6(), 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec(&base), geom);
    let mut unit = r.new_image();
    r.render(&view, &[TermWeight::constant(1.0)], &mut unit).unwrap();
    for scale in [1e30f32, 1e-30f32] {
        let scaled = Volume::from_vec(
            base.dims(),
            base.spacing(),
            base.as_slice().iter().map(|v| v * scale).collect(),
        )
        .unwrap();
        let mut r = Renderer::new(spec(&scaled), geom);
        let mut img = r.new_image();
        r.render(&view, &[TermWeight::constant(1.0)], &mut img).unwrap();
        let back: Vec<f32> = img.data().iter().map(|v| (*v as f64 / scale as f64) as f32).collect();
        let e = relative_rmse(&back, unit.data());
        println!("scale {scale:e}: rel RMSE vs unit scale {e:.3e} (bound 1e-6)");
        assert!(img.data().iter().all(|v| v.is_finite()));
        assert!(e <= 1e-6, "{scale:e}: {e:e}");
    }
}

#[test]
fn non_finite_input_is_refused_naming_the_voxel() {
    let mut vals = vec![0.0f32; 6 * 5 * 4];
    vals[(2 * 5 + 3) * 6 + 4] = f32::NAN;
    vals[(3 * 5 + 1) * 6 + 1] = f32::INFINITY;
    let vol = Volume::from_vec([6, 5, 4], [1.0; 3], vals).unwrap();
    let err = SpectralVolume::<f32>::build(&[&vol], Kernel::Trilinear, 2.0, |_| {}).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SpectrumError::NonFinite { .. }));
    assert!(
        msg.contains("i=4") && msg.contains("j=3") && msg.contains("k=2") && msg.contains("NaN"),
        "{msg}"
    );
}

#[test]
fn tolerance_plan_meets_closed_form_gaussian_projections() {
    // Anisotropic spacing, non-cubic grid, oblique view: --tolerance 1e-5
    // must give <= 1e-4 relative RMSE against the exact line integrals of
    // the Gaussians (the blobs are wide enough that sampling them loses
    // less than that).
    let dims = [64, 72, 56];
    let spacing = [1.0, 0.8, 1.25];
    let h = [32.0, 28.8, 35.0];
    // Standard deviations of at least two voxels (sampling aliasing below
    // exp(-pi^2 2^2 / 2) = 3e-9) and centres 6.5 sigma inside the faces.
    let phantom = Phantom::blobs_with_sigmas(h, 6, 11, [2.5, 3.5]);
    let vol = phantom.sample(dims, spacing, 1);
    let view = views()[4].1;
    let geom = ImageGeometry::covering(64, 60, vol.bounding_radius()).unwrap();
    let exact = phantom.project(&view, &geom);
    let req = PlanRequest {
        tolerance: Some(1e-5),
        ..Default::default()
    };
    let plan = RenderPlan::choose(dims, 1, &req).unwrap();
    let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], plan.kernel, plan.sigma, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut img = r.new_image();
    r.render(&view, &[TermWeight::constant(1.0)], &mut img).unwrap();
    let e = relative_rmse(img.data(), exact.data());
    println!(
        "blobs, tolerance 1e-5 ({} sigma {}): rel RMSE vs closed form {e:.3e} (bound 1e-4)",
        plan.kernel.describe(),
        plan.sigma
    );
    assert!(e <= 1e-4, "{e:e}");
    // Classic trilinear FVR for comparison (the figure the docs quote).
    let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], Kernel::Trilinear, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    r.render(&view, &[TermWeight::constant(1.0)], &mut img).unwrap();
    let et = relative_rmse(img.data(), exact.data());
    println!("blobs, trilinear sigma 2: rel RMSE vs closed form {et:.3e}");
    assert!(et > e);
}
