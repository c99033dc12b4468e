//! Section 7 of `fvr bench`: the GPU frame, against the CPU frame of the
//! same prepared spectrum.
//!
//! Each scene is prepared once (the spectrum on the CPU, as every front
//! end does), uploaded through [`fvr_gpu::Device::renderer`], and rendered
//! on the GPU and on the CPU from that one [`Prepared`]: the frame times
//! side by side, and how far apart the two images are (relative RMSE, and
//! the largest difference over the CPU image's peak). The GPU frame is the
//! library's `render_into`: slice, inverse FFT and finish on the GPU, then
//! the image read back to the host; the GPU's own pass times come from
//! timestamp queries where the adapter has them.
//!
//! Sizes follow the adapter: a software rasterizer (lavapipe) gets small
//! volumes, a hardware GPU 256^3 to 512^2 and 1024^2 and 512^3 to 1024^2.
//! A spectrum gets oversampling 2 where it fits half the memory the host
//! has available (the CPU frame needs it there too) and the GPU allocates
//! its textures and takes its upload, else 1.5 or 1.25; the scenes that
//! share a spectrum share its upload.

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use fvr_core::image::{relative_max_error, relative_rmse};
use fvr_core::kernel::KernelChoice;
use fvr_core::pipeline::{Fvr, Prepared};
use fvr_core::shading::{Scene, ShadingModel};
use fvr_core::{Image, ImageGeometry, View};
use fvr_gpu::{
    Backend, Device, FftWorkgroup, FilterPrecision, FrameWorkgroups, SliceWorkgroup, SpectrumFormat, OVERSAMPLINGS,
};
use serde_json::{json, Value};

use super::{bench_view, blobs, fixed, ms};
use crate::common::{half_available_memory, median, prepare_progress, progress_bar};
use crate::{Context as _, Error, Log, Result};

/// The relative RMSE within which the GPU frame must equal the CPU frame
/// with f32 textures (the fvr-gpu tests' bound: both run the f32 kernels,
/// the FFTs differ in rounding only).
pub(super) const GPU_CPU_BOUND: f64 = 1e-5;

/// The bound of a row with `textures`; `half` is the f16 textures' on this
/// adapter ([`FilterPrecision::packed_half_bounds`], the fvr-gpu tests'
/// bound: f16 rounding, 2^-11 of each value, plus what the filter's
/// measured weight error adds, about 2e-3 for the 8-bit weights of many
/// GPUs).
fn bound(textures: SpectrumFormat, half: f64) -> f64 {
    match textures {
        SpectrumFormat::Complex32 => GPU_CPU_BOUND,
        SpectrumFormat::PackedHalf => half,
    }
}

/// One scene of the section.
#[derive(Debug, Clone, Copy)]
struct GpuScene {
    name: &'static str,
    model: ShadingModel,
    depth_cue: f64,
    kernel: KernelChoice,
    textures: SpectrumFormat,
}

/// The scenes: unshaded (trilinear and es4), SH order 2 with and without
/// the depth cue, and the f16 path (trilinear through the hardware filter,
/// unshaded and SH order 2). Consecutive scenes of one model, kernel and
/// texture format share one spectrum and its upload (prepared with the
/// cued scene's error budget).
const SCENES: [GpuScene; 6] = [
    GpuScene {
        name: "unshaded, trilinear",
        model: ShadingModel::None,
        depth_cue: 0.0,
        kernel: KernelChoice::Trilinear,
        textures: SpectrumFormat::Complex32,
    },
    GpuScene {
        name: "unshaded, es4",
        model: ShadingModel::None,
        depth_cue: 0.0,
        kernel: KernelChoice::ExpSemicircle(4),
        textures: SpectrumFormat::Complex32,
    },
    GpuScene {
        name: "SH order 2, es4",
        model: ShadingModel::Sh { order: 2 },
        depth_cue: 0.0,
        kernel: KernelChoice::ExpSemicircle(4),
        textures: SpectrumFormat::Complex32,
    },
    GpuScene {
        name: "SH order 2, es4, depth cue 0.25",
        model: ShadingModel::Sh { order: 2 },
        depth_cue: 0.25,
        kernel: KernelChoice::ExpSemicircle(4),
        textures: SpectrumFormat::Complex32,
    },
    GpuScene {
        name: "unshaded, trilinear, f16 textures",
        model: ShadingModel::None,
        depth_cue: 0.0,
        kernel: KernelChoice::Trilinear,
        textures: SpectrumFormat::PackedHalf,
    },
    GpuScene {
        name: "SH order 2, trilinear, f16 textures",
        model: ShadingModel::Sh { order: 2 },
        depth_cue: 0.0,
        kernel: KernelChoice::Trilinear,
        textures: SpectrumFormat::PackedHalf,
    },
];

