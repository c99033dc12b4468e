//! The packed half-float spectrum (`SpectrumFormat::PackedHalf`: two terms
//! per `rgba16float` texture, the hardware trilinear filter) against the
//! `rg32float` slice of the same trilinear spectrum and against the CPU
//! renderer's image, on lavapipe-sized problems (volumes 32^3 to 48^3).
//!
//! # The bound, and why
//!
//! Two errors separate the packed slice from the f32 one:
//!
//! * f16 storage: 11 significant bits, so each stored value is off by at
//!   most `2^-11 = 4.9e-4` of itself (round to nearest even, after the
//!   per-term power-of-two scale, which is exact). An interpolant is a
//!   convex combination of 8 texels, so it is off by at most `2^-11` of the
//!   largest of them; in the mean less: each rounding error has RMS
//!   `2^-11 / sqrt(3)` of its value's binade (1 to 2 times the value), and
//!   the 8 are independent, so the interpolant's is that times
//!   `sqrt(sum w^2)` (0.35 to 1): a slice's relative RMSE should come out
//!   between about 5e-5 and 2.8e-4. The image is the inverse FFT of the
//!   slice, so (Parseval) its relative RMSE is about the slice's.
//! * The filter's weights. On lavapipe they are measured
//!   (`fvr_gpu::FilterPrecision::measure`, printed by
//!   [`filter_weights_on_this_adapter`]): off by 2.4e-7 at most (22
//!   fractional bits, f32 arithmetic), nothing next to f16. Real GPUs compute
//!   them in fixed point with 8 fractional bits (the usual
//!   `subTexelPrecisionBits`; Vulkan allows as few as 4): each weight is off
//!   by up to `2^-9`, which moves a sample by up to `2^-9` of a neighbouring
//!   texel difference per axis. [`eight_bit_filter_weights_estimate`]
//!   emulates that on the CPU for these spectra: relative RMSE 9.2e-4 to
//!   1.1e-3, largest error 1.05e-3 of the peak, five to ten times the f16
//!   error.
//!
//! Asserted ([`bounds`], `FilterPrecision::packed_half_bounds`, the same
//! bound `fvr bench --section gpu` holds the f16 rows to): relative RMSE
//! (whole complex slice, and the image) below `fvr_gpu::filter::HALF_RMSE`
//! = 5e-4, the f16 per-value worst case, and largest error below
//! `HALF_MAX` = 1e-3 of the peak, twice it (the depth cue's
//! derivative is a difference of filtered values, each off by up to
//! `2^-11`), each widened by the 8-bit emulation's figures (with a margin
//! of 2) in proportion to the adapter's measured weight error over `2^-9`.
//! On lavapipe that adds nothing and the measured figures (printed) are
//! 7.6e-5 to 1.8e-4 RMSE and at most 2.5e-4 of the peak, for the slice and
//! the image, depth cue or not. So the bound measured on lavapipe does not
//! hold on a GPU with 8-bit filter weights: there expect the relative RMSE
//! to grow to about 1.2e-3 and the largest error to about 1.3e-3 of the
//! peak (the f16 and the weight errors together), which `bounds` allows.

use std::sync::Arc;
use std::time::Instant;

use fvr_core::kernel::Kernel;
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::renderer::{Emission, FrameGrid, Renderer, SliceConstants, SpectrumFacts, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, ImageGeometry, View, Volume};
use fvr_gpu::filter::{EIGHT_BIT_MAX, EIGHT_BIT_RMSE};
use fvr_gpu::{test_context, FilterPrecision, GpuContext, GpuError, GpuSlicer, GpuSpectrum, SpectrumFormat};
use num_complex::Complex;

use crate::common;
use common::image_from_slice;

/// The bounds (RMSE, max of peak) for this adapter
/// ([`FilterPrecision::packed_half_bounds`]: the f16 ones plus the emulated
/// 8-bit figures scaled by the measured filter weight error over `2^-9`, so
/// on lavapipe, whose weights are f32, the f16 bounds).
fn bounds(ctx: &GpuContext) -> (f64, f64) {
    FilterPrecision::measure(ctx)
        .expect("filter probe")
        .packed_half_bounds()
}

