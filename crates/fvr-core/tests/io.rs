//! Volume loaders and image writers: round trips, the bundled real file, and
//! hostile input (every failure is an `Err` naming the file, never a panic).

use fvr_core::io::{
    load_volume, load_volume_with_info, percentile_window, probe, save_image, BitDepth, DType, Endian, ImageFormat,
    LoadError, LoadOptions, RawLayout, SaveError, SaveOptions, VolumeFormat,
};
use fvr_core::Image;

use crate::common;
use common::{encode, gzip};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const COLIN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/colin27_t1.nii.gz");

// ---------------------------------------------------------------- helpers

/// A fresh, empty directory for one test.
fn tmpdir(test: &str) -> PathBuf {
    common::temp_dir("io", test)
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
}

fn opts() -> LoadOptions {
    LoadOptions::default()
}

/// Asserts `r` failed and its message names the file and contains every `needles` item.
#[track_caller]
fn assert_err<T: std::fmt::Debug>(r: Result<T, LoadError>, path: &Path, needles: &[&str]) -> LoadError {
    let e = r.expect_err("expected an error");
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "message {msg:?} does not name {}",
        path.display()
    );
    for n in needles {
        assert!(msg.contains(n), "message {msg:?} does not contain {n:?}");
    }
    e
}

const ALL: [DType; 10] = DType::ALL;

fn nifti_code(d: DType) -> i16 {
    match d {
        DType::U8 => 2,
        DType::I8 => 256,
        DType::I16 => 4,
        DType::U16 => 512,
        DType::I32 => 8,
        DType::U32 => 768,
        DType::I64 => 1024,
        DType::U64 => 1280,
        DType::F32 => 16,
        DType::F64 => 64,
    }
}

/// Test values for voxel (i, j, k): exact in f32, in range for `d`, negative for signed types.
fn value(d: DType, i: usize, j: usize, k: usize) -> f64 {
    let v = (i + 10 * j + 100 * k) as f64;
    match d {
        DType::U8 | DType::U16 | DType::U64 => v,
        DType::I8 | DType::I16 | DType::I64 => v - 60.0,
        DType::U32 => v * 1000.0,
        DType::I32 => v * 1000.0 - 60000.0,
        DType::F32 | DType::F64 => v * 0.25 - 7.5,
    }
}

fn grid(dims: [usize; 3], d: DType) -> Vec<f64> {
    let mut v = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                v.push(value(d, i, j, k));
            }
        }
    }
    v
}

/// A NIfTI-1 header written by hand (348 bytes + the 4-byte extension flag).
#[derive(Clone)]
struct Nii {
    sizeof_hdr: i32,
    dim: [i16; 8],
    datatype: i16,
    bitpix: i16,
    pixdim: [f32; 8],
    vox_offset: f32,
    slope: f32,
    inter: f32,
    xyzt_units: u8,
    magic: [u8; 4],
    big: bool,
}

impl Nii {
    fn new(dims: [i16; 3], d: DType) -> Self {
        Self {
            sizeof_hdr: 348,
            dim: [3, dims[0], dims[1], dims[2], 1, 1, 1, 1],
            datatype: nifti_code(d),
            bitpix: 8 * d.size() as i16,
            pixdim: [1.0, 0.5, 1.25, 2.0, 1.0, 1.0, 1.0, 1.0],
            vox_offset: 352.0,
            slope: 0.0,
            inter: 0.0,
            xyzt_units: 2,
            magic: *b"n+1\0",
            big: false,
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let mut b = vec![0u8; 352];
        let big = self.big;
        let i16b = |v: i16| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let i32b = |v: i32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let f32b = |v: f32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        b[0..4].copy_from_slice(&i32b(self.sizeof_hdr));
        for (n, &d) in self.dim.iter().enumerate() {
            b[40 + 2 * n..42 + 2 * n].copy_from_slice(&i16b(d));
        }
        b[70..72].copy_from_slice(&i16b(self.datatype));
        b[72..74].copy_from_slice(&i16b(self.bitpix));
        for (n, &p) in self.pixdim.iter().enumerate() {
            b[76 + 4 * n..80 + 4 * n].copy_from_slice(&f32b(p));
        }
        b[108..112].copy_from_slice(&f32b(self.vox_offset));
        b[112..116].copy_from_slice(&f32b(self.slope));
        b[116..120].copy_from_slice(&f32b(self.inter));
        b[123] = self.xyzt_units;
        b[344..348].copy_from_slice(&self.magic);
        b
    }

    /// Header followed by `data`.
    fn file(&self, data: &[u8]) -> Vec<u8> {
        let mut b = self.bytes();
        b.extend_from_slice(data);
        b
    }
}

fn check_grid(v: &fvr_core::Volume, dims: [usize; 3], d: DType) {
    assert_eq!(v.dims(), dims);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                assert_eq!(v.get(i, j, k), value(d, i, j, k) as f32, "{d} voxel ({i},{j},{k})");
            }
        }
    }
}

/// An npy file written by hand (for big-endian and odd headers).
fn npy_bytes(header_dict: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header_dict.to_string();
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(h.len() as u16).to_le_bytes());
    b.extend_from_slice(h.as_bytes());
    b.extend_from_slice(data);
    b
}

// ---------------------------------------------------------------- NIfTI

#[test]
fn nifti_round_trip_every_dtype_both_endians() {
    let dir = tmpdir("nifti_rt");
    let dims = [4usize, 3, 2];
    for d in ALL {
        for big in [false, true] {
            let mut h = Nii::new([4, 3, 2], d);
            h.big = big;
            let p = dir.join(format!("v_{d}_{big}.nii"));
            write(&p, &h.file(&encode(&grid(dims, d), d, big)));
            let (v, info) = load_volume_with_info(&p, &opts()).unwrap();
            check_grid(&v, dims, d);
            assert_eq!(v.spacing(), [0.5, 1.25, 2.0]);
            assert_eq!(info.dtype, d);
            assert_eq!(info.endian, if big { Endian::Big } else { Endian::Little });
            assert_eq!(info.format, VolumeFormat::Nifti);
            assert!(info.warnings.is_empty(), "{:?}", info.warnings);
        }
    }
}

