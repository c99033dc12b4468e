//! The GPU slice against the CPU's, on lavapipe-sized problems (volumes
//! 32^3 to 48^3, images about 64x64).
//!
//! The reference is built from fvr-core's public API alone: per bin,
//! `SpectralVolume::evaluate_with_derivative` (the interpolated spectrum
//! the CPU slicer puts on the plane, in f32 like the CPU frame) combined
//! with the renderer's documented term weights, depth cue, smoothing,
//! image phase and Nyquist trapezoid. It is the CPU renderer's slice
//! buffer up to f32 rounding, so the bound is the f32 one.
//!
//! Bound: relative RMSE (over the whole complex slice) below 1e-5 for f32.

use fvr_core::kernel::Kernel;
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::renderer::{Emission, FrameGrid, RenderError, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, ImageGeometry, View, Volume};
use fvr_gpu::{test_context, GpuContext, GpuError, GpuFrameFft, GpuOptions, GpuSlicer, GpuSpectrum};
use num_complex::Complex;

use crate::common;
use common::{crop, image_from_slice};

/// The f32 bound on the GPU slice's relative RMSE against the CPU's.
const SLICE_BOUND: f64 = 1e-5;

fn volumes(dims: [usize; 3], spacing: [f64; 3], terms: usize) -> Vec<Volume> {
    let (_, f) = phantom::build(PhantomKind::Blobs, dims, spacing);
    let mut out = vec![f.clone()];
    if terms > 1 {
        // A second, different term: the squared density plus a ramp.
        let values: Vec<f32> = f
            .as_slice()
            .iter()
            .enumerate()
            .map(|(i, &v)| v * v + 0.01 * (i % dims[0]) as f32)
            .collect();
        out.push(Volume::from_vec(dims, spacing, values).expect("volume"));
    }
    // More: the density times a different plane wave each.
    let [nx, ny, nz] = dims;
    for t in 2..terms {
        let (a, b, c) = (t as f32, (t % 3) as f32, (t % 2) as f32);
        let values: Vec<f32> = f
            .as_slice()
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let (x, y, z) = ((i % nx) as f32, ((i / nx) % ny) as f32, (i / (nx * ny)) as f32);
                let phase = std::f32::consts::TAU * (a * x / nx as f32 + b * y / ny as f32 + c * z / nz as f32);
                v * (1.0 + 0.5 * phase.cos())
            })
            .collect();
        out.push(Volume::from_vec(dims, spacing, values).expect("volume"));
    }
    out
}

/// Weights for `n` terms: varied constants and gradients.
fn many_weights(n: usize) -> Vec<TermWeight> {
    (0..n)
        .map(|t| TermWeight {
            constant: [0.7, 1.3, 0.3, -0.2, 0.5, 0.15, -0.4][t % 7],
            gradient: DVec3::new(0.3, -0.2, 0.5) * (1.0 / (1 + t) as f64) * if t % 2 == 0 { 1.0 } else { -0.5 },
        })
        .collect()
}

