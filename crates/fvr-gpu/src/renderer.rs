//! The whole GPU frame: slice, inverse FFT, finish (crop, world units,
//! background) and tone map, each its own compute pass, the result left on
//! the GPU as an f32 image buffer and an `rgba8unorm` texture.

use std::time::Duration;

use bytemuck::{Pod, Zeroable};
use fvr_core::renderer::{Emission, FrameGrid, SliceConstants};
use fvr_core::tonemap::{Colormap, ToneMap, LUT_SIZE};
use fvr_core::{Image, ImageGeometry, View};

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::fft::{FftWorkgroup, GpuFrameFft};
use crate::layout::{storage_entry, uniform_entry};
use crate::shaders;
use crate::slice::{GpuSlicer, SliceWorkgroup};
use crate::spectrum::{GpuSpectrum, SpectrumInfo};
use crate::timing::PassTimer;

/// Invocations per workgroup side of the image passes (`@workgroup_size(16, 16)`).
const GROUP: u32 = 16;

/// The passes of a frame, in order (the timer's pass indices).
const PASSES: [&str; 4] = ["slice", "inverse FFT", "finish", "tone map"];

/// `FinishParams` of `shaders/finish.wgsl` (a uniform, 112 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
struct FinishParams {
    o0: [f32; 3],
    width: u32,
    oc: [f32; 3],
    height: u32,
    orow: [f32; 3],
    mu: u32,
    dir: [f32; 3],
    mv: u32,
    half: [f32; 3],
    half_w: u32,
    scale: f32,
    background: f32,
    g0: f32,
    g1: f32,
    top: i32,
    _pad: [u32; 3],
}

/// `ToneParams` of `shaders/tonemap.wgsl` (a uniform, 32 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
struct ToneParams {
    prescale: f32,
    lo: f32,
    inv_range: f32,
    inv_gamma: f32,
    width: u32,
    height: u32,
    _pad: [u32; 2],
}

/// GPU time of each pass of the last frame rendered with
/// [`GpuRenderer::render`], from timestamp queries.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GpuFrameTimings {
    /// Slicing and term combination.
    pub slice: Duration,
    /// Inverse 2D FFT.
    pub inverse_fft: Duration,
    /// Crop, scale and background.
    pub finish: Duration,
    /// Tone map into the display texture (zero when the frame had none).
    pub tone_map: Duration,
}

impl GpuFrameTimings {
    /// The passes' sum (the GPU's busy time, not the wall time of the frame).
    pub fn total(&self) -> Duration {
        self.slice + self.inverse_fft + self.finish + self.tone_map
    }
}

/// The frame passes' workgroups that are settings: the slice pass's shape
/// and the inverse FFT's invocations and points. Neither changes the
/// frame beyond f32 rounding (the fvr-gpu tests check both); they exist so
/// that each GPU can be measured under several and run the fastest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FrameWorkgroups {
    /// The slice pass's shape.
    pub slice: SliceWorkgroup,
    /// The inverse FFT's workgroups.
    pub fft: FftWorkgroup,
}

impl FrameWorkgroups {
    /// [`SliceWorkgroup::DEFAULT`] and [`FftWorkgroup::DEFAULT`].
    pub const DEFAULT: Self = Self {
        slice: SliceWorkgroup::DEFAULT,
        fft: FftWorkgroup::DEFAULT,
    };

    /// The settings `FVR_GPU_SLICE_WORKGROUP` and `FVR_GPU_FFT_WORKGROUP`
    /// name, each its default (for a device with `limits`) when unset.
    ///
    /// # Errors
    /// [`GpuError::Setting`] naming the variable with a bad value.
    pub fn from_env(limits: &wgpu::Limits) -> Result<Self, GpuError> {
        Ok(Self {
            slice: SliceWorkgroup::from_env()?,
            fft: FftWorkgroup::from_env(limits)?,
        })
    }
}

