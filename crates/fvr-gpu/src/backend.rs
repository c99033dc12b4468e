//! One renderer for every front end: frames of a prepared scene on the CPU
//! or the GPU, chosen once, with one frame API.
//!
//! [`Device::open`] resolves a [`Backend`] choice to a device (or to the
//! CPU, saying why); [`Device::fit`] adjusts a plan to that device before
//! the spectrum is built (a GPU renders f32 plans whose term textures fit
//! its 3D texture size and its memory); [`Device::renderer`] gives a
//! [`Renderer`] of one image geometry from a [`Prepared`] scene. A front
//! end then calls [`Renderer::render`] or [`Renderer::render_into`] and
//! never matches on where the frame runs.
//!
//! ```no_run
//! use fvr_core::pipeline::Fvr;
//! use fvr_core::{DVec3, ImageGeometry, View};
//! use fvr_gpu::{Backend, Device};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let volume = fvr_core::phantom::build(fvr_core::phantom::PhantomKind::Spheres, [64; 3], [1.0; 3]).1;
//! let mut device = Device::open(Backend::Auto)?;
//! let prepared = device.fit(Fvr::new(&volume))?.prepare(|_| {})?;
//! let mut renderer = device.renderer(&prepared, ImageGeometry::covering(256, 256, volume.bounding_radius())?)?;
//! let image = renderer.render(&View::looking(DVec3::new(1.0, -1.0, -0.5))?)?;
//! # let _ = image; Ok(()) }
//! ```

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Instant;

use fvr_core::pipeline::{BatchLighting, FrameRenderer, Fvr, Prepared, Spectrum};
use fvr_core::plan::{Precision, RenderPlan};
use fvr_core::renderer::{FrameGrid, FrameTimings, TermWeight};
use fvr_core::shading::{Light, Scene, TermSet};
use fvr_core::{Image, ImageGeometry, View};

use crate::context::{GpuContext, GpuOptions};
use crate::error::GpuError;
use crate::renderer::{FrameWorkgroups, GpuRenderer};
use crate::spectrum::{check_spectrum_allocates, GpuSpectrum, SpectrumFormat};

/// The oversamplings a spectrum for the GPU falls back through, the
/// default (2) first: [`Device::fit`] lowers a plan that does not fit to
/// the first of the later ones that does, and the GPU benches walk them
/// all.
pub const OVERSAMPLINGS: [f64; 3] = [2.0, 1.5, 1.25];

/// Where frames are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum Backend {
    /// A hardware GPU when one is found and the plan fits it, else the CPU
    /// (a software rasterizer is slower than the CPU renderer).
    #[default]
    Auto,
    /// The CPU renderer (rayon threads).
    Cpu,
    /// The GPU (wgpu compute), software adapters included; anything that
    /// keeps the frame from it is an error.
    Gpu,
}

impl Backend {
    /// Every choice, for menus and help text.
    pub const ALL: [Backend; 3] = [Backend::Auto, Backend::Cpu, Backend::Gpu];

    /// The choice's name (`auto`, `cpu`, `gpu`).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Backend::ALL
            .into_iter()
            .find(|b| b.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown backend {s:?}: expected auto, cpu or gpu"))
    }
}

/// The device a [`Backend`] choice resolved to: a GPU context, or the CPU
/// with the reason the GPU was passed over.
#[derive(Debug, Clone)]
pub struct Device {
    backend: Backend,
    gpu: Option<Arc<GpuContext>>,
    format: SpectrumFormat,
    notes: Vec<String>,
}

impl Device {
    /// Resolves `backend` with the default [`GpuOptions`] (see
    /// [`Device::open_with`]).
    pub fn open(backend: Backend) -> Result<Self, GpuError> {
        Self::open_with(backend, &GpuOptions::default())
    }

