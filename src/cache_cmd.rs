//! `fvr cache`: list, clear or locate the spectral cache that `fvr render`
//! and `fvr view` read and write (`fvr_core::cache`). The directory is
//! found exactly as `render` finds it (`--cache DIR`, `$FVR_CACHE_DIR`,
//! the user's cache directory, `$FVR_NO_CACHE`).

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use fvr_core::cache::{EntryInfo, EntryState, SpectralCache, DEFAULT_MAX_BYTES};

use fvr::common::size;

use crate::args::DEFAULT_CACHE_SIZE;
use crate::cache::{resolve_flags, NO_CACHE_ENV};
use crate::console::say;

/// Options of `fvr cache`.
#[derive(Debug, Clone, Args)]
#[command(arg_required_else_help = true)]
pub(crate) struct CacheArgs {
    #[command(subcommand)]
    pub(crate) action: CacheAction,
}

/// What `fvr cache` does.
#[derive(Debug, Clone, Subcommand)]
pub(crate) enum CacheAction {
    /// List the entries: size, when each was last used, what it holds
    /// (shading, volume, kernel, precision, band) or why it is unusable;
    /// then the total and the bound.
    List(ListArgs),
    /// Remove every entry, valid or not, and the temporary files of
    /// interrupted stores; other files in the directory stay.
    Clear(DirArgs),
    /// Print the directory `fvr render` would use.
    Path(DirArgs),
}

/// Which cache directory.
#[derive(Debug, Clone, Args)]
pub(crate) struct DirArgs {
    /// Directory of the spectral cache [default: as `fvr render`:
    /// $FVR_CACHE_DIR, else the user's cache directory + /fvr;
    /// $FVR_NO_CACHE=1 turns the default off].
    #[arg(long, value_name = "DIR")]
    pub(crate) cache: Option<PathBuf>,
}

/// Options of `fvr cache list`.
#[derive(Debug, Clone, Args)]
pub(crate) struct ListArgs {
    #[command(flatten)]
    pub(crate) dir: DirArgs,
    /// The bound to show beside the total, as `fvr render --cache-size`
    /// (binary suffixes K, M, G, T).
    #[arg(long, value_name = "BYTES", value_parser = crate::parse::bytes, default_value = DEFAULT_CACHE_SIZE)]
    pub(crate) cache_size: u64,
}

pub(crate) fn run(args: &CacheArgs) -> Result<()> {
    match &args.action {
        CacheAction::List(a) => match open(&a.dir, a.cache_size)? {
            Some(cache) => list(&cache),
            None => off("nothing to list"),
        },
        CacheAction::Clear(a) => match open(a, DEFAULT_MAX_BYTES)? {
            Some(cache) => clear(&cache),
            None => off("nothing to clear"),
        },
        CacheAction::Path(a) => match open(a, DEFAULT_MAX_BYTES)? {
            Some(cache) => {
                say!("{}", cache.dir().display());
                Ok(())
            }
            None => bail!("{}", off_reason()),
        },
    }
}

/// The report line of a render that stored its spectrum: where, how big,
/// and how to turn the cache off or empty it.
pub(crate) fn stored_note(path: &Path, bytes: u64) -> String {
    format!(
        "spectrum written to {} ({}; --no-cache or {NO_CACHE_ENV}=1 turns the cache off, `fvr cache clear` empties it)",
        path.display(),
        size(bytes)
    )
}

/// The cache `fvr render` would use with `--cache dir.cache`.
fn open(dir: &DirArgs, max_bytes: u64) -> Result<Option<SpectralCache>> {
    resolve_flags(dir.cache.as_deref(), false, max_bytes)
}

/// Says the cache is off and why; not an error (there is nothing to do).
fn off(what: &str) -> Result<()> {
    say!("{}: {what}", off_reason());
    Ok(())
}

/// Why no directory is used, and how to name one anyway.
fn off_reason() -> String {
    if !fvr::spectral_cache::off_by_env() {
        return "no spectral cache directory is known here (--cache DIR names one)".into();
    }
    match fvr::spectral_cache::usual_dir() {
        Some(d) => format!(
            "the spectral cache is off (${NO_CACHE_ENV} is set); without it the cache would be {} (--cache DIR names a directory anyway)",
            d.display()
        ),
        None => format!("the spectral cache is off (${NO_CACHE_ENV} is set; --cache DIR names a directory anyway)"),
    }
}