/// The CPU slice `[k][l]` from `evaluate_with_derivative`, as the renderer forms it.
fn reference_slice(
    spec: &SpectralVolume<f32>,
    grid: &FrameGrid,
    view: &View,
    emission: &Emission<'_>,
) -> Vec<Complex<f64>> {
    let (mu, mv) = (grid.mu, grid.mv);
    let ku = mu / 2 + 1;
    let img = grid.image;
    let p = img.pixel_size;
    let (du, dv) = (1.0 / (mu as f64 * p), 1.0 / (mv as f64 * p));
    let tau = 2.0 * std::f64::consts::PI;
    let delta_u = if img.width.is_multiple_of(2) { 0.5 } else { 0.0 };
    let delta_v = if img.height.is_multiple_of(2) { 0.5 } else { 0.0 };
    let nt = spec.shape().terms;
    let scale_ref = spec.terms().iter().fold(0.0f64, |m, t| m.max(t.scale));
    let norm = 1.0 / (spec.voxel_volume() * scale_ref);
    let cue = emission.depth_cue;
    let depth = 2.0 * spec.bounding_radius();
    let s = emission.gradient_smoothing;
    let (right, up, dir) = (view.right(), view.up(), view.direction());
    let half = (mv / 2) as i64;
    let mut f = vec![Complex::new(0.0, 0.0); nt];
    let mut df = vec![Complex::new(0.0, 0.0); nt];
    let mut value = |k: usize, ls: i64| -> Complex<f64> {
        let w = right * (k as f64 * du) + up * (ls as f64 * dv);
        spec.evaluate_with_derivative(w.to_array(), dir, &mut f, &mut df);
        let g = (-2.0 * std::f64::consts::PI.powi(2) * s * s * w.length_squared()).exp();
        let mut sum = Complex::new(0.0, 0.0);
        for t in 0..nt {
            let tw = emission.weights[t];
            let b = f[t] * (1.0 - cue / 2.0) - Complex::new(0.0, cue / (tau * depth)) * df[t];
            let c = Complex::new(tw.constant, tau * g * tw.gradient.dot(w));
            sum += c * b + f[t] * (g * cue * tw.gradient.dot(dir) / depth);
        }
        let phase = Complex::from_polar(
            1.0,
            tau * (k as f64 * delta_u / mu as f64 + ls as f64 * delta_v / mv as f64),
        );
        // The band-edge window (fvr_core::window): the volume factor, zero
        // past the skip edge, and the image factor.
        let sp = spec.spacing();
        let x = [2.0 * sp[0] * w.x, 2.0 * sp[1] * w.y, 2.0 * sp[2] * w.z];
        let edge = spec.skip_edge();
        let volume = if x.iter().any(|v| v.abs() > edge * (1.0 + 1e-12)) {
            0.0
        } else {
            x.iter().map(|&v| fvr_core::window::taper(v)).product::<f64>()
        };
        let image =
            fvr_core::window::taper(2.0 * p * k as f64 * du) * fvr_core::window::taper(2.0 * p * ls as f64 * dv);
        sum * phase * norm * (volume * image)
    };
    let mut out = vec![Complex::new(0.0, 0.0); ku * mv];
    for k in 0..ku {
        for l in 0..mv {
            let ls = if l as i64 >= half {
                l as i64 - mv as i64
            } else {
                l as i64
            };
            out[k * mv + l] = if ls == -half {
                (value(k, -half) + value(k, half)) * 0.5
            } else {
                value(k, ls)
            };
        }
    }
    out
}

struct Case {
    name: &'static str,
    dims: [usize; 3],
    spacing: [f64; 3],
    kernel: Kernel,
    sigma: f64,
    image: (usize, usize),
    view: DVec3,
    weights: Vec<TermWeight>,
    smoothing: f64,
    cue: f64,
}

/// The GPU slice's relative RMSE against the reference slice, and its
/// largest difference over the reference's peak (all values finite).
fn against_reference(got: &[Complex<f32>], want: &[Complex<f64>]) -> (f64, f64) {
    assert_eq!(got.len(), want.len());
    let (mut num, mut den, mut worst) = (0.0f64, 0.0f64, 0.0f64);
    let peak = want.iter().fold(0.0f64, |m, v| m.max(v.norm()));
    for (g, w) in got.iter().zip(want) {
        let d = Complex::new(g.re as f64, g.im as f64) - w;
        num += d.norm_sqr();
        den += w.norm_sqr();
        worst = worst.max(d.norm() / peak);
        assert!(g.re.is_finite() && g.im.is_finite(), "non-finite GPU value");
    }
    ((num / den).sqrt(), worst)
}

