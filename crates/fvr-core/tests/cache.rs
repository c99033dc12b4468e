//! The spectral cache: round trips, misses, every kind of damage and
//! staleness refused, atomic and concurrent stores, eviction.

use crate::common;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use fvr_core::cache::{
    CacheError, CacheKey, EntryHeader, EntryState, Expected, Lookup, SpectralCache, Stored, DEFAULT_MAX_BYTES,
    FORMAT_VERSION, MAGIC,
};
use fvr_core::kernel::Kernel;
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::plan::Precision;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::{SpectralVolume, SpectrumParts, SpectrumShape, TermSpectrum};
use fvr_core::volume::PlaneSource;
use fvr_core::{DVec3, ImageGeometry, Real, View, Volume};
use proptest::prelude::*;

fn tmpdir(test: &str) -> PathBuf {
    common::temp_dir("cache", test)
}

const SIGMA: f64 = 2.0;

fn kernel() -> Kernel {
    Kernel::exp_semicircle(4, SIGMA)
}

/// The deterministic blob phantom (fixed seed) on an anisotropic grid.
fn volume(n: usize) -> Volume {
    phantom::build(PhantomKind::Blobs, [n, n + 1, n - 1], [1.0, 1.1, 0.9]).1
}

/// Two terms (blobs and Shepp-Logan), so per-term constants are exercised.
fn spectrum<T: Real>(v: &Volume) -> SpectralVolume<T> {
    let other = phantom::build(PhantomKind::SheppLogan, v.dims(), v.spacing()).1;
    SpectralVolume::<T>::build(&[v, &other], kernel(), SIGMA, |_| {}).unwrap()
}

fn params<T: Real>() -> String {
    format!("terms=blobs+shepp kernel=es4 sigma={SIGMA} precision={}", T::NAME)
}

/// A cache in a fresh directory holding one valid f32 entry of a 24^3-ish volume.
struct Fixture {
    cache: SpectralCache,
    key: CacheKey,
    expect: Expected,
    spectrum: SpectralVolume<f32>,
    path: PathBuf,
    bytes: Vec<u8>,
}

fn fixture(test: &str) -> Fixture {
    let cache = SpectralCache::new(tmpdir(test), 1 << 30);
    let v = volume(24);
    let spectrum = spectrum::<f32>(&v);
    let key = CacheKey::of(&v, &params::<f32>());
    let expect = Expected::new(&v, kernel(), SIGMA, 2);
    assert!(matches!(cache.store(key, &spectrum).unwrap(), Stored::Written { .. }));
    let path = cache.path(key);
    let bytes = std::fs::read(&path).unwrap();
    Fixture {
        cache,
        key,
        expect,
        spectrum,
        path,
        bytes,
    }
}

impl Fixture {
    /// Loads after replacing the entry's bytes with `bytes`.
    fn load_bytes(&self, bytes: &[u8]) -> Result<Option<SpectralVolume<f32>>, CacheError> {
        std::fs::write(&self.path, bytes).unwrap();
        self.cache.load::<f32>(self.key, &self.expect)
    }
}

/// The reason of an `Invalid` error, after checking the message names the file.
fn invalid_reason<T: Real>(r: Result<Option<SpectralVolume<T>>, CacheError>, path: &Path) -> String {
    match r {
        Err(e @ CacheError::Invalid { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&path.display().to_string()),
                "message does not name the file: {msg}"
            );
            let CacheError::Invalid { reason, .. } = e else {
                unreachable!()
            };
            reason
        }
        Err(e) => panic!("expected Invalid, got {e}"),
        Ok(Some(_)) => panic!("expected Invalid, got a spectrum"),
        Ok(None) => panic!("expected Invalid, got a miss"),
    }
}

fn as_bytes<T: Real>(s: &SpectralVolume<T>) -> &[u8] {
    bytemuck::cast_slice(s.data())
}

fn render<T: Real>(s: SpectralVolume<T>) -> Vec<u32> {
    let geometry = ImageGeometry::covering(40, 36, s.bounding_radius()).unwrap();
    let terms = s.terms().len();
    let mut r = Renderer::new(Arc::new(s), geometry);
    let mut image = r.new_image();
    let view = View::looking(DVec3::new(1.0, -0.5, -0.3)).unwrap();
    r.render(&view, &vec![TermWeight::constant(0.7); terms], &mut image)
        .unwrap();
    image.data().iter().map(|x| x.to_bits()).collect()
}

/// Every accessor equal, the data bitwise, and a rendered frame bitwise.
fn assert_same<T: Real>(a: &SpectralVolume<T>, b: SpectralVolume<T>) {
    assert_eq!(as_bytes(a), as_bytes(&b), "data differs");
    assert_eq!(a.shape(), b.shape());
    assert_eq!(a.index(), b.index());
    assert_eq!(a.dims(), b.dims());
    assert_eq!(a.spacing().map(f64::to_bits), b.spacing().map(f64::to_bits));
    assert_eq!(a.center_shift().map(f64::to_bits), b.center_shift().map(f64::to_bits));
    assert_eq!(a.kernel(), b.kernel());
    assert_eq!(a.kernel_table(), b.kernel_table());
    assert_eq!(a.sigma().to_bits(), b.sigma().to_bits());
    assert_eq!(a.terms(), b.terms());
    assert_eq!(a.bytes(), b.bytes());
    assert_eq!(render(a.clone()), render(b), "rendered frames differ");
}

fn round_trip<T: Real>(test: &str) {
    let cache = SpectralCache::new(tmpdir(test), 1 << 30);
    let v = volume(24);
    let s = spectrum::<T>(&v);
    let key = CacheKey::of(&v, &params::<T>());
    let expect = Expected::new(&v, kernel(), SIGMA, 2);
    assert!(
        cache.load::<T>(key, &expect).unwrap().is_none(),
        "empty cache must miss"
    );
    let Stored::Written {
        path,
        bytes,
        evicted,
        removed_temps,
    } = cache.store(key, &s).unwrap()
    else {
        panic!("skipped")
    };
    assert_eq!(path, cache.path(key));
    assert_eq!(
        path.file_name().unwrap().to_str().unwrap(),
        format!("{}.fvrspec", key.hex())
    );
    assert_eq!(bytes, SpectralCache::entry_bytes(&s));
    assert_eq!(bytes, std::fs::metadata(&path).unwrap().len());
    assert!(evicted.is_empty() && removed_temps.is_empty());
    let loaded = cache.load::<T>(key, &expect).unwrap().expect("stored entry must load");
    assert_eq!(Expected::of(&loaded), Expected::of(&s));
    assert_same(&s, loaded);
}

#[test]
fn round_trip_f32() {
    round_trip::<f32>("round-trip-f32");
}

#[test]
fn round_trip_f64() {
    round_trip::<f64>("round-trip-f64");
}

