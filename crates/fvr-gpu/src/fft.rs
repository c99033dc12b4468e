//! Batched FFTs on the GPU (`shaders/fft.wgsl`) and the frame's inverse 2D FFT.
//!
//! [`GpuFft`] runs unnormalised FFTs of any length `n = 2^a 3^b 5^c`, in
//! place on lines of a complex buffer, or complex-to-real from Hermitian half
//! lines into a real buffer. How, depends on the device's
//! `max_compute_workgroup_storage_size` (16 bytes per point; 32 KiB on most
//! adapters, so one workgroup holds `n <= 2048`):
//!
//! * a line that fits one workgroup runs in one pass in workgroup memory
//!   (mixed-radix Stockham); short lines share a workgroup, up to the
//!   [`FftWorkgroup`]'s points (1024 by default), interleaved (point `i`
//!   of line `s` at `i G + s`), so that the workgroup's invocations have
//!   work and, for lines interleaved in memory (the frame's `u` layout),
//!   adjacent invocations read adjacent values;
//! * a longer line runs Bailey's four-step algorithm in two passes through a
//!   global scratch buffer, `n = n1 n2` with both factors fitting (the split
//!   with the fewest Stockham stages, then the most balanced: 2160 =
//!   36 x 60): strided FFTs of length `n1`, the twiddle
//!   `exp(s 2 pi i j2 k1 / n)` applied on their store, FFTs of length `n2`
//!   whose store writes the transposed, final order back in place. Each
//!   workgroup of these passes takes several adjacent subsequences (up to
//!   the setting's points in all), so its memory accesses run over
//!   adjacent values. With 32 KiB per workgroup this reaches `n = 2048^2`;
//! * a complex-to-real line (even `n`) is packed: the real output is
//!   computed as `z[m] = x[2m] + i x[2m+1]`, a complex transform of length
//!   `n/2` whose input is built from the half spectrum on load (each
//!   invocation reads `X[k]` and `X[n/2 - k]` once and builds both values of
//!   the packed line they give). Half the length, half the workgroup memory:
//!   one pass up to twice the workgroup limit (e.g. 2160 or 4096 for 2048^2
//!   images). This replaced a full complex transform of the Hermitian
//!   extension: twice as fast on lavapipe.
//!
//! The Stockham kernel, and why (the reasons hold on GPUs as on lavapipe,
//! where each was measured; the wall times are in the tests' timing test):
//!
//! * stages of radix 15 (3 x 5), 9 (3 x 3), 8 (2 x 4), 5, 4, 3 and 2 with the
//!   fewest stages (1080 = 15 x 9 x 8, 540 = 15 x 9 x 4, 2048 =
//!   8 x 8 x 8 x 4): every stage is a round trip of all points through
//!   workgroup memory, twiddle loads and a barrier, while the butterflies
//!   stay in registers. Radix 9 made 1080 x 1080 frames 25 % faster, 15
//!   another 8 %; radix 4 (over 2 x 2) 1.5x at 1024;
//! * each radix's butterfly is straight-line code (no indexed private
//!   arrays, which a GPU puts in scratch memory), and the stage counts are
//!   override constants looped over with constant trip counts: a pipeline
//!   holds only the butterflies its length uses and never branches on the
//!   radix (the radix picked at run time in one loop was 1.6x slower);
//! * the first stage multiplies by no twiddles (they are all 1) and reads
//!   its inputs straight from global memory, the last stage writes straight
//!   to global memory: two round trips through workgroup memory fewer (20 %
//!   at 1080 x 1080). Those stages walk along the lines where global memory
//!   is contiguous along them (contiguous lines, scratch rows, real output
//!   rows), so accesses stay coalesced. (Not the packed complex-to-real
//!   load, which pairs `X[k]` with `X[n/2 - k]`: building each packed value
//!   from two reads in the first stage was slower.)
//! * twiddles come from a table computed in f64 (rounded once to f32), not
//!   from `sin`/`cos` or products of twiddles, which GPUs compute less
//!   accurately; the branches that skip work at run time (a twiddle-free
//!   first stage chosen by `ns == 1`) measured slower than the work, so
//!   every such choice is a constant at its call and compiled away;
//! * in workgroup memory, a stage's reads are conflict-free (adjacent
//!   invocations, adjacent words), its writes too once `G ns` (the run of
//!   adjacent outputs) reaches the bank count: only the early stages of
//!   long lines have Stockham's usual strided writes;
//! * 64 invocations per workgroup: more (one per 8 or 16 points) measured
//!   slower on lavapipe; 1024 points per workgroup (16 KiB) let a GPU core
//!   hold several workgroups. Both are settings ([`FftWorkgroup`],
//!   `FVR_GPU_FFT_WORKGROUP`) that change no result, for a GPU to be
//!   measured under each.
//!
//! Everything (pipelines, twiddle table, bind groups, the scratch buffer) is
//! built once by [`GpuFft::new`] and [`GpuFft::bind`]; the encode methods
//! only record dispatches. Twiddles are computed in f64 and rounded to f32:
//! the four-step path adds one rounded multiply per element, and the f32
//! error grows slowly with `n` (relative RMSE about 1.2e-7 at 2048 in one
//! pass, 1.5e-7 at 16200 in two; the tests print it).

use fvr_core::renderer::FrameGrid;
use num_complex::Complex;

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::layout::storage_entry;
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

