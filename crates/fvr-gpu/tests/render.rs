//! The whole GPU frame (`GpuRenderer`: slice, inverse FFT, finish, tone
//! map) against the CPU renderer on the same spectrum, for every shading
//! model, with and without depth cueing, on lavapipe-sized problems.
//!
//! Bound: relative RMSE of the projection below 1e-5 (f32 kernels: both
//! renderers round the same f32 spectrum; the CPU sums in f32 too) and the
//! tone-mapped colours within one 8-bit level of `ToneMap::rgba8` of the
//! same values.

use std::io::Write;
use std::sync::Arc;

use fvr_core::kernel::Kernel;
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::shading::{Light, Scene, ShadingModel, TermSet};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::tonemap::{Colormap, ToneMap};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};
use fvr_gpu::{test_context, GpuContext, GpuRenderer, GpuSpectrum};

/// The f32 bound on the GPU frame's relative RMSE against the CPU frame.
const FRAME_BOUND: f64 = 1e-5;

/// Blobs on a constant floor of 0.2: the floor is the spectrum's
/// background, which the finish pass adds back along each ray's chord.
fn volume(dims: [usize; 3], spacing: [f64; 3]) -> Volume {
    let (_, f) = phantom::build(PhantomKind::Blobs, dims, spacing);
    let values = f.as_slice().iter().map(|&v| v + 0.2).collect();
    Volume::from_vec(dims, spacing, values).expect("volume")
}

struct Frame {
    gpu: Image,
    cpu: Image,
}

fn render_both(
    ctx: &GpuContext,
    spec: SpectralVolume<f32>,
    terms: &TermSet,
    scene: &Scene,
    image: ImageGeometry,
    view: &View,
) -> Frame {
    let gpu_spec = GpuSpectrum::upload(ctx, &spec).expect("upload");
    let mut weights = vec![TermWeight::constant(0.0); terms.terms().len()];
    terms.weights(scene, &mut weights).expect("weights");
    let emission = terms.emission(scene, &weights);
    let mut renderer = Renderer::new(Arc::new(spec), image);
    let mut cpu = renderer.new_image();
    renderer.render_emission(view, &emission, &mut cpu).expect("cpu frame");
    let mut gpu_renderer = GpuRenderer::new(ctx, &gpu_spec, image).expect("gpu renderer");
    gpu_renderer.render(ctx, view, &emission, None).expect("gpu frame");
    let mut gpu = renderer.new_image();
    gpu_renderer.read_image(ctx, &mut gpu).expect("readback");
    Frame { gpu, cpu }
}

/// The scene every frame test shades: one light, the given model and
/// depth cue, fixed ambient/diffuse/smoothing.
fn scene(model: ShadingModel, light: Light, depth_cue: f64) -> Scene {
    Scene {
        model,
        ambient: 0.3,
        diffuse: 2.0,
        smoothing: 1.2,
        lights: vec![light],
        environment: None,
        depth_cue,
        noise_floor: 0.0,
    }
}

/// The scene's term plan and the f32 spectrum of its term volumes.
fn spectrum_of(vol: &Volume, scene: &Scene, relightable: bool, kernel: Kernel) -> (TermSet, SpectralVolume<f32>) {
    let terms = TermSet::plan(scene, relightable).expect("plan");
    let built = terms.build_volumes(vol, |_| {}).expect("terms");
    let refs: Vec<&Volume> = built.iter().collect();
    let spec = SpectralVolume::<f32>::build(&refs, kernel, 2.0, |_| {}).expect("spectrum");
    (terms, spec)
}

fn max_rel(a: &Image, b: &Image) -> f64 {
    let peak = b.data().iter().fold(0.0f64, |m, &v| m.max((v as f64).abs()));
    a.data()
        .iter()
        .zip(b.data())
        .fold(0.0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()))
        / peak
}