#[test]
fn nifti_gz_round_trip_with_scaling() {
    let dir = tmpdir("nifti_gz");
    let dims = [4usize, 3, 2];
    let mut h = Nii::new([4, 3, 2], DType::I16);
    h.slope = 0.5;
    h.inter = -3.0;
    let p = dir.join("s.nii.gz");
    write(&p, &gzip(&h.file(&encode(&grid(dims, DType::I16), DType::I16, false))));
    let (v, info) = load_volume_with_info(&p, &opts()).unwrap();
    assert_eq!(info.format, VolumeFormat::NiftiGz);
    assert_eq!(info.scaling, Some((0.5, -3.0)));
    assert_eq!(v.dims(), dims);
    for k in 0..2 {
        for j in 0..3 {
            for i in 0..4 {
                let want = value(DType::I16, i, j, k) * 0.5 - 3.0;
                assert_eq!(v.get(i, j, k), want as f32);
            }
        }
    }
    // slope 0 means "no scaling"; the intercept alone is then ignored.
    h.slope = 0.0;
    h.inter = 100.0;
    write(&p, &gzip(&h.file(&encode(&grid(dims, DType::I16), DType::I16, false))));
    let (v, info) = load_volume_with_info(&p, &opts()).unwrap();
    assert_eq!(info.scaling, None);
    check_grid(&v, dims, DType::I16);
}

#[test]
fn nifti_details_pixdim_abs_extension_offset_4d_2d_override() {
    let dir = tmpdir("nifti_details");
    let dims = [4usize, 3, 2];
    let data = encode(&grid(dims, DType::F32), DType::F32, false);

    // Negative pixdim: its absolute value; data after header extensions at vox_offset 400.
    let mut h = Nii::new([4, 3, 2], DType::F32);
    h.pixdim[2] = -1.25;
    h.vox_offset = 400.0;
    let mut f = h.bytes();
    f.resize(400, 7);
    f.extend_from_slice(&data);
    let p = dir.join("ext.nii");
    write(&p, &f);
    let v = load_volume(&p, &opts()).unwrap();
    assert_eq!(v.spacing(), [0.5, 1.25, 2.0]);
    check_grid(&v, dims, DType::F32);

    // 4D: the first volume, with a warning.
    let mut h = Nii::new([4, 3, 2], DType::F32);
    h.dim[0] = 4;
    h.dim[4] = 3;
    let mut all = data.clone();
    all.extend(encode(&vec![99.0; 48], DType::F32, false));
    let p = dir.join("four.nii");
    write(&p, &h.file(&all));
    let (v, info) = load_volume_with_info(&p, &opts()).unwrap();
    check_grid(&v, dims, DType::F32);
    assert_eq!(info.volumes, 3);
    assert!(info.warnings.iter().any(|w| w.contains("first")), "{:?}", info.warnings);

    // 2D: one slice, z spacing 1 whatever pixdim[3] says.
    let mut h = Nii::new([4, 3, 0], DType::F32);
    h.dim[0] = 2;
    h.pixdim[3] = 0.0;
    let p = dir.join("two.nii");
    write(&p, &h.file(&data[..4 * 12]));
    let v = load_volume(&p, &opts()).unwrap();
    assert_eq!(v.dims(), [4, 3, 1]);
    assert_eq!(v.spacing(), [0.5, 1.25, 1.0]);

    // Zero pixdim is refused, naming it; an explicit spacing overrides it.
    let mut h = Nii::new([4, 3, 2], DType::F32);
    h.pixdim[2] = 0.0;
    let p = dir.join("zero_pixdim.nii");
    write(&p, &h.file(&data));
    assert_err(load_volume(&p, &opts()), &p, &["pixdim[2]", "spacing"]);
    h.pixdim[2] = f32::NAN;
    write(&p, &h.file(&data));
    assert_err(load_volume(&p, &opts()), &p, &["pixdim[2]", "NaN"]);
    let o = LoadOptions {
        spacing: Some([2.0, 3.0, 4.0]),
        ..opts()
    };
    let v = load_volume(&p, &o).unwrap();
    assert_eq!(v.spacing(), [2.0, 3.0, 4.0]);
    // A bad override is refused.
    let o = LoadOptions {
        spacing: Some([2.0, -3.0, 4.0]),
        ..opts()
    };
    assert_err(load_volume(&p, &o), &p, &["spacing"]);

    // A misnamed gzip file is still read (by its magic bytes), with a warning.
    let p = dir.join("actually_gz.nii");
    write(&p, &gzip(&Nii::new([4, 3, 2], DType::F32).file(&data)));
    let (v, info) = load_volume_with_info(&p, &opts()).unwrap();
    check_grid(&v, dims, DType::F32);
    assert_eq!(info.format, VolumeFormat::NiftiGz);
    assert!(!info.warnings.is_empty());
}

