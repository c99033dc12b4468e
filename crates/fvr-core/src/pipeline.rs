//! The library's entry point: a volume and a shading scene in, renderers
//! for any image geometry out.
//!
//! [`Fvr`] gathers what the preprocessing needs (the scene, the plan's
//! request, an optional spectral cache) and [`Fvr::prepare`] runs it once:
//! the term set, the plan, the term volumes, their spectrum in the plan's
//! precision (or the cache's copy), the frame margin's share of the
//! tolerance. The [`Prepared`] scene then gives a [`FrameRenderer`] per
//! image geometry; a frame is one call, relighting another.
//!
//! ```no_run
//! use fvr_core::pipeline::Fvr;
//! use fvr_core::shading::{Light, Scene};
//! use fvr_core::{DVec3, ImageGeometry, View};
//! # fn main() -> fvr_core::Result<()> {
//! let volume = fvr_core::io::load_volume("head.nii.gz".as_ref(), &Default::default())?;
//! let scene = Scene::sh(2).light(Light::towards(1.0, 1.0, 1.0)).depth_cue(0.25);
//! let prepared = Fvr::new(&volume).scene(scene).tolerance(1e-3).prepare(|p| eprintln!("{p}"))?;
//! let mut renderer = prepared.renderer(ImageGeometry::covering(512, 512, volume.bounding_radius())?)?;
//! let image = renderer.render(&View::looking(DVec3::new(0.5, -1.0, -0.45))?)?;
//! # let _ = image; Ok(()) }
//! ```

use std::fmt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::cache::{CacheError, CacheKey, Evicted, Expected, Lookup, SpectralCache, Stored};
use crate::error::Result;
use crate::geometry::{ImageGeometry, View};
use crate::gradient::{smoothed_gradient, Gradient};
use crate::image::Image;
use crate::kernel::KernelChoice;
use crate::plan::{Crop, PlanRequest, Precision, RenderPlan};
use crate::real::Real;
use crate::renderer::{FrameGrid, FrameTimings, RenderError, Renderer, TermWeight};
use crate::shading::{AutoDiffuse, AutoNoiseFloor, Light, Scene, Term, TermSet};
use crate::simd::SimdLevel;
use crate::spectrum::{self, SpectralVolume};
use crate::volume::{PlaneSource, Volume};

/// What a scene needs before its first frame, gathered by builder calls;
/// [`Fvr::prepare`] does the work.
#[derive(Debug, Clone)]
pub struct Fvr<'a> {
    volume: &'a Volume,
    scene: Scene,
    relightable: bool,
    auto_diffuse: bool,
    auto_noise_floor: bool,
    request: PlanRequest,
    cache: Option<SpectralCache>,
    store_in_background: bool,
}

impl<'a> Fvr<'a> {
    /// Plain FVR of `volume` (the X-ray image of its values) with the
    /// default plan (relative error 2e-3, see [`crate::plan`]).
    pub fn new(volume: &'a Volume) -> Self {
        let s = volume.spacing();
        Self {
            volume,
            scene: Scene::unshaded(s[0].min(s[1]).min(s[2])),
            relightable: false,
            auto_diffuse: false,
            auto_noise_floor: false,
            request: PlanRequest::default(),
            cache: None,
            store_in_background: false,
        }
    }

    /// The shading scene (model, lights, weights, depth cue).
    pub fn scene(mut self, scene: Scene) -> Self {
        self.scene = scene;
        self
    }

    /// GCHS with term volumes that serve any light (14 instead of one baked
    /// volume); other models are relightable anyway.
    pub fn relightable(mut self, on: bool) -> Self {
        self.relightable = on;
        self
    }

    /// Replace the scene's diffuse weight `kd` by the volume's balanced one,
    /// [`AutoDiffuse`] (`0.3 mean f / (S_mean mean |grad_s f|)`), computed from the
    /// gradient the term volumes are built from (shaded models only; the
    /// value used is in [`PrepareReport::diffuse`] and the prepared scene).
    pub fn auto_diffuse(mut self, on: bool) -> Self {
        self.auto_diffuse = on;
        self
    }

