//! The two ways a frame reaches the screen.
//!
//! * GPU: [`GpuRenderer`] on eframe's own device renders and tone-maps into
//!   its `rgba8unorm` output texture, which is registered once with
//!   egui_wgpu's renderer as a native texture and drawn by egui's pass in
//!   the same queue: no readback, no copy. The registration is updated
//!   only when a new renderer (a new geometry or spectrum) replaces the
//!   texture.
//! * CPU: [`Renderer<f32>`] into an [`Image`], tone-mapped on the CPU with
//!   the same [`ToneMap`] and uploaded as an egui texture.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::sync::Arc;

use egui::{Color32, ColorImage, TextureHandle, TextureId, TextureOptions};
use fvr_core::renderer::{Emission, FrameTimings, Renderer};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::tonemap::ToneMap;
use fvr_core::{Image, ImageGeometry, View};
use fvr_gpu::{GpuContext, GpuFrameTimings, GpuRenderer, GpuSpectrum};

/// How the display texture is filtered when egui scales it.
const FILTER: wgpu::FilterMode = wgpu::FilterMode::Linear;

/// Renders every this many frames wait for the GPU's timestamps while the
/// image is changing continuously (reading them waits for the frame, so
/// not every frame; when the image settles they are read once more).
pub(crate) const TIMING_EVERY: u32 = 30;

/// What the last frame cost.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) enum PassTimes {
    /// Nothing measured yet.
    #[default]
    None,
    /// CPU stages (wall time).
    Cpu(FrameTimings),
    /// GPU passes (timestamps).
    Gpu(GpuFrameTimings),
}

/// Renderers a [`GpuFrames`] keeps: the full-resolution one and the drag
/// preview's, so starting and ending a drag switches passes instead of
/// building them.
const KEPT_RENDERERS: usize = 2;

/// The GPU frame: eframe's device wrapped for fvr-gpu, the uploaded
/// spectrum and renderers for the geometries in use (the first is the
/// current one, the others by last use).
///
/// Passes for a new image size take a while to build (pipelines are
/// compiled: about 2 s on lavapipe), so once one renderer exists the
/// others are built on a background thread while the current one keeps
/// drawing at its own geometry (egui scales its texture to the rect).
pub(crate) struct GpuFrames {
    spectrum: Arc<GpuSpectrum>,
    renderers: Vec<GpuRenderer>,
    building: Option<Build>,
    /// Passes built since the spectrum was installed (the status bar's
    /// evidence that drags and zooms reuse them).
    builds: u32,
    /// Renders since the timestamps were last read.
    since_timing: u32,
    /// The last frame's timestamps are unread.
    timing_due: bool,
}

/// A renderer being built on a background thread.
struct Build {
    geometry: ImageGeometry,
    rx: Receiver<Result<GpuRenderer, String>>,
    /// Set by the thread when it has sent its result.
    done: Arc<AtomicBool>,
}

/// The CPU frame: renderer, image and the egui texture it is uploaded to.
pub(crate) struct CpuFrames {
    renderer: Renderer<f32>,
    image: Image,
    texture: Option<TextureHandle>,
    timings: FrameTimings,
}

/// One of the two.
pub(crate) enum Frames {
    /// Both boxed: each holds kilobytes of renderer state inline, and the
    /// app keeps one of them in an `Option`.
    Gpu(Box<GpuFrames>),
    Cpu(Box<CpuFrames>),
}

/// Display texture state shared by GPU frames across renderers: the id
/// under which egui_wgpu knows the output texture.
#[derive(Default)]
pub(crate) struct NativeTexture {
    id: Option<TextureId>,
}

impl NativeTexture {
    /// Points egui's texture at `view` (registering it the first time).
    fn point_at(&mut self, render_state: &egui_wgpu::RenderState, view: &wgpu::TextureView) -> TextureId {
        let mut egui_renderer = render_state.renderer.write();
        match self.id {
            Some(id) => {
                egui_renderer.update_egui_texture_from_wgpu_texture(&render_state.device, view, FILTER, id);
                id
            }
            None => {
                let id = egui_renderer.register_native_texture(&render_state.device, view, FILTER);
                self.id = Some(id);
                id
            }
        }
    }
}

