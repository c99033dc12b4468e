//! `fvr bench`: speed against error on this machine, in one process, on
//! the same volumes and views.
//!
//! 1. The paper's frame-rate table (nested spheres 128^3, the bundled head
//!    resampled to 256^3 as the paper's brain): every model without and
//!    with the depth cue, next to the paper's Pentium 4 figures.
//! 2. Speed against error: every kernel and oversampling factor, the frame
//!    time and the error against the exact band-limited slice (direct DFT,
//!    f64, small volume) and against the closed-form projection of the
//!    Gaussian blobs the volume was sampled from; the ray caster as its own
//!    point; the Pareto front marked (and drawn with `--plot`).
//! 3. Scaling with N: preprocessing and frame time of FVR and the ray
//!    caster, their fitted exponents and the ratio.
//! 4. Memory: spectral bytes and peak resident memory per shading model.
//! 5. The image band: the whole spectrum against the band the image shows.
//! 6. Batches of views: one by one on one thread against one batch.
//! 7. The GPU frame: the GPU's frame and passes against the CPU frame of
//!    the same spectrum, and how far apart the two images are (`src/bench/gpu.rs`).
//!
//! [`BenchConfig::sections`] picks sections (`fvr bench --section gpu`).
//!
//! Times are medians of timed frames after one warm-up frame, wall clock,
//! with rayon's threads (all cores unless `RAYON_NUM_THREADS` says
//! otherwise). The JSON file writes every figure with its unit and the machine.
//! [`run`] does it all for a [`BenchConfig`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fvr_core::image::relative_rmse;
use fvr_core::io::LoadOptions;
use fvr_core::kernel::{Kernel, KernelChoice};
use fvr_core::phantom::{Phantom, PhantomKind};
use fvr_core::pipeline::{Fvr, Prepared};
use fvr_core::plan::{Crop, Precision};
use fvr_core::raycast::{Interpolation, RayCaster};
use fvr_core::shading::{Scene, ShadingModel, TermSet};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};
use serde_json::{json, Value};

use crate::common::{median, prepare_progress, progress_bar, set_fraction, write_atomic, Machine};
use crate::paper::{DEPTH_CUE, KERNEL, PAPER_FPS, SIGMA};
use crate::source::Source;
use crate::{Context as _, Error, Log, Result};

mod gpu;

/// A section of the report (section 4, memory, comes with section 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Section {
    /// 1 and 4: the paper's frame-rate table, and memory per shading model.
    Paper,
    /// 2: speed against error.
    Tradeoff,
    /// 3: scaling with N against the ray caster.
    Scaling,
    /// 5: the image band.
    Band,
    /// 6: batches of views.
    Batch,
    /// 7: the GPU frame against the CPU frame.
    Gpu,
}

impl Section {
    /// Every section, in the report's order.
    pub const ALL: [Section; 6] = [
        Section::Paper,
        Section::Tradeoff,
        Section::Scaling,
        Section::Band,
        Section::Batch,
        Section::Gpu,
    ];

    /// The section's name (`paper`, `tradeoff`, `scaling`, `band`, `batch`, `gpu`).
    pub fn name(self) -> &'static str {
        match self {
            Section::Paper => "paper",
            Section::Tradeoff => "tradeoff",
            Section::Scaling => "scaling",
            Section::Band => "band",
            Section::Batch => "batch",
            Section::Gpu => "gpu",
        }
    }
}

impl std::fmt::Display for Section {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Section {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Section::ALL
            .into_iter()
            .find(|x| x.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                let names: Vec<&str> = Section::ALL.iter().map(|x| x.name()).collect();
                Error::Invalid(format!("unknown section '{s}': expected one of {}", names.join(", ")))
            })
    }
}

/// What [`run`] measures and where it writes the figures besides the report.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BenchConfig {
    /// The sections to measure, in the report's order whatever the order
    /// here; empty: every one.
    pub sections: Vec<Section>,
    /// Smaller sizes and fewer frames: under a minute on 2 cores (the
    /// brain stand-in at 128^3, scaling up to 256^3, 3 timed frames).
    pub quick: bool,
    /// Write every figure, with units and the machine, to this JSON file
    /// (the name ends in `.json`).
    pub json: Option<PathBuf>,
    /// Draw frame time against error (log-log, the Pareto front marked) to
    /// this PNG (the name ends in `.png`).
    pub plot: Option<PathBuf>,
    /// The brain of the paper's table [default: the bundled head],
    /// resampled to 256^3 (128^3 when `quick`).
    pub brain: Option<PathBuf>,
    /// Also write the peer-comparison cases (blobs and Shepp-Logan 256^3 ->
    /// 256^2, oblique view: volume, closed-form reference, fvr's figures)
    /// into this directory for `benches/peers/peers.py`.
    pub peers_case: Option<PathBuf>,
}

/// The oblique view every section renders (as `fvr render`'s default).
fn bench_view() -> View {
    fvr_core::defaults::view()
}

/// Sizes and frame counts of one run.
struct Sizes {
    frames: usize,
    brain: usize,
    spheres: usize,
    /// Speed-against-error: timing volume side (image twice that) and the
    /// small volume of the exact-slice error (image twice that).
    tradeoff: usize,
    exact: usize,
    scaling: Vec<usize>,
    /// Volume sides of the image-band section (the image is half the side).
    band: Vec<usize>,
    /// Volume side (and image side) and view count of the batch section.
    batch: usize,
    batch_views: usize,
}

impl Sizes {
    fn new(quick: bool) -> Self {
        if quick {
            Self {
                frames: 15,
                brain: 128,
                spheres: 128,
                tradeoff: 64,
                exact: 20,
                scaling: vec![64, 128, 256],
                band: vec![128],
                batch: 128,
                batch_views: 64,
            }
        } else {
            Self {
                frames: 31,
                brain: 256,
                spheres: 128,
                tradeoff: 256,
                exact: 32,
                scaling: vec![64, 128, 256, 512],
                band: vec![256, 512],
                batch: 256,
                batch_views: 256,
            }
        }
    }
}

/// One warm-up call, then the median of `frames` timed calls.
fn time_median(frames: usize, mut f: impl FnMut() -> Result<()>) -> Result<Duration> {
    f()?;
    let mut times = Vec::with_capacity(frames);
    for _ in 0..frames.max(1) {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed());
    }
    Ok(median(&times))
}

