//! # fvr-viewer: the interactive Fourier volume renderer
//!
//! An eframe (egui) window on a volume: drag to rotate, right-drag (or
//! shift-drag) to move the light, scroll to zoom, double-click to reset;
//! a side panel for the shading model, its weights, the kernel and the
//! tone map; a status bar with the frame rate, the per-pass frame times,
//! the backend, the spectral memory and the plan's predicted error.
//!
//! ## One device for the UI and the frames
//! eframe's wgpu device is created here ([`wgpu_setup`]) with the adapter's
//! own limits (wgpu's defaults cap 3D textures at 2048 texels a side and
//! storage bindings at 128 MiB, too small for the brain's spectrum) and
//! with timestamp queries where the adapter has them, and wrapped with
//! [`fvr_gpu::GpuContext::from_shared`]. The frame's passes then render
//! into a texture egui draws directly: no readback, no copy. Without a
//! wgpu render state, or when the GPU refuses the plan, the CPU renderer
//! draws instead (`fvr_core::renderer::Renderer`, uploaded as an egui
//! texture).
//!
//! ## Where work happens
//! The view, the light, `ka`, `kd`, the depth cue and the tone map are
//! per-frame: moving them renders the next frame. The shading model, the
//! smoothing and the kernel need new term volumes: a background thread
//! builds them with a progress bar while the old image stays on screen.
//! Nothing renders while nothing changes.
//!
//! ```no_run
//! let options = fvr_viewer::ViewerOptions::default(); // the bundled head
//! fvr_viewer::run(options)?;
//! # Ok::<(), fvr_viewer::ViewerError>(())
//! ```

use std::path::PathBuf;
use std::sync::Arc;

use fvr_core::shading::ShadingModel;
use thiserror::Error;

mod app;
pub mod arcball;
mod environment;
mod frames;
mod interaction;
mod worker;

pub use app::{DragPreview, Settings, ViewerApp, MAX_LIGHTS};
pub use worker::VolumeSource;

/// Where frames are computed: the backend choice of every front end. In
/// the viewer `gpu` uses eframe's adapter even when it is a software one,
/// and a plan the GPU refuses renders on the CPU with the reason in the
/// status line (a window has no command line to fail to).
pub use fvr_gpu::Backend;

/// What [`run`] opens.
#[derive(Debug, Clone)]
pub struct ViewerOptions {
    /// The volume (default: the bundled head).
    pub source: VolumeSource,
    /// Where frames run.
    pub backend: Backend,
    /// The shading model to start with (default SH order 2, as `fvr render`).
    pub model: ShadingModel,
    /// Rendered pixels per screen pixel at the start, `(0, 1]`.
    pub render_scale: f32,
    /// Save the window's content here after [`ViewerOptions::frames`]
    /// frames and exit (`fvr view --screenshot`).
    pub screenshot: Option<PathBuf>,
    /// Frames to render before the screenshot (each one a full render).
    pub frames: u32,
    /// With a screenshot: every frame but the last turns the view as a
    /// left-drag does (the drag preview applies), so the reported frame
    /// rate is the one while dragging; the last frame refines.
    pub drag: bool,
    /// The window's inner size in points.
    pub window_size: [f32; 2],
    /// Where spectra are looked up before they are built and written after
    /// (`None`: always built). Entries are shared with `fvr render`.
    pub cache: Option<fvr_core::cache::SpectralCache>,
}

impl Default for ViewerOptions {
    fn default() -> Self {
        Self {
            source: VolumeSource::Bundled,
            backend: Backend::Auto,
            model: ShadingModel::Sh { order: 2 },
            render_scale: 1.0,
            screenshot: None,
            frames: 10,
            drag: false,
            window_size: [1100.0, 720.0],
            cache: None,
        }
    }
}

impl ViewerOptions {
    /// Options for `path`, or the bundled head when `None`.
    pub fn new(path: Option<PathBuf>) -> Self {
        Self {
            source: path.map_or(VolumeSource::Bundled, VolumeSource::File),
            ..Self::default()
        }
    }
}