    /// Replace the scene's gradient noise floor by the one measured on the
    /// volume's background, [`AutoNoiseFloor`] (shaded models only; 0 for
    /// a background without noise; the value used is in
    /// [`PrepareReport::noise_floor`] and the prepared scene). A kd auto
    /// balances the floored gradient.
    pub fn auto_noise_floor(mut self, on: bool) -> Self {
        self.auto_noise_floor = on;
        self
    }

    /// The relative error the plan must meet.
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.request.tolerance = Some(tolerance);
        self
    }

    /// A fixed kernel instead of the tolerance's choice.
    pub fn kernel(mut self, kernel: KernelChoice) -> Self {
        self.request.kernel = Some(kernel);
        self
    }

    /// A fixed oversampling factor.
    pub fn oversampling(mut self, sigma: f64) -> Self {
        self.request.oversampling = Some(sigma);
        self
    }

    /// A fixed precision instead of the tolerance's choice.
    pub fn precision(mut self, precision: Precision) -> Self {
        self.request.precision = Some(precision);
        self
    }

    /// The most bytes the spectrum may take.
    pub fn memory_limit(mut self, bytes: u64) -> Self {
        self.request.memory_limit = bytes;
        self
    }

    /// Keep only the band images of a pixel size show ([`Crop`]).
    pub fn crop(mut self, crop: Option<Crop>) -> Self {
        self.request.crop = crop;
        self
    }

    /// The whole plan request at once (its depth cue is the scene's).
    pub fn request(mut self, request: PlanRequest) -> Self {
        self.request = request;
        self
    }

    /// Read the spectrum from `cache` when it holds a valid entry for this
    /// scene and plan, and store it there otherwise (`None`: no cache).
    pub fn cache(mut self, cache: impl Into<Option<SpectralCache>>) -> Self {
        self.cache = cache.into();
        self
    }

    /// Write a newly built spectrum to the cache on a thread of its own,
    /// so the first frame need not wait for it: [`Fvr::prepare`] returns as
    /// soon as the spectrum is built, its report's cache outcome is
    /// [`CacheOutcome::Storing`], and [`Prepared::finish_cache`] waits for
    /// the entry (dropping the last clone of the [`Prepared`] scene waits
    /// too, so the entry is complete before the scene goes). Off by default:
    /// the entry is written before `prepare` returns.
    pub fn store_in_background(mut self, on: bool) -> Self {
        self.store_in_background = on;
        self
    }

    /// The plan request so far (its depth cue is replaced by the scene's
    /// when planning).
    pub fn plan_request(&self) -> &PlanRequest {
        &self.request
    }

    /// The term volumes the scene needs. With an automatic noise floor not
    /// measured yet, they hold the floor's linear volumes when the
    /// volume's background has noise (the floor will then be positive).
    pub fn terms(&self) -> Result<TermSet> {
        let floored = self.scene.noise_floor > 0.0 || (self.measures_floor() && background_is_noisy(self.volume));
        Ok(TermSet::plan_floored(&self.scene, self.relightable, floored)?)
    }

    /// Whether [`Fvr::prepare`] measures the noise floor.
    fn measures_floor(&self) -> bool {
        self.auto_noise_floor && self.scene.model.is_shaded()
    }

    /// The term set and the plan, without building anything (see
    /// [`Fvr::terms`] for an automatic noise floor).
    pub fn plan(&self) -> Result<(TermSet, RenderPlan)> {
        let terms = self.terms()?;
        let plan = plan_terms(self.volume.dims(), &terms, &self.scene, &self.request)?;
        Ok((terms, plan))
    }

    /// Plans, then builds the term volumes and their spectrum (or reads it
    /// from the cache), reporting each step to `progress` from this thread.
    pub fn prepare(self, mut progress: impl FnMut(Progress)) -> Result<Prepared> {
        let mut report = PrepareReport::default();
        let mut scene = self.scene.clone();
        scene.validate().map_err(crate::Error::from)?;
        // kd auto and the noise floor need the smoothed gradient: computed
        // once, and handed to the term volumes unless the cache holds their
        // spectrum.
        let gradient = if (self.auto_diffuse || self.auto_noise_floor) && scene.model.is_shaded() {
            progress(Progress::at(Step::TermVolumes, 0.0));
            let t = Instant::now();
            let g = smoothed_gradient(self.volume, scene.smoothing, |f| {
                progress(Progress::at(Step::TermVolumes, 0.6 * f))
            })
            .map_err(crate::shading::ShadingError::from)?;
            if self.auto_noise_floor {
                let floor = AutoNoiseFloor::of(self.volume, &g);
                scene.noise_floor = floor.threshold;
                report.noise_floor = Some(floor);
            }
            if self.auto_diffuse {
                let auto = AutoDiffuse::of(self.volume, &g, &scene);
                scene.diffuse = auto.kd;
                report.diffuse = Some(auto);
            }
            report.term_volumes = t.elapsed();
            Some(g)
        } else {
            None
        };
        let terms = TermSet::plan(&scene, self.relightable)?;
        let plan = plan_terms(self.volume.dims(), &terms, &scene, &self.request)?;
        let inputs = Inputs {
            volume: self.volume,
            terms: &terms,
            plan: &plan,
            cache: self.cache.as_ref(),
            gradient,
            store_in_background: self.store_in_background,
        };
        let (spectrum, pending) = match plan.precision {
            Precision::F32 => {
                let (s, store) = build::<f32>(inputs, &mut progress, &mut report)?;
                let s = Arc::new(s);
                let pending = store.map(|(cache, key)| PendingStore::start(cache, key, Arc::clone(&s), &mut report));
                (Spectrum::F32(s), pending)
            }
            Precision::F64 => {
                let (s, store) = build::<f64>(inputs, &mut progress, &mut report)?;
                let s = Arc::new(s);
                let pending = store.map(|(cache, key)| PendingStore::start(cache, key, Arc::clone(&s), &mut report));
                (Spectrum::F64(s), pending)
            }
        };
        Ok(Prepared {
            scene,
            terms,
            plan,
            spectrum,
            report,
            pending: pending.flatten(),
        })
    }
}