    /// Resolves `backend`: `cpu` probes nothing; `gpu` opens an adapter or
    /// fails; `auto` opens one and keeps it when it is hardware, noting why
    /// the CPU renders otherwise (no adapter, a software rasterizer).
    pub fn open_with(backend: Backend, options: &GpuOptions) -> Result<Self, GpuError> {
        let mut device = Self::cpu(backend);
        match backend {
            Backend::Cpu => {}
            Backend::Gpu => device.gpu = Some(Arc::new(GpuContext::new(options)?)),
            // A software adapter is refused before its device is created.
            Backend::Auto => match GpuContext::choose_adapter(options) {
                Ok((_, adapter)) if adapter.get_info().device_type == wgpu::DeviceType::Cpu => {
                    device.notes.push(format!(
                        "rendering on the CPU: the only GPU adapter is {}, a software rasterizer, slower than \
                         the CPU renderer (the gpu backend uses it anyway)",
                        GpuContext::describe_adapter(&adapter)
                    ))
                }
                Ok((instance, adapter)) => match GpuContext::from_adapter(instance, adapter, options.limits.clone()) {
                    Ok(ctx) => device.gpu = Some(Arc::new(ctx)),
                    Err(e) => device.notes.push(format!("rendering on the CPU: {e}")),
                },
                Err(e) => device.notes.push(format!("rendering on the CPU: {e}")),
            },
        }
        Ok(device)
    }

    /// A device on a context someone else opened (a viewer's window
    /// device), with `backend`'s rules for a software adapter.
    pub fn with_context(backend: Backend, ctx: Arc<GpuContext>) -> Self {
        let mut device = Self::cpu(backend);
        match backend {
            Backend::Cpu => {}
            Backend::Auto if ctx.is_software() => device.notes.push(format!(
                "rendering on the CPU: {} is a software rasterizer, slower than the CPU renderer",
                ctx.describe()
            )),
            Backend::Auto | Backend::Gpu => device.gpu = Some(ctx),
        }
        device
    }

    fn cpu(backend: Backend) -> Self {
        Self {
            backend,
            gpu: None,
            format: SpectrumFormat::Complex32,
            notes: Vec::new(),
        }
    }

    /// How the GPU stores the term spectra (default
    /// [`SpectrumFormat::Complex32`]; the packed half-float format needs
    /// the trilinear kernel).
    pub fn textures(mut self, format: SpectrumFormat) -> Self {
        self.format = format;
        self
    }

    /// The choice this device was opened for.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The GPU frames will run on, if any.
    pub fn gpu(&self) -> Option<&Arc<GpuContext>> {
        self.gpu.as_ref()
    }

    /// Why frames run where they do, and any plan changed for the device,
    /// in order (empty when the choice was taken as asked).
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Falls back to the CPU for `why` (`auto`), or fails (`gpu`).
    fn refuse(&mut self, why: String) -> Result<(), GpuError> {
        if self.backend == Backend::Gpu {
            return Err(GpuError::Unsupported(why));
        }
        self.notes.push(format!("rendering on the CPU: {why}"));
        self.gpu = None;
        Ok(())
    }

