//! The clap structs of `render`, `plan` and `info` and the flag groups
//! they share (the input, the view, the scene, the plan); `main.rs`
//! gathers them with the other commands' own into the command line.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use fvr_core::io::{BitDepth, DType, Endian};
use fvr_core::kernel::KernelChoice;
use fvr_core::phantom::PhantomKind;
use fvr_core::plan::Precision;
use fvr_core::raycast::Interpolation;
use fvr_core::shading::{Light, ShadingModel};
use fvr_core::tonemap::Colormap;
use fvr_gpu::Backend;

use crate::parse;

/// The default of every `--cache-size` flag, as the flag spells it:
/// [`fvr_core::cache::DEFAULT_MAX_BYTES`] (4 GiB), whose documentation says why.
pub(crate) const DEFAULT_CACHE_SIZE: &str = "4G";

/// How the projection is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Method {
    /// Fourier volume rendering: preprocess once, then slice + 2D inverse FFT per frame.
    Fvr,
    /// The reference ray caster: march every ray through the volume.
    Raycast,
}

/// How much of the spectrum FVR keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub(crate) enum Band {
    /// The band the image shows when the full spectrum exceeds the memory
    /// limit, else the whole spectrum.
    #[default]
    Auto,
    /// The whole Nyquist box of the volume.
    Full,
    /// Only the band the image shows (the same image; less memory and
    /// preprocessing when the volume is finer than the image).
    Image,
}

/// How the GPU stores the term spectra.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub(crate) enum GpuTextures {
    /// One complex f32 per texel (`rg32float`), read texel by texel: every kernel.
    #[default]
    F32,
    /// Two complex f16 per texel (`rgba16float`) through the hardware
    /// trilinear filter: half the memory and fewer fetches, `--kernel
    /// trilinear` only, about 1.5e-4 relative error added.
    F16,
}

/// How to read a headerless raw file.
#[derive(Debug, Clone, Args)]
pub(crate) struct RawArgs {
    /// Read the input as raw samples with these dimensions (x fastest); needs --dtype.
    #[arg(long, value_name = "NXxNYxNZ", value_parser = parse::dims, requires = "dtype")]
    pub(crate) dims: Option<[usize; 3]>,
    /// Sample type of a raw file: u8, i8, u16, i16, u32, i32, u64, i64, f32, f64.
    #[arg(long, value_name = "TYPE", requires = "dims")]
    pub(crate) dtype: Option<DType>,
    /// Byte order of a raw file's samples [default: little].
    #[arg(long, value_name = "little|big", requires = "dims")]
    pub(crate) endian: Option<Endian>,
    /// Voxel spacing in world units (mm), overriding the file's.
    #[arg(long, value_name = "SX,SY,SZ", value_parser = parse::spacing)]
    pub(crate) spacing: Option<[f64; 3]>,
}

/// Where the volume comes from (`render` and `plan`).
#[derive(Debug, Clone, Args)]
pub(crate) struct InputArgs {
    /// Volume: NIfTI (.nii, .nii.gz), NRRD (.nrrd, .nhdr), numpy (.npy), a folder of DICOM slices, or raw with --dims/--dtype
    /// [default: the bundled assets/colin27_t1.nii.gz].
    #[arg(long, short, value_name = "PATH", help_heading = "Input")]
    pub(crate) input: Option<PathBuf>,
    #[command(flatten, next_help_heading = "Input")]
    pub(crate) raw: RawArgs,
    /// Render an analytic phantom instead of a file: spheres, shepp-logan or blobs.
    #[arg(
        long,
        value_name = "KIND",
        conflicts_with_all = ["input", "dims", "dtype", "endian"],
        help_heading = "Input"
    )]
    pub(crate) phantom: Option<PhantomKind>,
    /// Phantom grid: N (a cube) or NXxNYxNZ.
    #[arg(
        long,
        value_name = "N|NXxNYxNZ",
        value_parser = parse::dims,
        default_value = "128",
        allow_hyphen_values = true,
        help_heading = "Input"
    )]
    pub(crate) phantom_size: [usize; 3],
}