/// The median frame time of the density alone (weight 1) from `spectrum`
/// at `geom`, and the last frame.
fn time_plain(prepared: &Prepared, geom: ImageGeometry, view: &View, frames: usize) -> Result<(Duration, Image)> {
    let mut renderer = prepared.renderer(geom).context("cannot build the renderer")?;
    let mut image = renderer.new_image();
    let frame = time_median(frames, || {
        renderer
            .render_into(view, &mut image)
            .map(|_| ())
            .context("rendering failed")
    })?;
    Ok((frame, image))
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Peak resident memory of this process (`VmHWM`), bytes.
fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Resets the peak resident memory to the current one (Linux `clear_refs`
/// 5), so a peak can be measured per stage; whether it could.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The machine: CPU model, logical cores, rayon threads, GPU adapter.
fn machine() -> Value {
    let m = Machine::here();
    let adapter = fvr_gpu::GpuContext::new(&fvr_gpu::GpuOptions::default())
        .map(|c| c.describe())
        .unwrap_or_else(|e| format!("none ({e})"));
    json!({
        "cpu": m.cpu,
        "logical_cores": m.logical_cores,
        "rayon_threads": m.rayon_threads,
        "simd": m.simd.name(),
        "gpu_adapter": adapter,
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
    })
}

/// `fvr` with a fixed kernel and oversampling in f32, without a memory
/// limit (the benchmark's configurations, whatever the default plan).
fn fixed(fvr: Fvr<'_>, kernel: KernelChoice, sigma: f64) -> Fvr<'_> {
    fvr.kernel(kernel)
        .oversampling(sigma)
        .precision(Precision::F32)
        .memory_limit(u64::MAX)
}

/// Plain FVR of `volume` prepared with `kernel` at `sigma` (f32, the whole band).
fn plain(volume: &Volume, kernel: KernelChoice, sigma: f64) -> Result<Prepared> {
    fixed(Fvr::new(volume), kernel, sigma)
        .prepare(|_| {})
        .context("cannot build the spectrum")
}

/// The seeded Gaussian-blob phantom on an n^3 grid of unit spacing (the
/// criterion benches' volume).
fn blobs(n: usize) -> (Phantom, Volume) {
    let h = n as f64 / 2.0;
    let p = Phantom::blobs([h, h, h], 12, 2002);
    let v = p.sample([n, n, n], [1.0; 3], 1);
    (p, v)
}

/// Relative RMSE and RMSE over the peak of `a` against `reference`.
fn errors(a: &[f32], reference: &[f32]) -> (f64, f64) {
    let n = reference.len().max(1) as f64;
    let sq: f64 = a
        .iter()
        .zip(reference)
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum();
    let peak = reference.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
    (
        relative_rmse(a, reference),
        (sq / n).sqrt() / peak.max(f64::MIN_POSITIVE),
    )
}

// ---------------------------------------------------------------------------
// 1. The paper's table

struct PaperRow {
    dataset: &'static str,
    dims: [usize; 3],
    image: usize,
    model: ShadingModel,
    cue: f64,
    terms: usize,
    frame: Duration,
    paper_fps: f64,
}

struct MemoryRow {
    dataset: &'static str,
    model: ShadingModel,
    terms: usize,
    spectrum_bytes: u64,
    peak_rss: Option<u64>,
    preprocess: Duration,
}

/// The scene of the paper's rows: its light from the upper left of the view.
fn paper_scene(model: ShadingModel, cue: f64, spacing: [f64; 3]) -> Scene {
    let view = bench_view();
    Scene {
        model,
        ambient: fvr_core::defaults::AMBIENT,
        diffuse: fvr_core::defaults::DIFFUSE,
        smoothing: spacing[0].min(spacing[1]).min(spacing[2]),
        lights: vec![fvr_core::defaults::light(&view)],
        environment: None,
        depth_cue: cue,
        noise_floor: 0.0,
    }
}

fn paper_table(sizes: &Sizes, brain: &Source, rows: &mut Vec<PaperRow>, memory: &mut Vec<MemoryRow>) -> Result<()> {
    let (_, spheres) = fvr_core::phantom::build(PhantomKind::Spheres, [sizes.spheres; 3], [1.0; 3]);
    let (head, _warnings) = brain.load()?;
    let brain = head
        .resampled([sizes.brain; 3])
        .context("cannot resample the brain volume")?;
    let view = bench_view();
    for (name, volume, paper_index) in [("spheres", &spheres, 0), ("brain", &brain, 1)] {
        // An N^3 volume to an N^2 image: the paper gives no image size.
        let side = volume.dims()[0];
        let geom = ImageGeometry::covering(side, side, volume.bounding_radius()).context("image geometry")?;
        for row in PAPER_FPS {
            let (model, paper) = (row.model, if paper_index == 0 { row.spheres } else { row.brain });
            // Prepared with the cued frames' depth cue (the plan's error budget).
            let base = paper_scene(model, DEPTH_CUE, volume.spacing());
            let terms = TermSet::plan(&base, false).context("cannot plan the shading terms")?;
            let bar = progress_bar(&format!("{name} {model}"));
            reset_peak_rss();
            let t = Instant::now();
            let prepared = fixed(Fvr::new(volume).scene(base), KERNEL, SIGMA)
                .prepare(prepare_progress(&bar))
                .context("cannot build the spectrum")?;
            let preprocess = t.elapsed();
            bar.finish_and_clear();
            memory.push(MemoryRow {
                dataset: name,
                model,
                terms: terms.terms().len(),
                spectrum_bytes: prepared.spectrum().bytes(),
                peak_rss: peak_rss(),
                preprocess,
            });
            let mut renderer = prepared.renderer(geom).context("cannot build the renderer")?;
            let mut image = renderer.new_image();
            for (i, cue) in [0.0, DEPTH_CUE].into_iter().enumerate() {
                renderer
                    .set_scene(paper_scene(model, cue, volume.spacing()))
                    .context("cannot weight the terms")?;
                let frame = time_median(sizes.frames, || {
                    renderer
                        .render_into(&view, &mut image)
                        .map(|_| ())
                        .context("rendering failed")
                })?;
                rows.push(PaperRow {
                    dataset: name,
                    dims: volume.dims(),
                    image: side,
                    model,
                    cue,
                    terms: terms.terms().len(),
                    frame,
                    paper_fps: paper[i],
                });
            }
        }
    }
    Ok(())
}

fn model_name(m: ShadingModel) -> String {
    match m {
        ShadingModel::None => "none".into(),
        ShadingModel::Hemispherical => "hemispherical".into(),
        ShadingModel::Gchs => "GCHS".into(),
        ShadingModel::Sh { order } => format!("SH order {order}"),
        ShadingModel::Diffuse => "diffuse (exact)".into(),
    }
}

fn paper_markdown(rows: &[PaperRow]) -> String {
    let mut s = String::from(
        "| dataset | image | shading | depth cue | term volumes | paper fps (Pentium 4) | ours fps | ours / paper |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let fps = 1.0 / r.frame.as_secs_f64().max(1e-9);
        let [nx, ny, nz] = r.dims;
        let _ = writeln!(
            s,
            "| {} {nx}x{ny}x{nz} | {}^2 | {} | {} | {} | {} | {:.1} | {:.1}x |",
            r.dataset,
            r.image,
            model_name(r.model),
            if r.cue > 0.0 { format!("{}", r.cue) } else { "no".into() },
            r.terms,
            r.paper_fps,
            fps,
            fps / r.paper_fps
        );
    }
    s
}

// ---------------------------------------------------------------------------
// 2. Speed against error

struct TradeoffPoint {
    name: String,
    kernel: Option<Kernel>,
    sigma: Option<f64>,
    frame: Duration,
    /// Against the exact band-limited slice of the small volume.
    exact_error: Option<f64>,
    /// Against the closed-form projection (relative RMSE, RMSE over peak).
    closed_form: (f64, f64),
    predicted: Option<f64>,
    pareto: bool,
}

const KERNELS: [KernelChoice; 6] = [
    KernelChoice::Nearest,
    KernelChoice::Trilinear,
    KernelChoice::KeysCubic,
    KernelChoice::ExpSemicircle(4),
    KernelChoice::ExpSemicircle(6),
    KernelChoice::ExpSemicircle(8),
];

const SIGMAS: [f64; 3] = [1.25, 1.5, 2.0];

fn tradeoff(sizes: &Sizes) -> Result<Vec<TradeoffPoint>> {
    let view = bench_view();
    // The exact reference: a small volume, the windowed projection by direct sums in f64.
    let (_, small) = blobs(sizes.exact);
    let small_geom =
        ImageGeometry::covering(2 * sizes.exact, 2 * sizes.exact, small.bounding_radius()).context("image geometry")?;
    let bar = progress_bar("exact slice (direct DFT, f64)");
    let exact = fvr_core::reference::windowed_projection(&small, &view, &small_geom, 0.0);
    bar.finish_and_clear();

    let n = sizes.tradeoff;
    let (phantom, volume) = blobs(n);
    let geom = ImageGeometry::covering(2 * n, 2 * n, volume.bounding_radius()).context("image geometry")?;
    let closed = phantom.project(&view, &geom);
    let mut points = Vec::new();
    let configs: Vec<(KernelChoice, f64)> = KERNELS
        .iter()
        .flat_map(|&k| SIGMAS.iter().map(move |&s| (k, s)))
        .collect();
    let bar = progress_bar("speed against error");
    for (i, &(choice, sigma)) in configs.iter().enumerate() {
        set_fraction(&bar, i as f64 / configs.len() as f64);
        let kernel = choice.at(sigma);
        bar.set_message(format!("{} sigma {sigma}", kernel.describe()));
        // Error of the interpolation alone, on the small volume.
        let img_small = plain(&small, choice, sigma)?
            .renderer(small_geom)
            .context("cannot build the renderer")?
            .render(&view)
            .context("rendering failed")?;
        let exact_error = relative_rmse(img_small.data(), exact.data());
        // Time and closed-form error at the benchmark size.
        let (frame, image) = time_plain(&plain(&volume, choice, sigma)?, geom, &view, sizes.frames)?;
        points.push(TradeoffPoint {
            name: format!("FVR {} sigma {sigma}", kernel.describe()),
            kernel: Some(kernel),
            sigma: Some(sigma),
            frame,
            exact_error: Some(exact_error),
            closed_form: errors(image.data(), closed.data()),
            predicted: Some(kernel.predicted_error(sigma)),
            pareto: false,
        });
    }
    bar.set_message("ray caster");
    let caster = RayCaster::new(0.5, Interpolation::Trilinear);
    let prepared = caster.prepare(&volume);
    let mut image = Image::new(geom.width, geom.height);
    let frame = time_median(sizes.frames.min(3), || {
        caster
            .render_prepared(&prepared, &view, &geom, &mut image)
            .context("ray casting failed")
    })?;
    bar.finish_and_clear();
    points.push(TradeoffPoint {
        name: "ray caster (trilinear, step 0.5 voxel)".into(),
        kernel: None,
        sigma: None,
        frame,
        exact_error: None,
        closed_form: errors(image.data(), closed.data()),
        predicted: Some(trilinear_bias(&closed, geom.pixel_size)),
        pareto: false,
    });
    mark_pareto(&mut points);
    Ok(points)
}

/// Marks the points no other point beats in both frame time and
/// closed-form error (ties in both count as not beaten).
fn mark_pareto(points: &mut [TradeoffPoint]) {
    let key: Vec<(f64, f64)> = points.iter().map(|p| (ms(p.frame), p.closed_form.0)).collect();
    for (i, p) in points.iter_mut().enumerate() {
        let (t, e) = key[i];
        p.pareto = !key.iter().any(|&(t2, e2)| t2 <= t && e2 <= e && (t2 < t || e2 < e));
    }
}

/// The ray caster's predicted error against the closed form, relative RMSE.
/// Linear interpolation between samples a voxel apart overshoots a smooth
/// `f` by `f'' t (1 - t) / 2`, `1/12 f''` on average over a cell; along an
/// oblique ray the sample offsets are equidistributed, so the trilinear
/// interpolant's line integral is the projection plus `1/12` of the
/// integral of the Laplacian, whose along-ray part integrates to zero: the
/// image's bias is `Delta_2 p / 12` (unit spacing), evaluated here by the
/// five-point Laplacian of the closed-form image.
fn trilinear_bias(closed: &Image, pixel: f64) -> f64 {
    let (w, h) = (closed.width(), closed.height());
    let p = |c: usize, r: usize| f64::from(closed.data()[r * w + c]);
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for r in 1..h.saturating_sub(1) {
        for c in 1..w.saturating_sub(1) {
            let lap = (p(c - 1, r) + p(c + 1, r) + p(c, r - 1) + p(c, r + 1) - 4.0 * p(c, r)) / (pixel * pixel);
            num += (lap / 12.0).powi(2);
            den += p(c, r).powi(2);
        }
    }
    (num / den.max(f64::MIN_POSITIVE)).sqrt()
}

fn tradeoff_markdown(points: &[TradeoffPoint], n: usize, exact: usize) -> String {
    let mut s = format!(
        "Frame time at {n}^3 -> {}^2; error against the exact band-limited slice ({exact}^3 -> {}^2, direct DFT in f64) and against the closed-form projection of the Gaussian blobs ({n}^3); * = on the Pareto front (time, closed-form error).\n\n\
         | configuration | frame (ms) | vs exact slice (rel. RMSE) | predicted | vs closed form (rel. RMSE) | vs closed form (RMSE / peak) | front |\n|---|---|---|---|---|---|---|\n",
        2 * n,
        2 * exact
    );
    for p in points {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |e| format!("{e:.2e}"));
        let _ = writeln!(
            s,
            "| {} | {:.2} | {} | {} | {:.2e} | {:.2e} | {} |",
            p.name,
            ms(p.frame),
            opt(p.exact_error),
            opt(p.predicted),
            p.closed_form.0,
            p.closed_form.1,
            if p.pareto { "*" } else { "" }
        );
    }
    s
}

/// Frame time against closed-form error, log-log, the front joined.
fn plot(points: &[TradeoffPoint], path: &Path, title: &str) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| Error::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    if !register_font() {
        return Err(err(&"cannot register the plot's font"));
    }
    let (mut t_lo, mut t_hi, mut e_lo, mut e_hi) = (f64::MAX, 0.0f64, f64::MAX, 0.0f64);
    for p in points {
        let (t, e) = (ms(p.frame), p.closed_form.0);
        t_lo = t_lo.min(t);
        t_hi = t_hi.max(t);
        e_lo = e_lo.min(e);
        e_hi = e_hi.max(e);
    }
    let (t_lo, t_hi) = (t_lo * 0.7, t_hi * 1.4);
    let (e_lo, e_hi) = (e_lo * 0.5, e_hi * 2.0);
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .margin_right(90)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((e_lo..e_hi).log_scale(), (t_lo..t_hi).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("relative RMSE against the closed-form projection")
        .y_desc("frame time (ms)")
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v}"))
        .draw()
        .map_err(|e| err(&e))?;
    let mut front: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.pareto)
        .map(|p| (p.closed_form.0, ms(p.frame)))
        .collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart
        .draw_series(LineSeries::new(front, BLACK.stroke_width(1)))
        .map_err(|e| err(&e))?
        .label("Pareto front");
    let colour = |p: &TradeoffPoint| match p.kernel {
        None => RGBColor(200, 30, 30),
        Some(Kernel::Nearest) => RGBColor(150, 150, 150),
        Some(Kernel::Trilinear) => RGBColor(30, 90, 200),
        Some(Kernel::KeysCubic) => RGBColor(30, 160, 80),
        Some(_) => RGBColor(230, 140, 20),
    };
    for p in points {
        let c = colour(p);
        let at = (p.closed_form.0, ms(p.frame));
        let label = match (p.kernel, p.sigma) {
            (Some(k), Some(s)) => format!("{}, σ {s}", k.choice()),
            _ => "ray caster".to_string(),
        };
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(at)
                    + Circle::new((0, 0), if p.pareto { 6 } else { 4 }, c.filled())
                    + Text::new(label, (7, -7), ("sans-serif", 12)),
            ))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// plotters draws text with a font registered at run time: egui's bundled