/// The split `n = n1 n2` with `n1 <= n2 <= max` and `n1 > 1` with the
/// fewest Stockham stages in all (each a round trip through workgroup
/// memory and a barrier), then the most balanced (the most workgroups in
/// each pass), or `None` when there is none.
fn split(n: usize, max: usize) -> Option<(usize, usize)> {
    let stages = |m: usize| radices(m).iter().sum::<usize>();
    (2..=n)
        .take_while(|&d| d * d <= n)
        .filter(|&d| n.is_multiple_of(d) && n / d <= max)
        .min_by_key(|&d| (stages(d) + stages(n / d), n / d))
        .map(|d| (d, n / d))
}

/// The radices of the shader's Stockham stages, in the order it runs them.
const RADICES: [usize; 7] = [15, 5, 9, 3, 8, 4, 2];

/// The Stockham stages of length `n = 2^a 3^b 5^c`: how many of each of
/// [`RADICES`]. The fewest stages (each one a round trip through
/// workgroup memory and a barrier): `3^b` as 9s, a leftover 3 with a 5 as
/// one 15, `2^a` as 8s ending in one 4, two 4s (rather than 8 x 2) or, for
/// `a = 1`, one 2.
fn radices(n: usize) -> [usize; 7] {
    let mut r = n;
    let mut count = |p: usize| {
        let mut c = 0;
        while r.is_multiple_of(p) {
            r /= p;
            c += 1;
        }
        c
    };
    let (c5, c3, a) = (count(5), count(3), count(2));
    let (c8, c4, c2) = match (a, a % 3) {
        (1, _) => (0, 0, 1),
        (_, 0) => (a / 3, 0, 0),
        (_, 2) => (a / 3, 1, 0),
        _ => (a / 3 - 1, 2, 0),
    };
    let c15 = usize::from(c3 % 2 == 1 && c5 > 0);
    [c15, c5 - c15, c3 / 2, c3 % 2 - c15, c8, c4, c2]
}

/// The Stockham stages of a pipeline of length `len`: the radix of the
/// first (1, a copy, for `len = 1`) and of the last (0 when the first is
/// the only one), which run on their own (the first without twiddles and
/// reading global memory, the last writing it), and how many of each of
/// [`RADICES`] run in between.
fn stockham(len: usize) -> (usize, usize, [usize; 7]) {
    fn take(counts: &mut [usize; 7], at: Option<usize>) -> Option<usize> {
        let i = at?;
        counts[i] -= 1;
        Some(RADICES[i])
    }
    let mut counts = radices(len);
    let at = counts.iter().position(|&c| c > 0);
    let first = take(&mut counts, at).unwrap_or(1);
    let at = counts.iter().rposition(|&c| c > 0);
    let last = take(&mut counts, at).unwrap_or(0);
    (first, last, counts)
}

/// How a batch of lines sits in a buffer of complex values: line `b`,
/// element `i` at `b * batch_stride + i * elem_stride`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lines {
    /// Number of lines.
    pub batch: usize,
    /// Offset between consecutive lines, in complex values.
    pub batch_stride: usize,
    /// Offset between consecutive elements of a line, in complex values.
    pub elem_stride: usize,
}

/// A bound batch of lines: its uniform, bind group, scratch and dispatch
/// grids, built once.
#[derive(Debug)]
pub struct FftBinding {
    group: wgpu::BindGroup,
    /// Bound with a real output, for [`GpuFft::encode_c2r`].
    c2r: bool,
    /// Workgroups `(x, y)` of each pass of the plan it was bound for.
    grids: Vec<(u32, u32)>,
    _params: wgpu::Buffer,
    _scratch: Option<wgpu::Buffer>,
}

/// One dispatch of a plan: the pipeline, and its workgroups: `per_line`
/// per line, or one per `lines` lines.
#[derive(Debug)]
struct Pass {
    pipeline: wgpu::ComputePipeline,
    per_line: usize,
    lines: usize,
}

/// How one kind of transform (complex, or complex-to-real) runs.
#[derive(Debug)]
struct Plan {
    passes: Vec<Pass>,
    /// Scratch complex values per line (0 for one pass).
    scratch: usize,
    /// For messages and tests, e.g. "two passes, 45 x 48".
    describe: String,
}

/// Unnormalised batched FFTs of one length `n = 2^a 3^b 5^c`:
/// `out[m] = sum_j x[j] exp(s 2 pi i j m / n)` with `s = +1` for the
/// inverse. One pass in workgroup memory when `16 n` bytes (`8 n` for the
/// packed complex-to-real transform) fit the device's
/// `max_compute_workgroup_storage_size`, two passes through a scratch buffer
/// (four-step) otherwise; see the module docs.
#[derive(Debug)]
pub struct GpuFft {
    n: usize,
    complex: Option<Plan>,
    c2r: Option<Plan>,
    layout: wgpu::BindGroupLayout,
    twiddles: wgpu::Buffer,
    /// Bound where a pass has no real output or no scratch.
    unused: wgpu::Buffer,
    workgroup: FftWorkgroup,
}

/// The largest storage buffer one binding may hold, in bytes.
fn max_binding(limits: &wgpu::Limits) -> u64 {
    limits.max_storage_buffer_binding_size.min(limits.max_buffer_size)
}