#[test]
fn probe_reads_the_header_only() {
    let dir = tmpdir("probe");
    let h = Nii::new([40, 30, 20], DType::U16);
    let noise: Vec<u8> = (0..40 * 30 * 20 * 2u32)
        .map(|v| (v.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let full = gzip(&h.file(&noise));
    // Drop the compressed tail: the header is intact, the data is not.
    let p = dir.join("cut.nii.gz");
    write(&p, &full[..full.len() / 2]);
    let info = probe(&p, &opts()).unwrap();
    assert_eq!(info.dims, [40, 30, 20]);
    assert_eq!(info.dtype, DType::U16);
    assert_eq!(info.spacing, [0.5, 1.25, 2.0]);
    assert_eq!(info.file_size, (full.len() / 2) as u64);
    assert!(info.to_string().contains("40x30x20 uint16"), "{info}");
    // Loading reads the data and finds it missing.
    assert_err(load_volume(&p, &opts()), &p, &[]);
}

#[test]
fn colin27_real_file() {
    let p = Path::new(COLIN);
    let info = probe(p, &opts()).unwrap();
    assert_eq!(info.format, VolumeFormat::NiftiGz);
    assert_eq!(info.dims, [181, 217, 181]);
    assert_eq!(info.dtype, DType::U8);
    assert_eq!(info.spacing, [1.0, 1.0, 1.0]);
    assert_eq!(info.file_size, std::fs::metadata(p).unwrap().len());
    let (v, info2) = load_volume_with_info(p, &opts()).unwrap();
    assert_eq!(info2.dims, info.dims);
    assert_eq!(v.dims(), [181, 217, 181]);
    assert_eq!(v.spacing(), [1.0, 1.0, 1.0]);
    assert_eq!(v.value_range(), (0.0, 254.0));
    // A head: the centre is tissue, the corner is air.
    assert!(v.get(90, 108, 90) > 0.0);
    assert_eq!(v.get(0, 0, 0), 0.0);
}

// ---------------------------------------------------------------- npy

#[test]
fn npy_c_and_fortran_order_several_dtypes() {
    use ndarray::Array3;
    use ndarray_npy::WriteNpyExt;
    let dir = tmpdir("npy_rt");
    let dims = [4usize, 3, 2];
    macro_rules! case {
        ($t:ty, $d:expr) => {{
            let d: DType = $d;
            let arr = Array3::from_shape_fn((dims[2], dims[1], dims[0]), |(k, j, i)| value(d, i, j, k) as $t);
            // C order.
            let p = dir.join(format!("c_{d}.npy"));
            arr.write_npy(std::fs::File::create(&p).unwrap()).unwrap();
            let (v, info) = load_volume_with_info(&p, &opts()).unwrap();
            assert_eq!(info.dtype, d);
            assert_eq!(v.spacing(), [1.0; 3]);
            check_grid(&v, dims, d);
            // Fortran order: same logical array, memory order reversed.
            let fort = arr.t().as_standard_layout().to_owned();
            let fview = fort.t();
            assert!(!fview.is_standard_layout());
            let p = dir.join(format!("f_{d}.npy"));
            fview.write_npy(std::fs::File::create(&p).unwrap()).unwrap();
            let head = std::fs::read(&p).unwrap();
            assert!(String::from_utf8_lossy(&head[..128]).contains("'fortran_order': True"));
            let v = load_volume(&p, &opts()).unwrap();
            check_grid(&v, dims, d);
        }};
    }
    case!(f32, DType::F32);
    case!(f64, DType::F64);
    case!(u8, DType::U8);
    case!(i8, DType::I8);
    case!(i16, DType::I16);
    case!(u16, DType::U16);
    case!(i32, DType::I32);
    case!(u32, DType::U32);
    case!(i64, DType::I64);

    // Spacing comes from the options.
    let p = dir.join("c_float32.npy");
    let v = load_volume(
        &p,
        &LoadOptions {
            spacing: Some([0.5, 0.5, 3.0]),
            ..opts()
        },
    )
    .unwrap();
    assert_eq!(v.spacing(), [0.5, 0.5, 3.0]);
}

#[test]
fn npy_big_endian_and_header_variants() {
    let dir = tmpdir("npy_be");
    let dims = [4usize, 3, 2];
    for (descr, d) in [
        (">f4", DType::F32),
        (">i2", DType::I16),
        (">f8", DType::F64),
        ("|u1", DType::U8),
    ] {
        let p = dir.join(format!("be_{d}.npy"));
        let hdr = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': (2, 3, 4), }}");
        write(&p, &npy_bytes(&hdr, &encode(&grid(dims, d), d, true)));
        let v = load_volume(&p, &opts()).unwrap();
        check_grid(&v, dims, d);
    }
    // Double quotes, other key order, no trailing comma, Python 2 longs.
    let p = dir.join("odd.npy");
    let hdr = "{\"shape\": (2L, 3L, 4L), \"fortran_order\": False, \"descr\": \"<f4\"}";
    write(&p, &npy_bytes(hdr, &encode(&grid(dims, DType::F32), DType::F32, false)));
    check_grid(&load_volume(&p, &opts()).unwrap(), dims, DType::F32);
}

// ---------------------------------------------------------------- raw

#[test]
fn raw_both_endians() {
    let dir = tmpdir("raw");
    let dims = [4usize, 3, 2];
    for d in ALL {
        for endian in [Endian::Little, Endian::Big] {
            let p = dir.join(format!("v_{d}_{endian}.raw"));
            write(&p, &encode(&grid(dims, d), d, endian == Endian::Big));
            let o = LoadOptions {
                raw: Some(RawLayout { dims, dtype: d, endian }),
                spacing: Some([1.0, 2.0, 3.0]),
                ..opts()
            };
            let (v, info) = load_volume_with_info(&p, &o).unwrap();
            check_grid(&v, dims, d);
            assert_eq!(v.spacing(), [1.0, 2.0, 3.0]);
            assert_eq!(info.format, VolumeFormat::Raw);
            assert_eq!(probe(&p, &o).unwrap().dims, dims);
        }
    }
    // Without spacing: 1.
    let p = dir.join("v_uint8_little-endian.raw");
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims,
            dtype: DType::U8,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_eq!(load_volume(&p, &o).unwrap().spacing(), [1.0; 3]);
}

#[test]
fn raw_size_mismatch_and_layout_errors() {
    let dir = tmpdir("raw_bad");
    let p = dir.join("x.raw");
    write(&p, &[0u8; 1000]);
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims: [64, 64, 64],
            dtype: DType::U16,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_err(
        load_volume(&p, &o),
        &p,
        &["expected 524288 bytes for 64x64x64 uint16", "found 1000"],
    );
    assert_err(probe(&p, &o), &p, &["found 1000"]);
    // Too long is a mismatch too (no silent header skipping).
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims: [10, 10, 5],
            dtype: DType::U8,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_err(load_volume(&p, &o), &p, &["expected 500 bytes", "found 1000"]);
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims: [10, 0, 5],
            dtype: DType::U8,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_err(load_volume(&p, &o), &p, &["zero"]);
    // No layout: the extension alone is not enough.
    assert_err(load_volume(&p, &opts()), &p, &["raw", "layout"]);
}

#[test]
fn dtype_and_endian_parse() {
    for (s, d) in [
        ("u8", DType::U8),
        ("uint8", DType::U8),
        ("i8", DType::I8),
        ("int8", DType::I8),
        ("u16", DType::U16),
        ("uint16", DType::U16),
        ("i16", DType::I16),
        ("int16", DType::I16),
        ("u32", DType::U32),
        ("i32", DType::I32),
        ("int32", DType::I32),
        ("f32", DType::F32),
        ("float32", DType::F32),
        ("Float32", DType::F32),
        ("f64", DType::F64),
        ("float64", DType::F64),
        ("i64", DType::I64),
    ] {
        assert_eq!(s.parse::<DType>().unwrap(), d, "{s}");
    }
    for d in ALL {
        assert_eq!(d.to_string().parse::<DType>().unwrap(), d);
    }
    let e = "complex64".parse::<DType>().unwrap_err().to_string();
    assert!(e.contains("complex64") && e.contains("u16"), "{e}");
    assert_eq!("le".parse::<Endian>().unwrap(), Endian::Little);
    assert_eq!("Big".parse::<Endian>().unwrap(), Endian::Big);
    assert!("middle".parse::<Endian>().is_err());
}

// ---------------------------------------------------------------- hostile input

#[test]
fn hostile_nifti_headers() {
    let dir = tmpdir("hostile_nifti");
    let data = encode(&grid([4, 3, 2], DType::F32), DType::F32, false);
    let good = Nii::new([4, 3, 2], DType::F32);
    let p = dir.join("bad.nii");

    // Truncated data.
    let f = good.file(&data);
    write(&p, &f[..f.len() - 10]);
    assert_err(load_volume(&p, &opts()), &p, &["expected 448 bytes", "found 438"]);
    // Truncated header.
    write(&p, &f[..100]);
    assert_err(load_volume(&p, &opts()), &p, &["header", "found 100"]);
    // Empty file.
    write(&p, &[]);
    assert_err(load_volume(&p, &opts()), &p, &["found 0"]);
    // Wrong magic.
    let mut h = good.clone();
    h.magic = *b"abcd";
    write(&p, &h.file(&data));
    assert_err(load_volume(&p, &opts()), &p, &["magic"]);
    // A .hdr/.img pair header.
    h.magic = *b"ni1\0";
    write(&p, &h.file(&data));
    assert_err(load_volume(&p, &opts()), &p, &["ni1", ".hdr/.img"]);
    // Not a header at all.
    write(&p, &[b'x'; 600]);
    assert_err(load_volume(&p, &opts()), &p, &["sizeof_hdr"]);
    // NIfTI-2.
    let mut h = good.clone();
    h.sizeof_hdr = 540;
    write(&p, &h.file(&data));
    assert_err(load_volume(&p, &opts()), &p, &["NIfTI-2"]);
    // Zero, negative, and out-of-range dims.
    for (idx, val, needle) in [
        (2usize, 0i16, "dim[2] = 0"),
        (3, -5, "dim[3] = -5"),
        (0, 0, "dim[0] = 0"),
        (0, 8, "dim[0]"),
    ] {
        let mut h = good.clone();
        h.dim[idx] = val;
        write(&p, &h.file(&data));
        assert_err(load_volume(&p, &opts()), &p, &[needle]);
        assert_err(probe(&p, &opts()), &p, &[needle]);
    }
    // vox_offset inside the header or fractional.
    for off in [0.0f32, 100.0, 352.5, f32::NAN] {
        let mut h = good.clone();
        h.vox_offset = off;
        write(&p, &h.file(&data));
        assert_err(load_volume(&p, &opts()), &p, &["vox_offset"]);
    }
    // vox_offset far past the end.
    let mut h = good.clone();
    h.vox_offset = 1.0e12;
    write(&p, &h.file(&data));
    assert_err(load_volume(&p, &opts()), &p, &["found 448"]);
    // Unsupported data types.
    for (code, needle) in [
        (32i16, "Complex64"),
        (128, "Rgb24"),
        (1536, "Float128"),
        (3, "not a valid code"),
    ] {
        let mut h = good.clone();
        h.datatype = code;
        write(&p, &h.file(&data));
        assert_err(load_volume(&p, &opts()), &p, &["unsupported data type", needle]);
    }
}

#[test]
fn absurd_sizes_are_refused_before_allocating() {
    let dir = tmpdir("absurd");
    let t = Instant::now();
    // NIfTI dims are int16: the largest claim is 32767^3 float64 voxels, in a 352-byte file.
    let mut h = Nii::new([32767, 32767, 32767], DType::F64);
    h.bitpix = 64;
    let p = dir.join("huge.nii");
    write(&p, &h.bytes());
    assert_err(
        load_volume(&p, &opts()),
        &p,
        &["32767x32767x32767", "35181150961663 voxels", "limit", "352 bytes"],
    );
    let p = dir.join("huge.nii.gz");
    write(&p, &gzip(&h.bytes()));
    assert_err(load_volume(&p, &opts()), &p, &["limit"]);
    // Within the limit but far more than the file holds: the plain file is
    // checked against its size, the gzip stream fails when it runs out.
    let h = Nii::new([1000, 1000, 1000], DType::F32);
    let p = dir.join("big.nii");
    write(&p, &h.file(&[0u8; 1000]));
    assert_err(
        load_volume(&p, &opts()),
        &p,
        &["expected 4000000352 bytes", "found 1352"],
    );
    let p = dir.join("big.nii.gz");
    write(&p, &gzip(&h.file(&[0u8; 1000])));
    assert_err(
        load_volume(&p, &opts()),
        &p,
        &["expected 4000000000 bytes", "found 1000", "ends early"],
    );
    // A lower limit is honoured.
    let p = dir.join("small.nii");
    write(&p, &Nii::new([4, 3, 2], DType::U8).file(&[0u8; 24]));
    assert_err(
        load_volume(
            &p,
            &LoadOptions {
                max_voxels: 23,
                ..opts()
            },
        ),
        &p,
        &["24 voxels", "limit of 23"],
    );
    assert!(load_volume(
        &p,
        &LoadOptions {
            max_voxels: 24,
            ..opts()
        }
    )
    .is_ok());
    // npy: 10^5 cubed, and a shape whose product overflows u64.
    let p = dir.join("huge.npy");
    write(
        &p,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (100000, 100000, 100000), }",
            &[],
        ),
    );
    assert_err(load_volume(&p, &opts()), &p, &["100000x100000x100000", "limit"]);
    write(
        &p,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (18446744073709551615, 18446744073709551615, 2), }",
            &[],
        ),
    );
    assert_err(load_volume(&p, &opts()), &p, &["limit"]);
    write(
        &p,
        &npy_bytes(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1000, 1000, 1000), }",
            &[0u8; 64],
        ),
    );
    assert_err(
        load_volume(&p, &opts()),
        &p,
        &["expected 4000000128 bytes", "found 192"],
    );
    // raw: 10^5 cubed.
    let p = dir.join("huge.raw");
    write(&p, &[0u8; 16]);
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims: [100_000; 3],
            dtype: DType::F64,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_err(load_volume(&p, &o), &p, &["limit"]);
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims: [usize::MAX; 3],
            dtype: DType::F64,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_err(load_volume(&p, &o), &p, &["limit"]);
    assert!(t.elapsed() < Duration::from_secs(5), "refusals took {:?}", t.elapsed());
}

