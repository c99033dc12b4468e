//! `fvr render`: load, plan, preprocess, render, save, and report.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use fvr_core::geometry::GeometryError;
use fvr_core::io::{save_image, BitDepth, ImageFormat, SaveOptions, SavedImage};
use fvr_core::plan::{PlanError, PlanRequest, RenderPlan};
use fvr_core::raycast::RayCaster;
use fvr_core::renderer::{FrameGrid, FrameTimings, Renderer, TermWeight};
use fvr_core::spectrum::{SpectralVolume, Stage};
use fvr_core::{DVec3, Image, ImageGeometry, Real, View, Volume};
use indicatif::{ProgressBar, ProgressStyle};

use crate::source::{fmt_spacing, Source};
use crate::{say, Method, RenderArgs};

/// Rays travel this way by default: from the front-left-above of the head, downwards.
pub const DEFAULT_VIEW: [f64; 3] = [0.5, -1.0, -0.45];

/// What a frame loop produced.
struct Rendered {
    image: Image,
    /// Per-method stages before the first frame (preprocess, setup, ...).
    prep: Vec<(&'static str, Duration)>,
    /// One entry per frame: its stages (the ray caster's frame is one stage).
    frames: Vec<FrameTimings>,
    /// The FVR frame grid.
    grid: Option<FrameGrid>,
}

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
    let png_only = args.window.is_some() || args.bit_depth != BitDepth::Eight || args.gamma != 1.0;
    if png_only && format != ImageFormat::Png {
        note("--window, --bit-depth and --gamma apply to PNG output only; the values are written exactly");
    }
    let view = make_view(args)?;
    let source = Source::resolve(args)?;
    let geom = make_geometry(args, source.bounding_radius())?;

