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
//! per-frame emission). [`run`] does it all for a [`PaperConfig`].

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fvr_core::image::relative_rmse;
use fvr_core::io::{percentile_window, save_image, LoadOptions, SaveOptions};
use fvr_core::kernel::KernelChoice;
use fvr_core::phantom::PhantomKind;
use fvr_core::pipeline::{FrameRenderer, Fvr};
use fvr_core::plan::{PlanRequest, Precision, RenderPlan};
use fvr_core::shading::{AutoDiffuse, Light, Scene, ShadingModel, TermSet};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};

use crate::common::{median, mib, ms, prepare_progress, progress_bar, set_fraction, write_atomic, Machine};
use crate::source::Source;
use crate::{Context as _, Diffuse, Error, Log, Result};

/// What [`run`] reproduces and where it writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperConfig {
    /// Directory to write fig3.png .. fig7.png and figures.md into (created if missing).
    pub out: PathBuf,
    /// Panels of 128x128 instead of 256x256, and the median of 5 timed frames instead of 20.
    pub quick: bool,
    /// The brain of figures 4 and 6.
    pub brain: Brain,
    /// How the panels of a figure are mapped to grey levels.
    pub window: WindowMode,
    /// The diffuse weight `kd` of every shaded panel and frame. `Auto`, the
    /// volume's own, keeps the diffuse part as heavy as the density on
    /// average (`kd = 1` lets the ambient part outweigh the shading tens of
    /// times on a 128^3 volume).
    pub diffuse: Diffuse,
    /// Voxels a side of the spheres phantom, at least 1 (the paper's is [`SPHERES_SIZE`]).
    pub spheres_size: usize,
    /// Panel size in pixels [default: 256, 128 when `quick`].
    pub panel_size: Option<usize>,
}

impl PaperConfig {
    /// The paper's setup written into `out`: full-size panels, the bundled
    /// head as the brain, one grey-level window per figure, `kd` auto.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            quick: false,
            brain: Brain::default(),
            window: WindowMode::default(),
            diffuse: Diffuse::default(),
            spheres_size: SPHERES_SIZE,
            panel_size: None,
        }
    }
}

/// The brain volume of figures 4 and 6.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Brain {
    /// The bundled Colin27 head, standing in for the paper's UNC brain (not bundled).
    #[default]
    Bundled,
    /// A volume file.
    File(PathBuf),
    /// No brain: figures 3, 5 and 7 and the spheres' measurements only.
    Skip,
}

impl Brain {
    /// The brain's source, its header read and checked; `None` for [`Brain::Skip`].
    fn source(&self) -> Result<Option<Source>> {
        let path = match self {
            Brain::Skip => return Ok(None),
            Brain::Bundled => None,
            Brain::File(p) => Some(p.as_path()),
        };
        Source::open(path, LoadOptions::default()).map(Some)
    }
}

/// How the panels of a figure are mapped to grey levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WindowMode {
    /// One window for all shaded panels of a figure (and one for the unshaded
    /// row), so brightness compares across models and columns.
    #[default]
    Figure,
    /// Every panel windowed by its own percentiles.
    Panel,
}

/// The paper's grid of the spheres phantom: 128^3.
pub const SPHERES_SIZE: usize = 128;

/// Depth-cue strength of the figures' column (2) and of the timed "with depth cue" frames.
pub const DEPTH_CUE: f64 = 0.5;

/// The paper's classic FVR kernel: trilinear interpolation ...
pub const KERNEL: KernelChoice = KernelChoice::Trilinear;
/// ... at oversampling 2.
pub const SIGMA: f64 = 2.0;

