//! The eframe app: the side panel, the status bar, the image with its
//! interaction, and the bookkeeping that decides what a frame must redo.
//!
//! What a change costs decides where it goes:
//!
//! * the view, the light (for models that are not baked), `ka`, `kd`, the
//!   depth cue and the tone map are per-frame weights and constants: the
//!   next frame renders them;
//! * the shading model, the smoothing, the kernel or tolerance (and the
//!   light of a baked model, once its drag ends) need new term volumes and
//!   a new spectrum: a background job ([`crate::worker`]) builds them while
//!   the old image stays on screen.
//!
//! A frame is rendered only when its [`FrameKey`] (everything the image
//! depends on) differs from the last one drawn, so an idle viewer costs
//! nothing; egui repaints on input, so a drag renders every frame.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use egui::{Align2, Color32, FontId, PointerButton, Pos2, Rect, Sense, Stroke, TextureId, Vec2};
use fvr_core::io::{percentile_window, save_image, ImageFormat, SaveOptions};
use fvr_core::kernel::KernelChoice;
use fvr_core::plan::{PlanRequest, Precision, RenderPlan};
use fvr_core::renderer::TermWeight;
use fvr_core::sh::ShLighting;
use fvr_core::shading::{Light, Scene, ShadingModel, Term, TermSet};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::tonemap::{Colormap, ToneMap};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};
use fvr_gpu::{GpuContext, GpuSpectrum};

use crate::arcball::{disc_point, Orientation};
use crate::environment::EnvLoader;
use crate::frames::{CpuFrames, FrameInput, Frames, GpuFrames, NativeTexture, PassTimes};
use crate::worker::{Job, JobVolume, Prepared, VolumeSource, Worker};
use crate::{Backend, ViewerError, ViewerOptions};

/// Lights a scene may have (each one more set of weights per frame).
pub const MAX_LIGHTS: usize = 8;

/// Below this frame rate during a drag, [`DragPreview::Auto`] renders the
/// rest of the drag (and the next ones, until the spectrum changes) at
/// [`AUTO_PREVIEW_SCALE`].
const AUTO_PREVIEW_FPS: f64 = 30.0;

/// The preview resolution of [`DragPreview::Auto`], relative to the render scale.
const AUTO_PREVIEW_SCALE: f32 = 0.5;

/// Full-resolution frames of a drag before [`DragPreview::Auto`] judges its rate.
const AUTO_PREVIEW_FRAMES: u32 = 4;

/// Screenshot runs with [`ViewerOptions::drag`]: the view turns by this
/// arc of the arcball disc per frame (about 3 degrees).
const ORBIT_STEP: f64 = 0.05;

/// Percentiles of the auto window (`fvr render`'s PNG default).
const AUTO_PERCENTILES: (f64, f64) = (0.5, 99.5);

/// Tolerances offered when the kernel is chosen by tolerance (all above
/// the f32 floor, so every plan is f32 and can run on the GPU).
const TOLERANCES: [f64; 6] = [1e-1, 1e-2, 2e-3, 1e-4, 1e-5, 1e-6];

/// Kernels offered besides "by tolerance".
const KERNELS: [KernelChoice; 5] = [
    KernelChoice::Trilinear,
    KernelChoice::KeysCubic,
    KernelChoice::ExpSemicircle(4),
    KernelChoice::ExpSemicircle(6),
    KernelChoice::ExpSemicircle(8),
];

/// Shading models, as the side panel lists them.
const MODELS: [(ShadingModel, &str); 6] = [
    (ShadingModel::None, "none (plain FVR)"),
    (ShadingModel::Hemispherical, "hemispherical"),
    (ShadingModel::Gchs, "GCHS"),
    (ShadingModel::Sh { order: 2 }, "SH order 2"),
    (ShadingModel::Sh { order: 4 }, "SH order 4"),
    (ShadingModel::Diffuse, "diffuse (exact)"),
];

/// What the user controls. Everything here is either a per-frame
/// parameter or part of the [`BuildKey`].
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The shading model.
    pub model: ShadingModel,
    /// GCHS: the 18 relightable term volumes instead of the baked one.
    pub relightable: bool,
    /// `ka`.
    pub ambient: f64,
    /// `kd`.
    pub diffuse: f64,
    /// Depth-cue strength, 0..=1.
    pub depth_cue: f64,
    /// Gradient smoothing in world units; `None`: the smallest voxel spacing.
    pub smoothing: Option<f64>,
    /// The directional lights (one at least, [`MAX_LIGHTS`] at most).
    pub lights: Vec<Light>,
    /// The light a right-drag moves (an index into `lights`).
    pub selected_light: usize,
    /// An equirectangular EXR environment map lighting SH shading
    /// (projected onto the SH bands, order 4), added to the lights.
    pub environment: Option<PathBuf>,
    /// The environment map's weight.
    pub environment_strength: f64,
    /// A fixed kernel, or `None` for the narrowest meeting `tolerance`.
    pub kernel: Option<KernelChoice>,
    /// Target predicted error when the kernel is not fixed.
    pub tolerance: f64,
    /// Tone-map window `(lo, hi)`; `None` until the first auto window.
    pub window: Option<(f32, f32)>,
    /// Tone-map gamma.
    pub gamma: f64,
    /// Colormap.
    pub colormap: Colormap,
    /// Where frames run.
    pub backend: Backend,
    /// Rendered pixels per screen pixel, `(0, 1]` (lower is faster).
    pub render_scale: f32,
    /// The resolution of frames rendered while a drag or zoom is moving.
    pub drag_preview: DragPreview,
}

/// How frames are rendered while the mouse drags the view or a light: a
/// lower resolution keeps up with the mouse, and the frame after the drag
/// refines at full resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DragPreview {
    /// Full resolution until a drag runs below 30 frames per second, then
    /// half of it while dragging (until the spectrum changes).
    Auto,
    /// Always full resolution.
    Off,
    /// This fraction of the render scale, `(0, 1)`, while dragging.
    Scale(f32),
}

impl Settings {
    fn new(options: &ViewerOptions, view: &View) -> Self {
        Self {
            model: options.model,
            relightable: false,
            ambient: 0.3,
            diffuse: 1.0,
            depth_cue: 0.25,
            smoothing: None,
            lights: vec![default_light(view)],
            selected_light: 0,
            environment: None,
            environment_strength: 1.0,
            kernel: None,
            tolerance: fvr_core::plan::DEFAULT_TOLERANCE,
            window: None,
            gamma: 1.0,
            colormap: Colormap::Grey,
            backend: options.backend,
            render_scale: options.render_scale.clamp(0.05, 1.0),
            drag_preview: DragPreview::Auto,
        }
    }

    /// The light a drag moves.
    fn selected(&self) -> &Light {
        &self.lights[self.selected_light.min(self.lights.len() - 1)]
    }

    /// Whether the model's shading is baked into a term volume for fixed
    /// lights (a light change then needs new term volumes).
    fn baked(&self) -> bool {
        self.model == ShadingModel::Diffuse || (self.model == ShadingModel::Gchs && !self.relightable)
    }

    /// What the term volumes and the spectrum depend on.
    fn build_key(&self) -> BuildKey {
        let shaded = self.model.is_shaded();
        BuildKey {
            model: self.model,
            relightable: self.model == ShadingModel::Gchs && self.relightable,
            smoothing: if shaded { self.smoothing } else { None },
            baked_lights: self.baked().then(|| {
                self.lights
                    .iter()
                    .map(|l| (l.direction.to_array(), l.intensity))
                    .collect()
            }),
            kernel: self.kernel,
            tolerance: self.kernel.is_none().then_some(self.tolerance),
        }
    }

    fn plan_request(&self) -> PlanRequest {
        PlanRequest {
            kernel: self.kernel,
            tolerance: self.kernel.is_none().then_some(self.tolerance),
            // The GPU renders f32 plans, and the tolerances offered are all above f32's floor.
            precision: Some(Precision::F32),
            depth_cue: self.depth_cue,
            ..PlanRequest::default()
        }
    }

