//! Preprocessing off the UI thread: loading a volume, building its term
//! volumes and their spectrum (seconds for the brain), and uploading the
//! spectrum to the GPU, while the UI keeps drawing the previous image.
//!
//! One job runs at a time; a job submitted while another runs waits as the
//! single pending one (a newer submission replaces it), so dragging a
//! slider that needs new term volumes never piles up full-size spectra in
//! memory. Results carry the generation they were submitted with, and the
//! app drops any but the newest.

use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fvr_core::cache::SpectralCache;
use fvr_core::io::{self, LoadOptions};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::pipeline::{CacheOutcome, Fvr, Spectrum, Step};
use fvr_core::plan::{PlanRequest, Precision, RenderPlan};
use fvr_core::shading::{Scene, TermSet};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::Volume;
use fvr_gpu::{Backend, Device, GpuContext, GpuSpectrum};

/// Where a volume comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum VolumeSource {
    /// The bundled head, `assets/colin27_t1.nii.gz`.
    Bundled,
    /// A volume file or DICOM series folder (NIfTI, NRRD, NumPy, DICOM; see `fvr_core::io`).
    File(PathBuf),
    /// An analytic phantom sampled on a cube of `size` voxels a side.
    Phantom {
        /// Which phantom.
        kind: PhantomKind,
        /// Voxels per side.
        size: usize,
    },
}

impl VolumeSource {
    /// One line naming the source.
    pub fn describe(&self) -> String {
        match self {
            VolumeSource::Bundled => fvr_core::defaults::BUNDLED_VOLUME_DESCRIPTION.to_string(),
            VolumeSource::File(p) => p.display().to_string(),
            VolumeSource::Phantom { kind, size } => format!("phantom {kind} {size}^3"),
        }
    }

    /// Loads the file or samples the phantom; returns the loader's warnings.
    /// Errors name the file and what is wrong with it.
    pub fn load(&self) -> Result<(Volume, Vec<String>), String> {
        let path = match self {
            VolumeSource::Phantom { kind, size } => {
                if !(2..=512).contains(size) {
                    return Err(format!("phantom size {size}: must be between 2 and 512 voxels a side"));
                }
                let (_, v) = phantom::build(*kind, [*size; 3], [1.0; 3]);
                return Ok((v, Vec::new()));
            }
            VolumeSource::Bundled => {
                // Built into the binary; the loader's errors start with its name.
                let (v, info) = fvr_core::defaults::bundled_volume_with(&LoadOptions::default())
                    .map_err(|e| format!("{}: {e}", fvr_core::defaults::BUNDLED_VOLUME_DESCRIPTION))?;
                return Ok((v, info.warnings));
            }
            VolumeSource::File(p) => p,
        };
        // The loader's errors start with the path.
        let (v, info) = io::load_volume_with_info(path, &LoadOptions::default()).map_err(|e| e.to_string())?;
        Ok((v, info.warnings))
    }
}

/// The volume a job works on: one to load, or the one already loaded.
#[derive(Debug, Clone)]
pub(crate) enum JobVolume {
    /// Load (or sample) this first.
    Load(VolumeSource),
    /// Already in memory (a rebuild for new shading or kernel settings).
    Loaded(Arc<Volume>, VolumeSource),
}

/// Everything a preprocessing job needs.
pub(crate) struct Job {
    pub generation: u64,
    pub volume: JobVolume,
    /// The scene the term volumes are built for; with `smoothing_auto` its
    /// smoothing is replaced by the smallest voxel spacing of the volume.
    pub scene: Scene,
    pub smoothing_auto: bool,
    /// Replace the scene's kd by the volume's balanced one (`Fvr::auto_diffuse`).
    pub auto_diffuse: bool,
    /// Floor the gradient at the noise measured on the volume's background
    /// (`Fvr::auto_noise_floor`).
    pub auto_noise_floor: bool,
    pub relightable: bool,
    pub request: PlanRequest,
    /// Upload the spectrum here (and fit the plan to its limits).
    pub gpu: Option<Arc<GpuContext>>,
}

/// A finished job: the volume, its term set, plan, spectrum and upload.
pub(crate) struct Prepared {
    pub generation: u64,
    pub volume: Arc<Volume>,
    pub source: VolumeSource,
    /// Whether the volume was loaded by this job (the view resets).
    pub new_volume: bool,
    pub terms: TermSet,
    /// The scene the terms were built for (its smoothing resolved).
    pub scene: Scene,
    pub plan: RenderPlan,
    pub spectrum: Arc<SpectralVolume<f32>>,
    /// The GPU upload, or why there is none (`None` when no GPU was asked).
    pub gpu_spectrum: Option<Result<GpuSpectrum, String>>,
    /// kd, when the job computed it.
    pub diffuse: Option<fvr_core::shading::AutoDiffuse>,
    /// Loader warnings and plan notes, for the status line.
    pub notes: Vec<String>,
    pub elapsed: Duration,
}