/// The paper's ambient weight `ka` (figures 3 to 6; figure 7 has none).
const AMBIENT: f64 = fvr_core::defaults::AMBIENT;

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
        ambient: AMBIENT,
        caption: "synthetic spheres: (a) traditional FVR without shading, (b) Totsuka and Levoy's hemispherical \
                  reflections, (c) the cubic shading term (GCHS); light from (1,1,1)",
    },
    FigureSpec {
        number: 4,
        dataset: DatasetId::Brain,
        rows: [NONE, HEMI, GCHS],
        ambient: AMBIENT,
        caption: "brain: (a) traditional FVR without shading, (b) hemispherical, (c) GCHS; light from the left",
    },
    FigureSpec {
        number: 5,
        dataset: DatasetId::Spheres,
        rows: [HEMI, GCHS, SH2],
        ambient: AMBIENT,
        caption: "synthetic spheres: (a) hemispherical, (b) GCHS, (c) spherical harmonics; light from (1,1,1)",
    },
    FigureSpec {
        number: 6,
        dataset: DatasetId::Brain,
        rows: [HEMI, GCHS, SH2],
        ambient: AMBIENT,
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

/// One row of the paper's frame-rate table: frames per second without and
/// with depth cue ([`DEPTH_CUE`]) on each dataset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperFps {
    /// The shading model.
    pub model: ShadingModel,
    /// The spheres 128^3, without and with depth cue.
    pub spheres: [f64; 2],
    /// The UNC brain 256^3, without and with depth cue.
    pub brain: [f64; 2],
}

/// The paper's frame rates (Pentium 4 2.2 GHz), in its table's order:
/// plain FVR, linear (hemispherical), cubic (GCHS) and SH order 2 shading.
pub const PAPER_FPS: [PaperFps; 4] = [
    PaperFps {
        model: NONE,
        spheres: [116.0, 79.0],
        brain: [27.0, 17.0],
    },
    PaperFps {
        model: HEMI,
        spheres: [98.0, 64.0],
        brain: [21.0, 14.0],
    },
    PaperFps {
        model: GCHS,
        spheres: [98.0, 64.0],
        brain: [21.0, 14.0],
    },
    PaperFps {
        model: SH2,
        spheres: [21.0, 13.0],
        brain: [5.0, 3.0],
    },
];

fn paper_fps(dataset: DatasetId, model: ShadingModel) -> Option<[f64; 2]> {
    PAPER_FPS.iter().find(|r| r.model == model).map(|r| match dataset {
        DatasetId::Spheres => r.spheres,
        DatasetId::Brain => r.brain,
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

/// Renders the figures into `config.out` (fig3.png .. fig7.png, the brain's
/// 4 and 6 unless it is skipped) and writes figures.md there with the setup
/// and the tables; the tables, one line per term set and the files written
/// go to `log` as they are done. The output directory is checked before
/// any work.
pub fn run(config: &PaperConfig, log: &mut dyn Log) -> Result<()> {
    let t_start = Instant::now();
    if config.spheres_size == 0 {
        return Err(Error::Invalid(
            "spheres_size 0: the spheres phantom needs at least one voxel a side".into(),
        ));
    }
    prepare_out_dir(&config.out)?;
    let panel = config.panel_size.unwrap_or(if config.quick { 128 } else { 256 });
    let frames = if config.quick { 5 } else { 20 };
    let machine = Machine::here().describe();
    log.line(&format!("machine     {machine}"));

    // Both sources are resolved (the brain's header read) before any is loaded.
    let spheres = Source::Phantom {
        kind: PhantomKind::Spheres,
        dims: [config.spheres_size; 3],
        spacing: [1.0; 3],
    };
    let mut sources = vec![(DatasetId::Spheres, spheres)];
    if let Some(brain) = config.brain.source()? {
        sources.push((DatasetId::Brain, brain));
    }
    let datasets = sources
        .into_iter()
        .map(|(id, source)| load_dataset(id, source, config, panel, log))
        .collect::<Result<Vec<_>>>()?;
    for ds in &datasets {
        log.line(&format!("{:<11} {}", ds.id.name(), ds.source.describe()));
        log.line(&format!("{:<11} light {}", "", ds.light_text));
        log.line(&format!("{:<11} diffuse {}", "", ds.diffuse_text));
    }

    let mut panels: Vec<Panels> = FIGURES.iter().map(|_| Default::default()).collect();
    let mut results = Results::default();
    for ds in &datasets {
        process_dataset(ds, frames, &mut panels, &mut results, log)?;
    }

    let mut written = Vec::new();
    for (spec, grid) in FIGURES.iter().zip(&panels) {
        if !datasets.iter().any(|d| d.id == spec.dataset) {
            continue;
        }
        let image = compose(spec, grid, config.window, gap(panel));
        let path = config.out.join(format!("fig{}.png", spec.number));
        let opts = SaveOptions {
            window: Some((0.0, 1.0)),
            ..SaveOptions::default()
        };
        save_image(&image, &path, &opts).context("cannot write a figure")?;
        written.push(path);
    }

    let total = t_start.elapsed();
    let md = markdown(config, &datasets, &results, &machine, panel, frames, total);
    let md_path = config.out.join("figures.md");
    write_atomic(&md_path, md.as_bytes())?;
    written.push(md_path);

    log.line("");
    log.line(&fps_table(&results, &datasets));
    log.line(&error_table(&results));
    for p in &written {
        log.line(&format!("wrote       {}", p.display()));
    }
    log.line(&format!("total       {}", ms(total)));
    Ok(())
}

/// Creates `dir` if missing and checks it takes files, before any work.
fn prepare_out_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).map_err(|e| Error::io(dir, "cannot create the directory", e))?;
    if !dir.is_dir() {
        return Err(Error::Path {
            path: dir.to_path_buf(),
            what: "not a directory".into(),
        });
    }
    let probe = dir.join(format!(".fvr-paper-probe-{}", std::process::id()));
    fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| Error::io(dir, "the directory is not writable", e))?;
    let _ = fs::remove_file(&probe);
    Ok(())
}