/// The scene whose frames compare the workgroup settings (the slice
/// pass's shapes, [`SliceWorkgroup::SWEEP`], and the inverse FFT's,
/// [`FftWorkgroup::SWEEP`]): the most work per bin (seven terms, the depth
/// cue's derivative taps).
const SWEEP_SCENE: &str = "SH order 2, es4, depth cue 0.25";

/// The bound on how far a setting's frame may be from the default's
/// (largest difference over the peak): the same arithmetic per bin and per
/// butterfly, in another order (see `SliceWorkgroup`, `FftWorkgroup`).
const SHAPE_BOUND: f64 = 1e-6;

/// The workgroup settings' frames of one volume and image size.
struct WorkgroupSweep {
    n: usize,
    image: usize,
    settings: Vec<(FrameWorkgroups, std::result::Result<SettingMeasured, String>)>,
}

struct SettingMeasured {
    /// Median slice and inverse FFT pass times from timestamps.
    passes: Option<[Duration; 2]>,
    /// Median wall time of the library's frame.
    frame: Duration,
    /// Largest difference from the default setting's frame over its peak
    /// (`None` for the default itself, or when it has no frame).
    apart: Option<f64>,
}

/// The settings a sweep runs: the default first (the others' frames are
/// compared with its), then each other slice shape with the default FFT,
/// then each other FFT setting with the default slice shape.
fn sweep_settings() -> Vec<FrameWorkgroups> {
    let d = FrameWorkgroups::DEFAULT;
    std::iter::once(d)
        .chain(
            SliceWorkgroup::SWEEP
                .into_iter()
                .filter(|&s| s != d.slice)
                .map(|slice| FrameWorkgroups { slice, ..d }),
        )
        .chain(
            FftWorkgroup::SWEEP
                .into_iter()
                .filter(|&f| f != d.fft)
                .map(|fft| FrameWorkgroups { fft, ..d }),
        )
        .collect()
}

/// The section's sizes and frame counts for an adapter.
struct GpuSizes {
    /// (volume side, image side) pairs.
    cases: Vec<(usize, usize)>,
    gpu_frames: usize,
    cpu_frames: usize,
}

impl GpuSizes {
    fn new(quick: bool, software: bool) -> Self {
        let cases = match (software, quick) {
            (true, true) => vec![(32, 64)],
            (true, false) => vec![(64, 128), (128, 256)],
            (false, true) => vec![(256, 512)],
            (false, false) => vec![(256, 512), (256, 1024), (512, 1024)],
        };
        Self {
            cases,
            gpu_frames: if software { 5 } else { 50 },
            cpu_frames: 3,
        }
    }
}

/// One measured scene.
pub(super) struct GpuRow {
    n: usize,
    image: usize,
    scene: &'static str,
    /// What was measured, or why not.
    outcome: std::result::Result<Measured, String>,
}

