//! NRRD (`.nrrd` with attached data, `.nhdr` with a detached data file), as
//! Teem, 3D Slicer and ITK write it: a small, strict reader.
//!
//! Accepted: magic `NRRD0001` to `NRRD0005`; `dimension: 3`; `type` any of
//! the integer types of 8 to 64 bits, `float`, `double` (all of Teem's
//! spellings); `encoding` `raw` or `gzip`/`gz`; `endian` (required for
//! multi-byte types); `sizes`; voxel spacing from `spacings` or from the
//! lengths of the `space directions` vectors (a rotation in them is
//! reported and ignored: the renderer's volumes are axis-aligned);
//! `data file` (one file, relative to the header's folder), `line skip`,
//! `byte skip` (`-1`: the data ends the file, raw only). Comments (`#`),
//! key/value pairs (`key:=value`) and the fields that do not change the
//! samples (`space`, `space origin`, `kinds`, `labels`, `units`, `content`,
//! `min`, `max`, ...) are read and ignored. Everything else is refused with
//! the field's name: a misread header must not render as a volume.
//!
//! Sizes are checked against the voxel limit and, for raw data, against the
//! file's length before anything is allocated; a gzip stream must hold
//! exactly the samples (its checksum is verified by reading it to its end).

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use flate2::bufread::MultiGzDecoder;

use super::{
    check_count, dims_text, fill, open_file, read_samples, DType, Endian, LoadError, LoadOptions, Samples,
    VolumeFormat, VolumeInfo,
};

/// Longest header accepted (Teem writes a few hundred bytes).
const MAX_HEADER: usize = 1 << 20;

/// How the samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Raw,
    Gzip,
}

/// A parsed header, with where its data is.
#[derive(Debug)]
struct Header {
    dims: [usize; 3],
    dtype: DType,
    endian: Endian,
    encoding: Encoding,
    spacing: Option<[f64; 3]>,
    /// The data file, or `None` for data attached after the header.
    data_file: Option<PathBuf>,
    /// Bytes of the header in the attached case (data starts there).
    header_len: u64,
    line_skip: u64,
    /// `None` for `byte skip: -1`.
    byte_skip: Option<u64>,
    warnings: Vec<String>,
}

fn bad(path: &Path, reason: String) -> LoadError {
    LoadError::BadHeader {
        path: path.to_path_buf(),
        reason,
    }
}

fn io_err(path: &Path, op: &str, source: io::Error) -> LoadError {
    LoadError::Io {
        path: path.to_path_buf(),
        op: op.to_string(),
        source,
    }
}

/// Teem's type names (case-insensitive).
fn dtype_of(name: &str) -> Option<DType> {
    Some(match name.to_ascii_lowercase().as_str() {
        "signed char" | "int8" | "int8_t" => DType::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => DType::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => DType::I16,
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => DType::U16,
        "int" | "signed int" | "int32" | "int32_t" => DType::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => DType::U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => DType::I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => DType::U64,
        "float" => DType::F32,
        "double" => DType::F64,
        _ => return None,
    })
}

/// Fields read and ignored: they describe the volume but do not change its samples.
const IGNORED: [&str; 19] = [
    "content",
    "space",
    "space dimension",
    "space origin",
    "space units",
    "measurement frame",
    "kinds",
    "labels",
    "units",
    "min",
    "max",
    "old min",
    "old max",
    "centers",
    "centerings",
    "thicknesses",
    "axis mins",
    "axis maxs",
    "sample units",
];

