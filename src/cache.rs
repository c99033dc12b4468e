//! Where the spectral cache lives for the command line: `--cache`,
//! `$FVR_CACHE_DIR`, or the user's cache directory (the lookups and stores
//! are the library's, [`fvr_core::pipeline::Fvr::cache`]).

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use fvr_core::cache::SpectralCache;

use crate::args::PlanArgs;
use crate::console::note;

/// Environment variable naming the cache directory (below `--cache`).
pub const CACHE_ENV: &str = "FVR_CACHE_DIR";

/// Environment variable that turns the cache off (any value but empty or
/// `0`) unless `--cache` names a directory.
pub const NO_CACHE_ENV: &str = "FVR_NO_CACHE";

/// The cache `--cache`, `--no-cache` and `--cache-size` ask for: `None`
/// with `--no-cache`, with `$FVR_NO_CACHE` (unless `--cache` is given) or
/// when no directory can be found. A `--cache` that
/// names something other than a directory is an error.
pub fn resolve(args: &PlanArgs) -> Result<Option<SpectralCache>> {
    resolve_flags(args.cache.as_deref(), args.no_cache, args.cache_size)
}

/// [`resolve`] from the flags themselves (`fvr view` has them too).
pub fn resolve_flags(cache: Option<&Path>, no_cache: bool, cache_size: u64) -> Result<Option<SpectralCache>> {
    if no_cache {
        return Ok(None);
    }
    let off = std::env::var_os(NO_CACHE_ENV).is_some_and(|v| !v.is_empty() && v != "0");
    let dir: PathBuf = match (cache, std::env::var_os(CACHE_ENV)) {
        (Some(d), _) => {
            check_dir(d, "--cache")?;
            d.to_path_buf()
        }
        _ if off => return Ok(None),
        (None, Some(d)) if !d.is_empty() => {
            let d = PathBuf::from(d);
            check_dir(&d, CACHE_ENV)?;
            d
        }
        _ => match SpectralCache::default_dir() {
            Some(d) => d,
            None => {
                note("no user cache directory is known here: the spectrum is not cached (--cache DIR names one)");
                return Ok(None);
            }
        },
    };
    Ok(Some(SpectralCache::new(dir, cache_size)))
}

fn check_dir(dir: &Path, what: &str) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("{what} {}: not a directory", dir.display());
    }
    Ok(())
}
