//! What `render` and `plan` share: the source, the view and image, the
//! shading scene, its term set, the FVR plan and the predicted frame work,
//! all resolved from the command line before any sample is loaded; and the
//! libraries' errors back to the flags they come from.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use fvr::scene::SceneOptions;
use fvr::source::Source;
use fvr_core::geometry::GeometryError;
use fvr_core::io::{LoadOptions, RawLayout, DEFAULT_MAX_VOXELS};
use fvr_core::pipeline;
use fvr_core::plan::{Crop, PlanError, PlanRequest, RenderPlan};
use fvr_core::shading::{AutoDiffuse, AutoNoiseFloor, Light, Scene, ShadingError, ShadingModel, TermSet};
use fvr_core::{DVec3, ImageGeometry, View};

use crate::args::{Band, InputArgs, PlanArgs, RawArgs, SceneArgs, SetupArgs, ViewArgs};
use crate::console::note;

/// Rays travel this way by default (`fvr_core::defaults`, shared with the viewer).
pub const DEFAULT_VIEW: [f64; 3] = fvr_core::defaults::VIEW_DIRECTION;

/// Where the scene's lights came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LightSource {
    /// `--light`.
    Given,
    /// The default light from the upper left of the view.
    Default,
    /// None: `--env-map` alone lights the scene.
    Environment,
}

/// The resolved command line of `render` and `plan`.
pub struct Setup {
    /// The volume source (probed, not loaded).
    pub source: Source,
    /// The view.
    pub view: View,
    /// The image geometry.
    pub geom: ImageGeometry,
    /// The emission model and its parameters.
    pub scene: Scene,
    /// Where the lights came from.
    pub lights: LightSource,
    /// The environment map file, when one lights the scene.
    pub env_map: Option<PathBuf>,
    /// The term volumes the scene needs.
    pub terms: TermSet,
    /// Whether GCHS term volumes serve any light (`--relightable`).
    pub relightable: bool,
    /// Whether kd is the volume's balanced weight (`--diffuse auto`, the
    /// default), computed once the volume is loaded.
    pub auto_diffuse: bool,
    /// Whether the noise floor is measured on the volume's background
    /// (`--noise-floor auto`, the default), once the volume is loaded.
    pub auto_noise_floor: bool,
}

impl Setup {
    /// Resolves everything but the plan, checking every flag; loads nothing
    /// but the file header and the environment map.
    pub fn resolve(args: &SetupArgs) -> Result<Self> {
        let view = make_view(&args.view)?;
        let source = resolve_source(&args.input)?;
        let geom = make_geometry(&args.view, source.bounding_radius())?;
        let (scene, lights, options) = make_scene(&args.scene, &view, source.spacing())?;
        let (auto_diffuse, auto_noise_floor) = (options.auto_diffuse(), options.auto_noise_floor());
        let terms = TermSet::plan(&scene, args.scene.relightable).map_err(|e| scene_error(e, &args.scene))?;
        Ok(Self {
            source,
            view,
            geom,
            scene,
            lights,
            env_map: args.scene.env_map.clone(),
            terms,
            relightable: args.scene.relightable,
            auto_diffuse,
            auto_noise_floor,
        })
    }

    /// What the plan is asked for: the flags, with the band cropped to
    /// this image's pixel size unless `--band full`.
    pub fn request(&self, args: &PlanArgs) -> PlanRequest {
        let crop = match args.band {
            Band::Full => None,
            Band::Auto | Band::Image => Some(Crop {
                pixel_size: self.geom.pixel_size,
                spacing: self.source.spacing(),
                always: args.band == Band::Image,
            }),
        };
        plan_request(args, crop, self.scene.depth_cue)
    }

    /// The FVR plan for this scene's term volumes (the library's planner,
    /// [`fvr_core::pipeline::plan`], from the header's dimensions), its
    /// errors naming the flags.
    pub fn plan(&self, args: &PlanArgs) -> Result<RenderPlan> {
        let request = self.request(args);
        pipeline::plan(self.source.dims(), &self.scene, self.relightable, &request)
            .map(|(_, plan)| plan)
            .map_err(|e| self.error(e, args))
    }

