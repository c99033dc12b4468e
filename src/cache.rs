//! The spectral cache as `render` uses it: where it lives (`--cache`,
//! `$FVR_CACHE_DIR`, the user's cache directory), the key of a scene's
//! spectrum, and what a lookup or a store did, for the report.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use fvr_core::cache::{CacheKey, Expected, Lookup, SpectralCache, Stored};
use fvr_core::plan::RenderPlan;
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{Real, Volume};

use crate::setup::note;
use crate::PlanArgs;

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

/// What the cache did for one spectrum.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Not used (`--no-cache`, or no directory).
    Off,
    /// Loaded from this entry.
    Hit {
        /// The entry.
        path: PathBuf,
        /// Its size.
        bytes: u64,
        /// Hashing the input and reading the entry.
        time: Duration,
    },
    /// Built, and written to this entry.
    Stored {
        /// The entry.
        path: PathBuf,
        /// Its size.
        bytes: u64,
        /// Writing it (and trimming the cache).
        time: Duration,
    },
    /// Built and not stored (too large for the cache, or the write failed: noted).
    NotStored,
}

/// Looks the spectrum up. An invalid entry (corrupt, truncated, stale) is
/// reported and removed and `None` returned, so the caller rebuilds it.
pub fn lookup<T: Real>(
    cache: &SpectralCache,
    key: CacheKey,
    volume: &Volume,
    terms: usize,
    plan: &RenderPlan,
    started: Instant,
) -> Option<(SpectralVolume<T>, Outcome)> {
    match cache.lookup::<T>(key, &Expected::for_plan(volume, terms, plan)) {
        Lookup::Hit(spectrum) => {
            let path = cache.path(key);
            let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            Some((
                *spectrum,
                Outcome::Hit {
                    path,
                    bytes,
                    time: started.elapsed(),
                },
            ))
        }
        Lookup::Miss => None,
        Lookup::Invalid {
            path,
            reason,
            not_removed,
        } => {
            note(&format!(
                "spectral cache entry {} is invalid ({reason}): rebuilding it",
                path.display()
            ));
            if let Some(e) = not_removed {
                note(&format!("cannot remove the invalid entry: {e}"));
            }
            None
        }
        Lookup::Failed(e) => {
            note(&format!("cannot read the spectral cache ({e}): building the spectrum"));
            None
        }
    }
}

/// Writes `spectrum` under `key`, noting evictions and failures (a cache
/// that cannot be written never fails the render).
pub fn store<T: Real>(cache: &SpectralCache, key: CacheKey, spectrum: &SpectralVolume<T>) -> Outcome {
    let t = Instant::now();
    match cache.store(key, spectrum) {
        Ok(Stored::Written {
            path, bytes, evicted, ..
        }) => {
            if !evicted.is_empty() {
                let freed: u64 = evicted.iter().map(|e| e.bytes).sum();
                note(&format!(
                    "spectral cache: removed {} least recently used entr{} ({}) to stay within --cache-size {}",
                    evicted.len(),
                    if evicted.len() == 1 { "y" } else { "ies" },
                    crate::render::mib(freed),
                    crate::render::mib(cache.max_bytes())
                ));
            }
            Outcome::Stored {
                path,
                bytes,
                time: t.elapsed(),
            }
        }
        Ok(Stored::Skipped { bytes, max_bytes }) => {
            note(&format!(
                "spectral cache: not stored, the entry's {} exceeds --cache-size {}",
                crate::render::mib(bytes),
                crate::render::mib(max_bytes)
            ));
            Outcome::NotStored
        }
        Err(e) => {
            note(&format!("cannot write the spectral cache: {e}"));
            Outcome::NotStored
        }
    }
}
