//! The front ends' renderer: one prepared scene, frames on the CPU and the
//! GPU through the same calls.
//!
//! Bound: the GPU frame's relative RMSE against the CPU frame of the same
//! prepared scene below 1e-5 (both f32; the GPU's kernel weights are
//! Chebyshev series accurate to about 1e-7, its FFT f32). The CPU frame
//! itself is checked against closed forms in fvr-core's tests.

use std::sync::Arc;

use fvr_core::image::relative_rmse;
use fvr_core::kernel::KernelChoice;
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::pipeline::Fvr;
use fvr_core::plan::Precision;
use fvr_core::shading::{Light, Scene};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};
use fvr_gpu::{
    check_spectrum_allocates, check_spectrum_fits, spectrum_texture_bytes, test_context, Backend, Device, GpuContext,
    GpuError, GpuOptions, SpectrumFormat,
};

const FRAME_BOUND: f64 = 1e-5;

/// Relative RMSE of `a` against `b`.
fn rel_rmse(a: &Image, b: &Image) -> f64 {
    relative_rmse(a.data(), b.data())
}

#[test]
fn cpu_and_gpu_frames_of_one_prepared_scene_agree() {
    let Some(ctx) = test_context() else { return };
    let ctx = Arc::new(ctx);
    let (_, volume) = phantom::build(PhantomKind::Spheres, [40, 36, 32], [1.0, 1.1, 1.2]);
    let scene = Scene::sh(2)
        .light(Light::towards(1.0, 1.0, 1.0))
        .light(Light::towards(-1.0, 0.5, 0.2))
        .depth_cue(0.25);
    let prepared = Fvr::new(&volume).scene(scene.clone()).prepare(|_| {}).expect("prepare");
    let geometry = ImageGeometry::covering(72, 64, volume.bounding_radius()).expect("geometry");
    let view = View::looking(DVec3::new(0.5, -1.0, -0.45)).expect("view");

    let mut cpu = Device::open(Backend::Cpu)
        .expect("cpu")
        .renderer(&prepared, geometry)
        .expect("cpu renderer");
    assert!(!cpu.is_gpu() && cpu.gpu().is_none());
    assert!(cpu.describe().starts_with("CPU"), "{}", cpu.describe());
    let gpu_device = Device::with_context(Backend::Gpu, Arc::clone(&ctx));
    let mut gpu = gpu_device.renderer(&prepared, geometry).expect("gpu renderer");
    assert!(gpu.is_gpu() && gpu.gpu().is_some());
    assert!(gpu.describe().starts_with("GPU"), "{}", gpu.describe());
    assert_eq!(gpu.geometry(), cpu.geometry());
    assert_eq!(gpu.frame_grid(), cpu.frame_grid());

    let a = cpu.render(&view).expect("cpu frame");
    let b = gpu.render(&view).expect("gpu frame");
    let rmse = rel_rmse(&b, &a);
    eprintln!("GPU vs CPU frame of one prepared SH2 scene: relative RMSE {rmse:.2e} (bound {FRAME_BOUND:e})");
    assert!(rmse < FRAME_BOUND, "{rmse:e}");

    // Relighting goes through the same call on both, and they still agree.
    let relit = scene.clone().light(Light::towards(0.0, -1.0, 0.3));
    cpu.set_scene(relit.clone()).expect("relight cpu");
    gpu.set_scene(relit).expect("relight gpu");
    let mut a2 = cpu.new_image();
    let mut b2 = gpu.new_image();
    cpu.render_into(&view, &mut a2).expect("cpu frame");
    gpu.render_into(&view, &mut b2).expect("gpu frame");
    let rmse2 = rel_rmse(&b2, &a2);
    eprintln!("after relighting: relative RMSE {rmse2:.2e}");
    assert!(rmse2 < FRAME_BOUND, "{rmse2:e}");
    assert!(rel_rmse(&a2, &a) > 1e-3, "the new light changes the image");

    // A scene the term volumes cannot serve is refused by both alike.
    let gchs = Scene::gchs().light(Light::towards(1.0, 0.0, 0.0));
    assert!(cpu.set_scene(gchs.clone()).is_err());
    assert!(gpu.set_scene(gchs).is_err());
}

