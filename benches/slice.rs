//! The slice alone (the spectrum's gather onto the image's half plane and
//! the term combination), per kernel and per term count, for 64^3..256^3
//! volumes to 256^2 and 512^2, sigma 2, f32.
//!
//! Criterion times the renderer's own slice stage (`FrameTimings::slice`,
//! wall clock inside the frame) with `iter_custom`, so the inverse FFT and
//! the crop are not in these figures (`benches/fft.rs` has the FFT).
//! `cargo bench --bench slice`; `FVR_BENCH_512=1` adds 512^3.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::ImageGeometry;

mod common;

fn slice_per_kernel(c: &mut Criterion) {
    let mut group = c.benchmark_group("slice_per_kernel");
    group.sample_size(20);
    for n in common::sizes() {
        let vol = common::volume(n);
        for kernel in [
            Kernel::Nearest,
            Kernel::Trilinear,
            Kernel::KeysCubic,
            Kernel::exp_semicircle(4, 2.0),
            Kernel::exp_semicircle(6, 2.0),
        ] {
            let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], kernel, 2.0, |_| {}).expect("spectrum"));
            for side in common::IMAGES {
                let geom = ImageGeometry::covering(side, side, vol.bounding_radius()).expect("geometry");
                let mut r = Renderer::new(Arc::clone(&spec), geom);
                let mut img = r.new_image();
                let (v, w) = (common::view(), [TermWeight::constant(1.0)]);
                let id = BenchmarkId::new(format!("{}_{side}x{side}", kernel.choice()), format!("{n}^3"));
                group.bench_function(id, |b| {
                    b.iter_custom(|iters| {
                        (0..iters).fold(Duration::ZERO, |t, _| {
                            t + r.render(black_box(&v), black_box(&w), &mut img).expect("frame").slice
                        })
                    })
                });
            }
        }
    }
    group.finish();
}

/// 1, 2, 7 and 16 term volumes (plain, hemispherical, SH order 2, SH
/// order 4), es4: one stencil serves every term.
fn slice_per_term_count(c: &mut Criterion) {
    let mut group = c.benchmark_group("slice_per_term_count_512x512");
    group.sample_size(10);
    for n in [128, 256] {
        let vol = common::volume(n);
        for terms in [1usize, 2, 7, 16] {
            let copies: Vec<&fvr_core::Volume> = (0..terms).map(|_| &vol).collect();
            let kernel = Kernel::exp_semicircle(4, 2.0);
            let spec = Arc::new(SpectralVolume::<f32>::build(&copies, kernel, 2.0, |_| {}).expect("spectrum"));
            let geom = ImageGeometry::covering(512, 512, vol.bounding_radius()).expect("geometry");
            let mut r = Renderer::new(spec, geom);
            let mut img = r.new_image();
            let v = common::view();
            let w: Vec<TermWeight> = (0..terms).map(|t| TermWeight::constant(1.0 / (t + 1) as f64)).collect();
            group.bench_function(BenchmarkId::new(format!("es4_{terms}_terms"), format!("{n}^3")), |b| {
                b.iter_custom(|iters| {
                    (0..iters).fold(Duration::ZERO, |t, _| {
                        t + r.render(black_box(&v), black_box(&w), &mut img).expect("frame").slice
                    })
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, slice_per_kernel, slice_per_term_count);
criterion_main!(benches);