/// The view and the image geometry (`render` and `plan`).
#[derive(Debug, Clone, Args)]
pub(crate) struct ViewArgs {
    /// Direction the rays travel [default: 0.5,-1,-0.45: the head from front-left-above].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse::vec3, allow_hyphen_values = true, help_heading = "View")]
    pub(crate) view: Option<[f64; 3]>,
    /// Up hint for the image's vertical axis [default: +z, or +y when looking along z].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse::vec3, allow_hyphen_values = true, help_heading = "View")]
    pub(crate) up: Option<[f64; 3]>,
    /// Image size in pixels: W (square) or WxH.
    #[arg(long, value_name = "W[xH]", value_parser = parse::image_size, default_value = "512", allow_hyphen_values = true, help_heading = "View")]
    pub(crate) size: (usize, usize),
    /// Pixel size in world units [default: the volume's bounding sphere fits the image].
    #[arg(long, value_name = "P", value_parser = parse::number, allow_hyphen_values = true, help_heading = "View")]
    pub(crate) pixel_size: Option<f64>,
}

/// What is integrated along the rays: the shading model, lights, depth cue
/// (`render` and `plan`).
#[derive(Debug, Clone, Args)]
pub(crate) struct SceneArgs {
    /// Shading model: none (plain FVR of the density), hemispherical, gchs
    /// (gamma-corrected hemispherical), sh (spherical harmonics, see --sh-order)
    /// or diffuse (exact Lambertian, baked for the lights).
    #[arg(long, value_name = "MODEL", default_value = "sh", help_heading = "Shading")]
    pub(crate) shading: ShadingModel,
    /// Spherical-harmonic order of --shading sh: 2 (7 term volumes) or 4 (16) [default: 2].
    #[arg(long, value_name = "2|4", help_heading = "Shading")]
    pub(crate) sh_order: Option<usize>,
    /// A directional light: the direction towards the light in world
    /// coordinates and its intensity [default intensity 1]; repeat for more
    /// lights [default: one light of intensity 1 from the upper left of the
    /// view, normalize(-right + up - view), or none with --env-map].
    #[arg(
        long = "light",
        value_name = "X,Y,Z[:I]",
        value_parser = parse::light,
        allow_hyphen_values = true,
        help_heading = "Shading"
    )]
    pub(crate) lights: Vec<Light>,
    /// Ambient weight ka of the density [default: 0.3].
    #[arg(long, value_name = "KA", value_parser = parse::number, allow_hyphen_values = true, help_heading = "Shading")]
    pub(crate) ambient: Option<f64>,
    /// Diffuse weight kd, or auto: 0.3 x the volume's mean density over the
    /// model's mean response (1/4; 1/2 hemispherical) x its mean smoothed
    /// gradient magnitude, so the diffuse part averages the paper's ambient
    /// part 0.3 f whatever the volume's size and units (kd = 1 leaves a
    /// head's diffuse part at a tenth of the image) [default: auto].
    #[arg(long, value_name = "KD|auto", value_parser = parse::diffuse, allow_hyphen_values = true, help_heading = "Shading")]
    pub(crate) diffuse: Option<fvr::Diffuse>,
    /// Gradient noise floor T: the diffuse part sees max(|grad f| - T, 0),
    /// so the background's noise does not light the volume's box; auto
    /// measures T on the background (3 x the median |grad f| of its voxels,
    /// 0 for a background without noise), off is none. A floor makes the
    /// linear part of hemispherical, relightable GCHS and SH shading three
    /// term volumes of its own [default: auto].
    #[arg(long, value_name = "T|auto|off", value_parser = parse::noise_floor, allow_hyphen_values = true, help_heading = "Shading")]
    pub(crate) noise_floor: Option<parse::NoiseFloor>,
    /// Gradient smoothing: std of the Gaussian applied before the gradient, in
    /// world units [default: the smallest voxel spacing].
    #[arg(long, value_name = "S", value_parser = parse::number, allow_hyphen_values = true, help_heading = "Shading")]
    pub(crate) smooth: Option<f64>,
    /// Depth-cue strength C in 0..1: the emission is weighted by
    /// g = 1 - C (t + R)/(2R) along the view (t = view . x, R the bounding
    /// radius), so the back of the volume counts 1 - C; 0 turns it off. The
    /// default applies to every model, --shading none included.
    #[arg(long, value_name = "C", value_parser = parse::number, allow_hyphen_values = true, default_value_t = DEFAULT_DEPTH_CUE, help_heading = "Shading")]
    pub(crate) depth_cue: f64,
    /// Environment lighting from an equirectangular OpenEXR map (row 0 = +z),
    /// projected onto the SH bands; --shading sh only. Replaces the default
    /// light (add --light for directional lights too).
    #[arg(long, value_name = "FILE.exr", help_heading = "Shading")]
    pub(crate) env_map: Option<PathBuf>,
    /// GCHS: plan the 14 relightable term volumes (any light, per frame)
    /// instead of baking the shading for the fixed lights into one volume.
    #[arg(long, help_heading = "Shading")]
    pub(crate) relightable: bool,
}