#[test]
fn gzip_ending_early_or_corrupt() {
    let dir = tmpdir("gzip_cut");
    let h = Nii::new([16, 16, 16], DType::I16);
    let vals: Vec<f64> = (0..4096).map(|v| ((v * 7919) % 3001) as f64).collect();
    let full = gzip(&h.file(&encode(&vals, DType::I16, false)));
    let p = dir.join("cut.nii.gz");
    for cut in [full.len() - 4, full.len() - 9, full.len() / 2, 200, 20, 11, 2] {
        write(&p, &full[..cut]);
        let e = assert_err(load_volume(&p, &opts()), &p, &[]);
        eprintln!("cut at {cut}: {e}");
    }
    // Flipped bytes in the deflate stream.
    let mut bad = full.clone();
    for b in &mut bad[40..60] {
        *b ^= 0x5a;
    }
    write(&p, &bad);
    if let Err(e) = load_volume(&p, &opts()) {
        assert!(e.to_string().contains(&p.display().to_string()));
    }
    // The intact file loads.
    write(&p, &full);
    let v = load_volume(&p, &opts()).unwrap();
    assert_eq!(v.get(5, 0, 0), vals[5] as f32);
}

#[test]
fn non_finite_voxels_are_named() {
    let dir = tmpdir("nonfinite");
    let dims = [4usize, 3, 2];
    let mut vals = grid(dims, DType::F32);
    vals[2 + 4 * (1 + 3)] = f64::NAN; // (i=2, j=1, k=1)
    let p = dir.join("nan.nii");
    write(
        &p,
        &Nii::new([4, 3, 2], DType::F32).file(&encode(&vals, DType::F32, false)),
    );
    assert_err(load_volume(&p, &opts()), &p, &["i=2, j=1, k=1", "NaN"]);
    // Infinity in an npy.
    let mut vals = grid(dims, DType::F64);
    vals[3] = f64::NEG_INFINITY;
    let p = dir.join("inf.npy");
    write(
        &p,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3, 4), }",
            &encode(&vals, DType::F64, false),
        ),
    );
    assert_err(load_volume(&p, &opts()), &p, &["i=3, j=0, k=0", "-inf"]);
    // A finite float64 beyond f32 range becomes infinite: refused too.
    let mut vals = grid(dims, DType::F64);
    vals[0] = 1e300;
    write(
        &p,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3, 4), }",
            &encode(&vals, DType::F64, false),
        ),
    );
    assert_err(load_volume(&p, &opts()), &p, &["i=0, j=0, k=0", "inf"]);
}