/// The gap between panels in pixels.
fn gap(panel: usize) -> usize {
    (panel / 64).max(2)
}

/// Loads a dataset, with the default view of `fvr render` and the paper's light.
fn load_dataset(
    id: DatasetId,
    source: Source,
    config: &PaperConfig,
    panel: usize,
    log: &mut dyn Log,
) -> Result<Dataset> {
    let (volume, warnings) = source.load()?;
    for w in &warnings {
        log.note(w);
    }
    // The panels show the disc of the largest half-extent: the whole
    // object (the spheres fill 0.8 of the smallest half-extent, the head its
    // box), twice as large as `fvr render`'s default, which fits the box's
    // bounding sphere.
    let fov_radius = volume.half_extent().into_iter().fold(0.0, f64::max);
    let geometry = |size: usize| {
        ImageGeometry::new(size, size, 2.0 * fov_radius / size as f64).context(format!("a {size}x{size} image"))
    };
    let view = fvr_core::defaults::view();
    let geom = geometry(panel)?;
    let mut timed = vec![geom];
    if panel != TIMED_SIZE {
        timed.push(geometry(TIMED_SIZE)?);
    }
    let (diffuse, diffuse_text) = match config.diffuse {
        Diffuse::Fixed(kd) => (kd, format!("kd = {kd} (--diffuse)")),
        Diffuse::Auto => {
            // One kd for every row, as the paper compares the models at one
            // weight: the balance of GCHS's and SH's mean response (1/4).
            let reference = Scene::gchs().smoothing(min_spacing(&volume));
            let auto = AutoDiffuse::compute(&volume, &reference).context("cannot compute the smoothed gradient")?;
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

/// The smallest voxel spacing: the gradient smoothing of every scene.
fn min_spacing(volume: &Volume) -> f64 {
    volume.spacing().into_iter().fold(f64::INFINITY, f64::min)
}

/// The scene of `model` on `ds` with ambient `ka` and depth cue `cue`, as
/// `fvr render` builds it: the dataset's light and `kd`, the gradient
/// smoothed by one voxel; an unshaded scene is the density alone.
fn scene(ds: &Dataset, model: ShadingModel, ka: f64, cue: f64) -> Result<Scene> {
    let smoothing = min_spacing(&ds.volume);
    let scene = if model.is_shaded() {
        Scene {
            model,
            ambient: ka,
            diffuse: ds.diffuse,
            smoothing,
            lights: vec![ds.light],
            environment: None,
            depth_cue: cue,
            noise_floor: 0.0,
        }
    } else {
        Scene::unshaded(smoothing).depth_cue(cue)
    };
    scene.validate().context("the shading scene")?;
    Ok(scene)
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
fn process_dataset(
    ds: &Dataset,
    frames: usize,
    panels: &mut [Panels],
    results: &mut Results,
    log: &mut dyn Log,
) -> Result<()> {
    let name = ds.id.name();
    // The paper's classic FVR in f32, the whole spectrum, planned for the
    // depth cue its frames use at most, so the error budget covers the cued frames.
    let request = PlanRequest {
        kernel: Some(KERNEL),
        oversampling: Some(SIGMA),
        precision: Some(Precision::F32),
        depth_cue: DEPTH_CUE,
        ..PlanRequest::default()
    };
    let mut reference: Option<[Image; 2]> = None;
    for model in MODELS {
        let in_figures = FIGURES.iter().any(|f| f.dataset == ds.id && f.rows.contains(&model));
        let timed = paper_fps(ds.id, model).is_some();
        let measured = model == DIFFUSE || APPROXIMATIONS.contains(&model);
        if !(in_figures || timed || measured) {
            continue;
        }
        let base = scene(ds, model, AMBIENT, DEPTH_CUE)?;
        let terms = TermSet::plan(&base, false).context("cannot plan the shading terms")?;
        let what = || format!("{name}, {}", terms.describe());
        if let Err(e) = RenderPlan::choose(ds.volume.dims(), terms.terms().len(), &request) {
            // Only an approximation's error may be left out of the tables.
            if !(in_figures || timed) && model != DIFFUSE {
                let why = format!("{name} {model}: skipped: {e}");
                log.note(&why);
                results.skipped.push(why);
                continue;
            }
            return Err(e).context(what());
        }
        let bar = progress_bar(&format!("{name} {model}"));
        let prepared = Fvr::new(&ds.volume)
            .scene(base)
            .request(request)
            .prepare(prepare_progress(&bar));
        let prepared = match prepared {
            Ok(p) => p,
            Err(e) => {
                bar.finish_and_clear();
                return Err(e).context(what());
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
            let mut diffuse_part = |cue| render_one(&mut renderer, &scene(ds, model, 0.0, cue)?, &ds.view);
            let imgs = [diffuse_part(0.0)?, diffuse_part(DEPTH_CUE)?];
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
                    let sc = scene(ds, model, AMBIENT, cue)?;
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
        log.line(&format!(
            "{:<11} {}: shading terms {}, FFT {}, spectrum {}, renders {}",
            name,
            terms.describe(),
            ms(report.term_volumes),
            ms(report.spectrum),
            mib(spectrum_bytes),
            ms(t_render.elapsed())
        ));
    }
    Ok(())
}

/// Lays out a figure's panels, rows top to bottom and the two columns left
/// to right, separated by white gaps of `gap` pixels; values 0..1.
///
/// # Panics
/// If a panel was not rendered: every model of a figure whose dataset ran
/// is built (a plan that does not fit is an error, not a skip).
fn compose(spec: &FigureSpec, grid: &Panels, mode: WindowMode, gap: usize) -> Image {
    let imgs: Vec<&Image> = grid
        .iter()
        .flatten()
        .map(|p| p.as_ref().expect("every panel of a figure that ran is rendered"))
        .collect();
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
    Image::from_vec(w, h, data)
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
    config: &PaperConfig,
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
        if config.quick { " --quick" } else { "" },
        if config.brain == Brain::Skip { " --no-brain" } else { "" }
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
        "- Shading: ambient ka = {AMBIENT} (figures 3 to 6; 0 in figure 7), diffuse kd as above, gradient \
         smoothing 1 voxel; depth cue C = {DEPTH_CUE} in column (2) (the back of the bounding sphere weighted \
         1 - C); GCHS and exact diffuse baked for the fixed light, SH of order 2."
    );
    let _ = writeln!(
        w,
        "- Layout: each figure is one PNG, rows (a), (b), (c) top to bottom, column (1) without depth cue on \
         the left, column (2) with depth cue on the right, {} px white gaps. {}\n",
        gap(panel),
        match config.window {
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