/// The default depth cue of `--depth-cue`.
pub(crate) const DEFAULT_DEPTH_CUE: f64 = 0.25;

/// How FVR's spectrum is planned (`render` and `plan`).
#[derive(Debug, Clone, Args)]
pub(crate) struct PlanArgs {
    /// FVR interpolation kernel: nearest, trilinear, cubic, or esN (exponential of
    /// semicircle with N = 2..16 taps) [default: the narrowest meeting --tolerance].
    #[arg(long, value_name = "KERNEL", help_heading = "Method")]
    pub(crate) kernel: Option<KernelChoice>,
    /// FVR oversampling factor of the spectrum, 1..4 [default: chosen, usually 2].
    #[arg(long, value_name = "S", value_parser = parse::number, allow_hyphen_values = true, help_heading = "Method")]
    pub(crate) oversampling: Option<f64>,
    /// FVR target relative error (predicted, worst case) [default: 2e-3].
    #[arg(long, value_name = "EPS", value_parser = parse::number, allow_hyphen_values = true, help_heading = "Method")]
    pub(crate) tolerance: Option<f64>,
    /// FVR precision: f32 or f64 [default: f32, or f64 when f32's rounding cannot meet the tolerance].
    #[arg(long, value_name = "f32|f64", help_heading = "Method")]
    pub(crate) precision: Option<Precision>,
    /// Largest spectral volume FVR may allocate (all term volumes together), in MiB.
    #[arg(long, value_name = "MIB", default_value_t = fvr_core::plan::DEFAULT_MEMORY_LIMIT >> 20, help_heading = "Method")]
    pub(crate) memory_limit: u64,
    /// The same limit in bytes, with an optional binary suffix (K, M, G, T;
    /// e.g. 512M, 2G); overrides --memory-limit.
    #[arg(long, value_name = "BYTES", value_parser = parse::bytes, conflicts_with = "memory_limit", help_heading = "Method")]
    pub(crate) memory: Option<u64>,
    /// FVR spectrum band: auto (crop to the band the image shows when the
    /// whole spectrum exceeds the memory limit), full, or image.
    #[arg(long, value_enum, default_value_t = Band::Auto, help_heading = "Method")]
    pub(crate) band: Band,
    /// Directory of the spectral cache [default: $FVR_CACHE_DIR, else the
    /// user's cache directory + /fvr; $FVR_NO_CACHE=1 turns the default off].
    #[arg(long, value_name = "DIR", help_heading = "Method")]
    pub(crate) cache: Option<PathBuf>,
    /// Neither read nor write the spectral cache.
    #[arg(long, conflicts_with = "cache", help_heading = "Method")]
    pub(crate) no_cache: bool,
    /// Most bytes the spectral cache may hold (binary suffixes K, M, G, T);
    /// the least recently used entries are removed beyond it.
    #[arg(long, value_name = "BYTES", value_parser = parse::bytes, default_value = DEFAULT_CACHE_SIZE, help_heading = "Method")]
    pub(crate) cache_size: u64,
}

/// Everything `render` and `plan` share: the volume, the view, the scene and the plan.
#[derive(Debug, Clone, Args)]
pub(crate) struct SetupArgs {
    #[command(flatten)]
    pub(crate) input: InputArgs,
    #[command(flatten)]
    pub(crate) view: ViewArgs,
    #[command(flatten)]
    pub(crate) scene: SceneArgs,
    #[command(flatten)]
    pub(crate) plan: PlanArgs,
}

/// Options of `fvr render`.
#[derive(Debug, Clone, Args)]
pub(crate) struct RenderArgs {
    #[command(flatten)]
    pub(crate) setup: SetupArgs,

