//! DICOM series: a synthetic CT series written with dicom-rs and read back
//! (sorted by position, spacing from the headers, rescaled to HU), and
//! broken folders, each refused naming the folder and the problem.

use std::path::{Path, PathBuf};

use dicom_core::value::PrimitiveValue;
use dicom_core::{DataElement, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::meta::FileMetaTableBuilder;
use dicom_object::InMemDicomObject;
use fvr_core::io::{load_volume, load_volume_with_info, probe, DType, LoadOptions, VolumeFormat};

use crate::common;

fn tmpdir(test: &str) -> PathBuf {
    common::temp_dir("dicom", test)
}

const COLS: usize = 7;
const ROWS: usize = 6;

/// The stored value of pixel (c, r) of slice `k`.
fn stored(c: usize, r: usize, k: usize) -> i16 {
    (c as i16) + 10 * (r as i16) + 100 * (k as i16) - 300
}

/// One slice, with the geometry and format given.
struct SliceSpec<'a> {
    series: &'a str,
    k: usize,
    position: [f64; 3],
    cols: usize,
    rows: usize,
    pixel_spacing: [f64; 2],
    transfer_syntax: &'a str,
}

fn write_slice(path: &Path, s: &SliceSpec<'_>) {
    let ds = |v: &[f64]| v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join("\\");
    let mut pixels = Vec::with_capacity(s.cols * s.rows * 2);
    for r in 0..s.rows {
        for c in 0..s.cols {
            pixels.extend_from_slice(&stored(c, r, s.k).to_le_bytes());
        }
    }
    let sop = format!("2.25.{}{}", 1000 + s.k, s.series.len());
    let obj = InMemDicomObject::from_element_iter([
        DataElement::new(
            tags::SOP_CLASS_UID,
            VR::UI,
            PrimitiveValue::from(uids::CT_IMAGE_STORAGE),
        ),
        DataElement::new(tags::SOP_INSTANCE_UID, VR::UI, PrimitiveValue::from(sop.as_str())),
        DataElement::new(tags::MODALITY, VR::CS, PrimitiveValue::from("CT")),
        DataElement::new(tags::SERIES_INSTANCE_UID, VR::UI, PrimitiveValue::from(s.series)),
        DataElement::new(
            tags::IMAGE_POSITION_PATIENT,
            VR::DS,
            PrimitiveValue::from(ds(&s.position).as_str()),
        ),
        DataElement::new(
            tags::IMAGE_ORIENTATION_PATIENT,
            VR::DS,
            PrimitiveValue::from(ds(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).as_str()),
        ),
        DataElement::new(
            tags::PIXEL_SPACING,
            VR::DS,
            PrimitiveValue::from(ds(&s.pixel_spacing).as_str()),
        ),
        DataElement::new(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16)),
        DataElement::new(
            tags::PHOTOMETRIC_INTERPRETATION,
            VR::CS,
            PrimitiveValue::from("MONOCHROME2"),
        ),
        DataElement::new(tags::ROWS, VR::US, PrimitiveValue::from(s.rows as u16)),
        DataElement::new(tags::COLUMNS, VR::US, PrimitiveValue::from(s.cols as u16)),
        DataElement::new(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16)),
        DataElement::new(tags::BITS_STORED, VR::US, PrimitiveValue::from(16u16)),
        DataElement::new(tags::HIGH_BIT, VR::US, PrimitiveValue::from(15u16)),
        DataElement::new(tags::PIXEL_REPRESENTATION, VR::US, PrimitiveValue::from(1u16)),
        DataElement::new(tags::RESCALE_SLOPE, VR::DS, PrimitiveValue::from("2")),
        DataElement::new(tags::RESCALE_INTERCEPT, VR::DS, PrimitiveValue::from("-1024")),
        DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::from(pixels)),
    ]);
    let file = obj
        .with_meta(FileMetaTableBuilder::new().transfer_syntax(s.transfer_syntax))
        .expect("meta");
    file.write_to_file(path).expect("write a slice");
}

/// A series of `n` slices at z = 10 + 2.5 k, written in a shuffled order of
/// file names (the sort must come from the positions).
fn write_series(dir: &Path, series: &str, n: usize) {
    for k in 0..n {
        let name = format!("IM{:04}.dcm", (k * 7 + 3) % n);
        write_slice(
            &dir.join(name),
            &SliceSpec {
                series,
                k,
                position: [-20.0, -15.0, 10.0 + 2.5 * k as f64],
                cols: COLS,
                rows: ROWS,
                pixel_spacing: [0.7, 0.9],
                transfer_syntax: uids::EXPLICIT_VR_LITTLE_ENDIAN,
            },
        );
    }
}

