//! The cropped spectrum: keeping only the band an image shows changes no
//! value inside the band and no pixel of a frame at that pixel size.

use std::sync::Arc;

use fvr_core::kernel::Kernel;
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::plan::{Crop, PlanError, PlanRequest, RenderPlan};
use fvr_core::renderer::{Emission, Renderer, TermWeight};
use fvr_core::spectrum::{image_band, SpectralVolume, SpectrumShape};
use fvr_core::volume::PlaneSource;
use fvr_core::{DVec3, Image, ImageGeometry, Real, View};

/// A volume with unequal sides and spacings, so each axis is checked on its own.
fn volume() -> fvr_core::Volume {
    phantom::build(PhantomKind::Blobs, [48, 40, 36], [1.0, 0.8, 1.2]).1
}

fn rel_rmse(a: &Image, b: &Image) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (&x, &y) in a.data().iter().zip(b.data()) {
        num += (x as f64 - y as f64).powi(2);
        den += (y as f64).powi(2);
    }
    (num / den).sqrt()
}

/// Fixed, well-spread view directions (not axis-aligned).
fn views() -> Vec<View> {
    [
        [1.0, -0.5, -0.3],
        [0.2, 0.9, -0.4],
        [-0.7, 0.1, 0.7],
        [0.3, 0.3, 0.9],
        [0.577, -0.577, 0.577],
        [0.0, 0.0, 1.0],
    ]
    .into_iter()
    .map(|d| View::looking(DVec3::from_array(d)).unwrap())
    .collect()
}

fn spectra<T: Real>(kernel: Kernel, pixel: f64) -> (SpectralVolume<T>, SpectralVolume<T>) {
    let v = volume();
    let sigma = 2.0;
    let full = SpectralVolume::<T>::build(&[&v], kernel, sigma, |_| {}).unwrap();
    let band = image_band(full.shape().grid, v.spacing(), pixel);
    let sources: [&dyn PlaneSource; 1] = [&v];
    let cropped = SpectralVolume::<T>::build_band(&sources, kernel, sigma, band, |_| {}).unwrap();
    (full, cropped)
}

#[test]
fn cropped_values_equal_the_full_spectrum_in_the_band() {
    let kernel = Kernel::exp_semicircle(6, 2.0);
    let pixel = 3.0;
    let (full, cropped) = spectra::<f32>(kernel, pixel);
    let s = *cropped.shape();
    println!(
        "grid {:?}, band {:?} of {:?}; stored {:?} vs {:?}: {:.1} % of the bytes",
        s.grid,
        s.band,
        full.shape().band,
        s.stored,
        full.shape().stored,
        100.0 * cropped.bytes() as f64 / full.bytes() as f64
    );
    assert!((0..3).all(|a| s.is_cropped(a)), "every axis is cropped: {s:?}");
    let h = s.halo as i64;
    let mut max_diff = 0.0f64;
    let mut max_value = 0.0f64;
    for qz in -(s.band[2] as i64 + h)..=(s.band[2] as i64 + h) {
        for qy in -(s.band[1] as i64 + h)..=(s.band[1] as i64 + h) {
            for qx in -h..=(s.band[0] as i64 + h) {
                let a = cropped.stored_value([qx, qy, qz], 0);
                let b = full.stored_value([qx, qy, qz], 0);
                max_diff = max_diff.max((a - b).norm() as f64);
                max_value = max_value.max(b.norm() as f64);
            }
        }
    }
    println!("max |cropped - full| over the stored band: {max_diff:e} (max |value| {max_value:e})");
    // The same FFTs of the same rows: equal to f32 rounding, bound 1e-6 of the peak.
    assert!(max_diff <= 1e-6 * max_value, "{max_diff:e}");
    assert_eq!(cropped.terms(), full.terms());
}

