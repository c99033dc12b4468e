//! `fvr paper`: the flags of [`fvr::paper`], which reproduces the paper's
//! figures and frame rates.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, ValueEnum};
use fvr::paper::{Brain, PaperConfig, WindowMode};
use fvr::Diffuse;

use crate::console::Console;
use crate::setup::flag_error;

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
    #[arg(long, value_enum, default_value_t = WindowArg::Figure)]
    pub(crate) window: WindowArg,
    /// Diffuse weight kd, or auto: 0.3 x the mean density over 1/4 (the
    /// mean response of GCHS and SH) x the mean smoothed gradient magnitude
    /// of each volume, one kd for every model, so that the diffuse part
    /// averages the ambient part whatever the volume's size and units
    /// (kd = 1 lets the ambient part outweigh the shading tens of times on
    /// a 128^3 volume).
    #[arg(long, value_name = "KD|auto", value_parser = crate::parse::diffuse, default_value = "auto", allow_hyphen_values = true)]
    pub(crate) diffuse: Diffuse,
    /// Grid of the spheres phantom (the paper's is 128).
    #[arg(long, hide = true, default_value_t = fvr::paper::SPHERES_SIZE as u32, value_parser = clap::value_parser!(u32).range(8..=512))]
    pub(crate) spheres_size: u32,
    /// Panel size in pixels [default: 256, 128 with --quick].
    #[arg(long, hide = true, value_parser = clap::value_parser!(u32).range(16..=2048))]
    pub(crate) panel_size: Option<u32>,
}

/// `--window`: how the panels of a figure are mapped to grey levels ([`WindowMode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum WindowArg {
    /// One window for all shaded panels of a figure (and one for the unshaded row).
    Figure,
    /// Every panel windowed by its own percentiles.
    Panel,
}

impl From<WindowArg> for WindowMode {
    fn from(w: WindowArg) -> Self {
        match w {
            WindowArg::Figure => WindowMode::Figure,
            WindowArg::Panel => WindowMode::Panel,
        }
    }
}

impl PaperArgs {
    /// The library's configuration these flags ask for.
    fn config(&self) -> PaperConfig {
        PaperConfig {
            out: self.out.clone(),
            quick: self.quick,
            brain: match (&self.input, self.no_brain) {
                (_, true) => Brain::Skip,
                (Some(p), false) => Brain::File(p.clone()),
                (None, false) => Brain::Bundled,
            },
            window: self.window.into(),
            diffuse: self.diffuse,
            spheres_size: self.spheres_size as usize,
            panel_size: self.panel_size.map(|p| p as usize),
        }
    }
}

pub(crate) fn run(args: &PaperArgs) -> Result<()> {
    fvr::paper::run(&args.config(), &mut Console).map_err(|e| match e {
        fvr::Error::Input { path: Some(_), .. } => anyhow::Error::new(e).context("cannot read --input"),
        e => flag_error(e, &[("--out", Some(&args.out))]),
    })
}
