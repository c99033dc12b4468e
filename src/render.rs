//! `fvr render`: load, prepare (through the library's [`Fvr`] entry point),
//! render on the chosen backend, save, and report.

use std::borrow::Cow;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use fvr_core::gradient::smoothed_gradient;
use fvr_core::io::{save_image, save_stack, BitDepth, ImageFormat, SaveOptions, SavedImage};
use fvr_core::kernel::Kernel;
use fvr_core::pipeline::{BatchLighting, CacheOutcome, Fvr, PrepareReport, Prepared};
use fvr_core::plan::RenderPlan;
use fvr_core::raycast::{RayCaster, RaycastError};
use fvr_core::renderer::{FrameGrid, FrameTimings};
use fvr_core::shading::{AutoDiffuse, AutoNoiseFloor, TermSet};
use fvr_core::tonemap::Colormap;
use fvr_core::{DVec3, Image, Volume};
use fvr_gpu::{Backend, Device, GpuError, SpectrumFormat};
use rayon::prelude::*;

use fvr::common::{median, mib, ms, prepare_progress, progress_bar, set_fraction};
use fvr::source::fmt_spacing;

use crate::args::{Band, GpuTextures, Method, RenderArgs};
use crate::console::{note, say};
use crate::setup::{LightSource, Setup};
use crate::views::BatchOut;
use fvr::report::FrameWork;