#[test]
fn every_shading_model_matches_the_cpu_frame() {
    let Some(ctx) = test_context() else { return };
    let (dims, spacing) = ([32, 30, 28], [1.0, 1.1, 0.9]);
    let vol = volume(dims, spacing);
    let light = Light::new(DVec3::new(-0.5, 0.6, 0.62), 1.0).expect("light");
    let cases: [(ShadingModel, bool, f64, Kernel); 9] = [
        (ShadingModel::None, false, 0.0, Kernel::exp_semicircle(6, 2.0)),
        (ShadingModel::None, false, 0.5, Kernel::Trilinear),
        (ShadingModel::Hemispherical, false, 0.3, Kernel::exp_semicircle(4, 2.0)),
        (ShadingModel::Gchs, false, 0.0, Kernel::exp_semicircle(4, 2.0)),
        (ShadingModel::Gchs, true, 0.4, Kernel::Trilinear),
        (
            ShadingModel::Sh { order: 2 },
            false,
            0.0,
            Kernel::exp_semicircle(4, 2.0),
        ),
        (
            ShadingModel::Sh { order: 2 },
            false,
            0.25,
            Kernel::exp_semicircle(6, 2.0),
        ),
        (
            ShadingModel::Sh { order: 4 },
            false,
            0.6,
            Kernel::exp_semicircle(4, 2.0),
        ),
        (ShadingModel::Diffuse, false, 0.2, Kernel::Trilinear),
    ];
    let views = [
        DVec3::new(0.8, -0.45, -0.35),
        DVec3::new(0.1, 1.0, 0.2),
        DVec3::new(0.0, 0.0, -1.0),
    ];
    let sizes = [(48, 40), (41, 48), (40, 40)];
    for (i, &(model, relightable, cue, kernel)) in cases.iter().enumerate() {
        let scene = scene(model, light, cue);
        let (terms, spec) = spectrum_of(&vol, &scene, relightable, kernel);
        assert!(spec.terms()[0].background != 0.0, "the floor is a background");
        let (w, h) = sizes[i % sizes.len()];
        let image = ImageGeometry::covering(w, h, spec.bounding_radius() * 0.9).expect("geometry");
        let view = View::looking(views[i % views.len()]).expect("view");
        let frame = render_both(&ctx, spec, &terms, &scene, image, &view);
        let rmse = fvr_core::image::relative_rmse(frame.gpu.data(), frame.cpu.data());
        let max = max_rel(&frame.gpu, &frame.cpu);
        println!(
            "{:<28} depth cue {cue:<4} {:<20} {w}x{h}: GPU vs CPU frame relative RMSE {rmse:.2e}, max {max:.2e} \
             (bound {FRAME_BOUND:.0e})",
            terms.describe(),
            kernel.describe(),
        );
        assert!(frame.gpu.data().iter().all(|v| v.is_finite()));
        assert!(rmse < FRAME_BOUND, "{}: {rmse:e}", terms.describe());
    }
}

#[test]
fn tone_map_matches_the_cpu_tone_map() {
    let Some(ctx) = test_context() else { return };
    let vol = volume([32, 32, 32], [1.0; 3]);
    let spec = SpectralVolume::<f32>::build(&[&vol], Kernel::exp_semicircle(4, 2.0), 2.0, |_| {}).expect("spectrum");
    let image = ImageGeometry::covering(45, 38, spec.bounding_radius()).expect("geometry");
    let gpu_spec = GpuSpectrum::upload(&ctx, &spec).expect("upload");
    let view = View::looking(DVec3::new(0.3, -0.9, -0.2)).expect("view");
    let weights = [TermWeight::constant(1.0)];
    let emission = fvr_core::renderer::Emission::new(&weights);
    let mut renderer = GpuRenderer::new(&ctx, &gpu_spec, image).expect("renderer");
    let mut values = Image::new(image.width, image.height);
    /// How a case's window is set.
    enum Window {
        /// The frame's 1st and 99th percentiles.
        Percentiles,
        /// Fixed.
        Fixed(f32, f32),
        /// `m (1 -+ r)` about the frame's 80th percentile `m`: narrow, away from zero.
        Narrow(f32),
    }
    for (colormap, gamma, window) in [
        (Colormap::Grey, 1.0, Window::Percentiles),
        (Colormap::Inverted, 2.2, Window::Percentiles),
        (Colormap::Hot, 1.0, Window::Fixed(5.0, 30.0)),
        (Colormap::Cubehelix, 0.7, Window::Percentiles),
        // 1/2000 of the values' size: the (v - lo) form keeps it exact.
        (Colormap::Grey, 1.0, Window::Narrow(0.0005)),
    ] {
        renderer.render(&ctx, &view, &emission, None).expect("frame");
        renderer.read_image(&ctx, &mut values).expect("values");
        let window = match window {
            Window::Percentiles => fvr_core::io::percentile_window(values.data(), 1.0, 99.0),
            Window::Fixed(lo, hi) => (lo, hi),
            Window::Narrow(rel) => {
                let (m, _) = fvr_core::io::percentile_window(values.data(), 80.0, 90.0);
                (m * (1.0 - rel), m * (1.0 + rel))
            }
        };
        let tone = ToneMap::new(window, gamma, colormap).expect("tone map");
        renderer.render(&ctx, &view, &emission, Some(&tone)).expect("frame");
        let got = renderer.read_rgba8(&ctx).expect("rgba");
        let want = tone.rgba8(values.data());
        assert_eq!(got.len(), want.len());
        let worst = got.iter().zip(&want).map(|(&a, &b)| a.abs_diff(b)).max().unwrap_or(0);
        let off = got.iter().zip(&want).filter(|(a, b)| a != b).count();
        let distinct = want
            .chunks_exact(4)
            .map(|p| p[0] as u32 * 65536 + p[1] as u32 * 256 + p[2] as u32);
        let levels = distinct.collect::<std::collections::BTreeSet<_>>().len();
        println!(
            "{colormap} gamma {gamma} window {window:?}: {levels} colours, {off} of {} channel values differ, \
             by at most {worst} level(s) (bound 1)",
            got.len()
        );
        assert!(worst <= 1, "{colormap}: {worst} levels");
        assert!(levels > 10, "the frame spans the window");
    }
}

