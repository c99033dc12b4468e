//! `fvr render`: load, plan, preprocess, render, save, and report.

use std::borrow::Cow;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use fvr_core::cache::SpectralCache;
use fvr_core::gradient::smoothed_gradient;
use fvr_core::io::{save_image, BitDepth, ImageFormat, SaveOptions, SavedImage};
use fvr_core::kernel::Kernel;
use fvr_core::plan::{Precision, RenderPlan};
use fvr_core::raycast::{RayCaster, RaycastError};
use fvr_core::renderer::{FrameGrid, FrameTimings, Renderer, TermWeight};
use fvr_core::shading::{Scene, Term, TermSet};
use fvr_core::spectrum::{SpectralVolume, Stage};
use fvr_core::tonemap::Colormap;
use fvr_core::volume::PlaneSource;
use fvr_core::{DVec3, Image, Real, Volume};
use fvr_gpu::{check_spectrum_fits, GpuContext, GpuError, GpuOptions, GpuRenderer, GpuSpectrum, SpectrumFormat};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::setup::{note, FrameWork, Setup};
use crate::source::fmt_spacing;
use crate::{say, Backend, GpuTextures, Method, RenderArgs};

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
    cache: crate::cache::Outcome,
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
            cache = crate::cache::resolve(plan_args)?;
            let plan = setup.plan(plan_args)?;
            let (plan, gpu) = choose_backend(plan, &setup, args)?;
            stages.push(("plan", t.elapsed()));
            Some((plan, gpu))
        }
        Method::Raycast => {
            if plan_args.kernel.is_some()
                || plan_args.oversampling.is_some()
                || plan_args.tolerance.is_some()
                || plan_args.precision.is_some()
                || plan_args.memory.is_some()
                || plan_args.band != crate::Band::Auto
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
    let (plan, gpu) = match plan {
        Some((plan, gpu)) => (Some(plan), gpu),
        None => (None, None),
    };
    let rendered = match &plan {
        Some(plan) => render_fvr(&volume, &setup, plan, repeat, args, gpu, cache.as_ref())?,
        None => {
            if args.backend != Backend::Auto {
                note("--backend applies to --method fvr only: the ray caster runs on the CPU");
            }
            render_raycast(&volume, &setup, args, repeat)?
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

/// A progress bar on stderr for preprocessing (hidden when stderr is not a terminal).
fn progress_bar() -> ProgressBar {
    labelled_progress_bar("preprocessing")
}

/// A progress bar on stderr whose line starts with `label` (hidden when
/// stderr is not a terminal); positions are fractions via [`set_fraction`].
pub(crate) fn labelled_progress_bar(label: &str) -> ProgressBar {
    let bar = ProgressBar::new(1000);
    let style = ProgressStyle::with_template("{prefix} {bar:40} {percent:>3}% {msg} ({elapsed})")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(label.to_string());
    bar
}

pub(crate) fn set_fraction(bar: &ProgressBar, fraction: f64) {
    bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
}

/// A spectrum and what building it took.
pub(crate) struct Preprocessed<T: Real> {
    /// The term volumes' spectrum.
    pub(crate) spectrum: Arc<SpectralVolume<T>>,
    /// Building the term volumes (zero for plain FVR, which transforms the volume itself).
    pub(crate) t_terms: Duration,
    /// The FFT preprocessing (or the cache lookup that replaced it).
    pub(crate) t_fft: Duration,
    /// Whether the set is the density alone (no term volumes built).
    pub(crate) plain: bool,
    /// What the spectral cache did.
    pub(crate) cache: crate::cache::Outcome,
}

/// Builds the term volumes of `terms` for `volume` and their spectrum with
/// `plan`'s kernel, oversampling and band, reporting on `bar` (left
/// unfinished); with a `cache`, reads the spectrum from it when a valid
/// entry exists and writes it there otherwise.
pub(crate) fn preprocess<T: Real>(
    volume: &Volume,
    terms: &TermSet,
    plan: &RenderPlan,
    bar: &ProgressBar,
    cache: Option<&SpectralCache>,
) -> Result<Preprocessed<T>> {
    let plain = terms.terms() == [Term::Density];
    let key = cache.map(|c| {
        let t = Instant::now();
        bar.set_message("spectral cache lookup");
        let key = fvr_core::cache::CacheKey::of_scene(volume, terms, plan);
        (c, key, t)
    });
    if let Some((c, key, t)) = key {
        if let Some((spectrum, outcome)) = crate::cache::lookup::<T>(c, key, volume, terms.terms().len(), plan, t) {
            return Ok(Preprocessed {
                spectrum: Arc::new(spectrum.with_band_tolerance(plan.band_error())),
                t_terms: Duration::ZERO,
                t_fft: t.elapsed(),
                plain,
                cache: outcome,
            });
        }
    }
    let t = Instant::now();
    // Plain FVR transforms the volume itself; shaded models their term volumes.
    let mut built: Vec<Volume> = Vec::new();
    let refs: Vec<&Volume> = if plain {
        vec![volume]
    } else {
        bar.set_message(SHADING_STAGE);
        built = terms
            .build_volumes(volume, |f| set_fraction(bar, f))
            .context("cannot build the shading term volumes")?;
        built.iter().collect()
    };
    let t_terms = t.elapsed();

    let t = Instant::now();
    let fft_message = |stage: Stage, term: usize, terms: usize| {
        if terms > 1 {
            format!("{} (term {}/{terms})", stage.name(), term + 1)
        } else {
            stage.name().to_string()
        }
    };
    set_fraction(bar, 0.0);
    bar.set_message(fft_message(Stage::Planes, 0, refs.len()));
    let sources: Vec<&dyn PlaneSource> = refs.iter().map(|v| *v as &dyn PlaneSource).collect();
    let spectrum = SpectralVolume::<T>::build_band(&sources, plan.kernel, plan.sigma, plan.shape.band, |p| {
        set_fraction(bar, p.fraction);
        bar.set_message(fft_message(p.stage, p.term, p.terms));
    });
    drop(sources);
    drop(refs);
    drop(built);
    let spectrum = spectrum
        .context("preprocessing failed")?
        .with_band_tolerance(plan.band_error());
    let t_fft = t.elapsed();
    let cache = match key {
        Some((c, key, _)) => {
            bar.set_message("writing the spectral cache");
            crate::cache::store(c, key, &spectrum)
        }
        None => crate::cache::Outcome::Off,
    };
    Ok(Preprocessed {
        spectrum: Arc::new(spectrum),
        t_terms,
        t_fft,
        plain,
        cache,
    })
}

/// The GPU device for the frames, when `--backend` asks for one and the
/// plan can run on it, and the plan to run. With `auto`, anything that
/// keeps the GPU from the frame (no adapter, a software rasterizer, an f64
/// plan, a device limit) is a note and the CPU renders; with `gpu` it is an
/// error. A plan whose term textures exceed the adapter's 3D texture size
/// is replaced by the cheapest lower oversampling that fits (unless
/// `--oversampling` fixed it), with a note.
fn choose_backend(plan: RenderPlan, setup: &Setup, args: &RenderArgs) -> Result<(RenderPlan, Option<GpuContext>)> {
    let backend = args.backend;
    if args.gpu_textures == GpuTextures::F16 && plan.kernel != Kernel::Trilinear {
        bail!(
            "--gpu-textures f16 samples with the hardware trilinear filter: it needs --kernel trilinear (the plan has {})",
            plan.kernel.describe()
        );
    }
    if backend == Backend::Cpu {
        if args.gpu_textures != GpuTextures::F32 {
            note("--gpu-textures applies to the GPU backend only");
        }
        return Ok((plan, None));
    }
    let refuse = |why: String| -> Result<(RenderPlan, Option<GpuContext>)> {
        if backend == Backend::Gpu {
            bail!("--backend gpu: {why}")
        }
        note(&format!("rendering on the CPU: {why}"));
        Ok((plan, None))
    };
    if plan.precision == Precision::F64 {
        return refuse(
            "the plan is f64 (asked for with --precision f64, or by a --tolerance that f32 rounding cannot meet); \
             the GPU renders f32 plans"
                .into(),
        );
    }
    let ctx = match GpuContext::new(&GpuOptions::default()) {
        Ok(ctx) => ctx,
        Err(e) => return refuse(e.to_string()),
    };
    if backend == Backend::Auto && ctx.is_software() {
        // Hardware adapters rank first, so this is the only one there is.
        return refuse(format!(
            "the only GPU adapter is {}, a software rasterizer, slower than the CPU renderer \
             (--backend gpu uses it anyway)",
            ctx.describe()
        ));
    }
    let limits = ctx.limits();
    let fits = |p: &RenderPlan| check_spectrum_fits(&limits, &p.shape, p.kernel.width());
    let Err(too_big) = fits(&plan) else {
        return Ok((plan, Some(ctx)));
    };
    if args.setup.plan.oversampling.is_none() {
        for sigma in [1.5, 1.25].into_iter().filter(|&s| s < plan.sigma) {
            let plan_args = crate::PlanArgs {
                oversampling: Some(sigma),
                ..args.setup.plan.clone()
            };
            let Ok(cheaper) = setup.plan(&plan_args) else { continue };
            if cheaper.precision == Precision::F32 && fits(&cheaper).is_ok() {
                note(&format!(
                    "{}: {too_big}; planned oversampling {sigma} instead of {} for the GPU \
                     (kernel {}, predicted error {:.2e})",
                    ctx.describe(),
                    plan.sigma,
                    cheaper.kernel.describe(),
                    cheaper.predicted_error
                ));
                return Ok((cheaper, Some(ctx)));
            }
        }
    }
    let why = format!("the plan does not fit {}: {too_big}", ctx.describe());
    refuse(why)
}

/// Renders `repeat` FVR frames: on `gpu` when [`choose_backend`] gave
/// one, else on the CPU in the plan's precision. A GPU that cannot take
/// the frame after all (its image passes exceed a limit, it runs out of
/// memory) is an error with `--backend gpu` and a note with `auto`, and the
/// CPU renders from the spectrum already built.
fn render_fvr(
    volume: &Volume,
    setup: &Setup,
    plan: &RenderPlan,
    repeat: usize,
    args: &RenderArgs,
    gpu: Option<GpuContext>,
    cache: Option<&SpectralCache>,
) -> Result<Rendered> {
    let backend = args.backend;
    let format = match args.gpu_textures {
        GpuTextures::F32 => SpectrumFormat::Complex32,
        GpuTextures::F16 => SpectrumFormat::PackedHalf,
    };
    match (gpu, plan.precision) {
        (Some(ctx), _) => {
            let pre = preprocess_with_bar::<f32>(volume, setup, plan, cache)?;
            match GpuFrames::new(&ctx, &pre.spectrum, setup, format) {
                Ok(frames) => frames.render(&ctx, pre, setup, repeat),
                Err(e) if backend == Backend::Gpu => {
                    Err(anyhow!(e).context(format!("--backend gpu: cannot render on {}", ctx.describe())))
                }
                Err(e) => {
                    note(&format!(
                        "rendering on the CPU: {} cannot take this frame: {e}",
                        ctx.describe()
                    ));
                    render_cpu(pre, setup, repeat)
                }
            }
        }
        (None, Precision::F32) => render_cpu(preprocess_with_bar::<f32>(volume, setup, plan, cache)?, setup, repeat),
        (None, Precision::F64) => render_cpu(preprocess_with_bar::<f64>(volume, setup, plan, cache)?, setup, repeat),
    }
}

/// [`preprocess`] behind a progress bar.
fn preprocess_with_bar<T: Real>(
    volume: &Volume,
    setup: &Setup,
    plan: &RenderPlan,
    cache: Option<&SpectralCache>,
) -> Result<Preprocessed<T>> {
    let bar = progress_bar();
    let pre = preprocess::<T>(volume, &setup.terms, plan, &bar, cache);
    bar.finish_and_clear();
    pre
}

/// The preprocessing stages of `pre` and the renderer setup, for the report.
fn prep_stages<T: Real>(pre: &Preprocessed<T>, t_setup: Duration) -> Vec<(&'static str, Duration)> {
    if let crate::cache::Outcome::Hit { time, .. } = pre.cache {
        return vec![(CACHE_STAGE, time), ("renderer setup", t_setup)];
    }
    let mut prep = vec![("preprocess", pre.t_fft), ("renderer setup", t_setup)];
    if !pre.plain {
        prep.insert(0, (SHADING_STAGE, pre.t_terms));
    }
    prep
}

/// The frame's term weights for the scene.
fn scene_weights(setup: &Setup) -> Result<Vec<TermWeight>> {
    let mut weights = vec![TermWeight::constant(0.0); setup.terms.terms().len()];
    setup
        .terms
        .weights(&setup.scene, &mut weights)
        .context("cannot weight the shading terms")?;
    Ok(weights)
}

/// Renders `repeat` frames of `pre`'s spectrum with the CPU renderer.
fn render_cpu<T: Real>(pre: Preprocessed<T>, setup: &Setup, repeat: usize) -> Result<Rendered> {
    let t = Instant::now();
    let weights = scene_weights(setup)?;
    let emission = setup.terms.emission(&setup.scene, &weights);
    let mut renderer = Renderer::new(Arc::clone(&pre.spectrum), setup.geom);
    let mut image = renderer.new_image();
    let t_setup = t.elapsed();
    let mut frames = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        frames.push(
            renderer
                .render_emission(&setup.view, &emission, &mut image)
                .context("rendering failed")?,
        );
    }
    Ok(Rendered {
        image,
        prep: prep_stages(&pre, t_setup),
        frames,
        grid: Some(renderer.frame_grid()),
        backend: format!("CPU, {} threads", rayon::current_num_threads()),
        gpu_wall: None,
        cache: pre.cache,
    })
}

/// The GPU frame of a spectrum: the upload and the renderer, built once.
struct GpuFrames {
    renderer: GpuRenderer,
    format: SpectrumFormat,
    t_setup: Duration,
}

impl GpuFrames {
    /// Uploads `spectrum` and builds the frame's passes for the setup's image.
    fn new(
        ctx: &GpuContext,
        spectrum: &SpectralVolume<f32>,
        setup: &Setup,
        format: SpectrumFormat,
    ) -> Result<Self, GpuError> {
        let t = Instant::now();
        let uploaded = GpuSpectrum::upload_with(ctx, spectrum, format)?;
        let renderer = GpuRenderer::new(ctx, &uploaded, setup.geom)?;
        Ok(Self {
            renderer,
            format,
            t_setup: t.elapsed(),
        })
    }

    /// Renders `repeat` frames, each waited for and timed (wall time, and
    /// the GPU's per-pass timestamps where the adapter has them), and
    /// reads the last one back.
    fn render(mut self, ctx: &GpuContext, pre: Preprocessed<f32>, setup: &Setup, repeat: usize) -> Result<Rendered> {
        let weights = scene_weights(setup)?;
        let emission = setup.terms.emission(&setup.scene, &weights);
        let gpu_error = |e: GpuError| anyhow!(e).context(format!("rendering on {} failed", ctx.describe()));
        let r = &mut self.renderer;
        let mut frames = Vec::with_capacity(repeat);
        let mut walls = Vec::with_capacity(repeat);
        for _ in 0..repeat {
            let t = Instant::now();
            r.render(ctx, &setup.view, &emission, None).map_err(gpu_error)?;
            r.finish(ctx).map_err(gpu_error)?;
            let wall = t.elapsed();
            walls.push(wall);
            frames.push(match r.timings(ctx).map_err(gpu_error)? {
                Some(g) => FrameTimings {
                    slice: g.slice,
                    inverse_fft: g.inverse_fft,
                    finish: g.finish,
                },
                None => FrameTimings {
                    slice: wall,
                    ..Default::default()
                },
            });
        }
        let mut image = Image::new(setup.geom.width, setup.geom.height);
        r.read_image(ctx, &mut image).map_err(gpu_error)?;
        Ok(Rendered {
            image,
            prep: prep_stages(&pre, self.t_setup),
            frames,
            grid: Some(r.frame_grid()),
            backend: format!(
                "GPU, {}{}; term textures {}",
                ctx.describe(),
                if ctx.is_software() {
                    ", a software rasterizer"
                } else {
                    ""
                },
                match self.format {
                    SpectrumFormat::Complex32 => "rg32float",
                    SpectrumFormat::PackedHalf => "rgba16float (two terms each, hardware trilinear)",
                }
            ),
            gpu_wall: Some(GpuWall {
                frames: walls,
                timestamps: r.has_timings(),
            }),
            cache: pre.cache.clone(),
        })
    }
}

/// The scene's emission without the depth cue, voxel by voxel: `f` for
/// `--shading none`, else `Scene::shade(f, grad_s f)` with the smoothed
/// gradient at each voxel centre. The spatial-domain reference of FVR's
/// term volumes (the ray caster interpolates it and applies the depth cue).
fn emission_volume<'a>(volume: &'a Volume, scene: &Scene, mut progress: impl FnMut(f64)) -> Result<Cow<'a, Volume>> {
    if !scene.model.is_shaded() {
        return Ok(Cow::Borrowed(volume));
    }
    let grad = smoothed_gradient(volume, scene.smoothing, |f| progress(0.8 * f))
        .context("cannot compute the smoothed gradient")?;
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
    Ok(Cow::Owned(v))
}