impl GpuFrames {
    pub fn new(spectrum: GpuSpectrum) -> Self {
        Self {
            spectrum: Arc::new(spectrum),
            renderers: Vec::with_capacity(KEPT_RENDERERS + 1),
            building: None,
            builds: 0,
            since_timing: 0,
            timing_due: false,
        }
    }

    /// Passes built so far (one per new image size or FFT grid).
    pub fn builds(&self) -> u32 {
        self.builds
    }

    /// Whether passes are being built in the background.
    pub fn building(&self) -> bool {
        self.building.is_some()
    }

    /// Whether a background build has finished and waits to be taken (the
    /// next frame should render, with it).
    pub fn build_finished(&self) -> bool {
        self.building.as_ref().is_some_and(|b| b.done.load(Ordering::Acquire))
    }

    /// Takes a finished background build into the kept renderers: first
    /// when it is for `wanted`, else behind the current one. Returns
    /// whether one was taken (or failed: the error).
    fn take_build(&mut self, wanted: ImageGeometry) -> Result<bool, String> {
        let Some(b) = &self.building else { return Ok(false) };
        let built = match b.rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Empty) => return Ok(false),
            Err(TryRecvError::Disconnected) => Err("the thread building the frame passes stopped".into()),
        };
        let geometry = b.geometry;
        self.building = None;
        let r = built?;
        self.builds += 1;
        let at = if geometry == wanted {
            0
        } else {
            self.renderers.len().min(1)
        };
        self.renderers.insert(at, r);
        self.renderers.truncate(KEPT_RENDERERS);
        Ok(true)
    }

    /// Makes the renderer for `geometry` the current one: a kept renderer
    /// of that geometry, one moved in place (a zoom that keeps its FFT
    /// grid), a finished background build, or new passes: built here for
    /// the first frame, else in the background while the current renderer
    /// goes on at its own geometry. Returns whether the current renderer
    /// changed (the display texture must be repointed).
    fn select(
        &mut self,
        ctx: &Arc<GpuContext>,
        geometry: ImageGeometry,
        repaint: &egui::Context,
    ) -> Result<bool, String> {
        let before = self.renderers.first().map(|r| r.output_view().clone());
        let changed = |frames: &Self| match (&before, frames.renderers.first()) {
            (Some(a), Some(b)) => a != b.output_view(),
            _ => true,
        };
        self.take_build(geometry)?;
        if let Some(i) = self.renderers.iter().position(|r| r.geometry() == geometry) {
            let r = self.renderers.remove(i);
            self.renderers.insert(0, r);
            return Ok(changed(self));
        }
        if let Some(i) = self.renderers.iter_mut().position(|r| r.set_geometry(geometry)) {
            let r = self.renderers.remove(i);
            self.renderers.insert(0, r);
            return Ok(changed(self));
        }
        if self.renderers.is_empty() {
            let r = GpuRenderer::new(ctx, &self.spectrum, geometry).map_err(|e| e.to_string())?;
            self.builds += 1;
            self.renderers.push(r);
            return Ok(true);
        }
        if self.building.as_ref().is_none_or(|b| b.geometry != geometry) {
            // A build for another geometry still running finishes unseen.
            let (tx, rx) = mpsc::channel();
            let done = Arc::new(AtomicBool::new(false));
            let (ctx, spectrum, repaint) = (Arc::clone(ctx), Arc::clone(&self.spectrum), repaint.clone());
            let flag = Arc::clone(&done);
            std::thread::Builder::new()
                .name("fvr-viewer frame passes".into())
                .spawn(move || {
                    let r = GpuRenderer::new(&ctx, &spectrum, geometry).map_err(|e| e.to_string());
                    let _ = tx.send(r);
                    flag.store(true, Ordering::Release);
                    repaint.request_repaint();
                })
                .map_err(|e| format!("cannot start a thread to build the frame passes: {e}"))?;
            self.building = Some(Build { geometry, rx, done });
        }
        Ok(changed(self))
    }

    /// The uploaded spectrum's bytes.
    pub fn bytes(&self) -> u64 {
        self.spectrum.bytes()
    }
}

