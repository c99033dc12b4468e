//! Every shading model against its spatial-domain reference.
//!
//! Gaussian blobs make the reference exact: `G_s * f` of a sum of
//! Gaussians is a sum of Gaussians (covariance `+ s^2 I`), so the smoothed
//! gradient, the normal and the shaded, depth-cued emission are analytic at
//! every point. The reference integrates that emission along each pixel ray
//! by composite Gauss-Legendre quadrature (`reference::project_emission_f64`,
//! ~1e-11 on blobs); FVR samples the term volumes on the voxel grid (the
//! gradient computed spectrally from the samples), transforms them and
//! slices them. Term volumes such as `|grad f|` are not band-limited, so
//! the end-to-end figure includes their sampling loss as well as the
//! kernel's error.

use std::sync::Arc;

use fvr_core::geometry::{ImageGeometry, View};
use fvr_core::image::relative_rmse;
use fvr_core::kernel::Kernel;
use fvr_core::phantom::Phantom;
use fvr_core::reference::project_emission_f64;
use fvr_core::renderer::{alias_free_pixel_size, Renderer, TermWeight};
use fvr_core::shading::{Light, Scene, ShadingModel, TermSet};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, Volume};

const DIMS: [usize; 3] = [40, 44, 36];
const SPACING: [f64; 3] = [1.0, 0.9, 1.1];
const SMOOTH: f64 = 1.5;

fn phantom() -> Phantom {
    let h = [20.0, 19.8, 19.8];
    Phantom::blobs_with_sigmas(h, 5, 21, [2.2, 3.2])
}

fn view() -> View {
    View::looking(DVec3::new(0.7, -0.5, -0.4)).unwrap()
}

fn scene(model: ShadingModel, depth_cue: f64) -> Scene {
    Scene {
        model,
        ambient: 0.3,
        diffuse: 1.0,
        smoothing: SMOOTH,
        lights: vec![
            Light::new(DVec3::new(-0.6, 0.5, 0.6), 1.0).unwrap(),
            Light::new(DVec3::new(0.4, 0.9, -0.2), 0.5).unwrap(),
        ],
        environment: None,
        depth_cue,
    }
}

/// The analytic, depth-cued emission projected by quadrature.
fn reference(ph: &Phantom, sc: &Scene, geom: &ImageGeometry, vol: &Volume) -> Vec<f64> {
    let smoothed = ph.smoothed_blobs(sc.smoothing).expect("blobs only");
    let v = view();
    let d = v.direction();
    let r = vol.bounding_radius();
    let cue = sc.depth_cue;
    project_emission_f64(
        &v,
        geom,
        vol.half_extent(),
        |x: DVec3| {
            let g = 1.0 - cue * (d.dot(x) + r) / (2.0 * r);
            g * sc.shade(ph.value(x), smoothed.gradient(x).expect("blobs only"))
        },
        1.0,
    )
}