struct Measured {
    /// The kernel as planned (with its parameters), and as chosen.
    kernel: String,
    choice: KernelChoice,
    sigma: f64,
    terms: usize,
    spectrum_bytes: u64,
    preprocess: Duration,
    /// Spectrum upload and the GPU passes' set-up.
    upload: Duration,
    /// Median wall time of the library's GPU frame (read back included).
    gpu_wall: Duration,
    /// Median GPU pass times (slice, inverse FFT, finish) from timestamps.
    passes: Option<[Duration; 3]>,
    /// Median CPU frame of the same prepared spectrum.
    cpu: Duration,
    rel_rmse: f64,
    max_over_peak: f64,
    /// The bound on `rel_rmse` for the row's texture format.
    bound: f64,
}

/// The section: the adapter, or why there is none, and the rows.
pub(super) struct GpuSection {
    adapter: std::result::Result<(String, bool), String>,
    /// The limits that bound the spectrum and the passes, and timestamps.
    limits: Value,
    rows: Vec<GpuRow>,
    sweeps: Vec<WorkgroupSweep>,
    gpu_frames: usize,
    cpu_frames: usize,
    /// The f16 rows' bound on this adapter.
    half_bound: f64,
    /// The trilinear filter's measured weight precision (fractional bits).
    filter_bits: Option<f64>,
}

/// The scene of a row: the default view's light and the defaults' ambient
/// and diffuse weights (not the volume's own diffuse weight), as the
/// criterion bench.
fn scene(model: ShadingModel, depth_cue: f64) -> Scene {
    Scene {
        model,
        ambient: fvr_core::defaults::AMBIENT,
        diffuse: fvr_core::defaults::DIFFUSE,
        smoothing: 1.0,
        lights: vec![fvr_core::defaults::light(&bench_view())],
        environment: None,
        depth_cue,
        noise_floor: 0.0,
    }
}

