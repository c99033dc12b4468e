//! `fvr paper`: the figures and frame rates of Entezari, Scoggins, Möller
//! and Machiraju, *Shading for Fourier Volume Rendering* (2002), reproduced.
//!
//! Renders the paper's figure grids 3 to 7 (nested spheres 128^3 and a brain)
//! into one PNG each, measures the frame rate of every term set the paper
//! timed next to the paper's numbers, and the error of each approximation
//! of diffuse shading against exact Lambertian shading, all with the
//! paper's classic FVR kernel (trilinear, oversampling 2). Each term set's
//! spectrum is built once per dataset and serves every panel, frame and
//! error that uses it (the depth cue and the ambient weight only change the
//! per-frame emission).

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use fvr_core::image::relative_rmse;
use fvr_core::io::{percentile_window, save_image, SaveOptions};
use fvr_core::kernel::KernelChoice;
use fvr_core::phantom::PhantomKind;
use fvr_core::pipeline::{FrameRenderer, Fvr};
use fvr_core::plan::Precision;
use fvr_core::shading::{AutoDiffuse, Light, Scene, ShadingModel, TermSet};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};

use crate::common::{median, mib, ms, prepare_progress, progress_bar, set_fraction, write_atomic, Machine};
use crate::parse::Diffuse;
use crate::setup::{make_geometry, make_plan, make_scene, make_view, note, plan_request, DEFAULT_AMBIENT};
use crate::source::Source;
use crate::{say, InputArgs, PlanArgs, RawArgs, SceneArgs, ViewArgs};

/// Options of `fvr paper`.
#[derive(Debug, Clone, Args)]
pub(crate) struct PaperArgs {
    /// Directory to write fig3.png .. fig7.png and figures.md into (created if missing).
    #[arg(long, short, value_name = "DIR")]
    pub(crate) out: PathBuf,
    /// Panels of 128x128 instead of 256x256, and the median of 5 timed frames instead of 20.
    #[arg(long)]
    pub(crate) quick: bool,
    /// The brain volume of figures 4 and 6 [default: the bundled assets/colin27_t1.nii.gz,
    /// standing in for the paper's UNC brain].
    #[arg(long, short, value_name = "PATH")]
    pub(crate) input: Option<PathBuf>,
    /// Skip the brain: figures 3, 5 and 7 and the spheres' measurements only.
    #[arg(long, conflicts_with = "input")]
    pub(crate) no_brain: bool,
    /// Grey-level window of the panels: figure (one window, 0.5 and 99.5
    /// percentiles, for all shaded panels of a figure, and one for its
    /// unshaded row) or panel (each panel its own percentiles).
    #[arg(long, value_enum, default_value_t = WindowMode::Figure)]
    pub(crate) window: WindowMode,
    /// Diffuse weight kd, or auto: the mean density over the mean smoothed
    /// gradient magnitude of each volume, so that the diffuse part weighs as
    /// much as the density on average whatever the volume's size and units
    /// (kd = 1, `fvr render`'s default, lets the ambient part outweigh the
    /// shading tens of times on a 128^3 volume).
    #[arg(long, value_name = "KD|auto", value_parser = crate::parse::diffuse, default_value = "auto", allow_hyphen_values = true)]
    pub(crate) diffuse: Diffuse,
    /// Grid of the spheres phantom (the paper's is 128).
    #[arg(long, hide = true, default_value_t = 128, value_parser = clap::value_parser!(u32).range(8..=512))]
    pub(crate) spheres_size: u32,
    /// Panel size in pixels [default: 256, 128 with --quick].
    #[arg(long, hide = true, value_parser = clap::value_parser!(u32).range(16..=2048))]
    pub(crate) panel_size: Option<u32>,
}

/// How the panels of a figure are mapped to grey levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum WindowMode {
    /// One window for all shaded panels of a figure (and one for the unshaded row).
    Figure,
    /// Every panel windowed by its own percentiles.
    Panel,
}

/// Depth-cue strength of the figures' column (2) and of the timed "with depth cue" frames.
pub(crate) const DEPTH_CUE: f64 = 0.5;

/// The paper's classic FVR: trilinear interpolation at oversampling 2.
const KERNEL: KernelChoice = KernelChoice::Trilinear;
const SIGMA: f64 = 2.0;

