//! A verified on-disk cache of spectral volumes, so a volume is
//! preprocessed ([`SpectralVolume::build`]) once and later runs load it.
//!
//! ## What is cached
//! One file per spectral volume: its per-term constants, the facts it was
//! built for (dimensions, spacing, kernel, oversampling, precision) and
//! [`SpectralVolume::data`] exactly as held in memory (brick layout, one
//! `f32` or `f64` complex value per term and cell).
//!
//! ## The key
//! [`CacheKey::of`] is the xxh3-128 hash of the volume (dimensions, spacing,
//! and its samples' content hash, [`VolumeSummary::content_hash`](crate::volume::VolumeSummary::content_hash): xxh3-128
//! over the per-plane xxh3-128 of every sample's bits), [`SPECTRUM_REVISION`],
//! [`FORMAT_VERSION`] and a `params` string the caller builds: a canonical
//! description of everything else that changes the spectra (the term set,
//! kernel, sigma, precision, band, ...). The entry is `<dir>/<hex key>.fvrspec`.
//! The planes hash in parallel, in the same read that checks and summarises
//! the volume for preprocessing, and nothing is copied.
//!
//! ## File format (version 1, little-endian)
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 8 | magic `b"FVRSPEC\n"` |
//! | 8 | 4 | format version `u32` ([`FORMAT_VERSION`]) |
//! | 12 | 4 | header length `H` `u32` (`188 + 16 * terms`) |
//! | 16 | `H` | header, below |
//! | 16 + `H` | 8 | xxh3-64 of bytes `0 .. 16 + H` (header check) |
//! | 24 + `H` | `D` | the data: `data length * 2 * scalar bytes` |
//! | 24 + `H` + `D` | 16 | xxh3-128 of every byte before it |
//!
//! The header: key (16 bytes), scalar bytes `u32` (4 or 8), dimensions
//! `3 x u64`, spacing `3 x f64`, centre shift `3 x f64`, sigma `f64`, kernel
//! as tag `u32` (0 nearest, 1 trilinear, 2 Keys cubic, 3 exponential of
//! semicircle), width `u32` and beta `f64` (0 unless exp-semicircle), grid
//! `3 x u64`, kept band `3 x u64` ([`SpectrumShape::band`]), halo `u64`,
//! term count `u64`, per term background and scale
//! (`2 x f64`), data length in complex values `u64`. Floats are stored as
//! their IEEE bits. The header check lets a corrupt header be told from a
//! stale one (and refused) before the data is read.
//!
//! ## Guarantees
//! [`SpectralCache::load`] never returns a corrupt or stale spectrum: the
//! magic, the version, the file size against the header, the header check,
//! the key, the header against what the caller will render with
//! ([`Expected`]) and the storage shape are all checked before the data is
//! allocated (so a damaged header cannot make it allocate more than the
//! file holds), then the data is read and the whole-file checksum compared,
//! and [`SpectralVolume::from_parts`] checks the parts fit together. Any
//! failure is [`CacheError::Invalid`]; the caller rebuilds (and may
//! [`SpectralCache::remove`] the entry first). [`SpectralCache::store`]
//! writes a temporary file and renames it into place, so while the system
//! runs an entry is complete or absent, and concurrent writers of one key
//! leave one valid entry. The file is not synced to the disk (the kernel
//! writes it back): an entry a crash tore fails the checksum and is
//! rebuilt, and nobody waits on the disk. After a store the cache is trimmed to its byte limit,
//! least recently used first (a load refreshes an entry's modification
//! time).
//!
//! ## Listing and clearing
//! [`SpectralCache::entries`] lists the cache's files with what each
//! entry's header says (dimensions, spacing, kernel, oversampling,
//! precision, band, term count, and the shading models that count stands
//! for), or why the entry is unusable, reading headers only.
//! [`SpectralCache::clear`] removes every entry and the temporary files of
//! interrupted stores; files the cache did not name are never touched.
//!
//! ## Byte order
//! The data is written and read as the in-memory bytes (no per-value
//! conversion, no second copy), which is the file's little-endian order only
//! on little-endian hosts; on a big-endian host `store` and `load` return
//! [`CacheError::Unsupported`].

use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use num_complex::Complex;
use thiserror::Error;
use xxhash_rust::xxh3::{xxh3_64, Xxh3};

use crate::io::{write_atomic_with, Durability};
use crate::kernel::{Kernel, MAX_WIDTH};
use crate::plan::{Precision, RenderPlan};
use crate::real::Real;
use crate::shading::TermSet;
use crate::spectrum::{SpectralVolume, SpectrumParts, SpectrumShape, TermSpectrum, SPECTRUM_REVISION};
use crate::volume::Volume;

/// The first bytes of every entry.
pub const MAGIC: [u8; 8] = *b"FVRSPEC\n";

/// Version of the file format this build writes and reads; a file of
/// another version is stale.
pub const FORMAT_VERSION: u32 = 1;

/// Extension of entry files.
pub const EXTENSION: &str = "fvrspec";

/// The bound the front ends (`fvr render`, `fvr view`, `--cache-size`)
/// put on a cache unless told otherwise: 4 GiB.
///
/// The default render (the bundled 181x217x181 head, SH order 2, es4 at
/// sigma 2, f32) stores a 1.9 GiB entry. 4 GiB keeps it and one or two
/// others (the head hemispherically shaded is 0.54 GiB, unshaded 0.27
/// GiB; a 128^3 phantom at SH order 2 is 0.49 GiB), so going back to a
/// recent scene reads its spectrum instead of rebuilding it, while a cache
/// nobody asked for never takes more than 4 GiB of the user's disk. An
/// entry larger than the bound is not stored (the head at SH order 4 is
/// 4.3 GiB: raise `--cache-size` to keep it).
pub const DEFAULT_MAX_BYTES: u64 = 4 << 30;

