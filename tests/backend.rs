//! `fvr render --backend` and `--colormap`: the GPU frame against the CPU
//! frame through the CLI (on lavapipe in CI), the `auto` choice and its
//! reasons, and the refusals.
//!
//! Bound: the GPU and CPU projections (`.npy`, exact f32) agree to a
//! relative RMSE of 1e-5, the f32 bound of fvr-gpu's own tests.

use std::path::Path;

use ndarray::Array2;
use ndarray_npy::ReadNpyExt;

use crate::common;
use common::{fvr, ok, text};

fn temp_dir(name: &str) -> std::path::PathBuf {
    common::temp_dir("backend", name)
}

fn read_npy(path: &Path) -> Array2<f32> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    Array2::<f32>::read_npy(file).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// `|a - b| / |b|` over all pixels.
fn relative_rmse(a: &Array2<f32>, b: &Array2<f32>) -> f64 {
    assert_eq!(a.dim(), b.dim());
    fvr_core::image::relative_rmse(
        a.as_slice().expect("standard layout"),
        b.as_slice().expect("standard layout"),
    )
}

fn render_args<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    [
        &[
            "render",
            "--phantom",
            "blobs",
            "--phantom-size",
            "32",
            "--size",
            "48x40",
            "--out",
            out,
        ][..],
        extra,
    ]
    .concat()
}

