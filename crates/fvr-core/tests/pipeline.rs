//! The entry point (`fvr_core::pipeline`): a prepared scene's frames
//! against the closed form, the precision the plan picks, relighting, the
//! cache, and the errors a caller meets.

use crate::common;

use fvr_core::cache::SpectralCache;
use fvr_core::image::relative_rmse;
use fvr_core::phantom::Phantom;
use fvr_core::pipeline::{BatchLighting, CacheOutcome, Fvr, Spectrum};
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::shading::{Light, Scene};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, Error, ImageGeometry, View};

/// Wide blobs (std 3 to 3.5 voxels, 6.5 std from every face): their
/// spectra fall below 1e-11 before the window's pass band ends (0.64 of the
/// volume's Nyquist frequency, and of the image's for pixels up to 0.9
/// voxels), so the frame's target is the plain line integral, known in
/// closed form.
fn wide_blobs() -> (Phantom, fvr_core::Volume) {
    let ph = Phantom::blobs_with_sigmas([23.5, 23.0, 23.0], 4, 7, [3.0, 3.5]);
    let vol = ph.sample([47, 46, 46], [1.0; 3], 1);
    (ph, vol)
}

fn view() -> View {
    View::looking(DVec3::new(0.6, -0.7, -0.4)).unwrap()
}

#[test]
fn frames_meet_the_tolerance_in_the_planned_precision() {
    let (ph, vol) = wide_blobs();
    let geom = ImageGeometry::covering(96, 96, vol.bounding_radius()).unwrap();
    assert!(geom.pixel_size < 0.9);
    let exact = ph.project(&view(), &geom);
    // Bound: the tolerance asked for. At 1e-8 the planner leaves f32.
    for (tol, f64_plan) in [(2e-3, false), (1e-5, false), (1e-8, true)] {
        let prepared = Fvr::new(&vol).tolerance(tol).prepare(|_| {}).unwrap();
        assert_eq!(matches!(prepared.spectrum(), Spectrum::F64(_)), f64_plan, "{tol:e}");
        let mut renderer = prepared.renderer(geom).unwrap();
        let image = renderer.render(&view()).unwrap();
        let e = relative_rmse(image.data(), exact.data());
        println!(
            "tolerance {tol:.0e}: {} sigma {} {}: {e:.2e} against the closed form (bound {tol:.0e})",
            prepared.plan().kernel.describe(),
            prepared.plan().sigma,
            prepared.plan().precision
        );
        // The f64 plan's image is f32 pixels: they round to 6e-8.
        assert!(e <= tol.max(1.2e-7), "{e:e}");
    }
}

#[test]
fn the_entry_point_renders_what_the_parts_render() {
    // The prepared scene's frame against the same plan assembled by hand:
    // the same numbers, bit for bit.
    let (_, vol) = wide_blobs();
    let geom = ImageGeometry::covering(40, 36, vol.bounding_radius()).unwrap();
    let prepared = Fvr::new(&vol).prepare(|_| {}).unwrap();
    let plan = *prepared.plan();
    let spec = SpectralVolume::<f32>::build(&[&vol], plan.kernel, plan.sigma, |_| {})
        .unwrap()
        .with_band_tolerance(plan.band_error());
    let mut by_hand = Renderer::new(std::sync::Arc::new(spec), geom);
    let mut want = by_hand.new_image();
    by_hand
        .render(&view(), &[TermWeight::constant(1.0)], &mut want)
        .unwrap();
    let got = prepared.renderer(geom).unwrap().render(&view()).unwrap();
    assert_eq!(got.data(), want.data());
}

