//! The viewer in egui_kittest's harness: with its wgpu renderer on a
//! software adapter (lavapipe) for the GPU path, without a renderer for
//! the CPU fallback. A 32^3 phantom keeps every preprocessing short.
//!
//! GPU tests skip loudly without an adapter (see `fvr_gpu::test_context`),
//! and fail instead with `FVR_REQUIRE_GPU=1`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use egui::{Event, Modifiers, PointerButton, Pos2, Vec2};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use fvr_core::phantom::PhantomKind;
use fvr_core::shading::ShadingModel;
use fvr_viewer::{Backend, ViewerApp, ViewerOptions, VolumeSource};

fn options(backend: Backend) -> ViewerOptions {
    ViewerOptions {
        source: VolumeSource::Phantom {
            kind: PhantomKind::Spheres,
            size: 32,
        },
        backend,
        ..ViewerOptions::default()
    }
}

/// The viewer on the GPU path, or `None` (the test skips) without an adapter.
fn gpu_harness() -> Option<Harness<'static, ViewerApp>> {
    // Skips loudly (or panics with FVR_REQUIRE_GPU=1) when there is no adapter.
    fvr_gpu::test_context()?;
    // One render state for the harness's drawing and the app's frames:
    // the device eframe would share, created with the viewer's own setup.
    let render_state =
        egui_kittest::wgpu::create_render_state(fvr_viewer::wgpu_setup(true), egui_wgpu::RendererOptions::PREDICTABLE);
    let app = ViewerApp::from_parts(
        egui::Context::default(),
        Some(render_state.clone()),
        options(Backend::Gpu),
    );
    let harness = Harness::builder()
        .with_size(Vec2::new(900.0, 560.0))
        // 60 Hz steps: two clicks a step apart are a double-click.
        .with_step_dt(1.0 / 60.0)
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(render_state))
        .build_ui_state(|ui, app: &mut ViewerApp| app.show(ui, None), app);
    Some(harness)
}

/// Steps until no job runs and an image is on screen, then a few frames more.
fn settle(h: &mut Harness<'_, ViewerApp>) {
    let start = Instant::now();
    loop {
        h.step();
        if !h.state().busy() && h.state().has_image() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the viewer did not settle (busy {}, image {}, error {:?})",
            h.state().busy(),
            h.state().has_image(),
            h.state().error()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    for _ in 0..3 {
        h.step();
    }
}

/// A drag with `button` from the image's centre by `by` points, in steps.
fn drag(h: &mut Harness<'_, ViewerApp>, button: PointerButton, by: Vec2) {
    let c = h.state().image_rect().center();
    let event = |pos: Pos2, pressed: bool| Event::PointerButton {
        pos,
        button,
        pressed,
        modifiers: Modifiers::NONE,
    };
    h.event(Event::PointerMoved(c));
    h.step();
    h.event(event(c, true));
    h.step();
    for i in 1..=6 {
        h.event(Event::PointerMoved(c + by * (i as f32 / 6.0)));
        h.step();
    }
    h.event(event(c + by, false));
    h.step();
    h.event(Event::PointerGone);
    h.step();
}

/// Standard deviation of the luminance of `image`'s pixels inside `rect`
/// (points, scaled by `ppp`).
fn spread(image: &image::RgbaImage, rect: egui::Rect, ppp: f32) -> f64 {
    let (x0, y0) = ((rect.min.x * ppp) as u32, (rect.min.y * ppp) as u32);
    let (x1, y1) = (
        ((rect.max.x * ppp) as u32).min(image.width()),
        ((rect.max.y * ppp) as u32).min(image.height()),
    );
    let mut values = Vec::new();
    for y in y0..y1 {
        for x in x0..x1 {
            let p = image.get_pixel(x, y).0;
            values.push(0.3 * f64::from(p[0]) + 0.59 * f64::from(p[1]) + 0.11 * f64::from(p[2]));
        }
    }
    let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len().max(1) as f64).sqrt()
}

#[test]
fn the_default_view_renders_a_non_blank_image_on_the_gpu() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    assert_eq!(
        h.state().backend_in_use(),
        Some("GPU"),
        "error: {:?}",
        h.state().error()
    );
    assert_eq!(h.state().term_count(), Some(7), "SH order 2");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let values = h.state_mut().projection().expect("a frame to read back");
    let (lo, hi) = values.value_range();
    assert!(hi > lo && hi > 0.0, "projection range {lo}..{hi}");
    // What egui drew through the native texture, not just the frame buffer.
    let rect = h.state().image_rect();
    let image = h.render().expect("the harness renders with wgpu");
    let s = spread(&image, rect, h.ctx.pixels_per_point());
    assert!(s > 10.0, "the image is blank: luminance std {s:.2}");
    // The status bar names the backend.
    assert!(h.query_by_label_contains("GPU: ").is_some());
}

