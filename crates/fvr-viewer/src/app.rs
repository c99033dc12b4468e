//! The eframe app: the side panel, the status bar, the image with its
//! interaction, and the bookkeeping that decides what a frame must redo.
//!
//! What a change costs decides where it goes:
//!
//! * the view, the light (for models that are not baked), `ka`, `kd`, the
//!   depth cue and the tone map are per-frame weights and constants: the
//!   next frame renders them;
//! * the shading model, the smoothing, the kernel or tolerance (and the
//!   light of a baked model, once its drag ends) need new term volumes and
//!   a new spectrum: a background job ([`crate::worker`]) builds them while
//!   the old image stays on screen.
//!
//! A frame is rendered only when its [`FrameKey`](settings::FrameKey)
//! (everything the image depends on) differs from the last one drawn, so
//! an idle viewer costs nothing; egui repaints on input, so a drag renders
//! every frame.
//!
//! ## Where each part is
//! This module holds the app and its frame loop ([`ViewerApp::show`]):
//! poll the background jobs, draw the panels, apply the [`Command`]s they
//! return, handle the pointer on the image, render, draw. Its parts:
//!
//! * [`settings`]: the [`Settings`] and the keys that sort a change into
//!   a rebuild ([`BuildKey`](settings::BuildKey)) or a new frame;
//! * [`crate::interaction`] (beside [`crate::arcball`]): the view, zoom,
//!   light drag and gizmo;
//! * [`jobs`]: submitting to and polling the worker and the environment
//!   map loader, and applying what they finish;
//! * [`render`]: the frames and rendering the next one;
//! * [`panels`]: one module per panel (controls, lights, export, status);
//! * [`screenshot`]: `fvr view --screenshot`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egui::{Align2, Color32, FontId, Pos2, Rect, Vec2};
use fvr_core::{DVec3, Image, ImageGeometry, View};

use crate::frames::Frames;
use crate::interaction::Interaction;
use crate::worker::VolumeSource;
use crate::ViewerOptions;

mod jobs;
mod panels;
mod render;
mod screenshot;
mod settings;

use jobs::{Environment, Jobs};
use panels::status::{self, Stats};
use panels::{controls, export, lights, Command};
use render::{Device, FrameState};
pub(crate) use screenshot::Outcome;
use screenshot::Screenshot;
pub use settings::{DragPreview, Settings, MAX_LIGHTS};

/// The interactive viewer. Build it with [`ViewerApp::new`] from eframe's
/// creation context (a window from [`crate::run`], or egui_kittest's harness).
pub struct ViewerApp {
    /// What the user controls (the side panel edits it).
    settings: Settings,
    /// The view, the zoom and the drag on the image.
    interaction: Interaction,
    /// eframe's device, shared with GPU frames.
    device: Device,
    /// The preprocessing jobs and what they built.
    jobs: Jobs,
    /// The environment map's loading.
    environment: Environment,
    /// The frames and what the last one was rendered from.
    frame: FrameState,
    /// What the status bar shows about frames.
    stats: Stats,
    /// The side panel's text fields and the export's message.
    controls: controls::State,
    /// The last error (a file that cannot be read, a failed rebuild).
    error: Option<String>,
    shot: Option<Screenshot>,
    outcome: Outcome,
}

impl ViewerApp {
    /// The viewer for `options`; starts loading the volume at once. With a
    /// wgpu render state in `cc`, its device becomes the GPU backend's.
    pub fn new(cc: &eframe::CreationContext<'_>, options: ViewerOptions) -> Self {
        Self::from_parts(cc.egui_ctx.clone(), cc.wgpu_render_state.clone(), options)
    }

    /// The viewer on `egui_ctx` (which the background jobs wake) with
    /// `render_state`'s device for GPU frames, or the CPU without one: for
    /// hosts other than eframe's window, such as egui_kittest's harness,
    /// which then call [`ViewerApp::show`] every frame.
    pub fn from_parts(
        egui_ctx: egui::Context,
        render_state: Option<egui_wgpu::RenderState>,
        options: ViewerOptions,
    ) -> Self {
        Self::with_outcome(egui_ctx, render_state, options, Outcome::default())
    }

    pub(crate) fn with_outcome(
        egui_ctx: egui::Context,
        render_state: Option<egui_wgpu::RenderState>,
        options: ViewerOptions,
        outcome: Outcome,
    ) -> Self {
        let view = fvr_core::defaults::view();
        let settings = Settings::new(&options, &view);
        let controls = controls::State {
            file_field: match &options.source {
                VolumeSource::File(p) => p.display().to_string(),
                _ => String::new(),
            },
            ..controls::State::default()
        };
        let mut app = Self {
            frame: FrameState::new(settings.scene(1.0)),
            settings,
            interaction: Interaction::new(&view),
            device: Device::new(render_state),
            jobs: Jobs::new(egui_ctx, options.cache.clone()),
            environment: Environment::default(),
            stats: Stats::default(),
            controls,
            error: None,
            shot: Screenshot::new(&options),
            outcome,
        };
        app.open(options.source);
        app
    }