/// A spectrum cropped to a band round-trips too, and a band differing from
/// the one asked for is stale.
#[test]
fn cropped_band_round_trip_and_other_band_is_stale() {
    let cache = SpectralCache::new(tmpdir("band"), 1 << 30);
    let v = volume(24);
    let band = [9, 8, 7];
    let s = SpectralVolume::<f32>::build_band(&[&v as &dyn PlaneSource], kernel(), SIGMA, band, |_| {}).unwrap();
    assert!(s.shape().is_cropped(0), "the test needs a cropped spectrum");
    let key = CacheKey::of(&v, "band=9,8,7");
    cache.store(key, &s).unwrap();
    let expect = Expected::new(&v, kernel(), SIGMA, 1).with_band(band);
    assert_eq!(Expected::of(&s), expect);
    let loaded = cache.load::<f32>(key, &expect).unwrap().unwrap();
    assert_same(&s, loaded);
    let full = Expected::new(&v, kernel(), SIGMA, 1);
    let reason = invalid_reason(cache.load::<f32>(key, &full), &cache.path(key));
    assert!(reason.starts_with("stale") && reason.contains("band"), "{reason}");
}

#[test]
fn key_covers_params_samples_and_spacing() {
    let dir = tmpdir("key");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let v = volume(16);
    let s = spectrum::<f32>(&v);
    let key = CacheKey::of(&v, &params::<f32>());
    assert_eq!(key, CacheKey::of(&v, &params::<f32>()), "the key must be deterministic");
    assert_eq!(key.hex().len(), 32);
    cache.store(key, &s).unwrap();
    let expect = Expected::new(&v, kernel(), SIGMA, 2);
    let other = CacheKey::of(&v, "terms=blobs+shepp kernel=es6 sigma=2 precision=f32");
    assert_ne!(other, key);
    assert!(
        cache.load::<f32>(other, &expect).unwrap().is_none(),
        "changed params must miss"
    );

    let mut values = v.as_slice().to_vec();
    values[1234] = f32::from_bits(values[1234].to_bits() ^ 1); // one bit of one sample
    let nudged = Volume::from_vec(v.dims(), v.spacing(), values).unwrap();
    assert_ne!(CacheKey::of(&nudged, &params::<f32>()), key);
    let spaced = Volume::from_vec(v.dims(), [1.0, 1.1, 0.900001], v.as_slice().to_vec()).unwrap();
    assert_ne!(CacheKey::of(&spaced, &params::<f32>()), key);
    // Same samples, other dims: the key must differ too.
    let [nx, ny, nz] = v.dims();
    let reshaped = Volume::from_vec([ny, nx, nz], v.spacing(), v.as_slice().to_vec()).unwrap();
    assert_ne!(CacheKey::of(&reshaped, &params::<f32>()), key);
}

/// Bound: a 256^3 f32 volume (64 MiB) hashes in under 250 ms (the target
/// is well under 100 ms; the margin is for a loaded test machine).
#[test]
fn key_of_256_cubed_is_fast() {
    let n = 256;
    let values: Vec<f32> = (0..n * n * n).map(|i| (i % 977) as f32 * 0.25).collect();
    let v = Volume::from_vec([n, n, n], [1.0; 3], values).unwrap();
    let _ = CacheKey::of(&v, "warm-up");
    let t = Instant::now();
    let key = CacheKey::of(&v, "p");
    let took = t.elapsed();
    println!("key of 256^3 f32: {took:?} ({})", key.hex());
    assert!(took < Duration::from_millis(250), "hashing took {took:?}");
}

#[test]
fn one_flipped_byte_anywhere_is_refused() {
    let f = fixture("flip");
    let n = f.bytes.len();
    let header_end = 16 + 188 + 16 * 2;
    // (offset, what it hits)
    for (at, what) in [
        (0, "magic"),
        (13, "header length"),
        (16 + 3, "key"),
        (16 + 20, "dimensions"),
        (16 + 95, "sigma"),
        (header_end - 1, "data length"),
        (header_end + 2, "header check"),
        (header_end + 8, "first data byte"),
        (n / 2, "data"),
        (n - 17, "last data byte"),
        (n - 16, "checksum"),
        (n - 1, "checksum"),
    ] {
        let mut b = f.bytes.clone();
        b[at] ^= 0x10;
        let reason = invalid_reason(f.load_bytes(&b), &f.path);
        println!("{what} (byte {at}): {reason}");
        let ok = match what {
            "magic" => reason.contains("bad magic"),
            _ => reason.contains("corrupt"),
        };
        assert!(ok, "flip in the {what}: {reason}");
    }
    // The untouched bytes still load: the checks are not just refusing everything.
    assert!(f.load_bytes(&f.bytes).unwrap().is_some());
}

#[test]
fn truncated_and_over_long_files_are_refused() {
    let f = fixture("truncate");
    let n = f.bytes.len();
    for len in [
        0,
        5,
        8,
        15,
        16,
        17,
        100,
        16 + 188,
        16 + 236 + 8,
        16 + 236 + 9,
        n / 2,
        n - 16,
        n - 1,
    ] {
        let reason = invalid_reason(f.load_bytes(&f.bytes[..len]), &f.path);
        assert!(reason.contains("truncated"), "truncated to {len}: {reason}");
    }
    let mut longer = f.bytes.clone();
    longer.push(0);
    let reason = invalid_reason(f.load_bytes(&longer), &f.path);
    assert!(reason.contains("over-long"), "{reason}");
}

