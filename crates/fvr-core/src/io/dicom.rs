//! DICOM series: a folder with one slice per file (CT, MR), read with
//! dicom-rs.
//!
//! The files are grouped by Series Instance UID; the series with the most
//! slices is loaded (the others are named in a warning). Its slices must
//! agree on size, pixel spacing, orientation and sample format; they are
//! sorted by Image Position (Patient) along the slice normal (the cross
//! product of the Image Orientation (Patient) row and column directions),
//! and the positions must be evenly spaced: the spacing between slices is
//! the volume's z spacing, Pixel Spacing its x (column) and y (row)
//! spacing. Samples are scaled by each slice's Rescale Slope and Intercept
//! (to Hounsfield units for CT). The volume keeps the stored axes: x along
//! a row, y down the columns, z along the normal; the patient orientation
//! is not resampled.
//!
//! Only native (uncompressed) transfer syntaxes are read; an encapsulated
//! (JPEG, RLE, ...) series is refused naming its transfer syntax.
//! Files that are not DICOM are skipped and counted; an empty folder, or
//! one without a DICOM slice, is an error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, OpenFileOptions};

use super::{check_count, dims_text, DType, Endian, LoadError, LoadOptions, VolumeFormat, VolumeInfo};

/// Native transfer syntaxes: implicit and explicit VR little endian, explicit VR big endian.
const NATIVE: [(&str, Endian); 3] = [
    ("1.2.840.10008.1.2", Endian::Little),
    ("1.2.840.10008.1.2.1", Endian::Little),
    ("1.2.840.10008.1.2.2", Endian::Big),
];

/// Deepest nesting of sequences the length check follows.
const MAX_DEPTH: usize = 32;

/// How a data set is encoded.
#[derive(Debug, Clone, Copy)]
struct Encoding {
    explicit: bool,
    big: bool,
}

/// The value representations of the standard, two letters each.
const VRS: &[u8] = b"AEASATCSDADSDTFDFLISLOLTOBODOFOLOVOWPNSHSLSQSSSTSVTMUCUIULUNURUSUTUV";

/// A tag: group and element.
type Tag = (u16, u16);

/// Checks that every length a DICOM file declares fits in the bytes that
/// follow it, walking the meta group, the data set and every sequence,
/// before dicom-rs reads the file: the parser allocates what a length
/// declares, so a 300-byte file claiming a 4 GB element must be refused
/// here rather than run out of memory there (found by fuzzing). `Ok(false)`
/// when the file is not DICOM (no `DICM` at byte 128).
fn check_lengths(bytes: &[u8]) -> Result<bool, String> {
    if bytes.len() < 132 || &bytes[128..132] != b"DICM" {
        return Ok(false);
    }
    let meta = Encoding {
        explicit: true,
        big: false,
    };
    let mut pos = 132;
    let mut ts = String::new();
    // The meta group: explicit VR little endian, group 0002.
    while pos + 4 <= bytes.len() && u16::from_le_bytes([bytes[pos], bytes[pos + 1]]) == 0x0002 {
        let (tag, _, len, value) = element(bytes, pos, bytes.len(), meta)?;
        let Some(len) = len else {
            return Err(format!(
                "meta element ({:04X},{:04X}) has an undefined length",
                tag.0, tag.1
            ));
        };
        if tag == (0x0002, 0x0010) {
            ts = String::from_utf8_lossy(&bytes[value..value + len])
                .trim_end_matches(['\0', ' '])
                .to_string();
        }
        pos = value + len;
    }
    let enc = match ts.as_str() {
        "1.2.840.10008.1.2" => Encoding {
            explicit: false,
            big: false,
        },
        "1.2.840.10008.1.2.2" => Encoding {
            explicit: true,
            big: true,
        },
        "1.2.840.10008.1.2.1.99" => return Err("the deflated transfer syntax is not supported".into()),
        // Explicit VR little endian, and the encapsulated syntaxes (refused later, by name).
        _ => Encoding {
            explicit: true,
            big: false,
        },
    };
    walk(bytes, pos, bytes.len(), enc, 0, false, false)?;
    Ok(true)
}