    fn scene(&self, smoothing: f64) -> Scene {
        Scene {
            model: self.model,
            ambient: self.ambient,
            diffuse: self.diffuse,
            smoothing,
            lights: self.lights.clone(),
            environment: None,
            depth_cue: self.depth_cue,
        }
    }
}

/// The light of `fvr render`: from the upper left of the view, towards the viewer.
fn default_light(view: &View) -> Light {
    fvr_core::defaults::light(view)
}

/// What the term volumes and their spectrum were (or are to be) built for.
#[derive(Debug, Clone, PartialEq)]
struct BuildKey {
    model: ShadingModel,
    relightable: bool,
    smoothing: Option<f64>,
    baked_lights: Option<Vec<([f64; 3], f64)>>,
    kernel: Option<KernelChoice>,
    tolerance: Option<f64>,
}

/// Everything a frame's image depends on: when it equals the last frame's,
/// nothing is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameKey {
    generation: u64,
    gpu: bool,
    orientation: [f64; 4],
    geometry: ImageGeometry,
    /// Direction and intensity of each light (the first `light_count`).
    lights: [[f64; 4]; MAX_LIGHTS],
    light_count: usize,
    /// The environment map in use (its load count) and its strength.
    environment: Option<(u64, f64)>,
    ambient: f64,
    diffuse: f64,
    depth_cue: f64,
    window: (f32, f32),
    gamma: f64,
    colormap: Colormap,
}

/// A finished preprocessing: the volume, its term set, plan and spectrum.
struct Built {
    generation: u64,
    volume: Arc<Volume>,
    source: VolumeSource,
    terms: TermSet,
    /// The scene the terms were built for.
    scene: Scene,
    plan: RenderPlan,
    spectrum: Arc<SpectralVolume<f32>>,
    /// The upload the job made, until GPU frames take it.
    gpu_spectrum: Option<GpuSpectrum>,
    /// Why the job's upload failed.
    gpu_refused: Option<String>,
    elapsed: Duration,
}

/// Frame rate over the last second, without allocating: a ring of the
/// last render instants.
struct FrameClock {
    stamps: [Option<Instant>; 64],
    next: usize,
}

impl FrameClock {
    fn new() -> Self {
        Self {
            stamps: [None; 64],
            next: 0,
        }
    }

    fn tick(&mut self, now: Instant) {
        self.stamps[self.next] = Some(now);
        self.next = (self.next + 1) % self.stamps.len();
    }

    /// Renders per second over the stamps of the last second (0 with fewer than two).
    fn fps(&self, now: Instant) -> f64 {
        let recent = || {
            self.stamps
                .iter()
                .flatten()
                .filter(|t| now.duration_since(**t) < Duration::from_secs(1))
        };
        let n = recent().count();
        let (Some(first), Some(last)) = (recent().min(), recent().max()) else {
            return 0.0;
        };
        let span = last.duration_since(*first).as_secs_f64();
        if n < 2 || span <= 0.0 {
            0.0
        } else {
            (n - 1) as f64 / span
        }
    }
}

/// What the status bar shows about frames.
struct Stats {
    clock: FrameClock,
    passes: PassTimes,
    /// The renderer's CPU-side part of the last frame (the whole CPU frame,
    /// or the GPU frame's prepare, record and submit).
    render_cpu: Duration,
    /// The viewer's own part of the last rendering `ui` call (UI, tone map
    /// and upload of the CPU path), without the renderer's.
    overhead: Duration,
    /// eframe's CPU time of the previous frame (UI, tessellation, painting).
    frame_cpu: Option<f32>,
    rendered: u64,
    /// The last frame was a drag preview at this fraction of the render scale.
    preview: Option<f32>,
    /// The last frame's geometry.
    shown: ImageGeometry,
}

/// `fvr view --screenshot`: render some frames, save the window, close.
struct Screenshot {
    path: PathBuf,
    frames: u32,
    rendered: u32,
    requested: bool,
    image: Arc<Mutex<Option<Arc<egui::ColorImage>>>>,
    first: Option<Instant>,
    render_total: Duration,
    overhead_total: Duration,
    /// Turn the view every frame as a left-drag does (the frame rate while dragging).
    drag: bool,
    /// With `drag`: the drag has ended and the refined frame is due.
    released: bool,
    /// With `drag`: the first and last drag frame, the drag's frames and
    /// those at the drag preview's resolution.
    drag_first: Option<Instant>,
    drag_last: Option<Instant>,
    drag_frames: u32,
    preview_frames: u32,
}

/// What a screenshot run reports back to [`crate::run`].
pub(crate) type Outcome = Arc<Mutex<Option<Result<String, ViewerError>>>>;

/// The interactive viewer. Build it with [`ViewerApp::new`] from eframe's
/// creation context (a window from [`crate::run`], or egui_kittest's harness).
pub struct ViewerApp {
    settings: Settings,
    orientation: Orientation,
    home: Orientation,
    /// 1: the volume's bounding sphere fits the image's smaller side.
    zoom: f64,
    light_dragging: bool,
    /// A drag on the image (view or light) is moving, or the wheel zooms.
    dragging: bool,
    /// Frames rendered in the current drag at full resolution.
    drag_frames: u32,
    /// A screenshot run's drag (`ViewerOptions::drag`) is moving.
    synthetic_drag: bool,
    /// [`DragPreview::Auto`] found full-resolution drags too slow.
    auto_preview: bool,

    render_state: Option<egui_wgpu::RenderState>,
    gpu: Option<Arc<GpuContext>>,
    native: NativeTexture,

    worker: Worker,
    generation: u64,
    requested: Option<BuildKey>,
    loading: Option<VolumeSource>,
    built: Option<Built>,
    frames: Option<Frames>,
    /// The generation whose GPU upload or renderer failed, and why.
    gpu_refused: Option<(u64, String)>,

    weights: Vec<TermWeight>,
    frame_scene: Scene,
    tone: Option<(ToneMap, (f32, f32), f64, Colormap)>,
    last_key: Option<FrameKey>,
    texture: Option<TextureId>,
    image_rect: Rect,
    readback: Image,
    auto_window: bool,

    env: EnvLoader,
    /// The environment map in use: its file, projection and load count.
    env_loaded: Option<(PathBuf, ShLighting, u64)>,
    /// The file last asked for (loaded, loading or failed).
    env_requested: Option<PathBuf>,
    env_loads: u64,
    /// The frame scene's environment is this load at this strength.
    env_applied: Option<(u64, f64)>,
    env_field: String,
    export_field: String,

    stats: Stats,
    error: Option<String>,
    /// The last completed action (an export), for the side panel.
    message: Option<String>,
    notes: Vec<String>,
    file_field: String,
    shot: Option<Screenshot>,
    outcome: Outcome,
}

impl ViewerApp {
    /// The viewer for `options`; starts loading the volume at once. With a
    /// wgpu render state in `cc`, its device becomes the GPU backend's.
    pub fn new(cc: &eframe::CreationContext<'_>, options: ViewerOptions) -> Self {
        Self::from_parts(cc.egui_ctx.clone(), cc.wgpu_render_state.clone(), options)
    }

    /// The viewer on `egui_ctx` (which the background jobs wake) with
    /// `render_state`'s device for GPU frames, or the CPU without one: for
    /// hosts other than eframe's window, such as egui_kittest's harness,
    /// which then call [`ViewerApp::show`] every frame.
    pub fn from_parts(
        egui_ctx: egui::Context,
        render_state: Option<egui_wgpu::RenderState>,
        options: ViewerOptions,
    ) -> Self {
        Self::with_outcome(egui_ctx, render_state, options, Outcome::default())
    }