/// `volume` with its border voxels zeroed: background 0, so the CPU image
/// is the inverse FFT of the slice alone (no chord term).
fn zero_border(dims: [usize; 3], values: &mut [f32]) {
    let [nx, ny, nz] = dims;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                    values[(k * ny + j) * nx + i] = 0.0;
                }
            }
        }
    }
}

/// `n` different term volumes on the blobs phantom, borders zeroed: the
/// density, its square plus a ramp, then the density times plane waves.
fn term_volumes(dims: [usize; 3], spacing: [f64; 3], n: usize) -> Vec<Volume> {
    let (_, f) = phantom::build(PhantomKind::Blobs, dims, spacing);
    let [nx, ny, nz] = dims;
    (0..n)
        .map(|t| {
            let mut values: Vec<f32> = f
                .as_slice()
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
                    match t {
                        0 => v,
                        1 => v * v + 0.01 * x as f32,
                        _ => {
                            let (a, b, c) = (t as f32, (t % 3) as f32, (t % 2) as f32);
                            let phase = std::f32::consts::TAU
                                * (a * x as f32 / nx as f32 + b * y as f32 / ny as f32 + c * z as f32 / nz as f32);
                            v * (1.0 + 0.5 * phase.cos())
                        }
                    }
                })
                .collect();
            zero_border(dims, &mut values);
            Volume::from_vec(dims, spacing, values).expect("volume")
        })
        .collect()
}

/// Weights for `n` terms: varied constants, gradients on every other term.
fn weights(n: usize) -> Vec<TermWeight> {
    (0..n)
        .map(|t| TermWeight {
            constant: [1.0, 0.5, 0.3, -0.2, 0.7, 0.15, -0.4][t % 7],
            gradient: if t % 2 == 0 {
                DVec3::new(0.2, 0.4, -0.3) * (1.0 / (1 + t) as f64)
            } else {
                DVec3::ZERO
            },
        })
        .collect()
}

/// Relative RMSE and the largest error relative to the peak.
fn compare_slices(got: &[Complex<f32>], want: &[Complex<f32>]) -> (f64, f64) {
    assert_eq!(got.len(), want.len());
    let (mut num, mut den, mut worst, mut peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (g, w) in got.iter().zip(want) {
        assert!(g.re.is_finite() && g.im.is_finite(), "non-finite packed value");
        let (g, w) = (
            Complex::new(g.re as f64, g.im as f64),
            Complex::new(w.re as f64, w.im as f64),
        );
        num += (g - w).norm_sqr();
        den += w.norm_sqr();
        worst = worst.max((g - w).norm());
        peak = peak.max(w.norm());
    }
    ((num / den).sqrt(), worst / peak)
}

fn compare_images(got: &[f32], want: &[f32]) -> (f64, f64) {
    assert!(got.iter().all(|v| v.is_finite()), "non-finite image value");
    let peak = want.iter().fold(0.0f64, |m, &v| m.max((v as f64).abs()));
    let worst = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (&g, &w)| m.max((g as f64 - w as f64).abs()));
    (fvr_core::image::relative_rmse(got, want), worst / peak)
}