/// The term set `scene` needs and the plan for a volume of `dims`: what
/// [`Fvr::plan`] and [`Fvr::prepare`] compute, for a front end that plans
/// before it loads the volume (only its header). The request's depth cue
/// is replaced by the scene's.
pub fn plan(
    dims: [usize; 3],
    scene: &Scene,
    relightable: bool,
    request: &PlanRequest,
) -> Result<(TermSet, RenderPlan)> {
    let terms = TermSet::plan(scene, relightable)?;
    let plan = plan_terms(dims, &terms, scene, request)?;
    Ok((terms, plan))
}

/// The plan of `terms` for a volume of `dims`, the request's depth cue
/// replaced by `scene`'s.
fn plan_terms(dims: [usize; 3], terms: &TermSet, scene: &Scene, request: &PlanRequest) -> Result<RenderPlan> {
    let request = PlanRequest {
        depth_cue: scene.depth_cue,
        ..*request
    };
    Ok(RenderPlan::choose(dims, terms.terms().len(), &request)?)
}

/// Whether `volume`'s background has noise, so that an automatic noise
/// floor will be positive ([`AutoNoiseFloor`]).
fn background_is_noisy(volume: &Volume) -> bool {
    AutoNoiseFloor::background_noise(volume).1 > 0.0
}