/// Ubuntu Light (no system fonts needed). Whether it is registered.
fn register_font() -> bool {
    use plotters::style::{register_font, FontStyle};
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ONCE.get_or_init(|| register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok())
}

// ---------------------------------------------------------------------------
// 3. Scaling

struct ScalingRow {
    n: usize,
    preprocess: Duration,
    frame: Duration,
    raycast_prepare: Duration,
    raycast: Duration,
}

fn scaling(sizes: &Sizes) -> Result<Vec<ScalingRow>> {
    let view = bench_view();
    let mut rows = Vec::new();
    for &n in &sizes.scaling {
        let bar = progress_bar(&format!("scaling {n}^3"));
        let (_, volume) = blobs(n);
        let geom = ImageGeometry::covering(2 * n, 2 * n, volume.bounding_radius()).context("image geometry")?;
        let t = Instant::now();
        let prepared = fixed(Fvr::new(&volume), KernelChoice::Trilinear, 2.0)
            .prepare(prepare_progress(&bar))
            .context("cannot build the spectrum")?;
        let preprocess = t.elapsed();
        let (frame, mut image) = time_plain(&prepared, geom, &view, sizes.frames)?;
        drop(prepared);
        bar.set_message("ray caster");
        let caster = RayCaster::new(0.5, Interpolation::Trilinear);
        let t = Instant::now();
        let prepared = caster.prepare(&volume);
        let raycast_prepare = t.elapsed();
        let frames = if n >= 512 { 1 } else { sizes.frames.min(3) };
        let raycast = time_median(frames, || {
            caster
                .render_prepared(&prepared, &view, &geom, &mut image)
                .context("ray casting failed")
        })?;
        bar.finish_and_clear();
        rows.push(ScalingRow {
            n,
            preprocess,
            frame,
            raycast_prepare,
            raycast,
        });
    }
    Ok(rows)
}

