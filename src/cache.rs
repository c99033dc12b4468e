//! The spectral cache for the command line: `--cache`, `--no-cache` and
//! `--cache-size` over the library's rule for where it lives
//! ([`fvr::spectral_cache`]: `--cache`, `$FVR_CACHE_DIR`, or the user's
//! cache directory; the lookups and stores are `fvr_core`'s).

use std::path::Path;

use anyhow::Result;
use fvr::spectral_cache::{locate, CacheLocation};
use fvr_core::cache::SpectralCache;

use crate::args::PlanArgs;
use crate::console::note;
use crate::setup::flag_error;

pub use fvr::spectral_cache::NO_CACHE_ENV;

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
    let location = locate(cache).map_err(|e| flag_error(e, &[("--cache", cache)]))?;
    if location == CacheLocation::Unknown {
        note("no user cache directory is known here: the spectrum is not cached (--cache DIR names one)");
    }
    Ok(location.cache(cache_size))
}
