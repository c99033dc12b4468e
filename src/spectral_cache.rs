//! Where the spectral cache lives, with one rule for every front end (the
//! `fvr` binary's `--cache`, the Python package's `cache=`): a directory
//! the caller names, else `$FVR_CACHE_DIR`, else the user's cache
//! directory; `$FVR_NO_CACHE` turns the cache off unless the caller names a
//! directory. The lookups and stores are `fvr_core`'s
//! ([`fvr_core::pipeline::Fvr::cache`]).

use std::path::{Path, PathBuf};

use fvr_core::cache::SpectralCache;

use crate::{Error, Result};

/// Environment variable naming the cache directory (below the caller's).
pub const CACHE_DIR_ENV: &str = "FVR_CACHE_DIR";

/// Environment variable that turns the cache off (any value but empty or
/// `0`) unless the caller names a directory.
pub const NO_CACHE_ENV: &str = "FVR_NO_CACHE";

/// Where the cache is, as [`locate`] finds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CacheLocation {
    /// This directory (it may not exist yet: the first store creates it).
    Dir(PathBuf),
    /// Turned off by `$FVR_NO_CACHE`.
    Off,
    /// No directory is named and no user cache directory is known here.
    Unknown,
}

impl CacheLocation {
    /// The cache here, holding at most `max_bytes`; `None` when there is
    /// no directory.
    pub fn cache(self, max_bytes: u64) -> Option<SpectralCache> {
        match self {
            CacheLocation::Dir(dir) => Some(SpectralCache::new(dir, max_bytes)),
            CacheLocation::Off | CacheLocation::Unknown => None,
        }
    }
}

/// The cache directory: `dir` when the caller names one, else as the
/// environment says (see the module docs). A directory that exists as
/// something other than a directory is [`Error::Path`]; for
/// `$FVR_CACHE_DIR` the message names the variable.
pub fn locate(dir: Option<&Path>) -> Result<CacheLocation> {
    if let Some(d) = dir {
        check_dir(d, None)?;
        return Ok(CacheLocation::Dir(d.to_path_buf()));
    }
    if off_by_env() {
        return Ok(CacheLocation::Off);
    }
    match std::env::var_os(CACHE_DIR_ENV).filter(|d| !d.is_empty()) {
        Some(d) => {
            let d = PathBuf::from(d);
            check_dir(&d, Some(CACHE_DIR_ENV))?;
            Ok(CacheLocation::Dir(d))
        }
        None => Ok(SpectralCache::default_dir().map_or(CacheLocation::Unknown, CacheLocation::Dir)),
    }
}

/// Whether `$FVR_NO_CACHE` turns the cache off (any value but empty or `0`).
pub fn off_by_env() -> bool {
    std::env::var_os(NO_CACHE_ENV).is_some_and(|v| !v.is_empty() && v != "0")
}

/// The directory [`locate`] gives when the caller names none and
/// `$FVR_NO_CACHE` is unset: `$FVR_CACHE_DIR`, else the user's cache
/// directory (unchecked).
pub fn usual_dir() -> Option<PathBuf> {
    std::env::var_os(CACHE_DIR_ENV)
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .or_else(SpectralCache::default_dir)
}

fn check_dir(dir: &Path, env: Option<&str>) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::Path {
            path: dir.to_path_buf(),
            what: match env {
                Some(var) => format!("not a directory (${var})"),
                None => "not a directory".into(),
            },
        });
    }
    Ok(())
}
