//! The GPU frame (fvr-gpu: slice, inverse FFT, finish, tone map), whole
//! frames with criterion and each pass by timestamp queries, with the
//! adapter's name beside every figure.
//!
//! `cargo bench --bench gpu`. On a software adapter (lavapipe) the default
//! sizes are 64^3 and 128^3 to 256x256; on a hardware adapter 256^3 to
//! 512x512 and 1024x1024, and `FVR_BENCH_512=1` adds 512^3. Each spectrum
//! is built at oversampling 2, or at the next lower one (named in the
//! benchmark's id) where the device will not hold it: the textures are
//! created before the spectrum is built (a driver may refuse one texture
//! over its largest allocation; 512^3 at sigma 2 is 4.3 GiB a term).
//! Without an adapter the bench says so and measures nothing.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::KernelChoice;

use fvr_core::renderer::{Emission, TermWeight};
use fvr_core::shading::{Light, Scene, ShadingModel, TermSet};
use fvr_core::spectrum::{SpectralVolume, SpectrumShape};
use fvr_core::tonemap::{Colormap, ToneMap};
use fvr_core::{DVec3, ImageGeometry, Volume};
use fvr_gpu::{
    check_spectrum_allocates, GpuContext, GpuFrameTimings, GpuOptions, GpuRenderer, GpuSpectrum, SpectrumFormat,
    OVERSAMPLINGS,
};

/// A seeded blob phantom filling an n^3 unit-spacing grid (as `benches/frame.rs`).
mod common;

use common::{view, volume};

/// The scenes measured: name, shading model, depth cue, kernel.
fn scenes() -> Vec<(&'static str, ShadingModel, f64, KernelChoice)> {
    vec![
        ("unshaded_trilinear", ShadingModel::None, 0.0, KernelChoice::Trilinear),
        ("unshaded_es4", ShadingModel::None, 0.0, KernelChoice::ExpSemicircle(4)),
        (
            "sh2_es4",
            ShadingModel::Sh { order: 2 },
            0.0,
            KernelChoice::ExpSemicircle(4),
        ),
        (
            "sh2_es4_depth_cue",
            ShadingModel::Sh { order: 2 },
            0.25,
            KernelChoice::ExpSemicircle(4),
        ),
    ]
}

/// The largest oversampling in [`OVERSAMPLINGS`] whose spectrum of `terms` term
/// volumes of an `n^3` volume fits `budget` bytes of host memory and the
/// device (texture side, and the textures allocated), with why each larger
/// one does not, or why none does.
fn oversampling(
    ctx: &GpuContext,
    n: usize,
    kernel: KernelChoice,
    terms: usize,
    budget: u64,
) -> Result<(f64, String), String> {
    let gib = |b: u64| b as f64 / f64::from(1u32 << 30);
    let mut why = Vec::new();
    for sigma in OVERSAMPLINGS {
        let width = kernel.at(sigma).width();
        let shape = SpectrumShape::new([n; 3], sigma, width, terms);
        // A spectrum over half the host's available memory is left out
        // (512^3 SH order 2 at sigma 2 holds 29.6 GiB), not a swap storm.
        let need = shape.bytes(4);
        if need > budget {
            why.push(format!(
                "sigma {sigma}: the spectrum needs {:.1} GiB, over half the available memory ({:.1} GiB)",
                gib(need),
                gib(budget)
            ));
            continue;
        }
        match check_spectrum_allocates(ctx, &shape, width, SpectrumFormat::Complex32) {
            Ok(()) => return Ok((sigma, why.join("; "))),
            Err(e) => why.push(format!("sigma {sigma}: {e}")),
        }
    }
    Err(why.join("; "))
}