/// The element header at `pos` (inside a container ending at `end`): its
/// tag, VR (explicit encodings), value length (`None`: undefined) and where
/// the value starts; a defined length must fit before `end`.
fn element(
    bytes: &[u8],
    pos: usize,
    end: usize,
    enc: Encoding,
) -> Result<(Tag, [u8; 2], Option<usize>, usize), String> {
    let cut = || format!("an element header at byte {pos} runs past the end of its container");
    if pos + 8 > end {
        return Err(cut());
    }
    let u16at = |p: usize| {
        let b = [bytes[p], bytes[p + 1]];
        if enc.big {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    let u32at = |p: usize| {
        let b = [bytes[p], bytes[p + 1], bytes[p + 2], bytes[p + 3]];
        if enc.big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        }
    };
    let tag = (u16at(pos), u16at(pos + 2));
    let (vr, len, value) = if tag.0 == 0xFFFE || !enc.explicit {
        (*b"  ", u32at(pos + 4), pos + 8)
    } else {
        let vr = [bytes[pos + 4], bytes[pos + 5]];
        // An unknown VR would leave the length's size to the parser's guess
        // (and a misread length to its allocator): refuse it here.
        if !VRS.chunks_exact(2).any(|v| v == vr) {
            return Err(format!(
                "element ({:04X},{:04X}) at byte {pos} has an unknown value representation {:?}",
                tag.0,
                tag.1,
                String::from_utf8_lossy(&vr)
            ));
        }
        let long = matches!(
            &vr,
            b"OB" | b"OD" | b"OF" | b"OL" | b"OV" | b"OW" | b"SQ" | b"SV" | b"UC" | b"UN" | b"UR" | b"UT" | b"UV"
        );
        if long {
            if pos + 12 > end {
                return Err(cut());
            }
            (vr, u32at(pos + 8), pos + 12)
        } else {
            (vr, u32::from(u16at(pos + 6)), pos + 8)
        }
    };
    if len == u32::MAX {
        return Ok((tag, vr, None, value));
    }
    let len = len as usize;
    if value + len > end {
        return Err(format!(
            "element ({:04X},{:04X}) at byte {pos} declares {len} bytes, but only {} remain",
            tag.0,
            tag.1,
            end.saturating_sub(value)
        ));
    }
    Ok((tag, vr, Some(len), value))
}

/// Walks the elements in `[pos, end)`, into sequences and items; with
/// `until_delimiter`, stops after an item or sequence delimiter and returns
/// where it ends. With `fragments` (encapsulated pixel data) the items hold
/// compressed bytes, not elements, and are skipped.
fn walk(
    bytes: &[u8],
    mut pos: usize,
    end: usize,
    enc: Encoding,
    depth: usize,
    until_delimiter: bool,
    fragments: bool,
) -> Result<usize, String> {
    if depth > MAX_DEPTH {
        return Err(format!("sequences nested deeper than {MAX_DEPTH}"));
    }
    let item_tag: [u8; 4] = if enc.big {
        [0xFF, 0xFE, 0xE0, 0x00]
    } else {
        [0xFE, 0xFF, 0x00, 0xE0]
    };
    while pos < end {
        let (tag, vr, len, value) = element(bytes, pos, end, enc)?;
        if tag.0 == 0xFFFE && (tag.1 == 0xE00D || tag.1 == 0xE0DD) {
            if until_delimiter {
                return Ok(value);
            }
            pos = value;
            continue;
        }
        pos = match len {
            Some(len) => {
                // Sequences (explicit SQ, items, or an implicit value that
                // starts with an item) hold elements with lengths of their own.
                let nested = &vr == b"SQ"
                    || (tag == (0xFFFE, 0xE000) && !fragments)
                    || (!enc.explicit && len >= 8 && bytes[value..value + 4] == item_tag);
                if nested && len > 0 {
                    walk(bytes, value, value + len, enc, depth + 1, false, false)?;
                }
                value + len
            }
            // Undefined length: the contents end at their delimiter.
            None => walk(bytes, value, end, enc, depth + 1, true, tag == (0x7FE0, 0x0010))?,
        };
    }
    if until_delimiter {
        return Err("a sequence or item of undefined length has no delimiter before its end".into());
    }
    Ok(pos)
}

/// Relative tolerance on the evenness of the slice positions.
const SPACING_TOLERANCE: f64 = 1e-3;

/// What one slice's header says.
#[derive(Debug, Clone)]
struct Slice {
    file: PathBuf,
    series: String,
    rows: usize,
    columns: usize,
    pixel_spacing: [f64; 2],
    orientation: [f64; 6],
    position: [f64; 3],
    dtype: DType,
    endian: Endian,
    slope: f64,
    intercept: f64,
}

fn bad(path: &Path, reason: String) -> LoadError {
    LoadError::BadHeader {
        path: path.to_path_buf(),
        reason,
    }
}

/// Reads a slice's header (up to the pixel data); `Ok(None)` for a file that is not DICOM.
fn read_slice(dir: &Path, file: &Path) -> Result<Option<Slice>, LoadError> {
    let name = file
        .file_name()
        .map_or_else(|| file.display().to_string(), |n| n.to_string_lossy().into_owned());
    let fail = |what: String| bad(dir, format!("{name}: {what}"));
    let Some(obj) = open_checked(file, true).map_err(&fail)? else {
        return Ok(None);
    };
    let text = |tag, what: &str| -> Result<String, LoadError> {
        obj.element(tag)
            .map_err(|_| fail(format!("no {what}")))?
            .to_str()
            .map(|s| s.trim().trim_end_matches('\0').to_string())
            .map_err(|_| fail(format!("{what} is not text")))
    };
    let floats = |tag, what: &str, n: usize| -> Result<Vec<f64>, LoadError> {
        let v = obj
            .element(tag)
            .map_err(|_| fail(format!("no {what}")))?
            .to_multi_float64()
            .map_err(|_| fail(format!("{what} is not a list of numbers")))?;
        if v.len() != n || v.iter().any(|x| !x.is_finite()) {
            return Err(fail(format!("{what} must hold {n} finite numbers, holds {v:?}")));
        }
        Ok(v)
    };
    let int = |tag, what: &str| -> Result<i64, LoadError> {
        obj.element(tag)
            .map_err(|_| fail(format!("no {what}")))?
            .to_int::<i64>()
            .map_err(|_| fail(format!("{what} is not an integer")))
    };
    let opt_float = |tag, default: f64, what: &str| -> Result<f64, LoadError> {
        match obj.element_opt(tag) {
            Ok(Some(e)) => e
                .to_float64()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| fail(format!("{what} is not a finite number"))),
            _ => Ok(default),
        }
    };
    let ts = obj.meta().transfer_syntax().trim_end_matches('\0').to_string();
    let endian = NATIVE
        .iter()
        .find(|(uid, _)| *uid == ts)
        .map(|&(_, e)| e)
        .ok_or_else(|| {
            fail(format!(
                "transfer syntax {ts} is compressed (encapsulated); only native uncompressed DICOM is read \
                 (decompress the series first, e.g. with `gdcmconv --raw` or `dcmdjpeg`)"
            ))
        })?;
    if let Ok(Some(frames)) = obj.element_opt(tags::NUMBER_OF_FRAMES) {
        if frames.to_int::<i64>().unwrap_or(1) > 1 {
            return Err(fail("a multi-frame file; one slice per file is read".into()));
        }
    }
    let samples = int(tags::SAMPLES_PER_PIXEL, "Samples per Pixel").unwrap_or(1);
    if samples != 1 {
        return Err(fail(format!(
            "{samples} samples per pixel (colour); one (greyscale) is read"
        )));
    }
    let bits = int(tags::BITS_ALLOCATED, "Bits Allocated")?;
    let signed = int(tags::PIXEL_REPRESENTATION, "Pixel Representation")? == 1;
    let dtype = match (bits, signed) {
        (8, false) => DType::U8,
        (8, true) => DType::I8,
        (16, false) => DType::U16,
        (16, true) => DType::I16,
        (32, false) => DType::U32,
        (32, true) => DType::I32,
        _ => {
            return Err(fail(format!(
                "Bits Allocated {bits} is not supported (8, 16 or 32 are)"
            )))
        }
    };
    let rows = int(tags::ROWS, "Rows")?;
    let columns = int(tags::COLUMNS, "Columns")?;
    if rows < 1 || columns < 1 {
        return Err(fail(format!("the slice is {columns}x{rows} pixels")));
    }
    let ps = floats(tags::PIXEL_SPACING, "Pixel Spacing", 2)?;
    if ps.iter().any(|&s| s <= 0.0) {
        return Err(fail(format!("Pixel Spacing {ps:?} must be positive")));
    }
    let o = floats(tags::IMAGE_ORIENTATION_PATIENT, "Image Orientation (Patient)", 6)?;
    let p = floats(tags::IMAGE_POSITION_PATIENT, "Image Position (Patient)", 3)?;
    Ok(Some(Slice {
        file: file.to_path_buf(),
        series: text(tags::SERIES_INSTANCE_UID, "Series Instance UID").unwrap_or_default(),
        rows: rows as usize,
        columns: columns as usize,
        pixel_spacing: [ps[0], ps[1]],
        orientation: [o[0], o[1], o[2], o[3], o[4], o[5]],
        position: [p[0], p[1], p[2]],
        dtype,
        endian,
        slope: opt_float(tags::RESCALE_SLOPE, 1.0, "Rescale Slope")?,
        intercept: opt_float(tags::RESCALE_INTERCEPT, 0.0, "Rescale Intercept")?,
    }))
}