    /// Loads `source` in the background; the current volume stays on
    /// screen until it is ready, and stays if it cannot be read.
    pub fn open(&mut self, source: VolumeSource) {
        self.jobs.open(source, &self.settings, self.device.gpu.as_ref());
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The settings, to change (the next frame applies them).
    pub fn settings_mut(&mut self) -> &mut Settings {
        &mut self.settings
    }

    /// Whether a volume is loading, term volumes or frame passes are being
    /// built, or an environment map is being read.
    pub fn busy(&self) -> bool {
        self.jobs.busy() || self.environment.busy() || self.frame.frames.as_ref().is_some_and(Frames::building)
    }

    /// Whether a volume is loading or term volumes are being built (a
    /// background job of the preprocessing).
    pub fn preprocessing(&self) -> bool {
        self.jobs.busy()
    }

    /// Whether an image has been rendered.
    pub fn has_image(&self) -> bool {
        self.frame.texture.is_some()
    }

    /// Frames rendered so far.
    pub fn frames_rendered(&self) -> u64 {
        self.stats.rendered
    }

    /// The current view.
    pub fn view(&self) -> View {
        self.interaction
            .orientation
            .view()
            .unwrap_or_else(|_| fvr_core::defaults::view())
    }

    /// The selected light's direction (world, towards the light): the one a
    /// right-drag moves.
    pub fn light_direction(&self) -> DVec3 {
        self.settings.selected().direction
    }

    /// The environment map lighting SH frames now, if one is loaded.
    pub fn environment(&self) -> Option<&Path> {
        self.environment.loaded.as_ref().map(|(p, _, _)| p.as_path())
    }

    /// The last completed action's message (an export).
    pub fn message(&self) -> Option<&str> {
        self.controls.export.message.as_deref()
    }

    /// The size of the last frame rendered, and whether it was a drag
    /// preview (a fraction of the render scale).
    pub fn last_frame(&self) -> Option<(ImageGeometry, Option<f32>)> {
        self.frame.last_key.map(|_| (self.stats.shown, self.stats.preview))
    }

    /// GPU frame passes built for the spectrum on screen (`None` on the CPU).
    pub fn gpu_pass_builds(&self) -> Option<u32> {
        match &self.frame.frames {
            Some(Frames::Gpu(f)) => Some(f.builds()),
            _ => None,
        }
    }

    /// Saves the frame on screen: `.png` as shown (window, gamma,
    /// colormap), `.exr` and `.npy` the projection's values (`f32`, world
    /// units). Returns what was written; errors name the file.
    pub fn export(&mut self, path: &Path) -> Result<String, String> {
        let gpu = self.device.gpu.as_deref();
        let result = export::save(self.frame.frames.as_mut(), gpu, &self.settings, path);
        match &result {
            Ok(m) => {
                self.controls.export.message = Some(m.clone());
                self.error = None;
            }
            Err(e) => self.error = Some(e.clone()),
        }
        result
    }

    /// The last error (a file that cannot be read, a failed rebuild).
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Where the image is drawn, in points.
    pub fn image_rect(&self) -> Rect {
        self.frame.image_rect
    }

    /// "GPU" or "CPU": where frames run now (`None` before the first).
    pub fn backend_in_use(&self) -> Option<&'static str> {
        self.frame
            .frames
            .as_ref()
            .map(|f| if f.is_gpu() { "GPU" } else { "CPU" })
    }

    /// The term volumes of the spectrum on screen.
    pub fn term_count(&self) -> Option<usize> {
        self.jobs.built.as_ref().map(|b| b.terms.terms().len())
    }

    /// The last frame's projection values (read back from the GPU).
    pub fn projection(&mut self) -> Option<Image> {
        let gpu = self.device.gpu.clone();
        let frames = self.frame.frames.as_mut()?;
        let mut out = Image::new(1, 1);
        frames.read_image(gpu.as_deref(), &mut out).ok()?;
        Some(out)
    }

    /// The status bar's text: frame rate, drag preview, per-pass times,
    /// backend and adapter, term set, kernel, spectral memory, predicted error.
    pub fn status_text(&self) -> String {
        status::text(&self.status())
    }