#[test]
fn a_drag_on_the_image_rotates_the_view() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let (view, light) = (h.state().view().direction(), h.state().light_direction());
    let frames = h.state().frames_rendered();
    drag(&mut h, PointerButton::Primary, Vec2::new(120.0, 40.0));
    let moved = h.state().view().direction();
    assert!((moved - view).length() > 0.1, "view {view} -> {moved}");
    assert_eq!(h.state().light_direction(), light, "the light stays in the world");
    assert!(h.state().frames_rendered() >= frames + 3, "a frame per drag step");
    // Double-click resets the view.
    let c = h.state().image_rect().center();
    h.event(Event::PointerMoved(c));
    for _ in 0..2 {
        for pressed in [true, false] {
            h.event(Event::PointerButton {
                pos: c,
                button: PointerButton::Primary,
                pressed,
                modifiers: Modifiers::NONE,
            });
        }
    }
    h.step();
    h.step();
    let back = h.state().view().direction();
    assert!((back - view).length() < 1e-9, "double-click resets: {view} vs {back}");
}

#[test]
fn a_right_drag_moves_the_light() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let (view, light) = (h.state().view().direction(), h.state().light_direction());
    drag(&mut h, PointerButton::Secondary, Vec2::new(-60.0, -90.0));
    let moved = h.state().light_direction();
    assert!((moved - light).length() > 0.1, "light {light} -> {moved}");
    assert!((moved.length() - 1.0).abs() < 1e-12);
    assert_eq!(h.state().view().direction(), view, "the view stays");
}

#[test]
fn a_mode_change_rebuilds_in_the_background_and_shows_progress() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let frames = h.state().frames_rendered();
    h.state_mut().settings_mut().model = ShadingModel::Hemispherical;
    h.step();
    assert!(h.state().busy(), "a new term set starts a job");
    assert!(h.state().has_image(), "the old image stays on screen");
    h.step();
    assert!(
        h.query_by_label_contains("preprocessing").is_some() || !h.state().busy(),
        "a progress bar while the job runs"
    );
    settle(&mut h);
    assert_eq!(h.state().term_count(), Some(2), "hemispherical: f and |grad f|");
    assert!(h.state().frames_rendered() > frames, "the new spectrum is rendered");
    // Weights alone are per frame: no job.
    h.state_mut().settings_mut().ambient = 0.7;
    h.step();
    assert!(!h.state().busy());
}

#[test]
fn a_bad_file_is_an_error_message_and_the_viewer_keeps_running() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let bad = std::env::temp_dir().join(format!("fvr-viewer-bad-{}.nii", std::process::id()));
    std::fs::write(&bad, b"this is not a NIfTI file").unwrap();
    h.state_mut().open(VolumeSource::File(bad.clone()));
    settle(&mut h);
    let error = h.state().error().expect("an error for the bad file").to_string();
    assert!(error.contains(&bad.display().to_string()), "names the file: {error}");
    assert!(h.query_by_label_contains("cannot load").is_some(), "shown: {error}");
    // Still alive: the old volume renders and responds.
    let view = h.state().view().direction();
    drag(&mut h, PointerButton::Primary, Vec2::new(80.0, 0.0));
    assert!((h.state().view().direction() - view).length() > 0.05);
    let missing = PathBuf::from("/nonexistent/fvr-viewer.nii.gz");
    h.state_mut().open(VolumeSource::File(missing));
    settle(&mut h);
    assert!(h.state().error().unwrap().contains("/nonexistent/fvr-viewer.nii.gz"));
    assert!(h.state().has_image());
    let _ = std::fs::remove_file(bad);
}

/// Without a wgpu render state the CPU renders, and the interaction is the same.
#[test]
fn without_wgpu_the_cpu_renders() {
    let app = ViewerApp::from_parts(egui::Context::default(), None, options(Backend::Auto));
    let mut h = Harness::builder()
        .with_size(Vec2::new(700.0, 480.0))
        .build_ui_state(|ui, app: &mut ViewerApp| app.show(ui, None), app);
    settle(&mut h);
    assert_eq!(h.state().backend_in_use(), Some("CPU"));
    let values = h.state_mut().projection().unwrap();
    let (lo, hi) = values.value_range();
    assert!(hi > lo, "{lo}..{hi}");
    let view = h.state().view().direction();
    drag(&mut h, PointerButton::Primary, Vec2::new(0.0, 100.0));
    assert!((h.state().view().direction() - view).length() > 0.1);
}