#[test]
fn timestamps_time_every_pass() {
    let Some(ctx) = test_context() else { return };
    let vol = volume([32, 32, 32], [1.0; 3]);
    let spec = SpectralVolume::<f32>::build(&[&vol], Kernel::Trilinear, 2.0, |_| {}).expect("spectrum");
    let gpu_spec = GpuSpectrum::upload(&ctx, &spec).expect("upload");
    let image = ImageGeometry::covering(64, 64, spec.bounding_radius()).expect("geometry");
    let mut renderer = GpuRenderer::new(&ctx, &gpu_spec, image).expect("renderer");
    let weights = [TermWeight::constant(1.0)];
    let emission = fvr_core::renderer::Emission::new(&weights);
    let view = View::looking(DVec3::new(1.0, 0.2, 0.1)).expect("view");
    let tone = ToneMap::new((0.0, 10.0), 1.0, Colormap::Grey).expect("tone map");
    renderer.render(&ctx, &view, &emission, Some(&tone)).expect("frame");
    match renderer.timings(&ctx).expect("timings") {
        None => {
            assert!(!ctx.has_timestamps());
            println!(
                "{}: no timestamp queries; GPU pass timings not available",
                ctx.describe()
            );
        }
        Some(t) => {
            println!("{}: {t:?}", ctx.describe());
            // Each pass did work, so each took some time; none took longer than the wait allows.
            for d in [t.slice, t.inverse_fft, t.finish, t.tone_map] {
                assert!(d > std::time::Duration::ZERO && d < fvr_gpu::POLL_TIMEOUT, "{t:?}");
            }
        }
    }
}