fn run_case(ctx: &GpuContext, case: &Case) -> f64 {
    let vols = volumes(case.dims, case.spacing, case.weights.len());
    let refs: Vec<&Volume> = vols.iter().collect();
    let spec = SpectralVolume::<f32>::build(&refs, case.kernel, case.sigma, |_| {}).expect("spectrum");
    let t0 = std::time::Instant::now();
    let gpu = GpuSpectrum::upload(ctx, &spec).expect("upload");
    let upload = t0.elapsed();
    let image = ImageGeometry::covering(case.image.0, case.image.1, spec.bounding_radius()).expect("geometry");
    let mut slicer = GpuSlicer::new(ctx, &gpu, image).expect("slicer");
    let view = View::looking(case.view).expect("view");
    let emission = Emission {
        weights: &case.weights,
        gradient_smoothing: case.smoothing,
        depth_cue: case.cue,
    };
    let t1 = std::time::Instant::now();
    slicer.slice(ctx, &view, &emission).expect("slice");
    let got = slicer.read_slice(ctx).expect("readback");
    let sliced = t1.elapsed();
    // A second frame: pipelines are compiled (lavapipe JITs on first use).
    let t2 = std::time::Instant::now();
    slicer.slice(ctx, &view, &emission).expect("slice");
    let again = t2.elapsed();
    let grid = slicer.frame_grid();
    assert_eq!(
        grid,
        FrameGrid::for_spectrum(image, &fvr_core::renderer::SpectrumFacts::of(&spec))
    );
    let want = reference_slice(&spec, &grid, &view, &emission);
    let (rmse, worst) = against_reference(&got, &want);
    println!(
        "{}: {} terms, {}, grid {}x{} (slice {}x{}), GPU vs CPU slice relative RMSE {rmse:.2e} (max {worst:.2e} of peak); \
         upload {:.0} ms, first slice + readback {:.0} ms, next slice {:.1} ms on {}",
        case.name,
        case.weights.len(),
        case.kernel.describe(),
        grid.mu,
        grid.mv,
        grid.mu / 2 + 1,
        grid.mv,
        upload.as_secs_f64() * 1e3,
        sliced.as_secs_f64() * 1e3,
        again.as_secs_f64() * 1e3,
        ctx.describe()
    );
    rmse
}

#[test]
fn gpu_slice_matches_cpu_slice() {
    let Some(ctx) = test_context() else { return };
    let oblique = DVec3::new(0.8, -0.45, -0.35);
    let cases = [
        Case {
            name: "trilinear, plain",
            dims: [40, 36, 32],
            spacing: [1.0, 0.8, 1.25],
            kernel: Kernel::Trilinear,
            sigma: 2.0,
            image: (64, 64),
            view: oblique,
            weights: vec![TermWeight::constant(1.0)],
            smoothing: 0.0,
            cue: 0.0,
        },
        Case {
            name: "es6, two terms, gradients, smoothing, depth cue",
            dims: [36, 40, 32],
            spacing: [1.0, 0.8, 1.25],
            kernel: Kernel::exp_semicircle(6, 2.0),
            sigma: 2.0,
            image: (63, 50),
            view: DVec3::new(-0.3, 0.9, 0.25),
            weights: vec![
                TermWeight {
                    constant: 0.7,
                    gradient: DVec3::new(0.3, -0.2, 0.5),
                },
                TermWeight {
                    constant: 1.3,
                    gradient: DVec3::new(-0.4, 0.1, 0.2),
                },
            ],
            smoothing: 1.5,
            cue: 0.4,
        },
        Case {
            name: "es4, axis view, depth cue",
            dims: [32, 32, 33],
            spacing: [1.0; 3],
            kernel: Kernel::exp_semicircle(4, 2.0),
            sigma: 2.0,
            image: (64, 64),
            view: DVec3::new(0.0, 0.0, 1.0),
            weights: vec![TermWeight::constant(1.0)],
            smoothing: 0.0,
            cue: 0.25,
        },
        Case {
            name: "es8, diagonal view",
            dims: [32, 32, 32],
            spacing: [1.0; 3],
            kernel: Kernel::exp_semicircle(8, 2.0),
            sigma: 2.0,
            image: (64, 64),
            view: DVec3::new(1.0, 1.0, 1.0),
            weights: vec![TermWeight::constant(1.0)],
            smoothing: 0.0,
            cue: 0.0,
        },
    ];
    let mut failures = Vec::new();
    for case in cases.iter().chain(&group_cases()) {
        let rmse = run_case(&ctx, case);
        if rmse.is_nan() || rmse >= SLICE_BOUND {
            failures.push(format!("{}: {rmse:.2e}", case.name));
        }
    }
    assert!(failures.is_empty(), "over the bound {SLICE_BOUND:e}: {failures:?}");
}