/// Magic, version and header length.
const PREAMBLE: usize = 16;
/// Header bytes before the per-term constants, plus the data length after them.
const FIXED_HEADER: usize = 188;
/// Per-term constants in the header.
const TERM_BYTES: usize = 16;
/// The header check after the header.
const HEADER_CHECK: usize = 8;
/// The trailing checksum.
const CHECKSUM: usize = 16;
/// Most terms a header may claim: bounds what reading a header allocates.
const MAX_FILE_TERMS: usize = 1 << 16;
/// Bytes read or written between hash updates: small enough that the hash
/// reads the chunk from cache, large enough that system calls cost nothing.
const CHUNK: usize = 1 << 20;
/// Temporary files older than this are left over from a crash.
const STALE_TEMP_AGE: Duration = Duration::from_secs(3600);

/// Errors from the cache; each message starts with the file or directory.
#[derive(Debug, Error)]
pub enum CacheError {
    /// Creating, reading, writing, syncing, renaming or removing failed.
    #[error("{}: {op}: {source}", .path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done.
        op: String,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The entry is corrupt, stale or inconsistent; it must not be used.
    #[error("{}: unusable spectral cache entry: {reason}", .path.display())]
    Invalid {
        /// The entry file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The cache cannot work on this host (big-endian).
    #[error("{}: {reason}", .path.display())]
    Unsupported {
        /// The entry file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// The identity of a cached spectrum: an xxh3-128 hash (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CacheKey(pub [u8; 16]);

impl CacheKey {
    /// The key of the spectra of `volume` under `params`, a canonical
    /// description the caller builds of everything besides the volume that
    /// changes the spectra (term set, kernel, sigma, precision, ...).
    pub fn of(volume: &Volume, params: &str) -> CacheKey {
        let mut h = Xxh3::new();
        // A domain tag and length prefixes, so no two inputs hash the same bytes.
        h.update(b"fvr spectral cache key\0");
        h.update(&SPECTRUM_REVISION.to_le_bytes());
        h.update(&FORMAT_VERSION.to_le_bytes());
        for n in volume.dims() {
            h.update(&(n as u64).to_le_bytes());
        }
        for s in volume.spacing() {
            h.update(&s.to_bits().to_le_bytes());
        }
        h.update(&(params.len() as u64).to_le_bytes());
        h.update(params.as_bytes());
        // The samples enter through their tree hash, made in the volume's
        // one summary read (with the checks and statistics preprocessing needs).
        h.update(&volume.summary().content_hash.to_le_bytes());
        CacheKey(h.digest128().to_le_bytes())
    }

    /// The key of the spectrum of `terms` built from `volume` with `plan`:
    /// the volume's content and every parameter that changes the spectra
    /// (the term set with its smoothing and baked lights, the kernel with
    /// its shape, the oversampling, the band, the precision). Every front
    /// end (the CLI, the viewer) keys its entries this way, so they share them.
    pub fn of_scene(volume: &Volume, terms: &TermSet, plan: &RenderPlan) -> CacheKey {
        let params = format!(
            "terms={terms:?};kernel={:?};sigma={:?};band={:?};precision={}",
            plan.kernel, plan.sigma, plan.shape.band, plan.precision
        );
        CacheKey::of(volume, &params)
    }

    /// The key as 32 lowercase hex digits (the entry's file stem).
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

impl std::fmt::Display for CacheKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.hex())
    }
}

/// What the caller will render with: a loaded entry must have been built
/// for exactly this, or it is stale. The precision is the `T` of
/// [`SpectralCache::load`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expected {
    /// Dimensions of the volume.
    pub dims: [usize; 3],
    /// Its voxel spacing.
    pub spacing: [f64; 3],
    /// The kernel.
    pub kernel: Kernel,
    /// The oversampling factor.
    pub sigma: f64,
    /// The number of terms.
    pub terms: usize,
    /// The kept band ([`SpectrumShape::band`]; clipped to the Nyquist box,
    /// so `[usize::MAX; 3]` asks for the whole box).
    pub band: [usize; 3],
}

impl Expected {
    /// What a spectrum of `terms` terms built from `volume` with `kernel`
    /// at `sigma` holds, keeping the whole Nyquist box.
    pub fn new(volume: &Volume, kernel: Kernel, sigma: f64, terms: usize) -> Self {
        Self {
            dims: volume.dims(),
            spacing: volume.spacing(),
            kernel,
            sigma,
            terms,
            band: [usize::MAX; 3],
        }
    }

    /// What the spectrum of `terms` term volumes of `volume` built with
    /// `plan` holds (its kernel, oversampling and band).
    pub fn for_plan(volume: &Volume, terms: usize, plan: &RenderPlan) -> Self {
        Self::new(volume, plan.kernel, plan.sigma, terms).with_band(plan.shape.band)
    }

    /// The same, keeping only the band `band` (as
    /// [`SpectralVolume::build_band`]).
    pub fn with_band(self, band: [usize; 3]) -> Self {
        Self { band, ..self }
    }

    /// What `spectrum` was built for.
    pub fn of<T: Real>(spectrum: &SpectralVolume<T>) -> Self {
        Self {
            dims: spectrum.dims(),
            spacing: spectrum.spacing(),
            kernel: spectrum.kernel(),
            sigma: spectrum.sigma(),
            terms: spectrum.terms().len(),
            band: spectrum.shape().band,
        }
    }
}

/// What [`SpectralCache::lookup`] found.
#[derive(Debug)]
pub enum Lookup<T: Real> {
    /// A valid entry, loaded.
    Hit(Box<SpectralVolume<T>>),
    /// No entry.
    Miss,
    /// An invalid entry (corrupt, truncated, stale): removed, unless
    /// removing it failed.
    Invalid {
        /// The entry.
        path: PathBuf,
        /// Why it is invalid.
        reason: String,
        /// Why it could not be removed, if it could not.
        not_removed: Option<CacheError>,
    },
    /// The cache could not be read.
    Failed(CacheError),
}

/// A file removed from the cache: to keep it within its limit, or by
/// [`SpectralCache::clear`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Evicted {
    /// The file removed.
    pub path: PathBuf,
    /// Its size.
    pub bytes: u64,
}