#[test]
fn settings_without_a_light_get_the_default_one_back() {
    let app = ViewerApp::from_parts(egui::Context::default(), None, options(Backend::Auto));
    let mut h = Harness::builder()
        .with_size(Vec2::new(700.0, 480.0))
        .build_ui_state(|ui, app: &mut ViewerApp| app.show(ui, None), app);
    settle(&mut h);
    let s = h.state_mut().settings_mut();
    s.lights.clear();
    s.selected_light = 3;
    // The panels, the gizmo and a drag all read the selected light.
    h.step();
    drag(&mut h, PointerButton::Secondary, Vec2::new(40.0, 0.0));
    let s = h.state().settings();
    assert_eq!(s.lights.len(), 1);
    assert_eq!(s.selected_light, 0);
}

/// The part of the harness's rendering inside `rect` (points, scaled by `ppp`).
fn crop(image: &image::RgbaImage, rect: egui::Rect, ppp: f32) -> image::RgbaImage {
    let (x0, y0) = ((rect.min.x * ppp).round() as u32, (rect.min.y * ppp).round() as u32);
    let x1 = ((rect.max.x * ppp).round() as u32).min(image.width());
    let y1 = ((rect.max.y * ppp).round() as u32).min(image.height());
    image::imageops::crop_imm(image, x0, y0, x1 - x0, y1 - y0).to_image()
}

/// Snapshots of the default view on lavapipe: the image (with the light
/// gizmo) and the side panel. The status bar is left out: it prints the
/// measured frame times. `UPDATE_SNAPSHOTS=1` rewrites them.
///
/// Bounds: the GPU frame must match its snapshot pixel for pixel
/// (threshold 0: lavapipe renders it the same every time); the panel
/// within kittest's per-pixel threshold 0.6 and no failing pixel (between
/// runs lavapipe anti-aliases a few glyph pixels one 8-bit level apart,
/// which fails thresholds up to 0.4 on 4 pixels); the CPU renderer's frame of
/// the same view, drawn by the same harness, must match the same snapshot
/// within the smallest per-pixel threshold of the sweep (0.1) on at most
/// 0.5 % of the pixels (its values differ from the GPU's by ~1e-7
/// relative, which moves a pixel across an 8-bit level now and then).
#[test]
fn snapshot_of_the_default_view() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let ppp = h.ctx.pixels_per_point();
    let rect = h.state().image_rect();
    let image = h.render().expect("the harness renders with wgpu");
    let exact = egui_kittest::SnapshotOptions::new().threshold(0.0).max_failed_pixels(0);
    let view = crop(&image, rect, ppp);
    let panel = crop(
        &image,
        egui::Rect::from_min_max(egui::Pos2::ZERO, egui::pos2(rect.min.x, rect.max.y)),
        ppp,
    );
    let mut results = egui_kittest::SnapshotResults::new();
    results.add(egui_kittest::try_image_snapshot_options(
        &view,
        "default_view_image",
        &exact,
    ));
    let glyphs = egui_kittest::SnapshotOptions::new().threshold(0.6).max_failed_pixels(0);
    results.add(egui_kittest::try_image_snapshot_options(
        &panel,
        "default_view_panel",
        &glyphs,
    ));

    // The CPU path, same view, same snapshot.
    h.state_mut().settings_mut().backend = Backend::Cpu;
    settle(&mut h);
    assert_eq!(h.state().backend_in_use(), Some("CPU"));
    let image = h.render().expect("render");
    let cpu_view = crop(&image, rect, ppp);
    let allowed = (cpu_view.width() * cpu_view.height()) as usize / 200;
    let close = egui_kittest::SnapshotOptions::new()
        .threshold(0.1)
        .max_failed_pixels(allowed);
    results.add(egui_kittest::try_image_snapshot_options(
        &cpu_view,
        "default_view_image",
        &close,
    ));
    results.unwrap();
}

