//! Batched FFTs on the GPU (`shaders/fft.wgsl`) and the frame's inverse 2D FFT.

use fvr_core::renderer::FrameGrid;
use num_complex::Complex;

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::shaders;

/// `FftParams` of `fft.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct FftParams {
    batch: u32,
    batch_stride: u32,
    elem_stride: u32,
    _pad: u32,
}

/// Whether `n` is `2^a 3^b 5^c` (the radices the shader has).
pub fn is_5_smooth(n: usize) -> bool {
    if n == 0 {
        return false;
    }
    let mut r = n;
    for p in [2, 3, 5] {
        while r.is_multiple_of(p) {
            r /= p;
        }
    }
    r == 1
}

/// How a batch of lines sits in a buffer of complex values: line `b`,
/// element `i` at `b * batch_stride + i * elem_stride`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lines {
    /// Number of lines (one workgroup each).
    pub batch: usize,
    /// Offset between consecutive lines, in complex values.
    pub batch_stride: usize,
    /// Offset between consecutive elements of a line, in complex values.
    pub elem_stride: usize,
}

/// A bound batch of lines: its uniform and bind group, built once.
#[derive(Debug)]
pub struct FftBinding {
    group: wgpu::BindGroup,
    batch: u32,
    _params: wgpu::Buffer,
}

/// Unnormalised batched FFTs of one length `n = 2^a 3^b 5^c` in
/// workgroup memory: `out[m] = sum_j x[j] exp(s 2 pi i j m / n)` with `s = +1`
/// for the inverse. One workgroup per line, so `n` is bounded by the
/// device's `max_compute_workgroup_storage_size` (16 bytes per point).
#[derive(Debug)]
pub struct GpuFft {
    n: usize,
    lines: wgpu::ComputePipeline,
    c2r: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    twiddles: wgpu::Buffer,
    dummy_real: wgpu::Buffer,
}

fn storage(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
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

impl GpuFft {
    /// Pipelines and the twiddle table for length `n`; `inverse` picks the
    /// sign of the exponent (+ for the inverse).
    pub fn new(ctx: &GpuContext, n: usize, inverse: bool) -> Result<Self, GpuError> {
        if !is_5_smooth(n) {
            return Err(GpuError::Unsupported(format!(
                "FFT length {n}: the GPU FFT handles 2^a 3^b 5^c"
            )));
        }
        let limits = ctx.limits();
        let shared = 16 * n as u64;
        if shared > limits.max_compute_workgroup_storage_size as u64 {
            return Err(GpuError::ExceedsLimit {
                what: format!("a workgroup FFT of length {n}"),
                need: shared,
                limit_name: "max_compute_workgroup_storage_size",
                limit: limits.max_compute_workgroup_storage_size as u64,
            });
        }
        let sign = if inverse { 1.0 } else { -1.0 };
        let tau = 2.0 * std::f64::consts::PI;
        let table: Vec<[f32; 2]> = (0..n)
            .map(|m| {
                let c = Complex::from_polar(1.0, sign * tau * m as f64 / n as f64);
                [c.re as f32, c.im as f32]
            })
            .collect();
        let device = &ctx.device;
        let dir = if inverse { "inverse" } else { "forward" };
        ctx.scoped(&format!("building the {dir} FFT of length {n}"), || {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("fvr fft.wgsl"),
                source: wgpu::ShaderSource::Wgsl(shaders::FFT.into()),
            });
            let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&format!("fvr fft {n} layout")),
                entries: &[
                    wgpu::BindGroupLayoutEntry {
                        binding: 0,
                        visibility: wgpu::ShaderStages::COMPUTE,
                        ty: wgpu::BindingType::Buffer {
                            ty: wgpu::BufferBindingType::Uniform,
                            has_dynamic_offset: false,
                            min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<FftParams>() as u64),
                        },
                        count: None,
                    },
                    storage(1, true),
                    storage(2, false),
                    storage(3, false),
                ],
            });
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&format!("fvr fft {n} pipeline layout")),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let constants = [("N", n as f64), ("TWO_N", 2.0 * n as f64), ("SIGN", sign)];
            let pipeline = |entry: &str| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&format!("fvr fft {n} {dir} {entry}")),
                    layout: Some(&pipeline_layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &constants,
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
            };
            let lines = pipeline("fft_lines");
            let c2r = pipeline("c2r_lines");
            let twiddles = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("fvr fft {n} {dir} twiddles")),
                size: (n * 8) as u64,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            ctx.queue.write_buffer(&twiddles, 0, bytemuck::cast_slice(&table));
            let dummy_real = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr fft unused real output"),
                size: 16,
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: false,
            });
            Self {
                n,
                lines,
                c2r,
                layout,
                twiddles,
                dummy_real,
            }
        })
    }

    /// The transform length.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false (a length is at least 1).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Binds `lines` of `data` (complex f32, `vec2<f32>`), and for
    /// [`GpuFft::encode_c2r`] the real output `real_out` (`batch * n` f32),
    /// after checking that every index stays inside the buffers.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        label: &str,
        lines: Lines,
        data: &wgpu::Buffer,
        real_out: Option<&wgpu::Buffer>,
    ) -> Result<FftBinding, GpuError> {
        let n = self.n;
        let len = data.size() as usize / 8;
        let last = |count: usize| (lines.batch.max(1) - 1) * lines.batch_stride + (count - 1) * lines.elem_stride;
        let reach = if real_out.is_some() { last(n / 2 + 1) } else { last(n) };
        if lines.batch == 0 || reach >= len {
            return Err(GpuError::Unsupported(format!(
                "{label}: {lines:?} of length {n} reach element {reach} of a buffer of {len}"
            )));
        }
        if let Some(real) = real_out {
            if !n.is_multiple_of(2) || (real.size() as usize) < 4 * n * lines.batch {
                return Err(GpuError::Unsupported(format!(
                    "{label}: a complex-to-real FFT needs an even length ({n}) and {} bytes of output ({} given)",
                    4 * n * lines.batch,
                    real.size()
                )));
            }
        }
        let limit = ctx.limits().max_compute_workgroups_per_dimension;
        if lines.batch as u64 > limit as u64 {
            return Err(GpuError::ExceedsLimit {
                what: format!("{label}: {} FFT lines", lines.batch),
                need: lines.batch as u64,
                limit_name: "max_compute_workgroups_per_dimension",
                limit: limit as u64,
            });
        }
        let values = FftParams {
            batch: lines.batch as u32,
            batch_stride: lines.batch_stride as u32,
            elem_stride: lines.elem_stride as u32,
            _pad: 0,
        };
        ctx.scoped(&format!("binding {label}"), || {
            let params = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("{label} params")),
                size: std::mem::size_of::<FftParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            ctx.queue.write_buffer(&params, 0, bytemuck::bytes_of(&values));
            let group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&format!("{label} bind group")),
                layout: &self.layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: params.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: self.twiddles.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: data.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: real_out.unwrap_or(&self.dummy_real).as_entire_binding(),
                    },
                ],
            });
            FftBinding {
                group,
                batch: lines.batch as u32,
                _params: params,
            }
        })
    }

    /// Records the in-place complex FFT of every bound line.
    pub fn encode_lines(&self, pass: &mut wgpu::ComputePass<'_>, binding: &FftBinding) {
        pass.set_pipeline(&self.lines);
        pass.set_bind_group(0, &binding.group, &[]);
        pass.dispatch_workgroups(binding.batch, 1, 1);
    }

    /// Records the complex-to-real transform of every bound Hermitian half
    /// line (elements `0..=n/2`) into the real output.
    pub fn encode_c2r(&self, pass: &mut wgpu::ComputePass<'_>, binding: &FftBinding) {
        pass.set_pipeline(&self.c2r);
        pass.set_bind_group(0, &binding.group, &[]);
        pass.dispatch_workgroups(binding.batch, 1, 1);
    }
}