#[test]
fn a_noise_floored_scene_renders_alike_on_both() {
    // The floor's three linear term volumes replace the density's analytic
    // gradient term: the GPU weights them as it weights any term.
    let Some(ctx) = test_context() else { return };
    let (_, volume) = phantom::build(PhantomKind::Spheres, [40, 36, 32], [1.0, 1.1, 1.2]);
    let scene = Scene::sh(2)
        .light(Light::towards(1.0, 1.0, 1.0))
        .noise_floor(0.05)
        .depth_cue(0.25);
    let prepared = Fvr::new(&volume).scene(scene).prepare(|_| {}).expect("prepare");
    assert_eq!(prepared.terms().terms().len(), 10, "{}", prepared.terms().describe());
    let geometry = ImageGeometry::covering(64, 64, volume.bounding_radius()).expect("geometry");
    let view = View::looking(DVec3::new(0.5, -1.0, -0.45)).expect("view");
    let a = Device::open(Backend::Cpu)
        .expect("cpu")
        .renderer(&prepared, geometry)
        .expect("cpu renderer")
        .render(&view)
        .expect("cpu frame");
    let b = Device::with_context(Backend::Gpu, Arc::new(ctx))
        .renderer(&prepared, geometry)
        .expect("gpu renderer")
        .render(&view)
        .expect("gpu frame");
    let rmse = rel_rmse(&b, &a);
    eprintln!(
        "GPU vs CPU frame of a noise-floored SH2 scene (10 terms): relative RMSE {rmse:.2e} (bound {FRAME_BOUND:e})"
    );
    assert!(rmse < FRAME_BOUND, "{rmse:e}");
}

#[test]
fn an_f64_plan_renders_on_the_cpu_under_auto_and_fails_under_gpu() {
    let Some(ctx) = test_context() else { return };
    let ctx = Arc::new(ctx);
    let (_, volume) = phantom::build(PhantomKind::Blobs, [24; 3], [1.0; 3]);
    let fvr = Fvr::new(&volume).precision(Precision::F64);
    let geometry = ImageGeometry::covering(32, 32, volume.bounding_radius()).expect("geometry");

    let mut auto = Device::with_context(Backend::Auto, Arc::clone(&ctx));
    let fitted = auto.fit(fvr.clone()).expect("auto fits by falling back");
    // lavapipe is a software adapter: auto passes it over already.
    assert!(auto.gpu().is_none());
    assert!(!auto.notes().is_empty(), "auto says why the CPU renders");
    let prepared = fitted.prepare(|_| {}).expect("prepare");
    let r = auto.renderer(&prepared, geometry).expect("renderer");
    assert!(!r.is_gpu());

    let mut gpu = Device::with_context(Backend::Gpu, ctx);
    match gpu.fit(fvr) {
        Err(GpuError::Unsupported(why)) => assert!(why.contains("f64"), "{why}"),
        other => panic!("an f64 plan on the gpu backend: {other:?}"),
    }
    // A prepared f64 scene handed to the GPU directly is refused too.
    match gpu.renderer(&prepared, geometry) {
        Err(GpuError::Unsupported(why)) => assert!(why.contains("f64"), "{why}"),
        other => panic!("an f64 spectrum on the GPU: {other:?}"),
    }
}

#[test]
fn backend_names_parse_and_print() {
    for b in Backend::ALL {
        assert_eq!(b.to_string().parse::<Backend>(), Ok(b));
    }
    assert_eq!("GPU".parse::<Backend>(), Ok(Backend::Gpu));
    let e = "tpu".parse::<Backend>().unwrap_err();
    assert!(e.contains("tpu") && e.contains("auto, cpu or gpu"), "{e}");
    assert_eq!(Backend::default(), Backend::Auto);
}

/// The largest side of the term textures of `fvr`'s plan.
fn texture_side(fvr: &Fvr) -> usize {
    *fvr.plan()
        .expect("plan")
        .1
        .shape
        .stored
        .iter()
        .max()
        .expect("three axes")
}

#[test]
fn a_plan_over_the_texture_side_is_replanned_at_a_lower_oversampling() {
    let Some(ctx) = test_context() else { return };
    let (_, volume) = phantom::build(PhantomKind::Blobs, [40; 3], [1.0; 3]);
    let free = Fvr::new(&volume).kernel(KernelChoice::ExpSemicircle(4));
    let at = |sigma| free.clone().oversampling(sigma);
    let (side2, side15) = (texture_side(&at(2.0)), texture_side(&at(1.5)));
    assert!(side15 < side2, "{side15} vs {side2}");
    // A device whose 3D textures stop at the side sigma 1.5 needs.
    let options = GpuOptions {
        prefer_software: true,
        limits: Some(fvr_gpu::wgpu::Limits {
            max_texture_dimension_3d: side15 as u32,
            ..ctx.limits()
        }),
        ..Default::default()
    };
    let small = Arc::new(GpuContext::new(&options).expect("device with lowered limits"));

    let mut gpu = Device::with_context(Backend::Gpu, Arc::clone(&small));
    let fitted = gpu.fit(free.clone()).expect("replanned");
    let (_, plan) = fitted.plan().expect("plan");
    println!("notes: {:?}", gpu.notes());
    assert_eq!(plan.sigma, 1.5);
    assert_eq!(gpu.notes().len(), 1);
    assert!(
        gpu.notes()[0].contains("max_texture_dimension_3d") && gpu.notes()[0].contains("oversampling 1.5"),
        "{:?}",
        gpu.notes()
    );
    // The replanned spectrum renders on that device.
    let prepared = fitted.prepare(|_| {}).expect("prepare");
    let geometry = ImageGeometry::covering(32, 32, volume.bounding_radius()).expect("geometry");
    let mut r = gpu.renderer(&prepared, geometry).expect("renderer");
    assert!(r.is_gpu());
    r.render(&View::looking(DVec3::new(1.0, -0.5, 0.3)).expect("view"))
        .expect("frame");

    // A fixed oversampling is not changed: `gpu` fails, naming the limit.
    let mut fixed = Device::with_context(Backend::Gpu, small);
    match fixed.fit(at(2.0)) {
        Err(GpuError::Unsupported(why)) => assert!(why.contains("max_texture_dimension_3d"), "{why}"),
        other => panic!("a fixed oversampling over the texture side: {other:?}"),
    }
}