/// Frame sizes timed besides the panel size.
const TIMED_SIZE: usize = 512;

/// Percentiles of the grey-level windows.
const PERCENTILES: (f64, f64) = (0.5, 99.5);

const NONE: ShadingModel = ShadingModel::None;
const HEMI: ShadingModel = ShadingModel::Hemispherical;
const GCHS: ShadingModel = ShadingModel::Gchs;
const SH2: ShadingModel = ShadingModel::Sh { order: 2 };
const SH4: ShadingModel = ShadingModel::Sh { order: 4 };
const DIFFUSE: ShadingModel = ShadingModel::Diffuse;

/// Term sets in the order they are built: the exact diffuse reference first,
/// so each approximation's error is known as soon as it is rendered.
const MODELS: [ShadingModel; 6] = [DIFFUSE, NONE, HEMI, GCHS, SH2, SH4];

/// The approximations measured against exact diffuse shading.
const APPROXIMATIONS: [ShadingModel; 4] = [HEMI, GCHS, SH2, SH4];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DatasetId {
    Spheres,
    Brain,
}

impl DatasetId {
    fn name(self) -> &'static str {
        match self {
            DatasetId::Spheres => "spheres",
            DatasetId::Brain => "brain",
        }
    }
}

/// One figure of the paper: a 3 x 2 grid, rows the shading models, columns
/// without and with depth cue.
struct FigureSpec {
    number: u32,
    dataset: DatasetId,
    rows: [ShadingModel; 3],
    /// `ka`.
    ambient: f64,
    /// The paper's caption, shortened.
    caption: &'static str,
}

const FIGURES: [FigureSpec; 5] = [
    FigureSpec {
        number: 3,
        dataset: DatasetId::Spheres,
        rows: [NONE, HEMI, GCHS],
        ambient: DEFAULT_AMBIENT,
        caption: "synthetic spheres: (a) traditional FVR without shading, (b) Totsuka and Levoy's hemispherical \
                  reflections, (c) the cubic shading term (GCHS); light from (1,1,1)",
    },
    FigureSpec {
        number: 4,
        dataset: DatasetId::Brain,
        rows: [NONE, HEMI, GCHS],
        ambient: DEFAULT_AMBIENT,
        caption: "brain: (a) traditional FVR without shading, (b) hemispherical, (c) GCHS; light from the left",
    },
    FigureSpec {
        number: 5,
        dataset: DatasetId::Spheres,
        rows: [HEMI, GCHS, SH2],
        ambient: DEFAULT_AMBIENT,
        caption: "synthetic spheres: (a) hemispherical, (b) GCHS, (c) spherical harmonics; light from (1,1,1)",
    },
    FigureSpec {
        number: 6,
        dataset: DatasetId::Brain,
        rows: [HEMI, GCHS, SH2],
        ambient: DEFAULT_AMBIENT,
        caption: "brain: (a) hemispherical, (b) GCHS, (c) spherical harmonics; light from the left",
    },
    FigureSpec {
        number: 7,
        dataset: DatasetId::Spheres,
        rows: [HEMI, GCHS, SH2],
        ambient: 0.0,
        caption: "synthetic spheres without the ambient term: (a) hemispherical, (b) GCHS, (c) spherical \
                  harmonics; light from (1,1,1)",
    },
];

/// The paper's frame rates (Pentium 4 2.2 GHz): per model, the spheres
/// without and with depth cue, then the brain without and with.
pub(crate) const PAPER_FPS: [(ShadingModel, [f64; 2], [f64; 2]); 4] = [
    (NONE, [116.0, 79.0], [27.0, 17.0]),
    (HEMI, [98.0, 64.0], [21.0, 14.0]),
    (GCHS, [98.0, 64.0], [21.0, 14.0]),
    (SH2, [21.0, 13.0], [5.0, 3.0]),
];

fn paper_fps(dataset: DatasetId, model: ShadingModel) -> Option<[f64; 2]> {
    PAPER_FPS
        .iter()
        .find(|(m, _, _)| *m == model)
        .map(|(_, s, b)| match dataset {
            DatasetId::Spheres => *s,
            DatasetId::Brain => *b,
        })
}

