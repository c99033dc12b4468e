//! The background jobs and what the app does with their results: the
//! preprocessing [`Worker`] (load a volume, build its term volumes and
//! spectrum, upload it) and the environment map's [`EnvLoader`].
//!
//! Everything that turns a finished job ([`Prepared`]) into app state is
//! here: [`Jobs::install`] keeps it as the [`Built`] on screen, the app's
//! [`ViewerApp::apply_installed`] resets what a new spectrum invalidates,
//! and [`Jobs::ensure_frames`] makes the frames of the [`Backend`] the
//! settings ask for from it, so a change to what a job delivers touches
//! this module alone.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use fvr_core::plan::RenderPlan;
use fvr_core::sh::ShLighting;
use fvr_core::shading::{Scene, TermSet};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{ImageGeometry, Volume};
use fvr_gpu::{GpuContext, GpuSpectrum};

use super::settings::{BuildKey, Settings};
use super::ViewerApp;
use crate::environment::EnvLoader;
use crate::frames::{CpuFrames, Frames, GpuFrames};
use crate::worker::{Job, JobVolume, Prepared, Progress, VolumeSource, Worker};
use crate::Backend;

/// A finished preprocessing: the volume, its term set, plan and spectrum.
pub(crate) struct Built {
    pub generation: u64,
    pub volume: Arc<Volume>,
    pub source: VolumeSource,
    pub terms: TermSet,
    /// The scene the terms were built for.
    pub scene: Scene,
    pub plan: RenderPlan,
    pub spectrum: Arc<SpectralVolume<f32>>,
    /// The upload the job made, until GPU frames take it.
    pub gpu_spectrum: Option<GpuSpectrum>,
    /// Why the job's upload failed.
    pub gpu_refused: Option<String>,
    pub elapsed: Duration,
}

/// What installing a finished job changed, for the rest of the app.
pub(crate) struct Installed {
    /// The job loaded a new volume (the view resets).
    pub new_volume: bool,
    /// The new term set's size.
    pub terms: usize,
    /// kd, when the job computed it (`Settings::diffuse_auto`).
    pub diffuse: Option<fvr_core::shading::AutoDiffuse>,
}

/// The preprocessing jobs: the one asked for, and what the last one built.
pub(crate) struct Jobs {
    worker: Worker,
    /// The newest job's generation (results of older ones are dropped).
    generation: u64,
    requested: Option<BuildKey>,
    /// The volume being loaded, until its job finishes or fails.
    pub loading: Option<VolumeSource>,
    pub built: Option<Built>,
    /// The generation whose GPU upload or renderer failed, and why.
    pub gpu_refused: Option<(u64, String)>,
    /// The loader's warnings and the plan's notes of the spectrum on screen.
    pub notes: Vec<String>,
}

impl Jobs {
    /// No job yet; jobs wake `egui_ctx` when they finish and look spectra
    /// up in `cache`.
    pub fn new(egui_ctx: egui::Context, cache: Option<fvr_core::cache::SpectralCache>) -> Self {
        Self {
            worker: Worker::new(egui_ctx, cache),
            generation: 0,
            requested: None,
            loading: None,
            built: None,
            gpu_refused: None,
            notes: Vec::new(),
        }
    }

    /// Whether a volume is loading or term volumes are being built.
    pub fn busy(&self) -> bool {
        self.worker.busy()
    }

    /// The running job's progress.
    pub fn progress(&self) -> Progress {
        self.worker.progress()
    }

    /// Loads `source` in the background; the current volume stays on
    /// screen until it is ready, and stays if it cannot be read.
    pub fn open(&mut self, source: VolumeSource, settings: &Settings, gpu: Option<&Arc<GpuContext>>) {
        self.loading = Some(source.clone());
        self.submit(JobVolume::Load(source), settings, gpu);
    }