/// The environment variable that sets the FFT passes' workgroups
/// (`THREADS/POINTS`, e.g. `128/2048`) for every [`GpuFft::new`] and
/// [`GpuFrameFft::new`]; unset, they are [`FftWorkgroup::default_for`]
/// the device.
pub const FFT_WORKGROUP_ENV: &str = "FVR_GPU_FFT_WORKGROUP";

/// How the FFT passes fill a workgroup: `threads` invocations (the
/// shader's `THREADS` override) sharing lines or subsequences of up to
/// `points` points in all (the lines per workgroup `G` for short lines, the
/// subsequences per workgroup of the two-pass path; a line longer than
/// `points` still takes a workgroup of its own).
///
/// Each stage's butterflies are shared out in strides of `threads`, and
/// `points` only groups lines, so every setting does the same arithmetic
/// on every value (the fvr-gpu tests check the transforms agree exactly).
/// What changes is occupancy: a GPU core holds as many workgroups as its
/// registers and workgroup memory (16 bytes per point) allow, and hides
/// the barriers' latency with the others. Which is fastest is the
/// hardware's to say; `fvr bench --section gpu` measures
/// [`FftWorkgroup::SWEEP`] on the adapter it finds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FftWorkgroup {
    /// Invocations per workgroup.
    pub threads: u32,
    /// Points a workgroup aims at (16 bytes of workgroup memory each).
    pub points: u32,
}

impl FftWorkgroup {
    /// 64 invocations on 1024 points (16 KiB). On lavapipe, more
    /// invocations (one per 8 or 16 points) measured slower, and 2048
    /// points (all of 32 KiB) 10 to 17 % faster for the frame's lengths;
    /// 1024 is kept because at 64 invocations 2048 points halve the
    /// workgroups and warps a GPU core holds. 64 is one AMD wavefront or
    /// two NVIDIA warps.
    pub const DEFAULT: Self = Self {
        threads: 64,
        points: 1024,
    };

    /// The settings `fvr bench` compares: 32 to 256 invocations on 512 to
    /// 2048 points (2048 needs 32 KiB of workgroup memory; a device with
    /// less refuses it).
    pub const SWEEP: [Self; 8] = [
        Self::DEFAULT,
        Self {
            threads: 32,
            points: 1024,
        },
        Self {
            threads: 128,
            points: 1024,
        },
        Self {
            threads: 256,
            points: 1024,
        },
        Self {
            threads: 64,
            points: 512,
        },
        Self {
            threads: 64,
            points: 2048,
        },
        Self {
            threads: 128,
            points: 2048,
        },
        Self {
            threads: 256,
            points: 2048,
        },
    ];

    /// [`FftWorkgroup::DEFAULT`] on a device with `limits`: its points cut
    /// to what the device's workgroup memory holds where that is under
    /// 16 KiB (below WebGPU's guarantee: devices made with lowered limits).
    pub fn default_for(limits: &wgpu::Limits) -> Self {
        Self {
            points: Self::DEFAULT
                .points
                .min(limits.max_compute_workgroup_storage_size / 16)
                .max(1),
            ..Self::DEFAULT
        }
    }

    /// The setting [`FFT_WORKGROUP_ENV`] names, else
    /// [`FftWorkgroup::default_for`] the device's `limits`.
    ///
    /// # Errors
    /// [`GpuError::Setting`] when the variable is set to anything but
    /// `THREADS/POINTS` with threads from 1 to 1024 and points from 1 to
    /// 65536.
    pub fn from_env(limits: &wgpu::Limits) -> Result<Self, GpuError> {
        Ok(crate::error::env_setting(FFT_WORKGROUP_ENV)?.unwrap_or_else(|| Self::default_for(limits)))
    }

    /// Checks the setting against the device's limits: the invocations
    /// per workgroup and along x, and `16 points` bytes of workgroup memory.
    ///
    /// # Errors
    /// [`GpuError::Unsupported`] for 0 invocations or points, and
    /// [`GpuError::ExceedsLimit`] naming the limit the setting is over.
    pub fn check(self, limits: &wgpu::Limits) -> Result<(), GpuError> {
        if self.threads == 0 || self.points == 0 {
            return Err(GpuError::Unsupported(format!(
                "the FFT workgroup {self}: 0 invocations or points"
            )));
        }
        crate::error::within_limits(
            || format!("the FFT workgroup {self}"),
            &[
                (
                    u64::from(self.threads),
                    "max_compute_invocations_per_workgroup",
                    limits.max_compute_invocations_per_workgroup,
                ),
                (
                    u64::from(self.threads),
                    "max_compute_workgroup_size_x",
                    limits.max_compute_workgroup_size_x,
                ),
                (
                    16 * u64::from(self.points),
                    "max_compute_workgroup_storage_size",
                    limits.max_compute_workgroup_storage_size,
                ),
            ],
        )
    }
}

impl Default for FftWorkgroup {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl std::fmt::Display for FftWorkgroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.threads, self.points)
    }
}

impl std::str::FromStr for FftWorkgroup {
    type Err = String;

    /// `THREADS/POINTS` (`128/2048`): invocations from 1 to 1024, points
    /// from 1 to 65536.
    fn from_str(s: &str) -> Result<Self, String> {
        let (threads, points) = s
            .trim()
            .split_once('/')
            .ok_or_else(|| format!("expected an FFT workgroup THREADS/POINTS such as 128/2048, got {s:?}"))?;
        Ok(Self {
            threads: crate::error::whole_number(threads, "the FFT workgroup's invocations", 1024)?,
            points: crate::error::whole_number(points, "the FFT workgroup's points", 65536)?,
        })
    }
}