/// Least-squares slope of `ln y` against `ln x`.
fn exponent(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x.ln(), b + y.ln()));
    let (mx, my) = (sx / n, sy / n);
    let (num, den) = points.iter().fold((0.0, 0.0), |(a, b), &(x, y)| {
        let dx = x.ln() - mx;
        (a + dx * (y.ln() - my), b + dx * dx)
    });
    if den > 0.0 {
        num / den
    } else {
        f64::NAN
    }
}

struct Exponents {
    fvr_frame: f64,
    n2logn: f64,
    raycast: f64,
    preprocess: f64,
}

fn exponents(rows: &[ScalingRow]) -> Exponents {
    let fit = |f: &dyn Fn(&ScalingRow) -> f64| exponent(&rows.iter().map(|r| (r.n as f64, f(r))).collect::<Vec<_>>());
    Exponents {
        fvr_frame: fit(&|r| r.frame.as_secs_f64()),
        n2logn: fit(&|r| (r.n as f64).powi(2) * (r.n as f64).ln()),
        raycast: fit(&|r| r.raycast.as_secs_f64()),
        preprocess: fit(&|r| r.preprocess.as_secs_f64()),
    }
}

fn scaling_markdown(rows: &[ScalingRow], e: &Exponents) -> String {
    let mut s = String::from(
        "Blobs N^3 -> (2N)^2, FVR trilinear sigma 2 (f32) against the ray caster (trilinear, step 0.5 voxel), same view.\n\n\
         | N | FVR preprocessing | FVR frame (ms) | ray caster prepare | ray caster frame (ms) | ray caster / FVR |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {:.2} s | {:.2} | {:.2} s | {:.1} | {:.1}x |",
            r.n,
            r.preprocess.as_secs_f64(),
            ms(r.frame),
            r.raycast_prepare.as_secs_f64(),
            ms(r.raycast),
            r.raycast.as_secs_f64() / r.frame.as_secs_f64().max(1e-12)
        );
    }
    let _ = writeln!(
        s,
        "\nFitted exponents of N: FVR frame {:.2} (N^2 log N over these N: {:.2}), ray caster {:.2} (N^3: 3), FVR preprocessing {:.2} (N^3 log N: about {:.2}).",
        e.fvr_frame,
        e.n2logn,
        e.raycast,
        e.preprocess,
        e.n2logn + 1.0
    );
    s
}

// ---------------------------------------------------------------------------
// 4. Memory

fn memory_markdown(rows: &[MemoryRow]) -> String {
    let mut s = String::from(
        "Trilinear, sigma 2, f32 (the paper's table's spectra); peak resident memory of this process while preprocessing (reset before each).\n\n\
         | dataset | shading | term volumes | spectrum (MiB) | peak resident (MiB) | preprocessing |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {} | {:.2} s |",
            r.dataset,
            model_name(r.model),
            r.terms,
            mib(r.spectrum_bytes),
            r.peak_rss.map_or("-".into(), |b| format!("{:.0}", mib(b))),
            r.preprocess.as_secs_f64()
        );
    }
    s
}

// ---------------------------------------------------------------------------
// 5. The image band