fn render_raycast(volume: &Volume, setup: &Setup, args: &RenderArgs, repeat: usize) -> Result<Rendered> {
    let caster = RayCaster::new(args.step, args.interp).with_depth_cue(setup.scene.depth_cue);
    let raycast_error = |e: RaycastError| match e {
        RaycastError::BadStep(_) => anyhow!("--step {}: {e}", args.step),
        RaycastError::BadDepthCue(c) => anyhow!("--depth-cue {c}: {e}"),
        other => anyhow!("ray casting failed: {other}"),
    };
    let bar = progress_bar();
    bar.set_message(SHADING_STAGE);
    let t = Instant::now();
    let emission = emission_volume(volume, &setup.scene, |f| set_fraction(&bar, f));
    bar.finish_and_clear();
    let emission = emission?;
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
        cache: crate::cache::Outcome::Off,
    })
}

/// The median of `times` (the lower one for even counts).
fn median(times: &[Duration]) -> Duration {
    let mut v = times.to_vec();
    v.sort();
    v.get((v.len().saturating_sub(1)) / 2).copied().unwrap_or_default()
}

/// The frame whose total time is the median (the lower one for even counts).
fn median_frame(frames: &[FrameTimings]) -> FrameTimings {
    let mut v = frames.to_vec();
    v.sort_by_key(|f| f.total());
    v.get((v.len().saturating_sub(1)) / 2).copied().unwrap_or_default()
}