    /// Starts a job for `settings` on `volume`.
    fn submit(&mut self, volume: JobVolume, settings: &Settings, gpu: Option<&Arc<GpuContext>>) {
        self.generation += 1;
        let key = settings.build_key();
        let smoothing = settings
            .smoothing
            .or(self.built.as_ref().map(|b| b.scene.smoothing))
            .unwrap_or(1.0);
        let new_volume = matches!(volume, JobVolume::Load(_));
        let job = Job {
            generation: self.generation,
            volume,
            scene: settings.scene(smoothing),
            smoothing_auto: settings.smoothing.is_none() && (new_volume || self.built.is_none()),
            auto_diffuse: settings.diffuse_auto && (new_volume || self.built.is_none()),
            auto_noise_floor: settings.noise_floor,
            relightable: settings.relightable,
            request: settings.plan_request(),
            gpu: if wants_gpu(gpu, settings.backend) {
                gpu.cloned()
            } else {
                None
            },
        };
        self.requested = Some(key);
        self.worker.submit(job);
    }

    /// Starts a rebuild of the volume on screen when `settings` need new
    /// term volumes (not while a light drag moves: its end rebuilds once).
    pub fn rebuild_if_needed(&mut self, settings: &Settings, light_dragging: bool, gpu: Option<&Arc<GpuContext>>) {
        let key = settings.build_key();
        if self.built.is_some() && !light_dragging && self.requested.as_ref() != Some(&key) {
            if let Some(b) = &self.built {
                let volume = JobVolume::Loaded(Arc::clone(&b.volume), b.source.clone());
                self.submit(volume, settings, gpu);
            }
        }
    }

    /// The next finished job of the newest generation: installed, or why
    /// it failed (older ones are dropped).
    pub fn poll(&mut self) -> Option<Result<Installed, String>> {
        loop {
            match self.worker.poll()? {
                Ok(p) => {
                    if let Some(installed) = self.install(p) {
                        return Some(Ok(installed));
                    }
                }
                Err(f) if f.generation == self.generation => {
                    // The loader's errors start with the file's name already.
                    let what = match self.loading.take() {
                        Some(src) if f.message.contains(&src.describe()) => "cannot load the volume: ".to_string(),
                        Some(src) => format!("cannot load {}: ", src.describe()),
                        None => String::new(),
                    };
                    return Some(Err(format!("{what}{}", f.message)));
                }
                Err(_) => {}
            }
        }
    }

    /// Takes a finished job (`None`: superseded by a newer one).
    fn install(&mut self, p: Prepared) -> Option<Installed> {
        if p.generation != self.generation {
            return None; // superseded by a newer job
        }
        self.notes = p.notes;
        let (gpu_spectrum, gpu_refused) = match p.gpu_spectrum {
            Some(Ok(s)) => (Some(s), None),
            Some(Err(e)) => (None, Some(e)),
            None => (None, None),
        };
        if p.new_volume {
            self.loading = None;
        }
        let installed = Installed {
            new_volume: p.new_volume,
            terms: p.terms.terms().len(),
            diffuse: p.diffuse,
        };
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
        Some(installed)
    }

    /// Makes sure `frames` exist on the backend `backend` asks for (with
    /// `gpu`, eframe's device, or the CPU); true when they were replaced.
    pub fn ensure_frames(
        &mut self,
        frames: &mut Option<Frames>,
        geometry: ImageGeometry,
        backend: Backend,
        gpu: Option<&Arc<GpuContext>>,
    ) -> bool {
        let Some(b) = &mut self.built else { return false };
        let refused_now = self.gpu_refused.as_ref().is_some_and(|(g, _)| *g == b.generation);
        let want_gpu = !refused_now && wants_gpu(gpu, backend);
        if frames.as_ref().is_some_and(|f| f.is_gpu() == want_gpu) {
            return false;
        }
        if want_gpu {
            if let Some(why) = b.gpu_refused.take() {
                self.gpu_refused = Some((b.generation, why));
            } else {
                let spectrum = match b.gpu_spectrum.take() {
                    Some(s) => Ok(s),
                    // Switched to the GPU after the job: upload now.
                    None => GpuSpectrum::upload(gpu.expect("want_gpu"), &b.spectrum).map_err(|e| e.to_string()),
                };
                match spectrum {
                    Ok(s) => {
                        *frames = Some(Frames::Gpu(Box::new(GpuFrames::new(s))));
                        return true;
                    }
                    Err(e) => self.gpu_refused = Some((b.generation, e)),
                }
            }
        }
        *frames = Some(Frames::Cpu(Box::new(CpuFrames::new(Arc::clone(&b.spectrum), geometry))));
        true
    }
}