/// More terms than one texture group holds (eight): groups of 8 and 3, so
/// a dispatch that adds to the slice and pipelines for two group sizes.
fn group_cases() -> Vec<Case> {
    vec![
        Case {
            name: "es4, 11 terms, gradients, smoothing, depth cue",
            dims: [32, 30, 28],
            spacing: [1.0, 1.1, 0.9],
            kernel: Kernel::exp_semicircle(4, 2.0),
            sigma: 2.0,
            image: (60, 64),
            view: DVec3::new(0.8, -0.45, -0.35),
            weights: many_weights(11),
            smoothing: 1.0,
            cue: 0.3,
        },
        Case {
            name: "trilinear, 9 terms, gradients",
            dims: [32, 32, 32],
            spacing: [1.0; 3],
            kernel: Kernel::Trilinear,
            sigma: 2.0,
            image: (64, 64),
            view: DVec3::new(-0.6, -0.2, 0.7),
            weights: many_weights(9),
            smoothing: 0.5,
            cue: 0.0,
        },
    ]
}

/// A device whose `max_sampled_textures_per_shader_stage` is below eight
/// gets smaller texture groups (the `slice_terms_4/2/1` entry points) and
/// the same slice.
#[test]
fn lowered_texture_limit_gives_smaller_groups() {
    let Some(ctx) = test_context() else { return };
    for limit in [5, 3, 1] {
        let options = GpuOptions {
            prefer_software: true,
            limits: Some(fvr_gpu::wgpu::Limits {
                max_sampled_textures_per_shader_stage: limit,
                ..ctx.limits()
            }),
            ..Default::default()
        };
        let small = GpuContext::new(&options).expect("device with lowered limits");
        assert_eq!(small.limits().max_sampled_textures_per_shader_stage, limit);
        println!("max_sampled_textures_per_shader_stage = {limit}:");
        let case = &group_cases()[0];
        let rmse = run_case(&small, case);
        assert!(rmse < SLICE_BOUND, "{}: {rmse:e}", case.name);
    }
}