/// The frame on screen saved as PNG (its colours), EXR and NPY (its
/// values, exactly); a bad name or folder is an error naming the file.
#[test]
fn export_writes_the_frame_and_refuses_bad_names() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let values = h.state_mut().projection().expect("a frame");
    let dir = std::env::temp_dir().join(format!("fvr-viewer-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let npy = dir.join("frame.npy");
    let msg = h.state_mut().export(&npy).expect("npy export");
    assert!(msg.contains("frame.npy"), "{msg}");
    let read: ndarray::Array2<f32> = ndarray_npy::read_npy(&npy).expect("read the npy back");
    assert_eq!(read.dim(), (values.height(), values.width()));
    assert_eq!(read.as_slice().unwrap(), values.data(), "NPY holds the exact values");
    let exr = dir.join("frame.exr");
    h.state_mut().export(&exr).expect("exr export");
    assert!(std::fs::metadata(&exr).unwrap().len() > (values.width() * values.height()) as u64);
    let png = dir.join("frame.png");
    h.state_mut().export(&png).expect("png export");
    let shown = image::open(&png).expect("the png").to_rgb8();
    assert_eq!(
        (shown.width() as usize, shown.height() as usize),
        (values.width(), values.height())
    );
    h.step();
    assert!(
        h.query_by_label_contains("wrote ").is_some(),
        "the panel says what was written"
    );

    let bad = dir.join("frame.tiff");
    let e = h.state_mut().export(&bad).unwrap_err();
    assert!(e.contains("frame.tiff") && e.contains(".png"), "{e}");
    let missing = dir.join("no such folder").join("frame.png");
    let e = h.state_mut().export(&missing).unwrap_err();
    assert!(e.contains("no such folder"), "{e}");
    assert!(!missing.exists());
    h.step();
    assert!(h.state().has_image(), "still alive");
    let _ = std::fs::remove_dir_all(dir);
}

/// Several lights: SH frames are linear in the lights, so the frame of
/// two lights is the sum of the frames of each minus the ambient-only
/// frame. Bound: relative RMSE 1e-5 (f32 frames).
#[test]
fn two_lights_add_up() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let frame = |h: &mut Harness<'_, ViewerApp>, intensities: [f64; 2]| {
        let s = h.state_mut().settings_mut();
        s.window = Some((0.0, 1.0)); // no auto window between frames
        let first = s.lights[0];
        s.lights = vec![
            fvr_core::shading::Light {
                intensity: intensities[0],
                ..first
            },
            fvr_core::shading::Light {
                direction: glam::DVec3::new(0.3, 0.9, -0.3).normalize(),
                intensity: intensities[1],
            },
        ];
        h.step();
        assert!(!h.state().preprocessing(), "lights are per frame: no new term volumes");
        settle(h);
        h.state_mut().projection().expect("a frame")
    };
    let both = frame(&mut h, [1.0, 0.7]);
    let a = frame(&mut h, [1.0, 0.0]);
    let b = frame(&mut h, [0.0, 0.7]);
    let ambient = frame(&mut h, [0.0, 0.0]);
    let sum: Vec<f32> = a
        .data()
        .iter()
        .zip(b.data())
        .zip(ambient.data())
        .map(|((a, b), c)| a + b - c)
        .collect();
    let rmse = fvr_core::image::relative_rmse(both.data(), &sum);
    let moved = fvr_core::image::relative_rmse(both.data(), a.data());
    println!("two lights vs the sum of each: relative RMSE {rmse:.1e} (bound 1e-5); the second light changes the frame by {moved:.1e}");
    assert!(rmse < 1e-5, "{rmse:e}");
    assert!(moved > 1e-3, "the second light must show: {moved:e}");
    // The gizmo draws both and a right-drag moves the selected one only.
    h.state_mut().settings_mut().selected_light = 1;
    let (l0, l1) = (h.state().settings().lights[0], h.state().settings().lights[1]);
    drag(&mut h, PointerButton::Secondary, Vec2::new(50.0, 30.0));
    assert_eq!(h.state().settings().lights[0], l0);
    assert!((h.state().settings().lights[1].direction - l1.direction).length() > 0.05);
}

