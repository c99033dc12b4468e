//! The slice pass: pipelines, frame buffers and bind groups built once per
//! (spectrum, image geometry); per frame a few small buffer writes and one
//! dispatch per group of up to eight term textures ([`GROUP_SIZES`]).
//!
//! Each invocation (one slice bin) computes the stencil and the kernel's tap
//! weights once per sample point and gathers every texture of its group on
//! them, as the CPU gather does for all terms; the first group's dispatch
//! writes the bin, the others add to it. With one dispatch per texture the
//! weights (a Chebyshev series of degree up to ~20 per tap and axis, twice
//! with the depth cue) and the bin's read-modify-write were repeated per
//! term: on lavapipe (64^3 to 256x256, es4) grouping made depth-cued slices
//! of 2 to 16 terms 2.7 to 3.3 times faster and plain ones 1.2 to 1.4 times
//! (their cost is the texel loads, one per term and tap either way).

use fvr_core::renderer::{Emission, FrameGrid};
use fvr_core::{ImageGeometry, View};
use num_complex::Complex;

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::frame::{Coef, Column, GroupUniform, Params, Row, SliceFrame};
use crate::layout::{storage_entry, uniform_entry};
use crate::shaders;
use crate::spectrum::{GpuSpectrum, SpectrumFormat, SpectrumInfo};

/// The environment variable that sets the slice pass's workgroup shape
/// (`LxK`, e.g. `16x8`) for every [`GpuSlicer::new`]; unset, the shape is
/// [`SliceWorkgroup::DEFAULT`].
pub const SLICE_WORKGROUP_ENV: &str = "FVR_GPU_SLICE_WORKGROUP";

/// The slice pass's workgroup shape: invocations along `l` (the slice
/// buffer's contiguous index, `global_invocation_id.x`) and along `k`
/// (the shader's `WG_L` and `WG_K` override constants).
///
/// Each invocation computes one bin on its own (no workgroup memory, no
/// barriers), so the shape changes only the order in which the GPU walks
/// the bins: how many neighbouring sample points share the texture cache,
/// and how wide the slice buffer's stores are. Every shape gives the same
/// slice (the fvr-gpu tests check it); which is fastest is the hardware's
/// to say, and `fvr bench --section gpu` measures the shapes of
/// [`SliceWorkgroup::SWEEP`] on the adapter it finds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SliceWorkgroup {
    /// Invocations along `l`.
    pub l: u32,
    /// Invocations along `k`.
    pub k: u32,
}

impl SliceWorkgroup {
    /// 8x8: 64 invocations, two 32-wide subgroups (NVIDIA's warps) or one
    /// 64-wide (AMD's wave64), on an 8x8 tile of neighbouring bins.
    pub const DEFAULT: Self = Self { l: 8, k: 8 };

    /// The shapes `fvr bench` compares: 64 to 512 invocations, square and
    /// wide tiles (wide along `l` makes the buffer's stores contiguous).
    pub const SWEEP: [Self; 8] = [
        Self::DEFAULT,
        Self { l: 16, k: 4 },
        Self { l: 16, k: 8 },
        Self { l: 8, k: 16 },
        Self { l: 32, k: 4 },
        Self { l: 16, k: 16 },
        Self { l: 32, k: 8 },
        Self { l: 32, k: 16 },
    ];

    /// The shape [`SLICE_WORKGROUP_ENV`] names, else [`SliceWorkgroup::DEFAULT`].
    ///
    /// # Errors
    /// [`GpuError::Setting`] when the variable is set to anything but `LxK`
    /// with both sides from 1 to 1024.
    pub fn from_env() -> Result<Self, GpuError> {
        Ok(crate::error::env_setting(SLICE_WORKGROUP_ENV)?.unwrap_or(Self::DEFAULT))
    }

    /// Invocations per workgroup.
    pub fn invocations(self) -> u32 {
        self.l * self.k
    }

    /// Checks the shape against the device's workgroup limits.
    ///
    /// # Errors
    /// [`GpuError::Unsupported`] for a side of 0 invocations, and
    /// [`GpuError::ExceedsLimit`] naming the limit the shape is over.
    pub fn check(self, limits: &wgpu::Limits) -> Result<(), GpuError> {
        if self.l == 0 || self.k == 0 {
            return Err(GpuError::Unsupported(format!(
                "the slice workgroup {self}: a side of 0 invocations"
            )));
        }
        crate::error::within_limits(
            || format!("the slice workgroup {self}"),
            &[
                (
                    self.l.into(),
                    "max_compute_workgroup_size_x",
                    limits.max_compute_workgroup_size_x,
                ),
                (
                    self.k.into(),
                    "max_compute_workgroup_size_y",
                    limits.max_compute_workgroup_size_y,
                ),
                (
                    self.invocations().into(),
                    "max_compute_invocations_per_workgroup",
                    limits.max_compute_invocations_per_workgroup,
                ),
            ],
        )
    }
}

