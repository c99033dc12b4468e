//! The frame: what the last one was rendered from, and rendering the next
//! one when its [`FrameKey`] changed.
//!
//! A frame reads nearly all of the app (the settings, the view, the
//! spectrum on screen, the environment map) and writes its statistics and
//! errors back, so the rendering is a part of the app's methods here; the
//! state only frames use is [`FrameState`].

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use egui::{Rect, TextureId};
use fvr_core::io::percentile_window;
use fvr_core::renderer::TermWeight;
use fvr_core::sh::ShLighting;
use fvr_core::shading::{Scene, ShadingModel, Term};
use fvr_core::tonemap::{Colormap, ToneMap};
use fvr_core::{Image, ImageGeometry};
use fvr_gpu::GpuContext;

use super::jobs::Built;
use super::settings::{FrameKey, Settings};
use super::ViewerApp;
use crate::frames::{FrameInput, Frames, NativeTexture};

/// Percentiles of the auto window (`fvr render`'s PNG default).
const AUTO_PERCENTILES: (f64, f64) = (0.5, 99.5);

/// eframe's wgpu device, which GPU frames share (none: the CPU renders).
pub(crate) struct Device {
    pub render_state: Option<egui_wgpu::RenderState>,
    pub gpu: Option<Arc<GpuContext>>,
}

impl Device {
    /// `render_state`'s device wrapped for fvr-gpu.
    pub fn new(render_state: Option<egui_wgpu::RenderState>) -> Self {
        let gpu = render_state.as_ref().map(|rs| {
            Arc::new(GpuContext::from_shared(
                rs.instance.clone(),
                rs.adapter.clone(),
                rs.device.clone(),
                rs.queue.clone(),
            ))
        });
        Self { render_state, gpu }
    }
}

/// The frames of the spectrum on screen and what the last one was
/// rendered from.
pub(crate) struct FrameState {
    pub frames: Option<Frames>,
    pub native: NativeTexture,
    /// The term weights of the frame's scene (one per term volume).
    pub weights: Vec<TermWeight>,
    /// The scene the frame is weighted for (see [`FrameState::update_scene`]).
    pub scene: Scene,
    pub tone: Option<(ToneMap, (f32, f32), f64, Colormap)>,
    pub last_key: Option<FrameKey>,
    pub texture: Option<TextureId>,
    /// Where the image is drawn, in points.
    pub image_rect: Rect,
    /// The auto window's readback.
    pub readback: Image,
    /// The next frame sets the window to its percentiles.
    pub auto_window: bool,
    /// The frame scene's environment is this load at this strength.
    pub env_applied: Option<(u64, f64)>,
}

impl FrameState {
    /// No frames yet; `scene` is the first frame scene.
    pub fn new(scene: Scene) -> Self {
        Self {
            frames: None,
            native: NativeTexture::default(),
            weights: Vec::new(),
            scene,
            tone: None,
            last_key: None,
            texture: None,
            image_rect: Rect::NOTHING,
            readback: Image::new(1, 1),
            auto_window: true,
            env_applied: None,
        }
    }

    /// A new spectrum with `terms` term volumes: new frames, weights and
    /// window.
    pub fn new_spectrum(&mut self, terms: usize) {
        // A new spectrum has a new value range: window it once.
        self.auto_window = true;
        self.frames = None;
        self.weights.clear();
        self.weights.resize(terms, TermWeight::constant(0.0));
        self.last_key = None;
    }

    /// The tone map of the settings (rebuilt only when they change: it
    /// holds the colormap's table).
    fn tone_map(&mut self, settings: &Settings) -> Result<(), String> {
        let window = settings.window.unwrap_or((0.0, 1.0));
        let (gamma, colormap) = (settings.gamma, settings.colormap);
        if self
            .tone
            .as_ref()
            .is_some_and(|(_, w, g, c)| *w == window && *g == gamma && *c == colormap)
        {
            return Ok(());
        }
        let tone = ToneMap::new(window, gamma, colormap).map_err(|e| format!("tone map: {e}"))?;
        self.tone = Some((tone, window, gamma, colormap));
        Ok(())
    }

    /// Fills the frame's scene: the built model, smoothing (and baked
    /// lights) of `b` with the settings' per-frame weights, so the terms on
    /// screen always serve it while new ones are being built; `environment`
    /// is the map in use. Allocates nothing after the first frame.
    fn update_scene(&mut self, b: &Built, s: &Settings, environment: Option<&(PathBuf, ShLighting, u64)>) {
        let fs = &mut self.scene;
        fs.model = b.scene.model;
        fs.smoothing = b.scene.smoothing;
        fs.noise_floor = b.scene.noise_floor;
        fs.ambient = s.ambient;
        fs.diffuse = s.diffuse;
        fs.depth_cue = s.depth_cue;
        fs.lights.clear();
        if b.terms.terms().contains(&Term::Baked) {
            fs.lights.extend_from_slice(&b.scene.lights);
        } else {
            fs.lights.extend_from_slice(&s.lights);
        }
        // The environment lights SH frames only; its scaled projection is
        // rebuilt when the map or its strength changes, not per frame.
        let env = match (environment, fs.model) {
            (Some((_, sh, n)), ShadingModel::Sh { .. }) => Some((*n, s.environment_strength, sh)),
            _ => None,
        };
        let key = env.map(|(n, k, _)| (n, k));
        if key != self.env_applied {
            fs.environment = env.and_then(|(_, k, sh)| {
                let c = sh.coefficients().iter().map(|c| c * k).collect();
                ShLighting::from_coefficients(sh.order(), c).ok()
            });
            self.env_applied = key;
        }
    }
}