/// A short adapter tag for benchmark names (criterion ids are paths).
fn tag(ctx: &GpuContext) -> String {
    let name = &ctx.adapter_info().name;
    let short: String = name
        .split(['(', ','])
        .next()
        .unwrap_or(name)
        .trim()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    short.to_lowercase()
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn gpu_frame(c: &mut Criterion) {
    let ctx = match GpuContext::new(&GpuOptions::default()) {
        Ok(ctx) => ctx,
        Err(e) => {
            eprintln!("\n** gpu bench: no usable GPU adapter ({e}); nothing measured **\n");
            return;
        }
    };
    let adapter = ctx.describe();
    let software = ctx.is_software();
    eprintln!("gpu bench adapter: {adapter}");
    let (sizes, images): (Vec<usize>, Vec<usize>) = if software {
        (vec![64, 128], vec![256])
    } else {
        let mut s = vec![256];
        if std::env::var_os("FVR_BENCH_512").is_some() {
            s.push(512);
        }
        (s, vec![512, 1024])
    };
    let budget = fvr::common::half_available_memory();
    let mut stage_rows = Vec::new();
    for &n in &sizes {
        let vol = volume(n);
        for (name, model, cue, kernel) in scenes() {
            let scene = Scene {
                model,
                ambient: 0.3,
                diffuse: 1.0,
                smoothing: 1.0,
                lights: vec![Light::new(DVec3::new(-0.4, 0.5, 0.77), 1.0).expect("light")],
                environment: None,
                depth_cue: cue,
                noise_floor: 0.0,
            };
            let terms = TermSet::plan(&scene, false).expect("terms");
            let sigma = match oversampling(&ctx, n, kernel, terms.terms().len(), budget) {
                Ok((sigma, why)) => {
                    if sigma != OVERSAMPLINGS[0] {
                        eprintln!("{name} {n}^3: measured at oversampling {sigma} ({why})");
                    }
                    sigma
                }
                Err(why) => {
                    eprintln!("{name} {n}^3: not measured on {adapter}: {why}");
                    continue;
                }
            };
            let kernel = kernel.at(sigma);
            // The id names an oversampling other than the default.
            let id = if sigma == OVERSAMPLINGS[0] {
                format!("{n}^3")
            } else {
                format!("{n}^3 sigma {sigma}")
            };
            let built;
            let refs: Vec<&Volume> = if model == ShadingModel::None {
                vec![&vol]
            } else {
                built = terms.build_volumes(&vol, |_| {}).expect("term volumes");
                built.iter().collect()
            };
            let spec = SpectralVolume::<f32>::build(&refs, kernel, sigma, |_| {}).expect("spectrum");
            let uploaded = match GpuSpectrum::upload(&ctx, &spec) {
                Ok(u) => u,
                Err(e) => {
                    eprintln!("{name} {n}^3: not measured on {adapter}: {e}");
                    continue;
                }
            };
            drop(spec);
            let mut weights = vec![TermWeight::constant(0.0); terms.terms().len()];
            terms.weights(&scene, &mut weights).expect("weights");
            let emission: Emission<'_> = terms.emission(&scene, &weights);
            for &m in &images {
                let geom = ImageGeometry::covering(m, m, vol.bounding_radius()).expect("geometry");
                let mut renderer = match GpuRenderer::new(&ctx, &uploaded, geom) {
                    Ok(r) => r,
                    Err(e) => {
                        eprintln!("{name} {n}^3 -> {m}^2: not measured on {adapter}: {e}");
                        continue;
                    }
                };
                let tone = ToneMap::new((0.0, n as f32), 1.0, Colormap::Grey).expect("tone map");
                let v = view();
                let mut group = c.benchmark_group(format!("gpu_frame_{m}x{m}_{}", tag(&ctx)));
                group.sample_size(if software { 10 } else { 50 });
                group.bench_with_input(BenchmarkId::new(name, &id), &n, |b, _| {
                    b.iter(|| {
                        renderer
                            .render(&ctx, black_box(&v), black_box(&emission), Some(&tone))
                            .expect("frame");
                        renderer.finish(&ctx).expect("frame done");
                    })
                });
                group.finish();
                if renderer.has_timings() {
                    let runs = if software { 10 } else { 100 };
                    let mut t: Vec<GpuFrameTimings> = Vec::with_capacity(runs);
                    for _ in 0..runs {
                        renderer.render(&ctx, &v, &emission, Some(&tone)).expect("frame");
                        t.push(renderer.timings(&ctx).expect("timings").expect("timestamps"));
                    }
                    let pick = |f: fn(&GpuFrameTimings) -> Duration| median(t.iter().map(f).collect());
                    stage_rows.push(format!(
                        "| {name} | {id} | {m}^2 | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
                        pick(|t| t.slice).as_secs_f64() * 1e3,
                        pick(|t| t.inverse_fft).as_secs_f64() * 1e3,
                        pick(|t| t.finish).as_secs_f64() * 1e3,
                        pick(|t| t.tone_map).as_secs_f64() * 1e3,
                        pick(|t| t.total()).as_secs_f64() * 1e3,
                    ));
                }
            }
        }
    }
    if stage_rows.is_empty() {
        eprintln!("\n{adapter}: no timestamp queries, no per-pass figures\n");
    } else {
        eprintln!("\nGPU passes by timestamp queries (median ms) on {adapter}:\n");
        eprintln!("| scene | volume | image | slice | inverse FFT | finish | tone map | GPU total |");
        eprintln!("|---|---|---|---|---|---|---|---|");
        for r in stage_rows {
            eprintln!("{r}");
        }
        eprintln!();
    }
}

criterion_group!(benches, gpu_frame);
criterion_main!(benches);