impl CpuFrames {
    pub fn new(spectrum: Arc<SpectralVolume<f32>>, geometry: ImageGeometry) -> Self {
        let renderer = Renderer::new(spectrum, geometry);
        let image = renderer.new_image();
        Self {
            renderer,
            image,
            texture: None,
            timings: FrameTimings::default(),
        }
    }
}

/// What a frame shows: the image geometry, the view, the emission and the tone map.
pub(crate) struct FrameInput<'a> {
    pub geometry: ImageGeometry,
    pub view: &'a View,
    pub emission: &'a Emission<'a>,
    pub tone: &'a ToneMap,
}

/// The result of [`Frames::render`]: the texture to draw.
pub(crate) struct Rendered {
    pub texture: TextureId,
    /// The geometry rendered: the one asked for, or while its passes are
    /// built in the background, the current renderer's.
    pub geometry: ImageGeometry,
}

impl Frames {
    /// Whether frames run on the GPU.
    pub fn is_gpu(&self) -> bool {
        matches!(self, Frames::Gpu(_))
    }

    /// Whether GPU passes for another geometry have been built in the
    /// background and wait for the next frame.
    pub fn build_finished(&self) -> bool {
        matches!(self, Frames::Gpu(f) if f.build_finished())
    }

    /// Whether GPU passes are being built in the background.
    pub fn building(&self) -> bool {
        matches!(self, Frames::Gpu(f) if f.building())
    }

    /// Renders `input`'s view of its emission at its geometry through its tone map.
    ///
    /// A new geometry selects the GPU renderer for it (kept, moved in place
    /// or built: see [`GpuFrames::select`]) and repoints the egui texture;
    /// the CPU renderer reallocates its buffers. Otherwise nothing is
    /// allocated on the GPU path; the CPU path allocates the pixels egui
    /// takes ownership of.
    pub fn render(
        &mut self,
        gpu: Option<(&Arc<GpuContext>, &egui_wgpu::RenderState)>,
        native: &mut NativeTexture,
        egui_ctx: &egui::Context,
        input: FrameInput<'_>,
    ) -> Result<Rendered, String> {
        let FrameInput {
            geometry,
            view,
            emission,
            tone,
        } = input;
        match self {
            Frames::Gpu(f) => {
                let Some((ctx, render_state)) = gpu else {
                    return Err("GPU frames without a GPU device".into());
                };
                if f.select(ctx, geometry, egui_ctx)? {
                    native.point_at(render_state, f.renderers[0].output_view());
                    f.timing_due = false;
                }
                let r = &mut f.renderers[0];
                r.render(ctx, view, emission, Some(tone)).map_err(|e| e.to_string())?;
                f.since_timing += 1;
                f.timing_due = true;
                let id = match native.id {
                    Some(id) => id,
                    None => native.point_at(render_state, r.output_view()),
                };
                Ok(Rendered {
                    texture: id,
                    geometry: r.geometry(),
                })
            }
            Frames::Cpu(f) => {
                if f.renderer.geometry() != geometry {
                    f.renderer.set_geometry(geometry);
                    f.image = f.renderer.new_image();
                }
                let timings = f
                    .renderer
                    .render_emission(view, emission, &mut f.image)
                    .map_err(|e| e.to_string())?;
                let image = color_image(&f.image, tone);
                let texture = match &mut f.texture {
                    Some(tex) => {
                        tex.set(image, TextureOptions::LINEAR);
                        tex.id()
                    }
                    None => {
                        let tex = egui_ctx.load_texture("fvr frame", image, TextureOptions::LINEAR);
                        let id = tex.id();
                        f.texture = Some(tex);
                        id
                    }
                };
                f.timings = timings;
                Ok(Rendered { texture, geometry })
            }
        }
    }