    pub(crate) fn with_outcome(
        egui_ctx: egui::Context,
        render_state: Option<egui_wgpu::RenderState>,
        options: ViewerOptions,
        outcome: Outcome,
    ) -> Self {
        let view = fvr_core::defaults::view();
        let orientation = Orientation::from_view(&view);
        let gpu = render_state.as_ref().map(|rs| {
            Arc::new(GpuContext::from_shared(
                rs.instance.clone(),
                rs.adapter.clone(),
                rs.device.clone(),
                rs.queue.clone(),
            ))
        });
        let settings = Settings::new(&options, &view);
        let shot = options.screenshot.clone().map(|path| Screenshot {
            path,
            frames: options.frames.max(1),
            rendered: 0,
            requested: false,
            image: Arc::default(),
            first: None,
            render_total: Duration::ZERO,
            overhead_total: Duration::ZERO,
            drag: options.drag,
            released: false,
            drag_first: None,
            drag_last: None,
            drag_frames: 0,
            preview_frames: 0,
        });
        let mut app = Self {
            frame_scene: settings.scene(1.0),
            settings,
            orientation,
            home: orientation,
            zoom: 1.0,
            light_dragging: false,
            dragging: false,
            drag_frames: 0,
            synthetic_drag: false,
            auto_preview: false,
            render_state,
            gpu,
            native: NativeTexture::default(),
            worker: Worker::new(egui_ctx, options.cache.clone()),
            generation: 0,
            requested: None,
            loading: None,
            built: None,
            frames: None,
            gpu_refused: None,
            weights: Vec::new(),
            tone: None,
            last_key: None,
            texture: None,
            image_rect: Rect::NOTHING,
            readback: Image::new(1, 1),
            auto_window: true,
            stats: Stats {
                clock: FrameClock::new(),
                passes: PassTimes::None,
                render_cpu: Duration::ZERO,
                overhead: Duration::ZERO,
                frame_cpu: None,
                rendered: 0,
                preview: None,
                shown: ImageGeometry {
                    width: 1,
                    height: 1,
                    pixel_size: 1.0,
                },
            },
            env: EnvLoader::default(),
            env_loaded: None,
            env_requested: None,
            env_loads: 0,
            env_applied: None,
            env_field: String::new(),
            export_field: "fvr-view.png".to_string(),
            error: None,
            message: None,
            notes: Vec::new(),
            file_field: match &options.source {
                VolumeSource::File(p) => p.display().to_string(),
                _ => String::new(),
            },
            shot,
            outcome,
        };
        app.open(options.source);
        app
    }

    /// Loads `source` in the background; the current volume stays on
    /// screen until it is ready, and stays if it cannot be read.
    pub fn open(&mut self, source: VolumeSource) {
        self.loading = Some(source.clone());
        self.submit(JobVolume::Load(source));
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The settings, to change (the next frame applies them).
    pub fn settings_mut(&mut self) -> &mut Settings {
        &mut self.settings
    }

    /// Whether a volume is loading, term volumes or frame passes are being
    /// built, or an environment map is being read.
    pub fn busy(&self) -> bool {
        self.worker.busy() || self.env.busy() || self.frames.as_ref().is_some_and(Frames::building)
    }

    /// Whether a volume is loading or term volumes are being built (a
    /// background job of the preprocessing).
    pub fn preprocessing(&self) -> bool {
        self.worker.busy()
    }

    /// Whether an image has been rendered.
    pub fn has_image(&self) -> bool {
        self.texture.is_some()
    }

    /// Frames rendered so far.
    pub fn frames_rendered(&self) -> u64 {
        self.stats.rendered
    }

    /// The current view.
    pub fn view(&self) -> View {
        self.orientation.view().unwrap_or_else(|_| fvr_core::defaults::view())
    }

    /// The selected light's direction (world, towards the light): the one a
    /// right-drag moves.
    pub fn light_direction(&self) -> DVec3 {
        self.settings.selected().direction
    }

    /// The environment map lighting SH frames now, if one is loaded.
    pub fn environment(&self) -> Option<&Path> {
        self.env_loaded.as_ref().map(|(p, _, _)| p.as_path())
    }

    /// The last completed action's message (an export).
    pub fn message(&self) -> Option<&str> {
        self.message.as_deref()
    }

    /// The size of the last frame rendered, and whether it was a drag
    /// preview (a fraction of the render scale).
    pub fn last_frame(&self) -> Option<(ImageGeometry, Option<f32>)> {
        self.last_key.map(|_| (self.stats.shown, self.stats.preview))
    }

    /// GPU frame passes built for the spectrum on screen (`None` on the CPU).
    pub fn gpu_pass_builds(&self) -> Option<u32> {
        match &self.frames {
            Some(Frames::Gpu(f)) => Some(f.builds()),
            _ => None,
        }
    }

    /// Saves the frame on screen: `.png` as shown (window, gamma,
    /// colormap), `.exr` and `.npy` the projection's values (`f32`, world
    /// units). Returns what was written; errors name the file.
    pub fn export(&mut self, path: &Path) -> Result<String, String> {
        let result = self.export_inner(path);
        match &result {
            Ok(m) => {
                self.message = Some(m.clone());
                self.error = None;
            }
            Err(e) => self.error = Some(e.clone()),
        }
        result
    }

    fn export_inner(&mut self, path: &Path) -> Result<String, String> {
        let format = ImageFormat::from_path(path).ok_or_else(|| {
            format!(
                "cannot export to {}: the file name must end in .png (what is on screen), .exr or .npy (the projection's values)",
                path.display()
            )
        })?;
        let gpu = self.gpu.clone();
        let frames = self
            .frames
            .as_mut()
            .ok_or_else(|| format!("cannot export to {}: no frame has been rendered yet", path.display()))?;
        let mut image = Image::new(1, 1);
        frames
            .read_image(gpu.as_deref(), &mut image)
            .map_err(|e| format!("cannot export to {}: cannot read the frame back: {e}", path.display()))?;
        let opts = SaveOptions {
            window: self.settings.window,
            gamma: self.settings.gamma,
            colormap: self.settings.colormap,
            ..SaveOptions::default()
        };
        let saved = save_image(&image, path, &opts).map_err(|e| format!("cannot export: {e}"))?;
        let what = match format {
            ImageFormat::Png => "the colours on screen",
            ImageFormat::Exr | ImageFormat::Npy => "the projection's f32 values",
        };
        Ok(format!(
            "wrote {} ({}x{}, {what}, {} bytes)",
            saved.path.display(),
            image.width(),
            image.height(),
            saved.bytes
        ))
    }

    /// The last error (a file that cannot be read, a failed rebuild).
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Where the image is drawn, in points.
    pub fn image_rect(&self) -> Rect {
        self.image_rect
    }

    /// "GPU" or "CPU": where frames run now (`None` before the first).
    pub fn backend_in_use(&self) -> Option<&'static str> {
        self.frames.as_ref().map(|f| if f.is_gpu() { "GPU" } else { "CPU" })
    }

    /// The term volumes of the spectrum on screen.
    pub fn term_count(&self) -> Option<usize> {
        self.built.as_ref().map(|b| b.terms.terms().len())
    }

    /// The last frame's projection values (read back from the GPU).
    pub fn projection(&mut self) -> Option<Image> {
        let gpu = self.gpu.clone();
        let frames = self.frames.as_mut()?;
        let mut out = Image::new(1, 1);
        frames.read_image(gpu.as_deref(), &mut out).ok()?;
        Some(out)
    }

    /// Starts a job for the current settings on `volume`.
    fn submit(&mut self, volume: JobVolume) {
        self.generation += 1;
        let key = self.settings.build_key();
        let smoothing = self
            .settings
            .smoothing
            .or(self.built.as_ref().map(|b| b.scene.smoothing))
            .unwrap_or(1.0);
        let new_volume = matches!(volume, JobVolume::Load(_));
        let job = Job {
            generation: self.generation,
            volume,
            scene: self.settings.scene(smoothing),
            smoothing_auto: self.settings.smoothing.is_none() && (new_volume || self.built.is_none()),
            relightable: self.settings.relightable,
            request: self.settings.plan_request(),
            gpu: if self.wants_gpu_upload() {
                self.gpu.clone()
            } else {
                None
            },
        };
        self.requested = Some(key);
        self.worker.submit(job);
    }

    /// Whether the backend setting asks for GPU frames, and why not when
    /// it cannot have them (`Err`).
    fn gpu_choice(&self) -> Result<bool, String> {
        let Some(gpu) = &self.gpu else {
            return match self.settings.backend {
                Backend::Cpu => Ok(false),
                _ => Err("no wgpu render state (eframe runs without wgpu)".into()),
            };
        };
        match self.settings.backend {
            Backend::Cpu => Ok(false),
            Backend::Gpu => Ok(true),
            Backend::Auto if gpu.is_software() => Err(format!(
                "{} is a software rasterizer, slower than the CPU renderer (choose GPU to use it anyway)",
                gpu.adapter_info().name
            )),
            Backend::Auto => Ok(true),
        }
    }