/// Reads the header lines from `r` (the magic already checked): fields up to
/// the blank line (or the end of a detached header).
fn parse(path: &Path, text: &str, header_len: u64) -> Result<Header, LoadError> {
    let mut lines = text.lines();
    let magic = lines.next().unwrap_or("");
    let version = magic.strip_prefix("NRRD").and_then(|v| v.parse::<u32>().ok());
    match version {
        Some(1..=5) => {}
        Some(v) => {
            return Err(bad(
                path,
                format!("NRRD format version {v} is not supported (1 to 5 are)"),
            ))
        }
        None => {
            return Err(bad(
                path,
                format!("not a NRRD file: the first line is {magic:?}, not \"NRRD0004\" or similar"),
            ))
        }
    }
    let mut dimension = None;
    let mut sizes: Option<Vec<i64>> = None;
    let mut dtype = None;
    let mut endian = None;
    let mut encoding = None;
    let mut spacings: Option<Vec<f64>> = None;
    let mut directions: Option<Vec<Option<[f64; 3]>>> = None;
    let mut data_file = None;
    let mut line_skip = 0u64;
    let mut byte_skip = Some(0u64);
    let mut warnings = Vec::new();
    for (n, line) in lines.enumerate() {
        let line_no = n + 2;
        if line.is_empty() {
            break;
        }
        if line.starts_with('#') || line.contains(":=") {
            continue;
        }
        let Some((key, value)) = line.split_once(": ") else {
            return Err(bad(
                path,
                format!("header line {line_no} {line:?} is not \"field: value\""),
            ));
        };
        let (key, value) = (key.trim().to_ascii_lowercase(), value.trim());
        let field = |what: &str| format!("header line {line_no}, {key}: {what}");
        let ints = |v: &str| -> Result<Vec<i64>, LoadError> {
            v.split_whitespace()
                .map(|t| {
                    t.parse::<i64>()
                        .map_err(|_| bad(path, field(&format!("{t:?} is not an integer"))))
                })
                .collect()
        };
        match key.as_str() {
            "dimension" => {
                let d = ints(value)?;
                if d.len() != 1 {
                    return Err(bad(path, field("expected one integer")));
                }
                dimension = Some(d[0]);
            }
            "type" => {
                dtype = Some(dtype_of(value).ok_or_else(|| LoadError::UnsupportedType {
                    path: path.to_path_buf(),
                    dtype: value.to_string(),
                })?);
            }
            "sizes" => sizes = Some(ints(value)?),
            "endian" => {
                endian = Some(match value.to_ascii_lowercase().as_str() {
                    "little" => Endian::Little,
                    "big" => Endian::Big,
                    other => return Err(bad(path, field(&format!("{other:?} is neither little nor big")))),
                })
            }
            "encoding" => {
                encoding = Some(match value.to_ascii_lowercase().as_str() {
                    "raw" => Encoding::Raw,
                    "gzip" | "gz" => Encoding::Gzip,
                    other => {
                        return Err(bad(
                            path,
                            field(&format!("encoding {other:?} is not supported (raw and gzip are)")),
                        ))
                    }
                })
            }
            "spacings" => {
                let s: Result<Vec<f64>, LoadError> = value
                    .split_whitespace()
                    .map(|t| {
                        if t.eq_ignore_ascii_case("nan") {
                            Ok(f64::NAN)
                        } else {
                            t.parse::<f64>()
                                .map_err(|_| bad(path, field(&format!("{t:?} is not a number"))))
                        }
                    })
                    .collect();
                spacings = Some(s?);
            }
            "space directions" => directions = Some(parse_directions(value).map_err(|e| bad(path, field(&e)))?),
            "data file" | "datafile" => {
                if value.starts_with("LIST") || value.split_whitespace().count() > 1 {
                    return Err(bad(
                        path,
                        field("data split over several files is not supported (one file is)"),
                    ));
                }
                data_file = Some(PathBuf::from(value));
            }
            "line skip" | "lineskip" => {
                line_skip = u64::try_from(ints(value)?.first().copied().unwrap_or(-1))
                    .map_err(|_| bad(path, field("must be 0 or more")))?;
            }
            "byte skip" | "byteskip" => {
                let b = ints(value)?.first().copied().unwrap_or(i64::MIN);
                byte_skip = match b {
                    -1 => None,
                    b if b >= 0 => Some(b as u64),
                    _ => return Err(bad(path, field("must be -1 or more"))),
                };
            }
            k if IGNORED.contains(&k) => {}
            _ => {
                return Err(bad(
                    path,
                    format!("header line {line_no}: field {key:?} is not supported"),
                ))
            }
        }
    }
    let missing = |f: &str| bad(path, format!("the header has no \"{f}\" field"));
    let dimension = dimension.ok_or_else(|| missing("dimension"))?;
    if dimension != 3 {
        return Err(bad(
            path,
            format!("dimension {dimension}: only 3D volumes are supported"),
        ));
    }
    let sizes = sizes.ok_or_else(|| missing("sizes"))?;
    if sizes.len() != 3 {
        return Err(bad(path, format!("sizes has {} values for dimension 3", sizes.len())));
    }
    if let Some(s) = sizes.iter().find(|&&s| s <= 0) {
        return Err(bad(path, format!("sizes {sizes:?}: size {s} must be at least 1")));
    }
    let dims = [0, 1, 2].map(|a| sizes[a] as usize);
    let dtype = dtype.ok_or_else(|| missing("type"))?;
    let encoding = encoding.ok_or_else(|| missing("encoding"))?;
    let endian = match endian {
        Some(e) => e,
        None if dtype.size() == 1 => Endian::Little,
        None => return Err(bad(path, format!("type {dtype} needs an \"endian\" field"))),
    };
    if byte_skip.is_none() && encoding != Encoding::Raw {
        return Err(bad(
            path,
            "byte skip -1 (data at the end of the file) needs raw encoding".into(),
        ));
    }
    let spacing = match (spacings, directions) {
        (Some(_), Some(_)) => return Err(bad(path, "both spacings and space directions are given".into())),
        (Some(s), None) => {
            if s.len() != 3 {
                return Err(bad(path, format!("spacings has {} values for dimension 3", s.len())));
            }
            Some([s[0], s[1], s[2]])
        }
        (None, Some(d)) => {
            if d.len() != 3 || d.iter().any(Option::is_none) {
                return Err(bad(
                    path,
                    "space directions must give a vector for each of the 3 axes".into(),
                ));
            }
            let v: Vec<[f64; 3]> = d.into_iter().flatten().collect();
            let norm = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            let s = [norm(v[0]), norm(v[1]), norm(v[2])];
            let off_axis = (0..3).any(|a| (0..3).any(|b| a != b && v[a][b].abs() > 1e-6 * s[a]));
            if off_axis {
                warnings.push(
                    "space directions are not axis-aligned: the rotation is ignored (voxel spacing from their lengths)"
                        .to_string(),
                );
            }
            Some(s)
        }
        (None, None) => {
            warnings.push("no spacings or space directions: voxel spacing 1".to_string());
            None
        }
    };
    Ok(Header {
        dims,
        dtype,
        endian,
        encoding,
        spacing,
        data_file,
        header_len,
        line_skip,
        byte_skip,
        warnings,
    })
}

