//! End-to-end tests of the `fvr` binary: renders, `info`, and user errors.

use std::path::{Path, PathBuf};

use fvr_core::image::relative_rmse;
use ndarray::Array2;
use ndarray_npy::ReadNpyExt;

use crate::common;

use common::{fvr, ok, text};

fn temp_dir_cli(name: &str) -> PathBuf {
    common::temp_dir("cli", name)
}
const BRAIN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/colin27_t1.nii.gz");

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
    let dir = temp_dir_cli("blobs");
    let f = dir.join("fvr.npy");
    let r = dir.join("raycast.npy");
    // Unshaded and without depth cue: the projection the closed forms measure.
    let common = [
        "render",
        "--phantom",
        "blobs",
        "--phantom-size",
        "32",
        "--size",
        "48",
        "--shading",
        "none",
        "--depth-cue",
        "0",
    ];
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
    let dir = temp_dir_cli("resolved");
    let common = [
        "render",
        "--phantom",
        "blobs",
        "--phantom-size",
        "64",
        "--size",
        "96",
        "--shading",
        "none",
        "--depth-cue",
        "0",
    ];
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
fn render_without_arguments_shades_the_bundled_head() {
    // The true default: `fvr render` alone, in an empty directory, renders
    // the bundled head with SH order 2 shading, the default light and depth
    // cue 0.25 to ./fvr.png at 512x512 (about 12 s on two cores, nearly all
    // of it the seven term volumes' FFTs).
    let dir = temp_dir_cli("default");
    let out = common::command()
        .arg("render")
        .current_dir(&dir)
        .output()
        .expect("run the fvr binary");
    assert!(
        out.status.success(),
        "fvr render failed:\n{}\n{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    let out = text(&out.stdout);
    for word in [
        "colin27",
        "181x217x181",
        "sh order 2 (7 term volumes)",
        "|grad f| Y(2,-2)",
        "depth cue 0.25",
        "default: from the upper left of the view",
        "plan",
        "shading terms",
        "preprocess (FFT)",
        "inverse FFT",
        "window",
        "save",
    ] {
        assert!(out.contains(word), "'{word}' missing from the report:\n{out}");
    }
    let png = dir.join("fvr.png");
    let bytes = std::fs::read(&png).expect("the PNG was written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height, big-endian, at offsets 16 and 20.
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 512);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 512);
    assert_eq!(
        entries(&dir),
        vec!["fvr.png".to_string()],
        "stray files beside the output"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_copied_binary_renders_the_bundled_head_outside_the_source_tree() {
    // What `cargo install` leaves: the binary alone, run from elsewhere,
    // with nothing of the build's environment. The head is built into it.
    let dir = temp_dir_cli("installed");
    let source_tree = Path::new(env!("CARGO_MANIFEST_DIR"));
    assert!(
        !dir.starts_with(source_tree),
        "the temporary directory {} is inside the source tree",
        dir.display()
    );
    let bin = dir.join("bin").join(Path::new(common::BIN).file_name().unwrap());
    let work = dir.join("work");
    std::fs::create_dir_all(bin.parent().unwrap()).unwrap();
    std::fs::create_dir_all(&work).unwrap();
    std::fs::copy(common::BIN, &bin).expect("copy the fvr binary");
    let mut cmd = std::process::Command::new(&bin);
    cmd.args([
        "render",
        "--size",
        "64x64",
        "--shading",
        "none",
        "--no-cache",
        "--out",
        "head.png",
    ])
    .current_dir(&work)
    .env_remove("CARGO_MANIFEST_DIR")
    .env("FVR_NO_CACHE", "1");
    // A child another test forks while the copy is open for writing holds
    // it until its own exec: running the copy then fails for a moment.
    let mut tries = 0;
    let out = loop {
        match cmd.output() {
            Err(e) if e.kind() == std::io::ErrorKind::ExecutableFileBusy && tries < 50 => {
                tries += 1;
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            r => break r.expect("run the copied fvr binary"),
        }
    };
    let stdout = text(&out.stdout);
    assert!(
        out.status.success(),
        "the copied fvr render failed:\n{stdout}\n{}",
        text(&out.stderr)
    );
    for word in ["the bundled Colin27 head", "181x217x181"] {
        assert!(stdout.contains(word), "'{word}' missing from the report:\n{stdout}");
    }
    let bytes = std::fs::read(work.join("head.png")).expect("the PNG was written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 64);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 64);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_render_without_a_display_session_prints_no_errors() {
    // No Wayland session: the GPU probe of the auto backend must not make
    // Mesa's device-selection layer print "error: XDG_RUNTIME_DIR is invalid
    // or not set" on a render that succeeds.
    let dir = temp_dir_cli("no-session");
    let png = dir.join("x.png");
    let out = common::command()
        .args(small_blobs(png.to_str().unwrap(), &["--shading", "none"]))
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("NODEVICE_SELECT")
        .output()
        .expect("run the fvr binary");
    let err = text(&out.stderr);
    assert!(out.status.success(), "fvr render failed:\n{}\n{err}", text(&out.stdout));
    assert!(png.is_file(), "no image written");
    let errors: Vec<&str> = err
        .lines()
        .filter(|l| l.to_ascii_lowercase().contains("error"))
        .collect();
    assert!(errors.is_empty(), "errors on stderr of a successful render:\n{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `fvr render` of the 32^3 blobs at 48x48 into `out`, plus `extra`.
fn small_blobs<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    [
        &[
            "render",
            "--phantom",
            "blobs",
            "--phantom-size",
            "32",
            "--size",
            "48",
            "--out",
            out,
        ][..],
        extra,
    ]
    .concat()
}

/// Every shading model with its term count (the table of `fvr_core::shading`).
const MODELS: [(&[&str], usize, &str); 7] = [
    (&["--shading", "none"], 1, "none (1 term volume)"),
    (&["--shading", "hemispherical"], 2, "hemispherical (2 term volumes)"),
    (
        &["--shading", "gchs"],
        2,
        "gchs (2 term volumes, baked for fixed lights)",
    ),
    (
        &["--shading", "gchs", "--relightable"],
        14,
        "gchs (14 term volumes, relightable)",
    ),
    (&["--shading", "sh"], 7, "sh order 2 (7 term volumes)"),
    (
        &["--shading", "sh", "--sh-order", "4"],
        16,
        "sh order 4 (16 term volumes)",
    ),
    (
        &["--shading", "diffuse"],
        2,
        "diffuse (2 term volumes, baked for fixed lights)",
    ),
];

fn finite_and_lit(name: &str, img: &Array2<f32>) -> f32 {
    assert_eq!(img.dim(), (48, 48), "{name}");
    assert!(img.iter().all(|v| v.is_finite()), "{name}: non-finite pixels");
    let hi = img.iter().fold(0.0f32, |m, &v| m.max(v));
    assert!(hi > 0.1, "{name}: maximum {hi}");
    hi
}

#[test]
fn every_shading_model_renders_a_finite_image() {
    let dir = temp_dir_cli("models");
    let mut images: Vec<(String, Array2<f32>)> = Vec::new();
    for (i, (flags, count, describe)) in MODELS.iter().enumerate() {
        for method in ["fvr", "raycast"] {
            let p = dir.join(format!("{i}-{method}.npy"));
            let out = ok(&small_blobs(
                p.to_str().unwrap(),
                &[flags, &["--method", method][..]].concat(),
            ));
            let name = format!("{flags:?} --method {method}");
            if method == "fvr" {
                assert!(out.contains(describe), "{name}: '{describe}' missing:\n{out}");
                assert!(out.contains("plan"), "{name}: no plan:\n{out}");
                if *count > 1 {
                    assert!(out.contains("shading terms"), "{name}: no term-volume time:\n{out}");
                }
            }
            finite_and_lit(&name, &read_npy(&p));
        }
        images.push((format!("{flags:?}"), read_npy(&dir.join(format!("{i}-fvr.npy")))));
    }
    // The models differ from plain FVR (and from each other, but for GCHS
    // baked and relightable, which are the same function).
    for (name, img) in &images[1..] {
        let e = relative_rmse(img.as_slice().unwrap(), images[0].1.as_slice().unwrap());
        assert!(e > 0.05, "{name} is plain FVR ({e:.2e})");
    }
    let e = relative_rmse(images[2].1.as_slice().unwrap(), images[3].1.as_slice().unwrap());
    println!("GCHS baked vs relightable: relative RMSE {e:.2e}");
    // The same function by two routes (2 and 14 term volumes, each with the
    // default kernel's slice error): measured 2.4e-5.
    assert!(e < 3e-4, "GCHS baked and relightable differ by {e:.2e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shaded_fvr_matches_the_shading_ray_caster() {
    // SH order 2, the default light, depth cue 0.5, on blobs 80^3 (1.6 to 3.8
    // voxels wide) with pixels of 0.9 voxel (finer than the volume's band, so
    // FVR's image is exact line integrals rather than low-passed): FVR with
    // an accurate kernel (--tolerance 1e-5, predicted 1.5e-6) against the
    // tricubic ray caster at step 0.25 of the voxel-wise shaded emission.
    // Their difference is the ray caster's interpolation error: halving the
    // step changes it by 3e-6, and it falls with the blob width in voxels at
    // third order like Catmull-Rom's error, the same with and without
    // shading (measured at 48^3, 64^3, 80^3: shaded 4.2e-3, 1.9e-3, 9.7e-4;
    // unshaded 5.2e-3, 1.8e-3, 7.7e-4). Bound 2e-3, twice the measured.
    let dir = temp_dir_cli("shaded");
    let common = [
        "render",
        "--phantom",
        "blobs",
        "--phantom-size",
        "80",
        "--size",
        "128",
        "--pixel-size",
        "0.9",
        "--shading",
        "sh",
    ];
    let render = |name: &str, extra: &[&str]| {
        let p = dir.join(name);
        ok(&[&common[..], extra, &["--out", p.to_str().unwrap()]].concat());
        read_npy(&p)
    };
    let fvr_args = ["--tolerance", "1e-5"];
    let rc_args = ["--method", "raycast", "--interp", "tricubic", "--step", "0.25"];
    let f = render("fvr.npy", &[&fvr_args[..], &["--depth-cue", "0.5"]].concat());
    let r = render("raycast.npy", &[&rc_args[..], &["--depth-cue", "0.5"]].concat());
    let e = relative_rmse(f.as_slice().unwrap(), r.as_slice().unwrap());
    // The cue and the shading must matter far more than that difference.
    let f0 = render("fvr-nocue.npy", &[&fvr_args[..], &["--depth-cue", "0"]].concat());
    let cue_effect = relative_rmse(f0.as_slice().unwrap(), r.as_slice().unwrap());
    let r0 = render("raycast-nocue.npy", &[&rc_args[..], &["--depth-cue", "0"]].concat());
    let e0 = relative_rmse(f0.as_slice().unwrap(), r0.as_slice().unwrap());
    println!(
        "shaded blobs 80^3, SH 2: FVR vs tricubic ray caster {e:.3e} (depth cue 0.5), {e0:.3e} (no cue); \
         the cue changes the image by {cue_effect:.3e}"
    );
    assert!(
        e < 2e-3,
        "FVR vs ray caster, SH 2 with depth cue 0.5: {e:.3e} (measured 9.7e-4)"
    );
    assert!(e0 < 2e-3, "FVR vs ray caster, SH 2 without depth cue: {e0:.3e}");
    assert!(cue_effect > 50.0 * e, "the depth cue changed little: {cue_effect:.3e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn env_map_lights_sh_shading() {
    // An environment map made by fvr itself: a ray-cast (non-negative) EXR
    // of the spheres phantom, 32x16, read as luminance.
    let dir = temp_dir_cli("envmap");
    let env = dir.join("env.exr");
    let env = env.to_str().unwrap();
    ok(&[
        "render",
        "--phantom",
        "spheres",
        "--phantom-size",
        "16",
        "--size",
        "32x16",
        "--method",
        "raycast",
        "--shading",
        "none",
        "--out",
        env,
    ]);
    let lit = dir.join("lit.npy");
    let out = ok(&small_blobs(lit.to_str().unwrap(), &["--env-map", env]));
    assert!(out.contains("environment"), "no environment in the report:\n{out}");
    assert!(
        !out.contains("default: from the upper left"),
        "the default light was added:\n{out}"
    );
    let plain = dir.join("plain.npy");
    ok(&small_blobs(plain.to_str().unwrap(), &[]));
    let both = dir.join("both.npy");
    ok(&small_blobs(
        both.to_str().unwrap(),
        &["--env-map", env, "--light", "0,0,1"],
    ));
    let rc = dir.join("rc.npy");
    ok(&small_blobs(
        rc.to_str().unwrap(),
        &["--env-map", env, "--method", "raycast"],
    ));
    let (a, b, c) = (read_npy(&lit), read_npy(&plain), read_npy(&both));
    finite_and_lit("env map", &a);
    finite_and_lit("env map, raycast", &read_npy(&rc));
    assert!(relative_rmse(a.as_slice().unwrap(), b.as_slice().unwrap()) > 0.05);
    assert!(relative_rmse(c.as_slice().unwrap(), a.as_slice().unwrap()) > 0.01);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn timings_table_separates_the_term_volumes_from_the_fft() {
    let dir = temp_dir_cli("timings");
    let p = dir.join("x.npy");
    let out = ok(&small_blobs(p.to_str().unwrap(), &["--timings", "--repeat", "3"]));
    for word in [
        "shading terms",
        "preprocess",
        "renderer setup",
        "frame (median of 3)",
        "slice",
        "inverse FFT",
        "frames per second",
        "total",
    ] {
        assert!(out.contains(word), "'{word}' missing from the timings:\n{out}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn plan_json(extra: &[&str]) -> serde_json::Value {
    let args = [
        &[
            "plan",
            "--phantom",
            "blobs",
            "--phantom-size",
            "32",
            "--size",
            "48",
            "--json",
        ][..],
        extra,
    ]
    .concat();
    let out = ok(&args);
    assert_eq!(out.trim().lines().count(), 1, "fvr {args:?}: not one line:\n{out}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("fvr {args:?}: not JSON ({e}):\n{out}"))
}

#[test]
fn plan_json_lists_the_term_volumes_of_each_model() {
    for (flags, count, describe) in MODELS {
        let v = plan_json(flags);
        let name = format!("{flags:?}");
        let terms = v["terms"]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: no terms list: {v}"));
        assert_eq!(terms.len(), count, "{name}: {v}");
        assert_eq!(v["term_count"], count, "{name}");
        assert_eq!(v["shading"]["term_set"], describe, "{name}");
        let total = v["spectral_bytes"].as_u64().expect("spectral_bytes");
        let mut sum = 0;
        for t in terms {
            assert!(t["name"].as_str().is_some_and(|s| !s.is_empty()), "{name}: {t}");
            assert_eq!(t["precision"], "f32", "{name}: {t}");
            sum += t["bytes"].as_u64().expect("bytes");
        }
        assert_eq!(sum, total, "{name}: the terms' bytes do not add up");
        assert_eq!(terms[0]["name"], "f", "{name}: the density comes first");
        for key in ["kernel", "sigma", "precision", "predicted_error", "memory_limit_bytes"] {
            assert!(!v[key].is_null(), "{name}: no {key}: {v}");
        }
        let frame = &v["per_frame"];
        let (samples, taps) = (
            frame["slice_samples"].as_u64().unwrap(),
            frame["kernel_taps"].as_u64().unwrap(),
        );
        let w = v["kernel_width"].as_u64().unwrap();
        assert_eq!(taps, w * w * w, "{name}");
        assert!(samples > 0, "{name}");
        // The default depth cue (0.25) doubles the slice work (kernel derivative).
        assert_eq!(frame["depth_cue_derivative"], true, "{name}");
        assert_eq!(
            frame["complex_multiply_adds"].as_u64().unwrap(),
            2 * samples * taps * count as u64,
            "{name}"
        );
        assert_eq!(frame["inverse_fft"], v["frame_grid"], "{name}");
        assert_eq!(v["shading"]["depth_cue"], 0.25, "{name}");
    }
    // Plain FVR without depth cue: one term, no derivative.
    let v = plan_json(&["--shading", "none", "--depth-cue", "0"]);
    let frame = &v["per_frame"];
    assert_eq!(frame["depth_cue_derivative"], false);
    assert_eq!(
        frame["complex_multiply_adds"].as_u64().unwrap(),
        frame["slice_samples"].as_u64().unwrap() * frame["kernel_taps"].as_u64().unwrap()
    );
    // Lights, tolerance and f64 reach the plan.
    let v = plan_json(&["--light", "1,0,0:2", "--light", "0,1,0", "--tolerance", "1e-8"]);
    assert_eq!(v["shading"]["lights"].as_array().unwrap().len(), 2);
    assert_eq!(v["shading"]["lights"][0]["intensity"], 2.0);
    assert_eq!(v["precision"], "f64");
    assert_eq!(v["terms"][1]["precision"], "f64");
}

#[test]
fn plan_of_the_bundled_head_does_not_load_it() {
    // Only the header is read: the plan of the 181x217x181 head is instant.
    let t = std::time::Instant::now();
    let out = ok(&["plan"]);
    for word in [
        "181x217x181",
        "not loaded",
        "term set",
        "sh order 2 (7 term volumes)",
        "|grad f| Y(2,2)",
        "predicted error",
        "frame grid",
        "per frame",
        "complex multiply-adds",
        "inverse FFT",
    ] {
        assert!(out.contains(word), "'{word}' missing from fvr plan:\n{out}");
    }
    assert!(!out.contains("wrote"), "fvr plan rendered:\n{out}");
    assert!(t.elapsed().as_secs_f64() < 5.0, "fvr plan took {:?}", t.elapsed());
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
    let dir = temp_dir_cli("errors");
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

#[test]
fn bad_shading_options_are_reported_without_output() {
    let dir = temp_dir_cli("shading-errors");
    let inputs = temp_dir_cli("shading-inputs");
    let out = dir.join("x.npy");
    let out = out.to_str().unwrap();
    let not_exr = inputs.join("not-an-image.exr");
    std::fs::write(&not_exr, "hello").unwrap();
    let not_exr = not_exr.to_str().unwrap();
    let missing = inputs.join("no-such-map.exr");
    let missing = missing.to_str().unwrap();
    let cases: &[(&[&str], &[&str])] = &[
        (&["--light", "0,0,0"], &["--light", "non-zero"]),
        (&["--light", "nan,0,1"], &["--light"]),
        (&["--light", "1,0"], &["--light", "X,Y,Z"]),
        (&["--light", "1,0,0:-2"], &["--light", "intensity"]),
        (&["--light", "1,0,0:inf"], &["--light", "intensity"]),
        (&["--light", "1,0,0:bright"], &["--light", "intensity"]),
        (&["--depth-cue", "1.5"], &["--depth-cue", "between 0 and 1"]),
        (&["--depth-cue", "-0.1"], &["--depth-cue"]),
        (&["--depth-cue", "nan"], &["--depth-cue"]),
        (&["--ambient", "nan"], &["--ambient"]),
        (&["--diffuse", "inf"], &["--diffuse"]),
        (&["--smooth", "-1"], &["--smooth"]),
        (&["--sh-order", "3"], &["--sh-order", "2 or 4"]),
        (&["--shading", "phong"], &["--shading", "unknown shading"]),
        (
            &["--shading", "gchs", "--env-map", not_exr],
            &["--env-map", "--shading sh"],
        ),
        (
            &["--shading", "none", "--env-map", not_exr],
            &["--env-map", "--shading sh"],
        ),
        (&["--env-map", missing], &["--env-map", "no-such-map.exr"]),
        (&["--env-map", not_exr], &["--env-map", "not-an-image.exr", "OpenEXR"]),
        (&["--memory", "1M"], &["--memory", "MiB", "--shading none 1"]),
        (&["--memory", "lots"], &["--memory", "byte count"]),
    ];
    for (extra, needles) in cases {
        for needle in *needles {
            fails(&dir, &phantom16(&[extra, &["--out", out][..]].concat()), needle);
        }
        // `plan` shares the options and their checks.
        let plan = [&["plan", "--phantom", "blobs", "--phantom-size", "16"][..], extra].concat();
        fails(&dir, &plan, needles[0]);
    }
    // The ray caster checks the same scene.
    fails(
        &dir,
        &phantom16(&["--method", "raycast", "--depth-cue", "2", "--out", out]),
        "--depth-cue",
    );
    fails(
        &dir,
        &phantom16(&["--method", "raycast", "--light", "0,0,0", "--out", out]),
        "--light",
    );
    // Over the memory limit in MiB, for render.
    fails(
        &dir,
        &[
            "render",
            "--phantom",
            "blobs",
            "--phantom-size",
            "64",
            "--memory-limit",
            "1",
            "--out",
            out,
        ],
        "--memory-limit 1",
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&inputs);
}

#[test]
fn a_batch_of_views_equals_single_renders_of_each() {
    use ndarray::Array3;
    let dir = temp_dir_cli("views");
    let csv = dir.join("views.csv");
    // A header, a comment, a view with its own up, two without.
    std::fs::write(
        &csv,
        "x,y,z,ux,uy,uz\n# three views\n0.5,-1,-0.45\n1,0.2,0,0,0,1\n0,0,1\n",
    )
    .unwrap();
    let stack_path = dir.join("stack.npy");
    let singles: [&[&str]; 3] = [
        &["--view", "0.5,-1,-0.45"],
        &["--view", "1,0.2,0", "--up", "0,0,1"],
        &["--view", "0,0,1"],
    ];
    // Shaded with the default light (it follows each view) and unshaded.
    for shading in [&["--shading", "sh"][..], &["--shading", "none"][..]] {
        let report = ok(&small_blobs(
            stack_path.to_str().unwrap(),
            &[&["--views", csv.to_str().unwrap()][..], shading].concat(),
        ));
        assert!(report.contains("views       3 from"), "{report}");
        let file = std::fs::File::open(&stack_path).unwrap();
        let stack = Array3::<f32>::read_npy(file).unwrap();
        assert_eq!(stack.dim(), (3, 48, 48));
        for (i, view) in singles.iter().enumerate() {
            let single = dir.join(format!("single{i}.npy"));
            ok(&small_blobs(single.to_str().unwrap(), &[*view, shading].concat()));
            let one = read_npy(&single);
            let slot = stack.index_axis(ndarray::Axis(0), i);
            let e = relative_rmse(slot.as_slice().unwrap(), one.as_slice().unwrap());
            println!("{shading:?} view {i}: batch against a single render, relative RMSE {e:e} (bound 1e-6)");
            assert!(e <= 1e-6, "{shading:?} view {i}: {e:e}");
        }
    }
    // GCHS bakes one light unless its relightable term volumes are planned:
    // a batch whose default light follows the views plans them (and says
    // so), where each single render bakes its own view's light. Both are
    // the same cubic in N.L, each within the plan's tolerance (2e-3) of
    // the exact image, so they agree within that.
    let gchs = ["--shading", "gchs"];
    let out = fvr(&small_blobs(
        stack_path.to_str().unwrap(),
        &[&["--views", csv.to_str().unwrap()][..], &gchs].concat(),
    ));
    let (report, notes) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{report}\n{notes}");
    assert!(notes.contains("relightable term volumes"), "{notes}");
    assert!(report.contains("views       3 from"), "{report}");
    let stack = Array3::<f32>::read_npy(std::fs::File::open(&stack_path).unwrap()).unwrap();
    for (i, view) in singles.iter().enumerate() {
        let single = dir.join(format!("gchs{i}.npy"));
        ok(&small_blobs(single.to_str().unwrap(), &[*view, &gchs].concat()));
        let one = read_npy(&single);
        let slot = stack.index_axis(ndarray::Axis(0), i);
        let e = relative_rmse(slot.as_slice().unwrap(), one.as_slice().unwrap());
        println!("gchs view {i}: relightable batch against a baked single render, relative RMSE {e:e} (bound 2e-3)");
        assert!(e <= 2e-3, "gchs view {i}: {e:e}");
    }
    // Exact diffuse shading has no relightable set: refused before the load.
    let refused = dir.join("diffuse.npy");
    let out = fvr(&small_blobs(
        refused.to_str().unwrap(),
        &["--views", csv.to_str().unwrap(), "--shading", "diffuse"],
    ));
    let e = text(&out.stderr);
    assert!(!out.status.success() && !e.contains("panicked"), "{e}");
    assert!(
        e.contains("--views with --shading diffuse") && e.contains("--light"),
        "{e}"
    );
    assert!(!refused.exists());
    // The same views from an (N, 6) .npy, and as numbered PNGs.
    let rows = ndarray::arr2(&[[0.5, -1.0, -0.45, 0.0, 0.0, 1.0], [1.0, 0.2, 0.0, 0.0, 0.0, 1.0]]);
    let npy = dir.join("views.npy");
    ndarray_npy::write_npy(&npy, &rows).unwrap();
    let pattern = dir.join("frame_%03d.png");
    let report = ok(&small_blobs(
        pattern.to_str().unwrap(),
        &["--views", npy.to_str().unwrap()],
    ));
    assert!(report.contains("2 PNGs"), "{report}");
    assert!(dir.join("frame_000.png").exists() && dir.join("frame_001.png").exists());
    assert!(!dir.join("frame_002.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_view_lists_are_reported_without_output() {
    let dir = temp_dir_cli("views-errors");
    let inputs = temp_dir_cli("views-inputs");
    let out = dir.join("s.npy");
    let out = out.to_str().unwrap();
    let write = |name: &str, text: &str| {
        let p = inputs.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let short = write("short.csv", "1,0,0\n1,0\n");
    fails(
        &dir,
        &phantom16(&["--views", &short, "--out", out]),
        "line 2: 2 numbers",
    );
    let word = write("word.csv", "1,0,0\n0,one,0\n");
    fails(
        &dir,
        &phantom16(&["--views", &word, "--out", out]),
        "line 2: \"one\" is not a number",
    );
    let zero = write("zero.csv", "1,0,0\n0,0,0\n");
    fails(&dir, &phantom16(&["--views", &zero, "--out", out]), "line 2");
    let empty = write("empty.csv", "# nothing\n");
    fails(&dir, &phantom16(&["--views", &empty, "--out", out]), "holds no views");
    let missing = inputs.join("missing.csv");
    fails(
        &dir,
        &phantom16(&["--views", missing.to_str().unwrap(), "--out", out]),
        "missing.csv",
    );
    let good = write("good.csv", "1,0,0\n");
    let png = dir.join("one.png");
    fails(
        &dir,
        &phantom16(&["--views", &good, "--out", png.to_str().unwrap()]),
        "%d",
    );
    fails(
        &dir,
        &phantom16(&["--views", &good, "--view", "1,0,0", "--out", out]),
        "--view",
    );
    fails(
        &dir,
        &phantom16(&["--views", &good, "--method", "raycast", "--out", out]),
        "--method fvr",
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&inputs);
}
