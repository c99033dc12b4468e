//! NIfTI-1 single files (`.nii`, `.nii.gz`): the header through the `nifti`
//! crate, the samples read and converted here so their size is checked first.
//!
//! Choices: a 4D+ file loads its first volume with a warning; a zero or
//! non-finite `pixdim` is an error unless a spacing override is given;
//! compression is decided by the gzip magic bytes, not the extension.

use super::{
    check_count, dims_text, fill, open_file, read_samples, DType, Endian, LoadError, LoadOptions, Samples,
    VolumeFormat, VolumeInfo,
};
use ::nifti::{Endianness, NiftiError, NiftiHeader};
use flate2::bufread::MultiGzDecoder;
use std::io::{self, BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::Path;

const HEADER_LEN: usize = 348;

/// A header read and checked, with the stream positioned just after it.
struct Opened<'a> {
    info: VolumeInfo,
    voxels: usize,
    reader: Box<dyn Read + 'a>,
    compressed: bool,
}

pub(crate) fn probe(path: &Path, opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    let (file, file_size) = open_file(path)?;
    open(path, file, file_size, opts).map(|o| o.info)
}

pub(crate) fn load(path: &Path, opts: &LoadOptions) -> Result<(VolumeInfo, Samples), LoadError> {
    let (file, file_size) = open_file(path)?;
    read(path, open(path, file, file_size, opts)?)
}

/// [`probe`] of a file held in memory; `name` stands for its path in
/// messages and in the check of the `.gz` ending against the contents.
pub(crate) fn probe_bytes(name: &Path, bytes: &[u8], opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    open(name, Cursor::new(bytes), bytes.len() as u64, opts).map(|o| o.info)
}

/// [`load`] of a file held in memory (see [`probe_bytes`]).
pub(crate) fn load_bytes(name: &Path, bytes: &[u8], opts: &LoadOptions) -> Result<(VolumeInfo, Samples), LoadError> {
    read(name, open(name, Cursor::new(bytes), bytes.len() as u64, opts)?)
}

/// Reads the samples after the header that [`open`] read.
fn read(path: &Path, opened: Opened<'_>) -> Result<(VolumeInfo, Samples), LoadError> {
    let Opened {
        info,
        voxels,
        mut reader,
        compressed,
    } = opened;
    let skip = info.data_offset - HEADER_LEN as u64;
    let skipped = skip_bytes(&mut reader, skip).map_err(|e| io_err(path, "reading header extensions", e))?;
    if skipped < skip {
        return Err(LoadError::SizeMismatch {
            path: path.to_path_buf(),
            what: format!(
                "the header and extensions up to vox_offset {} (the data ends early)",
                info.data_offset
            ),
            expected: info.data_offset,
            found: HEADER_LEN as u64 + skipped,
        });
    }
    let scale = info.scaling;
    let what = format!(
        "{} {} voxels at offset {}{}",
        dims_text(&info.dims.map(|d| d as u64)),
        info.dtype,
        info.data_offset,
        if compressed { " of the decompressed stream" } else { "" }
    );
    let v = read_samples(
        path,
        &mut reader,
        voxels,
        info.dtype,
        info.endian,
        scale,
        !compressed,
        &what,
    )?;
    if compressed && info.volumes == 1 {
        // Read the stream to its end so the gzip checksum and length are
        // verified: a corrupt or cut stream must not load silently. (Skipped
        // for 4D files, where it would mean decompressing every volume.)
        drain(&mut reader)
            .map_err(|e| io_err(path, "the gzip stream is cut short or corrupt after the voxel data", e))?;
    }
    Ok((info, Samples::C(v)))
}

fn io_err(path: &Path, op: &str, source: io::Error) -> LoadError {
    LoadError::Io {
        path: path.to_path_buf(),
        op: op.to_string(),
        source,
    }
}

fn bad(path: &Path, reason: String) -> LoadError {
    LoadError::BadHeader {
        path: path.to_path_buf(),
        reason,
    }
}