#[test]
fn frames_at_the_band_pixel_size_are_unchanged() {
    for (kernel, pixel) in [
        (Kernel::exp_semicircle(4, 2.0), 3.0),
        (Kernel::exp_semicircle(6, 2.0), 2.2),
        (Kernel::Trilinear, 4.5),
    ] {
        let (full, cropped) = spectra::<f64>(kernel, pixel);
        let radius = volume().bounding_radius();
        let side = (2.0 * radius / pixel).ceil() as usize;
        let geom = ImageGeometry::new(side, side - 3, pixel).unwrap();
        let mut a = Renderer::new(Arc::new(full), geom);
        let mut b = Renderer::new(Arc::new(cropped), geom);
        let (mut ia, mut ib) = (a.new_image(), b.new_image());
        let w = [TermWeight::constant(1.0)];
        let mut worst = 0.0f64;
        for view in views() {
            for cue in [0.0, 0.6] {
                let e = Emission {
                    depth_cue: cue,
                    ..Emission::new(&w)
                };
                a.render_emission(&view, &e, &mut ia).unwrap();
                b.render_emission(&view, &e, &mut ib).unwrap();
                worst = worst.max(rel_rmse(&ib, &ia));
            }
        }
        println!(
            "{} at pixel {pixel}: worst relative RMSE cropped vs full {worst:e}",
            kernel.describe()
        );
        // The slicer reads no sample outside the band: equal to f64 rounding.
        assert!(worst <= 1e-12, "{worst:e}");
        // Coarser pixels read a subset of the band: also unchanged.
        let coarse = ImageGeometry::new(side / 2, side / 2, 2.0 * pixel).unwrap();
        a.set_geometry(coarse);
        b.set_geometry(coarse);
        let (mut ia, mut ib) = (a.new_image(), b.new_image());
        a.render(&views()[0], &w, &mut ia).unwrap();
        b.render(&views()[0], &w, &mut ib).unwrap();
        let e = rel_rmse(&ib, &ia);
        assert!(e <= 1e-12, "coarser pixels: {e:e}");
    }
}

#[test]
fn finer_pixels_than_the_band_lose_detail() {
    // The guard that the band matters: at a third of the pixel size the
    // image needs frequencies the cropped spectrum does not hold.
    let pixel = 3.0;
    let (full, cropped) = spectra::<f64>(Kernel::exp_semicircle(6, 2.0), pixel);
    let geom = ImageGeometry::covering(96, 96, volume().bounding_radius()).unwrap();
    assert!(geom.pixel_size < pixel / 2.0);
    let mut a = Renderer::new(Arc::new(full), geom);
    let mut b = Renderer::new(Arc::new(cropped), geom);
    let (mut ia, mut ib) = (a.new_image(), b.new_image());
    let w = [TermWeight::constant(1.0)];
    a.render(&views()[0], &w, &mut ia).unwrap();
    b.render(&views()[0], &w, &mut ib).unwrap();
    let e = rel_rmse(&ib, &ia);
    println!(
        "pixel {:.2} from a band for pixel {pixel}: relative RMSE {e:e}",
        geom.pixel_size
    );
    assert!(e > 1e-4, "{e:e}");
}

#[test]
fn the_plan_crops_when_the_full_spectrum_exceeds_the_budget() {
    // 512^3 for a 256^2 image covering it: the full spectrum at sigma 2 is
    // about 4.4 GB, the band the image shows about a fourteenth of it.
    let dims = [512; 3];
    let spacing = [1.0; 3];
    let radius = (3.0f64).sqrt() * 256.0;
    let pixel = 2.0 * radius / 256.0;
    let limit = 1u64 << 30;
    let full = RenderPlan::choose(
        dims,
        1,
        &PlanRequest {
            memory_limit: limit,
            oversampling: Some(2.0),
            ..Default::default()
        },
    );
    assert!(matches!(full, Err(PlanError::TooLarge { .. })), "{full:?}");
    let crop = Crop {
        pixel_size: pixel,
        spacing,
        always: false,
    };
    let plan = RenderPlan::choose(
        dims,
        1,
        &PlanRequest {
            memory_limit: limit,
            oversampling: Some(2.0),
            crop: Some(crop),
            ..Default::default()
        },
    )
    .unwrap();
    let whole = SpectrumShape::new(dims, 2.0, plan.kernel.width(), 1).bytes(4);
    println!(
        "band {:?}: {} MiB (+ {} MiB working) instead of {} MiB",
        plan.shape.band,
        plan.spectrum_bytes() >> 20,
        plan.working_bytes(dims) >> 20,
        whole >> 20
    );
    assert!(plan.is_cropped() && plan.spectrum_bytes() <= limit);
    assert!(plan.spectrum_bytes() * 8 < whole);
    // Within the budget the whole spectrum is kept unless asked otherwise.
    let small = RenderPlan::choose(
        [64; 3],
        1,
        &PlanRequest {
            crop: Some(crop),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(!small.is_cropped());
    let always = RenderPlan::choose(
        [64; 3],
        1,
        &PlanRequest {
            crop: Some(Crop { always: true, ..crop }),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(always.is_cropped(), "{:?}", always.shape);
    let bad = RenderPlan::choose(
        [64; 3],
        1,
        &PlanRequest {
            crop: Some(Crop {
                pixel_size: -1.0,
                ..crop
            }),
            ..Default::default()
        },
    );
    assert!(matches!(bad, Err(PlanError::BadPixelSize(_))));
}