/// Renders views of one [`GpuSpectrum`] at one image geometry, entirely on
/// the GPU: pipelines, buffers, bind groups and the output texture are
/// built once in [`GpuRenderer::new`]; a frame writes four small uniform
/// and storage buffers and records four compute passes.
///
/// The results stay on the GPU: [`GpuRenderer::image_buffer`] holds the
/// projection in world units (`height` rows of `width` f32, row 0 on top,
/// the CPU [`Image`]'s layout) and [`GpuRenderer::output_texture`] its
/// tone-mapped colours, for a viewer to draw without a readback.
/// [`GpuRenderer::read_image`] and [`GpuRenderer::read_rgba8`] copy them
/// back for file output and tests.
#[derive(Debug)]
pub struct GpuRenderer {
    info: SpectrumInfo,
    slicer: GpuSlicer,
    fft: GpuFrameFft,
    finish: wgpu::ComputePipeline,
    finish_group: wgpu::BindGroup,
    finish_params: wgpu::Buffer,
    image: wgpu::Buffer,
    tone: wgpu::ComputePipeline,
    tone_group: wgpu::BindGroup,
    tone_params: wgpu::Buffer,
    lut: wgpu::Buffer,
    lut_colormap: Option<Colormap>,
    output: wgpu::Texture,
    output_view: wgpu::TextureView,
    timer: Option<PassTimer>,
    last_submission: Option<wgpu::SubmissionIndex>,
    tone_mapped: bool,
}

fn entry(binding: u32, resource: wgpu::BindingResource<'_>) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry { binding, resource }
}

impl GpuRenderer {
    /// Builds every pass of the frame for `image` (see [`GpuSlicer::new`]
    /// and [`GpuFrameFft::new`] for the limits checked).
    pub fn new(ctx: &GpuContext, spectrum: &GpuSpectrum, image: ImageGeometry) -> Result<Self, GpuError> {
        Self::with_workgroups(ctx, spectrum, image, FrameWorkgroups::from_env(&ctx.limits())?)
    }

