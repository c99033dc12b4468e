//! Reading volumes (NIfTI-1, NRRD, DICOM series, `.npy`, raw) and writing images (PNG, EXR, `.npy`).
//!
//! Loaders treat every file as hostile: sizes are checked against the file
//! (or the decompressed stream) and against [`LoadOptions::max_voxels`]
//! before anything big is allocated, arithmetic is overflow-checked, and every
//! error names the file and what is wrong with it.
//!
//! Writers are atomic: the image goes to a temporary file beside the target,
//! which is synced and renamed over it, so a failed write never leaves a
//! partial file under the requested name.

mod dicom;
mod envmap;
mod nii;
mod npy;
mod nrrd;
mod raw;
mod save;

pub use envmap::{load_env_map, EnvMap, EnvMapError, MAX_ENV_PIXELS};
pub use save::{percentile_window, save_image, save_stack, BitDepth, ImageFormat, SaveError, SaveOptions, SavedImage};
/// Atomic file writing, shared with the spectral cache.
pub(crate) use save::{write_atomic_with, Durability};

use crate::volume::{Volume, VolumeError};
use ndarray::{Array3, ShapeBuilder};
use std::fmt;
use std::fs::File;
use std::io::{self, Read};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use thiserror::Error;

/// Default [`LoadOptions::max_voxels`]: 2^31 voxels (8 GiB of `f32`).
pub const DEFAULT_MAX_VOXELS: usize = 1 << 31;

/// Errors from [`load_volume`] and [`probe`]; each message starts with the file's path.
#[derive(Debug, Error)]
pub enum LoadError {
    /// The file could not be opened or read.
    #[error("{}: {op}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done ("cannot open", "reading voxel data", ...).
        op: String,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The format cannot be told from the file name.
    #[error("{}: unknown volume format: {hint}", .path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// What is accepted.
        hint: String,
    },
    /// The header (or the raw layout) is malformed or inconsistent.
    #[error("{}: {reason}", .path.display())]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The voxel data type is not one this loader converts.
    #[error("{}: unsupported data type {dtype} (supported: uint8, int8, uint16, int16, uint32, int32, uint64, int64, float32, float64)", .path.display())]
    UnsupportedType {
        /// The file.
        path: PathBuf,
        /// The type as the file names it.
        dtype: String,
    },
    /// The file (or decompressed stream) holds fewer or more bytes than the header says.
    #[error("{}: expected {expected} bytes for {what}, found {found}", .path.display())]
    SizeMismatch {
        /// The file.
        path: PathBuf,
        /// What the bytes were for.
        what: String,
        /// Bytes needed.
        expected: u64,
        /// Bytes present.
        found: u64,
    },
    /// The header asks for more voxels than the limit allows.
    #[error("{}: {what} = {} voxels is more than the limit of {limit} voxels (the file holds {})", .path.display(), voxels_text(*.voxels), human_bytes(*.file_size))]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The dimensions, e.g. `"100000x100000x100000"`.
        what: String,
        /// Voxels claimed; `u128::MAX` when even that overflows.
        voxels: u128,
        /// [`LoadOptions::max_voxels`].
        limit: usize,
        /// Size of the file in bytes.
        file_size: u64,
    },
    /// Memory for the volume could not be allocated.
    #[error("{}: cannot allocate {} for the volume", .path.display(), human_bytes(*.bytes))]
    Alloc {
        /// The file.
        path: PathBuf,
        /// Bytes requested.
        bytes: u64,
    },
    /// A voxel is NaN or infinite (after scaling).
    #[error("{}: voxel (i={i}, j={j}, k={k}) is {value}: the volume must hold finite values", .path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// x index.
        i: usize,
        /// y index.
        j: usize,
        /// z index.
        k: usize,
        /// The value.
        value: f32,
    },
    /// The voxel spacing (from the file or the options) is not positive and finite.
    #[error("{}: {reason}", .path.display())]
    BadSpacing {
        /// The file.
        path: PathBuf,
        /// Which spacing is wrong and how.
        reason: String,
    },
}

/// Voxel data types the loaders convert to `f32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DType {
    /// `uint8`.
    U8,
    /// `int8`.
    I8,
    /// `uint16`.
    U16,
    /// `int16`.
    I16,
    /// `uint32`.
    U32,
    /// `int32`.
    I32,
    /// `uint64` (values above 2^24 lose precision in `f32`).
    U64,
    /// `int64` (numpy's default integer type).
    I64,
    /// `float32`.
    F32,
    /// `float64`.
    F64,
}