/// Measures the section on the adapter `Device::open(Backend::Gpu)` finds,
/// writing each row to `log` as it is done (a long run on a lent machine
/// keeps what it measured).
pub(super) fn gpu_section(quick: bool, log: &mut dyn Log) -> Result<GpuSection> {
    let device = match Device::open(Backend::Gpu) {
        Ok(d) => d,
        Err(e) => {
            return Ok(GpuSection {
                adapter: Err(e.to_string()),
                limits: Value::Null,
                rows: Vec::new(),
                sweeps: Vec::new(),
                gpu_frames: 0,
                cpu_frames: 0,
                half_bound: fvr_gpu::filter::HALF_RMSE,
                filter_bits: None,
            });
        }
    };
    let ctx = device
        .gpu()
        .ok_or_else(|| Error::Invalid("the GPU device has no adapter".into()))?
        .clone();
    let software = ctx.is_software();
    let sizes = GpuSizes::new(quick, software);
    // The f16 rows' bound follows the filter's weight precision.
    let (half_bound, filter_bits, filter_note) = match FilterPrecision::measure(&ctx) {
        Ok(p) => {
            let b = p.packed_half_bounds().0;
            (
                b,
                Some(p.fractional_bits()),
                format!(
                    "Trilinear filter weights: about {:.1} fractional bits (largest error {:.1e} texel), so the \
                     f16 rows' bound is {b:.1e}.",
                    p.fractional_bits(),
                    p.worst_axis()
                ),
            )
        }
        Err(e) => {
            let b = fvr_gpu::filter::HALF_RMSE;
            (
                b,
                None,
                format!("The filter probe failed ({e}): the f16 rows' bound is f16 rounding's, {b:.0e}."),
            )
        }
    };
    let l = ctx.limits();
    let limits = json!({
        "max_texture_dimension_3d": l.max_texture_dimension_3d,
        "max_buffer_size": l.max_buffer_size,
        "max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
        "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
        "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
        "timestamp_queries": ctx.has_timestamps(),
    });
    log.line(&format!(
        "## 7. The GPU frame\n\nAdapter: {}{}. Limits: 3D textures up to {} texels a side, buffers up to {:.1} GiB, \
         storage bindings up to {:.1} GiB, {} KiB of workgroup memory, {} invocations a workgroup; timestamp \
         queries: {}. {filter_note}\n\n{}",
        ctx.describe(),
        if software {
            " (a software rasterizer on the CPU's cores: the figures show the passes work, not a GPU's speed)"
        } else {
            ""
        },
        l.max_texture_dimension_3d,
        l.max_buffer_size as f64 / f64::from(1u32 << 30),
        l.max_storage_buffer_binding_size as f64 / f64::from(1u32 << 30),
        l.max_compute_workgroup_storage_size / 1024,
        l.max_compute_invocations_per_workgroup,
        if ctx.has_timestamps() { "yes" } else { "no" },
        header(sizes.gpu_frames, sizes.cpu_frames, half_bound)
    ));
    // The spectrum's budget: the CPU frame needs it on the host too.
    let budget = half_available_memory();
    let view = bench_view();
    let mut rows = Vec::new();
    let mut sweeps = Vec::new();
    for &(n, m) in &sizes.cases {
        let (_, volume) = blobs(n);
        let geom = ImageGeometry::covering(m, m, volume.bounding_radius()).context("the GPU section's geometry")?;
        // Consecutive scenes of one model, kernel and texture format share
        // one spectrum and its upload.
        let mut k = 0;
        while k < SCENES.len() {
            let group: Vec<GpuScene> = SCENES[k..]
                .iter()
                .take_while(|s| {
                    s.model == SCENES[k].model && s.kernel == SCENES[k].kernel && s.textures == SCENES[k].textures
                })
                .copied()
                .collect();
            k += group.len();
            let cue = group.iter().fold(0.0f64, |c, s| c.max(s.depth_cue));
            let bar = progress_bar(&format!("GPU {n}^3 -> {m}^2, {}", group[0].name));
            let mut on_gpu = prepare(&volume, &device, geom, group[0], cue, budget, &bar);
            bar.finish_and_clear();
            for s in &group {
                let outcome = match &mut on_gpu {
                    Ok(g) => measure(g, geom, &view, *s, &sizes, half_bound),
                    Err(e) => Err(e.clone()),
                };
                let row = GpuRow {
                    n,
                    image: m,
                    scene: s.name,
                    outcome,
                };
                let measured = row.outcome.is_ok();
                log.line(&row_markdown(&row));
                rows.push(row);
                if let (true, true, Ok(g)) = (s.name == SWEEP_SCENE, measured, &mut on_gpu) {
                    let bar = progress_bar(&format!("GPU {n}^3 -> {m}^2, workgroup settings"));
                    let settings = sweep(g, &view, &sizes, &bar);
                    bar.finish_and_clear();
                    sweeps.push(WorkgroupSweep { n, image: m, settings });
                }
            }
        }
    }
    log.line("");
    if !sweeps.is_empty() {
        log.line(&sweeps_markdown(&sweeps, sizes.gpu_frames));
    }
    Ok(GpuSection {
        adapter: Ok((ctx.describe(), software)),
        limits,
        rows,
        sweeps,
        gpu_frames: sizes.gpu_frames,
        cpu_frames: sizes.cpu_frames,
        half_bound,
        filter_bits,
    })
}

/// A prepared spectrum and its GPU renderer (the spectrum uploaded once
/// for the scenes that share it).
struct OnGpu {
    prepared: Prepared,
    gpu: fvr_gpu::Renderer,
    preprocess: Duration,
    upload: Duration,
}