/// Every workgroup shape `fvr bench` compares gives the reference slice,
/// and the default shape's slice: each invocation computes its bin alone
/// (no workgroup memory), so the shape changes the order the bins are
/// computed in, not their arithmetic. The image (47x37, slice 38x48 bins)
/// leaves partial workgroups at both edges for every shape. Bound against
/// the default shape: 1e-6 of the peak (a compiler that contracted
/// differently per pipeline); lavapipe gives identical slices.
/// A shape over the device's workgroup limits is refused, naming the limit.
#[test]
fn every_workgroup_shape_gives_the_same_slice() {
    use fvr_gpu::SliceWorkgroup;
    let Some(ctx) = test_context() else { return };
    let vols = volumes([34, 30, 28], [1.0, 1.1, 0.9], 3);
    let refs: Vec<&Volume> = vols.iter().collect();
    let spec = SpectralVolume::<f32>::build(&refs, Kernel::exp_semicircle(4, 2.0), 2.0, |_| {}).expect("spectrum");
    let gpu = GpuSpectrum::upload(&ctx, &spec).expect("upload");
    let image = ImageGeometry::covering(47, 37, spec.bounding_radius()).expect("geometry");
    let view = View::looking(DVec3::new(0.8, -0.45, -0.35)).expect("view");
    let weights = many_weights(3);
    let limits = ctx.limits();
    for cue in [0.0, 0.3] {
        let emission = Emission {
            weights: &weights,
            gradient_smoothing: 1.1,
            depth_cue: cue,
        };
        let mut default = None;
        for shape in SliceWorkgroup::SWEEP {
            let mut slicer = match GpuSlicer::with_workgroup(&ctx, &gpu, image, shape) {
                Ok(s) => s,
                Err(e) => {
                    assert!(shape.check(&limits).is_err(), "{shape}: {e}");
                    println!("workgroup {shape}: over this device's limits ({e})");
                    continue;
                }
            };
            assert_eq!(slicer.workgroup(), shape);
            slicer.slice(&ctx, &view, &emission).expect("slice");
            let got = slicer.read_slice(&ctx).expect("readback");
            let want = reference_slice(&spec, &slicer.frame_grid(), &view, &emission);
            let (rmse, _) = against_reference(&got, &want);
            let default = default.get_or_insert_with(|| got.clone());
            let peak = default.iter().fold(0.0f32, |m, v| m.max(v.norm()));
            let apart = got
                .iter()
                .zip(default.iter())
                .fold(0.0f32, |m, (a, b)| m.max((a - b).norm()))
                / peak;
            println!(
                "workgroup {shape} ({} invocations), depth cue {cue}: relative RMSE {rmse:.2e} against the \
                 reference (bound {SLICE_BOUND:.0e}), {apart:.1e} of the peak from {} (bound 1e-6)",
                shape.invocations(),
                SliceWorkgroup::DEFAULT
            );
            assert!(rmse < SLICE_BOUND, "{shape}: {rmse:e}");
            assert!(apart <= 1e-6, "{shape}: {apart:e} from the default shape");
        }
    }
    let over = SliceWorkgroup {
        l: 64,
        k: limits.max_compute_invocations_per_workgroup / 64 + 1,
    };
    let err = GpuSlicer::with_workgroup(&ctx, &gpu, image, over).expect_err("over the invocation limit");
    println!("refused: {err}");
    assert!(
        matches!(
            err,
            GpuError::ExceedsLimit {
                limit_name: "max_compute_invocations_per_workgroup" | "max_compute_workgroup_size_y",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn frame_parameters_are_checked() {
    let Some(ctx) = test_context() else { return };
    let vols = volumes([32, 32, 32], [1.0; 3], 1);
    let spec = SpectralVolume::<f32>::build(&[&vols[0]], Kernel::Trilinear, 2.0, |_| {}).expect("spectrum");
    let gpu = GpuSpectrum::upload(&ctx, &spec).expect("upload");
    let image = ImageGeometry::covering(64, 64, spec.bounding_radius()).expect("geometry");
    let mut slicer = GpuSlicer::new(&ctx, &gpu, image).expect("slicer");
    let view = View::looking(DVec3::new(1.0, 0.2, 0.1)).expect("view");
    let two = [TermWeight::constant(1.0); 2];
    let err = slicer
        .slice(&ctx, &view, &Emission::new(&two))
        .expect_err("two weights, one term");
    assert!(
        matches!(err, GpuError::Render(RenderError::TermCount { got: 2, want: 1 })),
        "{err}"
    );
    let one = [TermWeight::constant(1.0)];
    let bad = Emission {
        depth_cue: 1.5,
        ..Emission::new(&one)
    };
    let err = slicer.slice(&ctx, &view, &bad).expect_err("cue out of range");
    assert!(
        matches!(err, GpuError::Render(RenderError::BadParameter { .. })),
        "{err}"
    );
    // The slicer still works after refused frames.
    slicer.slice(&ctx, &view, &Emission::new(&one)).expect("slice");
}

#[test]
fn spectrum_over_the_device_limit_is_refused() {
    let Some(ctx) = test_context() else { return };
    // A device that allows only 64 texels per 3D texture side.
    let options = GpuOptions {
        prefer_software: true,
        limits: Some(fvr_gpu::wgpu::Limits {
            max_texture_dimension_3d: 64,
            ..ctx.limits()
        }),
        ..Default::default()
    };
    let small = GpuContext::new(&options).expect("device with lowered limits");
    assert_eq!(small.limits().max_texture_dimension_3d, 64);
    let vols = volumes([40, 36, 32], [1.0; 3], 1);
    let spec =
        SpectralVolume::<f32>::build(&[&vols[0]], Kernel::exp_semicircle(6, 2.0), 2.0, |_| {}).expect("spectrum");
    let err = GpuSpectrum::upload(&small, &spec).expect_err("stored side > 64");
    println!("refused: {err}");
    assert!(
        matches!(
            err,
            GpuError::ExceedsLimit {
                limit_name: "max_texture_dimension_3d",
                ..
            }
        ),
        "{err}"
    );
    // The device is still healthy: a spectrum that fits uploads.
    let (_, tiny) = phantom::build(PhantomKind::Blobs, [16, 16, 16], [1.0; 3]);
    let spec = SpectralVolume::<f32>::build(&[&tiny], Kernel::Trilinear, 2.0, |_| {}).expect("spectrum");
    GpuSpectrum::upload(&small, &spec).expect("a fitting spectrum uploads");
}

/// `volume` with its border voxels set to zero, so its background is 0 and
/// the CPU image is the inverse FFT of the slice alone (no chord term).
fn zero_border(volume: &Volume) -> Volume {
    let [nx, ny, nz] = volume.dims();
    let mut values = volume.as_slice().to_vec();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                    values[(k * ny + j) * nx + i] = 0.0;
                }
            }
        }
    }
    Volume::from_vec(volume.dims(), volume.spacing(), values).expect("volume")
}