/// What [`SpectralCache::store`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stored {
    /// The entry was written.
    Written {
        /// The entry file.
        path: PathBuf,
        /// Its size.
        bytes: u64,
        /// Older entries removed to stay within the limit, oldest first.
        evicted: Vec<Evicted>,
        /// Temporary files left by interrupted stores (over an hour old), removed.
        removed_temps: Vec<PathBuf>,
    },
    /// The entry alone would exceed the cache's limit; nothing was written.
    Skipped {
        /// The entry's size.
        bytes: u64,
        /// The cache's limit.
        max_bytes: u64,
    },
}

/// One of the cache's files, as [`SpectralCache::entries`] lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct EntryInfo {
    /// The file.
    pub path: PathBuf,
    /// Its size.
    pub bytes: u64,
    /// When it was last stored or loaded (its modification time, which a
    /// load refreshes and eviction orders by); `None` where the platform
    /// does not say.
    pub last_used: Option<SystemTime>,
    /// What it holds, or why it is unusable.
    pub state: EntryState,
}

/// What a listed cache file is.
#[derive(Debug, Clone, PartialEq)]
pub enum EntryState {
    /// An entry whose header is sound: right magic and version, the header
    /// check matches, the key is the file's name, the kernel and precision
    /// are known and the size is what the header describes. Its data is
    /// checked (whole-file checksum, layout) when it is loaded.
    Valid(EntryHeader),
    /// An entry a load would refuse (corrupt, truncated, stale, renamed):
    /// the next lookup of its key removes it, eviction and
    /// [`SpectralCache::clear`] remove it too.
    Invalid {
        /// Why, as a load would say.
        reason: String,
    },
    /// An entry that could not be read (permissions, I/O).
    Unreadable {
        /// What failed.
        reason: String,
    },
    /// The temporary file of a store: in progress, or left by one that was
    /// interrupted (the next store removes it once it is an hour old).
    Temporary,
}

/// What an entry's header says it holds, read without its data.
#[derive(Debug, Clone, PartialEq)]
pub struct EntryHeader {
    /// The key (the file's stem).
    pub key: CacheKey,
    /// The precision of the spectra.
    pub precision: Precision,
    /// Dimensions of the volume the spectra were built from.
    pub dims: [u64; 3],
    /// Its voxel spacing.
    pub spacing: [f64; 3],
    /// The interpolation kernel.
    pub kernel: Kernel,
    /// The oversampling factor.
    pub sigma: f64,
    /// The padded grid.
    pub grid: [u64; 3],
    /// The kept band per axis ([`SpectrumShape::band`]).
    pub band: [u64; 3],
    /// How many term volumes the spectrum holds.
    pub terms: usize,
    /// The bytes of spectrum data (the file less its header and checksums).
    pub data_bytes: u64,
}

impl EntryHeader {
    /// Whether the band is cropped on some axis (the spectrum keeps only
    /// what images at some pixel size show) rather than the Nyquist box.
    pub fn is_cropped(&self) -> bool {
        (0..3).any(|a| self.band[a] < self.grid[a] / 2)
    }

    /// The shading models whose term set has as many terms as this entry,
    /// e.g. `["sh order 2"]`: the header stores the term count, not the
    /// terms (the key covers them, hashed), and the count alone tells
    /// every model apart except the three of two terms (hemispherical, and
    /// GCHS and diffuse baked for fixed lights), with or without a noise
    /// floor (which adds three terms where it applies). Empty when no model
    /// plans this many terms (a spectrum stored through the library).
    pub fn shading(&self) -> Vec<String> {
        use crate::shading::{Light, Scene, ShadingModel, Term};
        let models = [
            (ShadingModel::None, false),
            (ShadingModel::Hemispherical, false),
            (ShadingModel::Gchs, false),
            (ShadingModel::Gchs, true),
            (ShadingModel::Sh { order: 2 }, false),
            (ShadingModel::Sh { order: 4 }, false),
            (ShadingModel::Diffuse, false),
        ];
        models
            .into_iter()
            .flat_map(|m| [(m, 0.0), (m, 1.0)])
            .filter_map(|((model, relightable), floor)| {
                let scene = Scene::shaded(model)
                    .light(Light::towards(0.0, 0.0, 1.0))
                    .noise_floor(floor);
                let set = TermSet::plan(&scene, relightable).ok()?;
                let floored = set.terms().contains(&Term::Linear(0));
                if floor > 0.0 && !floored {
                    return None; // the same set as without a floor
                }
                (set.terms().len() == self.terms).then(|| {
                    let name = if model == ShadingModel::None {
                        "none (unshaded)".to_string()
                    } else if set.terms().contains(&Term::Baked) {
                        format!("{model} baked for its lights")
                    } else if relightable {
                        format!("{model} relightable")
                    } else {
                        model.to_string()
                    };
                    if floored {
                        format!("{name} with a noise floor")
                    } else {
                        name
                    }
                })
            })
            .collect()
    }

    /// One line: the shading, terms, volume, kernel (as `--kernel` spells
    /// it), oversampling, precision and band, e.g. `sh order 2, 7 terms of
    /// 181x217x181, es4 sigma 2, f32, whole band`.
    pub fn describe(&self) -> String {
        let shading = match self.shading().as_slice() {
            [] => "unknown shading".to_string(),
            [one] => one.clone(),
            [rest @ .., last] => format!("{} or {last}", rest.join(", ")),
        };
        let kernel = match self.kernel {
            Kernel::Nearest => "nearest".to_string(),
            Kernel::Trilinear => "trilinear".to_string(),
            Kernel::KeysCubic => "cubic".to_string(),
            Kernel::ExpSemicircle { width, .. } => format!("es{width}"),
        };
        let [x, y, z] = self.dims;
        let plural = if self.terms == 1 { "" } else { "s" };
        let band = if self.is_cropped() {
            let [bx, by, bz] = self.band;
            format!("band {bx}x{by}x{bz}")
        } else {
            "whole band".to_string()
        };
        format!(
            "{shading}, {} term{plural} of {x}x{y}x{z}, {kernel} sigma {}, {}, {band}",
            self.terms, self.sigma, self.precision
        )
    }
}