#[test]
fn gpu_backend_renders_the_cpu_frame() {
    let Some(ctx) = fvr_gpu::test_context() else { return };
    let software = ctx.is_software();
    drop(ctx);
    let dir = temp_dir("agree");
    let models: [&[&str]; 4] = [
        &["--shading", "none", "--depth-cue", "0"],
        &["--shading", "gchs", "--kernel", "trilinear"],
        &["--shading", "sh", "--depth-cue", "0.5"],
        &["--shading", "diffuse", "--kernel", "es6"],
    ];
    for (i, model) in models.iter().enumerate() {
        let cpu = dir.join(format!("cpu{i}.npy"));
        let gpu = dir.join(format!("gpu{i}.npy"));
        let report = ok(&render_args(
            cpu.to_str().unwrap(),
            &[model, &["--backend", "cpu"][..]].concat(),
        ));
        assert!(report.contains("backend     CPU"), "{report}");
        let report = ok(&render_args(
            gpu.to_str().unwrap(),
            &[model, &["--backend", "gpu"][..]].concat(),
        ));
        let line = report
            .lines()
            .find(|l| l.starts_with("backend"))
            .expect("a backend line");
        assert!(line.starts_with("backend     GPU, "), "{line}");
        if software {
            assert!(line.contains("software rasterizer"), "{line}");
        }
        let rmse = relative_rmse(&read_npy(&gpu), &read_npy(&cpu));
        println!(
            "{}: --backend gpu vs cpu, relative RMSE {rmse:.2e} (bound 1e-5)",
            model.join(" ")
        );
        assert!(rmse < 1e-5, "{model:?}: {rmse:e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn auto_says_which_backend_and_why() {
    let dir = temp_dir("auto");
    let out = dir.join("auto.npy");
    let run = fvr(&render_args(out.to_str().unwrap(), &["--shading", "none"]));
    assert!(run.status.success(), "{}", text(&run.stderr));
    let (stdout, stderr) = (text(&run.stdout), text(&run.stderr));
    let line = stdout
        .lines()
        .find(|l| l.starts_with("backend"))
        .expect("a backend line");
    println!("{line}\n{stderr}");
    match fvr_gpu::GpuContext::new(&Default::default()) {
        Ok(ctx) if !ctx.is_software() => assert!(line.contains("GPU"), "{line}"),
        Ok(_) => {
            // Only a software rasterizer: auto keeps the faster CPU and says so.
            assert!(line.contains("CPU"), "{line}");
            assert!(stderr.contains("software rasterizer"), "{stderr}");
        }
        Err(_) => {
            assert!(line.contains("CPU"), "{line}");
            assert!(stderr.contains("rendering on the CPU"), "{stderr}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn gpu_backend_refuses_what_it_cannot_render() {
    let dir = temp_dir("refuse");
    let out = dir.join("x.npy");
    let run = fvr(&render_args(
        out.to_str().unwrap(),
        &["--backend", "gpu", "--precision", "f64"],
    ));
    let err = text(&run.stderr);
    assert!(!run.status.success());
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("--backend gpu") && err.contains("f64"), "{err}");
    assert!(!out.exists());
    let run = fvr(&render_args(out.to_str().unwrap(), &["--backend", "tpu"]));
    assert!(!run.status.success());
    assert!(text(&run.stderr).contains("--backend"), "{}", text(&run.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `FVR_GPU_SLICE_WORKGROUP` sets the GPU slice pass's workgroup shape and
/// `FVR_GPU_FFT_WORKGROUP` the inverse FFT's invocations and points: other
/// settings render the CPU frame and the backend line says so; a value
/// that is no setting, or a setting over the device's limits, is an error
/// naming the variable, with no output written.
#[test]
fn the_workgroup_variables_are_honoured_or_refused() {
    let Some(ctx) = fvr_gpu::test_context() else { return };
    let limits = ctx.limits();
    drop(ctx);
    let dir = temp_dir("workgroup");
    let (cpu, gpu) = (dir.join("cpu.npy"), dir.join("gpu.npy"));
    let model: &[&str] = &["--shading", "sh", "--depth-cue", "0.3"];
    ok(&render_args(
        cpu.to_str().unwrap(),
        &[model, &["--backend", "cpu"][..]].concat(),
    ));
    let args = render_args(gpu.to_str().unwrap(), &[model, &["--backend", "gpu"][..]].concat());
    let run = |vars: &[(&str, &str)]| {
        let mut command = common::command();
        for (name, value) in vars {
            command.env(name, value);
        }
        command.args(&args).output().expect("run the fvr binary")
    };
    let (slice, fft) = (fvr_gpu::SLICE_WORKGROUP_ENV, fvr_gpu::FFT_WORKGROUP_ENV);
    for (vars, says) in [
        (&[(slice, "32x4")][..], &["slice workgroup 32x4"][..]),
        (&[(fft, "128/512")][..], &["FFT workgroup 128/512"][..]),
        (
            &[(slice, "16x8"), (fft, "256/1024")][..],
            &["slice workgroup 16x8", "FFT workgroup 256/1024"][..],
        ),
    ] {
        let out = run(vars);
        let report = text(&out.stdout);
        assert!(out.status.success(), "{vars:?}: {}", text(&out.stderr));
        for s in says {
            assert!(report.contains(s), "{vars:?}: {report}");
        }
        let rmse = relative_rmse(&read_npy(&gpu), &read_npy(&cpu));
        println!("SH2 with depth cue, {vars:?} vs the CPU: relative RMSE {rmse:.2e} (bound 1e-5)");
        assert!(rmse < 1e-5, "{vars:?}: {rmse:e}");
        std::fs::remove_file(&gpu).expect("written");
    }
    let over_slice = format!("64x{}", limits.max_compute_invocations_per_workgroup / 64 + 1);
    // Over the device's invocations; past 1024 the value itself is refused.
    let threads_limit = limits.max_compute_invocations_per_workgroup;
    let over_threads = format!("{}/1024", threads_limit + 1);
    let over_threads_says = if threads_limit < 1024 {
        "max_compute_invocations_per_workgroup"
    } else {
        "from 1 to 1024"
    };
    let over_points = format!("64/{}", limits.max_compute_workgroup_storage_size / 16 + 1);
    for (name, value, says) in [
        (slice, "banana", "LxK"),
        (slice, "0x8", "from 1 to 1024"),
        (slice, over_slice.as_str(), "max_compute_invocations_per_workgroup"),
        (fft, "64x1024", "THREADS/POINTS"),
        (fft, "64/0", "from 1 to 65536"),
        (fft, over_threads.as_str(), over_threads_says),
        (fft, over_points.as_str(), "max_compute_workgroup_storage_size"),
    ] {
        let out = run(&[(name, value)]);
        let err = text(&out.stderr);
        println!("{name}={value}: {}", err.trim());
        assert!(!out.status.success(), "{name}={value}: accepted");
        assert!(!err.contains("panicked"), "{err}");
        let what = if name == slice {
            "slice workgroup"
        } else {
            "FFT workgroup"
        };
        assert!(err.contains(name) || err.contains(what), "{err}");
        assert!(err.contains(says), "{name}={value}: {err}");
        assert!(!gpu.exists(), "{name}={value}: output written");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn colormaps_write_grey_or_rgb_pngs() {
    let dir = temp_dir("colormap");
    for (map, colour) in [
        ("grey", image::ColorType::L8),
        ("inverted", image::ColorType::L8),
        ("hot", image::ColorType::Rgb8),
        ("cubehelix", image::ColorType::Rgb8),
    ] {
        let out = dir.join(format!("{map}.png"));
        ok(&render_args(
            out.to_str().unwrap(),
            &["--shading", "none", "--backend", "cpu", "--colormap", map],
        ));
        let img = image::open(&out).expect("decode");
        assert_eq!(img.color(), colour, "{map}");
        assert_eq!((img.width(), img.height()), (48, 40));
    }
    // Inverted is grey upside down, pixel for pixel (within the rounding
    // to 8 bits), and the display window spans the levels.
    let inv = image::open(dir.join("inverted.png")).expect("decode").to_luma8();
    let grey = image::open(dir.join("grey.png")).expect("decode").to_luma8();
    let worst = inv
        .pixels()
        .zip(grey.pixels())
        .map(|(a, b)| (i32::from(a[0]) + i32::from(b[0]) - 255).abs())
        .max()
        .unwrap();
    let (lo, hi) = grey.pixels().fold((255u8, 0u8), |(l, h), p| (l.min(p[0]), h.max(p[0])));
    assert!(
        worst <= 1 && lo == 0 && hi == 255,
        "inverted + grey off 255 by {worst}; grey {lo}..{hi}"
    );
    let run = fvr(&render_args(
        dir.join("x.png").to_str().unwrap(),
        &["--colormap", "jet"],
    ));
    assert!(!run.status.success());
    let err = text(&run.stderr);
    assert!(err.contains("--colormap") && err.contains("cubehelix"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_plan_too_big_for_the_textures_is_replanned_or_refused() {
    let Some(ctx) = fvr_gpu::test_context() else { return };
    // A thin volume whose long axis, oversampled twice, exceeds the
    // adapter's 3D texture side, while oversampled 1.5 times it fits.
    let limit = ctx.limits().max_texture_dimension_3d as usize;
    drop(ctx);
    let n = limit / 2 + 8;
    let dims = format!("4x{n}x4");
    let dir = temp_dir("replan");
    let out = dir.join("thin.npy");
    let base = [
        "render",
        "--phantom",
        "blobs",
        "--phantom-size",
        &dims,
        "--size",
        "32",
        "--shading",
        "none",
        "--backend",
        "gpu",
        "--out",
        out.to_str().unwrap(),
    ];
    let run = fvr(&base);
    let (stdout, stderr) = (text(&run.stdout), text(&run.stderr));
    assert!(run.status.success(), "{stderr}");
    println!("{stderr}");
    assert!(
        stderr.contains("max_texture_dimension_3d") && stderr.contains("planned oversampling 1.5"),
        "{stderr}"
    );
    assert!(
        stdout.contains("oversampling 1.5") && stdout.contains("backend     GPU"),
        "{stdout}"
    );
    std::fs::remove_file(&out).expect("written");
    // With the oversampling fixed there is no cheaper plan: a clear refusal, no output.
    let run = fvr(&[&base[..], &["--oversampling", "2"]].concat());
    let err = text(&run.stderr);
    assert!(!run.status.success());
    assert!(
        err.contains("--backend gpu") && err.contains("max_texture_dimension_3d"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn f16_textures_render_the_trilinear_frame() {
    let Some(ctx) = fvr_gpu::test_context() else { return };
    drop(ctx);
    let dir = temp_dir("f16");
    let (cpu, gpu) = (dir.join("cpu.npy"), dir.join("gpu.npy"));
    let model: &[&str] = &["--shading", "sh", "--kernel", "trilinear", "--depth-cue", "0.3"];
    ok(&render_args(
        cpu.to_str().unwrap(),
        &[model, &["--backend", "cpu"][..]].concat(),
    ));
    let report = ok(&render_args(
        gpu.to_str().unwrap(),
        &[model, &["--backend", "gpu", "--gpu-textures", "f16"][..]].concat(),
    ));
    assert!(report.contains("rgba16float"), "{report}");
    let rmse = relative_rmse(&read_npy(&gpu), &read_npy(&cpu));
    // fvr-gpu's packed bound: f16 rounding (2^-11 relative) at most.
    println!("SH2 trilinear, f16 textures vs the CPU: relative RMSE {rmse:.2e} (bound 5e-4)");
    assert!(rmse < 5e-4, "{rmse:e}");
    let run = fvr(&render_args(
        gpu.to_str().unwrap(),
        &["--backend", "gpu", "--gpu-textures", "f16", "--kernel", "es4"],
    ));
    let err = text(&run.stderr);
    assert!(!run.status.success() && err.contains("--kernel trilinear"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