/// What [`build`] works from.
struct Inputs<'a> {
    volume: &'a Volume,
    terms: &'a TermSet,
    plan: &'a RenderPlan,
    cache: Option<&'a SpectralCache>,
    /// The smoothed gradient, when kd auto computed it already.
    gradient: Option<Gradient>,
    /// Leave the cache write to the caller ([`PendingStore`]).
    store_in_background: bool,
}

/// A cache entry to write: where, and under which key.
type ToStore = (SpectralCache, CacheKey);

/// A spectral cache entry being written on a thread of its own
/// ([`Fvr::store_in_background`]). Dropping it waits for the thread.
#[derive(Debug)]
struct PendingStore {
    writer: Mutex<Option<JoinHandle<(CacheOutcome, Duration)>>>,
    done: OnceLock<(CacheOutcome, Duration)>,
}

impl PendingStore {
    /// Starts writing `spectrum` as `key`'s entry of `cache`, noting it in
    /// `report`; without a thread (the system refused one) it writes the
    /// entry now and returns `None`.
    fn start<T: Real>(
        cache: SpectralCache,
        key: CacheKey,
        spectrum: Arc<SpectralVolume<T>>,
        report: &mut PrepareReport,
    ) -> Option<Arc<Self>> {
        let path = cache.path(key);
        let write = {
            let (cache, spectrum) = (cache.clone(), Arc::clone(&spectrum));
            move || {
                let t = Instant::now();
                let outcome = stored_outcome(cache.store(key, &spectrum));
                (outcome, t.elapsed())
            }
        };
        match std::thread::Builder::new().name("fvr cache write".into()).spawn(write) {
            Ok(handle) => {
                report.cache = CacheOutcome::Storing { path };
                Some(Arc::new(Self {
                    writer: Mutex::new(Some(handle)),
                    done: OnceLock::new(),
                }))
            }
            Err(_) => {
                let t = Instant::now();
                report.cache = stored_outcome(cache.store(key, &spectrum));
                report.cache_write = t.elapsed();
                None
            }
        }
    }

    /// Waits for the write (once; later calls return the same outcome).
    fn finish(&self) -> &(CacheOutcome, Duration) {
        if let Some(handle) = self.writer.lock().unwrap_or_else(|e| e.into_inner()).take() {
            let result = handle.join().unwrap_or_else(|_| {
                let reason = "the cache writer thread panicked".to_string();
                (CacheOutcome::WriteFailed { reason }, Duration::ZERO)
            });
            let _ = self.done.set(result);
        }
        self.done.get().expect("set when the writer was joined")
    }
}

impl Drop for PendingStore {
    fn drop(&mut self) {
        self.finish();
    }
}

/// What the cache's answer to a store means for the report.
fn stored_outcome(stored: Result<Stored, CacheError>) -> CacheOutcome {
    match stored {
        Ok(Stored::Written {
            path, bytes, evicted, ..
        }) => CacheOutcome::Stored { path, bytes, evicted },
        Ok(Stored::Skipped { bytes, max_bytes }) => CacheOutcome::TooLarge { bytes, max_bytes },
        Err(e) => CacheOutcome::WriteFailed { reason: e.to_string() },
    }
}