/// What a frame loop produced.
struct Rendered {
    image: Image,
    /// Per-method stages before the first frame (shading terms, preprocess, setup, ...).
    prep: Vec<(&'static str, Duration)>,
    /// One entry per frame: its stages (the ray caster's frame is one stage).
    frames: Vec<FrameTimings>,
    /// The FVR frame grid.
    grid: Option<FrameGrid>,
    /// Where the frames ran: the CPU or the GPU adapter, in words.
    backend: String,
    /// GPU frames: each frame's wall time from submission to completion
    /// (`frames` then holds the GPU's own per-pass times, when it has timestamps).
    gpu_wall: Option<GpuWall>,
    /// What the spectral cache did.
    cache: CacheOutcome,
    /// Writing the spectrum to the cache.
    cache_write: Duration,
    /// kd, when `auto` computed it.
    diffuse: Option<AutoDiffuse>,
    /// The gradient noise floor, when `auto` measured it.
    noise_floor: Option<AutoNoiseFloor>,
    /// The term volumes the frames sliced (FVR only: a measured noise
    /// floor may add three to those planned from the header).
    terms: Option<TermSet>,
    /// The prepared FVR scene while its cache entry is written in the
    /// background (the frames and the image do not wait for it).
    prepared: Option<Prepared>,
}

/// The wall times of GPU frames and whether `Rendered::frames` are timestamps.
struct GpuWall {
    frames: Vec<Duration>,
    timestamps: bool,
}

/// Stage name of building the term volumes (FVR) or the emission volume (ray caster).
const SHADING_STAGE: &str = "shading terms";

/// Stage name of reading the spectrum from the cache (instead of the two above).
const CACHE_STAGE: &str = "spectral cache read";

pub fn run(args: &RenderArgs) -> Result<()> {
    if let Some(path) = &args.views {
        return run_batch(args, path);
    }
    let t_start = Instant::now();
    // Everything that can be checked without loading is checked first.
    let format = ImageFormat::from_path(&args.out).ok_or_else(|| {
        anyhow!(
            "--out {}: unknown image format: the file name must end in .png, .exr or .npy",
            args.out.display()
        )
    })?;
    check_output_dir(&args.out)?;
    let png_only = args.window.is_some()
        || args.bit_depth != BitDepth::Eight
        || args.gamma != 1.0
        || args.colormap != Colormap::Grey;
    if png_only && format != ImageFormat::Png {
        note("--window, --bit-depth, --gamma and --colormap apply to PNG output only; the values are written exactly");
    }
    let setup = Setup::resolve(&args.setup)?;

    let mut stages: Vec<(&'static str, Duration)> = Vec::new();
    let plan_args = &args.setup.plan;
    let mut cache = None;
    let plan = match args.method {
        Method::Fvr => {
            if args.step != 0.5 || args.interp != Default::default() {
                note("--step and --interp apply to --method raycast only");
            }
            let t = Instant::now();
            // Probing the GPU (a Vulkan instance, its adapters) takes a
            // fifth of a second even where it finds none: it runs beside
            // the plan and the load, and is waited for before preparing.
            let backend = args.backend;
            let probe = std::thread::Builder::new()
                .name("fvr gpu probe".into())
                .spawn(move || Device::open(backend))
                .context("cannot start a thread to probe the GPU")?;
            cache = crate::cache::resolve(plan_args)?;
            let plan = setup.plan(plan_args)?;
            check_device_flags(&plan, args)?;
            // `--backend gpu` without a usable GPU fails before the load.
            let probe = if backend == Backend::Gpu {
                Probe::Done(join_probe(probe)?)
            } else {
                Probe::Running(probe)
            };
            stages.push(("plan", t.elapsed()));
            Some((plan, probe))
        }
        Method::Raycast => {
            if plan_args.kernel.is_some()
                || plan_args.oversampling.is_some()
                || plan_args.tolerance.is_some()
                || plan_args.precision.is_some()
                || plan_args.memory.is_some()
                || plan_args.band != Band::Auto
                || plan_args.cache.is_some()
            {
                note(
                    "--kernel, --oversampling, --tolerance, --precision, --memory, --band and --cache apply to \
                     --method fvr only",
                );
            }
            if args.setup.scene.relightable {
                note("--relightable applies to --method fvr only: the ray caster shades every voxel directly");
            }
            None
        }
    };

    let t = Instant::now();
    let (volume, warnings) = setup.source.load()?;
    stages.insert(0, ("load", t.elapsed()));
    for w in &warnings {
        note(w);
    }

    let repeat = args.repeat as usize;
    let (plan, rendered) = match plan {
        Some((_, probe)) => {
            let device = match probe {
                Probe::Done(device) => device,
                Probe::Running(handle) => join_probe(handle)?,
            };
            let device = device.textures(texture_format(args));
            let (plan, rendered) = render_fvr(&volume, &setup, repeat, args, device, cache)?;
            (Some(plan), rendered)
        }
        None => {
            if args.backend != Backend::Auto {
                note("--backend applies to --method fvr only: the ray caster runs on the CPU");
            }
            (None, render_raycast(&volume, &setup, args, repeat)?)
        }
    };
    stages.extend(rendered.prep.iter().copied());

    let save_opts = SaveOptions {
        window: args.window,
        gamma: args.gamma,
        bit_depth: args.bit_depth,
        colormap: args.colormap,
        ..SaveOptions::default()
    };
    let t = Instant::now();
    let saved = save_image(&rendered.image, &args.out, &save_opts).context("cannot write --out")?;
    let t_save = t.elapsed();
    // The image is written: now wait for the cache entry the frames did not.
    let mut rendered = rendered;
    if let Some(mut prepared) = rendered.prepared.take() {
        let report = prepared.finish_cache();
        cache_notes(&report.cache);
        rendered.cache = report.cache.clone();
        rendered.cache_write = report.cache_write;
    }

    report(
        args,
        &setup,
        &volume,
        plan.as_ref(),
        &rendered,
        &stages,
        t_save,
        &saved,
        t_start.elapsed(),
    );
    Ok(())
}

/// `fvr render --views FILE`: the views of FILE rendered from one prepared
/// spectrum (on every core for the CPU, one after another on a GPU) into
/// one `(N, H, W)` stack or numbered PNGs.
fn run_batch(args: &RenderArgs, path: &Path) -> Result<()> {
    let t_start = Instant::now();
    // Everything that can be checked without loading is checked first.
    let out = BatchOut::parse(&args.out)?;
    check_output_dir(&out.path(0))?;
    if args.method != Method::Fvr {
        bail!("--views renders with --method fvr (the ray caster renders one view per run)");
    }
    if matches!(out, BatchOut::Stack(_))
        && (args.window.is_some()
            || args.bit_depth != BitDepth::Eight
            || args.gamma != 1.0
            || args.colormap != Colormap::Grey)
    {
        note("--window, --bit-depth, --gamma and --colormap apply to PNG output only; the values are written exactly");
    }
    let entries = crate::views::read(path)?;
    let views = crate::views::views(&entries, path, args.setup.view.up)?;
    let mut setup = Setup::resolve(&args.setup)?;
    // The default light follows each view, as in a single render of it.
    let lighting = if setup.lights == LightSource::Default {
        BatchLighting::FollowView
    } else {
        BatchLighting::Scene
    };
    if lighting == BatchLighting::FollowView && setup.scene.model.is_shaded() {
        let relightable = fvr::relightable_for_moving_lights(setup.scene.model, setup.relightable)
            .map_err(|e| anyhow!("--views with --shading {}: {e} (--light)", setup.scene.model))?;
        if relightable != setup.relightable {
            note(
                "--views: the default light follows each view, so GCHS plans its relightable term volumes \
                 (--light bakes one fixed light into fewer)",
            );
            setup.relightable = relightable;
            setup.terms = TermSet::plan(&setup.scene, relightable)?;
        }
    }
    let plan_args = &args.setup.plan;
    let cache = crate::cache::resolve(plan_args)?;
    let plan = setup.plan(plan_args)?;
    check_device_flags(&plan, args)?;
    let device = Device::open(args.backend)
        .map_err(|e| anyhow!("--backend gpu: {e}"))?
        .textures(texture_format(args));
    let (volume, warnings) = setup.source.load()?;
    for w in &warnings {
        note(w);
    }
    let (mut prepared, device) = prepare_fvr(&volume, &setup, args, device, cache)?;
    let t_prepared = t_start.elapsed();

    let geom = setup.geom;
    let per = geom.width * geom.height;
    let mut stack = vec![0.0f32; views.len() * per];
    let bar = progress_bar("rendering");
    bar.set_message(format!("{} views", views.len()));
    let t = Instant::now();
    let mut renderer = device
        .renderer(&prepared, geom)
        .map_err(|e| gpu_error(e, &setup, args))?;
    for n in &renderer.notes()[device.notes().len()..] {
        note(n);
    }
    let backend = renderer.describe();
    let fail = |e: anyhow::Error| e.context("rendering the views failed");
    if renderer.is_gpu() {
        let mut image = renderer.new_image();
        let count = views.len() as f64;
        renderer
            .render_views(&views, lighting, &mut image, &mut stack, |n| {
                set_fraction(&bar, n as f64 / count)
            })
            .map_err(|e| fail(anyhow!(e)))?;
    } else {
        drop(renderer);
        let count = views.len() as f64;
        prepared
            .render_many(geom, &views, lighting, &mut stack, |n| {
                set_fraction(&bar, n as f64 / count)
            })
            .map_err(|e| fail(anyhow!(e)))?;
    }
    bar.finish_and_clear();
    let t_frames = t.elapsed();

    let t = Instant::now();
    let written = match &out {
        BatchOut::Stack(p) => {
            let bytes = save_stack(&stack, views.len(), geom.width, geom.height, p).context("cannot write --out")?;
            format!(
                "{} ({} views as one {}x{}x{} f32 array, {bytes} bytes)",
                p.display(),
                views.len(),
                views.len(),
                geom.height,
                geom.width
            )
        }
        BatchOut::Pngs { .. } => {
            // One window for every frame, so that a sequence does not flicker.
            let window = args
                .window
                .unwrap_or_else(|| fvr_core::io::percentile_window(&stack, 0.5, 99.5));
            let opts = SaveOptions {
                window: Some(window),
                gamma: args.gamma,
                bit_depth: args.bit_depth,
                colormap: args.colormap,
                ..SaveOptions::default()
            };
            for (i, slot) in stack.chunks(per).enumerate() {
                let image = Image::from_vec(geom.width, geom.height, slot.to_vec());
                save_image(&image, &out.path(i), &opts).context("cannot write --out")?;
            }
            format!(
                "{} .. {} ({} PNGs, window {} .. {})",
                out.path(0).display(),
                out.path(views.len() - 1).display(),
                views.len(),
                window.0,
                window.1
            )
        }
    };
    let t_save = t.elapsed();
    let report = prepared.finish_cache();
    cache_notes(&report.cache);

    let p = prepared.plan();
    say!("input       {}", setup.source.describe());
    say!("views       {} from {}", views.len(), path.display());
    say!(
        "image       {}x{} pixels of {:.6} world units",
        geom.width,
        geom.height,
        geom.pixel_size
    );
    say!(
        "shading     {}",
        setup.describe_scene(prepared.report().diffuse.as_ref())
    );
    if lighting == BatchLighting::FollowView && setup.scene.model.is_shaded() {
        say!("light       the default light of each view (from its upper left)");
    }
    say!("plan        {}", plan_line(p));
    say!("backend     {backend}");
    say!(
        "timings     prepared in {}, {} views in {} ({:.1} views/s), save {}, total {}",
        ms(t_prepared),
        views.len(),
        ms(t_frames),
        views.len() as f64 / t_frames.as_secs_f64().max(1e-9),
        ms(t_save),
        ms(t_start.elapsed())
    );
    say!("wrote       {written}");
    Ok(())
}

/// The report's plan line: kernel, oversampling, precision, predicted error, memory.
fn plan_line(p: &RenderPlan) -> String {
    format!(
        "kernel {}, oversampling {}, {}, predicted error {:.2e}, spectral memory {}",
        p.kernel.describe(),
        p.sigma,
        p.precision,
        p.predicted_error,
        mib(p.spectrum_bytes())
    )
}

/// Refuses an output whose directory does not exist, before any work is done.
fn check_output_dir(out: &Path) -> Result<()> {
    if out.file_name().is_none() {
        bail!("--out {}: not a file name", out.display());
    }
    if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !d.is_dir() {
            bail!("--out {}: the directory {} does not exist", out.display(), d.display());
        }
    }
    if out.is_dir() {
        bail!("--out {}: is a directory", out.display());
    }
    Ok(())
}

/// The GPU probe of `fvr render`, running or done.
enum Probe {
    Running(std::thread::JoinHandle<Result<Device, GpuError>>),
    Done(Device),
}

/// The device the probe opened.
fn join_probe(probe: std::thread::JoinHandle<Result<Device, GpuError>>) -> Result<Device> {
    probe
        .join()
        .map_err(|_| anyhow!("the GPU probe panicked"))?
        .map_err(|e| anyhow!("--backend gpu: {e}"))
}

/// The device flags checked against the plan before the volume is loaded
/// (`--gpu-textures f16` needs the trilinear kernel).
fn check_device_flags(plan: &RenderPlan, args: &RenderArgs) -> Result<()> {
    if args.gpu_textures == GpuTextures::F16 && plan.kernel != Kernel::Trilinear {
        bail!(
            "--gpu-textures f16 samples with the hardware trilinear filter: it needs --kernel trilinear (the plan has {})",
            plan.kernel.describe()
        );
    }
    if args.backend == Backend::Cpu && args.gpu_textures != GpuTextures::F32 {
        note("--gpu-textures applies to the GPU backend only");
    }
    Ok(())
}

/// The spectrum's texture format `--gpu-textures` asks for.
fn texture_format(args: &RenderArgs) -> SpectrumFormat {
    match args.gpu_textures {
        GpuTextures::F32 => SpectrumFormat::Complex32,
        GpuTextures::F16 => SpectrumFormat::PackedHalf,
    }
}

/// A GPU refusal under `--backend gpu`, naming the flag.
fn gpu_error(e: GpuError, setup: &Setup, args: &RenderArgs) -> anyhow::Error {
    match e {
        GpuError::Core(e) => setup.error(e, &args.setup.plan),
        e => anyhow!("--backend gpu: {e}"),
    }
}

/// Prepares the scene through the library's entry point (fitting the plan
/// to the device, the spectral cache, a progress bar) and renders `repeat`
/// frames on the device: the GPU when it has one and the frame fits, else
/// the CPU in the plan's precision. Returns the plan the spectrum was
/// built with (the device may lower the oversampling).
fn render_fvr(
    volume: &Volume,
    setup: &Setup,
    repeat: usize,
    args: &RenderArgs,
    device: Device,
    cache: Option<fvr_core::cache::SpectralCache>,
) -> Result<(RenderPlan, Rendered)> {
    let (prepared, device) = prepare_fvr(volume, setup, args, device, cache)?;
    let report = prepared.report();

    let t = Instant::now();
    let mut renderer = device
        .renderer(&prepared, setup.geom)
        .map_err(|e| gpu_error(e, setup, args))?;
    for n in &renderer.notes()[device.notes().len()..] {
        note(n);
    }
    let mut image = renderer.new_image();
    let t_setup = t.elapsed();
    let mut frames = Vec::with_capacity(repeat);
    let mut walls = Vec::with_capacity(repeat);
    let gpu = renderer.gpu().map(|(ctx, r)| (ctx.describe(), r.has_timings()));
    for _ in 0..repeat {
        let t = Instant::now();
        let timings = renderer.render_into(&setup.view, &mut image).map_err(|e| match &gpu {
            Some((adapter, _)) => anyhow!(e).context(format!("rendering on {adapter} failed")),
            None => anyhow!(e).context("rendering failed"),
        })?;
        walls.push(t.elapsed());
        frames.push(timings);
    }
    let rendered = Rendered {
        image,
        prep: prep_stages(report, t_setup),
        frames,
        grid: Some(renderer.frame_grid()),
        backend: renderer.describe(),
        gpu_wall: gpu.map(|(_, timestamps)| GpuWall {
            frames: walls,
            timestamps,
        }),
        cache: report.cache.clone(),
        cache_write: report.cache_write,
        diffuse: report.diffuse,
        noise_floor: report.noise_floor,
        terms: Some(prepared.terms().clone()),
        prepared: None,
    };
    let plan = *prepared.plan();
    Ok((
        plan,
        Rendered {
            prepared: Some(prepared),
            ..rendered
        },
    ))
}

/// The preprocessing of `fvr render` through the library's entry point,
/// the plan fitted to the device; its notes are printed, and the cache
/// entry is written in the background (the caller waits for it with
/// [`Prepared::finish_cache`]).
fn prepare_fvr(
    volume: &Volume,
    setup: &Setup,
    args: &RenderArgs,
    mut device: Device,
    cache: Option<fvr_core::cache::SpectralCache>,
) -> Result<(Prepared, Device)> {
    let fvr = Fvr::new(volume)
        .scene(setup.scene.clone())
        .relightable(setup.relightable)
        .auto_diffuse(setup.auto_diffuse)
        .auto_noise_floor(setup.auto_noise_floor)
        .request(setup.request(&args.setup.plan))
        .cache(cache);
    let fvr = device.fit(fvr).map_err(|e| gpu_error(e, setup, args))?;
    for n in device.notes() {
        note(n);
    }
    let bar = progress_bar("preprocessing");
    // The cache entry is written while the frames render and the images
    // are saved; the caller waits for it before it reports.
    let prepared = fvr.store_in_background(true).prepare(prepare_progress(&bar));
    bar.finish_and_clear();
    let prepared = prepared.map_err(|e| setup.error(e, &args.setup.plan).context("preprocessing failed"))?;
    let report = prepared.report();
    for n in &report.notes {
        note(n);
    }
    cache_notes(&report.cache);
    Ok((prepared, device))
}

/// Notes on what the spectral cache did that the user should know (an
/// eviction, an entry not stored).
fn cache_notes(outcome: &CacheOutcome) {
    match outcome {
        CacheOutcome::Stored { evicted, .. } if !evicted.is_empty() => {
            let freed: u64 = evicted.iter().map(|e| e.bytes).sum();
            note(&format!(
                "spectral cache: removed {} least recently used entr{} ({}) to stay within --cache-size",
                evicted.len(),
                if evicted.len() == 1 { "y" } else { "ies" },
                mib(freed),
            ));
        }
        CacheOutcome::TooLarge { bytes, max_bytes } => note(&format!(
            "spectral cache: not stored, the entry's {} exceeds --cache-size {}",
            mib(*bytes),
            mib(*max_bytes)
        )),
        CacheOutcome::WriteFailed { reason } => note(&format!("cannot write the spectral cache: {reason}")),
        _ => {}
    }
}

/// The preprocessing stages of `report` and the renderer setup, for the report.
fn prep_stages(report: &PrepareReport, t_setup: Duration) -> Vec<(&'static str, Duration)> {
    let spectrum = match report.cache {
        CacheOutcome::Hit { .. } => CACHE_STAGE,
        _ => "preprocess",
    };
    let mut prep = vec![(spectrum, report.spectrum), ("renderer setup", t_setup)];
    if report.term_volumes > Duration::ZERO {
        prep.insert(0, (SHADING_STAGE, report.term_volumes));
    }
    prep
}

/// The scene's emission without the depth cue, voxel by voxel: `f` for
/// `--shading none`, else `Scene::shade(f, grad_s f)` with the smoothed
/// gradient at each voxel centre. The spatial-domain reference of FVR's
/// term volumes (the ray caster interpolates it and applies the depth cue).
/// The noise floor and kd are measured as FVR measures them when the
/// setup asks for `auto`, and returned too.
fn emission_volume<'a>(
    volume: &'a Volume,
    setup: &Setup,
    mut progress: impl FnMut(f64),
) -> Result<(Cow<'a, Volume>, Option<AutoDiffuse>, Option<AutoNoiseFloor>)> {
    let scene = &setup.scene;
    if !scene.model.is_shaded() {
        return Ok((Cow::Borrowed(volume), None, None));
    }
    let grad = smoothed_gradient(volume, scene.smoothing, |f| progress(0.8 * f))
        .context("cannot compute the smoothed gradient")?;
    let mut scene = scene.clone();
    let floor = setup.auto_noise_floor.then(|| AutoNoiseFloor::of(volume, &grad));
    if let Some(f) = &floor {
        scene.noise_floor = f.threshold;
    }
    let auto = setup.auto_diffuse.then(|| AutoDiffuse::of(volume, &grad, &scene));
    if let Some(a) = &auto {
        scene.diffuse = a.kd;
    }
    let shader = scene.shader().context("cannot build the lighting")?;
    let src = volume.as_slice();
    let mut values = vec![0.0f32; src.len()];
    values.par_iter_mut().enumerate().for_each(|(i, e)| {
        *e = shader.shade(src[i] as f64, DVec3::from_array(grad.at_index(i))) as f32;
    });
    progress(1.0);
    let v = Volume::from_vec(volume.dims(), volume.spacing(), values).context("cannot build the emission volume")?;
    v.check_finite()
        .context("the shaded emission is not finite (check --ambient, --diffuse and the lights)")?;
    Ok((Cow::Owned(v), auto, floor))
}