/// Why the viewer could not run (or, with a screenshot, finish).
#[derive(Debug, Error)]
pub enum ViewerError {
    /// `frames` is 0, or below 3 with `drag`.
    #[error("--frames {0}: at least {1} frames must be rendered before the screenshot")]
    BadFrames(u32, u32),
    /// The screenshot's file name does not end in `.png`.
    #[error("--screenshot {0}: the file name must end in .png")]
    ScreenshotFormat(PathBuf),
    /// eframe could not open the window or its wgpu device.
    #[error("cannot open the viewer window: {0}")]
    Window(String),
    /// A screenshot run ended without an image (the volume could not be read, ...).
    #[error("no image to take a screenshot of: {0}")]
    NoImage(String),
    /// The screenshot could not be written.
    #[error("cannot write the screenshot {}: {message}", .path.display())]
    Screenshot {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A screenshot run's window closed before the screenshot was taken.
    #[error("the window closed before the screenshot was taken")]
    Closed,
}

/// The wgpu setup of the viewer's device, shared by egui and fvr-gpu: the
/// adapter's own limits and, where it has them, timestamp queries (per-pass
/// GPU times in the status bar). `prefer_software` picks a software
/// adapter (lavapipe) first, for reproducible tests. `WGPU_ADAPTER_NAME`
/// (a substring of the adapter's name) picks the adapter, as in
/// `fvr render` and wgpu's own tools; `WGPU_BACKEND` limits the backends.
pub fn wgpu_setup(prefer_software: bool) -> egui_wgpu::WgpuSetup {
    let mut setup = egui_wgpu::WgpuSetupCreateNew::without_display_handle();
    setup
        .instance_descriptor
        .backends
        .remove(wgpu::Backends::BROWSER_WEBGPU);
    setup.device_descriptor = Arc::new(|adapter: &wgpu::Adapter| wgpu::DeviceDescriptor {
        label: Some("fvr viewer device (egui and fvr-gpu)"),
        required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
        required_limits: adapter.limits(),
        ..Default::default()
    });
    let by_name = std::env::var("WGPU_ADAPTER_NAME").ok().map(|n| n.to_lowercase());
    if prefer_software || by_name.is_some() {
        setup.native_adapter_selector = Some(Arc::new(move |adapters, _surface| {
            if let Some(name) = &by_name {
                return adapters
                    .iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(name))
                    .cloned()
                    .ok_or_else(|| {
                        let seen: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
                        format!("WGPU_ADAPTER_NAME={name:?} matches no adapter; adapters seen: {seen:?}")
                    });
            }
            let rank = |a: &wgpu::Adapter| {
                let info = a.get_info();
                (
                    u32::from(info.device_type != wgpu::DeviceType::Cpu),
                    u32::from(info.backend != wgpu::Backend::Vulkan),
                )
            };
            adapters
                .iter()
                .min_by_key(|a| rank(a))
                .cloned()
                .ok_or_else(|| "no wgpu adapter found".to_string())
        }));
    }
    egui_wgpu::WgpuSetup::CreateNew(setup)
}

/// eframe's options for the viewer window: wgpu with [`wgpu_setup`]; no
/// vsync for a screenshot run, so its frame rate is the renderer's.
pub fn native_options(options: &ViewerOptions) -> eframe::NativeOptions {
    let mut wgpu_options = egui_wgpu::WgpuConfiguration {
        wgpu_setup: wgpu_setup(false),
        ..Default::default()
    };
    if options.screenshot.is_some() {
        wgpu_options.surface.present_mode = wgpu::PresentMode::AutoNoVsync;
    }
    eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("fvr: Fourier volume rendering")
            .with_inner_size(options.window_size)
            .with_drag_and_drop(true),
        renderer: eframe::Renderer::Wgpu,
        wgpu_options,
        ..Default::default()
    }
}

/// Opens the viewer window on `options.source` and returns when it is
/// closed. With [`ViewerOptions::screenshot`] it renders
/// [`ViewerOptions::frames`] frames, saves the window's content, prints a
/// line with the frame rate, and closes.
pub fn run(options: ViewerOptions) -> Result<(), ViewerError> {
    if let Some(path) = &options.screenshot {
        let least = if options.drag { 3 } else { 1 };
        if options.frames < least {
            return Err(ViewerError::BadFrames(options.frames, least));
        }
        let png = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !png {
            return Err(ViewerError::ScreenshotFormat(path.clone()));
        }
    }
    let outcome = app::Outcome::default();
    let screenshot = options.screenshot.is_some();
    let native = native_options(&options);
    let sink = Arc::clone(&outcome);
    eframe::run_native(
        "fvr",
        native,
        Box::new(move |cc| {
            let app = ViewerApp::with_outcome(cc.egui_ctx.clone(), cc.wgpu_render_state.clone(), options, sink);
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| ViewerError::Window(e.to_string()))?;
    if !screenshot {
        return Ok(());
    }
    let result = outcome.lock().ok().and_then(|mut o| o.take());
    match result {
        Some(Ok(report)) => {
            use std::io::Write as _;
            let _ = writeln!(std::io::stdout().lock(), "{report}");
            Ok(())
        }
        Some(Err(e)) => Err(e),
        None => Err(ViewerError::Closed),
    }
}