/// What [`SpectralCache::clear`] did.
#[derive(Debug, Default)]
pub struct Cleared {
    /// The entry files removed (valid or not), with their sizes.
    pub removed: Vec<Evicted>,
    /// Temporary files left by interrupted stores (over an hour old), removed.
    pub removed_temps: Vec<Evicted>,
    /// Temporary files under an hour old, left: a store may be writing them.
    pub kept_temps: Vec<PathBuf>,
    /// Files that could not be removed, and why.
    pub failed: Vec<CacheError>,
}

impl Cleared {
    /// How many entries were removed.
    pub fn entries(&self) -> usize {
        self.removed.len()
    }

    /// How many bytes were freed (entries and temporary files).
    pub fn bytes(&self) -> u64 {
        self.removed.iter().chain(&self.removed_temps).map(|e| e.bytes).sum()
    }
}

/// A directory of spectral volume entries, at most `max_bytes` in all.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpectralCache {
    dir: PathBuf,
    max_bytes: u64,
}

impl SpectralCache {
    /// A cache in `dir` (created on the first store) holding at most
    /// `max_bytes` of entries.
    pub fn new(dir: impl Into<PathBuf>, max_bytes: u64) -> Self {
        Self {
            dir: dir.into(),
            max_bytes,
        }
    }

    /// The user's cache directory for fvr (`~/.cache/fvr` on Linux), if the
    /// platform has one.
    pub fn default_dir() -> Option<PathBuf> {
        dirs::cache_dir().map(|d| d.join("fvr"))
    }

    /// The cache directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The byte limit.
    pub fn max_bytes(&self) -> u64 {
        self.max_bytes
    }

    /// The entry file of `key`.
    pub fn path(&self, key: CacheKey) -> PathBuf {
        self.dir.join(format!("{}.{EXTENSION}", key.hex()))
    }

    /// The size of the entry [`SpectralCache::store`] writes for `spectrum`.
    pub fn entry_bytes<T: Real>(spectrum: &SpectralVolume<T>) -> u64 {
        (PREAMBLE + header_len(spectrum.terms().len()) + HEADER_CHECK + CHECKSUM) as u64 + spectrum.bytes()
    }