/// Subsequences of length `len` per workgroup of a two-pass FFT: the
/// largest divisor of `count` (so a workgroup stays inside one line) with
/// at most `max` points in all.
fn group(len: usize, count: usize, max: usize) -> usize {
    (1..=count)
        .rev()
        .find(|&g| count.is_multiple_of(g) && g * len <= max)
        .unwrap_or(1)
}

/// A dispatch grid `(x, y)` with at least `count` workgroups and neither
/// side over `limit` (the shader skips the surplus of the last row).
fn grid(count: usize, limit: u32) -> Option<(u32, u32)> {
    let limit = limit as usize;
    if count == 0 || limit == 0 {
        return None;
    }
    let x = count.min(limit);
    let y = count.div_ceil(x);
    (y <= limit).then_some((x as u32, y as u32))
}

/// A pipeline's entry point and override constants, and its workgroups:
/// `per_line` per line, or one per `lines` lines.
struct Stage {
    entry: &'static str,
    /// `KIND` of `fft.wgsl`, which entry point.
    kind: u32,
    len: usize,
    other: usize,
    /// Lines (one pass) or subsequences (two passes) per workgroup.
    group: usize,
    packed: bool,
    per_line: usize,
    lines: usize,
}

impl GpuFft {
    /// Pipelines and the twiddle table for length `n`; `inverse` picks the
    /// sign of the exponent (+ for the inverse). Builds both the complex
    /// transform and, for even `n`, the complex-to-real one. The workgroups
    /// are [`FftWorkgroup::from_env`]'s (64 invocations on 1024 points
    /// unless [`FFT_WORKGROUP_ENV`] says otherwise).
    pub fn new(ctx: &GpuContext, n: usize, inverse: bool) -> Result<Self, GpuError> {
        Self::with_workgroup(ctx, n, inverse, FftWorkgroup::from_env(&ctx.limits())?)
    }

    /// As [`GpuFft::new`], with the workgroups given (see [`FftWorkgroup`]).
    pub fn with_workgroup(
        ctx: &GpuContext,
        n: usize,
        inverse: bool,
        workgroup: FftWorkgroup,
    ) -> Result<Self, GpuError> {
        Self::build(ctx, n, inverse, true, n.is_multiple_of(2), workgroup)
    }

    /// The passes of the complex transform (`complex`) and the
    /// complex-to-real one (`c2r`), after checking the device limits.
    fn stages(
        ctx: &GpuContext,
        n: usize,
        complex: bool,
        c2r: bool,
        workgroup: FftWorkgroup,
    ) -> Result<[Option<Vec<Stage>>; 2], GpuError> {
        let limits = ctx.limits();
        // Twiddles, data, real output, scratch.
        if limits.max_storage_buffers_per_shader_stage < 4 {
            return Err(GpuError::ExceedsLimit {
                what: "the FFT's storage buffers".into(),
                need: 4,
                limit_name: "max_storage_buffers_per_shader_stage",
                limit: limits.max_storage_buffers_per_shader_stage as u64,
            });
        }
        workgroup.check(&limits)?;
        let storage = limits.max_compute_workgroup_storage_size as u64;
        let max = (storage / 16) as usize;
        let too_long = |what: String, need: usize| GpuError::ExceedsLimit {
            what,
            need: 16 * need as u64,
            limit_name: "max_compute_workgroup_storage_size",
            limit: storage,
        };
        let points = workgroup.points as usize;
        let single = |entry, kind, len: usize| {
            // Short lines: several per workgroup.
            let g = (points / len).max(1);
            Stage {
                entry,
                kind,
                len,
                other: 1,
                group: g,
                packed: kind == 1,
                per_line: 1,
                lines: g,
            }
        };
        let four_step = |h: usize, packed: bool| -> Result<Vec<Stage>, GpuError> {
            let (n1, n2) = split(h, max).ok_or_else(|| {
                // The smallest longer factor any split has, for the message.
                let need = split(h, h).map_or(h, |(_, b)| b);
                too_long(
                    format!("a two-pass FFT of length {h} (a workgroup FFT of its split's longer factor {need})"),
                    need,
                )
            })?;
            let (g1, g2) = (group(n1, n2, points), group(n2, n1, points));
            Ok(vec![
                Stage {
                    entry: "four_step",
                    kind: 2,
                    len: n1,
                    other: n2,
                    group: g1,
                    packed,
                    per_line: n2 / g1,
                    lines: 1,
                },
                Stage {
                    entry: "four_step",
                    kind: 3,
                    len: n2,
                    other: n1,
                    group: g2,
                    packed,
                    per_line: n1 / g2,
                    lines: 1,
                },
            ])
        };
        let complex = if !complex {
            None
        } else if n <= max {
            Some(vec![single("fft_lines", 0, n)])
        } else {
            Some(four_step(n, false)?)
        };
        let c2r = if !c2r {
            None
        } else if !n.is_multiple_of(2) {
            return Err(GpuError::Unsupported(format!(
                "a complex-to-real FFT of odd length {n}"
            )));
        } else if n / 2 <= max {
            Some(vec![single("c2r_packed", 1, n / 2)])
        } else {
            Some(four_step(n / 2, true)?)
        };
        Ok([complex, c2r])
    }

