//! Where a volume comes from: a file, the bundled head (built into the
//! binary) or a phantom, with its dimensions and spacing known from the
//! header before any sample is read.

use std::path::{Path, PathBuf};

use fvr_core::io::{self, LoadOptions, VolumeInfo};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::Volume;

use crate::{Error, Result};

/// A volume source, with its dimensions and spacing known before loading.
#[derive(Debug, Clone)]
pub enum Source {
    /// A file, probed (header read and checked) but not yet loaded.
    File {
        /// The file.
        path: PathBuf,
        /// What the header says.
        info: Box<VolumeInfo>,
        /// The options it is loaded with.
        opts: LoadOptions,
    },
    /// The bundled head, built into the binary, probed but not yet decoded.
    Bundled {
        /// What its header says.
        info: Box<VolumeInfo>,
        /// The options it is loaded with.
        opts: LoadOptions,
    },
    /// A phantom to be sampled.
    Phantom {
        /// Which.
        kind: PhantomKind,
        /// Grid; no side zero.
        dims: [usize; 3],
        /// Spacing; positive and finite.
        spacing: [f64; 3],
    },
}

impl Source {
    /// The file at `path`, or the bundled head without one, its header read
    /// and checked with `opts` (the samples are not read).
    pub fn open(path: Option<&Path>, opts: LoadOptions) -> Result<Self> {
        let input = |source: fvr_core::io::LoadError| Error::Input {
            path: path.map(Path::to_path_buf),
            source: Box::new(source.into()),
        };
        match path {
            Some(p) => Ok(Source::File {
                path: p.to_path_buf(),
                info: Box::new(io::probe(p, &opts).map_err(input)?),
                opts,
            }),
            None => Ok(Source::Bundled {
                info: Box::new(fvr_core::defaults::bundled_volume_info(&opts).map_err(input)?),
                opts,
            }),
        }
    }

    /// `(nx, ny, nz)`.
    pub fn dims(&self) -> [usize; 3] {
        match self {
            Source::File { info, .. } | Source::Bundled { info, .. } => info.dims,
            Source::Phantom { dims, .. } => *dims,
        }
    }

    /// Voxel spacing.
    pub fn spacing(&self) -> [f64; 3] {
        match self {
            Source::File { info, .. } | Source::Bundled { info, .. } => info.spacing,
            Source::Phantom { spacing, .. } => *spacing,
        }
    }

    /// Radius of the sphere that holds the volume's cell box ([`Volume::bounding_radius`]).
    pub fn bounding_radius(&self) -> f64 {
        bounding_radius(self.dims(), self.spacing())
    }

    /// One line saying what this is.
    pub fn describe(&self) -> String {
        match self {
            Source::File { path, info, .. } => format!("{}: {info}", display_path(path)),
            Source::Bundled { info, .. } => format!(
                "{} ({}): {info}",
                fvr_core::defaults::BUNDLED_VOLUME_DESCRIPTION,
                fvr_core::defaults::BUNDLED_VOLUME_NAME
            ),
            Source::Phantom { kind, dims, spacing } => format!(
                "phantom {kind}, {}x{}x{} voxels, spacing {}",
                dims[0],
                dims[1],
                dims[2],
                fmt_spacing(*spacing)
            ),
        }
    }

    /// Loads the file or samples the phantom; returns the loader's warnings.
    ///
    /// # Panics
    /// For a phantom with a zero side or a spacing that is not positive and
    /// finite ([`phantom::build`]).
    pub fn load(&self) -> Result<(Volume, Vec<String>)> {
        match self {
            Source::File { path, opts, .. } => {
                let (v, info) = io::load_volume_with_info(path, opts).map_err(|e| Error::Input {
                    path: Some(path.clone()),
                    source: Box::new(e.into()),
                })?;
                Ok((v, info.warnings))
            }
            Source::Bundled { opts, .. } => {
                let (v, info) = fvr_core::defaults::bundled_volume_with(opts).map_err(|e| Error::Input {
                    path: None,
                    source: Box::new(e.into()),
                })?;
                Ok((v, info.warnings))
            }
            Source::Phantom { kind, dims, spacing } => {
                let (_, v) = phantom::build(*kind, *dims, *spacing);
                Ok((v, Vec::new()))
            }
        }
    }
}

/// Radius of the sphere around the origin holding the cell box of `dims` x `spacing`.
pub fn bounding_radius(dims: [usize; 3], spacing: [f64; 3]) -> f64 {
    (0..3)
        .map(|a| (dims[a] as f64 * spacing[a] / 2.0).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// `1x1x1` or `0.5x0.5x2`.
pub fn fmt_spacing(s: [f64; 3]) -> String {
    format!("{}x{}x{}", s[0], s[1], s[2])
}

/// A file's path as the reports show it: as given.
pub fn display_path(p: &Path) -> String {
    p.display().to_string()
}