impl Default for SliceWorkgroup {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl std::fmt::Display for SliceWorkgroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.l, self.k)
    }
}

impl std::str::FromStr for SliceWorkgroup {
    type Err = String;

    /// `LxK` (`16x8`; `X` or `x`), both sides whole numbers from 1 to 1024.
    fn from_str(s: &str) -> Result<Self, String> {
        let (l, k) = s
            .trim()
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("expected a workgroup shape LxK such as 16x8, got {s:?}"))?;
        Ok(Self {
            l: crate::error::whole_number(l, "the workgroup's l side", 1024)?,
            k: crate::error::whole_number(k, "the workgroup's k side", 1024)?,
        })
    }
}

/// Textures per bind group (dispatch) that `slice.wgsl` has entry points
/// for (`slice_terms_8`, ...), largest first: the slicer takes the largest
/// within the device's `max_sampled_textures_per_shader_stage` (WebGPU
/// guarantees 16, so 8 unless a device was created with lower limits).
/// Eight covers SH order 2 (7 terms) in one dispatch and SH order 4 or
/// relightable GCHS (16, 14) in two (one packed).
const GROUP_SIZES: [usize; 4] = [8, 4, 2, 1];

/// Binding of the first texture in the group layout (0: the group's
/// uniform, 1: the sampler of the packed layout).
const FIRST_TEXTURE_BINDING: u32 = 2;

/// The plain and depth-cued pipelines for one group texture count (the
/// shader's `NT`).
#[derive(Debug)]
struct Pipelines {
    textures: usize,
    plain: wgpu::ComputePipeline,
    cued: wgpu::ComputePipeline,
}

/// One dispatch: its bind group and the index of its [`Pipelines`].
#[derive(Debug)]
struct TextureGroup {
    bind_group: wgpu::BindGroup,
    pipelines: usize,
}

/// Slices a [`GpuSpectrum`] for views at one image geometry, into a
/// storage buffer of complex f32 `[k][l]` (`k in [0, mu/2]`, `l` the FFT
/// index of the signed row), the same buffer the CPU renderer fills before
/// its inverse FFT.
///
/// The gather follows the spectrum's [`SpectrumFormat`]: `slice_terms_*`
/// of `shaders/slice.wgsl` (the kernel's stencil, texel by texel) for
/// `Complex32`, `slice_pairs_*` (the hardware trilinear filter, two terms
/// per fetch) for `PackedHalf`; everything else about the frame is the same.
/// The textures are bound in groups of up to eight, one dispatch per group.
#[derive(Debug)]
pub struct GpuSlicer {
    info: SpectrumInfo,
    grid: FrameGrid,
    /// One entry per distinct group texture count (at most two: full groups
    /// and a shorter last one).
    pipelines: Vec<Pipelines>,
    frame_group: wgpu::BindGroup,
    /// One per dispatch, in term order; the first writes the slice.
    texture_groups: Vec<TextureGroup>,
    params: wgpu::Buffer,
    columns: wgpu::Buffer,
    rows: wgpu::Buffer,
    coefs: wgpu::Buffer,
    out: wgpu::Buffer,
    frame: SliceFrame,
    workgroup: SliceWorkgroup,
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

impl GpuSlicer {
    /// Builds the pipelines (specialised for the spectrum's kernel and each
    /// group size used) and the frame buffers for `image`, after checking
    /// every buffer and the dispatch size against the device's limits; the
    /// texture groups are as large as `max_sampled_textures_per_shader_stage`
    /// allows, up to eight.
    ///
    /// The workgroup shape is [`SliceWorkgroup::from_env`]'s (8x8 unless
    /// [`SLICE_WORKGROUP_ENV`] says otherwise).
    pub fn new(ctx: &GpuContext, spectrum: &GpuSpectrum, image: ImageGeometry) -> Result<Self, GpuError> {
        Self::with_workgroup(ctx, spectrum, image, SliceWorkgroup::from_env()?)
    }