    /// The spectrum cached under `key`, checked (see the module docs)
    /// against `expect` and the precision `T`. `Ok(None)`: no entry.
    /// A successful load marks the entry as recently used.
    pub fn load<T: Real>(&self, key: CacheKey, expect: &Expected) -> Result<Option<SpectralVolume<T>>, CacheError> {
        let path = self.path(key);
        check_host(&path)?;
        let mut file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_error(&path, "cannot open the cache entry", e)),
        };
        let spectrum = read_entry(&path, &mut file, key, expect)?;
        // Recency for eviction; a cache we may not write to still loads.
        let _ = file.set_modified(SystemTime::now());
        Ok(Some(spectrum))
    }

    /// [`SpectralCache::load`] as a front end wants it: an invalid entry
    /// is removed (so the rebuilt spectrum can take its place) and
    /// reported with why, never returned.
    pub fn lookup<T: Real>(&self, key: CacheKey, expect: &Expected) -> Lookup<T> {
        match self.load(key, expect) {
            Ok(Some(spectrum)) => Lookup::Hit(Box::new(spectrum)),
            Ok(None) => Lookup::Miss,
            Err(CacheError::Invalid { path, reason }) => Lookup::Invalid {
                path,
                reason,
                not_removed: self.remove(key).err(),
            },
            Err(e) => Lookup::Failed(e),
        }
    }

    /// Removes the entry of `key`; `Ok(false)` if there was none.
    pub fn remove(&self, key: CacheKey) -> Result<bool, CacheError> {
        let path = self.path(key);
        match fs::remove_file(&path) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(io_error(&path, "cannot remove the cache entry", e)),
        }
    }

    /// The cache's files, most recently used first (eviction removes the
    /// last ones first): its entries (`<32 hex digits>.fvrspec`), each
    /// with what its header says or why it is unusable (see
    /// [`EntryState`]; the header is read, the data is not), and the
    /// temporary files of stores. Other files, links and folders in the
    /// directory are not the cache's and are left out. A directory that
    /// does not exist holds nothing; one that cannot be listed is an error.
    pub fn entries(&self) -> Result<Vec<EntryInfo>, CacheError> {
        let mut out: Vec<EntryInfo> = self
            .files("cannot list the cache directory")?
            .into_iter()
            .map(|f| EntryInfo {
                state: if f.is_temp {
                    EntryState::Temporary
                } else {
                    inspect(&f.path, &f.stem)
                },
                path: f.path,
                bytes: f.bytes,
                last_used: f.modified,
            })
            .collect();
        out.sort_by(|a, b| b.last_used.cmp(&a.last_used).then_with(|| a.path.cmp(&b.path)));
        Ok(out)
    }

    /// Removes every entry (valid or not) and the temporary files of
    /// interrupted stores (over an hour old; a younger one may be a store
    /// in progress and is kept), and nothing else: other files in the
    /// directory and the directory itself stay. A file that cannot be
    /// removed is reported in [`Cleared::failed`] and the others still go;
    /// only failing to list the directory is an error. A directory that
    /// does not exist is already clear.
    pub fn clear(&self) -> Result<Cleared, CacheError> {
        let now = SystemTime::now();
        let mut cleared = Cleared::default();
        for f in self.files("cannot list the cache directory to clear it")? {
            if f.is_temp {
                let old = f
                    .modified
                    .is_some_and(|m| now.duration_since(m).is_ok_and(|age| age > STALE_TEMP_AGE));
                if !old {
                    cleared.kept_temps.push(f.path);
                    continue;
                }
            }
            match fs::remove_file(&f.path) {
                Ok(()) => {
                    let removed = Evicted {
                        path: f.path,
                        bytes: f.bytes,
                    };
                    if f.is_temp {
                        cleared.removed_temps.push(removed);
                    } else {
                        cleared.removed.push(removed);
                    }
                }
                // Gone meanwhile (another process trimming or clearing).
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => cleared
                    .failed
                    .push(io_error(&f.path, "cannot remove the cache file", e)),
            }
        }
        Ok(cleared)
    }

    /// The plain files of the directory named as entries or temporary
    /// files of stores; `op` says what listing it was for.
    fn files(&self, op: &str) -> Result<Vec<CacheFile>, CacheError> {
        let list = match fs::read_dir(&self.dir) {
            Ok(list) => list,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io_error(&self.dir, op, e)),
        };
        let mut files = Vec::new();
        for item in list {
            let item = item.map_err(|e| io_error(&self.dir, op, e))?;
            let name = item.file_name();
            let Some(name) = name.to_str() else { continue };
            let is_temp = is_temp_name(name);
            if !(is_entry_name(name) || is_temp) {
                continue;
            }
            // Not following links: only plain files the cache wrote count.
            let Ok(meta) = item.metadata() else { continue };
            if !meta.is_file() {
                continue;
            }
            files.push(CacheFile {
                path: item.path(),
                stem: name.split('.').find(|s| !s.is_empty()).unwrap_or_default().to_string(),
                bytes: meta.len(),
                modified: meta.modified().ok(),
                is_temp,
            });
        }
        Ok(files)
    }

    /// Writes `spectrum` as the entry of `key` (atomically: complete or not
    /// at all), unless it alone exceeds the limit, then removes least
    /// recently used entries until the cache is within its limit (never
    /// this one) and temporary files over an hour old. An error after the
    /// entry was renamed into place (listing the directory to trim it)
    /// leaves the entry there.
    pub fn store<T: Real>(&self, key: CacheKey, spectrum: &SpectralVolume<T>) -> Result<Stored, CacheError> {
        let path = self.path(key);
        check_host(&path)?;
        let bytes = Self::entry_bytes(spectrum);
        if bytes > self.max_bytes {
            return Ok(Stored::Skipped {
                bytes,
                max_bytes: self.max_bytes,
            });
        }
        fs::create_dir_all(&self.dir).map_err(|e| io_error(&self.dir, "cannot create the cache directory", e))?;
        let prefix = encode_prefix(key, spectrum);
        let written = write_atomic_with(
            &path,
            |op, source| CacheError::Io {
                path: path.clone(),
                op,
                source,
            },
            // Not synced: the entry's checksum finds one a crash tore, and a
            // lookup then rebuilds it; waiting on the disk would only delay
            // the caller (a second or more for a large spectrum).
            Durability::WriteBack,
            |out| {
                let fail = |e| io_error(&path, "cannot write", e);
                let mut hasher = Xxh3::new();
                hasher.update(&prefix);
                out.write_all(&prefix).map_err(fail)?;
                // Hash each chunk just before writing it, while it is in cache.
                for chunk in bytemuck::cast_slice::<Complex<T>, u8>(spectrum.data()).chunks(CHUNK) {
                    hasher.update(chunk);
                    out.write_all(chunk).map_err(fail)?;
                }
                out.write_all(&hasher.digest128().to_le_bytes()).map_err(fail)
            },
        )?;
        let (evicted, removed_temps) = self.trim(&path)?;
        Ok(Stored::Written {
            path,
            bytes: written,
            evicted,
            removed_temps,
        })
    }

    /// Removes stale temporary files, then the oldest entries other than
    /// `keep` until the entries total at most `max_bytes`. Files that vanish
    /// meanwhile (another process trimming) or cannot be removed are
    /// skipped; only failing to list the directory is an error.
    fn trim(&self, keep: &Path) -> Result<(Vec<Evicted>, Vec<PathBuf>), CacheError> {
        let list = fs::read_dir(&self.dir)
            .map_err(|e| io_error(&self.dir, "cannot list the cache directory to evict old entries", e))?;
        let now = SystemTime::now();
        let mut total = 0u64;
        let mut entries = Vec::new();
        let mut removed_temps = Vec::new();
        for item in list.flatten() {
            let name = item.file_name();
            let Some(name) = name.to_str() else { continue };
            let (is_entry, is_temp) = (is_entry_name(name), is_temp_name(name));
            if !(is_entry || is_temp) {
                continue;
            }
            // Not following links: only plain files the cache wrote count.
            let Ok(meta) = item.metadata() else { continue };
            if !meta.is_file() {
                continue;
            }
            let modified = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
            let path = item.path();
            if is_temp {
                let old = now.duration_since(modified).is_ok_and(|age| age > STALE_TEMP_AGE);
                if old && fs::remove_file(&path).is_ok() {
                    removed_temps.push(path);
                }
                continue;
            }
            total += meta.len();
            if path != keep {
                entries.push((modified, path, meta.len()));
            }
        }
        entries.sort();
        let mut evicted = Vec::new();
        for (_, path, bytes) in entries {
            if total <= self.max_bytes {
                break;
            }
            match fs::remove_file(&path) {
                Ok(()) => {
                    total -= bytes;
                    evicted.push(Evicted { path, bytes });
                }
                Err(e) if e.kind() == io::ErrorKind::NotFound => total -= bytes,
                // One entry we may not remove should not stop the others going.
                Err(_) => {}
            }
        }
        Ok((evicted, removed_temps))
    }
}

/// A file of the cache directory that is the cache's.
struct CacheFile {
    path: PathBuf,
    /// The key's hex digits.
    stem: String,
    bytes: u64,
    modified: Option<SystemTime>,
    is_temp: bool,
}

/// What the entry at `path`, named `<stem>.fvrspec`, holds, by its header.
fn inspect(path: &Path, stem: &str) -> EntryState {
    match inspect_header(path, stem) {
        Ok(header) => EntryState::Valid(header),
        Err(CacheError::Invalid { reason, .. }) => EntryState::Invalid { reason },
        Err(CacheError::Io { op, source, .. }) => EntryState::Unreadable {
            reason: format!("{op}: {source}"),
        },
        Err(CacheError::Unsupported { reason, .. }) => EntryState::Unreadable { reason },
    }
}