fn list(cache: &SpectralCache) -> Result<()> {
    let dir = cache.dir();
    let entries = cache.entries()?;
    let bound = format!("bound {} (--cache-size)", size(cache.max_bytes()));
    if entries.is_empty() {
        let why = if dir.exists() {
            ""
        } else {
            " (the directory does not exist yet)"
        };
        say!("spectral cache {}: no entries{why}; {bound}", dir.display());
        return Ok(());
    }
    say!("spectral cache {}", dir.display());
    let now = SystemTime::now();
    let rows: Vec<[String; 4]> = entries
        .iter()
        .map(|e| [entry_name(e), size(e.bytes), age(now, e.last_used), what(&e.state)])
        .collect();
    let head = ["entry", "size", "last used", "what"].map(String::from);
    let width = |c: usize| {
        rows.iter()
            .chain([&head])
            .map(|r| r[c].chars().count())
            .max()
            .unwrap_or(0)
    };
    let (w0, w1, w2) = (width(0), width(1), width(2));
    for r in [&head].into_iter().chain(&rows) {
        say!("{:<w0$}  {:>w1$}  {:<w2$}  {}", r[0], r[1], r[2], r[3]);
    }
    let (temps, kept): (Vec<&EntryInfo>, Vec<&EntryInfo>) =
        entries.iter().partition(|e| e.state == EntryState::Temporary);
    let total: u64 = entries.iter().map(|e| e.bytes).sum();
    let n = kept.len();
    let mut line = format!("{n} entr{}", if n == 1 { "y" } else { "ies" });
    if !temps.is_empty() {
        let t = temps.len();
        line.push_str(&format!(" and {t} temporary file{}", if t == 1 { "" } else { "s" }));
    }
    line.push_str(&format!(", {} in all; {bound}", size(total)));
    if total > cache.max_bytes() {
        line.push_str(": the next store removes the least recently used");
    }
    say!("{line}");
    Ok(())
}

fn clear(cache: &SpectralCache) -> Result<()> {
    let dir = cache.dir();
    let c = cache.clear()?;
    let n = c.entries();
    let mut line = if n == 0 && c.removed_temps.is_empty() {
        format!("spectral cache {}: no entries to remove", dir.display())
    } else {
        let freed: u64 = c.removed.iter().map(|e| e.bytes).sum();
        format!(
            "removed {n} entr{} ({}) from {}",
            if n == 1 { "y" } else { "ies" },
            size(freed),
            dir.display()
        )
    };
    if !c.removed_temps.is_empty() {
        let t = c.removed_temps.len();
        let bytes: u64 = c.removed_temps.iter().map(|e| e.bytes).sum();
        line.push_str(&format!(
            ", and {t} temporary file{} left by interrupted stores ({})",
            if t == 1 { "" } else { "s" },
            size(bytes)
        ));
    }
    if !c.kept_temps.is_empty() {
        let t = c.kept_temps.len();
        line.push_str(&format!(
            "; kept {t} temporary file{} under an hour old (a render may be writing it)",
            if t == 1 { "" } else { "s" }
        ));
    }
    say!("{line}");
    match c.failed.as_slice() {
        [] => Ok(()),
        [one] => bail!("could not remove a cache file: {one}"),
        [first, rest @ ..] => bail!(
            "could not remove {} cache files: {first} (and {} more)",
            rest.len() + 1,
            rest.len()
        ),
    }
}

/// The first 12 hex digits of the key: enough to tell entries apart.
fn entry_name(e: &EntryInfo) -> String {
    let name = e
        .path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.trim_start_matches('.');
    stem.chars().take(12).collect()
}

fn what(state: &EntryState) -> String {
    match state {
        EntryState::Valid(h) => h.describe(),
        EntryState::Invalid { reason } => format!("unusable: {reason}"),
        EntryState::Unreadable { reason } => format!("unreadable: {reason}"),
        EntryState::Temporary => "temporary file of a store (in progress, or interrupted)".into(),
    }
}

/// How long ago `then` was, roughly.
fn age(now: SystemTime, then: Option<SystemTime>) -> String {
    let Some(then) = then else { return "unknown".into() };
    let secs = now.duration_since(then).unwrap_or(Duration::ZERO).as_secs();
    match secs {
        0..60 => "just now".into(),
        60..3600 => format!("{} min ago", secs / 60),
        3600..86400 => format!("{} h ago", secs / 3600),
        _ => {
            let d = secs / 86400;
            format!("{d} day{} ago", if d == 1 { "" } else { "s" })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flag_default_is_the_library_default() {
        assert_eq!(crate::parse::bytes(DEFAULT_CACHE_SIZE), Ok(DEFAULT_MAX_BYTES));
    }

    #[test]
    fn sizes_and_ages_read_as_a_person_would_say_them() {
        assert_eq!(size(0), "0 bytes");
        assert_eq!(size(1), "1 byte");
        assert_eq!(size(1023), "1023 bytes");
        assert_eq!(size(1536), "1.5 KiB");
        assert_eq!(size(1943 << 20), "1.9 GiB");
        assert_eq!(size(DEFAULT_MAX_BYTES), "4.0 GiB");
        let now = SystemTime::now();
        let ago = |s| age(now, Some(now - Duration::from_secs(s)));
        assert_eq!(ago(5), "just now");
        assert_eq!(ago(300), "5 min ago");
        assert_eq!(ago(7300), "2 h ago");
        assert_eq!(ago(86400), "1 day ago");
        assert_eq!(ago(3 * 86400), "3 days ago");
        assert_eq!(age(now, Some(now + Duration::from_secs(60))), "just now");
        assert_eq!(age(now, None), "unknown");
    }

    #[test]
    fn the_stored_note_says_where_how_big_and_how_to_turn_off_or_clear() {
        let n = stored_note(Path::new("/c/ab.fvrspec"), 1943 << 20);
        assert_eq!(
            n,
            "spectrum written to /c/ab.fvrspec (1.9 GiB; --no-cache or FVR_NO_CACHE=1 turns the cache off, `fvr cache clear` empties it)"
        );
    }
}