#[test]
fn hostile_npy_headers() {
    let dir = tmpdir("hostile_npy");
    let p = dir.join("bad.npy");
    let data = encode(&grid([4, 3, 2], DType::F32), DType::F32, false);
    let cases: [(&str, &str); 9] = [
        (
            "{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }",
            "2 dimensions",
        ),
        ("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 0, 4), }", "zero"),
        (
            "{'descr': '<c8', 'fortran_order': False, 'shape': (2, 3, 4), }",
            "unsupported data type",
        ),
        (
            "{'descr': '|b1', 'fortran_order': False, 'shape': (2, 3, 4), }",
            "unsupported data type",
        ),
        (
            "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (2, 3, 4), }",
            "structured",
        ),
        ("{'descr': '<f4', 'shape': (2, 3, 4), }", "fortran_order"),
        (
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2, -3, 4), }",
            "negative",
        ),
        (
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 4)",
            "expected",
        ),
        ("((((((((((((((((((((((((((((((((((((((((((((((((((", "deep"),
    ];
    for (hdr, needle) in cases {
        write(&p, &npy_bytes(hdr, &data));
        assert_err(load_volume(&p, &opts()), &p, &[needle]);
    }
    // Bad magic, bad version, truncated header, header length past the end.
    write(&p, b"NUMPY\x01\x00\x10\x00{}");
    assert_err(load_volume(&p, &opts()), &p, &["magic"]);
    write(&p, b"\x93NUMPY\x09\x00\x10\x00{}");
    assert_err(load_volume(&p, &opts()), &p, &["version 9.0"]);
    write(&p, b"\x93NUMPY\x01");
    assert_err(load_volume(&p, &opts()), &p, &["magic"]);
    write(&p, b"\x93NUMPY\x02\x00\xff\xff\xff\xff{}");
    assert_err(load_volume(&p, &opts()), &p, &["header length"]);
    // Truncated data.
    let f = npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 4), }", &data);
    write(&p, &f[..f.len() - 1]);
    assert_err(load_volume(&p, &opts()), &p, &["expected 224 bytes", "found 223"]);
}

#[test]
fn paths_that_are_not_volume_files() {
    let dir = tmpdir("paths");
    let missing = dir.join("missing.nii");
    assert_err(load_volume(&missing, &opts()), &missing, &["cannot open"]);
    assert_err(probe(&missing, &opts()), &missing, &["cannot open"]);
    let d = dir.join("folder.nii");
    std::fs::create_dir_all(&d).unwrap();
    assert_err(load_volume(&d, &opts()), &d, &["directory"]);
    let o = LoadOptions {
        raw: Some(RawLayout {
            dims: [1, 1, 1],
            dtype: DType::U8,
            endian: Endian::Little,
        }),
        ..opts()
    };
    assert_err(load_volume(&dir, &o), &dir, &["directory"]);
    let txt = dir.join("notes.txt");
    write(&txt, b"hello");
    assert_err(load_volume(&txt, &opts()), &txt, &["unknown volume format", ".nii"]);
}