/// The spectrum of `s` (prepared with depth cue `cue`) at the largest
/// oversampling in [`OVERSAMPLINGS`] that fits `budget` bytes and the GPU: the
/// planner's memory budget, then the texture size and the textures'
/// allocation (`Device::fit`: a device can refuse one texture over its
/// `maxMemoryAllocationSize`, or run out of memory), then the upload
/// itself; why not, in words.
fn prepare(
    volume: &fvr_core::Volume,
    device: &Device,
    geom: ImageGeometry,
    s: GpuScene,
    cue: f64,
    budget: u64,
    bar: &indicatif::ProgressBar,
) -> std::result::Result<OnGpu, String> {
    let device = device.clone().textures(s.textures);
    let mut why = Vec::new();
    for sigma in OVERSAMPLINGS {
        let fvr = fixed(Fvr::new(volume).scene(scene(s.model, cue)), s.kernel, sigma).memory_limit(budget);
        // `fit` refuses (this device is `gpu`) a plan whose textures do not
        // fit or allocate, and the planner one over the memory budget.
        let fitted = match device.clone().fit(fvr) {
            Ok(f) => f,
            Err(e) => {
                why.push(format!("sigma {sigma}: {e}"));
                continue;
            }
        };
        let t = Instant::now();
        let prepared = fitted.prepare(prepare_progress(bar)).map_err(|e| e.to_string())?;
        let preprocess = t.elapsed();
        bar.set_message("upload");
        let t = Instant::now();
        match device.renderer(&prepared, geom) {
            Ok(gpu) => {
                return Ok(OnGpu {
                    prepared,
                    gpu,
                    preprocess,
                    upload: t.elapsed(),
                })
            }
            Err(e) => why.push(format!("sigma {sigma}: {e}")),
        }
    }
    Err(why.join("; "))
}

/// The medians of `frames` GPU frames of `view` into `image`, after one
/// warm-up: the wall time and, where the device has timestamp queries, the
/// passes (slice, inverse FFT, finish).
fn time_gpu_frames(
    gpu: &mut fvr_gpu::Renderer,
    view: &View,
    image: &mut Image,
    frames: usize,
) -> std::result::Result<(Duration, Option<[Duration; 3]>), String> {
    gpu.render_into(view, image).map_err(|e| e.to_string())?;
    let mut walls = Vec::with_capacity(frames);
    let mut passes = Vec::with_capacity(frames);
    for _ in 0..frames {
        let t = Instant::now();
        let f = gpu.render_into(view, image).map_err(|e| e.to_string())?;
        walls.push(t.elapsed());
        passes.push([f.slice, f.inverse_fft, f.finish]);
    }
    let timestamps = gpu.gpu().is_some_and(|(_, r)| r.has_timings());
    let pass = |i: usize| median(&passes.iter().map(|p| p[i]).collect::<Vec<_>>());
    Ok((median(&walls), timestamps.then(|| [pass(0), pass(1), pass(2)])))
}

/// The GPU and CPU frames of scene `s` from the spectrum `g`.
fn measure(
    g: &mut OnGpu,
    geom: ImageGeometry,
    view: &View,
    s: GpuScene,
    sizes: &GpuSizes,
    half_bound: f64,
) -> std::result::Result<Measured, String> {
    let shaded = scene(s.model, s.depth_cue);
    let gpu = &mut g.gpu;
    gpu.set_scene(shaded.clone()).map_err(|e| e.to_string())?;
    let mut gpu_image = gpu.new_image();
    let (gpu_wall, passes) = time_gpu_frames(gpu, view, &mut gpu_image, sizes.gpu_frames)?;
    let prepared = &g.prepared;
    let mut cpu = prepared.renderer(geom).map_err(|e| e.to_string())?;
    cpu.set_scene(shaded).map_err(|e| e.to_string())?;
    let mut cpu_image = cpu.new_image();
    cpu.render_into(view, &mut cpu_image).map_err(|e| e.to_string())?;
    let mut cpu_times = Vec::with_capacity(sizes.cpu_frames);
    for _ in 0..sizes.cpu_frames {
        let t = Instant::now();
        cpu.render_into(view, &mut cpu_image).map_err(|e| e.to_string())?;
        cpu_times.push(t.elapsed());
    }
    let (rel_rmse, max_over_peak) = differences(&gpu_image, &cpu_image);
    let plan = prepared.plan();
    Ok(Measured {
        kernel: plan.kernel.describe(),
        choice: s.kernel,
        sigma: plan.sigma,
        terms: prepared.terms().terms().len(),
        spectrum_bytes: prepared.spectrum().bytes(),
        preprocess: g.preprocess,
        upload: g.upload,
        gpu_wall,
        passes,
        cpu: median(&cpu_times),
        rel_rmse,
        max_over_peak,
        bound: bound(s.textures, half_bound),
    })
}