/// One spectrum of the image-band section.
struct BandRow {
    n: usize,
    image: usize,
    cropped: bool,
    band: [usize; 3],
    preprocess: Duration,
    spectrum_bytes: u64,
    peak_rss: Option<u64>,
    frame: Duration,
    /// Relative RMSE against the closed-form projection.
    closed_form: f64,
    /// Relative RMSE of the cropped frame against the whole spectrum's.
    vs_whole: Option<f64>,
}

/// Blobs N^3 -> (N/2)^2 with es4 at sigma 2 (the default plan): the whole
/// spectrum against the band the image shows.
fn band_rows(sizes: &Sizes) -> Result<Vec<BandRow>> {
    let view = bench_view();
    let kernel = KernelChoice::ExpSemicircle(4);
    let mut rows = Vec::new();
    for &n in &sizes.band {
        let (phantom, volume) = blobs(n);
        let image = n / 2;
        let geom = ImageGeometry::covering(image, image, volume.bounding_radius()).context("image geometry")?;
        let exact = phantom.project(&view, &geom);
        let mut whole_image: Option<Image> = None;
        for cropped in [false, true] {
            let bar = progress_bar(&format!(
                "image band {n}^3 -> {image}^2, {}",
                if cropped { "cropped" } else { "whole" }
            ));
            let crop = cropped.then_some(Crop {
                pixel_size: geom.pixel_size,
                spacing: volume.spacing(),
                always: true,
            });
            reset_peak_rss();
            let t = Instant::now();
            let prepared = fixed(Fvr::new(&volume), kernel, 2.0)
                .crop(crop)
                .prepare(prepare_progress(&bar))
                .context("cannot build the spectrum")?;
            let preprocess = t.elapsed();
            let peak = peak_rss();
            let (spectrum_bytes, band) = (prepared.spectrum().bytes(), prepared.plan().shape.band);
            let (frame, img) = time_plain(&prepared, geom, &view, sizes.frames)?;
            drop(prepared);
            bar.finish_and_clear();
            let closed_form = relative_rmse(img.data(), exact.data());
            let vs_whole = whole_image.as_ref().map(|w| relative_rmse(img.data(), w.data()));
            rows.push(BandRow {
                n,
                image,
                cropped,
                band,
                preprocess,
                spectrum_bytes,
                peak_rss: peak,
                frame,
                closed_form,
                vs_whole,
            });
            if !cropped {
                whole_image = Some(img);
            }
        }
    }
    Ok(rows)
}

fn band_markdown(rows: &[BandRow]) -> String {
    let mut s = String::from(
        "Blobs N^3 -> (N/2)^2, es4 at sigma 2, f32, the whole spectrum against the band the image shows \
         (`--band image`, what `--band auto` does when the whole one exceeds the memory limit). Peak resident \
         memory of this process while preprocessing, the volume included.\n\n\
         | N | image | spectrum | band (max \\|q\\|) | preprocessing | spectrum (MiB) | peak resident (MiB) | frame (ms) | vs closed form (rel. RMSE) | vs the whole spectrum's frame |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        let _ = writeln!(
            s,
            "| {} | {}^2 | {} | {} | {:.2} s | {:.1} | {} | {:.2} | {:.2e} | {} |",
            r.n,
            r.image,
            if r.cropped { "image band" } else { "whole" },
            r.band[0],
            r.preprocess.as_secs_f64(),
            mib(r.spectrum_bytes),
            r.peak_rss.map_or("-".into(), |b| format!("{:.0}", mib(b))),
            ms(r.frame),
            r.closed_form,
            r.vs_whole.map_or("-".into(), |e| format!("{e:.1e}")),
        );
    }
    s
}

// ---------------------------------------------------------------------------
// Peer cases

/// Views in a peer case's batch: the batch size DiffDRR's users report
/// needing a large GPU for.
const PEER_BATCH: usize = 8;