    /// Fits `fvr`'s plan to the device before anything is built. A GPU
    /// renders f32 plans whose term textures fit its 3D texture size and
    /// its memory (the textures are created and dropped again,
    /// [`check_spectrum_allocates`]: a driver may refuse one texture over
    /// its largest allocation): a plan that does not fit is replanned with
    /// the cheapest lower oversampling that does (unless the oversampling
    /// was fixed), with a note; otherwise, or for an f64 plan, `auto` falls
    /// back to the CPU and `gpu` fails.
    pub fn fit<'a>(&mut self, fvr: Fvr<'a>) -> Result<Fvr<'a>, GpuError> {
        let Some(ctx) = self.gpu.clone() else {
            return Ok(fvr);
        };
        let (_, plan) = fvr.plan()?;
        if plan.precision == Precision::F64 {
            self.refuse(
                "the plan is f64 (a fixed f64 precision, or a tolerance f32 rounding cannot meet); the GPU \
                 renders f32 plans"
                    .into(),
            )?;
            return Ok(fvr);
        }
        let format = self.format;
        let fits = |p: &RenderPlan| check_spectrum_allocates(&ctx, &p.shape, p.kernel.width(), format);
        let Err(too_big) = fits(&plan) else {
            return Ok(fvr);
        };
        if fvr.plan_request().oversampling.is_none() {
            for sigma in OVERSAMPLINGS[1..].iter().copied().filter(|&s| s < plan.sigma) {
                let cheaper = fvr.clone().oversampling(sigma);
                let Ok((_, p)) = cheaper.plan() else { continue };
                if p.precision == Precision::F32 && fits(&p).is_ok() {
                    self.notes.push(format!(
                        "{}: {too_big}; planned oversampling {sigma} instead of {} for the GPU (kernel {}, \
                         predicted error {:.2e})",
                        ctx.describe(),
                        plan.sigma,
                        p.kernel.describe(),
                        p.predicted_error
                    ));
                    return Ok(cheaper);
                }
            }
        }
        let fixed = match fvr.plan_request().oversampling {
            Some(sigma) => format!(" (the oversampling was fixed at {sigma}, so it was not lowered)"),
            None => String::new(),
        };
        self.refuse(format!("the plan does not fit {}: {too_big}{fixed}", ctx.describe()))?;
        Ok(fvr)
    }

    /// A renderer of frames of `geometry` from `prepared`: on the GPU when
    /// the device has one (uploading the spectrum), else on the CPU in the
    /// plan's precision. A GPU that cannot take the frame after all (an f64
    /// spectrum, an image pass over a limit, out of memory) is an error
    /// for `gpu`; for `auto` the CPU renders, and [`Renderer::notes`]
    /// says why.
    pub fn renderer(&self, prepared: &Prepared, geometry: ImageGeometry) -> Result<Renderer, GpuError> {
        let mut notes = self.notes.clone();
        if let Some(ctx) = &self.gpu {
            match GpuFrames::new(ctx, prepared, geometry, self.format) {
                Ok(frames) => {
                    return Ok(Renderer {
                        inner: Inner::Gpu(Box::new(frames)),
                        notes,
                    })
                }
                Err(e) if self.backend == Backend::Gpu => return Err(e),
                Err(e) => notes.push(format!(
                    "rendering on the CPU: {} cannot take this frame: {e}",
                    ctx.describe()
                )),
            }
        }
        Ok(Renderer {
            inner: Inner::Cpu(Box::new(prepared.renderer(geometry)?)),
            notes,
        })
    }
}

/// Frames of one image geometry from a [`Prepared`] scene, on the CPU or
/// the GPU ([`Device::renderer`]); the same calls either way.
#[derive(Debug)]
pub struct Renderer {
    inner: Inner,
    notes: Vec<String>,
}

#[derive(Debug)]
enum Inner {
    Cpu(Box<FrameRenderer>),
    Gpu(Box<GpuFrames>),
}

impl Renderer {
    /// A new image of `view`.
    pub fn render(&mut self, view: &View) -> Result<Image, GpuError> {
        let mut image = self.new_image();
        self.render_into(view, &mut image)?;
        Ok(image)
    }

    /// Renders `view` into `out` (of the renderer's geometry), waiting for
    /// the GPU and reading the frame back. The timings are the CPU's
    /// stages, or the GPU's passes where it has timestamp queries (else the
    /// frame's wall time, as its slice). Allocates nothing on the CPU path.
    pub fn render_into(&mut self, view: &View, out: &mut Image) -> Result<FrameTimings, GpuError> {
        match &mut self.inner {
            Inner::Cpu(r) => Ok(r.render_into(view, out)?),
            Inner::Gpu(g) => g.render_into(view, out),
        }
    }

    /// Shades the next frames with `scene` (see [`FrameRenderer::set_scene`]).
    pub fn set_scene(&mut self, scene: Scene) -> Result<(), GpuError> {
        match &mut self.inner {
            Inner::Cpu(r) => Ok(r.set_scene(scene)?),
            Inner::Gpu(g) => g.set_scene(scene),
        }
    }

