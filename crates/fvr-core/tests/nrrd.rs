//! The NRRD reader: attached and detached data, raw and gzip, both byte
//! orders, every type, spacings and space directions, and hostile headers
//! (each refused with an error naming the file, fast, without a panic).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fvr_core::io::{load_volume, load_volume_with_info, probe, DType, LoadError, LoadOptions, VolumeFormat};

use crate::common;
use common::{encode, gzip};

fn tmpdir(test: &str) -> PathBuf {
    common::temp_dir("nrrd", test)
}

#[track_caller]
fn assert_err<T: std::fmt::Debug>(r: Result<T, LoadError>, path: &Path, needles: &[&str]) -> String {
    let msg = r.expect_err("expected an error").to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "{msg:?} does not name {}",
        path.display()
    );
    for n in needles {
        assert!(msg.contains(n), "{msg:?} does not contain {n:?}");
    }
    msg
}

/// Sample (i, j, k) of a 5x4x3 test grid: distinct, exact in every type.
fn value(i: usize, j: usize, k: usize) -> f64 {
    (i + 5 * j + 20 * k) as f64 + 1.0
}

const DIMS: [usize; 3] = [5, 4, 3];

/// The grid's samples (x fastest) in `dtype` and byte order, as bytes.
fn samples(dtype: DType, big: bool) -> Vec<u8> {
    let mut vals = Vec::new();
    for k in 0..DIMS[2] {
        for j in 0..DIMS[1] {
            for i in 0..DIMS[0] {
                vals.push(value(i, j, k));
            }
        }
    }
    encode(&vals, dtype, big)
}

/// Teem's canonical name of each type.
fn teem(dtype: DType) -> &'static str {
    match dtype {
        DType::U8 => "uchar",
        DType::I8 => "signed char",
        DType::U16 => "ushort",
        DType::I16 => "short",
        DType::U32 => "uint",
        DType::I32 => "int",
        DType::U64 => "unsigned long long",
        DType::I64 => "long long",
        DType::F32 => "float",
        DType::F64 => "double",
    }
}

fn check(v: &fvr_core::Volume) {
    assert_eq!(v.dims(), DIMS);
    for k in 0..DIMS[2] {
        for j in 0..DIMS[1] {
            for i in 0..DIMS[0] {
                assert_eq!(f64::from(v.get(i, j, k)), value(i, j, k), "({i},{j},{k})");
            }
        }
    }
}

const ALL: [DType; 10] = DType::ALL;