/// A loaded dataset with its view, images and light.
struct Dataset {
    id: DatasetId,
    source: Source,
    volume: Volume,
    view: View,
    /// The panels' geometry.
    panel: ImageGeometry,
    /// The timed sizes (the panel size and 512x512).
    timed: Vec<ImageGeometry>,
    light: Light,
    /// How the light was chosen, for the report.
    light_text: String,
    /// `kd`.
    diffuse: f64,
    /// How `kd` was chosen, for the report.
    diffuse_text: String,
    /// The panels show a disc of this radius (world units) around the centre.
    fov_radius: f64,
}

/// A frame rate measured for one term set.
struct FpsRow {
    dataset: DatasetId,
    model: ShadingModel,
    terms: usize,
    /// Per timed size, frames per second without and with depth cue.
    fps: Vec<(usize, [f64; 2])>,
}

/// One approximation's error against exact diffuse shading.
struct ErrorRow {
    dataset: DatasetId,
    model: ShadingModel,
    terms: usize,
    /// Without and with depth cue.
    rmse: [f64; 2],
}

/// What building one term set's spectrum cost.
struct PrepRow {
    dataset: DatasetId,
    describe: String,
    bytes: u64,
    t_terms: Duration,
    t_fft: Duration,
}

/// Everything measured, for the tables.
#[derive(Default)]
struct Results {
    fps: Vec<FpsRow>,
    errors: Vec<ErrorRow>,
    prep: Vec<PrepRow>,
    /// Error term sets skipped (e.g. over the memory limit), with why.
    skipped: Vec<String>,
}

/// The rendered panels of one figure, `[row][column]`.
type Panels = [[Option<Image>; 2]; 3];

pub(crate) fn run(args: &PaperArgs) -> Result<()> {
    let t_start = Instant::now();
    prepare_out_dir(&args.out)?;
    let panel = args
        .panel_size
        .map_or(if args.quick { 128 } else { 256 }, |p| p as usize);
    let frames = if args.quick { 5 } else { 20 };
    let machine = Machine::here().describe();
    say!("machine     {machine}");

    // Both sources are resolved (the brain's header read) before any is loaded.
    let mut sources = vec![(DatasetId::Spheres, resolve_source(DatasetId::Spheres, args)?)];
    if !args.no_brain {
        sources.push((DatasetId::Brain, resolve_source(DatasetId::Brain, args)?));
    }
    let datasets = sources
        .into_iter()
        .map(|(id, source)| load_dataset(id, source, args, panel))
        .collect::<Result<Vec<_>>>()?;
    for ds in &datasets {
        say!("{:<11} {}", ds.id.name(), ds.source.describe());
        say!("{:<11} light {}", "", ds.light_text);
        say!("{:<11} diffuse {}", "", ds.diffuse_text);
    }

    let mut panels: Vec<Panels> = FIGURES.iter().map(|_| Default::default()).collect();
    let mut results = Results::default();
    for ds in &datasets {
        process_dataset(ds, frames, &mut panels, &mut results)?;
    }

    let mut written = Vec::new();
    for (spec, grid) in FIGURES.iter().zip(&panels) {
        if !datasets.iter().any(|d| d.id == spec.dataset) {
            continue;
        }
        let image = compose(spec, grid, args.window, gap(panel))?;
        let path = args.out.join(format!("fig{}.png", spec.number));
        let opts = SaveOptions {
            window: Some((0.0, 1.0)),
            ..SaveOptions::default()
        };
        save_image(&image, &path, &opts).context("cannot write a figure")?;
        written.push(path);
    }

    let total = t_start.elapsed();
    let md = markdown(args, &datasets, &results, &machine, panel, frames, total);
    let md_path = args.out.join("figures.md");
    write_atomic(&md_path, md.as_bytes())?;
    written.push(md_path);

    say!("");
    say!("{}", fps_table(&results, &datasets));
    say!("{}", error_table(&results));
    for p in &written {
        say!("wrote       {}", p.display());
    }
    say!("total       {}", ms(total));
    Ok(())
}

/// Creates `dir` if missing and checks it takes files, before any work.
fn prepare_out_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("--out {}: cannot create the directory", dir.display()))?;
    if !dir.is_dir() {
        bail!("--out {}: not a directory", dir.display());
    }
    let probe = dir.join(format!(".fvr-paper-probe-{}", std::process::id()));
    fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .with_context(|| format!("--out {}: the directory is not writable", dir.display()))?;
    let _ = fs::remove_file(&probe);
    Ok(())
}