#[test]
fn relighting_equals_preparing_for_the_new_light() {
    let (_, vol) = wide_blobs();
    let geom = ImageGeometry::covering(32, 32, vol.bounding_radius()).unwrap();
    let first = Scene::sh(2).light(Light::towards(1.0, 1.0, 1.0)).depth_cue(0.25);
    let second = Scene::sh(2).light(Light::towards(-1.0, 0.2, 0.5)).depth_cue(0.25);
    let prepared = Fvr::new(&vol).scene(first.clone()).prepare(|_| {}).unwrap();
    let mut renderer = prepared.renderer(geom).unwrap();
    let lit_first = renderer.render(&view()).unwrap();
    renderer.set_scene(second.clone()).unwrap();
    let relit = renderer.render(&view()).unwrap();
    let fresh = Fvr::new(&vol).scene(second).prepare(|_| {}).unwrap();
    let direct = fresh.renderer(geom).unwrap().render(&view()).unwrap();
    // The same spectrum and weights: the same numbers, bit for bit.
    assert_eq!(relit.data(), direct.data());
    let apart = relative_rmse(lit_first.data(), direct.data());
    println!("relit equals prepared for the new light; the two lights' images differ by {apart:.2}");
    assert!(apart > 1e-2, "{apart:e}");
    // A scene the term volumes do not serve is refused and changes nothing.
    let err = renderer
        .set_scene(Scene::gchs().light(Light::towards(0.0, 0.0, 1.0)))
        .unwrap_err();
    assert!(matches!(err, Error::Shading(_)), "{err}");
    let again = renderer.render(&view()).unwrap();
    assert_eq!(again.data(), relit.data());
}