#[test]
fn attached_raw_and_gzip_every_type_both_byte_orders() {
    let dir = tmpdir("round-trip");
    for dtype in ALL {
        for big in [false, true] {
            for gz in [false, true] {
                let data = samples(dtype, big);
                let header = format!(
                    "NRRD0004\n# written by a test\ntype: {}\ndimension: 3\nsizes: 5 4 3\nspacings: 0.5 1.25 2\n\
                     endian: {}\nencoding: {}\nspace: left-posterior-superior\nkinds: domain domain domain\nkey:=value\n\n",
                    teem(dtype),
                    if big { "big" } else { "little" },
                    if gz { "gzip" } else { "raw" }
                );
                let mut bytes = header.into_bytes();
                bytes.extend(if gz { gzip(&data) } else { data });
                let path = dir.join(format!("{dtype}-{big}-{gz}.nrrd"));
                std::fs::write(&path, bytes).unwrap();
                let (v, info) = load_volume_with_info(&path, &LoadOptions::default())
                    .unwrap_or_else(|e| panic!("{dtype} big {big} gzip {gz}: {e}"));
                check(&v);
                assert_eq!(v.spacing(), [0.5, 1.25, 2.0]);
                assert_eq!(info.format, VolumeFormat::Nrrd);
                assert_eq!(info.dtype, dtype);
                assert!(info.warnings.is_empty(), "{:?}", info.warnings);
            }
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn detached_data_space_directions_line_and_byte_skips() {
    let dir = tmpdir("detached");
    // Raw float, big-endian, after 2 lines and 3 bytes of junk; spacing from
    // the direction vectors' lengths (here axis-aligned, with a flip).
    let mut data = b"junk line 1\njunk 2\nxyz".to_vec();
    data.extend(samples(DType::F32, true));
    std::fs::write(dir.join("vol.raw"), &data).unwrap();
    let nhdr = dir.join("vol.nhdr");
    std::fs::write(
        &nhdr,
        "NRRD0005\ntype: float\ndimension: 3\nsizes: 5 4 3\nspace: RAS\n\
         space directions: (-0.8,0,0) (0,0.9,0) (0,0,3.5)\nspace origin: (1,2,3)\nendian: big\nencoding: raw\n\
         line skip: 2\nbyte skip: 3\ndata file: vol.raw\n",
    )
    .unwrap();
    let (v, info) = load_volume_with_info(&nhdr, &LoadOptions::default()).expect("detached raw");
    check(&v);
    assert_eq!(v.spacing(), [0.8, 0.9, 3.5]);
    assert!(info.warnings.is_empty(), "{:?}", info.warnings);

    // byte skip -1: the data ends the file, whatever precedes it.
    std::fs::write(
        &nhdr,
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nendian: big\nencoding: raw\nbyte skip: -1\ndata file: vol.raw\n",
    )
    .unwrap();
    let (v, info) = load_volume_with_info(&nhdr, &LoadOptions::default()).expect("byte skip -1");
    check(&v);
    assert_eq!(v.spacing(), [1.0; 3]);
    assert!(
        info.warnings.iter().any(|w| w.contains("spacing 1")),
        "{:?}",
        info.warnings
    );

    // Gzip, detached, with oblique directions: spacing from the lengths, a warning.
    std::fs::write(dir.join("vol.raw.gz"), gzip(&samples(DType::U16, false))).unwrap();
    let (c, s) = (0.6f64, 0.8f64);
    std::fs::write(
        &nhdr,
        format!(
            "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 5 4 3\nspace directions: ({},{},0) ({},{},0) (0,0,1)\n\
             endian: little\nencoding: gz\ndata file: vol.raw.gz\n",
            2.0 * c,
            2.0 * s,
            -s,
            c
        ),
    )
    .unwrap();
    let (v, info) = load_volume_with_info(&nhdr, &LoadOptions::default()).expect("detached gzip");
    check(&v);
    let sp = v.spacing();
    assert!(
        (sp[0] - 2.0).abs() < 1e-12 && (sp[1] - 1.0).abs() < 1e-12 && sp[2] == 1.0,
        "{sp:?}"
    );
    assert!(
        info.warnings.iter().any(|w| w.contains("not axis-aligned")),
        "{:?}",
        info.warnings
    );
    // probe reads the header only, with the same facts.
    let p = probe(&nhdr, &LoadOptions::default()).unwrap();
    assert_eq!((p.dims, p.dtype), (DIMS, DType::U16));
    let _ = std::fs::remove_dir_all(dir);
}

/// A valid header for `body` with one line replaced or added.
fn header_with(line: &str, drop: &str) -> String {
    let base = [
        "type: short",
        "dimension: 3",
        "sizes: 5 4 3",
        "endian: little",
        "encoding: raw",
    ];
    let mut s = String::from("NRRD0004\n");
    for l in base {
        if !drop.is_empty() && l.starts_with(drop) {
            continue;
        }
        s.push_str(l);
        s.push('\n');
    }
    if !line.is_empty() {
        s.push_str(line);
        s.push('\n');
    }
    s.push('\n');
    s
}

#[test]
fn hostile_headers_are_refused_naming_the_file_and_the_problem() {
    let dir = tmpdir("hostile");
    let data = samples(DType::I16, false);
    let case = |name: &str, header: &str, body: &[u8], needles: &[&str]| {
        let path = dir.join(name);
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(body);
        std::fs::write(&path, bytes).unwrap();
        let t = Instant::now();
        let msg = assert_err(load_volume(&path, &LoadOptions::default()), &path, needles);
        assert!(t.elapsed() < Duration::from_secs(2), "{name}: slow refusal");
        msg
    };
    case("magic.nrrd", "NRRX0004\ntype: short\n\n", &data, &["not a NRRD file"]);
    case("version.nrrd", "NRRD0009\ntype: short\n\n", &data, &["version 9"]);
    case("empty.nrrd", "", &[], &["not a NRRD file"]);
    case("no-sizes.nrrd", &header_with("", "sizes"), &data, &["\"sizes\""]);
    case("no-type.nrrd", &header_with("", "type"), &data, &["\"type\""]);
    case("no-endian.nrrd", &header_with("", "endian"), &data, &["endian"]);
    case(
        "zero.nrrd",
        &header_with("", "sizes").replace("encoding: raw", "encoding: raw\nsizes: 5 0 3"),
        &data,
        &["at least 1"],
    );
    case(
        "negative.nrrd",
        &header_with("", "sizes").replace("encoding: raw", "encoding: raw\nsizes: 5 -4 3"),
        &data,
        &["at least 1"],
    );
    case(
        "dims2.nrrd",
        &header_with("", "dimension").replace("type: short", "type: short\ndimension: 2"),
        &data,
        &["only 3D"],
    );
    case(
        "type.nrrd",
        &header_with("", "type").replace("NRRD0004\n", "NRRD0004\ntype: block\n"),
        &data,
        &["block"],
    );
    case(
        "encoding.nrrd",
        &header_with("", "encoding").replace("NRRD0004\n", "NRRD0004\nencoding: bzip2\n"),
        &data,
        &["bzip2"],
    );
    case("field.nrrd", &header_with("frobnicate: 3", ""), &data, &["frobnicate"]);
    case(
        "line.nrrd",
        &header_with("this line has no colon", ""),
        &data,
        &["not \"field: value\""],
    );
    case(
        "short.nrrd",
        &header_with("", ""),
        &data[..data.len() - 7],
        &["expected 120 bytes", "found 113"],
    );
    case(
        "long.nrrd",
        &header_with("", ""),
        &[data.clone(), vec![0; 5]].concat(),
        &["found 125"],
    );
    let gz = gzip(&data);
    case(
        "cut.nrrd",
        &header_with("", "encoding").replace("NRRD0004\n", "NRRD0004\nencoding: gzip\n"),
        &gz[..gz.len() / 2],
        &[],
    );
    case(
        "missing-data.nhdr",
        &header_with("data file: nowhere.raw", ""),
        &[],
        &["nowhere.raw"],
    );
    case("dir-data.nhdr", &header_with("data file: .", ""), &[], &["directory"]);
    case(
        "spacing.nrrd",
        &header_with("spacings: 1 x 1", ""),
        &data,
        &["\"x\" is not a number"],
    );
    // NaN and negative spacings are refused by the volume's own check.
    let msg = case("nan-spacing.nrrd", &header_with("spacings: 1 nan 1", ""), &data, &[]);
    assert!(msg.to_lowercase().contains("spacing"), "{msg}");
    // 10^5 x 10^5 x 10^5 in a tiny file: refused before allocating anything.
    case(
        "absurd.nrrd",
        &header_with("", "sizes").replace("encoding: raw", "encoding: raw\nsizes: 100000 100000 100000"),
        &data,
        &["more than the limit"],
    );
    // A directory where a file is expected.
    let sub = dir.join("folder.nrrd");
    std::fs::create_dir_all(&sub).unwrap();
    assert_err(load_volume(&sub, &LoadOptions::default()), &sub, &["directory"]);
    let _ = std::fs::remove_dir_all(dir);
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    fn load_bytes(dir: &Path, name: &str, bytes: &[u8]) -> Result<fvr_core::Volume, LoadError> {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        load_volume(&path, &LoadOptions::default())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// Any bytes at all: an error or a volume, never a panic.
        #[test]
        fn random_bytes_never_panic(body in proptest::collection::vec(any::<u8>(), 0..400), magic in any::<bool>()) {
            let dir = tmpdir("prop-bytes");
            let mut bytes = if magic { b"NRRD0004\n".to_vec() } else { Vec::new() };
            bytes.extend(body);
            let _ = load_bytes(&dir, "random.nrrd", &bytes);
        }

        /// Random but well-formed headers: a volume exactly when the sizes
        /// are positive, the type known, and the data as long as they say.
        #[test]
        fn random_headers_load_only_when_consistent(
            sizes in proptest::collection::vec(-3i64..6, 1..5),
            dimension in 1i64..5,
            type_index in 0usize..6,
            gz in any::<bool>(),
            extra in -3i64..3,
        ) {
            let types = ["uchar", "short", "float", "double", "block", "int128"];
            let sizes_ok = sizes.len() == 3 && sizes.iter().all(|&s| s > 0) && dimension == 3;
            let type_ok = type_index < 4;
            let size = [1i64, 2, 4, 8, 0, 0][type_index];
            let n: i64 = if sizes_ok { sizes.iter().product::<i64>() * size } else { 8 };
            let len = (n + extra).max(0) as usize;
            let data: Vec<u8> = (0..len).map(|i| (i % 7) as u8 * 3).collect();
            let sizes_text: Vec<String> = sizes.iter().map(|s| s.to_string()).collect();
            let header = format!(
                "NRRD0004\ntype: {}\ndimension: {dimension}\nsizes: {}\nendian: little\nencoding: {}\n\n",
                types[type_index],
                sizes_text.join(" "),
                if gz { "gzip" } else { "raw" }
            );
            let mut bytes = header.into_bytes();
            bytes.extend(if gz { gzip(&data) } else { data });
            let dir = tmpdir("prop-headers");
            let got = load_bytes(&dir, "random.nrrd", &bytes);
            let want_ok = sizes_ok && type_ok && extra == 0;
            // Floats of arbitrary bytes may be NaN or infinite: refused, not loaded.
            if want_ok && type_index < 2 {
                prop_assert!(got.is_ok(), "{:?}", got.err().map(|e| e.to_string()));
            }
            if !want_ok {
                prop_assert!(got.is_err());
            }
        }
    }
}
