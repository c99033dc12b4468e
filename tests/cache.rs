//! End-to-end tests of the spectral cache (`--cache`, `--no-cache`) and of
//! the spectrum band (`--band`, cropping under `--memory`).

use std::path::{Path, PathBuf};

use fvr_core::image::relative_rmse;
use ndarray::Array2;
use ndarray_npy::ReadNpyExt;

mod common;

use common::{fvr, ok, text};

fn dir(name: &str) -> PathBuf {
    common::temp_dir("cache", name)
}

fn read_npy(path: &Path) -> Array2<f32> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    Array2::<f32>::read_npy(file).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// A shaded render (three term volumes) of a small phantom into `out`, with `extra` flags.
fn render(out: &Path, extra: &[&str]) -> (String, String) {
    let out_s = out.to_str().unwrap();
    let mut args = vec![
        "render",
        "--phantom",
        "blobs",
        "--phantom-size",
        "40x36x32",
        "--shading",
        "hemispherical",
        "--size",
        "48x40",
        "--backend",
        "cpu",
        "--out",
        out_s,
    ];
    args.extend_from_slice(extra);
    let o = fvr(&args);
    assert!(
        o.status.success(),
        "fvr {args:?} failed:\n{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    (text(&o.stdout), text(&o.stderr))
}

fn entries(cache: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(cache)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn a_second_render_reads_the_spectrum_and_draws_the_same_image() {
    let d = dir("hit");
    let cache = d.join("spectra");
    let c = cache.to_str().unwrap();
    let (first, _) = render(&d.join("a.npy"), &["--cache", c]);
    assert!(first.contains("spectrum written to"), "{first}");
    let files = entries(&cache);
    assert_eq!(files.len(), 1, "one entry, no temporary file: {files:?}");
    assert!(files[0].extension().is_some_and(|e| e == "fvrspec"));
    let (second, _) = render(&d.join("b.npy"), &["--cache", c]);
    assert!(second.contains("spectrum read from"), "{second}");
    assert!(second.contains("spectral cache read"), "{second}");
    assert!(!second.contains("preprocess (FFT)"), "{second}");
    // The same spectrum, bit for bit: the same image.
    assert_eq!(
        std::fs::read(d.join("a.npy")).unwrap(),
        std::fs::read(d.join("b.npy")).unwrap()
    );
    // A parameter that changes the spectrum is another entry.
    let (other, _) = render(&d.join("c.npy"), &["--cache", c, "--kernel", "es6"]);
    assert!(other.contains("spectrum written to"), "{other}");
    assert_eq!(entries(&cache).len(), 2);
    // --no-cache neither reads nor writes.
    let (none, _) = render(&d.join("d.npy"), &["--no-cache"]);
    assert!(!none.contains("cache "), "{none}");
}

#[test]
fn a_damaged_entry_is_reported_and_rebuilt_never_used() {
    let d = dir("damaged");
    let cache = d.join("spectra");
    let c = cache.to_str().unwrap();
    render(&d.join("good.npy"), &["--cache", c]);
    let entry = entries(&cache).pop().expect("an entry");
    let valid = std::fs::read(&entry).unwrap();
    let good = std::fs::read(d.join("good.npy")).unwrap();
    let mut flipped = valid.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let damages: [(&str, Vec<u8>, &str); 4] = [
        ("one flipped bit", flipped, "corrupt"),
        ("truncated", valid[..valid.len() / 3].to_vec(), "truncated"),
        ("empty", Vec::new(), "truncated"),
        (
            "other format version",
            {
                let mut v = valid.clone();
                v[8] = v[8].wrapping_add(1);
                v
            },
            "stale",
        ),
    ];
    for (what, bytes, reason) in damages {
        std::fs::write(&entry, &bytes).unwrap();
        let out = d.join(format!("{}.npy", what.replace(' ', "-")));
        let (stdout, stderr) = render(&out, &["--cache", c]);
        assert!(
            stderr.contains("is invalid") && stderr.contains(reason) && stderr.contains("rebuilding"),
            "{what}: {stderr}"
        );
        assert!(stdout.contains("spectrum written to"), "{what}: {stdout}");
        assert_eq!(std::fs::read(&out).unwrap(), good, "{what}: the rebuilt image");
        assert_eq!(
            std::fs::read(&entry).unwrap(),
            valid,
            "{what}: the entry is rewritten whole"
        );
    }
}

#[test]
fn a_cache_that_is_not_a_directory_is_refused_by_name() {
    let d = dir("not-a-dir");
    let file = d.join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let o = fvr(&[
        "render",
        "--phantom",
        "spheres",
        "--phantom-size",
        "16x16x16",
        "--out",
        d.join("x.png").to_str().unwrap(),
        "--cache",
        file.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("--cache") && err.contains("plain-file") && err.contains("not a directory"),
        "{err}"
    );
    assert!(!d.join("x.png").exists());
    // A cache directory that cannot be created is a note, not a failure.
    let (stdout, stderr) = render(&d.join("y.npy"), &["--cache", file.join("below").to_str().unwrap()]);
    assert!(stderr.contains("cannot write the spectral cache"), "{stderr}");
    assert!(stdout.contains("not stored"), "{stdout}");
    // A cache too small for the entry: not stored, said so.
    let (stdout, stderr) = render(
        &d.join("z.npy"),
        &["--cache", d.join("small").to_str().unwrap(), "--cache-size", "1K"],
    );
    assert!(stderr.contains("exceeds --cache-size"), "{stderr}");
    assert!(stdout.contains("not stored"), "{stdout}");
}

#[test]
fn the_image_band_gives_the_same_image_with_a_fraction_of_the_spectrum() {
    let d = dir("band");
    let full = d.join("full.npy");
    let image = d.join("image.npy");
    // 64^3 into 32x32: the image shows about half the volume's band per axis.
    let args = |out: &Path, band: &str| {
        vec![
            "render".to_string(),
            "--phantom".into(),
            "blobs".into(),
            "--phantom-size".into(),
            "64x64x64".into(),
            "--size".into(),
            "32x32".into(),
            "--view".into(),
            "1,-0.5,-0.3".into(),
            "--backend".into(),
            "cpu".into(),
            "--no-cache".into(),
            "--band".into(),
            band.into(),
            "--out".into(),
            out.to_str().unwrap().into(),
        ]
    };
    let run = |out: &Path, band: &str| {
        let a = args(out, band);
        ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let f = run(&full, "full");
    let i = run(&image, "image");
    assert!(f.contains("band        the whole Nyquist box"), "{f}");
    assert!(i.contains("band        |q| <="), "{i}");
    let e = relative_rmse(
        read_npy(&image).as_slice().unwrap(),
        read_npy(&full).as_slice().unwrap(),
    );
    println!("--band image vs --band full: relative RMSE {e:e} (bound 1e-6)");
    assert!(e <= 1e-6, "{e:e}");
    // `fvr plan` says the same.
    let plan = ok(&[
        "plan",
        "--phantom",
        "blobs",
        "--phantom-size",
        "64x64x64",
        "--size",
        "32x32",
        "--band",
        "image",
    ]);
    assert!(plan.contains("band         |q| <="), "{plan}");
}

#[test]
fn a_memory_limit_below_the_whole_spectrum_crops_to_the_image_band() {
    // 128^3 at sigma 2: the whole spectrum is about 75 MiB; a 24 MiB limit
    // forbids it, and a 64x64 image needs only its band.
    let d = dir("memory");
    let out = d.join("small.npy");
    let common_args = [
        "--phantom",
        "blobs",
        "--phantom-size",
        "128x128x128",
        "--shading",
        "none",
        "--size",
        "64x64",
        "--oversampling",
        "2",
        "--backend",
        "cpu",
        "--no-cache",
    ];
    let mut args = vec!["render"];
    args.extend_from_slice(&common_args);
    args.extend_from_slice(&["--memory", "24M", "--out", out.to_str().unwrap()]);
    let s = ok(&args);
    assert!(s.contains("band        |q| <="), "{s}");
    let mut full_args = vec!["render"];
    full_args.extend_from_slice(&common_args);
    let full = d.join("full.npy");
    full_args.extend_from_slice(&["--out", full.to_str().unwrap()]);
    ok(&full_args);
    let e = relative_rmse(read_npy(&out).as_slice().unwrap(), read_npy(&full).as_slice().unwrap());
    println!("cropped under --memory 24M vs the whole spectrum: relative RMSE {e:e} (bound 1e-6)");
    assert!(e <= 1e-6, "{e:e}");
    // --band full under the same limit is refused, naming the flag.
    let no = d.join("no.npy");
    let mut refused = vec!["render"];
    refused.extend_from_slice(&common_args);
    refused.extend_from_slice(&["--memory", "24M", "--band", "full", "--out", no.to_str().unwrap()]);
    let o = fvr(&refused);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("--memory") && err.contains("--band auto or image"),
        "{err}"
    );
}