    /// As [`GpuRenderer::new`], with the passes' workgroups given (see
    /// [`FrameWorkgroups`]).
    pub fn with_workgroups(
        ctx: &GpuContext,
        spectrum: &GpuSpectrum,
        image: ImageGeometry,
        workgroups: FrameWorkgroups,
    ) -> Result<Self, GpuError> {
        let slicer = GpuSlicer::with_workgroup(ctx, spectrum, image, workgroups.slice)?;
        let fft = GpuFrameFft::with_workgroup(ctx, slicer.frame_grid(), slicer.slice_buffer(), workgroups.fft)?;
        let (w, h) = (image.width as u32, image.height as u32);
        let image_bytes = 4 * w as u64 * h as u64;
        let limits = ctx.limits();
        let binding_limit = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        if image_bytes > binding_limit {
            return Err(GpuError::ExceedsLimit {
                what: format!("the {w}x{h} image buffer"),
                need: image_bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: binding_limit,
            });
        }
        if w.max(h) > limits.max_texture_dimension_2d {
            return Err(GpuError::ExceedsLimit {
                what: format!("the {w}x{h} display texture"),
                need: w.max(h) as u64,
                limit_name: "max_texture_dimension_2d",
                limit: limits.max_texture_dimension_2d as u64,
            });
        }
        let timer = PassTimer::new(ctx, PASSES.len() as u32)?;
        let device = &ctx.device;
        let built = ctx.scoped("building the finish and tone-map passes", || {
            use wgpu::BufferUsages as U;
            let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            };
            let pipeline = |name: &str, source: &str, entry_point: &str, layout: &wgpu::BindGroupLayout| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(&format!("fvr {name}.wgsl")),
                    source: wgpu::ShaderSource::Wgsl(source.into()),
                });
                let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: Some(&format!("fvr {name} pipeline layout")),
                    bind_group_layouts: &[Some(layout)],
                    immediate_size: 0,
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&format!("fvr {name} pipeline")),
                    layout: Some(&pipeline_layout),
                    module: &module,
                    entry_point: Some(entry_point),
                    compilation_options: Default::default(),
                    cache: None,
                })
            };

            let finish_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("fvr finish layout"),
                entries: &[
                    uniform_entry(0, std::mem::size_of::<FinishParams>() as u64),
                    storage_entry(1, true),
                    storage_entry(2, false),
                ],
            });
            let finish = pipeline("finish", shaders::FINISH, "finish", &finish_layout);
            let finish_params = buffer(
                "fvr finish params",
                std::mem::size_of::<FinishParams>() as u64,
                U::UNIFORM | U::COPY_DST,
            );
            let image_buffer = buffer("fvr frame image", image_bytes, U::STORAGE | U::COPY_SRC);
            let finish_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fvr finish bind group"),
                layout: &finish_layout,
                entries: &[
                    entry(0, finish_params.as_entire_binding()),
                    entry(1, fft.real_buffer().as_entire_binding()),
                    entry(2, image_buffer.as_entire_binding()),
                ],
            });

            let tone_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("fvr tone map layout"),
                entries: &[
                    uniform_entry(0, std::mem::size_of::<ToneParams>() as u64),
                    storage_entry(1, true),
                    storage_entry(2, true),
                    wgpu::BindGroupLayoutEntry {
                        binding: 3,
                        visibility: wgpu::ShaderStages::COMPUTE,
                        ty: wgpu::BindingType::StorageTexture {
                            access: wgpu::StorageTextureAccess::WriteOnly,
                            format: wgpu::TextureFormat::Rgba8Unorm,
                            view_dimension: wgpu::TextureViewDimension::D2,
                        },
                        count: None,
                    },
                ],
            });
            let tone = pipeline("tonemap", shaders::TONEMAP, "tonemap", &tone_layout);
            let tone_params = buffer(
                "fvr tone map params",
                std::mem::size_of::<ToneParams>() as u64,
                U::UNIFORM | U::COPY_DST,
            );
            let lut = buffer("fvr colormap table", (LUT_SIZE * 16) as u64, U::STORAGE | U::COPY_DST);
            let output = device.create_texture(&wgpu::TextureDescriptor {
                label: Some("fvr frame display texture"),
                size: wgpu::Extent3d {
                    width: w,
                    height: h,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba8Unorm,
                usage: wgpu::TextureUsages::STORAGE_BINDING
                    | wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            });
            let output_view = output.create_view(&wgpu::TextureViewDescriptor {
                label: Some("fvr frame display texture view"),
                ..Default::default()
            });
            let tone_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fvr tone map bind group"),
                layout: &tone_layout,
                entries: &[
                    entry(0, tone_params.as_entire_binding()),
                    entry(1, image_buffer.as_entire_binding()),
                    entry(2, lut.as_entire_binding()),
                    entry(3, wgpu::BindingResource::TextureView(&output_view)),
                ],
            });
            (
                finish,
                finish_group,
                finish_params,
                image_buffer,
                tone,
                tone_group,
                tone_params,
                lut,
                output,
                output_view,
            )
        })?;
        let (finish, finish_group, finish_params, image, tone, tone_group, tone_params, lut, output, output_view) =
            built;
        Ok(Self {
            info: spectrum.info.clone(),
            slicer,
            fft,
            finish,
            finish_group,
            finish_params,
            image,
            tone,
            tone_group,
            tone_params,
            lut,
            lut_colormap: None,
            output,
            output_view,
            timer,
            last_submission: None,
            tone_mapped: false,
        })
    }

    /// The image geometry.
    pub fn geometry(&self) -> ImageGeometry {
        self.slicer.frame_grid().image
    }

    /// Moves to `image` in place when only the pixel size changes and the
    /// frame grid keeps its FFT sizes (most zoom steps): every pass takes
    /// the pixel size from the per-frame constants, so nothing is rebuilt.
    /// Returns whether it did; on `false` (another image size or FFT
    /// grid) nothing changed and [`GpuRenderer::new`] builds the passes
    /// for `image`. The next [`GpuRenderer::prepare`] applies it.
    pub fn set_geometry(&mut self, image: ImageGeometry) -> bool {
        let now = self.geometry();
        if (image.width, image.height) != (now.width, now.height) || !self.slicer.set_geometry(image) {
            return false;
        }
        self.fft.set_grid(self.slicer.frame_grid());
        true
    }

    /// The frame's FFT grid (the CPU renderer's for the same geometry).
    pub fn frame_grid(&self) -> FrameGrid {
        self.slicer.frame_grid()
    }

    /// The passes' workgroups.
    pub fn workgroups(&self) -> FrameWorkgroups {
        FrameWorkgroups {
            slice: self.slicer.workgroup(),
            fft: self.fft.workgroup(),
        }
    }

    /// Whether [`GpuRenderer::timings`] can report (the device has timestamp queries).
    pub fn has_timings(&self) -> bool {
        self.timer.is_some()
    }

    /// The projection of the last frame: `height` rows of `width` f32 in
    /// world units, row 0 on top (`STORAGE | COPY_SRC`).
    pub fn image_buffer(&self) -> &wgpu::Buffer {
        &self.image
    }

    /// The tone-mapped frame (`rgba8unorm`, `TEXTURE_BINDING | COPY_SRC`),
    /// written by frames rendered with a [`ToneMap`].
    pub fn output_texture(&self) -> &wgpu::Texture {
        &self.output
    }

    /// A view of [`GpuRenderer::output_texture`] for drawing it.
    pub fn output_view(&self) -> &wgpu::TextureView {
        &self.output_view
    }

    /// Writes the constants of a frame of `view` and `emission` (with the
    /// CPU renderer's checks) and, with `tone`, of its tone map; the
    /// colormap's table is uploaded only when the colormap changes.
    pub fn prepare(
        &mut self,
        ctx: &GpuContext,
        view: &View,
        emission: &Emission<'_>,
        tone: Option<&ToneMap>,
    ) -> Result<(), GpuError> {
        self.slicer.prepare(ctx, view, emission)?;
        let grid = self.slicer.frame_grid();
        let info = &self.info;
        let facts = info.facts();
        let sc = SliceConstants::new(&facts, &grid, view, emission);
        let img = grid.image;
        let finish = sc.finish(emission.weights, info.terms.iter().map(|t| t.background));
        let (g0, g1) = sc.cue_line();
        let v3 = |v: fvr_core::DVec3| v.to_array().map(|x| x as f32);
        let params = FinishParams {
            o0: v3(img.pixel_center(view, 0, 0)),
            width: img.width as u32,
            oc: v3(view.right() * img.pixel_size),
            height: img.height as u32,
            orow: v3(-view.up() * img.pixel_size),
            mu: grid.mu as u32,
            dir: v3(view.direction()),
            mv: grid.mv as u32,
            half: info.half_extent.map(|x| x as f32),
            half_w: finish.half_w as u32,
            scale: finish.scale as f32,
            background: finish.background as f32,
            g0: g0 as f32,
            g1: g1 as f32,
            top: finish.top as i32,
            _pad: [0; 3],
        };
        ctx.queue
            .write_buffer(&self.finish_params, 0, bytemuck::bytes_of(&params));
        self.tone_mapped = tone.is_some();
        if let Some(tone) = tone {
            let c = tone.coefficients();
            let params = ToneParams {
                prescale: c.prescale as f32,
                lo: c.lo as f32,
                inv_range: c.inv_range as f32,
                inv_gamma: c.inv_gamma as f32,
                width: img.width as u32,
                height: img.height as u32,
                _pad: [0; 2],
            };
            ctx.queue
                .write_buffer(&self.tone_params, 0, bytemuck::bytes_of(&params));
            if self.lut_colormap != Some(tone.colormap()) {
                ctx.queue.write_buffer(&self.lut, 0, bytemuck::cast_slice(tone.lut()));
                self.lut_colormap = Some(tone.colormap());
            }
        }
        Ok(())
    }

    /// Records the passes of the last [`GpuRenderer::prepare`] into
    /// `encoder` (the tone map only when that frame has one), each with
    /// its timestamps when the device has them.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder) {
        let writes = |i: u32| self.timer.as_ref().map(|t| t.writes(i));
        self.slicer.encode(encoder, writes(0));
        self.fft.encode(encoder, writes(1));
        let img = self.geometry();
        let groups = ((img.width as u32).div_ceil(GROUP), (img.height as u32).div_ceil(GROUP));
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("fvr finish pass"),
                timestamp_writes: writes(2),
            });
            pass.set_pipeline(&self.finish);
            pass.set_bind_group(0, &self.finish_group, &[]);
            pass.dispatch_workgroups(groups.0, groups.1, 1);
        }
        // The tone-map pass runs (empty) without a tone map, so its
        // timestamps are always written and the resolve reads no stale query.
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("fvr tone map pass"),
            timestamp_writes: writes(3),
        });
        if self.tone_mapped {
            pass.set_pipeline(&self.tone);
            pass.set_bind_group(0, &self.tone_group, &[]);
            pass.dispatch_workgroups(groups.0, groups.1, 1);
        }
        drop(pass);
        if let Some(timer) = &self.timer {
            timer.resolve(encoder);
        }
    }

    /// Renders one frame: prepares, records and submits it, and returns
    /// without waiting (the results are ready for any later GPU work, and
    /// [`GpuRenderer::read_image`] or [`GpuRenderer::finish`] wait for it).
    pub fn render(
        &mut self,
        ctx: &GpuContext,
        view: &View,
        emission: &Emission<'_>,
        tone: Option<&ToneMap>,
    ) -> Result<(), GpuError> {
        self.prepare(ctx, view, emission, tone)?;
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("fvr frame encoder"),
        });
        self.encode(&mut encoder);
        self.last_submission = Some(ctx.queue.submit([encoder.finish()]));
        Ok(())
    }

    /// Waits for the last frame [`GpuRenderer::render`] submitted.
    pub fn finish(&self, ctx: &GpuContext) -> Result<(), GpuError> {
        ctx.wait(self.last_submission.clone(), "rendering a frame")
    }

    /// The GPU time of each pass of the last frame [`GpuRenderer::render`]
    /// submitted (waiting for it), or `None` without timestamp queries.
    pub fn timings(&self, ctx: &GpuContext) -> Result<Option<GpuFrameTimings>, GpuError> {
        let (Some(timer), Some(index)) = (&self.timer, &self.last_submission) else {
            return Ok(None);
        };
        let d = timer.read(ctx, index.clone())?;
        Ok(Some(GpuFrameTimings {
            slice: d[0],
            inverse_fft: d[1],
            finish: d[2],
            tone_map: d[3],
        }))
    }

    /// Copies the last frame's projection into `out` (file output and tests).
    pub fn read_image(&self, ctx: &GpuContext, out: &mut Image) -> Result<(), GpuError> {
        let img = self.geometry();
        if out.width() != img.width || out.height() != img.height {
            return Err(GpuError::Unsupported(format!(
                "reading a {}x{} frame into a {}x{} image",
                img.width,
                img.height,
                out.width(),
                out.height()
            )));
        }
        let bytes = ctx.read_buffer(&self.image, self.image.size(), "reading the frame back")?;
        // The mapped bytes need not be 4-aligned: no cast in place.
        for (o, b) in out.data_mut().iter_mut().zip(bytes.chunks_exact(4)) {
            *o = f32::from_ne_bytes([b[0], b[1], b[2], b[3]]);
        }
        Ok(())
    }

    /// Reads the tone-mapped frame back as RGBA8 rows (file output and tests).
    pub fn read_rgba8(&self, ctx: &GpuContext) -> Result<Vec<u8>, GpuError> {
        ctx.read_texture_rgba8(&self.output, "reading the display texture back")
    }
}