/// An environment map lights SH frames: its frame is linear in its
/// strength (bound: relative RMSE 1e-5); a file that is not an EXR is an
/// error naming it, and the viewer goes on.
#[test]
fn an_environment_map_lights_sh_frames() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    let dir = std::env::temp_dir().join(format!("fvr-viewer-env-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A sky brighter overhead (+z) than below: luminance 1 + z.
    let map = fvr_core::io::EnvMap::from_fn(64, 32, |d| 1.0 + d.z);
    let img = fvr_core::Image::from_vec(map.width(), map.height(), map.luminance().to_vec());
    let path = dir.join("sky.exr");
    fvr_core::io::save_image(&img, &path, &Default::default()).expect("write the map");
    {
        let s = h.state_mut().settings_mut();
        s.window = Some((0.0, 1.0));
        s.environment = Some(path.clone());
        s.environment_strength = 0.0;
    }
    settle(&mut h);
    assert_eq!(h.state().environment(), Some(path.as_path()), "{:?}", h.state().error());
    let at = |h: &mut Harness<'_, ViewerApp>, k: f64| {
        h.state_mut().settings_mut().environment_strength = k;
        for _ in 0..3 {
            h.step();
        }
        h.state_mut().projection().expect("a frame")
    };
    let (f0, f1, f2) = (at(&mut h, 0.0), at(&mut h, 1.0), at(&mut h, 2.0));
    let twice: Vec<f32> = f1.data().iter().zip(f0.data()).map(|(a, b)| 2.0 * a - b).collect();
    let rmse = fvr_core::image::relative_rmse(f2.data(), &twice);
    let moved = fvr_core::image::relative_rmse(f1.data(), f0.data());
    println!("environment at strength 2 vs 2 x strength 1 - strength 0: relative RMSE {rmse:.1e} (bound 1e-5); the map changes the frame by {moved:.1e}");
    assert!(rmse < 1e-5, "{rmse:e}");
    assert!(moved > 1e-3, "the map must show: {moved:e}");

    let bad = dir.join("not-a-map.exr");
    std::fs::write(&bad, b"not an EXR").unwrap();
    h.state_mut().settings_mut().environment = Some(bad.clone());
    settle(&mut h);
    let e = h.state().error().expect("an error").to_string();
    assert!(e.contains("not-a-map.exr"), "{e}");
    assert!(h.state().environment().is_none());
    assert!(h.state().has_image());
    let _ = std::fs::remove_dir_all(dir);
}

/// With a drag preview, frames while dragging are rendered at a fraction
/// of the resolution (once their passes exist: they are built in the
/// background), the frame after the drag refines at full resolution, and
/// a second drag reuses both sets of passes.
#[test]
fn drags_preview_at_lower_resolution_and_refine() {
    let Some(mut h) = gpu_harness() else { return };
    settle(&mut h);
    h.state_mut().settings_mut().drag_preview = fvr_viewer::DragPreview::Scale(0.5);
    let (full, _) = h.state().last_frame().expect("a frame");
    let c = h.state().image_rect().center();
    let button = |pressed| Event::PointerButton {
        pos: c,
        button: PointerButton::Primary,
        pressed,
        modifiers: Modifiers::NONE,
    };
    let drag_until_preview = |h: &mut Harness<'_, ViewerApp>| {
        h.event(Event::PointerMoved(c));
        h.step();
        h.event(button(true));
        h.step();
        let start = Instant::now();
        let mut i = 0.0;
        loop {
            i += 1.0;
            h.event(Event::PointerMoved(c + Vec2::new(3.0 * (i % 20.0), 0.0)));
            h.step();
            if let Some((g, Some(_))) = h.state().last_frame() {
                break g;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "no preview frame");
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let preview = drag_until_preview(&mut h);
    assert!(
        preview.width.abs_diff(full.width / 2) <= 1 && preview.height.abs_diff(full.height / 2) <= 1,
        "{preview:?} vs {full:?}"
    );
    assert!(
        (preview.pixel_size / full.pixel_size - 2.0).abs() < 0.02,
        "the same view"
    );
    h.step(); // the status bar is drawn before the frame: it shows the last one
    assert_eq!(h.state().last_frame().unwrap().1, Some(0.5), "still dragging");
    let status = h.state().status_text();
    assert!(
        status.contains("50% resolution preview"),
        "the status bar says so: {status}"
    );
    h.event(button(false));
    h.step();
    h.step();
    let (refined, p) = h.state().last_frame().unwrap();
    assert_eq!((refined, p), (full, None), "refined at full resolution");
    let builds = h.state().gpu_pass_builds().expect("GPU frames");
    assert_eq!(builds, 2, "full and preview passes");
    let again = drag_until_preview(&mut h);
    assert_eq!(again, preview);
    h.event(button(false));
    h.step();
    assert_eq!(h.state().gpu_pass_builds(), Some(2), "a second drag builds nothing");
}