/// The slice normal: row direction x column direction, unit length.
fn normal(o: &[f64; 6]) -> Option<[f64; 3]> {
    let (r, c) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
    let n = [
        r[1] * c[2] - r[2] * c[1],
        r[2] * c[0] - r[0] * c[2],
        r[0] * c[1] - r[1] * c[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    (len > 0.5).then(|| n.map(|x| x / len))
}

/// The header facts of the series in `dir` and its slices in order, checked.
fn scan(dir: &Path, opts: &LoadOptions) -> Result<(VolumeInfo, Vec<Slice>), LoadError> {
    let entries = std::fs::read_dir(dir).map_err(|e| LoadError::Io {
        path: dir.to_path_buf(),
        op: "cannot list the folder".into(),
        source: e,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .filter(|p| {
            let n = p
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default();
            !n.starts_with('.') && !n.eq_ignore_ascii_case("DICOMDIR")
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(bad(
            dir,
            "the folder holds no files (a DICOM series is read from a folder of slices)".into(),
        ));
    }
    let mut slices = Vec::new();
    let mut skipped = 0usize;
    for f in &files {
        match read_slice(dir, f)? {
            Some(s) => slices.push(s),
            None => skipped += 1,
        }
    }
    if slices.is_empty() {
        return Err(bad(
            dir,
            format!("none of the {} files in the folder is a DICOM file", files.len()),
        ));
    }
    let mut warnings = Vec::new();
    if skipped > 0 {
        warnings.push(format!("{skipped} files that are not DICOM were skipped"));
    }
    // The largest series.
    let mut by_series: BTreeMap<String, Vec<Slice>> = BTreeMap::new();
    for s in slices {
        by_series.entry(s.series.clone()).or_default().push(s);
    }
    let n_series = by_series.len();
    let (uid, mut series) = by_series
        .into_iter()
        .max_by_key(|(_, v)| v.len())
        .expect("at least one slice");
    if n_series > 1 {
        warnings.push(format!(
            "the folder holds {n_series} series; the largest ({} slices, Series Instance UID {uid}) is loaded",
            series.len()
        ));
    }
    // One geometry and sample format for every slice.
    let first = series[0].clone();
    let name = |s: &Slice| {
        s.file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    for s in &series[1..] {
        let differs = |what: &str, a: String, b: String| {
            bad(
                dir,
                format!(
                    "mixed slices in the series: {} has {what} {a}, {} has {b}",
                    name(&first),
                    name(s)
                ),
            )
        };
        if (s.columns, s.rows) != (first.columns, first.rows) {
            return Err(differs(
                "size",
                format!("{}x{}", first.columns, first.rows),
                format!("{}x{}", s.columns, s.rows),
            ));
        }
        if s.pixel_spacing
            .iter()
            .zip(first.pixel_spacing)
            .any(|(a, b)| (a - b).abs() > 1e-6 * b.abs().max(1.0))
        {
            return Err(differs(
                "Pixel Spacing",
                format!("{:?}", first.pixel_spacing),
                format!("{:?}", s.pixel_spacing),
            ));
        }
        if s.orientation
            .iter()
            .zip(first.orientation)
            .any(|(a, b)| (a - b).abs() > 1e-4)
        {
            return Err(differs(
                "orientation",
                format!("{:?}", first.orientation),
                format!("{:?}", s.orientation),
            ));
        }
        if (s.dtype, s.endian) != (first.dtype, first.endian) {
            return Err(differs("samples", first.dtype.to_string(), s.dtype.to_string()));
        }
    }
    let n = normal(&first.orientation).ok_or_else(|| {
        bad(
            dir,
            format!(
                "{}: Image Orientation (Patient) {:?} is degenerate",
                name(&first),
                first.orientation
            ),
        )
    })?;
    let along = |s: &Slice| s.position[0] * n[0] + s.position[1] * n[1] + s.position[2] * n[2];
    series.sort_by(|a, b| along(a).total_cmp(&along(b)));
    let dz = if series.len() > 1 {
        let gaps: Vec<f64> = series.windows(2).map(|w| along(&w[1]) - along(&w[0])).collect();
        let mean = (along(&series[series.len() - 1]) - along(&series[0])) / (series.len() - 1) as f64;
        if let Some(i) = gaps.iter().position(|&g| g <= 1e-6 * mean.abs().max(1e-3)) {
            return Err(bad(
                dir,
                format!(
                    "{} and {} are at the same position along the slice normal",
                    name(&series[i]),
                    name(&series[i + 1])
                ),
            ));
        }
        if let Some(i) = gaps.iter().position(|&g| (g - mean).abs() > SPACING_TOLERANCE * mean) {
            return Err(bad(
                dir,
                format!(
                    "uneven slice spacing: {:.4} mm between {} and {}, {:.4} mm on average (a missing slice or a mixed series?)",
                    gaps[i],
                    name(&series[i]),
                    name(&series[i + 1]),
                    mean
                ),
            ));
        }
        mean
    } else {
        warnings.push("a single slice: slice spacing 1".into());
        1.0
    };
    let dims = [first.columns, first.rows, series.len()];
    let dims64 = dims.map(|d| d as u64);
    let file_size: u64 = series
        .iter()
        .map(|s| std::fs::metadata(&s.file).map_or(0, |m| m.len()))
        .sum();
    check_count(dir, dims64, first.dtype, opts, file_size)?;
    let scaled = series.iter().any(|s| s.slope != 1.0 || s.intercept != 0.0);
    let info = VolumeInfo {
        format: VolumeFormat::DicomSeries,
        dims,
        spacing: opts
            .spacing
            .unwrap_or([first.pixel_spacing[1], first.pixel_spacing[0], dz]),
        dtype: first.dtype,
        endian: first.endian,
        file_size,
        data_offset: 0,
        scaling: scaled.then_some((first.slope, first.intercept)),
        volumes: 1,
        warnings,
    };
    Ok((info, series))
}

/// Reads `file`, checks its declared lengths ([`check_lengths`]) and parses
/// it from memory (up to the pixel data with `header_only`). `Ok(None)`:
/// not a DICOM file.
fn open_checked(file: &Path, header_only: bool) -> Result<Option<DefaultDicomObject>, String> {
    let bytes = std::fs::read(file).map_err(|e| format!("cannot read: {e}"))?;
    if !check_lengths(&bytes)? {
        return Ok(None);
    }
    let mut options = OpenFileOptions::new();
    if header_only {
        options = options.read_until(tags::PIXEL_DATA);
    }
    options
        .from_reader(&bytes[128..])
        .map(Some)
        .map_err(|e| format!("not a readable DICOM file: {e}"))
}

pub(crate) fn probe(dir: &Path, opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    scan(dir, opts).map(|(info, _)| info)
}

pub(crate) fn load(dir: &Path, opts: &LoadOptions) -> Result<(VolumeInfo, super::Samples), LoadError> {
    let (info, series) = scan(dir, opts)?;
    let [nx, ny, nz] = info.dims;
    let per_slice = nx * ny;
    let mut out: Vec<f32> = Vec::new();
    out.try_reserve_exact(per_slice * nz).map_err(|_| LoadError::Alloc {
        path: dir.to_path_buf(),
        bytes: (per_slice * nz * 4) as u64,
    })?;
    for s in &series {
        let obj = open_checked(&s.file, false)
            .map_err(|e| bad(dir, format!("{}: {e}", s.file.display())))?
            .ok_or_else(|| bad(dir, format!("{}: no longer a DICOM file", s.file.display())))?;
        let pixels = obj
            .element(tags::PIXEL_DATA)
            .map_err(|_| bad(dir, format!("{}: no Pixel Data", s.file.display())))?
            .to_bytes()
            .map_err(|_| bad(dir, format!("{}: Pixel Data is not a byte string", s.file.display())))?;
        let need = per_slice * s.dtype.size();
        // Odd lengths are padded to even: one extra byte is allowed.
        if pixels.len() < need || pixels.len() > need + 1 {
            return Err(LoadError::SizeMismatch {
                path: dir.to_path_buf(),
                what: format!("the Pixel Data of {} ({}x{} {})", s.file.display(), nx, ny, s.dtype),
                expected: need as u64,
                found: pixels.len() as u64,
            });
        }
        let scale = (s.slope != 1.0 || s.intercept != 0.0).then_some((s.slope, s.intercept));
        super::raw::decode(&pixels[..need], s.dtype, s.endian, scale, &mut out);
    }
    debug_assert_eq!(
        out.len(),
        per_slice * nz,
        "{}",
        dims_text(&[nx as u64, ny as u64, nz as u64])
    );
    Ok((info, super::Samples::C(out)))
}
