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

use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// The GPU frame: eframe's device wrapped for fvr-gpu, the uploaded
/// spectrum and a renderer for the current image geometry.
pub(crate) struct GpuFrames {
    spectrum: GpuSpectrum,
    renderer: Option<GpuRenderer>,
    /// Renders since the timestamps were last read.
    since_timing: u32,
    /// The last frame's timestamps are unread.
    timing_due: bool,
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
            spectrum,
            renderer: None,
            since_timing: 0,
            timing_due: false,
        }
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

/// The result of [`Frames::render`]: the texture to draw and what the
/// renderer's part of the frame cost on the CPU.
pub(crate) struct Rendered {
    pub texture: TextureId,
    pub render_cpu: Duration,
}

impl Frames {
    /// Whether frames run on the GPU.
    pub fn is_gpu(&self) -> bool {
        matches!(self, Frames::Gpu(_))
    }

    /// Renders `input`'s view of its emission at its geometry through its tone map.
    ///
    /// A new geometry rebuilds the GPU renderer (its passes are built per
    /// geometry) and repoints the egui texture; the CPU renderer
    /// reallocates its buffers. Otherwise nothing is allocated on the GPU
    /// path; the CPU path allocates the pixels egui takes ownership of.
    pub fn render(
        &mut self,
        gpu: Option<(&GpuContext, &egui_wgpu::RenderState)>,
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
                let rebuild = f.renderer.as_ref().is_none_or(|r| r.geometry() != geometry);
                if rebuild {
                    // Drop the old passes before building the new ones (GPU memory).
                    f.renderer = None;
                    let r = GpuRenderer::new(ctx, &f.spectrum, geometry).map_err(|e| e.to_string())?;
                    native.point_at(render_state, r.output_view());
                    f.renderer = Some(r);
                    f.timing_due = false;
                }
                let r = f.renderer.as_mut().expect("built above");
                let t = Instant::now();
                r.render(ctx, view, emission, Some(tone)).map_err(|e| e.to_string())?;
                f.since_timing += 1;
                f.timing_due = true;
                let id = match native.id {
                    Some(id) => id,
                    None => native.point_at(render_state, r.output_view()),
                };
                Ok(Rendered {
                    texture: id,
                    render_cpu: t.elapsed(),
                })
            }
            Frames::Cpu(f) => {
                let t = Instant::now();
                if f.renderer.geometry() != geometry {
                    f.renderer.set_geometry(geometry);
                    f.image = f.renderer.new_image();
                }
                let timings = f
                    .renderer
                    .render_emission(view, emission, &mut f.image)
                    .map_err(|e| e.to_string())?;
                let render_cpu = t.elapsed();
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
                Ok(Rendered { texture, render_cpu })
            }
        }
    }

    /// The last frame's pass times: the CPU's stages, or the GPU's
    /// timestamps, read (waiting for the frame) when `idle` or every
    /// [`TIMING_EVERY`] frames; `None` when nothing new was read.
    pub fn timings(&mut self, gpu: Option<&GpuContext>, idle: bool) -> Option<PassTimes> {
        match self {
            Frames::Cpu(f) => Some(PassTimes::Cpu(f.timings)),
            Frames::Gpu(f) => {
                let (ctx, r) = (gpu?, f.renderer.as_ref()?);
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
                let (Some(ctx), Some(r)) = (gpu, f.renderer.as_ref()) else {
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