/// The gap between panels in pixels.
pub(crate) fn gap(panel: usize) -> usize {
    (panel / 64).max(2)
}

/// The dataset's source through the CLI's source resolution: the spheres
/// phantom, or the brain file (the bundled one by default).
fn resolve_source(id: DatasetId, args: &PaperArgs) -> Result<Source> {
    let n = args.spheres_size as usize;
    let input = InputArgs {
        input: match id {
            DatasetId::Spheres => None,
            DatasetId::Brain => args.input.clone(),
        },
        raw: RawArgs {
            dims: None,
            dtype: None,
            endian: None,
            spacing: None,
        },
        phantom: (id == DatasetId::Spheres).then_some(PhantomKind::Spheres),
        phantom_size: [n; 3],
    };
    Source::resolve(&input)
}

/// Loads a dataset, with the default view of `fvr render` and the paper's light.
fn load_dataset(id: DatasetId, source: Source, args: &PaperArgs, panel: usize) -> Result<Dataset> {
    let (volume, warnings) = source.load()?;
    for w in &warnings {
        note(w);
    }
    // The panels show the disc of the largest half-extent: the whole
    // object (the spheres fill 0.8 of the smallest half-extent, the head its
    // box), twice as large as `fvr render`'s default, which fits the box's
    // bounding sphere.
    let fov_radius = volume.half_extent().into_iter().fold(0.0, f64::max);
    let view_args = |size: usize| ViewArgs {
        view: None,
        up: None,
        size: (size, size),
        pixel_size: Some(2.0 * fov_radius / size as f64),
    };
    let view = make_view(&view_args(panel))?;
    let radius = source.bounding_radius();
    let geom = make_geometry(&view_args(panel), radius)?;
    let mut timed = vec![geom];
    if panel != TIMED_SIZE {
        timed.push(make_geometry(&view_args(TIMED_SIZE), radius)?);
    }
    let (diffuse, diffuse_text) = match args.diffuse {
        Diffuse::Fixed(kd) => (kd, format!("kd = {kd} (--diffuse)")),
        Diffuse::Auto => {
            let smoothing = volume.spacing().into_iter().fold(f64::INFINITY, f64::min);
            let auto = AutoDiffuse::compute(&volume, smoothing).context("cannot compute the smoothed gradient")?;
            (auto.kd, format!("kd = {auto}, world units"))
        }
    };
    let (light, light_text) = match id {
        DatasetId::Spheres => {
            let l = Light::new(DVec3::ONE, 1.0).expect("(1,1,1) is a valid direction");
            (l, "from (1,1,1) (world coordinates), intensity 1".to_string())
        }
        DatasetId::Brain => {
            let l = Light::new(-view.right(), 1.0).expect("the view's right is a unit vector");
            // `+ 0.0` prints -0 as 0.
            let d = l.direction + DVec3::ZERO;
            (
                l,
                format!(
                    "from the left of the view, -right = ({:.4}, {:.4}, {:.4}), intensity 1",
                    d.x, d.y, d.z
                ),
            )
        }
    };
    Ok(Dataset {
        id,
        source,
        volume,
        view,
        panel: geom,
        timed,
        light,
        light_text,
        diffuse,
        diffuse_text,
        fov_radius,
    })
}

/// The scene of `model` on `ds` with ambient `ka` and depth cue `cue`,
/// built by the CLI's scene construction (defaults and checks of `render`).
fn scene(ds: &Dataset, model: ShadingModel, ka: f64, cue: f64) -> Result<Scene> {
    let shaded = model.is_shaded();
    let args = SceneArgs {
        shading: model,
        sh_order: None,
        lights: if shaded { vec![ds.light] } else { Vec::new() },
        ambient: shaded.then_some(ka),
        diffuse: shaded.then_some(Diffuse::Fixed(ds.diffuse)),
        smooth: None,
        depth_cue: cue,
        env_map: None,
        relightable: false,
    };
    Ok(make_scene(&args, &ds.view, ds.volume.spacing())?.0)
}