impl ViewerApp {
    /// The image geometry for a display rect of `rect` points, at the
    /// render scale times `preview` (the same view, fewer pixels).
    fn geometry(&self, rect: Rect, pixels_per_point: f32, preview: Option<f32>) -> Option<ImageGeometry> {
        let b = self.jobs.built.as_ref()?;
        let scale = pixels_per_point * self.settings.render_scale * preview.unwrap_or(1.0);
        let w = ((rect.width() * scale).round() as usize).clamp(8, 4096);
        let h = ((rect.height() * scale).round() as usize).clamp(8, 4096);
        let p = 2.0 * b.spectrum.bounding_radius() / w.min(h) as f64 / self.interaction.zoom;
        ImageGeometry::new(w, h, p).ok()
    }

    /// Renders a frame when anything it depends on changed (or `force`);
    /// returns the time that took (the renderer's part of the frame, with
    /// any renderer rebuild, upload or auto-window readback it needed).
    pub(super) fn render_if_needed(&mut self, ctx: &egui::Context, rect: Rect, force: bool) -> Duration {
        let t = Instant::now();
        let before = self.stats.rendered;
        self.render_step(ctx, rect, force);
        if self.stats.rendered > before {
            t.elapsed()
        } else {
            Duration::ZERO
        }
    }

    fn render_step(&mut self, ctx: &egui::Context, rect: Rect, force: bool) {
        let preview = self.interaction.preview_scale(self.settings.drag_preview);
        let Some(geometry) = self.geometry(rect, ctx.pixels_per_point(), preview) else {
            return;
        };
        let gpu = self.device.gpu.as_ref();
        if self
            .jobs
            .ensure_frames(&mut self.frame.frames, geometry, self.settings.backend, gpu)
        {
            self.frame.last_key = None;
        }
        if let Err(e) = self.frame.tone_map(&self.settings) {
            self.error = Some(e);
            return;
        }
        let (Some(b), Some(frames)) = (&self.jobs.built, &self.frame.frames) else {
            return;
        };
        let s = &self.settings;
        let environment = match (&self.environment.loaded, b.scene.model) {
            (Some((_, _, n)), ShadingModel::Sh { .. }) => Some((*n, s.environment_strength)),
            _ => None,
        };
        let orientation = &self.interaction.orientation;
        let key = FrameKey::new(s, b.generation, frames.is_gpu(), orientation, geometry, environment);
        if !force && self.frame.last_key == Some(key) && !frames.build_finished() {
            return;
        }
        let f = &mut self.frame;
        f.update_scene(b, s, self.environment.loaded.as_ref());
        if let Err(e) = b.terms.weights(&f.scene, &mut f.weights) {
            self.error = Some(format!("cannot weight the shading terms: {e}"));
            return;
        }
        let emission = b.terms.emission(&f.scene, &f.weights);
        let view = match self.interaction.orientation.view() {
            Ok(v) => v,
            Err(e) => {
                self.error = Some(format!("view: {e}"));
                return;
            }
        };
        let tone = &f.tone.as_ref().expect("built by tone_map").0;
        let device = match (&self.device.gpu, &self.device.render_state) {
            (Some(g), Some(rs)) => Some((g, rs)),
            _ => None,
        };
        let frames = f.frames.as_mut().expect("ensured above");
        let input = FrameInput {
            geometry,
            view: &view,
            emission: &emission,
            tone,
        };
        let started = Instant::now();
        match frames.render(device, &mut f.native, ctx, input) {
            Ok(r) => {
                f.texture = Some(r.texture);
                f.last_key = Some(key);
                let now = Instant::now();
                self.stats.clock.tick(now);
                self.stats.rendered += 1;
                // What was drawn: a preview only once its passes exist.
                let preview = preview.filter(|_| r.geometry == geometry);
                self.stats.preview = preview;
                self.stats.shown = r.geometry;
                let gpu = self.device.gpu.as_deref();
                if self.interaction.count_drag_frame(self.settings.drag_preview, preview) {
                    // The whole frame: render, tone map and upload on the
                    // CPU; record, submit and the GPU's work on the GPU.
                    if frames.wait(gpu).is_ok() {
                        self.interaction.judge_drag(started.elapsed());
                    }
                }
                if let Some(t) = frames.timings(gpu, false) {
                    self.stats.passes = t;
                }
                if f.auto_window {
                    f.auto_window = false;
                    self.auto_window_now();
                    ctx.request_repaint();
                }
            }
            Err(e) if frames.is_gpu() => {
                // The GPU cannot take this frame (a limit, memory): the CPU renders it.
                let generation = b.generation;
                self.jobs.gpu_refused = Some((generation, e));
                f.frames = None;
                f.last_key = None;
                ctx.request_repaint();
            }
            Err(e) => {
                self.error = Some(format!("rendering failed: {e}"));
            }
        }
    }

    /// Sets the window to the percentiles of the last frame (a readback on the GPU).
    pub(super) fn auto_window_now(&mut self) {
        let gpu = self.device.gpu.as_deref();
        let f = &mut self.frame;
        let Some(frames) = f.frames.as_mut() else { return };
        match frames.read_image(gpu, &mut f.readback) {
            Ok(()) => {
                let (lo, hi) = AUTO_PERCENTILES;
                self.settings.window = Some(percentile_window(f.readback.data(), lo, hi));
            }
            Err(e) => self.error = Some(format!("auto window: cannot read the frame back: {e}")),
        }
    }
}