    let mut stages: Vec<(&'static str, Duration)> = Vec::new();
    let plan = match args.method {
        Method::Fvr => {
            if args.step != 0.5 || args.interp != Default::default() {
                note("--step and --interp apply to --method raycast only");
            }
            let t = Instant::now();
            let plan = make_plan(args, source.dims())?;
            stages.push(("plan", t.elapsed()));
            Some(plan)
        }
        Method::Raycast => {
            if args.kernel.is_some()
                || args.oversampling.is_some()
                || args.tolerance.is_some()
                || args.precision.is_some()
            {
                note("--kernel, --oversampling, --tolerance and --precision apply to --method fvr only");
            }
            None
        }
    };

    let t = Instant::now();
    let (volume, warnings) = source.load()?;
    stages.insert(0, ("load", t.elapsed()));
    for w in &warnings {
        note(w);
    }

    let repeat = args.repeat as usize;
    let rendered = match &plan {
        Some(plan) => match plan.precision {
            fvr_core::plan::Precision::F32 => render_fvr::<f32>(&volume, plan, &view, geom, repeat)?,
            fvr_core::plan::Precision::F64 => render_fvr::<f64>(&volume, plan, &view, geom, repeat)?,
        },
        None => render_raycast(&volume, args, &view, geom, repeat)?,
    };
    stages.extend(rendered.prep.iter().copied());

    let save_opts = SaveOptions {
        window: args.window,
        gamma: args.gamma,
        bit_depth: args.bit_depth,
        ..SaveOptions::default()
    };
    let t = Instant::now();
    let saved = save_image(&rendered.image, &args.out, &save_opts).context("cannot write --out")?;
    let t_save = t.elapsed();

    report(
        args,
        &source,
        &volume,
        &view,
        geom,
        plan.as_ref(),
        &rendered,
        &stages,
        t_save,
        &saved,
        t_start.elapsed(),
    );
    Ok(())
}

/// A note on stderr.
fn note(msg: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "fvr: note: {msg}");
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

fn fmt_vec(v: [f64; 3]) -> String {
    format!("{},{},{}", v[0], v[1], v[2])
}

fn make_view(args: &RenderArgs) -> Result<View> {
    let dir = DVec3::from_array(args.view.unwrap_or(DEFAULT_VIEW));
    let view_flag = || match args.view {
        Some(v) => format!("--view {}", fmt_vec(v)),
        None => "the default view".to_string(),
    };
    let result = match (args.view, args.up) {
        (None, None) => View::new(dir, DVec3::Z),
        (_, Some(up)) => View::new(dir, DVec3::from_array(up)),
        (Some(_), None) => View::looking(dir),
    };
    result.map_err(|e| match e {
        GeometryError::BadDirection(_) => anyhow!("{}: {e}", view_flag()),
        GeometryError::BadUp { .. } => match args.up {
            Some(up) => anyhow!("--up {}: {e}", fmt_vec(up)),
            None => anyhow!("{}: {e}", view_flag()),
        },
        other => anyhow!("{}: {other}", view_flag()),
    })
}

fn make_geometry(args: &RenderArgs, radius: f64) -> Result<ImageGeometry> {
    let (w, h) = args.size;
    let r = match args.pixel_size {
        Some(p) => ImageGeometry::new(w, h, p),
        None => ImageGeometry::covering(w, h, radius),
    };
    r.map_err(|e| match e {
        GeometryError::BadPixelSize(_) if args.pixel_size.is_some() => {
            anyhow!("--pixel-size {}: {e}", args.pixel_size.unwrap_or_default())
        }
        GeometryError::BadPixelSize(_) => anyhow!("the volume's extent gives no usable pixel size: {e}"),
        _ => anyhow!("--size {w}x{h}: {e}"),
    })
}

fn make_plan(args: &RenderArgs, dims: [usize; 3]) -> Result<RenderPlan> {
    let req = PlanRequest {
        kernel: args.kernel,
        oversampling: args.oversampling,
        tolerance: args.tolerance,
        precision: args.precision,
        memory_limit: args.memory_limit.saturating_mul(1 << 20),
    };
    RenderPlan::choose(dims, 1, &req).map_err(|e| {
        let flag = match &e {
            PlanError::BadTolerance(t) => format!("--tolerance {t}"),
            PlanError::Unreachable { tolerance, .. } => format!("--tolerance {tolerance:e}"),
            PlanError::BadOversampling(s) => format!("--oversampling {s}"),
            PlanError::TooLarge { .. } => format!("--memory-limit {}", args.memory_limit),
            PlanError::BadPrecision(p) => format!("--precision {p}"),
        };
        anyhow!("{flag}: {e}")
    })
}

/// A progress bar on stderr for preprocessing (hidden when stderr is not a terminal).
fn progress_bar() -> ProgressBar {
    let bar = ProgressBar::new(1000);
    let style = ProgressStyle::with_template("preprocessing {bar:40} {percent:>3}% {msg} ({elapsed})")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar
}

fn stage_name(s: Stage) -> &'static str {
    match s {
        Stage::RowsX => "FFT along x",
        Stage::ColumnsY => "FFT along y",
        Stage::ColumnsZ => "FFT along z",
        Stage::Layout => "layout",
    }
}

/// Preprocess, set up and render `repeat` frames in precision `T`.
fn render_fvr<T: Real>(
    volume: &Volume,
    plan: &RenderPlan,
    view: &View,
    geom: ImageGeometry,
    repeat: usize,
) -> Result<Rendered> {
    let t = Instant::now();
    let bar = progress_bar();
    let spectrum = SpectralVolume::<T>::build(&[volume], plan.kernel, plan.sigma, |p| {
        bar.set_position((p.fraction.clamp(0.0, 1.0) * 1000.0) as u64);
        bar.set_message(stage_name(p.stage));
    });
    bar.finish_and_clear();
    let spectrum = spectrum.context("preprocessing failed")?;
    let t_pre = t.elapsed();

    let t = Instant::now();
    let mut renderer = Renderer::new(Arc::new(spectrum), geom);
    let mut image = renderer.new_image();
    let t_setup = t.elapsed();
    let weights = [TermWeight::constant(1.0)];
    let mut frames = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        frames.push(
            renderer
                .render(view, &weights, &mut image)
                .context("rendering failed")?,
        );
    }
    Ok(Rendered {
        image,
        prep: vec![("preprocess", t_pre), ("renderer setup", t_setup)],
        frames,
        grid: Some(renderer.frame_grid()),
    })
}

