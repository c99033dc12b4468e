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
use fvr_core::gradient::smoothed_gradient;
use fvr_core::image::relative_rmse;
use fvr_core::kernel::Kernel;
use fvr_core::phantom::Phantom;
use fvr_core::reference::project_emission_f64;
use fvr_core::renderer::{alias_free_pixel_size, Emission, Renderer, TermWeight};
use fvr_core::shading::{AutoNoiseFloor, Light, Scene, ShadingModel, TermSet};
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
        noise_floor: 0.0,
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
    // Relightable and baked GCHS are the same function per voxel: they
    // differ by the f32 rounding of their term volumes and by band 1,
    // sliced from the density's spectrum rather than from the voxels'
    // gradient (measured 7.2e-8; bound 3e-7).
    let sc = scene(ShadingModel::Gchs, 0.3);
    let (baked, _) = fvr(&vol, &sc, false, kernel, geom);
    let (relit, _) = fvr(&vol, &sc, true, kernel, geom);
    let e = rel(&relit, &baked);
    println!("GCHS relightable vs baked: {e:.2e} (bound 3e-7)");
    assert!(e < 3e-7, "relightable vs baked GCHS: relative RMSE {e:e} (bound 3e-7)");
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
fn relightable_gchs_terms_are_its_closed_form_per_voxel() {
    // kd I |g| ((1 + N.L)/2)^3 written out, against the weighted term
    // values (band 1 as the density's gradient weight dotted with g) for
    // random unit normals and lights, |g| from 1e-3 to 1e3; with a noise
    // floor t the 17 terms (the linear part as volumes) against
    // kd I (|g| - t)+ (...)^3. The error is relative to kd I |g|, the
    // response's scale (S runs from 0 to 1); bound 1e-12.
    let mut rng = Noise(0x6c68_7321);
    let unit = |rng: &mut Noise| DVec3::new(rng.gauss(), rng.gauss(), rng.gauss()).normalize();
    let no_baked = |_: DVec3| -> f64 { unreachable!("relightable GCHS bakes nothing") };
    let mut worst = [0.0f64; 2];
    for _ in 0..2000 {
        let (n, l) = (unit(&mut rng), unit(&mut rng));
        let intensity = 0.1 + 2.0 * rng.uniform();
        let kd = 0.1 + 5.0 * rng.uniform();
        let mag = 10f64.powf(6.0 * rng.uniform() - 3.0);
        let f = rng.gauss();
        for (k, floor) in [0.0, 0.3 * mag].into_iter().enumerate() {
            let sc = Scene {
                ambient: 0.0,
                diffuse: kd,
                lights: vec![Light::new(l, intensity).unwrap()],
                noise_floor: floor,
                ..Scene::gchs()
            };
            let set = TermSet::plan(&sc, true).unwrap();
            assert_eq!(set.terms().len(), [14, 17][k], "noise floor {floor}");
            let mut w = vec![TermWeight::constant(0.0); set.terms().len()];
            set.weights(&sc, &mut w).unwrap();
            // The volumes hold the floored gradient, as build_volumes makes them.
            let m = (mag - floor).max(0.0);
            let g = -m * n;
            let got: f64 = set
                .terms()
                .iter()
                .zip(&w)
                .map(|(t, w)| w.constant * t.value(f, g, &no_baked) + w.gradient.dot(g))
                .sum();
            let want = kd * intensity * m * ((1.0 + n.dot(l)) / 2.0).powi(3);
            worst[k] = worst[k].max((got - want).abs() / (kd * intensity * mag));
        }
    }
    println!(
        "relightable GCHS, weighted terms vs kd I |g| ((1 + N.L)/2)^3 per voxel: max relative error {:.1e} (14 terms), {:.1e} (17, noise floor) (bound 1e-12)",
        worst[0], worst[1]
    );
    assert!(worst[0] <= 1e-12 && worst[1] <= 1e-12, "{worst:?}");
}

