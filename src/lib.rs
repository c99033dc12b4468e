//! The `fvr` package's library: the reproduction of the paper's figures
//! and frame rates ([`paper`], behind `fvr paper`) and the speed-against-error
//! benchmark ([`bench`](mod@bench), behind `fvr bench`), each run from a plain
//! configuration struct, and the helpers the `fvr` binary shares with them
//! ([`common`], [`source`]), and what every front end (the binary, the
//! Python package) builds the same way: the shading scene ([`scene`]), the
//! spectral cache's directory ([`spectral_cache`]), the plan report
//! ([`report`]).
//!
//! The binary maps its command-line flags to [`paper::PaperConfig`] and
//! [`bench::BenchConfig`] and prints through a [`Log`]; the rendering itself
//! is `fvr_core`'s.

use std::path::{Path, PathBuf};

pub mod bench;
pub mod common;
pub mod paper;
pub mod report;
pub mod scene;
pub mod source;
pub mod spectral_cache;

/// Any error of this library. Each message names what failed with its
/// value or path, never a command-line flag (the binary adds those).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A step of `fvr_core` failed: planning, preprocessing, a frame,
    /// writing an image.
    #[error("{what}: {source}")]
    Core {
        /// The step, in words.
        what: String,
        /// Why (boxed: `fvr_core`'s error is large, and errors are rare).
        #[source]
        source: Box<fvr_core::Error>,
    },
    /// The input volume cannot be read: a file (the loader's message starts
    /// with its path) or, without a path, the bundled head.
    #[error("{}{source}", input_prefix(.path))]
    Input {
        /// The file; `None` for the bundled head.
        path: Option<PathBuf>,
        /// Why (boxed: `fvr_core`'s error is large, and errors are rare).
        #[source]
        source: Box<fvr_core::Error>,
    },
    /// A file or directory cannot be created, read or written.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done to it.
        what: &'static str,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// An output path the run cannot use, found before any work.
    #[error("{}: {what}", path.display())]
    Path {
        /// The path.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// A plot cannot be drawn.
    #[error("{}: {message}", path.display())]
    Plot {
        /// The plot's file.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// A configuration value the run cannot use.
    #[error("{0}")]
    Invalid(String),
}

/// What [`Error::Input`] says before the loader's message: nothing for a
/// file (that message starts with its path), the dataset's name for the
/// bundled head.
fn input_prefix(path: &Option<PathBuf>) -> &'static str {
    if path.is_some() {
        ""
    } else {
        "cannot read the bundled dataset: "
    }
}

impl Error {
    /// The file or directory the error is about, when it is one of the
    /// run's paths (so a front end can name the option that gave it).
    pub fn path(&self) -> Option<&Path> {
        match self {
            Error::Input { path, .. } => path.as_deref(),
            Error::Io { path, .. } | Error::Path { path, .. } | Error::Plot { path, .. } => Some(path),
            Error::Core { .. } | Error::Invalid(_) => None,
        }
    }

    /// An I/O error on `path` while doing `what`.
    pub(crate) fn io(path: &Path, what: &'static str, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            what,
            source,
        }
    }
}

/// `Result` with this library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Says which step an `fvr_core` error comes from, as `anyhow`'s `context`
/// does for the binary.
pub(crate) trait Context<T> {
    /// The error as [`Error::Core`] of step `what`.
    fn context(self, what: impl Into<String>) -> Result<T>;
}

impl<T, E: Into<fvr_core::Error>> Context<T> for std::result::Result<T, E> {
    fn context(self, what: impl Into<String>) -> Result<T> {
        self.map_err(|e| Error::Core {
            what: what.into(),
            source: Box::new(e.into()),
        })
    }
}

/// Where a run's words go while it works: the report, line by line as it
/// is measured (stdout for the binary), and notes beside it (stderr).
/// Progress bars are drawn on stderr, only when it is a terminal.
pub trait Log {
    /// Part of the report: one line, or a block of lines.
    fn line(&mut self, text: &str);
    /// A note beside the report: a loader's warning, a measurement skipped.
    fn note(&mut self, text: &str);
}

/// A diffuse weight `kd`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Diffuse {
    /// The volume's own (`fvr_core::shading::AutoDiffuse`): 0.3 x its mean
    /// density over the model's mean response x its mean smoothed gradient
    /// magnitude, so the diffuse part averages the paper's ambient part
    /// whatever the volume's units.
    #[default]
    Auto,
    /// This weight.
    Fixed(f64),
}

/// Whether the term volumes must be the relightable set so that the light
/// can move from view to view (a batch whose default light follows each
/// view, a renderer that relights per frame): GCHS bakes its fixed lights
/// into one volume unless asked for the relightable set, so it needs it;
/// exact diffuse shading has no relightable set and is refused; the other
/// models keep `relightable` as it is.
pub fn relightable_for_moving_lights(model: fvr_core::shading::ShadingModel, relightable: bool) -> Result<bool> {
    use fvr_core::shading::ShadingModel;
    match model {
        ShadingModel::Gchs => Ok(true),
        ShadingModel::Diffuse => Err(Error::Invalid(
            "exact diffuse shading bakes its light into the term volumes, so the light cannot follow each view: \
             give a light fixed in the world"
                .into(),
        )),
        _ => Ok(relightable),
    }
}