/// `(x,y,z) (x,y,z) none ...`: one vector or `none` per axis.
fn parse_directions(value: &str) -> Result<Vec<Option<[f64; 3]>>, String> {
    let mut out = Vec::new();
    let mut rest = value.trim();
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("none") {
            out.push(None);
            rest = r.trim_start();
            continue;
        }
        let Some(r) = rest.strip_prefix('(') else {
            return Err(format!("expected \"(x,y,z)\" or none at {rest:?}"));
        };
        let Some((inner, r)) = r.split_once(')') else {
            return Err("a vector is not closed with \")\"".into());
        };
        let c: Vec<f64> = inner
            .split(',')
            .map(|t| t.trim().parse::<f64>().map_err(|_| format!("{t:?} is not a number")))
            .collect::<Result<_, _>>()?;
        if c.len() != 3 || c.iter().any(|x| !x.is_finite()) {
            return Err(format!("({inner}) is not a finite 3-vector"));
        }
        out.push(Some([c[0], c[1], c[2]]));
        rest = r.trim_start();
    }
    Ok(out)
}

/// Reads the header text: up to the first blank line (attached data
/// follows it) or the end of a detached header file.
fn read_header(path: &Path) -> Result<(Header, u64), LoadError> {
    let (file, file_size) = open_file(path)?;
    let mut r = BufReader::new(file);
    let mut magic = [0u8; 4];
    let got = fill(&mut r, &mut magic).map_err(|e| io_err(path, "cannot read", e))?;
    if got < 4 || &magic != b"NRRD" {
        return Err(bad(path, "not a NRRD file: it does not start with \"NRRD\"".into()));
    }
    let mut text = String::from("NRRD");
    let mut len = 4u64;
    loop {
        let mut line = Vec::new();
        let k = r
            .by_ref()
            .take((MAX_HEADER + 1) as u64)
            .read_until(b'\n', &mut line)
            .map_err(|e| io_err(path, "reading the header", e))?;
        len += k as u64;
        if len as usize > MAX_HEADER {
            return Err(bad(path, format!("the header is longer than {MAX_HEADER} bytes")));
        }
        let Ok(s) = std::str::from_utf8(&line) else {
            return Err(bad(
                path,
                format!("the header holds bytes that are not text before byte {len}"),
            ));
        };
        let s = s.trim_end_matches(['\n', '\r']);
        text.push_str(s);
        text.push('\n');
        if k == 0 || s.is_empty() && text.len() > 5 {
            break;
        }
    }
    Ok((parse(path, &text, len)?, file_size))
}

/// The data: a reader at the first sample, the data's file and its length.
struct Opened {
    info: VolumeInfo,
    voxels: usize,
    reader: Box<dyn Read>,
    compressed: bool,
    data_path: PathBuf,
}

