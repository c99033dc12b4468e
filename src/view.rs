//! `fvr view`: the interactive viewer (`fvr_viewer`), on a file, the
//! bundled head or a phantom; `--screenshot` renders some frames in a
//! real window, saves it and exits (the smoke test and the README picture).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use fvr_core::phantom::PhantomKind;
use fvr_core::shading::ShadingModel;
use fvr_viewer::{ViewerOptions, VolumeSource};

use fvr_gpu::Backend;

/// Options of `fvr view`.
#[derive(Debug, Clone, Args)]
pub(crate) struct ViewCmdArgs {
    /// Volume: NIfTI (.nii, .nii.gz), NRRD (.nrrd, .nhdr), numpy (.npy) or a folder of DICOM slices [default: the bundled assets/colin27_t1.nii.gz].
    #[arg(value_name = "PATH")]
    pub(crate) path: Option<PathBuf>,
    /// View an analytic phantom instead: spheres, shepp-logan or blobs.
    #[arg(long, value_name = "KIND", conflicts_with = "path")]
    pub(crate) phantom: Option<PhantomKind>,
    /// Phantom grid: voxels a side.
    #[arg(long, value_name = "N", default_value_t = 128, value_parser = clap::value_parser!(u64).range(2..=512))]
    pub(crate) phantom_size: u64,
    /// Shading model to start with (the side panel changes it).
    #[arg(long, value_name = "MODEL", default_value = "sh")]
    pub(crate) shading: ShadingModel,
    /// Where frames run: auto (a hardware GPU, else the CPU), cpu or gpu
    /// (also a software adapter such as lavapipe).
    #[arg(long, value_parser = crate::parse::backend(), default_value_t = Backend::Auto)]
    pub(crate) backend: Backend,
    /// Render at this fraction of the window's pixels (0.05..1; lower is faster).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub(crate) render_scale: f32,
    /// Render --frames frames in a real window, save the window's content to
    /// this PNG, print the frame rate and exit.
    #[arg(long, value_name = "OUT.png")]
    pub(crate) screenshot: Option<PathBuf>,
    /// Frames to render before --screenshot.
    #[arg(long, value_name = "N", default_value_t = 10, requires = "screenshot", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub(crate) frames: u32,
    /// With --screenshot: turn the view every frame as a left-drag does (the
    /// drag preview applies), so the frame rate printed is the one while
    /// dragging; the last frame refines at full resolution.
    #[arg(long, requires = "screenshot")]
    pub(crate) drag: bool,
    /// Directory of the spectral cache the viewer reads and writes
    /// [default: as `fvr render`: $FVR_CACHE_DIR, else the user's cache
    /// directory + /fvr].
    #[arg(long, value_name = "DIR")]
    pub(crate) cache: Option<PathBuf>,
    /// Neither read nor write the spectral cache.
    #[arg(long, conflicts_with = "cache")]
    pub(crate) no_cache: bool,
    /// Most bytes the spectral cache may hold (binary suffixes K, M, G, T).
    #[arg(long, value_name = "BYTES", value_parser = crate::parse::bytes, default_value = crate::args::DEFAULT_CACHE_SIZE)]
    pub(crate) cache_size: u64,
    /// Window size in points: WxH.
    #[arg(long, value_name = "WxH", value_parser = crate::parse::image_size, default_value = "1100x720")]
    pub(crate) window: (usize, usize),
}

pub(crate) fn run(args: &ViewCmdArgs) -> Result<()> {
    let source = match (&args.phantom, &args.path) {
        (Some(kind), _) => VolumeSource::Phantom {
            kind: *kind,
            size: args.phantom_size as usize,
        },
        (None, Some(p)) => VolumeSource::File(p.clone()),
        (None, None) => VolumeSource::Bundled,
    };
    let options = ViewerOptions {
        source,
        backend: args.backend,
        model: args.shading,
        render_scale: args.render_scale,
        screenshot: args.screenshot.clone(),
        frames: args.frames,
        drag: args.drag,
        window_size: [args.window.0 as f32, args.window.1 as f32],
        cache: crate::cache::resolve_flags(args.cache.as_deref(), args.no_cache, args.cache_size)?,
    };
    fvr_viewer::run(options).context("fvr view")
}