/// The term volumes' spectrum for `plan`, from the cache or built, and
/// the entry left to write when the write goes to the background.
fn build<T: Real>(
    inputs: Inputs<'_>,
    progress: &mut impl FnMut(Progress),
    report: &mut PrepareReport,
) -> Result<(SpectralVolume<T>, Option<ToStore>)> {
    let Inputs {
        volume,
        terms,
        plan,
        cache,
        gradient,
        store_in_background,
    } = inputs;
    let key = cache.map(|c| {
        progress(Progress::at(Step::CacheLookup, 0.0));
        let t = Instant::now();
        (c, CacheKey::of_scene(volume, terms, plan), t)
    });
    if let Some((c, key, t)) = key {
        match c.lookup::<T>(key, &Expected::for_plan(volume, terms.terms().len(), plan)) {
            Lookup::Hit(spectrum) => {
                let path = c.path(key);
                let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                report.spectrum = t.elapsed();
                report.cache = CacheOutcome::Hit { path, bytes };
                return Ok(((*spectrum).with_band_tolerance(plan.band_error()), None));
            }
            Lookup::Miss => {}
            Lookup::Invalid {
                path,
                reason,
                not_removed,
            } => {
                report.notes.push(format!(
                    "spectral cache entry {} is invalid ({reason}): rebuilding it",
                    path.display()
                ));
                if let Some(e) = not_removed {
                    report.notes.push(format!("cannot remove the invalid entry: {e}"));
                }
            }
            Lookup::Failed(e) => report
                .notes
                .push(format!("cannot read the spectral cache ({e}): building the spectrum")),
        }
    }
    // Plain FVR transforms the volume itself; shaded models their term volumes.
    let t = Instant::now();
    let built: Vec<Volume> = if terms.terms() == [Term::Density] {
        Vec::new()
    } else {
        progress(Progress::at(Step::TermVolumes, 0.0));
        let gradient = match gradient {
            Some(g) => g,
            None => terms.gradient(volume, |f| progress(Progress::at(Step::TermVolumes, 0.6 * f)))?,
        };
        let v = terms.build_volumes_with(volume, Some(&gradient), |f| {
            progress(Progress::at(Step::TermVolumes, 0.6 + 0.4 * f))
        })?;
        drop(gradient);
        v
    };
    report.term_volumes += t.elapsed();
    let t = Instant::now();
    let sources: Vec<&dyn PlaneSource> = if built.is_empty() {
        vec![volume as &dyn PlaneSource]
    } else {
        built.iter().map(|v| v as &dyn PlaneSource).collect()
    };
    let spectrum = SpectralVolume::<T>::build_band(&sources, plan.kernel, plan.sigma, plan.shape.band, |p| {
        progress(Progress::at(
            Step::Spectrum {
                stage: p.stage,
                term: p.term,
                terms: p.terms,
            },
            p.fraction,
        ))
    })?
    .with_band_tolerance(plan.band_error());
    drop(sources);
    drop(built);
    report.spectrum = t.elapsed();
    match key {
        Some((c, key, _)) if store_in_background => Ok((spectrum, Some((c.clone(), key)))),
        Some((c, key, _)) => {
            progress(Progress::at(Step::CacheStore, 0.0));
            let t = Instant::now();
            report.cache = stored_outcome(c.store(key, &spectrum));
            report.cache_write = t.elapsed();
            Ok((spectrum, None))
        }
        None => Ok((spectrum, None)),
    }
}

/// A step of [`Fvr::prepare`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Hashing the volume and looking the spectrum up in the cache.
    CacheLookup,
    /// Building the shading term volumes (gradients, normals, harmonics).
    TermVolumes,
    /// The 3D FFT of term `term` of `terms`.
    Spectrum {
        /// The FFT's stage.
        stage: spectrum::Stage,
        /// The term being transformed.
        term: usize,
        /// How many terms.
        terms: usize,
    },
    /// Writing the spectrum to the cache.
    CacheStore,
}

/// Where [`Fvr::prepare`] is: the step and how far into it (0 to 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// The step.
    pub step: Step,
    /// The fraction of the step done.
    pub fraction: f64,
}

impl Progress {
    fn at(step: Step, fraction: f64) -> Self {
        Self { step, fraction }
    }
}

impl fmt::Display for Step {
    /// The step in words, as a progress bar's message shows it.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Step::CacheLookup => write!(f, "spectral cache lookup"),
            Step::TermVolumes => write!(f, "shading term volumes"),
            Step::Spectrum { stage, term, terms } if terms > 1 => {
                write!(f, "{} (term {}/{terms})", stage.name(), term + 1)
            }
            Step::Spectrum { stage, .. } => write!(f, "{}", stage.name()),
            Step::CacheStore => write!(f, "writing the spectral cache"),
        }
    }
}