/// The checks of [`EntryState::Valid`], in the words a load would use.
fn inspect_header(path: &Path, stem: &str) -> Result<EntryHeader, CacheError> {
    let bad = |reason: String| invalid(path, reason);
    let mut file = File::open(path).map_err(|e| io_error(path, "cannot open the cache entry", e))?;
    let file_len = file
        .metadata()
        .map_err(|e| io_error(path, "cannot read the cache entry's metadata", e))?
        .len();
    let (prefix, h) = read_prefix(path, &mut file, file_len)?;
    let hlen = prefix.len() - PREAMBLE - HEADER_CHECK;
    let key = CacheKey(h.key);
    if key.hex() != stem {
        return Err(bad(format!(
            "key mismatch: the file holds entry {key} (renamed or copied?)"
        )));
    }
    let precision = match h.scalar_bytes {
        4 => Precision::F32,
        8 => Precision::F64,
        n => return Err(bad(format!("corrupt: scalar size {n} is neither 4 nor 8"))),
    };
    let kernel = kernel_from_code(h.kernel).ok_or_else(|| bad(format!("corrupt: unknown kernel {:?}", h.kernel)))?;
    if h.dims.contains(&0) || h.terms.is_empty() || !(1.0..=4.0).contains(&h.sigma) {
        return Err(bad(format!(
            "inconsistent: sigma {}, dimensions {:?}, {} terms cannot make a spectrum",
            h.sigma,
            h.dims,
            h.terms.len()
        )));
    }
    let want_len = described_len(hlen, &h);
    if (file_len as u128) != want_len {
        let what = if (file_len as u128) < want_len {
            "truncated"
        } else {
            "over-long"
        };
        return Err(bad(format!(
            "{what}: {file_len} bytes, the header describes {want_len}"
        )));
    }
    Ok(EntryHeader {
        key,
        precision,
        dims: h.dims,
        spacing: h.spacing,
        kernel,
        sigma: h.sigma,
        grid: h.grid,
        band: h.band,
        terms: h.terms.len(),
        data_bytes: h.data_len * 2 * u64::from(h.scalar_bytes),
    })
}

/// `<32 hex digits>.fvrspec`: the only files eviction counts and removes.
fn is_entry_name(name: &str) -> bool {
    name.strip_suffix(EXTENSION)
        .and_then(|s| s.strip_suffix('.'))
        .is_some_and(|stem| stem.len() == 32 && stem.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// `.<entry name>.tmp-...`: a temporary file of a store.
fn is_temp_name(name: &str) -> bool {
    name.strip_prefix('.')
        .and_then(|s| s.split_once(".tmp-"))
        .is_some_and(|(entry, _)| is_entry_name(entry))
}

fn io_error(path: &Path, op: &str, source: io::Error) -> CacheError {
    CacheError::Io {
        path: path.to_path_buf(),
        op: op.into(),
        source,
    }
}

fn check_host(path: &Path) -> Result<(), CacheError> {
    if cfg!(target_endian = "big") {
        return Err(CacheError::Unsupported {
            path: path.to_path_buf(),
            reason: "the spectral cache stores little-endian data and is not supported on big-endian hosts".into(),
        });
    }
    Ok(())
}

/// Header length for `terms` terms.
fn header_len(terms: usize) -> usize {
    FIXED_HEADER + TERM_BYTES * terms
}

/// The kernel as (tag, width, beta bits).
fn kernel_code(kernel: Kernel) -> (u32, u32, u64) {
    match kernel {
        Kernel::Nearest => (0, 1, 0),
        Kernel::Trilinear => (1, 2, 0),
        Kernel::KeysCubic => (2, 4, 0),
        Kernel::ExpSemicircle { width, beta } => (3, u32::try_from(width).unwrap_or(u32::MAX), beta.to_bits()),
    }
}

/// The kernel of a stored (tag, width, beta bits), if it is one.
fn kernel_from_code((tag, width, beta): (u32, u32, u64)) -> Option<Kernel> {
    let kernel = match tag {
        0 => Kernel::Nearest,
        1 => Kernel::Trilinear,
        2 => Kernel::KeysCubic,
        3 => Kernel::ExpSemicircle {
            width: width as usize,
            beta: f64::from_bits(beta),
        },
        _ => return None,
    };
    // A fixed kernel with another width or a beta is not what was written.
    (kernel_code(kernel) == (tag, width, beta)).then_some(kernel)
}

/// Preamble, header and header check of `spectrum`'s entry.
fn encode_prefix<T: Real>(key: CacheKey, spectrum: &SpectralVolume<T>) -> Vec<u8> {
    let terms = spectrum.terms();
    let hlen = header_len(terms.len());
    let mut b = Vec::with_capacity(PREAMBLE + hlen + HEADER_CHECK);
    let u64s = |b: &mut Vec<u8>, v: &[u64]| v.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
    let f64s = |b: &mut Vec<u8>, v: &[f64]| v.iter().for_each(|x| b.extend_from_slice(&x.to_bits().to_le_bytes()));
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    b.extend_from_slice(&(hlen as u32).to_le_bytes());
    b.extend_from_slice(&key.0);
    b.extend_from_slice(&(std::mem::size_of::<T>() as u32).to_le_bytes());
    u64s(&mut b, &spectrum.dims().map(|n| n as u64));
    f64s(&mut b, &spectrum.spacing());
    f64s(&mut b, &spectrum.center_shift());
    f64s(&mut b, &[spectrum.sigma()]);
    let (tag, width, beta) = kernel_code(spectrum.kernel());
    b.extend_from_slice(&tag.to_le_bytes());
    b.extend_from_slice(&width.to_le_bytes());
    u64s(&mut b, &[beta]);
    let shape = spectrum.shape();
    u64s(&mut b, &shape.grid.map(|n| n as u64));
    u64s(&mut b, &shape.band.map(|n| n as u64));
    u64s(&mut b, &[shape.halo as u64, terms.len() as u64]);
    for t in terms {
        f64s(&mut b, &[t.background, t.scale]);
    }
    u64s(&mut b, &[spectrum.data().len() as u64]);
    debug_assert_eq!(b.len(), PREAMBLE + hlen);
    let check = xxh3_64(&b);
    b.extend_from_slice(&check.to_le_bytes());
    b
}

/// A header as stored.
struct Header {
    key: [u8; 16],
    scalar_bytes: u32,
    dims: [u64; 3],
    spacing: [f64; 3],
    center_shift: [f64; 3],
    sigma: f64,
    kernel: (u32, u32, u64),
    grid: [u64; 3],
    band: [u64; 3],
    halo: u64,
    terms: Vec<TermSpectrum>,
    data_len: u64,
}

/// Reads little-endian fields off a header whose length was checked.
struct Fields<'a>(&'a [u8]);

impl Fields<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        // The caller checked the header holds the fixed fields and exactly
        // the claimed terms, so running short is a bug; zeros keep it from
        // panicking regardless.
        let mut out = [0u8; N];
        if let Some((head, rest)) = self.0.split_at_checked(N) {
            out.copy_from_slice(head);
            self.0 = rest;
        }
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
    fn u64x3(&mut self) -> [u64; 3] {
        [self.u64(), self.u64(), self.u64()]
    }
    fn f64x3(&mut self) -> [f64; 3] {
        [self.f64(), self.f64(), self.f64()]
    }
}