fn open(path: &Path, opts: &LoadOptions) -> Result<Opened, LoadError> {
    let (h, header_file_size) = read_header(path)?;
    let (data_path, attached) = match &h.data_file {
        None => (path.to_path_buf(), true),
        Some(f) => {
            let base = path.parent().unwrap_or(Path::new("."));
            (if f.is_absolute() { f.clone() } else { base.join(f) }, false)
        }
    };
    let (mut file, data_size): (File, u64) = if attached {
        open_file(path).map(|(f, _)| (f, header_file_size))?
    } else {
        open_file(&data_path).map_err(|e| match e {
            LoadError::Io { op, source, .. } => LoadError::Io {
                path: path.to_path_buf(),
                op: format!("data file {}: {op}", data_path.display()),
                source,
            },
            other => other,
        })?
    };
    let dims64 = h.dims.map(|d| d as u64);
    let (voxels, bytes) = check_count(path, dims64, h.dtype, opts, data_size)?;
    let start = if attached { h.header_len } else { 0 };
    // Skip lines, then bytes (raw data: the byte skip is into the file; gzip:
    // the byte skip counts decompressed bytes).
    file.seek(SeekFrom::Start(start))
        .map_err(|e| io_err(path, "cannot seek to the data", e))?;
    let mut reader = BufReader::new(file);
    let mut offset = start;
    for _ in 0..h.line_skip {
        let mut sink = Vec::new();
        let k = reader
            .by_ref()
            .take(MAX_HEADER as u64)
            .read_until(b'\n', &mut sink)
            .map_err(|e| io_err(path, "skipping lines before the data", e))?;
        if k == 0 {
            return Err(bad(
                path,
                format!("line skip {}: the data file ends first", h.line_skip),
            ));
        }
        offset += k as u64;
    }
    let what = format!(
        "{} {} ({}, {})",
        dims_text(&dims64),
        h.dtype,
        h.endian,
        match h.encoding {
            Encoding::Raw => "raw",
            Encoding::Gzip => "gzip",
        }
    );
    let (reader, compressed): (Box<dyn Read>, bool) = match h.encoding {
        Encoding::Raw => {
            let skip = match h.byte_skip {
                Some(b) => b,
                // The data ends the file.
                None => data_size.checked_sub(offset + bytes).ok_or(LoadError::SizeMismatch {
                    path: path.to_path_buf(),
                    what: what.clone(),
                    expected: bytes,
                    found: data_size.saturating_sub(offset),
                })?,
            };
            let found = data_size.saturating_sub(offset + skip);
            if found != bytes {
                return Err(LoadError::SizeMismatch {
                    path: path.to_path_buf(),
                    what: format!("{what} in {}", data_path.display()),
                    expected: bytes,
                    found,
                });
            }
            reader
                .seek_relative(skip as i64)
                .map_err(|e| io_err(path, "cannot seek to the data", e))?;
            offset += skip;
            (Box::new(reader), false)
        }
        Encoding::Gzip => {
            let mut gz = MultiGzDecoder::new(reader);
            let skip = h.byte_skip.unwrap_or(0);
            let skipped = io::copy(&mut gz.by_ref().take(skip), &mut io::sink())
                .map_err(|e| io_err(path, "decompressing the data", e))?;
            if skipped < skip {
                return Err(bad(path, format!("byte skip {skip}: the gzip stream ends first")));
            }
            (Box::new(gz), true)
        }
    };
    let warnings = h.warnings;
    let info = VolumeInfo {
        format: VolumeFormat::Nrrd,
        dims: h.dims,
        spacing: opts.spacing.or(h.spacing).unwrap_or([1.0; 3]),
        dtype: h.dtype,
        endian: h.endian,
        file_size: data_size,
        data_offset: offset,
        scaling: None,
        volumes: 1,
        warnings,
    };
    Ok(Opened {
        info,
        voxels,
        reader,
        compressed,
        data_path,
    })
}

pub(crate) fn probe(path: &Path, opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    open(path, opts).map(|o| o.info)
}

pub(crate) fn load(path: &Path, opts: &LoadOptions) -> Result<(VolumeInfo, Samples), LoadError> {
    let Opened {
        info,
        voxels,
        mut reader,
        compressed,
        data_path,
    } = open(path, opts)?;
    let what = format!(
        "{} {} voxels{} of {}",
        dims_text(&info.dims.map(|d| d as u64)),
        info.dtype,
        if compressed { " (decompressed)" } else { "" },
        data_path.display()
    );
    let v = read_samples(
        path,
        &mut reader,
        voxels,
        info.dtype,
        info.endian,
        None,
        !compressed,
        &what,
    )?;
    if compressed {
        // The stream must end with the samples, and its checksum must hold.
        let mut extra = [0u8; 1];
        match fill(&mut reader, &mut extra) {
            Ok(0) => {}
            Ok(_) => {
                return Err(bad(
                    path,
                    format!("the gzip data holds more than the {voxels} samples the header gives"),
                ))
            }
            Err(e) => {
                return Err(io_err(
                    path,
                    "the gzip stream is cut short or corrupt after the voxel data",
                    e,
                ))
            }
        }
    }
    Ok((info, Samples::C(v)))
}