impl fmt::Display for Progress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.step {
            Step::CacheLookup | Step::CacheStore => write!(f, "{}", self.step),
            _ => write!(f, "{}, {:.0} %", self.step, 100.0 * self.fraction),
        }
    }
}

/// What the spectral cache did for one [`Fvr::prepare`].
#[derive(Debug, Clone, Default, PartialEq)]
pub enum CacheOutcome {
    /// No cache was given.
    #[default]
    Off,
    /// The spectrum was read from this entry.
    Hit {
        /// The entry.
        path: PathBuf,
        /// Its size.
        bytes: u64,
    },
    /// The spectrum was built and is being written to this entry on a
    /// thread of its own ([`Fvr::store_in_background`]);
    /// [`Prepared::finish_cache`] waits for it and gives the outcome.
    Storing {
        /// The entry.
        path: PathBuf,
    },
    /// The spectrum was built and written to this entry.
    Stored {
        /// The entry.
        path: PathBuf,
        /// Its size.
        bytes: u64,
        /// Older entries removed to stay within the cache's limit.
        evicted: Vec<Evicted>,
    },
    /// The spectrum was built and not stored: the entry exceeds the cache's
    /// size bound.
    TooLarge {
        /// The entry's size.
        bytes: u64,
        /// The cache's bound.
        max_bytes: u64,
    },
    /// The spectrum was built and could not be written (a failure never
    /// fails the preparation).
    WriteFailed {
        /// Why.
        reason: String,
    },
}

/// What [`Fvr::prepare`] did and how long it took.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PrepareReport {
    /// Building the term volumes (zero for plain FVR or a cache hit).
    pub term_volumes: Duration,
    /// The FFT preprocessing, or the cache lookup that replaced it.
    pub spectrum: Duration,
    /// The diffuse weight computed for [`Fvr::auto_diffuse`] (`None` when
    /// the scene's own was used).
    pub diffuse: Option<AutoDiffuse>,
    /// The noise floor measured for [`Fvr::auto_noise_floor`] (`None`
    /// when the scene's own was used).
    pub noise_floor: Option<AutoNoiseFloor>,
    /// Writing the spectrum to the cache (zero without a store, and while
    /// it is [`CacheOutcome::Storing`]).
    pub cache_write: Duration,
    /// The cache's part.
    pub cache: CacheOutcome,
    /// Things worth telling the user (an invalid cache entry replaced, a
    /// cache that could not be read).
    pub notes: Vec<String>,
}

/// A spectral volume in the plan's precision.
#[derive(Debug, Clone)]
pub enum Spectrum {
    /// f32 spectra and frames.
    F32(Arc<SpectralVolume<f32>>),
    /// f64 spectra and frames.
    F64(Arc<SpectralVolume<f64>>),
}

impl Spectrum {
    /// Bytes the spectral data takes.
    pub fn bytes(&self) -> u64 {
        match self {
            Spectrum::F32(s) => s.bytes(),
            Spectrum::F64(s) => s.bytes(),
        }
    }
}

/// A scene ready to render: its term set, plan and spectrum.
#[derive(Debug, Clone)]
pub struct Prepared {
    scene: Scene,
    terms: TermSet,
    plan: RenderPlan,
    spectrum: Spectrum,
    report: PrepareReport,
    /// The cache entry still being written ([`Fvr::store_in_background`]).
    pending: Option<Arc<PendingStore>>,
}

impl Prepared {
    /// A renderer of frames of `geometry`, shading them with the prepared
    /// scene (change its lights with [`FrameRenderer::set_scene`]).
    pub fn renderer(&self, geometry: ImageGeometry) -> Result<FrameRenderer> {
        let frames = match &self.spectrum {
            Spectrum::F32(s) => Frames::F32(Renderer::new(Arc::clone(s), geometry)),
            Spectrum::F64(s) => Frames::F64(Renderer::new(Arc::clone(s), geometry)),
        };
        let mut weights = vec![TermWeight::constant(0.0); self.terms.terms().len()];
        self.terms.weights(&self.scene, &mut weights)?;
        Ok(FrameRenderer {
            frames,
            terms: self.terms.clone(),
            scene: self.scene.clone(),
            weights,
            spare_lights: Vec::new(),
        })
    }