/// Every prefix and many single-byte corruptions of valid files: errors, never panics.
#[test]
fn mutated_files_never_panic() {
    let dir = tmpdir("mutate");
    let dims = [4usize, 3, 2];
    let nii = Nii::new([4, 3, 2], DType::I16).file(&encode(&grid(dims, DType::I16), DType::I16, false));
    let npy = npy_bytes(
        "{'descr': '<i2', 'fortran_order': False, 'shape': (2, 3, 4), }",
        &encode(&grid(dims, DType::I16), DType::I16, false),
    );
    let gz = gzip(&nii);
    let cases = [("m.nii", nii), ("m.npy", npy), ("m.nii.gz", gz)];
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for (name, good) in &cases {
        let p = dir.join(name);
        for cut in 0..good.len() {
            write(&p, &good[..cut]);
            assert!(load_volume(&p, &opts()).is_err(), "{name} cut at {cut} loaded");
        }
        for _ in 0..400 {
            let mut m = good.clone();
            for _ in 0..1 + rnd() % 3 {
                let at = (rnd() % m.len() as u64) as usize;
                m[at] = rnd() as u8;
            }
            write(&p, &m);
            if let Err(e) = load_volume(&p, &opts()) {
                assert!(e.to_string().contains(&p.display().to_string()), "{e}");
            }
            let _ = probe(&p, &opts());
        }
    }
}

// ---------------------------------------------------------------- image writers

fn ramp(w: usize, h: usize) -> Image {
    Image::from_vec(w, h, (0..w * h).map(|v| v as f32 * 1.5 - 3.0).collect())
}

fn no_temp_files(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp-"), "temporary file {name} left behind");
    }
}

#[test]
fn png_8_and_16_bit_follow_the_window() {
    let dir = tmpdir("png");
    let img = ramp(5, 4); // -3 .. 25.5
    let (lo, hi) = (0.0f32, 20.0f32);
    let expect = |v: f32, max: f64| (((v as f64 - lo as f64) / (hi as f64 - lo as f64)).clamp(0.0, 1.0) * max).round();

    let p = dir.join("a.png");
    let o = SaveOptions {
        window: Some((lo, hi)),
        ..Default::default()
    };
    let s = save_image(&img, &p, &o).unwrap();
    assert_eq!(s.window, Some((lo, hi)));
    assert_eq!(s.format, ImageFormat::Png);
    assert_eq!(s.bit_depth, Some(BitDepth::Eight));
    assert_eq!(s.bytes, std::fs::metadata(&p).unwrap().len());
    let back = image::ImageReader::open(&p).unwrap().decode().unwrap();
    let g = back.as_luma8().expect("8-bit grey");
    assert_eq!((g.width(), g.height()), (5, 4));
    for r in 0..4 {
        for c in 0..5 {
            assert_eq!(
                g.get_pixel(c as u32, r as u32).0[0] as f64,
                expect(img.get(c, r), 255.0),
                "({c},{r})"
            );
        }
    }

    let p = dir.join("b.PNG");
    let o = SaveOptions {
        window: Some((lo, hi)),
        bit_depth: BitDepth::Sixteen,
        ..Default::default()
    };
    save_image(&img, &p, &o).unwrap();
    let back = image::ImageReader::open(&p)
        .unwrap()
        .with_guessed_format()
        .unwrap()
        .decode()
        .unwrap();
    let g = back.as_luma16().expect("16-bit grey");
    for r in 0..4 {
        for c in 0..5 {
            assert_eq!(
                g.get_pixel(c as u32, r as u32).0[0] as f64,
                expect(img.get(c, r), 65535.0),
                "({c},{r})"
            );
        }
    }

    // Gamma 2: sqrt of the unit value.
    let p = dir.join("g.png");
    let o = SaveOptions {
        window: Some((lo, hi)),
        gamma: 2.0,
        ..Default::default()
    };
    save_image(&img, &p, &o).unwrap();
    let back = image::ImageReader::open(&p).unwrap().decode().unwrap();
    let g = back.as_luma8().unwrap();
    let v = img.get(2, 1);
    let t = ((v - lo) / (hi - lo)) as f64;
    assert_eq!(g.get_pixel(2, 1).0[0] as f64, (t.sqrt() * 255.0).round());

    // Default window: the percentiles of the finite values; NaN is black, inf clamps.
    let mut data = img.data().to_vec();
    data[0] = f32::NAN;
    data[1] = f32::INFINITY;
    let img2 = Image::from_vec(5, 4, data.clone());
    let p = dir.join("auto.png");
    let s = save_image(&img2, &p, &SaveOptions::default()).unwrap();
    assert_eq!(s.window, Some(percentile_window(&data, 0.5, 99.5)));
    let back = image::ImageReader::open(&p).unwrap().decode().unwrap();
    let g = back.as_luma8().unwrap();
    assert_eq!(g.get_pixel(0, 0).0[0], 0);
    assert_eq!(g.get_pixel(1, 0).0[0], 255);
    no_temp_files(&dir);
}

