//! Where the volume comes from: a file, the bundled head (the default, built
//! into the binary) or a phantom.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use fvr_core::io::{self, LoadOptions, RawLayout, VolumeInfo, DEFAULT_MAX_VOXELS};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::Volume;

use crate::{InputArgs, RawArgs};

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

/// A volume source, with its dimensions and spacing known before loading.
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
        /// Grid.
        dims: [usize; 3],
        /// Spacing.
        spacing: [f64; 3],
    },
}

impl Source {
    /// Resolves `render`'s input flags and checks the header (or the phantom
    /// grid) without reading the samples.
    pub fn resolve(args: &InputArgs) -> Result<Self> {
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
        let Some(path) = args.input.clone() else {
            if opts.raw.is_some() {
                bail!("--dims, --dtype and --endian describe a raw file: give it with --input");
            }
            let info = fvr_core::defaults::bundled_volume_info(&opts).context("cannot read the bundled dataset")?;
            return Ok(Source::Bundled {
                info: Box::new(info),
                opts,
            });
        };
        let info = io::probe(&path, &opts).context("cannot read --input")?;
        Ok(Source::File {
            path,
            info: Box::new(info),
            opts,
        })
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
    pub fn load(&self) -> Result<(Volume, Vec<String>)> {
        match self {
            Source::File { path, opts, .. } => {
                // The loader's errors start with the path.
                let (v, info) = io::load_volume_with_info(path, opts)?;
                Ok((v, info.warnings))
            }
            Source::Bundled { opts, .. } => {
                let (v, info) =
                    fvr_core::defaults::bundled_volume_with(opts).context("cannot read the bundled dataset")?;
                Ok((v, info.warnings))
            }
            Source::Phantom { kind, dims, spacing } => {
                // Dimensions and spacing were checked by the parsers, so `build` cannot panic.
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