#[test]
fn the_cache_serves_the_second_preparation() {
    let (_, vol) = wide_blobs();
    let dir = common::temp_dir("pipeline", "cache");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let geom = ImageGeometry::covering(32, 32, vol.bounding_radius()).unwrap();
    let scene = Scene::gchs().light(Light::towards(0.3, 0.4, 1.0));
    let mut steps = Vec::new();
    let built = Fvr::new(&vol)
        .scene(scene.clone())
        .cache(cache.clone())
        .prepare(|p| steps.push(p.step))
        .unwrap();
    assert!(
        matches!(built.report().cache, CacheOutcome::Stored { .. }),
        "{:?}",
        built.report()
    );
    assert!(steps
        .iter()
        .any(|s| matches!(s, fvr_core::pipeline::Step::Spectrum { .. })));
    let read = Fvr::new(&vol).scene(scene).cache(cache).prepare(|_| {}).unwrap();
    let CacheOutcome::Hit { bytes, .. } = read.report().cache else {
        panic!("{:?}", read.report())
    };
    assert!(bytes > 0);
    let a = built.renderer(geom).unwrap().render(&view()).unwrap();
    let b = read.renderer(geom).unwrap().render(&view()).unwrap();
    assert_eq!(a.data(), b.data());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cache_entry_written_in_the_background_is_complete_when_waited_for_or_dropped() {
    let (_, vol) = wide_blobs();
    let dir = common::temp_dir("pipeline", "background-store");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let geom = ImageGeometry::covering(32, 32, vol.bounding_radius()).unwrap();
    let scene = Scene::sh(2).light(Light::towards(0.3, 0.4, 1.0));
    let prepare = |background: bool| {
        Fvr::new(&vol)
            .scene(scene.clone())
            .cache(cache.clone())
            .store_in_background(background)
            .prepare(|_| {})
            .unwrap()
    };
    // Waited for: the report says the write is under way, then what it did.
    let mut built = prepare(true);
    let CacheOutcome::Storing { path } = built.report().cache.clone() else {
        panic!("{:?}", built.report())
    };
    let image = built.renderer(geom).unwrap().render(&view()).unwrap();
    // A later preparation reads the entry and renders the same image.
    let read_back_renders = |image: &fvr_core::Image| {
        let read = prepare(false);
        let outcome = &read.report().cache;
        assert!(matches!(outcome, CacheOutcome::Hit { .. }), "{outcome:?}");
        assert_eq!(
            read.renderer(geom).unwrap().render(&view()).unwrap().data(),
            image.data()
        );
    };
    let CacheOutcome::Stored {
        path: stored, bytes, ..
    } = built.finish_cache().cache.clone()
    else {
        panic!("{:?}", built.report())
    };
    assert_eq!(stored, path);
    assert_eq!(std::fs::metadata(&path).unwrap().len(), bytes);
    assert!(built.report().cache_write > std::time::Duration::ZERO);
    // Waiting again changes nothing.
    assert!(matches!(built.finish_cache().cache, CacheOutcome::Stored { .. }));
    read_back_renders(&image);
    // Dropped unwaited (a clone held meanwhile): the last drop waits, so
    // the entry is whole when the scene is gone.
    std::fs::remove_file(&path).unwrap();
    let built = prepare(true);
    let clone = built.clone();
    drop(built);
    drop(clone);
    read_back_renders(&image);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_batch_renders_what_one_renderer_renders_view_by_view() {
    let (_, vol) = wide_blobs();
    let geom = ImageGeometry::new(24, 20, 1.9).unwrap();
    let views: Vec<View> = (0..7)
        .map(|i| {
            let a = 0.9 * i as f64;
            View::looking(DVec3::new(a.cos(), a.sin(), 0.3 - 0.1 * i as f64)).unwrap()
        })
        .collect();
    let per = 24 * 20;
    let scene = Scene::sh(2).light(Light::towards(0.3, 0.4, 1.0)).depth_cue(0.2);
    let prepared = Fvr::new(&vol).scene(scene.clone()).prepare(|_| {}).unwrap();
    for lighting in [BatchLighting::Scene, BatchLighting::FollowView] {
        let mut stack = vec![f32::NAN; views.len() * per];
        let counted = std::sync::atomic::AtomicUsize::new(0);
        prepared
            .render_many(geom, &views, lighting, &mut stack, |n| {
                counted.fetch_max(n, std::sync::atomic::Ordering::Relaxed);
            })
            .unwrap();
        assert_eq!(counted.into_inner(), views.len());
        // One renderer, view after view, lit as the batch says.
        let mut one = prepared.renderer(geom).unwrap();
        let mut worst = 0.0f64;
        for (view, slot) in views.iter().zip(stack.chunks(per)) {
            if lighting == BatchLighting::FollowView {
                let lit = Scene {
                    lights: vec![fvr_core::defaults::light(view)],
                    ..scene.clone()
                };
                one.set_scene(lit).unwrap();
            }
            let image = one.render(view).unwrap();
            worst = worst.max(relative_rmse(slot, image.data()));
        }
        println!("{lighting:?}: batch against one renderer, worst relative RMSE {worst:e} (bound 1e-6)");
        assert!(worst <= 1e-6, "{worst:e}");
    }
    // The images differ by view (the stack is not one image repeated).
    let mut stack = vec![0.0f32; views.len() * per];
    prepared
        .render_many(geom, &views, BatchLighting::Scene, &mut stack, |_| {})
        .unwrap();
    assert!(relative_rmse(&stack[..per], &stack[per..2 * per]) > 1e-2);
    // A wrong-sized output and a light the term volumes cannot follow are refused.
    let err = prepared
        .render_many(geom, &views, BatchLighting::Scene, &mut stack[1..], |_| {})
        .unwrap_err();
    assert!(err.to_string().contains("7 views of 24x20"), "{err}");
    let baked = Fvr::new(&vol)
        .scene(Scene::gchs().light(Light::towards(0.3, 0.4, 1.0)))
        .prepare(|_| {})
        .unwrap();
    let err = baked
        .render_many(geom, &views, BatchLighting::FollowView, &mut stack, |_| {})
        .unwrap_err();
    assert!(matches!(err, Error::Shading(_)), "{err}");
    // No views: nothing to do.
    prepared
        .render_many(geom, &[], BatchLighting::Scene, &mut [], |_| {})
        .unwrap();
}

#[test]
fn bad_parameters_are_errors_that_name_them() {
    let (_, vol) = wide_blobs();
    let err = Fvr::new(&vol).tolerance(2.0).prepare(|_| {}).unwrap_err();
    assert!(
        matches!(err, Error::Plan(_)) && err.to_string().contains("tolerance 2"),
        "{err}"
    );
    let err = Fvr::new(&vol).oversampling(9.0).prepare(|_| {}).unwrap_err();
    assert!(err.to_string().contains("oversampling factor 9"), "{err}");
    let err = Fvr::new(&vol)
        .scene(Scene::sh(2).light(Light::towards(0.0, 0.0, 0.0)))
        .prepare(|_| {})
        .unwrap_err();
    assert!(matches!(err, Error::Shading(_)), "{err}");
    let err = Fvr::new(&vol).scene(Scene::sh(3)).prepare(|_| {}).unwrap_err();
    assert!(
        matches!(err, Error::Shading(_)) && err.to_string().contains('3'),
        "{err}"
    );
    // No flag names in the library's messages.
    for e in [
        Fvr::new(&vol).tolerance(2.0).prepare(|_| {}).unwrap_err(),
        Fvr::new(&vol).memory_limit(1024).prepare(|_| {}).unwrap_err(),
    ] {
        assert!(!e.to_string().contains("--"), "{e}");
    }
}

#[test]
fn views_a_hair_off_an_axis_render_like_their_neighbours() {
    // Slice steps of 1e-19 along an axis put the in-box row bounds at the
    // ends of i64; the frame must stay continuous in the view there. A
    // sharp volume, so the window's volume factor matters at the box edges.
    let (_, vol) = fvr_core::phantom::build(fvr_core::phantom::PhantomKind::Spheres, [24; 3], [1.0; 3]);
    let geom = ImageGeometry::covering(32, 32, vol.bounding_radius()).unwrap();
    let prepared = Fvr::new(&vol).prepare(|_| {}).unwrap();
    let mut renderer = prepared.renderer(geom).unwrap();
    let mut at = |z: f64| {
        renderer
            .render(&View::new(DVec3::new(1.0, 0.0, z), DVec3::Z).unwrap())
            .unwrap()
    };
    let (hair, near, axis) = (at(1e-19), at(1e-9), at(0.0));
    // Bound: the plan's error (the views differ by 1e-9 radians). Measured
    // at the default plan: 1.6e-5 between 1e-19 and 1e-9 off the axis, and
    // 1.1e-5 for the exact axis view; it falls with the tolerance (2e-8 at
    // 1e-5, 6e-12 at 1e-7), so it comes from a tolerance-sized part of the
    // frame (not the kernel table's symmetry: its weights mirror to 3e-16).
    // Not yet traced further.
    let bound = prepared.plan().predicted_error;
    let e = relative_rmse(hair.data(), near.data());
    let on_axis = relative_rmse(axis.data(), near.data());
    println!(
        "view 1e-19 off the x axis vs 1e-9 off: {e:.1e}; the axis view vs 1e-9 off: {on_axis:.1e} (bound {bound:.1e})"
    );
    assert!(hair.data().iter().all(|v| v.is_finite()));
    assert!(e < bound && on_axis < bound, "{e:e} {on_axis:e}");
}

#[test]
fn an_automatic_noise_floor_plans_its_volumes_only_for_a_noisy_background() {
    // Blobs have a background of one value: the floor measures 0 and SH
    // order 2 keeps its 7 volumes. The same blobs plus a uniform dither on
    // every voxel (from a multiplicative hash, +-1e-3, the blobs' peaks
    // 0.5 to 1) have a noisy border: the plan made before the floor is
    // measured counts its three linear volumes, and so does the prepared
    // set, whose floor is positive and reported.
    let (_, clean) = wide_blobs();
    let scene = Scene::sh(2).light(Light::towards(1.0, 1.0, 1.0));
    let fvr = Fvr::new(&clean).scene(scene.clone()).auto_noise_floor(true);
    assert_eq!(fvr.plan().unwrap().0.terms().len(), 7);
    let p = fvr.prepare(|_| {}).unwrap();
    let floor = p.report().noise_floor.expect("measured");
    assert_eq!(
        (floor.threshold, p.scene().noise_floor, p.terms().terms().len()),
        (0.0, 0.0, 7),
        "{floor}"
    );

    let dither = |i: usize| {
        let h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
        (h as f64 / (1u64 << 24) as f64 - 0.5) * 2e-3
    };
    let noisy = fvr_core::Volume::from_vec(
        clean.dims(),
        clean.spacing(),
        clean
            .as_slice()
            .iter()
            .enumerate()
            .map(|(i, &v)| v + dither(i) as f32)
            .collect(),
    )
    .unwrap();
    let fvr = Fvr::new(&noisy).scene(scene).auto_noise_floor(true);
    assert_eq!(fvr.plan().unwrap().0.terms().len(), 10);
    let p = fvr.prepare(|_| {}).unwrap();
    let floor = p.report().noise_floor.expect("measured");
    assert!(
        floor.threshold > 0.0 && p.scene().noise_floor == floor.threshold,
        "{floor}"
    );
    assert_eq!(p.terms().terms().len(), 10, "{}", p.terms().describe());
    assert_eq!(p.terms().noise_floor(), floor.threshold);
}
