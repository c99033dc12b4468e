//! The slice pass: pipelines, frame buffers and bind groups built once per
//! (spectrum, image geometry); per frame a few small buffer writes and one
//! dispatch per texture (per term, or per pair of terms when packed).

use fvr_core::renderer::{Emission, FrameGrid};
use fvr_core::{ImageGeometry, View};
use num_complex::Complex;

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::frame::{Coef, Column, Params, Row, SliceFrame, TermUniform};
use crate::shaders;
use crate::spectrum::{GpuSpectrum, SpectrumFormat, SpectrumInfo};

/// Invocations per workgroup along `l` and `k` (`@workgroup_size(8, 8)` in `slice.wgsl`).
const GROUP: u32 = 8;

/// Slices a [`GpuSpectrum`] for views at one image geometry, into a
/// storage buffer of complex f32 `[k][l]` (`k in [0, mu/2]`, `l` the FFT
/// index of the signed row), the same buffer the CPU renderer fills before
/// its inverse FFT.
///
/// The gather follows the spectrum's [`SpectrumFormat`]: `slice_term` of
/// `shaders/slice.wgsl` (the kernel's stencil, texel by texel) for
/// `Complex32`, `slice_pair` (the hardware trilinear filter, two terms per
/// fetch) for `PackedHalf`; everything else about the frame is the same.
#[derive(Debug)]
pub struct GpuSlicer {
    info: SpectrumInfo,
    grid: FrameGrid,
    plain: wgpu::ComputePipeline,
    cued: wgpu::ComputePipeline,
    frame_group: wgpu::BindGroup,
    /// One per texture (dispatch), in term order.
    term_groups: Vec<wgpu::BindGroup>,
    params: wgpu::Buffer,
    columns: wgpu::Buffer,
    rows: wgpu::Buffer,
    coefs: wgpu::Buffer,
    out: wgpu::Buffer,
    frame: SliceFrame,
}

fn check_size(ctx: &GpuContext, what: &str, bytes: u64, storage: bool) -> Result<(), GpuError> {
    let limits = ctx.limits();
    if bytes > limits.max_buffer_size {
        return Err(GpuError::ExceedsLimit {
            what: what.to_string(),
            need: bytes,
            limit_name: "max_buffer_size",
            limit: limits.max_buffer_size,
        });
    }
    if storage && bytes > limits.max_storage_buffer_binding_size {
        return Err(GpuError::ExceedsLimit {
            what: what.to_string(),
            need: bytes,
            limit_name: "max_storage_buffer_binding_size",
            limit: limits.max_storage_buffer_binding_size,
        });
    }
    Ok(())
}

fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn texture_entry(binding: u32, filterable: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable },
            view_dimension: wgpu::TextureViewDimension::D3,
            multisampled: false,
        },
        count: None,
    }
}

fn uniform_entry(binding: u32, size: u64) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: wgpu::BufferSize::new(size),
        },
        count: None,
    }
}

