//! The hardware trilinear filter's weight precision, measured on the
//! adapter, and the accuracy of the packed half-float spectrum
//! ([`SpectrumFormat::PackedHalf`](crate::SpectrumFormat::PackedHalf)) it
//! implies.
//!
//! Two errors separate a packed frame from the `rg32float` one:
//!
//! * f16 storage: 11 significant bits, each stored value off by at most
//!   `2^-11 = 4.9e-4` of itself, so a frame's relative RMSE stays below
//!   [`HALF_RMSE`] = 5e-4 and its largest error below [`HALF_MAX`] = 1e-3
//!   of the peak (twice `2^-11`: the depth cue's derivative is a difference
//!   of filtered values).
//! * The filter's weights. lavapipe computes them in f32 (off by about
//!   2.4e-7). GPUs compute them in fixed point, usually with 8 fractional
//!   bits (`subTexelPrecisionBits`; Vulkan allows as few as 4): each weight
//!   off by up to `2^-9`, which moves a sample by up to `2^-9` of a
//!   neighbouring texel difference per axis. Emulated on the CPU for the
//!   fvr-gpu tests' spectra that is a relative RMSE of 9.2e-4 to 1.1e-3 and
//!   a largest error of 1.05e-3 of the peak ([`EIGHT_BIT_RMSE`] and
//!   [`EIGHT_BIT_MAX`] are those with a margin of 2).
//!
//! [`FilterPrecision::packed_half_bounds`] adds the second to the first in
//! proportion to the weight error [`FilterPrecision::measure`] finds, so
//! one bound serves lavapipe (the f16 bounds) and an 8-bit GPU (about
//! 2.5e-3 and 3e-3).

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::shaders;

/// Relative RMSE of a packed frame against the `rg32float` one with exact
/// filter weights: the f16 per-value worst case `2^-11`, rounded up.
pub const HALF_RMSE: f64 = 5e-4;
/// Largest error of a packed frame relative to its peak with exact filter
/// weights: twice `2^-11` (the depth cue's differences).
pub const HALF_MAX: f64 = 1e-3;
/// What weights off by up to `2^-9` (8 fractional bits) add to a frame's
/// relative RMSE (emulated: 9.2e-4 to 1.1e-3; with a margin of 2).
pub const EIGHT_BIT_RMSE: f64 = 2e-3;
/// What weights off by up to `2^-9` add to the largest error relative to
/// the peak (emulated: up to 1.05e-3; with a margin of 2).
pub const EIGHT_BIT_MAX: f64 = 2e-3;

/// Sample points of the measurement.
const POINTS: usize = 4096;
/// Side of the ramp texture.
const N: u32 = 8;

/// The adapter's trilinear filter weight error: the largest error of a
/// filtered sample of a linear ramp (texels holding their own indices x, y,
/// z and x + y + z, exact in f16), which a filter with exact weights
/// reproduces exactly at any sample position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterPrecision {
    /// Largest error per axis (x, y, z), in texels.
    pub per_axis: [f64; 3],
    /// Largest error of the summed ramp x + y + z, in texels.
    pub sum: f64,
}

impl FilterPrecision {
    /// Measures the filter on `ctx`'s adapter at 4096 seeded points inside
    /// an 8^3 `rgba16float` texture: one upload, one dispatch, one readback.
    pub fn measure(ctx: &GpuContext) -> Result<Self, GpuError> {
        use wgpu::util::DeviceExt as _;
        let device = &ctx.device;
        let mut texels: Vec<u16> = Vec::with_capacity((N * N * N * 4) as usize);
        for z in 0..N {
            for y in 0..N {
                for x in 0..N {
                    texels.extend([x, y, z, x + y + z].map(|c| half::f16::from_f32(c as f32).to_bits()));
                }
            }
        }
        let points = sample_points();
        let bytes = (POINTS * 16) as u64;
        let (texture, input, output, pipeline, sampler) = ctx.scoped("creating the filter probe", || {
            let texture = device.create_texture_with_data(
                &ctx.queue,
                &wgpu::TextureDescriptor {
                    label: Some("fvr filter probe ramp"),
                    size: wgpu::Extent3d {
                        width: N,
                        height: N,
                        depth_or_array_layers: N,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D3,
                    format: wgpu::TextureFormat::Rgba16Float,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                    view_formats: &[],
                },
                wgpu::util::TextureDataOrder::LayerMajor,
                bytemuck::cast_slice(&texels),
            );
            let input = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("fvr filter probe points"),
                contents: bytemuck::cast_slice(&points),
                usage: wgpu::BufferUsages::STORAGE,
            });
            let output = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr filter probe values"),
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("fvr filter probe shader"),
                source: wgpu::ShaderSource::Wgsl(shaders::FILTER_PROBE.into()),
            });
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("fvr filter probe pipeline"),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
            let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
                label: Some("fvr filter probe sampler"),
                mag_filter: wgpu::FilterMode::Linear,
                min_filter: wgpu::FilterMode::Linear,
                ..Default::default()
            });
            (texture, input, output, pipeline, sampler)
        })?;
        let view = texture.create_view(&wgpu::TextureViewDescriptor {
            label: Some("fvr filter probe ramp view"),
            ..Default::default()
        });
        let group = ctx.scoped("binding the filter probe", || {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fvr filter probe bind group"),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::Sampler(&sampler),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: input.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: output.as_entire_binding(),
                    },
                ],
            })
        })?;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("fvr filter probe encoder"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("fvr filter probe pass"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups((POINTS as u32).div_ceil(64), 1, 1);
        }
        ctx.queue.submit([encoder.finish()]);
        let values: Vec<[f32; 4]> =
            bytemuck::pod_collect_to_vec(&ctx.read_buffer(&output, bytes, "reading the filter probe")?);
        let mut worst = [0.0f64; 4];
        for (p, v) in points.iter().zip(&values) {
            let want = [p[0], p[1], p[2], p[0] + p[1] + p[2]];
            for c in 0..4 {
                worst[c] = worst[c].max((f64::from(v[c]) - f64::from(want[c])).abs());
            }
        }
        Ok(Self {
            per_axis: [worst[0], worst[1], worst[2]],
            sum: worst[3],
        })
    }

    /// The largest per-axis error.
    pub fn worst_axis(&self) -> f64 {
        self.per_axis.iter().fold(0.0f64, |m, &e| m.max(e))
    }

    /// About how many fractional bits the weights have (`-log2` of the
    /// largest per-axis error; 8 fixed-point bits read as 9).
    pub fn fractional_bits(&self) -> f64 {
        -self.worst_axis().max(f64::MIN_POSITIVE).log2()
    }

    /// The bounds (relative RMSE, largest error over the peak) of a packed
    /// half-float frame against the `rg32float` frame of the same trilinear
    /// spectrum on this adapter: the f16 bounds plus the 8-bit weight
    /// figures scaled by the measured weight error over `2^-9`.
    pub fn packed_half_bounds(&self) -> (f64, f64) {
        let r = self.worst_axis() / 2f64.powi(-9);
        (HALF_RMSE + EIGHT_BIT_RMSE * r, HALF_MAX + EIGHT_BIT_MAX * r)
    }
}

/// Seeded sample points in texel coordinates inside `[0.5, N - 1.5]^3`
/// (w unused), from a SplitMix64 sequence.
fn sample_points() -> Vec<[f32; 4]> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    };
    let span = N as f32 - 2.0;
    (0..POINTS)
        .map(|_| [0.5 + next() * span, 0.5 + next() * span, 0.5 + next() * span, 0.0])
        .collect()
}