#[test]
fn a_series_is_sorted_spaced_and_rescaled_to_hounsfield_units() {
    let dir = tmpdir("series");
    write_series(&dir, "2.25.111", 5);
    std::fs::write(dir.join("notes.txt"), "not DICOM").unwrap();
    let (v, info) = load_volume_with_info(&dir, &LoadOptions::default()).expect("the series");
    assert_eq!(info.format, VolumeFormat::DicomSeries);
    assert_eq!(v.dims(), [COLS, ROWS, 5]);
    assert_eq!(info.dtype, DType::I16);
    // x along a row: Pixel Spacing's second value (column spacing); y its first; z the slice step.
    let s = v.spacing();
    assert!(
        (s[0] - 0.9).abs() < 1e-12 && (s[1] - 0.7).abs() < 1e-12 && (s[2] - 2.5).abs() < 1e-9,
        "{s:?}"
    );
    for k in 0..5 {
        for r in 0..ROWS {
            for c in 0..COLS {
                let hu = 2.0 * f64::from(stored(c, r, k)) - 1024.0;
                assert_eq!(f64::from(v.get(c, r, k)), hu, "({c},{r},{k})");
            }
        }
    }
    assert!(
        info.warnings.iter().any(|w| w.contains("1 files that are not DICOM")),
        "{:?}",
        info.warnings
    );
    // probe reads the headers only.
    let p = probe(&dir, &LoadOptions::default()).unwrap();
    assert_eq!(p.dims, [COLS, ROWS, 5]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_largest_of_several_series_is_loaded_and_named() {
    let dir = tmpdir("two-series");
    write_series(&dir, "2.25.222", 4);
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    write_series(&other, "2.25.333", 2);
    for e in std::fs::read_dir(&other).unwrap() {
        let p = e.unwrap().path();
        std::fs::rename(&p, dir.join(format!("B-{}", p.file_name().unwrap().to_string_lossy()))).unwrap();
    }
    std::fs::remove_dir(&other).unwrap();
    let (v, info) = load_volume_with_info(&dir, &LoadOptions::default()).expect("the larger series");
    assert_eq!(v.dims()[2], 4);
    assert!(
        info.warnings
            .iter()
            .any(|w| w.contains("2 series") && w.contains("2.25.222")),
        "{:?}",
        info.warnings
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[track_caller]
fn refused(dir: &Path, needles: &[&str]) {
    let msg = load_volume(dir, &LoadOptions::default())
        .expect_err("refused")
        .to_string();
    assert!(
        msg.contains(&dir.display().to_string()),
        "{msg:?} does not name the folder"
    );
    for n in needles {
        assert!(msg.contains(n), "{msg:?} does not contain {n:?}");
    }
}

#[test]
fn broken_series_are_refused_with_the_reason() {
    // Empty, and without DICOM files.
    let empty = tmpdir("empty");
    refused(&empty, &["no files"]);
    std::fs::write(empty.join("a.txt"), "text").unwrap();
    refused(&empty, &["none of the 1 files"]);

    // Mixed sizes.
    let mixed = tmpdir("mixed");
    write_series(&mixed, "2.25.444", 3);
    write_slice(
        &mixed.join("odd.dcm"),
        &SliceSpec {
            series: "2.25.444",
            k: 3,
            position: [-20.0, -15.0, 17.5],
            cols: 5,
            rows: ROWS,
            pixel_spacing: [0.7, 0.9],
            transfer_syntax: uids::EXPLICIT_VR_LITTLE_ENDIAN,
        },
    );
    refused(&mixed, &["mixed slices", "odd.dcm", "5x6"]);

    // A missing slice: uneven spacing.
    let gap = tmpdir("gap");
    write_series(&gap, "2.25.555", 4);
    let positions: Vec<PathBuf> = std::fs::read_dir(&gap).unwrap().map(|e| e.unwrap().path()).collect();
    // Remove the file of slice k = 1 (name (1*7+3) % 4 = 2).
    let victim = gap.join("IM0002.dcm");
    assert!(positions.contains(&victim));
    std::fs::remove_file(&victim).unwrap();
    refused(&gap, &["uneven slice spacing"]);

    // Two slices at one position.
    let dup = tmpdir("dup");
    write_series(&dup, "2.25.666", 3);
    std::fs::copy(dup.join("IM0000.dcm"), dup.join("copy.dcm")).unwrap();
    refused(&dup, &["same position"]);

    // A compressed transfer syntax.
    let jpeg = tmpdir("jpeg");
    write_slice(
        &jpeg.join("a.dcm"),
        &SliceSpec {
            series: "2.25.777",
            k: 0,
            position: [0.0; 3],
            cols: COLS,
            rows: ROWS,
            pixel_spacing: [1.0, 1.0],
            transfer_syntax: uids::JPEG_BASELINE8_BIT,
        },
    );
    refused(&jpeg, &["compressed", "1.2.840.10008.1.2.4.50"]);

    // A single slice file instead of the folder.
    let one = tmpdir("one");
    write_series(&one, "2.25.888", 1);
    let file = one.join("IM0000.dcm");
    let msg = load_volume(&file, &LoadOptions::default())
        .expect_err("a slice")
        .to_string();
    assert!(msg.contains("folder"), "{msg}");

    for d in [empty, mixed, gap, dup, jpeg, one] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Found by `cargo fuzz run dicom`: slices of a few hundred bytes that made
/// dicom-rs allocate gigabytes, one by a meta element whose VR is not a VR
/// and whose length reads as 4 GB, one by an unknown VR in the data set
/// whose length dicom-rs read as 2.9 GB. The reader now checks every VR
/// and every declared length against the bytes left before parsing.
#[test]
fn lengths_larger_than_the_file_and_unknown_vrs_are_refused_before_parsing() {
    for (input, why) in [
        ("fuzz-dicom-huge-length.dcm", "unknown value representation"),
        ("fuzz-dicom-unknown-vr.dcm", "unknown value representation"),
    ] {
        let dir = tmpdir(input);
        let path = format!("{}/tests/data/{input}", env!("CARGO_MANIFEST_DIR"));
        std::fs::copy(path, dir.join("slice.dcm")).unwrap();
        refused(&dir, &["slice.dcm", why]);
        let _ = std::fs::remove_dir_all(dir);
    }
    // A valid slice whose pixel data is cut short: its declared length no longer fits.
    let cut = tmpdir("cut-pixels");
    write_series(&cut, "2.25.999", 1);
    let file = cut.join("IM0000.dcm");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() - 10]).unwrap();
    refused(
        &cut,
        &["IM0000.dcm", "(7FE0,0010)", "declares 84 bytes, but only 74 remain"],
    );
    let _ = std::fs::remove_dir_all(cut);
}
