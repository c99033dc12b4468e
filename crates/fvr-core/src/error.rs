//! The crate's one error type: every area's error, so a caller of the
//! [`crate::pipeline`] entry point (or of several modules) handles one type.
//! Each variant keeps its area's error, whose message speaks of parameters
//! and values, never of a front end's flags.

use thiserror::Error;

/// Any error of `fvr-core`.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A volume's dimensions, spacing or samples.
    #[error(transparent)]
    Volume(#[from] crate::volume::VolumeError),
    /// A view or an image geometry.
    #[error(transparent)]
    Geometry(#[from] crate::geometry::GeometryError),
    /// A shading scene or term set.
    #[error(transparent)]
    Shading(#[from] crate::shading::ShadingError),
    /// The plan: a tolerance, oversampling or memory limit that cannot be met.
    #[error(transparent)]
    Plan(#[from] crate::plan::PlanError),
    /// Building a spectral volume.
    #[error(transparent)]
    Spectrum(#[from] crate::spectrum::SpectrumError),
    /// Rendering a frame.
    #[error(transparent)]
    Render(#[from] crate::renderer::RenderError),
    /// The spectral cache.
    #[error(transparent)]
    Cache(#[from] crate::cache::CacheError),
    /// Reading a volume file.
    #[error(transparent)]
    Load(#[from] crate::io::LoadError),
    /// Writing an image file.
    #[error(transparent)]
    Save(#[from] crate::io::SaveError),
    /// Spherical harmonics.
    #[error(transparent)]
    Sh(#[from] crate::sh::ShError),
    /// The ray caster.
    #[error(transparent)]
    Raycast(#[from] crate::raycast::RaycastError),
    /// Reading an environment map.
    #[error(transparent)]
    EnvMap(#[from] crate::io::EnvMapError),
    /// Display windows and colormaps.
    #[error(transparent)]
    ToneMap(#[from] crate::tonemap::ToneMapError),
}

/// `Result` with the crate's [`Error`](enum@Error).
pub type Result<T, E = Error> = std::result::Result<T, E>;