#[test]
fn wrong_magic_and_other_version_are_refused() {
    let f = fixture("magic");
    let mut b = f.bytes.clone();
    b[..8].copy_from_slice(b"NOTSPEC\n");
    let reason = invalid_reason(f.load_bytes(&b), &f.path);
    assert!(reason.contains("bad magic"), "{reason}");
    let reason = invalid_reason(f.load_bytes(b"hello"), &f.path);
    assert!(reason.contains("bad magic"), "{reason}");

    let mut b = f.bytes.clone();
    b[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    let reason = invalid_reason(f.load_bytes(&b), &f.path);
    assert_eq!(
        reason,
        format!(
            "stale: written by format {}, this build reads {FORMAT_VERSION}",
            FORMAT_VERSION + 1
        )
    );
}

#[test]
fn renamed_entry_is_a_key_mismatch() {
    let f = fixture("renamed");
    let other = CacheKey::of(&volume(24), "another description");
    std::fs::rename(&f.path, f.cache.path(other)).unwrap();
    assert!(f.cache.load::<f32>(f.key, &f.expect).unwrap().is_none());
    let reason = invalid_reason(f.cache.load::<f32>(other, &f.expect), &f.cache.path(other));
    assert!(
        reason.contains("key mismatch") && reason.contains(&f.key.hex()),
        "{reason}"
    );
}

#[test]
fn entry_for_other_settings_is_stale() {
    let f = fixture("stale");
    let cases: [(&str, Expected); 5] = [
        (
            "kernel",
            Expected {
                kernel: Kernel::Trilinear,
                ..f.expect
            },
        ),
        (
            "kernel",
            Expected {
                kernel: Kernel::exp_semicircle(4, 2.5),
                ..f.expect
            },
        ),
        ("sigma", Expected { sigma: 2.5, ..f.expect }),
        ("terms", Expected { terms: 1, ..f.expect }),
        (
            "dimensions",
            Expected {
                dims: [24, 25, 24],
                ..f.expect
            },
        ),
    ];
    for (what, expect) in cases {
        let reason = invalid_reason(f.cache.load::<f32>(f.key, &expect), &f.path);
        assert!(reason.starts_with("stale") && reason.contains(what), "{what}: {reason}");
    }
    let reason = invalid_reason(f.cache.load::<f64>(f.key, &f.expect), &f.path);
    assert!(
        reason.contains("stale") && reason.contains("precision f32 (want f64)"),
        "{reason}"
    );
    // And the right settings still load.
    assert!(f.cache.load::<f32>(f.key, &f.expect).unwrap().is_some());
}

/// Header bytes as the module docs lay them out, sealed with a valid
/// header check (an encoder independent of the library's).
struct Forge {
    key: CacheKey,
    scalar: u32,
    dims: [u64; 3],
    spacing: [f64; 3],
    shift: [f64; 3],
    sigma: f64,
    kernel: (u32, u32, f64),
    grid: [u64; 3],
    band: [u64; 3],
    halo: u64,
    terms: Vec<(f64, f64)>,
    data_len: u64,
}

impl Forge {
    fn bytes(&self) -> Vec<u8> {
        let mut h = Vec::new();
        h.extend_from_slice(&self.key.0);
        h.extend_from_slice(&self.scalar.to_le_bytes());
        self.dims.iter().for_each(|x| h.extend_from_slice(&x.to_le_bytes()));
        self.spacing.iter().for_each(|x| h.extend_from_slice(&x.to_le_bytes()));
        self.shift.iter().for_each(|x| h.extend_from_slice(&x.to_le_bytes()));
        h.extend_from_slice(&self.sigma.to_le_bytes());
        h.extend_from_slice(&self.kernel.0.to_le_bytes());
        h.extend_from_slice(&self.kernel.1.to_le_bytes());
        h.extend_from_slice(&self.kernel.2.to_le_bytes());
        self.grid.iter().for_each(|x| h.extend_from_slice(&x.to_le_bytes()));
        self.band.iter().for_each(|x| h.extend_from_slice(&x.to_le_bytes()));
        h.extend_from_slice(&self.halo.to_le_bytes());
        h.extend_from_slice(&(self.terms.len() as u64).to_le_bytes());
        for (b, s) in &self.terms {
            h.extend_from_slice(&b.to_le_bytes());
            h.extend_from_slice(&s.to_le_bytes());
        }
        h.extend_from_slice(&self.data_len.to_le_bytes());
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(h.len() as u32).to_le_bytes());
        out.extend_from_slice(&h);
        let check = xxhash_rust::xxh3::xxh3_64(&out);
        out.extend_from_slice(&check.to_le_bytes());
        out
    }
}

/// The forged encoder reproduces the library's prefix byte for byte (so the
/// format in the docs is the format on disk).
#[test]
fn the_format_is_as_documented() {
    let f = fixture("format");
    let s = &f.spectrum;
    let sh = s.shape();
    let (tag, width, beta) = match s.kernel() {
        Kernel::ExpSemicircle { width, beta } => (3, width as u32, beta),
        _ => unreachable!(),
    };
    let forged = Forge {
        key: f.key,
        scalar: 4,
        dims: s.dims().map(|n| n as u64),
        spacing: s.spacing(),
        shift: s.center_shift(),
        sigma: s.sigma(),
        kernel: (tag, width, beta),
        grid: sh.grid.map(|n| n as u64),
        band: sh.band.map(|n| n as u64),
        halo: sh.halo as u64,
        terms: s.terms().iter().map(|t| (t.background, t.scale)).collect(),
        data_len: s.data().len() as u64,
    }
    .bytes();
    assert_eq!(&f.bytes[..forged.len()], &forged[..]);
    let data_end = forged.len() + as_bytes(s).len();
    assert_eq!(&f.bytes[forged.len()..data_end], as_bytes(s));
    let sum = xxhash_rust::xxh3::xxh3_128(&f.bytes[..data_end]).to_le_bytes();
    assert_eq!(&f.bytes[data_end..], &sum);
}

/// A consistent header for a 10000^3 volume (about 2.6e12 values, 21 TB
/// of f32 spectrum) in a file of a few hundred bytes: refused as truncated
/// without allocating (allocating that would abort the test process).
/// Bound: within 1 s.
#[test]
fn huge_claim_in_tiny_file_is_refused_without_allocating() {
    let dir = tmpdir("huge");
    let cache = SpectralCache::new(&dir, u64::MAX);
    let key = CacheKey([7; 16]);
    let dims = [10_000usize; 3];
    let k = Kernel::Trilinear;
    let shape = SpectrumShape::new(dims, SIGMA, k.width(), 1);
    let claim = Forge {
        key,
        scalar: 4,
        dims: dims.map(|n| n as u64),
        spacing: [1.0; 3],
        shift: [0.5; 3],
        sigma: SIGMA,
        kernel: (1, 2, 0.0),
        grid: shape.grid.map(|n| n as u64),
        band: shape.band.map(|n| n as u64),
        halo: shape.halo as u64,
        terms: vec![(0.0, 1.0)],
        data_len: shape.len(),
    };
    let forged = claim.bytes();
    let mut file = forged.clone();
    file.extend_from_slice(&[0u8; 64]);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(cache.path(key), &file).unwrap();
    let expect = Expected {
        dims,
        spacing: [1.0; 3],
        kernel: k,
        sigma: SIGMA,
        terms: 1,
        band: [usize::MAX; 3],
    };
    let t = Instant::now();
    let reason = invalid_reason(cache.load::<f32>(key, &expect), &cache.path(key));
    assert!(t.elapsed() < Duration::from_secs(1));
    assert!(reason.contains("truncated"), "{reason}");

    // The same claim when the caller expects a small volume: stale, and
    // a header whose data length disagrees with its own shape: inconsistent.
    let small = Expected { dims: [8; 3], ..expect };
    let reason = invalid_reason(cache.load::<f32>(key, &small), &cache.path(key));
    assert!(reason.starts_with("stale"), "{reason}");
    let lying = Forge {
        data_len: 1 << 62,
        ..claim
    }
    .bytes();
    let mut file = lying;
    file.extend_from_slice(&[0u8; 64]);
    std::fs::write(cache.path(key), &file).unwrap();
    let reason = invalid_reason(cache.load::<f32>(key, &expect), &cache.path(key));
    assert!(reason.starts_with("inconsistent"), "{reason}");
}