    fn wants_gpu_upload(&self) -> bool {
        self.gpu_choice().unwrap_or(false)
    }

    /// Takes a finished job.
    fn install(&mut self, p: Prepared) {
        if p.generation != self.generation {
            return; // superseded by a newer job
        }
        self.notes = p.notes;
        let (gpu_spectrum, gpu_refused) = match p.gpu_spectrum {
            Some(Ok(s)) => (Some(s), None),
            Some(Err(e)) => (None, Some(e)),
            None => (None, None),
        };
        if p.new_volume {
            self.loading = None;
            self.orientation = self.home;
            self.zoom = 1.0;
            self.settings.window = None;
            self.error = None;
        }
        // A new spectrum has a new value range: window it once.
        self.auto_window = true;
        // And its own frame rate: judge drags afresh.
        self.auto_preview = false;
        self.frames = None;
        self.weights.clear();
        self.weights.resize(p.terms.terms().len(), TermWeight::constant(0.0));
        self.built = Some(Built {
            generation: p.generation,
            volume: p.volume,
            source: p.source,
            terms: p.terms,
            scene: p.scene,
            plan: p.plan,
            spectrum: p.spectrum,
            gpu_spectrum,
            gpu_refused,
            elapsed: p.elapsed,
        });
        self.last_key = None;
    }

    /// Makes sure frames exist on the backend the settings ask for.
    fn ensure_frames(&mut self, geometry: ImageGeometry) {
        let Some(b) = &mut self.built else { return };
        let refused_now = self.gpu_refused.as_ref().is_some_and(|(g, _)| *g == b.generation);
        let want_gpu = self.gpu.is_some()
            && !refused_now
            && match self.settings.backend {
                Backend::Cpu => false,
                Backend::Gpu => true,
                Backend::Auto => !self.gpu.as_ref().is_some_and(|g| g.is_software()),
            };
        if self.frames.as_ref().is_some_and(|f| f.is_gpu() == want_gpu) {
            return;
        }
        if want_gpu {
            if let Some(why) = b.gpu_refused.take() {
                self.gpu_refused = Some((b.generation, why));
            } else {
                let spectrum = match b.gpu_spectrum.take() {
                    Some(s) => Ok(s),
                    // Switched to the GPU after the job: upload now.
                    None => GpuSpectrum::upload(self.gpu.as_ref().expect("want_gpu"), &b.spectrum)
                        .map_err(|e| e.to_string()),
                };
                match spectrum {
                    Ok(s) => {
                        self.frames = Some(Frames::Gpu(Box::new(GpuFrames::new(s))));
                        self.last_key = None;
                        return;
                    }
                    Err(e) => self.gpu_refused = Some((b.generation, e)),
                }
            }
        }
        self.frames = Some(Frames::Cpu(Box::new(CpuFrames::new(Arc::clone(&b.spectrum), geometry))));
        self.last_key = None;
    }

    /// The fraction of the render scale frames take now: below 1 while a
    /// drag moves and the drag preview asks for it.
    fn preview_scale(&self) -> Option<f32> {
        if !self.dragging {
            return None;
        }
        match self.settings.drag_preview {
            DragPreview::Off => None,
            DragPreview::Auto => self.auto_preview.then_some(AUTO_PREVIEW_SCALE),
            DragPreview::Scale(f) => (f > 0.0 && f < 1.0).then_some(f),
        }
    }

    /// The image geometry for a display rect of `rect` points, at the
    /// render scale times `preview` (the same view, fewer pixels).
    fn geometry(&self, rect: Rect, pixels_per_point: f32, preview: Option<f32>) -> Option<ImageGeometry> {
        let b = self.built.as_ref()?;
        let scale = pixels_per_point * self.settings.render_scale * preview.unwrap_or(1.0);
        let w = ((rect.width() * scale).round() as usize).clamp(8, 4096);
        let h = ((rect.height() * scale).round() as usize).clamp(8, 4096);
        let p = 2.0 * b.spectrum.bounding_radius() / w.min(h) as f64 / self.zoom;
        ImageGeometry::new(w, h, p).ok()
    }

    /// The tone map of the settings (rebuilt only when they change: it
    /// holds the colormap's table).
    fn tone_map(&mut self) -> Result<(), String> {
        let window = self.settings.window.unwrap_or((0.0, 1.0));
        let (gamma, colormap) = (self.settings.gamma, self.settings.colormap);
        if self
            .tone
            .as_ref()
            .is_some_and(|(_, w, g, c)| *w == window && *g == gamma && *c == colormap)
        {
            return Ok(());
        }
        let tone = ToneMap::new(window, gamma, colormap).map_err(|e| format!("tone map: {e}"))?;
        self.tone = Some((tone, window, gamma, colormap));
        Ok(())
    }

    /// Fills the frame's scene: the built model, smoothing (and baked
    /// lights) with the settings' per-frame weights, so the terms on
    /// screen always serve it while new ones are being built. Allocates
    /// nothing after the first frame.
    fn update_frame_scene(&mut self) {
        let Some(b) = &self.built else { return };
        let s = &self.settings;
        let fs = &mut self.frame_scene;
        fs.model = b.scene.model;
        fs.smoothing = b.scene.smoothing;
        fs.ambient = s.ambient;
        fs.diffuse = s.diffuse;
        fs.depth_cue = s.depth_cue;
        fs.lights.clear();
        if b.terms.terms().contains(&Term::Baked) {
            fs.lights.extend_from_slice(&b.scene.lights);
        } else {
            fs.lights.extend_from_slice(&s.lights);
        }
        // The environment lights SH frames only; its scaled projection is
        // rebuilt when the map or its strength changes, not per frame.
        let env = match (&self.env_loaded, fs.model) {
            (Some((_, sh, n)), ShadingModel::Sh { .. }) => Some((*n, s.environment_strength, sh)),
            _ => None,
        };
        let key = env.map(|(n, k, _)| (n, k));
        if key != self.env_applied {
            fs.environment = env.and_then(|(_, k, sh)| {
                let c = sh.coefficients().iter().map(|c| c * k).collect();
                ShLighting::from_coefficients(sh.order(), c).ok()
            });
            self.env_applied = key;
        }
    }

    /// Renders a frame when anything it depends on changed (or `force`);
    /// returns the time that took (the renderer's part of the frame, with
    /// any renderer rebuild, upload or auto-window readback it needed).
    fn render_if_needed(&mut self, ctx: &egui::Context, rect: Rect, force: bool) -> Duration {
        let t = Instant::now();
        let before = self.stats.rendered;
        self.render_step(ctx, rect, force);
        if self.stats.rendered > before {
            t.elapsed()
        } else {
            Duration::ZERO
        }
    }

