//! Frames at every SIMD level this CPU runs agree with the portable loops
//! to f32 rounding, for the shading models' term counts, the common
//! kernels and the depth cue.

use fvr_core::image::relative_rmse;
use fvr_core::kernel::KernelChoice;
use fvr_core::phantom::Phantom;
use fvr_core::pipeline::Fvr;
use fvr_core::plan::Precision;
use fvr_core::shading::{Light, Scene, ShadingModel};
use fvr_core::simd::SimdLevel;
use fvr_core::{DVec3, ImageGeometry, View};

/// Bound on the relative RMSE between levels: the stencil sums (up to
/// 216 products per term) add in another order and fuse multiply and add,
/// so each sample moves by a few f32 roundings (6e-8 each), and the
/// image's RMSE by about as much; 1e-6 leaves room for the worst sums of
/// the many-term models.
const BOUND: f64 = 1e-6;

#[test]
fn every_level_renders_the_portable_frame() {
    let ph = Phantom::blobs_with_sigmas([20.0, 19.0, 18.0], 5, 11, [2.0, 3.0]);
    let vol = ph.sample([40, 38, 36], [1.0, 1.1, 0.9], 1);
    let geom = ImageGeometry::covering(64, 56, vol.bounding_radius()).unwrap();
    let view = View::looking(DVec3::new(0.6, -0.7, -0.4)).unwrap();
    let light = Light::towards(0.4, 0.5, 1.0);
    let levels = SimdLevel::available();
    println!("levels on this CPU: {levels:?}");
    let cases: Vec<(&str, Scene, bool, Option<KernelChoice>)> = vec![
        ("plain", Scene::unshaded(1.0), false, Some(KernelChoice::Trilinear)),
        (
            "plain, depth cue",
            Scene::unshaded(1.0).depth_cue(0.5),
            false,
            Some(KernelChoice::KeysCubic),
        ),
        (
            "hemispherical",
            Scene::shaded(ShadingModel::Hemispherical).light(light),
            false,
            None,
        ),
        ("sh2 + cue", Scene::sh(2).light(light).depth_cue(0.25), false, None),
        (
            "sh2 floored",
            Scene::sh(2).light(light).noise_floor(0.01),
            false,
            Some(KernelChoice::Trilinear),
        ),
        (
            "sh4 + cue",
            Scene::sh(4).light(light).depth_cue(0.4),
            false,
            Some(KernelChoice::KeysCubic),
        ),
        ("gchs relightable", Scene::gchs().light(light), true, None),
    ];
    let mut worst = 0.0f64;
    for (name, scene, relightable, kernel) in cases {
        // A fixed kernel, or the plans for two tolerances (es4 and es6).
        let tolerances: &[Option<f64>] = if kernel.is_some() {
            &[None]
        } else {
            &[Some(2e-3), Some(1e-5)]
        };
        for &tolerance in tolerances {
            let mut fvr = Fvr::new(&vol)
                .scene(scene.clone())
                .relightable(relightable)
                .precision(Precision::F32);
            if let Some(k) = kernel {
                fvr = fvr.kernel(k);
            }
            if let Some(t) = tolerance {
                fvr = fvr.tolerance(t);
            }
            let prepared = fvr.prepare(|_| {}).unwrap();
            let mut renderer = prepared.renderer(geom).unwrap();
            renderer.set_simd(SimdLevel::Portable).unwrap();
            assert_eq!(renderer.simd(), SimdLevel::Portable);
            let portable = renderer.render(&view).unwrap();
            for &level in &levels[1..] {
                renderer.set_simd(level).unwrap();
                assert_eq!(renderer.simd(), level);
                let image = renderer.render(&view).unwrap();
                let e = relative_rmse(image.data(), portable.data());
                worst = worst.max(e);
                println!(
                    "{name}, {} sigma {}, {} terms, {level:?}: {e:.2e} from the portable frame",
                    prepared.plan().kernel.describe(),
                    prepared.plan().sigma,
                    prepared.terms().terms().len()
                );
                assert!(e <= BOUND, "{name} at {level:?}: {e:e} (bound {BOUND:e})");
                // Many terms with 2, 4 or 6 taps take the vector loops,
                // whose sums round differently; one term, and the other
                // widths, run the portable loops compiled for the level.
                let terms = prepared.terms().terms().len();
                let vector = terms > 1 && [2, 4, 6].contains(&prepared.plan().kernel.width());
                assert!(
                    e > 0.0 || !vector,
                    "{name} at {level:?}: bit-identical, so the vector loops did not run"
                );
            }
        }
    }
    println!("worst {worst:.2e} (bound {BOUND:e})");
}

#[test]
fn a_level_the_cpu_lacks_is_refused() {
    let ph = Phantom::blobs_with_sigmas([8.0, 8.0, 8.0], 2, 3, [2.0, 2.5]);
    let vol = ph.sample([16, 16, 16], [1.0; 3], 1);
    let prepared = Fvr::new(&vol).prepare(|_| {}).unwrap();
    let mut renderer = prepared
        .renderer(ImageGeometry::covering(16, 16, vol.bounding_radius()).unwrap())
        .unwrap();
    for level in SimdLevel::ALL {
        let r = renderer.set_simd(level);
        assert_eq!(r.is_ok(), level.is_available(), "{level:?}");
        if let Err(e) = r {
            let msg = e.to_string();
            assert!(msg.contains(level.name()) && msg.contains("portable"), "{msg}");
        }
    }
}