    /// A library error, naming the flag it comes from.
    pub fn error(&self, e: fvr_core::Error, args: &PlanArgs) -> anyhow::Error {
        match e {
            fvr_core::Error::Plan(e) => plan_error(e, args, &self.terms, self.request(args).crop),
            other => anyhow!(other),
        }
    }

    /// One line describing the scene: model, weights, smoothing, depth cue;
    /// kd as computed when `auto` is given, else as the flags set it.
    pub fn describe_scene(&self, auto: Option<&AutoDiffuse>) -> String {
        let s = &self.scene;
        let diffuse = match auto {
            Some(a) => a.to_string(),
            None if self.auto_diffuse => {
                "auto (0.3 x mean density / (mean response x mean |grad f|), from the volume)".to_string()
            }
            None => s.diffuse.to_string(),
        };
        let cue = if s.depth_cue > 0.0 {
            format!("depth cue {}", s.depth_cue)
        } else {
            "no depth cue".to_string()
        };
        if !s.model.is_shaded() {
            return format!("none (the density itself), {cue}");
        }
        format!(
            "{}, ambient {}, diffuse {diffuse}, gradient smoothing {} world units, {cue}",
            s.model, s.ambient, s.smoothing
        )
    }

    /// The gradient noise floor for the report (`None` for plain FVR): as
    /// measured when `auto` is given, else as the flags set it.
    pub fn describe_noise_floor(&self, auto: Option<&AutoNoiseFloor>) -> Option<String> {
        if !self.scene.model.is_shaded() {
            return None;
        }
        Some(match auto {
            Some(a) => a.to_string(),
            None if self.auto_noise_floor => "auto (3 x the median |grad f| of the background, from the volume)".into(),
            None if self.scene.noise_floor > 0.0 => self.scene.noise_floor.to_string(),
            None => "off".into(),
        })
    }

    /// One line per light (and the environment), for the report.
    pub fn describe_lights(&self) -> Vec<String> {
        if !self.scene.model.is_shaded() {
            return Vec::new();
        }
        let mut v: Vec<String> = self
            .scene
            .lights
            .iter()
            .map(|l| {
                let d = l.direction;
                format!(
                    "towards ({:.4}, {:.4}, {:.4}), intensity {}{}",
                    d.x,
                    d.y,
                    d.z,
                    l.intensity,
                    if self.lights == LightSource::Default {
                        " (default: from the upper left of the view)"
                    } else {
                        ""
                    }
                )
            })
            .collect();
        if let Some(p) = &self.env_map {
            v.push(format!("environment {} (projected onto the SH bands)", p.display()));
        }
        v
    }
}

fn fmt_vec(v: [f64; 3]) -> String {
    format!("{},{},{}", v[0], v[1], v[2])
}

/// The loader options the raw flags and `--spacing` ask for.
pub fn load_options(raw: &RawArgs) -> LoadOptions {
    LoadOptions {
        spacing: raw.spacing,
        raw: raw.dims.map(|dims| RawLayout {
            dims,
            dtype: raw.dtype.unwrap_or(fvr_core::io::DType::F32),
            endian: raw.endian.unwrap_or_default(),
        }),
        ..LoadOptions::default()
    }
}

/// The source the input flags name, its header read and checked (or the
/// phantom grid) without reading the samples.
pub fn resolve_source(args: &InputArgs) -> Result<Source> {
    if let Some(kind) = args.phantom {
        let dims = args.phantom_size;
        let voxels = dims.iter().try_fold(1usize, |a, &n| a.checked_mul(n));
        if voxels.is_none_or(|v| v > DEFAULT_MAX_VOXELS) {
            bail!(
                "--phantom-size {}x{}x{}: more than {DEFAULT_MAX_VOXELS} voxels",
                dims[0],
                dims[1],
                dims[2]
            );
        }
        let spacing = args.raw.spacing.unwrap_or([1.0; 3]);
        return Ok(Source::Phantom { kind, dims, spacing });
    }
    let opts = load_options(&args.raw);
    if args.input.is_none() && opts.raw.is_some() {
        bail!("--dims, --dtype and --endian describe a raw file: give it with --input");
    }
    Source::open(args.input.as_deref(), opts).map_err(|e| match e {
        fvr::Error::Input { path: Some(_), .. } => anyhow::Error::new(e).context("cannot read --input"),
        e => e.into(),
    })
}