/// A zoom that keeps the FFT grid moves the renderer in place
/// ([`GpuRenderer::set_geometry`]) and then renders what a renderer built
/// for the new geometry renders (the same passes: the pixel size enters
/// through the per-frame constants); one that changes the grid, or the
/// image size, is refused and changes nothing.
#[test]
fn zoom_in_place_matches_a_new_renderer() {
    let Some(ctx) = test_context() else { return };
    let vol = volume([24, 24, 24], [1.0; 3]);
    let spec = SpectralVolume::<f32>::build(&[&vol], Kernel::exp_semicircle(4, 2.0), 2.0, |_| {}).expect("spectrum");
    let gpu_spec = GpuSpectrum::upload(&ctx, &spec).expect("upload");
    let view = View::looking(DVec3::new(0.3, -0.8, -0.5)).expect("view");
    let emission_weights = [TermWeight::constant(1.0)];
    let emission = fvr_core::renderer::Emission::new(&emission_weights);
    let base = ImageGeometry::covering(40, 36, spec.bounding_radius()).expect("geometry");
    let mut renderer = GpuRenderer::new(&ctx, &gpu_spec, base).expect("renderer");
    let grid = renderer.frame_grid();
    // The largest zoom out of a few steps that keeps the grid.
    let zoomed = [1.01, 1.02, 1.04, 1.08]
        .into_iter()
        .rev()
        .map(|f| ImageGeometry::new(base.width, base.height, base.pixel_size * f).expect("geometry"))
        .find(|g| {
            let new = fvr_core::renderer::FrameGrid::for_spectrum(*g, &fvr_core::renderer::SpectrumFacts::of(&spec));
            (new.mu, new.mv) == (grid.mu, grid.mv)
        })
        .expect("a small zoom keeps the grid");
    assert!(renderer.set_geometry(zoomed), "same grid: in place");
    assert_eq!(renderer.geometry(), zoomed);
    renderer.render(&ctx, &view, &emission, None).expect("frame");
    let mut moved = Image::new(zoomed.width, zoomed.height);
    renderer.read_image(&ctx, &mut moved).expect("readback");
    let mut fresh_renderer = GpuRenderer::new(&ctx, &gpu_spec, zoomed).expect("renderer");
    fresh_renderer.render(&ctx, &view, &emission, None).expect("frame");
    let mut fresh = Image::new(zoomed.width, zoomed.height);
    fresh_renderer.read_image(&ctx, &mut fresh).expect("readback");
    let rmse = fvr_core::image::relative_rmse(moved.data(), fresh.data());
    println!(
        "zoom x{:.2} in place vs a new renderer: relative RMSE {rmse:.1e} (bound 1e-7)",
        zoomed.pixel_size / base.pixel_size
    );
    assert!(rmse < 1e-7, "{rmse:e}");
    // The CPU frame at the zoomed geometry agrees too (so the zoom is real).
    let mut cpu_renderer = Renderer::new(Arc::new(spec), zoomed);
    let mut cpu = cpu_renderer.new_image();
    cpu_renderer
        .render_emission(&view, &emission, &mut cpu)
        .expect("cpu frame");
    let rmse_cpu = fvr_core::image::relative_rmse(moved.data(), cpu.data());
    assert!(rmse_cpu < FRAME_BOUND, "{rmse_cpu:e}");

    let far = ImageGeometry::new(base.width, base.height, base.pixel_size * 0.5).expect("geometry");
    assert!(!renderer.set_geometry(far), "zoomed in 2x: a larger grid");
    let resized = ImageGeometry::new(base.width + 2, base.height, zoomed.pixel_size).expect("geometry");
    assert!(!renderer.set_geometry(resized), "another image size");
    assert_eq!(renderer.geometry(), zoomed, "a refusal changes nothing");
}

#[test]
fn a_cropped_spectrum_renders_as_on_the_cpu() {
    // The band an image shows (fvr_core::spectrum::image_band) on a
    // non-cubic volume with unequal spacings: the texture holds only the
    // band, and the GPU frame equals the CPU frame of the full spectrum.
    let Some(ctx) = test_context() else { return };
    let vol = volume([40, 32, 28], [1.0, 0.8, 1.2]);
    let kernel = Kernel::exp_semicircle(4, 2.0);
    let full = SpectralVolume::<f32>::build(&[&vol], kernel, 2.0, |_| {}).expect("spectrum");
    let geom = ImageGeometry::covering(20, 18, vol.bounding_radius()).expect("geometry");
    let band = fvr_core::spectrum::image_band(full.shape().grid, vol.spacing(), geom.pixel_size);
    let sources: [&dyn fvr_core::volume::PlaneSource; 1] = [&vol];
    let cropped = SpectralVolume::<f32>::build_band(&sources, kernel, 2.0, band, |_| {}).expect("spectrum");
    assert!((0..3).all(|a| cropped.shape().is_cropped(a)), "{:?}", cropped.shape());
    let gpu_spec = GpuSpectrum::upload(&ctx, &cropped).expect("upload");
    let weights = [TermWeight::constant(1.0)];
    let emission = fvr_core::renderer::Emission {
        depth_cue: 0.5,
        ..fvr_core::renderer::Emission::new(&weights)
    };
    let view = View::looking(DVec3::new(0.4, -0.7, 0.6)).expect("view");
    let mut gpu_renderer = GpuRenderer::new(&ctx, &gpu_spec, geom).expect("renderer");
    gpu_renderer.render(&ctx, &view, &emission, None).expect("frame");
    let mut gpu = Image::new(geom.width, geom.height);
    gpu_renderer.read_image(&ctx, &mut gpu).expect("readback");
    let fraction = cropped.shape().len() as f64 / full.shape().len() as f64;
    let mut cpu_renderer = Renderer::new(Arc::new(full), geom);
    let mut cpu = cpu_renderer.new_image();
    cpu_renderer
        .render_emission(&view, &emission, &mut cpu)
        .expect("cpu frame");
    let rmse = fvr_core::image::relative_rmse(gpu.data(), cpu.data());
    println!(
        "cropped spectrum ({:.0} % of the full one's cells) on the GPU vs the full spectrum on the CPU: relative RMSE {rmse:.1e} (bound {FRAME_BOUND:e})",
        100.0 * fraction
    );
    assert!(rmse < FRAME_BOUND, "{rmse:e}");
}