    /// Shades the next frames with `lights` in place of the scene's (see
    /// [`FrameRenderer::set_lights`]); allocates nothing once the scene has
    /// held as many lights.
    pub fn set_lights(&mut self, lights: &[Light]) -> Result<(), GpuError> {
        match &mut self.inner {
            Inner::Cpu(r) => Ok(r.set_lights(lights)?),
            Inner::Gpu(g) => g.set_lights(lights),
        }
    }

    /// The scene the frames are shaded with.
    pub fn scene(&self) -> &Scene {
        match &self.inner {
            Inner::Cpu(r) => r.scene(),
            Inner::Gpu(g) => &g.scene,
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
        match &self.inner {
            Inner::Cpu(r) => r.frame_grid(),
            Inner::Gpu(g) => g.renderer.frame_grid(),
        }
    }

    /// Renders `views` one after another into `out` (`views.len()` images
    /// of the renderer's geometry, in order), each with its own default
    /// light under [`BatchLighting::FollowView`] (shaded scenes), through
    /// `image` (of the renderer's geometry); `progress` gets the count
    /// done. The GPU's batch path: the CPU's is
    /// [`Prepared::render_many`], on every core.
    pub fn render_views(
        &mut self,
        views: &[View],
        lighting: BatchLighting,
        image: &mut Image,
        out: &mut [f32],
        mut progress: impl FnMut(usize),
    ) -> Result<(), GpuError> {
        let per = image.data().len();
        let follow = lighting == BatchLighting::FollowView && self.scene().model.is_shaded();
        for (i, (view, slot)) in views.iter().zip(out.chunks_mut(per)).enumerate() {
            if follow {
                self.set_lights(&[fvr_core::defaults::light(view)])?;
            }
            self.render_into(view, image)?;
            slot.copy_from_slice(image.data());
            progress(i + 1);
        }
        Ok(())
    }

    /// The GPU frame passes' workgroups (`None` on the CPU).
    pub fn workgroups(&self) -> Option<FrameWorkgroups> {
        match &self.inner {
            Inner::Cpu(_) => None,
            Inner::Gpu(g) => Some(g.renderer.workgroups()),
        }
    }

    /// Rebuilds the GPU's frame passes with `workgroups` (the uploaded
    /// spectrum stays): how `fvr bench` compares the slice pass's shapes
    /// and the FFT's workgroups on one adapter. On an error (a setting
    /// over the device's limits) the passes are as before.
    ///
    /// # Errors
    /// [`GpuError::Unsupported`] on the CPU, and the passes' errors.
    pub fn set_workgroups(&mut self, workgroups: FrameWorkgroups) -> Result<(), GpuError> {
        match &mut self.inner {
            Inner::Cpu(_) => Err(GpuError::Unsupported("GPU workgroups: frames run on the CPU".into())),
            Inner::Gpu(g) => {
                if g.renderer.workgroups() != workgroups {
                    let geometry = g.renderer.geometry();
                    g.renderer = GpuRenderer::with_workgroups(&g.ctx, &g.spectrum, geometry, workgroups)?;
                }
                Ok(())
            }
        }
    }

    /// Whether frames run on the GPU.
    pub fn is_gpu(&self) -> bool {
        matches!(self.inner, Inner::Gpu(_))
    }

    /// The GPU context and frame passes, for a viewer that draws the
    /// frame's texture without reading it back (`None` on the CPU).
    pub fn gpu(&self) -> Option<(&GpuContext, &GpuRenderer)> {
        match &self.inner {
            Inner::Cpu(_) => None,
            Inner::Gpu(g) => Some((&g.ctx, &g.renderer)),
        }
    }

    /// Why frames run where they do (the device's notes, and a GPU that
    /// could not take this frame), in order.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Where frames run, in words: `CPU, N threads` or the GPU adapter and
    /// its term textures.
    pub fn describe(&self) -> String {
        match &self.inner {
            Inner::Cpu(_) => format!("CPU, {} threads", rayon::current_num_threads()),
            Inner::Gpu(g) => format!(
                "GPU, {}{}; term textures {}{}",
                g.ctx.describe(),
                if g.ctx.is_software() {
                    ", a software rasterizer"
                } else {
                    ""
                },
                match g.spectrum.format() {
                    SpectrumFormat::Complex32 => "rg32float",
                    SpectrumFormat::PackedHalf => "rgba16float (two terms each, hardware trilinear)",
                },
                {
                    let w = g.renderer.workgroups();
                    let mut set = String::new();
                    if w.slice != FrameWorkgroups::DEFAULT.slice {
                        set += &format!("; slice workgroup {}", w.slice);
                    }
                    if w.fft != FrameWorkgroups::DEFAULT.fft {
                        set += &format!("; FFT workgroup {}", w.fft);
                    }
                    set
                }
            ),
        }
    }
}

/// A prepared scene's frames on the GPU: the upload and the passes, built
/// once; the scene's term weights, recomputed on relighting.
struct GpuFrames {
    ctx: Arc<GpuContext>,
    spectrum: GpuSpectrum,
    renderer: GpuRenderer,
    terms: TermSet,
    scene: Scene,
    weights: Vec<TermWeight>,
    /// The lights [`GpuFrames::set_lights`] swaps out, kept for reuse.
    spare_lights: Vec<Light>,
}

impl fmt::Debug for GpuFrames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpuFrames")
            .field("ctx", &self.ctx)
            .field("frame_grid", &self.renderer.frame_grid())
            .field("scene", &self.scene)
            .finish_non_exhaustive()
    }
}