/// Writes the cases `benches/peers/peers.py` reads: a 256^3 volume (blobs,
/// Shepp-Logan) -> 256^2 at the oblique view, its closed-form projection,
/// and fvr's frame time and error for a few configurations; and a batch of
/// [`PEER_BATCH`] views over the sphere with their closed-form projections
/// and fvr's `render_many` figures.
fn peer_cases(dir: &Path, frames: usize) -> Result<Vec<Value>> {
    let n = 256;
    let view = bench_view();
    let mut out = Vec::new();
    for (kind, name) in [(PhantomKind::Blobs, "blobs"), (PhantomKind::SheppLogan, "shepp-logan")] {
        let case = dir.join(name);
        std::fs::create_dir_all(&case).map_err(|e| Error::io(&case, "cannot create the directory", e))?;
        let (phantom, volume) = if kind == PhantomKind::Blobs {
            blobs(n)
        } else {
            fvr_core::phantom::build(kind, [n; 3], [1.0; 3])
        };
        let geom = ImageGeometry::covering(256, 256, volume.bounding_radius()).context("image geometry")?;
        let reference = phantom.project(&view, &geom);
        let mut fvr = Vec::new();
        let bar = progress_bar(&format!("peer case {name}"));
        for (choice, sigma) in [
            (KernelChoice::Trilinear, 2.0),
            (KernelChoice::Trilinear, 1.25),
            (KernelChoice::ExpSemicircle(4), 1.25),
            (KernelChoice::ExpSemicircle(4), 2.0),
            (KernelChoice::ExpSemicircle(6), 2.0),
        ] {
            let kernel = choice.at(sigma);
            bar.set_message(kernel.describe());
            let (frame, image) = time_plain(&plain(&volume, choice, sigma)?, geom, &view, frames)?;
            let (rel, over_peak) = errors(image.data(), reference.data());
            fvr.push(json!({
                "name": format!("fvr {} sigma {sigma}", kernel.describe()),
                "frame_ms": ms(frame),
                "rmse_over_peak": over_peak,
                "relative_rmse": rel,
            }));
        }
        // Point samples of the line integrals, as the real-space projectors
        // give: the same view rendered with k x finer pixels (k odd, the
        // fine pixel at most the alias-free one, so nothing is low-passed
        // at the image Nyquist) and every k-th pixel kept, which puts the
        // kept centres on the case's pixel centres.
        let alias_free = fvr_core::renderer::alias_free_pixel_size(&view, volume.spacing());
        let mut k = (geom.pixel_size / alias_free).ceil().max(1.0) as usize;
        if k % 2 == 0 {
            k += 1;
        }
        let fine = ImageGeometry::new(k * geom.width, k * geom.height, geom.pixel_size / k as f64)
            .context("image geometry")?;
        for (choice, sigma) in [(KernelChoice::Trilinear, 2.0), (KernelChoice::ExpSemicircle(4), 2.0)] {
            let kernel = choice.at(sigma);
            bar.set_message(format!("{} point samples", kernel.describe()));
            let mut r = plain(&volume, choice, sigma)?
                .renderer(fine)
                .context("cannot build the renderer")?;
            let mut image = r.new_image();
            let mut points = Image::new(geom.width, geom.height);
            let frame = time_median(frames, || {
                r.render_into(&view, &mut image).context("rendering failed")?;
                keep_centres(image.data(), k, geom.width, points.data_mut());
                Ok(())
            })?;
            let (rel, over_peak) = errors(points.data(), reference.data());
            fvr.push(json!({
                "name": format!("fvr {} sigma {sigma}, point samples ({k}x finer frame, the centre pixel of each {k}x{k} kept)", kernel.describe()),
                "frame_ms": ms(frame),
                "rmse_over_peak": over_peak,
                "relative_rmse": rel,
            }));
        }
        // The batch rows: PEER_BATCH poses spread over the sphere, their
        // closed-form projections, and fvr's batch of them on every thread.
        bar.set_message("batch references");
        let batch_views = sphere_views(PEER_BATCH)?;
        let per = geom.width * geom.height;
        let mut batch_reference = Vec::with_capacity(PEER_BATCH * per);
        for v in &batch_views {
            batch_reference.extend_from_slice(phantom.project(v, &geom).data());
        }
        let mut stack = vec![0.0f32; batch_reference.len()];
        let mut fvr_batch = Vec::new();
        for (choice, sigma) in [
            (KernelChoice::Trilinear, 2.0),
            (KernelChoice::ExpSemicircle(4), 1.25),
            (KernelChoice::ExpSemicircle(4), 2.0),
        ] {
            let kernel = choice.at(sigma);
            bar.set_message(format!("{} batch", kernel.describe()));
            let prepared = plain(&volume, choice, sigma)?;
            let batch = time_median(frames, || {
                prepared
                    .render_many(geom, &batch_views, Default::default(), &mut stack, |_| {})
                    .context("rendering the batch failed")
            })?;
            let (rel, over_peak) = errors(&stack, &batch_reference);
            fvr_batch.push(json!({
                "name": format!("fvr {} sigma {sigma}, render_many", kernel.describe()),
                "batch_ms": ms(batch),
                "views_per_s": PEER_BATCH as f64 / batch.as_secs_f64().max(1e-12),
                "rmse_over_peak": over_peak,
                "relative_rmse": rel,
            }));
        }
        // The batch as point samples, as the per-view rows above: every
        // view rendered k x finer as one batch, then each image's centre
        // pixels kept.
        let mut fine_stack = vec![0.0f32; PEER_BATCH * fine.width * fine.height];
        for (choice, sigma) in [(KernelChoice::Trilinear, 2.0), (KernelChoice::ExpSemicircle(4), 2.0)] {
            let kernel = choice.at(sigma);
            bar.set_message(format!("{} batch point samples", kernel.describe()));
            let prepared = plain(&volume, choice, sigma)?;
            let batch = time_median(frames, || {
                prepared
                    .render_many(fine, &batch_views, Default::default(), &mut fine_stack, |_| {})
                    .context("rendering the batch failed")?;
                for (src, out) in fine_stack
                    .chunks_exact(fine.width * fine.height)
                    .zip(stack.chunks_exact_mut(per))
                {
                    keep_centres(src, k, geom.width, out);
                }
                Ok(())
            })?;
            let (rel, over_peak) = errors(&stack, &batch_reference);
            fvr_batch.push(json!({
                "name": format!(
                    "fvr {} sigma {sigma}, render_many, point samples ({k}x finer frames, the centre pixel of each {k}x{k} kept)",
                    kernel.describe()
                ),
                "batch_ms": ms(batch),
                "views_per_s": PEER_BATCH as f64 / batch.as_secs_f64().max(1e-12),
                "rmse_over_peak": over_peak,
                "relative_rmse": rel,
            }));
        }
        drop(fine_stack);
        bar.finish_and_clear();
        let batch_npy = case.join("batch_reference.npy");
        let batch_array = ndarray::Array3::from_shape_vec((PEER_BATCH, geom.height, geom.width), batch_reference)
            .expect("one reference image per view");
        ndarray_npy::write_npy(&batch_npy, &batch_array)
            .map_err(|e| Error::io(&batch_npy, "cannot write", std::io::Error::other(e)))?;
        let npy = case.join("volume.npy");
        ndarray_npy::write_npy(&npy, volume.data())
            .map_err(|e| Error::io(&npy, "cannot write", std::io::Error::other(e)))?;
        fvr_core::io::save_image(&reference, &case.join("reference.npy"), &Default::default())
            .context("cannot write the reference")?;
        let v3 = |v: DVec3| [v.x, v.y, v.z];
        let doc = json!({
            "name": format!("{name} {n}^3"),
            "volume": "volume.npy",
            "spacing": volume.spacing(),
            "view": {"direction": v3(view.direction()), "right": v3(view.right()), "up": v3(view.up())},
            "image": {"width": geom.width, "height": geom.height, "pixel_size": geom.pixel_size},
            "reference": "reference.npy",
            "threads": rayon::current_num_threads(),
            "fvr": fvr,
            "batch": {
                "views": batch_views
                    .iter()
                    .map(|v| json!({"direction": v3(v.direction()), "right": v3(v.right()), "up": v3(v.up())}))
                    .collect::<Vec<_>>(),
                "reference": "batch_reference.npy",
                "fvr": fvr_batch,
            },
        });
        write_atomic(&case.join("case.json"), format!("{doc:#}").as_bytes())?;
        out.push(doc);
    }
    Ok(out)
}

/// Point samples from a frame `k` times finer (`k` odd): the centre pixel
/// of each `k x k` block of `fine` (rows of `k * width` pixels) into `out`
/// (rows of `width`), so the kept centres fall on the coarse pixel centres.
fn keep_centres(fine: &[f32], k: usize, width: usize, out: &mut [f32]) {
    let fw = k * width;
    for (row, line_out) in out.chunks_exact_mut(width).enumerate() {
        let line = &fine[(k * row + k / 2) * fw..][..fw];
        for (c, o) in line_out.iter_mut().enumerate() {
            *o = line[k * c + k / 2];
        }
    }
}

// ---------------------------------------------------------------------------

/// Checks that `path` ends in `.ext` and its folder exists: the outputs
/// are checked before minutes of measuring.
/// One row of the batch section: views per second one by one on one
/// thread, and as one batch on every thread.
struct BatchRow {
    kernel: KernelChoice,
    n: usize,
    views: usize,
    one_thread: f64,
    batch: f64,
}

/// `count` view directions spread over the sphere (a Fibonacci lattice).
fn sphere_views(count: usize) -> Result<Vec<View>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..count)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            View::looking(DVec3::new(r * a.cos(), r * a.sin(), z)).context("a lattice direction")
        })
        .collect()
}