/// Files with a valid checksum and header check whose parts still do not
/// make a spectrum: refused by `from_parts`.
#[test]
fn sealed_but_inconsistent_parts_are_refused() {
    let f = fixture("parts");
    let s = &f.spectrum;
    // Term 0's scale (header offset 188, after its background at 180) set
    // to -1, then every checksum recomputed.
    let scale_at = 16 + 180 + 8;
    let mut b = f.bytes.clone();
    b[scale_at..scale_at + 8].copy_from_slice(&(-1.0f64).to_le_bytes());
    reseal(&mut b, s.terms().len());
    let reason = invalid_reason(f.load_bytes(&b), &f.path);
    assert!(
        reason.starts_with("inconsistent") && reason.contains("scale"),
        "{reason}"
    );
    // Centre shift of axis 0 (even axis: must be 0.5) set to 0.
    let mut b = f.bytes.clone();
    b[16 + 68..16 + 76].copy_from_slice(&0.0f64.to_le_bytes());
    reseal(&mut b, s.terms().len());
    let reason = invalid_reason(f.load_bytes(&b), &f.path);
    assert!(
        reason.starts_with("inconsistent") && reason.contains("centre shift"),
        "{reason}"
    );
}

/// Recomputes the header check and the trailing checksum of an entry.
fn reseal(b: &mut [u8], terms: usize) {
    let h = 16 + 188 + 16 * terms;
    let check = xxhash_rust::xxh3::xxh3_64(&b[..h]).to_le_bytes();
    b[h..h + 8].copy_from_slice(&check);
    let n = b.len();
    let sum = xxhash_rust::xxh3::xxh3_128(&b[..n - 16]).to_le_bytes();
    b[n - 16..].copy_from_slice(&sum);
}

#[test]
fn from_parts_checks_every_part() {
    let v = volume(12);
    let s = spectrum::<f32>(&v);
    let good = || SpectrumParts {
        dims: s.dims(),
        spacing: s.spacing(),
        center_shift: s.center_shift(),
        kernel: s.kernel(),
        sigma: s.sigma(),
        band: s.shape().band,
        terms: s.terms().to_vec(),
        data: s.data().to_vec(),
    };
    let rebuilt = SpectralVolume::from_parts(good()).unwrap();
    assert_same(&s, rebuilt);
    let mut short = good();
    short.data.pop();
    let bad = [
        short,
        SpectrumParts { sigma: 4.5, ..good() },
        SpectrumParts {
            sigma: f64::NAN,
            ..good()
        },
        SpectrumParts {
            kernel: Kernel::ExpSemicircle { width: 17, beta: 9.0 },
            ..good()
        },
        SpectrumParts {
            kernel: Kernel::ExpSemicircle {
                width: 4,
                beta: f64::INFINITY,
            },
            ..good()
        },
        // A kernel whose halo changes the shape (a same-shaped kernel cannot
        // be told from the parts; the cache's header and key catch that).
        SpectrumParts {
            kernel: Kernel::exp_semicircle(16, 2.0),
            ..good()
        },
        SpectrumParts {
            spacing: [1.0, 0.0, 1.0],
            ..good()
        },
        SpectrumParts {
            dims: [12, 13, 0],
            ..good()
        },
        SpectrumParts {
            dims: [usize::MAX - 1, 13, 11],
            ..good()
        },
        SpectrumParts {
            center_shift: [0.0; 3],
            ..good()
        },
        SpectrumParts {
            terms: vec![],
            ..good()
        },
        SpectrumParts {
            terms: vec![
                TermSpectrum {
                    background: f64::NAN,
                    scale: 1.0,
                };
                2
            ],
            ..good()
        },
        SpectrumParts {
            terms: vec![
                TermSpectrum {
                    background: 0.0,
                    scale: 0.0,
                };
                2
            ],
            ..good()
        },
        SpectrumParts {
            band: [3, 3, 3],
            ..good()
        },
    ];
    for (i, parts) in bad.into_iter().enumerate() {
        match SpectralVolume::from_parts(parts) {
            Ok(_) => panic!("case {i} must be refused"),
            Err(e) => println!("case {i}: {e}"),
        }
    }
}

#[test]
fn remove_deletes_the_entry() {
    let f = fixture("remove");
    assert!(f.cache.remove(f.key).unwrap());
    assert!(!f.path.exists());
    assert!(!f.cache.remove(f.key).unwrap());
    assert!(f.cache.load::<f32>(f.key, &f.expect).unwrap().is_none());
}

/// Names in `dir` that are not entries (temporary files and the rest).
fn non_entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.ends_with(".fvrspec"))
        .collect()
}

/// A cache directory that is a file (works as root too): an Io error
/// naming the directory.
#[test]
fn uncreatable_directory_is_an_io_error_naming_it() {
    let base = tmpdir("not-a-dir");
    let file = base.join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let dir = file.join("cache");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let v = volume(12);
    let s = spectrum::<f32>(&v);
    let e = cache.store(CacheKey::of(&v, "p"), &s).unwrap_err();
    println!("{e}");
    assert!(matches!(&e, CacheError::Io { path, .. } if path == &dir), "{e}");
    assert!(e.to_string().contains(&dir.display().to_string()), "{e}");
    assert_eq!(non_entries(&base), vec!["plain-file".to_string()]);
}

/// A read-only cache directory: an Io error naming it, and no temporary
/// file left. Skipped when permissions are not enforced (running as root,
/// which ignores them: the probe below creates a file despite the mode).
#[cfg(unix)]
#[test]
fn read_only_directory_is_an_io_error_and_leaves_nothing() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tmpdir("read-only");
    let set = |mode| std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(mode)).unwrap();
    set(0o555);
    let probe = dir.join("probe");
    if std::fs::write(&probe, b"x").is_ok() {
        let _ = std::fs::remove_file(&probe);
        set(0o755);
        println!("skipped: permissions are not enforced for this user (root?)");
        return;
    }
    let cache = SpectralCache::new(&dir, 1 << 30);
    let v = volume(12);
    let s = spectrum::<f32>(&v);
    let r = cache.store(CacheKey::of(&v, "p"), &s);
    let listing = std::fs::read_dir(&dir).unwrap().count();
    set(0o755);
    let e = r.unwrap_err();
    println!("{e}");
    assert!(matches!(e, CacheError::Io { .. }), "{e}");
    assert!(e.to_string().contains(&dir.display().to_string()), "{e}");
    assert_eq!(listing, 0, "a temporary file was left behind");
}