impl GpuSlicer {
    /// Builds the pipelines (specialised for the spectrum's kernel) and the
    /// frame buffers for `image`, after checking every buffer and the
    /// dispatch size against the device's limits.
    pub fn new(ctx: &GpuContext, spectrum: &GpuSpectrum, image: ImageGeometry) -> Result<Self, GpuError> {
        let info = spectrum.info.clone();
        let grid = FrameGrid::new(image, info.bounding_radius);
        let (ku, mv) = (grid.mu / 2 + 1, grid.mv);
        let nt = info.shape.terms;
        let out_bytes = (ku * mv * 8) as u64;
        check_size(ctx, &format!("the {ku}x{mv} complex slice buffer"), out_bytes, true)?;
        let limits = ctx.limits();
        let groups = (mv as u32).div_ceil(GROUP).max((ku as u32).div_ceil(GROUP));
        if groups > limits.max_compute_workgroups_per_dimension {
            return Err(GpuError::ExceedsLimit {
                what: format!("the slice dispatch for a {ku}x{mv} slice"),
                need: groups as u64,
                limit_name: "max_compute_workgroups_per_dimension",
                limit: limits.max_compute_workgroups_per_dimension as u64,
            });
        }
        let device = &ctx.device;
        ctx.scoped("building the slice pass", || {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("fvr slice.wgsl"),
                source: wgpu::ShaderSource::Wgsl(shaders::SLICE.into()),
            });
            let frame_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("fvr slice frame layout"),
                entries: &[
                    uniform_entry(0, std::mem::size_of::<Params>() as u64),
                    storage_entry(1, true),
                    storage_entry(2, true),
                    storage_entry(3, true),
                    storage_entry(4, true),
                    storage_entry(5, false),
                ],
            });
            let packed = info.format == SpectrumFormat::PackedHalf;
            let term_uniform = uniform_entry(1, std::mem::size_of::<TermUniform>() as u64);
            let term_layout = if packed {
                device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                    label: Some("fvr slice term layout (packed f16, filtered)"),
                    entries: &[
                        texture_entry(0, true),
                        term_uniform,
                        wgpu::BindGroupLayoutEntry {
                            binding: 2,
                            visibility: wgpu::ShaderStages::COMPUTE,
                            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                            count: None,
                        },
                    ],
                })
            } else {
                device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                    label: Some("fvr slice term layout"),
                    entries: &[texture_entry(0, false), term_uniform],
                })
            };
            // The hardware trilinear filter; clamp to edge never matters
            // (the halo covers every in-box stencil), it only pins the
            // behaviour at the border.
            let sampler = packed.then(|| {
                device.create_sampler(&wgpu::SamplerDescriptor {
                    label: Some("fvr spectrum sampler (trilinear)"),
                    address_mode_u: wgpu::AddressMode::ClampToEdge,
                    address_mode_v: wgpu::AddressMode::ClampToEdge,
                    address_mode_w: wgpu::AddressMode::ClampToEdge,
                    mag_filter: wgpu::FilterMode::Linear,
                    min_filter: wgpu::FilterMode::Linear,
                    mipmap_filter: wgpu::MipmapFilterMode::Nearest,
                    ..Default::default()
                })
            });
            let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("fvr slice pipeline layout"),
                bind_group_layouts: &[Some(&frame_layout), Some(&term_layout)],
                immediate_size: 0,
            });
            let width = info.kernel.width() as f64;
            let degree = info.degree as f64;
            let entry = if packed { "slice_pair" } else { "slice_term" };
            let pipeline = |label: &str, depth: f64| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(label),
                    layout: Some(&layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &[("W", width), ("DEG", degree), ("DEPTH", depth)],
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
            };
            let (plain, cued) = if packed {
                (
                    pipeline("fvr slice pipeline (packed f16)", 0.0),
                    pipeline("fvr slice pipeline (packed f16, depth cue)", 1.0),
                )
            } else {
                (
                    pipeline("fvr slice pipeline", 0.0),
                    pipeline("fvr slice pipeline (depth cue)", 1.0),
                )
            };
            let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: size.max(16),
                    usage,
                    mapped_at_creation: false,
                })
            };
            use wgpu::BufferUsages as U;
            let params = buffer(
                "fvr slice params",
                std::mem::size_of::<Params>() as u64,
                U::UNIFORM | U::COPY_DST,
            );
            let columns = buffer(
                "fvr slice columns",
                (ku * std::mem::size_of::<Column>()) as u64,
                U::STORAGE | U::COPY_DST,
            );
            let rows = buffer(
                "fvr slice rows",
                ((mv + 1) * std::mem::size_of::<Row>()) as u64,
                U::STORAGE | U::COPY_DST,
            );
            let coefs = buffer(
                "fvr slice term coefficients",
                (nt * std::mem::size_of::<Coef>()) as u64,
                U::STORAGE | U::COPY_DST,
            );
            let out = buffer("fvr slice", out_bytes, U::STORAGE | U::COPY_SRC | U::COPY_DST);
            let frame_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fvr slice frame bind group"),
                layout: &frame_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: params.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: columns.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: rows.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: coefs.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: spectrum.cheb.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 5,
                        resource: out.as_entire_binding(),
                    },
                ],
            });
            let per_texture = info.format.terms_per_texture();
            let term_groups = spectrum
                .views
                .iter()
                .enumerate()
                .map(|(j, view)| {
                    let t = j * per_texture;
                    let count = per_texture.min(nt - t);
                    let name = if count == 1 {
                        format!("term {t}")
                    } else {
                        format!("terms {t}-{}", t + count - 1)
                    };
                    let uniform = buffer(
                        &format!("fvr slice {name} uniform"),
                        std::mem::size_of::<TermUniform>() as u64,
                        U::UNIFORM | U::COPY_DST,
                    );
                    let value = TermUniform {
                        index: t as u32,
                        first: u32::from(j == 0),
                        count: count as u32,
                        _pad: 0,
                    };
                    ctx.queue.write_buffer(&uniform, 0, bytemuck::bytes_of(&value));
                    let mut entries = vec![
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: wgpu::BindingResource::TextureView(view),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: uniform.as_entire_binding(),
                        },
                    ];
                    if let Some(sampler) = &sampler {
                        entries.push(wgpu::BindGroupEntry {
                            binding: 2,
                            resource: wgpu::BindingResource::Sampler(sampler),
                        });
                    }
                    device.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some(&format!("fvr slice {name} bind group")),
                        layout: &term_layout,
                        entries: &entries,
                    })
                })
                .collect();
            Self {
                frame: SliceFrame::new(&grid, nt),
                info,
                grid,
                plain,
                cued,
                frame_group,
                term_groups,
                params,
                columns,
                rows,
                coefs,
                out,
            }
        })
    }

    /// The frame's FFT grid (the CPU renderer's for the same geometry).
    pub fn frame_grid(&self) -> FrameGrid {
        self.grid
    }

    /// The slice buffer: `(mu/2 + 1) * mv` complex f32 (`vec2<f32>`), `[k][l]`.
    pub fn slice_buffer(&self) -> &wgpu::Buffer {
        &self.out
    }

    /// Writes the frame's constants for `view` and `emission` (the CPU
    /// renderer's parameter checks apply). Per frame: four small buffer writes.
    pub fn prepare(&mut self, ctx: &GpuContext, view: &View, emission: &Emission<'_>) -> Result<(), GpuError> {
        self.frame.update(&self.info, &self.grid, view, emission)?;
        let q = &ctx.queue;
        q.write_buffer(&self.params, 0, bytemuck::bytes_of(&self.frame.params));
        q.write_buffer(&self.columns, 0, bytemuck::cast_slice(&self.frame.columns));
        q.write_buffer(&self.rows, 0, bytemuck::cast_slice(&self.frame.rows));
        q.write_buffer(&self.coefs, 0, bytemuck::cast_slice(&self.frame.coefs));
        Ok(())
    }

    /// Records the slice dispatches (one per texture) of the last
    /// [`GpuSlicer::prepare`] into `encoder`, as one compute pass that
    /// writes `timestamps` (when given) at its start and end.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, timestamps: Option<wgpu::ComputePassTimestampWrites<'_>>) {
        let (ku, mv) = (self.grid.mu / 2 + 1, self.grid.mv);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("fvr slice pass"),
            timestamp_writes: timestamps,
        });
        pass.set_pipeline(if self.frame.depth { &self.cued } else { &self.plain });
        pass.set_bind_group(0, &self.frame_group, &[]);
        for group in &self.term_groups {
            pass.set_bind_group(1, group, &[]);
            pass.dispatch_workgroups((mv as u32).div_ceil(GROUP), (ku as u32).div_ceil(GROUP), 1);
        }
    }

    /// Prepares, encodes and submits one slice, and waits for it.
    pub fn slice(&mut self, ctx: &GpuContext, view: &View, emission: &Emission<'_>) -> Result<(), GpuError> {
        self.prepare(ctx, view, emission)?;
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("fvr slice encoder"),
        });
        self.encode(&mut encoder, None);
        let index = ctx.queue.submit([encoder.finish()]);
        ctx.wait(Some(index), "slicing")
    }

    /// Reads the slice buffer back (tests and file output).
    pub fn read_slice(&self, ctx: &GpuContext) -> Result<Vec<Complex<f32>>, GpuError> {
        let (ku, mv) = (self.grid.mu / 2 + 1, self.grid.mv);
        let bytes = ctx.read_buffer(&self.out, (ku * mv * 8) as u64, "reading the slice back")?;
        let values: Vec<[f32; 2]> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(values.iter().map(|&[re, im]| Complex::new(re, im)).collect())
    }
}