/// The frame's inverse 2D FFT, as the CPU renderer does it: the complex
/// inverse along `v` of every slice column `k` (in place in the slice
/// buffer), then the complex-to-real inverse along `u` of every row `b`
/// (the `k = 0` and `k = mu/2` imaginary parts dropped) into a real buffer
/// `[b][a]` of `mv * mu` f32, unnormalised (the crop scales by `du dv V`).
#[derive(Debug)]
pub struct GpuFrameFft {
    grid: FrameGrid,
    fft_v: GpuFft,
    fft_u: GpuFft,
    bind_v: FftBinding,
    bind_u: FftBinding,
    real: wgpu::Buffer,
}

impl GpuFrameFft {
    /// Pipelines and bindings for `grid`, reading `slice` (the
    /// [`crate::GpuSlicer::slice_buffer`] of the same grid).
    pub fn new(ctx: &GpuContext, grid: FrameGrid, slice: &wgpu::Buffer) -> Result<Self, GpuError> {
        let (mu, mv) = (grid.mu, grid.mv);
        let ku = mu / 2 + 1;
        let fft_v = GpuFft::new(ctx, mv, true)?;
        let fft_u = GpuFft::new(ctx, mu, true)?;
        let real_bytes = (mu * mv * 4) as u64;
        let limits = ctx.limits();
        if real_bytes > limits.max_storage_buffer_binding_size.min(limits.max_buffer_size) {
            return Err(GpuError::ExceedsLimit {
                what: format!("the {mu}x{mv} real image grid"),
                need: real_bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: limits.max_storage_buffer_binding_size,
            });
        }
        let real = ctx.scoped("creating the real image grid", || {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr frame real grid"),
                size: real_bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        })?;
        let bind_v = fft_v.bind(
            ctx,
            "fvr frame fft v",
            Lines {
                batch: ku,
                batch_stride: mv,
                elem_stride: 1,
            },
            slice,
            None,
        )?;
        let bind_u = fft_u.bind(
            ctx,
            "fvr frame fft u",
            Lines {
                batch: mv,
                batch_stride: 1,
                elem_stride: mv,
            },
            slice,
            Some(&real),
        )?;
        Ok(Self {
            grid,
            fft_v,
            fft_u,
            bind_v,
            bind_u,
            real,
        })
    }

    /// Records both transforms, as one compute pass that writes
    /// `timestamps` (when given) at its start and end.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, timestamps: Option<wgpu::ComputePassTimestampWrites<'_>>) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("fvr frame inverse fft"),
            timestamp_writes: timestamps,
        });
        self.fft_v.encode_lines(&mut pass, &self.bind_v);
        self.fft_u.encode_c2r(&mut pass, &self.bind_u);
    }

    /// The real grid `[b][a]`, `mv * mu` f32.
    pub fn real_buffer(&self) -> &wgpu::Buffer {
        &self.real
    }

    /// Reads the real grid back (tests and file output).
    pub fn read_real(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        let bytes = ctx.read_buffer(&self.real, self.real.size(), "reading the image grid back")?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// The frame grid.
    pub fn frame_grid(&self) -> FrameGrid {
        self.grid
    }
}