fn render_raycast(
    volume: &Volume,
    args: &RenderArgs,
    view: &View,
    geom: ImageGeometry,
    repeat: usize,
) -> Result<Rendered> {
    let caster = RayCaster::new(args.step, args.interp);
    let t = Instant::now();
    let prepared = caster.prepare(volume);
    let t_prep = t.elapsed();
    let mut image = Image::new(geom.width, geom.height);
    let mut frames = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        let t = Instant::now();
        caster
            .render_prepared(&prepared, view, &geom, &mut image)
            .map_err(|e| anyhow!("--step {}: {e}", args.step))?;
        // The ray caster's frame is one stage; only the total is reported.
        frames.push(FrameTimings {
            slice: t.elapsed(),
            ..Default::default()
        });
    }
    Ok(Rendered {
        image,
        prep: vec![("raycast setup", t_prep)],
        frames,
        grid: None,
    })
}

/// The frame whose total time is the median (the lower one for even counts).
fn median_frame(frames: &[FrameTimings]) -> FrameTimings {
    let mut v = frames.to_vec();
    v.sort_by_key(|f| f.total());
    v.get((v.len().saturating_sub(1)) / 2).copied().unwrap_or_default()
}

fn ms(d: Duration) -> String {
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

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
}

#[allow(clippy::too_many_arguments)]
fn report(
    args: &RenderArgs,
    source: &Source,
    volume: &Volume,
    view: &View,
    geom: ImageGeometry,
    plan: Option<&RenderPlan>,
    rendered: &Rendered,
    stages: &[(&'static str, Duration)],
    t_save: Duration,
    saved: &SavedImage,
    total: Duration,
) {
    let [nx, ny, nz] = volume.dims();
    let (vlo, vhi) = volume.value_range();
    let d = view.direction();
    let u = view.up();
    say!("input       {}", source.describe());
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
        if args.pixel_size.is_none() {
            " (the bounding sphere fits the image)"
        } else {
            ""
        }
    );
    match plan {
        Some(p) => {
            let g = p.shape.grid;
            say!(
                "plan        kernel {}, oversampling {}, {}, predicted error {:.2e}, spectral memory {}",
                p.kernel.describe(),
                p.sigma,
                p.precision,
                p.predicted_error,
                mib(p.spectrum_bytes())
            );
            say!("spectrum    padded grid {}x{}x{}", g[0], g[1], g[2]);
            if let Some(fg) = rendered.grid {
                say!("frame grid  {}x{} inverse FFT", fg.mu, fg.mv);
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
            "method      ray casting, {} interpolation, step {} voxels",
            args.interp,
            args.step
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
    let frame_label = if n > 1 {
        format!("frame (median of {n})")
    } else {
        "frame".into()
    };
    if plan.is_some() {
        if let Some(t) = stage_time("preprocess") {
            line += &format!(", preprocess {}", ms(t));
        }
        line += &format!(
            ", {frame_label} {} (slice {}, inverse FFT {}, finish {})",
            ms(med.total()),
            ms(med.slice),
            ms(med.inverse_fft),
            ms(med.finish)
        );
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
        let totals: Vec<Duration> = rendered.frames.iter().map(FrameTimings::total).collect();
        let min = totals.iter().min().copied().unwrap_or_default();
        let max = totals.iter().max().copied().unwrap_or_default();
        if plan.is_some() {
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
            let fps = 1.0 / med.total().as_secs_f64().max(1e-9);
            say!("{:<30} {:>12}", "  frames per second", format!("{fps:.1}"));
        }
        say!("{:<30} {:>12}", "save", ms(t_save));
        say!("{:<30} {:>12}", "total", ms(total));
    }
}