    /// [`GpuFft::new`] building only the transforms asked for (the frame
    /// needs one of each length).
    fn build(
        ctx: &GpuContext,
        n: usize,
        inverse: bool,
        complex: bool,
        c2r: bool,
        workgroup: FftWorkgroup,
    ) -> Result<Self, GpuError> {
        if !is_5_smooth(n) {
            return Err(GpuError::Unsupported(format!(
                "FFT length {n}: the GPU FFT handles 2^a 3^b 5^c"
            )));
        }
        let [complex, c2r] = Self::stages(ctx, n, complex, c2r, workgroup)?;
        let table_bytes = 8 * n as u64;
        let limits = ctx.limits();
        if table_bytes > max_binding(&limits) {
            return Err(GpuError::ExceedsLimit {
                what: format!("the twiddle table of an FFT of length {n}"),
                need: table_bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: max_binding(&limits),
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
                    storage_entry(1, true),
                    storage_entry(2, false),
                    storage_entry(3, false),
                    storage_entry(4, false),
                ],
            });
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&format!("fvr fft {n} pipeline layout")),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let pipeline = |s: &Stage| {
                let (first, last, counts) = stockham(s.len);
                let constants = [
                    ("N", s.len as f64),
                    ("THREADS", f64::from(workgroup.threads)),
                    ("SIGN", sign),
                    ("TW_STRIDE", (n / s.len) as f64),
                    ("OTHER", s.other as f64),
                    ("G", s.group as f64),
                    ("PACKED", f64::from(u8::from(s.packed))),
                    ("BUF", (2 * s.len * s.group) as f64),
                    ("KIND", f64::from(s.kind)),
                    ("FIRST", first as f64),
                    ("LAST", last as f64),
                    ("C15", counts[0] as f64),
                    ("C5", counts[1] as f64),
                    ("C9", counts[2] as f64),
                    ("C3", counts[3] as f64),
                    ("C8", counts[4] as f64),
                    ("C4", counts[5] as f64),
                    ("C2", counts[6] as f64),
                ];
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&format!(
                        "fvr fft {n} {dir} {} (KIND {}, length {})",
                        s.entry, s.kind, s.len
                    )),
                    layout: Some(&pipeline_layout),
                    module: &module,
                    entry_point: Some(s.entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &constants,
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
            };
            let plan = |stages: Vec<Stage>| {
                let scratch = if stages.len() > 1 {
                    stages[0].len * stages[0].other
                } else {
                    0
                };
                let describe = match &stages[..] {
                    [one] if one.packed => format!("one pass, packed to length {}", one.len),
                    [_] => "one pass".to_string(),
                    [first, second, ..] => format!(
                        "two passes, {} x {}{}",
                        first.len,
                        second.len,
                        if first.packed { " (packed)" } else { "" }
                    ),
                    [] => "none".to_string(),
                };
                let passes = stages
                    .iter()
                    .map(|s| Pass {
                        pipeline: pipeline(s),
                        per_line: s.per_line,
                        lines: s.lines,
                    })
                    .collect();
                Plan {
                    passes,
                    scratch,
                    describe,
                }
            };
            let complex = complex.map(plan);
            let c2r = c2r.map(plan);
            let twiddles = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("fvr fft {n} {dir} twiddles")),
                size: table_bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            ctx.queue.write_buffer(&twiddles, 0, bytemuck::cast_slice(&table));
            let unused = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr fft unused real output / scratch"),
                size: 16,
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: false,
            });
            Self {
                n,
                complex,
                c2r,
                layout,
                twiddles,
                unused,
                workgroup,
            }
        })
    }

    /// The passes' workgroups.
    pub fn workgroup(&self) -> FftWorkgroup {
        self.workgroup
    }

    /// The transform length.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false (a length is at least 1).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// How the complex transform runs ("one pass", "two passes, 45 x 48": the pass lengths).
    pub fn describe(&self) -> &str {
        self.complex.as_ref().map_or("not built", |p| &p.describe)
    }

    /// How the complex-to-real transform runs (see [`GpuFft::describe`]).
    pub fn describe_c2r(&self) -> &str {
        self.c2r.as_ref().map_or("not built", |p| &p.describe)
    }

    /// Bytes of scratch a binding of `batch` lines needs (0 for one pass),
    /// complex or, with `c2r`, complex-to-real.
    pub fn scratch_bytes(&self, batch: usize, c2r: bool) -> u64 {
        let plan = if c2r { &self.c2r } else { &self.complex };
        plan.as_ref().map_or(0, |p| 8 * (p.scratch * batch) as u64)
    }

    /// Binds `lines` of `data` (complex f32, `vec2<f32>`), and for
    /// [`GpuFft::encode_c2r`] the real output `real_out` (`batch * n` f32),
    /// after checking that every index stays inside the buffers. A
    /// two-pass length gets its own scratch buffer.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        label: &str,
        lines: Lines,
        data: &wgpu::Buffer,
        real_out: Option<&wgpu::Buffer>,
    ) -> Result<FftBinding, GpuError> {
        self.bind_with_scratch(ctx, label, lines, data, real_out, None)
    }

    /// [`GpuFft::bind`] with a caller's scratch buffer (at least
    /// [`GpuFft::scratch_bytes`], `STORAGE`), so transforms that run one
    /// after the other can share one; `None` creates one when needed.
    pub fn bind_with_scratch(
        &self,
        ctx: &GpuContext,
        label: &str,
        lines: Lines,
        data: &wgpu::Buffer,
        real_out: Option<&wgpu::Buffer>,
        scratch: Option<&wgpu::Buffer>,
    ) -> Result<FftBinding, GpuError> {
        let n = self.n;
        let c2r = real_out.is_some();
        let plan = if c2r { &self.c2r } else { &self.complex };
        let Some(plan) = plan else {
            return Err(GpuError::Unsupported(format!(
                "{label}: this FFT of length {n} was built without the {} transform",
                if c2r {
                    "complex-to-real (an even length)"
                } else {
                    "complex"
                }
            )));
        };
        let len = data.size() as usize / 8;
        let last = |count: usize| (lines.batch.max(1) - 1) * lines.batch_stride + (count - 1) * lines.elem_stride;
        let reach = if c2r { last(n / 2 + 1) } else { last(n) };
        if lines.batch == 0 || reach >= len {
            return Err(GpuError::Unsupported(format!(
                "{label}: {lines:?} of length {n} reach element {reach} of a buffer of {len}"
            )));
        }
        if let Some(real) = real_out {
            if (real.size() as usize) < 4 * n * lines.batch {
                return Err(GpuError::Unsupported(format!(
                    "{label}: a complex-to-real FFT of length {n} needs {} bytes of output ({} given)",
                    4 * n * lines.batch,
                    real.size()
                )));
            }
        }
        // The shader indexes in u32.
        let scratch_len = plan.scratch * lines.batch;
        if [reach, n * lines.batch, scratch_len]
            .iter()
            .any(|&i| i > u32::MAX as usize)
        {
            return Err(GpuError::Unsupported(format!(
                "{label}: {lines:?} of length {n} index past u32"
            )));
        }
        let limits = ctx.limits();
        for buffer in std::iter::once(data).chain(real_out) {
            if buffer.size() > max_binding(&limits) {
                return Err(GpuError::ExceedsLimit {
                    what: format!("{label}: binding a buffer of {} bytes", buffer.size()),
                    need: buffer.size(),
                    limit_name: "max_storage_buffer_binding_size",
                    limit: max_binding(&limits),
                });
            }
        }
        let per_dim = limits.max_compute_workgroups_per_dimension;
        let mut grids = Vec::with_capacity(plan.passes.len());
        for pass in &plan.passes {
            let count = lines.batch.div_ceil(pass.lines) * pass.per_line;
            let g = grid(count, per_dim).ok_or_else(|| GpuError::ExceedsLimit {
                what: format!("{label}: a grid of {count} FFT workgroups in rows of {per_dim}"),
                need: count.div_ceil(per_dim.max(1) as usize) as u64,
                limit_name: "max_compute_workgroups_per_dimension",
                limit: per_dim as u64,
            })?;
            grids.push(g);
        }
        let scratch_bytes = 8 * scratch_len as u64;
        match scratch {
            Some(s) if s.size() < scratch_bytes => {
                return Err(GpuError::Unsupported(format!(
                    "{label}: the scratch buffer has {} bytes, {scratch_bytes} needed",
                    s.size()
                )));
            }
            None if scratch_bytes > max_binding(&limits) => {
                return Err(GpuError::ExceedsLimit {
                    what: format!("{label}: the FFT scratch of {} lines of length {n}", lines.batch),
                    need: scratch_bytes,
                    limit_name: "max_storage_buffer_binding_size",
                    limit: max_binding(&limits),
                });
            }
            _ => {}
        }
        let values = FftParams {
            batch: lines.batch as u32,
            batch_stride: lines.batch_stride.min(u32::MAX as usize) as u32,
            elem_stride: lines.elem_stride.min(u32::MAX as usize) as u32,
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
            let own = (scratch.is_none() && scratch_bytes > 0).then(|| {
                ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("{label} scratch")),
                    size: scratch_bytes,
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: false,
                })
            });
            let scratch = scratch.or(own.as_ref()).unwrap_or(&self.unused);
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
                        resource: real_out.unwrap_or(&self.unused).as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: scratch.as_entire_binding(),
                    },
                ],
            });
            FftBinding {
                group,
                c2r,
                grids,
                _params: params,
                _scratch: own,
            }
        })
    }

    fn record(pass: &mut wgpu::ComputePass<'_>, plan: &Plan, binding: &FftBinding) {
        pass.set_bind_group(0, &binding.group, &[]);
        for (p, &(x, y)) in plan.passes.iter().zip(&binding.grids) {
            pass.set_pipeline(&p.pipeline);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// Records the in-place complex FFT of every bound line (a binding
    /// made without a real output).
    pub fn encode_lines(&self, pass: &mut wgpu::ComputePass<'_>, binding: &FftBinding) {
        assert!(!binding.c2r, "encode_lines with a complex-to-real binding");
        if let Some(plan) = &self.complex {
            Self::record(pass, plan, binding);
        }
    }

    /// Records the complex-to-real transform of every bound Hermitian half
    /// line (elements `0..=n/2`) into the real output (a binding made with
    /// one).
    pub fn encode_c2r(&self, pass: &mut wgpu::ComputePass<'_>, binding: &FftBinding) {
        assert!(binding.c2r, "encode_c2r with a binding without a real output");
        if let Some(plan) = &self.c2r {
            Self::record(pass, plan, binding);
        }
    }
}

/// The frame's inverse 2D FFT, as the CPU renderer does it: the complex
/// inverse along `v` of every slice column `k` (in place in the slice
/// buffer), then the complex-to-real inverse along `u` of every row `b`
/// (the `k = 0` and `k = mu/2` imaginary parts dropped) into a real buffer
/// `[b][a]` of `mv * mu` f32, unnormalised (the crop scales by `du dv V`).
/// Sides too long for one workgroup take two passes; both transforms share
/// one scratch buffer.
#[derive(Debug)]
pub struct GpuFrameFft {
    grid: FrameGrid,
    fft_v: GpuFft,
    fft_u: GpuFft,
    bind_v: FftBinding,
    bind_u: FftBinding,
    real: wgpu::Buffer,
    _scratch: Option<wgpu::Buffer>,
}

impl GpuFrameFft {
    /// Pipelines and bindings for `grid`, reading `slice` (the
    /// [`crate::GpuSlicer::slice_buffer`] of the same grid), with
    /// [`FftWorkgroup::from_env`]'s workgroups.
    pub fn new(ctx: &GpuContext, grid: FrameGrid, slice: &wgpu::Buffer) -> Result<Self, GpuError> {
        Self::with_workgroup(ctx, grid, slice, FftWorkgroup::from_env(&ctx.limits())?)
    }

    /// As [`GpuFrameFft::new`], with the workgroups given (see [`FftWorkgroup`]).
    pub fn with_workgroup(
        ctx: &GpuContext,
        grid: FrameGrid,
        slice: &wgpu::Buffer,
        workgroup: FftWorkgroup,
    ) -> Result<Self, GpuError> {
        let (mu, mv) = (grid.mu, grid.mv);
        let ku = mu / 2 + 1;
        let fft_v = GpuFft::build(ctx, mv, true, true, false, workgroup)?;
        let fft_u = GpuFft::build(ctx, mu, true, false, true, workgroup)?;
        let real_bytes = (mu * mv * 4) as u64;
        let scratch_bytes = fft_v.scratch_bytes(ku, false).max(fft_u.scratch_bytes(mv, true));
        let limits = ctx.limits();
        for (what, bytes) in [
            (format!("the {mu}x{mv} real image grid"), real_bytes),
            (format!("the FFT scratch of the {mu}x{mv} grid"), scratch_bytes),
        ] {
            if bytes > max_binding(&limits) {
                return Err(GpuError::ExceedsLimit {
                    what,
                    need: bytes,
                    limit_name: "max_storage_buffer_binding_size",
                    limit: max_binding(&limits),
                });
            }
        }
        let (real, scratch) = ctx.scoped("creating the real image grid", || {
            let real = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr frame real grid"),
                size: real_bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let scratch = (scratch_bytes > 0).then(|| {
                ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("fvr frame fft scratch"),
                    size: scratch_bytes,
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: false,
                })
            });
            (real, scratch)
        })?;
        let bind_v = fft_v.bind_with_scratch(
            ctx,
            "fvr frame fft v",
            Lines {
                batch: ku,
                batch_stride: mv,
                elem_stride: 1,
            },
            slice,
            None,
            scratch.as_ref(),
        )?;
        let bind_u = fft_u.bind_with_scratch(
            ctx,
            "fvr frame fft u",
            Lines {
                batch: mv,
                batch_stride: 1,
                elem_stride: mv,
            },
            slice,
            Some(&real),
            scratch.as_ref(),
        )?;
        Ok(Self {
            grid,
            fft_v,
            fft_u,
            bind_v,
            bind_u,
            real,
            _scratch: scratch,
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

    /// How the `v` (complex) and `u` (complex-to-real) transforms run.
    pub fn describe(&self) -> String {
        format!(
            "v: {} {}, u: {} {}",
            self.grid.mv,
            self.fft_v.describe(),
            self.grid.mu,
            self.fft_u.describe_c2r()
        )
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

    /// Both transforms' workgroups.
    pub fn workgroup(&self) -> FftWorkgroup {
        self.fft_v.workgroup()
    }

    /// Takes `grid`'s image geometry; its FFT sizes must be this one's.
    ///
    /// # Panics
    /// When `grid.mu` or `grid.mv` differ (the passes are built for them).
    pub(crate) fn set_grid(&mut self, grid: FrameGrid) {
        assert_eq!(
            (grid.mu, grid.mv),
            (self.grid.mu, self.grid.mv),
            "the FFT passes are built for one grid size"
        );
        self.grid = grid;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_have_few_stages_and_fit() {
        assert_eq!(split(4096, 2048), Some((64, 64)));
        // 36 = 4 x 9 and 60 = 15 x 4 (four stages) rather than 45 x 48 (five).
        assert_eq!(split(2160, 2048), Some((36, 60)));
        assert_eq!(split(2250, 2048), Some((30, 75)));
        assert_eq!(split(6000, 2048), Some((75, 80)));
        assert_eq!(split(300, 256), Some((15, 20)));
        assert_eq!(split(3072, 1000), Some((48, 64)));
        assert_eq!(split(2 * 1024, 512), Some((32, 64)));
        assert_eq!(split(512, 256), Some((8, 64)));
        assert_eq!(split(5, 8), None);
        assert_eq!(split(1 << 20, 512), None);
    }

    #[test]
    fn stages_are_few_and_multiply_to_the_length() {
        // 1080 = 15 x 9 x 8, 2048 = 8 x 8 x 8 x 4, 16 = 4 x 4, 270 = 15 x 9 x 2.
        assert_eq!(stockham(1080), (15, 8, [0, 0, 1, 0, 0, 0, 0]));
        assert_eq!(stockham(2048), (8, 4, [0, 0, 0, 0, 2, 0, 0]));
        assert_eq!(stockham(16), (4, 4, [0; 7]));
        assert_eq!(stockham(270), (15, 2, [0, 0, 1, 0, 0, 0, 0]));
        assert_eq!(stockham(5), (5, 0, [0; 7]));
        assert_eq!(stockham(1), (1, 0, [0; 7]));
        for n in (1..5000).filter(|&n| is_5_smooth(n)) {
            let (first, last, counts) = stockham(n);
            let product = RADICES
                .iter()
                .zip(counts)
                .map(|(&r, c)| r.pow(c as u32))
                .product::<usize>();
            assert_eq!(first * last.max(1) * product, n, "n = {n}");
            // At most one 3 (else a 9), 2 or 15; at most two 4s.
            let all = radices(n);
            assert!(
                all[0] <= 1 && all[3] <= 1 && all[5] <= 2 && all[6] <= 1,
                "n = {n}: {all:?}"
            );
        }
    }

    #[test]
    fn groups_divide_and_fit() {
        assert_eq!(group(45, 48, 1024), 16);
        assert_eq!(group(48, 45, 1024), 15);
        assert_eq!(group(15, 20, 256), 10);
        assert_eq!(group(2048, 2048, 2048), 1);
        assert_eq!(group(7, 1, 4), 1);
    }

    #[test]
    fn grids_cover_the_count() {
        assert_eq!(grid(10, 65535), Some((10, 1)));
        assert_eq!(grid(65536, 65535), Some((65535, 2)));
        assert_eq!(grid(7, 3), Some((3, 3)));
        assert_eq!(grid(10, 3), None);
        assert_eq!(grid(0, 3), None);
    }

    #[test]
    fn fft_workgroups_parse_and_print() {
        for (text, threads, points) in [
            ("128/2048", 128, 2048),
            (" 64 / 1024 ", 64, 1024),
            ("1/1", 1, 1),
            ("1024/65536", 1024, 65536),
        ] {
            let w: FftWorkgroup = text.parse().unwrap_or_else(|e| panic!("{text:?}: {e}"));
            assert_eq!((w.threads, w.points), (threads, points), "{text:?}");
            assert_eq!(w.to_string().parse::<FftWorkgroup>(), Ok(w));
        }
        for bad in [
            "",
            "64",
            "64/",
            "/1024",
            "0/1024",
            "64/0",
            "-64/1024",
            "64/1024/2",
            "2048/1024",
            "64/70000",
            "64x1024",
            "6.4/1024",
        ] {
            let err = bad.parse::<FftWorkgroup>().expect_err(bad);
            assert!(err.contains("FFT workgroup"), "{bad:?}: {err}");
        }
        assert!(FftWorkgroup::SWEEP.contains(&FftWorkgroup::DEFAULT));
        assert_eq!(FftWorkgroup::default(), FftWorkgroup::DEFAULT);
    }

    /// WebGPU's default limits: 256 invocations, 16 KiB of workgroup memory
    /// (1024 points); the sweep's 2048-point settings need an adapter's 32 KiB.
    #[test]
    fn an_fft_workgroup_over_a_limit_names_it() {
        let limits = wgpu::Limits::default();
        assert!(FftWorkgroup::SWEEP
            .iter()
            .all(|w| w.check(&limits).is_ok() == (w.threads <= 256 && w.points <= 1024)));
        assert!(FftWorkgroup::DEFAULT.check(&limits).is_ok());
        assert_eq!(FftWorkgroup::default_for(&limits), FftWorkgroup::DEFAULT);
        let small = wgpu::Limits {
            max_compute_workgroup_storage_size: 4096,
            ..limits.clone()
        };
        let fitted = FftWorkgroup::default_for(&small);
        assert_eq!((fitted.threads, fitted.points), (64, 256));
        assert!(fitted.check(&small).is_ok() && FftWorkgroup::DEFAULT.check(&small).is_err());
        let err = FftWorkgroup {
            threads: 512,
            points: 1024,
        }
        .check(&limits)
        .expect_err("512 invocations");
        assert!(
            err.to_string().contains("max_compute_invocations_per_workgroup"),
            "{err}"
        );
        let err = FftWorkgroup {
            threads: 64,
            points: 2048,
        }
        .check(&limits)
        .expect_err("32 KiB");
        assert!(err.to_string().contains("max_compute_workgroup_storage_size"), "{err}");
        for zero in [
            FftWorkgroup {
                threads: 0,
                points: 1024,
            },
            FftWorkgroup { threads: 64, points: 0 },
        ] {
            let err = zero.check(&limits).expect_err("zero");
            assert!(err.to_string().contains("0 invocations or points"), "{err}");
        }
    }
}