    /// As [`GpuSlicer::new`], with the slice pass's workgroup shape given
    /// (checked against the device's workgroup limits).
    pub fn with_workgroup(
        ctx: &GpuContext,
        spectrum: &GpuSpectrum,
        image: ImageGeometry,
        workgroup: SliceWorkgroup,
    ) -> Result<Self, GpuError> {
        let info = spectrum.info.clone();
        let grid = FrameGrid::for_spectrum(image, &info.facts());
        let (ku, mv) = (grid.mu / 2 + 1, grid.mv);
        let nt = info.shape.terms;
        let out_bytes = (ku * mv * 8) as u64;
        check_size(ctx, &format!("the {ku}x{mv} complex slice buffer"), out_bytes, true)?;
        let limits = ctx.limits();
        workgroup.check(&limits)?;
        let groups = (mv as u32).div_ceil(workgroup.l).max((ku as u32).div_ceil(workgroup.k));
        if groups > limits.max_compute_workgroups_per_dimension {
            return Err(GpuError::ExceedsLimit {
                what: format!("the slice dispatch for a {ku}x{mv} slice"),
                need: groups as u64,
                limit_name: "max_compute_workgroups_per_dimension",
                limit: limits.max_compute_workgroups_per_dimension as u64,
            });
        }
        let textures_per_stage = limits.max_sampled_textures_per_shader_stage as usize;
        let Some(group_size) = GROUP_SIZES.into_iter().find(|&g| g <= textures_per_stage) else {
            return Err(GpuError::ExceedsLimit {
                what: "the slice pass's term texture".to_string(),
                need: 1,
                limit_name: "max_sampled_textures_per_shader_stage",
                limit: textures_per_stage as u64,
            });
        };
        let per_texture = info.format.terms_per_texture();
        // Coefficient slots: a packed odd last term's partner gets a zero one.
        let slots = spectrum.views.len() * per_texture;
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
            let mut group_entries = vec![uniform_entry(0, std::mem::size_of::<GroupUniform>() as u64)];
            if packed {
                group_entries.push(wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                });
            }
            group_entries.extend((0..group_size as u32).map(|i| texture_entry(FIRST_TEXTURE_BINDING + i, packed)));
            let group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&format!(
                    "fvr slice texture group layout ({group_size} textures{})",
                    if packed { ", packed f16, filtered" } else { "" }
                )),
                entries: &group_entries,
            });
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
                bind_group_layouts: &[Some(&frame_layout), Some(&group_layout)],
                immediate_size: 0,
            });
            let width = info.kernel.width() as f64;
            let degree = info.degree as f64;
            let (entry, kind) = if packed {
                (format!("slice_pairs_{group_size}"), "packed f16, ")
            } else {
                (format!("slice_terms_{group_size}"), "")
            };
            let pipeline = |textures: usize, depth: bool| {
                let label = format!(
                    "fvr slice pipeline ({kind}{textures} texture{}{}, workgroup {workgroup})",
                    if textures == 1 { "" } else { "s" },
                    if depth { ", depth cue" } else { "" }
                );
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&label),
                    layout: Some(&layout),
                    module: &module,
                    entry_point: Some(&entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &[
                            ("W", width),
                            ("DEG", degree),
                            ("DEPTH", f64::from(u8::from(depth))),
                            ("NT", textures as f64),
                            ("X_C", fvr_core::window::X_C),
                            ("TAPER_K", 1.0 / (std::f64::consts::SQRT_2 * fvr_core::window::SIGMA)),
                            ("WG_L", f64::from(workgroup.l)),
                            ("WG_K", f64::from(workgroup.k)),
                        ],
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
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
                (slots * std::mem::size_of::<Coef>()) as u64,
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
            let mut pipelines: Vec<Pipelines> = Vec::new();
            let texture_groups = spectrum
                .views
                .chunks(group_size)
                .enumerate()
                .map(|(g, views)| {
                    let t = g * group_size * per_texture;
                    let count = (views.len() * per_texture).min(nt - t);
                    let name = if count == 1 {
                        format!("term {t}")
                    } else {
                        format!("terms {t}-{}", t + count - 1)
                    };
                    let uniform = buffer(
                        &format!("fvr slice {name} uniform"),
                        std::mem::size_of::<GroupUniform>() as u64,
                        U::UNIFORM | U::COPY_DST,
                    );
                    let value = GroupUniform {
                        first: t as u32,
                        write: u32::from(g == 0),
                        _pad: [0; 2],
                    };
                    ctx.queue.write_buffer(&uniform, 0, bytemuck::bytes_of(&value));
                    let mut entries = vec![wgpu::BindGroupEntry {
                        binding: 0,
                        resource: uniform.as_entire_binding(),
                    }];
                    if let Some(sampler) = &sampler {
                        entries.push(wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::Sampler(sampler),
                        });
                    }
                    // A short last group fills the layout's remaining slots
                    // with its first texture: bound, never read (its
                    // pipeline's NT stops before them).
                    entries.extend((0..group_size).map(|i| wgpu::BindGroupEntry {
                        binding: FIRST_TEXTURE_BINDING + i as u32,
                        resource: wgpu::BindingResource::TextureView(views.get(i).unwrap_or(&views[0])),
                    }));
                    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some(&format!("fvr slice {name} bind group")),
                        layout: &group_layout,
                        entries: &entries,
                    });
                    let index = match pipelines.iter().position(|p| p.textures == views.len()) {
                        Some(index) => index,
                        None => {
                            pipelines.push(Pipelines {
                                textures: views.len(),
                                plain: pipeline(views.len(), false),
                                cued: pipeline(views.len(), true),
                            });
                            pipelines.len() - 1
                        }
                    };
                    TextureGroup {
                        bind_group,
                        pipelines: index,
                    }
                })
                .collect();
            Self {
                frame: SliceFrame::new(&grid, slots),
                info,
                grid,
                pipelines,
                frame_group,
                texture_groups,
                params,
                columns,
                rows,
                coefs,
                out,
                workgroup,
            }
        })
    }

    /// The frame's FFT grid (the CPU renderer's for the same geometry).
    pub fn frame_grid(&self) -> FrameGrid {
        self.grid
    }

    /// The slice pass's workgroup shape.
    pub fn workgroup(&self) -> SliceWorkgroup {
        self.workgroup
    }

    /// Moves to `image` without rebuilding when its frame grid has the
    /// same FFT sizes as now (a zoom that changes the pixel size alone:
    /// the pixel size enters through the per-frame constants only).
    /// Returns whether it did; on `false` nothing changed and a new slicer
    /// is needed.
    pub fn set_geometry(&mut self, image: ImageGeometry) -> bool {
        let grid = FrameGrid::for_spectrum(image, &self.info.facts());
        if (grid.mu, grid.mv) != (self.grid.mu, self.grid.mv) {
            return false;
        }
        self.grid = grid;
        true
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

    /// Records the slice dispatches (one per texture group) of the last
    /// [`GpuSlicer::prepare`] into `encoder`, as one compute pass that
    /// writes `timestamps` (when given) at its start and end.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, timestamps: Option<wgpu::ComputePassTimestampWrites<'_>>) {
        let (ku, mv) = (self.grid.mu / 2 + 1, self.grid.mv);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("fvr slice pass"),
            timestamp_writes: timestamps,
        });
        pass.set_bind_group(0, &self.frame_group, &[]);
        for group in &self.texture_groups {
            let p = &self.pipelines[group.pipelines];
            pass.set_pipeline(if self.frame.depth { &p.cued } else { &p.plain });
            pass.set_bind_group(1, &group.bind_group, &[]);
            pass.dispatch_workgroups(
                (mv as u32).div_ceil(self.workgroup.l),
                (ku as u32).div_ceil(self.workgroup.k),
                1,
            );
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

#[cfg(test)]
mod tests {
    use super::SliceWorkgroup;

    #[test]
    fn workgroup_shapes_parse_and_print() {
        for (text, l, k) in [
            ("16x8", 16, 8),
            ("8X32", 8, 32),
            (" 4 x 64 ", 4, 64),
            ("1x1024", 1, 1024),
        ] {
            let shape: SliceWorkgroup = text.parse().unwrap_or_else(|e| panic!("{text:?}: {e}"));
            assert_eq!((shape.l, shape.k), (l, k), "{text:?}");
            assert_eq!(shape.to_string().parse::<SliceWorkgroup>(), Ok(shape));
        }
        for bad in [
            "", "16", "16x", "x8", "0x8", "8x0", "-8x8", "8x8x1", "2000x1", "a x b", "8.5x8",
        ] {
            let err = bad.parse::<SliceWorkgroup>().expect_err(bad);
            assert!(err.contains("workgroup"), "{bad:?}: {err}");
        }
        assert!(SliceWorkgroup::SWEEP.contains(&SliceWorkgroup::DEFAULT));
        assert_eq!(SliceWorkgroup::default(), SliceWorkgroup::DEFAULT);
    }

    #[test]
    fn a_shape_over_a_limit_names_it() {
        let limits = wgpu::Limits::default();
        assert!(SliceWorkgroup::SWEEP
            .iter()
            .all(|s| s.check(&limits).is_ok() == (s.invocations() <= 256)));
        let err = SliceWorkgroup { l: 512, k: 1 }.check(&limits).expect_err("x over 256");
        assert!(err.to_string().contains("max_compute_workgroup_size_x"), "{err}");
        let err = SliceWorkgroup { l: 32, k: 16 }
            .check(&limits)
            .expect_err("512 invocations");
        assert!(
            err.to_string().contains("max_compute_invocations_per_workgroup"),
            "{err}"
        );
        for zero in [SliceWorkgroup { l: 0, k: 8 }, SliceWorkgroup { l: 8, k: 0 }] {
            let err = zero.check(&limits).expect_err("a zero side");
            assert!(err.to_string().contains("0 invocations"), "{err}");
        }
    }
}