pub(crate) fn ms(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s >= 10.0 {
        format!("{s:.1} s")
    } else if s >= 1.0 {
        format!("{s:.2} s")
    } else if s >= 1e-3 {
        format!("{:.1} ms", s * 1e3)
    } else {
        format!("{:.0} us", s * 1e6)
    }
}

pub(crate) fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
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
    say!("shading     {}", setup.describe_scene());
    for l in setup.describe_lights() {
        say!("light       {l}");
    }
    match plan {
        Some(p) => {
            let g = p.shape.grid;
            let n = setup.terms.terms().len();
            let names: Vec<String> = setup.terms.terms().iter().map(|t| t.to_string()).collect();
            say!(
                "terms       {}: {} ({} of spectrum each)",
                setup.terms.describe(),
                names.join(", "),
                mib(p.spectrum_bytes() / n as u64)
            );
            say!(
                "plan        kernel {}, oversampling {}, {}, predicted error {:.2e}, spectral memory {}",
                p.kernel.describe(),
                p.sigma,
                p.precision,
                p.predicted_error,
                mib(p.spectrum_bytes())
            );
            say!("spectrum    padded grid {}x{}x{}", g[0], g[1], g[2]);
            say!("band        {}", crate::setup::band_text(p, volume.dims()));
            match &rendered.cache {
                crate::cache::Outcome::Off => {}
                crate::cache::Outcome::Hit { path, bytes, time } => say!(
                    "cache       spectrum read from {} ({} in {})",
                    path.display(),
                    mib(*bytes),
                    ms(*time)
                ),
                crate::cache::Outcome::Stored { path, bytes, time } => say!(
                    "cache       spectrum written to {} ({} in {})",
                    path.display(),
                    mib(*bytes),
                    ms(*time)
                ),
                crate::cache::Outcome::NotStored => say!("cache       spectrum not stored (see the note)"),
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
    let stage_time = |name: &str| stages.iter().find(|(s, _)| *s == name).map(|(_, d)| *d);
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
        if let crate::cache::Outcome::Stored { time, .. } = &rendered.cache {
            line += &format!(", spectral cache write {}", ms(*time));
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
                    ", {frame_label} {} (slice {}, inverse FFT {}, finish {})",
                    ms(med.total()),
                    ms(med.slice),
                    ms(med.inverse_fft),
                    ms(med.finish)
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
