//! Headerless raw samples, and the byte-to-`f32` conversion every loader shares.

use super::{
    check_count, dims_text, open_file, read_samples, DType, Endian, LoadError, LoadOptions, RawLayout, Samples,
    VolumeFormat, VolumeInfo,
};
use std::io::BufReader;
use std::path::Path;

/// Converts whole samples in `bytes` to `f32`, applying `v * slope + inter`
/// (in f64) when `scale` is set, and appends them to `out`.
pub(crate) fn decode(bytes: &[u8], dtype: DType, endian: Endian, scale: Option<(f64, f64)>, out: &mut Vec<f32>) {
    macro_rules! conv {
        ($t:ty) => {{
            const N: usize = std::mem::size_of::<$t>();
            let it = bytes.chunks_exact(N).map(|c| {
                let mut a = [0u8; N];
                a.copy_from_slice(c);
                match endian {
                    Endian::Little => <$t>::from_le_bytes(a),
                    Endian::Big => <$t>::from_be_bytes(a),
                }
            });
            match scale {
                None => out.extend(it.map(|v| v as f32)),
                Some((s, i)) => out.extend(it.map(|v| (v as f64 * s + i) as f32)),
            }
        }};
    }
    match dtype {
        DType::U8 => conv!(u8),
        DType::I8 => conv!(i8),
        DType::U16 => conv!(u16),
        DType::I16 => conv!(i16),
        DType::U32 => conv!(u32),
        DType::I32 => conv!(i32),
        DType::U64 => conv!(u64),
        DType::I64 => conv!(i64),
        DType::F32 => conv!(f32),
        DType::F64 => conv!(f64),
    }
}

pub(crate) fn probe(path: &Path, opts: &LoadOptions, layout: &RawLayout) -> Result<VolumeInfo, LoadError> {
    let (_, file_size) = open_file(path)?;
    check(path, opts, layout, file_size).map(|(info, _)| info)
}

pub(crate) fn load(path: &Path, opts: &LoadOptions, layout: &RawLayout) -> Result<(VolumeInfo, Samples), LoadError> {
    let (file, file_size) = open_file(path)?;
    let (info, n) = check(path, opts, layout, file_size)?;
    let what = format!("{} {}", dims_text(&layout.dims.map(|d| d as u64)), layout.dtype);
    let mut r = BufReader::new(file);
    let v = read_samples(path, &mut r, n, layout.dtype, layout.endian, None, true, &what)?;
    Ok((info, Samples::C(v)))
}

/// Validates the layout against the limit and the file size (which must be exact).
fn check(
    path: &Path,
    opts: &LoadOptions,
    layout: &RawLayout,
    file_size: u64,
) -> Result<(VolumeInfo, usize), LoadError> {
    let dims = layout.dims.map(|d| d as u64);
    if dims.contains(&0) {
        return Err(LoadError::BadHeader {
            path: path.to_path_buf(),
            reason: format!("raw layout {} has a zero dimension", dims_text(&dims)),
        });
    }
    let (n, bytes) = check_count(path, dims, layout.dtype, opts, file_size)?;
    if bytes != file_size {
        return Err(LoadError::SizeMismatch {
            path: path.to_path_buf(),
            what: format!("{} {} ({})", dims_text(&dims), layout.dtype, layout.endian),
            expected: bytes,
            found: file_size,
        });
    }
    let info = VolumeInfo {
        format: VolumeFormat::Raw,
        dims: layout.dims,
        spacing: opts.spacing.unwrap_or([1.0; 3]),
        dtype: layout.dtype,
        endian: layout.endian,
        file_size,
        data_offset: 0,
        scaling: None,
        volumes: 1,
        warnings: Vec::new(),
    };
    Ok((info, n))
}