/// Reads to the end of the stream; unlike `fill`, a premature end is an error.
fn drain<R: Read>(r: &mut R) -> io::Result<()> {
    let mut buf = [0u8; 8192];
    loop {
        match r.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(_) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

fn skip_bytes<R: Read>(r: &mut R, n: u64) -> io::Result<u64> {
    let mut buf = [0u8; 8192];
    let mut done = 0u64;
    while done < n {
        let want = (n - done).min(buf.len() as u64) as usize;
        let k = fill(r, &mut buf[..want])?;
        done += k as u64;
        if k < want {
            break;
        }
    }
    Ok(done)
}

fn dtype_of(code: i16) -> Option<DType> {
    Some(match code {
        2 => DType::U8,
        256 => DType::I8,
        4 => DType::I16,
        512 => DType::U16,
        8 => DType::I32,
        768 => DType::U32,
        1024 => DType::I64,
        1280 => DType::U64,
        16 => DType::F32,
        64 => DType::F64,
        _ => return None,
    })
}

/// Reads and checks the header of `file` (`file_size` bytes; `path` names
/// it in messages).
fn open<'a, R: Read + Seek + 'a>(
    path: &Path,
    mut file: R,
    file_size: u64,
    opts: &LoadOptions,
) -> Result<Opened<'a>, LoadError> {
    let mut warnings = Vec::new();

    // Sniff the gzip magic: misnamed files are common and cheap to handle.
    let mut magic = [0u8; 2];
    let k = fill(&mut file, &mut magic).map_err(|e| io_err(path, "cannot read", e))?;
    file.seek(SeekFrom::Start(0))
        .map_err(|e| io_err(path, "cannot read", e))?;
    let compressed = k == 2 && magic == [0x1f, 0x8b];
    let named_gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    if compressed != named_gz {
        warnings.push(if compressed {
            "file is gzip-compressed although its name does not end in .gz".to_string()
        } else {
            "file is not gzip-compressed although its name ends in .gz".to_string()
        });
    }
    let mut reader: Box<dyn Read + 'a> = if compressed {
        Box::new(MultiGzDecoder::new(BufReader::new(file)))
    } else {
        Box::new(BufReader::with_capacity(1 << 16, file))
    };

    let mut raw = [0u8; HEADER_LEN];
    let got = fill(&mut reader, &mut raw).map_err(|e| {
        io_err(
            path,
            if compressed {
                "decompressing the header"
            } else {
                "reading the header"
            },
            e,
        )
    })?;
    if got < HEADER_LEN {
        return Err(LoadError::SizeMismatch {
            path: path.to_path_buf(),
            what: format!(
                "a NIfTI-1 header{} (the file is too short)",
                if compressed { " after decompression" } else { "" }
            ),
            expected: HEADER_LEN as u64,
            found: got as u64,
        });
    }
    let sizeof_le = i32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]);
    let sizeof_be = i32::from_be_bytes([raw[0], raw[1], raw[2], raw[3]]);
    if sizeof_le != 348 && sizeof_be != 348 {
        return Err(bad(
            path,
            if sizeof_le == 540 || sizeof_be == 540 {
                "this is a NIfTI-2 file (sizeof_hdr 540); only NIfTI-1 is supported".to_string()
            } else {
                format!("not a NIfTI-1 file: sizeof_hdr is {sizeof_le}, not 348")
            },
        ));
    }
    let magic = &raw[344..348];
    if magic == b"ni1\0" {
        return Err(bad(
            path,
            "magic \"ni1\" marks the header of a .hdr/.img pair; only single-file NIfTI-1 (\"n+1\") is supported"
                .to_string(),
        ));
    }
    let h = NiftiHeader::from_reader(&raw[..]).map_err(|e| match e {
        NiftiError::InvalidFormat => bad(
            path,
            format!(
                "not a NIfTI-1 file: magic bytes are {:?}, not \"n+1\\0\"",
                String::from_utf8_lossy(magic)
            ),
        ),
        other => bad(path, format!("cannot parse the NIfTI-1 header: {other}")),
    })?;
    let endian = match h.endianness {
        Endianness::Little => Endian::Little,
        Endianness::Big => Endian::Big,
    };

    // Dimensions are signed in the format; the crate reads them unsigned.
    let dim = h.dim.map(|d| d as i16);
    // The crate picks the byte order from dim[0]; sizeof_hdr must then agree.
    if h.sizeof_hdr != 348 || !(1..=7).contains(&dim[0]) {
        return Err(bad(path, format!("dim[0] = {} must be between 1 and 7", dim[0])));
    }
    let ndim = dim[0] as usize;
    let mut dims = [1u64; 3];
    for (a, d) in dims.iter_mut().enumerate() {
        if a < ndim {
            let v = dim[a + 1];
            if v < 1 {
                return Err(bad(
                    path,
                    format!("dim[{}] = {v}: every dimension must be at least 1", a + 1),
                ));
            }
            *d = v as u64;
        }
    }
    let mut volumes = 1u64;
    for (a, &v) in dim.iter().enumerate().take(ndim + 1).skip(4) {
        if v < 1 {
            return Err(bad(path, format!("dim[{a}] = {v}: every dimension must be at least 1")));
        }
        volumes *= v as u64;
    }
    if volumes > 1 {
        warnings.push(format!(
            "file holds {volumes} volumes (dim[4..] = {}); only the first is loaded",
            dims_text(&dim[4..=ndim].iter().map(|&v| v as u64).collect::<Vec<_>>())
        ));
    }

    let dtype = dtype_of(h.datatype).ok_or_else(|| LoadError::UnsupportedType {
        path: path.to_path_buf(),
        dtype: match h.data_type() {
            Ok(t) => format!("NIfTI datatype {} ({t:?})", h.datatype),
            Err(_) => format!("NIfTI datatype {} (not a valid code)", h.datatype),
        },
    })?;
    if h.bitpix as i32 != 8 * dtype.size() as i32 {
        warnings.push(format!(
            "bitpix {} disagrees with datatype {dtype}; the datatype is used",
            h.bitpix
        ));
    }

    let (voxels, bytes) = check_count(path, dims, dtype, opts, file_size)?;

    let off = h.vox_offset;
    if !(off.is_finite() && off >= HEADER_LEN as f32 && off.fract() == 0.0) {
        return Err(bad(
            path,
            format!("vox_offset {off} must be a whole number of bytes, at least {HEADER_LEN}"),
        ));
    }
    let data_offset = off as u64;
    if !compressed {
        let need = data_offset.saturating_add(bytes);
        if need > file_size {
            return Err(LoadError::SizeMismatch {
                path: path.to_path_buf(),
                what: format!(
                    "{} {dtype} voxels after a {data_offset}-byte header (the file is truncated or the header is wrong)",
                    dims_text(&dims)
                ),
                expected: need,
                found: file_size,
            });
        }
    }

    let spacing = match opts.spacing {
        Some(s) => s,
        None => {
            let mut s = [1.0f64; 3];
            for (a, v) in s.iter_mut().enumerate().take(ndim) {
                let p = h.pixdim[a + 1];
                if !(p.is_finite() && p != 0.0) {
                    return Err(LoadError::BadSpacing {
                        path: path.to_path_buf(),
                        reason: format!(
                            "pixdim[{}] (the spacing along {}) is {p}: it must be non-zero and finite; give the spacing explicitly to load this file",
                            a + 1,
                            ["x", "y", "z"][a]
                        ),
                    });
                }
                *v = (p as f64).abs();
            }
            s
        }
    };

    match h.xyzt_units & 7 {
        1 => warnings.push("pixdim is in metres; the spacing is used as given".to_string()),
        3 => warnings.push("pixdim is in micrometres; the spacing is used as given".to_string()),
        _ => {}
    }

    let slope = h.scl_slope as f64;
    let mut inter = h.scl_inter as f64;
    let scaling = if slope == 0.0 {
        None
    } else if !slope.is_finite() {
        warnings.push(format!("scl_slope is {slope}; no scaling applied"));
        None
    } else {
        if !inter.is_finite() {
            warnings.push(format!("scl_inter is {inter}; 0 used"));
            inter = 0.0;
        }
        (slope != 1.0 || inter != 0.0).then_some((slope, inter))
    };

    let info = VolumeInfo {
        format: if compressed {
            VolumeFormat::NiftiGz
        } else {
            VolumeFormat::Nifti
        },
        dims: dims.map(|d| d as usize),
        spacing,
        dtype,
        endian,
        file_size,
        data_offset,
        scaling,
        volumes,
        warnings,
    };
    Ok(Opened {
        info,
        voxels,
        reader,
        compressed,
    })
}