/// The median time of `n` slices (after a warm-up one: lavapipe compiles on first use).
fn time_slices(ctx: &GpuContext, slicer: &mut GpuSlicer, view: &View, emission: &Emission<'_>, n: usize) -> f64 {
    slicer.slice(ctx, view, emission).expect("warm-up slice");
    let mut times: Vec<f64> = (0..n)
        .map(|_| {
            let t0 = Instant::now();
            slicer.slice(ctx, view, emission).expect("slice");
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[n / 2]
}

struct Frame {
    image: (usize, usize),
    view: DVec3,
    smoothing: f64,
    cue: f64,
}

struct Case {
    terms: usize,
    dims: [usize; 3],
    spacing: [f64; 3],
    frames: Vec<Frame>,
}

#[test]
fn packed_slice_matches_the_f32_slice_and_the_cpu_image() {
    let Some(ctx) = test_context() else { return };
    let (rmse_bound, max_bound) = bounds(&ctx);
    println!(
        "bounds on {}: relative RMSE {rmse_bound:.2e}, max {max_bound:.2e} of peak",
        ctx.describe()
    );
    let frame = |w, h, view: [f64; 3], smoothing, cue| Frame {
        image: (w, h),
        view: DVec3::from_array(view),
        smoothing,
        cue,
    };
    let cases = [
        Case {
            terms: 1,
            dims: [40, 36, 32],
            spacing: [1.0, 0.8, 1.25],
            frames: vec![
                frame(64, 64, [0.8, -0.45, -0.35], 0.0, 0.0),
                frame(63, 50, [0.1, 1.0, 0.2], 0.0, 0.3),
                // Axis view: u.z = 0 on every bin, a cell boundary (the
                // derivative's one-sided cell must be the CPU's).
                frame(50, 64, [0.0, 0.0, -1.0], 0.0, 0.25),
            ],
        },
        Case {
            terms: 2,
            dims: [36, 40, 32],
            spacing: [1.0, 0.8, 1.25],
            frames: vec![
                frame(64, 64, [-0.3, 0.9, 0.25], 1.5, 0.4),
                frame(48, 40, [1.0, 1.0, 1.0], 0.0, 0.0),
            ],
        },
        Case {
            terms: 7,
            dims: [32, 32, 32],
            spacing: [1.0; 3],
            frames: vec![
                frame(64, 64, [0.8, -0.45, -0.35], 1.0, 0.25),
                frame(40, 56, [0.0, 1.0, 0.0], 0.0, 0.0),
                frame(57, 57, [-0.6, -0.2, 0.7], 0.5, 0.0),
            ],
        },
        // Nine textures: a group of eight and one of one, whose texture
        // pairs the odd last term with zeros.
        Case {
            terms: 17,
            dims: [32, 32, 32],
            spacing: [1.0; 3],
            frames: vec![
                frame(64, 64, [0.8, -0.45, -0.35], 1.0, 0.25),
                frame(57, 57, [-0.6, -0.2, 0.7], 0.5, 0.0),
            ],
        },
    ];
    let mut failures = Vec::new();
    for case in &cases {
        let vols = term_volumes(case.dims, case.spacing, case.terms);
        let refs: Vec<&Volume> = vols.iter().collect();
        let spec = SpectralVolume::<f32>::build(&refs, Kernel::Trilinear, 2.0, |_| {}).expect("spectrum");
        assert!(spec.terms().iter().all(|t| t.background == 0.0));
        let full = GpuSpectrum::upload(&ctx, &spec).expect("f32 upload");
        let packed = GpuSpectrum::upload_with(&ctx, &spec, SpectrumFormat::PackedHalf).expect("packed upload");
        assert_eq!(packed.format(), SpectrumFormat::PackedHalf);
        assert_eq!(packed.textures().len(), case.terms.div_ceil(2));
        assert_eq!(full.textures().len(), case.terms);
        assert_eq!(packed.storage_scales().len(), case.terms);
        assert!(full.storage_scales().iter().all(|&s| s == 1.0));
        println!(
            "{} terms, {:?}: packed {} KiB in {} textures vs f32 {} KiB; storage scales {:?}",
            case.terms,
            case.dims,
            packed.bytes() >> 10,
            packed.textures().len(),
            full.bytes() >> 10,
            packed.storage_scales()
        );
        let spec = Arc::new(spec);
        let w = weights(case.terms);
        for f in &case.frames {
            let emission = Emission {
                weights: &w,
                gradient_smoothing: f.smoothing,
                depth_cue: f.cue,
            };
            let image = ImageGeometry::covering(f.image.0, f.image.1, spec.bounding_radius()).expect("geometry");
            let view = View::looking(f.view).expect("view");
            let mut slicer_full = GpuSlicer::new(&ctx, &full, image).expect("f32 slicer");
            let mut slicer_packed = GpuSlicer::new(&ctx, &packed, image).expect("packed slicer");
            assert_eq!(slicer_full.frame_grid(), slicer_packed.frame_grid());
            let grid = slicer_packed.frame_grid();
            slicer_full.slice(&ctx, &view, &emission).expect("f32 slice");
            slicer_packed.slice(&ctx, &view, &emission).expect("packed slice");
            let want = slicer_full.read_slice(&ctx).expect("readback");
            let got = slicer_packed.read_slice(&ctx).expect("readback");
            let (rmse, worst) = compare_slices(&got, &want);
            let mut renderer = Renderer::new(Arc::clone(&spec), image);
            let mut cpu = renderer.new_image();
            renderer
                .render_emission(&view, &emission, &mut cpu)
                .expect("cpu render");
            let (img_rmse, img_worst) = compare_images(&image_from_slice(&got, &grid, &spec), cpu.data());
            let (base_rmse, _) = compare_images(&image_from_slice(&want, &grid, &spec), cpu.data());
            let t_full = time_slices(&ctx, &mut slicer_full, &view, &emission, 5);
            let t_packed = time_slices(&ctx, &mut slicer_packed, &view, &emission, 5);
            let name = format!(
                "{} terms, {}x{} (slice {}x{}), view {:?}, smoothing {}, cue {}",
                case.terms,
                f.image.0,
                f.image.1,
                grid.mu / 2 + 1,
                grid.mv,
                f.view.to_array(),
                f.smoothing,
                f.cue
            );
            println!(
                "{name}: packed vs f32 slice: relative RMSE {rmse:.2e}, max {worst:.2e} of peak; \
                 packed image vs CPU renderer: RMSE {img_rmse:.2e}, max {img_worst:.2e} of peak \
                 (f32 slice's image: {base_rmse:.1e}); slice {t_packed:.2} ms packed vs {t_full:.2} ms f32"
            );
            for (what, value, bound) in [
                ("slice RMSE", rmse, rmse_bound),
                ("slice max", worst, max_bound),
                ("image RMSE", img_rmse, rmse_bound),
                ("image max", img_worst, max_bound),
            ] {
                if value.is_nan() || value >= bound {
                    failures.push(format!("{name}: {what} {value:.2e} >= {bound:e}"));
                }
            }
        }
    }
    println!("on {}", ctx.describe());
    assert!(failures.is_empty(), "over the bounds: {failures:#?}");
}

/// A spectrum whose values exceed the f16 range (the DC term of a filled
/// 48^3 box is about 1e5 > 65504) comes out finite, and as accurate as any.
#[test]
fn large_magnitude_spectrum_stays_finite() {
    let Some(ctx) = test_context() else { return };
    let (rmse_bound, max_bound) = bounds(&ctx);
    let dims = [48, 48, 48];
    let mut values = vec![1.0f32; 48 * 48 * 48];
    // A soft variation so the spectrum is not a single spike.
    for (i, v) in values.iter_mut().enumerate() {
        *v += 0.2 * ((i % 48) as f32 / 48.0);
    }
    zero_border(dims, &mut values);
    let volume = Volume::from_vec(dims, [1.0; 3], values).expect("volume");
    let spec = SpectralVolume::<f32>::build(&[&volume], Kernel::Trilinear, 2.0, |_| {}).expect("spectrum");
    let peak = spec
        .data()
        .iter()
        .fold(0.0f32, |m, v| m.max(v.re.abs()).max(v.im.abs()));
    println!("largest spectrum component {peak:.3e} (f16 max 65504)");
    assert!(peak > 65504.0, "the test needs values beyond the f16 range, got {peak}");
    let full = GpuSpectrum::upload(&ctx, &spec).expect("f32 upload");
    let packed = GpuSpectrum::upload_with(&ctx, &spec, SpectrumFormat::PackedHalf).expect("packed upload");
    let s = packed.storage_scales()[0];
    println!("storage scale {s} (scaled peak {:.0})", peak as f64 * s);
    assert!(s < 1.0 && peak as f64 * s <= 32768.0);
    let w = [TermWeight::constant(1.0)];
    let shared = Arc::new(spec);
    let spec = shared.as_ref();
    let mut last_slice: Option<Vec<Complex<f32>>> = None;
    for cue in [0.0, 0.5] {
        let emission = Emission {
            weights: &w,
            gradient_smoothing: 0.0,
            depth_cue: cue,
        };
        let image = ImageGeometry::covering(64, 64, spec.bounding_radius()).expect("geometry");
        let view = View::looking(DVec3::new(0.3, -0.8, 0.5)).expect("view");
        let mut a = GpuSlicer::new(&ctx, &full, image).expect("slicer");
        let mut b = GpuSlicer::new(&ctx, &packed, image).expect("slicer");
        a.slice(&ctx, &view, &emission).expect("slice");
        b.slice(&ctx, &view, &emission).expect("slice");
        let got = b.read_slice(&ctx).expect("read");
        let (rmse, worst) = compare_slices(&got, &a.read_slice(&ctx).expect("read"));
        let mut renderer = Renderer::new(Arc::clone(&shared), image);
        let mut cpu = renderer.new_image();
        renderer
            .render_emission(&view, &emission, &mut cpu)
            .expect("cpu render");
        let (img_rmse, img_worst) = compare_images(&image_from_slice(&got, &b.frame_grid(), spec), cpu.data());
        println!(
            "cue {cue}: packed vs f32 slice: relative RMSE {rmse:.3e}, max {worst:.3e} of peak; \
             image vs CPU renderer: RMSE {img_rmse:.3e}, max {img_worst:.3e} of peak"
        );
        assert!(rmse < rmse_bound && worst < max_bound, "{rmse:e} {worst:e}");
        assert!(
            img_rmse < rmse_bound && img_worst < max_bound,
            "{img_rmse:e} {img_worst:e}"
        );
        // The depth cue changes the slice (the cued pipeline ran).
        if let Some(previous) = &last_slice {
            let (change, _) = compare_slices(&got, previous);
            assert!(change > 1e-2, "the depth cue changed the slice by only {change:e}");
        }
        last_slice = Some(got);
    }
}

#[test]
fn non_trilinear_kernels_are_refused() {
    let Some(ctx) = test_context() else { return };
    let vols = term_volumes([16, 16, 16], [1.0; 3], 1);
    for kernel in [Kernel::Nearest, Kernel::KeysCubic, Kernel::exp_semicircle(4, 2.0)] {
        let spec = SpectralVolume::<f32>::build(&[&vols[0]], kernel, 2.0, |_| {}).expect("spectrum");
        let err = GpuSpectrum::upload_with(&ctx, &spec, SpectrumFormat::PackedHalf).expect_err("not trilinear");
        let text = err.to_string();
        println!("{text}");
        assert!(matches!(err, GpuError::Unsupported(_)), "{text}");
        assert!(text.contains(&kernel.describe()), "names the kernel: {text}");
        // The f32 layout takes it.
        GpuSpectrum::upload_with(&ctx, &spec, SpectrumFormat::Complex32).expect("f32 upload");
    }
}

#[test]
fn filter_weights_on_this_adapter() {
    let Some(ctx) = test_context() else { return };
    let p = FilterPrecision::measure(&ctx).expect("filter probe");
    println!(
        "trilinear filter on {}: largest weight error per axis {:.2e} {:.2e} {:.2e} (about {:.1} fractional bits), \
         summed ramp {:.2e}",
        ctx.describe(),
        p.per_axis[0],
        p.per_axis[1],
        p.per_axis[2],
        p.fractional_bits(),
        p.sum
    );
    // Any conforming filter is within half a weight quantum of Vulkan's
    // minimum 4 sub-texel bits (the sum: of three); the slice bounds widen
    // with what is measured here (see `bounds`).
    assert!(p.per_axis.iter().all(|&w| w <= 1.0 / 32.0), "{p:?}");
    assert!(p.sum <= 3.0 / 32.0, "{p:?}");
}

/// What real GPUs' 8-bit filter weights would add, emulated on the CPU: the
/// trilinear interpolant of the f32 spectrum at every in-box slice point,
/// with weights rounded to multiples of 1/256 against exact ones (no f16,
/// so this is the weight error alone), for the plain frames of the test
/// spectra (phases have modulus 1, so this is the slice's relative RMSE).
#[test]
fn eight_bit_filter_weights_estimate() {
    let (mut worst_rmse, mut worst_max) = (0.0f64, 0.0f64);
    for (dims, spacing, view) in [
        ([40, 36, 32], [1.0, 0.8, 1.25], DVec3::new(0.8, -0.45, -0.35)),
        ([32, 32, 32], [1.0; 3], DVec3::new(-0.6, -0.2, 0.7)),
    ] {
        let vols = term_volumes(dims, spacing, 1);
        let spec = SpectralVolume::<f32>::build(&[&vols[0]], Kernel::Trilinear, 2.0, |_| {}).expect("spectrum");
        let image = ImageGeometry::covering(64, 64, spec.bounding_radius()).expect("geometry");
        let grid = FrameGrid::for_spectrum(image, &SpectrumFacts::of(&spec));
        let view = View::looking(view).expect("view");
        let w = [TermWeight::constant(1.0)];
        let emission = Emission::new(&w);
        let facts = SpectrumFacts {
            grid: spec.shape().grid,
            band: spec.shape().band,
            spacing: spec.spacing(),
            center_shift: spec.center_shift(),
            bounding_radius: spec.bounding_radius(),
            scale_ref: spec.terms()[0].scale,
            band_tolerance: spec.band_tolerance(),
            skip_edge: spec.skip_edge(),
        };
        let sc = SliceConstants::new(&facts, &grid, &view, &emission);
        let value = |u: [f64; 3], quantum: Option<f64>| -> Complex<f64> {
            let conj = u[0] < 0.0;
            let u = if conj { u.map(|v| -v) } else { u };
            let q = u.map(|v| v.floor());
            let f: [f64; 3] = std::array::from_fn(|a| {
                let f = u[a] - q[a];
                quantum.map_or(f, |s| (f / s).round() * s)
            });
            let mut acc = Complex::new(0.0, 0.0);
            for c in 0..2 {
                for b in 0..2 {
                    for a in 0..2 {
                        let wgt = [a, b, c]
                            .iter()
                            .zip(&f)
                            .map(|(&i, &fa)| if i == 1 { fa } else { 1.0 - fa })
                            .product::<f64>();
                        let v = spec.stored_value([q[0] as i64 + a, q[1] as i64 + b, q[2] as i64 + c], 0);
                        acc += Complex::new(v.re as f64, v.im as f64) * wgt;
                    }
                }
            }
            if conj {
                acc.conj()
            } else {
                acc
            }
        };
        let (mut num, mut den, mut worst, mut peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for k in 0..grid.mu / 2 + 1 {
            let (u0, lo, hi) = sc.column(k);
            for ls in lo..=hi {
                let u: [f64; 3] = std::array::from_fn(|a| u0[a] + ls as f64 * sc.step[a]);
                let exact = value(u, None);
                let d = value(u, Some(1.0 / 256.0)) - exact;
                num += d.norm_sqr();
                den += exact.norm_sqr();
                worst = worst.max(d.norm());
                peak = peak.max(exact.norm());
            }
        }
        let rmse = (num / den).sqrt();
        println!(
            "{dims:?}, view {:?}: 8-bit filter weights vs exact: relative RMSE {rmse:.2e}, max {:.2e} of peak",
            view.direction().to_array(),
            worst / peak
        );
        worst_rmse = worst_rmse.max(rmse);
        worst_max = worst_max.max(worst / peak);
    }
    assert!(worst_rmse < EIGHT_BIT_RMSE, "{worst_rmse:e}");
    assert!(worst_max < EIGHT_BIT_MAX, "{worst_max:e}");
}