impl DType {
    /// Every type, narrowest first.
    pub const ALL: [DType; 10] = [
        DType::U8,
        DType::I8,
        DType::U16,
        DType::I16,
        DType::U32,
        DType::I32,
        DType::U64,
        DType::I64,
        DType::F32,
        DType::F64,
    ];

    /// Bytes per sample.
    pub fn size(self) -> usize {
        match self {
            DType::U8 | DType::I8 => 1,
            DType::U16 | DType::I16 => 2,
            DType::U32 | DType::I32 | DType::F32 => 4,
            DType::U64 | DType::I64 | DType::F64 => 8,
        }
    }

    /// The numpy-style name, e.g. `"uint16"`.
    pub fn name(self) -> &'static str {
        match self {
            DType::U8 => "uint8",
            DType::I8 => "int8",
            DType::U16 => "uint16",
            DType::I16 => "int16",
            DType::U32 => "uint32",
            DType::I32 => "int32",
            DType::U64 => "uint64",
            DType::I64 => "int64",
            DType::F32 => "float32",
            DType::F64 => "float64",
        }
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A string that names no [`DType`] or [`Endian`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown {kind} {given:?}; expected one of {expected}")]
pub struct ParseError {
    kind: &'static str,
    given: String,
    expected: &'static str,
}

impl FromStr for DType {
    type Err = ParseError;
    /// Accepts short (`u16`) and numpy (`uint16`) names, case-insensitively;
    /// also `float` and `double`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.trim().to_ascii_lowercase().as_str() {
            "u8" | "uint8" => DType::U8,
            "i8" | "int8" => DType::I8,
            "u16" | "uint16" => DType::U16,
            "i16" | "int16" => DType::I16,
            "u32" | "uint32" => DType::U32,
            "i32" | "int32" => DType::I32,
            "u64" | "uint64" => DType::U64,
            "i64" | "int64" => DType::I64,
            "f32" | "float32" | "float" => DType::F32,
            "f64" | "float64" | "double" => DType::F64,
            _ => {
                return Err(ParseError {
                    kind: "data type",
                    given: s.to_string(),
                    expected: "u8, i8, u16, i16, u32, i32, u64, i64, f32, f64 (or uint8, int16, float32, ...)",
                })
            }
        })
    }
}

/// Byte order of multi-byte samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Endian {
    /// Least significant byte first (x86, ARM, and most files).
    #[default]
    Little,
    /// Most significant byte first.
    Big,
}

impl fmt::Display for Endian {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Endian::Little => "little-endian",
            Endian::Big => "big-endian",
        })
    }
}

impl FromStr for Endian {
    type Err = ParseError;
    /// Accepts `little`/`le`/`l` and `big`/`be`/`b`, case-insensitively.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "little" | "le" | "l" | "little-endian" => Ok(Endian::Little),
            "big" | "be" | "b" | "big-endian" => Ok(Endian::Big),
            _ => Err(ParseError {
                kind: "byte order",
                given: s.to_string(),
                expected: "little, le, big, be",
            }),
        }
    }
}

/// How to read a headerless raw file: the file must hold exactly
/// `nx * ny * nz` samples, x fastest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawLayout {
    /// `[nx, ny, nz]`.
    pub dims: [usize; 3],
    /// Sample type.
    pub dtype: DType,
    /// Byte order of the samples.
    pub endian: Endian,
}

/// Options for [`load_volume`] and [`probe`].
#[derive(Debug, Clone, PartialEq)]
pub struct LoadOptions {
    /// Voxel spacing `(sx, sy, sz)`; overrides the file's (and the default 1
    /// for formats without one).
    pub spacing: Option<[f64; 3]>,
    /// When set, the file is read as raw samples with this layout whatever
    /// its extension (the caller said what it holds).
    pub raw: Option<RawLayout>,
    /// Largest voxel count accepted, checked before allocating.
    pub max_voxels: usize,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            spacing: None,
            raw: None,
            max_voxels: DEFAULT_MAX_VOXELS,
        }
    }
}

/// File formats [`load_volume`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VolumeFormat {
    /// NIfTI-1 single file, uncompressed.
    Nifti,
    /// NIfTI-1 single file, gzip-compressed.
    NiftiGz,
    /// numpy `.npy`.
    Npy,
    /// NRRD, attached (`.nrrd`) or detached (`.nhdr`) data, raw or gzip.
    Nrrd,
    /// A folder of DICOM slices (one series).
    DicomSeries,
    /// Headerless samples described by a [`RawLayout`].
    Raw,
}

