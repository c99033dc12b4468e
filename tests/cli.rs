//! End-to-end tests of the `fvr` binary: renders, `info`, and user errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use fvr_core::image::relative_rmse;
use ndarray::Array2;
use ndarray_npy::ReadNpyExt;

const BIN: &str = env!("CARGO_BIN_EXE_fvr");
const BRAIN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/colin27_t1.nii.gz");

/// A fresh, empty directory for one test's outputs (removed when the test
/// passes, kept for inspection when it fails).
fn temp_dir(name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "fvr-cli-{}-{name}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a temporary directory");
    dir
}

fn fvr(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run the fvr binary")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `args`, asserts success, returns stdout.
fn ok(args: &[&str]) -> String {
    let out = fvr(args);
    assert!(
        out.status.success(),
        "fvr {args:?} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    text(&out.stdout)
}

fn read_npy(path: &Path) -> Array2<f32> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    Array2::<f32>::read_npy(file).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// Directory entries, to check that a failed run left nothing behind (not
/// even a temporary file).
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("list the temporary directory")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn fvr_and_raycast_render_blobs_and_agree() {
    let dir = temp_dir("blobs");
    let f = dir.join("fvr.npy");
    let r = dir.join("raycast.npy");
    let common = ["render", "--phantom", "blobs", "--phantom-size", "32", "--size", "48"];
    let out = ok(&[&common[..], &["--out", f.to_str().unwrap()]].concat());
    assert!(
        out.contains("plan") && out.contains("predicted error"),
        "plan not reported:\n{out}"
    );
    assert!(out.contains("frame grid"), "FFT grid not reported:\n{out}");
    let out = ok(&[&common[..], &["--method", "raycast", "--out", r.to_str().unwrap()]].concat());
    assert!(out.contains("raycast frame"), "ray-cast time not reported:\n{out}");

    let a = read_npy(&f);
    let b = read_npy(&r);
    assert_eq!(a.dim(), (48, 48));
    assert_eq!(b.dim(), (48, 48));
    for (name, img) in [("fvr", &a), ("raycast", &b)] {
        let (lo, hi) = img
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(img.iter().all(|v| v.is_finite()), "{name}: non-finite pixels");
        // Eight blobs of peak 0.5..1 and a few voxels wide: line integrals of order 1.
        assert!(hi > 0.5 && hi < 20.0, "{name}: maximum {hi}");
        assert!(lo > -0.05 * hi, "{name}: minimum {lo} (maximum {hi})");
        // The corners see no blob.
        assert!(img[[0, 0]].abs() < 1e-2 * hi, "{name}: corner {}", img[[0, 0]]);
    }
    let e = relative_rmse(a.as_slice().unwrap(), b.as_slice().unwrap());
    println!("relative RMSE fvr vs trilinear raycast (blobs 32^3, 48x48): {e:.3e}");
    // At 32^3 the blobs are only 0.6 to 1.5 voxels wide: the trilinear ray
    // caster is 8.6e-2 from the exact projection (FVR 2.2e-2, limited by the
    // aliasing of the sampled blobs and the 48-pixel image's band limit), so
    // the two differ by about 8.6e-2 (measured 8.59e-2).
    assert!(e < 0.12, "FVR and the ray caster differ by {e:.3e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fvr_matches_the_tricubic_ray_caster_on_resolved_blobs() {
    // At 64^3 the blobs are 1.25 to 3 voxels wide and the 96-pixel image
    // resolves them: FVR is 1.6e-4 from the exact projection, the tricubic
    // ray caster 1.8e-3 and the trilinear one 2.2e-2 (measured with
    // Phantom::project), so the renderers must agree to the ray caster's error.
    let dir = temp_dir("resolved");
    let common = ["render", "--phantom", "blobs", "--phantom-size", "64", "--size", "96"];
    let render = |name: &str, extra: &[&str]| {
        let p = dir.join(name);
        ok(&[&common[..], extra, &["--out", p.to_str().unwrap()]].concat());
        read_npy(&p)
    };
    let f = render("fvr.npy", &[]);
    let cubic = render("cubic.npy", &["--method", "raycast", "--interp", "tricubic"]);
    let linear = render("linear.npy", &["--method", "raycast", "--interp", "trilinear"]);
    let e_cubic = relative_rmse(f.as_slice().unwrap(), cubic.as_slice().unwrap());
    let e_linear = relative_rmse(f.as_slice().unwrap(), linear.as_slice().unwrap());
    println!("relative RMSE fvr vs raycast (blobs 64^3, 96x96): tricubic {e_cubic:.3e}, trilinear {e_linear:.3e}");
    assert!(
        e_cubic < 4e-3,
        "FVR vs tricubic ray caster: {e_cubic:.3e} (measured 1.8e-3)"
    );
    assert!(
        e_linear < 3.5e-2,
        "FVR vs trilinear ray caster: {e_linear:.3e} (measured 2.2e-2)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn default_render_of_the_bundled_head() {
    let dir = temp_dir("brain");
    let png = dir.join("head.png");
    let out = ok(&["render", "--size", "128", "--out", png.to_str().unwrap(), "--timings"]);
    for word in [
        "colin27",
        "181x217x181",
        "plan",
        "preprocess",
        "inverse FFT",
        "window",
        "save",
    ] {
        assert!(out.contains(word), "'{word}' missing from the report:\n{out}");
    }
    let bytes = std::fs::read(&png).expect("the PNG was written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height, big-endian, at offsets 16 and 20.
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 128);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 128);
    assert_eq!(
        entries(&dir),
        vec!["head.png".to_string()],
        "stray files beside the output"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn info_of_the_bundled_head() {
    let out = ok(&["info", BRAIN]);
    for word in [
        "NIfTI",
        "181x217x181",
        "uint8",
        "value range",
        "0 .. 254",
        "bounding radius",
        "MiB",
        "trilinear",
    ] {
        assert!(out.contains(word), "'{word}' missing from fvr info:\n{out}");
    }
}

/// Runs a command that must fail: non-zero exit, no panic, a message that
/// names `needle`, and no file left in `dir`.
fn fails(dir: &Path, args: &[&str], needle: &str) {
    let out = fvr(args);
    let err = text(&out.stderr);
    assert!(!out.status.success(), "fvr {args:?} succeeded:\n{}", text(&out.stdout));
    assert!(!err.contains("panicked"), "fvr {args:?} panicked:\n{err}");
    assert!(
        !err.contains("cannot be used multiple times"),
        "fvr {args:?}: the test repeats a flag:\n{err}"
    );
    assert!(
        err.contains(needle),
        "fvr {args:?}: the message does not name '{needle}':\n{err}"
    );
    assert!(entries(dir).is_empty(), "fvr {args:?} left files: {:?}", entries(dir));
}

/// `fvr render` of a small phantom plus `extra` (which must not repeat a
/// flag given here: clap refuses repeats, and its message would name the flag).
fn phantom16<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    [
        &["render", "--phantom", "blobs", "--phantom-size", "16", "--size", "16"][..],
        extra,
    ]
    .concat()
}

#[test]
fn user_errors_are_reported_without_output() {
    let dir = temp_dir("errors");
    let out = dir.join("x.npy");
    let out = out.to_str().unwrap();
    let missing = dir.join("no-such-volume.nii.gz");
    let missing = missing.to_str().unwrap();
    fails(
        &dir,
        &["render", "--input", missing, "--out", out],
        "no-such-volume.nii.gz",
    );
    fails(&dir, &["info", missing], "no-such-volume.nii.gz");

    let view_msg = "expected three comma-separated numbers X,Y,Z";
    fails(&dir, &phantom16(&["--view", "1,2", "--out", out]), "--view");
    fails(&dir, &phantom16(&["--view", "1,2", "--out", out]), view_msg);
    fails(&dir, &phantom16(&["--view", "0,0,0", "--out", out]), "--view");
    fails(&dir, &phantom16(&["--view", "nan,1,0", "--out", out]), "--view");
    fails(
        &dir,
        &phantom16(&["--up", "0,-2,0", "--view", "0,1,0", "--out", out]),
        "--up",
    );
    fails(&dir, &phantom16(&["--tolerance", "0", "--out", out]), "--tolerance");
    fails(&dir, &phantom16(&["--kernel", "es99", "--out", out]), "--kernel");
    fails(
        &dir,
        &phantom16(&["--oversampling", "9", "--out", out]),
        "--oversampling",
    );
    fails(&dir, &phantom16(&["--pixel-size", "-1", "--out", out]), "--pixel-size");
    fails(&dir, &phantom16(&["--repeat", "0", "--out", out]), "--repeat");
    fails(&dir, &phantom16(&["--window", "5,1", "--out", out]), "--window");
    let tiff = dir.join("x.tiff");
    fails(&dir, &phantom16(&["--out", tiff.to_str().unwrap()]), "--out");
    let nowhere = dir.join("no-such-dir").join("x.png");
    fails(&dir, &phantom16(&["--out", nowhere.to_str().unwrap()]), "no-such-dir");

    let bad_size = |size| {
        [
            "render",
            "--phantom",
            "blobs",
            "--phantom-size",
            "16",
            "--size",
            size,
            "--out",
            out,
        ]
    };
    fails(&dir, &bad_size("0x10"), "--size");
    fails(&dir, &bad_size("12x"), "--size");
    fails(&dir, &bad_size("-3"), "--size");
    fails(
        &dir,
        &["render", "--phantom", "blobs", "--phantom-size", "0", "--out", out],
        "--phantom-size",
    );
    fails(
        &dir,
        &["render", "--input", BRAIN, "--phantom", "spheres", "--out", out],
        "--phantom",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