    fn render_step(&mut self, ctx: &egui::Context, rect: Rect, force: bool) {
        let preview = self.preview_scale();
        let Some(geometry) = self.geometry(rect, ctx.pixels_per_point(), preview) else {
            return;
        };
        self.ensure_frames(geometry);
        if let Err(e) = self.tone_map() {
            self.error = Some(e);
            return;
        }
        let (Some(b), Some(frames)) = (&self.built, &self.frames) else {
            return;
        };
        let s = &self.settings;
        let mut lights = [[0.0; 4]; MAX_LIGHTS];
        for (k, l) in lights.iter_mut().zip(&s.lights) {
            let d = l.direction;
            *k = [d.x, d.y, d.z, l.intensity];
        }
        let environment = match (&self.env_loaded, b.scene.model) {
            (Some((_, _, n)), ShadingModel::Sh { .. }) => Some((*n, s.environment_strength)),
            _ => None,
        };
        let key = FrameKey {
            generation: b.generation,
            gpu: frames.is_gpu(),
            orientation: self.orientation.quaternion().to_array(),
            geometry,
            lights,
            light_count: s.lights.len().min(MAX_LIGHTS),
            environment,
            ambient: s.ambient,
            diffuse: s.diffuse,
            depth_cue: s.depth_cue,
            window: s.window.unwrap_or((0.0, 1.0)),
            gamma: s.gamma,
            colormap: s.colormap,
        };
        if !force && self.last_key == Some(key) && !frames.build_finished() {
            return;
        }
        self.update_frame_scene();
        let Some(b) = &self.built else { return };
        if let Err(e) = b.terms.weights(&self.frame_scene, &mut self.weights) {
            self.error = Some(format!("cannot weight the shading terms: {e}"));
            return;
        }
        let emission = b.terms.emission(&self.frame_scene, &self.weights);
        let view = match self.orientation.view() {
            Ok(v) => v,
            Err(e) => {
                self.error = Some(format!("view: {e}"));
                return;
            }
        };
        let tone = &self.tone.as_ref().expect("built by tone_map").0;
        let gpu = match (&self.gpu, &self.render_state) {
            (Some(g), Some(rs)) => Some((g, rs)),
            _ => None,
        };
        let frames = self.frames.as_mut().expect("ensured above");
        let input = FrameInput {
            geometry,
            view: &view,
            emission: &emission,
            tone,
        };
        let started = Instant::now();
        match frames.render(gpu, &mut self.native, ctx, input) {
            Ok(r) => {
                self.texture = Some(r.texture);
                self.last_key = Some(key);
                let now = Instant::now();
                self.stats.clock.tick(now);
                self.stats.render_cpu = r.render_cpu;
                self.stats.rendered += 1;
                // What was drawn: a preview only once its passes exist.
                let preview = preview.filter(|_| r.geometry == geometry);
                self.stats.preview = preview;
                self.stats.shown = r.geometry;
                let judging = self.settings.drag_preview == DragPreview::Auto && !self.auto_preview;
                if self.dragging && preview.is_none() && judging {
                    self.drag_frames += 1;
                    // The first frames of a drag may build passes; a later
                    // one is timed to its end (one wait per drag): too slow
                    // at full resolution, and drags preview from now on.
                    if self.drag_frames == AUTO_PREVIEW_FRAMES {
                        // The whole frame: render, tone map and upload on the
                        // CPU; record, submit and the GPU's work on the GPU.
                        if frames.wait(self.gpu.as_deref()).is_ok() {
                            let cost = started.elapsed();
                            self.auto_preview = cost.as_secs_f64() > 1.0 / AUTO_PREVIEW_FPS;
                        }
                    }
                }
                if let Some(t) = frames.timings(self.gpu.as_deref(), false) {
                    self.stats.passes = t;
                }
                if self.auto_window {
                    self.auto_window = false;
                    self.auto_window_now();
                    ctx.request_repaint();
                }
            }
            Err(e) if frames.is_gpu() => {
                // The GPU cannot take this frame (a limit, memory): the CPU renders it.
                let generation = b.generation;
                self.gpu_refused = Some((generation, e));
                self.frames = None;
                self.last_key = None;
                ctx.request_repaint();
            }
            Err(e) => {
                self.error = Some(format!("rendering failed: {e}"));
            }
        }
    }

    /// Sets the window to the percentiles of the last frame (a readback on the GPU).
    fn auto_window_now(&mut self) {
        let gpu = self.gpu.clone();
        let Some(frames) = self.frames.as_mut() else { return };
        match frames.read_image(gpu.as_deref(), &mut self.readback) {
            Ok(()) => {
                let (lo, hi) = AUTO_PERCENTILES;
                self.settings.window = Some(percentile_window(self.readback.data(), lo, hi));
            }
            Err(e) => self.error = Some(format!("auto window: cannot read the frame back: {e}")),
        }
    }