/// wgpu's GL backend's software adapter (Mesa's llvmpipe through EGL), or
/// `None` with a notice when there is none; with `FVR_REQUIRE_GL=1` (CI,
/// where `.ci/gpu-setup` installs Mesa's EGL driver) a missing one panics.
/// GL is opt-in for users (`WGPU_BACKEND=gl`), so [`test_context`] never
/// picks it.
fn gl_context() -> Option<GpuContext> {
    use fvr_gpu::wgpu;
    let require = std::env::var("FVR_REQUIRE_GL").is_ok_and(|v| v == "1");
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::GL,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::GL));
    let seen: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
    let Some(adapter) = adapters.into_iter().find(|a| {
        a.get_info().device_type == wgpu::DeviceType::Cpu
            && a.get_downlevel_capabilities()
                .flags
                .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
    }) else {
        assert!(
            !require,
            "FVR_REQUIRE_GL=1 but no software GL adapter with compute shaders; seen: {seen:?}"
        );
        let _ = writeln!(
            std::io::stderr(),
            "** fvr-gpu: GL FRAME TEST SKIPPED, no software GL adapter with compute shaders (seen: {seen:?}; \
             apt-get install libegl-mesa0 libgl1-mesa-dri)"
        );
        return None;
    };
    let ctx = GpuContext::from_adapter(instance, adapter, None).expect("GL device");
    let _ = writeln!(std::io::stderr(), "fvr-gpu GL test adapter: {}", ctx.describe());
    Some(ctx)
}

/// The whole frame under wgpu's GL backend equals the CPU frame, as under
/// Vulkan: naga translates the WGSL to GLSL, where integer remainders of
/// negative numbers are undefined (see the wgsl module's remainder test),
/// and before the finish pass avoided them this frame's lower half came
/// out wrong (0.79 relative RMSE on llvmpipe). An odd, non-square image,
/// so the row wrap (`top - r < 0`) and a half-open column are both hit.
#[test]
fn the_gl_backend_renders_the_cpu_frame() {
    let Some(ctx) = gl_context() else { return };
    let (dims, spacing) = ([32, 30, 28], [1.0, 1.1, 0.9]);
    let vol = volume(dims, spacing);
    let light = Light::new(DVec3::new(-0.5, 0.6, 0.62), 1.0).expect("light");
    for (model, cue, kernel, (w, h)) in [
        (ShadingModel::None, 0.0, Kernel::exp_semicircle(4, 2.0), (48, 41)),
        (ShadingModel::Sh { order: 2 }, 0.25, Kernel::Trilinear, (41, 48)),
    ] {
        let scene = scene(model, light, cue);
        let (terms, spec) = spectrum_of(&vol, &scene, false, kernel);
        let image = ImageGeometry::covering(w, h, spec.bounding_radius() * 0.9).expect("geometry");
        let view = View::looking(DVec3::new(0.8, -0.45, -0.35)).expect("view");
        let frame = render_both(&ctx, spec, &terms, &scene, image, &view);
        let rmse = fvr_core::image::relative_rmse(frame.gpu.data(), frame.cpu.data());
        let max = max_rel(&frame.gpu, &frame.cpu);
        println!(
            "GL: {:<28} depth cue {cue:<4} {:<20} {w}x{h}: GPU vs CPU frame relative RMSE {rmse:.2e}, max {max:.2e} \
             (bound {FRAME_BOUND:.0e})",
            terms.describe(),
            kernel.describe(),
        );
        assert!(rmse < FRAME_BOUND, "GL, {}: {rmse:e}", terms.describe());
    }
}