    /// What the status bar reads.
    fn status(&self) -> status::Status<'_> {
        status::Status {
            stats: &self.stats,
            frames: self.frame.frames.as_ref(),
            gpu: self.device.gpu.as_ref(),
            gpu_refused: self.jobs.gpu_refused.as_ref().map(|(_, e)| e.as_str()),
            backend: self.settings.backend,
            built: self.jobs.built.as_ref(),
        }
    }

    /// Polls the background jobs and takes dropped files.
    fn housekeeping(&mut self, ctx: &egui::Context) {
        self.poll_jobs(ctx);
        if self.busy() {
            ctx.request_repaint_after(Duration::from_millis(100));
        }
        // An empty list collects without allocating.
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        });
        for file in dropped {
            self.controls.file_field = file.display().to_string();
            self.open(VolumeSource::File(file));
        }
    }

    /// The side panel, given what it shows; returns what it asks for.
    fn controls(&mut self, ui: &mut egui::Ui) -> Vec<Command> {
        let shown = controls::Shown {
            error: self.error.as_deref(),
            progress: self.jobs.busy().then(|| self.jobs.progress()),
            built_smoothing: self.jobs.built.as_ref().map(|b| b.scene.smoothing),
            built_noise_floor: self.jobs.built.as_ref().map(|b| b.scene.noise_floor),
            environment: lights::EnvStatus {
                busy: self.environment.busy(),
                loaded: self.environment.loaded.is_some(),
            },
            notes: &self.jobs.notes,
        };
        controls::ui(ui, &mut self.settings, &mut self.controls, &shown)
    }

    /// Carries out what a panel asked for.
    fn apply(&mut self, command: Command) {
        match command {
            Command::Open(source) => self.open(source),
            Command::DismissError => self.error = None,
            Command::ResetView => self.interaction.reset_view(),
            Command::ResetLights => self.settings.reset_lights(),
            Command::AutoWindow => self.auto_window_now(),
            Command::Export(path) => {
                // The outcome shows as the message or the error.
                let _ = self.export(&path);
            }
        }
    }
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.show(ui, frame.info().cpu_usage);
    }
}

impl ViewerApp {
    /// One frame of the viewer in `ui` (the whole window); `frame_cpu` is
    /// the host's CPU time of the previous frame, for the status bar.
    pub fn show(&mut self, ui: &mut egui::Ui, frame_cpu: Option<f32>) {
        let t0 = Instant::now();
        self.stats.frame_cpu = frame_cpu;
        // The panels, the gizmo and a light drag address the selected light:
        // settings changed through `settings_mut` keep at least one.
        if self.settings.lights.is_empty() {
            self.settings.lights.push(fvr_core::defaults::light(&self.view()));
            self.settings.selected_light = 0;
        }
        let ctx = ui.ctx().clone();
        self.housekeeping(&ctx);

        egui::Panel::bottom("fvr status").show(ui, |ui| status::ui(ui, &self.status()));
        let mut commands = Vec::new();
        egui::Panel::left("fvr controls")
            .resizable(true)
            .default_size(250.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| commands = self.controls(ui));
            });
        // Before the image: what the panel asked for shows in this frame's
        // image, and the panel shows its outcome in the next frame.
        if !commands.is_empty() {
            for command in commands {
                self.apply(command);
            }
            ctx.request_repaint();
        }
        let mut render = Duration::ZERO;
        let mut rendered = false;
        egui::CentralPanel::no_frame().show(ui, |ui| {
            let rect = ui.available_rect_before_wrap();
            self.frame.image_rect = rect;
            self.screenshot_drag();
            self.interaction
                .interact(ui, rect, &mut self.settings.lights, self.settings.selected_light);
            let before = self.stats.rendered;
            render = self.render_if_needed(&ctx, rect, self.shot.is_some());
            rendered = self.stats.rendered > before;
            let painter = ui.painter_at(rect);
            painter.rect_filled(rect, 0.0, Color32::BLACK);
            if let Some(tex) = self.frame.texture {
                let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
                painter.image(tex, rect, uv, Color32::WHITE);
                self.interaction
                    .light_gizmo(&painter, rect, &self.settings.lights, self.settings.selected_light);
            } else {
                let what = match &self.jobs.loading {
                    Some(src) => format!("loading {}", src.describe()),
                    None => "no volume".to_string(),
                };
                painter.text(
                    rect.center(),
                    Align2::CENTER_CENTER,
                    what,
                    FontId::proportional(16.0),
                    Color32::GRAY,
                );
            }
            if self.jobs.busy() && self.frame.texture.is_some() {
                let p = self.jobs.progress();
                let bar = Rect::from_min_size(
                    rect.left_bottom() + Vec2::new(12.0, -30.0),
                    Vec2::new(rect.width().min(420.0) - 24.0, 18.0),
                );
                ui.put(
                    bar,
                    egui::ProgressBar::new(p.fraction).text(format!(
                        "rebuilding: {} {:.0}%",
                        p.stage,
                        100.0 * p.fraction
                    )),
                );
            }
        });
        // Frames not rendered while the image changes continuously still
        // get their GPU timestamps once it settles.
        if !rendered {
            let gpu = self.device.gpu.clone();
            if let Some(t) = self.frame.frames.as_mut().and_then(|f| f.timings(gpu.as_deref(), true)) {
                self.stats.passes = t;
            }
        }
        let overhead = t0.elapsed().saturating_sub(render);

        if rendered {
            self.stats.overhead = overhead;
        }
        self.screenshot_step(&ctx, rendered, render, overhead);
    }
}