fn set_mtime(path: &Path, ago: Duration) {
    let f = std::fs::File::options().write(true).open(path).unwrap();
    f.set_modified(SystemTime::now() - ago).unwrap();
}

/// Bound: the total of entries never exceeds `max_bytes` (2.5 entries)
/// after a store; the least recently used (by mtime, refreshed by a load)
/// goes first, the newest stays.
#[test]
fn eviction_keeps_the_total_under_the_limit_and_the_newest() {
    let dir = tmpdir("evict");
    let v = volume(12);
    let s = spectrum::<f32>(&v);
    let size = SpectralCache::entry_bytes(&s);
    let max = size * 5 / 2;
    let cache = SpectralCache::new(&dir, max);
    let expect = Expected::of(&s);
    let key = |name: &str| CacheKey::of(&v, name);
    let total = || -> u64 {
        std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap())
            .filter(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.ends_with(".fvrspec") && n != "notes.fvrspec"
            })
            .map(|e| e.metadata().unwrap().len())
            .sum()
    };
    // Leftovers: a stale temp file (2 h old), a fresh one (a store in
    // progress), and a file that is not the cache's.
    let stale_temp = dir.join(format!(".{}.fvrspec.tmp-1-0", key("crashed").hex()));
    let fresh_temp = dir.join(format!(".{}.fvrspec.tmp-1-1", key("running").hex()));
    let foreign = dir.join("notes.fvrspec");
    for p in [&stale_temp, &fresh_temp, &foreign] {
        std::fs::write(p, vec![0u8; size as usize]).unwrap();
    }
    set_mtime(&stale_temp, Duration::from_secs(7200));
    set_mtime(&foreign, Duration::from_secs(9000));

    for (i, name) in ["a", "b"].iter().enumerate() {
        let Stored::Written {
            evicted, removed_temps, ..
        } = cache.store(key(name), &s).unwrap()
        else {
            panic!()
        };
        assert!(evicted.is_empty());
        assert_eq!(removed_temps.len(), usize::from(i == 0));
    }
    assert!(!stale_temp.exists() && fresh_temp.exists() && foreign.exists());
    set_mtime(&cache.path(key("a")), Duration::from_secs(300));
    set_mtime(&cache.path(key("b")), Duration::from_secs(200));
    let Stored::Written { evicted, .. } = cache.store(key("c"), &s).unwrap() else {
        panic!()
    };
    assert_eq!(
        evicted.iter().map(|e| e.path.clone()).collect::<Vec<_>>(),
        vec![cache.path(key("a"))]
    );
    assert_eq!(evicted[0].bytes, size);
    assert!(total() <= max, "{} > {max}", total());

    // Use b: it becomes the most recent, so c (older) goes next.
    set_mtime(&cache.path(key("c")), Duration::from_secs(100));
    assert!(cache.load::<f32>(key("b"), &expect).unwrap().is_some());
    let Stored::Written { evicted, .. } = cache.store(key("d"), &s).unwrap() else {
        panic!()
    };
    assert_eq!(
        evicted.iter().map(|e| e.path.clone()).collect::<Vec<_>>(),
        vec![cache.path(key("c"))]
    );
    assert!(total() <= max, "{} > {max}", total());
    for (name, present) in [("a", false), ("b", true), ("c", false), ("d", true)] {
        assert_eq!(cache.path(key(name)).exists(), present, "entry {name}");
    }
    assert!(foreign.exists(), "a file that is not an entry was touched");

    // An entry larger than the whole cache is skipped, and evicts nothing.
    let tiny = SpectralCache::new(&dir, size - 1);
    assert_eq!(
        tiny.store(key("e"), &s).unwrap(),
        Stored::Skipped {
            bytes: size,
            max_bytes: size - 1
        }
    );
    assert!(!tiny.path(key("e")).exists());
    assert!(cache.path(key("b")).exists() && cache.path(key("d")).exists());
    // A limit of exactly one entry keeps only the one just written.
    let one = SpectralCache::new(&dir, size);
    let Stored::Written { evicted, .. } = one.store(key("f"), &s).unwrap() else {
        panic!()
    };
    assert_eq!(evicted.len(), 2);
    assert_eq!(total(), size);
}

/// Two threads storing the same key, several times each, leave one valid
/// entry and no temporary file.
#[test]
fn concurrent_stores_of_one_key_leave_one_valid_entry() {
    let dir = tmpdir("concurrent");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let v = volume(16);
    let s = spectrum::<f32>(&v);
    let key = CacheKey::of(&v, "p");
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                for _ in 0..5 {
                    assert!(matches!(cache.store(key, &s).unwrap(), Stored::Written { .. }));
                }
            });
        }
    });
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec![format!("{}.fvrspec", key.hex())]);
    let loaded = cache.load::<f32>(key, &Expected::of(&s)).unwrap().unwrap();
    assert_eq!(as_bytes(&loaded), as_bytes(&s));
}

/// A small valid entry (8^3, one term, trilinear, f32) and its cache.
fn small_entry(dir: &Path) -> (SpectralCache, CacheKey, Expected, Vec<u8>) {
    let cache = SpectralCache::new(dir, 1 << 30);
    let v = phantom::build(PhantomKind::Blobs, [8, 8, 8], [1.0; 3]).1;
    let s = SpectralVolume::<f32>::build(&[&v], Kernel::Trilinear, 2.0, |_| {}).unwrap();
    let key = CacheKey::of(&v, "prop");
    cache.store(key, &s).unwrap();
    let bytes = std::fs::read(cache.path(key)).unwrap();
    (cache, key, Expected::of(&s), bytes)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Any bytes at all: an error, never a panic and never a spectrum.
    #[test]
    fn random_bytes_are_never_a_spectrum(body in proptest::collection::vec(any::<u8>(), 0..600), magic in any::<bool>()) {
        let dir = tmpdir("prop-bytes");
        let (cache, key, expect, _) = small_entry(&dir);
        let mut bytes = if magic { MAGIC.to_vec() } else { Vec::new() };
        bytes.extend(body);
        std::fs::write(cache.path(key), &bytes).unwrap();
        prop_assert!(cache.load::<f32>(key, &expect).is_err());
    }

    /// Random damage to a valid entry: loads only if the bytes are unchanged.
    #[test]
    fn mutated_entries_load_only_when_intact(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        tail in proptest::collection::vec(any::<u8>(), 0..3),
    ) {
        let dir = tmpdir("prop-mutate");
        let (cache, key, expect, valid) = small_entry(&dir);
        let mut bytes = valid.clone();
        for (at, x) in &edits {
            let i = at.index(bytes.len());
            bytes[i] ^= x;
        }
        if let Some(c) = cut {
            bytes.truncate(c.index(bytes.len()));
        }
        bytes.extend(&tail);
        std::fs::write(cache.path(key), &bytes).unwrap();
        match cache.load::<f32>(key, &expect) {
            Ok(Some(_)) => prop_assert!(bytes == valid, "a damaged entry loaded"),
            Ok(None) => prop_assert!(false, "the entry exists"),
            Err(e) => prop_assert!(bytes != valid, "the intact entry failed: {e}"),
        }
    }
}