/// The frames of `g`'s scene (`measure` just set it) under each of
/// [`sweep_settings`], then the renderer's settings as before. A setting
/// over the device's limits is a row that says so.
fn sweep(
    g: &mut OnGpu,
    view: &View,
    sizes: &GpuSizes,
    bar: &indicatif::ProgressBar,
) -> Vec<(FrameWorkgroups, std::result::Result<SettingMeasured, String>)> {
    let gpu = &mut g.gpu;
    let before = gpu.workgroups().unwrap_or_default();
    let mut image = gpu.new_image();
    let mut reference: Option<Image> = None;
    let settings = sweep_settings();
    bar.set_length(settings.len() as u64);
    let mut out = Vec::with_capacity(settings.len());
    for setting in settings {
        bar.set_message(format!("slice {}, FFT {}", setting.slice, setting.fft));
        let mut run = || -> std::result::Result<SettingMeasured, String> {
            gpu.set_workgroups(setting).map_err(|e| e.to_string())?;
            let (frame, passes) = time_gpu_frames(gpu, view, &mut image, sizes.gpu_frames)?;
            Ok(SettingMeasured {
                passes: passes.map(|p| [p[0], p[1]]),
                frame,
                apart: reference.as_ref().map(|r| relative_max_error(image.data(), r.data())),
            })
        };
        let outcome = run();
        if reference.is_none() && setting == FrameWorkgroups::DEFAULT && outcome.is_ok() {
            reference = Some(image.clone());
        }
        out.push((setting, outcome));
        bar.inc(1);
    }
    if let Err(e) = gpu.set_workgroups(before) {
        out.push((before, Err(format!("restoring the renderer's workgroups: {e}"))));
    }
    out
}

/// Which pass a setting varies from the default: 0 the slice, 1 the FFT
/// (the default itself: the slice).
fn varied(setting: &FrameWorkgroups) -> usize {
    usize::from(setting.fft != FrameWorkgroups::DEFAULT.fft)
}

fn sweeps_markdown(sweeps: &[WorkgroupSweep], frames: usize) -> String {
    let d = FrameWorkgroups::DEFAULT;
    let mut s = format!(
        "Workgroup settings, {SWEEP_SCENE}, the spectrum of the row above: the slice pass's shape (`{}=LxK`, \
         invocations along the slice's l and k) and the inverse FFT's (`{}=THREADS/POINTS`, invocations and \
         points per workgroup), one varied at a time from the default (slice {}, FFT {}). The slice and FFT \
         passes (timestamps) and the frame, median of {frames}; `pass / default's`: the varied pass (the frame \
         without timestamps) over the default's; `vs default`: the frame's largest difference from the \
         default's over its peak (bound {SHAPE_BOUND:.0e}).\n\n\
         | volume -> image | slice workgroup | FFT workgroup | slice pass | FFT pass | GPU frame | pass / default's | vs default |\n\
         |---|---|---|---|---|---|---|---|",
        fvr_gpu::SLICE_WORKGROUP_ENV,
        fvr_gpu::FFT_WORKGROUP_ENV,
        d.slice,
        d.fft,
    );
    // The varied pass's time, or the frame's.
    let timed = |m: &SettingMeasured, pass: usize| m.passes.map_or(m.frame, |p| p[pass]);
    for sw in sweeps {
        let default = sw.settings.iter().find_map(|(setting, m)| match m {
            Ok(m) if *setting == d => Some(m),
            _ => None,
        });
        for (setting, m) in &sw.settings {
            let _ = write!(
                s,
                "\n| {}^3 -> {}^2 | {} | {} | ",
                sw.n, sw.image, setting.slice, setting.fft
            );
            match m {
                Ok(m) => {
                    let pass = varied(setting);
                    let _ = write!(
                        s,
                        "{} | {} | {:.3} ms | {} | {} |",
                        m.passes.map_or("-".into(), |p| format!("{:.3} ms", ms(p[0]))),
                        m.passes.map_or("-".into(), |p| format!("{:.3} ms", ms(p[1]))),
                        ms(m.frame),
                        default.map_or("-".into(), |dm| format!(
                            "{:.2}",
                            timed(m, pass).as_secs_f64() / timed(dm, pass).as_secs_f64().max(1e-12)
                        )),
                        match m.apart {
                            None if *setting == d => "the reference".to_string(),
                            None => "- (no default frame)".to_string(),
                            Some(a) if a <= SHAPE_BOUND => format!("{a:.1e}"),
                            Some(a) => format!("{a:.1e} **over the bound**"),
                        },
                    );
                }
                Err(why) => {
                    let _ = write!(s, "not measured: {} |||||", why.replace('|', "/"));
                }
            }
        }
    }
    s.push('\n');
    s
}