    /// Polls the worker and starts a rebuild when the settings need one.
    fn housekeeping(&mut self, ctx: &egui::Context) {
        while let Some(done) = self.worker.poll() {
            match done {
                Ok(p) => self.install(p),
                Err(f) if f.generation == self.generation => {
                    // The loader's errors start with the file's name already.
                    let what = match self.loading.take() {
                        Some(src) if f.message.contains(&src.describe()) => "cannot load the volume: ".to_string(),
                        Some(src) => format!("cannot load {}: ", src.describe()),
                        None => String::new(),
                    };
                    self.error = Some(format!("{what}{}", f.message));
                }
                Err(_) => {}
            }
        }
        if let Some((path, result)) = self.env.poll() {
            match result {
                Ok(sh) if self.settings.environment.as_ref() == Some(&path) => {
                    self.env_loads += 1;
                    self.env_loaded = Some((path, sh, self.env_loads));
                }
                Ok(_) => {}
                Err(e) => {
                    self.env_loaded = None;
                    self.error = Some(format!("cannot use the environment map: {e}"));
                }
            }
        }
        if self.settings.environment != self.env_requested {
            self.env_requested = self.settings.environment.clone();
            match &self.settings.environment {
                Some(path) => self.env.start(path, ctx),
                None => {
                    self.env = EnvLoader::default();
                    self.env_loaded = None;
                }
            }
        }
        let key = self.settings.build_key();
        if self.built.is_some() && !self.light_dragging && self.requested.as_ref() != Some(&key) {
            if let Some(b) = &self.built {
                let volume = JobVolume::Loaded(Arc::clone(&b.volume), b.source.clone());
                self.submit(volume);
            }
        }
        if self.busy() {
            ctx.request_repaint_after(Duration::from_millis(100));
        }
        // An empty list collects without allocating.
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        });
        for file in dropped {
            self.file_field = file.display().to_string();
            self.open(VolumeSource::File(file));
        }
    }

    /// The view and zoom of a newly opened volume (the lights stay: the
    /// side panel resets them).
    fn reset_view(&mut self) {
        self.orientation = self.home;
        self.zoom = 1.0;
    }

    /// One light, the default one of the default view.
    fn reset_lights(&mut self) {
        self.settings.lights = vec![default_light(&fvr_core::defaults::view())];
        self.settings.selected_light = 0;
    }

    /// Left-drag rotates, right- or shift-drag moves the light, scroll
    /// zooms, double-click resets.
    fn interact(&mut self, ui: &mut egui::Ui, rect: Rect) {
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        if response.double_clicked() {
            self.reset_view();
        }
        let shift = ui.input(|i| i.modifiers.shift);
        let light_drag =
            response.dragged_by(PointerButton::Secondary) || (shift && response.dragged_by(PointerButton::Primary));
        self.light_dragging = light_drag;
        let scrolling = response.contains_pointer() && ui.input(|i| i.smooth_scroll_delta.y != 0.0);
        let moving = response.dragged() || scrolling || self.synthetic_drag;
        if moving != self.dragging {
            self.drag_frames = 0;
        }
        self.dragging = moving;
        if response.dragged() {
            if let Some(pos) = response.interact_pointer_pos() {
                let prev = pos - response.drag_delta();
                let c = rect.center();
                let radius = 0.5 * rect.width().min(rect.height());
                let from = disc_point([prev.x, prev.y], [c.x, c.y], radius);
                let to = disc_point([pos.x, pos.y], [c.x, c.y], radius);
                if light_drag {
                    let i = self.settings.selected_light.min(self.settings.lights.len() - 1);
                    let l = &mut self.settings.lights[i];
                    l.direction = self.orientation.drag_light(l.direction, from, to);
                } else if response.dragged_by(PointerButton::Primary) {
                    self.orientation.drag(from, to);
                }
            }
        }
        if response.contains_pointer() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.zoom = (self.zoom * (f64::from(scroll) * 0.003).exp()).clamp(0.05, 50.0);
            }
        }
    }

    /// The lights as a small gizmo at the image's top-right corner: each
    /// direction's projection on the image, a filled end when the light is
    /// on the viewer's side; the selected light (the one a right-drag
    /// moves) bright, the others dim.
    fn light_gizmo(&self, painter: &egui::Painter, rect: Rect) {
        let r = 26.0;
        let c = Pos2::new(rect.right() - r - 12.0, rect.top() + r + 12.0);
        painter.circle_filled(c, r + 4.0, Color32::from_black_alpha(110));
        painter.circle_stroke(c, r, Stroke::new(1.0, Color32::from_gray(160)));
        let selected = self.settings.selected_light.min(self.settings.lights.len() - 1);
        // The selected light last: drawn on top.
        let order = (0..self.settings.lights.len())
            .filter(|&i| i != selected)
            .chain(std::iter::once(selected));
        for i in order {
            let l = self.orientation.to_camera(self.settings.lights[i].direction);
            let tip = c + Vec2::new(l.x as f32, -l.y as f32) * r;
            let colour = if i == selected {
                Color32::from_rgb(255, 210, 60)
            } else {
                Color32::from_rgb(150, 130, 70)
            };
            painter.line_segment([c, tip], Stroke::new(2.0, colour));
            if l.z >= 0.0 {
                painter.circle_filled(tip, 4.5, colour);
            } else {
                painter.circle_stroke(tip, 4.5, Stroke::new(1.5, colour));
            }
        }
        painter.text(
            Pos2::new(c.x, c.y + r + 6.0),
            Align2::CENTER_TOP,
            "light",
            FontId::proportional(11.0),
            Color32::from_gray(200),
        );
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.heading("fvr");
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.file_field)
                    .hint_text("volume file (or drop one)")
                    .desired_width(150.0),
            );
            if ui.button("Open").clicked() && !self.file_field.trim().is_empty() {
                let path = PathBuf::from(self.file_field.trim());
                self.open(VolumeSource::File(path));
            }
        });
        if ui.button("Bundled head").clicked() {
            self.open(VolumeSource::Bundled);
        }
        if let Some(e) = &self.error {
            ui.colored_label(Color32::from_rgb(255, 110, 100), e);
            if ui.small_button("dismiss").clicked() {
                self.error = None;
            }
        }
        if self.worker.busy() {
            let p = self.worker.progress();
            ui.add(egui::ProgressBar::new(p.fraction).text(format!(
                "preprocessing: {} {:.0}%",
                p.stage,
                100.0 * p.fraction
            )));
        }
        ui.separator();

        let s = &mut self.settings;
        let model_name = MODELS.iter().find(|(m, _)| *m == s.model).map_or("?", |(_, n)| n);
        egui::ComboBox::from_label("shading")
            .selected_text(model_name)
            .show_ui(ui, |ui| {
                for (m, n) in MODELS {
                    ui.selectable_value(&mut s.model, m, n);
                }
            });
        if s.model == ShadingModel::Gchs {
            ui.checkbox(&mut s.relightable, "relightable (18 term volumes)");
        }
        if s.baked() {
            ui.small("baked for the light: moving it rebuilds the term volumes");
        }
        let shaded = s.model.is_shaded();
        ui.add_enabled(shaded, egui::Slider::new(&mut s.ambient, 0.0..=2.0).text("ambient ka"));
        ui.add_enabled(
            shaded,
            egui::Slider::new(&mut s.diffuse, 0.0..=50.0)
                .logarithmic(true)
                .text("diffuse kd"),
        );
        ui.add(egui::Slider::new(&mut s.depth_cue, 0.0..=1.0).text("depth cue"));
        let mut smoothing = s
            .smoothing
            .or(self.built.as_ref().map(|b| b.scene.smoothing))
            .unwrap_or(1.0);
        ui.horizontal(|ui| {
            let label = ui.label("gradient smoothing");
            let r = ui
                .add_enabled(
                    shaded,
                    egui::DragValue::new(&mut smoothing).speed(0.02).range(0.0..=20.0),
                )
                .labelled_by(label.id);
            // Only on release: every value would be a rebuild.
            if (r.changed() && !r.dragged()) || r.drag_stopped() {
                s.smoothing = Some(smoothing);
            }
        });
        ui.separator();
        self.lights_ui(ui, shaded);
        ui.separator();

        let s = &mut self.settings;
        let kernel_name = s.kernel.map_or("by tolerance".to_string(), |k| k.to_string());
        egui::ComboBox::from_label("kernel")
            .selected_text(kernel_name)
            .show_ui(ui, |ui| {
                ui.selectable_value(&mut s.kernel, None, "by tolerance");
                for k in KERNELS {
                    ui.selectable_value(&mut s.kernel, Some(k), k.to_string());
                }
            });
        if s.kernel.is_none() {
            egui::ComboBox::from_label("tolerance")
                .selected_text(format!("{:e}", s.tolerance))
                .show_ui(ui, |ui| {
                    for t in TOLERANCES {
                        ui.selectable_value(&mut s.tolerance, t, format!("{t:e}"));
                    }
                });
        }
        ui.separator();

        let (mut lo, mut hi) = s.window.unwrap_or((0.0, 1.0));
        let (mut level, mut width) = (0.5 * (lo + hi), hi - lo);
        let speed = f64::from(width.abs().max(1e-6)) * 0.005;
        let mut changed = false;
        ui.horizontal(|ui| {
            changed |= ui
                .add(egui::DragValue::new(&mut level).speed(speed).prefix("level "))
                .changed();
            changed |= ui
                .add(egui::DragValue::new(&mut width).speed(speed).prefix("width "))
                .changed();
        });
        if changed && width > 0.0 {
            lo = level - 0.5 * width;
            hi = level + 0.5 * width;
            if hi > lo {
                s.window = Some((lo, hi));
            }
        }
        let auto = ui
            .button("Auto window")
            .on_hover_text("the 0.5 and 99.5 percentiles of the frame");
        ui.add(
            egui::Slider::new(&mut s.gamma, 0.2..=5.0)
                .logarithmic(true)
                .text("gamma"),
        );
        egui::ComboBox::from_label("colormap")
            .selected_text(s.colormap.name())
            .show_ui(ui, |ui| {
                for c in Colormap::ALL {
                    ui.selectable_value(&mut s.colormap, c, c.name());
                }
            });
        ui.separator();

        ui.horizontal(|ui| {
            ui.label("backend");
            ui.radio_value(&mut s.backend, Backend::Auto, "auto");
            ui.radio_value(&mut s.backend, Backend::Cpu, "CPU");
            ui.radio_value(&mut s.backend, Backend::Gpu, "GPU");
        });
        egui::ComboBox::from_label("render scale")
            .selected_text(format!("{:.0}%", 100.0 * s.render_scale))
            .show_ui(ui, |ui| {
                for r in [1.0, 0.75, 0.5, 0.25] {
                    ui.selectable_value(&mut s.render_scale, r, format!("{:.0}%", 100.0 * r));
                }
            });
        let preview_name = |p: DragPreview| match p {
            DragPreview::Auto => "auto (50% below 30 fps)".to_string(),
            DragPreview::Off => "off (full resolution)".to_string(),
            DragPreview::Scale(f) => format!("{:.0}%", 100.0 * f),
        };
        egui::ComboBox::from_label("while dragging")
            .selected_text(preview_name(s.drag_preview))
            .show_ui(ui, |ui| {
                for p in [
                    DragPreview::Auto,
                    DragPreview::Off,
                    DragPreview::Scale(0.5),
                    DragPreview::Scale(0.25),
                ] {
                    ui.selectable_value(&mut s.drag_preview, p, preview_name(p));
                }
            })
            .response
            .on_hover_text("the resolution of frames while the mouse drags; the frame after the drag refines");
        if ui
            .button("Reset view")
            .on_hover_text("or double-click the image")
            .clicked()
        {
            self.reset_view();
        }
        if auto.clicked() {
            self.auto_window_now();
        }
        ui.separator();
        self.export_ui(ui);
        ui.separator();
        ui.small("left-drag: rotate · right- or shift-drag: light · scroll: zoom · double-click: reset");
        for n in &self.notes {
            ui.small(n);
        }
    }

    /// The lights (select the one a right-drag moves, intensities, add,
    /// remove, reset) and the environment map.
    fn lights_ui(&mut self, ui: &mut egui::Ui, shaded: bool) {
        let s = &mut self.settings;
        let mut reset = false;
        ui.add_enabled_ui(shaded, |ui| {
            ui.label("lights (right-drag moves the selected one)");
            let mut remove = None;
            let n = s.lights.len();
            for (i, l) in s.lights.iter_mut().enumerate() {
                ui.horizontal(|ui| {
                    // Narrow enough for the panel's default width with the "x".
                    ui.spacing_mut().slider_width = 90.0;
                    ui.radio_value(&mut s.selected_light, i, format!("{}", i + 1));
                    ui.add(egui::Slider::new(&mut l.intensity, 0.0..=4.0).text("intensity"));
                    if n > 1 && ui.small_button("x").on_hover_text("remove this light").clicked() {
                        remove = Some(i);
                    }
                });
            }
            if let Some(i) = remove {
                s.lights.remove(i);
                s.selected_light = s.selected_light.min(s.lights.len() - 1);
            }
            ui.horizontal(|ui| {
                if s.lights.len() < MAX_LIGHTS && ui.button("Add light").clicked() {
                    // Opposite the selected one, dimmer: a fill light.
                    let from = *s.selected();
                    s.lights.push(Light {
                        direction: -from.direction,
                        intensity: 0.5 * from.intensity,
                    });
                    s.selected_light = s.lights.len() - 1;
                }
                reset = ui.button("Reset lights").clicked();
            });
        });
        if reset {
            self.reset_lights();
        }
        let s = &mut self.settings;
        let sh = matches!(s.model, ShadingModel::Sh { .. });
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.env_field)
                    .hint_text("environment map (.exr)")
                    .desired_width(150.0),
            );
            if ui.button("Load").clicked() && !self.env_field.trim().is_empty() {
                s.environment = Some(PathBuf::from(self.env_field.trim()));
            }
            if s.environment.is_some() && ui.small_button("x").on_hover_text("no environment map").clicked() {
                s.environment = None;
            }
        });
        if s.environment.is_some() {
            ui.add_enabled(
                sh,
                egui::Slider::new(&mut s.environment_strength, 0.0..=4.0).text("environment"),
            );
            let state = if self.env.busy() {
                "reading the environment map..."
            } else if self.env_loaded.is_none() {
                "no environment map in use"
            } else if sh {
                "the environment map lights the SH bands"
            } else {
                "the environment map lights SH shading only"
            };
            ui.small(state);
        }
    }

    /// Saving the frame on screen.
    fn export_ui(&mut self, ui: &mut egui::Ui) {
        let mut save = None;
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.export_field)
                    .hint_text("out.png, .exr or .npy")
                    .desired_width(150.0),
            );
            if ui
                .button("Export")
                .on_hover_text(".png: the colours on screen; .exr, .npy: the projection's f32 values")
                .clicked()
                && !self.export_field.trim().is_empty()
            {
                save = Some(PathBuf::from(self.export_field.trim()));
            }
        });
        if let Some(path) = save {
            // The outcome shows as the message or the error.
            let _ = self.export(&path);
        }
        if let Some(m) = &self.message {
            ui.small(m);
        }
    }

    fn status(&self, ui: &mut egui::Ui) {
        let line = self.status_text();
        // One line, cut at the window's edge: a status bar whose height
        // changed with its text would resize the image (new passes).
        ui.add(egui::Label::new(egui::RichText::new(line).small()).truncate());
    }

    /// The status bar's text: frame rate, drag preview, per-pass times,
    /// backend and adapter, term set, kernel, spectral memory, predicted error.
    pub fn status_text(&self) -> String {
        let now = Instant::now();
        let mut line = format!("{:.0} fps", self.stats.clock.fps(now));
        if let Some(f) = self.stats.preview {
            line.push_str(&format!(
                " | dragging: {:.0}% resolution preview, refines when the mouse stops",
                100.0 * f
            ));
        }
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        match self.stats.passes {
            PassTimes::None => {}
            PassTimes::Cpu(t) => line.push_str(&format!(
                " | CPU frame {:.2} ms (slice {:.2}, inverse FFT {:.2}, finish {:.2})",
                ms(t.total()),
                ms(t.slice),
                ms(t.inverse_fft),
                ms(t.finish)
            )),
            PassTimes::Gpu(t) => line.push_str(&format!(
                " | GPU {:.2} ms (slice {:.2}, inverse FFT {:.2}, finish {:.2}, tone map {:.2})",
                ms(t.total()),
                ms(t.slice),
                ms(t.inverse_fft),
                ms(t.finish),
                ms(t.tone_map)
            )),
        }
        line.push_str(&format!(" | viewer {:.2} ms", ms(self.stats.overhead)));
        if let Some(c) = self.stats.frame_cpu {
            line.push_str(&format!(" (egui frame {:.2} ms)", c * 1e3));
        }
        let backend = match (&self.frames, &self.gpu) {
            (Some(Frames::Gpu(_)), Some(g)) => format!("GPU: {}", g.adapter_info().name),
            (Some(Frames::Cpu(_)), _) => {
                let why = match (&self.gpu_refused, self.gpu_choice()) {
                    (Some((_, e)), _) => format!(" (GPU refused: {e})"),
                    (None, Err(e)) if self.settings.backend == Backend::Auto => format!(" (auto: {e})"),
                    (None, Err(e)) => format!(" ({e})"),
                    _ => String::new(),
                };
                format!("CPU, {} threads{why}", cpu_threads())
            }
            _ => "no frames yet".into(),
        };
        line.push_str(" | ");
        line.push_str(&backend);
        if let Some(b) = &self.built {
            let gpu_bytes = match &self.frames {
                Some(Frames::Gpu(f)) => format!(", {:.1} MiB on the GPU", f.bytes() as f64 / (1 << 20) as f64),
                _ => String::new(),
            };
            line.push_str(&format!(
                " | {} | {}, sigma {}, spectrum {:.1} MiB{gpu_bytes}, predicted error {:.1e} | built in {:.1} s",
                b.terms.describe(),
                b.plan.kernel.describe(),
                b.plan.sigma,
                b.spectrum.bytes() as f64 / (1 << 20) as f64,
                b.plan.predicted_error,
                b.elapsed.as_secs_f64(),
            ));
        }
        if self.frames.as_ref().is_some_and(Frames::building) {
            line.push_str(" | building the frame passes for the new image size");
        }
        line
    }

    /// `fvr view --screenshot --drag`: every frame until the last turns the
    /// view as a left-drag does (so the drag preview applies); then the
    /// drag ends and the refined frame is the one saved.
    fn screenshot_drag(&mut self) {
        let ready = !self.worker.busy() && self.built.is_some() && self.has_image();
        let Some(shot) = &mut self.shot else { return };
        if !shot.drag || shot.released || !ready {
            return;
        }
        if shot.rendered + 1 >= shot.frames {
            shot.released = true;
            self.synthetic_drag = false;
            return;
        }
        self.synthetic_drag = true;
        self.orientation
            .drag(glam::DVec2::ZERO, glam::DVec2::new(ORBIT_STEP, 0.0));
    }

    /// `fvr view --screenshot`: counts frames, asks for the screenshot,
    /// saves it and closes the window.
    fn screenshot_step(&mut self, ctx: &egui::Context, rendered: bool, render: Duration, overhead: Duration) {
        let failed = self
            .error
            .clone()
            .filter(|_| self.built.is_none() || self.loading.is_none() && !self.has_image());
        let preview = self.stats.preview;
        let backend = self.backend_in_use().unwrap_or("no backend");
        let (image_rect, ppp) = (self.image_rect, ctx.pixels_per_point());
        let Some(shot) = &mut self.shot else { return };
        ctx.request_repaint();
        if let Some(e) = failed {
            if let Ok(mut o) = self.outcome.lock() {
                o.get_or_insert(Err(ViewerError::NoImage(e)));
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        }
        if rendered && !self.worker.busy() && !shot.requested {
            let now = Instant::now();
            // The first frame builds the renderer and windows the image:
            // setup, not a frame; the figures start after it.
            if shot.first.is_some() {
                shot.render_total += render;
                shot.overhead_total += overhead;
            }
            if shot.drag && !shot.released && shot.first.is_some() {
                shot.drag_first.get_or_insert(now);
                shot.drag_last = Some(now);
                shot.drag_frames += 1;
                if preview.is_some() {
                    shot.preview_frames += 1;
                }
            }
            shot.first.get_or_insert(now);
            shot.rendered += 1;
            if shot.rendered >= shot.frames {
                shot.requested = true;
                let slot = Arc::clone(&shot.image);
                let repaint = ctx.clone();
                ctx.request_screenshot(move |image| {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(image);
                    }
                    repaint.request_repaint();
                });
            }
        }
        let image = shot.image.lock().ok().and_then(|mut s| s.take());
        if let Some(image) = image {
            let elapsed = shot.first.map_or(Duration::ZERO, |t| t.elapsed());
            let n = shot.rendered.max(2) - 1;
            let drag = match (shot.drag_first, shot.drag_last) {
                (Some(a), Some(b)) if shot.drag_frames > 1 && b > a => format!(
                    "; dragging: {} frames at {:.1} fps ({} at the drag preview's resolution), then 1 refined",
                    shot.drag_frames,
                    f64::from(shot.drag_frames - 1) / b.duration_since(a).as_secs_f64(),
                    shot.preview_frames,
                ),
                _ => String::new(),
            };
            // A screenshot of a blank image area is a failure, not a picture.
            let spread = luminance_spread(&image, image_rect, ppp);
            let blank = (spread < MIN_SCREENSHOT_SPREAD).then(|| {
                ViewerError::NoImage(format!(
                    "the image area of the window is blank (luminance std {spread:.2} levels, below {MIN_SCREENSHOT_SPREAD})"
                ))
            });
            let result = save_png(&shot.path, &image).and_then(|()| blank.map_or(Ok(()), Err)).map(|()| {
                format!(
                    "fvr view: wrote {} ({}x{}, {backend} frames, image area luminance std {spread:.1} levels): {} frames in {:.2} s, {:.1} fps{drag}; renderer {:.2} ms/frame (wall time of its CPU side), viewer {:.3} ms/frame (UI without the renderer)",
                    shot.path.display(),
                    image.size[0],
                    image.size[1],
                    shot.rendered,
                    elapsed.as_secs_f64(),
                    if elapsed.is_zero() { 0.0 } else { f64::from(n) / elapsed.as_secs_f64() },
                    shot.render_total.as_secs_f64() * 1e3 / f64::from(n),
                    shot.overhead_total.as_secs_f64() * 1e3 / f64::from(n),
                )
            });
            if let Ok(mut o) = self.outcome.lock() {
                *o = Some(result);
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }
}

/// A screenshot whose image area varies less than this (luminance std in
/// 8-bit levels) shows no rendering.
const MIN_SCREENSHOT_SPREAD: f64 = 2.0;

/// Standard deviation of the luminance (8-bit levels) of `image`'s pixels
/// inside `rect` (points, `ppp` pixels per point).
fn luminance_spread(image: &egui::ColorImage, rect: Rect, ppp: f32) -> f64 {
    let [w, h] = image.size;
    let x0 = ((rect.min.x * ppp).max(0.0) as usize).min(w);
    let x1 = ((rect.max.x * ppp).max(0.0) as usize).min(w);
    let y0 = ((rect.min.y * ppp).max(0.0) as usize).min(h);
    let y1 = ((rect.max.y * ppp).max(0.0) as usize).min(h);
    let (mut n, mut sum, mut sum2) = (0.0f64, 0.0f64, 0.0f64);
    for y in y0..y1 {
        for p in &image.pixels[y * w + x0..y * w + x1] {
            let [r, g, b, _] = p.to_srgba_unmultiplied();
            let l = 0.2126 * f64::from(r) + 0.7152 * f64::from(g) + 0.0722 * f64::from(b);
            n += 1.0;
            sum += l;
            sum2 += l * l;
        }
    }
    if n < 2.0 {
        return 0.0;
    }
    let mean = sum / n;
    (sum2 / n - mean * mean).max(0.0).sqrt()
}

fn cpu_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Writes the window's pixels as an 8-bit RGBA PNG.
fn save_png(path: &std::path::Path, image: &egui::ColorImage) -> Result<(), ViewerError> {
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|p| p.to_srgba_unmultiplied()).collect();
    let err = |message: String| ViewerError::Screenshot {
        path: path.to_path_buf(),
        message,
    };
    let buffer = image::RgbaImage::from_raw(image.size[0] as u32, image.size[1] as u32, bytes)
        .ok_or_else(|| err("the screenshot's size does not match its pixels".into()))?;
    buffer.save(path).map_err(|e| err(e.to_string()))
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.show(ui, frame.info().cpu_usage);
    }
}

