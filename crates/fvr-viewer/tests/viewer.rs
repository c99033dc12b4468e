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