    /// Waits until the last frame is done (on the GPU path; a CPU frame is
    /// done when [`Frames::render`] returns).
    pub fn wait(&self, gpu: Option<&GpuContext>) -> Result<(), String> {
        match self {
            Frames::Cpu(_) => Ok(()),
            Frames::Gpu(f) => match (gpu, f.renderers.first()) {
                (Some(ctx), Some(r)) => r.finish(ctx).map_err(|e| e.to_string()),
                _ => Ok(()),
            },
        }
    }

    /// The last frame's pass times: the CPU's stages, or the GPU's
    /// timestamps, read (waiting for the frame) when `idle` or every
    /// [`TIMING_EVERY`] frames; `None` when nothing new was read.
    pub fn timings(&mut self, gpu: Option<&GpuContext>, idle: bool) -> Option<PassTimes> {
        match self {
            Frames::Cpu(f) => Some(PassTimes::Cpu(f.timings)),
            Frames::Gpu(f) => {
                let (ctx, r) = (gpu?, f.renderers.first()?);
                if !f.timing_due || !(idle || f.since_timing >= TIMING_EVERY) {
                    return None;
                }
                f.timing_due = false;
                f.since_timing = 0;
                match r.timings(ctx) {
                    Ok(Some(t)) => Some(PassTimes::Gpu(t)),
                    _ => None,
                }
            }
        }
    }

    /// The last frame's projection values (a readback on the GPU path),
    /// for the auto window and file export.
    pub fn read_image(&mut self, gpu: Option<&GpuContext>, out: &mut Image) -> Result<(), String> {
        match self {
            Frames::Cpu(f) => {
                if out.width() != f.image.width() || out.height() != f.image.height() {
                    *out = Image::new(f.image.width(), f.image.height());
                }
                out.data_mut().copy_from_slice(f.image.data());
                Ok(())
            }
            Frames::Gpu(f) => {
                let (Some(ctx), Some(r)) = (gpu, f.renderers.first()) else {
                    return Err("no GPU frame rendered yet".into());
                };
                let g = r.geometry();
                if out.width() != g.width || out.height() != g.height {
                    *out = Image::new(g.width, g.height);
                }
                r.read_image(ctx, out).map_err(|e| e.to_string())
            }
        }
    }
}

/// `image` through `tone` as egui pixels: exactly [`ToneMap::rgba8`]'s
/// bytes (the PNG writer's and the GPU pass's definition), written
/// straight into the one allocation egui takes.
pub(crate) fn color_image(image: &Image, tone: &ToneMap) -> ColorImage {
    let q = |x: f64| (x * 255.0).round().clamp(0.0, 255.0) as u8;
    let pixels: Vec<Color32> = image
        .data()
        .iter()
        .map(|&v| {
            let [r, g, b] = tone.map(v);
            Color32::from_rgb(q(r), q(g), q(b))
        })
        .collect();
    ColorImage::new([image.width(), image.height()], pixels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fvr_core::tonemap::Colormap;

    #[test]
    fn color_image_is_the_tone_maps_bytes() {
        let data: Vec<f32> = (0..48).map(|i| (i as f32 - 10.0) * 0.37).collect();
        let image = Image::from_vec(8, 6, data.clone());
        for c in Colormap::ALL {
            let tone = ToneMap::new((-2.0, 9.0), 1.7, c).unwrap();
            let got = color_image(&image, &tone);
            let want = tone.rgba8(&data);
            assert_eq!(got.size, [8, 6]);
            let bytes: Vec<u8> = got.pixels.iter().flat_map(|p| p.to_array()).collect();
            assert_eq!(bytes, want, "{c}");
        }
    }
}