/// One term texture of a 416^3 volume at oversampling 2 (es4) is
/// 439x871x871 complex f32, 2.48 GiB: over lavapipe's largest allocation
/// (`maxMemoryAllocationSize` 2 GiB), within an allocation on most
/// hardware. `fit` finds the refusal by creating the textures, before the
/// spectrum is built, and plans a lower oversampling whose textures the
/// device does allocate.
#[test]
fn a_spectrum_the_device_will_not_allocate_is_replanned_before_it_is_built() {
    let Some(ctx) = test_context() else { return };
    let ctx = Arc::new(ctx);
    let n = 416;
    // Planning reads the dimensions only; the zeros are never touched.
    let volume = Volume::from_vec([n; 3], [1.0; 3], vec![0.0; n * n * n]).expect("volume");
    let free = Fvr::new(&volume).kernel(KernelChoice::ExpSemicircle(4));
    let (_, plan2) = free.clone().oversampling(2.0).plan().expect("plan");
    println!(
        "{}: sigma 2 term texture {:?}, {:.2} GiB",
        ctx.describe(),
        plan2.shape.stored,
        spectrum_texture_bytes(&plan2.shape, SpectrumFormat::Complex32) as f64 / (1u64 << 30) as f64
    );
    check_spectrum_fits(&ctx.limits(), &plan2.shape, 4).expect("within the texture side");
    let refused = check_spectrum_allocates(&ctx, &plan2.shape, 4, SpectrumFormat::Complex32);
    println!("allocating it: {refused:?}");
    // lavapipe (llvmpipe under Vulkan) refuses it; llvmpipe's GL driver
    // allocates it.
    let lavapipe = ctx.adapter_info().backend == fvr_gpu::wgpu::Backend::Vulkan
        && ctx.describe().to_lowercase().contains("llvmpipe");
    if lavapipe {
        assert!(
            matches!(refused, Err(GpuError::OutOfMemory(_))),
            "lavapipe allocates at most 2 GiB at once: {refused:?}"
        );
    }

    let mut gpu = Device::with_context(Backend::Gpu, Arc::clone(&ctx));
    let fitted = gpu.fit(free.clone()).expect("fits at some oversampling");
    let (_, plan) = fitted.plan().expect("plan");
    println!("fitted: sigma {}, notes {:?}", plan.sigma, gpu.notes());
    match refused {
        Err(_) => {
            assert!(plan.sigma < 2.0, "sigma {}", plan.sigma);
            assert!(
                gpu.notes().len() == 1 && gpu.notes()[0].contains("out of GPU memory"),
                "{:?}",
                gpu.notes()
            );
            check_spectrum_allocates(&ctx, &plan.shape, plan.kernel.width(), SpectrumFormat::Complex32)
                .expect("the replanned textures allocate");
            // With the oversampling fixed there is nothing to lower.
            let mut fixed = Device::with_context(Backend::Gpu, Arc::clone(&ctx));
            match fixed.fit(free.oversampling(2.0)) {
                Err(GpuError::Unsupported(why)) => {
                    assert!(why.contains("out of GPU memory") && why.contains("fixed at 2"), "{why}")
                }
                other => panic!("a fixed oversampling the device cannot allocate: {other:?}"),
            }
        }
        Ok(()) => {
            assert_eq!(plan.sigma, plan2.sigma);
            assert!(gpu.notes().is_empty(), "{:?}", gpu.notes());
        }
    }
    // The device is healthy after the refusals: a small scene renders.
    let (_, small) = phantom::build(PhantomKind::Blobs, [16; 3], [1.0; 3]);
    let prepared = gpu
        .fit(Fvr::new(&small))
        .expect("fit")
        .prepare(|_| {})
        .expect("prepare");
    let geometry = ImageGeometry::covering(16, 16, small.bounding_radius()).expect("geometry");
    gpu.renderer(&prepared, geometry)
        .expect("renderer")
        .render(&View::looking(DVec3::new(0.3, 1.0, -0.2)).expect("view"))
        .expect("frame");
}