#[test]
fn exr_and_npy_are_exact() {
    use ndarray::Array2;
    use ndarray_npy::ReadNpyExt;
    let dir = tmpdir("exact");
    let mut data: Vec<f32> = (0..7 * 3).map(|v| (v as f32 * 0.37 - 2.0).powi(3)).collect();
    data[4] = 1e-30;
    data[5] = -3.4e38;
    data[6] = f32::MIN_POSITIVE / 8.0;
    let img = Image::from_vec(7, 3, data.clone());

    let p = dir.join("x.exr");
    let s = save_image(&img, &p, &SaveOptions::default()).unwrap();
    assert_eq!(s.format, ImageFormat::Exr);
    assert_eq!(s.window, None);
    let back = exr::prelude::read_first_flat_layer_from_file(&p).unwrap();
    let layer = &back.layer_data;
    assert_eq!((layer.size.width(), layer.size.height()), (7, 3));
    assert_eq!(layer.channel_data.list.len(), 1);
    let ch = &layer.channel_data.list[0];
    assert_eq!(ch.name.to_string(), "Y");
    match &ch.sample_data {
        exr::prelude::FlatSamples::F32(v) => {
            assert_eq!(v.len(), data.len());
            for (a, b) in v.iter().zip(&data) {
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
        other => panic!("expected f32 samples, got {other:?}"),
    }

    let p = dir.join("x.npy");
    let s = save_image(&img, &p, &SaveOptions::default()).unwrap();
    assert_eq!(s.format, ImageFormat::Npy);
    let arr = Array2::<f32>::read_npy(std::fs::File::open(&p).unwrap()).unwrap();
    assert_eq!(arr.dim(), (3, 7));
    for r in 0..3 {
        for c in 0..7 {
            assert_eq!(arr[[r, c]].to_bits(), img.get(c, r).to_bits());
        }
    }
    no_temp_files(&dir);
}

#[test]
fn failed_writes_leave_nothing() {
    let dir = tmpdir("failed_writes");
    let img = ramp(4, 4);
    let o = SaveOptions::default();

    // Missing directory.
    let p = dir.join("nope").join("a.png");
    let e = save_image(&img, &p, &o).unwrap_err();
    assert!(matches!(e, SaveError::Io { .. }), "{e:?}");
    assert!(e.to_string().contains(&p.display().to_string()), "{e}");
    assert!(!p.exists());

    // Target is a directory: the temp file is written, the rename fails, and it is removed.
    for name in ["d.png", "d.exr", "d.npy"] {
        let p = dir.join(name);
        std::fs::create_dir_all(&p).unwrap();
        let e = save_image(&img, &p, &o).unwrap_err();
        assert!(e.to_string().contains(&p.display().to_string()), "{e}");
        assert!(p.is_dir());
        no_temp_files(&dir);
    }

    // Read-only directory (skipped where permissions do not bind, e.g. as root).
    let ro = dir.join("ro");
    std::fs::create_dir_all(&ro).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        let probe_file = ro.join("probe");
        if std::fs::write(&probe_file, b"x").is_err() {
            let p = ro.join("a.png");
            let e = save_image(&img, &p, &o).unwrap_err();
            assert!(e.to_string().contains(&p.display().to_string()), "{e}");
            assert!(!p.exists());
            no_temp_files(&ro);
        } else {
            let _ = std::fs::remove_file(&probe_file);
            eprintln!("read-only directory is writable here (root?); that case is skipped");
        }
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    // Unknown extension, bad options, empty image: nothing is created.
    let p = dir.join("a.jpg");
    assert!(matches!(save_image(&img, &p, &o), Err(SaveError::UnknownFormat { .. })));
    assert!(!p.exists());
    let p = dir.join("w.png");
    for bad in [
        SaveOptions {
            window: Some((2.0, 1.0)),
            ..Default::default()
        },
        SaveOptions {
            window: Some((f32::NAN, 1.0)),
            ..Default::default()
        },
        SaveOptions {
            gamma: 0.0,
            ..Default::default()
        },
        SaveOptions {
            percentiles: (50.0, 20.0),
            ..Default::default()
        },
    ] {
        let e = save_image(&img, &p, &bad).unwrap_err();
        assert!(matches!(e, SaveError::BadOptions { .. }), "{e:?}");
        assert!(e.to_string().contains(&p.display().to_string()));
        assert!(!p.exists());
    }
    let e = save_image(&Image::new(0, 3), &p, &o).unwrap_err();
    assert!(matches!(e, SaveError::EmptyImage { .. }), "{e:?}");
    assert!(!p.exists());

    // Overwriting replaces the file completely.
    let p = dir.join("over.npy");
    save_image(&ramp(8, 8), &p, &o).unwrap();
    save_image(&ramp(2, 2), &p, &o).unwrap();
    let arr = <ndarray::Array2<f32> as ndarray_npy::ReadNpyExt>::read_npy(std::fs::File::open(&p).unwrap()).unwrap();
    assert_eq!(arr.dim(), (2, 2));
    no_temp_files(&dir);
}

#[test]
fn percentile_window_edge_cases() {
    // Ordinary: interpolated percentiles.
    let v: Vec<f32> = (0..=100).map(|x| x as f32).collect();
    assert_eq!(percentile_window(&v, 0.0, 100.0), (0.0, 100.0));
    assert_eq!(percentile_window(&v, 10.0, 90.0), (10.0, 90.0));
    assert_eq!(percentile_window(&v, 0.5, 99.5), (0.5, 99.5));
    // NaN and infinities are ignored.
    let mut w = v.clone();
    w.extend([f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
    assert_eq!(percentile_window(&w, 10.0, 90.0), (10.0, 90.0));
    // Constant images: finite, lo < hi, the value maps to mid grey.
    for c in [0.0f32, 5.0, -7.0, 1e-30, 3.0e38, -3.0e38] {
        let (lo, hi) = percentile_window(&[c; 50], 0.5, 99.5);
        assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{c}: ({lo}, {hi})");
        let t = (c as f64 - lo as f64) / (hi as f64 - lo as f64);
        assert!((0.0..=1.0).contains(&t), "{c}: t = {t}");
        if c.abs() < 1e30 {
            assert!((t - 0.5).abs() < 1e-6, "{c}: t = {t}");
        }
    }
    // Constant with NaN around it, all NaN, empty.
    let mut m = vec![f32::NAN; 10];
    m.extend([4.0; 3]);
    let (lo, hi) = percentile_window(&m, 0.5, 99.5);
    assert!(lo < 4.0 && 4.0 < hi);
    assert_eq!(percentile_window(&[f32::NAN; 8], 0.5, 99.5), (0.0, 1.0));
    assert_eq!(percentile_window(&[], 0.5, 99.5), (0.0, 1.0));
    // Mostly one value: the percentiles coincide, the full range is used.
    let mut s = vec![0.0f32; 1000];
    s[3] = 9.0;
    assert_eq!(percentile_window(&s, 0.5, 99.5), (0.0, 9.0));

    // Saving such images works and gives mid grey / no NaN.
    let dir = tmpdir("pwin_save");
    let p = dir.join("c.png");
    save_image(&Image::from_vec(3, 2, vec![5.0; 6]), &p, &SaveOptions::default()).unwrap();
    let g = image::ImageReader::open(&p).unwrap().decode().unwrap();
    assert!(g
        .as_luma8()
        .unwrap()
        .pixels()
        .all(|px| px.0[0] == 128 || px.0[0] == 127));
    let p = dir.join("n.png");
    save_image(&Image::from_vec(2, 2, vec![f32::NAN; 4]), &p, &SaveOptions::default()).unwrap();
    let g = image::ImageReader::open(&p).unwrap().decode().unwrap();
    assert!(g.as_luma8().unwrap().pixels().all(|px| px.0[0] == 0));
    let p = dir.join("wide.png");
    save_image(
        &Image::from_vec(2, 1, vec![-3.4e38, 3.4e38]),
        &p,
        &SaveOptions::default(),
    )
    .unwrap();
    let g = image::ImageReader::open(&p).unwrap().decode().unwrap();
    assert_eq!(g.as_luma8().unwrap().as_raw(), &vec![0u8, 255]);
}

// ---------------------------------------------------------------- properties

/// Random input to every parser: an `Ok` or an `Err`, never a panic; and
/// random but well-formed headers load exactly when they are consistent.
mod properties {
    use super::*;
    use proptest::prelude::*;

    fn load_bytes(name: &str, bytes: &[u8], o: &LoadOptions) -> Result<fvr_core::Volume, LoadError> {
        let dir = tmpdir(&format!("prop-{name}"));
        let path = dir.join(name);
        write(&path, bytes);
        load_volume(&path, o)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(150))]

        #[test]
        fn random_bytes_never_panic_any_parser(
            body in proptest::collection::vec(any::<u8>(), 0..700),
            prefix in 0usize..4,
            gz in any::<bool>(),
        ) {
            // Start some inputs with each format's magic, to get past the first check.
            let mut bytes = match prefix {
                1 => b"\x93NUMPY\x01\x00".to_vec(),
                2 => Nii::new([2, 2, 2], DType::U8).bytes()[..344].to_vec(),
                _ => Vec::new(),
            };
            bytes.extend(body);
            let bytes = if gz { gzip(&bytes) } else { bytes };
            for name in ["random.nii", "random.nii.gz", "random.npy"] {
                let _ = load_bytes(name, &bytes, &opts());
            }
            let raw = LoadOptions {
                raw: Some(RawLayout { dims: [3, 2, 2], dtype: DType::I16, endian: Endian::Big }),
                ..opts()
            };
            let got = load_bytes("random.raw", &bytes, &raw);
            // Raw data loads exactly when the length matches (and the values are finite: integers are).
            prop_assert_eq!(got.is_ok(), bytes.len() == 24);
        }

        #[test]
        fn random_nifti_headers_load_only_when_consistent(
            dims in proptest::array::uniform3(-2i16..5),
            // 1 and 2 are lower-dimensional files (their other sizes are ignored): not generated here.
            ndim in prop_oneof![Just(-1i16), Just(0), Just(3), Just(4), Just(7), Just(8)],
            type_index in 0usize..12,
            vox_offset in prop_oneof![Just(352.0f32), Just(340.0), Just(-4.0), Just(1e30), Just(f32::NAN), Just(356.0)],
            extra in -2i64..3,
            big in any::<bool>(),
        ) {
            let codes = [2i16, 4, 8, 16, 64, 256, 512, 768, 1024, 1280, 128, 7];
            let sizes = [1usize, 2, 4, 4, 8, 1, 2, 4, 8, 8, 0, 0];
            let mut h = Nii::new([2, 2, 2], DType::U8);
            h.big = big;
            h.dim = [ndim, dims[0], dims[1], dims[2], 1, 1, 1, 1];
            h.datatype = codes[type_index];
            h.bitpix = (8 * sizes[type_index]) as i16;
            h.vox_offset = vox_offset;
            let consistent_dims = (3..=7).contains(&ndim) && dims.iter().all(|&d| d >= 1);
            let voxels: i64 = dims.iter().map(|&d| i64::from(d.max(0))).product();
            let need = voxels * sizes[type_index] as i64;
            let len = (need + extra).max(0) as usize;
            let data: Vec<u8> = (0..len).map(|i| (i % 5) as u8).collect();
            let pad = if vox_offset == 356.0 { vec![0u8; 4] } else { Vec::new() };
            let mut bytes = h.bytes();
            bytes.extend(pad);
            bytes.extend(data);
            let got = load_bytes("header.nii", &bytes, &opts());
            let offset_ok = vox_offset == 352.0 || vox_offset == 356.0;
            let want = consistent_dims && type_index < 10 && offset_ok && extra == 0;
            // Integer types of arbitrary bytes are always finite: those must load.
            if want && ![3usize, 4].contains(&type_index) {
                prop_assert!(got.is_ok(), "{:?}", got.err().map(|e| e.to_string()));
            }
            // (vox_offset 348, no extension flag, is accepted as some tools write
            // it, with the data from byte 348: not generated here.)
            if !consistent_dims || type_index >= 10 || !offset_ok || extra < 0 {
                prop_assert!(got.is_err());
            }
        }

        #[test]
        fn random_npy_headers_never_panic(
            shape in proptest::collection::vec(-2i64..5, 0..5),
            descr in prop_oneof![Just("<f4"), Just(">i2"), Just("|u1"), Just("<c8"), Just("<U3"), Just("x")],
            fortran in any::<bool>(),
            extra in -2i64..3,
        ) {
            let shape_text: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
            let dict = format!(
                "{{'descr': '{descr}', 'fortran_order': {}, 'shape': ({}{}), }}",
                if fortran { "True" } else { "False" },
                shape_text.join(", "),
                if shape.len() == 1 { "," } else { "" }
            );
            let size = match descr { "<f4" => 4, ">i2" => 2, "|u1" => 1, _ => 8 };
            let voxels: i64 = shape.iter().map(|&d| d.max(0)).product();
            let len = (voxels * size + extra).max(0) as usize;
            let data: Vec<u8> = (0..len).map(|i| (i % 3) as u8).collect();
            let path = tmpdir("prop-npy").join("header.npy");
            write(&path, &npy_bytes(&dict, &data));
            let got = load_volume_with_info(&path, &opts());
            let consistent = shape.len() == 3 && shape.iter().all(|&d| d >= 1) && ["<f4", ">i2", "|u1"].contains(&descr);
            // Bytes after the array are ignored with a warning (as numpy does); too few are an error.
            if consistent && extra >= 0 && descr != "<f4" {
                let (_, info) = got.as_ref().map_err(|e| e.to_string()).expect("a consistent npy loads");
                prop_assert_eq!(extra > 0, info.warnings.iter().any(|w| w.contains("ignored")));
            }
            if !consistent || extra < 0 {
                prop_assert!(got.is_err(), "{dict} with {extra} extra bytes loaded");
            }
        }
    }
}