/// Batches of views (plain FVR, blobs n^3 -> n^2, sigma 2): the same views
/// rendered one by one on a one-thread pool, then as one
/// [`Prepared::render_many`] on every thread (the best of three runs each).
fn batch_rows(sizes: &Sizes) -> Result<Vec<BatchRow>> {
    let n = sizes.batch;
    let (_, volume) = blobs(n);
    let geom = ImageGeometry::covering(n, n, volume.bounding_radius()).context("the batch geometry")?;
    let views = sphere_views(sizes.batch_views)?;
    let per = geom.width * geom.height;
    let mut rows = Vec::new();
    for kernel in [KernelChoice::Trilinear, KernelChoice::ExpSemicircle(4)] {
        let prepared = plain(&volume, kernel, 2.0)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map_err(|e| Error::Invalid(format!("cannot start a one-thread pool: {e}")))?;
        let mut best_one = Duration::MAX;
        let mut best_batch = Duration::MAX;
        let mut stack = vec![0.0f32; views.len() * per];
        for _ in 0..3 {
            let t = Instant::now();
            pool.install(|| -> Result<()> {
                let mut renderer = prepared.renderer(geom).context("cannot build the renderer")?;
                let mut image = renderer.new_image();
                for view in &views {
                    renderer.render_into(view, &mut image).context("rendering failed")?;
                }
                Ok(())
            })?;
            best_one = best_one.min(t.elapsed());
            let t = Instant::now();
            prepared
                .render_many(geom, &views, Default::default(), &mut stack, |_| {})
                .context("rendering the batch failed")?;
            best_batch = best_batch.min(t.elapsed());
        }
        let rate = |d: Duration| views.len() as f64 / d.as_secs_f64().max(1e-12);
        rows.push(BatchRow {
            kernel,
            n,
            views: views.len(),
            one_thread: rate(best_one),
            batch: rate(best_batch),
        });
    }
    Ok(rows)
}

fn batch_markdown(rows: &[BatchRow]) -> String {
    let mut s = String::from(
        "Plain FVR of the blobs phantom, sigma 2, f32, views spread over the sphere; the best of three runs. \
         One by one: one renderer on a one-thread pool. Batch: `Prepared::render_many` on every thread.\n\n\
         | kernel | volume -> image | views | one by one, 1 thread (views/s) | batch (views/s) | ratio |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {}^3 -> {}^2 | {} | {:.1} | {:.1} | {:.2}x |",
            r.kernel,
            r.n,
            r.n,
            r.views,
            r.one_thread,
            r.batch,
            r.batch / r.one_thread.max(1e-12)
        );
    }
    s
}

fn check_output(path: &Path, ext: &str) -> Result<()> {
    let bad = |what: String| {
        Err(Error::Path {
            path: path.to_path_buf(),
            what,
        })
    };
    let named = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext));
    if !named {
        return bad(format!("the file name must end in .{ext}"));
    }
    let parent = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return bad(format!("the folder {} does not exist", parent.display()));
    }
    Ok(())
}