/// End to end against the CPU renderer itself: the GPU slice, finished
/// with the CPU's inverse FFT, gives `Renderer::render_emission`'s image.
#[test]
fn gpu_slice_gives_the_cpu_renderers_image() {
    use std::sync::Arc;
    let Some(ctx) = test_context() else { return };
    let dims = [40, 36, 32];
    let spacing = [1.0, 0.8, 1.25];
    let vols: Vec<Volume> = volumes(dims, spacing, 2).iter().map(zero_border).collect();
    let refs: Vec<&Volume> = vols.iter().collect();
    let spec = SpectralVolume::<f32>::build(&refs, Kernel::exp_semicircle(6, 2.0), 2.0, |_| {}).expect("spectrum");
    assert!(spec.terms().iter().all(|t| t.background == 0.0));
    let gpu = GpuSpectrum::upload(&ctx, &spec).expect("upload");
    let spec = Arc::new(spec);
    let weights = [
        TermWeight {
            constant: 1.0,
            gradient: DVec3::new(0.2, 0.4, -0.3),
        },
        TermWeight::constant(0.5),
    ];
    let emission = Emission {
        weights: &weights,
        gradient_smoothing: 1.0,
        depth_cue: 0.3,
    };
    for (w, h, view) in [
        (64, 64, DVec3::new(0.8, -0.45, -0.35)),
        (63, 50, DVec3::new(0.1, 1.0, 0.2)),
        (50, 64, DVec3::new(0.0, 0.0, -1.0)),
    ] {
        let image = ImageGeometry::covering(w, h, spec.bounding_radius()).expect("geometry");
        let view = View::looking(view).expect("view");
        let mut renderer = fvr_core::renderer::Renderer::new(Arc::clone(&spec), image);
        let mut cpu = renderer.new_image();
        renderer
            .render_emission(&view, &emission, &mut cpu)
            .expect("cpu render");
        let mut slicer = GpuSlicer::new(&ctx, &gpu, image).expect("slicer");
        slicer.slice(&ctx, &view, &emission).expect("slice");
        let slice = slicer.read_slice(&ctx).expect("readback");
        let got = image_from_slice(&slice, &slicer.frame_grid(), &spec);
        let rmse = fvr_core::image::relative_rmse(&got, cpu.data());
        // And the GPU's own inverse FFT of the same slice.
        let fft = GpuFrameFft::new(&ctx, slicer.frame_grid(), slicer.slice_buffer()).expect("frame fft");
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        fft.encode(&mut encoder, None);
        ctx.queue.submit([encoder.finish()]);
        let real: Vec<f64> = fft
            .read_real(&ctx)
            .expect("readback")
            .iter()
            .map(|&v| v as f64)
            .collect();
        let gpu_image = crop(&real, &slicer.frame_grid(), &spec);
        let rmse_fft = fvr_core::image::relative_rmse(&gpu_image, cpu.data());
        let grid = slicer.frame_grid();
        println!(
            "{w}x{h} (grid {}x{}): vs the Renderer image, relative RMSE: GPU slice + CPU FFT {rmse:.2e}, \
             GPU slice + GPU FFT {rmse_fft:.2e}",
            grid.mu, grid.mv
        );
        assert!(rmse < SLICE_BOUND, "{rmse:e}");
        assert!(rmse_fft < SLICE_BOUND, "{rmse_fft:e}");
    }
}