    /// The scene it was prepared for.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Its term volumes.
    pub fn terms(&self) -> &TermSet {
        &self.terms
    }

    /// The plan the spectrum was built with.
    pub fn plan(&self) -> &RenderPlan {
        &self.plan
    }

    /// The spectrum (f32 or f64, as planned).
    pub fn spectrum(&self) -> &Spectrum {
        &self.spectrum
    }

    /// What the preparation did (a cache entry written in the background
    /// shows as [`CacheOutcome::Storing`] until [`Prepared::finish_cache`]).
    pub fn report(&self) -> &PrepareReport {
        &self.report
    }

    /// Renders `views` at `geometry` into `out`, a stack of one
    /// `height x width` image per view (row-major, view after view: an
    /// `(N, H, W)` array), on every core. The views are split into one run
    /// per thread; each run makes one [`FrameRenderer`] (one set of frame
    /// buffers) and renders its views one after another, so the batch
    /// allocates per thread, not per view, and shares the one spectrum.
    /// `progress` gets the number of views done, from any thread. Each
    /// image equals [`FrameRenderer::render`] of its view (lit as
    /// `lighting` says).
    pub fn render_many(
        &self,
        geometry: ImageGeometry,
        views: &[View],
        lighting: BatchLighting,
        out: &mut [f32],
        progress: impl Fn(usize) + Sync,
    ) -> Result<()> {
        let per_image = geometry.width * geometry.height;
        if out.len() != views.len() * per_image {
            return Err(RenderError::BatchSize {
                got: out.len(),
                views: views.len(),
                width: geometry.width,
                height: geometry.height,
            }
            .into());
        }
        let Some(first) = views.first() else {
            return Ok(());
        };
        let follow = lighting == BatchLighting::FollowView && self.scene.model.is_shaded();
        if follow {
            // Refused before any work when the term volumes serve one light only.
            let mut scene = self.scene.clone();
            scene.lights = vec![crate::defaults::light(first)];
            let mut weights = vec![TermWeight::constant(0.0); self.terms.terms().len()];
            self.terms.weights(&scene, &mut weights)?;
        }
        let runs = rayon::current_num_threads().clamp(1, views.len());
        let per_run = views.len().div_ceil(runs);
        let done = AtomicUsize::new(0);
        views
            .par_chunks(per_run)
            .zip(out.par_chunks_mut(per_run * per_image))
            .try_for_each(|(views, out)| -> Result<()> {
                let mut renderer = self.renderer(geometry)?;
                let mut image = renderer.new_image();
                for (view, slot) in views.iter().zip(out.chunks_mut(per_image)) {
                    if follow {
                        renderer.set_lights(&[crate::defaults::light(view)])?;
                    }
                    renderer.render_into(view, &mut image)?;
                    slot.copy_from_slice(image.data());
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                }
                Ok(())
            })
    }

    /// Waits for the cache entry written in the background, if any, and
    /// returns the report with its outcome and time.
    pub fn finish_cache(&mut self) -> &PrepareReport {
        if let Some(pending) = self.pending.take() {
            let (outcome, time) = pending.finish();
            self.report.cache = outcome.clone();
            self.report.cache_write = *time;
        }
        &self.report
    }
}

/// How the views of a batch ([`Prepared::render_many`]) are lit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BatchLighting {
    /// Every view with the prepared scene's lights.
    #[default]
    Scene,
    /// Each view with its own default light ([`crate::defaults::light`]:
    /// from the view's upper left, towards the viewer) in place of the
    /// scene's lights, as a single render with the default light gives
    /// it. The term volumes must serve any light (baked GCHS and exact
    /// diffuse do not); unshaded scenes ignore it.
    FollowView,
}