fn render_raycast(volume: &Volume, setup: &Setup, args: &RenderArgs, repeat: usize) -> Result<Rendered> {
    let caster = RayCaster::new(args.step, args.interp).with_depth_cue(setup.scene.depth_cue);
    let raycast_error = |e: RaycastError| match e {
        RaycastError::BadStep(_) => anyhow!("--step {}: {e}", args.step),
        RaycastError::BadDepthCue(c) => anyhow!("--depth-cue {c}: {e}"),
        other => anyhow!("ray casting failed: {other}"),
    };
    let bar = progress_bar("preprocessing");
    bar.set_message(SHADING_STAGE);
    let t = Instant::now();
    let emission = emission_volume(volume, setup, |f| set_fraction(&bar, f));
    bar.finish_and_clear();
    let (emission, diffuse, noise_floor) = emission?;
    let t_emission = t.elapsed();
    let t = Instant::now();
    let prepared = caster.prepare(&emission);
    drop(emission);
    let t_prep = t.elapsed();
    let geom = setup.geom;
    let mut image = Image::new(geom.width, geom.height);
    let mut frames = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        let t = Instant::now();
        caster
            .render_prepared(&prepared, &setup.view, &geom, &mut image)
            .map_err(raycast_error)?;
        // The ray caster's frame is one stage; only the total is reported.
        frames.push(FrameTimings {
            slice: t.elapsed(),
            ..Default::default()
        });
    }
    let mut prep = vec![("raycast setup", t_prep)];
    if setup.scene.model.is_shaded() {
        prep.insert(0, (SHADING_STAGE, t_emission));
    }
    Ok(Rendered {
        image,
        prep,
        frames,
        grid: None,
        backend: format!("CPU, {} threads", rayon::current_num_threads()),
        gpu_wall: None,
        cache: CacheOutcome::Off,
        cache_write: Duration::ZERO,
        diffuse,
        noise_floor,
        terms: None,
        prepared: None,
    })
}