/// Renders one frame of `scene` into a new image.
fn render_one(renderer: &mut FrameRenderer, scene: &Scene, view: &View) -> Result<Image> {
    renderer
        .set_scene(scene.clone())
        .context("cannot weight the shading terms")?;
    renderer.render(view).context("rendering failed")
}

/// Frames per second of `scene`: one warm-up frame, then the median
/// wall-clock time of `frames` frames.
fn time_frames(
    renderer: &mut FrameRenderer,
    scene: &Scene,
    view: &View,
    frames: usize,
    mut tick: impl FnMut(),
) -> Result<f64> {
    renderer
        .set_scene(scene.clone())
        .context("cannot weight the shading terms")?;
    let mut image = renderer.new_image();
    renderer.render_into(view, &mut image).context("rendering failed")?;
    let mut times = Vec::with_capacity(frames);
    for _ in 0..frames {
        let t = Instant::now();
        renderer.render_into(view, &mut image).context("rendering failed")?;
        times.push(t.elapsed());
        tick();
    }
    let median = median(&times);
    Ok(1.0 / median.as_secs_f64().max(1e-9))
}

/// Builds every term set `ds` needs, once each, and renders from it the
/// figure panels, the timed frames and the error images.
fn process_dataset(ds: &Dataset, frames: usize, panels: &mut [Panels], results: &mut Results) -> Result<()> {
    let name = ds.id.name();
    let plan_args = PlanArgs {
        kernel: Some(KERNEL),
        oversampling: Some(SIGMA),
        tolerance: None,
        precision: Some(Precision::F32),
        memory_limit: fvr_core::plan::DEFAULT_MEMORY_LIMIT >> 20,
        memory: None,
        band: crate::Band::Full,
        cache: None,
        no_cache: true,
        cache_size: 0,
    };
    let mut reference: Option<[Image; 2]> = None;
    for model in MODELS {
        let in_figures = FIGURES.iter().any(|f| f.dataset == ds.id && f.rows.contains(&model));
        let timed = paper_fps(ds.id, model).is_some();
        let measured = model == DIFFUSE || APPROXIMATIONS.contains(&model);
        if !(in_figures || timed || measured) {
            continue;
        }
        // The scene is prepared with the depth cue its frames use at most,
        // so the plan's error budget covers the cued frames.
        let base = scene(ds, model, DEFAULT_AMBIENT, DEPTH_CUE)?;
        let terms = TermSet::plan(&base, false).context("cannot plan the shading terms")?;
        if let Err(e) = make_plan(&plan_args, ds.volume.dims(), &terms, None, DEPTH_CUE) {
            if !(in_figures || timed) && model != DIFFUSE {
                let why = format!("{name} {model}: skipped: {e:#}");
                note(&why);
                results.skipped.push(why);
                continue;
            }
            return Err(e);
        }
        let bar = progress_bar(&format!("{name} {model}"));
        let prepared = Fvr::new(&ds.volume)
            .scene(base)
            .request(plan_request(&plan_args, None, DEPTH_CUE))
            .prepare(prepare_progress(&bar));
        let prepared = match prepared {
            Ok(p) => p,
            Err(e) => {
                bar.finish_and_clear();
                return Err(anyhow::Error::new(e).context(format!("{name}, {}", terms.describe())));
            }
        };
        let n_terms = terms.terms().len();
        let report = prepared.report();
        let spectrum_bytes = prepared.spectrum().bytes();
        results.prep.push(PrepRow {
            dataset: ds.id,
            describe: terms.describe(),
            bytes: spectrum_bytes,
            t_terms: report.term_volumes,
            t_fft: report.spectrum,
        });
        let mut renderer = prepared.renderer(ds.panel).context("cannot build the renderer")?;
        let t_render = Instant::now();

        // The figure panels.
        bar.set_message("figure panels");
        set_fraction(&bar, 0.0);
        for (spec, grid) in FIGURES.iter().zip(panels.iter_mut()) {
            if spec.dataset != ds.id {
                continue;
            }
            for (row, &m) in spec.rows.iter().enumerate() {
                if m != model {
                    continue;
                }
                for (col, cue) in [0.0, DEPTH_CUE].into_iter().enumerate() {
                    let sc = scene(ds, model, spec.ambient, cue)?;
                    grid[row][col] = Some(render_one(&mut renderer, &sc, &ds.view)?);
                }
            }
        }

        // The diffuse part against exact diffuse shading.
        if measured {
            bar.set_message("error images");
            let mut imgs = Vec::with_capacity(2);
            for cue in [0.0, DEPTH_CUE] {
                imgs.push(render_one(&mut renderer, &scene(ds, model, 0.0, cue)?, &ds.view)?);
            }
            let imgs: [Image; 2] = imgs.try_into().map_err(|_| anyhow::anyhow!("two error images"))?;
            if model == DIFFUSE {
                reference = Some(imgs);
            } else if let Some(r) = &reference {
                results.errors.push(ErrorRow {
                    dataset: ds.id,
                    model,
                    terms: n_terms,
                    rmse: [0, 1].map(|i| relative_rmse(imgs[i].data(), r[i].data())),
                });
            }
        }

        // The frame rates at the panel size and 512x512.
        if timed {
            let total = (ds.timed.len() * 2 * frames) as f64;
            let mut done = 0usize;
            let mut fps = Vec::new();
            for &geom in &ds.timed {
                bar.set_message(format!("timing {}x{} frames", geom.width, geom.height));
                renderer.set_geometry(geom);
                let mut pair = [0.0; 2];
                for (i, cue) in [0.0, DEPTH_CUE].into_iter().enumerate() {
                    let sc = scene(ds, model, DEFAULT_AMBIENT, cue)?;
                    pair[i] = time_frames(&mut renderer, &sc, &ds.view, frames, || {
                        done += 1;
                        set_fraction(&bar, done as f64 / total);
                    })?;
                }
                fps.push((geom.width, pair));
            }
            results.fps.push(FpsRow {
                dataset: ds.id,
                model,
                terms: n_terms,
                fps,
            });
        }
        bar.finish_and_clear();
        say!(
            "{:<11} {}: shading terms {}, FFT {}, spectrum {}, renders {}",
            name,
            terms.describe(),
            ms(report.term_volumes),
            ms(report.spectrum),
            mib(spectrum_bytes),
            ms(t_render.elapsed())
        );
    }
    Ok(())
}