impl fmt::Display for VolumeFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            VolumeFormat::Nifti => "NIfTI-1",
            VolumeFormat::NiftiGz => "NIfTI-1 (gzip)",
            VolumeFormat::Npy => "npy",
            VolumeFormat::Nrrd => "NRRD",
            VolumeFormat::DicomSeries => "DICOM series",
            VolumeFormat::Raw => "raw",
        })
    }
}

/// What a file holds, from its header alone (see [`probe`]).
#[derive(Debug, Clone, PartialEq)]
pub struct VolumeInfo {
    /// The format, from the extension and (for NIfTI) the gzip magic bytes.
    pub format: VolumeFormat,
    /// `[nx, ny, nz]` of the volume that is loaded.
    pub dims: [usize; 3],
    /// Spacing that will be used (the override if one was given).
    pub spacing: [f64; 3],
    /// Sample type in the file.
    pub dtype: DType,
    /// Byte order of the samples in the file.
    pub endian: Endian,
    /// Size of the file on disk (compressed size for `.nii.gz`).
    pub file_size: u64,
    /// Offset of the first sample in the (decompressed) stream.
    pub data_offset: u64,
    /// `(slope, intercept)` applied to every sample, if any.
    pub scaling: Option<(f64, f64)>,
    /// Number of 3D volumes in the file; only the first is loaded.
    pub volumes: u64,
    /// Things the loader worked around, for the caller to show.
    pub warnings: Vec<String>,
}

impl VolumeInfo {
    /// Number of voxels in the loaded volume.
    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }
}

impl fmt::Display for VolumeInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [nx, ny, nz] = self.dims;
        let [sx, sy, sz] = self.spacing;
        write!(
            f,
            "{}: {nx}x{ny}x{nz} {} ({}), spacing {sx}x{sy}x{sz}, file {}",
            self.format,
            self.dtype,
            self.endian,
            human_bytes(self.file_size)
        )?;
        if let Some((s, i)) = self.scaling {
            write!(f, ", scaled by {s} + {i}")?;
        }
        if self.volumes > 1 {
            write!(f, ", {} volumes (first loaded)", self.volumes)?;
        }
        Ok(())
    }
}

/// Loads a volume; the format comes from the extension (`.nii`, `.nii.gz`,
/// `.nrrd`, `.nhdr`, `.npy`), a folder (a DICOM series), or
/// [`LoadOptions::raw`].
pub fn load_volume(path: &Path, opts: &LoadOptions) -> Result<Volume, LoadError> {
    load_volume_with_info(path, opts).map(|(v, _)| v)
}

/// Like [`load_volume`], also returning the header information and the
/// warnings (e.g. "4D file: first volume loaded") for the caller to show.
pub fn load_volume_with_info(path: &Path, opts: &LoadOptions) -> Result<(Volume, VolumeInfo), LoadError> {
    check_spacing_override(path, opts)?;
    let (info, values) = match detect_format(path, opts)? {
        Detected::Nifti => nii::load(path, opts)?,
        Detected::Npy => npy::load(path, opts)?,
        Detected::Nrrd => nrrd::load(path, opts)?,
        Detected::Dicom => dicom::load(path, opts)?,
        Detected::Raw(layout) => raw::load(path, opts, &layout)?,
    };
    to_volume(path, info, values)
}

/// Like [`load_volume_with_info`] for a NIfTI-1 file held in memory (the
/// bytes of a `.nii` or `.nii.gz`, told apart by the gzip magic bytes, as
/// for a file): `name` stands for its path in the messages, and its `.gz`
/// ending is checked against the bytes as a file name's is.
/// [`LoadOptions::raw`] does not apply to these bytes and is refused.
pub fn load_nifti_bytes_with_info(
    name: &Path,
    bytes: &[u8],
    opts: &LoadOptions,
) -> Result<(Volume, VolumeInfo), LoadError> {
    check_bytes_options(name, opts)?;
    let (info, values) = nii::load_bytes(name, bytes, opts)?;
    to_volume(name, info, values)
}

/// Like [`probe`] for a NIfTI-1 file held in memory (see
/// [`load_nifti_bytes_with_info`]): the header alone is read.
pub fn probe_nifti_bytes(name: &Path, bytes: &[u8], opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    check_bytes_options(name, opts)?;
    nii::probe_bytes(name, bytes, opts)
}

fn check_bytes_options(name: &Path, opts: &LoadOptions) -> Result<(), LoadError> {
    check_spacing_override(name, opts)?;
    if opts.raw.is_some() {
        return Err(LoadError::BadHeader {
            path: name.to_path_buf(),
            reason: "a raw layout was given for a NIfTI-1 volume, which describes itself".into(),
        });
    }
    Ok(())
}