/// A failed job: which, and why (naming the file or setting).
pub(crate) struct Failed {
    pub generation: u64,
    pub message: String,
}

/// What the UI shows while a job runs.
#[derive(Debug, Clone, Default)]
pub(crate) struct Progress {
    pub fraction: f32,
    pub stage: String,
}

/// Runs jobs on a background thread, one at a time.
pub(crate) struct Worker {
    tx: Sender<Result<Prepared, Failed>>,
    rx: Receiver<Result<Prepared, Failed>>,
    progress: Arc<Mutex<Progress>>,
    running: bool,
    pending: Option<Job>,
    repaint: egui::Context,
    /// Where spectra are looked up before they are built and written after.
    cache: Option<Arc<SpectralCache>>,
}

impl Worker {
    pub fn new(repaint: egui::Context, cache: Option<SpectralCache>) -> Self {
        let (tx, rx) = mpsc::channel();
        Self {
            tx,
            rx,
            progress: Arc::default(),
            running: false,
            pending: None,
            repaint,
            cache: cache.map(Arc::new),
        }
    }

    /// Whether a job runs or waits.
    pub fn busy(&self) -> bool {
        self.running || self.pending.is_some()
    }

    /// The running job's progress.
    pub fn progress(&self) -> Progress {
        self.progress.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// Starts `job`, or queues it behind the running one (replacing any
    /// job queued before).
    pub fn submit(&mut self, job: Job) {
        if self.running {
            self.pending = Some(job);
        } else {
            self.start(job);
        }
    }

    fn start(&mut self, job: Job) {
        self.running = true;
        if let Ok(mut p) = self.progress.lock() {
            *p = Progress {
                fraction: 0.0,
                stage: "starting".into(),
            };
        }
        let tx = self.tx.clone();
        let progress = Arc::clone(&self.progress);
        let repaint = self.repaint.clone();
        let generation = job.generation;
        let cache = self.cache.clone();
        let spawned = std::thread::Builder::new()
            .name("fvr-viewer preprocess".into())
            .spawn(move || {
                let report = |fraction: f64, stage: &str| {
                    if let Ok(mut p) = progress.lock() {
                        p.fraction = fraction.clamp(0.0, 1.0) as f32;
                        if p.stage != stage {
                            p.stage.clear();
                            p.stage.push_str(stage);
                        }
                    }
                    repaint.request_repaint();
                };
                let result = run(job, cache.as_deref(), report).map_err(|message| Failed { generation, message });
                let _ = tx.send(result);
                repaint.request_repaint();
            });
        if let Err(e) = spawned {
            let _ = self.tx.send(Err(Failed {
                generation,
                message: format!("cannot start the preprocessing thread: {e}"),
            }));
        }
    }

    /// A finished job, if one is waiting; starts the queued job then.
    pub fn poll(&mut self) -> Option<Result<Prepared, Failed>> {
        let done = self.rx.try_recv().ok()?;
        self.running = false;
        if let Some(job) = self.pending.take() {
            self.start(job);
        }
        Some(done)
    }
}

/// The job itself: load, then the library's preparation ([`Fvr`]: plan
/// in f32, fitted to the GPU's 3D texture size when the oversampling is
/// free, as `fvr render` does; the cache; term volumes; FFT), then the
/// upload. Progress: loading 0-5 %, term volumes 5-40 %, FFT 40-93 %,
/// cache write 93-95 %, upload 95-100 %.
pub(crate) fn run(job: Job, cache: Option<&SpectralCache>, report: impl Fn(f64, &str)) -> Result<Prepared, String> {
    let t = Instant::now();
    let mut notes = Vec::new();
    let (volume, source, new_volume) = match job.volume {
        JobVolume::Loaded(v, s) => (v, s, false),
        JobVolume::Load(source) => {
            report(0.0, &format!("loading {}", source.describe()));
            let (v, warnings) = source.load()?;
            notes.extend(warnings);
            (Arc::new(v), source, true)
        }
    };
    let mut scene = job.scene;
    if job.smoothing_auto {
        let s = volume.spacing();
        scene.smoothing = s[0].min(s[1]).min(s[2]);
    }
    // The viewer's frames are f32 on either backend: the plan is asked for
    // f32 (its predicted error says what that costs).
    let request = PlanRequest {
        precision: Some(job.request.precision.unwrap_or(Precision::F32)),
        ..job.request
    };
    let fvr = Fvr::new(&volume)
        .scene(scene)
        .relightable(job.relightable)
        .auto_diffuse(job.auto_diffuse)
        .auto_noise_floor(job.auto_noise_floor)
        .request(request)
        .cache(cache.cloned());
    let fvr = match &job.gpu {
        Some(gpu) => {
            let mut device = Device::with_context(Backend::Gpu, Arc::clone(gpu));
            match device.fit(fvr.clone()) {
                Ok(fitted) => {
                    notes.extend(device.notes().iter().cloned());
                    fitted
                }
                // The upload below says what does not fit; the CPU renders.
                Err(_) => fvr,
            }
        }
        None => fvr,
    };
    let prepared = fvr
        .prepare(|p| {
            let (at, span) = match p.step {
                Step::CacheLookup => (0.05, 0.0),
                Step::TermVolumes => (0.05, 0.35),
                Step::Spectrum { .. } => (0.4, 0.53),
                Step::CacheStore => (0.93, 0.0),
            };
            report(at + span * p.fraction, &p.step.to_string());
        })
        .map_err(|e| format!("preprocessing failed: {e}"))?;
    let Spectrum::F32(spectrum) = prepared.spectrum() else {
        return Err("the plan is f64; the viewer renders f32 spectra".into());
    };
    let spectrum = Arc::clone(spectrum);
    let done = prepared.report();
    notes.extend(done.notes.iter().cloned());
    match &done.cache {
        CacheOutcome::Hit { .. } => notes.push(format!(
            "spectrum read from the cache in {:.0} ms",
            done.spectrum.as_secs_f64() * 1e3
        )),
        CacheOutcome::TooLarge { .. } => notes.push("spectrum too large for the cache: not stored".into()),
        CacheOutcome::WriteFailed { reason } => notes.push(format!("cannot write the spectral cache: {reason}")),
        CacheOutcome::Off | CacheOutcome::Stored { .. } | CacheOutcome::Storing { .. } => {}
    }
    let gpu_spectrum = job.gpu.as_ref().map(|gpu| {
        report(0.95, "uploading to the GPU");
        GpuSpectrum::upload(gpu, &spectrum).map_err(|e| e.to_string())
    });
    report(1.0, "done");
    Ok(Prepared {
        generation: job.generation,
        volume: Arc::clone(&volume),
        source,
        new_volume,
        terms: prepared.terms().clone(),
        scene: prepared.scene().clone(),
        diffuse: done.diffuse,
        plan: *prepared.plan(),
        spectrum,
        gpu_spectrum,
        notes,
        elapsed: t.elapsed(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fvr_core::cache::CacheKey;
    use fvr_core::shading::ShadingModel;

    fn job(volume: &Arc<Volume>) -> Job {
        let view = fvr_core::defaults::view();
        Job {
            generation: 1,
            volume: JobVolume::Loaded(
                Arc::clone(volume),
                VolumeSource::Phantom {
                    kind: PhantomKind::Blobs,
                    size: 24,
                },
            ),
            scene: Scene {
                model: ShadingModel::Hemispherical,
                lights: vec![fvr_core::defaults::light(&view)],
                ..Scene::unshaded(1.0)
            },
            smoothing_auto: true,
            auto_diffuse: false,
            auto_noise_floor: false,
            relightable: false,
            request: PlanRequest::default(),
            gpu: None,
        }
    }

    #[test]
    fn a_second_job_reads_the_spectrum_the_first_wrote() {
        let dir = std::env::temp_dir().join(format!("fvr-viewer-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = SpectralCache::new(&dir, 1 << 30);
        let (_, v) = phantom::build(PhantomKind::Blobs, [24, 24, 24], [1.0; 3]);
        let volume = Arc::new(v);
        let first = run(job(&volume), Some(&cache), |_, _| {}).expect("first job");
        assert!(
            !first.notes.iter().any(|n| n.contains("from the cache")),
            "{:?}",
            first.notes
        );
        let entries = std::fs::read_dir(&dir).expect("the cache dir").count();
        assert_eq!(entries, 1, "one entry written");
        let second = run(job(&volume), Some(&cache), |_, _| {}).expect("second job");
        assert!(
            second.notes.iter().any(|n| n.contains("spectrum read from the cache")),
            "{:?}",
            second.notes
        );
        assert_eq!(second.spectrum.data(), first.spectrum.data());
        assert_eq!(second.spectrum.terms(), first.spectrum.terms());
        // The entry is the one `fvr render` would key for the same scene.
        let key = CacheKey::of_scene(&volume, &first.terms, &first.plan);
        assert!(cache.path(key).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