/// Store and load throughput of a 256^3 trilinear f32 spectrum (about
/// 570 MB, zero data through `from_parts`). Ignored by default: it writes
/// that much to the temp dir. Bound: loading from the page cache at over
/// 300 MB/s (a plain copy plus hashing runs at several GB/s).
#[test]
#[ignore]
fn load_throughput_of_a_large_entry() {
    let dims = [256usize; 3];
    let shape = SpectrumShape::new(dims, 2.0, 2, 1);
    let s = SpectralVolume::<f32>::from_parts(SpectrumParts {
        dims,
        spacing: [1.0; 3],
        center_shift: [0.5; 3],
        kernel: Kernel::Trilinear,
        sigma: 2.0,
        band: [usize::MAX; 3],
        terms: vec![TermSpectrum {
            background: 0.0,
            scale: 1.0,
        }],
        data: bytemuck::zeroed_vec(shape.len() as usize),
    })
    .unwrap();
    let dir = tmpdir("throughput");
    let cache = SpectralCache::new(&dir, u64::MAX);
    let key = CacheKey([1; 16]);
    let t = Instant::now();
    cache.store(key, &s).unwrap();
    let store = t.elapsed();
    let mb = SpectralCache::entry_bytes(&s) as f64 / 1e6;
    let expect = Expected::of(&s);
    let _ = cache.load::<f32>(key, &expect).unwrap().unwrap(); // warm the page cache
    let t = Instant::now();
    let loaded = cache.load::<f32>(key, &expect).unwrap().unwrap();
    let load = t.elapsed();
    println!(
        "{mb:.0} MB: store {store:?} ({:.0} MB/s, not synced), load {load:?} ({:.0} MB/s)",
        mb / store.as_secs_f64(),
        mb / load.as_secs_f64()
    );
    assert_eq!(loaded.data().len(), s.data().len());
    assert!(mb / load.as_secs_f64() > 300.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn lookup_removes_an_invalid_entry_and_then_misses() {
    let f = fixture("lookup");
    assert!(matches!(f.cache.lookup::<f32>(f.key, &f.expect), Lookup::Hit(_)));
    let mut b = f.bytes.clone();
    let mid = b.len() / 2;
    b[mid] ^= 1;
    std::fs::write(&f.path, &b).unwrap();
    match f.cache.lookup::<f32>(f.key, &f.expect) {
        Lookup::Invalid {
            path,
            reason,
            not_removed,
        } => {
            assert_eq!(path, f.path);
            assert!(reason.contains("corrupt"), "{reason}");
            assert!(not_removed.is_none(), "{not_removed:?}");
        }
        other => panic!("a corrupt entry must be invalid: {other:?}"),
    }
    assert!(!f.path.exists(), "the invalid entry is removed");
    assert!(matches!(f.cache.lookup::<f32>(f.key, &f.expect), Lookup::Miss));
    // Rebuilt and stored again, it hits.
    f.cache.store(f.key, &f.spectrum).unwrap();
    assert!(matches!(f.cache.lookup::<f32>(f.key, &f.expect), Lookup::Hit(_)));
}

/// The listing of `cache`, as (file name, state) pairs in listing order.
fn listed(cache: &SpectralCache) -> Vec<(String, EntryState)> {
    cache
        .entries()
        .unwrap()
        .into_iter()
        .map(|e| (e.path.file_name().unwrap().to_string_lossy().into_owned(), e.state))
        .collect()
}

/// A directory that does not exist holds nothing (and clears to nothing);
/// an empty one lists nothing; one that is a file is an Io error naming it.
#[test]
fn listing_and_clearing_an_empty_or_missing_directory() {
    let base = tmpdir("list-empty");
    let missing = SpectralCache::new(base.join("not-yet"), 1 << 30);
    assert!(missing.entries().unwrap().is_empty());
    let cleared = missing.clear().unwrap();
    assert_eq!((cleared.entries(), cleared.bytes()), (0, 0));
    assert!(!base.join("not-yet").exists(), "clear must not create the directory");
    let empty = SpectralCache::new(&base, 1 << 30);
    assert!(empty.entries().unwrap().is_empty());
    let file = base.join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    for e in [
        SpectralCache::new(&file, 1 << 30).entries().unwrap_err(),
        SpectralCache::new(&file, 1 << 30).clear().unwrap_err(),
    ] {
        println!("{e}");
        assert!(matches!(&e, CacheError::Io { path, .. } if path == &file), "{e}");
    }
    assert!(file.exists());
}

/// Each valid entry is listed with what its header holds (read without the
/// data), most recently used first.
#[test]
fn entries_list_what_each_header_holds_most_recent_first() {
    let dir = tmpdir("list-valid");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let v = volume(12);
    let two = spectrum::<f32>(&v);
    let one = SpectralVolume::<f64>::build(&[&v], Kernel::Trilinear, 1.5, |_| {}).unwrap();
    let band = [4, 5, 3];
    let cropped = SpectralVolume::<f32>::build_band(&[&v as &dyn PlaneSource], kernel(), SIGMA, band, |_| {}).unwrap();
    let seven = SpectralVolume::<f32>::build(&[&v; 7], Kernel::KeysCubic, SIGMA, |_| {}).unwrap();
    let keys = ["two", "one", "cropped", "seven"].map(|p| CacheKey::of(&v, p));
    cache.store(keys[0], &two).unwrap();
    cache.store(keys[1], &one).unwrap();
    cache.store(keys[2], &cropped).unwrap();
    cache.store(keys[3], &seven).unwrap();
    // Recency: seven (oldest) .. two (newest); a load refreshes one.
    for (i, k) in keys.iter().enumerate() {
        set_mtime(&cache.path(*k), Duration::from_secs(100 * (i as u64 + 1)));
    }
    assert!(cache.load::<f64>(keys[1], &Expected::of(&one)).unwrap().is_some());

    let list = cache.entries().unwrap();
    let order: Vec<PathBuf> = list.iter().map(|e| e.path.clone()).collect();
    assert_eq!(order, [1, 0, 2, 3].map(|i| cache.path(keys[i])).to_vec());
    let header = |i: usize| -> EntryHeader {
        let e = list.iter().find(|e| e.path == cache.path(keys[i])).unwrap();
        assert_eq!(e.bytes, std::fs::metadata(&e.path).unwrap().len());
        assert!(e.last_used.is_some());
        match &e.state {
            EntryState::Valid(h) => h.clone(),
            other => panic!("entry {i}: {other:?}"),
        }
    };
    let check = |i: usize, h: &EntryHeader, s_dims: [usize; 3], bytes: u64, entry: u64, shape: SpectrumShape| {
        assert_eq!(h.key, keys[i]);
        assert_eq!(h.dims, s_dims.map(|n| n as u64));
        assert_eq!(h.spacing, v.spacing());
        assert_eq!(h.terms, shape.terms);
        assert_eq!(h.band, shape.band.map(|n| n as u64));
        assert_eq!(h.grid, shape.grid.map(|n| n as u64));
        assert_eq!(h.data_bytes, bytes);
        assert_eq!(
            list.iter().find(|e| e.path == cache.path(keys[i])).unwrap().bytes,
            entry
        );
    };

    let h = header(0);
    check(
        0,
        &h,
        two.dims(),
        two.bytes(),
        SpectralCache::entry_bytes(&two),
        *two.shape(),
    );
    assert_eq!((h.precision, h.kernel, h.sigma), (Precision::F32, kernel(), SIGMA));
    assert!(!h.is_cropped());
    let d = h.describe();
    println!("{d}");
    assert_eq!(
        d,
        "hemispherical, gchs baked for its lights or diffuse baked for its lights, 2 terms of 12x13x11, es4 sigma 2, f32, whole band"
    );

    let h = header(1);
    check(
        1,
        &h,
        one.dims(),
        one.bytes(),
        SpectralCache::entry_bytes(&one),
        *one.shape(),
    );
    assert_eq!(
        (h.precision, h.kernel, h.sigma),
        (Precision::F64, Kernel::Trilinear, 1.5)
    );
    assert_eq!(
        h.describe(),
        "none (unshaded), 1 term of 12x13x11, trilinear sigma 1.5, f64, whole band"
    );

    let h = header(2);
    check(
        2,
        &h,
        cropped.dims(),
        cropped.bytes(),
        SpectralCache::entry_bytes(&cropped),
        *cropped.shape(),
    );
    assert!(h.is_cropped());
    assert_eq!(h.band, [4, 5, 3]);
    assert!(h.describe().ends_with("f32, band 4x5x3"), "{}", h.describe());

    let h = header(3);
    check(
        3,
        &h,
        seven.dims(),
        seven.bytes(),
        SpectralCache::entry_bytes(&seven),
        *seven.shape(),
    );
    assert_eq!(h.shading(), vec!["sh order 2".to_string()]);
    assert!(
        h.describe()
            .starts_with("sh order 2, 7 terms of 12x13x11, cubic sigma 2"),
        "{}",
        h.describe()
    );
}

/// The shading a term count stands for, against every model's term set.
#[test]
fn the_term_count_names_the_shading_models_it_can_be() {
    let v = volume(12);
    let s = spectrum::<f32>(&v);
    let dir = tmpdir("list-shading");
    let cache = SpectralCache::new(&dir, 1 << 30);
    let key = CacheKey::of(&v, "p");
    cache.store(key, &s).unwrap();
    let EntryState::Valid(base) = cache.entries().unwrap().remove(0).state else {
        panic!("valid")
    };
    let with = |terms: usize| EntryHeader { terms, ..base.clone() }.shading();
    assert_eq!(with(1), ["none (unshaded)"]);
    assert_eq!(
        with(2),
        [
            "hemispherical",
            "gchs baked for its lights",
            "diffuse baked for its lights"
        ]
    );
    assert_eq!(with(7), ["sh order 2"]);
    assert_eq!(with(16), ["sh order 4"]);
    assert_eq!(with(14), ["gchs relightable"]);
    // A noise floor adds the floored gradient's three components.
    assert_eq!(with(5), ["hemispherical with a noise floor"]);
    assert_eq!(with(10), ["sh order 2 with a noise floor"]);
    assert_eq!(with(19), ["sh order 4 with a noise floor"]);
    assert_eq!(with(17), ["gchs relightable with a noise floor"]);
    assert!(with(6).is_empty());
    // The former relightable GCHS (18, 21 with a floor) is no model's now.
    assert!(with(18).is_empty() && with(21).is_empty());
    assert!(EntryHeader { terms: 6, ..base }
        .describe()
        .starts_with("unknown shading, 6 terms"));
}

/// Damaged, renamed, stale and unreadable entries are listed with why (the
/// words a load would use); temporary files are listed as such; files that
/// are not the cache's (other names, folders, links) are not listed.
#[test]
fn unusable_entries_are_listed_with_why_and_foreign_files_are_not() {
    let f = fixture("list-invalid");
    let dir = f.cache.dir().to_path_buf();
    let name = |i: u8| format!("{}.fvrspec", CacheKey([i; 16]).hex());
    let hlen = u32::from_le_bytes(f.bytes[12..16].try_into().unwrap()) as usize;
    let mut damaged: Vec<(String, Vec<u8>, &str)> = Vec::new();
    damaged.push((name(1), f.bytes.clone(), "key mismatch"));
    damaged.push((name(2), Vec::new(), "truncated"));
    damaged.push((name(3), b"not a spectrum at all".to_vec(), "bad magic"));
    let mut v = f.bytes.clone();
    v[8] = v[8].wrapping_add(1);
    damaged.push((name(4), v, "stale: written by format"));
    let mut h = f.bytes.clone();
    h[40] ^= 1;
    damaged.push((name(5), h, "corrupt: the header checksum"));
    for (n, bytes, _) in &damaged {
        std::fs::write(dir.join(n), bytes).unwrap();
    }
    // Its own entry cut short, and with a flipped data byte: the listing
    // reads headers only, so the second still lists as valid (a load refuses it).
    let key6 = CacheKey::of(&volume(24), "cut");
    let key7 = CacheKey::of(&volume(24), "flipped");
    f.cache.store(key6, &f.spectrum).unwrap();
    f.cache.store(key7, &f.spectrum).unwrap();
    let own = std::fs::read(f.cache.path(key6)).unwrap();
    std::fs::write(f.cache.path(key6), &own[..own.len() - 100]).unwrap();
    let mut flipped = std::fs::read(f.cache.path(key7)).unwrap();
    let at = 16 + hlen + 8 + 10;
    flipped[at] ^= 1;
    std::fs::write(f.cache.path(key7), &flipped).unwrap();
    // A temporary file, and what is not the cache's.
    let temp = format!(".{}.tmp-1-0", name(9));
    std::fs::write(dir.join(&temp), b"partial").unwrap();
    std::fs::write(dir.join("notes.txt"), b"mine").unwrap();
    std::fs::write(dir.join("notes.fvrspec"), b"mine").unwrap();
    std::fs::create_dir(dir.join(name(10))).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(dir.join("notes.txt"), dir.join(name(11))).unwrap();

    let list = listed(&f.cache);
    println!("{list:#?}");
    let state = |n: &str| {
        list.iter()
            .find(|(m, _)| m == n)
            .map(|(_, s)| s.clone())
            .unwrap_or_else(|| panic!("{n} not listed"))
    };
    assert!(matches!(
        state(&format!("{}.fvrspec", f.key.hex())),
        EntryState::Valid(_)
    ));
    for (n, _, why) in &damaged {
        match state(n) {
            EntryState::Invalid { reason } => assert!(reason.contains(why), "{n}: {reason}"),
            other => panic!("{n}: {other:?}"),
        }
    }
    match state(&format!("{}.fvrspec", key6.hex())) {
        EntryState::Invalid { reason } => assert!(reason.starts_with("truncated"), "{reason}"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        state(&format!("{}.fvrspec", key7.hex())),
        EntryState::Valid(_)
    ));
    assert!(f.cache.load::<f32>(key7, &f.expect).is_err());
    assert_eq!(state(&temp), EntryState::Temporary);
    assert_eq!(
        list.len(),
        1 + damaged.len() + 2 + 1,
        "only the cache's files are listed"
    );

    // An entry that cannot be read (skipped where permissions are not enforced).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let p = f.cache.path(f.key);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o000)).unwrap();
        let readable = std::fs::File::open(&p).is_ok();
        let s = state_of(&f.cache, &p);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        if readable {
            println!("skipped the unreadable case: permissions are not enforced for this user (root?)");
        } else {
            match s {
                EntryState::Unreadable { reason } => assert!(reason.contains("cannot open"), "{reason}"),
                other => panic!("{other:?}"),
            }
        }
    }
}

fn state_of(cache: &SpectralCache, path: &Path) -> EntryState {
    cache
        .entries()
        .unwrap()
        .into_iter()
        .find(|e| e.path == path)
        .unwrap()
        .state
}

/// `clear` removes every entry, valid or not, and stale temporary files,
/// reports how many and how many bytes, and leaves a store in progress and
/// every file that is not the cache's.
#[test]
fn clear_removes_every_entry_and_nothing_else() {
    let f = fixture("clear");
    let dir = f.cache.dir().to_path_buf();
    let v = volume(12);
    let small = spectrum::<f32>(&v);
    let other = CacheKey::of(&v, "other");
    f.cache.store(other, &small).unwrap();
    let bad = dir.join(format!("{}.fvrspec", CacheKey([7; 16]).hex()));
    std::fs::write(&bad, b"junk").unwrap();
    let stale_temp = dir.join(format!(".{}.fvrspec.tmp-1-0", CacheKey([8; 16]).hex()));
    let fresh_temp = dir.join(format!(".{}.fvrspec.tmp-1-1", CacheKey([9; 16]).hex()));
    std::fs::write(&stale_temp, vec![0u8; 1000]).unwrap();
    std::fs::write(&fresh_temp, vec![0u8; 500]).unwrap();
    set_mtime(&stale_temp, Duration::from_secs(7200));
    let outside = tmpdir("clear-outside").join("precious");
    std::fs::write(&outside, b"keep").unwrap();
    let foreign = ["notes.txt", "notes.fvrspec", "README"];
    for n in foreign {
        std::fs::write(dir.join(n), b"mine").unwrap();
    }
    let sub = dir.join(format!("{}.fvrspec", CacheKey([10; 16]).hex()));
    std::fs::create_dir(&sub).unwrap();
    std::fs::write(sub.join("inside"), b"mine").unwrap();
    #[cfg(unix)]
    let link = {
        let l = dir.join(format!("{}.fvrspec", CacheKey([11; 16]).hex()));
        std::os::unix::fs::symlink(&outside, &l).unwrap();
        l
    };
    let entry_bytes = f.bytes.len() as u64 + SpectralCache::entry_bytes(&small) + 4;

    let c = f.cache.clear().unwrap();
    println!("{c:?}");
    assert!(c.failed.is_empty(), "{:?}", c.failed);
    assert_eq!(c.entries(), 3);
    let mut removed: Vec<PathBuf> = c.removed.iter().map(|e| e.path.clone()).collect();
    removed.sort();
    let mut want = vec![f.path.clone(), f.cache.path(other), bad.clone()];
    want.sort();
    assert_eq!(removed, want);
    assert_eq!(
        c.removed_temps.iter().map(|e| &e.path).collect::<Vec<_>>(),
        [&stale_temp]
    );
    assert_eq!(c.kept_temps, std::slice::from_ref(&fresh_temp));
    assert_eq!(c.bytes(), entry_bytes + 1000);
    for n in foreign {
        assert_eq!(std::fs::read(dir.join(n)).unwrap(), b"mine", "{n}");
    }
    assert!(sub.join("inside").exists() && fresh_temp.exists());
    #[cfg(unix)]
    assert!(std::fs::symlink_metadata(&link).is_ok(), "the link is not the cache's");
    assert_eq!(std::fs::read(&outside).unwrap(), b"keep");
    assert_eq!(listed(&f.cache).len(), 1, "only the store in progress is left");
    // Nothing left to clear; the cache works again.
    assert_eq!(f.cache.clear().unwrap().entries(), 0);
    f.cache.store(f.key, &f.spectrum).unwrap();
    assert!(f.cache.load::<f32>(f.key, &f.expect).unwrap().is_some());
}

/// The default bound keeps the default render's entry (the bundled head,
/// SH order 2, the default plan) and room beside it for the head
/// hemispherically shaded.
#[test]
fn the_default_bound_keeps_the_default_render_and_another() {
    use fvr_core::plan::{PlanRequest, RenderPlan};
    use fvr_core::shading::{Light, Scene, TermSet};
    let dims = fvr_core::defaults::bundled_volume_info(&Default::default())
        .unwrap()
        .dims;
    let entry = |scene: Scene| {
        let terms = TermSet::plan(&scene.light(Light::towards(0.0, 0.0, 1.0)), false)
            .unwrap()
            .terms()
            .len();
        let req = PlanRequest {
            depth_cue: 0.25,
            ..PlanRequest::default()
        };
        let plan = RenderPlan::choose(dims, terms, &req).unwrap();
        plan.spectrum_bytes() + 4096
    };
    let sh = entry(Scene::sh(2));
    let hemi = entry(Scene::shaded(fvr_core::shading::ShadingModel::Hemispherical));
    println!(
        "head entries: sh order 2 {} MiB, hemispherical {} MiB, bound {} MiB",
        sh >> 20,
        hemi >> 20,
        DEFAULT_MAX_BYTES >> 20
    );
    assert!(sh + hemi <= DEFAULT_MAX_BYTES);
}