/// The renderer of one precision.
enum Frames {
    F32(Renderer<f32>),
    F64(Renderer<f64>),
}

/// Frames of one image geometry from a [`Prepared`] scene.
pub struct FrameRenderer {
    frames: Frames,
    terms: TermSet,
    scene: Scene,
    weights: Vec<TermWeight>,
    /// The lights [`FrameRenderer::set_lights`] swaps out (kept for the next call).
    spare_lights: Vec<Light>,
}

impl fmt::Debug for FrameRenderer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FrameRenderer")
            .field("frame_grid", &self.frame_grid())
            .field("terms", &self.terms)
            .field("scene", &self.scene)
            .finish_non_exhaustive()
    }
}

impl FrameRenderer {
    /// A new image of `view`.
    pub fn render(&mut self, view: &View) -> Result<Image> {
        let mut image = self.new_image();
        self.render_into(view, &mut image)?;
        Ok(image)
    }

    /// Renders `view` into `out` (of the renderer's geometry). Allocates
    /// nothing.
    pub fn render_into(&mut self, view: &View, out: &mut Image) -> Result<FrameTimings> {
        let emission = self.terms.emission(&self.scene, &self.weights);
        Ok(match &mut self.frames {
            Frames::F32(r) => r.render_emission(view, &emission, out)?,
            Frames::F64(r) => r.render_emission(view, &emission, out)?,
        })
    }

    /// Shades the next frames with `scene`: new lights, weights or depth
    /// cue. The scene must be one the term volumes serve (the same model and
    /// smoothing, and the baked lights for baked GCHS); otherwise an error
    /// says what was built.
    pub fn set_scene(&mut self, scene: Scene) -> Result<()> {
        self.terms.weights(&scene, &mut self.weights)?;
        self.scene = scene;
        Ok(())
    }

    /// Shades the next frames with `lights` in place of the scene's, the
    /// rest of the scene kept ([`FrameRenderer::set_scene`]'s checks).
    /// Allocates nothing once the scene has held as many lights, so a batch
    /// can give every view its own light.
    pub fn set_lights(&mut self, lights: &[Light]) -> Result<()> {
        Ok(self
            .terms
            .relight(&mut self.scene, lights, &mut self.spare_lights, &mut self.weights)?)
    }

    /// The scene the frames are shaded with.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Renders the next frames at `geometry` (new frame buffers when it
    /// differs; the spectrum is kept).
    pub fn set_geometry(&mut self, geometry: ImageGeometry) {
        match &mut self.frames {
            Frames::F32(r) => r.set_geometry(geometry),
            Frames::F64(r) => r.set_geometry(geometry),
        }
    }

    /// A zero image of the renderer's geometry.
    pub fn new_image(&self) -> Image {
        let g = self.geometry();
        Image::new(g.width, g.height)
    }

    /// The image geometry.
    pub fn geometry(&self) -> ImageGeometry {
        self.frame_grid().image
    }

    /// The frame's FFT grid.
    pub fn frame_grid(&self) -> FrameGrid {
        match &self.frames {
            Frames::F32(r) => r.frame_grid(),
            Frames::F64(r) => r.frame_grid(),
        }
    }

    /// Runs the slice at `level` ([`Renderer::set_simd`]).
    pub fn set_simd(&mut self, level: SimdLevel) -> Result<()> {
        match &mut self.frames {
            Frames::F32(r) => r.set_simd(level)?,
            Frames::F64(r) => r.set_simd(level)?,
        }
        Ok(())
    }

    /// The SIMD level the slice runs at (vector loops serve `f32`
    /// spectra; `f64` ones run the portable loops at every level).
    pub fn simd(&self) -> SimdLevel {
        match &self.frames {
            Frames::F32(r) => r.simd(),
            Frames::F64(r) => r.simd(),
        }
    }
}