/// Wall time of `GpuSlicer::slice` (prepare, dispatches, wait) for 1, 2, 7
/// and 16 terms, 64^3 -> 256x256, per kernel, layout and depth cue: the
/// median of 7 frames after two warm-up ones (lavapipe compiles pipelines on
/// first use). Not a check: run it by name with `--ignored --nocapture`.
#[test]
#[ignore = "timing table, run by hand"]
fn slice_timing() {
    use fvr_gpu::SpectrumFormat;
    let Some(ctx) = test_context() else { return };
    let dims = [64; 3];
    let (_, f) = phantom::build(PhantomKind::Blobs, dims, [1.0; 3]);
    let term = |t: usize| -> Volume {
        let values = f
            .as_slice()
            .iter()
            .enumerate()
            .map(|(i, &v)| v * (1.0 + 0.1 * t as f32 * ((i % 64) as f32 / 64.0)))
            .collect();
        Volume::from_vec(dims, [1.0; 3], values).expect("volume")
    };
    let vols: Vec<Volume> = (0..16).map(term).collect();
    println!("| kernel | layout | depth cue | terms | slice ms (median of 7) |");
    println!("|---|---|---|---|---|");
    for kernel in [Kernel::Trilinear, Kernel::exp_semicircle(4, 2.0)] {
        for terms in [1, 2, 7, 16] {
            let refs: Vec<&Volume> = vols[..terms].iter().collect();
            let spec = SpectralVolume::<f32>::build(&refs, kernel, 2.0, |_| {}).expect("spectrum");
            let weights: Vec<TermWeight> = (0..terms)
                .map(|t| TermWeight {
                    constant: 1.0 / (1 + t) as f64,
                    gradient: DVec3::new(0.2, -0.1, 0.3) * (t % 2) as f64,
                })
                .collect();
            let mut formats = vec![SpectrumFormat::Complex32];
            if kernel == Kernel::Trilinear {
                formats.push(SpectrumFormat::PackedHalf);
            }
            for format in formats {
                let gpu = GpuSpectrum::upload_with(&ctx, &spec, format).expect("upload");
                let image = ImageGeometry::covering(256, 256, spec.bounding_radius()).expect("geometry");
                let mut slicer = GpuSlicer::new(&ctx, &gpu, image).expect("slicer");
                let view = View::looking(DVec3::new(0.5, -1.0, -0.45)).expect("view");
                for cue in [0.0, 0.25] {
                    let emission = Emission {
                        weights: &weights,
                        gradient_smoothing: 1.0,
                        depth_cue: cue,
                    };
                    for _ in 0..2 {
                        slicer.slice(&ctx, &view, &emission).expect("warm-up");
                    }
                    let mut times: Vec<f64> = (0..7)
                        .map(|_| {
                            let t0 = std::time::Instant::now();
                            slicer.slice(&ctx, &view, &emission).expect("slice");
                            t0.elapsed().as_secs_f64() * 1e3
                        })
                        .collect();
                    times.sort_by(f64::total_cmp);
                    let grid = slicer.frame_grid();
                    println!(
                        "| {} | {format:?} | {} | {terms} | {:.2} | (slice {}x{})",
                        kernel.describe(),
                        if cue > 0.0 { "on" } else { "off" },
                        times[3],
                        grid.mu / 2 + 1,
                        grid.mv
                    );
                }
            }
        }
    }
    println!("on {}", ctx.describe());
}