    // ---- method ----
    /// Renderer.
    #[arg(long, value_enum, default_value_t = Method::Fvr, help_heading = "Method")]
    pub(crate) method: Method,
    /// Where FVR's frames run: auto (the GPU when an adapter is found and the
    /// plan fits, else the CPU), cpu or gpu. WGPU_ADAPTER_NAME and
    /// WGPU_BACKEND pick the adapter, as in wgpu's own tools.
    #[arg(long, value_parser = parse::backend(), default_value_t = Backend::Auto, help_heading = "Method")]
    pub(crate) backend: Backend,
    /// How the GPU stores the term spectra: f32 (rg32float, every kernel) or
    /// f16 (rgba16float through the hardware trilinear filter; --kernel trilinear).
    #[arg(long, value_enum, default_value_t = GpuTextures::F32, help_heading = "Method")]
    pub(crate) gpu_textures: GpuTextures,
    /// Ray-caster step in voxels (of the smallest spacing).
    #[arg(long, value_name = "S", value_parser = parse::step, default_value = "0.5", help_heading = "Method")]
    pub(crate) step: f64,
    /// Ray-caster interpolation: trilinear or tricubic.
    #[arg(long, value_name = "INTERP", default_value = "trilinear", help_heading = "Method")]
    pub(crate) interp: Interpolation,

    // ---- output ----
    /// Output image: .png (windowed grey), .exr or .npy (exact f32 values).
    #[arg(long, short, value_name = "FILE", default_value = "fvr.png", help_heading = "Output")]
    pub(crate) out: PathBuf,
    /// PNG window: values mapped to black and white [default: 0.5 and 99.5 percentiles].
    #[arg(long, value_name = "LO,HI", value_parser = parse::window, allow_hyphen_values = true, help_heading = "Output")]
    pub(crate) window: Option<(f32, f32)>,
    /// PNG colormap: grey, inverted (dense is dark), hot or cubehelix; the
    /// last two write an RGB PNG.
    #[arg(long, value_name = "MAP", default_value = "grey", help_heading = "Output")]
    pub(crate) colormap: Colormap,
    /// PNG bits per pixel: 8 or 16.
    #[arg(long, value_name = "8|16", value_parser = parse::bit_depth, default_value = "8", help_heading = "Output")]
    pub(crate) bit_depth: BitDepth,
    /// PNG gamma: grey = t^(1/G); G > 1 brightens the mid-tones.
    #[arg(long, value_name = "G", value_parser = parse::positive, default_value = "1", help_heading = "Output")]
    pub(crate) gamma: f64,

    /// Render a batch: one view per line of FILE (CSV `x,y,z[,ux,uy,uz]`:
    /// the ray direction and an optional up; or an (N, 3) / (N, 6) .npy),
    /// the spectrum prepared once, into one (N, H, W) f32 .npy (--out
    /// stack.npy) or numbered PNGs (--out frame_%04d.png, one window for
    /// all). Views without an up take --up, else +z (+y looking along z);
    /// the default light follows each view.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["view", "repeat"], help_heading = "Output")]
    pub(crate) views: Option<PathBuf>,

    // ---- reporting ----
    /// Print a per-stage timing table.
    #[arg(long, help_heading = "Report")]
    pub(crate) timings: bool,
    /// Render N frames and report the median frame time.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100_000), help_heading = "Report")]
    pub(crate) repeat: u32,
}

/// Options of `fvr plan`.
#[derive(Debug, Clone, Args)]
pub(crate) struct PlanCmdArgs {
    #[command(flatten)]
    pub(crate) setup: SetupArgs,
    /// Print one JSON object instead of the text report.
    #[arg(long, help_heading = "Report")]
    pub(crate) json: bool,
}

/// Options of `fvr info`.
#[derive(Debug, Clone, Args)]
pub(crate) struct InfoArgs {
    /// Volume: NIfTI (.nii, .nii.gz), NRRD (.nrrd, .nhdr), numpy (.npy), a folder of DICOM slices, or raw with --dims/--dtype.
    #[arg(value_name = "PATH")]
    pub(crate) path: PathBuf,
    #[command(flatten)]
    pub(crate) raw: RawArgs,
}