/// The frame whose total time is the median (the lower one for even counts).
fn median_frame(frames: &[FrameTimings]) -> FrameTimings {
    let mut v = frames.to_vec();
    v.sort_by_key(|f| f.total());
    v.get((v.len().saturating_sub(1)) / 2).copied().unwrap_or_default()
}

#[allow(clippy::too_many_arguments)]
fn report(
    args: &RenderArgs,
    setup: &Setup,
    volume: &Volume,
    plan: Option<&RenderPlan>,
    rendered: &Rendered,
    stages: &[(&'static str, Duration)],
    t_save: Duration,
    saved: &SavedImage,
    total: Duration,
) {
    let (view, geom) = (&setup.view, setup.geom);
    let stage_time = |name: &str| stages.iter().find(|(s, _)| *s == name).map(|(_, d)| *d);
    let [nx, ny, nz] = volume.dims();
    let (vlo, vhi) = volume.value_range();
    let d = view.direction();
    let u = view.up();
    say!("input       {}", setup.source.describe());
    say!(
        "volume      {nx}x{ny}x{nz}, spacing {}, values {vlo} .. {vhi}, bounding radius {:.4}",
        fmt_spacing(volume.spacing()),
        volume.bounding_radius()
    );
    say!(
        "view        rays along ({:.4}, {:.4}, {:.4}), image up ({:.4}, {:.4}, {:.4})",
        d.x,
        d.y,
        d.z,
        u.x,
        u.y,
        u.z
    );
    say!(
        "image       {}x{} pixels of {:.6} world units{}",
        geom.width,
        geom.height,
        geom.pixel_size,
        if args.setup.view.pixel_size.is_none() {
            " (the bounding sphere fits the image)"
        } else {
            ""
        }
    );
    say!("shading     {}", setup.describe_scene(rendered.diffuse.as_ref()));
    if let Some(floor) = setup.describe_noise_floor(rendered.noise_floor.as_ref()) {
        say!("noise floor {floor}");
    }
    for l in setup.describe_lights() {
        say!("light       {l}");
    }
    match plan {
        Some(p) => {
            let g = p.shape.grid;
            let terms = rendered.terms.as_ref().unwrap_or(&setup.terms);
            let n = terms.terms().len();
            let names: Vec<String> = terms.terms().iter().map(|t| t.to_string()).collect();
            say!(
                "terms       {}: {} ({} of spectrum each)",
                terms.describe(),
                names.join(", "),
                mib(p.spectrum_bytes() / n as u64)
            );
            say!("plan        {}", plan_line(p));
            say!("spectrum    padded grid {}x{}x{}", g[0], g[1], g[2]);
            say!("band        {}", crate::setup::band_text(p, volume.dims()));
            match &rendered.cache {
                CacheOutcome::Off => {}
                CacheOutcome::Hit { path, bytes } => say!(
                    "cache       spectrum read from {} ({} in {})",
                    path.display(),
                    mib(*bytes),
                    ms(stage_time(CACHE_STAGE).unwrap_or_default())
                ),
                CacheOutcome::Stored { path, bytes, .. } => {
                    say!("cache       {}", crate::cache_cmd::stored_note(path, *bytes))
                }
                CacheOutcome::TooLarge { .. } | CacheOutcome::WriteFailed { .. } => {
                    say!("cache       spectrum not stored (see the note)")
                }
                CacheOutcome::Storing { path } => say!("cache       spectrum being written to {}", path.display()),
            }
            say!("backend     {}", rendered.backend);
            if let Some(fg) = rendered.grid {
                let work = FrameWork::predict(view, geom, volume.dims(), volume.spacing(), p, n, setup.scene.depth_cue);
                say!(
                    "frame grid  {}x{} inverse FFT; slice {} samples x {} taps x {} term{}",
                    fg.mu,
                    fg.mv,
                    work.samples,
                    work.taps,
                    work.terms,
                    if work.terms == 1 { "" } else { "s" }
                );
            }
            let band = fvr_core::renderer::alias_free_pixel_size(view, volume.spacing());
            if geom.pixel_size > band * (1.0 + 1e-9) {
                say!(
                    "note        pixels ({:.4}) are coarser than the volume's band needs along this view ({:.4}): \
                     the image is the projection low-passed at the image Nyquist (anti-aliased), \
                     not point samples of it; use --pixel-size {:.4} or less for exact line integrals",
                    geom.pixel_size,
                    band,
                    band
                );
            }
        }
        None => say!(
            "method      ray casting, {} interpolation, step {} voxels{}",
            args.interp,
            args.step,
            if setup.scene.model.is_shaded() {
                ", of the emission shaded per voxel"
            } else {
                ""
            }
        ),
    }
    let n = rendered.frames.len();
    let med = median_frame(&rendered.frames);
    let mut line = String::new();
    if let Some(t) = stage_time("load") {
        line += &format!("load {}", ms(t));
    }
    if let Some(t) = stage_time("plan") {
        line += &format!(", plan {}", ms(t));
    }
    if let Some(t) = stage_time(SHADING_STAGE) {
        line += &format!(", {SHADING_STAGE} {}", ms(t));
    }
    let frame_label = if n > 1 {
        format!("frame (median of {n})")
    } else {
        "frame".into()
    };
    if plan.is_some() {
        if let Some(t) = stage_time("preprocess") {
            line += &format!(", preprocess (FFT) {}", ms(t));
        }
        if let Some(t) = stage_time(CACHE_STAGE) {
            line += &format!(", {CACHE_STAGE} {}", ms(t));
        }
        if let CacheOutcome::Stored { .. } = &rendered.cache {
            line += &format!(
                ", spectral cache write {} (in the background, beside the frames)",
                ms(rendered.cache_write)
            );
        }
        match &rendered.gpu_wall {
            Some(wall) if wall.timestamps => {
                line += &format!(
                    ", {frame_label} {} wall (GPU passes: slice {}, inverse FFT {}, finish {})",
                    ms(median(&wall.frames)),
                    ms(med.slice),
                    ms(med.inverse_fft),
                    ms(med.finish)
                )
            }
            Some(wall) => line += &format!(", {frame_label} {} wall", ms(median(&wall.frames))),
            None => {
                line += &format!(
                    ", {frame_label} {} (slice {}, inverse FFT {}, finish {}; SIMD {})",
                    ms(med.total()),
                    ms(med.slice),
                    ms(med.inverse_fft),
                    ms(med.finish),
                    fvr_core::simd::SimdLevel::detect().name()
                )
            }
        }
    } else {
        line += &format!(", raycast {frame_label} {}", ms(med.total()));
    }
    line += &format!(", save {}", ms(t_save));
    say!("timings     {line}");
    let (lo, hi) = rendered.image.value_range();
    say!("range       {lo} .. {hi}");
    match saved.window {
        Some((wlo, whi)) => say!(
            "window      {wlo} .. {whi}{}",
            if args.window.is_some() {
                " (--window)"
            } else {
                " (0.5 and 99.5 percentiles)"
            }
        ),
        None => say!("window      none (exact f32 values)"),
    }
    let depth = match saved.bit_depth {
        Some(BitDepth::Eight) => " 8-bit",
        Some(BitDepth::Sixteen) => " 16-bit",
        None => "",
    };
    let fmt = match saved.format {
        ImageFormat::Png => "PNG",
        ImageFormat::Exr => "EXR",
        ImageFormat::Npy => "npy",
    };
    say!(
        "wrote       {} ({fmt}{depth}, {} bytes)",
        saved.path.display(),
        saved.bytes
    );

    if args.timings {
        say!("");
        say!("{:<30} {:>12}", "stage", "time");
        for (name, t) in stages {
            say!("{:<30} {:>12}", name, ms(*t));
        }
        let totals: Vec<Duration> = match &rendered.gpu_wall {
            Some(wall) => wall.frames.clone(),
            None => rendered.frames.iter().map(FrameTimings::total).collect(),
        };
        let min = totals.iter().min().copied().unwrap_or_default();
        let max = totals.iter().max().copied().unwrap_or_default();
        let fps_time = median(&totals);
        if let Some(wall) = &rendered.gpu_wall {
            say!("{:<30} {:>12}", format!("{frame_label}, wall"), ms(fps_time));
            if wall.timestamps {
                say!("{:<30} {:>12}", "  GPU passes", ms(med.total()));
                say!("{:<30} {:>12}", "    slice", ms(med.slice));
                say!("{:<30} {:>12}", "    inverse FFT", ms(med.inverse_fft));
                say!("{:<30} {:>12}", "    finish", ms(med.finish));
            } else {
                say!("  (the adapter has no timestamp queries: no per-pass GPU times)");
            }
        } else if plan.is_some() {
            say!("{:<30} {:>12}", frame_label, ms(med.total()));
            say!("{:<30} {:>12}", "  slice", ms(med.slice));
            say!("{:<30} {:>12}", "  inverse FFT", ms(med.inverse_fft));
            say!("{:<30} {:>12}", "  finish", ms(med.finish));
        } else {
            say!("{:<30} {:>12}", format!("raycast {frame_label}"), ms(med.total()));
        }
        if n > 1 {
            say!("{:<30} {:>12}", "  fastest frame", ms(min));
            say!("{:<30} {:>12}", "  slowest frame", ms(max));
            let fps = 1.0 / fps_time.as_secs_f64().max(1e-9);
            say!("{:<30} {:>12}", "  frames per second", format!("{fps:.1}"));
        }
        say!("{:<30} {:>12}", "save", ms(t_save));
        say!("{:<30} {:>12}", "total", ms(total));
    }
}