/// Lays out a figure's panels, rows top to bottom and the two columns left
/// to right, separated by white gaps of `gap` pixels; values 0..1.
fn compose(spec: &FigureSpec, grid: &Panels, mode: WindowMode, gap: usize) -> Result<Image> {
    let mut imgs: Vec<&Image> = Vec::with_capacity(6);
    for row in grid {
        for p in row {
            imgs.push(
                p.as_ref()
                    .with_context(|| format!("figure {}: a panel was not rendered", spec.number))?,
            );
        }
    }
    let (pw, ph) = (imgs[0].width(), imgs[0].height());
    // One window per group of panels: a row of the unshaded model is its own
    // group (a different quantity: the density's line integral).
    let windows: Vec<(f32, f32)> = match mode {
        WindowMode::Panel => imgs
            .iter()
            .map(|i| percentile_window(i.data(), PERCENTILES.0, PERCENTILES.1))
            .collect(),
        WindowMode::Figure => {
            let group = |shaded: bool| -> Vec<f32> {
                (0..6)
                    .filter(|i| spec.rows[i / 2].is_shaded() == shaded)
                    .flat_map(|i| imgs[i].data().iter().copied())
                    .collect()
            };
            let shaded = percentile_window(&group(true), PERCENTILES.0, PERCENTILES.1);
            let plain = percentile_window(&group(false), PERCENTILES.0, PERCENTILES.1);
            (0..6)
                .map(|i| if spec.rows[i / 2].is_shaded() { shaded } else { plain })
                .collect()
        }
    };
    let (w, h) = (2 * pw + gap, 3 * ph + 2 * gap);
    let mut data = vec![1.0f32; w * h];
    for (i, img) in imgs.iter().enumerate() {
        let (row, col) = (i / 2, i % 2);
        let (x0, y0) = (col * (pw + gap), row * (ph + gap));
        let (lo, hi) = windows[i];
        let scale = 1.0 / (hi - lo);
        for r in 0..ph {
            let dst = &mut data[(y0 + r) * w + x0..][..pw];
            for (c, d) in dst.iter_mut().enumerate() {
                let v = img.get(c, r);
                *d = if v.is_finite() {
                    ((v - lo) * scale).clamp(0.0, 1.0)
                } else {
                    0.0
                };
            }
        }
    }
    Ok(Image::from_vec(w, h, data))
}