/// Parses a header of the length the preamble gave.
fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    let mut f = Fields(bytes);
    let key = f.take::<16>();
    let scalar_bytes = f.u32();
    let dims = f.u64x3();
    let spacing = f.f64x3();
    let center_shift = f.f64x3();
    let sigma = f.f64();
    let kernel = (f.u32(), f.u32(), f.u64());
    let grid = f.u64x3();
    let band = f.u64x3();
    let halo = f.u64();
    let nt = f.u64();
    let want = FIXED_HEADER as u128 + TERM_BYTES as u128 * nt as u128;
    if bytes.len() as u128 != want {
        return Err(format!(
            "the header is {} bytes but claims {nt} terms, which take {want}",
            bytes.len()
        ));
    }
    let terms = (0..nt)
        .map(|_| TermSpectrum {
            background: f.f64(),
            scale: f.f64(),
        })
        .collect();
    let data_len = f.u64();
    Ok(Header {
        key,
        scalar_bytes,
        dims,
        spacing,
        center_shift,
        sigma,
        kernel,
        grid,
        band,
        halo,
        terms,
        data_len,
    })
}

/// `read_exact`, with running out of file reported as truncation.
fn read_exact(file: &mut File, buf: &mut [u8], path: &Path, what: &str) -> Result<(), CacheError> {
    file.read_exact(buf).map_err(|e| {
        if e.kind() == io::ErrorKind::UnexpectedEof {
            invalid(
                path,
                format!("truncated: the file ended inside the {what} (did it shrink while being read?)"),
            )
        } else {
            io_error(path, &format!("cannot read the {what}"), e)
        }
    })
}

fn invalid(path: &Path, reason: String) -> CacheError {
    CacheError::Invalid {
        path: path.to_path_buf(),
        reason,
    }
}

/// A name and the precision `bytes` stands for.
fn precision_name(bytes: u32) -> &'static str {
    match bytes {
        4 => "f32",
        8 => "f64",
        _ => "unknown",
    }
}

/// The preamble, header and header check of an entry of `file_len`
/// bytes, read from the start of `file`: the magic, the version, the header
/// length against the file's and the header check, then the header parsed.
/// Returns the bytes read (preamble, header, check) and the header.
fn read_prefix(path: &Path, file: &mut File, file_len: u64) -> Result<(Vec<u8>, Header), CacheError> {
    let bad = |reason: String| invalid(path, reason);
    // Preamble: magic (judged on what there is), version, header length.
    let mut pre = [0u8; PREAMBLE];
    let have = file_len.min(PREAMBLE as u64) as usize;
    read_exact(file, &mut pre[..have], path, "preamble")?;
    let m = have.min(MAGIC.len());
    if pre[..m] != MAGIC[..m] {
        return Err(bad("not a spectral cache file (bad magic)".into()));
    }
    if have < PREAMBLE {
        return Err(bad(format!(
            "truncated: {file_len} bytes, shorter than the {PREAMBLE}-byte preamble"
        )));
    }
    let version = u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]]);
    if version != FORMAT_VERSION {
        return Err(bad(format!(
            "stale: written by format {version}, this build reads {FORMAT_VERSION}"
        )));
    }
    let hlen = u32::from_le_bytes([pre[12], pre[13], pre[14], pre[15]]) as usize;
    if hlen < FIXED_HEADER || (hlen - FIXED_HEADER) % TERM_BYTES != 0 || hlen > header_len(MAX_FILE_TERMS) {
        return Err(bad(format!("corrupt: impossible header length {hlen}")));
    }
    let min_len = (PREAMBLE + hlen + HEADER_CHECK + CHECKSUM) as u64;
    if file_len < min_len {
        return Err(bad(format!(
            "truncated: {file_len} bytes, shorter than its {hlen}-byte header and checksums ({min_len} bytes)"
        )));
    }

    // Header and its check: after this the header's values can be trusted
    // to be what was written.
    let mut prefix = vec![0u8; PREAMBLE + hlen + HEADER_CHECK];
    prefix[..PREAMBLE].copy_from_slice(&pre);
    read_exact(file, &mut prefix[PREAMBLE..], path, "header")?;
    let (sealed, check) = prefix.split_at(PREAMBLE + hlen);
    if xxh3_64(sealed).to_le_bytes() != check {
        return Err(bad("corrupt: the header checksum does not match".into()));
    }
    let h = parse_header(&sealed[PREAMBLE..]).map_err(|r| bad(format!("corrupt: {r}")))?;
    Ok((prefix, h))
}