/// Measures every section, writing the report to `log` as each is done, and
/// the JSON file, the plot and the peer cases where `config` asks for them.
/// The output names and the brain's header are checked before any work.
pub fn run(config: &BenchConfig, log: &mut dyn Log) -> Result<()> {
    for (path, ext) in [(&config.json, "json"), (&config.plot, "png")] {
        if let Some(p) = path {
            check_output(p, ext)?;
        }
    }
    let wants = |s: Section| config.sections.is_empty() || config.sections.contains(&s);
    if config.plot.is_some() && !wants(Section::Tradeoff) {
        return Err(Error::Invalid(
            "the plot draws section 2, speed against error (the tradeoff section), which this run does not measure"
                .into(),
        ));
    }
    let brain = if wants(Section::Paper) {
        Some(Source::open(config.brain.as_deref(), LoadOptions::default())?)
    } else {
        None
    };
    let sizes = Sizes::new(config.quick);
    let started = Instant::now();
    let machine = machine();
    let sections: Vec<&str> = Section::ALL
        .into_iter()
        .filter(|&s| wants(s))
        .map(Section::name)
        .collect();
    log.line(&format!(
        "# fvr bench{}{}\n\nMachine: {} ({} logical cores, {} rayon threads, SIMD {}); GPU adapter: {}.\n",
        if config.quick { " --quick" } else { "" },
        if config.sections.is_empty() {
            String::new()
        } else {
            format!(" (sections: {})", sections.join(", "))
        },
        machine["cpu"].as_str().unwrap_or("?"),
        machine["logical_cores"],
        machine["rayon_threads"],
        machine["simd"].as_str().unwrap_or("?"),
        machine["gpu_adapter"].as_str().unwrap_or("?"),
    ));

    let mut paper_rows = Vec::new();
    let mut memory_rows = Vec::new();
    if let Some(brain) = &brain {
        paper_table(&sizes, brain, &mut paper_rows, &mut memory_rows)?;
        log.line(&format!(
            "## 1. The paper's frame rates\n\nTrilinear, sigma 2, f32, the default view, an N^3 volume to an N^2 image (the paper gives no image size), median of {} frames.\n\n{}",
            sizes.frames,
            paper_markdown(&paper_rows)
        ));
    }

    let points = if wants(Section::Tradeoff) {
        let points = tradeoff(&sizes)?;
        log.line(&format!(
            "## 2. Speed against error\n\n{}",
            tradeoff_markdown(&points, sizes.tradeoff, sizes.exact)
        ));
        if let Some(p) = &config.plot {
            let title = format!(
                "fvr: frame time against error, blobs {0}^3 -> {1}^2 ({2})",
                sizes.tradeoff,
                2 * sizes.tradeoff,
                machine["cpu"].as_str().unwrap_or("?")
            );
            plot(&points, p, &title)?;
            log.line(&format!("Plot: {}\n", p.display()));
        }
        points
    } else {
        Vec::new()
    };

    let scale = if wants(Section::Scaling) {
        scaling(&sizes)?
    } else {
        Vec::new()
    };
    let fits = exponents(&scale);
    if wants(Section::Scaling) {
        log.line(&format!("## 3. Scaling\n\n{}", scaling_markdown(&scale, &fits)));
    }
    if wants(Section::Paper) {
        log.line(&format!("## 4. Memory\n\n{}", memory_markdown(&memory_rows)));
    }
    let band = if wants(Section::Band) {
        let band = band_rows(&sizes)?;
        log.line(&format!("## 5. The image band\n\n{}", band_markdown(&band)));
        band
    } else {
        Vec::new()
    };
    let batches = if wants(Section::Batch) {
        let batches = batch_rows(&sizes)?;
        log.line(&format!("## 6. Batches of views\n\n{}", batch_markdown(&batches)));
        batches
    } else {
        Vec::new()
    };
    let gpu = if wants(Section::Gpu) {
        let section = gpu::gpu_section(config.quick, log)?;
        if let Some(text) = section.skipped() {
            log.line(&text);
        }
        Some(section)
    } else {
        None
    };

    let peers = match &config.peers_case {
        Some(dir) => {
            let cases = peer_cases(dir, sizes.frames)?;
            log.line(&format!(
                "Peer cases written to {} (run benches/peers/peers.py on them).\n",
                dir.display()
            ));
            cases
        }
        None => Vec::new(),
    };

    // The two figures the README quotes.
    let at = |n: usize| scale.iter().find(|r| r.n == n);
    let speedup = at(256).map(|r| r.raycast.as_secs_f64() / r.frame.as_secs_f64().max(1e-12));
    let brain_frame = |m: ShadingModel| {
        paper_rows
            .iter()
            .find(|r| r.dataset == "brain" && r.model == m && r.cue == 0.0)
            .map(|r| r.frame.as_secs_f64())
    };
    let sh2_ratio = match (
        brain_frame(ShadingModel::Sh { order: 2 }),
        brain_frame(ShadingModel::None),
    ) {
        (Some(a), Some(b)) => Some(a / b.max(1e-12)),
        _ => None,
    };
    let elapsed = started.elapsed();
    let mut summary = Vec::new();
    if wants(Section::Scaling) {
        summary.push(format!(
            "ray caster / FVR trilinear at 256^3 -> 512^2: {}",
            speedup.map_or("-".into(), |s| format!("{s:.1}x"))
        ));
    }
    if wants(Section::Paper) {
        summary.push(format!(
            "SH order 2 / unshaded frame (brain {}^3, trilinear sigma 2): {}",
            sizes.brain,
            sh2_ratio.map_or("-".into(), |s| format!("{s:.2}x"))
        ));
    }
    log.line(&format!(
        "Summary: {}{}Whole run {:.0} s.",
        summary.join("; "),
        if summary.is_empty() { "" } else { ". " },
        elapsed.as_secs_f64()
    ));

    if let Some(path) = &config.json {
        let doc = json!({
            "fvr_version": env!("CARGO_PKG_VERSION"),
            "quick": config.quick,
            "sections": sections,
            "machine": machine,
            "raycast_speedup_256": {"value": speedup, "unit": "ratio", "what": "ray caster frame time over FVR trilinear sigma 2, blobs 256^3 -> 512^2, same view"},
            "sh2_over_unshaded_256": {"value": sh2_ratio, "unit": "ratio", "what": format!("SH order 2 frame over the unshaded frame, brain {0}^3 -> {0}^2, trilinear sigma 2", sizes.brain)},
            "paper_table": paper_rows.iter().map(|r| json!({
                "dataset": r.dataset, "dims": r.dims, "model": model_name(r.model), "depth_cue": r.cue,
                "term_volumes": r.terms, "frame_ms": ms(r.frame), "fps": 1.0 / r.frame.as_secs_f64().max(1e-9),
                "paper_fps": r.paper_fps, "image": [r.image, r.image],
            })).collect::<Vec<_>>(),
            "speed_vs_error": points.iter().map(|p| json!({
                "name": p.name, "kernel": p.kernel.map(|k| k.describe()), "sigma": p.sigma,
                "frame_ms": ms(p.frame), "relative_rmse_vs_exact_slice": p.exact_error,
                "predicted_error": p.predicted, "relative_rmse_vs_closed_form": p.closed_form.0,
                "rmse_over_peak_vs_closed_form": p.closed_form.1, "pareto": p.pareto,
                "volume": vec![sizes.tradeoff; 3], "image": vec![2 * sizes.tradeoff; 2], "exact_slice_volume": vec![sizes.exact; 3],
            })).collect::<Vec<_>>(),
            "scaling": {
                "rows": scale.iter().map(|r| json!({
                    "n": r.n, "image": vec![2 * r.n; 2], "fvr_preprocess_s": r.preprocess.as_secs_f64(),
                    "fvr_frame_ms": ms(r.frame), "raycast_prepare_s": r.raycast_prepare.as_secs_f64(),
                    "raycast_frame_ms": ms(r.raycast),
                    "ratio": r.raycast.as_secs_f64() / r.frame.as_secs_f64().max(1e-12),
                })).collect::<Vec<_>>(),
                "exponent_fvr_frame": fits.fvr_frame, "exponent_n2logn": fits.n2logn,
                "exponent_raycast": fits.raycast, "exponent_fvr_preprocess": fits.preprocess,
            },
            "memory": memory_rows.iter().map(|r| json!({
                "dataset": r.dataset, "model": model_name(r.model), "term_volumes": r.terms,
                "spectrum_bytes": r.spectrum_bytes, "peak_rss_bytes": r.peak_rss,
                "preprocess_s": r.preprocess.as_secs_f64(),
            })).collect::<Vec<_>>(),
            "image_band": band.iter().map(|r| json!({
                "n": r.n, "image": [r.image, r.image], "cropped": r.cropped, "band": r.band,
                "preprocess_s": r.preprocess.as_secs_f64(), "spectrum_bytes": r.spectrum_bytes,
                "peak_rss_bytes": r.peak_rss, "frame_ms": ms(r.frame),
                "relative_rmse_vs_closed_form": r.closed_form, "relative_rmse_vs_whole": r.vs_whole,
            })).collect::<Vec<_>>(),
            "batches": batches.iter().map(|r| json!({
                "kernel": r.kernel.to_string(), "volume": [r.n, r.n, r.n], "image": [r.n, r.n], "views": r.views,
                "one_by_one_one_thread_views_per_s": r.one_thread, "batch_views_per_s": r.batch,
                "ratio": r.batch / r.one_thread.max(1e-12),
            })).collect::<Vec<_>>(),
            "gpu": gpu.as_ref().map(|g| g.json()),
            "peer_cases": peers,
            "elapsed_s": elapsed.as_secs_f64(),
        });
        write_atomic(path, format!("{doc:#}").as_bytes())?;
        log.line(&format!("JSON: {}", path.display()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponent_fits_power_laws() {
        let pts: Vec<(f64, f64)> = [64.0, 128.0, 256.0]
            .iter()
            .map(|&n: &f64| (n, 3.0 * n.powi(3)))
            .collect();
        assert!((exponent(&pts) - 3.0).abs() < 1e-12);
        let pts: Vec<(f64, f64)> = [64.0, 128.0].iter().map(|&n: &f64| (n, n * n * n.ln())).collect();
        let want = 2.0 + (128f64.ln().ln() - 64f64.ln().ln()) / 2f64.ln();
        assert!((exponent(&pts) - want).abs() < 1e-12);
    }

    #[test]
    fn the_pareto_front_keeps_the_points_nothing_beats() {
        let p = |t: u64, e: f64| TradeoffPoint {
            name: String::new(),
            kernel: None,
            sigma: None,
            frame: Duration::from_millis(t),
            exact_error: None,
            closed_form: (e, e),
            predicted: None,
            pareto: false,
        };
        let mut pts = vec![p(1, 1e-2), p(2, 1e-4), p(3, 1e-3), p(2, 1e-4), p(5, 1e-6)];
        mark_pareto(&mut pts);
        let front: Vec<bool> = pts.iter().map(|p| p.pareto).collect();
        assert_eq!(front, [true, true, false, true, true]);
    }
}