#[test]
fn relightable_gchs_renders_the_former_eighteen_volumes() {
    // Before its SH bands, relightable GCHS held 18 volumes: f, |g|, the
    // six f_i f_j / |g| and the ten f_i f_j f_k / |g|^2, weighted
    // kd I/8 (|g| - 3 g.L + 3 (g.L)^2/|g| - (g.L)^3/|g|^2). Built here
    // from the library's smoothed gradient, rendered on the same spectrum
    // settings: the same function per voxel, so they agree to the f32
    // term volumes' rounding and to the part of band 1 (3/40 kd g.L) that
    // the former set held in its cubic volumes rather than through the
    // density's spectrum (measured 9.5e-9; bound 1e-7).
    let ph = phantom();
    let vol = ph.sample(DIMS, SPACING, 1);
    let geom = ImageGeometry::covering(40, 36, vol.bounding_radius()).unwrap();
    let kernel = Kernel::exp_semicircle(6, 2.0);
    let sc = scene(ShadingModel::Gchs, 0.3);
    let (relit, terms) = fvr(&vol, &sc, true, kernel, geom);
    assert_eq!(terms, 14);

    let pairs: Vec<[usize; 2]> = (0..3).flat_map(|i| (i..3).map(move |j| [i, j])).collect();
    let triples: Vec<[usize; 3]> = (0..3)
        .flat_map(|i| (i..3).flat_map(move |j| (j..3).map(move |k| [i, j, k])))
        .collect();
    assert_eq!((pairs.len(), triples.len()), (6, 10));
    let g = smoothed_gradient(&vol, sc.smoothing, |_| {}).unwrap();
    let mut values: Vec<Vec<f32>> = (0..18).map(|_| Vec::with_capacity(vol.len())).collect();
    for (idx, &f) in vol.as_slice().iter().enumerate() {
        let a = g.at_index(idx);
        let m = DVec3::from_array(a).length();
        let term = |x: f64| if m > 0.0 { x as f32 } else { 0.0 };
        values[0].push(f);
        values[1].push(m as f32);
        for (t, &[i, j]) in pairs.iter().enumerate() {
            values[2 + t].push(term(a[i] * a[j] / m));
        }
        for (t, &[i, j, k]) in triples.iter().enumerate() {
            values[8 + t].push(term(a[i] * a[j] / m * a[k] / m));
        }
    }
    let volumes: Vec<Volume> = values
        .into_iter()
        .map(|v| Volume::from_vec(vol.dims(), vol.spacing(), v).unwrap())
        .collect();
    // (g.L)^2 and (g.L)^3 summed over every ordered index tuple, each into
    // the volume of its sorted tuple.
    let mut w = vec![TermWeight::constant(0.0); 18];
    w[0].constant = sc.ambient;
    for light in &sc.lights {
        let c = sc.diffuse * light.intensity / 8.0;
        let d = light.direction.to_array();
        w[1].constant += c;
        w[0].gradient -= 3.0 * c * light.direction;
        for i in 0..3 {
            for j in 0..3 {
                let mut p = [i, j];
                p.sort();
                let t = pairs.iter().position(|&q| q == p).unwrap();
                w[2 + t].constant += 3.0 * c * d[i] * d[j];
                for k in 0..3 {
                    let mut q = [i, j, k];
                    q.sort();
                    let t = triples.iter().position(|&r| r == q).unwrap();
                    w[8 + t].constant -= c * d[i] * d[j] * d[k];
                }
            }
        }
    }
    let refs: Vec<&Volume> = volumes.iter().collect();
    let spec = Arc::new(SpectralVolume::<f64>::build(&refs, kernel, 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut img = r.new_image();
    let emission = Emission {
        weights: &w,
        gradient_smoothing: sc.smoothing,
        depth_cue: sc.depth_cue,
    };
    r.render_emission(&view(), &emission, &mut img).unwrap();
    let former: Vec<f64> = img.data().iter().map(|&v| v as f64).collect();
    let e = rel(&relit, &former);
    println!("GCHS relightable, 14 volumes vs the former 18: {e:.2e} (bound 1e-7)");
    assert!(e <= 1e-7, "14 vs 18 volumes: relative RMSE {e:e} (bound 1e-7)");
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
    // exactly zero here (the volume equals its border median), so this checks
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

#[test]
fn the_noise_floor_matches_its_spatial_reference() {
    // With a floor t every model shades `(|g| - t)+` (the normal kept);
    // the reference floors the analytic gradient, FVR builds its terms
    // (the linear ones too) from the floored spectral gradient. The floor
    // is a tenth of the blobs' median |g| inside them, so it changes the
    // image by far more than the bound (5.6e-2 to 8.3e-2, checked > 3e-2).
    // Bound 1e-3 as above (measured 3.7e-4 to 6.3e-4); the soft
    // threshold's kink at |g| = t is sampling loss like N.L's (at a
    // quarter of the median, hemispherical reaches 1.03e-3).
    let ph = phantom();
    let vol = ph.sample(DIMS, SPACING, 1);
    let geom = fine_geometry(&vol);
    let kernel = Kernel::exp_semicircle(8, 2.0);
    let smoothed = ph.smoothed_blobs(SMOOTH).expect("blobs only");
    let mut inside: Vec<f64> = (0..vol.len())
        .filter(|&i| vol.as_slice()[i] > 0.1)
        .map(|i| {
            let [nx, ny, _] = vol.dims();
            let p = vol.world_position((i % nx) as f64, ((i / nx) % ny) as f64, (i / (nx * ny)) as f64);
            smoothed.gradient(DVec3::from_array(p)).expect("blobs only").length()
        })
        .collect();
    inside.sort_by(f64::total_cmp);
    let t = 0.1 * inside[inside.len() / 2];
    for (model, relight, cue) in [
        (ShadingModel::Hemispherical, false, 0.0),
        (ShadingModel::Gchs, true, 0.0),
        (ShadingModel::Gchs, false, 0.6),
        (ShadingModel::Sh { order: 2 }, false, 0.0),
        (ShadingModel::Sh { order: 4 }, false, 0.6),
    ] {
        let plain = scene(model, cue);
        let sc = plain.clone().noise_floor(t);
        let want = reference(&ph, &sc, &geom, &vol);
        let unfloored = reference(&ph, &plain, &geom, &vol);
        let (got, terms) = fvr(&vol, &sc, relight, kernel, geom);
        let (e, change) = (rel(&got, &want), rel(&unfloored, &want));
        let how = if relight { " relightable" } else { "" };
        println!(
            "{model}{how}, cue {cue}, noise floor {t:.4}: {terms} terms, vs spatial reference {e:.2e} (bound 1e-3; the floor changes the image by {change:.2e})"
        );
        assert!(e.is_finite() && e <= 1e-3, "{model}{how} cue {cue}: {e:e}");
        assert!(change > 0.03, "{model}: the floor must matter here, {change:e}");
    }
}

/// Gaussian noise from SplitMix64 and Box-Muller, reproducible from `seed`.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f64 {
        let (u, v) = (1.0 - self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

#[test]
fn the_noise_floor_estimate_rests_on_white_noise_in_closed_form() {
    // A box of white Gaussian noise, std 2 around 10, unit voxels. The
    // border's median absolute deviation x 1.4826 estimates the std
    // (bound 3 %: ~23k border voxels give about 1 % std error). The
    // smoothed gradient of white noise has per-axis variance
    // sigma^2 int (2 pi w_x)^2 exp(-4 pi^2 s^2 |w|^2) d^3w
    // = sigma^2 / (2 s^2) (4 pi s^2)^(-3/2) (the Nyquist box's tails are
    // 1e-5 at s = 1.5), and its magnitude is Maxwell-distributed with median
    // 1.5382 x that std: away from the faces (4 s, where zero padding
    // halves the normal component's variance) the measured median must
    // agree within 2 %. The floor, 3 medians, then sits at 4.6 std.
    let (n, sigma, s) = (64usize, 2.0, 1.5);
    let mut noise = Noise(7);
    let v = Volume::from_vec(
        [n; 3],
        [1.0; 3],
        (0..n * n * n).map(|_| (10.0 + sigma * noise.gauss()) as f32).collect(),
    )
    .unwrap();
    let (level, dev) = AutoNoiseFloor::background_noise(&v);
    println!("white noise: background {level:.4} (10), noise {dev:.4} (std {sigma}, bound 3 %)");
    assert!(
        (level - 10.0).abs() < 0.05 && (dev / sigma - 1.0).abs() < 0.03,
        "{level} {dev}"
    );
    let g = smoothed_gradient(&v, s, |_| {}).unwrap();
    let per_axis = sigma * (1.0 / (2.0 * s * s) * (4.0 * std::f64::consts::PI * s * s).powf(-1.5)).sqrt();
    let margin = (4.0 * s).ceil() as usize;
    let mut mags = Vec::new();
    for k in margin..n - margin {
        for j in margin..n - margin {
            for i in margin..n - margin {
                mags.push(DVec3::from_array(g.at_index((k * n + j) * n + i)).length());
            }
        }
    }
    mags.sort_by(f64::total_cmp);
    let median = mags[mags.len() / 2];
    let want = 1.5382 * per_axis;
    println!("white noise: interior median |grad_s f| {median:.5}, closed form {want:.5} (bound 2 %)");
    assert!((median / want - 1.0).abs() < 0.02, "{median} vs {want}");
    // The estimate over every background voxel (the faces included).
    let floor = AutoNoiseFloor::of(&v, &g);
    println!("white noise: {floor}");
    assert!(floor.voxels > n * n * n * 99 / 100, "{}", floor.voxels);
    assert!(
        (floor.threshold / (3.0 * want) - 1.0).abs() < 0.1,
        "{}",
        floor.threshold
    );
    // A background of one value (a mask, a phantom) has no noise: no floor.
    let ph = phantom().sample(DIMS, SPACING, 1);
    let masked = AutoNoiseFloor::of(&ph, &smoothed_gradient(&ph, s, |_| {}).unwrap());
    println!("blobs: {masked}");
    assert_eq!(masked.threshold, 0.0);
}

#[test]
fn the_noise_floor_keeps_the_air_in_the_box_dark() {
    // Spheres in air with white noise (std 2 % of the spheres' contrast):
    // shaded without a floor, |grad_s f| of the noise lights the whole box
    // (the diffuse emission is positive wherever the gradient is); with
    // the automatic floor the air pixels inside the box's projection,
    // those at least 4 pixels from where the plain image reaches 1 % of its
    // peak, average at most 0.1 % of the shaded image's peak. SH order 2,
    // kd auto, the default light, ambient 0.3: the front ends' default.
    let n = 64;
    let (_, clean) = fvr_core::phantom::build(fvr_core::phantom::PhantomKind::Spheres, [n; 3], [1.0; 3]);
    let (lo, hi) = clean.value_range();
    let mut noise = Noise(11);
    let noisy: Vec<f32> = clean
        .as_slice()
        .iter()
        .map(|&x| x + (0.02 * (hi - lo) as f64 * noise.gauss()) as f32)
        .collect();
    let vol = Volume::from_vec(clean.dims(), clean.spacing(), noisy).unwrap();
    let v = fvr_core::defaults::view();
    let geom = ImageGeometry::covering(96, 96, vol.bounding_radius()).unwrap();
    let scene = Scene::sh(2).light(fvr_core::defaults::light(&v));
    let render = |scene: Scene, floor: bool| {
        let prepared = fvr_core::Fvr::new(&vol)
            .scene(scene)
            .auto_diffuse(true)
            .auto_noise_floor(floor)
            .prepare(|_| {})
            .unwrap();
        let mut r = prepared.renderer(geom).unwrap();
        (
            r.render(&v).unwrap(),
            prepared.report().noise_floor,
            prepared.terms().describe(),
        )
    };
    let (plain, ..) = render(Scene::unshaded(1.0), false);
    let (floored, floor, terms) = render(scene.clone(), true);
    let (raw, none, raw_terms) = render(scene, false);
    let floor = floor.expect("measured");
    assert!(none.is_none() && floor.threshold > 0.0, "{floor}");
    let (w, h) = (geom.width, geom.height);
    let peak_plain = plain.data().iter().fold(0.0f32, |m, &x| m.max(x));
    let object: Vec<bool> = plain.data().iter().map(|&x| x >= 0.01 * peak_plain).collect();
    let near = |r: usize, c: usize| {
        (r.saturating_sub(4)..=(r + 4).min(h - 1))
            .any(|rr| (c.saturating_sub(4)..=(c + 4).min(w - 1)).any(|cc| object[rr * w + cc]))
    };
    let half = vol.half_extent();
    let air: Vec<usize> = (0..h * w)
        .filter(|&i| {
            let (r, c) = (i / w, i % w);
            fvr_core::geometry::box_chord(geom.pixel_center(&v, c, r), v.direction(), half) > 0.0 && !near(r, c)
        })
        .collect();
    assert!(air.len() > 500, "{} air pixels", air.len());
    let share = |img: &fvr_core::Image| {
        let peak = img.data().iter().fold(0.0f64, |m, &x| m.max(x as f64));
        air.iter().map(|&i| img.data()[i] as f64).sum::<f64>() / air.len() as f64 / peak
    };
    let (with, without) = (share(&floored), share(&raw));
    println!(
        "noisy spheres: noise floor {floor}; {terms} against {raw_terms}; in-box air ({} pixels) {:.3} % of the peak with the floor (bound 0.1 %), {:.3} % without",
        air.len(),
        100.0 * with,
        100.0 * without
    );
    assert!(with.abs() <= 1e-3, "{with:e}");
    assert!(without > 10.0 * with.abs().max(1e-4), "{without:e}");
}