/// FVR of `sc` with `kernel` at sigma 2, f64 spectra.
fn fvr(vol: &Volume, sc: &Scene, relightable: bool, kernel: Kernel, geom: ImageGeometry) -> (Vec<f64>, usize) {
    let set = TermSet::plan(sc, relightable).unwrap();
    let volumes = set.build_volumes(vol, |_| {}).unwrap();
    let refs: Vec<&Volume> = volumes.iter().collect();
    let spec = Arc::new(SpectralVolume::<f64>::build(&refs, kernel, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut img = r.new_image();
    let mut w = vec![TermWeight::constant(0.0); set.terms().len()];
    set.weights(sc, &mut w).unwrap();
    r.render_emission(&view(), &set.emission(sc, &w), &mut img).unwrap();
    (img.data().iter().map(|&v| v as f64).collect(), set.terms().len())
}

/// Pixels no coarser than the volume's band along the view, so FVR's image
/// is the exact projection, not its low-passed version (the shaded terms,
/// unlike the blobs, have detail finer than a voxel: `|grad f|` dips to 0
/// at every blob centre).
fn fine_geometry(vol: &Volume) -> ImageGeometry {
    let p = alias_free_pixel_size(&view(), SPACING);
    let side = (2.0 * vol.bounding_radius() / p).ceil() as usize;
    ImageGeometry::new(side, side, p).unwrap()
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

#[test]
fn every_model_matches_its_spatial_reference() {
    // Bound 1e-3 end to end with es8 (the target); the figures are
    // printed (measured 3e-4 to 6e-4: the sampling loss of term volumes
    // that are not band-limited, e.g. |grad f| dips to 0 with a kink at
    // every blob centre; the kernel's own error is 5e-8, the plain-FVR row).
    // Diffuse is the hardest: max(0, N.L) adds a kink of its own.
    let ph = phantom();
    let vol = ph.sample(DIMS, SPACING, 1);
    let geom = fine_geometry(&vol);
    let kernel = Kernel::exp_semicircle(8, 2.0);
    let cases = [
        // Plain FVR: the error model's figure for es8 at sigma 2 (its kernel
        // error and the band-edge share the spectrum defaults to, 4.1e-7).
        (ShadingModel::None, false, 0.0, 2.0 * kernel.predicted_error(2.0)),
        (ShadingModel::Hemispherical, false, 0.0, 1e-3),
        (ShadingModel::Gchs, false, 0.0, 1e-3),
        (ShadingModel::Gchs, true, 0.0, 1e-3),
        (ShadingModel::Sh { order: 2 }, false, 0.0, 1e-3),
        (ShadingModel::Sh { order: 4 }, false, 0.0, 1e-3),
        (ShadingModel::Diffuse, false, 0.0, 1e-3),
        (ShadingModel::Sh { order: 2 }, false, 0.6, 1e-3),
        (ShadingModel::Gchs, false, 0.6, 1e-3),
    ];
    for (model, relight, cue, bound) in cases {
        let sc = scene(model, cue);
        let want = reference(&ph, &sc, &geom, &vol);
        let (got, terms) = fvr(&vol, &sc, relight, kernel, geom);
        let e = rel(&got, &want);
        let how = if relight { " relightable" } else { "" };
        println!("{model}{how}, depth cue {cue}: {terms} terms, es8 vs spatial reference {e:.2e} (bound {bound:.1e})");
        assert!(e.is_finite() && e <= bound, "{model}{how} cue {cue}: {e:e}");
    }
}

#[test]
fn approximations_against_exact_diffuse() {
    // The paper's question: how far each cheap model is from Lambertian
    // shading. Diffuse part only (no ambient), no depth cue, all rendered
    // by FVR (es6) and compared with FVR's exact-diffuse render. The
    // figures move with the scene; the bounds only order them the way the
    // series must: SH 4 < SH 2 < GCHS < hemispherical.
    let ph = phantom();
    let vol = ph.sample(DIMS, SPACING, 1);
    let geom = fine_geometry(&vol);
    let kernel = Kernel::exp_semicircle(6, 2.0);
    let with = |model| {
        let mut s = scene(model, 0.0);
        s.ambient = 0.0;
        s
    };
    let (exact, _) = fvr(&vol, &with(ShadingModel::Diffuse), false, kernel, geom);
    let mut figs = Vec::new();
    for model in [
        ShadingModel::Hemispherical,
        ShadingModel::Gchs,
        ShadingModel::Sh { order: 2 },
        ShadingModel::Sh { order: 4 },
    ] {
        let (img, _) = fvr(&vol, &with(model), false, kernel, geom);
        let e = rel(&img, &exact);
        println!("{model} vs exact diffuse (no ambient): {e:.3}");
        figs.push(e);
    }
    assert!(figs[3] < figs[2] && figs[2] < figs[1] && figs[1] < figs[0], "{figs:?}");
}

#[test]
fn relighting_is_consistent() {
    let ph = phantom();
    let vol = ph.sample(DIMS, SPACING, 1);
    let geom = ImageGeometry::covering(40, 36, vol.bounding_radius()).unwrap();
    let kernel = Kernel::exp_semicircle(6, 2.0);
    // Relightable and baked GCHS are the same function: they agree to the
    // kernel's error on the different term volumes (bound 1e-4).
    let sc = scene(ShadingModel::Gchs, 0.3);
    let (baked, _) = fvr(&vol, &sc, false, kernel, geom);
    let (relit, _) = fvr(&vol, &sc, true, kernel, geom);
    let e = rel(&relit, &baked);
    println!("GCHS relightable vs baked: {e:.2e} (bound 1e-4)");
    assert!(e < 1e-4, "{e:e}");
    // SH is linear in the lighting: two lights from different directions
    // render the sum of each alone, less the ambient part counted twice
    // (the unlit image): different per-frame weights, same volumes, so to
    // f32 rounding of the images (bound 1e-6).
    let set = TermSet::plan(&scene(ShadingModel::Sh { order: 2 }, 0.0), false).unwrap();
    let volumes = set.build_volumes(&vol, |_| {}).unwrap();
    let refs: Vec<&Volume> = volumes.iter().collect();
    let spec = Arc::new(SpectralVolume::<f64>::build(&refs, kernel, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let (la, lb) = (DVec3::new(-0.6, 0.5, 0.6), DVec3::new(0.7, 0.2, -0.4));
    let base = scene(ShadingModel::Sh { order: 2 }, 0.0);
    let with = |lights: Vec<Light>| {
        let mut sc = base.clone();
        sc.lights = lights;
        sc
    };
    let scenes = [
        with(vec![Light::new(la, 1.0).unwrap()]),
        with(vec![Light::new(lb, 0.6).unwrap()]),
        with(vec![Light::new(la, 1.0).unwrap(), Light::new(lb, 0.6).unwrap()]),
        with(Vec::new()),
    ];
    let mut images = Vec::new();
    for sc in &scenes {
        let mut w = vec![TermWeight::constant(0.0); set.terms().len()];
        set.weights(sc, &mut w).unwrap();
        let mut img = r.new_image();
        r.render_emission(&view(), &set.emission(sc, &w), &mut img).unwrap();
        images.push(img);
    }
    let sum: Vec<f32> = (0..images[0].data().len())
        .map(|p| images[0].data()[p] + images[1].data()[p] - images[3].data()[p])
        .collect();
    let e = relative_rmse(images[2].data(), &sum);
    let apart = relative_rmse(images[0].data(), images[1].data());
    println!("SH two lights vs the sum of each alone: {e:.1e} (bound 1e-6, f32 images; the two differ by {apart:.2})");
    assert!(e < 1e-6 && apart > 1e-2, "{e:e}, {apart:e}");
}

#[test]
fn flat_regions_and_awkward_lights_stay_finite() {
    // A constant volume (zero gradient everywhere), a volume with a flat
    // plateau around an exact extremum, a light parallel to the view.
    let constant = Volume::from_vec(DIMS, SPACING, vec![0.8; DIMS.iter().product()]).unwrap();
    let ph = phantom();
    let blobs = ph.sample(DIMS, SPACING, 1);
    let geom = ImageGeometry::covering(24, 24, constant.bounding_radius()).unwrap();
    for vol in [&constant, &blobs] {
        for model in [
            ShadingModel::Hemispherical,
            ShadingModel::Gchs,
            ShadingModel::Sh { order: 4 },
            ShadingModel::Diffuse,
        ] {
            for relight in [false, true] {
                let mut sc = scene(model, 0.5);
                sc.lights = vec![Light::new(-view().direction(), 1.0).unwrap()];
                let (img, _) = fvr(vol, &sc, relight, Kernel::exp_semicircle(4, 2.0), geom);
                assert!(img.iter().all(|v| v.is_finite()), "{model}: non-finite pixel");
            }
        }
    }
    // Constant volume: no gradient, so every model is ka x f x the
    // (depth-cued) chord through the volume's box. The Fourier path is
    // exactly zero here (the volume equals its border mean), so this checks
    // the background's chord integral against the ray caster's slab clip.
    for cue in [0.0, 0.5] {
        let sc = scene(ShadingModel::Gchs, cue);
        let (img, _) = fvr(&constant, &sc, true, Kernel::exp_semicircle(4, 2.0), geom);
        let exact = cued_chords(&geom, constant.half_extent(), constant.bounding_radius(), cue);
        let want: Vec<f64> = exact.iter().map(|c| 0.3 * 0.8 * c).collect();
        let e = rel(&img, &want);
        let lit = exact.iter().filter(|&&c| c > 0.0).count();
        println!("constant volume, GCHS, cue {cue}: vs ka f x chord (slab clip) {e:.1e} (bound 2.4e-7, two f32 ulps; {lit} of {} pixels hit the box)", exact.len());
        assert!(e < 2.4e-7 && lit > exact.len() / 4, "{e:e}, {lit}");
    }
}

/// Per pixel, the integral of the depth cue `1 - cue (t + r) / (2 r)` over
/// the ray's chord through the box `|x_a| <= h_a`
/// ([`fvr_core::geometry::box_interval`], the slab clip the ray caster
/// uses, not the renderer's run-wise chord): the cue is linear, so its
/// integral is the chord times its midpoint value.
fn cued_chords(geom: &ImageGeometry, h: [f64; 3], r: f64, cue: f64) -> Vec<f64> {
    let v = view();
    let d = v.direction();
    let mut out = Vec::with_capacity(geom.len());
    for row in 0..geom.height {
        for col in 0..geom.width {
            let (t0, t1) = fvr_core::geometry::box_interval(geom.pixel_center(&v, col, row), d, h);
            let len = (t1 - t0).max(0.0);
            let mid = 0.5 * (t0 + t1);
            out.push(if len > 0.0 {
                len * (1.0 - cue * (mid + r) / (2.0 * r))
            } else {
                0.0
            });
        }
    }
    out
}