/// The file length `h` (with its `hlen`-byte header) describes.
fn described_len(hlen: usize, h: &Header) -> u128 {
    (PREAMBLE + hlen + HEADER_CHECK + CHECKSUM) as u128 + h.data_len as u128 * 2 * h.scalar_bytes as u128
}

/// Every check of the module docs, in order, then the data.
fn read_entry<T: Real>(
    path: &Path,
    file: &mut File,
    key: CacheKey,
    expect: &Expected,
) -> Result<SpectralVolume<T>, CacheError> {
    let bad = |reason: String| invalid(path, reason);
    let file_len = file
        .metadata()
        .map_err(|e| io_error(path, "cannot read the cache entry's metadata", e))?
        .len();

    let (prefix, h) = read_prefix(path, file, file_len)?;
    let hlen = prefix.len() - PREAMBLE - HEADER_CHECK;

    if h.key != key.0 {
        return Err(bad(format!(
            "key mismatch: the file holds entry {} (renamed or copied?)",
            CacheKey(h.key).hex()
        )));
    }
    if h.scalar_bytes != 4 && h.scalar_bytes != 8 {
        return Err(bad(format!(
            "corrupt: scalar size {} is neither 4 nor 8",
            h.scalar_bytes
        )));
    }

    // Stale: built for something other than what the caller renders with.
    let mut differ = Vec::new();
    let want_bytes = std::mem::size_of::<T>() as u32;
    if h.scalar_bytes != want_bytes {
        differ.push(format!(
            "precision {} (want {})",
            precision_name(h.scalar_bytes),
            precision_name(want_bytes)
        ));
    }
    if h.dims != expect.dims.map(|n| n as u64) {
        differ.push(format!("dimensions {:?} (want {:?})", h.dims, expect.dims));
    }
    if h.spacing.map(f64::to_bits) != expect.spacing.map(f64::to_bits) {
        differ.push(format!("spacing {:?} (want {:?})", h.spacing, expect.spacing));
    }
    let kernel = kernel_from_code(h.kernel);
    if h.kernel != kernel_code(expect.kernel) {
        let got = kernel.map_or_else(|| format!("unknown kernel {:?}", h.kernel), |k| k.describe());
        differ.push(format!("kernel {got} (want {})", expect.kernel.describe()));
    }
    if h.sigma.to_bits() != expect.sigma.to_bits() {
        differ.push(format!("sigma {} (want {})", h.sigma, expect.sigma));
    }
    if h.terms.len() != expect.terms {
        differ.push(format!("{} terms (want {})", h.terms.len(), expect.terms));
    }
    if !differ.is_empty() {
        return Err(bad(format!("stale: built for {}", differ.join(", "))));
    }
    let Some(kernel) = kernel else {
        return Err(bad(format!("corrupt: unknown kernel {:?}", h.kernel)));
    };

    // Shape: the header now equals `expect`; refuse what SpectrumShape
    // cannot describe before asking it.
    let width = kernel.width();
    if width == 0
        || width > MAX_WIDTH
        || !(1.0..=4.0).contains(&h.sigma)
        || expect.dims.contains(&0)
        || expect.terms == 0
    {
        return Err(bad(format!(
            "inconsistent: kernel width {width}, sigma {}, dimensions {:?}, {} terms cannot make a spectrum",
            h.sigma, expect.dims, expect.terms
        )));
    }
    let shape = SpectrumShape::with_band(expect.dims, h.sigma, width, expect.terms, expect.band);
    if h.band != shape.band.map(|n| n as u64) {
        return Err(bad(format!(
            "stale: built for band {:?} (want {:?})",
            h.band, shape.band
        )));
    }
    if h.grid != shape.grid.map(|n| n as u64) || h.halo != shape.halo as u64 || h.data_len != shape.len() {
        return Err(bad(format!(
            "inconsistent: grid {:?}, halo {}, {} values; this build lays the spectrum out on grid {:?}, halo {}, {} values",
            h.grid,
            h.halo,
            h.data_len,
            shape.grid,
            shape.halo,
            shape.len()
        )));
    }

    // Size: exactly header, data and checksum, before allocating the data.
    let want_len = described_len(hlen, &h);
    if (file_len as u128) < want_len {
        return Err(bad(format!(
            "truncated: {file_len} bytes, the header describes {want_len}"
        )));
    }
    if (file_len as u128) > want_len {
        return Err(bad(format!(
            "over-long: {file_len} bytes, the header describes {want_len}"
        )));
    }
    let n =
        usize::try_from(h.data_len).map_err(|_| bad(format!("{} values do not fit this host's memory", h.data_len)))?;

    // Data: straight into the spectrum's storage, hashed as it arrives.
    let mut hasher = Xxh3::new();
    hasher.update(&prefix);
    let mut data: Vec<Complex<T>> = bytemuck::zeroed_vec(n);
    for chunk in bytemuck::cast_slice_mut::<Complex<T>, u8>(&mut data).chunks_mut(CHUNK) {
        read_exact(file, chunk, path, "data")?;
        hasher.update(chunk);
    }
    let mut sum = [0u8; CHECKSUM];
    read_exact(file, &mut sum, path, "checksum")?;
    if hasher.digest128().to_le_bytes() != sum {
        return Err(bad("corrupt: the checksum does not match the contents".into()));
    }
    // The file may have grown since its size was read.
    let mut extra = [0u8; 1];
    match file.read(&mut extra) {
        Ok(0) => {}
        Ok(_) => return Err(bad("over-long: the file grew while being read".into())),
        Err(e) => return Err(io_error(path, "cannot read the cache entry", e)),
    }

    SpectralVolume::from_parts(SpectrumParts {
        dims: expect.dims,
        spacing: h.spacing,
        center_shift: h.center_shift,
        kernel,
        sigma: h.sigma,
        band: shape.band,
        terms: h.terms,
        data,
    })
    .map_err(|e| bad(format!("inconsistent: {e}")))
}