/// The volume of the samples a loader read, checked to be finite.
fn to_volume(path: &Path, info: VolumeInfo, values: Samples) -> Result<(Volume, VolumeInfo), LoadError> {
    let volume = match values {
        Samples::C(v) => Volume::from_vec(info.dims, info.spacing, v),
        Samples::Fortran(v) => {
            // Fortran order of shape (nz, ny, nx): k fastest in memory.
            let [nx, ny, nz] = info.dims;
            let arr = Array3::from_shape_vec((nz, ny, nx).f(), v).map_err(|e| LoadError::BadHeader {
                path: path.to_path_buf(),
                reason: format!("internal: Fortran-order reshape failed: {e}"),
            })?;
            Volume::new(arr, info.spacing)
        }
    }
    .map_err(|e| volume_error(path, e))?;
    volume.check_finite().map_err(|e| volume_error(path, e))?;
    Ok((volume, info))
}

/// Reads only the header: dims, spacing, data type and file size, with the
/// same checks as [`load_volume`] short of reading the samples.
pub fn probe(path: &Path, opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    check_spacing_override(path, opts)?;
    match detect_format(path, opts)? {
        Detected::Nifti => nii::probe(path, opts),
        Detected::Npy => npy::probe(path, opts),
        Detected::Nrrd => nrrd::probe(path, opts),
        Detected::Dicom => dicom::probe(path, opts),
        Detected::Raw(layout) => raw::probe(path, opts, &layout),
    }
}

/// Samples in file order, already converted and scaled.
pub(crate) enum Samples {
    /// x fastest.
    C(Vec<f32>),
    /// z fastest (a Fortran-order `.npy` of shape `(nz, ny, nx)`).
    Fortran(Vec<f32>),
}

enum Detected {
    Nifti,
    Npy,
    Nrrd,
    Dicom,
    Raw(RawLayout),
}

fn detect_format(path: &Path, opts: &LoadOptions) -> Result<Detected, LoadError> {
    if let Some(layout) = opts.raw {
        return Ok(Detected::Raw(layout));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let file_like = [".nii", ".nii.gz", ".nrrd", ".nhdr", ".npy"]
        .iter()
        .any(|e| name.ends_with(e));
    // A folder is a DICOM series, unless it is named like a volume file
    // (then the reader's "a directory, not a volume file" says what is wrong).
    if path.is_dir() && !file_like {
        return Ok(Detected::Dicom);
    }
    if name.ends_with(".dcm") || name.ends_with(".ima") {
        return Err(LoadError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "a single DICOM slice: give the folder that holds the series".into(),
        });
    }
    if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        Ok(Detected::Nifti)
    } else if name.ends_with(".npy") {
        Ok(Detected::Npy)
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        Ok(Detected::Nrrd)
    } else if name.ends_with(".raw") || name.ends_with(".bin") || name.ends_with(".img") {
        Err(LoadError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "a raw file needs its layout (dimensions, data type, byte order) given explicitly".into(),
        })
    } else {
        Err(LoadError::UnknownFormat {
            path: path.to_path_buf(),
            hint: "expected a .nii, .nii.gz, .nrrd, .nhdr or .npy file, a folder of DICOM slices, or a raw file with its layout given".into(),
        })
    }
}

fn check_spacing_override(path: &Path, opts: &LoadOptions) -> Result<(), LoadError> {
    if let Some(s) = opts.spacing {
        if s.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(LoadError::BadSpacing {
                path: path.to_path_buf(),
                reason: format!("spacing {s:?} given for this file must be positive and finite on every axis"),
            });
        }
    }
    Ok(())
}

fn volume_error(path: &Path, e: VolumeError) -> LoadError {
    let path = path.to_path_buf();
    match e {
        VolumeError::NonFinite { i, j, k, value } => LoadError::NonFinite { path, i, j, k, value },
        VolumeError::BadSpacing(s) => LoadError::BadSpacing {
            path,
            reason: format!("voxel spacing {s:?} must be positive and finite on every axis"),
        },
        other => LoadError::BadHeader {
            path,
            reason: other.to_string(),
        },
    }
}