fn model_name(model: ShadingModel) -> String {
    match model {
        NONE => "none (plain FVR)".into(),
        HEMI => "hemispherical (linear)".into(),
        GCHS => "GCHS (cubic)".into(),
        m => m.to_string(),
    }
}

fn fmt_fps(f: f64) -> String {
    if f >= 100.0 {
        format!("{f:.0}")
    } else {
        format!("{f:.1}")
    }
}

/// The frame-rate table (markdown), ours next to the paper's.
fn fps_table(results: &Results, datasets: &[Dataset]) -> String {
    let sizes: Vec<usize> = datasets
        .first()
        .map(|d| d.timed.iter().map(|g| g.width).collect())
        .unwrap_or_default();
    let mut s = String::from("| dataset | shading | depth cue | term volumes | paper fps |");
    for n in &sizes {
        let _ = write!(s, " ours fps {n}x{n} | ours / paper |");
    }
    s.push_str("\n|---|---|---|---|---|");
    for _ in &sizes {
        s.push_str("---|---|");
    }
    s.push('\n');
    for row in &results.fps {
        let paper = paper_fps(row.dataset, row.model).unwrap_or([f64::NAN; 2]);
        for (i, cue) in ["no", "0.5"].iter().enumerate() {
            let _ = write!(
                s,
                "| {} | {} | {cue} | {} | {} |",
                row.dataset.name(),
                model_name(row.model),
                row.terms,
                paper[i]
            );
            for (_, pair) in &row.fps {
                let _ = write!(s, " {} | {:.2} |", fmt_fps(pair[i]), pair[i] / paper[i]);
            }
            s.push('\n');
        }
    }
    s
}

/// The approximation-error table (markdown).
fn error_table(results: &Results) -> String {
    let mut s = String::from(
        "| dataset | approximation of max(0, N.L) | term volumes | relative RMSE, no depth cue | \
         relative RMSE, depth cue 0.5 |\n|---|---|---|---|---|\n",
    );
    for e in &results.errors {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {:.3} |",
            e.dataset.name(),
            model_name(e.model),
            e.terms,
            e.rmse[0],
            e.rmse[1]
        );
    }
    s
}