impl ViewerApp {
    /// One frame of the viewer in `ui` (the whole window); `frame_cpu` is
    /// the host's CPU time of the previous frame, for the status bar.
    pub fn show(&mut self, ui: &mut egui::Ui, frame_cpu: Option<f32>) {
        let t0 = Instant::now();
        self.stats.frame_cpu = frame_cpu;
        let ctx = ui.ctx().clone();
        self.housekeeping(&ctx);

        egui::Panel::bottom("fvr status").show(ui, |ui| self.status(ui));
        egui::Panel::left("fvr controls")
            .resizable(true)
            .default_size(250.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.controls(ui));
            });
        let mut render = Duration::ZERO;
        let mut rendered = false;
        egui::CentralPanel::no_frame().show(ui, |ui| {
            let rect = ui.available_rect_before_wrap();
            self.image_rect = rect;
            self.screenshot_drag();
            self.interact(ui, rect);
            let before = self.stats.rendered;
            render = self.render_if_needed(&ctx, rect, self.shot.is_some());
            rendered = self.stats.rendered > before;
            let painter = ui.painter_at(rect);
            painter.rect_filled(rect, 0.0, Color32::BLACK);
            if let Some(tex) = self.texture {
                let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
                painter.image(tex, rect, uv, Color32::WHITE);
                self.light_gizmo(&painter, rect);
            } else {
                let what = match &self.loading {
                    Some(src) => format!("loading {}", src.describe()),
                    None => "no volume".to_string(),
                };
                painter.text(
                    rect.center(),
                    Align2::CENTER_CENTER,
                    what,
                    FontId::proportional(16.0),
                    Color32::GRAY,
                );
            }
            if self.worker.busy() && self.texture.is_some() {
                let p = self.worker.progress();
                let bar = Rect::from_min_size(
                    rect.left_bottom() + Vec2::new(12.0, -30.0),
                    Vec2::new(rect.width().min(420.0) - 24.0, 18.0),
                );
                ui.put(
                    bar,
                    egui::ProgressBar::new(p.fraction).text(format!(
                        "rebuilding: {} {:.0}%",
                        p.stage,
                        100.0 * p.fraction
                    )),
                );
            }
        });
        // Frames not rendered while the image changes continuously still
        // get their GPU timestamps once it settles.
        if !rendered {
            let gpu = self.gpu.clone();
            if let Some(t) = self.frames.as_mut().and_then(|f| f.timings(gpu.as_deref(), true)) {
                self.stats.passes = t;
            }
        }
        let overhead = t0.elapsed().saturating_sub(render);

        if rendered {
            self.stats.overhead = overhead;
        }
        self.screenshot_step(&ctx, rendered, render, overhead);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_uniform_image_area_is_blank_and_a_ramp_is_not() {
        let (w, h) = (40, 30);
        let uniform = egui::ColorImage::new([w, h], vec![Color32::from_gray(90); w * h]);
        let ramp_pixels = (0..w * h).map(|i| Color32::from_gray((i % w * 6) as u8)).collect();
        let ramp = egui::ColorImage::new([w, h], ramp_pixels);
        // The area: columns 10.. (points at 2 pixels per point), every row.
        let rect = Rect::from_min_max(Pos2::new(5.0, 0.0), Pos2::new(20.0, 15.0));
        assert!(luminance_spread(&uniform, rect, 2.0) < 1e-9);
        // Grey levels 60..234 in steps of 6 across 30 columns: std 6 * sqrt((30^2 - 1)/12).
        let want = 6.0 * ((30.0f64 * 30.0 - 1.0) / 12.0).sqrt();
        let got = luminance_spread(&ramp, rect, 2.0);
        assert!((got - want).abs() < 0.2, "{got} vs {want}");
        assert!(got > MIN_SCREENSHOT_SPREAD);
        // An empty area is blank, not a panic.
        assert_eq!(luminance_spread(&ramp, Rect::NOTHING, 2.0), 0.0);
    }
}