impl GpuFrames {
    fn new(
        ctx: &Arc<GpuContext>,
        prepared: &Prepared,
        geometry: ImageGeometry,
        format: SpectrumFormat,
    ) -> Result<Self, GpuError> {
        let Spectrum::F32(spectrum) = prepared.spectrum() else {
            return Err(GpuError::Unsupported(
                "the spectrum is f64; the GPU renders f32 plans".into(),
            ));
        };
        let uploaded = GpuSpectrum::upload_with(ctx, spectrum, format)?;
        let renderer = GpuRenderer::new(ctx, &uploaded, geometry)?;
        let terms = prepared.terms().clone();
        let scene = prepared.scene().clone();
        let mut weights = vec![TermWeight::constant(0.0); terms.terms().len()];
        terms.weights(&scene, &mut weights).map_err(fvr_core::Error::from)?;
        Ok(Self {
            ctx: Arc::clone(ctx),
            spectrum: uploaded,
            renderer,
            terms,
            scene,
            weights,
            spare_lights: Vec::new(),
        })
    }

    fn render_into(&mut self, view: &View, out: &mut Image) -> Result<FrameTimings, GpuError> {
        let t = Instant::now();
        let emission = self.terms.emission(&self.scene, &self.weights);
        self.renderer.render(&self.ctx, view, &emission, None)?;
        self.renderer.finish(&self.ctx)?;
        let wall = t.elapsed();
        let timings = match self.renderer.timings(&self.ctx)? {
            Some(g) => FrameTimings {
                slice: g.slice,
                inverse_fft: g.inverse_fft,
                finish: g.finish,
            },
            None => FrameTimings {
                slice: wall,
                ..Default::default()
            },
        };
        self.renderer.read_image(&self.ctx, out)?;
        Ok(timings)
    }

    fn set_scene(&mut self, scene: Scene) -> Result<(), GpuError> {
        self.terms
            .weights(&scene, &mut self.weights)
            .map_err(fvr_core::Error::from)?;
        self.scene = scene;
        Ok(())
    }

    fn set_lights(&mut self, lights: &[Light]) -> Result<(), GpuError> {
        self.terms
            .relight(&mut self.scene, lights, &mut self.spare_lights, &mut self.weights)
            .map_err(|e| fvr_core::Error::from(e).into())
    }
}