/// Whether `backend` asks for GPU frames on `gpu`, and why not when it
/// cannot have them (`Err`).
pub(crate) fn gpu_choice(gpu: Option<&Arc<GpuContext>>, backend: Backend) -> Result<bool, String> {
    let Some(gpu) = gpu else {
        return match backend {
            Backend::Cpu => Ok(false),
            _ => Err("no wgpu render state (eframe runs without wgpu)".into()),
        };
    };
    match backend {
        Backend::Cpu => Ok(false),
        Backend::Gpu => Ok(true),
        Backend::Auto if gpu.is_software() => Err(format!(
            "{} is a software rasterizer, slower than the CPU renderer (choose GPU to use it anyway)",
            gpu.adapter_info().name
        )),
        Backend::Auto => Ok(true),
    }
}

/// Whether frames are to run on `gpu` (and jobs upload their spectrum there).
fn wants_gpu(gpu: Option<&Arc<GpuContext>>, backend: Backend) -> bool {
    gpu_choice(gpu, backend).unwrap_or(false)
}

/// The environment map: the file asked for, read and projected in the
/// background, and the projection in use.
#[derive(Default)]
pub(crate) struct Environment {
    loader: EnvLoader,
    /// The environment map in use: its file, projection and load count.
    pub loaded: Option<(PathBuf, ShLighting, u64)>,
    /// The file last asked for (loaded, loading or failed).
    requested: Option<PathBuf>,
    loads: u64,
}

impl Environment {
    /// Whether a map is being read.
    pub fn busy(&self) -> bool {
        self.loader.busy()
    }

    /// Takes a finished load of `wanted` (the settings' map) and starts
    /// reading `wanted` when it changed; returns why a load failed.
    pub fn update(&mut self, wanted: Option<&PathBuf>, ctx: &egui::Context) -> Option<String> {
        let mut error = None;
        if let Some((path, result)) = self.loader.poll() {
            match result {
                Ok(sh) if wanted == Some(&path) => {
                    self.loads += 1;
                    self.loaded = Some((path, sh, self.loads));
                }
                Ok(_) => {}
                Err(e) => {
                    self.loaded = None;
                    error = Some(format!("cannot use the environment map: {e}"));
                }
            }
        }
        if wanted != self.requested.as_ref() {
            self.requested = wanted.cloned();
            match wanted {
                Some(path) => self.loader.start(path, ctx),
                None => {
                    self.loader = EnvLoader::default();
                    self.loaded = None;
                }
            }
        }
        error
    }
}

impl ViewerApp {
    /// Polls the background jobs, applies what they finished, and starts a
    /// rebuild when the settings need one.
    pub(super) fn poll_jobs(&mut self, ctx: &egui::Context) {
        while let Some(done) = self.jobs.poll() {
            match done {
                Ok(installed) => self.apply_installed(installed),
                Err(e) => self.error = Some(e),
            }
        }
        if let Some(e) = self.environment.update(self.settings.environment.as_ref(), ctx) {
            self.error = Some(e);
        }
        self.jobs.rebuild_if_needed(
            &self.settings,
            self.interaction.light_dragging,
            self.device.gpu.as_ref(),
        );
    }

    /// What a newly installed spectrum resets: the view of a new volume,
    /// the window, the drag preview's judgement, the frames.
    fn apply_installed(&mut self, installed: Installed) {
        if installed.new_volume {
            self.interaction.reset_view();
            self.settings.window = None;
            self.error = None;
        }
        if let (Some(a), true) = (installed.diffuse, self.settings.diffuse_auto) {
            self.settings.diffuse = a.kd;
        }
        self.frame.new_spectrum(installed.terms);
        // A new spectrum has its own frame rate: judge drags afresh.
        self.interaction.auto_preview = false;
    }
}