/// The relative RMSE of `gpu` against `cpu` and their largest difference
/// over `cpu`'s peak.
fn differences(gpu: &Image, cpu: &Image) -> (f64, f64) {
    (
        relative_rmse(gpu.data(), cpu.data()),
        relative_max_error(gpu.data(), cpu.data()),
    )
}

fn header(gpu_frames: usize, cpu_frames: usize, half_bound: f64) -> String {
    format!(
        "Blobs phantom, the default view, one spectrum per scene rendered on both. GPU frame: the library's frame \
         (slice, inverse FFT, finish, read back), median of {gpu_frames} after a warm-up; GPU passes: slice + \
         inverse FFT + finish from timestamp queries; upload, set-up: the spectrum's upload and the passes' \
         pipelines; CPU: the same spectrum on every core, median of {cpu_frames}. \
         GPU = CPU: relative RMSE at most {GPU_CPU_BOUND:.0e} (f32 textures) or {half_bound:.1e} (f16 textures: \
         f16 rounding and the filter's weights).\n\n\
         | volume -> image | scene | kernel | terms | spectrum | prepare | upload, set-up | GPU frame | GPU passes | CPU frame | CPU / GPU | relative RMSE | max / peak | GPU = CPU |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
}

fn row_markdown(r: &GpuRow) -> String {
    let mut s = String::new();
    match &r.outcome {
        Ok(m) => {
            let _ = write!(
                s,
                "| {}^3 -> {}^2 | {} | {}, sigma {} | {} | {:.2} GiB | {:.2} s | {:.2} s | {:.3} ms | {} | {:.1} ms | {:.1}x | {:.1e} | {:.1e} | {} |",
                r.n,
                r.image,
                r.scene,
                m.choice,
                m.sigma,
                m.terms,
                m.spectrum_bytes as f64 / f64::from(1u32 << 30),
                m.preprocess.as_secs_f64(),
                m.upload.as_secs_f64(),
                ms(m.gpu_wall),
                m.passes.map_or("-".into(), |p| format!(
                    "{:.3} ms ({:.3} + {:.3} + {:.3})",
                    ms(p[0] + p[1] + p[2]),
                    ms(p[0]),
                    ms(p[1]),
                    ms(p[2])
                )),
                ms(m.cpu),
                m.cpu.as_secs_f64() / m.gpu_wall.as_secs_f64().max(1e-12),
                m.rel_rmse,
                m.max_over_peak,
                if m.rel_rmse <= m.bound {
                    "yes".to_string()
                } else {
                    format!("**no** (bound {:.0e})", m.bound)
                },
            );
        }
        Err(why) => {
            let _ = write!(
                s,
                // Three cells, then the table's eleven others empty.
                "| {}^3 -> {}^2 | {} | not measured: {} ||||||||||||",
                r.n,
                r.image,
                r.scene,
                why.replace('|', "/")
            );
        }
    }
    s
}

impl GpuSection {
    /// The section in words when there is no adapter (the rows were logged
    /// as they were measured).
    pub(super) fn skipped(&self) -> Option<String> {
        self.adapter
            .as_ref()
            .err()
            .map(|why| format!("## 7. The GPU frame\n\nNot measured: no GPU adapter ({why}).\n"))
    }

    /// Every figure, with units.
    pub(super) fn json(&self) -> Value {
        let rows: Vec<Value> = self
            .rows
            .iter()
            .map(|r| {
                let mut v = json!({
                    "volume": [r.n, r.n, r.n], "image": [r.image, r.image], "scene": r.scene,
                });
                match &r.outcome {
                    Ok(m) => {
                        let extra = json!({
                            "kernel": m.kernel, "sigma": m.sigma, "term_volumes": m.terms,
                            "spectrum_bytes": m.spectrum_bytes, "preprocess_s": m.preprocess.as_secs_f64(),
                            "upload_s": m.upload.as_secs_f64(), "gpu_frame_ms": ms(m.gpu_wall),
                            "gpu_passes_ms": m.passes.map(|p| json!({
                                "slice": ms(p[0]), "inverse_fft": ms(p[1]), "finish": ms(p[2]),
                                "total": ms(p[0] + p[1] + p[2]),
                            })),
                            "cpu_frame_ms": ms(m.cpu),
                            "cpu_over_gpu": m.cpu.as_secs_f64() / m.gpu_wall.as_secs_f64().max(1e-12),
                            "relative_rmse_gpu_vs_cpu": m.rel_rmse, "max_difference_over_peak": m.max_over_peak,
                            "bound_relative_rmse": m.bound, "gpu_equals_cpu": m.rel_rmse <= m.bound,
                        });
                        if let (Value::Object(a), Value::Object(b)) = (&mut v, extra) {
                            a.extend(b);
                        }
                    }
                    Err(why) => v["not_measured"] = json!(why),
                }
                v
            })
            .collect();
        let pair = |w: FrameWorkgroups| json!({"slice": [w.slice.l, w.slice.k], "fft": [w.fft.threads, w.fft.points]});
        let sweeps: Vec<Value> = self
            .sweeps
            .iter()
            .map(|sw| {
                let settings: Vec<Value> = sw
                    .settings
                    .iter()
                    .map(|(setting, m)| {
                        let mut v = pair(*setting);
                        match m {
                            Ok(m) => {
                                v["slice_ms"] = json!(m.passes.map(|p| ms(p[0])));
                                v["fft_ms"] = json!(m.passes.map(|p| ms(p[1])));
                                v["gpu_frame_ms"] = json!(ms(m.frame));
                                v["max_difference_from_default_over_peak"] = json!(m.apart);
                                v["equals_default"] = json!(m.apart.map(|a| a <= SHAPE_BOUND));
                            }
                            Err(why) => v["not_measured"] = json!(why),
                        }
                        v
                    })
                    .collect();
                json!({
                    "volume": [sw.n, sw.n, sw.n], "image": [sw.image, sw.image], "scene": SWEEP_SCENE,
                    "default": pair(FrameWorkgroups::DEFAULT),
                    "bound_max_difference_over_peak": SHAPE_BOUND, "settings": settings,
                })
            })
            .collect();
        match &self.adapter {
            Ok((name, software)) => json!({
                "adapter": name, "software": software, "limits": self.limits,
                "workgroups": sweeps,
                "bound_relative_rmse": GPU_CPU_BOUND, "bound_relative_rmse_f16": self.half_bound,
                "filter_fractional_bits": self.filter_bits,
                "gpu_frames": self.gpu_frames, "cpu_frames": self.cpu_frames, "rows": rows,
            }),
            Err(why) => json!({"adapter": null, "not_measured": why, "rows": rows}),
        }
    }
}