/// figures.md: the setup, the figures with their panel order, the tables.
fn markdown(
    args: &PaperArgs,
    datasets: &[Dataset],
    results: &Results,
    machine: &str,
    panel: usize,
    frames: usize,
    total: Duration,
) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "# The paper's figures, reproduced\n");
    let _ = writeln!(
        w,
        "Entezari, Scoggins, Möller and Machiraju, *Shading for Fourier Volume Rendering* (2002), \
         figures 3 to 7 and its frame rates, rendered by `fvr paper{}{}` (panels {panel}x{panel}).\n",
        if args.quick { " --quick" } else { "" },
        if args.no_brain { " --no-brain" } else { "" }
    );
    let _ = writeln!(w, "## Setup\n");
    for ds in datasets {
        let what = match ds.id {
            DatasetId::Spheres => {
                let [nx, ny, nz] = ds.volume.dims();
                format!(
                    "the nested-spheres phantom (`--phantom spheres`), {nx}x{ny}x{nz} voxels (the paper's \
                     synthetic dataset is 128^3)"
                )
            }
            DatasetId::Brain => format!(
                "{}, standing in for the paper's UNC brain of 256^3 (not bundled)",
                ds.source.describe()
            ),
        };
        let _ = writeln!(
            w,
            "- {}: {what}; light {}; {}; the panels show a disc of radius {} world units (the largest \
             half-extent).",
            ds.id.name(),
            ds.light_text,
            ds.diffuse_text,
            ds.fov_radius
        );
    }
    if let Some(ds) = datasets.first() {
        let (d, u) = (ds.view.direction(), ds.view.up());
        let _ = writeln!(
            w,
            "- View: `fvr render`'s default direction, rays along ({:.4}, {:.4}, {:.4}), image up ({:.4}, {:.4}, \
             {:.4}), zoomed so the largest half-extent (not the box's bounding sphere) fits the panel; the \
             frame rates use the same field of view.",
            d.x, d.y, d.z, u.x, u.y, u.z
        );
    }
    let _ = writeln!(
        w,
        "- Kernel: trilinear at oversampling 2 (classic FVR), f32, for the figures, the frame rates and the \
         errors alike; one spectrum per (dataset, term set), shared by every panel and frame that uses it."
    );
    let _ = writeln!(
        w,
        "- Shading: ambient ka = {DEFAULT_AMBIENT} (figures 3 to 6; 0 in figure 7), diffuse kd as above, gradient \
         smoothing 1 voxel; depth cue C = {DEPTH_CUE} in column (2) (the back of the bounding sphere weighted \
         1 - C); GCHS and exact diffuse baked for the fixed light, SH of order 2."
    );
    let _ = writeln!(
        w,
        "- Layout: each figure is one PNG, rows (a), (b), (c) top to bottom, column (1) without depth cue on \
         the left, column (2) with depth cue on the right, {} px white gaps. {}\n",
        gap(panel),
        match args.window {
            WindowMode::Figure => format!(
                "Grey levels: one window for all shaded panels of a figure (the {} and {} percentiles of their \
                 pixels together), so brightness compares across models and columns as in the paper's text \
                 (hemispherical shading's excess energy, the depth cue's darkening); figures 3 and 4's \
                 unshaded row (a), a different quantity, has its own common window.",
                PERCENTILES.0, PERCENTILES.1
            ),
            WindowMode::Panel => format!(
                "Grey levels: every panel windowed by its own {} and {} percentiles (`--window panel`).",
                PERCENTILES.0, PERCENTILES.1
            ),
        }
    );
    let _ = writeln!(
        w,
        "The faint arcs across the spheres are classic trilinear FVR's ghosts: aliased copies of the volume \
         that the kernel leaks into the slice (predicted error 9e-2; `fvr render`'s default es4 kernel does \
         not show them).\n"
    );
    let _ = writeln!(w, "## Figures\n");
    for spec in &FIGURES {
        let present = datasets.iter().any(|d| d.id == spec.dataset);
        let rows: Vec<String> = spec
            .rows
            .iter()
            .zip(["a", "b", "c"])
            .map(|(m, l)| format!("({l}) {}", model_name(*m)))
            .collect();
        if present {
            let _ = writeln!(
                w,
                "**Figure {}** (`fig{}.png`): {}. Rows {}; ka = {}.\n\n![Figure {}](fig{}.png)\n",
                spec.number,
                spec.number,
                spec.caption,
                rows.join(", "),
                spec.ambient,
                spec.number,
                spec.number
            );
        } else {
            let _ = writeln!(w, "**Figure {}**: skipped (`--no-brain`).\n", spec.number);
        }
    }
    let _ = writeln!(w, "## Frame rates\n");
    let _ = writeln!(
        w,
        "Ours: {machine}; the median wall-clock time of {frames} frames after one warm-up frame, per term set \
         with and without the depth cue, at the panel size and at 512x512 (slice + inverse FFT + finish). The \
         paper: a Pentium 4 at 2.2 GHz with 1.5 GB of memory; its image size is not stated, and it gives one \
         rate for linear and cubic shading (both slice two volumes). The machine here is shared: expect \
         +-30% between runs.\n"
    );
    let _ = writeln!(w, "{}", fps_table(results, datasets));
    let _ = writeln!(w, "## Approximation error\n");
    let _ = writeln!(
        w,
        "The diffuse part alone (ka = 0) of each approximation against exact Lambertian shading \
         `max(0, N.L)` (`--shading diffuse`, baked), both rendered by FVR with the same trilinear kernel at the \
         panel size: relative RMSE of the image, `||approx - exact|| / ||exact||`.\n"
    );
    let _ = writeln!(w, "{}", error_table(results));
    for why in &results.skipped {
        let _ = writeln!(w, "- {why}");
    }
    let _ = writeln!(w, "## Preprocessing\n");
    let _ = writeln!(
        w,
        "| dataset | term set | spectral memory | shading terms | FFT |\n|---|---|---|---|---|"
    );
    for p in &results.prep {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} |",
            p.dataset.name(),
            p.describe,
            mib(p.bytes),
            ms(p.t_terms),
            ms(p.t_fft)
        );
    }
    let _ = writeln!(w, "\nThe whole run took {}.", ms(total));
    s
}