/// Opens a regular file for reading and returns it with its size; a
/// directory is refused here because `File::open` accepts one on Unix.
pub(crate) fn open_file(path: &Path) -> Result<(File, u64), LoadError> {
    let io_err = |op: &str, source| LoadError::Io {
        path: path.to_path_buf(),
        op: op.to_string(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(|e| io_err("cannot open", e))?;
    if meta.is_dir() {
        return Err(io_err(
            "cannot read",
            io::Error::other("it is a directory, not a volume file"),
        ));
    }
    let file = File::open(path).map_err(|e| io_err("cannot open", e))?;
    Ok((file, meta.len()))
}

/// `nx x ny x nz` as text.
pub(crate) fn dims_text(d: &[u64]) -> String {
    d.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("x")
}

/// Checks the voxel count against the limit (in u128, so nothing overflows)
/// and returns it with the byte count of the samples.
pub(crate) fn check_count(
    path: &Path,
    dims: [u64; 3],
    dtype: DType,
    opts: &LoadOptions,
    file_size: u64,
) -> Result<(usize, u64), LoadError> {
    let voxels = dims
        .iter()
        .try_fold(1u128, |acc, &d| acc.checked_mul(d as u128))
        .unwrap_or(u128::MAX);
    let too_large = || LoadError::TooLarge {
        path: path.to_path_buf(),
        what: dims_text(&dims),
        voxels,
        limit: opts.max_voxels,
        file_size,
    };
    if voxels > opts.max_voxels as u128 {
        return Err(too_large());
    }
    let n = usize::try_from(voxels).map_err(|_| too_large())?;
    let bytes = u64::try_from(voxels * dtype.size() as u128).map_err(|_| too_large())?;
    // The f32 output must be addressable too.
    n.checked_mul(4).ok_or_else(too_large)?;
    Ok((n, bytes))
}

/// Size of the chunks samples are read and converted in.
const CHUNK_BYTES: usize = 1 << 20;

/// Reads `n` samples from `r`, converting (and scaling) chunk by chunk so the
/// raw bytes are never held whole. With `prealloc` (the file is known to hold
/// the data) the output is reserved at once; otherwise (a gzip stream of
/// unknown length) it grows only as data actually arrives, so a header that
/// lies about its size cannot make us allocate for data that is not there.
#[allow(clippy::too_many_arguments)]
pub(crate) fn read_samples<R: Read>(
    path: &Path,
    r: &mut R,
    n: usize,
    dtype: DType,
    endian: Endian,
    scale: Option<(f64, f64)>,
    prealloc: bool,
    what: &str,
) -> Result<Vec<f32>, LoadError> {
    let size = dtype.size();
    let total = n as u64 * size as u64;
    let alloc_err = |count: usize| LoadError::Alloc {
        path: path.to_path_buf(),
        bytes: count as u64 * 4,
    };
    let mut out: Vec<f32> = Vec::new();
    if prealloc {
        out.try_reserve_exact(n).map_err(|_| alloc_err(n))?;
    }
    let mut buf = vec![0u8; CHUNK_BYTES.min(total as usize).max(1)];
    let mut got: u64 = 0;
    while got < total {
        let want = (total - got).min(buf.len() as u64) as usize;
        let filled = fill(r, &mut buf[..want]).map_err(|e| LoadError::Io {
            path: path.to_path_buf(),
            op: "reading voxel data".into(),
            source: e,
        })?;
        if filled < want {
            return Err(LoadError::SizeMismatch {
                path: path.to_path_buf(),
                what: format!("{what} (the data ends early)"),
                expected: total,
                found: got + filled as u64,
            });
        }
        if !prealloc {
            out.try_reserve(want / size)
                .map_err(|_| alloc_err(out.len() + want / size))?;
        }
        raw::decode(&buf[..want], dtype, endian, scale, &mut out);
        got += want as u64;
    }
    Ok(out)
}

/// Reads until `buf` is full or the stream ends; returns the bytes read. A
/// gzip stream that stops mid-member reports `UnexpectedEof`, which counts
/// as the end here so the caller can say how much was there.
pub(crate) fn fill<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut off = 0;
    while off < buf.len() {
        match r.read(&mut buf[off..]) {
            Ok(0) => break,
            Ok(k) => off += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(e),
        }
    }
    Ok(off)
}

fn voxels_text(v: u128) -> String {
    if v == u128::MAX {
        "more than 2^128".to_string()
    } else {
        v.to_string()
    }
}

/// `"3510351 bytes (3.5 MB)"`: exact for checking, rounded for reading.
pub(crate) fn human_bytes(n: u64) -> String {
    const UNITS: [&str; 5] = ["kB", "MB", "GB", "TB", "PB"];
    if n < 1000 {
        return format!("{n} bytes");
    }
    let mut v = n as f64;
    let mut u = 0;
    v /= 1000.0;
    while v >= 1000.0 && u + 1 < UNITS.len() {
        v /= 1000.0;
        u += 1;
    }
    format!("{n} bytes ({v:.1} {})", UNITS[u])
}