/// A library error, prefixed with the flag whose path (or a path below it)
/// it is about, as `flags` pairs them; any other error as it is.
pub fn flag_error(e: fvr::Error, flags: &[(&str, Option<&Path>)]) -> anyhow::Error {
    let flag = e.path().and_then(|p| {
        flags
            .iter()
            .find(|(_, given)| given.is_some_and(|g| p.starts_with(g)))
            .map(|(flag, _)| *flag)
    });
    match flag {
        Some(flag) => anyhow!("{flag} {e}"),
        None => e.into(),
    }
}

/// The view from `--view` and `--up`.
pub fn make_view(args: &ViewArgs) -> Result<View> {
    let dir = DVec3::from_array(args.view.unwrap_or(DEFAULT_VIEW));
    let view_flag = || match args.view {
        Some(v) => format!("--view {}", fmt_vec(v)),
        None => "the default view".to_string(),
    };
    let result = match (args.view, args.up) {
        (None, None) => View::new(dir, DVec3::from_array(fvr_core::defaults::VIEW_UP)),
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

/// The image geometry from `--size` and `--pixel-size` (or the bounding sphere).
pub fn make_geometry(args: &ViewArgs, radius: f64) -> Result<ImageGeometry> {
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

/// The scene from the shading flags; `spacing` gives the default smoothing.
/// Refuses bad numbers and combinations naming the flag, and reads and
/// projects `--env-map`. Also returns the options the scene was built from
/// (which of its values are measured on the volume).
pub fn make_scene(args: &SceneArgs, view: &View, spacing: [f64; 3]) -> Result<(Scene, LightSource, SceneOptions)> {
    let mut model = args.shading;
    if let Some(order) = args.sh_order {
        match &mut model {
            ShadingModel::Sh { order: o } => *o = order,
            _ => note("--sh-order applies to --shading sh only"),
        }
    }
    if !model.is_shaded()
        && (!args.lights.is_empty()
            || args.ambient.is_some()
            || args.diffuse.is_some()
            || args.smooth.is_some()
            || args.noise_floor.is_some())
    {
        note("--light, --ambient, --diffuse, --smooth and --noise-floor apply to shaded models only (not --shading none)");
    }
    if args.relightable && model != ShadingModel::Gchs {
        note("--relightable applies to --shading gchs only");
    }
    let (lights, source) = if !args.lights.is_empty() {
        (Some(args.lights.clone()), LightSource::Given)
    } else if args.env_map.is_some() {
        (Some(Vec::new()), LightSource::Environment)
    } else {
        (None, LightSource::Default)
    };
    let options = scene_options(args, model, lights);
    let mut scene = options.scene(spacing, view).map_err(|e| scene_error(e, args))?;
    if let Some(path) = &args.env_map {
        let ShadingModel::Sh { order } = model else {
            bail!(
                "--env-map {}: {} (use --shading sh)",
                path.display(),
                ShadingError::EnvironmentNeedsSh(model)
            );
        };
        // The loader's errors start with the path.
        let env = fvr_core::io::load_env_map(path).context("cannot read --env-map")?;
        let sh = fvr_core::sh::project_environment(&env, order)
            .with_context(|| format!("--env-map {}: cannot project it onto the SH bands", path.display()))?;
        scene.environment = Some(sh);
        scene.validate().map_err(|e| scene_error(e, args))?;
    }
    Ok((scene, source, options))
}

/// The library's scene options from the shading flags, for `model` (with
/// `--sh-order` applied) and the lights resolved above.
fn scene_options(args: &SceneArgs, model: ShadingModel, lights: Option<Vec<Light>>) -> SceneOptions {
    SceneOptions {
        model,
        lights,
        ambient: args.ambient,
        diffuse: args.diffuse.unwrap_or_default(),
        smoothing: args.smooth,
        noise_floor: args.noise_floor.unwrap_or_default(),
        depth_cue: args.depth_cue,
    }
}

/// A scene error, prefixed with the flag it comes from.
pub fn scene_error(e: ShadingError, args: &SceneArgs) -> anyhow::Error {
    match &e {
        ShadingError::BadParameter { name, value, .. } => {
            let flag = match *name {
                "ambient" => "--ambient",
                "diffuse" => "--diffuse",
                "smoothing" => "--smooth",
                "depth cue" => "--depth-cue",
                "noise floor" => "--noise-floor",
                _ => return anyhow!("{e}"),
            };
            anyhow!("{flag} {value}: {e}")
        }
        ShadingError::BadLight(_) | ShadingError::BadIntensity(_) => anyhow!("--light: {e}"),
        ShadingError::BadShOrder(o) => anyhow!("--sh-order {o}: {e}"),
        ShadingError::EnvironmentNeedsSh(_) => match &args.env_map {
            Some(p) => anyhow!("--env-map {}: {e} (use --shading sh)", p.display()),
            None => anyhow!("{e}"),
        },
        _ => anyhow!("shading: {e}"),
    }
}

/// The plan request of the flags, for `crop` and frames with `depth_cue`.
fn plan_request(args: &PlanArgs, crop: Option<Crop>, depth_cue: f64) -> PlanRequest {
    PlanRequest {
        kernel: args.kernel,
        oversampling: args.oversampling,
        tolerance: args.tolerance,
        precision: args.precision,
        memory_limit: args.memory.unwrap_or(args.memory_limit.saturating_mul(1 << 20)),
        crop,
        depth_cue,
    }
}

/// A plan error, prefixed with the flag it comes from and what would help.
pub fn plan_error(e: PlanError, args: &PlanArgs, terms: &TermSet, crop: Option<Crop>) -> anyhow::Error {
    let n = terms.terms().len();
    let flag = match &e {
        PlanError::BadTolerance(t) => format!("--tolerance {t}"),
        PlanError::Unreachable { tolerance, .. } | PlanError::TooFine { tolerance, .. } => {
            format!("--tolerance {tolerance:e}")
        }
        PlanError::BadOversampling(s) => format!("--oversampling {s}"),
        PlanError::TooLarge { .. } => match args.memory {
            Some(b) => format!("--memory {b}"),
            None => format!("--memory-limit {}", args.memory_limit),
        },
        PlanError::BadPrecision(p) => format!("--precision {p}"),
        PlanError::BadPixelSize(p) => format!("--pixel-size {p}"),
    };
    let mut why = match &e {
        PlanError::TooLarge { .. } if n > 1 => format!(
            " (the spectrum holds one copy per term volume: {} needs {n}, --shading none 1)",
            terms.model()
        ),
        _ => String::new(),
    };
    if matches!(e, PlanError::TooLarge { .. }) {
        why += match crop {
            None => "; --band auto or image keeps only the band the image shows",
            Some(_) => "; this is already cropped to the band the image shows (a smaller --size or a coarser --pixel-size needs less)",
        };
    }
    anyhow!("{flag}: {e}{why}")
}

/// One line on the band the plan's spectrum keeps.
pub fn band_text(plan: &RenderPlan, dims: [usize; 3]) -> String {
    let sh = &plan.shape;
    if !plan.is_cropped() {
        return "the whole Nyquist box (any zoom)".to_string();
    }
    let whole = fvr_core::spectrum::SpectrumShape::new(dims, plan.sigma, plan.kernel.width(), sh.terms);
    let nyq = sh.grid.map(|m| m / 2);
    format!(
        "|q| <= {}x{}x{} of {}x{}x{} (the frequencies images at this pixel size or coarser show; \
         {:.1} % of the whole spectrum's {}); preprocessing peaks at {}",
        sh.band[0],
        sh.band[1],
        sh.band[2],
        nyq[0],
        nyq[1],
        nyq[2],
        100.0 * sh.len() as f64 / whole.len() as f64,
        fvr::common::mib(whole.bytes(plan.precision.bytes())),
        fvr::common::mib(plan.peak_bytes(dims)),
    )
}
